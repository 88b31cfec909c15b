"""Tests of the results file (icrit.results.files) and the progress line (icrit.run.progress)."""

from __future__ import annotations

import datetime
import io
import os
import subprocess
import sys
import textwrap
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import h5py
import numpy as np
import pytest

import icrit
from icrit.discrete.energy import energy_balance_error
from icrit.errors import InputError
from icrit.model.materials import get_material
from icrit.model.mesh import rectangle
from icrit.results.files import (
    ENERGY_NAMES,
    EVENT_COLUMNS,
    RESULTS_FILE,
    XDMF_FILE,
    ResultsReader,
    ResultsWriter,
    case_text_hash,
    read_results,
    summary,
)
from icrit.rules.events import Event
from icrit.run.progress import Progress

CASE_TEXT = "[case]\nname = 'unit'\n"


def new_writer(out, **options):
    kwargs = dict(case="unit", case_hash=case_text_hash(CASE_TEXT), backend="numpy",
                  parameters={"t_end": 1e-5, "mesh": {"nx": 4}}, analysis="plane_strain",
                  materials=[get_material("homalite-100"), get_material("steel")])
    kwargs.update(options)
    return ResultsWriter(out, **kwargs)


class FakeClock:
    """A wall clock the test moves by hand (flush timers and rate limits without real waiting)."""

    def __init__(self, start=0.0, step=0.0):
        self.now = start
        self.step = step

    def __call__(self):
        value = self.now
        self.now += self.step
        return value


def energies(i):
    return {"kinetic": 0.5 * i, "strain": 0.25 * i, "external": 1.0 * i, "released": 0.125 * i,
            "dissipated": 0.0625 * i}


# --------------------------------------------------------------------------- layout round trip
def test_layout_round_trip_is_exact(tmp_path):
    out = tmp_path / "run"
    rng = np.random.default_rng(1)
    n = 25
    times = np.cumsum(rng.uniform(1e-9, 2e-9, n))
    energy = {name: rng.normal(size=n) for name in ENERGY_NAMES}
    length = rng.uniform(0, 1e-2, n)
    sif = rng.uniform(0, 1e6, n)
    gauge = rng.normal(size=(n, 2))
    parameters = {"t_end": 1e-5, "mesh": {"nx": np.int64(4), "graded": (1, 2)}, "out": Path("x/y")}
    mesh = rectangle(2.0, 1.0, 4, 2)
    with new_writer(out, parameters=parameters, flush_rows=10) as w:
        w.set_attr("dt", 1.5e-9)
        w.write_mesh(mesh)
        w.register_series("probes/late", units="m/s")
        for i in range(n):
            series = {"crack/length": length[i], "probes/gauge": gauge[i]}
            if i >= 5:
                series["crack/sif"] = sif[i]            # appears only from record 5 on
            if i >= 20:
                series["probes/late"] = 2.0 * i
            w.append(time=times[i], step=3 * i, energy={k: v[i] for k, v in energy.items()}, series=series)
    r = read_results(out)
    assert r.case == "unit" and r.backend == "numpy" and r.status == "complete" and r.complete
    assert r.attrs["case_hash"] == case_text_hash(CASE_TEXT)
    assert r.attrs["icrit_version"] == icrit.__version__
    assert r.attrs["analysis"] == "plane_strain"
    assert r.attrs["dt"] == 1.5e-9
    assert r.attrs["n_substeps"] == 3 * (n - 1)               # the last recorded step
    assert r.attrs["layout"] == 1
    datetime.datetime.fromisoformat(r.attrs["started"])
    datetime.datetime.fromisoformat(r.attrs["finished"])
    assert r.parameters == {"t_end": 1e-5, "mesh": {"nx": 4, "graded": [1, 2]}, "out": "x/y"}
    assert r.materials == {"homalite-100": get_material("homalite-100"), "steel": get_material("steel")}
    np.testing.assert_array_equal(r.time, times)
    np.testing.assert_array_equal(r.step, 3 * np.arange(n))
    for name in ENERGY_NAMES:
        np.testing.assert_array_equal(r.energy[name], energy[name])
    np.testing.assert_array_equal(r.series["crack/length"], length)
    np.testing.assert_array_equal(r.series["crack/sif"], np.where(np.arange(n) >= 5, sif, np.nan))
    np.testing.assert_array_equal(r.series["probes/gauge"], gauge)
    np.testing.assert_array_equal(r.series["probes/late"], np.where(np.arange(n) >= 20, 2.0 * np.arange(n), np.nan))
    np.testing.assert_array_equal(r.mesh_points, mesh.points)
    np.testing.assert_array_equal(r.mesh_cells, mesh.cells)
    assert r.cell_type == "quad" and r.mesh().n_cells == mesh.n_cells
    with h5py.File(out / RESULTS_FILE, "r") as f:
        for name in ["time", "step", *(f"energy/{e}" for e in ENERGY_NAMES), "crack/length", "probes/gauge"]:
            ds = f[name]
            assert ds.maxshape[0] is None and ds.chunks is not None and ds.attrs["axis"] == "time"
        assert f["probes/late"].attrs["units"] == "m/s"
        assert f["energy/kinetic"].attrs["units"] == "J"
        assert set(f["material/homalite-100"].attrs) >= {"rho", "E", "nu", "sigma_c", "K_IC", "tau"}
        assert f["material/homalite-100"].attrs["tau"] == get_material("homalite-100").tau


def test_block_append_equals_record_by_record(tmp_path):
    times = np.linspace(0.0, 1e-6, 7)
    with new_writer(tmp_path / "a") as w:
        w.append(time=times, step=np.arange(7), energy={"kinetic": times * 2, "strain": 0.0, "external": 1.0},
                 series={"probes/v": np.column_stack([times, -times])})
    with new_writer(tmp_path / "b") as w:
        for i, t in enumerate(times):
            w.append(time=t, step=i, energy={"kinetic": t * 2, "strain": 0.0, "external": 1.0},
                     series={"probes/v": [t, -t]})
    a, b = read_results(tmp_path / "a"), read_results(tmp_path / "b")
    np.testing.assert_array_equal(a.time, b.time)
    for name in ENERGY_NAMES:
        np.testing.assert_array_equal(a.energy[name], b.energy[name])
    np.testing.assert_array_equal(a.series["probes/v"], b.series["probes/v"])
    # Missing released/dissipated default to 0, as in icrit.run.backend.Energies.
    np.testing.assert_array_equal(a.energy["released"], np.zeros(7))


def test_energies_object_is_accepted(tmp_path):
    from icrit.run.backend import Energies

    with new_writer(tmp_path) as w:
        w.append(time=0.0, step=0, energy=Energies(kinetic=1.0, strain=2.0, external=3.0, released=0.5,
                                                   conserved=2.75))
    r = read_results(tmp_path)
    assert [r.energy[n][0] for n in ENERGY_NAMES] == [1.0, 2.0, 3.0, 0.5, 0.0, 2.75]


# --------------------------------------------------------------------------- buffering
def test_appends_across_flush_boundaries(tmp_path):
    clock = FakeClock()                       # frozen: only the row count triggers writes
    w = new_writer(tmp_path, flush_rows=7, flush_seconds=60.0, clock=clock)
    with w:
        for i in range(1, 21):
            w.append(time=i * 1e-9, step=i, energy=energies(i))
            assert w.n_rows == i
            assert w.n_rows_written == 7 * (i // 7)
        assert w.n_rows_written == 14           # 6 still buffered, written by close
    r = read_results(tmp_path)
    np.testing.assert_array_equal(r.time, np.arange(1, 21) * 1e-9)
    np.testing.assert_array_equal(r.step, np.arange(1, 21))
    np.testing.assert_array_equal(r.energy["strain"], 0.25 * np.arange(1, 21))


def test_wall_time_triggers_a_flush(tmp_path):
    clock = FakeClock()
    with new_writer(tmp_path, flush_rows=1000, flush_seconds=5.0, clock=clock) as w:
        clock.now = 1.0
        w.append(time=0.0, step=0, energy=energies(0))
        assert w.n_rows_written == 0
        clock.now = 6.5                          # more than flush_seconds after the last write
        w.append(time=1e-9, step=1, energy=energies(1))
        assert w.n_rows_written == 2
        w.add_event(time=1e-9, step=1, x=0.0, y=0.0, direction="y", kind="release")
        assert w.n_events == 1


# --------------------------------------------------------------------------- events
@dataclass(frozen=True)
class LedgerEvent(Event):
    note: str = "not a column"               # attributes that are not columns are ignored


def test_events_with_strings_round_trip(tmp_path):
    with new_writer(tmp_path) as w:
        w.add_event(LedgerEvent(1.25e-6, 12, 0.5, 0.0, "y", "release", 5.0e7, 4.8e7, 17))
        w.add_event(time=2e-6, step=20, x=0.75, y=0.125, direction="both", kind="tip-advance",
                    value=1.1e6, threshold=1.0e6, index=3, energy=2.5e-3, form="3")
        w.add_event(time=[3e-6, 3e-6, 3.5e-6], step=[30, 30, 35], x=[1.0, 2.0, 3.0], y=0.0,
                    direction="kill", kind="kill", index=[4, 5, 6])
        w.add_event({"time": 4e-6, "step": 40, "x": 0.0, "y": 0.0, "direction": "x", "kind": "détecté σ"})
    r = read_results(tmp_path)
    ev = r.events
    assert set(ev) == set(EVENT_COLUMNS)
    assert r.n_events == 6
    assert ev["kind"].tolist() == ["release", "tip-advance", "kill", "kill", "kill", "détecté σ"]
    assert ev["direction"].tolist() == ["y", "both", "kill", "kill", "kill", "x"]
    assert ev["form"].tolist() == ["5", "3", "", "", "", ""]
    np.testing.assert_array_equal(ev["time"], [1.25e-6, 2e-6, 3e-6, 3e-6, 3.5e-6, 4e-6])
    np.testing.assert_array_equal(ev["step"], [12, 20, 30, 30, 35, 40])
    np.testing.assert_array_equal(ev["x"], [0.5, 0.75, 1.0, 2.0, 3.0, 0.0])
    np.testing.assert_array_equal(ev["index"], [17, 3, 4, 5, 6, -1])
    np.testing.assert_array_equal(ev["value"], [5.0e7, 1.1e6, np.nan, np.nan, np.nan, np.nan])
    np.testing.assert_array_equal(ev["energy"], [np.nan, 2.5e-3, np.nan, np.nan, np.nan, np.nan])
    with h5py.File(tmp_path / RESULTS_FILE, "r") as f:
        for name in ("direction", "kind", "form"):
            info = h5py.check_string_dtype(f["events"][name].dtype)
            assert info is not None and info.encoding == "utf-8" and info.length is None
        assert f["events/time"].maxshape == (None,)


def test_bad_events_name_the_column(tmp_path):
    with new_writer(tmp_path) as w:
        with pytest.raises(InputError) as err:
            w.add_event(time=0.0, step=0, x=0.0, y=0.0, direction="y")
        assert err.value.field == "event" and "kind" in str(err.value)
        with pytest.raises(InputError) as err:
            w.add_event(time=0.0, step=0, x=0.0, y=0.0, direction="y", kind="release", colour="red")
        assert err.value.field == "event"
        with pytest.raises(InputError) as err:
            w.add_event(time=0.0, step=0, x=0.0, y=0.0, direction=1, kind="release")
        assert err.value.field == "event.direction"
        w.add_event(time=0.0, step=0, x=0.0, y=0.0, direction="y", kind="release")
    # The refused events left nothing behind: every column holds the one good event.
    assert {name: len(values) for name, values in read_results(tmp_path).events.items()} == \
        {name: 1 for name in EVENT_COLUMNS}


# --------------------------------------------------------------------------- snapshots and XDMF
def snapshot_fields(mesh, i):
    rng = np.random.default_rng(i)
    return {
        "displacement": rng.normal(size=(mesh.n_nodes, 2)),
        "velocity": rng.normal(size=(mesh.n_nodes, 2)),
        "stress": rng.normal(size=(mesh.n_cells, 4)),
        "alive": rng.uniform(size=mesh.n_cells) > 0.3,
        "tie": rng.integers(0, mesh.n_nodes, mesh.n_nodes),
    }


def check_xdmf(xdmf_path: Path, n_snapshots: int, times, cell_type: str):
    """Parse the XDMF and check every HDF reference against the file it names."""
    root = ET.parse(xdmf_path).getroot()
    assert root.tag == "Xdmf" and root.get("Version") == "3.0"
    collection = root.find("Domain/Grid")
    assert collection.get("GridType") == "Collection" and collection.get("CollectionType") == "Temporal"
    grids = collection.findall("Grid")
    assert len(grids) == n_snapshots
    numpy_kind = {"Float": "f", "Int": "i", "Char": "i", "UChar": "u", "UInt": "u"}
    with h5py.File(xdmf_path.parent / RESULTS_FILE, "r", locking=False) as f:
        for grid, t in zip(grids, times, strict=False):  # while the run goes on: fewer grids than times
            assert float(grid.find("Time").get("Value")) == t
            topology = grid.find("Topology")
            assert topology.get("TopologyType") == {"quad": "Quadrilateral", "tri": "Triangle"}[cell_type]
            assert grid.find("Geometry").get("GeometryType") == "XY"
            for item in grid.iter("DataItem"):
                if item.get("Format") != "HDF":
                    continue
                file_name, _, dataset = item.text.strip().partition(":")
                assert file_name == RESULTS_FILE
                ds = f[dataset]
                assert tuple(int(v) for v in item.get("Dimensions").split()) == ds.shape
                assert ds.dtype.kind == numpy_kind[item.get("NumberType")]
                assert ds.dtype.itemsize == int(item.get("Precision"))
            for slab in grid.iter("DataItem"):
                if slab.get("ItemType") != "HyperSlab":
                    continue
                selection, source = slab.findall("DataItem")
                shape = tuple(int(v) for v in source.get("Dimensions").split())
                start, stride, count = np.array(selection.text.split(), int).reshape(3, len(shape))
                assert np.all(start + (count - 1) * stride < shape) and np.all(start >= 0)
                out_dims = [int(v) for v in slab.get("Dimensions").split()]
                assert int(np.prod(count)) == int(np.prod(out_dims))
    return grids


@pytest.mark.parametrize("cell_type", ["quad", "tri"])
def test_snapshots_and_xdmf(tmp_path, cell_type):
    mesh = rectangle(2.0, 1.0, 3, 2, cell_type=cell_type)
    times = [0.0, 1.5e-6, 3.25e-6]
    written = []
    with new_writer(tmp_path) as w:
        w.write_mesh(mesh)
        for i, t in enumerate(times):
            fields = snapshot_fields(mesh, i)
            written.append(fields)
            w.snapshot(t, fields)
            # Valid for the snapshots so far while the run is still going on.
            check_xdmf(tmp_path / XDMF_FILE, i + 1, times, cell_type)
    grids = check_xdmf(tmp_path / XDMF_FILE, 3, times, cell_type)
    attributes = {a.get("Name"): (a.get("AttributeType"), a.get("Center")) for a in grids[0].findall("Attribute")}
    assert attributes == {
        "displacement": ("Vector", "Node"), "velocity": ("Vector", "Node"), "tie": ("Scalar", "Node"),
        "alive": ("Scalar", "Cell"), **{f"stress_{c}": ("Scalar", "Cell") for c in ("xx", "yy", "xy", "tt")}}

    r = read_results(tmp_path)
    np.testing.assert_array_equal(r.field_time, times)
    for name in written[0]:
        np.testing.assert_array_equal(r.fields[name], np.stack([s[name] for s in written]))
    assert r.fields["alive"].dtype == bool
    assert r.fields["displacement"].shape == (3, mesh.n_nodes, 2)
    assert r.fields["stress"].shape == (3, mesh.n_cells, 4)
    with ResultsReader(tmp_path) as reader:
        np.testing.assert_array_equal(reader.field("tie", 1), written[1]["tie"])
    assert sorted(p.name for p in tmp_path.iterdir()) == [XDMF_FILE, RESULTS_FILE]


def test_xdmf_reads_in_vtk(tmp_path):
    """The XDMF as VTK's XDMF reader (the one ParaView ships) sees it."""
    xdmf = pytest.importorskip("vtkmodules.vtkIOXdmf2")
    from vtkmodules.util.numpy_support import vtk_to_numpy
    from vtkmodules.vtkCommonExecutionModel import vtkStreamingDemandDrivenPipeline

    mesh = rectangle(1.0, 1.0, 2, 3)
    times = [0.0, 1e-6]
    written = []
    with new_writer(tmp_path) as w:
        w.write_mesh(mesh)
        for i, t in enumerate(times):
            written.append(snapshot_fields(mesh, i))
            w.snapshot(t, written[-1])
    reader = xdmf.vtkXdmfReader()
    reader.SetFileName(str(tmp_path / XDMF_FILE))
    reader.UpdateInformation()
    steps = reader.GetOutputInformation(0).Get(vtkStreamingDemandDrivenPipeline.TIME_STEPS())
    assert list(steps) == times
    for i, t in enumerate(times):
        reader.UpdateTimeStep(t)
        grid = reader.GetOutputDataObject(0)
        assert grid.GetNumberOfPoints() == mesh.n_nodes and grid.GetNumberOfCells() == mesh.n_cells
        displacement = vtk_to_numpy(grid.GetPointData().GetArray("displacement"))
        # 2D vectors come out padded with z = 0, ready for Warp By Vector.
        np.testing.assert_array_equal(displacement, np.column_stack([written[i]["displacement"],
                                                                     np.zeros(mesh.n_nodes)]))
        assert grid.GetPointData().GetVectors().GetName() == "displacement"
        np.testing.assert_array_equal(vtk_to_numpy(grid.GetCellData().GetArray("stress_yy")),
                                      written[i]["stress"][:, 1])
        np.testing.assert_array_equal(vtk_to_numpy(grid.GetCellData().GetArray("alive")),
                                      written[i]["alive"].astype(np.uint8))


def test_snapshot_misuse_is_refused(tmp_path):
    mesh = rectangle(1.0, 1.0, 2, 2)
    with new_writer(tmp_path) as w:
        with pytest.raises(InputError) as err:
            w.snapshot(0.0, {"displacement": np.zeros((mesh.n_nodes, 2))})
        assert err.value.field == "mesh"
        w.write_mesh(mesh)
        with pytest.raises(InputError) as err:
            w.snapshot(0.0, {"displacement": np.zeros((mesh.n_cells, 2))})
        assert err.value.field == "fields.displacement"
        w.snapshot(0.0, {"displacement": np.zeros((mesh.n_nodes, 2))})
        with pytest.raises(InputError) as err:
            w.snapshot(1.0, {"velocity": np.zeros((mesh.n_nodes, 2))})
        assert err.value.field == "fields"


# --------------------------------------------------------------------------- ending a run
@pytest.mark.parametrize("exc, status", [(ValueError("boom"), "failed: ValueError: boom"),
                                         (KeyboardInterrupt(), "interrupted")])
def test_exception_in_context_marks_the_run(tmp_path, exc, status):
    with pytest.raises(type(exc)):
        with new_writer(tmp_path, flush_rows=1000) as w:
            for i in range(5):
                w.append(time=i * 1e-9, step=i, energy=energies(i))
            raise exc
    assert w.closed
    r = read_results(tmp_path)
    assert r.complete is False and r.status == status
    assert r.attrs["finished"] != ""
    np.testing.assert_array_equal(r.step, np.arange(5))   # the buffered records were still written


def test_close_status_is_checked(tmp_path):
    w = new_writer(tmp_path)
    with pytest.raises(InputError) as err:
        w.close("done")
    assert err.value.field == "status"
    w.close("interrupted")
    w.close("complete")                                   # a second close does nothing
    r = read_results(tmp_path)
    assert r.status == "interrupted" and not r.complete


def test_refuses_to_overwrite_results(tmp_path):
    out = tmp_path / "run"
    with new_writer(out) as w:
        w.write_mesh(rectangle(1.0, 1.0, 1, 1))
        w.snapshot(0.0, {"displacement": np.zeros((4, 2))})
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    for path in (out, out / RESULTS_FILE):
        with pytest.raises(InputError) as err:
            new_writer(path)
        assert err.value.field == "out"
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before
    with new_writer(out, overwrite=True, case="second") as w:
        w.append(time=0.0, step=0, energy=energies(0))
    assert read_results(out).case == "second"
    assert sorted(p.name for p in out.iterdir()) == [RESULTS_FILE]   # the stale XDMF went with the old file
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]      # nothing written outside the folder


def test_bad_arguments_name_their_field(tmp_path):
    with pytest.raises(InputError) as err:
        new_writer(tmp_path / "a", case_hash="abc")
    assert err.value.field == "case_hash"
    with pytest.raises(InputError) as err:
        new_writer(tmp_path / "b", parameters={"f": object()})
    assert err.value.field == "parameters"
    with new_writer(tmp_path / "c") as w:
        with pytest.raises(InputError) as err:
            w.append(time=0.0, step=0, energy={"kinetik": 1.0})
        assert err.value.field == "energy"
        for name in ("energy/extra", "time", "fields/x"):
            with pytest.raises(InputError) as err:
                w.append(time=0.0, step=0, series={name: 1.0})
            assert err.value.field == "series"
        with pytest.raises(InputError) as err:
            w.set_attr("status", "complete")
        assert err.value.field == "attribute"


CRASH_SCRIPT = textwrap.dedent("""
    import os, sys
    import numpy as np
    from icrit.model.materials import get_material
    from icrit.model.mesh import rectangle
    from icrit.results.files import ResultsWriter
    w = ResultsWriter(sys.argv[1], case="crash", case_hash="", backend="numpy", parameters={},
                      materials=[get_material("basalt")], analysis="plane_strain", flush_rows=10_000)
    w.write_mesh(rectangle(1.0, 1.0, 2, 2))
    for i in range(30):
        w.append(time=i * 1e-9, step=i, energy={"kinetic": i, "strain": 0.0, "external": i},
                 series={"crack/length": 1e-3 * i})
    w.add_event(time=5e-9, step=5, x=0.5, y=0.0, direction="y", kind="release")
    w.snapshot(3e-8, {"displacement": np.ones((9, 2))})  # flushes the records and the event
    for i in range(30, 40):
        w.append(time=i * 1e-9, step=i, energy={"kinetic": i, "strain": 0.0, "external": i})
    w.flush()
    for i in range(40, 45):                              # buffered only: lost with the process
        w.append(time=i * 1e-9, step=i, energy={"kinetic": i, "strain": 0.0, "external": i})
    os._exit(3)
""")


def test_file_survives_a_killed_process(tmp_path):
    out = tmp_path / "run"
    # The child imports the same icrit as this test, installed or not.
    source_root = str(Path(icrit.__file__).resolve().parents[1])
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(filter(None, [source_root, os.environ.get("PYTHONPATH")]))}
    done = subprocess.run([sys.executable, "-c", CRASH_SCRIPT, str(out)], capture_output=True, text=True,
                          timeout=120, env=env)
    assert done.returncode == 3, done.stderr
    r = read_results(out)
    assert r.status == "running" and r.complete is False and r.attrs["finished"] == ""
    np.testing.assert_array_equal(r.step, np.arange(40))
    np.testing.assert_array_equal(r.series["crack/length"][:30], 1e-3 * np.arange(30))
    assert np.all(np.isnan(r.series["crack/length"][30:]))
    assert r.n_events == 1 and r.attrs["n_substeps"] == 39
    np.testing.assert_array_equal(r.fields["displacement"], np.ones((1, 9, 2)))
    check_xdmf(out / XDMF_FILE, 1, [3e-8], "quad")
    assert "running" in summary(out)


# --------------------------------------------------------------------------- summary
def test_summary_states_the_key_facts(tmp_path):
    with new_writer(tmp_path) as w:
        w.set_attr("dt", 2.5e-9)
        w.append(time=0.0, step=0, energy={n: 0.0 for n in ENERGY_NAMES}, series={"crack/length": 0.0})
        # Final energies: K + U + R + D - W = 1 + 2 + 0.5 + 0.25 - 4 = -0.25; error 0.25 / max(4, 3) = 0.0625.
        w.append(time=5e-6, step=2000, energy={"kinetic": 1.0, "strain": 2.0, "external": 4.0, "released": 0.5,
                                               "dissipated": 0.25}, series={"crack/length": 3e-3})
        w.add_event(time=2e-6, step=800, x=0.25, y=0.0, direction="y", kind="release")
        w.add_event(time=1.5e-6, step=600, x=0.125, y=0.0, direction="y", kind="release")   # the first one
        w.add_event(time=3e-6, step=1200, x=0.5, y=0.0, direction="y", kind="release")
        w.add_event(time=4e-6, step=1600, x=0.5, y=0.5, direction="kill", kind="kill")
    text = summary(tmp_path)
    assert "case unit" in text and "backend numpy" in text and "complete" in text
    assert "0 .. 5e-06 s" in text and "2000 substeps" in text and "dt = 2.5e-09 s" in text
    assert "events: 4 (kill 1, release 3)" in text
    assert "first event: release (y) at t = 1.5e-06 s, x = 0.125 m, y = 0 m" in text
    assert "energy balance error: 0.0625" in text
    assert "crack length 0 .. 0.003 m" in text
    np.testing.assert_allclose(read_results(tmp_path).energy_balance_error()[-1], 0.0625, rtol=0, atol=1e-15)


def test_energy_balance_error_closed_form():
    e = {"kinetic": np.array([0.0, 3.0]), "strain": np.array([0.0, 5.0]), "external": np.array([0.0, 7.0]),
         "released": np.array([0.0, 0.0]), "dissipated": np.array([0.0, 0.0])}
    error = energy_balance_error(e)
    assert np.isnan(error[0])                       # nothing has happened: no scale to compare with
    assert error[1] == pytest.approx(1.0 / 8.0, abs=1e-15)   # |3 + 5 - 7| / max(7, 8), exact in binary


# --------------------------------------------------------------------------- progress
def test_progress_disabled_writes_nothing():
    stream = io.StringIO()
    bar = Progress(100, enabled=False, stream=stream, clock=FakeClock(step=1.0))
    for i in range(100):
        bar.update(i)
    bar.close()
    assert stream.getvalue() == ""


def test_progress_is_rate_limited():
    stream = io.StringIO()
    # Clock values 0 (creation), 0.125, 0.25, ... : with a 0.25 s interval every other update writes.
    bar = Progress(8, label="case", dt=1e-9, stream=stream, interval=0.25, clock=FakeClock(step=0.125))
    for i in range(1, 9):
        bar.update(i)
    bar.close()
    lines = stream.getvalue().splitlines()
    assert len(lines) == 4 + 1                         # updates at 0.125, 0.375, 0.625, 0.875, then close
    assert lines[0].startswith("case: t = 1e-09 s  12.5%")
    # The pace is measured from the first report on (what came before, e.g. a kernel compile, is not the
    # run's pace): 2 substeps in 0.25 s at the second line, 5 left -> 0.6 s.
    assert "substeps/s" not in lines[0] and "ETA" not in lines[0]
    assert "8 substeps/s" in lines[1] and "ETA 0:00:01" in lines[1]
    assert "100.0%" in lines[-1] and "ETA 0:00:00" in lines[-1]


def test_progress_on_a_terminal_rewrites_one_line():
    class Terminal(io.StringIO):
        def isatty(self):
            return True

    stream = Terminal()
    with Progress(0, stream=stream, clock=FakeClock(step=1.0)) as bar:   # unknown total: no percentage
        for i in range(1, 4):
            bar.update(10 * i, time=i * 1e-6)
    text = stream.getvalue()
    assert text.count("\r") == 4 and text.count("\n") == 1 and text.endswith("\n")
    assert "30 substeps" in text and "ETA" not in text and "t = 3e-06 s" in text
