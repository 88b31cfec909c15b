"""What the external-solver adapters share: run folders, solver processes, pipes with timeouts.

Every failure of an external solver becomes a :class:`~icrit.errors.SolverError` within a
bounded time and names the log files:

* a missing binary is reported when the backend is built;
* a process that dies is noticed within :data:`POLL_INTERVAL` while an answer is awaited;
* a process that hangs is killed after ``timeout`` seconds (backend option, default
  :data:`DEFAULT_TIMEOUT`);
* an answer that is not what the protocol expects (a wrong line, a file of the wrong size,
  non-finite numbers) is refused.

Solver processes run in their own process group, are asked by the kernel to die with the
Python process that started them (``PR_SET_PDEATHSIG`` on Linux), and are killed (the whole
group) by :meth:`SolverProcess.kill`, at interpreter exit, and by the adapters' ``close``.

A run folder keeps, for every solver launch, the generated script, the exact command and
environment (``command.txt``), standard output and standard error (``*.stdout.log``,
``*.stderr.log``), and ``RERUN.txt``: the command that reruns the kept script by hand.

Examples
--------
>>> import tempfile, pathlib
>>> folder = RunFolder(pathlib.Path(tempfile.mkdtemp()), "demo")
>>> path = folder.write_script("hello.sh", "echo hello")
>>> process = SolverProcess(["sh", str(path)], folder, "hello")
>>> process.wait(timeout=10.0)
0
>>> process.stdout_path.read_text()
'hello\\n'
>>> write_vector(folder.path / "v.bin", [1.0, 2.5]).tolist()
[1.0, 2.5]
>>> read_vector(folder.path / "v.bin", 2).tolist()
[1.0, 2.5]
"""

from __future__ import annotations

import atexit
import ctypes
import os
import select
import shlex
import shutil
import signal
import subprocess
import time
import weakref
from pathlib import Path
from typing import TypeVar

import numpy as np

from icrit.errors import InputError, SolverError
from icrit.run.backend import SolverStatus

#: Seconds an adapter waits for one answer of a solver before it kills it (backend option ``timeout``).
DEFAULT_TIMEOUT = 60.0
#: Seconds between two checks that a solver process is still alive while an answer is awaited.
POLL_INTERVAL = 0.1

_LIVE: weakref.WeakSet[SolverProcess] = weakref.WeakSet()
_T = TypeVar("_T")


def _kill_all_at_exit() -> None:
    for process in list(_LIVE):
        process.kill()


atexit.register(_kill_all_at_exit)


def find_executable(name: str, override: str | None = None, *, option: str = "executable") -> str:
    """Absolute path of a solver binary (``override`` if given, else ``name`` on PATH).

    Raises
    ------
    SolverError
        If the binary cannot be found; the message says how to install or point to it.
    """
    candidate = override or name
    found = shutil.which(candidate)
    if found is None:
        raise SolverError(f"the solver binary {candidate!r} was not found on PATH; install it "
                          f"({INSTALL_HINT}) or pass the backend "
                          f"option {option}=/path/to/{name}")
    return found


#: How to install the external solvers (the message of a missing binary).
INSTALL_HINT = "Debian: apt-get install freefem++ libfreefem++ getdp (or .ci/system-packages)"


def probe_solver(name: str, version_args: list[str], pattern: str, *, script_suffix: str = "",
                 timeout: float = 20.0) -> SolverStatus:
    """Whether the binary ``name`` is on PATH, and the version it reports (for ``icrit backends``).

    Runs ``name *version_args`` (with ``script_suffix``: an empty script of that suffix appended,
    for a solver that only reports its version when it runs one) in a scratch folder that is
    removed afterwards, and takes the first match of ``pattern`` (one group) in its output. A
    binary that does not answer within ``timeout`` is reported as found, version unknown.

    Examples
    --------
    >>> probe_solver("no-such-solver-here", ["--version"], r"(\\S+)").found
    False
    """
    import re
    import tempfile

    found = shutil.which(name)
    if found is None:
        return SolverStatus(False, "not on PATH", "", INSTALL_HINT)
    with tempfile.TemporaryDirectory(prefix="icrit-probe-") as scratch:
        argv = [found, *version_args]
        if script_suffix:
            script = Path(scratch) / f"empty{script_suffix}"
            script.write_text("")
            argv.append(str(script))
        try:
            done = subprocess.run(argv, cwd=scratch, capture_output=True, text=True, timeout=timeout,
                                  stdin=subprocess.DEVNULL)
            match = re.search(pattern, done.stdout + done.stderr)
            version = match.group(1) if match else "unknown"
        except (subprocess.TimeoutExpired, OSError) as exc:
            version = f"unknown ({type(exc).__name__})"
    return SolverStatus(True, found, version)


def require_started(value: _T | None, backend: str) -> _T:
    """``value``, a part of the state a backend's ``start`` makes; SolverError while it is None."""
    if value is None:
        raise SolverError(f"{backend} backend: call start(dt) before stepping")
    return value


def check_timeout(value) -> float:
    """The ``timeout`` backend option as a float > 0."""
    try:
        timeout = float(value)
    except (TypeError, ValueError):
        timeout = float("nan")
    if not (timeout > 0 and np.isfinite(timeout)):
        raise InputError("backend option timeout", value, "a number of seconds > 0")
    return timeout


class RunFolder:
    """The folder a backend keeps its scripts, data files and logs in.

    Parameters
    ----------
    root : pathlib.Path
        The backend's workdir (created).
    solver : str
        Sub-folder name (``"freefem"``, ``"getdp"``).
    """

    def __init__(self, root: Path, solver: str):
        self.path = Path(root) / solver
        self.path.mkdir(parents=True, exist_ok=True)
        self.launches = 0

    def file(self, name: str) -> Path:
        return self.path / name

    def write_script(self, name: str, text: str) -> Path:
        path = self.path / name
        path.write_text(text)
        return path

    def record_command(self, label: str, argv: list, env_changes: dict, rerun_note: str = "") -> None:
        """Append the exact command of a launch to ``command.txt`` and rewrite ``RERUN.txt``."""
        env_text = " ".join(f"{k}={shlex.quote(v)}" for k, v in sorted(env_changes.items()))
        line = f"cd {shlex.quote(str(self.path))} && {env_text + ' ' if env_text else ''}" \
               f"{' '.join(shlex.quote(str(a)) for a in argv)}"
        with open(self.path / "command.txt", "a") as f:
            f.write(f"# {label}\n{line}\n")
        rerun = ["# Rerun the last kept solver script by hand (from any directory):", line]
        if rerun_note:
            rerun += ["", rerun_note]
        (self.path / "RERUN.txt").write_text("\n".join(rerun) + "\n")


def _die_with_parent() -> None:  # pragma: no cover - runs in the child
    os.setsid()
    try:
        libc = ctypes.CDLL("libc.so.6", use_errno=True)
        libc.prctl(1, signal.SIGKILL)        # PR_SET_PDEATHSIG: die when the parent dies
    except OSError:
        pass


class SolverProcess:
    """One solver process with its logs, in its own process group.

    Parameters
    ----------
    argv : list of str
        The command.
    folder : RunFolder
        Where it runs (its working directory) and logs.
    label : str
        Log-file stem: ``<label>.stdout.log`` and ``<label>.stderr.log``.
    env : dict, optional
        Environment variables added to the current environment (recorded in ``command.txt``).
    rerun_note : str
        Extra text for ``RERUN.txt``.
    """

    def __init__(self, argv, folder: RunFolder, label: str, env: dict | None = None, rerun_note: str = ""):
        self.argv = [str(a) for a in argv]
        self.folder = folder
        self.label = label
        self.stdout_path = folder.file(f"{label}.stdout.log")
        self.stderr_path = folder.file(f"{label}.stderr.log")
        env_changes = dict(env or {})
        folder.record_command(label, self.argv, env_changes, rerun_note)
        full_env = dict(os.environ, **env_changes)
        with open(self.stdout_path, "wb") as out, open(self.stderr_path, "wb") as err:
            try:
                self.popen = subprocess.Popen(self.argv, cwd=folder.path, env=full_env, stdin=subprocess.DEVNULL,
                                              stdout=out, stderr=err, preexec_fn=_die_with_parent)
            except OSError as exc:
                raise SolverError(f"could not start {self.argv[0]}: {exc}", self.logs) from None
        _LIVE.add(self)

    @property
    def logs(self) -> tuple:
        return (self.stdout_path, self.stderr_path)

    @property
    def pid(self) -> int:
        return self.popen.pid

    def alive(self) -> bool:
        return self.popen.poll() is None

    def returncode(self):
        return self.popen.poll()

    def tail(self, n_lines: int = 6) -> str:
        """The last lines of standard error, else of standard output (for error messages)."""
        for path in (self.stderr_path, self.stdout_path):
            try:
                lines = [ln for ln in path.read_text(errors="replace").splitlines() if ln.strip()]
            except OSError:
                continue
            if lines:
                return " | ".join(lines[-n_lines:])
        return ""

    def failure(self, what: str) -> SolverError:
        """A SolverError about this process (its exit status and the end of its logs)."""
        code = self.returncode()
        if code is None:
            status = "still running"
        elif code < 0:                          # Popen's way of saying a signal ended it
            try:
                status = f"killed by signal {signal.Signals(-code).name}"
            except ValueError:
                status = f"killed by signal {-code}"
        else:
            status = f"exit status {code}"
        tail = self.tail()
        return SolverError(f"{self.argv[0]} ({self.label}): {what} [{status}]" + (f": {tail}" if tail else ""),
                           self.logs)

    def wait(self, timeout: float) -> int:
        """Wait for the process to end; kill it and raise SolverError after ``timeout`` s."""
        try:
            code = self.popen.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            self.kill()
            raise self.failure(f"no result within {timeout:g} s (killed)") from None
        _LIVE.discard(self)
        return code

    def kill(self) -> None:
        """Kill the process group (SIGTERM, then SIGKILL after 1 s). Safe to call twice."""
        if self.popen.poll() is None:
            for sig, grace in ((signal.SIGTERM, 1.0), (signal.SIGKILL, 5.0)):
                try:
                    os.killpg(self.popen.pid, sig)
                except ProcessLookupError:
                    break
                try:
                    self.popen.wait(timeout=grace)
                    break
                except subprocess.TimeoutExpired:
                    continue
        else:
            try:                              # children the solver left behind in its group
                os.killpg(self.popen.pid, signal.SIGKILL)
            except (ProcessLookupError, PermissionError):
                pass
        _LIVE.discard(self)


#: Capacity asked for the data pipe (bytes): a round's results then usually fit into the pipe at
#: once, so the solver writes them in one call instead of waiting for the reader slice by slice.
#: Linux caps unprivileged requests at /proc/sys/fs/pipe-max-size (1 MiB by default).
DATA_PIPE_BYTES = 1 << 20

_F_SETPIPE_SZ = 1031          # fcntl command (Linux); absent elsewhere, where pipes keep their size


def _grow_pipe(fd: int, size: int) -> None:
    """Ask for a larger pipe buffer; keep the default where the system refuses (best effort)."""
    import fcntl

    try:
        limit = int(Path("/proc/sys/fs/pipe-max-size").read_text())
    except (OSError, ValueError):
        limit = size
    try:
        fcntl.fcntl(fd, _F_SETPIPE_SZ, min(size, limit))
    except OSError:
        pass


class PipeChannel:
    """A line protocol with a solver over named pipes: commands out, acknowledgements in,
    and optionally a binary data pipe in.

    The acknowledgement and data pipes are opened without blocking and kept open for writing
    by this side too, so that a solver closing its end is never mistaken for an answer; every
    read waits with ``select`` in slices of :data:`POLL_INTERVAL` and checks the process between
    slices, so a crash is seen at once and a hang ends in a timeout. Commands are written the
    same way (a long command line fills the pipe only while the solver is alive and reading).

    Parameters
    ----------
    folder : RunFolder
        Where the pipes are created (``cmd.fifo``, ``ack.fifo`` and, with ``data``, ``data.fifo``).
    data : bool
        Create the binary data pipe (:meth:`receive_into` reads it).
    """

    def __init__(self, folder: RunFolder, data: bool = False):
        self.cmd_path = folder.file("cmd.fifo")
        self.ack_path = folder.file("ack.fifo")
        self.data_path = folder.file("data.fifo") if data else None
        for path in (self.cmd_path, self.ack_path, self.data_path):
            if path is None:
                continue
            if path.exists():
                path.unlink()
            os.mkfifo(path)
        self._ack = os.open(self.ack_path, os.O_RDONLY | os.O_NONBLOCK)
        self._ack_keepalive = os.open(self.ack_path, os.O_WRONLY | os.O_NONBLOCK)
        self._data: int | None = None
        self._data_keepalive: int | None = None
        if self.data_path is not None:
            self._data = os.open(self.data_path, os.O_RDONLY | os.O_NONBLOCK)
            self._data_keepalive = os.open(self.data_path, os.O_WRONLY | os.O_NONBLOCK)
            _grow_pipe(self._data, DATA_PIPE_BYTES)
        self._cmd: int | None = None
        self._buffer = b""

    def connect(self, process: SolverProcess, timeout: float) -> None:
        """Open the command pipe once the solver has opened its reading end."""
        deadline = time.monotonic() + timeout
        while True:
            try:
                fd = os.open(self.cmd_path, os.O_WRONLY | os.O_NONBLOCK)
                break
            except OSError:                   # ENXIO: no reader yet
                if not process.alive():
                    raise process.failure("ended before it opened its command pipe") from None
                if time.monotonic() > deadline:
                    process.kill()
                    raise process.failure(f"did not open its command pipe within {timeout:g} s (killed)") from None
                time.sleep(0.005)
        self._cmd = fd

    def send(self, process: SolverProcess, line: str, timeout: float = DEFAULT_TIMEOUT) -> None:
        """Write one command line, waiting (within ``timeout``) while the pipe is full."""
        if self._cmd is None:
            raise SolverError("solver pipe is not connected", process.logs)
        data = memoryview((line.rstrip("\n") + "\n").encode())
        deadline = None
        while data:
            try:
                data = data[os.write(self._cmd, data):]
                continue
            except BlockingIOError:
                pass
            except BrokenPipeError:
                raise process.failure(f"closed its command pipe (while sending {line.split()[0]!r})") from None
            if deadline is None:
                deadline = time.monotonic() + timeout
            _wait_on(self._cmd, process, deadline, write=True,
                     late=f"took no command within {timeout:g} s (killed)",
                     ended=f"ended while a command was sent ({line.split()[0]!r})")

    def receive(self, process: SolverProcess, timeout: float, expect: str = "ok", expected: float = 0.0) -> list:
        """The next acknowledgement line, split into words; its first word must be ``expect``.

        ``expected``: how long the answer should take (s), e.g. the last round of the same
        size. The wait then sleeps through the first half of it and polls without sleeping
        for up to as long again (4 ms at most), then sleeps again: a sleeping reader wakes
        ~0.25 ms after the answer on a loaded 2-core machine, 4 % of a 6 ms round, and rounds
        of one size vary by ±20 % there.
        """
        started = time.monotonic()
        deadline = started + timeout
        spin_from = started + 0.5 * expected
        spin_until = spin_from + min(expected, 4e-3) if expected > 0 else started
        while b"\n" not in self._buffer:
            try:
                chunk = os.read(self._ack, 1 << 16)
            except BlockingIOError:
                chunk = b""
            if chunk:
                self._buffer += chunk
                continue
            now = time.monotonic()
            if spin_from <= now < spin_until:
                continue                                  # poll without sleeping
            _wait_on(self._ack, process, deadline, nap=spin_from - now if now < spin_from else None,
                     late=f"no answer within {timeout:g} s (killed)", ended="ended while an answer was awaited")
        line, self._buffer = self._buffer.split(b"\n", 1)
        words = line.decode(errors="replace").split()
        if not words or words[0] != expect:
            process.kill()
            raise process.failure(f"answered {line[:200]!r} where {expect!r} was expected (killed)")
        return words

    def receive_into(self, process: SolverProcess, timeout: float, buffer) -> None:
        """Fill ``buffer`` (any writable buffer, e.g. a numpy array) with the next bytes of the data pipe.

        Reads straight into ``buffer`` (no intermediate copies); waits, within ``timeout``, as
        long as the solver is alive.
        """
        if self._data is None:
            raise SolverError("this solver channel has no data pipe", process.logs)
        view = memoryview(buffer).cast("B")
        size, got = len(view), 0
        deadline = None
        while got < size:
            try:
                got += os.readv(self._data, [view[got:]])
                continue
            except BlockingIOError:
                pass
            if deadline is None:
                deadline = time.monotonic() + timeout
            _wait_on(self._data, process, deadline,
                     late=f"no data within {timeout:g} s ({got} of {size} bytes received; killed)",
                     ended=f"ended while data was awaited ({got} of {size} bytes received)")

    def close(self) -> None:
        for name in ("_cmd", "_ack", "_ack_keepalive", "_data", "_data_keepalive"):
            fd = getattr(self, name)
            if fd is not None:
                try:
                    os.close(fd)
                except OSError:
                    pass
                setattr(self, name, None)


def _wait_on(fd: int, process: SolverProcess, deadline: float, *, late: str, ended: str, write: bool = False,
             nap: float | None = None) -> None:
    """Wait until ``fd`` is ready (readable, or writable with ``write``), ``nap`` s at most
    (``POLL_INTERVAL`` by default): past ``deadline`` the solver is killed (message ``late``);
    a solver found dead while waiting raises ``ended``."""
    remaining = deadline - time.monotonic()
    if remaining <= 0:
        process.kill()
        raise process.failure(late)
    limit = min(POLL_INTERVAL, remaining) if nap is None else max(0.0, min(POLL_INTERVAL, remaining, nap))
    readable, writable, _ = select.select([] if write else [fd], [fd] if write else [], [], limit)
    if not (writable if write else readable) and not process.alive():
        raise process.failure(ended)


# ------------------------------------------------------------------ binary vectors
_OPEN_FILES: dict = {}


def write_vector(path: Path, values) -> np.ndarray:
    """Write float64 ``values`` as FreeFEM's ``BinaryIO`` stores a ``real[int]``: int64 n, float64[n].

    Files written again and again (one per round) are kept open and rewritten in place, which
    is several times cheaper than opening them anew every round.
    """
    array = np.ascontiguousarray(np.asarray(values, dtype=np.float64).ravel())
    key = str(path)
    fd = _OPEN_FILES.get(key)
    if fd is None:
        fd = os.open(key, os.O_WRONLY | os.O_CREAT, 0o644)
        _OPEN_FILES[key] = fd
    data = np.int64(array.size).tobytes() + array.tobytes()
    os.pwrite(fd, data, 0)
    os.ftruncate(fd, len(data))
    return array


def forget_files(folder: Path) -> None:
    """Close the kept-open files under ``folder`` (at the end of a run)."""
    prefix = str(folder)
    for key in [k for k in _OPEN_FILES if k.startswith(prefix)]:
        try:
            os.close(_OPEN_FILES.pop(key))
        except OSError:
            pass


def read_vector(path: Path, expected: int | None = None, *, logs=(), what: str = "") -> np.ndarray:
    """Read a vector written by :func:`write_vector` or FreeFEM's ``SaveVec``; refuse garbage.

    Raises
    ------
    SolverError
        If the file is missing or short, its length field disagrees with its size or with
        ``expected``, or it holds non-finite numbers.
    """
    label = what or Path(path).name
    try:
        raw = Path(path).read_bytes()
    except OSError as exc:
        raise SolverError(f"solver output {label} could not be read: {exc}", logs) from None
    if len(raw) < 8:
        raise SolverError(f"solver output {label} is truncated ({len(raw)} bytes)", logs)
    n = int(np.frombuffer(raw[:8], dtype=np.int64)[0])
    if n < 0 or len(raw) != 8 + 8 * n or (expected is not None and n != expected):
        raise SolverError(f"solver output {label} is malformed: length field {n}, {len(raw)} bytes"
                          + (f", expected {expected} values" if expected is not None else ""), logs)
    values = np.frombuffer(raw, dtype=np.float64, offset=8).copy()
    if not np.all(np.isfinite(values)):
        bad = int(np.flatnonzero(~np.isfinite(values))[0])
        raise SolverError(f"solver output {label} holds a non-finite value at entry {bad}", logs)
    return values


# ------------------------------------------------------------------ the mesh, seen from a solver
def alive_flags(alive, n_cells: int) -> np.ndarray:
    """The argument of ``set_alive`` as one bool per cell; InputError for any other shape."""
    alive = np.asarray(alive, dtype=bool)
    if alive.shape != (n_cells,):
        raise InputError("alive", alive.shape, f"one flag per cell, shape ({n_cells},)")
    return alive


def triangulate_cells(mesh):
    """Linear triangles of a mesh: triangles as they are, each quad cut along its diagonal 0-2.

    Returns
    -------
    triangles : numpy.ndarray, shape (n_tri, 3)
        Mesh-node indices, counter-clockwise.
    owner : numpy.ndarray, shape (n_tri,)
        The cell each triangle belongs to.
    """
    cells = mesh.cells
    if mesh.cell_type == "tri":
        return cells.copy(), np.arange(mesh.n_cells)
    triangles = np.empty((2 * mesh.n_cells, 3), dtype=np.int64)
    triangles[0::2] = cells[:, [0, 1, 2]]
    triangles[1::2] = cells[:, [0, 2, 3]]
    return triangles, np.repeat(np.arange(mesh.n_cells), 2)


def merge_coincident(points: np.ndarray) -> tuple:
    """One vertex per position: ``(vertices, vertex_of_node)`` (coincident nodes share a vertex)."""
    scale = max(float(np.abs(points).max()) if points.size else 1.0, 1e-300)
    keys = np.rint(points / (1e-9 * scale)).astype(np.int64)
    _, first, inverse = np.unique(keys, axis=0, return_index=True, return_inverse=True)
    order = np.argsort(first)                    # vertices in order of first appearance
    rank = np.empty_like(order)
    rank[order] = np.arange(len(order))
    return points[first[order]], rank[inverse.ravel()]



def hanging_nodes(points: np.ndarray, cells: np.ndarray) -> np.ndarray:
    """Vertices that lie inside a boundary edge of the mesh once coincident nodes are merged.

    A solver that merges coincident nodes into one vertex (FreeFEM's mesh of split nodes) needs a
    conforming triangulation: two bodies that touch along a line with different node spacings
    (a rigid mirror under a crack line, coarser than the line) leave the nodes of one side inside
    the edges of the other, which FreeFEM's mesh reader refuses (Bamg error 1100). Returns the
    indices into the merged vertices of those nodes (empty for a conforming mesh).

    Examples
    --------
    >>> pts = np.array([[0., 0.], [2., 0.], [2., 1.], [0., 1.],            # a 2 x 1 quad
    ...                 [0., 1.], [1., 1.], [1., 2.], [0., 2.],            # a 1 x 1 quad on top
    ...                 [1., 1.], [2., 1.], [2., 2.], [1., 2.]])           # and its neighbour
    >>> cells = np.array([[0, 1, 2, 3], [4, 5, 6, 7], [8, 9, 10, 11]])
    >>> hanging_nodes(pts, cells).tolist()                                 # (1, 1) splits the edge below it
    [4]
    """
    vertices, vertex_of_node = merge_coincident(np.asarray(points, dtype=float))
    cell_v = vertex_of_node[np.asarray(cells)]
    k = cell_v.shape[1]
    edges = np.concatenate([cell_v[:, [i, (i + 1) % k]] for i in range(k)])
    key = np.sort(edges, axis=1)
    unique, counts = np.unique(key, axis=0, return_counts=True)
    boundary = unique[counts == 1]
    if not len(boundary):
        return np.zeros(0, dtype=np.int64)
    from scipy.spatial import cKDTree

    on_boundary = np.unique(boundary)
    tree = cKDTree(vertices[on_boundary])
    a, b = vertices[boundary[:, 0]], vertices[boundary[:, 1]]
    length = np.hypot(*(b - a).T)
    found = set()
    for i, near in enumerate(tree.query_ball_point(0.5 * (a + b), 0.5 * length * (1 + 1e-9))):
        for j in near:
            v = int(on_boundary[j])
            if v in boundary[i]:
                continue
            along = np.dot(vertices[v] - a[i], b[i] - a[i]) / length[i] ** 2
            (ex, ey), (px, py) = b[i] - a[i], vertices[v] - a[i]
            off = abs(ex * py - ey * px) / length[i]
            if 1e-9 < along < 1 - 1e-9 and off <= 1e-9 * length[i]:
                found.add(v)
    return np.array(sorted(found), dtype=np.int64)
