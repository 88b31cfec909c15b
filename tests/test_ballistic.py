"""Case pmma-ballistic: a steel cylinder onto a PMMA plate, element death, contact; icrit ballistic."""

from __future__ import annotations

import json

import numpy as np
import pytest
from click.testing import CliRunner

from icrit.cli import main
from icrit.errors import InputError
from icrit.model.case import load_case
from icrit.results.files import read_results
from icrit.setups import build_setup
from icrit.tools.ballistic import ballistic_limit
from icrit.tools.run import run_case

#: A thin plate keeps each run to a few seconds.
THIN = ["target.thickness=4e-3", "output.snapshots=0", "target.radius=20e-3"]


def _run(tmp_path, name, speed, extra=()):
    case = load_case("pmma-ballistic", THIN + [f"load.speed={speed}"] + list(extra))
    summary = run_case(case, tmp_path / name, progress=False)
    return summary, read_results(tmp_path / name, fields=False)


@pytest.fixture(scope="module")
def fast(tmp_path_factory):
    return _run(tmp_path_factory.mktemp("fast"), "run", 600.0)


@pytest.mark.long
def test_fast_impact_perforates_and_slows_down(fast):
    summary, results = fast
    assert summary["perforated"] is True
    # The plate takes momentum and energy: the residual speed is below the impact speed,
    # and the impactor's nose has passed the plate's back face.
    assert 0 < summary["residual_velocity"] < 600.0
    assert summary["final_nose_position"] < -summary["thickness"]
    assert summary["eroded_cells"] > 0
    # Contact, viscosity and erosion keep the energy books closed (round-off; the monitor's limit is 10 %).
    assert np.nanmax(results.energy_balance_error()) < 1e-9
    assert results.energy["dissipated"][-1] > 0


@pytest.mark.long
def test_impactor_velocity_history_is_recorded_and_decreasing_on_the_whole(fast):
    _, results = fast
    v = -results.series["probes/impactor_velocity"]
    # The record at t = 0 is the full-step velocity v_{-1/2} + (dt/2) a_0, and a_0 already holds
    # the contact force of the touching faces: half a substep of deceleration (measured 0.06 %).
    assert v[0] == pytest.approx(600.0, rel=1e-2) and v[0] <= 600.0
    # The plate only pushes back (contact without adhesion): the impactor never speeds up
    # beyond its start, and ends slower.
    assert v.max() <= 600.0 * (1 + 1e-9) and v[-1] < v[0]


def test_slow_impact_does_not_perforate(tmp_path):
    summary, _ = _run(tmp_path, "slow", 20.0)
    assert summary["perforated"] is False and summary["residual_velocity"] == 0.0


def test_bisection_brackets_the_limit(tmp_path):
    result = ballistic_limit("pmma-ballistic", 4e-3, 50.0, 600.0, 0.3, tmp_path / "limit", sets=THIN[1:])
    lo, hi = result["bracket"]
    by_speed = {r["speed"]: r["perforated"] for r in result["runs"]}
    # The last bracket's ends are runs that did not / did perforate, and it is as narrow as asked.
    assert by_speed[lo] is False and by_speed[hi] is True
    assert hi - lo <= 0.3 * hi
    assert lo < result["limit"] < hi


def test_ballistic_command_writes_curves_limits_and_plot(tmp_path):
    out = tmp_path / "study"
    result = CliRunner().invoke(main, ["ballistic", "--thickness", "4e-3", "--speeds", "100,600", "--tol", "0.4",
                                       "--workers", "1", "--out", str(out), "--set", "target.radius=20e-3"])
    assert result.exit_code == 0, result.output
    data = json.loads((out / "ballistic.json").read_text())
    assert len(data["curves"]) == 2 and len(data["limits"]) == 1
    assert (out / "ballistic.png").read_bytes()[:4] == b"\x89PNG"
    # The fracture pattern of the slowest perforating run, drawn from its snapshots.
    pytest.importorskip("pyvista")
    (pattern,) = data["patterns"]
    assert pattern["speed"] == data["limits"][0]["bracket"][1] and pattern["eroded_cells"] > 0
    assert (out / pattern["file"]).read_bytes()[:4] == b"\x89PNG"
    assert "ballistic limit" in result.output


@pytest.mark.parametrize("override, field", [
    ("target.thickness=0.1e-3", "target.thickness"),           # one cell of 0.28 d across: refused (> 2x off d)
    ("target.fracture_radius=0.5", "target.fracture_radius"),   # beyond the plate
    ("impactor.radius=0.05", "impactor.radius"),                # wider than the plate
])
def test_bad_geometry_is_refused_before_running(override, field):
    with pytest.raises(InputError, match=field):
        build_setup(load_case("pmma-ballistic", [override]))


def test_rigid_impactor_perforates_with_closed_energy_books(tmp_path):
    """A rigid impactor (all its nodes one site) runs through the same contact and erosion."""
    summary, results = _run(tmp_path, "rigid", 600.0, ["impactor.rigid=true"])
    assert summary["perforated"] is True
    assert np.nanmax(results.energy_balance_error()) < 1e-9
    assert np.ptp(results.series["probes/contact_force"]) > 0
