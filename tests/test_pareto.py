"""``icrit bench pareto``: run time against error over ladders of meshes, time steps and window blocks.

The quick ladder of pulse-threshold on numpy (four runs of under a second) checks what the study
writes: every point's error is the case's own relative error, recomputed here from the closed form;
the front is exactly the set of non-dominated points; the default is present and marked. The
front and knee rules are checked on synthetic points with a known answer.
"""

from __future__ import annotations

import json
import math

import pytest
from click.testing import CliRunner

from icrit.cli import main
from icrit.criterion.closed_forms import pulse_threshold
from icrit.errors import InputError
from icrit.model.case import load_case
from icrit.results.files import read_results
from icrit.tools.pareto import BACKENDS, LADDERS, ROUND_OFF, knee, pareto_front, run_pareto, rungs


@pytest.fixture(scope="module")
def quick_study(tmp_path_factory):
    out = tmp_path_factory.mktemp("pareto") / "study"
    lines = []
    study = run_pareto(out, cases=["pulse-threshold"], backends=["numpy"], quick=True, echo=lines.append)
    return out, study, lines


def test_writes_json_png_and_progress(quick_study):
    out, study, lines = quick_study
    assert json.loads((out / "pareto.json").read_text()) == json.loads(json.dumps(study, default=float))
    assert (out / "pareto.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    (record,) = study["studies"]
    assert len(lines) == len(record["points"]) == 4      # default + one rung of each kind
    assert {p["kind"] for p in record["points"]} == {"default", "mesh", "dt", "blocks"}
    for p in record["points"]:
        assert (out / "runs" / "pulse-threshold" / "numpy" / p["label"] / "results.h5").exists()


def test_default_point_is_the_case_as_shipped(quick_study):
    out, study, _ = quick_study
    (record,) = study["studies"]
    defaults = [p for p in record["points"] if p["default"]]
    assert len(defaults) == 1 and defaults[0]["overrides"] == [] and defaults[0]["label"] == "default"
    # Its run used the shipped keys: the substep of the case's own study.resolution.
    data = load_case("pulse-threshold").data
    r = read_results(out / "runs" / "pulse-threshold" / "numpy" / "default", fields=False)
    assert json.loads(r.attrs["parameters"])["study"]["resolution"] == data["study"]["resolution"]
    assert record["default"]["error"] == defaults[0]["error"]
    assert record["default"]["on_front"] == defaults[0]["on_front"]


def test_each_error_is_the_closed_form_relative_error(quick_study):
    out, study, _ = quick_study
    (record,) = study["studies"]
    for p in record["points"]:
        assert p["outcome"] == "ran"
        r = read_results(p["folder"], fields=False)
        figures = r.summary
        assert p["error"] == figures["relative_error"]
        # Recomputed from the run's own peak criterion: the threshold A sigma_c / peak (linearity)
        # against sigma_c max(1, tau/T); the same operations, so equal but for the last bit.
        data = json.loads(r.attrs["parameters"])
        pulse = data["loads"]["pull"]["history"]
        (material,) = r.materials.values()
        exact = pulse_threshold(pulse["plateau"], material.sigma_c, material.tau)
        threshold = pulse["amplitude"] * material.sigma_c / figures["peak_criterion"]
        assert p["error"] == pytest.approx(abs(threshold - exact) / exact, rel=1e-12)
        assert p["error_against"] == "closed form (relative_error)"
        assert p["wall_time_s"] == min(p["wall_time_runs"]) > 0


def test_front_is_exactly_the_non_dominated_points(quick_study):
    _, study, _ = quick_study
    (record,) = study["studies"]
    pts = record["points"]

    def beats(a, b):
        ea, eb = max(a["error"], ROUND_OFF), max(b["error"], ROUND_OFF)
        return a["wall_time_s"] <= b["wall_time_s"] and ea <= eb and (a["wall_time_s"] < b["wall_time_s"] or ea < eb)

    for p in pts:
        dominated = any(beats(q, p) for q in pts if q is not p)
        assert p["on_front"] == (not dominated), p["label"]
        assert (p["label"] in record["front"]) == p["on_front"]
    times = [next(p for p in pts if p["label"] == label)["wall_time_s"] for label in record["front"]]
    assert times == sorted(times)
    knees = [p["label"] for p in pts if p["knee"]]
    assert knees == ([record["knee"]] if record["knee"] else [])


def test_knee_is_the_point_furthest_below_the_chord():
    # In log10: (0, 0), (0.301, -1), (1, -1.301), (2, -2) on the front; the chord is y = -x, the
    # second point lies 0.699 below it and the third 0.301: the knee is the second.
    pts = [(1.0, 1.0), (3.0, 0.5), (2.0, 0.1), (10.0, 0.05), (100.0, 0.01), (50.0, 0.2)]
    front = pareto_front(pts)
    assert front == [0, 2, 3, 4]          # (3, 0.5) and (50, 0.2) are beaten by (2, 0.1)
    assert knee(pts, front) == 2


def test_knee_without_a_bend():
    # A power law (a straight line in log-log): every point on the chord, no knee.
    line = [(10.0**k, 10.0 ** (-2 * k)) for k in range(4)]
    assert knee(line, pareto_front(line)) is None
    # Two front points: no interior point, no knee; one point: itself.
    assert knee([(1.0, 0.1), (2.0, 0.01)], [0, 1]) is None
    assert knee([(1.0, 0.1), (2.0, 0.2)], pareto_front([(1.0, 0.1), (2.0, 0.2)])) == 0


def test_round_off_errors_count_as_equal():
    # Both exact but for round-off: the faster one beats the slower, whatever their last bits.
    pts = [(2.0, 3e-16), (1.0, 9e-16), (0.5, 0.2)]
    assert pareto_front(pts) == [2, 1]


def test_ladders_include_the_default_and_scale_the_counts():
    labels = [r.label for r in rungs("spall")]
    assert labels[0] == "default" and len(labels) == len(set(labels))
    # The shipped time.safety (0.5) is the default point, not a rung of its own.
    assert "time.safety=0.5" not in labels
    mesh = next(r for r in rungs("spall") if r.label == "mesh.cells_per_d=2")
    columns = load_case("spall").data["mesh"]["columns"]
    assert set(mesh.overrides) == {"mesh.cells_per_d=2"} | {f"mesh.columns.{k}={2 * n}" for k, n in columns.items()}
    assert rungs("ravi-chandar-knauss")[-1].kind == "reference"
    assert all(r.kind != "reference" for name in LADDERS if LADDERS[name].error_key for r in rungs(name))


@pytest.mark.parametrize(("option", "given", "valid"), [("cases", ["pulse-threshold", "nope"], LADDERS),
                                                        ("backends", ["getdp"], BACKENDS)])
def test_bad_names_are_refused_listing_valid_ones(tmp_path, option, given, valid):
    with pytest.raises(InputError) as info:
        run_pareto(tmp_path / "x", **{option: given})
    assert info.value.field == f"--{option}"
    assert all(name in str(info.value) for name in valid)
    assert not (tmp_path / "x").exists()
    result = CliRunner().invoke(main, ["bench", "pareto", f"--{option}", ",".join(given), "--out",
                                       str(tmp_path / "x")])
    assert result.exit_code != 0 and "Traceback" not in result.output
    assert f"--{option}" in result.output


def test_existing_study_is_refused(quick_study):
    out, _, _ = quick_study
    before = (out / "pareto.json").read_text()
    with pytest.raises(InputError, match="--overwrite"):
        run_pareto(out, cases=["pulse-threshold"], backends=["numpy"], quick=True)
    result = CliRunner().invoke(main, ["bench", "pareto", "--cases", "pulse-threshold", "--backends", "numpy",
                                       "--quick", "--out", str(out)])
    assert result.exit_code != 0 and "--overwrite" in result.output and "Traceback" not in result.output
    assert (out / "pareto.json").read_text() == before


@pytest.mark.freefem
def test_freefem_quick_point(tmp_path, freefem):
    study = run_pareto(tmp_path / "ff", cases=["strength-rate"], backends=["freefem"], quick=True)
    (record,) = study["studies"]
    default = record["points"][0]
    assert default["default"] and default["outcome"] == "ran"
    figures = read_results(default["folder"], fields=False).summary
    assert default["error"] == figures["relative_error"]
    # The homogeneous ramp is exact on FreeFEM too: the fracture time at round-off from the closed form.
    assert default["error"] < 1e-12
    assert math.isfinite(default["wall_time_s"])


def test_refused_and_failed_runs_are_recorded(tmp_path, monkeypatch):
    # A stand-in for the runs (no solver): FreeFEM refuses the case before the run, one numpy rung
    # stops on the way; the errors are made up so that the front and knee are known.
    import icrit.tools.run as run_module
    from icrit.errors import EnergyBalanceError

    calls = []
    made_up = {"default": (1.0, 0.01), "study.resolution=100": (0.5, 0.1), "study.resolution=400": (4.0, 0.008),
               "numerics.max_blocks=128": (0.9, 0.01)}

    def fake_run_case(case, folder, *, backend, **_):
        calls.append((backend, folder.name))
        if backend == "freefem":
            raise InputError("fracture.strip", "element-death", "a feature FreeFEM has")
        if folder.name not in made_up:
            raise EnergyBalanceError("the energies depart")
        t, e = made_up[folder.name]
        return {"wall_time_s": t, "relative_error": e, "dt": 1e-8, "n_substeps": 10, "cells": 4,
                "status": "complete"}

    monkeypatch.setattr(run_module, "run_case", fake_run_case)
    study = run_pareto(tmp_path / "s", cases=["pulse-threshold"], backends=["numpy", "freefem"])
    numpy_record, freefem_record = study["studies"]
    assert freefem_record["outcome"] == "refused" and "FreeFEM" in freefem_record["message"]
    assert [c for c in calls if c[0] == "freefem"] == [("freefem", "default")]     # the rest not run
    outcomes = {p["label"]: p["outcome"] for p in numpy_record["points"]}
    assert {label for label, o in outcomes.items() if o == "ran"} == set(made_up)
    assert all(o == "failed" for label, o in outcomes.items() if label not in made_up)
    # Front (0.5, 0.1), (0.9, 0.01), (4, 0.008): the 128-block window, the only interior point, lies
    # 0.69 decades of error below the chord. It beats the default (the same error, faster), with which it
    # shares cells, substeps and error: the knee is like the default.
    assert numpy_record["front"] == ["study.resolution=100", "numerics.max_blocks=128", "study.resolution=400"]
    assert numpy_record["knee"] == "numerics.max_blocks=128"
    note = numpy_record["default"]
    assert not note["on_front"] and not note["is_knee"]
    assert note["like_default"] == ["numerics.max_blocks=128"] and note["knee_like_default"]
    assert note["knee_time_ratio"] == pytest.approx(0.9) and note["knee_error_ratio"] == 1.0
    assert (tmp_path / "s" / "pareto.png").exists()
