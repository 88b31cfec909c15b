"""2D meshes: nodes, cells, named boundary-edge groups and cell groups.

A :class:`Mesh` is plain data. Cells are either bilinear quadrilaterals
(``"quad"``, 4 nodes, counter-clockwise) or linear triangles (``"tri"``, 3
nodes, counter-clockwise). Whether two cells *share* a node or merely have
*coincident* nodes tied together is not the mesh's business: ties live in
:class:`icrit.discrete.couples.CoupleSets`, so a split-node mesh is an ordinary
:class:`Mesh` whose cells have nodes of their own.

Examples
--------
>>> from icrit.model.mesh import rectangle
>>> m = rectangle(2.0, 1.0, nx=4, ny=2)
>>> m.n_cells, m.n_nodes, sorted(m.edge_groups)
(8, 15, ['bottom', 'left', 'right', 'top'])
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from icrit.budget import check_cells
from icrit.errors import InputError

#: Number of nodes of each supported cell type.
NODES_PER_CELL = {"quad": 4, "tri": 3}


#: What a message about a mesh's size tells the user to change.
MESH_KEYS = "the case's mesh.* keys"


class CellMesh:
    """What every mesh offers on top of its arrays: the 2D :class:`Mesh` and the solid
    :class:`~icrit.model.volume_mesh.VolumeMesh` (each a frozen dataclass holding the arrays)."""

    points: np.ndarray
    cells: np.ndarray
    cell_type: str
    node_groups: dict
    cell_groups: dict

    @property
    def boundary_groups(self) -> dict:
        """Named groups of boundary edges (2D) or faces (3D), as node tuples."""
        raise NotImplementedError

    def regrouped(self, cell_groups: dict, boundary_groups: dict, node_groups: dict):
        """The same mesh with these groups (boundary groups: edges in 2D, faces in 3D)."""
        raise NotImplementedError

    def cell_measures(self) -> np.ndarray:
        """Cell areas (2D) or volumes (3D), shape (n_cells,)."""
        raise NotImplementedError

    @property
    def n_nodes(self) -> int:
        return len(self.points)

    @property
    def n_cells(self) -> int:
        return len(self.cells)

    @property
    def nodes_per_cell(self) -> int:
        return self.cells.shape[1]

    def centroids(self) -> np.ndarray:
        """Cell centroids (mean of the vertices), shape (n_cells, dim)."""
        return self.points[self.cells].mean(axis=1)

    def nodes_of(self, group: str) -> np.ndarray:
        """Sorted node indices of a node group, a boundary (edge or face) group or a cell group;
        unknown names list the valid ones."""
        if group in self.node_groups:
            return np.unique(self.node_groups[group])
        if group in self.boundary_groups:
            return np.unique(self.boundary_groups[group])
        if group in self.cell_groups:
            return np.unique(self.cells[self.cell_groups[group]])
        from icrit.errors import UnknownNameError
        raise UnknownNameError("mesh group", group,
                               list(self.node_groups) + list(self.boundary_groups) + list(self.cell_groups))


@dataclass(frozen=True, eq=False)
class Mesh(CellMesh):
    """A 2D finite-element mesh (coordinates x, y; in axisymmetric runs x is r and y is z)."""

    #: Node coordinates, float64 array of shape (n_nodes, 2).
    points: np.ndarray
    #: Cell connectivity, int array of shape (n_cells, 4) for quads or (n_cells, 3) for triangles,
    #: nodes counter-clockwise.
    cells: np.ndarray
    #: ``"quad"`` or ``"tri"``.
    cell_type: str
    #: Named groups of boundary edges, each an int array of shape (k, 2) of node pairs,
    #: ordered so that the body lies to the left of each edge (outward normal to the right).
    edge_groups: dict = field(default_factory=dict)
    #: Named groups of cells, each an int array of cell indices.
    cell_groups: dict = field(default_factory=dict)
    #: Named groups of nodes, each an int array of node indices (edge-group nodes are
    #: available through :meth:`nodes_of` without being listed here).
    node_groups: dict = field(default_factory=dict)

    def __post_init__(self):
        if self.cell_type not in NODES_PER_CELL:
            raise InputError("mesh.cell_type", self.cell_type, "'quad' or 'tri'")
        pts = np.ascontiguousarray(self.points, dtype=np.float64)
        cells = np.ascontiguousarray(self.cells, dtype=np.int64)
        if pts.ndim != 2 or pts.shape[1] != 2:
            raise InputError("mesh.points", pts.shape, "an array of shape (n_nodes, 2)")
        nen = NODES_PER_CELL[self.cell_type]
        if cells.ndim != 2 or cells.shape[1] != nen:
            raise InputError("mesh.cells", cells.shape, f"an array of shape (n_cells, {nen})")
        if cells.size and (cells.min() < 0 or cells.max() >= len(pts)):
            raise InputError("mesh.cells", "node index out of range", f"indices in [0, {len(pts)})")
        object.__setattr__(self, "points", pts)
        object.__setattr__(self, "cells", cells)
        for name in ("edge_groups", "cell_groups", "node_groups"):
            groups = {k: np.asarray(v, dtype=np.int64) for k, v in dict(getattr(self, name)).items()}
            object.__setattr__(self, name, groups)
        if cells.size and np.any(self.cell_areas() <= 0):
            bad = int(np.flatnonzero(self.cell_areas() <= 0)[0])
            raise InputError("mesh.cells", f"cell {bad} has non-positive area",
                             "counter-clockwise cells with positive area")

    # ----------------------------------------------------------------- basics
    @property
    def boundary_groups(self) -> dict:
        return self.edge_groups

    def cell_measures(self) -> np.ndarray:
        return self.cell_areas()

    def regrouped(self, cell_groups: dict, boundary_groups: dict, node_groups: dict) -> Mesh:
        return Mesh(self.points, self.cells, self.cell_type, edge_groups=boundary_groups, cell_groups=cell_groups,
                    node_groups=node_groups)

    def cell_areas(self) -> np.ndarray:
        """Signed cell areas (shoelace formula), shape (n_cells,)."""
        xy = self.points[self.cells]
        x, y = xy[..., 0], xy[..., 1]
        return 0.5 * np.sum(x * np.roll(y, -1, axis=1) - np.roll(x, -1, axis=1) * y, axis=1)

    def cell_sizes(self) -> np.ndarray:
        """Characteristic cell size: the shortest edge of each cell, shape (n_cells,)."""
        xy = self.points[self.cells]
        edges = np.roll(xy, -1, axis=1) - xy
        return np.sqrt((edges**2).sum(axis=2)).min(axis=1)

    def edges_of(self, group: str) -> np.ndarray:
        """Edges (k, 2) of an edge group; unknown names list the valid ones."""
        if group not in self.edge_groups:
            from icrit.errors import UnknownNameError
            raise UnknownNameError("edge group", group, self.edge_groups)
        return self.edge_groups[group]


def rectangle(width: float, height: float, nx: int, ny: int, *, x0: float = 0.0, y0: float = 0.0,
              cell_type: str = "quad", x_coords=None, y_coords=None) -> Mesh:
    """A structured mesh of the rectangle [x0, x0+width] × [y0, y0+height].

    Parameters
    ----------
    width, height : float
        Size of the rectangle.
    nx, ny : int
        Number of cells along x and y.
    cell_type : {"quad", "tri"}
        Quads, or each quad cut into two triangles along its rising diagonal.
    x_coords, y_coords : array_like, optional
        Explicit, increasing grid lines (overrides width/nx or height/ny), for graded meshes.

    Returns
    -------
    Mesh
        With edge groups ``left``, ``right``, ``bottom``, ``top`` (body to the left of each edge)
        and the cell group ``all``.
    """
    # Before anything is allocated: a mesh that cannot fit in memory is refused with the estimate.
    n_x = len(x_coords) - 1 if x_coords is not None else nx
    n_y = len(y_coords) - 1 if y_coords is not None else ny
    check_cells(float(n_x) * float(n_y) * (2 if cell_type == "tri" else 1), MESH_KEYS)
    xs = np.asarray(x_coords, float) if x_coords is not None else x0 + np.linspace(0.0, width, nx + 1)
    ys = np.asarray(y_coords, float) if y_coords is not None else y0 + np.linspace(0.0, height, ny + 1)
    if np.any(np.diff(xs) <= 0) or np.any(np.diff(ys) <= 0):
        raise InputError("mesh grid lines", "not increasing", "strictly increasing coordinates")
    nx, ny = len(xs) - 1, len(ys) - 1
    if nx < 1 or ny < 1:
        raise InputError("mesh.nx/ny", (nx, ny), "at least one cell in each direction")
    X, Y = np.meshgrid(xs, ys, indexing="ij")
    points = np.column_stack([X.ravel(), Y.ravel()])

    def nid(i, j):
        return i * (ny + 1) + j

    grid_i, grid_j = np.meshgrid(np.arange(nx), np.arange(ny), indexing="ij")
    ci, cj = grid_i.ravel(), grid_j.ravel()  # the lower-left node of each cell, cell by cell
    quads = np.column_stack([nid(ci, cj), nid(ci + 1, cj), nid(ci + 1, cj + 1), nid(ci, cj + 1)])
    if cell_type == "quad":
        cells = quads
    elif cell_type == "tri":
        cells = np.empty((2 * len(quads), 3), dtype=np.int64)
        cells[0::2] = quads[:, [0, 1, 2]]
        cells[1::2] = quads[:, [0, 2, 3]]
    else:
        raise InputError("mesh.cell_type", cell_type, "'quad' or 'tri'")
    i = np.arange(nx)
    j = np.arange(ny)
    edge_groups = {
        "bottom": np.column_stack([nid(i, 0), nid(i + 1, 0)]),
        "right": np.column_stack([nid(nx, j), nid(nx, j + 1)]),
        "top": np.column_stack([nid(i + 1, ny), nid(i, ny)]),
        "left": np.column_stack([nid(0, j + 1), nid(0, j)]),
    }
    return Mesh(points, cells, cell_type, edge_groups=edge_groups,
                cell_groups={"all": np.arange(len(cells))})


#: Relative deviation of a fracture-region cell's size from d above which a warning is given ...
REGION_CELL_WARN = 0.10
#: ... and the factor (either way) beyond which it is refused.
REGION_CELL_REFUSE = 2.0


def region_cell_sizes(mesh: CellMesh, cells, d: float, field: str | tuple[str, str], *,
                      cells_per_d: int = 1, measure: str = "extents") -> dict:
    """Sizes of the cells of a region that can fracture, against the size criterion (5) needs.

    Criterion (5) stands for criterion (1) only in cells of size d (the process-zone size):
    a cell more than :data:`REGION_CELL_WARN` (10 %) off is warned about, one more than a factor
    :data:`REGION_CELL_REFUSE` (2) off either way is refused.

    A cell's size is its extent along x and along y (the width and the height of its bounding
    box), both checked: the stress averaged over the cell stands for the average over d in either
    direction of opening. For quads of a structured grid these are the cell's sides; for the two
    triangles of a split quad they are the quad's sides too (each triangle spans the square),
    so a grid of size-d squares cut into triangles reads as size d, as the equal leg
    ``sqrt(2 * area)`` would also say; for other triangles the extents are their spans, which
    ``sqrt(2 * area)`` would understate for a sliver.

    Parameters
    ----------
    mesh : Mesh
        The mesh.
    cells : array_like of int
        The cells of the region (at least one).
    d : float
        The process-zone size of the region's material, in m.
    field : str or (str, str)
        The case key named in a refusal and in the warnings; a pair names the key that sets the
        cells' widths (x) and the one that sets their heights (y) apart.
    cells_per_d : int
        The region is meant to hold cells of size d / ``cells_per_d`` (a deliberate refinement):
        the sizes are compared with that.
    measure : {"extents", "area"}
        ``"extents"``: the widths and heights above (structured, axis-aligned grids, where they
        are the cells' sides). ``"area"``: the side of the square of the cell's area, for a
        triangle of twice its area (the square it is half of) — a measure that does not depend
        on how an unstructured cell is turned: the extents of a square of side d turned by 45°
        are 1.41 d; in 3D the edge of the cube of the cell's volume, for a tetrahedron of six
        times its volume. ``field`` must then be one key.

    Returns
    -------
    dict
        ``cell_size_min`` and ``cell_size_max`` (m, over both directions), ``cell_size_deviation``
        (the largest relative deviation from d / ``cells_per_d``) and ``warnings``, a list of texts,
        one per field whose cells are more than 10 % off (empty when none is).

    Raises
    ------
    InputError
        Naming the field when cells are more than a factor 2 off, or when there are none.

    Examples
    --------
    >>> m = rectangle(1.0, 0.5, nx=10, ny=5)
    >>> figures = region_cell_sizes(m, np.arange(m.n_cells), 0.1, "mesh.cell_size")
    >>> round(figures["cell_size_deviation"], 12), figures["warnings"]
    (0.0, [])
    >>> t = rectangle(1.0, 0.5, nx=10, ny=5, cell_type="tri")      # the same squares, cut in two
    >>> round(region_cell_sizes(t, np.arange(t.n_cells), 0.1, "mesh.cell_size")["cell_size_min"], 12)
    0.1
    >>> for text in region_cell_sizes(m, np.arange(m.n_cells), 0.08, ("x.key", "y.key"))["warnings"]:
    ...     print(text)
    x.key: cell widths in the region that can fracture are 0.1 .. 0.1 m, up to 25.0 % away from d = 0.08 m: ...
    y.key: cell heights in the region that can fracture are 0.1 .. 0.1 m, up to 25.0 % away from d = 0.08 m: ...
    >>> region_cell_sizes(m, np.arange(m.n_cells), 0.3, "mesh.cell_size")
    Traceback (most recent call last):
    ...
    icrit.errors.InputError: mesh.cell_size = 'cells of 0.1 .. 0.1 m in the region that can fracture' is not ...
    """
    fields = (field, field) if isinstance(field, str) else tuple(field)
    cells = np.asarray(cells, dtype=np.int64)
    if cells.size == 0:
        raise InputError(fields[0], "no cells", "a region that can fracture of at least one cell")
    xy = mesh.points[mesh.cells[cells]]
    if measure == "area":
        # A triangle is half the square it is cut from; a tetrahedron one sixth of its cube (the
        # box generator's six per cube): the side of that square or the edge of that cube.
        factor = {"tri": 2.0, "tet": 6.0}.get(mesh.cell_type, 1.0)
        root = np.sqrt if mesh.points.shape[1] == 2 else np.cbrt
        extents = {"sizes": root(factor * np.abs(mesh.cell_measures()[cells]))}
        fields = fields[:1]
    elif measure == "extents":
        extents = {"widths": np.ptp(xy[..., 0], axis=1), "heights": np.ptp(xy[..., 1], axis=1)}
    else:
        raise InputError("measure", measure, "'extents' or 'area'")
    target = d / cells_per_d
    reference = f"d = {d:.4g} m" if cells_per_d == 1 else f"d/{cells_per_d} = {target:.4g} m"
    # One group per field: a single field checks widths and heights together.
    groups: dict[str, list[tuple[str, np.ndarray]]] = {}
    for name, (kind, sizes) in zip(fields, extents.items(), strict=True):
        groups.setdefault(name, []).append((kind, sizes))
    texts = []
    for name, members in groups.items():
        sizes = np.concatenate([s for _, s in members])
        kind = f"cell {members[0][0]}" if len(members) == 1 else "cells"
        smallest, largest = float(sizes.min()), float(sizes.max())
        if largest > REGION_CELL_REFUSE * target or smallest < target / REGION_CELL_REFUSE:
            raise InputError(name, f"{kind} of {smallest:.4g} .. {largest:.4g} m in the region that can fracture",
                             f"cells within a factor {REGION_CELL_REFUSE:g} of {reference} "
                             "(criterion (5) stands for (1) only in cells of size d)")
        worst = float(np.max(np.abs(sizes / target - 1.0)))
        if worst > REGION_CELL_WARN:
            texts.append(f"{name}: {kind} in the region that can fracture are {smallest:.4g} .. {largest:.4g} m, "
                         f"up to {100 * worst:.1f} % away from {reference}: criterion (5) assumes cells of size d")
    sizes = np.concatenate(list(extents.values()))
    return {"cell_size_min": float(sizes.min()), "cell_size_max": float(sizes.max()),
            "cell_size_deviation": float(np.max(np.abs(sizes / target - 1.0))), "warnings": texts}
