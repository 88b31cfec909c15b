"""The history arrays of an incubation-time window: one column per quantity, dense or sparse.

:class:`HistoryColumns` holds, per quantity with a history, the ring of block integrals
and block-start samples, the open-block accumulator and the window sum (the symbols of
:class:`~icrit.criterion.window.IncubationWindow`). A dense store has a column for every
quantity, column k for quantity k. A sparse store has columns only for the quantities
whose samples have not all been exactly zero: column k is quantity ``index[k]``, a
quantity gets its column, zero-filled, at its first non-zero sample (:meth:`HistoryColumns.admit`),
and once every quantity has one the store turns dense, its columns put in quantity order.

Examples
--------
>>> import numpy as np
>>> store = HistoryColumns(n=4, slots=3, exact=True, sparse=True)
>>> store.n_live
0
>>> store.admit(np.array([0.0, 2.0, 0.0, -1.0]))
>>> store.n_live, store.index[:store.n_live].tolist()
(2, [1, 3])
>>> store.columns_of(np.array([0, 3])).tolist()       # quantity 0 has no column
[1]
"""

from __future__ import annotations

import numpy as np

from icrit.criterion.kernels import admit_new, count_new

__all__ = ["HistoryColumns", "GROWTH_CHUNK", "NO_INDEX"]

#: Smallest growth, in quantities, of the history of a sparse window (it grows by a
#: quarter of its size at least, so that n admissions cost O(n) copies in all).
GROWTH_CHUNK = 4096

#: The column map of a dense store (column k is quantity k): not stored.
NO_INDEX = np.zeros(0, dtype=np.int64)


class HistoryColumns:
    """The per-quantity history arrays of a window of ``n`` quantities.

    Parameters
    ----------
    n : int
        Number of quantities.
    slots : int
        Slots of the ring (blocks per window + 1).
    exact : bool
        Exact mode (one substep per block): a block integral is Δt (q_L + q_R)/2 and the
        open block is always empty, so neither integrals nor accumulator are kept.
    sparse : bool
        Keep columns only for the quantities with a history.

    Attributes
    ----------
    block_integral, block_start : ndarray, shape (slots, columns)
        Ring of block integrals (shape (0, columns) in exact mode) and block-start samples.
    acc, total : ndarray, shape (columns,)
        Open-block accumulator (empty in exact mode) and window sum.
    index : ndarray of int64
        Quantity of each column of a sparse store (:data:`NO_INDEX` when dense).
    n_live : int
        Number of quantities with a column.
    has_history : ndarray of uint8 or None
        1 for a quantity with a column (sparse store), None when dense.
    sparse : bool
        True while some quantities hold no history.
    """

    def __init__(self, n: int, slots: int, exact: bool, sparse: bool, ring_dtype=np.float64):
        self.n = int(n)
        self.slots = int(slots)
        self.exact = bool(exact)
        #: Precision of the rings (block integrals, block-start samples); acc and total stay float64.
        self.ring_dtype = np.dtype(ring_dtype)
        #: Whether a reset starts a sparse store (the store turns dense once all are admitted).
        self.sparse_wanted = bool(sparse)
        self.sparse = False
        self.index = NO_INDEX
        self.n_live = self.n
        self.has_history: np.ndarray | None = None
        if self.sparse_wanted:
            self.make_sparse()
        else:
            self.allocate(self.n)

    @property
    def arrays(self) -> tuple:
        """(block_integral, block_start, acc, total)."""
        return self.block_integral, self.block_start, self.acc, self.total

    @property
    def nbytes(self) -> int:
        """Bytes held by the arrays (with the column map and the history flags)."""
        flags = self.has_history if self.has_history is not None else NO_INDEX
        return int(sum(a.nbytes for a in self.arrays + (self.index, flags)))

    def allocate(self, columns: int) -> None:
        """Zeroed history arrays with ``columns`` columns."""
        self.block_integral = np.zeros((0 if self.exact else self.slots, columns), dtype=self.ring_dtype)
        self.block_start = np.zeros((self.slots, columns), dtype=self.ring_dtype)
        self.acc = np.zeros(0 if self.exact else columns)
        self.total = np.zeros(columns)

    def clear(self) -> None:
        """No history at all: zeros (dense), no columns (sparse)."""
        if self.sparse_wanted:
            self.make_sparse()
        else:
            for a in self.arrays:
                a.fill(0.0)

    def make_sparse(self) -> None:
        """No quantity has a history (a sparse window at its reset)."""
        if not self.sparse or self.total.size > GROWTH_CHUNK:
            self.allocate(0)
            self.index = np.zeros(0, dtype=np.int64)
        else:
            for a in self.arrays:
                a.fill(0.0)
        self.sparse = True
        self.n_live = 0
        self.has_history = np.zeros(self.n, dtype=np.uint8)

    def admit(self, q: np.ndarray) -> None:
        """Columns for the quantities whose first non-zero sample is ``q``."""
        new = count_new(q, self.has_history)
        if new == 0:
            return
        need = self.n_live + new
        if need > self.total.size:
            self.grow(need)
        admit_new(q, self.has_history, self.index, self.n_live)
        self.n_live = need
        if need == self.n:
            self.make_dense()

    def grow(self, need: int) -> None:
        """Room for ``need`` columns at least (by :data:`GROWTH_CHUNK` or a quarter of the size)."""
        size = self.total.size
        columns = min(self.n, max(need, size + max(GROWTH_CHUNK, size // 4)))
        old = self.arrays
        self.allocate(columns)
        live = self.n_live
        self.block_integral[:, :live] = old[0][:, :live]
        self.block_start[:, :live] = old[1][:, :live]
        self.acc[:live] = old[2][:live]
        self.total[:live] = old[3][:live]
        index = np.empty(columns, dtype=np.int64)
        index[:live] = self.index[:live]
        self.index = index

    def make_dense(self) -> None:
        """Every quantity has a history: columns in quantity order, the dense kernels from now on."""
        quantities = self.index[:self.n]
        old = self.arrays
        self.allocate(self.n)
        self.block_integral[:, quantities] = old[0][:, :self.n]
        self.block_start[:, quantities] = old[1][:, :self.n]
        if self.acc.size:
            self.acc[quantities] = old[2][:self.n]
        self.total[quantities] = old[3][:self.n]
        self._dense_flags()

    def _dense_flags(self) -> None:
        self.sparse = False
        self.index = NO_INDEX
        self.n_live = self.n
        self.has_history = None

    def columns_of(self, quantities: np.ndarray) -> np.ndarray:
        """Columns of those ``quantities`` that have a history."""
        if not self.sparse:
            return quantities
        column = np.full(self.n, -1, dtype=np.int64)
        column[self.index[:self.n_live]] = np.arange(self.n_live)
        found = column[quantities]
        return found[found >= 0]

    def live(self, q: np.ndarray):
        """(columns, the samples of ``q`` in column order) of the quantities with a history."""
        if self.sparse:
            return slice(0, self.n_live), q[self.index[:self.n_live]]
        return slice(None), q

    def zero(self, quantities: np.ndarray) -> None:
        """Zero the history of ``quantities`` (those without a column have none)."""
        columns = self.columns_of(quantities)
        self.block_integral[:, columns] = 0.0
        self.block_start[:, columns] = 0.0
        if self.acc.size:
            self.acc[columns] = 0.0
        self.total[columns] = 0.0

    def copy(self) -> tuple:
        """Copies (block_integral, block_start, acc, total, quantities) of the kept columns;
        ``quantities`` is None for a dense store (column i is quantity i)."""
        if not self.sparse:
            return tuple(a.copy() for a in self.arrays) + (None,)
        live = self.n_live
        return (self.block_integral[:, :live].copy(), self.block_start[:, :live].copy(),
                self.acc[:live].copy(), self.total[:live].copy(), self.index[:live].copy())

    def restore(self, block_integral, block_start, acc, total, quantities) -> None:
        """Put back a :meth:`copy` (of a store of the same n, slots and mode).

        A dense copy makes the store dense (a dense store does not reallocate). A sparse copy
        makes a sparse store hold exactly its columns (those beyond stay zero for quantities
        admitted later), and a dense store its quantities' columns, the others zero.
        """
        if quantities is None:
            if self.sparse:
                self.allocate(self.n)
                self._dense_flags()
            for target, source in zip(self.arrays, (block_integral, block_start, acc, total), strict=True):
                np.copyto(target, source)
            return
        live = len(quantities)
        if self.sparse_wanted:
            if not self.sparse or self.total.size < live:
                self.allocate(live)
                self.index = np.empty(live, dtype=np.int64)
            else:
                for a in self.arrays:
                    a[..., live:] = 0.0
            self.sparse = True
            self.n_live = live
            self.index[:live] = quantities
            self.has_history = np.zeros(self.n, dtype=np.uint8)
            self.has_history[quantities] = 1
            columns = slice(0, live)
        else:
            for a in self.arrays:
                a.fill(0.0)
            columns = quantities
        self.block_integral[:, columns] = block_integral
        self.block_start[:, columns] = block_start
        if self.acc.size:
            self.acc[columns] = acc
        self.total[columns] = total
