"""Run time against error: ``icrit bench pareto``.

``icrit bench pareto [--cases a,b] [--backends numpy,freefem] [--out DIR] [--quick] [--overwrite]``
runs every case that has a closed form or a converged reference over three ladders of
numerical settings, on each backend, and writes into DIR:

``pareto.json``
    every point: its settings (the ``--set`` overrides), status, error and what it is
    against, run time, cells, substep and substeps; the default marked, the Pareto front and
    the knee of each case and backend;
``pareto.png``
    one panel per case, error against run time (log–log): a marker per ladder kind and a
    colour per backend, the default circled, the front joined, the knee starred.

Each run's folder is kept under ``DIR/runs/CASE/BACKEND/LABEL``.

**The ladders.** Each starts from the case exactly as shipped (the *default* point, no
override) and changes one setting at a time, the others kept at the case's values:

``mesh``
    the cell size h = d / ``mesh.cells_per_d``; for the rectangle cases the cell counts along
    x that the case gives (``mesh.nx``, ``mesh.columns``) are scaled with it, so that the body
    keeps its length (``mesh.ny`` is kept: those strips are in a uniaxial state, in which their
    height does not enter);
``dt``
    the setting that fixes the default's substep: ``time.safety`` (the fraction of the
    stability limit), or ``study.resolution`` (substeps per incubation time or per pulse) for
    strength-rate and pulse-threshold, whose substep is capped by it below the stability limit,
    so that a ``time.safety`` ladder would not change the substep (from about 100 down, the
    stability limit takes over again: the ladder starts there);
``blocks``
    ``numerics.max_blocks``, the blocks an incubation-time window keeps
    (:class:`icrit.criterion.window.IncubationWindow`: fewer blocks, a coarser window).

**The error of a point** is the relative error of the figure the case exists to compute
(:data:`LADDERS` says which for each case):

- strength-rate: the fracture time t* against the closed form of the linear ramp
  (``relative_error``);
- pulse-threshold: the threshold amplitude against sigma_c max(1, tau/T) (``relative_error``);
- freund: the time criterion (3) is met at the tip against the closed form of
  K = A sqrt(t) (``relative_error_K``);
- spall: the spall time against the closed form (``spall_time_relative_error``);
- ravi-chandar-knauss (no closed form): the relative L1 difference of the crack-extension
  history from that of a reference run on the same backend
  (:func:`icrit.results.crack_history.history_difference`, the area between the two
  extension-vs-time curves over the area under the reference's); the reference runs at
  h = d/4 with 128 window blocks, finer than every rung (d, d/2, d/3) in all three settings
  (its substep follows h), about four default runs long; the initiation time's relative
  difference is recorded beside it.

**Run time** is the run's ``wall_time_s`` (the substeps and the output, without building the
problem). A run shorter than :data:`REPEAT_BELOW_S` is run again, up to :data:`REPEATS` runs in
all, and the least time is kept: a sub-second run is mostly the machine's noise, which only
ever adds time. The results of the repeats are the same (every backend is deterministic); the
error is that of the first.

**The Pareto front** of a case and backend is the set of points no other point beats in both
run time and error (one at least as fast and at least as accurate, better in one of them).
Errors below :data:`ROUND_OFF` count as equal to it: such a point is exact but for
round-off, and the differences between two round-off errors say nothing.

**The knee** (:func:`knee`) is the front point furthest below the chord that joins the front's
two ends (its fastest and its most accurate point), in log10(run time), log10(error): where
the front bends most, the point beyond which more run time buys the least error and before
which a little more run time buys the most. A front of one point is its own knee; a front of
two points, or one with no point below its chord (no bend), has none (``null``).

A backend that refuses the case (a feature it lacks; the default point tells) is recorded as
refused with its message, and its other rungs are not run; a run stopped on the way (e.g. by
the energy monitor) is recorded as failed with its message.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import click

from icrit.errors import IcritError, InputError, UnknownNameError
from icrit.tools.convergence import crack_extension, json_default

#: Backends the study runs (the ladders are sized for these two).
BACKENDS = ("numpy", "freefem")

#: Errors below this count as this (exact but for round-off): about 4500 float64 epsilons,
#: far above the round-off of a figure computed over a few thousand substeps (~1e-15) and far
#: below any discretisation error of the ladders (> 1e-5).
ROUND_OFF = 1e-12

#: A run shorter than this (s) is run again, up to :data:`REPEATS` runs in all.
REPEAT_BELOW_S = 5.0
#: Most runs of one short point.
REPEATS = 3

#: Options of each backend in the study: FreeFEM reads and assembles a mesh of 2e5 cells (freund at
#: d/4) in over a minute on a loaded machine, past its default wait of 60 s for an answer; 600 s
#: still ends a process that hangs.
BACKEND_OPTIONS = {"freefem": {"timeout": 600.0}}


@dataclass(frozen=True)
class Ladder:
    """The ladders of one case and what its error is."""

    #: Summary key of the relative error against the closed form; empty: against :attr:`reference`.
    error_key: str
    #: What the error is, in words.
    error_of: str
    #: ``mesh.cells_per_d`` of the mesh rungs (the case's own value is added).
    levels: tuple
    #: Dotted key of the time-step ladder.
    dt_key: str
    #: Its values (the case's own value is added).
    dt_values: tuple
    #: ``numerics.max_blocks`` of the block rungs (the case's own value is added).
    blocks: tuple
    #: Cell counts along x scaled with ``mesh.cells_per_d`` (``mesh.nx``, ``mesh.columns``).
    scaled: tuple = ()
    #: Overrides of the reference run (cases without a closed form).
    reference: tuple = ()
    #: ``--quick``: (levels, dt values, blocks); the reference (no closed form) is then the default itself.
    quick: tuple = ((), (), ())


#: The ladders of every case with a closed form or a converged reference.
LADDERS = {
    "strength-rate": Ladder(
        "relative_error", "fracture time t* against the closed form of the linear ramp",
        levels=(1, 2, 4), dt_key="study.resolution", dt_values=(100, 200, 400, 800), blocks=(8, 32, 128),
        scaled=("mesh.nx",), quick=((2,), (200,), (8,))),
    "pulse-threshold": Ladder(
        "relative_error", "threshold amplitude against sigma_c max(1, tau/T)",
        levels=(1, 2, 4), dt_key="study.resolution", dt_values=(100, 200, 400, 800), blocks=(8, 32, 128, 1024),
        quick=((2,), (100,), (8,))),
    "freund": Ladder(
        "relative_error_K", "time criterion (3) is met at the tip against the closed form of K = A sqrt(t)",
        levels=(1, 2, 4), dt_key="time.safety", dt_values=(0.9, 0.45), blocks=(8, 32, 128),
        quick=((1,), (0.45,), (8,))),
    "spall": Ladder(
        "spall_time_relative_error", "spall time against the closed form",
        levels=(1, 2, 4, 8), dt_key="time.safety", dt_values=(0.25, 0.5, 0.7, 0.9), blocks=(4, 8, 32),
        scaled=("mesh.columns",), quick=((2,), (0.25,), (4,))),
    "ravi-chandar-knauss": Ladder(
        "", "crack-extension history against the reference run (relative L1 difference)",
        # Blocks: the finer rung only. Fewer blocks do the same work with a coarser window, so they
        # can only be beaten on the front, and each run takes a minute.
        levels=(1, 2, 3), dt_key="time.safety", dt_values=(0.9, 0.45), blocks=(32, 128),
        reference=("mesh.cells_per_d=4", "numerics.max_blocks=128"), quick=((1,), (), ())),
}


@dataclass(frozen=True)
class Rung:
    """One setting of a ladder."""

    #: ``"default"`` (the case as shipped), ``"mesh"``, ``"dt"``, ``"blocks"`` or ``"reference"``.
    kind: str
    #: Name of the run folder and of the point.
    label: str
    #: The ``--set`` overrides (none for the default).
    overrides: tuple = field(default=())
    #: The value of the ladder's setting.
    value: float | None = None


def _dotted(data: dict, key: str):
    value = data
    for part in key.split("."):
        value = value[part]
    return value


def _fmt_value(value) -> str:
    return f"{value:g}" if isinstance(value, float) else str(value)


def shipped_settings(case_name: str) -> dict:
    """The case's own values of the three settings the ladders change, by dotted key."""
    from icrit.model.case import load_case

    data = load_case(case_name).data
    dt_key = LADDERS[case_name].dt_key
    return {"mesh.cells_per_d": int(data["mesh"]["cells_per_d"]), dt_key: _dotted(data, dt_key),
            "numerics.max_blocks": int(data["numerics"]["max_blocks"])}


def rungs(case_name: str, *, quick: bool = False) -> list:
    """The rungs of ``case_name``'s ladders, the default first and the reference (if any) last.

    A value equal to the case's own is the default point, listed once.
    """
    from icrit.model.case import load_case

    ladder = LADDERS[case_name]
    data = load_case(case_name).data
    shipped = shipped_settings(case_name)
    level0, dt0, blocks0 = shipped["mesh.cells_per_d"], shipped[ladder.dt_key], shipped["numerics.max_blocks"]
    levels, dt_values, blocks = ladder.quick if quick else (ladder.levels, ladder.dt_values, ladder.blocks)
    out = [Rung("default", "default", (), None)]
    for level in sorted(set(levels) - {level0}):
        overrides = [f"mesh.cells_per_d={level}"]
        for key in ladder.scaled:
            overrides += _scaled_counts(data, key, level, level0)
        out.append(Rung("mesh", f"mesh.cells_per_d={level}", tuple(overrides), level))
    for value in sorted(set(dt_values) - {dt0}):
        out.append(Rung("dt", f"{ladder.dt_key}={_fmt_value(value)}", (f"{ladder.dt_key}={value!r}",), value))
    for value in sorted(set(blocks) - {blocks0}):
        out.append(Rung("blocks", f"numerics.max_blocks={value}", (f"numerics.max_blocks={value}",), value))
    if not ladder.error_key and not quick:
        out.append(Rung("reference", "reference", tuple(ladder.reference), None))
    return out


def _scaled_counts(data: dict, key: str, level: int, level0: int) -> list:
    """``--set`` overrides of the cell counts ``key`` (an int, or a table of ints) at ``level``."""
    table, name = key.split(".")
    value = data[table][name]
    counts = value if isinstance(value, dict) else {"": value}
    out = []
    for sub, n in counts.items():
        if not n:          # 0: the study derives it from the other counts
            continue
        if (n * level) % level0:
            raise InputError(f"{key}{'.' + sub if sub else ''}", n, f"a count that scales to a whole number of "
                             f"cells from cells_per_d = {level0} to {level}")
        out.append(f"{key}{'.' + sub if sub else ''}={n * level // level0}")
    return out


# ------------------------------------------------------------------ front and knee
def _floored(error: float) -> float:
    return max(float(error), ROUND_OFF)


def pareto_front(points) -> list:
    """Indices of the points of ``(run time, error)`` that no other point beats, fastest first.

    A point is beaten (dominated) by one at least as fast and at least as accurate and better
    in one of them; errors below :data:`ROUND_OFF` count as equal to it. Of identical points
    the first is kept.

    Examples
    --------
    >>> pareto_front([(1.0, 0.1), (2.0, 0.2), (3.0, 0.01), (0.5, 0.5)])
    [3, 0, 2]
    """
    pts = [(float(t), _floored(e)) for t, e in points]
    front = []
    for i, (t, e) in enumerate(pts):
        beaten = any((t2 <= t and e2 <= e and (t2 < t or e2 < e)) or ((t2, e2) == (t, e) and j < i)
                     for j, (t2, e2) in enumerate(pts) if j != i)
        if not beaten:
            front.append(i)
    return sorted(front, key=lambda i: pts[i][0])


def knee(points, front) -> int | None:
    """The knee of a front: the index (into ``points``) of the front point furthest below the chord
    joining the front's ends, in log10(run time), log10(error); see the module notes.

    ``front`` are the indices of :func:`pareto_front`, fastest first. A front of one point is its
    own knee; with two points, or no point strictly below the chord, there is none (``None``).

    Examples
    --------
    >>> pts = [(1.0, 1.0), (2.0, 0.1), (10.0, 0.05), (100.0, 0.01)]
    >>> knee(pts, pareto_front(pts))
    1
    """
    if len(front) == 1:
        return front[0]
    xy = [(math.log10(points[i][0]), math.log10(_floored(points[i][1]))) for i in front]
    (x1, y1), (x2, y2) = xy[0], xy[-1]
    length = math.hypot(x2 - x1, y2 - y1)
    best, best_distance = None, 0.0
    for i, (x, y) in zip(front[1:-1], xy[1:-1], strict=True):
        # Perpendicular distance from the chord, > 0 below it (less error than the chord at that time).
        distance = ((x2 - x1) * (y1 - y) - (y2 - y1) * (x1 - x)) / length
        if distance > best_distance:
            best, best_distance = i, distance
    return best


# ------------------------------------------------------------------ running
def _summary_row(summary: dict) -> dict:
    return {"dt": summary.get("dt"), "n_substeps": summary.get("n_substeps"),
            "n_cells": summary.get("cells", summary.get("n_cells")), "status": summary.get("status"),
            "window_mode": summary.get("window_mode"), "window_block_size": summary.get("window_block_size")}


def _run_point(case_name: str, rung: Rung, folder: Path, backend: str, *, repeats: int, overwrite: bool) -> dict:
    """Run one rung (again while it is short, see the module notes): its row with the summary."""
    from icrit.model.case import load_case
    from icrit.tools.run import run_case

    row = {"label": rung.label, "kind": rung.kind, "overrides": list(rung.overrides), "value": rung.value,
           "folder": str(folder), "default": rung.kind == "default"}
    times = []
    try:
        case = load_case(case_name, list(rung.overrides))
        options = BACKEND_OPTIONS.get(backend)
        summary = run_case(case, folder, backend=backend, progress=False, overwrite=overwrite,
                           backend_options=options)
        times.append(float(summary["wall_time_s"]))
        while times[0] < REPEAT_BELOW_S and len(times) < repeats:
            times.append(float(run_case(case, folder, backend=backend, progress=False, overwrite=True,
                                        backend_options=options)["wall_time_s"]))
    except (InputError, UnknownNameError) as exc:
        return {**row, "outcome": "refused", "message": str(exc)}
    except IcritError as exc:
        return {**row, "outcome": "failed", "message": str(exc)}
    return {**row, "outcome": "ran", "wall_time_s": min(times), "wall_time_runs": times,
            **_summary_row(summary), "summary": summary}


def _closed_form_errors(rows: list, key: str) -> None:
    """Each ran row's error: the relative error ``key`` of its summary, against the case's closed form."""
    for r in rows:
        if r["outcome"] == "ran":
            value = r["summary"].get(key)
            r.update(error_key=key, error=float(value) if isinstance(value, (int, float)) else None,
                     error_against=f"closed form ({key})")


def _reference_errors(rows: list, reference: dict) -> None:
    """Each ran row's error: the difference of its crack-extension history from the reference run's
    (:func:`icrit.results.crack_history.history_difference` over the reference's run), and the
    relative difference of its initiation time."""
    from icrit.results.crack_history import history_difference

    ref_history, t_end = crack_extension(reference["folder"])
    ref_initiation = reference["summary"].get("initiation_time")
    settings = " ".join(reference["overrides"]) or "the case as shipped"
    for r in rows:
        if r["outcome"] != "ran":
            continue
        history = crack_extension(r["folder"])[0]
        t_init = r["summary"].get("initiation_time")
        r.update(error_key="history_difference",
                 error=(history_difference(history, ref_history, t_end)
                        if history is not None and ref_history is not None else None),
                 error_against=f"reference run ({reference['label']}: {settings}), crack-extension history",
                 initiation_relative_difference=(abs(t_init - ref_initiation) / ref_initiation
                                                 if t_init is not None and ref_initiation else None))


def study_case(case_name: str, backend: str, out: Path, *, quick: bool = False, overwrite: bool = False,
               echo=None) -> dict:
    """Run the ladders of one case on one backend and find its front and knee.

    Returns the record of ``pareto.json``'s ``studies`` list (see the module notes).
    """
    ladder = LADDERS[case_name]
    repeats = 1 if quick else REPEATS
    all_rungs = rungs(case_name, quick=quick)
    head = {"case": case_name, "backend": backend, "error_of": ladder.error_of, "shipped": shipped_settings(case_name)}
    rows = []
    for rung in all_rungs:
        folder = out / "runs" / case_name / backend / rung.label
        row = _run_point(case_name, rung, folder, backend, repeats=repeats, overwrite=overwrite)
        rows.append(row)
        if echo:
            said = (f"{row['wall_time_s']:.2f} s" if row["outcome"] == "ran"
                    else f"{row['outcome']}: {row['message']}")
            echo(f"pareto {case_name} on {backend}: {rung.label}: {said}")
        if rung.kind == "default" and row["outcome"] == "refused":
            # The rungs change numbers only, never the features a backend refuses.
            return {**head, "outcome": "refused", "message": row["message"], "points": [_public(row)], "front": [],
                    "knee": None, "reference": None}
    reference = None
    if not ladder.error_key:
        # The reference is the last rung; with --quick it is the default itself (stated in the record).
        reference = rows[0] if quick else rows.pop()
        if reference["outcome"] == "ran":
            _reference_errors(rows, reference)
        else:
            for r in rows:
                r["error"], r["error_against"] = None, "none: the reference run did not complete"
    else:
        _closed_form_errors(rows, ladder.error_key)
    scored = [i for i, r in enumerate(rows) if r["outcome"] == "ran" and r.get("error") is not None]
    points = [(rows[i]["wall_time_s"], rows[i]["error"]) for i in scored]
    local_front = pareto_front(points) if points else []
    local_knee = knee(points, local_front) if points else None
    front = [scored[j] for j in local_front]
    k = scored[local_knee] if local_knee is not None else None
    for i, r in enumerate(rows):
        r["on_front"], r["knee"] = i in front, i == k
    return {**head, "outcome": "ran", "points": [_public(r) for r in rows],
            "front": [rows[i]["label"] for i in front], "knee": rows[k]["label"] if k is not None else None,
            "reference": _public(reference) if reference else None, "default": _default_note(rows, k)}


def _public(row: dict) -> dict:
    """A row without the whole summary (kept in the run folder's results)."""
    return {key: value for key, value in row.items() if key != "summary"}


def _like_default(row: dict, default: dict) -> bool:
    """Whether ``row`` has the default's cells, substeps and error (within :data:`ROUND_OFF`): e.g. a
    window of another block count that changes nothing but the window's own cost, so that the two run
    times differ by that cost and the machine's noise."""
    return (row is not default and row["outcome"] == "ran" and row.get("error") is not None
            and (row["n_cells"], row["n_substeps"]) == (default["n_cells"], default["n_substeps"])
            and abs(row["error"] - default["error"]) <= ROUND_OFF)


def _default_note(rows: list, k: int | None) -> dict:
    """Where the default sits: its error and time, the points like it, and the knee against it."""
    default = rows[0]
    note = {"outcome": default["outcome"], "on_front": default.get("on_front", False),
            "is_knee": default.get("knee", False)}
    if default["outcome"] == "ran" and default.get("error") is not None:
        like = [r["label"] for r in rows if _like_default(r, default)]
        note.update(error=default["error"], wall_time_s=default["wall_time_s"], like_default=like,
                    knee_like_default=k is not None and rows[k]["label"] in like)
    if k is not None and default["outcome"] == "ran" and default.get("error") is not None:
        knee_row = rows[k]
        note.update(knee=knee_row["label"], knee_error=knee_row["error"], knee_wall_time_s=knee_row["wall_time_s"],
                    knee_time_ratio=knee_row["wall_time_s"] / default["wall_time_s"],
                    knee_error_ratio=_floored(knee_row["error"]) / _floored(default["error"]))
    return note


def check_names(given: list, valid, option: str) -> list:
    """``given`` names, each one of ``valid``; an unknown one is refused listing the valid ones."""
    for name in given:
        if name not in valid:
            raise InputError(option, name, f"comma-separated names out of {', '.join(valid)}")
    if not given:
        raise InputError(option, "", f"at least one of {', '.join(valid)}")
    return list(dict.fromkeys(given))


def run_pareto(out, *, cases=None, backends=BACKENDS, quick: bool = False, overwrite: bool = False,
               echo=None) -> dict:
    """Run the study (see the module notes); write ``pareto.json`` and ``pareto.png`` into ``out``.

    Parameters
    ----------
    out : path
        The study folder. One that holds an earlier study (``pareto.json`` or ``runs/``) is
        refused unless ``overwrite``.
    cases, backends : list of str
        Names out of :data:`LADDERS` (default: all) and :data:`BACKENDS`.
    quick : bool
        A tiny ladder (one rung of each kind besides the default; the reference of a case without
        a closed form is then the default itself, whose error is 0 by construction), for tests.
    echo : callable, optional
        Called with a progress line after each run.

    Returns
    -------
    dict
        The study as written to ``pareto.json``.
    """
    cases = check_names(list(cases) if cases is not None else list(LADDERS), list(LADDERS), "--cases")
    backends = check_names(list(backends), list(BACKENDS), "--backends")
    out = Path(out)
    if not overwrite and ((out / "pareto.json").exists() or (out / "runs").exists()):
        raise InputError("--out", str(out), "a folder without an earlier study (pareto.json, runs/), "
                         "or --overwrite to replace it")
    started = time.perf_counter()
    studies = [study_case(case, backend, out, quick=quick, overwrite=overwrite, echo=echo)
               for case in cases for backend in backends]
    study = {"cases": cases, "backends": backends, "quick": quick, "round_off": ROUND_OFF,
             "repeat_below_s": REPEAT_BELOW_S, "repeats": 1 if quick else REPEATS,
             "knee_rule": "the front point furthest below the chord joining the front's fastest and most accurate "
                          "points in log10(run time), log10(error); one point: itself; none below the chord: none",
             "studies": studies, "study_wall_time_s": time.perf_counter() - started}
    out.mkdir(parents=True, exist_ok=True)
    (out / "pareto.json").write_text(json.dumps(study, indent=2, default=json_default) + "\n")
    plot(study, out / "pareto.png")
    return study


# ------------------------------------------------------------------ table and plot
def table(study: dict) -> str:
    """Each case and backend's default and knee as a Markdown table."""
    lines = ["| case | backend | default error | default run time (s) | on the front | knee | knee error | "
             "knee run time (s) |", "|---|---|---|---|---|---|---|---|"]
    for s in study["studies"]:
        d = s.get("default", {})
        if s["outcome"] != "ran":
            lines.append(f"| {s['case']} | {s['backend']} | {s['outcome']}: {s['message']} | | | | | |")
            continue
        knee_row = next((p for p in s["points"] if p["label"] == s["knee"]), None)
        lines.append("| " + " | ".join([
            s["case"], s["backend"], _pct(d.get("error")), _secs(d.get("wall_time_s")),
            "yes" if d.get("on_front") else "no",
            (s["knee"] or "none") + (" (like the default)" if d.get("knee_like_default") else ""),
            _pct(knee_row["error"]) if knee_row else "", _secs(knee_row["wall_time_s"]) if knee_row else ""]) + " |")
    return "\n".join(lines) + "\n"


def _pct(value) -> str:
    return "" if value is None else f"{value:.3g}" if value < 1e-6 else f"{100 * value:.3g} %"


def _secs(value) -> str:
    return "" if value is None else f"{value:.3g}"


#: Marker of each ladder kind in the plot.
MARKERS = {"default": "o", "mesh": "s", "dt": "^", "blocks": "v"}
#: Colour of each backend in the plot.
COLOURS = {"numpy": "tab:blue", "freefem": "tab:orange"}


def _short(point: dict) -> str:
    if point["kind"] == "default":
        return "default"
    key, value = point["label"].rsplit("=", 1)
    return {"mesh": f"d/{value}", "blocks": f"R={value}"}.get(point["kind"], f"{key.split('.')[-1]} {value}")


def plot(study: dict, path: Path) -> None:
    """``pareto.png``: one panel per case (see the module notes)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import FuncFormatter, LogLocator, NullFormatter

    cases = study["cases"]
    ncols = min(len(cases), 3)
    nrows = math.ceil(len(cases) / ncols)
    fig, axes = plt.subplots(nrows, ncols, figsize=(5.2 * ncols, 4.3 * nrows), dpi=100, squeeze=False)
    for ax in axes.flat[len(cases):]:
        ax.set_visible(False)
    for ax, case in zip(axes.flat, cases, strict=False):
        notes, floored = [], False
        for s in (s for s in study["studies"] if s["case"] == case):
            colour = COLOURS.get(s["backend"], "k")
            if s["outcome"] != "ran":
                notes.append(f"{s['backend']}: {s['outcome']}")
                continue
            pts = {p["label"]: p for p in s["points"] if p["outcome"] == "ran" and p.get("error") is not None}
            for p in pts.values():
                e = _floored(p["error"])
                ax.loglog(p["wall_time_s"], e, MARKERS[p["kind"]], color=colour, ms=6, alpha=0.85)
                ax.annotate(_short(p), (p["wall_time_s"], e), fontsize=6, textcoords="offset points", xytext=(4, 3))
                if p["default"]:
                    ax.loglog(p["wall_time_s"], e, "o", ms=15, mfc="none", mec="k", mew=1.2)
                if p["knee"]:
                    ax.loglog(p["wall_time_s"], e, "*", ms=16, mfc="none", mec="crimson", mew=1.2)
            front = [pts[label] for label in s["front"]]
            if len(front) > 1:
                ax.loglog([p["wall_time_s"] for p in front], [_floored(p["error"]) for p in front], "-",
                          color=colour, lw=1, alpha=0.7)
            failed = [_short(p) for p in s["points"] if p["outcome"] != "ran"]
            if failed:
                notes.append(f"{s['backend']} stopped: {', '.join(failed)}")
            if any(_floored(p["error"]) == ROUND_OFF for p in pts.values()):
                floored = True
        against = next((s["points"][0].get("error_against", "") for s in study["studies"]
                        if s["case"] == case and s["outcome"] == "ran"), "")
        ax.set_title(f"{case}\n{LADDERS[case].error_of}", fontsize=8)
        ax.set_xlabel("run time (s)", fontsize=8)
        ax.set_ylabel(f"relative error (against {against.split(' (')[0]})", fontsize=8)
        for axis in (ax.xaxis, ax.yaxis):
            # 1-2-5 ticks as plain numbers: a panel often spans less than a decade.
            axis.set_major_locator(LogLocator(base=10, subs=(1.0, 2.0, 5.0)))
            axis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
            axis.set_minor_formatter(NullFormatter())
        ax.margins(0.15)
        ax.tick_params(labelsize=7)
        ax.grid(True, which="both", alpha=0.3)
        if floored:
            ax.axhline(ROUND_OFF, ls=":", lw=0.8, color="grey")
            ax.annotate("round-off", (0.02, ROUND_OFF), xycoords=("axes fraction", "data"), ha="left",
                        va="bottom", fontsize=6, color="grey")
        if notes:
            ax.text(0.02, 0.02, "\n".join(notes), transform=ax.transAxes, fontsize=6, va="bottom")
    handles = [plt.Line2D([], [], ls="", marker=m, color="grey", label=k) for k, m in MARKERS.items()]
    handles += [plt.Line2D([], [], ls="-", color=c, label=b) for b, c in COLOURS.items() if b in study["backends"]]
    handles += [plt.Line2D([], [], ls="", marker="o", ms=12, mfc="none", mec="k", label="case default"),
                plt.Line2D([], [], ls="", marker="*", ms=12, mfc="none", mec="crimson", label="knee of the front")]
    fig.legend(handles=handles, loc="lower center", ncol=min(len(handles), 2 * ncols + 1), fontsize=7, frameon=False)
    fig.tight_layout(rect=(0, 0.1 / nrows, 1, 1))
    fig.savefig(path)
    plt.close(fig)


def _names(text: str | None) -> list | None:
    return None if text is None else [v.strip() for v in text.split(",") if v.strip()]


@click.command("pareto")
@click.option("--cases", default=None, help=f"Comma-separated cases (default: all of {', '.join(LADDERS)}).")
@click.option("--backends", default=",".join(BACKENDS), show_default=True, help="Comma-separated backends.")
@click.option("--out", "out", type=click.Path(file_okay=False, path_type=Path), default=Path("pareto"),
              show_default=True, help="Study folder.")
@click.option("--quick", is_flag=True, help="A tiny ladder (one rung of each kind), for tests.")
@click.option("--overwrite", is_flag=True, help="Replace an earlier study in --out.")
def pareto_command(cases, backends, out, quick, overwrite):
    """Run time against error of every case with a reference: meshes, time steps, window blocks."""
    try:
        study = run_pareto(out, cases=_names(cases), backends=_names(backends) or [], quick=quick,
                           overwrite=overwrite, echo=click.echo)
    except IcritError as exc:
        raise click.ClickException(str(exc)) from None
    click.echo(table(study))
    click.echo(f"study run time {study['study_wall_time_s']:.0f} s; written {out / 'pareto.json'}, "
               f"{out / 'pareto.png'}")


#: Sub-commands of ``icrit bench`` picked up by :mod:`icrit.cli`.
BENCH_COMMANDS = [pareto_command]
