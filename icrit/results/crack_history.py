"""Crack histories of a run: initiation, runs of propagation, arrests, speeds and K_I.

From the tip-advance ledger of a crack run (times and positions of the advances, the
events of kind ``"tip-advance"``) and its K_I(t) series: :func:`crack_history` splits
the advances into runs of propagation separated by arrests (:class:`CrackHistory`,
:class:`PropagationRun`), :func:`steady_phase` finds the stretch of a run at
near-constant speed, :func:`window_mean_sif` is the causal window mean K̄_w(t) of K_I that the
criterion at the tip weighs (:func:`icrit.criterion.crack_speed.causal_window_mean`), and
:func:`growth_figures` gives the figures of a crack-growth run's summary and report, with the
steady speed law of :mod:`icrit.criterion.crack_speed` at K̄_w.
:func:`extension_history` and :func:`history_difference` compare the crack-extension
histories of two runs (convergence studies). The speed at each advance is the rule's
own estimate (:func:`icrit.rules.crack_line.advance_speeds`).

Examples
--------
>>> h = crack_history([1, 2, 3, 10, 11], [1, 2, 3, 4, 5], arrest_gap=5.0, window=1)
>>> len(h.runs), h.arrest_times
(2, [3.0])
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from icrit.criterion.crack_speed import causal_window_mean, steady_sif, steady_speed
from icrit.criterion.forms import form_number
from icrit.errors import InputError
from icrit.rules.crack_line import advance_speeds

__all__ = ["PropagationRun", "CrackHistory", "crack_history", "extension_history", "history_difference",
           "moving_average", "window_mean_sif", "steady_phase", "growth_figures", "crack_settings", "run_ledger",
           "run_window_mean", "run_law_speed"]


@dataclass(frozen=True)
class PropagationRun:
    """One run of crack propagation: from an initiation to the next arrest."""

    #: Time of the first advance of the run (initiation or reinitiation), in s.
    start: float
    #: Time of the last advance of the run, in s.
    end: float
    #: Tip position at the start and at the end (m).
    x_start: float
    x_end: float
    #: Number of advances in the run.
    n_advances: int
    #: Mean speed (x_end − x_start)/(end − start) in m/s (NaN for a single advance).
    mean_speed: float
    #: Speed at each advance of the run (:func:`advance_speeds`; NaN for the first).
    speeds: np.ndarray = field(repr=False)
    #: Times of those advances.
    times: np.ndarray = field(repr=False)


@dataclass(frozen=True)
class CrackHistory:
    """The tip-advance ledger of a run split into runs of propagation.

    A gap longer than ``arrest_gap`` between two advances is an arrest: the run before it
    ends at its last advance (the arrest time) and the next advance is a reinitiation.
    """

    #: The runs of propagation, in time order.
    runs: tuple
    #: The gap (s) that separates two runs.
    arrest_gap: float

    @property
    def initiation_time(self) -> float:
        """First advance, in s (NaN without one)."""
        return self.runs[0].start if self.runs else math.nan

    @property
    def arrest_times(self) -> list:
        """End of every run followed by another one (s)."""
        return [r.end for r in self.runs[:-1]]

    @property
    def reinitiation_times(self) -> list:
        """Start of every run after the first (s)."""
        return [r.start for r in self.runs[1:]]

    def as_dict(self) -> dict:
        """Plain figures for a summary (times in s, speeds in m/s)."""
        return {"initiation_time": self.initiation_time,
                "arrest_times": self.arrest_times, "reinitiation_times": self.reinitiation_times,
                "run_mean_speeds": [r.mean_speed for r in self.runs],
                "run_advances": [r.n_advances for r in self.runs],
                "run_starts": [r.start for r in self.runs], "run_ends": [r.end for r in self.runs]}


def crack_history(times, positions, arrest_gap: float, window: int = 3) -> CrackHistory:
    """Split tip advances (times, positions) into runs of propagation separated by arrests.

    Parameters
    ----------
    times, positions : array_like
        The tip-advance events of a run, in time order.
    arrest_gap : float
        A pause longer than this (s) between two advances is an arrest (> 0).
    window : int
        Steps per speed estimate (:func:`advance_speeds`).

    Examples
    --------
    >>> h = crack_history([1, 2, 3, 10, 11], [1, 2, 3, 4, 5], arrest_gap=5.0, window=1)
    >>> h.initiation_time, h.arrest_times, h.reinitiation_times
    (1.0, [3.0], [10.0])
    >>> [r.mean_speed for r in h.runs]
    [1.0, 1.0]
    """
    t = np.asarray(times, dtype=float)
    x = np.asarray(positions, dtype=float)
    if not (math.isfinite(arrest_gap) and arrest_gap > 0):
        raise InputError("arrest_gap", arrest_gap, "a time > 0 s")
    if len(t) == 0:
        return CrackHistory((), float(arrest_gap))
    breaks = np.flatnonzero(np.diff(t) > arrest_gap) + 1
    runs = []
    for part_t, part_x in zip(np.split(t, breaks), np.split(x, breaks), strict=True):
        span = part_t[-1] - part_t[0]
        mean = (part_x[-1] - part_x[0]) / span if span > 0 else math.nan
        runs.append(PropagationRun(start=float(part_t[0]), end=float(part_t[-1]), x_start=float(part_x[0]),
                                   x_end=float(part_x[-1]), n_advances=len(part_t), mean_speed=float(mean),
                                   speeds=advance_speeds(part_t, part_x, window), times=part_t.copy()))
    return CrackHistory(tuple(runs), float(arrest_gap))


# ------------------------------------------------------------------ comparing histories
def extension_history(times, positions, x_start: float):
    """The crack extension as a staircase: breakpoints (times) and the extension after each.

    Returns ``(t, a)`` with ``a[i]`` the extension (m) from ``t[i]`` until ``t[i + 1]``;
    before ``t[0]`` the extension is 0.
    """
    t = np.asarray(times, dtype=float)
    x = np.asarray(positions, dtype=float)
    order = np.argsort(t, kind="stable")
    return t[order], x[order] - float(x_start)


def history_difference(run, reference, t_end: float) -> float:
    """Relative L1 difference of two crack-extension histories over [0, t_end].

    ``run`` and ``reference`` are ``(times, extensions)`` staircases
    (:func:`extension_history`). The result is ``∫|a − a_ref| dt / ∫|a_ref| dt``, both
    integrals exact for the staircases: the area between the two extension-vs-time
    curves over the area under the reference. Two runs whose advances are all shifted
    by δ in time differ by about δ·(final extension)/(mean extension · t_end).

    Examples
    --------
    >>> ref = ([1.0, 2.0], [1.0, 2.0])
    >>> history_difference(([1.5, 2.0], [1.0, 2.0]), ref, 4.0)    # half a unit late on a 5-unit area
    0.1
    """
    t_run, a_run = (np.asarray(v, dtype=float) for v in run)
    t_ref, a_ref = (np.asarray(v, dtype=float) for v in reference)
    if not (math.isfinite(t_end) and t_end > 0):
        raise InputError("t_end", t_end, "a time > 0 s")
    grid = np.unique(np.concatenate([[0.0, t_end], t_run[t_run < t_end], t_ref[t_ref < t_end]]))
    grid = grid[(grid >= 0) & (grid <= t_end)]

    def value(t_break, a, at):
        # Extension in force at each time: the last breakpoint at or before it (0 before the first).
        if len(a) == 0:
            return np.zeros(len(at))
        idx = np.searchsorted(t_break, at, side="right") - 1
        return np.where(idx >= 0, a[np.clip(idx, 0, len(a) - 1)], 0.0)

    left = grid[:-1]
    widths = np.diff(grid)
    a1 = value(t_run, a_run, left)
    a2 = value(t_ref, a_ref, left)
    area = float(np.sum(np.abs(a2) * widths))
    if area <= 0:
        return 0.0 if float(np.sum(np.abs(a1) * widths)) == 0 else math.inf
    return float(np.sum(np.abs(a1 - a2) * widths)) / area


def moving_average(t, values, width: float) -> np.ndarray:
    """Centred moving average of a sampled series over a window of ``width`` (s), by trapezoids.

    A smoothing of a noisy series for the eye; the mean of K_I that the criterion compares with
    K_IC is causal (:func:`window_mean_sif`).
    """
    t = np.asarray(t, dtype=float)
    v = np.asarray(values, dtype=float)
    if len(t) < 2 or width <= 0:
        return v.copy()
    good = np.isfinite(v)
    t, vv = t[good], v[good]
    cumulative = np.concatenate([[0.0], np.cumsum(0.5 * (vv[1:] + vv[:-1]) * np.diff(t))])
    lo = np.clip(t - 0.5 * width, t[0], t[-1])
    hi = np.clip(t + 0.5 * width, t[0], t[-1])
    span = hi - lo
    integral = np.interp(hi, t, cumulative) - np.interp(lo, t, cumulative)
    mean = np.where(span > 0, integral / np.where(span > 0, span, 1.0), vv)
    out = np.full(len(good), np.nan)
    out[good] = mean
    return out


def window_mean_sif(k_times, k_values, advance_times, advance_x, material, *, form: str = "1",
                    history: str = "point", x_start: float | None = None, before: float = 0.0, at=None,
                    release_length=None) -> np.ndarray:
    """K̄_w: the causal window mean of K_I(t) that the criterion at the tip weighs, at the sample times
    (or ``at``).

    Form (1) weighs the past by the tip's distance from the present tip point
    (:func:`~icrit.criterion.crack_speed.causal_window_mean` with ``history``); form (3), whose
    window restarts at each advance, by the time since the tip arrived (the ``"reset"`` weights).
    ``before`` is K_I before the first sample (K_I(0) after a static preload, 0 from rest).
    ``x_start`` is the tip before the first advance (default: the first advance less the release
    length).
    """
    form = form_number(form, "criterion.form", allowed=("1", "3"))
    weights = "reset" if form == "3" else history
    a_x = np.asarray(advance_x, dtype=float)
    if x_start is None and a_x.size:
        x_start = float(a_x[0]) - (material.d if release_length is None else float(release_length))
    if len(k_times) == 0:
        return np.zeros(0)
    return causal_window_mean(k_times, k_values, material.tau, d=material.d, advance_times=advance_times,
                              advance_x=a_x, x_start=x_start, history=weights, at=at, before=before)


def steady_phase(run: PropagationRun, fraction: float = 0.9):
    """The stretch of a run at near-constant speed: the advances from the first to the last
    whose speed is at least ``fraction`` × the run's peak speed.

    Returns ``(start, end, speeds)`` (times in s, the speeds of those advances), or ``None``
    for a run with fewer than three speeds.
    """
    speeds = run.speeds
    good = np.flatnonzero(np.isfinite(speeds))
    if good.size < 3:
        return None
    peak = float(np.max(speeds[good]))
    fast = good[speeds[good] >= fraction * peak]
    first, last = int(fast[0]), int(fast[-1])
    return float(run.times[first]), float(run.times[last]), speeds[first:last + 1]


def growth_figures(advance_times, advance_x, k_times, k_values, material, analysis: str, arrest_gap: float,
                   window: int = 3, form: str = "1", *, history: str = "point", release_length=None,
                   x_start: float | None = None, prefill: bool = False, dt: float | None = None) -> dict:
    """The figures of a crack-growth run, from its tip advances and its K_I(t) series.

    Keys: ``initiation_time``, ``arrest_times``, ``reinitiation_times`` (s);
    ``run_mean_speeds`` (m/s), ``run_mean_speeds_over_c_R`` and ``run_extensions`` (m);
    ``max_advance_speed`` (and ``_over_c_R``, the largest speed estimate at any advance);
    ``sif_at_initiation`` (the last K_I sample before the first advance) and
    ``sif_window_mean_at_initiation`` (K̄_w there);
    ``peak_sif`` (largest K_I sample) and ``peak_sif_mean`` (largest causal window mean K̄_w,
    :func:`window_mean_sif`); and per run the steady phase (:func:`steady_phase`):
    ``steady_start``, ``steady_end``, ``steady_mean_speed``, ``steady_speed_variation`` (max − min
    over the mean), K̄_w at its advances (``steady_sif_min``, ``steady_sif_max`` and their mean
    ``steady_sif_window_mean``), ``steady_speed_law``: the steady speed of the criterion at that
    mean (:func:`icrit.criterion.crack_speed.steady_speed`, with ``form``, ``history`` and
    ``release_length``; the travelling window's law needs the substep ``dt``), and
    ``steady_speed_over_law``; over all advances, K̄_w against the K the inverse law gives for
    each speed (``sif_over_law_p10``, ``sif_over_law_median``, ``sif_over_law_p90``). ``run_sif_mean_min`` and
    ``run_sif_mean_max`` are the extremes of K̄_w over each run.
    """
    history_of_run = crack_history(advance_times, advance_x, arrest_gap, window)
    c_R = material.c_R(analysis)
    out = history_of_run.as_dict()
    out["c_R"] = c_R
    out["run_mean_speeds_over_c_R"] = [s / c_R for s in out["run_mean_speeds"]]
    out["run_extensions"] = [r.x_end - r.x_start for r in history_of_run.runs]
    speeds = np.concatenate([r.speeds for r in history_of_run.runs]) if history_of_run.runs else np.zeros(0)
    speeds = speeds[np.isfinite(speeds)]
    out["max_advance_speed"] = float(speeds.max()) if speeds.size else None
    out["max_advance_speed_over_c_R"] = float(speeds.max()) / c_R if speeds.size else None
    k_t = np.asarray(k_times, dtype=float)
    k_v = np.asarray(k_values, dtype=float)
    a_t = np.asarray(advance_times, dtype=float)
    before = float(k_v[0]) if prefill and len(k_v) else 0.0

    def mean_at(at=None):
        return window_mean_sif(k_t, k_v, a_t, advance_x, material, form=form, history=history, x_start=x_start,
                               before=before, at=at, release_length=release_length)

    k_mean = mean_at()
    # K_I at initiation: the last sample before the first advance (the one after it is the new tip's).
    earlier = k_t < a_t[0] if a_t.size else np.zeros(len(k_t), dtype=bool)
    out["sif_at_initiation"] = float(k_v[earlier][-1]) if earlier.any() else None
    # K̄_w just before each advance: what the criterion met there (the tip has not moved yet).
    just_before = a_t - 1e-9 * material.tau
    k_advance = mean_at(just_before) if a_t.size and len(k_t) else np.zeros(0)
    out["sif_window_mean_at_initiation"] = float(k_advance[0]) if k_advance.size else None
    out["peak_sif"] = float(np.nanmax(k_v)) if len(k_v) else None
    out["peak_sif_mean"] = float(np.nanmax(k_mean)) if len(k_mean) else None
    keys = ("steady_start", "steady_end", "steady_mean_speed", "steady_speed_variation", "steady_sif_min",
            "steady_sif_max", "steady_sif_window_mean", "steady_speed_law", "steady_speed_over_law",
            "run_sif_mean_min", "run_sif_mean_max")
    per_run: dict[str, list[float | None]] = {key: [] for key in keys}
    for run in history_of_run.runs:
        phase = steady_phase(run)
        inside_run = (k_t >= run.start) & (k_t <= run.end)
        if inside_run.any():
            per_run["run_sif_mean_min"].append(float(np.nanmin(k_mean[inside_run])))
            per_run["run_sif_mean_max"].append(float(np.nanmax(k_mean[inside_run])))
        else:
            per_run["run_sif_mean_min"].append(None)
            per_run["run_sif_mean_max"].append(None)
        if phase is None or not len(k_t):
            for key in keys[:9]:
                per_run[key].append(None)
            continue
        start, end, steady = phase
        mean = float(np.mean(steady))
        chosen = (a_t >= start) & (a_t <= end)
        k_steady = k_advance[chosen]
        k_bar = float(np.nanmean(k_steady))
        if history == "tip" and form == "1":
            # The travelling window: one release per substep once it is met, whatever K̄_w (the crack ran,
            # so it was met; its K̄_w sits at the discretised threshold, a few per cent off K_IC).
            law = None if dt is None else steady_speed(material.K_IC, material, history=history,
                                                       release_length=release_length, dt=dt)
        else:
            law = steady_speed(k_bar, material, form=form, history=history, release_length=release_length)
        per_run["steady_start"].append(start)
        per_run["steady_end"].append(end)
        per_run["steady_mean_speed"].append(mean)
        per_run["steady_speed_variation"].append(float((np.max(steady) - np.min(steady)) / mean))
        per_run["steady_sif_min"].append(float(np.nanmin(k_steady)))
        per_run["steady_sif_max"].append(float(np.nanmax(k_steady)))
        per_run["steady_sif_window_mean"].append(k_bar)
        per_run["steady_speed_law"].append(law)
        per_run["steady_speed_over_law"].append(mean / law if law else None)
    out.update(per_run)
    out.update(_sif_against_law(a_t, advance_x, window, k_advance, material, form, history, release_length))
    return out


def _sif_against_law(a_t, advance_x, window, k_advance, material, form, history, release_length) -> dict:
    """K̄_w at every advance over the K the steady law gives for the speed there: the 10th, 50th and
    90th percentiles (``sif_over_law_p10`` ... ``_p90``, over the advances with a speed estimate).
    The inverse law is defined at every speed (K_IC below the slowest steady one), so this holds
    for a crack that speeds up and slows down, where the law of a speed is degenerate near K_IC;
    the travelling window (``history = "tip"``) has no K-v law: {}."""
    keys = ("sif_over_law_p10", "sif_over_law_median", "sif_over_law_p90")
    if history == "tip" and form == "1" or a_t.size < 3:
        return {key: None for key in keys}
    speeds = advance_speeds(a_t, advance_x, window)
    good = np.isfinite(speeds)
    if good.sum() < 2:
        return {key: None for key in keys}
    k_at = k_advance[good]
    k_law = np.array([steady_sif(v, material, form=form, history=history, release_length=release_length)
                      for v in speeds[good]])
    ratio = k_at / k_law
    return dict(zip(keys, (float(q) for q in np.nanpercentile(ratio, [10, 50, 90])), strict=True))


# ------------------------------------------------------------------ a stored run
def crack_settings(parameters: dict) -> dict:
    """The crack-growth settings of a run's parameters, where given: ``form``, ``speed_window``,
    ``history``, ``release_length`` (None for d) of a problem description's crack-line entry
    (``[fracture.NAME] kind = "crack-line"``; the ``criterion`` table of older runs), ``arrest_gap``
    of ``[study]`` and ``prefill`` (``initial.state = "static"``: the windows started full); ``form`` is
    always there, as its number ("1" when none or an unknown one is given)."""
    criterion = parameters.get("criterion", {})
    out = dict(criterion) if isinstance(criterion, dict) else {}
    fracture = parameters.get("fracture", {})
    for entry in fracture.values() if isinstance(fracture, dict) else ():
        if isinstance(entry, dict) and entry.get("kind") == "crack-line":
            out.update({key: entry[key] for key in ("form", "speed_window", "history") if key in entry})
            if entry.get("release_length"):
                out["release_length"] = float(entry["release_length"])
    study = parameters.get("study", {})
    if isinstance(study, dict) and "arrest_gap" in study:
        out["arrest_gap"] = study["arrest_gap"]
    initial = parameters.get("initial", {})
    if isinstance(initial, dict) and initial.get("state") == "static":
        out["prefill"] = True
    # A run names its form as its case file did: by name, or (older files) by number; kept as the number.
    from icrit.errors import UnknownNameError

    try:
        out["form"] = form_number(out.get("form", "1"), allowed=("1", "3"))
    except UnknownNameError:
        out["form"] = "1"
    return out


def run_ledger(results):
    """The tip advances of a stored run: (times, positions) of its events of kind ``"tip-advance"``."""
    kinds = np.asarray(results.events.get("kind", np.zeros(0, dtype=str)), dtype=str)
    chosen = kinds == "tip-advance"
    if not chosen.any():
        return np.zeros(0), np.zeros(0)
    return np.asarray(results.events["time"])[chosen], np.asarray(results.events["x"])[chosen]


def run_window_mean(results):
    """K̄_w at the record times of a stored crack run (:func:`window_mean_sif`), or None without a
    K_I series or a material."""
    k = results.series.get("crack/sif")
    if k is None or not len(k) or not results.materials:
        return None
    material = next(iter(results.materials.values()))
    settings = crack_settings(results.parameters)
    form = settings["form"]
    t_adv, x_adv = run_ledger(results)
    tip = results.series.get("crack/tip_x")
    x_start = float(tip[0]) if tip is not None and len(tip) else None
    k = np.asarray(k, dtype=float)
    before = float(k[0]) if settings.get("prefill") else 0.0
    return window_mean_sif(results.time[:len(k)], k, t_adv, x_adv, material, form=form,
                           history=settings.get("history", "point"), x_start=x_start, before=before,
                           release_length=settings.get("release_length"))


def run_law_speed(results, k_mean=None):
    """The steady speed law of the run's criterion at K̄_w(t), at the record times of a stored crack
    run (:func:`icrit.criterion.crack_speed.steady_speed` with the run's form, history and release
    length; 0 where K̄_w < K_IC), or None without K̄_w. ``k_mean`` is :func:`run_window_mean` if
    already at hand."""
    k_mean = run_window_mean(results) if k_mean is None else k_mean
    if k_mean is None:
        return None
    material = next(iter(results.materials.values()))
    settings = crack_settings(results.parameters)
    form = settings["form"]
    history = settings.get("history", "point")
    dt = results.attrs.get("dt")
    if history == "tip" and form == "1" and not dt:
        return None
    return np.array([steady_speed(k, material, form=form, history=history,
                                  release_length=settings.get("release_length"), dt=dt)
                     if np.isfinite(k) else np.nan for k in k_mean])
