"""Artificial bulk viscosity (icrit.model.viscosity, the numpy backend's ViscosityPass).

Closed forms: zero volumetric rate of rigid motions and shears; the rate k of a uniform
dilatation v = k x/2 (plane) and of v_r = k r/2 (axisymmetric, half of it the hoop rate);
the viscous power s(ε̇) ε̇ V; the limit on the quadratic term; the stable step factor
sqrt(1 + ξ²) − ξ with ξ = b1 for a uniaxial-strain strip and ξ = 2 b1 for a free square Q4 at
ν = 0; the shock plateau σ = −ρ c V behind a piston at speed V; the dissipation
b1 ρ L ∫ (t − τ) v̇_p(τ)² dτ (per unit cross-section) of a smooth wave driven by a piston
velocity v_p, linear in the cell size L.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pytest

from icrit.errors import InputError, StabilityError
from icrit.model.case import Case
from icrit.model.loads import Constant, InitialVelocity, PrescribedVelocity, Pressure, Step, Symmetry, TimeFunction
from icrit.model.materials import Material, get_material
from icrit.model.mesh import rectangle
from icrit.model.meshing import split_nodes
from icrit.model.problem import Problem
from icrit.model.viscosity import BulkViscosity, step_factor, viscosity_from

try:
    from icrit.adapters.numpy_backend import SAFETY, NumpyBackend
except ModuleNotFoundError:       # source tree without an install: icrit.adapters is the top-level adapters/
    from adapters.numpy_backend import SAFETY, NumpyBackend

PMMA = Material("test-pmma", rho=1180.0, E=3.3e9, nu=0.35, sigma_c=72e6, K_IC=1.7e6, tau=1e-6)
H = 1e-3                                        # cell size in m
DEFAULT = BulkViscosity()


def make(mesh, loads=(), analysis="plane_strain", viscosity=DEFAULT, materials=(PMMA,), tmp_path=".", **kwargs):
    options = kwargs.pop("options", None)
    problem = Problem(mesh, tuple(materials), analysis, tuple(loads), viscosity=viscosity, **kwargs)
    return NumpyBackend(problem, tmp_path, options)


def imbalance(backend):
    """(conserved + released + dissipated − external − initial) / energy scale."""
    e = backend.energies()
    initial = backend.initial_energy()
    scale = abs(e.external) + abs(initial) + abs(e.conserved) + abs(e.released) + e.dissipated
    return (e.conserved + e.released + e.dissipated - e.external - initial) / scale


def strip(n, cell=H, length=None):
    """A uniaxial-strain strip of square cells, one cell high."""
    return rectangle(n * cell if length is None else length, cell, n, 1)


STRIP_LOADS = (Symmetry("top", 1), Symmetry("bottom", 1))


@dataclass(frozen=True)
class Bump(TimeFunction):
    """A smooth pulse: amplitude · sin²(π t / duration) for 0 < t < duration, else 0."""

    #: Peak value.
    amplitude: float
    #: Duration in s.
    duration: float

    def __call__(self, t):
        t = np.asarray(t, dtype=float)
        inside = (t > 0) & (t < self.duration)
        return np.where(inside, self.amplitude * np.sin(np.pi * t / self.duration) ** 2, 0.0)


# ------------------------------------------------------------------ the coefficients
def test_defaults_formula_and_validation():
    assert (DEFAULT.linear, DEFAULT.quadratic) == (0.06, 1.2)        # Abaqus/Explicit defaults
    rho, c, L = 1000.0, 2000.0, 1e-3
    # Expansion: the linear term only; compression: both, s = b1 ρ c L ε̇ − ρ (b2 L ε̇)²
    # (the same products in another order: round-off, 1e-15).
    assert float(DEFAULT.stress(50.0, rho, c, L)) == pytest.approx(0.06 * rho * c * L * 50.0, rel=1e-15)
    assert float(DEFAULT.stress(-50.0, rho, c, L)) == pytest.approx(
        -0.06 * rho * c * L * 50.0 - rho * (1.2 * L * 50.0) ** 2, rel=1e-15)
    assert DEFAULT.damping_fraction(-1e5, c, L) == pytest.approx(0.06 + 1.44 * L / c * 1e5, rel=1e-15)
    assert DEFAULT.damping_fraction(1e5, c, L) == 0.06               # no quadratic term in expansion
    assert step_factor(0.06) == pytest.approx(math.sqrt(1 + 0.06**2) - 0.06, rel=1e-15)
    for kwargs, field in (({"linear": -0.01}, "viscosity.linear"), ({"linear": 1.5}, "viscosity.linear"),
                          ({"linear": True}, "viscosity.linear"), ({"quadratic": -1.0}, "viscosity.quadratic"),
                          ({"quadratic": math.inf}, "viscosity.quadratic"),
                          ({"quadratic": math.nan}, "viscosity.quadratic")):
        with pytest.raises(InputError) as info:
            BulkViscosity(**kwargs)
        assert info.value.field == field
    with pytest.raises(InputError):
        step_factor(-0.1)


def test_viscosity_from_case_tables():
    data = {"case": {"model": "x"}, "numerics": {"bulk_viscosity": [0.1, 1]}}
    assert viscosity_from(data) == BulkViscosity(0.1, 1.0)
    assert viscosity_from(Case("c", "test", data)) == BulkViscosity(0.1, 1.0)
    assert viscosity_from({"case": {"model": "x"}}) is None
    assert viscosity_from({"numerics": {"energy_error_limit": 0.1}}) is None
    assert viscosity_from({"numerics": {"bulk_viscosity": []}}) is None
    for bad in ([0.06], [0.06, 1.2, 3.0], [0.06, "a"], [2.0, 1.2], [0.06, -1.0], "0.06"):
        with pytest.raises(InputError) as info:
            viscosity_from({"numerics": {"bulk_viscosity": bad}})
        assert info.value.field == "numerics.bulk_viscosity"


def test_a_problem_viscosity_must_be_a_bulk_viscosity(tmp_path):
    with pytest.raises(InputError) as info:
        make(strip(4), viscosity=0.06, tmp_path=tmp_path)
    assert info.value.field == "problem.viscosity"


# ------------------------------------------------------------------ the volumetric rate
@pytest.mark.parametrize("analysis", ["plane_strain", "plane_stress"])
@pytest.mark.parametrize("cell_type", ["quad", "tri"])
def test_rigid_motion_and_shear_give_no_viscous_force(tmp_path, analysis, cell_type):
    # Binary grid (h = 1/8): node coordinates and their differences are exact.
    mesh = rectangle(1.0, 0.5, 8, 4, cell_type=cell_type)
    backend = make(mesh, analysis=analysis, tmp_path=tmp_path)
    viscous = backend.passes()[0]
    x, y = mesh.points[:, 0], mesh.points[:, 1]
    fields = {"translation": np.column_stack([np.full_like(x, 3.7), np.full_like(x, -1.3)]),
              "rotation": 2.9 * np.column_stack([-y, x]),
              "simple shear": np.column_stack([5.0 * y, np.zeros_like(x)]),
              "pure shear": 0.7 * np.column_stack([y, x])}
    for name, field in fields.items():
        force = viscous.nodal_forces(field.ravel())
        assert np.all(force == 0.0), name                  # exact: each component's sum cancels term by term
    expansion = viscous.nodal_forces(1.9 * np.column_stack([x, y]).ravel())
    assert np.abs(expansion).max() > 0
    # A deviatoric stretch (x, −y) cancels between the two components: to round-off of the
    # products 1.9 x_i (1e-15 relative of the force of the same-size expansion, with room).
    stretch = viscous.nodal_forces(1.9 * np.column_stack([x, -y]).ravel())
    assert np.abs(stretch).max() <= 1e-13 * np.abs(expansion).max()


def test_axisymmetric_rigid_motion_and_shear_give_no_viscous_force(tmp_path):
    mesh = rectangle(1.0, 0.5, 8, 4)
    backend = make(mesh, analysis="axisymmetric", tmp_path=tmp_path)
    viscous = backend.passes()[0]
    r = mesh.points[:, 0]
    for field in (np.column_stack([np.zeros_like(r), np.full_like(r, 2.5)]),       # translation along z
                  np.column_stack([np.zeros_like(r), 3.0 * r])):                   # shear ε̇_rz only
        assert np.all(viscous.nodal_forces(field.ravel()) == 0.0)


@pytest.mark.parametrize("analysis", ["plane_strain", "plane_stress", "axisymmetric"])
@pytest.mark.parametrize("cell_type", ["quad", "tri"])
@pytest.mark.parametrize("k", [40.0, -40.0])
def test_uniform_dilatation_rate_and_power(tmp_path, analysis, cell_type, k):
    width, height = 6 * H, 4 * H
    mesh = rectangle(width, height, 6, 4, x0=2 * H, cell_type=cell_type)
    thickness = 1.0 if analysis == "axisymmetric" else 0.02
    backend = make(mesh, analysis=analysis, thickness=thickness, tmp_path=tmp_path)
    viscous = backend.passes()[0]
    if analysis == "axisymmetric":
        # v_r = k r / 2: ε̇_rr = k/2 and the hoop rate v_r/r = k/2; the volume per radian is ∫ r dA.
        velocity = np.column_stack([0.5 * k * mesh.points[:, 0], np.zeros(mesh.n_nodes)])
        r0, r1 = 2 * H, 2 * H + width
        volume = 0.5 * (r1**2 - r0**2) * height
    else:
        velocity = 0.5 * k * mesh.points                  # ε̇_xx = ε̇_yy = k/2
        volume = width * height * thickness
    rate = k
    np.testing.assert_allclose(viscous.strain_rate(velocity.ravel()), rate, rtol=1e-12)   # round-off only
    force = viscous.nodal_forces(velocity.ravel())
    # The viscous power f·v is Σ_e s V_e ε̇ = s(ε̇) ε̇ × volume (cells of one size: one L).
    length = math.sqrt((width / 6) * (height / 4) / (2 if cell_type == "tri" else 1))
    s = DEFAULT.stress(rate, PMMA.rho, PMMA.c_d(analysis), length)
    # Sums over 24 .. 48 cells of equal terms: round-off (1e-12 leaves room).
    assert force @ velocity.ravel() == pytest.approx(float(s) * rate * volume, rel=1e-12)
    assert force @ velocity.ravel() > 0                   # power taken out, in expansion and compression


# ------------------------------------------------------------------ energy
@pytest.mark.parametrize("analysis,cell_type", [("plane_strain", "quad"), ("plane_stress", "tri"),
                                                ("axisymmetric", "quad"), ("axisymmetric", "tri")])
def test_energy_balance_closes_through_releases_and_kills(tmp_path, analysis, cell_type):
    # Loads on every kind of dof: a pressure (loaded dofs), a piston (prescribed), a symmetry
    # plane (held); the mesh is split into couple sets so that ties can be released.
    mesh, tie = split_nodes(rectangle(12 * H, 6 * H, 12, 6, x0=H, cell_type=cell_type))
    loads = (Pressure("top", Step(40e6)), PrescribedVelocity("left", 0, Constant(20.0)), Symmetry("bottom", 1))
    backend = make(mesh, loads, analysis=analysis, tie=tie, tmp_path=tmp_path)
    backend.start(SAFETY * backend.critical_dt(released=True))
    dissipated = [0.0]
    worst = 0.0
    for stage in range(3):
        for _ in range(150):
            backend.advance(1)
            worst = max(worst, abs(imbalance(backend)))
            dissipated.append(backend.energies().dissipated)
        if stage == 0:                        # split every couple set on the line x = 7 h
            on_line = np.abs(mesh.points[:, 0] - 7 * H) < 1e-9 * H
            owner = np.empty(mesh.n_nodes, dtype=np.int64)        # split nodes: one cell per node
            owner[mesh.cells.ravel()] = np.repeat(np.arange(mesh.n_cells), mesh.nodes_per_cell)
            right = on_line & (mesh.centroids()[owner, 0] > 7 * H)
            assert right.sum() == (2 if cell_type == "quad" else 3) * 6        # nodes of the 6 cells right of it
            new_tie = tie.copy()
            new_tie[right] = np.flatnonzero(right)
            backend.set_tie(new_tie)
        elif stage == 1:                      # kill two cells: their strain and kinetic energy is released
            alive = np.ones(mesh.n_cells, dtype=bool)
            alive[[20, 41]] = False
            backend.set_alive(alive)
            assert backend.energies().released > 0
    # Exact discrete bookkeeping: round-off only (measured 1e-15 .. 1e-12, the larger values after
    # the release and the kill, as large without viscosity); 1e-10 leaves room.
    assert worst < 1e-10
    increments = np.diff(dissipated)
    assert dissipated[-1] > 0
    assert np.all(increments >= 0.0)          # every substep takes energy out (measured: no exception)


def test_checkpoint_restore_reproduces_a_viscous_run_bit_for_bit(tmp_path):
    mesh, tie = split_nodes(rectangle(10 * H, 5 * H, 10, 5))
    loads = (Pressure("left", Step(60e6)), Symmetry("bottom", 1))
    backend = make(mesh, loads, tie=tie, tmp_path=tmp_path)
    backend.start(SAFETY * backend.critical_dt(released=True))
    backend.advance(30)
    state = backend.checkpoint()

    def run():
        backend.advance(20)
        new_tie = tie.copy()
        new_tie[mesh.cells[12]] = mesh.cells[12]             # cell 12 comes loose
        backend.set_tie(new_tie)
        backend.advance(20)
        return (backend.nodal_field("displacement"), backend.nodal_field("velocity"), backend.energies())

    first = run()
    backend.restore(state)
    second = run()
    assert np.array_equal(first[0], second[0]) and np.array_equal(first[1], second[1])
    assert first[2] == second[2] and first[2].dissipated > 0


# ------------------------------------------------------------------ shocks
def piston_shock(material, V, viscosity, n=200, travel=0.6, limit_quadratic=True, tmp_path="."):
    """A uniaxial-strain strip driven by a piston at speed V from t = 0; σ_xx per cell when the
    front has crossed ``travel`` of the strip."""
    mesh = strip(n)
    loads = STRIP_LOADS + (PrescribedVelocity("left", 0, Step(V)),)
    backend = make(mesh, loads, viscosity=viscosity, materials=(material,), tmp_path=tmp_path)
    if viscosity is not None:
        backend.passes()[0].limit_quadratic = limit_quadratic
    backend.start(SAFETY * backend.critical_dt(released=True))
    c = material.c_d("plane_strain")
    steps = int(travel * n * H / c / backend._dt)
    worst = 0.0
    for _ in range(steps):
        backend.advance(1)
        worst = max(worst, abs(imbalance(backend)))
    x = mesh.centroids()[:, 0]
    return backend, x, backend.cell_field("stress")[:, 0], c * backend.time, worst


def shock_measures(material, V, x, sigma, front):
    """Plateau error, ringing and overshoot of σ_xx against the closed form −ρ c V."""
    plateau = -material.rho * material.c_d("plane_strain") * V
    between = (x > 0.2 * front) & (x < 0.6 * front)
    plateau_error = sigma[between].mean() / plateau - 1.0
    # Behind the front: 10 cells back, clear of the spread of the front itself (about 6 cells
    # with the default viscosity).
    ringing = np.abs(sigma[x < front - 10 * H] - plateau).max() / abs(plateau)
    overshoot = (sigma[x < front] / plateau).max() - 1.0
    return plateau_error, ringing, overshoot


def test_piston_shock_plateau_and_ringing(tmp_path):
    V = 100.0
    results = {}
    for name, viscosity in (("none", None), ("default", DEFAULT)):
        backend, x, sigma, front, worst = piston_shock(PMMA, V, viscosity, tmp_path=tmp_path)
        results[name] = shock_measures(PMMA, V, x, sigma, front)
        assert worst < 1e-10                     # exact bookkeeping, round-off only
        assert backend.energies().dissipated >= 0.0
    for name, (plateau_error, _ringing, _overshoot) in results.items():
        # Jump condition σ = −ρ c V: the viscosity only shapes the front (measured 2.3e-4 without,
        # 2.5e-5 with the default; 1 % is the closed-form check asked of the plateau).
        assert abs(plateau_error) < 0.01, name
    ringing_none, ringing_default = results["none"][1], results["default"][1]
    overshoot_none, overshoot_default = results["none"][2], results["default"][2]
    # Measured: ringing 11.4 % without, 0.07 % with the default; overshoot 25.6 % and 0.0 %.
    # Without viscosity the ringing is the dispersive train of central differences behind a
    # front (asserted above 5 % so that the comparison means something); the default must cut
    # it at least tenfold (the measured factor is 165: a sixteenfold margin) and below 1 %.
    assert ringing_none > 0.05 and overshoot_none > 0.1
    assert ringing_default < 0.1 * ringing_none and ringing_default < 0.01
    assert overshoot_default < 0.1 * overshoot_none and overshoot_default < 0.01


def test_high_speed_impact_stays_stable_at_the_default_safety(tmp_path):
    basalt = get_material("basalt")
    V = 2000.0                                   # SMART-1 speed; a strain V/c of 0.4 in this linear model
    _, x, sigma, front, worst = piston_shock(basalt, V, DEFAULT, tmp_path=tmp_path)
    plateau_error, ringing, overshoot = shock_measures(basalt, V, x, sigma, front)
    # The linear model has the same jump conditions at any speed (measured: plateau 1e-4,
    # ringing 0.4 %, overshoot 7e-5); the energy bookkeeping stays exact.
    assert abs(plateau_error) < 0.01 and ringing < 0.01 and overshoot < 0.01
    assert worst < 1e-10
    # Without the limit on the quadratic term the first cells, compressed at V/h, overshoot
    # (measured: non-finite energy at substep 13 of 141), and the backend stops the run.
    with pytest.raises(StabilityError):
        piston_shock(basalt, V, DEFAULT, limit_quadratic=False, tmp_path=tmp_path)


def test_high_speed_axisymmetric_impact_stays_stable(tmp_path):
    # A steel cylinder bonded to a basalt block, moving at 2 km/s into it (axisymmetric).
    mesh = rectangle(1.0, 1.0, 24, 24)
    centroid = mesh.centroids()
    projectile = (centroid[:, 0] < 0.25) & (centroid[:, 1] > 0.75)
    mesh = type(mesh)(mesh.points, mesh.cells, "quad", edge_groups=mesh.edge_groups,
                      node_groups={"projectile": np.unique(mesh.cells[projectile])})
    loads = (InitialVelocity((0.0, -2000.0), group="projectile"),)
    backend = make(mesh, loads, analysis="axisymmetric", materials=(get_material("basalt"), get_material("steel")),
                   material_of_cell=projectile.astype(int), tmp_path=tmp_path)
    backend.start(SAFETY * backend.critical_dt(released=True))
    worst = 0.0
    for _ in range(300):
        backend.advance(1)
        worst = max(worst, abs(imbalance(backend)))
    assert worst < 1e-10
    e = backend.energies()
    assert 0.0 < e.dissipated < backend.initial_energy()


# ------------------------------------------------------------------ stability
def test_dt_factor_is_applied_by_critical_dt(tmp_path):
    # Uniaxial-strain strip: each cell is the 1D two-node element whose highest mode the linear
    # term damps at exactly the fraction b1 (ξ_e = λ_e / (2 ω_e) = (4 b1 c/h) / (2 · 2c/h)).
    for b1 in (0.06, 0.3):
        viscosity = BulkViscosity(linear=b1)
        damped = make(strip(30), STRIP_LOADS, viscosity=viscosity, tmp_path=tmp_path)
        plain = make(strip(30), STRIP_LOADS, viscosity=None, tmp_path=tmp_path)
        assert damped.passes()[0].damping_fraction == pytest.approx(b1, rel=1e-12)
        for released in (False, True):
            ratio = damped.critical_dt(released) / plain.critical_dt(released)
            # Same Lanczos start on both: the ratio is the factor to round-off.
            assert ratio == pytest.approx(math.sqrt(1 + b1**2) - b1, rel=1e-12)
    # A free square Q4 at ν = 0 (plane stress): ω_max = 2c/h and the dilatation rate b1 ρ c h V bᵀM⁻¹b
    # = 8 b1 c/h (b = ±1/(2h) on 8 dofs, m = ρh²/4), so ξ = 2 b1.
    material = Material("nu0", rho=1000.0, E=1e9, nu=0.0, sigma_c=1e6, K_IC=1e6, tau=1e-6)
    cell = rectangle(H, H, 1, 1)
    damped = make(cell, analysis="plane_stress", materials=(material,), tmp_path=tmp_path)
    plain = make(cell, analysis="plane_stress", materials=(material,), viscosity=None, tmp_path=tmp_path)
    assert damped.passes()[0].damping_fraction == pytest.approx(0.12, rel=1e-12)
    assert damped.critical_dt() / plain.critical_dt() == pytest.approx(step_factor(0.12), rel=1e-10)


def test_quadratic_term_is_limited_to_what_the_step_allows(tmp_path):
    # Strip of square cells (y held): ω_e = 2c/h and bᵀM_e⁻¹b = 4/(ρh⁴) over the free x dofs
    # (b = ±1/(2h), m = ρh²/4). A cell may carry the damping coefficient γ (s V = γ ε̇) with
    # (ω_e Δt)²/4 + (Δt/2) γ bᵀM⁻¹b <= 1; the quadratic part is cut to fit.
    n = 10
    backend = make(strip(n), STRIP_LOADS, tmp_path=tmp_path)
    viscous = backend.passes()[0]
    c = PMMA.c_d("plane_strain")
    dt = SAFETY * backend.critical_dt(released=True)
    backend.start(dt)
    x = backend.problem.mesh.points[:, 0]
    linear = DEFAULT.linear * PMMA.rho * c * H * H**2              # b1 ρ c L V
    quadratic = PMMA.rho * DEFAULT.quadratic**2 * H**2 * H**2       # ρ b2² L² V
    allowed = 2.0 / dt * (1.0 - 0.25 * (2.0 * c / H * dt) ** 2) / (4.0 / (PMMA.rho * H**4))
    for rate, expected in ((-10.0, linear + quadratic * 10.0),          # mild: the full quadratic term
                           (-1e7, allowed),                             # V/h at 10 km/s: at the limit
                           (1e7, linear)):                              # expansion: linear only
        velocity = np.column_stack([rate * x, np.zeros_like(x)]).ravel()
        coefficient = viscous.nodal_forces(velocity) @ velocity / (n * rate**2)     # Σ_e γ_e ε̇² = n γ ε̇²
        # The eigenvalue ω_e² of the backend's element matrix equals (2c/h)² to round-off (1e-14):
        # 1e-12 covers it.
        assert coefficient == pytest.approx(expected, rel=1e-12)
    assert linear < allowed < linear + quadratic * 1e7


def test_damped_stability_limit_is_sharp(tmp_path):
    # The highest mode of the strip, excited by an alternating initial velocity: below the damped
    # limit it decays; at 0.99 of the undamped limit (5 % above the damped one) the lagged
    # damping drives it unstable (one-mode roots: |z| = 1.7 per substep).
    mesh = strip(40)
    alternating = InitialVelocity(lambda xy: np.column_stack([np.cos(np.pi * np.rint(xy[:, 0] / H)),
                                                              np.zeros(len(xy))]))
    stable = make(mesh, STRIP_LOADS + (alternating,), tmp_path=tmp_path)
    stable.start(0.99 * stable.critical_dt(released=True))
    stable.advance(2000)
    e = stable.energies()
    # The highest modes lose 6 % of critical damping per radian; what is left (5e-5 measured) is
    # the low-mode part of the initial field, which the viscosity barely damps.
    assert e.kinetic + e.strain < 1e-3 * stable.initial_energy()
    assert abs(imbalance(stable)) < 1e-10
    unstable = make(mesh, STRIP_LOADS + (alternating,), options={"allow_unstable": True}, tmp_path=tmp_path)
    undamped_limit = unstable.critical_dt(released=True) / unstable.passes()[0].dt_factor()
    unstable.start(0.99 * undamped_limit)
    with pytest.raises(StabilityError):
        unstable.advance(200)


# ------------------------------------------------------------------ convergence
def test_dissipation_of_a_smooth_wave_vanishes_linearly_with_the_cell_size(tmp_path):
    # A piston velocity v_p = V sin²(π t/T) drives a smooth compression-release pulse into a
    # uniaxial-strain strip. For a resolved wave ε̇ = −v̇_p(t − x/c)/c, and the linear term
    # dissipates b1 ρ c L ε̇² per unit volume: per unit cross-section, up to a time t >= T
    # before the front reaches the far end,
    #     D = b1 ρ L ∫_0^T (t − τ) v̇_p(τ)² dτ = b1 ρ L (π V)² (2t − T) / (4T),
    # linear in L = h. The quadratic term adds O(h²) (and is 1e-6 of it at V = 1 m/s).
    V, length = 1.0, 0.1
    c = PMMA.c_d("plane_strain")
    duration = 0.5 * length / c
    sizes, dissipated, closed = [], [], []
    for n in (100, 200, 400, 800):
        h = length / n
        loads = STRIP_LOADS + (PrescribedVelocity("left", 0, Bump(V, duration)),)
        backend = make(strip(n, cell=h, length=length), loads, tmp_path=tmp_path)
        dt = SAFETY * backend.critical_dt(released=True)
        backend.start(dt)
        backend.advance(round(0.6 * length / c / dt))
        t = backend.time
        sizes.append(h)
        dissipated.append(backend.energies().dissipated / h)            # per unit height of the strip
        closed.append(DEFAULT.linear * PMMA.rho * h * (math.pi * V) ** 2 * (2 * t - duration) / (4 * duration))
    slope = np.polyfit(np.log(sizes), np.log(dissipated), 1)[0]
    ratio = np.array(dissipated) / np.array(closed)
    # The viscosity attenuates the pulse it dissipates: D = D_closed (1 − κh), measured
    # 1 − ratio = 2.8 %, 1.3 %, 0.64 %, 0.32 % (first order, halving with h). That lowers the
    # log-log slope below 1 by about κh: 0.99 measured; 0.03 covers it.
    assert abs(slope - 1.0) < 0.03
    assert np.all(np.diff(1.0 - ratio) < 0) and 0 < 1.0 - ratio[-1] < 0.01


def test_skipping_dormant_cells_changes_nothing_with_viscosity(tmp_path):
    """A piston shock on a plate, with and without the skipping of cells at rest: bit for bit."""
    mesh = rectangle(60 * H, 20 * H, 60, 20)
    loads = (PrescribedVelocity("left", 0, Step(50.0)),)
    runs = []
    for skip in (False, True):
        backend = make(mesh, loads, tmp_path=tmp_path, options={"skip_dormant": skip})
        backend.start(SAFETY * backend.critical_dt(released=True))
        assert backend.skips_dormant_cells() is skip
        backend.advance(30)               # the front has crossed about half of the plate
        if skip:
            # Cells ahead of the front were left out (the precursor moves one cell per substep).
            assert len(backend.active_cells()) < mesh.n_cells
        runs.append((backend._u.copy(), backend._v.copy(), backend.energies()))
    (u0, v0, e0), (u1, v1, e1) = runs
    assert np.array_equal(u0, u1) and np.array_equal(v0, v1)
    assert e0.dissipated == e1.dissipated > 0
