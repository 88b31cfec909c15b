"""Element formulations (icrit.discrete.fem): patch tests, rigid-body modes, masses, edge loads, element eigenvalues
(:mod:`icrit.discrete.timestep`, whose limits tests/test_timestep.py checks).

Every expected value is a closed form: linear displacement fields give uniform
strains, whose stresses are D ε; rigid-body motions give no force; masses and
edge weights are integrals of polynomials.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg

from icrit.discrete import fem, timestep
from icrit.model.mesh import rectangle

ANALYSES = ("plane_strain", "plane_stress", "axisymmetric")
CELL_TYPES = ("quad", "tri")
E, NU, RHO = 3.3e9, 0.35, 1180.0


def distorted_patch(cell_type: str, x0: float = 1.0):
    """A 3×3 patch on [x0, x0+2] × [0, 2] with every interior node moved off the grid."""
    mesh = rectangle(2.0, 2.0, 3, 3, x0=x0, cell_type=cell_type)
    points = mesh.points.copy()
    interior = np.flatnonzero((points[:, 0] > x0 + 1e-9) & (points[:, 0] < x0 + 2 - 1e-9)
                              & (points[:, 1] > 1e-9) & (points[:, 1] < 2 - 1e-9))
    shifts = np.array([[0.11, -0.07], [-0.09, 0.13], [0.05, 0.08], [-0.12, -0.04]])
    points[interior] += shifts[:len(interior)]
    return points, mesh.cells, interior


def assemble_forces(points, cells, ke, u_nodes):
    f = np.zeros(2 * len(points))
    dofs = np.stack([2 * cells, 2 * cells + 1], axis=2).reshape(len(cells), -1)
    np.add.at(f, dofs, np.einsum("eij,ej->ei", ke, u_nodes.ravel()[dofs]))
    return f.reshape(-1, 2)


@pytest.mark.parametrize("cell_type", CELL_TYPES)
@pytest.mark.parametrize("analysis", ANALYSES)
def test_patch_linear_field_gives_exact_uniform_stress(cell_type, analysis):
    points, cells, interior = distorted_patch(cell_type)
    xy = points[cells]
    D = fem.elasticity_matrix(E, NU, analysis)
    x, y = points[:, 0], points[:, 1]
    if analysis == "axisymmetric":
        # u_r = a r, u_z = b z + d r + c: ε_rr = ε_θθ = a, ε_zz = b, γ_rz = d.
        a, b, d, c = 2e-3, -1e-3, 5e-4, 0.3
        u = np.column_stack([a * x, b * y + d * x + c])
        strain = np.array([a, b, d, a])
    else:
        # u = u0 + G x with a general gradient G: ε = sym(G) (engineering shear).
        G = np.array([[2e-3, 7e-4], [-4e-4, -1e-3]])
        u = np.array([0.1, -0.2]) + points @ G.T
        strain = np.array([G[0, 0], G[1, 1], G[0, 1] + G[1, 0]])
    S = fem.centroid_stress_operator(xy, D, cell_type, analysis)
    dofs = np.stack([2 * cells, 2 * cells + 1], axis=2).reshape(len(cells), -1)
    stress = np.einsum("ekj,ej->ek", S, u.ravel()[dofs])
    expected = D @ strain
    # Round-off only: the centroid stress of a linear field is exact for Q4 and T3.
    np.testing.assert_allclose(stress, np.broadcast_to(expected, stress.shape), rtol=0,
                               atol=1e-12 * np.abs(expected).max())


@pytest.mark.parametrize("cell_type", CELL_TYPES)
@pytest.mark.parametrize("analysis", ANALYSES)
def test_patch_uniform_stress_leaves_interior_nodes_in_equilibrium(cell_type, analysis):
    points, cells, interior = distorted_patch(cell_type)
    D = fem.elasticity_matrix(E, NU, analysis)
    ke = fem.element_stiffness(points[cells], D, cell_type, analysis)
    if analysis == "axisymmetric":
        # Uniform σ_rr = σ_θθ, σ_zz, no shear: equilibrium holds pointwise (σ_rz = 0 needed).
        u = np.column_stack([2e-3 * points[:, 0], -1e-3 * points[:, 1] + 0.2])
    else:
        u = np.array([0.1, -0.2]) + points @ np.array([[2e-3, 7e-4], [-4e-4, -1e-3]]).T
    f = assemble_forces(points, cells, ke, u)
    scale = np.abs(f).max()
    assert scale > 0
    # Exact quadrature of ∫Bᵀσ dV for these fields: interior forces vanish to round-off.
    np.testing.assert_allclose(f[interior], 0.0, atol=1e-12 * scale)


@pytest.mark.parametrize("cell_type", CELL_TYPES)
@pytest.mark.parametrize("analysis", ANALYSES)
def test_stiffness_symmetric_with_exactly_the_rigid_body_null_space(cell_type, analysis):
    points, cells, _ = distorted_patch(cell_type)
    D = fem.elasticity_matrix(E, NU, analysis)
    ke = fem.element_stiffness(points[cells], D, cell_type, analysis, thickness=0.01)
    np.testing.assert_allclose(ke, ke.transpose(0, 2, 1), rtol=0, atol=1e-12 * np.abs(ke).max())
    nen = cells.shape[1]
    # Rigid modes: 2 translations + in-plane rotation in plane runs; only the z translation
    # in axisymmetric runs (a radial translation strains the hoop direction).
    n_rigid = 1 if analysis == "axisymmetric" else 3
    for k in ke:
        w = np.linalg.eigvalsh(k)
        zero = np.abs(w) < 1e-10 * w.max()
        assert zero.sum() == n_rigid
        assert 2 * nen - n_rigid == np.count_nonzero(w > 1e-10 * w.max())


@pytest.mark.parametrize("cell_type", CELL_TYPES)
@pytest.mark.parametrize("analysis", ANALYSES)
def test_lumped_mass_positive_and_totals_the_body_mass(cell_type, analysis):
    points, cells, _ = distorted_patch(cell_type, x0=0.0)   # cells touching the axis r = 0
    xy = points[cells]
    m = fem.lumped_mass(xy, RHO, cell_type, analysis, thickness=0.02)
    assert np.all(m > 0)
    area = rectangle(2.0, 2.0, 1, 1).cell_areas()[0]
    if analysis == "axisymmetric":
        expected = RHO * 0.5 * 2.0**2 * 2.0           # ρ ∫ r dA over [0, 2]², per radian
    else:
        expected = RHO * area * 0.02
    # Exact quadrature of polynomial integrands: round-off only.
    assert m.sum() == pytest.approx(expected, rel=1e-13)


def test_axisymmetric_t3_mass_closed_form():
    xy = np.array([[[1.0, 0.5], [3.0, 0.0], [2.0, 2.0]]])
    area = 0.5 * abs((3 - 1) * (2 - 0.5) - (2 - 1) * (0 - 0.5))
    r = xy[0, :, 0]
    expected = RHO * area * (r + r.sum()) / 12.0     # ρ ∫ N_i r dA = ρ A (r_i + Σ r) / 12
    np.testing.assert_allclose(fem.lumped_mass(xy, RHO, "tri", "axisymmetric")[0], expected, rtol=1e-14)


def test_elasticity_matrices_closed_forms():
    lam = E * NU / ((1 + NU) * (1 - 2 * NU))
    mu = E / (2 * (1 + NU))
    Dps = fem.elasticity_matrix(E, NU, "plane_strain")
    Dss = fem.elasticity_matrix(E, NU, "plane_stress")
    Dax = fem.elasticity_matrix(E, NU, "axisymmetric")
    np.testing.assert_allclose(Dps @ [1, 0, 0], [lam + 2 * mu, lam, 0], rtol=1e-14)
    np.testing.assert_allclose(Dps @ [0, 0, 1], [0, 0, mu], rtol=1e-14)
    # Plane stress: σ_yy = 0 under ε_yy = -ν ε_xx, and σ_xx = E ε_xx.
    np.testing.assert_allclose(Dss @ [1, -NU, 0], [E, 0, 0], rtol=1e-14, atol=1e-14 * E)
    # Axisymmetric: σ_ii = λ tr ε + 2μ ε_ii for rr, zz and the hoop θθ; σ_rz = μ γ_rz.
    strain = np.array([1.0, 2.0, 0.5, 3.0])
    trace = strain[0] + strain[1] + strain[3]
    np.testing.assert_allclose(Dax @ strain, [lam * trace + 2 * mu * 1.0, lam * trace + 2 * mu * 2.0, mu * 0.5,
                                              lam * trace + 2 * mu * 3.0], rtol=1e-14)
    assert fem.n_stress_components("axisymmetric") == 4 and fem.n_stress_components("plane_stress") == 3


@pytest.mark.parametrize("analysis", ANALYSES)
def test_edge_load_weights_integrate_a_uniform_traction(analysis):
    xa = np.array([[1.0, 0.0], [2.0, 1.0], [0.0, 3.0]])
    xb = np.array([[2.0, 0.5], [2.0, 3.0], [0.5, 3.0]])
    w = fem.edge_load_weights(xa, xb, analysis, thickness=0.1)
    length = np.hypot(*(xb - xa).T)
    if analysis == "axisymmetric":
        # ∫ N_a r ds and ∫ N_b r ds with r linear along the edge.
        expected = np.column_stack([length * (2 * xa[:, 0] + xb[:, 0]) / 6, length * (xa[:, 0] + 2 * xb[:, 0]) / 6])
    else:
        expected = np.column_stack([0.05 * length, 0.05 * length])
    np.testing.assert_allclose(w, expected, rtol=1e-14)
    n = fem.edge_outward_normals(xa, xb)
    np.testing.assert_allclose(np.hypot(*n.T), 1.0, rtol=1e-14)
    np.testing.assert_allclose(np.einsum("ij,ij->i", n, xb - xa), 0.0, atol=1e-14)
    # Body on the left of a → b: the outward normal points to the right, (t_y, -t_x).
    np.testing.assert_allclose(n[0], np.array([0.5, -1.0]) / np.hypot(0.5, 1.0), rtol=1e-14)


@pytest.mark.parametrize("cell_type", CELL_TYPES)
@pytest.mark.parametrize("analysis", ANALYSES)
def test_element_eigenvalue_matches_generalised_problem_and_bounds_the_assembly(cell_type, analysis):
    points, cells, _ = distorted_patch(cell_type)
    xy = points[cells]
    D = fem.elasticity_matrix(E, NU, analysis)
    ke = fem.element_stiffness(xy, D, cell_type, analysis)
    me = fem.lumped_mass(xy, RHO, cell_type, analysis)
    lam_e = timestep.element_eigenvalues(ke, me)
    for k, m, lam in zip(ke, me, lam_e, strict=True):
        # Same eigenvalue from the generalised problem K x = λ M x (LAPACK, independent path).
        ref = scipy.linalg.eigh(k, np.diag(np.repeat(m, 2)), eigvals_only=True)[-1]
        assert lam == pytest.approx(ref, rel=1e-10)
    n = len(points)
    K = np.zeros((2 * n, 2 * n))
    M = np.zeros(2 * n)
    dofs = np.stack([2 * cells, 2 * cells + 1], axis=2).reshape(len(cells), -1)
    for e, d in enumerate(dofs):
        K[np.ix_(d, d)] += ke[e]
        M[d] += np.repeat(me[e], 2)
    lam_global = np.linalg.eigvalsh(K / np.sqrt(np.outer(M, M)))[-1]
    # Element eigenvalue theorem: the assembled value never exceeds the largest element value.
    assert lam_global <= lam_e.max() * (1 + 1e-12)
    # The tied limit of the assembly (32 free dofs: the dense path, exact to round-off) is the
    # limit of that eigenvalue, and the element bound lies below it.
    limit = timestep.tied_limit(fem.assemble(ke, dofs, 2 * n), M[0::2], np.ones(2 * n, dtype=bool))
    assert limit == pytest.approx(2.0 / np.sqrt(lam_global), rel=1e-12)
    assert timestep.element_bound(ke, me) <= limit


def test_one_dimensional_chain_limit_of_a_square_q4():
    # A unit square Q4 with ν = 0 (plane stress) and ρ = E = 1: its highest mode is the
    # bar mode of two lumped masses ¼ on a spring of stiffness ½ (per direction): ω² = 4 c²/h².
    xy = np.array([[[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]]])
    D = fem.elasticity_matrix(1.0, 0.0, "plane_stress")
    lam = timestep.element_eigenvalues(fem.element_stiffness(xy, D, "quad", "plane_stress"),
                                       fem.lumped_mass(xy, 1.0, "quad", "plane_stress"))
    assert lam[0] == pytest.approx(4.0, rel=1e-12)


# ------------------------------------------------------------------ static problem
from icrit.errors import InputError  # noqa: E402
from icrit.model.loads import (  # noqa: E402
    Constant,
    InitialVelocity,
    PrescribedDisplacement,
    PrescribedVelocity,
    Pressure,
    Ramp,
    Symmetry,
    Traction,
)
from icrit.model.materials import Material  # noqa: E402
from icrit.model.meshing import split_nodes  # noqa: E402
from icrit.model.problem import Problem  # noqa: E402

MATERIAL = Material("test", rho=RHO, E=E, nu=NU, sigma_c=1e8, K_IC=1e6, tau=1e-6)
SIGMA = 2.0e6


def test_static_bar_is_the_exact_uniform_stress_state():
    # Uniaxial stress σ in plane stress: u_x = σx/E, u_y = -νσy/E, a linear field the elements
    # represent exactly, so the discrete solution is exact up to round-off.
    mesh = rectangle(3.0, 1.0, 6, 3, cell_type="tri")
    loads = (Traction("right", tx=Constant(SIGMA)), Symmetry("left", 0), Symmetry("bottom", 1),
             InitialVelocity((5.0, 0.0)))                 # initial conditions play no part
    u = fem.static_solution(Problem(mesh, (MATERIAL,), "plane_stress", loads))
    x, y = mesh.points.T
    expected = np.column_stack([SIGMA * x / E, -NU * SIGMA * y / E])
    np.testing.assert_allclose(u, expected, rtol=0, atol=1e-12 * np.abs(expected).max())


def test_static_prescribed_motions_are_taken_at_time_t():
    mesh = rectangle(2.0, 1.0, 4, 2)
    t = 3.0
    for drive, u_end in ((PrescribedDisplacement("right", 0, Ramp(1e-4)), 3e-4),
                         (PrescribedVelocity("right", 0, Constant(2e-4)), 6e-4),     # ∫_0^t v = v t
                         (PrescribedVelocity("right", 0, Ramp(1e-4)), 1e-4 * t**2 / 2)):
        problem = Problem(mesh, (MATERIAL,), "plane_stress", (drive, Symmetry("left", 0), Symmetry("bottom", 1)))
        u = fem.static_solution(problem, t)
        # Uniform strain u_end / L along x with free lateral contraction: exact (linear field).
        x, y = mesh.points.T
        strain = u_end / 2.0
        np.testing.assert_allclose(u[:, 0], strain * x, rtol=0, atol=1e-12 * u_end)
        np.testing.assert_allclose(u[:, 1], -NU * strain * y, rtol=0, atol=1e-12 * u_end)


def lame_error(n):
    """Largest nodal error of u_r for a thick cylinder under internal pressure (plane strain along z)."""
    a, b, p = 1.0, 2.0, 1e6
    mesh = rectangle(b - a, 0.25, n, 2, x0=a)
    loads = (Pressure("left", Constant(p)), Symmetry("bottom", 1), Symmetry("top", 1))
    u = fem.static_solution(Problem(mesh, (MATERIAL,), "axisymmetric", loads))
    r = mesh.points[:, 0]
    # Lamé: u_r = (1+ν) a² p / (E (b² − a²)) ((1 − 2ν) r + b²/r), u_z = 0.
    exact = (1 + NU) * a * a * p / (E * (b * b - a * a)) * ((1 - 2 * NU) * r + b * b / r)
    assert np.abs(u[:, 1]).max() <= 1e-12 * np.abs(exact).max()
    return np.abs(u[:, 0] - exact).max() / np.abs(exact).max()


def test_static_axisymmetric_cylinder_converges_to_lame_at_second_order():
    errors = [lame_error(n) for n in (4, 8, 16)]
    orders = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
    # Bilinear elements: nodal displacement errors fall as h²; 1.8 leaves room for the
    # pre-asymptotic first refinement.
    assert np.all(orders > 1.8), orders
    assert errors[-1] < 1e-3


def test_static_solution_of_a_tied_split_mesh_equals_the_conforming_one():
    mesh = rectangle(2.0, 1.0, 4, 3)
    split, tie = split_nodes(mesh)
    loads = (Pressure("top", Constant(SIGMA)), Traction("right", ty=Constant(0.3 * SIGMA)),
             Symmetry("bottom", 1), Symmetry("left", 0))
    u_conf = fem.static_solution(Problem(mesh, (MATERIAL,), "plane_strain", loads))
    u_tied = fem.static_solution(Problem(split, (MATERIAL,), "plane_strain", loads, tie=tie))
    # Copies of node n are appended with tie[copy] = n: the same system, assembled in another order.
    np.testing.assert_allclose(u_tied, u_conf[tie], rtol=0, atol=1e-12 * np.abs(u_conf).max())


def test_static_solution_refuses_free_rigid_motions():
    mesh = rectangle(2.0, 1.0, 4, 2)
    load = Pressure("top", Constant(SIGMA))
    for loads in ((load,),                                        # nothing held
                  (load, Symmetry("bottom", 1)),                  # x translation free
                  (load, Symmetry("left", 0), Symmetry("right", 0))):   # y translation free
        with pytest.raises(InputError) as info:
            fem.static_solution(Problem(mesh, (MATERIAL,), "plane_strain", loads))
        assert info.value.field == "problem.loads"
    # Held at one side only, a part cut off by fully released ties floats freely.
    split, tie = split_nodes(mesh)
    loads = (load, Symmetry("bottom", 1), Symmetry("left", 0))
    with pytest.raises(InputError):
        fem.static_solution(Problem(split, (MATERIAL,), "plane_strain", loads, tie=np.arange(split.n_nodes)))
    # Axisymmetric: only the z translation is rigid; one held z suffices.
    column = rectangle(1.0, 1.0, 2, 2, x0=0.5)
    fem.static_solution(Problem(column, (MATERIAL,), "axisymmetric", (Pressure("left", Constant(SIGMA)),
                                                                      Symmetry("bottom", 1))))


def test_assembled_stiffness_is_symmetric_and_annihilates_rigid_motions():
    points, cells, _ = distorted_patch("quad")
    from icrit.model.mesh import Mesh

    problem = Problem(Mesh(points, cells, "quad"), (MATERIAL,), "plane_strain")
    K = fem.assemble_stiffness(problem).toarray()
    assert np.array_equal(K, K.T)                      # element matrices made exactly symmetric
    n = len(points)
    rotation = np.column_stack([-points[:, 1], points[:, 0]]).ravel()
    for mode in (np.tile([1.0, 0.0], n), np.tile([0.0, 1.0], n), rotation):
        # Rigid motions: zero force up to the round-off of the element sums.
        assert np.abs(K @ mode).max() <= 1e-12 * np.abs(K).max() * np.abs(mode).max()


def test_load_pattern_totals_the_applied_force():
    mesh = rectangle(2.0, 1.0, 4, 2, x0=1.0)
    pattern = fem.load_pattern(mesh, (Pressure("top", Constant(SIGMA)), Traction("right", tx=Constant(3.0))),
                               "axisymmetric")
    f = pattern.forces(0.0, mesh.n_nodes)
    # Per radian: the top (z = 1, r in [1, 3]) carries -p ∫ r dr = -p (3² - 1²)/2 in z; the right
    # edge (r = 3, height 1) carries 3 · r · 1 = 9 in r.
    assert f[:, 1].sum() == pytest.approx(-SIGMA * 4.0, rel=1e-14)
    assert f[:, 0].sum() == pytest.approx(9.0, rel=1e-14)


def test_the_stepped_load_schedule_equals_the_schedule():
    # A backend reads the schedule a chunk of substeps ahead: the same numbers at every substep,
    # across chunk boundaries and for steps that are not consecutive.
    from icrit.discrete.loading import DISPLACEMENT, VELOCITY, LoadSchedule, SteppedSchedule
    from icrit.model.loads import Pulses, Ramp, Tabulated, Trapezoid

    terms = [Pulses((Trapezoid(3.0, rise=0.3, plateau=1.0, decay=0.2, start=0.1),
                     Trapezoid(2.0, rise=0.1, plateau=0.5, decay=0.1, start=2.0))),
             Tabulated((0.0, 1.0, 3.0), (0.0, 2.0, -1.0))]
    groups = [(VELOCITY, Ramp(1.5)), (DISPLACEMENT, Trapezoid(1e-3, rise=0.5, plateau=1.0, decay=0.5))]
    schedule = LoadSchedule(terms, groups)
    dt = 0.0137
    stepped = SteppedSchedule(schedule, dt, chunk=7)
    for first, n in ((0, 1), (1, 5), (5, 9), (3, 1), (40, 30), (-1, 1)):
        steps = np.arange(first, first + n)
        assert np.array_equal(stepped.terms(steps), schedule.term_values(steps * dt))
        assert np.array_equal(stepped.velocities(steps), schedule.group_velocities(steps, dt))
        assert np.array_equal(stepped.displacements(steps), schedule.group_displacements(steps, dt))
    odd = np.array([4, 4])
    assert np.array_equal(stepped.velocities(odd), schedule.group_velocities(odd, dt))
