"""The studies of crack growth along a line: ``ravi-chandar-knauss`` and ``pmma-crack-speed``.

Both cases are problem descriptions (``cases/ravi-chandar-knauss.toml``,
``cases/pmma-crack-speed.toml``): symmetric half models (y >= 0) of a sheet with a straight
crack from its left edge (x = 0) to the tip at x = a on the line y = 0, meshed by the
``crack-line`` generator (:mod:`icrit.model.mesh_generators.crack_line`: fine along the line,
groups ``faces`` and ``ligament``). The crack line is the description's ``[fracture.tip]``
(kind ``crack-line``): ahead of the tip the line is held (u_y = 0); each time the form of the
criterion holds at the tip — (1), the stress averaged over d ahead of the tip and over τ, or
(3), K_I averaged over τ — the tip moves by exactly d. With ``mirror`` the faces behind the tip
rest on a rigid mirror when the crack closes (:mod:`icrit.setups.crack_faces`).

What the studies add:

``ravi-chandar-knauss``
    Homalite-100 sheet whose initial crack faces carry a pressure of two consecutive
    trapezoidal pulses (``loads.face``, a ``pulses`` history, or a ``table``), as in the
    electromagnetic loading of Ravi-Chandar and Knauss. The study checks that the pulses follow
    one another, derives ``fracture.tip.stop = 0`` (the end of the fine strip less d) and
    ``fracture.tip.length = 0`` (the crack runs from x = 0), records ``probes/pressure`` and
    ``probes/line_min_uy`` (the lowest u_y of the line nodes) and splits the tip-advance ledger
    into initiation, runs, arrests and reinitiations
    (:func:`icrit.results.crack_history.growth_figures`).
``pmma-crack-speed``
    PMMA plate with an edge crack pulled open by a dead load on a short stretch of the faces
    near the mouth (``groups.pin``: pin or wedge, as in a compact-tension specimen), which makes
    K_I grow as the crack extends. The dynamics start at rest from the static solution
    (``initial.state = "static"``) at ``study.preload_fraction`` of the load at which the
    criterion first holds statically, with the windows full (the history of a slow load); the
    load then keeps rising slowly (``loads.rise``) up to initiation. The study derives that
    critical load from a static solution of the description's mesh and writes the two loads
    (``loads.pin``: the preload, ``loads.rise``: one critical load per ``study.ramp_time``),
    the end of the crack's reach and the number of advances to it (``time.stop_after_events``);
    it records ``probes/load`` (N per m of thickness) and ``probes/line_min_uy``, the static K_I
    at four crack lengths, crack speed vs extension and K_I vs speed.

:func:`moving_crack_setup` builds Freund's problem with a tip made to run at a
prescribed speed (the check of the K_I extraction of a moving crack).
"""

from __future__ import annotations

import copy
import math

import numpy as np

from icrit.criterion.lefm import universal_function_k
from icrit.errors import InputError
from icrit.model.crack_mesh import line_groups
from icrit.model.description import Key
from icrit.model.loads import Constant, Pressure, Symmetry
from icrit.model.mesh import Mesh, rectangle
from icrit.model.problem import Problem
from icrit.results.crack_history import growth_figures
from icrit.rules.crack_line import CrackLineRule
from icrit.rules.observer import RuleObserver
from icrit.run.orchestrator import Setup
from icrit.setups import study_plots
from icrit.setups.crack_faces import line_min_uy
from icrit.setups.studies import Built, Study, Watch, entry_of, register_study, single_material

#: The crack-line entry both studies read.
TIP = "tip"

#: The mesh generator whose keys the studies derive the crack's reach from.
GENERATOR = "crack-line"


# ------------------------------------------------------------------ shared by both studies
class GrowthFigures(RuleObserver):
    """Watches a :class:`~icrit.rules.crack_line.CrackLineRule` and adds the figures of its growth
    to the summary: initiation, runs, arrests, reinitiations, speeds and K_I
    (:func:`~icrit.results.crack_history.growth_figures`, from the rule's advance ledger and K_I
    samples, which the rule keeps in its own state)."""

    def __init__(self, rule: CrackLineRule, material, analysis: str, arrest_gap: float):
        super().__init__(rule)
        self.crack = rule
        self.material, self.analysis, self.arrest_gap = material, analysis, arrest_gap

    def own_summary(self) -> dict:
        rule = self.crack
        return growth_figures(rule.advance_times, rule.advance_x, rule.k_times, rule.k_values, self.material,
                              self.analysis, self.arrest_gap, rule.speed_window, rule.release_form,
                              history=rule.history, release_length=rule.release_length, x_start=rule.x_tip0,
                              prefill=rule.prefill, dt=rule.dt)


def _crack_tip(data: dict, study: str) -> dict:
    """The crack-line entry ``fracture.tip``; with the crack-line generator its tip must be the
    mesh's, [mesh.crack_length, 0]."""
    tip = entry_of(data, "fracture", TIP, "crack-line", study)
    mesh = data["mesh"]
    if mesh["generator"] == GENERATOR:
        if not mesh["crack_length"] < mesh["width"]:
            raise InputError("mesh.crack_length", mesh["crack_length"],
                             f"a crack shorter than the body width {mesh['width']:g} m")
        if len(tip["tip"]) != 2 or tip["tip"][0] != mesh["crack_length"] or tip["tip"][1] != 0.0:
            raise InputError(f"fracture.{TIP}.tip", tip["tip"], f"the tip of the mesh, [mesh.crack_length, 0] = "
                             f"[{mesh['crack_length']:g}, 0]")
    return tip


def _prepare_tip(data: dict, material, study: str) -> dict:
    """``data`` with ``fracture.tip.stop = 0`` derived (the end of the generator's fine strip, a whole,
    even number of cells h from the tip, less d) and ``fracture.tip.length = 0`` (the crack runs
    from x = 0: its length is the tip's x)."""
    tip = _crack_tip(data, study)
    out = copy.deepcopy(data)
    entry = out["fracture"][TIP]
    if entry["length"] == 0.0:
        entry["length"] = tip["tip"][0]
    if entry["stop"] == 0.0:
        mesh = data["mesh"]
        if mesh["generator"] != GENERATOR:
            raise InputError(f"fracture.{TIP}.stop", 0.0, "the x where the crack stops (0 is derived only with "
                             f"the {GENERATOR} generator, from mesh.fine_length)")
        a0, h = mesh["crack_length"], material.d / mesh["cells_per_d"]
        fine_to = min(a0 + mesh["fine_length"], mesh["width"])
        entry["stop"] = a0 + 2 * h * math.floor((fine_to - a0) / (2 * h) + 1e-9) - material.d
    return out


def _growth_watch(data: dict, materials: dict, built: Built, study: str, probes: dict) -> Watch:
    """The probes of a growth study with ``line_min_uy`` (the lowest u_y of the line y = 0: the
    generator's group ``bottom``), the rule wrapped in :class:`GrowthFigures`, and the body's cell
    count in the record."""
    material = single_material(materials, study)
    mesh = built.problem.mesh
    assert isinstance(mesh, Mesh)          # a plane set-up: its problem has a 2D mesh
    (rule,) = built.rules
    observer = GrowthFigures(rule, material, data["body"]["analysis"], data["study"]["arrest_gap"])
    body = mesh.cell_groups.get("body", np.arange(mesh.n_cells)) if data["fracture"][TIP]["mirror"] \
        else np.arange(mesh.n_cells)
    line = mesh.nodes_of("bottom") if "bottom" in mesh.edge_groups else np.unique(rule.line_nodes)
    return Watch(probes={**probes, "line_min_uy": line_min_uy(line)}, record={"body": {"n_cells": int(len(body))}},
                 rules=(observer,))


def _growth_figures(data: dict, materials: dict, record: dict, study: str) -> dict:
    material = single_material(materials, study)
    return {"n_cells": record["body"]["n_cells"], "h": material.d / data["mesh"]["cells_per_d"], "d": material.d,
            "face_contact": bool(data["fracture"][TIP]["mirror"])}


# ------------------------------------------------------------------ Ravi-Chandar & Knauss
def _face_history(data: dict) -> dict:
    """The face pressure ``loads.face`` of ravi-chandar-knauss: pulses that follow one another, or a table."""
    history = entry_of(data, "loads", "face", "pressure", "ravi-chandar-knauss")["history"]
    if history["kind"] == "pulses":
        end_previous = 0.0
        for i, pulse in enumerate(history["pulses"]):
            if pulse["start"] < end_previous:
                raise InputError(f"loads.face.history.pulses[{i}].start", pulse["start"],
                                 f"a time >= {end_previous:.6g} s (pulse times must increase: the previous pulse "
                                 "ends there)")
            end_previous = pulse["start"] + pulse["rise"] + pulse["plateau"] + pulse["decay"]
    return history


def _prepare_rck(data: dict, materials: dict) -> dict:
    material = single_material(materials, "ravi-chandar-knauss")
    _face_history(data)
    return _prepare_tip(data, material, "ravi-chandar-knauss")


def _rck_watch(data: dict, materials: dict, built: Built) -> Watch:
    from icrit.setups.problem import history_of

    history = history_of(_face_history(data))
    return _growth_watch(data, materials, built, "ravi-chandar-knauss",
                         {"pressure": lambda backend: float(history(backend.time))})


register_study(Study(
    "ravi-chandar-knauss",
    "a crack grown along a line by its faces' pressure (loads.face: a pressure on the group faces, its pulses one "
    "after another; fracture.tip: a crack line, tip [mesh.crack_length, 0] of the crack-line generator): "
    "fracture.tip.stop = 0 stops the tip at the end of the fine strip less d, fracture.tip.length = 0 takes "
    "the tip's x; records probes/pressure and probes/line_min_uy and splits the tip advances into initiation, "
    "runs, arrests (a pause longer than study.arrest_gap) and reinitiations, with speeds and K_I",
    {"arrest_gap": Key("float", 20.0e-6, "a pause longer than this between two advances is an arrest", unit="s",
                       low=0.0, low_open=True)},
    _prepare_rck,
    lambda summary, data, materials, record: _growth_figures(data, materials, record, "ravi-chandar-knauss"),
    _rck_watch,
    plots=lambda runs, out: study_plots.crack_history(runs, out),
))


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
PMMA = "pmma-crack-speed"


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


def static_sif(mesh, material, analysis, loads, crack_length, j_radius, line: str = "bottom",
               ligament: str = "ligament"):
    """K_I of the static state with the crack tip at ``crack_length`` (the line ``line`` held from there on
    instead of the ligament ``ligament``).

    Returns (K_I in Pa√m, the displacement field).
    """
    from icrit.criterion.jintegral import JIntegral
    from icrit.discrete.fem import static_solution

    pts = mesh.points
    edges = mesh.edge_groups[line]
    mid = pts[edges, 0].mean(axis=1)
    held = Mesh(pts, mesh.cells, mesh.cell_type,
                edge_groups={**mesh.edge_groups, "held": edges[mid > crack_length]},
                cell_groups=mesh.cell_groups, node_groups=mesh.node_groups)
    kept = tuple(ld for ld in loads if not (isinstance(ld, Symmetry) and ld.group == ligament))
    problem = Problem(held, (material,), analysis, loads=kept + (Symmetry("held", 1),))
    u = static_solution(problem)
    jint = JIntegral(held, material, analysis, tip=(crack_length, 0.0), radius=j_radius)
    return jint.k_I(u), u


def _pin(data: dict) -> tuple:
    """The loaded stretch ``groups.pin`` [from, to] (on the faces: 0 <= from < to <= the tip) and the
    pressure entries ``loads.pin`` (constant: the preload) and ``loads.rise`` (a ramp from t = 0)."""
    group = data["groups"].get("pin")
    tip = data["fracture"][TIP]["tip"][0]
    if group is None or len(group["x"]) != 2 or not 0.0 <= group["x"][0] < group["x"][1] <= tip:
        raise InputError("groups.pin.x", None if group is None else group["x"],
                         f"the loaded stretch of the crack faces [from, to], 0 <= from < to <= {tip:g} m")
    pin = entry_of(data, "loads", "pin", "pressure", PMMA)
    rise = entry_of(data, "loads", "rise", "pressure", PMMA)
    for name, entry, kind in (("pin", pin, "constant"), ("rise", rise, "ramp")):
        if entry["group"] != "pin" or entry["history"]["kind"] != kind or entry["history"].get("start", 0.0):
            raise InputError(f"loads.{name}", entry, f"a pressure on the group pin with a {kind} history "
                             "from t = 0")
    return tuple(group["x"]), pin, rise


def _prepare_pmma(data: dict, materials: dict) -> dict:
    from icrit.discrete.fem import static_solution
    from icrit.setups.problem import mesh_of

    material = single_material(materials, PMMA)
    out = _prepare_tip(data, material, PMMA)
    x_load, _, _ = _pin(out)
    tip, study = out["fracture"][TIP], out["study"]
    analysis, a0, d, radius = out["body"]["analysis"], tip["tip"][0], material.d, tip["j_radius"]
    mesh = mesh_of(out, materials)
    anchor = out["supports"].get("anchor")
    span = x_load[1] - x_load[0]
    # The critical load of the static problem: unit load (1 N per m of thickness), then scale.
    constraints = (Symmetry(tip["line"], 1),) + ((Symmetry(anchor["group"], 0),) if anchor else ())
    unit_problem = Problem(mesh, (material,), analysis, loads=(Pressure("pin", Constant(1.0 / span)),) + constraints)
    u_unit = static_solution(unit_problem)
    ligament = mesh.nodes_of(tip["line"])
    line_nodes = ligament[(mesh.points[ligament, 0] >= a0 - 1e-6 * d)
                          & (mesh.points[ligament, 0] <= tip["stop"] + d + 1e-6 * d)]
    if tip["form"] == "space-time":
        per_unit = _static_tip_stress(unit_problem, u_unit, mesh.points[line_nodes, 0], line_nodes, a0, d)
        threshold = material.sigma_c
    else:
        from icrit.criterion.jintegral import JIntegral

        per_unit = JIntegral(mesh, material, analysis, tip=(a0, 0.0), radius=radius).k_I(u_unit)
        threshold = material.K_IC
    if not per_unit > 0:
        raise InputError("groups.pin.x", list(x_load), "a load that opens the crack")
    critical_load = threshold / per_unit
    static = out["initial"]["state"] == "static"
    if out["loads"]["pin"]["history"]["value"] == 0.0 and static:
        out["loads"]["pin"]["history"]["value"] = study["preload_fraction"] * critical_load / span
    if out["loads"]["rise"]["history"]["rate"] == 0.0:
        out["loads"]["rise"]["history"]["rate"] = critical_load / study["ramp_time"] / span
    if out["time"]["stop_after_events"] == 0:
        out["time"]["stop_after_events"] = int(math.floor((tip["stop"] - a0) / d + 1e-9))
    # The static K_I at a few crack lengths: the geometry makes it grow as the crack extends.
    lengths = a0 + (tip["stop"] - a0) * np.array([0.0, 0.25, 0.5, 0.75])
    k_static = [static_sif(mesh, material, analysis, (Pressure("pin", Constant(critical_load / span)),)
                           + constraints, float(a), radius, ligament=tip["line"])[0] for a in lengths]
    # Figures of the study's own, handed to its figures with the description.
    study["derived"] = {"critical_load": critical_load, "static_sif_lengths": lengths.tolist(),
                        "static_sif_at_critical_load": k_static, "span": span}
    return out


def _pmma_watch(data: dict, materials: dict, built: Built) -> Watch:
    from icrit.setups.problem import history_of

    preload, rise = (history_of(data["loads"][name]["history"]) for name in ("pin", "rise"))
    span = data["study"]["derived"]["span"]
    return _growth_watch(data, materials, built, PMMA,
                         {"load": lambda backend: float(preload(backend.time) + rise(backend.time)) * span})


def _pmma_figures(summary: dict, data: dict, materials: dict, record: dict) -> dict:
    derived = data["study"]["derived"]
    return {**_growth_figures(data, materials, record, PMMA), "critical_load": derived["critical_load"],
            "preload": "static" if data["initial"]["state"] == "static" else "ramp",
            "static_sif_lengths": derived["static_sif_lengths"],
            "static_sif_at_critical_load": derived["static_sif_at_critical_load"]}


register_study(Study(
    PMMA,
    "a crack grown along a line by a slowly rising dead load on a stretch of its faces near the mouth "
    "(groups.pin; loads.pin: a constant pressure on it, loads.rise: a ramp; fracture.tip: a crack line, tip "
    "[mesh.crack_length, 0] of the crack-line generator, faces = \"pin\"; supports.anchor holds a node in x "
    "for the static solution): from the critical load at which the criterion first holds statically, "
    "loads.pin.history.value = 0 takes study.preload_fraction of it (with initial.state = \"static\": the run "
    "starts from that static state, the windows full), loads.rise.history.rate = 0 one critical load per "
    "study.ramp_time; fracture.tip.stop = 0 stops the tip at the end of the fine strip less d and "
    "time.stop_after_events = 0 ends the run there; records probes/load and probes/line_min_uy, the static "
    "K_I at four crack lengths, crack speed vs extension and K_I vs speed",
    {"preload_fraction": Key("float", 0.99, "static preload as a fraction of the static critical load "
                             "(loads.pin.history.value = 0)", low=0.0, high=1.0),
     "ramp_time": Key("float", 2.0e-3, "the load rises by one critical load per ramp_time "
                      "(loads.rise.history.rate = 0)", unit="s", low=0.0, low_open=True),
     "arrest_gap": Key("float", 10.0e-6, "a pause longer than this between two advances is an arrest", unit="s",
                       low=0.0, low_open=True)},
    _prepare_pmma,
    _pmma_figures,
    _pmma_watch,
    plots=lambda runs, out: study_plots.crack_history(runs, out),
))
