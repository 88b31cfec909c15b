"""``icrit report``: summary.json figures, report.html and the PNG plots, one run or several."""

from __future__ import annotations

import json

import numpy as np
import pytest
from click.testing import CliRunner

from icrit.cli import main
from icrit.model.case import load_case
from icrit.model.materials import get_material
from icrit.results.files import ResultsWriter
from icrit.tools.report import run_figures, write_report
from icrit.tools.run import run_case

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"



def embedded(png):
    """The base64 text of a PNG as the report embeds it."""
    import base64

    return base64.b64encode(png.read_bytes()).decode("ascii")

def _synthetic_growth(folder, *, step_time, pause, form=None):
    """A results file with tip advances every ``step_time`` in two runs separated by ``pause``
    (the case's ``criterion.form`` = ``form`` when given)."""
    m = get_material("homalite-100")
    d = m.d
    first = 10e-6 + step_time * np.arange(11)
    second = first[-1] + pause + step_time * np.arange(6)
    times = np.concatenate([first, second])
    x = 0.03 + d * (1 + np.arange(len(times)))
    parameters = {"criterion": {"arrest_gap": 20e-6, "speed_window": 1}}
    if form is not None:
        parameters["criterion"]["form"] = form
    with ResultsWriter(folder, case="synthetic", case_hash="", backend="numpy", parameters=parameters,
                       materials=[m], analysis="plane_stress") as w:
        for i, t in enumerate(np.arange(0.0, 120e-6, 0.5e-6)):
            tip = 0.03 + d * np.count_nonzero(times <= t)
            w.append(time=t, step=i, energy={"kinetic": 0.0, "strain": 0.0, "external": 0.0},
                     series={"crack/tip_x": tip, "crack/length": tip, "crack/sif": 1e6 * (1 + 0.1 * np.sin(t * 1e6)),
                             "probes/pressure": 3e6})
        for k, (t, xk) in enumerate(zip(times, x, strict=True)):
            w.add_event(time=float(t), step=k, x=float(xk), y=0.0, direction="tip", kind="tip-advance",
                        value=5e7, threshold=4.8e7, index=k, form="1")
    return times, d


def test_growth_figures_of_two_runs_side_by_side(tmp_path):
    times_a, d = _synthetic_growth(tmp_path / "a", step_time=1e-6, pause=40e-6)
    _synthetic_growth(tmp_path / "b", step_time=2e-6, pause=30e-6)
    result = CliRunner().invoke(main, ["report", str(tmp_path / "a"), str(tmp_path / "b"), "--out",
                                       str(tmp_path / "cmp")])
    assert result.exit_code == 0, result.output
    summary = json.loads((tmp_path / "cmp" / "summary.json").read_text())
    a, b = summary["runs"]
    # Initiation at the first advance, arrest at the last advance before the pause (> arrest_gap),
    # reinitiation at the first advance after it; mean speed = d per step time.
    assert a["initiation_time"] == pytest.approx(10e-6)
    assert a["arrest_times"] == [pytest.approx(times_a[10])]
    assert a["reinitiation_times"] == [pytest.approx(times_a[11])]
    assert a["run_mean_speeds"] == [pytest.approx(d / 1e-6), pytest.approx(d / 1e-6)]
    assert b["run_mean_speeds"] == [pytest.approx(d / 2e-6), pytest.approx(d / 2e-6)]
    c_R = get_material("homalite-100").c_R("plane_stress")
    assert a["run_mean_speeds_over_c_R"][0] == pytest.approx(d / 1e-6 / c_R)
    assert a["peak_sif"] == pytest.approx(1.1e6, rel=1e-3)
    html = (tmp_path / "cmp" / "report.html").read_text()
    assert html.count("<th>") == 4              # figure and unit columns + one column per run
    for stem in ("extension", "speed", "sif", "speed_extension", "sif_speed", "load"):
        png = tmp_path / "cmp" / f"{stem}.png"
        assert png.read_bytes()[:8] == PNG_MAGIC
        assert embedded(png) in html            # the page holds its pictures


def test_the_form_of_a_run_is_read_by_name_and_by_number(tmp_path):
    # New runs store the case's form by name, older ones by number: both read alike.
    speeds = {}
    for form in ("stress-intensity", "3", "space-time", "1"):
        _synthetic_growth(tmp_path / form, step_time=1e-6, pause=40e-6, form=form)
        speeds[form] = run_figures(tmp_path / form)["steady_speed_law"]
    assert speeds["stress-intensity"] == speeds["3"]
    assert speeds["space-time"] == speeds["1"]
    assert speeds["space-time"] != speeds["stress-intensity"]


def test_closed_form_case_reports_its_errors(tmp_path):
    out = tmp_path / "freund"
    run_case(load_case("freund", ["study.size=0.005", "loads.face.history.amplitude=70e6", "mesh.cells_per_d=1"]), out,
             progress=False)
    written = write_report([out])
    assert written == out
    figures = json.loads((out / "summary.json").read_text())["runs"][0]
    # The case's own closed-form comparison (time to fracture by (3)) ...
    assert 0 <= figures["relative_error_K"] < 0.01
    # ... and K_I(t) against the closed-form probe: within the 3 % asked of K_I(t) over the run
    # (mean error; measured 0.24 % at h = d on this mesh).
    error = figures["sif_error_vs_closed_form"]["sif_freund"]
    assert error["mean"] < 0.03
    assert (out / "report.html").exists() and (out / "sif.png").read_bytes()[:8] == PNG_MAGIC
    assert run_figures(out)["case"] == "freund"
    # The report's window mean of K_I is the causal one criterion (3) compares with K_IC: it rises
    # with Freund's K_I and meets K_IC at the run's fracture time by (3) (within the record spacing:
    # 0.5 % of K_IC here), where a centred mean over τ, clipped to the run, stayed flat.
    from icrit.results.crack_history import run_window_mean
    from icrit.results.files import read_results

    results = read_results(out, fields=False)
    k_w = run_window_mean(results)
    m = next(iter(results.materials.values()))
    assert np.all(np.diff(k_w) >= 0)
    t_f = figures["fracture_time_K"]
    assert np.interp(t_f, results.time[:len(k_w)], k_w) == pytest.approx(m.K_IC, rel=0.005)


def test_report_refuses_a_folder_without_results(tmp_path):
    (tmp_path / "empty").mkdir()
    result = CliRunner().invoke(main, ["report", str(tmp_path / "empty")])
    assert result.exit_code != 0 and "results.h5" in result.output


def test_report_embeds_pictures_of_runs_with_snapshots(tmp_path):
    """A run with field snapshots gets its last snapshot rendered into the report (off-screen)."""
    out = tmp_path / "spall"
    run_case(load_case("spall", ["mesh.columns.target=14", "output.fields=['displacement', 'tie']",
                                 "output.snapshots=2"]), out, progress=False)
    write_report([out])
    html = (out / "report.html").read_text()
    picture = out / "picture-0-displacement.png"
    assert picture.read_bytes()[:8] == PNG_MAGIC
    assert embedded(picture) in html and "released nodes" in html


@pytest.mark.long          # ~8 s of GetDP; test_growth_figures_of_two_runs_side_by_side is the fast sibling
def test_backends_side_by_side(tmp_path):
    """One case on two backends: every figure of the case's summary in both columns."""
    from conftest import require_solver

    require_solver("getdp")
    folders = []
    for backend in ("numpy", "getdp"):
        folder = tmp_path / backend
        # No snapshots: each one ends a GetDP launch, and the figures are what this compares.
        run_case(load_case("spall", ["mesh.columns.target=100", "output.snapshots=0"]), folder, backend=backend,
                 progress=False)
        folders.append(folder)
    write_report(folders, tmp_path / "cmp")
    runs = json.loads((tmp_path / "cmp" / "summary.json").read_text())["runs"]
    assert [r["backend"] for r in runs] == ["numpy", "getdp"]
    for key in ("spall_time", "spall_plane", "closed_form_spall_time", "momentum_relative_drift"):
        assert all(isinstance(r.get(key), float) for r in runs), key
    html = (tmp_path / "cmp" / "report.html").read_text()
    assert "spall_time" in html and "getdp" in html
