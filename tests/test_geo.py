"""Meshing .geo files (icrit.model.geo): the two example geometries, units, and the refusals.

The examples are meshed at 0.5 mm with 0.2 mm in their "zone", with quads and with triangles.
"""

from __future__ import annotations

import functools
import math
import os
import tempfile
from pathlib import Path

import numpy as np
import pytest

import icrit.model.geo as geo
from icrit.errors import InputError, UnknownNameError
from icrit.model.geo import REFUSED_COMMANDS, mesh_geo, scan_geo
from icrit.model.meshing import _check_convex_quads, _GmshSession

EXAMPLES = Path(__file__).resolve().parents[1] / "cases" / "examples"
HOLE_PLATE = EXAMPLES / "hole-plate.geo"
BEND = EXAMPLES / "three-point-bend.geo"
MM = 1e-3
SIZE, ZONE_SIZE = 0.5 * MM, 0.2 * MM

#: A unit square with a physical surface, for the files of the refusal tests (line 1 is a comment,
#: the command under test goes on line 2).
SQUARE = """Point(1) = {0, 0, 0}; Point(2) = {1, 0, 0}; Point(3) = {1, 1, 0}; Point(4) = {0, 1, 0};
Line(1) = {1, 2}; Line(2) = {2, 3}; Line(3) = {3, 4}; Line(4) = {4, 1};
Curve Loop(1) = {1, 2, 3, 4}; Plane Surface(1) = {1};
Physical Surface("plate") = {1}; Physical Curve("bottom") = {1};
"""


@functools.cache
def meshed(path: Path, cell_type: str):
    return mesh_geo(path, size=SIZE, region_sizes={"zone": ZONE_SIZE}, cell_type=cell_type)


def edge_lengths(mesh, cells):
    xy = mesh.points[mesh.cells[cells]]
    return np.sqrt(((np.roll(xy, -1, axis=1) - xy) ** 2).sum(axis=-1))


def boundary_length(mesh) -> float:
    """Length of the edges that belong to one cell only; fails on an edge of three cells."""
    edges = np.stack([mesh.cells, np.roll(mesh.cells, -1, axis=1)], axis=-1).reshape(-1, 2)
    unique, counts = np.unique(np.sort(edges, axis=1), axis=0, return_counts=True)
    assert counts.max() <= 2
    ends = mesh.points[unique[counts == 1]]
    return float(np.linalg.norm(ends[:, 1] - ends[:, 0], axis=1).sum())


def write(folder: Path, name: str, text: str) -> Path:
    path = folder / name
    path.write_text(text)
    return path


# ------------------------------------------------------------------ the examples
@pytest.mark.parametrize("cell_type", ["quad", "tri"])
@pytest.mark.parametrize("path, rest", [(HOLE_PLATE, "plate"), (BEND, "beam")])
def test_example_cells_and_sizes(path, rest, cell_type):
    mesh = meshed(path, cell_type)
    assert mesh.cell_type == cell_type and mesh.cells.shape[1] == (4 if cell_type == "quad" else 3)
    assert mesh.cell_areas().min() > 0
    if cell_type == "quad":
        assert len(_check_convex_quads(mesh.points, mesh.cells)) == 0
    # Every cell is in exactly one physical surface.
    membership = np.zeros(mesh.n_cells, int)
    for cells in mesh.cell_groups.values():
        membership[cells] += 1
    assert (membership == 1).all()
    # Cell size = mean edge length of a cell. Measured medians (zone / 0.2 mm, rest / 0.5 mm):
    # hole plate quad 0.99 / 0.98, tri 0.99 / 1.00; three-point bend quad 1.00 / 0.99, tri 1.00 /
    # 1.00. gmsh's 2D algorithms aim at edges of the asked size and accept a new node when it
    # keeps the edges within about ±30 % of it, so the median is within 15 % of the size.
    zone = np.median(edge_lengths(mesh, mesh.cell_groups["zone"]).mean(axis=1)) / ZONE_SIZE
    other = np.median(edge_lengths(mesh, mesh.cell_groups[rest]).mean(axis=1)) / SIZE
    assert 0.85 < zone < 1.15, zone
    assert 0.85 < other < 1.15, other


@pytest.mark.parametrize("cell_type", ["quad", "tri"])
def test_hole_plate_groups_and_area(cell_type):
    mesh = meshed(HOLE_PLATE, cell_type)
    assert sorted(mesh.cell_groups) == ["plate", "zone"]
    assert sorted(mesh.edge_groups) == ["bottom", "hole", "left", "right", "top"]
    p = mesh.points
    for name, axis, value in [("left", 0, -10), ("right", 0, 10), ("bottom", 1, -5), ("top", 1, 5)]:
        assert np.allclose(p[mesh.nodes_of(name), axis], value * MM, rtol=0, atol=1e-15)
    r = np.hypot(*mesh.centroids()[mesh.cell_groups["zone"]].T)
    assert r.min() > 1 * MM and r.max() < 3 * MM

    # The hole is a polygon inscribed in the circle r0: its nodes lie on the circle, and the plate
    # polygon is larger than the exact plate by the circular segments cut off by its chords,
    # r0²/2 (θ - sin θ) each (θ the chord's angle), which sum to at most π r0² θmax² / 6.
    r0 = 1 * MM
    hole = mesh.edge_groups["hole"]
    assert np.allclose(np.hypot(*p[np.unique(hole)].T), r0, rtol=1e-12, atol=0)
    theta = 2 * np.arcsin(np.linalg.norm(p[hole[:, 0]] - p[hole[:, 1]], axis=1) / (2 * r0))
    assert abs(theta.sum() - 2 * math.pi) < 1e-9            # one closed polygon
    exact = 20 * MM * 10 * MM - math.pi * r0**2
    area = float(mesh.cell_areas().sum())
    segments = float(np.sum(r0**2 / 2 * (theta - np.sin(theta))))
    assert 0 < area - exact <= math.pi * r0**2 * theta.max() ** 2 / 6
    assert abs(area - exact - segments) < 1e-12 * exact      # nothing else differs
    # One conforming mesh: the annulus and the plate share the nodes of the circle r = 3 mm, and the
    # only free edges are the outline and the hole.
    shared = np.intersect1d(mesh.nodes_of("zone"), mesh.nodes_of("plate"))
    assert len(shared) > 2 * math.pi * 3 / 0.2 * 0.8
    assert np.allclose(np.hypot(*p[shared].T), 3 * MM, rtol=1e-12, atol=0)
    chords = float(np.sum(2 * r0 * np.sin(theta / 2)))
    assert boundary_length(mesh) == pytest.approx(60 * MM + chords, rel=1e-12)


@pytest.mark.parametrize("cell_type", ["quad", "tri"])
def test_three_point_bend_groups_area_and_striker(cell_type):
    mesh = meshed(BEND, cell_type)
    assert sorted(mesh.cell_groups) == ["beam", "striker", "zone"]
    assert sorted(mesh.edge_groups) == ["beam_top", "striker_face", "striker_top", "support_left",
                                        "support_right"]
    p = mesh.points
    # All straight: the area is exact to round-off (beam 40 x 10 minus the 0.5 x 3 notch, striker 4 x 6).
    assert float(mesh.cell_areas().sum()) == pytest.approx((400 - 1.5 + 24) * MM**2, rel=1e-12)
    for name, (x0, x1), y in [("support_left", (-18.5, -17.5), 0), ("support_right", (17.5, 18.5), 0),
                              ("beam_top", (-20, 20), 10), ("striker_face", (-2, 2), 10),
                              ("striker_top", (-2, 2), 16)]:
        nodes = p[mesh.nodes_of(name)]
        assert np.allclose(nodes[:, 1], y * MM, rtol=0, atol=1e-15), name
        assert nodes[:, 0].min() == pytest.approx(x0 * MM) and nodes[:, 0].max() == pytest.approx(x1 * MM)
    c = mesh.centroids()[mesh.cell_groups["zone"]]
    assert c[:, 0].min() > -3 * MM and c[:, 0].max() < 3 * MM and c[:, 1].max() < 8 * MM

    # The striker is a body of its own: no node in common with the beam, though its face lies on
    # the beam's top and its end points coincide with beam nodes.
    striker = mesh.nodes_of("striker")
    beam = np.union1d(mesh.nodes_of("beam"), mesh.nodes_of("zone"))
    assert len(np.intersect1d(striker, beam)) == 0
    for x in (-2 * MM, 2 * MM):
        at = np.flatnonzero(np.hypot(p[:, 0] - x, p[:, 1] - 10 * MM) < 1e-12)
        assert len(at) == 2 and len(np.intersect1d(at, striker)) == 1
    # Zone and beam are one conforming mesh: they share nodes, and the free edges are exactly the
    # outlines of beam (2 (40 + 10) + 2 x 3 notch faces) and striker (2 (4 + 6)).
    assert len(np.intersect1d(mesh.nodes_of("zone"), mesh.nodes_of("beam"))) > 2 * 8 / 0.2
    assert boundary_length(mesh) == pytest.approx((106 + 20) * MM, rel=1e-12)


def test_unit_scales_a_file_in_mm(tmp_path):
    text = HOLE_PLATE.read_text().replace("mm = 1e-3;", "mm = 1;")
    assert "mm = 1;" in text
    in_mm = mesh_geo(write(tmp_path, "plate-mm.geo", text), size=SIZE, region_sizes={"zone": ZONE_SIZE},
                     unit=1e-3)
    in_m = meshed(HOLE_PLATE, "quad")
    assert in_mm.points.min(axis=0) == pytest.approx([-10 * MM, -5 * MM], rel=1e-12)
    assert in_mm.points.max(axis=0) == pytest.approx([10 * MM, 5 * MM], rel=1e-12)
    assert float(in_mm.cell_areas().sum()) == pytest.approx(float(in_m.cell_areas().sum()), rel=1e-12)
    assert sorted(in_mm.edge_groups) == sorted(in_m.edge_groups)
    # Same sizes, so about the same mesh (gmsh's round-off differs between the two scales).
    assert in_mm.n_cells == pytest.approx(in_m.n_cells, rel=0.05)


def test_quad_fallback_subdivides_into_quads(monkeypatch):
    """Where blossom full-quad leaves a triangle, the mesh is made again by subdivision."""
    real = geo._surface_problems
    seen = []

    def first_attempt_fails(gmsh, cell_type):
        seen.append(gmsh.option.getNumber("Mesh.SubdivisionAlgorithm"))
        return "also triangles" if len(seen) == 1 else real(gmsh, cell_type)

    monkeypatch.setattr(geo, "_surface_problems", first_attempt_fails)
    mesh = mesh_geo(HOLE_PLATE, size=SIZE, region_sizes={"zone": ZONE_SIZE})
    assert seen == [0, 1]
    assert mesh.cell_type == "quad" and len(_check_convex_quads(mesh.points, mesh.cells)) == 0
    # Meshed at twice the sizes and split in two along each edge: the sizes asked for.
    zone = np.median(edge_lengths(mesh, mesh.cell_groups["zone"]).mean(axis=1)) / ZONE_SIZE
    assert 0.7 < zone < 1.3, zone
    hole = np.unique(mesh.edge_groups["hole"])            # split edges put their middle on the circle
    assert np.allclose(np.hypot(*mesh.points[hole].T), 1 * MM, rtol=1e-9, atol=0)


def test_triangles_from_a_file_that_recombines(tmp_path):
    path = write(tmp_path, "recombined.geo", SQUARE + "Recombine Surface{1};\n")
    mesh = mesh_geo(path, size=0.2, cell_type="tri")
    assert mesh.cell_type == "tri" and float(mesh.cell_areas().sum()) == pytest.approx(1.0)


def test_smaller_point_size_wins(tmp_path):
    path = write(tmp_path, "corner.geo", SQUARE.replace("Point(3) = {1, 1, 0};", "Point(3) = {1, 1, 0, 0.01};"))
    mesh = mesh_geo(path, size=0.2)
    # Along the curves through the point (inside the surface the fields alone set the size).
    corner = int(np.flatnonzero(np.hypot(*(mesh.points - [1.0, 1.0]).T) < 1e-12)[0])
    at_corner = np.any(mesh.cells == corner, axis=1)
    assert edge_lengths(mesh, at_corner).min() == pytest.approx(0.01, rel=0.2)
    assert edge_lengths(mesh, ~at_corner).max() > 0.15


def test_unnamed_physical_groups_are_named_by_number(tmp_path):
    path = write(tmp_path, "unnamed.geo", SQUARE + "Physical Surface(7) = {1};\nPhysical Curve(9) = {2};\n"
                 "Physical Point(11) = {3};\n")
    mesh = mesh_geo(path, size=0.5)
    assert sorted(mesh.cell_groups) == ["7", "plate"] and sorted(mesh.edge_groups) == ["9", "bottom"]
    assert mesh.points[mesh.node_groups["11"]].tolist() == [[1.0, 1.0]]


# ------------------------------------------------------------------ bad files and sizes
def test_missing_wrong_suffix_and_too_large(tmp_path):
    with pytest.raises(InputError, match="an existing .geo file") as info:
        mesh_geo(tmp_path / "none.geo", size=0.1)
    assert info.value.field == "mesh.file" and "none.geo" in str(info.value)
    with pytest.raises(InputError, match="ends in .geo"):
        mesh_geo(write(tmp_path, "plate.msh", SQUARE), size=0.1)
    big = write(tmp_path, "big.geo", SQUARE + "// padding\n" * 100_000)
    with pytest.raises(InputError, match="at most 1000000 bytes"):
        mesh_geo(big, size=0.1, field="case.geometry")


def test_no_physical_surface(tmp_path):
    text = SQUARE.replace('Physical Surface("plate") = {1};', "")
    with pytest.raises(InputError, match=r'define Physical Surface\("name"\)') as info:
        mesh_geo(write(tmp_path, "bare.geo", text), size=0.1)
    assert "bare.geo" in str(info.value) and "named groups" in str(info.value)


def test_syntax_error_carries_gmsh_message_and_leaves_gmsh_usable(tmp_path):
    path = write(tmp_path, "typo.geo", SQUARE + "Line(5) = {1, 3}\nLine(6) = {2, 4};\n")
    with pytest.raises(InputError) as info:
        mesh_geo(path, size=0.1)
    message = str(info.value)
    assert "syntax error" in message and f"'{path}', line 6" in message   # gmsh's own error line
    assert "icrit-geo-" not in message                                    # the user's path, not the copy's
    # A parse error thrown by gmsh would leave its lexer broken for the rest of the process.
    assert mesh_geo(write(tmp_path, "fine.geo", SQUARE), size=0.5).n_cells > 0


def test_gmsh_error_while_reading(tmp_path):
    path = write(tmp_path, "error.geo", SQUARE + 'Error("the part is missing");\n')
    with pytest.raises(InputError, match="gmsh can read .*the part is missing"):
        mesh_geo(path, size=0.1)


def test_3d_geometry_refused(tmp_path):
    text = 'SetFactory("OpenCASCADE");\nBox(1) = {0, 0, 0, 1, 1, 1};\nPhysical Surface("skin") = {1};\n'
    with pytest.raises(InputError, match="a 2D geometry"):
        mesh_geo(write(tmp_path, "box.geo", text), size=0.5)


def test_unknown_region_lists_the_surfaces():
    with pytest.raises(UnknownNameError, match="unknown physical surface .*'notch'; valid: plate, zone"):
        mesh_geo(HOLE_PLATE, size=SIZE, region_sizes={"notch": ZONE_SIZE})


@pytest.mark.parametrize("kwargs, field", [(dict(size=0.0), "mesh.size"), (dict(size=math.nan), "mesh.size"),
                                           (dict(size=0.1, unit=-1.0), "mesh.unit"),
                                           (dict(size=0.1, cell_type="hex"), "mesh.cell"),
                                           (dict(size=0.1, region_sizes={"plate": 0}),
                                            "mesh.region_sizes['plate']")])
def test_bad_sizes(tmp_path, kwargs, field):
    with pytest.raises(InputError) as info:
        mesh_geo(write(tmp_path, "square.geo", SQUARE), **kwargs)
    assert info.value.field == field


def test_too_many_cells_refused_before_meshing(tmp_path):
    with pytest.raises(InputError, match="raise mesh.size"):
        mesh_geo(write(tmp_path, "square.geo", SQUARE), size=1e-7)


# ------------------------------------------------------------------ a .geo file is a program
def test_gmsh_itself_runs_system(tmp_path):
    """Why the scan exists: gmsh runs a System command while it merely reads the file."""
    marker = tmp_path / "ran"
    path = write(tmp_path, "evil.geo", f'System "touch {marker}";\n')
    with _GmshSession() as session:
        session.set_number("General.AbortOnError", 0)
        session.gmsh.merge(str(path))
    assert marker.exists()


#: (the refused word, a line of .geo that uses it); {tmp} is the test's folder.
REFUSED = [
    ("System", 'System "touch {tmp}/ran";'),
    ("SystemCall", 'SystemCall "touch {tmp}/ran";'),
    ("NonBlockingSystemCall", 'NonBlockingSystemCall "touch {tmp}/ran";'),
    ("OnelabRun", 'OnelabRun("sh", "touch {tmp}/ran");'),
    ("Plugin", "Plugin(NewView).Run;"),
    ("SendToServer", 'SendToServer View[0] "localhost:1234";'),
    ("Save", 'Save "{tmp}/out.msh";'),
    ("Print", 'Print "{tmp}/out.png";'),
    ("CreateDir", 'CreateDir "{tmp}/made";'),
    ("AdaptMesh", "AdaptMesh {1} {1} {{1}};"),
    ("Merge", 'Merge "/etc/hostname";'),
    ("MergeWithBoundingBox", 'MergeWithBoundingBox "/etc/hostname";'),
    ("ShapeFromFile", 'v() = ShapeFromFile("/tmp/part.step");'),
    ("ListFromFile", 'x() = ListFromFile("/etc/hostname");'),
    ("FileExists", 'If (FileExists("/etc/shadow")) EndIf'),
    ("GetEnv", 'home = GetEnv("HOME");'),
    ("Exit", "Exit;"),
    ("Sleep", "Sleep 1000;"),
    ("StringToName", 'StringToName[StrCat("Sys", "tem")] "touch {tmp}/ran";'),
    ("S2N", 'S2N[StrCat("Sys", "tem")] "touch {tmp}/ran";'),
    ("NewModel", "NewModel;"),
    ("Homology", "Homology;"),
    ("Cohomology", "Cohomology;"),
    ("Betti", "Betti;"),
    ("General", "General.AbortOnError = 4;"),
    ("Solver", 'Solver.Executable0 = "/bin/sh";'),
    ("PostProcessing", "PostProcessing.Format = 1;"),
    ("View", 'View "v" { SP(0, 0, 0){1}; };'),
    ("DoubleClickedPointCommand", 'Geometry.DoubleClickedPointCommand = "touch {tmp}/ran";'),
    ("Printf(...) > file", 'Printf("x") > "{tmp}/out.txt";'),
    ("Printf(...) > file", 'Printf("x = %g", 1) >> "{tmp}/out.txt";'),
    ("Delete All", "Delete All;"),
    ("Delete Model", "Delete Model;"),
    ("Delete Options", "Delete Options;"),
    ("Mesh as a command", "Mesh 2;"),
    ("Include '/etc/passwd'", 'Include "/etc/passwd";'),
    ("Include '../up.geo'", 'Include "../up.geo";'),
    ("Include of something else", 'Include StrCat("pa", "rt.geo");'),
    ("System", 'x = 1e5System "touch {tmp}/ran";'),           # gmsh reads 1e5 then System
]


def test_every_refused_word_has_a_case():
    tested = {word.split("(")[0].split(" ")[0] for word, _ in REFUSED}
    assert set(REFUSED_COMMANDS) <= tested | {"DoubleClickedPointCommand"}


@pytest.mark.parametrize("word, line", REFUSED, ids=[f"{i}-{w}" for i, (w, _) in enumerate(REFUSED)])
def test_refused_command(tmp_path, word, line):
    path = write(tmp_path, "case.geo", "// a plate\n" + line.replace("{tmp}", str(tmp_path)) + "\n" + SQUARE)
    with pytest.raises(InputError) as info:
        mesh_geo(path, size=0.5)
    message = str(info.value)
    assert info.value.field == "mesh.file" and str(path) in message
    assert f"line 2 has {word}" in message, message
    assert sorted(os.listdir(tmp_path)) == ["case.geo"]           # nothing ran, nothing was written


def test_refused_system_creates_nothing(tmp_path):
    marker = Path(tempfile.gettempdir()) / f"icrit-test-geo-{os.getpid()}"
    marker.unlink(missing_ok=True)
    path = write(tmp_path, "evil.geo", SQUARE + f'System "touch {marker}";\n')
    with pytest.raises(InputError, match="line 5 has System"):
        mesh_geo(path, size=0.5)
    assert not marker.exists()


@pytest.mark.parametrize("text, why", [
    ("x = 1; /* never closed\n", "never closed"),
    ('s = "never closed;\n', "never closed"),
    ('s = "' + "a" * 1001 + '"; System "x";\n', "more than 1000 bytes"),
    ('// a NUL \x00 ends this comment for gmsh\nSystem "x";\n', "control character"),
    # gmsh ends a // comment at \n only; the scan also at \r, which refuses more, never less.
    ('// a comment\r System "x";\n', "line 5 has System"),
])
def test_text_gmsh_could_read_differently(tmp_path, text, why):
    with pytest.raises(InputError, match=why):
        scan_geo(write(tmp_path, "odd.geo", SQUARE + text))


def test_words_in_comments_strings_and_names_are_fine(tmp_path):
    text = SQUARE + """// System "touch x"; Save "x"; Exit;
/* Merge "x"; Include "/etc/passwd";
   Printf("x") > "y"; */
Printf("System Save Exit Merge");
Systematic = 1; SaveThis = 2; Exited = Systematic + SaveThis;
Mesh.Algorithm = 6; Mesh.SaveAll = 1; Mesh.ElementOrder = 2;
Printf("%g", Exited);
"""
    mesh = mesh_geo(write(tmp_path, "fine.geo", text), size=0.25)
    # icrit's own options win over the file's: first order, only the physical surfaces.
    assert mesh.cell_type == "quad" and sorted(mesh.cell_groups) == ["plate"]


def test_include_of_a_plain_file_is_scanned(tmp_path):
    write(tmp_path, "part.geo", SQUARE)
    main = write(tmp_path, "main.geo", '// the square comes from part.geo\nInclude "part.geo";\n')
    mesh = mesh_geo(main, size=0.25)
    assert sorted(mesh.cell_groups) == ["plate"] and float(mesh.cell_areas().sum()) == pytest.approx(1.0)
    write(tmp_path, "part.geo", SQUARE + 'System "touch x";\n')
    with pytest.raises(InputError, match="part.geo line 5 has System") as info:
        mesh_geo(main, size=0.25)
    assert str(main) in str(info.value)


@pytest.mark.parametrize("files, why", [
    ({"main.geo": 'Include "main.geo";\n'}, "a second time"),
    ({"main.geo": 'Include "a.geo";\n', "a.geo": 'Include "main.geo";\n'}, "a second time"),
    ({"main.geo": 'Include "missing.geo";\n'}, "an existing file for Include 'missing.geo'"),
    ({"main.geo": 'Include ".hidden.geo";\n', ".hidden.geo": SQUARE}, "only a plain .geo file name"),
    ({"main.geo": 'Include "part.txt";\n', "part.txt": SQUARE}, "only a plain .geo file name"),
])
def test_include_refusals(tmp_path, files, why):
    for name, text in files.items():
        write(tmp_path, name, text)
    with pytest.raises(InputError, match=why):
        mesh_geo(tmp_path / "main.geo", size=0.25)


def test_include_of_a_link_out_of_the_folder(tmp_path):
    outside = write(tmp_path, "outside.geo", SQUARE)
    (tmp_path / "inner").mkdir()
    (tmp_path / "inner" / "part.geo").symlink_to(outside)
    main = write(tmp_path / "inner", "main.geo", 'Include "part.geo";\n')
    with pytest.raises(InputError, match="a symbolic link"):
        mesh_geo(main, size=0.25)


def test_nothing_written_outside_the_temporary_folder(tmp_path, monkeypatch):
    work, temporary, source = (tmp_path / name for name in ("work", "temporary", "source"))
    for folder in (work, temporary, source):
        folder.mkdir()
    path = write(source, "plate.geo", HOLE_PLATE.read_text())
    monkeypatch.chdir(work)
    monkeypatch.setattr(tempfile, "tempdir", str(temporary))
    for cell_type in ("quad", "tri"):
        mesh_geo(path, size=SIZE, region_sizes={"zone": ZONE_SIZE}, cell_type=cell_type)
    assert os.listdir(work) == [] and os.listdir(temporary) == []
    assert os.listdir(source) == ["plate.geo"]


def test_inside_a_gmsh_session_of_the_caller(tmp_path):
    """Within someone else's gmsh session: their model, options and variables come back."""
    text = SQUARE + "Mesh.Algorithm = 5;\nGeometry.Tolerance = 1e-6;\nleftover = 3;\n"
    path = write(tmp_path, "square.geo", text)
    with _GmshSession() as outer:
        gmsh = outer.gmsh
        gmsh.option.setNumber("Mesh.Algorithm", 1)
        gmsh.option.setNumber("Mesh.RecombineAll", 0)
        tolerance = gmsh.option.getNumber("Geometry.Tolerance")
        mesh = mesh_geo(path, size=0.25)
        assert gmsh.isInitialized() and gmsh.model.getCurrent() == outer.model_name
        assert gmsh.option.getNumber("Mesh.Algorithm") == 1 and gmsh.option.getNumber("Mesh.RecombineAll") == 0
        assert gmsh.option.getNumber("Geometry.Tolerance") == tolerance
        assert "leftover" not in gmsh.parser.getNames()
    assert mesh.cell_type == "quad" and float(mesh.cell_areas().sum()) == pytest.approx(1.0)


def test_non_planar_geometry_refused(tmp_path):
    text = SQUARE.replace("Plane Surface(1)", "Surface(1)").replace("Point(3) = {1, 1, 0}", "Point(3) = {1, 1, 0.5}")
    with pytest.raises(InputError, match="a plane geometry"):
        mesh_geo(write(tmp_path, "tilted.geo", text), size=0.5)


def test_opencascade_geometry(tmp_path):
    text = """SetFactory("OpenCASCADE");
Rectangle(1) = {-10, -5, 0, 20, 10};
Disk(2) = {0, 0, 0, 1};
BooleanDifference{ Surface{1}; Delete; }{ Surface{2}; Delete; }
Physical Surface("plate") = {1};
"""
    mesh = mesh_geo(write(tmp_path, "occ.geo", text), size=SIZE, unit=1e-3)
    assert mesh.cell_type == "quad" and sorted(mesh.cell_groups) == ["plate"]
    # The hole is a polygon of chords: the area exceeds the exact one by the circular segments.
    edges = np.stack([mesh.cells, np.roll(mesh.cells, -1, axis=1)], axis=-1).reshape(-1, 2)
    on_hole = np.all(np.abs(np.hypot(*mesh.points[edges].transpose(2, 0, 1)) - MM) < 1e-9 * MM, axis=1)
    chord = np.linalg.norm(np.diff(mesh.points[edges[on_hole]], axis=1)[:, 0], axis=1)
    theta = 2 * np.arcsin(chord / (2 * MM))
    assert abs(theta.sum() - 2 * math.pi) < 1e-9
    segments = float(np.sum(MM**2 / 2 * (theta - np.sin(theta))))
    assert float(mesh.cell_areas().sum()) == pytest.approx((200 - math.pi) * MM**2 + segments, rel=1e-9)


@pytest.mark.parametrize("cell_type", ["quad", "tri"])
@pytest.mark.parametrize("name, text", [
    ("bowtie", SQUARE.replace("Point(3) = {1, 1, 0}; Point(4) = {0, 1, 0};",
                              "Point(3) = {0, 1, 0}; Point(4) = {1, 1, 0};")),     # corners in the wrong order
    ("hole-through-edge", SQUARE.replace("Plane Surface(1) = {1};", "") + """Point(5) = {0.5, 0.9, 0};
Point(6) = {0.8, 0.9, 0}; Point(7) = {0.2, 0.9, 0};
Circle(5) = {6, 5, 7}; Circle(6) = {7, 5, 6}; Curve Loop(2) = {5, 6}; Plane Surface(1) = {1, 2};
"""),
])
def test_crossing_curves_refused_before_gmsh_loops(tmp_path, name, text, cell_type):
    """gmsh's 2D meshing never ends on these surfaces (checked for the bowtie: > 10 min, any algorithm)."""
    import faulthandler

    faulthandler.dump_traceback_later(120, exit=True)    # should the check fail: end, do not hang
    try:
        with pytest.raises(InputError, match="curves of surface 1 cross or touch near"):
            mesh_geo(write(tmp_path, f"{name}.geo", text), size=0.1, cell_type=cell_type)
    finally:
        faulthandler.cancel_dump_traceback_later()


def test_first_crossing():
    xy = np.array([[0, 0], [1, 1], [1, 0], [0, 1], [0.5, 0.5], [2, 0], [3, 0], [3, 0], [4, 0], [2, 1]], float)
    first = geo._first_crossing
    assert first(xy, np.array([[0, 1], [2, 3]])) is not None                # an X
    assert first(xy, np.array([[0, 1], [2, 4]])) is not None                # a T: an end on the other
    assert first(xy, np.array([[5, 6], [7, 8]])) is not None                # two nodes at one place
    assert first(xy, np.array([[5, 6], [6, 8], [8, 9], [9, 5]])) is None    # a closed loop
    assert first(xy, np.array([[0, 4], [5, 6]])) is None                    # apart
