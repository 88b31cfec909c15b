"""The orchestrator: the external-control loop of the method.

One substep at a time it advances the backend, lets each fracture rule read the
stresses back, update its incubation-time windows and release couple sets (or
kill elements, or advance a crack), hands the new constraints to the backend,
and records time series, events and snapshots in ``results.h5``.

Examples
--------
>>> import tempfile, pathlib
>>> from icrit.case import load_case
>>> from icrit.orchestrator import run_case
>>> out = pathlib.Path(tempfile.mkdtemp()) / "run"
>>> summary = run_case(load_case("strength-rate", ["mesh.nx=2"]), out, progress=False)
>>> summary["status"], summary["n_events"] > 0
('complete', True)
"""

from __future__ import annotations

import math
import time as wallclock
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from .backend import get_backend
from .errors import InputError
from .progress import Progress
from .results import ResultsWriter


@dataclass
class Setup:
    """What a set-up builder (:mod:`icrit.setups`) hands to the orchestrator."""

    #: The problem for the backend.
    problem: object
    #: Fracture rules (:mod:`icrit.rules`).
    rules: list
    #: End time in s.
    t_end: float
    #: Requested substep in s (``None``: safety factor × stability limit).
    dt: float | None = None
    #: Largest substep accuracy allows, in s (e.g. a fraction of τ); ``None``: no cap.
    dt_max: float | None = None
    #: Safety factor on the stability limit when ``dt`` is not given.
    safety: float = 0.9
    #: Record the time series every this many substeps (``0``: choose ~2000 records).
    record_every: int = 0
    #: Snapshot times in s (fields written at the first substep at or after each).
    snapshot_times: tuple = ()
    #: Which fields the snapshots hold ("displacement", "velocity", "stress", "alive", "tie").
    snapshot_fields: tuple = ("displacement",)
    #: Stop once this many events have been recorded (``None``: run to ``t_end``).
    stop_after_events: int | None = None
    #: Named probes, each ``f(backend) -> float``, recorded as ``probes/<name>``.
    probes: dict = field(default_factory=dict)
    #: Backend options.
    backend_options: dict = field(default_factory=dict)
    #: Figures computed from the finished run: ``f(summary) -> dict`` (added to the summary).
    post: Callable | None = None


def choose_dt(setup: Setup, backend) -> float:
    """Substep: the user's ``dt`` (refused above the stability limit) or safety × limit, capped by ``dt_max``."""
    released = any(rule.changes_topology for rule in setup.rules)
    limit = backend.critical_dt(released=released)
    if setup.dt is not None and setup.dt > 0:
        if setup.dt > limit and not setup.backend_options.get("allow_unstable", False):
            raise InputError("time.dt", setup.dt, f"a substep <= the stability limit {limit:.6g} s of this mesh")
        return float(setup.dt)
    dt = setup.safety * limit
    if setup.dt_max is not None:
        dt = min(dt, setup.dt_max)
    return dt


class Orchestrator:
    """Runs one set-up on one backend and writes the results folder."""

    def __init__(self, setup: Setup, backend_name: str, out: Path, *, case_name: str = "", case_hash: str = "",
                 parameters: dict | None = None, progress: bool = True):
        self.setup = setup
        self.backend_name = backend_name
        self.out = Path(out)
        self.case_name = case_name
        self.case_hash = case_hash
        self.parameters = parameters or {}
        self.progress = progress

    def run(self, overwrite: bool = False) -> dict:
        setup = self.setup
        problem = setup.problem
        self.out.mkdir(parents=True, exist_ok=True)
        backend_cls = get_backend(self.backend_name)
        backend = backend_cls(problem, self.out / "backend", setup.backend_options)
        with backend:
            dt = choose_dt(setup, backend)
            n_steps = max(1, int(math.ceil(setup.t_end / dt - 1e-9)))
            record_every = setup.record_every or max(1, n_steps // 2000)
            backend.start(dt)
            for rule in setup.rules:
                rule.attach(backend, problem, dt)
            writer = ResultsWriter(self.out / "results.h5", case=self.case_name, case_hash=self.case_hash,
                                   backend=self.backend_name, parameters=self.parameters,
                                   materials=problem.materials, analysis=problem.analysis, overwrite=overwrite)
            started = wallclock.perf_counter()
            n_events = 0
            first_event = None
            with writer:
                writer.set_attr("dt", dt)
                writer.set_attr("n_substeps_planned", n_steps)
                writer.write_mesh(problem.mesh)
                snapshot_times = sorted(setup.snapshot_times)
                next_snapshot = 0
                self._record(writer, backend, 0)
                if snapshot_times and snapshot_times[0] <= 0.0:
                    self._snapshot(writer, backend)
                    next_snapshot = 1
                bar = Progress(n_steps, enabled=self.progress, label=self.case_name or "run")
                step = 0
                stop = False
                try:
                    while step < n_steps and not stop:
                        backend.advance(1)
                        step += 1
                        for rule in setup.rules:
                            events = rule.after_substep(backend, step)
                            for event in events:
                                writer.add_event(event)
                                if first_event is None or event.time < first_event.time:
                                    first_event = event
                            n_events += len(events)
                        if setup.stop_after_events is not None and n_events >= setup.stop_after_events:
                            stop = True
                        if step % record_every == 0 or stop or step == n_steps:
                            self._record(writer, backend, step)
                        while next_snapshot < len(snapshot_times) and backend.time >= snapshot_times[next_snapshot] - 1e-12 * dt:
                            self._snapshot(writer, backend)
                            next_snapshot += 1
                        bar.update(step)
                finally:
                    bar.close()
                wall = wallclock.perf_counter() - started
                summary = {"status": "complete", "n_substeps": step, "dt": dt, "t_end": backend.time,
                           "wall_time_s": wall, "n_events": n_events, "stopped_on_events": stop}
                if first_event is not None:
                    summary.update(first_event_time=first_event.time, first_event_x=first_event.x,
                                   first_event_y=first_event.y, first_event_kind=first_event.kind)
                for rule in setup.rules:
                    summary.update(rule.summary())
                writer.set_attr("n_substeps", step)
                writer.set_attr("wall_time_s", wall)
                if setup.post is not None:
                    summary.update(setup.post(summary))
                writer.set_attr("summary", _json(summary))
        return summary

    def _record(self, writer, backend, step):
        energies = backend.energies()
        series = {}
        for rule in self.setup.rules:
            series.update(rule.series())
        for name, probe in self.setup.probes.items():
            series[f"probes/{name}"] = float(probe(backend))
        writer.append(time=backend.time, step=step,
                      energy={"kinetic": energies.kinetic, "strain": energies.strain,
                              "external": energies.external, "released": energies.released,
                              "dissipated": energies.dissipated},
                      series=series)

    def _snapshot(self, writer, backend):
        fields = {}
        for name in self.setup.snapshot_fields:
            if name in ("displacement", "velocity", "acceleration"):
                fields[name] = backend.nodal_field(name)
            elif name in ("alive", "tie"):
                rule_state = None
                for rule in self.setup.rules:
                    if name == "alive" and hasattr(rule, "alive"):
                        rule_state = rule.alive.astype(np.int8)
                    if name == "tie" and getattr(rule, "couples", None) is not None:
                        rule_state = rule.couples.tie
                if rule_state is not None:
                    fields[name] = rule_state
            else:
                fields[name] = backend.cell_field(name)
        writer.snapshot(backend.time, fields)


def _json(data) -> str:
    import json

    def default(obj):
        if isinstance(obj, (np.integer,)):
            return int(obj)
        if isinstance(obj, (np.floating,)):
            return float(obj)
        if isinstance(obj, np.ndarray):
            return obj.tolist()
        return str(obj)

    return json.dumps(data, default=default, sort_keys=True)


def run_case(case, out, *, backend: str = "numpy", progress: bool = True, overwrite: bool = False) -> dict:
    """Build the set-up of a :class:`~icrit.case.Case` and run it into folder ``out``."""
    from .setups import build_setup

    out = Path(out)
    if (out / "results.h5").exists() and not overwrite:
        raise InputError("--out", str(out), "a folder without results.h5 (or pass --overwrite)")
    setup = build_setup(case)
    orchestrator = Orchestrator(setup, backend, out, case_name=case.name, case_hash=case.hash,
                                parameters=case.data, progress=progress)
    return orchestrator.run(overwrite=overwrite)
