"""Resuming a run from its checkpoint: the results equal an uninterrupted run's bit for bit.

Each run is made twice: once straight through, once interrupted and resumed
(``run_case(..., resume=True)`` or ``icrit run ... --resume``); every dataset of the two
results files, the event ledger, the snapshots and the summary figures (wall time aside)
must be identical. Interruptions: Ctrl-C as an exception in the middle of a record (the last
periodic checkpoint counts), SIGINT delivered to the run (it stops after the substep and
writes a checkpoint there), SIGTERM and SIGKILL to an ``icrit run`` process.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import h5py
import numpy as np
import pytest
from click.testing import CliRunner

from icrit.cli import main
from icrit.errors import InputError
from icrit.model.case import load_case
from icrit.run import checkpoint as ckpt
from icrit.run.orchestrator import Orchestrator
from icrit.tools.run import run_case

#: Root attributes that differ between two runs of the same case (wall clock, resume bookkeeping).
CLOCK_ATTRS = {"started", "finished", "wall_time_s", "summary", "resumed_at_steps", "checkpoints_written",
               "checkpoint_bytes", "checkpoint_write_s"}

#: Small cases: a bar under a stress ramp (criterion (5) detections, energy monitor on), the
#: flyer plate (interface separations and couple-set releases), Freund's crack advancing by d
#: (form-(3) windows restarted at every tip advance), the SMART-1 crater and a plate perforated
#: by a cylinder (contact, kills). The monitor is off but for the first: its limit is not what
#: these tests are about. ``output.checkpoint_every = 0``: a checkpoint at every record.
CASES = {
    "strength-rate": ("strength-rate", ["study.resolution=60", "output.checkpoint_every=0"]),
    "spall": ("spall", ["mesh.columns.target=60", "mesh.columns.flyer=20", "mesh.ny=2", "output.checkpoint_every=0",
                        "numerics.energy_error_limit=0"]),
    "freund": ("freund", ["fracture.tip.advance=true", "study.size=0.004", "loads.face.history.amplitude=250e6",
                          "output.snapshots=3",
                          "output.fields=['displacement', 'velocity']", "output.checkpoint_every=0",
                          "numerics.energy_error_limit=0"]),
    # Contact pass, element kills and couple-set releases; probes that keep data for the figures.
    # Their states are large: only the checkpoint a signal asks for (a cadence no run reaches).
    "crater": ("smart1-crater", ["mesh.fracture_radius=2.0", "mesh.fracture_depth=1.5", "time.end=3.0e-4",
                                 "output.checkpoint_every=1000", "numerics.energy_error_limit=0"]),
    "ballistic": ("pmma-ballistic", ["mesh.thickness=4e-3", "output.snapshots=0", "mesh.radius=20e-3",
                                     "loads.impact.value=[0.0, -300.0]", "output.checkpoint_every=1000",
                                     "numerics.energy_error_limit=0"]),
}


def _case(name, *extra):
    case, overrides = CASES[name]
    return load_case(case, overrides + list(extra))


def _contents(folder: Path):
    """Every dataset (as arrays), the root attributes but the clock's, and the summary but its wall time."""
    data = {}
    with h5py.File(folder / "results.h5", "r") as f:
        def visit(name, obj):
            if isinstance(obj, h5py.Dataset):
                data[name] = obj.asstr()[()] if h5py.check_string_dtype(obj.dtype) else obj[()]

        f.visititems(visit)
        attrs = {key: f.attrs[key] for key in f.attrs if key not in CLOCK_ATTRS}
        summary = json.loads(f.attrs["summary"])
    summary.pop("wall_time_s")
    summary.pop("startup_s")         # the clock of the process that ran it
    return data, attrs, summary


def assert_same_results(a: Path, b: Path) -> None:
    data_a, attrs_a, summary_a = _contents(a)
    data_b, attrs_b, summary_b = _contents(b)
    assert sorted(data_a) == sorted(data_b)
    for name, values in data_a.items():
        other = data_b[name]
        assert values.dtype == other.dtype and values.shape == other.shape, name
        assert np.array_equal(values, other, equal_nan=values.dtype.kind == "f"), f"{name} differs"
    assert attrs_a.keys() == attrs_b.keys()
    for key, value in attrs_a.items():
        assert np.array_equal(np.asarray(value), np.asarray(attrs_b[key])), key
    assert json.dumps(summary_a, sort_keys=True) == json.dumps(summary_b, sort_keys=True)


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory):
    """The straight-through run of each case, made once."""
    done = {}

    def get(name):
        if name not in done:
            out = tmp_path_factory.mktemp("straight") / name
            run_case(_case(name), out, progress=False)
            done[name] = out
        return done[name]

    return get


def _interrupt_at(monkeypatch, step: int, how: str) -> None:
    """Interrupt the next run at the first record at or after ``step``: ``"raise"`` Ctrl-C in the
    middle of the record, ``"signal"`` SIGINT to this process (the run ends the substep)."""
    original = Orchestrator._record_values
    fired = []

    def record_values(self, backend, at):
        if at >= step and not fired:
            fired.append(at)
            if how == "raise":
                raise KeyboardInterrupt
            os.kill(os.getpid(), signal.SIGINT)
        return original(self, backend, at)

    monkeypatch.setattr(Orchestrator, "_record_values", record_values)


@pytest.mark.parametrize("name, step, how", [
    ("strength-rate", 90, "raise"),
    # Between the interface opening (46) and the spall releases (95): 6.5 s, run with -m long (the
    # spall at 100 is its fast sibling).
    pytest.param("spall", 70, "raise", marks=pytest.mark.long),
    ("spall", 100, "signal"),        # after them: the split couple sets are restored
    ("freund", 100, "signal"),       # between two tip advances (68 and 122), after the first snapshot
    ("crater", 60, "signal"),
    ("ballistic", 200, "signal"),
])
def test_interrupted_and_resumed_run_equals_the_uninterrupted_one(tmp_path, monkeypatch, uninterrupted, name, step,
                                                                  how):
    reference = uninterrupted(name)
    out = tmp_path / "run"
    _interrupt_at(monkeypatch, step, how)
    with pytest.raises(KeyboardInterrupt) as info:
        run_case(_case(name), out, progress=False)
    monkeypatch.undo()
    with h5py.File(out / "results.h5", "r") as f:
        assert f.attrs["status"] == "interrupted"
    meta = ckpt.checkpoint_info(out)
    if how == "signal":
        # The run stopped after the substep the signal came in, and checkpointed exactly there.
        assert isinstance(info.value, ckpt.RunInterrupted) and meta["step"] == info.value.step >= step
    else:
        assert meta["step"] < step                 # the last checkpoint before the interrupted record
    assert 0 < meta["step"] < json.loads(h5py.File(reference / "results.h5", "r").attrs["summary"])["n_substeps"]

    summary = run_case(_case(name), out, progress=False, resume=True)
    assert summary["status"] == "complete"
    assert_same_results(reference, out)
    assert not (out / ckpt.CHECKPOINT_FILE).exists()          # a complete run leaves no checkpoint
    with h5py.File(out / "results.h5", "r") as f:
        assert list(f.attrs["resumed_at_steps"]) == [meta["step"]]
    if name == "freund":
        assert summary["tip_advances"] > 0
    if name == "spall":
        assert summary["spalled"] and summary["n_events"] > 3


def test_resumed_twice(tmp_path, monkeypatch, uninterrupted):
    reference = uninterrupted("spall")
    out = tmp_path / "run"
    for step in (30, 100):
        _interrupt_at(monkeypatch, step, "signal")
        with pytest.raises(KeyboardInterrupt):
            run_case(_case("spall"), out, progress=False, resume=step != 30)
        monkeypatch.undo()
    run_case(_case("spall"), out, progress=False, resume=True)
    assert_same_results(reference, out)
    with h5py.File(out / "results.h5", "r") as f:
        assert len(f.attrs["resumed_at_steps"]) == 2


# ------------------------------------------------------------------ processes killed for real
def _icrit() -> list:
    return [str(Path(sys.executable).parent / "icrit")]


def _start(out: Path, name: str) -> subprocess.Popen:
    case, overrides = CASES[name]
    args = _icrit() + ["run", case, "--out", str(out), "--quiet"]
    for item in overrides:
        args += ["--set", item]
    return subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            # A test run in the background inherits SIGINT ignored: the default back.
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))


def _wait_for_checkpoint(proc: subprocess.Popen, out: Path, step: int, timeout: float = 120.0) -> int:
    """Poll until the run's checkpoint is at ``step`` or later; its step."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        try:
            at = ckpt.checkpoint_info(out)["step"]
        except (FileNotFoundError, ckpt.CheckpointError):
            at = -1
        if at >= step:
            return at
        if proc.poll() is not None:
            pytest.fail(f"the run ended before its checkpoint reached substep {step}: {proc.communicate()[1]}")
        time.sleep(0.01)
    proc.kill()
    pytest.fail(f"no checkpoint at substep {step} within {timeout} s")


@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGTERM])
def test_process_killed_then_resumed_from_the_command_line(tmp_path, uninterrupted, sig):
    reference = uninterrupted("strength-rate")
    out = tmp_path / "run"
    proc = _start(out, "strength-rate")
    _wait_for_checkpoint(proc, out, 40)
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=60)
    if sig == signal.SIGKILL:
        assert proc.returncode == -signal.SIGKILL
    else:
        # SIGTERM: the run ends its substep, checkpoints and closes the file as after Ctrl-C.
        assert proc.returncode == 128 + signal.SIGTERM, err
        assert "--resume" in err
        with h5py.File(out / "results.h5", "r") as f:
            assert f.attrs["status"] == "interrupted"
    at = ckpt.checkpoint_info(out)["step"]
    case, overrides = CASES["strength-rate"]
    args = ["run", case, "--out", str(out), "--quiet", "--resume"] + [a for item in overrides for a in ("--set", item)]
    result = CliRunner().invoke(main, args, catch_exceptions=False)
    assert result.exit_code == 0, result.output
    assert "complete" in result.output
    assert_same_results(reference, out)
    with h5py.File(out / "results.h5", "r") as f:
        assert list(f.attrs["resumed_at_steps"]) == [at]


# ------------------------------------------------------------------ refusals
def _resume(out: Path, name: str = "strength-rate", *extra: str):
    case, overrides = CASES[name]
    args = ["run", case, "--out", str(out), "--quiet", "--resume"]
    for item in overrides + list(extra):
        args += ["--set", item]
    return CliRunner().invoke(main, args)


def test_resume_of_a_complete_run_is_refused(uninterrupted):
    result = _resume(uninterrupted("strength-rate"))
    assert result.exit_code != 0 and "is complete" in result.output and "nothing to resume" in result.output


def test_resume_without_results_or_checkpoint_is_refused(tmp_path, monkeypatch):
    result = _resume(tmp_path / "empty")
    assert result.exit_code != 0 and "holds no results.h5" in result.output
    # Interrupted before any checkpoint: a cadence no run reaches, Ctrl-C in the middle of a record.
    out = tmp_path / "early"
    _interrupt_at(monkeypatch, 20, "raise")
    with pytest.raises(KeyboardInterrupt):
        run_case(_case("strength-rate", "output.checkpoint_every=1000"), out, progress=False)
    monkeypatch.undo()
    result = _resume(out, "strength-rate", "output.checkpoint_every=1000")
    assert result.exit_code != 0 and "holds no checkpoint.npz" in result.output


@pytest.fixture
def interrupted(tmp_path, monkeypatch):
    """A strength-rate run stopped by SIGINT at substep 30 (so holding a checkpoint)."""
    out = tmp_path / "cut"
    _interrupt_at(monkeypatch, 30, "signal")
    with pytest.raises(KeyboardInterrupt):
        run_case(_case("strength-rate"), out, progress=False)
    monkeypatch.undo()
    return out


def test_resume_of_another_case_or_backend_is_refused(interrupted):
    before = (interrupted / "results.h5").read_bytes()
    other = _resume(interrupted, "strength-rate", "study.rate=2e13")
    assert other.exit_code != 0 and "of another run" in other.output and "hash" in other.output
    case, overrides = CASES["strength-rate"]
    options = CliRunner().invoke(main, ["run", case, "--out", str(interrupted), "--quiet", "--resume",
                                        "--option", "skip_dormant=false"]
                                 + [a for item in overrides for a in ("--set", item)])
    assert options.exit_code != 0 and "backend options" in options.output
    both = CliRunner().invoke(main, ["run", case, "--out", str(interrupted), "--quiet", "--resume", "--overwrite"]
                              + [a for item in overrides for a in ("--set", item)])
    assert both.exit_code != 0 and "one of the two" in both.output
    # Nothing was touched: the run can still be resumed.
    assert (interrupted / "results.h5").read_bytes() == before
    assert _resume(interrupted).exit_code == 0


def test_a_backend_that_cannot_resume_keeps_no_checkpoints_and_refuses(tmp_path, monkeypatch):
    from icrit.run.backend import get_backend

    monkeypatch.setattr(get_backend("numpy"), "resume_refusal", lambda self: "its state lives in a solver process")
    out = tmp_path / "run"
    _interrupt_at(monkeypatch, 30, "raise")
    with pytest.raises(KeyboardInterrupt):
        run_case(_case("strength-rate"), out, progress=False)
    assert not (out / ckpt.CHECKPOINT_FILE).exists()
    result = _resume(out)
    assert result.exit_code != 0
    assert "backend 'numpy' cannot resume a run: its state lives in a solver process" in result.output


@pytest.mark.parametrize("backend, name, step", [
    pytest.param("freefem", "spall", 100, marks=pytest.mark.long),        # ~7 s; GetDP's below is the fast one
    ("getdp", "strength-rate", 90)])
def test_external_backends_resume(tmp_path, monkeypatch, request, backend, name, step):
    # FreeFEM steps in rounds of 8 substeps and GetDP in launches: a signal stops the run at the end
    # of a round (or launch), where the checkpoint is taken; a new solver session restores it.
    request.getfixturevalue(backend)                # skips (or fails, in CI) without the solver
    reference = tmp_path / "straight"
    run_case(_case(name), reference, progress=False, backend=backend)
    out = tmp_path / "run"
    _interrupt_at(monkeypatch, step, "signal")
    with pytest.raises(ckpt.RunInterrupted):
        run_case(_case(name), out, progress=False, backend=backend)
    monkeypatch.undo()
    assert 0 < ckpt.checkpoint_info(out)["step"]
    run_case(_case(name), out, progress=False, backend=backend, resume=True)
    assert_same_results(reference, out)


# ------------------------------------------------------------------ the pieces
def test_checkpoint_write_is_atomic(tmp_path, monkeypatch):
    ckpt.write_checkpoint(tmp_path, {"step": 1}, {"u": np.ones(4)})

    def broken_savez(f, **entries):
        f.write(b"PK\x03\x04 half a checkpoint")
        raise OSError("disk full")

    monkeypatch.setattr(np, "savez", broken_savez)
    with pytest.raises(OSError):
        ckpt.write_checkpoint(tmp_path, {"step": 2}, {"u": np.zeros(4)})
    monkeypatch.undo()
    # The previous checkpoint is whole; the half-written one stayed under the temporary name.
    meta, state = ckpt.read_checkpoint(tmp_path)
    assert meta == {"step": 1} and state["u"].tolist() == [1.0] * 4
    assert (tmp_path / ckpt.TEMPORARY_FILE).exists()
    ckpt.remove_checkpoint(tmp_path)
    assert not any(tmp_path.iterdir())


def test_state_tree_round_trip_and_refusals(tmp_path):
    from icrit.criterion.window import IncubationWindow
    from icrit.rules.events import Event

    window = IncubationWindow(5, tau=1e-6, dt=1e-7, sparse=True)
    window.push(np.array([0.0, 1.0, 0.0, 2.0, 0.0]))
    state = {"window": window.state(), "event": Event(1e-6, 3, 0.5, 0.0, "x", "release", 1.0, 0.9, 7, energy=0.25),
             "records": {0.25: [1.5, np.float32(2.5)], (1, 2): None}, "flags": np.array([True, False]),
             "nan": float("nan"), "empty": np.zeros((0, 3))}
    ckpt.write_checkpoint(tmp_path, {}, state)
    _, back = ckpt.read_checkpoint(tmp_path)
    assert back["event"] == state["event"]
    restored = IncubationWindow(5, tau=1e-6, dt=1e-7, sparse=True)
    restored.set_state(back["window"])
    assert np.array_equal(restored.value, window.value)
    assert back["records"][0.25][1] == np.float32(2.5) and type(back["records"][0.25][1]) is np.float32
    assert back["records"][(1, 2)] is None and back["flags"].dtype == bool and back["empty"].shape == (0, 3)
    assert np.isnan(back["nan"])
    with pytest.raises(ckpt.CheckpointError, match=r"state\['probe'\]"):
        ckpt.write_checkpoint(tmp_path, {}, {"probe": lambda backend: 0.0})
    assert ckpt.read_checkpoint(tmp_path)[1]["event"] == state["event"]       # the refused one wrote nothing


def test_cadence_key():
    assert ckpt.checkpoint_every({}) == ckpt.DEFAULT_EVERY == 60.0
    assert ckpt.checkpoint_every({"output": {"checkpoint_every": 2}}) == 2.0
    with pytest.raises(InputError, match="output.checkpoint_every"):
        ckpt.checkpoint_every({"output": {"checkpoint_every": -1.0}})


def test_results_writer_reopen_cuts_back_to_the_checkpoint(tmp_path):
    from icrit.model.materials import get_material
    from icrit.model.mesh import rectangle
    from icrit.results.files import ResultsWriter, read_results

    mesh = rectangle(1.0, 1.0, 2, 2)

    def write(w, start, stop):
        for i in range(start, stop):
            w.append(time=i * 1e-7, step=i, energy={"kinetic": float(i), "strain": 0.0, "external": 0.0},
                     series={"probes/p": 2.0 * i, **({"crack/length": 0.1 * i} if i >= 6 else {})})
            if i % 3 == 0:
                w.add_event(time=i * 1e-7, step=i, x=0.0, y=0.0, direction="y", kind="release", index=i)
            if i % 4 == 0:
                w.snapshot(i * 1e-7, {"displacement": np.full((9, 2), float(i))})

    def new(path):
        return ResultsWriter(path, case="c", case_hash="", backend="numpy", parameters={},
                             materials=[get_material("basalt")], analysis="plane_strain")

    with new(tmp_path / "straight") as w:
        w.write_mesh(mesh)
        write(w, 0, 12)
    w = new(tmp_path / "cut")
    w.write_mesh(mesh)
    write(w, 0, 9)                      # as if checkpointed after record 5, killed after record 8
    w._file.flush()                     # the file as a killed run leaves it
    w._file.close()
    reopened = ResultsWriter.reopen(tmp_path / "cut", n_rows=6, n_events=2, n_snapshots=2)
    assert (reopened.n_rows, reopened.n_events, reopened.n_snapshots) == (6, 2, 2)
    with reopened:
        write(reopened, 6, 12)
    a, b = read_results(tmp_path / "straight"), read_results(tmp_path / "cut")
    assert a.status == b.status == "complete"
    assert np.array_equal(a.time, b.time) and np.array_equal(a.step, b.step)
    for name in a.series:
        assert np.array_equal(a.series[name], b.series[name], equal_nan=True), name
    for name in a.events:
        assert np.array_equal(a.events[name], b.events[name], equal_nan=a.events[name].dtype.kind == "f"), name
    assert np.array_equal(a.fields["displacement"], b.fields["displacement"])
    assert (tmp_path / "cut" / "fields.xdmf").read_text() == (tmp_path / "straight" / "fields.xdmf").read_text()
    with pytest.raises(InputError, match="at least the 20 rows"):
        ResultsWriter.reopen(tmp_path / "cut", n_rows=20, n_events=0, n_snapshots=0)
    assert read_results(tmp_path / "cut").status == "complete"      # a refused reopen changes nothing
