"""What a solid (3D) run leaves behind: results.h5 and fields.xdmf of hexahedra and tetrahedra,
the summary's first_event_z, fracture.vtu's crack surfaces and eroded cells; and 2D runs' files
as they were before solid runs were written.

Exact identities throughout: the stored arrays are the written ones, the XDMF names what the
HDF5 file holds, the released faces lie on the one plane the ramp splits, the eroded cells are
the watched ones, and the 2D files are compared with what the code wrote before.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET

import h5py
import meshio
import numpy as np
import pytest
from test_numpy_backend import MATERIAL, H
from test_rule_3d import DT, ramp_loads, rates_crossing_at

from icrit.discrete.couples import CoupleSets
from icrit.model.materials import get_material
from icrit.model.mesh import rectangle
from icrit.model.meshing import split_nodes
from icrit.model.problem import Problem
from icrit.model.volume_mesh import VolumeMesh, box
from icrit.results.export import PARTS, export_run
from icrit.results.files import XDMF_FILE, ResultsWriter, read_results, summary
from icrit.rules.element import ElementStressRule
from icrit.run.backend import SOLID_STRESS_COMPONENTS
from icrit.run.orchestrator import Orchestrator, Setup

#: The substep of the ramp's closed-form crossing (t* in substep 30) and the run's length.
CROSSING_STEP, N_STEPS = 30, 36
#: Height of the box's bottom: events then have z != 0 (a uniform z velocity of the ramp's
#: initial field, taken at the origin, is a rigid motion: no stress).
Z0 = 5 * H


def writer(out, analysis="solid"):
    return ResultsWriter(out, case="solid", case_hash="", backend="numpy", parameters={},
                         materials=[get_material("basalt")], analysis=analysis)


def snapshot_fields(mesh, k):
    """Fields of snapshot ``k`` with values that differ per node, cell, component and snapshot."""
    n, m = mesh.n_nodes, mesh.n_cells
    return {"displacement": mesh.points * 1e-3 * (k + 1), "velocity": mesh.points[:, ::-1] * (k + 2.5),
            "stress": np.arange(6 * m, dtype=float).reshape(m, 6) * 1e6 * (k + 1) - 3e6,
            "tie": (np.arange(n) + k) % n, "alive": np.arange(m) % (k + 2) != 0}


# ------------------------------------------------------------------ results.h5 and fields.xdmf
@pytest.mark.parametrize("cell_type, topology", [("hex", "Hexahedron"), ("tet", "Tetrahedron")])
def test_solid_meshes_and_fields_round_trip_and_the_xdmf_names_them(tmp_path, cell_type, topology):
    mesh = box(2.0, 1.0, 0.5, 2, 2, 1, origin=(0.5, -1.0, 2.0), cell_type=cell_type)
    out = tmp_path / "r"
    written = [snapshot_fields(mesh, k) for k in range(2)]
    with writer(out) as w:
        w.write_mesh(mesh)
        for k, fields in enumerate(written):
            w.snapshot(1e-6 * k, fields)
    r = read_results(out)
    np.testing.assert_array_equal(r.mesh_points, mesh.points)
    np.testing.assert_array_equal(r.mesh_cells, mesh.cells)
    assert r.cell_type == cell_type and r.dim == 3
    rebuilt = r.mesh()
    assert isinstance(rebuilt, VolumeMesh) and rebuilt.cell_type == cell_type
    np.testing.assert_array_equal(rebuilt.cells, mesh.cells)
    for name in written[0]:
        np.testing.assert_array_equal(r.fields[name], np.stack([fields[name] for fields in written]))
    with h5py.File(out / "results.h5", "r") as f:
        assert f["fields/stress"].attrs["components"] == ",".join(SOLID_STRESS_COMPONENTS)
        assert f["fields/displacement"].attrs["components"] == "x,y,z"

    root = ET.parse(out / XDMF_FILE).getroot()
    grids = root.findall("./Domain/Grid/Grid")
    assert len(grids) == 2
    with h5py.File(out / "results.h5", "r") as f:
        for k, grid in enumerate(grids):
            topo = grid.find("Topology")
            assert topo.get("TopologyType") == topology
            assert topo.get("NumberOfElements") == str(mesh.n_cells)
            assert topo.find("DataItem").get("Dimensions") == f"{mesh.n_cells} {mesh.nodes_per_cell}"
            geometry = grid.find("Geometry")
            assert geometry.get("GeometryType") == "XYZ"
            assert geometry.find("DataItem").get("Dimensions") == f"{mesh.n_nodes} 3"
            attributes = {a.get("Name"): a for a in grid.findall("Attribute")}
            assert sorted(attributes) == sorted(["alive", "displacement", "velocity", "tie"]
                                                + [f"stress_{c}" for c in SOLID_STRESS_COMPONENTS])
            assert attributes["displacement"].get("AttributeType") == "Vector"
            for name, attribute in attributes.items():
                # Every dataset the XDMF names is in the file, of the dimensions it says, and holds
                # the snapshot's values (a stress attribute: its component's column).
                item = attribute.find("DataItem")
                h5name, path = item.text.split(":")
                assert h5name == "results.h5"
                values = f[path][()]
                assert " ".join(map(str, values.shape)) == item.get("Dimensions")
                field, _, component = name.partition("_")
                expected = written[k][field]
                if component:
                    expected = expected[:, SOLID_STRESS_COMPONENTS.index(component)]
                np.testing.assert_array_equal(values, expected.astype(values.dtype))

    # meshio's reader of temporal XDMF collections reads it as written.
    with meshio.xdmf.TimeSeriesReader(str(out / XDMF_FILE)) as reader:
        points, cells = reader.read_points_cells()
        np.testing.assert_array_equal(points, mesh.points)
        assert [(c.type, c.data.tolist()) for c in cells] == [({"hex": "hexahedron", "tet": "tetra"}[cell_type],
                                                                 mesh.cells.tolist())]
        t, point_data, cell_data = reader.read_data(1)
        assert t == 1e-6
        np.testing.assert_array_equal(point_data["velocity"], written[1]["velocity"])
        np.testing.assert_array_equal(cell_data["stress_yz"][0], written[1]["stress"][:, 3])


@pytest.mark.parametrize("cell_type", ["hex", "tet"])
def test_vtk_reads_the_solid_cells_in_their_node_order(tmp_path, cell_type):
    """ParaView's XDMF reader (VTK's) takes the cells in the mesh's node order: every cell's
    signed volume is positive and they add up to the box's (a hexahedron with its bottom and top
    faces swapped, or a tetrahedron with two nodes swapped, would be negative)."""
    vtk = pytest.importorskip("vtk")
    from vtk.util.numpy_support import vtk_to_numpy

    mesh = box(2.0, 1.0, 0.5, 2, 2, 1, cell_type=cell_type)
    with writer(tmp_path / "r") as w:
        w.write_mesh(mesh)
        w.snapshot(0.0, {"displacement": np.zeros((mesh.n_nodes, 3))})
    reader = vtk.vtkXdmfReader()
    reader.SetFileName(str(tmp_path / "r" / XDMF_FILE))
    reader.Update()
    grid = reader.GetOutputDataObject(0)
    assert grid.GetNumberOfCells() == mesh.n_cells and grid.GetNumberOfPoints() == mesh.n_nodes
    assert {grid.GetCellType(i) for i in range(mesh.n_cells)} == {
        {"hex": vtk.VTK_HEXAHEDRON, "tet": vtk.VTK_TETRA}[cell_type]}
    assert grid.GetPointData().GetArray("displacement").GetNumberOfComponents() == 3
    quality = vtk.vtkMeshQuality()
    quality.SetInputData(grid)
    quality.SetHexQualityMeasureToVolume()
    quality.SetTetQualityMeasureToVolume()
    quality.Update()
    volumes = vtk_to_numpy(quality.GetOutput().GetCellData().GetArray("Quality"))
    assert volumes.min() > 0
    # 1e-12: round-off of the volumes' sum (the box is 1 m³).
    assert abs(volumes.sum() - 1.0) < 1e-12


def test_solid_meshes_and_fields_of_the_wrong_shape_are_refused(tmp_path):
    from icrit.errors import InputError

    mesh = box(1.0, 1.0, 1.0, 1, 1, 1)
    with writer(tmp_path / "a") as w:
        flat = type("Flat", (), {"points": mesh.points[:, :2], "cells": mesh.cells, "cell_type": "hex"})()
        with pytest.raises(InputError, match="mesh.points"):
            w.write_mesh(flat)
        w.write_mesh(mesh)
        w.snapshot(0.0, {"displacement": np.zeros((mesh.n_nodes, 3))})
        with pytest.raises(InputError, match="fields.displacement"):
            w.snapshot(1.0, {"displacement": np.zeros((mesh.n_nodes, 2))})
    with writer(tmp_path / "b") as w:
        bad = type("Bad", (), {"points": mesh.points, "cells": mesh.cells[:, :4], "cell_type": "hex"})()
        with pytest.raises(InputError, match="mesh.cells"):
            w.write_mesh(bad)
        beyond = type("Beyond", (), {"points": mesh.points, "cells": mesh.cells + 1, "cell_type": "hex"})()
        with pytest.raises(InputError, match="indices of the 8 nodes"):
            w.write_mesh(beyond)
        points = mesh.points.copy()
        points[3, 2] = np.nan
        with pytest.raises(InputError, match="finite coordinates"):
            w.write_mesh(type("NaN", (), {"points": points, "cells": mesh.cells, "cell_type": "hex"})())
    # The analysis says which mesh a file holds: no solid mesh in a 2D run, and no 2D mesh in a solid one.
    with writer(tmp_path / "d", "axisymmetric") as w:
        with pytest.raises(InputError, match="hex cells with analysis 'axisymmetric'"):
            w.write_mesh(mesh)
    with writer(tmp_path / "e") as w, pytest.raises(InputError, match="quad cells with analysis 'solid'"):
        w.write_mesh(rectangle(1.0, 1.0, 1, 1))
    # A 2D file whose displacement has three components does not pass the layout check.
    from icrit.errors import ResultsFileError

    flat_mesh = rectangle(1.0, 1.0, 1, 1)
    with writer(tmp_path / "c", "plane_strain") as w:
        w.write_mesh(flat_mesh)
        w.snapshot(0.0, {"displacement": np.zeros((4, 2))})
    with h5py.File(tmp_path / "c" / "results.h5", "r+") as f:
        del f["fields/displacement"]
        f["fields/displacement"] = np.zeros((1, 4, 3))
    with pytest.raises(ResultsFileError, match=r"expected \(k, 4, 2\)"):
        read_results(tmp_path / "c")


# ------------------------------------------------------------------ runs through the orchestrator
def run_box(out, n, cell_type="hex", *, split=True, erode_cells=None):
    """Step a box of n cells of size H a side (bottom at z = Z0) under the homogeneous ramp
    σxx = σ̇ t whose closed-form fracture time lies in substep CROSSING_STEP: split-node
    (couple sets released by the x plane), or with the ``erode_cells`` eroded. Snapshots at
    t = 0 and at the end hold tie (split runs) and alive."""
    mesh = box(*(k * H for k in n), *n, origin=(0.0, 0.0, Z0), cell_type=cell_type)
    tie, couples = None, None
    if split:
        mesh, tie = split_nodes(mesh)
        couples = CoupleSets(mesh, tie)
    rate = rates_crossing_at([0.5], CROSSING_STEP)[0]
    problem = Problem(mesh, (MATERIAL,), "solid", tuple(ramp_loads(n, (rate, 0.0, 0.0))), tie=tie)
    if split:
        rule = ElementStressRule(("x",), "ties", couples=couples)
        fields = ("displacement", "velocity", "stress", "tie", "alive")
    else:
        rule = ElementStressRule(("x",), "erode", cells=erode_cells)
        fields = ("displacement", "stress", "alive")
    setup = Setup(problem, [rule], t_end=N_STEPS * DT, dt=DT, snapshot_times=(0.0, N_STEPS * DT),
                  snapshot_fields=fields)
    result = Orchestrator(setup, "numpy", out, store=ResultsWriter, case_name="box3d", progress=False).run()
    export_run(out)
    return mesh, result


@pytest.mark.parametrize("cell_type, face_type, per_square", [("hex", "quad", 1), ("tet", "triangle", 2)])
def test_a_split_box_run_gives_first_event_z_and_its_crack_surface(tmp_path, cell_type, face_type, per_square):
    n = (2, 2, 1)
    mesh, result = run_box(tmp_path / "r", n, cell_type)
    r = read_results(tmp_path / "r")
    events = r.events
    assert result["n_events"] == len(events["time"]) > 0 and set(events["direction"]) == {"x"}
    first = int(np.argmin(events["time"]))
    assert result["first_event_z"] == events["z"][first] and r.summary["first_event_z"] == events["z"][first]
    # The released sets are those of the one interior x plane, at the ramp's crossing substep.
    assert set(events["x"]) == {H} and set(events["step"]) == {CROSSING_STEP}
    assert set(events["z"]) <= {Z0, Z0 + H} and events["z"].max() == Z0 + H
    assert f"z = {events['z'][first]:.6g} m" in summary(tmp_path / "r")

    fracture = meshio.read(tmp_path / "r" / "fracture.vtu")
    blocks = {block.type: block.data for block in fracture.cells}
    parts = dict(zip([b.type for b in fracture.cells], fracture.cell_data["part"], strict=True))
    assert set(blocks) == {"vertex", face_type}
    np.testing.assert_array_equal(fracture.points[blocks["vertex"].ravel()],
                                  np.column_stack([events["x"], events["y"], events["z"]]))
    faces = fracture.points[blocks[face_type]]
    # Every released face lies on the plane x = H (the coordinates are the mesh's, exact) and
    # together they cover it: n_y × n_z squares of H², each one face (hex) or two (tet).
    assert np.all(faces[:, :, 0] == H)
    assert len(faces) == n[1] * n[2] * per_square
    assert set(parts[face_type]) == {PARTS["crack face"]} and set(parts["vertex"]) == {PARTS["event"]}
    corners = faces[:, :, 1:]
    assert corners[:, :, 0].min() == 0.0 and corners[:, :, 0].max() == n[1] * H
    assert corners[:, :, 1].min() == Z0 and corners[:, :, 1].max() == Z0 + n[2] * H


def test_a_run_that_erodes_cells_exports_them_as_hexahedra_where_they_were(tmp_path):
    n = (3, 1, 1)
    watched = np.array([0, 2])
    mesh, result = run_box(tmp_path / "r", n, split=False, erode_cells=watched)
    r = read_results(tmp_path / "r", fields=True)
    assert r.fields["alive"][-1].tolist() == [0, 1, 0]
    assert sorted(r.events["index"].tolist()) == watched.tolist() and set(r.events["kind"]) == {"kill"}
    # A kill sits at its cell's centroid, z included.
    np.testing.assert_allclose(np.column_stack([r.events[c] for c in "xyz"]),
                               mesh.centroids()[r.events["index"]], rtol=0, atol=1e-18)
    assert result["first_event_z"] == r.events["z"][int(np.argmin(r.events["time"]))] == Z0 + H / 2
    fracture = meshio.read(tmp_path / "r" / "fracture.vtu")
    blocks = {block.type: block.data for block in fracture.cells}
    assert set(blocks) == {"vertex", "hexahedron"}
    # At rest, in the mesh's node order: the corners of the eroded cells are the mesh's.
    np.testing.assert_array_equal(fracture.points[blocks["hexahedron"]], mesh.points[mesh.cells[watched]])


# ------------------------------------------------------------------ 2D files as they were
#: fields.xdmf of the synthetic 2D run below, as the code wrote it before solid runs were written
#: (``@`` stands for the datasets' common prefix ``results.h5:/fields/``).
XDMF_2D = """<?xml version="1.0" encoding="utf-8"?>
<Xdmf Version="3.0">
  <Domain>
    <Grid Name="snapshots" GridType="Collection" CollectionType="Temporal">
      <Grid Name="snapshot_0000" GridType="Uniform">
        <Time Value="1e-06" />
        <Topology TopologyType="Quadrilateral" NumberOfElements="3">
          <DataItem Dimensions="3 4" NumberType="Int" Precision="8" Format="HDF">@mesh/cells</DataItem>
        </Topology>
        <Geometry GeometryType="XY">
          <DataItem Dimensions="12 2" NumberType="Float" Precision="8" Format="HDF">@mesh/points</DataItem>
        </Geometry>
        <Attribute Name="alive" AttributeType="Scalar" Center="Cell">
          <DataItem Dimensions="3" NumberType="UChar" Precision="1" Format="HDF">@views/alive/00000</DataItem>
        </Attribute>
        <Attribute Name="displacement" AttributeType="Vector" Center="Node">
          <DataItem Dimensions="12 2" NumberType="Float" Precision="8" Format="HDF">@views/displacement/00000</DataItem>
        </Attribute>
        <Attribute Name="stress_xx" AttributeType="Scalar" Center="Cell">
          <DataItem Dimensions="3" NumberType="Float" Precision="8" Format="HDF">@views/stress_xx/00000</DataItem>
        </Attribute>
        <Attribute Name="stress_yy" AttributeType="Scalar" Center="Cell">
          <DataItem Dimensions="3" NumberType="Float" Precision="8" Format="HDF">@views/stress_yy/00000</DataItem>
        </Attribute>
        <Attribute Name="stress_xy" AttributeType="Scalar" Center="Cell">
          <DataItem Dimensions="3" NumberType="Float" Precision="8" Format="HDF">@views/stress_xy/00000</DataItem>
        </Attribute>
        <Attribute Name="tie" AttributeType="Scalar" Center="Node">
          <DataItem Dimensions="12" NumberType="Int" Precision="8" Format="HDF">@views/tie/00000</DataItem>
        </Attribute>
        <Attribute Name="velocity" AttributeType="Vector" Center="Node">
          <DataItem Dimensions="12 2" NumberType="Float" Precision="8" Format="HDF">@views/velocity/00000</DataItem>
        </Attribute>
      </Grid>
    </Grid>
  </Domain>
</Xdmf>
""".replace("@", "results.h5:/fields/")

#: The snapshot datasets of that run's results.h5 as the code wrote them before: shape, dtype
#: and the attributes center, components, boolean.
FIELDS_2D = {
    "alive": ((1, 3), "uint8", "cell", "", 1),
    "displacement": ((1, 12, 2), "float64", "node", "x,y", 0),
    "stress": ((1, 3, 3), "float64", "cell", "xx,yy,xy", 0),
    "tie": ((1, 12), "int64", "node", "", 0),
    "velocity": ((1, 12, 2), "float64", "node", "x,y", 0),
}


def test_a_2d_run_leaves_the_files_it_left_before(tmp_path):
    mesh, _ = split_nodes(rectangle(2.0, 1.0, nx=3, ny=1))
    out = tmp_path / "r"
    alive = np.array([True, True, False])
    with writer(out, "plane_strain") as w:
        w.write_mesh(mesh)
        w.add_event(time=1e-6, step=3, x=1.0, y=0.5, direction="x", kind="release", value=2e7, threshold=1e7,
                    index=1)
        w.snapshot(1e-6, {"displacement": mesh.points * 1e-3, "velocity": mesh.points,
                          "stress": np.arange(9, dtype=float).reshape(3, 3), "tie": np.arange(mesh.n_nodes),
                          "alive": alive})
    export_run(out)
    assert (out / XDMF_FILE).read_text() == XDMF_2D
    with h5py.File(out / "results.h5", "r") as f:
        assert f["fields/mesh/points"].shape == (12, 2) and f["fields/mesh/cells"].attrs["cell_type"] == "quad"
        stored = {name: (ds.shape, str(ds.dtype), ds.attrs["center"], ds.attrs["components"], ds.attrs["boolean"])
                  for name, ds in f["fields"].items() if name not in ("mesh", "time", "views")}
    assert stored == FIELDS_2D
    # fracture.vtu as before: the event, the face between the two live cells (every node its own
    # set) as a line and the eroded cell as a quad, all in the plane z = 0, nodes at rest.
    fracture = meshio.read(out / "fracture.vtu")
    assert [(b.type, b.data.tolist()) for b in fracture.cells] == [("vertex", [[0]]), ("line", [[3, 4]]),
                                                                    ("quad", [[23, 19, 20, 24]])]
    assert [a.tolist() for a in fracture.cell_data["part"]] == [[0], [1], [2]]
    assert [a.tolist() for a in fracture.cell_data["kind_code"]] == [[0], [-1], [-1]]
    assert [a.tolist() for a in fracture.cell_data["time"]] == [[1e-6], [1e-6], [1e-6]]
    expected_points = np.vstack([[[1.0, 0.5]], mesh.points, mesh.points])
    np.testing.assert_array_equal(fracture.points, np.column_stack([expected_points, np.zeros(25)]))
    assert (out / "events.csv").read_text().splitlines() == [
        "time,step,x,y,direction,kind,value,threshold,index,energy,form,z",
        "1e-06,3,1.0,0.5,x,release,20000000.0,10000000.0,1,nan,,0.0"]
