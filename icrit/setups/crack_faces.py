"""The crack faces of a half model kept on their side of the symmetry line: a rigid mirror.

Contact of the crack faces (``[fracture.NAME] mirror`` of a crack line)
-----------------------------------------------------------------------
Behind the tip the faces are free; a crack that closes (between two pulses, or as
the faces spring back after a load) would carry them across y = 0, into their own
mirror image. With ``mirror = true`` (the default of the crack-growth cases) a rigid mirror
lies under the line (:func:`add_face_mirror`: one row of held cells sharing no node
with the body) and a frictionless, inelastic node-to-segment contact
(:class:`icrit.model.contact.Contact`) keeps every line node on or above it: a closed crack
then transmits compression like the intact half model. The energy the closing faces
lose is booked as ``dissipated``; the mirror adds nothing to the body's stability
limit, energies or momentum. The rule sees only the body's cells
(:class:`BodyCrackLineRule`); criterion (1) still reads the constraint forces of the
held ligament, which the contact never touches. Only backends with the ``"contact"``
feature take such a problem (numpy; FreeFEM refuses this mirror, whose nodes do not match the
line's); ``mirror = false`` runs the body alone.

The problem builder (:mod:`icrit.setups.problem`) adds the mirror of a crack line;
:func:`line_min_uy` is the probe that shows a face crossing the line.

Examples
--------
>>> from icrit.model.mesh import rectangle
>>> from icrit.model.crack_mesh import line_groups
>>> body = line_groups(rectangle(4e-3, 2e-3, 4, 2), 2e-3)
>>> mirrored, contact = add_face_mirror(body, 2e-3, 3e-3)
>>> contact.name == FACE_CONTACT
True
"""

from __future__ import annotations

import math

import numpy as np

from icrit.errors import InputError
from icrit.model.contact import Contact, boundary_edges
from icrit.model.loads import Constant, PrescribedDisplacement
from icrit.model.mesh import Mesh, rectangle
from icrit.model.problem import Problem
from icrit.rules.crack_line import CrackLineRule

__all__ = ["FACE_CONTACT", "MIRROR_CELL_SIZE", "add_face_mirror", "mirror_loads", "BodyCrackLineRule",
           "line_min_uy"]


#: Name of the contact that keeps the crack faces on their side of the symmetry line.
FACE_CONTACT = "crack faces (mirror)"

#: Size of the mirror's cells in cells h of the line. The kernel visits the mirror's cells every
#: substep (held nodes count as moving) and the contact search looks one master edge around each
#: slave node, so a few large cells cost least; the gap to a flat, held plane is the same for any
#: size of its edges.
MIRROR_CELL_SIZE = 8


def add_face_mirror(mesh: Mesh, size: float, x_end: float) -> tuple:
    """The half model with a rigid mirror under its crack line, and the contact of the faces with it.

    In a symmetric half model the faces of a closing crack meet their mirror images on
    the line y = 0: for the upper half that is a rigid, frictionless plane. It is built as
    one row of square cells of side ``size`` below the line, from one cell before the
    body's left end to one cell past ``x_end`` (so that the end nodes stay over the plane
    when they slide outwards). The mirror shares no node with the body; its nodes are the
    node group ``mirror``, to be held by a prescribed zero displacement of both components
    (:func:`mirror_loads`; a symmetry condition would make the contact treat its top as a
    symmetry plane, which is no surface). Held on every node, its cells add no force, mass,
    strain or kinetic energy to the body and do not enter the stability limit. Square cells
    keep the mirror's bottom and sides farther from the line than the contact's tunnelling
    tolerance (a fraction of the edge length), so a line node meets only the top.

    Parameters
    ----------
    mesh : Mesh
        The half model with the edge group ``line`` (:func:`line_groups`).
    size : float
        Side of the mirror's cells, in m (> 0).
    x_end : float
        The line nodes up to here are the contact's slaves (the reach of the crack; the
        ligament beyond stays held).

    Returns
    -------
    (Mesh, icrit.model.contact.Contact)
        The body's nodes and cells keep their indices, the mirror's follow; cell groups
        ``body`` and ``mirror`` (``all``: both), node group ``mirror``. The contact
        :data:`FACE_CONTACT` has the mirror's boundary as master and the line nodes of the
        body (faces and ligament) up to ``x_end`` as slaves.

    Examples
    --------
    >>> from icrit.model.crack_mesh import line_groups
    >>> body = line_groups(rectangle(4e-3, 2e-3, 4, 2), 2e-3)
    >>> mirrored, contact = add_face_mirror(body, 2e-3, 3e-3)
    >>> mirrored.n_cells - body.n_cells, contact.slave_nodes.tolist()
    (4, [0, 3, 6, 9])
    >>> mirrored.points[mirrored.nodes_of("mirror")].min(axis=0).tolist()
    [-0.002, -0.002]
    """
    if not (math.isfinite(size) and size > 0):
        raise InputError("mirror cell size", size, "a size > 0 m")
    line_nodes = np.unique(mesh.edges_of("line"))
    x_line = mesh.points[line_nodes, 0]
    x_start = float(x_line.min())
    if not x_start < x_end:
        raise InputError("mirror x_end", x_end, f"a position past the start of the line {x_start:g} m")
    slaves = line_nodes[x_line <= x_end + 1e-9 * size]
    n = math.ceil((x_end - x_start) / size - 1e-9) + 2
    strip = rectangle(n * size, size, n, 1, x0=x_start - size, y0=-size, cell_type=mesh.cell_type)
    n_nodes, n_cells = mesh.n_nodes, mesh.n_cells
    mirror_cells = n_cells + np.arange(strip.n_cells)
    mirrored = Mesh(np.vstack([mesh.points, strip.points]), np.vstack([mesh.cells, strip.cells + n_nodes]),
                    mesh.cell_type, edge_groups=mesh.edge_groups,
                    cell_groups={**mesh.cell_groups, "all": np.arange(n_cells + strip.n_cells),
                                 "body": np.arange(n_cells), "mirror": mirror_cells},
                    node_groups={**mesh.node_groups, "mirror": n_nodes + np.arange(strip.n_nodes)})
    contact = Contact(boundary_edges(mirrored, mirror_cells), slaves, name=FACE_CONTACT)
    contact.check_mesh(mirrored)
    return mirrored, contact


def mirror_loads() -> tuple:
    """The mirror of :func:`add_face_mirror` held in place: zero displacement of both components."""
    return tuple(PrescribedDisplacement("mirror", component, Constant(0.0)) for component in (0, 1))


class BodyCrackLineRule(CrackLineRule):
    """A :class:`~icrit.rules.crack_line.CrackLineRule` that sees only the cells of the cracked body.

    The rigid mirror of :func:`add_face_mirror` lies under the crack line: the rule's row
    of cells along the line and its J domain must not take it for part of the body (the J
    integral of a half model refuses cells on both sides of the line). The rule is
    attached to a view of the problem with the body's cells only; node indices, and so
    the backend's nodal fields and constraint forces, are those of the whole mesh.

    Parameters
    ----------
    *args, **kwargs
        As :class:`~icrit.rules.crack_line.CrackLineRule`.
    body_cells : array_like of int
        The cells of the body.
    """

    def __init__(self, *args, body_cells, **kwargs):
        super().__init__(*args, **kwargs)
        self.body_cells = np.asarray(body_cells, dtype=np.int64)

    def attach(self, backend, problem, dt):
        mesh = problem.mesh
        body = Mesh(mesh.points, mesh.cells[self.body_cells], mesh.cell_type, edge_groups=mesh.edge_groups)
        view = Problem(body, problem.materials, problem.analysis,
                       material_of_cell=problem.material_of_cell[self.body_cells], thickness=problem.thickness,
                       description=problem.description)
        super().attach(backend, view, dt)


def line_min_uy(line_nodes):
    """Probe: the lowest u_y of the line nodes, in m (below zero: a face across the symmetry line)."""
    def probe(backend):
        return float(backend.nodal_field("displacement")[line_nodes, 1].min())
    return probe
