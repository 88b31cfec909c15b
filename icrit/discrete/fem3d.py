"""Element formulations of 3D linear elasticity, vectorised over cells.

Trilinear hexahedra (``"hex"``, H8) and linear tetrahedra (``"tet"``, T4) on the node order
of :mod:`icrit.model.volume_mesh`. Every function takes the node coordinates of many cells
at once, an array ``xyz`` of shape ``(n_cells, n_nodes_per_cell, 3)``, and returns one
matrix per cell, as :mod:`icrit.discrete.fem` does in 2D; no backend is assumed.

Conventions
-----------
* Element degrees of freedom are interleaved per node: ``(u_x0, u_y0, u_z0, u_x1, ...)``.
* Strain and stress vectors are in the Voigt order ``xx, yy, zz, yz, xz, xy``. The strain
  vector holds the engineering shear strains ``γ_yz = 2 ε_yz`` etc., the stress vector the
  tensor shear stresses ``σ_yz`` etc., so that ``σ = D ε`` and ``σ · ε`` is twice the
  energy density.
* Masses are lumped by row sums of the consistent mass, which for these elements equals
  ``ρ ∫ N_i dV``: positive for every node of a T4, and of an H8 whose Jacobian is positive
  throughout (:class:`~icrit.model.volume_mesh.VolumeMesh` checks it at the corners); a
  cuboid gets ρV/8 per node.

Integration
-----------
* T4 has constant strain: one point at the centroid is exact, whatever the rule asked.
* H8 ``"full"``: 2×2×2 Gauss points, exact for the stiffness of a parallelepiped. In bending
  it locks: the bilinear displacement of a bent element carries a spurious shear strain
  (and, through the thickness, a constrained Poisson contraction), so a beam of one
  element through its depth is far too stiff (tests/test_fem3d.py measures +23 % on the
  first frequency of a simply supported beam of 10 cubes, 1.7 % with 4 cells through the depth).
* H8 ``"one_point"``: the constant-strain part at one point, with the exact cell-mean
  strain matrix ``B̄ = (1/V) ∫ B dV`` (its nodal forces of a uniform stress, ``V B̄ᵀ σ``,
  are ``∫ Bᵀ σ dV`` on any shape, so the patch test passes; with B at the centroid they
  are right on parallelepipeds only), plus a stiffness-based hourglass control whose
  coefficients come from the element itself, not from a tuning parameter:

  - the nodal displacements of each component are split uniquely as
    ``u = L a + H q``, L the linear fields (1, x, y, z at the nodes) and H the four
    hourglass vectors (ξη, ηζ, ξζ, ξηζ at the nodes); ``q = Γᵀ u`` with Γᵀ the last four
    rows of ``[L H]⁻¹``, so that Γᵀ L = 0: the control never acts on a linear field and
    the patch test survives it;
  - the 12 hourglass coordinates q (4 modes × 3 components) are resisted by the element's
    own stiffness of those shapes, ``K_qq = Hᵀ K_IM H``, where K_IM is the stiffness of
    the hexahedron with the nine incompatible modes ``1 - ξ²``, ``1 - η²``, ``1 - ζ²`` of
    Wilson and Taylor condensed out (Taylor's correction evaluates their gradients with the
    centre Jacobian, so they carry no mean strain and the patch test holds);
  - ``K_e = V B̄ᵀ D B̄ + Γ K_qq Γᵀ``.

  On a parallelepiped this is exactly the incompatible-mode hexahedron (the linear and
  hourglass parts are then uncoupled in both terms), which represents pure bending
  exactly: the spurious shear is what the incompatible modes take up. So it has no
  hourglass modes (six zero eigenvalues, the rigid motions), no shear locking, and no
  coefficient to tune: the beam of 10 cubes is within 0.15 % of its frequency
  (tests/test_fem3d.py). A Flanagan–Belytschko control ``k γ γᵀ`` would need the
  coefficient k chosen by hand, too small letting hourglass modes grow, too large locking;
  this one is the element's own stiffness of its hourglass shapes. On a distorted cell it
  differs from both the full and the incompatible-mode element, and still passes the patch
  test and keeps exactly six zero eigenvalues.
* H8 ``"one_point_uncontrolled"``: the constant-strain part alone. It has 12 hourglass
  modes per cell (18 zero eigenvalues of 24), is offered only to show them, and
  :func:`stiffness_matrix3d` refuses it.

Examples
--------
>>> import numpy as np
>>> from icrit.discrete import fem3d
>>> from icrit.model.volume_mesh import HEX_CORNERS
>>> xyz = (0.5 * (HEX_CORNERS + 1.0))[None]                    # the unit cube
>>> D = fem3d.elasticity_matrix_3d(1.0, 0.25)
>>> k = fem3d.element_stiffness3d(xyz, D, "hex")
>>> k.shape, bool(np.allclose(k, k.transpose(0, 2, 1)))
((1, 24, 24), True)
>>> np.round(fem3d.lumped_mass3d(xyz, 8.0), 12).tolist()
[[1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0]]
"""

from __future__ import annotations

import math

import numpy as np

from icrit.discrete.fem import CELL_BATCH, assemble, quadrature, shape_functions
from icrit.errors import InputError
from icrit.model.volume_mesh import HEX_CORNERS, NODES_PER_CELL_3D, hex_shape_functions

#: Integration rules of :func:`element_stiffness3d` (see the module's description).
INTEGRATIONS = ("full", "one_point", "one_point_uncontrolled")

#: Number of stress components in 3D (``xx, yy, zz, yz, xz, xy``).
N_STRESS_3D = 6

#: Hourglass vectors of the hexahedron at its nodes, shape (4, 8): ξη, ηζ, ξζ, ξηζ.
HOURGLASS_VECTORS = np.stack([HEX_CORNERS[:, 0] * HEX_CORNERS[:, 1], HEX_CORNERS[:, 1] * HEX_CORNERS[:, 2],
                              HEX_CORNERS[:, 0] * HEX_CORNERS[:, 2], HEX_CORNERS.prod(axis=1)])


def elasticity_matrix_3d(E: float, nu: float) -> np.ndarray:
    """Isotropic elasticity matrix D (6, 6) with σ = D ε (Voigt order, engineering shear strains).

    Parameters
    ----------
    E, nu : float
        Young's modulus in Pa (> 0) and Poisson's ratio (-1 < nu < 0.5, where D is positive
        definite).

    Examples
    --------
    >>> D = elasticity_matrix_3d(1.0, 0.0)
    >>> np.diag(D).tolist()
    [1.0, 1.0, 1.0, 0.5, 0.5, 0.5]
    """
    if not (isinstance(E, (int, float)) and math.isfinite(E) and E > 0):
        raise InputError("material.E", E, "a finite number > 0")
    if not (isinstance(nu, (int, float)) and -1.0 < nu < 0.5):
        raise InputError("material.nu", nu, "-1 < nu < 0.5")
    lam = E * nu / ((1.0 + nu) * (1.0 - 2.0 * nu))
    mu = E / (2.0 * (1.0 + nu))
    D = np.zeros((6, 6))
    D[:3, :3] = lam
    D[[0, 1, 2], [0, 1, 2]] += 2.0 * mu
    D[[3, 4, 5], [3, 4, 5]] = mu
    return D


# ----------------------------------------------------------------- reference elements
def _check_cell_type(cell_type: str) -> str:
    if cell_type not in NODES_PER_CELL_3D:
        raise InputError("mesh.cell_type", cell_type, "'hex' or 'tet'")
    return cell_type


def quadrature3d(cell_type: str, rule: str = "full") -> tuple[np.ndarray, np.ndarray]:
    """Quadrature points (nq, 3) in reference coordinates and weights (nq,).

    hex ``"full"``: 2×2×2 Gauss on [-1, 1]³ (points ±1/√3, weights 1); hex ``"one_point"``:
    the centre, weight 8. tet (reference tetrahedron of volume 1/6): the centroid, weight
    1/6, for either rule (exact for the constant strain and for ∫ N_i).

    Examples
    --------
    >>> points, weights = quadrature3d("hex")
    >>> points.shape, float(weights.sum())
    ((8, 3), 8.0)
    """
    _check_cell_type(cell_type)
    if rule not in ("full", "one_point"):
        raise InputError("integration", rule, "'full' or 'one_point'")
    if cell_type == "tet":
        return np.full((1, 3), 0.25), np.array([1.0 / 6.0])
    if rule == "full":
        return HEX_CORNERS / np.sqrt(3.0), np.ones(8)
    return np.zeros((1, 3)), np.array([8.0])


def shape_functions3d(cell_type: str, points) -> tuple[np.ndarray, np.ndarray]:
    """Shape functions N (nq, nen) and their reference derivatives dN (nq, nen, 3) at ``points``.

    hex: trilinear on [-1, 1]³ (:func:`icrit.model.volume_mesh.hex_shape_functions`); tet:
    ``N = (1 - ξ - η - ζ, ξ, η, ζ)`` on the reference tetrahedron.

    Examples
    --------
    >>> N, dN = shape_functions3d("tet", np.full((1, 3), 0.25))
    >>> N.tolist(), dN[0, 0].tolist()
    ([[0.25, 0.25, 0.25, 0.25]], [-1.0, -1.0, -1.0])
    """
    _check_cell_type(cell_type)
    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    if cell_type == "hex":
        return hex_shape_functions(p)
    N = np.column_stack([1.0 - p.sum(axis=1), p])
    dN = np.broadcast_to(np.vstack([-np.ones(3), np.eye(3)]), (len(p), 4, 3)).copy()
    return N, dN


def _cell_type_of(xyz: np.ndarray) -> str:
    if xyz.ndim == 3 and xyz.shape[2] == 3:
        for cell_type, nen in NODES_PER_CELL_3D.items():
            if xyz.shape[1] == nen:
                return cell_type
    raise InputError("xyz", xyz.shape, "cell coordinates of shape (n_cells, 8 or 4, 3)")


def _coordinates(xyz, cell_type: str | None = None) -> tuple[np.ndarray, str]:
    """``xyz`` as float64 with its cell type (checked against ``cell_type`` when given)."""
    xyz = np.asarray(xyz, dtype=np.float64)
    found = _cell_type_of(xyz)
    if cell_type is not None and _check_cell_type(cell_type) != found:
        raise InputError("cell_type", cell_type, f"{found!r} for cells of {xyz.shape[1]} nodes")
    return xyz, found


def _voigt(dNdx: np.ndarray) -> np.ndarray:
    """Strain-displacement matrices (..., 6, 3 nen) from gradients dN_i/dx_b (..., nen, 3)."""
    nen = dNdx.shape[-2]
    B = np.zeros((*dNdx.shape[:-2], 6, 3 * nen))
    dx, dy, dz = dNdx[..., 0], dNdx[..., 1], dNdx[..., 2]
    B[..., 0, 0::3] = dx
    B[..., 1, 1::3] = dy
    B[..., 2, 2::3] = dz
    B[..., 3, 1::3] = dz                  # γ_yz = du_y/dz + du_z/dy
    B[..., 3, 2::3] = dy
    B[..., 4, 0::3] = dz                  # γ_xz = du_x/dz + du_z/dx
    B[..., 4, 2::3] = dx
    B[..., 5, 0::3] = dy                  # γ_xy = du_x/dy + du_y/dx
    B[..., 5, 1::3] = dx
    return B


def _jacobians(xyz: np.ndarray, dN: np.ndarray) -> np.ndarray:
    """J[e, q, a, b] = d x_b / d ξ_a."""
    return np.einsum("qia,eib->eqab", dN, xyz)


def strain_displacement3d(xyz, points) -> tuple[np.ndarray, np.ndarray]:
    """Strain-displacement matrices B and Jacobian determinants at reference ``points``.

    Parameters
    ----------
    xyz : numpy.ndarray
        Node coordinates, shape (n_cells, nen, 3); nen = 8 (H8) or 4 (T4).
    points : numpy.ndarray
        Reference coordinates (nq, 3).

    Returns
    -------
    B : numpy.ndarray
        Shape (n_cells, nq, 6, 3 nen), ε = B u_e.
    det : numpy.ndarray
        Shape (n_cells, nq): det J (multiply by the reference weights to integrate).

    Examples
    --------
    >>> xyz = np.array([[[0.0, 0.0, 0.0], [2.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]])
    >>> B, det = strain_displacement3d(xyz, np.full((1, 3), 0.25))
    >>> u = np.zeros(12); u[3] = 2.0                        # u_x = x
    >>> (B[0, 0] @ u).tolist(), det.tolist()
    ([1.0, 0.0, 0.0, 0.0, 0.0, 0.0], [[2.0]])
    """
    xyz, cell_type = _coordinates(xyz)
    _, dN = shape_functions3d(cell_type, points)
    J = _jacobians(xyz, dN)
    dNdx = np.einsum("eqba,qia->eqib", np.linalg.inv(J), dN)    # d N_i / d x_b
    return _voigt(dNdx), np.linalg.det(J)


def _per_cell_D(D, n: int) -> np.ndarray:
    """One elasticity matrix, or one per cell, as an (n, 6, 6) view."""
    D = np.asarray(D, dtype=np.float64)
    if D.shape not in ((6, 6), (n, 6, 6)):
        raise InputError("D", D.shape, f"an elasticity matrix of shape (6, 6) or ({n}, 6, 6)")
    return np.broadcast_to(D, (n, 6, 6))


def _integrate(Ba: np.ndarray, D: np.ndarray, Bb: np.ndarray, dV: np.ndarray) -> np.ndarray:
    """Σ_q Baᵀ D Bb dV per cell."""
    DB = np.einsum("ekl,eqlj->eqkj", D, Bb * dV[:, :, None, None])
    return np.einsum("eqki,eqkj->eij", Ba, DB, optimize=True)


def element_stiffness3d(xyz, D, cell_type: str, integration: str = "full") -> np.ndarray:
    """Element stiffness matrices K_e, shape (n_cells, 3 nen, 3 nen).

    Parameters
    ----------
    xyz : numpy.ndarray
        Node coordinates (n_cells, nen, 3).
    D : numpy.ndarray
        One elasticity matrix (6, 6) or one per cell (n_cells, 6, 6).
    cell_type : {"hex", "tet"}
    integration : {"full", "one_point", "one_point_uncontrolled"}
        See the module's description; a tetrahedron is the same under all three.

    Examples
    --------
    >>> cube = (0.5 * (HEX_CORNERS + 1.0))[None]
    >>> D = elasticity_matrix_3d(1.0, 0.3)
    >>> counts = [int(np.sum(np.linalg.eigvalsh(element_stiffness3d(cube, D, "hex", rule)[0]) < 1e-9))
    ...           for rule in INTEGRATIONS]
    >>> counts          # zero-energy modes: the 6 rigid motions, and 12 hourglass modes uncontrolled
    [6, 6, 18]
    """
    xyz, cell_type = _coordinates(xyz, cell_type)
    if integration not in INTEGRATIONS:
        raise InputError("integration", integration, " or ".join(repr(r) for r in INTEGRATIONS))
    Dc = _per_cell_D(D, len(xyz))
    points, weights = quadrature3d(cell_type, "full")
    B, det = strain_displacement3d(xyz, points)
    dV = det * weights
    if cell_type == "tet" or integration == "full":
        return _integrate(B, Dc, B, dV)
    volume = dV.sum(axis=1)
    B_mean = np.einsum("eqkj,eq->ekj", B, dV) / volume[:, None, None]     # (1/V) ∫ B dV, exact
    k = np.einsum("eki,ekj->eij", B_mean, np.einsum("ekl,elj->ekj", Dc, B_mean)) * volume[:, None, None]
    if integration == "one_point_uncontrolled":
        return k
    return k + _hourglass_stiffness(xyz, Dc, B, dV, det, points)


def _hourglass_stiffness(xyz, Dc, B, dV, det, points) -> np.ndarray:
    """Γ K_qq Γᵀ of the ``"one_point"`` hexahedron (see the module's description)."""
    n = len(xyz)
    # The incompatible modes 1 - ξ_k² (k = 0, 1, 2), per component, with Taylor's gradients:
    # (det J0 / det J) J0⁻¹ ∇_ξ, J0 the Jacobian at the centre.
    _, dN0 = hex_shape_functions(np.zeros((1, 3)))
    J0 = _jacobians(xyz, dN0)[:, 0]
    grad_ref = np.zeros((len(points), 3, 3))                      # [q, mode k, ξ_a]
    grad_ref[:, [0, 1, 2], [0, 1, 2]] = -2.0 * points
    dphi = np.einsum("eba,qka->eqkb", np.linalg.inv(J0), grad_ref)
    dphi *= (np.linalg.det(J0)[:, None] / det)[:, :, None, None]
    Bi = _voigt(dphi)                                             # (n, nq, 6, 9)
    k_uu = _integrate(B, Dc, B, dV)
    k_ui = _integrate(B, Dc, Bi, dV)
    k_ii = _integrate(Bi, Dc, Bi, dV)
    k_im = k_uu - k_ui @ np.linalg.solve(k_ii, k_ui.transpose(0, 2, 1))
    # u = L a + H q per component; Γᵀ = the rows of [L H]⁻¹ that give q. L is centred and
    # scaled by the cell's size for conditioning (a change of basis of L leaves Γ as it is).
    centred = xyz - xyz.mean(axis=1, keepdims=True)
    size = np.abs(centred).max(axis=(1, 2))
    basis = np.concatenate([np.ones((n, 8, 1)), centred / size[:, None, None],
                            np.broadcast_to(HOURGLASS_VECTORS.T, (n, 8, 4))], axis=2)
    gamma_t = np.linalg.inv(basis)[:, 4:, :]                      # (n, 4, 8)
    eye = np.eye(3)
    H = np.einsum("ai,cd->icad", HOURGLASS_VECTORS, eye).reshape(24, 12)   # dof 3i+c, coordinate 3α+d
    G = np.einsum("eai,cd->eicad", gamma_t, eye).reshape(n, 24, 12)
    k_qq = H.T @ k_im @ H
    return G @ k_qq @ G.transpose(0, 2, 1)


def lumped_mass3d(xyz, rho) -> np.ndarray:
    """Lumped nodal masses ρ ∫ N_i dV, shape (n_cells, nen) (row sums of the consistent mass).

    Exact: 2×2×2 Gauss for H8 (N_i det J is of degree at most 3 in each coordinate), the
    centroid for T4 (N_i linear), which gives ρV/4 per node. ``rho`` is one density or one
    per cell.

    Examples
    --------
    >>> xyz = np.array([[[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]])
    >>> np.round(lumped_mass3d(xyz, 24.0), 12).tolist()          # ρ V / 4 with V = 1/6
    [[1.0, 1.0, 1.0, 1.0]]
    """
    xyz, cell_type = _coordinates(xyz)
    points, weights = quadrature3d(cell_type, "full")
    N, dN = shape_functions3d(cell_type, points)
    det = np.linalg.det(_jacobians(xyz, dN))
    rho_e = np.broadcast_to(np.asarray(rho, dtype=np.float64), (len(xyz),))
    return rho_e[:, None] * np.einsum("eq,q,qi->ei", det, weights, N)


def centroid_stress_operator3d(xyz, D) -> np.ndarray:
    """Operator S_e with σ(centroid) = S_e u_e, shape (n_cells, 6, 3 nen).

    The one-point stress of a cell, which the fracture criterion reads. For a tetrahedron and
    a parallelepiped it is also the cell's mean stress.
    """
    xyz, cell_type = _coordinates(xyz)
    centre = np.full((1, 3), 0.25) if cell_type == "tet" else np.zeros((1, 3))
    B, _ = strain_displacement3d(xyz, centre)
    return np.einsum("ekl,elj->ekj", _per_cell_D(D, len(xyz)), B[:, 0])


# ----------------------------------------------------------------- boundary faces
def face_load_weights3d(face_xyz) -> tuple[np.ndarray, np.ndarray]:
    """Consistent nodal weights ∫ N_i dS of faces, and their outward unit normals.

    Parameters
    ----------
    face_xyz : numpy.ndarray
        Node coordinates of the faces, (k, 3, 3) for triangles or (k, 4, 3) for bilinear
        quadrilaterals, nodes ordered so that the right-hand rule gives the outward normal
        (the order of :attr:`icrit.model.volume_mesh.VolumeMesh.face_groups`).

    Returns
    -------
    weights : numpy.ndarray
        Shape (k, 3) or (k, 4): a uniform traction t on a face gives the nodal forces
        ``weights[:, i, None] * t``; a pressure p the forces ``-p weights[:, i, None] * normals``.
        Triangles: A/3 each. Quadrilaterals: 2×2 Gauss over the bilinear surface (exact when
        the face is plane).
    normals : numpy.ndarray
        Shape (k, 3): the outward unit normal (of a warped quadrilateral, the normal at its
        centre, along the cross product of its diagonals).

    Examples
    --------
    >>> square = np.array([[[0.0, 0.0, 0.0], [0.0, 2.0, 0.0], [2.0, 2.0, 0.0], [2.0, 0.0, 0.0]]])
    >>> weights, normals = face_load_weights3d(square)       # seen from below: outward is -z
    >>> weights.round(12).tolist(), normals.tolist()
    ([[1.0, 1.0, 1.0, 1.0]], [[0.0, 0.0, -1.0]])
    """
    x = np.asarray(face_xyz, dtype=np.float64)
    if x.ndim != 3 or x.shape[2] != 3 or x.shape[1] not in (3, 4):
        raise InputError("face_xyz", x.shape, "face coordinates of shape (n_faces, 3 or 4, 3)")
    # The 2D reference elements of icrit.discrete.fem: Q4 (2×2 Gauss) and T3 (the centroid).
    kind = "quad" if x.shape[1] == 4 else "tri"
    points, weights = quadrature(kind, "plane_strain")
    N, dN = shape_functions(kind, points)
    tangents = np.einsum("qia,kib->kqab", dN, x)                  # d x / d ξ, d x / d η
    area = np.linalg.norm(np.cross(tangents[:, :, 0], tangents[:, :, 1]), axis=2)
    w = np.einsum("kq,q,qi->ki", area, weights, N)
    if kind == "quad":
        normal = np.cross(x[:, 2] - x[:, 0], x[:, 3] - x[:, 1])
    else:
        normal = np.cross(x[:, 1] - x[:, 0], x[:, 2] - x[:, 0])
    return w, normal / np.linalg.norm(normal, axis=1, keepdims=True)


# ----------------------------------------------------------------- assembly
def cell_dofs3d(cell_nodes) -> np.ndarray:
    """Dofs ``3 n + c`` of the nodes of each cell, (n_cells, 3 nen), interleaved as the
    element matrices.

    Examples
    --------
    >>> cell_dofs3d(np.array([[0, 2]])).tolist()
    [[0, 1, 2, 6, 7, 8]]
    """
    cell_nodes = np.asarray(cell_nodes, dtype=np.int64)
    return (3 * cell_nodes[:, :, None] + np.arange(3)).reshape(len(cell_nodes), -1)


def stiffness_matrix3d(mesh, D, integration: str = "full"):
    """Global stiffness matrix of a :class:`~icrit.model.volume_mesh.VolumeMesh`, scipy CSR of
    shape (3 n_nodes, 3 n_nodes); dof ``3 n + c`` is component c of node n.

    ``D`` is one elasticity matrix or one per cell. Element matrices are built
    :data:`~icrit.discrete.fem.CELL_BATCH` cells at a time and made exactly symmetric.
    ``"one_point_uncontrolled"`` is refused: its hourglass modes make the matrix singular
    beyond the rigid motions.

    Examples
    --------
    >>> from icrit.model.volume_mesh import box
    >>> K = stiffness_matrix3d(box(1.0, 1.0, 1.0, 2, 1, 1), elasticity_matrix_3d(1.0, 0.3))
    >>> K.shape, float(abs(K @ np.tile([1.0, 0.0, 0.0], 12)).max()) < 1e-12     # a translation
    ((36, 36), True)
    """
    if integration not in ("full", "one_point"):
        raise InputError("integration", integration,
                         "'full' or 'one_point' (one point without hourglass control leaves 12 zero-energy "
                         "modes per hexahedron)")
    n_dof = 3 * mesh.n_nodes
    Dc = _per_cell_D(D, mesh.n_cells)
    dofs = cell_dofs3d(mesh.cells)
    K = None
    for lo in range(0, max(mesh.n_cells, 1), CELL_BATCH):
        part = slice(lo, lo + CELL_BATCH)
        ke = element_stiffness3d(mesh.points[mesh.cells[part]], Dc[part], mesh.cell_type, integration)
        batch = assemble(0.5 * (ke + ke.transpose(0, 2, 1)), dofs[part], n_dof)
        K = batch if K is None else K + batch
    return K


def node_masses3d(mesh, rho) -> np.ndarray:
    """Lumped mass of every node of a :class:`~icrit.model.volume_mesh.VolumeMesh`, shape (n_nodes,).

    ``rho`` is one density or one per cell; the sum is ρ times the volume.

    Examples
    --------
    >>> from icrit.model.volume_mesh import box
    >>> node_masses3d(box(2.0, 1.0, 1.0, 2, 1, 1), 8.0).round(12).tolist()[:4]
    [1.0, 1.0, 1.0, 1.0]
    """
    cell_mass = lumped_mass3d(mesh.points[mesh.cells], np.broadcast_to(rho, (mesh.n_cells,)))
    return np.bincount(mesh.cells.ravel(), weights=cell_mass.ravel(), minlength=mesh.n_nodes)
