"""``icrit ballistic``: residual-velocity curves and ballistic limits of plates (case ``pmma-ballistic``).

For each plate thickness (``--thickness``, default the paper's 4, 5, 6 and 10 mm; the case's
``mesh.thickness``) and impact speed V (the case's ``loads.impact.value = [0, -V]``):

* the residual-velocity curve: the case run at every impact speed of ``--speeds``
  (an :func:`icrit.tools.sweep.run_sweep` over thickness × speed, so it runs on the local
  process pool or on a Dask cluster with ``--scheduler``, resumable);
* the ballistic limit V_bl: bisection on the impact speed between the fastest speed
  of the curve that does not perforate and the slowest that does, until the bracket
  is narrower than ``--tol`` × its upper end (default 2 %); V_bl is the middle of the
  last bracket, so it is known to ± tol/2. A curve without such a pair is extended
  (halving the lowest or doubling the highest speed) a few times before giving up.
  The thicknesses are bisected in parallel (one process each, ``--workers``).

What it writes into ``--out``: ``curves/`` (the sweep, one folder per point),
``limit/<thickness>/V=<speed>/`` (the bisection runs), ``ballistic.json`` and
``ballistic.csv`` (every run: thickness, impact speed, perforated, residual velocity;
the limits), ``ballistic.png`` (residual against impact speed per thickness, the
limits marked) and ``pattern-H=<thickness>.png`` (the fracture pattern of the slowest
perforating run of each plate, icrit.tools.render; of a solid model ``-front.png`` and
``-side.png``, the quarter mirrored into the whole plate). With ``--3d`` the solid quarter
model (case ``pmma-ballistic-3d``) runs, then the axisymmetric one at the same thicknesses and
speeds in ``axisymmetric/``, and ``comparison.json`` / ``comparison.png`` put them side by side.

Examples
--------
::

    icrit ballistic --out runs/ballistic                      # 4 thicknesses, default speeds
    icrit ballistic --thickness 6e-3 --speeds 100,200,300 --tol 0.05 --out runs/b6
    icrit ballistic --3d --out runs/b3d     # the solid quarter model, and the axisymmetric one beside it
"""

from __future__ import annotations

import csv
import json
import math
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context
from pathlib import Path

import click

from icrit.errors import IcritError, InputError

#: The paper's plate thicknesses, in m.
THICKNESSES = (4.0e-3, 5.0e-3, 6.0e-3, 10.0e-3)
#: Impact speeds of the default curves, in m/s.
SPEEDS = (100.0, 200.0, 300.0, 400.0, 600.0)
#: Times a bracket may be extended (speed halved or doubled) before the search gives up.
MAX_EXTENSIONS = 4
#: The case keys the study sets: the plate thickness, and the impactor's initial velocity [0, -V]
#: ([0, 0, -V] in a solid).
THICKNESS_KEY = "mesh.thickness"
VELOCITY_KEY = "loads.impact.value"
#: The cases of ``--3d``: the solid quarter model and the axisymmetric model it is compared with.
SOLID_CASE = "pmma-ballistic-3d"
AXISYMMETRIC_CASE = "pmma-ballistic"


def is_solid_case(case_name: str) -> bool:
    """The case is a solid (3D) model: its impact velocity has three components."""
    from icrit.model.case import load_case

    return load_case(case_name).data["body"]["analysis"] == "solid"


def impact_velocity(speed: float, solid: bool) -> list[float]:
    """The impactor's initial velocity along -z at ``speed``: [0, -V], or [0, 0, -V] in a solid."""
    return [0.0, 0.0, -speed] if solid else [0.0, -speed]


def _run(case_name: str, sets, thickness: float, speed: float, out: Path, backend: str) -> dict:
    """One run (reused when complete and of the same case); its summary."""
    from icrit.model.case import load_case
    from icrit.tools.sweep import _toml_literal, is_complete, read_summary, run_point

    velocity = impact_velocity(speed, is_solid_case(case_name))
    case = load_case(case_name, list(sets) + [f"{THICKNESS_KEY}={_toml_literal(thickness)}",
                                              f"{VELOCITY_KEY}={_toml_literal(velocity)}"])
    if is_complete(out, case.hash):
        return read_summary(out)
    return run_point(case, out, backend)


def ballistic_limit(case_name: str, thickness: float, lo: float, hi: float, tol: float, out, *,
                    sets=(), backend: str = "numpy", known: dict | None = None) -> dict:
    """Bisect the ballistic limit of one plate between ``lo`` (no perforation) and ``hi`` (perforation).

    ``known`` maps impact speeds already run (e.g. the curve's) to ``(summary, folder)``; those
    are not run again. Returns the limit, the last bracket and every run (speed, perforated,
    residual velocity).
    """
    if not (0 < tol < 1):
        raise InputError("--tol", tol, "a relative tolerance in (0, 1)")
    if not (0 < lo < hi):
        raise InputError("bracket", (lo, hi), "0 < lo < hi (m/s)")
    out = Path(out)
    runs = []

    def perforates(speed: float) -> bool:
        if known and speed in known:
            summary, folder = known[speed]
        else:
            folder = out / f"V={speed:.6g}"
            summary = _run(case_name, sets, thickness, speed, folder, backend)
        runs.append({"thickness": thickness, "speed": speed, "perforated": bool(summary.get("perforated")),
                     "residual_velocity": summary.get("residual_velocity"), "folder": str(folder)})
        return bool(summary.get("perforated"))

    for _ in range(MAX_EXTENSIONS + 1):
        if not perforates(lo):
            break
        hi, lo = lo, 0.5 * lo
    else:
        raise IcritError(f"thickness {thickness:g} m: perforated down to {lo:g} m/s; no bracket found")
    for _ in range(MAX_EXTENSIONS + 1):
        if perforates(hi):
            break
        lo, hi = hi, 2.0 * hi
    else:
        raise IcritError(f"thickness {thickness:g} m: not perforated up to {hi:g} m/s; no bracket found")
    while hi - lo > tol * hi:
        mid = 0.5 * (lo + hi)
        if perforates(mid):
            hi = mid
        else:
            lo = mid
    return {"thickness": thickness, "limit": 0.5 * (lo + hi), "bracket": [lo, hi], "tolerance": tol,
            "runs": runs}


def _bracket(rows: list, thickness: float, speeds) -> tuple:
    """Fastest non-perforating and slowest perforating speed of a curve (defaults at the ends)."""
    mine = [r for r in rows if math.isclose(r["thickness"], thickness) and r["perforated"] is not None]
    stopped = [r["speed"] for r in mine if not r["perforated"]]
    through = [r["speed"] for r in mine if r["perforated"]]
    lo = max((s for s in stopped if not through or s < min(through)), default=min(speeds) / 2)
    hi = min((s for s in through if s > lo), default=max(speeds) * 2)
    return lo, hi


def run_study(case_name: str, thicknesses, speeds, out, *, tol: float = 0.02, sets=(), backend: str = "numpy",
              workers: int = 2, scheduler: str | None = None, progress: bool = True) -> dict:
    """Curves and limits for every thickness (see the module notes); returns what ``ballistic.json`` holds."""
    from icrit.tools.sweep import run_sweep

    thicknesses = [float(t) for t in thicknesses]
    speeds = sorted(float(v) for v in speeds)
    if not thicknesses or any(not (t > 0) for t in thicknesses):
        raise InputError("--thickness", thicknesses, "plate thicknesses > 0 m")
    if not speeds or any(not (v > 0) for v in speeds):
        raise InputError("--speeds", speeds, "impact speeds > 0 m/s")
    out = Path(out)
    solid = is_solid_case(case_name)
    velocities = [impact_velocity(v, solid) for v in speeds]
    sweep = run_sweep(case_name, {THICKNESS_KEY: thicknesses, VELOCITY_KEY: velocities}, out / "curves",
                      sets=sets, backend=backend, workers=workers, scheduler=scheduler, progress=progress,
                      plot_y="residual_velocity")
    if sweep.failed:
        name, why = next(iter(sweep.failed.items()))
        raise IcritError(f"{len(sweep.failed)} curve point(s) failed, e.g. {name}: {why} (see {out / 'curves'})")
    folders = {point.name: point.out for point in sweep.points}
    rows = [{"thickness": r[THICKNESS_KEY], "speed": -r[VELOCITY_KEY][-1], "perforated": r.get("perforated"),
             "residual_velocity": r.get("residual_velocity"), "folder": str(folders[r["point"]])}
            for r in sweep.rows]
    limits = []
    with ProcessPoolExecutor(max_workers=max(1, min(workers, len(thicknesses))),
                             mp_context=get_context("spawn")) as pool:
        futures = []
        for t in thicknesses:
            lo, hi = _bracket(rows, t, speeds)
            known = {r["speed"]: ({"perforated": r["perforated"], "residual_velocity": r["residual_velocity"]},
                                  r["folder"]) for r in rows if math.isclose(r["thickness"], t)
                     and r["perforated"] is not None}
            futures.append(pool.submit(ballistic_limit, case_name, t, lo, hi, tol, out / "limit" / f"H={t:.6g}",
                                       sets=tuple(sets), backend=backend, known=known))
        for future in futures:
            limits.append(future.result())
    limit_rows = [{k: v for k, v in lim.items() if k != "runs"} for lim in limits]
    bisection_runs = [r for lim in limits for r in lim["runs"]]
    result = {"case": case_name, "solid": solid, "tolerance": tol, "curves": rows, "limits": limit_rows,
              "bisection_runs": bisection_runs}
    out.mkdir(parents=True, exist_ok=True)
    (out / "ballistic.json").write_text(json.dumps(result, indent=2) + "\n")
    with open(out / "ballistic.csv", "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(["thickness_m", "impact_speed_m_s", "perforated", "residual_velocity_m_s", "source"])
        for r in rows:
            writer.writerow([r["thickness"], r["speed"], r["perforated"], r["residual_velocity"], "curve"])
        for r in bisection_runs:
            writer.writerow([r["thickness"], r["speed"], r["perforated"], r["residual_velocity"], "bisection"])
        for lim in limit_rows:
            writer.writerow([lim["thickness"], lim["limit"], "", "", f"ballistic limit ± {tol / 2:.3g}"])
    plot_study(out / "ballistic.png", result)
    result["patterns"] = render_patterns(out, limits, solid=solid)
    (out / "ballistic.json").write_text(json.dumps(result, indent=2) + "\n")
    return result


def render_patterns(out: Path, limits: list, solid: bool = False) -> list:
    """Fracture pattern (eroded cells, deformed plate) of the slowest perforating run of each
    thickness, ``pattern-H=<thickness>.png``; none without snapshots. A solid quarter model is
    mirrored across its planes x = 0 and y = 0 into the whole plate and drawn from the front
    (along the shot line), and its half y >= 0 from the side (the plane y = 0 a section through the
    axis), as the paper's Fig. 12: ``pattern-H=<thickness>-front.png`` and ``-side.png``; eroded cells
    coloured by when they were killed."""
    from icrit.tools.render import render, render_pattern_3d

    written = []
    for lim in limits:
        hi = lim["bracket"][1]
        folder = next(r["folder"] for r in lim["runs"] if r["speed"] == hi)
        target = out / f"pattern-H={lim['thickness']:.6g}.png"
        try:
            if solid:
                # From the front the whole plate (the quarter mirrored across both planes); from the
                # side the half y >= 0 (mirrored across x = 0 only), so that the plane y = 0 is a
                # section through the axis: the plug and the cone.
                front = render_pattern_3d(folder, out=target.with_name(f"{target.stem}-front.png"), views=("front",),
                                          mirror=("x", "y"))
                side = render_pattern_3d(folder, out=target.with_name(f"{target.stem}-side.png"), views=("side",),
                                         mirror=("x",))
                files = [p.name for info in (front, side) for p in info.paths.values()]
                eroded = front.n_eroded_cells
            else:
                info = render(folder, field="alive", out=target, size=(1000, 500))
                files, eroded = [info.path.name], info.n_eroded_cells
        except IcritError:                  # a case run without snapshots
            continue
        written.append({"thickness": lim["thickness"], "speed": hi, "files": files, "eroded_cells": eroded})
    return written


def compare(solid: dict, axisymmetric: dict) -> dict:
    """The solid model's ballistic limits and residual speeds against the axisymmetric model's,
    thickness by thickness and speed by speed (the runs both made)."""
    limits = []
    for lim in solid["limits"]:
        other = next((a for a in axisymmetric["limits"] if math.isclose(a["thickness"], lim["thickness"])), None)
        if other is not None:
            limits.append({"thickness": lim["thickness"], "limit_solid": lim["limit"],
                           "limit_axisymmetric": other["limit"],
                           "relative_difference": (lim["limit"] - other["limit"]) / other["limit"]})
    residuals = []
    for row in solid["curves"]:
        other = next((a for a in axisymmetric["curves"] if math.isclose(a["thickness"], row["thickness"])
                      and math.isclose(a["speed"], row["speed"])), None)
        if other is not None:
            residuals.append({"thickness": row["thickness"], "speed": row["speed"],
                              "residual_solid": row["residual_velocity"],
                              "residual_axisymmetric": other["residual_velocity"]})
    return {"limits": limits, "residuals": residuals}


def plot_comparison(path, solid: dict, axisymmetric: dict) -> Path:
    """Residual against impact speed, the solid model (solid lines) over the axisymmetric one (dashed)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4.5))
    for k, lim in enumerate(solid["limits"]):
        t = lim["thickness"]
        for result, style, label in ((solid, "o-", "solid"), (axisymmetric, "s--", "axisymmetric")):
            everything = result["curves"] + result["bisection_runs"]
            runs = sorted((r["speed"], r["residual_velocity"] or 0.0) for r in everything
                          if math.isclose(r["thickness"], t))
            ax.plot([v for v, _ in runs], [w for _, w in runs], style, color=f"C{k}", ms=4,
                    label=f"H = {t * 1e3:g} mm, {label}")
    ax.set_xlabel("impact speed (m/s)")
    ax.set_ylabel("residual speed (m/s)")
    ax.set_title("Solid quarter model (solid) against the axisymmetric model (dashed)")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return Path(path)


def plot_study(path, result: dict) -> Path:
    """Residual against impact speed per thickness, every run (curve and bisection), limits dashed."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4.5))
    everything = result["curves"] + result["bisection_runs"]
    for k, lim in enumerate(result["limits"]):
        t = lim["thickness"]
        mine = sorted((r["speed"], r["residual_velocity"] or 0.0) for r in everything
                      if math.isclose(r["thickness"], t))
        colour = f"C{k}"
        ax.plot([s for s, _ in mine], [v for _, v in mine], "o-", color=colour, label=f"H = {t * 1e3:g} mm")
        ax.axvline(lim["limit"], color=colour, ls="--", lw=0.8)
    top = max([r["speed"] for r in everything] + [1.0])
    ax.plot([0, top], [0, top], color="0.7", lw=0.8, label="no plate")
    ax.set_xlabel("impact speed (m/s)")
    ax.set_ylabel("residual speed (m/s)")
    ax.set_title("Residual vs impact speed (dashed: ballistic limits)")
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return Path(path)


def _floats(ctx, param, value):
    if value is None:
        return None
    try:
        return [float(v) for v in value.split(",") if v.strip()]
    except ValueError:
        raise click.BadParameter(f"comma-separated numbers expected, got {value!r}") from None


@click.command("ballistic")
@click.option("--case", "case_name", default=None, help=f"Case name or file [default: {AXISYMMETRIC_CASE}, with "
              f"--3d {SOLID_CASE}].")
@click.option("--3d", "three_d", is_flag=True, help=f"The solid quarter model ({SOLID_CASE}), and the axisymmetric "
              f"one ({AXISYMMETRIC_CASE}) at the same thicknesses and speeds in OUT/axisymmetric, compared.")
@click.option("--thickness", callback=_floats, default=",".join(f"{t:g}" for t in THICKNESSES), show_default=True,
              help="Plate thicknesses in m, comma-separated.")
@click.option("--speeds", callback=_floats, default=",".join(f"{v:g}" for v in SPEEDS), show_default=True,
              help="Impact speeds of the curves in m/s, comma-separated.")
@click.option("--tol", type=float, default=0.02, show_default=True,
              help="Relative width of the last bisection bracket.")
@click.option("--out", "out", type=click.Path(file_okay=False, path_type=Path), required=True)
@click.option("--set", "sets", multiple=True, help="Fixed override table.key=value for every run.")
@click.option("--backend", default="numpy", show_default=True)
@click.option("--workers", type=int, default=2, show_default=True)
@click.option("--scheduler", default=None, help="Dask scheduler address for the curves (default: local pool).")
def ballistic_command(case_name, three_d, thickness, speeds, tol, out, sets, backend, workers, scheduler):
    """Residual-velocity curves and ballistic limits for several plate thicknesses."""
    case_name = case_name or (SOLID_CASE if three_d else AXISYMMETRIC_CASE)
    options = {"tol": tol, "sets": sets, "backend": backend, "workers": workers, "scheduler": scheduler}
    try:
        if three_d and not is_solid_case(case_name):
            raise InputError("--case", case_name, "a solid case with --3d (body.analysis = \"solid\")")
        result = run_study(case_name, thickness, speeds, out, **options)
        if three_d:
            flat = run_study(AXISYMMETRIC_CASE, thickness, speeds, out / "axisymmetric", **options)
            comparison = compare(result, flat)
            (out / "comparison.json").write_text(json.dumps(comparison, indent=2) + "\n")
            plot_comparison(out / "comparison.png", result, flat)
    except IcritError as exc:
        raise click.ClickException(str(exc)) from None
    for lim in result["limits"]:
        click.echo(f"H = {lim['thickness'] * 1e3:g} mm: ballistic limit {lim['limit']:.4g} m/s "
                   f"(bracket {lim['bracket'][0]:.4g}..{lim['bracket'][1]:.4g})")
    if three_d:
        for row in comparison["limits"]:
            click.echo(f"H = {row['thickness'] * 1e3:g} mm: solid {row['limit_solid']:.4g} m/s, axisymmetric "
                       f"{row['limit_axisymmetric']:.4g} m/s ({100 * row['relative_difference']:+.1f} %)")
        click.echo(f"written {out / 'comparison.json'}, {out / 'comparison.png'}")
    click.echo(f"written {out / 'ballistic.json'}, {out / 'ballistic.csv'}, {out / 'ballistic.png'}")


#: Top-level commands picked up by :mod:`icrit.cli`.
COMMANDS = [ballistic_command]
