"""Comparison reports of finished runs: ``report.html`` with PNG plots, and ``summary.json``.

``icrit report DIR [DIR ...] [--out OUT]`` reads each run folder's ``results.h5``
and writes, into OUT (default: the run folder itself when there is one, else
``./report``):

``summary.json``
    One entry per run: case, backend, status, wall time, and the figures of
    :func:`run_figures` — for a growing crack the initiation time, the mean speed of
    each run of propagation (m/s and as a fraction of c_R), the arrest and
    reinitiation times and the peak K_I; every figure the case itself stored in its
    summary (fracture times, closed forms, relative errors, ...); and, where a
    closed-form K_I(t) probe exists (``probes/sif_*``), the error of K_I(t) against it.
``report.html``
    The runs side by side: a table of the figures (one column per run) and plots
    (``*.png``, matplotlib) with every run overlaid — crack extension, crack speed and
    K_I against time, crack speed against extension and K_I against speed, the load.

Examples
--------
::

    icrit run ravi-chandar-knauss --out runs/rck
    icrit report runs/rck                              # runs/rck/report.html
    icrit report runs/rck-d1 runs/rck-d2 --out cmp     # two meshes side by side
    icrit report runs/spall runs/spall-getdp --out cmp # two backends side by side
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import click
import numpy as np

from icrit.errors import IcritError, InputError

#: Plots of a report: file stem → title.
PLOTS = {
    "extension": "Crack extension vs time",
    "speed": "Crack speed vs time",
    "sif": "K_I vs time: every record (thin), the causal window mean K_w the criterion weighs (thick)",
    "speed_extension": "Crack speed vs crack extension",
    "sif_speed": "K_I window mean at each advance vs crack speed, with the steady law of criterion (1)",
    "load": "Load vs time",
}

#: Figures listed first in the table, in this order (others follow alphabetically).
LEADING = ("case", "backend", "status", "wall_time_s", "n_cells", "h", "dt", "initiation_time", "arrest_times",
           "reinitiation_times", "run_mean_speeds", "run_mean_speeds_over_c_R", "max_advance_speed_over_c_R",
           "peak_sif", "peak_sif_mean", "crack_extension")


def _clean(value):
    """JSON-safe values: NaN and inf become None, numpy scalars plain numbers."""
    if isinstance(value, dict):
        return {k: _clean(v) for k, v in value.items()}
    if isinstance(value, (list, tuple, np.ndarray)):
        return [_clean(v) for v in value]
    if isinstance(value, (np.floating, float)):
        return float(value) if math.isfinite(value) else None
    if isinstance(value, np.integer):
        return int(value)
    return value


def load_run(folder):
    """Read a run folder: its :class:`~icrit.results.files.RunResults` (fields skipped) and stored summary.

    Raises
    ------
    icrit.errors.ResultsFileError
        When the folder holds no results file, or one that is not in the layout (the
        message names the file and the problem; see :class:`icrit.results.files.ResultsReader`).
    """
    from icrit.results.files import read_results

    results = read_results(Path(folder), fields=False)
    return results, results.summary


def _material(results):
    return next(iter(results.materials.values())) if results.materials else None


def closed_form_sif_error(results) -> dict:
    """Error of K_I(t) against each closed-form probe ``probes/sif_<name>`` of a run.

    Over the records where the closed form exceeds 20 % of its peak (the start of a √t
    history is resolved by a few cells only): ``max`` = max |K − K_cf| / max |K_cf| and
    ``mean`` = mean |K − K_cf| / |K_cf|.
    """
    out: dict[str, dict[str, float]] = {}
    k = results.series.get("crack/sif")
    if k is None:
        return out
    for name, reference in results.series.items():
        if not name.startswith("probes/sif_"):
            continue
        ref = np.asarray(reference, dtype=float)
        peak = float(np.nanmax(np.abs(ref))) if ref.size else 0.0
        if peak <= 0:
            continue
        use = np.abs(ref) > 0.2 * peak
        out[name.split("/", 1)[1]] = {
            "max": float(np.nanmax(np.abs(k[use] - ref[use])) / peak),
            "mean": float(np.nanmean(np.abs(k[use] - ref[use]) / np.abs(ref[use])))}
    return out


def run_figures(folder) -> dict:
    """The figures of one run folder (see the module notes)."""
    from icrit.results.crack_history import crack_settings, growth_figures, run_ledger

    results, stored = load_run(folder)
    parameters = results.parameters
    figures = {"folder": str(folder), "case": results.case, "backend": results.backend, "status": results.status,
               "wall_time_s": results.attrs.get("wall_time_s"), "dt": results.attrs.get("dt")}
    for key in ("n_cells", "h", "d", "c_R", "critical_load", "crack_extension", "static_sif_at_critical_load",
                "static_sif_lengths"):
        if key in stored:
            figures[key] = stored[key]
    for key, value in stored.items():
        # Every figure of the case's summary (numbers, flags, short lists), so that runs of
        # one case on several backends or meshes line up key by key.
        if key in figures or key == "status":
            continue
        if isinstance(value, (bool, int, float, str)) or (
                isinstance(value, list) and len(value) <= 20
                and all(isinstance(v, (bool, int, float)) or v is None for v in value)):
            figures[key] = value
    errors = closed_form_sif_error(results)
    if errors:
        figures["sif_error_vs_closed_form"] = errors
    t_adv, x_adv = run_ledger(results)
    material = _material(results)
    if len(t_adv) and material is not None:
        analysis = results.attrs.get("analysis", "plane_strain")
        criterion = crack_settings(parameters)
        gap = criterion.get("arrest_gap", 3 * material.tau)
        window = criterion.get("speed_window", 3)
        form = criterion["form"]
        k = results.series.get("crack/sif", np.zeros(0))
        tip = results.series.get("crack/tip_x")
        figures.update(growth_figures(t_adv, x_adv, results.time[:len(k)], k, material, analysis, gap, window,
                                      form, history=criterion.get("history", "point"),
                                      release_length=criterion.get("release_length"),
                                      x_start=float(tip[0]) if tip is not None and len(tip) else None,
                                      prefill=bool(criterion.get("prefill")), dt=results.attrs.get("dt")))
    elif "crack/sif" in results.series:
        k = results.series["crack/sif"]
        figures["peak_sif"] = float(np.nanmax(k)) if len(k) else None
    return _clean(figures)


def _label(folder: Path, figures: dict) -> str:
    return f"{folder.name} ({figures.get('case', '?')}, {figures.get('backend', '?')})"


def _plot_runs(runs, out: Path) -> list:
    """Write the PNG plots; returns the stems written."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from icrit.criterion.crack_speed import steady_sif
    from icrit.results.crack_history import crack_settings, run_ledger, run_window_mean
    from icrit.rules.crack_line import advance_speeds

    made = []

    def figure(stem):
        fig, ax = plt.subplots(figsize=(7.0, 4.2), dpi=110)
        ax.set_title(PLOTS[stem], fontsize=10)
        ax.grid(True, alpha=0.3)
        return fig, ax

    def save(fig, ax, stem, legend=True):
        if legend and ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=7)
        fig.tight_layout()
        fig.savefig(out / f"{stem}.png")
        plt.close(fig)
        made.append(stem)

    series = []
    for folder, results, figures in runs:
        label = _label(folder, figures)
        t_adv, x_adv = run_ledger(results)
        material = _material(results)
        x0 = x_adv[0] - (x_adv[1] - x_adv[0] if len(x_adv) > 1 else 0.0) if len(x_adv) else 0.0
        if "crack/tip_x" in results.series and len(results.series["crack/tip_x"]):
            x0 = float(results.series["crack/tip_x"][0])
        window = crack_settings(results.parameters).get("speed_window", 3)
        speeds = advance_speeds(t_adv, x_adv, window) if len(t_adv) else np.zeros(0)
        k = results.series.get("crack/sif")
        k_mean = run_window_mean(results)
        series.append(dict(label=label, results=results, t_adv=t_adv, x_adv=x_adv, x0=x0, speeds=speeds,
                           k=k, k_mean=k_mean, material=material, figures=figures, window=window))

    if any(len(s["t_adv"]) for s in series):
        fig, ax = figure("extension")
        for s in series:
            if len(s["t_adv"]):
                t = np.concatenate([[0.0], s["t_adv"], [s["results"].time[-1]]])
                a = np.concatenate([[0.0], s["x_adv"] - s["x0"], [s["x_adv"][-1] - s["x0"]]])
                ax.step(t * 1e6, a * 1e3, where="post", label=s["label"])
        ax.set_xlabel("time (µs)")
        ax.set_ylabel("crack extension (mm)")
        save(fig, ax, "extension")

        fig, ax = figure("speed")
        c_R = None
        for s in series:
            if len(s["t_adv"]):
                ax.plot(s["t_adv"] * 1e6, s["speeds"], ".", ms=3, label=s["label"])
                c_R = s["figures"].get("c_R") or c_R
        if c_R:
            ax.axhline(c_R, color="k", ls="--", lw=0.8, label=f"c_R = {c_R:.0f} m/s")
        ax.set_xlabel("time (µs)")
        ax.set_ylabel("crack speed (m/s)")
        save(fig, ax, "speed")

        fig, ax = figure("speed_extension")
        for s in series:
            if len(s["t_adv"]):
                ax.plot((s["x_adv"] - s["x0"]) * 1e3, s["speeds"], ".-", ms=3, lw=0.6, label=s["label"])
        ax.set_xlabel("crack extension (mm)")
        ax.set_ylabel("crack speed (m/s)")
        save(fig, ax, "speed_extension")

        fig, ax = figure("sif_speed")
        drawn = set()
        for s in series:
            if len(s["t_adv"]) and s["k_mean"] is not None:
                # K̄_w at each advance (the mean the criterion met there) against the speed estimate.
                t_rec = s["results"].time[:len(s["k_mean"])]
                ax.plot(s["speeds"], np.interp(s["t_adv"], t_rec, s["k_mean"]) / 1e6, ".", ms=3, label=s["label"])
                m = s["material"]
                if m is not None and m.name not in drawn:
                    drawn.add(m.name)
                    top = np.nanmax(s["speeds"]) if np.isfinite(s["speeds"]).any() else m.d / m.tau
                    v = np.linspace(m.d / m.tau, max(top, 2 * m.d / m.tau), 200)
                    ax.plot(v, [steady_sif(x, m) / 1e6 for x in v], "k:", lw=0.8,
                            label=f"steady law of (1), {m.name}: v = (d/tau)(K/K_IC)^2")
        ax.set_xlabel("crack speed (m/s)")
        ax.set_ylabel("K_I window mean (MPa √m)")
        save(fig, ax, "sif_speed")

    if any(s["k"] is not None for s in series):
        fig, ax = figure("sif")
        for s in series:
            if s["k"] is None:
                continue
            t = s["results"].time[:len(s["k"])] * 1e6
            line, = ax.plot(t, s["k"] / 1e6, lw=0.7, alpha=0.6, label=f"{s['label']}: K_I")
            if s["k_mean"] is not None:
                ax.plot(t, s["k_mean"] / 1e6, lw=1.5, color=line.get_color(),
                        label=f"{s['label']}: window mean K_w")
            for name, values in s["results"].series.items():
                if name.startswith("probes/sif_"):
                    ax.plot(t, values[:len(t)] / 1e6, "k--", lw=0.8, label=f"{name[7:]} (closed form)")
        for name, m in {s["material"].name: s["material"] for s in series if s["material"] is not None}.items():
            ax.axhline(m.K_IC / 1e6, color="k", ls=":", lw=0.8, label=f"K_IC ({name})")
        ax.set_xlabel("time (µs)")
        ax.set_ylabel("K_I (MPa √m)")
        save(fig, ax, "sif")

    loads = [(s, name) for s in series for name in s["results"].series
             if name in ("probes/pressure", "probes/load")]
    if loads:
        fig, ax = figure("load")
        for s, name in loads:
            ax.plot(s["results"].time * 1e6, s["results"].series[name], label=f"{s['label']}: {name[7:]}")
        ax.set_xlabel("time (µs)")
        ax.set_ylabel("pressure (Pa) / load (N/m)")
        save(fig, ax, "load")
    return made


_HTML = """<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>icrit report</title>
<style>
body { font-family: sans-serif; margin: 2em; max-width: 1200px; }
table { border-collapse: collapse; font-size: 0.85em; }
td, th { border: 1px solid #bbb; padding: 0.25em 0.6em; text-align: left; vertical-align: top; }
th { background: #eee; }
td.unit { color: #555; }
figure { display: inline-block; width: 48%; margin: 0.5%; vertical-align: top; }
figure img { width: 100%; border: 1px solid #ddd; }
figcaption { font-size: 0.8em; color: #333; }
</style></head><body>
<h1>icrit report</h1>
<p>{{ runs|length }} run(s). SI units throughout (the unit column; 1: a ratio or a count). Energies and
forces are per the body's thickness in plane runs and per radian in axisymmetric ones. This page holds its
pictures: it can be moved or sent alone.</p>
<table>
<tr><th>figure</th><th>unit</th>{% for run in runs %}<th>{{ run.label }}</th>{% endfor %}</tr>
{% for key in keys %}<tr><td>{{ key }}</td><td class="unit">{{ units[key] }}</td>
{%- for run in runs %}<td>{{ run.cells[key] }}</td>{% endfor %}</tr>
{% endfor %}</table>
<h2>Plots</h2>
{% for stem, title, data in plots %}<figure>
<img src="data:image/png;base64,{{ data }}" alt="{{ title }}" title="{{ title }}">
<figcaption>{{ title }}</figcaption></figure>
{% endfor %}
{% if pictures or pictures_note %}<h2>Pictures</h2>
{% if pictures_note %}<p>{{ pictures_note }}</p>{% endif %}
{% for file, title, data in pictures %}<figure>
<img src="data:image/png;base64,{{ data }}" alt="{{ title }}" title="{{ title }}">
<figcaption>{{ title }}</figcaption></figure>
{% endfor %}{% endif %}
<script>
// For a headless check of the page: how many pictures loaded (a broken one has no natural width).
window.addEventListener("load", function () {
  var images = Array.from(document.images);
  document.body.dataset.images = images.length;
  document.body.dataset.imagesLoaded = images.filter(function (i) { return i.complete && i.naturalWidth > 0; }).length;
});
</script>
</body></html>
"""


#: Snapshot fields a report draws when a run stored them, in this order; a run with none of
#: them gets one picture of its displacement.
PICTURE_FIELDS = ("criterion", "damage", "alive")


def _pictures(runs, out: Path) -> tuple:
    """Render the last snapshot of each run that has snapshots (:mod:`icrit.tools.render`).

    Returns the ``(file name, title)`` list and a note for the page (why pictures are missing).
    """
    with_fields = [(folder, results) for folder, results, _ in runs if len(results.field_time)]
    if not with_fields:
        return [], ""
    from icrit.results.files import ResultsReader
    from icrit.tools.render import render

    pictures = []
    for number, (folder, results) in enumerate(with_fields):
        with ResultsReader(folder) as reader:
            names = set(reader.field_names)
        fields = [f for f in PICTURE_FIELDS if f in names] or (["displacement"] if "displacement" in names else [])
        for field in fields:
            file = f"picture-{number}-{field}.png"
            info = render(folder, field=field, out=out / file, size=(900, 600))
            title = (f"{_label(Path(folder), {'case': results.case, 'backend': results.backend})}: {field} at "
                     f"t = {info.time:.4g} s ({info.n_released_nodes} released nodes, "
                     f"{info.n_eroded_cells} eroded cells)")
            pictures.append((file, title))
    return pictures, ""


#: Significant digits of the numbers in the report's table.
DIGITS = 4
#: Items of a list shown in full; a longer one shows its first and last few.
LIST_ITEMS = 8


def _cell(value) -> str:
    """One value of the table: numbers to :data:`DIGITS` digits, infinities as such, long lists cut.

    Examples
    --------
    >>> _cell(0.0021294341922943405), _cell(-math.inf), _cell(list(range(12)))
    ('0.002129', '−∞', '0, 1, 2, 3, … 10, 11 (12 values)')
    """
    if value is None:
        return ""
    if isinstance(value, float):
        if math.isinf(value):
            return "∞" if value > 0 else "−∞"
        return f"{value:.{DIGITS}g}"
    if isinstance(value, list):
        if len(value) > LIST_ITEMS:
            return (", ".join(_cell(v) for v in value[:4]) + ", … " + ", ".join(_cell(v) for v in value[-2:])
                    + f" ({len(value)} values)")
        return ", ".join(_cell(v) for v in value)
    if isinstance(value, dict):
        return "; ".join(f"{k}: {_cell(v)}" for k, v in value.items())
    return str(value)


def write_report(folders, out=None) -> Path:
    """Write ``summary.json``, ``report.html`` and the plots of the runs in ``folders`` into ``out``.

    Parameters
    ----------
    folders : sequence of path
        Run folders (each with a ``results.h5``).
    out : path, optional
        Where to write (created); default: the run folder for one run, ``./report`` for several.

    Returns
    -------
    pathlib.Path
        The report folder.
    """
    import jinja2

    folders = [Path(f) for f in folders]
    if not folders:
        raise InputError("DIR", "none", "at least one run folder")
    out = Path(out) if out is not None else (folders[0] if len(folders) == 1 else Path("report"))
    out.mkdir(parents=True, exist_ok=True)
    runs = []
    for folder in folders:
        results, _ = load_run(folder)
        runs.append((folder, results, run_figures(folder)))
    from icrit.results.units import units_of
    from icrit.tools import report_plots

    units: dict[str, str] = {}
    entries = []
    for _, results, figures in runs:
        own = units_of(figures, results.attrs.get("analysis", "plane_strain"))
        entries.append({**figures, "units": own})
        for key, unit in own.items():
            units.setdefault(key, unit)
    summary = {"runs": entries}
    (out / "summary.json").write_text(json.dumps(summary, indent=2, sort_keys=True) + "\n")
    made = [(stem, PLOTS[stem]) for stem in _plot_runs(runs, out)]
    made += _study_plots(runs, out)
    for draw in (report_plots.energy_plots, report_plots.event_plots, report_plots.probe_plots,
                 report_plots.series_plots):
        made += draw(runs, out)
    pictures, pictures_note = _pictures(runs, out)
    keys = [k for k in LEADING if any(k in f for _, _, f in runs)]
    keys += sorted({k for _, _, f in runs for k in f} - set(keys) - {"folder"})
    html = jinja2.Environment(autoescape=True, undefined=jinja2.StrictUndefined).from_string(_HTML).render(
        runs=[{"label": _label(folder, f), "cells": {k: _cell(f.get(k)) for k in keys}} for folder, _, f in runs],
        keys=keys, units={k: units.get(k, "") for k in keys},
        plots=[(stem, title, _embedded(out / f"{stem}.png")) for stem, title in made],
        pictures=[(file, title, _embedded(out / file)) for file, title in pictures], pictures_note=pictures_note)
    (out / "report.html").write_text(html)
    return out


def _study_plots(runs, out: Path) -> list:
    """The figures of each study the runs belong to (:attr:`icrit.setups.studies.Study.plots`), with
    that study's runs."""
    from icrit.errors import UnknownNameError
    from icrit.setups.studies import get_study

    by_study: dict[str, list] = {}
    for run in runs:
        name = run[1].parameters.get("case", {}).get("study", "")
        if name:
            by_study.setdefault(name, []).append(run)
    made = []
    for name, own in by_study.items():
        try:
            study = get_study(name)
        except UnknownNameError:                 # a run of a study this icrit does not have
            continue
        made += study.plots(own, out)
    return made


def _embedded(png: Path) -> str:
    """A PNG as base64 text, for an ``<img src="data:...">`` of a page that holds its pictures."""
    import base64

    return base64.b64encode(png.read_bytes()).decode("ascii")


@click.command("report")
@click.argument("folders", nargs=-1, required=True,
                type=click.Path(exists=True, file_okay=False, path_type=Path))
@click.option("--out", "out", type=click.Path(file_okay=False, path_type=Path), default=None,
              help="Report folder (default: the run folder for one run, ./report for several).")
def report_command(folders, out):
    """Write report.html (PNG plots) and summary.json for one or more run FOLDERS, side by side.

    Unfinished runs (interrupted, failed, killed) are reported as far as they went, with a note.
    """
    try:
        written = write_report(folders, out)
    except IcritError as exc:
        raise click.ClickException(str(exc)) from None
    click.echo(f"written {written / 'report.html'} and {written / 'summary.json'}")
    # The statuses as the report itself states them, so that no results file is read again.
    for run in json.loads((written / "summary.json").read_text())["runs"]:
        if run.get("status") != "complete":
            click.echo(f"note: {run['folder']} is an incomplete run (status {run.get('status') or '?'}): "
                       "its figures cover the partial results")


#: Top-level commands picked up by :mod:`icrit.cli`.
COMMANDS = [report_command]
