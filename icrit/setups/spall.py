"""Spall: a flyer plate hits a target plate of the same material (case ``spall``).

``flyer-plate`` (case ``spall``)
    A strip in uniaxial strain (symmetry u_y = 0 on its top and bottom edges):
    the flyer, ``mesh.flyer_cells`` cells of size d long (thickness h_f), on the
    left, moving at the impact speed V towards the target, ``mesh.target_cells``
    cells long (h_t > 2 h_f), at rest. Flyer and target are one mesh touching at
    t = 0; the target's cells have nodes of their own (split nodes) tied into
    couple sets, including the copies on the interface. The impact needs no
    contact algorithm: the interface sets are released by a
    :class:`~icrit.rules.interface.UnilateralContactRule` as soon as the normal stress
    across them turns tensile after having been compressive (contact without
    adhesion, exact for bodies that touch at t = 0 and do not touch again; see
    :mod:`icrit.rules.interface`). The rest of the target fractures by criterion (5) on
    σxx (:class:`~icrit.rules.element.ElementStressRule`, ``action = "ties"``: a couple set
    splits left/right). Both rules share one :class:`~icrit.discrete.couples.CoupleSets`.

Closed form (1D plane waves, c = sqrt((λ+2μ)/ρ), σ0 = ρcV/2)
    The impact sends compression −σ0 both ways. Its reflection from the flyer's
    free back face unloads the flyer, which stops, so the target carries a
    compressive pulse of length 2h_f, duration T = 2h_f/c, and the interface
    opens at t = T (the flyer at rest: all momentum went into the target). At
    distance x from the target's free face the pulse reflects as tension: the
    stress there is −σ0 for min(2x, 2h_f)/c, zero for 2|x − h_f|/c, then +σ0 for
    min(2x, 2h_f)/c (a rectangular tensile pulse of amplitude ρcV/2 and duration
    min(2x/c, T)). Tension appears first at x = h_f, at t = (h_t + h_f)/c: the
    spall plane sits at the flyer thickness from the free face. The window
    (1/τ)∫σ dt peaks at σ0·min(T, τ)/τ, so the threshold impact speed is

        V* = 2 σc max(1, τ/T) / (ρ c).

    For T ≥ τ and V ≥ V* the criterion is first met at x = h_f at
    t* = (h_t + h_f)/c + (τ/2)(1 + σc/σ0) (the compression before the tension
    counts with its sign); in the continuum it is met at that same instant over
    the band |x − h_f| <= (cτ/2)(1 − σc/σ0), which shrinks to the plane x = h_f
    at the threshold. :func:`first_crossing` evaluates the window of this history
    exactly for any T and V (also T < τ, where near the threshold the first
    crossing lies at x = h_f + c(τ − T)/2). The history holds at x < h_t − h_f
    until the wave reflected from the opened interface arrives at (3h_t − x)/c;
    that wave is compressive and can only lower the window, and new tension
    forms only after 3h_t/c, where the run ends at the latest.

    The criterion of a couple set is the window of the stress averaged over the two
    cells around it (2d); its fronts rise over 2d/c, so where T is within 2d/c of τ
    the peak falls below σ0·min(T, τ)/τ and the threshold of the discrete model rises
    above V* (by 9 % for PMMA at T = 1.005τ, three flyer cells).
    :func:`averaged_peak` gives that 2d-averaged closed form exactly
    (``closed_form_threshold_speed_set``); away from T ≈ τ it equals V*.

Time step
    ``time.safety`` × :func:`element_step_limit`, the stability limit of the fully
    released strip with the symmetry-held u_y removed. For quads one cell high it is
    exactly d/c: at that step central differences with lumped mass carry 1D waves
    without dispersion, and at 0.999 of it the threshold speed comes out within
    1e-4 of the closed form (measured); at 0.9 the dispersive ringing of the
    discrete pulse raises the peak criterion by 2 %, at 0.73 (the bound with u_y
    free) by 5 %. Triangles (limit 0.79 d/c) and strips more than one cell high
    (0.91 d/c) disperse accordingly.

    The price of a step this close to the limit comes after the first release: a
    cell cut free on both sides breathes at ω = 2c/d, which the step cannot
    resolve, and the leapfrog turns the strain it had when released into a
    near-Nyquist oscillation 1/cos(θ/2) times larger (cos θ = 1 − 2C², C = c·dt/d):
    ×22 at C = 0.999, ×2.3 at 0.9, ×1.4 at 0.7, ×1.15 at 0.5. The conserved energy
    stays balanced, but the stresses in such fragments, their physical energies
    (the strain energy reached 45 times the impact energy at 0.999, which the
    energy monitor stops) and further releases next to them are not physical.
    The figures above come from the dynamics up to the first release; they are
    dispersion-free at 0.999, and the case's default, 0.5, is for the fields and
    fracture patterns after it (see ``cases/spall.toml`` for the numbers).

Outputs (summary): the spall plane (distance of the first release from the
free face) and time, against the closed forms; the threshold speed from the
linearity of the run (V·σc/peak, honest only in a run without fracture: the
problem is positively homogeneous in V up to the first fracture release, the
opening of the contact interface included, since it depends only on the sign
of the stress); the opening time of the interface against T; the flyer's mean
velocity after separation and the drift of the total momentum (no external
force acts: it is conserved to round-off).
"""

from __future__ import annotations

import math

import numpy as np

from icrit.discrete import fem, timestep
from icrit.discrete.couples import CoupleSets
from icrit.discrete.dofs import cell_free_dofs, dof_codes
from icrit.discrete.loading import LoadModel
from icrit.errors import InputError
from icrit.model.case import get, optional
from icrit.model.loads import InitialVelocity, Symmetry
from icrit.model.mesh import Mesh, rectangle
from icrit.model.meshing import split_nodes
from icrit.model.problem import Problem
from icrit.rules.base import FractureRule
from icrit.rules.element import ElementStressRule
from icrit.rules.interface import UnilateralContactRule, sites_between
from icrit.run.orchestrator import Setup
from icrit.setups import register_model
from icrit.setups.common import material_from, user_dt

#: The 1D-strain idealisation of the strip.
ANALYSIS = "plane_strain"


def wave_speed(material) -> float:
    """1D-strain (dilatational) wave speed c = sqrt((λ + 2μ)/ρ) in m/s."""
    return material.c_d(ANALYSIS)


def threshold_speed(material, flyer_thickness: float) -> float:
    """Closed-form threshold impact speed V* = 2σc·max(1, τ/T)/(ρc), T = 2h_f/c, in m/s.

    Examples
    --------
    >>> from icrit.model.materials import get_material
    >>> m = get_material("pmma-ballistic")
    >>> v_long = threshold_speed(m, 10 * m.d)                   # T > tau: 2 sigma_c / (rho c)
    >>> round(v_long / (2 * m.sigma_c / (m.rho * wave_speed(m))), 12)
    1.0
    """
    c = wave_speed(material)
    T = 2.0 * flyer_thickness / c
    return 2.0 * material.sigma_c * max(1.0, material.tau / T) / (material.rho * c)


def _window_first_crossing(intervals, tau: float, level: float) -> np.ndarray:
    """First time the window (1/τ)∫_{t-τ}^t σ dt' reaches ``level`` for piecewise-constant σ.

    ``intervals``: list of (start, end, value) arrays (one row per position). The window
    is piecewise linear in t with kinks at the interval ends and the ends + τ, so the
    first crossing is found exactly between consecutive kinks. NaN where never reached.
    """
    starts = [a for a, _, _ in intervals]
    ends = [b for _, b, _ in intervals]
    kinks = np.sort(np.column_stack(starts + ends + [a + tau for a in starts] + [b + tau for b in ends]), axis=1)

    def window(t):
        total = np.zeros_like(t)
        for a, b, value in intervals:
            overlap = np.clip(np.minimum(b[:, None], t) - np.maximum(a[:, None], t - tau), 0.0, None)
            total += value[:, None] * overlap
        return total / tau

    w = window(kinks)
    above = w >= level
    first = np.argmax(above, axis=1)
    found = above[np.arange(len(kinks)), first]
    out = np.full(len(kinks), np.nan)
    rows = np.flatnonzero(found)
    k = first[rows]
    t1, w1 = kinks[rows, k], w[rows, k]
    prev = np.maximum(k - 1, 0)
    t0, w0 = kinks[rows, prev], w[rows, prev]
    slope_ok = (k > 0) & (w1 > w0)
    out[rows] = np.where(slope_ok, t0 + (level - w0) / np.where(slope_ok, w1 - w0, 1.0) * (t1 - t0), t1)
    return out


def _point_history(material, flyer_thickness, target_thickness, speed, x):
    """Compression and tension intervals (start, end, value) of the first-pass history at x."""
    c = wave_speed(material)
    sigma0 = 0.5 * material.rho * c * speed
    arrival = (target_thickness - x) / c
    short = 2.0 * np.minimum(x, flyer_thickness) / c
    gap = 2.0 * np.abs(x - flyer_thickness) / c
    ones = np.ones_like(x)
    return [(arrival, arrival + short, -sigma0 * ones),
            (arrival + short + gap, arrival + 2 * short + gap, sigma0 * ones)]


def averaged_peak(material, flyer_thickness: float, target_thickness: float, speed: float,
                  half_width: float, n_points: int = 241, n_average: int = 64) -> float:
    """Largest window value of the stress averaged over [x − a, x + a], a = ``half_width``, in Pa.

    The criterion of a couple set is the mean of the windows of the cells around it; in
    the strip that is the window of the stress averaged over the two cells, a = d (each
    cell's centroid stress is its mean strain times λ + 2μ, exact for bilinear quads in
    uniaxial strain). The pulse fronts then rise over 2d/c instead of at once, which
    lowers the peak below σ0·min(T, τ)/τ where T and τ are within 2d/c of each other.
    The average is a midpoint rule over ``n_average`` points (each a piecewise-constant
    history, so the window of the sum is piecewise linear and its peak is found at the
    kinks exactly); positions x run over [a, h_t − h_f − a].

    Examples
    --------
    >>> from icrit.model.materials import get_material
    >>> m = get_material("pmma-ballistic")
    >>> V = threshold_speed(m, 10 * m.d)
    >>> p = averaged_peak(m, 10 * m.d, 25 * m.d, V, m.d)     # T = 3.4 tau: the plateau fits
    >>> round(p / m.sigma_c, 6)
    1.0
    """
    a = float(half_width)
    x = np.linspace(a, target_thickness - flyer_thickness - a, n_points)
    offsets = (np.arange(n_average) + 0.5) / n_average * 2.0 * a - a if a > 0 else np.zeros(1)
    intervals = []
    for offset in offsets:
        for start, end, value in _point_history(material, flyer_thickness, target_thickness, speed, x + offset):
            intervals.append((start, end, value / len(offsets)))
    tau = material.tau
    kinks = np.column_stack([t for start, end, _ in intervals for t in (start, end, start + tau, end + tau)])
    total = np.zeros_like(kinks)
    for start, end, value in intervals:
        overlap = np.clip(np.minimum(end[:, None], kinks) - np.maximum(start[:, None], kinks - tau), 0.0, None)
        total += value[:, None] * overlap
    return float(total.max() / tau)


def first_crossing(material, flyer_thickness: float, target_thickness: float, speed: float,
                   n_points: int = 4001) -> dict:
    """Where and when criterion (5) is first met in the continuum (1D plane waves).

    Evaluates the window of the stress history at distance x from the target's free face
    (compression −σ0 for min(2x, 2h_f)/c from the arrival of the front at (h_t − x)/c, then
    zero for 2|x − h_f|/c, then tension +σ0 for min(2x, 2h_f)/c) on ``n_points`` positions
    x in (0, h_t − h_f], where that first-pass history holds.

    Returns
    -------
    dict
        ``time`` (s, NaN below the threshold), ``plane`` (distance from the free face of the
        middle of the band where the criterion is first met), ``band`` (its lower and upper
        ends, m), ``peak`` (largest window value, Pa).

    Examples
    --------
    >>> from icrit.model.materials import get_material
    >>> m = get_material("pmma-ballistic")
    >>> h_f = 6 * m.d
    >>> out = first_crossing(m, h_f, 16 * m.d, 1.2 * threshold_speed(m, h_f))
    >>> abs(out["plane"] - h_f) < 0.05 * m.d
    True
    """
    c = wave_speed(material)
    sigma0 = 0.5 * material.rho * c * speed
    x = np.linspace(0.0, target_thickness - flyer_thickness, n_points)[1:]
    intervals = _point_history(material, flyer_thickness, target_thickness, speed, x)
    times = _window_first_crossing(intervals, material.tau, material.sigma_c)
    T = 2.0 * flyer_thickness / c
    peak = sigma0 * min(T, material.tau) / material.tau
    if not np.any(np.isfinite(times)):
        return {"time": math.nan, "plane": math.nan, "band": (math.nan, math.nan), "peak": peak}
    t_first = float(np.nanmin(times))
    # Positions that reach it at the same instant (to round-off of the kink arithmetic).
    band = x[np.isfinite(times) & (times <= t_first + 1e-9 * material.tau)]
    return {"time": t_first, "plane": 0.5 * float(band.min() + band.max()),
            "band": (float(band.min()), float(band.max())), "peak": peak}


def element_step_limit(problem, constrained: bool = True) -> float:
    """Largest stable substep 2/max_e ω_e of the fully released mesh, in s.

    ω_e² is the largest eigenvalue of M_e⁻¹K_e of each cell alone (lumped mass), which
    bounds the assembled system whatever ties are later released: the backends' element
    bound (:func:`icrit.discrete.timestep.element_bound`), here without its rounding to the
    safe side, as a closed form. With ``constrained`` the degrees of freedom the problem
    holds (the :class:`~icrit.model.loads.Symmetry` planes) are removed from each cell
    first: in a strip one cell high (u_y held at every node) a bilinear quad then has
    ω_e = 2c/h, so the limit is exactly h/c, the step at which central differences with
    lumped mass carry 1D waves without dispersion.

    Examples
    --------
    >>> from icrit.model.case import load_case
    >>> from icrit.setups import build_setup
    >>> from icrit.model.materials import get_material
    >>> m = get_material("pmma-ballistic")
    >>> problem = build_setup(load_case("spall")).problem
    >>> round(element_step_limit(problem) * wave_speed(m) / m.d, 9)    # Courant number 1
    1.0
    """
    mesh = problem.mesh
    D = np.stack([fem.elasticity_matrix(m.E, m.nu, problem.analysis) for m in problem.materials])
    xy = mesh.points[mesh.cells]
    stiffness = fem.element_stiffness(xy, D[problem.material_of_cell], mesh.cell_type, problem.analysis,
                                      problem.thickness)
    rho = np.array([m.rho for m in problem.materials])[problem.material_of_cell]
    mass = fem.lumped_mass(xy, rho, mesh.cell_type, problem.analysis, problem.thickness)
    free = None
    if constrained:
        loads = LoadModel(problem)
        site_mass = np.bincount(problem.tie, weights=fem.node_masses(problem), minlength=mesh.n_nodes)
        code = dof_codes(problem.tie, site_mass, loaded=loads.loaded, fixed=loads.fixed, group=loads.node_group)
        free = cell_free_dofs(problem.tie[mesh.cells], code)
    return timestep.element_bound(stiffness, mass, cell_free=free, margin=0.0)


class _FirstEvent(FractureRule):
    """A rule that remembers its own earliest event (the first spall release) and the peak
    of the couple-set criterion, around an :class:`~icrit.rules.element.ElementStressRule`."""

    def __init__(self, rule: ElementStressRule):
        self.rule = rule
        self.changes_topology = rule.changes_topology
        self.first = None
        self.set_peak = -math.inf

    def alive_cells(self):
        return self.rule.alive_cells()

    def couple_sets(self):
        return self.rule.couple_sets()

    def attach(self, backend, problem, dt):
        self.rule.attach(backend, problem, dt)
        self.n_cells = problem.mesh.n_cells

    def after_substep(self, backend, step):
        events = self.rule.after_substep(backend, step)
        for event in events:
            if self.first is None or event.time < self.first.time:
                self.first = event
        # The quantity a set is released on: the mean window of the cells around it.
        groups = self.rule.groups
        if max(float(w.value.max()) for _, _, w in groups) > 0.0:
            values = np.zeros(self.n_cells)
            for _, pos, window in groups:
                values[self.rule.cells if pos is None else self.rule.cells[pos]] = window.value
            op = self.rule.couples.averaging_operator("x")
            if op.shape[0]:
                self.set_peak = max(self.set_peak, float((op @ values).max()))
        return events

    def series(self):
        return self.rule.series()

    def summary(self):
        return {**self.rule.summary(), "peak_set_criterion": self.set_peak}

    def state(self):
        return {"rule": self.rule.state(), "first": self.first, "set_peak": self.set_peak}

    def set_state(self, state):
        self.rule.set_state(state["rule"])
        self.first = state["first"]
        self.set_peak = state["set_peak"]


@register_model("flyer-plate")
def flyer_plate(case):
    data = case.data
    material = material_from(data)
    speed = get(data, "load.speed", float, low=0.0, low_open=True)
    n_flyer = get(data, "mesh.flyer_cells", int, low=1)
    n_target = get(data, "mesh.target_cells", int, low=3)
    if n_target <= 2 * n_flyer:
        raise InputError("mesh.target_cells", n_target, f"more than 2 x mesh.flyer_cells = {2 * n_flyer} "
                         "(h_t > 2 h_f: the reflected tension must form inside the target)")
    ny = get(data, "mesh.ny", int, low=1)
    cell = get(data, "mesh.cell", str, choices=("quad", "tri"))
    action = get(data, "criterion.action", str, choices=("ties", "none"))
    h = material.d
    h_f, h_t = n_flyer * h, n_target * h
    base = rectangle(h_f + h_t, ny * h, n_flyer + n_target, ny, cell_type=cell)
    centre = base.centroids()[:, 0]
    flyer = np.flatnonzero(centre < h_f)
    target = np.flatnonzero(centre > h_f)
    base = Mesh(base.points, base.cells, base.cell_type, edge_groups=base.edge_groups,
                cell_groups={"all": np.arange(base.n_cells), "flyer": flyer, "target": target})
    # The target's cells get nodes of their own: its couple sets, the interface ones included.
    mesh, tie = split_nodes(base, cells=target)
    couples = CoupleSets(mesh, tie)
    loads = (InitialVelocity((speed, 0.0), group="flyer"), Symmetry("top", 1), Symmetry("bottom", 1))
    problem = Problem(mesh, (material,), ANALYSIS, loads, tie=couples.tie,
                      description=f"flyer {n_flyer} d at {speed:g} m/s onto target {n_target} d, uniaxial strain")
    contact = UnilateralContactRule(couples, sites_between(couples, flyer, target), "x")
    # With action "none" the couple sets are only read (the set criterion's peak); nothing is released.
    fracture = _FirstEvent(ElementStressRule(directions=("x",), action=action, cells=target, couples=couples,
                                             track_peak=True, max_blocks=optional(data, "numerics.max_blocks")))

    c = wave_speed(material)
    T = 2.0 * h_f / c
    tau = material.tau
    sigma0 = 0.5 * material.rho * c * speed
    # Long enough for the peak of the window at and beyond the spall plane (arrival of the
    # reflected front at h_f, then a pulse and two windows), and no later than 3 h_t / c, when
    # the pulse, reflected again by the opened interface, returns to the free face as tension.
    t_end = min((h_t + h_f) / c + T + 2.0 * tau, 3.0 * h_t / c)
    x_free = h_f + h_t

    masses = fem.node_masses(problem)
    flyer_nodes = np.unique(mesh.cells[flyer])
    flyer_mass = float(masses[flyer_nodes].sum())
    initial_momentum = flyer_mass * speed
    record = {"flyer_velocity": [], "momentum": []}          # at every record of the run

    def flyer_velocity(backend):
        v = backend.nodal_field("velocity")[:, 0]
        value = float(masses[flyer_nodes] @ v[flyer_nodes]) / flyer_mass
        record["flyer_velocity"].append(value)
        return value

    def momentum(backend):
        value = float(masses @ backend.nodal_field("velocity")[:, 0])
        record["momentum"].append(value)
        return value

    closed = first_crossing(material, h_f, h_t, speed)
    v_star = threshold_speed(material, h_f)
    # The criterion of a couple set: the window of the stress averaged over the 2d around it.
    v_star_set = material.sigma_c / averaged_peak(material, h_f, h_t, 1.0, h)

    def post(summary):
        def number(value):                 # NaN (no crossing below the threshold) -> None in JSON
            return value if math.isfinite(value) else None

        out = {"impact_speed": speed, "flyer_thickness": h_f, "target_thickness": h_t, "wave_speed": c,
               "pulse_duration": T, "stress_amplitude": sigma0, "cell_size": h,
               "closed_form_threshold_speed": v_star, "closed_form_threshold_speed_set": v_star_set,
               "closed_form_spall_plane": number(closed["plane"]),
               "closed_form_spall_band": [number(b) for b in closed["band"]],
               "closed_form_spall_time": number(closed["time"]), "closed_form_interface_open_time": T}
        first = fracture.first
        spalled = first is not None
        out["spalled"] = spalled
        if spalled:
            plane = x_free - first.x
            out.update(spall_plane=plane, spall_time=first.time)
            if math.isfinite(closed["time"]):
                out.update(spall_plane_error=plane - closed["plane"],
                           spall_plane_error_over_d=(plane - closed["plane"]) / h,
                           spall_time_relative_error=abs(first.time - closed["time"]) / closed["time"])
        peak = summary.get("peak_set_criterion", -math.inf)
        out["peak_criterion_set"] = peak
        if (action == "none" or not spalled) and peak > 0:
            # Exact by linearity: no fracture release happened, and the contact opening depends
            # only on the sign of the stress, so every stress scales with V.
            threshold = speed * material.sigma_c / peak
            out.update(threshold_speed=threshold, threshold_relative_error=abs(threshold - v_star) / v_star,
                       threshold_relative_error_set=abs(threshold - v_star_set) / v_star_set)
        if record["momentum"]:
            p = np.asarray(record["momentum"])
            out["momentum_relative_drift"] = float(np.max(np.abs(p - initial_momentum)) / initial_momentum)
        if record["flyer_velocity"]:
            out["flyer_velocity_final_over_speed"] = record["flyer_velocity"][-1] / speed
        t_open = summary.get("interface_open_time")
        if t_open is not None:
            out["interface_open_time_relative_error"] = abs(t_open - T) / T
        return out

    # The substep: a fraction of the stability limit of the fully released strip with its held
    # dofs (the backend's released bound; see element_step_limit for the closed form h/c).
    dt = user_dt(data)
    dt_max = None
    resolution = get(data, "time.resolution", int, low=0)
    if resolution:
        dt_max = tau / resolution
    snapshots = get(data, "output.snapshots", int, low=0)
    return Setup(problem=problem, rules=[contact, fracture], t_end=t_end, dt=dt, dt_max=dt_max,
                 safety=get(data, "time.safety", float, low=0.1, high=1.0),
                 record_every=get(data, "output.record_every", int, low=0),
                 probes={"flyer_velocity": flyer_velocity, "momentum": momentum}, post=post,
                 probe_state={"record": record},        # what the probes kept, for checkpoints
                 # One more at t = 0: the reference ties and positions for renders.
                 snapshot_times=tuple(np.linspace(0.0, t_end, snapshots + 1)) if snapshots else (),
                 snapshot_fields=tuple(get(data, "output.fields", list)))
