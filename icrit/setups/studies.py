"""Studies: what a problem description adds by name (``[case] study``) besides its physics.

The physics of a problem — mesh, materials, loads, supports, fracture — is the description's
and is built by :mod:`icrit.setups.problem` alone. A study adds two things around it:

- ``prepare(data, materials) -> data``: the sizes and times the description leaves at 0, derived
  from the physics (e.g. a strip long enough that no reflection returns within the run, and the
  end time before it would); values the file gives are kept;
- ``figures(summary, data, materials, record) -> dict``: the study's figures for the summary
  (closed forms and the errors against them; ``record`` is what its watch kept);
- ``plots(runs, out) -> [(stem, title)]``: the study's own figures in ``icrit report``
  (:mod:`icrit.setups.study_plots`: a dynamic strength against the rate's closed form, a spall's
  x–t diagram, a crack's length, speed and K_I on one time axis);
- ``watch(data, materials, built) -> Watch``: what the study records while the run goes, from
  the problem and rules the description built (:class:`Built`): time series next to the
  description's probes (``probes/NAME`` in the results, each a function of the backend, e.g. a
  closed form at the backend's time), the containers they fill (saved in checkpoints, handed to
  ``figures``), and observers of the fracture rules (:class:`~icrit.rules.observer.RuleObserver`:
  they read the events, never change them); nothing by default.

Its parameters are the ``[study]`` table, declared as :class:`~icrit.model.description.Key`
objects and checked like every other key. Studies register by name, as backends do; an unknown
name is refused with the closest valid one.

Examples
--------
>>> study_names()  # doctest: +NORMALIZE_WHITESPACE
['ballistic', 'crater', 'freund', 'oblique-crater', 'pmma-crack-speed', 'pulse-threshold', 'ravi-chandar-knauss',
 'spall', 'strength-rate']
>>> get_study("pulse-treshold")
Traceback (most recent call last):
...
icrit.errors.UnknownNameError: unknown case.study 'pulse-treshold' (did you mean 'pulse-threshold'?); ...
"""

from __future__ import annotations

import copy
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from icrit.criterion.closed_forms import pulse_threshold, ramp_fracture_time
from icrit.errors import InputError, UnknownNameError
from icrit.model.description import Key, Table, check_value
from icrit.registry import Registry

if TYPE_CHECKING:
    from icrit.discrete.couples import CoupleSets
    from icrit.model.problem import Problem


@dataclass(frozen=True)
class Built:
    """What a problem description built, for a study's watch."""

    #: The problem.
    problem: Problem
    #: The fracture rules, in the order the run calls them.
    rules: tuple
    #: The couple sets of the split-node regions (``None`` without).
    couples: CoupleSets | None = None


@dataclass(frozen=True)
class Watch:
    """What a study records during a run."""

    #: ``{name: probe(backend) -> float}``, recorded as ``probes/NAME``.
    probes: dict = field(default_factory=dict)
    #: The plain containers (dicts, lists) the probes fill, by name: saved in checkpoints and
    #: refilled when a run resumes; handed to the study's ``figures`` as ``record``.
    record: dict = field(default_factory=dict)
    #: The rules the run calls instead of :attr:`Built.rules` (``None``: those): the same rules,
    #: some wrapped in a :class:`~icrit.rules.observer.RuleObserver`.
    rules: tuple | None = None


def no_watch(data: dict, materials: dict, built: Built) -> Watch:
    """The default watch: nothing recorded."""
    return Watch()


@dataclass(frozen=True)
class Study:
    """A named study: its parameters, what it derives, and its figures."""

    #: The name a description gives in ``[case] study``.
    name: str
    #: What it derives and reports.
    doc: str
    #: The keys of its ``[study]`` table.
    keys: dict
    #: ``prepare(data, materials) -> data``: the description with the derived values filled in.
    prepare: Callable[[dict, dict], dict]
    #: ``figures(summary, data, materials, record) -> dict``: added to the run's summary.
    figures: Callable[[dict, dict, dict, dict], dict]
    #: ``watch(data, materials, built) -> Watch``: what the study records during the run.
    watch: Callable[[dict, dict, Built], Watch] = no_watch
    #: ``plots(runs, out) -> [(stem, title)]``: the study's own figures for ``icrit report`` (the runs
    #: of this study, each ``(folder, results, figures)``; PNGs written into ``out``); none by default.
    plots: Callable[[list, Path], list] = lambda runs, out: []

    def checked_parameters(self, given: dict) -> dict:
        """The ``[study]`` table checked against :attr:`keys`, defaults filled in."""
        for key in given:
            if key not in self.keys:
                raise UnknownNameError(f"key of study {self.name!r}", f"study.{key}",
                                       [f"study.{k}" for k in self.keys])
        return {key: check_value(f"study.{key}", spec, given[key]) if key in given else copy.deepcopy(spec.default)
                for key, spec in self.keys.items()}


#: The registered studies by name.
STUDIES: Registry[Study] = Registry("case.study")


def register_study(study: Study) -> Study:
    """Add ``study`` to :data:`STUDIES` (its name must be new)."""
    return STUDIES.add(study.name, study)


def _load() -> None:
    """Import the set-up modules, which register the studies of the built-in cases."""
    from icrit.setups import _load as load_setups

    load_setups()


def get_study(name: str) -> Study:
    """The study called ``name``; an unknown name lists the valid ones (closest first)."""
    _load()
    return STUDIES.named(name)


def study_names() -> list[str]:
    """The names of every registered study, sorted."""
    _load()
    return sorted(STUDIES)


def reference_markdown() -> str:
    """The generated part of ``cases/README.md``: the description's reference
    (:func:`icrit.model.description.reference_markdown`) and every study with its parameters."""
    from icrit.model import description

    _load()
    lines = [description.reference_markdown(), "### Studies (`[case] study = ...`, parameters in `[study]`)", ""]
    for name in study_names():
        study = STUDIES[name]
        lines += [f"`{name}`: {study.doc}.", ""]
        lines += description.key_table(Table(study.doc, study.keys))
    return "\n".join(lines)


def _study_plots():
    """:mod:`icrit.setups.study_plots`, imported when a report draws (it imports matplotlib then)."""
    from icrit.setups import study_plots

    return study_plots


# ------------------------------------------------------------------ pulse-threshold
def entry_of(data: dict, table: str, name: str, kind: str, study: str) -> dict:
    """Entry ``name`` of ``[table.NAME]``, which a study reads; refused when missing or of another kind."""
    entry = data[table].get(name)
    if entry is None or entry.get("kind") != kind:
        raise InputError(f"{table}.{name}", "missing" if entry is None else entry.get("kind"),
                         f"a [{table}.{name}] entry of kind {kind!r}: the study {study!r} reads it")
    return entry


def _pulse(data: dict) -> tuple[float, float]:
    """Amplitude and duration of the pulse-threshold study's rectangular pulse ``loads.pull``."""
    history = entry_of(data, "loads", "pull", "traction", "pulse-threshold")["history"]
    if history["kind"] != "trapezoid" or history["rise"] != 0.0 or history["decay"] != 0.0 or history["start"]:
        raise InputError("loads.pull.history", history, "a rectangular pulse {kind = \"trapezoid\", amplitude, "
                         "plateau} starting at t = 0 (the closed form is of a rectangular pulse)")
    amplitude, duration = history["amplitude"], history["plateau"]
    if not amplitude > 0:
        raise InputError("loads.pull.history.amplitude", amplitude, "a pulse amplitude > 0 Pa (a pull)")
    if not duration > 0:
        raise InputError("loads.pull.history.plateau", duration, "a pulse duration > 0 s")
    return amplitude, duration


def single_material(materials: dict, study: str):
    """The one material of a study's problem; refused when there are several."""
    if len(materials) != 1:
        raise InputError("materials", sorted(materials), f"one material (the study {study!r} is of one body)")
    return next(iter(materials.values()))


def _prepare_pulse_threshold(data: dict, materials: dict) -> dict:
    material = single_material(materials, "pulse-threshold")
    _, duration = _pulse(data)
    c = material.c_d("plane_strain")
    h = material.d / data["mesh"]["cells_per_d"]
    # Long enough that the reflection from the far (free) end returns to the loaded end only
    # after the loaded cells have seen the whole pulse and a full window after it.
    travel = duration + 2.0 * material.tau
    out = copy.deepcopy(data)
    if out["mesh"]["nx"] == 0:
        out["mesh"]["nx"] = int(np.ceil(0.5 * c * travel / h)) + 10
    if out["time"]["end"] == 0.0:
        out["time"]["end"] = min(travel, 0.95 * 2 * out["mesh"]["nx"] * h / c)
    if out["time"]["dt_max"] == 0.0:
        out["time"]["dt_max"] = min(material.tau, duration) / out["study"]["resolution"]
    return out


def _pulse_threshold_figures(summary: dict, data: dict, materials: dict, record: dict) -> dict:
    material = single_material(materials, "pulse-threshold")
    amplitude, duration = _pulse(data)
    peak = summary["peak_criterion"]
    exact = pulse_threshold(duration, material.sigma_c, material.tau)
    # Until the first release the problem is linear in the amplitude: the threshold scales the peak.
    threshold = amplitude * material.sigma_c / peak if peak > 0 else math.inf
    return {"threshold_amplitude": threshold, "closed_form_threshold": exact,
            "relative_error": abs(threshold - exact) / exact, "fractured": peak >= material.sigma_c}


def _pulse_threshold_watch(data: dict, materials: dict, built: Built) -> Watch:
    """The criterion's history (``criterion/largest``) for the report's figure."""
    from icrit.rules.element import ElementStressRule
    from icrit.rules.observer import LargestWindow

    return Watch(rules=tuple(LargestWindow(r) if isinstance(r, ElementStressRule) else r for r in built.rules))


register_study(Study(
    "pulse-threshold",
    "a strip in uniaxial strain pulled by a rectangular pulse (loads.pull, a traction whose history is a "
    "trapezoid without rise and decay) and a fracture entry with track_peak: the threshold amplitude "
    "A sigma_c / peak against the closed form sigma_c max(1, tau/T); mesh.nx = 0 makes the strip long enough "
    "that no reflection returns in time (T + 2 tau), time.end = 0 ends the run then, time.dt_max = 0 takes "
    "min(tau, T) / study.resolution",
    {"resolution": Key("int", 200, "substeps per min(tau, T) at least", low=10, high=10**9)},
    _prepare_pulse_threshold,
    _pulse_threshold_figures,
    _pulse_threshold_watch,
    plots=lambda runs, out: _study_plots().pulse_threshold(runs, out),
))


# ------------------------------------------------------------------ strength-rate
def _prepare_strength_rate(data: dict, materials: dict) -> dict:
    """The wave-free homogeneous ramp: end velocities and the matching initial velocity field."""
    material = single_material(materials, "strength-rate")
    rate = data["study"]["rate"]
    entry_of(data, "loads", "initial", "initial_velocity", "strength-rate")     # present, of the right kind
    left = entry_of(data, "loads", "left", "velocity", "strength-rate")
    right = entry_of(data, "loads", "right", "velocity", "strength-rate")
    # The mesh's axes (a box has z; the set-up checks that the analysis matches the mesh).
    axes = ("x", "y", "z") if "nz" in data["mesh"] else ("x", "y")
    h = material.d / data["mesh"]["cells_per_d"]
    length = data["mesh"]["nx"] * h
    # Effective uniaxial modulus: plane stress and a solid with free sides E; plane strain with free
    # sides E/(1-nu^2).
    if data["body"]["analysis"] in ("plane_stress", "solid"):
        modulus, lateral = material.E, material.nu
    else:
        modulus, lateral = material.E / (1 - material.nu**2), material.nu / (1 - material.nu)
    strain_rate = rate / modulus
    middle = [data["mesh"][f"{a}0"] + 0.5 * data["mesh"][f"n{a}"] * h for a in axes]
    out = copy.deepcopy(data)
    loads = out["loads"]
    # u = eps(t) (x - x_mid), v_y = -lateral eps(t) (y - y_mid) (and z alike): zero acceleration everywhere.
    gradient = np.diag([strain_rate] + [-lateral * strain_rate] * (len(axes) - 1))
    loads["initial"].update(value=[0.0] * len(axes), gradient=gradient.ravel().tolist(), about=middle)
    x_mid = middle[0]
    loads["left"]["history"] = {"kind": "constant", "value": -strain_rate * x_mid}
    loads["right"]["history"] = {"kind": "constant", "value": strain_rate * (length - x_mid)}
    for entry, spec in (("left", left), ("right", right)):
        if spec["component"] != "x":
            raise InputError(f"loads.{entry}.component", spec["component"], "'x' (the bar is pulled along x)")
    # The ramp's fracture time is at most sigma_c/rate + tau/2 (the criterion lags the ramp by <= tau/2).
    if out["time"]["end"] == 0.0:
        out["time"]["end"] = 1.5 * (material.sigma_c / rate + material.tau)
    if out["time"]["dt_max"] == 0.0:
        # Resolve the shorter of the incubation time and the time to reach sigma_c.
        out["time"]["dt_max"] = min(material.tau, material.sigma_c / rate) / out["study"]["resolution"]
    return out


def _strength_rate_figures(summary: dict, data: dict, materials: dict, record: dict) -> dict:
    material = single_material(materials, "strength-rate")
    rate = data["study"]["rate"]
    t_star = summary.get("first_event_time")
    exact = ramp_fracture_time(rate, material.sigma_c, material.tau)
    out = {"closed_form_fracture_time": exact, "rate": rate}
    if t_star is not None:
        out.update(fracture_time=t_star, dynamic_strength=rate * t_star, closed_form_dynamic_strength=rate * exact,
                   relative_error=abs(t_star - exact) / exact)
    return out


register_study(Study(
    "strength-rate",
    "a bar of cells of size d (rectangle, or box with body.analysis = \"solid\") in uniaxial stress sigma_xx = "
    "rate t, free of waves: the study writes the "
    "end velocities (loads.left, loads.right: velocity along x) and the matching initial velocity field "
    "(loads.initial) from study.rate; the first fracture time and the dynamic strength rate t* against the "
    "closed form of the linear ramp; time.end = 0 ends the run at 1.5 (sigma_c/rate + tau), time.dt_max = 0 "
    "takes min(tau, sigma_c/rate) / study.resolution",
    {"rate": Key("float", 1.0e13, "the stress rate", unit="Pa/s", low=0.0, low_open=True),
     "resolution": Key("int", 400, "substeps per min(tau, sigma_c / rate) at least", low=10, high=10**9)},
    _prepare_strength_rate,
    _strength_rate_figures,
    plots=lambda runs, out: _study_plots().strength_rate(runs, out),
))
