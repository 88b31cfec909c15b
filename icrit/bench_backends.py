"""``icrit bench backends``: wall time per substep of every backend, compute against coupling overhead.

On square plane-strain Q4 meshes (a smooth initial velocity keeps every cell busy), with
criterion (5) watching both normal stresses of every cell:

* numpy: the substep as the orchestrator runs it (in process: no coupling);
* FreeFEM: *compute* is the solver's own time per substep, measured as one round of many
  substeps that transfers nothing; *coupled* is one round per substep with the watched
  stresses transferred and read back; the difference is the coupling overhead (pipes,
  binary files, parsing);
* GetDP: *compute* per substep is the slope of launch time against substeps per launch;
  the rest of a launch (start-up, mesh, matrices, factorisation, .res) is the relaunch
  overhead; block stepping is compared with one straight launch of the same substeps.

Results go to a JSON file and a table on standard output.
"""

from __future__ import annotations

import json
import math
import platform
import tempfile
import time
from pathlib import Path

import click
import numpy as np

from . import __version__
from .backend import get_backend
from .errors import IcritError
from .loads import InitialVelocity
from .materials import get_material
from .mesh import rectangle
from .problem import Problem
from .rules import ElementStressRule


def bench_problem(n_cells: int) -> Problem:
    """A square plane-strain Q4 mesh of about ``n_cells`` cells of size d, set in motion."""
    material = get_material("homalite-100")
    side = max(2, int(round(math.sqrt(n_cells))))
    h = material.d
    mesh = rectangle(side * h, side * h, side, side)
    velocity = InitialVelocity(lambda p: np.column_stack([np.sin(3.0 * p[:, 1] / (side * h)), np.zeros(len(p))]))
    return Problem(mesh, (material,), "plane_strain", (velocity,))


def _criterion_steps(backend, problem, dt, n):
    rule = ElementStressRule(directions=("x", "y"), action="none")
    rule.attach(backend, problem, dt)
    started = time.perf_counter()
    for step in range(1, n + 1):
        backend.advance(1)
        rule.after_substep(backend, step)
    return (time.perf_counter() - started) / n


def measure_numpy(problem, steps: int) -> dict:
    with tempfile.TemporaryDirectory() as work:
        backend = get_backend("numpy")(problem, Path(work))
        dt = 0.9 * backend.critical_dt(released=True)
        backend.start(dt)
        _criterion_steps(backend, problem, dt, 3)          # compilation, caches
        per_step = _criterion_steps(backend, problem, dt, steps)
    return {"per_substep_s": per_step, "compute_s": per_step, "overhead_s": 0.0}


def measure_freefem(problem, steps: int) -> dict:
    with tempfile.TemporaryDirectory() as work:
        backend = get_backend("freefem")(problem, Path(work))
        with backend:
            dt = 0.9 * backend.critical_dt(released=True)
            started = time.perf_counter()
            backend.start(dt)
            start_s = time.perf_counter() - started
            rule = ElementStressRule(directions=("x", "y"), action="none")
            rule.attach(backend, problem, dt)
            for step in range(1, 4):
                backend.advance(1)
                rule.after_substep(backend, step)
            # Compute: many substeps in one round, nothing transferred.
            backend._stress_live = False
            started = time.perf_counter()
            backend.advance(steps)
            compute = (time.perf_counter() - started) / steps
            backend._stress_live = True
            coupled = _criterion_steps(backend, problem, dt, steps)
    return {"per_substep_s": coupled, "compute_s": compute, "overhead_s": coupled - compute,
            "overhead_fraction": (coupled - compute) / compute, "start_s": start_s}


def measure_getdp(problem, steps: int, block: int) -> dict:
    with tempfile.TemporaryDirectory() as work:
        backend = get_backend("getdp")(problem, Path(work), {"block_substeps": block})
        dt = 0.9 * backend.critical_dt(released=True)
        backend.start(dt)
        backend.watch(None, ("xx", "yy"))
        backend.advance(1)                                 # the -pre run and a first launch
        saved = backend.checkpoint()
        times = {}
        for n in (max(1, block // 5), block):
            backend.restore(saved)
            started = time.perf_counter()
            backend.advance(n)
            times[n] = time.perf_counter() - started
        (n1, t1), (n2, t2) = sorted(times.items())
        compute = (t2 - t1) / (n2 - n1)
        relaunch = t1 - n1 * compute
        backend.restore(saved)
        started = time.perf_counter()
        backend.advance(steps)
        straight = time.perf_counter() - started
        backend.restore(saved)
        started = time.perf_counter()
        done = 0
        while done < steps:
            n = min(block, steps - done)
            backend.checkpoint()
            backend.advance(n)
            done += n
        blocked = time.perf_counter() - started
    return {"per_substep_s": blocked / steps, "compute_s": compute, "overhead_s": blocked / steps - compute,
            "relaunch_s": relaunch, "straight_s": straight, "blocked_s": blocked,
            "blocked_over_straight": blocked / straight, "substeps": steps, "block_substeps": block}


def run_benchmark(sizes, backends, steps, getdp_block, echo=print) -> dict:
    report = {"icrit_version": __version__, "machine": platform.platform(), "runs": []}
    for n_cells in sizes:
        problem = bench_problem(n_cells)
        for name in backends:
            if name == "numpy":
                figures = measure_numpy(problem, steps)
            elif name == "freefem":
                figures = measure_freefem(problem, steps)
            elif name == "getdp":
                figures = measure_getdp(problem, max(getdp_block, 2 * getdp_block), getdp_block)
            else:
                raise IcritError(f"unknown backend {name!r} for the benchmark (numpy, freefem, getdp)")
            figures.update(backend=name, n_cells=problem.mesh.n_cells)
            report["runs"].append(figures)
            extra = ""
            if "overhead_fraction" in figures:
                extra = f"  overhead/compute {figures['overhead_fraction']:.1%}"
            if "blocked_over_straight" in figures:
                extra = (f"  relaunch {figures['relaunch_s']:.2f} s  blocks/straight "
                         f"{figures['blocked_over_straight']:.2f}")
            echo(f"{name:8s} {problem.mesh.n_cells:7d} cells  {1e3 * figures['per_substep_s']:9.3f} ms/substep  "
                 f"compute {1e3 * figures['compute_s']:9.3f}  overhead {1e3 * figures['overhead_s']:9.3f}{extra}")
    return report


@click.command("backends")
@click.option("--out", "out", type=click.Path(dir_okay=False, path_type=Path), default=Path("bench-backends.json"),
              show_default=True, help="JSON file the figures are written to.")
@click.option("--sizes", default="5e3,5e4", show_default=True, help="Cell counts, comma-separated.")
@click.option("--backends", "names", default="numpy,freefem,getdp", show_default=True)
@click.option("--steps", default=100, show_default=True, help="Substeps per measurement (numpy, FreeFEM).")
@click.option("--getdp-block", default=50, show_default=True, help="Substeps per GetDP launch.")
def backends_bench_command(out, sizes, names, steps, getdp_block):
    """Wall time per substep of each backend, split into solver compute and coupling overhead."""
    try:
        counts = [int(float(s)) for s in sizes.split(",") if s.strip()]
    except ValueError:
        raise click.ClickException(f"--sizes {sizes!r}: expected comma-separated cell counts") from None
    try:
        report = run_benchmark(counts, [n.strip() for n in names.split(",") if n.strip()], steps, getdp_block,
                               echo=click.echo)
    except IcritError as exc:
        raise click.ClickException(str(exc)) from None
    out.write_text(json.dumps(report, indent=2))
    click.echo(f"written {out}")


#: Sub-commands of ``icrit bench``.
BENCH_COMMANDS = [backends_bench_command]
