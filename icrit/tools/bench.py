"""Benchmarks: speed and memory of the backends, written to JSON.

``icrit bench`` measures element-steps per second of the numpy backend with the
criterion on (both normal stresses of every cell pushed into incubation-time
windows every substep), for Q4 and T3 plane-strain meshes of several sizes, and
the bytes held per cell (backend state + criterion history).

Each figure is measured ``repeats`` times; the cases of one size (Q4 and T3, each with
its plain-numpy baseline when asked) take turns, one block of substeps each per round, so
that the drift of a shared machine's speed hits them alike. A row reports the median
(``element_steps_per_s``), the best and all of its blocks, and the load average before and
after its rounds.

In the same run:

* the memory bandwidth of one core, STREAM-like (:func:`~icrit.tools.bench_baseline.stream_bandwidth`),
  measured first;
* the bytes one substep moves per cell, from the declared traffic models of the backend
  (:meth:`~icrit.adapters.numpy_backend.NumpyBackend.substep_traffic`) and of the criterion
  (:meth:`~icrit.rules.element.ElementStressRule.window_traffic`), and the fraction of the
  bandwidth that traffic takes at the measured speed (``bandwidth_fraction``; above 1 when the
  arrays fit in the caches, at the small sizes);
* with ``baseline``, the same substep and criterion in plain vectorised numpy
  (:class:`~icrit.tools.bench_baseline.PlainNumpyStep`) on the same mesh at the same Δt, and
  the speed ratio;
* with ``peer_script``, a peer code on the same mesh sizes.

BLAS is kept to one thread throughout. The numpy backend's kernel runs on one thread unless
``threads`` asks for more (each count is measured in turn: a row's ``threads``); the figures of
one thread are per core, and the bandwidth fraction is given for them only (the bandwidth is
one core's).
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
from icrit.errors import InputError
from icrit.model.loads import InitialVelocity
from icrit.model.materials import get_material
from icrit.model.mesh import rectangle
from icrit.model.problem import Problem
from icrit.rules.element import ElementStressRule
from icrit.run.backend import get_backend
from icrit.run.threads import single_threaded_blas
from icrit.tools.bench_baseline import PlainNumpyStep, fastest_scatter, stream_bandwidth

#: Wall time of one measured block when the substeps are not given (``steps = 0``), in s.
TARGET_SECONDS = 2.0

#: Substeps taken before the clock starts (compilation, caches).
WARM_UP = 3

#: Cell types measured, in order, in 2D and 3D (``icrit bench --dim 3``).
CELL_TYPES = ("quad", "tri")
SOLID_CELL_TYPES = ("hex", "tet")


def _array_bytes(obj, seen=None) -> int:
    """Bytes of the numpy arrays reachable from ``obj``'s attributes (one level of containers).

    A view counts as the array that owns its memory, once however many views of it there are
    (a read-only view handed out, a reshaped one).
    """
    seen = set() if seen is None else seen
    total = 0
    values = list(vars(obj).values()) if hasattr(obj, "__dict__") else []
    stack = list(values)
    while stack:
        value = stack.pop()
        if isinstance(value, np.ndarray):
            while isinstance(value.base, np.ndarray):
                value = value.base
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


def square_side(n_cells: int, cell_type: str = "quad") -> int:
    """Squares per side of the benchmark's mesh of about ``n_cells`` cells (a T3 square holds two).

    >>> square_side(200, "tri")
    10
    """
    per_square = 1 if cell_type == "quad" else 2
    return max(1, int(round(math.sqrt(n_cells / per_square))))


def square_problem(n_cells: int, cell_type: str = "quad") -> Problem:
    """A square plane-strain mesh of about ``n_cells`` cells (Q4, or T3 two per square) of size d
    of Homalite-100, set in motion by a smooth initial velocity that keeps every cell busy and
    the stresses non-trivial.

    >>> square_problem(200, "tri").mesh.n_cells
    200
    """
    material = get_material("homalite-100")
    side = square_side(n_cells, cell_type)
    h = material.d
    mesh = rectangle(side * h, side * h, side, side, cell_type=cell_type)
    loads = (InitialVelocity(lambda p: np.column_stack([np.sin(p[:, 1] / (side * h) * 3.0), np.zeros(len(p))])),)
    return Problem(mesh, (material,), "plane_strain", loads)


def cube_side(n_cells: int, cell_type: str = "hex") -> int:
    """Cubes per side of the solid benchmark's mesh of about ``n_cells`` cells (a tetrahedral
    cube holds six, as in the Akantu peer's box).

    >>> cube_side(1000, "hex"), cube_side(6000, "tet")
    (10, 10)
    """
    per_cube = 1 if cell_type == "hex" else 6
    return max(1, int(round((n_cells / per_cube) ** (1.0 / 3.0))))


def cube_problem(n_cells: int, cell_type: str = "hex") -> Problem:
    """A cube of about ``n_cells`` hexahedra (or tetrahedra, six per cube) of size d of
    Homalite-100, set in motion by a smooth initial velocity that keeps every cell busy.

    >>> cube_problem(1000).mesh.n_cells
    1000
    """
    from icrit.model.volume_mesh import box

    material = get_material("homalite-100")
    side = cube_side(n_cells, cell_type)
    length = side * material.d
    mesh = box(length, length, length, side, side, side, cell_type=cell_type)

    def velocity(p):
        return np.column_stack([np.sin(p[:, 1] / length * 3.0), np.sin(p[:, 2] / length * 2.0),
                                np.sin(p[:, 0] / length * 2.5)])

    return Problem(mesh, (material,), "solid", (InitialVelocity(velocity),))


class _BackendCase:
    """A backend with criterion (5) on the normal stresses of every cell (xx, yy and, in solid
    runs, zz), stepped as a run steps it."""

    def __init__(self, problem: Problem, backend_name: str, workdir: Path, threads: int = 1,
                 window_precision: str = "float64"):
        self.problem = problem
        self.threads = threads
        self.backend = get_backend(backend_name)(problem, workdir, {"threads": threads} if threads > 1 else None)
        #: The substep, 0.9 of the stability limit of the tied mesh.
        self.dt = 0.9 * self.backend.critical_dt()
        self.backend.start(self.dt)
        solid = problem.mesh.points.shape[1] == 3
        self.rule = ElementStressRule(directions=("x", "y", "z") if solid else ("x", "y"), action="none",
                                      ring_precision=window_precision)
        self.rule.attach(self.backend, problem, self.dt)
        self.step = 0

    def run(self, n: int) -> float:
        """Wall time of ``n`` substeps, in s."""
        t0 = time.perf_counter()
        for _ in range(n):
            self.step += 1
            self.backend.advance(1)
            self.rule.after_substep(self.backend, self.step)
        return time.perf_counter() - t0

    def figures(self) -> dict:
        """Bytes held per cell and, for a backend that declares its traffic, the bytes one substep moves."""
        n = self.problem.mesh.n_cells
        held_backend, held_rule = _array_bytes(self.backend), _array_bytes(self.rule)
        out: dict[str, object] = {
            "bytes_per_cell_backend": held_backend / n, "bytes_per_cell_criterion": held_rule / n,
            "bytes_per_cell": (held_backend + held_rule) / n}
        backend_traffic = self.backend.substep_traffic()
        if backend_traffic is not None:
            rule_traffic = self.rule.window_traffic()
            out["bytes_moved_per_cell"] = (sum(backend_traffic.values()) + sum(rule_traffic.values())) / n
            out["bytes_moved_per_cell_by_array"] = {
                "backend": {k: v / n for k, v in backend_traffic.items()},
                "criterion": {k: v / n for k, v in rule_traffic.items()}}
        return out

    def close(self) -> None:
        self.backend.close()


class _BaselineCase:
    """The plain-numpy substep and criterion on the same problem at the same Δt."""

    def __init__(self, problem: Problem, dt: float):
        self.stepper = PlainNumpyStep(problem, dt)

    def run(self, n: int) -> float:
        t0 = time.perf_counter()
        self.stepper.advance(n)
        return time.perf_counter() - t0


def _substeps_for(case, steps: int) -> int:
    """``steps``, or (0) the substeps of about :data:`TARGET_SECONDS` of ``case``'s work (5 to 5000)."""
    if steps > 0:
        return steps
    per_step = max(case.run(WARM_UP) / WARM_UP, 1e-6)
    return int(min(5000, max(5, TARGET_SECONDS / per_step)))


def _rates(n_cells: int, substeps: int, seconds: list[float]) -> dict:
    """Median, best and all element-steps per second of the blocks of ``substeps`` that took ``seconds``."""
    rates = [n_cells * substeps / s for s in seconds]
    return {"element_steps_per_s": float(np.median(rates)), "element_steps_per_s_best": max(rates),
            "element_steps_per_s_all": rates, "substeps": substeps, "seconds": float(np.median(seconds))}


def measure_size(n_cells: int, steps: int = 0, repeats: int = 3, baseline: bool = False,
                 backend_name: str = "numpy", bandwidth_gb_s: float | None = None,
                 threads: tuple[int, ...] = (1,), dim: int = 2, window_precision: str = "float64") -> list[dict]:
    """The rows of one mesh size, Q4 and T3 (or, ``dim`` = 3, hexahedra and tetrahedra) at each
    thread count: ``repeats`` rounds in which every case takes one block.

    Parameters
    ----------
    n_cells : int
        About how many cells each mesh has (:func:`square_problem`).
    steps : int
        Substeps per block (0: about :data:`TARGET_SECONDS` of each case's work).
    repeats : int
        Rounds (>= 1).
    baseline : bool
        Also measure :class:`~icrit.tools.bench_baseline.PlainNumpyStep` on each mesh.
    backend_name : str
        The backend measured.
    bandwidth_gb_s : float, optional
        One core's measured bandwidth: with it each one-thread row gets its ``bandwidth_fraction``.
    threads : tuple of int
        The kernel thread counts measured (numpy backend option ``threads``).
    dim : int
        2 (:func:`square_problem`) or 3 (:func:`cube_problem`; no baseline there).
    window_precision : {"float64", "float32"}
        Precision of the criterion windows' rings (``ElementStressRule(ring_precision=...)``).
    """
    if not (isinstance(repeats, (int, np.integer)) and repeats >= 1):
        raise InputError("--repeats", repeats, "a number of repeats >= 1")
    if dim not in (2, 3):
        raise InputError("--dim", dim, "2 or 3")
    if dim == 3 and baseline:
        raise InputError("--baseline", "with --dim 3", "the plain-numpy baseline in 2D only")
    cell_types, make_problem = (SOLID_CELL_TYPES, cube_problem) if dim == 3 else (CELL_TYPES, square_problem)
    icrit: dict[tuple[str, int], _BackendCase] = {}
    plain: dict[str, _BaselineCase] = {}
    with tempfile.TemporaryDirectory() as work:
        try:
            for cell_type in cell_types:
                problem = make_problem(n_cells, cell_type)
                for count in threads:
                    folder = Path(work) / f"{cell_type}-{count}"
                    folder.mkdir()
                    icrit[cell_type, count] = _BackendCase(problem, backend_name, folder, count, window_precision)
                if baseline:
                    plain[cell_type] = _BaselineCase(problem, icrit[cell_type, threads[0]].dt)
            # The turns of a round: each mesh's backend at each thread count, then its baseline.
            turns: list[tuple[str, str, _BackendCase | _BaselineCase]] = []
            for cell_type in cell_types:
                for count in threads:
                    turns.append((cell_type, f"icrit-{count}", icrit[cell_type, count]))
                if cell_type in plain:
                    turns.append((cell_type, "baseline", plain[cell_type]))
            for _, _, case in turns:
                case.run(WARM_UP)
            scatters = {cell_type: fastest_scatter(case.stepper) for cell_type, case in plain.items()}
            substeps = {(cell_type, kind): _substeps_for(case, steps) for cell_type, kind, case in turns}
            for cell_type, case in plain.items():
                case.stepper.touch_ring(repeats * substeps[cell_type, "baseline"])
            load_before = os.getloadavg()
            seconds: dict[tuple[str, str], list[float]] = {key: [] for key in substeps}
            for _ in range(repeats):
                for cell_type, kind, case in turns:
                    seconds[cell_type, kind].append(case.run(substeps[cell_type, kind]))
            load_after = os.getloadavg()
            rows = []
            for (cell_type, count), case in icrit.items():
                mesh = case.problem.mesh
                kind = f"icrit-{count}"
                row = {"cell_type": cell_type, "n_cells": mesh.n_cells, "n_nodes": mesh.n_nodes, "dt": case.dt,
                       "threads": count, "window_precision": window_precision, "repeats": repeats,
                       **_rates(mesh.n_cells, substeps[cell_type, kind], seconds[cell_type, kind]),
                       "load_average": {"before": list(load_before), "after": list(load_after),
                                        "cores": os.cpu_count()},
                       **case.figures()}
                if bandwidth_gb_s and "bytes_moved_per_cell" in row and count == 1:
                    row["bandwidth_fraction"] = (row["bytes_moved_per_cell"] * row["element_steps_per_s"]
                                                 / (bandwidth_gb_s * 1e9))
                if cell_type in plain:
                    stepper = plain[cell_type].stepper
                    scatter, scatter_seconds = scatters[cell_type]
                    row["baseline"] = {
                        "code": "plain numpy (icrit.tools.bench_baseline.PlainNumpyStep)",
                        **_rates(mesh.n_cells, substeps[cell_type, "baseline"], seconds[cell_type, "baseline"]),
                        "scatter": scatter, "scatter_seconds": scatter_seconds,
                        "window_substeps": stepper.window_substeps, "bytes_per_cell": stepper.nbytes / mesh.n_cells}
                    row["speed_ratio_vs_baseline"] = (row["element_steps_per_s"]
                                                      / row["baseline"]["element_steps_per_s"])
                rows.append(row)
            return rows
        finally:
            for backend_case in icrit.values():
                backend_case.close()


def measure_peer(script: Path, python: str, n_cells: int, cell_type: str, steps: int = 200) -> dict:
    """Run a peer code's benchmark script (one JSON line on stdout) on the same kind of mesh.

    The script is called as ``python script --nx N --ny N [--nz N] --steps S --elem E --json``
    (the interface of the Akantu peer measurements, 2D and 3D); its JSON is returned as is.
    """
    import subprocess

    if cell_type in SOLID_CELL_TYPES:
        side = cube_side(n_cells, cell_type)
        elem = "hexahedron_8" if cell_type == "hex" else "tetrahedron_4"
        sides = ["--nx", str(side), "--ny", str(side), "--nz", str(side)]
    else:
        side = square_side(n_cells, cell_type)
        elem = "quadrangle_4" if cell_type == "quad" else "triangle_3"
        sides = ["--nx", str(side), "--ny", str(side)]
    done = subprocess.run([python, str(script), *sides, "--steps", str(steps), "--elem", elem, "--json"],
                          capture_output=True, text=True, timeout=3600)
    if done.returncode != 0:
        from icrit.errors import SolverError

        raise SolverError(f"peer benchmark {script} failed (exit {done.returncode}): {done.stderr[-500:]}")
    return json.loads(done.stdout.strip().splitlines()[-1])


def _row_line(row: dict) -> str:
    """One printed line per row."""
    threads = row.get("threads", 1)
    line = (f"{row['cell_type']:4s} {row['n_cells']:>9d} cells"
            f"{'' if threads == 1 else f', {threads} threads'}: {row['element_steps_per_s']:.3e} element-steps/s "
            f"(median of {row['repeats']}, best {row['element_steps_per_s_best']:.3e}), "
            f"{row['bytes_per_cell']:.0f} B/cell held")
    if "bytes_moved_per_cell" in row:
        line += f", {row['bytes_moved_per_cell']:.0f} B/cell moved per substep"
    if "bandwidth_fraction" in row:
        line += f" ({100 * row['bandwidth_fraction']:.0f} % of the bandwidth)"
    if "baseline" in row:
        scatter = {"bincount": "np.bincount", "add_at": "np.add.at"}[row["baseline"]["scatter"]]
        line += (f"; numpy baseline {row['baseline']['element_steps_per_s']:.3e} "
                 f"(scatter by {scatter}, ratio {row['speed_ratio_vs_baseline']:.2f})")
    if "peer" in row:
        line += f"; peer {row['peer']['element_steps_per_s']:.3e} (ratio {row['speed_ratio_vs_peer']:.1f})"
    return line


def run_backend_benchmark(counts, steps: int = 0, out: Path | None = None, echo=None,
                          peer_script: Path | None = None, peer_python: str | None = None,
                          peer_max_cells: int = 200_000, repeats: int = 3, baseline: bool = False,
                          bandwidth_megabytes: float = 80.0, threads: tuple[int, ...] = (1,),
                          dim: int = 2, window_precision: str = "float64") -> dict:
    """Measure Q4 and T3 at each cell count; write JSON to ``out``; return the report.

    The memory bandwidth is measured first (3 arrays of ``bandwidth_megabytes``), then every size
    (:func:`measure_size`: ``repeats`` rounds, with the plain-numpy baseline when ``baseline``).
    With ``peer_script`` (and the interpreter ``peer_python`` that has the peer code installed),
    the peer is measured in the same run on the same mesh sizes up to ``peer_max_cells``, and the
    speed ratio is reported. ``threads`` are the kernel thread counts measured at every size;
    ``dim`` = 3 measures hexahedra and tetrahedra (:func:`cube_problem`) instead of Q4 and T3;
    ``window_precision`` is the precision of the criterion windows' rings.
    """
    if not (isinstance(repeats, (int, np.integer)) and repeats >= 1):
        raise InputError("--repeats", repeats, "a number of repeats >= 1")
    load_before = os.getloadavg()
    runs = []
    with single_threaded_blas():
        bandwidth = stream_bandwidth(bandwidth_megabytes)
        if echo:
            echo(f"memory bandwidth, one core (STREAM-like, {bandwidth['arrays']} x "
                 f"{bandwidth['array_bytes'] / 1e6:.0f} MB, best of {bandwidth['repeats']}): "
                 f"copy {bandwidth['copy_gb_s']:.1f} GB/s, triad {bandwidth['triad_gb_s']:.1f} GB/s "
                 "(write-allocate not counted)")
        for n in counts:
            peers: dict[str, dict] = {}         # one peer measurement per mesh, whatever the threads
            for result in measure_size(n, steps, repeats, baseline, bandwidth_gb_s=bandwidth["bandwidth_gb_s"],
                                       threads=tuple(threads), dim=dim, window_precision=window_precision):
                if peer_script is not None and n <= peer_max_cells:
                    if result["cell_type"] not in peers:
                        peers[result["cell_type"]] = measure_peer(Path(peer_script), peer_python or "python3", n,
                                                                  result["cell_type"])
                    peer = peers[result["cell_type"]]
                    result["peer"] = {k: peer.get(k) for k in ("code", "akantu_version", "elements",
                                                                "element_steps_per_s", "steps", "energy_drift_rel")}
                    result["speed_ratio_vs_peer"] = result["element_steps_per_s"] / peer["element_steps_per_s"]
                runs.append(result)
                if echo:
                    echo(_row_line(result))
    report = {
        "icrit_version": __version__,
        "benchmark": ("numpy backend, solid, criterion (5) on xx, yy and zz" if dim == 3
                      else "numpy backend, plane strain, criterion (5) on xx and yy"),
        "machine": {"platform": platform.platform(), "processor": platform.processor(),
                    "cpu_count": os.cpu_count(), "python": platform.python_version()},
        "repeats": repeats, "blas_threads": 1, "kernel_threads": list(threads), "bandwidth": bandwidth,
        "load_average": {"before": list(load_before), "after": list(os.getloadavg()), "cores": os.cpu_count()},
        "runs": runs,
    }
    if out is not None:
        Path(out).write_text(json.dumps(report, indent=2))
    return report
