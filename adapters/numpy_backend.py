"""The built-in reference backend: explicit central differences with a lumped mass, in process.

Degrees of freedom live on *sites*: mesh node ``n`` moves with site
``problem.tie[n]``. Elements gather displacements from, and scatter forces to,
sites through the node→site map, so releasing a tie only gives some nodes a
new site; nothing is reassembled. Before any release the solution equals that
of the ordinary conforming mesh to round-off.

Time stepping is central differences with a lumped mass M, v_{n+½} = v_{n-½} + Δt a_n,
u_{n+1} = u_n + Δt v_{n+½}, a_{n+1} = M⁻¹ (f_ext(t_{n+1}) − f_int(u_{n+1})), one substep a
single pass over the cells (the numba kernel of :mod:`icrit.adapters._numpy_kernel`). The
pass also yields the centroid stresses of the watched cells and the energies, so the
fracture criterion can read stresses every substep at no extra cost.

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
A cell whose sites are all at rest adds exactly zero force, strain energy and stress: the
kernel visits only the *active* cells, those a disturbance may have reached (option
``skip_dormant``, :meth:`NumpyBackend.active_cells`), with the same results bit for bit;
:mod:`icrit.adapters._numpy_dormant` describes how they grow and what that costs.

Substep passes
--------------
Forces other than K u, contact and bulk viscosity, are added after each kernel pass by the
passes of :mod:`icrit.adapters._passes` (:meth:`NumpyBackend.passes`), which see the
backend through a :class:`~icrit.adapters._passes.StepperState`.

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
``threads`` : int, default 1
    Threads of the stepping kernel (1 to the machine's cores). With more than one, each
    thread steps a contiguous chunk of the visited cells and the sites on the seams
    between chunks are summed after the chunks (:mod:`icrit.adapters._numpy_chunks`):
    the same results to round-off (the sums on the seams and of the energies run in
    another order), and none of them depends on how the threads are scheduled.
``solid_integration`` : {"full", "one_point"}, default "full"
    Hexahedra of solid runs: 2×2×2 Gauss points, or one point with the hourglass
    control of :mod:`icrit.discrete.fem3d` (its stiffness from the element itself, no
    coefficient; it does not lock in bending: 0.15 % against 23 % on the first bending
    frequency of a beam of 10 cubes). Tetrahedra are the same under both.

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

from icrit.adapters._numpy_chunks import ChunkPlan, chunk_plan
from icrit.adapters._numpy_dormant import ActiveCells, touch_masks

# The stiffness product under the name the stability limit below uses.
from icrit.adapters._numpy_kernel import stiffness_matvec, substeps
from icrit.adapters._passes import StepperState
from icrit.discrete import fem, fem3d, timestep
from icrit.discrete.dofs import DOF_FIXED, DOF_FREE, DOF_LOADED, cell_free_dofs, dof_codes, free_dofs
from icrit.discrete.loading import DISPLACEMENT, LoadModel, SteppedSchedule
from icrit.errors import InputError, SolverError, StabilityError, UnknownNameError
from icrit.model.loads import InitialVelocity, check_component
from icrit.run.backend import Backend, Energies, SolverStatus, register_backend

#: Safety factor callers apply to :meth:`NumpyBackend.critical_dt` when the user gives no step
#: (dt = SAFETY × critical_dt), so that the step stays clear of the limit itself.
SAFETY = 0.9

#: Options this backend understands, with their defaults.
OPTIONS = {"allow_unstable": False, "precision": "float64", "skip_dormant": True, "threads": 1,
           "solid_integration": "full"}

#: Integrations of hexahedra (option ``solid_integration``, :func:`icrit.discrete.fem3d.element_stiffness3d`).
SOLID_INTEGRATIONS = ("full", "one_point")

#: State precisions of the ``precision`` option and their numpy types.
PRECISIONS = {"float64": np.float64, "float32": np.float32}

#: Margin of the growth check over the bound S <= H / (1 - r²) that holds in a stable run
#: (S strain energy, H the leapfrog energy, r = Δt / Δt_crit).
GROWTH_MARGIN = 10.0

#: Strain energy, in multiples of the energy scale, at which a run forced above the stability
#: limit (``allow_unstable``) is stopped.
FORCED_GROWTH_CAP = 100.0


# Most substeps one kernel call takes (bounds the size of the load schedule).
_MAX_BLOCK = 65536
#: Cells whose stresses are evaluated at once outside the kernel (bounds the gathered arrays).
STRESS_BATCH = 65536

# Cells sharing a shape (node coordinates relative to node 0, on a grid of 2**-_KEY_BITS
# of the cell size) and a material share one element matrix.
_KEY_BITS = 40


#: The serial kernel's empty ghost arguments (no site is shared between chunks).
_NO_SLOT = np.zeros(0, dtype=np.int32)


# ======================================================================== helpers
def check_threads(value) -> int:
    """The ``threads`` option as an int in 1..the cores numba may use, or InputError."""
    import numba

    most = numba.config.NUMBA_NUM_THREADS  # type: ignore[attr-defined]  # set when numba loads its config
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)) or not 1 <= value <= most:
        raise InputError("numpy backend option threads", value,
                         f"an integer from 1 to {most} (the cores of this machine)")
    return int(value)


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

    features = frozenset({"contact", "bulk_viscosity", "initial_displacement", "axisymmetric", "several_materials",
                          "solid"})
    cell_fields = ("stress",)
    option_defaults = OPTIONS
    #: icrit bench backends: 4.7 ms per substep at 50k cells, criterion on.
    cell_steps_per_second = 1.0e7

    @classmethod
    def solver_status(cls) -> SolverStatus:
        """Built in: the versions of the libraries its kernels run on."""
        import numba

        return SolverStatus(True, "built in", f"numpy {np.__version__}, numba {numba.__version__}")

    @classmethod
    def check_options(cls, options: dict, defaults: dict | None = None) -> dict:
        """:meth:`Backend.check_options <icrit.run.backend.Backend.check_options>`, and ``threads``
        within the machine's cores (before a run builds or writes anything)."""
        checked = super().check_options(options, defaults)
        if "threads" in checked:
            check_threads(checked["threads"])
        return checked

    def __init__(self, problem, workdir, options=None, *, case_name: str = "", case_hash: str = ""):
        super().__init__(problem, workdir, options, case_name=case_name, case_hash=case_hash)
        opts = self.checked_options(self.option_defaults)
        self._allow_unstable = bool(opts["allow_unstable"])
        precision = opts["precision"]
        if precision not in PRECISIONS:
            raise InputError("numpy backend option precision", precision, "'float64' or 'float32'")
        self._dtype = PRECISIONS[precision]
        if not isinstance(opts["skip_dormant"], (bool, np.bool_)):
            raise InputError("numpy backend option skip_dormant", opts["skip_dormant"], "true or false")
        self._skip_dormant = bool(opts["skip_dormant"])
        self._threads = int(opts["threads"])
        if opts["solid_integration"] not in SOLID_INTEGRATIONS:
            raise InputError("numpy backend option solid_integration", opts["solid_integration"],
                             " or ".join(repr(r) for r in SOLID_INTEGRATIONS))
        self._solid_integration = opts["solid_integration"]
        self._plan: ChunkPlan | None = None      # the threaded kernel's chunks of the current order
        self._dormant = ActiveCells()            # tracks the active cells while some are dormant
        mesh = problem.mesh
        self._mesh = mesh
        self._analysis = problem.analysis
        #: Dofs per site: 2 on a plane or axisymmetric mesh, 3 on a solid one.
        self._dim = problem.dim
        self._n_stress = fem.n_stress_components(problem.analysis)
        self._nd = self._dim * mesh.nodes_per_cell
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
        self._dt_cache: dict[tuple[bool, int], float] = {}      # (released, topology version) -> limit
        self._site_of_node = _renumber(problem.tie, mesh.n_nodes)
        n_dof = self._dim * (int(self._site_of_node.max()) + 1 if mesh.n_nodes else 0)
        self._u = np.zeros(n_dof, dtype=self._dtype)
        self._v = np.zeros(n_dof, dtype=self._dtype)
        self._a = np.zeros(n_dof, dtype=self._dtype)
        self._f = np.zeros(n_dof, dtype=self._dtype)
        self._first = np.zeros(mesh.n_cells, dtype=np.uint8)
        self._last = np.zeros(mesh.n_cells, dtype=np.uint8)
        self._serial_parts = np.zeros((1, 10))
        self._serial_bounds = np.zeros(2, dtype=np.int64)      # one chunk: every visited cell
        self._serial_ghost_f = np.zeros((1, 0), dtype=self._dtype)
        self._passes = self._substep_passes(StepperState(self))
        self._rebuild()
        self.watch(None, ("xx", "yy"))

    def passes(self) -> tuple:
        """The substep passes of this run (contact, bulk viscosity), for their own read-outs."""
        return tuple(self._passes)

    def _substep_passes(self, stepper: StepperState) -> list:
        """Forces other than ``K u`` that the problem asks for (see :mod:`icrit.adapters._passes`),
        each seeing this backend through ``stepper``."""
        passes = []
        if self.problem.contacts and self._dim == 3:
            from icrit.adapters._contact3d import FaceContactPass
            passes.append(FaceContactPass(stepper, self.problem.contacts))
        elif self.problem.contacts:
            from icrit.adapters._contact import ContactPass
            passes.append(ContactPass(stepper, self.problem.contacts))
        if self.problem.viscosity is not None:
            from icrit.adapters._viscosity import ViscosityPass
            passes.append(ViscosityPass(stepper, self.problem.viscosity))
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
        nd = self._nd
        D_of_material = [fem.elasticity_matrix(m.E, m.nu, self._analysis) for m in problem.materials]
        rho_of_material = np.array([m.rho for m in problem.materials])
        # One table per kind: table[k, j, :nd] is column j of K_e (= row j: K_e is made exactly
        # symmetric, which the exact discrete energy balance relies on) and table[k, j, nd + c]
        # is S_e[c, j], S_e the centroid stress operator.
        width = nd + self._n_stress
        if self._dim == 3:
            # Solid rows padded with zeros to a multiple of 8 (32 for hexahedra, 24 for tetrahedra):
            # the kernel keeps one accumulator per entry, packed into vector registers.
            width = -(-width // 8) * 8
        self._table = np.zeros((n_kinds, nd, width), dtype=self._dtype)
        self._cell_mass = np.empty((n_kinds, nen))
        chunk = fem.CELL_BATCH
        for lo in range(0, n_kinds, chunk):
            rep = representative[lo:lo + chunk]
            mat = problem.material_of_cell[rep]
            D = np.stack([D_of_material[i] for i in mat]) if len(problem.materials) > 1 else D_of_material[0]
            if self._dim == 3:
                ke = fem3d.element_stiffness3d(xy[rep], D, mesh.cell_type, self._solid_integration)
                stress = fem3d.centroid_stress_operator3d(xy[rep], D)
                mass = fem3d.lumped_mass3d(xy[rep], rho_of_material[mat])
            else:
                ke = fem.element_stiffness(xy[rep], D, mesh.cell_type, self._analysis, problem.thickness)
                stress = fem.centroid_stress_operator(xy[rep], D, mesh.cell_type, self._analysis)
                mass = fem.lumped_mass(xy[rep], rho_of_material[mat], mesh.cell_type, self._analysis,
                                       problem.thickness)
            self._table[lo:lo + chunk, :, :nd] = 0.5 * (ke + ke.transpose(0, 2, 1))
            self._table[lo:lo + chunk, :, nd:nd + self._n_stress] = stress.transpose(0, 2, 1)
            self._cell_mass[lo:lo + chunk] = mass

    @property
    def _stiffness_table(self) -> np.ndarray:
        """Element stiffness matrices per kind, (n_kinds, nd, nd) (a view of the table)."""
        return self._table[:, :, :self._nd]

    def _build_loads(self):
        """Load patterns, constraints, prescribed-motion groups and initial conditions, from the
        shared load schedule (:class:`~icrit.discrete.loading.LoadModel`)."""
        loads = LoadModel(self.problem)
        # The schedule is kept; the per-node arrays only as far as they are needed here.
        self._schedule = loads.schedule
        self._stepped: SteppedSchedule | None = None
        self._node_loaded = loads.loaded
        pattern = loads.pattern
        self._terms = loads.terms                 # time functions of the nodal load terms
        self._load_coef = pattern.coef
        self._load_term = pattern.term
        self._load_node = pattern.node
        self._load_comp = pattern.comp
        self._groups = loads.groups               # (kind, history) of prescribed-motion groups
        self._node_group = loads.node_group
        self._node_symmetry = loads.symmetry.copy()          # released by release_constraint
        self._node_axis = loads.axis
        self._initial_velocity = [load for load in self.problem.loads if isinstance(load, InitialVelocity)]
        self._initial_displacement = loads.initial_displacement
        self._group_kind = loads.group_kind

    def _rebuild(self, alive_changed: bool = True):
        """Everything derived from the node→site map, the alive cells and the constraints."""
        mesh = self._mesh
        site = self._site_of_node
        n_sites = len(self._u) // self._dim
        self._cell_sites = np.ascontiguousarray(np.take(site, mesh.cells), dtype=np.int32)
        if alive_changed:
            cell_mass = self._cell_mass[self._ke_id] * self._alive[:, None]
            self._node_mass = np.bincount(mesh.cells.ravel(), weights=cell_mass.ravel(), minlength=mesh.n_nodes)
            self._live = np.ascontiguousarray(np.flatnonzero(self._alive), dtype=np.int32)
        self._mass = np.bincount(site, weights=self._node_mass, minlength=n_sites)
        self._inv_mass = np.divide(1.0, self._mass, out=np.zeros(n_sites), where=self._mass > 0).astype(self._dtype)
        self._load_dof = self._dim * site[self._load_node] + self._load_comp
        self._rebuild_codes()
        self._version += 1
        self._dt_cache = {}
        if self._dormant.tracking:
            self._dormant.track(self._live, self._cell_sites, n_sites)
            self._refresh_active(notify_passes=False)
        else:
            self._set_order(self._live)
        for p in self._passes:
            p.rebuild()

    # ================================================================ dormant cells
    def _set_order(self, order: np.ndarray) -> None:
        """The cells the kernel visits (ascending) and their first/last-use masks."""
        self._order = order
        touch_masks(order, self._cell_sites, len(self._u) // self._dim, self._first, self._last)

    def _refresh_active(self, notify_passes: bool = True) -> None:
        """Grow the active cells from the moving sites (:meth:`ActiveCells.update
        <icrit.adapters._numpy_dormant.ActiveCells.update>`) and tell the passes if they grew."""
        order = self._dormant.update(self.step_index, self._live, self._cell_sites, self._code, self._u, self._v,
                                     self._a, self._order, self._first, self._last)
        if order is None:
            return
        self._order = order
        if notify_passes:
            for p in self._passes:
                p.rebuild()

    def skips_dormant_cells(self) -> bool:
        """True if the kernel skips dormant cells in this run: option ``skip_dormant`` and every
        substep pass declares ``supports_dormant_cells = True`` (see :mod:`icrit.adapters._numpy_dormant`)."""
        return self._skip_dormant and all(p.supports_dormant_cells for p in self._passes)

    def active_cells(self) -> np.ndarray:
        """The cells the next substep computes (ascending; all live cells once the waves have
        reached every cell, or with ``skip_dormant=False``). A copy."""
        return self._order.copy()

    def _rebuild_codes(self):
        """The dof codes (:func:`icrit.discrete.dofs.dof_codes`) of the current sites, masses and constraints."""
        self._code = dof_codes(self._site_of_node, self._mass, loaded=self._node_loaded,
                               fixed=self._node_symmetry | self._node_axis, group=self._node_group, dim=self._dim)
        # Held dofs neither move nor accelerate.
        held = self._code == DOF_FIXED
        self._v[held] = 0.0
        self._a[held] = 0.0
        self._fext = np.zeros(len(self._u), dtype=self._dtype)

    # ================================================================ stability
    def critical_dt(self, released: bool = False) -> float:
        """Stability limit 2/ω_max of the explicit scheme, in s (no safety factor).

        ``released=False``: ω_max² is the largest eigenvalue of M⁻¹K of the current tied
        system without its held dofs (:func:`icrit.discrete.timestep.tied_limit`, matrix-free).
        ``released=True``: the element bound max_e ω_e, which holds whatever ties are
        released later (never larger than the tied limit; :func:`icrit.discrete.timestep.element_bound`).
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
        """2 / max_e ω_e over the live cells, each cell's held dofs left out (cells of one kind
        and one pattern of free dofs share one eigenproblem)."""
        cells = self._live
        return timestep.element_bound(self._stiffness_table, self._cell_mass, self._ke_id[cells],
                                      cell_free_dofs(self._cell_sites[cells], self._code, self._dim))

    def _global_dt(self) -> float:
        """2/ω_max of the tied system without its held dofs, K applied cell by cell (no matrix)."""
        y = np.zeros(len(self._u))

        def stiffness(x):
            stiffness_matvec(x, y, self._live, self._cell_sites, self._ke_id, self._table, self._dim)
            return y

        return timestep.tied_limit(stiffness, self._mass, free_dofs(self._code))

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
            self._dormant.stop()
            self._set_order(self._live)
            for p in self._passes:
                p.rebuild()
        limit = self.checked_stability_limit(dt, self._allow_unstable)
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
        if self.skips_dormant_cells() and len(self._live) > 0:
            self._dormant.track(self._live, self._cell_sites, len(self._u) // self._dim)
        dim = self._dim
        n_sites = len(self._u) // dim
        has_mass = self._mass > 0

        def site_means(node_values):
            out = np.zeros((n_sites, dim))
            for comp in range(dim):
                total = np.bincount(self._site_of_node, weights=self._node_mass * node_values[:, comp],
                                    minlength=n_sites)
                out[has_mass, comp] = total[has_mass] / self._mass[has_mass]
            return out.ravel()

        node_displacement = np.zeros((self._mesh.n_nodes, dim))
        if self._initial_displacement is not None:
            node_displacement = self._initial_displacement.evaluate(self._mesh.points)
            held = (self._node_symmetry | self._node_axis) & (np.abs(node_displacement) > 1e-9 * max(
                float(np.abs(node_displacement).max()), 1e-300))
            if held.any():
                node, comp = np.argwhere(held)[0]
                raise InputError("initial_displacement", f"u[{node}, {comp}] = {node_displacement[node, comp]:.3g} m "
                                 "on a symmetry plane or the axis", "0 on the held components")
        self._u[:] = site_means(node_displacement)
        for comp in range(dim):            # symmetry planes and the axis hold their component at 0
            nodes = np.flatnonzero(self._node_symmetry[:, comp] | self._node_axis[:, comp])
            self._u[dim * self._site_of_node[nodes] + comp] = 0.0
        # Initial velocity: the mass-weighted mean over the nodes of a site.
        node_velocity = np.zeros((self._mesh.n_nodes, dim))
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
            is_disp = self._group_kind[groups] == DISPLACEMENT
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
        dof_mass = np.repeat(self._mass, dim)[loaded]
        self._acc[2] = -dt * dt / 8.0 * (dof_mass @ (self._a[loaded].astype(float) ** 2))
        self._initial_energy = float(self._acc[0] + self._acc[1] - self._acc[2])

    def _stepped_schedule(self) -> SteppedSchedule:
        """The load schedule at this run's Δt, evaluated a chunk of substeps ahead."""
        dt = self._dt
        if dt is None:
            raise SolverError("numpy backend: call start(dt) before stepping")
        if self._stepped is None or self._stepped.dt != dt:
            self._stepped = SteppedSchedule(self._schedule, dt)
        return self._stepped

    def _term_values(self, steps: np.ndarray) -> np.ndarray:
        """Load-term values at the given step indices, shape (len(steps), n_terms)."""
        return self._stepped_schedule().terms(steps)

    def _group_velocities(self, half_steps: np.ndarray) -> np.ndarray:
        """Target velocity of each group over [t_h, t_{h+1}], shape (len(half_steps), n_groups)."""
        return self._stepped_schedule().velocities(half_steps)

    def _group_displacements(self, steps: np.ndarray) -> np.ndarray:
        """Target displacement of each displacement group at the given steps (0 for velocity
        groups, which the kernel does not read)."""
        return self._stepped_schedule().displacements(steps)

    def kernel_threads(self) -> int:
        """Threads the stepping kernel runs on (option ``threads``)."""
        return self._threads

    def _chunks(self) -> tuple:
        """The chunk arguments of the stepping kernel for the current cell order: one chunk of
        every visited cell (serial), or the :class:`~icrit.adapters._numpy_chunks.ChunkPlan` of
        the threads, made again whenever the order or the sites have changed."""
        if self._threads == 1:
            self._serial_bounds[1] = len(self._order)
            return (self._serial_bounds, self._first, self._last, None, _NO_SLOT, _NO_SLOT,
                    self._serial_ghost_f, self._serial_parts)
        plan = self._plan
        if plan is None or not plan.made_for(self._order, self._cell_sites):
            plan = self._plan = chunk_plan(self._order, self._cell_sites, len(self._u) // self._dim, self._dim,
                                           self._threads, self._dtype)
        return (plan.bounds, plan.first, plan.last, plan.ghost, plan.ghost_slot, plan.shared_sites,
                plan.ghost_f, plan.parts)

    def _kernel(self, n_steps, update, term_value, v_target, u_target):
        bounds, first, last, ghost, ghost_slot, shared_sites, ghost_f, parts = self._chunks()
        return substeps(self._mesh.nodes_per_cell, self._dim, self._dtype, self._threads,
                        n_steps, update, self._dt, self._order, bounds, self._cell_sites, self._ke_id, self._table,
                        first, last, ghost, ghost_slot, shared_sites, ghost_f, parts,
                        self._watch_slot, self._watch_comp, self._stress_out,
                        self._u, self._v, self._a, self._f, self._mass, self._inv_mass, self._code, self._fext,
                        self._load_dof, self._load_term, self._load_coef, term_value, self._group_kind,
                        v_target, u_target, self._acc, abs(self._initial_energy) + abs(self._released),
                        self._growth_cap)

    def _evaluate(self):
        """Forces, accelerations, stresses and energies at the current state (no step)."""
        if self._dormant.tracking:
            # The state may have changed anywhere (start, a change of topology): visit every cell
            # with a displaced site, then take a fresh margin from the evaluated state.
            self._refresh_active()
        m = self.step_index
        v_target = self._group_velocities(np.array([m, m]))
        self._kernel(1, False, self._term_values(np.array([m])), v_target, np.zeros((1, len(self._groups))))
        for p in self._passes:
            p.apply(advanced=False)
        if self._dormant.tracking:
            if self._passes:
                # The evaluation moves the sites one layer out; a pass may push any other.
                self._dormant.note_strays(self._a, 1)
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
        dormant = self._dormant
        while n_substeps > 0:
            # A substep pass must see every substep: then the kernel takes one at a time.
            n = 1 if self._passes else min(n_substeps, _MAX_BLOCK)
            if dormant.tracking:
                if dormant.due(self.step_index):
                    self._refresh_active()
                if dormant.tracking:
                    n = min(n, dormant.substeps_left(self.step_index))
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
            if dormant.tracking and self._passes:
                if dormant.note_strays(self._a, self.step_index - dormant.spread_step):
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
        u = self._u.reshape(-1, self._dim)
        for lo in range(0, len(cells), STRESS_BATCH):
            part = cells[lo:lo + STRESS_BATCH]
            u_loc = u[self._cell_sites[part]].reshape(len(part), -1)
            table = self._table[self._ke_id[part]][:, :, self._nd + components]
            out[lo:lo + STRESS_BATCH] = np.einsum("ejc,ej->ec", table, u_loc) * self._alive[part, None]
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

    def released_energy(self) -> float:
        """The energy booked as released so far, in J (``energies().released`` without the kinetic energy)."""
        return float(self._released)

    def _full_step_kinetic(self) -> float:
        """½ v_nᵀ M v_n with v_n = v_{n-½} + ½Δt a_n (the mean of the half-step velocities, the
        velocity :meth:`nodal_field` reports).

        A sum of squares, so never negative; it exceeds the leapfrog kinetic energy by exactly
        Δt²/8 aᵀMa (the passes' changes of a included), in float64 whatever the state precision.
        """
        v = self._v.reshape(-1, self._dim).astype(float) + (0.5 * (self._dt or 0.0)) * self._a.reshape(-1, self._dim)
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
        # np.take gathers whole rows (the same values as values[site_of_node], many times faster on a
        # large mesh: measured 3 ms against 50 ms for 6e5 rows).
        return np.take(values.reshape(-1, self._dim), self._site_of_node, axis=0)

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
        arrays = [*vars(self).values(), *vars(self._dormant).values()]
        total = {id(x): x.nbytes for x in arrays if isinstance(x, np.ndarray)}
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
        dim = self._dim
        u_old, v_old = self._u.reshape(-1, dim), self._v.reshape(-1, dim)
        if np.array_equal(origin[new_site], old_site):
            # Every new site comes from one old site (splits): copy, exactly.
            u_new, v_new = np.take(u_old, origin, axis=0), np.take(v_old, origin, axis=0)
        else:
            # Some sites merge nodes of different old sites: mass-weighted means (momentum conserved).
            weight = np.where(self._node_mass > 0, self._node_mass, 1e-300)
            total = np.bincount(new_site, weights=weight, minlength=n_new)
            u_new = np.empty((n_new, dim))
            v_new = np.empty((n_new, dim))
            for comp in range(dim):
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
        check_component(component, self._dim, "component")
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
        check_component(component, self._dim, "component")
        nodes = np.asarray(nodes, dtype=np.int64).ravel()
        dofs = self._dim * self._site_of_node[nodes] + component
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
        for p, p_state in zip(self._passes, state["passes"], strict=True):
            p.set_state(p_state)
        self._released = state["released"]
        self._last_change = state["last_change"]
        self.step_index = state["step"]
        if self._dormant.tracking:
            self._dormant.rescan()
            self._refresh_active()
        if np.array_equal(state["watch"], self._watch_slot):
            self._stress_out[:] = state["stress"]
        else:
            self._stress_out[:] = self._stress_of(self._watch_cells_arr, self._watch_comp)

    # ================================================================ traffic model
    def substep_traffic(self) -> dict[str, int]:
        """Bytes one substep's pass over the cells streams through memory, by array: a declared
        model, from the sizes and dtypes of this run's arrays.

        An array the pass reads counts its bytes once, one it writes once, one it reads and
        writes twice (``u``, ``v``, ``a``; the force ``f`` is cleared, summed and read back
        within the pass, its cache lines travelling in once and out once: twice too). The cell
        arrays (``order``, ``cell_sites``, ``ke_id``, ``first``, ``last``, ``watch_slot``) count
        the rows of the cells the pass visits (:meth:`active_cells`), the watched stresses
        ``stress_out`` (written) the rows of the visited watched cells, the site arrays (``u``,
        ``v``, ``a``, ``f``, ``code`` by dof, ``mass``, ``inv_mass`` by site) the sites of those
        cells, the element matrices ``table`` (read) all their kinds. Loaded dofs add their
        applied force (``fext``: written at the load's dofs, read at the loaded ones) and the
        load pattern (``loads``: read). Left out: the load schedule's rows and the targets of
        prescribed motion (a few numbers per substep), the reads the hardware makes of written
        cache lines (write-allocate; STREAM does not count them either) and the substep passes
        (contact, viscosity), which stream more. Per cell: the sum over the arrays divided by
        the number of cells.
        """
        cells = self._order
        dim = self._dim
        n_sites = len(self._u) // dim
        touched = np.zeros(n_sites, dtype=bool)
        touched[self._cell_sites[cells].ravel()] = True
        sites = int(np.count_nonzero(touched))

        def rows(array: np.ndarray, n_rows: int) -> int:
            # Bytes of n_rows rows (entries of a 1-D array) of ``array``.
            return array.nbytes // len(array) * n_rows if len(array) else 0

        n_visited = len(cells)
        watched = int(np.count_nonzero(self._watch_slot[cells] >= 0))
        loaded = int(np.count_nonzero(self._code.reshape(-1, dim)[touched] == DOF_LOADED))
        return {
            "order": rows(self._order, n_visited), "cell_sites": rows(self._cell_sites, n_visited),
            "ke_id": rows(self._ke_id, n_visited), "first": rows(self._first, n_visited),
            "last": rows(self._last, n_visited), "watch_slot": rows(self._watch_slot, n_visited),
            "stress_out": rows(self._stress_out, watched),
            "u": 2 * rows(self._u, dim * sites), "v": 2 * rows(self._v, dim * sites),
            "a": 2 * rows(self._a, dim * sites), "f": 2 * rows(self._f, dim * sites),
            "code": rows(self._code, dim * sites),
            "mass": rows(self._mass, sites), "inv_mass": rows(self._inv_mass, sites),
            "table": int(self._table.nbytes),
            "fext": self._fext.itemsize * (len(self._load_dof) + loaded),
            "loads": int(self._load_dof.nbytes + self._load_term.nbytes + self._load_coef.nbytes),
        }
