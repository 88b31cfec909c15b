r"""The speed of a crack grown by the incubation-time criterion: the steady laws and a line model.

A crack grown along a line by node release is checked at its tip every substep and
advances by L (the release length, d by default) each time the criterion holds there.
In a K-dominated field, σyy = K/√(2πr) ahead of a tip whatever its speed, the stress
averaged over [x, x + d] at a distance r = x − x_tip ahead of the tip is

.. math:: \bar\sigma(r) = \sigma_c \frac{K}{K_{IC}}\, w(r/d), \qquad
          w(\rho) = \sqrt{\rho + 1} - \sqrt{\rho},

since σc = K_IC √(2/(πd)) (d = (2/π) K_IC²/σc²). Form (1) at the point x_n that is the
tip now reads the window of that point's own stress, σ̄ at its distance from wherever the
tip was at each instant of the last τ:

.. math:: W = \frac{\sigma_c}{K_{IC}} \frac{1}{\tau}\int_{t-\tau}^{t} K(t')\,
          w\!\left(\frac{x_n - x_{tip}(t')}{d}\right) dt' \ \ge\ \sigma_c .

The steady law (``history = "point"``, criterion (1) as written)
    A crack that advances by L = d every Δ = d/v under a steady K: during the j-th release
    interval before the present the tip was j d behind x_n, and with N = τ/Δ = vτ/d whole
    the window sum telescopes, Σ_{j<N} (√(j+1) − √j) = √N, so W = σc (K/K_IC)/√N and the
    criterion holds when √N = K/K_IC:

    .. math:: v = \frac{d}{\tau}\left(\frac{\bar K}{K_{IC}}\right)^2
              = \frac{2 \bar K^2}{\pi \sigma_c^2 \tau} .

    d and the mesh drop out. Between whole N (N = n + f) the window holds n whole intervals
    and a fraction f of the next, and the criterion is κ = K/K_IC = N / (√n + f(√(n+1) − √n)):
    the chord of √ lies below it, so the exact speed is at most 2.9 % below the law (at
    N ≈ 1.5) and equal to it at every whole N. No steady run exists below K_IC: for N < 1
    the window holds only the present interval and W = σc κ N/N, so the steady curve starts
    at (K_IC, d/τ). :func:`steady_speed` and :func:`steady_sif` are this exact relation and
    its inverse.

    When K changes, the criterion is a weighted mean: K̄_w = ∫K w dt' / ∫w dt' over the
    window, with the weights w of the past release intervals (√(j+1) − √j for the j-th one,
    → 1/(2√(uΔ)) of the time u before the present), and the crack advances when
    K̄_w ∫w dt'/τ = K_IC, i.e. at the law's speed for K̄ = K̄_w (:func:`causal_window_mean`).
    It is causal — it weighs the past, most the present interval — not a centred mean.

    Loaded faces up to the tip (a pressure p on the faces the crack opens) add −p to σyy
    ahead of the tip, so σc is replaced by σc + p: κ = (K/K_IC) σc/(σc + p)
    (``face_pressure``).

Variants (not criterion (1) as written), the law of each derived the same way
    ``history = "reset"``: the window of a point starts when it becomes the tip. It holds
    only the present interval, σ̄ = σc κ from then on: the criterion holds after
    Δ = τ/κ (κ >= 1), so v = (L/τ)(K̄/K_IC), K̄ the plain mean since the tip arrived; form
    (3), whose K_I window restarts at each advance, follows the same law.

    ``history = "tip"``: one window that travels with the tip and is never reset: it holds
    σ̄(0) = σc κ of whichever point was the tip, so once the τ-mean of K reaches K_IC it is
    met again at the first substep after every advance: the crack runs one release length
    per substep, v = L/Δt, a speed set by the time step alone (discretisation-dependent by
    construction; in a finite-element run the stress of a newly released tip takes some
    substeps to concentrate, which slows it, see the measured figures in the README).

    ``release_length = L ≠ d`` with ``history = "point"``: the tip was j L behind during
    the j-th interval, w_j = √(jℓ + 1) − √(jℓ) with ℓ = L/d, and the criterion holds at
    κ = N / S(N), S(N) = Σ_{j<n} w_j + f w_n (N = n + f = τ/Δ, v = N L/τ). For ℓ = 1 this is
    the law above; the past intervals weigh w_j ≈ 1/(2√(jℓ)), S(N) ≈ 1 + √(N/ℓ), so for ℓ ≫ κ²
    only the present interval counts and v → (L/τ)(K/K_IC) (at ℓ = 10 the exact law is still
    1.20 × that at κ = 2 and 1.51 × at κ = 4).

:class:`LineModel` runs the algorithm itself — candidate points every L along a line, each
with its own :class:`~icrit.criterion.window.IncubationWindow`, the stress of a prescribed
K(t) field, release at the end of the substep in which the window at the tip is met — so
the laws are checked on the windows the rules use.

Examples
--------
>>> from icrit.model.materials import get_material
>>> m = get_material("homalite-100")
>>> round(steady_speed(2 * m.K_IC, m) / (m.d / m.tau), 12)          # N = 4: exact
4.0
>>> round(steady_speed(2 * m.K_IC, m, history="reset") / (m.d / m.tau), 12)
2.0
>>> round(steady_sif(9 * m.d / m.tau, m) / m.K_IC, 12)
3.0
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from icrit.criterion.crossing import crossing_time
from icrit.criterion.forms import form_number
from icrit.criterion.window import IncubationWindow
from icrit.errors import InputError

__all__ = ["HISTORIES", "checked_history", "steady_speed", "steady_sif", "window_weight", "causal_window_mean",
           "LineModel", "LineRun"]

#: Whose window form (1) reads at the tip: ``"point"`` (each point's own, from t = 0: criterion (1) as
#: written), ``"reset"`` (a point's window starts when it becomes the tip), ``"tip"`` (one window
#: that travels with the tip). The last two are variants, not criterion (1) as written.
HISTORIES = ("point", "reset", "tip")


def checked_history(history: str) -> str:
    """``history`` if it is one of :data:`HISTORIES`, else an :class:`~icrit.errors.InputError`."""
    if history not in HISTORIES:
        raise InputError("criterion.history", history, "one of " + ", ".join(repr(h) for h in HISTORIES))
    return history


def window_weight(rho):
    """The K-field shape of the stress averaged over d at ρ = r/d ahead of the tip: √(ρ+1) − √ρ.

    ``σ̄ = σc (K/K_IC) w(ρ)``; w(0) = 1 (the tip's own interval).

    Examples
    --------
    >>> float(window_weight(0.0)), round(float(window_weight(3.0)), 12)
    (1.0, 0.267949192431)
    """
    rho = np.maximum(np.asarray(rho, dtype=float), 0.0)
    # Written as 1/(√(ρ+1) + √ρ): no cancellation far from the tip.
    return 1.0 / (np.sqrt(rho + 1.0) + np.sqrt(rho))


def _ratio(k: float, material, face_pressure: float) -> float:
    """κ = (K/K_IC) σc/(σc + p)."""
    if not math.isfinite(face_pressure) or face_pressure <= -material.sigma_c:
        raise InputError("face_pressure", face_pressure, f"a finite pressure > -sigma_c = {-material.sigma_c:g} Pa")
    return float(k) / material.K_IC * material.sigma_c / (material.sigma_c + face_pressure)


def _release_ratio(material, release_length) -> tuple[float, float]:
    """(L, ℓ = L/d)."""
    length = material.d if release_length is None else float(release_length)
    if not (math.isfinite(length) and length > 0):
        raise InputError("criterion.release_length", release_length, "a length > 0 m")
    return length, length / material.d


def _point_intervals(kappa: float, ell: float) -> float:
    """N = τ/Δ at which κ S(N) = N (the point history; S the window sum of the weights); κ >= 1."""
    if ell == 1.0:
        # S(n) = √n: n = floor(κ²), then the linear piece in closed form.
        n = math.floor(kappa * kappa + 1e-12)
        a, b = math.sqrt(n), math.sqrt(n + 1) - math.sqrt(n)
        return n + (kappa * a - n) / (1.0 - kappa * b)
    # N / S(N) increases with N (each piece has a positive slope since the weights decrease): the
    # first whole n with n / S(n) > κ bounds the piece [n - 1, n] that holds the root.
    total, n = 0.0, 0
    while True:
        w = float(window_weight(n * ell))
        if (n + 1) > kappa * (total + w):
            # On [n, n + 1): n + f = κ (total + f w).
            return n + (kappa * total - n) / (1.0 - kappa * w)
        total += w
        n += 1
        if n > 10**7:
            raise InputError("K", kappa, "a load with fewer than 1e7 release intervals per tau")


def steady_speed(k: float, material, *, form: str = "1", history: str = "point", release_length=None,
                 face_pressure: float = 0.0, dt: float | None = None) -> float:
    """The speed (m/s) of a steady crack under a steady K (Pa√m): the module's laws.

    Parameters
    ----------
    k : float
        K̄, the dynamic stress-intensity factor (its causal window mean for form (1)).
    material : Material
        d, τ, σc and K_IC.
    form : {"1", "3"}
        The form that advances the tip (by name or number). Form (3) restarts its window at
        each advance: the ``"reset"`` law.
    history : {"point", "reset", "tip"}
        Whose window form (1) reads (:data:`HISTORIES`).
    release_length : float, optional
        L, the advance per release (m; default d).
    face_pressure : float
        A pressure on the faces up to the tip (Pa): σc becomes σc + p.
    dt : float, optional
        The substep (s): ``history = "tip"`` runs one L per substep.

    Returns
    -------
    float
        0 below the threshold (no steady run), else the speed.

    Examples
    --------
    >>> from icrit.model.materials import get_material
    >>> m = get_material("homalite-100")
    >>> round(steady_speed(1.5 * m.K_IC, m) / (m.d / m.tau), 4)      # (K/K_IC)² = 2.25: just below it
    2.2319
    >>> steady_speed(0.9 * m.K_IC, m)
    0.0
    """
    form = form_number(form, "criterion.form", allowed=("1", "3"))
    history = checked_history(history)
    length, ell = _release_ratio(material, release_length)
    kappa = _ratio(k, material, face_pressure) if form == "1" else float(k) / material.K_IC
    if not math.isfinite(kappa):
        raise InputError("K", k, "a finite stress-intensity factor in Pa m^0.5")
    if kappa < 1.0:
        return 0.0
    if form == "3" or history == "reset":
        return length / material.tau * kappa
    if history == "tip":
        if dt is None or not (math.isfinite(dt) and dt > 0):
            raise InputError("dt", dt, "the substep in s (> 0): the travelling window runs one release per substep")
        return length / dt
    return _point_intervals(kappa, ell) * length / material.tau


def steady_sif(speed: float, material, *, form: str = "1", history: str = "point", release_length=None,
               face_pressure: float = 0.0) -> float:
    """The steady K (Pa√m) at which a crack runs at ``speed`` (m/s): the inverse of :func:`steady_speed`.

    Speeds below the slowest steady one (L/τ for the point law, none for the others) give K_IC
    (scaled by (σc + p)/σc): the criterion then holds at K_IC for any of them.

    Examples
    --------
    >>> from icrit.model.materials import get_material
    >>> m = get_material("homalite-100")
    >>> round(steady_sif(4 * m.d / m.tau, m) / m.K_IC, 12)
    2.0
    """
    form = form_number(form, "criterion.form", allowed=("1", "3"))
    history = checked_history(history)
    length, ell = _release_ratio(material, release_length)
    if not (math.isfinite(speed) and speed >= 0):
        raise InputError("speed", speed, "a speed >= 0 m/s")
    scale = material.K_IC * ((material.sigma_c + face_pressure) / material.sigma_c if form == "1" else 1.0)
    intervals = speed * material.tau / length
    if history == "tip" and form == "1":
        raise InputError("criterion.history", history, "'point' or 'reset' (the travelling window has no K-v law)")
    if intervals <= 1.0:
        return scale
    if form == "3" or history == "reset":
        return scale * intervals
    n = math.floor(intervals)
    f = intervals - n
    weights = window_weight(np.arange(n + 1) * ell)
    return scale * intervals / (float(weights[:n].sum()) + f * float(weights[n]))


# ------------------------------------------------------------------ the causal window mean
def _tip_position(advance_times, advance_x, x_start):
    t = np.asarray(advance_times, dtype=float)
    x = np.asarray(advance_x, dtype=float)
    if t.shape != x.shape:
        raise InputError("advance_x", x.shape, f"one position per advance time ({t.shape})")

    def at(times):
        index = np.searchsorted(t, times, side="right") - 1
        return np.where(index >= 0, x[np.clip(index, 0, max(len(x) - 1, 0))] if len(x) else x_start, x_start)

    return at


def causal_window_mean(times, values, tau: float, *, d: float | None = None, advance_times=(), advance_x=(),
                       x_start: float | None = None, history: str = "point", at=None,
                       before: float = 0.0) -> np.ndarray:
    """K̄_w(t): the mean of K over the window [t − τ, t] that form (1) at the current tip weighs.

    With ``history = "point"`` the weight of an instant t' is w((x_c − x_tip(t'))/d), x_c the
    tip at t (:func:`window_weight`, 1 while the tip stood at x_c); with ``"reset"`` it is 1
    since the tip reached x_c and 0 before; with ``"tip"`` it is 1 (the plain τ mean). So
    K̄_w is the plain causal τ-mean while the tip stands still, and in a steady run the mean
    with weights √(j+1) − √j over the past release intervals. ``K`` is linear between the
    samples and ``before`` before the first (0 for a run from rest, K(0) after a static
    preload); the mean is ∫K w / ∫w over the whole window.

    Parameters
    ----------
    times, values : array_like
        The K_I samples (s, Pa√m), in time order.
    tau : float
        The incubation time (s).
    d : float, optional
        The unit of the distance weights (needed with ``history = "point"`` and advances).
    advance_times, advance_x : array_like
        The tip ledger: when the tip advanced and to where (m).
    x_start : float, optional
        The tip before the first advance (default: the first advance less d; only its distance
        to the later tips matters).
    history : {"point", "reset", "tip"}
        The weights (above).
    at : array_like, optional
        Where to evaluate (default: the sample times).

    Examples
    --------
    A tip standing still: the plain τ mean of a linear K = t over [t − τ, t] is t − τ/2.

    >>> t = np.linspace(0.0, 4.0, 41)
    >>> round(float(causal_window_mean(t, t, 1.0, at=[3.0])[0]), 12)
    2.5
    """
    history = checked_history(history)
    t = np.asarray(times, dtype=float)
    k = np.asarray(values, dtype=float)
    if t.ndim != 1 or t.shape != k.shape or t.size == 0:
        raise InputError("values", k.shape, f"one K_I sample per time ({t.shape}), at least one")
    if not (math.isfinite(tau) and tau > 0):
        raise InputError("tau", tau, "a time > 0 s")
    good = np.isfinite(k)
    t, k = t[good], k[good]
    a_t = np.asarray(advance_times, dtype=float)
    a_x = np.asarray(advance_x, dtype=float)
    moving = a_t.size > 0 and history != "tip"
    if moving and history == "point" and not (d is not None and math.isfinite(d) and d > 0):
        raise InputError("d", d, "the length d > 0 m that weighs the tip's distance")
    start = (float(a_x[0]) - (d or 0.0)) if x_start is None and a_x.size else (x_start or 0.0)
    tip_at = _tip_position(a_t, a_x, start)
    where = t if at is None else np.asarray(at, dtype=float).reshape(-1)
    out = np.full(where.shape, np.nan)
    for i, now in enumerate(where):
        lo = now - tau
        # Breakpoints: the window's ends, the samples and the advances inside it.
        inner = np.concatenate([t[(t > lo) & (t < now)], a_t[(a_t > lo) & (a_t < now)]]) if moving \
            else t[(t > lo) & (t < now)]
        grid = np.unique(np.concatenate([[lo, now], inner]))
        k_grid = np.interp(grid, t, k)
        widths = np.diff(grid)
        mid = 0.5 * (grid[1:] + grid[:-1])
        if not moving:
            weight = np.ones(mid.shape)
        elif history == "point":
            weight = window_weight((float(tip_at(np.array([now]))[0]) - tip_at(mid)) / d)
        else:
            arrived = float(a_t[a_t <= now].max()) if np.any(a_t <= now) else -math.inf
            weight = (mid >= arrived).astype(float)
        # K linear on each piece (the pieces break at the samples), the weight constant on it.
        piece = np.where(mid < t[0], before, 0.5 * (k_grid[1:] + k_grid[:-1]))
        integral = float(np.sum(weight * piece * widths))
        norm = float(np.sum(weight * widths))
        out[i] = integral / norm if norm > 0 else k_grid[-1]
    return out


# ------------------------------------------------------------------ the line model
@dataclass(frozen=True)
class LineRun:
    """The advances of a :class:`LineModel` run."""

    #: Times of the advances (s).
    times: np.ndarray
    #: Tip positions after them (m).
    positions: np.ndarray
    #: The substep (s).
    dt: float

    def steady_speed(self, skip: float = 0.5) -> float:
        """Mean speed (m/s) over the advances after the first ``skip`` fraction (the start transient);
        0 without two advances there."""
        n = len(self.times)
        first = int(skip * n)
        if n - first < 2:
            return 0.0
        return float((self.positions[-1] - self.positions[first]) / (self.times[-1] - self.times[first]))


class LineModel:
    """The release algorithm of a crack line with a prescribed K(t) field and nothing else.

    Candidate points every ``release_length`` along a line, each with its own incubation window
    (:class:`~icrit.criterion.window.IncubationWindow`, the class the rules use); every substep
    each point's window takes σ̄ = σc (K(t)/K_IC) w(r/d) − p at its distance r ahead of the tip
    (0 behind it), and when the window at the tip meets σc (crossing placed inside the substep,
    :func:`~icrit.criterion.crossing.crossing_time`) the tip moves to the next point at the end
    of the substep, at most once per substep, as :class:`~icrit.rules.crack_line.CrackLineRule`
    does. ``history`` chooses whose window is read (:data:`HISTORIES`).

    Parameters
    ----------
    material : Material
        d, τ, σc, K_IC.
    sif : callable
        K(t) in Pa√m.
    dt : float
        The substep (s).
    history : {"point", "reset", "tip"}
    release_length : float, optional
        L (default d).
    face_pressure : float
        p on the faces up to the tip (Pa).
    points : int
        Candidate points on the line.

    Examples
    --------
    >>> from icrit.model.materials import get_material
    >>> m = get_material("homalite-100")
    >>> run = LineModel(m, lambda t: 2 * m.K_IC, m.tau / 400, points=40).run(30 * m.tau)
    >>> round(run.steady_speed() / steady_speed(2 * m.K_IC, m), 2)     # released a little late: O(Δt/Δ)
    0.99
    """

    def __init__(self, material, sif, dt: float, *, history: str = "point", release_length=None,
                 face_pressure: float = 0.0, points: int = 200):
        self.material = material
        self.sif = sif
        if not (math.isfinite(dt) and dt > 0):
            raise InputError("dt", dt, "a substep > 0 s")
        self.dt = float(dt)
        self.history = checked_history(history)
        self.length, _ = _release_ratio(material, release_length)
        self.face_pressure = float(face_pressure)
        if int(points) < 2:
            raise InputError("points", points, "an integer >= 2")
        self.x = np.arange(int(points)) * self.length

    def run(self, t_end: float) -> LineRun:
        """Run to ``t_end`` (s) or until the tip reaches the last point."""
        m = self.material
        windows = IncubationWindow(len(self.x), m.tau, self.dt)
        windows.reset()
        travelling = IncubationWindow(1, m.tau, self.dt)
        travelling.reset()
        tip, times, positions = 0, [], []
        steps = int(math.ceil(t_end / self.dt - 1e-9))
        for step in range(1, steps + 1):
            now = step * self.dt
            r = self.x - self.x[tip]
            stress = np.where(r >= 0, m.sigma_c * self.sif(now) / m.K_IC * window_weight(r / m.d)
                              - self.face_pressure, 0.0)
            windows.push(stress)
            if self.history == "tip":
                travelling.push(stress[tip:tip + 1])
                value, previous = float(travelling.value[0]), float(travelling.previous_value[0])
            else:
                value, previous = float(windows.value[tip]), float(windows.previous_value[tip])
            if value < m.sigma_c:
                continue
            times.append(crossing_time(now, self.dt, previous, value, m.sigma_c))
            tip += 1
            positions.append(float(self.x[tip]))
            if self.history == "reset":
                windows.reset_quantities([tip])
            if tip == len(self.x) - 1:
                break
        return LineRun(np.asarray(times), np.asarray(positions), self.dt)
