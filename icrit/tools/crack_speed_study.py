r"""The steady crack speed against the load level: ``icrit study crack-speed``.

``icrit study crack-speed [CASE] --amplitudes 0.5,1,2 [--variant point --variant reset ...] --out DIR``
runs a crack-growth case (``ravi-chandar-knauss`` by default, or any case with a growing
crack-line fracture entry, e.g. ``pmma-crack-speed``) at several load levels and for one or
more variants of the criterion at the tip, and compares the steady speed of each run of
propagation with the steady speed law of :mod:`icrit.criterion.crack_speed` at that run's
causal window mean K̄_w of K_I.

The load level
    Each amplitude A is a factor on every load of the case: ``loads.NAME.history.scale = A``
    for every ``NAME`` (pmma-crack-speed's preload and rise scale together). Every load must
    therefore have a time history (an ``initial_velocity`` has none and is refused).

The variants
    ``point`` (the default): criterion (1) as written, each point of the line keeps its own
    window from t = 0, v = (d/τ)(K̄/K_IC)². ``reset``: a point's window starts when it becomes
    the tip, v = (d/τ)(K̄/K_IC). ``tip``: one window that travels with the tip, one release per
    substep, v = L/Δt. ``release=K``: the point history with a release length L = K·d (a whole
    number of line cells: the case refuses any other, before anything runs). All but ``point``
    are variants, not criterion (1) as written; each sets ``fracture.NAME.history`` and
    ``fracture.NAME.release_length`` of every growing crack-line entry, so a ``--set`` of those
    keys, or of a load's ``history.scale``, is refused.

How it runs
    One sweep (:func:`icrit.tools.sweep.run_sweep`) per variant over the amplitudes, into
    ``DIR/<variant>/``, on a local process pool (``--workers``) or a Dask cluster
    (``--scheduler``); every point of every variant is resolved and checked before the first
    runs. A sweep is resumable, so the study is: running the same command again reuses every
    complete point of the same case and runs only what is missing or changed. A sweep's grid
    is a Cartesian product, so for a case with several loads (their scales must move together)
    each amplitude of a variant is a sweep of its own into the same folder, one after the
    other, and ``DIR/<variant>/sweep.*`` is then written once more over all of them.

What it writes
    ``DIR/crack_speed.csv`` and ``DIR/crack_speed.json``: one row per (variant, amplitude, run
    of propagation with a steady stretch) with the columns of :data:`COLUMNS` (units in
    :data:`UNITS`), and one row with empty figures for a point that has none (failed, not run,
    or no steady stretch: its ``status`` says which); the json also holds the material's d, τ,
    K_IC and c_R and each variant's law as text. ``DIR/crack_speed.png``: one panel per variant,
    the measured steady speeds against K̄_w/K_IC (a marker per run index), the variant's law and,
    for Homalite-100 (ravi-chandar-knauss), the band of speeds Ravi-Chandar & Knauss measured.

Examples
--------
>>> parse_amplitudes("0.5, 1,2")
[0.5, 1.0, 2.0]
>>> [v.name for v in parse_variants(["point", "release=2.0", "reset"])]
['point', 'release=2', 'reset']
>>> parse_variant("release=3").release
3.0
"""

from __future__ import annotations

import csv
import json
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import click
import numpy as np

from icrit.errors import IcritError, InputError, UnknownNameError

if TYPE_CHECKING:
    from icrit.model.case import Case
    from icrit.model.materials import Material

#: The case studied when none is given.
DEFAULT_CASE = "ravi-chandar-knauss"

#: The histories a variant may name (:data:`icrit.criterion.crack_speed.HISTORIES`), plus ``release=K``.
VARIANT_NAMES = ("point", "reset", "tip", "release=K")

#: The columns of ``crack_speed.csv`` (and of each row of ``crack_speed.json``).
COLUMNS = ("variant", "amplitude", "run", "sif_window_mean", "sif_over_K_IC", "speed", "law_speed", "ratio",
           "speed_over_c_R", "steady_start", "steady_end", "status", "point")

#: The unit of each column.
UNITS = {"variant": "-", "amplitude": "- (factor on every load)", "run": "- (1 = the first run of propagation)",
         "sif_window_mean": "Pa m^0.5 (causal window mean of K_I over the steady stretch)",
         "sif_over_K_IC": "-", "speed": "m/s (mean over the steady stretch)", "law_speed": "m/s (the variant's law "
         "at sif_window_mean)", "ratio": "- (speed / law_speed)", "speed_over_c_R": "-", "steady_start": "s",
         "steady_end": "s", "status": "-", "point": "- (the run's folder, relative to the study folder)"}

#: The material of the experiment and the band of steady speeds it gave (fractions of c_R):
#: Ravi-Chandar & Knauss, Homalite-100 sheets, 0.3-0.45 c_R.
EXPERIMENT_MATERIAL = "homalite-100"
EXPERIMENT_BAND = (0.30, 0.45)
EXPERIMENT_LABEL = "Ravi-Chandar & Knauss (experiment): 0.3-0.45 c_R"

#: One marker per run index (1, 2, ...), cycled beyond.
_MARKERS = ("o", "s", "^", "D", "v", "P", "X")


# ----------------------------------------------------------------- the input
def parse_amplitudes(text: str) -> list[float]:
    """``"0.5,1,2"`` → ``[0.5, 1.0, 2.0]``: load factors, each finite and > 0, each once.

    Raises
    ------
    InputError
        Naming ``--amplitudes`` for text that is not a number, a factor <= 0, NaN or an infinity.

    Examples
    --------
    >>> parse_amplitudes("1e-1,3")
    [0.1, 3.0]
    >>> parse_amplitudes("1,nan")
    Traceback (most recent call last):
    ...
    icrit.errors.InputError: --amplitudes = 'nan' is not allowed: expected ...
    """
    items = [item.strip() for item in str(text).split(",")]
    values = []
    for item in items:
        try:
            value = float(item)
        except ValueError:
            raise InputError("--amplitudes", item, _AMPLITUDES_ALLOWED) from None
        values.append((item, value))
    return checked_amplitudes(values)


_AMPLITUDES_ALLOWED = "comma-separated load factors, each a finite number > 0 (e.g. 0.5,1,2)"


def checked_amplitudes(values) -> list[float]:
    """The amplitudes as floats, refused (naming ``--amplitudes``) unless each is finite, > 0 and given once.

    ``values`` holds numbers or ``(text, number)`` pairs (the text is what the message shows).
    """
    out: list[float] = []
    for entry in values:
        shown, value = entry if isinstance(entry, tuple) else (entry, entry)
        # bool is an int: True is not a load factor.
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not (math.isfinite(value) and value > 0):
            raise InputError("--amplitudes", shown, _AMPLITUDES_ALLOWED)
        if float(value) in out:
            raise InputError("--amplitudes", shown, "each amplitude once")
        out.append(float(value))
    if not out:
        raise InputError("--amplitudes", "", _AMPLITUDES_ALLOWED)
    return out


@dataclass(frozen=True)
class Variant:
    """One variant of the criterion at the tip.

    Parameters
    ----------
    name : str
        ``point``, ``reset``, ``tip`` or ``release=K`` (K as :func:`parse_variant` prints it): also
        the variant's folder name.
    history : str
        ``fracture.NAME.history``.
    release : float, optional
        K of ``release=K``: the release length is K·d; ``None``: d.
    """

    name: str
    history: str
    release: float | None = None

    @property
    def as_written(self) -> bool:
        """True for criterion (1) as written: the point history, the tip released by d."""
        return self.history == "point" and self.release is None

    def release_length(self, d: float) -> float:
        """L (m) with the process-zone size ``d``."""
        return d if self.release is None else self.release * d

    def sets(self, entries: Sequence[str], d: float) -> list[str]:
        """The ``--set`` overrides of this variant for the crack-line entries ``entries``.

        Every key is given (``release_length = 0``: d), so that a variant's runs do not depend
        on what the case file holds for them.
        """
        length = 0.0 if self.release is None else self.release * d
        out = []
        for entry in entries:
            out.append(f"fracture.{entry}.history={json.dumps(self.history)}")
            out.append(f"fracture.{entry}.release_length={length!r}")
        return out

    def law(self, form: str = "1") -> str:
        """The steady law of this variant, as text."""
        if form == "3":
            return ("form (3) (K_I averaged over tau, its window restarting at each advance): v = (L/tau)(K/K_IC), "
                    f"L = {self._length_text()}")
        if self.history == "reset":
            return f"v = (L/tau)(K/K_IC), L = {self._length_text()} (a point's window starts when it becomes the tip)"
        if self.history == "tip":
            return (f"v = L/dt, L = {self._length_text()}: one release per substep dt once the tau-mean of K reaches "
                    "K_IC (the window travels with the tip)")
        if self.release is None:
            return ("v = (d/tau)(K/K_IC)^2 (criterion (1) as written: exact at whole N = v tau/d, at most 2.9 % "
                    "below between)")
        return (f"kappa = K/K_IC = N/S(N), v = N L/tau, L = {self._length_text()}: S(N) = sum_(j<n) w_j + f w_n "
                f"(N = n + f), w_j = sqrt(j l + 1) - sqrt(j l), l = L/d = {self.release:g}; -> (L/tau)(K/K_IC) for "
                "l >> (K/K_IC)^2")

    def title(self, form: str = "1") -> str:
        """The panel title: the variant and whether it is the criterion as written."""
        if form == "3":
            return f"{self.name}: form (3) as written" if self.as_written else f"{self.name}: a variant of form (3)"
        if self.as_written:
            return f"{self.name}: criterion (1) as written"
        what = {"reset": "window reset at each new tip", "tip": "window travelling with the tip"}.get(
            self.history, f"release length {self._length_text()}")
        return f"{self.name}: a variant, not criterion (1) as written\n({what})"

    def _length_text(self) -> str:
        return "d" if self.release is None else f"{self.release:g} d"


def parse_variant(text: str) -> Variant:
    """A :class:`Variant` from its name: ``point``, ``reset``, ``tip`` or ``release=K`` (K > 0, finite).

    Raises
    ------
    UnknownNameError
        For another name (the valid ones listed).
    InputError
        For ``release=K`` with K not a finite number > 0.

    Examples
    --------
    >>> parse_variant("reset")
    Variant(name='reset', history='reset', release=None)
    >>> parse_variant("pont")
    Traceback (most recent call last):
    ...
    icrit.errors.UnknownNameError: unknown variant 'pont' (did you mean 'point'?); valid: point, release=K, reset, tip
    """
    name = str(text).strip()
    if name in ("point", "reset", "tip"):
        return Variant(name, name)
    key, sep, raw = name.partition("=")
    if sep and key.strip() == "release":
        try:
            factor = float(raw)
        except ValueError:
            factor = math.nan
        if not (math.isfinite(factor) and factor > 0):
            raise InputError("--variant", name, "release=K with K a finite number > 0 (release_length = K d, a whole "
                             "number of line cells), e.g. release=2")
        return Variant(f"release={format(factor, '.12g')}", "point", factor)
    raise UnknownNameError("variant", name, VARIANT_NAMES)


def parse_variants(items) -> list[Variant]:
    """The variants of ``--variant`` (default: ``point`` alone), each once."""
    variants: list[Variant] = []
    for item in items or ("point",):
        variant = parse_variant(item)
        if any(v.name == variant.name for v in variants):
            raise InputError("--variant", variant.name, "each variant once")
        variants.append(variant)
    return variants


# ----------------------------------------------------------------- the case
@dataclass(frozen=True)
class StudyCase:
    """What the study needs of a case: its growing crack lines, its loads' scale keys, its material."""

    #: The case as given (name or path) and resolved with the user's ``--set``.
    name: str
    case: Case
    #: Names of the growing crack-line entries (``fracture.NAME``).
    crack_lines: tuple
    #: ``loads.NAME.history.scale`` of every load.
    scale_keys: tuple
    #: The material (the case's first) and the analysis (``body.analysis``).
    material: Material
    analysis: str
    #: The criterion form at the tip ("1" or "3"), of the first crack line.
    form: str


def study_case(case_name: str, sets=()) -> StudyCase:
    """Resolve ``case_name`` with ``sets`` and check that the study applies to it.

    Raises
    ------
    InputError
        Naming ``CASE`` for a case without a growing crack-line fracture entry or with a load that has
        no time history; naming ``--set`` for an override of a key the study sets itself.
    """
    from icrit.criterion.forms import form_number
    from icrit.model.case import load_case
    from icrit.setups.problem import materials_of

    case = load_case(case_name, list(sets))
    data = case.data
    fracture = data.get("fracture", {})
    crack_lines = [name for name, entry in fracture.items()
                   if isinstance(entry, dict) and entry.get("kind") == "crack-line"]
    lines = tuple(name for name in crack_lines if fracture[name].get("advance", True))
    if not lines:
        hint = f" (fracture.{crack_lines[0]} has advance = false: its crack does not grow)" if crack_lines else ""
        raise InputError("CASE", case_name, "a case with a crack that grows along a line: a fracture entry of kind "
                         "\"crack-line\" with advance = true, e.g. ravi-chandar-knauss or pmma-crack-speed" + hint)
    loads = data.get("loads", {})
    keys = []
    for name, entry in loads.items():
        if not isinstance(entry.get("history"), dict):
            raise InputError("CASE", case_name, f"a case whose loads all have a time history (loads.{name} is a "
                             f"{entry.get('kind')} load without one): the amplitude scales loads.NAME.history.scale of "
                             "every load")
        keys.append(f"loads.{name}.history.scale")
    if not keys:
        raise InputError("CASE", case_name, "a case with loads (the amplitude scales loads.NAME.history.scale)")
    owned = set(keys) | {f"fracture.{line}.{key}" for line in lines for key in ("history", "release_length")}
    for item in sets:
        if item.partition("=")[0].strip() in owned:
            raise InputError("--set", item, "a key the study leaves alone: --amplitudes sets loads.NAME.history.scale "
                             "of every load, --variant sets fracture.NAME.history and release_length")
    materials = materials_of(data, incomplete=True)
    if not materials:
        raise InputError("CASE", case_name, "a case whose material has all six constants (a library name or each "
                         "constant)")
    form = form_number(fracture[lines[0]]["form"], f"fracture.{lines[0]}.form", allowed=("1", "3"))
    return StudyCase(case_name, case, lines, tuple(keys), next(iter(materials.values())), data["body"]["analysis"],
                     form)


# ----------------------------------------------------------------- running
@dataclass
class CrackSpeedStudy:
    """What a crack-speed study did and found."""

    #: The case studied.
    case: StudyCase
    #: The amplitudes and the variants, in the order given.
    amplitudes: list
    variants: list
    #: Variant name → its :class:`~icrit.tools.sweep.SweepReport`.
    sweeps: dict = field(default_factory=dict)
    #: The table rows (as in crack_speed.json).
    rows: list = field(default_factory=list)
    #: Files written: crack_speed.csv, .json, .png.
    files: list = field(default_factory=list)

    @property
    def ran(self) -> int:
        """Points run now, over every variant."""
        return sum(len(report.ran) for report in self.sweeps.values())

    @property
    def reused(self) -> int:
        """Points reused from an earlier study."""
        return sum(len(report.reused) for report in self.sweeps.values())

    @property
    def failed(self) -> dict:
        """``variant/point`` → error message, for the points that failed."""
        return {f"{name}/{point}": message for name, report in self.sweeps.items()
                for point, message in report.failed.items()}


def run_crack_speed_study(case_name: str, amplitudes, variants, out, *, sets=(), backend: str = "numpy",
                          workers: int = 2, scheduler: str | None = None, progress: bool = True) -> CrackSpeedStudy:
    """Run the study (see the module notes) and write its table and figure.

    Parameters
    ----------
    case_name : str
        A built-in case name or the path of a case file, with a growing crack-line entry.
    amplitudes : sequence of float
        Load factors (> 0): ``loads.NAME.history.scale`` of every load.
    variants : sequence of str or Variant
        ``point``, ``reset``, ``tip``, ``release=K`` (:func:`parse_variant`).
    out : path
        The study folder: ``out/<variant>/`` holds each variant's sweep.
    sets : sequence of str
        ``table.key=value`` overrides for every run.
    backend, workers, scheduler, progress
        As in :func:`icrit.tools.sweep.run_sweep`.

    Raises
    ------
    InputError, UnknownNameError
        For bad input, before anything runs or is written (a failing run is reported in the rows instead).
    """
    from icrit.run.backend import get_backend
    from icrit.setups import build_setup
    from icrit.tools.sweep import plan_sweep

    amplitudes = checked_amplitudes(amplitudes)
    chosen = [v if isinstance(v, Variant) else parse_variant(v) for v in variants] or [parse_variant("point")]
    if len({v.name for v in chosen}) != len(chosen):
        raise InputError("--variant", [v.name for v in chosen], "each variant once")
    if not isinstance(workers, int) or isinstance(workers, bool) or workers < 1:
        raise InputError("--workers", workers, "an integer >= 1")
    get_backend(backend)
    study = study_case(case_name, sets)
    out = Path(out)
    d = study.material.d
    # Every point of every variant resolved (type- and range-checked) before the first runs, and each
    # release length built once: the case's check that it is a whole number of line cells needs the
    # mesh, and would otherwise fail every point of the variant inside the workers.
    grids = sweep_grids(study.scale_keys, amplitudes)
    variant_sets = {}
    for variant in chosen:
        variant_sets[variant.name] = list(sets) + variant.sets(study.crack_lines, d)
        points = [p for grid in grids for p in plan_sweep(case_name, grid, out / variant.name,
                                                            variant_sets[variant.name])]
        if variant.release is not None:
            build_setup(points[0].case)
    result = CrackSpeedStudy(study, amplitudes, chosen)
    for variant in chosen:
        result.sweeps[variant.name] = _run_variant(study, grids, out / variant.name, variant_sets[variant.name],
                                                   backend=backend, workers=workers, scheduler=scheduler,
                                                   progress=progress)
    result.rows = collect_rows(result, out)
    result.files = write_tables(result, out)
    result.files.append(plot_study(result, out / "crack_speed.png"))
    return result


def sweep_grids(keys, amplitudes) -> list[dict]:
    """The sweep grids of a variant: with one load, its scale over the amplitudes (one sweep); with several,
    one grid per amplitude that gives it to every key (a grid is a Cartesian product: the scales of
    several keys cannot move together in one)."""
    if len(keys) == 1:
        return [{keys[0]: list(amplitudes)}]
    return [{key: [amplitude] for key in keys} for amplitude in amplitudes]


def _run_variant(study: StudyCase, grids: list, out: Path, sets, **options):
    """One variant's sweep over the amplitudes (:func:`icrit.tools.sweep.run_sweep`), in ``out``."""
    from icrit.tools.sweep import SweepReport, plot_sweep, run_sweep, write_table

    if len(grids) == 1:
        return run_sweep(study.name, grids[0], out, sets=sets, **options)
    # Several loads: one single-point sweep per amplitude, one after the other into the same folder; each
    # wrote its own point alone in sweep.*, which are then written again over them all.
    whole = SweepReport(points=[])
    try:
        for grid in grids:
            report = run_sweep(study.name, grid, out, sets=sets, **options)
            whole.points += report.points
            whole.ran += report.ran
            whole.reused += report.reused
            whole.failed.update(report.failed)
            whole.rows += report.rows
    finally:
        if whole.rows:
            merged = {key: [value for grid in grids for value in grid[key]] for key in grids[0]}
            whole.files = write_table(out, study.name, merged, whole.rows)
            first = next(iter(merged))
            figure = plot_sweep(out / "sweep.png", {first: merged[first]}, whole.rows)
            if figure is not None:
                whole.files.append(figure)
    return whole


# ----------------------------------------------------------------- the table
def _number(value) -> float | None:
    """A finite float, or None."""
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        return None
    return float(value)


def _item(values, index: int):
    return values[index] if isinstance(values, list) and index < len(values) else None


def collect_rows(study: CrackSpeedStudy, out) -> list[dict]:
    """One row per (variant, amplitude, run of propagation with a steady stretch), in the order of the variants
    and amplitudes; a point without one (failed, not run, no steady stretch) gives one row with its status
    and no figures.

    The figures come from each point's summary (:func:`icrit.tools.sweep.read_summary`); the ratio is
    computed here from the row's speed and law.
    """
    from icrit.tools.sweep import read_summary

    out = Path(out)
    material = study.case.material
    key = study.case.scale_keys[0]
    rows = []
    for variant in study.variants:
        report = study.sweeps[variant.name]
        statuses = {row["point"]: row.get("status", "") for row in report.rows}
        for point in report.points:
            status = statuses.get(point.name, "not run")
            summary = read_summary(point.out)
            base = {"variant": variant.name, "amplitude": float(point.values[key])}
            folder = str(point.out.relative_to(out)) if point.out.is_relative_to(out) else str(point.out)
            c_R = _number(summary.get("c_R")) or material.c_R(study.case.analysis)
            speeds = summary.get("steady_mean_speed")
            found = []
            for i in range(len(speeds) if isinstance(speeds, list) else 0):
                speed = _number(_item(speeds, i))
                k_bar = _number(_item(summary.get("steady_sif_window_mean"), i))
                if speed is None or k_bar is None:
                    continue                # a run without a steady stretch
                law = _number(_item(summary.get("steady_speed_law"), i))
                found.append({**base, "run": i + 1, "sif_window_mean": k_bar, "sif_over_K_IC": k_bar / material.K_IC,
                              "speed": speed, "law_speed": law, "ratio": speed / law if law else None,
                              "speed_over_c_R": speed / c_R, "steady_start": _number(
                                  _item(summary.get("steady_start"), i)),
                              "steady_end": _number(_item(summary.get("steady_end"), i)), "status": status,
                              "point": folder})
            if not found:
                if status.startswith("failed") or status in ("incomplete", "not run"):
                    why = status
                else:
                    why = f"{status}: no steady stretch" if summary else f"{status}: no summary readable here"
                found.append({**base, **{k: None for k in COLUMNS if k not in ("variant", "amplitude", "point")},
                              "status": why, "point": folder})
            rows.extend(found)
    return rows


def write_tables(study: CrackSpeedStudy, out) -> list:
    """Write ``crack_speed.csv`` and ``crack_speed.json`` in ``out``; returns their paths."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    csv_path = out / "crack_speed.csv"
    with open(csv_path, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(COLUMNS), restval="")
        writer.writeheader()
        for row in study.rows:
            writer.writerow({k: "" if row.get(k) is None else row[k] for k in COLUMNS})
    material, case = study.case.material, study.case
    document = {
        "case": case.name, "amplitudes": study.amplitudes, "load_keys": list(case.scale_keys),
        "variants": [v.name for v in study.variants], "crack_lines": list(case.crack_lines),
        "material": {"name": material.name, "d": material.d, "tau": material.tau, "K_IC": material.K_IC,
                     "sigma_c": material.sigma_c, "c_R": material.c_R(case.analysis), "analysis": case.analysis,
                     "units": {"d": "m", "tau": "s", "K_IC": "Pa m^0.5", "sigma_c": "Pa", "c_R": "m/s"}},
        "laws": {v.name: v.law(case.form) for v in study.variants},
        "columns": list(COLUMNS), "units": UNITS, "rows": study.rows,
    }
    json_path = out / "crack_speed.json"
    json_path.write_text(json.dumps(document, indent=1))
    return [csv_path, json_path]


def format_table(rows) -> str:
    """The rows as a short text table: variant, amplitude, run, K̄_w/K_IC, speed, law, ratio (a status where a
    point has no steady stretch)."""
    def number(value, spec):
        return format(value, spec) if value is not None else "-"

    lines = [f"{'variant':14s} {'amplitude':>9s} {'run':>3s} {'Kw/K_IC':>8s} {'speed m/s':>10s} {'law m/s':>10s} "
             f"{'ratio':>6s}"]
    for row in rows:
        head = f"{row['variant']:14s} {row['amplitude']:9.4g} "
        if row["speed"] is None:
            lines.append(head + f"{'-':>3s}  {row['status']}")
            continue
        lines.append(head + f"{row['run']:3d} {row['sif_over_K_IC']:8.3f} {row['speed']:10.4g} "
                     f"{number(row['law_speed'], '10.4g'):>10s} {number(row['ratio'], '6.3f'):>6s}")
    return "\n".join(lines)


# ----------------------------------------------------------------- the figure
def _law_curve(variant: Variant, study: StudyCase, k_max: float):
    """(K/K_IC, v) of the variant's law from K_IC to ``k_max`` (Pa√m)."""
    from icrit.criterion.crack_speed import steady_speed

    material = study.material
    k = np.linspace(material.K_IC, k_max, 200)
    length = variant.release_length(material.d)
    v = [steady_speed(float(x), material, form=study.form, history=variant.history, release_length=length)
         for x in k]
    return k / material.K_IC, np.asarray(v)


def plot_study(study: CrackSpeedStudy, path) -> Path:
    """Write the figure of the study (:func:`study_figure`) to ``path``."""
    from icrit.results.plotting import save

    path = Path(path)
    save(study_figure(study), path)
    return path


def study_figure(study: CrackSpeedStudy):
    """The figure of the study (see the module notes): one panel per variant (a matplotlib figure, open)."""
    from icrit.results.plotting import pyplot
    from icrit.tools.sweep import read_summary

    plt = pyplot()
    material, case = study.case.material, study.case
    c_R = material.c_R(case.analysis)
    n = len(study.variants)
    columns = n if n <= 3 else 2 if n == 4 else 3       # side by side, or a grid of at most 3 columns
    lines = math.ceil(n / columns)
    fig, axes = plt.subplots(lines, columns, figsize=(5.4 * columns, 4.6 * lines), squeeze=False)
    for ax in axes.flat[n:]:
        ax.set_visible(False)
    for ax, variant in zip(axes.flat, study.variants, strict=False):
        rows = [r for r in study.rows if r["variant"] == variant.name and r["speed"] is not None]
        k_top = max([r["sif_window_mean"] for r in rows], default=2.0 * material.K_IC / 1.1) * 1.1
        for run in sorted({r["run"] for r in rows}):
            chosen = [r for r in rows if r["run"] == run]
            ax.plot([r["sif_over_K_IC"] for r in chosen], [r["speed"] for r in chosen], linestyle="none",
                    marker=_MARKERS[(run - 1) % len(_MARKERS)], markersize=7, label=f"measured, run {run}")
            for r in chosen:
                ax.annotate(f"x{r['amplitude']:g}", (r["sif_over_K_IC"], r["speed"]), textcoords="offset points",
                            xytext=(5, 4), fontsize=7)
        if variant.history == "tip" and case.form == "1":
            # One release per substep: the law is a level set by the substep, not by K.
            steps = set()
            for point in study.sweeps[variant.name].points:
                summary = read_summary(point.out)
                if _number(summary.get("dt")):
                    steps.add((float(summary.get("release_length") or material.d), float(summary["dt"])))
            for length, dt in sorted(steps):
                ax.axhline(length / dt, color="k", linewidth=1.2,
                           label=rf"law: $v = L/\Delta t$ ($L$ = {length * 1e6:.3g} µm, "
                           rf"$\Delta t$ = {dt * 1e9:.3g} ns)")
        elif k_top > material.K_IC:
            x, v = _law_curve(variant, case, k_top)
            ax.plot(x, v, color="k", linewidth=1.2, label="law: " + _short_law(variant, case.form))
        if material.name == EXPERIMENT_MATERIAL:
            ax.axhspan(EXPERIMENT_BAND[0] * c_R, EXPERIMENT_BAND[1] * c_R, color="tab:orange", alpha=0.25,
                       label=EXPERIMENT_LABEL)
        if not rows:
            ax.text(0.5, 0.5, "no run with a steady stretch", ha="center", va="center", transform=ax.transAxes)
        ax.set_xlabel(r"$\bar K_w / K_{IC}$ (-)")
        ax.set_ylabel("steady crack speed (m/s)")
        ax.secondary_yaxis("right", functions=(lambda v: v / c_R, lambda r: r * c_R)).set_ylabel(r"$v / c_R$ (-)")
        ax.set_title(variant.title(case.form), fontsize=9)
        ax.set_ylim(bottom=0.0)
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7, loc="best")
    fig.suptitle(f"{case.name} ({material.name})\nsteady crack speed vs the window mean of K_I", fontsize=10)
    return fig


def _short_law(variant: Variant, form: str) -> str:
    """The law of a panel's legend (mathtext)."""
    if form == "3" or variant.history == "reset":
        length = "d" if variant.release is None else f"{variant.release:g}d"
        return rf"$v = ({length}/\tau)(\bar K/K_{{IC}})$"
    if variant.release is None:
        return r"$v = (d/\tau)(\bar K/K_{IC})^2$"
    return rf"point history, $L = {variant.release:g}d$: $\bar K/K_{{IC}} = N/S(N)$, $v = NL/\tau$"


# ----------------------------------------------------------------- command line
@click.group("study")
def study_group():
    """Studies made of several runs of a case (each run resumable)."""


@study_group.command("crack-speed")
@click.argument("case", required=False, default=DEFAULT_CASE)
@click.option("--amplitudes", required=True, metavar="A1,A2,...",
              help="Load factors (> 0): loads.NAME.history.scale of every load of the case.")
@click.option("--variant", "variants", multiple=True, metavar="NAME",
              help="point (default: criterion (1) as written), reset, tip, or release=K (release length K d); "
                   "repeatable.")
@click.option("--out", "out", type=click.Path(file_okay=False, path_type=Path), required=True,
              help="Study folder: DIR/<variant>/ per variant's sweep, plus crack_speed.csv, .json, .png.")
@click.option("--set", "sets", multiple=True, metavar="TABLE.KEY=VALUE", help="A fixed override for every run.")
@click.option("--workers", default=2, show_default=True, type=click.IntRange(min=1),
              help="Processes of the local pool (not used with --scheduler).")
@click.option("--scheduler", default=None, metavar="ADDRESS",
              help="Run on a Dask distributed cluster (e.g. tcp://host:8786); DIR must be shared with its workers.")
@click.option("--backend", default="numpy", show_default=True, help="Solver backend of every run.")
@click.option("--quiet", is_flag=True, help="No progress line.")
def crack_speed_command(case, amplitudes, variants, out, sets, workers, scheduler, backend, quiet):
    """Steady crack speed vs K of CASE (default ravi-chandar-knauss) at several load levels, for criterion (1)
    and its variants, against the steady speed laws (resumable: complete runs are kept)."""
    try:
        study = run_crack_speed_study(case, parse_amplitudes(amplitudes), parse_variants(variants), out, sets=sets,
                                      backend=backend, workers=workers, scheduler=scheduler, progress=not quiet)
    except IcritError as exc:
        raise click.ClickException(str(exc)) from None
    for name, report in study.sweeps.items():
        click.echo(f"{name}: {len(report.points)} points: {len(report.ran)} run, {len(report.reused)} reused, "
                   f"{len(report.failed)} failed")
    for name, message in study.failed.items():
        click.echo(f"  failed {name}: {message}", err=True)
    click.echo(format_table(study.rows))
    click.echo("written " + ", ".join(str(p) for p in study.files))
    if study.failed:
        raise SystemExit(1)


#: Commands added to ``icrit`` (see :data:`icrit.cli.COMMAND_MODULES`).
COMMANDS = [study_group]
