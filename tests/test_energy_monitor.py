"""The energy monitor stops a run whose energy balance breaks, naming the substep and the place."""

import numpy as np
import pytest

from icrit.errors import EnergyBalanceError, InputError
from icrit.orchestrator import EnergyMonitor


class _FakeBackend:
    """Just what the monitor reads to name the place: a velocity field and a mesh."""

    class problem:
        class mesh:
            points = np.array([[0.0, 0.0], [1.0, 2.0], [3.0, 4.0]])

    def nodal_field(self, name):
        assert name == "velocity"
        return np.array([[0.0, 0.0], [5.0, 0.0], [1.0, 1.0]])


def _record(step, kinetic, strain, external, released=0.0, dissipated=0.0):
    return {"step": step, "time": step * 1e-6,
            "energy": {"kinetic": kinetic, "strain": strain, "external": external,
                       "released": released, "dissipated": dissipated}}


def test_balanced_run_passes_and_worst_error_is_kept():
    monitor = EnergyMonitor(0.1)
    monitor.check(_record(0, 2.0, 0.0, 0.0), _FakeBackend())      # initial energy 2 J
    monitor.check(_record(1, 1.0, 1.5, 0.5), _FakeBackend())      # 2.5 = 2 + 0.5: exact
    monitor.check(_record(2, 1.0, 1.6, 0.5), _FakeBackend())      # 0.1 J off of 2.6: 3.8 %
    assert monitor.worst == pytest.approx(0.1 / 2.6, rel=1e-12)


def test_broken_balance_stops_with_step_and_fastest_node():
    monitor = EnergyMonitor(0.1)
    monitor.check(_record(0, 0.0, 0.0, 0.0), _FakeBackend())
    with pytest.raises(EnergyBalanceError) as info:
        monitor.check(_record(7, 3.0, 1.0, 1.0), _FakeBackend())  # 3 J out of nothing: error 3/4
    message = str(info.value)
    assert info.value.step == 7
    assert "substep 7" in message and "node 1 at (1, 2)" in message and "0.75" in message


def test_nan_terms_are_not_judged_and_bad_limit_refused():
    monitor = EnergyMonitor(0.1)
    monitor.check(_record(0, 1.0, 0.0, 0.0), _FakeBackend())
    monitor.check(_record(1, 5.0, 0.0, float("nan")), _FakeBackend())   # a backend without external work
    assert monitor.worst == 0.0
    with pytest.raises(InputError, match="energy_error_limit"):
        EnergyMonitor(-1.0)


def test_case_limit_stops_a_real_run(tmp_path):
    """A limit far below round-off stops the numpy run at its second record; results are kept."""
    from icrit.case import load_case
    from icrit.orchestrator import run_case
    from icrit.results import read_results
    from icrit.setups import build_setup

    case = load_case("spall", ["mesh.target_cells=14"])
    case.data["numerics"] = {"energy_error_limit": 1e-300}
    setup = build_setup(case)
    assert setup.energy_error_limit == 0.1          # the default, before the case's numerics table is read
    with pytest.raises(EnergyBalanceError, match="substep"):
        run_case(case, tmp_path / "run", progress=False)
    results = read_results(tmp_path / "run", fields=False)
    assert not results.complete and len(results.time) >= 2
