"""A user's own problem: from a problem description (``model = "problem"``) to a run.

The description (:mod:`icrit.model.description`, reference in ``cases/README.md``) names a
mesh and attaches materials, loads, supports, fracture regions, contacts and probes to its
named groups. This builder reads or meshes the mesh, checks that every group a table names
exists and has the right kind (cells for materials and fracture regions, boundary edges for
pressures and tractions), gives the cells of split-node regions nodes of their own, and builds
the :class:`~icrit.model.problem.Problem`, the fracture rule and the probes.

All fracture regions feed one :class:`~icrit.rules.element.ElementStressRule` (the backend
gathers the stresses of one set of cells), so the regions of a problem share their
directions and actions; regions that differ are refused with the keys that differ.

Mesh sizes
    A ``.geo`` is meshed with cells of d / ``mesh.cells_per_d`` in the fracture regions (d of
    each region's material) and ``mesh.size`` elsewhere. Cells of a read mesh are taken as
    they are. Either way the fracture regions' cells are checked against d: a warning beyond
    10 %, a refusal beyond a factor 2 (criterion (5) stands for (1) only in cells of size d).
"""

from __future__ import annotations

import math
import warnings
from dataclasses import replace
from pathlib import Path

import numpy as np

from icrit.discrete.couples import CoupleSets
from icrit.errors import InputError, UnknownNameError
from icrit.model.loads import (
    Constant,
    InitialDisplacement,
    InitialVelocity,
    PrescribedDisplacement,
    PrescribedVelocity,
    Pressure,
    Pulses,
    Ramp,
    Step,
    Symmetry,
    Tabulated,
    Traction,
    Trapezoid,
)
from icrit.model.materials import Material, check_plausible, get_material
from icrit.model.mesh import Mesh, region_cell_sizes
from icrit.model.problem import Problem
from icrit.rules.base import FractureRule
from icrit.rules.element import ElementStressRule
from icrit.run.orchestrator import Setup
from icrit.setups import register_model
from icrit.setups.common import MATERIAL_KEYS

#: Component names of the description and their indices (z: solid problems only).
COMPONENTS = {"x": 0, "y": 1, "z": 2}

#: The analysis of a solid (3D) body; the others are 2D.
SOLID = "solid"

#: Coarse cell size of a .geo (``mesh.size = 0``) in units of the fracture cell size: coarse
#: enough to save cells, fine enough that waves of the fracture region's length cross it.
COARSE_FACTOR = 4.0


@register_model("problem")
def problem_setup(case) -> Setup:
    """The :class:`~icrit.run.orchestrator.Setup` of a problem description."""
    data = case.data
    # A study may complete a material (e.g. an impactor's density from its mass): its prepare sees the complete ones.
    materials = materials_of(data, incomplete=bool(data["case"]["study"]))
    study = None
    if data["case"]["study"]:
        from icrit.setups.studies import get_study

        study = get_study(data["case"]["study"])
        data = study.prepare({**data, "study": study.checked_parameters(data["study"])}, materials)
        # A study may derive constants (e.g. an impactor's density from its mass): read them again.
        materials = materials_of(data)
    elif data["time"]["end"] == 0.0:
        raise InputError("time.end", 0.0, "an end time > 0 s (0 only when the case's study derives it)")
    fracture = data["fracture"]
    mesh = mesh_of(data, materials)
    _check_dimension(data, mesh)
    material_of_cell = _material_of_cell(data, mesh, materials)
    cracks = [e for e in fracture if fracture[e]["kind"] == "crack-line"]
    if cracks and len(fracture) > 1:
        raise InputError(f"fracture.{cracks[0]}", "with other fracture entries", "a crack line as the only "
                         "[fracture] entry (its rule and a cell criterion would both ask the backend for stresses)")
    interfaces = [e for e in fracture if fracture[e]["kind"] == "interface"]
    region_cells, directions, actions, entries = _fracture_region(data, mesh, exclude=cracks + interfaces)
    tie = None
    couples = None
    if any(data["fracture"][e]["kind"] == "split-node" for e in entries):
        from icrit.model.meshing import split_nodes

        split = np.unique(np.concatenate([_cells_of(mesh, g, f"fracture.{e}.groups")
                                          for e in entries if fracture[e]["kind"] == "split-node"
                                          for g in fracture[e]["groups"]]))
        mesh, tie = split_nodes(mesh, split)
        couples = CoupleSets(mesh, tie)
    size_figures = _check_region_sizes(mesh, region_cells, material_of_cell, list(materials.values()), entries,
                                        data["mesh"]["cells_per_d"])
    analysis = data["body"]["analysis"]
    if "t" in directions and analysis != "axisymmetric":
        raise InputError(f"fracture.{entries[0]}.directions", "t", "'x', 'y' (and 'z' in a solid; the hoop stress "
                         "'t' only with body.analysis = \"axisymmetric\")")
    if "z" in directions and analysis != SOLID:
        raise InputError(f"fracture.{entries[0]}.directions", "z", "'x' and 'y' ('z' only with body.analysis = "
                         "\"solid\")")
    loads = tuple(_loads(data, mesh)) + tuple(_supports(data, mesh))
    contacts = tuple(_contacts(data, mesh, tie))
    crack = None
    if cracks:
        crack, held, mesh, material_of_cell, mirror = _crack_line(data, cracks[0], mesh, loads, material_of_cell,
                                                                  tuple(materials.values()))
        loads = loads + held
        contacts = contacts + mirror
    from icrit.model.viscosity import viscosity_from

    problem = Problem(mesh, tuple(materials.values()), analysis, loads, material_of_cell=material_of_cell,
                      thickness=data["body"]["thickness"] if analysis not in ("axisymmetric", SOLID) else 1.0,
                      tie=_rigid_tie(data, mesh, material_of_cell, tie),
                      contacts=contacts, viscosity=viscosity_from(case),
                      description=data["case"]["description"] or f"problem on {Path(data['mesh']['file']).name}")
    if data["initial"]["state"] == "static":
        from icrit.discrete.fem import static_solution

        problem = replace(problem, loads=problem.loads + (InitialDisplacement(static_solution(problem)),))
    # The interfaces open before the cell criterion reads the stresses of the substep.
    rules: list[FractureRule] = [_interface_rule(data, e, mesh, couples) for e in interfaces]
    rule = None
    if crack is not None:
        rules.append(crack)
    elif entries:
        rule = ElementStressRule(directions=directions, action=dict(zip(directions, actions, strict=True)),
                                 cells=region_cells, couples=couples, max_blocks=data["numerics"]["max_blocks"],
                                 track_peak=any(fracture[e]["track_peak"] for e in entries),
                                 ring_precision=data["numerics"]["window_precision"])
        rules.append(rule)
    t_end = data["time"]["end"]
    snapshots = data["output"]["snapshots"]
    tau_min = min(m.tau for m in materials.values())
    probes = _probes(data, mesh)
    watch = None
    if study is not None:
        from icrit.setups.studies import Built

        watch = study.watch(data, materials, Built(problem, tuple(rules), couples))
        clash = sorted(set(watch.probes) & set(probes))
        if clash:
            raise InputError(f"probes.{clash[0]}", clash[0], f"a name the study {study.name!r} does not record "
                             f"(it records {', '.join(sorted(watch.probes))})")
        probes.update(watch.probes)
        if watch.rules is not None:
            rules = list(watch.rules)

    def post(summary):
        out = {"cells": mesh.n_cells, "nodes": mesh.n_nodes, **size_figures}
        if rule is not None:
            alive = rule.alive_cells()
            out["eroded_cells"] = int((~alive).sum())
            if couples is not None:
                out["couple_sets_released"] = int(summary.get("n_events", 0))
        if study is not None:
            out.update(study.figures(summary, data, materials, watch.record))
        return out
    stop = data["time"]["stop_after_events"]
    contact_keys = [f"contacts.{name}" for name in data["contacts"]]
    contact_keys += [f"fracture.{name}.mirror" for name in cracks if fracture[name]["mirror"]]
    feature_keys = {"contact": ", ".join(contact_keys), "initial_displacement":
                    "initial.state", "axisymmetric": "body.analysis", "several_materials": "materials",
                    "bulk_viscosity": "numerics.bulk_viscosity"}
    return Setup(problem=problem, rules=rules, t_end=t_end, dt=data["time"]["dt"] or None,
                 dt_max=data["time"]["dt_max"] or _resolution_cap(tau_min, data["time"]["resolution"]),
                 safety=data["time"]["safety"],
                 snapshot_times=tuple(np.linspace(0.0, t_end, snapshots + 1)) if snapshots else (),
                 snapshot_fields=tuple(data["output"]["fields"]), stop_after_events=stop or None,
                 record_every=data["output"]["record_every"],
                 probes=probes, probe_state=dict(watch.record) if watch is not None else {}, post=post,
                 feature_keys=feature_keys)


def _check_dimension(data: dict, mesh) -> None:
    """The analysis matches the mesh (solid: a 3D mesh), and a solid has none of the 2D-only parts."""
    solid = data["body"]["analysis"] == SOLID
    if solid != (mesh.points.shape[1] == 3):
        source = f"mesh.generator = {data['mesh']['generator']!r}" if data["mesh"]["generator"] else "mesh.file"
        raise InputError("body.analysis", data["body"]["analysis"],
                         "\"solid\" for a 3D mesh (e.g. mesh.generator = \"box\")" if not solid else
                         f"plane_strain, plane_stress or axisymmetric for the 2D mesh of {source} (\"solid\" needs a "
                         "3D mesh, e.g. mesh.generator = \"box\")")
    if not solid:
        return
    for entry, table in data["fracture"].items():
        if table["kind"] in ("crack-line", "interface"):
            raise InputError(f"fracture.{entry}.kind", table["kind"], "split-node or element-death in a solid "
                             "(crack lines and interfaces are 2D)")
    if data["initial"]["state"] == "static":
        raise InputError("initial.state", "static", "rest in a solid (the static preload is 2D)")
    if data["numerics"]["bulk_viscosity"]:
        raise InputError("numerics.bulk_viscosity", data["numerics"]["bulk_viscosity"], "[] in a solid (bulk "
                         "viscosity is 2D)")


def _component(name: str, mesh, key: str) -> int:
    """The index of component ``name`` (z only in a solid)."""
    dim = mesh.points.shape[1]
    if COMPONENTS[name] >= dim:
        raise InputError(key, name, "'x' or 'y' ('z' only with body.analysis = \"solid\")")
    return COMPONENTS[name]


def _resolution_cap(tau: float, resolution: int) -> float | None:
    """The substep cap tau / resolution (``None``: no cap, resolution 0)."""
    return tau / resolution if resolution else None


# ------------------------------------------------------------------ materials
def materials_of(data: dict, incomplete: bool = False) -> dict[str, Material]:
    """The materials of a description by name, each checked for plausible constants (``incomplete``:
    the materials of constants without a library name that miss some are left out, not refused)."""
    out = {}
    for name, table in data["materials"].items():
        where = f"materials.{name}"
        given = {k: table[k] for k in MATERIAL_KEYS if table[k] != 0.0}
        if table["name"]:
            base = get_material(table["name"])
            # The library's name stays (reports name the material), marked when the case changes it.
            material = base if not given else _material(
                where, replace, base, name=f"{base.name} (modified)", source=base.source + "; modified by the case",
                **given)
        else:
            missing = [f"{where}.{k}" for k in MATERIAL_KEYS if k not in given]
            if missing and incomplete:
                continue
            if missing:
                raise InputError(where, "no library name", "a library material (name = ...; see `icrit materials`) "
                                 "or all six constants: missing " + ", ".join(missing))
            material = _material(where, Material, name, source="given in the case", **given)
        check_plausible(material, where)
        out[name] = material
    return out


def _material(where: str, build, *args, **kwargs) -> Material:
    """``build(*args, **kwargs)`` (a :class:`Material`), its errors naming the case's key
    (``materials.NAME.E``, where :class:`Material` says ``material.E``)."""
    try:
        return build(*args, **kwargs)
    except InputError as exc:
        raise InputError(exc.field.replace("material.", f"{where}.", 1), exc.value, exc.allowed) from None


def _rigid_tie(data: dict, mesh: Mesh, material_of_cell: np.ndarray, tie):
    """``tie`` with the nodes of each rigid material (``materials.NAME.rigid``) one site: a rigid body
    (:func:`icrit.model.contact.rigid_tie`); ``tie`` itself when no material is rigid. Contacts keep
    the tie without the rigid bodies (their master surfaces are the bodies' boundaries)."""
    from icrit.model.contact import rigid_tie

    for i, (name, table) in enumerate(data["materials"].items()):
        if table["rigid"]:
            try:
                tie = rigid_tie(tie, np.flatnonzero(material_of_cell == i), mesh)
            except InputError as exc:
                raise InputError(f"materials.{name}.rigid", True, f"a body whose nodes are tied to no other "
                                 f"body's ({exc.allowed})") from None
    return tie


# ------------------------------------------------------------------ mesh
def mesh_of(data: dict, materials: dict) -> Mesh:
    """The mesh of a description: a .geo meshed at the sizes the fracture regions need, or a
    mesh file read (coordinates scaled by ``mesh.unit``)."""
    spec = data["mesh"]
    if spec["generator"]:
        from icrit.model.generators import get_generator

        h = min(m.d for m in materials.values()) / spec["cells_per_d"]
        return with_groups(get_generator(spec["generator"]).build(spec, h), data["groups"])
    return with_groups(_mesh_from_file(data, materials), data["groups"])


def _mesh_from_file(data: dict, materials: dict) -> Mesh:
    spec = data["mesh"]
    path = Path(spec["file"])
    if not path.is_file():
        raise InputError("mesh.file", str(path), "an existing mesh file (.geo or a format meshio reads)")
    if path.suffix == ".geo":
        from icrit.model.geo import mesh_geo

        fine = _region_sizes(data, materials)
        smallest = min(fine.values()) if fine else min(m.d for m in materials.values()) / spec["cells_per_d"]
        size = spec["size"] or COARSE_FACTOR * smallest
        return mesh_geo(path, size=size, region_sizes=fine, cell_type=spec["cell"], unit=spec["unit"],
                        field="mesh.file")
    from icrit.model.meshing import read_mesh

    mesh = read_mesh(path, field="mesh.file")
    if spec["unit"] != 1.0:
        mesh = replace(mesh, points=mesh.points * spec["unit"])
    return mesh


def with_groups(mesh, groups: dict):
    """``mesh`` with the groups of ``[groups.NAME]`` added: members of group ``of`` inside limits.

    Cells are selected by their centroid, edges and faces by their midpoint, nodes by position;
    limits are inclusive (to 1e-9 of the mesh's extent, so a limit on a grid line takes the line).
    """
    if not groups:
        return mesh
    cell_groups, edge_groups, node_groups = dict(mesh.cell_groups), dict(mesh.boundary_groups), dict(mesh.node_groups)
    tol = 1e-9 * max(float(np.ptp(mesh.points, axis=0).max()), 1e-300)
    dim = mesh.points.shape[1]
    for name, spec in groups.items():
        where = f"groups.{name}"
        if name in cell_groups or name in edge_groups or name in node_groups:
            raise InputError(where, name, "a name no group of the mesh has yet")
        if dim == 2 and spec["z"]:
            raise InputError(f"{where}.z", spec["z"], "[] (a z limit only in a solid)")
        limits = []
        for axis, key in enumerate(("x", "y", "z")[:dim]):
            bounds = spec[key]
            if bounds and (len(bounds) != 2 or bounds[0] > bounds[1]):
                raise InputError(f"{where}.{key}", bounds, "[lowest, highest] or [] (no limit)")
            limits.append((axis, bounds))

        def inside(points, limits=tuple(limits)):
            keep = np.ones(len(points), dtype=bool)
            for axis, bounds in limits:
                if bounds:
                    keep &= (points[:, axis] >= bounds[0] - tol) & (points[:, axis] <= bounds[1] + tol)
            return keep

        source = spec["of"]
        if source == "all" and source not in cell_groups:
            cells = np.arange(mesh.n_cells)
            cell_groups[name] = cells[inside(mesh.centroids())]
        elif source in cell_groups:
            cells = cell_groups[source]
            cell_groups[name] = cells[inside(mesh.centroids()[cells])]
        elif source in edge_groups:
            edges = edge_groups[source]
            edge_groups[name] = edges[inside(mesh.points[edges].mean(axis=1))]
        elif source in node_groups:
            nodes = node_groups[source]
            node_groups[name] = nodes[inside(mesh.points[nodes])]
        else:
            raise UnknownNameError(f"group ({where}.of)", source, _groups_text(mesh, "any"))
        chosen = {**cell_groups, **edge_groups, **node_groups}[name]
        if not len(chosen):
            within = ", ".join(f"{key} {spec[key]}" for key in ("x", "y", "z")[:dim])
            raise InputError(where, f"no member of {source} inside {within}", "limits that hold at least one member")
        mesh = mesh.regrouped(cell_groups, edge_groups, node_groups)
    return mesh


def _region_sizes(data: dict, materials: dict) -> dict[str, float]:
    """Cell size of each fracture-region group: d of the group's material / cells_per_d."""
    material_of_group = {}
    for name, table in data["materials"].items():
        for group in table["groups"] or ["*"]:
            material_of_group[group] = materials[name]
    sizes: dict[str, float] = {}
    for table in data["fracture"].values():
        for group in table["groups"]:
            material = material_of_group.get(group, material_of_group.get("*"))
            if material is None:
                # The group lies inside a material's groups only geometrically: the smallest d is safe.
                material = min(materials.values(), key=lambda m: m.d)
            sizes[group] = min(sizes.get(group, math.inf), material.d / data["mesh"]["cells_per_d"])
    return sizes


def _groups_text(mesh: Mesh, kind: str) -> list[str]:
    groups = {"cell": mesh.cell_groups, "edge": mesh.boundary_groups}.get(kind)
    if groups is None:
        return sorted(set(mesh.cell_groups) | set(mesh.boundary_groups) | set(mesh.node_groups))
    return sorted(groups)


def _cells_of(mesh: Mesh, group: str, key: str) -> np.ndarray:
    if group not in mesh.cell_groups:
        raise UnknownNameError(f"cell group ({key})", group, _groups_text(mesh, "cell"))
    return np.asarray(mesh.cell_groups[group], dtype=np.int64)


def _edge_group(mesh: Mesh, group: str, key: str) -> str:
    if group not in mesh.boundary_groups:
        raise UnknownNameError(f"boundary group ({key})", group, _groups_text(mesh, "edge"))
    return group


def _any_group(mesh: Mesh, group: str, key: str) -> str:
    if group not in mesh.cell_groups and group not in mesh.boundary_groups and group not in mesh.node_groups:
        raise UnknownNameError(f"group ({key})", group, _groups_text(mesh, "any"))
    return group


def _material_of_cell(data: dict, mesh: Mesh, materials: dict) -> np.ndarray:
    names = list(materials)
    index = np.full(mesh.n_cells, -1, dtype=np.int64)
    for i, name in enumerate(names):
        groups = data["materials"][name]["groups"]
        if not groups:
            if len(names) > 1:
                raise InputError(f"materials.{name}.groups", [], "the cell groups of this material (with more "
                                 "than one material each names its groups)")
            index[:] = i
            continue
        for group in groups:
            _claim(index, i, _cells_of(mesh, group, f"materials.{name}.groups"), f"materials.{name}.groups", group,
                   [f"materials.{n}" for n in names])
    if np.any(index < 0):
        raise InputError("materials", f"{int((index < 0).sum())} of {mesh.n_cells} cells without a material",
                         "materials whose groups cover every cell (cell groups: " +
                         ", ".join(_groups_text(mesh, "cell")) + ")")
    return index


def _claim(owner: np.ndarray, k: int, cells: np.ndarray, key: str, group: str, labels: list) -> None:
    """Give ``cells`` to entry ``k`` of ``owner`` (-1: nobody's); refuse cells another entry has."""
    taken = cells[(owner[cells] >= 0) & (owner[cells] != k)]
    if len(taken):
        raise InputError(key, group, f"a group whose cells belong to no other entry: {len(taken)} of its cells "
                         f"are {labels[owner[taken[0]]]}'s")
    owner[cells] = k


# ------------------------------------------------------------------ fracture
def _fracture_region(data: dict, mesh: Mesh, exclude=()):
    """The cells of all fracture regions, their common directions and actions, and the entries."""
    entries = [e for e in data["fracture"] if e not in exclude]
    if not entries:
        return None, ("x", "y"), ("none", "none"), entries
    setting = {}
    owner = np.full(mesh.n_cells, -1, dtype=np.int64)
    for k, entry in enumerate(entries):
        table = data["fracture"][entry]
        default = "ties" if table["kind"] == "split-node" else "erode"
        if not table["groups"]:
            raise InputError(f"fracture.{entry}.groups", [], "at least one cell group that can fracture")
        directions = tuple(table["directions"])
        if not directions or len(set(directions)) != len(directions):
            raise InputError(f"fracture.{entry}.directions", list(directions), "distinct directions of 'x', 'y', 't'")
        unknown = sorted(set(table["actions"]) - set(directions))
        if unknown:
            raise InputError(f"fracture.{entry}.actions", unknown, f"actions for the directions {list(directions)}")
        actions = tuple(table["actions"].get(d, table["action"] or default) for d in directions)
        for d, a in zip(directions, actions, strict=True):
            if a == "ties" and table["kind"] != "split-node":
                raise InputError(f"fracture.{entry}.action", "ties", "'erode' or 'off' in an element-death region "
                                 "(ties exist only in split-node regions)")
            if a == "ties" and d == "t":
                raise InputError(f"fracture.{entry}.actions.t", "ties", "'erode' or 'off' (hoop tension cannot "
                                 "split a 2D couple set)")
        setting[entry] = (directions, actions)
        for group in table["groups"]:
            _claim(owner, k, _cells_of(mesh, group, f"fracture.{entry}.groups"), f"fracture.{entry}.groups", group,
                   [f"fracture.{e}" for e in entries])
    first = setting[entries[0]]
    for entry in entries[1:]:
        if setting[entry] != first:
            raise InputError(f"fracture.{entry}", f"directions/actions {setting[entry]}",
                             f"those of fracture.{entries[0]}, {first}: the fracture regions of a problem share "
                             "one criterion (one set of watched stresses)")
    directions, actions = first
    rule_actions = tuple("none" if a == "off" else a for a in actions)
    return np.flatnonzero(owner >= 0), directions, rule_actions, entries


def _interface_rule(data: dict, entry: str, mesh: Mesh, couples):
    """The :class:`~icrit.rules.interface.UnilateralContactRule` of an interface entry: the couple sets
    that hold nodes of both its groups, opened for good by tension after compression."""
    from icrit.rules.interface import UnilateralContactRule, sites_between

    where = f"fracture.{entry}.between"
    between = data["fracture"][entry]["between"]
    if len(between) != 2 or between[0] == between[1]:
        raise InputError(where, between, "two different cell groups [a, b]")
    if couples is None:
        raise InputError(where, between, "groups that touch in a split-node region (an interface is a line of "
                         "couple sets: give one of them, or the cells along it, a [fracture] entry of kind "
                         "\"split-node\")")
    cells = [_cells_of(mesh, group, where) for group in between]
    sites = sites_between(couples, *cells)
    if not len(sites):
        raise InputError(where, between, "groups that touch: no couple set holds nodes of both")
    return UnilateralContactRule(couples, sites, data["fracture"][entry]["normal"], name=entry)


def _check_region_sizes(mesh, cells, material_of_cell, materials, entries, cells_per_d: int) -> dict:
    if cells is None or not len(cells):
        return {}
    figures: dict = {}
    for i, material in enumerate(materials):
        own = cells[material_of_cell[cells] == i]
        if not len(own):
            continue
        found = region_cell_sizes(mesh, own, material.d, f"fracture.{entries[0]} cells ({material.name})",
                                  cells_per_d=cells_per_d, measure="area")
        for text in found.pop("warnings", []):
            warnings.warn(text, stacklevel=3)
        figures.update({f"{key}_{material.name}": value for key, value in found.items()})
    return figures


def _crack_line(data: dict, entry: str, mesh: Mesh, loads: tuple, material_of_cell: np.ndarray,
                materials: tuple = ()):
    """The :class:`~icrit.rules.crack_line.CrackLineRule` of a crack-line entry, the supports that
    hold its ligament (u_y = 0 on the line; the rule releases it as the crack passes), and with
    ``mirror`` the mesh with a rigid mirror under the line (:mod:`icrit.setups.crack_faces`), its
    materials and its contact: ``(rule, supports, mesh, material_of_cell, contacts)``.

    With ``stop`` the line ahead of the tip is evaluated (and mirrored) up to stop + d only; a
    crack that advances must find line nodes at the tip and at every multiple of d ahead of it
    up to there (d of the material at the tip). A static initial state is a preload that has
    acted for ever: the rule's windows start full of their t = 0 values."""
    from icrit.criterion.forms import form_number
    from icrit.rules.crack_line import TIP_FORMS, CrackLineRule

    spec = data["fracture"][entry]
    where = f"fracture.{entry}"
    if not spec["j_radius"] > 0:
        raise InputError(f"{where}.j_radius", spec["j_radius"], "a radius > 0 m (0 only when the case's study "
                         "derives it)")
    line = _edge_group(mesh, spec["line"], f"{where}.line")
    nodes = mesh.nodes_of(line)
    extent = max(float(np.ptp(mesh.points, axis=0).max()), 1e-300)
    ys = mesh.points[nodes, 1]
    if float(np.ptp(ys)) > 1e-9 * extent:
        raise InputError(f"{where}.line", line, f"a group on a line y = const (this one spans {np.ptp(ys):.3g} m in y)")
    y_line = float(ys.mean())
    tip = spec["tip"]
    if len(tip) != 2:
        raise InputError(f"{where}.tip", tip, "a point [x, y] in m")
    distance = np.hypot(mesh.points[nodes, 0] - tip[0], ys - tip[1])
    if float(distance.min()) > 1e-6 * extent:
        raise InputError(f"{where}.tip", tip, f"a node of {line} (the nearest is {distance.min():.3g} m away)")
    tip_node = int(nodes[int(np.argmin(distance))])
    x_tip = float(mesh.points[tip_node, 0])
    line_nodes = nodes[mesh.points[nodes, 0] >= x_tip - 1e-9 * extent]
    stop = spec["stop"]
    x_stop = None
    if stop != 0.0 or spec["advance"]:
        at_tip = np.flatnonzero((mesh.cells == tip_node).any(axis=1))
        d = materials[int(material_of_cell[at_tip[0]])].d if materials else 0.0
    if stop != 0.0:
        if not stop > x_tip:
            raise InputError(f"{where}.stop", stop, f"a position ahead of the tip x = {x_tip:g} m (0: no stop)")
        x_stop = stop
        line_nodes = line_nodes[mesh.points[line_nodes, 0] <= stop + d + 1e-6 * d]
    release_form = form_number(spec["form"], f"{where}.form", allowed=TIP_FORMS)
    if spec["advance"] and materials:
        from icrit.model.crack_mesh import check_line_nodes

        x_end = stop + d if stop != 0.0 else float(mesh.points[line_nodes, 0].max())
        step = spec["release_length"] or d
        check_line_nodes(mesh.points, line_nodes, x_tip, step, x_end,
                         f"{where}.release_length" if spec["release_length"] else f"{where}.line")
    faces = spec["faces"]
    face_edges = np.zeros((0, 2), dtype=np.int64)
    pressures = []
    if faces:
        face_edges = mesh.edges_of(_edge_group(mesh, faces, f"{where}.faces"))
        pressures = [load.history for load in loads if isinstance(load, Pressure) and load.group == faces]

    face_pressure = pressures[0] if len(pressures) == 1 else _summed(pressures)
    options = dict(y_line=y_line, release_form=release_form, advance=spec["advance"],
                   max_blocks=data["numerics"]["max_blocks"], initial_length=spec["length"],
                   speed_window=spec["speed_window"], x_stop=x_stop, prefill=data["initial"]["state"] == "static",
                   forms=("3", "1") if spec["both_forms"] else (release_form,), history=spec["history"],
                   release_length=spec["release_length"] or None)
    held: tuple = (Symmetry(line, 1),)
    if not spec["mirror"]:
        rule = CrackLineRule(line_nodes, face_edges, face_pressure, x_tip, spec["j_radius"], **options)
        return rule, held, mesh, material_of_cell, ()
    from icrit.model.contact import boundary_edges
    from icrit.setups.crack_faces import MIRROR_CELL_SIZE, BodyCrackLineRule, add_face_mirror, mirror_loads

    if abs(y_line) > 1e-9 * extent:
        raise InputError(f"{where}.mirror", True, "a crack line on y = 0 (the mirror is the plane y = 0)")
    # The mirror lies under the whole line y = 0 (faces, ligament, any stretch between): add_face_mirror
    # takes it as the group "line"; its cells are as large as MIRROR_CELL_SIZE cells of the ligament
    # it covers.
    edges = boundary_edges(mesh, np.arange(mesh.n_cells))
    whole_line = edges[np.all(np.abs(mesh.points[edges, 1] - y_line) <= 1e-9 * extent, axis=1)]
    lined = Mesh(mesh.points, mesh.cells, mesh.cell_type, edge_groups={**mesh.edge_groups, "line": whole_line},
                 cell_groups=mesh.cell_groups, node_groups=mesh.node_groups)
    x_end = float(mesh.points[line_nodes, 0].max())
    ligament = mesh.edges_of(line)
    covered = ligament[np.all(mesh.points[ligament, 0] <= x_end + 1e-9 * extent, axis=1)]
    h = float(np.median(np.hypot(*(mesh.points[covered[:, 1]] - mesh.points[covered[:, 0]]).T)))
    mirrored, contact = add_face_mirror(lined, MIRROR_CELL_SIZE * h, x_end)
    body = np.arange(mesh.n_cells)
    # The mirror's cells are held on every node: their material adds nothing; the body's first is taken.
    cell_materials = np.concatenate([material_of_cell, np.full(mirrored.n_cells - mesh.n_cells, material_of_cell[0])])
    rule = BodyCrackLineRule(line_nodes, face_edges, face_pressure, x_tip, spec["j_radius"], body_cells=body,
                             **options)
    return rule, held + mirror_loads(), mirrored, cell_materials, (contact,)


def _summed(histories):
    """The sum of time histories (zero for none), vectorised over t."""
    def total(t):
        return sum((h(t) for h in histories), 0.0 * np.asarray(t, dtype=float))

    return total


# ------------------------------------------------------------------ loads and supports
def history_of(spec: dict, scale: float = 1.0):
    """The :class:`~icrit.model.loads.TimeFunction` of a checked history table, times ``scale`` and its
    own ``scale`` key."""
    kind = spec["kind"]
    scale = scale * spec.get("scale", 1.0)
    if kind == "constant":
        return Constant(scale * spec["value"])
    if kind == "step":
        return Step(scale * spec["amplitude"], start=spec["start"])
    if kind == "ramp":
        return Ramp(scale * spec["rate"], start=spec["start"])
    if kind == "trapezoid":
        return Trapezoid(scale * spec["amplitude"], rise=spec["rise"], plateau=spec["plateau"], decay=spec["decay"],
                         start=spec["start"])
    if kind == "pulses":
        return Pulses(tuple(Trapezoid(scale * p.get("scale", 1.0) * p["amplitude"], rise=p["rise"],
                                      plateau=p["plateau"], decay=p["decay"], start=p["start"])
                            for p in spec["pulses"]))
    return Tabulated(tuple(spec["times"]), tuple(scale * v for v in spec["values"]))


def _loads(data: dict, mesh: Mesh):
    dim = mesh.points.shape[1]
    axes = "[dx, dy]" if dim == 2 else "[dx, dy, dz]"
    for name, spec in data["loads"].items():
        where = f"loads.{name}"
        kind = spec["kind"]
        if kind == "pressure":
            yield Pressure(_edge_group(mesh, spec["group"], f"{where}.group"), history_of(spec["history"]))
        elif kind == "traction":
            direction = spec["direction"]
            if len(direction) != dim or not any(direction):
                raise InputError(f"{where}.direction", direction, f"a non-zero vector {axes}")
            group = _edge_group(mesh, spec["group"], f"{where}.group")
            parts = [history_of(spec["history"], c) if c else None for c in direction]
            yield Traction(group, *parts)
        elif kind in ("velocity", "displacement"):
            cls = PrescribedVelocity if kind == "velocity" else PrescribedDisplacement
            yield cls(_any_group(mesh, spec["group"], f"{where}.group"),
                      _component(spec["component"], mesh, f"{where}.component"), history_of(spec["history"]))
        else:
            value = spec["value"]
            if len(value) != dim:
                raise InputError(f"{where}.value", value, "a velocity " + ("[vx, vy]" if dim == 2 else "[vx, vy, vz]")
                                 + " in m/s")
            group = _any_group(mesh, spec["group"], f"{where}.group")
            if not spec["gradient"]:
                yield InitialVelocity(tuple(float(v) for v in value), group=group)
                continue
            # The key's default [0, 0] is the origin of a solid too.
            about = spec["about"] if len(spec["about"]) != 2 or dim == 2 or any(spec["about"]) else [0.0, 0.0, 0.0]
            if len(spec["gradient"]) != dim * dim or len(about) != dim:
                raise InputError(f"{where}.gradient", spec["gradient"], f"{dim * dim} entries (dv_i/dx_j row by row) "
                                 f"with about = a point of {dim} coordinates")
            yield InitialVelocity(_linear_field(value, spec["gradient"], about), group=group)


def _linear_field(value, gradient, about):
    """v(x) = value + G (x - about) for the points x: a field of uniform strain rate G (row by row)."""
    dim = len(value)
    G = np.asarray(gradient, dtype=float).reshape(dim, dim)
    v0, x0 = np.asarray(value, dtype=float), np.asarray(about, dtype=float)

    def field(points):
        # Column by column (value + G_x dx + G_y dy ...), the order of the terms fixed.
        out = np.broadcast_to(v0, (len(points), dim)).copy()
        for j in range(dim):
            out += G[:, j] * (points[:, j, None] - x0[j])
        return out

    return field


def _supports(data: dict, mesh: Mesh):
    dim = mesh.points.shape[1]
    for name, spec in data["supports"].items():
        where = f"supports.{name}"
        group = _any_group(mesh, spec["group"], f"{where}.group")
        if spec["kind"] == "fixed":
            yield from (Symmetry(group, c) for c in range(dim))
        elif spec["kind"] == "roller":
            yield Symmetry(group, _component(spec["component"], mesh, f"{where}.component"))
        else:
            yield Symmetry(group, _normal_component(mesh, group, f"{where}.group"))


def _normal_component(mesh: Mesh, group: str, key: str) -> int:
    """The axis a plane group x = const (0), y = const (1) or, in a solid, z = const (2) is normal to:
    the component a symmetry plane holds."""
    points = mesh.points[mesh.nodes_of(group)]
    extent = max(float(np.ptp(mesh.points, axis=0).max()), 1e-300)
    spread = np.ptp(points, axis=0)
    straight = spread <= 1e-9 * extent
    if straight.sum() == 1:
        return int(np.flatnonzero(straight)[0])
    planes = "x = const or y = const" if len(spread) == 2 else "x, y or z = const"
    spans = " and ".join(f"{s:.3g} m in {a}" for s, a in zip(spread, "xyz", strict=False))
    raise InputError(key, group, f"a symmetry plane: a straight group on {planes} (this one spans {spans}; use "
                     "kind = \"roller\")")


def _contacts(data: dict, mesh: Mesh, tie):
    from icrit.model.contact import check_no_overlap, impact_contact

    for name, spec in data["contacts"].items():
        where = f"contacts.{name}"
        impactor = _cells_of(mesh, spec["impactor"], f"{where}.impactor")
        target = _cells_of(mesh, spec["target"], f"{where}.target")
        # Marks, not sorted sets: the target of a solid has millions of node references.
        on_impactor = np.zeros(mesh.n_nodes, dtype=bool)
        on_impactor[mesh.cells[impactor]] = True
        on_target = np.zeros(mesh.n_nodes, dtype=bool)
        on_target[mesh.cells[target]] = True
        shared = int(np.count_nonzero(on_impactor & on_target))
        if shared:
            raise InputError(where, f"{shared} nodes shared by {spec['impactor']} and {spec['target']}",
                             "bodies that share no node (mesh them as separate surfaces)")
        if mesh.points.shape[1] == 2:
            # (In a solid the contact's first substep finds nodes behind its faces and refuses them.)
            check_no_overlap(mesh, impactor, target)
        yield impact_contact(mesh, impactor, target, name=name, tie=tie)


# ------------------------------------------------------------------ probes
_PROBE_FIELDS = {"u": "displacement", "v": "velocity"}


def _probes(data: dict, mesh: Mesh) -> dict:
    probes = {}
    dim = mesh.points.shape[1]
    for name, spec in data["probes"].items():
        at = spec["at"]
        if len(at) != dim:
            raise InputError(f"probes.{name}.at", at, "a point " + ("[x, y]" if dim == 2 else "[x, y, z]") + " in m")
        distance = np.linalg.norm(mesh.points - np.asarray(at, dtype=float), axis=1)
        node = int(np.argmin(distance))
        field_name = _PROBE_FIELDS[spec["quantity"][0]]
        component = _component(spec["quantity"][2], mesh, f"probes.{name}.quantity")

        def probe(backend, node=node, field_name=field_name, component=component):
            return float(backend.nodal_field(field_name)[node, component])

        probes[name] = probe
    return probes
