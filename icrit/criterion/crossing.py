"""When a criterion value crossed its threshold inside a substep.

A criterion is evaluated at the substeps t_{n-1} and t_n = t_{n-1} + Δt only. When its
value goes from ``previous`` (below the threshold) to ``current`` (at or above it), the
event is placed where the straight line between the two values meets the threshold:

    θ = (threshold − previous) / (current − previous),   t = t_n − (1 − θ) Δt.

θ is clamped to [0, 1]; a value that did not rise (``current <= previous``, e.g. a
quantity that was already above its threshold when it became a candidate) gives θ = 1,
the end of the substep. Every rule places its events with these two functions, and the
window kernels call :func:`crossing_fraction` from compiled code.

Examples
--------
>>> crossing_fraction(0.5, 1.5, 1.0)
0.5
>>> crossing_time(2.0, 0.1, 0.5, 1.5, 1.0)
1.95
>>> crossing_fraction(2.0, 1.0, 1.0)          # no rise: the end of the substep
1.0
"""

from __future__ import annotations

from numba import njit

__all__ = ["crossing_fraction", "crossing_time", "substep_time"]


@njit(cache=True, nogil=True)
def crossing_fraction(previous, current, threshold):
    """Fraction θ in [0, 1] of the substep at which the value reached ``threshold``.

    Parameters
    ----------
    previous, current : float
        The value at the start and at the end of the substep.
    threshold : float
        The level it is compared with.

    Returns
    -------
    float
        ``(threshold − previous) / (current − previous)`` clamped to [0, 1]; 1 when the
        value did not rise.
    """
    if current > previous:
        fraction = (threshold - previous) / (current - previous)
        return min(max(fraction, 0.0), 1.0)
    return 1.0


def substep_time(time, dt, theta):
    """The instant ``time − (1 − θ) Δt`` of the fraction θ of the substep that ends at ``time``.

    ``theta`` may be an array (one instant per crossing).

    Examples
    --------
    >>> substep_time(1.0, 0.5, 0.25)
    0.625
    """
    return time - (1.0 - theta) * dt


def crossing_time(time: float, dt: float, previous: float, current: float, threshold: float) -> float:
    """The time at which the value crossed ``threshold`` in the substep of length ``dt`` ending at ``time``.

    :func:`substep_time` of :func:`crossing_fraction`.
    """
    return float(substep_time(time, dt, crossing_fraction(float(previous), float(current), float(threshold))))
