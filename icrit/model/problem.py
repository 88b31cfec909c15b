"""The problem a backend is asked to solve: mesh, materials, idealisation, loads, ties.

A :class:`Problem` is everything a backend needs and nothing about the fracture
criterion: the orchestrator keeps that side.

Examples
--------
>>> from icrit.model.loads import Constant, Pressure
>>> from icrit.model.materials import get_material
>>> from icrit.model.volume_mesh import box
>>> solid = Problem(box(2.0, 1.0, 1.0, 2, 1, 1), (get_material("basalt"),), "solid",
...                 (Pressure("xmax", Constant(1.0e6)),))
>>> solid.dim, sorted(solid.features())
(3, ['solid'])
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from icrit.errors import InputError
from icrit.model.loads import check_loads
from icrit.model.materials import Material, check_analysis, dimension
from icrit.model.mesh import Mesh
from icrit.model.volume_mesh import VolumeMesh


@dataclass(frozen=True, eq=False)
class Problem:
    """A linear elastodynamics problem on a 2D mesh, or on a 3D one (``analysis="solid"``)."""

    #: The mesh: a 2D :class:`~icrit.model.mesh.Mesh`, or a
    #: :class:`~icrit.model.volume_mesh.VolumeMesh` for ``"solid"``.
    mesh: Mesh | VolumeMesh
    #: Materials; cell ``e`` has ``materials[material_of_cell[e]]``.
    materials: tuple
    #: ``"plane_strain"``, ``"plane_stress"``, ``"axisymmetric"`` (x = r >= 0, y = z) or
    #: ``"solid"`` (3D).
    analysis: str
    #: Loads and boundary conditions (objects of :mod:`icrit.model.loads`).
    loads: tuple = ()
    #: Material index per cell (int array, n_cells); ``None`` means all cells use material 0.
    material_of_cell: np.ndarray | None = None
    #: Out-of-plane thickness for plane stress/strain in m (forces and energies are per this
    #: thickness); axisymmetric results are per radian. 1.0 in 3D (results are of the whole body).
    thickness: float = 1.0
    #: Which coincident nodes move as one: ``tie[n]`` is the representative ("site") of node n.
    #: ``None`` means every node is its own site (an ordinary mesh).
    tie: np.ndarray | None = None
    #: Contact surfaces between bodies (:class:`icrit.model.contact.Contact`), e.g. an impactor
    #: and its target, or :class:`icrit.model.contact.FaceContact` in 3D; a backend that cannot
    #: enforce contact refuses a problem that has any.
    contacts: tuple = ()
    #: Artificial bulk viscosity (:class:`icrit.model.viscosity.BulkViscosity`) or ``None``
    #: (always ``None`` in 3D yet).
    viscosity: object | None = None
    #: Free-form description for reports.
    description: str = field(default="", compare=False)

    def __post_init__(self):
        check_analysis(self.analysis)
        self._check_dimension()
        if not self.materials or not all(isinstance(m, Material) for m in self.materials):
            raise InputError("problem.materials", self.materials, "a non-empty tuple of Material")
        object.__setattr__(self, "materials", tuple(self.materials))
        if self.material_of_cell is None:
            mat = np.zeros(self.mesh.n_cells, dtype=np.int64)
        else:
            mat = np.asarray(self.material_of_cell, dtype=np.int64)
            if mat.shape != (self.mesh.n_cells,) or mat.min() < 0 or mat.max() >= len(self.materials):
                raise InputError("problem.material_of_cell", mat.shape,
                                 f"one index in [0, {len(self.materials)}) per cell")
        object.__setattr__(self, "material_of_cell", mat)
        if self.tie is None:
            tie = np.arange(self.mesh.n_nodes, dtype=np.int64)
        else:
            tie = np.asarray(self.tie, dtype=np.int64)
            if tie.shape != (self.mesh.n_nodes,):
                raise InputError("problem.tie", tie.shape, "one site index per node")
        object.__setattr__(self, "tie", tie)
        object.__setattr__(self, "contacts", tuple(self.contacts))
        if not (self.thickness > 0 and math.isfinite(self.thickness)):
            raise InputError("problem.thickness", self.thickness, "a finite thickness > 0 m")
        if self.dim == 3:
            self._check_3d()
        if self.analysis == "axisymmetric" and self.mesh.points[:, 0].min() < -1e-12 * max(
                1.0, float(np.abs(self.mesh.points).max())):
            raise InputError("mesh.points", "negative radius", "r = x >= 0 in axisymmetric runs")
        check_loads(self.loads, self.mesh, self.dim)

    def _check_dimension(self) -> None:
        """The mesh must be of the analysis's dimension: a VolumeMesh for "solid", a 2D one otherwise."""
        is_volume = isinstance(self.mesh, VolumeMesh)
        if self.analysis == "solid" and not is_volume:
            raise InputError("problem.mesh", type(self.mesh).__name__,
                             "a VolumeMesh (3D) for analysis 'solid'")
        if self.analysis != "solid" and is_volume:
            raise InputError("problem.analysis", self.analysis,
                             "'solid' for a VolumeMesh (plane_strain, plane_stress and axisymmetric take a 2D Mesh)")

    def _check_3d(self) -> None:
        """What a 3D problem cannot have: a thickness (the body is whole), contacts other than
        :class:`~icrit.model.contact.FaceContact` and, for now, bulk viscosity."""
        if self.thickness != 1.0:
            raise InputError("problem.thickness", self.thickness,
                             "1.0 in 3D runs (no out-of-plane thickness: forces and energies are of the whole body)")
        from icrit.model.contact import FaceContact

        flat = [c for c in self.contacts if not isinstance(c, FaceContact)]
        if flat:
            raise InputError("problem.contacts", ", ".join(getattr(c, "name", type(c).__name__) for c in flat),
                             "node-to-face contacts: 3D (solid) runs do not have contact yet of another kind than "
                             "icrit.model.contact.FaceContact (see impact_contact)")
        for c in self.contacts:
            c.check_mesh(self.mesh)
        if self.viscosity is not None:
            raise InputError("problem.viscosity", type(self.viscosity).__name__,
                             "None: 3D (solid) runs do not have bulk viscosity yet")

    @property
    def dim(self) -> int:
        """Space dimension and displacement components per node: 2, or 3 for ``"solid"``."""
        return dimension(self.analysis)

    def features(self) -> dict[str, str]:
        """The optional parts of a backend (:attr:`icrit.run.backend.Backend.features`) this problem
        needs, each with what in the problem needs it (for the refusal of a backend that lacks it)."""
        from icrit.model.loads import InitialDisplacement

        needed = {}
        if self.contacts:
            needed["contact"] = "the contacts " + ", ".join(c.name for c in self.contacts)
        if self.viscosity is not None:
            needed["bulk_viscosity"] = "an artificial bulk viscosity"
        if any(isinstance(load, InitialDisplacement) for load in self.loads):
            needed["initial_displacement"] = "an initial displacement (a static preload)"
        if self.analysis == "axisymmetric":
            needed["axisymmetric"] = "an axisymmetric analysis"
        if self.analysis == "solid":
            needed["solid"] = "a 3D (solid) analysis"
        if len(self.materials) > 1:
            needed["several_materials"] = f"{len(self.materials)} materials"
        return needed

    def material_of(self, cell: int) -> Material:
        assert self.material_of_cell is not None  # __post_init__ always sets the array
        return self.materials[int(self.material_of_cell[cell])]
