"""Couple sets: coincident nodes that move as one until the criterion releases them.

In the split-node model of section 8 of the seed paper the elements share no
nodes; the degrees of freedom of nodes at the same position are coupled, so that
until a release the solution equals that of a conforming mesh. A
:class:`CoupleSets` keeps this bookkeeping for an :class:`icrit.model.mesh.Mesh`
or an :class:`icrit.model.volume_mesh.VolumeMesh`:

- ``tie[n]`` is the *site* of node ``n``. Site ids are node indices: each set is
  represented by its smallest node, so ``tie[tie] == tie`` and every value of
  ``tie`` is a node of its own set (the array is valid as
  :attr:`icrit.model.problem.Problem.tie`). Site ids are not compact; :meth:`CoupleSets.site_index`
  numbers them 0..n_sites-1 when a backend wants that. A site id, once created,
  stays a site for the rest of the run (it names the part that keeps its node).
- Release rules (Fig. 8 of the paper): when condition (5) holds for σ11 the set
  splits into its left and right parts (direction ``"x"``), for σ22 into its
  bottom and top parts (``"y"``), for both into single nodes (``"both"``, alias
  ``"all"``). Later checks apply to each new set separately, and a set keeps
  only the splits that can still separate its nodes: after an ``"x"`` split the
  left set of an interior site can still split ``"y"``, but not ``"x"``.
- A node's side is decided by the centroids of its cells relative to the site: a
  cell with centroid at ``x > x_site`` is on the right, at ``x < x_site`` on the
  left; a centroid within ``1e-9·h`` of the line ``x = x_site`` (``h`` the cell's
  shortest edge; this happens with some triangle meshes) counts as on the right
  (top for ``y``), so that such cells always go with the positive side. A node
  whose live cells lie on both sides (a conforming node of an unsplit region)
  cannot be separated in that direction: a set holding such a node does not split
  that way (the site is then a crack tip rather than a crack face).
- In axisymmetric runs x = r and y = z: ``"x"`` is σrr (cylindrical crack
  surfaces), ``"y"`` is σzz (disc-like crack surfaces).
- On a :class:`~icrit.model.volume_mesh.VolumeMesh` (solid runs) the lines are planes:
  ``"x"``, ``"y"`` and ``"z"`` split a set by the plane x = x_site, y = y_site or
  z = z_site, with the same side rule and the same ``1e-9·h`` tolerance; ``"both"``
  (alias ``"all"``) still takes every node apart. A set of a hexahedral mesh holds up
  to 8 nodes (more with tetrahedra). Two directions met at once split a set into
  quarters, which is two successive single-direction releases: release the sets in
  the first direction, then the parts (the ``new_sites`` of its records, and the sets
  that did not split) in the second. ``"both"`` is the three directions at once.
- Element death (:meth:`CoupleSets.kill`): a node whose cells are all dead leaves
  its set and becomes a private site, so that nothing stays tied to dead material.

Examples
--------
>>> from icrit.model.mesh import rectangle
>>> from icrit.model.meshing import split_nodes
>>> mesh, tie = split_nodes(rectangle(2.0, 2.0, nx=2, ny=2))
>>> sets = CoupleSets(mesh, tie)
>>> centre = int(sets.tie[mesh.cells[0, 2]])          # the site where the 4 cells meet
>>> [r.new_sites for r in sets.release([centre], "x")]
[(4, 12)]
>>> sets.release([centre], "x")                       # already apart in x: nothing changes
[]
>>> len(sets.nodes_of(centre)), bool(sets.can_split([centre], "y")[0])
(2, True)

In 3D the interior site of a 2 × 2 × 2 box of hexahedra splits into halves, then quarters:

>>> from icrit.model.volume_mesh import box
>>> solid = CoupleSets(*split_nodes(box(2.0, 2.0, 2.0, 2, 2, 2)))
>>> middle = int(solid.tie[solid.mesh.cells[0, 6]])
>>> halves = solid.release([middle], "z")[0].new_sites
>>> [len(r.new_sites) for r in solid.release(halves, "x")], solid.splits_left(halves[0])
([2, 2], ('y', 'both'))
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Generic, TypeVar

import numpy as np
import scipy.sparse as sp

from icrit.errors import InputError
from icrit.model.mesh import Mesh
from icrit.model.volume_mesh import VolumeMesh

#: Release directions of a 2D mesh: split left/right, bottom/top, or every node apart.
DIRECTIONS = ("x", "y", "both")
#: Release directions of a 3D mesh: split by the plane x, y or z = const, or every node apart.
DIRECTIONS_3D = ("x", "y", "z", "both")
_ALIASES = {"x": "x", "y": "y", "both": "both", "all": "both"}
_ALIASES_3D = {**_ALIASES, "z": "z"}

# Per-node side bits (see CoupleSets._node_bits): for x, 1 = only left cells, 2 = only right
# cells, 4 = cells on both sides; the same shifted by 3 for y and by 6 for z.
_AXIS_SHIFT = {"x": 0, "y": 3, "z": 6}

# The mesh type of a CoupleSets: its ``mesh`` is the one it was made from.
MeshT = TypeVar("MeshT", Mesh, VolumeMesh)


def _direction(direction: str, dim: int = 2) -> str:
    aliases = _ALIASES if dim == 2 else _ALIASES_3D
    if direction not in aliases:
        allowed = "'x', 'y', 'both' or 'all'" if dim == 2 else "'x', 'y', 'z', 'both' or 'all'"
        raise InputError("release.direction", direction, allowed)
    return aliases[direction]


@dataclass(frozen=True)
class ReleaseRecord:
    """One couple set that changed: which site, what it became, why and where."""

    #: Site of the set before the change.
    site: int
    #: Sites of the sets it became, increasing (the first is ``site`` unless its node died).
    new_sites: tuple
    #: ``"x"``, ``"y"``, ``"z"`` (3D), ``"both"`` or ``"kill"`` (element death).
    direction: str
    #: Position ``(x, y)`` of the site (``(r, z)`` in axisymmetric runs, ``(x, y, z)`` in 3D).
    position: tuple


def _expand(ptr: np.ndarray, ids: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The ranges ``ptr[i] .. ptr[i + 1]`` of every ``i`` in ``ids``, concatenated:
    ``(position in ids, index)`` per element.

    >>> _expand(np.array([0, 2, 2, 5]), np.array([2, 0]))
    (array([0, 0, 0, 1, 1]), array([2, 3, 4, 0, 1]))
    """
    starts, lengths = ptr[ids], ptr[ids + 1] - ptr[ids]
    owner = np.repeat(np.arange(len(ids)), lengths)
    offsets = np.arange(int(lengths.sum())) - np.repeat(np.cumsum(lengths) - lengths, lengths)
    return owner, starts[owner] + offsets


def coincident_tie(points: np.ndarray, tolerance: float) -> np.ndarray:
    """Tie every group of nodes closer than ``tolerance`` to each other (chains included).

    Returns ``tie`` with each group represented by its smallest node.

    Examples
    --------
    >>> coincident_tie(np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 0.0]]), 1e-9).tolist()
    [0, 1, 0]
    """
    from scipy.sparse.csgraph import connected_components
    from scipy.spatial import cKDTree

    points = np.asarray(points, dtype=float)
    n = len(points)
    pairs = cKDTree(points).query_pairs(float(tolerance), output_type="ndarray")
    graph = sp.coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
    _, label = connected_components(graph, directed=False)
    _, first = np.unique(label, return_index=True)      # smallest node of each group
    return first[label].astype(np.int64)


class CoupleSets(Generic[MeshT]):
    """Which coincident nodes are still tied, and how each set may still split.

    Parameters
    ----------
    mesh : Mesh or VolumeMesh
        A (usually split-node) mesh, 2D or 3D.
    tie : array_like of int, optional
        Any labelling of the nodes, one label per node, equal labels = one set (e.g. the
        ``tie`` of :func:`icrit.model.meshing.split_nodes`). ``None``: every node alone. The
        labels are renumbered to smallest-node sites.
    tolerance : float
        Nodes of one set must lie within ``tolerance × (shortest cell edge)`` of each other.

    Notes
    -----
    The criterion quantity of a set: the paper evaluates (5) at the node where the
    elements meet; here it is the mean normal stress of the live cells around the set
    (the cells of its nodes), in the direction that would split it (σxx for ``"x"``,
    σyy for ``"y"``, σzz for ``"z"``). :meth:`averaging_operator` gives the averaging as a sparse
    matrix; since it is linear, the time window of the mean equals the mean of the
    cells' windows, so per-cell windows can be kept and mapped.

    Nodes that no cell uses are given private sites.

    Examples
    --------
    >>> from icrit.model.mesh import rectangle
    >>> from icrit.model.meshing import split_nodes
    >>> sets = CoupleSets(*split_nodes(rectangle(3.0, 1.0, nx=3, ny=1)))
    >>> sets.n_sites, len(sets.candidates("x")), len(sets.candidates("y"))
    (8, 4, 0)
    >>> A = sets.averaging_operator("x")          # rows: candidate sets, columns: cells
    >>> A.shape, A.sum(axis=1).A1.tolist()
    ((4, 3), [1.0, 1.0, 1.0, 1.0])
    """

    def __init__(self, mesh: MeshT, tie=None, *, tolerance: float = 1e-6):
        if not isinstance(mesh, (Mesh, VolumeMesh)):
            raise InputError("couple_sets.mesh", type(mesh).__name__,
                             "an icrit.model.mesh.Mesh or an icrit.model.volume_mesh.VolumeMesh")
        self.mesh: MeshT = mesh
        n_nodes, n_cells, nen = mesh.n_nodes, mesh.n_cells, mesh.nodes_per_cell
        self._n_nodes = n_nodes
        points = mesh.points
        self._dim = points.shape[1]
        #: The release directions of this mesh: :data:`DIRECTIONS`, or :data:`DIRECTIONS_3D` in 3D.
        self.directions = DIRECTIONS if self._dim == 2 else DIRECTIONS_3D
        # Three side bits per axis: 6 fit a byte (2D), 9 need two.
        self._bits_type: type[np.unsignedinteger] = np.uint8 if self._dim == 2 else np.uint16

        # Node-cell incidences, with the side of each cell as seen from the node.
        self._inc_node = mesh.cells.ravel().copy()
        self._inc_cell = np.repeat(np.arange(n_cells, dtype=np.int64), nen)
        centroids = mesh.centroids()
        sizes = mesh.cell_sizes()
        cell_tol = 1e-9 * sizes[self._inc_cell]
        offset = centroids[self._inc_cell] - points[self._inc_node]
        # |offset| <= 1e-9 h counts as the positive side (see the module notes).
        self._inc_positive = offset >= -cell_tol[:, None]            # (n_inc, dim): x, y (, z)
        self._alive = np.ones(n_cells, dtype=bool)
        has_cells = np.zeros(n_nodes, dtype=bool)
        has_cells[self._inc_node] = True

        if tie is None:
            labels = np.arange(n_nodes, dtype=np.int64)
        else:
            labels = np.asarray(tie)
            if labels.shape != (n_nodes,) or not np.issubdtype(labels.dtype, np.integer):
                raise InputError("couple_sets.tie", labels.shape, f"one integer label per node ({n_nodes})")
            labels = labels.astype(np.int64)
        # Orphan nodes get labels of their own (negative, so they clash with nothing).
        labels = np.where(has_cells, labels, -1 - np.arange(n_nodes, dtype=np.int64))
        _, inverse = np.unique(labels, return_inverse=True)
        inverse = inverse.ravel()
        _, first = np.unique(inverse, return_index=True)             # smallest node per label
        self._tie = first[inverse].astype(np.int64)

        allowed = float(tolerance) * (float(sizes.min()) if len(sizes) else 1.0)
        # hypot over the coordinates: hypot(dx, dy) in 2D, hypot(hypot(dx, dy), dz) in 3D.
        gap = np.hypot.reduce(points - points[self._tie], axis=1) if n_nodes else np.zeros(0)
        if gap.size and gap.max() > allowed:
            bad = int(np.argmax(gap))
            raise InputError("couple_sets.tie",
                             f"node {bad} is {gap[bad]:.3g} from node {int(self._tie[bad])} of its set",
                             f"coincident nodes (within {allowed:.3g})")
        if n_cells:
            sites_of_cells = np.sort(self._tie[mesh.cells], axis=1)
            twice = np.any(sites_of_cells[:, 1:] == sites_of_cells[:, :-1], axis=1)
            if twice.any():
                raise InputError("couple_sets.tie", f"cell {int(np.flatnonzero(twice)[0])} has two nodes "
                                 "in one set", "the nodes of each cell in different sets")

        self._node_bits = np.zeros(n_nodes, dtype=self._bits_type)
        self._site_bits = np.zeros(n_nodes, dtype=self._bits_type)
        self._site_size = np.zeros(n_nodes, dtype=np.int64)
        self._update_node_bits(np.ones(len(self._inc_node), dtype=bool))
        self._update_sites(np.arange(n_nodes))
        #: Every change, in order (releases and kills).
        self.history: list[ReleaseRecord] = []
        self._version = 0
        self._cache: dict = {}                 # keyed by (what, ..., version)
        self._incidence: sp.csr_matrix | None = None   # live node-cell incidence (for set_means)
        # Indexes that no change of the sets invalidates (averaging_rows' starting groups).
        self._fixed: dict = {}
        self._neighbourhoods()

    @classmethod
    def from_mesh(cls, mesh: MeshT, tie=None, *, tolerance: float = 1e-6) -> CoupleSets[MeshT]:
        """Couple sets of ``mesh``; with ``tie=None`` every group of coincident nodes is tied.

        Nodes within ``tolerance × (shortest cell edge)`` of each other count as coincident.

        Examples
        --------
        >>> from icrit.model.mesh import rectangle
        >>> from icrit.model.meshing import split_nodes
        >>> mesh, tie = split_nodes(rectangle(1.0, 1.0, 2, 2))
        >>> bool((CoupleSets.from_mesh(mesh).tie == tie).all())
        True
        """
        if tie is None:
            sizes = mesh.cell_sizes()
            tie = coincident_tie(mesh.points, tolerance * (float(sizes.min()) if len(sizes) else 1.0))
        return cls(mesh, tie, tolerance=tolerance)

    # ------------------------------------------------------------------ internals
    def _update_node_bits(self, incidences: np.ndarray) -> None:
        """Recompute the side bits of the nodes touched by the ``incidences`` mask (live cells only)."""
        touched = np.zeros(self._n_nodes, dtype=bool)
        touched[self._inc_node[incidences]] = True
        nodes = np.flatnonzero(touched)
        use = touched[self._inc_node] & self._alive[self._inc_cell]
        inc_node = self._inc_node[use]
        bits = np.zeros(self._n_nodes, dtype=self._bits_type)
        for axis, name in enumerate("xyz"[:self._dim]):
            shift = _AXIS_SHIFT[name]
            positive = self._inc_positive[use, axis]
            has_neg = np.zeros(self._n_nodes, dtype=bool)
            has_pos = np.zeros(self._n_nodes, dtype=bool)
            has_neg[inc_node[~positive]] = True
            has_pos[inc_node[positive]] = True
            code = np.where(has_neg & has_pos, 4, np.where(has_neg, 1, np.where(has_pos, 2, 0)))
            bits |= (code << shift).astype(self._bits_type)
        self._node_bits[nodes] = bits[nodes]

    def _update_sites(self, nodes: np.ndarray) -> None:
        """Recompute size and side bits of the sets that ``nodes`` (all their members) belong to."""
        sites = self._tie[nodes]
        self._site_size[sites] = 0
        np.add.at(self._site_size, sites, 1)
        self._site_bits[sites] = 0
        np.bitwise_or.at(self._site_bits, sites, self._node_bits[nodes])

    def _can_mask(self, direction: str) -> np.ndarray:
        """Boolean mask over site ids (node indices): sets that can still split in ``direction``."""
        key = ("can", direction, self._version)
        if key not in self._cache:
            if direction == "both":
                mask = self._site_size >= 2
            else:
                bits = self._site_bits >> _AXIS_SHIFT[direction]
                # Both sides present and no node that straddles the line.
                mask = ((bits & 3) == 3) & ((bits & 4) == 0)
            self._cache[key] = mask
        return self._cache[key]

    def _check_sites(self, sites, field: str) -> np.ndarray:
        sites = np.unique(np.asarray(sites, dtype=np.int64).ravel())
        if sites.size and (sites.min() < 0 or sites.max() >= self._n_nodes
                           or np.any(self._tie[sites] != sites)):
            bad = sites[(sites < 0) | (sites >= self._n_nodes)]
            if not bad.size:
                bad = sites[self._tie[sites] != sites]
            raise InputError(field, int(bad[0]), "a current site id (a node n with tie[n] == n)")
        return sites

    def _records(self, old: np.ndarray, new: np.ndarray, direction: str) -> list[ReleaseRecord]:
        """One record per old site: the new sites its nodes went to."""
        pairs = np.sort(old * np.int64(self._n_nodes) + new)
        pairs = pairs[np.r_[True, pairs[1:] != pairs[:-1]]]
        old_p, new_p = pairs // self._n_nodes, pairs % self._n_nodes
        starts = np.flatnonzero(np.r_[True, old_p[1:] != old_p[:-1]])
        bounds = np.r_[starts, len(pairs)].tolist()
        new_list = new_p.tolist()
        positions = self.mesh.points[old_p[starts]].tolist()
        return [ReleaseRecord(site, tuple(new_list[a:b]), direction, tuple(p))
                for site, a, b, p in zip(old_p[starts].tolist(), bounds[:-1], bounds[1:], positions, strict=True)]

    def _changed(self, records: list[ReleaseRecord]) -> list[ReleaseRecord]:
        if records:
            self._bump()
            self.history.extend(records)
        return records

    def _bump(self) -> None:
        """The sets changed: a new version, and the cached masks and operators go."""
        self._version += 1
        self._cache.clear()

    # ------------------------------------------------------------------ queries
    @property
    def tie(self) -> np.ndarray:
        """Site of every node (a copy), shape (n_nodes,): valid as :attr:`Problem.tie`."""
        return self._tie.copy()

    @property
    def alive(self) -> np.ndarray:
        """Live-cell mask (a copy), shape (n_cells,)."""
        return self._alive.copy()

    @property
    def positions(self) -> np.ndarray:
        """Node positions (a read-only view of the mesh's points), shape (n_nodes, 2) or (n_nodes, 3)."""
        view = self.mesh.points.view()
        view.flags.writeable = False
        return view

    @property
    def version(self) -> int:
        """Counter that grows with every change of the sets (to tell when to rebuild)."""
        return self._version

    @property
    def n_sites(self) -> int:
        """Number of sets (sites)."""
        return int(np.count_nonzero(self._tie == np.arange(self._n_nodes)))

    def sites(self) -> np.ndarray:
        """All site ids, increasing."""
        return np.flatnonzero(self._tie == np.arange(self._n_nodes))

    def site_index(self) -> tuple[np.ndarray, np.ndarray]:
        """Compact numbering: ``(sites, index)`` with ``sites[index[n]] == tie[n]``."""
        sites = self.sites()
        return sites, np.searchsorted(sites, self._tie)

    def nodes_of(self, site: int) -> np.ndarray:
        """Nodes of the set ``site``, increasing."""
        site = int(self._check_sites([site], "couple_sets.site")[0])
        return np.flatnonzero(self._tie == site)

    def cells_of(self, site: int) -> np.ndarray:
        """Live cells around the set ``site`` (the cells of its nodes), increasing."""
        nodes = self.nodes_of(site)
        member = np.zeros(self._n_nodes, dtype=bool)
        member[nodes] = True
        use = member[self._inc_node] & self._alive[self._inc_cell]
        return np.unique(self._inc_cell[use])

    def position(self, site: int) -> np.ndarray:
        """Position of a site, shape (2,) or (3,)."""
        return self.mesh.points[int(self._check_sites([site], "couple_sets.site")[0])].copy()

    def can_split(self, sites, direction: str) -> np.ndarray:
        """For each given site (in the given order): can its set still split in ``direction``?"""
        direction = _direction(direction, self._dim)
        sites = np.asarray(sites, dtype=np.int64).ravel()
        self._check_sites(sites, "couple_sets.sites")
        return self._can_mask(direction)[sites]

    def splits_left(self, site: int) -> tuple:
        """The directions in which the set ``site`` can still split, e.g. ``("y", "both")``
        (in the order of :attr:`directions`)."""
        site = int(self._check_sites([site], "couple_sets.site")[0])
        return tuple(d for d in self.directions if self._can_mask(d)[site])

    def candidates(self, direction: str) -> np.ndarray:
        """Sites whose sets can still split in ``direction``, increasing."""
        direction = _direction(direction, self._dim)
        key = ("candidates", direction, self._version)
        if key not in self._cache:
            candidates = np.flatnonzero(self._can_mask(direction))
            candidates.flags.writeable = False         # shared with the cached operator's rows
            self._cache[key] = candidates
        return self._cache[key]

    def averaging_operator(self, direction: str) -> sp.csr_matrix:
        """Averaging of the live cells around each candidate set.

        Row ``i`` belongs to ``candidates(direction)[i]`` and holds ``1/k`` in the columns
        of the ``k`` live cells around that set, so ``A @ cell_values`` is the mean of a
        cell quantity over each set (σxx windows for ``"x"``, σyy for ``"y"``, σzz for ``"z"``). Built in
        O(n_nodes) numpy operations and cached until the sets change (see :attr:`version`).

        Returns
        -------
        scipy.sparse.csr_matrix
            Shape (n_candidates, n_cells).
        """
        direction = _direction(direction, self._dim)
        key = ("operator", direction, self._version)
        if key not in self._cache:
            candidates = self.candidates(direction)
            row_of_site = np.full(self._n_nodes, -1, dtype=np.int64)
            row_of_site[candidates] = np.arange(len(candidates))
            rows = row_of_site[self._tie[self._inc_node]]
            keep = (rows >= 0) & self._alive[self._inc_cell]
            rows, cols = rows[keep], self._inc_cell[keep]
            counts = np.bincount(rows, minlength=len(candidates))
            matrix = sp.csr_matrix((1.0 / counts[rows], (rows, cols)),
                                   shape=(len(candidates), self.mesh.n_cells))
            self._cache[key] = matrix
        return self._cache[key]

    def averaging_rows(self, direction: str, cells) -> tuple[np.ndarray, sp.csr_matrix]:
        """The rows of :meth:`averaging_operator` of the candidate sets that hold a node of ``cells``.

        Returns ``(sites, A)``: the candidate sites (``direction``) among the sets of the nodes
        of ``cells``, increasing, and their rows of the averaging operator, entry for entry
        (the same columns in the same order and the same ``1/k``, so ``A @ values`` equals the
        full operator's product on those rows bit for bit). The work is proportional to the
        cells given, not to the mesh: a set only ever loses nodes (releases, deaths), so its
        nodes are among the coincident nodes it started with, which are indexed once.

        A set's mean can reach a threshold only if one of its cells' values has: asking for
        the rows of the cells at or above it gives every set that can.

        Examples
        --------
        >>> from icrit.model.mesh import rectangle
        >>> from icrit.model.meshing import split_nodes
        >>> sets = CoupleSets(*split_nodes(rectangle(3.0, 1.0, nx=3, ny=1)))
        >>> sites, A = sets.averaging_rows("x", [0])
        >>> sites.tolist() == sets.candidates("x")[:2].tolist(), A.shape
        (True, (2, 3))
        """
        direction = _direction(direction, self._dim)
        cells = np.unique(np.asarray(cells, dtype=np.int64).ravel())
        n_cells = self.mesh.n_cells
        if cells.size and (cells[0] < 0 or cells[-1] >= n_cells):
            raise InputError("averaging_rows.cells", "cell index out of range", f"indices in [0, {n_cells})")
        sites = np.unique(self._tie[self.mesh.cells[cells].ravel()])
        sites = sites[self._can_mask(direction)[sites]]
        group_ptr, group_nodes, group_of, inc_ptr, inc_order = self._neighbourhoods()
        # The nodes of each set: its starting group's nodes still tied to it.
        groups = group_of[sites]
        member_row, members = _expand(group_ptr, groups)
        members = group_nodes[members]
        keep = self._tie[members] == sites[member_row]
        member_row, members = member_row[keep], members[keep]
        # Their live cells.
        inc_row, incidences = _expand(inc_ptr, members)
        incidences = inc_order[incidences]
        rows, cols = member_row[inc_row], self._inc_cell[incidences]
        live = self._alive[cols]
        rows, cols = rows[live], cols[live]
        counts = np.bincount(rows, minlength=len(sites))
        # Built as averaging_operator builds its matrix: the same canonical rows (sorted columns).
        matrix = sp.csr_matrix((1.0 / counts[rows], (rows, cols)), shape=(len(sites), n_cells))
        return sites, matrix

    def _neighbourhoods(self):
        """Fixed indexes for :meth:`averaging_rows`: the starting groups of coincident nodes
        (``group_ptr``, ``group_nodes``, ``group_of[node]``) and each node's incidences
        (``inc_ptr``, ``inc_order``), built when the sets are made."""
        if "neighbourhoods" not in self._fixed:
            # The groups are the starting sets, the coarsest the run ever has: sets only split and
            # lose nodes afterwards, and a restored state (set_state) is one of the same run.
            group_of = self._tie.copy()
            group_nodes = np.argsort(group_of, kind="stable")
            group_ptr = np.searchsorted(group_of[group_nodes], np.arange(self._n_nodes + 1))
            inc_order = np.argsort(self._inc_node, kind="stable")
            inc_ptr = np.searchsorted(self._inc_node[inc_order], np.arange(self._n_nodes + 1))
            self._fixed["neighbourhoods"] = (group_ptr, group_nodes, group_of, inc_ptr, inc_order)
        return self._fixed["neighbourhoods"]

    def set_means(self, cell_values, direction: str) -> np.ndarray:
        """Mean of a cell quantity over each candidate set, without building an operator.

        Equal to ``averaging_operator(direction) @ cell_values``, but computed from a
        fixed node-cell incidence matrix and a bincount over ``tie``: nothing to rebuild
        after releases, at a cost of O(n_nodes) per call. Prefer the cached operator when
        the sets change rarely and this when they change at most substeps.

        Parameters
        ----------
        cell_values : array_like, shape (n_cells,) or (n_cells, k)
        direction : {"x", "y", "z", "both", "all"}
            ``"z"`` on a VolumeMesh only.

        Returns
        -------
        numpy.ndarray, shape (n_candidates,) or (n_candidates, k)
            Row ``i`` belongs to ``candidates(direction)[i]``.
        """
        direction = _direction(direction, self._dim)
        values = np.asarray(cell_values, dtype=float)
        if values.shape[0] != self.mesh.n_cells:
            raise InputError("set_means.cell_values", values.shape, f"one row per cell ({self.mesh.n_cells})")
        if self._incidence is None:            # changes only when cells die
            live = self._alive[self._inc_cell]
            self._incidence = sp.csr_matrix(
                (np.ones(int(live.sum())), (self._inc_node[live], self._inc_cell[live])),
                shape=(self._n_nodes, self.mesh.n_cells))
        incidence = self._incidence
        key = ("counts", self._version)
        if key not in self._cache:
            self._cache[key] = np.bincount(self._tie, weights=np.diff(incidence.indptr), minlength=self._n_nodes)
        counts = self._cache[key]
        candidates = self.candidates(direction)
        node_sums = (incidence @ values).reshape(self._n_nodes, -1)
        means = np.empty((len(candidates), node_sums.shape[1]))
        for k in range(node_sums.shape[1]):
            means[:, k] = np.bincount(self._tie, weights=node_sums[:, k],
                                      minlength=self._n_nodes)[candidates] / counts[candidates]
        return means.reshape((len(candidates),) + values.shape[1:])

    def merge_nodal(self, values: np.ndarray, weights: np.ndarray) -> np.ndarray:
        """Weighted mean of a nodal quantity over each set, given back per node.

        With ``weights`` the nodal masses and ``values`` the velocities this is the
        momentum-conserving velocity of each set (what a tied set moves with).

        Parameters
        ----------
        values : array_like, shape (n_nodes,) or (n_nodes, k)
        weights : array_like, shape (n_nodes,), > 0 on each set

        Returns
        -------
        numpy.ndarray, same shape as ``values``
        """
        values = np.asarray(values, dtype=float)
        weights = np.asarray(weights, dtype=float)
        if weights.shape != (self._n_nodes,) or values.shape[0] != self._n_nodes:
            raise InputError("merge_nodal", (values.shape, weights.shape), f"arrays with {self._n_nodes} rows")
        flat = values.reshape(self._n_nodes, -1)
        total = np.bincount(self._tie, weights=weights, minlength=self._n_nodes)
        out = np.empty_like(flat)
        for k in range(flat.shape[1]):
            summed = np.bincount(self._tie, weights=weights * flat[:, k], minlength=self._n_nodes)
            out[:, k] = summed[self._tie] / total[self._tie]
        return out.reshape(values.shape)

    # ------------------------------------------------------------------ roll-back
    def state(self) -> dict:
        """A copy of everything releases and kills change, for roll-back and checkpoints.

        The history is copied whole (its records are immutable, so that is a list of
        references): a checkpoint restores the sets into a new instance, whose history
        would otherwise start empty.
        """
        return {"tie": self._tie.copy(), "alive": self._alive.copy(), "node_bits": self._node_bits.copy(),
                "site_bits": self._site_bits.copy(), "site_size": self._site_size.copy(),
                "history": list(self.history)}

    def set_state(self, state: dict) -> None:
        """Return to a state taken by :meth:`state` (later history records are dropped)."""
        self._tie = state["tie"].copy()
        self._alive = state["alive"].copy()
        self._node_bits = state["node_bits"].copy()
        self._site_bits = state["site_bits"].copy()
        self._site_size = state["site_size"].copy()
        self.history[:] = state["history"]
        self._bump()
        self._incidence = None

    # ------------------------------------------------------------------ changes
    def release(self, sites, direction: str) -> list[ReleaseRecord]:
        """Split the sets of ``sites`` in ``direction``.

        ``"x"`` separates the nodes whose cells lie left of the site from those on the
        right, ``"y"`` bottom from top, ``"z"`` (3D) below from above, ``"both"``/``"all"``
        takes every node apart. Sets that cannot split that way (already apart, a single
        node, a straddling node) are left alone. To split sets in two directions (into
        quarters in 3D) release them in one direction, then their parts in the other.

        Parameters
        ----------
        sites : array_like of int
            Current site ids.
        direction : {"x", "y", "z", "both", "all"}
            ``"z"`` on a VolumeMesh only.

        Returns
        -------
        list of ReleaseRecord
            One per set that actually changed, by increasing site.
        """
        direction = _direction(direction, self._dim)
        sites = self._check_sites(sites, "release.sites")
        sites = sites[self._can_mask(direction)[sites]]
        if not sites.size:
            return []
        selected = np.zeros(self._n_nodes, dtype=bool)
        selected[sites] = True
        nodes = np.flatnonzero(selected[self._tie])            # increasing
        old = self._tie[nodes]
        if direction == "both":
            new = nodes
        else:
            side = (self._node_bits[nodes] >> _AXIS_SHIFT[direction]) & 3   # 1 negative side, 2 positive
            # Nodes are increasing, so the first of each (set, side) group is its smallest node.
            _, first, inverse = np.unique(old * 4 + side, return_index=True, return_inverse=True)
            new = nodes[first][inverse.ravel()]
        self._tie[nodes] = new
        self._update_sites(nodes)
        return self._changed(self._records(old, new, direction))

    def kill(self, cells) -> np.ndarray:
        """Element death: mark ``cells`` dead; nodes left with no live cell get private sites.

        A set that loses nodes this way is recorded with direction ``"kill"`` in
        :attr:`history`; the other nodes of the set stay tied (under their smallest node
        if the old site's node died). Killing a dead cell again does nothing.

        Parameters
        ----------
        cells : array_like of int or bool mask

        Returns
        -------
        numpy.ndarray of bool
            The live-cell mask after the kill, shape (n_cells,).
        """
        n_cells = self.mesh.n_cells
        chosen = np.asarray(cells)
        if chosen.dtype == bool:
            if chosen.shape != (n_cells,):
                raise InputError("kill.cells", chosen.shape, f"a mask of shape ({n_cells},)")
            chosen = np.flatnonzero(chosen)
        chosen = np.unique(chosen.astype(np.int64).ravel())
        if chosen.size and (chosen.min() < 0 or chosen.max() >= n_cells):
            raise InputError("kill.cells", "cell index out of range", f"indices in [0, {n_cells})")
        chosen = chosen[self._alive[chosen]]
        if not chosen.size:
            return self._alive.copy()
        self._alive[chosen] = False
        dying = np.zeros(n_cells, dtype=bool)
        dying[chosen] = True
        self._update_node_bits(dying[self._inc_cell])
        touched_nodes = np.unique(self.mesh.cells[chosen].ravel())
        touched_sites = np.zeros(self._n_nodes, dtype=bool)
        touched_sites[self._tie[touched_nodes]] = True
        members = np.flatnonzero(touched_sites[self._tie])      # increasing
        old = self._tie[members]
        dead = np.zeros(self._n_nodes, dtype=bool)
        dead[self._inc_node[self._alive[self._inc_cell]]] = True
        dead = ~dead[members]                                  # no live cell left
        # Live members stay together under their smallest node; dead ones go alone.
        key = np.where(dead, -1 - members, old)
        _, first, inverse = np.unique(key, return_index=True, return_inverse=True)
        new = members[first][inverse.ravel()]
        self._tie[members] = new
        self._update_sites(members)
        changed = np.zeros(self._n_nodes, dtype=bool)
        changed[old[new != old]] = True
        keep = changed[old]
        records = self._records(old[keep], new[keep], "kill") if keep.any() else []
        # Side bits may have changed even where no tie did: the cached masks are stale.
        self._bump()
        self._incidence = None
        if records:
            self.history.extend(records)
        return self._alive.copy()
