"""How long this process has been running: the start-up figure of a run.

``icrit run`` records ``startup_s`` in a run's summary, the wall time from the start of the
process (the interpreter's launch: imports, the numba cache load, reading the case, meshing,
building the backend) to its first substep. Linux gives the process's start in
``/proc/self/stat`` (field 22, clock ticks since boot); elsewhere the clock starts when
``icrit`` was imported, which leaves out the interpreter's own start and the imports before
icrit's (:data:`ORIGIN` says which).

Examples
--------
>>> age = process_age_s()
>>> 0.0 < age < 86400.0
True
>>> ORIGIN in ("process start", "icrit import")
True
"""

from __future__ import annotations

import os
import time

from icrit import IMPORTED_AT

__all__ = ["process_age_s", "ORIGIN"]


def _start_since_boot() -> float | None:
    """The process's start in s after boot (Linux), or None where /proc does not say."""
    try:
        with open("/proc/self/stat", encoding="ascii") as stream:
            text = stream.read()
        # The command name (field 2) is in parentheses and may hold spaces: split after it.
        fields = text[text.rindex(")") + 2:].split()
        return int(fields[19]) / os.sysconf("SC_CLK_TCK")     # field 22 of the whole line
    except (OSError, ValueError, IndexError, AttributeError):
        return None


_START = _start_since_boot() if hasattr(time, "CLOCK_BOOTTIME") else None
#: Where :func:`process_age_s` counts from.
ORIGIN = "process start" if _START is not None else "icrit import"


def process_age_s() -> float:
    """Wall time in s since this process started (:data:`ORIGIN`), at the 10 ms of the kernel's clock ticks."""
    if _START is not None:
        return time.clock_gettime(time.CLOCK_BOOTTIME) - _START
    return time.perf_counter() - IMPORTED_AT
