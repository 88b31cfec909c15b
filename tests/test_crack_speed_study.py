"""``icrit study crack-speed``: a real small study, its resumption, and the input it refuses.

The study runs ravi-chandar-knauss on a coarse mesh (h = d) for 100 us, at two load levels and for
two variants; each run has one run of propagation with a steady stretch (measured: K̄_w/K_IC
2.3-4.6, the law within 10 % of the measured speed). It runs once for the whole file (a
module fixture); the other tests read its folder.
"""

from __future__ import annotations

import csv
import json

import pytest
from click.testing import CliRunner

from icrit.cli import main
from icrit.model.case import load_case
from icrit.model.materials import get_material
from icrit.results.plotting import pyplot
from icrit.tools.crack_speed_study import (
    COLUMNS,
    EXPERIMENT_LABEL,
    CrackSpeedStudy,
    parse_variant,
    run_crack_speed_study,
    study_case,
    study_figure,
    sweep_grids,
)
from icrit.tools.sweep import plan_sweep

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"

#: A fast coarse ravi-chandar-knauss run, cut at 90 us (its steady stretch ends there) and without
#: the mirror under the line (the faces close only after the pulse, at 180 us: the figures are the same,
#: checked, and the contact is a tenth of a substep's work), so that the file stays under 40 s on a
#: machine shared with other runs.
COARSE = ("mesh.cells_per_d=1", "mesh.coarse_size=0.02", "mesh.growth=1.5", "mesh.fine_length=0.008",
          "time.end=0.9e-4", "fracture.tip.mirror=false", "output.snapshots=0")
AMPLITUDES = (1.0, 2.0)
VARIANTS = ("point", "reset")


def _set_args(sets=COARSE):
    return [arg for item in sets for arg in ("--set", item)]


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    """The study, run once through the command line: (folder, click result)."""
    out = tmp_path_factory.mktemp("crack-speed") / "study"
    args = ["study", "crack-speed", "ravi-chandar-knauss", "--amplitudes", "1,2", "--variant", "point",
            "--variant", "reset", "--out", str(out), "--workers", "2", "--quiet", *_set_args()]
    result = CliRunner().invoke(main, args, catch_exceptions=False)
    assert result.exit_code == 0, result.output
    return out, result


def _csv_rows(out):
    with open(out / "crack_speed.csv", newline="") as f:
        return list(csv.DictReader(f))


# ----------------------------------------------------------------- a real study
def test_study_writes_the_table_and_the_figure(study):
    out, result = study
    assert (out / "crack_speed.png").read_bytes()[:8] == PNG_SIGNATURE
    document = json.loads((out / "crack_speed.json").read_text())
    rows = document["rows"]
    table = _csv_rows(out)
    assert list(table[0]) == list(COLUMNS) and len(table) == len(rows)
    # Every (variant, amplitude) has a run with a steady stretch on this mesh, and the csv says what the json says.
    assert {(r["variant"], r["amplitude"]) for r in rows} == {(v, a) for v in VARIANTS for a in AMPLITUDES}
    for row, line in zip(rows, table, strict=True):
        assert set(row) == set(COLUMNS)
        assert row["status"] == "complete" and row["run"] >= 1
        assert row["speed"] > 0 and row["law_speed"] > 0 and row["sif_window_mean"] > 0
        # The ratio and the fractions are the row's own numbers.
        assert row["ratio"] == pytest.approx(row["speed"] / row["law_speed"], rel=1e-12)
        assert row["sif_over_K_IC"] == pytest.approx(row["sif_window_mean"] / document["material"]["K_IC"], rel=1e-12)
        assert row["speed_over_c_R"] == pytest.approx(row["speed"] / document["material"]["c_R"], rel=1e-12)
        assert 0 < row["steady_start"] < row["steady_end"] <= 1.0e-4
        assert (out / row["point"] / "results.h5").is_file()
        assert float(line["speed"]) == pytest.approx(row["speed"], rel=1e-12) and line["variant"] == row["variant"]
        # Each variant's own law: a wrong one (the point law for reset) would be off by K̄_w/K_IC > 2.
        assert 0.8 < row["ratio"] < 1.25, row
    # A higher load, a faster crack, in each variant.
    for variant in VARIANTS:
        speeds = [r["speed"] for r in rows if r["variant"] == variant and r["run"] == 1]
        assert speeds[1] > speeds[0]
    m = get_material("homalite-100")
    material = document["material"]
    assert (material["d"], material["tau"], material["K_IC"]) == pytest.approx((m.d, m.tau, m.K_IC))
    assert material["c_R"] == pytest.approx(m.c_R("plane_stress"))
    assert set(document["laws"]) == set(VARIANTS)
    assert "(d/tau)(K/K_IC)^2" in document["laws"]["point"] and "(K/K_IC)," in document["laws"]["reset"]
    # The console table: one line per row under its header.
    lines = result.output.splitlines()
    header = next(i for i, line in enumerate(lines) if line.startswith("variant"))
    assert len([line for line in lines[header + 1:] if line.split()[0] in VARIANTS]) == len(rows)
    assert "point: 2 points: 2 run, 0 reused, 0 failed" in result.output


def test_same_command_again_reuses_every_point(study):
    out, _ = study
    before = json.loads((out / "crack_speed.json").read_text())["rows"]
    stamps = {p: p.stat().st_mtime_ns for p in out.glob("*/*/results.h5")}
    assert len(stamps) == len(AMPLITUDES) * len(VARIANTS)
    again = run_crack_speed_study("ravi-chandar-knauss", AMPLITUDES, VARIANTS, out, sets=COARSE, workers=2,
                                  progress=False)
    assert again.ran == 0 and again.reused == len(stamps) and not again.failed
    assert {p: p.stat().st_mtime_ns for p in out.glob("*/*/results.h5")} == stamps
    assert again.rows == before


def _labels(fig):
    return [[artist.get_label() for artist in ax.get_children()] for ax in fig.axes if ax.get_visible()]


def test_the_band_is_drawn_for_homalite_only(study):
    out, _ = study
    plt = pyplot()
    reused = run_crack_speed_study("ravi-chandar-knauss", AMPLITUDES, VARIANTS, out, sets=COARSE, progress=False)
    fig = study_figure(reused)
    panels = [labels for labels in _labels(fig) if "measured, run 1" in labels]
    assert len(panels) == len(VARIANTS) and all(EXPERIMENT_LABEL in labels for labels in panels)
    assert [ax.get_title() for ax in fig.axes[:2]] == [
        "point: criterion (1) as written", "reset: a variant, not criterion (1) as written\n(window reset at each "
        "new tip)"]
    plt.close(fig)
    # PMMA (no experiment band), a panel without runs: the law alone.
    empty = CrackSpeedStudy(study_case("pmma-crack-speed"), [1.0], [parse_variant("point")])
    fig = study_figure(empty)
    assert not any(EXPERIMENT_LABEL in labels for labels in _labels(fig))
    assert any(any(str(label).startswith("law: ") for label in labels) for labels in _labels(fig))
    plt.close(fig)


def test_every_load_scales_with_the_amplitude():
    # pmma-crack-speed has two loads (preload and rise): each point gives both the same scale.
    case = study_case("pmma-crack-speed")
    assert case.scale_keys == ("loads.pin.history.scale", "loads.rise.history.scale")
    points = [p for grid in sweep_grids(case.scale_keys, [0.5, 2.0]) for p in plan_sweep(case.name, grid, "x")]
    assert len(points) == 2
    for point, amplitude in zip(points, [0.5, 2.0], strict=True):
        loads = point.case.data["loads"]
        assert loads["pin"]["history"]["scale"] == loads["rise"]["history"]["scale"] == amplitude
    assert sweep_grids(("loads.face.history.scale",), [1.0, 2.0]) == [{"loads.face.history.scale": [1.0, 2.0]}]


def test_a_variant_sets_every_key_it_owns():
    case = load_case("ravi-chandar-knauss", [*COARSE, 'fracture.tip.history="reset"'])
    assert case.data["fracture"]["tip"]["history"] == "reset"
    d = get_material("homalite-100").d
    assert parse_variant("release=2").sets(["tip"], d) == ['fracture.tip.history="point"',
                                                           f"fracture.tip.release_length={2 * d!r}"]
    assert parse_variant("tip").sets(["tip"], d) == ['fracture.tip.history="tip"', "fracture.tip.release_length=0.0"]


# ----------------------------------------------------------------- bad input
BAD = [
    (["--amplitudes", "0"], "--amplitudes = '0'"),
    (["--amplitudes=-1"], "--amplitudes = '-1'"),
    (["--amplitudes", "1,nan"], "--amplitudes = 'nan'"),
    (["--amplitudes", "inf"], "--amplitudes = 'inf'"),
    (["--amplitudes", "1e999"], "--amplitudes = '1e999'"),
    (["--amplitudes", "big"], "--amplitudes = 'big'"),
    (["--amplitudes", "1,,2"], "--amplitudes = ''"),
    (["--amplitudes", "1,1.0"], "each amplitude once"),
    (["--amplitudes", "1", "--variant", "fast"], "unknown variant 'fast'; valid: point, release=K, reset, tip"),
    (["--amplitudes", "1", "--variant", "release=0"], "--variant = 'release=0'"),
    (["--amplitudes", "1", "--variant", "release=two"], "--variant = 'release=two'"),
    (["--amplitudes", "1", "--variant", "reset", "--variant", "reset"], "each variant once"),
    (["spall", "--amplitudes", "1"], "CASE = 'spall' is not allowed: expected a case with a crack that grows along "
                                     "a line: a fracture entry of kind \"crack-line\""),
    (["freund", "--amplitudes", "1"], "fracture.tip has advance = false"),
    (["--amplitudes", "1", "--set", "loads.face.history.scale=2"], "--set = 'loads.face.history.scale=2'"),
    (["--amplitudes", "1", "--set", "fracture.tip.history=tip"], "--variant sets fracture.NAME.history"),
    (["--amplitudes", "1", "--set", "mesh.nope=1"], "unknown key 'mesh.nope'"),
    # h = d here: 1.5 d is no whole number of line cells, the case's own check says so before anything runs.
    (["--amplitudes", "1", "--variant", "release=1.5"], "fracture.tip.release_length"),
]


@pytest.mark.parametrize("args, message", BAD, ids=[" ".join(a) for a, _ in BAD])
def test_bad_input_is_refused_before_anything_is_written(tmp_path, args, message):
    out = tmp_path / "study"
    command = ["study", "crack-speed", *args, "--out", str(out), "--quiet", *_set_args()[:8]]
    if args[0] in ("spall", "freund"):
        command = ["study", "crack-speed", *args, "--out", str(out), "--quiet"]
    result = CliRunner().invoke(main, command)
    assert result.exit_code != 0
    # A message, not a traceback: click's exit, the error on one line.
    assert isinstance(result.exception, SystemExit), result.exception
    assert "Traceback" not in result.output and result.output.startswith("Error: ")
    assert message in result.output, result.output
    assert not out.exists()
