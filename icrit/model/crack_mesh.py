"""Meshes of a cracked half model: fine along the crack line, with the line's edge groups.

The crack-growth cases (``ravi-chandar-knauss``, ``pmma-crack-speed``) are symmetric half
models (y >= 0) of a sheet with a straight crack on the line y = 0 whose tip grows by d along
element edges. :func:`crack_line_mesh` makes their mesh (the ``crack-line`` generator of a
problem description, :mod:`icrit.model.mesh_generators.crack_line`), :func:`line_groups` adds
the edge groups of the line (``line``, ``face``, ``ligament``, load segments) and
:func:`check_line_nodes` checks that a crack line has nodes at the tip and at every multiple of
d ahead of it (:mod:`icrit.setups.problem` does, for a crack line that advances).

Meshes (``[mesh] method`` of the ``crack-line`` generator)
----------------------------------------------------------
``"gmsh"``
    A structured strip of square cells of size h = d / ``cells_per_d`` along the line over
    the reach of the crack (and a little behind the tip), meshed transfinite with gmsh,
    inside an unstructured quad mesh graded from h at the strip to ``coarse_size`` far away
    (dh/ds = growth − 1).
``"grid"``
    A tensor-product grid (:func:`icrit.model.meshing.graded_coords`) with the same fine band.
"""

from __future__ import annotations

import contextlib
import math
import os
import tempfile
from pathlib import Path

import numpy as np

from icrit.budget import check_cells
from icrit.errors import InputError, SolverError
from icrit.model.contact import boundary_edges
from icrit.model.mesh import MESH_KEYS, Mesh, rectangle

__all__ = ["crack_line_mesh", "line_groups", "check_line_nodes"]


# ------------------------------------------------------------------ generated meshes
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
        raise InputError("mesh.crack_length", crack_length, f"0 < crack length < width {width} m")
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
        raise InputError("mesh.method", generator, "'gmsh' or 'grid'")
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

    from icrit.model.meshing import initialize_gmsh, read_mesh

    own = not gmsh.isInitialized()
    if own:
        initialize_gmsh(gmsh)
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


# ------------------------------------------------------------------ the crack line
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
    edges = boundary_edges(mesh, np.arange(mesh.n_cells))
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


def check_line_nodes(points: np.ndarray, nodes: np.ndarray, x_tip: float, d: float, x_end: float,
                     field: str) -> None:
    """Refuse a crack line without nodes at the tip and at every x_tip + k·d up to ``x_end``
    (the crack grows by d along element edges); ``field`` is the key named."""
    cx = np.sort(points[nodes, 0])
    wanted = x_tip + d * np.arange(int(math.floor((x_end - x_tip) / d + 1e-9)) + 1)
    if len(cx) == 0:
        raise InputError(field, "no line node at or ahead of the tip", "line nodes at the tip and ahead of it")
    nearest = np.abs(cx[np.clip(np.searchsorted(cx, wanted), 0, len(cx) - 1)] - wanted)
    below = np.abs(cx[np.clip(np.searchsorted(cx, wanted) - 1, 0, len(cx) - 1)] - wanted)
    miss = np.minimum(nearest, below) > 1e-3 * d
    if np.any(miss):
        x_bad = float(wanted[np.flatnonzero(miss)[0]])
        raise InputError(field, f"no line node at x = {x_bad:.6g} m",
                         f"line nodes at the tip {x_tip:g} m and at every multiple of {d:.4g} m ahead "
                         f"of it up to {x_end:.6g} m (the crack grows by that length, d unless a release length "
                         "is given, along element edges of the mesh)")
