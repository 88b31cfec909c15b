"""``icrit render``: off-screen PNGs of snapshots (quads and triangles), released couples, eroded cells."""

from __future__ import annotations

import numpy as np
import pytest
from click.testing import CliRunner

from icrit.cli import main
from icrit.model.case import load_case
from icrit.model.materials import get_material
from icrit.model.mesh import rectangle
from icrit.model.meshing import split_nodes
from icrit.results.files import ResultsWriter
from icrit.tools.render import released_nodes, render
from icrit.tools.run import run_case


def read_png(path):
    from PIL import Image

    with Image.open(path) as image:
        return np.asarray(image.convert("RGB"))


def spall_run(tmp_path, cell):
    out = tmp_path / cell
    run_case(load_case("spall", [f"mesh.cell='{cell}'", "loads.flyer.value=[150.0, 0.0]",
                                 "output.fields=['displacement', 'stress', 'tie', 'alive']", "output.snapshots=2"]),
             out, progress=False)
    return out


@pytest.mark.parametrize("cell", ["quad", "tri"])
def test_spall_snapshot_renders_to_png_of_the_asked_size(tmp_path, cell):
    folder = spall_run(tmp_path, cell)
    png = tmp_path / f"{cell}.png"
    info = render(folder, field="stress_xx", out=png, scale=20.0, size=(640, 240))
    image = read_png(png)
    assert image.shape == (240, 640, 3)
    # Not an empty picture: the body takes a band of the image in several colours.
    background = image[0, -1]
    body = np.any(image != background, axis=2)
    assert body.mean() > 0.02
    assert len(np.unique(image.reshape(-1, 3), axis=0)) > 20
    # V = 150 m/s spalls (2.6 x the threshold): released couples are shown at the last snapshot.
    assert info.n_released_nodes > 0 and info.n_eroded_cells == 0
    assert info.field == "stress_xx" and info.value_range[0] < 0 < info.value_range[1]
    # The first snapshot (t = 0): nothing moved, nothing released, a displacement of zero.
    first = render(folder, time=0.0, out=tmp_path / f"{cell}-0.png", size=(320, 160))
    assert first.index == 0 and first.n_released_nodes == 0 and first.value_range == (0.0, 0.0)
    assert read_png(tmp_path / f"{cell}-0.png").shape == (160, 320, 3)


def test_command_line_render(tmp_path):
    folder = spall_run(tmp_path, "quad")
    png = tmp_path / "cli.png"
    result = CliRunner().invoke(main, ["render", str(folder), "--field", "displacement", "--out", str(png),
                                       "--size", "500x200", "--time", "1e-9"])
    assert result.exit_code == 0, result.output
    assert "snapshot 0" in result.output                          # nearest to t = 1e-9 s is t = 0
    assert read_png(png).shape == (200, 500, 3)
    bad = CliRunner().invoke(main, ["render", str(folder), "--field", "nope"])
    assert bad.exit_code != 0 and "displacement" in bad.output     # the valid fields are listed


def test_eroded_cells_removed_and_couples_against_coincident_nodes(tmp_path):
    mesh, tie = split_nodes(rectangle(4.0, 2.0, nx=4, ny=2))
    # A snapshot at t > 0 only: the reference is "coincident nodes tied". One site split in x.
    site = int(tie[mesh.cells[0, 2]])                         # a corner of cell 0 inside the mesh
    tie_now = tie.copy()
    members = np.flatnonzero(tie == site)
    tie_now[members[members != site][0]] = members[members != site][0]   # one node leaves the set
    alive = np.ones(mesh.n_cells, dtype=bool)
    alive[[5, 6]] = False
    with ResultsWriter(tmp_path / "r", case="synthetic", case_hash="", backend="numpy", parameters={},
                       materials=[get_material("basalt")], analysis="plane_strain") as writer:
        writer.write_mesh(mesh)
        writer.snapshot(1e-6, {"displacement": np.zeros((mesh.n_nodes, 2)), "tie": tie_now, "alive": alive,
                               "stress": np.tile(np.arange(mesh.n_cells, dtype=float)[:, None], (1, 3))})
    info = render(tmp_path / "r", field="stress_yy", out=tmp_path / "e.png", size=(400, 200))
    assert info.n_eroded_cells == 2
    assert info.n_released_nodes == len(members)              # every node of the split set
    live = np.flatnonzero(alive)
    assert info.value_range == (float(live.min()), float(live.max()))   # dead cells not drawn
    assert read_png(tmp_path / "e.png").shape == (200, 400, 3)


def test_released_nodes_compares_partitions():
    reference = np.array([0, 0, 0, 3, 3, 5])
    assert released_nodes(reference, reference).tolist() == [False] * 6
    now = np.array([0, 1, 1, 3, 3, 5])
    assert released_nodes(now, reference).tolist() == [True, True, True, False, False, False]
