"""The plots every run's report has, whatever its case: energies, the event ledger, probes, rule series.

Each function draws one kind of plot for the runs of a report and returns the ``(stem, title)``
of the PNGs it wrote into the report folder (none when no run has the data):

- :func:`energy_plots`: per run, the kinetic, strain, external, released and dissipated energies
  against time, and the relative balance error on a second axis (J for the body's thickness;
  J per radian for an axisymmetric run);
- :func:`event_plots`: the ledger against time, the count of each kind of event (releases,
  kills, tip advances, ...) and where each happened (x and y of every event);
- :func:`probe_plots`: every ``probes/NAME`` series of the runs (the case's own read-outs: an
  impactor's velocity, a flyer's momentum, a contact force), one panel per name;
- :func:`series_plots`: the series the fracture rules record besides the crack's (``crater/*``,
  ``interface/*``), one panel per name; where a summary holds the paper's value of a series (e.g.
  ``paper_damaged_diameter`` for ``crater/damaged_diameter``: the paper's 10 m), it is marked.

Times are shown in µs, other quantities in SI units with the unit on the axis.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from icrit.results.plotting import pyplot, save
from icrit.results.units import energy_unit, units_of

#: The energy terms drawn, with their colours.
ENERGY_TERMS = (("kinetic", "tab:blue"), ("strain", "tab:orange"), ("external", "tab:green"),
                ("released", "tab:red"), ("dissipated", "tab:purple"))

#: Series a report draws elsewhere (the crack's own plots).
CRACK_SERIES = ("crack/",)


def _axis_label(name: str, unit: str) -> str:
    return f"{name} ({unit})" if unit and unit not in ("1", "bool") else name


def energy_plots(runs, out: Path) -> list:
    """Energies and the balance error against time, one plot per run."""
    from icrit.discrete.energy import energy_balance_error

    plt = pyplot()
    made = []
    for number, (folder, results, _) in enumerate(runs):
        energy = results.energy
        if not len(results.time) or not energy:
            continue
        unit = energy_unit(results.attrs.get("analysis", "plane_strain"))
        fig, ax = plt.subplots(figsize=(7.0, 4.2), dpi=110)
        t = results.time * 1e6
        for term, colour in ENERGY_TERMS:
            if term in energy and np.any(np.isfinite(energy[term])):
                ax.plot(t, energy[term], color=colour, lw=1.2, label=term)
        ax.set_xlabel("time (µs)")
        ax.set_ylabel(f"energy ({unit})")
        ax.grid(True, alpha=0.3)
        error = energy_balance_error(energy)
        if np.any(np.isfinite(error)):
            twin = ax.twinx()
            twin.plot(t, error, "k:", lw=1.0, label="balance error")
            twin.set_ylabel("relative balance error")
            if np.any(error > 0):
                twin.set_yscale("log")
            lines = ax.get_legend_handles_labels()
            extra = twin.get_legend_handles_labels()
            ax.legend(lines[0] + extra[0], lines[1] + extra[1], fontsize=7, loc="upper left")
        else:
            ax.legend(fontsize=7)
        title = f"Energies vs time: {Path(folder).name}"
        ax.set_title(title, fontsize=10)
        stem = f"energy-{number}"
        save(fig, out / f"{stem}.png")
        made.append((stem, title))
    return made


def event_plots(runs, out: Path) -> list:
    """The event ledger: count by kind against time (every run), and the events' positions."""
    plt = pyplot()
    with_events = [(folder, results) for folder, results, _ in runs
                   if len(results.events.get("time", ())) > 0]
    if not with_events:
        return []
    fig, (count_ax, x_ax) = plt.subplots(1, 2, figsize=(11.0, 4.2), dpi=110)
    for folder, results in with_events:
        events = results.events
        times, kinds = np.asarray(events["time"]), np.asarray(events["kind"]).astype(str)
        for kind in sorted(set(kinds)):
            own = np.sort(times[kinds == kind])
            label = f"{Path(folder).name}: {kind}" if len(with_events) > 1 else kind
            count_ax.step(np.r_[0.0, own] * 1e6, np.arange(len(own) + 1), where="post", label=f"{label} ({len(own)})")
            x = np.asarray(events["x"])[kinds == kind]
            x_ax.plot(times[kinds == kind] * 1e6, x * 1e3, ".", ms=3, label=label)
    count_ax.set_xlabel("time (µs)")
    count_ax.set_ylabel("events so far")
    count_ax.set_title("Events vs time, by kind", fontsize=10)
    x_ax.set_xlabel("time (µs)")
    x_ax.set_ylabel("x of the event (mm)")
    x_ax.set_title("Where: x of each event vs time", fontsize=10)
    for ax in (count_ax, x_ax):
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7)
    save(fig, out / "events.png")
    return [("events", "The event ledger: count by kind and position vs time")]


def _panels(names: list, runs, out: Path, stem: str, title: str, paper: dict | None = None) -> list:
    """One panel per series name, every run that has it overlaid."""
    if not names:
        return []
    plt = pyplot()
    columns = min(3, len(names))
    rows = math.ceil(len(names) / columns)
    fig, axes = plt.subplots(rows, columns, figsize=(4.2 * columns, 3.2 * rows), dpi=110, squeeze=False)
    for ax, name in zip(axes.ravel(), names, strict=False):
        short = name.split("/", 1)[-1]
        for folder, results, figures in runs:
            values = results.series.get(name)
            if values is None or np.ndim(values) != 1:
                continue
            ax.plot(results.time[:len(values)] * 1e6, values, lw=1.0, label=Path(folder).name)
            mark = (paper or {}).get(short)
            value = figures.get(mark) if mark is not None else None
            for level in (value if isinstance(value, list) else [value] if value is not None else []):
                ax.axhline(level, color="k", ls="--", lw=0.8, label=f"paper: {level:g}")
        ax.set_title(name, fontsize=9)
        ax.set_xlabel("time (µs)", fontsize=8)
        analysis = runs[0][1].attrs.get("analysis", "plane_strain")
        ax.set_ylabel(_axis_label(short, units_of({short: None}, analysis)[short]), fontsize=8)
        # Plain numbers on the axis (a conserved momentum would read "1e-13 + 0.4013"): a flat series
        # is shown flat, within 1 % of its value.
        ax.ticklabel_format(axis="y", useOffset=False)
        low, high = ax.get_ylim()
        middle = 0.5 * (low + high)
        if high - low < 1e-6 * max(abs(middle), 1e-300):
            ax.set_ylim(middle - 0.01 * abs(middle), middle + 0.01 * abs(middle))
        ax.tick_params(labelsize=7)
        ax.grid(True, alpha=0.3)
        if len(runs) > 1 or ax.get_legend_handles_labels()[1][1:]:
            ax.legend(fontsize=6)
    for ax in axes.ravel()[len(names):]:
        ax.set_visible(False)
    fig.suptitle(title, fontsize=10)
    save(fig, out / f"{stem}.png")
    return [(stem, title)]


def probe_plots(runs, out: Path) -> list:
    """Every ``probes/NAME`` series but the K_I closed forms and the load (drawn with K_I and the load)."""
    names = sorted({name for _, results, _ in runs for name in results.series
                    if name.startswith("probes/") and not name.startswith("probes/sif_")
                    and name not in ("probes/pressure", "probes/load")})
    return _panels(names, runs, out, "probes", "The case's read-outs (probes) vs time")


#: A series and the summary figure that holds the paper's value of it.
PAPER_MARKS = {"damaged_diameter": "paper_damaged_diameter", "damaged_depth": "paper_damaged_depth",
               "fragmented_diameter": "paper_fragmented_diameter", "fragmented_depth": "paper_fragmented_depth",
               # A solid crater's length and width against the paper's diameter.
               "damaged_length": "paper_damaged_diameter", "damaged_width": "paper_damaged_diameter",
               "fragmented_length": "paper_fragmented_diameter", "fragmented_width": "paper_fragmented_diameter"}


def series_plots(runs, out: Path) -> list:
    """The fracture rules' own series (not the crack's, not probes), one panel per name."""
    names = sorted({name for _, results, _ in runs for name in results.series
                    if "/" in name and not name.startswith("probes/") and not name.startswith(CRACK_SERIES)})
    return _panels(names, runs, out, "series", "What the fracture rules record vs time", PAPER_MARKS)
