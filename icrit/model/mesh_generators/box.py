"""The ``box`` generator: a structured solid of hexahedra or tetrahedra of the fracture cell size.

The solid counterpart of the ``rectangle``: the same keys and groups, with z added, so that a
2D description runs as a solid by naming ``generator = "box"``, ``cell = "hex"`` (or ``"tet"``) and
``body.analysis = "solid"``. Face groups keep the rectangle's names for the faces x = const and
y = const (left, right, bottom, top) and add back (z lowest) and front (z highest).

Examples
--------
>>> from icrit.model.generators import get_generator
>>> mesh = get_generator("box").build({"nx": 4, "ny": 2, "nz": 3, "x0": 0.0, "y0": 0.0, "z0": 0.0,
...                                    "cell": "hex", "columns": {}}, 0.5)
>>> mesh.n_cells, sorted(mesh.face_groups), mesh.points.max(axis=0).tolist()
(24, ['back', 'bottom', 'front', 'left', 'right', 'top'], [2.0, 1.0, 1.5])
"""

from __future__ import annotations

from icrit.model.description import Key
from icrit.model.generators import COLUMNS_KEY, Generator, column_counts, register_generator, with_columns
from icrit.model.volume_mesh import VolumeMesh, box

#: The box's face groups by the name :func:`icrit.model.volume_mesh.box` gives them.
FACE_NAMES = {"xmin": "left", "xmax": "right", "ymin": "bottom", "ymax": "top", "zmin": "back", "zmax": "front"}

#: Group names the box gives itself (a column may not take them).
BOX_GROUPS = ("all",) + tuple(FACE_NAMES.values())


def _box(params: dict, h: float) -> VolumeMesh:
    params = column_counts(params, BOX_GROUPS)
    n = [params["nx"], params["ny"], params["nz"]]
    mesh = box(n[0] * h, n[1] * h, n[2] * h, *n, origin=(params["x0"], params["y0"], params["z0"]),
               cell_type=params["cell"])
    faces = {FACE_NAMES[name]: faces for name, faces in mesh.face_groups.items()}
    return with_columns(mesh.regrouped(mesh.cell_groups, faces, mesh.node_groups), params["columns"], params["x0"], h)


register_generator(Generator(
    "box",
    "a structured solid of nx x ny x nz cells of the fracture cell size h = d / cells_per_d (hexahedra, or "
    "each cut into six tetrahedra), lowest corner at [x0, y0, z0], for body.analysis = \"solid\"; groups: left, "
    "right (x lowest, highest), bottom, top (y), back, front (z) (faces), all (cells), and one cell group per "
    "column block of mesh.columns",
    {
        "nx": Key("int", 1, "cells along x (0: the case's study derives it)", low=0, example=40),
        "ny": Key("int", 1, "cells along y (0: the case's study derives it)", low=0, example=1),
        "nz": Key("int", 1, "cells along z (0: the case's study derives it)", low=0, example=1),
        "x0": Key("float", 0.0, "x of the lowest corner", unit="m"),
        "y0": Key("float", 0.0, "y of the lowest corner", unit="m"),
        "z0": Key("float", 0.0, "z of the lowest corner", unit="m"),
        "cell": Key("str", "hex", "hexahedra, or six tetrahedra per cube", choices=("hex", "tet")),
        "columns": COLUMNS_KEY,
    },
    _box,
))
