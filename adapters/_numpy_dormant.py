"""Dormant cells of the numpy backend: the cells no disturbance has reached yet, left out of the substeps.

:mod:`icrit.adapters.numpy_backend` runs its kernel over the cells of its visit order; with
the option ``skip_dormant`` (on by default) that order holds the *active* cells only, and an
:class:`ActiveCells` grows them from the moving sites. This module holds that set, its numba
loops, and :func:`touch_masks`, the first/last-use masks of any visit order.

A cell whose sites are all at rest (u = v = a = 0 exactly, no load and no
prescribed motion on them) adds exactly zero force, strain energy and stress:
the kernel visits only the active cells (ascending). A disturbance travels at most one
cell layer per substep (a site's new acceleration depends only on the sites of its cells),
so every :data:`ACTIVE_MARGIN` = k substeps the active cells grow to every cell within
k + 1 layers of a moving site, one layer more than the next k substeps can
reach. The update is a breadth-first search from the sites that started moving
since the last one, over the band of covered sites still at rest; a site found
moving counts as moving for good, so the active cells only grow (a change of
topology or a restore finds them again from the state). Loaded and prescribed
sites count as moving from the start. Once every live cell is active the
tracking stops and the kernel runs exactly as without it.

The results are those of the full pass bit for bit (u, v, energies, stresses,
constraint forces; an acceleration may read −0.0 where the full pass visited a
site at rest and the skipping one did not, +0.0): a skipped cell would add +0
to every sum, and a moving site has all its cells active, so it keeps its first
and last cell and every sum meets the same non-zero terms in the same order.

*Rest is exact zero*, not a threshold, because the numerical precursor leaves
plenty to skip: it runs at one cell per substep, ahead of the physical front
(c_d Δt per substep, Courant number C = c_d Δt / h), and never underflows to
zero (at the extreme front it shrinks by about C² per substep down to the
smallest subnormal, 5e-324, where C² > 1/2 rounds it back up). So the active
front moves at exactly one cell per substep (measured: a plane wave from an edge,
and a wave from a corner, Q4 and T3), (1 − C) cells per substep ahead of the
wave: 10 % more cells than the wave has reached at C = 0.9, 0.1 % in a spall
strip at C = 0.999. A relative threshold would only save that band, and give up
bitwise equality. Measured on a 500 × 500 Q4 plate hit on an edge (criterion on,
one substep at a time): the substeps until the P wave has crossed it take about 0.65
of the time without skipping; ``icrit run spall --set mesh.target_cells=8000``
0.8 (CPU time); with every cell moving (``icrit bench``) the speed is unchanged.

Substep passes (:mod:`icrit.adapters._passes`): a pass's force can appear away from the
moving region (contact with a body at rest). After the passes of each substep, a site that
accelerates deeper than the substeps since the last update allow joins the moving sites
before the next substep (:meth:`ActiveCells.note_strays`). Skipping needs every pass to
declare ``supports_dormant_cells = True``: the pass computes its forces over
:attr:`~icrit.adapters._passes.StepperState.active_cells`, or only where sites move, and
expects ``rebuild()`` when they grow (it is called then); otherwise every cell is visited.
:meth:`~icrit.adapters.numpy_backend.NumpyBackend.critical_dt` is taken over all live
cells (the passes see all of them as active for their ``dt_factor()``).

Cost while tracking: the updates take 2–3 % of the kernel time while the front
moves; the site → cells lists, layers and flags hold about 30 bytes per cell,
freed when the tracking stops.
"""

from __future__ import annotations

import numba
import numpy as np

from icrit.discrete.dofs import DOF_LOADED

#: Substeps between two updates of the active cells (``skip_dormant``); the active cells reach
#: ACTIVE_MARGIN + 1 cell layers beyond the moving sites, the farthest a disturbance travels
#: (one layer per substep) before the next update.
ACTIVE_MARGIN = 8

# Layer of a site beyond the reach of the active cells (see _grow).
_UNREACHED = 255


# ======================================================================== kernels
@numba.njit(cache=True)
def touch_masks(order, cell_sites, n_sites, first, last, shared=None, ghost=None):
    """Bit ``node`` of first[e] / last[e]: cell e is the first / last in ``order`` to use that site.

    With ``shared`` (1 for the sites several chunks of a threaded pass use, see
    :mod:`icrit.adapters._numpy_chunks`), those sites get no first or last use and set bit
    ``node`` of ``ghost[e]`` instead.
    """
    nen = cell_sites.shape[1]
    seen = np.zeros(n_sites, dtype=np.uint8)
    first[:] = 0
    last[:] = 0
    for idx in range(order.shape[0]):
        e = order[idx]
        for node in range(nen):
            s = cell_sites[e, node]
            if shared is not None and shared[s]:
                ghost[e] |= np.uint8(1 << node)
            elif seen[s] == 0:
                seen[s] = 1
                first[e] |= np.uint8(1 << node)
    seen[:] = 0
    for idx in range(order.shape[0] - 1, -1, -1):
        e = order[idx]
        for node in range(nen - 1, -1, -1):
            s = cell_sites[e, node]
            if (shared is None or not shared[s]) and seen[s] == 0:
                seen[s] = 1
                last[e] |= np.uint8(1 << node)


@numba.njit(cache=True)
def _site_cells(live, cell_sites, ptr, cells_of_site):
    """Compressed lists of the live cells around each site: ``cells_of_site[ptr[s]:ptr[s + 1]]``."""
    nen = cell_sites.shape[1]
    n_sites = ptr.shape[0] - 1
    ptr[:] = 0
    for i in range(live.shape[0]):
        e = live[i]
        for node in range(nen):
            ptr[cell_sites[e, node] + 1] += 1
    for s in range(n_sites):
        ptr[s + 1] += ptr[s]
    fill = ptr[:-1].copy()
    for i in range(live.shape[0]):
        e = live[i]
        for node in range(nen):
            s = cell_sites[e, node]
            cells_of_site[fill[s]] = e
            fill[s] += 1


@numba.njit(cache=True)
def _grow(cell_sites, ptr, cells_of_site, code, u, v, a, margin, depth, cell_on, band, n_band, new_cells):
    """Add the cells within ``margin`` + 1 layers of the sites that started moving.

    A site moves if u, v or a is non-zero, or a load or a prescribed motion acts on it
    (``code``); once found moving it counts as moving for good (depth 0), so the active
    cells only grow. ``depth[s]`` is the layer of site s, its distance to the moving sites:
    L + 1 for a site of a layer-L cell (a cell with a site of depth L), :data:`_UNREACHED`
    beyond layer ``margin``. Only the sites of ``band[:n_band]`` (depth 1 .. margin + 1) are
    tested: the sites beyond are at rest, as the last call's margin covered every disturbance
    since. The distances are relaxed from the new moving sites only (a multi-source
    breadth-first search through the live cells around each site), and ``band`` is updated.
    Writes the cells switched on to ``new_cells``; returns (n_band, number of new cells).
    """
    nen = cell_sites.shape[1]
    queue = np.empty(depth.shape[0], dtype=np.int32)
    n_queue = 0
    kept = 0
    dim = u.shape[0] // depth.shape[0]          # dofs per site
    for i in range(n_band):
        s = band[i]
        moving = False
        for d in range(dim * s, dim * s + dim):
            if u[d] != 0.0 or v[d] != 0.0 or a[d] != 0.0 or code[d] == DOF_LOADED or code[d] >= 0:
                moving = True
        if moving:
            depth[s] = 0
            queue[n_queue] = s
            n_queue += 1
        elif depth[s] != _UNREACHED:
            band[kept] = s
            kept += 1
    n_band = kept
    n_new = 0
    begin, end = 0, n_queue
    layer = 0
    while layer <= margin and begin < end:
        for i in range(begin, end):
            s = queue[i]
            for p in range(ptr[s], ptr[s + 1]):
                e = cells_of_site[p]
                if cell_on[e] == 0:
                    cell_on[e] = 1
                    new_cells[n_new] = e
                    n_new += 1
                for node in range(nen):
                    t = cell_sites[e, node]
                    if depth[t] > layer + 1:
                        if depth[t] == _UNREACHED:
                            band[n_band] = t
                            n_band += 1
                        depth[t] = layer + 1
                        queue[n_queue] = t
                        n_queue += 1
        begin, end = end, n_queue
        layer += 1
    return n_band, n_new


@numba.njit(cache=True)
def _merge_sorted(old, new, out):
    """``out`` = the sorted union of two sorted arrays without common entries."""
    i = j = k = 0
    while i < old.shape[0] and j < new.shape[0]:
        if old[i] < new[j]:
            out[k] = old[i]
            i += 1
        else:
            out[k] = new[j]
            j += 1
        k += 1
    while i < old.shape[0]:
        out[k] = old[i]
        i += 1
        k += 1
    while j < new.shape[0]:
        out[k] = new[j]
        j += 1
        k += 1


@numba.njit(cache=True)
def _touch_masks_near(new_cells, cell_sites, ptr, cells_of_site, cell_on, first, last):
    """Update the first/last-use bits (:func:`touch_masks`) of the sites of ``new_cells``.

    The kernel visits the active cells in ascending order, so a site's first user is its
    active cell of smallest index (lowest node slot within it) and its last user the one of
    largest index (highest slot); only the sites of newly active cells can change.
    """
    nen = cell_sites.shape[1]
    for i in range(new_cells.shape[0]):
        for node_of_new in range(nen):
            s = cell_sites[new_cells[i], node_of_new]
            lo = -1
            hi = -1
            for p in range(ptr[s], ptr[s + 1]):
                e = cells_of_site[p]
                if cell_on[e] == 0:
                    continue
                for node in range(nen):
                    if cell_sites[e, node] == s:
                        first[e] &= np.uint8(~(1 << node) & 0xFF)
                        last[e] &= np.uint8(~(1 << node) & 0xFF)
                if lo < 0 or e < lo:
                    lo = e
                if e > hi:
                    hi = e
            for node in range(nen):
                if cell_sites[lo, node] == s:
                    first[lo] |= np.uint8(1 << node)
                    break
            for node in range(nen - 1, -1, -1):
                if cell_sites[hi, node] == s:
                    last[hi] |= np.uint8(1 << node)
                    break


@numba.njit(cache=True)
def _strays(a, depth, reach, band, n_band):
    """Sites deeper than ``reach`` layers that accelerate: forces the layers did not foresee
    (a substep pass acting away from the moving region, e.g. contact with a body at rest).

    Those beyond the band are appended to it, so that the next :func:`_grow` finds them;
    returns (their total number, the new band length).
    """
    count = 0
    dim = a.shape[0] // depth.shape[0]          # dofs per site
    for s in range(depth.shape[0]):
        accelerates = False
        for d in range(dim * s, dim * s + dim):
            if a[d] != 0.0:
                accelerates = True
        if depth[s] > reach and accelerates:
            count += 1
            if depth[s] == _UNREACHED:
                depth[s] = reach + 1
                band[n_band] = s
                n_band += 1
    return count, n_band


# ======================================================================== the active set
class ActiveCells:
    """The active cells of one run, grown from its moving sites (see the module notes).

    The backend owns the visit order and its first/last-use masks, and hands them, with the
    state, to :meth:`update`. This object holds what the growth needs: the live cells around
    each site, and per site its layer (distance in cells to the moving sites) and whether it
    is in the band still tested. While :attr:`tracking` is False (before :meth:`track`, and
    once every live cell is active) it holds no arrays and the backend visits every live cell.
    """

    def __init__(self):
        #: True while some live cells are dormant and the active ones grow.
        self.tracking = False
        #: Substep of the last update; the active cells cover :data:`ACTIVE_MARGIN` substeps from it.
        self.spread_step = 0
        self._full_scan = True
        self._free()

    def _free(self) -> None:
        self._site_ptr = self._cells_of_site = self._band = np.zeros(0, dtype=np.int32)
        self._depth = self._cell_on = np.zeros(0, dtype=np.uint8)
        self._n_band = 0

    def track(self, live: np.ndarray, cell_sites: np.ndarray, n_sites: int) -> None:
        """Track the active cells among the ``live`` cells (ascending) of this site numbering.

        Called at the start of a run and again after every change of topology: builds the
        live cells around each site and the layer, band and flag arrays of :func:`_grow`;
        the next :meth:`update` scans every site.
        """
        self.tracking = True
        self._site_ptr = np.zeros(n_sites + 1, dtype=np.int64)
        self._cells_of_site = np.empty(len(live) * cell_sites.shape[1], dtype=np.int32)
        _site_cells(live, cell_sites, self._site_ptr, self._cells_of_site)
        self._depth = np.full(n_sites, _UNREACHED, dtype=np.uint8)
        self._band = np.empty(n_sites, dtype=np.int32)
        self._n_band = 0
        self._cell_on = np.zeros(cell_sites.shape[0], dtype=np.uint8)
        self._full_scan = True

    def stop(self) -> None:
        """Every live cell is active (or the run starts again): no more updates; frees the arrays."""
        self.tracking = False
        self._free()

    def rescan(self) -> None:
        """The state may have changed anywhere (a restore): the next :meth:`update` scans every site."""
        self._full_scan = True

    def due(self, step_index: int) -> bool:
        """True if the active cells no longer cover substep ``step_index`` + 1: update them first."""
        return step_index - self.spread_step >= ACTIVE_MARGIN

    def substeps_left(self, step_index: int) -> int:
        """Substeps after ``step_index`` that the active cells still cover."""
        return self.spread_step + ACTIVE_MARGIN - step_index

    def update(self, step_index, live, cell_sites, code, u, v, a, order, first, last):
        """Grow the active cells to every cell within ACTIVE_MARGIN + 1 layers of a moving site,
        valid for the ACTIVE_MARGIN substeps after ``step_index``.

        After a full scan (start, a change of topology, a restore) the active cells are found
        from scratch; otherwise only the band of covered sites at rest is tested and the cells
        around the sites that started moving are added.

        Parameters
        ----------
        step_index : int
            The substep of the state ``u``, ``v``, ``a``.
        live, cell_sites, code, u, v, a : numpy.ndarray
            The backend's live cells (ascending), site of each node of each cell, dof codes
            and state.
        order : numpy.ndarray
            The active cells of the last update (ascending), the kernel's visit order.
        first, last : numpy.ndarray
            The first/last-use masks of ``order`` (:func:`touch_masks`), updated in place for
            the order returned.

        Returns
        -------
        numpy.ndarray or None
            The new visit order, ``live`` itself once every live cell is active (then the
            tracking stops); None if the active cells did not change.
        """
        full = self._full_scan
        if full:
            self._depth[:] = _UNREACHED
            self._cell_on[:] = 0
            self._band[:] = np.arange(len(self._depth), dtype=np.int32)
            self._n_band = len(self._depth)
        new_cells = np.empty(len(live), dtype=np.int32)
        self._n_band, n_new = _grow(cell_sites, self._site_ptr, self._cells_of_site, code, u, v, a,
                                    ACTIVE_MARGIN, self._depth, self._cell_on, self._band, self._n_band, new_cells)
        self._full_scan = False
        self.spread_step = step_index
        if not full and n_new == 0:
            return None
        new_cells = np.sort(new_cells[:n_new])
        n_sites = len(self._depth)
        if full:
            grown = new_cells
        else:
            grown = np.empty(len(order) + n_new, dtype=np.int32)
            _merge_sorted(order, new_cells, grown)
        if len(grown) == len(live):
            self.stop()
            touch_masks(live, cell_sites, n_sites, first, last)
            return live
        if full:
            touch_masks(grown, cell_sites, n_sites, first, last)
        else:
            _touch_masks_near(new_cells, cell_sites, self._site_ptr, self._cells_of_site, self._cell_on,
                              first, last)
        return grown

    def note_strays(self, a: np.ndarray, reach: int) -> int:
        """Count the sites deeper than ``reach`` layers that accelerate (:func:`_strays`), and
        put those beyond the band into it, so that the next :meth:`update` finds them.

        ``reach`` is the number of layers a disturbance can have crossed since the last update:
        the substeps since it (1 after an evaluation of the state).
        """
        count, self._n_band = _strays(a, self._depth, reach, self._band, self._n_band)
        return count
