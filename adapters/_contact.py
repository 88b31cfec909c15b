"""Kinematic node-to-segment contact in the numpy backend: a :class:`~icrit.adapters._passes.SubstepPass`.

The algorithm, its assumptions and what is exact are described in
:mod:`icrit.model.contact`; this module is its implementation after each kernel pass
of :class:`~icrit.adapters.numpy_backend.NumpyBackend` (state u_{n+1}, v_{n+½},
a_{n+1}). A backend whose state lives in a solver process runs the same pass on a
:class:`ContactSites` view, the state of only the sites its contacts touch, and sends
the changed accelerations back (the FreeFEM backend, :mod:`icrit.adapters.freefem`).

Per substep and contact: one numba loop over the master nodes and edges (their
current and predicted positions, a uniform grid of the edges' swept boxes), one
over the slave sites (predicted position and a box test; the few inside are
matched against the edges of their grid cells), projected Gauss–Seidel over the
pairs found (repeated in the frame of the corrected prediction, see
:mod:`icrit.model.contact`), and the forces added to the accelerations of the free and
loaded degrees of freedom. Sites without mass (killed cells) are skipped; a dof that is
held (symmetry plane, the axis r = 0, prescribed motion) takes no correction and
the other side of the pair takes the whole (at a held dof the force is part of
the constraint's reaction).

Energy bookkeeping (exact, see :mod:`icrit.adapters._passes`)
-------------------------------------------------------------
With g_n, g_{n+1} the contact forces of the two ends of the substep and
Δu = u_{n+1} − u_n = Δt v_{n+½} on the dofs that carry them:

* kinetic (:meth:`~icrit.adapters._passes.StepperState.add_kinetic`):
  ``+= ½ Σ m v_{n+½} Δt Δa = ½ Δt v_{n+½}·g_{n+1}`` (also after a re-evaluation, whose
  kernel pass recomputed the kinetic energy);
* dissipated −= ½ (g_n + g_{n+1})·Δu, the trapezoidal work of the contact forces;
* external work: at a loaded dof the kernel books ½ (m a_n + f_int,n)·Δu as
  the work of the load, and m a_n + f_int,n = f_ext,n + g_n there, so ½ g_n·Δu is
  taken back out (the external work stays that of the loads alone).

Then ``conserved + released + dissipated = external + initial`` holds at every
substep to round-off. A pair that closes within a substep dissipates
½ λ (h_n − h_{n+1}) > 0 at its first force; a pair held closed does no work (its gap
stays zero); an increment can be slightly negative when a pair opens and closes
within one substep or changes edge at a vertex; the sum is the energy the inelastic
impacts took.

Read-outs (per contact, :attr:`ContactPass.surfaces`, and summed on the pass)
------------------------------------------------------------------------------
``normal_force`` (Σλ, in N: in plane runs for the problem's ``thickness``, which the
backend's masses and loads carry; per radian in axisymmetric runs), ``force`` (the
vector on the slave body), ``active_nodes``, ``iterations`` (Gauss–Seidel sweeps of the
last substep, all frames), ``penetration`` (the deepest slave node behind the surface
at the current state, the residual of the linearised constraint) and ``pressure``:
normal force over contact area, the area being the slave surface edges (boundary edges
of the live slave cells) whose two end sites both carry a force: length × thickness in
plane runs, ∫ r ds (per radian) in axisymmetric ones; NaN without such an edge. The
pressure is computed when asked for (a few vectorised operations over the slave nodes).

Cost
----
The box test touches every slave site each substep (a few ns each: u, v, a of the
site); the rest grows with the nodes near the master surface. A flat-nosed steel
cylinder (20 × 40 cells) on a PMMA plate, axisymmetric, 21 nodes in contact: the
pass takes about 90 µs per substep next to the kernel's 0.5 ms at 1.1e4 cells, and
0.5 ms next to 4.7 ms at 1.0e5 cells (all plate nodes slaves).

Examples
--------
>>> import tempfile
>>> import numpy as np
>>> from icrit.model.mesh import rectangle, Mesh
>>> from icrit.model.contact import impact_contact
>>> from icrit.model.problem import Problem
>>> from icrit.model.materials import get_material
>>> from icrit.model.loads import InitialVelocity, Symmetry
>>> from icrit.adapters.numpy_backend import NumpyBackend
>>> flyer, target = rectangle(1e-3, 1e-3, 2, 2, x0=-1e-3), rectangle(3e-3, 1e-3, 6, 2)
>>> n = flyer.n_nodes
>>> groups = {"bottom": np.vstack([flyer.edge_groups["bottom"], target.edge_groups["bottom"] + n]),
...           "top": np.vstack([flyer.edge_groups["top"], target.edge_groups["top"] + n])}
>>> mesh = Mesh(np.vstack([flyer.points, target.points]), np.vstack([flyer.cells, target.cells + n]), "quad",
...             edge_groups=groups, cell_groups={"flyer": np.arange(4), "target": np.arange(4, 16)})
>>> contact = impact_contact(mesh, np.arange(4), np.arange(4, 16), name="flyer")
>>> problem = Problem(mesh, (get_material("pmma-ballistic"),), "plane_strain",
...                   (InitialVelocity((10.0, 0.0), group="flyer"), Symmetry("top", 1), Symmetry("bottom", 1)),
...                   contacts=(contact,))
>>> backend = NumpyBackend(problem, tempfile.mkdtemp())
>>> backend.start(0.5 * backend.critical_dt())
>>> backend.advance(5)
>>> (contact_pass,) = backend.passes()
>>> contact_pass.active_nodes, bool(contact_pass.normal_force > 0)
(3, True)
"""

from __future__ import annotations

import math

import numba
import numpy as np

from icrit.adapters._passes import SubstepPass
from icrit.discrete.dofs import DOF_FREE, DOF_LOADED
from icrit.errors import InputError, StabilityError

#: Most projected Gauss–Seidel sweeps per substep and contact.
MAX_SWEEPS = 200

#: Most frames (linearisations about the corrected prediction) per substep and contact.
MAX_FRAMES = 4

#: Residual gap, relative to the longest master edge, at which the sweeps stop.
GAP_TOLERANCE = 1e-10

#: Slack on the segment coordinate: a node that projects within this fraction beyond an
#: edge's end still meets that edge (so that a node at a vertex meets one of its edges).
_XI_SLACK = 1e-9


# ======================================================================== kernels
@numba.njit(inline="always")
def _grid_cells(x0, y0, x1, y1, bx0, by0, h, gx, gy):
    """Cells ``(ix0, ix1, iy0, iy1)`` (inclusive ranges) of the search grid (origin (bx0, by0),
    cell size h, gx × gy cells) that the box [x0, x1] × [y0, y1] overlaps, clipped to the grid."""
    ix0, ix1 = max(0, int((x0 - bx0) / h)), min(gx - 1, int((x1 - bx0) / h))
    iy0, iy1 = max(0, int((y0 - by0) / h)), min(gy - 1, int((y1 - by0) / h))
    return ix0, ix1, iy0, iy1


@numba.njit(inline="always")
def _project(px, py, x, i, j):
    """The point (px, py) against the master edge from ``x[i]`` to ``x[j]`` (node positions ``x``).

    Returns ``(tx, ty, length, xi, h, xi_clip, dist)``: the edge vector and its length, the
    segment coordinate of the foot of the perpendicular, the signed distance (> 0 on the side of
    the normal (ty, −tx)/length, outside the master body), that coordinate clipped to [0, 1] and
    the distance to the closest point of the edge.
    """
    tx, ty = x[j, 0] - x[i, 0], x[j, 1] - x[i, 1]
    length = math.sqrt(tx * tx + ty * ty)
    rx, ry = px - x[i, 0], py - x[i, 1]
    xi = (rx * tx + ry * ty) / (length * length)
    h = (rx * ty - ry * tx) / length
    xi_clip = min(1.0, max(0.0, xi))
    dx, dy = rx - xi_clip * tx, ry - xi_clip * ty
    return tx, ty, length, xi, h, xi_clip, math.sqrt(dx * dx + dy * dy)


@numba.njit(inline="always")
def _vertex_normal(x, vert, v_in, v_out, live, e_loc):
    """Pseudo-normal of master vertex ``vert`` (node positions ``x``): the sum of the unit normals
    of its live edges, and the length of the longer of them; ``(nx, ny, length)``."""
    nx, ny = 0.0, 0.0
    length = 0.0
    for e2 in (v_in[vert], v_out[vert]):
        if e2 >= 0 and live[e2]:
            i2, j2 = e_loc[e2, 0], e_loc[e2, 1]
            tx, ty = x[j2, 0] - x[i2, 0], x[j2, 1] - x[i2, 1]
            l2 = math.sqrt(tx * tx + ty * ty)
            nx += ty / l2
            ny -= tx / l2
            length = max(length, l2)
    return nx, ny, length


@numba.njit(cache=True)
def _search(dt, u, v, a, mass, s_site, s_X, m_site, m_X, e_loc, v_in, v_out, radius, tolerance):
    """Pairs (slave, edge) whose predicted gap is negative, and the tunnelling check.

    Returns ``(status, info, pair_slave, pair_edge, pair_xi, pair_normal, pair_gap, pair_vertex)``:
    status 0 (fine) or 1 (slave ``info[0]`` at (info[1], info[2]) lies ``info[3]`` behind
    an edge of length ``info[4]``); ``info[5]`` is the deepest current penetration found
    and ``info[6]`` that depth over its edge's length.
    """
    info = np.zeros(7)
    nm = m_site.shape[0]
    ne = e_loc.shape[0]
    ns = s_site.shape[0]
    xc = np.empty((nm, 2))
    xp = np.empty((nm, 2))
    for i in range(nm):
        s = m_site[i]
        for c in range(2):
            d = 2 * s + c
            xc[i, c] = m_X[i, c] + u[d]
            xp[i, c] = xc[i, c] + dt * (v[d] + dt * a[d])
    # Live edges and their swept boxes (current and predicted ends).
    live = np.zeros(ne, dtype=np.bool_)
    ebox = np.empty((ne, 4))
    bx0, by0, bx1, by1 = np.inf, np.inf, -np.inf, -np.inf
    extent = 0.0
    n_live = 0
    for e in range(ne):
        i, j = e_loc[e, 0], e_loc[e, 1]
        if mass[m_site[i]] <= 0.0 or mass[m_site[j]] <= 0.0:
            continue
        live[e] = True
        n_live += 1
        x0 = min(xc[i, 0], xc[j, 0], xp[i, 0], xp[j, 0]) - radius
        x1 = max(xc[i, 0], xc[j, 0], xp[i, 0], xp[j, 0]) + radius
        y0 = min(xc[i, 1], xc[j, 1], xp[i, 1], xp[j, 1]) - radius
        y1 = max(xc[i, 1], xc[j, 1], xp[i, 1], xp[j, 1]) + radius
        ebox[e, 0], ebox[e, 1], ebox[e, 2], ebox[e, 3] = x0, y0, x1, y1
        bx0, by0, bx1, by1 = min(bx0, x0), min(by0, y0), max(bx1, x1), max(by1, y1)
        extent += max(x1 - x0, y1 - y0)
    pair_slave = np.empty(0, dtype=np.int64)
    pair_edge = np.empty(0, dtype=np.int64)
    pair_xi = np.empty(0)
    pair_normal = np.empty((0, 2))
    pair_gap = np.empty(0)
    pair_vertex = np.empty(0, dtype=np.bool_)
    if n_live == 0:
        return 0, info, pair_slave, pair_edge, pair_xi, pair_normal, pair_gap, pair_vertex
    # A uniform grid over the edges' boxes, cells about one box in size, at most ~4 per edge.
    h = extent / n_live
    gx = max(1, int((bx1 - bx0) / h) + 1)
    gy = max(1, int((by1 - by0) / h) + 1)
    while gx * gy > 4 * n_live + 16:
        h *= 1.5
        gx = max(1, int((bx1 - bx0) / h) + 1)
        gy = max(1, int((by1 - by0) / h) + 1)
    start = np.zeros(gx * gy + 1, dtype=np.int64)
    for e in range(ne):
        if live[e]:
            ix0, ix1, iy0, iy1 = _grid_cells(ebox[e, 0], ebox[e, 1], ebox[e, 2], ebox[e, 3], bx0, by0, h, gx, gy)
            for ix in range(ix0, ix1 + 1):
                for iy in range(iy0, iy1 + 1):
                    start[ix * gy + iy + 1] += 1
    for k in range(gx * gy):
        start[k + 1] += start[k]
    fill = start[:-1].copy()
    bucket = np.empty(start[-1], dtype=np.int64)
    for e in range(ne):
        if live[e]:
            ix0, ix1, iy0, iy1 = _grid_cells(ebox[e, 0], ebox[e, 1], ebox[e, 2], ebox[e, 3], bx0, by0, h, gx, gy)
            for ix in range(ix0, ix1 + 1):
                for iy in range(iy0, iy1 + 1):
                    bucket[fill[ix * gy + iy]] = e
                    fill[ix * gy + iy] += 1
    stamp = np.full(ne, -1, dtype=np.int64)
    cap = 16
    pair_slave = np.empty(cap, dtype=np.int64)
    pair_edge = np.empty(cap, dtype=np.int64)
    pair_xi = np.empty(cap)
    pair_normal = np.empty((cap, 2))
    pair_gap = np.empty(cap)
    pair_vertex = np.empty(cap, dtype=np.bool_)
    n_pairs = 0
    for k in range(ns):
        s = s_site[k]
        if mass[s] <= 0.0:
            continue
        pcx = s_X[k, 0] + u[2 * s]
        pcy = s_X[k, 1] + u[2 * s + 1]
        ppx = pcx + dt * (v[2 * s] + dt * a[2 * s])
        ppy = pcy + dt * (v[2 * s + 1] + dt * a[2 * s + 1])
        sx0, sx1 = min(pcx, ppx), max(pcx, ppx)
        sy0, sy1 = min(pcy, ppy), max(pcy, ppy)
        if sx1 < bx0 or sx0 > bx1 or sy1 < by0 or sy0 > by1:
            continue
        ix0, ix1, iy0, iy1 = _grid_cells(sx0, sy0, sx1, sy1, bx0, by0, h, gx, gy)
        best_d = np.inf
        best_e = -1
        best_xi = 0.0
        near_d = np.inf
        near_e = -1
        near_xi = 0.0
        face = -1
        face_t = -1.0
        face_h = -np.inf
        face_depth = np.inf
        face_xi = 0.0
        face_nx = 0.0
        face_ny = 0.0
        at_vertex = False
        for ix in range(ix0, ix1 + 1):
            for iy in range(iy0, iy1 + 1):
                cell = ix * gy + iy
                for q in range(start[cell], start[cell + 1]):
                    e = bucket[q]
                    if stamp[e] == k:
                        continue
                    stamp[e] = k
                    if sx1 < ebox[e, 0] or sx0 > ebox[e, 2] or sy1 < ebox[e, 1] or sy0 > ebox[e, 3]:
                        continue
                    i, j = e_loc[e, 0], e_loc[e, 1]
                    # Current configuration: closest point (tunnelling check) and signed distance.
                    _, _, length, _, h_now, xi_clip, dist = _project(pcx, pcy, xc, i, j)
                    if dist < best_d:
                        best_d, best_e, best_xi = dist, e, xi_clip
                    # Predicted configuration.
                    tx, ty, length_p, xi_p, h_next, xi_clip, dist = _project(ppx, ppy, xp, i, j)
                    if dist < near_d and h_now >= -tolerance * length:
                        near_d, near_e, near_xi = dist, e, xi_clip
                    if h_next >= 0.0 or h_now < -tolerance * length or xi_p < -_XI_SLACK or xi_p > 1.0 + _XI_SLACK:
                        continue
                    # The face crossed last is the one entered through.
                    h_plus = max(h_now, 0.0)
                    t_cross = h_plus / (h_plus - h_next)
                    better = t_cross > face_t or (t_cross == face_t and (
                        h_now > face_h or (h_now == face_h and -h_next < face_depth)))
                    if better:
                        face, face_t, face_h, face_depth = e, t_cross, h_now, -h_next
                        face_xi = xi_clip
                        face_nx, face_ny = ty / length_p, -tx / length_p
        if best_e >= 0 and best_d <= radius:
            # Inside or outside by the closest feature: an edge's normal or a vertex's pseudo-normal.
            i, j = e_loc[best_e, 0], e_loc[best_e, 1]
            if 0.0 < best_xi < 1.0:
                tx, ty = xc[j, 0] - xc[i, 0], xc[j, 1] - xc[i, 1]
                side = (pcx - xc[i, 0]) * ty - (pcy - xc[i, 1]) * tx
                length = math.sqrt(tx * tx + ty * ty)
            else:
                vert = i if best_xi <= 0.0 else j
                nx, ny, length = _vertex_normal(xc, vert, v_in, v_out, live, e_loc)
                side = (pcx - xc[vert, 0]) * nx + (pcy - xc[vert, 1]) * ny
            if side < 0.0 and best_d > info[5]:
                info[5] = best_d
                info[6] = best_d / length
            if side < 0.0 and best_d > tolerance * length:
                info[0], info[1], info[2], info[3], info[4] = k, pcx, pcy, best_d, length
                return (1, info, pair_slave[:0], pair_edge[:0], pair_xi[:0], pair_normal[:0], pair_gap[:0],
                        pair_vertex[:0])
        if face < 0 and near_e >= 0 and (near_xi == 0.0 or near_xi == 1.0):
            # No edge has the predicted position behind it within its span, and the closest
            # feature is a vertex: inside by the vertex's pseudo-normal, the node meets the
            # vertex itself, pushed towards it. This is the wedge behind a concave vertex, and a
            # node on a symmetry plane (or the axis) just beyond the plane end of an edge that
            # tilts away from it (both on the plane: the push is along the plane).
            i, j = e_loc[near_e, 0], e_loc[near_e, 1]
            vert = i if near_xi == 0.0 else j
            nx, ny, _ = _vertex_normal(xp, vert, v_in, v_out, live, e_loc)
            dx, dy = ppx - xp[vert, 0], ppy - xp[vert, 1]
            if dx * nx + dy * ny < 0.0 and near_d > 0.0:
                face, face_xi, face_depth = near_e, near_xi, near_d
                face_nx, face_ny = -dx / near_d, -dy / near_d
                at_vertex = True
        if face >= 0:
            if n_pairs == cap:
                cap *= 2
                pair_slave = _grow_int(pair_slave, cap)
                pair_edge = _grow_int(pair_edge, cap)
                pair_xi = _grow(pair_xi, cap)
                pair_gap = _grow(pair_gap, cap)
                flags = np.empty(cap, dtype=np.bool_)
                flags[:n_pairs] = pair_vertex[:n_pairs]
                pair_vertex = flags
                grown = np.empty((cap, 2))
                grown[:n_pairs] = pair_normal[:n_pairs]
                pair_normal = grown
            pair_slave[n_pairs] = k
            pair_edge[n_pairs] = face
            pair_xi[n_pairs] = face_xi
            pair_normal[n_pairs, 0] = face_nx
            pair_normal[n_pairs, 1] = face_ny
            pair_gap[n_pairs] = -face_depth
            pair_vertex[n_pairs] = at_vertex
            n_pairs += 1
    return (0, info, pair_slave[:n_pairs], pair_edge[:n_pairs], pair_xi[:n_pairs], pair_normal[:n_pairs],
            pair_gap[:n_pairs], pair_vertex[:n_pairs])


@numba.njit(cache=True)
def _grow(x, cap):
    out = np.empty(cap)
    out[:x.shape[0]] = x
    return out


@numba.njit(cache=True)
def _grow_int(x, cap):
    out = np.empty(cap, dtype=np.int64)
    out[:x.shape[0]] = x
    return out


@numba.njit(cache=True)
def _solve(dt, u, v, a, mass, inv_mass, code, local_of_site, s_site, s_X, m_site, m_X, e_loc,
           pair_slave, pair_edge, pair_xi, pair_normal, pair_gap, pair_vertex, max_sweeps, max_frames,
           gap_tol):
    """Projected Gauss–Seidel for the λ >= 0 that close every predicted gap; adds M⁻¹ g to ``a``.

    The constraint of a pair is linearised about a frame (normal n, segment coordinate ξ).
    The first frame is that of the predicted positions without contact forces; since the
    forces move the master nodes, each further solve takes the frame of the corrected
    prediction (at most ``max_frames`` solves, until n changes by < 1e-12), so that the
    forces end up normal to the surface they close on and a node sliding along a
    rotating edge is not pushed along it. Vertex pairs keep their first normal.

    Returns ``(dofs, forces, lam, sweeps, kinetic)``: the dofs that got a force, the force
    m Δa on each, the pair forces, the sweeps taken (all solves) and ½ Δt Σ v·g (the
    kinetic-energy change).
    """
    n_pairs = pair_slave.shape[0]
    sites = np.empty(3 * n_pairs, dtype=np.int64)
    n_local = 0
    p_site = np.empty((n_pairs, 3), dtype=np.int64)
    p_loc = np.full((n_pairs, 3), -1, dtype=np.int64)
    p_coef = np.zeros((n_pairs, 3))
    weight = np.zeros(n_pairs)
    normal = pair_normal.copy()
    xi_of = pair_xi.copy()
    gap0 = pair_gap.copy()
    dt2 = dt * dt
    for p in range(n_pairs):
        e = pair_edge[p]
        p_site[p, 0] = s_site[pair_slave[p]]
        p_site[p, 1] = m_site[e_loc[e, 0]]
        p_site[p, 2] = m_site[e_loc[e, 1]]
        for k in range(3):
            site = p_site[p, k]
            if local_of_site[site] < 0:
                local_of_site[site] = n_local
                sites[n_local] = site
                n_local += 1
    free = np.zeros((n_local, 2))
    base = np.empty((n_local, 2))                # predicted displacement without contact forces
    for loc in range(n_local):
        site = sites[loc]
        for c in range(2):
            d = 2 * site + c
            cd = code[d]
            free[loc, c] = inv_mass[site] if (cd == DOF_FREE or cd == DOF_LOADED) else 0.0
            base[loc, c] = u[d] + dt * (v[d] + dt * a[d])
    force = np.zeros((n_local, 2))
    shift = np.zeros((n_local, 2))               # change of the predicted positions
    lam = np.zeros(n_pairs)
    sweeps = 0
    for frame in range(max_frames):
        if frame > 0:
            # The frame of the corrected prediction: normal and ξ of the moved edge, and the
            # gap of the uncorrected prediction measured in it.
            change = 0.0
            for p in range(n_pairs):
                if pair_vertex[p]:
                    continue
                e = pair_edge[p]
                ls, la, lb = local_of_site[p_site[p, 0]], local_of_site[p_site[p, 1]], local_of_site[p_site[p, 2]]
                ia, ib = e_loc[e, 0], e_loc[e, 1]
                sx = s_X[pair_slave[p], 0] + base[ls, 0]
                sy = s_X[pair_slave[p], 1] + base[ls, 1]
                ax, ay = m_X[ia, 0] + base[la, 0], m_X[ia, 1] + base[la, 1]
                bx, by = m_X[ib, 0] + base[lb, 0], m_X[ib, 1] + base[lb, 1]
                tx = (bx + shift[lb, 0]) - (ax + shift[la, 0])
                ty = (by + shift[lb, 1]) - (ay + shift[la, 1])
                length = math.sqrt(tx * tx + ty * ty)
                nx, ny = ty / length, -tx / length
                xi = ((sx + shift[ls, 0] - ax - shift[la, 0]) * tx + (sy + shift[ls, 1] - ay - shift[la, 1]) * ty) \
                    / (length * length)
                xi = min(1.0, max(0.0, xi))
                change = max(change, abs(nx - normal[p, 0]) + abs(ny - normal[p, 1]))
                normal[p, 0], normal[p, 1], xi_of[p] = nx, ny, xi
                gap0[p] = (sx - (1.0 - xi) * ax - xi * bx) * nx + (sy - (1.0 - xi) * ay - xi * by) * ny
            if change < 1e-12:
                break
            # A fresh solve in the new frames.
            for loc in range(n_local):
                force[loc, 0], force[loc, 1], shift[loc, 0], shift[loc, 1] = 0.0, 0.0, 0.0, 0.0
            lam[:] = 0.0
        for p in range(n_pairs):
            xi = xi_of[p]
            coef = (1.0, -(1.0 - xi), -xi)
            weight[p] = 0.0
            for k in range(3):
                p_loc[p, k] = -1
                p_coef[p, k] = 0.0
            for k in range(3):
                loc = local_of_site[p_site[p, k]]
                # Sites that appear twice in a pair (a rigid master, a tied pair) add their coefficients.
                slot = -1
                for q in range(k):
                    if p_loc[p, q] == loc:
                        slot = q
                if slot >= 0:
                    p_coef[p, slot] += coef[k]
                else:
                    p_loc[p, k] = loc
                    p_coef[p, k] = coef[k]
            nx, ny = normal[p, 0], normal[p, 1]
            for k in range(3):
                loc = p_loc[p, k]
                if loc >= 0:
                    weight[p] += p_coef[p, k] ** 2 * (free[loc, 0] * nx * nx + free[loc, 1] * ny * ny)
            weight[p] *= dt2
        for _sweep in range(max_sweeps):
            sweeps += 1
            worst = 0.0
            for p in range(n_pairs):
                if weight[p] <= 0.0:
                    continue
                nx, ny = normal[p, 0], normal[p, 1]
                gap = gap0[p]
                for k in range(3):
                    loc = p_loc[p, k]
                    if loc >= 0:
                        gap += p_coef[p, k] * (nx * shift[loc, 0] + ny * shift[loc, 1])
                residual = abs(gap) if lam[p] > 0.0 else max(-gap, 0.0)
                worst = max(worst, residual)
                new = max(lam[p] - gap / weight[p], 0.0)
                step = new - lam[p]
                if step != 0.0:
                    lam[p] = new
                    for k in range(3):
                        loc = p_loc[p, k]
                        if loc >= 0:
                            gx, gy = p_coef[p, k] * step * nx, p_coef[p, k] * step * ny
                            force[loc, 0] += gx
                            force[loc, 1] += gy
                            shift[loc, 0] += dt2 * gx * free[loc, 0]
                            shift[loc, 1] += dt2 * gy * free[loc, 1]
            if worst <= gap_tol:
                break
    for p in range(n_pairs):
        pair_normal[p, 0], pair_normal[p, 1] = normal[p, 0], normal[p, 1]
    dofs, forces, kinetic = add_forces(dt, v, a, mass, inv_mass, sites, n_local, free, force, local_of_site)
    return dofs, forces, lam, sweeps, kinetic


@numba.njit(cache=True)
def add_forces(dt, v, a, mass, inv_mass, sites, n_local, free, force, local_of_site):
    """Add the contact forces ``force`` (n_local, dim) of the local sites ``sites[:n_local]`` to the
    accelerations of their free dofs (``free`` > 0) and clear their entries of ``local_of_site``.

    Returns ``(dofs, forces, kinetic)``: the dofs that got a force (``dim site + c``), the force
    m Δa on each and ½ Δt Σ v·g (the kinetic-energy change)."""
    dim = force.shape[1]
    dofs = np.empty(dim * n_local, dtype=np.int64)
    forces = np.empty(dim * n_local)
    n_dofs = 0
    kinetic = 0.0
    for loc in range(n_local):
        site = sites[loc]
        local_of_site[site] = -1
        for c in range(dim):
            if free[loc, c] > 0.0 and force[loc, c] != 0.0:
                d = dim * site + c
                delta = force[loc, c] * inv_mass[site]
                a[d] += delta
                g = mass[site] * delta
                dofs[n_dofs] = d
                forces[n_dofs] = g
                kinetic += 0.5 * dt * v[d] * g
                n_dofs += 1
    return dofs[:n_dofs], forces[:n_dofs], kinetic


# ======================================================================== the pass
class ContactSurface:
    """One :class:`~icrit.model.contact.Contact` in a numpy-backend run, with its read-outs.

    Read-outs describe the force added after the last substep (or re-evaluation).
    """

    def __init__(self, contact, stepper):
        mesh = self._attach(contact, stepper)
        self._analysis = stepper.problem.analysis
        self._thickness = float(stepper.problem.thickness)
        edges = self._off_mirrors(contact.master_edges, stepper)
        master_nodes, e_loc = np.unique(edges, return_inverse=True)
        self._master_nodes = master_nodes
        self._e_loc = np.ascontiguousarray(e_loc.reshape(-1, 2), dtype=np.int64)
        self._m_X = np.ascontiguousarray(mesh.points[master_nodes])
        n_master = len(master_nodes)
        self._v_in = np.full(n_master, -1, dtype=np.int64)
        self._v_out = np.full(n_master, -1, dtype=np.int64)
        self._v_out[self._e_loc[:, 0]] = np.arange(len(self._e_loc))
        self._v_in[self._e_loc[:, 1]] = np.arange(len(self._e_loc))
        lengths = np.hypot(*(self._m_X[self._e_loc[:, 1]] - self._m_X[self._e_loc[:, 0]]).T)
        #: Search radius: the longest master edge (the tunnelling check looks this far).
        self.radius = float(lengths.max())
        self._gap_tol = GAP_TOLERANCE * self.radius
        # Slave cells (all nodes slaves) and, for the contact area, the cells of each node.
        is_slave = np.zeros(mesh.n_nodes, dtype=bool)
        is_slave[contact.slave_nodes] = True
        self._slave_cell = is_slave[mesh.cells].all(axis=1)
        flat = mesh.cells.ravel()
        order = np.argsort(flat, kind="stable")
        self._node_cells = order // mesh.nodes_per_cell
        self._node_cells_start = np.searchsorted(flat[order], np.arange(mesh.n_nodes + 1))
        self._sites_of = None
        self.reset()

    def _attach(self, contact, stepper):
        """Keep ``contact`` and ``stepper`` after checking the contact against the problem's mesh;
        returns that mesh."""
        self.contact = contact
        self._stepper = stepper
        mesh = stepper.problem.mesh
        contact.check_mesh(mesh)
        self._mesh = mesh
        return mesh

    @staticmethod
    def _off_mirrors(edges: np.ndarray, stepper) -> np.ndarray:
        """The master edges without those on a symmetry plane or the axis r = 0.

        There the body continues across by symmetry: such an edge is no surface. Its vertices
        become chain ends, so that a slave node on the same plane (held like the master's) is
        judged against the edge that leaves the plane alone, and meets the vertex, pushed along
        the plane, when it projects just beyond it.
        """
        points = stepper.problem.mesh.points
        held = stepper.held_by_symmetry
        t = points[edges[:, 1]] - points[edges[:, 0]]
        length = np.hypot(t[:, 0], t[:, 1])
        mirror = np.zeros(len(edges), dtype=bool)
        for normal in (0, 1):
            along = np.abs(t[:, normal]) <= 1e-9 * length        # the edge's normal is this component
            mirror |= along & held[edges[:, 0], normal] & held[edges[:, 1], normal]
        if mirror.all():
            raise InputError("contact.master_edges", "only edges on symmetry planes or the axis",
                             "a master surface off its symmetry planes")
        return edges[~mirror]

    def reset(self):
        #: Σλ, the normal force of the last substep, in N (plane runs: for problem.thickness;
        #: axisymmetric runs: per radian).
        self.normal_force = 0.0
        #: Contact force on the slave body (x, y), in N.
        self.force = np.zeros(2)
        #: Slave nodes that carry a force.
        self.active_nodes = 0
        #: Gauss–Seidel sweeps of the last substep.
        self.iterations = 0
        #: Deepest slave node behind the master surface at the current state, in m (the
        #: residual of the linearised constraint; the run stops above ``tolerance`` × edge).
        self.penetration = 0.0
        #: That depth over the length of its master edge.
        self.relative_penetration = 0.0
        self._active = np.zeros(0, dtype=np.int64)
        self._pressure = None

    def rebuild(self, site_of_node: np.ndarray) -> None:
        """Slave points (one per site and position) and master sites for the current ties."""
        # The backend replaces its node→site array when ties change; a rebuild after kills or
        # a change of the active cells keeps it (then nothing here changes).
        if site_of_node is self._sites_of or (self._sites_of is not None
                                             and np.array_equal(site_of_node, self._sites_of)):
            self._sites_of = site_of_node
            return
        self._sites_of = site_of_node
        nodes = self.contact.slave_nodes
        sites = site_of_node[nodes]
        _, first = np.unique(sites, return_index=True)
        rep = nodes[first]
        # Nodes of one site normally coincide (couple sets); a site with nodes in several places
        # (a rigid slave body) keeps one point per place.
        rep_of = np.empty(int(site_of_node.max()) + 1, dtype=np.int64)
        rep_of[site_of_node[rep]] = rep
        pts = self._mesh.points
        same = np.all(pts[nodes] == pts[rep_of[sites]], axis=1)
        if not same.all():
            rows = np.column_stack([sites.astype(float), pts[nodes]])
            _, first = np.unique(rows, axis=0, return_index=True)
            rep = nodes[first]
        self._s_node = rep
        self._s_site = np.ascontiguousarray(site_of_node[rep], dtype=np.int64)
        self._s_X = np.ascontiguousarray(pts[rep])
        self._m_site = np.ascontiguousarray(site_of_node[self._master_nodes], dtype=np.int64)
        self._active = np.zeros(0, dtype=np.int64)
        self._pressure = None

    def record(self, lam, normal, slave, sweeps, depth, ratio) -> None:
        """The read-outs of a substep: pair forces ``lam`` along their unit ``normal`` rows on the
        slave points ``slave``, the sweeps taken and the deepest penetration (and its ratio)."""
        on = lam > 0.0
        self.normal_force = float(lam.sum())
        self.force = (lam[:, None] * normal).sum(axis=0) if lam.size else np.zeros(normal.shape[1])
        self.active_nodes = int(np.count_nonzero(on))
        self.iterations = int(sweeps)
        self.penetration = float(depth)
        self.relative_penetration = float(ratio)
        self._active = slave[on]
        self._pressure = None

    def active_node_ids(self) -> np.ndarray:
        """Mesh nodes (one per site) of the slave points that carry a force."""
        return self._s_node[self._active]

    @property
    def pressure(self) -> float:
        """Normal force over the contact area of the last substep, in Pa (NaN without contact area)."""
        if self._pressure is None:
            area = self._area()
            self._pressure = self.normal_force / area if area > 0 else math.nan
        return self._pressure

    def contact_area(self) -> float:
        """Area of the slave surface edges whose two ends carry a force: m² (length × thickness)
        in plane runs, ∫ r ds in axisymmetric runs (m², per radian)."""
        return self._area()

    def _area(self) -> float:
        stepper = self._stepper
        if self._active.size == 0:
            return 0.0
        site = stepper.site_of_node
        active = np.zeros(stepper.n_sites, dtype=bool)
        active[self._s_site[self._active]] = True
        nodes = self.contact.slave_nodes
        nodes = nodes[active[site[nodes]]]
        # The cells of those nodes, gathered from the node → cells lists in one go.
        first_cell, count = self._node_cells_start[nodes], np.diff(self._node_cells_start)[nodes]
        offset = np.repeat(first_cell - np.cumsum(count) + count, count)
        cells = np.unique(self._node_cells[offset + np.arange(count.sum())])
        cells = cells[self._slave_cell[cells] & stepper.alive[cells]]
        if cells.size == 0:
            return 0.0
        conn = self._mesh.cells[cells]
        first, second = conn.ravel(), np.roll(conn, -1, axis=1).ravel()
        sa, sb = site[first], site[second]
        key = np.column_stack([np.minimum(sa, sb), np.maximum(sa, sb)])
        _, inverse, counts = np.unique(key, axis=0, return_inverse=True, return_counts=True)
        outer = (counts[inverse.reshape(-1)] == 1) & active[sa] & active[sb] & (sa != sb)
        if not outer.any():
            return 0.0
        u = stepper.u.reshape(-1, 2).astype(float)
        xa = self._mesh.points[first[outer]] + u[sa[outer]]
        xb = self._mesh.points[second[outer]] + u[sb[outer]]
        length = np.hypot(*(xb - xa).T)
        if self._analysis == "axisymmetric":
            return float(np.sum(length * 0.5 * (xa[:, 0] + xb[:, 0])))
        return float(np.sum(length)) * self._thickness


class ContactPass(SubstepPass):
    """Kinematic node-to-segment contact for every :class:`~icrit.model.contact.Contact` of the problem.

    Parameters
    ----------
    stepper : icrit.adapters._passes.StepperState
        The backend's state.
    contacts : tuple of icrit.model.contact.Contact
    """

    #: The pass reads and pushes only the sites of its contacts: a site at rest in a dormant
    #: cell predicts its own position, and a push starts its cells (the backend's stray check).
    supports_dormant_cells = True

    def __init__(self, stepper, contacts):
        super().__init__(stepper)
        names = [c.name for c in contacts if self._surface_type(c) is not None]
        if len(set(names)) != len(names):
            raise InputError("problem.contacts", names, "contacts with distinct names")
        #: The contacts of the run, each with its read-outs.
        self.surfaces = tuple(self._surface_type(c)(c, stepper) for c in contacts)
        self._local_of_site = np.zeros(0, dtype=np.int64)
        self._prev_dofs = np.zeros(0, dtype=np.int64)
        self._prev_forces = np.zeros(0)
        self.rebuild()

    @staticmethod
    def _surface_type(contact):
        """The surface class that runs ``contact``; refuses a contact of another kind."""
        from icrit.model.contact import Contact

        if not isinstance(contact, Contact):
            raise InputError("problem.contacts", type(contact).__name__, "a tuple of icrit.model.contact.Contact")
        return ContactSurface

    # ------------------------------------------------------------ read-outs
    def surface(self, name: str) -> ContactSurface:
        """The read-outs of the contact called ``name``."""
        for s in self.surfaces:
            if s.contact.name == name:
                return s
        from icrit.errors import UnknownNameError
        raise UnknownNameError("contact", name, [s.contact.name for s in self.surfaces])

    @property
    def normal_force(self) -> float:
        """Σλ over all contacts after the last substep, in N (plane: for problem.thickness; per radian
        if axisymmetric)."""
        return float(sum(s.normal_force for s in self.surfaces))

    @property
    def active_nodes(self) -> int:
        """Slave nodes that carry a contact force, over all contacts."""
        return int(sum(s.active_nodes for s in self.surfaces))

    @property
    def pressure(self) -> float:
        """Total normal force over the total contact area, in Pa (NaN without contact area)."""
        area = sum(s.contact_area() for s in self.surfaces)
        return self.normal_force / area if area > 0 else math.nan

    # ------------------------------------------------------------ SubstepPass
    def reset(self) -> None:
        super().reset()
        self._prev_dofs = np.zeros(0, dtype=np.int64)
        self._prev_forces = np.zeros(0)
        for s in self.surfaces:
            s.reset()

    def rebuild(self) -> None:
        site = self.stepper.site_of_node
        n_sites = self.stepper.n_sites
        if len(self._local_of_site) != n_sites:
            self._local_of_site = np.full(n_sites, -1, dtype=np.int64)
        for s in self.surfaces:
            s.rebuild(site)

    def apply(self, advanced: bool) -> None:
        stepper = self.stepper
        dt = stepper.dt
        v = stepper.v
        work = 0.0
        if advanced and self._prev_dofs.size:
            # First half of the trapezoid, with the forces of the previous state; at loaded dofs
            # the kernel booked it as work of the loads: take it back out of the external work.
            half = 0.5 * dt * self._prev_forces * v[self._prev_dofs].astype(float)
            work += float(half.sum())
            loaded = stepper.dof_code[self._prev_dofs] == DOF_LOADED
            if loaded.any():
                stepper.add_external_work(-float(half[loaded].sum()))
        all_dofs, all_forces = [], []
        kinetic = 0.0
        for surface in self.surfaces:
            dofs, forces, kin = self._apply_one(surface, advanced)
            all_dofs.append(dofs)
            all_forces.append(forces)
            kinetic += kin
        stepper.add_kinetic(kinetic)
        if advanced:
            # Second half: ½ Δt v·g_{n+1}, the same sum as the kinetic change.
            self.dissipated -= work + kinetic
        self._prev_dofs = np.concatenate(all_dofs) if len(all_dofs) != 1 else all_dofs[0]
        self._prev_forces = np.concatenate(all_forces) if len(all_forces) != 1 else all_forces[0]

    def _apply_one(self, surface: ContactSurface, advanced: bool):
        stepper = self.stepper
        contact = surface.contact
        status, info, p_slave, p_edge, p_xi, p_normal, p_gap, p_vertex = _search(
            stepper.dt, stepper.u, stepper.v, stepper.a, stepper.site_mass, surface._s_site, surface._s_X,
            surface._m_site, surface._m_X, surface._e_loc, surface._v_in, surface._v_out, surface.radius,
            contact.tolerance)
        if status:
            self._refuse(surface, int(info[0]), info[1:3], info[3], info[4], advanced,
                         " (see icrit.model.contact.check_no_overlap)")
        dofs, forces, lam, sweeps, kinetic = _solve(
            stepper.dt, stepper.u, stepper.v, stepper.a, stepper.site_mass, stepper.inverse_mass, stepper.dof_code,
            self._local_of_site, surface._s_site, surface._s_X, surface._m_site, surface._m_X, surface._e_loc,
            p_slave, p_edge, p_xi, p_normal, p_gap, p_vertex, MAX_SWEEPS, MAX_FRAMES, surface._gap_tol)
        surface.record(lam, p_normal, p_slave, sweeps, info[5], info[6])
        return dofs, forces, float(kinetic)

    def _refuse(self, surface, k: int, position, depth: float, length: float, advanced: bool, hint: str = ""):
        """Stop the run on slave point ``k`` of ``surface`` found ``depth`` behind the master surface at
        ``position``: an InputError at t = 0 (the bodies overlap), a StabilityError later."""
        stepper = self.stepper
        contact = surface.contact
        node = int(surface._s_node[k])
        at = ", ".join(f"{float(x):.6g}" for x in position)
        where = (f"contact {contact.name!r}: slave node {node} at ({at}) m lies "
                 f"{depth:.3g} m behind the master surface (more than {contact.tolerance:g} of the "
                 f"{length:.3g} m edge) at t = {stepper.time:.6g} s")
        if stepper.step_index == 0 and not advanced:
            raise InputError(f"contact {contact.name!r}", f"slave node {node} inside the master body at t = 0",
                             f"bodies that touch at most at t = 0{hint}")
        raise StabilityError(
            f"{where}: it passed through unnoticed (a pair that no force can separate, both sides held; "
            f"or corrections that did not converge within {MAX_SWEEPS} sweeps at dt = {stepper.dt:.6g} s); "
            "restore a checkpoint, free one side of the pair or use a smaller time.dt")

    def state(self):
        return (self.dissipated, self._prev_dofs.copy(), self._prev_forces.copy(),
                [(s.normal_force, s.force.copy(), s.active_nodes, s.iterations, s._active.copy(),
                  s.penetration, s.relative_penetration) for s in self.surfaces])

    def set_state(self, state) -> None:
        self.dissipated, dofs, forces, readouts = state
        self._prev_dofs, self._prev_forces = dofs.copy(), forces.copy()
        for s, (force, vec, active, sweeps, which, depth, ratio) in zip(self.surfaces, readouts, strict=True):
            s.normal_force, s.force, s.active_nodes, s.iterations = force, vec.copy(), active, sweeps
            s._active = which.copy()
            s.penetration, s.relative_penetration = depth, ratio
            s._pressure = None


# ======================================================================== other backends
class ContactSites:
    """The state of only the sites the contacts touch, as a :class:`ContactPass` reads it.

    A backend whose state lives in a solver process (FreeFEM) runs the same pass as the numpy
    backend on this view instead of its whole state: the sites of the contacts' nodes (slaves
    and master surfaces) numbered 0..k-1, their u, v, a, masses and dof codes copied in by
    :meth:`load` after each kernel pass; the pass then changes :attr:`a` in place, and
    :meth:`corrections` gives the backend's dofs whose acceleration changed and their new
    values, to be sent back before the next substep. The pass reads and writes nothing else
    (its search, forces and read-outs touch only the sites of its contacts), so the forces,
    read-outs and energy terms are those the numpy backend would compute from the same state.

    Energy bookkeeping: the pass's kinetic change (½ Δt v·g) and its correction of the external
    work at loaded dofs (see the module notes) are summed in :attr:`kinetic_added` and
    :attr:`external_added` for the backend to book as it books its energies (a backend that
    recomputes its leapfrog kinetic energy from the corrected a ignores the first).

    Parameters
    ----------
    problem : icrit.model.problem.Problem
        The problem of the run (its mesh, analysis, thickness and ``contacts``).
    held_by_symmetry : numpy.ndarray of bool, shape (n_nodes, 2)
        Node dofs held by a symmetry plane or the axis r = 0 (the master edges on them are no surface).

    Examples
    --------
    Every node its own site; the top of the lower square moves up into the upper one at
    1 m/s and gets pushed back, given as the backend's dofs and their new accelerations:

    >>> import numpy as np
    >>> from icrit.model.mesh import rectangle, Mesh
    >>> from icrit.model.contact import impact_contact
    >>> from icrit.model.problem import Problem
    >>> from icrit.model.materials import get_material
    >>> upper, lower = rectangle(1.0, 1.0, 1, 1, y0=1.0), rectangle(1.0, 1.0, 1, 1)
    >>> mesh = Mesh(np.vstack([upper.points, lower.points]), np.vstack([upper.cells, lower.cells + 4]), "quad")
    >>> problem = Problem(mesh, (get_material("steel"),), "plane_strain", contacts=(impact_contact(mesh, [0], [1]),))
    >>> sites = ContactSites(problem, np.zeros((8, 2), dtype=bool))
    >>> sites.renumber(np.arange(8))
    True
    >>> contact = ContactPass(sites, problem.contacts)
    >>> zero, up = np.zeros(16), np.zeros(16)
    >>> up[[11, 15]] = 1.0                               # u_y of nodes 5 and 7, the lower square's top
    >>> sites.load(1e-3, 1, 1e-3, zero[sites.dofs], up[sites.dofs], zero[sites.dofs], np.ones(sites.n_sites),
    ...            np.full(len(sites.dofs), -1, dtype=np.int32), np.ones(2, dtype=bool))
    >>> contact.apply(advanced=True)
    >>> dofs, a = sites.corrections()
    >>> dofs.tolist(), np.sign(a).tolist()            # u_y of the upper square's bottom up, the lower's top down
    ([1, 5, 11, 15], [1.0, 1.0, -1.0, -1.0])
    """

    def __init__(self, problem, held_by_symmetry) -> None:
        contacts = problem.contacts
        if not contacts:
            raise InputError("problem.contacts", "none", "at least one contact for ContactSites")
        self._problem = problem
        self._held = np.asarray(held_by_symmetry, dtype=bool).copy()
        #: Mesh nodes of the contacts: slaves and the nodes of the master surfaces.
        self.nodes = np.unique(np.concatenate([np.concatenate([c.slave_nodes, np.asarray(c.master_edges).ravel()])
                                               for c in contacts]))
        self._tie: np.ndarray | None = None
        #: The backend's site of each local site, (k,) int64.
        self.sites = np.zeros(0, dtype=np.int64)
        #: The backend's site dofs of the local dofs, (2k,) int64 (2 site + component).
        self.dofs = np.zeros(0, dtype=np.int64)
        #: Local site of each mesh node, (n_nodes,) int64; -1 for a node whose site holds no contact node.
        self.site_of_node = np.full(problem.mesh.n_nodes, -1, dtype=np.int64)
        self.dt: float | None = None
        self.step_index = 0
        self.time = 0.0
        self.u = self.v = self.a = self._a_in = np.zeros(0)
        self.site_mass = self.inverse_mass = np.zeros(0)
        self.dof_code = np.zeros(0, dtype=np.int32)
        self.alive = np.ones(problem.mesh.n_cells, dtype=bool)
        #: Sums of what the pass booked through :meth:`add_kinetic` and :meth:`add_external_work`.
        self.kinetic_added = 0.0
        self.external_added = 0.0

    @property
    def problem(self):
        return self._problem

    @property
    def held_by_symmetry(self) -> np.ndarray:
        return self._held

    @property
    def n_sites(self) -> int:
        return len(self.sites)

    def renumber(self, site_of_node) -> bool:
        """Number the sites of the contact nodes for the backend's node → site map ``site_of_node``;
        True if the numbering changed (then call the pass's ``rebuild()``)."""
        tie = np.asarray(site_of_node, dtype=np.int64)
        if self._tie is not None and np.array_equal(tie, self._tie):
            return False
        self._tie = tie.copy()
        self.sites = np.unique(tie[self.nodes])
        k = len(self.sites)
        where = np.minimum(np.searchsorted(self.sites, tie), max(k - 1, 0))
        hit = self.sites[where] == tie
        # A new array (never changed in place): the surfaces recognise a change of the ties by it.
        self.site_of_node = np.where(hit, where, -1).astype(np.int64)
        self.dofs = (2 * self.sites[:, None] + np.arange(2)).ravel()
        return True

    def load(self, dt, step_index, time, u, v, a, mass, code, alive) -> None:
        """The backend's state at the local sites: u, v, a and dof codes at :attr:`dofs` (2k,),
        the site masses at :attr:`sites` (k,), the alive flags of the mesh cells."""
        self.dt, self.step_index, self.time = float(dt), int(step_index), float(time)
        self.u = np.array(u, dtype=np.float64)
        self.v = np.array(v, dtype=np.float64)
        self._a_in = np.array(a, dtype=np.float64)
        self.a = self._a_in.copy()
        self.site_mass = np.array(mass, dtype=np.float64)
        self.inverse_mass = np.divide(1.0, self.site_mass, out=np.zeros(len(self.site_mass)),
                                      where=self.site_mass > 0)
        self.dof_code = np.asarray(code, dtype=np.int32)
        self.alive = np.asarray(alive, dtype=bool)
        self.kinetic_added = 0.0
        self.external_added = 0.0

    def corrections(self) -> tuple[np.ndarray, np.ndarray]:
        """The backend's dofs whose acceleration the pass changed since :meth:`load`, and their new
        values (not the increments: the backend then holds exactly the a the pass computed)."""
        changed = np.flatnonzero(self.a != self._a_in)
        return self.dofs[changed], self.a[changed]

    def add_kinetic(self, delta: float) -> None:
        self.kinetic_added += delta

    def add_external_work(self, delta: float) -> None:
        self.external_added += delta
