"""Mesh builders: split nodes, graded grid lines, gmsh rectangles, meshio files."""

import gmsh
import meshio
import numpy as np
import pytest

from icrit.discrete.couples import CoupleSets
from icrit.errors import InputError, SolverError
from icrit.model.materials import get_material
from icrit.model.mesh import Mesh, rectangle
from icrit.model.meshing import gmsh_rectangle, graded_coords, read_mesh, split_nodes, write_mesh
from icrit.model.problem import Problem


def assert_edges_oriented(mesh):
    """Every group edge is an edge of a cell traversed counter-clockwise (body on its left)."""
    directed = set()
    for cell in mesh.cells.tolist():
        directed.update(zip(cell, cell[1:] + cell[:1], strict=True))
    for name, edges in mesh.edge_groups.items():
        for a, b in edges.tolist():
            assert (a, b) in directed, (name, a, b)


def edge_lengths(mesh, cells):
    xy = mesh.points[mesh.cells[cells]]
    return np.hypot(*(np.roll(xy, -1, axis=1) - xy).transpose(2, 0, 1)).ravel()


def group_length(mesh, name):
    e = mesh.points[mesh.edge_groups[name]]
    return float(np.hypot(*(e[:, 1] - e[:, 0]).T).sum())


# ---------------------------------------------------------------- split_nodes
@pytest.mark.parametrize("cell_type", ["quad", "tri"])
def test_split_all_cells(cell_type):
    base = rectangle(3.0, 2.0, 3, 2, cell_type=cell_type)
    base = Mesh(base.points, base.cells, cell_type, edge_groups=base.edge_groups,
                cell_groups=base.cell_groups, node_groups={"corner": [0], "middle_row": [1, 4, 7, 10]})
    mesh, tie = split_nodes(base)
    assert mesh.n_nodes == mesh.n_cells * mesh.nodes_per_cell          # nothing shared any more
    assert len(np.unique(mesh.cells)) == mesh.n_nodes
    assert np.array_equal(tie[: base.n_nodes], np.arange(base.n_nodes))
    assert np.array_equal(mesh.points, base.points[tie])               # copies sit on their originals
    assert np.array_equal(mesh.points[: base.n_nodes], base.points)
    assert np.allclose(mesh.cell_areas(), base.cell_areas(), rtol=0, atol=0)
    # Edge groups: same geometry, the nodes of the owning cell, body on the left.
    for name, edges in base.edge_groups.items():
        assert np.array_equal(mesh.points[mesh.edge_groups[name]], base.points[edges])
    assert_edges_oriented(mesh)
    # Node groups list every copy.
    assert sorted(tie[mesh.node_groups["middle_row"]].tolist()) == sorted(
        n for n in tie.tolist() if n in (1, 4, 7, 10))
    assert np.array_equal(mesh.node_groups["corner"], np.flatnonzero(tie == 0))   # 1 quad or 2 triangles
    assert mesh.cell_groups["all"].tolist() == base.cell_groups["all"].tolist()
    problem = Problem(mesh, (get_material("basalt"),), "plane_strain", tie=tie)
    assert np.array_equal(problem.tie, tie)
    assert np.array_equal(CoupleSets(mesh, tie).tie, tie)


def test_split_a_region_keeps_the_rest_conforming():
    base = rectangle(4.0, 2.0, 4, 2)
    region = np.flatnonzero(base.centroids()[:, 0] > 2.0)           # the right half
    mesh, tie = split_nodes(base, region)
    outside = np.setdiff1d(np.arange(base.n_cells), region)
    # Cells outside the region keep their original nodes.
    assert np.array_equal(mesh.cells[outside], base.cells[outside])
    # Region cells have nodes of their own (used by no other cell).
    counts = np.bincount(mesh.cells.ravel(), minlength=mesh.n_nodes)
    assert np.all(counts[mesh.cells[region]] == 1)
    # Nodes on x = 2 belong to the left half and are copied for the right half:
    # 3 nodes on the interface; inside the right half 2x3 grid nodes, each copied per extra cell.
    interface = np.flatnonzero(np.isclose(base.points[:, 0], 2.0))
    for n in interface:
        copies = np.flatnonzero(tie == n)
        assert copies[0] == n and len(copies) == 1 + int(np.isin(base.cells[region], n).any(axis=1).sum())
    assert mesh.n_nodes == base.n_nodes + (4 * len(region) - 2 * 3)  # 3 x 2 right-half grid nodes kept once
    assert_edges_oriented(mesh)
    mask = np.zeros(base.n_cells, bool)
    mask[region] = True
    mesh_from_mask, tie_from_mask = split_nodes(base, mask)
    assert np.array_equal(mesh_from_mask.cells, mesh.cells) and np.array_equal(tie_from_mask, tie)


def test_split_rejects_bad_cells():
    with pytest.raises(InputError, match="split_nodes.cells"):
        split_nodes(rectangle(1.0, 1.0, 2, 2), [4])


# ---------------------------------------------------------------- graded_coords
def test_graded_coords_band_growth_and_ends():
    h, H, r = 0.01, 0.12, 1.15
    xs = graded_coords(0.0, 1.0, h, H, 0.3, 0.5, ratio=r)
    dx = np.diff(xs)
    assert xs[0] == 0.0 and xs[-1] == 1.0 and np.all(dx > 0)
    band = (xs[:-1] >= 0.3 - 1e-12) & (xs[1:] <= 0.5 + 1e-12)
    assert band.sum() == 20
    assert np.allclose(dx[band], h, rtol=1e-9, atol=0)             # uniform up to round-off
    assert np.any(np.isclose(xs, 0.3)) and np.any(np.isclose(xs, 0.5))
    # Outside the band: growth by about `ratio`, never beyond h_coarse. One common scale factor
    # per side fits the ends; with ~10 cells per side it stays within 10 % of 1.
    for side in (dx[~band][xs[:-1][~band] > 0.4], dx[~band][xs[:-1][~band] < 0.4][::-1]):
        growth = side[1:] / side[:-1]
        assert np.all(growth <= r * (1 + 1e-9)) and np.all(growth >= 1 - 1e-9)
        assert side.max() <= 1.1 * H and 0.9 * h * r <= side[0] <= 1.1 * h * r
    mesh = rectangle(0, 0, 0, 0, x_coords=xs, y_coords=graded_coords(0.0, 0.4, h, H, 0.0, 0.05, ratio=r))
    assert mesh.cell_areas().sum() == pytest.approx(0.4, rel=1e-12)


def test_graded_coords_point_band_and_errors():
    xs = graded_coords(-1.0, 1.0, 0.05, 0.2, 0.0, 0.0)
    assert np.any(xs == 0.0) and xs[0] == -1.0 and xs[-1] == 1.0
    with pytest.raises(InputError, match="ratio"):
        graded_coords(0.0, 1.0, 0.1, 0.2, 0.2, 0.4, ratio=1.0)
    with pytest.raises(InputError, match="fine_from"):
        graded_coords(0.0, 1.0, 0.1, 0.2, 0.5, 1.5)
    with pytest.raises(InputError, match="h_fine"):
        graded_coords(0.0, 1.0, 0.3, 0.2, 0.2, 0.4)


# ---------------------------------------------------------------- gmsh
def check_gmsh_mesh(mesh, width, height, cell_type):
    assert mesh.cell_type == cell_type
    assert np.all(mesh.cell_areas() > 0)
    assert mesh.cell_areas().sum() == pytest.approx(width * height, rel=1e-12)   # round-off only
    assert_edges_oriented(mesh)
    for side, length in (("bottom", width), ("top", width), ("left", height), ("right", height)):
        assert group_length(mesh, side) == pytest.approx(length, rel=1e-12)
    assert not gmsh.isInitialized()                                   # finalised after use
    if cell_type == "quad":
        xy = mesh.points[mesh.cells]
        e = np.roll(xy, -1, axis=1) - xy
        f = np.roll(e, -1, axis=1)
        assert np.all(e[..., 0] * f[..., 1] - e[..., 1] * f[..., 0] > 0)   # convex, counter-clockwise


@pytest.mark.parametrize("cell_type, quad_method", [("quad", "blossom"), ("quad", "subdivide"), ("tri", "blossom")])
def test_gmsh_box_refinement(cell_type, quad_method):
    h = 0.02
    box = (0.3, 0.0, 0.7, 0.2)
    mesh = gmsh_rectangle(1.0, 0.5, h, 0.1, refine_box=box, cell_type=cell_type, quad_method=quad_method)
    check_gmsh_mesh(mesh, 1.0, 0.5, cell_type)
    c = mesh.centroids()
    inside = (c[:, 0] > box[0] + h) & (c[:, 0] < box[2] - h) & (c[:, 1] < box[3] - h)
    assert inside.sum() > 50
    # Edge length in the fine region: within 10 % of the requested size.
    assert edge_lengths(mesh, inside).mean() == pytest.approx(h, rel=0.10)
    away = c[:, 1] > 0.4
    assert edge_lengths(mesh, away).mean() > 2 * h                  # graded: coarser away from the box


@pytest.mark.parametrize("cell_type", ["quad", "tri"])
def test_gmsh_crack_line_and_segments(cell_type):
    a, width, height, h = 0.4, 1.0, 0.5, 0.02
    mesh = gmsh_rectangle(width, height, h, 0.1, refine_line=((a, 0.0), (width, 0.0)), cell_type=cell_type,
                          segments={"crack_face": ("bottom", 0.0, a), "ligament": ("bottom", a, width)})
    check_gmsh_mesh(mesh, width, height, cell_type)
    assert group_length(mesh, "crack_face") == pytest.approx(a, rel=1e-12)
    assert group_length(mesh, "ligament") == pytest.approx(width - a, rel=1e-12)
    crack = mesh.points[mesh.edge_groups["crack_face"]]
    ligament = mesh.points[mesh.edge_groups["ligament"]]
    assert crack[..., 0].max() == pytest.approx(a, abs=1e-14) and ligament[..., 0].min() == pytest.approx(a, abs=1e-14)
    assert np.all(crack[..., 1] == 0.0) and np.all(ligament[..., 1] == 0.0)
    assert len(mesh.edge_groups["crack_face"]) + len(mesh.edge_groups["ligament"]) == len(mesh.edge_groups["bottom"])
    near = (mesh.centroids()[:, 0] > a) & (mesh.centroids()[:, 1] < 2 * h)
    assert edge_lengths(mesh, near).mean() == pytest.approx(h, rel=0.10)


def test_gmsh_interior_line_has_nodes_on_it():
    pa, pb = np.array([0.2, 0.1]), np.array([0.8, 0.4])
    mesh = gmsh_rectangle(1.0, 0.5, 0.025, 0.1, refine_line=(pa, pb))
    check_gmsh_mesh(mesh, 1.0, 0.5, "quad")
    nodes = mesh.points[mesh.node_groups["refine_line"]]
    t = pb - pa
    d = nodes - pa
    distance = np.abs(d[:, 0] * t[1] - d[:, 1] * t[0]) / np.hypot(*t)
    assert distance.max() < 1e-12                                    # on the segment to round-off
    assert len(nodes) >= np.hypot(*t) / 0.025 * 0.9                  # about one node per size_fine
    assert np.any(np.all(np.isclose(nodes, pa), axis=1)) and np.any(np.all(np.isclose(nodes, pb), axis=1))


def test_gmsh_failure_is_reported_and_gmsh_finalised(monkeypatch):
    def fail(*args, **kwargs):
        raise Exception("meshing failed on purpose")

    monkeypatch.setattr(gmsh.model.mesh, "generate", fail)
    with pytest.raises(SolverError, match="on purpose"):
        gmsh_rectangle(1.0, 1.0, 0.2)
    assert not gmsh.isInitialized()


def test_gmsh_inside_an_existing_session_leaves_it_as_it_was():
    gmsh.initialize([], readConfigFiles=False, interruptible=False)
    try:
        gmsh.option.setNumber("General.Terminal", 0)
        gmsh.option.setNumber("Mesh.Algorithm", 5)
        gmsh.model.add("mine")
        mesh = gmsh_rectangle(1.0, 1.0, 0.25)
        assert mesh.n_cells > 0 and gmsh.isInitialized()
        # gmsh.initialize makes an unnamed model; ours is gone again.
        assert sorted(gmsh.model.list()) == ["", "mine"] and gmsh.model.getCurrent() == "mine"
        assert gmsh.option.getNumber("Mesh.Algorithm") == 5
        assert gmsh.option.getNumber("Mesh.RecombineAll") == 0
    finally:
        gmsh.finalize()


def test_gmsh_bad_input():
    with pytest.raises(InputError, match="size_coarse"):
        gmsh_rectangle(1.0, 1.0, 0.1, 0.05)
    with pytest.raises(InputError, match="segments"):
        gmsh_rectangle(1.0, 1.0, 0.1, segments={"crack": ("bottom", 0.5, 1.5)})
    with pytest.raises(InputError, match="segments"):
        gmsh_rectangle(1.0, 1.0, 0.1, segments={"crack": ("front", 0.0, 0.5)})
    with pytest.raises(InputError, match="refine_line"):
        gmsh_rectangle(1.0, 1.0, 0.1, refine_line=((0.5, 0.5), (2.0, 0.5)))
    with pytest.raises(InputError, match="cell_type"):
        gmsh_rectangle(1.0, 1.0, 0.1, cell_type="hex")
    assert not gmsh.isInitialized()


# ---------------------------------------------------------------- files
def assert_same_mesh(a, b):
    assert a.cell_type == b.cell_type
    assert np.array_equal(a.points, b.points) and np.array_equal(a.cells, b.cells)
    for kind in ("edge_groups", "cell_groups", "node_groups"):
        ga, gb = getattr(a, kind), getattr(b, kind)
        assert sorted(ga) == sorted(gb), kind
        for k in ga:
            assert np.array_equal(ga[k], gb[k]), (kind, k)


@pytest.mark.parametrize("cell_type", ["quad", "tri"])
def test_gmsh_file_round_trip(tmp_path, cell_type):
    base = rectangle(3.0, 2.0, 3, 2, cell_type=cell_type)
    n = base.n_cells
    # Overlapping groups: 'all' and 'left_half' share cells, 'bottom' and 'crack' share edges.
    mesh = Mesh(base.points * [1.0, 0.5] + [0.1, -0.2], base.cells, cell_type,
                edge_groups=dict(base.edge_groups, crack=base.edge_groups["bottom"][:1]),
                cell_groups={"all": np.arange(n), "left_half": np.arange(n // 3), "last": [n - 1]},
                node_groups={"probe": [4, 7]})
    path = tmp_path / "mesh.msh"
    write_mesh(mesh, path)
    assert_same_mesh(read_mesh(path), mesh)


def test_gmsh_mesh_through_a_file(tmp_path):
    mesh = gmsh_rectangle(1.0, 0.5, 0.05, 0.2, refine_box=(0.0, 0.0, 0.3, 0.3),
                          segments={"crack_face": ("bottom", 0.0, 0.4)})
    write_mesh(mesh, tmp_path / "g.msh")
    assert_same_mesh(read_mesh(tmp_path / "g.msh"), mesh)


def test_vtu_keeps_the_geometry(tmp_path):
    mesh = rectangle(2.0, 1.0, 4, 2, cell_type="tri")
    write_mesh(mesh, tmp_path / "m.vtu")
    back = read_mesh(tmp_path / "m.vtu")
    assert np.array_equal(back.points, mesh.points) and np.array_equal(back.cells, mesh.cells)


def test_read_gmsh_own_file_with_physical_groups(tmp_path):
    # A file written by gmsh itself (MSH 4.1): one surface, a clockwise curve loop, physical names.
    path = tmp_path / "own.msh"
    gmsh.initialize([], readConfigFiles=False, interruptible=False)
    try:
        gmsh.option.setNumber("General.Terminal", 0)
        geo = gmsh.model.geo
        p = [geo.addPoint(x, y, 0.0, 0.25) for x, y in ((0, 0), (0, 1), (1, 1), (1, 0))]   # clockwise
        lines = [geo.addLine(p[i], p[(i + 1) % 4]) for i in range(4)]
        surface = geo.addPlaneSurface([geo.addCurveLoop(lines)])
        geo.synchronize()
        gmsh.model.addPhysicalGroup(1, [lines[3]], name="bottom")
        gmsh.model.addPhysicalGroup(1, [lines[3], lines[0]], name="bottom_left")
        gmsh.model.addPhysicalGroup(2, [surface], name="plate")
        gmsh.option.setNumber("Mesh.RecombineAll", 1)
        gmsh.model.mesh.generate(2)
        gmsh.write(str(path))
    finally:
        gmsh.finalize()
    mesh = read_mesh(path)
    assert mesh.cell_type == "quad" and np.all(mesh.cell_areas() > 0)
    assert mesh.cell_areas().sum() == pytest.approx(1.0, rel=1e-12)
    assert group_length(mesh, "bottom") == pytest.approx(1.0, rel=1e-12)
    assert group_length(mesh, "bottom_left") == pytest.approx(2.0, rel=1e-12)
    assert np.array_equal(mesh.cell_groups["plate"], np.arange(mesh.n_cells))
    assert_edges_oriented(mesh)


def test_read_rejects_mixed_cells_and_3d(tmp_path):
    points = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [2, 0, 0]], float)
    mixed = meshio.Mesh(points, [("quad", [[0, 1, 2, 3]]), ("triangle", [[1, 4, 2]])])
    mixed.write(tmp_path / "mixed.vtu")
    with pytest.raises(InputError, match="one cell type"):
        read_mesh(tmp_path / "mixed.vtu")
    bent = meshio.Mesh(points * [1, 1, 0] + [[0, 0, 0], [0, 0, 0], [0, 0, 0.5], [0, 0, 0], [0, 0, 0]],
                       [("quad", [[0, 1, 2, 3]])])
    bent.write(tmp_path / "bent.vtu")
    with pytest.raises(InputError, match="z varies"):
        read_mesh(tmp_path / "bent.vtu")
    with pytest.raises(InputError, match="mesh file"):
        read_mesh(tmp_path / "missing.msh")


def test_read_fixes_clockwise_cells(tmp_path):
    base = rectangle(1.0, 1.0, 2, 1, cell_type="tri")
    meshio.Mesh(base.points, [("triangle", base.cells[:, ::-1])]).write(tmp_path / "cw.vtu")
    mesh = read_mesh(tmp_path / "cw.vtu")
    assert np.all(mesh.cell_areas() > 0)
    assert np.allclose(mesh.cell_areas(), base.cell_areas(), rtol=1e-15, atol=0)


def test_a_gmsh_mesh_leaves_a_broken_pipe_an_error_not_a_silent_death(tmp_path):
    # gmsh's initialisation resets SIGPIPE to "end the process" behind Python's back; after a gmsh
    # mesh, a write to a solver that has died must still raise BrokenPipeError (which the external
    # backends report with their logs), not end the run with status 141. In a fresh process, so
    # that no earlier test has set the disposition either way.
    import subprocess
    import sys
    import textwrap

    script = textwrap.dedent("""
        import os
        from icrit.model.meshing import gmsh_rectangle
        gmsh_rectangle(1.0, 0.5, 0.25)
        read_end, write_end = os.pipe()
        os.close(read_end)
        try:
            os.write(write_end, b"x")
        except BrokenPipeError:
            print("broken pipe raised")
    """)
    # cwd: the installed package, not a source tree that happens to be the working folder.
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120, cwd=tmp_path)
    assert done.returncode == 0, (done.returncode, done.stderr[-2000:])
    assert "broken pipe raised" in done.stdout
