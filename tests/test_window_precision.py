"""Float32 rings of the incubation-time window (``ring_precision="float32"``).

The rings of block integrals and block-start samples take most of a window's memory. Kept in
float32 they take half, while the sums and W stay float64. Each ring entry is rounded once, to
2⁻²⁴ ≈ 6e-8 of its size; the window sum adds the entry as the ring keeps it, so a block leaves
the sum exactly as it entered and the error does not grow with the run's length.
"""

from __future__ import annotations

import numpy as np
import pytest

from icrit.criterion.window import IncubationWindow
from icrit.errors import InputError

TAU = 1e-6
# float32 rounding of one ring entry, relative: 2^-24.
UNIT = 2.0**-24


def _history(n_quantities: int, n_steps: int, dt: float) -> np.ndarray:
    """Smooth stress histories of different rates, amplitude ~1e8 Pa (samples, quantities)."""
    t = dt * np.arange(1, n_steps + 1)[:, None]
    rates = np.linspace(0.5, 3.0, n_quantities)[None, :]
    return 1e8 * (np.sin(rates * t / TAU) + 0.3 * np.cos(2.7 * rates * t / TAU) + 0.5)


@pytest.mark.parametrize("dt, expect_exact", [(TAU / 20, True), (TAU / 400, False)])
def test_float32_rings_follow_float64_to_their_rounding(dt, expect_exact):
    n = 16
    windows = {p: IncubationWindow(n, TAU, dt, max_blocks=32, ring_precision=p) for p in ("float64", "float32")}
    for w in windows.values():
        w.reset()
    assert windows["float32"].block_size == 1 if expect_exact else windows["float32"].block_size > 1
    history = _history(n, 40 * int(round(TAU / dt)), dt)      # 40 windows: the rings wrap many times
    worst = 0.0
    for q in history:
        for w in windows.values():
            w.push(q)
        worst = max(worst, float(np.abs(windows["float32"].value - windows["float64"].value).max()))
    scale = float(np.abs(history).max())
    # W is a weighted sum of the ring entries over one window (R <= 33 of them, weights summing to
    # about 1), each rounded by at most UNIT of |q| or of its block's integral: |ΔW| <= 33 UNIT |q|max.
    # The roundings are independent, so what is seen is an order below that bound.
    assert worst <= 33 * UNIT * scale
    assert worst > 0.0                              # the rings are float32 indeed


def test_float32_rings_do_not_drift():
    # A constant sample over 500 windows: W is that constant at every substep, up to the rounding
    # of the ring entries in the current window (no growth with the number of blocks pushed).
    dt = TAU / 400
    w = IncubationWindow(4, TAU, dt, max_blocks=32, ring_precision="float32")
    w.reset()
    q = np.full(4, 7.3e7)
    errors = []
    for step in range(500 * 400):
        w.push(q)
        if step % 40000 == 39999:
            errors.append(float(np.abs(w.value - q).max()))
    assert max(errors) <= 33 * UNIT * 7.3e7
    # The last window's error is no larger than the first's beyond one more rounding.
    assert errors[-1] <= errors[0] + 2 * UNIT * 7.3e7


def test_float32_rings_halve_the_history():
    dt = TAU / 400
    w64 = IncubationWindow(1000, TAU, dt, max_blocks=32)
    w32 = IncubationWindow(1000, TAU, dt, max_blocks=32, ring_precision="float32")
    slots = w64._columns.block_start.shape[0]
    # Block mode: 2 rings of `slots` entries, acc and total, and W twice.
    assert w64.nbytes_per_quantity == 8 * 2 * slots + 16 + 16
    assert w32.nbytes_per_quantity == 4 * 2 * slots + 16 + 16
    assert w32.nbytes < 0.6 * w64.nbytes
    assert w32.push_traffic()["block_start"] == w64.push_traffic()["block_start"] // 2


def test_float32_rings_find_the_same_crossing():
    # A ramp q = k t: the windowed mean reaches σc at a time the float32 rings place within the
    # rounding of one ring entry (θ to ~1e-6 of a substep), at the same substep.
    dt = TAU / 300
    rate = 5e13
    sigma_c = 4e7
    found = {}
    for precision in ("float64", "float32"):
        w = IncubationWindow(1, TAU, dt, max_blocks=32, ring_precision=precision)
        w.reset()
        for step in range(1, 2000):
            w.push(np.array([rate * step * dt]))
            idx, theta = w.crossing(sigma_c)
            if idx.size:
                found[precision] = (step, float(theta[0]))
                break
    assert found["float32"][0] == found["float64"][0]
    assert found["float32"][1] == pytest.approx(found["float64"][1], abs=1e-5)


def test_float32_state_round_trip_and_bad_precision():
    dt = TAU / 400
    w = IncubationWindow(3, TAU, dt, ring_precision="float32")
    w.reset()
    for k in range(700):
        w.push(np.array([1.0e7, 2.0e7, 3.0e7]) * (1 + 0.001 * k))
    saved = w.state()
    before = w.value.copy()
    for _ in range(50):
        w.push(np.array([5e7, 5e7, 5e7]))
    w.set_state(saved)
    assert np.array_equal(w.value, before)
    assert w._columns.block_start.dtype == np.float32
    with pytest.raises(InputError, match="ring_precision"):
        IncubationWindow(3, TAU, dt, ring_precision="float16")


def test_a_case_with_float32_windows_finds_the_same_fracture(tmp_path):
    # numerics.window_precision reaches the criterion: the strength-rate bar fractures at the
    # same substep, its time within the rounding of the ring entries (~1e-8 of the window).
    from icrit.model.case import load_case
    from icrit.tools.run import run_case

    summaries = {}
    for precision in ("float64", "float32"):
        case = load_case("strength-rate", [f"numerics.window_precision={precision!r}".replace("'", '"')])
        summaries[precision] = run_case(case, tmp_path / precision, backend="numpy", progress=False)
    a, b = summaries["float64"], summaries["float32"]
    assert b["first_event_time"] == pytest.approx(a["first_event_time"], rel=1e-6)
