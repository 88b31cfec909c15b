"""3D element formulations (icrit.discrete.fem3d): patch tests, rigid-body and hourglass modes,
masses, face loads, and the bending frequency of a beam against its closed form.

Every expected value is a closed form or an exact identity: linear displacement fields give
uniform strains, whose stresses are D ε; rigid-body motions give no force; masses and face
weights are integrals of polynomials; the beam's frequency is Timoshenko's.
"""

from __future__ import annotations

import functools
import math

import numpy as np
import pytest
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from icrit.discrete import fem3d
from icrit.errors import InputError
from icrit.model.volume_mesh import HEX_CORNERS, VolumeMesh, box

E, NU, RHO = 3.3e9, 0.35, 1180.0
CELL_TYPES = ("hex", "tet")
#: (cell type, integration) of every element formulation offered for a mesh.
ELEMENTS = (("hex", "full"), ("hex", "one_point"), ("tet", "full"))


def distorted_box(cell_type: str) -> tuple[VolumeMesh, np.ndarray]:
    """A 3×3×3 box on [0, 2]³ with its 8 interior nodes moved off the grid (every cell is then
    a general hexahedron with warped faces, or a general tetrahedron), and those nodes."""
    m = box(2.0, 2.0, 2.0, 3, 3, 3, cell_type=cell_type)
    p = m.points.copy()
    interior = np.flatnonzero(np.all((p > 1e-9) & (p < 2 - 1e-9), axis=1))
    # Up to 0.15 of the spacing 2/3 in each direction: far from folding a cell.
    p[interior] += 0.1 * np.random.default_rng(7).uniform(-1.0, 1.0, (len(interior), 3))
    return VolumeMesh(p, m.cells, cell_type, face_groups=m.face_groups), interior


def linear_field(points):
    """u = u0 + G x with a general gradient G, and its strain vector (engineering shears)."""
    G = np.array([[2e-3, 7e-4, -3e-4], [-4e-4, -1e-3, 6e-4], [5e-4, 2e-4, 1.5e-3]])
    u = np.array([0.1, -0.2, 0.05]) + points @ G.T
    strain = np.array([G[0, 0], G[1, 1], G[2, 2], G[1, 2] + G[2, 1], G[0, 2] + G[2, 0], G[0, 1] + G[1, 0]])
    return u, strain


# ------------------------------------------------------------------ patch tests
@pytest.mark.parametrize("cell_type, integration", ELEMENTS)
def test_patch_linear_field_gives_exact_uniform_stress_and_no_interior_force(cell_type, integration):
    m, interior = distorted_box(cell_type)
    D = fem3d.elasticity_matrix_3d(E, NU)
    u, strain = linear_field(m.points)
    stress = D @ strain
    S = fem3d.centroid_stress_operator3d(m.points[m.cells], D)
    dofs = fem3d.cell_dofs3d(m.cells)
    computed = np.einsum("ekj,ej->ek", S, u.ravel()[dofs])
    scale = np.abs(stress).max()
    # Round-off: the stress of a linear field is exact at every centroid, to ~1e-15 relative.
    assert np.allclose(computed, stress, rtol=0, atol=1e-12 * scale)
    K = fem3d.stiffness_matrix3d(m, D, integration)
    force = (K @ u.ravel()).reshape(-1, 3)
    # Round-off against the nodal force of one face, stress × (spacing)²: interior nodes are
    # in equilibrium under a uniform stress (the one-point rule's hourglass control does not
    # act on linear fields, Γᵀ L = 0).
    assert np.abs(force[interior]).max() < 1e-12 * scale * (2 / 3) ** 2
    # The boundary forces are those of the uniform stress on the box's faces: on each side,
    # Σ f = σ n × area (4, the side of [0, 2]³).
    sigma = stress[[0, 5, 4, 5, 1, 3, 4, 3, 2]].reshape(3, 3)
    for name, normal in (("xmin", [-1, 0, 0]), ("xmax", [1, 0, 0]), ("zmax", [0, 0, 1])):
        # The nodes inside the side (those on its edges share loads with other sides).
        others = np.concatenate([m.nodes_of(o) for o in m.face_groups if o != name])
        only = np.setdiff1d(m.nodes_of(name), others)
        weights, _ = fem3d.face_load_weights3d(m.points[m.faces_of(name)])
        expected = np.zeros((m.n_nodes, 3))
        np.add.at(expected, m.faces_of(name).ravel(), (weights.ravel()[:, None] * (sigma @ normal)))
        assert np.allclose(force[only], expected[only], rtol=0, atol=1e-12 * scale)


# ------------------------------------------------------------------ rigid and hourglass modes
def zero_modes(k: np.ndarray) -> int:
    """Eigenvalues below 1e-10 of the largest: round-off gives ~1e-16, the smallest elastic
    one is ~1e-2 (measured on the meshes below), so the count is unambiguous."""
    eig = np.linalg.eigvalsh(k)
    return int(np.sum(eig < 1e-10 * eig.max()))


def rigid_motions(points) -> np.ndarray:
    """The six rigid-body motions (3 translations, 3 rotations) as columns, (3 n, 6)."""
    c = points - points.mean(axis=0)
    n = len(points)
    columns = [np.tile(np.eye(3)[a], n) for a in range(3)]
    for axis in np.eye(3):
        columns.append(np.cross(axis, c).ravel())
    return np.column_stack(columns)


@pytest.mark.parametrize("cell_type, integration", ELEMENTS)
@pytest.mark.parametrize("distorted", [False, True])
def test_free_box_has_exactly_the_six_rigid_modes(cell_type, integration, distorted):
    m = distorted_box(cell_type)[0] if distorted else box(2.0, 1.0, 1.0, 2, 2, 2, cell_type=cell_type)
    K = fem3d.stiffness_matrix3d(m, fem3d.elasticity_matrix_3d(E, NU), integration).toarray()
    assert zero_modes(K) == 6
    # And they are the rigid motions: no force (round-off relative to K's scale).
    R = rigid_motions(m.points)
    assert np.abs(K @ R).max() < 1e-12 * np.abs(K).max() * np.abs(R).max()


def test_one_point_without_control_has_twelve_hourglass_modes():
    D = fem3d.elasticity_matrix_3d(E, NU)
    cube = (0.5 * (HEX_CORNERS + 1.0))[None]
    skewed = (HEX_CORNERS + 0.2 * np.random.default_rng(5).uniform(-1.0, 1.0, (8, 3)))[None]
    for xyz in (cube, skewed):
        k = fem3d.element_stiffness3d(xyz, D, "hex", "one_point_uncontrolled")[0]
        # One stress point gives a 6 × 24 strain matrix of rank 6: 24 - 6 = 18 zero modes, the
        # 6 rigid motions and 12 hourglass modes (4 hourglass shapes × 3 components).
        assert zero_modes(k) == 6 + 12
        for controlled in ("full", "one_point"):
            assert zero_modes(fem3d.element_stiffness3d(xyz, D, "hex", controlled)[0]) == 6
    # On the cube the 12 hourglass modes are the hourglass vectors per component: the control
    # is what resists them (round-off).
    k = fem3d.element_stiffness3d(cube, D, "hex", "one_point_uncontrolled")[0]
    h = np.kron(fem3d.HOURGLASS_VECTORS.T, np.eye(3))                      # (24, 12)
    assert np.abs(k @ h).max() < 1e-12 * np.abs(k).max()
    assert np.linalg.matrix_rank(h) == 12
    # Assembly refuses the uncontrolled rule.
    with pytest.raises(InputError) as info:
        fem3d.stiffness_matrix3d(box(1.0, 1.0, 1.0, 1, 1, 1), D, "one_point_uncontrolled")
    assert info.value.field == "integration"


def test_one_point_represents_pure_bending_exactly():
    # A cuboid [-a, a] × [-b, b] × [-c, c] bent about z: the exact field of pure bending,
    #   u_x = κ x y,  u_y = -κ (x² + ν (y² - z²)) / 2,  u_z = -ν κ y z,
    # has σ_xx = E κ y alone and the energy E κ² ∫ y² dV / 2. Its quadratic parts are the
    # incompatible modes of the one-point element's hourglass control, so that element gets
    # the energy exactly; full integration adds the spurious shear of the bilinear field.
    a, b, c, kappa = 1.0, 0.5, 0.3, 1e-3
    xyz = HEX_CORNERS * np.array([a, b, c])
    x, y, z = xyz.T
    u = np.column_stack([kappa * x * y, -kappa * (x**2 + NU * (y**2 - z**2)) / 2, -NU * kappa * y * z]).ravel()
    exact = 0.5 * E * kappa**2 * (2 * a) * (2 * c) * (2 * b) ** 3 / 12
    D = fem3d.elasticity_matrix_3d(E, NU)
    energy = {r: 0.5 * u @ fem3d.element_stiffness3d(xyz[None], D, "hex", r)[0] @ u for r in ("full", "one_point")}
    assert energy["one_point"] == pytest.approx(exact, rel=1e-12)            # round-off
    # The same cell and field turned by a rotation R (x → R x, u → R u): the control is built
    # from the cell's own geometry, so it does not depend on the axes.
    R = np.linalg.qr(np.array([[1.0, 2.0, 0.5], [0.3, -1.0, 2.0], [1.0, 1.0, 1.0]]))[0]
    turned = (u.reshape(-1, 3) @ R.T).ravel()
    k_turned = fem3d.element_stiffness3d((xyz @ R.T)[None], D, "hex", "one_point")[0]
    assert 0.5 * turned @ k_turned @ turned == pytest.approx(exact, rel=1e-12)
    # Full integration interpolates u_x and u_z exactly and u_y as a constant, so it keeps the
    # spurious shears γ_xy = κ x, γ_yz = -ν κ z and loses ε_yy = -ν κ y. Its energy over the
    # exact one, with ∫ x² dV = V a²/3 etc. (2×2×2 Gauss is exact for these quadratics):
    lam, mu = D[0, 1], D[3, 3]
    locked = ((lam + 2 * mu) * (1 + NU**2) - 2 * lam * NU) / E + mu * (a**2 + NU**2 * c**2) / (E * b**2)
    assert energy["full"] / exact == pytest.approx(locked, rel=1e-12)       # round-off
    assert locked > 2.5                                                     # 2.69: shear locking


# ------------------------------------------------------------------ masses and face loads
@pytest.mark.parametrize("cell_type", CELL_TYPES)
def test_lumped_masses_sum_to_the_mass_and_are_positive(cell_type):
    m, _ = distorted_box(cell_type)
    masses = fem3d.node_masses3d(m, RHO)
    assert np.all(masses > 0)
    # Round-off: the box's outer boundary is unmoved, so its volume is 8 exactly.
    assert masses.sum() == pytest.approx(RHO * 8.0, rel=1e-13)
    assert m.cell_volumes().sum() == pytest.approx(8.0, rel=1e-13)


@pytest.mark.parametrize("cell_type", CELL_TYPES)
def test_lumped_mass_is_the_row_sum_of_the_consistent_mass(cell_type):
    # The consistent mass ρ ∫ N_i N_j dV by a rule exact for it (Gauss 3×3×3 for the hex,
    # N_i N_j det J of degree <= 4 per coordinate; a degree-2 rule for the tet, the four points
    # of Keast's rule), row-summed.
    m, _ = distorted_box(cell_type)
    xyz = m.points[m.cells]
    if cell_type == "hex":
        g, w = np.polynomial.legendre.leggauss(3)
        points = np.array([[p, q, r] for p in g for q in g for r in g])
        weights = np.array([p * q * r for p in w for q in w for r in w])
    else:
        s, t = (5 - math.sqrt(5)) / 20, (5 + 3 * math.sqrt(5)) / 20
        points = np.array([[s, s, s], [t, s, s], [s, t, s], [s, s, t]])
        weights = np.full(4, 1 / 24)
    N, dN = fem3d.shape_functions3d(cell_type, points)
    det = np.linalg.det(np.einsum("qia,eib->eqab", dN, xyz))
    consistent = RHO * np.einsum("eq,q,qi,qj->eij", det, weights, N, N)
    # Round-off of sums of ~30 terms.
    assert np.allclose(fem3d.lumped_mass3d(xyz, RHO), consistent.sum(axis=2), rtol=1e-13, atol=0)


@pytest.mark.parametrize("cell_type", CELL_TYPES)
def test_face_weights_integrate_the_sides_of_a_box(cell_type):
    lx, ly, lz = 3.0, 2.0, 1.5
    m = box(lx, ly, lz, 3, 2, 2, cell_type=cell_type)
    area = {"x": ly * lz, "y": lx * lz, "z": lx * ly}
    for name in m.face_groups:
        axis = "xyz".index(name[0])
        weights, normals = fem3d.face_load_weights3d(m.points[m.faces_of(name)])
        outward = np.zeros(3)
        outward[axis] = -1.0 if name.endswith("min") else 1.0
        assert np.allclose(normals, outward, rtol=0, atol=1e-14)            # round-off
        assert weights.sum() == pytest.approx(area[name[0]], rel=1e-13)     # round-off
        # A plane face: its nodes share its area equally (A/4 on a rectangle, A/3 on a triangle).
        faces_area = weights.sum(axis=1, keepdims=True)
        assert np.allclose(weights, faces_area / weights.shape[1], rtol=1e-13, atol=0)


def test_face_weights_of_a_plane_quadrilateral_sum_to_its_area():
    # A tilted plane trapezoid: ∫ N_i dS sums to the area (shoelace in the plane), exactly, since
    # the area element of a plane bilinear face is linear in ξ, η and 2×2 Gauss integrates it.
    flat = np.array([[0.0, 0.0], [4.0, 0.0], [3.0, 2.0], [0.5, 1.5]])
    shoelace = 0.5 * np.sum(flat[:, 0] * np.roll(flat[:, 1], -1) - np.roll(flat[:, 0], -1) * flat[:, 1])
    frame = np.linalg.qr(np.array([[1.0, 2.0, 0.5], [0.3, -1.0, 2.0], [1.0, 1.0, 1.0]]))[0]
    face = np.column_stack([flat, np.zeros(4)]) @ frame.T + np.array([1.0, 2.0, 3.0])
    weights, normals = fem3d.face_load_weights3d(face[None])
    assert weights.sum() == pytest.approx(shoelace, rel=1e-14)
    assert np.allclose(normals[0], np.cross(frame[:, 0], frame[:, 1]), rtol=0, atol=1e-14)


# ------------------------------------------------------------------ the bending beam
#: The beam: length 10, square section 1 × 1, E = 1, ν = 0.3, ρ = 1 (the frequency scales out).
BEAM_L, BEAM_H, BEAM_E, BEAM_NU, BEAM_RHO = 10.0, 1.0, 1.0, 0.3, 1.0


def euler_bernoulli_frequency() -> float:
    """First bending frequency of the simply supported Euler–Bernoulli beam, (π/L)² √(EI/ρA)."""
    area, inertia = BEAM_H**2, BEAM_H**4 / 12
    return (math.pi / BEAM_L) ** 2 * math.sqrt(BEAM_E * inertia / (BEAM_RHO * area))


def timoshenko_frequency() -> float:
    """First bending frequency of the simply supported Timoshenko beam.

    With w = W sin kx, φ = Φ cos kx (k = π/L), the equations
    ρA ẅ = κGA (w'' - φ') and ρI φ̈ = EI φ'' + κGA (w' - φ) give
    (κGA k² - ρAω²)(EI k² + κGA - ρIω²) = (κGA k)², a quadratic in ω² whose smaller root is
    the bending mode. κ = 10 (1 + ν) / (12 + 11 ν) is Cowper's shear coefficient of a square.
    """
    area, inertia = BEAM_H**2, BEAM_H**4 / 12
    shear = 10 * (1 + BEAM_NU) / (12 + 11 * BEAM_NU) * BEAM_E / (2 * (1 + BEAM_NU)) * area   # κGA
    k = math.pi / BEAM_L
    ra, ri, ei = BEAM_RHO * area, BEAM_RHO * inertia, BEAM_E * inertia
    a = ra * ri
    b = -(ra * (ei * k * k + shear) + ri * shear * k * k)
    c = shear * k * k * (ei * k * k + shear) - (shear * k) ** 2
    return math.sqrt((-b - math.sqrt(b * b - 4 * a * c)) / (2 * a))


@functools.cache
def beam_frequency(n: int, cell_type: str, integration: str) -> float:
    """Lowest bending frequency of the beam meshed with 10 n × n × n hexahedra (or their tets).

    Simple supports as in Timoshenko's solution: on both end faces u_y = u_z = 0, u_x free
    (no moment). The 3D problem with these ends has the exact separable modes
    u_x = U(y, z) cos kx, u_y, u_z ∝ sin kx, which the ends let through unchanged. The only
    rigid motion left free is the axial translation; a negative shift keeps K - σM regular.
    """
    m = box(BEAM_L, BEAM_H, BEAM_H, 10 * n, n, n, cell_type=cell_type)
    K = fem3d.stiffness_matrix3d(m, fem3d.elasticity_matrix_3d(BEAM_E, BEAM_NU), integration)
    masses = np.repeat(fem3d.node_masses3d(m, BEAM_RHO), 3)
    held = np.zeros(3 * m.n_nodes, dtype=bool)
    for side in ("xmin", "xmax"):
        nodes = m.nodes_of(side)
        held[3 * nodes + 1] = held[3 * nodes + 2] = True
    free = ~held
    scale = timoshenko_frequency() ** 2
    values = spla.eigsh(K[free][:, free].tocsc(), k=4, M=sp.diags(masses[free]), sigma=-0.1 * scale,
                        which="LM", return_eigenvectors=False)
    # Drop the axial translation (an eigenvalue of round-off size, ~1e-15 of the bending one).
    values = np.sort(values[values > 1e-8 * scale])
    return math.sqrt(values[0])


def beam_errors(ns, cell_type, integration):
    exact = timoshenko_frequency()
    return np.array([beam_frequency(n, cell_type, integration) / exact - 1 for n in ns])


def fitted_rate(ns, errors) -> float:
    """The slope of log |error| against log h (h = 1/n): the observed order."""
    return float(np.polyfit(np.log(1.0 / np.asarray(ns, float)), np.log(np.abs(errors)), 1)[0])


def test_timoshenko_reference_is_below_euler_bernoulli():
    # Shear and rotary inertia lower the frequency of a beam of slenderness 10 by 1.6 %
    # (measured 1.62 %); the hexahedra below converge to the Timoshenko value, not to this.
    ratio = timoshenko_frequency() / euler_bernoulli_frequency()
    assert 0.98 < ratio < 0.99


def test_full_integration_locks_in_bending_and_converges():
    ns = (1, 2, 4)
    errors = beam_errors(ns, "hex", "full")
    # (a) Shear locking: one cube through the depth is 23 % too stiff in frequency (measured
    # +23.2 %); the 2×2×2 rule keeps the spurious shear of the bilinear field.
    assert errors[0] > 0.15
    # (b) Measured +23.2 %, +6.5 %, +1.7 %: falling monotonically at the rate of the energy
    # error of linear elements, h² (fitted 1.88; 1.6 leaves room for the coarsest mesh being
    # pre-asymptotic, which lowers the fit below 2).
    assert np.all(errors > 0) and np.all(np.diff(errors) < 0)
    assert fitted_rate(ns, errors) > 1.6
    # The finest mesh is within 2.5 % (measured 1.71 %).
    assert errors[-1] < 0.025


def test_one_point_with_hourglass_control_does_not_lock():
    ns = (1, 2, 4)
    errors = beam_errors(ns, "hex", "one_point")
    # Measured -0.14 %, +0.11 %, +0.06 %: already one element through the depth is right to
    # well under 1 %, where full integration is 23 % off (the control is the incompatible-mode
    # element's own stiffness of the hourglass shapes, exact in pure bending). 0.5 % bounds the
    # lumped-mass and shear-variation errors of the coarsest mesh.
    assert np.all(np.abs(errors) < 0.005)
    # And it converges to the Timoshenko frequency, not to Euler–Bernoulli's, 1.6 % higher:
    # the finest mesh is within a tenth of that gap.
    gap = euler_bernoulli_frequency() / timoshenko_frequency() - 1
    assert abs(errors[-1]) < 0.1 * gap


def test_tetrahedra_converge_in_bending():
    ns = (1, 2, 4)
    errors = beam_errors(ns, "tet", "full")
    # (c) Linear tetrahedra lock harder (+86 % on the coarsest mesh, measured), and converge:
    # measured +86 %, +29 %, +8.3 %, fitted rate 1.69. Towards h² as for the hexahedra; 1.4
    # leaves room for the pre-asymptotic coarse end, where the rate is lower (1.57 between
    # the first two meshes).
    assert np.all(np.diff(errors) < 0) and np.all(errors > 0)
    assert fitted_rate(ns, errors) > 1.4
    assert errors[-1] < 0.1                          # measured 8.3 %


@pytest.mark.long
@pytest.mark.parametrize("cell_type, integration", [("hex", "full"), ("tet", "full")])
def test_bending_ladder_reaches_the_asymptotic_rate(cell_type, integration):
    # A finer ladder (up to 80 × 8 × 8 hexahedra, 20k dofs; ~10 s): between the three finest
    # meshes the observed order is that of linear elements, 2 (measured 1.92 for hexahedra
    # with errors 6.5 %, 1.7 %, 0.45 %; 1.86 for tetrahedra with 29 %, 8.3 %, 2.2 %).
    ns = (2, 4, 8)
    errors = beam_errors(ns, cell_type, integration)
    assert np.all(np.diff(errors) < 0)
    assert fitted_rate(ns, errors) > 1.75


@pytest.mark.long
def test_one_point_ladder_stays_on_the_timoshenko_frequency():
    # On the finest mesh the one-point element sits 0.04 % above Timoshenko's frequency
    # (measured +0.039 %): what is left is the 3D beam's own difference from Timoshenko's
    # model (shear coefficient, warping), not a discretisation error.
    errors = beam_errors((8,), "hex", "one_point")
    assert abs(errors[0]) < 1e-3


# ------------------------------------------------------------------ bad input
CUBE = (0.5 * (HEX_CORNERS + 1.0))[None]


@pytest.mark.parametrize("call, field", [
    (lambda: fem3d.elasticity_matrix_3d(float("nan"), 0.3), "material.E"),
    (lambda: fem3d.elasticity_matrix_3d(-1.0, 0.3), "material.E"),
    (lambda: fem3d.elasticity_matrix_3d(1.0, 0.5), "material.nu"),
    (lambda: fem3d.elasticity_matrix_3d(1.0, float("nan")), "material.nu"),
    (lambda: fem3d.element_stiffness3d(CUBE, np.eye(6), "hex", "reduced"), "integration"),
    (lambda: fem3d.element_stiffness3d(CUBE, np.eye(6), "tet"), "cell_type"),
    (lambda: fem3d.element_stiffness3d(CUBE[:, :5], np.eye(6), "hex"), "xyz"),
    (lambda: fem3d.element_stiffness3d(CUBE[..., :2], np.eye(6), "hex"), "xyz"),
    (lambda: fem3d.element_stiffness3d(CUBE, np.eye(3), "hex"), "D"),
    (lambda: fem3d.quadrature3d("hex", "two_point"), "integration"),
    (lambda: fem3d.shape_functions3d("wedge", np.zeros((1, 3))), "mesh.cell_type"),
    (lambda: fem3d.face_load_weights3d(CUBE[:, :5]), "face_xyz"),
])
def test_bad_input_is_refused_naming_the_field(call, field):
    with pytest.raises(InputError) as info:
        call()
    assert info.value.field == field
