"""Property-based checks (hypothesis): window integral, couple-set conservation, lossless
constraint sets through every backend, case-file round trip.

References: the window of a piecewise-linear history is a sum of trapezoids cut at the
trailing edge (computed here by brute force over every piece); rigid translation carries
no strain, so its kinetic energy is ½ M V² with M the mass of the live cells; a couple set
moves as one; TOML written by tomli_w reads back to the same data.
"""

from __future__ import annotations

import math
import os
import tomllib

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from icrit.criterion.window import IncubationWindow
from icrit.discrete import fem
from icrit.discrete.couples import CoupleSets
from icrit.errors import InputError, SolverError
from icrit.model.case import list_cases, load_case
from icrit.model.loads import InitialVelocity, Pressure, Step, Symmetry
from icrit.model.materials import get_material
from icrit.model.mesh import rectangle
from icrit.model.meshing import split_nodes
from icrit.model.problem import Problem
from icrit.run.backend import available_backends

MATERIAL = get_material("pmma-ballistic")
H = 1e-3


# ------------------------------------------------------------------ window against brute force
def brute_force(q, dt, tau, t):
    """(1/τ)∫_{max(0, t-τ)}^{t} of the linear interpolant through (kΔt, q_k), piece by piece."""
    lo = max(0.0, t - tau)
    total = 0.0
    for k in range(len(q) - 1):
        a, b = k * dt, (k + 1) * dt
        x0, x1 = max(a, lo), min(b, t)
        if x1 <= x0:
            continue
        slope = (q[k + 1] - q[k]) / dt
        y0, y1 = q[k] + slope * (x0 - a), q[k] + slope * (x1 - a)
        total += 0.5 * (y0 + y1) * (x1 - x0)
    return total / tau


@settings(max_examples=80, deadline=None)
@given(samples=st.lists(st.floats(-1e3, 1e3, allow_nan=False), min_size=2, max_size=160),
       m=st.floats(0.3, 200.0), tau=st.floats(1e-7, 1e2), max_blocks=st.integers(2, 40))
def test_window_matches_brute_force_for_random_histories_and_steps(samples, m, tau, max_blocks):
    dt = tau / m
    window = IncubationWindow(1, tau, dt, max_blocks=max_blocks)
    window.reset(np.array([samples[0]]))
    q = np.asarray(samples)
    slope = float(np.abs(np.diff(q)).max()) / dt
    scale = max(1.0, float(np.abs(q).max()))
    for k in range(1, len(q)):
        window.push(np.array([q[k]]))
        exact = brute_force(q[: k + 1], dt, tau, k * dt)
        # Exact mode (b = 1): W is exact up to the round-off of a few hundred additions at the
        # scale of the samples. Block mode: within the stated trailing-edge bound D h²/(16τ),
        # D the largest |dq/dt| of the history.
        tolerance = 1e-11 * scale + window.error_bound(slope) * (1 + 1e-9)
        assert abs(float(window.value[0]) - exact) <= tolerance


# ------------------------------------------------------------------ couple-set operations
def split_problem(cell_type="tri", nx=4, ny=3, loads=()):
    mesh, tie = split_nodes(rectangle(nx * H, ny * H, nx, ny, cell_type=cell_type))
    return mesh, tie, Problem(mesh, (MATERIAL,), "plane_strain", tuple(loads), tie=tie)


def live_masses(mesh, alive):
    m = fem.lumped_mass(mesh.points[mesh.cells], MATERIAL.rho, mesh.cell_type, "plane_strain")
    m = m * alive[:, None]
    return np.bincount(mesh.cells.ravel(), weights=m.ravel(), minlength=mesh.n_nodes)


operation = st.one_of(
    st.tuples(st.just("release"), st.lists(st.integers(0, 10**6), min_size=1, max_size=8),
              st.sampled_from(["x", "y", "both"])),
    st.tuples(st.just("kill"), st.lists(st.integers(0, 10**6), min_size=1, max_size=3), st.just("")),
    st.tuples(st.just("merge"), st.just([]), st.just("")))


@settings(max_examples=40, deadline=None)
@given(ops=st.lists(operation, min_size=1, max_size=8), cell_type=st.sampled_from(["quad", "tri"]))
def test_couple_set_operations_conserve_mass_and_momentum(ops, cell_type):
    from icrit.run.backend import get_backend

    V = np.array([3.0, -2.0])
    mesh, tie, problem = split_problem(cell_type, loads=(InitialVelocity(tuple(V)),))
    backend = get_backend("numpy")(problem, ".")
    backend.start(0.5 * backend.critical_dt(released=True))
    backend.advance(3)
    couples = CoupleSets(mesh, tie)
    original = couples.state()
    for kind, picks, direction in ops:
        if kind == "release":
            sites = couples.sites()
            couples.release(sites[np.array(picks) % len(sites)], direction)
            backend.set_tie(couples.tie)
        elif kind == "kill":
            alive = couples.kill(np.array(picks) % mesh.n_cells)
            backend.set_tie(couples.tie)
            backend.set_alive(alive)
        else:
            # Merge every set back (the original ties) on the cells still alive.
            alive = couples.alive
            couples.set_state(original)
            couples.kill(np.flatnonzero(~alive))
            backend.set_tie(couples.tie)
        backend.advance(2)
        # A rigid translation stays one: every live node moves with V, strain stays zero, and
        # kinetic energy and momentum are those of the live cells' mass M: ½ M V² and M V
        # (M summed over nodes in another order than over sites: round-off only).
        masses = live_masses(mesh, couples.alive)
        total = masses.sum()
        e = backend.energies()
        assert e.kinetic == pytest.approx(0.5 * total * float(V @ V), rel=1e-12)
        v = backend.nodal_field("velocity")
        momentum = masses @ v
        np.testing.assert_allclose(momentum, total * V, rtol=1e-12)
        assert abs(e.strain) <= 1e-12 * e.kinetic      # K on a rigid displacement: round-off


@settings(max_examples=30, deadline=None)
@given(picks=st.lists(st.integers(0, 10**6), min_size=1, max_size=10), direction=st.sampled_from(["x", "y", "both"]),
       merge=st.booleans())
def test_releases_and_merges_conserve_momentum_of_a_deforming_body(picks, direction, merge):
    from icrit.run.backend import get_backend

    def velocity(points):
        x, y = points[:, 0] / H, points[:, 1] / H
        return np.column_stack([np.sin(0.9 * x + 0.4 * y), np.cos(0.5 * x - 0.8 * y)])

    mesh, tie, problem = split_problem("quad", loads=(InitialVelocity(velocity),))
    backend = get_backend("numpy")(problem, ".")
    backend.start(0.5 * backend.critical_dt(released=True))
    backend.advance(7)
    couples = CoupleSets(mesh, tie)
    masses = live_masses(mesh, np.ones(mesh.n_cells, dtype=bool))

    def momentum():
        v = backend.nodal_field("velocity")
        return masses @ v, masses @ np.abs(v).sum(axis=1)

    before, scale = momentum()
    u_before = backend.nodal_field("displacement")
    sites = couples.sites()
    couples.release(sites[np.array(picks) % len(sites)], direction)
    backend.set_tie(couples.tie)
    # A split carries every node's u and v: momentum kept up to the round-off of the new
    # accelerations (Σ m a = Σ f is unchanged), displacements bit for bit.
    assert np.array_equal(backend.nodal_field("displacement"), u_before)
    np.testing.assert_allclose(momentum()[0], before, rtol=0, atol=1e-13 * scale)
    backend.advance(5)
    if merge:
        before, scale = momentum()
        backend.set_tie(tie)                      # every set back together: mass-weighted means
        np.testing.assert_allclose(momentum()[0], before, rtol=0, atol=1e-13 * scale)


# ------------------------------------------------------------------ lossless constraint sets
def _backend_names():
    return sorted(available_backends())


def _make_backend(name, problem, tmp_path):
    """The backend ``name`` on ``problem``, or a skip when its solver binary is missing."""
    cls = available_backends()[name].cls
    try:
        return cls(problem, tmp_path / name)
    except SolverError as exc:
        if os.environ.get("ICRIT_REQUIRE_SOLVERS") == "1":
            raise
        pytest.skip(f"backend {name}: {exc}")


# GetDP's run (~7 s of launches) is long; numpy and FreeFEM check the same protocol fast.
@pytest.mark.parametrize("name", [pytest.param(n, marks=pytest.mark.long) if n == "getdp" else n
                                  for n in _backend_names()])
def test_constraint_sets_are_lossless_through_the_protocol(name, tmp_path):
    def velocity(points):
        x, y = points[:, 0] / H, points[:, 1] / H
        return np.column_stack([np.sin(0.9 * x + 0.4 * y), np.cos(0.5 * x - 0.8 * y)])

    loads = (Pressure("left", Step(1e6)), Symmetry("bottom", 1), InitialVelocity(velocity))
    mesh, tie, problem = split_problem("tri", loads=loads)
    backend = _make_backend(name, problem, tmp_path)
    with backend:
        backend.start(0.5 * backend.critical_dt(released=True))
        backend.advance(3)
        base = backend.checkpoint()

        @settings(max_examples=12 if name == "numpy" else 3, deadline=None,
                  suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
        @given(picks=st.lists(st.integers(0, 10**6), min_size=1, max_size=12),
               direction=st.sampled_from(["x", "y", "both"]))
        def check(picks, direction):
            backend.restore(base)
            couples = CoupleSets(mesh, tie)
            sites = couples.sites()
            records = couples.release(sites[np.array(picks) % len(sites)], direction)
            assume(records)
            released = couples.tie
            backend.set_tie(released)
            backend.advance(4)
            state = backend.checkpoint()
            u = backend.nodal_field("displacement")
            v = backend.nodal_field("velocity")
            scale = max(np.abs(u).max(), 1e-300)
            # Every set moves as one: its nodes carry the same displacement and velocity
            # (a backend may average copies: round-off at the scale of the field).
            np.testing.assert_allclose(u, u[released], rtol=0, atol=1e-12 * scale)
            np.testing.assert_allclose(v, v[released], rtol=0, atol=1e-12 * np.abs(v).max())
            # Re-reading the sets changes nothing; a roll-back brings the same sets back.
            backend.set_tie(released)
            backend.advance(3)
            first = backend.nodal_field("displacement")
            backend.restore(state)
            backend.advance(3)
            np.testing.assert_allclose(backend.nodal_field("displacement"), first, rtol=0, atol=1e-12 * scale)

        check()


# ------------------------------------------------------------------ case files
def _float_keys(data):
    return [(table, key) for table, values in data.items() if isinstance(values, dict)
            for key, value in values.items() if isinstance(value, float)]


@pytest.mark.parametrize("name", sorted(list_cases()))
def test_built_in_case_text_round_trips(name, tmp_path):
    case = load_case(name)
    assert tomllib.loads(case.text) == case.data
    path = tmp_path / f"{name}.toml"
    path.write_text(case.text)
    again = load_case(str(path))
    assert again.data == case.data and again.hash == case.hash


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_overridden_case_round_trips(data, tmp_path_factory):
    name = data.draw(st.sampled_from(sorted(list_cases())))
    keys = _float_keys(load_case(name).data)
    chosen = data.draw(st.lists(st.sampled_from(keys), min_size=1, max_size=4, unique=True))
    values = [data.draw(st.floats(allow_nan=False, allow_infinity=False)) for _ in chosen]
    overrides = [f"{t}.{k}={v!r}" for (t, k), v in zip(chosen, values, strict=True)]
    if load_case(name).model == "problem":
        # A problem description checks ranges when it is loaded (a built-in set-up's when it is
        # built): a value out of range is refused, naming one of the keys given.
        try:
            case = load_case(name, overrides)
        except InputError as exc:
            assert any(exc.field == f"{t}.{k}" for t, k in chosen), (exc.field, chosen)
            return
    else:
        case = load_case(name, overrides)
    for (t, k), v in zip(chosen, values, strict=True):
        assert case.data[t][k] == v and math.copysign(1.0, case.data[t][k]) == math.copysign(1.0, v)
    path = tmp_path_factory.mktemp("case") / f"{name}.toml"
    path.write_text(case.text)
    again = load_case(str(path))
    # Written and read back: the same data (floats exactly, signs of zeros included) and hash.
    assert again.data == case.data and again.hash == case.hash
    assert tomllib.loads(again.text) == case.data
