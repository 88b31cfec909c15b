"""One thread for the BLAS library while a run steps.

A run's vector operations between substeps (energies, momenta, probes: dot products of
10⁴–10⁶ entries) go to numpy's BLAS (OpenBLAS), which splits each product over a pool of
threads. Between two such products the pool falls asleep, and waking it costs far more than
the product: measured here, a 1.1·10⁵-entry dot product took 4.6 ms with the default pool
on a busy 2-core machine against 0.044 ms on one thread. The split also makes the last bits
of a sum depend on the machine's core count. The numpy backend's kernels are single-threaded
numba code that BLAS never sees, so a run loses nothing by keeping BLAS to one thread, and
its results no longer depend on how many cores the machine has.
"""

from __future__ import annotations

import contextlib

__all__ = ["single_threaded_blas"]


@contextlib.contextmanager
def single_threaded_blas():
    """Limit the BLAS libraries numpy and scipy loaded to one thread inside the block."""
    from threadpoolctl import threadpool_limits

    with threadpool_limits(limits=1, user_api="blas"):
        yield
