"""The ``icrit`` command line: one command per job.

Examples
--------
::

    icrit cases
    icrit run strength-rate --out runs/sr --set load.rate=1e12
    icrit show runs/sr
    icrit bench --out bench.json
"""

from __future__ import annotations

import sys
from pathlib import Path

import click

from . import __version__
from .errors import IcritError, InputError


def _fail(exc: Exception) -> None:
    raise click.ClickException(str(exc))


def _describe(path: Path) -> str:
    """The results summary plus the case's own figures (closed-form comparisons, ...)."""
    import json

    import h5py

    from .results import summary as results_summary

    text = results_summary(path)
    with h5py.File(path, "r", locking=False) as f:
        raw = f.attrs.get("summary")
    if raw:
        figures = json.loads(raw)
        lines = []
        for key in sorted(figures):
            value = figures[key]
            if key in ("status", "n_events", "n_substeps", "dt", "t_end") or value is None:
                continue
            lines.append(f"  {key:32s} {value:.6g}" if isinstance(value, float) else f"  {key:32s} {value}")
        if lines:
            text += "\nfigures:\n" + "\n".join(lines)
    return text


@click.group()
@click.version_option(__version__, prog_name="icrit")
def main():
    """icrit: dynamic brittle fracture with the incubation-time criterion."""


@main.command("cases")
def cases_command():
    """List the built-in cases."""
    from .case import list_cases

    for name, description in list_cases().items():
        click.echo(f"{name:22s} {description}")


@main.command("backends")
def backends_command():
    """List the registered solver backends."""
    from .backend import available_backends

    for name, info in sorted(available_backends().items()):
        click.echo(f"{name:10s} {info.description}")


@main.command("run")
@click.argument("case")
@click.option("--backend", "backend", default="numpy", show_default=True, help="Solver backend (see icrit backends).")
@click.option("--out", "out", type=click.Path(file_okay=False, path_type=Path), required=True,
              help="Results folder (created; refused if it holds results unless --overwrite).")
@click.option("--set", "overrides", multiple=True, metavar="TABLE.KEY=VALUE",
              help="Override a key of the case file (type-checked); repeatable.")
@click.option("--option", "options", multiple=True, metavar="KEY=VALUE",
              help="Backend option (TOML value, e.g. skip_dormant=false); unknown keys list the valid ones.")
@click.option("--overwrite", is_flag=True, help="Replace the results of an earlier run in --out.")
@click.option("--quiet", is_flag=True, help="No progress bar.")
def run_command(case, backend, out, overrides, options, overwrite, quiet):
    """Run CASE (a built-in case name or a .toml file) and write OUT/results.h5."""
    from .backend import get_backend
    from .case import load_case
    from .orchestrator import run_case

    try:
        resolved = load_case(case, overrides)
        get_backend(backend)  # unknown names fail before anything is built
        run_case(resolved, out, backend=backend, progress=not quiet, overwrite=overwrite,
                 backend_options=_backend_options(options))
    except KeyboardInterrupt:
        click.echo(f"interrupted: partial results kept in {out / 'results.h5'} (complete = false)", err=True)
        sys.exit(130)
    except IcritError as exc:
        _fail(exc)
    click.echo(_describe(out / "results.h5"))


def _backend_options(items) -> dict:
    """``KEY=VALUE`` pairs (values parsed as TOML) of ``--option``."""
    import tomllib

    options = {}
    for item in items:
        key, sep, text = item.partition("=")
        if not sep or not key.strip():
            raise InputError("--option", item, "KEY=VALUE")
        try:
            options[key.strip()] = tomllib.loads(f"v = {text.strip()}")["v"]
        except tomllib.TOMLDecodeError:
            options[key.strip()] = text.strip()      # a bare word: a string
    return options


@main.command("show")
@click.argument("folder", type=click.Path(exists=True, file_okay=False, path_type=Path))
def show_command(folder):
    """Print a short summary of the run in FOLDER."""
    path = folder / "results.h5"
    if not path.exists():
        _fail(IcritError(f"{folder} holds no results.h5"))
    try:
        click.echo(_describe(path))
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
def bench_command(ctx, out, sizes, steps, peer_script, peer_python):
    """Measure element-steps per second of the numpy backend (criterion on).

    Without a sub-command: the numpy backend benchmark. Sub-commands run other studies.
    """
    if ctx.invoked_subcommand is not None:
        return
    from .bench import run_backend_benchmark

    try:
        counts = [int(float(s)) for s in sizes.split(",") if s.strip()]
    except ValueError:
        _fail(IcritError(f"--sizes {sizes!r}: expected comma-separated cell counts, e.g. 1e4,1e5"))
    try:
        report = run_backend_benchmark(counts, steps=steps, out=out, echo=click.echo,
                                       peer_script=peer_script, peer_python=peer_python)
    except IcritError as exc:
        _fail(exc)
    click.echo(f"written {out} ({len(report['runs'])} measurements)")


#: Modules that contribute commands: each defines ``COMMANDS`` (click commands for the top level)
#: and may define ``BENCH_COMMANDS`` (sub-commands of ``icrit bench``).
COMMAND_MODULES = ("icrit.report", "icrit.studies", "icrit.stress_test", "icrit.bench_backends", "icrit.sweep",
                   "icrit.render", "icrit.ballistic_study")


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
