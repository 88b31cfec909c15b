"""Spall: a flyer plate hits a target plate of the same material (the study ``spall``).

The physics is a problem description (``cases/spall.toml``): a strip in uniaxial strain
(symmetry u_y = 0 on its top and bottom edges, the ``rectangle`` generator with the column
blocks ``flyer`` and ``target``): the flyer, h_f = ``mesh.columns.flyer`` cells of size d,
on the left, moving at the impact speed V towards the target (``loads.flyer``, an initial
velocity [V, 0]), h_t = ``mesh.columns.target`` cells (h_t > 2 h_f), at rest. Flyer and
target are one mesh touching at t = 0; the target is a split-node region (its cells have
nodes of their own tied into couple sets, including the copies on the interface). The
impact needs no contact algorithm: the interface entry (kind ``interface``) releases the
interface sets by a :class:`~icrit.rules.interface.UnilateralContactRule` as soon as the
normal stress across them turns tensile after having been compressive (contact without
adhesion, exact for bodies that touch at t = 0 and do not touch again; see
:mod:`icrit.rules.interface`). The rest of the target fractures by criterion (5) on σxx
(``fracture.target``, ``action = "ties"``: a couple set splits left/right). Both rules
share one :class:`~icrit.discrete.couples.CoupleSets`.

What the study adds: the end time left at 0 (below), the spall plane and time of the
criterion's own first release (the interface opening is not fracture), the peak of the
couple-set criterion (:class:`FirstFracture`), the flyer's velocity and the total momentum as
probes, and the closed forms with the errors against them.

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

End time (``time.end = 0``)
    Long enough for the peak of the window at and beyond the spall plane (arrival of the
    reflected front at h_f, then a pulse and two windows), and no later than 3 h_t / c, when the
    pulse, reflected again by the opened interface, returns to the free face as tension:
    min((h_t + h_f)/c + T + 2τ, 3h_t/c).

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

import copy
import math

import numpy as np

from icrit.discrete import fem, timestep
from icrit.discrete.dofs import cell_free_dofs, dof_codes
from icrit.discrete.loading import LoadModel
from icrit.errors import InputError
from icrit.rules.element import ElementStressRule
from icrit.rules.observer import RuleObserver
from icrit.setups import study_plots
from icrit.setups.studies import Built, Study, Watch, entry_of, register_study, single_material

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


class FirstFracture(RuleObserver):
    """Watches the criterion of the target: its own earliest event (the first spall release; the
    interface rule's openings are not fracture) and the peak of the couple-set criterion, the mean
    window of the cells around each set, which is what a set is released on."""

    def __init__(self, rule: ElementStressRule):
        super().__init__(rule)
        #: The earliest event of the rule (``None`` before the first).
        self.first = None
        #: The largest couple-set criterion value so far, Pa.
        self.set_peak = -math.inf

    def attach(self, backend, problem, dt):
        super().attach(backend, problem, dt)
        self.n_cells = problem.mesh.n_cells

    def observe(self, events, backend, step):
        rule = self.rule
        for event in events:
            if self.first is None or event.time < self.first.time:
                self.first = event
        if rule.largest_window() > 0.0:
            values = np.zeros(self.n_cells)
            for _, pos, window in rule.groups:
                values[rule.cells if pos is None else rule.cells[pos]] = window.value
            op = rule.couples.averaging_operator("x")
            if op.shape[0]:
                self.set_peak = max(self.set_peak, float((op @ values).max()))

    def own_summary(self):
        first = self.first
        return {"peak_set_criterion": self.set_peak, "first_fracture_time": first.time if first else None,
                "first_fracture_x": first.x if first else None, "first_fracture_y": first.y if first else None}

    def own_state(self):
        return {"first": self.first, "set_peak": self.set_peak}

    def set_own_state(self, state):
        self.first, self.set_peak = state["first"], state["set_peak"]


# ------------------------------------------------------------------ the study
def _plates(data: dict) -> tuple[int, int]:
    """The flyer's and the target's thickness in cells (``mesh.columns``), the target thicker than 2 h_f."""
    columns = data["mesh"]["columns"]
    for name in ("flyer", "target"):
        if name not in columns:
            raise InputError(f"mesh.columns.{name}", "missing", "the column blocks {flyer = n_f, target = n_t} "
                             "(the study 'spall' reads the plates' thicknesses from them)")
    n_flyer, n_target = columns["flyer"], columns["target"]
    if n_target <= 2 * n_flyer:
        raise InputError("mesh.columns.target", n_target, f"more than 2 x mesh.columns.flyer = {2 * n_flyer} "
                         "(h_t > 2 h_f: the reflected tension must form inside the target)")
    return n_flyer, n_target


def _impact_speed(data: dict) -> float:
    """V of ``loads.flyer``: a uniform initial velocity [V, 0] towards the target, V > 0."""
    flyer = entry_of(data, "loads", "flyer", "initial_velocity", "spall")
    vx, vy = flyer["value"]
    if flyer["gradient"] or vy != 0.0 or not vx > 0:
        raise InputError("loads.flyer.value", flyer["value"], "a uniform velocity [V, 0.0] with V > 0 m/s "
                         "(the flyer moves along x onto the target)")
    return float(vx)


def _geometry(data: dict, materials: dict) -> dict:
    """Thicknesses, wave speed, pulse duration and stress amplitude of the impact."""
    material = single_material(materials, "spall")
    n_flyer, n_target = _plates(data)
    h = material.d / data["mesh"]["cells_per_d"]
    c = wave_speed(material)
    speed = _impact_speed(data)
    return {"material": material, "h": h, "h_f": n_flyer * h, "h_t": n_target * h, "c": c, "speed": speed,
            "T": 2.0 * n_flyer * h / c, "sigma0": 0.5 * material.rho * c * speed}


def _prepare(data: dict, materials: dict) -> dict:
    g = _geometry(data, materials)
    entry_of(data, "fracture", "interface", "interface", "spall")
    entry_of(data, "fracture", "target", "split-node", "spall")
    if data["body"]["analysis"] != ANALYSIS:
        raise InputError("body.analysis", data["body"]["analysis"], f"{ANALYSIS!r} (the strip is in uniaxial strain)")
    out = copy.deepcopy(data)
    if out["time"]["end"] == 0.0:
        tau = g["material"].tau
        out["time"]["end"] = min((g["h_t"] + g["h_f"]) / g["c"] + g["T"] + 2.0 * tau, 3.0 * g["h_t"] / g["c"])
    return out


def _watch(data: dict, materials: dict, built: Built) -> Watch:
    problem = built.problem
    mesh = problem.mesh
    speed = _impact_speed(data)
    masses = fem.node_masses(problem)
    flyer_nodes = np.unique(mesh.cells[mesh.cell_groups["flyer"]])
    flyer_mass = float(masses[flyer_nodes].sum())
    record: dict = {"flyer_velocity": [], "momentum": [], "initial_momentum": flyer_mass * speed}

    def flyer_velocity(backend):
        v = backend.nodal_field("velocity")[:, 0]
        value = float(masses[flyer_nodes] @ v[flyer_nodes]) / flyer_mass
        record["flyer_velocity"].append(value)
        return value

    def momentum(backend):
        value = float(masses @ backend.nodal_field("velocity")[:, 0])
        record["momentum"].append(value)
        return value

    rules = tuple(FirstFracture(rule) if isinstance(rule, ElementStressRule) else rule for rule in built.rules)
    return Watch(probes={"flyer_velocity": flyer_velocity, "momentum": momentum},
                 record={"series": record}, rules=rules)


def _figures(summary: dict, data: dict, materials: dict, record: dict) -> dict:
    g = _geometry(data, materials)
    material, h, h_f, h_t, speed, T = g["material"], g["h"], g["h_f"], g["h_t"], g["speed"], g["T"]
    series = record["series"]
    closed = first_crossing(material, h_f, h_t, speed)
    v_star = threshold_speed(material, h_f)
    # The criterion of a couple set: the window of the stress averaged over the 2d around it.
    v_star_set = material.sigma_c / averaged_peak(material, h_f, h_t, 1.0, h)

    def number(value):                 # NaN (no crossing below the threshold) -> None in JSON
        return value if math.isfinite(value) else None

    out = {"impact_speed": speed, "flyer_thickness": h_f, "target_thickness": h_t, "wave_speed": g["c"],
           "pulse_duration": T, "stress_amplitude": g["sigma0"], "cell_size": h,
           "closed_form_threshold_speed": v_star, "closed_form_threshold_speed_set": v_star_set,
           "closed_form_spall_plane": number(closed["plane"]),
           "closed_form_spall_band": [number(b) for b in closed["band"]],
           "closed_form_spall_time": number(closed["time"]), "closed_form_interface_open_time": T}
    t_first = summary.get("first_fracture_time")
    spalled = t_first is not None
    out["spalled"] = spalled
    if spalled:
        x_free = data["mesh"]["x0"] + h_f + h_t
        plane = x_free - summary["first_fracture_x"]
        out.update(spall_plane=plane, spall_time=t_first)
        if math.isfinite(closed["time"]):
            out.update(spall_plane_error=plane - closed["plane"],
                       spall_plane_error_over_d=(plane - closed["plane"]) / h,
                       spall_time_relative_error=abs(t_first - closed["time"]) / closed["time"])
    peak = summary.get("peak_set_criterion", -math.inf)
    out["peak_criterion_set"] = peak
    action = data["fracture"]["target"]["action"]
    if (action == "off" or not spalled) and peak > 0:
        # Exact by linearity: no fracture release happened, and the contact opening depends
        # only on the sign of the stress, so every stress scales with V.
        threshold = speed * material.sigma_c / peak
        out.update(threshold_speed=threshold, threshold_relative_error=abs(threshold - v_star) / v_star,
                   threshold_relative_error_set=abs(threshold - v_star_set) / v_star_set)
    if series["momentum"]:
        p = np.asarray(series["momentum"])
        initial = series["initial_momentum"]
        out["momentum_relative_drift"] = float(np.max(np.abs(p - initial)) / initial)
    if series["flyer_velocity"]:
        out["flyer_velocity_final_over_speed"] = series["flyer_velocity"][-1] / speed
    t_open = summary.get("interface_open_time")
    if t_open is not None:
        out["interface_open_time_relative_error"] = abs(t_open - T) / T
    return out


register_study(Study(
    "spall",
    "a flyer plate onto a target plate of the same material in uniaxial strain (mesh.columns = {flyer = n_f, "
    "target = n_t}, loads.flyer: an initial velocity [V, 0], fracture.interface: the interface between them, "
    "fracture.target: split nodes on sigma_xx): time.end = 0 ends the run before the pulse reflected by the "
    "opened interface returns; records the flyer's velocity and the momentum (probes) and gives the spall "
    "plane and time of the criterion's first release, the threshold speed from linearity (a run without "
    "fracture) and the closed forms with the errors against them",
    {},
    _prepare,
    _figures,
    _watch,
    plots=lambda runs, out: study_plots.spall_xt(runs, out),
))
