"""The study ``oblique-crater``: the SMART-1 impact at any incidence, solid half model (case ``smart1-oblique``).

The real SMART-1 impact was grazing, which the axisymmetric study ``crater``
(:mod:`icrit.setups.crater`) cannot pose. Here the body is solid: the generator
``plate-and-impactor-3d`` (:mod:`icrit.model.mesh_generators.plate_and_impactor_3d`) with
``symmetry = "half"`` makes the half y >= 0 of a truncated half-space −thickness <= z <= 0,
|x|, y <= width (the group ``target``) and of the cylinder of radius R_i and height H standing on
it (``impactor``, its axis along z, touching the surface, sharing no node); the plane y = 0 is a
symmetry plane of both (``supports``). The impactor moves at V in the x–z plane at the incidence
θ from the surface (90° = normal): v = V (cos θ, 0, −sin θ), written by the study into
``loads.impact`` from ``study.impact_speed`` and ``study.incidence``. A node-to-face contact
(``contacts.impactor``, frictionless: only the normal part of the motion pushes the target)
keeps the target out of the impactor. The region that can fracture (the group ``fracture``:
|x|, y <= ``mesh.fracture_radius``, z >= −``mesh.fracture_depth``) holds cubes of size d with
nodes of their own, tied into couple sets that criterion (5) on σxx, σyy, σzz splits by the
x, y or z plane (a ``split-node`` entry).

What differs from the axisymmetric model (the same paper's constants, section 9):

- contact instead of the interface couple sets: the bodies touch without being tied at t = 0,
  so no energy is merged there, and they part when the contact force vanishes; at 90° both
  give the same early pressure, the impedance match Z_i Z_t V / (Z_i + Z_t);
- frictionless: at a grazing incidence the tangential motion V cos θ slides the impactor over
  the surface and does not load the target (a bound on the real, disintegrating spacecraft);
- the impactor's section is a polygon inside the circle (its density keeps its 366 kg).

What the study adds:

- ``study.impactor_mass`` > 0 sets the impactor's density (its meshed volume: the half model's
  section times two, times H);
- ``mesh.width`` / ``mesh.thickness`` = 0: the far field sized so that no reflection enters the
  region before (1 + ``study.margin``) ``time.end`` (as :func:`icrit.setups.crater.reflection_time`
  with the block's half-width for the radius); a body whose reflection comes back earlier is
  refused; ``time.dt_max = 0``: the target's τ / ``time.resolution``;
- the probes ``impactor_vx``, ``impactor_vz`` (mass-weighted mean velocity, m/s), ``momentum_x``,
  ``momentum_z`` (of the whole body: twice the half's, N s), ``contact_force`` (normal force of
  the whole contact, N), ``contact_pressure`` (Pa) and ``energy_error``;
- the damage map (snapshot field ``damage``) and the zones: series ``crater/*``: the length
  (extent along x, the track), width (across: twice the largest y) and depth of the damaged
  and the fragmented zones (:class:`SolidCraterDamage`), the times when they reach the paper's
  sizes and the other sizes then;
- the figures: the closed-form contact pressure of the normal speed and the mean contact
  pressure over the 1D phase, the momentum drift, the far-field timing.
"""

from __future__ import annotations

import copy
import math

import numpy as np

from icrit.discrete.fem import node_masses
from icrit.errors import InputError
from icrit.model.description import Key
from icrit.model.mesh import REGION_CELL_REFUSE, region_cell_sizes
from icrit.model.mesh_generators import plate_and_impactor_3d as generator
from icrit.rules.element import ElementStressRule
from icrit.setups.crater import (
    PAPER,
    CraterDamage,
    balance_error,
    entry_on,
    fragmented_cells,
    impedance,
    impedance_match_pressure,
    one_d_phase_end,
    reflection_time,
)
from icrit.setups.studies import Built, Study, Watch, entry_of, register_study

#: The study's name (``[case] study``).
STUDY = "oblique-crater"

#: The entry of the impactor's initial velocity.
IMPACT = "impact"

#: The zone measures, in the order of the history rows (after the time).
MEASURES = ("damaged_length", "damaged_width", "damaged_depth", "fragmented_length", "fragmented_width",
            "fragmented_depth")


def extent3d(points: np.ndarray) -> tuple[float, float, float]:
    """(length along x, width 2 max y, depth max(−z)) of points of the half model y >= 0; 0 for none.

    Examples
    --------
    >>> extent3d(np.array([[-1.0, 0.5, -0.2], [2.0, 1.5, 0.0]]))
    (3.0, 3.0, 0.2)
    >>> extent3d(np.zeros((0, 3)))
    (0.0, 0.0, 0.0)
    """
    if not len(points):
        return 0.0, 0.0, 0.0
    return (float(np.ptp(points[:, 0])), 2.0 * float(points[:, 1].max()), max(0.0, float(-points[:, 2].min())))


def velocity_of(speed: float, incidence_deg: float) -> list[float]:
    """The impactor's velocity at ``incidence_deg`` from the surface, moving down in the x–z plane.

    Examples
    --------
    >>> [round(v, 12) for v in velocity_of(2.0, 90.0)]
    [0.0, 0.0, -2.0]
    """
    theta = math.radians(incidence_deg)
    return [speed * math.cos(theta) if incidence_deg != 90.0 else 0.0, 0.0, -speed * math.sin(theta)]


class SolidCraterDamage(CraterDamage):
    """:class:`~icrit.setups.crater.CraterDamage` of a solid half model: the zones' length, width
    and depth (:func:`extent3d`) instead of the diameter and depth of a body of revolution."""

    MEASURES = MEASURES

    def zone_sizes(self) -> dict:
        if self._sizes is None:
            mesh = self.couples.mesh
            damaged_points = self._damaged_points()
            fragments = self.cells[fragmented_cells(self.couples, self.cells)]
            fragment_points = mesh.points[mesh.cells[fragments]].reshape(-1, 3)
            sizes: dict = {}
            for zone, points in (("damaged", damaged_points), ("fragmented", fragment_points)):
                sizes.update(zip((f"{zone}_length", f"{zone}_width", f"{zone}_depth"), extent3d(points),
                                 strict=True))
            sizes.update(damaged_sites=int(np.count_nonzero(self.site_hit)), fragmented_cells=len(fragments))
            self._sizes = sizes
            self._zone_parts = (damaged_points, fragments)
        return dict(self._sizes)

    def _zone_figures(self) -> dict:
        mesh = self.couples.mesh
        sizes = self.zone_sizes()
        damaged_points, fragments = self._zone_parts
        damage = self.damage_map()
        if self._volume is None:
            # The half model's cells: twice their volume is the whole body's.
            self._volume = 2.0 * mesh.cell_volumes()
        volume = self._volume
        half_width, depth = self.region
        edge = 0.5 * self.cell_size
        reaches = bool(len(damaged_points) and (np.abs(damaged_points[:, 0]).max() >= half_width - edge
                                                or damaged_points[:, 1].max() >= half_width - edge
                                                or damaged_points[:, 2].min() <= -depth + edge))
        return {**sizes, "damaged_cells": int(np.count_nonzero(damage >= 1)),
                "damaged_volume": float(volume[damage >= 1].sum()), "fragmented_volume": float(volume[fragments].sum()),
                "damage_reaches_region_edge": reaches}

    def own_summary(self):
        out = self.zone_figures()
        out["first_damage_time"] = self.first_time if math.isfinite(self.first_time) else None
        out["last_damage_time"] = self.last_time if math.isfinite(self.last_time) else None
        out.update(paper_comparison3d(self.zone_history()))
        return out


def paper_comparison3d(history: dict) -> dict:
    """When each zone's length first reached the paper's diameter (and its width and depth then),
    and when its depth first reached the paper's depth (and its length and width then)."""
    out = {}
    t = history["time"]
    for zone, diameter, depth in (("damaged", PAPER["damaged_diameter"], PAPER["damaged_depth"]),
                                  ("fragmented", PAPER["fragmented_diameter"][0], PAPER["fragmented_depth"])):
        lengths, widths, depths = (history[f"{zone}_{m}"] for m in ("length", "width", "depth"))
        long = np.flatnonzero(lengths >= diameter)
        deep = np.flatnonzero(depths >= depth)
        first_long = int(long[0]) if long.size else None
        first_deep = int(deep[0]) if deep.size else None
        out[f"{zone}_time_at_paper_diameter"] = float(t[first_long]) if first_long is not None else None
        out[f"{zone}_width_at_paper_diameter"] = float(widths[first_long]) if first_long is not None else None
        out[f"{zone}_depth_at_paper_diameter"] = float(depths[first_long]) if first_long is not None else None
        out[f"{zone}_time_at_paper_depth"] = float(t[first_deep]) if first_deep is not None else None
        out[f"{zone}_length_at_paper_depth"] = float(lengths[first_deep]) if first_deep is not None else None
        out[f"{zone}_width_at_paper_depth"] = float(widths[first_deep]) if first_deep is not None else None
    return out


# ------------------------------------------------------------------ the study
def _entry_on(data: dict, group: str) -> str:
    return entry_on(data, group, STUDY)


def _prepare(data: dict, materials: dict) -> dict:
    if data["body"]["analysis"] != "solid":
        raise InputError("body.analysis", data["body"]["analysis"], f"'solid' (the study {STUDY!r} is of a solid half "
                         "model; the axisymmetric one is the study 'crater')")
    if data["mesh"]["generator"] != generator.NAME or data["mesh"]["symmetry"] != "half":
        raise InputError("mesh.generator", data["mesh"]["generator"] or data["mesh"]["file"],
                         f"{generator.NAME!r} with mesh.symmetry = 'half' (the study {STUDY!r} reads its sizes)")
    entry = entry_of(data, "loads", IMPACT, "initial_velocity", STUDY)
    if entry["gradient"]:
        raise InputError(f"loads.{IMPACT}.gradient", entry["gradient"], "[] (the impactor moves as a whole)")
    target_entry, impactor_entry = _entry_on(data, "target"), _entry_on(data, "impactor")
    if target_entry not in materials:
        raise InputError(f"materials.{target_entry}", "incomplete", "a library material for the target or all six "
                         "constants")
    target = materials[target_entry]
    out = copy.deepcopy(data)
    mesh, study, time = out["mesh"], out["study"], out["time"]
    out["loads"][IMPACT]["value"] = velocity_of(study["impact_speed"], study["incidence"])
    h = target.d / mesh["cells_per_d"]
    if mesh["cell_size"] == 0.0:
        mesh["cell_size"] = h
    elif not 1.0 / REGION_CELL_REFUSE <= mesh["cell_size"] / h <= REGION_CELL_REFUSE:
        raise InputError("mesh.cell_size", mesh["cell_size"], f"a cell size within a factor {REGION_CELL_REFUSE:g} "
                         f"of d / cells_per_d = {h:.6g} m of the target (criterion (5) needs cells of size d; "
                         "0 = that)")
    if mesh["impactor_cell_size"] == 0.0:
        # The impactor never fractures: cells of the target's size (not of its own, smaller d).
        mesh["impactor_cell_size"] = h
    if study["impactor_mass"] > 0:
        if out["materials"][impactor_entry]["rho"] != 0.0:
            raise InputError("study.impactor_mass", study["impactor_mass"], f"0 when materials.{impactor_entry}.rho "
                             "is given (the mass sets the density)")
        out["materials"][impactor_entry]["rho"] = study["impactor_mass"] / generator.impactor_volume(mesh, h)
    if time["end"] == 0.0:
        raise InputError("time.end", 0.0, f"an end time > 0 s (the study {STUDY!r} does not derive it)")
    c_t = target.c_d("solid")
    travel = (1.0 + study["margin"]) * c_t * time["end"]
    coarse = mesh["coarse_size"] or mesh["cell_size"]
    r_i, r_f = mesh["impactor_radius"], mesh["fracture_radius"]
    d_f = mesh["fracture_depth"]
    if r_f == 0.0 or d_f == 0.0:
        raise InputError("mesh.fracture_radius" if r_f == 0.0 else "mesh.fracture_depth", 0.0,
                         f"a size > 0 m of the region that can fracture (the study {STUDY!r} does not derive it)")
    if mesh["width"] == 0.0:
        mesh["width"] = max(0.5 * (travel + r_i + r_f), r_f + 2 * coarse)
    if mesh["thickness"] == 0.0:
        mesh["thickness"] = max(0.5 * (travel + d_f), d_f + 2 * coarse)
    t_reflect = reflection_time(mesh["width"], mesh["thickness"], r_f, d_f, r_i, c_t)
    if t_reflect < time["end"]:
        raise InputError("time.end", time["end"], f"an end time <= {t_reflect:.6g} s, when the first wave reflected "
                         f"by the far field enters the region; or a larger block (mesh.width, mesh.thickness; 0 = "
                         "sized automatically)")
    if time["dt_max"] == 0.0 and time["resolution"]:
        # Only the target fractures: its incubation time sets the accuracy cap, not the impactor's nominal one.
        time["dt_max"] = target.tau / time["resolution"]
    return out


def _watch(data: dict, materials: dict, built: Built) -> Watch:
    target = materials[_entry_on(data, "target")]
    spec = data["mesh"]
    problem = built.problem
    mesh = problem.mesh
    criteria = [rule for rule in built.rules if isinstance(rule, ElementStressRule)]
    couples = built.couples
    if couples is None or len(criteria) != 1 or criteria[0].cells_arg is None:
        raise InputError("fracture", sorted(data["fracture"]), f"one split-node region on the target: the study "
                         f"{STUDY!r} reads it")
    criterion = criteria[0]
    cells = np.asarray(criterion.cells_arg, dtype=np.int64)
    h = target.d / spec["cells_per_d"]
    damage = SolidCraterDamage(criterion, couples, cells, h, (spec["fracture_radius"], spec["fracture_depth"]))
    masses = node_masses(problem)
    impactor_nodes = np.unique(mesh.cells[mesh.cell_groups["impactor"]])
    impactor_mass = float(masses[impactor_nodes].sum())
    sizes = region_cell_sizes(mesh, cells, target.d, "mesh.cells_per_d", cells_per_d=spec["cells_per_d"],
                              measure="area")
    sizes.pop("warnings")                   # the description's check warned already
    record: dict = {"velocity": {}, "momentum": {}, "pressure": {}, "supply": {},
                    "mesh": {"impactor_mass_of_mesh": 2.0 * impactor_mass, "n_cells": mesh.n_cells,
                             "n_cells_fracture": len(cells), "n_nodes": mesh.n_nodes, **sizes}}
    supply = record["supply"]

    def velocity(component):
        def probe(backend):
            v = backend.nodal_field("velocity")[impactor_nodes, component]
            value = float(masses[impactor_nodes] @ v) / impactor_mass
            record["velocity"].setdefault(backend.time, {})[component] = value
            return value
        return probe

    def momentum(component):
        def probe(backend):
            # The whole body: twice the half model's.
            value = 2.0 * float(masses @ backend.nodal_field("velocity")[:, component])
            record["momentum"].setdefault(backend.time, {})[component] = value
            return value
        return probe

    def contact_force(backend):
        record["escaped"] = int(sum(p.escaped_nodes for p in backend.passes()))
        return 2.0 * float(sum(p.normal_force for p in backend.passes()))

    def contact_pressure(backend):
        # The contact's mean pressure (NaN when nothing touches: recorded as 0).
        values = [p.pressure for p in backend.passes() if math.isfinite(p.pressure)]
        value = float(values[0]) if values else 0.0
        record["pressure"][backend.time] = value
        return value

    def energy_error(backend):
        return balance_error(backend, supply)

    rules = tuple(damage if rule is criterion else rule for rule in built.rules)
    return Watch(probes={"impactor_vx": velocity(0), "impactor_vz": velocity(2), "momentum_x": momentum(0),
                         "momentum_z": momentum(2), "contact_force": contact_force,
                         "contact_pressure": contact_pressure, "energy_error": energy_error},
                 record=record, rules=rules)


def _figures(summary: dict, data: dict, materials: dict, record: dict) -> dict:
    target, impactor = materials[_entry_on(data, "target")], materials[_entry_on(data, "impactor")]
    spec, study = data["mesh"], data["study"]
    speed, incidence = study["impact_speed"], study["incidence"]
    normal_speed = speed * math.sin(math.radians(incidence))
    r_i, height = spec["impactor_radius"], spec["impactor_length"]
    c_t = target.c_d("solid")
    p_closed = impedance_match_pressure(impactor, target, normal_speed)
    t_edge = one_d_phase_end(impactor, target, r_i, height)
    fixed = record["mesh"]
    total_mass = fixed["impactor_mass_of_mesh"]
    out = {"impact_speed": speed, "incidence": incidence, "normal_speed": normal_speed, "impactor_radius": r_i,
           "impactor_height": height, "impactor_density": impactor.rho, "impactor_mass_of_mesh": total_mass,
           "impedance_impactor": impedance(impactor), "impedance_target": impedance(target), "d": target.d,
           **{key: fixed[key] for key in ("cell_size_min", "cell_size_max", "n_cells", "n_cells_fracture", "n_nodes")},
           "fracture_half_width": spec["fracture_radius"], "fracture_depth": spec["fracture_depth"],
           "body_half_width": spec["width"], "body_depth": spec["thickness"],
           "reflection_time": reflection_time(spec["width"], spec["thickness"], spec["fracture_radius"],
                                              spec["fracture_depth"], r_i, c_t),
           "end_time": data["time"]["end"], "closed_form_contact_pressure": p_closed, "one_d_phase_end": t_edge,
           "paper_damaged_diameter": PAPER["damaged_diameter"], "paper_damaged_depth": PAPER["damaged_depth"],
           "paper_fragmented_diameter": list(PAPER["fragmented_diameter"]),
           "paper_fragmented_depth": PAPER["fragmented_depth"]}
    pressure = record["pressure"]
    early = [p for t, p in pressure.items() if 0.25 * t_edge <= t <= t_edge]
    if early:
        mean = float(np.mean(early))
        out.update(contact_pressure_1d=mean, relative_error_contact_pressure=abs(mean - p_closed) / p_closed)
    initial = {0: total_mass * speed * math.cos(math.radians(incidence)) if incidence != 90.0 else 0.0,
               2: -total_mass * normal_speed}
    # Target nodes that crossed the symmetry plane y = 0 and left the contact (icrit.adapters._contact3d).
    out["contact_escaped_nodes"] = record.get("escaped", 0)
    rows = list(record["momentum"].values())
    if rows:
        drift = max(abs(row.get(c, initial[c]) - initial[c]) for row in rows for c in (0, 2))
        out["momentum_relative_drift"] = drift / (total_mass * speed)
    return out


register_study(Study(
    STUDY,
    "the SMART-1 impact at an incidence, solid half model (mesh.generator = \"plate-and-impactor-3d\" with "
    "symmetry = \"half\"; materials on the groups target and impactor; loads.impact: the impactor's initial "
    "velocity, written by the study; a split-node region on fracture; contacts.impactor): the impactor moves at "
    "study.impact_speed in the x-z plane, study.incidence degrees from the surface (90 = normal); "
    "study.impactor_mass > 0 sets its density from its meshed volume; mesh.width and mesh.thickness = 0 size the "
    "far field so that no reflection enters the region before (1 + study.margin) x time.end; time.dt_max = 0 "
    "takes the target's tau / time.resolution; records the impactor's velocity, the momentum, the contact force "
    "and pressure, the energy balance, the damage map (snapshot field damage) and the zones' length, width and "
    "depth (series crater/*), and compares the early contact pressure with the impedance match of the normal "
    "speed and the zones with the paper's",
    {"impact_speed": Key("float", 2000.0, "the impactor's speed", unit="m/s", low=0.0, low_open=True),
     "incidence": Key("float", 90.0, "the angle of the impactor's path from the surface (90 = normal)", unit="deg",
                      low=0.0, low_open=True, high=90.0),
     "impactor_mass": Key("float", 0.0, "mass of the whole impactor, which sets its density (0: "
                          "materials.impactor.rho as given)", unit="kg", low=0.0, example=366.0),
     "margin": Key("float", 0.1, "automatic far field (mesh.width, mesh.thickness = 0): reflections come back after "
                   "(1 + margin) x time.end", low=0.0)},
    _prepare,
    _figures,
    _watch,
))
