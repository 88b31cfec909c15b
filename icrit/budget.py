"""What a run will cost, estimated before anything large is allocated.

A mesh of 10⁹ cells or a run of 10¹² substeps is refused with the estimate and the keys to
change, instead of ending in a ``MemoryError`` after minutes or running for days:

- memory: :data:`PEAK_BYTES_PER_CELL` times the cells, against the memory this machine has
  available now (``MemAvailable`` of ``/proc/meminfo``);
- run time: substeps × (the backend's cost of a substep besides its cells,
  :attr:`~icrit.run.backend.Backend.substep_overhead_s`, + cells over its throughput,
  :attr:`~icrit.run.backend.Backend.cell_steps_per_second`), against ``numerics.max_hours``
  (:data:`MAX_HOURS` by default; a case may raise it).

Examples
--------
>>> check_cells(1000, "mesh.nx")
>>> check_cells(10**12, "mesh.nx")
Traceback (most recent call last):
...
icrit.errors.InputError: mesh size (cells) = 1000000000000 is not allowed: expected a mesh that fits in memory:
at most ...
"""

from __future__ import annotations

import math
import os

from icrit.errors import InputError

#: Peak resident memory of a run per cell, in bytes. Measured with ``/usr/bin/time -v icrit bench
#: --sizes 4e5 --steps 20`` (numpy backend, quads then triangles, criterion on every cell): 1.1 GB
#: peak for 4·10⁵ cells, of which ~0.25 GB is the interpreter and its libraries: 2.1 kB per cell.
PEAK_BYTES_PER_CELL = 2100

#: Default longest estimated run time, in hours (``numerics.max_hours`` of a case overrides it):
#: the built-in cases run in minutes; a run estimated longer is far more often a mistyped key
#: (an end time in ms given in s, a resolution of 1e9) than a study, which raises the limit.
MAX_HOURS = 4.0


def available_memory() -> int:
    """Bytes of memory available to a new allocation now (MemAvailable; total memory if unknown)."""
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (OSError, ValueError):
        return 1 << 62                      # unknown: nothing is refused on memory grounds


def max_cells() -> int:
    """The largest mesh that fits in the memory available now."""
    return int(available_memory() // PEAK_BYTES_PER_CELL)


def check_cells(n_cells, keys: str) -> None:
    """Refuse a mesh of ``n_cells`` cells that cannot fit in memory; ``keys`` names what sets the size."""
    n = float(n_cells)
    if not math.isfinite(n) or n > max_cells():
        need = n * PEAK_BYTES_PER_CELL / 2**30
        have = available_memory() / 2**30
        raise InputError("mesh size (cells)", int(n) if math.isfinite(n) else n,
                         f"a mesh that fits in memory: at most ~{max_cells():.3g} cells here ({need:.3g} GiB "
                         f"needed at {PEAK_BYTES_PER_CELL} B/cell, {have:.3g} GiB available); lower {keys}")


def check_run_time(n_cells: int, n_substeps: int, cell_steps_per_second: float, substep_overhead_s: float,
                   max_hours: float, detail: str) -> float:
    """The estimated run time in s; refused above ``max_hours`` with the estimate and what to change.

    ``detail`` says where the substeps come from (end time and substep), for the message.

    >>> round(check_run_time(1000, 10**4, 1e7, 1e-4, 4.0, "test"), 6)
    2.0
    """
    seconds = float(n_substeps) * (substep_overhead_s + float(n_cells) / cell_steps_per_second)
    if not seconds <= max_hours * 3600.0:
        raise InputError("run size", f"{n_substeps:.4g} substeps x {n_cells} cells",
                         f"a run estimated under numerics.max_hours = {max_hours:g} h: this one needs "
                         f"~{seconds / 3600.0:.3g} h at ~{cell_steps_per_second:.3g} cell-steps/s ({detail}); "
                         "shorten the end time (time.* keys), coarsen the mesh (mesh.*), or raise "
                         "numerics.max_hours")
    return seconds
