"""``icrit bench startup``: how long ``icrit run`` takes before its first substep, and after its last.

Each case is run with ``icrit run CASE --quiet`` in a fresh process, ``repeats + 1`` times;
the first run warms the caches (numba's compiled kernels, Python's bytecode) and is reported
apart (``first_*``), the others are the warm figures (median and least). From each run:

``startup_s``
    From the process's start to its first substep: the interpreter, the imports, the numba
    cache load, reading the case, meshing, building the backend and the rules. The run
    records it in its summary (:mod:`icrit.run.clock`).
``run_s``
    The run's own ``wall_time_s`` (the substeps, the rules, the records).
``finish_s``
    The rest of the process: the case's figures, the ParaView files, the closing summary.

Two references go with them: the interpreter alone (``python -c pass``) and
``import icrit.cli`` (what every command loads). Where numba keeps its cache and whether
Python may write bytecode (``PYTHONDONTWRITEBYTECODE`` set means every import compiles the
sources again) are recorded, since both change the figures.

Examples
--------
>>> report = run_startup_benchmark(["strength-rate"], repeats=1, overrides=["mesh.nx=2"])  # doctest: +SKIP
>>> report["cases"]["strength-rate"]["startup_s_median"] < 5.0  # doctest: +SKIP
True
"""

from __future__ import annotations

import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import click

from icrit import __version__
from icrit.errors import IcritError, InputError, SolverError

#: The cases measured by default: those whose whole run takes a few seconds.
DEFAULT_CASES = ("strength-rate", "pulse-threshold", "spall", "freund", "pmma-ballistic")
#: The start-up target of a run on a warm cache, in s.
TARGET_S = 1.5
#: The command line of the ``icrit`` console script, with this interpreter. ``-P``: the working
#: folder does not go first on the import path, as for the script (from a source checkout it
#: would import the checkout's ``icrit``, not the installed one).
_ICRIT = (sys.executable, "-P", "-c", "import sys; from icrit.cli import main; sys.exit(main())")


def _timed(argv, env=None) -> tuple[float, subprocess.CompletedProcess]:
    t0 = time.perf_counter()
    done = subprocess.run(argv, capture_output=True, text=True, env=env, timeout=3600)
    return time.perf_counter() - t0, done


def _least_of(argv, repeats: int) -> float:
    """Least wall time of ``repeats`` launches of ``argv`` (the least is the launch the machine disturbed least)."""
    return min(_timed(argv)[0] for _ in range(repeats))


def _summary(folder: Path) -> dict:
    from icrit.results.files import read_results

    return read_results(folder, fields=False).summary


def measure_case(case: str, repeats: int, overrides=(), work: Path | None = None) -> dict:
    """Start-up, run and finish times of ``repeats + 1`` runs of ``case`` (the first warms the caches)."""
    runs = []
    with tempfile.TemporaryDirectory(dir=work) as scratch:
        for k in range(repeats + 1):
            out = Path(scratch) / f"run{k}"
            argv = [*_ICRIT, "run", case, "--out", str(out), "--quiet"]
            for item in overrides:
                argv += ["--set", item]
            total, done = _timed(argv)
            if done.returncode != 0:
                raise SolverError(f"icrit run {case} failed (exit {done.returncode}): "
                                  f"{(done.stderr or done.stdout).strip()[-400:]}")
            summary = _summary(out)
            startup, run = float(summary["startup_s"]), float(summary["wall_time_s"])
            runs.append({"process_s": total, "startup_s": startup, "run_s": run,
                         "finish_s": max(total - startup - run, 0.0)})
    first, warm = runs[0], runs[1:]
    row: dict = {f"first_{key}": value for key, value in first.items()}
    for key in ("process_s", "startup_s", "run_s", "finish_s"):
        values = [r[key] for r in warm]
        row[f"{key}_median"] = statistics.median(values)
        row[f"{key}_least"] = min(values)
    row["runs"] = runs
    return row


def _numba_cache() -> dict:
    """Where numba writes the compiled kernels of an installed icrit (beside the sources, or the fallback)."""
    import icrit

    package = Path(icrit.__file__).parent
    chosen = os.environ.get("NUMBA_CACHE_DIR") or ""
    return {"NUMBA_CACHE_DIR": chosen or None, "package": str(package),
            "beside_sources_writable": os.access(package, os.W_OK | os.X_OK),
            "bytecode_written": not (sys.dont_write_bytecode or os.environ.get("PYTHONDONTWRITEBYTECODE"))}


def run_startup_benchmark(cases, repeats: int = 3, overrides=(), out: Path | None = None, echo=None,
                          launches: int = 3) -> dict:
    """Measure every case of ``cases`` (see the module notes); write JSON to ``out``; return the report.

    ``launches``: launches of each reference (the interpreter alone, ``import icrit.cli``); the least counts.
    """
    from icrit.model.case import load_case

    for case in cases:
        load_case(case, list(overrides))      # an unknown case or a bad --set fails before any run
    if not isinstance(repeats, int) or repeats < 1:
        raise InputError("--repeats", repeats, "an integer >= 1 (warm runs after the one that warms the caches)")
    interpreter = _least_of([sys.executable, "-P", "-c", "pass"], launches)
    imports = _least_of([sys.executable, "-P", "-c", "import icrit.cli"], launches)
    if echo:
        echo(f"interpreter alone {interpreter:.3f} s; import icrit.cli {imports:.3f} s (least of {launches})")
    rows = {}
    for case in cases:
        row = measure_case(case, repeats, overrides)
        rows[case] = row
        if echo:
            mark = "within" if row["startup_s_median"] <= TARGET_S else "over"
            echo(f"{case:20s} start-up {row['startup_s_median']:.2f} s (least {row['startup_s_least']:.2f}; "
                 f"first run {row['first_startup_s']:.2f}), run {row['run_s_median']:.2f} s, "
                 f"finish {row['finish_s_median']:.2f} s  [{mark} {TARGET_S} s]")
    report = {"icrit_version": __version__, "benchmark": "icrit run: process start to first substep (warm caches)",
              "target_s": TARGET_S, "repeats": repeats, "overrides": list(overrides),
              "interpreter_s": interpreter, "import_cli_s": imports, "numba_cache": _numba_cache(),
              "load_average": list(os.getloadavg()) if hasattr(os, "getloadavg") else None, "cases": rows}
    if out is not None:
        Path(out).write_text(json.dumps(report, indent=2) + "\n")
    return report


@click.command("startup")
@click.option("--cases", default=",".join(DEFAULT_CASES), show_default=True,
              help="Cases to run (built-in names or .toml files), comma-separated.")
@click.option("--repeats", default=3, show_default=True, help="Warm runs per case (after one that warms the caches).")
@click.option("--set", "overrides", multiple=True, metavar="TABLE.KEY=VALUE",
              help="Override a key of every case; repeatable.")
@click.option("--out", "out", type=click.Path(dir_okay=False, path_type=Path), default=Path("bench-startup.json"),
              show_default=True, help="JSON file the figures are written to.")
def startup_bench_command(cases, repeats, overrides, out):
    """Time from `icrit run` to the first substep (warm caches), the run, and what follows it."""
    names = [name.strip() for name in cases.split(",") if name.strip()]
    try:
        if not names:
            raise InputError("--cases", cases, "one or more case names, comma-separated")
        run_startup_benchmark(names, repeats=repeats, overrides=overrides, out=out, echo=click.echo)
    except IcritError as exc:
        raise click.ClickException(str(exc)) from None
    click.echo(f"written {out}")


BENCH_COMMANDS = [startup_bench_command]
