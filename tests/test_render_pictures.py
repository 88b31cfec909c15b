"""What the pictures of ``icrit render`` show: units, colour ranges, categories, cracks, animations."""

from __future__ import annotations

import shutil

import numpy as np
import pytest
from click.testing import CliRunner

from icrit.cli import main
from icrit.errors import InputError
from icrit.model.case import load_case
from icrit.model.materials import get_material
from icrit.model.mesh import rectangle
from icrit.model.meshing import split_nodes
from icrit.results.files import ResultsWriter
from icrit.tools.render import CATEGORIES, animate, crack_faces, render
from icrit.tools.run import run_case


def read_png(path):
    from PIL import Image

    with Image.open(path) as image:
        return np.asarray(image.convert("RGB"))


def pixels_of(image, hex_colour: str) -> int:
    rgb = np.array([int(hex_colour[i:i + 2], 16) for i in (1, 3, 5)])
    return int(np.all(image == rgb, axis=2).sum())


def has_colour(image, hex_colour: str) -> bool:
    """Whether the exact colour is in the picture (fills are exact; anti-aliased lines are not)."""
    return pixels_of(image, hex_colour) > 0


def synthetic(folder, width=4.0, cell_values=None, damage=None, snapshots=1, nx=4, apart=False):
    """A split-node nx x nx/2 grid with stored snapshots (no run needed); ``apart``: every couple
    set released (the first snapshot at t > 0, so the reference is "coincident nodes tied")."""
    mesh, tie = split_nodes(rectangle(width, 0.5 * width, nx=nx, ny=nx // 2))
    if apart:
        tie = np.arange(mesh.n_nodes)
    values = np.arange(mesh.n_cells, dtype=float) if cell_values is None else np.asarray(cell_values, float)
    with ResultsWriter(folder, case="synthetic", case_hash="", backend="numpy", parameters={},
                       materials=[get_material("basalt")], analysis="plane_strain") as writer:
        writer.write_mesh(mesh)
        for k in range(snapshots):
            fields = {"displacement": np.zeros((mesh.n_nodes, 2)), "tie": tie,
                      "stress": np.tile(values[:, None] * (k + 1), (1, 3))}
            if damage is not None:
                fields["damage"] = np.asarray(damage, dtype=np.int8)
            writer.snapshot(1e-6 * (k + apart), fields)
    return mesh, tie


@pytest.fixture(scope="module")
def spalled(tmp_path_factory):
    """A spall run at 150 m/s (2.6 x the threshold: the target cracks), with every field."""
    out = tmp_path_factory.mktemp("spall") / "run"
    run_case(load_case("spall", ["loads.flyer.value=[150.0, 0.0]", "mesh.ny=2", "output.snapshots=3",
                                 "output.fields=['displacement', 'stress', 'tie', 'alive']"]), out, progress=False)
    return out


def test_a_singular_cell_does_not_set_the_colour_range(tmp_path):
    values = np.linspace(0.0, 1.0, 200)
    values[37] = 1e9                                  # e.g. the cell at a crack tip
    synthetic(tmp_path / "r", cell_values=values, nx=20)
    clipped = render(tmp_path / "r", field="stress_xx", out=tmp_path / "c.png", size=(400, 200))
    assert clipped.value_range == (0.0, 1e9)          # the data range is reported whole
    # The 1st and 99th percentiles of the 199 ordinary values (one of 200 clipped at each end),
    # interpolated between neighbours 1/199 apart: within a step of 0.01 and 0.99.
    low, high = clipped.colour_range
    assert low == pytest.approx(0.01, abs=1 / 199) and high == pytest.approx(0.99, abs=1 / 199)
    assert clipped.unit == "MPa"
    whole = render(tmp_path / "r", field="stress_xx", out=tmp_path / "w.png", size=(400, 200), clip=0.0)
    assert whole.colour_range == (0.0, 1e9)
    given = render(tmp_path / "r", field="stress_xx", out=tmp_path / "g.png", size=(400, 200),
                   value_range=(-2.0, 2.0))
    assert given.colour_range == (-2.0, 2.0)
    with pytest.raises(InputError, match="--range"):
        render(tmp_path / "r", out=tmp_path / "x.png", value_range=(2.0, -2.0))
    with pytest.raises(InputError, match="--clip"):
        render(tmp_path / "r", out=tmp_path / "x.png", clip=60.0)


def test_axes_are_in_mm_for_a_specimen_and_in_m_for_a_crater(tmp_path, spalled):
    assert render(spalled, out=tmp_path / "s.png", size=(400, 200)).length_unit == "mm"
    synthetic(tmp_path / "big", width=20.0)
    assert render(tmp_path / "big", out=tmp_path / "b.png", size=(400, 200)).length_unit == "m"


def test_categories_are_drawn_in_their_own_colours(tmp_path):
    damage = [0, 1, 2, 0, 1, 0, 0, 2]
    synthetic(tmp_path / "r", damage=damage)
    info = render(tmp_path / "r", field="damage", out=tmp_path / "d.png", size=(600, 300), show_edges=False)
    image = read_png(tmp_path / "d.png")
    for code, (_, colour) in CATEGORIES["damage"].items():
        assert has_colour(image, colour), (code, colour)
    assert info.colour_range is None                  # categories have no colour bar


def test_cracks_are_the_opened_faces_of_the_spall(tmp_path, spalled):
    from icrit.results.files import ResultsReader

    info = render(spalled, field="stress_xx", out=tmp_path / "s.png", size=(800, 300))
    assert info.n_crack_faces > 0 and info.n_released_nodes > 0
    with ResultsReader(spalled) as reader:
        run = reader.read(fields=False)
        tie = reader.field("tie", len(reader.snapshot_times) - 1)
    faces = crack_faces(run.mesh_points, run.mesh_cells, tie, np.ones(len(run.mesh_cells), bool))
    # The couple sets split left/right (criterion on sigma_xx only): every opened face is vertical.
    x = run.mesh_points[faces][:, :, 0]
    assert len(faces) == info.n_crack_faces and np.allclose(x[:, 0], x[:, 1])
    # Each crack runs through the whole strip height (2 cells): faces come in full columns.
    columns, count = np.unique(np.round(x[:, 0] / 1e-9).astype(np.int64), return_counts=True)
    assert np.all(count == 2), count


def test_edges_can_be_hidden(tmp_path, spalled):
    with_edges = read_png(render(spalled, field="stress_xx", out=tmp_path / "e.png", size=(800, 300),
                                 show_edges=True).path)
    without = read_png(render(spalled, field="stress_xx", out=tmp_path / "n.png", size=(800, 300),
                              show_edges=False).path)
    # Grey lines over the 44 cells (about 140 edges of 10-40 pixels, anti-aliased): thousands of
    # pixels change; without edges the cells' fills meet directly.
    change = with_edges.astype(int).sum(axis=2) - without.astype(int).sum(axis=2)
    assert np.count_nonzero(change) > 2000


def test_animation_has_one_frame_per_snapshot_and_one_colour_range(tmp_path):
    from PIL import Image

    synthetic(tmp_path / "r", snapshots=3)
    info = animate(tmp_path / "r", field="stress_xx", out=tmp_path / "a.gif", size=(300, 150))
    with Image.open(tmp_path / "a.gif") as gif:
        assert gif.n_frames == 3
    # The stress grows 1x, 2x, 3x: the common range spans the last frame's values.
    assert info.frames == 3 and info.colour_range[1] > 2.0 * 7.0
    if shutil.which("ffmpeg") is None:
        with pytest.raises(InputError, match="ffmpeg"):
            animate(tmp_path / "r", out=tmp_path / "a.mp4")
    result = CliRunner().invoke(main, ["render", str(tmp_path / "r"), "--animate", "--out", str(tmp_path / "c.gif"),
                                       "--range", "0,10", "--no-edges"])
    assert result.exit_code == 0 and "3 snapshots" in result.output and "colours 0 .. 10" in result.output
    bad = CliRunner().invoke(main, ["render", str(tmp_path / "r"), "--range", "ten"])
    assert bad.exit_code != 0 and "LOW,HIGH" in bad.output


def test_every_built_in_case_keeps_fields_by_default(tmp_path):
    """A default run of any case can be rendered: each keeps snapshots of fields every backend gives
    (stress only on numpy and FreeFEM, so no default asks for it)."""
    from icrit.model.case import list_cases

    for name in list_cases():
        output = load_case(name).data["output"]
        assert output["snapshots"] > 0 and "displacement" in output["fields"], name
        assert "stress" not in output["fields"], name
    # The default spall run, as it comes: its last snapshot renders.
    run_case(load_case("spall"), tmp_path / "spall", progress=False)
    info = render(tmp_path / "spall", field="tie", out=tmp_path / "tie.png", size=(600, 200))
    assert info.n_released_nodes > 0 and info.index == 10            # output.snapshots = 10, plus t = 0


def test_the_damage_map_is_not_hidden_by_released_couples(tmp_path):
    """Over the damage categories neither dots nor crack lines are drawn (they would hide the
    damaged/fragmented distinction); over a field they are."""
    synthetic(tmp_path / "r", damage=[2] * 8, apart=True)
    field = render(tmp_path / "r", field="stress_xx", out=tmp_path / "s.png", size=(600, 300), show_edges=False)
    damage = render(tmp_path / "r", field="damage", out=tmp_path / "d.png", size=(600, 300), show_edges=False)
    assert field.n_released_nodes > 0 and field.n_crack_faces > 0 and damage.n_released_nodes > 0
    assert has_colour(read_png(tmp_path / "s.png"), "#ff0000")           # the released couples' red dots
    image = read_png(tmp_path / "d.png")
    assert not has_colour(image, "#ff0000") and has_colour(image, CATEGORIES["damage"][2][1])
