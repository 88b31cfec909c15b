"""The output folder of a run: checked before anything is written, and locked while a run writes.

A run writes only inside its output folder. Before it starts, :func:`claim` checks the folder:
it must be a folder (not a device, a file or a place under ``/proc``, ``/sys`` or ``/dev``), its
name must fit the file system, and the entries icrit writes there (:data:`ENTRIES`) must be
of the kind icrit writes, never a symbolic link: with ``--overwrite`` a link would be followed
and the file it points to, outside the folder, overwritten. Then it takes the folder's lock
(:data:`LOCK_NAME`, an ``flock`` held for the whole run, so that it is released by the
kernel whatever way the run ends, ``kill -9`` included): a second run into the same folder is
refused with the holder's PID instead of corrupting the first one's file.

Examples
--------
>>> import tempfile, pathlib
>>> out = pathlib.Path(tempfile.mkdtemp()) / "run"
>>> with claim(out) as lock:
...     lock.path.name
'.icrit.lock'
>>> with claim(out):
...     claim(out)
Traceback (most recent call last):
...
icrit.errors.InputError: --out = '...' is not allowed: expected a folder no other run is writing to
(the run with PID ... holds ...)
"""

from __future__ import annotations

import errno
import fcntl
import os
import stat
from pathlib import Path

from icrit.errors import InputError

#: The lock file of a run folder.
LOCK_NAME = ".icrit.lock"

#: What icrit writes in a run folder: name -> "file" or "folder".
ENTRIES = {"results.h5": "file", "fields.xdmf": "file", "backend": "folder", LOCK_NAME: "file",
           "checkpoint.npz": "file", "checkpoint.npz.tmp": "file"}

#: Places that are never an output folder (virtual file systems and devices).
FORBIDDEN_ROOTS = (Path("/proc"), Path("/sys"), Path("/dev"))


def _kind(mode: int) -> str:
    for test, name in ((stat.S_ISLNK, "a symbolic link"), (stat.S_ISDIR, "a folder"), (stat.S_ISREG, "a file"),
                       (stat.S_ISCHR, "a character device"), (stat.S_ISBLK, "a block device"),
                       (stat.S_ISFIFO, "a named pipe"), (stat.S_ISSOCK, "a socket")):
        if test(mode):
            return name
    return "a special file"


def _reason(exc: OSError) -> str:
    """The system's words for an OSError (its text when it carries no error number)."""
    return os.strerror(exc.errno) if exc.errno is not None else str(exc)


def check_folder(out, create: bool = True) -> Path:
    """``out`` as a Path if a run may write into it (created if missing and ``create``); else InputError.

    Raises
    ------
    InputError
        Naming ``--out`` and what is wrong: not a folder, under /proc, /sys or /dev, a name
        too long, no permission, or an entry of :data:`ENTRIES` of the wrong kind or a link.
    """
    out = Path(out)
    text = str(out)
    if not text or "\x00" in text:
        raise InputError("--out", text, "a folder path (not empty, no NUL character)")
    resolved = out.resolve()
    for root in FORBIDDEN_ROOTS:
        if resolved == root or root in resolved.parents:
            raise InputError("--out", text, f"a folder outside {root} (a virtual file system or devices)")
    try:
        mode = os.stat(out).st_mode
    except FileNotFoundError:
        mode = None
    except OSError as exc:
        raise InputError("--out", text, f"a folder path that can be used ({_reason(exc)})") from None
    if mode is not None and not stat.S_ISDIR(mode):
        raise InputError("--out", text, f"a folder (it is {_kind(mode)})")
    if mode is None and not create:
        return out
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        why = {errno.ENAMETOOLONG: "a path the file system accepts (the name is too long)",
               errno.EACCES: "a folder you may write to (permission denied)",
               errno.EROFS: "a folder on a writable file system (this one is read-only)",
               errno.ENOTDIR: "a path whose parents are folders",
               errno.EEXIST: "a folder (a file of that name exists)"}.get(exc.errno or 0)
        raise InputError("--out", text, why or f"a folder that can be created ({_reason(exc)})") from None
    if not os.access(out, os.W_OK | os.X_OK):
        raise InputError("--out", text, "a folder you may write to (permission denied)")
    for name, kind in ENTRIES.items():
        check_entry(out / name, kind)
    return out


def check_entry(path: Path, kind: str) -> None:
    """An entry icrit writes must be missing or of ``kind`` ("file" or "folder"), never a link."""
    try:
        mode = os.lstat(path).st_mode
    except FileNotFoundError:
        return
    if stat.S_ISLNK(mode):
        raise InputError("--out", str(path.parent),
                         f"a folder whose {path.name} is not a symbolic link (it points to {os.readlink(path)!r}; "
                         "icrit never writes through links out of its output folder: remove the link)")
    good = stat.S_ISDIR(mode) if kind == "folder" else stat.S_ISREG(mode)
    if not good:
        raise InputError("--out", str(path.parent),
                         f"a folder whose {path.name} is {'a folder' if kind == 'folder' else 'a regular file'} "
                         f"or missing (it is {_kind(mode)})")


class FolderLock:
    """The lock of one run folder (an ``flock`` on :data:`LOCK_NAME`, holding the writer's PID)."""

    def __init__(self, folder: Path):
        self.path = Path(folder) / LOCK_NAME
        self._fd: int | None = None

    def acquire(self) -> FolderLock:
        flags = os.O_RDWR | os.O_CREAT | getattr(os, "O_NOFOLLOW", 0) | getattr(os, "O_CLOEXEC", 0)
        try:
            fd = os.open(self.path, flags, 0o644)
        except OSError as exc:
            raise InputError("--out", str(self.path.parent),
                             f"a folder where {LOCK_NAME} can be created ({_reason(exc)})") from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.pread(fd, 64, 0).decode(errors="replace").strip() or "unknown"
            os.close(fd)
            raise InputError("--out", str(self.path.parent),
                             f"a folder no other run is writing to (the run with PID {holder} holds "
                             f"{self.path}; wait for it or choose another --out)") from None
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        self._fd = fd
        return self

    def release(self) -> None:
        """Give the folder free (the file stays: removing it would race with a waiting run)."""
        if self._fd is not None:
            os.ftruncate(self._fd, 0)
            os.close(self._fd)
            self._fd = None

    def __enter__(self) -> FolderLock:
        return self

    def __exit__(self, *exc) -> None:
        self.release()


def claim(out) -> FolderLock:
    """Check ``out`` (:func:`check_folder`) and take its lock; use as a context manager."""
    return FolderLock(check_folder(out)).acquire()
