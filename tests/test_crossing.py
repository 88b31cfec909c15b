"""When a criterion value crossed its threshold inside a substep (icrit.criterion.crossing).

The crossing is placed on the straight line between the values at the two ends of the
substep: θ = (threshold − previous)/(current − previous), t = t_n − (1 − θ)Δt. A couple
set met in two directions in one substep opens at the earlier of its two crossings, each
placed by that direction's own values.
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from icrit.criterion.crossing import crossing_fraction, crossing_time, substep_time
from icrit.discrete.couples import CoupleSets
from icrit.model.materials import Material
from icrit.model.mesh import rectangle
from icrit.model.meshing import split_nodes
from icrit.model.problem import Problem
from icrit.rules.element import ElementStressRule


@pytest.mark.parametrize("previous, current, threshold, theta", [
    (0.0, 4.0, 1.0, 0.25),       # inside the substep
    (0.0, 4.0, 4.0, 1.0),        # reached at its end
    (2.0, 4.0, 1.0, 0.0),        # already above at its start: clamped to the start
    (3.0, 1.0, 2.0, 1.0),        # falling: no rise to interpolate, the end of the substep
    (1.0, 1.0, 1.0, 1.0),        # flat
])
def test_crossing_fraction_is_the_clamped_linear_interpolation(previous, current, threshold, theta):
    assert crossing_fraction(previous, current, threshold) == theta


def test_crossing_time_and_substep_time():
    assert crossing_time(10.0, 2.0, 0.0, 4.0, 1.0) == pytest.approx(8.5, rel=1e-15)
    np.testing.assert_allclose(substep_time(10.0, 2.0, np.array([0.0, 0.5, 1.0])), [8.0, 9.0, 10.0])


# ------------------------------------------------------------------ both directions in one substep
class StressBackend:
    """The little of a backend that criterion (5) with ties reads: prescribed cell stresses."""

    def __init__(self, n_cells: int):
        self.time = 0.0
        self.stress = np.zeros((n_cells, 2))
        self.ties = []

    def watch(self, cells, components):
        assert tuple(components) == ("xx", "yy")

    def element_stress(self):
        return self.stress

    def energies(self):
        return SimpleNamespace(released=0.0)

    def released_energy(self):
        return 0.0

    def set_tie(self, tie):
        self.ties.append(np.array(tie))


def test_a_set_met_in_both_directions_opens_at_the_earlier_crossing():
    # σc = 1 MPa, τ = 10 Δt (exact mode). From rest, W(t_1) = q_1 Δt/(2τ) and
    # W(t_2) = (q_1 + q_2/2) Δt/τ. σxx: q = 0, 200 σc → W_x goes 0 → 10 σc, θ_x = 0.1.
    # σyy: q = 19 σc, −17.6 σc → W_y goes 0.95 σc → 1.02 σc, θ_y = 5/7. Both cross in substep 2;
    # the set opens at θ = 0.1. The maxima of the two directions mixed (previous 0.95 σc,
    # value 10 σc) would place it at θ = 0.05/9.05, before either direction crossed.
    dt, sigma_c = 1e-7, 1e6
    material = Material("test", rho=1000.0, E=1e10, nu=0.25, sigma_c=sigma_c, K_IC=1e5, tau=10 * dt)
    mesh, tie = split_nodes(rectangle(2e-3, 2e-3, 2, 2))
    couples = CoupleSets(mesh, tie)
    problem = Problem(mesh, (material,), "plane_strain", (), tie=couples.tie)
    rule = ElementStressRule(("x", "y"), "ties", couples=couples)
    backend = StressBackend(mesh.n_cells)
    rule.attach(backend, problem, dt)
    centre = int(couples.tie[np.argmin(np.hypot(*(couples.positions - 1e-3).T))])
    events = []
    for step, (sxx, syy) in enumerate([(0.0, 19.0), (200.0, -17.6)], start=1):
        backend.time = step * dt
        backend.stress[:] = (sxx * sigma_c, syy * sigma_c)
        events += rule.after_substep(backend, step)
    window = rule.groups[0][2]
    np.testing.assert_allclose(window.previous_value.reshape(-1, 2)[0], [0.0, 0.95 * sigma_c], rtol=1e-12)
    np.testing.assert_allclose(window.value.reshape(-1, 2)[0], [10.0 * sigma_c, 1.02 * sigma_c], rtol=1e-12)
    at_centre = [e for e in events if e.index == centre]
    assert at_centre and {e.step for e in at_centre} == {2}
    assert [e.direction for e in at_centre] == ["both"]
    earliest = dt + 0.1 * dt
    (event,) = at_centre
    assert event.time == pytest.approx(earliest, rel=1e-12)
    # Value and threshold are those of the crossing that set the time (σxx's).
    assert event.value == pytest.approx(10.0 * sigma_c, rel=1e-12)
    assert event.threshold == sigma_c
    # The sets met in y only open at y's own crossing, later in the substep.
    y_only = [e for e in events if e.direction == "y"]
    assert y_only and all(e.time == pytest.approx(dt + 5 / 7 * dt, rel=1e-12) for e in y_only)
    mixed = dt + (sigma_c - 0.95 * sigma_c) / (10.0 * sigma_c - 0.95 * sigma_c) * dt
    assert abs(event.time - mixed) > 0.09 * dt
