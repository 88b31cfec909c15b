"""The numpy reference backend: waves, stability limit, energies, ties, element death, roll-back.

Closed forms: the dilatational wave speed c_d = sqrt((λ+2μ)/ρ); the stability
limit h/c_d of a uniaxial-strain strip (the lumped-mass chain has ω_max = 2c/h);
exact discrete energy conservation of the leapfrog scheme; momentum conservation
of a release; the separable (exactly one-dimensional) axisymmetric column.
"""

from __future__ import annotations

import contextlib
import math

import numpy as np
import pytest

from icrit.discrete import fem
from icrit.errors import InputError, StabilityError, UnknownNameError
from icrit.model.loads import (
    Constant,
    InitialVelocity,
    PrescribedDisplacement,
    PrescribedVelocity,
    Pressure,
    Ramp,
    Step,
    Symmetry,
    Traction,
    Trapezoid,
)
from icrit.model.materials import Material
from icrit.model.mesh import Mesh, rectangle
from icrit.model.problem import Problem

try:
    from icrit.adapters.numpy_backend import SAFETY, NumpyBackend
except ModuleNotFoundError:       # source tree without an install: icrit.adapters is the top-level adapters/
    from adapters.numpy_backend import SAFETY, NumpyBackend

MATERIAL = Material("test-pmma", rho=1180.0, E=3.3e9, nu=0.35, sigma_c=72e6, K_IC=1.7e6, tau=1e-6)
H = 1e-3                                       # cell size in m
LAM = MATERIAL.lame_lambda
MU = MATERIAL.shear_modulus
C_D = math.sqrt((LAM + 2 * MU) / MATERIAL.rho)
P = 1e6                                        # load amplitude in Pa


def make(mesh, loads=(), analysis="plane_strain", tie=None, tmp_path=".", **options):
    return NumpyBackend(Problem(mesh, (MATERIAL,), analysis, tuple(loads), tie=tie), tmp_path, options)


def smooth_velocity(points):
    x, y = points[:, 0] / H, points[:, 1] / H
    return np.column_stack([np.sin(0.7 * x + 0.3 * y), np.cos(0.4 * x - 0.9 * y)])


def split_mesh(mesh: Mesh):
    """Every cell gets nodes of its own; ``tie`` makes the coincident nodes one site again."""
    n_cells, nen = mesh.cells.shape
    points = mesh.points[mesh.cells].reshape(-1, 2)
    cells = np.arange(n_cells * nen).reshape(n_cells, nen)
    original = mesh.cells.ravel()
    _, first = np.unique(original, return_index=True)
    tie = first[original]
    directed = {}
    for e in range(n_cells):
        for i in range(nen):
            j = (i + 1) % nen
            directed[(mesh.cells[e, i], mesh.cells[e, j])] = (cells[e, i], cells[e, j])
    groups = {name: np.array([directed[(a, b)] for a, b in edges]) for name, edges in mesh.edge_groups.items()}
    return Mesh(points, cells, mesh.cell_type, edge_groups=groups), tie, original


def graded_mesh(cell_type="quad"):
    xs = H * np.array([0, 1, 2.2, 3.1, 4.5, 5.5, 6.3, 7.6, 9.0])
    ys = H * np.array([0, 0.8, 2.0, 2.9, 4.0])
    return rectangle(0, 0, 0, 0, x_coords=xs, y_coords=ys, cell_type=cell_type)


def node_masses(mesh, alive=None):
    m = fem.lumped_mass(mesh.points[mesh.cells], MATERIAL.rho, mesh.cell_type, "plane_strain")
    if alive is not None:
        m = m * alive[:, None]
    return np.bincount(mesh.cells.ravel(), weights=m.ravel(), minlength=mesh.n_nodes)


def total_energy(backend):
    e = backend.energies()
    return e.conserved + e.released - e.external         # the leapfrog energy's balance


# ------------------------------------------------------------------ waves and stability
@pytest.mark.parametrize("analysis", ["plane_strain", "plane_stress"])
def test_stability_limit_of_a_uniaxial_strain_strip_is_h_over_cd(tmp_path, analysis):
    mesh = rectangle(50 * H, H, 50, 1)
    backend = make(mesh, [Symmetry("top", 1), Symmetry("bottom", 1)], analysis=analysis, tmp_path=tmp_path)
    c = MATERIAL.c_d(analysis)                  # sqrt((λ+2μ)/ρ), or sqrt(E/(ρ(1-ν²))) in plane stress
    # The strip is a 1D chain with lumped masses: ω_max = 2 c / h, so 2/ω_max = h / c.
    # Lanczos converges to 1e-10; the estimate is rounded to the safe side.
    assert backend.critical_dt() == pytest.approx(H / c, rel=1e-8)
    assert backend.critical_dt() <= H / c * (1 + 1e-14)
    assert backend.critical_dt(released=True) <= backend.critical_dt()


def test_element_bound_follows_the_material_of_each_cell(tmp_path):
    mesh = rectangle(8 * H, 4 * H, 8, 4)
    stiff = Material("stiff", rho=2000.0, E=4 * MATERIAL.E, nu=0.25, sigma_c=1e8, K_IC=1e6, tau=1e-6)
    right = (mesh.centroids()[:, 0] > 4 * H).astype(int)

    def bound(materials, material_of_cell):
        problem = Problem(mesh, materials, "plane_strain", (), material_of_cell=material_of_cell)
        return NumpyBackend(problem, tmp_path).critical_dt(released=True)

    mixed = bound((MATERIAL, stiff), right)
    # The bound is a maximum over cells: the mixed mesh is limited by its faster material.
    assert mixed == pytest.approx(min(bound((MATERIAL,), None), bound((stiff,), None)), rel=1e-12)
    assert bound((stiff,), None) < bound((MATERIAL,), None)


def test_thickness_scales_forces_and_masses_alike(tmp_path):
    mesh = graded_mesh()
    loads = (Pressure("left", Constant(P)), Symmetry("bottom", 1))
    runs = []
    for thickness in (1.0, 0.01):
        backend = NumpyBackend(Problem(mesh, (MATERIAL,), "plane_stress", loads, thickness=thickness), tmp_path)
        backend.start(1e-8)
        backend.advance(100)
        runs.append((backend.nodal_field("displacement"), backend.energies()))
    # Same displacements (round-off of a common factor); energies per thickness.
    np.testing.assert_allclose(runs[1][0], runs[0][0], rtol=0, atol=1e-12 * np.abs(runs[0][0]).max())
    assert runs[1][1].external == pytest.approx(0.01 * runs[0][1].external, rel=1e-12)


@pytest.mark.parametrize("cell_type", ["quad", "tri"])
@pytest.mark.parametrize("analysis", ["plane_strain", "plane_stress", "axisymmetric"])
def test_element_bound_never_exceeds_the_global_limit(tmp_path, cell_type, analysis):
    mesh = graded_mesh(cell_type)
    backend = make(mesh, analysis=analysis, tmp_path=tmp_path)
    assert 0 < backend.critical_dt(released=True) <= backend.critical_dt() * (1 + 1e-12)


def front_arrival(tmp_path, dt_factor, probe=100, nx=200):
    """Half-amplitude arrival time of a step-pressure front at a probe cell, and the stress history."""
    mesh = rectangle(nx * H, H, nx, 1)
    backend = make(mesh, [Pressure("left", Step(P)), Symmetry("top", 1), Symmetry("bottom", 1)],
                   tmp_path=tmp_path)
    backend.watch([probe], ("xx",))
    backend.start(dt_factor * backend.critical_dt())
    x_probe = mesh.centroids()[probe, 0]
    history = [(0.0, 0.0)]
    while backend.time < 1.5 * x_probe / C_D:
        backend.advance(1)
        history.append((backend.time, backend.element_stress()[0, 0]))
    t, s = np.array(history).T
    i = int(np.argmax(s <= -0.5 * P))
    arrival = t[i - 1] + (t[i] - t[i - 1]) * (-0.5 * P - s[i - 1]) / (s[i] - s[i - 1])
    return arrival, x_probe, t, s


def test_stress_front_travels_at_the_dilatational_speed(tmp_path):
    arrival, x_probe, t, s = front_arrival(tmp_path, SAFETY)
    # Half-amplitude arrival at x / c_d within one element transit h / c_d (the dispersive
    # lag of the lumped-mass chain below the stability limit is a fraction of a transit).
    assert abs(arrival - x_probe / C_D) <= H / C_D
    # Behind the front the stress oscillates about the applied -P.
    late = s[t > arrival + 20 * H / C_D]
    assert np.mean(late) == pytest.approx(-P, rel=0.05)


def test_uniaxial_chain_is_exact_at_the_stability_limit(tmp_path):
    # At Δt = h / c_d the central-difference lumped-mass chain has no dispersion: the front
    # is sharp and arrives exactly at x / c_d (Δt is h / c_d to ~1e-10, hence the 1e-6 bar).
    arrival, x_probe, t, s = front_arrival(tmp_path, 1.0)
    assert abs(arrival - x_probe / C_D) <= 1e-6 * H / C_D


def test_start_refuses_a_step_above_the_limit_and_unstable_runs_are_caught(tmp_path):
    mesh = rectangle(10 * H, 4 * H, 10, 4)
    loads = [InitialVelocity(smooth_velocity)]
    backend = make(mesh, loads, tmp_path=tmp_path)
    limit = backend.critical_dt()
    with pytest.raises(InputError) as info:
        backend.start(1.01 * limit)
    assert info.value.field == "time.dt"
    assert f"{limit:.6g}" in str(info.value)
    backend.start(limit)                                   # the limit itself is accepted
    unstable = make(mesh, loads, tmp_path=tmp_path, allow_unstable=True)
    unstable.start(1.05 * limit)
    with pytest.raises(StabilityError, match=r"substep \d+"):
        unstable.advance(20000)
    with pytest.raises(UnknownNameError):
        make(mesh, loads, tmp_path=tmp_path, allow_unstabel=True)


# ------------------------------------------------------------------ energies
@pytest.mark.parametrize("cell_type", ["quad", "tri"])
def test_free_vibration_conserves_kinetic_plus_strain(tmp_path, cell_type):
    mesh = graded_mesh(cell_type)
    m = node_masses(mesh)

    def velocity(points):
        # Without net momentum: a drifting body would add the round-off of K applied to an
        # ever larger rigid displacement.
        v = smooth_velocity(points)
        return v - (m @ v) / m.sum()

    backend = make(mesh, [InitialVelocity(velocity)], tmp_path=tmp_path)
    backend.start(SAFETY * backend.critical_dt())
    e0 = backend.energies()
    assert e0.strain == 0.0 and e0.kinetic > 0
    backend.advance(5000)
    middle = backend.energies()
    backend.advance(5000)
    e1 = backend.energies()
    # Energy is exchanged (the check is not vacuous) ...
    assert middle.strain > 0.1 * e0.kinetic
    # ... and the leapfrog energy ½v₋Mv₊ + ½uᵀKu is conserved exactly up to round-off
    # (1e4 substeps; ~5e-14 is what round-off gives here).
    assert e1.conserved == pytest.approx(e0.conserved, rel=1e-12)
    assert e1.external == 0.0


@pytest.mark.parametrize("load_kind", ["pressure", "velocity", "displacement"])
def test_energy_balance_of_a_loaded_bar(tmp_path, load_kind):
    mesh = rectangle(40 * H, 2 * H, 40, 2)
    pulse = Trapezoid(P, rise=5 * H / C_D, plateau=10 * H / C_D, decay=5 * H / C_D)
    drive = {"pressure": Pressure("left", pulse),
             "velocity": PrescribedVelocity("left", 0, Trapezoid(1.0, 5 * H / C_D, 10 * H / C_D, 5 * H / C_D)),
             "displacement": PrescribedDisplacement("left", 0, Ramp(1.0))}[load_kind]
    backend = make(mesh, [drive, Symmetry("right", 0), Symmetry("bottom", 1)], tmp_path=tmp_path)
    backend.start(SAFETY * backend.critical_dt())
    backend.advance(300)
    e = backend.energies()
    assert e.external > 0
    # The discrete balance is exact; 1e-3 is the physical-accuracy bar, round-off gives ~1e-12.
    assert e.conserved == pytest.approx(e.external, rel=1e-9)


def test_energy_balance_with_a_load_applied_at_time_zero(tmp_path):
    mesh = rectangle(40 * H, H, 40, 1)
    pull = Trapezoid(-P, rise=0.0, plateau=10 * H / C_D, decay=0.0)     # rectangular pulse from t = 0
    backend = make(mesh, [Traction("left", tx=pull), Symmetry("top", 1), Symmetry("bottom", 1)],
                   tmp_path=tmp_path)
    dt = SAFETY * backend.critical_dt()
    backend.start(dt)
    e0 = backend.energies()
    # The leapfrog kinetic energy ½v₋Mv₊ at t = 0 is −Δt²/8 a₀ᵀMa₀ with a₀ = M⁻¹f(0) on the two
    # loaded nodes (each carries the force P h/2 and the mass ρ h²/4); external work starts there.
    force, mass = P * H / 2, MATERIAL.rho * H * H / 4
    offset = -dt**2 / 8 * 2 * force**2 / mass
    assert e0.conserved == pytest.approx(offset, rel=1e-12)
    assert e0.external == pytest.approx(offset, rel=1e-12)
    assert e0.kinetic == 0.0                         # the full-step velocity: the body is at rest
    backend.advance(100)
    e = backend.energies()
    # Exact discrete balance from rest, across the load's jumps: round-off only.
    assert e.conserved == pytest.approx(e.external, rel=1e-12)


def test_prescribed_displacement_is_imposed_every_step(tmp_path):
    mesh = rectangle(10 * H, 2 * H, 10, 2)
    rate = 0.3
    backend = make(mesh, [PrescribedDisplacement("right", 0, Ramp(rate)), Symmetry("left", 0)],
                   tmp_path=tmp_path)
    backend.start(SAFETY * backend.critical_dt())
    right = mesh.nodes_of("right")
    left = mesh.nodes_of("left")
    for _ in range(3):
        backend.advance(7)
        u = backend.nodal_field("displacement")
        # Imposed values, not integrated ones: exact.
        assert np.array_equal(u[right, 0], np.full(len(right), rate * backend.time))
        assert np.all(u[left, 0] == 0.0)


def test_traction_equals_the_equivalent_pressure(tmp_path):
    mesh = graded_mesh()
    a = make(mesh, [Pressure("top", Constant(P)), Symmetry("bottom", 1)], tmp_path=tmp_path)
    b = make(mesh, [Traction("top", ty=Constant(-P)), Symmetry("bottom", 1)], tmp_path=tmp_path)
    dt = SAFETY * a.critical_dt()
    for backend in (a, b):
        backend.start(dt)
        backend.advance(50)
    ua, ub = a.nodal_field("displacement"), b.nodal_field("displacement")
    # The top normal is +y, so a pressure P is the traction (0, -P): same nodal forces.
    np.testing.assert_allclose(ua, ub, rtol=0, atol=1e-13 * np.abs(ua).max())


# ------------------------------------------------------------------ ties and releases
@pytest.mark.parametrize("cell_type", ["quad", "tri"])
def test_tied_split_mesh_equals_the_conforming_mesh(tmp_path, cell_type):
    mesh = graded_mesh(cell_type)
    split, tie, original = split_mesh(mesh)
    loads = [Pressure("left", Trapezoid(P, 3 * H / C_D, 5 * H / C_D, 3 * H / C_D)), Symmetry("bottom", 1),
             PrescribedVelocity("right", 0, Constant(-0.1)), InitialVelocity(smooth_velocity)]
    conforming = make(mesh, loads, tmp_path=tmp_path)
    tied = make(split, loads, tie=tie, tmp_path=tmp_path)
    dt = SAFETY * conforming.critical_dt()
    assert tied.critical_dt() == pytest.approx(conforming.critical_dt(), rel=1e-8)
    for backend in (conforming, tied):
        backend.start(dt)
        backend.advance(400)
    u_conf = conforming.nodal_field("displacement")[original]
    u_tied = tied.nodal_field("displacement")
    # Same equations, summed in a different order: round-off only.
    np.testing.assert_allclose(u_tied, u_conf, rtol=0, atol=1e-12 * np.abs(u_conf).max())
    np.testing.assert_allclose(tied.element_stress(), conforming.element_stress(), rtol=0,
                               atol=1e-12 * np.abs(conforming.element_stress()).max())
    ec, et = conforming.energies(), tied.energies()
    assert et.kinetic == pytest.approx(ec.kinetic, rel=1e-12)
    assert et.external == pytest.approx(ec.external, rel=1e-12)


def test_release_conserves_momentum_and_carries_the_state(tmp_path):
    mesh = graded_mesh()
    split, tie, original = split_mesh(mesh)
    loads = [Pressure("left", Trapezoid(P, 3 * H / C_D, 5 * H / C_D, 3 * H / C_D)),
             InitialVelocity(smooth_velocity)]
    backend = make(split, loads, tie=tie, tmp_path=tmp_path)
    backend.start(SAFETY * backend.critical_dt(released=True))
    backend.advance(60)
    m = node_masses(split)
    # Split every couple set on the grid line x = 4.5 h into a left and a right set.
    x_line = 4.5 * H
    cell_x = split.centroids()[:, 0]
    on_line = np.abs(split.points[:, 0] - x_line) < 1e-9 * H
    right_nodes = np.flatnonzero(on_line & (cell_x[np.arange(split.n_nodes) // 4] > x_line))
    new_tie = tie.copy()
    for site in np.unique(tie[right_nodes]):
        members = right_nodes[tie[right_nodes] == site]
        new_tie[members] = members.min()
    u0, v0 = backend.nodal_field("displacement"), backend.nodal_field("velocity")
    energy0 = backend.energies().conserved
    backend.set_tie(new_tie)
    u1, v1 = backend.nodal_field("displacement"), backend.nodal_field("velocity")
    momentum0, momentum1 = m @ v0, m @ v1
    scale = m @ np.abs(v0)
    # Σ m v is unchanged to round-off: masses and forces of a split site add up to the old ones.
    np.testing.assert_allclose(momentum1, momentum0, rtol=0, atol=1e-14 * scale.max())
    assert np.array_equal(u1, u0)
    moved = np.flatnonzero(np.any(v1 != v0, axis=1))
    assert np.all(on_line[moved])                          # only nodes of split sites change velocity
    assert moved.size > 0
    # A release books no energy: u, v and the forces of every node are carried over.
    assert abs(backend.energies().released) <= 1e-12 * energy0
    # The released line opens under the later motion and the energy balance still holds.
    e_before = total_energy(backend)
    backend.advance(200)
    u = backend.nodal_field("displacement")
    pairs = [(members.min(), (tie == site).nonzero()[0].min()) for site in np.unique(tie[right_nodes])
             for members in [right_nodes[tie[right_nodes] == site]]]
    gap = max(np.abs(u[a] - u[b]).max() for a, b in pairs)
    assert gap > 1e-6 * np.abs(u).max()
    assert total_energy(backend) == pytest.approx(e_before, rel=1e-10)


def test_release_constraint_frees_a_symmetry_plane(tmp_path):
    mesh = rectangle(10 * H, 4 * H, 10, 4)
    backend = make(mesh, [Pressure("top", Constant(-P)), Symmetry("bottom", 1)], tmp_path=tmp_path)
    backend.start(SAFETY * backend.critical_dt())
    backend.advance(20)
    bottom = mesh.nodes_of("bottom")
    freed = bottom[mesh.points[bottom, 0] < 4.5 * H]
    held = np.setdiff1d(bottom, freed)
    e_before = total_energy(backend)
    backend.release_constraint(freed, 1)
    assert backend.energies().released == pytest.approx(0.0, abs=1e-14 * e_before)
    backend.advance(80)
    u = backend.nodal_field("displacement")
    assert np.all(u[held, 1] == 0.0)
    assert np.all(u[freed, 1] > 0.0)                       # pulled up by the tension on top
    assert total_energy(backend) == pytest.approx(e_before, rel=1e-10)
    with pytest.raises(InputError):
        backend.release_constraint(freed, 2)


# ------------------------------------------------------------------ element death
def test_element_kill_books_strain_and_kinetic_energy(tmp_path):
    mesh = rectangle(10 * H, 6 * H, 10, 6)
    backend = make(mesh, [InitialVelocity(smooth_velocity)], tmp_path=tmp_path)
    dt = SAFETY * backend.critical_dt(released=True)
    backend.start(dt)
    e0 = total_energy(backend)
    backend.advance(40)
    u_prev = backend.nodal_field("displacement")
    backend.advance(1)
    u_now = backend.nodal_field("displacement")
    # Kill the four cells around one interior node (it loses all its mass) and a fifth one.
    node = int(np.flatnonzero(np.all(np.abs(mesh.points - [4 * H, 3 * H]) < 1e-9 * H, axis=1))[0])
    killed = np.unique(np.concatenate([np.flatnonzero(np.any(mesh.cells == node, axis=1)), [7]]))
    alive = np.ones(mesh.n_cells, dtype=bool)
    alive[killed] = False
    backend.set_alive(alive)
    # Closed form of the booked energy (leapfrog form, see the module notes):
    # ½ u_{n-1}ᵀ k_e u_n per killed cell + ½ Δm v_{n-½}² per site, v_{n-½} = (u_n − u_{n-1}) / dt.
    xy = mesh.points[mesh.cells[killed]]
    ke = fem.element_stiffness(xy, fem.elasticity_matrix(MATERIAL.E, MATERIAL.nu, "plane_strain"), "quad",
                               "plane_strain")
    dofs = lambda u: u[mesh.cells[killed]].reshape(len(killed), -1)   # noqa: E731
    strain = 0.5 * np.einsum("ei,eij,ej->", dofs(u_prev), ke, dofs(u_now))
    dm = node_masses(mesh) - node_masses(mesh, alive)
    v_half = (u_now - u_prev) / dt
    kinetic = 0.5 * dm @ (v_half**2).sum(axis=1)
    released = backend.energies().released
    assert strain > 0 and kinetic > 0
    # u_{n-1} is rebuilt from u_n and v_{n-½}: round-off of the difference only.
    assert released == pytest.approx(strain + kinetic, rel=1e-9)
    # The node without mass is frozen; the rest conserves energy with the booked release.
    backend.advance(500)
    assert np.all(backend.nodal_field("velocity")[node] == 0.0)
    assert np.array_equal(backend.nodal_field("displacement")[node], u_now[node])
    assert np.all(np.isfinite(backend.nodal_field("displacement")))
    assert total_energy(backend) == pytest.approx(e0, rel=1e-10)
    assert np.all(backend.cell_field("stress")[killed] == 0.0)


# ------------------------------------------------------------------ roll-back and fields
def test_checkpoint_restore_reproduces_the_run_bit_for_bit(tmp_path):
    mesh = graded_mesh()
    split, tie, _ = split_mesh(mesh)
    loads = [Pressure("left", Trapezoid(P, 3 * H / C_D, 5 * H / C_D, 3 * H / C_D)), Symmetry("bottom", 1),
             InitialVelocity(smooth_velocity)]
    backend = make(split, loads, tie=tie, tmp_path=tmp_path)
    backend.start(SAFETY * backend.critical_dt(released=True))
    backend.advance(30)
    state = backend.checkpoint()

    def run():
        backend.advance(20)
        alive = np.ones(split.n_cells, dtype=bool)
        alive[5] = False
        backend.set_alive(alive)
        new_tie = tie.copy()
        new_tie[split.cells[10]] = split.cells[10]              # cell 10 comes loose
        backend.set_tie(new_tie)
        backend.advance(20)
        return (backend.nodal_field("displacement"), backend.nodal_field("velocity"),
                backend.element_stress().copy(), backend.energies(), backend.time)

    first = run()
    backend.restore(state)
    assert backend.step_index == 30
    second = run()
    for a, b in zip(first[:3], second[:3], strict=True):
        assert np.array_equal(a, b)
    assert first[3] == second[3] and first[4] == second[4]


def test_fields_watch_and_errors(tmp_path):
    mesh = rectangle(6 * H, 3 * H, 6, 3)
    backend = make(mesh, [InitialVelocity((1.0, -2.0))], tmp_path=tmp_path)
    backend.start(SAFETY * backend.critical_dt())
    backend.advance(5)
    # A uniform velocity is a rigid translation: no stress, u = v t.
    np.testing.assert_allclose(backend.nodal_field("velocity"), np.tile([1.0, -2.0], (mesh.n_nodes, 1)), rtol=1e-14)
    np.testing.assert_allclose(backend.nodal_field("displacement"), np.tile([1.0, -2.0], (mesh.n_nodes, 1))
                               * backend.time, rtol=1e-12)
    assert backend.nodal_field("acceleration").shape == (mesh.n_nodes, 2)
    assert backend.cell_field("stress").shape == (mesh.n_cells, 3)
    backend.watch([4, 2], ("xy", "xx"))
    assert backend.element_stress().shape == (2, 2)
    with pytest.raises(UnknownNameError):
        backend.watch([0], ("tt",))                         # hoop stress only in axisymmetric runs
    with pytest.raises(InputError):
        backend.watch([0, 0], ("xx",))
    with pytest.raises(UnknownNameError):
        backend.nodal_field("pressure")
    with pytest.raises(ValueError):
        backend.element_stress()[0, 0] = 1.0                 # a read-only view of the kernel's buffer


def test_watched_stress_is_the_stress_of_the_current_state(tmp_path):
    mesh = graded_mesh("tri")
    backend = make(mesh, [InitialVelocity(smooth_velocity)], tmp_path=tmp_path)
    backend.start(SAFETY * backend.critical_dt())
    backend.watch([3, 11, 0], ("yy", "xy", "xx"))
    backend.advance(17)
    full = backend.cell_field("stress")
    # Kernel values (computed inside the substep) against the operator applied afterwards.
    np.testing.assert_allclose(backend.element_stress(), full[[3, 11, 0]][:, [1, 2, 0]], rtol=1e-12,
                               atol=1e-12 * np.abs(full).max())


# ------------------------------------------------------------------ axisymmetric
def test_axisymmetric_column_is_exactly_the_one_dimensional_chain(tmp_path):
    # Lateral u_r = 0 at r = R (and u_r = 0 on the axis, automatic): uniaxial strain along z.
    # The discrete problem separates: every radial line is the same 1D chain as a plane-strain
    # strip with u_y held, with σ_rr = σ_θθ = ν/(1-ν) σ_zz in every cell.
    nz, nr = 60, 3
    column = rectangle(nr * H, nz * H, nr, nz)
    strip = rectangle(nz * H, H, nz, 1)
    axi = make(column, [Pressure("top", Step(P)), Symmetry("right", 0)], analysis="axisymmetric",
               tmp_path=tmp_path)
    plane = make(strip, [Pressure("right", Step(P)), Symmetry("top", 1), Symmetry("bottom", 1)],
                 tmp_path=tmp_path)
    dt = 0.8 * min(axi.critical_dt(), plane.critical_dt())
    for backend in (axi, plane):
        backend.start(dt)
        backend.advance(120)
    u_axi = axi.nodal_field("displacement")
    u_plane = plane.nodal_field("displacement")
    z = column.points[:, 1]
    x_bottom = strip.points[strip.points[:, 1] == 0.0]
    chain = u_plane[strip.points[:, 1] == 0.0, 0][np.searchsorted(x_bottom[:, 0], z - 1e-12 * H)]
    scale = np.abs(chain).max()
    assert scale > 0
    # Same recurrence, different summation order: round-off only.
    np.testing.assert_allclose(u_axi[:, 1], chain, rtol=0, atol=1e-10 * scale)
    np.testing.assert_allclose(u_axi[:, 0], 0.0, atol=1e-10 * scale)
    stress = axi.cell_field("stress")                        # rr, zz, rz, θθ
    ratio = MATERIAL.nu / (1 - MATERIAL.nu)
    smax = np.abs(stress[:, 1]).max()
    np.testing.assert_allclose(stress[:, 0], ratio * stress[:, 1], rtol=0, atol=1e-9 * smax)
    np.testing.assert_allclose(stress[:, 3], ratio * stress[:, 1], rtol=0, atol=1e-9 * smax)
    np.testing.assert_allclose(stress[:, 2], 0.0, atol=1e-9 * smax)
    axi.watch(None, ("tt",))
    assert axi.element_stress().shape == (column.n_cells, 1)


def test_axisymmetric_translation_carries_the_mass_per_radian(tmp_path):
    a, b, height = 2 * H, 6 * H, 3 * H
    mesh = rectangle(b - a, height, 4, 3, x0=a, cell_type="tri")
    v = 3.0
    backend = make(mesh, [InitialVelocity((0.0, v))], analysis="axisymmetric", tmp_path=tmp_path)
    backend.start(SAFETY * backend.critical_dt())
    backend.advance(10)
    e = backend.energies()
    # Rigid motion along z: no strain; kinetic energy ½ ρ v² ∫ r dA = ½ ρ v² (b² − a²)/2 · height.
    # (K applied to a rigid motion: round-off of the element sums only.)
    assert e.strain == pytest.approx(0.0, abs=1e-12 * e.kinetic)
    assert e.kinetic == pytest.approx(0.5 * MATERIAL.rho * v**2 * 0.5 * (b**2 - a**2) * height, rel=1e-12)


def test_bytes_per_cell_are_reported(tmp_path):
    backend = make(rectangle(20 * H, 20 * H, 20, 20), tmp_path=tmp_path)
    report = backend.bytes_per_cell()
    # One shared element table for a structured mesh; per-cell arrays and site state dominate.
    assert 50 < report["hot"] < 400 and report["tables"] < 10
    assert report["total"] >= report["hot"]


# ------------------------------------------------------------------ initial displacement (static preload)
from icrit.model.loads import InitialDisplacement  # noqa: E402


def preload_loads(analysis):
    loads = (Traction("right", tx=Constant(P), ty=Constant(0.3 * P)), Pressure("top", Constant(2 * P)),
             Symmetry("bottom", 1))
    # Plane runs also need x held; axisymmetric runs have the axis r = 0 (left edge) held.
    return loads + ((Symmetry("left", 0),) if analysis != "axisymmetric" else ())


@pytest.mark.parametrize("cell_type", ["quad", "tri"])
@pytest.mark.parametrize("analysis", ["plane_strain", "axisymmetric"])
def test_static_preload_with_its_loads_stays_at_rest(tmp_path, cell_type, analysis):
    mesh = graded_mesh(cell_type)
    loads = preload_loads(analysis)
    u0 = fem.static_solution(Problem(mesh, (MATERIAL,), analysis, loads))
    backend = make(mesh, loads + (InitialDisplacement(u0),), analysis=analysis, tmp_path=tmp_path)
    backend.start(SAFETY * backend.critical_dt())
    e0 = backend.energies()
    # Clapeyron: the strain energy of the equilibrium state is half the work of the loads on it.
    force = fem.load_pattern(mesh, loads, analysis).forces(0.0, mesh.n_nodes)
    assert backend.initial_energy() == pytest.approx(0.5 * np.sum(force * u0), rel=1e-10)
    assert e0.strain == pytest.approx(backend.initial_energy(), rel=1e-12)
    backend.advance(3000)
    u = backend.nodal_field("displacement")
    e = backend.energies()
    # Equilibrium to round-off (the backend's element matrices are the static solve's, shared
    # by cells of one shape up to 2^-40 of the cell size): measured ~1e-13 of u0.
    assert np.abs(u - u0).max() <= 1e-10 * np.abs(u0).max()
    assert abs(e.kinetic) <= 1e-18 * e.strain
    assert abs(e.external) <= 1e-12 * e.strain
    assert e.conserved - e.external == pytest.approx(backend.initial_energy(), rel=1e-12)


def test_initial_displacement_alone_vibrates_with_its_strain_energy(tmp_path):
    mesh = graded_mesh()
    loads = preload_loads("plane_strain")
    u0 = fem.static_solution(Problem(mesh, (MATERIAL,), "plane_strain", loads))
    holds = (Symmetry("left", 0), Symmetry("bottom", 1))
    backend = make(mesh, holds + (InitialDisplacement(u0), InitialVelocity(smooth_velocity)), tmp_path=tmp_path)
    dt = SAFETY * backend.critical_dt()
    backend.start(dt)
    e0 = backend.initial_energy()
    m = node_masses(mesh)
    v0 = smooth_velocity(mesh.points)
    held = np.zeros_like(v0, dtype=bool)
    held[mesh.nodes_of("left"), 0] = True
    held[mesh.nodes_of("bottom"), 1] = True
    kinetic0 = 0.5 * np.sum(m[:, None] * np.where(held, 0.0, v0) ** 2)
    strain0 = 0.5 * np.sum(fem.load_pattern(mesh, loads, "plane_strain").forces(0.0, mesh.n_nodes) * u0)
    a0 = backend.nodal_field("acceleration")
    # Initial energy: the leapfrog form of ½v₀ᵀMv₀ + ½u₀ᵀKu₀ (the strain energy of the released
    # preload counts), i.e. minus Δt²/8 Σ m a₀² (a₀ = −M⁻¹Ku₀ ≠ 0: no load holds the preload now).
    assert e0 == pytest.approx(kinetic0 + strain0 - dt**2 / 8 * np.sum(m[:, None] * a0**2), rel=1e-10)
    assert backend.energies().external == 0.0        # no load, no work
    backend.advance(2000)
    e = backend.energies()
    assert e.kinetic > 0.1 * e0                      # the unloaded body springs back
    # Exact discrete conservation (no load): round-off only.
    assert e.conserved == pytest.approx(e0, rel=1e-12)
    assert e.external == 0.0


def test_initial_displacement_must_respect_held_components(tmp_path):
    mesh = rectangle(4 * H, 2 * H, 4, 2)
    field = np.zeros((mesh.n_nodes, 2))
    field[:, 1] = 1e-6                                 # lifts the bottom symmetry plane too
    backend = make(mesh, [Symmetry("bottom", 1), InitialDisplacement(field)], tmp_path=tmp_path)
    with pytest.raises(InputError) as info:
        backend.start(SAFETY * backend.critical_dt())
    assert info.value.field == "initial_displacement"
    with pytest.raises(InputError):
        make(mesh, [InitialDisplacement(field), InitialDisplacement(field)], tmp_path=tmp_path)
    with pytest.raises(InputError):
        make(mesh, [InitialDisplacement(np.zeros((3, 2)))], tmp_path=tmp_path).start(1e-9)


# ------------------------------------------------------------------ energy of the last change
def test_last_change_energy_is_what_the_change_booked(tmp_path):
    mesh = graded_mesh()
    split, tie, _ = split_mesh(mesh)
    backend = make(split, [InitialVelocity(smooth_velocity)], tie=tie, tmp_path=tmp_path)
    backend.start(SAFETY * backend.critical_dt(released=True))
    backend.advance(30)
    new_tie = tie.copy()
    new_tie[split.cells[4]] = split.cells[4]
    backend.set_tie(new_tie)
    # A split carries u, v and every node's momentum: nothing is removed.
    assert abs(backend.last_change_energy()) <= 1e-14 * backend.initial_energy()
    before = backend.energies().released
    alive = np.ones(split.n_cells, dtype=bool)
    alive[[2, 9]] = False
    backend.set_alive(alive)
    booked = backend.last_change_energy()
    assert booked > 0
    assert booked == backend.energies().released - before
    backend.set_alive(alive)                           # no change
    assert backend.last_change_energy() == 0.0


# ------------------------------------------------------------------ growth check
def noise_velocity(mesh, seed=3):
    v = np.random.default_rng(seed).standard_normal((mesh.n_nodes, 2))
    m = node_masses(mesh)
    return v - (m @ v) / m.sum()


def test_growth_check_stops_a_forced_run_within_a_few_substeps(tmp_path):
    mesh = rectangle(6 * H, 6 * H, 6, 6)
    v = noise_velocity(mesh)
    loads = [InitialVelocity(lambda p: v)]
    backend = make(mesh, loads, tmp_path=tmp_path, allow_unstable=True)
    limit = backend.critical_dt()
    backend.start(1.05 * limit)
    with pytest.raises(StabilityError, match="unstable time integration at substep") as info:
        backend.advance(10000)
    caught = backend.step_index
    # The unstable mode grows by ~1.9 per substep at 1.05 x the limit (|λ| = c + sqrt(c² − 1),
    # c = 2 (1.05)² − 1); from white noise the strain energy passes 100 x the energy scale in a
    # few substeps, far before overflow (~1000 substeps).
    assert caught <= 30
    assert "exceeds" in str(info.value)
    e = backend.energies()
    assert np.isfinite(e.kinetic) and np.isfinite(e.strain)
    assert np.all(np.isfinite(backend.nodal_field("displacement")))


def test_growth_check_never_fires_at_the_limit(tmp_path):
    mesh = rectangle(6 * H, 6 * H, 6, 6, cell_type="tri")
    v = noise_velocity(mesh, seed=5)
    backend = make(mesh, [InitialVelocity(lambda p: v)], tmp_path=tmp_path)
    backend.start(backend.critical_dt())
    e0 = backend.initial_energy()
    backend.advance(20000)
    e = backend.energies()
    # At the limit itself the top mode is marginal: large but bounded strain energy, and the
    # leapfrog energy conserved up to the round-off of that large mode (~S ε).
    assert e.conserved == pytest.approx(e0, rel=1e-6)


# ------------------------------------------------------------------ float32 state
def test_float32_state_follows_float64(tmp_path):
    mesh = graded_mesh()
    split, tie, _ = split_mesh(mesh)
    loads = [Pressure("left", Trapezoid(P, 3 * H / C_D, 5 * H / C_D, 3 * H / C_D)), Symmetry("bottom", 1),
             InitialVelocity(smooth_velocity)]
    runs = {}
    for precision in ("float64", "float32"):
        backend = make(split, loads, tie=tie, tmp_path=tmp_path, precision=precision)
        backend.start(1e-7 * H / 1e-3 * 0.5)
        backend.advance(100)
        new_tie = tie.copy()
        new_tie[split.cells[7]] = split.cells[7]
        backend.set_tie(new_tie)
        state = backend.checkpoint()
        backend.advance(100)
        first = backend.nodal_field("displacement").copy()
        backend.restore(state)
        backend.advance(100)
        assert np.array_equal(backend.nodal_field("displacement"), first)   # roll-back is exact
        runs[precision] = (first, backend.energies(), backend.element_stress().copy())
    u64, e64, s64 = runs["float64"]
    u32, e32, s32 = runs["float32"]
    assert u32.dtype == np.float32 and s32.dtype == np.float64
    # Single precision (ε = 1.2e-7) over 200 substeps: relative differences of ~1e-6.
    np.testing.assert_allclose(u32, u64, rtol=0, atol=1e-4 * np.abs(u64).max())
    np.testing.assert_allclose(s32, s64, rtol=0, atol=1e-4 * np.abs(s64).max())
    assert e32.external == pytest.approx(e64.external, rel=1e-4)
    with pytest.raises(InputError):
        make(mesh, loads, tmp_path=tmp_path, precision="float16")


@pytest.mark.parametrize("cell_type", ["quad", "tri"])
def test_vectorised_kernel_gives_the_bits_of_the_plain_one(tmp_path, cell_type, monkeypatch):
    # The stepping kernel compiles with LLVM's SLP vectoriser on; it packs operations without
    # reordering a sum, so a copy compiled with it off must step a graded mesh (many element
    # matrices, watched stresses) to the same bits.
    import numba
    import numba.core.config

    try:
        from icrit.adapters import _numpy_kernel as kernels
    except ModuleNotFoundError:          # source tree without an install
        from adapters import _numpy_kernel as kernels  # type: ignore[no-redef]

    def run():
        backend = make(graded_mesh(cell_type), (InitialVelocity(smooth_velocity),), tmp_path=tmp_path)
        backend.watch(np.arange(backend.problem.mesh.n_cells), ("xx", "yy", "xy"))
        backend.start(0.5 * backend.critical_dt())
        backend.advance(30)
        state = (backend.nodal_field("displacement"), backend.nodal_field("velocity"),
                 backend.element_stress().copy(), backend.energies())
        backend.close()
        return state

    vectorised = run()
    # Copies of the cell loop and of the kernel around it, compiled with the vectoriser off (the
    # kernel's copy looks the loop up in the module when it compiles: it finds the plain one).
    monkeypatch.setattr(numba.core.config, "SLP_VECTORIZE", 0)
    flags = {"error_model": "numpy", "fastmath": {"contract"}}
    monkeypatch.setattr(kernels, "_plane_chunk", numba.njit(**flags)(kernels._plane_chunk.py_func))
    monkeypatch.setattr(kernels, "SERIAL_SUBSTEPS", numba.njit(**flags)(kernels.SERIAL_SUBSTEPS.py_func))
    monkeypatch.setattr(kernels, "_slp_vectorisation", contextlib.nullcontext)
    monkeypatch.setattr(kernels, "_COMPILED", set())
    again = run()
    for a, b in zip(vectorised[:3], again[:3], strict=True):
        assert np.array_equal(a, b)
    assert vectorised[3] == again[3]
