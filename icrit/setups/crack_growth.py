"""Crack growth along a line by node release: the Ravi-Chandar–Knauss and PMMA crack-speed cases.

Both are symmetric half models (y >= 0) of a sheet with a straight crack from
its left edge (x = 0) to the tip at x = a on the line y = 0. The crack faces
(y = 0, x < a) are free or loaded; ahead of the tip the line is a symmetry line
(u_y = 0) on which a :class:`~icrit.rules.crack_line.CrackLineRule` lets the crack grow:
each time the chosen criterion — (1), the stress averaged over d ahead of the
tip and over τ, or (3), K_I averaged over τ — holds at the tip, the tip moves by
exactly d (the constraint of the line nodes in [x_tip, x_tip + d) is released).
Only the candidate line is evaluated.

Meshes (``[mesh] generator``)
-----------------------------
``"gmsh"``
    :func:`crack_line_mesh`: a structured strip of square cells of size
    h = d / ``cells_per_d`` along the line over the reach of the crack (and a little
    behind the tip), meshed transfinite with gmsh, inside an unstructured quad mesh
    graded from h at the strip to ``coarse_size`` far away (dh/ds = growth − 1).
``"grid"``
    A tensor-product grid (:func:`icrit.model.meshing.graded_coords`) with the same fine band.
A mesh file
    ``[mesh] file`` = any mesh meshio reads (:func:`icrit.model.meshing.read_mesh`): its
    bottom boundary must lie on y = 0 and carry line nodes at the tip and at every
    multiple of d ahead of it; the groups are found by geometry.

Contact of the crack faces (``[mesh] face_contact``)
----------------------------------------------------
Behind the tip the faces are free; a crack that closes (between two pulses, or as
the faces spring back after a load) would carry them across y = 0, into their own
mirror image. With ``face_contact = true`` (the default of both cases) a rigid mirror
lies under the line (:func:`add_face_mirror`: one row of held cells sharing no node
with the body) and a frictionless, inelastic node-to-segment contact
(:class:`icrit.model.contact.Contact`) keeps every line node on or above it: a closed crack
then transmits compression like the intact half model. The energy the closing faces
lose is booked as ``dissipated``; the mirror adds nothing to the body's stability
limit, energies or momentum. The rule sees only the body's cells
(:class:`BodyCrackLineRule`); criterion (1) still reads the constraint forces of the
held ligament, which the contact never touches. Only backends with the ``"contact"``
feature (numpy) take such a problem; ``face_contact = false`` runs the body alone.

Models
------
``ravi-chandar-knauss``
    Homalite-100 sheet, faces of the initial crack under a uniform pressure of two
    consecutive trapezoidal pulses (or a table), as in the electromagnetic loading of
    Ravi-Chandar and Knauss; records crack length, speed and K_I(t) and splits the
    tip-advance ledger into initiation, runs, arrests and reinitiations
    (:func:`icrit.rules.crack_line.crack_history`).
``pmma-crack-speed``
    PMMA plate with an edge crack pulled open by a dead load on a short stretch of the
    faces near the mouth (pin or wedge, as in a compact-tension specimen), which makes
    K_I grow as the crack extends. The dynamics start at rest from the static solution
    (:func:`icrit.discrete.fem.static_solution` as an :class:`~icrit.model.loads.InitialDisplacement`)
    at ``preload_fraction`` of the load at which the criterion first holds statically,
    with the windows full (the history of a slow load); the load then keeps rising slowly
    up to initiation. No spurious wave is excited. Records crack speed vs extension and
    K_I vs speed.

:func:`moving_crack_setup` builds Freund's problem with a tip made to run at a
prescribed speed (the check of the K_I extraction of a moving crack).
"""

from __future__ import annotations

import contextlib
import math
import os
import tempfile
from pathlib import Path

import numpy as np

from icrit.budget import check_cells
from icrit.model.case import get
from icrit.model.contact import Contact
from icrit.model.contact import boundary_edges as cell_boundary_edges
from icrit.rules.crack_line import CrackLineRule, growth_figures, universal_function_k
from icrit.errors import InputError, SolverError
from icrit.model.loads import (Constant, InitialDisplacement, PrescribedDisplacement, Pressure, Pulses, Ramp, Symmetry, Tabulated, Trapezoid)
from icrit.model.mesh import MESH_KEYS, Mesh, rectangle
from icrit.run.orchestrator import Setup
from icrit.model.problem import Problem
from icrit.setups import register_model
from icrit.setups.common import material_from, user_dt


# ------------------------------------------------------------------ meshes
def crack_line_mesh(width: float, height: float, crack_length: float, h: float, fine_to: float, *,
                    coarse_size: float, growth: float = 1.2, strip_cells: int = 8, behind_cells: int = 16,
                    breaks=(), generator: str = "gmsh", cell_type: str = "quad") -> Mesh:
    """Mesh of the half model [0, width] × [0, height], fine along the crack line y = 0.

    The strip [crack_length − behind_cells·h, fine_to] × [0, strip_cells·h] holds square
    cells of size h (triangles: each square halved); the tip x = crack_length is a node
    and the line nodes lie at exactly x = crack_length + k·h. Outside the strip the size
    grows away from it with dh/ds = growth − 1 up to ``coarse_size``.

    Parameters
    ----------
    width, height : float
        The half model (m).
    crack_length : float
        x of the tip (0 < crack_length < width).
    h : float
        Cell size along the line.
    fine_to : float
        End of the strip (crack_length < fine_to <= width); rounded to a whole number of
        cells.
    coarse_size : float
        Largest cell size (>= h).
    growth : float
        Growth factor of neighbouring cells away from the strip (> 1).
    strip_cells, behind_cells : int
        Height of the strip and its length behind the tip, in cells.
    breaks : sequence of float
        Further x positions on the bottom edge that must be nodes (ends of loaded segments).
    generator : {"gmsh", "grid"}
        gmsh (structured strip in a graded unstructured mesh) or a tensor-product grid.
    cell_type : {"quad", "tri"}

    Returns
    -------
    Mesh
        Edge groups ``bottom``, ``right``, ``top``, ``left``; cell group ``all``.

    Examples
    --------
    >>> m = crack_line_mesh(0.02, 0.01, 0.008, 2e-4, 0.012, coarse_size=2e-3, generator="grid")
    >>> line = np.sort(m.points[np.abs(m.points[:, 1]) < 1e-12, 0])
    >>> bool(np.any(np.isclose(line, 0.008, rtol=0, atol=1e-12)))
    True
    """
    if not (0 < crack_length < width):
        raise InputError("body.crack_length", crack_length, f"0 < crack length < body width {width} m")
    if not (0 < h <= coarse_size):
        raise InputError("mesh.coarse_size", coarse_size, f"a size >= the cell size along the line {h:.4g} m")
    if not growth > 1:
        raise InputError("mesh.growth", growth, "a growth factor > 1")
    if cell_type not in ("quad", "tri"):
        raise InputError("mesh.cell", cell_type, "'quad' or 'tri'")
    # Even cell counts in the strip: the subdivision fallback of the gmsh mesh halves them.
    n_ahead = 2 * int(math.floor((min(fine_to, width) - crack_length) / (2 * h) + 1e-9))
    n_behind = 2 * int(min(behind_cells // 2, math.floor(crack_length / (2 * h) + 1e-9)))
    n_up = max(2, 2 * int(min(strip_cells // 2, math.floor(height / (2 * h) + 1e-9))))
    if n_ahead < 2 or n_up * h > height:
        raise InputError("mesh.fine_length", fine_to - crack_length, f"a fine region of at least two cells {h:.4g} m "
                         f"in a body at least two cells high")
    s0, s1 = crack_length - n_behind * h, crack_length + n_ahead * h
    # The strip alone, before any generator allocates it: refused if it cannot fit.
    check_cells(float(n_ahead + n_behind) * n_up + width * height / coarse_size**2, MESH_KEYS)
    if generator == "grid":
        from icrit.model.meshing import graded_coords

        xs = graded_coords(0.0, width, h, coarse_size, s0, s1, ratio=growth)
        ys = graded_coords(0.0, height, h, coarse_size, 0.0, n_up * h, ratio=growth)
        return rectangle(width, height, len(xs) - 1, len(ys) - 1, cell_type=cell_type, x_coords=xs, y_coords=ys)
    if generator != "gmsh":
        raise InputError("mesh.generator", generator, "'gmsh' or 'grid' (or give mesh.file)")
    try:
        return _gmsh_strip_mesh(width, height, s0, crack_length, s1, h, n_behind, n_ahead, n_up, coarse_size,
                                growth, breaks, cell_type)
    except (InputError, SolverError):
        raise
    except Exception as exc:   # gmsh raises bare Exception with its last error message
        raise SolverError(f"gmsh could not mesh the crack-line model: {exc}") from exc


#: gmsh strategies for the quad mesh around the strip, tried in turn: (algorithm, recombination,
#: subdivide). Frontal-Delaunay with blossom gives the best-shaped quads (the largest stable step);
#: the full-quad blossom variant fills in when that leaves a triangle; meshing at 2h and splitting
#: every cell into four quads always gives quads (the strip spacing stays h).
_QUAD_STRATEGIES = ((6, 1, False), (8, 3, False), (8, 1, True))


def _gmsh_strip_mesh(width, height, s0, a, s1, h, n_behind, n_ahead, n_up, coarse, growth, breaks, cell_type):
    import gmsh

    from icrit.model.meshing import read_mesh

    own = not gmsh.isInitialized()
    if own:
        # interruptible=False: gmsh must not install signal handlers (fails off the main thread).
        gmsh.initialize([], readConfigFiles=False, interruptible=False)
    previous = None if own else gmsh.model.getCurrent()
    folder = tempfile.mkdtemp(prefix="icrit_mesh_")
    path = os.path.join(folder, "crack_line.msh")
    saved = {}

    def option(key, value):
        if not own and key not in saved:
            saved[key] = gmsh.option.getNumber(key)
        gmsh.option.setNumber(key, value)

    strategies = _QUAD_STRATEGIES if cell_type == "quad" else ((6, 0, False),)
    errors = []
    try:
        option("General.Terminal", 0)
        for number, (algorithm, recombination, subdivide) in enumerate(strategies):
            name = f"icrit_crack_line_{os.getpid()}_{number}"
            gmsh.model.add(name)
            try:
                _gmsh_strip_geometry(gmsh, width, height, s0, a, s1, h, n_behind, n_ahead, n_up, coarse, growth,
                                     breaks, cell_type, 2 if subdivide else 1, option)
                option("Mesh.Algorithm", algorithm)
                option("Mesh.RecombineAll", 1 if cell_type == "quad" else 0)
                option("Mesh.SubdivisionAlgorithm", 1 if subdivide else 0)
                if cell_type == "quad":
                    option("Mesh.RecombinationAlgorithm", recombination)
                with _quiet_output():
                    gmsh.model.mesh.generate(2)
                types = set(gmsh.model.mesh.getElementTypes(2))
                if types == ({3} if cell_type == "quad" else {2}):
                    option("Mesh.MshFileVersion", 4.1)
                    gmsh.write(path)
                    break
                errors.append(f"strategy {number}: left element types {sorted(types)}")
            except Exception as exc:   # gmsh raises bare Exception with its last error message
                errors.append(f"strategy {number}: {exc}")
            finally:
                gmsh.model.remove()
        else:
            raise SolverError("gmsh could not mesh the crack-line model with quads (" + "; ".join(errors)
                              + "); try another mesh.coarse_size or mesh.growth, or mesh.cell = 'tri'")
    finally:
        if own:
            gmsh.finalize()
        else:
            if previous:
                gmsh.model.setCurrent(previous)
            for key, value in saved.items():
                gmsh.option.setNumber(key, value)
    try:
        return read_mesh(path)
    finally:
        Path(path).unlink(missing_ok=True)
        os.rmdir(folder)


@contextlib.contextmanager
def _quiet_output():
    """Silence the C-level stdout/stderr of a call (gmsh's recombination prints warnings there)."""
    import sys

    streams = []
    try:
        for stream in (sys.stdout, sys.stderr):
            try:
                fd = stream.fileno()
            except (AttributeError, OSError, ValueError):
                continue
            stream.flush()
            streams.append((fd, os.dup(fd)))
        devnull = os.open(os.devnull, os.O_WRONLY)
        try:
            for fd, _ in streams:
                os.dup2(devnull, fd)
            yield
        finally:
            for fd, saved in streams:
                os.dup2(saved, fd)
            os.close(devnull)
    finally:
        for _, saved in streams:
            os.close(saved)


def _gmsh_strip_geometry(gmsh, width, height, s0, a, s1, h, n_behind, n_ahead, n_up, coarse, growth, breaks,
                         cell_type, coarsen, option):
    """The geometry, sizes and groups of :func:`crack_line_mesh` in the current gmsh model.

    ``coarsen = 2`` meshes at 2h for a subdivision into quads of size h afterwards (the cell
    counts of the strip are then even).
    """
    tol = 1e-9 * width
    geo = gmsh.model.geo
    xb = sorted({0.0, width, s0, a, s1} | {float(b) for b in breaks if tol < b < width - tol})
    merged = [xb[0]]
    for x in xb[1:]:
        if x - merged[-1] > tol:
            merged.append(x)
    xb = merged
    pb = [geo.addPoint(x, 0.0, 0.0) for x in xb]
    lb = [geo.addLine(pb[i], pb[i + 1]) for i in range(len(pb) - 1)]
    i0 = min(range(len(xb)), key=lambda i: abs(xb[i] - s0))
    i1 = min(range(len(xb)), key=lambda i: abs(xb[i] - s1))
    ps0, ps1 = geo.addPoint(s0, n_up * h, 0.0), geo.addPoint(s1, n_up * h, 0.0)
    ptr, ptl = geo.addPoint(width, height, 0.0), geo.addPoint(0.0, height, 0.0)
    strip_right, strip_top, strip_left = geo.addLine(pb[i1], ps1), geo.addLine(ps1, ps0), geo.addLine(ps0, pb[i0])
    right, top, left = geo.addLine(pb[-1], ptr), geo.addLine(ptr, ptl), geo.addLine(ptl, pb[0])
    strip = geo.addPlaneSurface([geo.addCurveLoop(lb[i0:i1] + [strip_right, strip_top, strip_left])])
    outer = geo.addPlaneSurface([geo.addCurveLoop(lb[:i0] + [-strip_left, -strip_top, -strip_right]
                                                  + lb[i1:] + [right, top, left])])
    for i in range(i0, i1):
        geo.mesh.setTransfiniteCurve(lb[i], int(round((xb[i + 1] - xb[i]) / h)) // coarsen + 1)
    geo.mesh.setTransfiniteCurve(strip_top, (n_behind + n_ahead) // coarsen + 1)
    geo.mesh.setTransfiniteCurve(strip_right, n_up // coarsen + 1)
    geo.mesh.setTransfiniteCurve(strip_left, n_up // coarsen + 1)
    geo.mesh.setTransfiniteSurface(strip, cornerTags=[pb[i0], pb[i1], ps1, ps0])
    if cell_type == "quad":
        geo.mesh.setRecombine(2, strip)
    geo.synchronize()
    field = gmsh.model.mesh.field
    distance = field.add("Distance")
    field.setNumbers(distance, "CurvesList", [strip_right, strip_top, strip_left] + lb[i0:i1])
    field.setNumber(distance, "Sampling", int(min(1e5, max(20, 4 * (s1 - s0) / h))))
    threshold = field.add("Threshold")
    for key, value in dict(InField=distance, SizeMin=coarsen * h, SizeMax=coarsen * coarse, DistMin=0.0,
                           DistMax=(coarse - h) / (growth - 1.0)).items():
        field.setNumber(threshold, key, value)
    field.setAsBackgroundMesh(threshold)
    # Only the background field decides sizes.
    for key in ("Mesh.MeshSizeExtendFromBoundary", "Mesh.MeshSizeFromPoints", "Mesh.MeshSizeFromCurvature"):
        option(key, 0)
    gmsh.model.addPhysicalGroup(2, [strip, outer], name="all")
    for group, curves in (("bottom", lb), ("right", [right]), ("top", [top]), ("left", [left])):
        gmsh.model.addPhysicalGroup(1, curves, name=group)


def boundary_edges(mesh: Mesh) -> np.ndarray:
    """Edges (k, 2) used by exactly one cell, ordered like their cell (body on the left)."""
    a = mesh.cells.ravel()
    b = np.roll(mesh.cells, -1, axis=1).ravel()
    key = np.sort(np.column_stack([a, b]), axis=1)
    _, inverse, counts = np.unique(key, axis=0, return_inverse=True, return_counts=True)
    once = counts[inverse.ravel()] == 1
    return np.column_stack([a[once], b[once]])


def line_groups(mesh: Mesh, crack_length: float, segments: dict | None = None) -> Mesh:
    """Add the edge groups of the crack line: ``line`` (boundary edges on y = 0), ``face``
    (x <= crack_length), ``ligament`` (x >= crack_length) and ``segments`` (name → (x0, x1)).

    Raises
    ------
    InputError
        If the boundary edges on y = 0 do not cover the bottom of the body without gaps
        (the crack line must lie on element edges).
    """
    pts = mesh.points
    size = float(np.ptp(pts, axis=0).max())
    tol = 1e-9 * size
    edges = boundary_edges(mesh)
    on_line = np.all(np.abs(pts[edges, 1]) <= tol, axis=1)
    line = edges[on_line]
    if len(line) == 0:
        raise InputError("mesh", "no boundary edges on y = 0",
                         "a half model whose bottom boundary lies on the crack line y = 0 (element edges)")
    x0, x1 = pts[line, 0].min(axis=1), pts[line, 0].max(axis=1)
    order = np.argsort(x0)
    gaps = x0[order][1:] - x1[order][:-1]
    line_min, line_max = float(x0.min()), float(x1.max())
    body_min, body_max = float(pts[:, 0].min()), float(pts[:, 0].max())
    if np.any(np.abs(gaps) > tol) or line_min > body_min + tol or line_max < body_max - tol:
        raise InputError("mesh", "the crack line y = 0 does not lie on element edges over the whole body",
                         "a bottom boundary of cell edges along y = 0 from one end of the body to the other")
    mid = 0.5 * (x0 + x1)
    groups = dict(mesh.edge_groups)
    groups["line"] = line
    groups["face"] = line[mid < crack_length]
    groups["ligament"] = line[mid > crack_length]
    for name, (lo, hi) in (segments or {}).items():
        chosen = line[(mid > lo) & (mid < hi)]
        if len(chosen) == 0:
            raise InputError(f"load segment {name}", (lo, hi), "a segment of the crack faces at least one edge long")
        groups[name] = chosen
    return Mesh(mesh.points, mesh.cells, mesh.cell_type, edge_groups=groups, cell_groups=mesh.cell_groups,
                node_groups=mesh.node_groups)


def check_candidate_line(mesh: Mesh, crack_length: float, d: float, x_end: float) -> np.ndarray:
    """Line nodes from the tip to ``x_end``, checked to include the tip and every x = tip + k·d.

    Returns the line node indices (y = 0, crack_length <= x <= x_end).
    """
    pts = mesh.points
    line_nodes = np.unique(mesh.edge_groups["line"])
    xs = pts[line_nodes, 0]
    # Only the stretch the crack can reach is evaluated: the tip to x_end.
    candidates = line_nodes[(xs >= crack_length - 1e-6 * d) & (xs <= x_end + 1e-6 * d)]
    cx = np.sort(pts[candidates, 0])
    wanted = crack_length + d * np.arange(int(math.floor((x_end - crack_length) / d + 1e-9)) + 1)
    if len(cx) == 0:
        raise InputError("mesh", "no line node at or ahead of the tip", "line nodes at the tip and ahead of it")
    nearest = np.abs(cx[np.clip(np.searchsorted(cx, wanted), 0, len(cx) - 1)] - wanted)
    below = np.abs(cx[np.clip(np.searchsorted(cx, wanted) - 1, 0, len(cx) - 1)] - wanted)
    miss = np.minimum(nearest, below) > 1e-3 * d
    if np.any(miss):
        x_bad = float(wanted[np.flatnonzero(miss)[0]])
        raise InputError("mesh", f"no line node at x = {x_bad:.6g} m",
                         f"line nodes at the tip {crack_length:g} m and at every multiple of d = {d:.4g} m ahead "
                         f"of it up to {x_end:.6g} m (the crack grows by d along element edges)")
    return candidates


# ------------------------------------------------------------------ contact of the crack faces
#: Name of the contact that keeps the crack faces on their side of the symmetry line.
FACE_CONTACT = "crack faces (mesh.face_contact)"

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
    contact = Contact(cell_boundary_edges(mirrored, mirror_cells), slaves, name=FACE_CONTACT)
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


def _face_contact(data, mesh, h, x_end):
    """With ``mesh.face_contact``, the faces' mirror up to ``x_end`` (:func:`add_face_mirror`):
    (mesh, loads to add, contacts, rule class, its extra arguments); else the body alone."""
    if not get(data, "mesh.face_contact", bool):
        return mesh, (), (), CrackLineRule, {}
    mirrored, contact = add_face_mirror(mesh, MIRROR_CELL_SIZE * h, x_end)
    return mirrored, mirror_loads(), (contact,), BodyCrackLineRule, {"body_cells": mirrored.cell_groups["body"]}


def _line_min_uy(line_nodes):
    """Probe: the lowest u_y of the line nodes, in m (below zero: a face across the symmetry line)."""
    def probe(backend):
        return float(backend.nodal_field("displacement")[line_nodes, 1].min())
    return probe


def _case_mesh(data, material, crack_length, width, height, fine_to, breaks=()):
    """The mesh a case asks for: generated (gmsh or grid) or read from ``mesh.file``."""
    per_d = get(data, "mesh.cells_per_d", int, low=1)
    h = material.d / per_d
    path = get(data, "mesh.file", str)
    if path:
        from icrit.model.meshing import read_mesh

        mesh = read_mesh(path, field="mesh.file")
        pts = mesh.points
        if pts[:, 1].min() < -1e-9 * float(np.ptp(pts, axis=0).max()):
            raise InputError("mesh.file", path, "a half model in y >= 0 with the crack line on y = 0")
        if not (pts[:, 0].min() - 1e-12 < crack_length < pts[:, 0].max()):
            raise InputError("body.crack_length", crack_length,
                             f"a tip inside the mesh ({pts[:, 0].min():g} .. {pts[:, 0].max():g} m)")
        return mesh, h
    mesh = crack_line_mesh(width, height, crack_length, h, fine_to,
                           coarse_size=get(data, "mesh.coarse_size", float, low=0.0, low_open=True),
                           growth=get(data, "mesh.growth", float, low=1.0, low_open=True),
                           strip_cells=get(data, "mesh.strip_cells", int, low=1),
                           behind_cells=get(data, "mesh.behind_cells", int, low=0), breaks=breaks,
                           generator=get(data, "mesh.generator", str, choices=("gmsh", "grid")),
                           cell_type=get(data, "mesh.cell", str, choices=("quad", "tri")))
    return mesh, h


def _fine_end(data, mesh, crack_length, h, fine_to):
    """Where the candidate line ends: the end of the generated strip (a whole, even number of
    cells h from the tip, as :func:`crack_line_mesh` rounds it), or for a mesh file ``fine_to``
    within the mesh."""
    if get(data, "mesh.file", str):
        return min(fine_to, float(mesh.points[:, 0].max()))
    return crack_length + 2 * h * math.floor((fine_to - crack_length) / (2 * h) + 1e-9)


# ------------------------------------------------------------------ loads
#: Keys of one trapezoidal pulse in a case's [load] table, prefixed "pulse1_", "pulse2_", ...
PULSE_KEYS = ("amplitude", "start", "rise", "plateau", "decay")


def pulse_history(data: dict):
    """The face-pressure history of a case: consecutive trapezoidal pulses or a table.

    ``load.shape = "pulses"``: ``pulse<i>_{amplitude, start, rise, plateau, decay}`` for
    i = 1, 2, ... (as many as the table has); each pulse must start after the previous one
    has ended. ``load.shape = "table"``: ``table_times`` (strictly increasing, s) and
    ``table_values`` (Pa), interpolated linearly, zero before the first time and held
    after the last.

    Raises
    ------
    InputError
        Negative durations, pulses out of order, a table with non-increasing times or
        lists of different lengths.
    """
    shape = get(data, "load.shape", str, choices=("pulses", "table"))
    if shape == "table":
        times = [float(t) for t in get(data, "load.table_times", list)]
        values = [float(v) for v in get(data, "load.table_values", list)]
        if len(times) != len(values) or len(times) < 2:
            raise InputError("load.table_times/table_values", (len(times), len(values)),
                             "two lists of equal length >= 2")
        steps = np.diff(times)
        if np.any(steps <= 0):
            bad = int(np.flatnonzero(steps <= 0)[0])
            raise InputError("load.table_times", times,
                             f"strictly increasing times (entry {bad + 1} = {times[bad + 1]:g} s does not "
                             f"exceed entry {bad} = {times[bad]:g} s)")
        if times[0] < 0:
            raise InputError("load.table_times", times, "times >= 0 s")
        # Zero before the table starts: prepend t = 0 when the table starts later.
        if times[0] > 0:
            times, values = [0.0] + times, [0.0] + values
        return Tabulated(tuple(times), tuple(values))
    pulses = []
    end_previous = 0.0
    i = 1
    while f"pulse{i}_amplitude" in data["load"]:
        p = {key: get(data, f"load.pulse{i}_{key}", float) for key in PULSE_KEYS}
        for key in ("rise", "plateau", "decay"):
            if p[key] < 0:
                raise InputError(f"load.pulse{i}_{key}", p[key], "a duration >= 0 s")
        if p["start"] < end_previous:
            raise InputError(f"load.pulse{i}_start", p["start"],
                             f"a time >= {end_previous:.6g} s (pulse times must increase: the previous pulse "
                             f"ends there)" if i > 1 else "a time >= 0 s")
        end_previous = p["start"] + p["rise"] + p["plateau"] + p["decay"]
        pulses.append(Trapezoid(p["amplitude"], rise=p["rise"], plateau=p["plateau"], decay=p["decay"],
                                start=p["start"]))
        i += 1
    if not pulses:
        raise InputError("load", "no pulse1_amplitude", "pulse<i>_{amplitude,start,rise,plateau,decay} keys")
    return Pulses(tuple(pulses))


def _snapshots(data, t_end):
    count = get(data, "output.snapshots", int, low=0)
    times = tuple(np.linspace(0, t_end, count + 1)[1:]) if count else ()
    return times, tuple(get(data, "output.fields", list))


def _history_figures(rule, material, analysis, arrest_gap):
    """Initiation, runs, arrests, speeds and K_I from the rule's ledger and K_I samples."""
    return growth_figures(rule.advance_times, rule.advance_x, rule.k_times, rule.k_values, material, analysis,
                          arrest_gap, rule.speed_window, rule.release_form)


def _cracked_body(data: dict):
    """Material, idealisation and half-model size of a cracked sheet: (material, analysis, width, height,
    crack length), the crack length checked against the width."""
    material = material_from(data)
    analysis = get(data, "body.analysis", str, choices=("plane_stress", "plane_strain"))
    width = get(data, "body.width", float, low=0.0, low_open=True)
    height = get(data, "body.height", float, low=0.0, low_open=True)
    a0 = get(data, "body.crack_length", float, low=0.0, low_open=True)
    if a0 >= width:
        raise InputError("body.crack_length", a0, f"a crack shorter than the body width {width:g} m")
    return material, analysis, width, height, a0


# ------------------------------------------------------------------ Ravi-Chandar & Knauss
@register_model("ravi-chandar-knauss")
def ravi_chandar_knauss(case):
    data = case.data
    material, analysis, width, height, a0 = _cracked_body(data)
    history = pulse_history(data)
    reach = get(data, "mesh.fine_length", float, low=0.0, low_open=True)
    fine_to = min(a0 + reach, width)
    mesh, h = _case_mesh(data, material, a0, width, height, fine_to)
    mesh = line_groups(mesh, a0)
    d = material.d
    radius = get(data, "criterion.j_radius", float, low=0.0, low_open=True)
    fine_to = _fine_end(data, mesh, a0, h, fine_to)
    x_stop = fine_to - d
    line_nodes = check_candidate_line(mesh, a0, d, fine_to)
    form = get(data, "criterion.form", str, choices=("1", "3"))
    all_line_nodes = np.unique(mesh.edge_groups["line"])
    n_body_cells = mesh.n_cells
    mesh, mirror, contacts, rule_class, rule_extra = _face_contact(data, mesh, h, fine_to)
    loads = (Pressure("face", history), Symmetry("ligament", 1)) + mirror
    problem = Problem(mesh, (material,), analysis, loads=loads, contacts=contacts,
                      description=f"Ravi-Chandar-Knauss half model {width:g} x {height:g} m, crack {a0:g} m, "
                                  f"h = d/{get(data, 'mesh.cells_per_d', int)}"
                                  + (", faces in contact with their mirror" if contacts else ""))
    rule = rule_class(line_nodes, mesh.edge_groups["face"], history, x_tip=a0, j_radius=radius,
                      release_form=form, advance=True, initial_length=a0, forms=(form,),
                      speed_window=get(data, "criterion.speed_window", int, low=1), x_stop=x_stop, **rule_extra)
    t_end = get(data, "time.end", float, low=0.0, low_open=True)
    arrest_gap = get(data, "criterion.arrest_gap", float, low=0.0, low_open=True)

    def post(summary):
        out = _history_figures(rule, material, analysis, arrest_gap)
        out["n_cells"] = n_body_cells
        out["h"] = h
        out["d"] = d
        out["face_contact"] = bool(contacts)
        return out

    snapshot_times, fields = _snapshots(data, t_end)
    return Setup(problem=problem, rules=[rule], t_end=t_end, dt=user_dt(data),
                 safety=get(data, "time.safety", float, low=0.05, high=1.0),
                 probes={"pressure": lambda backend: float(history(backend.time)),
                         "line_min_uy": _line_min_uy(all_line_nodes)}, post=post,
                 snapshot_times=snapshot_times, snapshot_fields=fields)


# ------------------------------------------------------------------ a crack run at a prescribed speed
def moving_crack_setup(material, *, analysis: str = "plane_stress", pressure: float = 10.0e6,
                       speed: float = 0.0, start_fraction: float = 0.3, size: float = 0.01, cells: int = 400,
                       tip_fraction: float = -0.1, j_radius_fraction: float = 0.1,
                       fraction_of_reflection: float = 0.8, safety: float = 0.9) -> Setup:
    """Freund's problem with the tip made to run at a prescribed constant speed.

    Half model [-L/2, L/2] × [0, L/2] (uniform square cells, ``cells`` across L), tip
    at x_0 = ``tip_fraction``·L, step pressure p on the whole line behind the moving tip
    (the faces the crack opens are loaded too: the equivalent of a plane tensile wave
    arriving at the crack plane at t = 0), roller on the left edge. The tip stays put
    until t_d = ``start_fraction``·T and then runs at ``speed`` (one line node at a
    time), T = ``fraction_of_reflection``·L/c_d being the end of the run (before the
    first reflected wave reaches the tip). LEFM gives K_I = A sqrt(t) before t_d and
    k(v) A sqrt(t) after it (Freund's result for this loading, k the universal function
    :func:`icrit.rules.crack_line.universal_function_k`); the probe ``sif_closed_form`` records it.
    """
    from icrit.criterion.lefm import effective_poisson

    n = 2 * int(round(cells / 2))
    h = size / n
    x_tip = round(tip_fraction * size / h) * h
    base = rectangle(size, size / 2, nx=n, ny=n // 2, x0=-size / 2)
    mesh = line_groups(base, x_tip)
    c_d = material.c_d(analysis)
    t_end = fraction_of_reflection * size / c_d
    t_start = start_fraction * t_end
    if not 0 <= speed < material.c_R(analysis):
        raise InputError("speed", speed, f"0 <= v < c_R = {material.c_R(analysis):.6g} m/s")
    history = Constant(pressure)

    def path(t):
        return x_tip + speed * max(float(t) - t_start, 0.0)

    problem = Problem(mesh, (material,), analysis,
                      loads=(Pressure("line", history), Symmetry("ligament", 1), Symmetry("left", 0)),
                      description=f"Freund half model {size:g} m, tip run at {speed:g} m/s from {t_start:.4g} s")
    line_nodes = np.unique(mesh.edge_groups["line"])
    line_nodes = line_nodes[mesh.points[line_nodes, 0] >= x_tip - 1e-9 * h]
    rule = CrackLineRule(line_nodes, mesh.edge_groups["face"], history, x_tip=x_tip,
                         j_radius=j_radius_fraction * size, forms=(), tip_path=path, faces_follow_tip=True,
                         initial_length=x_tip + size / 2)
    nu = effective_poisson(material, analysis)
    amplitude = 2.0 * pressure * math.sqrt(c_d * (1 - 2 * nu) / math.pi) / (1 - nu)
    k_v = universal_function_k(speed, material, analysis)

    def closed_form(backend):
        t = backend.time
        return float(amplitude * math.sqrt(t) * (k_v if t > t_start else 1.0))

    def post(summary):
        return {"freund_A": amplitude, "k_of_v": k_v, "t_start": t_start, "speed": speed}

    return Setup(problem=problem, rules=[rule], t_end=t_end, safety=safety, record_every=1,
                 probes={"sif_closed_form": closed_form}, post=post)


# ------------------------------------------------------------------ PMMA crack speed
def _static_tip_stress(problem, u, line_x, line_nodes, x_tip, d):
    """σyy averaged over [x_tip, x_tip + d] in a static state, from the constraint forces K u.

    Same weights as :class:`~icrit.rules.crack_line.CrackLineRule` at the tip (1 at the tip node and
    inside, ½ at x_tip + d), so that the static criterion matches the dynamic one at t = 0.
    """
    from icrit.discrete.fem import assemble_stiffness, compact_sites

    site = compact_sites(problem.tie)
    u_site = np.zeros((int(site.max()) + 1, 2))
    u_site[site] = u
    force = (assemble_stiffness(problem, site) @ u_site.ravel()).reshape(-1, 2)[site]
    rel = line_x - x_tip
    tol = 1e-9 * d
    weight = np.where((rel > -tol) & (rel < d - tol), 1.0, 0.0) + np.where(np.abs(rel - d) <= tol, 0.5, 0.0)
    # The constraint force on the body is R = K u - f_ext (no load on the ligament): ∫σyy = -Σ w R.
    return float(-(weight @ force[line_nodes, 1]) / d)


def static_sif(mesh, material, analysis, loads, crack_length, j_radius):
    """K_I of the static state with the crack tip at ``crack_length`` (ligament held from there on).

    Returns (K_I in Pa√m, the displacement field).
    """
    from icrit.discrete.fem import static_solution
    from icrit.criterion.lefm import JIntegral

    pts = mesh.points
    line = mesh.edge_groups["line"]
    mid = pts[line, 0].mean(axis=1)
    held = Mesh(pts, mesh.cells, mesh.cell_type,
                edge_groups={**mesh.edge_groups, "held": line[mid > crack_length]},
                cell_groups=mesh.cell_groups, node_groups=mesh.node_groups)
    kept = tuple(ld for ld in loads if not (isinstance(ld, Symmetry) and ld.group == "ligament"))
    problem = Problem(held, (material,), analysis, loads=kept + (Symmetry("held", 1),))
    u = static_solution(problem)
    jint = JIntegral(held, material, analysis, tip=(crack_length, 0.0), radius=j_radius)
    return jint.k_I(u), u


@register_model("pmma-crack-speed")
def pmma_crack_speed(case):
    data = case.data
    material, analysis, width, height, a0 = _cracked_body(data)
    x_load = (get(data, "load.from", float, low=0.0), get(data, "load.to", float, low=0.0))
    if not x_load[0] < x_load[1] <= a0:
        raise InputError("load.from/to", x_load, f"a stretch of the crack faces, 0 <= from < to <= {a0:g} m")
    reach = get(data, "mesh.fine_length", float, low=0.0, low_open=True)
    fine_to = min(a0 + reach, width)
    mesh, h = _case_mesh(data, material, a0, width, height, fine_to, breaks=x_load)
    mesh = line_groups(mesh, a0, segments={"load": x_load})
    # One node held in x: the static preload needs it (the dynamics do not feel it: its reaction is ~0).
    corner = int(np.argmin(np.hypot(mesh.points[:, 0] - mesh.points[:, 0].max(), mesh.points[:, 1])))
    mesh = Mesh(mesh.points, mesh.cells, mesh.cell_type, edge_groups=mesh.edge_groups,
                cell_groups=mesh.cell_groups, node_groups={**mesh.node_groups, "anchor": np.array([corner])})
    d = material.d
    radius = get(data, "criterion.j_radius", float, low=0.0, low_open=True)
    fine_to = _fine_end(data, mesh, a0, h, fine_to)
    x_stop = fine_to - d
    line_nodes = check_candidate_line(mesh, a0, d, fine_to)
    form = get(data, "criterion.form", str, choices=("1", "3"))
    span = x_load[1] - x_load[0]

    # The critical load of the static problem: unit load (1 N per m of thickness), then scale.
    unit = Constant(1.0 / span)
    constraints = (Symmetry("ligament", 1), Symmetry("anchor", 0))
    unit_problem = Problem(mesh, (material,), analysis, loads=(Pressure("load", unit),) + constraints)
    from icrit.discrete.fem import static_solution

    u_unit = static_solution(unit_problem)
    line_x = mesh.points[line_nodes, 0]
    if form == "1":
        per_unit = _static_tip_stress(unit_problem, u_unit, line_x, line_nodes, a0, d)
        threshold = material.sigma_c
    else:
        from icrit.criterion.lefm import JIntegral

        per_unit = JIntegral(mesh, material, analysis, tip=(a0, 0.0), radius=radius).k_I(u_unit)
        threshold = material.K_IC
    if not per_unit > 0:
        raise InputError("load.from/to", x_load, "a load that opens the crack")
    critical_load = threshold / per_unit
    preload = get(data, "load.preload", str, choices=("static", "ramp"))
    fraction = get(data, "load.preload_fraction", float, low=0.0, high=1.0)
    ramp_time = get(data, "load.ramp_time", float, low=0.0, low_open=True)
    rate = critical_load / ramp_time / span
    # The static K_I at a few crack lengths: the geometry makes it grow as the crack extends.
    lengths = a0 + (x_stop - a0) * np.array([0.0, 0.25, 0.5, 0.75])
    k_static = [static_sif(mesh, material, analysis, (Pressure("load", Constant(critical_load / span)),)
                           + constraints, float(a), radius)[0] for a in lengths]
    all_line_nodes = np.unique(mesh.edge_groups["line"])
    n_body_cells, n_body_nodes = mesh.n_cells, mesh.n_nodes
    mesh, mirror, contacts, rule_class, rule_extra = _face_contact(data, mesh, h, fine_to)
    if preload == "static":
        p0 = fraction * critical_load / span
        history = Pulses((Constant(p0), Ramp(rate)))
        # The static field of the body; the mirror, if any, stays at rest.
        u0 = np.zeros((mesh.n_nodes, 2))
        u0[:n_body_nodes] = fraction * critical_load * u_unit
        initial = (InitialDisplacement(u0),)
    else:
        history = Ramp(rate)
        initial = ()
    loads = (Pressure("load", history),) + constraints + mirror + initial
    problem = Problem(mesh, (material,), analysis, loads=loads, contacts=contacts,
                      description=f"PMMA plate {width:g} x {height:g} m, crack {a0:g} m, dead load on "
                                  f"x = {x_load[0]:g}..{x_load[1]:g} m, h = d/{get(data, 'mesh.cells_per_d', int)}"
                                  + (", faces in contact with their mirror" if contacts else ""))
    # The face term of J: only the loaded stretch carries the pressure.
    rule = rule_class(line_nodes, mesh.edge_groups["load"], history, x_tip=a0, j_radius=radius,
                      release_form=form, advance=True, initial_length=a0, forms=(form,),
                      speed_window=get(data, "criterion.speed_window", int, low=1), x_stop=x_stop,
                      prefill=preload == "static", **rule_extra)
    n_max = int(math.floor((x_stop - a0) / d + 1e-9))
    t_end = get(data, "time.end", float, low=0.0, low_open=True)

    def post(summary):
        out = _history_figures(rule, material, analysis, get(data, "criterion.arrest_gap", float, low=0.0,
                                                             low_open=True))
        out.update(critical_load=critical_load, preload=preload, n_cells=n_body_cells, h=h, d=d,
                   static_sif_lengths=lengths.tolist(), static_sif_at_critical_load=k_static,
                   face_contact=bool(contacts))
        return out

    snapshot_times, fields = _snapshots(data, t_end)
    return Setup(problem=problem, rules=[rule], t_end=t_end, dt=user_dt(data),
                 safety=get(data, "time.safety", float, low=0.05, high=1.0),
                 probes={"load": lambda backend: float(history(backend.time)) * span,
                         "line_min_uy": _line_min_uy(all_line_nodes)}, post=post,
                 stop_after_events=n_max, snapshot_times=snapshot_times, snapshot_fields=fields)
