"""The energy monitor stops a run whose energy balance breaks, or whose physical energies stop
meaning anything, naming the substep, the quantity and the place; and the energies it judges."""

import numpy as np
import pytest

from icrit.errors import EnergyBalanceError, InputError
from icrit.run.orchestrator import EnergyMonitor


class _FakeBackend:
    """Just what the monitor reads to name the place: velocity and acceleration fields and a mesh."""

    class problem:
        class mesh:
            points = np.array([[0.0, 0.0], [1.0, 2.0], [3.0, 4.0]])

    def nodal_field(self, name):
        fields = {"velocity": [[0.0, 0.0], [5.0, 0.0], [1.0, 1.0]],
                  "acceleration": [[0.0, 0.0], [1.0, 0.0], [0.0, 7.0]]}
        return np.array(fields[name])


def _record(step, kinetic, strain, external, released=0.0, dissipated=0.0, **conserved):
    """A record; ``conserved=`` adds the conserved energy (without it kinetic + strain is taken)."""
    return {"step": step, "time": step * 1e-6,
            "energy": {"kinetic": kinetic, "strain": strain, "external": external,
                       "released": released, "dissipated": dissipated, **conserved}}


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
    # A backend without external work books NaN from the start: the balance is not judged.
    # (Before the conserved series this test gave 0 J at t = 0 and NaN later; a term booked at
    # t = 0 that turns NaN is now a failure, see the next test.)
    nan = float("nan")
    monitor = EnergyMonitor(0.1)
    monitor.check(_record(0, 1.0, 0.0, nan), _FakeBackend())
    monitor.check(_record(1, 5.0, 0.0, nan), _FakeBackend())
    assert monitor.worst == 0.0
    # FreeFEM books no physical kinetic energy: NaN throughout, the conserved balance is still judged.
    monitor = EnergyMonitor(0.1)
    monitor.check(_record(0, nan, 0.0, 0.0, conserved=2.0), _FakeBackend())
    monitor.check(_record(1, nan, 1.0, 0.0, conserved=2.0), _FakeBackend())
    # 1 J out of nothing, over the 3 J now held (more than the 2 J supplied): 1/3.
    with pytest.raises(EnergyBalanceError, match="energy balance error 0.333 of the conserved energy"):
        monitor.check(_record(2, nan, 1.0, 0.0, conserved=3.0), _FakeBackend())
    with pytest.raises(InputError, match="energy_error_limit"):
        EnergyMonitor(-1.0)


def test_a_term_booked_at_start_that_turns_non_finite_stops_the_run():
    monitor = EnergyMonitor(0.1)
    monitor.check(_record(0, 2.0, 0.0, 0.0, conserved=2.0), _FakeBackend())
    with pytest.raises(EnergyBalanceError, match="strain energy became non-finite at substep 3") as info:
        monitor.check(_record(3, 2.0, float("inf"), 0.0, conserved=2.0), _FakeBackend())
    assert "time.safety" in str(info.value) and info.value.step == 3


def test_physical_energies_away_from_the_conserved_one_stop_the_run():
    """The conserved balance exact, the physical energies 20 % above it: modes near the limit."""
    monitor = EnergyMonitor(0.1)
    monitor.check(_record(0, 2.0, 0.0, 0.0, conserved=2.0), _FakeBackend())
    monitor.check(_record(1, 1.5, 0.6, 0.0, conserved=2.0), _FakeBackend())       # 0.1 J of 2 J: 5 %
    assert monitor.worst == 0.0 and monitor.worst_gap == pytest.approx(0.05, rel=1e-12)
    with pytest.raises(EnergyBalanceError) as info:
        monitor.check(_record(9, 1.0, 1.4, 0.0, conserved=2.0), _FakeBackend())   # 0.4 J of 2 J: 20 %
    message = str(info.value)
    assert info.value.step == 9 and "substep 9" in message
    assert "physical energies (kinetic + strain) depart from the conserved energy by 0.2" in message
    # The place: where the acceleration (the unresolved motion) is largest; the remedy: the step.
    assert "node of largest acceleration 2 at (3, 4)" in message and "time.safety" in message


def test_departure_present_at_start_is_subtracted():
    """A load acting from t = 0: the leapfrog books G₀ = Δt²/8 Σ m a₀² less work and conserved
    energy at t = 0 while the body is at rest (kinetic = strain = 0); the physical energies'
    balance counts from there."""
    monitor = EnergyMonitor(0.1)
    monitor.check(_record(0, 0.0, 0.0, -0.5, conserved=-0.5), _FakeBackend())      # G₀ = 0.5 J
    # 10 J in play, the front still carrying G₀: 0 % net ...
    monitor.check(_record(1, 6.0, 4.5, 10.0, conserved=10.0), _FakeBackend())
    assert monitor.worst == 0.0 and monitor.worst_gap == 0.0
    # ... and 1.5 J more than that is 15 % of it: stopped.
    with pytest.raises(EnergyBalanceError, match="depart from the conserved energy by 0.15"):
        monitor.check(_record(2, 6.0, 6.0, 10.0, conserved=10.0), _FakeBackend())


def test_physical_energies_are_judged_from_the_first_record_within_the_limit():
    """The onset of a load is resolved by no step (pulse-threshold: 15 % after its first substep,
    measured): the records before the first one within the limit are not judged; from then on
    a departure beyond it means the physical energies have become meaningless."""
    monitor = EnergyMonitor(0.1)
    monitor.check(_record(0, 0.0, 0.0, 0.0, conserved=0.0), _FakeBackend())
    monitor.check(_record(1, 1.0, 0.3, 1.0, conserved=1.0), _FakeBackend())       # 30 %: the onset
    monitor.check(_record(2, 2.0, 2.2, 4.0, conserved=4.0), _FakeBackend())       # 5 %: resolved
    assert monitor.worst_gap == pytest.approx(0.05, rel=1e-12)
    with pytest.raises(EnergyBalanceError, match="substep 3"):
        monitor.check(_record(3, 2.0, 2.5, 4.0, conserved=4.0), _FakeBackend())   # 12.5 %


def test_negative_physical_energy_stops_the_run():
    """The half-step product the leapfrog conserves, reported as kinetic energy, goes negative near
    the limit (the spall case once reported -92 J): a physical energy is never negative."""
    monitor = EnergyMonitor(0.1)
    monitor.check(_record(0, 2.0, 0.0, 0.0, conserved=2.0), _FakeBackend())
    with pytest.raises(EnergyBalanceError, match="the kinetic energy -92 J is negative") as info:
        monitor.check(_record(5, -92.0, 94.0, 0.0, conserved=2.0), _FakeBackend())
    assert "substep 5" in str(info.value)


def test_case_limit_stops_a_real_run(tmp_path):
    """A limit far below round-off stops the numpy run at its second record; results are kept."""
    from icrit.model.case import load_case
    from icrit.results.files import read_results
    from icrit.setups import build_setup
    from icrit.tools.run import run_case

    case = load_case("spall", ["mesh.columns.target=14"])
    case.data["numerics"]["energy_error_limit"] = 1e-300
    setup = build_setup(case)
    assert setup.energy_error_limit == 0.1          # the default, before the case's numerics table is read
    with pytest.raises(EnergyBalanceError, match="substep"):
        run_case(case, tmp_path / "run", progress=False)
    results = read_results(tmp_path / "run", fields=False)
    assert not results.complete and len(results.time) >= 2


# ----------------------------------------------------------------- real runs
def test_spall_default_energies_are_physical_and_add_up_to_the_impact(tmp_path):
    """Kinetic ½vᵀMv (full-step velocity) and strain ½uᵀKu never negative; their sum is the impact
    energy up to the physical-energy departure the monitor bounds; the conserved series balances
    to round-off."""
    from icrit.discrete.energy import energy_balance_error
    from icrit.model.case import load_case
    from icrit.model.materials import get_material
    from icrit.results.files import read_results
    from icrit.run.orchestrator import ENERGY_ERROR_LIMIT
    from icrit.tools.run import run_case

    case = load_case("spall")
    run_case(case, tmp_path / "run", progress=False)
    r = read_results(tmp_path / "run", fields=False)
    assert r.complete
    e = r.energy
    m = get_material(case.data["materials"]["plate"]["name"])
    n_f, ny = case.data["mesh"]["columns"]["flyer"], case.data["mesh"]["ny"]
    V = case.data["loads"]["flyer"]["value"][0]
    impact = 0.5 * m.rho * (n_f * m.d) * (ny * m.d) * V**2            # ½ m V², per unit thickness
    # The flyer and the target share the interface sites at t = 0, which start at the mass-weighted
    # mean V/2: of the flyer's lumped mass M, M/(2 n_f) sits there with as much target mass, so the
    # discrete impact energy is ½V²(M - M/(2 n_f)) + ½(M/n_f)(V/2)² = ½MV²(1 - 1/(4 n_f)), exactly.
    held = impact * (1 - 1 / (4 * n_f))
    # Same sum over the same masses: round-off.
    assert e["conserved"][0] == pytest.approx(held, rel=1e-12)
    assert e["kinetic"][0] == pytest.approx(held, rel=1e-12)
    # A sum of squares with positive masses: never negative, exactly.
    assert np.all(e["kinetic"] >= 0.0)
    # u·Ku over cells: at most round-off below zero (cells moving rigidly), 1e-12 of the energy.
    assert np.all(e["strain"] >= -1e-12 * held)
    # No loads, no viscosity, splits carry u and v over: nothing enters or leaves the mesh but
    # round-off (the released energy of a split is the round-off of the re-evaluation).
    assert np.max(np.abs(e["external"])) == 0.0 and np.max(np.abs(e["released"])) <= 1e-12 * held
    # The conserved energy balances to round-off (measured 1e-14).
    assert np.nanmax(energy_balance_error(e)) <= 1e-12
    # kinetic + strain = conserved + Δt²/8 aᵀMa: never below the impact energy held (to round-off),
    # and above it by no more than the monitor lets the physical energies depart from the conserved
    # one (numerics.energy_error_limit of the 2.09 J in play; measured 3.1 % at the default 0.5,
    # in the cells cut free at the spall).
    physical = e["kinetic"] + e["strain"]
    assert np.all(physical >= held * (1 - 1e-12))
    assert np.all(physical <= held * (1 + ENERGY_ERROR_LIMIT))
    # Against the continuum ½mV²: the 1/(4 n_f) of the shared sites at t = 0, and that departure.
    assert np.all(np.abs(physical / impact - 1) <= 1 / (4 * n_f) + ENERGY_ERROR_LIMIT)


def test_spall_at_the_old_default_step_is_stopped_after_the_spall(tmp_path):
    """At 0.999 of the stability limit the cells cut free at the spall ring in the mesh's highest
    mode: their strain energy swelled to 94 J from a 2.09 J impact (the kinetic energy reported as
    the leapfrog product was -92 J) while the conserved energy balanced to 1e-14. The monitor
    stops the run at the first record whose physical energies depart by more than 10 %."""
    from icrit.errors import EnergyBalanceError
    from icrit.model.case import load_case
    from icrit.results.files import read_results
    from icrit.tools.run import run_case

    with pytest.raises(EnergyBalanceError) as info:
        run_case(load_case("spall", ["time.safety=0.999"]), tmp_path / "run", progress=False)
    message = str(info.value)
    assert "physical energies (kinetic + strain) depart from the conserved energy" in message
    assert f"substep {info.value.step}" in message and "time.safety" in message
    r = read_results(tmp_path / "run", fields=False)
    assert not r.complete
    releases = r.events["kind"] == "release"
    # The spall itself (substep 27.6; the closed form says 27.5) is in the results, and the
    # stop comes within a substep of it.
    assert releases.any() and info.value.step - r.events["step"][releases].min() <= 1
    assert np.all(r.energy["kinetic"] >= 0.0)


def test_run_forced_above_the_stability_limit_is_stopped_by_the_monitor(tmp_path):
    """dt = 1.05 x the limit with allow_unstable: the highest modes, which the impact front excites,
    grow by |λ| = 1.9 per substep (see the numpy backend's notes); their strain energy shows in the
    physical energies long before the backend's growth check (100 x the energy) fires."""
    from icrit.errors import EnergyBalanceError
    from icrit.model.case import load_case
    from icrit.setups import build_setup
    from icrit.setups.spall import element_step_limit
    from icrit.tools.run import run_case

    limit = element_step_limit(build_setup(load_case("spall")).problem)
    case = load_case("spall", [f"time.dt={1.05 * limit!r}"])
    with pytest.raises(EnergyBalanceError) as info:
        run_case(case, tmp_path / "run", progress=False, backend_options={"allow_unstable": True})
    message = str(info.value)
    assert "physical energies" in message and "time.safety (or time.dt)" in message
    # The departure, 3 % at substep 1 (the sharp front), passes 10 % after a few factors of
    # 1.9 (measured: substep 5); the growth check alone stops it at substep 12 (measured).
    assert info.value.step <= 10
