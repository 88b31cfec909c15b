"""Skipping what a case does not need: dormant cells, sparse criterion histories, mixed actions.

The numpy backend leaves out the cells no wave has reached yet (option ``skip_dormant``);
the criterion windows keep no history for cells whose stress has always been exactly zero.
Both are exact: every test here compares a run with the saving against one without, bit for
bit where the arithmetic is the same (displacements, velocities, windows), and by value where
only the sign of a zero can differ (an acceleration −0.0 computed from a zero force, against
the +0.0 of a site never visited).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from icrit.criterion.window import IncubationWindow
from icrit.discrete.couples import CoupleSets
from icrit.errors import InputError
from icrit.model.loads import InitialVelocity, Pressure, Step, Symmetry, Trapezoid
from icrit.model.materials import Material
from icrit.model.mesh import rectangle
from icrit.model.meshing import split_nodes
from icrit.model.problem import Problem
from icrit.rules.element import ElementStressRule

try:
    from icrit.adapters._numpy_dormant import ACTIVE_MARGIN
    from icrit.adapters._passes import SubstepPass
    from icrit.adapters.numpy_backend import SAFETY, NumpyBackend
except ModuleNotFoundError:       # source tree without an install: icrit.adapters is the top-level adapters/
    from adapters._numpy_dormant import ACTIVE_MARGIN
    from adapters._passes import SubstepPass
    from adapters.numpy_backend import SAFETY, NumpyBackend

MATERIAL = Material("test-pmma", rho=1180.0, E=3.3e9, nu=0.35, sigma_c=72e6, K_IC=1.7e6, tau=1e-6)
H = 1e-3                                       # cell size in m
P = 1e6                                        # load amplitude in Pa


def corner_kick(points):
    """Initial velocity of the nodes within 3 cells of the corner (0, 0): a wave from the corner."""
    near = (points[:, 0] < 3.5 * H) & (points[:, 1] < 3.5 * H)
    return np.where(near[:, None], np.array([[2.0, 1.0]]), 0.0)


def backends(problem, tmp_path, **options):
    """The same problem without and with dormant-cell skipping."""
    return [NumpyBackend(problem, tmp_path, {**options, "skip_dormant": skip}) for skip in (False, True)]


def bits(x):
    return np.ascontiguousarray(x, dtype=np.float64).view(np.uint64)


def assert_same_state(full, skipping):
    """Bit-for-bit u and v; accelerations, stresses and energies equal in value."""
    for name in ("displacement", "velocity"):
        assert np.array_equal(bits(full.nodal_field(name)), bits(skipping.nodal_field(name))), name
    # A visited site at rest gets a = -(+0.0)/m = -0.0, a skipped one keeps +0.0: equal values.
    assert np.array_equal(full.nodal_field("acceleration"), skipping.nodal_field("acceleration"))
    assert np.array_equal(full.element_stress(), skipping.element_stress())
    assert full.energies() == skipping.energies()
    assert full.time == skipping.time


# ============================================================== dormant cells (numpy backend)
@pytest.mark.parametrize("cell_type", ["quad", "tri"])
@pytest.mark.parametrize("analysis", ["plane_strain", "axisymmetric"])
def test_wave_from_a_corner_is_bit_for_bit_the_full_run(tmp_path, cell_type, analysis):
    mesh = rectangle(60 * H, 40 * H, 60, 40, cell_type=cell_type)
    loads = (InitialVelocity(corner_kick), Pressure("top", Trapezoid(P, 5e-7, 1e-6, 5e-7, start=2e-6)))
    full, skipping = backends(Problem(mesh, (MATERIAL,), analysis, loads), tmp_path)
    dt = SAFETY * full.critical_dt()
    active = []
    for b in (full, skipping):
        b.start(dt)
    assert_same_state(full, skipping)
    while full.step_index < 160:
        # Chunks that do not line up with the update period of the active cells.
        for b in (full, skipping):
            b.advance(7)
        assert_same_state(full, skipping)
        active.append(len(skipping.active_cells()))
    assert len(full.active_cells()) == mesh.n_cells
    # The saving was real (at first only the corner and the loaded top edge, with their
    # margins, are active), and it ends once every cell moves.
    assert active[0] < 0.3 * mesh.n_cells and active[-1] == mesh.n_cells
    assert skipping.critical_dt() == full.critical_dt()


def test_active_front_moves_between_the_wave_speed_and_one_cell_per_substep(tmp_path):
    # A plane wave from the left edge of a long strip: the physical front travels at c_d Δt per
    # substep, the numerical domain of dependence of central differences one cell per substep.
    n_cells = 400
    mesh = rectangle(n_cells * H, 2 * H, n_cells, 2)
    loads = (Pressure("left", Step(P)), Symmetry("top", 1), Symmetry("bottom", 1))
    (backend,) = backends(Problem(mesh, (MATERIAL,), "plane_strain", loads), tmp_path)[1:]
    dt = SAFETY * backend.critical_dt()
    backend.start(dt)
    courant = MATERIAL.c_d("plane_strain") * dt / H
    x_cell = mesh.centroids()[:, 0] / H
    history = []
    while backend.step_index < 300:
        backend.advance(ACTIVE_MARGIN)
        n = backend.step_index
        reach = x_cell[backend.active_cells()].max() + 0.5          # right end of the active cells, in cells
        stress = backend.cell_field("stress")[:, 0]
        wave = x_cell[np.abs(stress) > 1e-6 * P].max()             # the physical front, in cells
        # The active region holds the physical wave, and never more than its margin beyond
        # the domain of dependence (n cells after n substeps).
        assert courant * n - 2.0 <= wave < reach <= n + ACTIVE_MARGIN + 2
        history.append((n, reach))
    (n1, r1), (n2, r2) = history[2], history[-1]
    speed = (r2 - r1) / (n2 - n1)                                  # cells per substep
    assert courant - 1e-9 <= speed <= 1.0 + 1e-9


class Kick(SubstepPass):
    """A test pass: pushes one site far from the wave at one substep (a force the layers of
    active cells cannot foresee, as contact with a body at rest), and records what it saw."""

    supports_dormant_cells = True

    def __init__(self, stepper, node, at):
        super().__init__(stepper)
        self.node, self.at = node, at
        self.seen = []

    def apply(self, advanced):
        stepper = self.stepper
        # What a pass reads: the whole state, consistent whatever the kernel skipped.
        self.seen.append((stepper.step_index, float(np.abs(stepper.v).sum()), float(np.abs(stepper.a).sum()),
                          stepper.kinetic))
        if advanced and stepper.step_index == self.at:
            s = stepper.site_of_node[self.node]
            stepper.a[2 * s + 1] += 1e3
            # Energy bookkeeping of the pass: ½ m v Δt Δa, zero here (the site is at rest).
            stepper.add_kinetic(0.5 * stepper.site_mass[s] * stepper.v[2 * s + 1] * stepper.dt * 1e3)


class KickedBackend(NumpyBackend):
    def _substep_passes(self, stepper):
        mesh = self.problem.mesh
        far = int(np.argmax(mesh.points[:, 0] + mesh.points[:, 1]))      # the opposite corner
        return [Kick(stepper, far, at=12)]


def test_a_pass_that_pushes_a_dormant_site_sees_and_gets_a_consistent_state(tmp_path):
    mesh = rectangle(50 * H, 30 * H, 50, 30)
    problem = Problem(mesh, (MATERIAL,), "plane_strain", (InitialVelocity(corner_kick),))
    full, skipping = (KickedBackend(problem, tmp_path, {"skip_dormant": skip}) for skip in (False, True))
    assert skipping.skips_dormant_cells() and not full.skips_dormant_cells()
    dt = SAFETY * full.critical_dt()
    for b in (full, skipping):
        b.start(dt)
    far_cell = int(np.argmax(mesh.centroids().sum(axis=1)))
    for step in range(1, 41):
        for b in (full, skipping):
            b.advance(1)
        assert_same_state(full, skipping)
        if step == 12:
            # The kicked corner joined the active cells before the next substep.
            assert far_cell in skipping.active_cells()
            assert len(skipping.active_cells()) < 0.5 * mesh.n_cells
    assert full.passes()[0].seen == skipping.passes()[0].seen
    moved = np.abs(full.nodal_field("displacement")[mesh.points.sum(axis=1) > 70 * H]).max()
    assert moved > 0                                 # the kick did move the far corner


def test_a_pass_that_does_not_declare_support_turns_skipping_off(tmp_path):
    class Plain(SubstepPass):
        def apply(self, advanced):
            pass

    class PlainBackend(NumpyBackend):
        def _substep_passes(self, stepper):
            return [Plain(stepper)]

    mesh = rectangle(20 * H, 10 * H, 20, 10)
    backend = PlainBackend(Problem(mesh, (MATERIAL,), "plane_strain", (InitialVelocity(corner_kick),)), tmp_path)
    backend.start(SAFETY * backend.critical_dt())
    backend.advance(1)
    assert not backend.skips_dormant_cells()
    assert len(backend.active_cells()) == mesh.n_cells


def test_releases_kills_constraints_and_restore_while_cells_are_dormant(tmp_path):
    base = rectangle(40 * H, 30 * H, 40, 30)
    mesh, tie = split_nodes(base)
    loads = (InitialVelocity(corner_kick), Symmetry("bottom", 1))
    full, skipping = backends(Problem(mesh, (MATERIAL,), "plane_strain", loads, tie=tie), tmp_path)
    couples = [CoupleSets(mesh, tie) for _ in range(2)]
    dt = SAFETY * full.critical_dt(released=True)
    for b in (full, skipping):
        b.start(dt)
        b.advance(15)
    assert_same_state(full, skipping)
    centroids = mesh.centroids()
    near = int(np.argmin(np.hypot(centroids[:, 0] - 4.5 * H, centroids[:, 1] - 4.5 * H)))
    far = int(np.argmin(np.hypot(centroids[:, 0] - 35.5 * H, centroids[:, 1] - 25.5 * H)))
    assert near in skipping.active_cells() and far not in skipping.active_cells()
    bottom = mesh.nodes_of("bottom")
    far_bottom = bottom[mesh.points[bottom, 0] > 30 * H]
    states = []
    for b, c in zip((full, skipping), couples, strict=True):
        states.append(b.checkpoint())
        sites = c.candidates("x")
        at = c.positions[sites]
        # One set where the wave is, one where nothing moves yet.
        picked = [sites[np.argmin(np.hypot(at[:, 0] - x, at[:, 1] - y))] for x, y in ((3 * H, 3 * H), (30 * H, 20 * H))]
        assert len(c.release(picked, "x")) == 2
        alive = np.ones(mesh.n_cells, dtype=bool)
        alive[[near, far]] = False                       # one cell in the wave, one at rest
        c.kill(np.array([near, far]))
        b.set_tie(c.tie)
        b.set_alive(alive)
        b.release_constraint(far_bottom, 1)              # a symmetry plane freed where nothing moves
    assert_same_state(full, skipping)
    assert full.last_change_energy() == skipping.last_change_energy()
    for released in (False, True):
        assert full.critical_dt(released) == skipping.critical_dt(released)
    for b in (full, skipping):
        b.advance(20)
    assert_same_state(full, skipping)
    assert np.array_equal(full.constraint_force(bottom, 1), skipping.constraint_force(bottom, 1))
    after = [b.checkpoint() for b in (full, skipping)]
    # Roll back to before the changes and run on: the same path again, bit for bit.
    for b, state in zip((full, skipping), states, strict=True):
        b.restore(state)
        b.advance(5)
    assert_same_state(full, skipping)
    for b, state in zip((full, skipping), after, strict=True):
        b.restore(state)
    assert_same_state(full, skipping)


def test_dormant_watched_cells_read_zero_stress(tmp_path):
    mesh = rectangle(40 * H, 20 * H, 40, 20)
    full, skipping = backends(Problem(mesh, (MATERIAL,), "plane_strain", (InitialVelocity(corner_kick),)), tmp_path)
    dt = SAFETY * full.critical_dt()
    watched = np.array([0, 5, 300, 799])                      # near the corner and far from it
    for b in (full, skipping):
        b.start(dt)
        b.watch(watched, ("xx", "yy", "xy"))
        b.advance(6)
    dormant = np.setdiff1d(watched, skipping.active_cells())
    assert dormant.size >= 2
    rows = np.searchsorted(watched, dormant)
    assert np.all(skipping.element_stress()[rows] == 0.0)
    assert np.array_equal(full.element_stress(), skipping.element_stress())
    assert np.array_equal(full.cell_field("stress"), skipping.cell_field("stress"))


def test_loaded_cells_are_active_before_their_load_acts(tmp_path):
    mesh = rectangle(40 * H, 20 * H, 40, 20)
    loads = (Pressure("right", Step(P, start=1e-6)),)               # nothing moves before 1 µs
    full, skipping = backends(Problem(mesh, (MATERIAL,), "plane_strain", loads), tmp_path)
    dt = SAFETY * full.critical_dt()
    for b in (full, skipping):
        b.start(dt)
    right = np.flatnonzero(mesh.centroids()[:, 0] > 39 * H)
    assert np.isin(right, skipping.active_cells()).all()
    assert len(skipping.active_cells()) < 0.3 * mesh.n_cells
    steps = math.ceil(2e-6 / dt)
    for b in (full, skipping):
        b.advance(steps)
    assert_same_state(full, skipping)
    assert full.energies().external > 0


def test_skip_dormant_option_is_checked(tmp_path):
    mesh = rectangle(4 * H, 2 * H, 4, 2)
    problem = Problem(mesh, (MATERIAL,), "plane_strain", ())
    with pytest.raises(InputError, match="skip_dormant"):
        NumpyBackend(problem, tmp_path, {"skip_dormant": "yes"})
    backend = NumpyBackend(problem, tmp_path, {"skip_dormant": False})
    backend.start(SAFETY * backend.critical_dt())
    assert not backend.skips_dormant_cells() and len(backend.active_cells()) == mesh.n_cells


# ============================================================== sparse criterion histories
def staggered_samples(n, steps, seed):
    """Histories that start at random substeps (a fifth never do), then vary at random."""
    rng = np.random.default_rng(seed)
    start = rng.integers(0, steps // 2, size=n)
    start[rng.random(n) < 0.2] = steps + 1
    for k in range(1, steps + 1):
        yield k, np.where(k >= start, rng.standard_normal(n), 0.0)


@pytest.mark.parametrize("dt, max_blocks", [(0.1, 32), (0.013, 8)])       # exact mode (b = 1), blocks (b = 10)
def test_sparse_window_is_bit_for_bit_the_dense_one(dt, max_blocks):
    n = 9000                                          # more than one growth chunk
    dense, sparse = IncubationWindow(n, 1.0, dt, max_blocks), IncubationWindow(n, 1.0, dt, max_blocks, sparse=True)
    q0 = np.zeros(n)
    q0[::7] = 1.0
    for w in (dense, sparse):
        w.reset(q0)
    saved = None
    for k, q in staggered_samples(n, 300, seed=2):
        for w in (dense, sparse):
            w.push(q)
        assert np.array_equal(bits(dense.value), bits(sparse.value))
        assert np.array_equal(bits(dense.previous_value), bits(sparse.previous_value))
        if k == 80:
            saved = [w.state() for w in (dense, sparse)]
            held = sparse.n_with_history
        if k == 140:
            # Back to fewer kept histories: the quantities admitted since lose theirs again.
            for w, state in zip((dense, sparse), saved, strict=True):
                w.set_state(state)
            assert sparse.n_with_history == held
            assert np.array_equal(bits(dense.value), bits(sparse.value))
        if k == 200:
            for w in (dense, sparse):
                w.reset_quantities(np.arange(0, n, 5))
    assert sparse.sparse and 0.7 * n < sparse.n_with_history < n     # the fifth that never started holds none
    assert sparse.nbytes < dense.nbytes
    assert np.array_equal(dense.crossing(0.5)[0], sparse.crossing(0.5)[0])


def test_sparse_window_turns_dense_once_every_quantity_has_a_history():
    n = 5000
    dense, sparse = IncubationWindow(n, 1.0, 0.01, 16), IncubationWindow(n, 1.0, 0.01, 16, sparse=True)
    for w in (dense, sparse):
        w.reset()
    for k in range(1, 300):
        q = np.where(np.arange(n) < 20 * k, np.sin(0.1 * np.arange(n) + k), 0.0)
        for w in (dense, sparse):
            w.push(q)
        assert np.array_equal(bits(dense.value), bits(sparse.value))
    assert not sparse.sparse and sparse.n_with_history == n
    assert sparse.nbytes == dense.nbytes
    state = sparse.state()
    assert state.quantities is None
    # A reset starts a sparse history again.
    sparse.reset()
    assert sparse.sparse and sparse.n_with_history == 0 and sparse.nbytes < 0.1 * dense.nbytes


def test_sparse_window_counts_negative_zero_as_zero():
    w = IncubationWindow(3, 1.0, 0.25, sparse=True)
    w.reset()
    w.push(np.array([-0.0, 1.0, 0.0]))
    assert w.n_with_history == 1
    assert w.value.tolist() == [0.0, 0.125, 0.0]


SLOW = Material("slow-window", rho=1180.0, E=3.3e9, nu=0.35, sigma_c=72e6, K_IC=1.7e6, tau=40e-6)


def test_criterion_history_is_kept_only_where_the_wave_has_been(tmp_path):
    # A plane wave from the left edge of a plate, until it has crossed 10 % of it: the
    # sparse windows hold the history of about 10 % of the cells (plus one growth chunk),
    # and every window value is the dense one, bit for bit.
    nx, ny = 300, 60
    mesh = rectangle(nx * H, ny * H, nx, ny)
    problem = Problem(mesh, (SLOW,), "plane_strain", (Pressure("left", Step(P)),))
    runs = []
    for sparse in (False, True):
        backend = NumpyBackend(problem, tmp_path)
        dt = SAFETY * backend.critical_dt()
        backend.start(dt)
        rule = ElementStressRule(("x", "y"), "none", sparse=sparse)
        rule.attach(backend, problem, dt)
        runs.append((backend, rule))
    (_, dense), (_, sparse) = runs
    window_d, window_s = dense.groups[0][2], sparse.groups[0][2]
    assert window_d.block_size > 1                          # block mode: the long histories
    steps = math.ceil(0.1 * nx * H / (SLOW.c_d("plane_strain") * dt))
    for step in range(1, steps + 1):
        for backend, rule in runs:
            backend.advance(1)
            assert rule.after_substep(backend, step) == []
        assert np.array_equal(bits(window_d.value), bits(window_s.value))
    kept = window_s.n_with_history / window_s.n
    # The stress is non-zero up to one cell per substep from the edge (the numerical
    # domain of dependence), i.e. 10 % / (c_d dt / h) of the cells.
    assert 0.1 <= kept <= 0.1 / (SLOW.c_d("plane_strain") * dt / H) + 1.0 / nx
    chunk = 4096 * window_s.nbytes_per_quantity
    assert window_s.nbytes <= kept * window_d.nbytes + chunk + 17 * window_s.n      # W, flags, columns map
    assert window_s.nbytes < 0.3 * window_d.nbytes


# ============================================================== mixed per-direction actions
SOFT = Material("soft", rho=1000.0, E=1e9, nu=0.25, sigma_c=1e6, K_IC=1e4, tau=4e-6)


def ring_run(tmp_path, action, steps=200):
    """An axisymmetric ring r in [20, 30] mm, z in [0, 6] mm: its inner half thrown outwards
    (hoop tension), its top pulled (σzz tension, doubled where it reflects from the held bottom)."""
    mesh, tie = split_nodes(rectangle(10 * H, 6 * H, 10, 6, x0=0.02))
    couples = CoupleSets(mesh, tie)
    outwards = InitialVelocity(lambda p: np.column_stack([np.where(p[:, 0] < 0.024, 1.0, 0.0), np.zeros(len(p))]))
    problem = Problem(mesh, (SOFT,), "axisymmetric", (outwards, Pressure("top", Step(-0.8 * SOFT.sigma_c)),
                                                      Symmetry("bottom", 1)), tie=couples.tie)
    backend = NumpyBackend(problem, tmp_path)
    dt = SAFETY * backend.critical_dt(released=True)
    backend.start(dt)
    rule = ElementStressRule(("x", "y", "t"), action, couples=couples)
    rule.attach(backend, problem, dt)
    events = []
    for step in range(1, steps + 1):
        backend.advance(1)
        found = rule.after_substep(backend, step)
        for e in found:
            if e.kind == "kill":
                # The killed cell is dead in the backend the moment the rule returns.
                assert not rule.alive[e.index] and np.all(backend.cell_field("stress")[e.index] == 0.0)
        events += found
    return backend, rule, events


def test_hoop_tension_erodes_cells_while_rr_and_zz_release_ties(tmp_path):
    mixed = {"x": "ties", "y": "ties", "t": "erode"}
    backend, rule, events = ring_run(tmp_path, mixed)
    assert backend._watch_comp.tolist() == [0, 1, 3]        # one watch: rr, zz and the hoop stress
    kinds = {(e.kind, e.direction) for e in events}
    # Hoop tension kills cells and only kills; rr and zz split couple sets and only split.
    assert {k for k, _ in kinds} == {"kill", "release"}
    assert {d for k, d in kinds if k == "kill"} == {"t"}
    assert {d for k, d in kinds if k == "release"} <= {"x", "y", "both"}
    assert {"x", "y"} <= {d for k, d in kinds if k == "release"}
    assert all(e.value >= e.threshold for e in events)
    killed = {e.index for e in events if e.kind == "kill"}
    assert 0 < len(killed) < backend.problem.mesh.n_cells
    assert killed == set(np.flatnonzero(~rule.alive))
    # Kills book the strain and kinetic energy of the cells; splits book none.
    assert sum(e.energy for e in events if e.kind == "kill") > 0
    assert sum(abs(e.energy) for e in events if e.kind == "release") < 1e-12 * backend.energies().released
    e = backend.energies()
    assert e.conserved + e.released == pytest.approx(e.external + backend.initial_energy(), rel=1e-10)
    # Up to the first kill the run is the one that only detects hoop tension: same releases,
    # and the detection of the first kill at the same instant with the same value.
    first_kill = min(e.step for e in events if e.kind == "kill")
    _, _, watched = ring_run(tmp_path, {**mixed, "t": "none"}, steps=first_kill)
    before = [e for e in events if e.step <= first_kill]
    assert [(e.step, e.kind if e.kind != "kill" else "detected", e.direction, e.index, e.time, e.value)
            for e in before] == [(e.step, e.kind, e.direction, e.index, e.time, e.value) for e in watched]


def test_per_direction_actions_are_checked():
    mesh, tie = split_nodes(rectangle(2 * H, 2 * H, 2, 2))
    couples = CoupleSets(mesh, tie)
    with pytest.raises(InputError, match="one action for each"):
        ElementStressRule(("x", "y"), {"x": "ties"}, couples=couples)
    with pytest.raises(InputError, match=r"criterion.action \(y\)"):
        ElementStressRule(("x", "y"), {"x": "ties", "y": "split"}, couples=couples)
    with pytest.raises(InputError, match="hoop tension cannot split"):
        ElementStressRule(("x", "t"), {"x": "ties", "t": "ties"}, couples=couples)
    with pytest.raises(InputError, match="couple sets"):
        ElementStressRule(("x", "t"), {"x": "ties", "t": "erode"})
    rule = ElementStressRule(("x", "t"), {"x": "none", "t": "none"})
    assert not rule.changes_topology and rule.actions == ("none", "none")
