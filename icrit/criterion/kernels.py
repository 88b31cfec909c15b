"""The compiled loops of :class:`~icrit.criterion.window.IncubationWindow`.

The push kernels update the window of every quantity with a history in one streaming
pass (block mode with and without a block event, exact mode), in a dense and in a sparse
variant (:data:`DENSE_KERNELS`, :data:`SPARSE_KERNELS`); :func:`count_new` and
:func:`admit_new` give new quantities of a sparse window their columns; :func:`resum`
recomputes the window sum from the ring; :func:`count_crossings` and
:func:`fill_crossings` find the quantities that reached their threshold. The symbols are
those of the window's notes; the layout of the ring is :class:`~icrit.criterion.blocks.BlockLayout`'s.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from icrit.criterion.crossing import crossing_fraction

__all__ = ["make_push_kernels", "DENSE_KERNELS", "SPARSE_KERNELS", "count_new", "admit_new", "resum",
           "count_crossings", "fill_crossings"]


# Three push kernels share the symbols of IncubationWindow: the open-block
# accumulator acc = Δt q_start/2 + Δt Σ q_k (the trapezoid sum of the open
# block without its last half sample, so no previous sample is stored), the
# window sum total of completed blocks from the edge block on, and the ring of
# block integrals and block-start samples. Splitting them keeps the common
# step a branch-free streaming loop.
#
# Each kernel exists twice: for a dense window (column k of the state is
# quantity k) and for a sparse one (column k is quantity index[k]; only the
# quantities with a history have a column). ``indexed`` is a compile-time
# constant, so the dense loops are the plain streaming loops.
def make_push_kernels(indexed):
    @njit(cache=True, nogil=True)
    def _push_plain(q, index, count, acc, total, edge_integral, edge_left, edge_right, w_out,
                    dt, half_dt, inv_tau, has_edge, weight_integral, weight_left, weight_right):
        """Block mode, a substep that neither closes a block nor moves the edge block."""
        if has_edge:
            for k in range(count):
                i = index[k] if indexed else k
                qi = q[i]
                a = acc[k] + dt * qi
                acc[k] = a
                w_out[i] = (total[k] + a - half_dt * qi
                            - (weight_integral * edge_integral[k] + weight_left * edge_left[k]
                               + weight_right * edge_right[k])) * inv_tau
        else:
            for k in range(count):
                i = index[k] if indexed else k
                qi = q[i]
                a = acc[k] + dt * qi
                acc[k] = a
                w_out[i] = (total[k] + a - half_dt * qi) * inv_tau

    @njit(cache=True, nogil=True)
    def _push_event(q, index, count, acc, total, block_integral, block_start, w_out,
                    dt, half_dt, inv_tau,
                    complete, slot_done, slot_new,
                    leave, slot_leave,
                    has_edge, slot_edge, slot_edge_next, weight_integral, weight_left, weight_right):
        """Block mode, a substep that closes a block and/or moves the edge block."""
        for k in range(count):
            i = index[k] if indexed else k
            qi = q[i]
            a = acc[k] + dt * qi
            s = total[k]
            if complete:
                block_integral[slot_done, k] = a - half_dt * qi
                block_start[slot_new, k] = qi
                a = half_dt * qi
                # The sum takes the integral as the ring keeps it (rounded in a float32 ring), so
                # that the block leaves it later exactly as it entered: no drift.
                s += block_integral[slot_done, k]
            if leave:
                s -= block_integral[slot_leave, k]
            acc[k] = a
            total[k] = s
            w = s + a - half_dt * qi
            if has_edge:
                w -= (weight_integral * block_integral[slot_edge, k]
                      + weight_left * block_start[slot_edge, k]
                      + weight_right * block_start[slot_edge_next, k])
            w_out[i] = w * inv_tau

    @njit(cache=True, nogil=True)
    def _push_exact(q, index, count, total, samples, w_out, half_dt, inv_tau,
                    slot_prev, slot_new, leave, slot_leave, slot_leave_next,
                    has_edge, slot_edge, slot_edge_next, weight_left, weight_right):
        """Exact mode (b = 1): each block is one substep, its integral is
        Δt (q_L + q_R)/2, so only the samples are kept."""
        # The new sample as the ring will keep it (rounded in a float32 ring): the sum adds the
        # interval as it will later subtract it.
        kept = np.zeros(1, dtype=samples.dtype)
        for k in range(count):
            i = index[k] if indexed else k
            kept[0] = q[i]
            qi = np.float64(kept[0])
            s = total[k] + half_dt * (np.float64(samples[slot_prev, k]) + qi)
            # The leaving interval may start in the slot the new sample takes:
            # read it before the write.
            if leave:
                s -= half_dt * (np.float64(samples[slot_leave, k]) + np.float64(samples[slot_leave_next, k]))
            samples[slot_new, k] = qi
            total[k] = s
            if has_edge:
                s -= weight_left * samples[slot_edge, k] + weight_right * samples[slot_edge_next, k]
            w_out[i] = s * inv_tau

    return _push_plain, _push_event, _push_exact


#: (plain, event, exact) push kernels of dense windows (column k is quantity k).
DENSE_KERNELS = make_push_kernels(False)
#: The same kernels for sparse windows (column k is quantity index[k]).
SPARSE_KERNELS = make_push_kernels(True)


@njit(cache=True, nogil=True)
def count_new(q, has_history):
    """Number of quantities with no history yet whose sample is not zero."""
    count = 0
    for i in range(q.size):
        if q[i] != 0.0 and has_history[i] == 0:
            count += 1
    return count


@njit(cache=True, nogil=True)
def admit_new(q, has_history, index, start):
    """Give the quantities counted by :func:`count_new` the columns ``start``, ``start + 1``, ..."""
    k = start
    for i in range(q.size):
        if q[i] != 0.0 and has_history[i] == 0:
            has_history[i] = 1
            index[k] = i
            k += 1


@njit(cache=True, nogil=True)
def resum(total, rows, slot_list, weight_list, count):
    """total = Σ_k weight_k rows[slot_k], recomputed from the ring."""
    for i in range(total.size):
        s = 0.0
        for k in range(count):
            s += weight_list[k] * rows[slot_list[k], i]
        total[i] = s


@njit(cache=True, nogil=True)
def count_crossings(prev, cur, threshold, group):
    """Number of quantities i with prev[i] < threshold <= cur[i] (threshold[k] for the group k)."""
    # threshold[k] applies to quantities k*group .. (k+1)*group - 1; the
    # nested loop avoids an integer division per quantity.
    count = 0
    for k in range(threshold.size):
        thr = threshold[k]
        for i in range(k * group, (k + 1) * group):
            if prev[i] < thr and thr <= cur[i]:
                count += 1
    return count


@njit(cache=True, nogil=True)
def fill_crossings(prev, cur, threshold, group, idx, theta):
    """The quantities counted by :func:`count_crossings` into ``idx``, their fractions θ of the
    substep (:func:`~icrit.criterion.crossing.crossing_fraction`) into ``theta``."""
    j = 0
    for k in range(threshold.size):
        thr = threshold[k]
        for i in range(k * group, (k + 1) * group):
            if prev[i] < thr and thr <= cur[i]:
                idx[j] = i
                # prev < thr <= cur, so cur - prev > 0 and the fraction lies in (0, 1].
                theta[j] = crossing_fraction(prev[i], cur[i], thr)
                j += 1
