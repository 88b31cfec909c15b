"""Crack growth along a line by node release: the Ravi-Chandar–Knauss and PMMA crack-speed cases.

Both are symmetric half models (y >= 0) of a sheet with a straight crack from
its left edge (x = 0) to the tip at x = a on the line y = 0. The crack faces
(y = 0, x < a) are free or loaded; ahead of the tip the line is a symmetry line
(u_y = 0) on which a :class:`~icrit.rules.crack_line.CrackLineRule` lets the crack grow:
each time the chosen criterion — (1), the stress averaged over d ahead of the
tip and over τ, or (3), K_I averaged over τ — holds at the tip, the tip moves by
exactly d (the constraint of the line nodes in [x_tip, x_tip + d) is released).
Only the candidate line is evaluated.

The meshes are made by :mod:`icrit.setups.crack_mesh`, the contact of the crack faces
with their mirror (``[mesh] face_contact``) by :mod:`icrit.setups.crack_faces`.

Models
------
``ravi-chandar-knauss``
    Homalite-100 sheet, faces of the initial crack under a uniform pressure of two
    consecutive trapezoidal pulses (or a table), as in the electromagnetic loading of
    Ravi-Chandar and Knauss; records crack length, speed and K_I(t) and splits the
    tip-advance ledger into initiation, runs, arrests and reinitiations
    (:func:`icrit.results.crack_history.crack_history`).
``pmma-crack-speed``
    PMMA plate with an edge crack pulled open by a dead load on a short stretch of the
    faces near the mouth (pin or wedge, as in a compact-tension specimen), which makes
    K_I grow as the crack extends. The dynamics start at rest from the static solution
    (:func:`icrit.discrete.fem.static_solution` as an :class:`~icrit.model.loads.InitialDisplacement`)
    at ``preload_fraction`` of the load at which the criterion first holds statically,
    with the windows full (the history of a slow load); the load then keeps rising slowly
    up to initiation. No spurious wave is excited. Records crack speed vs extension and
    K_I vs speed.

:func:`moving_crack_setup` builds Freund's problem with a tip made to run at a
prescribed speed (the check of the K_I extraction of a moving crack).
"""

from __future__ import annotations

import math

import numpy as np

from icrit.criterion.forms import form_number
from icrit.criterion.lefm import universal_function_k
from icrit.errors import InputError
from icrit.model.case import get, optional
from icrit.model.loads import Constant, InitialDisplacement, Pressure, Pulses, Ramp, Symmetry, Tabulated, Trapezoid
from icrit.model.mesh import Mesh, rectangle
from icrit.model.problem import Problem
from icrit.results.crack_history import growth_figures
from icrit.rules.crack_line import TIP_FORMS, CrackLineRule
from icrit.run.orchestrator import Setup
from icrit.setups import register_model
from icrit.setups.common import plane_body, user_dt
from icrit.setups.crack_faces import face_contact, line_min_uy
from icrit.setups.crack_mesh import case_mesh, check_candidate_line, fine_end, line_groups

# ------------------------------------------------------------------ loads
#: Keys of one trapezoidal pulse in a case's [load] table, prefixed "pulse1_", "pulse2_", ...
PULSE_KEYS = ("amplitude", "start", "rise", "plateau", "decay")


def pulse_history(data: dict):
    """The face-pressure history of a case: consecutive trapezoidal pulses or a table.

    ``load.shape = "pulses"``: ``pulse<i>_{amplitude, start, rise, plateau, decay}`` for
    i = 1, 2, ... (as many as the table has); each pulse must start after the previous one
    has ended. ``load.shape = "table"``: ``table_times`` (strictly increasing, s) and
    ``table_values`` (Pa), interpolated linearly, zero before the first time and held
    after the last.

    Raises
    ------
    InputError
        Negative durations, pulses out of order, a table with non-increasing times or
        lists of different lengths.
    """
    shape = get(data, "load.shape", str, choices=("pulses", "table"))
    if shape == "table":
        times = [float(t) for t in get(data, "load.table_times", list)]
        values = [float(v) for v in get(data, "load.table_values", list)]
        if len(times) != len(values) or len(times) < 2:
            raise InputError("load.table_times/table_values", (len(times), len(values)),
                             "two lists of equal length >= 2")
        steps = np.diff(times)
        if np.any(steps <= 0):
            bad = int(np.flatnonzero(steps <= 0)[0])
            raise InputError("load.table_times", times,
                             f"strictly increasing times (entry {bad + 1} = {times[bad + 1]:g} s does not "
                             f"exceed entry {bad} = {times[bad]:g} s)")
        if times[0] < 0:
            raise InputError("load.table_times", times, "times >= 0 s")
        # Zero before the table starts: prepend t = 0 when the table starts later.
        if times[0] > 0:
            times, values = [0.0] + times, [0.0] + values
        return Tabulated(tuple(times), tuple(values))
    pulses = []
    end_previous = 0.0
    i = 1
    while f"pulse{i}_amplitude" in data["load"]:
        p = {key: get(data, f"load.pulse{i}_{key}", float) for key in PULSE_KEYS}
        for key in ("rise", "plateau", "decay"):
            if p[key] < 0:
                raise InputError(f"load.pulse{i}_{key}", p[key], "a duration >= 0 s")
        if p["start"] < end_previous:
            raise InputError(f"load.pulse{i}_start", p["start"],
                             f"a time >= {end_previous:.6g} s (pulse times must increase: the previous pulse "
                             f"ends there)" if i > 1 else "a time >= 0 s")
        end_previous = p["start"] + p["rise"] + p["plateau"] + p["decay"]
        pulses.append(Trapezoid(p["amplitude"], rise=p["rise"], plateau=p["plateau"], decay=p["decay"],
                                start=p["start"]))
        i += 1
    if not pulses:
        raise InputError("load", "no pulse1_amplitude", "pulse<i>_{amplitude,start,rise,plateau,decay} keys")
    return Pulses(tuple(pulses))


def _snapshots(data, t_end):
    count = get(data, "output.snapshots", int, low=0)
    times = tuple(np.linspace(0, t_end, count + 1)[1:]) if count else ()
    return times, tuple(get(data, "output.fields", list))


def _history_figures(rule, material, analysis, arrest_gap):
    """Initiation, runs, arrests, speeds and K_I from the rule's ledger and K_I samples."""
    return growth_figures(rule.advance_times, rule.advance_x, rule.k_times, rule.k_values, material, analysis,
                          arrest_gap, rule.speed_window, rule.release_form)


def criterion_form(data: dict) -> str:
    """The number of the form ``criterion.form`` names at a crack tip: ``"1"`` (``"space-time"``) or
    ``"3"`` (``"stress-intensity"``); any other name is refused with the valid ones."""
    return form_number(get(data, "criterion.form", str), "criterion.form", allowed=TIP_FORMS)


def _cracked_body(data: dict):
    """Material, idealisation and half-model size of a cracked sheet: (material, analysis, width, height,
    crack length), the crack length checked against the width."""
    material, analysis = plane_body(data)
    width = get(data, "body.width", float, low=0.0, low_open=True)
    height = get(data, "body.height", float, low=0.0, low_open=True)
    a0 = get(data, "body.crack_length", float, low=0.0, low_open=True)
    if a0 >= width:
        raise InputError("body.crack_length", a0, f"a crack shorter than the body width {width:g} m")
    return material, analysis, width, height, a0


def _candidate_line(data: dict, mesh, a0: float, d: float, h: float, fine_to: float):
    """Where and how the crack may grow from the tip at ``a0``: (J radius, end of the fine zone,
    x_stop = that end − d, the candidate line nodes (checked), the criterion form)."""
    radius = get(data, "criterion.j_radius", float, low=0.0, low_open=True)
    fine_to = fine_end(data, mesh, a0, h, fine_to)
    line_nodes = check_candidate_line(mesh, a0, d, fine_to)
    return radius, fine_to, fine_to - d, line_nodes, criterion_form(data)


def _growth_rule(data: dict, rule_class, rule_extra: dict, line_nodes, loaded_faces, history, a0: float,
                 radius: float, form: str, x_stop: float, **options):
    """The rule that grows the crack from the tip at ``a0`` by steps of d up to ``x_stop``, released by
    (and sampling K_I in) ``form``; ``loaded_faces`` carry the pressure ``history`` in the face term of J.
    ``rule_class`` and ``rule_extra`` come from :func:`~icrit.setups.crack_faces.face_contact`."""
    return rule_class(line_nodes, loaded_faces, history, x_tip=a0, j_radius=radius,
                      release_form=form, advance=True, initial_length=a0, forms=(form,),
                      speed_window=get(data, "criterion.speed_window", int, low=1), x_stop=x_stop,
                      max_blocks=optional(data, "numerics.max_blocks"), **options, **rule_extra)


def _growth_setup(data: dict, problem, rule, t_end: float, probes: dict, post, **options) -> Setup:
    """The set-up of a crack-growth case: its time step, snapshots and the given probes and figures."""
    snapshot_times, fields = _snapshots(data, t_end)
    return Setup(problem=problem, rules=[rule], t_end=t_end, dt=user_dt(data),
                 safety=get(data, "time.safety", float, low=0.05, high=1.0), probes=probes, post=post,
                 snapshot_times=snapshot_times, snapshot_fields=fields,
                 feature_keys={"contact": "mesh.face_contact", "initial_displacement": "initial.state"}, **options)


# ------------------------------------------------------------------ Ravi-Chandar & Knauss
@register_model("ravi-chandar-knauss")
def ravi_chandar_knauss(case):
    data = case.data
    material, analysis, width, height, a0 = _cracked_body(data)
    history = pulse_history(data)
    reach = get(data, "mesh.fine_length", float, low=0.0, low_open=True)
    fine_to = min(a0 + reach, width)
    mesh, h = case_mesh(data, material, a0, width, height, fine_to)
    mesh = line_groups(mesh, a0)
    d = material.d
    radius, fine_to, x_stop, line_nodes, form = _candidate_line(data, mesh, a0, d, h, fine_to)
    all_line_nodes = np.unique(mesh.edge_groups["line"])
    n_body_cells = mesh.n_cells
    mesh, mirror, contacts, rule_class, rule_extra = face_contact(data, mesh, h, fine_to)
    loads = (Pressure("face", history), Symmetry("ligament", 1)) + mirror
    problem = Problem(mesh, (material,), analysis, loads=loads, contacts=contacts,
                      description=f"Ravi-Chandar-Knauss half model {width:g} x {height:g} m, crack {a0:g} m, "
                                  f"h = d/{get(data, 'mesh.cells_per_d', int)}"
                                  + (", faces in contact with their mirror" if contacts else ""))
    rule = _growth_rule(data, rule_class, rule_extra, line_nodes, mesh.edge_groups["face"], history, a0, radius,
                        form, x_stop)
    t_end = get(data, "time.end", float, low=0.0, low_open=True)
    arrest_gap = get(data, "criterion.arrest_gap", float, low=0.0, low_open=True)

    def post(summary):
        out = _history_figures(rule, material, analysis, arrest_gap)
        out["n_cells"] = n_body_cells
        out["h"] = h
        out["d"] = d
        out["face_contact"] = bool(contacts)
        return out

    return _growth_setup(data, problem, rule, t_end, {"pressure": lambda backend: float(history(backend.time)),
                                                      "line_min_uy": line_min_uy(all_line_nodes)}, post)


# ------------------------------------------------------------------ a crack run at a prescribed speed
def moving_crack_setup(material, *, analysis: str = "plane_stress", pressure: float = 10.0e6,
                       speed: float = 0.0, start_fraction: float = 0.3, size: float = 0.01, cells: int = 400,
                       tip_fraction: float = -0.1, j_radius_fraction: float = 0.1,
                       fraction_of_reflection: float = 0.8, safety: float = 0.9) -> Setup:
    """Freund's problem with the tip made to run at a prescribed constant speed.

    Half model [-L/2, L/2] × [0, L/2] (uniform square cells, ``cells`` across L), tip
    at x_0 = ``tip_fraction``·L, step pressure p on the whole line behind the moving tip
    (the faces the crack opens are loaded too: the equivalent of a plane tensile wave
    arriving at the crack plane at t = 0), roller on the left edge. The tip stays put
    until t_d = ``start_fraction``·T and then runs at ``speed`` (one line node at a
    time), T = ``fraction_of_reflection``·L/c_d being the end of the run (before the
    first reflected wave reaches the tip). LEFM gives K_I = A sqrt(t) before t_d and
    k(v) A sqrt(t) after it (Freund's result for this loading, k the universal function
    :func:`icrit.criterion.lefm.universal_function_k`); the probe ``sif_closed_form`` records it.
    """
    from icrit.criterion.lefm import effective_poisson

    n = 2 * int(round(cells / 2))
    h = size / n
    x_tip = round(tip_fraction * size / h) * h
    base = rectangle(size, size / 2, nx=n, ny=n // 2, x0=-size / 2)
    mesh = line_groups(base, x_tip)
    c_d = material.c_d(analysis)
    t_end = fraction_of_reflection * size / c_d
    t_start = start_fraction * t_end
    if not 0 <= speed < material.c_R(analysis):
        raise InputError("speed", speed, f"0 <= v < c_R = {material.c_R(analysis):.6g} m/s")
    history = Constant(pressure)

    def path(t):
        return x_tip + speed * max(float(t) - t_start, 0.0)

    problem = Problem(mesh, (material,), analysis,
                      loads=(Pressure("line", history), Symmetry("ligament", 1), Symmetry("left", 0)),
                      description=f"Freund half model {size:g} m, tip run at {speed:g} m/s from {t_start:.4g} s")
    line_nodes = np.unique(mesh.edge_groups["line"])
    line_nodes = line_nodes[mesh.points[line_nodes, 0] >= x_tip - 1e-9 * h]
    rule = CrackLineRule(line_nodes, mesh.edge_groups["face"], history, x_tip=x_tip,
                         j_radius=j_radius_fraction * size, forms=(), tip_path=path, faces_follow_tip=True,
                         initial_length=x_tip + size / 2)
    nu = effective_poisson(material, analysis)
    amplitude = 2.0 * pressure * math.sqrt(c_d * (1 - 2 * nu) / math.pi) / (1 - nu)
    k_v = universal_function_k(speed, material, analysis)

    def closed_form(backend):
        t = backend.time
        return float(amplitude * math.sqrt(t) * (k_v if t > t_start else 1.0))

    def post(summary):
        return {"freund_A": amplitude, "k_of_v": k_v, "t_start": t_start, "speed": speed}

    return Setup(problem=problem, rules=[rule], t_end=t_end, safety=safety, record_every=1,
                 probes={"sif_closed_form": closed_form}, post=post)


# ------------------------------------------------------------------ PMMA crack speed
def _static_tip_stress(problem, u, line_x, line_nodes, x_tip, d):
    """σyy averaged over [x_tip, x_tip + d] in a static state, from the constraint forces K u.

    Same weights as :class:`~icrit.rules.crack_line.CrackLineRule` at the tip (1 at the tip node and
    inside, ½ at x_tip + d), so that the static criterion matches the dynamic one at t = 0.
    """
    from icrit.discrete.fem import assemble_stiffness, compact_sites

    site = compact_sites(problem.tie)
    u_site = np.zeros((int(site.max()) + 1, 2))
    u_site[site] = u
    force = (assemble_stiffness(problem, site) @ u_site.ravel()).reshape(-1, 2)[site]
    rel = line_x - x_tip
    tol = 1e-9 * d
    weight = np.where((rel > -tol) & (rel < d - tol), 1.0, 0.0) + np.where(np.abs(rel - d) <= tol, 0.5, 0.0)
    # The constraint force on the body is R = K u - f_ext (no load on the ligament): ∫σyy = -Σ w R.
    return float(-(weight @ force[line_nodes, 1]) / d)


def static_sif(mesh, material, analysis, loads, crack_length, j_radius):
    """K_I of the static state with the crack tip at ``crack_length`` (ligament held from there on).

    Returns (K_I in Pa√m, the displacement field).
    """
    from icrit.criterion.jintegral import JIntegral
    from icrit.discrete.fem import static_solution

    pts = mesh.points
    line = mesh.edge_groups["line"]
    mid = pts[line, 0].mean(axis=1)
    held = Mesh(pts, mesh.cells, mesh.cell_type,
                edge_groups={**mesh.edge_groups, "held": line[mid > crack_length]},
                cell_groups=mesh.cell_groups, node_groups=mesh.node_groups)
    kept = tuple(ld for ld in loads if not (isinstance(ld, Symmetry) and ld.group == "ligament"))
    problem = Problem(held, (material,), analysis, loads=kept + (Symmetry("held", 1),))
    u = static_solution(problem)
    jint = JIntegral(held, material, analysis, tip=(crack_length, 0.0), radius=j_radius)
    return jint.k_I(u), u


@register_model("pmma-crack-speed")
def pmma_crack_speed(case):
    data = case.data
    material, analysis, width, height, a0 = _cracked_body(data)
    x_load = (get(data, "load.from", float, low=0.0), get(data, "load.to", float, low=0.0))
    if not x_load[0] < x_load[1] <= a0:
        raise InputError("load.from/to", x_load, f"a stretch of the crack faces, 0 <= from < to <= {a0:g} m")
    reach = get(data, "mesh.fine_length", float, low=0.0, low_open=True)
    fine_to = min(a0 + reach, width)
    mesh, h = case_mesh(data, material, a0, width, height, fine_to, breaks=x_load)
    mesh = line_groups(mesh, a0, segments={"load": x_load})
    # One node held in x: the static preload needs it (the dynamics do not feel it: its reaction is ~0).
    corner = int(np.argmin(np.hypot(mesh.points[:, 0] - mesh.points[:, 0].max(), mesh.points[:, 1])))
    mesh = Mesh(mesh.points, mesh.cells, mesh.cell_type, edge_groups=mesh.edge_groups,
                cell_groups=mesh.cell_groups, node_groups={**mesh.node_groups, "anchor": np.array([corner])})
    d = material.d
    radius, fine_to, x_stop, line_nodes, form = _candidate_line(data, mesh, a0, d, h, fine_to)
    span = x_load[1] - x_load[0]

    # The critical load of the static problem: unit load (1 N per m of thickness), then scale.
    unit = Constant(1.0 / span)
    constraints = (Symmetry("ligament", 1), Symmetry("anchor", 0))
    unit_problem = Problem(mesh, (material,), analysis, loads=(Pressure("load", unit),) + constraints)
    from icrit.discrete.fem import static_solution

    u_unit = static_solution(unit_problem)
    line_x = mesh.points[line_nodes, 0]
    if form == "1":
        per_unit = _static_tip_stress(unit_problem, u_unit, line_x, line_nodes, a0, d)
        threshold = material.sigma_c
    else:
        from icrit.criterion.jintegral import JIntegral

        per_unit = JIntegral(mesh, material, analysis, tip=(a0, 0.0), radius=radius).k_I(u_unit)
        threshold = material.K_IC
    if not per_unit > 0:
        raise InputError("load.from/to", x_load, "a load that opens the crack")
    critical_load = threshold / per_unit
    preload = get(data, "load.preload", str, choices=("static", "ramp"))
    fraction = get(data, "load.preload_fraction", float, low=0.0, high=1.0)
    ramp_time = get(data, "load.ramp_time", float, low=0.0, low_open=True)
    rate = critical_load / ramp_time / span
    # The static K_I at a few crack lengths: the geometry makes it grow as the crack extends.
    lengths = a0 + (x_stop - a0) * np.array([0.0, 0.25, 0.5, 0.75])
    k_static = [static_sif(mesh, material, analysis, (Pressure("load", Constant(critical_load / span)),)
                           + constraints, float(a), radius)[0] for a in lengths]
    all_line_nodes = np.unique(mesh.edge_groups["line"])
    n_body_cells, n_body_nodes = mesh.n_cells, mesh.n_nodes
    mesh, mirror, contacts, rule_class, rule_extra = face_contact(data, mesh, h, fine_to)
    if preload == "static":
        p0 = fraction * critical_load / span
        history = Pulses((Constant(p0), Ramp(rate)))
        # The static field of the body; the mirror, if any, stays at rest.
        u0 = np.zeros((mesh.n_nodes, 2))
        u0[:n_body_nodes] = fraction * critical_load * u_unit
        initial = (InitialDisplacement(u0),)
    else:
        history = Ramp(rate)
        initial = ()
    loads = (Pressure("load", history),) + constraints + mirror + initial
    problem = Problem(mesh, (material,), analysis, loads=loads, contacts=contacts,
                      description=f"PMMA plate {width:g} x {height:g} m, crack {a0:g} m, dead load on "
                                  f"x = {x_load[0]:g}..{x_load[1]:g} m, h = d/{get(data, 'mesh.cells_per_d', int)}"
                                  + (", faces in contact with their mirror" if contacts else ""))
    # The face term of J: only the loaded stretch carries the pressure.
    rule = _growth_rule(data, rule_class, rule_extra, line_nodes, mesh.edge_groups["load"], history, a0, radius,
                        form, x_stop, prefill=preload == "static")
    n_max = int(math.floor((x_stop - a0) / d + 1e-9))
    t_end = get(data, "time.end", float, low=0.0, low_open=True)

    def post(summary):
        out = _history_figures(rule, material, analysis, get(data, "criterion.arrest_gap", float, low=0.0,
                                                             low_open=True))
        out.update(critical_load=critical_load, preload=preload, n_cells=n_body_cells, h=h, d=d,
                   static_sif_lengths=lengths.tolist(), static_sif_at_critical_load=k_static,
                   face_contact=bool(contacts))
        return out

    return _growth_setup(data, problem, rule, t_end, {"load": lambda backend: float(history(backend.time)) * span,
                                                      "line_min_uy": line_min_uy(all_line_nodes)}, post,
                         stop_after_events=n_max)
