"""The orchestrator: the external-control loop of the method.

One substep at a time it advances the backend, lets each fracture rule read the
stresses back, update its incubation-time windows and release couple sets (or
kill elements, or advance a crack), hands the new constraints to the backend,
and records time series, events and snapshots in ``results.h5``.

A backend whose calls are expensive may advance in blocks of substeps
(``block_substeps > 1``, per-substep results in ``last_frames``): the rules then
replay each block substep by substep, and a topology change or the end of the
run inside a block rolls the backend back to the block's start and re-advances it
to that substep (:mod:`icrit.run.blockstep`), so that the events and their substeps are
those of substep-by-substep control.

:func:`icrit.tools.run.run_case` builds a case's :class:`Setup` and runs it through an
:class:`Orchestrator` with :class:`icrit.results.files.ResultsWriter` as the store; its
module shows a run from a case to a results folder.
"""

from __future__ import annotations

import contextlib
import math
import signal
import threading
import time as wallclock
import warnings
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from icrit.budget import MAX_HOURS, check_run_time
from icrit.errors import EnergyBalanceError, InputError, UnknownNameError
from icrit.model.problem import Problem
from icrit.rules.base import FractureRule
from icrit.rules.events import Event
from icrit.run import checkpoint as ckpt
from icrit.run.backend import get_backend
from icrit.run.blockstep import FrameMiss, FrameView
from icrit.run.clock import process_age_s
from icrit.run.energy_monitor import EnergyMonitor
from icrit.run.progress import Progress
from icrit.run.threads import single_threaded_blas

#: Records a run keeps by default (:attr:`Setup.record_every` = 0): enough for smooth plots, a few MB.
DEFAULT_RECORDS = 2000
#: Relative slack when counting substeps to a time (t/Δt that is an integer up to round-off is that integer).
STEP_COUNT_SLACK = 1e-9
#: A snapshot is due at the first substep within this fraction of Δt of its time (round-off of n·Δt).
SNAPSHOT_TIME_SLACK = 1e-12

#: Default of :attr:`Setup.energy_error_limit`: relative energy-balance error at which a run stops.
ENERGY_ERROR_LIMIT = 0.10


@dataclass
class Setup:
    """What a set-up builder (:mod:`icrit.setups`) hands to the orchestrator."""

    #: The problem for the backend.
    problem: Problem
    #: Fracture rules (:mod:`icrit.rules`).
    rules: list[FractureRule]
    #: End time in s.
    t_end: float
    #: Requested substep in s (``None``: safety factor × stability limit).
    dt: float | None = None
    #: Largest substep accuracy allows, in s (e.g. a fraction of τ); ``None``: no cap.
    dt_max: float | None = None
    #: Safety factor on the stability limit when ``dt`` is not given.
    safety: float = 0.9
    #: Record the time series every this many substeps (``0``: about :data:`DEFAULT_RECORDS` records).
    record_every: int = 0
    #: Snapshot times in s (fields written at the first substep at or after each).
    snapshot_times: tuple = ()
    #: Which fields the snapshots hold ("displacement", "velocity", "stress", "alive", "tie").
    snapshot_fields: tuple = ("displacement",)
    #: Stop once this many events have been recorded (``None``: run to ``t_end``).
    stop_after_events: int | None = None
    #: Named probes, each ``f(backend) -> float``, recorded as ``probes/<name>``.
    probes: dict = field(default_factory=dict)
    #: The containers (dicts, lists) of plain data that the probes and ``post`` fill as the run
    #: goes (e.g. values kept for the post figures), by name: saved in checkpoints and refilled
    #: in place when a run resumes (:mod:`icrit.run.checkpoint`); a probe that keeps data elsewhere
    #: would lose what it kept before the checkpoint.
    probe_state: dict = field(default_factory=dict)
    #: Backend options.
    backend_options: dict = field(default_factory=dict)
    #: The case key that asks for each optional backend feature the problem needs (feature ->
    #: key, e.g. ``{"contact": "contacts.impact"}``), named when a backend lacks it
    #: (:meth:`icrit.run.backend.Backend.refuse_unsupported`).
    feature_keys: dict = field(default_factory=dict)
    #: Figures computed from the finished run: ``f(summary) -> dict`` (added to the summary).
    post: Callable | None = None
    #: Substeps per backend call (``0``: the backend's ``block_substeps``, 1 for most backends).
    block_substeps: int = 0
    #: Energy monitor: the run stops (:class:`~icrit.errors.EnergyBalanceError`) at the first
    #: record whose relative energy-balance error exceeds this (``None``: no monitor). The
    #: default 10 % follows explicit codes (ANSYS Explicit stops at 10 %).
    energy_error_limit: float | None = ENERGY_ERROR_LIMIT
    #: Longest estimated run time in hours; a longer run is refused before it starts (:mod:`icrit.budget`).
    max_hours: float = MAX_HOURS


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
    _check_run_size(setup, backend, dt)
    return dt


def _stop_reason(exc: BaseException) -> str:
    """The last progress line's words for a run an exception ended."""
    if isinstance(exc, KeyboardInterrupt):
        return "interrupted (results kept, complete = false)"
    if isinstance(exc, EnergyBalanceError):
        return "stopped by the energy monitor (numerics.energy_error_limit; results kept, complete = false)"
    return f"failed: {type(exc).__name__}"


def _check_run_size(setup: Setup, backend, dt: float) -> None:
    """Refuse a run whose substeps cannot be counted or would take longer than ``setup.max_hours``."""
    if not (math.isfinite(dt) and dt > 0):
        raise InputError("time step", dt, "a finite substep > 0 s (check the material constants and mesh sizes)")
    if not (math.isfinite(setup.t_end) and setup.t_end > 0):
        raise InputError("end time", setup.t_end, "a finite time > 0 s (the case's time.* keys)")
    n_steps = math.ceil(setup.t_end / dt)
    check_run_time(backend.problem.mesh.n_cells, n_steps, backend.cell_steps_per_second,
                   backend.substep_overhead_s, setup.max_hours,
                   f"end time {setup.t_end:.4g} s in substeps of {dt:.4g} s on the {backend.name} backend")


class ResultsStore(Protocol):
    """What the loop writes its records into (:class:`icrit.results.files.ResultsWriter` is one).

    The run layer names only what it calls; the results layer, above it, provides the class.
    """

    @property
    def path(self) -> Path: ...

    @property
    def n_rows(self) -> int: ...

    @property
    def n_events(self) -> int: ...

    @property
    def n_snapshots(self) -> int: ...

    def __init__(self, path: Path, *, case: str, case_hash: str, backend: str, parameters: Mapping | None,
                 materials: Any, analysis: str, overwrite: bool = False) -> None: ...

    @classmethod
    def reopen(cls, path: Path, *, n_rows: int, n_events: int, n_snapshots: int) -> ResultsStore: ...

    def __enter__(self) -> ResultsStore: ...

    def __exit__(self, exc_type: Any, exc: Any, tb: Any) -> Any: ...

    def append(self, *, time: float, step: int, energy: Mapping | None = None,
               series: Mapping | None = None) -> None: ...

    def add_event(self, event: Any = None, /, **columns: Any) -> None: ...

    def add_events(self, events: Any) -> None: ...

    def snapshot(self, time: float, fields: Mapping, components: Mapping | None = None) -> None: ...

    def write_mesh(self, mesh: Any) -> None: ...

    def set_attr(self, key: str, value: Any) -> None: ...

    def flush(self) -> None: ...


class Orchestrator:
    """Runs one set-up on one backend and writes the results folder through ``store``
    (a :class:`ResultsStore` class, e.g. :class:`icrit.results.files.ResultsWriter`)."""

    def __init__(self, setup: Setup, backend_name: str, out: Path, *, store: type[ResultsStore],
                 case_name: str = "", case_hash: str = "", parameters: dict | None = None, progress: bool = True):
        self.setup = setup
        self.store = store
        self.backend_name = backend_name
        self.out = Path(out)
        self.case_name = case_name
        self.case_hash = case_hash
        self.parameters = parameters or {}
        self.progress = progress

    def run(self, overwrite: bool = False, resume: bool = False) -> dict:
        """Run the set-up into the results folder and return the summary.

        Parameters
        ----------
        overwrite : bool
            Replace the results (and the checkpoint) of an earlier run in the folder.
        resume : bool
            Continue the interrupted or killed run in the folder from its last checkpoint
            (:mod:`icrit.run.checkpoint`) instead of starting a new one; refused with a
            :class:`~icrit.run.checkpoint.CheckpointError` naming why when that run is complete,
            kept no checkpoint, or is of another case, backend or icrit.

        While the run steps it writes a checkpoint every ``output.checkpoint_every`` s of wall
        time (default 60; 0: at every record) when its backend can resume, and SIGINT or
        SIGTERM end it at the end of the substep it is in, after a last checkpoint (a second
        signal stops it at once). A run that completes removes its checkpoint. BLAS runs on one
        thread meanwhile (:mod:`icrit.run.threads`).
        """
        with single_threaded_blas():
            return self._run(overwrite, resume)

    def _run(self, overwrite: bool, resume: bool) -> dict:
        setup = self.setup
        problem = setup.problem
        if resume and overwrite:
            raise InputError("--resume", "with --overwrite", "one of the two: --resume continues the run in the "
                             "folder, --overwrite replaces it")
        every = ckpt.checkpoint_every(self.parameters)
        self.out.mkdir(parents=True, exist_ok=True)
        backend_cls = get_backend(self.backend_name)
        backend = backend_cls(problem, self.out / "backend", setup.backend_options, case_name=self.case_name,
                              case_hash=self.case_hash)
        with backend:
            refusal = backend.resume_refusal()
            saved_meta = None
            if resume:
                # Checked before the backend starts: a backend or folder that cannot resume fails at once.
                if refusal:
                    raise ckpt.CheckpointError(f"--resume: backend {self.backend_name!r} cannot resume a run: "
                                               f"{refusal}")
                saved_meta = ckpt.open_for_resume(self.out, case=self.case_name, case_hash=self.case_hash,
                                                  backend=self.backend_name, backend_options=setup.backend_options)
            dt = choose_dt(setup, backend)
            n_steps = max(1, int(math.ceil(setup.t_end / dt - STEP_COUNT_SLACK)))
            record_every = setup.record_every or max(1, n_steps // DEFAULT_RECORDS)
            if saved_meta is not None:
                ckpt.check_same_setup(saved_meta, dt=dt, n_steps=n_steps, record_every=record_every)
            backend.start(dt)
            for rule in setup.rules:
                rule.attach(backend, problem, dt)
            checkpoints = None if refusal else ckpt.Checkpoints(self.out, every, ckpt.run_meta(
                case=self.case_name, case_hash=self.case_hash, backend=self.backend_name,
                backend_options=setup.backend_options, dt=dt, n_steps=n_steps, record_every=record_every))
            if saved_meta is None:
                writer = self.store(self.out / "results.h5", case=self.case_name, case_hash=self.case_hash,
                                       backend=self.backend_name, parameters=self.parameters,
                                       materials=problem.materials, analysis=problem.analysis, overwrite=overwrite)
                # The writer took the folder: a checkpoint left there belongs to the results it replaced.
                ckpt.remove_checkpoint(self.out)
            else:
                meta, saved = ckpt.read_checkpoint(self.out)
                writer = self.store.reopen(self.out / "results.h5", n_rows=meta["n_rows"],
                                              n_events=meta["n_events"], n_snapshots=meta["n_snapshots"])
            started = wallclock.perf_counter()
            with writer:
                loop = _Loop(self, backend, writer, dt, n_steps, record_every, checkpoints)
                if saved_meta is None:
                    writer.set_attr("dt", dt)
                    writer.set_attr("n_substeps_planned", n_steps)
                    writer.set_attr("threads", backend.kernel_threads())
                    writer.write_mesh(problem.mesh)
                else:
                    # Rules after the backend: a rule's state may refer to the backend's topology.
                    backend.restore(saved["backend"])
                    for rule, state in zip(setup.rules, saved["rules"], strict=True):
                        rule.set_state(state)
                    ckpt.refill(setup.probe_state, saved["probe_state"])
                    loop.set_state(saved["loop"])
                    loop.resumes.append(loop.step)
                    writer.set_attr("resumed_at_steps", loop.resumes)
                # Start-up: from the process's start to here, the first substep (imports, kernels, meshing).
                startup = process_age_s()
                loop.run(self._block_size(backend), resumed=saved_meta is not None)
                step, n_events, first_event, stop = loop.step, loop.n_events, loop.first_event, loop.stop
                # Wall time of the whole run: the sessions before a resume count too.
                wall = loop.wall_before + wallclock.perf_counter() - started
                summary = {"status": "complete", "n_substeps": step, "dt": dt, "t_end": backend.time,
                           "wall_time_s": wall, "startup_s": startup, "n_events": n_events,
                           "stopped_on_events": stop}
                if loop.monitor.limit is not None:
                    summary["energy_error_max"] = loop.monitor.worst
                if loop.blocks:
                    summary.update(n_blocks=loop.blocks, n_rollbacks=loop.rollbacks)
                if first_event is not None:
                    summary.update(first_event_time=first_event.time, first_event_x=first_event.x,
                                   first_event_y=first_event.y, first_event_kind=first_event.kind)
                    if problem.dim == 3:
                        summary["first_event_z"] = first_event.z
                for rule in setup.rules:
                    summary.update(rule.summary())
                writer.set_attr("n_substeps", step)
                writer.set_attr("wall_time_s", wall)
                if checkpoints is not None and checkpoints.written:
                    writer.set_attr("checkpoints_written", checkpoints.written)
                    writer.set_attr("checkpoint_bytes", checkpoints.last_size)
                    writer.set_attr("checkpoint_write_s", checkpoints.write_time)
                if setup.post is not None:
                    summary.update(setup.post(summary))
                writer.set_attr("summary", _json(summary))
        if checkpoints is not None:
            ckpt.remove_checkpoint(self.out)      # the run is complete: nothing left to resume
        return summary

    def _block_size(self, backend) -> int:
        requested = int(self.setup.block_substeps or backend.block_substeps)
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
                            "dissipated": energies.dissipated, "conserved": energies.conserved},
                    series=series)

    def _snapshot(self, writer, backend):
        fields = {}
        for name in self.setup.snapshot_fields:
            if name in ("displacement", "velocity", "acceleration"):
                fields[name] = backend.nodal_field(name)
            elif name in ("alive", "tie"):
                rule_state = None
                for rule in self.setup.rules:
                    alive, couples = rule.alive_cells(), rule.couple_sets()
                    if name == "alive" and alive is not None:
                        rule_state = alive.astype(np.int8)
                    if name == "tie" and couples is not None:
                        rule_state = couples.tie
                if rule_state is not None:
                    fields[name] = rule_state
            else:
                # A rule may provide a field of its own (e.g. a damage map); else the backend's.
                provided = None
                for rule in self.setup.rules:
                    if provided is None and name in rule.snapshot_fields:
                        provided = rule.snapshot_field(name)
                fields[name] = provided if provided is not None else backend.cell_field(name)
        writer.snapshot(backend.time, fields)


class _Loop:
    """The stepping loop of one run: substep by substep, or in blocks with roll-back.

    With ``checkpoints`` (an :class:`icrit.run.checkpoint.Checkpoints`) it writes a checkpoint
    at a record step once the cadence has elapsed (after a whole block when stepping in
    blocks), and, SIGINT or SIGTERM arriving while it steps, one more at the end of the
    substep in progress before it stops (:class:`~icrit.run.checkpoint.RunInterrupted`).
    """

    def __init__(self, orchestrator, backend, writer, dt, n_steps, record_every, checkpoints=None) -> None:
        self.o = orchestrator
        self.setup = orchestrator.setup
        self.backend = backend
        self.writer = writer
        self.dt = dt
        self.n_steps = n_steps
        self.record_every = record_every
        self.step = 0
        self.n_events = 0
        self.first_event: Event | None = None
        self.stop = False
        self.blocks = 0
        self.rollbacks = 0
        self.snapshot_times = sorted(self.setup.snapshot_times)
        self.next_snapshot = 0
        self.monitor = EnergyMonitor(self.setup.energy_error_limit)
        self.checkpoints: ckpt.Checkpoints | None = checkpoints
        #: Substeps per backend call (falls to 1 for good once the rules need more than frames).
        self.block = 1
        #: Wall time of the sessions before this one (a resumed run), in s.
        self.wall_before = 0.0
        #: Substeps at which the run was resumed.
        self.resumes: list = []
        self._started = wallclock.perf_counter()
        self._interrupt: int | None = None   # the signal that asks the loop to stop, once one came

    # ------------------------------------------------------------------ checkpoints
    def state(self) -> dict:
        """The loop's counters, for a checkpoint (the writer's counts go into its meta)."""
        return {"step": self.step, "n_events": self.n_events, "first_event": self.first_event, "stop": self.stop,
                "blocks": self.blocks, "rollbacks": self.rollbacks, "next_snapshot": self.next_snapshot,
                "block": self.block, "resumes": list(self.resumes),
                # The monitor keeps plain data (limit, initial supply, worst errors, booked terms).
                "monitor": dict(vars(self.monitor)),
                "wall_time_s": self.wall_before + wallclock.perf_counter() - self._started}

    def set_state(self, state: dict) -> None:
        """Return to the counters of :meth:`state` (a resumed run)."""
        for name in ("step", "n_events", "first_event", "stop", "blocks", "rollbacks", "next_snapshot", "block"):
            setattr(self, name, state[name])
        self.resumes = list(state["resumes"])
        vars(self.monitor).update(state["monitor"])
        self.wall_before = state["wall_time_s"]
        self._started = wallclock.perf_counter()

    def _checkpoint(self) -> None:
        """Write a checkpoint of the run as it stands after a whole substep (or block), if the
        run keeps them."""
        checkpoints = self.checkpoints
        if checkpoints is None:
            return
        # The results must hold every record the checkpoint counts before it replaces the last one.
        self.writer.flush()
        rules = self.setup.rules
        state = {"loop": self.state(), "backend": self.backend.checkpoint(), "rules": [rule.state() for rule in rules],
                 "probe_state": dict(self.setup.probe_state)}
        try:
            checkpoints.write(state, sync=(self.writer.path,), step=self.step, time=self.backend.time,
                              n_rows=self.writer.n_rows, n_events=self.writer.n_events,
                              n_snapshots=self.writer.n_snapshots)
        except (ckpt.CheckpointError, OSError) as exc:
            # The run matters more than being able to resume it: it goes on without checkpoints.
            warnings.warn(f"checkpoint not written ({exc}); the run goes on without checkpoints", RuntimeWarning,
                          stacklevel=2)
            self.checkpoints = None

    def _after_record(self) -> None:
        if self.checkpoints is not None and self.checkpoints.due():
            self._checkpoint()

    @contextlib.contextmanager
    def _graceful_signals(self):
        """SIGINT and SIGTERM end the loop at the end of a substep (a second one stops it at once).

        Only with checkpoints (the stop is there to write the last one) and in the main thread,
        where Python delivers signals.
        """
        if self.checkpoints is None or threading.current_thread() is not threading.main_thread():
            yield
            return

        def handler(signum, frame):
            if self._interrupt is not None:
                raise ckpt.RunInterrupted(signum, self.step)
            self._interrupt = signum

        previous = {sig: signal.signal(sig, handler) for sig in (signal.SIGINT, signal.SIGTERM)}
        try:
            yield
        finally:
            for sig, old in previous.items():
                # None: a handler not set from Python; the default is the closest one can put back.
                signal.signal(sig, old if old is not None else signal.SIG_DFL)

    def _stop_on_signal(self, signum: int) -> None:
        if self.checkpoints is not None:
            self._checkpoint()
        raise ckpt.RunInterrupted(signum, self.step)

    # ------------------------------------------------------------------ shared
    def _add_events(self, events) -> None:
        self.writer.add_events(events)
        for event in events:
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
                backend.time >= self.snapshot_times[self.next_snapshot] - SNAPSHOT_TIME_SLACK * self.dt:
            self.o._snapshot(self.writer, backend)
            self.next_snapshot += 1

    def _steps_to_snapshot(self) -> int:
        """Substeps until the next snapshot is due (a block ends there)."""
        if self.next_snapshot >= len(self.snapshot_times):
            return self.n_steps
        due = math.ceil((self.snapshot_times[self.next_snapshot] - SNAPSHOT_TIME_SLACK * self.dt) / self.dt
                        - STEP_COUNT_SLACK)
        return max(1, due - self.step)

    def run(self, block: int, resumed: bool = False) -> None:
        """Step to the end; ``resumed``: from the state :meth:`set_state` restored (whose block size counts)."""
        if not resumed:
            self.block = block
            self._record(self.backend, 0)
            if self.snapshot_times and self.snapshot_times[0] <= 0.0:
                self.o._snapshot(self.writer, self.backend)
                self.next_snapshot = 1
            self._after_record()
        bar = Progress(self.n_steps, enabled=self.o.progress, label=self.o.case_name or "run")
        reason = "stopped"
        try:
            with self._graceful_signals():
                while self.step < self.n_steps and not self.stop:
                    if self.block > 1 and self.backend.records_frames:
                        if not self._block(min(self.block, self.n_steps - self.step, self._steps_to_snapshot())):
                            self.block = 1          # the rules need more than the frames hold
                    else:
                        self._substep()
                    bar.update(self.step, time=self.backend.time)
                    if self._interrupt is not None:
                        self._stop_on_signal(self._interrupt)
            reason = (f"stopped on events: {self.n_events} reached time.stop_after_events = "
                      f"{self.setup.stop_after_events}" if self.stop
                      else f"end time reached (t = {self.backend.time:.4g} s)")
        except BaseException as exc:
            reason = _stop_reason(exc)
            raise
        finally:
            bar.close(reason)

    # ------------------------------------------------------------------ one substep
    def _substep(self) -> None:
        backend, rules = self.backend, self.setup.rules
        backend.advance(1)
        self.step += 1
        for rule in rules:
            self._add_events(rule.after_substep(backend, self.step))
        if self._stop_reached(self.n_events):
            self.stop = True
        recorded = self._is_record_step(self.step, self.stop)
        if recorded:
            self._record(backend, self.step)
        self._snapshots()
        if recorded:
            self._after_record()        # the clock is read at record steps only: nothing per substep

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
            for rule, state in zip(rules, rule_states, strict=True):
                rule.set_state(state)
            return False
        self.blocks += 1
        if cut is None:
            self._add_events(events)
            for record in records:
                self._write(record)
            self.step += frames.n
            self._snapshots()
            self._after_record()        # a block boundary: the state is whole there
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
        self._after_record()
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


#: Fields every run can snapshot: the backend's nodal fields and the rules' topology.
NODAL_FIELDS = ("displacement", "velocity", "acceleration")
TOPOLOGY_FIELDS = ("alive", "tie")


def check_snapshot_fields(setup: Setup, backend_cls) -> None:
    """Refuse snapshot fields nobody can provide, before the run starts (names the valid ones)."""
    valid = set(NODAL_FIELDS) | set(TOPOLOGY_FIELDS) | set(backend_cls.cell_fields)
    for rule in setup.rules:
        valid |= set(rule.snapshot_fields)
    for name in setup.snapshot_fields:
        if name not in valid:
            raise UnknownNameError("output.fields entry", name, valid)


class Terminated(ckpt.RunInterrupted):
    """SIGTERM arrived outside the stepping loop (while the run is set up): the run ends as after
    Ctrl-C (results kept, status ``interrupted``; the command exits 143)."""


@contextlib.contextmanager
def sigterm_as_interrupt():
    """While inside, SIGTERM raises :class:`Terminated` (only in the main thread, where signals go)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum, frame):
        raise Terminated(signum)

    previous = signal.signal(signal.SIGTERM, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)
