"""GetDP backend: implicit Newmark in a generated .pro, stepped from outside in blocks by restarts.

Every launch of ``getdp`` restarts ``TimeLoopNewmark`` (average acceleration, β = 1/4,
γ = 1/2, consistent mass) from the two last solutions, which the adapter writes into the
``.res`` file itself in GetDP's dof numbering (read from the ``.pre`` file). The state of
the run therefore lives in Python: displacements at the last two substeps, the ties, the
live cells and the constraints. A launch costs 0.3–4 s, so the backend advances in blocks
of ``block_substeps`` substeps (:mod:`icrit.run.blockstep`): it returns the displacements of
every substep (from the ``.res``), the watched stresses and the velocities, accelerations
and energies derived from them; when the criterion fires
inside a block the backend is set to the substep of the event from the block's frames,
so the event is resolved to one substep.

Ties and element death are the mesh itself (element connectivity by site; killed cells in
a region of their own that no equation uses), so a release or a kill rewrites the mesh and
renumbers the state (``ValueFromIndex`` on a ``ListFromFile`` mask was tried for the live
cells: GetDP 3.2 evaluated it with entity index 0 inside the formulation and warned
"Unknown entity index 0", giving a singular system); loads are the consistent edge (face)
integrals of the tractions, with the time functions tabulated at the substeps of the block.

When the problem has one load time function and no prescribed motion (every case but
``strength-rate``), each launch assembles the mass and stiffness once (``GenerateSeparate``),
factorises the iteration matrix once and only forms right-hand sides (``Update``,
``SolveAgain``): 8 ms per substep instead of ~200 ms on 13k nodes. ``Update`` weights the
load over three levels (¼, ½, ¼) as the Newmark recurrence wants; two details of its start
are handled here: the first launch starts from u_{-1} = u_0 - Δt v_0 + Δt²/2 a_0 (the
recurrence then begins as Newmark from a consistent a_0, to O(Δt³)), and later launches shift the
older restart solution so that GetDP's use of the time function at t_m for both earlier
levels leaves the equation unchanged (:meth:`GetDPBackend._restart_correction`; the same
shift undoes a restart's giving prescribed dofs at level m-1 their value of level m). Otherwise
(``reuse_matrix = false``, or several time functions, or prescribed motions) every step
reassembles with ``Generate`` and the loads are taken at the end of the step, as GetDP's
``TimeLoopNewmark`` does for source terms.

Differences from the explicit backends (numpy, FreeFEM): implicit Newmark with a
consistent mass is unconditionally stable and non-dissipative, but its waves travel
slower than the explicit lumped-mass ones at the same step (period elongation instead of
the explicit scheme's slight lead), so fronts arrive later by O((c Δt / h)²) and peaks
are smoothed; see ``tests/test_cross_backend.py`` for the measured effect.

Velocity and acceleration at substep n are the central differences of the displacements.
The energies are those the three-level recurrence conserves, at t_{n-½}: kinetic
½ v̇ᵀMv̇ with v̇ = (u_n - u_{n-1})/Δt, strain ½ ūᵀKū with ū = (u_n + u_{n-1})/2 (M, K
assembled by :mod:`icrit.discrete.fem`, :mod:`~icrit.discrete.fem3d` in 3D, with the same
quadrature as the .pro); the external work sums (f̄_k + r_k)ᵀ(u_{k+1} - u_{k-1})/2 over the
equations solved (loads and prescribed motions), so the energy balance checks GetDP's solves
to round-off. Both energies are physical (never negative) and their sum is the one the
recurrence conserves, so
``energy/conserved`` is ``kinetic + strain`` here (no gap to judge). Constraint forces
are the residuals, at the held dofs, of the equation GetDP solved centred on the substep
(so each launch runs one substep beyond its block, a look-ahead that is not kept); every
block keeps them as the nodal field ``reaction``. Solutions come back in GetDP's binary ``.res`` format (``-bin``).

Options
-------
``executable`` : str, default "getdp"
``timeout`` : float, default 60
    Seconds one launch may take before it is killed and SolverError raised.
``block_substeps`` : int, default 200
    Substeps per launch. A launch costs ~0.4 s (5k cells) to ~2.5 s (50k) besides its
    substeps; a block keeps four nodal fields per substep (200 substeps of 13k nodes: 170 MB).
``reuse_matrix`` : bool, default true
    Assemble and factorise once per launch when the loads allow it (see above).
``stresses`` : {"python", "getdp"}, default "python"
    Watched cell stresses as D B u at the centroids of GetDP's displacements, or printed
    by GetDP (``Format ElementTable``, Depth 0) at every substep: the same values, but the
    print costs ~25 ms per substep at 5k cells and ~350 ms at 50k.

Solid problems (3D)
-------------------
``Problem(..., "solid", ...)`` on a :class:`~icrit.model.volume_mesh.VolumeMesh` runs the same
scheme, restarts, ties, releases, kills and roll-back with three components per node
(the branches of ``templates/getdp/newmark.pro.j2`` for ``cells.solid``):

- Mesh file: gmsh 2.2 text, nodes with three coordinates; tetrahedra are gmsh element type 4,
  hexahedra type 5 (our node orders are gmsh's, volumes positive), the cells in the physical
  volumes ``watched``/``others``/``dead`` of :data:`REGIONS`; each loaded face group (split by
  normal for a pressure) a physical surface of triangles (type 2) or quadrangles (type 3);
  held and prescribed nodes physical points, one region per component (``fix_x``, ``fix_y``,
  ``fix_z``).
- Formulation: three nodal spaces Hx, Hy, Hz and the nine blocks ∫ ∇v_i · C_ij ∇u_j with
  (C_ij)_kl = λ δ_ik δ_jl + μ (δ_ij δ_kl + δ_il δ_jk), consistent mass ρ ∫ N_i N_j on each
  component. Quadrature: tetrahedra 4 Gauss points (exact for the mass; the strain is
  constant), faces 3; hexahedra 2×2×2 ``GaussLegendre`` (GetDP's ``Gauss`` offers 6, 14, 34
  or 77 points on a hexahedron, none of them the numpy backend's full integration), faces 2×2.
  The adapter's M and K (:func:`icrit.discrete.fem3d.element_stiffness3d`, "full"; consistent
  ρV/20 (1 + δ_ij) on tetrahedra, 2×2×2 Gauss on hexahedra) are GetDP's: the energy balance
  of the recurrence closes to round-off only then (tests/test_getdp_3d.py).
- Stresses: the six components in the numpy backend's order xx, yy, zz, yz, xz, xy, as
  σ_ab = (Σ_j C_aj ∇u_j)_b; D B u at the centroids (``stresses = "python"``) equals GetDP's
  ``Print[..., Depth 0, Format ElementTable]`` to 1e-12.
- Stability bound: from the discrete layer as in 2D (:func:`icrit.discrete.timestep.tied_limit`
  and ``element_bound`` with :func:`icrit.discrete.dofs.dof_codes`, held dofs left out, lumped
  masses of :func:`icrit.discrete.fem3d.lumped_mass3d`): equal to the numpy backend's to 1e-12
  before and after releases and kills (tests/test_getdp_3d.py), so the orchestrator picks the
  same substep on both.
- Against numpy (explicit leapfrog, lumped mass): wave-free motions (the strength-rate ramp)
  and quasi-static loads agree closely (the ramp's first fracture at the same substep; a slow
  traction's stresses within 0.13 % of σ = p and 0.04 % of each other). Under a sharp front the implicit
  consistent-mass scheme spreads the front ahead of the explicit one by about a cell, so the
  loaded cells of a pulse-threshold strip reach criterion (5) earlier by a fraction of the
  cell's transit time: measured -4.4 % at h = d, -0.75 % at d/2, -0.30 % at d/4.
- Cost (2 cores, shared): 3.3 ms per substep and ~1.1 s per launch besides its substeps at
  4.5k tetrahedra, 37 ms and ~18 s at 48k; the launch cost is GetDP's assembly and MUMPS's
  factorisation of the 3D iteration matrix (its fill-in grows much faster than in 2D), so
  solid runs want long blocks.

Limitations: one material per problem; plane strain, plane stress and solid (no axisymmetry).
"""

from __future__ import annotations

import math
import shlex
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from icrit.adapters._external import (
    DEFAULT_TIMEOUT,
    RunFolder,
    SolverProcess,
    alive_flags,
    check_timeout,
    find_executable,
    probe_solver,
    require_started,
)
from icrit.discrete import fem, fem3d, timestep
from icrit.discrete.dofs import cell_free_dofs, dof_codes, free_dofs, site_dofs
from icrit.discrete.loading import DISPLACEMENT, LoadModel
from icrit.errors import InputError, SolverError, UnknownNameError
from icrit.model.loads import check_component
from icrit.run.backend import (
    SOLID_STRESS_COMPONENTS,
    STRESS_COMPONENTS,
    Backend,
    Energies,
    SolverStatus,
    register_backend,
)
from icrit.run.blockstep import Frames
from icrit.templating import ScriptHeader, render

#: Options this backend understands, with their defaults.
OPTIONS = {"executable": "getdp", "timeout": DEFAULT_TIMEOUT, "block_substeps": 200, "reuse_matrix": True,
           "stresses": "python"}

#: Where the watched cell stresses come from (backend option ``stresses``).
STRESS_SOURCES = ("python", "getdp")

#: Newmark parameters (average acceleration: second order, unconditionally stable, no damping).
BETA, GAMMA = 0.25, 0.5

_COMPONENT_NAMES = {"xx": "sxx", "yy": "syy", "zz": "szz", "yz": "syz", "xz": "sxz", "xy": "sxy"}

#: Cell types of solid meshes this backend runs.
SOLID_CELL_TYPES = ("tet", "hex")

#: gmsh element types of the cells and of their boundary faces or edges, by cell type.
GMSH_CELL_TYPES = {"tri": 2, "quad": 3, "tet": 4, "hex": 5}
GMSH_BOUNDARY_TYPES = {"tri": 1, "quad": 1, "tet": 2, "hex": 3}


@dataclass(frozen=True)
class GetDPFiles:
    """Files the .pro reads (relative to the run folder)."""

    #: Tabulated time functions of the block.
    tables: str = "tables.pro"


@dataclass(frozen=True)
class GetDPRegions:
    """Physical region numbers of the mesh file (the .pro and the mesh writer both read them)."""

    watched: int = 1
    others: int = 2
    dead: int = 5
    fix_x: int = 3
    fix_y: int = 4
    fix_z: int = 6
    #: Loaded boundary region r is ``first_load + r``.
    first_load: int = 10
    #: The nodes of prescribed-motion group g are region ``first_group + g``.
    first_group: int = 100


#: The region numbers of every mesh file and .pro this backend writes.
REGIONS = GetDPRegions()


@dataclass(frozen=True)
class LoadTerm:
    """One loaded boundary region: a traction direction times a tabulated time function."""

    index: int
    region: int
    fx: float
    fy: float
    #: z component of the direction (0 in 2D).
    fz: float = 0.0


@dataclass(frozen=True)
class PrescribedGroup:
    """Nodes whose component ``component`` follows a tabulated displacement history."""

    index: int
    region: int
    component: int


@dataclass(frozen=True)
class GetDPLoads:
    terms: tuple
    groups: tuple


@dataclass(frozen=True)
class GetDPMaterial:
    lam: float
    mu: float
    rho: float
    thickness: float


@dataclass(frozen=True)
class NewmarkScheme:
    beta: float
    gamma: float
    #: The substep in s.
    dt: float
    #: Assemble and factorise once per launch (GenerateSeparate + Update + SolveAgain).
    reuse_matrix: bool


@dataclass(frozen=True)
class GetDPCells:
    """What the .pro needs to know of the cells."""

    #: Three displacement components (a solid mesh) rather than two.
    solid: bool
    #: Solid cells are hexahedra (2×2×2 Gauss-Legendre) rather than tetrahedra.
    hexahedra: bool


@dataclass(frozen=True)
class WatchSpec:
    #: GetDP post-processing quantities printed every substep.
    components: tuple


def _energy_triple(row: np.ndarray) -> tuple[float, float, float]:
    """(kinetic, strain, external) of one row of an (n, 3) energy table, as floats."""
    kinetic, strain, external = (float(x) for x in row)
    return kinetic, strain, external


@register_backend("getdp", "GetDP: implicit Newmark in a generated .pro, stepped in blocks by restarts")
class GetDPBackend(Backend):
    """GetDP backend (see the module notes)."""

    #: icrit bench backends: 109 ms per substep at 50k cells (implicit, consistent mass).
    cell_steps_per_second = 4.6e5
    option_defaults = OPTIONS
    #: A launch of n substeps returns the frames of every one (block stepping).
    records_frames = True
    #: One getdp run per advance of a block.
    coupling = "launch"
    #: Solid (3D) problems on tetrahedra and hexahedra (see the module notes).
    features = frozenset({"solid"})

    @classmethod
    def solver_status(cls) -> SolverStatus:
        """getdp on PATH and the version ``getdp --version`` prints."""
        return probe_solver("getdp", ["--version"], r"(\d+\.\d+(?:\.\d+)?)")

    def __init__(self, problem, workdir, options=None, *, case_name: str = "", case_hash: str = ""):
        super().__init__(problem, workdir, options, case_name=case_name, case_hash=case_hash)
        opts = self.checked_options(self.option_defaults)
        self.timeout = check_timeout(opts["timeout"])
        self.block_substeps = int(opts["block_substeps"])
        if self.block_substeps < 1:
            raise InputError("backend option block_substeps", opts["block_substeps"], "an integer >= 1")
        self.executable = find_executable("getdp", opts["executable"] if "executable" in self.options else None)
        if not isinstance(opts["reuse_matrix"], bool):
            raise InputError("backend option reuse_matrix", opts["reuse_matrix"], "true or false")
        if opts["stresses"] not in STRESS_SOURCES:
            raise UnknownNameError("backend option stresses", opts["stresses"], STRESS_SOURCES)
        self.stress_source = opts["stresses"]
        self._mesh = problem.mesh
        self._n = problem.mesh.n_nodes
        #: Components per node: 2 in plane and axisymmetric runs, 3 in solid ones.
        self._dim = problem.dim
        if self._dim == 3 and problem.mesh.cell_type not in SOLID_CELL_TYPES:
            raise InputError("mesh.cell_type (getdp)", problem.mesh.cell_type, "'tet' or 'hex'")
        self._loads = LoadModel(problem)
        # The matrix can be kept for a whole launch when nothing but one load time function
        # changes from step to step (GetDP's Update[] scales one right-hand side).
        schedule = self._loads.schedule
        self.reuse_matrix = bool(opts["reuse_matrix"]) and schedule.n_groups == 0 and schedule.n_terms <= 1
        self._shifted_solver = None
        self._reaction = np.zeros((problem.mesh.n_nodes, self._dim))
        self._work = 0.0
        self._released = 0.0
        self._energy: tuple[float, float, float] = (0.0, 0.0, 0.0)
        self._rates = {"velocity": np.zeros(self._dim * problem.mesh.n_nodes),
                       "acceleration": np.zeros(self._dim * problem.mesh.n_nodes)}
        self._tie = np.asarray(problem.tie, dtype=np.int64).copy()
        self._alive = np.ones(problem.mesh.n_cells, dtype=bool)
        self._symmetry = self._loads.fixed
        self._dt_cache: dict[tuple[bool, bytes, bytes, bytes], float] = {}
        self._dt = None
        self.step_index = 0
        self._folder = RunFolder(self.workdir, "getdp")
        self._launches = 0
        self.last_frames = None
        #: Wall seconds of every getdp launch.
        self.launch_seconds: list[float] = []
        self._edge_regions = self._split_load_edges()
        #: The watched stresses as one sparse operator on the node dofs (built when first needed).
        self._stress_operator: sp.csr_matrix | None = None
        self._build_matrices()
        self._assemble()
        self.watch(None, ("xx", "yy"))

    @property
    def _substep(self) -> float:
        """The substep in s; SolverError before :meth:`start`."""
        return require_started(self._dt, "getdp")

    # ================================================================ model
    def _material(self) -> GetDPMaterial:
        m = self.problem.materials[0]
        lam = m.E * m.nu / (1 - m.nu**2) if self.problem.analysis == "plane_stress" else m.lame_lambda
        return GetDPMaterial(lam=lam, mu=m.shear_modulus, rho=m.rho, thickness=float(self.problem.thickness))

    def _split_load_edges(self):
        """Loaded edges (faces in 3D) grouped by (term, traction direction): one boundary region each.

        Returns (term index, boundary entities (k, nodes per entity), direction of 3 components).
        The terms are numbered as :class:`icrit.discrete.loading.LoadModel` numbers them: a
        pressure is one term, each given component of a traction one.
        """
        from icrit.model.loads import Pressure, Traction

        mesh = self._mesh
        solid = self._dim == 3
        regions = []            # (term index, edges or faces, (fx, fy, fz))
        term = 0
        for load in self.problem.loads:
            if isinstance(load, Pressure):
                if solid:
                    entities = mesh.faces_of(load.group)
                    normal = fem3d.face_load_weights3d(mesh.points[entities])[1]
                else:
                    entities = mesh.edges_of(load.group)
                    normal = fem.edge_outward_normals(mesh.points[entities[:, 0]], mesh.points[entities[:, 1]])
                    normal = np.column_stack([normal, np.zeros(len(normal))])
                # One region per normal: the traction of a pressure is -p n.
                keys = np.round(normal, 12)
                for key in np.unique(keys, axis=0):
                    same = np.all(keys == key, axis=1)
                    regions.append((term, entities[same], tuple(-float(k) + 0.0 for k in key)))
                term += 1
            elif isinstance(load, Traction):
                entities = mesh.faces_of(load.group) if solid else mesh.edges_of(load.group)
                for comp, history in enumerate((load.tx, load.ty, load.tz)):
                    if history is not None:
                        regions.append((term, entities, tuple(float(c == comp) for c in range(3))))
                        term += 1
        return regions

    def _build_matrices(self):
        """Consistent mass and stiffness on the mesh nodes (for energies), as the .pro integrates them."""
        mesh, m = self._mesh, self.problem.materials[0]
        if self._dim == 3:
            self._build_matrices_3d()
            return
        xy = mesh.points[mesh.cells]
        D = fem.elasticity_matrix(m.E, m.nu, self.problem.analysis)
        self._ke = fem.element_stiffness(xy, D, mesh.cell_type, self.problem.analysis, self.problem.thickness)
        points, weights = fem.quadrature(mesh.cell_type, self.problem.analysis)
        if mesh.cell_type == "tri":      # the .pro integrates triangles with 3 Gauss points
            points, weights = np.array([[1 / 6, 1 / 6], [2 / 3, 1 / 6], [1 / 6, 2 / 3]]), np.full(3, 1 / 6)
        N, dN = fem.shape_functions(mesh.cell_type, points)
        J = np.einsum("qia,eib->eqab", dN, xy)
        det = J[..., 0, 0] * J[..., 1, 1] - J[..., 0, 1] * J[..., 1, 0]
        self._me = m.rho * self.problem.thickness * np.einsum("eq,q,qi,qj->eij", det, weights, N, N)

    def _build_matrices_3d(self):
        """Solid cells: the stiffness of :func:`icrit.discrete.fem3d.element_stiffness3d` (the
        .pro's rule: one point on a tetrahedron, exact; 2×2×2 Gauss on a hexahedron) and the
        consistent scalar mass ρ ∫ N_i N_j dV (exact: ρV/20 (1 + δ_ij) on a tetrahedron, 2×2×2
        Gauss on a hexahedron, as the .pro integrates it)."""
        mesh, m = self._mesh, self.problem.materials[0]
        xyz = mesh.points[mesh.cells]
        D = fem3d.elasticity_matrix_3d(m.E, m.nu)
        self._ke = fem3d.element_stiffness3d(xyz, D, mesh.cell_type, "full")
        if mesh.cell_type == "tet":
            volume = np.abs(np.linalg.det(xyz[:, 1:] - xyz[:, :1])) / 6.0
            self._me = m.rho * volume[:, None, None] / 20.0 * (np.ones((4, 4)) + np.eye(4))
            return
        points, weights = fem3d.quadrature3d("hex", "full")
        N, dN = fem3d.shape_functions3d("hex", points)
        det = np.linalg.det(np.einsum("qia,eib->eqab", dN, xyz))
        self._me = m.rho * np.einsum("eq,q,qi,qj->eij", det, weights, N, N)

    def _cell_dofs(self) -> np.ndarray:
        """Node dofs ``dim n + c`` of every cell, interleaved as the element matrices."""
        cells = self._mesh.cells
        return fem3d.cell_dofs3d(cells) if self._dim == 3 else fem.cell_dofs(cells)

    def _assemble(self):
        """Stiffness K and consistent mass M of the live cells on the mesh-node dofs."""
        mesh, d = self._mesh, self._dim
        nen = mesh.nodes_per_cell
        alive = self._alive.astype(float)[:, None, None]
        dofs = self._cell_dofs()
        me = np.zeros((mesh.n_cells, d * nen, d * nen))
        for c in range(d):                       # the same scalar mass on every component
            me[:, c::d, c::d] = self._me
        self._K = fem.assemble(self._ke * alive, dofs, d * self._n)
        self._M = fem.assemble(me * alive, dofs, d * self._n)

    # ================================================================ stability
    def critical_dt(self, released: bool = False) -> float:
        """The stability limit of the explicit scheme on this mesh, in s, as the numpy backend
        computes it (:mod:`icrit.discrete.timestep`: lumped mass, held dofs left out).

        Implicit Newmark is unconditionally stable; this value only sets the substep the
        orchestrator chooses, so that every backend samples the criterion alike.
        ``released=False``: 2/ω_max of the current tied system (Lanczos on GetDP's own assembled
        stiffness); ``released=True``: the element bound, valid whatever ties are released later.
        """
        key = (bool(released), self._tie.tobytes(), self._alive.tobytes(), self._symmetry.tobytes())
        if key not in self._dt_cache:
            node_mass = fem.node_masses(self.problem, self._alive)
            site_mass = np.bincount(self._tie, weights=node_mass, minlength=self._n)
            code = dof_codes(self._tie, site_mass, loaded=self._loads.loaded, fixed=self._symmetry,
                             group=self._loads.node_group, dim=self._dim)
            if released:
                mesh, m = self._mesh, self.problem.materials[0]
                xyz = mesh.points[mesh.cells]
                mass = fem3d.lumped_mass3d(xyz, m.rho) if self._dim == 3 else \
                    fem.lumped_mass(xyz, m.rho, mesh.cell_type, self.problem.analysis, self.problem.thickness)
                live = self._alive
                limit = timestep.element_bound(self._ke[live], mass[live],
                                               cell_free=cell_free_dofs(self._tie[mesh.cells[live]], code,
                                                                        self._dim))
            else:
                S = self._site_sum()
                limit = timestep.tied_limit(S @ self._K @ S.T, site_mass, free_dofs(code))
            self._dt_cache[key] = limit
        return self._dt_cache[key]

    # ================================================================ files
    def _site_nodes(self):
        """Mesh of sites: GetDP node tag = site + 1; the nodes used by live cells or constraints."""
        return np.unique(self._tie)

    def _write_mesh(self):
        mesh = self._mesh
        site = self._tie
        sites = self._site_nodes()
        lines = ["$MeshFormat", "2.2 0 8", "$EndMeshFormat", "$Nodes", str(len(sites))]
        pts = np.zeros((len(sites), 3))
        pts[:, :self._dim] = mesh.points[sites]
        lines += [f"{s + 1} {x!r} {y!r} {z!r}" for s, (x, y, z) in zip(sites.tolist(), pts.tolist(), strict=True)]
        lines.append("$EndNodes")
        elements = []
        # Our node orders are gmsh's (volume_mesh: VTK/gmsh order, positive volumes).
        gmsh_type = GMSH_CELL_TYPES[mesh.cell_type]
        boundary_type = GMSH_BOUNDARY_TYPES[mesh.cell_type]
        watched = np.zeros(mesh.n_cells, dtype=bool)
        watched[self._watch_cells_arr] = True
        conn = site[mesh.cells] + 1
        for e in range(mesh.n_cells):
            region = (REGIONS.watched if watched[e] else REGIONS.others) if self._alive[e] else REGIONS.dead
            elements.append(f"{e + 1} {gmsh_type} 2 {region} {region} " + " ".join(map(str, conn[e])))
        tag = mesh.n_cells
        for r, (_, entities, _) in enumerate(self._edge_regions):
            region = REGIONS.first_load + r
            for nodes in (site[entities] + 1).tolist():
                tag += 1
                elements.append(f"{tag} {boundary_type} 2 {region} {region} " + " ".join(map(str, nodes)))
        node_sets = self._constraint_nodes()
        for region, nodes in node_sets:
            for s in nodes.tolist():
                tag += 1
                elements.append(f"{tag} 15 2 {region} {region} {s + 1}")
        lines += ["$Elements", str(len(elements))] + elements + ["$EndElements"]
        self._folder.file("mesh.msh").write_text("\n".join(lines) + "\n")

    def _orphans(self) -> np.ndarray:
        """Sites no live cell touches: held fixed (no stiffness, no mass)."""
        live_nodes = np.unique(self._mesh.cells[self._alive])
        used = np.zeros(self._n, dtype=bool)
        used[self._tie[live_nodes]] = True
        sites = self._site_nodes()
        return sites[~used[sites]]

    def _constraint_nodes(self):
        """(region, site ids) of the fixed-x, fixed-y and prescribed-motion point regions."""
        site = self._tie
        orphans = self._orphans()
        out = []
        for comp, region in enumerate((REGIONS.fix_x, REGIONS.fix_y, REGIONS.fix_z)[:self._dim]):
            fixed = np.unique(np.concatenate([site[np.flatnonzero(self._symmetry[:, comp])], orphans]))
            out.append((region, fixed))
        for g in range(self._loads.schedule.n_groups):
            nodes = np.nonzero(self._loads.node_group == g)[0]
            out.append((REGIONS.first_group + g, np.unique(site[nodes])))
        return out

    def _group_component(self, g) -> int:
        comps = np.unique(np.nonzero(self._loads.node_group == g)[1])
        if len(comps) != 1:
            raise InputError("prescribed motion", g, "one component per prescribed-motion group (getdp backend)")
        return int(comps[0])

    def _write_tables(self, first_step: int, last_step: int):
        """Time functions tabulated at the substeps first_step - 1 .. last_step + 1."""
        dt = self._substep
        steps = np.arange(first_step - 1, last_step + 2)
        times = steps * dt
        lines = [f"block_times() = {{{', '.join(map(repr, times.tolist()))}}};"]
        tv = self._loads.schedule.term_values(times)
        term_of_region = [r[0] for r in self._edge_regions]
        for r, term in enumerate(term_of_region):
            lines.append(f"term{r}_values() = {{{', '.join(map(repr, tv[:, term].tolist()))}}};")
            lines.append(f"Term{r}[] = InterpolationLinear[$Time]{{ListAlt[block_times(), term{r}_values()]}};")
        if self.reuse_matrix:
            factor = tv[:, 0] if self._loads.schedule.n_terms else np.zeros(len(times))
            lines.append(f"load_values() = {{{', '.join(map(repr, factor.tolist()))}}};")
            lines.append("LoadFactor[] = InterpolationLinear[$Time]{ListAlt[block_times(), load_values()]};")
        for g in range(self._loads.schedule.n_groups):
            motion = self._group_motion(steps, g)
            lines.append(f"motion{g}_values() = {{{', '.join(map(repr, motion.tolist()))}}};")
            lines.append(f"Motion{g}[] = InterpolationLinear[$Time]{{ListAlt[block_times(), motion{g}_values()]}};")
        self._folder.file(GetDPFiles().tables).write_text("Function {\n" + "\n".join(lines) + "\n}\n")

    def _group_motion(self, steps, g) -> np.ndarray:
        """Displacement of group g at ``steps``: its history, or the sum of the half-step velocities."""
        kind, history = self._loads.groups[g]
        dt = self._substep
        if kind == DISPLACEMENT:
            return np.broadcast_to(np.asarray(history(steps * dt), dtype=float), steps.shape).copy()
        top = int(steps.max())
        v = self._loads.schedule.group_velocities(np.arange(0, max(top, 0) + 1), dt)[:, g]
        cumulative = np.concatenate([[0.0], np.cumsum(v * dt)])
        out = np.empty(len(steps))
        # Before the first substep the group moves back along its velocity of the half step -1.
        before = -dt * float(self._loads.schedule.group_velocities(np.array([-1]), dt)[0, g])
        for i, s in enumerate(steps.tolist()):
            out[i] = cumulative[s] if s >= 0 else before
        return out

    def _script(self):
        terms = tuple(LoadTerm(index=r, region=REGIONS.first_load + r, fx=fx, fy=fy, fz=fz)
                      for r, (_, _, (fx, fy, fz)) in enumerate(self._edge_regions))
        groups = tuple(PrescribedGroup(index=g, region=REGIONS.first_group + g, component=self._group_component(g))
                       for g in range(self._loads.schedule.n_groups))
        context = {"regions": REGIONS, "loads": GetDPLoads(terms=terms, groups=groups),
                   "material": self._material(), "files": GetDPFiles(),
                   "scheme": NewmarkScheme(BETA, GAMMA, self._dt, self.reuse_matrix),
                   "cells": GetDPCells(solid=self._dim == 3, hexahedra=self._mesh.cell_type == "hex"),
                   "watch": WatchSpec(tuple(_COMPONENT_NAMES[c] for c in self._watch_components)
                                      if len(self._watch_cells_arr) and self.stress_source == "getdp" else ())}
        header = ScriptHeader(case=self.case_name, case_hash=self.case_hash, solver="GetDP", comment="//",
                              rerun=f"cd {shlex.quote(str(self._folder.path))} && "
                                    "getdp newmark.pro -msh mesh.msh -restart -bin -setnumber tmax T -v 2")
        self._folder.write_script("newmark.pro", render("getdp/newmark.pro.j2", context, header))

    def _run(self, args, label):
        argv = [self.executable, "newmark.pro", "-msh", "mesh.msh", *args, "-v", "2"]
        import time as wallclock

        started = wallclock.perf_counter()
        process = SolverProcess(argv, self._folder, label,
                                rerun_note="Run from the run folder; newmark.res holds the two solutions the "
                                           "last launch restarted from, plus what it computed.")
        code = process.wait(self.timeout)
        self.launch_seconds.append(wallclock.perf_counter() - started)
        self._launches += 1
        if code != 0:
            raise process.failure("failed")
        text = process.stderr_path.read_text(errors="replace") + process.stdout_path.read_text(errors="replace")
        if "Error" in text:
            raise process.failure("reported an error")
        return process

    def _prepare(self):
        """Mesh, script and dof numbering for the current topology (a -pre run)."""
        self._write_mesh()
        self._write_tables(0, 1)
        self._script()
        process = self._run(["-pre", "Dynamics"], "getdp-pre")
        self._read_dofs(process)
        self._shifted_solver = None
        self._topology_ready = True

    def _read_dofs(self, process):
        """Unknown number of every (component, site) from the .pre file."""
        text = self._folder.file("newmark.pre").read_text()
        block = [ln for ln in text.split("$DofData")[1].split("$EndDofData")[0].split("\n")[1:] if ln.strip()]
        start = None
        for i, line in enumerate(block):     # "n_dofs n_unknowns", followed by exactly n_dofs lines
            parts = line.split()
            if len(parts) == 2 and parts[0].isdigit() and int(parts[0]) == len(block) - i - 1:
                start = i
                break
        if start is None:
            raise SolverError("GetDP's .pre file is not in the expected layout", process.logs)
        n_dofs, n_unknowns = (int(x) for x in block[start].split())
        index = np.full((self._n, self._dim), -1, dtype=np.int64)
        spaces = []
        for line in block[start + 1:start + 1 + n_dofs]:
            fields = line.split()
            basis, entity, kind = int(fields[0]), int(fields[1]), int(fields[3])
            if basis not in spaces:
                spaces.append(basis)
            if kind == 1:
                index[entity - 1, spaces.index(basis)] = int(fields[4]) - 1
        if len(spaces) != self._dim or index.max() + 1 != n_unknowns:
            raise SolverError("GetDP's .pre file is not in the expected layout", process.logs)
        self._unknown = index
        self._n_unknowns = n_unknowns

    def _write_res(self, solutions):
        """A .res file holding ``solutions`` [(time, step, node-dof vector)] in GetDP's numbering."""
        lines = ["$ResFormat /* written by icrit */", "1.1 0", "$EndResFormat"]
        known = self._unknown >= 0
        for t, step, u in solutions:
            values = np.zeros(self._n_unknowns)
            node_u = u.reshape(-1, self._dim)[self._site_nodes()]
            idx = self._unknown[self._site_nodes()]
            values[idx[known[self._site_nodes()]]] = node_u[known[self._site_nodes()]]
            lines += ["$Solution  /* DofData #0 */", f"0 {t!r} 0 {step}"]
            lines += [repr(x) for x in values.tolist()]
            lines.append("$EndSolution")
        self._folder.file("newmark.res").write_text("\n".join(lines) + "\n")

    def _read_res(self, process, expected):
        """(time, unknowns) of every solution in the .res: the two written here (text) and those
        GetDP appended (binary, ``-bin``: a header line, then n float64, then a newline)."""
        data = self._folder.file("newmark.res").read_bytes()
        size = 8 * self._n_unknowns
        out = []
        position = data.find(b"$Solution")
        try:
            while position >= 0:
                start = data.index(b"\n", position) + 1              # past "$Solution  /* ... */"
                body = data.index(b"\n", start) + 1                  # past "0 time 0 step"
                time_value = float(data[start:body].split()[1])
                if data[body + size:body + size + 13] == b"\n$EndSolution":
                    values = np.frombuffer(data, dtype="<f8", count=self._n_unknowns, offset=body)
                    stop = body + size + 13
                else:
                    stop = data.index(b"$EndSolution", body)
                    values = np.array(data[body:stop].split(), dtype=float)
                if values.size != self._n_unknowns or not np.all(np.isfinite(values)):
                    raise ValueError
                out.append((time_value, values))
                position = data.find(b"$Solution", stop)
        except (ValueError, IndexError):
            raise SolverError("GetDP wrote a malformed or non-finite solution", process.logs) from None
        if len(out) != expected:
            raise SolverError(f"GetDP wrote {len(out)} solutions where {expected} were expected", process.logs)
        return out

    def _node_vector(self, values, step) -> np.ndarray:
        """Node-dof vector from unknowns, with the constrained values (0 or the prescribed motion)."""
        u = np.zeros((self._n, self._dim))
        site_u = np.zeros((self._n, self._dim))
        known = self._unknown >= 0
        site_u[known] = values[self._unknown[known]]
        for g in range(self._loads.schedule.n_groups):
            comp = self._group_component(g)
            nodes = np.flatnonzero(self._loads.node_group[:, comp] == g)
            site_u[self._tie[nodes], comp] = self._group_motion(np.array([step]), g)[0]
        u[:] = site_u[self._tie]
        return u.ravel()

    # ================================================================ stepping
    def start(self, dt: float) -> None:
        dt = float(dt)
        if not (math.isfinite(dt) and dt > 0):
            raise InputError("time.dt", dt, "a substep > 0 s")
        self._dt = dt
        self.step_index = 0
        self._assemble()
        # u_{-1} and u_0 of the three-level Newmark recurrence: u_0 = 0 (displacement groups on
        # their histories), u_{-1} = u_0 - dt v_0.
        v0 = np.zeros((self._n, self._dim))
        site = self._tie
        mass = np.asarray(self._M.sum(axis=1)).ravel().reshape(-1, self._dim)[:, 0]
        for c in range(self._dim):
            momentum = np.bincount(site, weights=mass * self._loads.initial_velocity[:, c], minlength=self._n)
            total = np.bincount(site, weights=mass, minlength=self._n)
            v0[:, c] = np.divide(momentum, total, out=np.zeros(self._n), where=total > 0)[site]
        v0[self._symmetry] = 0.0
        self._topology_ready = False
        u0 = self._prescribed_only(0)
        um1 = self._prescribed_only(-1)
        free = self._free_mask()
        um1 = np.where(free, u0 - dt * v0.ravel(), um1)
        a0 = np.zeros(self._dim * self._n)
        if self.reuse_matrix:
            # The three-level recurrence starts as Newmark from (u_0, v_0, a_0) when
            # u_{-1} = u_0 - dt v_0 + dt²/2 a_0 with M a_0 = f_0 - K u_0 (GetDP's Update gives
            # the level -1 the load of t = 0); without the a_0 term a load present at t = 0
            # acts 1.5 times over the first step.
            a0 = self._solve_sites(self._M, self._load_vector(0.0) - self._K @ u0)
            um1 = um1 + 0.5 * dt * dt * a0
        self._history: list[np.ndarray] = [um1, um1, u0]      # u_{n-2}, u_{n-1}, u_n (node dofs)
        self._rates = {"velocity": np.where(free, v0.ravel(), 0.0), "acceleration": a0}
        self._reaction = np.zeros((self._n, self._dim))
        self._stress = np.zeros((len(self._watch_cells_arr), len(self._watch_components)))
        self._work = 0.0
        self._released = 0.0
        self._update_energy()

    def _prescribed_only(self, step) -> np.ndarray:
        u = np.zeros((self._n, self._dim))
        for g in range(self._loads.schedule.n_groups):
            comp = self._group_component(g)
            nodes = np.flatnonzero(self._loads.node_group[:, comp] == g)
            u[nodes, comp] = self._group_motion(np.array([step]), g)[0]
        return u.ravel()

    def _free_mask(self) -> np.ndarray:
        held = self._symmetry.copy()
        held |= self._loads.node_group >= 0
        return ~held.ravel()

    def _update_energy(self):
        kinetic, strain = self._half_step_energy(self._history[1], self._history[2])
        self._energy = (float(kinetic[0]), float(strain[0]), self._work)

    def advance(self, n_substeps: int = 1) -> None:
        """Advance ``n_substeps`` substeps in one launch; per-substep results in :attr:`last_frames`.

        The launch runs one substep further (a look-ahead, not kept): the constraint forces at
        substep k are those of the three-level equation centred on k, which needs u_{k+1}.
        """
        dt = require_started(self._dt, "getdp")
        n = int(n_substeps)
        if n < 0:
            raise InputError("n_substeps", n_substeps, "an integer >= 0")
        if n == 0:
            return
        if not self._topology_ready:
            self._prepare()
        m = self.step_index
        for comp in self._watch_components:
            path = self._folder.file(f"{_COMPONENT_NAMES[comp]}.txt")
            if path.exists():
                path.unlink()
        self._write_tables(m, m + n + 1)
        older = self._history[1] + self._restart_correction(m)
        self._write_res([((m - 1) * dt, m - 1, older), (m * dt, m, self._history[2])])
        process = self._run(["-restart", "-bin", "-setnumber", "tmax", repr((m + n + 1 - 1e-6) * dt)], "getdp")
        solutions = self._read_res(process, n + 3)[2:]
        stress = self._read_stress(process, n + 1)[:n] if self.stress_source == "getdp" else None
        sequence = list(self._history)             # u_{m-2}, u_{m-1}, u_m, then the block and the look-ahead
        for k, (_, values) in enumerate(solutions):
            sequence.append(self._node_vector(values, m + k + 1))
        seq = np.array(sequence)
        u_all = seq[3:n + 3]
        if stress is None:
            stress = self._stress_of(u_all)
        # Central differences at each substep (the look-ahead gives u_{k+1}): second order
        # at t_k, where one-sided differences would lag by Δt/2 and Δt.
        velocity = (seq[4:n + 4] - seq[2:n + 2]) / (2 * dt)
        acceleration = (seq[4:n + 4] - 2 * seq[3:n + 3] + seq[2:n + 2]) / dt**2
        # Residuals of the equations centred on m .. m+n: the first n give the work done over
        # the block, the last n the constraint forces of its substeps.
        residual = self._residuals(seq[1:], m - 1)
        work = self._work + np.cumsum(self._work_increments(seq[1:n + 3], residual[:n], m))
        energy = np.column_stack([*self._half_step_energy(seq[2:n + 2], seq[3:n + 3]), work])
        reaction = self._held_only(residual[1:])
        self._work = float(work[-1])
        self._history = [seq[n], seq[n + 1], seq[n + 2]]
        self.step_index = m + n
        steps = np.arange(m + 1, m + n + 1)
        self.last_frames = Frames(steps=steps, times=steps * dt, stress=stress, energy=energy,
                                  released=self._released,
                                  nodal={"displacement": u_all.reshape(n, -1, self._dim),
                                         "velocity": velocity.reshape(n, -1, self._dim),
                                         "acceleration": acceleration.reshape(n, -1, self._dim),
                                         "reaction": reaction},
                                  conserved=energy[:, 0] + energy[:, 1])
        self._stress = np.ascontiguousarray(stress[-1])
        self._energy = _energy_triple(energy[-1])
        self._reaction = reaction[-1]
        self._rates = {"velocity": velocity[-1], "acceleration": acceleration[-1]}
        self._block_sequence = (m, seq)

    def restore_frame(self, k: int) -> bool:
        """The state after substep ``k`` of the last block, from its frames (no relaunch).

        The state of this backend is the displacements of three levels, all of which the block
        kept; the constraint forces of substep k used the block's u_{k+1} as a rerun would.
        """
        frames = self.last_frames
        if frames is None or not 0 <= int(k) < frames.n:
            return False
        stress, nodal, conserved = frames.stress, frames.nodal, frames.conserved
        if stress is None or nodal is None or conserved is None:    # advance always records them
            return False
        k = int(k)
        m, seq = self._block_sequence
        j = k + 3                                   # seq[j] = u_{m+k+1}
        self._history = [seq[j - 2], seq[j - 1], seq[j]]
        self.step_index = m + k + 1
        self._stress = np.ascontiguousarray(stress[k])
        self._energy = _energy_triple(frames.energy[k])
        self._work = self._energy[2]
        self._reaction = nodal["reaction"][k]
        self._rates = {name: nodal[name][k].ravel() for name in ("velocity", "acceleration")}
        self.last_frames = Frames(steps=frames.steps[:k + 1], times=frames.times[:k + 1],
                                  stress=stress[:k + 1], energy=frames.energy[:k + 1],
                                  released=frames.released,
                                  nodal={name: value[:k + 1] for name, value in nodal.items()},
                                  conserved=conserved[:k + 1])
        return True

    # ================================================================ site-level algebra
    def _load_vector(self, t) -> np.ndarray:
        """External nodal force at time(s) ``t`` (node dofs; shape (2n,) or (len(t), 2n))."""
        times = np.atleast_1d(np.asarray(t, dtype=float))
        values = self._loads.schedule.term_values(times) @ self._loads.patterns.T if self._loads.schedule.n_terms \
            else np.zeros((len(times), self._dim * self._n))
        return values[0] if np.ndim(t) == 0 else values

    def _averaged_load(self, steps: np.ndarray) -> np.ndarray:
        """The load f̄_k the equation centred on each of ``steps`` carries (node dofs, (len, 2n)).

        Update[]: ¼ f_{k+1} + ½ f_k + ¼ f_{k-1}, with f_{-1} = f_0 (GetDP's start; u_{-1} is
        chosen for it). Generate: the load at the end of the step, f_{k+1}.
        """
        dt = self._substep
        steps = np.asarray(steps, dtype=float)
        if not self.reuse_matrix:
            return self._load_vector((steps + 1) * dt)
        return 0.25 * (self._load_vector((steps + 1) * dt) + 2 * self._load_vector(steps * dt)
                       + self._load_vector(np.maximum(steps - 1, 0) * dt))

    def _site_sum(self):
        """Sparse S summing node dofs onto the dofs of their sites (dim n x dim n)."""
        size = self._dim * self._n
        rows = site_dofs(self._tie, self._dim)
        return sp.csr_matrix((np.ones(size), (rows, np.arange(size))), shape=(size, size))

    def _free_site_dofs(self) -> np.ndarray:
        """Site dofs GetDP solves for (not held, not prescribed, touched by a live cell), bool (2n,)."""
        free = np.zeros((self._n, self._dim), dtype=bool)
        free[self._site_nodes()] = True
        free &= ~self._site_mask(self._symmetry | (self._loads.node_group >= 0))
        free[self._orphans()] = False
        return free.ravel()

    def _site_mask(self, node_mask: np.ndarray) -> np.ndarray:
        """Site dofs (by site index, shape (n, dim)) of which some node's dof is flagged in ``node_mask``."""
        out = np.zeros((self._n, self._dim), dtype=bool)
        for comp in range(self._dim):
            out[self._tie[np.flatnonzero(node_mask[:, comp])], comp] = True
        return out

    def _site_solver(self, matrix):
        import scipy.sparse.linalg as spla

        free = self._free_site_dofs()
        S = self._site_sum()
        reduced = (S @ matrix @ S.T).tocsr()[free][:, free].tocsc()
        return free, S, spla.splu(reduced)

    def _solve_sites(self, matrix, rhs, solver=None) -> np.ndarray:
        """x (node dofs, equal on the nodes of a site, 0 where held) with (S A Sᵀ)_ff x_f = (S rhs)_f."""
        free, S, lu = solver or self._site_solver(matrix)
        x = np.zeros(self._dim * self._n)
        b = S @ rhs
        if free.any():
            x[free] = lu.solve(b[free])
        return x.reshape(-1, self._dim)[self._tie].ravel()

    def _restart_correction(self, m: int) -> np.ndarray:
        """Change of the free dofs of u_{m-1} that makes the first step of a launch exact.

        A restart gives level m-1 two values of level m:

        - Update[] takes the time function at t_m for both earlier levels, so the first step
          carries (g_m - g_{m-1})/4 of the load pattern F too much (right-hand side +).
        - Prescribed dofs at level m-1 get their value of level m (measured: the residuals
          of the first step vanish exactly with that assumption), which adds
          -A_fp (u^p_m - u^p_{m-1}) with A = M/Δt² + K/4.

        u_{m-1} enters the first step only through -A u_{m-1}, so shifting its free dofs by
        δ = -A_ff⁻¹ [(g_{m-1} - g_m)/4 · F + A_fp (u^p_m - u^p_{m-1})] restores the
        three-level equation exactly (one sparse solve, factorised once per topology).
        """
        dt = self._substep
        rhs = np.zeros(self._dim * self._n)
        if self.reuse_matrix and m > 0 and self._loads.schedule.n_terms:
            g = self._loads.schedule.term_values(np.array([(m - 1) * dt, m * dt]))
            rhs += (g[0, 0] - g[1, 0]) / 4.0 * self._loads.patterns[:, 0]
        if self._loads.schedule.n_groups:
            shift = self._prescribed_only(m) - self._prescribed_only(m - 1)
            if np.any(shift):
                rhs += self._shifted_matrix() @ shift
        if not np.any(rhs):
            return rhs
        if self._shifted_solver is None:
            self._shifted_solver = self._site_solver(self._shifted_matrix())
        return -self._solve_sites(None, rhs, self._shifted_solver)

    def _shifted_matrix(self):
        """A = M/Δt² + K/4: how u_{m-1} enters the equation centred on m (node dofs)."""
        return self._M / self._substep**2 + 0.25 * self._K

    def _residuals(self, seq: np.ndarray, m: int) -> np.ndarray:
        """Residuals of the three-level equations centred on the substeps m+1 .. of ``seq``.

        ``seq`` = [u_m, u_{m+1}, ..., u_{m+n+1}] (node dofs). The residual at k is
        M (u_{k+1} - 2u_k + u_{k-1})/Δt² + K (u_{k+1} + 2u_k + u_{k-1})/4 - f̄_k summed onto the
        sites, with f̄_k the load the equation GetDP solved carried (Update: ¼, ½, ¼ of three
        levels; Generate: f_{k+1}). It vanishes at the free dofs (to the solver's precision)
        and is the constraint force at the held ones. Shape (n, n_nodes, dim), by site index.
        """
        dt = self._substep
        n = len(seq) - 2
        second = (seq[2:] - 2 * seq[1:-1] + seq[:-2]) / dt**2
        mean = 0.25 * (seq[2:] + 2 * seq[1:-1] + seq[:-2])
        load = self._averaged_load(np.arange(m + 1, m + n + 1))
        residual = (self._M @ second.T + self._K @ mean.T).T - load
        return (self._site_sum() @ residual.T).T.reshape(n, self._n, self._dim)

    def _held_only(self, residual: np.ndarray) -> np.ndarray:
        """Constraint forces (n, n_nodes, dim) from site residuals: a node gets its site's where held."""
        site = np.where(self._site_mask(self._symmetry)[None], residual, 0.0)
        return site[:, self._tie, :]

    def _half_step_energy(self, before: np.ndarray, after: np.ndarray) -> tuple:
        """Kinetic and strain energy at the half steps between rows of ``before`` and ``after``.

        The three-level recurrence conserves exactly E_{k+½} = ½ v̇ᵀ M v̇ + ½ ūᵀ K ū with
        v̇ = (u_{k+1} - u_k)/Δt and ū = (u_{k+1} + u_k)/2: multiplying the equation centred
        on k by (u_{k+1} - u_{k-1})/2 gives E_{k+½} - E_{k-½} = (f̄_k + r_k)ᵀ (u_{k+1} - u_{k-1})/2,
        with r_k the constraint forces (no work at held dofs, which do not move).
        """
        before, after = np.atleast_2d(before), np.atleast_2d(after)
        rate = (after - before) / self._substep
        mean = 0.5 * (after + before)
        kinetic = 0.5 * np.einsum("ij,ij->i", rate, (self._M @ rate.T).T)
        strain = 0.5 * np.einsum("ij,ij->i", mean, (self._K @ mean.T).T)
        return kinetic, strain

    def _work_increments(self, seq: np.ndarray, residual: np.ndarray, m: int) -> np.ndarray:
        """Work of the loads and of the prescribed motions over each step of the energy balance.

        ``seq`` = [u_{m-1}, u_m, ..., u_{m+n}], ``residual`` those of the equations centred on
        m .. m+n-1: increment k is (f̄_k + r_k)ᵀ (u_{k+1} - u_{k-1})/2, r_k at prescribed dofs
        only (the free dofs' residuals are GetDP's solver error: leaving them out is what
        makes the balance a check).
        """
        n = len(seq) - 2
        stride = seq[2:] - seq[:-2]
        load = self._averaged_load(np.arange(m, m + n))
        prescribed = self._site_mask(self._loads.node_group >= 0)
        site_stride = stride.reshape(n, self._n, self._dim)     # a site's node is the site index itself
        reaction_work = np.einsum("kij,kij->k", np.where(prescribed[None], residual, 0.0), site_stride)
        return 0.5 * (np.einsum("ki,ki->k", load, stride) + reaction_work)

    def _stress_of(self, u_all: np.ndarray) -> np.ndarray:
        """Watched centroid stresses (n, n_watched, n_components) of the node displacements.

        σ = D B u at each cell's centroid (:func:`icrit.discrete.fem.centroid_stress_operator`), the
        value GetDP's ``Print[..., Depth 0, Format ElementTable]`` gives (backend option
        ``stresses = "getdp"``; the two agree to round-off, see the tests), without a
        post-processing pass over the watched cells at every substep.
        """
        if self._stress_operator is None:
            mesh, m, d = self._mesh, self.problem.materials[0], self._dim
            cells = self._watch_cells_arr
            xy = mesh.points[mesh.cells[cells]]
            if d == 3:
                S = fem3d.centroid_stress_operator3d(xy, fem3d.elasticity_matrix_3d(m.E, m.nu))
            else:
                D = fem.elasticity_matrix(m.E, m.nu, self.problem.analysis)
                S = fem.centroid_stress_operator(xy, D, mesh.cell_type, self.problem.analysis)
            rows_of = [self._stress_names.index(c) for c in self._watch_components]
            S = S[:, rows_of, :]                                    # (nw, nc, dim nen)
            dofs = self._cell_dofs()[cells]
            nc, width = len(rows_of), dofs.shape[1]
            rows = np.repeat(np.arange(len(cells) * nc), width)
            cols = np.repeat(dofs[:, None, :], nc, axis=1).ravel()
            self._stress_operator = sp.csr_matrix((S.ravel(), (rows, cols)), shape=(len(cells) * nc, d * self._n))
        n = len(u_all)
        stress = (self._stress_operator @ u_all.T).T.reshape(n, len(self._watch_cells_arr), len(self._watch_components))
        return stress * self._alive[self._watch_cells_arr][None, :, None]

    def _read_stress(self, process, n) -> np.ndarray:
        nw = len(self._watch_cells_arr)
        out = np.zeros((n, nw, len(self._watch_components)))
        if nw == 0:
            return out
        position = np.full(self._mesh.n_cells + 1, -1, dtype=np.int64)
        position[self._watch_cells_arr + 1] = np.arange(nw)
        for j, comp in enumerate(self._watch_components):
            path = self._folder.file(f"{_COMPONENT_NAMES[comp]}.txt")
            try:
                text = path.read_text()
            except OSError:
                raise SolverError(f"GetDP wrote no {path.name}", process.logs) from None
            numbers = text.split()
            k, i = 0, 0
            try:
                while i < len(numbers) and k < n:
                    count = int(numbers[i])
                    pairs = np.array(numbers[i + 1:i + 1 + 2 * count], dtype=float).reshape(count, 2)
                    out[k, position[pairs[:, 0].astype(np.int64)], j] = pairs[:, 1]
                    i += 1 + 2 * count
                    k += 1
            except (ValueError, IndexError):
                raise SolverError(f"GetDP wrote a malformed {path.name}", process.logs) from None
            if k != n:
                raise SolverError(f"GetDP wrote {k} stress tables to {path.name} where {n} were expected",
                                  process.logs)
        out *= self._alive[self._watch_cells_arr][None, :, None]
        return out

    # ================================================================ output
    @property
    def _stress_names(self) -> tuple:
        """The stress components of this run, in the order of the centroid stress operator."""
        return SOLID_STRESS_COMPONENTS if self._dim == 3 else STRESS_COMPONENTS

    def watch(self, cells, components=("xx", "yy")) -> None:
        n_cells = self._mesh.n_cells
        allowed = SOLID_STRESS_COMPONENTS if self._dim == 3 else STRESS_COMPONENTS[:3]
        components = tuple(components)
        for comp in components:
            if comp not in allowed:
                raise UnknownNameError("stress component (getdp)", comp, allowed)
        cells_arr = np.arange(n_cells) if cells is None else np.unique(np.asarray(cells, dtype=np.int64).ravel())
        if cells is not None and len(cells_arr) != len(np.asarray(cells).ravel()):
            raise InputError("watch.cells", "repeated cell", "distinct cell indices")
        order = np.arange(n_cells) if cells is None else np.asarray(cells, dtype=np.int64).ravel()
        super().watch(cells, components)
        self._watch_cells_arr = order
        self._watch_components = components
        self._stress_operator = None
        self._stress = np.zeros((len(order), len(components)))
        self._topology_ready = False

    def element_stress(self) -> np.ndarray:
        return self._stress

    def energies(self) -> Energies:
        """Kinetic, strain (both at t_{n-½}, see the module notes), external work and released energy;
        the recurrence conserves kinetic + strain itself, so that is also the conserved energy."""
        kinetic, strain, external = self._energy
        return Energies(kinetic=kinetic, strain=strain, external=external, released=self._released,
                        conserved=kinetic + strain)

    def nodal_field(self, name: str) -> np.ndarray:
        if name not in ("displacement", "velocity", "acceleration"):
            raise UnknownNameError("nodal field", name, ("displacement", "velocity", "acceleration"))
        values = self._history[2] if name == "displacement" else self._rates[name]
        return np.array(values, copy=True).reshape(-1, self._dim)

    def constraint_force(self, nodes, component):
        """Force the held dofs exert at the sites of ``nodes`` after the last substep, in N.

        From the equation GetDP solved centred on that substep (see :meth:`_reactions`):
        consistent mass, so the inertia of the free neighbours counts too. Free dofs give 0.
        """
        check_component(component, self._dim, "component")
        nodes = np.asarray(nodes, dtype=np.int64).ravel()
        return self._reaction[nodes, component].copy()

    # ================================================================ topology
    def set_tie(self, tie) -> None:
        tie = np.asarray(tie, dtype=np.int64).copy()
        if tie.shape != (self._n,):
            raise InputError("tie", tie.shape, f"one site index per node, shape ({self._n},)")
        if np.array_equal(tie, self._tie):
            return
        # A node takes the state of its new site's node (unchanged where sites only split);
        # what merging sites lose is booked as released.
        self._tie = tie
        self._topology_ready = False
        if self._dt is None:                     # not started: no state yet
            return
        before = sum(self._energy[:2])
        self._history = [h.reshape(-1, self._dim)[tie].ravel() for h in self._history]
        self._update_energy()
        self._released += before - sum(self._energy[:2])

    def release_constraint(self, nodes, component: int) -> None:
        check_component(component, self._dim, "component")
        nodes = np.asarray(nodes, dtype=np.int64).ravel()
        self._symmetry[nodes, component] = False
        self._topology_ready = False

    def set_alive(self, alive) -> None:
        alive = alive_flags(alive, self._mesh.n_cells)
        if np.array_equal(alive, self._alive):
            return
        before = sum(self._energy[:2])
        self._alive = alive.copy()
        self._assemble()
        self._topology_ready = False
        # Killed cells carry no stress from now on, as on the numpy backend (a new array: the
        # current one may be a row of the last block's frames).
        self._stress = self._stress * alive[self._watch_cells_arr][:, None]
        if self._dt is None:
            return
        # The killed cells take their kinetic and strain energy with them: booked as released.
        self._update_energy()
        self._released += before - sum(self._energy[:2])

    # ================================================================ roll-back
    def resume_refusal(self) -> str:
        """``""``: :meth:`checkpoint` is plain arrays and numbers (the solution history the next
        launch restarts from, ties, energies, rates), and :meth:`restore` of a new started
        instance continues the run from it (equal to the uninterrupted one bit for bit in the
        resume tests)."""
        return ""

    def checkpoint(self) -> dict:
        return {"history": [h.copy() for h in self._history], "step": self.step_index,
                "tie": self._tie.copy(), "alive": self._alive.copy(), "symmetry": self._symmetry.copy(),
                "stress": self._stress.copy(), "energy": self._energy, "reaction": self._reaction.copy(),
                "work": self._work, "released": self._released,
                "rates": {name: value.copy() for name, value in self._rates.items()}}

    def restore(self, state: dict) -> None:
        if not (np.array_equal(state["tie"], self._tie) and np.array_equal(state["alive"], self._alive)
                and np.array_equal(state["symmetry"], self._symmetry)):
            self._tie = state["tie"].copy()
            self._alive = state["alive"].copy()
            self._symmetry = state["symmetry"].copy()
            self._assemble()
            self._topology_ready = False
        self._history = [h.copy() for h in state["history"]]
        self.step_index = state["step"]
        self.last_frames = None
        self._reaction = state["reaction"].copy()
        self._rates = {name: value.copy() for name, value in state["rates"].items()}
        self._stress = state["stress"].copy()
        self._energy = state["energy"]
        self._work = state["work"]
        self._released = state["released"]

    def close(self) -> None:
        """Nothing runs between launches; kept for the protocol."""
