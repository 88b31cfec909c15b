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
  runs, ``tt`` (hoop), as :data:`icrit.run.backend.STRESS_COMPONENTS`. The strain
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
>>> from icrit.discrete import fem
>>> xy = np.array([[[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]]])
>>> D = fem.elasticity_matrix(1.0, 0.25, "plane_strain")
>>> k = fem.element_stiffness(xy, D, "quad", "plane_strain")
>>> k.shape, bool(np.allclose(k, k.transpose(0, 2, 1)))
((1, 8, 8), True)
>>> np.round(fem.lumped_mass(xy, 2.0, "quad", "plane_strain"), 12).tolist()
[[0.5, 0.5, 0.5, 0.5]]
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from icrit.errors import InputError
from icrit.model.materials import check_analysis, dimension

#: Number of stress components per analysis (``xx, yy, xy`` [, ``tt``]).
#: Cells whose element matrices are built at once (bounds the memory of the batched matrices).
CELL_BATCH = 16384

N_STRESS = {"plane_strain": 3, "plane_stress": 3, "axisymmetric": 4}

_ROOT3 = 1.0 / np.sqrt(3.0)


def _plane_only(analysis: str, what: str) -> None:
    """Refuse the solid analysis in the 2D element functions (its cells are in :mod:`icrit.discrete.fem3d`)."""
    if check_analysis(analysis) == "solid":
        raise InputError("analysis", analysis, f"a 2D analysis for {what} (plane_strain, plane_stress, axisymmetric; "
                         "solid cells: icrit.discrete.fem3d)")


def n_stress_components(analysis: str) -> int:
    """Number of stress components: 3 in plane runs, 4 (with hoop ``tt``) in axisymmetric runs,
    6 (``xx, yy, zz, yz, xz, xy``, :mod:`icrit.discrete.fem3d`) in solid runs."""
    if check_analysis(analysis) == "solid":
        from icrit.discrete.fem3d import N_STRESS_3D  # fem3d builds on this module

        return N_STRESS_3D
    return N_STRESS[analysis]


def elasticity_matrix(E: float, nu: float, analysis: str) -> np.ndarray:
    """Isotropic elasticity matrix D with σ = D ε (engineering shear strain).

    Parameters
    ----------
    E, nu : float
        Young's modulus in Pa and Poisson's ratio.
    analysis : {"plane_strain", "plane_stress", "axisymmetric", "solid"}

    Returns
    -------
    numpy.ndarray
        Shape (3, 3) in plane runs, (4, 4) in axisymmetric runs (order ``xx, yy, xy, tt``),
        (6, 6) in solid runs (:func:`icrit.discrete.fem3d.elasticity_matrix_3d`).

    Examples
    --------
    >>> elasticity_matrix(1.0, 0.0, "plane_stress").tolist()
    [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 0.5]]
    """
    if check_analysis(analysis) == "solid":
        from icrit.discrete.fem3d import elasticity_matrix_3d

        return elasticity_matrix_3d(E, nu)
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
    _plane_only(analysis, "the 2D quadrature")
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
    _plane_only(analysis, "strain_displacement")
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
    _plane_only(analysis, "edge loads (faces of solid meshes: icrit.discrete.fem3d.face_load_weights3d)")
    xa = np.asarray(xa, float)
    xb = np.asarray(xb, float)
    length = np.hypot(*(xb - xa).T)
    if analysis == "axisymmetric":
        ra, rb = xa[:, 0], xb[:, 0]
        return np.column_stack([length * (2 * ra + rb) / 6.0, length * (ra + 2 * rb) / 6.0])
    half = 0.5 * length * thickness
    return np.column_stack([half, half])


# ----------------------------------------------------------------- masses and assembly
def node_masses(problem, alive: np.ndarray | None = None) -> np.ndarray:
    """Lumped mass of every mesh node of a problem, shape (n_nodes,).

    The row-sum masses of :func:`lumped_mass` of every cell (with its material's density),
    summed per node: kg for the problem's thickness in plane runs, kg per radian in
    axisymmetric runs, kg in solid runs (:func:`icrit.discrete.fem3d.lumped_mass3d`). Cells
    with ``alive[e] == False`` carry no mass. A site's mass is the sum over its nodes
    (``np.bincount(site_of_node, weights=node_masses(...))``).

    Examples
    --------
    >>> from icrit.model.mesh import rectangle
    >>> from icrit.model.materials import get_material
    >>> from icrit.model.problem import Problem
    >>> basalt = get_material("basalt")
    >>> m = node_masses(Problem(rectangle(2.0, 1.0, 2, 1), (basalt,), "plane_strain"))
    >>> np.round(m / basalt.rho, 12).tolist()          # two unit squares: ρ/4 per cell and node
    [0.25, 0.25, 0.5, 0.5, 0.25, 0.25]
    """
    mesh = problem.mesh
    rho = np.array([m.rho for m in problem.materials])[problem.material_of_cell]
    if problem.analysis == "solid":
        from icrit.discrete.fem3d import lumped_mass3d  # fem3d builds on this module

        cell_mass = lumped_mass3d(mesh.points[mesh.cells], rho)
    else:
        cell_mass = lumped_mass(mesh.points[mesh.cells], rho, mesh.cell_type, problem.analysis, problem.thickness)
    if alive is not None:
        cell_mass = cell_mass * np.asarray(alive, dtype=bool)[:, None]
    return np.bincount(mesh.cells.ravel(), weights=cell_mass.ravel(), minlength=mesh.n_nodes)


def cell_dofs(cell_nodes: np.ndarray) -> np.ndarray:
    """Dofs ``2 n + c`` of the nodes (or sites) of each cell, (n_cells, 2 nen), interleaved as
    the element matrices.

    Examples
    --------
    >>> cell_dofs(np.array([[0, 2, 1]])).tolist()
    [[0, 1, 4, 5, 2, 3]]
    """
    cell_nodes = np.asarray(cell_nodes, dtype=np.int64)
    return (2 * cell_nodes[:, :, None] + np.arange(2)).reshape(len(cell_nodes), -1)


def assemble(element_matrices: np.ndarray, dofs: np.ndarray, n_dofs: int):
    """The global matrix Σ_e of the element matrices (n_cells, k, k) at ``dofs`` (n_cells, k),
    scipy CSR of shape (n_dofs, n_dofs); entries at one place are summed."""
    import scipy.sparse as sp

    k = dofs.shape[1]
    rows = np.repeat(dofs, k, axis=1).ravel()
    cols = np.tile(dofs, (1, k)).ravel()
    return sp.csr_matrix((np.asarray(element_matrices).ravel(), (rows, cols)), shape=(n_dofs, n_dofs))


# ----------------------------------------------------------------- loads and the static problem
@dataclass(frozen=True)
class LoadPattern:
    """Nodal loads of a problem as ``f[node, comp] = Σ coef · histories[term](t)``.

    One entry per (term, node, component), contributions of adjacent edges (faces in 3D)
    summed. Consistent weights (:func:`edge_load_weights`, in 3D
    :func:`icrit.discrete.fem3d.face_load_weights3d`) turn pressures and tractions into nodal
    forces (per unit thickness × ``thickness``, or per radian; of the whole body in 3D).
    """

    #: Time functions of the load terms, in the order of their indices.
    histories: tuple
    #: Loaded node of each entry (int64).
    node: np.ndarray
    #: Force component of each entry: 0 = x/r, 1 = y/z, 2 = z in 3D (int64).
    comp: np.ndarray
    #: Term (index into ``histories``) of each entry (int32).
    term: np.ndarray
    #: Force per unit value of the term's history, in N (per thickness or per radian).
    coef: np.ndarray
    #: Force components per node: 2, or 3 in solid runs.
    dim: int = 2

    def forces(self, t: float, n_nodes: int) -> np.ndarray:
        """Nodal forces (n_nodes, dim) at time ``t``."""
        values = np.array([float(np.asarray(h(np.array([float(t)]))).reshape(-1)[0]) for h in self.histories])
        out = np.zeros(self.dim * n_nodes)
        if self.node.size:
            np.add.at(out, self.dim * self.node + self.comp, self.coef * values[self.term])
        return out.reshape(n_nodes, self.dim)


def _boundary_weights(mesh, group: str, analysis: str, thickness: float):
    """The boundary elements of a group (node tuples (k, m): edges in 2D, faces in 3D), their
    consistent nodal weights ∫ N_i dS (k, m) and their outward unit normals (k, dim)."""
    if analysis == "solid":
        from icrit.discrete.fem3d import face_load_weights3d  # fem3d builds on this module

        faces = mesh.faces_of(group)
        weights, normals = face_load_weights3d(mesh.points[faces])
        return faces, weights, normals
    edges = mesh.edges_of(group)
    xa, xb = mesh.points[edges[:, 0]], mesh.points[edges[:, 1]]
    return edges, edge_load_weights(xa, xb, analysis, thickness), edge_outward_normals(xa, xb)


def load_pattern(mesh, loads, analysis: str, thickness: float = 1.0) -> LoadPattern:
    """The nodal load pattern of the :class:`~icrit.model.loads.Pressure` and
    :class:`~icrit.model.loads.Traction` loads among ``loads`` (others are ignored).

    A pressure ``p`` pushes against the outward normal n of its edges, or faces in solid runs
    (traction -p n); a traction (tx, ty), (tx, ty, tz) in solid runs, acts as given.

    Examples
    --------
    >>> from icrit.model.mesh import rectangle
    >>> from icrit.model.loads import Constant, Pressure
    >>> pattern = load_pattern(rectangle(2.0, 1.0, 2, 1), (Pressure("right", Constant(3.0)),), "plane_strain")
    >>> pattern.forces(0.0, 6)[[4, 5]].tolist()      # the two right nodes: -3 × (edge length 1)/2 in x
    [[-1.5, 0.0], [-1.5, 0.0]]
    >>> from icrit.model.volume_mesh import box
    >>> cube = box(1.0, 1.0, 1.0, 1, 1, 1)
    >>> on_top = load_pattern(cube, (Pressure("zmax", Constant(4.0)),), "solid").forces(0.0, 8)
    >>> on_top[cube.faces_of("zmax")[0]].round(12).tolist()     # -4 × (face area 1)/4 in z on each corner
    [[0.0, 0.0, -1.0], [0.0, 0.0, -1.0], [0.0, 0.0, -1.0], [0.0, 0.0, -1.0]]
    """
    from icrit.model.loads import Pressure, TimeFunction, Traction

    dim = dimension(analysis)
    n = mesh.n_nodes
    histories: list[TimeFunction] = []
    # (node, component, term, coefficient) of every edge (face) node's contribution
    entries: list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = []

    def add_boundary_load(group, vectors):
        elements, weight, normal = _boundary_weights(mesh, group, analysis, thickness)
        for history, direction in vectors:
            term = len(histories)
            histories.append(history)
            per_element = direction(normal)       # (k, dim) traction per unit load value
            for end in range(elements.shape[1]):
                for comp in range(dim):
                    entries.append((elements[:, end], np.full(len(elements), comp), np.full(len(elements), term),
                                    weight[:, end] * per_element[:, comp]))

    def unit(comp):
        return lambda nrm: np.column_stack([np.full(len(nrm), float(comp == c)) for c in range(dim)])

    for load in loads:
        if isinstance(load, Pressure):
            add_boundary_load(load.group, [(load.history, lambda nrm: -nrm)])
        elif isinstance(load, Traction):
            if load.tz is not None and dim != 3:
                raise InputError("load.tz", load.tz, "None in 2D runs (a traction in the plane has tx and ty)")
            add_boundary_load(load.group, [(h, unit(c)) for c, h in enumerate((load.tx, load.ty, load.tz))
                                           if h is not None])
    if not entries:
        return LoadPattern(tuple(histories), np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64),
                           np.zeros(0, dtype=np.int32), np.zeros(0), dim)
    node = np.concatenate([e[0] for e in entries])
    comp = np.concatenate([e[1] for e in entries])
    term = np.concatenate([e[2] for e in entries])
    coef = np.concatenate([e[3] for e in entries])
    key = (term * n + node) * dim + comp
    unique, inverse = np.unique(key, return_inverse=True)
    return LoadPattern(tuple(histories), (unique // dim) % n, unique % dim, (unique // (dim * n)).astype(np.int32),
                       np.bincount(inverse.ravel(), weights=coef, minlength=len(unique)), dim)


def axis_nodes(mesh, analysis: str) -> np.ndarray:
    """Boolean mask of the nodes on the axis r = 0 (within 1e-12 of the model size) in
    axisymmetric runs, where u_r is held; all False in plane runs."""
    if analysis != "axisymmetric" or mesh.n_nodes == 0:
        return np.zeros(mesh.n_nodes, dtype=bool)
    scale = max(1.0, float(np.abs(mesh.points).max()))
    return mesh.points[:, 0] <= 1e-12 * scale


def compact_sites(tie: np.ndarray) -> np.ndarray:
    """Consecutive site numbers 0..n_sites-1 from a node → representative map, in representative order.

    Examples
    --------
    >>> compact_sites(np.array([0, 1, 0, 5, 1, 5])).tolist()
    [0, 1, 0, 2, 1, 2]
    """
    tie = np.asarray(tie, dtype=np.int64)
    if tie.size == 0:
        return tie.copy()
    used = np.zeros(int(tie.max()) + 1, dtype=bool)
    used[tie] = True
    return (np.cumsum(used) - 1)[tie]


def assemble_stiffness(problem, site: np.ndarray | None = None):
    """Global stiffness matrix over site degrees of freedom (scipy CSR, 2 n_sites square).

    Each element matrix is made exactly symmetric. ``site`` is the compact node → site
    map (default: :func:`compact_sites` of ``problem.tie``); dof ``2 s + c`` is component
    ``c`` of site ``s``. Plane and axisymmetric problems (solid ones:
    :func:`icrit.discrete.fem3d.stiffness_matrix3d`).
    """
    import scipy.sparse as sp

    _plane_only(problem.analysis, "assemble_stiffness")

    mesh = problem.mesh
    site = compact_sites(problem.tie) if site is None else np.asarray(site, dtype=np.int64)
    n_dof = 2 * (int(site.max()) + 1 if site.size else 0)
    nen = mesh.nodes_per_cell
    dofs_of_cell = cell_dofs(site[mesh.cells])
    D_of = np.stack([elasticity_matrix(m.E, m.nu, problem.analysis) for m in problem.materials])
    rows, cols, vals = [], [], []
    for lo in range(0, mesh.n_cells, CELL_BATCH):
        part = slice(lo, lo + CELL_BATCH)
        ke = element_stiffness(mesh.points[mesh.cells[part]], D_of[problem.material_of_cell[part]],
                               mesh.cell_type, problem.analysis, problem.thickness)
        ke = 0.5 * (ke + ke.transpose(0, 2, 1))
        d = dofs_of_cell[part]
        rows.append(np.repeat(d, 2 * nen, axis=1).ravel())
        cols.append(np.tile(d, (1, 2 * nen)).ravel())
        vals.append(ke.ravel())
    if not rows:
        return sp.csr_matrix((n_dof, n_dof))
    return sp.coo_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                         shape=(n_dof, n_dof)).tocsr()


def _integral_to(history, t: float) -> float:
    """∫_0^t history dt' (adaptive quadrature; exact for the piecewise-linear histories)."""
    import scipy.integrate

    if t <= 0:
        return 0.0
    value, _ = scipy.integrate.quad(lambda s: float(np.asarray(history(np.array([s]))).reshape(-1)[0]),
                                    0.0, float(t), limit=200)
    return float(value)


def static_solution(problem, t: float = 0.0) -> np.ndarray:
    """Static equilibrium K u = f(t) of a :class:`~icrit.model.problem.Problem`, per node.

    The loads (pressures, tractions) are taken at time ``t``; kinematic constraints hold:
    symmetry planes and the axis r = 0 at zero, a prescribed displacement at its value
    at ``t``, a prescribed velocity at its displacement ``∫_0^t v dt'``. Ties
    (``problem.tie``) make coincident nodes one site. Initial conditions are ignored.
    The result, used as an :class:`~icrit.model.loads.InitialDisplacement` with the same
    (constant) loads, is a body at rest in equilibrium: a static preload.

    Parameters
    ----------
    problem : icrit.model.problem.Problem
        A plane or axisymmetric problem.
    t : float
        Time at which loads and prescribed motions are evaluated, in s.

    Returns
    -------
    numpy.ndarray
        Nodal displacement (n_nodes, 2) in m; tied nodes carry their site's value.

    Raises
    ------
    InputError
        If the constraints leave a rigid-body motion of some connected part free
        (the static problem then has no unique solution).

    Examples
    --------
    >>> from icrit.model.mesh import rectangle
    >>> from icrit.model.materials import Material
    >>> from icrit.model.problem import Problem
    >>> from icrit.model.loads import Constant, Symmetry, Traction
    >>> m = Material("m", rho=1.0, E=1.0e9, nu=0.0, sigma_c=1.0e6, K_IC=1.0e6, tau=1.0e-6)
    >>> bar = rectangle(2.0, 1.0, 4, 2)
    >>> loads = (Traction("right", tx=Constant(1.0e6)), Symmetry("left", 0), Symmetry("bottom", 1))
    >>> u = static_solution(Problem(bar, (m,), "plane_stress", loads))
    >>> float(np.round(u[:, 0].max(), 12))       # σ L / E = 1e6 × 2 / 1e9
    0.002
    """
    import scipy.sparse.linalg as spla

    from icrit.model.loads import PrescribedDisplacement, PrescribedVelocity, Symmetry

    mesh = problem.mesh
    site = compact_sites(problem.tie)
    n_sites = int(site.max()) + 1 if site.size else 0
    n_dof = 2 * n_sites
    K = assemble_stiffness(problem, site)
    f = np.zeros(n_dof)
    node_force = load_pattern(mesh, problem.loads, problem.analysis, problem.thickness).forces(t, mesh.n_nodes)
    np.add.at(f, (2 * site[:, None] + np.arange(2)).ravel(), node_force.ravel())
    held = np.zeros(n_dof, dtype=bool)
    value = np.zeros(n_dof)
    axis = axis_nodes(mesh, problem.analysis)
    held[2 * site[axis]] = True
    for load in problem.loads:
        if isinstance(load, (Symmetry, PrescribedDisplacement, PrescribedVelocity)):
            if load.component not in (0, 1):
                raise InputError("load.component", load.component, "0 (x or r) or 1 (y or z)")
            dofs = 2 * site[mesh.nodes_of(load.group)] + load.component
            held[dofs] = True
            if isinstance(load, PrescribedDisplacement):
                value[dofs] = float(np.asarray(load.history(np.array([float(t)]))).reshape(-1)[0])
            elif isinstance(load, PrescribedVelocity):
                value[dofs] = _integral_to(load.history, t)
            else:
                value[dofs] = 0.0
    _check_rigid_modes(problem, site, held)
    free = ~held
    u = value.copy()
    if free.any():
        K_free = K[free][:, free].tocsc()
        rhs = f[free] - K[free][:, held] @ value[held]
        u[free] = spla.spsolve(K_free, rhs)
    return u.reshape(-1, 2)[site]


def _check_rigid_modes(problem, site: np.ndarray, held: np.ndarray) -> None:
    """Refuse a static problem in which a connected part keeps a free rigid-body motion."""
    import scipy.sparse as sp
    from scipy.sparse.csgraph import connected_components

    mesh = problem.mesh
    n_sites = len(held) // 2
    cell_sites = site[mesh.cells]
    # Sites of one cell are connected: a chain through each cell's nodes suffices.
    a = cell_sites[:, :-1].ravel()
    b = cell_sites[:, 1:].ravel()
    graph = sp.coo_matrix((np.ones(len(a)), (a, b)), shape=(n_sites, n_sites))
    _, label = connected_components(graph, directed=False)
    used = np.zeros(n_sites, dtype=bool)
    used[cell_sites.ravel()] = True
    position = np.zeros((n_sites, 2))
    position[site] = mesh.points
    size = float(np.ptp(mesh.points, axis=0).max()) if mesh.n_nodes else 1.0
    for part in np.unique(label[used]):
        sites = np.flatnonzero((label == part) & used)
        xy = (position[sites] - position[sites].mean(axis=0)) / max(size, 1e-300)
        modes = [np.column_stack([np.zeros(len(sites)), np.ones(len(sites))])]          # z (or y) translation
        if problem.analysis != "axisymmetric":
            modes.append(np.column_stack([np.ones(len(sites)), np.zeros(len(sites))]))
            modes.append(np.column_stack([-xy[:, 1], xy[:, 0]]))                       # rotation
        dofs = (2 * sites[:, None] + np.arange(2)).ravel()
        constrained = held[dofs]
        R = np.column_stack([m.ravel()[constrained] for m in modes]) if constrained.any() else np.zeros((0, len(modes)))
        rank = np.linalg.matrix_rank(R, tol=1e-9) if R.size else 0
        if rank < len(modes):
            raise InputError("problem.loads", f"a rigid-body motion of the part around node "
                             f"{int(np.flatnonzero(np.isin(site, sites))[0])} is free",
                             "kinematic constraints (Symmetry, PrescribedDisplacement, PrescribedVelocity) "
                             "that hold every rigid-body motion of every connected part for a static solution")
