"""Closed forms of the incubation-time criterion: what the windows must reproduce.

:func:`ramp_fracture_time` (a linear stress ramp, form (5)), :func:`pulse_threshold`
(a rectangular pulse) and :func:`sqrt_history_fracture_time` (K_I = A√t, form (3) on
Freund's crack). The speed of a crack grown by the criterion is in
:mod:`icrit.criterion.crack_speed`.

Examples
--------
A linear ramp σ = σ̇ t crosses σc = 1 at t* = sqrt(2 σc τ / σ̇) when σ̇ >= 2σc/τ:

>>> import numpy as np
>>> from icrit.criterion.crossing import substep_time
>>> from icrit.criterion.window import IncubationWindow
>>> tau, dt, rate = 1.0, 1e-3, 8.0
>>> w = IncubationWindow(1, tau, dt)
>>> w.reset()
>>> while True:
...     w.push(np.array([rate * (w.time + dt)]))
...     idx, theta = w.crossing(1.0)
...     if idx.size:
...         break
>>> t_event = substep_time(w.time, dt, theta[0])
>>> bool(abs(t_event - ramp_fracture_time(rate, 1.0, tau)) < 1e-6)
True
"""

from __future__ import annotations

import math

from icrit.criterion.blocks import positives

__all__ = ["ramp_fracture_time", "pulse_threshold", "sqrt_history_fracture_time"]


def ramp_fracture_time(rate: float, sigma_c: float, tau: float) -> float:
    """Fracture time under a linear ramp σ = σ̇ t (σ = 0 before t = 0).

    For t <= τ the window holds the whole history:
    W = (1/τ) ∫_0^t σ̇ t' dt' = σ̇ t² / (2τ), which reaches σc at
    t* = sqrt(2 σc τ / σ̇); that is <= τ exactly when σ̇ >= 2σc/τ.
    For t >= τ, W = (1/τ) ∫_{t-τ}^t σ̇ t' dt' = σ̇ (t - τ/2), giving
    t* = σc/σ̇ + τ/2 (>= τ exactly when σ̇ <= 2σc/τ). The dynamic strength is
    σ̇ t*.

    Examples
    --------
    >>> ramp_fracture_time(8.0, 1.0, 1.0), ramp_fracture_time(0.5, 1.0, 1.0)
    (0.5, 2.5)
    """
    rate, sigma_c, tau = positives(rate=rate, sigma_c=sigma_c, tau=tau)
    if rate >= 2.0 * sigma_c / tau:
        return math.sqrt(2.0 * sigma_c * tau / rate)
    return sigma_c / rate + 0.5 * tau


def pulse_threshold(duration: float, sigma_c: float, tau: float) -> float:
    """Smallest amplitude of a rectangular pulse of length T that fractures.

    A pulse A on [0, T] gives W(t) = (A/τ) · |[t-τ, t] ∩ [0, T]|, largest when
    the window holds as much of the pulse as it can: max W = A min(T, τ)/τ.
    Setting it to σc gives A = σc for T >= τ and A = σc τ / T for T < τ.

    Examples
    --------
    >>> pulse_threshold(2.0, 1.0, 1.0), pulse_threshold(0.25, 1.0, 1.0)
    (1.0, 4.0)
    """
    duration, sigma_c, tau = positives(duration=duration, sigma_c=sigma_c, tau=tau)
    return sigma_c * tau / min(duration, tau)


def sqrt_history_fracture_time(A: float, K_IC: float, tau: float) -> float:
    """Fracture time under K_I = A sqrt(t) (e.g. Freund's suddenly loaded crack).

    For t <= τ: (1/τ) ∫_0^t A sqrt(t') dt' = 2 A t^{3/2} / (3τ) = K_IC gives
    t* = (3 K_IC τ / (2A))^{2/3}, which is <= τ exactly when
    A >= 3 K_IC / (2 sqrt(τ)). Otherwise t* > τ solves
    g(t) = (2A/(3τ)) (t^{3/2} - (t-τ)^{3/2}) = K_IC. g increases
    (g' = (A/τ)(sqrt(t) - sqrt(t-τ)) > 0) and A sqrt(t-τ) <= g(t) <= A sqrt(t)
    (the mean of sqrt over [t-τ, t] lies between its end values), so the root
    is bracketed by max(τ, (K_IC/A)²) and τ + (K_IC/A)²; it is found by
    bisection, with g written as τ(3t² - 3tτ + τ²)/(t^{3/2} + (t-τ)^{3/2})
    to avoid the cancellation of the difference of powers for t >> τ.

    Examples
    --------
    >>> sqrt_history_fracture_time(1.5, 1.0, 1.0)
    1.0
    >>> round(sqrt_history_fracture_time(0.1, 1.0, 1.0), 6)
    100.500208
    """
    A, K_IC, tau = positives(A=A, K_IC=K_IC, tau=tau)
    if A >= 1.5 * K_IC / math.sqrt(tau):
        return (1.5 * K_IC * tau / A) ** (2.0 / 3.0)

    def excess(t):
        s = t - tau
        g = (2.0 * A / (3.0 * tau)) * tau * (3.0 * t * t - 3.0 * t * tau + tau * tau) / (
            t ** 1.5 + s ** 1.5)
        return g - K_IC

    lo = max(tau, (K_IC / A) ** 2)
    hi = tau + (K_IC / A) ** 2
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if mid <= lo or mid >= hi:
            break
        if excess(mid) < 0.0:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)
