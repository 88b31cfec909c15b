"""The generator ``half-space-and-impactor``: a truncated half-space and a block standing on it, one grid.

Axisymmetric (x = r, y = z) it is a cylinder of radius ``impactor_radius`` and height
``impactor_height`` on a half-space truncated at r = ``body_radius``, z = -``body_depth``; in a
plane analysis a block on a half-plane, x = 0 a symmetry line. The region that can fracture,
0 <= x <= ``fracture_radius``, -``fracture_depth`` <= y <= 0, and the impactor, 0 <= x <=
``impactor_radius``, 0 <= y <= ``impactor_height``, hold cells of ``cell_size`` (0: the fracture
cell size h = d / ``cells_per_d``): each of [0, R_i], [R_i, R_f], [-D_f, 0] and [0, H] is cut into
round(L / h) equal cells, so that R_i, R_f, D_f and H are grid lines. Outside the region the grid
grows by ``growth`` per cell up to ``coarse_size`` (:func:`icrit.model.meshing.graded_coords`).
The impactor shares the target's grid lines and its nodes on y = 0: the mesh is conforming; a
split-node region on the target (``[fracture.NAME]`` of kind ``split-node`` on ``fracture``) gives
the target's cells nodes of their own, and an ``interface`` entry between ``impactor`` and
``target`` lets the bodies part where the contact turns tensile.

Groups: cells ``all``, ``impactor`` (y > 0), ``target`` (y < 0), ``fracture`` (the target's cells
with x < R_f, y > -D_f); edges ``axis`` (x = 0), ``surface`` (the target's free top, y = 0 beyond
R_i), ``impactor_face`` (the impactor's free top and side), ``far`` (x = R_b and y = -Z_b).

Examples
--------
>>> from icrit.model.generators import get_generator
>>> params = {"cell_size": 0.25, "impactor_radius": 0.5, "impactor_height": 1.0, "fracture_radius": 1.0,
...           "fracture_depth": 1.0, "body_radius": 2.0, "body_depth": 2.0, "coarse_size": 0.5,
...           "growth": 1.1, "cell": "quad"}
>>> mesh = get_generator("half-space-and-impactor").build(params, 0.1)
>>> len(mesh.cell_groups["impactor"]), len(mesh.cell_groups["fracture"])
(8, 16)
>>> sorted(mesh.edge_groups)
['axis', 'far', 'impactor_face', 'surface']
"""

from __future__ import annotations

import numpy as np

from icrit.errors import InputError
from icrit.model.contact import boundary_edges
from icrit.model.description import REQUIRED, Key
from icrit.model.generators import Generator, register_generator
from icrit.model.mesh import Mesh, rectangle
from icrit.model.meshing import graded_coords

#: The generator's name (``[mesh] generator``).
NAME = "half-space-and-impactor"


def cell_size(params: dict, h: float) -> float:
    """The cell size of the region and the impactor: ``mesh.cell_size``, or ``h`` when it is 0."""
    return float(params["cell_size"] or h)


def check_sizes(params: dict, h: float) -> None:
    """Refuse a region that leaves part of the contact without split nodes or is thinner than two
    cells, and a body that does not hold the region by a cell (0: not derived by the case's study)."""
    r_i, r_f, d_f = params["impactor_radius"], params["fracture_radius"], params["fracture_depth"]
    if r_f < r_i + h * (1 - 1e-9):
        raise InputError("mesh.fracture_radius", r_f, f"a radius >= mesh.impactor_radius + one cell = "
                         f"{r_i + h:.6g} m (the whole contact must lie on split nodes)")
    if d_f < 2 * h * (1 - 1e-9):
        raise InputError("mesh.fracture_depth", d_f, f"a depth >= two cells = {2 * h:.6g} m")
    for key, inner in (("body_radius", r_f), ("body_depth", d_f)):
        size = params[key]
        if size == 0.0:
            raise InputError(f"mesh.{key}", size, "a size > 0 m (0 only when the case's study derives it)")
        if size < inner + h:
            raise InputError(f"mesh.{key}", size, f"a size > the region that can fracture ({inner:g} m) by a cell: "
                             "cells of the region outside the body would have no material")


def grid_lines(params: dict, h: float) -> tuple[np.ndarray, np.ndarray]:
    """Grid lines in x and y: uniform in [0, R_i], [R_i, R_f], [-D_f, 0] and [0, H] (each with
    round(L / h) cells, so that R_i, R_f, D_f and H are lines), graded outside."""
    r_i, r_f, d_f = params["impactor_radius"], params["fracture_radius"], params["fracture_depth"]
    coarse, growth = params["coarse_size"], params["growth"]

    def uniform(a, b):
        return np.linspace(a, b, max(1, round((b - a) / h)) + 1)

    r_fine = np.concatenate([uniform(0.0, r_i), uniform(r_i, r_f)[1:]])
    step_r = r_fine[-1] - r_fine[-2]
    r_far = graded_coords(r_f, params["body_radius"], step_r, max(coarse, step_r), r_f, r_f, ratio=growth)
    z_fine = uniform(-d_f, 0.0)
    step_z = z_fine[1] - z_fine[0]
    z_far = graded_coords(-params["body_depth"], -d_f, step_z, max(coarse, step_z), -d_f, -d_f, ratio=growth)
    z_impactor = uniform(0.0, params["impactor_height"])
    return np.concatenate([r_fine, r_far[1:]]), np.concatenate([z_far[:-1], z_fine, z_impactor[1:]])


def build(params: dict, h: float) -> Mesh:
    """The conforming mesh of the half-space and the impactor (see the module notes)."""
    h = cell_size(params, h)
    check_sizes(params, h)
    r_i, r_b, z_b = params["impactor_radius"], params["body_radius"], params["body_depth"]
    r_lines, z_lines = grid_lines(params, h)
    box = rectangle(0.0, 0.0, 1, 1, x_coords=r_lines, y_coords=z_lines, cell_type=params["cell"])
    centre = box.centroids()
    tol = 1e-9 * max(r_b, z_b)
    keep = (centre[:, 1] < 0.0) | (centre[:, 0] < r_i)
    used = np.zeros(box.n_nodes, dtype=bool)
    used[box.cells[keep].ravel()] = True
    new_index = np.cumsum(used) - 1
    points = box.points[used]
    cells = new_index[box.cells[keep]]
    centre = centre[keep]
    edges = boundary_edges(Mesh(points, cells, params["cell"]), np.arange(len(cells)))
    a, b = points[edges[:, 0]], points[edges[:, 1]]

    def on(axis, value):
        return (np.abs(a[:, axis] - value) <= tol) & (np.abs(b[:, axis] - value) <= tol)

    top_of_target = on(1, 0.0) & (np.minimum(a[:, 0], b[:, 0]) >= r_i - tol)
    axis = on(0, 0.0)
    far = on(0, r_b) | on(1, -z_b)
    impactor_face = ~axis & (np.minimum(a[:, 1], b[:, 1]) >= -tol) & ~top_of_target
    target = np.flatnonzero(centre[:, 1] < 0.0)
    fracture = target[(centre[target, 0] < params["fracture_radius"]) & (centre[target, 1] > -params["fracture_depth"])]
    return Mesh(points, cells, params["cell"],
                edge_groups={"axis": edges[axis], "surface": edges[top_of_target],
                             "impactor_face": edges[impactor_face], "far": edges[far]},
                cell_groups={"all": np.arange(len(cells)), "impactor": np.flatnonzero(centre[:, 1] > 0.0),
                             "target": target, "fracture": fracture})


register_generator(Generator(
    NAME,
    "a truncated half-space 0 <= x <= body_radius, -body_depth <= y <= 0 and a block (axisymmetric: a "
    "cylinder) 0 <= x <= impactor_radius, 0 <= y <= impactor_height standing on it, one conforming grid: cells of "
    "cell_size in the block and in the region x <= fracture_radius, y >= -fracture_depth, graded by growth up to "
    "coarse_size outside; groups: all, impactor, target, fracture (cells), axis, surface, impactor_face, far "
    "(edges)",
    {
        "cell_size": Key("float", 0.0, "cell size in the region that can fracture and in the impactor; 0 = the "
                         "fracture cell size d / cells_per_d", unit="m", low=0.0),
        "impactor_radius": Key("float", REQUIRED, "radius (half-width) of the impactor", unit="m", low=0.0,
                               low_open=True, example=0.5),
        "impactor_height": Key("float", REQUIRED, "height of the impactor", unit="m", low=0.0, low_open=True,
                               example=1.0),
        "fracture_radius": Key("float", REQUIRED, "radius of the region of cells of cell_size (>= impactor_radius "
                               "+ one cell)", unit="m", low=0.0, low_open=True, example=10.0),
        "fracture_depth": Key("float", REQUIRED, "depth of that region below the surface (>= two cells)", unit="m",
                              low=0.0, low_open=True, example=6.0),
        "body_radius": Key("float", REQUIRED, "radius of the truncated half-space (0: the case's study derives it)",
                           unit="m", low=0.0, example=20.0),
        "body_depth": Key("float", REQUIRED, "depth of the truncated half-space (0: the case's study derives it)",
                          unit="m", low=0.0, example=12.0),
        "coarse_size": Key("float", REQUIRED, "largest cell outside the region", unit="m", low=0.0, low_open=True,
                           example=0.4),
        "growth": Key("float", 1.1, "size ratio of neighbouring cells outside the region", low=1.0,
                      low_open=True),
    },
    build,
))
