"""Mesh generators a problem description can name instead of a mesh file (``[mesh] generator``).

Each generator declares its keys (:class:`icrit.model.description.Key`, checked like every other
key of the description) and builds a :class:`~icrit.model.mesh.Mesh` with named groups from them
and the cell size the fracture regions need (d / ``mesh.cells_per_d``). The registry works as the
backends' does: a generator registers itself by name; an unknown name is refused with the valid
ones.

Examples
--------
>>> mesh = GENERATORS["rectangle"].build({"nx": 4, "ny": 2, "x0": 0.0, "y0": 0.0, "cell": "quad",
...                                       "columns": {}}, 0.5)
>>> mesh.n_cells, sorted(mesh.edge_groups), sorted(mesh.cell_groups)
(8, ['bottom', 'left', 'right', 'top'], ['all'])
>>> plates = GENERATORS["rectangle"].build({"nx": 0, "ny": 1, "x0": 0.0, "y0": 0.0, "cell": "quad",
...                                        "columns": {"flyer": 1, "target": 3}}, 0.5)
>>> plates.cell_groups["flyer"].tolist(), plates.cell_groups["target"].tolist()
([0], [1, 2, 3])
"""

from __future__ import annotations

import importlib
import pkgutil
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from icrit.errors import InputError
from icrit.model.description import Key
from icrit.model.mesh import CellMesh, Mesh, rectangle
from icrit.registry import Registry


@dataclass(frozen=True)
class Generator:
    """A named mesh generator: its keys and how it builds a mesh."""

    #: The name a description gives in ``[mesh] generator``.
    name: str
    #: What it makes, and the groups it names.
    doc: str
    #: Its keys in ``[mesh]`` besides the common ones.
    keys: dict
    #: ``build(params, h) -> Mesh | VolumeMesh``: the checked keys and the cell size in m.
    build: Callable[[dict, float], CellMesh]


#: The registered generators by name.
GENERATORS: Registry[Generator] = Registry("mesh.generator")


def register_generator(generator: Generator) -> Generator:
    """Add ``generator`` to :data:`GENERATORS` (its name must be new)."""
    return GENERATORS.add(generator.name, generator)


def _load() -> None:
    """Import the modules of :mod:`icrit.model.mesh_generators`, which register their generators."""
    import icrit.model.mesh_generators as package

    for module in pkgutil.iter_modules(package.__path__):
        importlib.import_module(f"{package.__name__}.{module.name}")


def get_generator(name: str) -> Generator:
    """The generator called ``name``; an unknown name lists the valid ones (closest first)."""
    _load()
    return GENERATORS.named(name)


def all_generators() -> dict[str, Generator]:
    """Every registered generator by name, sorted (the rectangle and those of :mod:`icrit.model.mesh_generators`)."""
    _load()
    return dict(sorted(GENERATORS.items()))


#: Group names the rectangle gives itself (a column may not take them).
RECTANGLE_GROUPS = ("all", "left", "right", "bottom", "top")


def column_counts(params: dict, taken: tuple) -> dict:
    """``params`` with ``nx`` the sum of ``mesh.columns`` when columns are given (``nx`` 0 or that sum),
    and every count of cells >= 1; column names may not be ``taken`` (the generator's own groups)."""
    columns = params["columns"]
    if columns:
        clash = sorted(set(columns) & set(taken))
        if clash:
            raise InputError(f"mesh.columns.{clash[0]}", clash[0], "a column name other than " + ", ".join(taken))
        total = sum(columns.values())
        if params["nx"] not in (0, total):
            raise InputError("mesh.nx", params["nx"], f"0 (the sum of mesh.columns) or that sum, {total}")
        params = {**params, "nx": total}
    for key in ("nx", "ny", "nz"):
        if key in params and params[key] < 1:
            raise InputError(f"mesh.{key}", params[key], "a number of cells >= 1 (0 only when the case's study "
                             "derives it)")
    return params


def with_columns(mesh, columns: dict, x0: float, h: float):
    """``mesh`` with one cell group per block of ``columns`` (name: number of cell columns along x,
    from x0, each of width h)."""
    if not columns:
        return mesh
    # Column k of cells lies between the grid lines x0 + h * (cells before it) and x0 + h * (the same + count).
    column_of_cell = np.floor((mesh.centroids()[:, 0] - x0) / h).astype(np.int64)
    groups = dict(mesh.cell_groups)
    start = 0
    for name, count in columns.items():
        groups[name] = np.flatnonzero((column_of_cell >= start) & (column_of_cell < start + count))
        start += count
    return mesh.regrouped(groups, mesh.boundary_groups, mesh.node_groups)


def _rectangle(params: dict, h: float) -> Mesh:
    params = column_counts(params, RECTANGLE_GROUPS)
    mesh = rectangle(params["nx"] * h, params["ny"] * h, params["nx"], params["ny"], x0=params["x0"],
                     y0=params["y0"], cell_type=params["cell"])
    return with_columns(mesh, params["columns"], params["x0"], h)


#: The keys of a block of columns along x (the rectangle's and the box's).
COLUMNS_KEY = Key("counts", {}, "named blocks of columns from left to right, each a cell group (e.g. two "
                  "plates: {flyer = 6, target = 16}); nx = 0 or their sum", low=1, example={"flyer": 6, "target": 16})


register_generator(Generator(
    "rectangle",
    "a structured grid of nx x ny cells of the fracture cell size h = d / cells_per_d, lower-left corner "
    "at [x0, y0]; groups: left, right, bottom, top (edges), all (cells), and one cell group per column block "
    "of mesh.columns",
    {
        "nx": Key("int", 1, "cells along x (0: the case's study derives it)", low=0, example=40),
        "ny": Key("int", 1, "cells along y (0: the case's study derives it)", low=0, example=1),
        "x0": Key("float", 0.0, "x of the lower-left corner", unit="m"),
        "y0": Key("float", 0.0, "y of the lower-left corner", unit="m"),
        "columns": COLUMNS_KEY,
    },
    _rectangle,
))
