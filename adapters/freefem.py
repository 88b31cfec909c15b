"""FreeFEM backend: one persistent FreeFem++ process per run, stepped through named pipes.

The generated script (``templates/freefem/stepper.edp.j2``) assembles the stiffness and the
lumped mass of linear triangles in the discontinuous, vertex-placed P1 space of
``Element_P1dc1`` and steps explicit central differences on *sites*: ``T = N Z`` maps the
site dofs to the Vd dofs, ``N`` (fixed) the Vd dofs to the mesh-node dofs, ``Z`` the 0/1
tie matrix of the couple sets. A release changes a few entries of ``Z`` (one batched update
per substep); element death sets a P0 mask in the forms and reassembles. Plane strain,
plane stress and axisymmetric runs; a quad mesh is solved on its triangles (each quad cut
along its diagonal 0-2), and the stress of a quad is the area mean of its two triangles.
Axisymmetric forms use the numpy backend's three-point interior rule (its points never lie on
the axis r = 0, where FreeFEM's built-in qf7pT and qf2pT evaluate 1/r), the hoop stress is
taken at the centroids, and u_r is held on the axis, so meshes touching the axis run.

Solid runs (``problem.dim == 3``) are solved on linear tetrahedra, with three dofs per site
(``3 s + c``); a hexahedral mesh is refused (:meth:`FreeFemBackend.refuse_unsupported`): cut
into tetrahedra it would be another discretisation than the numpy backend's trilinear one.
What was settled, and measured with FreeFEM 4.9:

- The mesh goes to FreeFEM in medit's ``.mesh`` format (``mesh.mesh``), which the built-in
  ``readmesh3`` reads (no plugin): one vertex per position (split nodes merged, as in 2D),
  each tetrahedron with its material index + 1 as region label, the boundary triangles of the
  merged mesh with their face group as label (rank of the group's name among the sorted names
  + 1, 0 for a face in no group). Labels are for reading the mesh only: the loads come as
  nodal forces.
- ``Element_P1dc1`` also defines ``P1dc3d1``, discontinuous P1 on tetrahedra with its dofs at
  the vertices, numbered ``12 t + 4 c + i`` (component c at local vertex i of tetrahedron t:
  checked at every launch against the dofs' coordinates). The built-in ``P1dc`` of a mesh3
  puts its dofs slightly inside the tetrahedron (2.5e-5 to 7.5e-5 of an edge from the
  vertices, on a unit cube's tetrahedra), where a 0/1 tie map would be wrong; with ``P1dc3d1`` the gather
  ``T = N Z`` is exact and ``T' Kd T`` is the conforming stiffness to round-off (1e-15).
- Stiffness and mass are integrated with the centroid rule ``qfV1``, exact for constant
  strains and for the row sums ρV/4 of the consistent mass; the six stresses per cell are
  centroid operators in the numpy backend's order ``xx, yy, zz, yz, xz, xy``
  (:data:`icrit.run.backend.SOLID_STRESS_COMPONENTS`). Loads (face forces of
  :func:`icrit.discrete.fem3d.face_load_weights3d`, through the load schedule), masses, dof
  codes and the stability bound come from the discrete layer, as in 2D.
- On the same tetrahedra the FreeFEM and numpy states agree to ~4e-14 after 50 substeps,
  and after releases and element death; the criterion's first events come at the same times
  (tests/test_freefem_3d.py). At 5·10⁴ tetrahedra the script starts in ~5 s (assembly 1.8 s,
  ``T' Kd T`` 1.5 s).

One *round* (``advance``) is one command line on ``cmd.fifo``, carrying the load values of its
substeps inline, and one acknowledgement on ``ack.fifo``; the round's results (the energies of
every substep and the watched stresses, ``int64 n`` then ``float64[n]`` per vector, written by
FreeFEM's ``bfstream`` in one call) are rewritten in place at the start of ``results.bin``,
which Python maps into memory: :meth:`element_stress` is a view of the file's pages, with no
copy and no parsing. The watched stresses are one sparse operator applied to the site
displacements, built once per topology or watch change, with its rows in (cell, component)
order, so that the product is already the table :meth:`element_stress` returns. Only the
watched cells and components are transferred every round; nodal fields and constraint forces
are fetched when asked for (once per state) through the binary pipe ``data.fifo``, restricted
to :meth:`FreeFemBackend.watch_nodes` and to the asked dofs. Bulk inputs (state, masks,
ties, ...) go through files.

The scheme, loads and energy bookkeeping are those of the numpy reference backend
(:mod:`icrit.adapters.numpy_backend`), so that on a triangle mesh both give the same
numbers to round-off; the loads are applied as the same consistent nodal forces. The one
difference: the script sums the leapfrog kinetic product of the conserved energy, not the
physical kinetic energy ½ v_nᵀMv_n, which is therefore NaN here (``energy/kinetic``).

Contact (``problem.contacts``) is the numpy backend's :class:`~icrit.adapters._contact.ContactPass`,
run in Python on a :class:`~icrit.adapters._contact.ContactSites` view of the contact sites (the
slaves' and the master surfaces' sites, renumbered when the ties change): after every substep
(rounds of one substep then; a block of n is n rounds, with the frames of each) and every
re-evaluation, ``pick`` fetches u, v, a of those sites (their masses after a change of the
sites), the pass solves the forces, and ``accel`` sets the changed accelerations in the script,
which recomputes its leapfrog kinetic energy with them. Energies as in the numpy backend: the
contact's work is ``dissipated``, the part of it the script books as work of the loads at
loaded dofs is taken back out of ``external``; a roll-back restores the pass's state and the
accelerations with the contact forces. Costs about two more pipe round trips per substep
(1.4 s for the 600 substeps of ``three-point-bend`` on triangles, against 0.5 s on numpy).

Files in ``<workdir>/freefem/``: ``stepper.edp`` (the script, with a header naming the
icrit version, case and case hash), ``mesh.msh`` (``mesh.mesh`` in solid runs), the input
data files, the pipes,
``command.txt`` (the exact command), ``freefem.stdout.log`` / ``freefem.stderr.log``,
``RERUN.txt`` (how to run the kept script by hand).

Options
-------
``executable`` : str, default "FreeFem++"
    The FreeFem++ binary (a name on PATH or a path).
``timeout`` : float, default 60
    Seconds to wait for any one answer (start-up included) before the process is killed
    and :class:`~icrit.errors.SolverError` raised.
``allow_unstable`` : bool, default False
    Accept a step above the stability limit.
``block_substeps`` : int, default 8
    Substeps per round when the orchestrator steps in blocks (:mod:`icrit.run.blockstep`); an
    event inside a round is resolved to its substep by a roll-back and a rerun. A round
    costs ~0.3 ms of coupling (command, two wake-ups) besides the transfer of its stresses:
    rounds of 8 substeps halve the overhead at 50k cells (``icrit bench backends``). Rules
    that read nodal fields (the crack cases' J integral) step one substep at a time.

Examples
--------
A body in uniform motion keeps its kinetic energy; nodal transfers restricted to a few nodes
(the other rows come back NaN), and FreeFEM's own clock:

>>> import tempfile, shutil
>>> from icrit.model.mesh import rectangle
>>> from icrit.model.materials import get_material
>>> from icrit.model.problem import Problem
>>> from icrit.model.loads import InitialVelocity
>>> from icrit.adapters.freefem import FreeFemBackend
>>> problem = Problem(rectangle(1.0, 0.5, 4, 2, cell_type="tri"), (get_material("pmma-ballistic"),),
...                   "plane_strain", (InitialVelocity((1.0, 0.0)),))
>>> if shutil.which("FreeFem++"):
...     with FreeFemBackend(problem, tempfile.mkdtemp()) as backend:
...         backend.start(0.9 * backend.critical_dt())
...         backend.advance(10)
...         e = backend.energies()
...         backend.watch_nodes([0, 14])
...         backend.advance_compute_only(20)
...         v = backend.nodal_field("velocity")
...         ok = (abs(e.conserved - 0.5 * 1180.0 * 0.5) < 1e-9
...               and bool(np.allclose(v[[0, 14]], [[1.0, 0.0]] * 2)) and bool(np.isnan(v[1]).all())
...               and backend.solver_clocks()["substeps"] == 30)
... else:
...     ok = True
>>> ok
True
"""

from __future__ import annotations

import math
import mmap
import os
import re
import shlex
import time as wallclock
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from icrit.adapters._external import (
    DEFAULT_TIMEOUT,
    PipeChannel,
    RunFolder,
    SolverProcess,
    alive_flags,
    check_timeout,
    find_executable,
    forget_files,
    hanging_nodes,
    merge_coincident,
    probe_solver,
    read_vector,
    require_started,
    triangulate_cells,
    write_vector,
)
from icrit.discrete import fem, fem3d, timestep
from icrit.discrete.dofs import DOF_FIXED, DOF_LOADED, cell_free_dofs, dof_codes, free_dofs, site_dofs
from icrit.discrete.loading import DISPLACEMENT, LoadModel
from icrit.errors import InputError, SolverError, StabilityError, UnknownNameError
from icrit.model.loads import check_component
from icrit.model.volume_mesh import TET_FACES
from icrit.run.backend import Backend, Energies, SolverStatus, register_backend
from icrit.run.blockstep import Frames
from icrit.templating import ScriptHeader, render

#: Stress modes of the script's ``step`` command: energies only; the watched stresses of every
#: substep; evaluated at every substep but only the last substep's sent (for benchmarks).
_NO_STRESS, _EVERY_STRESS, _LAST_STRESS = 0, 1, 2
#: Selection slots of the script's ``pick`` command: watched nodes, constraint-force dofs, contact sites.
_NODE_SLOT, _FORCE_SLOT, _CONTACT_SLOT = 0, 1, 2
#: Views of the mapped results file for one layout of round results: the vector sizes, the
#: mapping they view, the float64 views of the vectors, the whole mapping as int64, the
#: position of each vector's length field.
_MappedResults = tuple[tuple[int, ...], mmap.mmap, list[np.ndarray], np.ndarray, list[int]]

#: The script's stress operators (Vd -> P0) in the order of the backends' stress components:
#: plane runs, axisymmetric runs (with the hoop stress), solid runs (``xx, yy, zz, yz, xz, xy``).
STRESS_OPERATORS = {2: ("Sxx", "Syy", "Sxy"), "axisymmetric": ("Sxx", "Syy", "Sxy", "Stt"),
                    3: ("Sxx", "Syy", "Szz", "Syz", "Sxz", "Sxy")}

#: Options this backend understands, with their defaults.
OPTIONS = {"executable": "FreeFem++", "timeout": DEFAULT_TIMEOUT, "allow_unstable": False, "block_substeps": 8}

#: The plugins the generated script loads (``load "..."``); the folder that holds them is the
#: one FreeFEM is pointed to (:func:`plugin_folder`).
PLUGINS = ("Element_P1dc1", "bfstream", "qf11to25")


def _holds_plugins(folder: Path) -> bool:
    return all((folder / f"{name}.so").is_file() for name in PLUGINS)


def _preference_folders(pref: Path) -> list:
    """The absolute ``loadpath`` folders a FreeFEM preference file names (``loadpath += "..."``;
    a relative one, such as ``"./"``, is relative to the script's folder, not a plugin folder)."""
    try:
        text = pref.read_text(errors="replace")
    except OSError:
        return []
    found = [Path(m.group(1)) for m in re.finditer(r'^\s*loadpath\s*\+?=\s*"([^"]*)"', text, re.MULTILINE)]
    return [folder for folder in found if folder.is_absolute()]


def plugin_folder(executable: str) -> str:
    """The folder of FreeFEM's plugins (:data:`PLUGINS`), for ``FF_LOADPATH``.

    Found, in this order: the folders of an ``FF_LOADPATH`` already in the environment (kept
    as given when one holds the plugins); the folders the preference files name
    (``/etc/freefem++.pref``, ``<prefix>/etc/freefem++.pref``); the installed layouts
    ``<prefix>/lib/freefem++`` (Debian's packages) and ``<prefix>/lib/ff++/<version>/lib`` (an
    upstream build), ``<prefix>`` being the folder above the binary's ``bin``. FreeFEM needs it
    set explicitly because Debian's ``/etc/freefem++.pref`` names a plugin folder that does
    not exist.

    Raises
    ------
    SolverError
        If no such folder holds the plugins; the message lists the folders searched and says how
        to install them or point to them.
    """
    given = os.environ.get("FF_LOADPATH", "").strip()
    if given:
        folders = [Path(part) for part in re.split(r"[;:]", given) if part.strip()]
        if any(_holds_plugins(folder) for folder in folders):
            return given
        raise SolverError(f"FF_LOADPATH={given!r} names no folder with FreeFEM's plugins "
                          f"{', '.join(PLUGINS)}; unset it or point it to that folder "
                          "(Debian: apt-get install libfreefem++ puts them in /usr/lib/freefem++)")
    prefix = Path(os.path.realpath(executable)).parent.parent
    candidates = _preference_folders(Path("/etc/freefem++.pref"))
    candidates += _preference_folders(prefix / "etc" / "freefem++.pref")
    candidates += [prefix / "lib" / "freefem++"]
    versions = (prefix / "lib" / "ff++").glob("*/lib")
    candidates += sorted(versions, key=lambda p: [int(x) for x in re.findall(r"\d+", p.parent.name)], reverse=True)
    for folder in candidates:
        if _holds_plugins(folder):
            return str(folder)
    searched = ", ".join(dict.fromkeys(str(c) for c in candidates))
    raise SolverError(f"FreeFEM's plugins {', '.join(PLUGINS)} were not found (searched: {searched}); install them "
                      "(Debian: apt-get install libfreefem++) or set FF_LOADPATH to their folder")


@dataclass(frozen=True)
class FreeFemFiles:
    """File names the script reads and writes (relative to the run folder)."""

    #: Mesh in FreeFEM's ``.msh`` format (medit's ``.mesh`` in solid runs).
    mesh: str = "mesh.msh"
    #: Per-simplex λ, μ, ρ, alive.
    cells: str = "cells.bin"
    #: Written by the script: x, y and component of every Vd dof.
    layout: str = "layout.bin"
    #: Mesh-node dof of every Vd dof.
    node_of_dof: str = "node_of_dof.bin"
    #: Masks of the site dofs (free, work, prescribed, keep).
    masks: str = "masks.bin"
    #: Site-level load patterns, one after the other.
    loads: str = "loads.bin"
    #: Site-level indicator of each prescribed-motion group.
    groups: str = "groups.bin"
    #: u, v, a, f to load.
    state: str = "state.bin"
    #: Changed ties: (node dof, old site dof, new site dof).
    ties: str = "ties.bin"
    #: Alive flag per simplex.
    alive: str = "alive.bin"
    #: Watch operator triplets (row, simplex, weight).
    watch: str = "watch.bin"
    #: Command pipe.
    commands: str = "cmd.fifo"
    #: Acknowledgement pipe.
    acks: str = "ack.fifo"
    #: Binary pipe of the answers to queries (state vectors, stresses now, clocks).
    data: str = "data.fifo"
    #: Written by the script, in place, every round: energies and watched stresses (mapped by Python).
    results: str = "results.bin"


@dataclass(frozen=True)
class FreeFemModel:
    """The sizes and the idealisation the script is generated for."""

    #: "plane_strain", "plane_stress", "axisymmetric" or "solid".
    analysis: str
    #: True in axisymmetric runs (weight r, hoop stress).
    axisymmetric: bool
    #: Out-of-plane thickness of plane runs in m.
    thickness: float
    #: Space dimension: 2, or 3 in solid runs (tetrahedra).
    dim: int
    #: dim × number of mesh nodes (node dofs = site dofs).
    n_node_dofs: int
    #: Number of simplices (triangles, or tetrahedra in solid runs).
    n_triangles: int
    #: Vd dofs of one simplex: dim × (dim + 1).
    dofs_per_cell: int
    #: Number of load patterns.
    n_terms: int
    #: Number of prescribed-motion groups.
    n_groups: int
    #: Stress components (3, 4 with the hoop stress, 6 in solid runs).
    n_stress: int
    #: The script's stress operators, in the order of the components (:data:`STRESS_OPERATORS`).
    stress_operators: tuple[str, ...]


@dataclass(frozen=True)
class TimeStep:
    """The substep of the run."""

    #: Substep in s.
    dt: float


@register_backend("freefem", "FreeFEM (FreeFem++): explicit central differences in a persistent process, "
                             "driven through named pipes")
class FreeFemBackend(Backend):
    """FreeFEM backend: explicit central differences on linear triangles (tetrahedra in solid runs),
    split nodes by Element_P1dc1.

    Parameters
    ----------
    problem : icrit.model.problem.Problem
    workdir : pathlib.Path
        The run folder is ``workdir/freefem``.
    options : dict, optional
        See :data:`OPTIONS`.

    Examples
    --------
    See the module's example.
    """

    cell_fields = ("stress",)
    option_defaults = OPTIONS
    #: Several materials per mesh, axisymmetric runs, contact (the numpy backend's pass on the contact
    #: sites, see the module notes), solid runs on tetrahedra; no bulk viscosity or initial
    #: displacement yet.
    features = frozenset({"axisymmetric", "several_materials", "contact", "solid"})
    #: A round of n substeps returns the frames of every one (block stepping).
    records_frames = True

    #: A FreeFem++ process kept running; one round trip per advance.
    coupling = "session"
    #: icrit bench backends: 7.4 ms per substep at 50k cells.
    cell_steps_per_second = 6.7e6

    @classmethod
    def solver_status(cls) -> SolverStatus:
        """FreeFem++ on PATH and the version its banner names (it prints one when it runs a script)."""
        return probe_solver("FreeFem++", ["-nw"], r"FreeFem\+\+ v(\S+)", script_suffix=".edp")

    @classmethod
    def refuse_unsupported(cls, problem, keys: dict | None = None) -> None:
        """The features (:meth:`Backend.refuse_unsupported`), and three meshes FreeFEM cannot take:
        hexahedra, contacts on quads, and bodies whose nodes do not match where they touch."""
        super().refuse_unsupported(problem, keys)
        if problem.dim == 3:
            if problem.mesh.cell_type != "tet":
                # A hexahedron cut into tetrahedra is another discretisation than the numpy
                # backend's trilinear one (2×2×2 Gauss or one point with hourglass control).
                raise InputError("mesh.cell_type", problem.mesh.cell_type,
                                 "'tet' on FreeFEM (solid runs are solved on linear tetrahedra; "
                                 "hexahedra run on numpy)")
            if problem.contacts:
                # The contact pass of this backend works on 2D sites (two dofs each).
                raise InputError("problem.contacts", ", ".join(c.name for c in problem.contacts),
                                 "no contacts in solid runs on FreeFEM (its contact pass is two-dimensional)")
            return
        contact_key = (keys or {}).get("contact") or "the problem's contacts"
        if problem.contacts and problem.mesh.cell_type == "quad":
            # FreeFEM solves quads on their two-triangle split; at a striker's convex corner the
            # split puts a target node next to two faces of the impactor, and the node-to-segment
            # pass pushes it from the wrong one (measured on three-point-bend: energy created,
            # dissipated -1529 J, and 403 releases where the quad mesh on numpy has a few).
            raise InputError("mesh.cell", "quad", f"'tri' for a problem with contacts ({contact_key}) on FreeFEM, "
                             "which solves quads on their two-triangle split; or run the quads on numpy")
        hanging = hanging_nodes(problem.mesh.points, problem.mesh.cells)
        if len(hanging):
            raise InputError("mesh", f"{len(hanging)} nodes inside other cells' edges once coincident nodes are "
                             "merged (bodies that touch along a line with different node spacings"
                             f"{': ' + contact_key if problem.contacts else ''})",
                             "a conforming mesh on FreeFEM (touching bodies share the nodes of the "
                             "line they touch along); the crack cases' mirror needs fracture.tip.mirror = false "
                             "there, or the numpy backend")

    def __init__(self, problem, workdir, options=None, *, case_name: str = "", case_hash: str = ""):
        super().__init__(problem, workdir, options, case_name=case_name, case_hash=case_hash)
        opts = self.checked_options(self.option_defaults)
        self.timeout = check_timeout(opts["timeout"])
        self.allow_unstable = bool(opts["allow_unstable"])
        self.block_substeps = int(opts["block_substeps"])
        if self.block_substeps < 1:
            raise InputError("backend option block_substeps", opts["block_substeps"], "an integer >= 1")
        self.executable = find_executable("FreeFem++", opts["executable"] if "executable" in self.options else None)
        #: Environment of every FreeFem++ process: where its plugins are.
        self._solver_env = {"FF_LOADPATH": plugin_folder(self.executable)}
        mesh = problem.mesh
        self._mesh = mesh
        self._analysis = problem.analysis
        #: Components per node: 2, or 3 in solid runs.
        self._dim = problem.dim
        self._n_stress = fem.n_stress_components(problem.analysis)
        self._n = mesh.n_nodes
        self._ns = self._dim * mesh.n_nodes
        self._loads = LoadModel(problem)
        material_of_cell = problem.material_of_cell
        assert material_of_cell is not None       # Problem.__post_init__ always sets the array
        if self._dim == 3:
            # Tetrahedra are the simplices; each cell is one (hexahedra are refused above).
            self._simplices, self._owner = mesh.cells.copy(), np.arange(mesh.n_cells)
            self._simplex_weight = np.ones(mesh.n_cells)
        else:
            self._simplices, self._owner = triangulate_cells(mesh)
            xy = mesh.points[self._simplices]
            area = 0.5 * np.abs((xy[:, 1, 0] - xy[:, 0, 0]) * (xy[:, 2, 1] - xy[:, 0, 1])
                                - (xy[:, 2, 0] - xy[:, 0, 0]) * (xy[:, 1, 1] - xy[:, 0, 1]))
            cell_area = np.bincount(self._owner, weights=area, minlength=mesh.n_cells)
            #: Share of its cell's area of every triangle (a quad's stress is the area mean).
            self._simplex_weight = area / cell_area[self._owner]
        #: Material index of every simplex.
        self._simplex_material = material_of_cell[self._owner]
        self._simplex_mass = self._simplex_masses()
        self._tie = np.asarray(problem.tie, dtype=np.int64).copy()
        self._check_tie(self._tie)
        self._alive = np.ones(mesh.n_cells, dtype=bool)
        self._symmetry = self._loads.symmetry.copy()
        self._dt = None
        self.step_index = 0
        self._process: SolverProcess | None = None
        self._channel: PipeChannel | None = None
        self._folder: RunFolder | None = None
        self._energy: tuple[float, float, float] = (0.0, 0.0, 0.0)
        self._work_offset = 0.0
        self._released = 0.0
        self._dump_cache: dict[str, np.ndarray] | None = None
        self._pick_cache: dict[int, dict[str, np.ndarray]] = {}
        #: Site dofs selected in each slot of the script's "pick" command.
        self._selection: dict[int, np.ndarray] = {}
        self._watched_nodes: np.ndarray | None = None
        self._results: mmap.mmap | None = None          # mmap of the results file
        self._mapped: _MappedResults | None = None      # views of it for the last layout of round results
        self._dt_cache: dict[tuple[bool, bytes, bytes, bytes], float] = {}
        self.last_frames = None
        self._round_seconds: dict[tuple[int, int], float] = {}  # (substeps, mode) -> wall seconds of the last one
        self.watch(None, ("xx", "yy"))
        self._stress_live = False
        #: Counts the changes of the site masses and codes (ties, cells, constraints): the contact
        #: sites' masses are fetched again after one.
        self._masks_version = 0
        self._contact_mass: tuple[int, np.ndarray] | None = None
        #: Work of the contact forces the script booked as work of the loads at loaded dofs, taken
        #: back out of the external work (see :mod:`icrit.adapters._contact`).
        self._contact_work = 0.0
        self._contact_sites = None
        self._contact_pass = None
        if problem.contacts:
            from icrit.adapters._contact import ContactPass, ContactSites

            self._contact_sites = ContactSites(problem, self._symmetry | self._loads.axis)
            self._contact_sites.renumber(self._tie)
            self._contact_pass = ContactPass(self._contact_sites, problem.contacts)

    def passes(self) -> tuple:
        """The substep passes of this run (the contact's, with its read-outs), as
        :meth:`NumpyBackend.passes <icrit.adapters.numpy_backend.NumpyBackend.passes>`."""
        return () if self._contact_pass is None else (self._contact_pass,)

    # ================================================================ model on the Python side
    def _simplex_masses(self) -> np.ndarray:
        """Lumped nodal masses of every simplex (n_simplices, dim + 1): ρ ∫ N_i dV, as the script's row sums."""
        rho = np.array([m.rho for m in self.problem.materials])[self._simplex_material]
        xy = self._mesh.points[self._simplices]
        if self._dim == 3:
            return fem3d.lumped_mass3d(xy, rho)
        return fem.lumped_mass(xy, rho, "tri", self._analysis, self.problem.thickness)

    def _node_masses(self) -> np.ndarray:
        alive_tri = self._alive[self._owner]
        return np.bincount(self._simplices.ravel(), weights=(self._simplex_mass * alive_tri[:, None]).ravel(),
                           minlength=self._n)

    def _check_tie(self, tie):
        if tie.shape != (self._n,):
            raise InputError("tie", tie.shape, f"one site index per node, shape ({self._n},)")
        if self._n and (tie.min() < 0 or tie.max() >= self._n):
            raise InputError("tie", "index out of range", f"site indices in [0, {self._n})")

    def _codes(self, node_mass: np.ndarray) -> np.ndarray:
        """Dof code of every site dof (:func:`icrit.discrete.dofs.dof_codes`; site ids that name
        no site have no mass and are held)."""
        site_mass = np.bincount(self._tie, weights=node_mass, minlength=self._n)
        return dof_codes(self._tie, site_mass, loaded=self._loads.loaded, fixed=self._symmetry | self._loads.axis,
                         group=self._loads.node_group, dim=self._dim)

    def _masks(self, code: np.ndarray) -> np.ndarray:
        free = free_dofs(code)
        work = (code == DOF_LOADED) | (code >= 0)
        presc = code >= 0
        keep = np.ones(self._ns)
        for g, (kind, _) in enumerate(self._loads.groups):
            if kind == DISPLACEMENT:
                keep[code == g] = 0.0
        return np.concatenate([free, work, presc, keep]).astype(float)

    def _site_patterns(self) -> np.ndarray:
        sdof = site_dofs(self._tie, self._dim)
        out = np.zeros((self._loads.schedule.n_terms, self._ns))
        for j in range(self._loads.schedule.n_terms):
            out[j] = np.bincount(sdof, weights=self._loads.patterns[:, j], minlength=self._ns)
        return out

    def _group_indicators(self, code: np.ndarray) -> np.ndarray:
        return np.array([(code == g).astype(float) for g in range(self._loads.schedule.n_groups)]).reshape(
            self._loads.schedule.n_groups, self._ns)

    # ================================================================ stability
    def critical_dt(self, released: bool = False) -> float:
        """Stability limit 2/ω_max of central differences on the simplices, in s.

        ``released=False``: ω_max² is the largest eigenvalue of M⁻¹K of the tied sites without
        their held dofs; ``released=True``: the element bound max_e ω_e, valid whatever ties are
        released later. Both from :mod:`icrit.discrete.timestep`, as on every backend.
        """
        key = (bool(released), self._tie.tobytes(), self._alive.tobytes(), self._symmetry.tobytes())
        if key not in self._dt_cache:
            self._dt_cache[key] = self._element_dt() if released else self._global_dt()
        return self._dt_cache[key]

    def _element_matrices(self):
        mats = self.problem.materials
        D = np.stack([fem.elasticity_matrix(m.E, m.nu, self._analysis) for m in mats])
        D_cell = D[self._simplex_material]
        xy = self._mesh.points[self._simplices]
        if self._dim == 3:
            return fem3d.element_stiffness3d(xy, D_cell, "tet")
        return fem.element_stiffness(xy, D_cell, "tri", self._analysis, self.problem.thickness)

    def _cell_dofs(self, cell_sites: np.ndarray) -> np.ndarray:
        """Site dofs of each simplex, interleaved as the element matrices."""
        return fem3d.cell_dofs3d(cell_sites) if self._dim == 3 else fem.cell_dofs(cell_sites)

    def _element_dt(self) -> float:
        """2 / max_e ω_e over the live simplices, each one's held dofs left out
        (:func:`icrit.discrete.timestep.element_bound`, as every backend)."""
        alive = self._alive[self._owner]
        code = self._codes(self._node_masses())
        free = cell_free_dofs(self._tie[self._simplices[alive]], code, self._dim)
        return timestep.element_bound(self._element_matrices()[alive], self._simplex_mass[alive], cell_free=free)

    def _global_dt(self) -> float:
        """2/ω_max of the tied simplices without their held dofs (:func:`icrit.discrete.timestep.tied_limit`)."""
        node_mass = self._node_masses()
        ke = self._element_matrices() * self._alive[self._owner][:, None, None]
        K = fem.assemble(ke, self._cell_dofs(self._tie[self._simplices]), self._ns)
        site_mass = np.bincount(self._tie, weights=node_mass, minlength=self._n)
        return timestep.tied_limit(K, site_mass, free_dofs(self._codes(node_mass)))

    # ================================================================ process
    def _require_started(self) -> SolverProcess:
        """The running FreeFem++ process; SolverError before :meth:`start` (and after :meth:`close`)."""
        return require_started(self._process, "freefem")

    @property
    def _proc(self) -> SolverProcess:
        """The running FreeFem++ process (:meth:`_require_started`)."""
        return self._require_started()

    @property
    def _substep(self) -> float:
        """The substep in s; SolverError before :meth:`start`."""
        return require_started(self._dt, "freefem")

    @property
    def _pipe(self) -> PipeChannel:
        """The pipes to the running FreeFem++ process; SolverError before :meth:`start`."""
        return require_started(self._channel, "freefem")

    def _parse_ack(self, words: list[str]) -> None:
        try:
            energy = [float(w) for w in words[1:4]]
        except ValueError:
            energy = []
        if len(words) != 4 or len(energy) != 3:
            self._proc.kill()
            raise SolverError(f"FreeFEM answered {' '.join(words)!r}, not 'ok' and three energies",
                              self._proc.logs)
        self._energy = (energy[0], energy[1], energy[2])

    def _send(self, line: str, expected: float = 0.0) -> list:
        """A command answered on the acknowledgement pipe (a new state: cached reads are dropped).

        ``expected``: the seconds the answer should take (see :meth:`PipeChannel.receive`)."""
        self._pipe.send(self._proc, line, self.timeout)
        words = self._pipe.receive(self._proc, self.timeout, expected=expected)
        self._parse_ack(words)
        self._forget_reads()
        return words

    def _forget_reads(self) -> None:
        """The state changed: state vectors read before are stale."""
        self._dump_cache = None
        self._pick_cache = {}

    def _query(self, line: str, n_values: int, what: str) -> np.ndarray:
        """A command that reads the state: ``n_values`` float64 from the data pipe, then the
        acknowledgement (the state, its energies and the cached reads stay as they are)."""
        self._pipe.send(self._proc, line, self.timeout)
        values = self._receive_vectors((n_values,), what)[0]
        self._pipe.receive(self._proc, self.timeout)
        if not np.isfinite(values).all():
            bad = int(np.flatnonzero(~np.isfinite(values))[0])
            raise SolverError(f"FreeFEM {what} holds a non-finite value at entry {bad}", self._proc.logs)
        return values

    def _receive_vectors(self, sizes, what: str, buffer=None) -> list:
        """Vectors of the given lengths from the data pipe (each ``int64 n, float64[n]``), read
        straight into ``buffer`` (a float64 array of at least ``sum(sizes) + len(sizes)`` values;
        a new one if None); returns views into it. Each length field is checked before its
        values are awaited, so a wrong answer fails at once instead of waiting for bytes that
        never come."""
        total = sum(sizes) + len(sizes)
        if buffer is None:
            buffer = np.empty(total)
        out, offset = [], 0
        for size in sizes:
            self._pipe.receive_into(self._proc, self.timeout, buffer[offset:offset + 1])
            n = int(buffer[offset:offset + 1].view(np.int64)[0])
            if n != size:
                self._proc.kill()
                raise SolverError(f"FreeFEM {what}: a vector of {n} values where {size} were expected (killed)",
                                  self._proc.logs)
            body = buffer[offset + 1:offset + 1 + size]
            self._pipe.receive_into(self._proc, self.timeout, body)
            out.append(body)
            offset += size + 1
        return out

    def _file(self, name: str) -> Path:
        """A file of the run folder (made by the first launch)."""
        return require_started(self._folder, "freefem").file(name)

    def _write_mesh(self, files: FreeFemFiles):
        if self._dim == 3:
            self._write_mesh3(files)
            return
        vertices, vertex_of_node = merge_coincident(self._mesh.points)
        tri_v = vertex_of_node[self._simplices]
        # Boundary edges of the merged mesh: edges used by exactly one triangle.
        edges = np.concatenate([tri_v[:, [0, 1]], tri_v[:, [1, 2]], tri_v[:, [2, 0]]])
        key = np.sort(edges, axis=1)
        _, inverse, counts = np.unique(key, axis=0, return_inverse=True, return_counts=True)
        boundary = edges[counts[inverse.ravel()] == 1]
        lines = [f"{len(vertices)} {len(tri_v)} {len(boundary)}"]
        lines += [f"{x!r} {y!r} 0" for x, y in vertices.tolist()]
        lines += [f"{a + 1} {b + 1} {c + 1} 0" for a, b, c in tri_v.tolist()]
        lines += [f"{a + 1} {b + 1} 1" for a, b in boundary.tolist()]
        self._file(files.mesh).write_text("\n".join(lines) + "\n")

    def _write_mesh3(self, files: FreeFemFiles):
        """The tetrahedra in medit's ``.mesh`` format, which ``readmesh3`` reads: one vertex per
        position (split nodes merged), each tetrahedron labelled with its material index + 1, the
        boundary triangles of the merged mesh labelled with the face group they lie in (its rank
        in the sorted group names + 1; 0 for faces in no group)."""
        mesh = self._mesh
        vertices, vertex_of_node = merge_coincident(mesh.points)
        tet_v = vertex_of_node[self._simplices]
        # Boundary faces of the merged mesh: faces used by exactly one tetrahedron (TET_FACES order,
        # outward), found by their sorted vertex triples.
        faces = tet_v[:, TET_FACES].reshape(-1, 3)
        key = np.sort(faces, axis=1)
        _, inverse, counts = np.unique(key, axis=0, return_inverse=True, return_counts=True)
        boundary = faces[counts[inverse.ravel()] == 1]
        label = np.zeros(len(boundary), dtype=np.int64)
        where = {tuple(k): i for i, k in enumerate(np.sort(boundary, axis=1).tolist())}
        for rank, name in enumerate(sorted(mesh.face_groups)):
            group = np.sort(vertex_of_node[np.asarray(mesh.face_groups[name], dtype=np.int64)], axis=1)
            hits = [where[k] for k in map(tuple, group.tolist()) if k in where]
            label[hits] = rank + 1
        region = self._simplex_material + 1
        lines = ["MeshVersionFormatted 2", "", "Dimension 3", "", "Vertices", str(len(vertices))]
        lines += [f"{x!r} {y!r} {z!r} 0" for x, y, z in vertices.tolist()]
        lines += ["", "Tetrahedra", str(len(tet_v))]
        lines += [f"{a + 1} {b + 1} {c + 1} {d + 1} {r}" for (a, b, c, d), r in zip(tet_v.tolist(), region.tolist(),
                                                                                  strict=True)]
        lines += ["", "Triangles", str(len(boundary))]
        lines += [f"{a + 1} {b + 1} {c + 1} {r}"
                  for (a, b, c), r in zip(boundary.tolist(), label.tolist(), strict=True)]
        lines += ["", "End"]
        self._file(files.mesh).write_text("\n".join(lines) + "\n")

    def _cell_constants(self) -> np.ndarray:
        lam, mu, rho = [], [], []
        for m in self.problem.materials:
            if self._analysis == "plane_stress":
                lam.append(m.E * m.nu / (1 - m.nu**2))   # λ of the plane-stress elasticity matrix
            else:
                lam.append(m.lame_lambda)
            mu.append(m.shear_modulus)
            rho.append(m.rho)
        index = self._simplex_material
        alive = self._alive[self._owner].astype(float)
        return np.concatenate([np.array(lam)[index], np.array(mu)[index], np.array(rho)[index], alive])

    def _launch(self, dt: float) -> None:
        dim = self._dim
        files = FreeFemFiles(mesh="mesh.mesh") if dim == 3 else FreeFemFiles()
        folder = self._folder = RunFolder(self.workdir, "freefem")
        self._write_mesh(files)
        write_vector(self._file(files.cells), self._cell_constants())
        # Vd dof k t + nen c + i (k = dim nen, nen = dim + 1 vertices) is component c at local
        # vertex i of simplex t: 6t + 3c + i on triangles, 12t + 4c + i on tetrahedra (checked below).
        ntri = len(self._simplices)
        nen = dim + 1
        k = dim * nen
        index = np.arange(k * ntri)
        t, c, i = index // k, (index % k) // nen, index % nen
        self._dof_node = self._simplices[t, i]
        self._dof_comp = c
        write_vector(self._file(files.node_of_dof), dim * self._dof_node + c)
        axisymmetric = self._analysis == "axisymmetric"
        model = FreeFemModel(analysis=self._analysis, axisymmetric=axisymmetric,
                             thickness=float(self.problem.thickness), dim=dim, n_node_dofs=self._ns, n_triangles=ntri,
                             dofs_per_cell=k, n_terms=self._loads.schedule.n_terms,
                             n_groups=self._loads.schedule.n_groups, n_stress=self._n_stress,
                             stress_operators=STRESS_OPERATORS["axisymmetric" if axisymmetric else dim])
        argv = [self.executable, "-nw", "-ns", "-v", "0", "stepper.edp"]
        header = ScriptHeader(case=self.case_name, case_hash=self.case_hash, solver="FreeFEM", comment="//",
                              rerun=f"cd {shlex.quote(str(folder.path))} && "
                                    f"FF_LOADPATH={shlex.quote(self._solver_env['FF_LOADPATH'])} "
                                    f"FreeFem++ -nw -ns -v 0 stepper.edp (then commands into cmd.fifo)")
        text = render("freefem/stepper.edp.j2", {"files": files, "model": model, "step": TimeStep(dt)}, header)
        # A new file, not the old one truncated: views of an earlier launch's results stay valid.
        self._file(files.results).unlink(missing_ok=True)
        folder.write_script("stepper.edp", text)
        channel = self._channel = PipeChannel(folder, data=True)
        note = ("The script waits for commands on cmd.fifo, answers on ack.fifo and sends results on\n"
                "data.fifo, e.g. in a second shell:\n"
                "  cat ack.fifo &  cat data.fifo > data.bin &  printf 'step 10 0 0\\nquit\\n' > cmd.fifo\n"
                "It reads the data files kept beside it (the state of the last topology change).")
        process = self._process = SolverProcess(argv, folder, "freefem", env=self._solver_env, rerun_note=note)
        channel.connect(process, self.timeout)
        self._files = files
        self._check_layout(files)

    def _check_layout(self, files: FreeFemFiles) -> None:
        dim = self._dim
        nvd = len(self._dof_node)
        deadline = wallclock.monotonic() + self.timeout
        path = self._file(files.layout)
        # The layout file is written before the script opens its pipes: it is complete by now.
        while not path.exists() and wallclock.monotonic() < deadline:
            wallclock.sleep(0.01)
        layout = read_vector(path, (dim + 1) * nvd, logs=self._proc.logs, what="Vd layout")
        expected_xy = self._mesh.points[self._dof_node]
        scale = max(float(np.abs(self._mesh.points).max()), 1e-300)
        # The dofs must sit at the vertices (Element_P1dc1's P1dc1 / P1dc3d1; the built-in P1dc
        # places them inside the simplex, where a 0/1 tie map would be wrong).
        ok = (all(np.allclose(layout[a * nvd:(a + 1) * nvd], expected_xy[:, a], rtol=0, atol=1e-9 * scale)
                  for a in range(dim))
              and np.array_equal(layout[dim * nvd:], self._dof_comp.astype(float)))
        if not ok:
            self.close()
            nen = dim + 1
            raise SolverError("FreeFEM numbers the Element_P1dc1 dofs differently than expected "
                              f"({dim * nen} t + {nen} c + i); this FreeFEM version is not supported", path)

    def _send_masks(self):
        node_mass = self._node_masses()
        self._code = self._codes(node_mass)
        files = self._files
        write_vector(self._file(files.masks), self._masks(self._code))
        if self._loads.schedule.n_terms:
            write_vector(self._file(files.loads), self._site_patterns())
        if self._loads.schedule.n_groups:
            write_vector(self._file(files.groups), self._group_indicators(self._code))
        self._send("masks")
        self._masks_version += 1

    def _send_watch(self):
        slots = self._watch_slot_of_cell[self._owner]
        use = slots >= 0
        triplets = np.column_stack([slots[use], np.flatnonzero(use), self._simplex_weight[use]])
        if len(triplets):
            write_vector(self._file(self._files.watch), triplets)
        comps = " ".join(str(c) for c in self._watch_comp)
        self._send(f"watch {len(self._watch_cells_arr)} {len(triplets)} {len(self._watch_comp)} {comps}")

    def _inline(self, parts) -> str:
        """Load values for a command line: ``K v1 .. vK`` (``0`` for a problem without loads).

        Python's ``repr`` of a float reads back to the same double, so nothing is lost in text.
        """
        loads = self._loads
        if not (loads.schedule.n_terms or loads.schedule.n_groups):
            return "0"
        values = np.concatenate([np.asarray(p, dtype=float).ravel() for p in parts])
        if not np.all(np.isfinite(values)):
            raise InputError("load history", "a non-finite value", f"finite values at t = {self.time:.6g} s and after")
        return f"{len(values)} " + " ".join(map(repr, values.tolist()))

    def _schedule(self, n: int) -> str:
        """Load values of the next ``n`` substeps: tv of n steps, vt of n + 1 half steps, ut of n steps."""
        schedule, m, dt = self._loads.schedule, self.step_index, self._substep
        if not (schedule.n_terms or schedule.n_groups):
            return "0"
        steps = np.arange(m + 1, m + n + 1)
        tv = schedule.term_values(steps * dt) if schedule.n_terms else np.zeros((n, 1))
        vt = schedule.group_velocities(np.arange(m, m + n + 1), dt) if schedule.n_groups else np.zeros((n + 1, 1))
        ut = schedule.group_displacements(steps, dt) if schedule.n_groups else np.zeros((n, 1))
        return self._inline((tv, vt, ut))

    def _evaluate(self, contact: bool = True):
        """Forces, accelerations and energies of the current state; then, with ``contact``, the
        contact forces of that state (re-evaluated, no work booked), as the numpy backend's
        evaluation runs its passes."""
        m = self.step_index
        loads = self._loads
        dt = self._substep
        tv = loads.schedule.term_values(np.array([m * dt]))[0] if loads.schedule.n_terms else [0.0]
        vt = loads.schedule.group_velocities(np.array([m]), dt)[0] if loads.schedule.n_groups else [0.0]
        self._send(f"eval {self._inline((tv, vt))}")
        if contact and self._contact_pass is not None:
            self._apply_contact(advanced=False)

    def _apply_contact(self, advanced: bool) -> None:
        """The contact pass (:class:`~icrit.adapters._contact.ContactPass`) on the state of the contact
        sites: their u, v, a (and masses, after a change of them) fetched, the forces solved in
        Python, the changed accelerations sent back ("accel"), whose answer carries the leapfrog
        kinetic energy recomputed with them. ``advanced``: after a substep (its work is booked),
        else a re-evaluation of the same state."""
        sites, contact = self._contact_sites, self._contact_pass
        assert sites is not None and contact is not None
        if sites.renumber(self._tie):
            contact.rebuild()
            self._contact_mass = None
        dofs = sites.dofs
        fresh = self._contact_mass is None or self._contact_mass[0] != self._masks_version
        d = self._pick(_CONTACT_SLOT, dofs, ("u", "v", "a", "m") if fresh else ("u", "v", "a"))
        if fresh:
            # The script's m is per dof, the same for both components of a site.
            self._contact_mass = (self._masks_version, d["m"][0::2].copy())
        assert self._contact_mass is not None
        sites.load(self._substep, self.step_index, self.time, d["u"], d["v"], d["a"], self._contact_mass[1],
                   self._code[dofs], self._alive)
        contact.apply(advanced)
        # The script books the loads' work with m a_n, which holds the contact force at loaded dofs.
        self._contact_work += sites.external_added
        changed, values = sites.corrections()
        if len(changed):
            self._send(f"accel {len(changed)} " + " ".join(map(str, changed.tolist())) + " "
                       + " ".join(map(repr, values.tolist())))

    def _send_state(self, u, v, a, f, energy):
        write_vector(self._file(self._files.state), np.concatenate([u, v, a, f]))
        kinetic, strain, work = energy
        self._send(f"state {kinetic!r} {strain!r} {work!r}")

    _DUMP_KEYS = ("u", "v", "a", "f", "fext", "m")

    def _dump(self, keys: tuple[str, ...] = _DUMP_KEYS) -> dict[str, np.ndarray]:
        """Site-dof vectors of the current state, fetched once per state (only those asked for)."""
        if self._dump_cache is None:
            self._dump_cache = {}
        missing = [k for k in keys if k not in self._dump_cache]
        if missing:
            index = " ".join(str(self._DUMP_KEYS.index(k)) for k in missing)
            ns = self._ns
            d = self._query(f"dump {len(missing)} {index}", len(missing) * ns, "state dump")
            for i, k in enumerate(missing):
                self._dump_cache[k] = d[i * ns:(i + 1) * ns]
        return self._dump_cache

    def _pick(self, slot: int, dofs: np.ndarray, keys: tuple[str, ...]) -> dict[str, np.ndarray]:
        """Site-dof vectors of the current state at ``dofs`` only (the selection of ``slot`` is
        sent when it changes), fetched once per state; a full dump already fetched is used as is."""
        full = self._dump_cache or {}
        if all(k in full for k in keys):
            return {k: full[k][dofs] for k in keys}
        chosen = self._selection.get(slot)
        if chosen is None or not np.array_equal(chosen, dofs):
            self._pipe.send(self._proc, f"select {slot} {len(dofs)} " + " ".join(map(str, dofs.tolist())),
                            self.timeout)
            self._pipe.receive(self._proc, self.timeout)
            self._selection[slot] = dofs.copy()
            self._pick_cache.pop(slot, None)
        cache = self._pick_cache.setdefault(slot, {})
        missing = [k for k in keys if k not in cache]
        if missing:
            index = " ".join(str(self._DUMP_KEYS.index(k)) for k in missing)
            n = len(dofs)
            d = self._query(f"pick {slot} {len(missing)} {index}", len(missing) * n, "selected state")
            for i, k in enumerate(missing):
                cache[k] = d[i * n:(i + 1) * n]
        return {k: cache[k] for k in keys}

    # ================================================================ stepping
    def start(self, dt: float) -> None:
        """Launch FreeFem++, send the model and apply the initial conditions."""
        dt = float(dt)
        if not (math.isfinite(dt) and dt > 0):
            raise InputError("time.dt", dt, "a substep > 0 s")
        self.checked_stability_limit(dt, self.allow_unstable)
        self.close()
        self._dt = dt
        self.step_index = 0
        self._released = 0.0
        self._launch(dt)
        self._contact_work = 0.0
        self._contact_mass = None
        if self._contact_pass is not None:
            self._contact_pass.reset()
        if not np.array_equal(self._tie, np.arange(self._n)):
            self._send_ties(np.arange(self._n), self._tie)
        if not self._alive.all():
            self._send_alive()
        self._send_masks()
        self._send_watch()
        # Initial state, as the numpy backend: u = 0 (displacement groups on their histories),
        # v the mass-weighted mean of the nodes' initial velocities over each site, prescribed
        # dofs on v_{-1/2}; then v_{-1/2} = v_0 - dt/2 a_0 on free dofs.
        code = self._code
        node_mass = self._node_masses()
        sdof = site_dofs(self._tie, self._dim)
        weights = np.repeat(node_mass, self._dim)
        momentum = np.bincount(sdof, weights=weights * self._loads.initial_velocity.ravel(), minlength=self._ns)
        mass = np.bincount(sdof, weights=weights, minlength=self._ns)
        v = np.divide(momentum, mass, out=np.zeros(self._ns), where=mass > 0)
        u = np.zeros(self._ns)
        if self._loads.schedule.n_groups:
            presc = np.flatnonzero(code >= 0)
            v_half = self._loads.schedule.group_velocities(np.array([-1]), dt)[0]
            u0 = self._loads.schedule.group_displacements(np.array([0]), dt)[0]
            v[presc] = v_half[code[presc]]
            disp = presc[self._loads.group_kind[code[presc]] == DISPLACEMENT]
            u[disp] = u0[code[disp]]
        v[code == DOF_FIXED] = 0.0
        zeros = np.zeros(self._ns)
        self._send_state(u, v, zeros, zeros, (0.0, 0.0, 0.0))
        self._evaluate()
        state = self._dump(("a", "f"))
        free = free_dofs(code)
        v[free] -= 0.5 * dt * state["a"][free]
        self._send_state(u, v, state["a"], state["f"], self._energy)
        self._evaluate()
        state = self._dump(("a", "m"))
        # As the numpy backend: the leapfrog offset -dt^2/8 m a_0^2 of the loaded dofs is work of the
        # loads acting from t = 0; that of the other free dofs (a contact force at t = 0) is initial energy.
        loaded = code == DOF_LOADED
        self._work_offset = -dt * dt / 8.0 * float(state["m"][loaded] @ state["a"][loaded] ** 2)
        self._stress = np.zeros((len(self._watch_cells_arr), len(self._watch_comp)))
        self._stress_step = -1

    def advance(self, n_substeps: int = 1) -> None:
        """Advance ``n_substeps`` substeps in one round; the stresses and energies of every
        substep of the round are kept in :attr:`last_frames`.

        Raises
        ------
        StabilityError
            If the energy stops being finite.
        SolverError
            If FreeFEM dies, hangs or answers garbage.
        """
        self._require_started()
        n = int(n_substeps)
        if n < 0:
            raise InputError("n_substeps", n_substeps, "an integer >= 0")
        if n == 0:
            return
        want = self._stress_live and len(self._watch_cells_arr) * len(self._watch_comp) > 0
        mode = _EVERY_STRESS if want else _NO_STRESS
        if self._contact_pass is None:
            self._round(n, mode)
        else:
            self._contact_rounds(n, mode)

    def _contact_rounds(self, n: int, mode: int) -> None:
        """``n`` rounds of one substep, each followed by the contact pass (its forces act on the next
        substep); :attr:`last_frames` holds the frames of all ``n``, with the energies after the
        contact forces."""
        contact = self._contact_pass
        assert contact is not None
        m = self.step_index
        energy = np.empty((n, 3))
        conserved, dissipated = np.empty(n), np.empty(n)
        stress = []
        for k in range(n):
            self._round(1, mode)
            frames = self.last_frames
            assert frames is not None                      # _round sets them
            if frames.stress is not None:
                stress.append(frames.stress[0].copy())     # a view of the results file: the next round rewrites it
            self._apply_contact(advanced=True)
            leapfrog, strain, _ = self._energy
            e = self.energies()
            energy[k] = (math.nan, strain, e.external)
            conserved[k], dissipated[k] = leapfrog + strain, contact.dissipated
        steps = np.arange(m + 1, m + n + 1)
        self.last_frames = Frames(steps=steps, times=steps * self._substep, stress=np.array(stress) if stress else None,
                                  energy=energy, released=self._released, dissipated=dissipated, conserved=conserved)

    def advance_compute_only(self, n_substeps: int) -> None:
        """Advance ``n_substeps`` substeps in one round that evaluates the watched stresses at every
        substep, as coupled rounds do, but transfers only those of the last one.

        For benchmarks: the wall time per substep of a long such round is FreeFEM's own work
        per substep (stepping and the stresses the criterion needs), with the coupling's cost
        spread over many substeps. :attr:`last_frames` holds the energies only.
        """
        self._require_started()
        n = int(n_substeps)
        if n < 1:
            raise InputError("n_substeps", n_substeps, "an integer >= 1")
        self._round(n, _LAST_STRESS)

    def _round(self, n: int, mode: int) -> None:
        """One ``step`` round of ``n`` substeps: the energies of every substep and, per ``mode``,
        the watched stresses, read from the mapped results file (so :meth:`element_stress` and
        :attr:`last_frames` hold until the next round overwrites them)."""
        m = self.step_index
        n_watched = len(self._watch_cells_arr) * len(self._watch_comp)
        if n_watched == 0:
            mode = _NO_STRESS
        sizes = [3 * n]
        if mode == _EVERY_STRESS:
            sizes.append(n * n_watched)
        elif mode == _LAST_STRESS:
            sizes.append(n_watched)
        # A round takes what the last one of the same kind took: the answer is awaited
        # without sleeping from shortly before then.
        kind = (n, mode)
        started = wallclock.perf_counter()
        self._send(f"step {n} {mode} {self._schedule(n)}", expected=self._round_seconds.get(kind, 0.0))
        self._round_seconds[kind] = wallclock.perf_counter() - started
        vectors = self._mapped_vectors(sizes)
        energy = vectors[0].reshape(n, 3).copy()
        # Finite energies vouch for the stresses: one non-finite displacement makes the strain
        # energy u'Ku non-finite (NaN * 0 is NaN), and the stresses are a product with u.
        self._check_energy(energy)
        steps = np.arange(m + 1, m + n + 1)
        stress = None
        if mode != _NO_STRESS:
            # Rows of the watch operator are (cell, component): the table needs no reordering.
            table = vectors[1].reshape(-1, len(self._watch_cells_arr), len(self._watch_comp))
            self._stress = table[-1]
            self._stress_step = m + n
            stress = table if mode == _EVERY_STRESS else None
        self.step_index = m + n
        energy[:, 2] += self._work_offset
        # The script books the leapfrog product v_{n-½}ᵀMv_{n+½}, the kinetic part of the conserved
        # energy, not the physical ½ v_nᵀMv_n: that one is not booked (NaN), see energies().
        conserved = energy[:, 0] + energy[:, 1]
        energy[:, 0] = math.nan
        self.last_frames = Frames(steps=steps, times=steps * self._substep, stress=stress, energy=energy,
                                  released=self._released, conserved=conserved)

    def _mapped_vectors(self, sizes: Sequence[int]) -> list[np.ndarray]:
        """Read-only views of the vectors at the start of the results file (each ``int64 n,
        float64[n]``), after their lengths are checked; the mapping grows with the file, and
        the views are kept while the layout stays the same (one round after another)."""
        sizes = tuple(sizes)
        cached = self._mapped
        results = self._results
        if cached is None or cached[0] != sizes or cached[1] is not results:
            need = 8 * (sum(sizes) + len(sizes))
            if results is None or len(results) < need:
                results = self._map_results(need)
            raw = np.frombuffer(results, dtype=np.float64, count=need // 8)
            starts: list[int] = np.cumsum([0] + [size + 1 for size in sizes[:-1]]).tolist()
            vectors = [raw[start + 1:start + 1 + size] for start, size in zip(starts, sizes, strict=True)]
            cached = self._mapped = (sizes, results, vectors, raw.view(np.int64), starts)
        _, _, vectors, raw_int, starts = cached
        for start, size in zip(starts, sizes, strict=True):
            if raw_int[start] != size:
                self._proc.kill()
                raise SolverError(f"FreeFEM round results: a vector of {int(raw_int[start])} values where "
                                  f"{size} were expected (killed)", self._proc.logs)
        return vectors

    def _map_results(self, need: int) -> mmap.mmap:
        """Map the results file (at least ``need`` bytes) into memory, as :attr:`_results`."""
        path = self._file(self._files.results)
        fd = os.open(path, os.O_RDONLY)
        try:
            size = os.fstat(fd).st_size
            if size < need:
                self._proc.kill()
                raise SolverError(f"FreeFEM round results: {size} bytes in {path.name} where {need} were "
                                  "expected (killed)", self._proc.logs)
            # Views of an older, smaller mapping stay valid: it closes when they are gone.
            try:
                results = self._results = mmap.mmap(fd, size, prot=mmap.PROT_READ)
            except (OSError, ValueError) as exc:
                self._proc.kill()
                raise SolverError(f"FreeFEM round results {path} could not be mapped into memory ({exc}); "
                                  "use a run folder on a local file system", self._proc.logs) from None
        finally:
            os.close(fd)
        return results

    def _check_energy(self, energy: np.ndarray) -> None:
        if len(energy) == 1 and math.isfinite(energy[0, 0]) and math.isfinite(energy[0, 1]):
            return                            # the common one-substep round, without array temporaries
        finite = np.isfinite(energy[:, :2]).all(axis=1)
        if not finite.all():
            bad = int(np.flatnonzero(~finite)[0])
            self.step_index += bad + 1
            raise StabilityError(
                f"freefem backend: the energy became non-finite at substep {self.step_index} "
                f"(t = {self.time:.6g} s, dt = {self._dt:.6g} s); restore a checkpoint or use a smaller time.dt")

    def solver_clocks(self) -> dict:
        """FreeFEM's own CPU time (its ``clock()``) since start, by phase, in s.

        Keys: ``rounds`` and ``substeps`` (counts), then the CPU time of the rounds in ``step``
        (the explicit substeps), ``stress`` (the watched stresses), ``write`` (writing the round
        results), ``read`` (reading the round commands and their load values) and ``ack``
        (acknowledging).
        """
        self._require_started()
        values = self._query("clocks", 7, "clocks")
        names = ("rounds", "substeps", "step", "stress", "write", "read", "ack")
        return dict(zip(names, values.tolist(), strict=True))       # _query checked the 7 values

    # ================================================================ output
    def watch(self, cells, components=("xx", "yy")) -> None:
        """Restrict :meth:`element_stress` to ``cells`` (``None``: all) and ``components``;
        only these are transferred every round."""
        components = tuple(components)
        cells_arr, comp_index, slot = self._watch_layout(cells, components, self._mesh.n_cells, self._n_stress)
        super().watch(cells, components)
        self._watch_slot_of_cell = slot
        self._watch_cells_arr = cells_arr
        self._watch_comp = comp_index
        self._stress = np.zeros((len(cells_arr), len(components)))
        self._stress_step = 0
        # An explicit watch (a rule's) means: transfer these stresses every round.
        self._stress_live = cells is not None or getattr(self, "_stress_live", False)
        if self._process is not None:
            self._send_watch()
            self._stress_step = -1            # fetched when read

    def watch_nodes(self, nodes) -> None:
        """Restrict what :meth:`nodal_field` transfers to ``nodes`` (``None``: every node).

        The arrays :meth:`nodal_field` returns keep their shape (n_nodes, dim); rows of nodes not
        watched are NaN, so that a reader that strays outside its nodes notices at once.
        """
        if nodes is None:
            self._watched_nodes = None
            return
        nodes = np.unique(np.asarray(nodes, dtype=np.int64).ravel())
        if nodes.size and (nodes[0] < 0 or nodes[-1] >= self._n):
            raise InputError("watch_nodes.nodes", "index out of range", f"node indices in [0, {self._n})")
        self._watched_nodes = nodes

    def _all_simplex_stress(self) -> np.ndarray:
        values = self._query("allstress", self._n_stress * len(self._simplices), "cell stresses")
        return values.reshape(self._n_stress, -1).T

    def element_stress(self) -> np.ndarray:
        """Centroid stress of the watched cells after the last substep, (n_watched, n_components),
        a read-only view that the next round overwrites (copy it to keep it).

        Stresses are transferred every round once a rule has called :meth:`watch`; before that they
        are fetched when asked for (and from then on every round)."""
        if self._process is not None and self._stress_step != self.step_index:
            self._stress_live = True
            nw, nc = len(self._watch_cells_arr), len(self._watch_comp)
            if nw * nc:
                values = self._query("wstress", nw * nc, "watched stresses")
                self._stress = values.reshape(nw, nc)
            else:
                self._stress = np.zeros((nw, nc))
            self._stress_step = self.step_index
        view = self._stress.view()
        view.flags.writeable = False
        return view

    def energies(self) -> Energies:
        """Strain, external work, released and conserved (leapfrog) energy, as the numpy backend;
        the physical kinetic energy ½ v_nᵀMv_n is NaN (not booked).

        The script sums the leapfrog product ½ v_{n-½}ᵀMv_{n+½}, whose sum with the strain is
        the conserved energy; the physical kinetic energy exceeds it by Δt²/8 aᵀMa, which the
        script does not sum (a fourth number per substep in its round results would give it).
        """
        leapfrog, strain, work = self._energy
        dissipated = 0.0 if self._contact_pass is None else float(self._contact_pass.dissipated)
        return Energies(kinetic=math.nan, strain=strain, external=work + self._work_offset + self._contact_work,
                        released=self._released, dissipated=dissipated, conserved=leapfrog + strain)

    def nodal_field(self, name: str) -> np.ndarray:
        """``"displacement"``, ``"velocity"`` (full step) or ``"acceleration"`` per mesh node."""
        if name not in ("displacement", "velocity", "acceleration"):
            raise UnknownNameError("nodal field", name, ("displacement", "velocity", "acceleration"))
        dim = self._dim
        if self._process is None:
            return np.zeros((self._n, dim))
        nodes = self._watched_nodes
        if nodes is None:
            d = self._dump(("u", "v", "a"))
            dofs = site_dofs(self._tie, dim)
        else:
            # u, v and a come together: a reader of one usually reads the others (J-integral).
            dofs = site_dofs(self._tie, dim).reshape(-1, dim)[nodes].ravel()
            d = self._pick(_NODE_SLOT, dofs, ("u", "v", "a")) if len(dofs) else \
                {k: np.zeros(0) for k in ("u", "v", "a")}
            dofs = np.arange(len(dofs))
        if name == "displacement":
            values = d["u"][dofs]
        elif name == "velocity":
            values = d["v"][dofs] + 0.5 * self._substep * d["a"][dofs]
        else:
            values = d["a"][dofs]
        if nodes is None:
            return values.reshape(-1, dim)
        out = np.full((self._n, dim), np.nan)
        out[nodes] = values.reshape(-1, dim)
        return out

    def cell_field(self, name: str) -> np.ndarray:
        """``"stress"``: centroid stress of every cell (area mean of its triangles; a tetrahedron's own);
        killed cells 0."""
        if name != "stress":
            raise UnknownNameError("cell field", name, ("stress",))
        if self._process is None:
            return np.zeros((self._mesh.n_cells, self._n_stress))
        tri = self._all_simplex_stress()
        out = np.zeros((self._mesh.n_cells, self._n_stress))
        for c in range(self._n_stress):
            out[:, c] = np.bincount(self._owner, weights=tri[:, c] * self._simplex_weight, minlength=self._mesh.n_cells)
        return out * self._alive[:, None]

    def constraint_force(self, nodes, component: int) -> np.ndarray:
        """Force the kinematic constraints exert on the body at ``nodes`` (f_int - f_ext at held dofs)."""
        self._check_component(component)
        nodes = np.asarray(nodes, dtype=np.int64).ravel()
        dofs = self._dim * self._tie[nodes] + component
        if self._process is None or not len(nodes):
            return np.zeros(len(nodes))
        d = self._pick(_FORCE_SLOT, dofs, ("f", "fext"))
        held = self._code[dofs] == DOF_FIXED
        return np.where(held, d["f"] - d["fext"], 0.0)

    # ================================================================ topology changes
    def _check_component(self, component) -> None:
        if self._dim == 3:
            check_component(component, 3, "component")
        elif component not in (0, 1):
            raise InputError("component", component, "0 (x or r) or 1 (y or z)")

    def _change(self, apply) -> None:
        """Apply a topology change and book the drop of kinetic + strain energy as released."""
        if self._process is None:
            apply()
            return
        before = self._energy[0] + self._energy[1]
        apply()
        self._stress_step = -1                # the stresses of the changed state are fetched when read
        self._evaluate()
        self._released += before - (self._energy[0] + self._energy[1])

    def _send_ties(self, old_tie, new_tie):
        old_dof, new_dof = site_dofs(old_tie, self._dim), site_dofs(new_tie, self._dim)
        changed = np.flatnonzero(old_dof != new_dof)
        write_vector(self._file(self._files.ties), np.column_stack([changed, old_dof[changed], new_dof[changed]]))
        self._send(f"ties {len(changed)}")

    def _send_alive(self):
        write_vector(self._file(self._files.alive), self._alive[self._owner].astype(float))
        self._send("alive")

    def set_tie(self, tie) -> None:
        """Node ``n`` moves with site ``tie[n]``; a node that changes site takes its old site's u and v
        (the mass-weighted mean where sites merge); one batched update of the tie matrix."""
        tie = np.asarray(tie, dtype=np.int64).copy()
        self._check_tie(tie)
        if np.array_equal(tie, self._tie):
            return
        old = self._tie
        self._dt_cache = {}
        if self._process is None:
            self._tie = tie
            return

        def apply():
            dim = self._dim
            d = self._dump(("u", "v"))
            u_old, v_old = d["u"].reshape(-1, dim), d["v"].reshape(-1, dim)
            # Every new site comes from one old site (splits): copy exactly; else momentum-weighted means.
            origin = np.full(self._n, -1, dtype=np.int64)
            origin[tie] = old
            u_new, v_new = np.zeros((self._n, dim)), np.zeros((self._n, dim))
            if np.array_equal(origin[tie], old):
                u_new[tie], v_new[tie] = u_old[old], v_old[old]
            else:
                weight = np.where(self._node_masses() > 0, self._node_masses(), 1e-300)
                total = np.bincount(tie, weights=weight, minlength=self._n)
                has = total > 0
                for c in range(dim):
                    for new, src in ((u_new, u_old), (v_new, v_old)):
                        s = np.bincount(tie, weights=weight * src[old, c], minlength=self._n)
                        new[has, c] = s[has] / total[has]
            self._send_ties(old, tie)
            self._tie = tie
            self._send_masks()
            u, v = u_new.ravel(), v_new.ravel()
            v[self._code == DOF_FIXED] = 0.0
            zeros = np.zeros(self._ns)
            self._send_state(u, v, zeros, zeros, self._energy)

        self._change(apply)

    def release_constraint(self, nodes, component: int) -> None:
        """Free the symmetry constraint on ``component`` of ``nodes``."""
        self._check_component(component)
        nodes = np.asarray(nodes, dtype=np.int64).ravel()
        if nodes.size and (nodes.min() < 0 or nodes.max() >= self._n):
            raise InputError("nodes", "index out of range", f"node indices in [0, {self._n})")

        def apply():
            self._symmetry[nodes, component] = False
            self._dt_cache = {}
            if self._process is not None:
                self._send_masks()

        self._change(apply)

    def set_alive(self, alive) -> None:
        """Cells with ``alive[e] == False`` carry no stiffness or mass (P0 mask, one reassembly)."""
        alive = alive_flags(alive, self._mesh.n_cells)
        if np.array_equal(alive, self._alive):
            return

        def apply():
            self._alive = alive.copy()
            self._dt_cache = {}
            if self._process is not None:
                self._send_alive()
                self._send_masks()
                d = self._dump(("u", "v", "a", "f"))
                held = self._code == DOF_FIXED
                if held.any():
                    v, a = d["v"].copy(), d["a"].copy()
                    v[held] = 0.0
                    a[held] = 0.0
                    self._send_state(d["u"], v, a, d["f"], self._energy)

        self._change(apply)

    # ================================================================ roll-back
    def resume_refusal(self) -> str:
        """``""``: :meth:`checkpoint` is plain arrays and numbers, and :meth:`restore` sends all of
        it (ties, alive cells, constraints, u, v, a, f, energies) to the FreeFem++ session of a new
        started instance, which then continues the run (equal to the uninterrupted one bit for
        bit in the resume tests)."""
        return ""

    def checkpoint(self) -> dict:
        """A copy of the full state (taken from FreeFEM): u, v, a, f, energies, step, ties, alive cells."""
        self._require_started()
        d = self._dump(("u", "v", "a", "f"))
        return {"u": d["u"].copy(), "v": d["v"].copy(), "a": d["a"].copy(), "f": d["f"].copy(),
                "energy": self._energy, "released": self._released, "step": self.step_index,
                "tie": self._tie.copy(), "alive": self._alive.copy(), "symmetry": self._symmetry.copy(),
                "stress": self._stress.copy(), "stress_step": self._stress_step,
                "watch": (self._watch_cells_arr.copy(), tuple(self._watch_comp)),
                "contact": None if self._contact_pass is None else (self._contact_pass.state(), self._contact_work)}

    def restore(self, state: dict) -> None:
        """Return to a state taken by :meth:`checkpoint` (topology included)."""
        self._require_started()
        if not np.array_equal(state["tie"], self._tie):
            self._send_ties(self._tie, state["tie"])
            self._tie = state["tie"].copy()
        if not np.array_equal(state["alive"], self._alive):
            self._alive = state["alive"].copy()
            self._send_alive()
        self._symmetry = state["symmetry"].copy()
        self._dt_cache = {}
        self._send_masks()
        self.step_index = state["step"]
        self._send_state(state["u"], state["v"], state["a"], state["f"], state["energy"])
        self._evaluate(contact=False)
        if self._contact_pass is not None:
            # The evaluation recomputed a without the contact forces: the checkpoint's a has them.
            self._send_state(state["u"], state["v"], state["a"], state["f"], state["energy"])
            pass_state, self._contact_work = state["contact"]
            self._contact_pass.set_state(pass_state)
        self._energy = state["energy"]
        self._released = state["released"]
        cells, comps = state["watch"]
        if np.array_equal(cells, self._watch_cells_arr) and comps == tuple(self._watch_comp):
            self._stress = state["stress"].copy()
            self._stress_step = state["stress_step"]
        else:
            self._stress_step = -1

    def close(self) -> None:
        """Ask FreeFem++ to quit, kill it if it does not within 2 s, close the pipes. Safe to call twice."""
        process, channel = self._process, self._channel
        self._process = None
        self._channel = None
        self._results = None          # unmapped once the views handed out are gone
        if process is not None:
            try:
                if process.alive() and channel is not None:
                    channel.send(process, "quit", timeout=2.0)
                    process.popen.wait(timeout=2.0)
            except Exception:         # noqa: BLE001 - closing must not fail; the kill below is final
                pass
            process.kill()
        if channel is not None:
            channel.close()
        if self._folder is not None:
            forget_files(self._folder.path)

    def __del__(self):
        try:
            self.close()
        except Exception:             # noqa: BLE001 - interpreter shutdown
            pass
