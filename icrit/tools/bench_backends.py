"""``icrit bench backends``: wall time per substep of every backend, compute against coupling overhead.

On square plane-strain Q4 meshes (a smooth initial velocity keeps every cell busy), with
criterion (5) watching both normal stresses of every cell (the largest transfer a rule asks
for: two float64 per cell and substep). Three figures per backend and size, in s per substep:

*compute*
    The solver's own work: the explicit substep *and* the evaluation of the stresses the
    criterion reads (that is solver work; the numpy backend fuses it into its step).
*overhead*
    Everything the coupling adds to that: sending the command, waking the solver and being
    woken by it, moving the results, checking and parsing them.
*criterion*
    The rule's own work on the stresses it got (the incubation-time windows); the same for
    every backend, neither solver compute nor coupling.

How each is measured, by the backend's declared ``coupling``:

* in process, e.g. numpy (no coupling): *compute* is ``advance(1)``; *criterion* the rule's
  ``after_substep``.
* a solver session, e.g. FreeFEM: *coupled* is the wall time of one round per substep with the watched stresses
  transferred and read, as the orchestrator steps (the rule runs between the rounds, outside
  the clock). *compute* is FreeFEM's own clock (``clock()``, CPU time) around the substeps
  and the stress evaluation *in those same rounds*; *overhead* = coupled − compute. Taking
  both from the same rounds keeps the split immune to the drift of a shared machine's speed
  from one second to the next; FreeFEM being preempted while it computes counts as overhead
  (the split errs against the coupling). Cross-check by wall clock alone: a long round
  (:meth:`~icrit.adapters.freefem.FreeFemBackend.advance_compute_only`) evaluates the watched
  stresses at every substep, as coupled rounds do, and transfers only the last substep's;
  its wall time per substep is compute with the coupling spread over many substeps
  (``compute_wall_s``, ``overhead_fraction_wall``); its CPU/wall ratio (``cpu_over_wall``,
  1 on an idle machine) tells how far FreeFEM's clock is from the wall clock. Blocks alternate
  (``repeats`` pairs); figures are medians over them, ratios medians of the blocks' ratios.
  The load average before and after is recorded: on a machine whose cores are busy with
  other work every wake-up waits for a time slice, and the overhead grows with the load.
* a launch per block, e.g. GetDP: *compute* per substep is the slope of launch time against substeps per launch;
  the rest of a launch (start-up, mesh, matrices, factorisation, .res) is the relaunch
  overhead; block stepping is compared with one straight launch of the same substeps.

Results go to a JSON file and a table on standard output.
"""

from __future__ import annotations

import json
import os
import platform
import tempfile
import time
from pathlib import Path

import click
import numpy as np

from icrit import __version__
from icrit.errors import IcritError, InputError
from icrit.model.problem import Problem
from icrit.rules.element import ElementStressRule
from icrit.run.backend import get_backend


def bench_problem(n_cells: int) -> Problem:
    """A square plane-strain Q4 mesh of about ``n_cells`` cells of size d, set in motion.

    >>> bench_problem(5000).mesh.n_cells
    5041
    """
    from icrit.tools.bench import square_problem

    return square_problem(max(int(n_cells), 4), "quad")      # at least 2 x 2 cells


def _attach_rule(backend, problem, dt) -> ElementStressRule:
    rule = ElementStressRule(directions=("x", "y"), action="none")
    rule.attach(backend, problem, dt)
    return rule


def _coupled_steps(backend, rule, first_step: int, n: int) -> tuple:
    """Substeps as the orchestrator runs them: (advance s/substep, criterion s/substep)."""
    advancing = judging = 0.0
    for step in range(first_step, first_step + n):
        t0 = time.perf_counter()
        backend.advance(1)
        t1 = time.perf_counter()
        rule.after_substep(backend, step)
        judging += time.perf_counter() - t1
        advancing += t1 - t0
    return advancing / n, judging / n


def measure_in_process(name: str, problem, steps: int, repeats: int = 3) -> dict:
    """Figures of an in-process backend, e.g. numpy (medians over ``repeats`` blocks of ``steps`` substeps)."""
    with tempfile.TemporaryDirectory() as work:
        backend = get_backend(name)(problem, Path(work))
        dt = 0.9 * backend.critical_dt(released=True)
        backend.start(dt)
        rule = _attach_rule(backend, problem, dt)
        _coupled_steps(backend, rule, 1, 3)                 # compilation, caches
        blocks = [_coupled_steps(backend, rule, 4 + i * steps, steps) for i in range(repeats)]
    compute = float(np.median([b[0] for b in blocks]))
    criterion = float(np.median([b[1] for b in blocks]))
    return {"per_substep_s": compute + criterion, "compute_s": compute, "overhead_s": 0.0,
            "overhead_fraction": 0.0, "criterion_s": criterion, "repeats": repeats, "substeps": steps}


def _cpu_compute(before: dict, after: dict) -> float:
    """FreeFEM's CPU seconds in substeps and stress evaluation between two clock readings."""
    return (after["step"] - before["step"]) + (after["stress"] - before["stress"])


def _coupled_blocks(backend, rule, first_step: int, n: int, block: int) -> tuple:
    """Substeps as the orchestrator runs them in blocks: rounds of ``block`` substeps, the rule
    replayed on every substep's frame. (advance s/substep, criterion s/substep)."""
    from icrit.run.blockstep import FrameView

    advancing = judging = 0.0
    step = first_step
    for _ in range(n // block):
        t0 = time.perf_counter()
        backend.advance(block)
        t1 = time.perf_counter()
        view = FrameView(backend, backend.last_frames)
        for k in range(block):
            view.select(k)
            rule.after_substep(view, step)
            step += 1
        judging += time.perf_counter() - t1
        advancing += t1 - t0
    done = (n // block) * block
    return advancing / done, judging / done


def measure_session(name: str, problem, steps: int, repeats: int = 5, block: int | None = None) -> dict:
    """Figures of a backend in a solver session, e.g. FreeFEM: ``repeats`` alternating triples of a
    compute-only block (one round of ``steps`` substeps), a coupled block (``steps`` rounds of one
    substep) and a coupled block in rounds of ``block`` substeps (default: the backend's own
    ``block_substeps``)."""
    load_before = os.getloadavg()
    with tempfile.TemporaryDirectory() as work:
        backend = get_backend(name)(problem, Path(work))
        block = max(1, min(int(block or backend.block_substeps), steps))
        with backend:
            dt = 0.9 * backend.critical_dt(released=True)
            started = time.perf_counter()
            backend.start(dt)
            start_s = time.perf_counter() - started
            rule = _attach_rule(backend, problem, dt)
            step = 1
            _coupled_steps(backend, rule, step, 3)          # first rounds: mappings, caches
            step += 3
            wall_rounds, cpu_rounds, wall_long, cpu_long, criterion = [], [], [], [], []
            wall_blocked, cpu_blocked = [], []
            phases = {"rounds": 0.0, "substeps": 0.0, "step": 0.0, "stress": 0.0, "write": 0.0, "read": 0.0,
                      "ack": 0.0}
            for _ in range(repeats):
                c0 = backend.solver_clocks()
                started = time.perf_counter()
                backend.advance_compute_only(steps)
                wall_long.append((time.perf_counter() - started) / steps)
                c1 = backend.solver_clocks()
                cpu_long.append(_cpu_compute(c0, c1) / steps)
                # The rule's windows skip the substeps of the compute block: they only time pushes.
                step += steps
                advancing, judging = _coupled_steps(backend, rule, step, steps)
                c2 = backend.solver_clocks()
                step += steps
                wall_rounds.append(advancing)
                cpu_rounds.append(_cpu_compute(c1, c2) / steps)
                criterion.append(judging)
                for key in phases:
                    phases[key] += c2[key] - c1[key]
                advancing, _ = _coupled_blocks(backend, rule, step, steps, block)
                c3 = backend.solver_clocks()
                step += (steps // block) * block
                wall_blocked.append(advancing)
                cpu_blocked.append(_cpu_compute(c2, c3) / ((steps // block) * block))
    load_after = os.getloadavg()
    wall, cpu = np.array(wall_rounds), np.array(cpu_rounds)
    long_wall, long_cpu = np.array(wall_long), np.array(cpu_long)
    coupled = float(np.median(wall))
    median_criterion = float(np.median(criterion))
    rounds = max(phases["rounds"], 1.0)
    return {"per_substep_s": coupled + median_criterion, "compute_s": float(np.median(cpu)), "coupled_s": coupled,
            "overhead_s": float(np.median(wall - cpu)), "overhead_fraction": float(np.median(wall / cpu - 1.0)),
            "compute_wall_s": float(np.median(long_wall)),
            "overhead_fraction_wall": float(np.median(wall / long_wall - 1.0)),
            "cpu_over_wall": float(np.median(long_cpu / long_wall)),
            "criterion_s": median_criterion, "start_s": start_s, "repeats": repeats, "substeps": steps,
            "block_substeps": block,
            "blocked_overhead_fraction": float(np.median(np.array(wall_blocked) / np.array(cpu_blocked) - 1.0)),
            "blocked_per_substep_s": float(np.median(wall_blocked)) + median_criterion,
            "coupled_blocks_s": wall_rounds, "compute_blocks_s": cpu_rounds, "compute_wall_blocks_s": wall_long,
            "freefem_cpu_per_round_s": {k: phases[k] / rounds for k in ("step", "stress", "write", "read", "ack")},
            "load_average": {"before": list(load_before), "after": list(load_after), "cores": os.cpu_count()}}


def measure_launches(name: str, problem, steps: int, block: int) -> dict:
    """Figures of a backend that launches its solver per block, e.g. GetDP: compute per substep
    from the slope of launch time against substeps, the rest of a launch as relaunch overhead."""
    with tempfile.TemporaryDirectory() as work:
        backend = get_backend(name)(problem, Path(work), {"block_substeps": block})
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
            "overhead_fraction": (blocked / steps - compute) / compute,
            "relaunch_s": relaunch, "straight_s": straight, "blocked_s": blocked,
            "blocked_over_straight": blocked / straight, "substeps": steps, "block_substeps": block}


def run_benchmark(sizes, backends, steps, launch_block, echo=print, repeats: int = 5) -> dict:
    """Measure every backend at every size (``launch_block``: substeps per launch of a ``"launch"``
    backend); ``echo`` gets one table line per measurement."""
    if steps < 1 or repeats < 1:
        raise InputError("bench backends steps / repeats", (steps, repeats), "integers >= 1")
    report: dict = {"icrit_version": __version__, "machine": platform.platform(), "runs": [],
              "definitions": {"compute": "solver work per substep, the stresses the criterion reads included",
                              "overhead": "what the coupling adds per substep: command, wake-ups, transfer, parsing",
                              "criterion": "the rule's work on the stresses (same for every backend)"}}
    for n_cells in sizes:
        problem = bench_problem(n_cells)
        for name in backends:
            coupling = get_backend(name).coupling
            if coupling == "in-process":
                figures = measure_in_process(name, problem, steps, repeats)
            elif coupling == "session":
                figures = measure_session(name, problem, steps, repeats)
            elif coupling == "launch":
                figures = measure_launches(name, problem, max(launch_block, 2 * launch_block), launch_block)
            else:
                raise IcritError(f"backend {name!r} declares coupling {coupling!r}, which the benchmark cannot "
                                 "measure (in-process, session, launch)")
            figures.update(backend=name, coupling=coupling, n_cells=problem.mesh.n_cells)
            report["runs"].append(figures)
            extra = ""
            if "criterion_s" in figures:
                extra += f"  criterion {1e3 * figures['criterion_s']:7.3f}"
            if coupling != "launch":
                extra += f"  overhead/compute {figures['overhead_fraction']:6.1%}"
            if "blocked_overhead_fraction" in figures:
                extra += f"  in rounds of {figures['block_substeps']}: {figures['blocked_overhead_fraction']:.1%}"
            if "overhead_fraction_wall" in figures:
                extra += (f" (wall-clock cross-check {figures['overhead_fraction_wall']:.1%}, "
                          f"load {figures['load_average']['before'][0]:.2f})")
            if "blocked_over_straight" in figures:
                extra += (f"  relaunch {figures['relaunch_s']:.2f} s  blocks/straight "
                          f"{figures['blocked_over_straight']:.2f}")
            echo(f"{name:8s} {problem.mesh.n_cells:7d} cells  {1e3 * figures['per_substep_s']:9.3f} ms/substep  "
                 f"compute {1e3 * figures['compute_s']:8.3f}  overhead {1e3 * figures['overhead_s']:8.3f}{extra}")
    return report


@click.command("backends")
@click.option("--out", "out", type=click.Path(dir_okay=False, path_type=Path), default=Path("bench-backends.json"),
              show_default=True, help="JSON file the figures are written to.")
@click.option("--sizes", default="5e3,5e4", show_default=True, help="Cell counts, comma-separated.")
@click.option("--backends", "names", default="numpy,freefem,getdp", show_default=True)
@click.option("--steps", default=100, show_default=True, help="Substeps per measured block (numpy, FreeFEM).")
@click.option("--repeats", default=5, show_default=True,
              help="Measured blocks (FreeFEM: compute/coupled pairs); the figures are medians over them.")
@click.option("--launch-block", default=200, show_default=True,
              help="Substeps per launch of a backend that launches its solver per block (GetDP).")
def backends_bench_command(out, sizes, names, steps, repeats, launch_block):
    """Wall time per substep of each backend: solver compute, coupling overhead, criterion."""
    try:
        counts = [int(float(s)) for s in sizes.split(",") if s.strip()]
    except ValueError:
        raise click.ClickException(f"--sizes {sizes!r}: expected comma-separated cell counts") from None
    try:
        report = run_benchmark(counts, [n.strip() for n in names.split(",") if n.strip()], steps, launch_block,
                               echo=click.echo, repeats=repeats)
    except IcritError as exc:
        raise click.ClickException(str(exc)) from None
    out.write_text(json.dumps(report, indent=2))
    click.echo(f"written {out}")


#: Sub-commands of ``icrit bench``.
BENCH_COMMANDS = [backends_bench_command]
