"""The GetDP backend on solid meshes (tetrahedra, hexahedra): restarts, stresses, the agreement
with the numpy backend where implicit and explicit must agree, ties, releases and kills.

Closed forms and exact identities: a restart continues the same recurrence (blocks equal one
launch); the stresses from GetDP's displacements equal its own print; the energy of the
three-level recurrence balances the work to round-off only if the adapter's mass and stiffness
are GetDP's; a bar under a slow, smooth traction is in uniaxial stress σxx = p(t); the
homogeneous ramp of strength-rate is wave-free (every scheme integrates it exactly); the
consistent mass conserves Σ M v of a free body through releases.
"""

from __future__ import annotations

import numpy as np
import pytest
from conftest import require_solver
from test_getdp import MATERIAL, H

from icrit.discrete.couples import CoupleSets
from icrit.errors import InputError
from icrit.model.loads import (
    Constant,
    InitialVelocity,
    PrescribedVelocity,
    Pressure,
    Step,
    Symmetry,
    Tabulated,
    Traction,
    Trapezoid,
)
from icrit.model.meshing import split_nodes
from icrit.model.problem import Problem
from icrit.model.volume_mesh import box
from icrit.results.files import ResultsWriter
from icrit.rules.element import ElementStressRule
from icrit.run.backend import SOLID_STRESS_COMPONENTS, get_backend
from icrit.run.orchestrator import Orchestrator, Setup


@pytest.fixture(autouse=True)
def _solver():
    require_solver("getdp")


def smooth_velocity(points):
    x, y, z = (points[:, i] / H for i in range(3))
    return np.column_stack([np.sin(0.7 * x + 0.3 * y), np.cos(0.4 * x - 0.9 * z), np.sin(0.5 * y + 0.6 * z)])


def box_problem(cell_type="tet", loads=None, tie=None, mesh=None):
    mesh = mesh if mesh is not None else box(4 * H, 2 * H, 2 * H, 4, 2, 2, cell_type=cell_type)
    if loads is None:
        loads = (InitialVelocity(smooth_velocity), Pressure("xmax", Step(1e6)), Symmetry("zmin", 2))
    return Problem(mesh, (MATERIAL,), "solid", tuple(loads), tie=tie)


# ------------------------------------------------------------------ restarts and stresses
#: The hexahedral variant of a test whose tetrahedral one runs by default (-m long: 2-3 s more;
#: the hexahedra's default test is the energy balance, which checks their 2×2×2 quadrature).
HEX_LONG = pytest.param("hex", marks=pytest.mark.long, id="hex")


def twin_runs(tmp_path, cell_type, blocks, options=({}, {}), cells=None, components=SOLID_STRESS_COMPONENTS):
    """Two GetDP backends on the same box, the same substep and watch, advanced by the launches
    ``blocks[i]`` (substeps each) with ``options[i]``."""
    out = []
    for i, (sizes, opts) in enumerate(zip(blocks, options, strict=True)):
        backend = get_backend("getdp")(box_problem(cell_type), tmp_path / f"run{i}", opts)
        backend.start(0.9 * backend.critical_dt())
        backend.watch(cells, components)
        for n in sizes:
            backend.advance(n)
        out.append(backend)
    return out


@pytest.mark.parametrize("cell_type", ["tet", HEX_LONG])
def test_blocks_of_restarts_equal_one_launch(tmp_path, cell_type):
    one, two = twin_runs(tmp_path, cell_type, ((12,), (5, 7)))
    # A restart from the two last solutions written back to the .res continues the same
    # recurrence; only the 17-digit text round trip of the solutions differs.
    for field in ("displacement", "velocity"):
        reference = one.nodal_field(field)
        assert reference.shape == (one.problem.mesh.n_nodes, 3) and np.abs(reference[:, 2]).max() > 0
        np.testing.assert_allclose(two.nodal_field(field), reference, rtol=0, atol=1e-10 * np.abs(reference).max())
    stress = one.element_stress()
    np.testing.assert_allclose(two.element_stress(), stress, rtol=0, atol=1e-9 * np.abs(stress).max())
    assert one.last_frames.stress.shape == (12, one.problem.mesh.n_cells, 6)
    np.testing.assert_array_equal(one.last_frames.nodal["displacement"][-1], one.nodal_field("displacement"))


@pytest.mark.parametrize("cell_type", ["tet", HEX_LONG])
def test_stresses_from_displacements_equal_getdp_print(tmp_path, cell_type):
    """The six centroid stresses (xx, yy, zz, yz, xz, xy) from GetDP's displacements = its own
    ElementTable print (Depth 0), in any order of components asked."""
    n_cells = box_problem(cell_type).mesh.n_cells
    ours, theirs = (b.last_frames.stress for b in twin_runs(
        tmp_path, cell_type, ((6,), (6,)), ({"stresses": "python"}, {"stresses": "getdp"}),
        cells=np.arange(0, n_cells, 3), components=("yz", "xx", "xy", "zz", "xz", "yy")))
    # The same D B u at the same point; GetDP prints 16 significant digits.
    np.testing.assert_allclose(ours, theirs, rtol=0, atol=1e-12 * np.abs(theirs).max())
    assert np.all(np.abs(theirs).max(axis=(0, 1)) > 0)          # every component is exercised


def block_energies(backend, n):
    """(kinetic, strain, external work) after each substep of one launch of ``n`` substeps."""
    backend.advance(n)
    return backend.last_frames.energy


@pytest.mark.parametrize("cell_type", ["tet", "hex"])
def test_energy_balance_shows_the_matrices_are_getdps(tmp_path, cell_type):
    """Kinetic + strain - work balances to round-off only if the adapter's consistent mass,
    stiffness and face loads are those GetDP integrates (4-point tetrahedra, 2×2×2 hexahedra)."""
    backend = get_backend("getdp")(box_problem(cell_type), tmp_path)
    backend.start(0.9 * backend.critical_dt())
    initial = backend.energies().conserved                # kinetic + strain at the start
    energy = np.concatenate([block_energies(backend, n) for n in (5, 4)])
    balance = energy[:, :2].sum(axis=1) - energy[:, 2] - initial
    assert energy[-1, 2] != 0.0 and energy[-1, 1] > 0
    # Exact in exact arithmetic; GetDP's solver error and the restarts leave ~1e-14.
    assert np.max(np.abs(balance)) < 1e-9 * np.max(energy[:, :2].sum(axis=1))


def test_stability_limits_are_the_numpy_backends(tmp_path):
    """The substep comes from the discrete layer's explicit bound (lumped mass, held dofs left out),
    the numpy backend's, also after a symmetry plane is partly released and cells die."""
    problem = box_problem(loads=(InitialVelocity((1.0, 0.0, 0.0)), Symmetry("ymin", 1), Symmetry("ymax", 1),
                                 Symmetry("zmin", 2), Symmetry("zmax", 2), Pressure("xmax", Step(1e6))))
    reference = get_backend("numpy")(problem, tmp_path / "numpy")
    backend = get_backend("getdp")(problem, tmp_path / "getdp")

    def limits():
        # The same element matrices and lumped masses: the element bound agrees to eigvalsh's
        # round-off, the tied limit (dense eigvalsh on this small mesh) likewise.
        ours, theirs = ([b.critical_dt(released=True), b.critical_dt()] for b in (backend, reference))
        np.testing.assert_allclose(ours, theirs, rtol=1e-12)
        return theirs

    before = limits()
    released = problem.mesh.nodes_of("ymin")[:4]
    alive = np.ones(problem.mesh.n_cells, dtype=bool)
    alive[[0, 7]] = False
    for b in (reference, backend):
        b.release_constraint(released, 1)
        b.set_alive(alive)
    after = limits()
    assert after != before                                 # the changes moved the limits


def test_refusals(tmp_path):
    backend = get_backend("getdp")(box_problem(), tmp_path)
    with pytest.raises(InputError, match="component"):
        backend.constraint_force([0], 3)
    from icrit.errors import UnknownNameError

    with pytest.raises(UnknownNameError, match="zz"):
        backend.watch(None, ("tt",))


# ------------------------------------------------------------------ against numpy
def test_slow_traction_gives_the_uniaxial_stress_on_both_backends(tmp_path):
    """A bar held on three planes (x at xmin, y at ymin, z at zmin: free lateral contraction)
    pulled by a traction rising smoothly over many transit times is in quasi-static uniaxial
    stress: σxx = p(t), the other five components 0, on GetDP (implicit, consistent mass) and
    numpy (explicit, lumped) alike."""
    mesh = box(8 * H, 2 * H, 2 * H, 8, 2, 2, cell_type="tet")
    transit = 8 * H / np.sqrt(MATERIAL.E / MATERIAL.rho)       # bar-wave transit time of the length
    rise, amplitude = 60 * transit, 1e6
    times = np.linspace(0.0, rise, 61)
    history = Tabulated(tuple(times), tuple(amplitude * 0.5 * (1 - np.cos(np.pi * times / rise))))
    problem = box_problem(mesh=mesh, loads=(Traction("xmax", tx=history), Symmetry("xmin", 0),
                                            Symmetry("ymin", 1), Symmetry("zmin", 2)))
    stresses = {}
    for name in ("numpy", "getdp"):
        backend = get_backend(name)(problem, tmp_path / name, {"block_substeps": 400} if name == "getdp" else {})
        dt = 0.9 * backend.critical_dt()
        n = int(np.ceil(rise / dt))
        backend.start(rise / n)
        backend.watch(None, SOLID_STRESS_COMPONENTS)
        backend.advance(n)
        stresses[name] = np.array(backend.element_stress())
    for name, s in stresses.items():
        # The quasi-static error of a smooth rise over T = 60 transit times: the dynamic part is
        # of order (π transit / T)² p ~ 3e-3 p (measured on σxx: 1.1e-3 numpy, 1.3e-3 GetDP).
        np.testing.assert_allclose(s[:, 0], amplitude, rtol=5e-3, err_msg=name)
        assert np.abs(s[:, 1:]).max() < 5e-3 * amplitude, name
    # The two schemes differ by their small dynamic parts only (consistent vs lumped mass:
    # measured 3.6e-4 p).
    np.testing.assert_allclose(stresses["getdp"], stresses["numpy"], rtol=0, atol=2e-3 * amplitude)


def first_event_time(tmp_path, setup, backend, options=None):
    setup.backend_options = dict(options or {})
    summary = Orchestrator(setup, backend, tmp_path / backend, store=ResultsWriter, progress=False).run()
    return summary["first_event_time"]


def test_strength_rate_bar_fractures_when_numpy_does(tmp_path):
    """The homogeneous ramp of strength-rate in a solid: end velocities along x and the matching
    initial velocity field (lateral contraction ν), so the bar stays in uniaxial stress
    σxx = rate t without waves; criterion (5) is first met at the same time on both backends."""
    from icrit.criterion.closed_forms import ramp_fracture_time

    rate = 1e13
    mesh = box(4 * MATERIAL.d, MATERIAL.d, MATERIAL.d, 4, 1, 1, cell_type="tet")
    strain_rate = rate / MATERIAL.E
    middle = mesh.points.min(axis=0) + 0.5 * np.ptp(mesh.points, axis=0)
    gradient = np.diag([strain_rate, -MATERIAL.nu * strain_rate, -MATERIAL.nu * strain_rate])
    length = np.ptp(mesh.points[:, 0])
    loads = (InitialVelocity(lambda p: (p - middle) @ gradient.T),
             PrescribedVelocity("xmin", 0, Constant(-0.5 * strain_rate * length)),
             PrescribedVelocity("xmax", 0, Constant(0.5 * strain_rate * length)))
    problem = Problem(mesh, (MATERIAL,), "solid", loads)
    t_star = ramp_fracture_time(rate, MATERIAL.sigma_c, MATERIAL.tau)
    times = {}
    for backend in ("numpy", "getdp"):
        setup = Setup(problem=problem, rules=[ElementStressRule(("x",), "none")], t_end=1.5 * t_star,
                      dt_max=MATERIAL.tau / 20, stop_after_events=1)
        times[backend] = first_event_time(tmp_path, setup, backend)
    # Wave-free: both schemes integrate the motion exactly (GetDP too: its restarts are
    # corrected), so both meet (5) at the closed form to the substep (τ/20 of a t* of 7.7 τ:
    # 0.65 %; t* falls on a substep here, measured equal to 1e-15), and at the same substep as
    # each other (measured 4e-15 apart; 1e-9 leaves room for the solvers' summation order).
    assert times["numpy"] == pytest.approx(t_star, rel=1e-2)
    assert times["getdp"] == pytest.approx(times["numpy"], rel=1e-9)


def test_pulse_threshold_strip_fractures_when_numpy_does(tmp_path):
    """A strip in uniaxial strain (y and z held on its sides) pulled by a rectangular pressure
    pulse on one end: criterion (5) first met within 1 % of numpy's time."""
    h = MATERIAL.d / 4
    mesh = box(60 * h, h, h, 60, 1, 1, cell_type="tet")
    pulse = Trapezoid(-2.0 * MATERIAL.sigma_c, rise=0.0, plateau=3 * MATERIAL.tau, decay=0.0)
    loads = (Pressure("xmin", pulse), Symmetry("ymin", 1), Symmetry("ymax", 1),
             Symmetry("zmin", 2), Symmetry("zmax", 2))
    problem = Problem(mesh, (MATERIAL,), "solid", loads)
    times = {}
    for backend in ("numpy", "getdp"):
        setup = Setup(problem=problem, rules=[ElementStressRule(("x",), "none")], t_end=2 * MATERIAL.tau,
                      dt_max=MATERIAL.tau / 100, stop_after_events=1)
        times[backend] = first_event_time(tmp_path, setup, backend)
    # The loaded cells fracture at ~τ/2. The implicit consistent-mass scheme spreads the front
    # over about a cell ahead of the explicit one, so the loaded cells see the pulse earlier by a
    # fraction of the cell's transit time h/c: measured -4.4 % at h = d, -0.75 % at d/2,
    # -0.30 % at h = d/4 (here); 1 % bounds it.
    assert times["numpy"] < MATERIAL.tau
    assert times["getdp"] == pytest.approx(times["numpy"], rel=1e-2)


# ------------------------------------------------------------------ ties, releases and kills
def test_release_keeps_the_state_and_conserves_momentum(tmp_path):
    """Releasing couple sets splits sites: every node keeps its displacement and velocity (Σ m v
    unchanged, as the numpy backend's release), the split copies then move apart, and the free
    body's Σ M v (consistent mass: the recurrence conserves it) stays what it was."""
    mesh, tie = split_nodes(box(4 * H, 2 * H, 2 * H, 4, 2, 2, cell_type="tet"))
    problem = box_problem(mesh=mesh, loads=(InitialVelocity(smooth_velocity),), tie=tie)
    backend = get_backend("getdp")(problem, tmp_path)
    backend.start(0.9 * backend.critical_dt())
    backend.advance(4)
    consistent = np.asarray(backend._M.sum(axis=1)).ravel().reshape(-1, 3)[:, 0]
    u_before = backend.nodal_field("displacement").copy()
    v_before = backend.nodal_field("velocity").copy()
    # Release every couple set on the plane x = 2 h in x, as criterion (5) would.
    couples = CoupleSets(mesh, tie)
    sites = couples.sites()
    assert couples.release(sites[np.isclose(couples.positions[sites, 0], 2 * H)], "x")
    new_tie = couples.tie
    backend.set_tie(new_tie)
    # Every node keeps its state, so Σ m v is unchanged whatever the masses.
    np.testing.assert_array_equal(backend.nodal_field("displacement"), u_before)
    np.testing.assert_array_equal(backend.nodal_field("velocity"), v_before)
    # Splitting loses no energy: what is booked is the round-off of recomputing ½ v̇ᵀMv̇ + ½ ūᵀKū
    # on the new sites (measured 1e-20 J of 1.6e-5 J).
    energies = backend.energies()
    assert abs(energies.released) < 1e-12 * (energies.kinetic + energies.strain)
    momentum = consistent @ v_before
    backend.advance(6)
    u = backend.nodal_field("displacement")
    gap = np.abs(u[new_tie] - u[tie]).max()             # one side of each cut site against the other
    assert gap > 1e-3 * np.abs(u).max()                      # the two faces of the cut separate
    # The consistent-mass recurrence conserves Σ M v of a free body (K of a rigid motion is 0);
    # the central-difference velocities of the substeps carry it to round-off.
    consistent = np.asarray(backend._M.sum(axis=1)).ravel().reshape(-1, 3)[:, 0]
    np.testing.assert_allclose(consistent @ backend.nodal_field("velocity"), momentum,
                               rtol=0, atol=1e-10 * (consistent @ np.abs(v_before)).max())


def test_killed_cells_carry_no_stress_and_book_their_energy(tmp_path):
    """Element death as on the numpy backend: the killed cells' stress is 0 at once and stays 0,
    and their kinetic and strain energy is booked as released."""
    backend = get_backend("getdp")(box_problem(), tmp_path)
    backend.start(0.9 * backend.critical_dt())
    backend.watch(None, SOLID_STRESS_COMPONENTS)
    backend.advance(4)
    before = backend.energies()
    alive = np.ones(backend.problem.mesh.n_cells, dtype=bool)
    killed = [0, 11, 50]
    alive[killed] = False
    stress_before = backend.last_frames.stress[-1].copy()
    backend.set_alive(alive)
    after = backend.energies()
    # Right after the kill: the killed cells carry no stress, the others keep theirs, and the
    # block's frames are left as they were.
    assert np.all(backend.element_stress()[killed] == 0.0)
    np.testing.assert_array_equal(backend.element_stress()[alive], stress_before[alive])
    np.testing.assert_array_equal(backend.last_frames.stress[-1], stress_before)
    # The killed cells take their kinetic and strain energy with them (numpy's semantics).
    assert after.released > 0
    assert after.kinetic + after.strain + after.released == pytest.approx(before.kinetic + before.strain, rel=1e-12)
    backend.advance(4)
    stress = backend.element_stress()
    assert np.all(stress[killed] == 0.0) and np.abs(stress[alive]).max() > 0
