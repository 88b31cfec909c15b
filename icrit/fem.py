"""Element formulations of 2D linear elasticity, vectorised over cells.

Bilinear quadrilaterals (``"quad"``, Q4, 2×2 Gauss points, full integration) and
linear triangles (``"tri"``, T3) in plane strain, plane stress and axisymmetry.
Every function takes the node coordinates of many cells at once, an array
``xy`` of shape ``(n_cells, n_nodes_per_cell, 2)``, and returns one matrix per
cell; no backend is assumed.

Conventions
-----------
* Element degrees of freedom are interleaved per node: ``(u_x0, u_y0, u_x1, u_y1, ...)``.
* Strain and stress vectors are ordered ``xx, yy, xy`` and, in axisymmetric
  runs, ``tt`` (hoop), as :data:`icrit.backend.STRESS_COMPONENTS`. The strain
  vector holds the engineering shear strain ``γ_xy = 2 ε_xy``; the stress
  vector the tensor shear stress ``σ_xy``.
* Axisymmetric runs use x = r >= 0 and y = z; the hoop strain is ``u_r / r``;
  integrals carry the weight r, so stiffness, mass and forces are per radian.
  Plane runs multiply by the out-of-plane ``thickness``.
* Quadrature: Q4 uses 2×2 Gauss points everywhere. A plane T3 has constant
  strain, one point at the centroid is exact. An axisymmetric T3 uses the
  three-point interior rule: a one-point rule would leave a spurious
  zero-energy mode (an in-plane rotation about the centroid has zero hoop
  strain there).
* Masses are lumped by row sums of the consistent mass, which for these
  elements equals ``ρ ∫ N_i dV`` (weight r in axisymmetric runs): positive for
  every node of a Q4 or T3 with positive area.

Examples
--------
>>> import numpy as np
>>> from icrit import fem
>>> xy = np.array([[[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]]])
>>> D = fem.elasticity_matrix(1.0, 0.25, "plane_strain")
>>> k = fem.element_stiffness(xy, D, "quad", "plane_strain")
>>> k.shape, bool(np.allclose(k, k.transpose(0, 2, 1)))
((1, 8, 8), True)
>>> np.round(fem.lumped_mass(xy, 2.0, "quad", "plane_strain"), 12).tolist()
[[0.5, 0.5, 0.5, 0.5]]
"""

from __future__ import annotations

import numpy as np

from .errors import InputError
from .materials import check_analysis

#: Number of stress components per analysis (``xx, yy, xy`` [, ``tt``]).
N_STRESS = {"plane_strain": 3, "plane_stress": 3, "axisymmetric": 4}

_ROOT3 = 1.0 / np.sqrt(3.0)


def n_stress_components(analysis: str) -> int:
    """Number of stress components: 3 in plane runs, 4 (with hoop ``tt``) in axisymmetric runs."""
    return N_STRESS[check_analysis(analysis)]


def elasticity_matrix(E: float, nu: float, analysis: str) -> np.ndarray:
    """Isotropic elasticity matrix D with σ = D ε (engineering shear strain).

    Parameters
    ----------
    E, nu : float
        Young's modulus in Pa and Poisson's ratio.
    analysis : {"plane_strain", "plane_stress", "axisymmetric"}

    Returns
    -------
    numpy.ndarray
        Shape (3, 3) in plane runs, (4, 4) in axisymmetric runs (order ``xx, yy, xy, tt``).

    Examples
    --------
    >>> elasticity_matrix(1.0, 0.0, "plane_stress").tolist()
    [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 0.5]]
    """
    check_analysis(analysis)
    if analysis == "plane_stress":
        c = E / (1.0 - nu * nu)
        return c * np.array([[1.0, nu, 0.0], [nu, 1.0, 0.0], [0.0, 0.0, 0.5 * (1.0 - nu)]])
    lam = E * nu / ((1.0 + nu) * (1.0 - 2.0 * nu))
    mu = E / (2.0 * (1.0 + nu))
    full = np.array([[lam + 2 * mu, lam, 0.0, lam],
                     [lam, lam + 2 * mu, 0.0, lam],
                     [0.0, 0.0, mu, 0.0],
                     [lam, lam, 0.0, lam + 2 * mu]])
    return full if analysis == "axisymmetric" else full[:3, :3].copy()


# ----------------------------------------------------------------- reference elements
def quadrature(cell_type: str, analysis: str) -> tuple[np.ndarray, np.ndarray]:
    """Quadrature points (nq, 2) in reference coordinates and weights (nq,).

    Q4: 2×2 Gauss on [-1, 1]². T3 (reference triangle of area 1/2): the centroid
    in plane runs, the three interior points (1/6, 1/6), (2/3, 1/6), (1/6, 2/3)
    in axisymmetric runs.
    """
    check_analysis(analysis)
    if cell_type == "quad":
        g = _ROOT3
        return np.array([[-g, -g], [g, -g], [g, g], [-g, g]]), np.ones(4)
    if cell_type == "tri":
        if analysis == "axisymmetric":
            return (np.array([[1 / 6, 1 / 6], [2 / 3, 1 / 6], [1 / 6, 2 / 3]]), np.full(3, 1 / 6))
        return np.array([[1 / 3, 1 / 3]]), np.array([0.5])
    raise InputError("mesh.cell_type", cell_type, "'quad' or 'tri'")


def centroid_point(cell_type: str) -> np.ndarray:
    """Reference coordinates of the cell centroid, shape (1, 2)."""
    if cell_type == "quad":
        return np.zeros((1, 2))
    if cell_type == "tri":
        return np.array([[1 / 3, 1 / 3]])
    raise InputError("mesh.cell_type", cell_type, "'quad' or 'tri'")


def shape_functions(cell_type: str, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Shape functions N (nq, nen) and their reference derivatives dN (nq, nen, 2) at ``points``.

    Examples
    --------
    >>> N, dN = shape_functions("quad", np.zeros((1, 2)))
    >>> N.tolist()
    [[0.25, 0.25, 0.25, 0.25]]
    """
    p = np.asarray(points, dtype=float)
    xi, eta = p[:, 0], p[:, 1]
    if cell_type == "quad":
        sx = np.array([-1.0, 1.0, 1.0, -1.0])
        sy = np.array([-1.0, -1.0, 1.0, 1.0])
        ax = 1.0 + xi[:, None] * sx
        ay = 1.0 + eta[:, None] * sy
        N = 0.25 * ax * ay
        dN = np.stack([0.25 * sx * ay, 0.25 * sy * ax], axis=2)
        return N, dN
    if cell_type == "tri":
        N = np.stack([1.0 - xi - eta, xi, eta], axis=1)
        dN = np.broadcast_to(np.array([[-1.0, -1.0], [1.0, 0.0], [0.0, 1.0]]), (len(p), 3, 2)).copy()
        return N, dN
    raise InputError("mesh.cell_type", cell_type, "'quad' or 'tri'")


def _cell_type_of(xy: np.ndarray) -> str:
    nen = xy.shape[1]
    if nen == 4:
        return "quad"
    if nen == 3:
        return "tri"
    raise InputError("xy", xy.shape, "cell coordinates of shape (n_cells, 3 or 4, 2)")


def strain_displacement(xy: np.ndarray, analysis: str, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Strain-displacement matrices B and integration weights at reference ``points``.

    Parameters
    ----------
    xy : numpy.ndarray
        Node coordinates, shape (n_cells, nen, 2); nen = 4 (Q4) or 3 (T3).
    analysis : str
        The 2D idealisation.
    points : numpy.ndarray
        Reference coordinates (nq, 2).

    Returns
    -------
    B : numpy.ndarray
        Shape (n_cells, nq, n_stress, 2 nen), ε = B u_e.
    jac : numpy.ndarray
        Shape (n_cells, nq): det J, times r in axisymmetric runs (multiply by the
        reference weights to integrate).

    Examples
    --------
    >>> xy = np.array([[[0.0, 0.0], [2.0, 0.0], [0.0, 1.0]]])
    >>> B, jac = strain_displacement(xy, "plane_strain", np.array([[1 / 3, 1 / 3]]))
    >>> u = np.array([0.0, 0.0, 2.0, 0.0, 0.0, 0.0])          # u_x = x
    >>> (B[0, 0] @ u).tolist(), jac.tolist()
    ([1.0, 0.0, 0.0], [[2.0]])
    """
    check_analysis(analysis)
    xy = np.asarray(xy, dtype=float)
    cell_type = _cell_type_of(xy)
    N, dN = shape_functions(cell_type, points)
    n, nen = xy.shape[:2]
    nq = len(N)
    J = np.einsum("qia,eib->eqab", dN, xy)                       # J[a, b] = d x_b / d ξ_a
    det = J[..., 0, 0] * J[..., 1, 1] - J[..., 0, 1] * J[..., 1, 0]
    inv = np.empty_like(J)
    inv[..., 0, 0] = J[..., 1, 1] / det
    inv[..., 1, 1] = J[..., 0, 0] / det
    inv[..., 0, 1] = -J[..., 0, 1] / det
    inv[..., 1, 0] = -J[..., 1, 0] / det
    dNdx = np.einsum("eqba,qia->eqib", inv, dN)                  # d N_i / d x_b
    nc = N_STRESS[analysis]
    B = np.zeros((n, nq, nc, 2 * nen))
    B[..., 0, 0::2] = dNdx[..., 0]
    B[..., 1, 1::2] = dNdx[..., 1]
    B[..., 2, 0::2] = dNdx[..., 1]
    B[..., 2, 1::2] = dNdx[..., 0]
    jac = det
    if analysis == "axisymmetric":
        r = np.einsum("qi,ei->eq", N, xy[..., 0])
        B[..., 3, 0::2] = N[None, :, :] / r[..., None]
        jac = det * r
    return B, jac


def _per_cell(value, n: int, shape: tuple) -> np.ndarray:
    """Broadcast a scalar/matrix (or one per cell) to shape (n, *shape)."""
    arr = np.asarray(value, dtype=float)
    return np.broadcast_to(arr, (n, *shape))


def element_stiffness(xy: np.ndarray, D: np.ndarray, cell_type: str, analysis: str,
                      thickness: float = 1.0) -> np.ndarray:
    """Element stiffness matrices K_e = ∫ Bᵀ D B dV, shape (n_cells, 2 nen, 2 nen).

    ``D`` is one elasticity matrix or one per cell (n_cells, n_stress, n_stress).
    ``thickness`` multiplies plane runs; axisymmetric matrices are per radian.
    """
    xy = np.asarray(xy, dtype=float)
    points, weights = quadrature(cell_type, analysis)
    B, jac = strain_displacement(xy, analysis, points)
    nc = B.shape[2]
    Dc = _per_cell(D, len(xy), (nc, nc))
    dV = jac * weights * (1.0 if analysis == "axisymmetric" else thickness)
    DB = np.einsum("ekl,eqlj->eqkj", Dc, B)
    return np.einsum("eqki,eqkj,eq->eij", B, DB, dV)


def lumped_mass(xy: np.ndarray, rho, cell_type: str, analysis: str, thickness: float = 1.0) -> np.ndarray:
    """Lumped nodal masses ρ ∫ N_i dV (weight r in axisymmetric runs), shape (n_cells, nen).

    The quadrature is exact for these integrands (Q4: 2×2 Gauss; axisymmetric T3:
    the three-point rule integrates N_i r exactly).

    Examples
    --------
    >>> xy = np.array([[[1.0, 0.0], [2.0, 0.0], [1.0, 1.0]]])
    >>> m = lumped_mass(xy, 12.0, "tri", "axisymmetric")   # ρ A (r_i + Σr) / 12
    >>> np.round(m, 12).tolist()
    [[2.5, 3.0, 2.5]]
    """
    xy = np.asarray(xy, dtype=float)
    points, weights = quadrature(cell_type, analysis)
    N, dN = shape_functions(cell_type, points)
    J = np.einsum("qia,eib->eqab", dN, xy)
    det = J[..., 0, 0] * J[..., 1, 1] - J[..., 0, 1] * J[..., 1, 0]
    if analysis == "axisymmetric":
        det = det * np.einsum("qi,ei->eq", N, xy[..., 0])
    else:
        det = det * thickness
    rho_e = _per_cell(rho, len(xy), ())
    return rho_e[:, None] * np.einsum("eq,q,qi->ei", det, weights, N)


def centroid_stress_operator(xy: np.ndarray, D: np.ndarray, cell_type: str, analysis: str) -> np.ndarray:
    """Operator S_e with σ(centroid) = S_e u_e, shape (n_cells, n_stress, 2 nen).

    This is the one-point stress of a cell used by the fracture criterion (the
    mean stress over a cell of size d).
    """
    xy = np.asarray(xy, dtype=float)
    B, _ = strain_displacement(xy, analysis, centroid_point(cell_type))
    nc = B.shape[2]
    Dc = _per_cell(D, len(xy), (nc, nc))
    return np.einsum("ekl,elj->ekj", Dc, B[:, 0])


# ----------------------------------------------------------------- boundary edges
def edge_outward_normals(xa: np.ndarray, xb: np.ndarray) -> np.ndarray:
    """Unit outward normals (k, 2) of edges a→b with the body on their left.

    Examples
    --------
    >>> edge_outward_normals(np.array([[0.0, 0.0]]), np.array([[1.0, 0.0]])).tolist()
    [[0.0, -1.0]]
    """
    t = np.asarray(xb, float) - np.asarray(xa, float)
    length = np.hypot(t[:, 0], t[:, 1])
    return np.column_stack([t[:, 1], -t[:, 0]]) / length[:, None]


def edge_load_weights(xa: np.ndarray, xb: np.ndarray, analysis: str, thickness: float = 1.0) -> np.ndarray:
    """Consistent nodal weights ∫ N_a dS and ∫ N_b dS of linear edges, shape (k, 2).

    A uniform traction t on the edge gives the nodal forces ``w[:, 0] t`` and
    ``w[:, 1] t``. In axisymmetric runs the weight r enters (per radian):
    ``L (2 r_a + r_b) / 6`` and ``L (r_a + 2 r_b) / 6``; in plane runs ``L t / 2``.

    Examples
    --------
    >>> edge_load_weights(np.array([[1.0, 0.0]]), np.array([[1.0, 3.0]]), "axisymmetric").tolist()
    [[1.5, 1.5]]
    """
    check_analysis(analysis)
    xa = np.asarray(xa, float)
    xb = np.asarray(xb, float)
    length = np.hypot(*(xb - xa).T)
    if analysis == "axisymmetric":
        ra, rb = xa[:, 0], xb[:, 0]
        return np.column_stack([length * (2 * ra + rb) / 6.0, length * (ra + 2 * rb) / 6.0])
    half = 0.5 * length * thickness
    return np.column_stack([half, half])


# ----------------------------------------------------------------- stability
def element_max_eigenvalue(ke: np.ndarray, mass: np.ndarray) -> np.ndarray:
    """Largest eigenvalue ω_e² of M_e⁻¹ K_e per element, shape (n_cells,).

    ``mass`` holds the lumped nodal masses (n_cells, nen); both components of a
    node carry its mass. By the element eigenvalue theorem, the largest ω² of an
    assembled lumped-mass system never exceeds the largest element value, with
    or without ties between elements.

    Examples
    --------
    >>> xy = np.array([[[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]]])
    >>> D = elasticity_matrix(1.0, 0.0, "plane_stress")
    >>> k = element_stiffness(xy, D, "quad", "plane_stress")
    >>> m = lumped_mass(xy, 1.0, "quad", "plane_stress")
    >>> float(np.round(element_max_eigenvalue(k, m)[0], 12))   # 4 c² / h² of a bar element
    4.0
    """
    dof_mass = np.repeat(np.asarray(mass, float), 2, axis=1)
    scale = 1.0 / np.sqrt(dof_mass)
    A = ke * scale[:, :, None] * scale[:, None, :]
    return np.linalg.eigvalsh(A)[:, -1]
