"""Closed forms of the incubation-time criterion: what the windows must reproduce.

:func:`ramp_fracture_time` (a linear stress ramp, form (5)), :func:`pulse_threshold`
(a rectangular pulse), :func:`sqrt_history_fracture_time` (K_I = A√t, form (3) on
Freund's crack) and :func:`quasi_steady_speed` (the speed of a crack that meets the
criterion at each new tip under a steady K_I, forms (1) and (3)).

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
from icrit.criterion.forms import form_number

__all__ = ["ramp_fracture_time", "pulse_threshold", "sqrt_history_fracture_time", "quasi_steady_speed"]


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


def quasi_steady_speed(k_dynamic: float, material, form: str = "1") -> float:
    """Crack speed at which the criterion holds at each new tip under a steady dynamic K_I.

    ``form`` is ``"space-time"`` (1) or ``"stress-intensity"`` (3), by name or number
    (:func:`~icrit.criterion.forms.form_number`).

    Form (3), whose window restarts at each advance
    (:class:`~icrit.rules.crack_line.CrackLineRule`), is met after τ K_IC / K:
    ``v = (d/τ)(K/K_IC)`` for K >= K_IC. Form (1):

    Ahead of a tip running at speed v, σyy = K/sqrt(2πr) (K the dynamic stress-intensity
    factor, whatever v). A candidate point the tip approaches from distance s sees the
    average over [s, s + d], σ̄(s) = K sqrt(2/π)(sqrt(s + d) − sqrt(s))/d. The tip reaches it
    at t_k; its window at that instant covers the approach over the last τ, s = v(t_k − t'):
    W = (1/(vτ)) ∫_0^{vτ} σ̄(s) ds, and for vτ >> d, ∫_0^S σ̄ ds → K sqrt(2S/π). Criterion
    (1), W = σc = K_IC sqrt(2/(πd)), then gives K = K_IC sqrt(vτ/d), i.e.
    ``v = (d/τ)(K/K_IC)²``, the asymptote for vτ >> d. At moderate vτ/d the pure K-field
    estimate lies below it (by 13 % at K = 10 K_IC, 56 % at 2.3 K_IC, with the exact integral),
    but the node-release runs follow the asymptote closely down to K ≈ 2 K_IC (measured within
    2 % on ``ravi-chandar-knauss`` and 10 % on ``pmma-crack-speed``, with K the τ-averaged
    K_I): the stress field after each release overshoots the steady K field.

    Examples
    --------
    >>> from icrit.model.materials import get_material
    >>> m = get_material("homalite-100")
    >>> round(quasi_steady_speed(2 * m.K_IC, m) / (m.d / m.tau), 12)
    4.0
    >>> round(quasi_steady_speed(2 * m.K_IC, m, form="3") / (m.d / m.tau), 12)
    2.0
    """
    form = form_number(form, "form", allowed=("1", "3"))
    ratio = k_dynamic / material.K_IC
    return float(material.d / material.tau * (ratio**2 if form == "1" else ratio))
