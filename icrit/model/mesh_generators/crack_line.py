"""The ``crack-line`` generator: a half model with an edge crack, fine along the crack line y = 0.

The symmetric half model [0, width] × [0, height] of a sheet with a straight crack from its left
edge to the tip at x = crack_length on the line y = 0 (:func:`icrit.model.crack_mesh.crack_line_mesh`):
a strip of square cells of h = d / ``cells_per_d`` along the line from a little behind the tip
over ``fine_length`` ahead of it, inside a mesh graded to ``coarse_size`` away from it. The line
nodes lie at x = crack_length + k h, so that a crack growing by d meets a node at every step.

Groups: ``left``, ``right``, ``top``, ``bottom`` (edges; ``bottom`` is the whole line y = 0),
``faces`` (the line behind the tip, x <= crack_length), ``ligament`` (the line ahead of it,
x >= crack_length), ``all`` (cells), and the corner nodes ``lower_left``, ``lower_right``,
``upper_left``, ``upper_right``.

Examples
--------
>>> from icrit.model.generators import get_generator
>>> generator = get_generator("crack-line")
>>> keys = {key: spec.default for key, spec in generator.keys.items()}
>>> keys.update(width=0.02, height=0.01, crack_length=0.008, fine_length=0.004, coarse_size=2e-3,
...             method="grid", cell="quad")
>>> mesh = generator.build(keys, 2e-4)
>>> sorted(mesh.edge_groups)
['bottom', 'faces', 'left', 'ligament', 'right', 'top']
>>> float(mesh.points[mesh.nodes_of("lower_right")][0, 0])
0.02
"""

from __future__ import annotations

import numpy as np

from icrit.model.description import Key
from icrit.model.generators import Generator, register_generator
from icrit.model.mesh import Mesh


def _build(params: dict, h: float) -> Mesh:
    from icrit.model.crack_mesh import crack_line_mesh, line_groups

    width, a = params["width"], params["crack_length"]
    mesh = crack_line_mesh(width, params["height"], a, h, min(a + params["fine_length"], width),
                           coarse_size=params["coarse_size"], growth=params["growth"],
                           strip_cells=params["strip_cells"], behind_cells=params["behind_cells"],
                           breaks=tuple(params["nodes_at"]), generator=params["method"], cell_type=params["cell"])
    lined = line_groups(mesh, a)
    groups = {**mesh.edge_groups, "faces": lined.edge_groups["face"], "ligament": lined.edge_groups["ligament"]}
    corners = {}
    for name, (x, y) in (("lower_left", (0.0, 0.0)), ("lower_right", (width, 0.0)),
                         ("upper_left", (0.0, params["height"])), ("upper_right", (width, params["height"]))):
        corners[name] = np.array([int(np.argmin(np.hypot(mesh.points[:, 0] - x, mesh.points[:, 1] - y)))])
    return Mesh(mesh.points, mesh.cells, mesh.cell_type, edge_groups=groups, cell_groups=mesh.cell_groups,
                node_groups={**mesh.node_groups, **corners})


register_generator(Generator(
    "crack-line",
    "the half model [0, width] x [0, height] of a sheet with an edge crack on y = 0 from x = 0 to the tip "
    "at crack_length: square cells of h = d / cells_per_d in a strip along the line (behind_cells behind the "
    "tip, fine_length ahead, strip_cells high; line nodes at crack_length + k h), graded to coarse_size away "
    "from it; groups: left, right, top, bottom (edges; bottom is the line y = 0), faces (the line behind the "
    "tip), ligament (the line ahead of it), all (cells), lower_left, lower_right, upper_left, upper_right "
    "(corner nodes)",
    {
        "width": Key("float", 0.1, "width of the half model (x)", unit="m", low=0.0, low_open=True),
        "height": Key("float", 0.05, "height of the half model (y; half the sheet's height)", unit="m", low=0.0,
                      low_open=True),
        "crack_length": Key("float", 0.03, "x of the crack tip, the crack running from x = 0 (< width)",
                            unit="m", low=0.0, low_open=True),
        "fine_length": Key("float", 0.01, "length of the line ahead of the tip meshed at h (the reach of the "
                           "crack; rounded down to an even number of cells)", unit="m", low=0.0, low_open=True),
        "strip_cells": Key("int", 8, "height of the strip of square cells along the line, in cells", low=1),
        "behind_cells": Key("int", 16, "length of the strip behind the tip, in cells", low=0),
        "coarse_size": Key("float", 0.005, "largest cell size, away from the strip", unit="m", low=0.0,
                           low_open=True),
        "growth": Key("float", 1.2, "size ratio of neighbouring cells away from the strip", low=1.0,
                      low_open=True),
        "method": Key("str", "gmsh", "gmsh: the strip in a graded unstructured quad mesh; grid: a tensor-product "
                      "grid with the same fine band", choices=("gmsh", "grid")),
        "nodes_at": Key("list[float]", [], "further x positions on the line that must be nodes (the ends of a "
                        "loaded stretch of the faces)", unit="m", example=[0.002, 0.008]),
    },
    _build,
))
