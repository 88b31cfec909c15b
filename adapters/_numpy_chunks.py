"""How the threaded stepping kernel of the numpy backend splits a pass over the cells.

The serial kernel (:mod:`icrit.adapters._numpy_kernel`) moves a site when the first cell of
the pass that uses it is reached and finishes it after the last one, so every site is read
and written by one loop. The threaded kernel cuts the cells it visits (``order``) into
contiguous chunks of equal size, one per thread, and runs that loop on each chunk at once.
Most sites belong to the cells of one chunk only, and that chunk moves and finishes them as
the serial loop does (first and last use *within the chunk*). The few sites on the seams
between chunks, shared by two or more, would be written by two threads at once: they are
moved before the chunks run, each chunk adds its forces on them to its own row of a small
ghost array, and after the chunks the rows are summed into the force and the sites finish.

No address is then written by two threads, and the result does not depend on how the
threads are scheduled. It differs from the serial kernel's in the last bits only: the
force on a seam site is summed chunk by chunk rather than cell by cell, and the energies are
summed per chunk.

A cell order from :mod:`icrit.adapters._numpy_dormant` (ascending cell numbers) keeps
neighbouring cells together, so the seams are short: a structured mesh of n cells cut into
two has about √n shared sites.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

from icrit.adapters._numpy_dormant import touch_masks


@dataclass(frozen=True)
class ChunkPlan:
    """The chunks of one cell order and what the threaded kernel needs to run them."""

    #: The cell order the plan was made for (not copied: the backend replaces its order, never
    #: writes into it).
    order: np.ndarray
    #: The cell-site table the plan was made for (same rule).
    cell_sites: np.ndarray
    #: Chunk t is ``order[bounds[t]:bounds[t + 1]]``, int64 (n_chunks + 1,).
    bounds: np.ndarray
    #: Bit ``node`` of first[e] / last[e]: cell e is the first / last of its chunk to use that
    #: site, for the sites of one chunk only, uint8 (n_cells,).
    first: np.ndarray
    last: np.ndarray
    #: Bit ``node`` of ghost[e]: that site of cell e is shared by several chunks, uint8 (n_cells,).
    ghost: np.ndarray
    #: The shared sites, int32 (n_shared,).
    shared_sites: np.ndarray
    #: Row of each site among the shared ones, -1 for the others, int32 (n_sites,).
    ghost_slot: np.ndarray
    #: Each chunk's forces on the shared sites, (n_chunks, dim n_shared), the state's precision.
    ghost_f: np.ndarray
    #: Each chunk's energy sums, float64 (n_chunks, 10).
    parts: np.ndarray

    @property
    def n_chunks(self) -> int:
        return len(self.bounds) - 1

    def made_for(self, order: np.ndarray, cell_sites: np.ndarray) -> bool:
        """True if this plan is the one of ``order`` and ``cell_sites`` (the same arrays)."""
        return self.order is order and self.cell_sites is cell_sites


def chunk_plan(order: np.ndarray, cell_sites: np.ndarray, n_sites: int, dim: int, n_chunks: int,
               dtype) -> ChunkPlan:
    """The plan of ``n_chunks`` chunks of ``order`` (fewer if there are fewer cells).

    Parameters
    ----------
    order : numpy.ndarray
        The cells a pass visits, int32.
    cell_sites : numpy.ndarray
        Site of each node of each cell, int32 (n_cells, nen).
    n_sites : int
        Number of sites.
    dim : int
        Dofs per site (2 plane, 3 solid).
    n_chunks : int
        Chunks wanted (>= 1): the kernel's threads.
    dtype : numpy dtype
        Precision of the state.

    Examples
    --------
    >>> import numpy as np
    >>> cells = np.array([[0, 1, 4, 3], [1, 2, 5, 4]], dtype=np.int32)   # two quads side by side
    >>> plan = chunk_plan(np.arange(2, dtype=np.int32), cells, 6, 2, 2, np.float64)
    >>> plan.bounds.tolist(), plan.shared_sites.tolist()
    ([0, 1, 2], [1, 4])
    >>> plan.ghost.tolist(), plan.first.tolist()    # cell 0 shares its nodes 1, 2; cell 1 its 0, 3
    ([6, 9], [9, 6])
    """
    n_cells = cell_sites.shape[0]
    n_chunks = max(1, min(int(n_chunks), len(order)))
    bounds = np.linspace(0, len(order), n_chunks + 1).round().astype(np.int64)
    shared = np.zeros(n_sites, dtype=np.uint8)
    first = np.zeros(n_cells, dtype=np.uint8)
    last = np.zeros(n_cells, dtype=np.uint8)
    ghost = np.zeros(n_cells, dtype=np.uint8)
    _mark_shared(order, bounds, cell_sites, shared)
    # A site of one chunk only is first and last used within it: the pass's masks are the chunks'.
    touch_masks(order, cell_sites, n_sites, first, last, shared, ghost)
    shared_sites = np.flatnonzero(shared).astype(np.int32)
    ghost_slot = np.full(n_sites, -1, dtype=np.int32)
    ghost_slot[shared_sites] = np.arange(len(shared_sites), dtype=np.int32)
    return ChunkPlan(order=order, cell_sites=cell_sites, bounds=bounds, first=first, last=last, ghost=ghost,
                     shared_sites=shared_sites, ghost_slot=ghost_slot,
                     ghost_f=np.zeros((n_chunks, dim * len(shared_sites)), dtype=dtype),
                     parts=np.zeros((n_chunks, 10)))


# The plan is made again whenever the visited cells or the sites change (every few substeps while
# the waves spread, at every release): one pass over the cells, no sort.
@numba.njit(cache=True)
def _mark_shared(order, bounds, cell_sites, shared):
    """shared[s] = 1 for the sites that cells of two or more chunks use."""
    owner = np.full(shared.shape[0], -1, dtype=np.int64)
    for t in range(bounds.shape[0] - 1):
        for idx in range(bounds[t], bounds[t + 1]):
            e = order[idx]
            for node in range(cell_sites.shape[1]):
                s = cell_sites[e, node]
                if owner[s] == -1:
                    owner[s] = t
                elif owner[s] != t:
                    shared[s] = 1

