"""Kinematic node-to-face contact in 3D runs of the numpy backend: a :class:`~icrit.adapters._passes.SubstepPass`.

The algorithm, its assumptions and what is exact are those of :mod:`icrit.model.contact`
(section "Three dimensions"): this module is the 3D counterpart of
:mod:`icrit.adapters._contact`, for the :class:`~icrit.model.contact.FaceContact` of a
solid problem (three dofs per site, dof ``3 s + c``). Its energy bookkeeping and its
read-outs are those of the 2D pass (the same :class:`~icrit.adapters._contact.ContactPass`
methods book them), with the force a 3-vector and the contact area the area of the slave
surface faces (outer faces of the live slave cells) whose nodes all carry a force, in m².

Per substep and contact: one numba loop over the master nodes and triangles (current and
predicted positions, unit normals, the edge and vertex pseudo-normals, a uniform 3D grid of
the triangles' swept boxes), one over the slave sites (predicted position and a box test;
the few inside are matched against the triangles of their grid cells), projected
Gauss–Seidel over the pairs found, in the frame of the corrected prediction until the
normals settle, and the forces added to the accelerations of the free and loaded dofs.
Sites without mass (killed cells) are skipped, and so are triangles with a massless node.

A pair is a slave point, a triangle and the weights (N_1, N_2, N_3) of the triangle's
nodes: the barycentric coordinates of the foot of the perpendicular for a face pair, those
of the closest point for a pair with an edge (one weight 0) or a vertex (two weights 0) of
the wedge behind a concave feature, whose push is towards that point and keeps its first
direction, as the vertex pairs of the 2D pass do.

Cost
----
The box test touches every slave site each substep (a few ns each); the rest grows with the
nodes that pass it (those whose sweep comes within the tunnelling tolerance of the master
surface's box; each is matched against the triangles within the search radius) and with its
triangles (normals and
pseudo-normals of all live master triangles, current and predicted, each substep). A steel
cube of 10³ hexahedra (1200 triangles) at 200 m/s on a PMMA plate of 40 × 40 × 20 cells, all
35301 plate nodes slaves, 121 of them in contact: about 0.6 ms per substep for the search (0.2 ms
of it for the triangles and the grid, 0.1 ms for the box test) and 0.05 ms for the solve, next
to the kernel's 3 ms.

Examples
--------
A steel cube of 2 × 2 × 2 cells lands at 10 m/s on another: its nine face nodes are caught.

>>> import tempfile
>>> import numpy as np
>>> from icrit.model import contact, loads, materials, problem, volume_mesh
>>> from icrit.adapters.numpy_backend import NumpyBackend
>>> cubes = [volume_mesh.box(1e-3, 1e-3, 1e-3, 2, 2, 2, origin=(0, 0, z)) for z in (1e-3, 0.0)]
>>> mesh = volume_mesh.VolumeMesh(np.vstack([c.points for c in cubes]),
...                               np.vstack([cubes[0].cells, cubes[1].cells + 27]), cell_groups={"flyer": range(8)})
>>> landing = problem.Problem(mesh, (materials.get_material("steel"),), "solid",
...                           (loads.InitialVelocity((0.0, 0.0, -10.0), group="flyer"),),
...                           contacts=(contact.impact_contact(mesh, range(8), range(8, 16), name="flyer"),))
>>> backend = NumpyBackend(landing, tempfile.mkdtemp())
>>> backend.start(0.5 * backend.critical_dt())
>>> (contact_pass,) = backend.passes()
>>> contact_pass.active_nodes, bool(contact_pass.normal_force > 0), contact_pass.surfaces[0].force.shape
(9, True, (3,))
"""

from __future__ import annotations

import math

import numba
import numpy as np

from icrit.adapters._contact import (
    GAP_TOLERANCE,
    MAX_FRAMES,
    MAX_SWEEPS,
    ContactPass,
    ContactSurface,
    add_forces,
)
from icrit.discrete.dofs import DOF_FREE, DOF_LOADED
from icrit.errors import InputError

#: Slack on the barycentric coordinates: a node whose foot of the perpendicular lies within this
#: beyond a triangle's edge still meets that triangle (so that a node at an edge meets one of its faces).
_FOOT_SLACK = 1e-9

#: Depth behind a triangle's plane, as a fraction of its longest edge, beyond which a node that the
#: closest-feature test finds outside the body (or on its surface) lies beside the body, beyond
#: the triangle's edge, rather than behind the triangle: it does not enter through that triangle.
#: Far above the residual of the linearised constraint (~1e-12 of an edge), below a substep's
#: motion at impact speeds (about v/c_d of a cell: 2e-3 at 10 m/s in steel).
_BEHIND_SLACK = 1e-6

#: Components of the frame normal at which a master triangle lies in a coordinate plane
#: (a triangle on a symmetry plane: |n_c| >= 1 − this).
_PLANE_SLACK = 1e-9


# ======================================================================== geometry
@numba.njit(cache=True)
def _side_dots(px, py, pz, x, ia, ib, ic, q):
    """``(ab · (p − x_q), ac · (p − x_q))`` for the sides ab, ac of triangle ``x[ia], x[ib], x[ic]``."""
    rx, ry, rz = px - x[q, 0], py - x[q, 1], pz - x[q, 2]
    along_b = (x[ib, 0] - x[ia, 0]) * rx + (x[ib, 1] - x[ia, 1]) * ry + (x[ib, 2] - x[ia, 2]) * rz
    along_c = (x[ic, 0] - x[ia, 0]) * rx + (x[ic, 1] - x[ia, 1]) * ry + (x[ic, 2] - x[ia, 2]) * rz
    return along_b, along_c


@numba.njit(cache=True)
def _closest_weights(px, py, pz, x, ia, ib, ic):
    """Barycentric weights ``(wa, wb, wc)`` of the point of triangle ``x[ia], x[ib], x[ic]``
    closest to (px, py, pz); exact zeros on the edge and vertex regions (the Voronoi regions of
    the triangle's features: the vertices, the edges ab, ac, bc, then the face)."""
    d1, d2 = _side_dots(px, py, pz, x, ia, ib, ic, ia)
    d3, d4 = _side_dots(px, py, pz, x, ia, ib, ic, ib)
    d5, d6 = _side_dots(px, py, pz, x, ia, ib, ic, ic)
    # Twice the signed areas of the sub-triangles, up to a common factor (wa, wb, wc ∝ va, vb, vc).
    va, vb, vc = d3 * d6 - d5 * d4, d5 * d2 - d1 * d6, d1 * d4 - d3 * d2
    if d1 <= 0.0 and d2 <= 0.0:
        return 1.0, 0.0, 0.0
    if d3 >= 0.0 and d4 <= d3:
        return 0.0, 1.0, 0.0
    if d6 >= 0.0 and d5 <= d6:
        return 0.0, 0.0, 1.0
    if vc <= 0.0 and d1 >= 0.0 and d3 <= 0.0:
        t = d1 / (d1 - d3)
        return 1.0 - t, t, 0.0
    if vb <= 0.0 and d2 >= 0.0 and d6 <= 0.0:
        t = d2 / (d2 - d6)
        return 1.0 - t, 0.0, t
    if va <= 0.0 and d4 >= d3 and d5 >= d6:
        t = (d4 - d3) / ((d4 - d3) + (d5 - d6))
        return 0.0, 1.0 - t, t
    scale = 1.0 / (va + vb + vc)
    wb, wc = vb * scale, vc * scale
    return 1.0 - wb - wc, wb, wc


@numba.njit(cache=True)
def _distance(p, x, ia, ib, ic):
    """Distance from point ``p`` (3,) to triangle ``x[ia], x[ib], x[ic]`` and the weights of its
    closest point."""
    w = _closest_weights(p[0], p[1], p[2], x, ia, ib, ic)
    total = 0.0
    for c in range(3):
        total += (p[c] - w[0] * x[ia, c] - w[1] * x[ib, c] - w[2] * x[ic, c]) ** 2
    return math.sqrt(total), w


@numba.njit(cache=True)
def _box_gap(p, x, ia, ib, ic):
    """Distance from point ``p`` (3,) to the bounding box of triangle ``x[ia], x[ib], x[ic]``: a
    lower bound of its distance to the triangle."""
    total = 0.0
    for c in range(3):
        below = min(x[ia, c], x[ib, c], x[ic, c]) - p[c]
        above = p[c] - max(x[ia, c], x[ib, c], x[ic, c])
        gap = max(below, above, 0.0)
        total += gap * gap
    return math.sqrt(total)


@numba.njit(cache=True)
def _plane_weights(px, py, pz, x, ia, ib, ic):
    """Barycentric coordinates of the foot of the perpendicular from (px, py, pz) to the plane of
    triangle ``x[ia], x[ib], x[ic]`` (negative outside the triangle)."""
    e1 = (x[ib, 0] - x[ia, 0], x[ib, 1] - x[ia, 1], x[ib, 2] - x[ia, 2])
    e2 = (x[ic, 0] - x[ia, 0], x[ic, 1] - x[ia, 1], x[ic, 2] - x[ia, 2])
    r = (px - x[ia, 0], py - x[ia, 1], pz - x[ia, 2])
    d00 = e1[0] * e1[0] + e1[1] * e1[1] + e1[2] * e1[2]
    d01 = e1[0] * e2[0] + e1[1] * e2[1] + e1[2] * e2[2]
    d11 = e2[0] * e2[0] + e2[1] * e2[1] + e2[2] * e2[2]
    d20 = r[0] * e1[0] + r[1] * e1[1] + r[2] * e1[2]
    d21 = r[0] * e2[0] + r[1] * e2[1] + r[2] * e2[2]
    det = d00 * d11 - d01 * d01
    wb = (d11 * d20 - d01 * d21) / det
    wc = (d00 * d21 - d01 * d20) / det
    return 1.0 - wb - wc, wb, wc


@numba.njit(cache=True)
def _unit_normal(x, ia, ib, ic):
    """Unit normal ``(nx, ny, nz)`` of triangle ``x[ia], x[ib], x[ic]`` by the right-hand rule."""
    ux, uy, uz = x[ib, 0] - x[ia, 0], x[ib, 1] - x[ia, 1], x[ib, 2] - x[ia, 2]
    wx, wy, wz = x[ic, 0] - x[ia, 0], x[ic, 1] - x[ia, 1], x[ic, 2] - x[ia, 2]
    nx, ny, nz = uy * wz - uz * wy, uz * wx - ux * wz, ux * wy - uy * wx
    size = math.sqrt(nx * nx + ny * ny + nz * nz)
    return nx / size, ny / size, nz / size


@numba.njit(cache=True)
def _surface_frame(x, f_loc, live, f_edge, n_edges, normal, longest, edge_normal, vertex_normal):
    """Unit normals and longest edges of the live triangles at node positions ``x``, and the
    pseudo-normals of their edges (sum of the normals of the one or two live faces) and of their
    vertices (the normals of the faces around, each weighted by the face's angle there)."""
    edge_normal[:, :] = 0.0
    vertex_normal[:, :] = 0.0
    for f in range(f_loc.shape[0]):
        if not live[f]:
            continue
        n = _unit_normal(x, f_loc[f, 0], f_loc[f, 1], f_loc[f, 2])
        # Squared lengths of the local edges k (node k to node k + 1).
        s0, s1, s2 = 0.0, 0.0, 0.0
        for c in range(3):
            normal[f, c] = n[c]
            s0 += (x[f_loc[f, 1], c] - x[f_loc[f, 0], c]) ** 2
            s1 += (x[f_loc[f, 2], c] - x[f_loc[f, 1], c]) ** 2
            s2 += (x[f_loc[f, 0], c] - x[f_loc[f, 2], c]) ** 2
        longest[f] = math.sqrt(max(s0, s1, s2))
        # The angle at each vertex, between its two edges, by the law of cosines.
        angle_0 = math.acos(min(1.0, max(-1.0, (s0 + s2 - s1) / (2.0 * math.sqrt(s0 * s2)))))
        angle_1 = math.acos(min(1.0, max(-1.0, (s0 + s1 - s2) / (2.0 * math.sqrt(s0 * s1)))))
        angle_2 = math.pi - angle_0 - angle_1
        for c in range(3):
            edge_normal[f_edge[f, 0], c] += n[c]
            edge_normal[f_edge[f, 1], c] += n[c]
            edge_normal[f_edge[f, 2], c] += n[c]
            vertex_normal[f_loc[f, 0], c] += angle_0 * n[c]
            vertex_normal[f_loc[f, 1], c] += angle_1 * n[c]
            vertex_normal[f_loc[f, 2], c] += angle_2 * n[c]


@numba.njit(cache=True)
def _feature_normal(f, wa, wb, wc, normal, f_edge, f_loc, edge_normal, vertex_normal):
    """The (pseudo-)normal of the feature of triangle ``f`` that weights (wa, wb, wc) point to: the
    face (no zero weight), an edge (one zero: the edge opposite that node) or a vertex (two zeros)."""
    zeros = (wa == 0.0) + (wb == 0.0) + (wc == 0.0)
    if zeros == 0:
        return normal[f, 0], normal[f, 1], normal[f, 2]
    if zeros == 1:
        k = 0 if wa == 0.0 else (1 if wb == 0.0 else 2)
        e = f_edge[f, (k + 1) % 3]               # local edge j runs from node j to node j + 1
        return edge_normal[e, 0], edge_normal[e, 1], edge_normal[e, 2]
    v = f_loc[f, 0] if wa != 0.0 else (f_loc[f, 1] if wb != 0.0 else f_loc[f, 2])
    return vertex_normal[v, 0], vertex_normal[v, 1], vertex_normal[v, 2]


@numba.njit(cache=True)
def _side_of(p, x, f_loc, f, w, normal, f_edge, edge_normal, vertex_normal):
    """Where point ``p`` (3,) lies against the feature of triangle ``f`` that the weights ``w``
    of its closest point name: ``(side, dx, dy, dz)``, d = p − that point and side = d · the
    feature's (pseudo-)normal (< 0: inside the body)."""
    ia, ib, ic = f_loc[f, 0], f_loc[f, 1], f_loc[f, 2]
    nx, ny, nz = _feature_normal(f, w[0], w[1], w[2], normal, f_edge, f_loc, edge_normal, vertex_normal)
    dx = p[0] - (w[0] * x[ia, 0] + w[1] * x[ib, 0] + w[2] * x[ic, 0])
    dy = p[1] - (w[0] * x[ia, 1] + w[1] * x[ib, 1] + w[2] * x[ic, 1])
    dz = p[2] - (w[0] * x[ia, 2] + w[1] * x[ib, 2] + w[2] * x[ic, 2])
    return dx * nx + dy * ny + dz * nz, dx, dy, dz


@numba.njit(cache=True)
def _cell_range(lo, hi, origin, h, n):
    """Cells ``[i0, i1]`` of one axis of the search grid that the interval [lo, hi] overlaps."""
    return max(0, int((lo - origin) / h)), min(n - 1, int((hi - origin) / h))


# ======================================================================== search
@numba.njit(cache=True)
def _search(dt, u, v, a, mass, s_site, s_X, m_site, m_X, f_loc, f_edge, n_edges, radius, tolerance, near_slaves,
            planes, escaped):
    """Pairs (slave, triangle, weights) whose predicted gap is negative, and the tunnelling check.

    ``planes`` (k, 3): the symmetry planes the master surface is open along, each (component,
    coordinate, side): the modelled body lies where side (x_c − coordinate) >= 0. A slave found
    beyond one (a loose fragment of an eroded target drifting across it, where its mirror image
    would be) has left what the model holds: it would meet the master's mirror image, which the
    model does not have, and may come back through the opening inside the master. It is marked
    in ``escaped`` (one entry a slave, kept by the caller) and left out from then on.

    Returns ``(status, info, pair_slave, pair_face, pair_w, pair_normal, pair_gap, pair_feature)``:
    status 0 (fine) or 1 (slave ``info[0]`` at info[1:4] lies ``info[4]`` behind a triangle whose
    longest edge is ``info[5]``); ``info[6]`` is the deepest current penetration found and
    ``info[7]`` that depth over its triangle's longest edge. ``near_slaves`` (one entry a slave
    point) is work space.
    """
    info = np.zeros(8)
    nm, nf, ns = m_site.shape[0], f_loc.shape[0], s_site.shape[0]
    xc = np.empty((nm, 3))
    xp = np.empty((nm, 3))
    for i in range(nm):
        for c in range(3):
            d = 3 * m_site[i] + c
            xc[i, c] = m_X[i, c] + u[d]
            xp[i, c] = xc[i, c] + dt * (v[d] + dt * a[d])
    live = np.zeros(nf, dtype=np.bool_)
    for f in range(nf):
        live[f] = mass[m_site[f_loc[f, 0]]] > 0.0 and mass[m_site[f_loc[f, 1]]] > 0.0 \
            and mass[m_site[f_loc[f, 2]]] > 0.0
    n_c, n_p = np.zeros((nf, 3)), np.zeros((nf, 3))
    long_c, long_p = np.zeros(nf), np.zeros(nf)
    edge_c, edge_p = np.empty((n_edges, 3)), np.empty((n_edges, 3))
    vert_c, vert_p = np.empty((nm, 3)), np.empty((nm, 3))
    _surface_frame(xc, f_loc, live, f_edge, n_edges, n_c, long_c, edge_c, vert_c)
    _surface_frame(xp, f_loc, live, f_edge, n_edges, n_p, long_p, edge_p, vert_p)
    # Swept boxes of the live triangles (current and predicted nodes); a slave's swept box is
    # widened by the radius instead, so that each triangle sits in few grid cells.
    fbox = np.empty((nf, 6))
    lo = np.full(3, np.inf)
    hi = np.full(3, -np.inf)
    extent = 0.0
    n_live = 0
    for f in range(nf):
        if not live[f]:
            continue
        n_live += 1
        widest = 0.0
        for c in range(3):
            b0, b1 = np.inf, -np.inf
            for k in range(3):
                node = f_loc[f, k]
                b0 = min(b0, xc[node, c], xp[node, c])
                b1 = max(b1, xc[node, c], xp[node, c])
            fbox[f, c], fbox[f, 3 + c] = b0, b1
            lo[c], hi[c] = min(lo[c], b0), max(hi[c], b1)
            widest = max(widest, b1 - b0)
        extent += widest
    if n_live == 0:
        return (0, info, np.empty(0, dtype=np.int64), np.empty(0, dtype=np.int64), np.empty((0, 3)),
                np.empty((0, 3)), np.empty(0), np.empty(0, dtype=np.bool_))
    # A uniform grid, cells about one triangle (and its sweep) in size and no smaller than the
    # radius (a slave's widened box then spans 2-3 cells per axis), at most ~8 cells per triangle.
    h = max(extent / n_live, radius)
    g = np.empty(3, dtype=np.int64)
    while True:
        for c in range(3):
            g[c] = max(1, int((hi[c] - lo[c]) / h) + 1)
        if g[0] * g[1] * g[2] <= 8 * n_live + 64:
            break
        h *= 1.5
    n_cells = g[0] * g[1] * g[2]
    start = np.zeros(n_cells + 1, dtype=np.int64)
    bucket = np.empty(0, dtype=np.int64)
    for sweep in range(2):                   # count, then fill
        fill = start[:-1].copy()
        for f in range(nf):
            if not live[f]:
                continue
            i0, i1 = _cell_range(fbox[f, 0], fbox[f, 3], lo[0], h, g[0])
            j0, j1 = _cell_range(fbox[f, 1], fbox[f, 4], lo[1], h, g[1])
            k0, k1 = _cell_range(fbox[f, 2], fbox[f, 5], lo[2], h, g[2])
            for ix in range(i0, i1 + 1):
                for iy in range(j0, j1 + 1):
                    for iz in range(k0, k1 + 1):
                        cell = (ix * g[1] + iy) * g[2] + iz
                        if sweep == 0:
                            start[cell + 1] += 1
                        else:
                            bucket[fill[cell]] = f
                            fill[cell] += 1
        if sweep == 0:
            for q in range(n_cells):
                start[q + 1] += start[q]
            bucket = np.empty(start[-1], dtype=np.int64)
    # The slaves whose swept box meets the triangles' box (widened by the tunnelling tolerance):
    # only those can pair (a predicted position behind a triangle, its foot on it, lies in the
    # body) or lie inside the body; at most one pair each, so the pair arrays are allocated once.
    margin = tolerance * radius
    n_near = 0
    for s in range(ns):
        site = s_site[s]
        if mass[site] <= 0.0 or escaped[s]:
            continue
        outside = False
        for c in range(3):
            d = 3 * site + c
            now = s_X[s, c] + u[d]
            later = now + dt * (v[d] + dt * a[d])
            if max(now, later) + margin < lo[c] or min(now, later) - margin > hi[c]:
                outside = True
                break
        for k in range(planes.shape[0]):
            c = int(planes[k, 0])
            d = 3 * site + c
            now = s_X[s, c] + u[d]
            # Beyond by more than round-off (a node on the plane is held on it).
            if planes[k, 2] * (now - planes[k, 1]) < -_BEHIND_SLACK * radius:
                escaped[s] = True
                outside = True
        if not outside:
            near_slaves[n_near] = s
            n_near += 1
    pair_slave = np.empty(n_near, dtype=np.int64)
    pair_face = np.empty(n_near, dtype=np.int64)
    pair_w = np.empty((n_near, 3))
    pair_normal = np.empty((n_near, 3))
    pair_gap = np.empty(n_near)
    pair_feature = np.empty(n_near, dtype=np.bool_)
    stamp = np.full(nf, -1, dtype=np.int64)
    n_pairs = 0
    pc = np.empty(3)
    pp = np.empty(3)
    sbox = np.empty(6)
    for q in range(n_near):
        s = near_slaves[q]
        for c in range(3):
            d = 3 * s_site[s] + c
            pc[c] = s_X[s, c] + u[d]
            pp[c] = pc[c] + dt * (v[d] + dt * a[d])
            sbox[c], sbox[3 + c] = min(pc[c], pp[c]) - radius, max(pc[c], pp[c]) + radius
        i0, i1 = _cell_range(sbox[0], sbox[3], lo[0], h, g[0])
        j0, j1 = _cell_range(sbox[1], sbox[4], lo[1], h, g[1])
        k0, k1 = _cell_range(sbox[2], sbox[5], lo[2], h, g[2])
        best_d, best_f, best_w, near_d, near_f, near_w, face, face_h, face_depth, face_w = _scan(
            s, pc, pp, sbox, i0, i1, j0, j1, k0, k1, g, start, bucket, stamp, fbox, f_loc, xc, xp, n_c, n_p, long_c,
            tolerance)
        inside = False
        if best_f >= 0 and best_d <= radius:
            # Inside or outside by the closest feature's (pseudo-)normal.
            f = best_f
            side, _, _, _ = _side_of(pc, xc, f_loc, f, best_w, n_c, f_edge, edge_c, vert_c)
            inside = side < 0.0 and best_d > _BEHIND_SLACK * long_c[f]
            if side < 0.0 and best_d > info[6]:
                info[6] = best_d
                info[7] = best_d / long_c[f]
            if side < 0.0 and best_d > tolerance * long_c[f]:
                info[0], info[1], info[2], info[3] = s, pc[0], pc[1], pc[2]
                info[4], info[5] = best_d, long_c[f]
                return (1, info, pair_slave[:0], pair_face[:0], pair_w[:0], pair_normal[:0], pair_gap[:0],
                        pair_feature[:0])
        if face >= 0 and face_h < -_BEHIND_SLACK * long_c[face] and not inside:
            # Behind the face's plane now but not inside the body: beside it, beyond the face's
            # edge (on or off a side face at the rim); it does not enter through this face.
            face = -1
        normal = (0.0, 0.0, 0.0)
        feature = False
        if face >= 0:
            # Weights of the foot clipped to the triangle (a foot within the slack outside it).
            wa, wb, wc = max(face_w[0], 0.0), max(face_w[1], 0.0), max(face_w[2], 0.0)
            total = wa + wb + wc
            face_w = (wa / total, wb / total, wc / total)
            normal = (n_p[face, 0], n_p[face, 1], n_p[face, 2])
        elif near_f >= 0 and min(near_w[0], near_w[1], near_w[2]) == 0.0 and near_d > 0.0:
            # No triangle has the predicted position behind it within its span and the closest
            # feature is an edge or a vertex: inside by its pseudo-normal, the node meets that
            # point, pushed towards it (the wedge behind a concave feature; a node on a symmetry
            # plane beyond the plane edge of a face that leaves it: the push is along the plane).
            f = near_f
            side, dx, dy, dz = _side_of(pp, xp, f_loc, f, near_w, n_p, f_edge, edge_p, vert_p)
            if side < 0.0:
                face, face_w, face_depth, feature = f, near_w, near_d, True
                normal = (-dx / near_d, -dy / near_d, -dz / near_d)
        if face < 0:
            continue
        pair_slave[n_pairs], pair_face[n_pairs], pair_gap[n_pairs] = s, face, -face_depth
        pair_feature[n_pairs] = feature
        for c in range(3):
            pair_w[n_pairs, c] = face_w[c]
            pair_normal[n_pairs, c] = normal[c]
        n_pairs += 1
    return (0, info, pair_slave[:n_pairs], pair_face[:n_pairs], pair_w[:n_pairs], pair_normal[:n_pairs],
            pair_gap[:n_pairs], pair_feature[:n_pairs])


@numba.njit(cache=True)
def _scan(s, pc, pp, sbox, i0, i1, j0, j1, k0, k1, g, start, bucket, stamp, fbox, f_loc, xc, xp, n_c, n_p, long_c,
          tolerance):
    """The triangles of grid cells [i0, i1] × [j0, j1] × [k0, k1] against slave point ``s`` (current
    position ``pc``, predicted ``pp``, widened swept box ``sbox``), each once (``stamp``).

    Returns ``(best_d, best_f, best_w, near_d, near_f, near_w, face, face_h, face_depth, face_w)``:
    the closest triangle now (distance, triangle, weights of the closest point), the closest
    predicted one among those the point is not behind by more than the tolerance, and the contact
    face (the one crossed last; -1: none), its current signed distance, predicted depth and the
    weights of the predicted foot.
    """
    best_d, best_f = np.inf, -1
    best_w = (0.0, 0.0, 0.0)
    near_d, near_f = np.inf, -1
    near_w = (0.0, 0.0, 0.0)
    face, face_t, face_h, face_depth = -1, -1.0, -np.inf, np.inf
    face_w = (0.0, 0.0, 0.0)
    for ix in range(i0, i1 + 1):
        for iy in range(j0, j1 + 1):
            for iz in range(k0, k1 + 1):
                cell = (ix * g[1] + iy) * g[2] + iz
                for q in range(start[cell], start[cell + 1]):
                    f = bucket[q]
                    if stamp[f] == s:
                        continue
                    stamp[f] = s
                    swept_out = False
                    for c in range(3):
                        if sbox[3 + c] < fbox[f, c] or sbox[c] > fbox[f, 3 + c]:
                            swept_out = True
                    if swept_out:
                        continue
                    ia, ib, ic = f_loc[f, 0], f_loc[f, 1], f_loc[f, 2]
                    h_now, h_next = 0.0, 0.0
                    for c in range(3):
                        h_now += (pc[c] - xc[ia, c]) * n_c[f, c]
                        h_next += (pp[c] - xp[ia, c]) * n_p[f, c]
                    front = h_now >= -tolerance * long_c[f]
                    # Current configuration: the closest point (tunnelling check), unless the
                    # plane or the triangle's box is already farther than the closest found.
                    if abs(h_now) < best_d and _box_gap(pc, xc, ia, ib, ic) < best_d:
                        dist, w = _distance(pc, xc, ia, ib, ic)
                        if dist < best_d:
                            best_d, best_f, best_w = dist, f, w
                    # Predicted configuration: the closest point, and the foot of the perpendicular.
                    if front and abs(h_next) < near_d and _box_gap(pp, xp, ia, ib, ic) < near_d:
                        dist, w = _distance(pp, xp, ia, ib, ic)
                        if dist < near_d:
                            near_d, near_f, near_w = dist, f, w
                    if h_next >= 0.0 or not front:
                        continue
                    foot = _plane_weights(pp[0], pp[1], pp[2], xp, ia, ib, ic)
                    if min(foot[0], foot[1], foot[2]) < -_FOOT_SLACK:
                        continue
                    # The face crossed last is the one entered through.
                    h_plus = max(h_now, 0.0)
                    t_cross = h_plus / (h_plus - h_next)
                    if t_cross > face_t or (t_cross == face_t and (
                            h_now > face_h or (h_now == face_h and -h_next < face_depth))):
                        face, face_t, face_h, face_depth = f, t_cross, h_now, -h_next
                        face_w = foot
    return best_d, best_f, best_w, near_d, near_f, near_w, face, face_h, face_depth, face_w


# ======================================================================== solve
@numba.njit(cache=True)
def _reframe(pair_slave, pair_face, pair_feature, member, s_X, m_X, f_loc, base, shift, normal, weights, gap0):
    """Move the frames of the face pairs to the corrected prediction (``base`` + ``shift``, rows of
    local sites): the normal of the moved triangle, the weights of the foot of the perpendicular
    clipped to it, and the gap of the uncorrected prediction measured there (all in place).
    Returns the largest change of a normal (sum of its components' changes)."""
    change = 0.0
    point = np.empty((4, 3))                 # uncorrected positions of slave, node a, b, c
    moved = np.empty((4, 3))                 # corrected positions
    for p in range(pair_slave.shape[0]):
        if pair_feature[p]:
            continue
        for k in range(4):
            X = s_X[pair_slave[p]] if k == 0 else m_X[f_loc[pair_face[p], k - 1]]
            for c in range(3):
                point[k, c] = X[c] + base[member[p, k], c]
                moved[k, c] = point[k, c] + shift[member[p, k], c]
        n_new = _unit_normal(moved, 1, 2, 3)
        w = _plane_weights(moved[0, 0], moved[0, 1], moved[0, 2], moved, 1, 2, 3)
        wa, wb, wc = max(w[0], 0.0), max(w[1], 0.0), max(w[2], 0.0)
        total = wa + wb + wc
        weights[p, 0], weights[p, 1], weights[p, 2] = wa / total, wb / total, wc / total
        change = max(change, abs(n_new[0] - normal[p, 0]) + abs(n_new[1] - normal[p, 1])
                     + abs(n_new[2] - normal[p, 2]))
        gap = 0.0
        for c in range(3):
            normal[p, c] = n_new[c]
            on_face = weights[p, 0] * point[1, c] + weights[p, 1] * point[2, c] + weights[p, 2] * point[3, c]
            gap += (point[0, c] - on_face) * n_new[c]
        gap0[p] = gap
    return change


@numba.njit(cache=True)
def _sweep(gap0, coef, member, normal, weight, free, lam, force, shift, dt2):
    """One projected Gauss–Seidel sweep over the pairs: each λ_p moved to close its linearised gap
    (kept >= 0), its force and the shift of the predicted positions updated in place. Returns the
    largest residual gap before the sweep's updates (closed pairs: |gap|; open ones: the overlap)."""
    worst = 0.0
    for p in range(gap0.shape[0]):
        if weight[p] <= 0.0:
            continue
        gap = gap0[p]
        for k in range(4):
            for c in range(3):
                gap += coef[p, k] * normal[p, c] * shift[member[p, k], c]
        worst = max(worst, abs(gap) if lam[p] > 0.0 else max(-gap, 0.0))
        new = max(lam[p] - gap / weight[p], 0.0)          # exactly >= 0
        step = new - lam[p]
        if step == 0.0:
            continue
        lam[p] = new
        for k in range(4):
            for c in range(3):
                push = coef[p, k] * step * normal[p, c]
                force[member[p, k], c] += push
                shift[member[p, k], c] += dt2 * push * free[member[p, k], c]
    return worst


@numba.njit(cache=True)
def _solve(dt, u, v, a, mass, inv_mass, code, local_of_site, s_site, s_X, m_site, m_X, f_loc,
           pair_slave, pair_face, pair_w, pair_normal, pair_gap, pair_feature, max_sweeps, max_frames, gap_tol):
    """Projected Gauss–Seidel for the λ >= 0 that close every predicted gap; adds M⁻¹ g to ``a``.

    Each pair has four members: the slave (coefficient 1) and the triangle's nodes
    (coefficients −N_k). The frames are those of :func:`icrit.adapters._contact._solve`: the
    predicted geometry without contact forces first, then that of the corrected prediction
    (normal of the moved triangle, weights of the foot of the perpendicular clipped to it and
    the gap of the uncorrected prediction measured there) until the normals change by < 1e-12;
    edge and vertex pairs keep their first direction.

    Returns ``(dofs, forces, lam, sweeps, kinetic)`` as the 2D solve does (dofs ``3 s + c``).
    """
    n_pairs = pair_slave.shape[0]
    member = np.empty((n_pairs, 4), dtype=np.int64)      # local site of each member
    sites = np.empty(4 * n_pairs, dtype=np.int64)
    n_local = 0
    for p in range(n_pairs):
        for k in range(4):
            site = s_site[pair_slave[p]] if k == 0 else m_site[f_loc[pair_face[p], k - 1]]
            if local_of_site[site] < 0:
                local_of_site[site] = n_local
                sites[n_local] = site
                n_local += 1
            member[p, k] = local_of_site[site]
    free = np.zeros((n_local, 3))
    base = np.empty((n_local, 3))                        # predicted displacement without contact forces
    for loc in range(n_local):
        for c in range(3):
            d = 3 * sites[loc] + c
            free[loc, c] = inv_mass[sites[loc]] if (code[d] == DOF_FREE or code[d] == DOF_LOADED) else 0.0
            base[loc, c] = u[d] + dt * (v[d] + dt * a[d])
    coef = np.zeros((n_pairs, 4))
    normal = pair_normal.copy()
    weights = pair_w.copy()
    gap0 = pair_gap.copy()
    weight = np.zeros(n_pairs)
    force = np.zeros((n_local, 3))
    shift = np.zeros((n_local, 3))                       # change of the predicted positions
    lam = np.zeros(n_pairs)
    dt2 = dt * dt
    sweeps = 0
    for frame in range(max_frames):
        if frame > 0:
            change = _reframe(pair_slave, pair_face, pair_feature, member, s_X, m_X, f_loc, base, shift, normal,
                              weights, gap0)
            if change < 1e-12:
                break
            force[:, :] = 0.0
            shift[:, :] = 0.0
            lam[:] = 0.0
        for p in range(n_pairs):
            coef[p, 0] = 1.0
            for k in range(1, 4):
                coef[p, k] = -weights[p, k - 1]
            # A site that appears twice in a pair (a rigid master, a tied pair) takes the sum of
            # its coefficients in its first slot.
            for k in range(1, 4):
                for q in range(k):
                    if member[p, q] == member[p, k] and coef[p, k] != 0.0:
                        coef[p, q] += coef[p, k]
                        coef[p, k] = 0.0
            total = 0.0
            for k in range(4):
                if coef[p, k] != 0.0:
                    loc = member[p, k]
                    for c in range(3):
                        total += coef[p, k] ** 2 * free[loc, c] * normal[p, c] ** 2
            weight[p] = dt2 * total
        worst = np.inf
        taken = 0
        while worst > gap_tol and taken < max_sweeps:
            worst = _sweep(gap0, coef, member, normal, weight, free, lam, force, shift, dt2)
            taken += 1
        sweeps += taken
    pair_normal[:, :] = normal
    dofs, forces, kinetic = add_forces(dt, v, a, mass, inv_mass, sites, n_local, free, force, local_of_site)
    return dofs, forces, lam, sweeps, kinetic


# ======================================================================== the pass
class FaceContactSurface(ContactSurface):
    """One :class:`~icrit.model.contact.FaceContact` in a 3D numpy-backend run, with its read-outs
    (those of :class:`~icrit.adapters._contact.ContactSurface`; the force is (x, y, z), the
    contact area in m²)."""

    def __init__(self, contact, stepper):
        mesh = self._attach(contact, stepper)
        faces = self._off_mirror_planes(contact, stepper)
        master_nodes, f_loc = np.unique(faces, return_inverse=True)
        self._master_nodes = master_nodes
        self._f_loc = np.ascontiguousarray(f_loc.reshape(-1, 3), dtype=np.int64)
        self._m_X = np.ascontiguousarray(mesh.points[master_nodes])
        # Edges of the triangles, numbered once for both directions: local edge k runs from node k to k + 1.
        pairs = np.stack([self._f_loc, np.roll(self._f_loc, -1, axis=1)], axis=2).reshape(-1, 2)
        _, edge = np.unique(np.sort(pairs, axis=1), axis=0, return_inverse=True)
        self._f_edge = np.ascontiguousarray(edge.reshape(-1, 3), dtype=np.int64)
        self._n_edges = int(edge.max()) + 1
        sides = self._m_X[pairs[:, 1]] - self._m_X[pairs[:, 0]]
        #: Search radius: the longest master edge (the tunnelling check looks this far).
        self.radius = float(np.sqrt((sides**2).sum(axis=1)).max())
        self._gap_tol = GAP_TOLERANCE * self.radius
        is_slave = np.zeros(mesh.n_nodes, dtype=bool)
        is_slave[contact.slave_nodes] = True
        self._slave_cells = np.flatnonzero(is_slave[mesh.cells].all(axis=1))
        self._sites_of = None
        self.reset()

    def _off_mirror_planes(self, contact, stepper) -> np.ndarray:
        """The master triangles without those on a symmetry plane (all three nodes held normal to
        a coordinate plane the triangle lies in): there the body continues across by symmetry.
        The surface must be closed, or open only along such planes. Keeps the planes
        (component, coordinate, side of the body) in ``_planes`` for the search."""
        faces = contact.master_faces
        points = stepper.problem.mesh.points
        held = stepper.held_by_symmetry
        x = points[faces]
        normal = np.cross(x[:, 1] - x[:, 0], x[:, 2] - x[:, 0])
        normal /= np.linalg.norm(normal, axis=1)[:, None]
        mirror = np.zeros(len(faces), dtype=bool)
        planes = []
        for c in range(3):
            on = (np.abs(normal[:, c]) >= 1.0 - _PLANE_SLACK) & held[faces, c].all(axis=1)
            if on.any():
                # The body lies against its outward normal: side -sign(n_c).
                planes.append((float(c), float(x[on][..., c].mean()), -float(np.sign(normal[on, c].mean()))))
            mirror |= on
        self._planes = np.array(planes, dtype=np.float64).reshape(-1, 3)
        if mirror.all():
            raise InputError(f"contact {contact.name!r}.master_faces", "only faces on symmetry planes",
                             "a master surface off its symmetry planes")
        opening = contact.open_edges()
        off_plane = ~(held[opening[:, 0]] & held[opening[:, 1]]).any(axis=1)
        if off_plane.any():
            edge = opening[np.flatnonzero(off_plane)[0]].tolist()
            raise InputError(f"contact {contact.name!r}.master_faces", f"an opening along edge {edge}",
                             "a closed surface, or one open only along symmetry planes (nodes held normal to them)")
        return faces[~mirror]

    def reset(self):
        super().reset()
        #: Contact force on the slave body (x, y, z), in N.
        self.force = np.zeros(3)
        #: Slaves found beyond a symmetry plane, left out since (see :func:`_search`).
        self.escaped = np.zeros(len(self.contact.slave_nodes), dtype=np.bool_)

    @property
    def escaped_nodes(self) -> int:
        """Slave nodes that crossed a symmetry plane of the model and left the contact."""
        return int(np.count_nonzero(self.escaped))

    def rebuild(self, site_of_node: np.ndarray) -> None:
        super().rebuild(site_of_node)
        if len(getattr(self, "_near", ())) != len(self._s_site):
            self._near = np.empty(len(self._s_site), dtype=np.int64)      # the search's work space

    def _area(self) -> float:
        """Area of the outer faces of the live slave cells whose nodes all carry a force, in m²."""
        from icrit.model.contact import _outer_faces

        stepper = self._stepper
        if self._active.size == 0:
            return 0.0
        site = stepper.site_of_node
        active = np.zeros(len(stepper.u) // 3, dtype=bool)
        active[self._s_site[self._active]] = True
        cells = self._slave_cells[stepper.alive[self._slave_cells]]
        cells = cells[active[site[self._mesh.cells[cells]]].any(axis=1)]
        faces = _outer_faces(self._mesh, cells, site)
        faces = faces[active[site[faces]].all(axis=1)]
        if len(faces) == 0:
            return 0.0
        x = self._mesh.points[faces] + stepper.u.reshape(-1, 3).astype(float)[site[faces]]
        # The vector area of a polygon from its diagonals (a quad) or two sides (a triangle).
        if faces.shape[1] == 4:
            vector = np.cross(x[:, 2] - x[:, 0], x[:, 3] - x[:, 1])
        else:
            vector = np.cross(x[:, 1] - x[:, 0], x[:, 2] - x[:, 0])
        return 0.5 * float(np.linalg.norm(vector, axis=1).sum())


    def find_pairs(self):
        """The search of the current substep: ``(status, info, pairs)`` with ``pairs`` the arrays
        (slave, face, weights, normal, gap, feature) of :func:`_search`."""
        st = self._stepper
        status, info, *pairs = _search(st.dt, st.u, st.v, st.a, st.site_mass, self._s_site, self._s_X, self._m_site,
                                       self._m_X, self._f_loc, self._f_edge, self._n_edges, self.radius,
                                       self.contact.tolerance, self._near, self._planes, self.escaped)
        return status, info, tuple(pairs)

    def close_gaps(self, local_of_site, pairs):
        """Forces of ``pairs`` added to the accelerations (:func:`_solve`); its returns."""
        st = self._stepper
        return _solve(st.dt, st.u, st.v, st.a, st.site_mass, st.inverse_mass, st.dof_code, local_of_site,
                      self._s_site, self._s_X, self._m_site, self._m_X, self._f_loc, *pairs, MAX_SWEEPS, MAX_FRAMES,
                      self._gap_tol)


class FaceContactPass(ContactPass):
    """Kinematic node-to-face contact for every :class:`~icrit.model.contact.FaceContact` of a 3D
    problem (read-outs, energy bookkeeping and checkpoints of :class:`~icrit.adapters._contact.ContactPass`).

    Parameters
    ----------
    stepper : icrit.adapters._passes.StepperState
        The backend's state (three dofs per site).
    contacts : tuple of icrit.model.contact.FaceContact
    """

    @staticmethod
    def _surface_type(contact):
        from icrit.model.contact import FaceContact

        if not isinstance(contact, FaceContact):
            raise InputError("problem.contacts", type(contact).__name__,
                             "a tuple of icrit.model.contact.FaceContact in 3D runs")
        return FaceContactSurface

    @property
    def escaped_nodes(self) -> int:
        """Slave nodes of every contact that crossed a symmetry plane and left the contact."""
        return int(sum(s.escaped_nodes for s in self.surfaces))

    def state(self):
        return super().state(), [s.escaped.copy() for s in self.surfaces]

    def set_state(self, state) -> None:
        base, escaped = state
        super().set_state(base)
        for s, marks in zip(self.surfaces, escaped, strict=True):
            s.escaped = marks.copy()

    def _apply_one(self, surface, advanced: bool):
        status, info, pairs = surface.find_pairs()
        if status:
            self._refuse(surface, int(info[0]), info[1:4], info[4], info[5], advanced)
        dofs, forces, lam, sweeps, kinetic = surface.close_gaps(self._local_of_site, pairs)
        slave, _, _, normal, _, _ = pairs
        surface.record(lam, normal, slave, sweeps, info[6], info[7])
        return dofs, forces, float(kinetic)
