"""Convergence studies: run time against error over a ladder of meshes and time steps.

``icrit bench convergence CASE [--levels 1,2,4] [--safeties 0.9,0.45] [--dt-level L] [--out DIR]``
runs CASE with ``mesh.cells_per_d`` = each level (at the first safety), then at
level ``--dt-level`` (default: the second finest level) with each further
``time.safety`` (smaller time steps), and writes into DIR:

``convergence.json``
    every rung: its parameters, cells, substep, run time, the error and the change
    against its neighbour;
``convergence.md``
    the same as a table;
``convergence.png``
    error against run time (log-log).

The error of a rung is taken against the closed form where the case has one (the
``relative_error*`` figure the case stores, e.g. the time to fracture of
``freund``), and otherwise against the finest run (finest mesh, first safety).
For a growing crack the difference of two runs is
:func:`icrit.results.crack_history.history_difference`, the relative L1 difference of their
crack-extension histories over the whole run. The *change* of a mesh rung is its
difference from the next finer mesh, that of a time-step rung its difference from
the same mesh at the first safety: the convergence criteria (e.g. ≤ 2 %) read
them off the two finest meshes and the two time steps.

Each rung's run folder is kept under ``DIR/runs/``.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import click

from icrit.errors import IcritError, InputError


def _extension(folder):
    """The crack-extension staircase and end time of a run folder (None without a growing crack)."""
    from icrit.results.crack_history import extension_history
    from icrit.results.files import read_results

    r = read_results(folder, fields=False)
    kinds = r.events.get("kind")
    if kinds is None or "crack/tip_x" not in r.series:
        return None, float(r.time[-1]) if len(r.time) else 0.0
    chosen = kinds == "tip-advance"
    if not chosen.any():
        return None, float(r.time[-1]) if len(r.time) else 0.0
    x0 = float(r.series["crack/tip_x"][0])
    return extension_history(r.events["time"][chosen], r.events["x"][chosen], x0), float(r.time[-1])


def crack_extension(folder):
    """The crack-extension staircase ``(times, extensions)`` of a run folder (``None`` without a growing
    crack) and the run's end time: what :func:`icrit.results.crack_history.history_difference` compares."""
    return _extension(folder)


def _closed_form_error(summary: dict):
    keys = sorted(k for k in summary if k.startswith("relative_error") and isinstance(summary[k], (int, float)))
    return (keys[0], float(summary[keys[0]])) if keys else (None, None)


def run_ladder(case_name: str, out, *, levels=(1, 2, 4), safeties=(0.9, 0.45), dt_level=None, overrides=(),
               backend: str = "numpy", overwrite: bool = False, echo=None) -> dict:
    """Run the ladder and write the table and plot (see the module notes).

    Returns the study as a dict (also written to ``convergence.json``).
    """
    from icrit.model.case import load_case
    from icrit.results.crack_history import history_difference
    from icrit.tools.run import run_case

    out = Path(out)
    base = load_case(case_name, list(overrides))
    mesh_file = str(base.data["mesh"]["file"])
    if mesh_file and not mesh_file.endswith(".geo"):
        # Every rung would run the same cells: a read mesh is taken as it is.
        raise InputError("mesh.file", mesh_file, "a .geo or a mesh generator: the ladder refines by "
                         "mesh.cells_per_d, which a mesh read from a file does not follow")
    levels = sorted({int(v) for v in levels})
    safeties = [float(s) for s in safeties]
    if not levels or min(levels) < 1:
        raise InputError("--levels", levels, "cells per d >= 1")
    if not safeties or not all(0 < s <= 1 for s in safeties):
        raise InputError("--safeties", safeties, "fractions of the stability limit in (0, 1]")
    if dt_level is None:
        dt_level = levels[-2] if len(levels) > 1 else levels[-1]
    if dt_level not in levels:
        raise InputError("--dt-level", dt_level, f"one of the levels {levels}")
    rungs = [("mesh", level, safeties[0]) for level in levels]
    rungs += [("dt", dt_level, s) for s in safeties[1:]]
    rows = []
    for kind, level, safety in rungs:
        label = f"cells_per_d={level}_safety={safety:g}"
        folder = out / "runs" / label
        if echo:
            echo(f"running {case_name}: {label}")
        case = load_case(case_name, list(overrides) + [f"mesh.cells_per_d={level}", f"time.safety={safety!r}"])
        summary = run_case(case, folder, backend=backend, progress=False, overwrite=overwrite)
        rows.append({"label": label, "kind": kind, "cells_per_d": level, "safety": safety, "dt": summary["dt"],
                     "n_substeps": summary["n_substeps"], "n_cells": summary.get("n_cells"),
                     "wall_time_s": summary["wall_time_s"], "folder": str(folder),
                     "initiation_time": summary.get("initiation_time"),
                     "arrest_times": summary.get("arrest_times"),
                     "reinitiation_times": summary.get("reinitiation_times"),
                     "run_mean_speeds": summary.get("run_mean_speeds"),
                     "crack_extension": summary.get("crack_extension"),
                     "closed_form": _closed_form_error(summary)})
    reference_row = next(r for r in rows if r["kind"] == "mesh" and r["cells_per_d"] == levels[-1])
    histories = {r["label"]: _extension(r["folder"]) for r in rows}
    reference, t_end = histories[reference_row["label"]]
    for r in rows:
        key, value = r.pop("closed_form")
        if key is not None:
            r["error"], r["error_against"] = value, f"closed form ({key})"
        elif histories[r["label"]][0] is not None and reference is not None:
            r["error"] = history_difference(histories[r["label"]][0], reference, t_end)
            r["error_against"] = f"finest run ({reference_row['label']}), crack-extension history"
        else:
            r["error"], r["error_against"] = None, "none (no closed form, no growing crack)"
    # Change against the neighbour: next finer mesh, or the same mesh at the first safety.
    for r in rows:
        if r["kind"] == "mesh":
            finer = [x for x in rows if x["kind"] == "mesh" and x["cells_per_d"] > r["cells_per_d"]]
            neighbour = finer[0] if finer else None
        else:
            neighbour = next(x for x in rows if x["kind"] == "mesh" and x["cells_per_d"] == r["cells_per_d"])
        r["change_against"] = neighbour["label"] if neighbour else None
        r["change"] = None
        if neighbour is not None:
            mine, other = histories[r["label"]][0], histories[neighbour["label"]][0]
            if mine is not None and other is not None:
                r["change"] = history_difference(mine, other, t_end)
            elif r.get("error_against", "").startswith("closed form") and neighbour.get("error") is not None:
                r["change"] = abs(r["error"] - neighbour["error"])
    study = {"case": case_name, "overrides": list(overrides), "levels": levels, "safeties": safeties,
             "dt_level": dt_level, "rows": rows}
    out.mkdir(parents=True, exist_ok=True)
    (out / "convergence.json").write_text(json.dumps(study, indent=2, default=_json_default) + "\n")
    (out / "convergence.md").write_text(markdown_table(study))
    _plot(study, out / "convergence.png")
    return study


def _json_default(obj):
    try:
        return float(obj)
    except (TypeError, ValueError):
        return str(obj)


#: ``json.dumps(..., default=json_default)``: numpy numbers as floats, anything else as its text.
json_default = _json_default


def _fmt(value, spec="{:.4g}"):
    if value is None:
        return ""
    if isinstance(value, float) and not math.isfinite(value):
        return str(value)
    if isinstance(value, list):
        return ", ".join(_fmt(v, spec) for v in value)
    if isinstance(value, (int, float)):
        return spec.format(value)
    return str(value)


def markdown_table(study: dict) -> str:
    """The study as a Markdown table (times in µs, speeds in m/s)."""
    lines = [f"# Convergence of {study['case']}", "",
             f"overrides: {' '.join(study['overrides']) or 'none'}; error against: "
             f"{study['rows'][0]['error_against'] if study['rows'] else ''}", "",
             "| rung | cells/d | safety | dt (ns) | cells | substeps | run time (s) | error | change | vs | "
             "initiation (µs) | arrests (µs) | reinitiations (µs) | mean speeds (m/s) |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]

    def us(value):
        """Seconds (or a list of them) in µs."""
        if value is None:
            return None
        return [x * 1e6 for x in value] if isinstance(value, list) else value * 1e6

    for r in study["rows"]:
        lines.append("| " + " | ".join([
            r["kind"], _fmt(r["cells_per_d"]), _fmt(r["safety"]), _fmt(r["dt"] * 1e9), _fmt(r["n_cells"], "{:d}"),
            _fmt(r["n_substeps"], "{:d}"), _fmt(r["wall_time_s"], "{:.1f}"), _fmt(r["error"], "{:.3%}"),
            _fmt(r["change"], "{:.3%}"), r["change_against"] or "", _fmt(us(r["initiation_time"]), "{:.2f}"),
            _fmt(us(r["arrest_times"]), "{:.1f}"), _fmt(us(r["reinitiation_times"]), "{:.1f}"),
            _fmt(r["run_mean_speeds"], "{:.1f}")]) + " |")
    return "\n".join(lines) + "\n"


def _plot(study: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.5, 4.2), dpi=110)
    for kind, marker in (("mesh", "o-"), ("dt", "s")):
        rows = [r for r in study["rows"] if r["kind"] == kind and r["error"] is not None and r["error"] > 0]
        if rows:
            ax.loglog([r["wall_time_s"] for r in rows], [r["error"] for r in rows], marker,
                      label="meshes (cells per d)" if kind == "mesh" else "time steps (safety)")
            for r in rows:
                ax.annotate(f"d/{r['cells_per_d']}, {r['safety']:g}", (r["wall_time_s"], r["error"]), fontsize=7,
                            textcoords="offset points", xytext=(4, 4))
    ax.set_xlabel("run time (s)")
    against = study["rows"][0]["error_against"] if study["rows"] else ""
    ax.set_ylabel("error")
    ax.set_title(f"{study['case']}: error vs run time\n(against {against})", fontsize=9)
    ax.grid(True, which="both", alpha=0.3)
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def _numbers(text: str, kind, option: str):
    try:
        return [kind(float(v)) if kind is int else kind(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise click.ClickException(f"{option} {text!r}: expected comma-separated numbers") from None


@click.command("convergence")
@click.argument("case")
@click.option("--out", "out", type=click.Path(file_okay=False, path_type=Path), default=None,
              help="Study folder (default: convergence-CASE).")
@click.option("--levels", default="1,2,4", show_default=True, help="mesh.cells_per_d ladder, comma-separated.")
@click.option("--safeties", default="0.9,0.45", show_default=True,
              help="time.safety ladder: the first for the meshes, the others at --dt-level.")
@click.option("--dt-level", "dt_level", type=int, default=None,
              help="cells_per_d of the time-step rungs (default: the second finest level).")
@click.option("--set", "overrides", multiple=True, metavar="TABLE.KEY=VALUE", help="Override a case key; repeatable.")
@click.option("--backend", default="numpy", show_default=True, help="Solver backend.")
@click.option("--overwrite", is_flag=True, help="Replace the results of an earlier study in --out.")
def convergence_command(case, out, levels, safeties, dt_level, overrides, backend, overwrite):
    """Run CASE over a ladder of meshes and time steps; table and plot of error vs run time."""
    out = out or Path(f"convergence-{Path(case).stem}")
    try:
        study = run_ladder(case, out, levels=_numbers(levels, int, "--levels"),
                           safeties=_numbers(safeties, float, "--safeties"), dt_level=dt_level,
                           overrides=overrides, backend=backend, overwrite=overwrite, echo=click.echo)
    except IcritError as exc:
        raise click.ClickException(str(exc)) from None
    click.echo(markdown_table(study))
    click.echo(f"written {out / 'convergence.md'}, {out / 'convergence.json'}, {out / 'convergence.png'}")


#: Sub-commands of ``icrit bench`` picked up by :mod:`icrit.cli`.
BENCH_COMMANDS = [convergence_command]
