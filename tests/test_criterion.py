"""Tests of the incubation-time window and the closed forms of the criterion.

Each closed form is derived again here; the reference for W is the exact
integral of the piecewise-linear sampled history, computed independently of
the ring of blocks.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from icrit.criterion.blocks import TRAILING_EDGE_CONSTANT, VARIATION_CONSTANT
from icrit.criterion.closed_forms import pulse_threshold, ramp_fracture_time, sqrt_history_fracture_time
from icrit.criterion.window import CrackTipWindow, ElementStressWindow, IncubationWindow, ahead_average
from icrit.errors import InputError


# ------------------------------------------------------------------ references
def exact_window(q, dt, tau):
    """W(t_k) for every k of the piecewise-linear history through samples q.

    Cumulative trapezoid integral C at the samples; at the trailing edge
    x = t - τ the part of the cut interval is integrated exactly from the
    linear interpolant. History zero before t = 0.
    """
    q = np.asarray(q, dtype=float)
    n = q.size - 1
    cum = np.concatenate([[0.0], np.cumsum(dt * (q[1:] + q[:-1]) / 2)])
    x = np.arange(n + 1) * dt - tau
    k = np.clip(np.floor(x / dt).astype(int), 0, max(n - 1, 0))
    f = x - k * dt
    qk1 = q[np.minimum(k + 1, n)]
    qx = q[k] + (qk1 - q[k]) * f / dt
    cum_x = np.where(x <= 0, 0.0, cum[k] + f * (q[k] + qx) / 2)
    return (cum - cum_x) / tau


def brute_force_window(q, dt, tau, step):
    """W(t_step) by the trapezoid rule over every breakpoint inside the window
    (exact for a piecewise-linear function)."""
    t_end = step * dt
    t_start = max(0.0, t_end - tau)
    times = np.arange(len(q)) * dt
    inner = times[(times > t_start) & (times < t_end)]
    pts = np.concatenate([[t_start], inner, [t_end]])
    return np.trapezoid(np.interp(pts, times, q), pts) / tau


def run(window, samples):
    """Push samples[1:] after reset(samples[0]); W at every substep, shape (N+1, n)."""
    samples = np.asarray(samples, dtype=float)
    if samples.ndim == 1:
        samples = samples[:, None]
    window.reset(samples[0])
    out = np.zeros(samples.shape)
    for k in range(1, samples.shape[0]):
        window.push(samples[k])
        out[k] = window.value
    return out


def first_crossing_time(window, history, threshold, max_steps):
    """Event time (with the sub-substep fraction) of the first crossing of quantity 0."""
    dt = window.dt
    window.reset(np.atleast_1d(history(0.0)))
    for k in range(1, max_steps + 1):
        window.push(np.atleast_1d(history(k * dt)))
        idx, theta = window.crossing(threshold)
        if idx.size:
            return (k - 1) * dt + theta[0] * dt
    raise AssertionError("no crossing")


# ---------------------------------------------------------- closed-form checks
# Linear ramp σ = σ̇ t. While t <= τ the window holds the whole history:
# W = (1/τ)∫_0^t σ̇ t' dt' = σ̇ t²/(2τ) = σc  →  t* = sqrt(2σcτ/σ̇), valid iff
# t* <= τ  ⇔  σ̇ >= 2σc/τ. For t >= τ, W = (1/τ)∫_{t-τ}^t σ̇ t' dt' = σ̇(t - τ/2)
# = σc  →  t* = σc/σ̇ + τ/2.
def ramp_closed_form(rate, sigma_c, tau):
    t_short = math.sqrt(2 * sigma_c * tau / rate)
    return t_short if t_short <= tau else sigma_c / rate + tau / 2


@pytest.mark.parametrize("rate_factor", np.logspace(-2, 2, 9))
def test_ramp_fracture_time_both_branches(rate_factor):
    sigma_c, tau = 2.0, 3.0
    rate = rate_factor * 2 * sigma_c / tau  # 4 decades around the branch point 2σc/τ
    expected = ramp_closed_form(rate, sigma_c, tau)
    assert ramp_fracture_time(rate, sigma_c, tau) == pytest.approx(expected, rel=1e-15)
    dt = min(expected, tau) / 1000  # Δt << t* and the window holds >= 1000 substeps
    window = IncubationWindow(1, tau, dt)
    t_event = first_crossing_time(window, lambda t: rate * t, sigma_c,
                                  int(2 * expected / dt) + 10)
    # A linear history is reproduced exactly (also by the block edge, whose
    # quadratic is exact for it), so the only error is the linear
    # interpolation of W between substeps: W is quadratic in t on the short
    # branch, giving |δt|/t* <= (Δt/t*)²/8 ≈ 1.3e-7; on the long branch W is
    # linear in t and the event time is exact to round-off.
    assert t_event == pytest.approx(expected, rel=1e-6)


def test_ramp_branches_meet_at_the_critical_rate():
    sigma_c, tau = 1.5, 2.0
    rate = 2 * sigma_c / tau
    assert ramp_fracture_time(rate, sigma_c, tau) == pytest.approx(tau, rel=1e-15)
    assert ramp_fracture_time(rate * (1 - 1e-12), sigma_c, tau) == pytest.approx(tau, rel=1e-9)


# Rectangular pulse A on [0, T]: W(t) = (A/τ)·|[t-τ, t] ∩ [0, T]|, whose largest
# value is A·min(T, τ)/τ. In the sampled history the pulse starts with the
# allowed jump at t = 0 (q(0) = A) but ends with a ramp from A at T to 0 at
# T + Δt, adding AΔt/2 of impulse: for T + Δt <= τ the window can hold it all,
# max W = A(T + Δt/2)/τ; for T >= τ a window inside the plateau gives max W = A.
@pytest.mark.parametrize("duration_over_tau", [0.1, 0.5, 1.0, 3.0])
def test_rectangular_pulse_maximum_and_threshold(duration_over_tau):
    sigma_c, tau = 1.0, 2.0
    dt = tau / 1000
    steps_T = round(duration_over_tau * 1000)  # pulse edges on substeps
    duration = steps_T * dt
    total_steps = steps_T + 1000 + 20
    shape = np.zeros(total_steps + 1)
    shape[: steps_T + 1] = 1.0
    if duration < tau:
        max_w_per_amplitude = (duration + dt / 2) / tau
    else:
        max_w_per_amplitude = 1.0
    window = IncubationWindow(1, tau, dt, max_blocks=1000)  # exact mode, b = 1
    assert window.block_size == 1
    w = run(window, shape)[:, 0]
    # exact mode: round-off level
    assert w.max() == pytest.approx(max_w_per_amplitude, rel=1e-12)

    threshold = pulse_threshold(duration, sigma_c, tau)
    assert threshold == pytest.approx(sigma_c * tau / min(duration, tau), rel=1e-15)

    def crosses(amplitude):
        window.reset(np.array([amplitude]))
        for k in range(1, total_steps + 1):
            window.push(np.array([amplitude * shape[k]]))
            if window.crossing(sigma_c)[0].size:
                return True
        return False

    # The sampled pulse carries Δt/(2T) <= 1/200 more impulse than the ideal
    # one, so 1 % above the closed-form threshold must fracture and 1 % below
    # must not (0.99 · (1 + 1/200) < 1).
    assert crosses(1.01 * threshold)
    assert not crosses(0.99 * threshold)


def test_pulse_threshold_is_continuous_at_T_equal_tau():
    assert pulse_threshold(1.0, 3.0, 1.0) == 3.0
    assert pulse_threshold(1.0 - 1e-12, 3.0, 1.0) == pytest.approx(3.0, rel=1e-11)
    assert pulse_threshold(0.25, 3.0, 1.0) == pytest.approx(12.0, rel=1e-15)


# K = A sqrt(t). For t <= τ: (1/τ)∫_0^t A sqrt(t') dt' = 2A t^{3/2}/(3τ) = K_IC
# → t* = (3 K_IC τ/(2A))^{2/3}, valid iff A >= 3 K_IC/(2 sqrt τ). Beyond:
# (2A/(3τ))(t^{3/2} - (t-τ)^{3/2}) = K_IC, solved here by plain bisection of
# the unsimplified expression as an independent check.
def sqrt_closed_form(A, K_IC, tau):
    if A >= 1.5 * K_IC / math.sqrt(tau):
        return (1.5 * K_IC * tau / A) ** (2 / 3)

    def g(t):
        return 2 * A / (3 * tau) * (t**1.5 - (t - tau) ** 1.5) - K_IC

    lo, hi = tau, tau + 10 * (K_IC / A) ** 2 + 10 * tau
    for _ in range(200):
        mid = (lo + hi) / 2
        lo, hi = (mid, hi) if g(mid) < 0 else (lo, mid)
    return (lo + hi) / 2


@pytest.mark.parametrize("a_factor", [4.0, 1.0, 0.3, 0.05])
def test_sqrt_history_fracture_time(a_factor):
    K_IC, tau = 2.0, 1.5
    A = a_factor * 1.5 * K_IC / math.sqrt(tau)  # a_factor = 1 is the branch point t* = τ
    expected = sqrt_closed_form(A, K_IC, tau)
    assert sqrt_history_fracture_time(A, K_IC, tau) == pytest.approx(expected, rel=1e-12)
    if a_factor < 1:
        # residual of the defining equation on the long branch
        t = sqrt_history_fracture_time(A, K_IC, tau)
        assert 2 * A / (3 * tau) * (t**1.5 - (t - tau) ** 1.5) == pytest.approx(K_IC, rel=1e-12)
    # the short branch needs t = 0 resolved (sqrt is steep there); on the long
    # branch only the window matters
    dt = expected / 2000 if a_factor >= 1 else tau / 200
    window = CrackTipWindow(tau, dt).window
    t_event = first_crossing_time(window, lambda t: A * math.sqrt(t), K_IC,
                                  int(2 * expected / dt) + 10)
    # Sampling sqrt(t) piecewise linearly loses ≈ |ζ(-1/2)| A Δt^{3/2} = 0.21 A Δt^{3/2}
    # of impulse near t = 0, a relative loss in W of ≈ 0.31 (Δt/t*)^{3/2} ≈ 3.5e-6
    # on the short branch, i.e. ≈ 2.3e-6 in t* (W ∝ t^{3/2}); the crossing
    # interpolation adds O((Δt/t*)²). On the long branch the window holds only
    # the gently curved part, with errors O((Δt/τ)²)·(τ/t*)² far smaller.
    # 1e-5 covers both.
    assert t_event == pytest.approx(expected, rel=1e-5)


# ---------------------------------------------------------- exactness of the window
def test_jump_at_zero_is_a_step_not_a_ramp():
    # q = c from t = 0 on (jump from 0): W = c t/τ for t <= τ, then c.
    tau, dt, c = 1.0, 0.1, 3.0
    window = IncubationWindow(1, tau, dt)
    w = run(window, np.full(21, c))[:, 0]
    t = np.arange(21) * dt
    np.testing.assert_allclose(w, c * np.minimum(t, tau) / tau, rtol=1e-13, atol=1e-15)


@pytest.mark.parametrize("m", [0.5, 0.77, 1.0, 3.7, 7.3, 10.0, 31.9])
def test_exact_mode_random_history_any_dt(m):
    # τ/Δt not an integer (and below 1): b = 1, exact to round-off.
    rng = np.random.default_rng(int(m * 100))
    tau = 2.5e-6
    dt = tau / m
    q = rng.standard_normal(300) * 1e8
    window = IncubationWindow(1, tau, dt)
    assert window.block_size == 1
    assert window.error_bound(1e20) == 0.0
    w = run(window, q)[:, 0]
    ref = exact_window(q, dt, tau)
    # round-off of sums over at most 32 + 256 substeps at the scale max|q|
    np.testing.assert_allclose(w, ref, rtol=0, atol=1e-12 * np.abs(q).max())


def test_tau_over_dt_ten_thousand_exact_and_blocked():
    rng = np.random.default_rng(7)
    tau, m = 1.0, 10_000
    dt = tau / m
    steps = 2 * m + 500
    t = np.arange(steps + 1) * dt
    q = np.sin(5 * t) + 0.5 * np.cos(17 * t + 1) + 0.01 * rng.standard_normal(steps + 1)
    ref = exact_window(q, dt, tau)

    exact = IncubationWindow(1, tau, dt, max_blocks=m)
    assert exact.block_size == 1 and exact.n_blocks == m
    # round-off of the ring sums at the scale max|q|
    np.testing.assert_allclose(run(exact, q)[:, 0], ref, rtol=0, atol=1e-12 * np.abs(q).max())

    blocked = IncubationWindow(1, tau, dt)
    assert blocked.block_size == math.ceil(m / 32) and blocked.n_blocks <= 32
    qdot_max = np.abs(np.diff(q)).max() / dt
    err = np.abs(run(blocked, q)[:, 0] - ref).max()
    assert err <= blocked.error_bound(qdot_max)


def test_block_size_choice():
    for m, max_blocks, b in [(32, 32, 1), (33, 32, 2), (64, 32, 2), (65, 32, 3), (0.5, 32, 1),
                             (1000, 32, 32), (1000.5, 10, 101)]:
        window = IncubationWindow(1, 1.0, 1.0 / m, max_blocks=max_blocks)
        assert window.block_size == b
        assert window.n_blocks == math.ceil(window.substeps_per_window / b) <= max_blocks
        # b is the smallest block size that fits
        assert b == 1 or math.ceil(window.substeps_per_window / (b - 1)) > max_blocks


def test_kernel_constant_of_the_error_bound():
    # The error of the part of the edge block before the edge is
    # h ∫ k_σ(y/h) q'(y) dy with k_σ(η) = (σ-η)_+ - (2-3η)σ² - (2η-1)σ³;
    # its sup over |q'| <= D is D h² ∫|k_σ|, largest over σ: 1/16 at σ = 1/2.
    eta = np.linspace(0.0, 1.0, 40_001)
    sigma = np.linspace(0.0, 1.0, 101)[:, None]
    k = np.clip(sigma - eta, 0, None) - (2 - 3 * eta) * sigma**2 - (2 * eta - 1) * sigma**3
    integral = np.trapezoid(np.abs(k), eta, axis=1)
    # trapezoid error on a piecewise-linear |k| with 40 000 panels: < 1e-8
    assert integral.max() == pytest.approx(1 / 16, abs=1e-8)
    assert sigma[integral.argmax(), 0] == pytest.approx(0.5)
    assert TRAILING_EDGE_CONSTANT == 1 / 16


def test_block_mode_error_bound_holds_and_is_not_loose():
    rng = np.random.default_rng(3)
    tau, m = 1.0, 1000
    dt = tau / m
    ratios = []
    for _ in range(6):
        window = IncubationWindow(1, tau, dt, max_blocks=16)
        h = window.block_size * dt
        assert window.block_size == 63
        steps = 3 * m
        t = np.arange(steps + 1) * dt
        # smooth histories varying on the block scale (0.25 .. 1 period per block)
        freqs = rng.uniform(0.25, 1.0, 4) / h
        phases = rng.uniform(0, 2 * np.pi, 4)
        amps = rng.standard_normal(4)
        q = (amps[:, None] * np.sin(2 * np.pi * freqs[:, None] * t + phases[:, None])).sum(0)
        err = np.abs(run(window, q)[:, 0] - exact_window(q, dt, tau)).max()
        bound = window.error_bound(np.abs(np.diff(q)).max() / dt)
        assert err <= bound
        ratios.append(err / bound)
    # For block-scale features the bound is reached to within a small factor
    # (the observed ratios are 0.2 .. 0.7).
    assert max(ratios) > 0.1


def window_of_blocks_of_64():
    """A window of m = 2048 substeps in 32 blocks of b = 64 (divisible by 4): (window, τ, m, Δt, b)."""
    tau, m = 1.0, 2048
    window = IncubationWindow(1, tau, tau / m, max_blocks=32)
    assert window.block_size == 64
    return window, tau, m, tau / m, window.block_size


def test_block_mode_error_bound_is_sharp():
    # q' = +D, -D, +D on the quarters of every block (a triangle wave of
    # period h, kinks on substeps since b = 64 is divisible by 4) is the
    # extremal history for σ = 1/2: the error reaches D h²/(16τ).
    D = 3.0
    window, tau, m, dt, b = window_of_blocks_of_64()
    h = b * dt
    steps = 3 * m
    phase = (np.arange(steps + 1) % b) * dt / h  # position inside the block
    q = D * h * np.where(phase < 0.25, phase, np.where(phase < 0.75, 0.5 - phase, phase - 1.0))
    err = np.abs(run(window, q)[:, 0] - exact_window(q, dt, tau)).max()
    bound = window.error_bound(D)
    assert err <= bound * (1 + 1e-9)  # round-off of the reference
    assert err >= 0.99 * bound


def test_kernel_constant_of_the_variation_bound():
    # In terms of the variation V of q within the block: |E| <= h max|k_σ| V, and the
    # largest |k_σ(η)| is 4/27, at σ = 1/3, η = 0 and σ = 2/3, η = 1.
    eta = np.linspace(0.0, 1.0, 3001)[None, :]
    sigma = np.linspace(0.0, 1.0, 3001)[:, None]
    k = np.clip(sigma - eta, 0, None) - (2 - 3 * eta) * sigma**2 - (2 * eta - 1) * sigma**3
    assert np.abs(k).max() == pytest.approx(4 / 27, abs=1e-6)
    assert VARIATION_CONSTANT == 4 / 27


def test_a_jump_costs_at_most_four_27ths_of_h_over_tau():
    # q jumps from 0 to J within the first substep of a block: the oldest block carries the
    # whole variation J, and as the trailing edge sweeps it the error reaches (4/27)(h/τ) J
    # (k_σ at η → 0, σ = 1/3), whatever the steepness, where D h²/(16τ) = (b/16)(h/τ) J.
    J = 5.0
    window, tau, m, dt, b = window_of_blocks_of_64()
    k0 = 5 * b
    q = np.where(np.arange(k0 + m + 3 * b) > k0, J, 0.0)
    err = np.abs(run(window, q)[:, 0] - exact_window(q, dt, tau)).max()
    bound = window.layout.variation_bound(J)
    assert bound == pytest.approx(4 / 27 * b * dt / tau * J, rel=1e-12)
    assert window.layout.jump_error == pytest.approx(bound / J, rel=1e-12)
    assert err <= bound * (1 + 1e-9)
    # The jump spreads over the first of b substeps (η in [0, 1/b], |dk/dη| < 1 there): sharp
    # up to O(1/b); measured 0.961 of the bound at b = 64.
    assert err >= (1 - 3 / b) * bound
    assert window.error_bound(J / dt) > 2 * bound


def test_window_cost_summary():
    exact = IncubationWindow(1, tau=1.0, dt=0.1).layout.summary()
    assert exact == {"window_mode": "exact", "window_block_size": 1, "window_blocks": 10, "window_max_blocks": 32,
                     "window_error_bound_per_rate": 0.0, "window_error_bound_relative": 0.0}
    blocked = IncubationWindow(1, tau=1.0, dt=1e-3, max_blocks=10).layout.summary()
    assert (blocked["window_mode"], blocked["window_block_size"], blocked["window_blocks"]) == ("block", 100, 10)
    assert blocked["window_error_bound_per_rate"] == pytest.approx(0.1**2 / 16, rel=1e-12)
    assert blocked["window_error_bound_relative"] == pytest.approx(4 / 27 * 0.1, rel=1e-12)


@settings(max_examples=60, deadline=None)
@given(samples=st.lists(st.floats(-1e3, 1e3, allow_nan=False), min_size=2, max_size=60),
       m=st.floats(0.5, 40.0),
       tau=st.floats(1e-7, 1e2))
def test_property_exact_mode_matches_brute_force(samples, m, tau):
    dt = tau / m
    window = IncubationWindow(1, tau, dt, max_blocks=64)  # ceil(m) <= 40 < 64: exact mode
    assert window.block_size == 1
    w = run(window, samples)[:, 0]
    scale = max(1.0, max(abs(s) for s in samples))
    for step in range(len(samples)):
        # round-off of short sums at the scale of the samples
        assert w[step] == pytest.approx(brute_force_window(samples, dt, tau, step),
                                        abs=1e-12 * scale)


# ---------------------------------------------------------- state, drift, crossings
def test_state_round_trip_is_bitwise():
    rng = np.random.default_rng(11)
    window = IncubationWindow(5, tau=1.0, dt=1.0 / 333.3, max_blocks=8)
    assert window.block_size > 1
    window.reset(rng.standard_normal(5))
    for _ in range(500):
        window.push(rng.standard_normal(5))
    saved = window.state()
    future = rng.standard_normal((300, 5))
    first = []
    for q in future:
        window.push(q)
        first.append((window.value.copy(), window.previous_value.copy()))
    window.set_state(saved)
    assert window.step == 500
    for q, (value, previous) in zip(future, first, strict=True):
        window.push(q)
        np.testing.assert_array_equal(window.value, value)
        np.testing.assert_array_equal(window.previous_value, previous)
    other = IncubationWindow(5, tau=1.0, dt=1.0 / 300)
    with pytest.raises(InputError, match="state"):
        other.set_state(saved)


@pytest.mark.parametrize("m, pushes, b", [(31.3, 1_000_000, 1), (1000.7, 300_000, 32)])
def test_long_run_does_not_drift(m, pushes, b):
    # Constant history: W = c once t >= τ. Exact mode (b = 1) adds and
    # subtracts every substep, the worst case for drift.
    c = np.array([1.0, -2.5, 1e3, 7.77e-3])
    window = IncubationWindow(4, tau=1.0, dt=1.0 / m)
    assert window.block_size == b
    window.reset(c)
    for _ in range(pushes):
        window.push(c)
    # re-sums bound the round-off to ~512 additions between them: 1e-12 relative
    np.testing.assert_allclose(window.value, c, rtol=1e-12)


def test_crossing_reports_once_with_fraction():
    tau, dt = 1.0, 0.02
    window = IncubationWindow(3, tau, dt)
    window.reset()
    rates = np.array([10.0, 1.0, -10.0])
    threshold = 0.5
    seen = {}
    for k in range(1, 100):
        window.push(rates * k * dt)
        idx, theta = window.crossing(threshold)
        assert np.all((theta > 0) & (theta <= 1))
        for i, th in zip(idx, theta, strict=True):
            assert i not in seen  # W rises monotonically: one crossing each
            seen[i] = (k - 1) * dt + th * dt
    assert sorted(seen) == [0, 1]  # compression never reaches a tensile threshold
    for i in (0, 1):
        # |W''| <= σ̇/τ, so the linear interpolation of W is off by at most
        # σ̇Δt²/(8τ) in W; W' >= σ̇(t* - Δt)/τ on the last substep turns that
        # into |δt| <= Δt²/(8(t* - Δt)).
        t_star = ramp_fracture_time(rates[i], threshold, tau)
        assert abs(seen[i] - t_star) <= dt**2 / (8 * (t_star - dt))


@pytest.mark.parametrize("threshold", [0.5, np.array([0.7, 0.5, 0.9])])
def test_crossing_is_the_scan_s_whatever_the_largest_value(threshold):
    # crossing() skips the scan while every W is below the smallest threshold; the crossings it
    # reports must be those of the scan (count_crossings/fill_crossings) at every substep, NaN
    # samples included (they make the max NaN: the scan runs).
    from icrit.criterion.kernels import count_crossings

    window = IncubationWindow(3, 1.0, 0.05)
    window.reset()
    rates = np.array([10.0, 4.0, -3.0])
    thr = np.asarray(threshold, dtype=float).reshape(-1)
    found = []
    for k in range(1, 60):
        sample = rates * k * 0.05
        if k == 30:
            sample[2] = np.nan
        window.push(sample)
        idx, _ = window.crossing(threshold)
        scan = count_crossings(window.previous_value, window.value, thr, 3 // thr.size)
        assert len(idx) == scan
        found.extend(idx.tolist())
    assert sorted(found) == [0, 1]


def test_element_stress_window_per_cell_strength():
    # form (5): 3 cells x 2 directions, one strength per cell
    window = ElementStressWindow(3, 2, tau=1.0, dt=0.25)
    window.reset()
    sigma = np.array([[1.5, 3.0], [3.0, 0.5], [3.0, 3.0]])
    strength = np.array([1.0, 1.0, 5.0])
    found = []
    for _ in range(8):
        window.push(sigma)
        cells, dirs, theta = window.crossing(strength)
        found += list(zip(cells.tolist(), dirs.tolist(), strict=True))
    # constant σ from t = 0+: W → σ, crossing σc when σ >= σc
    assert sorted(found) == [(0, 0), (0, 1), (1, 0)]
    np.testing.assert_allclose(window.value, sigma, rtol=1e-14)
    with pytest.raises(InputError, match="sigma"):
        window.push(np.zeros((2, 3)))


def test_crack_tip_window_scalar_history():
    # K = 5 from t = Δt on, ramping from 0 over the first substep:
    # W(t) = 5 (t - Δt/2)/τ for Δt <= t <= τ, then 5 once t >= τ + Δt.
    window = CrackTipWindow(tau=2.0, dt=0.01)
    window.reset(0.0)
    for _ in range(100):
        window.push(5.0)
    assert window.value[0] == pytest.approx(5.0 * (1.0 - 0.005) / 2.0, rel=1e-13)
    for _ in range(110):
        window.push(5.0)
    assert window.value[0] == pytest.approx(5.0, rel=1e-13)


def test_reset_quantities_zeroes_history():
    rng = np.random.default_rng(5)
    tau, dt = 1.0, 1.0 / 20.5
    q = rng.standard_normal((120, 2))
    window = IncubationWindow(2, tau, dt)
    window.reset(q[0])
    for k in range(1, 60):
        window.push(q[k])
    window.reset_quantities([1])
    assert window.value[1] == 0.0 and window.previous_value[1] == 0.0
    for k in range(60, 120):
        window.push(q[k])
    # quantity 1 sees a history that is zero up to t_59 and the samples after
    zeroed = q[:, 1].copy()
    zeroed[:60] = 0.0
    assert window.value[1] == pytest.approx(exact_window(zeroed, dt, tau)[-1], abs=1e-13)
    assert window.value[0] == pytest.approx(exact_window(q[:, 0], dt, tau)[-1], abs=1e-13)


def test_memory_per_quantity():
    assert IncubationWindow(1, 1.0, 1e-3).nbytes_per_quantity == 8 * (2 * 32 + 6)
    assert IncubationWindow(1, 1.0, 0.1).nbytes_per_quantity == 8 * (10 + 4)


@pytest.mark.parametrize("kwargs, field", [
    (dict(n=0, tau=1.0, dt=0.1), "window.n"),
    (dict(n=1, tau=-1.0, dt=0.1), "window.tau"),
    (dict(n=1, tau=1.0, dt=float("nan")), "window.dt"),
    (dict(n=1, tau=1.0, dt=0.1, max_blocks=1), "window.max_blocks"),
])
def test_window_rejects_bad_parameters(kwargs, field):
    with pytest.raises(InputError) as info:
        IncubationWindow(**kwargs)
    assert info.value.field == field


def test_push_and_threshold_shape_errors():
    window = IncubationWindow(6, 1.0, 0.1)
    with pytest.raises(InputError, match="q"):
        window.push(np.zeros(5))
    with pytest.raises(InputError, match="threshold"):
        window.crossing(np.ones(4))
    with pytest.raises(InputError, match="qdot_max"):
        window.error_bound(-1.0)


# ---------------------------------------------------------- ahead average (form 1)
def test_ahead_average_partly_covered_cells():
    x0 = [2.5, 0.0, 1.0, 5.0]      # unsorted; the last cell lies outside
    x1 = [3.0, 1.0, 2.5, 6.0]
    values = [4.0, 1.0, -2.0, 1e9]
    # [0.3, 2.7]: 0.7 of cell [0,1], all 1.5 of [1,2.5], 0.2 of [2.5,3]
    expected = (0.7 * 1.0 + 1.5 * -2.0 + 0.2 * 4.0) / 2.4
    assert ahead_average(x0, x1, values, 0.3, 2.4) == pytest.approx(expected, rel=1e-14)
    # a single cell holding the whole interval
    assert ahead_average([0.0], [10.0], [3.5], 2.0, 1.0) == pytest.approx(3.5, rel=1e-15)


@pytest.mark.parametrize("x0, x1, x_tip, d, what", [
    ([0.0, 1.2], [1.0, 2.0], 0.5, 1.0, "gap"),
    ([0.0, 1.0], [1.0, 2.0], 0.5, 2.0, "not covered"),
    ([0.0, 1.0], [1.0, 2.0], -0.5, 1.0, "not covered"),
    ([0.0, 0.8], [1.0, 2.0], 0.5, 1.0, "overlap"),
])
def test_ahead_average_rejects_bad_cells(x0, x1, x_tip, d, what):
    with pytest.raises(InputError, match=what) as info:
        ahead_average(x0, x1, [1.0, 1.0], x_tip, d)
    assert info.value.field == "cells"


def test_ahead_average_rejects_bad_arguments():
    with pytest.raises(InputError) as info:
        ahead_average([0.0], [1.0], [1.0], 0.0, 0.0)
    assert info.value.field == "d"
    with pytest.raises(InputError):
        ahead_average([1.0], [0.0], [1.0], 0.0, 0.5)
    with pytest.raises(InputError):
        ahead_average([0.0, 1.0], [1.0, 2.0], [1.0], 0.0, 0.5)
