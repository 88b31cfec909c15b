"""Pictures of a solid run's fracture pattern (pyvista, off-screen) and ``icrit render`` on solid runs.

The runs are the small boxes of test_results_3d: a split-node box whose one interior x plane
opens under a homogeneous ramp, and a box whose watched cells erode. A quarter of a plate lies
in x >= 0, y >= 0: mirrored across x = 0 and y = 0 it has exactly twice and four times the faces
and cells.
"""

from __future__ import annotations

import numpy as np
import pytest
from click.testing import CliRunner
from test_numpy_backend import H
from test_results_3d import run_box

from icrit.cli import main
from icrit.errors import InputError, ResultsFileError
from icrit.tools.render import animate, fracture_pattern, mirrored, pattern_datasets, render, render_pattern_3d

pv = pytest.importorskip("pyvista")


@pytest.fixture(scope="module")
def split_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("render3d") / "split"
    run_box(out, (2, 2, 1))
    return out


@pytest.fixture(scope="module")
def eroded_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("render3d") / "eroded"
    run_box(out, (3, 1, 1), split=False, erode_cells=[0, 2])
    return out


def image(path) -> np.ndarray:
    from PIL import Image

    return np.asarray(Image.open(path).convert("RGB"), dtype=float)


def test_front_and_side_pictures_of_the_crack_surface_are_drawn(split_run, tmp_path):
    info = render_pattern_3d(split_run, out=tmp_path / "pattern.png", size=(400, 300))
    assert sorted(info.paths) == ["front", "side"] and info.n_crack_faces == 2 and info.n_eroded_cells == 0
    front, side = (image(info.paths[view]) for view in ("front", "side"))
    assert front.shape == side.shape == (300, 400, 3)
    # Not blank, and two different views.
    assert front.std() > 1.0 and side.std() > 1.0
    assert np.abs(front - side).max() > 0
    assert info.paths["front"].name == "pattern-front.png"


def test_mirroring_doubles_and_quadruples_the_crack_faces(split_run):
    quarter = fracture_pattern(split_run)
    half = fracture_pattern(split_run, mirror=("x",))
    whole = fracture_pattern(split_run, mirror=("x", "y"))
    assert (len(quarter.faces), len(half.faces), len(whole.faces)) == (2, 4, 8)
    # The rendered dataset holds them all; the mirror images lie at x = -H, the originals at H.
    cracks, eroded = pattern_datasets(whole)
    assert cracks.n_cells == 8 and eroded is None
    assert set(np.round(whole.points[whole.faces][:, :, 0].ravel() / H, 12)) == {-1.0, 1.0}
    np.testing.assert_array_equal(whole.bounds[:, :2], [[-2 * H, -2 * H], [2 * H, 2 * H]])
    # The mirror image of a face is ordered so that its normal is the mirror image of the
    # original's (a reflection alone would turn it inside out).
    def normals(points, faces):
        p = points[faces]
        return np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])

    original, image_ = normals(half.points, half.faces[:2]), normals(half.points, half.faces[2:])
    # 1e-12 of H²: round-off of the coordinates' differences (multiples of H).
    np.testing.assert_allclose(image_ * [-1, 1, 1], original, rtol=0, atol=1e-12 * H**2)


def test_eroded_cells_are_drawn_and_mirrored_the_right_way_out(eroded_run, tmp_path):
    pattern = fracture_pattern(eroded_run, mirror=("y",))
    assert len(pattern.eroded) == 4 and len(pattern.faces) == 0
    _, eroded = pattern_datasets(pattern)
    # The mirror images are hexahedra of positive volume, as the originals (signed VTK volumes).
    volumes = eroded.compute_cell_sizes(length=False, area=False)["Volume"]
    # 1e-9: round-off of the volumes of 1 mm cells in mm³ (the picture's unit).
    np.testing.assert_allclose(volumes, 1.0, rtol=1e-9)
    info = render_pattern_3d(eroded_run, out=tmp_path / "eroded.png", views=("front",), mirror=("y",),
                             size=(300, 200))
    assert info.paths == {"front": tmp_path / "eroded.png"} and info.n_eroded_cells == 4
    assert image(tmp_path / "eroded.png").std() > 1.0


def test_eroded_cells_carry_the_time_of_their_kill_event(eroded_run):
    from icrit.results.files import read_results

    pattern = fracture_pattern(eroded_run, mirror=("y",))
    events = read_results(eroded_run, fields=False).events
    kills = events["kind"] == "kill"
    at = dict(zip(events["index"][kills].tolist(), events["time"][kills].tolist(), strict=True))
    quarter = fracture_pattern(eroded_run)
    run = read_results(eroded_run, fields=False)
    cell_of = {tuple(run.mesh_cells[c]): c for c in at}
    # Each eroded cell's time is its kill event's, and its mirror image's the same.
    assert [at[cell_of[tuple(cell)]] for cell in quarter.eroded] == quarter.eroded_time.tolist()
    assert pattern.eroded_time.tolist() == quarter.eroded_time.tolist() * 2
    _, eroded = pattern_datasets(pattern)
    np.testing.assert_allclose(eroded.cell_data["eroded at"], pattern.eroded_time * 1e6, rtol=1e-15)


def test_mirroring_a_model_that_spans_the_plane_is_refused(split_run):
    pattern = fracture_pattern(split_run, mirror=("x",))
    with pytest.raises(InputError, match="one side of x = 0"):
        mirrored(pattern, "x")
    with pytest.raises(InputError, match="--mirror"):
        fracture_pattern(split_run, mirror=("z",))
    with pytest.raises(InputError, match="--view"):
        render_pattern_3d(split_run, views=("top",))
    # An animation of fields refuses a solid run, naming what draws it.
    with pytest.raises(ResultsFileError, match="render_pattern_3d"):
        animate(split_run)


def test_render_draws_a_solid_run_as_its_pattern_from_the_front(split_run, tmp_path):
    """What reports and studies call for a run's picture: the front view of a solid run."""
    info = render(split_run, field="alive", out=tmp_path / "front.png", size=(300, 200))
    assert info.path == tmp_path / "front.png" and info.field == "fracture pattern"
    assert (info.n_crack_faces, info.n_eroded_cells, info.index) == (2, 0, 1)
    assert info.length_unit == "mm" and image(info.path).std() > 1.0


def test_a_solid_run_without_tie_or_alive_snapshots_has_no_pattern_to_draw(tmp_path):
    from test_results_3d import writer

    from icrit.model.volume_mesh import box

    mesh = box(1.0, 1.0, 1.0, 1, 1, 1)
    with writer(tmp_path / "r") as w:
        w.write_mesh(mesh)
        w.snapshot(0.0, {"displacement": np.zeros((mesh.n_nodes, 3))})
    with pytest.raises(ResultsFileError, match="no tie or alive snapshots"):
        fracture_pattern(tmp_path / "r")


def test_icrit_render_draws_a_solid_run_as_its_fracture_pattern(split_run, tmp_path):
    out = tmp_path / "cli.png"
    result = CliRunner().invoke(main, ["render", str(split_run), "--mirror", "x,y", "--out", str(out),
                                       "--size", "320x240"])
    assert result.exit_code == 0, result.output
    for view in ("front", "side"):
        assert (tmp_path / f"cli-{view}.png").read_bytes()[:4] == b"\x89PNG"
        assert f"fracture pattern, {view}" in result.output
    assert "8 crack faces" in result.output
    refused = CliRunner().invoke(main, ["render", str(split_run), "--animate"])
    assert refused.exit_code != 0 and "--animate" in refused.output
    # A 2D run is drawn as before, and not mirrored.
    from test_results_3d import writer

    from icrit.model.mesh import rectangle

    flat = rectangle(1.0, 1.0, 2, 2)
    with writer(tmp_path / "flat", "plane_strain") as w:
        w.write_mesh(flat)
        w.snapshot(0.0, {"displacement": np.zeros((flat.n_nodes, 2))})
    refused = CliRunner().invoke(main, ["render", str(tmp_path / "flat"), "--mirror", "x"])
    assert refused.exit_code != 0 and "--mirror" in refused.output and "solid run" in refused.output
    drawn = CliRunner().invoke(main, ["render", str(tmp_path / "flat"), "--size", "200x100"])
    assert drawn.exit_code == 0 and (tmp_path / "flat" / "render-displacement-0.png").exists()
