"""Mesh generators a problem description can name instead of a mesh file (``[mesh] generator``).

Each generator declares its keys (:class:`icrit.model.description.Key`, checked like every other
key of the description) and builds a :class:`~icrit.model.mesh.Mesh` with named groups from them
and the cell size the fracture regions need (d / ``mesh.cells_per_d``). The registry works as the
backends' does: a generator registers itself by name; an unknown name is refused with the valid
ones.

Examples
--------
>>> mesh = GENERATORS["rectangle"].build({"nx": 4, "ny": 2, "x0": 0.0, "y0": 0.0, "cell": "quad"}, 0.5)
>>> mesh.n_cells, sorted(mesh.edge_groups), sorted(mesh.cell_groups)
(8, ['bottom', 'left', 'right', 'top'], ['all'])
"""

from __future__ import annotations

import importlib
import pkgutil
from collections.abc import Callable
from dataclasses import dataclass

from icrit.errors import InputError
from icrit.model.description import Key
from icrit.model.mesh import Mesh, rectangle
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
    #: ``build(params, h) -> Mesh``: the checked keys and the cell size in m.
    build: Callable[[dict, float], Mesh]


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


def _rectangle(params: dict, h: float) -> Mesh:
    for key in ("nx", "ny"):
        if params[key] < 1:
            raise InputError(f"mesh.{key}", params[key], "a number of cells >= 1 (0 only when the case's study "
                             "derives it)")
    return rectangle(params["nx"] * h, params["ny"] * h, params["nx"], params["ny"], x0=params["x0"],
                     y0=params["y0"], cell_type=params["cell"])


register_generator(Generator(
    "rectangle",
    "a structured grid of nx x ny cells of the fracture cell size h = d / cells_per_d, lower-left corner "
    "at [x0, y0]; groups: left, right, bottom, top (edges), all (cells)",
    {
        "nx": Key("int", 1, "cells along x (0: the case's study derives it)", low=0, example=40),
        "ny": Key("int", 1, "cells along y (0: the case's study derives it)", low=0, example=1),
        "x0": Key("float", 0.0, "x of the lower-left corner", unit="m"),
        "y0": Key("float", 0.0, "y of the lower-left corner", unit="m"),
    },
    _rectangle,
))
