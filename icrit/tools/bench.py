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

from icrit import __version__
from icrit.model.loads import InitialVelocity
from icrit.model.materials import get_material
from icrit.model.mesh import rectangle
from icrit.model.problem import Problem
from icrit.rules.element import ElementStressRule
from icrit.run.backend import get_backend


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


def measure_peer(script: Path, python: str, n_cells: int, cell_type: str, steps: int = 200) -> dict:
    """Run a peer code's benchmark script (one JSON line on stdout) on the same kind of mesh.

    The script is called as ``python script --nx N --ny N --steps S --elem E --json``
    (the interface of the Akantu peer measurement); its JSON is returned as is.
    """
    import subprocess

    per_quad = 1 if cell_type == "quad" else 2
    side = max(1, int(round(math.sqrt(n_cells / per_quad))))
    elem = "quadrangle_4" if cell_type == "quad" else "triangle_3"
    done = subprocess.run([python, str(script), "--nx", str(side), "--ny", str(side), "--steps", str(steps),
                           "--elem", elem, "--json"], capture_output=True, text=True, timeout=3600)
    if done.returncode != 0:
        from icrit.errors import SolverError

        raise SolverError(f"peer benchmark {script} failed (exit {done.returncode}): {done.stderr[-500:]}")
    return json.loads(done.stdout.strip().splitlines()[-1])


def run_backend_benchmark(counts, steps: int = 0, out: Path | None = None, echo=None,
                          peer_script: Path | None = None, peer_python: str | None = None,
                          peer_max_cells: int = 200_000) -> dict:
    """Measure Q4 and T3 at each cell count; write JSON to ``out``; return the report.

    With ``peer_script`` (and the interpreter ``peer_python`` that has the peer code installed),
    the peer is measured in the same run on the same mesh sizes up to ``peer_max_cells``, and the
    speed ratio is reported.
    """
    runs = []
    for cell_type in ("quad", "tri"):
        for n in counts:
            result = measure(n, cell_type, steps)
            if peer_script is not None and n <= peer_max_cells:
                peer = measure_peer(Path(peer_script), peer_python or "python3", n, cell_type)
                result["peer"] = {k: peer.get(k) for k in ("code", "akantu_version", "elements",
                                                            "element_steps_per_s", "steps", "energy_drift_rel")}
                result["speed_ratio_vs_peer"] = result["element_steps_per_s"] / peer["element_steps_per_s"]
            runs.append(result)
            if echo:
                line = (f"{cell_type:4s} {result['n_cells']:>9d} cells: {result['element_steps_per_s']:.3e} "
                        f"element-steps/s, {result['bytes_per_cell']:.0f} B/cell")
                if "peer" in result:
                    line += (f"; peer {result['peer']['element_steps_per_s']:.3e} "
                             f"(ratio {result['speed_ratio_vs_peer']:.1f})")
                echo(line)
    report = {
        "icrit_version": __version__, "benchmark": "numpy backend, plane strain, criterion (5) on xx and yy",
        "machine": {"platform": platform.platform(), "processor": platform.processor(),
                    "cpu_count": os.cpu_count(), "python": platform.python_version()},
        "runs": runs,
    }
    if out is not None:
        Path(out).write_text(json.dumps(report, indent=2))
    return report
