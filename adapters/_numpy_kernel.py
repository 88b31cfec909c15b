"""The numba kernels of the numpy backend (:mod:`icrit.adapters.numpy_backend`): a substep as
one pass over the cells, and the matrix-free stiffness product of the stability limit.

Degrees of freedom live on *sites*, two per site on plane meshes and three on solid ones,
interleaved (x0, y0, [z0,] x1, ...). A cell
gathers the displacements of its sites (``cell_sites[e]``) and scatters its forces to them;
the cells of one kind (``ke_id``: same shape, material and, in axisymmetric runs, radius) share
one row of ``table``, whose ``table[k, j, :nd]`` is column j of the element stiffness and
``table[k, j, nd + c]`` entry (c, j) of the centroid stress operator (solid rows padded with
zeros to a multiple of 8 entries).

Time stepping (central differences, lumped mass M, step Δt)::

    v_{n+½} = v_{n-½} + Δt a_n,        u_{n+1} = u_n + Δt v_{n+½},
    a_{n+1} = M⁻¹ (f_ext(t_{n+1}) − f_int(u_{n+1}))

One substep is a single pass over the cells of ``order`` (ascending): a site's velocity and
displacement are updated when the first cell that uses it is reached (bit ``node`` of
``first[e]``), and its new acceleration is computed after the last cell that uses it has
added its internal force (bit ``node`` of ``last[e]``; both masks from
:func:`icrit.adapters._numpy_dormant.touch_masks`). The pass also yields the centroid
stresses of the watched cells and the energies, so the fracture criterion can read stresses
every substep at no extra cost.

Each dof carries a code (:mod:`icrit.discrete.dofs`): free, loaded (its load's work is
booked), fixed, or the number (>= 0) of the prescribed-motion group that drives it, whose
kind (``group_kind``) is :data:`icrit.discrete.loading.VELOCITY` or
:data:`~icrit.discrete.loading.DISPLACEMENT`. The energies of the new state go to ``acc``:
the leapfrog kinetic energy and the strain energy of the substep, and the external work
summed over the substeps (their definitions are in the notes of
:mod:`icrit.adapters.numpy_backend`). The same pass checks the growth of the strain energy
against ``growth_cap`` (the notes' "Stability check"), at no extra cost.
"""

from __future__ import annotations

import contextlib

import numba
import numba.core.config
import numpy as np

from icrit.discrete.dofs import DOF_FIXED, DOF_FREE, DOF_LOADED
from icrit.discrete.loading import DISPLACEMENT


# ======================================================================== kernels
# The two ends of a site's part in a pass, inlined into the kernel (compiled with its flags).
@numba.njit(inline="always")
def _move_site(s, dim, update, step, dt, u, v, a, f, mass, code, group_kind, v_target, u_target, work):
    """First use of site ``s`` (``dim`` dofs) in a pass: its dofs move to the new state (when
    ``update``) and their internal force is cleared; returns ``work`` plus the work booked at
    loaded and prescribed dofs."""
    for c in range(dim):
        d = dim * s + c
        if update:
            cd = code[d]
            if cd == DOF_FREE:
                vn = v[d] + dt * a[d]
                v[d] = vn
                u[d] += dt * vn
            elif cd == DOF_LOADED:
                vn = v[d] + dt * a[d]
                work += (mass[s] * a[d] + f[d]) * (dt * vn)
                v[d] = vn
                u[d] += dt * vn
            elif cd >= 0:
                vn = v_target[step, cd]
                work += (mass[s] * a[d] + f[d]) * (dt * vn)
                v[d] = vn
                if group_kind[cd] == DISPLACEMENT:
                    u[d] = u_target[step, cd]
                else:
                    u[d] += dt * vn
        f[d] = 0.0
    return work


@numba.njit(inline="always")
def _finish_site(s, dim, update, step, dt, v, a, f, fext, mass, inv_mass, code, v_target, kinetic, work):
    """Last use of site ``s`` (``dim`` dofs) in a pass (its internal force is complete): the new
    accelerations of its dofs; returns ``kinetic`` and ``work`` with the site's terms added."""
    for c in range(dim):
        d = dim * s + c
        cd = code[d]
        vh = v[d]
        if cd == DOF_FREE:
            ad = -f[d] * inv_mass[s]
        elif cd == DOF_LOADED:
            ad = (fext[d] - f[d]) * inv_mass[s]
        elif cd == DOF_FIXED:
            ad = 0.0
        else:
            ad = (v_target[step + 1, cd] - vh) / dt
        a[d] = ad
        kinetic += mass[s] * vh * (vh + dt * ad)
        if update and (cd == DOF_LOADED or cd >= 0):
            work += (mass[s] * ad + f[d]) * (dt * vh)
    return kinetic, work


@numba.njit(inline="always")
def _add_force(f, ghost_f, chunk, ghost_slot, shared, s, gx, gy):
    """Add a cell's force (gx, gy) on site ``s``: to ``f``, or (``shared``: a site other chunks
    use too) to the site's entries in row ``chunk`` of ``ghost_f``."""
    if shared:
        j = 2 * ghost_slot[s]
        ghost_f[chunk, j] += gx
        ghost_f[chunk, j + 1] += gy
    else:
        f[2 * s] += gx
        f[2 * s + 1] += gy


# The element product in scalars. Written out per cell shape, the displacements and forces of a
# cell are local values that LLVM keeps in registers (and, with SLP vectorisation, packs into
# vectors); in small arrays it had to store and reload them around every product term, since it
# cannot tell such an array from the element table it reads. Each entry is summed in the order
# of the dofs, as the column loop summed it.
#
# Each sum starts from a zero of the precision it is kept in and adds one product at a time, as
# the loop did: every addition has a single product to fuse (fastmath "contract"), so the fused
# multiply-adds are the loop's, and the results its, bit for bit.
@numba.njit(inline="always")
def _dot8(zero, t, c, u0, u1, u2, u3, u4, u5, u6, u7):
    """zero + Σ_j t[j, c] u_j over the 8 dofs of a quadrilateral, in the order of j."""
    return (zero + t[0, c] * u0 + t[1, c] * u1 + t[2, c] * u2 + t[3, c] * u3
            + t[4, c] * u4 + t[5, c] * u5 + t[6, c] * u6 + t[7, c] * u7)


@numba.njit(inline="always")
def _dot6(zero, t, c, u0, u1, u2, u3, u4, u5):
    """zero + Σ_j t[j, c] u_j over the 6 dofs of a triangle, in the order of j."""
    return zero + t[0, c] * u0 + t[1, c] * u1 + t[2, c] * u2 + t[3, c] * u3 + t[4, c] * u4 + t[5, c] * u5


@numba.njit(cache=True, error_model="numpy", fastmath={"contract"})
def _plane_chunk(t, step, update, dt, nodes, order, bounds, cell_sites, ke_id, table, first, last, ghost, ghost_slot,
                 ghost_f, parts, watch_slot, watch_comp, stress_out, u, v, a, f, mass, inv_mass, code, fext,
                 group_kind, v_target, u_target):
    """Chunk t of one pass over plane cells (two dofs per site; the cells
    ``order[bounds[t]:bounds[t + 1]]``): its sites move at their first use and finish at their
    last, its cells add their forces and write their watched stresses, and its energy sums go to
    ``parts[t]``. The element product in scalars.

    ``nodes`` is a tuple of as many entries as a cell has nodes: its length is part of its type,
    so the nodes per cell are a compile-time constant (unrolled loops) without a closure, which
    numba's disk cache could not key (it pickles closure cells, and a compiled function pickles
    differently in every process). ``ghost`` is None in serial runs: that branch is then
    compiled out.

    A function of its own rather than the body of the parallel loop: numba compiles it as
    it compiles a serial kernel (the same loop as the body of a parallel loop ran 1.7x
    slower on one thread, measured), and the serial and threaded kernels share it.
    """
    dim = 2
    nen = len(nodes)
    nd = 2 * nen
    n_watch_comp = watch_comp.shape[0]
    zero = np.zeros(1, u.dtype)[0]
    kinetic_t = 0.0
    work_t = 0.0
    lane0 = lane1 = lane2 = lane3 = lane4 = lane5 = lane6 = lane7 = 0.0
    for idx in range(bounds[t], bounds[t + 1]):
        e = order[idx]
        k = ke_id[e]
        mask = first[e]
        if mask != 0:
            # First use of these sites in this pass: move them to the new state.
            for node in range(nen):
                if (mask >> node) & 1:
                    work_t = _move_site(cell_sites[e, node], dim, update, step, dt, u, v, a, f, mass,
                                        code, group_kind, v_target, u_target, work_t)
        tk = table[k]
        s0 = cell_sites[e, 0]
        s1 = cell_sites[e, 1]
        s2 = cell_sites[e, 2]
        s3 = cell_sites[e, nen - 1]
        u0, u1, u2, u3, u4, u5 = (u[2 * s0], u[2 * s0 + 1], u[2 * s1], u[2 * s1 + 1],
                                  u[2 * s2], u[2 * s2 + 1])
        u6 = u7 = zero
        if nen == 4:
            u6, u7 = u[2 * s3], u[2 * s3 + 1]
            # f_e = K_e u_e, entry by entry.
            g0 = _dot8(zero, tk, 0, u0, u1, u2, u3, u4, u5, u6, u7)
            g1 = _dot8(zero, tk, 1, u0, u1, u2, u3, u4, u5, u6, u7)
            g2 = _dot8(zero, tk, 2, u0, u1, u2, u3, u4, u5, u6, u7)
            g3 = _dot8(zero, tk, 3, u0, u1, u2, u3, u4, u5, u6, u7)
            g4 = _dot8(zero, tk, 4, u0, u1, u2, u3, u4, u5, u6, u7)
            g5 = _dot8(zero, tk, 5, u0, u1, u2, u3, u4, u5, u6, u7)
            g6 = _dot8(zero, tk, 6, u0, u1, u2, u3, u4, u5, u6, u7)
            g7 = _dot8(zero, tk, 7, u0, u1, u2, u3, u4, u5, u6, u7)
        else:
            g0 = _dot6(zero, tk, 0, u0, u1, u2, u3, u4, u5)
            g1 = _dot6(zero, tk, 1, u0, u1, u2, u3, u4, u5)
            g2 = _dot6(zero, tk, 2, u0, u1, u2, u3, u4, u5)
            g3 = _dot6(zero, tk, 3, u0, u1, u2, u3, u4, u5)
            g4 = _dot6(zero, tk, 4, u0, u1, u2, u3, u4, u5)
            g5 = _dot6(zero, tk, 5, u0, u1, u2, u3, u4, u5)
            g6 = g7 = zero
        # Per-lane partial sums keep the energy sum off the critical path.
        lane0 += u0 * g0
        lane1 += u1 * g1
        lane2 += u2 * g2
        lane3 += u3 * g3
        lane4 += u4 * g4
        lane5 += u5 * g5
        if nen == 4:
            lane6 += u6 * g6
            lane7 += u7 * g7
        if ghost is not None and ghost[e] != 0:
            # A site other chunks share takes this chunk's force in its own row.
            gmask = ghost[e]
            _add_force(f, ghost_f, t, ghost_slot, (gmask >> 0) & 1, s0, g0, g1)
            _add_force(f, ghost_f, t, ghost_slot, (gmask >> 1) & 1, s1, g2, g3)
            _add_force(f, ghost_f, t, ghost_slot, (gmask >> 2) & 1, s2, g4, g5)
            if nen == 4:
                _add_force(f, ghost_f, t, ghost_slot, (gmask >> 3) & 1, s3, g6, g7)
        else:
            f[2 * s0] += g0
            f[2 * s0 + 1] += g1
            f[2 * s1] += g2
            f[2 * s1 + 1] += g3
            f[2 * s2] += g4
            f[2 * s2 + 1] += g5
            if nen == 4:
                f[2 * s3] += g6
                f[2 * s3 + 1] += g7
        slot = watch_slot[e]
        if slot >= 0:
            for ci in range(n_watch_comp):
                column = nd + watch_comp[ci]
                if nen == 4:
                    stress_out[slot, ci] = _dot8(0.0, tk, column, u0, u1, u2, u3, u4, u5, u6, u7)
                else:
                    stress_out[slot, ci] = _dot6(0.0, tk, column, u0, u1, u2, u3, u4, u5)
        mask = last[e]
        if mask != 0:
            # Last use of these sites: their internal force is complete.
            for node in range(nen):
                if (mask >> node) & 1:
                    kinetic_t, work_t = _finish_site(cell_sites[e, node], dim, update, step, dt, v, a, f,
                                                     fext, mass, inv_mass, code, v_target,
                                                     kinetic_t, work_t)
    parts[t, 0] = kinetic_t
    parts[t, 1] = work_t
    parts[t, 2] = lane0
    parts[t, 3] = lane1
    parts[t, 4] = lane2
    parts[t, 5] = lane3
    parts[t, 6] = lane4
    parts[t, 7] = lane5
    parts[t, 8] = lane6
    parts[t, 9] = lane7


# The product of a solid cell, as the plane one, in scalars: one accumulator per entry of a table
# row (forces, then stresses, padded to a multiple of 8), so that the SLP vectoriser packs them
# into vector registers. A loop over a small array of accumulators was ~3x slower (measured in the
# kernel: 280-325 against 100-110 ns per hexahedron): LLVM keeps the array in memory, since it
# cannot tell it from the table.
@numba.njit(inline="always")
def _columns32(tk, u_cell, g, nd):
    """g[:32] = Σ_j tk[j, :32] u_cell[j] over the nd dofs, each entry summed in the order of j."""
    a0 = a1 = a2 = a3 = a4 = a5 = a6 = a7 = 0.0
    a8 = a9 = a10 = a11 = a12 = a13 = a14 = a15 = 0.0
    a16 = a17 = a18 = a19 = a20 = a21 = a22 = a23 = 0.0
    a24 = a25 = a26 = a27 = a28 = a29 = a30 = a31 = 0.0
    for j in range(nd):
        uj = u_cell[j]
        t = tk[j]
        a0 += t[0] * uj
        a1 += t[1] * uj
        a2 += t[2] * uj
        a3 += t[3] * uj
        a4 += t[4] * uj
        a5 += t[5] * uj
        a6 += t[6] * uj
        a7 += t[7] * uj
        a8 += t[8] * uj
        a9 += t[9] * uj
        a10 += t[10] * uj
        a11 += t[11] * uj
        a12 += t[12] * uj
        a13 += t[13] * uj
        a14 += t[14] * uj
        a15 += t[15] * uj
        a16 += t[16] * uj
        a17 += t[17] * uj
        a18 += t[18] * uj
        a19 += t[19] * uj
        a20 += t[20] * uj
        a21 += t[21] * uj
        a22 += t[22] * uj
        a23 += t[23] * uj
        a24 += t[24] * uj
        a25 += t[25] * uj
        a26 += t[26] * uj
        a27 += t[27] * uj
        a28 += t[28] * uj
        a29 += t[29] * uj
        a30 += t[30] * uj
        a31 += t[31] * uj
    g[0] = a0
    g[1] = a1
    g[2] = a2
    g[3] = a3
    g[4] = a4
    g[5] = a5
    g[6] = a6
    g[7] = a7
    g[8] = a8
    g[9] = a9
    g[10] = a10
    g[11] = a11
    g[12] = a12
    g[13] = a13
    g[14] = a14
    g[15] = a15
    g[16] = a16
    g[17] = a17
    g[18] = a18
    g[19] = a19
    g[20] = a20
    g[21] = a21
    g[22] = a22
    g[23] = a23
    g[24] = a24
    g[25] = a25
    g[26] = a26
    g[27] = a27
    g[28] = a28
    g[29] = a29
    g[30] = a30
    g[31] = a31


@numba.njit(inline="always")
def _columns24(tk, u_cell, g, nd):
    """g[:24] = Σ_j tk[j, :24] u_cell[j] over the nd dofs, each entry summed in the order of j."""
    a0 = a1 = a2 = a3 = a4 = a5 = a6 = a7 = 0.0
    a8 = a9 = a10 = a11 = a12 = a13 = a14 = a15 = 0.0
    a16 = a17 = a18 = a19 = a20 = a21 = a22 = a23 = 0.0
    for j in range(nd):
        uj = u_cell[j]
        t = tk[j]
        a0 += t[0] * uj
        a1 += t[1] * uj
        a2 += t[2] * uj
        a3 += t[3] * uj
        a4 += t[4] * uj
        a5 += t[5] * uj
        a6 += t[6] * uj
        a7 += t[7] * uj
        a8 += t[8] * uj
        a9 += t[9] * uj
        a10 += t[10] * uj
        a11 += t[11] * uj
        a12 += t[12] * uj
        a13 += t[13] * uj
        a14 += t[14] * uj
        a15 += t[15] * uj
        a16 += t[16] * uj
        a17 += t[17] * uj
        a18 += t[18] * uj
        a19 += t[19] * uj
        a20 += t[20] * uj
        a21 += t[21] * uj
        a22 += t[22] * uj
        a23 += t[23] * uj
    g[0] = a0
    g[1] = a1
    g[2] = a2
    g[3] = a3
    g[4] = a4
    g[5] = a5
    g[6] = a6
    g[7] = a7
    g[8] = a8
    g[9] = a9
    g[10] = a10
    g[11] = a11
    g[12] = a12
    g[13] = a13
    g[14] = a14
    g[15] = a15
    g[16] = a16
    g[17] = a17
    g[18] = a18
    g[19] = a19
    g[20] = a20
    g[21] = a21
    g[22] = a22
    g[23] = a23


@numba.njit(cache=True, error_model="numpy", fastmath={"contract"})
def _solid_chunk(t, step, update, dt, nodes, order, bounds, cell_sites, ke_id, table, first, last, ghost, ghost_slot,
                 ghost_f, parts, watch_slot, watch_comp, stress_out, u, v, a, f, mass, inv_mass, code, fext,
                 group_kind, v_target, u_target):
    """:func:`_plane_chunk` on solid cells (three dofs per site: hexahedra, tetrahedra).

    A row of the table holds a column of K_e and of the stress operator (``table[k, j]``,
    padded with zeros to 32 entries for hexahedra, 24 for tetrahedra): forces and stresses come
    together as ``g = Σ_j table[k, j] u_j``, each entry summed in the order of j. Sums are kept
    in float64, the strain energy in one partial sum per dof.
    """
    dim = 3
    nen = len(nodes)
    nd = 3 * nen
    width = table.shape[2]                 # forces, then every stress component, then zeros
    n_watch_comp = watch_comp.shape[0]
    u_cell = np.empty(nd)
    g_cell = np.empty(width)
    strain_lanes = np.zeros(nd)
    kinetic_t = 0.0
    work_t = 0.0
    for idx in range(bounds[t], bounds[t + 1]):
        e = order[idx]
        k = ke_id[e]
        mask = first[e]
        if mask != 0:
            # First use of these sites in this pass: move them to the new state.
            for node in range(nen):
                if (mask >> node) & 1:
                    work_t = _move_site(cell_sites[e, node], dim, update, step, dt, u, v, a, f, mass,
                                        code, group_kind, v_target, u_target, work_t)
        tk = table[k]
        for node in range(nen):
            s = cell_sites[e, node]
            for c in range(3):
                u_cell[3 * node + c] = u[3 * s + c]
        if width == 32:
            _columns32(tk, u_cell, g_cell, nd)
        else:
            _columns24(tk, u_cell, g_cell, nd)
        for i in range(nd):
            strain_lanes[i] += u_cell[i] * g_cell[i]
        gmask = 0
        if ghost is not None:
            gmask = ghost[e]
        for node in range(nen):
            s = cell_sites[e, node]
            if ghost is not None and (gmask >> node) & 1:
                # A site other chunks share takes this chunk's force in its own row.
                row = 3 * ghost_slot[s]
                for c in range(3):
                    ghost_f[t, row + c] += g_cell[3 * node + c]
            else:
                for c in range(3):
                    f[3 * s + c] += g_cell[3 * node + c]
        slot = watch_slot[e]
        if slot >= 0:
            for ci in range(n_watch_comp):
                stress_out[slot, ci] = g_cell[nd + watch_comp[ci]]
        mask = last[e]
        if mask != 0:
            # Last use of these sites: their internal force is complete.
            for node in range(nen):
                if (mask >> node) & 1:
                    kinetic_t, work_t = _finish_site(cell_sites[e, node], dim, update, step, dt, v, a, f,
                                                     fext, mass, inv_mass, code, v_target,
                                                     kinetic_t, work_t)
    parts[t, 0] = kinetic_t
    parts[t, 1] = work_t
    strain_t = 0.0
    for i in range(nd):
        strain_t += strain_lanes[i]
    parts[t, 2] = strain_t
    for j in range(3, 10):
        parts[t, j] = 0.0

def _make_substeps(threaded, solid):
    """The stepping kernel of plane or (``solid``) solid cells, serial or (``threaded``) over the
    chunks of a :class:`~icrit.adapters._numpy_chunks.ChunkPlan` in parallel. Both flags are
    constants of the closure: numba prunes the branches they rule out before it types the kernel
    (a plane kernel never compiles the solid cell loop)."""

    @numba.njit(cache=True, error_model="numpy", fastmath={"contract"}, parallel=threaded)
    def _substeps(n_steps, update, dt, nodes, order, bounds, cell_sites, ke_id, table, first, last,
                  ghost, ghost_slot, shared_sites, ghost_f, parts,
                  watch_slot, watch_comp, stress_out,
                  u, v, a, f, mass, inv_mass, code, fext,
                  load_dof, load_term, load_coef, term_value, group_kind, v_target, u_target, acc,
                  energy_ref, growth_cap):
        """Advance ``n_steps`` substeps (``update``) or only evaluate forces at the current state.

        The cells ``order[bounds[t]:bounds[t + 1]]`` form chunk t. Serial kernels take one chunk.
        Threaded ones take the chunks in parallel: the sites that several chunks share
        (``shared_sites``; ``ghost_slot[s]`` their row, -1 for the others) move before the chunks
        and finish after them, and a chunk adds its forces on them to its own row of ``ghost_f``
        (bit ``node`` of ``ghost[e]``), so no two threads write one address. ``parts[t]`` takes
        chunk t's kinetic energy, work and strain-energy lanes.

        Returns the index (0-based, within this call) of the first substep whose energy is
        not finite or whose strain energy exceeds ``growth_cap`` times the energy scale
        ``energy_ref + |external| + |kinetic + strain|``, or -1.
        """
        n_chunks = bounds.shape[0] - 1
        dim = 3 if solid else 2
        for step in range(n_steps):
            # Nodal loads at the time of the new state.
            for i in range(load_dof.shape[0]):
                fext[load_dof[i]] = 0.0
            for i in range(load_dof.shape[0]):
                fext[load_dof[i]] += load_coef[i] * term_value[step, load_term[i]]
            shared_work = 0.0
            if threaded:
                for i in range(shared_sites.shape[0]):
                    shared_work = _move_site(shared_sites[i], dim, update, step, dt, u, v, a, f, mass, code,
                                             group_kind, v_target, u_target, shared_work)
                # Loops, not array expressions: a parallel kernel would run each as a parallel region.
                for t in range(n_chunks):
                    for j in range(ghost_f.shape[1]):
                        ghost_f[t, j] = 0.0
            for t in numba.prange(n_chunks):
                if solid:
                    _solid_chunk(t, step, update, dt, nodes, order, bounds, cell_sites, ke_id, table, first, last,
                                 ghost, ghost_slot, ghost_f, parts, watch_slot, watch_comp, stress_out, u, v, a, f,
                                 mass, inv_mass, code, fext, group_kind, v_target, u_target)
                else:
                    _plane_chunk(t, step, update, dt, nodes, order, bounds, cell_sites, ke_id, table, first, last,
                                 ghost, ghost_slot, ghost_f, parts, watch_slot, watch_comp, stress_out, u, v, a, f,
                                 mass, inv_mass, code, fext, group_kind, v_target, u_target)
            # The chunks' sums in chunk order (one chunk: its sums as they are, bit for bit).
            kinetic = parts[0, 0]
            work = parts[0, 1]
            for t in range(1, n_chunks):
                kinetic += parts[t, 0]
                work += parts[t, 1]
                for j in range(2, 10):
                    parts[0, j] += parts[t, j]
            if threaded:
                work += shared_work
                for i in range(shared_sites.shape[0]):
                    s = shared_sites[i]
                    for c in range(dim):
                        total = f[dim * s + c]
                        for t in range(n_chunks):
                            total += ghost_f[t, dim * i + c]
                        f[dim * s + c] = total
                    kinetic, work = _finish_site(s, dim, update, step, dt, v, a, f, fext, mass, inv_mass, code,
                                                 v_target, kinetic, work)
            strain = 0.0 + parts[0, 2] + parts[0, 3] + parts[0, 4] + parts[0, 5] + parts[0, 6] + parts[0, 7]
            if len(nodes) == 4:
                strain = strain + parts[0, 8]
                strain = strain + parts[0, 9]
            kinetic *= 0.5
            strain *= 0.5
            acc[0] = kinetic
            acc[1] = strain
            acc[2] += 0.5 * work
            if not (np.isfinite(kinetic) and np.isfinite(strain)):
                return step
            # Growth check: below the stability limit the strain energy is bounded by the
            # shadow energy over (1 - r^2); an unstable mode breaks the bound long before overflow.
            if strain > growth_cap * (energy_ref + abs(acc[2]) + abs(kinetic + strain)):
                return step
        return -1

    return _substeps


#: Stepping kernels by nodes per cell (compiled on first use, cached on disk): call them through
#: :func:`substeps`.
SERIAL_SUBSTEPS = _make_substeps(False, False)
#: The same kernel over the chunks of a plan in parallel, one thread per chunk.
THREADED_SUBSTEPS = _make_substeps(True, False)
#: The stepping kernels of solid cells (hexahedra, tetrahedra), serial and threaded.
SERIAL_SOLID_SUBSTEPS = _make_substeps(False, True)
THREADED_SOLID_SUBSTEPS = _make_substeps(True, True)
_COMPILED: set = set()


@contextlib.contextmanager
def _slp_vectorisation():
    """numba's code generation with LLVM's SLP vectoriser on, inside the block.

    numba leaves the SLP (straight-line) vectoriser off by default, and the element product
    of a cell is straight-line code: with it on, the products of several entries go into one
    vector instruction (1.3-1.5x on the stepping kernel, measured). It packs operations that
    are already there and never reorders a sum (no fast-math reassociation), so the results
    are the same bit for bit. The setting is numba's global one: it is set only while a
    stepping kernel compiles (what numba caches on disk is then the vectorised code).
    """
    saved = numba.core.config.SLP_VECTORIZE
    numba.core.config.SLP_VECTORIZE = 1
    try:
        yield
    finally:
        numba.core.config.SLP_VECTORIZE = saved


def substeps(nen: int, dim: int, dtype, threads: int, n_steps: int, update: bool, dt: float, *args) -> int:
    """Run the stepping kernel on cells of ``nen`` nodes, sites of ``dim`` dofs (2 plane, 3 solid)
    and a state of precision ``dtype``, serial (``threads`` = 1) or threaded on ``threads``
    threads (the other arguments as :func:`_make_substeps`' kernel takes them, without
    ``nodes``); the first call of each kind compiles it, or loads it from numba's cache, with
    the SLP vectoriser on."""
    threaded = threads > 1
    if dim == 3:
        kernel = THREADED_SOLID_SUBSTEPS if threaded else SERIAL_SOLID_SUBSTEPS
    else:
        kernel = THREADED_SUBSTEPS if threaded else SERIAL_SUBSTEPS
    key = (nen, dim, dtype, threaded)
    if threaded:
        numba.set_num_threads(threads)
    nodes = (0,) * nen
    if key in _COMPILED:
        return kernel(n_steps, update, dt, nodes, *args)
    with _slp_vectorisation():
        result = kernel(n_steps, update, dt, nodes, *args)
    _COMPILED.add(key)
    return result


@numba.njit(cache=True)
def stiffness_matvec(x, y, order, cell_sites, ke_id, table, dim):
    """y = K x over the cells in ``order`` (site dofs, ``dim`` per site, for the eigenvalue solver)."""
    nen = cell_sites.shape[1]
    nd = dim * nen
    x_loc = np.empty(nd)
    y[:] = 0.0
    for idx in range(order.shape[0]):
        e = order[idx]
        k = ke_id[e]
        for node in range(nen):
            s = cell_sites[e, node]
            for c in range(dim):
                x_loc[dim * node + c] = x[dim * s + c]
        for i in range(nd):
            acc = 0.0
            for j in range(nd):
                acc += table[k, j, i] * x_loc[j]
            s = cell_sites[e, i // dim]
            y[dim * s + i % dim] += acc
