"""Numerical stability under stress: ``icrit stress-test``.

``icrit stress-test [--quick] [--out DIR] [--only STUDY ...]`` runs five studies
of the numpy backend and the criterion and writes ``DIR/stress_test.json``,
``DIR/stress_test.md`` (the tables), PNG plots and, under ``DIR/runs``, the
results folders of the case runs it makes. It exits with an error if a check
fails. ``--quick`` (the CI size) takes about 15 s on two cores, the full run
about two minutes (:data:`QUICK`, :data:`FULL`).

``dt_limit``
    Q4 and T3, plane strain and axisymmetric, structured and distorted meshes
    (interior nodes moved at random by up to 30 % of h), started from a
    white-noise velocity (every mode excited). Runs at 0.5, 0.9, 0.99 and 1.0 ×
    the computed limit must keep the strain energy under the bound
    S <= H / (1 - r²) of a stable leapfrog run (r = Δt/Δt_crit, H the energy);
    1.05 × is refused by ``start`` and, forced, stopped by the growth check a
    few substeps after the energy takes off, with finite state. A bisection
    finds the largest factor that is actually stable: the computed limit is
    conservative by less than the bisection resolution.
``long_run``
    Free vibration without load or damping. Central differences conserve the
    leapfrog ("shadow") energy ½v₋ᵀMv₊ + ½uᵀKu exactly in exact arithmetic, so
    its drift is round-off only: each substep adds relative errors of order ε
    (2.2e-16) with varying signs, a random walk of about ε√N, at worst εN.
    The bound checked is 10 ε N. Linear and angular momentum are conserved by
    the same algebra (K annihilates rigid motions); their drift is checked
    against 10 ε N of Σ m|v|.
``releases``
    A split-node Q4 plate with an edge notch, its top and bottom edges pulled apart
    at constant speed (a tensile ramp), fractured by
    criterion (5) with couple-set releases (``action="ties"``) and with element
    death (``"erode"``); kinetic + strain + released (+ dissipated, none in
    this backend) must equal external work + initial energy within 1 % at
    every substep. A storm (every couple set of a block released in one
    substep; every cell of a block killed) must stay stable.
``extreme``
    τ/Δt from 0.5 to 10⁴ through the whole pipeline (strength-rate) against the
    ramp closed form, with the window's memory against its stated bound; E
    contrasts of 64:1 (steel on PMMA) and 100:1 across a tied interface; ν up
    to 0.49 in plane strain against the closed form h/c_d of a uniaxial-strain
    strip; a graded mesh whose cell sizes span three decades.
``precision``
    The float32 state (backend option ``precision="float32"``) against float64
    on the freund and strength-rate cases: speed-up and error.

Property-based checks (window integral against brute force, couple-set
conservation, lossless constraint sets through every backend, case round trip)
are tests (``tests/test_properties.py``), not part of this command.

Examples
--------
>>> from icrit.tools.stress_test import QUICK, FULL, jittered_mesh
>>> QUICK.dt_substeps < FULL.dt_substeps
True
>>> from icrit.model.mesh import rectangle
>>> mesh = jittered_mesh(rectangle(4.0, 4.0, 4, 4), 0.3, seed=1)
>>> bool((mesh.points[[0, 24]] == rectangle(4.0, 4.0, 4, 4).points[[0, 24]]).all())   # boundary kept
True
"""

from __future__ import annotations

import json
import math
import tempfile
import time as wallclock
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import click
import numpy as np

from icrit.discrete.fem import node_masses
from icrit.errors import IcritError, InputError, StabilityError
from icrit.model.loads import Constant, InitialVelocity, PrescribedVelocity
from icrit.model.materials import Material, get_material
from icrit.model.mesh import Mesh, rectangle
from icrit.model.problem import Problem
from icrit.run.backend import get_backend

#: Machine epsilon of float64 (unit round-off × 2).
EPS = float(np.finfo(np.float64).eps)

#: Material of the stability studies (PMMA of the ballistic study, paper Table 4).
MATERIAL = get_material("pmma-ballistic")

#: Cell size of the stability studies in m (the limit scales with h; any size would do).
H = 1.0e-3


@dataclass(frozen=True)
class Sizes:
    """How large the studies are: :data:`QUICK` (CI) or :data:`FULL`."""

    #: Cells per side of the square meshes of the time-step study.
    dt_cells: int
    #: Substeps of each run at 0.5, 0.9, 0.99 and 1.0 × the limit.
    dt_substeps: int
    #: Substeps of each trial of the bisection on the Δt factor.
    bisect_substeps: int
    #: Resolution of that bisection (relative, on the factor).
    bisect_resolution: float
    #: Substeps of the long free runs.
    long_substeps: int
    #: Cells per side of the long-run meshes.
    long_cells: int
    #: Cells (x, y) of the fracture plate of the release study.
    plate_cells: tuple
    #: Substeps of the runs of the extreme-parameter study (contrast, ν, graded).
    extreme_substeps: int
    #: τ/Δt ratios run through the strength-rate case.
    tau_ratios: tuple
    #: Overrides of the freund case in the precision study.
    freund_overrides: tuple
    #: Cells of the square mesh of the float32 speed measurement.
    speed_cells: int
    #: Element-steps of each of its timed repetitions.
    speed_element_steps: int
    #: Overrides of the slow strength-rate run of the precision study (many substeps per load time).
    slow_ramp_overrides: tuple


#: The CI-sized subset (well under two minutes).
QUICK = Sizes(dt_cells=6, dt_substeps=10_000, bisect_substeps=4_000, bisect_resolution=1e-4,
              long_substeps=100_000, long_cells=4, plate_cells=(24, 12), extreme_substeps=5_000,
              tau_ratios=(0.5, 1.0, 3.7, 32.0, 100.0, 1000.0),
              freund_overrides=("loads.face.history.amplitude=70.0e6", "study.size=0.005"),
              speed_cells=20_000, speed_element_steps=3_000_000,
              slow_ramp_overrides=("study.rate=1e12", "study.resolution=2000"))

#: The documented full run (about two minutes on two cores).
FULL = Sizes(dt_cells=10, dt_substeps=100_000, bisect_substeps=20_000, bisect_resolution=1e-6,
             long_substeps=1_000_000, long_cells=8, plate_cells=(40, 20), extreme_substeps=100_000,
             tau_ratios=(0.5, 1.0, 3.7, 10.0, 32.0, 33.0, 100.0, 1000.0, 10000.0), freund_overrides=(),
             speed_cells=250_000, speed_element_steps=20_000_000,
             slow_ramp_overrides=("study.rate=1e11", "study.resolution=4000"))

#: Δt factors of the time-step study that must be stable, and the one that must not.
STABLE_FACTORS = (0.5, 0.9, 0.99, 1.0)
UNSTABLE_FACTOR = 1.05


# ======================================================================== helpers
def _numpy_backend(problem, **options):
    """The numpy backend through the registry (it writes nothing into its folder)."""
    return get_backend("numpy")(problem, Path(tempfile.gettempdir()), options)


def jittered_mesh(mesh: Mesh, fraction: float, seed: int) -> Mesh:
    """``mesh`` with every node off the bounding box moved at random by up to ``fraction`` × h
    in x and in y (h the shortest cell edge), redrawn where a cell would fold.

    A Q4 is kept only if its Jacobian is positive at all four corners (the bilinear map's
    Jacobian is bilinear, so that is positive everywhere), a T3 if its area is positive.
    """
    rng = np.random.default_rng(seed)
    points = mesh.points.copy()
    lo, hi = points.min(axis=0), points.max(axis=0)
    h = float(mesh.cell_sizes().min())
    tol = 1e-9 * h
    interior = np.all((points > lo + tol) & (points < hi - tol), axis=1)
    moving = np.flatnonzero(interior)
    trial = points.copy()
    for _ in range(200):
        trial[moving] = points[moving] + rng.uniform(-fraction * h, fraction * h, (len(moving), 2))
        xy = trial[mesh.cells]
        edge_next = np.roll(xy, -1, axis=1) - xy
        edge_prev = np.roll(xy, 1, axis=1) - xy
        corner = edge_next[..., 0] * edge_prev[..., 1] - edge_next[..., 1] * edge_prev[..., 0]
        bad = np.any(corner <= 0.0, axis=1)
        if not bad.any():
            return Mesh(trial.copy(), mesh.cells, mesh.cell_type, edge_groups=mesh.edge_groups,
                        cell_groups=mesh.cell_groups, node_groups=mesh.node_groups)
        redraw = np.zeros(len(points), dtype=bool)
        redraw[mesh.cells[bad].ravel()] = True
        moving = np.flatnonzero(redraw & interior)
    raise InputError("jitter", fraction, "a jitter that leaves the cells unfolded (< 0.5)")


def without_rigid_motion(v: np.ndarray, masses: np.ndarray, points: np.ndarray, analysis: str) -> np.ndarray:
    """Nodal velocities ``v`` minus their rigid-body part (mass-weighted projection).

    Plane runs: the two translations and the rotation about the centre of mass; axisymmetric
    runs: the z translation only (the only rigid motion there). A body with rigid motion drifts,
    and K applied to a growing rigid displacement adds round-off that is not the scheme's.
    """
    v = np.array(v, dtype=float)
    total = masses.sum()
    if analysis == "axisymmetric":
        v[:, 1] -= (masses @ v[:, 1]) / total
        return v
    v -= (masses @ v) / total
    centre = (masses @ points) / total
    r = points - centre
    inertia = float(masses @ (r**2).sum(axis=1))
    spin = float(masses @ (r[:, 0] * v[:, 1] - r[:, 1] * v[:, 0])) / inertia
    v += spin * np.column_stack([r[:, 1], -r[:, 0]])
    return v


def white_noise_velocity(mesh: Mesh, masses: np.ndarray, seed: int, analysis: str, amplitude: float = 1.0):
    """An :class:`InitialVelocity` of independent normal nodal velocities (every mode excited),
    without rigid-body motion."""
    v = amplitude * np.random.default_rng(seed).standard_normal((mesh.n_nodes, 2))
    v = without_rigid_motion(v, masses, mesh.points, analysis)
    return InitialVelocity(lambda points, v=v: v)


def smooth_velocity(mesh: Mesh, masses: np.ndarray, analysis: str, amplitude: float = 1.0):
    """A smooth :class:`InitialVelocity` (a few wavelengths over the mesh) without rigid-body motion."""
    size = float(np.ptp(mesh.points, axis=0).max())
    x, y = mesh.points[:, 0] / size, mesh.points[:, 1] / size
    v = amplitude * np.column_stack([np.sin(4.4 * x + 1.9 * y), np.cos(2.5 * x - 5.6 * y)])
    v = without_rigid_motion(v, masses, mesh.points, analysis)
    return InitialVelocity(lambda points, v=v: v)


def _square(cell_type: str, n: int, distorted: bool, seed: int) -> Mesh:
    mesh = rectangle(n * H, n * H, n, n, cell_type=cell_type)
    return jittered_mesh(mesh, 0.3, seed) if distorted else mesh


def _run_sampled(backend, n_substeps: int, samples: int = 200):
    """Advance ``n_substeps`` in ``samples`` chunks; (steps, strain, leapfrog energy) at each sample."""
    chunk = max(1, n_substeps // samples)
    steps, strain, total = [], [], []
    done = 0
    while done < n_substeps:
        k = min(chunk, n_substeps - done)
        backend.advance(k)
        done += k
        e = backend.energies()
        steps.append(done)
        strain.append(e.strain)
        total.append(e.conserved + e.released - e.external)
    return np.array(steps), np.array(strain), np.array(total)


def _stable_run(problem, dt: float, n_substeps: int) -> bool:
    """True if ``n_substeps`` at ``dt`` pass the backend's growth check."""
    backend = _numpy_backend(problem, allow_unstable=True)
    backend.start(dt)
    try:
        backend.advance(n_substeps)
    except StabilityError:
        return False
    return True


def largest_stable_factor(problem, limit: float, n_substeps: int, resolution: float, upper: float = 1.1):
    """Bisection on f in [1, ``upper``] for the largest f × ``limit`` that runs ``n_substeps``
    without the growth check firing. Returns (f, stable_at_upper)."""
    if _stable_run(problem, upper * limit, n_substeps):
        return upper, True
    lo, hi = 1.0, upper
    if not _stable_run(problem, lo * limit, n_substeps):
        lo = 0.0
    while hi - lo > resolution * hi:
        mid = 0.5 * (lo + hi)
        if _stable_run(problem, mid * limit, n_substeps):
            lo = mid
        else:
            hi = mid
    return lo, False


# ======================================================================== study: time-step limit
def _forced_run(problem, dt: float, max_substeps: int = 20_000):
    """A run forced above the limit, one substep at a time: where the growth check stops it."""
    backend = _numpy_backend(problem, allow_unstable=True)
    backend.start(dt)
    e0 = abs(backend.initial_energy())
    history: list[float] = []
    caught, message = None, ""
    for step in range(1, max_substeps + 1):
        try:
            backend.advance(1)
        except StabilityError as exc:
            caught, message = step, str(exc)
            break
        history.append(backend.energies().strain)
    strain = np.array(history)
    above = np.flatnonzero(strain > 10.0 * e0)
    onset = int(above[0]) + 1 if above.size else caught
    e = backend.energies()
    finite = bool(all(math.isfinite(x) for x in (e.kinetic, e.strain, e.external))
                  and np.all(np.isfinite(backend.nodal_field("displacement"))))
    return {"caught_at_substep": caught, "onset_substep": onset, "initial_energy": e0,
            "substeps_after_onset": None if caught is None or onset is None else caught - onset,
            "finite_state": finite, "message": message, "strain_history": strain}


def dt_limit_study(sizes: Sizes, echo=None) -> dict:
    """Stability of the runs at 0.5 ... 1.05 × the computed limit, and the largest stable factor."""
    rows, curves = [], {}
    seed = 0
    for cell_type in ("quad", "tri"):
        for analysis in ("plane_strain", "axisymmetric"):
            for distorted in (False, True):
                seed += 1
                mesh = _square(cell_type, sizes.dt_cells, distorted, seed)
                base = Problem(mesh, (MATERIAL,), analysis)
                masses = node_masses(base)
                noise = replace(base, loads=(white_noise_velocity(mesh, masses, seed, analysis),))
                smooth = replace(base, loads=(smooth_velocity(mesh, masses, analysis),))
                probe = _numpy_backend(noise)
                limit = probe.critical_dt()
                element_bound = probe.critical_dt(released=True)
                row = {"cell": cell_type, "analysis": analysis, "mesh": "distorted" if distorted else "structured",
                       "cells": mesh.n_cells, "dt_limit": limit, "element_bound_ratio": element_bound / limit,
                       "runs": {}}
                for factor in STABLE_FACTORS:
                    backend = _numpy_backend(noise)
                    backend.start(factor * limit)
                    e0 = backend.initial_energy()
                    try:
                        steps, strain, total = _run_sampled(backend, sizes.dt_substeps)
                        error = ""
                    except StabilityError as exc:
                        steps, strain, total = np.zeros(1), np.array([np.inf]), np.array([np.inf])
                        error = str(exc)
                    # Bound of a stable run: S <= H / (1 - r²); at r = 1 the growth check's own cap.
                    bound = 1.0 / (1.0 - factor**2) if factor < 1 else 1e12
                    max_strain = float(strain.max() / e0)
                    run = {"max_strain_over_E0": max_strain,
                           "bound_over_E0": bound,
                           "energy_drift": float(np.abs(total / e0 - 1.0).max()),
                           "substeps": sizes.dt_substeps, "error": error}
                    run["stable"] = bool(not error and max_strain <= bound)
                    row["runs"][str(factor)] = run
                    if cell_type == "quad" and analysis == "plane_strain" and distorted:
                        curves[str(factor)] = (steps, strain / e0)
                try:
                    _numpy_backend(noise).start(UNSTABLE_FACTOR * limit)
                    refused = False
                except InputError:
                    refused = True
                forced = _forced_run(noise, UNSTABLE_FACTOR * limit)
                forced_smooth = _forced_run(smooth, UNSTABLE_FACTOR * limit)
                if cell_type == "quad" and analysis == "plane_strain" and distorted:
                    curves["1.05 (forced)"] = (np.arange(1, len(forced["strain_history"]) + 1),
                                               forced["strain_history"] / forced["initial_energy"])
                row["refused_above"] = refused
                row["forced"] = {k: v for k, v in forced.items() if k != "strain_history"}
                row["forced_smooth"] = {k: v for k, v in forced_smooth.items() if k != "strain_history"}
                factor, upper_stable = largest_stable_factor(noise, limit, sizes.bisect_substeps,
                                                             sizes.bisect_resolution)
                row["largest_stable_factor"] = factor
                row["stable_at_1.1"] = upper_stable
                rows.append(row)
                if echo:
                    echo(f"  dt-limit {cell_type:4s} {analysis:12s} {row['mesh']:10s}: largest stable factor "
                         f"{factor:.6f}, forced 1.05 caught at substep {forced['caught_at_substep']}")
    checks = []
    for row in rows:
        name = f"{row['cell']}/{row['analysis']}/{row['mesh']}"
        checks.append((f"dt-limit {name}: stable at 0.5-1.0 x limit",
                       all(r["stable"] for r in row["runs"].values())))
        checks.append((f"dt-limit {name}: 1.05 x refused by start()", row["refused_above"]))
        f = row["forced"]
        checks.append((f"dt-limit {name}: forced 1.05 x caught, finite state",
                       f["caught_at_substep"] is not None and f["finite_state"]
                       and row["forced_smooth"]["caught_at_substep"] is not None
                       and row["forced_smooth"]["finite_state"]))
        checks.append((f"dt-limit {name}: computed limit less than 10 % conservative",
                       1.0 <= row["largest_stable_factor"] < 1.1 and not row["stable_at_1.1"]))
    return {"rows": rows, "checks": checks, "curves": curves}


# ======================================================================== study: long runs
def _momenta(problem, masses, backend):
    """Linear momentum (2,) and angular momentum about the origin Σ m (X × v), from full-step velocities."""
    v = backend.nodal_field("velocity").astype(float)
    x = problem.mesh.points
    linear = masses @ v
    angular = float(masses @ (x[:, 0] * v[:, 1] - x[:, 1] * v[:, 0]))
    scale = float(masses @ np.abs(v).sum(axis=1))
    return linear, angular, scale


def long_run_study(sizes: Sizes, echo=None) -> dict:
    """Free vibration for ``sizes.long_substeps`` substeps: energy drift, momentum drift."""
    rows, curves, checks = [], {}, []
    n = sizes.long_substeps
    for cell_type in ("quad", "tri"):
        mesh = _square(cell_type, sizes.long_cells, True, seed=11)
        base = Problem(mesh, (MATERIAL,), "plane_strain")
        masses = node_masses(base)
        problem = replace(base, loads=(smooth_velocity(mesh, masses, "plane_strain"),))
        backend = _numpy_backend(problem)
        backend.start(0.9 * backend.critical_dt())
        e0 = backend.initial_energy()
        p0, l0, scale0 = _momenta(problem, masses, backend)
        size = float(np.ptp(mesh.points, axis=0).max())
        samples = 100
        chunk = n // samples
        steps: list[int] = []
        shadow_samples: list[float] = []
        physical_samples: list[float] = []
        p_drift: list[float] = []
        l_drift: list[float] = []
        t0 = wallclock.perf_counter()
        for i in range(samples):
            backend.advance(chunk)
            e = backend.energies()
            v = backend.nodal_field("velocity").astype(float)
            full_kinetic = 0.5 * float(masses @ (v**2).sum(axis=1))
            p, angular, _ = _momenta(problem, masses, backend)
            steps.append((i + 1) * chunk)
            shadow_samples.append(e.conserved / e0 - 1.0)
            physical_samples.append((full_kinetic + e.strain) / e0 - 1.0)
            p_drift.append(float(np.abs(p - p0).max()) / scale0)
            l_drift.append(abs(angular - l0) / (scale0 * size))
        wall = wallclock.perf_counter() - t0
        shadow, physical = np.array(shadow_samples), np.array(physical_samples)
        bound = 10.0 * EPS * n
        tail = physical[len(physical) // 2:]
        head = physical[: len(physical) // 2]
        shadow_drift = float(np.abs(shadow).max())
        oscillation_first, oscillation_second = float(np.abs(head).max()), float(np.abs(tail).max())
        momentum_drift, angular_drift = float(max(p_drift)), float(max(l_drift))
        row = {"cell": cell_type, "cells": mesh.n_cells, "substeps": n, "dt_factor": 0.9,
               "shadow_energy_drift": shadow_drift, "shadow_energy_final": float(shadow[-1]),
               "drift_bound": bound,
               "physical_energy_oscillation": float(np.abs(physical).max()),
               "physical_energy_oscillation_first_half": oscillation_first,
               "physical_energy_oscillation_second_half": oscillation_second,
               "momentum_drift": momentum_drift, "angular_momentum_drift": angular_drift,
               "wall_time_s": wall}
        rows.append(row)
        curves[cell_type] = (np.array(steps), shadow, physical, np.array(p_drift))
        checks.append((f"long-run {cell_type}: shadow energy drift <= 10 eps N", shadow_drift <= bound))
        checks.append((f"long-run {cell_type}: momentum drift <= 10 eps N", momentum_drift <= bound
                       and angular_drift <= bound))
        # The full-step energy ½v_nᵀMv_n + ½uᵀKu differs from the shadow energy by an O((ωΔt)²)
        # oscillation; no secular growth means the second half is no worse than twice the first.
        checks.append((f"long-run {cell_type}: full-step energy oscillation bounded",
                       oscillation_second <= 2.0 * oscillation_first + bound))
        if echo:
            echo(f"  long-run {cell_type}: {n} substeps, shadow-energy drift {shadow_drift:.2e} "
                 f"(bound {bound:.1e}), momentum drift {momentum_drift:.1e}")
    return {"rows": rows, "checks": checks, "curves": curves}


# ======================================================================== study: releases
#: Material of the fracture plates (PMMA of the ballistic study: τ is a few d/c_d).
PLATE_MATERIAL = get_material("pmma-ballistic")


def notched_plate(nx: int, ny: int, notch: int, rate: float, material: Material = PLATE_MATERIAL):
    """A split-node Q4 plate of cells of size d, its top and bottom edges pulled apart at constant
    speed: a tensile ramp of nominal stress rate ``rate`` (Pa/s, through E/(1 − ν²)).

    The couple sets on the mid-line y = ny·d/2 are released in y over ``notch`` cells from
    the left edge (an edge crack of length notch·d). Returns (problem, couples).
    """
    from icrit.discrete.couples import CoupleSets
    from icrit.model.meshing import split_nodes

    h = material.d
    mesh, tie = split_nodes(rectangle(nx * h, ny * h, nx, ny))
    couples = CoupleSets(mesh, tie)
    if notch > 0:
        sites = couples.sites()
        p = mesh.points[sites]
        on_line = sites[(np.abs(p[:, 1] - 0.5 * ny * h) < 1e-9 * h) & (p[:, 0] < (notch - 0.5) * h)]
        couples.release(on_line, "y")
    speed = rate / (material.E / (1.0 - material.nu**2)) * 0.5 * ny * h
    loads = (PrescribedVelocity("top", 1, Constant(speed)), PrescribedVelocity("bottom", 1, Constant(-speed)))
    problem = Problem(mesh, (material,), "plane_strain", loads, tie=couples.tie,
                      description=f"split-node plate {nx} x {ny} cells of size d, notch {notch} d")
    return problem, couples


def _balance(backend) -> tuple[float, float]:
    """(imbalance, scale): conserved + released + dissipated − external − initial, and the
    energy scale it is measured against (the largest of |external|, |initial|, kinetic + strain)."""
    e = backend.energies()
    initial = backend.initial_energy()
    imbalance = e.conserved + e.released + e.dissipated - e.external - initial
    scale = max(abs(e.external), abs(initial), abs(e.kinetic) + e.strain, 1e-300)
    return imbalance, scale


def fracture_run(action: str, sizes: Sizes, rate: float = 4.0e12, t_end_over_tau: float = 30.0) -> dict:
    """A notched plate fractured by criterion (5) (``action`` "ties" or "erode"); the energy ledger."""
    from icrit.rules.element import ElementStressRule

    nx, ny = sizes.plate_cells
    problem, couples = notched_plate(nx, ny, max(2, nx // 6), rate)
    backend = _numpy_backend(problem)
    dt = 0.9 * backend.critical_dt(released=True)      # what the orchestrator uses for fracture runs
    backend.start(dt)
    rule = ElementStressRule(directions=("x", "y"), action=action, couples=couples)
    rule.attach(backend, problem, dt)
    n_steps = int(math.ceil(t_end_over_tau * PLATE_MATERIAL.tau / dt))
    worst, booked_kill, n_events = 0.0, 0.0, {"release": 0, "kill": 0}
    times: list[float] = []
    series: dict[str, list[float]] = {k: [] for k in ("kinetic", "strain", "released", "external", "imbalance")}
    event_energy = []
    for step in range(1, n_steps + 1):
        backend.advance(1)
        before = backend.energies().released
        events = rule.after_substep(backend, step)
        booked = backend.energies().released - before
        for event in events:
            n_events[event.kind] = n_events.get(event.kind, 0) + 1
        if events:
            event_energy.append((step, len(events), booked))
            if action == "erode":
                booked_kill += booked
        imbalance, scale = _balance(backend)
        worst = max(worst, abs(imbalance) / scale)
        e = backend.energies()
        times.append(backend.time)
        for key in ("kinetic", "strain", "released", "external"):
            series[key].append(getattr(e, key))
        series["imbalance"].append(imbalance)
    e = backend.energies()
    return {"action": action, "cells": problem.mesh.n_cells, "substeps": n_steps, "dt": dt,
            "events": n_events, "sites_left": couples.n_sites, "cells_alive": int(rule.alive.sum()),
            "external_work": e.external, "kinetic": e.kinetic, "strain": e.strain, "released": e.released,
            "dissipated": e.dissipated, "initial": backend.initial_energy(),
            "max_relative_imbalance": worst, "energy_booked_by_kills": booked_kill,
            "energy_booked_by_releases": float(sum(b for _, _, b in event_energy)) if action == "ties" else 0.0,
            "series": {"time": np.array(times), **{k: np.array(v) for k, v in series.items()}}}


def storm_run(kind: str, sizes: Sizes, dt_basis: str = "released", rate: float = 4.0e12) -> dict:
    """Every couple set (``kind="release"``) or every cell (``"kill"``) of a central block changed
    in one substep of a loaded, un-notched plate; the run goes on for as long again."""
    nx, ny = sizes.plate_cells
    problem, couples = notched_plate(nx, ny, 0, rate)
    backend = _numpy_backend(problem)
    limit = backend.critical_dt(released=(dt_basis == "released"))
    dt = 0.9 * limit
    backend.start(dt)
    n_before = int(math.ceil(0.5 * PLATE_MATERIAL.sigma_c / rate / dt))   # to half of σc
    backend.advance(n_before)
    h = PLATE_MATERIAL.d
    centroids = problem.mesh.centroids()
    block = np.flatnonzero((np.abs(centroids[:, 0] - 0.5 * nx * h) < 0.25 * nx * h)
                           & (np.abs(centroids[:, 1] - 0.5 * ny * h) < 0.25 * ny * h))
    strain_before = backend.energies().strain
    if kind == "release":
        sites = np.unique(couples.tie[problem.mesh.cells[block].ravel()])
        records = couples.release(sites, "both")
        backend.set_tie(couples.tie)
        changed = len(records)
    else:
        alive = couples.kill(block)
        backend.set_tie(couples.tie)
        backend.set_alive(alive)
        changed = len(block)
    booked = backend.energies().released
    caught, worst, max_strain = None, 0.0, 0.0
    for step in range(1, n_before + 1):
        try:
            backend.advance(1)
        except StabilityError:
            caught = step
            break
        imbalance, scale = _balance(backend)
        worst = max(worst, abs(imbalance) / scale)
        max_strain = max(max_strain, backend.energies().strain)
    e = backend.energies()
    return {"kind": kind, "dt_basis": dt_basis, "dt": dt, "changed": changed, "substeps_after": n_before,
            "caught_at_substep": caught, "max_relative_imbalance": worst, "booked_energy": booked,
            "strain_before": strain_before, "max_strain_after_over_external": max_strain / max(e.external, 1e-300),
            "finite": bool(math.isfinite(e.kinetic) and math.isfinite(e.strain))}


def release_study(sizes: Sizes, echo=None) -> dict:
    """Energy ledger of fracture by releases and by erosion; release and kill storms."""
    runs = [fracture_run(action, sizes) for action in ("ties", "erode")]
    storms = [storm_run(kind, sizes, basis) for kind in ("release", "kill") for basis in ("released", "tied")]
    checks = []
    for run in runs:
        fractured = run["events"].get("release", 0) + run["events"].get("kill", 0) > 0
        checks.append((f"releases {run['action']}: fractured and energy balance within 1 %",
                       fractured and run["max_relative_imbalance"] <= 0.01))
        if echo:
            echo(f"  releases {run['action']}: {run['events']} events, max imbalance "
                 f"{run['max_relative_imbalance']:.2e} of the energy scale")
    for storm in storms:
        if storm["dt_basis"] == "released":
            checks.append((f"storm of {storm['changed']} {storm['kind']}s at 0.9 x element bound: stable, balanced",
                           storm["caught_at_substep"] is None and storm["max_relative_imbalance"] <= 0.01))
        else:
            # Above the element bound a full release may be unstable: then it must be caught cleanly.
            checks.append((f"storm of {storm['kind']}s at 0.9 x tied limit: stable or caught with finite state",
                           storm["finite"] and (storm["caught_at_substep"] is not None
                                                or storm["max_relative_imbalance"] <= 0.01)))
        if echo:
            echo(f"  storm {storm['kind']:7s} ({storm['changed']} changed, dt from the {storm['dt_basis']} limit): "
                 f"{'caught at substep ' + str(storm['caught_at_substep']) if storm['caught_at_substep'] else 'stable'}"
                 f", max imbalance {storm['max_relative_imbalance']:.1e}")
    return {"runs": runs, "storms": storms, "checks": checks}


# ======================================================================== study: extreme parameters
def _window_closed_form(rate: float, tau: float, t: np.ndarray) -> np.ndarray:
    """Window (1/τ)∫_{t-τ}^t of the ramp σ̇t' (0 before t = 0): σ̇t²/(2τ) for t <= τ, σ̇(t − τ/2) after."""
    t = np.asarray(t, dtype=float)
    return np.where(t <= tau, rate * t * t / (2.0 * tau), rate * (t - 0.5 * tau))


def tau_ratio_run(ratio: float, branch: str, out: Path, tau: float = 1.0e-9,
                  material_name: str = "homalite-100") -> dict:
    """strength-rate through the pipeline with Δt = τ/``ratio``, on the fast (t* <= τ) or slow branch,
    run into folder ``out``."""
    from icrit.criterion.closed_forms import ramp_fracture_time
    from icrit.model.case import load_case
    from icrit.results.files import ResultsWriter
    from icrit.run.orchestrator import Orchestrator
    from icrit.setups import build_setup

    m = get_material(material_name)
    critical_rate = 2.0 * m.sigma_c / tau
    rate = 4.0 * critical_rate if branch == "fast" else 0.25 * critical_rate
    dt = tau / ratio
    case = load_case("strength-rate", [f"materials.bar.name='{material_name}'", f"materials.bar.tau={tau!r}",
                                       f"study.rate={rate!r}", f"time.dt={dt!r}"])
    setup = build_setup(case)
    summary = Orchestrator(setup, "numpy", out, store=ResultsWriter, case_name=case.name, case_hash=case.hash,
                           parameters=case.data, progress=False).run(overwrite=True)
    window = setup.rules[0].groups[0][2]
    exact = ramp_fracture_time(rate, m.sigma_c, tau)
    t_event = summary["fracture_time"]
    # What the criterion can give at best: the window exact at the substeps (the ramp is
    # piecewise linear), the crossing interpolated linearly between two substeps.
    k = math.floor(exact / dt - 1e-12)
    w0, w1 = _window_closed_form(rate, tau, np.array([k * dt, (k + 1) * dt]))
    interpolated = k * dt + dt * (m.sigma_c - w0) / (w1 - w0)
    stated = 8 * (2 * window.n_blocks + 6) if window.block_size > 1 else 8 * (window.n_blocks + 4)
    return {"tau_over_dt": ratio, "branch": branch, "rate": rate, "dt": dt, "substeps": summary["n_substeps"],
            "fracture_time": t_event, "closed_form": exact,
            "relative_error": abs(t_event - exact) / exact,
            "error_vs_interpolated_closed_form": abs(t_event - interpolated) / exact,
            "block_size": window.block_size, "n_blocks": window.n_blocks,
            "bytes_per_quantity": window.nbytes_per_quantity, "stated_bytes_per_quantity": stated,
            "memory_within_bound": window.nbytes_per_quantity <= stated and window.n_blocks <= 32}


def _bimaterial(stiff: Material, soft: Material, n: int, seed: int):
    """A split-node Q4 block, stiff left half tied to a soft right half; white-noise start."""
    from icrit.discrete.couples import CoupleSets
    from icrit.model.meshing import split_nodes

    mesh, tie = split_nodes(rectangle(2 * n * H, n * H, 2 * n, n))
    couples = CoupleSets(mesh, tie)
    right = (mesh.centroids()[:, 0] > n * H).astype(np.int64)
    base = Problem(mesh, (stiff, soft), "plane_strain", material_of_cell=right, tie=couples.tie)
    masses = node_masses(base)
    problem = replace(base, loads=(white_noise_velocity(mesh, masses, seed, "plane_strain"),))
    return problem, couples


def _stability_row(problem, sizes: Sizes, label: str, factor: float = 1.0) -> dict:
    """Computed limits, a run at ``factor`` × the tied limit and the bisection for one problem."""
    backend = _numpy_backend(problem)
    limit = backend.critical_dt()
    element = backend.critical_dt(released=True)
    backend.start(factor * limit)
    e0 = backend.initial_energy()
    try:
        _, strain, total = _run_sampled(backend, sizes.extreme_substeps, samples=50)
        error = ""
    except StabilityError as exc:
        strain, total, error = np.array([np.inf]), np.array([np.inf]), str(exc)
    best, upper_stable = largest_stable_factor(problem, limit, sizes.bisect_substeps,
                                               max(sizes.bisect_resolution, 1e-5))
    return {"case": label, "cells": problem.mesh.n_cells, "dt_limit": limit, "element_bound_ratio": element / limit,
            "run_factor": factor, "substeps": sizes.extreme_substeps, "stable": not error,
            "max_strain_over_E0": float(strain.max() / e0), "energy_drift": float(np.abs(total / e0 - 1).max()),
            "largest_stable_factor": best, "stable_at_1.1": upper_stable, "error": error}


def extreme_study(sizes: Sizes, runs_dir: Path, echo=None) -> dict:
    """τ/Δt sweep, E contrast across a tied interface, ν up to 0.49, a three-decade graded mesh."""
    from icrit.model.loads import Symmetry
    from icrit.model.meshing import graded_coords

    checks = []
    # --- τ/Δt from 0.5 to 1e4 through strength-rate.
    tau_rows = [tau_ratio_run(ratio, branch, runs_dir / f"tau-{ratio:g}-{branch}")
                for ratio in sizes.tau_ratios for branch in ("fast", "slow")]
    for row in tau_rows:
        # The window is exact for the piecewise-linear ramp (b = 1) and reproduces it exactly in
        # block mode (the trailing-edge quadratic of a linear piece is that piece): round-off only
        # against the closed form sampled at the substeps and interpolated like the criterion does.
        checks.append((f"tau/dt = {row['tau_over_dt']:g} ({row['branch']}): fracture time = closed form "
                       "(sampled) to 1e-9, memory within bound",
                       row["error_vs_interpolated_closed_form"] <= 1e-9 and row["memory_within_bound"]))
    if echo:
        worst = max(r["error_vs_interpolated_closed_form"] for r in tau_rows)
        echo(f"  tau/dt {min(sizes.tau_ratios):g}..{max(sizes.tau_ratios):g}: worst error against the sampled "
             f"closed form {worst:.1e}")
    # --- E contrast across a tied interface.
    pmma = get_material("pmma-ballistic")
    steel = get_material("steel")
    hard = replace(pmma, name="pmma x100 E", E=100.0 * pmma.E)
    contrast_rows = []
    for stiff, label in ((steel, f"steel on PMMA (E {steel.E / pmma.E:.0f}:1)"), (hard, "E 100:1, same density")):
        problem, couples = _bimaterial(stiff, pmma, max(4, sizes.dt_cells), seed=21)
        row = _stability_row(problem, sizes, label)
        # Release the interface and run at 0.9 × the element bound (what fracture runs use).
        backend = _numpy_backend(problem)
        backend.start(0.9 * backend.critical_dt(released=True))
        backend.advance(sizes.extreme_substeps // 10)
        n = max(4, sizes.dt_cells)
        sites = couples.sites()
        interface = sites[np.abs(problem.mesh.points[sites, 0] - n * H) < 1e-9 * H]
        released = couples.release(interface, "x")
        backend.set_tie(couples.tie)
        try:
            backend.advance(sizes.extreme_substeps)
            row["interface_released_stable"] = True
        except StabilityError:
            row["interface_released_stable"] = False
        imbalance, scale = _balance(backend)
        row["interface_sites_released"] = len(released)
        row["interface_released_imbalance"] = abs(imbalance) / scale
        contrast_rows.append(row)
        checks.append((f"contrast {label}: stable at 1.0 x limit, limit < 10 % conservative, stable after release",
                       row["stable"] and 1.0 <= row["largest_stable_factor"] < 1.1 and not row["stable_at_1.1"]
                       and row["interface_released_stable"] and row["interface_released_imbalance"] <= 1e-6))
    # --- ν up to 0.49 in plane strain.
    nu_rows = []
    for nu in (0.0, 0.25, 0.35, 0.45, 0.49):
        material = replace(pmma, name=f"pmma nu={nu}", nu=nu)
        strip = rectangle(50 * H, H, 50, 1)
        strip_problem = Problem(strip, (material,), "plane_strain", (Symmetry("top", 1), Symmetry("bottom", 1)))
        closed = H / material.c_d("plane_strain")          # the lumped-mass chain: ω_max = 2 c_d / h
        computed = _numpy_backend(strip_problem).critical_dt()
        row = {"nu": nu, "c_d": material.c_d("plane_strain"), "strip_limit": computed, "strip_closed_form": closed,
               "strip_ratio": computed / closed}
        for cell_type in ("quad", "tri"):
            mesh = rectangle(sizes.dt_cells * H, sizes.dt_cells * H, sizes.dt_cells, sizes.dt_cells,
                             cell_type=cell_type)
            base = Problem(mesh, (material,), "plane_strain")
            problem = replace(base, loads=(white_noise_velocity(mesh, node_masses(base), 31, "plane_strain"),))
            square = _stability_row(problem, sizes, f"nu {nu} {cell_type}")
            row[cell_type] = {k: square[k] for k in ("dt_limit", "stable", "largest_stable_factor", "stable_at_1.1",
                                                     "element_bound_ratio")}
            row[cell_type]["limit_times_cd_over_h"] = square["dt_limit"] * material.c_d("plane_strain") / H
        nu_rows.append(row)
        # Lanczos to 1e-10, rounded to the safe side: the strip limit is h/c_d to 1e-8.
        checks.append((f"nu = {nu}: strip limit = h/c_d, squares stable at 1.0 x and < 10 % conservative",
                       abs(row["strip_ratio"] - 1.0) <= 1e-8 and row["strip_ratio"] <= 1.0 + 1e-14
                       and all(row[c]["stable"] and 1.0 <= row[c]["largest_stable_factor"] < 1.1
                               and not row[c]["stable_at_1.1"] for c in ("quad", "tri"))))
    if echo:
        echo("  nu sweep: strip limit / (h/c_d) = " + ", ".join(f"{r['strip_ratio']:.10f}" for r in nu_rows))
    # --- Graded mesh: cell sizes over three decades.
    h_fine = H
    h_coarse = 1000.0 * H
    lines = graded_coords(0.0, 6000.0 * H, h_fine, h_coarse, 0.0, 2.0 * H, ratio=1.3)
    graded = rectangle(0, 0, 0, 0, x_coords=lines, y_coords=lines)
    sizes_span = float(np.diff(lines).max() / np.diff(lines).min())
    base = Problem(graded, (pmma,), "plane_strain")
    problem = replace(base, loads=(white_noise_velocity(graded, node_masses(base), 41, "plane_strain"),))
    graded_row = _stability_row(problem, sizes, "graded")
    graded_row["size_span"] = sizes_span
    graded_row["limit_times_cd_over_hmin"] = graded_row["dt_limit"] * pmma.c_d("plane_strain") / h_fine
    checks.append((f"graded mesh (sizes over {sizes_span:.0f}:1): stable at 1.0 x, limit < 10 % conservative",
                   sizes_span >= 999.0 and graded_row["stable"] and 1.0 <= graded_row["largest_stable_factor"] < 1.1
                   and not graded_row["stable_at_1.1"]))
    if echo:
        for row in contrast_rows + [graded_row]:
            echo(f"  {row['case']}: limit {row['dt_limit']:.4g} s, largest stable factor "
                 f"{row['largest_stable_factor']:.6f}, element bound / limit {row['element_bound_ratio']:.3f}")
    return {"tau": tau_rows, "contrast": contrast_rows, "nu": nu_rows, "graded": graded_row, "checks": checks}


# ======================================================================== study: precision
def _run_case(name: str, overrides, precision: str, out: Path) -> dict:
    """Run a built-in case with the numpy backend in ``precision`` into folder ``out``; summary, series,
    wall time."""
    import h5py

    from icrit.model.case import load_case
    from icrit.results.files import ResultsWriter
    from icrit.run.orchestrator import Orchestrator
    from icrit.setups import build_setup

    case = load_case(name, list(overrides))
    setup = build_setup(case)
    setup.backend_options = {**setup.backend_options, "precision": precision}
    started = wallclock.perf_counter()
    summary = Orchestrator(setup, "numpy", out, store=ResultsWriter, case_name=case.name, case_hash=case.hash,
                           parameters=case.data, progress=False).run(overwrite=True)
    wall = wallclock.perf_counter() - started
    with h5py.File(out / "results.h5", "r") as f:
        series = {"time": f["time"][:]}
        if "crack/sif" in f:
            series["sif"] = f["crack/sif"][:]
        for key in ("kinetic", "strain", "external", "released", "conserved"):
            series[key] = f[f"energy/{key}"][:]
    return {"summary": summary, "series": series, "wall_time_s": wall}


def _advance_speed(n_cells: int, precision: str, with_criterion: bool, element_steps: int, repeats: int = 3) -> float:
    """Element-steps per second of the numpy backend on a square Q4 plane-strain mesh (best of ``repeats``)."""
    from icrit.rules.element import ElementStressRule

    side = max(2, int(round(math.sqrt(n_cells))))
    mesh = rectangle(side * H, side * H, side, side)
    base = Problem(mesh, (MATERIAL,), "plane_strain")
    problem = replace(base, loads=(smooth_velocity(mesh, node_masses(base), "plane_strain"),))
    backend = _numpy_backend(problem, precision=precision)
    dt = 0.9 * backend.critical_dt()
    backend.start(dt)
    rule = ElementStressRule(directions=("x", "y"), action="none")
    rule.attach(backend, problem, dt)
    step = 0
    best = 0.0
    steps = max(5, int(element_steps / mesh.n_cells))
    for _ in range(repeats + 1):                    # the first round warms up (JIT, caches)
        started = wallclock.perf_counter()
        for _ in range(steps):
            backend.advance(1)
            step += 1
            if with_criterion:
                rule.after_substep(backend, step)
        best = max(best, mesh.n_cells * steps / (wallclock.perf_counter() - started))
    return best


def precision_study(sizes: Sizes, runs_dir: Path, echo=None) -> dict:
    """float32 against float64: speed and error on strength-rate and freund, energy drift."""
    speed = {}
    for with_criterion in (False, True):
        label = "backend + criterion" if with_criterion else "backend"
        f64 = _advance_speed(sizes.speed_cells, "float64", with_criterion, sizes.speed_element_steps)
        f32 = _advance_speed(sizes.speed_cells, "float32", with_criterion, sizes.speed_element_steps)
        speed[label] = {"float64": f64, "float32": f32, "speed_up": f32 / f64}
    cases: list[dict] = []
    for name, overrides in (("strength-rate", ()), ("strength-rate", sizes.slow_ramp_overrides),
                            ("freund", sizes.freund_overrides)):
        runs = {p: _run_case(name, overrides, p, runs_dir / f"{name}-{len(cases)}-{p}") for p in ("float64", "float32")}
        s64, s32 = runs["float64"]["summary"], runs["float32"]["summary"]
        row = {"case": name, "overrides": list(overrides), "substeps": s64["n_substeps"],
               "wall_float64_s": runs["float64"]["wall_time_s"], "wall_float32_s": runs["float32"]["wall_time_s"],
               "speed_up": runs["float64"]["wall_time_s"] / runs["float32"]["wall_time_s"]}
        if name == "strength-rate":
            row.update(error_float64=s64["relative_error"], error_float32=s32["relative_error"],
                       difference=abs(s32["fracture_time"] - s64["fracture_time"]) / s64["fracture_time"],
                       goal=1e-2)
        else:
            t = runs["float64"]["series"]["time"]
            k64, k32 = runs["float64"]["series"]["sif"], runs["float32"]["series"]["sif"]
            material = get_material("homalite-100")
            window = t > 5 * material.d / 2 / material.c_d("plane_strain")
            row.update(error_float64=s64["relative_error_K"], error_float32=s32["relative_error_K"],
                       difference=abs(s32["fracture_time_K"] - s64["fracture_time_K"]) / s64["fracture_time_K"],
                       sif_max_difference=float(np.max(np.abs(k32[window] - k64[window]) / np.abs(k64[window]))),
                       goal=2e-2)
            row["sif_curves"] = (t, k64, k32)
        e64, e32 = runs["float64"]["series"], runs["float32"]["series"]
        for p, e in (("float64", e64), ("float32", e32)):
            balance = e["conserved"] + e["released"] - e["external"]
            scale = np.maximum(np.abs(e["external"]), np.abs(e["kinetic"]) + e["strain"]).max()
            row[f"energy_balance_{p}"] = float(np.abs(balance - balance[0]).max() / max(scale, 1e-300))
        cases.append(row)
        if echo:
            echo(f"  precision {name} {' '.join(overrides)}: float32 - float64 difference {row['difference']:.2e}, "
                 f"errors {row['error_float64']:.2e} / {row['error_float32']:.2e}, speed-up {row['speed_up']:.2f}")
    # Energy drift of a long free run in float32.
    mesh = _square("quad", sizes.long_cells, True, seed=11)
    base = Problem(mesh, (MATERIAL,), "plane_strain")
    problem = replace(base, loads=(smooth_velocity(mesh, node_masses(base), "plane_strain"),))
    drift = {}
    for p in ("float64", "float32"):
        backend = _numpy_backend(problem, precision=p)
        backend.start(0.9 * backend.critical_dt())
        e0 = backend.initial_energy()
        _, _, total = _run_sampled(backend, sizes.long_substeps // 10, samples=50)
        drift[p] = float(np.abs(total / e0 - 1).max())
    checks = [("precision: float32 runs the cases within their accuracy goals",
               all(max(row["error_float32"], row["difference"]) < row["goal"] for row in cases))]
    holds = all(max(row["error_float32"], row["difference"]) < 0.1 * row["goal"] for row in cases)
    worth = speed["backend + criterion"]["speed_up"] >= 1.25
    decision = ("float32 would hold the accuracy goals" if holds else "float32 misses 1/10 of an accuracy goal") + \
        (" and is clearly faster" if worth else " but is not clearly faster (speed-up < 1.25)") + \
        ("; float64 stays the default" if not (holds and worth) else "; float32 could be the default")
    if echo:
        echo(f"  precision speed-up {speed['backend']['speed_up']:.2f} (backend), "
             f"{speed['backend + criterion']['speed_up']:.2f} (with criterion); energy drift over "
             f"{sizes.long_substeps // 10} substeps {drift['float64']:.1e} / {drift['float32']:.1e}: {decision}")
    return {"speed": speed, "cases": cases, "energy_drift": drift, "decision": decision, "checks": checks}


# ======================================================================== report
#: The studies, in the order they run and are reported.
STUDIES = ("dt_limit", "long_run", "releases", "extreme", "precision")


def _plain(value):
    """JSON-ready copy: numpy scalars to Python, arrays and curves dropped."""
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()
                if k not in ("curves", "series", "sif_curves", "strain_history")}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, np.ndarray):
        return None
    if isinstance(value, (np.bool_,)):
        return bool(value)
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, np.floating):
        return float(value)
    if isinstance(value, float) and not math.isfinite(value):
        return str(value)
    return value


def _fmt(x, digits=3) -> str:
    if x is None:
        return "-"
    if isinstance(x, bool):
        return "yes" if x else "no"
    if isinstance(x, (int, np.integer)):
        return str(int(x))
    if isinstance(x, str):
        return x
    x = float(x)
    if x == 0.0:
        return "0"
    if 1e-3 <= abs(x) < 1e5:
        return f"{x:.{digits + 1}g}"
    return f"{x:.{digits - 1}e}"


def _table(header, rows) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(_fmt(c) if not isinstance(c, str) else c for c in row) + " |" for row in rows]
    return "\n".join(lines)


def markdown_report(report: dict) -> str:
    """The stress-test report as Markdown tables."""
    r = report["results"]
    sizes = report["sizes"]
    parts = [f"# icrit stress test ({report['mode']})", "",
             f"{report['n_passed']} of {report['n_checks']} checks passed; wall time {report['wall_time_s']:.0f} s; "
             f"numpy backend, icrit {report['icrit_version']}.", ""]
    if "dt_limit" in r:
        rows = []
        for row in r["dt_limit"]["rows"]:
            runs = row["runs"]
            rows.append([row["cell"], row["analysis"], row["mesh"], row["dt_limit"], row["element_bound_ratio"],
                         " / ".join(_fmt(runs[str(f)]["max_strain_over_E0"]) for f in STABLE_FACTORS),
                         max(runs[str(f)]["energy_drift"] for f in STABLE_FACTORS[:3]), runs["1.0"]["energy_drift"],
                         row["refused_above"],
                         f"{row['forced']['caught_at_substep']} / {row['forced_smooth']['caught_at_substep']}",
                         f"{row['forced']['substeps_after_onset']} / {row['forced_smooth']['substeps_after_onset']}",
                         f"{row['largest_stable_factor']:.7f}"])
        parts += ["## Time-step limit", "",
                  f"White-noise initial velocity (every mode excited), {sizes['dt_substeps']} substeps per run. "
                  "S/E0: largest strain energy over the initial energy; a stable run keeps S/E0 <= 1/(1 - r²) "
                  "(4/3, 5.3, 50 at r = 0.5, 0.9, 0.99; at r = 1 the top mode is marginal and its amplitude "
                  "grows to ~1/sqrt(δ), δ the limit's safety margin of ~1e-10, but does not grow without bound). "
                  "Forced 1.05 x: substep at which the growth check stops the run from white noise / from a smooth "
                  "field, and substeps after the strain energy first exceeded 10 E0. Largest stable factor: "
                  f"bisection over {sizes['bisect_substeps']} substeps per trial, resolution "
                  f"{sizes['bisect_resolution']:g} (a factor 1 + δ is unstable but grows as exp(N sqrt(8δ)), too "
                  "slowly to show within N substeps when δ is below the resolution).", "",
                  _table(["cell", "analysis", "mesh", "Δt limit (s)", "element bound / limit",
                          "S/E0 at 0.5 / 0.9 / 0.99 / 1.0", "energy drift ≤ 0.99", "energy drift at 1.0",
                          "1.05 refused", "forced 1.05 caught at", "substeps after onset",
                          "largest stable factor"], rows), ""]
    if "long_run" in r:
        rows = [[row["cell"], row["cells"], row["substeps"], row["shadow_energy_drift"], row["drift_bound"],
                 EPS * math.sqrt(row["substeps"]),
                 f"{_fmt(row['physical_energy_oscillation_first_half'])} / "
                 f"{_fmt(row['physical_energy_oscillation_second_half'])}",
                 row["momentum_drift"], row["angular_momentum_drift"], row["wall_time_s"]]
                for row in r["long_run"]["rows"]]
        parts += ["## Long runs", "",
                  "Free vibration (distorted mesh, smooth initial field without rigid motion), Δt = 0.9 x limit, no "
                  "load or damping. Central differences conserve the leapfrog (shadow) energy ½v₋ᵀMv₊ + ½uᵀKu exactly "
                  "in exact arithmetic, so its drift is round-off: relative errors of order ε per substep with "
                  "varying signs, a random walk ~ε√N, at worst ~εN. Checked bound: 10 ε N. The full-step energy "
                  "½vᵀMv + ½uᵀKu differs from it by a bounded O((ωΔt)²) oscillation (first / second half of the "
                  "run). Momenta relative to Σm|v| (angular: × the model size).", "",
                  _table(["cell", "cells", "substeps", "shadow-energy drift", "bound 10εN", "ε√N",
                          "full-step energy oscillation (1st / 2nd half)", "momentum drift",
                          "angular momentum drift", "wall (s)"], rows), ""]
    if "releases" in r:
        rows = [[run["action"], run["cells"], run["substeps"], ", ".join(f"{k} {v}" for k, v in run["events"].items()),
                 run["external_work"], run["kinetic"], run["strain"], run["released"], run["dissipated"],
                 run["max_relative_imbalance"]] for run in r["releases"]["runs"]]
        storms = [[s["kind"], s["changed"], s["dt_basis"], s["dt"], s["substeps_after"],
                   "caught at substep " + str(s["caught_at_substep"]) if s["caught_at_substep"] else "stable",
                   s["booked_energy"], s["max_relative_imbalance"], s["finite"]] for s in r["releases"]["storms"]]
        parts += ["## Releases", "",
                  "Split-node Q4 plate (cells of size d, PMMA), edge notch, top and bottom pulled apart at constant "
                  "speed (a tensile ramp of nominal rate 4e12 Pa/s); "
                  "criterion (5) on σxx and σyy releases couple sets (ties) or kills cells (erode); Δt = 0.9 x the "
                  "element bound (what fracture runs use). Energies in J per m of thickness. Imbalance: "
                  "|kinetic + strain + released + dissipated − external − initial| over the energy scale, the "
                  "largest at any substep. A release books 0 (u, v and momentum carried over: the freed strain "
                  "energy turns into kinetic energy of the opening faces); a kill books the strain and kinetic "
                  "energy of what it removes.", "",
                  _table(["action", "cells", "substeps", "events", "external work", "kinetic", "strain", "released",
                          "dissipated", "max imbalance"], rows), "",
                  "Storms: every couple set (release, direction both) or every cell (kill) of a central block "
                  "changed in one substep at half of σc, then as many substeps again. With Δt from the tied limit "
                  "a full release can exceed the stability limit of the released mesh: the growth check catches "
                  "it (that is why fracture runs take Δt from the element bound).", "",
                  _table(["storm", "changed", "Δt from", "Δt (s)", "substeps after", "outcome", "booked (J)",
                          "max imbalance", "finite state"], storms), ""]
    if "extreme" in r:
        ex = r["extreme"]
        rows = [[row["tau_over_dt"], row["branch"], row["substeps"], row["fracture_time"], row["closed_form"],
                 row["relative_error"], row["error_vs_interpolated_closed_form"], row["block_size"],
                 row["n_blocks"], row["bytes_per_quantity"], row["stated_bytes_per_quantity"]] for row in ex["tau"]]
        parts += ["## Extreme parameters", "", "### τ/Δt (strength-rate through the whole pipeline)", "",
                  "τ = 1 ns (so that Δt = 2τ is below the stability limit), fast branch σ̇ = 8σc/τ (t* = τ/2) and "
                  "slow branch σ̇ = σc/(2τ) (t* = 2.5τ). The criterion interpolates W linearly between substeps; "
                  "against the closed form sampled at the substeps and interpolated the same way the error is "
                  "round-off, and it is the interpolation that separates the event from t* when Δt is not small "
                  "against t* (Δt²/(8t*) on the fast branch). Memory: bytes per quantity against the stated "
                  "8(2R+6) (block mode) or 8(R+4) (exact mode), R <= 32.", "",
                  _table(["τ/Δt", "branch", "substeps", "t event (s)", "t* (s)", "error vs t*",
                          "error vs sampled closed form", "block b", "blocks R", "bytes/quantity", "stated"], rows), ""]
        rows = [[row["case"], row["cells"], row["dt_limit"], row["element_bound_ratio"], row["stable"],
                 row["max_strain_over_E0"], row["energy_drift"], f"{row['largest_stable_factor']:.6f}",
                 row["interface_sites_released"], row["interface_released_stable"],
                 row["interface_released_imbalance"]] for row in ex["contrast"]]
        parts += ["### E contrast across a tied interface", "",
                  f"Split-node Q4 block, stiff left half tied to PMMA; white-noise start; {sizes['extreme_substeps']} "
                  "substeps at 1.0 x the computed limit; then the interface released and run at 0.9 x the element "
                  "bound.", "",
                  _table(["pair", "cells", "Δt limit (s)", "element bound / limit", "stable at 1.0",
                          "S/E0", "energy drift", "largest stable factor", "interface sites released",
                          "stable after release", "imbalance after release"], rows), ""]
        rows = [[row["nu"], row["c_d"], row["strip_limit"], row["strip_closed_form"], f"{row['strip_ratio']:.12f}",
                 row["quad"]["limit_times_cd_over_h"], f"{row['quad']['largest_stable_factor']:.6f}",
                 row["tri"]["limit_times_cd_over_h"], f"{row['tri']['largest_stable_factor']:.6f}"]
                for row in ex["nu"]]
        parts += ["### ν up to 0.49 (plane strain)", "",
                  "Uniaxial-strain strip (50 x 1 Q4): the lumped-mass chain has ω_max = 2c_d/h, so the limit is "
                  "h/c_d, which shrinks as c_d = sqrt((λ+2μ)/ρ) grows with ν. Squares: the computed limit × c_d/h "
                  "and the bisection's largest stable factor.", "",
                  _table(["ν", "c_d (m/s)", "strip limit (s)", "h/c_d (s)", "ratio", "Q4 limit·c_d/h",
                          "Q4 largest stable", "T3 limit·c_d/h", "T3 largest stable"], rows), ""]
        g = ex["graded"]
        parts += ["### Graded mesh", "",
                  _table(["cells", "size span", "Δt limit (s)", "limit·c_d/h_min", "element bound / limit",
                          "stable at 1.0", "S/E0", "largest stable factor"],
                         [[g["cells"], g["size_span"], g["dt_limit"], g["limit_times_cd_over_hmin"],
                           g["element_bound_ratio"], g["stable"], g["max_strain_over_E0"],
                           f"{g['largest_stable_factor']:.6f}"]]), ""]
    if "precision" in r:
        pr = r["precision"]
        rows = [[label, v["float64"], v["float32"], v["speed_up"]] for label, v in pr["speed"].items()]
        cases = [[row["case"] + (" " + " ".join(row["overrides"]) if row["overrides"] else ""), row["substeps"],
                  row["error_float64"], row["error_float32"], row["difference"], row.get("sif_max_difference"),
                  row["goal"], row["energy_balance_float64"], row["energy_balance_float32"], row["speed_up"]]
                 for row in pr["cases"]]
        parts += ["## Precision (float32 state)", "",
                  f"Speed: element-steps per second on a {sizes['speed_cells']}-cell square Q4 mesh, best of three.",
                  "", _table(["measurement", "float64", "float32", "speed-up"], rows), "",
                  "Cases: error of the fracture time against the closed form (strength-rate) or of the time by "
                  "criterion (3) (freund); difference float32 − float64; for freund also the largest relative "
                  "difference of K_I(t); energy balance error over the run.", "",
                  _table(["case", "substeps", "error float64", "error float32", "float32 − float64",
                          "K_I difference", "goal", "balance float64", "balance float32", "run speed-up"], cases), "",
                  f"Energy drift of a free run over {sizes['long_substeps'] // 10} substeps: "
                  f"{_fmt(pr['energy_drift']['float64'])} (float64), {_fmt(pr['energy_drift']['float32'])} "
                  f"(float32). Decision: {pr['decision']}.", ""]
    parts += ["## Checks", ""] + [f"- {'PASS' if ok else 'FAIL'}: {name}" for name, ok in report["checks"]] + [""]
    return "\n".join(parts)


def _plots(results: dict, out: Path) -> list:
    """PNG figures of the studies that ran; returns their file names."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    written = []

    def save(fig, name):
        fig.tight_layout()
        fig.savefig(out / name, dpi=110)
        plt.close(fig)
        written.append(name)

    if "dt_limit" in results:
        fig, ax = plt.subplots(figsize=(7, 4.5))
        for label, (steps, ratio) in results["dt_limit"]["curves"].items():
            ax.semilogy(steps, np.maximum(ratio, 1e-300), label=f"{label} x limit", marker="." if "forced" in label
                        else None)
        ax.set_xscale("log")
        ax.set_xlabel("substep")
        ax.set_ylabel("strain energy / initial energy")
        ax.set_title("Q4, plane strain, distorted mesh, white-noise start")
        ax.legend()
        save(fig, "dt_limit.png")
    if "long_run" in results:
        fig, ax = plt.subplots(figsize=(7, 4.5))
        for cell, (steps, shadow, _physical, momentum) in results["long_run"]["curves"].items():
            ax.loglog(steps, np.maximum(np.abs(shadow), 1e-17), label=f"{cell}: shadow energy drift")
            ax.loglog(steps, np.maximum(momentum, 1e-17), "--", label=f"{cell}: momentum drift")
        steps = np.array(results["long_run"]["curves"]["quad"][0], dtype=float)
        ax.loglog(steps, 10 * EPS * steps, "k:", label="10 ε N")
        ax.loglog(steps, EPS * np.sqrt(steps), "k-.", label="ε √N")
        ax.set_xlabel("substep")
        ax.set_ylabel("relative drift")
        ax.legend(fontsize=8)
        save(fig, "long_run.png")
    if "releases" in results:
        fig, axes = plt.subplots(1, 2, figsize=(11, 4.5))
        for ax, run in zip(axes, results["releases"]["runs"], strict=True):
            s = run["series"]
            t = s["time"] * 1e6
            for key in ("kinetic", "strain", "released", "external"):
                ax.plot(t, s[key], label=key)
            ax.plot(t, s["kinetic"] + s["strain"] + s["released"], "k:", label="kinetic + strain + released")
            ax.set_xlabel("t (µs)")
            ax.set_ylabel("energy (J/m)")
            ax.set_title(f"action = {run['action']}: max imbalance {run['max_relative_imbalance']:.1e}")
            ax.legend(fontsize=8)
        save(fig, "releases.png")
    if "precision" in results:
        curves = [row["sif_curves"] for row in results["precision"]["cases"] if "sif_curves" in row]
        if curves:
            t, k64, k32 = curves[0]
            fig, axes = plt.subplots(1, 2, figsize=(11, 4.5))
            axes[0].plot(t * 1e6, k64 / 1e6, label="float64")
            axes[0].plot(t * 1e6, k32 / 1e6, "--", label="float32")
            axes[0].set_xlabel("t (µs)")
            axes[0].set_ylabel("K_I (MPa√m)")
            axes[0].legend()
            ok = np.abs(k64) > 0.05 * np.abs(k64).max()
            axes[1].semilogy(t[ok] * 1e6, np.maximum(np.abs(k32[ok] - k64[ok]) / np.abs(k64[ok]), 1e-17))
            axes[1].set_xlabel("t (µs)")
            axes[1].set_ylabel("|K32 − K64| / K64")
            fig.suptitle("freund: float32 against float64")
            save(fig, "precision.png")
    return written


def run_stress_test(out, sizes: Sizes = QUICK, studies=STUDIES, echo=None) -> dict:
    """Run the studies, write ``stress_test.json``, ``stress_test.md`` and plots into ``out``.

    Parameters
    ----------
    out : path
        Folder of the report (created); the case runs of the extreme and precision studies
        go to ``out/runs``. Nothing is written elsewhere.
    sizes : Sizes
        :data:`QUICK` or :data:`FULL`.
    studies : sequence of str
        A subset of :data:`STUDIES`.
    echo : callable, optional
        Progress lines go there.

    Returns
    -------
    dict
        The report (as written to JSON), with ``checks`` a list of (name, passed).
    """
    from icrit import __version__

    out = Path(out)
    for name in studies:
        if name not in STUDIES:
            raise InputError("stress-test study", name, ", ".join(STUDIES))
    out.mkdir(parents=True, exist_ok=True)
    runs_dir = out / "runs"
    started = wallclock.perf_counter()
    results = {}
    for name in STUDIES:
        if name not in studies:
            continue
        t0 = wallclock.perf_counter()
        if echo:
            echo(f"{name} ...")
        if name == "dt_limit":
            results[name] = dt_limit_study(sizes, echo)
        elif name == "long_run":
            results[name] = long_run_study(sizes, echo)
        elif name == "releases":
            results[name] = release_study(sizes, echo)
        elif name == "extreme":
            results[name] = extreme_study(sizes, runs_dir, echo)
        else:
            results[name] = precision_study(sizes, runs_dir, echo)
        results[name]["wall_time_s"] = wallclock.perf_counter() - t0
    checks = [(n, bool(ok)) for study in results.values() for n, ok in study["checks"]]
    figures = _plots(results, out)
    report = {"mode": "quick" if sizes == QUICK else ("full" if sizes == FULL else "custom"),
              "icrit_version": __version__, "sizes": asdict(sizes), "studies": list(results),
              "wall_time_s": wallclock.perf_counter() - started, "n_checks": len(checks),
              "n_passed": sum(ok for _, ok in checks), "checks": checks, "figures": figures,
              "results": results}
    (out / "stress_test.md").write_text(markdown_report(report))
    plain = _plain(report)
    (out / "stress_test.json").write_text(json.dumps(plain, indent=2))
    return plain


@click.command("stress-test")
@click.option("--quick", is_flag=True, help="The CI-sized subset (well under two minutes).")
@click.option("--out", "out", type=click.Path(file_okay=False, path_type=Path), default=Path("stress-test"),
              show_default=True, help="Folder of the report (stress_test.json, stress_test.md, plots, runs/).")
@click.option("--only", "only", multiple=True, type=click.Choice(STUDIES),
              help="Run only this study (repeatable); default: all.")
def stress_test_command(quick, out, only):
    """Numerical stability under stress: time-step limit, long runs, releases, extreme parameters, precision.

    Writes OUT/stress_test.json and OUT/stress_test.md (the tables) and PNG plots; exits with an
    error if a check fails. The full run takes a few minutes, --quick well under two.
    """
    try:
        report = run_stress_test(out, QUICK if quick else FULL, only or STUDIES, echo=click.echo)
    except IcritError as exc:
        raise click.ClickException(str(exc)) from None
    click.echo(f"written {out / 'stress_test.md'}, {out / 'stress_test.json'} and {len(report['figures'])} plots: "
               f"{report['n_passed']} of {report['n_checks']} checks passed ({report['wall_time_s']:.0f} s)")
    failed = [name for name, ok in report["checks"] if not ok]
    if failed:
        raise click.ClickException("failed checks: " + "; ".join(failed))


#: Commands picked up by ``icrit`` (see :data:`icrit.cli.COMMAND_MODULES`).
COMMANDS = [stress_test_command]
