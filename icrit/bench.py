"""Benchmarks: speed and memory of the backends, written to JSON.

``icrit bench`` measures element-steps per second of the numpy backend with the
criterion on (both normal stresses of every cell pushed into incubation-time
windows every substep), for Q4 and T3 plane-strain meshes of several sizes, and
the bytes held per cell (backend state + criterion history).
"""

from __future__ import annotations

import json
import math
import os
import platform
import tempfile
import time
from pathlib import Path

import numpy as np

from . import __version__
from .backend import get_backend
from .loads import InitialVelocity
from .materials import get_material
from .mesh import rectangle
from .problem import Problem
from .rules import ElementStressRule


def _array_bytes(obj, seen=None) -> int:
    """Bytes of the numpy arrays reachable from ``obj``'s attributes (one level of containers)."""
    seen = set() if seen is None else seen
    total = 0
    values = list(vars(obj).values()) if hasattr(obj, "__dict__") else []
    stack = list(values)
    while stack:
        value = stack.pop()
        if id(value) in seen:
            continue
        seen.add(id(value))
        if isinstance(value, np.ndarray):
            total += value.nbytes
        elif isinstance(value, (list, tuple)):
            stack.extend(value)
        elif isinstance(value, dict):
            stack.extend(value.values())
        elif hasattr(value, "__dict__") and type(value).__module__.startswith("icrit"):
            stack.extend(vars(value).values())
    return total


def measure(n_cells: int, cell_type: str = "quad", steps: int = 0, backend_name: str = "numpy") -> dict:
    """Element-steps per second and bytes per cell for a square plane-strain mesh of ~n_cells cells."""
    material = get_material("homalite-100")
    per_quad = 1 if cell_type == "quad" else 2
    side = max(1, int(round(math.sqrt(n_cells / per_quad))))
    h = material.d
    mesh = rectangle(side * h, side * h, side, side, cell_type=cell_type)
    # A smooth initial velocity field keeps every cell busy and the stresses non-trivial.
    loads = (InitialVelocity(lambda p: np.column_stack([np.sin(p[:, 1] / (side * h) * 3.0), np.zeros(len(p))])),)
    problem = Problem(mesh, (material,), "plane_strain", loads)
    with tempfile.TemporaryDirectory() as work:
        backend = get_backend(backend_name)(problem, Path(work))
        dt = 0.9 * backend.critical_dt()
        backend.start(dt)
        rule = ElementStressRule(directions=("x", "y"), action="none")
        rule.attach(backend, problem, dt)
        # Warm-up (JIT compilation, caches).
        for step in range(1, 4):
            backend.advance(1)
            rule.after_substep(backend, step)
        if steps <= 0:
            t0 = time.perf_counter()
            backend.advance(1)
            rule.after_substep(backend, 4)
            per_step = max(time.perf_counter() - t0, 1e-6)
            steps = int(min(5000, max(5, 2.0 / per_step)))
        t0 = time.perf_counter()
        for step in range(steps):
            backend.advance(1)
            rule.after_substep(backend, step + 5)
        elapsed = time.perf_counter() - t0
        bytes_backend = _array_bytes(backend)
        bytes_rule = _array_bytes(rule)
        backend.close()
    n = mesh.n_cells
    return {
        "cell_type": cell_type, "n_cells": n, "n_nodes": mesh.n_nodes, "substeps": steps,
        "seconds": elapsed, "element_steps_per_s": n * steps / elapsed,
        "bytes_per_cell_backend": bytes_backend / n, "bytes_per_cell_criterion": bytes_rule / n,
        "bytes_per_cell": (bytes_backend + bytes_rule) / n,
    }


def run_backend_benchmark(counts, steps: int = 0, out: Path | None = None, echo=None) -> dict:
    """Measure Q4 and T3 at each cell count; write JSON to ``out``; return the report."""
    runs = []
    for cell_type in ("quad", "tri"):
        for n in counts:
            result = measure(n, cell_type, steps)
            runs.append(result)
            if echo:
                echo(f"{cell_type:4s} {result['n_cells']:>9d} cells: {result['element_steps_per_s']:.3e} "
                     f"element-steps/s, {result['bytes_per_cell']:.0f} B/cell")
    report = {
        "icrit_version": __version__, "benchmark": "numpy backend, plane strain, criterion (5) on xx and yy",
        "machine": {"platform": platform.platform(), "processor": platform.processor(),
                    "cpu_count": os.cpu_count(), "python": platform.python_version()},
        "runs": runs,
    }
    if out is not None:
        Path(out).write_text(json.dumps(report, indent=2))
    return report
