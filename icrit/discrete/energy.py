"""The energy balance of a run, from its energy series (one formula for every backend).

The backends book the terms (:class:`icrit.run.backend.Energies`); these functions judge
them: the relative balance error on the conserved energy, the energy in play, and how
far the physical energies stray from the conserved one. The energy monitor of a run
(:class:`icrit.run.orchestrator.EnergyMonitor`) and the reports use the same functions.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np


def _energy_terms(energy: Mapping, initial: float | None) -> tuple:
    """``(conserved, held, external, initial, scale)`` of the balance on the conserved energy.

    ``held = conserved + released + dissipated``; ``initial`` (when not given) is the first
    record's ``held`` less its external work; ``scale``, the energy in play, is
    ``max(external + initial, conserved)``. A mapping without ``conserved`` (a file written
    before that series existed, whose ``kinetic`` was the leapfrog product) takes
    ``kinetic + strain`` as the conserved energy.
    """
    w = np.asarray(energy["external"], float)
    if "conserved" in energy:
        conserved = np.asarray(energy["conserved"], float)
    else:
        conserved = np.asarray(energy["kinetic"], float) + np.asarray(energy["strain"], float)
    held = conserved + np.asarray(energy.get("released", 0.0), float) + np.asarray(energy.get("dissipated", 0.0), float)
    if initial is None:
        # The supply at t = 0: the first record's energy less the work already booked there (the
        # leapfrog books -Δt²/8 Σ m a₀² of external work at t = 0 when a load acts from the start).
        initial = float(held.flat[0] - w.flat[0]) if held.size else 0.0
    return conserved, held, w, initial, np.maximum(w + initial, conserved)


def _relative(value: np.ndarray, scale: np.ndarray) -> np.ndarray:
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(scale > 0, value / np.where(scale > 0, scale, 1.0), np.nan)


def initial_energy(energy: Mapping) -> float:
    """The supply at t = 0 of :func:`energy_balance_error`, from the first record of ``energy``.

    >>> initial_energy({"kinetic": [2.0], "strain": [0.5], "external": [0.0], "conserved": [2.5]})
    2.5
    """
    return _energy_terms(energy, None)[3]


def energy_balance_error(energy: Mapping, initial: float | None = None) -> np.ndarray:
    """Relative energy balance error of each record, on the conserved energy.

    ``|E - E_0 - external| / max(external + E_0, conserved)`` with
    ``E = conserved + released + dissipated`` (``energy/conserved``, the form the time
    integrator conserves exactly, so that the error is round-off in a sound run) and ``E_0``
    the supply at t = 0 (the energy the body holds then, an initial velocity field, say):
    ``initial``, or the first record's ``E`` less its external work; NaN where the
    denominator is zero (nothing has happened yet) or a term is NaN (not booked). Without a
    ``conserved`` entry, ``kinetic + strain`` is taken as the conserved energy.

    >>> e = {"kinetic": np.array([0.0, 1.0]), "strain": np.array([0.0, 2.0]),
    ...      "external": np.array([0.0, 4.0]), "released": np.array([0.0, 0.5]),
    ...      "dissipated": np.array([0.0, 0.25])}
    >>> energy_balance_error(e)
    array([   nan, 0.0625])
    >>> energy_balance_error({"kinetic": np.array([2.0, 1.0]), "strain": np.array([0.0, 1.0]),
    ...                       "external": np.array([0.0, 0.0])})
    array([0., 0.])
    >>> energy_balance_error({"kinetic": np.array([2.0, 1.5]), "strain": np.array([0.0, 1.0]),
    ...                       "external": np.array([0.0, 0.0]), "conserved": np.array([2.0, 2.0])})
    array([0., 0.])
    """
    _, held, w, initial, scale = _energy_terms(energy, initial)
    return _relative(np.abs(held - initial - w), scale)


def energy_in_play(energy: Mapping, initial: float | None = None) -> np.ndarray:
    """The scale of :func:`energy_balance_error` and :func:`physical_energy_gap`, in J:
    ``max(external + E_0, conserved)``, the supply so far (or the energy held, where the
    leapfrog's offset of a load acting from t = 0 makes the supply start below it).

    >>> energy_in_play({"kinetic": [0.0, 1.0], "strain": [0.0, 2.0], "external": [0.0, 4.0]})
    array([0., 4.])
    """
    return _energy_terms(energy, initial)[4]


def energy_gap(energy: Mapping) -> np.ndarray:
    """``kinetic + strain - conserved`` of each record in J (0 without a ``conserved`` entry).

    >>> energy_gap({"kinetic": [2.0, 1.5], "strain": [0.0, 1.0], "external": [0.0, 0.0], "conserved": [2.0, 2.0]})
    array([0. , 0.5])
    """
    physical = np.asarray(energy["kinetic"], float) + np.asarray(energy["strain"], float)
    return physical - _energy_terms(energy, 0.0)[0]


def physical_energy_gap(energy: Mapping, initial: float | None = None,
                        initial_gap: float | None = None) -> np.ndarray:
    """How far the physical energies stray from the conserved one, relative to the energy in play.

    ``|(kinetic + strain - conserved) - G_0| / max(external + E_0, conserved)`` (the scale and
    ``E_0`` of :func:`energy_balance_error`; ``G_0``: ``initial_gap``, or the first record's
    ``kinetic + strain - conserved``). Since the conserved balance holds to round-off, this is
    the balance error of the physical energies themselves, the supply at t = 0 being the
    physical energy then. For central differences ``kinetic + strain - conserved`` is
    Δt²/8 aᵀMa = Σ_m r_m² S_m over the modes (r_m = ω_mΔt/2, S_m their strain energy): small
    while the motion is resolved in time, of the order of the energy itself when modes near
    the stability limit (r → 1) carry it. ``G_0`` is the part a load acting from t = 0 puts
    there in the first step whatever the step (its jump is not resolved by any Δt; the
    leapfrog books it as external work at t = 0), carried on by the fronts it starts. NaN
    where a term is NaN (not booked) or nothing has happened yet.

    >>> physical_energy_gap({"kinetic": np.array([2.0, 1.5]), "strain": np.array([0.0, 1.0]),
    ...                      "external": np.array([0.0, 0.0]), "conserved": np.array([2.0, 2.0])})
    array([0.  , 0.25])
    """
    return energy_figures(energy, initial, initial_gap)[2]


def energy_figures(energy: Mapping, initial: float | None = None, initial_gap: float | None = None) -> tuple:
    """``(energy_in_play, energy_balance_error, physical_energy_gap)`` of each record, in one pass.

    The three functions of that name give one each; the energy monitor judges every record
    with all three and takes them from here.

    >>> scale, error, gap = energy_figures({"kinetic": [2.0, 1.5], "strain": [0.0, 1.0], "external": [0.0, 0.0],
    ...                                     "conserved": [2.0, 2.0]})
    >>> scale.tolist(), error.tolist(), gap.tolist()
    ([2.0, 2.0], [0.0, 0.0], [0.0, 0.25])
    """
    conserved, held, w, initial, scale = _energy_terms(energy, initial)
    gap = np.asarray(energy["kinetic"], float) + np.asarray(energy["strain"], float) - conserved
    if initial_gap is None:
        initial_gap = float(gap.flat[0]) if gap.size else 0.0
    return scale, _relative(np.abs(held - initial - w), scale), _relative(np.abs(gap - initial_gap), scale)
