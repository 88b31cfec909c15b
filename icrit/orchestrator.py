"""The orchestrator: the external-control loop of the method.

One substep at a time it advances the backend, lets each fracture rule read the
stresses back, update its incubation-time windows and release couple sets (or
kill elements, or advance a crack), hands the new constraints to the backend,
and records time series, events and snapshots in ``results.h5``.

A backend whose calls are expensive may advance in blocks of substeps
(``block_substeps > 1``, per-substep results in ``last_frames``): the rules then
replay each block substep by substep, and a topology change or the end of the
run inside a block rolls the backend back to the block's start and re-advances it
to that substep (:mod:`icrit.blockstep`), so that the events and their substeps are
those of substep-by-substep control.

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
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .backend import get_backend
from .blockstep import FrameMiss, FrameView
from .errors import EnergyBalanceError, IcritError, InputError
from .progress import Progress
from .results import ResultsWriter

#: Default of :attr:`Setup.energy_error_limit`: relative energy-balance error at which a run stops.
ENERGY_ERROR_LIMIT = 0.10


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
    #: Substeps per backend call (``0``: the backend's ``block_substeps``, 1 for most backends).
    block_substeps: int = 0
    #: Energy monitor: the run stops (:class:`~icrit.errors.EnergyBalanceError`) at the first
    #: record whose relative energy-balance error exceeds this (``None``: no monitor). The
    #: default 10 % follows explicit codes (ANSYS Explicit stops at 10 %).
    energy_error_limit: float | None = ENERGY_ERROR_LIMIT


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
        # What generated solver scripts name in their header (plain attributes, read if a backend cares).
        backend.case_name = self.case_name
        backend.case_hash = self.case_hash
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
            with writer:
                writer.set_attr("dt", dt)
                writer.set_attr("n_substeps_planned", n_steps)
                writer.write_mesh(problem.mesh)
                loop = _Loop(self, backend, writer, dt, n_steps, record_every)
                loop.run(self._block_size(backend))
                step, n_events, first_event, stop = loop.step, loop.n_events, loop.first_event, loop.stop
                wall = wallclock.perf_counter() - started
                summary = {"status": "complete", "n_substeps": step, "dt": dt, "t_end": backend.time,
                           "wall_time_s": wall, "n_events": n_events, "stopped_on_events": stop}
                if loop.monitor.limit is not None:
                    summary["energy_error_max"] = loop.monitor.worst
                if loop.blocks:
                    summary.update(n_blocks=loop.blocks, n_rollbacks=loop.rollbacks)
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

    def _block_size(self, backend) -> int:
        requested = int(self.setup.block_substeps or getattr(backend, "block_substeps", 1) or 1)
        if requested < 1:
            raise InputError("block_substeps", requested, "an integer >= 1")
        return requested

    def _record_values(self, backend, step) -> dict:
        energies = backend.energies()
        series = {}
        for rule in self.setup.rules:
            series.update(rule.series())
        for name, probe in self.setup.probes.items():
            series[f"probes/{name}"] = float(probe(backend))
        return dict(time=backend.time, step=step,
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
                # A rule may provide a field of its own (e.g. a damage map); else the backend's.
                provided = None
                for rule in self.setup.rules:
                    if provided is None and hasattr(rule, "snapshot_field"):
                        provided = rule.snapshot_field(name)
                fields[name] = provided if provided is not None else backend.cell_field(name)
        writer.snapshot(backend.time, fields)


class EnergyMonitor:
    """Stops a run whose energy balance goes wrong, naming the substep and the place.

    The balance is that of :func:`icrit.results.energy_balance_error`:
    ``|kinetic + strain + released + dissipated − initial − external|`` (``initial``: that sum
    less the external work, at t = 0)
    over ``max(external + initial, kinetic + strain)``. A backend that cannot book some
    term (NaN) is not judged. The place is the node moving fastest at that instant: an
    instability or a shock that the mesh cannot carry shows there first.
    """

    def __init__(self, limit: float | None):
        if limit is not None and not (limit > 0):
            raise InputError("numerics.energy_error_limit", limit, "a relative error > 0 (e.g. 0.1)")
        self.limit = limit
        self.initial = None
        #: Largest error seen so far.
        self.worst = 0.0

    def check(self, record: dict, backend) -> None:
        if self.limit is None:
            return
        e = record["energy"]
        total = e["kinetic"] + e["strain"] + e["released"] + e["dissipated"]
        if self.initial is None:             # the supply at t = 0 (see energy_balance_error)
            self.initial = total - e["external"]
            return
        scale = max(e["external"] + self.initial, e["kinetic"] + e["strain"])
        if not (math.isfinite(total) and math.isfinite(e["external"])) or scale <= 0:
            return
        error = abs(total - self.initial - e["external"]) / scale
        self.worst = max(self.worst, error)
        if error > self.limit:
            where = ""
            try:
                v = np.linalg.norm(backend.nodal_field("velocity"), axis=1)
                node = int(np.argmax(v))
                x, y = backend.problem.mesh.points[node]
                where = f"; fastest node {node} at ({x:.6g}, {y:.6g}) m, |v| = {v[node]:.4g} m/s"
            except (IcritError, AttributeError, NotImplementedError, ValueError):
                where = "; (the backend could not report velocities to name the place)"
            raise EnergyBalanceError(
                f"energy balance error {error:.3g} exceeds numerics.energy_error_limit = {self.limit:g} at "
                f"substep {record['step']} (t = {record['time']:.6g} s): kinetic {e['kinetic']:.4g} J, "
                f"strain {e['strain']:.4g} J, released {e['released']:.4g} J, dissipated {e['dissipated']:.4g} J, "
                f"external {e['external']:.4g} J, initial {self.initial:.4g} J{where}; the results up to "
                "here are kept (complete = false)", step=int(record["step"]), time=float(record["time"]))


class _Loop:
    """The stepping loop of one run: substep by substep, or in blocks with roll-back."""

    def __init__(self, orchestrator, backend, writer, dt, n_steps, record_every):
        self.o = orchestrator
        self.setup = orchestrator.setup
        self.backend = backend
        self.writer = writer
        self.dt = dt
        self.n_steps = n_steps
        self.record_every = record_every
        self.step = 0
        self.n_events = 0
        self.first_event = None
        self.stop = False
        self.blocks = 0
        self.rollbacks = 0
        self.snapshot_times = sorted(self.setup.snapshot_times)
        self.next_snapshot = 0
        self.monitor = EnergyMonitor(self.setup.energy_error_limit)

    # ------------------------------------------------------------------ shared
    def _add_events(self, events) -> None:
        for event in events:
            self.writer.add_event(event)
            if self.first_event is None or event.time < self.first_event.time:
                self.first_event = event
        self.n_events += len(events)

    def _record(self, backend, step) -> None:
        self._write(self.o._record_values(backend, step))

    def _write(self, record: dict) -> None:
        """Append one record to the results and let the energy monitor judge it."""
        self.writer.append(**record)
        self.monitor.check(record, self.backend)

    def _stop_reached(self, n_events) -> bool:
        limit = self.setup.stop_after_events
        return limit is not None and n_events >= limit

    def _is_record_step(self, step, stop) -> bool:
        return step % self.record_every == 0 or stop or step == self.n_steps

    def _snapshots(self) -> None:
        backend = self.backend
        while self.next_snapshot < len(self.snapshot_times) and \
                backend.time >= self.snapshot_times[self.next_snapshot] - 1e-12 * self.dt:
            self.o._snapshot(self.writer, backend)
            self.next_snapshot += 1

    def _steps_to_snapshot(self) -> int:
        """Substeps until the next snapshot is due (a block ends there)."""
        if self.next_snapshot >= len(self.snapshot_times):
            return self.n_steps
        due = math.ceil((self.snapshot_times[self.next_snapshot] - 1e-12 * self.dt) / self.dt - 1e-9)
        return max(1, due - self.step)

    def run(self, block: int) -> None:
        self._record(self.backend, 0)
        if self.snapshot_times and self.snapshot_times[0] <= 0.0:
            self.o._snapshot(self.writer, self.backend)
            self.next_snapshot = 1
        bar = Progress(self.n_steps, enabled=self.o.progress, label=self.o.case_name or "run")
        try:
            while self.step < self.n_steps and not self.stop:
                if block > 1 and getattr(self.backend, "last_frames", False) is not False:
                    if not self._block(min(block, self.n_steps - self.step, self._steps_to_snapshot())):
                        block = 1          # the rules need more than the frames hold
                else:
                    self._substep()
                bar.update(self.step)
        finally:
            bar.close()

    # ------------------------------------------------------------------ one substep
    def _substep(self) -> None:
        backend, rules = self.backend, self.setup.rules
        backend.advance(1)
        self.step += 1
        for rule in rules:
            self._add_events(rule.after_substep(backend, self.step))
        if self._stop_reached(self.n_events):
            self.stop = True
        if self._is_record_step(self.step, self.stop):
            self._record(backend, self.step)
        self._snapshots()

    # ------------------------------------------------------------------ one block
    def _block(self, n: int) -> bool:
        """Advance a block of ``n`` substeps; False if the rules read what the frames do not hold."""
        backend, rules = self.backend, self.setup.rules
        checkpoint = backend.checkpoint()
        rule_states = [rule.state() for rule in rules]
        backend.advance(n)
        frames = backend.last_frames
        view = FrameView(backend, frames)
        events, records = [], []
        n_events = self.n_events
        cut = None                      # (frame, index of the next rule to run) where the block ends early
        try:
            for k in range(frames.n):
                view.select(k)
                step = self.step + k + 1
                for i, rule in enumerate(rules):
                    found = rule.after_substep(view, step)
                    events.extend(found)
                    n_events += len(found)
                    if view.changes:
                        cut = (k, i + 1)
                        break
                if cut is None and self._stop_reached(n_events):
                    cut = (k, len(rules))
                if cut is not None:
                    break
                if self._is_record_step(step, False):
                    records.append(self.o._record_values(view, step))
        except FrameMiss:
            backend.restore(checkpoint)
            for rule, state in zip(rules, rule_states):
                rule.set_state(state)
            return False
        self.blocks += 1
        if cut is None:
            self._add_events(events)
            for record in records:
                self._write(record)
            self.step += frames.n
            self._snapshots()
            return True
        k, next_rule = cut
        if k < frames.n - 1:
            # Roll back to the substep of the event: from the frames when they hold the whole
            # state, else from the checkpoint with a rerun.
            self.rollbacks += 1
            if not backend.restore_frame(k):
                backend.restore(checkpoint)
                backend.advance(k + 1)
        view.apply_changes(backend)
        self.step += k + 1
        for rule in rules[next_rule:]:
            found = rule.after_substep(backend, self.step)
            events.extend(found)
            n_events += len(found)
        self._add_events(events)
        for record in records:
            self._write(record)
        if self._stop_reached(self.n_events):
            self.stop = True
        if self._is_record_step(self.step, self.stop):
            self._record(backend, self.step)
        self._snapshots()
        return True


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


def run_case(case, out, *, backend: str = "numpy", progress: bool = True, overwrite: bool = False,
             backend_options: dict | None = None) -> dict:
    """Build the set-up of a :class:`~icrit.case.Case` and run it into folder ``out``.

    ``backend_options`` are added to (and override) the set-up's own backend options.
    """
    from .setups import build_setup

    out = Path(out)
    if (out / "results.h5").exists() and not overwrite:
        raise InputError("--out", str(out), "a folder without results.h5 (or pass --overwrite)")
    setup = build_setup(case)
    if backend_options:
        setup.backend_options = {**setup.backend_options, **backend_options}
    numerics = case.data.get("numerics", {})
    if isinstance(numerics, dict) and "energy_error_limit" in numerics:
        from .case import get

        limit = get(case.data, "numerics.energy_error_limit", float, low=0.0)
        setup.energy_error_limit = limit if limit > 0 else None      # 0: no monitor
    orchestrator = Orchestrator(setup, backend, out, case_name=case.name, case_hash=case.hash,
                                parameters=case.data, progress=progress)
    return orchestrator.run(overwrite=overwrite)
