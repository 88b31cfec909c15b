"""The built-in reference backend: explicit central differences with a lumped mass, in process.

Degrees of freedom live on *sites*: mesh node ``n`` moves with site
``problem.tie[n]``. Elements gather displacements from, and scatter forces to,
sites through the node→site map, so releasing a tie only gives some nodes a
new site; nothing is reassembled. Before any release the solution equals that
of the ordinary conforming mesh to round-off.

Time stepping (central differences, lumped mass M, step Δt)::

    v_{n+½} = v_{n-½} + Δt a_n,        u_{n+1} = u_n + Δt v_{n+½},
    a_{n+1} = M⁻¹ (f_ext(t_{n+1}) − f_int(u_{n+1}))

One substep is a single pass over the cells (a numba kernel): a site's
velocity and displacement are updated when the first cell that uses it is
reached, and its new acceleration is computed after the last cell that uses
it has added its internal force. The pass also yields the centroid stresses of
the watched cells and the energies, so the fracture criterion can read stresses
every substep at no extra cost.

Energies (per unit thickness in plane runs, per radian in axisymmetric runs):

* kinetic ``½ v_nᵀ M v_n`` with the full-step velocity v_n = (v_{n-½} + v_{n+½})/2
  (the one :meth:`NumpyBackend.nodal_field` reports): the physical kinetic energy,
  never negative;
* strain ``½ u_nᵀ f_int(u_n)``;
* conserved ``½ v_{n-½}ᵀ M v_{n+½} + ½ u_nᵀ f_int(u_n)`` — the form the leapfrog
  scheme conserves; its kinetic part is ``½ v_nᵀ M v_n − Δt²/8 a_nᵀ M a_n``, so
  ``kinetic + strain − conserved = Δt²/8 aᵀMa >= 0``. Per mode (r = ωΔt/2) that is
  r² times the mode's strain energy, which a stable step bounds by its conserved
  energy over 1 − r²: small for resolved motion, but near the stability limit the
  leapfrog product turns negative and the physical energies swell (a cell cut free
  ringing at 0.999 of the limit: up to 500 times its conserved energy);
* external: trapezoidal work ``½ (F_n + F_{n+1})·(u_{n+1} − u_n)`` of the loads
  and of the reactions at prescribed degrees of freedom (``F = M a + f_int``,
  which is f_ext on loaded free dofs and f_ext + reaction on prescribed dofs).

With these definitions ``conserved − external`` is constant to round-off
(exactly, for the discrete system): it is the initial energy
(:meth:`NumpyBackend.initial_energy`). External work starts at
``−Δt²/8 Σ m a₀²`` over the loaded dofs, the offset of the leapfrog kinetic
energy at t = 0 when a load acts at t = 0, so that an undeformed body at rest
has ``conserved = external`` from the first step. An initial velocity
v₀ and an initial displacement u₀ (:class:`~icrit.model.loads.InitialDisplacement`,
e.g. a static preload from :func:`icrit.discrete.fem.static_solution`) make the initial
energy ``½v₀ᵀMv₀ + ½u₀ᵀKu₀`` in its leapfrog form (minus ``Δt²/8 Σ m a₀²`` over
the free unloaded dofs, zero for a body in equilibrium): the balance is
``conserved + released + dissipated = external + initial``.

Topology changes (releases, element kills, freed constraints) are booked in
``released`` as the drop of the conserved energy at the instant of the change
(:meth:`NumpyBackend.last_change_energy` gives that of the last change). For
an element kill this is ``½ u_{n-1}ᵀ k_e u_n`` per killed cell plus
``½ Δm v_{n-½}²`` per (free, unloaded) site that loses mass: the strain energy
of the cells and the kinetic energy of the mass removed, in the
leapfrog-consistent form. A pure release (a site split) books zero: u, v and
the momentum of every node are carried over, and the freed strain energy turns
into kinetic energy of the separating parts.

Stability check
---------------
:meth:`NumpyBackend.start` refuses a step above the limit (unless
``allow_unstable``). Every substep the kernel also checks the strain energy S:
below the limit each mode of the lumped-mass system keeps S_m <= H_m/(1 − r_m²)
(H_m its leapfrog energy, r_m = ω_m Δt/2 <= 1), so in a stable run
``S <= scale / (1 − r²)`` with ``scale = |initial| + |released| + |external| +
|conserved|`` and r = Δt / (the limit Δt was checked against). The run
stops with a :class:`~icrit.errors.StabilityError` once S exceeds
:data:`GROWTH_MARGIN` times that bound (1e13 at most), or
:data:`FORCED_GROWTH_CAP` × scale in a run forced above the limit. The leapfrog
energy itself is conserved exactly even by an unstable run (its kinetic part
turns negative as fast as S grows), so the check is on S. An unstable mode
grows from round-off by |λ| = c + sqrt(c² − 1), c = 2r² − 1, per substep (1.9
at 1.05 × the limit): it is stopped a few substeps after the energy leaves its
bound, long before overflow, with the state still finite.

Element matrices are deduplicated: cells with the same shape (node coordinates
relative to node 0, on a grid of ~1e-12 of the cell size), the same material
and, in axisymmetric runs, the same radius share one stiffness matrix and one
stress operator, so a structured mesh needs a handful of them.
:meth:`NumpyBackend.bytes_per_cell` reports the memory per cell.

A release (:meth:`~NumpyBackend.set_tie`) or a kill costs a few vectorised
passes over the nodes and one force evaluation, O(n) with no reassembly; batch
the changes of one substep into one call.

Dormant cells
-------------
A cell whose sites are all at rest (u = v = a = 0 exactly, no load and no
prescribed motion on them) adds exactly zero force, strain energy and stress:
the kernel visits only the *active* cells (``_order``, ascending; option
``skip_dormant``). A disturbance travels at most one cell layer per substep (a
site's new acceleration depends only on the sites of its cells), so every
:data:`ACTIVE_MARGIN` = k substeps the active cells grow to every cell within
k + 1 layers of a moving site, one layer more than the next k substeps can
reach. The update is a breadth-first search from the sites that started moving
since the last one, over the band of covered sites still at rest; a site found
moving counts as moving for good, so the active cells only grow (a change of
topology or a restore finds them again from the state). Loaded and prescribed
sites count as moving from the start. Once every live cell is active the
tracking stops and the kernel runs exactly as without it.

The results are those of the full pass bit for bit (u, v, energies, stresses,
constraint forces; an acceleration may read −0.0 where the full pass visited a
site at rest and the skipping one did not, +0.0): a skipped cell would add +0
to every sum, and a moving site has all its cells active, so it keeps its first
and last cell and every sum meets the same non-zero terms in the same order.

*Rest is exact zero*, not a threshold, because the numerical precursor leaves
plenty to skip: it runs at one cell per substep, ahead of the physical front
(c_d Δt per substep, Courant number C = c_d Δt / h), and never underflows to
zero (at the extreme front it shrinks by about C² per substep down to the
smallest subnormal, 5e-324, where C² > 1/2 rounds it back up). So the active
front moves at exactly one cell per substep (measured: a plane wave from an edge,
and a wave from a corner, Q4 and T3), (1 − C) cells per substep ahead of the
wave: 10 % more cells than the wave has reached at C = 0.9, 0.1 % in a spall
strip at C = 0.999. A relative threshold would only save that band, and give up
bitwise equality. Measured on a 500 × 500 Q4 plate hit on an edge (criterion on,
one substep at a time): the substeps until the P wave has crossed it take about 0.65
of the time without skipping; ``icrit run spall --set mesh.target_cells=8000``
0.8 (CPU time); with every cell moving (``icrit bench``) the speed is unchanged.

Substep passes: a pass's force can appear away from the moving region (contact
with a body at rest). After the passes of each substep, a site that accelerates
deeper than the substeps since the last update allow joins the moving sites
before the next substep. Skipping needs every pass to declare
``supports_dormant_cells = True``: the pass computes its forces over ``_order``,
or only where sites move, and expects ``rebuild()`` when ``_order`` grows (it is
called then); otherwise every cell is visited. :meth:`~NumpyBackend.critical_dt`
is taken over all live cells (the passes see ``_order`` = all of them for their
``dt_factor()``).

Cost while tracking: the updates take 2–3 % of the kernel time while the front
moves; the site → cells lists, layers and flags hold about 30 bytes per cell,
freed when the tracking stops.

Options
-------
``allow_unstable`` : bool, default False
    Let :meth:`NumpyBackend.start` accept a step above the stability limit
    (the growth check then stops the run once it takes off).
``skip_dormant`` : bool, default True
    Skip the cells no disturbance has reached (see "Dormant cells"): the same
    results bit for bit; off in runs with a substep pass that does not declare
    ``supports_dormant_cells``.
``precision`` : {"float64", "float32"}, default "float64"
    Precision of the state (u, v, a, forces, element matrices). Energies,
    stresses handed to the criterion and the stability limit stay float64. The
    kernel is bound by gathers and scatters, not by arithmetic or bandwidth, so
    float32 is not faster; its round-off accumulates in slow loadings (u += Δt v
    with Δt v << u). Measured by ``icrit stress-test``; float64 is the default.

Examples
--------
>>> import tempfile
>>> from icrit.model.mesh import rectangle
>>> from icrit.model.materials import get_material
>>> from icrit.model.problem import Problem
>>> from icrit.model.loads import InitialVelocity
>>> from icrit.adapters.numpy_backend import NumpyBackend, SAFETY
>>> problem = Problem(rectangle(1.0, 0.5, 8, 4), (get_material("pmma-ballistic"),), "plane_strain",
...                   (InitialVelocity((1.0, 0.0)),))
>>> backend = NumpyBackend(problem, tempfile.mkdtemp())
>>> backend.start(SAFETY * backend.critical_dt())
>>> backend.advance(10)
>>> backend.element_stress().shape            # all cells, components xx and yy
(32, 2)
>>> e = backend.energies()
>>> bool(abs(e.kinetic + e.strain - 0.5 * 1180.0 * 0.5) < 1e-9)   # ½ m v², m = ρ × area
True
"""

from __future__ import annotations

import math

import numpy as np
import numba
import scipy.linalg

from icrit.discrete.dofs import DOF_FIXED, DOF_FREE, DOF_LOADED
from icrit.discrete import fem
from icrit.run.backend import Backend, Energies, register_backend
from icrit.errors import InputError, SolverError, StabilityError, UnknownNameError
from icrit.model.loads import (InitialDisplacement, InitialVelocity, Pressure, PrescribedDisplacement, PrescribedVelocity, Symmetry, Traction)

#: Safety factor callers apply to :meth:`NumpyBackend.critical_dt` when the user gives no step
#: (dt = SAFETY × critical_dt), so that the step stays clear of the limit itself.
SAFETY = 0.9

#: Options this backend understands, with their defaults.
OPTIONS = {"allow_unstable": False, "precision": "float64", "skip_dormant": True}

#: Substeps between two updates of the active cells (``skip_dormant``); the active cells reach
#: ACTIVE_MARGIN + 1 cell layers beyond the moving sites, the farthest a disturbance travels
#: (one layer per substep) before the next update.
ACTIVE_MARGIN = 8

#: State precisions of the ``precision`` option and their numpy types.
PRECISIONS = {"float64": np.float64, "float32": np.float32}

#: Margin of the growth check over the bound S <= H / (1 - r²) that holds in a stable run
#: (S strain energy, H the leapfrog energy, r = Δt / Δt_crit).
GROWTH_MARGIN = 10.0

#: Strain energy, in multiples of the energy scale, at which a run forced above the stability
#: limit (``allow_unstable``) is stopped.
FORCED_GROWTH_CAP = 100.0


# Prescribed-motion kinds.
_VELOCITY = 0
_DISPLACEMENT = 1

# Most substeps one kernel call takes (bounds the size of the load schedule).
_MAX_BLOCK = 65536

# Layer of a site beyond the reach of the active cells (see _spread).
_UNREACHED = 255

# Cells sharing a shape (node coordinates relative to node 0, on a grid of 2**-_KEY_BITS
# of the cell size) and a material share one element matrix.
_KEY_BITS = 40


# ======================================================================== kernels
def _make_substeps(nen):
    """The stepping kernel for cells of ``nen`` nodes (a compile-time constant: unrolled loops)."""

    @numba.njit(cache=True, error_model="numpy", fastmath={"contract"})
    def _substeps(n_steps, update, dt, order, cell_sites, ke_id, table, first, last,
                  watch_slot, watch_comp, stress_out,
                  u, v, a, f, mass, inv_mass, code, fext,
                  load_dof, load_term, load_coef, term_value, group_kind, v_target, u_target, acc,
                  energy_ref, growth_cap):
        """Advance ``n_steps`` substeps (``update``) or only evaluate forces at the current state.

        Returns the index (0-based, within this call) of the first substep whose energy is
        not finite or whose strain energy exceeds ``growth_cap`` times the energy scale
        ``energy_ref + |external| + |kinetic + strain|``, or -1.
        """
        nd = 2 * nen
        n_watch_comp = watch_comp.shape[0]
        # Element-local work arrays in the precision of the state (float32 runs vectorise wider);
        # the energy sums are float64 whatever the state.
        u_loc = np.empty_like(u[:nd])
        f_loc = np.empty_like(u[:nd])
        strain_lanes = np.empty(nd)
        for step in range(n_steps):
            # Nodal loads at the time of the new state.
            for i in range(load_dof.shape[0]):
                fext[load_dof[i]] = 0.0
            for i in range(load_dof.shape[0]):
                fext[load_dof[i]] += load_coef[i] * term_value[step, load_term[i]]
            kinetic = 0.0
            work = 0.0
            strain_lanes[:] = 0.0
            for idx in range(order.shape[0]):
                e = order[idx]
                k = ke_id[e]
                mask = first[e]
                if mask != 0:
                    # First use of these sites in this pass: move them to the new state.
                    for node in range(nen):
                        if (mask >> node) & 1:
                            s = cell_sites[e, node]
                            for c in range(2):
                                d = 2 * s + c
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
                                        if group_kind[cd] == _DISPLACEMENT:
                                            u[d] = u_target[step, cd]
                                        else:
                                            u[d] += dt * vn
                                f[d] = 0.0
                for node in range(nen):
                    s = cell_sites[e, node]
                    u_loc[2 * node] = u[2 * s]
                    u_loc[2 * node + 1] = u[2 * s + 1]
                # f_e = K_e u_e as a sum of columns (vectorises over the rows).
                for i in range(nd):
                    f_loc[i] = 0.0
                for j in range(nd):
                    uj = u_loc[j]
                    for i in range(nd):
                        f_loc[i] += table[k, j, i] * uj
                # Per-lane partial sums keep the energy sum off the critical path.
                for i in range(nd):
                    strain_lanes[i] += u_loc[i] * f_loc[i]
                for node in range(nen):
                    s = cell_sites[e, node]
                    f[2 * s] += f_loc[2 * node]
                    f[2 * s + 1] += f_loc[2 * node + 1]
                slot = watch_slot[e]
                if slot >= 0:
                    for ci in range(n_watch_comp):
                        column = nd + watch_comp[ci]
                        value = 0.0
                        for j in range(nd):
                            value += table[k, j, column] * u_loc[j]
                        stress_out[slot, ci] = value
                mask = last[e]
                if mask != 0:
                    # Last use of these sites: their internal force is complete.
                    for node in range(nen):
                        if (mask >> node) & 1:
                            s = cell_sites[e, node]
                            for c in range(2):
                                d = 2 * s + c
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
            strain = 0.0
            for i in range(nd):
                strain += strain_lanes[i]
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


#: Stepping kernels by nodes per cell (compiled on first use, cached on disk).
_SUBSTEPS = {4: _make_substeps(4), 3: _make_substeps(3)}


@numba.njit(cache=True)
def _stiffness_matvec(x, y, order, cell_sites, ke_id, table):
    """y = K x over the cells in ``order`` (site dofs, for the eigenvalue solver)."""
    nd = table.shape[1]
    nen = nd // 2
    x_loc = np.empty(nd)
    y[:] = 0.0
    for idx in range(order.shape[0]):
        e = order[idx]
        k = ke_id[e]
        for node in range(nen):
            s = cell_sites[e, node]
            x_loc[2 * node] = x[2 * s]
            x_loc[2 * node + 1] = x[2 * s + 1]
        for i in range(nd):
            acc = 0.0
            for j in range(nd):
                acc += table[k, j, i] * x_loc[j]
            s = cell_sites[e, i // 2]
            y[2 * s + i % 2] += acc


@numba.njit(cache=True)
def _touch_masks(order, cell_sites, n_sites, first, last):
    """Bit ``node`` of first[e] / last[e]: cell e is the first / last in ``order`` to use that site."""
    nen = cell_sites.shape[1]
    seen = np.zeros(n_sites, dtype=np.uint8)
    first[:] = 0
    last[:] = 0
    for idx in range(order.shape[0]):
        e = order[idx]
        for node in range(nen):
            s = cell_sites[e, node]
            if seen[s] == 0:
                seen[s] = 1
                first[e] |= np.uint8(1 << node)
    seen[:] = 0
    for idx in range(order.shape[0] - 1, -1, -1):
        e = order[idx]
        for node in range(nen - 1, -1, -1):
            s = cell_sites[e, node]
            if seen[s] == 0:
                seen[s] = 1
                last[e] |= np.uint8(1 << node)


@numba.njit(cache=True)
def _site_cells(live, cell_sites, ptr, cells_of_site):
    """Compressed lists of the live cells around each site: ``cells_of_site[ptr[s]:ptr[s + 1]]``."""
    nen = cell_sites.shape[1]
    n_sites = ptr.shape[0] - 1
    ptr[:] = 0
    for i in range(live.shape[0]):
        e = live[i]
        for node in range(nen):
            ptr[cell_sites[e, node] + 1] += 1
    for s in range(n_sites):
        ptr[s + 1] += ptr[s]
    fill = ptr[:-1].copy()
    for i in range(live.shape[0]):
        e = live[i]
        for node in range(nen):
            s = cell_sites[e, node]
            cells_of_site[fill[s]] = e
            fill[s] += 1


@numba.njit(cache=True)
def _grow(cell_sites, ptr, cells_of_site, code, u, v, a, margin, depth, cell_on, band, n_band, new_cells):
    """Add the cells within ``margin`` + 1 layers of the sites that started moving.

    A site moves if u, v or a is non-zero, or a load or a prescribed motion acts on it
    (``code``); once found moving it counts as moving for good (depth 0), so the active
    cells only grow. ``depth[s]`` is the layer of site s, its distance to the moving sites:
    L + 1 for a site of a layer-L cell (a cell with a site of depth L), :data:`_UNREACHED`
    beyond layer ``margin``. Only the sites of ``band[:n_band]`` (depth 1 .. margin + 1) are
    tested: the sites beyond are at rest, as the last call's margin covered every disturbance
    since. The distances are relaxed from the new moving sites only (a multi-source
    breadth-first search through the live cells around each site), and ``band`` is updated.
    Writes the cells switched on to ``new_cells``; returns (n_band, number of new cells).
    """
    nen = cell_sites.shape[1]
    queue = np.empty(depth.shape[0], dtype=np.int32)
    n_queue = 0
    kept = 0
    for i in range(n_band):
        s = band[i]
        d0, d1 = 2 * s, 2 * s + 1
        if (u[d0] != 0.0 or u[d1] != 0.0 or v[d0] != 0.0 or v[d1] != 0.0 or a[d0] != 0.0 or a[d1] != 0.0
                or code[d0] == DOF_LOADED or code[d1] == DOF_LOADED or code[d0] >= 0 or code[d1] >= 0):
            depth[s] = 0
            queue[n_queue] = s
            n_queue += 1
        elif depth[s] != _UNREACHED:
            band[kept] = s
            kept += 1
    n_band = kept
    n_new = 0
    begin, end = 0, n_queue
    layer = 0
    while layer <= margin and begin < end:
        for i in range(begin, end):
            s = queue[i]
            for p in range(ptr[s], ptr[s + 1]):
                e = cells_of_site[p]
                if cell_on[e] == 0:
                    cell_on[e] = 1
                    new_cells[n_new] = e
                    n_new += 1
                for node in range(nen):
                    t = cell_sites[e, node]
                    if depth[t] > layer + 1:
                        if depth[t] == _UNREACHED:
                            band[n_band] = t
                            n_band += 1
                        depth[t] = layer + 1
                        queue[n_queue] = t
                        n_queue += 1
        begin, end = end, n_queue
        layer += 1
    return n_band, n_new


@numba.njit(cache=True)
def _merge_sorted(old, new, out):
    """``out`` = the sorted union of two sorted arrays without common entries."""
    i = j = k = 0
    while i < old.shape[0] and j < new.shape[0]:
        if old[i] < new[j]:
            out[k] = old[i]
            i += 1
        else:
            out[k] = new[j]
            j += 1
        k += 1
    while i < old.shape[0]:
        out[k] = old[i]
        i += 1
        k += 1
    while j < new.shape[0]:
        out[k] = new[j]
        j += 1
        k += 1


@numba.njit(cache=True)
def _touch_masks_near(new_cells, cell_sites, ptr, cells_of_site, cell_on, first, last):
    """Update the first/last-use bits (:func:`_touch_masks`) of the sites of ``new_cells``.

    The kernel visits the active cells in ascending order, so a site's first user is its
    active cell of smallest index (lowest node slot within it) and its last user the one of
    largest index (highest slot); only the sites of newly active cells can change.
    """
    nen = cell_sites.shape[1]
    for i in range(new_cells.shape[0]):
        for node_of_new in range(nen):
            s = cell_sites[new_cells[i], node_of_new]
            lo = -1
            hi = -1
            for p in range(ptr[s], ptr[s + 1]):
                e = cells_of_site[p]
                if cell_on[e] == 0:
                    continue
                for node in range(nen):
                    if cell_sites[e, node] == s:
                        first[e] &= np.uint8(~(1 << node) & 0xFF)
                        last[e] &= np.uint8(~(1 << node) & 0xFF)
                if lo < 0 or e < lo:
                    lo = e
                if e > hi:
                    hi = e
            for node in range(nen):
                if cell_sites[lo, node] == s:
                    first[lo] |= np.uint8(1 << node)
                    break
            for node in range(nen - 1, -1, -1):
                if cell_sites[hi, node] == s:
                    last[hi] |= np.uint8(1 << node)
                    break


@numba.njit(cache=True)
def _strays(a, depth, reach, band, n_band):
    """Sites deeper than ``reach`` layers that accelerate: forces the layers did not foresee
    (a substep pass acting away from the moving region, e.g. contact with a body at rest).

    Those beyond the band are appended to it, so that the next :func:`_grow` finds them;
    returns (their total number, the new band length).
    """
    count = 0
    for s in range(depth.shape[0]):
        if depth[s] > reach and (a[2 * s] != 0.0 or a[2 * s + 1] != 0.0):
            count += 1
            if depth[s] == _UNREACHED:
                depth[s] = reach + 1
                band[n_band] = s
                n_band += 1
    return count, n_band


# ======================================================================== helpers
def _renumber(tie: np.ndarray, n_nodes: int) -> np.ndarray:
    """Consecutive site numbers 0..n_sites-1 from representative indices, in representative order."""
    tie = np.asarray(tie, dtype=np.int64)
    if tie.shape != (n_nodes,):
        raise InputError("tie", tie.shape, f"one site index per node, shape ({n_nodes},)")
    if n_nodes and (tie.min() < 0 or tie.max() >= n_nodes):
        raise InputError("tie", "index out of range", f"site indices in [0, {n_nodes})")
    used = np.zeros(n_nodes, dtype=bool)
    used[tie] = True
    number = np.cumsum(used) - 1
    return number[tie]


def _growth_cap(ratio: float) -> float:
    """Strain-energy cap of the growth check for a step ``ratio`` = Δt / (the limit it was checked against).

    Below the limit every mode of the lumped-mass system keeps S_m <= H_m / (1 - r_m²), H_m its
    leapfrog energy, so S <= H / (1 - r²): the cap is that bound times :data:`GROWTH_MARGIN`
    (1e13 at most, at the limit itself). Above the limit (forced runs) it is :data:`FORCED_GROWTH_CAP`.
    """
    if ratio > 1.0:
        return FORCED_GROWTH_CAP
    return GROWTH_MARGIN / max(1.0 - ratio * ratio, 1e-12)


def _shape_keys(xy: np.ndarray, material: np.ndarray, absolute_x: bool) -> np.ndarray:
    """Integer keys (n_cells, m): equal keys mean the same element matrices."""
    rel = xy - xy[:, :1, :]
    size = np.abs(rel).reshape(len(xy), -1).max(axis=1)
    exponent = np.floor(np.log2(size)).astype(np.int64)
    quantum = np.ldexp(1.0, exponent - _KEY_BITS)
    columns = [material.astype(np.int64)[:, None], exponent[:, None],
               np.rint(rel.reshape(len(xy), -1) / quantum[:, None]).astype(np.int64)]
    if absolute_x:
        # Axisymmetric matrices depend on the radius itself, not only on the shape.
        r0 = xy[:, 0, 0]
        r_exponent = np.floor(np.log2(np.maximum(r0, size))).astype(np.int64)
        columns += [r_exponent[:, None], np.rint(r0 / np.ldexp(1.0, r_exponent - _KEY_BITS)).astype(np.int64)[:, None]]
    return np.concatenate(columns, axis=1)


def _largest_eigenvalue(matvec, start: np.ndarray, tol: float = 1e-10, max_iter: int = 1000) -> float:
    """Largest eigenvalue of a symmetric positive semi-definite operator (Lanczos, no restarts).

    The three-term recurrence without reorthogonalisation: its largest Ritz value
    converges to λ_max from below (lost orthogonality only repeats converged values).
    Stops once the residual bound r = β_j |s_j| of that Ritz value is below ``tol`` × θ
    and returns θ + r, an estimate that errs on the large side (a smaller time step).
    """
    q = start / np.linalg.norm(start)
    q_prev = np.zeros_like(q)
    alphas, betas = [], []
    beta = 0.0
    theta = 0.0
    for j in range(1, max_iter + 1):
        w = matvec(q)
        w -= beta * q_prev
        alpha = float(q @ w)
        w -= alpha * q
        beta = float(np.linalg.norm(w))
        alphas.append(alpha)
        betas.append(beta)
        if j % 10 == 0 or beta == 0.0 or j == max_iter:
            values, vectors = scipy.linalg.eigh_tridiagonal(np.array(alphas), np.array(betas[:-1]))
            theta = float(values[-1])
            bound = beta * abs(float(vectors[-1, -1]))
            if bound <= tol * abs(theta) or beta == 0.0:
                return theta + bound
        q_prev, q = q, w / beta
    return theta + bound


def _unique_rows(keys: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """First row index of each distinct row of an int64 array, and the row → distinct map.

    Sorting one 64-bit hash per row is much faster than sorting whole rows; every row is
    then checked against its representative, and a hash collision falls back to a row sort.
    """
    multipliers = np.random.default_rng(12345).integers(1, 2**62, size=keys.shape[1], dtype=np.int64) | 1
    with np.errstate(over="ignore"):
        hashes = (keys * multipliers).sum(axis=1)
    _, representative, inverse = np.unique(hashes, return_index=True, return_inverse=True)
    inverse = inverse.reshape(-1)
    if not np.array_equal(keys[representative][inverse], keys):
        _, representative, inverse = np.unique(keys, axis=0, return_index=True, return_inverse=True)
        inverse = inverse.reshape(-1)
    return representative, inverse


# ======================================================================== backend
@register_backend("numpy", "built-in reference: explicit central differences, lumped mass, numba kernels")
class NumpyBackend(Backend):
    """Built-in reference backend: 2D linear elastodynamics, explicit central differences, lumped mass.

    Parameters
    ----------
    problem : icrit.model.problem.Problem
        Mesh, materials, analysis, loads and ties.
    workdir : pathlib.Path
        Not written to (everything stays in memory).
    options : dict, optional
        See :data:`OPTIONS`.
    """

    features = frozenset({"contact", "bulk_viscosity"})
    cell_fields = ("stress",)
    option_defaults = OPTIONS
    #: icrit bench backends: 4.7 ms per substep at 50k cells, criterion on.
    cell_steps_per_second = 1.0e7

    def __init__(self, problem, workdir, options=None):
        super().__init__(problem, workdir, options)
        opts = self.checked_options(self.option_defaults)
        self._allow_unstable = bool(opts["allow_unstable"])
        precision = opts["precision"]
        if precision not in PRECISIONS:
            raise InputError("numpy backend option precision", precision, "'float64' or 'float32'")
        self._dtype = PRECISIONS[precision]
        if not isinstance(opts["skip_dormant"], (bool, np.bool_)):
            raise InputError("numpy backend option skip_dormant", opts["skip_dormant"], "true or false")
        self._skip_dormant = bool(opts["skip_dormant"])
        self._tracking = False                   # active cells tracked (skip_dormant, some cells dormant)
        self._spread_step = 0
        self._full_scan = True
        mesh = problem.mesh
        self._mesh = mesh
        self._analysis = problem.analysis
        self._n_stress = fem.n_stress_components(problem.analysis)
        self._nd = 2 * mesh.nodes_per_cell
        self._build_element_tables()
        self._build_loads()
        self._alive = np.ones(mesh.n_cells, dtype=bool)
        self._dt = None
        self.step_index = 0
        self._released = 0.0
        self._acc = np.zeros(3)                  # kinetic, strain, external
        self._initial_energy = 0.0
        self._last_change = 0.0
        self._growth_cap = math.inf
        self._version = 0
        self._dt_cache = {}
        self._site_of_node = _renumber(problem.tie, mesh.n_nodes)
        n_dof = 2 * (int(self._site_of_node.max()) + 1 if mesh.n_nodes else 0)
        self._u = np.zeros(n_dof, dtype=self._dtype)
        self._v = np.zeros(n_dof, dtype=self._dtype)
        self._a = np.zeros(n_dof, dtype=self._dtype)
        self._f = np.zeros(n_dof, dtype=self._dtype)
        self._first = np.zeros(mesh.n_cells, dtype=np.uint8)
        self._last = np.zeros(mesh.n_cells, dtype=np.uint8)
        self._passes = self._substep_passes()
        self._rebuild()
        self.watch(None, ("xx", "yy"))

    def passes(self) -> tuple:
        """The substep passes of this run (contact, bulk viscosity), for their own read-outs."""
        return tuple(self._passes)

    def _substep_passes(self) -> list:
        """Forces other than ``K u`` that the problem asks for (see :mod:`icrit.adapters._passes`)."""
        passes = []
        if self.problem.contacts:
            from icrit.adapters._contact import ContactPass
            passes.append(ContactPass(self, self.problem.contacts))
        if self.problem.viscosity is not None:
            from icrit.adapters._viscosity import ViscosityPass
            passes.append(ViscosityPass(self, self.problem.viscosity))
        return passes

    # ================================================================ set-up
    def _build_element_tables(self):
        """Deduplicated element matrices: stiffness, centroid stress operator, lumped mass."""
        problem, mesh = self.problem, self._mesh
        xy = mesh.points[mesh.cells]
        keys = _shape_keys(xy, problem.material_of_cell, self._analysis == "axisymmetric")
        representative, inverse = _unique_rows(keys)
        self._ke_id = np.ascontiguousarray(inverse, dtype=np.int32)
        n_kinds = len(representative)
        nen = mesh.nodes_per_cell
        nd = 2 * nen
        D_of_material = [fem.elasticity_matrix(m.E, m.nu, self._analysis) for m in problem.materials]
        rho_of_material = np.array([m.rho for m in problem.materials])
        # One table per kind: table[k, j, :nd] is column j of K_e (= row j: K_e is made exactly
        # symmetric, which the exact discrete energy balance relies on) and table[k, j, nd + c]
        # is S_e[c, j], S_e the centroid stress operator.
        self._table = np.empty((n_kinds, nd, nd + self._n_stress), dtype=self._dtype)
        self._cell_mass = np.empty((n_kinds, nen))
        chunk = 16384
        for lo in range(0, n_kinds, chunk):
            rep = representative[lo:lo + chunk]
            mat = problem.material_of_cell[rep]
            D = np.stack([D_of_material[i] for i in mat]) if len(problem.materials) > 1 else D_of_material[0]
            ke = fem.element_stiffness(xy[rep], D, mesh.cell_type, self._analysis, problem.thickness)
            self._table[lo:lo + chunk, :, :nd] = 0.5 * (ke + ke.transpose(0, 2, 1))
            self._table[lo:lo + chunk, :, nd:] = fem.centroid_stress_operator(
                xy[rep], D, mesh.cell_type, self._analysis).transpose(0, 2, 1)
            self._cell_mass[lo:lo + chunk] = fem.lumped_mass(xy[rep], rho_of_material[mat], mesh.cell_type,
                                                             self._analysis, problem.thickness)
        self._element_eig = None                 # ω_e² per kind, computed on demand

    @property
    def _stiffness_table(self) -> np.ndarray:
        """Element stiffness matrices per kind, (n_kinds, nd, nd) (a view of the table)."""
        return self._table[:, :, :self._nd]

    def _build_loads(self):
        """Node-level load patterns, constraints, prescribed-motion groups and initial conditions."""
        mesh, analysis = self._mesh, self._analysis
        n = mesh.n_nodes
        pattern = fem.load_pattern(mesh, self.problem.loads, analysis, self.problem.thickness)
        self._terms = list(pattern.histories)     # time functions of the nodal load terms
        self._load_coef = pattern.coef
        self._load_term = pattern.term
        self._load_node = pattern.node
        self._load_comp = pattern.comp
        self._groups = []                         # (kind, history) of prescribed-motion groups
        self._node_group = np.full((n, 2), -1, dtype=np.int32)
        self._node_symmetry = np.zeros((n, 2), dtype=bool)
        self._node_axis = np.zeros((n, 2), dtype=bool)
        self._node_axis[:, 0] = fem.axis_nodes(mesh, analysis)
        self._initial_velocity = []
        self._initial_displacement = None
        for load in self.problem.loads:
            if isinstance(load, (Pressure, Traction)):
                continue                          # in the load pattern
            if isinstance(load, (PrescribedVelocity, PrescribedDisplacement)):
                self._check_component(load.component, "load.component")
                kind = _VELOCITY if isinstance(load, PrescribedVelocity) else _DISPLACEMENT
                self._node_group[mesh.nodes_of(load.group), load.component] = len(self._groups)
                self._groups.append((kind, load.history))
            elif isinstance(load, Symmetry):
                self._check_component(load.component, "load.component")
                self._node_symmetry[mesh.nodes_of(load.group), load.component] = True
            elif isinstance(load, InitialVelocity):
                self._initial_velocity.append(load)
            elif isinstance(load, InitialDisplacement):
                if self._initial_displacement is not None:
                    raise InputError("problem.loads", "two InitialDisplacement",
                                     "at most one InitialDisplacement (add the fields into one)")
                self._initial_displacement = load
            else:
                raise InputError("problem.loads", type(load).__name__,
                                 "Pressure, Traction, PrescribedVelocity, PrescribedDisplacement, "
                                 "Symmetry, InitialVelocity or InitialDisplacement")
        self._group_kind = np.array([g[0] for g in self._groups], dtype=np.int32)

    @staticmethod
    def _check_component(component, name):
        if component not in (0, 1):
            raise InputError(name, component, "0 (x or r) or 1 (y or z)")

    def _rebuild(self, alive_changed: bool = True):
        """Everything derived from the node→site map, the alive cells and the constraints."""
        mesh = self._mesh
        site = self._site_of_node
        n_sites = len(self._u) // 2
        self._cell_sites = np.ascontiguousarray(site[mesh.cells], dtype=np.int32)
        if alive_changed:
            cell_mass = self._cell_mass[self._ke_id] * self._alive[:, None]
            self._node_mass = np.bincount(mesh.cells.ravel(), weights=cell_mass.ravel(), minlength=mesh.n_nodes)
            self._live = np.ascontiguousarray(np.flatnonzero(self._alive), dtype=np.int32)
        self._mass = np.bincount(site, weights=self._node_mass, minlength=n_sites)
        self._inv_mass = np.divide(1.0, self._mass, out=np.zeros(n_sites), where=self._mass > 0).astype(self._dtype)
        self._load_dof = 2 * site[self._load_node] + self._load_comp
        self._rebuild_codes()
        self._version += 1
        self._dt_cache = {}
        if self._tracking:
            self._build_adjacency()
            self._refresh_active(notify_passes=False)
        else:
            self._set_order(self._live)
        for p in self._passes:
            p.rebuild()

    # ================================================================ dormant cells
    def _set_order(self, order: np.ndarray) -> None:
        """The cells the kernel visits (ascending) and their first/last-use masks."""
        self._order = order
        _touch_masks(order, self._cell_sites, len(self._u) // 2, self._first, self._last)

    def _build_adjacency(self) -> None:
        """Live cells around each site, and the layer, band and flag arrays of :func:`_grow`."""
        n_sites = len(self._u) // 2
        self._site_ptr = np.zeros(n_sites + 1, dtype=np.int64)
        self._cells_of_site = np.empty(len(self._live) * self._mesh.nodes_per_cell, dtype=np.int32)
        _site_cells(self._live, self._cell_sites, self._site_ptr, self._cells_of_site)
        self._depth = np.full(n_sites, _UNREACHED, dtype=np.uint8)
        self._band = np.empty(n_sites, dtype=np.int32)
        self._n_band = 0
        self._cell_on = np.zeros(self._mesh.n_cells, dtype=np.uint8)
        self._full_scan = True

    def _stop_tracking(self) -> None:
        """Every live cell is active: visit them all from now on, with no more updates."""
        self._tracking = False
        self._site_ptr = self._cells_of_site = self._band = np.zeros(0, dtype=np.int32)
        self._depth = self._cell_on = np.zeros(0, dtype=np.uint8)

    def _refresh_active(self, notify_passes: bool = True) -> None:
        """Grow the active cells to every cell within ACTIVE_MARGIN + 1 layers of a moving site,
        valid for the next ACTIVE_MARGIN substeps (see the module notes).

        After a full scan (start, a change of topology, a restore) the active cells are found
        from scratch; otherwise only the band of covered sites at rest is tested and the cells
        around the sites that started moving are added.
        """
        full = self._full_scan
        if full:
            self._depth[:] = _UNREACHED
            self._cell_on[:] = 0
            self._band[:] = np.arange(len(self._depth), dtype=np.int32)
            self._n_band = len(self._depth)
        new_cells = np.empty(len(self._live), dtype=np.int32)
        self._n_band, n_new = _grow(self._cell_sites, self._site_ptr, self._cells_of_site, self._code,
                                    self._u, self._v, self._a, ACTIVE_MARGIN, self._depth, self._cell_on,
                                    self._band, self._n_band, new_cells)
        self._full_scan = False
        self._spread_step = self.step_index
        if not full and n_new == 0:
            return
        new_cells = np.sort(new_cells[:n_new])
        if full:
            order = new_cells
        else:
            order = np.empty(len(self._order) + n_new, dtype=np.int32)
            _merge_sorted(self._order, new_cells, order)
        if len(order) == len(self._live):
            self._stop_tracking()
            self._set_order(self._live)
        elif full:
            self._set_order(order)
        else:
            self._order = order
            _touch_masks_near(new_cells, self._cell_sites, self._site_ptr, self._cells_of_site, self._cell_on,
                              self._first, self._last)
        if notify_passes:
            for p in self._passes:
                p.rebuild()

    def skips_dormant_cells(self) -> bool:
        """True if the kernel skips dormant cells in this run: option ``skip_dormant`` and every
        substep pass declares ``supports_dormant_cells = True`` (see the module notes)."""
        return self._skip_dormant and all(getattr(p, "supports_dormant_cells", False) for p in self._passes)

    def active_cells(self) -> np.ndarray:
        """The cells the next substep computes (ascending; all live cells once the waves have
        reached every cell, or with ``skip_dormant=False``). A copy."""
        return self._order.copy()

    def _rebuild_codes(self):
        site = self._site_of_node
        n_dof = len(self._u)
        code = np.full(n_dof, DOF_FREE, dtype=np.int32)
        code[self._load_dof] = DOF_LOADED
        fixed = self._node_symmetry | self._node_axis
        for comp in range(2):
            nodes = np.flatnonzero(fixed[:, comp])
            code[2 * site[nodes] + comp] = DOF_FIXED
            nodes = np.flatnonzero(self._node_group[:, comp] >= 0)
            code[2 * site[nodes] + comp] = self._node_group[nodes, comp]
        frozen = np.flatnonzero(self._mass <= 0)
        code[2 * frozen] = DOF_FIXED
        code[2 * frozen + 1] = DOF_FIXED
        self._code = code
        # Held dofs neither move nor accelerate.
        held = code == DOF_FIXED
        self._v[held] = 0.0
        self._a[held] = 0.0
        self._fext = np.zeros(n_dof, dtype=self._dtype)

    # ================================================================ stability
    def _element_eigenvalues(self) -> np.ndarray:
        if self._element_eig is None:
            self._element_eig = np.concatenate([
                fem.element_max_eigenvalue(self._stiffness_table[lo:lo + 16384].astype(float),
                                           self._cell_mass[lo:lo + 16384])
                for lo in range(0, len(self._table), 16384)]) if len(self._table) else np.zeros(0)
        return self._element_eig

    def critical_dt(self, released: bool = False) -> float:
        """Stability limit 2/ω_max of the explicit scheme, in s (no safety factor).

        ``released=False``: ω_max² is the largest eigenvalue of M⁻¹K of the current tied
        system without its held dofs (Lanczos on M^{-½} K M^{-½}, matrix-free, relative
        accuracy 1e-10, rounded towards the safe side).
        ``released=True``: the element bound max_e ω_e, which holds whatever ties are
        released later (never larger than the tied limit).
        """
        key = (bool(released), self._version)
        if key not in self._dt_cache:
            limit = self._element_dt() if released else self._global_dt()
            if self._passes and self._order is not self._live:
                # A pass's limit is taken over every live cell, dormant ones included: the
                # passes see them all for this, then the active cells again.
                active = self._order
                self._order = self._live
                try:
                    for p in self._passes:
                        p.rebuild()
                        limit *= p.dt_factor()
                finally:
                    self._order = active
                    for p in self._passes:
                        p.rebuild()
            else:
                for p in self._passes:
                    limit *= p.dt_factor()
            self._dt_cache[key] = limit
        return self._dt_cache[key]

    def _element_dt(self) -> float:
        """2 / max_e ω_e over the live cells, each cell's held dofs left out.

        xᵀKx = Σ_e x_eᵀK_e x_e <= Σ_e ω_e² x_eᵀM_e x_e for any x that vanishes on the held dofs,
        so max_e ω_e bounds the assembled system whatever ties are released, as long as the
        cells keep their held dofs (symmetry planes, the axis, prescribed motion). Leaving the
        held dofs out matters: a strip held at u_y on every node has the exact limit h/c.
        """
        cells = self._live
        if cells.size == 0:
            return math.inf
        nen = self._mesh.nodes_per_cell
        dofs = 2 * self._cell_sites[cells][:, :, None] + np.arange(2)[None, None, :]
        codes = self._code[dofs.reshape(len(cells), -1)]
        free = (codes == DOF_FREE) | (codes == DOF_LOADED)
        bits = (free.astype(np.int64) << np.arange(2 * nen, dtype=np.int64)).sum(axis=1)
        all_free = (1 << (2 * nen)) - 1
        worst = 0.0
        kinds = self._ke_id[cells].astype(np.int64)
        unconstrained = bits == all_free
        if unconstrained.any():
            worst = float(self._element_eigenvalues()[np.unique(kinds[unconstrained])].max())
        if not unconstrained.all():
            keys, first = np.unique(kinds[~unconstrained] * (all_free + 1) + bits[~unconstrained], return_index=True)
            kind_of = kinds[~unconstrained][first]
            mask = np.array([[(b >> i) & 1 for i in range(2 * nen)] for b in bits[~unconstrained][first]], dtype=bool)
            ke = self._stiffness_table[kind_of].astype(float)
            mass = np.repeat(self._cell_mass[kind_of], 2, axis=1)
            scale = np.where(mask, 1.0 / np.sqrt(mass), 0.0)
            a = scale[:, :, None] * ke * scale[:, None, :]
            worst = max(worst, float(np.linalg.eigvalsh(0.5 * (a + a.transpose(0, 2, 1)))[:, -1].max()))
        # Rounded to the safe side, like the Lanczos estimate of the tied limit (eigvalsh is
        # accurate to round-off; 1e-10 covers it with room).
        return 2.0 / math.sqrt(worst) * (1.0 - 1e-10) if worst > 0 else math.inf

    def _global_dt(self) -> float:
        # Held dofs (fixed, prescribed, without mass) are left out: scale 0 puts them in the null space.
        free = (self._code == DOF_FREE) | (self._code == DOF_LOADED)
        if not free.any():
            return math.inf
        scale = np.where(free, np.sqrt(np.repeat(self._inv_mass, 2)), 0.0)
        y = np.zeros(len(self._u))

        def matvec(x):
            _stiffness_matvec(scale * x, y, self._live, self._cell_sites, self._ke_id, self._table)
            return scale * y

        n_free = int(free.sum())
        if n_free <= 64:
            index = np.flatnonzero(free)
            columns = []
            for i in index:
                e = np.zeros(len(self._u))
                e[i] = 1.0
                columns.append(matvec(e)[index])
            A = np.column_stack(columns)
            lam = float(np.linalg.eigvalsh(0.5 * (A + A.T))[-1])
        else:
            start = np.random.default_rng(0).standard_normal(len(self._u)) * free
            lam = _largest_eigenvalue(matvec, start)
        return 2.0 / math.sqrt(lam) if lam > 0 else math.inf

    # ================================================================ stepping
    def start(self, dt: float) -> None:
        """Apply the initial conditions; refuse ``dt`` above :meth:`critical_dt` unless ``allow_unstable``.

        Initial displacement (:class:`~icrit.model.loads.InitialDisplacement`) and velocity
        (:class:`~icrit.model.loads.InitialVelocity`) are mass-weighted means over the nodes of a site;
        dofs held by a symmetry plane or the axis start at 0 (a given value there must be 0 to
        within 1e-9 of the field's largest value), prescribed displacements start on their
        histories. :meth:`initial_energy` is the energy of that state.
        """
        dt = float(dt)
        if not (math.isfinite(dt) and dt > 0):
            raise InputError("time.dt", dt, "a substep > 0 s")
        if self._order is not self._live:         # a run started before: all cells until the new start
            self._stop_tracking()
            self._set_order(self._live)
            for p in self._passes:
                p.rebuild()
        # The element bound never exceeds the tied limit: below it the (costlier) tied limit is not needed.
        limit = self.critical_dt(released=True)
        if dt > limit:
            limit = self.critical_dt()
        if dt > limit and not self._allow_unstable:
            raise InputError("time.dt", dt, f"0 < dt <= {limit:.6g} s, the stability limit 2/omega_max of "
                             "this mesh (backend option allow_unstable=True overrides)")
        self._growth_cap = _growth_cap(dt / limit)
        self._dt = dt
        self.step_index = 0
        self._released = 0.0
        self._last_change = 0.0
        self._initial_energy = 0.0
        self._acc[:] = 0.0
        self._a[:] = 0.0
        self._f[:] = 0.0
        for p in self._passes:
            p.reset()
        # Dormant cells: tracked from the initial state on (the start sets u and v anywhere).
        self._tracking = self.skips_dormant_cells() and len(self._live) > 0
        if self._tracking:
            self._build_adjacency()
        n_sites = len(self._u) // 2
        has_mass = self._mass > 0

        def site_means(node_values):
            out = np.zeros((n_sites, 2))
            for comp in range(2):
                total = np.bincount(self._site_of_node, weights=self._node_mass * node_values[:, comp],
                                    minlength=n_sites)
                out[has_mass, comp] = total[has_mass] / self._mass[has_mass]
            return out.ravel()

        node_displacement = np.zeros((self._mesh.n_nodes, 2))
        if self._initial_displacement is not None:
            node_displacement = self._initial_displacement.evaluate(self._mesh.points)
            held = (self._node_symmetry | self._node_axis) & (np.abs(node_displacement) > 1e-9 * max(
                float(np.abs(node_displacement).max()), 1e-300))
            if held.any():
                node, comp = np.argwhere(held)[0]
                raise InputError("initial_displacement", f"u[{node}, {comp}] = {node_displacement[node, comp]:.3g} m "
                                 "on a symmetry plane or the axis", "0 on the held components")
        self._u[:] = site_means(node_displacement)
        for comp in range(2):              # symmetry planes and the axis hold their component at 0
            nodes = np.flatnonzero(self._node_symmetry[:, comp] | self._node_axis[:, comp])
            self._u[2 * self._site_of_node[nodes] + comp] = 0.0
        # Initial velocity: the mass-weighted mean over the nodes of a site.
        node_velocity = np.zeros((self._mesh.n_nodes, 2))
        for load in self._initial_velocity:
            nodes = np.arange(self._mesh.n_nodes) if load.group is None else self._mesh.nodes_of(load.group)
            node_velocity[nodes] = load.evaluate(self._mesh.points)[nodes]
        self._v[:] = site_means(node_velocity)
        # Prescribed dofs start on their histories: u at t = 0 and the half-step velocity v_{-½}.
        if self._groups:
            u0 = self._group_displacements(np.array([0]))[0]
            v_half = self._group_velocities(np.array([-1]))[0]
            prescribed = np.flatnonzero(self._code >= 0)
            groups = self._code[prescribed]
            self._v[prescribed] = v_half[groups]
            is_disp = self._group_kind[groups] == _DISPLACEMENT
            self._u[prescribed[is_disp]] = u0[groups[is_disp]]
        self._v[self._code == DOF_FIXED] = 0.0
        # v_{-½} = v_0 − ½Δt a_0 on free dofs; the second evaluation gives the kinetic energy with it.
        self._evaluate()
        free = self._code == DOF_FREE
        free |= self._code == DOF_LOADED
        self._v[free] -= 0.5 * dt * self._a[free]
        self._evaluate()
        # On free dofs the leapfrog kinetic energy at t = 0 is the full-step one minus
        # Δt²/8 a₀ᵀMa₀. On loaded dofs that offset is due to the loads acting at t = 0: external
        # work starts there, so that a body at rest and undeformed has conserved = external
        # from the first substep. On unloaded dofs (a₀ from an initial strain) it stays in the
        # initial energy, the leapfrog form of ½v₀ᵀMv₀ + ½u₀ᵀKu₀.
        loaded = self._code == DOF_LOADED
        dof_mass = np.repeat(self._mass, 2)[loaded]
        self._acc[2] = -dt * dt / 8.0 * (dof_mass @ (self._a[loaded].astype(float) ** 2))
        self._initial_energy = float(self._acc[0] + self._acc[1] - self._acc[2])

    def _times(self, steps: np.ndarray) -> np.ndarray:
        return steps.astype(float) * self._dt

    def _term_values(self, steps: np.ndarray) -> np.ndarray:
        """Load-term values at the given step indices, shape (len(steps), n_terms)."""
        t = self._times(steps)
        out = np.empty((len(steps), len(self._terms)))
        for i, history in enumerate(self._terms):
            out[:, i] = np.broadcast_to(np.asarray(history(t), dtype=float), t.shape)
        return out

    def _group_velocities(self, half_steps: np.ndarray) -> np.ndarray:
        """Target velocity of each group over [t_h, t_{h+1}], shape (len(half_steps), n_groups)."""
        out = np.empty((len(half_steps), len(self._groups)))
        t0 = self._times(half_steps)
        for i, (kind, history) in enumerate(self._groups):
            if kind == _VELOCITY:
                out[:, i] = np.broadcast_to(np.asarray(history(t0 + 0.5 * self._dt), dtype=float), t0.shape)
            else:
                g0 = np.broadcast_to(np.asarray(history(t0), dtype=float), t0.shape)
                g1 = np.broadcast_to(np.asarray(history(t0 + self._dt), dtype=float), t0.shape)
                out[:, i] = (g1 - g0) / self._dt
        return out

    def _group_displacements(self, steps: np.ndarray) -> np.ndarray:
        """Target displacement of each displacement group at the given steps (NaN for velocity groups)."""
        out = np.full((len(steps), len(self._groups)), np.nan)
        t = self._times(steps)
        for i, (kind, history) in enumerate(self._groups):
            if kind == _DISPLACEMENT:
                out[:, i] = np.broadcast_to(np.asarray(history(t), dtype=float), t.shape)
        return out

    def _kernel(self, n_steps, update, term_value, v_target, u_target):
        kernel = _SUBSTEPS[self._mesh.nodes_per_cell]
        return kernel(n_steps, update, self._dt, self._order, self._cell_sites, self._ke_id, self._table,
                      self._first, self._last, self._watch_slot, self._watch_comp, self._stress_out,
                      self._u, self._v, self._a, self._f, self._mass, self._inv_mass, self._code, self._fext,
                      self._load_dof, self._load_term, self._load_coef, term_value, self._group_kind,
                      v_target, u_target, self._acc, abs(self._initial_energy) + abs(self._released),
                      self._growth_cap)

    def _evaluate(self):
        """Forces, accelerations, stresses and energies at the current state (no step)."""
        if self._tracking:
            # The state may have changed anywhere (start, a change of topology): visit every cell
            # with a displaced site, then take a fresh margin from the evaluated state.
            self._refresh_active()
        m = self.step_index
        v_target = self._group_velocities(np.array([m, m]))
        self._kernel(1, False, self._term_values(np.array([m])), v_target, np.zeros((1, len(self._groups))))
        for p in self._passes:
            p.apply(advanced=False)
        if self._tracking:
            if self._passes:
                # The evaluation moves the sites one layer out; a pass may push any other.
                _, self._n_band = _strays(self._a, self._depth, 1, self._band, self._n_band)
            self._refresh_active()

    def _require_started(self):
        if self._dt is None:
            raise SolverError("numpy backend: call start(dt) before stepping")

    def advance(self, n_substeps: int = 1) -> None:
        """Advance ``n_substeps`` substeps.

        Raises
        ------
        StabilityError
            If the time integration is unstable, checked every substep: the strain energy
            exceeds its stable bound (see the module notes, "Stability check") or stops being
            finite. The message names the substep; the state (finite in the first case) is
            that of that substep and no longer meaningful: restore a checkpoint.
        """
        self._require_started()
        n_substeps = int(n_substeps)
        if n_substeps < 0:
            raise InputError("n_substeps", n_substeps, "an integer >= 0")
        while n_substeps > 0:
            # A substep pass must see every substep: then the kernel takes one at a time.
            n = 1 if self._passes else min(n_substeps, _MAX_BLOCK)
            if self._tracking:
                if self.step_index - self._spread_step >= ACTIVE_MARGIN:
                    self._refresh_active()
                if self._tracking:
                    n = min(n, self._spread_step + ACTIVE_MARGIN - self.step_index)
            m = self.step_index
            steps = np.arange(m + 1, m + n + 1)
            failed = self._kernel(n, True, self._term_values(steps),
                                  self._group_velocities(np.arange(m, m + n + 1)),
                                  self._group_displacements(steps))
            if failed >= 0:
                self.step_index = m + failed + 1
                kinetic, strain, external = (float(x) for x in self._acc)
                if math.isfinite(kinetic) and math.isfinite(strain):
                    scale = abs(self._initial_energy) + abs(self._released) + abs(external) + abs(kinetic + strain)
                    what = (f"the strain energy {strain:.3g} J exceeds {self._growth_cap:.3g} x the energy "
                            f"scale {scale:.3g} J (initial + released + external work + leapfrog energy)")
                else:
                    what = "the energy became non-finite"
                raise StabilityError(
                    f"numpy backend: unstable time integration at substep {self.step_index} "
                    f"(t = {self.time:.6g} s): {what}; dt = {self._dt:.6g} s, stability limit "
                    f"{self.critical_dt():.6g} s with the current ties and cells; restore a checkpoint "
                    "or use a smaller time.dt")
            self.step_index = m + n
            n_substeps -= n
            for p in self._passes:
                p.apply(advanced=True)
            # A pass may push a site the layers did not reach (contact with a body at rest):
            # then the cells around it join the active ones before the next substep.
            if self._tracking and self._passes:
                count, self._n_band = _strays(self._a, self._depth, self.step_index - self._spread_step,
                                              self._band, self._n_band)
                if count:
                    self._refresh_active()

    # ================================================================ output
    def watch(self, cells, components=("xx", "yy")) -> None:
        """Restrict :meth:`element_stress` to ``cells`` (``None``: all) and ``components``."""
        components = tuple(components)
        cells_arr, comp_index, slot = self._watch_layout(cells, components, self._mesh.n_cells, self._n_stress)
        super().watch(cells, components)
        self._watch_slot = slot.astype(np.int32)
        self._watch_cells_arr = cells_arr
        self._watch_comp = np.array(comp_index, dtype=np.int32)
        self._stress_out = np.zeros((len(cells_arr), len(components)))
        if self._dt is not None:                 # before start() the state is zero
            self._stress_out[:] = self._stress_of(cells_arr, self._watch_comp)
        self._stress_view = self._stress_out.view()
        self._stress_view.flags.writeable = False

    def _stress_of(self, cells: np.ndarray, components: np.ndarray) -> np.ndarray:
        """Centroid stresses of ``cells`` (killed cells: 0), shape (len(cells), len(components))."""
        out = np.zeros((len(cells), len(components)))
        u = self._u.reshape(-1, 2)
        for lo in range(0, len(cells), 65536):
            part = cells[lo:lo + 65536]
            u_loc = u[self._cell_sites[part]].reshape(len(part), -1)
            table = self._table[self._ke_id[part]][:, :, self._nd + components]
            out[lo:lo + 65536] = np.einsum("ejc,ej->ec", table, u_loc) * self._alive[part, None]
        return out

    def element_stress(self) -> np.ndarray:
        """Centroid stress of the watched cells, (n_watched, n_components), a read-only view
        that the next substep overwrites (copy it to keep it)."""
        return self._stress_view

    def energies(self) -> Energies:
        """Kinetic ½ v_nᵀMv_n and strain ½ u_nᵀKu_n at the full step, external work, released and
        dissipated energy, and the leapfrog energy the scheme conserves; see the module notes."""
        return Energies(kinetic=self._full_step_kinetic(), strain=float(self._acc[1]), external=float(self._acc[2]),
                        released=float(self._released), dissipated=float(sum(p.dissipated for p in self._passes)),
                        conserved=self._energy())

    def _full_step_kinetic(self) -> float:
        """½ v_nᵀ M v_n with v_n = v_{n-½} + ½Δt a_n (the mean of the half-step velocities, the
        velocity :meth:`nodal_field` reports).

        A sum of squares, so never negative; it exceeds the leapfrog kinetic energy by exactly
        Δt²/8 aᵀMa (the passes' changes of a included), in float64 whatever the state precision.
        """
        v = self._v.reshape(-1, 2).astype(float) + (0.5 * (self._dt or 0.0)) * self._a.reshape(-1, 2)
        return 0.5 * float(self._mass @ np.einsum("ij,ij->i", v, v))

    def initial_energy(self) -> float:
        """Energy of the initial state, ``conserved − external`` at t = 0, in J.

        The strain energy of an initial displacement u₀ (a preload) counts as initial energy,
        like the kinetic energy of an initial velocity v₀: in the leapfrog form,
        ½v₀ᵀMv₀ + ½u₀ᵀKu₀ − Δt²/8 Σ m a₀² over the free dofs without load (a₀ the initial
        acceleration; zero for a body in equilibrium, e.g. a static preload under its loads).
        The balance ``conserved + released + dissipated = external + initial`` then holds
        at every substep, to round-off.
        """
        return float(self._initial_energy)

    def last_change_energy(self) -> float:
        """Energy booked in ``released`` by the last :meth:`set_tie`, :meth:`set_alive` or
        :meth:`release_constraint` call, in J (0 for a call that changed nothing).

        A kill books the strain and kinetic energy of the removed cells and mass; a split of
        couple sets books 0 (u, v and every node's momentum are carried over, so the freed
        strain energy stays in the mesh and turns into kinetic energy of the opening faces).
        """
        return float(self._last_change)

    def nodal_field(self, name: str) -> np.ndarray:
        """``"displacement"``, ``"velocity"`` (full step, mean of the half steps) or ``"acceleration"``."""
        if name == "displacement":
            values = self._u
        elif name == "velocity":
            values = self._v + 0.5 * (self._dt or 0.0) * self._a
        elif name == "acceleration":
            values = self._a
        else:
            raise UnknownNameError("nodal field", name, ("displacement", "velocity", "acceleration"))
        return values.reshape(-1, 2)[self._site_of_node]

    def cell_field(self, name: str) -> np.ndarray:
        """``"stress"``: centroid stress of every cell (n_cells, 3 or 4); killed cells 0."""
        if name != "stress":
            raise UnknownNameError("cell field", name, ("stress",))
        return self._stress_of(np.arange(self._mesh.n_cells), np.arange(self._n_stress))

    def bytes_per_cell(self) -> dict:
        """Memory per cell: ``hot`` (arrays a substep reads or writes), ``tables`` (element matrices),
        ``total`` (every array this backend holds, mesh excluded)."""
        n = max(self._mesh.n_cells, 1)
        hot = [self._order, self._cell_sites, self._ke_id, self._first, self._last, self._watch_slot,
               self._stress_out, self._u, self._v, self._a, self._f, self._mass, self._inv_mass, self._code,
               self._fext, self._table]
        tables = [self._table, self._cell_mass]
        total = {id(x): x.nbytes for x in vars(self).values() if isinstance(x, np.ndarray)}
        return {"hot": sum(x.nbytes for x in hot) / n, "tables": sum(x.nbytes for x in tables) / n,
                "total": sum(total.values()) / n}

    # ================================================================ topology changes
    def _energy(self) -> float:
        return float(self._acc[0] + self._acc[1])

    def _after_change(self, energy_before: float) -> None:
        self._last_change = 0.0
        if self._dt is not None:
            self._evaluate()
            self._last_change = energy_before - self._energy()
            self._released += self._last_change

    def set_tie(self, tie: np.ndarray) -> None:
        """Node ``n`` moves with site ``tie[n]``; a node that changes site takes its old site's u and v."""
        new_site = _renumber(tie, self._mesh.n_nodes)
        old_site = self._site_of_node
        if np.array_equal(new_site, old_site):
            self._last_change = 0.0
            return
        energy_before = self._energy()
        n_new = int(new_site.max()) + 1
        origin = np.empty(n_new, dtype=np.int64)
        origin[new_site] = old_site
        u_old, v_old = self._u.reshape(-1, 2), self._v.reshape(-1, 2)
        if np.array_equal(origin[new_site], old_site):
            # Every new site comes from one old site (splits): copy, exactly.
            u_new, v_new = u_old[origin], v_old[origin]
        else:
            # Some sites merge nodes of different old sites: mass-weighted means (momentum conserved).
            weight = np.where(self._node_mass > 0, self._node_mass, 1e-300)
            total = np.bincount(new_site, weights=weight, minlength=n_new)
            u_new = np.empty((n_new, 2))
            v_new = np.empty((n_new, 2))
            for comp in range(2):
                u_new[:, comp] = np.bincount(new_site, weights=weight * u_old[old_site, comp], minlength=n_new) / total
                v_new[:, comp] = np.bincount(new_site, weights=weight * v_old[old_site, comp], minlength=n_new) / total
        self._site_of_node = new_site
        self._u = np.ascontiguousarray(u_new, dtype=self._dtype).ravel()
        self._v = np.ascontiguousarray(v_new, dtype=self._dtype).ravel()
        self._a = np.zeros_like(self._u)
        self._f = np.zeros_like(self._u)
        self._rebuild(alive_changed=False)
        self._after_change(energy_before)

    def release_constraint(self, nodes: np.ndarray, component: int) -> None:
        """Free the symmetry-plane constraint on ``component`` of ``nodes`` (e.g. a crack on a symmetry line)."""
        self._check_component(component, "component")
        nodes = np.asarray(nodes, dtype=np.int64).ravel()
        if nodes.size and (nodes.min() < 0 or nodes.max() >= self._mesh.n_nodes):
            raise InputError("nodes", "index out of range", f"node indices in [0, {self._mesh.n_nodes})")
        energy_before = self._energy()
        self._node_symmetry[nodes, component] = False
        self._rebuild_codes()
        self._version += 1
        self._dt_cache = {}
        self._after_change(energy_before)

    def constraint_force(self, nodes: np.ndarray, component: int) -> np.ndarray:
        """Force the kinematic constraints exert on the body at the sites of ``nodes``, in N.

        At a held degree of freedom the acceleration is zero, so the constraint supplies
        ``R = f_int - f_ext`` (internal minus applied nodal force), the weak traction of the
        missing half on that node's shape function. Free dofs give 0.
        """
        self._check_component(component, "component")
        nodes = np.asarray(nodes, dtype=np.int64).ravel()
        dofs = 2 * self._site_of_node[nodes] + component
        held = self._code[dofs] == DOF_FIXED
        return np.where(held, self._f[dofs] - self._fext[dofs], 0.0)

    def set_alive(self, alive: np.ndarray) -> None:
        """Cells with ``alive[e] == False`` carry no stiffness or mass; their energy goes to ``released``."""
        alive = np.asarray(alive, dtype=bool)
        if alive.shape != (self._mesh.n_cells,):
            raise InputError("alive", alive.shape, f"one flag per cell, shape ({self._mesh.n_cells},)")
        if np.array_equal(alive, self._alive):
            self._last_change = 0.0
            return
        energy_before = self._energy()
        self._alive = alive.copy()
        self._rebuild()
        dead_watched = ~alive[self._watch_cells_arr]
        self._stress_out[dead_watched] = 0.0
        self._after_change(energy_before)

    # ================================================================ roll-back
    def checkpoint(self) -> dict:
        """A copy of the full state: u, v, a, f, energies, step, ties, alive cells, constraints."""
        return {"u": self._u.copy(), "v": self._v.copy(), "a": self._a.copy(), "f": self._f.copy(),
                "acc": self._acc.copy(), "released": self._released, "last_change": self._last_change,
                "step": self.step_index,
                "site": self._site_of_node.copy(), "alive": self._alive.copy(),
                "symmetry": self._node_symmetry.copy(), "watch": self._watch_slot.copy(),
                "stress": self._stress_out.copy(), "passes": [p.state() for p in self._passes]}

    def resume_refusal(self) -> str:
        """``""``: :meth:`checkpoint` is plain arrays and numbers, and :meth:`restore` of a new
        started instance continues the run bit for bit (the dormant-cell tracking starts from a
        full scan there, which leaves the results unchanged)."""
        return ""

    def restore(self, state: dict) -> None:
        """Return to a state taken by :meth:`checkpoint`."""
        topology_changed = not (np.array_equal(state["site"], self._site_of_node)
                                and np.array_equal(state["alive"], self._alive)
                                and np.array_equal(state["symmetry"], self._node_symmetry))
        self._site_of_node = state["site"].copy()
        self._alive = state["alive"].copy()
        self._node_symmetry = state["symmetry"].copy()
        self._u = state["u"].copy()
        self._v = state["v"].copy()
        self._a = state["a"].copy()
        self._f = state["f"].copy()
        if topology_changed:
            self._rebuild()
        self._acc[:] = state["acc"]
        for p, p_state in zip(self._passes, state["passes"]):
            p.set_state(p_state)
        self._released = state["released"]
        self._last_change = state["last_change"]
        self.step_index = state["step"]
        if self._tracking:
            self._full_scan = True
            self._refresh_active()
        if np.array_equal(state["watch"], self._watch_slot):
            self._stress_out[:] = state["stress"]
        else:
            self._stress_out[:] = self._stress_of(self._watch_cells_arr, self._watch_comp)
