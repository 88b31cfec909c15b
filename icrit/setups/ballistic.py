"""Ballistic impact: a flat-nosed cylinder normally hits a plate (case ``pmma-ballistic``).

``ballistic`` (case ``pmma-ballistic``)
    Axisymmetric (x = r, y = z). The plate, of thickness H and radius R_p, lies in
    -H <= z <= 0; the impactor, a cylinder of radius R_i and length L_i, stands on it
    (0 <= z <= L_i, touching at t = 0, never overlapping) and moves at -V along z.
    The two bodies share no nodes: a node-to-segment contact (:mod:`icrit.model.contact`)
    keeps the plate's nodes out of the impactor, also after cells under it have been
    killed, so the impactor meets each new surface the erosion opens.

    The plate fractures by criterion (5) on σrr, σzz and the hoop stress σθθ, with
    element death (the paper, section 10: LS-DYNA with element death): a cell whose
    window reaches σc in any of the three directions is removed. Only the cells
    within ``target.fracture_radius`` of the axis can fracture; they are of size d
    in r and z (H/round(H/d) across the thickness), the plate outside is graded
    coarser towards its rim. The rim is free or clamped (``target.rim``).

Outputs (summary)
    ``perforated`` (the impactor's nose has passed the plate's back face and the
    impactor is not being pushed back), ``residual_velocity`` (its mean velocity along
    the shot line at the end, 0 when not perforated), ``eroded_cells``, the impactor's
    velocity and nose position as probes, the energy balance. ``icrit ballistic``
    runs the residual-velocity curves and bisects the ballistic limit.

The experiment's impactor dimensions and mass are not at hand (section 10 of the paper
names a steel cylinder only): the case file's defaults are chosen, and say so.
"""

from __future__ import annotations

import math

import numpy as np

from icrit.discrete.fem import node_masses
from icrit.errors import InputError
from icrit.model.case import get, optional
from icrit.model.loads import InitialVelocity, PrescribedDisplacement
from icrit.model.materials import get_material
from icrit.model.mesh import Mesh, rectangle, region_cell_sizes
from icrit.model.meshing import graded_coords
from icrit.model.problem import Problem
from icrit.rules.element import ElementStressRule
from icrit.run.orchestrator import Setup
from icrit.setups import register_model
from icrit.setups.common import material_from, user_dt

ANALYSIS = "axisymmetric"


def dilatational_speed(material) -> float:
    """c_d = sqrt((λ + 2μ)/ρ) of a 3D (axisymmetric) body."""
    lam = material.E * material.nu / ((1 + material.nu) * (1 - 2 * material.nu))
    mu = material.E / (2 * (1 + material.nu))
    return math.sqrt((lam + 2 * mu) / material.rho)


def _join(a: Mesh, b: Mesh, names: tuple) -> Mesh:
    """Two meshes as one, sharing no node; groups prefixed by ``names`` (cell groups: the names)."""
    offset = len(a.points)
    points = np.vstack([a.points, b.points])
    cells = np.vstack([a.cells, b.cells + offset])
    edge_groups = {f"{names[0]}_{k}": v for k, v in a.edge_groups.items()}
    edge_groups.update({f"{names[1]}_{k}": v + offset for k, v in b.edge_groups.items()})
    cell_groups = {names[0]: np.arange(a.n_cells), names[1]: a.n_cells + np.arange(b.n_cells)}
    return Mesh(points, cells, a.cell_type, edge_groups=edge_groups, cell_groups=cell_groups)


def plate_and_impactor(data: dict, target_material, impactor_material):
    """The mesh (plate cells first), the fracture cells and the geometry of a ballistic case."""
    d = target_material.d
    H = get(data, "target.thickness", float, low=0.0, low_open=True)
    R_p = get(data, "target.radius", float, low=0.0, low_open=True)
    R_i = get(data, "impactor.radius", float, low=0.0, low_open=True)
    L_i = get(data, "impactor.length", float, low=0.0, low_open=True)
    R_f = get(data, "target.fracture_radius", float, low=0.0)
    R_f = R_f if R_f > 0 else min(R_p, 3.0 * R_i + H)
    if R_f > R_p:
        raise InputError("target.fracture_radius", R_f, f"<= target.radius = {R_p:g} m")
    if R_i >= R_p:
        raise InputError("impactor.radius", R_i, f"< target.radius = {R_p:g} m")
    per_d = get(data, "mesh.cells_per_d", int, low=1)
    growth = get(data, "mesh.growth", float, low=1.0, low_open=True, high=2.0)
    h = d / per_d
    n_z = max(1, round(H / h))
    z_lines = np.linspace(-H, 0.0, n_z + 1)
    r_lines = graded_coords(0.0, R_p, h, max(h, R_p / 8), 0.0, R_f, ratio=growth)
    plate = rectangle(0, 0, 1, 1, x_coords=r_lines, y_coords=z_lines)
    # The impactor's cells: no finer than the plate's stable step needs (its waves are faster),
    # at least 4 across its radius and its length.
    speed_ratio = dilatational_speed(impactor_material) / dilatational_speed(target_material)
    h_i = min(h * speed_ratio, R_i / 4, L_i / 4)
    n_r, n_l = max(4, math.ceil(R_i / h_i)), max(4, math.ceil(L_i / h_i))
    impactor = rectangle(R_i, L_i, n_r, n_l)
    mesh = _join(plate, impactor, ("target", "impactor"))
    centres = mesh.centroids()
    target = mesh.cell_groups["target"]
    fracture = target[centres[target, 0] < R_f]
    # Cells of size d / cells_per_d: their widths follow from R_f, their heights from H (warnings
    # beyond 10 % off, refused beyond a factor 2).
    warnings = region_cell_sizes(mesh, fracture, d, ("target.fracture_radius", "target.thickness"),
                                 cells_per_d=per_d)["warnings"]
    geometry = {"thickness": H, "plate_radius": R_p, "fracture_radius": R_f, "impactor_radius": R_i,
                "impactor_length": L_i, "cell_size": h, "impactor_cell_size": max(R_i / n_r, L_i / n_l)}
    return mesh, fracture, geometry, warnings


@register_model("ballistic")
def ballistic(case):
    from icrit.model.contact import check_no_overlap, impact_contact, rigid_tie
    from icrit.model.viscosity import viscosity_from

    data = case.data
    target_material = material_from(data, "material")
    impactor_material = get_material(get(data, "impactor.material", str))
    speed = get(data, "load.speed", float, low=0.0, low_open=True)
    mass_wanted = get(data, "impactor.mass", float, low=0.0)
    R_i = get(data, "impactor.radius", float, low=0.0, low_open=True)
    L_i = get(data, "impactor.length", float, low=0.0, low_open=True)
    volume = math.pi * R_i ** 2 * L_i
    if mass_wanted > 0:
        # The impactor's density follows from its mass (its elastic constants stay those of the material).
        from dataclasses import replace

        impactor_material = replace(impactor_material, name=f"{impactor_material.name} (mass {mass_wanted:g} kg)",
                                    rho=mass_wanted / volume)
    mesh, fracture, geometry, warnings = plate_and_impactor(data, target_material, impactor_material)
    target_cells = mesh.cell_groups["target"]
    impactor_cells = mesh.cell_groups["impactor"]
    check_no_overlap(mesh, impactor_cells, target_cells)
    material_of_cell = np.zeros(mesh.n_cells, dtype=np.int64)
    material_of_cell[impactor_cells] = 1
    loads = [InitialVelocity((0.0, -speed), group="impactor")]
    rim = get(data, "target.rim", str, choices=("free", "clamped"))
    if rim == "clamped":
        zero = lambda t: 0.0 * np.asarray(t)                     # noqa: E731  (a history of value 0)
        loads += [PrescribedDisplacement("target_right", 0, zero), PrescribedDisplacement("target_right", 1, zero)]
    contact = impact_contact(mesh, impactor_cells, target_cells, name="impactor")
    tie = np.arange(len(mesh.points))
    if get(data, "impactor.rigid", bool):
        # A rigid impactor: all its nodes move as one site (no strain, translation along z only).
        tie = rigid_tie(tie, impactor_cells, mesh)
    problem = Problem(mesh, (target_material, impactor_material), ANALYSIS, tuple(loads),
                      material_of_cell=material_of_cell, tie=tie, contacts=(contact,), viscosity=viscosity_from(case),
                      description=f"{geometry['impactor_radius'] * 2e3:g} mm x {L_i * 1e3:g} mm "
                                  f"{impactor_material.name} cylinder at {speed:g} m/s onto a "
                                  f"{geometry['thickness'] * 1e3:g} mm {target_material.name} plate")
    directions = tuple(get(data, "criterion.directions", list))
    rule = ElementStressRule(directions=directions, action="erode", cells=fracture,
                             max_blocks=optional(data, "numerics.max_blocks"))

    # Read-outs: the impactor's mean velocity along z and its nose (lowest node) position.
    node_mass = node_masses(problem)
    impactor_nodes = np.unique(mesh.cells[impactor_cells])
    impactor_mass = float(node_mass[impactor_nodes].sum())
    nose_nodes = impactor_nodes[np.isclose(mesh.points[impactor_nodes, 1], 0.0, atol=1e-12 * L_i)]
    H = geometry["thickness"]
    record = {"velocity": [], "nose": []}

    def impactor_velocity(backend):
        v = backend.nodal_field("velocity")[impactor_nodes, 1]
        value = float(node_mass[impactor_nodes] @ v) / impactor_mass
        record["velocity"].append(value)
        return value

    def nose_position(backend):
        value = float(np.mean(mesh.points[nose_nodes, 1] + backend.nodal_field("displacement")[nose_nodes, 1]))
        record["nose"].append(value)
        return value

    def contact_force(backend):
        # Total normal force of the contact (N per radian); passes without contact give 0.
        return float(sum(p.normal_force for p in backend.passes()))

    t_end = get(data, "time.t_end", float, low=0.0)
    if t_end <= 0:
        # Time for the impactor to pass the plate at its initial speed, twice over, plus the
        # plate's own response time: ample for perforation above the limit; below it the
        # impactor stops (or rebounds) well before.
        t_end = 2.0 * (H + 0.5 * L_i) / speed + 4.0 * H / dilatational_speed(target_material)

    def post(summary):
        out = dict(geometry)
        out.update(impact_speed=speed, impactor_mass=impactor_mass * 2 * math.pi, warnings=warnings,
                   eroded_cells=int((~rule.alive_cells()).sum()))
        if record["velocity"]:
            v_end = -record["velocity"][-1]
            nose_end = record["nose"][-1] if record["nose"] else 0.0
            perforated = bool(nose_end < -H and v_end > 0)
            out.update(perforated=perforated, residual_velocity=v_end if perforated else 0.0,
                       final_velocity=v_end, final_nose_position=nose_end)
        return out

    snapshots = get(data, "output.snapshots", int, low=0)
    return Setup(problem=problem, rules=[rule], t_end=t_end, dt=user_dt(data),
                 safety=get(data, "time.safety", float, low=0.1, high=1.0),
                 record_every=get(data, "output.record_every", int, low=0),
                 probes={"impactor_velocity": impactor_velocity, "nose_position": nose_position,
                         "contact_force": contact_force}, post=post,
                 probe_state={"record": record},        # what the probes kept, for checkpoints
                 snapshot_times=tuple(np.linspace(0.0, t_end, snapshots + 1)) if snapshots else (),
                 snapshot_fields=tuple(get(data, "output.fields", list)))
