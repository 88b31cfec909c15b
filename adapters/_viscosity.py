"""Artificial bulk viscosity in the numpy backend: a :class:`~icrit.adapters._passes.SubstepPass`.

The formula, its defaults and their sources are in :mod:`icrit.model.viscosity`. After
each kernel pass (state n+1, half-step velocity v_{n+½} in
:attr:`~icrit.adapters._passes.StepperState.v`) this pass computes, for every live cell e,

* the volumetric strain rate at the centroid, ε̇_e = b_e · v_{n+½}, with b_e the
  trace row of the centroid B matrix: ∂N_i/∂x on the x dofs and ∂N_i/∂y on the y
  dofs, plus N_i/r on the r dofs in axisymmetric runs (the hoop rate v_r/r);
* the viscous mean stress s_e = b1 ρ c_d L ε̇_e + ρ (b2 L)² |ε̇_e| min(ε̇_e, 0) with
  L = sqrt(cell area);
* the nodal forces f_e = b_eᵀ s_e V_e, V_e the cell volume per unit ``thickness``
  (plane runs, times the thickness) or per radian (axisymmetric: ∫ r dA), by the
  quadrature of the backend's stiffness;

and adds a_{n+1} −= M⁻¹ f on the free and loaded degrees of freedom. Prescribed
dofs keep their given motion: there the viscous force is part of the reaction.
The stress the backend reports (and the fracture criterion reads) is the elastic
stress only, as in explicit codes.

The gradient part of b_e is used in the form Σ_{i>=1} ∂N_i · (v_i − v_0) (its
node-0 entries are minus the sum of the others): a rigid translation then gives
ε̇ = 0 exactly, not to round-off, and so does a rigid rotation, a simple shear or
a pure shear of an axis-aligned rectangle (the two halves of each sum cancel
exactly).

Energy bookkeeping (exact, see :mod:`icrit.adapters._passes`)
-------------------------------------------------------------
With f_n, f_{n+1} the viscous forces of the two ends of the substep and
Δu = u_{n+1} − u_n = Δt v_{n+½}:

* kinetic (:meth:`~icrit.adapters._passes.StepperState.add_kinetic`):
  ``+= ½ Σ m v_{n+½} Δt Δa = −½ Δt v_{n+½}·f_{n+1}`` over the free and loaded dofs (also
  after a re-evaluation, whose kernel pass recomputed the kinetic energy);
* dissipated += ½ (f_n + f_{n+1})·Δu over the free, loaded and prescribed dofs: the
  trapezoidal work of the viscous stresses, the form the kernel uses for the loads;
* external work: at a loaded dof the kernel books ½ (m a_n + f_int,n)·Δu as the
  work of the load, and m a_n + f_int,n = f_ext,n − f_n there, so ½ f_n·Δu is added back
  (the external work stays that of the loads alone); at a prescribed dof the reaction also
  carries the viscous force, so its work ½ (f_n + f_{n+1})·Δu is added (a piston pushing
  into a viscous front does that work, and the front dissipates it).

Then ``conserved + released + dissipated = external + initial`` holds at every
substep to round-off. The dissipation of the second half of a substep, s_e(v_{n+½}) V_e
ε̇_e(v_{n+½}) Δt per cell, is never negative; that of the first half, s_e(v_{n−½}) V_e
ε̇_e(v_{n+½}) Δt, is negative in a cell whose rate changes sign within the substep, so a
single increment of ``dissipated`` could in principle be negative (none was in the tests:
pressure and piston loads, releases, kills, a 2 km/s impact).

Stability
---------
The linear term is a damping matrix C = Σ_e γ_e b_e b_eᵀ, γ_e = b1 ρ c_d L V_e. The
scheme (force at v_{n+½}) is stable when M − Δt/2 C − Δt²/4 K is positive definite
(written with a centred damping force, it is central differences with the mass
M − Δt/2 C), and element by element (M, C, K are sums of element matrices) when every
cell has

    (ω_e Δt)²/4 + (Δt/2) λ_e <= 1,   λ_e = γ_e b_eᵀ M_e⁻¹ b_e,

ω_e the cell's highest frequency and λ_e its largest damping rate (C_e is of rank one),
both without the cell's held dofs, as the backend's element bound. With
ξ_e = λ_e / (2 ω_e) the condition is ω_e Δt <= 2 (sqrt(1 + ξ_e²) − ξ_e), the Abaqus/Explicit
form (see :mod:`icrit.model.viscosity`), and :meth:`ViscosityPass.dt_factor` returns
sqrt(1 + ξ²) − ξ with ξ = max_e ξ_e: ``critical_dt(released=True)`` times it satisfies
the condition in every cell. For a uniaxial-strain strip of square cells ξ_e = b1 exactly
(the 1D element); for a free square Q4 cell ξ_e = 2 b1 at ν = 0 and 1.61 b1 in plane strain
at ν = 0.35 (its dilatation is damped faster than its highest mode vibrates, relative to
the 1D element). The tied limit ``critical_dt()`` gets the same factor; there the bound is
Abaqus's estimate, not a proof (exact where the highest tied mode is an element's, as in
uniform meshes).

The quadratic term is a damping that grows with the compression rate: it adds
ξ = b2² (L/c_d)|ε̇_v| in a cell, about b2² V/(c_d n) behind a front of particle speed V
spread over n cells: 0.57 in the first cell that a 2 km/s piston compresses in basalt,
where a step at 0.9 of the limit leaves room for ξ <= 0.17 in all ((1 − Ω²/4)/Ω at
Ω = 1.7). Such a cell overshoots (its lagged velocity flips sign) with an amplitude that
grows each time it is compressed again. The step is fixed at start, so the pass limits the
quadratic coefficient of each cell instead, to what the step allows:
(ω_e Δt)²/4 + (Δt/2) λ_e^{linear + quadratic} <= 1 (:attr:`ViscosityPass.limit_quadratic`).
The limit acts only in the first few substeps of such a front and only where the
compression rate is that of a shock a cell wide; the jump conditions are untouched (a 2 km/s
piston into basalt: plateau within 1e-4 of ρ c V, ringing 0.4 %; without the limit the
run blows up at substep 13).

A viscous instability escapes the kernel's growth check: the leapfrog kinetic energy turns
negative as fast as the dissipation grows, so the strain energy stays of the order of
|kinetic + strain|, the check's own scale. The pass checks its part: in a stable run the
leapfrog energy kinetic + strain is not negative (per mode it is at least (1 − r²) times
the strain energy, r = Δt/Δt_crit; the lagged damping changes that by terms of order
ξΩ), so ``dissipated`` = initial + external − released − (kinetic + strain) stays below
the energy put in, and the run stops with a
:class:`~icrit.errors.StabilityError` once ``dissipated`` exceeds the backend's growth cap
(10/(1 − r²), or 100 in a forced run) times |initial| + |released| + |external|: a few
substeps after the damped limit is broken (tested at 1.05 × that limit).

Cost
----
Two numba loops per substep: one over the live cells (gather, rate, scatter), one over the
dofs (accelerations and energies). On a 1e5-cell Q4 mesh (plane strain, 2-core machine):
the kernel pass 4.5-5.5 ms per substep, this pass 1.9 ms (1.2 ms the cell loop, 0.4 ms the
dof loop), i.e. about 35-40 % of the kernel; a run with viscosity took 1.35 × the time of
the same run stepped one substep per call without it. After a topology change the pass
re-derives the held-dof pattern of every cell (0.6 ms); only a new pattern (kills,
released constraints) costs the element eigenvalues again.

Examples
--------
A strip in uniaxial strain (held at top and bottom) whose right end is pushed in: the pass's
damping fraction is that of the 1D element, and its dissipation closes the energy balance.

>>> import tempfile
>>> from icrit.model.mesh import rectangle
>>> from icrit.model.materials import get_material
>>> from icrit.model.problem import Problem
>>> from icrit.model.loads import InitialVelocity, Symmetry
>>> from icrit.model.viscosity import BulkViscosity
>>> from icrit.adapters.numpy_backend import NumpyBackend, SAFETY
>>> strip = Problem(rectangle(0.01, 0.001, 10, 1), (get_material("basalt"),), "plane_strain",
...                 (Symmetry("top", 1), Symmetry("bottom", 1), InitialVelocity((-10.0, 0.0), group="right")),
...                 viscosity=BulkViscosity())
>>> backend = NumpyBackend(strip, tempfile.mkdtemp())
>>> viscous = backend.passes()[0]
>>> round(viscous.damping_fraction, 12), round(viscous.dt_factor(), 6)   # the 1D element: ξ = b1
(0.06, 0.941798)
>>> backend.start(SAFETY * backend.critical_dt())
>>> backend.advance(20)
>>> e = backend.energies()
>>> e.dissipated > 0
True
>>> bool(abs(e.conserved + e.dissipated - e.external - backend.initial_energy()) < 1e-9 * e.dissipated)
True
"""

from __future__ import annotations

import math

import numba
import numpy as np

from icrit.adapters._passes import SubstepPass
from icrit.discrete import fem
from icrit.discrete.dofs import DOF_FREE, DOF_LOADED
from icrit.errors import InputError, StabilityError
from icrit.model.viscosity import BulkViscosity, step_factor


# ======================================================================== kernels
def _make_viscous_forces(nen, axisymmetric):
    """The force loop for cells of ``nen`` nodes, with or without the hoop rate (compile-time constants)."""

    # No fastmath contraction: a fused multiply-add would break the exact cancellations below.
    @numba.njit(cache=True, error_model="numpy")
    def _viscous_forces(order, cell_sites, kind, grad, hoop, linear, quadratic, cap, v, force, rate_out):
        """force = Σ_e b_e s_e V_e over the cells in ``order`` (site dofs); rate_out[e] = ε̇_e.

        ``linear[k]`` and ``quadratic[k]`` are b1 ρ c L V and ρ b2² L² V of kind k, so that
        s_e V_e = (linear + min(quadratic |ε̇|, cap_e)) ε̇ (the quadratic part in compression only).
        """
        force[:] = 0.0
        for idx in range(order.shape[0]):
            e = order[idx]
            k = kind[e]
            s0 = cell_sites[e, 0]
            vx0 = v[2 * s0]
            vy0 = v[2 * s0 + 1]
            # One sum per component: each cancels exactly for rigid and shear motions.
            rate_x = 0.0
            rate_y = 0.0
            for node in range(1, nen):
                s = cell_sites[e, node]
                rate_x += grad[k, node, 0] * (v[2 * s] - vx0)
                rate_y += grad[k, node, 1] * (v[2 * s + 1] - vy0)
            rate = rate_x + rate_y
            if axisymmetric:
                rate_h = 0.0
                for node in range(nen):
                    rate_h += hoop[k, node] * v[2 * cell_sites[e, node]]
                rate += rate_h
            rate_out[e] = rate
            coef = linear[k]
            if rate < 0.0:
                coef += min(-quadratic[k] * rate, cap[e])
            sv = coef * rate
            for node in range(nen):
                s = cell_sites[e, node]
                if axisymmetric:
                    force[2 * s] += (grad[k, node, 0] + hoop[k, node]) * sv
                else:
                    force[2 * s] += grad[k, node, 0] * sv
                force[2 * s + 1] += grad[k, node, 1] * sv

    return _viscous_forces


#: Force loops by (nodes per cell, axisymmetric), compiled on first use and cached on disk.
_VISCOUS_FORCES = {(nen, axi): _make_viscous_forces(nen, axi) for nen in (3, 4) for axi in (False, True)}


@numba.njit(cache=True, error_model="numpy")
def _apply_forces(code, v, a, inv_mass, force, force_old, dt, advanced, out):
    """a −= M⁻¹ force on free and loaded dofs; out = (Δkinetic, Δexternal, Δdissipated) of the substep."""
    kinetic = 0.0
    external = 0.0
    dissipated = 0.0
    for d in range(code.shape[0]):
        cd = code[d]
        fn = force[d]
        vd = v[d]
        if cd == DOF_FREE or cd == DOF_LOADED:
            a[d] -= fn * inv_mass[d // 2]
            kinetic -= 0.5 * dt * vd * fn
            if advanced:
                du = dt * vd
                fo = force_old[d]
                dissipated += 0.5 * (fo + fn) * du
                if cd == DOF_LOADED:
                    external += 0.5 * fo * du
        elif cd >= 0 and advanced:
            work = 0.5 * (force_old[d] + fn) * (dt * vd)
            dissipated += work
            external += work
    out[0] = kinetic
    out[1] = external
    out[2] = dissipated


@numba.njit(cache=True)
def _cell_keys(order, cell_sites, kind, code, keys):
    """keys[e] = kind × 2^nd + bits (bit j: dof j of cell e is free or loaded); −1 off ``order``."""
    nen = cell_sites.shape[1]
    keys[:] = -1
    for idx in range(order.shape[0]):
        e = order[idx]
        bits = 0
        for node in range(nen):
            s = cell_sites[e, node]
            for c in range(2):
                cd = code[2 * s + c]
                if cd == DOF_FREE or cd == DOF_LOADED:
                    bits |= 1 << (2 * node + c)
        keys[e] = np.int64(kind[e]) * (1 << (2 * nen)) + bits


# ======================================================================== pass
class ViscosityPass(SubstepPass):
    """Linear + quadratic bulk viscosity of the numpy backend (see the module notes).

    Parameters
    ----------
    stepper : icrit.adapters._passes.StepperState
        The backend's state.
    viscosity : icrit.model.viscosity.BulkViscosity
        The coefficients b1, b2.

    The module's example reads :attr:`damping_fraction` and :meth:`dt_factor` of a strip and
    runs it.
    """

    #: Dormant cells (at rest) get no viscous force: the backend may skip them.
    supports_dormant_cells = True

    def __init__(self, stepper, viscosity):
        super().__init__(stepper)
        if not isinstance(viscosity, BulkViscosity):
            raise InputError("problem.viscosity", type(viscosity).__name__,
                             "an icrit.model.viscosity.BulkViscosity or None")
        self.viscosity = viscosity
        #: Limit the quadratic term of each cell to the damping the step allows (module notes).
        self.limit_quadratic = True
        self._build_kind_tables()
        self._force = None                       # viscous force of the current state, per site dof
        self._force_next = None                  # work buffer of the next evaluation
        self._rate = np.zeros(stepper.problem.mesh.n_cells)
        self._out = np.zeros(3)
        self._stale = True                       # element rates, frequencies, ξ: recompute
        self._version = None                     # stepper.version they were computed for
        self._keys = None                        # per cell: kind and free-dof pattern they hold for
        self._cap = None                         # per cell: largest quadratic s V per unit rate
        self._cap_key = None                     # (dt, limit_quadratic) the cap holds for

    # ------------------------------------------------------------ set-up
    def _build_kind_tables(self):
        """Per element kind of the backend (same shape, material, radius): b_e, V_e, L, coefficients."""
        stepper = self.stepper
        problem = stepper.problem
        mesh = problem.mesh
        analysis = problem.analysis
        # The backend numbers its kinds 0..n-1; the first cell of each stands for all of them.
        _, representative = np.unique(stepper.cell_kind, return_index=True)
        xy = mesh.points[mesh.cells[representative]]
        nen = mesh.nodes_per_cell
        n_kinds = len(representative)
        self._grad = np.zeros((n_kinds, nen, 2))
        self._hoop = np.zeros((n_kinds, nen))
        volume = np.zeros(n_kinds)
        if n_kinds:
            B, _ = fem.strain_displacement(xy, analysis, fem.centroid_point(mesh.cell_type))
            grad = np.stack([B[:, 0, 0, 0::2], B[:, 0, 1, 1::2]], axis=2)          # (k, nen, 2)
            # Node 0 carries minus the sum of the others: Σ_i ∂N_i = 0 holds exactly, so that
            # Σ_{i>=1} ∂N_i (v_i − v_0) is the rate and b_eᵀ the transpose of that operator.
            grad[:, 0, :] = -grad[:, 1:, :].sum(axis=1)
            self._grad = np.ascontiguousarray(grad)
            if analysis == "axisymmetric":
                self._hoop = np.ascontiguousarray(B[:, 0, 3, 0::2])
            points, weights = fem.quadrature(mesh.cell_type, analysis)
            _, jac = fem.strain_displacement(xy, analysis, points)
            volume = (jac * weights).sum(axis=1) * (1.0 if analysis == "axisymmetric" else problem.thickness)
        area = mesh.cell_areas()[representative]
        length = np.sqrt(area)
        material = problem.material_of_cell[representative]
        rho = np.array([problem.materials[m].rho for m in material])
        c_d = np.array([problem.materials[m].c_d(analysis) for m in material])
        b1, b2 = self.viscosity.linear, self.viscosity.quadratic
        # Per kind: b1 ρ c_d L V (the linear s V per unit rate) and ρ b2² L² V.
        self._linear = b1 * rho * c_d * length * volume
        self._quadratic = rho * b2 * b2 * length * length * volume
        self._axisymmetric = analysis == "axisymmetric"
        # b_e per kind with interleaved dofs (x0, y0, x1, ...): the gradient plus the hoop row.
        hoop_xy = np.stack([self._hoop, np.zeros_like(self._hoop)], axis=2)
        self._b_vector = (self._grad + hoop_xy).reshape(n_kinds, 2 * nen)

    def _refresh(self):
        """Per live cell: ω_e² and bᵀM_e⁻¹b without the cell's held dofs; ξ = max ξ_e.

        Runs after every topology change; the eigenvalues are recomputed only when the
        pattern of held dofs or live cells changed (a split of couple sets leaves it alone).
        """
        stepper = self.stepper
        self._version = stepper.version
        self._stale = False
        n_cells = stepper.problem.mesh.n_cells
        keys = np.empty(n_cells, dtype=np.int64)
        _cell_keys(stepper.live_cells, stepper.cell_sites, stepper.cell_kind, stepper.dof_code, keys)
        if self._keys is not None and np.array_equal(keys, self._keys):
            return
        self._keys = keys
        self._cap_key = None
        self._omega2 = np.zeros(n_cells)
        self._b_minv_b = np.zeros(n_cells)
        self._xi = 0.0
        cells = stepper.live_cells
        if cells.size == 0:
            return
        nd = 2 * stepper.problem.mesh.nodes_per_cell
        unique, inverse = np.unique(keys[cells], return_inverse=True)
        kind_of = unique >> nd
        mask = ((unique[:, None] >> np.arange(nd)) & 1).astype(bool)        # free dofs of each combination
        mass = np.repeat(stepper.kind_mass[kind_of], 2, axis=1)
        b = self._b_vector[kind_of]
        b_minv_b = np.where(mask, b * b / mass, 0.0).sum(axis=1)
        omega2 = np.zeros(len(unique))
        for lo in range(0, len(unique), 4096):
            part = slice(lo, lo + 4096)
            ke = stepper.kind_stiffness[kind_of[part]].astype(float)
            scale = np.where(mask[part], 1.0 / np.sqrt(mass[part]), 0.0)
            sym = scale[:, :, None] * ke * scale[:, None, :]
            omega2[part] = np.maximum(np.linalg.eigvalsh(0.5 * (sym + sym.transpose(0, 2, 1)))[:, -1], 0.0)
        inverse = inverse.reshape(-1)
        self._omega2[cells] = omega2[inverse]
        self._b_minv_b[cells] = b_minv_b[inverse]
        omega = np.sqrt(omega2)
        rate = self._linear[kind_of] * b_minv_b                      # largest damping rate λ_e
        xi = np.divide(rate, 2.0 * omega, out=np.zeros_like(rate), where=omega > 0)
        self._xi = float(xi.max())

    def _refresh_cap(self):
        """Largest quadratic s V per unit rate each cell may add at this step (module notes)."""
        dt = self.stepper.dt
        cells = self.stepper.live_cells
        n_cells = self.stepper.problem.mesh.n_cells
        self._cap = np.full(n_cells, np.inf)
        if self.limit_quadratic and cells.size:
            kinds = self.stepper.cell_kind[cells]
            b_minv_b = self._b_minv_b[cells]
            allowed = 2.0 / dt * (1.0 - 0.25 * dt * dt * self._omega2[cells])
            total = np.divide(allowed, b_minv_b, out=np.full(len(cells), np.inf), where=b_minv_b > 0)
            self._cap[cells] = np.maximum(total - self._linear[kinds], 0.0)
        self._cap_key = (dt, self.limit_quadratic)

    # ------------------------------------------------------------ SubstepPass
    def reset(self) -> None:
        super().reset()
        self._force = None
        self._stale = True

    def rebuild(self) -> None:
        self._stale = True

    def dt_factor(self) -> float:
        """sqrt(1 + ξ²) − ξ, ξ = max over the live cells of λ_e / (2 ω_e) (module notes)."""
        self._prepare_tables()
        return step_factor(self._xi)

    @property
    def damping_fraction(self) -> float:
        """ξ = max_e λ_e / (2 ω_e) of the linear term over the live cells (b1 for a 1D strip)."""
        self._prepare_tables()
        return self._xi

    def nodal_forces(self, velocity: np.ndarray) -> np.ndarray:
        """Viscous nodal forces f = Σ_e b_eᵀ s_e V_e, in N (per thickness or per radian), for a
        site velocity ``velocity`` (2 n_sites,) at the backend's current step (quadratic limit)."""
        velocity = self._checked_velocity(velocity)
        out = np.zeros(len(velocity))
        self._forces(velocity, out, np.zeros(self.stepper.problem.mesh.n_cells), self.stepper.live_cells)
        return out

    def strain_rate(self, velocity: np.ndarray | None = None) -> np.ndarray:
        """Centroid volumetric strain rate ε̇_e of every cell in 1/s: of the last evaluation (the
        half-step velocity of the current state; killed cells keep their last value), or of a
        site velocity ``velocity`` (2 n_sites,)."""
        if velocity is None:
            return self._rate.copy()
        rate = np.zeros(self.stepper.problem.mesh.n_cells)
        self._forces(self._checked_velocity(velocity), np.zeros(len(self.stepper.v)), rate, self.stepper.live_cells)
        return rate

    def _checked_velocity(self, velocity):
        self._prepare()
        velocity = np.ascontiguousarray(velocity, dtype=float)
        if velocity.shape != self.stepper.v.shape:
            raise InputError("velocity", velocity.shape, f"one value per site dof, shape {self.stepper.v.shape}")
        return velocity

    def _forces(self, velocity, out, rate_out, cells=None):
        """Forces over ``cells`` (default: the cells the kernel visits; dormant cells are at rest
        and give none, so the read-outs pass every live cell)."""
        stepper = self.stepper
        kernel = _VISCOUS_FORCES[(stepper.problem.mesh.nodes_per_cell, self._axisymmetric)]
        kernel(stepper.active_cells if cells is None else cells, stepper.cell_sites, stepper.cell_kind, self._grad,
               self._hoop, self._linear, self._quadratic, self._cap, velocity, out, rate_out)

    def _prepare_tables(self):
        # Releases of symmetry constraints change the codes without a rebuild(): the version tells.
        if self._stale or self._version != self.stepper.version:
            self._refresh()

    def _prepare(self):
        self._prepare_tables()
        if self.stepper.dt is None:               # not started: no step to limit against
            self._cap = np.full(self.stepper.problem.mesh.n_cells, np.inf)
            self._cap_key = None
        elif self._cap_key != (self.stepper.dt, self.limit_quadratic):
            self._refresh_cap()

    def apply(self, advanced: bool) -> None:
        stepper = self.stepper
        self._prepare()
        n_dof = len(stepper.v)
        if self._force_next is None or len(self._force_next) != n_dof:
            self._force_next = np.zeros(n_dof)
        force = self._force_next
        self._forces(stepper.v, force, self._rate)
        force_old = self._force
        if force_old is None or len(force_old) != n_dof:
            force_old = np.zeros(n_dof)
        _apply_forces(stepper.dof_code, stepper.v, stepper.a, stepper.inverse_mass, force, force_old,
                      float(stepper.dt), bool(advanced), self._out)
        stepper.add_kinetic(self._out[0])
        if advanced:
            stepper.add_external_work(self._out[1])
            self.dissipated += float(self._out[2])
            self._check_growth()
        # The current force becomes the old one; its buffer is reused for the next evaluation.
        self._force_next = self._force if self._force is not None and len(self._force) == n_dof else None
        self._force = force

    def _check_growth(self):
        """Stop a run whose dissipation grows without bound (module notes, "Stability")."""
        stepper = self.stepper
        put_in = abs(stepper.initial_energy) + abs(stepper.released) + abs(stepper.external_work)
        if math.isfinite(self.dissipated) and self.dissipated <= stepper.growth_cap * put_in:
            return
        raise StabilityError(
            f"numpy backend: unstable time integration at substep {stepper.step_index} (t = {stepper.time:.6g} s): "
            f"the energy dissipated by bulk viscosity, {self.dissipated:.3g} J, exceeds {stepper.growth_cap:.3g} x "
            f"the energy put in (initial + released + external work) {put_in:.3g} J; dt = {stepper.dt:.6g} s, "
            f"stability limit {stepper.critical_dt(released=True):.6g} s (element bound, with the viscosity); "
            "restore a checkpoint or use a smaller time.dt")

    def state(self):
        return (self.dissipated, None if self._force is None else self._force.copy())

    def set_state(self, state) -> None:
        self.dissipated, force = state
        self._force = None if force is None else force.copy()
        self._force_next = None
