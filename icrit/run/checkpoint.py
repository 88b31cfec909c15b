"""Checkpoints of a running case, and resuming an interrupted or killed run from one.

While a run steps, the orchestrator writes ``checkpoint.npz`` in the run folder every
``output.checkpoint_every`` seconds of wall time (default :data:`DEFAULT_EVERY`; ``0``: at
every record), at a record step, and once more when the run is interrupted (Ctrl-C or
SIGTERM: the run ends the substep it is in, writes the checkpoint and stops with status
``interrupted``). ``icrit run CASE --out DIR --resume`` then continues the run from it:
the backend state, the fracture rules (couple sets, criterion windows, crack tip), the
counters of the loop (substep, event ledger, snapshot index, energy monitor) and the data
the set-up's probes keep are put back, ``results.h5`` is cut back to the records, events
and snapshots it held at the checkpoint (what came later is computed again), and the run
goes on. The resumed run's results equal those of an uninterrupted run bit for bit on the
numpy backend (and, in the tests, on FreeFEM and GetDP, whose checkpoints are taken at the
end of a round or launch). A backend whose :meth:`~icrit.run.backend.Backend.resume_refusal`
gives a reason keeps no checkpoints. A completed run removes its checkpoint.

File format
-----------
One numpy ``.npz`` archive (``allow_pickle=False``), written to ``checkpoint.npz.tmp`` in
the run folder, fsynced and renamed over ``checkpoint.npz``, so that a run killed while it
writes (even by SIGKILL) leaves the previous checkpoint intact. The results file is
flushed and fsynced before, so that it holds at least what the checkpoint counts. Entries:

``__meta__``
    UTF-8 JSON (as uint8) of what the checkpoint belongs to and where it stands: format
    version, icrit version, case name and hash, backend and its options, ``dt``, planned
    substeps, record interval, substep, time, and the record, event and snapshot counts
    (:func:`checkpoint_info` reads only this).
``__state__``
    UTF-8 JSON of the state tree, in which every array is a reference to an entry ``a<i>``.
``a0``, ``a1``, ...
    The arrays of the state (any numeric or boolean dtype, stored as they are).

The state tree is encoded by :func:`encode_state`: plain JSON values, numpy scalars
(kept with their dtype), lists, tuples, dicts with any keys and dataclass instances of
icrit's own modules. No pickle: reading a checkpoint cannot run code, and a checkpoint
holding something else fails to write with a message naming where it is in the tree.

Examples
--------
>>> import tempfile, pathlib
>>> folder = pathlib.Path(tempfile.mkdtemp())
>>> state = {"u": np.arange(3.0), "step": np.int64(7), "pair": (1, "a"), 2.5: None}
>>> _ = write_checkpoint(folder, {"step": 7}, state)
>>> meta, back = read_checkpoint(folder)
>>> meta["step"], back["u"].tolist(), type(back["step"]).__name__, back["pair"], back[2.5]
(7, [0.0, 1.0, 2.0], 'int64', (1, 'a'), None)
"""

from __future__ import annotations

import dataclasses
import datetime
import importlib
import json
import math
import os
import signal
import time as wallclock
import zipfile
from pathlib import Path
from typing import Any

import numpy as np

from icrit import __version__
from icrit.errors import IcritError, InputError

#: File name of the checkpoint inside a run folder.
CHECKPOINT_FILE = "checkpoint.npz"
#: Where a checkpoint is written before it is renamed over :data:`CHECKPOINT_FILE`.
TEMPORARY_FILE = CHECKPOINT_FILE + ".tmp"
#: Version of the checkpoint format (``__meta__["format"]``).
FORMAT_VERSION = 1
#: The case key that sets the cadence, in seconds of wall time (``0``: at every record).
CADENCE_KEY = "output.checkpoint_every"
#: Cadence when a case does not set :data:`CADENCE_KEY`, in s.
DEFAULT_EVERY = 60.0
#: Modules whose dataclasses a checkpoint may hold (the project's own).
_OWN_MODULES = ("icrit", "adapters")
_TAG = "__icrit__"


class CheckpointError(IcritError):
    """A checkpoint cannot be written, read or resumed from (the message says why)."""


class RunInterrupted(KeyboardInterrupt):
    """The run stopped on SIGINT or SIGTERM at the end of a substep (a checkpoint was written
    when the run keeps them). A :class:`KeyboardInterrupt`, so that the results are closed
    with status ``interrupted`` as after Ctrl-C."""

    def __init__(self, signum: int, step: int | None = None):
        self.signum = int(signum)
        self.step = step
        try:
            name = signal.Signals(self.signum).name
        except ValueError:
            name = f"signal {self.signum}"
        where = f" after substep {step}" if step is not None else ""
        super().__init__(f"{name}{where}")


# --------------------------------------------------------------------------- the cadence
def checkpoint_every(parameters: dict) -> float:
    """The cadence of a case, in s: ``output.checkpoint_every`` or :data:`DEFAULT_EVERY` when absent.

    >>> checkpoint_every({}), checkpoint_every({"output": {"checkpoint_every": 0}})
    (60.0, 0.0)
    """
    output = parameters.get("output", {}) if isinstance(parameters, dict) else {}
    if not isinstance(output, dict) or "checkpoint_every" not in output:
        return DEFAULT_EVERY
    value = output["checkpoint_every"]
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not (math.isfinite(value) and value >= 0):
        raise InputError(CADENCE_KEY, value, "a wall time in s >= 0 (0: a checkpoint at every record)")
    return float(value)


# --------------------------------------------------------------------------- the state tree
def encode_state(value, arrays: dict, where: str = "state"):
    """``value`` as JSON-able data; its arrays go into ``arrays`` (name -> array).

    Parameters
    ----------
    value : object
        None, bool, int, float, str; numpy scalars and arrays (not of objects); lists,
        tuples and dicts of those (any hashable encodable keys); dataclass instances of
        icrit's own modules.
    arrays : dict
        Filled with the arrays, under the names the returned tree refers to.
    where : str
        Path of ``value`` in the tree, for the message of a refusal.

    Raises
    ------
    CheckpointError
        For anything else (naming its type and where it is).
    """
    kind = type(value)
    if value is None or kind in (bool, str, int, float):
        return value
    if isinstance(value, np.generic):
        if value.dtype.kind in "biuf":
            # A numpy scalar keeps its type: arithmetic with it must stay that of the uninterrupted run.
            return {_TAG: "scalar", "dtype": value.dtype.str, "value": value.item()}
        value = np.asarray(value)
    if isinstance(value, np.ndarray):
        if value.dtype.hasobject:
            raise CheckpointError(f"cannot save {where}: an array of Python objects")
        name = f"a{len(arrays)}"
        arrays[name] = np.asarray(value)
        return {_TAG: "array", "name": name}
    if kind is list:
        return [encode_state(item, arrays, f"{where}[{i}]") for i, item in enumerate(value)]
    if kind is tuple:
        return {_TAG: "tuple", "items": [encode_state(item, arrays, f"{where}[{i}]") for i, item in enumerate(value)]}
    if kind is dict:
        # Keys may be numbers (times, sites): a list of pairs, not a JSON object.
        return {_TAG: "dict", "items": [[encode_state(key, arrays, f"{where} key {key!r}"),
                                         encode_state(item, arrays, f"{where}[{key!r}]")]
                                        for key, item in value.items()]}
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        module = kind.__module__
        if module.split(".")[0] not in _OWN_MODULES:
            raise CheckpointError(f"cannot save {where}: {kind.__name__} is a dataclass of {module}, not of icrit")
        fields = {}
        for f in dataclasses.fields(value):
            if not f.init:
                raise CheckpointError(f"cannot save {where}: {kind.__name__}.{f.name} is not an __init__ field")
            fields[f.name] = encode_state(getattr(value, f.name), arrays, f"{where}.{f.name}")
        return {_TAG: "dataclass", "class": f"{module}:{kind.__qualname__}", "fields": fields}
    raise CheckpointError(f"cannot save {where}: a {kind.__module__}.{kind.__qualname__} is not plain data "
                          "(arrays, numbers, strings, lists, tuples, dicts, icrit dataclasses)")


def decode_state(tree, arrays):
    """The value :func:`encode_state` encoded as ``tree`` (``arrays``: name -> array)."""
    if isinstance(tree, list):
        return [decode_state(item, arrays) for item in tree]
    if not isinstance(tree, dict):
        return tree
    kind = tree.get(_TAG)
    if kind == "array":
        return np.array(arrays[tree["name"]])           # a writable copy, detached from the archive
    if kind == "scalar":
        return np.dtype(tree["dtype"]).type(tree["value"])
    if kind == "tuple":
        return tuple(decode_state(item, arrays) for item in tree["items"])
    if kind == "dict":
        return {decode_state(key, arrays): decode_state(item, arrays) for key, item in tree["items"]}
    if kind == "dataclass":
        return _dataclass(tree["class"])(**{name: decode_state(item, arrays) for name, item in tree["fields"].items()})
    raise CheckpointError(f"unknown entry in a checkpoint's state: {str(tree)[:80]}")


def _dataclass(name: str) -> type:
    """The class ``module:QualName`` of a dataclass of icrit's own modules (nothing else is imported)."""
    module_name, _, qualname = name.partition(":")
    if module_name.split(".")[0] not in _OWN_MODULES:
        raise CheckpointError(f"a checkpoint names the class {name}, not one of icrit's")
    try:
        obj = importlib.import_module(module_name)
        for part in qualname.split("."):
            obj = getattr(obj, part)
    except (ImportError, AttributeError):
        raise CheckpointError(f"a checkpoint names the class {name}, which this icrit does not have") from None
    if not (isinstance(obj, type) and dataclasses.is_dataclass(obj)):
        raise CheckpointError(f"a checkpoint names {name}, which is not a dataclass")
    return obj


# --------------------------------------------------------------------------- the file
def _json_bytes(value) -> np.ndarray:
    return np.frombuffer(json.dumps(value, allow_nan=True).encode("utf-8"), dtype=np.uint8)


def _fsync(path: Path) -> None:
    """Flush a file or folder to the disk (a folder: so that a rename in it is durable)."""
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def write_checkpoint(folder, meta: dict, state, *, sync: tuple = ()) -> tuple[Path, int]:
    """Write ``checkpoint.npz`` in ``folder`` atomically; returns (its path, its size in bytes).

    Parameters
    ----------
    folder : path
        The run folder.
    meta : dict
        JSON-able description (:func:`checkpoint_info` returns it).
    state : object
        The state tree (:func:`encode_state`).
    sync : tuple of path
        Files fsynced before the checkpoint is renamed into place (the results file: it
        must hold what the checkpoint counts even after a crash of the machine).

    Raises
    ------
    CheckpointError
        When the state holds something that is not plain data (nothing is written then).
    """
    folder = Path(folder)
    arrays: dict = {}
    tree = encode_state(state, arrays)
    entries = {"__meta__": _json_bytes(meta), "__state__": _json_bytes(tree), **arrays}
    temporary, target = folder / TEMPORARY_FILE, folder / CHECKPOINT_FILE
    for path in sync:
        _fsync(Path(path))
    # A new file, never through a link (a stale one a killed run left goes first): nothing is
    # written outside the run folder.
    if os.path.lexists(temporary):
        os.unlink(temporary)
    flags = os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_NOFOLLOW", 0) | getattr(os, "O_CLOEXEC", 0)
    with os.fdopen(os.open(temporary, flags, 0o644), "wb") as f:
        np.savez(f, **entries)
        f.flush()
        os.fsync(f.fileno())
        size = f.tell()
    os.replace(temporary, target)
    _fsync(folder)
    return target, size


def _open_archive(folder) -> np.lib.npyio.NpzFile:
    path = Path(folder) / CHECKPOINT_FILE
    try:
        return np.load(path, allow_pickle=False)
    except FileNotFoundError:
        raise
    except (OSError, ValueError, zipfile.BadZipFile, EOFError) as exc:
        raise CheckpointError(f"{path} cannot be read ({exc}): the run cannot be resumed from it") from None


def _entry(archive, name: str, path) -> Any:
    try:
        return json.loads(bytes(archive[name]).decode("utf-8"))
    except (KeyError, ValueError, OSError, zipfile.BadZipFile) as exc:
        raise CheckpointError(f"{path} is not a checkpoint of icrit (entry {name}: {exc})") from None


def checkpoint_info(folder) -> dict:
    """The ``__meta__`` of the checkpoint in ``folder`` (the state is not read).

    Raises FileNotFoundError without a checkpoint, :class:`CheckpointError` for a damaged one.
    """
    with _open_archive(folder) as archive:
        return _entry(archive, "__meta__", Path(folder) / CHECKPOINT_FILE)


def read_checkpoint(folder) -> tuple[dict, Any]:
    """``(meta, state)`` of the checkpoint in ``folder``."""
    path = Path(folder) / CHECKPOINT_FILE
    with _open_archive(folder) as archive:
        meta = _entry(archive, "__meta__", path)
        tree = _entry(archive, "__state__", path)
        try:
            return meta, decode_state(tree, archive)
        except (KeyError, ValueError, OSError, zipfile.BadZipFile) as exc:
            raise CheckpointError(f"{path} is damaged ({type(exc).__name__}: {exc})") from None


def remove_checkpoint(folder) -> None:
    """Remove the checkpoint of ``folder`` (and a temporary one a killed run left), if any."""
    for name in (CHECKPOINT_FILE, TEMPORARY_FILE):
        try:
            os.unlink(Path(folder) / name)
        except FileNotFoundError:
            pass


# --------------------------------------------------------------------------- writing during a run
class Checkpoints:
    """The checkpoints of one run: when one is due, and writing it with the run's description.

    Parameters
    ----------
    folder : path
        The run folder.
    every : float
        Wall time between two checkpoints in s (``0``: every time one is asked for).
    meta : dict
        What every checkpoint of the run says it belongs to (case, hash, backend, ``dt``, ...).
    clock : callable
        Monotonic wall clock in s.
    """

    def __init__(self, folder, every: float, meta: dict, clock=wallclock.monotonic):
        self.folder = Path(folder)
        self.every = float(every)
        self.meta = dict(meta)
        self._clock = clock
        self._last = clock()
        #: Checkpoints written, their last size in bytes and the wall time the writes took, in s.
        self.written = 0
        self.last_size = 0
        self.write_time = 0.0

    def due(self) -> bool:
        """Whether the cadence has elapsed since the last checkpoint (or the start)."""
        return self.every == 0.0 or self._clock() - self._last >= self.every

    def write(self, state, *, sync: tuple = (), **where) -> None:
        """Write a checkpoint of ``state``; ``where`` (step, time, counts) goes into its meta."""
        started = self._clock()
        meta = {**self.meta, **where, "written": datetime.datetime.now().astimezone().isoformat(timespec="seconds")}
        _, self.last_size = write_checkpoint(self.folder, meta, state, sync=sync)
        self.written += 1
        # The cadence counts from the end of a write: a slow write never makes the next one due at once.
        self._last = self._clock()
        self.write_time += self._last - started


def run_meta(*, case: str, case_hash: str, backend: str, backend_options: dict, dt: float, n_steps: int,
             record_every: int) -> dict:
    """What a checkpoint records of its run, and what a resumed run must match."""
    return {"format": FORMAT_VERSION, "icrit_version": __version__, "case": case, "case_hash": case_hash,
            "backend": backend, "backend_options": _plain_options(backend_options),
            "dt": dt, "n_steps": n_steps, "record_every": record_every}


def _plain_options(options: dict) -> dict:
    """Backend options as they compare after a round trip through JSON."""
    return json.loads(json.dumps(dict(options or {}), sort_keys=True, default=str))


# --------------------------------------------------------------------------- resuming
def open_for_resume(folder, *, case: str, case_hash: str, backend: str, backend_options: dict) -> dict:
    """Check that the run in ``folder`` can be resumed as this run; returns the checkpoint's meta.

    Raises
    ------
    CheckpointError
        Naming why not: no results file, a complete run, no checkpoint, a damaged one, or a
        checkpoint of another case, backend, backend options or icrit version.
    """
    folder = Path(folder)
    results = folder / "results.h5"
    if not results.is_file():
        raise CheckpointError(f"--resume: {folder} holds no results.h5, so there is no run to resume "
                              "(run without --resume to start one)")
    status = _results_status(results)
    if status == "complete":
        raise CheckpointError(f"--resume: the run in {folder} is complete (status 'complete'); nothing to resume "
                              "(--overwrite runs it again)")
    try:
        meta = checkpoint_info(folder)
    except FileNotFoundError:
        raise CheckpointError(f"--resume: {folder} holds no {CHECKPOINT_FILE} (status {status!r}): the run stopped "
                              f"before its first checkpoint ({CADENCE_KEY}, default {DEFAULT_EVERY:g} s) or does not "
                              "keep them (its backend cannot resume); run it again with --overwrite") from None
    if meta.get("format") != FORMAT_VERSION:
        raise CheckpointError(f"--resume: {folder / CHECKPOINT_FILE} has format {meta.get('format')!r}, this icrit "
                              f"reads format {FORMAT_VERSION}")
    mismatches = []
    if meta.get("case_hash") != case_hash:
        mismatches.append(f"case {meta.get('case')!r} with hash {str(meta.get('case_hash'))[:12]}..., not case "
                          f"{case!r} with hash {case_hash[:12]}... (the same case file and --set overrides are needed)")
    if meta.get("backend") != backend:
        mismatches.append(f"backend {meta.get('backend')!r}, not {backend!r}")
    options = _plain_options(backend_options)
    if meta.get("backend_options") != options:
        mismatches.append(f"backend options {meta.get('backend_options')!r}, not {options!r}")
    if meta.get("icrit_version") != __version__:
        mismatches.append(f"icrit {meta.get('icrit_version')}, not {__version__}")
    if mismatches:
        raise CheckpointError(f"--resume: the checkpoint in {folder} is of another run: " + "; ".join(mismatches))
    return meta


def check_same_setup(meta: dict, *, dt: float, n_steps: int, record_every: int) -> None:
    """Refuse to resume when the set-up built now steps differently from the checkpoint's run."""
    now = {"dt": dt, "n_steps": n_steps, "record_every": record_every}
    differ = [f"{key} {meta.get(key)!r} then, {value!r} now" for key, value in now.items() if meta.get(key) != value]
    if differ:
        raise CheckpointError("--resume: the run is set up differently from the checkpoint's (" + ", ".join(differ)
                              + "): the code or the machine's arithmetic changed; run it again with --overwrite")


def _results_status(path: Path) -> str:
    import h5py

    try:
        with h5py.File(path, "r", locking=False) as f:
            status = f.attrs.get("status", "")
    except OSError as exc:
        raise CheckpointError(f"--resume: {path} cannot be opened ({exc}); the run cannot be resumed "
                              "(run it again with --overwrite)") from None
    return status.decode() if isinstance(status, bytes) else str(status)


def refill(containers: dict, saved: dict) -> None:
    """Put saved data back into the set-up's probe containers, in place (probes hold references to them)."""
    for name, value in saved.items():
        target = containers.get(name)
        if isinstance(target, dict) and isinstance(value, dict):
            target.clear()
            target.update(value)
        elif isinstance(target, list) and isinstance(value, list):
            target[:] = value
        else:
            raise CheckpointError(f"the checkpoint's probe data {name!r} do not fit this set-up "
                                  f"({type(value).__name__} saved, {type(target).__name__} here)")
