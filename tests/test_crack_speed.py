"""The steady crack-speed laws of the incubation-time criterion, checked on the line model.

The line model (:class:`icrit.criterion.crack_speed.LineModel`) runs the release algorithm of the
crack-line rule with the rule's own windows in a prescribed K field; the laws are the closed forms
derived in :mod:`icrit.criterion.crack_speed`.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from icrit.criterion.crack_speed import (
    LineModel,
    causal_window_mean,
    steady_sif,
    steady_speed,
    window_weight,
)
from icrit.errors import InputError
from icrit.model.materials import get_material
from icrit.rules.crack_line import advance_speeds

HOMALITE = get_material("homalite-100")

#: Substeps per τ of the line-model runs: the release comes at the end of the substep in which the
#: window is met, which lengthens each release interval by a fraction of a substep; the speed error
#: is O(Δt/Δ) (measured 1.03 % at K = 5 K_IC, Δ = 32 Δt, and 4 % at 200 substeps per τ).
PER_TAU = 800


def _line_speed(kappa, **options):
    m = HOMALITE
    # 25 τ: at least 25 advances at the slowest (K = 1.05 K_IC), the steady half measured.
    run = LineModel(m, lambda t: kappa * m.K_IC, m.tau / PER_TAU, points=80, **options).run(25 * m.tau)
    return run.steady_speed()


@pytest.mark.parametrize("kappa", [1.05, 1.2, 1.5, 2.0, 3.0, 5.0])
def test_line_model_follows_the_steady_law(kappa):
    m = HOMALITE
    v = _line_speed(kappa)
    # The exact discrete law (whole and fractional N): within the O(Δt/Δ) lag above (<= 1.03 %).
    # (The exact law is at most 2.9 % below (d/τ)(K/K_IC)²: the next test.)
    assert v == pytest.approx(steady_speed(kappa * m.K_IC, m), rel=0.015)


def test_the_law_is_exact_at_whole_N_and_below_between():
    m = HOMALITE
    unit = m.d / m.tau
    for n in range(1, 30):
        assert steady_speed(math.sqrt(n) * m.K_IC, m) == pytest.approx(n * unit, rel=1e-12)
    kappas = np.linspace(1.0, 6.0, 501)
    ratio = np.array([steady_speed(k * m.K_IC, m) for k in kappas]) / (unit * kappas**2)
    assert np.all(ratio <= 1 + 1e-12)
    # The largest gap, between N = 1 and 2 (the chord of √ is furthest below it there).
    assert 0.97 < ratio.min() < 0.975
    # No steady run below K_IC; the curve starts at (K_IC, d/τ).
    assert steady_speed(0.99 * m.K_IC, m) == 0.0
    assert steady_speed(m.K_IC, m) == pytest.approx(unit, rel=1e-12)


@pytest.mark.parametrize("history", ["point", "reset"])
def test_steady_sif_inverts_steady_speed(history):
    m = HOMALITE
    for kappa in (1.01, 1.3, 2.0, 2.7, 4.5):
        v = steady_speed(kappa * m.K_IC, m, history=history)
        assert steady_sif(v, m, history=history) == pytest.approx(kappa * m.K_IC, rel=1e-10)
    for ell in (0.5, 3.0):
        v = steady_speed(2.3 * m.K_IC, m, release_length=ell * m.d)
        assert steady_sif(v, m, release_length=ell * m.d) == pytest.approx(2.3 * m.K_IC, rel=1e-10)


@pytest.mark.parametrize("kappa", [1.2, 2.0, 4.0])
def test_reset_history_law(kappa):
    m = HOMALITE
    # (d/τ)(K/K_IC): each window holds only its own interval; same O(Δt/Δ) lag as above.
    assert _line_speed(kappa, history="reset") == pytest.approx(m.d / m.tau * kappa, rel=0.015)
    assert steady_speed(kappa * m.K_IC, m, history="reset") == pytest.approx(m.d / m.tau * kappa, rel=1e-12)


def test_travelling_window_runs_one_release_per_substep():
    m = HOMALITE
    for per in (200, 800):
        run = LineModel(m, lambda t: 2 * m.K_IC, m.tau / per, history="tip", points=80).run(40 * m.tau)
        # After the window first meets σc, it is met again in every substep: v = d/Δt, set by Δt alone.
        assert run.steady_speed() == pytest.approx(m.d / (m.tau / per), rel=1e-9)
        assert steady_speed(2 * m.K_IC, m, history="tip", dt=m.tau / per) == pytest.approx(m.d * per / m.tau)
    # Below K_IC it never starts.
    assert LineModel(m, lambda t: 0.95 * m.K_IC, m.tau / 200, history="tip").run(5 * m.tau).times.size == 0


@pytest.mark.parametrize("ell", [0.5, 4.0, 10.0])
@pytest.mark.parametrize("kappa", [1.2, 4.0])
def test_release_length_law(ell, kappa):
    m = HOMALITE
    length = ell * m.d
    law = steady_speed(kappa * m.K_IC, m, release_length=length)
    # The exact sum over the past release intervals: within the O(Δt/Δ) lag.
    assert _line_speed(kappa, release_length=length) == pytest.approx(law, rel=0.015)
    # Between (L/τ)κ (the present interval only) and the telescoped law of L = d scaled by L/d.
    assert length / m.tau * kappa <= law * (1 + 1e-12)
    if ell >= 1:
        assert law <= length / m.tau * kappa**2 * (1 + 1e-12)


def test_release_length_law_tends_to_the_present_interval():
    m = HOMALITE
    gaps = [steady_speed(2 * m.K_IC, m, release_length=ell * m.d) / (ell * m.d / m.tau * 2) - 1
            for ell in (10, 100, 1000, 10000)]
    # S(N) ≈ 1 + √(N/ℓ): the gap shrinks like ℓ^-1/2.
    assert all(a > b > 0 for a, b in zip(gaps, gaps[1:], strict=False))
    assert gaps[-1] < 0.03


@pytest.mark.parametrize("pressure", [5.0e6, 20.0e6])
def test_face_pressure_replaces_sigma_c(pressure):
    m = HOMALITE
    v = _line_speed(3.0, face_pressure=pressure)
    assert v == pytest.approx(steady_speed(3 * m.K_IC, m, face_pressure=pressure), rel=0.015)
    # v = 2K²/(π(σc + p)²τ) at whole N: the σc of the law becomes σc + p.
    kappa_eff = 3.0 * m.sigma_c / (m.sigma_c + pressure)
    assert steady_speed(3 * m.K_IC, m, face_pressure=pressure) == pytest.approx(
        steady_speed(kappa_eff * m.K_IC, m), rel=1e-12)


def test_causal_window_mean_predicts_the_speed_under_a_changing_K():
    m = HOMALITE

    def sif(t):
        return m.K_IC * (1.5 + 2.5 * t / (10 * m.tau))

    run = LineModel(m, sif, m.tau / PER_TAU, points=400).run(10 * m.tau)
    speeds = advance_speeds(run.times, run.positions, 5)
    samples = np.linspace(0.0, 10 * m.tau, 4001)
    k_w = causal_window_mean(samples, sif(samples), m.tau, d=m.d, advance_times=run.times,
                             advance_x=run.positions, x_start=0.0, at=run.times)
    late = slice(len(speeds) // 3, None)
    with_mean = speeds[late] / np.array([steady_speed(k, m) for k in k_w[late]]) - 1
    with_now = speeds[late] / np.array([steady_speed(sif(t), m) for t in run.times[late]]) - 1
    # The law at the causal window mean follows the speed (measured within 0.5 % on average);
    # the law at the K of the moment is 6 % high: the window weighs the past.
    assert np.mean(np.abs(with_mean)) < 0.01
    assert np.mean(with_now) < -0.04


def test_causal_window_mean_weights():
    # K is linear between the samples (every 0.01): each jump below is a ramp over one sample
    # interval, whose integral is its mean, 1.5 × 0.01; the expected values are exact.
    t = np.linspace(0.0, 10.0, 1001)
    k = np.where(t < 5.0, 1.0, 2.0)
    # A standing tip: the plain causal mean over [t − τ, t] (τ = 2), K before t = 0 counts 0 (or `before`).
    assert causal_window_mean(t, k, 2.0, at=[6.0])[0] == pytest.approx((0.99 + 0.015 + 2.0) / 2, rel=1e-9)
    assert causal_window_mean(t, k, 2.0, at=[1.0])[0] == pytest.approx(0.5, rel=1e-12)
    assert causal_window_mean(t, k, 2.0, at=[1.0], before=1.0)[0] == pytest.approx(1.0, rel=1e-12)
    # A steady run, one release of d per unit time from x = 0: the weights of the past intervals are
    # √(j+1) − √j, summing to √4 = 2 over a window of four; K = 2 up to t = 7 and 1 in the present
    # interval [7, 8): (2 (√4 − 1) + 0.015 + 0.99) / 2.
    times = np.arange(1.0, 11.0)
    x = np.arange(1.0, 11.0)
    k = np.where(t <= 7.0, 2.0, 1.0)
    now = [8.0 - 1e-9]
    value = causal_window_mean(t, k, 4.0, d=1.0, advance_times=times, advance_x=x, x_start=0.0, at=now)
    assert value[0] == pytest.approx((2.0 + 0.015 + 0.99) / 2, rel=1e-8)
    # "reset": only the present interval; "tip": the plain mean over the four intervals.
    assert causal_window_mean(t, k, 4.0, advance_times=times, advance_x=x, history="reset",
                              at=now)[0] == pytest.approx(0.015 + 0.99, rel=1e-8)
    assert causal_window_mean(t, k, 4.0, advance_times=times, advance_x=x, history="tip",
                              at=now)[0] == pytest.approx((6.0 + 0.015 + 0.99) / 4, rel=1e-8)
    assert float(window_weight(0.0)) == 1.0


@pytest.mark.parametrize("call, field", [
    (lambda m: steady_speed(math.nan, m), "K"),
    (lambda m: steady_speed(m.K_IC, m, history="window"), "criterion.history"),
    (lambda m: steady_speed(m.K_IC, m, release_length=-1.0), "criterion.release_length"),
    (lambda m: steady_speed(2 * m.K_IC, m, history="tip"), "dt"),
    (lambda m: steady_sif(math.inf, m), "speed"),
    (lambda m: causal_window_mean([0.0, 1.0], [1.0], 1.0), "values"),
    (lambda m: causal_window_mean([0.0, 1.0], [1.0, 1.0], 1.0, advance_times=[0.5], advance_x=[1.0]), "d"),
])
def test_bad_input_is_refused(call, field):
    with pytest.raises(InputError) as info:
        call(HOMALITE)
    assert info.value.field == field
