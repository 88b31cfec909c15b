"""3D meshes: nodes, cells, named boundary-face groups, cell groups and node groups.

A :class:`VolumeMesh` is plain data, the 3D counterpart of :class:`icrit.model.mesh.Mesh`.
Cells are trilinear hexahedra (``"hex"``, 8 nodes) or linear tetrahedra (``"tet"``, 4 nodes),
numbered as VTK and gmsh number them:

* hex: the bottom face 0-1-2-3, counter-clockwise seen from the top, then the top face
  4-5-6-7, node ``4 + i`` above node ``i``. In the reference cube [-1, 1]³ node i sits at
  :data:`HEX_CORNERS` ``[i]``.
* tet: nodes 0-1-2 counter-clockwise seen from node 3, i.e. (x1 - x0) × (x2 - x0) points
  towards x3: the signed volume is positive.

Boundary faces are node triples (tet) or quadruples (hex) ordered so that the right-hand rule
gives the outward normal; each cell's own faces in that order are :data:`HEX_FACES` and
:data:`TET_FACES`.

Examples
--------
>>> from icrit.model.volume_mesh import box
>>> m = box(2.0, 1.0, 1.0, 4, 2, 2)
>>> m.n_cells, m.n_nodes, sorted(m.face_groups)
(16, 45, ['xmax', 'xmin', 'ymax', 'ymin', 'zmax', 'zmin'])
>>> t = box(2.0, 1.0, 1.0, 4, 2, 2, cell_type="tet")
>>> t.n_cells, round(float(t.cell_volumes().sum()), 12)
(96, 2.0)
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from icrit.budget import check_cells
from icrit.errors import InputError, UnknownNameError
from icrit.model.mesh import MESH_KEYS, CellMesh

#: Number of nodes of each supported cell type.
NODES_PER_CELL_3D = {"hex": 8, "tet": 4}

#: Nodes per boundary face of each cell type.
NODES_PER_FACE = {"hex": 4, "tet": 3}

#: Reference coordinates (ξ, η, ζ) of the 8 nodes of a hexahedron in [-1, 1]³ (VTK order).
HEX_CORNERS = np.array([[-1, -1, -1], [1, -1, -1], [1, 1, -1], [-1, 1, -1],
                        [-1, -1, 1], [1, -1, 1], [1, 1, 1], [-1, 1, 1]], dtype=np.float64)

#: The six faces of a hexahedron, local nodes ordered for an outward normal (right-hand rule):
#: ζ = -1, ζ = +1, η = -1, ξ = +1, η = +1, ξ = -1.
HEX_FACES = np.array([[0, 3, 2, 1], [4, 5, 6, 7], [0, 1, 5, 4],
                      [1, 2, 6, 5], [2, 3, 7, 6], [3, 0, 4, 7]], dtype=np.int64)

#: The four faces of a tetrahedron, local nodes ordered for an outward normal.
TET_FACES = np.array([[0, 2, 1], [0, 1, 3], [1, 2, 3], [0, 3, 2]], dtype=np.int64)

#: The 12 edges of a hexahedron (node pairs whose reference corners differ in one coordinate).
HEX_EDGES = np.array([(i, j) for i in range(8) for j in range(i + 1, 8)
                      if np.count_nonzero(HEX_CORNERS[i] != HEX_CORNERS[j]) == 1], dtype=np.int64)

#: The 6 edges of a tetrahedron.
TET_EDGES = np.array([(0, 1), (1, 2), (0, 2), (0, 3), (1, 3), (2, 3)], dtype=np.int64)

#: The six tetrahedra of a hexahedron (local hex nodes), all around the diagonal 0-6: one for
#: each order in which a path from corner 0 to corner 6 walks the three axes. Every hex of a
#: grid split this way cuts each shared face along the same diagonal (the one through the
#: face's corner nearest corner 0), so neighbouring tetrahedra meet face to face. Listed with
#: positive orientation.
HEX_TO_TETS = np.array([[0, 1, 2, 6], [0, 5, 1, 6], [0, 2, 3, 6],
                        [0, 3, 7, 6], [0, 4, 5, 6], [0, 7, 4, 6]], dtype=np.int64)


def _triple(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """The triple products a · (b × c) over the last axis (written out: einsum and cross are
    several times slower on millions of short vectors)."""
    return (a[..., 0] * (b[..., 1] * c[..., 2] - b[..., 2] * c[..., 1])
            + a[..., 1] * (b[..., 2] * c[..., 0] - b[..., 0] * c[..., 2])
            + a[..., 2] * (b[..., 0] * c[..., 1] - b[..., 1] * c[..., 0]))


def hex_shape_functions(points) -> tuple[np.ndarray, np.ndarray]:
    """Trilinear shape functions N (nq, 8) of the hex node order and their reference
    derivatives dN (nq, 8, 3) at reference ``points`` (nq, 3) of [-1, 1]³.

    ``N_i = (1 + s_i1 ξ)(1 + s_i2 η)(1 + s_i3 ζ) / 8`` with ``s_i`` = :data:`HEX_CORNERS` ``[i]``.

    Examples
    --------
    >>> N, dN = hex_shape_functions(np.zeros((1, 3)))
    >>> N.tolist()
    [[0.125, 0.125, 0.125, 0.125, 0.125, 0.125, 0.125, 0.125]]
    >>> dN[0, 6].tolist()
    [0.125, 0.125, 0.125]
    """
    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    factors = 1.0 + p[:, None, :] * HEX_CORNERS[None, :, :]      # (nq, 8, 3): 1 + s_ia p_a
    N = factors.prod(axis=2) / 8.0
    dN = np.empty((len(p), 8, 3))
    for a in range(3):
        others = [b for b in range(3) if b != a]
        dN[:, :, a] = HEX_CORNERS[:, a] * factors[:, :, others[0]] * factors[:, :, others[1]] / 8.0
    return N, dN


def hex_jacobian_determinants(xyz: np.ndarray, points) -> np.ndarray:
    """det J of the trilinear map of each hexahedron at reference ``points``, shape (n, nq).

    Examples
    --------
    >>> cube = HEX_CORNERS[None] * 0.5          # the cube [-0.5, 0.5]³: J = I / 2
    >>> hex_jacobian_determinants(cube, HEX_CORNERS).tolist()
    [[0.125, 0.125, 0.125, 0.125, 0.125, 0.125, 0.125, 0.125]]
    """
    _, dN = hex_shape_functions(points)
    # J[e, q, a, b] = d x_b / d ξ_a = Σ_i dN[q, i, a] xyz[e, i, b], as one matrix product.
    J = np.tensordot(np.asarray(xyz, dtype=np.float64), dN, axes=([1], [1])).transpose(0, 2, 3, 1)
    return _triple(J[..., 0, :], J[..., 1, :], J[..., 2, :])


#: For each corner i of a hexahedron, the corners next to it along ξ, η and ζ.
_HEX_NEIGHBOURS = np.array([[int(np.flatnonzero((HEX_CORNERS == HEX_CORNERS[i] * np.where(np.arange(3) == a, -1, 1))
                                                .all(axis=1))[0]) for a in range(3)] for i in range(8)])


def hex_corner_jacobians(xyz: np.ndarray) -> np.ndarray:
    """det J of each hexahedron at its 8 corners, shape (n, 8): ``hex_jacobian_determinants(xyz,
    HEX_CORNERS)`` from the three edges at each corner (at a corner the trilinear map's
    derivative along ξ_a is the edge to the next corner over its reference length, −s_a (x_j − x_i)/2),
    without the shape functions: the check of every cell of a large mesh.

    Examples
    --------
    >>> box_cell = HEX_CORNERS[None] * np.array([1.0, 2.0, 3.0])
    >>> bool(np.allclose(hex_corner_jacobians(box_cell), hex_jacobian_determinants(box_cell, HEX_CORNERS)))
    True
    """
    x = np.asarray(xyz, dtype=np.float64)
    out = np.empty(x.shape[:2])
    for i in range(8):
        edges = [x[:, _HEX_NEIGHBOURS[i, a]] - x[:, i] for a in range(3)]
        out[:, i] = -np.prod(HEX_CORNERS[i]) / 8.0 * _triple(*edges)
    return out


def hex_volumes(xyz: np.ndarray) -> np.ndarray:
    """Volumes of trilinear hexahedra, shape (n,): ∫ det J over the reference cube.

    det J is of degree at most 2 in each reference coordinate (each row of J is constant
    along its own coordinate and bilinear in the other two), so the 2×2×2 Gauss rule
    (points ±1/√3, weights 1) integrates it exactly, warped faces included.

    Examples
    --------
    >>> box_cell = HEX_CORNERS[None] * np.array([1.0, 2.0, 3.0])     # 2 × 4 × 6
    >>> hex_volumes(box_cell).round(12).tolist()
    [48.0]
    """
    return hex_jacobian_determinants(xyz, HEX_CORNERS / np.sqrt(3.0)).sum(axis=1)


def tet_volumes(xyz: np.ndarray) -> np.ndarray:
    """Signed volumes of tetrahedra, shape (n,): (x1 - x0) · ((x2 - x0) × (x3 - x0)) / 6."""
    x = np.asarray(xyz, dtype=np.float64)
    return _triple(x[:, 1] - x[:, 0], x[:, 2] - x[:, 0], x[:, 3] - x[:, 0]) / 6.0


def _integer_array(value, name: str) -> np.ndarray:
    """``value`` as an int64 array; non-integral numbers are refused, naming ``name``."""
    arr = np.asarray(value)
    if arr.dtype.kind in "iu":
        return np.ascontiguousarray(arr, dtype=np.int64)
    if arr.size == 0:
        return np.zeros(arr.shape, dtype=np.int64)
    if arr.dtype.kind != "f" or not np.all(np.isfinite(arr)) or np.any(arr != np.round(arr)):
        raise InputError(name, f"an array of {arr.dtype}", "integer node or cell indices")
    return np.ascontiguousarray(arr, dtype=np.int64)


def _check_range(indices: np.ndarray, n: int, name: str, what: str) -> None:
    if indices.size and (indices.min() < 0 or indices.max() >= n):
        raise InputError(name, f"{what} index out of range", f"indices in [0, {n})")


def _oriented_keys(faces: np.ndarray) -> np.ndarray:
    """Each face rotated cyclically to start at its smallest node: equal rows are the same face
    with the same orientation (a reversed face starts at the same node but runs the other way)."""
    start = np.argmin(faces, axis=1)
    k = faces.shape[1]
    order = (start[:, None] + np.arange(k)) % k
    return np.take_along_axis(faces, order, axis=1)


@dataclass(frozen=True, eq=False)
class VolumeMesh(CellMesh):
    """A 3D finite-element mesh of hexahedra or tetrahedra (coordinates x, y, z)."""

    #: Node coordinates, float64 array of shape (n_nodes, 3).
    points: np.ndarray
    #: Cell connectivity, int array of shape (n_cells, 8) for hexahedra or (n_cells, 4) for
    #: tetrahedra, in the node order of the module's description (positive volume).
    cells: np.ndarray
    #: ``"hex"`` or ``"tet"``.
    cell_type: str = "hex"
    #: Named groups of boundary faces, each an int array of shape (k, 4) (hex) or (k, 3) (tet)
    #: of nodes ordered so that the right-hand rule gives the outward normal. Every face must
    #: be a face of a cell of the mesh, with that cell's outward orientation.
    face_groups: dict = field(default_factory=dict)
    #: Named groups of cells, each an int array of cell indices.
    cell_groups: dict = field(default_factory=dict)
    #: Named groups of nodes, each an int array of node indices (face-group nodes are
    #: available through :meth:`nodes_of` without being listed here).
    node_groups: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.cell_type not in NODES_PER_CELL_3D:
            raise InputError("mesh.cell_type", self.cell_type, "'hex' or 'tet'")
        pts = np.ascontiguousarray(self.points, dtype=np.float64)
        if pts.ndim != 2 or pts.shape[1] != 3:
            raise InputError("mesh.points", pts.shape, "an array of shape (n_nodes, 3)")
        if not np.all(np.isfinite(pts)):
            bad = int(np.flatnonzero(~np.isfinite(pts).all(axis=1))[0])
            raise InputError("mesh.points", f"node {bad} at {pts[bad].tolist()}", "finite coordinates")
        cells = _integer_array(self.cells, "mesh.cells")
        nen = NODES_PER_CELL_3D[self.cell_type]
        if cells.ndim != 2 or cells.shape[1] != nen:
            raise InputError("mesh.cells", cells.shape, f"an array of shape (n_cells, {nen}) for {self.cell_type}")
        _check_range(cells, len(pts), "mesh.cells", "node")
        object.__setattr__(self, "points", pts)
        object.__setattr__(self, "cells", cells)
        groups: dict[str, dict[str, np.ndarray]] = {}
        for name, size, what in (("face_groups", len(pts), "node"), ("cell_groups", len(cells), "cell"),
                                 ("node_groups", len(pts), "node")):
            groups[name] = {}
            for key, value in dict(getattr(self, name)).items():
                arr = _integer_array(value, f"mesh.{name}[{key!r}]")
                if name == "face_groups" and arr.size == 0:
                    arr = arr.reshape(0, NODES_PER_FACE[self.cell_type])        # an empty group
                _check_range(arr, size, f"mesh.{name}[{key!r}]", what)
                groups[name][key] = arr
            object.__setattr__(self, name, groups[name])
        self._check_cells()
        self._check_faces()

    def _check_cells(self) -> None:
        """Refuse inverted or flat cells (hex: det J > 0 at every corner; tet: volume > 0)."""
        if not self.n_cells:
            return
        xyz = self.points[self.cells]
        if self.cell_type == "hex":
            # det J > 0 at the 8 corners is the usual test that a hexahedron is not inverted
            # (a positive volume alone lets a cell fold over at a corner).
            measure = hex_corner_jacobians(xyz).min(axis=1)
            what = "a non-positive Jacobian at a corner (inverted or flat)"
        else:
            measure = tet_volumes(xyz)
            what = "a non-positive volume (inverted or flat)"
        # Relative to the cell's extent cubed, so that a flat cell of round-off volume is refused
        # too: 1e-12 is far below the shape ratio of any usable cell (1/8 for a cube's corner).
        scale = np.maximum(np.ptp(xyz, axis=1).max(axis=1) ** 3, np.finfo(float).tiny)
        bad = np.flatnonzero(~(measure / scale > 1e-12))
        if bad.size:
            raise InputError("mesh.cells", f"cell {int(bad[0])} has {what}",
                             f"{self.cell_type} cells in the VTK node order, with positive volume")

    def _check_faces(self) -> None:
        """Each face of a face group must be a face of a cell, with that cell's outward order."""
        k = NODES_PER_FACE[self.cell_type]
        for key, faces in self.face_groups.items():
            if faces.ndim != 2 or faces.shape[1] != k:
                raise InputError(f"mesh.face_groups[{key!r}]", faces.shape,
                                 f"an array of shape (n_faces, {k}) for {self.cell_type} faces")
        given = [(key, faces) for key, faces in self.face_groups.items() if len(faces)]
        if not given:
            return
        local = HEX_FACES if self.cell_type == "hex" else TET_FACES
        own = self.cells[:, local].reshape(-1, k)
        # Only the cells' faces whose nodes all belong to some group can match (keeps the sort small).
        grouped = np.zeros(self.n_nodes, dtype=bool)
        for _, faces in given:
            grouped[faces.ravel()] = True
        own = _oriented_keys(own[grouped[own].all(axis=1)])
        asked = np.concatenate([_oriented_keys(faces) for _, faces in given])
        _, inverse = np.unique(np.concatenate([own, asked]), axis=0, return_inverse=True)
        inverse = inverse.reshape(-1)
        known = np.zeros(int(inverse.max()) + 1, dtype=bool)
        known[inverse[:len(own)]] = True
        missing = ~known[inverse[len(own):]]
        if missing.any():
            first = int(np.flatnonzero(missing)[0])
            for key, faces in given:
                if first < len(faces):
                    raise InputError(f"mesh.face_groups[{key!r}]",
                                     f"face {first} {faces[first].tolist()} is no cell's face in its outward order",
                                     "faces of the mesh's cells, nodes ordered so that the right-hand rule "
                                     "gives the outward normal")
                first -= len(faces)

    # ----------------------------------------------------------------- basics
    @property
    def boundary_groups(self) -> dict:
        return self.face_groups

    def cell_measures(self) -> np.ndarray:
        return self.cell_volumes()

    def regrouped(self, cell_groups: dict, boundary_groups: dict, node_groups: dict) -> VolumeMesh:
        return VolumeMesh(self.points, self.cells, self.cell_type, face_groups=boundary_groups,
                          cell_groups=cell_groups, node_groups=node_groups)

    def cell_volumes(self) -> np.ndarray:
        """Cell volumes, shape (n_cells,) (exact for trilinear hexahedra, see :func:`hex_volumes`)."""
        xyz = self.points[self.cells]
        return hex_volumes(xyz) if self.cell_type == "hex" else tet_volumes(xyz)

    def cell_sizes(self) -> np.ndarray:
        """Characteristic cell size: the shortest edge of each cell, shape (n_cells,)."""
        edges = HEX_EDGES if self.cell_type == "hex" else TET_EDGES
        xyz = self.points[self.cells]
        vectors = xyz[:, edges[:, 1]] - xyz[:, edges[:, 0]]
        return np.sqrt((vectors**2).sum(axis=2)).min(axis=1)

    def faces_of(self, group: str) -> np.ndarray:
        """Faces (k, 4) or (k, 3) of a face group; unknown names list the valid ones."""
        if group not in self.face_groups:
            raise UnknownNameError("face group", group, self.face_groups)
        return self.face_groups[group]


def _positive(value, name: str) -> float:
    try:
        number = float(value)
    except (TypeError, ValueError):
        raise InputError(name, value, "a finite number > 0") from None
    if not (math.isfinite(number) and number > 0):
        raise InputError(name, value, "a finite number > 0")
    return number


def _count(value, name: str) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
        raise InputError(name, value, "an integer >= 1")
    return int(value)


def box(lx: float, ly: float, lz: float, nx: int, ny: int, nz: int, *, origin=(0.0, 0.0, 0.0),
        cell_type: str = "hex") -> VolumeMesh:
    """A structured mesh of the box [x0, x0+lx] × [y0, y0+ly] × [z0, z0+lz].

    Parameters
    ----------
    lx, ly, lz : float
        Size of the box.
    nx, ny, nz : int
        Number of hexahedra along x, y and z.
    origin : (float, float, float)
        The corner (x0, y0, z0).
    cell_type : {"hex", "tet"}
        Hexahedra, or each hexahedron cut into the six tetrahedra of :data:`HEX_TO_TETS`
        (conforming: neighbouring tetrahedra share whole faces).

    Returns
    -------
    VolumeMesh
        With face groups ``xmin``, ``xmax``, ``ymin``, ``ymax``, ``zmin``, ``zmax`` (outward
        normals) and the cell group ``all``.

    Examples
    --------
    >>> m = box(1.0, 1.0, 1.0, 1, 1, 1, origin=(0.0, 0.0, 2.0))
    >>> m.points[m.cells[0]][[0, 6]].tolist()       # the lowest and the highest corner
    [[0.0, 0.0, 2.0], [1.0, 1.0, 3.0]]
    >>> m.faces_of("zmin").tolist(), m.faces_of("zmax").tolist()
    ([[0, 2, 6, 4]], [[1, 5, 7, 3]])
    """
    sizes = [_positive(v, f"box.{k}") for k, v in (("lx", lx), ("ly", ly), ("lz", lz))]
    counts = [_count(v, f"box.{k}") for k, v in (("nx", nx), ("ny", ny), ("nz", nz))]
    if cell_type not in NODES_PER_CELL_3D:
        raise InputError("mesh.cell_type", cell_type, "'hex' or 'tet'")
    try:
        corner = np.asarray(origin, dtype=np.float64).reshape(3)
    except (TypeError, ValueError):
        raise InputError("box.origin", origin, "three finite coordinates") from None
    if not np.all(np.isfinite(corner)):
        raise InputError("box.origin", origin, "three finite coordinates")
    nx, ny, nz = counts
    # Before anything is allocated: a mesh that cannot fit in memory is refused with the estimate.
    check_cells(float(nx) * ny * nz * (6 if cell_type == "tet" else 1), MESH_KEYS)
    return grid_box([corner[a] + np.linspace(0.0, sizes[a], counts[a] + 1) for a in range(3)], cell_type)


def grid_box(axes, cell_type: str = "hex") -> VolumeMesh:
    """The structured mesh of the grid lines ``axes`` = (xs, ys, zs), each increasing: the box
    of :func:`box` with any spacing (e.g. graded, :func:`icrit.model.meshing.graded_coords`).

    Examples
    --------
    >>> m = grid_box([[0.0, 1.0, 3.0], [0.0, 1.0], [0.0, 0.5]])
    >>> m.n_cells, m.cell_volumes().round(12).tolist()
    (2, [0.5, 1.0])
    """
    axes = [np.asarray(a, dtype=np.float64).ravel() for a in axes]
    if len(axes) != 3 or any(len(a) < 2 or not np.all(np.isfinite(a)) or np.any(np.diff(a) <= 0) for a in axes):
        raise InputError("grid_box.axes", [len(a) for a in axes], "three increasing arrays of finite grid lines, "
                         "at least two each")
    if cell_type not in NODES_PER_CELL_3D:
        raise InputError("mesh.cell_type", cell_type, "'hex' or 'tet'")
    counts = [len(a) - 1 for a in axes]
    nx, ny, nz = counts
    check_cells(float(nx) * ny * nz * (6 if cell_type == "tet" else 1), MESH_KEYS)
    grid = np.meshgrid(*axes, indexing="ij")
    points = np.column_stack([g.ravel() for g in grid])
    index = np.stack(np.meshgrid(*(np.arange(n + 1) for n in counts), indexing="ij"), axis=-1).reshape(-1, 3)

    def nid(i, j, k):
        return (i * (ny + 1) + j) * (nz + 1) + k

    ci, cj, ck = (g.ravel() for g in np.meshgrid(np.arange(nx), np.arange(ny), np.arange(nz), indexing="ij"))
    # Node i of a hex sits at the grid offset (1 + HEX_CORNERS[i]) / 2 from the cell's lowest corner.
    offset = ((HEX_CORNERS + 1) // 2).astype(np.int64)
    hexes = nid(ci[:, None] + offset[:, 0], cj[:, None] + offset[:, 1], ck[:, None] + offset[:, 2])
    if cell_type == "hex":
        cells, local = hexes, HEX_FACES
    else:
        cells, local = hexes[:, HEX_TO_TETS].reshape(-1, 4), TET_FACES
    # A cell's face lies on a side of the box when all its nodes have the side's grid index;
    # each such face belongs to one cell only, and the cells' own face order is outward.
    k = local.shape[1]
    all_faces = cells[:, local].reshape(-1, k)
    face_index = index[all_faces]                                # (n_faces, k, 3)
    face_groups = {}
    for axis, name in enumerate("xyz"):
        for side, last in (("min", 0), ("max", counts[axis])):
            on = np.all(face_index[:, :, axis] == last, axis=1)
            face_groups[f"{name}{side}"] = all_faces[on]
    return VolumeMesh(points, cells, cell_type, face_groups=face_groups,
                      cell_groups={"all": np.arange(len(cells))})
