"""The generator ``plate-and-impactor``: a plate and a cylinder standing on it, sharing no nodes.

Axisymmetric (x = r, y = z) it is a flat-nosed cylinder on a circular plate; in a plane
analysis a block on a strip. The plate fills 0 <= x <= ``radius``, -``thickness`` <= y <= 0:
within ``fracture_radius`` of the axis its cells are of the fracture size h = d /
``cells_per_d`` (R_f / round(R_f / h) across x, R_f = ``fracture_radius``; ``thickness`` /
round(``thickness`` / h) across y), beyond it they grow by ``growth`` per cell towards the rim
(up to ``radius`` / 8). The impactor fills
0 <= x <= ``impactor_radius``, 0 <= y <= ``impactor_length``: it touches the plate at y = 0
and never overlaps it; its nodes are its own (a contact, ``[contacts.NAME]``, keeps them apart).

Groups: cells ``target`` (the plate), ``impactor``, ``fracture`` (the plate's cells whose
centroid lies within ``fracture_radius`` of the axis: the cells of size h); edges
``target_left`` (the axis), ``target_right`` (the rim), ``target_bottom`` (the back face),
``target_top`` (the impact face) and ``impactor_left``, ``impactor_right``, ``impactor_bottom``
(the nose), ``impactor_top``.

The fracture cells are checked against h by their widths and heights (a warning beyond 10 %,
a refusal beyond a factor 2, naming ``mesh.fracture_radius`` for the widths and
``mesh.thickness`` for the heights).

Examples
--------
>>> from icrit.model.generators import get_generator
>>> params = {"thickness": 1.0, "radius": 8.0, "fracture_radius": 0.0, "impactor_radius": 1.0,
...           "impactor_length": 2.0, "growth": 1.2, "impactor_cell_size": 0.0, "cell": "quad"}
>>> mesh = get_generator("plate-and-impactor").build(params, 0.5)
>>> default_fracture_radius(params)
4.0
>>> len(mesh.cell_groups["fracture"]), len(mesh.cell_groups["impactor"])
(16, 32)
>>> sorted(mesh.edge_groups)[:4]
['impactor_bottom', 'impactor_left', 'impactor_right', 'impactor_top']
"""

from __future__ import annotations

import math

import numpy as np

from icrit.errors import InputError
from icrit.model.description import REQUIRED, Key
from icrit.model.generators import Generator, register_generator
from icrit.model.mesh import Mesh, rectangle, region_cell_sizes
from icrit.model.meshing import graded_coords

#: The generator's name (``[mesh] generator``).
NAME = "plate-and-impactor"

#: Fewest cells of the impactor across its radius and along its length.
MIN_IMPACTOR_CELLS = 4


#: The impactor's keys the solid generator (``plate-and-impactor-3d``) shares.
IMPACTOR_RADIUS_KEY = Key("float", REQUIRED, "impactor radius", unit="m", low=0.0, low_open=True, example=2.5e-3)
IMPACTOR_CELL_SIZE_KEY = Key("float", 0.0, "cell size asked of the impactor (at least 4 cells across its radius and "
                             "length); 0 = h (a study may derive a coarser one)", unit="m", low=0.0)


def default_fracture_radius(params: dict) -> float:
    """``mesh.fracture_radius``, or when 0: min(radius, 3 impactor_radius + thickness)."""
    if params["fracture_radius"] > 0:
        return float(params["fracture_radius"])
    return min(params["radius"], 3.0 * params["impactor_radius"] + params["thickness"])


def impactor_cell_target(params: dict, h: float) -> float:
    """The impactor's cell size asked: ``mesh.impactor_cell_size``, or when 0 the plate's h, at
    most a quarter of the impactor's radius and length."""
    size = params["impactor_cell_size"] or h
    return min(size, params["impactor_radius"] / MIN_IMPACTOR_CELLS, params["impactor_length"] / MIN_IMPACTOR_CELLS)


def impactor_divisions(params: dict, h: float) -> tuple[int, int]:
    """Cells of the impactor across its radius and along its length (at least 4 each)."""
    h_i = impactor_cell_target(params, h)
    return (max(MIN_IMPACTOR_CELLS, math.ceil(params["impactor_radius"] / h_i)),
            max(MIN_IMPACTOR_CELLS, math.ceil(params["impactor_length"] / h_i)))


def _join(a: Mesh, b: Mesh, names: tuple) -> Mesh:
    """Two meshes as one, sharing no node; edge groups prefixed by ``names``, cell groups the names."""
    offset = len(a.points)
    points = np.vstack([a.points, b.points])
    cells = np.vstack([a.cells, b.cells + offset])
    edge_groups = {f"{names[0]}_{k}": v for k, v in a.edge_groups.items()}
    edge_groups.update({f"{names[1]}_{k}": v + offset for k, v in b.edge_groups.items()})
    cell_groups = {names[0]: np.arange(a.n_cells), names[1]: a.n_cells + np.arange(b.n_cells)}
    return Mesh(points, cells, a.cell_type, edge_groups=edge_groups, cell_groups=cell_groups)


def _build(params: dict, h: float) -> Mesh:
    H, R_p = params["thickness"], params["radius"]
    R_i, L_i = params["impactor_radius"], params["impactor_length"]
    R_f = default_fracture_radius(params)
    if R_f > R_p:
        raise InputError("mesh.fracture_radius", R_f, f"<= mesh.radius = {R_p:g} m")
    if R_i >= R_p:
        raise InputError("mesh.impactor_radius", R_i, f"< mesh.radius = {R_p:g} m")
    n_z = max(1, round(H / h))
    z_lines = np.linspace(-H, 0.0, n_z + 1)
    r_lines = graded_coords(0.0, R_p, h, max(h, R_p / 8), 0.0, R_f, ratio=params["growth"])
    plate = rectangle(0, 0, 1, 1, x_coords=r_lines, y_coords=z_lines, cell_type=params["cell"])
    n_r, n_l = impactor_divisions(params, h)
    impactor = rectangle(R_i, L_i, n_r, n_l, cell_type=params["cell"])
    mesh = _join(plate, impactor, ("target", "impactor"))
    target = mesh.cell_groups["target"]
    fracture = target[mesh.centroids()[target, 0] < R_f]
    # The fracture cells' widths follow from fracture_radius, their heights from thickness: refused
    # beyond a factor 2 off h (the warnings beyond 10 % are the builder's and a study's to report).
    region_cell_sizes(mesh, fracture, h, ("mesh.fracture_radius", "mesh.thickness"))
    return Mesh(mesh.points, mesh.cells, mesh.cell_type, edge_groups=mesh.edge_groups,
                cell_groups={**mesh.cell_groups, "fracture": fracture})


register_generator(Generator(
    NAME,
    "a plate 0 <= x <= radius, -thickness <= y <= 0 (cells of the fracture size h = d / cells_per_d within "
    "fracture_radius of the axis, graded coarser by growth beyond) and an impactor 0 <= x <= impactor_radius, "
    "0 <= y <= impactor_length standing on it, sharing no nodes (axisymmetric: a cylinder on a circular plate); "
    "groups: target, impactor, fracture (the plate's cells within fracture_radius) (cells), target_left (axis), "
    "target_right (rim), target_bottom, target_top, impactor_left, impactor_right, impactor_bottom (nose), "
    "impactor_top (edges)",
    {
        "thickness": Key("float", REQUIRED, "plate thickness", unit="m", low=0.0, low_open=True, example=6.0e-3),
        "radius": Key("float", REQUIRED, "plate radius (x of the rim)", unit="m", low=0.0, low_open=True,
                      example=40.0e-3),
        "fracture_radius": Key("float", 0.0, "the plate's cells of size h (the fracture group) lie within this "
                               "radius; 0 = min(radius, 3 impactor_radius + thickness)", unit="m", low=0.0),
        "impactor_radius": IMPACTOR_RADIUS_KEY,
        "impactor_length": Key("float", REQUIRED, "impactor length (along y)", unit="m", low=0.0, low_open=True,
                               example=10.0e-3),
        "impactor_cell_size": IMPACTOR_CELL_SIZE_KEY,
        "growth": Key("float", 1.2, "size ratio of neighbouring cells in the graded outer plate", low=1.0,
                      low_open=True, high=2.0),
    },
    _build,
))
