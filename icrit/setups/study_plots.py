"""The studies' own figures in ``icrit report`` (the :attr:`~icrit.setups.studies.Study.plots` hook).

Each function takes the runs of one study, ``(folder, results, figures)`` each, writes its PNGs into
``out`` and returns their ``(stem, title)``:

- :func:`strength_rate`: the dynamic strength against the stress rate, the closed form of the
  linear ramp over six decades around the runs' rates, with each run's point;
- :func:`pulse_threshold`: the threshold amplitude against the pulse duration, the closed form
  σc·max(1, τ/T), with each run's point, and the criterion's history (``criterion/largest``);
- :func:`spall_xt`: the x–t diagram of σxx along the strip from the run's snapshots (of the velocity
  when the run stored no stress, as on GetDP), the spall plane and time marked (the run's and the
  closed form's);
- :func:`crack_history`: the crack's extension, speed and K_I on one time axis.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from icrit.results.plotting import pyplot, save


def _material(results):
    return next(iter(results.materials.values()), None)


def _save(fig, out: Path, stem: str, title: str) -> list:
    save(fig, out / f"{stem}.png")
    return [(stem, title)]


def _finish(fig, ax, out: Path, stem: str, xlabel: str, ylabel: str, title: str) -> list:
    """Labels, grid, legend and title of a one-panel figure, then written as ``stem``."""
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7)
    ax.set_title(title, fontsize=9)
    return _save(fig, out, stem, title)


def strength_rate(runs, out: Path) -> list:
    from icrit.criterion.closed_forms import ramp_fracture_time

    points = [(Path(folder).name, figures.get("rate"), figures.get("dynamic_strength"), _material(results))
              for folder, results, figures in runs]
    points = [p for p in points if p[1] and p[3] is not None]
    if not points:
        return []
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(7.0, 4.2), dpi=110)
    drawn = set()
    for label, rate, strength, material in points:
        if material.name not in drawn:
            drawn.add(material.name)
            rates = np.logspace(math.log10(rate) - 3, math.log10(rate) + 3, 200)
            closed = [r * ramp_fracture_time(r, material.sigma_c, material.tau) for r in rates]
            ax.loglog(rates, np.asarray(closed) / 1e6, "k-", lw=1.0,
                      label=f"closed form, {material.name}: rate t*(rate)")
            ax.axhline(material.sigma_c / 1e6, color="k", ls=":", lw=0.8, label="sigma_c (static strength)")
        if strength is not None:
            ax.loglog([rate], [strength / 1e6], "o", ms=6, label=f"{label}: the run")
    return _finish(fig, ax, out, "strength_rate", "stress rate (Pa/s)", "dynamic strength (MPa)",
                   "Dynamic strength vs stress rate: the run against the closed form of the ramp")


def pulse_threshold(runs, out: Path) -> list:
    from icrit.criterion.closed_forms import pulse_threshold as closed_threshold

    points = []
    for folder, results, figures in runs:
        history = results.parameters.get("loads", {}).get("pull", {}).get("history", {})
        duration, material = history.get("plateau"), _material(results)
        if duration and material is not None and figures.get("threshold_amplitude") is not None:
            points.append((Path(folder).name, float(duration), figures["threshold_amplitude"], material))
    if not points:
        return []
    plt = pyplot()
    histories = [(Path(folder).name, results) for folder, results, _ in runs if "criterion/largest" in results.series]
    if histories:
        fig, (ax, history_ax) = plt.subplots(1, 2, figsize=(11.0, 4.2), dpi=110)
        for label, results in histories:
            values = results.series["criterion/largest"]
            history_ax.plot(results.time[:len(values)] * 1e6, values / 1e6, lw=1.2, label=label)
        sigma_c = points[0][3].sigma_c
        history_ax.axhline(sigma_c / 1e6, color="k", ls=":", lw=0.8, label="sigma_c")
        history_ax.set_xlabel("time (µs)")
        history_ax.set_ylabel("largest window (1/tau) int sigma dt (MPa)")
        history_ax.set_title("The criterion's history", fontsize=9)
        history_ax.grid(True, alpha=0.3)
        history_ax.legend(fontsize=7)
    else:
        fig, ax = plt.subplots(figsize=(7.0, 4.2), dpi=110)
    drawn = set()
    for label, duration, threshold, material in points:
        if material.name not in drawn:
            drawn.add(material.name)
            durations = np.logspace(math.log10(material.tau) - 2, math.log10(material.tau) + 2, 200)
            ax.loglog(durations * 1e6, [closed_threshold(T, material.sigma_c, material.tau) / 1e6 for T in durations],
                      "k-", lw=1.0, label=f"closed form, {material.name}: sigma_c max(1, tau/T)")
            ax.axvline(material.tau * 1e6, color="k", ls=":", lw=0.8, label="T = tau")
        ax.loglog([duration * 1e6], [threshold / 1e6], "o", ms=6, label=f"{label}: A sigma_c / peak")
    return _finish(fig, ax, out, "pulse_threshold", "pulse duration T (µs)", "threshold amplitude (MPa)",
                   "Threshold amplitude vs pulse duration: the run against the closed form")


def spall_xt(runs, out: Path) -> list:
    from icrit.results.files import ResultsReader

    made = []
    plt = pyplot()
    for number, (folder, results, figures) in enumerate(runs):
        with ResultsReader(folder) as reader:
            names = reader.field_names
            times = reader.snapshot_times
            if len(times) < 2 or not ({"stress", "velocity"} & set(names)):
                continue
            points, cells = results.mesh_points, results.mesh_cells
            if "stress" in names:
                # sigma_xx of the cells of the bottom row, by centroid (the strip is 1D along x).
                centroids = points[cells].mean(axis=1)
                row = np.flatnonzero(np.isclose(centroids[:, 1], centroids[:, 1].min()))
                row = row[np.argsort(centroids[row, 0])]
                x = centroids[row, 0]
                values = np.array([reader.field("stress", k)[row, 0] for k in range(len(times))]) / 1e6
                label = "stress sigma_xx (MPa)"
            else:
                bottom = np.flatnonzero(np.isclose(points[:, 1], points[:, 1].min()))
                # One node per position along the bottom edge (split nodes share positions).
                x, first = np.unique(np.round(points[bottom, 0], 12), return_index=True)
                values = np.array([reader.field("velocity", k)[bottom[first], 0] for k in range(len(times))])
                label = "velocity v_x (m/s)"
        fig, ax = plt.subplots(figsize=(7.0, 4.6), dpi=110)
        mesh = ax.pcolormesh(x * 1e3, times * 1e6, values, shading="nearest", cmap="RdBu_r",
                             vmin=-np.abs(values).max(), vmax=np.abs(values).max())
        fig.colorbar(mesh, ax=ax, label=label)
        x_free = float(points[:, 0].max())
        for key_plane, key_time, style, label in (("spall_plane", "spall_time", "k*", "first release (run)"),
                                                   ("closed_form_spall_plane", "closed_form_spall_time", "wx",
                                                    "closed form")):
            plane, when = figures.get(key_plane), figures.get(key_time)
            if plane is not None and when is not None:
                ax.plot([(x_free - plane) * 1e3], [when * 1e6], style, ms=10, mec="k", label=label)
        if figures.get("interface_open_time") is not None:
            ax.axhline(figures["interface_open_time"] * 1e6, color="k", ls="--", lw=0.8, label="interface opens")
        ax.set_xlabel("x (mm)")
        ax.set_ylabel("time (µs)")
        ax.legend(fontsize=7, loc="upper left")
        title = f"x–t diagram of the {label.split(' ')[0]} with the spall: {Path(folder).name} ({len(times)} snapshots)"
        ax.set_title(title, fontsize=9)
        made += _save(fig, out, f"spall_xt-{number}", title)
    return made


def crack_history(runs, out: Path) -> list:
    from icrit.results.crack_history import crack_settings, run_law_speed, run_ledger, run_window_mean
    from icrit.rules.crack_line import advance_speeds

    series = []
    for folder, results, _ in runs:
        t_adv, x_adv = run_ledger(results)
        tip = results.series.get("crack/tip_x")
        if tip is None or not len(tip):
            continue
        window = int(crack_settings(results.parameters).get("speed_window", 3))
        series.append((Path(folder).name, results, tip, t_adv, x_adv, window))
    if not series:
        return []
    plt = pyplot()
    fig, (length_ax, speed_ax, sif_ax) = plt.subplots(3, 1, figsize=(7.0, 7.5), dpi=110, sharex=True)
    for label, results, tip, t_adv, x_adv, window in series:
        t = results.time[:len(tip)] * 1e6
        length_ax.plot(t, (tip - tip[0]) * 1e3, lw=1.2, label=label)
        k = results.series.get("crack/sif")
        k_mean = run_window_mean(results) if k is not None else None
        if len(t_adv) > 1:
            dots, = speed_ax.plot(t_adv * 1e6, advance_speeds(t_adv, x_adv, window), ".", ms=3, label=label)
            law = run_law_speed(results, k_mean) if k_mean is not None else None
            if law is not None:
                # What the steady law of the run's criterion gives at the window mean of the moment.
                speed_ax.plot(t[:len(law)], law, lw=0.9, color=dots.get_color(), alpha=0.8,
                              label=f"{label}: steady law at K_w")
        if k is not None:
            material = _material(results)
            line, = sif_ax.plot(t[:len(k)], k / 1e6, lw=0.4, alpha=0.5)
            if material is not None and k_mean is not None:
                # Causal: the mean over the last tau that the criterion at the tip weighs.
                sif_ax.plot(t[:len(k)], k_mean / 1e6, lw=1.4, color=line.get_color(),
                            label=f"{label}: window mean K_w")
                sif_ax.axhline(material.K_IC / 1e6, color="k", ls=":", lw=0.8, label="K_IC")
    length_ax.set_ylabel("extension (mm)")
    speed_ax.set_ylabel("speed (m/s)")
    sif_ax.set_ylabel("K_I (MPa √m)")
    sif_ax.set_xlabel("time (µs)")
    for ax in (length_ax, speed_ax, sif_ax):
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7)
    title = "The crack on one time axis: extension, speed (with the steady law at K_w), K_I and K_w"
    length_ax.set_title(title, fontsize=9)
    return _save(fig, out, "crack_history", title)
