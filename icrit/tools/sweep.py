"""Parameter sweeps: one case over a grid of values, run in parallel, resumable.

``icrit sweep CASE --vary table.key=v1,v2,... [--vary ...] --out DIR`` runs the
Cartesian product of the ``--vary`` lists (keys as in ``--set``; each value is
parsed as TOML and type-checked against the case file, all points before any
runs). Each point gets a folder ``DIR/<point-name>/`` with its ``results.h5``;
the names are made of the varied keys and values, with anything outside
``[A-Za-z0-9._=+-]`` replaced by ``_``.

Where the points run
    A local process pool (:class:`concurrent.futures.ProcessPoolExecutor`, ``--workers``
    processes, 2 by default, started with "spawn" so that no state of the calling
    process is shared), or a Dask distributed cluster with ``--scheduler ADDRESS``
    (:class:`dask.distributed.Client`). The workers write the results folders, so with
    a cluster ``DIR`` must be reachable by them at the same path (a shared file system).

Resuming
    A point whose ``results.h5`` is complete (attribute ``complete``) and holds the same
    resolved case (attribute ``case_hash``) is not run again; a missing, incomplete or
    different one is run with overwrite. Interrupting a sweep and starting it again
    therefore runs only what is left.

What it writes
    ``DIR/sweep.csv`` and ``DIR/sweep.json``: one row per point with the varied values,
    the point's status and the scalar figures of its summary (the ``summary`` attribute
    of its ``results.h5``); ``DIR/sweep.png``: a figure of the summary (``--plot-y``,
    default the first of :data:`FIGURES_OF_INTEREST` that the runs report) against the
    first varied key, one line per value of the second varied key.

Examples
--------
>>> grid = parse_vary(["study.rate=1e12,1e13", "mesh.cell=quad,tri"])
>>> for point in grid_points(grid):
...     print(point_name(point))
study.rate=1e+12_mesh.cell=quad
study.rate=1e+12_mesh.cell=tri
study.rate=1e+13_mesh.cell=quad
study.rate=1e+13_mesh.cell=tri
"""

from __future__ import annotations

import csv
import itertools
import json
import math
import re
from dataclasses import dataclass, field
from pathlib import Path

import click

from icrit.errors import IcritError, InputError
from icrit.model.case import Case, load_case, parse_value
from icrit.run.progress import Progress

#: Summary figures plotted by default: the first one the runs report is used.
FIGURES_OF_INTEREST = ("spall_plane", "threshold_speed", "fracture_time", "dynamic_strength",
                       "threshold_amplitude", "fracture_time_K", "fracture_time_stress", "first_event_time")

#: Summary entries that describe the run rather than the physics (not plotted by default).
HOUSEKEEPING = {"status", "n_substeps", "dt", "t_end", "wall_time_s", "startup_s", "n_events", "stopped_on_events"}

#: Characters kept in point names; anything else becomes "_".
_UNSAFE = re.compile(r"[^A-Za-z0-9._=+-]")

#: Name of the results file of each point.
RESULTS = "results.h5"


# ----------------------------------------------------------------- the grid
def _split_values(text: str) -> list[str]:
    """Split ``v1,v2,...`` at the commas that are outside brackets and quotes."""
    parts: list[str] = []
    current: list[str] = []
    depth, quote = 0, ""
    for ch in text:
        if quote:
            if ch == quote:
                quote = ""
        elif ch in "'\"":
            quote = ch
        elif ch in "[{":
            depth += 1
        elif ch in "]}":
            depth -= 1
        elif ch == "," and depth == 0:
            parts.append("".join(current).strip())
            current = []
            continue
        current.append(ch)
    parts.append("".join(current).strip())
    return parts


def parse_vary(items) -> dict:
    """``["table.key=v1,v2", ...]`` → ``{"table.key": [v1, v2], ...}`` (values parsed as TOML).

    Examples
    --------
    >>> parse_vary(["load.speed=40,70.5", "output.fields=['stress'],[]"])
    {'load.speed': [40, 70.5], 'output.fields': [['stress'], []]}
    """
    grid = {}
    for item in items:
        if "=" not in item:
            raise InputError("--vary", item, "table.key=v1,v2,... (e.g. load.speed=40,70)")
        key, _, raw = item.partition("=")
        key = key.strip()
        if len(key.split(".")) < 2:
            raise InputError("--vary", item, "a dotted key table.key=v1,v2,...")
        if key in grid:
            raise InputError("--vary", key, "each key once")
        values = [parse_value(v, f"--vary {key}") for v in _split_values(raw) if v != ""]
        if not values:
            raise InputError("--vary", item, "at least one value after '='")
        grid[key] = values
    return grid


def grid_points(grid: dict) -> list[dict]:
    """The Cartesian product of a grid, in order (the last key varies fastest)."""
    keys = list(grid)
    return [dict(zip(keys, combo, strict=True)) for combo in itertools.product(*(grid[k] for k in keys))]


def _format_value(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return format(value, ".12g")
    if isinstance(value, list):
        return "-".join(_format_value(v) for v in value) or "none"
    return str(value)


def point_name(values: dict) -> str:
    """A folder name for one point, safe on common file systems.

    Examples
    --------
    >>> point_name({"load.speed": 70.0, "mesh.cell": "tri"})
    'load.speed=70_mesh.cell=tri'
    >>> point_name({"case.note": "a b/c"})
    'case.note=a_b_c'
    """
    text = "_".join(f"{key}={_format_value(value)}" for key, value in values.items())
    return _UNSAFE.sub("_", text) or "point"


def _toml_literal(value) -> str:
    """The TOML text of a value, for a ``--set`` style override (one line: a list too).

    Examples
    --------
    >>> _toml_literal([0.0, -100.0]), _toml_literal(["stress"]), _toml_literal(4e-3)
    ('[0.0, -100.0]', '["stress"]', '0.004')
    """
    import tomli_w

    if isinstance(value, list):
        return "[" + ", ".join(_toml_literal(v) for v in value) + "]"
    return tomli_w.dumps({"v": value}).partition("=")[2].strip()


@dataclass(frozen=True)
class SweepPoint:
    """One point of a sweep."""

    #: Folder name under the sweep folder.
    name: str
    #: The varied keys and their values at this point.
    values: dict
    #: The resolved case of this point (fixed overrides and the point's values applied).
    case: Case
    #: The point's results folder.
    out: Path


def plan_sweep(case_name: str, grid: dict, out, sets=()) -> list[SweepPoint]:
    """Resolve every point of the grid (type-checking all values before anything runs).

    Raises
    ------
    InputError, UnknownNameError
        On an unknown key or a value of the wrong type, naming the key.
    """
    out = Path(out)
    points: list[SweepPoint] = []
    names: set[str] = set()
    for values in grid_points(grid):
        overrides = list(sets) + [f"{key}={_toml_literal(value)}" for key, value in values.items()]
        case = load_case(case_name, overrides)
        name = point_name(values)
        if name in names:                  # two values that print alike (e.g. 1 and 1.0)
            name = f"{name}_{len(points)}"
        names.add(name)
        points.append(SweepPoint(name, values, case, out / name))
    return points


# ----------------------------------------------------------------- running
def is_complete(folder, case_hash: str | None = None) -> bool:
    """True if ``folder/results.h5`` is a complete run (of the case with ``case_hash``, if given)."""
    import h5py

    path = Path(folder) / RESULTS
    if not path.is_file():
        return False
    try:
        with h5py.File(path, "r", locking=False) as f:
            complete = bool(f.attrs.get("complete", False))
            stored = f.attrs.get("case_hash", "")
    except OSError:                        # a file cut short by a crash
        return False
    if isinstance(stored, bytes):
        stored = stored.decode()
    return complete and (case_hash is None or stored == case_hash)


class PointFailed(IcritError):
    """A sweep point failed; the message names the original error.

    icrit's :class:`~icrit.errors.InputError` and :class:`~icrit.errors.UnknownNameError`
    take several constructor arguments and do not survive pickling, which is how a pool
    process or a Dask worker hands an error back; this one does.
    """


def run_point(case: Case, out, backend: str = "numpy") -> dict:
    """Run one point into ``out`` (overwriting what is there) and return its summary.

    This is what a pool process or a Dask worker executes. Errors come back as
    :class:`PointFailed` (picklable).
    """
    from icrit.tools.run import run_case

    try:
        return run_case(case, Path(out), backend=backend, progress=False, overwrite=True)
    except Exception as exc:
        raise PointFailed(f"{type(exc).__name__}: {exc}") from None


def read_summary(folder) -> dict:
    """The ``summary`` attribute (JSON) of ``folder/results.h5``; ``{}`` if there is none."""
    import h5py

    path = Path(folder) / RESULTS
    if not path.is_file():
        return {}
    try:
        with h5py.File(path, "r", locking=False) as f:
            raw = f.attrs.get("summary", "")
    except OSError:
        return {}
    if isinstance(raw, bytes):
        raw = raw.decode()
    return json.loads(raw) if raw else {}


class _PointProgress(Progress):
    """The progress line of a sweep: points done, rate and time left."""

    def line(self, now=None):
        now = self._clock() if now is None else now
        elapsed = now - self._start
        parts = [f"{self._done}/{self.total} points"]
        if self._done and elapsed > 0:
            per_point = elapsed / self._done
            parts.append(f"{per_point:.3g} s/point")
            left = (self.total - self._done) * per_point
            hours, rest = divmod(round(left), 3600)
            parts.append(f"ETA {hours}:{rest // 60:02d}:{rest % 60:02d}")
        return (f"{self.label}: " if self.label else "") + "  ".join(parts)


@dataclass
class SweepReport:
    """What a sweep did."""

    #: Every point, in grid order.
    points: list
    #: Names of the points that ran now.
    ran: list = field(default_factory=list)
    #: Names of the points reused from an earlier sweep.
    reused: list = field(default_factory=list)
    #: Point name → error message, for the points that failed.
    failed: dict = field(default_factory=dict)
    #: The table rows (as in sweep.json).
    rows: list = field(default_factory=list)
    #: Files written: table and plot.
    files: list = field(default_factory=list)


#: Most points a sweep may have: each is a run with its own folder, planned (case resolved,
#: hashed) before the first starts.
MAX_POINTS = 10_000


def _require_dask() -> None:
    try:
        import dask.distributed  # noqa: F401
    except ImportError:
        raise InputError("--scheduler", "dask.distributed is not installed",
                         "dask installed for a cluster: pip install 'icrit[distributed]' (or run without "
                         "--scheduler on a local process pool)") from None


def _submit_all(todo, backend, workers, scheduler):
    """Start the points; yields (point, result or exception) as they finish."""
    if scheduler:
        from dask.distributed import Client, as_completed

        with Client(scheduler) as client:
            futures = {client.submit(run_point, p.case, str(p.out), backend, pure=False): p for p in todo}
            try:
                for future in as_completed(futures):
                    point = futures[future]
                    try:
                        yield point, future.result()
                    except Exception as exc:      # a point's failure must not stop the others
                        yield point, exc
            finally:
                for future in futures:
                    future.cancel()
        return
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor
    from concurrent.futures import as_completed as pool_completed

    with ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context("spawn")) as pool:
        futures = {pool.submit(run_point, p.case, str(p.out), backend): p for p in todo}
        try:
            for future in pool_completed(futures):
                point = futures[future]
                try:
                    yield point, future.result()
                except Exception as exc:
                    yield point, exc
        finally:
            for future in futures:
                future.cancel()


def run_sweep(case_name: str, grid: dict, out, *, sets=(), backend: str = "numpy", workers: int = 2,
              scheduler: str | None = None, progress: bool = True, plot_y: str | None = None) -> SweepReport:
    """Run a sweep (see the module notes) and write its table and plot.

    Parameters
    ----------
    case_name : str
        Built-in case name or path of a case file.
    grid : dict
        Varied key → list of values (:func:`parse_vary`).
    out : path
        The sweep folder.
    sets : sequence of str
        Fixed ``table.key=value`` overrides for every point.
    backend : str
        Solver backend of every point.
    workers : int
        Processes of the local pool (ignored with ``scheduler``).
    scheduler : str, optional
        Address of a Dask scheduler (``tcp://host:8786``, or the address of a
        ``LocalCluster``); ``None``: local process pool.
    progress : bool
        Show a progress line (points done) on standard error.
    plot_y : str, optional
        Summary figure for the plot (default: the first of :data:`FIGURES_OF_INTEREST` found).
    """
    from icrit.run.backend import get_backend

    if not grid:
        raise InputError("--vary", "none", "at least one --vary table.key=v1,v2,...")
    if not isinstance(workers, int) or workers < 1:
        raise InputError("--workers", workers, "an integer >= 1")
    get_backend(backend)                   # unknown names fail before anything runs
    n_points = math.prod(len(values) for values in grid.values())
    if n_points > MAX_POINTS:
        raise InputError("--vary", " x ".join(str(len(v)) for v in grid.values()) + f" = {n_points} points",
                         f"a grid of at most {MAX_POINTS} points (one run folder each): vary fewer values")
    if scheduler:
        _require_dask()
    out = Path(out)
    points = plan_sweep(case_name, grid, out, sets)
    out.mkdir(parents=True, exist_ok=True)
    report = SweepReport(points=points)
    todo = []
    for point in points:
        if is_complete(point.out, point.case.hash):
            report.reused.append(point.name)
        else:
            todo.append(point)
    returned = {}                          # summaries handed back by the workers
    bar = _PointProgress(len(points), enabled=progress, label="sweep")
    done = len(report.reused)
    bar.update(done)
    try:
        if todo:
            for point, result in _submit_all(todo, backend, workers, scheduler):
                done += 1
                if isinstance(result, BaseException):
                    report.failed[point.name] = str(result) if isinstance(result, PointFailed) \
                        else f"{type(result).__name__}: {result}"
                else:
                    report.ran.append(point.name)
                    returned[point.name] = result
                bar.update(done)
    finally:
        bar.close()
        # Whatever happened, the table holds what is there (interrupted sweeps included).
        report.rows = collect_rows(points, report.failed, returned)
        report.files = write_table(out, case_name, grid, report.rows)
        figure = plot_sweep(out / "sweep.png", grid, report.rows, plot_y)
        if figure is not None:
            report.files.append(figure)
    return report


# ----------------------------------------------------------------- table and plot
def _scalar(value) -> bool:
    return value is None or isinstance(value, (bool, int, float, str))


def collect_rows(points, failed=None, returned=None) -> list[dict]:
    """One row per point: ``point``, the varied values, ``status`` and the scalar summary figures.

    The figures come from each point's ``results.h5``; ``returned`` (point name → summary
    handed back by a worker) fills in where the file cannot be read here (a cluster
    without a shared file system).
    """
    failed = failed or {}
    returned = returned or {}
    rows = []
    for point in points:
        summary = read_summary(point.out) or returned.get(point.name, {})
        if point.name in failed:
            status = "failed: " + failed[point.name]
        elif is_complete(point.out, point.case.hash) or point.name in returned:
            status = summary.get("status", "complete")
        elif (point.out / RESULTS).exists():
            status = "incomplete"
        else:
            status = "not run"
        figures = {k: v for k, v in summary.items() if _scalar(v) and k != "status"}
        rows.append({"point": point.name, **point.values, "status": status, **figures})
    return rows


def write_table(out, case_name: str, grid: dict, rows: list) -> list:
    """Write ``sweep.csv`` and ``sweep.json`` in ``out``; returns their paths."""
    out = Path(out)
    varied = list(grid)
    leading = ["point"] + varied + ["status"]
    others = sorted({k for row in rows for k in row} - set(leading))
    columns = leading + others
    csv_path = out / "sweep.csv"
    with open(csv_path, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=columns, restval="")
        writer.writeheader()
        for row in rows:
            writer.writerow({k: ("" if row.get(k) is None else
                                 json.dumps(row[k]) if isinstance(row.get(k), list) else row.get(k))
                             for k in columns if k in row})
    json_path = out / "sweep.json"
    json_path.write_text(json.dumps({"case": case_name, "vary": grid, "columns": columns, "points": rows},
                                    indent=1, default=str))
    return [csv_path, json_path]


def _numeric(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def default_figure(rows: list) -> str | None:
    """The first of :data:`FIGURES_OF_INTEREST` with a number in some row; else the first numeric figure."""
    for name in FIGURES_OF_INTEREST:
        if any(_numeric(row.get(name)) for row in rows):
            return name
    skip = HOUSEKEEPING | {"point", "status"}
    for row in rows:
        for key in sorted(row):
            if key not in skip and _numeric(row[key]):
                return key
    return None


def plot_sweep(path, grid: dict, rows: list, y: str | None = None):
    """Plot summary figure ``y`` against the first varied key, one line per value of the second.

    Uses matplotlib's Agg canvas directly (no pyplot, no display). Returns the path, or
    ``None`` when there is nothing numeric to plot.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    keys = list(grid)
    y = y or default_figure(rows)
    if y is None:
        return None
    x_key = keys[0]
    x_values = grid[x_key]
    numeric_x = all(_numeric(v) for v in x_values)
    series_key = keys[1] if len(keys) > 1 else None
    fig = Figure(figsize=(6.4, 4.4))
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    groups = grid[series_key] if series_key else [None]
    plotted = False
    for group in groups:
        xs, ys = [], []
        for i, xv in enumerate(x_values):
            for row in rows:
                if row.get(x_key) == xv and (series_key is None or row.get(series_key) == group) \
                        and _numeric(row.get(y)):
                    xs.append(xv if numeric_x else i)
                    ys.append(row[y])
        if not xs:
            continue
        order = sorted(range(len(xs)), key=lambda k: xs[k])
        label = None if series_key is None else f"{series_key} = {_format_value(group)}"
        ax.plot([xs[k] for k in order], [ys[k] for k in order], marker="o", label=label)
        plotted = True
    if not plotted:
        ax.text(0.5, 0.5, f"no numeric '{y}' in the runs", ha="center", va="center", transform=ax.transAxes)
    if numeric_x:
        positive = [v for v in x_values if v > 0]
        if len(positive) == len(x_values) and max(positive) / min(positive) >= 100:
            ax.set_xscale("log")
    else:
        ax.set_xticks(range(len(x_values)), [_format_value(v) for v in x_values])
    ax.set_xlabel(x_key)
    ax.set_ylabel(y)
    ax.grid(True, alpha=0.3)
    if series_key is not None and plotted:
        ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    return Path(path)


# ----------------------------------------------------------------- command line
@click.command("sweep")
@click.argument("case")
@click.option("--vary", "vary", multiple=True, required=True, metavar="TABLE.KEY=V1,V2,...",
              help="A key and its values (TOML each); repeatable: the grid is the product.")
@click.option("--out", "out", type=click.Path(file_okay=False, path_type=Path), required=True,
              help="Sweep folder: one sub-folder per point, plus sweep.csv, sweep.json, sweep.png.")
@click.option("--set", "sets", multiple=True, metavar="TABLE.KEY=VALUE", help="A fixed override for every point.")
@click.option("--backend", default="numpy", show_default=True, help="Solver backend of every point.")
@click.option("--workers", default=2, show_default=True, type=click.IntRange(min=1),
              help="Processes of the local pool (not used with --scheduler).")
@click.option("--scheduler", default=None, metavar="ADDRESS",
              help="Run on a Dask distributed cluster (e.g. tcp://host:8786); DIR must be shared with its workers.")
@click.option("--plot-y", "plot_y", default=None, metavar="KEY", help="Summary figure plotted (default: chosen).")
@click.option("--quiet", is_flag=True, help="No progress line.")
def sweep_command(case, vary, out, sets, backend, workers, scheduler, plot_y, quiet):
    """Run CASE over a grid of parameter values (resumable: complete points are kept)."""
    try:
        grid = parse_vary(vary)
        report = run_sweep(case, grid, out, sets=sets, backend=backend, workers=workers, scheduler=scheduler,
                           progress=not quiet, plot_y=plot_y)
    except IcritError as exc:
        raise click.ClickException(str(exc)) from None
    click.echo(f"{len(report.points)} points: {len(report.ran)} run, {len(report.reused)} reused, "
               f"{len(report.failed)} failed")
    for name, message in report.failed.items():
        click.echo(f"  failed {name}: {message}", err=True)
    click.echo("written " + ", ".join(str(p) for p in report.files))
    if report.failed:
        raise SystemExit(1)


#: Commands added to ``icrit`` (see :data:`icrit.cli.COMMAND_MODULES`).
COMMANDS = [sweep_command]
