"""Mesh builders: split-node meshes, graded grids, gmsh rectangles and mesh files.

Everything here returns a plain :class:`icrit.model.mesh.Mesh` (cells counter-clockwise,
boundary edges oriented with the body on their left), and :func:`split_nodes` a
:class:`icrit.model.volume_mesh.VolumeMesh` when given one:

- :func:`split_nodes` gives chosen cells nodes of their own, so that coincident
  nodes form the couple sets of :class:`icrit.discrete.couples.CoupleSets` (section 8 of
  the seed paper: "the finite elements representing the fractured media
  initially have no common nodes"), in 2D and 3D;
- :func:`graded_coords` makes grid lines for :func:`icrit.model.mesh.rectangle` with
  spacing ``h_fine`` in a band and geometric growth outside it;
- :func:`gmsh_rectangle` meshes a rectangle with gmsh (quads or triangles),
  fine in a box or along a segment, graded to a coarse size away from it;
- :func:`read_mesh` and :func:`write_mesh` go through meshio.

Examples
--------
>>> from icrit.model.mesh import rectangle
>>> from icrit.model.meshing import split_nodes
>>> mesh, tie = split_nodes(rectangle(2.0, 1.0, nx=2, ny=1))
>>> mesh.n_nodes, len(set(tie.tolist()))        # 2 quads with 4 nodes each; 6 sites
(8, 6)
"""

from __future__ import annotations

import contextlib
import io
import math
import os
import signal
import threading
from pathlib import Path
from typing import overload

import numpy as np

from icrit.budget import check_cells
from icrit.errors import InputError, SolverError
from icrit.model.mesh import MESH_KEYS, Mesh
from icrit.model.volume_mesh import HEX_FACES, TET_FACES, VolumeMesh, _oriented_keys

#: Sides of a rectangle, in counter-clockwise order from the bottom edge.
SIDES = ("bottom", "right", "top", "left")

#: meshio cell type of each icrit cell type.
_MESHIO_TYPE = {"quad": "quad", "tri": "triangle"}

#: Formats that cannot store named groups (meshio would only turn them into integer cell data).
_FORMATS_WITHOUT_GROUPS = {".vtu", ".vtk", ".xdmf", ".xmf"}


# ------------------------------------------------------------------ edges and orientation
def _locate_edges(cells: np.ndarray, n_nodes: int, edges: np.ndarray):
    """Find the cell that owns each directed edge.

    Returns ``(cell, local, reversed)``: for edge ``(a, b)``, the cell ``cell`` has
    ``a, b`` as consecutive nodes ``local, local+1`` (counter-clockwise) when
    ``reversed`` is False, or ``b, a`` when it is True; ``cell`` is -1 when no cell
    has the edge. A directed match wins over a reversed one, so an interior edge is
    owned by the cell on its left.
    """
    nen = cells.shape[1]
    a_all = cells.ravel()
    b_all = np.roll(cells, -1, axis=1).ravel()
    keys = a_all * np.int64(n_nodes) + b_all
    order = np.argsort(keys, kind="stable")
    sorted_keys = keys[order]
    edges = np.asarray(edges, dtype=np.int64).reshape(-1, 2)

    def lookup(a, b):
        k = a * np.int64(n_nodes) + b
        pos = np.searchsorted(sorted_keys, k)
        pos_c = np.minimum(pos, len(sorted_keys) - 1)
        found = (pos < len(sorted_keys)) & (sorted_keys[pos_c] == k)
        flat = np.where(found, order[pos_c], -1)
        return found, flat

    found_fwd, flat_fwd = lookup(edges[:, 0], edges[:, 1])
    found_rev, flat_rev = lookup(edges[:, 1], edges[:, 0])
    flat = np.where(found_fwd, flat_fwd, flat_rev)
    found = found_fwd | found_rev
    cell = np.where(found, flat // nen, -1)
    local = np.where(found, flat % nen, -1)
    return cell, local, ~found_fwd & found_rev


def _orient_edges(cells: np.ndarray, n_nodes: int, edges: np.ndarray, group: str) -> np.ndarray:
    """Edges ordered like their owning cell (body on the left); unknown edges raise."""
    edges = np.asarray(edges, dtype=np.int64).reshape(-1, 2)
    cell, _, rev = _locate_edges(cells, n_nodes, edges)
    if np.any(cell < 0):
        bad = edges[np.flatnonzero(cell < 0)[0]]
        raise InputError(f"mesh.edge_groups[{group!r}]", f"edge {bad.tolist()} is no cell edge",
                         "edges between consecutive nodes of a cell")
    return np.where(rev[:, None], edges[:, ::-1], edges)


def _unique_rows(rows: np.ndarray) -> np.ndarray:
    """Rows without repeats, in the order of their first appearance."""
    if len(rows) == 0:
        return rows
    _, first = np.unique(rows, axis=0, return_index=True)
    return rows[np.sort(first)]


def _make_counter_clockwise(points: np.ndarray, cells: np.ndarray) -> np.ndarray:
    """Reverse the node order of clockwise cells (keeps node 0 first)."""
    xy = points[cells]
    x, y = xy[..., 0], xy[..., 1]
    area = 0.5 * np.sum(x * np.roll(y, -1, axis=1) - np.roll(x, -1, axis=1) * y, axis=1)
    cells = cells.copy()
    flip = area < 0
    cells[flip, 1:] = cells[flip, :0:-1]
    return cells


def _check_convex_quads(points: np.ndarray, cells: np.ndarray) -> np.ndarray:
    """Indices of quads that are not strictly convex (some corner turns clockwise or not at all)."""
    xy = points[cells]
    e = np.roll(xy, -1, axis=1) - xy
    e_next = np.roll(e, -1, axis=1)
    turn = e[..., 0] * e_next[..., 1] - e[..., 1] * e_next[..., 0]
    return np.flatnonzero(np.any(turn <= 0, axis=1))


def _compact_nodes(points, cells, edge_groups, node_groups):
    """Drop nodes no cell uses and renumber (keeps the order of the kept nodes)."""
    used = np.zeros(len(points), dtype=bool)
    used[cells.ravel()] = True
    if used.all():
        return points, cells, edge_groups, node_groups
    new_index = np.full(len(points), -1, dtype=np.int64)
    new_index[used] = np.arange(int(used.sum()))
    edge_groups = {k: new_index[v] for k, v in edge_groups.items()}
    for name, edges in edge_groups.items():
        if edges.size and edges.min() < 0:
            raise InputError(f"mesh.edge_groups[{name!r}]", "edge on a node no cell uses",
                             "edges of the mesh cells")
    node_groups = {k: new_index[v][new_index[v] >= 0] for k, v in node_groups.items()}
    return points[used], new_index[cells], edge_groups, node_groups


# ------------------------------------------------------------------ split nodes
def _split_region(mesh, cells) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The node copies of :func:`split_nodes`, for a 2D or a 3D mesh.

    Returns ``(new_cells, tie, points)`` of the split mesh (see :func:`split_nodes`).
    """
    n_nodes, n_cells, nen = mesh.n_nodes, mesh.n_cells, mesh.nodes_per_cell
    region = np.zeros(n_cells, dtype=bool)
    if cells is None:
        region[:] = True
    else:
        chosen = np.asarray(cells)
        if chosen.dtype == bool:
            if chosen.shape != (n_cells,):
                raise InputError("split_nodes.cells", chosen.shape, f"a mask of shape ({n_cells},)")
            region = chosen.copy()
        else:
            chosen = chosen.astype(np.int64).ravel()
            if chosen.size and (chosen.min() < 0 or chosen.max() >= n_cells):
                raise InputError("split_nodes.cells", "cell index out of range", f"indices in [0, {n_cells})")
            region[chosen] = True

    occ_node = mesh.cells.ravel()
    occ_region = np.repeat(region, nen)
    # Nodes that a non-region cell uses stay with the non-region cells.
    kept_outside = np.zeros(n_nodes, dtype=bool)
    kept_outside[occ_node[~occ_region]] = True
    region_occ = np.flatnonzero(occ_region)
    region_nodes = occ_node[region_occ]
    # np.unique's return_index gives the first occurrence: that region cell keeps the node.
    _, first = np.unique(region_nodes, return_index=True)
    keeps = np.zeros(len(region_occ), dtype=bool)
    keeps[first] = True
    keeps &= ~kept_outside[region_nodes]
    copied_occ = region_occ[~keeps]
    copied_from = occ_node[copied_occ]

    new_flat = occ_node.copy()
    new_flat[copied_occ] = n_nodes + np.arange(len(copied_occ))
    new_cells = new_flat.reshape(n_cells, nen)
    tie = np.concatenate([np.arange(n_nodes, dtype=np.int64), copied_from])
    points = np.concatenate([mesh.points, mesh.points[copied_from]])
    return new_cells, tie, points


def _split_node_groups(node_groups: dict, tie: np.ndarray, n_nodes: int) -> dict:
    """Node groups of the split mesh: every copy of a member node."""
    split_groups = {}
    for name, nodes in node_groups.items():
        member = np.zeros(n_nodes, dtype=bool)
        member[np.asarray(nodes, dtype=np.int64)] = True
        split_groups[name] = np.flatnonzero(member[tie])
    return split_groups


def _face_owners(mesh: VolumeMesh, faces: np.ndarray) -> np.ndarray:
    """The cell whose own outward face each row of ``faces`` is (-1 if none).

    A face of a :class:`VolumeMesh` group is some cell's face in that cell's outward order
    (checked when the mesh is made); the cell on its other side holds it reversed, so the
    oriented face names one cell.
    """
    k = faces.shape[1]
    local = HEX_FACES if mesh.cell_type == "hex" else TET_FACES
    own = mesh.cells[:, local].reshape(-1, k)
    owner_of_own = np.repeat(np.arange(mesh.n_cells, dtype=np.int64), len(local))
    # Only the cells' faces whose nodes are all on some group face can match (keeps the sort small).
    listed = np.zeros(mesh.n_nodes, dtype=bool)
    listed[faces.ravel()] = True
    near = listed[own].all(axis=1)
    own, owner_of_own = own[near], owner_of_own[near]
    _, inverse = np.unique(np.concatenate([_oriented_keys(own), _oriented_keys(faces)]), axis=0,
                           return_inverse=True)
    inverse = inverse.reshape(-1)
    owner_of_key = np.full(int(inverse.max()) + 1 if inverse.size else 0, -1, dtype=np.int64)
    owner_of_key[inverse[:len(own)]] = owner_of_own
    return owner_of_key[inverse[len(own):]]


def _split_volume_mesh(mesh: VolumeMesh, cells) -> tuple[VolumeMesh, np.ndarray]:
    """:func:`split_nodes` for a :class:`VolumeMesh`: face groups follow their owning cells."""
    new_cells, tie, points = _split_region(mesh, cells)
    face_groups = {}
    for name, faces in mesh.face_groups.items():
        if not len(faces):
            face_groups[name] = faces.copy()
            continue
        owner = _face_owners(mesh, faces)
        if np.any(owner < 0):
            bad = faces[np.flatnonzero(owner < 0)[0]]
            raise InputError(f"mesh.face_groups[{name!r}]", f"face {bad.tolist()} is no cell's outward face",
                             "faces of the mesh's cells in their outward order")
        # Each face node's place in its owning cell: the split cell's node there, in the group's order.
        place = np.argmax(mesh.cells[owner][:, None, :] == faces[:, :, None], axis=2)
        face_groups[name] = new_cells[owner[:, None], place]
    split = VolumeMesh(points, new_cells, mesh.cell_type, face_groups=face_groups,
                       cell_groups=dict(mesh.cell_groups),
                       node_groups=_split_node_groups(mesh.node_groups, tie, mesh.n_nodes))
    return split, tie


@overload
def split_nodes(mesh: Mesh, cells=None) -> tuple[Mesh, np.ndarray]: ...


@overload
def split_nodes(mesh: VolumeMesh, cells=None) -> tuple[VolumeMesh, np.ndarray]: ...


def split_nodes(mesh: Mesh | VolumeMesh, cells=None) -> tuple[Mesh | VolumeMesh, np.ndarray]:
    """Give cells nodes of their own, tied into couple sets.

    Every node that a chosen cell shares with any other cell is duplicated, so that
    each chosen cell ends up with private nodes; coincident copies are tied to one
    site. Cells outside the region stay conforming with each other: where a node is
    shared by a region cell and non-region cells, the non-region cells keep the
    original node and each region cell gets a copy. Where all cells of a node are in
    the region, the first of them keeps the original node.

    Parameters
    ----------
    mesh : Mesh or VolumeMesh
        A conforming mesh (2D, or 3D of hexahedra or tetrahedra).
    cells : array_like of int or bool, optional
        The region: cell indices or a boolean mask (default: every cell).

    Returns
    -------
    mesh : Mesh or VolumeMesh
        The split mesh, of the type given. Nodes ``0 .. mesh.n_nodes-1`` keep their index and
        position; copies are appended. Cell groups are unchanged; each edge of an edge group
        (each face of a face group of a VolumeMesh) refers to the nodes of the cell that owns
        it, in the group's own node order; node groups list every copy.
    tie : numpy.ndarray of int64
        ``tie[n]`` is the original node index of node ``n`` (the site of its couple
        set), so ``tie[:n_original] == arange(n_original)``; ready for
        :class:`icrit.model.problem.Problem` and :class:`icrit.discrete.couples.CoupleSets`.

    Examples
    --------
    >>> from icrit.model.mesh import rectangle
    >>> m = rectangle(2.0, 2.0, nx=2, ny=2)
    >>> split, tie = split_nodes(m, cells=[0])      # only cell 0 gets private nodes
    >>> split.n_nodes - m.n_nodes                   # its 3 nodes shared with others are copied
    3
    >>> bool((split.points[tie] == split.points).all())
    True
    >>> from icrit.model.volume_mesh import box
    >>> solid, tie = split_nodes(box(2.0, 2.0, 2.0, 2, 2, 2))
    >>> solid.n_nodes, int(np.count_nonzero(tie == tie[solid.cells[0, 6]]))   # 8 copies at the centre
    (64, 8)
    """
    if isinstance(mesh, VolumeMesh):
        return _split_volume_mesh(mesh, cells)
    n_nodes, nen = mesh.n_nodes, mesh.nodes_per_cell
    new_cells, tie, points = _split_region(mesh, cells)

    edge_groups = {}
    for name, edges in mesh.edge_groups.items():
        edges = np.asarray(edges, dtype=np.int64).reshape(-1, 2)
        owner, local, rev = _locate_edges(mesh.cells, n_nodes, edges)
        if np.any(owner < 0):
            bad = edges[np.flatnonzero(owner < 0)[0]]
            raise InputError(f"mesh.edge_groups[{name!r}]", f"edge {bad.tolist()} is no cell edge",
                             "edges between consecutive nodes of a cell")
        first_node = new_cells[owner, local]
        second_node = new_cells[owner, (local + 1) % nen]
        # Keep the group's own orientation: a reversed match swaps back.
        edge_groups[name] = np.where(rev[:, None], np.column_stack([second_node, first_node]),
                                     np.column_stack([first_node, second_node]))
    split = Mesh(points, new_cells, mesh.cell_type, edge_groups=edge_groups,
                 cell_groups=dict(mesh.cell_groups), node_groups=_split_node_groups(mesh.node_groups, tie, n_nodes))
    return split, tie


# ------------------------------------------------------------------ graded grid lines
def _outward_sizes(length: float, h_fine: float, h_coarse: float, ratio: float, tol: float) -> np.ndarray:
    """Cell sizes growing from ``h_fine`` by ``ratio`` (capped at ``h_coarse``) that fill ``length``.

    The cell count is the one whose unscaled total is closest to ``length``; all sizes
    are then scaled by the same factor so that the last grid line lands exactly.
    """
    if length <= tol:
        return np.empty(0)
    n_geometric = max(0, math.ceil(math.log(h_coarse / h_fine) / math.log(ratio)))
    sizes = np.minimum(h_fine * ratio ** np.arange(1, n_geometric + 1), h_coarse)
    total = float(sizes.sum())
    if total < length:
        n_uniform = math.ceil((length - total) / h_coarse)
        sizes = np.concatenate([sizes, np.full(n_uniform, h_coarse)])
    cumulative = np.cumsum(sizes)
    m = int(np.searchsorted(cumulative, length))            # cumulative[m] >= length
    m = min(m, len(sizes) - 1)
    if m > 0 and length - cumulative[m - 1] < cumulative[m] - length:
        m -= 1                                                # stretching beats squeezing here
    sizes = sizes[: m + 1]
    return sizes * (length / sizes.sum())


def graded_coords(x_start: float, x_end: float, h_fine: float, h_coarse: float, fine_from: float,
                  fine_to: float, ratio: float = 1.1) -> np.ndarray:
    """Increasing grid lines: spacing ``h_fine`` in a band, geometric growth outside.

    Inside ``[fine_from, fine_to]`` the spacing is uniform, ``L/n`` with
    ``n = round(L/h_fine)`` (exactly ``h_fine`` when the band length ``L`` is a
    multiple of it). Outside, each cell is ``ratio`` times its inner neighbour, up to
    ``h_coarse``; the outer cells of each side are scaled by one common factor so that
    the grid ends exactly at ``x_start`` and ``x_end`` (a gap much shorter than
    ``h_fine`` therefore gives one short cell).

    Parameters
    ----------
    x_start, x_end : float
        Ends of the grid, ``x_start < x_end``.
    h_fine, h_coarse : float
        Spacing in the band and the largest spacing, ``0 < h_fine <= h_coarse``.
    fine_from, fine_to : float
        The band, ``x_start <= fine_from <= fine_to <= x_end`` (a single line when equal).
    ratio : float
        Growth factor between neighbouring cells outside the band, > 1.

    Returns
    -------
    numpy.ndarray
        Grid lines, starting at ``x_start`` and ending at ``x_end``, with ``fine_from``
        and ``fine_to`` among them; for ``icrit.model.mesh.rectangle(x_coords=...)``.

    Examples
    --------
    >>> xs = graded_coords(0.0, 1.0, 0.01, 0.1, 0.4, 0.6, ratio=1.2)
    >>> bool(abs(xs[0]) < 1e-15 and abs(xs[-1] - 1.0) < 1e-12)
    True
    >>> h = np.diff(xs)
    >>> bool(np.allclose(h[(xs[:-1] >= 0.4 - 1e-12) & (xs[1:] <= 0.6 + 1e-12)], 0.01))
    True
    """
    values = dict(x_start=x_start, x_end=x_end, h_fine=h_fine, h_coarse=h_coarse, fine_from=fine_from,
                  fine_to=fine_to, ratio=ratio)
    for key, value in values.items():
        if not (isinstance(value, (int, float, np.floating, np.integer)) and math.isfinite(value)):
            raise InputError(f"graded_coords.{key}", value, "a finite number")
    if not x_start < x_end:
        raise InputError("graded_coords.x_end", x_end, f"a value > x_start = {x_start}")
    if not 0 < h_fine <= h_coarse:
        raise InputError("graded_coords.h_fine", (h_fine, h_coarse), "0 < h_fine <= h_coarse")
    if not x_start <= fine_from <= fine_to <= x_end:
        raise InputError("graded_coords.fine_from/fine_to", (fine_from, fine_to),
                         f"x_start = {x_start} <= fine_from <= fine_to <= x_end = {x_end}")
    if not ratio > 1:
        raise InputError("graded_coords.ratio", ratio, "a growth factor > 1")
    tol = 1e-9 * (x_end - x_start)
    band = fine_to - fine_from
    # Grid lines of one axis are at most as many as the cells of the mesh: refuse an axis that
    # could not fit before its lines are allocated.
    check_cells(band / h_fine + (x_end - x_start - band) / h_coarse, MESH_KEYS)
    n_band = max(1, round(band / h_fine)) if band > tol else 0
    fine = fine_from + band * np.arange(n_band + 1) / max(n_band, 1) if n_band else np.array([fine_from])
    right = fine_to + np.cumsum(_outward_sizes(x_end - fine_to, h_fine, h_coarse, ratio, tol))
    left = fine_from - np.cumsum(_outward_sizes(fine_from - x_start, h_fine, h_coarse, ratio, tol))
    lines = np.concatenate([left[::-1], fine, right])
    # Pin the ends: the cumulative sums are exact only to round-off.
    lines[0], lines[-1] = x_start, x_end
    return lines


# ------------------------------------------------------------------ gmsh
def initialize_gmsh(gmsh) -> None:
    """``gmsh.initialize`` for icrit: no config files, no signal handlers, SIGPIPE left ignored.

    gmsh's initialisation puts SIGPIPE back to its default action (end the process) at the C
    level, behind Python's back. A process that then writes to a solver that has died would end
    silently with status 141 instead of getting the ``BrokenPipeError`` that the external
    backends turn into an error naming their logs. Python's own setting (ignore) is put back;
    off the main thread, where Python cannot set it, it stays as gmsh left it.
    """
    # interruptible=False: gmsh must not install signal handlers (fails off the main thread).
    gmsh.initialize([], readConfigFiles=False, interruptible=False)
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGPIPE, signal.SIG_IGN)


class _GmshSession:
    """Context manager: a private gmsh model, quiet, always cleaned up.

    Initialises gmsh when nobody else has (and then finalises it on exit, even on
    error). Inside an existing gmsh session it only adds and removes its own model,
    and puts back the current model and every option it changed.
    """

    def __enter__(self):
        import gmsh

        self.gmsh = gmsh
        self.owner = not gmsh.isInitialized()
        self.changed_options = {}
        self.previous_model = None
        self.model_name = None
        if self.owner:
            initialize_gmsh(gmsh)
        else:
            self.previous_model = gmsh.model.getCurrent()
        try:
            self.set_number("General.Terminal", 0)
            self.model_name = f"icrit_{os.getpid()}_{id(self)}"
            gmsh.model.add(self.model_name)
        except BaseException:
            self.__exit__(None, None, None)
            raise
        return self

    def set_number(self, option: str, value: float) -> None:
        """Set a gmsh option, remembering its old value when the session is not ours."""
        if not self.owner and option not in self.changed_options:
            self.changed_options[option] = self.gmsh.option.getNumber(option)
        self.gmsh.option.setNumber(option, value)

    def __exit__(self, *exc):
        gmsh = self.gmsh
        if self.owner:
            gmsh.finalize()
            return False
        try:
            if self.model_name is not None and self.model_name in gmsh.model.list():
                gmsh.model.setCurrent(self.model_name)
                gmsh.model.remove()
            if self.previous_model:
                gmsh.model.setCurrent(self.previous_model)
        finally:
            for option, value in self.changed_options.items():
                gmsh.option.setNumber(option, value)
        return False


def _number(name: str, value, allowed: str = "a finite number > 0", positive: bool = True) -> float:
    if not isinstance(value, (int, float, np.floating, np.integer)) or not math.isfinite(value) or \
            (positive and value <= 0):
        raise InputError(name, value, allowed)
    return float(value)


def _cells_at_least(width, height, size_fine, size_coarse, refine_box, refine_line, refine_width) -> float:
    """A lower bound of the cells gmsh makes (a square cell per h² of area), known before meshing."""
    if refine_box is None and refine_line is None:
        return width * height / size_fine**2
    fine_area = 0.0
    try:
        if refine_box is not None:
            xa, ya, xb, yb = (float(v) for v in refine_box)
            fine_area += abs(xb - xa) * abs(yb - ya)
        if refine_line is not None:
            (xa, ya), (xb, yb) = refine_line
            fine_area += math.hypot(float(xb) - float(xa), float(yb) - float(ya)) * 2.0 * refine_width
    except (TypeError, ValueError):
        return 0.0                        # malformed regions are refused below, with their names
    fine_area = min(fine_area, width * height)
    return fine_area / size_fine**2 + (width * height - fine_area) / size_coarse**2


def gmsh_rectangle(width: float, height: float, size_fine: float, size_coarse: float | None = None, *,
                   x0: float = 0.0, y0: float = 0.0, refine_box=None, refine_line=None,
                   refine_width: float | None = None, growth: float = 1.2, segments: dict | None = None,
                   cell_type: str = "quad", quad_method: str = "blossom") -> Mesh:
    """Mesh the rectangle [x0, x0+width] × [y0, y0+height] with gmsh, graded from a fine region.

    The element size is ``size_fine`` inside ``refine_box`` and within ``refine_width``
    of ``refine_line``; away from them it grows linearly with distance, dh/ds =
    ``growth - 1`` (what neighbouring cells growing by the factor ``growth`` give),
    up to ``size_coarse``. With neither region given the whole
    rectangle is meshed at ``size_fine``. For an exactly uniform or tensor-product grid
    use :func:`icrit.model.mesh.rectangle` with :func:`graded_coords` instead.

    Parameters
    ----------
    width, height : float
        Size of the rectangle (> 0).
    size_fine : float
        Element size in the fine region (> 0).
    size_coarse : float, optional
        Largest element size (>= size_fine; default ``size_fine``).
    x0, y0 : float
        Lower-left corner.
    refine_box : (xmin, ymin, xmax, ymax), optional
        Box meshed at ``size_fine``.
    refine_line : ((xa, ya), (xb, yb)), optional
        Segment meshed at ``size_fine`` with nodes exactly on it: a part of a side
        (its ends become nodes of the side) or a segment inside the rectangle (embedded
        in the mesh; its nodes form the node group ``"refine_line"``).
    refine_width : float, optional
        Half-width of the band around ``refine_line`` kept at ``size_fine``
        (default ``2 * size_fine``).
    growth : float
        Growth factor of the grading (> 1).
    segments : dict, optional
        Extra boundary edge groups: ``name -> (side, start, end)`` with ``side`` one of
        ``"bottom", "right", "top", "left"`` and ``start < end`` absolute coordinates along
        the side (x for bottom/top, y for left/right). The segment ends become nodes.
        Example: ``{"crack_face": ("bottom", 0, a), "ligament": ("bottom", a, width)}``.
    cell_type : {"quad", "tri"}
        All-quadrilateral (recombined) or triangular mesh.
    quad_method : {"blossom", "subdivide"}
        ``"blossom"``: frontal-Delaunay for quads and blossom full-quad recombination;
        ``"subdivide"``: mesh at twice the size, recombine, then split every cell into
        quads (more regular sizes, lower angles).

    Returns
    -------
    Mesh
        Counter-clockwise cells (quads strictly convex), edge groups ``bottom``,
        ``right``, ``top``, ``left`` and the ``segments``, cell group ``all``.

    Raises
    ------
    InputError
        A parameter out of range (the message names it).
    SolverError
        gmsh failed, or left triangles or non-convex quads in a quad mesh.

    Examples
    --------
    >>> m = gmsh_rectangle(1.0, 0.5, 0.05, 0.2, refine_line=((0.5, 0.0), (1.0, 0.0)),
    ...                    segments={"crack_face": ("bottom", 0.0, 0.5),
    ...                              "ligament": ("bottom", 0.5, 1.0)})
    >>> m.cell_type, sorted(m.edge_groups)
    ('quad', ['bottom', 'crack_face', 'left', 'ligament', 'right', 'top'])
    >>> bool(m.cell_areas().min() > 0)
    True
    """
    width = _number("gmsh_rectangle.width", width)
    height = _number("gmsh_rectangle.height", height)
    size_fine = _number("gmsh_rectangle.size_fine", size_fine)
    size_coarse = size_fine if size_coarse is None else _number("gmsh_rectangle.size_coarse", size_coarse)
    if size_coarse < size_fine:
        raise InputError("gmsh_rectangle.size_coarse", size_coarse, f"a size >= size_fine = {size_fine}")
    x0 = _number("gmsh_rectangle.x0", x0, "a finite number", positive=False)
    y0 = _number("gmsh_rectangle.y0", y0, "a finite number", positive=False)
    growth = _number("gmsh_rectangle.growth", growth)
    if growth <= 1:
        raise InputError("gmsh_rectangle.growth", growth, "a growth factor > 1")
    if cell_type not in ("quad", "tri"):
        raise InputError("gmsh_rectangle.cell_type", cell_type, "'quad' or 'tri'")
    if quad_method not in ("blossom", "subdivide"):
        raise InputError("gmsh_rectangle.quad_method", quad_method, "'blossom' or 'subdivide'")
    refine_width = 2.0 * size_fine if refine_width is None else _number(
        "gmsh_rectangle.refine_width", refine_width, "a finite number >= 0", positive=False)
    if refine_width < 0:
        raise InputError("gmsh_rectangle.refine_width", refine_width, "a finite number >= 0")
    x1, y1 = x0 + width, y0 + height
    tol = 1e-9 * max(width, height)
    check_cells(_cells_at_least(width, height, size_fine, size_coarse, refine_box, refine_line, refine_width),
                MESH_KEYS)
    # Distance over which the size grows from fine to coarse: dh/ds = growth - 1.
    grading = (size_coarse - size_fine) / (growth - 1.0)

    # Side geometry: fixed coordinate, varying axis, counter-clockwise direction.
    side_fixed = {"bottom": (1, y0), "right": (0, x1), "top": (1, y1), "left": (0, x0)}
    side_range = {"bottom": (x0, x1), "right": (y0, y1), "top": (x0, x1), "left": (y0, y1)}
    breaks: dict[str, list[float]] = {side: [] for side in SIDES}

    def on_side(p):
        return [s for s in SIDES if abs(p[side_fixed[s][0]] - side_fixed[s][1]) <= tol]

    segments = dict(segments or {})
    for name, spec in segments.items():
        try:
            side, start, end = spec
        except (TypeError, ValueError):
            raise InputError(f"gmsh_rectangle.segments[{name!r}]", spec, "a tuple (side, start, end)") from None
        if side not in SIDES:
            raise InputError(f"gmsh_rectangle.segments[{name!r}].side", side, "one of " + ", ".join(SIDES))
        lo, hi = side_range[side]
        if name in SIDES:
            raise InputError("gmsh_rectangle.segments", name, "a name other than " + ", ".join(SIDES))
        if not (lo - tol <= start < end <= hi + tol):
            raise InputError(f"gmsh_rectangle.segments[{name!r}]", (start, end),
                             f"{lo} <= start < end <= {hi} along the {side} side")
        breaks[side] += [float(start), float(end)]

    line_on_boundary = None
    if refine_line is not None:
        try:
            pa, pb = (np.asarray(p, dtype=float).reshape(2) for p in refine_line)
        except (TypeError, ValueError):
            raise InputError("gmsh_rectangle.refine_line", refine_line, "((xa, ya), (xb, yb))") from None
        for p in (pa, pb):
            if not (x0 - tol <= p[0] <= x1 + tol and y0 - tol <= p[1] <= y1 + tol):
                raise InputError("gmsh_rectangle.refine_line", refine_line, "end points inside the rectangle")
        if np.hypot(*(pb - pa)) <= tol:
            raise InputError("gmsh_rectangle.refine_line", refine_line, "a segment of non-zero length")
        shared = [s for s in on_side(pa) if s in on_side(pb)]
        if shared:
            line_on_boundary = shared[0]
        for p in (pa, pb):
            for side in on_side(p):
                breaks[side].append(float(p[1 - side_fixed[side][0]]))
    if refine_box is not None:
        try:
            bx0, by0, bx1, by1 = (float(v) for v in refine_box)
        except (TypeError, ValueError):
            raise InputError("gmsh_rectangle.refine_box", refine_box, "(xmin, ymin, xmax, ymax)") from None
        if not (bx0 < bx1 and by0 < by1):
            raise InputError("gmsh_rectangle.refine_box", refine_box, "xmin < xmax and ymin < ymax")

    scale = 2.0 if (cell_type == "quad" and quad_method == "subdivide") else 1.0
    try:
        with _GmshSession() as session:
            gmsh = session.gmsh
            geo = gmsh.model.geo
            loop_points, loop_lines = [], []          # points in counter-clockwise order
            point_at = {}                             # rounded (x, y) -> point tag
            line_info = []                            # (tag, side, lo, hi)
            for side in SIDES:
                lo, hi = side_range[side]
                axis, fixed = side_fixed[side]
                inner = sorted({round(b, 12) for b in breaks[side] if lo + tol < b < hi - tol})
                coords = [lo] + inner if side in ("bottom", "right") else [hi] + inner[::-1]
                for c in coords:
                    xy = (c, fixed) if axis == 1 else (fixed, c)
                    tag = geo.addPoint(xy[0], xy[1], 0.0)
                    point_at[(round(xy[0] / tol), round(xy[1] / tol))] = tag
                    loop_points.append((tag, side, c))
            n_loop = len(loop_points)
            for i in range(n_loop):
                tag_a, side, c_a = loop_points[i]
                tag_b, side_b, c_b = loop_points[(i + 1) % n_loop]
                if side_b != side:                    # the next side starts at this side's end corner
                    lo, hi = side_range[side]
                    c_b = hi if side in ("bottom", "right") else lo
                line = geo.addLine(tag_a, tag_b)
                loop_lines.append(line)
                line_info.append((line, side, min(c_a, c_b), max(c_a, c_b)))
            surface = geo.addPlaneSurface([geo.addCurveLoop(loop_lines)])

            refine_curves, embedded = [], None
            if refine_line is not None:
                if line_on_boundary is not None:
                    axis = 1 - side_fixed[line_on_boundary][0]
                    lo, hi = sorted((pa[axis], pb[axis]))
                    refine_curves = [t for t, s, a, b in line_info
                                     if s == line_on_boundary and a >= lo - tol and b <= hi + tol]
                else:
                    ends = []
                    for p in (pa, pb):
                        key = (round(p[0] / tol), round(p[1] / tol))
                        ends.append(point_at[key] if key in point_at else geo.addPoint(p[0], p[1], 0.0))
                    embedded = geo.addLine(ends[0], ends[1])
                    refine_curves = [embedded]
            geo.synchronize()
            if embedded is not None:
                gmsh.model.mesh.embed(1, [embedded], 2, surface)

            field = gmsh.model.mesh.field
            size_fields = []
            if refine_box is not None:
                box = field.add("Box")
                for option, value in dict(VIn=scale * size_fine, VOut=scale * size_coarse, XMin=bx0, XMax=bx1,
                                          YMin=by0, YMax=by1, ZMin=-1.0, ZMax=1.0, Thickness=grading).items():
                    field.setNumber(box, option, value)
                size_fields.append(box)
            if refine_curves:
                distance = field.add("Distance")
                field.setNumbers(distance, "CurvesList", refine_curves)
                length = float(np.hypot(*(pb - pa)))
                field.setNumber(distance, "Sampling", int(min(1e5, max(20, 4 * length / size_fine))))
                threshold = field.add("Threshold")
                for option, value in dict(InField=distance, SizeMin=scale * size_fine, SizeMax=scale * size_coarse,
                                          DistMin=refine_width, DistMax=refine_width + grading).items():
                    field.setNumber(threshold, option, value)
                size_fields.append(threshold)
            if not size_fields:
                constant = field.add("MathEval")
                field.setString(constant, "F", repr(scale * size_fine))
                size_fields.append(constant)
            if len(size_fields) > 1:
                smallest = field.add("Min")
                field.setNumbers(smallest, "FieldsList", size_fields)
                size_fields = [smallest]
            field.setAsBackgroundMesh(size_fields[0])
            # Only the background field decides sizes.
            for option in ("Mesh.MeshSizeExtendFromBoundary", "Mesh.MeshSizeFromPoints",
                           "Mesh.MeshSizeFromCurvature"):
                session.set_number(option, 0)
            if cell_type == "quad":
                session.set_number("Mesh.Algorithm", 8)          # frontal-Delaunay for quads
                session.set_number("Mesh.RecombineAll", 1)
                if quad_method == "blossom":
                    session.set_number("Mesh.RecombinationAlgorithm", 3)   # blossom full-quad
                    session.set_number("Mesh.SubdivisionAlgorithm", 0)
                else:
                    session.set_number("Mesh.RecombinationAlgorithm", 1)   # blossom
                    session.set_number("Mesh.SubdivisionAlgorithm", 1)     # all quads
            else:
                session.set_number("Mesh.Algorithm", 6)          # frontal-Delaunay
                session.set_number("Mesh.RecombineAll", 0)
                session.set_number("Mesh.SubdivisionAlgorithm", 0)
            gmsh.model.mesh.generate(2)

            node_tags, coords, _ = gmsh.model.mesh.getNodes()
            index_of_tag = np.full(int(node_tags.max()) + 1, -1, dtype=np.int64)
            index_of_tag[node_tags.astype(np.int64)] = np.arange(len(node_tags))
            points = coords.reshape(-1, 3)[:, :2].copy()
            cell_blocks = {}
            for etype, _, enodes in zip(*gmsh.model.mesh.getElements(2, surface), strict=True):
                name, _, _, n_nodes_element, *_ = gmsh.model.mesh.getElementProperties(etype)
                cell_blocks[int(n_nodes_element)] = index_of_tag[enodes.astype(np.int64)].reshape(
                    -1, int(n_nodes_element))
            line_edges = {}
            for tag, *_ in line_info:
                edges = [index_of_tag[en.astype(np.int64)].reshape(-1, 2)
                         for et, _, en in zip(*gmsh.model.mesh.getElements(1, tag), strict=True) if et == 1]
                line_edges[tag] = np.concatenate(edges) if edges else np.empty((0, 2), np.int64)
            line_nodes = np.empty(0, np.int64)
            for tag in refine_curves:
                tags, _, _ = gmsh.model.mesh.getNodes(1, tag, includeBoundary=True)
                line_nodes = np.union1d(line_nodes, index_of_tag[tags.astype(np.int64)])
    except InputError:
        raise
    except Exception as exc:   # gmsh raises bare Exception with its last error message
        raise SolverError(f"gmsh could not mesh the rectangle: {exc}") from exc

    wanted = 4 if cell_type == "quad" else 3
    if set(cell_blocks) - {wanted} or wanted not in cell_blocks:
        counts = {n: len(c) for n, c in cell_blocks.items()}
        raise SolverError(f"gmsh left cells with node counts {counts} in a {cell_type} mesh; "
                          f"try quad_method='subdivide' or another size")
    cells = _make_counter_clockwise(points, cell_blocks[wanted])
    if cell_type == "quad":
        bad = _check_convex_quads(points, cells)
        if len(bad):
            raise SolverError(f"gmsh produced {len(bad)} non-convex quads (first: cell {int(bad[0])}); "
                              f"try quad_method='subdivide' or another size")
    edge_groups = {}
    for side in SIDES:
        edge_groups[side] = np.concatenate([line_edges[t] for t, s, _, _ in line_info if s == side])
    for name, (side, start, end) in segments.items():
        parts = [line_edges[t] for t, s, lo, hi in line_info
                 if s == side and lo >= start - tol and hi <= end + tol]
        edge_groups[name] = np.concatenate(parts) if parts else np.empty((0, 2), np.int64)
    node_groups = {"refine_line": line_nodes} if embedded is not None else {}
    points, cells, edge_groups, node_groups = _compact_nodes(points, cells, edge_groups, node_groups)
    edge_groups = {k: _orient_edges(cells, len(points), v, k) for k, v in edge_groups.items()}
    return Mesh(points, cells, cell_type, edge_groups=edge_groups,
                cell_groups={"all": np.arange(len(cells))}, node_groups=node_groups)


# ------------------------------------------------------------------ files
_DIM_OF_MESHIO_TYPE = {"vertex": 0, "line": 1, "triangle": 2, "quad": 2}


def read_mesh(path, file_format: str | None = None, *, field: str = "mesh file") -> Mesh:
    """Read a 2D mesh of quads or triangles with meshio (any format meshio reads).

    The z coordinate is dropped (it must be constant). Named groups become
    ``edge_groups`` (line cells), ``cell_groups`` (2D cells) and ``node_groups``
    (vertex cells): from meshio's ``cell_sets`` when the file has named sets (gmsh 4
    physical groups), else from ``gmsh:physical`` cell data named by ``field_data``
    (gmsh 2.2; unnamed physical tags are named by their number). Cells are turned
    counter-clockwise, cells listed twice (gmsh 2.2 repeats an element for each of
    its physical groups) are kept once, boundary edges are oriented with the body on
    their left, and nodes no cell uses are dropped.

    Parameters
    ----------
    path : str or pathlib.Path
        The mesh file.
    file_format : str, optional
        A meshio format name, when the suffix does not tell.
    field : str
        What errors name as the source of the file (e.g. the case key ``"mesh.file"``).

    Returns
    -------
    Mesh

    Raises
    ------
    InputError
        No 2D cells, both quads and triangles, other cell types (e.g. second order),
        or a non-planar mesh.

    Examples
    --------
    A gmsh file keeps the groups, a VTU file the geometry only (:func:`write_mesh`):

    >>> import tempfile, pathlib
    >>> from icrit.model.mesh import rectangle
    >>> folder = pathlib.Path(tempfile.mkdtemp())
    >>> for name in ("plate.msh", "plate.vtu"):
    ...     write_mesh(rectangle(1.0, 1.0, 2, 2), folder / name)
    >>> m = read_mesh(folder / "plate.msh")
    >>> m.n_cells, sorted(m.edge_groups)
    (4, ['bottom', 'left', 'right', 'top'])
    >>> v = read_mesh(folder / "plate.vtu")
    >>> v.n_nodes, v.edge_groups
    (9, {})
    """
    import meshio

    path = Path(path)
    if file_format is None and path.suffix == ".msh":
        file_format = "gmsh"        # else meshio also tries ANSYS's .msh and prints its failure
    messages = io.StringIO()
    # meshio prints failed attempts and calls sys.exit when no reader succeeds: keep both in here.
    with contextlib.redirect_stdout(messages), contextlib.redirect_stderr(messages):
        try:
            raw = meshio.read(os.fspath(path), file_format=file_format)
        except (Exception, SystemExit) as exc:
            # meshio's readers fail on a corrupt or truncated file with whatever the parsing hit
            # (ReadError, ValueError, IndexError, struct.error, ...): all say the file is unreadable.
            detail = " ".join(messages.getvalue().split()) or f"{type(exc).__name__}: {exc}"
            raise InputError(field, os.fspath(path), f"a mesh file meshio can read ({detail})") from None
    two_d = sorted({block.type for block in raw.cells if _DIM_OF_MESHIO_TYPE.get(block.type) == 2})
    others = sorted({block.type for block in raw.cells if block.type not in _DIM_OF_MESHIO_TYPE})
    if others:
        raise InputError("mesh file cells", others, "first-order 'quad' or 'triangle' cells (lines, vertices)")
    if not two_d:
        raise InputError("mesh file cells", "no 2D cells", "quads or triangles")
    if len(two_d) > 1:
        raise InputError("mesh file cells", "both quads and triangles", "one cell type")
    meshio_type = two_d[0]
    cell_type = "quad" if meshio_type == "quad" else "tri"

    points = np.asarray(raw.points, dtype=float)
    if points.shape[1] == 3:
        z = points[:, 2]
        extent = max(float(np.ptp(points[:, :2], axis=0).max()), 1e-300)
        if z.size and float(np.ptp(z)) > 1e-9 * extent:
            raise InputError("mesh file points", f"z varies by {float(np.ptp(z)):.3g}", "a plane mesh, z = const")
    points = points[:, :2]

    # Group memberships per block: name -> list of (block index, indices within the block).
    named_sets = {k: v for k, v in raw.cell_sets.items() if not k.startswith("gmsh:")}
    memberships: dict[str, list[tuple[int, np.ndarray]]] = {}
    if named_sets:
        for name, per_block in named_sets.items():
            for b, idx in enumerate(per_block):
                if idx is not None and len(idx):
                    memberships.setdefault(name, []).append((b, np.asarray(idx, dtype=np.int64)))
    elif "gmsh:physical" in raw.cell_data:
        names = {(int(v[0]), int(v[1])): k for k, v in raw.field_data.items()}
        for b, tags in enumerate(raw.cell_data["gmsh:physical"]):
            dim = _DIM_OF_MESHIO_TYPE.get(raw.cells[b].type)
            tags = np.asarray(tags, dtype=np.int64)
            for tag in np.unique(tags):
                if tag == 0:                                  # 0: in no physical group
                    continue
                name = names.get((int(tag), dim), str(int(tag))) if dim is not None else str(int(tag))
                memberships.setdefault(name, []).append((b, np.flatnonzero(tags == tag)))

    blocks = [b for b, block in enumerate(raw.cells) if block.type == meshio_type]
    offsets = np.cumsum([0] + [len(raw.cells[b].data) for b in blocks])
    all_cells = np.concatenate([np.asarray(raw.cells[b].data, dtype=np.int64) for b in blocks])
    # Keep each cell once (first occurrence, so the file order survives).
    _, first, inverse = np.unique(np.sort(all_cells, axis=1), axis=0, return_index=True, return_inverse=True)
    inverse = inverse.ravel()
    keep_order = np.sort(first)
    new_of_first = np.empty(len(all_cells), dtype=np.int64)
    new_of_first[keep_order] = np.arange(len(keep_order))
    cell_new_index = new_of_first[first[inverse]]
    cells = all_cells[keep_order]
    block_offset = {b: int(offsets[i]) for i, b in enumerate(blocks)}

    edge_groups, cell_groups, node_groups = {}, {}, {}
    for name, parts in memberships.items():
        edges, group_cells, nodes = [], [], []
        for b, idx in parts:
            block = raw.cells[b]
            dim = _DIM_OF_MESHIO_TYPE.get(block.type)
            if block.type == meshio_type:
                group_cells.append(cell_new_index[block_offset[b] + idx])
            elif dim == 1:
                edges.append(np.asarray(block.data, dtype=np.int64)[idx])
            elif dim == 0:
                nodes.append(np.asarray(block.data, dtype=np.int64)[idx].ravel())
        if edges:
            edge_groups[name] = np.concatenate(edges)
        if group_cells:
            cell_groups[name] = np.unique(np.concatenate(group_cells))
        if nodes:
            node_groups[name] = np.unique(np.concatenate(nodes))

    points, cells, edge_groups, node_groups = _compact_nodes(points, cells, edge_groups, node_groups)
    cells = _make_counter_clockwise(points, cells)
    edge_groups = {k: _unique_rows(_orient_edges(cells, len(points), v, k)) for k, v in edge_groups.items()}
    return Mesh(points, cells, cell_type, edge_groups=edge_groups, cell_groups=cell_groups,
                node_groups=node_groups)


def write_mesh(mesh: Mesh, path, file_format: str | None = None) -> None:
    """Write a mesh with meshio; gmsh files keep every group.

    For gmsh (``.msh``, written as ASCII MSH 2.2) each group is a physical group:
    edge groups as line elements, cell groups as 2D elements, node groups as vertex
    elements. All cells come first, in mesh order, each tagged with its first cell
    group; a cell in further groups is repeated once per further group, as gmsh itself
    does, and :func:`read_mesh` keeps it once. VTU, VTK and XDMF files hold the
    geometry only; other formats get the groups as meshio ``cell_sets``.

    Parameters
    ----------
    mesh : Mesh
    path : str or pathlib.Path
    file_format : str, optional
        A meshio format name, when the suffix does not tell (``"gmsh22"`` for gmsh).

    See Also
    --------
    read_mesh : its example writes a mesh to a gmsh and a VTU file and reads both back.
    """
    import meshio

    path = Path(path)
    points = np.column_stack([mesh.points, np.zeros(mesh.n_nodes)])
    cell_block_type = _MESHIO_TYPE[mesh.cell_type]
    is_gmsh = (file_format or "").startswith("gmsh") or (file_format is None and path.suffix == ".msh")
    if not is_gmsh:
        cells = [meshio.CellBlock(cell_block_type, mesh.cells)]
        cell_sets = {}
        if path.suffix not in _FORMATS_WITHOUT_GROUPS and file_format not in ("vtu", "vtk", "xdmf"):
            for v in mesh.edge_groups.values():
                cells.append(meshio.CellBlock("line", v))
            n_blocks = len(cells)
            for i, (k, v) in enumerate(mesh.edge_groups.items()):
                cell_sets[k] = [np.empty(0, np.int64)] * n_blocks
                cell_sets[k][1 + i] = np.arange(len(v))
            for k, v in mesh.cell_groups.items():
                cell_sets[k] = [np.asarray(v, np.int64)] + [np.empty(0, np.int64)] * (n_blocks - 1)
        meshio.write(os.fspath(path), meshio.Mesh(points, cells, cell_sets=cell_sets),
                     file_format=file_format)
        return

    tag = 0
    field_data = {}
    blocks, physical = [], []
    # Cells: each tagged with its first group, repeated for the others.
    primary = np.zeros(mesh.n_cells, dtype=np.int64)
    extra_blocks = []
    for name, members in mesh.cell_groups.items():
        tag += 1
        field_data[name] = np.array([tag, 2])
        members = np.unique(np.asarray(members, dtype=np.int64))
        untagged = members[primary[members] == 0]
        primary[untagged] = tag
        repeated = np.setdiff1d(members, untagged)
        if len(repeated):
            extra_blocks.append((mesh.cells[repeated], tag))
    blocks.append(meshio.CellBlock(cell_block_type, mesh.cells))
    physical.append(primary)
    for cells, t in extra_blocks:
        blocks.append(meshio.CellBlock(cell_block_type, cells))
        physical.append(np.full(len(cells), t))
    for name, edges in mesh.edge_groups.items():
        tag += 1
        field_data[name] = np.array([tag, 1])
        blocks.append(meshio.CellBlock("line", np.asarray(edges, np.int64).reshape(-1, 2)))
        physical.append(np.full(len(edges), tag))
    for name, nodes in mesh.node_groups.items():
        tag += 1
        field_data[name] = np.array([tag, 0])
        nodes = np.asarray(nodes, np.int64).reshape(-1, 1)
        blocks.append(meshio.CellBlock("vertex", nodes))
        physical.append(np.full(len(nodes), tag))
    cell_data = {"gmsh:physical": physical, "gmsh:geometrical": [np.maximum(p, 1) for p in physical]}
    out = meshio.Mesh(points, blocks, cell_data=cell_data, field_data=field_data)
    meshio.write(os.fspath(path), out, file_format="gmsh22", binary=False)
