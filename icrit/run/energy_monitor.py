"""The energy monitor: a run stops when its energies stop meaning anything."""

from __future__ import annotations

import math

import numpy as np

from icrit.discrete.energy import energy_figures, energy_gap, initial_energy
from icrit.errors import EnergyBalanceError, IcritError, InputError


class EnergyMonitor:
    """Stops a run whose energies stop meaning anything, naming the substep, the quantity and the place.

    Every record is judged against the limit L (``numerics.energy_error_limit``), each test
    relative to the energy in play E = ``max(external + initial, conserved)``
    (:func:`icrit.discrete.energy.energy_in_play`; ``initial``: the supply at t = 0), with these rules:

    1. *Balance* (:func:`icrit.discrete.energy.energy_balance_error`): ``|conserved + released +
       dissipated − initial − external| > L·E``. The conserved energy is the form the time
       integrator conserves exactly, so a sound run holds this to round-off; beyond L the
       bookkeeping or the solver is wrong.
    2. *Physical energies* (:func:`icrit.discrete.energy.physical_energy_gap`):
       ``|(kinetic + strain − conserved) − G₀| > L·E``, G₀ that departure at t = 0 (a load
       acting from t = 0 puts Δt²/8 a₀ᵀMa₀ there at once, which the leapfrog books as external
       work): the balance of the physical energies themselves, the conserved one being exact.
       For central differences the departure is Δt²/8 aᵀMa = Σ r_m² S_m (r_m = ω_mΔt/2): it
       reaches a share L of the energy when modes near the stability limit carry the energy
       (their strain energy swells towards H_m/(1 − r_m²)), e.g. cells cut free ringing in the
       mesh's highest mode, or an unstable step; the kinetic and strain energies, and the
       stresses there, then mean nothing: lower ``time.safety`` (or ``time.dt``). The same L
       as the balance: the energies the user reads are trusted to the fraction asked for.
       The test starts at the first record within L: the onset of a load (a jump or a kink in
       time, which no step resolves: measured 15 % of the energy after the first substep of
       pulse-threshold, 11 % after two substeps of a ramp on a coarse ravi-chandar-knauss,
       both gone a few substeps later) leaves the first records unresolved, and what is judged
       is whether the physical energies *become* meaningless.
    3. *Sign and finiteness*: a kinetic or strain energy below −L·E (a physical energy is
       never negative; less than that is round-off), or any term that was booked at t = 0
       becoming NaN or infinite.

    A term NaN in the first record is not booked by the backend (e.g. FreeFEM's kinetic
    energy) and is not judged; no test is made while E <= 0 (nothing has happened yet). The
    place named is the node with the largest acceleration for rule 2 (where the unresolved
    motion is) and the fastest node otherwise: an instability or a shock that the mesh cannot
    carry shows there first.
    """

    #: The terms of a record's ``energy`` the monitor reads.
    TERMS = ("kinetic", "strain", "external", "released", "dissipated", "conserved")

    def __init__(self, limit: float | None):
        if limit is not None and not (limit > 0):
            raise InputError("numerics.energy_error_limit", limit, "a relative error > 0 (e.g. 0.1)")
        self.limit = limit
        #: Supply at t = 0 (:func:`icrit.discrete.energy.initial_energy`) and the physical energies'
        #: departure from the conserved one then; the terms booked at t = 0 (plain data, for checkpoints).
        self.initial: float | None = None
        self.initial_gap: float | None = None
        self.booked: list[str] = []
        #: Whether a record's physical energies have been within the limit yet (rule 2 starts then).
        self.armed = False
        #: Largest balance error and largest physical-energy gap seen so far.
        self.worst = 0.0
        self.worst_gap = 0.0

    def check(self, record: dict, backend) -> None:
        if self.limit is None:
            return
        e = {name: float(value) for name, value in record["energy"].items() if name in self.TERMS}
        if self.initial is None:
            self.booked = [name for name in self.TERMS if not math.isnan(e.get(name, math.nan))]
            self.initial = initial_energy(e)
            self.initial_gap = float(energy_gap(e))
        broken = [name for name in self.booked if not math.isfinite(e.get(name, math.nan))]
        if broken:
            self._stop(f"the {' and '.join(broken)} energy became non-finite {_where(record)}", record, e, backend,
                       "velocity", "the run blew up: use a smaller time.safety or time.dt")
        # One pass for the three figures (this runs at every record).
        scale, error, gap = (float(v) for v in energy_figures(e, self.initial, self.initial_gap))
        if not scale > 0:
            return
        if math.isfinite(error):
            self.worst = max(self.worst, error)
            if error > self.limit:
                self._stop(f"energy balance error {error:.3g} of the conserved energy exceeds "
                           f"numerics.energy_error_limit = {self.limit:g} {_where(record)}", record, e, backend,
                           "velocity",
                           "a sound run balances it to round-off, so the bookkeeping or the solver is wrong")
        for name in ("kinetic", "strain"):
            if e.get(name, math.nan) < -self.limit * scale:
                self._stop(f"the {name} energy {e[name]:.4g} J is negative beyond numerics.energy_error_limit = "
                           f"{self.limit:g} of the energy in play {scale:.4g} J {_where(record)}", record, e, backend,
                           "velocity", "a physical energy is never negative: the time step is too close to the "
                           "stability limit or the backend books it wrongly; use a smaller time.safety")
        if math.isfinite(gap):
            self.armed = self.armed or gap <= self.limit
            if self.armed:
                self.worst_gap = max(self.worst_gap, gap)
            if self.armed and gap > self.limit:
                self._stop(f"the physical energies (kinetic + strain) depart from the conserved energy by {gap:.3g} "
                           f"of the energy in play {scale:.4g} J, beyond numerics.energy_error_limit = "
                           f"{self.limit:g}, {_where(record)}", record, e, backend, "acceleration",
                           "modes near the stability limit carry the energy, so the kinetic and strain energies "
                           "and the stresses there mean nothing: use a smaller time.safety (or time.dt)")

    def _stop(self, what: str, record: dict, e: dict, backend, field: str, advice: str) -> None:
        try:
            values = np.linalg.norm(backend.nodal_field(field), axis=1)
            node = int(np.nanargmax(values))
            x, y = backend.problem.mesh.points[node]
            unit, label = ("m/s", "|v|") if field == "velocity" else ("m/s²", "|a|")
            name = "fastest node" if field == "velocity" else "node of largest acceleration"
            place = f"; {name} {node} at ({x:.6g}, {y:.6g}) m, {label} = {values[node]:.4g} {unit}"
        except (IcritError, AttributeError, NotImplementedError, ValueError):
            place = f"; (the backend could not report the {field} to name the place)"
        terms = ", ".join(f"{name} {e[name]:.4g} J" for name in self.TERMS if name in e)
        raise EnergyBalanceError(
            f"{what}: {terms}, initial {self.initial:.4g} J{place}; {advice} (or raise "
            "numerics.energy_error_limit); the results up to here are kept (complete = false)",
            step=int(record["step"]), time=float(record["time"]))


def _where(record: dict) -> str:
    return f"at substep {record['step']} (t = {record['time']:.6g} s)"
