"""The ``icrit`` command line: one command per job.

Examples
--------
::

    icrit cases
    icrit run strength-rate --out runs/sr --set study.rate=1e12
    icrit show runs/sr
    icrit bench --out bench.json
"""

from __future__ import annotations

import math
import sys
import warnings
from pathlib import Path

import click

from icrit import __version__
from icrit.errors import IcritError, InputError


def _fail(exc: Exception) -> None:
    ctx = click.get_current_context(silent=True)
    if ctx is not None and ctx.meta.get("icrit.debug"):
        raise exc
    raise click.ClickException(_message(exc))


def _describe(path: Path) -> str:
    """The results summary plus the case's own figures (closed-form comparisons, ...).

    Parameters
    ----------
    path : pathlib.Path
        A run folder or its ``results.h5``.

    Raises
    ------
    icrit.errors.ResultsFileError
        When the file is missing or not a readable results file (the message says why).
    """
    from icrit.results.files import read_results
    from icrit.results.files import summary as results_summary

    # One checked read (icrit.results.files.ResultsReader) for both parts: a bad file fails here,
    # naming its problem, and a partial one (complete = false) is described as such.
    run = read_results(path, fields=False)
    text = results_summary(run)
    figures = run.summary
    if figures:
        lines = []
        for key in sorted(figures):
            value = figures[key]
            if key in ("status", "n_events", "n_substeps", "dt", "t_end") or value is None:
                continue
            lines.append(f"  {key:32s} {value:.6g}" if isinstance(value, float) else f"  {key:32s} {value}")
        if lines:
            text += "\nfigures:\n" + "\n".join(lines)
    return text


class IcritGroup(click.Group):
    """The command group: a user sees a message for every error, a traceback only with ``--debug``.

    Errors icrit raises on purpose (:class:`~icrit.errors.IcritError`: bad input, a failing
    solver, an unstable run) print their message. So do the errors of the machine a user can
    act on: a file system refusing a path (:class:`OSError`), memory running out. Anything else
    is a bug: the message says so and how to see the traceback (``icrit --debug ...``).
    """

    def invoke(self, ctx):
        try:
            return super().invoke(ctx)
        except (click.exceptions.Exit, click.exceptions.Abort, click.ClickException):
            raise
        except KeyboardInterrupt:
            raise click.ClickException("interrupted") from None
        except Exception as exc:
            if ctx.meta.get("icrit.debug"):   # set by main's --debug (ctx.meta is shared)
                raise
            raise click.ClickException(_message(exc)) from None


def _message(exc: Exception) -> str:
    """What a user reads for an exception (see :class:`IcritGroup`)."""
    if isinstance(exc, IcritError):
        return str(exc)
    if isinstance(exc, MemoryError):
        return ("out of memory: the problem is too large for this machine (coarsen the mesh, shorten the run "
                "or ask for fewer fields)")
    if isinstance(exc, OSError):
        where = f" {exc.filename!r}" if exc.filename else ""
        return f"cannot use{where}: {exc.strerror or exc}"
    return (f"internal error ({type(exc).__name__}: {exc}); this is a bug in icrit, please report it with the "
            "command that gave it (icrit --debug ... shows the traceback)")


@click.group(cls=IcritGroup)
@click.version_option(__version__, prog_name="icrit")
@click.option("--debug", is_flag=True, help="Show the Python traceback of an error instead of its message.")
@click.pass_context
def main(ctx, debug):
    """icrit: dynamic brittle fracture with the incubation-time criterion."""
    ctx.meta["icrit.debug"] = debug
    if not debug:
        # A warning is for the user: its message on stderr, without the source line that raised it.
        warnings.showwarning = _show_warning


def _show_warning(message, category, filename, lineno, file=None, line=None):
    click.echo(f"warning: {message}", err=True)


@main.command("cases")
def cases_command():
    """List the built-in cases."""
    from icrit.model.case import list_cases

    for name, description in list_cases().items():
        click.echo(f"{name:22s} {description}")


@main.command("backends")
def backends_command():
    """List the registered solver backends: what each is, whether its solver was found here (where,
    which version, how to install a missing one) and the optional features it supports."""
    from icrit.run.backend import available_backends

    for name, info in sorted(available_backends().items()):
        click.echo(f"{name:10s} {info.description}")
        status = info.cls.solver_status()
        if status.found:
            version = f", version {status.version}" if status.version else ""
            click.echo(f"{'':10s} solver: found ({status.where}{version})")
        else:
            click.echo(f"{'':10s} solver: MISSING ({status.where}); install: {status.install}")
        # What a problem may need beyond the common core (Backend.features): the rest is refused.
        features = ", ".join(sorted(info.cls.features)).replace("_", " ") or "none"
        click.echo(f"{'':10s} optional features: {features}")


#: The columns of ``icrit materials``: key (as in case files), unit shown, factor from SI to that unit.
MATERIAL_COLUMNS = (("rho", "kg/m³", 1.0), ("E", "GPa", 1e-9), ("nu", "-", 1.0), ("sigma_c", "MPa", 1e-6),
                    ("K_IC", "MPa·√m", 1e-6), ("tau", "µs", 1e6), ("d", "mm", 1e3), ("c_d", "m/s", 1.0))


@main.command("materials")
@click.option("--json", "as_json", is_flag=True,
              help="Print JSON instead, in SI units: {\"units\": {key: unit}, \"materials\": {name: {key: value}}}.")
def materials_command(as_json):
    """List the material library: the six constants, the process-zone size d = (2/pi) K_IC^2/sigma_c^2,
    the dilatational wave speed c_d (plane strain) and where the values come from."""
    import json

    from icrit.model.materials import LIBRARY
    from icrit.setups.common import MATERIAL_KEYS

    rows = {name: {**{key: getattr(m, key) for key in MATERIAL_KEYS}, "d": m.d, "c_d": m.c_d("plane_strain"),
                   "source": m.source}
            for name, m in LIBRARY.items()}
    if as_json:
        units = {**MATERIAL_KEYS, "d": "m", "c_d": "m/s (plane strain)"}
        click.echo(json.dumps({"units": units, "materials": rows}, indent=2))
        return
    width = max(len(name) for name in rows)
    click.echo(f"{'name':{width}s} " + " ".join(f"{key:>9s}" for key, _, _ in MATERIAL_COLUMNS) + "  source")
    click.echo(f"{'':{width}s} " + " ".join(f"{'[' + unit + ']':>9s}" for _, unit, _ in MATERIAL_COLUMNS))
    for name, row in rows.items():
        values = " ".join(f"{row[key] * factor:9.6g}" for key, _, factor in MATERIAL_COLUMNS)
        click.echo(f"{name:{width}s} {values}  {row['source']}")


@main.command("run")
@click.argument("case")
@click.option("--backend", "backend", default="numpy", show_default=True, help="Solver backend (see icrit backends).")
@click.option("--out", "out", type=click.Path(file_okay=False, path_type=Path), required=True,
              help="Results folder (created; refused if it holds results unless --overwrite).")
@click.option("--set", "overrides", multiple=True, metavar="TABLE.KEY=VALUE",
              help="Override a key of the case file (type-checked); repeatable.")
@click.option("--option", "options", multiple=True, metavar="KEY=VALUE",
              help="Backend option (TOML value, e.g. skip_dormant=false); unknown keys list the valid ones.")
@click.option("--threads", "threads", type=int, default=None, metavar="N",
              help="Threads of the numpy backend's stepping kernel (1 to the cores; default 1): the same results "
                   "to round-off; recorded in results.h5.")
@click.option("--overwrite", is_flag=True, help="Replace the results of an earlier run in --out.")
@click.option("--resume", is_flag=True,
              help="Continue the interrupted or killed run in --out from its last checkpoint (give the same CASE, "
                   "--set, --backend and --option as the first time).")
@click.option("--quiet", is_flag=True, help="No progress bar.")
def run_command(case, backend, out, overrides, options, threads, overwrite, resume, quiet):
    """Run CASE (a built-in case name or a .toml file) and write OUT/results.h5.

    While it runs, OUT/checkpoint.npz is written every output.checkpoint_every seconds (default
    60) and when the run is interrupted (Ctrl-C, SIGTERM); --resume continues from there.
    """
    from icrit.model.case import load_case
    from icrit.run.backend import get_backend
    from icrit.run.checkpoint import CHECKPOINT_FILE, RunInterrupted
    from icrit.tools.run import run_case

    try:
        if resume and overwrite:
            raise InputError("--resume", "with --overwrite", "one of the two: --resume continues the run in --out, "
                             "--overwrite replaces it")
        resolved = load_case(case, overrides)
        backend_cls = get_backend(backend)  # unknown names fail before anything is built
        backend_options = _backend_options(options)
        if threads is not None:
            if "threads" not in (backend_cls.option_defaults or {}):
                raise InputError("--threads", threads, f"the numpy backend only (backend {backend!r} runs an "
                                 "external solver on threads of its own)")
            backend_options["threads"] = threads
        run_case(resolved, out, backend=backend, progress=not quiet, overwrite=overwrite,
                 backend_options=backend_options, resume=resume)
    except KeyboardInterrupt as exc:
        hint = ""
        if (out / CHECKPOINT_FILE).is_file():
            hint = f"; continue it with the same command and --resume (checkpoint {out / CHECKPOINT_FILE})"
        click.echo(f"interrupted: partial results kept in {out / 'results.h5'} (complete = false){hint}", err=True)
        # 128 + the signal, as a shell reports a process a signal ended (SIGINT: 130, SIGTERM: 143).
        sys.exit(128 + exc.signum if isinstance(exc, RunInterrupted) else 130)
    except IcritError as exc:
        _fail(exc)
    click.echo(_describe(out / "results.h5"))


def _backend_options(items) -> dict:
    """``KEY=VALUE`` pairs (values parsed as TOML) of ``--option``."""
    from icrit.model.case import parse_value

    options = {}
    for item in items:
        key, sep, text = item.partition("=")
        if not sep or not key.strip():
            raise InputError("--option", item, "KEY=VALUE")
        # One TOML value (a bare word: a string); never more keys or tables.
        options[key.strip()] = parse_value(text.strip(), f"--option {key.strip()}")
    return options


@main.command("show")
@click.argument("folder", type=click.Path(exists=True, file_okay=False, path_type=Path))
def show_command(folder):
    """Print a short summary of the run in FOLDER (also of an unfinished run, marked incomplete)."""
    try:
        # The folder, not FOLDER/results.h5: a missing file is then reported as "FOLDER holds no results.h5".
        click.echo(_describe(folder))
    except IcritError as exc:
        _fail(exc)


@main.group("bench", invoke_without_command=True)
@click.pass_context
@click.option("--out", "out", type=click.Path(dir_okay=False, path_type=Path), default=Path("bench.json"),
              show_default=True, help="JSON file the figures are written to.")
@click.option("--sizes", default="1e4,1e5,1e6", show_default=True, help="Cell counts, comma-separated.")
@click.option("--steps", default=0, help="Substeps per measurement (0: about 2 s of work each).")
@click.option("--peer-script", type=click.Path(exists=True, dir_okay=False, path_type=Path), default=None,
              help="A peer code's benchmark script to measure on the same meshes (e.g. the Akantu one).")
@click.option("--peer-python", default=None, help="Interpreter that has the peer code installed.")
@click.option("--repeats", default=3, show_default=True,
              help="Measurements of each figure, the cases taking turns (median and best reported).")
@click.option("--baseline", is_flag=True, help="Also measure the same substep and criterion in plain numpy.")
@click.option("--threads", "threads", default="1", show_default=True,
              help="Kernel thread counts, comma-separated (e.g. 1,2): each size is measured with each.")
@click.option("--dim", "dim", type=int, default=2, show_default=True,
              help="2: Q4 and T3 plane-strain squares; 3: hexahedra and tetrahedra in a cube (criterion on xx, yy, "
                   "zz; peer script e.g. the Akantu 3D one).")
@click.option("--window-precision", "window_precision", type=click.Choice(["float64", "float32"]), default="float64",
              show_default=True, help="Precision of the criterion windows' history rings.")
def bench_command(ctx, out, sizes, steps, peer_script, peer_python, repeats, baseline, threads, dim,
                  window_precision):
    """Measure element-steps per second of the numpy backend (criterion on), the machine's memory
    bandwidth and the bytes a substep moves per cell.

    Without a sub-command: the numpy backend benchmark. Sub-commands run other studies.
    """
    if ctx.invoked_subcommand is not None:
        return
    from icrit.budget import check_cells
    from icrit.tools.bench import run_backend_benchmark

    counts = []
    for text in sizes.split(","):
        try:
            value = float(text)
        except ValueError:
            value = float("nan")
        if not (math.isfinite(value) and value >= 1 and value == int(value)):
            _fail(InputError("--sizes", text.strip(), "comma-separated cell counts >= 1, e.g. 1e4,1e5"))
        check_cells(value, "--sizes")
        counts.append(int(value))
    if steps < 0:
        _fail(InputError("--steps", steps, "a number of substeps >= 0 (0: about 2 s of work each)"))
    if repeats < 1:
        _fail(InputError("--repeats", repeats, "a number of repeats >= 1"))
    if dim not in (2, 3):
        _fail(InputError("--dim", dim, "2 or 3"))
    if dim == 3 and baseline:
        _fail(InputError("--baseline", "with --dim 3", "the plain-numpy baseline in 2D only"))
    from icrit.run.backend import get_backend

    thread_counts = []
    for text in threads.split(","):
        try:
            count = int(text)
            get_backend("numpy").check_options({"threads": count})
        except InputError as exc:
            _fail(InputError("--threads", text.strip(), exc.allowed))
        except ValueError:
            _fail(InputError("--threads", text.strip(), "comma-separated thread counts, e.g. 1,2"))
        thread_counts.append(count)
    try:
        report = run_backend_benchmark(counts, steps=steps, out=out, echo=click.echo,
                                       peer_script=peer_script, peer_python=peer_python,
                                       repeats=repeats, baseline=baseline, threads=tuple(thread_counts), dim=dim,
                                       window_precision=window_precision)
    except IcritError as exc:
        _fail(exc)
    click.echo(f"written {out} ({len(report['runs'])} measurements)")


#: Modules that contribute commands: each defines ``COMMANDS`` (click commands for the top level)
#: and may define ``BENCH_COMMANDS`` (sub-commands of ``icrit bench``).
COMMAND_MODULES = ("icrit.tools.report", "icrit.tools.convergence", "icrit.tools.stress_test",
                   "icrit.tools.bench_backends", "icrit.tools.sweep", "icrit.tools.render", "icrit.tools.ballistic",
                   "icrit.tools.check", "icrit.tools.crack_speed_study", "icrit.tools.pareto",
                   "icrit.tools.bench_startup")


def _add_commands() -> None:
    import importlib

    for name in COMMAND_MODULES:
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as exc:
            if exc.name == name:      # that module is not part of this installation
                continue
            raise
        for command in getattr(module, "COMMANDS", ()):
            main.add_command(command)
        for command in getattr(module, "BENCH_COMMANDS", ()):
            bench_command.add_command(command)


_add_commands()

if __name__ == "__main__":  # pragma: no cover
    main()
