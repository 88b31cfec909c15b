"""The study ``ballistic``: a flat-nosed cylinder normally hits a plate (case ``pmma-ballistic``).

The physics is a problem description (``cases/pmma-ballistic.toml``). Axisymmetric (x = r,
y = z): the generator ``plate-and-impactor`` (:mod:`icrit.model.mesh_generators.plate_and_impactor`)
makes the plate of thickness H and radius R_p in -H <= z <= 0 and the impactor, a cylinder of
radius R_i and length L_i standing on it (0 <= z <= L_i, touching at t = 0, never overlapping),
sharing no nodes; the impactor moves at -V along z (``loads.impact``, an initial velocity
[0, -V] of the group ``impactor``); a node-to-segment contact (``contacts.impactor``,
:mod:`icrit.model.contact`) keeps the plate's nodes out of the impactor, also after cells under
it have been killed, so the impactor meets each new surface the erosion opens. The plate
(``materials.plate``) fractures by criterion (5) on σrr, σzz and the hoop stress σθθ with
element death (the paper, section 10: LS-DYNA with element death) in the group ``fracture``
(its cells of size d within ``mesh.fracture_radius`` of the axis); its rim is clamped
(``supports.rim``) or free (no support). ``materials.impactor.rigid = true`` makes the impactor
one rigid body.

What the study adds:

- ``study.impactor_mass`` > 0 sets the impactor's density ρ = m / (π R_i² L_i)
  (``materials.impactor.rho``; its elastic constants stay the material's); 0 keeps the density;
- ``mesh.fracture_radius = 0``: min(R_p, 3 R_i + H); ``mesh.impactor_cell_size = 0``: the plate's
  cell size h times c_d(impactor) / c_d(plate) (no finer than the plate's stable step needs,
  the impactor's waves being faster), at most R_i / 4 and L_i / 4;
- ``time.end = 0``: twice the time to pass the plate and half the impactor at the impact speed,
  plus 4 H / c_d of the plate (its own response time): ample for perforation above the limit;
  below it the impactor stops (or rebounds) well before;
- the probes ``impactor_velocity`` (the impactor's mass-weighted mean velocity along z),
  ``nose_position`` (the mean z of its nose nodes) and ``contact_force`` (the contact's total
  normal force, N per radian);
- the figures ``perforated`` (the nose has passed the plate's back face and the impactor is not
  being pushed back), ``residual_velocity`` (its mean velocity along the shot line at the end,
  0 when not perforated), ``final_velocity``, ``final_nose_position``, ``impact_speed``,
  ``impactor_mass`` (kg, of the whole cylinder), the geometry (``thickness``, ``plate_radius``,
  ``fracture_radius``, ``impactor_radius``, ``impactor_length``, ``cell_size``,
  ``impactor_cell_size``) and ``warnings`` (fracture cells more than 10 % off d).
  ``icrit ballistic`` runs the residual-velocity curves and bisects the ballistic limit.

The experiment's impactor dimensions and mass are not at hand (section 10 of the paper
names a steel cylinder only): the case file's defaults are chosen, and say so.
"""

from __future__ import annotations

import copy
import math
from dataclasses import replace

import numpy as np

from icrit.errors import InputError
from icrit.model.description import Key
from icrit.model.mesh_generators import plate_and_impactor_3d as solid_generator
from icrit.model.mesh_generators.plate_and_impactor import NAME as GENERATOR
from icrit.model.mesh_generators.plate_and_impactor import default_fracture_radius, impactor_divisions
from icrit.setups.studies import Built, Study, Watch, entry_of, register_study

STUDY = "ballistic"

#: The material entries the study reads.
MATERIALS = ("plate", "impactor")

#: The generator of each analysis the study runs: the axisymmetric cylinder on a circular plate,
#: and the solid quarter model (a cylinder on a square plate, planes x = 0 and y = 0).
GENERATORS = {"axisymmetric": GENERATOR, "solid": solid_generator.NAME}


def dilatational_speed(material) -> float:
    """c_d = sqrt((λ + 2μ)/ρ) of a 3D (axisymmetric) body."""
    lam = material.E * material.nu / ((1 + material.nu) * (1 - 2 * material.nu))
    mu = material.E / (2 * (1 + material.nu))
    return math.sqrt((lam + 2 * mu) / material.rho)


def is_solid(data: dict) -> bool:
    """The case is the solid (3D) model."""
    return data["body"]["analysis"] == "solid"


def impact_speed(data: dict) -> float:
    """V of ``loads.impact`` (an initial velocity [0, -V] of the impactor, V > 0; [0, 0, -V] in a solid)."""
    spec = entry_of(data, "loads", "impact", "initial_velocity", STUDY)
    value = spec["value"]
    dim = 3 if is_solid(data) else 2
    if len(value) != dim or any(value[:-1]) or not value[-1] < 0.0:
        raise InputError("loads.impact.value", value, ("[0.0, -V]" if dim == 2 else "[0.0, 0.0, -V]") +
                         " with an impact speed V > 0 m/s (along the axis, normal to the plate)")
    if spec["gradient"]:
        raise InputError("loads.impact.gradient", spec["gradient"], "[] (the impactor moves as a whole)")
    return -float(value[-1])


def _check(data: dict, materials: dict) -> None:
    analysis = data["body"]["analysis"]
    if analysis not in GENERATORS:
        raise InputError("body.analysis", analysis, "'axisymmetric' (a cylinder on a circular plate) or 'solid' "
                         "(the quarter model)")
    if data["mesh"]["generator"] != GENERATORS[analysis]:
        raise InputError("mesh.generator", data["mesh"]["generator"] or data["mesh"]["file"],
                         f"{GENERATORS[analysis]!r} with body.analysis = {analysis!r} (the study reads its geometry "
                         "and groups)")
    if analysis == "solid" and data["mesh"]["symmetry"] != "quarter":
        raise InputError("mesh.symmetry", data["mesh"]["symmetry"], "'quarter' (a normal impact)")
    missing = [name for name in MATERIALS if name not in materials]
    if missing:
        raise InputError(f"materials.{missing[0]}", "missing", f"[materials.plate] and [materials.impactor] "
                         f"entries: the study {STUDY!r} reads them")


def _prepare(data: dict, materials: dict) -> dict:
    _check(data, materials)
    speed = impact_speed(data)
    out = copy.deepcopy(data)
    mesh, study = out["mesh"], out["study"]
    R_i, L_i = mesh["impactor_radius"], mesh["impactor_length"]
    impactor = materials["impactor"]
    mass = study["impactor_mass"]
    if mass > 0:
        if out["materials"]["impactor"]["rho"] != 0.0:
            raise InputError("study.impactor_mass", mass, "0 when materials.impactor.rho is given (the mass sets "
                             "the density)")
        # The impactor's density follows from its mass (its elastic constants stay those of the material).
        impactor = replace(impactor, rho=mass / (math.pi * R_i ** 2 * L_i))
    if mesh["fracture_radius"] == 0.0:
        mesh["fracture_radius"] = (solid_generator.fracture_radius(mesh) if is_solid(out)
                                   else default_fracture_radius(mesh))
    h = min(m.d for m in materials.values()) / mesh["cells_per_d"]       # the generator's fracture cell size
    if mesh["impactor_cell_size"] == 0.0:
        # No finer than the plate's stable step needs (its waves are faster), at least 4 across its
        # radius and its length.
        ratio = dilatational_speed(impactor) / dilatational_speed(materials["plate"])
        mesh["impactor_cell_size"] = min(h * ratio, R_i / 4, L_i / 4)
    if mass > 0:
        # The solid's meshed section is a polygon inside the circle: its density is the mass over
        # the volume as meshed (the cell size above took the cylinder's, 1 % apart at 4 cells).
        volume = solid_generator.impactor_volume(mesh, h) if is_solid(out) else math.pi * R_i ** 2 * L_i
        out["materials"]["impactor"]["rho"] = mass / volume
    if out["time"]["end"] == 0.0:
        # Time for the impactor to pass the plate at its initial speed, twice over, plus the
        # plate's own response time: ample for perforation above the limit; below it the
        # impactor stops (or rebounds) well before.
        H = mesh["thickness"]
        out["time"]["end"] = 2.0 * (H + 0.5 * L_i) / speed + 4.0 * H / dilatational_speed(materials["plate"])
    return out


def _watch(data: dict, materials: dict, built: Built) -> Watch:
    from icrit.discrete.fem import node_masses
    from icrit.model.mesh import region_cell_sizes

    problem = built.problem
    mesh = problem.mesh
    axis = problem.dim - 1                 # the shot line: z (y = z in the axisymmetric plane)
    L_i = data["mesh"]["impactor_length"]
    # Read-outs: the impactor's mean velocity along z and its nose (lowest node) position.
    node_mass = node_masses(problem)
    impactor_nodes = np.unique(mesh.cells[mesh.cell_groups["impactor"]])
    impactor_mass = float(node_mass[impactor_nodes].sum())
    nose_nodes = impactor_nodes[np.isclose(mesh.points[impactor_nodes, axis], 0.0, atol=1e-12 * L_i)]
    # Fracture cells of size d: their widths follow from mesh.fracture_radius, their heights from
    # mesh.thickness (warnings beyond 10 % off; the generator refuses beyond a factor 2); a solid's
    # by the edge of the cube of their volume.
    fields = "mesh.fracture_radius" if problem.dim == 3 else ("mesh.fracture_radius", "mesh.thickness")
    warnings = region_cell_sizes(mesh, mesh.cell_groups["fracture"], materials["plate"].d, fields,
                                 cells_per_d=data["mesh"]["cells_per_d"],
                                 measure="area" if problem.dim == 3 else "extents")["warnings"]
    record: dict = {"velocity": [], "nose": [], "mesh": {"impactor_mass": impactor_mass, "warnings": warnings}}

    def impactor_velocity(backend):
        v = backend.nodal_field("velocity")[impactor_nodes, axis]
        value = float(node_mass[impactor_nodes] @ v) / impactor_mass
        record["velocity"].append(value)
        return value

    def nose_position(backend):
        value = float(np.mean(mesh.points[nose_nodes, axis] + backend.nodal_field("displacement")[nose_nodes, axis]))
        record["nose"].append(value)
        return value

    def contact_force(backend):
        # Total normal force of the contact (N per radian axisymmetric, N of the modelled quarter in a
        # solid); passes without contact give 0.
        record["escaped"] = int(sum(p.escaped_nodes for p in backend.passes()))
        return float(sum(p.normal_force for p in backend.passes()))

    return Watch(probes={"impactor_velocity": impactor_velocity, "nose_position": nose_position,
                         "contact_force": contact_force}, record=record)


def _figures(summary: dict, data: dict, materials: dict, record: dict) -> dict:
    mesh = data["mesh"]
    H, R_i, L_i = mesh["thickness"], mesh["impactor_radius"], mesh["impactor_length"]
    h = materials["plate"].d / mesh["cells_per_d"]
    h_min = min(m.d for m in materials.values()) / mesh["cells_per_d"]
    if is_solid(data):
        n_square, n_ring, n_l = solid_generator.impactor_divisions(mesh, h_min)
        geometry = {"plate_half_width": mesh["width"], "model": "quarter",
                    "impactor_cell_size": max(R_i / (n_square + n_ring), L_i / n_l)}
        # The modelled quarter's mass times four: the whole impactor.
        whole: float = solid_generator.COPIES["quarter"]
    else:
        n_r, n_l = impactor_divisions(mesh, h_min)
        geometry = {"plate_radius": mesh["radius"], "impactor_cell_size": max(R_i / n_r, L_i / n_l)}
        whole = 2 * math.pi                         # per radian: times the full turn
    out = {"thickness": H, **geometry, "fracture_radius": mesh["fracture_radius"], "impactor_radius": R_i,
           "impactor_length": L_i, "cell_size": h, "impact_speed": impact_speed(data),
           "impactor_mass": record["mesh"]["impactor_mass"] * whole, "warnings": record["mesh"]["warnings"]}
    if record["velocity"]:
        v_end = -record["velocity"][-1]
        nose_end = record["nose"][-1] if record["nose"] else 0.0
        perforated = bool(nose_end < -H and v_end > 0)
        out.update(perforated=perforated, residual_velocity=v_end if perforated else 0.0,
                   final_velocity=v_end, final_nose_position=nose_end)
    if is_solid(data):
        # Loose fragments of the eroded plate that drifted across a symmetry plane, where their
        # mirror images would have met them: the contact left them out (icrit.adapters._contact3d).
        out["contact_escaped_nodes"] = record.get("escaped", 0)
    return out


register_study(Study(
    STUDY,
    "a flat-nosed cylinder normally hits a plate (axisymmetric: mesh.generator = \"plate-and-impactor\"; or the "
    "solid quarter model: body.analysis = \"solid\", mesh.generator = \"plate-and-impactor-3d\" with symmetry = "
    "\"quarter\"; [materials.plate] and [materials.impactor], loads.impact: an initial velocity [0, -V] of the "
    "impactor, [0, 0, -V] in a solid): "
    "study.impactor_mass > 0 sets materials.impactor.rho = m / (pi R_i^2 L_i); mesh.fracture_radius = 0 takes "
    "min(radius, 3 impactor_radius + thickness), mesh.impactor_cell_size = 0 the plate's h x c_d(impactor) / "
    "c_d(plate) (at most a quarter of its radius and length), time.end = 0 ends the run at 2 (H + L_i/2) / V + "
    "4 H / c_d(plate); records the impactor's mean velocity, its nose position and the contact force as probes "
    "and reports perforated, residual_velocity (0 when not perforated), final_velocity, final_nose_position, "
    "impact_speed, impactor_mass and the geometry",
    {"impactor_mass": Key("float", 0.0, "mass of the impactor (the whole cylinder); > 0 sets its density, "
                          "0 = from its material's density", unit="kg", low=0.0)},
    _prepare,
    _figures,
    _watch,
))
