"""``icrit bench convergence``: the history metric, the ladder, the closed-form and finest-run errors."""

from __future__ import annotations

import json

import numpy as np
import pytest
from click.testing import CliRunner

from icrit.cli import main
from icrit.errors import InputError
from icrit.results.crack_history import extension_history, history_difference
from icrit.tools.convergence import run_ladder


# ------------------------------------------------------------------ the metric
def test_history_difference_of_a_delayed_staircase():
    # n advances of size s at times t_k = t0 + k T; the other run makes each δ later (δ < T).
    n, s, t0, T, delta, t_end = 10, 2.0, 1.0, 1.0, 0.25, 20.0
    times = t0 + T * np.arange(n)
    reference = extension_history(times, s * (1 + np.arange(n)), 0.0)
    late = extension_history(times + delta, s * (1 + np.arange(n)), 0.0)
    # Area between the curves: n steps of height s over δ; area under the reference:
    # Σ_k s (k+1) T over the steps, plus the final extension n s until t_end.
    between = n * s * delta
    under = sum(s * (k + 1) * T for k in range(n - 1)) + n * s * (t_end - times[-1])
    assert history_difference(late, reference, t_end) == pytest.approx(between / under, rel=1e-12)
    assert history_difference(reference, reference, t_end) == 0.0
    # Units do not matter: the same in mm as in m.
    scaled = (late[0], 1e3 * late[1]), (reference[0], 1e3 * reference[1])
    assert history_difference(*scaled, t_end) == pytest.approx(between / under, rel=1e-12)
    with pytest.raises(InputError):
        history_difference(late, reference, 0.0)


# ------------------------------------------------------------------ ladders
def test_ladder_on_a_closed_form_case(tmp_path):
    study = run_ladder("freund", tmp_path / "study", levels=(1, 2), safeties=(0.9, 0.45),
                       overrides=["study.size=0.005", "loads.face.history.amplitude=70e6"])
    rows = study["rows"]
    assert [(r["kind"], r["cells_per_d"], r["safety"]) for r in rows] == [("mesh", 1, 0.9), ("mesh", 2, 0.9),
                                                                          ("dt", 1, 0.45)]
    # The error is the case's closed-form comparison (time to fracture by (3)): below the
    # 2 % asked of it on every rung (measured 0.24 %, 0.10 %, 0.24 %).
    assert all(r["error_against"] == "closed form (relative_error_K)" for r in rows)
    assert all(0 <= r["error"] < 0.02 for r in rows)
    assert rows[1]["error"] < rows[0]["error"]              # the finer mesh is closer
    assert rows[2]["dt"] == pytest.approx(0.5 * rows[0]["dt"])
    for name in ("convergence.json", "convergence.md", "convergence.png"):
        assert (tmp_path / "study" / name).stat().st_size > 0
    assert json.loads((tmp_path / "study" / "convergence.json").read_text())["case"] == "freund"
    table = (tmp_path / "study" / "convergence.md").read_text()
    assert table.count("\n| mesh ") == 2 and table.count("\n| dt ") == 1


@pytest.mark.slow
def test_ladder_on_a_growing_crack_uses_the_finest_run(tmp_path):
    # A short, coarse ladder of the Ravi-Chandar-Knauss case (initiation and the first ~30 d).
    # About 20-35 s: slow, run by .ci/run after the default suite; the default suite keeps the
    # ladder's fast tests (freund above, the command below).
    overrides = ["mesh.coarse_size=0.01", "mesh.growth=1.3", "mesh.fine_length=0.004", "time.end=6e-5"]
    study = run_ladder("ravi-chandar-knauss", tmp_path / "study", levels=(1, 2), safeties=(0.9, 0.45),
                       dt_level=1, overrides=overrides)
    rows = {(r["kind"], r["cells_per_d"]): r for r in study["rows"]}
    finest = rows[("mesh", 2)]
    assert finest["error"] == 0.0 and finest["error_against"].startswith("finest run")
    coarse, half_dt = rows[("mesh", 1)], rows[("dt", 1)]
    # Both coarser rungs grew a crack and differ from the finest run by a few per cent over this
    # early stretch, where one advance more or less weighs (measured 5.2 % and 5.3 %); halving the
    # step changes the history far less than halving the cells (measured 0.07 %).
    assert coarse["crack_extension"] > 10 * 6.37e-5
    assert 0 < coarse["error"] < 0.1 and 0 <= half_dt["error"] < 0.1
    assert half_dt["change"] < coarse["change"]


def test_ladder_refuses_a_mesh_read_from_a_file(tmp_path):
    """The ladder refines by mesh.cells_per_d, which a read mesh does not follow: every rung would run
    the same cells, so such a case is refused, naming the key."""
    import meshio

    from icrit.model.mesh import rectangle

    mesh = rectangle(4e-3, 1e-3, nx=8, ny=2)
    meshio.write(tmp_path / "strip.vtu", meshio.Mesh(np.column_stack([mesh.points, np.zeros(mesh.n_nodes)]),
                                                     [("quad", mesh.cells)]))
    (tmp_path / "strip.toml").write_text('[case]\nmodel = "problem"\n[mesh]\nfile = "strip.vtu"\n'
                                         '[materials.strip]\nname = "homalite-100"\n[time]\nend = 1e-6\n')
    with pytest.raises(InputError, match=r"mesh.file.*\.geo or a mesh generator"):
        run_ladder(str(tmp_path / "strip.toml"), tmp_path / "s")
    assert not (tmp_path / "s").exists()


def test_cli_convergence(tmp_path):
    result = CliRunner().invoke(main, ["bench", "convergence", "freund", "--out", str(tmp_path / "c"), "--levels",
                                       "1", "--safeties", "0.9", "--set", "study.size=0.005",
                                       "--set", "loads.face.history.amplitude=70e6"])
    assert result.exit_code == 0, result.output
    assert "| mesh | 1 | 0.9 |" in result.output
    assert (tmp_path / "c" / "convergence.png").exists()


# ------------------------------------------------------------------ the convergence goals (slow)
@pytest.mark.slow
def test_rck_crack_length_history_converged(tmp_path):
    # The goal asked of ravi-chandar-knauss: the crack-length history changes by at most 2 %
    # between the two finest meshes (h = d/2, d/4) and between two time steps (0.9 and 0.45 of
    # the stability limit at h = d/2). Measured 1.4 % and 0.02 % (about 10 min on 2 cores).
    study = run_ladder("ravi-chandar-knauss", tmp_path / "study", levels=(2, 4), safeties=(0.9, 0.45), dt_level=2)
    rows = {(r["kind"], r["cells_per_d"]): r for r in study["rows"]}
    assert rows[("mesh", 2)]["change"] <= 0.02
    assert rows[("dt", 2)]["change"] <= 0.02


@pytest.mark.slow
def test_pmma_crack_length_history_converged(tmp_path):
    # The same 2 % for pmma-crack-speed (measured 0.8 % between the meshes, 0.4 % between the
    # time steps; about 4 min on 2 cores).
    study = run_ladder("pmma-crack-speed", tmp_path / "study", levels=(2, 4), safeties=(0.9, 0.45), dt_level=2)
    rows = {(r["kind"], r["cells_per_d"]): r for r in study["rows"]}
    assert rows[("mesh", 2)]["change"] <= 0.02
    assert rows[("dt", 2)]["change"] <= 0.02
