"""The plots every report has (energies, events, probes, rule series) and the units of its figures."""

from __future__ import annotations

import json

import pytest

from icrit.model.case import load_case
from icrit.results.units import unit_of, units_of
from icrit.tools.report import write_report
from icrit.tools.run import run_case

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"

#: Figures that are texts, not quantities: no unit.
TEXTS = {"case", "backend", "status", "folder", "first_event_kind", "window_mode", "warnings"}


@pytest.fixture(scope="module")
def spall_report(tmp_path_factory):
    out = tmp_path_factory.mktemp("report") / "spall"
    run_case(load_case("spall", ["loads.flyer.value=[150.0, 0.0]"]), out, progress=False)
    write_report([out])
    return out


def test_every_run_gets_energy_event_probe_and_series_plots(spall_report):
    html = (spall_report / "report.html").read_text()
    for stem, words in (("energy-0", "Energies vs time"), ("events", "event ledger"),
                        ("probes", "probes"), ("series", "fracture rules")):
        png = spall_report / f"{stem}.png"
        assert png.read_bytes()[:8] == PNG_MAGIC, stem
        assert words in html
    assert 'src="data:image/png;base64,' in html and 'src="energy-0.png"' not in html   # self-contained


def test_every_figure_of_the_summary_has_its_unit(spall_report):
    run = json.loads((spall_report / "summary.json").read_text())["runs"][0]
    units = run["units"]
    assert set(units) == set(run) - {"units"}
    unknown = sorted(key for key, unit in units.items() if unit == "" and key not in TEXTS)
    assert not unknown, unknown
    assert units["spall_time"] == "s" and units["spall_plane"] == "m" and units["impact_speed"] == "m/s"
    assert units["peak_criterion_set"] == "Pa" and units["spall_time_relative_error"] == "1"


def test_axisymmetric_energies_and_momenta_are_per_radian():
    units = units_of({"momentum": 1.0, "impactor_mass": 2.0, "kinetic_energy": 3.0}, "axisymmetric")
    assert units == {"momentum": "N*s/rad", "impactor_mass": "kg", "kinetic_energy": "J/rad"}
    assert unit_of("a_name_no_rule_knows") == ""          # unknown, never guessed


@pytest.mark.parametrize("case, overrides, stem", [
    ("strength-rate", [], "strength_rate"),
    ("pulse-threshold", [], "pulse_threshold"),
    ("spall", [], "spall_xt-0"),                                                   # of the velocity
    ("spall", ["output.fields=['displacement', 'stress']"], "spall_xt-0"),          # of sigma_xx
    # A short growing crack (grid mesh, h = d, 34 µs: initiation at 28 µs and the first advances).
    pytest.param("ravi-chandar-knauss", ["mesh.method='grid'", "mesh.cells_per_d=1", "time.end=3.4e-5"],
                 "crack_history", marks=pytest.mark.long),        # ~8 s: meshing and running the sheet
])
def test_each_study_adds_its_own_figure(tmp_path, case, overrides, stem):
    out = tmp_path / case
    run_case(load_case(case, overrides), out, progress=False)
    write_report([out])
    png = out / f"{stem}.png"
    assert png.read_bytes()[:8] == PNG_MAGIC
    import base64

    assert base64.b64encode(png.read_bytes()).decode("ascii") in (out / "report.html").read_text()


def test_pulse_threshold_records_the_criterion_history(tmp_path):
    """criterion/largest, the largest window at every record, reaches the run's peak criterion: the
    peak is the largest over every substep, the records sample it (on the pulse's flat plateau the
    two agree to 1 %)."""
    from icrit.results.files import read_results

    out = tmp_path / "pt"
    summary = run_case(load_case("pulse-threshold"), out, progress=False)
    history = read_results(out, fields=False).series["criterion/largest"]
    assert history[0] == 0.0                                   # at rest at t = 0
    assert 0.99 * summary["peak_criterion"] <= history.max() <= summary["peak_criterion"]
