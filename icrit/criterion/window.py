"""The incubation-time windows of the Petrov–Morozov criterion.

Every form of the criterion averages a load history over the incubation time
τ and compares the average with a quasistatic constant::

    (1/τ) ∫_{t-τ}^{t} (1/d) ∫_{x}^{x+d} σ(x',t') dx' dt'  ≥  σc    form (1), "space-time"
    (1/τ) ∫_{t-τ}^{t} K_I(t') dt'                      ≥  K_IC  form (3), "stress-intensity"
    (1/τ) ∫_{t-τ}^{t} σ_ii(t') dt'                      ≥  σc    form (5), "element"

:class:`IncubationWindow` keeps the time average W(t_n) for many quantities at
once, one substep at a time, in fixed memory. :class:`ElementStressWindow`
(form 5) and :class:`CrackTipWindow` (form 3) are thin wrappers that shape the
quantities; :func:`ahead_average` is the space average of form (1), whose
result is then fed to an :class:`IncubationWindow` with threshold σc.

The window is built from :class:`~icrit.criterion.blocks.BlockLayout` (the blocks and the
trailing edge, the error bound), :class:`~icrit.criterion.columns.HistoryColumns` (the
per-quantity arrays, dense or sparse) and the compiled loops of
:mod:`~icrit.criterion.kernels`; the closed forms it reproduces are in
:mod:`~icrit.criterion.closed_forms`.

Examples
--------
A constant sample from t = 0 on (a jump from 0): W rises linearly to it over τ.

>>> import numpy as np
>>> w = IncubationWindow(1, tau=1.0, dt=0.25)
>>> w.reset(np.array([2.0]))
>>> for _ in range(2):
...     w.push(np.array([2.0]))
>>> float(w.value[0]), w.time
(1.0, 0.5)
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from icrit.criterion.blocks import DEFAULT_MAX_BLOCKS, BlockLayout, positive
from icrit.criterion.columns import HistoryColumns
from icrit.criterion.kernels import DENSE_KERNELS, SPARSE_KERNELS, count_crossings, fill_crossings, resum
from icrit.errors import InputError

__all__ = [
    "IncubationWindow",
    "WindowState",
    "ElementStressWindow",
    "CrackTipWindow",
    "ahead_average",
]

#: The window sum is recomputed from the ring after (a whole number of ring
#: wraps of) at least this many completed blocks; between two re-sums it
#: carries at most 2·_RESUM_BLOCKS roundings, about 1e-13 relative.
_RESUM_BLOCKS = 256

#: Precisions of a window's rings (``ring_precision``): float32 halves the history's memory;
#: the sums and W stay float64, and the window sum adds each ring entry as the ring keeps it.
RING_PRECISIONS = {"float64": np.float64, "float32": np.float32}


# ----------------------------------------------------------------------- state
@dataclass(frozen=True)
class WindowState:
    """A full copy of an :class:`IncubationWindow`, for roll-back.

    Made by :meth:`IncubationWindow.state`, restored by
    :meth:`IncubationWindow.set_state` on a window of the same configuration.
    The per-quantity arrays have one column per quantity (n), or, for a sparse
    window, one per quantity with a history, in the order of ``quantities``.
    """

    #: (n, tau, dt, block_size, n_slots) of the window the state was taken from.
    config: tuple
    #: Number of substeps pushed since the reset.
    step: int
    #: Index of the block holding the trailing edge t - τ (negative before t = τ).
    edge_block: int
    #: Ring of block integrals ∫ q dt, shape (n_slots, columns).
    block_integral: np.ndarray
    #: Ring of samples q at the start of each block, shape (n_slots, columns).
    block_start: np.ndarray
    #: Trapezoid accumulator of the open block, shape (columns,).
    acc: np.ndarray
    #: Sum of the completed blocks that touch the window, shape (columns,).
    total: np.ndarray
    #: W at the current substep, shape (columns,).
    value: np.ndarray
    #: W at the previous substep, shape (columns,).
    previous_value: np.ndarray
    #: The quantity of each column (a sparse window), or None: column i is quantity i.
    quantities: np.ndarray | None = None


# ---------------------------------------------------------------------- window
class IncubationWindow:
    r"""Running incubation-time average of n piecewise-linear histories.

    Keeps, for i = 0..n-1,

    .. math:: W_i(t_n) = \frac{1}{\tau} \int_{\max(0, t_n-\tau)}^{t_n} q_i(t')\,dt'

    where q_i is sampled at the substeps t_k = kΔt and linear in between.
    The history is zero before t = 0 (a jump from 0 to q(0) at t = 0 is
    allowed), so W(0) = 0 and W rises from there. Compression (q < 0) counts
    with its sign.

    Parameters
    ----------
    n : int
        Number of quantities (>= 1).
    tau : float
        Incubation time τ in s (> 0).
    dt : float
        Substep Δt in s (> 0). Δt need not divide τ; m = τ/Δt may be below 1.
    max_blocks : int, optional
        Cap on the number R of stored blocks per window (>= 2, default
        :data:`~icrit.criterion.blocks.DEFAULT_MAX_BLOCKS`; a case's ``numerics.max_blocks``).
    sparse : bool, optional
        Keep a history only for the quantities whose samples have not all been
        exactly zero (default False: every quantity has one from the start).
    ring_precision : {"float64", "float32"}, optional
        Precision of the rings of block integrals and block-start samples (default
        float64). float32 halves the history's memory; W and the sums stay float64 and
        the window sum takes each entry as the ring keeps it, so the difference from
        float64 is the rounding of the entries in the current window, without drift:
        1.2-1.5e-8 of the largest sample measured (tests/test_window_precision.py),
        against the window's own error bound of ~0.5 % of σc at 32 blocks.

    Notes
    -----
    **Blocks.** The history is cut into blocks of b substeps, block j covering
    [j h, (j+1) h] with h = bΔt. b is the smallest block size giving
    R = ceil(m / b) <= ``max_blocks`` blocks per window, i.e.
    b = max(1, ceil(m / max_blocks)); b = 1 whenever m <= ``max_blocks``
    (:class:`~icrit.criterion.blocks.BlockLayout`, :attr:`layout`).
    A ring of R + 1 slots keeps, per block, its exact integral B_j (trapezoid
    sum of its substeps) and the sample q(j h) at its start. The open block is
    accumulated exactly, the completed blocks inside the window are summed
    exactly, and only the oldest block, the one holding the trailing edge
    t_n - τ, needs its interior: the history there is replaced by the
    quadratic Q that matches the two boundary samples q_L, q_R and the
    integral B. With σ = (trailing edge - block start)/h, the part of the block
    before the edge is

    .. math:: \int_0^{\sigma h} Q = \sigma(1-\sigma)^2\,h q_L
              - \sigma^2(1-\sigma)\,h q_R + (3\sigma^2 - 2\sigma^3)\,B,

    which is subtracted from the sum. For b = 1 the history inside a block is
    one linear piece, Q equals it, and W is exact to round-off, including the
    part-substep at the trailing edge.

    **Error bound (b > 1).** The error of the part before the edge is a linear
    functional of q' (q_L drops out):
    E(σ) = h ∫_0^h k_σ(y/h) q'(y) dy with
    k_σ(η) = (σ-η)_+ - (2-3η)σ² - (2η-1)σ³. For |q'| <= D,
    |E| <= D h² ∫_0^1 |k_σ(η)| dη, and the largest value of that integral over
    σ is 1/16, reached at σ = 1/2 (k_{1/2} is piecewise linear with zeros at
    1/4 and 3/4, two pairs of triangles of area 1/64 each). Hence

    .. math:: |W_{computed} - W_{exact}| \le \frac{D h^2}{16\,\tau}
              = \frac{D\,b^2 \Delta t^2}{16\,\tau},

    sharp: the history with q' = +D, -D, +D on the quarters [0, h/4],
    [h/4, 3h/4], [3h/4, h] of the oldest block reaches it. D is the largest
    |dq/dt| of the piecewise-linear history in that block, i.e.
    max |q_k - q_{k-1}| / Δt. In terms of the variation V of q within the
    block the same kernel gives |ΔW| <= (h/τ) · max|k| · V with
    max|k| = 4/27 (at σ = 1/3, η = 0 and σ = 2/3, η = 1), whatever the rate: a
    jump of J costs at most (4/27)(h/τ) J, 0.46 % of J with 32 blocks. For smooth
    histories the error is of higher order (O(h⁴ max|d³q/dt³|) from the
    quadratic, plus O(h Δt² max|d²q/dt²|) from the substep sampling), far
    below the bound. See :meth:`error_bound` and
    :meth:`~icrit.criterion.blocks.BlockLayout.variation_bound`.

    **Memory.** Per quantity, all float64: the R + 1 block integrals and R + 1
    block-start samples of the ring, the open-block accumulator, the window
    sum and the current and previous W, i.e. 8 (2 R + 6) bytes: 560 bytes for
    the default R = 32 (1.12 GB for n = 2·10⁶). In exact mode (b = 1) the
    integrals and the accumulator are not kept: 8 (R + 4) bytes. See
    :attr:`nbytes_per_quantity`.

    **Sparse histories.** A quantity whose samples have all been exactly 0
    has W = 0 exactly and a history of zeros. A sparse window stores none: it
    holds only W (16 bytes per quantity, zero for these) and gives a quantity
    its ring columns, zero-filled, at its first non-zero sample, before that
    sample is pushed; from there on its arithmetic is that of a dense window,
    so W is the same to the last bit (a sample −0.0 counts as zero; the dense
    history would differ only in the sign of zeros). The columns grow in chunks
    (:data:`~icrit.criterion.columns.GROWTH_CHUNK` quantities, or a quarter of the
    kept ones); once every quantity has a history the window turns dense, its
    columns put in quantity order (:class:`~icrit.criterion.columns.HistoryColumns`).
    Each push first scans the samples for new non-zeros (one read per quantity).
    :attr:`nbytes` is the memory held, :attr:`n_with_history` the number of
    quantities with a history.

    **Drift.** The window sum is updated by adding each completed block and
    subtracting each block that leaves; after every whole number of ring
    wraps spanning at least 256 blocks it is re-summed from the ring, so the
    round-off never exceeds that of about 512 additions (~1e-13 relative)
    however long the run.

    **Cost.** One pass over 8 float64 streams per push in block mode (about
    9 in exact mode) and no allocation;
    arrays returned by :attr:`value` and :attr:`previous_value` are read-only
    views valid until the next push or reset (copy them to keep them).
    Non-finite samples are not checked for; they spoil W until they have left
    the window and the window sum has been re-summed.

    Examples
    --------
    >>> import numpy as np
    >>> w = IncubationWindow(2, tau=1.0, dt=0.25)
    >>> w.reset(np.array([1.0, -2.0]))
    >>> for _ in range(8):
    ...     w.push(np.array([1.0, -2.0]))
    >>> w.value.tolist(), w.time
    ([1.0, -2.0], 2.0)
    >>> w.block_size, w.n_blocks, w.nbytes_per_quantity
    (1, 4, 64)
    """

    def __init__(self, n: int, tau: float, dt: float, max_blocks: int = DEFAULT_MAX_BLOCKS,
                 sparse: bool = False, ring_precision: str = "float64"):
        if not (isinstance(n, (int, np.integer)) and n >= 1):
            raise InputError("window.n", n, "an integer >= 1")
        if ring_precision not in RING_PRECISIONS:
            raise InputError("window.ring_precision", ring_precision, " or ".join(map(repr, RING_PRECISIONS)))
        #: How the history is cut into blocks (and what that costs in accuracy).
        self.layout = BlockLayout(tau, dt, max_blocks)
        self._tau = self.layout.tau
        self._dt = self.layout.dt
        self._n = int(n)
        self._b = self.layout.block_size
        self._slots = self.layout.slots
        self._h = self.layout.h
        self._columns = HistoryColumns(self._n, self._slots, self.layout.exact, sparse,
                                       RING_PRECISIONS[ring_precision])
        self._w = np.zeros((2, self._n))
        self._cur = 0
        self._resum_slots = np.zeros(self._slots, dtype=np.int64)
        self._resum_weights = np.zeros(self._slots)
        # Blocks between two re-sums of the window sum: whole ring wraps, at
        # least _RESUM_BLOCKS, so the re-sum costs little even when b = 1.
        self._resum_period = self._slots * math.ceil(_RESUM_BLOCKS / self._slots)
        self.reset()

    # ------------------------------------------------------------ properties
    @property
    def n(self) -> int:
        """Number of quantities."""
        return self._n

    @property
    def tau(self) -> float:
        """Incubation time τ in s."""
        return self._tau

    @property
    def dt(self) -> float:
        """Substep Δt in s."""
        return self._dt

    @property
    def substeps_per_window(self) -> float:
        """m = τ/Δt (not necessarily an integer)."""
        return self.layout.m

    @property
    def block_size(self) -> int:
        """Substeps per block b (1: exact mode)."""
        return self._b

    @property
    def n_blocks(self) -> int:
        """Blocks per window R = ceil(m/b) (<= max_blocks)."""
        return self.layout.n_blocks

    @property
    def nbytes_per_quantity(self) -> int:
        """Bytes of state per quantity with a history: 8 (2 R + 6) for b > 1, 8 (R + 4) for b = 1
        with float64 rings; a float32 ring halves the ring's part (R block integrals and R + 1
        block starts, or R + 1 samples)."""
        ring = self._columns.ring_dtype.itemsize
        ring_rows = self._slots + (self._slots if self._b > 1 else 0)     # block starts [and integrals]
        accumulators = 8 * (2 if self._b > 1 else 1)                      # total [and acc], float64
        return ring * ring_rows + accumulators + self._w.itemsize * 2

    @property
    def nbytes(self) -> int:
        """Bytes of state held now (all quantities; a sparse window holds less)."""
        return self._columns.nbytes + int(self._w.nbytes)

    @property
    def n_with_history(self) -> int:
        """Number of quantities that hold a history (n for a dense window)."""
        return self._columns.n_live

    @property
    def sparse(self) -> bool:
        """True while some quantities hold no history (a sparse window before all have one)."""
        return self._columns.sparse

    @property
    def step(self) -> int:
        """Number of substeps pushed since the reset."""
        return self._step

    @property
    def time(self) -> float:
        """Time t_n = n Δt of the current sample in s."""
        return self._step * self._dt

    @property
    def value(self) -> np.ndarray:
        """W at the current substep, shape (n,) (read-only view)."""
        v = self._w[self._cur].view()
        v.flags.writeable = False
        return v

    @property
    def previous_value(self) -> np.ndarray:
        """W at the previous substep, shape (n,) (read-only view; 0 after reset)."""
        v = self._w[1 - self._cur].view()
        v.flags.writeable = False
        return v

    def error_bound(self, qdot_max: float) -> float:
        """Bound on |W_computed - W_exact| for a history whose |dq/dt| never exceeds ``qdot_max``:
        qdot_max · h² / (16 τ), 0 in exact mode (:meth:`~icrit.criterion.blocks.BlockLayout.error_bound`).

        Examples
        --------
        >>> w = IncubationWindow(1, tau=1.0, dt=1e-3, max_blocks=10)
        >>> w.block_size, round(w.error_bound(2.0), 12)
        (100, 0.00125)
        """
        return self.layout.error_bound(qdot_max)

    # ------------------------------------------------------------ operations
    def reset(self, q0=None) -> None:
        """Start a new history at t = 0 with sample ``q0`` (default zeros).

        Parameters
        ----------
        q0 : array_like, shape (n,), optional
            The sample q(0). The history before t = 0 is zero.
        """
        store = self._columns
        store.clear()
        self._w.fill(0.0)
        self._cur = 0
        self._step = 0
        self._edge_block = self.layout.edge_at(0)[0]
        if q0 is not None:
            q0 = self._as_sample(q0, "q0")
            if store.sparse:
                store.admit(q0)
            columns, q0 = store.live(q0)
            store.block_start[0, columns] = q0
            if store.acc.size:
                store.acc[columns] = 0.5 * self._dt * q0

    def _as_sample(self, q, field):
        q = np.asarray(q, dtype=np.float64)
        if q.shape != (self._n,):
            raise InputError(field, q.shape, f"an array of shape ({self._n},)")
        return q

    def push(self, q) -> None:
        """Add the sample at the next substep and update W.

        Parameters
        ----------
        q : ndarray, shape (n,)
            q(t_{n+1}). float64 avoids a conversion copy.
        """
        q = self._as_sample(q, "q")
        store = self._columns
        if store.sparse:
            store.admit(q)
        push_plain, push_event, push_exact = SPARSE_KERNELS if store.sparse else DENSE_KERNELS
        index, count = store.index, store.n_live
        n = self._step + 1
        b, slots = self._b, self._slots
        open_block = (n - 1) // b
        complete = n % b == 0
        edge_old = self._edge_block
        edge, sigma = self.layout.edge_at(n)
        # The edge moves by one substep, so it enters at most one new block.
        leave = edge > edge_old and edge_old >= 0
        resum_now = complete and (open_block + 1) % self._resum_period == 0
        has_edge = edge >= 0
        if not has_edge:
            sigma = 0.0
        slot_edge, slot_edge_next = edge % slots, (edge + 1) % slots
        self._cur = 1 - self._cur
        w_out = self._w[self._cur]
        if b == 1:
            # ∫_0^{σΔt} of the linear piece: Δt (σ - σ²/2) q_L + Δt σ²/2 q_R.
            push_exact(q, index, count, store.total, store.block_start, w_out, 0.5 * self._dt, 1.0 / self._tau,
                        open_block % slots, n % slots, leave, edge_old % slots, edge % slots,
                        has_edge, slot_edge, slot_edge_next,
                        self._dt * (sigma - 0.5 * sigma * sigma), 0.5 * self._dt * sigma * sigma)
        else:
            s2, s3 = sigma * sigma, sigma * sigma * sigma
            weight_integral = 3.0 * s2 - 2.0 * s3
            weight_left = self._h * (sigma - 2.0 * s2 + s3)
            weight_right = self._h * (s3 - s2)
            if complete or leave:
                push_event(q, index, count, store.acc, store.total, store.block_integral, store.block_start,
                            w_out, self._dt, 0.5 * self._dt, 1.0 / self._tau,
                            complete, open_block % slots, (open_block + 1) % slots,
                            leave, edge_old % slots,
                            has_edge, slot_edge, slot_edge_next,
                            weight_integral, weight_left, weight_right)
            else:
                push_plain(q, index, count, store.acc, store.total, store.block_integral[slot_edge],
                            store.block_start[slot_edge], store.block_start[slot_edge_next],
                            w_out, self._dt, 0.5 * self._dt, 1.0 / self._tau,
                            has_edge, weight_integral, weight_left, weight_right)
        if resum_now:
            self._resum_total(max(edge, 0), open_block + 1)
        self._step = n
        self._edge_block = edge

    def _resum_total(self, first: int, stop: int) -> None:
        """Recompute the window sum of blocks first..stop-1 from the ring."""
        slots, count = self._slots, 0
        if self._b == 1:
            # Σ_j Δt (q_j + q_{j+1})/2 over j = first..stop-1, as weights on
            # the samples first..stop.
            for j in range(first, stop + 1):
                self._resum_slots[count] = j % slots
                self._resum_weights[count] = (0.5 if j in (first, stop) else 1.0) * self._dt
                count += 1
            rows = self._columns.block_start
        else:
            for j in range(first, stop):
                self._resum_slots[count] = j % slots
                self._resum_weights[count] = 1.0
                count += 1
            rows = self._columns.block_integral
        resum(self._columns.total, rows, self._resum_slots, self._resum_weights, count)

    def crossing(self, threshold):
        """Quantities whose W reached ``threshold`` at the last substep.

        Parameters
        ----------
        threshold : float or ndarray
            A scalar, an array of shape (n,), or an array of shape (n // g,)
            whose value k applies to the g consecutive quantities
            k g .. (k+1) g - 1 (e.g. one strength per cell for g directions).

        Returns
        -------
        indices : ndarray of int64
            Quantities with previous < threshold <= value.
        theta : ndarray of float64
            For each, the fraction θ in (0, 1] of the last substep at which
            the linear interpolation of W between the two substeps reaches the
            threshold (:func:`~icrit.criterion.crossing.crossing_fraction`); the event
            time is ``substep_time(time, dt, theta)``
            (:func:`~icrit.criterion.crossing.substep_time`).
        """
        thr = np.asarray(threshold, dtype=np.float64).reshape(-1)
        if thr.size == 0 or self._n % thr.size != 0:
            raise InputError("threshold", thr.shape,
                             f"a scalar or an array whose length divides n = {self._n}")
        group = self._n // thr.size
        prev, cur = self._w[1 - self._cur], self._w[self._cur]
        # A crossing needs threshold <= W: while the largest W is below the smallest threshold there
        # is none, and a vectorised max costs a tenth of the scan (measured 0.3 against 3.5 ns per
        # quantity). A NaN W makes the max NaN and falls through to the scan.
        if cur.size == 0 or cur.max() < thr.min():
            return np.empty(0, dtype=np.int64), np.empty(0)
        count = count_crossings(prev, cur, thr, group)
        idx = np.empty(count, dtype=np.int64)
        theta = np.empty(count)
        if count:
            fill_crossings(prev, cur, thr, group, idx, theta)
        return idx, theta

    def reset_quantities(self, idx) -> None:
        """Zero the history of some quantities from now on back to t = 0.

        Used when a quantity is re-targeted (e.g. a crack-tip slot moved to a
        new tip). Afterwards W = 0 (current and previous) for those
        quantities, and their current sample counts as 0: the history ramps
        linearly from 0 to the next pushed sample over one substep.

        Parameters
        ----------
        idx : array_like of int or bool, shape (k,) or (n,)
            Quantities to reset.
        """
        idx = np.asarray(idx)
        if idx.dtype == bool:
            if idx.shape != (self._n,):
                raise InputError("idx", idx.shape, f"a boolean mask of shape ({self._n},)")
        elif idx.size and (not np.issubdtype(idx.dtype, np.integer)
                           or idx.min() < -self._n or idx.max() >= self._n):
            raise InputError("idx", idx, f"integer indices in [0, {self._n})")
        quantities = np.flatnonzero(idx) if idx.dtype == bool else idx.astype(np.int64).reshape(-1) % self._n
        self._columns.zero(quantities)
        self._w[:, quantities] = 0.0

    def _config(self):
        return (self._n, self._tau, self._dt, self._b, self._slots)

    def state(self) -> WindowState:
        """A full copy of the window, for :meth:`set_state` (of the kept histories only, for a
        sparse window)."""
        block_integral, block_start, acc, total, quantities = self._columns.copy()
        value, previous = self._w[self._cur], self._w[1 - self._cur]
        if quantities is None:
            value, previous = value.copy(), previous.copy()
        else:
            value, previous = value[quantities], previous[quantities]
        return WindowState(config=self._config(), step=self._step, edge_block=self._edge_block,
                           block_integral=block_integral, block_start=block_start, acc=acc, total=total,
                           value=value, previous_value=previous, quantities=quantities)

    def set_state(self, s: WindowState) -> None:
        """Restore a copy made by :meth:`state` (a dense window does not reallocate)."""
        if not isinstance(s, WindowState) or s.config != self._config():
            got = s.config if isinstance(s, WindowState) else type(s).__name__
            raise InputError("state", got,
                             f"a WindowState of a window with (n, tau, dt, b, slots) = {self._config()}")
        self._step = s.step
        self._edge_block = s.edge_block
        self._columns.restore(s.block_integral, s.block_start, s.acc, s.total, s.quantities)
        if s.quantities is None:
            np.copyto(self._w[self._cur], s.value)
            np.copyto(self._w[1 - self._cur], s.previous_value)
            return
        self._w.fill(0.0)
        self._w[self._cur][s.quantities] = s.value
        self._w[1 - self._cur][s.quantities] = s.previous_value

    def push_traffic(self) -> dict[str, int]:
        """Bytes a plain push streams through memory, by array: a declared model of one
        :meth:`push` in the steady state (the trailing edge inside the window), from the sizes
        and dtypes of this window's arrays.

        An array read counts its bytes once, an array read and written twice; the reads of
        written cache lines that the hardware makes (write-allocate) are not counted, as STREAM
        does not count them. Per quantity with a history (all n for a dense window):

        * block mode (b > 1), a push that neither closes a block nor moves the edge block
          (b − 1 pushes in b; the others write a ring row more): the sample ``q`` (read), the
          open-block accumulator ``acc`` (read and written), the window sum ``total`` (read),
          the block integral of the edge block and the block-start samples on both sides of
          the edge (``block_integral``: one row, ``block_start``: two rows, read) and W
          (``value``, written): 8 float64;
        * exact mode (b = 1): ``q``, ``total`` (read and written), four rows of samples read
          (the previous one, the two around the interval that leaves, the one after the edge)
          and one written (``block_start``: five rows), and ``value``: 9 float64.

        A float32 ring (``ring_precision="float32"``) streams half the bytes of its rows.

        A sparse window's kernels read only the columns with a history, through ``index``
        (int64), after a scan of every sample ``q`` and flag ``has_history`` (uint8) for new
        non-zeros (``q`` then counts n samples for the scan plus the columns' own).

        Examples
        --------
        >>> w = IncubationWindow(1000, tau=1.0, dt=1e-3)        # block mode: m = 1000 > 32 blocks
        >>> sum(w.push_traffic().values()) // w.n               # 8 float64 per quantity
        64
        """
        store = self._columns
        column = store.total.itemsize * store.n_live             # one float64 per quantity with a history
        ring = store.block_start.itemsize * store.n_live         # one ring entry (float64 or float32)
        sample = store.total.itemsize * self._n
        traffic = {"q": column, "value": column}
        if self._b > 1:
            traffic.update(acc=2 * column, total=column, block_integral=ring, block_start=2 * ring)
        else:
            traffic.update(total=2 * column, block_start=5 * ring)
        if store.sparse:
            traffic["q"] += sample
            traffic["has_history"] = self._n * np.dtype(np.uint8).itemsize
            traffic["index"] = store.index.itemsize * store.n_live
        return traffic


# ------------------------------------------------------------------ the forms
class ElementStressWindow:
    """Form (5): the window on the normal stresses σ_ii of each element.

    Element c of size d fails in direction i once
    (1/τ) ∫_{t-τ}^{t} σ_ii dt' >= σc. The (n_cells, n_dirs) stresses are
    kept as one flat window of n_cells · n_dirs quantities, row-major.

    Parameters
    ----------
    n_cells, n_dirs : int
        Number of elements and of directions (>= 1; 2 for σ11, σ22).
    tau, dt : float
        Incubation time and substep in s.
    max_blocks : int, optional
        See :class:`IncubationWindow`.

    Examples
    --------
    >>> import numpy as np
    >>> w = ElementStressWindow(3, 2, tau=1.0, dt=0.5)
    >>> w.reset()
    >>> sigma = np.array([[2.0, 0.0], [0.5, 0.5], [0.0, 3.0]])
    >>> for _ in range(2):
    ...     w.push(sigma)
    >>> cells, dirs, theta = w.crossing(1.0)
    >>> cells.tolist(), dirs.tolist()
    ([0, 2], [0, 1])
    """

    def __init__(self, n_cells: int, n_dirs: int, tau: float, dt: float, max_blocks: int = DEFAULT_MAX_BLOCKS):
        for key, value in (("n_cells", n_cells), ("n_dirs", n_dirs)):
            if not (isinstance(value, (int, np.integer)) and value >= 1):
                raise InputError(f"window.{key}", value, "an integer >= 1")
        self.shape = (int(n_cells), int(n_dirs))
        #: The underlying flat window.
        self.window = IncubationWindow(self.shape[0] * self.shape[1], tau, dt, max_blocks)

    def _flat(self, sigma, field):
        sigma = np.ascontiguousarray(sigma, dtype=np.float64)
        if sigma.shape != self.shape:
            raise InputError(field, sigma.shape, f"an array of shape {self.shape}")
        return sigma.reshape(-1)

    def reset(self, sigma0=None) -> None:
        """Start at t = 0 with stresses ``sigma0`` (n_cells, n_dirs), default zeros."""
        self.window.reset(None if sigma0 is None else self._flat(sigma0, "sigma0"))

    def push(self, sigma) -> None:
        """Add the stresses (n_cells, n_dirs) at the next substep."""
        self.window.push(self._flat(sigma, "sigma"))

    @property
    def value(self) -> np.ndarray:
        """Time-averaged stresses, shape (n_cells, n_dirs) (read-only view)."""
        return self.window.value.reshape(self.shape)

    def crossing(self, sigma_c):
        """Cells and directions that reached ``sigma_c`` at the last substep.

        Parameters
        ----------
        sigma_c : float or ndarray
            A scalar, one value per cell (n_cells,), or per entry (n_cells, n_dirs).

        Returns
        -------
        cells, dirs : ndarray of int64
        theta : ndarray of float64
            Fraction of the last substep, see :meth:`IncubationWindow.crossing`.
        """
        idx, theta = self.window.crossing(sigma_c)
        cells, dirs = np.divmod(idx, self.shape[1])
        return cells, dirs, theta


class CrackTipWindow:
    """Form (3): the window on the stress intensity factor K_I of crack tips.

    A tip advances once (1/τ) ∫_{t-τ}^{t} K_I dt' >= K_IC.

    Parameters
    ----------
    tau, dt : float
        Incubation time and substep in s.
    n_tips : int, optional
        Number of tips (default 1).
    max_blocks : int, optional
        See :class:`IncubationWindow`.

    Examples
    --------
    >>> w = CrackTipWindow(tau=1.0, dt=0.25)
    >>> w.reset()
    >>> w.push(3.0)           # W = (0 + 3)/2 * 0.25 = 0.375
    >>> w.push(3.0)           # W = 0.375 + 3 * 0.25 = 1.125
    >>> tips, theta = w.crossing(1.0)
    >>> tips.tolist(), float(w.value[0]), round(float(theta[0]), 3)
    ([0], 1.125, 0.833)
    """

    def __init__(self, tau: float, dt: float, n_tips: int = 1, max_blocks: int = DEFAULT_MAX_BLOCKS):
        #: The underlying window, one quantity per tip.
        self.window = IncubationWindow(n_tips, tau, dt, max_blocks)
        self._sample = np.zeros(self.window.n)

    def _fill(self, K):
        # Scalars are broadcast into a kept buffer so that a push does not allocate.
        self._sample[...] = K
        return self._sample

    def reset(self, K0=None) -> None:
        """Start at t = 0 with K_I = ``K0`` (scalar or (n_tips,)), default 0."""
        self.window.reset(None if K0 is None else self._fill(K0))

    def push(self, K) -> None:
        """Add K_I (scalar or (n_tips,)) at the next substep."""
        self.window.push(self._fill(K))

    @property
    def value(self) -> np.ndarray:
        """Time-averaged K_I per tip (read-only view)."""
        return self.window.value

    def crossing(self, K_IC):
        """Tips whose average reached ``K_IC`` at the last substep, and θ (see
        :meth:`IncubationWindow.crossing`)."""
        return self.window.crossing(K_IC)


def ahead_average(x0, x1, values, x_tip: float, d: float) -> float:
    """Average of a piecewise-constant field over [x_tip, x_tip + d] (form 1).

    Cell i covers [x0_i, x1_i] along the crack line with value values_i; a
    cell partly inside the interval counts by its overlap, so the result is
    the exact integral divided by d.

    Parameters
    ----------
    x0, x1, values : array_like, shape (k,)
        Cell ends (x1 > x0) and cell values. Cells must not overlap.
    x_tip : float
        Position of the crack tip along the line.
    d : float
        Process-zone size (> 0).

    Returns
    -------
    float
        (1/d) ∫_{x_tip}^{x_tip+d} σ(x) dx.

    Raises
    ------
    InputError
        If the cells that meet the interval leave a gap in it or overlap
        (beyond 1e-9 d), or if the arrays are malformed.

    Examples
    --------
    >>> ahead_average([0.0, 1.0, 2.0], [1.0, 2.0, 3.0], [1.0, 2.0, 4.0], 0.5, 2.0)
    2.25
    """
    d = positive("d", d)
    if not (isinstance(x_tip, (int, float, np.integer, np.floating)) and math.isfinite(x_tip)):
        raise InputError("x_tip", x_tip, "a finite number")
    x0 = np.asarray(x0, dtype=np.float64).reshape(-1)
    x1 = np.asarray(x1, dtype=np.float64).reshape(-1)
    values = np.asarray(values, dtype=np.float64).reshape(-1)
    if not (x0.shape == x1.shape == values.shape):
        raise InputError("x0, x1, values", (x0.shape, x1.shape, values.shape),
                         "three arrays of the same length")
    if not (np.all(np.isfinite(x0)) and np.all(np.isfinite(x1)) and np.all(x1 > x0)):
        raise InputError("x1 - x0", "non-finite or <= 0 for some cell", "finite cells with x1 > x0")
    lo, hi = float(x_tip), float(x_tip) + d
    tol = 1e-9 * d
    inside = (x1 > lo) & (x0 < hi)
    order = np.argsort(x0[inside], kind="stable")
    a, b, v = x0[inside][order], x1[inside][order], values[inside][order]
    if a.size == 0 or a[0] > lo + tol or b[-1] < hi - tol:
        raise InputError("cells", f"[{lo}, {hi}] not covered",
                         "cells that cover [x_tip, x_tip + d]")
    if a.size > 1:
        gaps = a[1:] - b[:-1]
        if np.any(gaps > tol):
            raise InputError("cells", f"gap at x = {b[:-1][gaps > tol][0]}",
                             "cells that cover [x_tip, x_tip + d] without gaps")
        if np.any(gaps < -tol):
            raise InputError("cells", f"overlap at x = {a[1:][gaps < -tol][0]}",
                             "cells that do not overlap")
    overlap = np.minimum(b, hi) - np.maximum(a, lo)
    return float(np.dot(v, overlap) / d)
