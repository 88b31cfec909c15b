"""``icrit check`` (what a case will cost, without running it) and ``icrit new`` (a starting file).

``check_case`` builds a case's set-up and its backend as a run would — every refusal a run would
give before it starts comes here too — and reports the mesh, the substep and its stability
limit, the substeps, and the estimated memory and run time. The run time uses this machine's
``icrit bench`` figures when a bench file is at hand (the measured element-steps per second
at the nearest cell count), else the backend's declared typical throughput.

``starting_file`` writes a commented case file: a problem description with every table and
key (units, defaults and allowed values in the comments), or ``extends = CASE`` followed by
the keys of that case, commented out, to change what one needs.

Examples
--------
>>> from icrit.model.case import load_case
>>> report = check_case(load_case("strength-rate", ["mesh.nx=2"]))
>>> report["cells"], report["substeps"] > 0, report["memory_bytes"] > 0
(2, True, True)
"""

from __future__ import annotations

import json
import math
import tempfile
from pathlib import Path

import click

from icrit.budget import PEAK_BYTES_PER_CELL, available_memory
from icrit.errors import InputError
from icrit.model import description
from icrit.model.case import load_case
from icrit.run.backend import get_backend
from icrit.run.orchestrator import check_snapshot_fields, choose_dt
from icrit.setups import build_setup

#: Where ``icrit check`` looks for this machine's benchmark figures by default (``icrit bench``'s default).
DEFAULT_BENCH_FILE = Path("bench.json")


def bench_throughput(bench_file: Path | None, cell_type: str, n_cells: int) -> tuple[float, str] | None:
    """Measured element-steps per second of the numpy backend at the cell count nearest
    ``n_cells`` (on a log scale) for ``cell_type``, and where it comes from; ``None`` when the
    file is absent or holds no such run."""
    if bench_file is None or not bench_file.is_file():
        return None
    try:
        runs = json.loads(bench_file.read_text()).get("runs", [])
        rows = [(r["n_cells"], float(r["element_steps_per_s"])) for r in runs if r.get("cell_type") == cell_type]
    except (OSError, ValueError, AttributeError, KeyError, TypeError):
        return None
    rows = [(n, rate) for n, rate in rows if n > 0 and math.isfinite(rate) and rate > 0]
    if not rows:
        return None
    n, rate = min(rows, key=lambda row: abs(math.log(row[0] / max(n_cells, 1))))
    return rate, f"{bench_file} ({n} {cell_type} cells)"


def check_case(case, backend: str = "numpy", bench_file: Path | None = DEFAULT_BENCH_FILE) -> dict:
    """The figures of a case before it runs (raises what a run would raise before it starts)."""
    setup = build_setup(case)
    backend_cls = get_backend(backend)
    backend_cls.check_options(setup.backend_options)
    check_snapshot_fields(setup, backend_cls)
    backend_cls.refuse_unsupported(setup.problem, setup.feature_keys)
    mesh = setup.problem.mesh
    with tempfile.TemporaryDirectory(prefix="icrit-check-") as workdir:
        solver = backend_cls(setup.problem, Path(workdir), setup.backend_options, case_name=case.name,
                             case_hash=case.hash)
        try:
            released = any(rule.changes_topology for rule in setup.rules)
            limit = solver.critical_dt(released=released)
            dt = choose_dt(setup, solver)
        finally:
            solver.close()
    substeps = math.ceil(setup.t_end / dt)
    measured = bench_throughput(bench_file, mesh.cell_type, mesh.n_cells) if backend == "numpy" else None
    if measured is not None:
        rate, rate_source = measured
    else:
        rate, rate_source = backend_cls.cell_steps_per_second, f"the {backend} backend's typical figure"
    seconds = substeps * (backend_cls.substep_overhead_s + mesh.n_cells / rate)
    return {
        "case": case.name, "backend": backend, "cells": mesh.n_cells, "nodes": mesh.n_nodes,
        "cell_type": mesh.cell_type, "materials": [m.name for m in setup.problem.materials],
        "d": [m.d for m in setup.problem.materials], "end_time": setup.t_end, "dt": dt,
        "stability_limit": limit, "substeps": substeps, "memory_bytes": mesh.n_cells * PEAK_BYTES_PER_CELL,
        "memory_available_bytes": available_memory(), "cell_steps_per_second": rate,
        "throughput_source": rate_source, "run_time_s": seconds,
    }


def format_report(report: dict) -> str:
    """The figures of :func:`check_case` as lines for the terminal."""
    d = ", ".join(f"{name} {value * 1e3:.4g} mm" for name, value in zip(report["materials"], report["d"],
                                                                         strict=True))
    return "\n".join([
        f"case {report['case']}: valid on the {report['backend']} backend",
        f"  mesh        {report['cells']} {report['cell_type']} cells, {report['nodes']} nodes",
        f"  d           {d}",
        f"  substep     {report['dt']:.4g} s (stability limit {report['stability_limit']:.4g} s)",
        f"  substeps    {report['substeps']} to {report['end_time']:.4g} s",
        f"  memory      ~{report['memory_bytes'] / 2**20:.4g} MiB (available "
        f"{report['memory_available_bytes'] / 2**30:.3g} GiB; {PEAK_BYTES_PER_CELL} B/cell)",
        f"  run time    ~{_duration(report['run_time_s'])} at {report['cell_steps_per_second']:.3g} cell-steps/s "
        f"({report['throughput_source']})",
    ])


def _duration(seconds: float) -> str:
    if seconds < 120:
        return f"{seconds:.3g} s"
    if seconds < 7200:
        return f"{seconds / 60:.3g} min"
    return f"{seconds / 3600:.3g} h"


# ------------------------------------------------------------------ starting files
#: Values of a starting file that differ from the defaults: a material and its group to begin with.
STARTER_VALUES = {("materials", "name"): "homalite-100", ("materials", "groups"): ["plate"],
                  ("mesh", "file"): "plate.geo"}

def starting_file(name: str, base: str | None = None) -> str:
    """The text of a commented starting case file.

    Without ``base``: a problem description naming every table, with an example entry of each
    named table and every key's unit, default and allowed values in a comment. With ``base``
    (a built-in case or a .toml path): ``extends = base`` and the base's keys, commented out.
    """
    if base is not None:
        return _extending_file(name, base)
    lines = [f"# {name}: a problem description (icrit {_version()}); the reference of every key is",
             "# cases/README.md. Mesh a .geo of your own or read a mesh file; name its groups",
             "# (gmsh physical groups) in the tables below. Check it with `icrit check FILE`.", ""]
    for table_name, table in description.SCHEMA.items():
        lines.append(f"# {table.doc}")
        if table.named:
            entry = {"materials": "glass", "loads": "pull", "supports": "bottom", "fracture": "zone",
                     "contacts": "impact", "probes": "tip"}.get(table_name, "one")
            keys = ["kind", *next(iter(table.kinds.values()))] if table.kinds else list(table.keys)
            kind = next(iter(table.kinds)) if table.kinds else None
            block = [f"[{table_name}.{entry}]"]
            block += [_commented_key(table_name, key, table.keys[key], kind) for key in keys]
            if table.kinds:
                block.append("#   other kinds: " + "; ".join(f"{k} ({', '.join(v)})" for k, v in table.kinds.items()))
            if table_name in ("contacts", "probes"):
                # Optional tables: shown commented out, so the file checks without the groups they name.
                block = ["# " + line for line in block]
            lines += block
        else:
            lines.append(f"[{table_name}]")
            for key, spec in table.keys.items():
                lines.append(_commented_key(table_name, key, spec, None, name=name))
        lines.append("")
    return "\n".join(lines)


def _commented_key(table: str, key: str, spec: description.Key, kind: str | None, name: str = "") -> str:
    value: object
    if table == "case" and key == "model":
        value = description.MODEL
    elif table == "case" and key == "description":
        value = name
    elif key == "kind" and kind is not None:
        value = kind
    elif (table, key) in STARTER_VALUES:
        value = STARTER_VALUES[table, key]
    elif spec.default is not description.REQUIRED:
        value = spec.default
    elif spec.example is not None:
        value = spec.example
    else:
        value = spec.choices[0] if spec.choices else ""
    unit = f" [{spec.unit}]" if spec.unit else ""
    default = "required" if spec.default is description.REQUIRED else f"default {description.toml_value(spec.default)}"
    text = f"{key} = {description.toml_value(value)}"
    return f"{text:40s} # {spec.doc}{unit}; {default}; {spec.describe_range()}"


def _extending_file(name: str, base: str) -> str:
    case = load_case(base)
    lines = [f"# {name}: builds on {base} (icrit {_version()}) and changes only what it states.",
             "# Uncomment a key and change its value; the rest stays the base case's.",
             f"extends = {description.toml_value(base)}", ""]
    for table, values in case.data.items():
        if not isinstance(values, dict):
            continue
        if table == "case":
            values = {k: v for k, v in values.items() if k != "model"}     # the base's model stays
        spec = description.SCHEMA.get(table) if case.model == description.MODEL else None
        if spec is not None and spec.named:
            # [loads.NAME] and the like: one table per named entry.
            for entry, keys in values.items():
                _commented_table(lines, f"{table}.{entry}", keys)
        else:
            _commented_table(lines, table, values)
    return "\n".join(lines)


def _commented_table(lines: list, path: str, values: dict) -> None:
    """``[path]`` and its keys (an inline table as one TOML value), all as comments."""
    lines.append(f"# [{path}]")
    for key, value in values.items():
        lines.append(f"# {key} = {description.toml_value(value)}")
    lines.append("")


def _version() -> str:
    from icrit import __version__

    return __version__


# ------------------------------------------------------------------ commands
@click.command("check")
@click.argument("case")
@click.option("--backend", default="numpy", show_default=True, help="Solver backend (see icrit backends).")
@click.option("--set", "overrides", multiple=True, metavar="TABLE.KEY=VALUE", help="Override a case parameter.")
@click.option("--bench", "bench_file", type=click.Path(dir_okay=False, path_type=Path), default=DEFAULT_BENCH_FILE,
              show_default=True, help="This machine's `icrit bench` figures, for the run-time estimate.")
@click.option("--json", "as_json", is_flag=True, help="Print the figures as JSON.")
def check_command(case, backend, overrides, bench_file, as_json):
    """Validate CASE without running it: mesh, substep and its limit, substeps, memory, run time."""
    # Errors are the command group's to print (a message; the traceback with icrit --debug).
    report = check_case(load_case(case, overrides), backend, bench_file)
    click.echo(json.dumps(report, indent=2) if as_json else format_report(report))


@click.command("new")
@click.argument("name")
@click.option("--from", "base", default=None, help="A built-in case (or .toml file) to build on (extends).")
@click.option("--out", "out", type=click.Path(dir_okay=False, path_type=Path), required=True,
              help="The case file to write (not overwritten).")
def new_command(name, base, out):
    """Write a commented starting case file NAME to --out (a problem description, or one that extends --from)."""
    if not name.isprintable() or not name.strip():
        raise InputError("NAME", name, "a name of printable characters on one line")
    if out.suffix != ".toml":
        raise InputError("--out", str(out), "a path ending in .toml")
    text = starting_file(name, base)
    # Exclusive creation: an existing file (or one made meanwhile) is never overwritten.
    try:
        with open(out, "x") as handle:
            handle.write(text)
    except FileExistsError:
        raise InputError("--out", str(out), "a file that does not exist yet (icrit new never overwrites)") from None
    click.echo(f"written {out}; check it with: icrit check {out}")


COMMANDS = (check_command, new_command)
