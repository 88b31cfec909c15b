"""Per-substep passes of the numpy backend: forces that are not ``K u`` (contact, bulk viscosity).

The stepping kernel of :mod:`icrit.adapters.numpy_backend` computes, in one
pass over the cells, ``u_{n+1}``, ``v_{n+½}`` and ``a_{n+1} = M⁻¹(f_ext − K u_{n+1})``.
A :class:`SubstepPass` runs after that pass and adds its own force ``g`` to the
accelerations, ``a_{n+1} += M⁻¹ g_{n+1}``, before the next substep uses them:
kinematic contact (a force that stops the predicted interpenetration) and
artificial bulk viscosity (a pressure from the volumetric strain rate at
``v_{n+½}``) both fit this form, and neither needs a second force evaluation.

A pass sees the backend through a :class:`StepperState`: the mesh numbering, the element
tables, the state and the energy sums, each documented with its shape and whether the
pass may write it.

A pass that changes ``a`` must keep the backend's energy bookkeeping exact:

* the leapfrog kinetic energy of the substep, ``½ Σ m v_{n+½} (v_{n+½} + Δt a_{n+1})``,
  is :attr:`StepperState.kinetic`: add ``½ Σ m v_{n+½} Δt Δa`` over the changed dofs
  (:meth:`StepperState.add_kinetic`);
* the work of its forces over the substep (trapezoidal, ``½ (g_n + g_{n+1})·(u_{n+1} − u_n)``,
  the form the kernel uses for the loads) goes to :attr:`SubstepPass.dissipated` with
  the opposite sign (a contact or a viscosity only takes energy out), so that
  ``kinetic + strain + released + dissipated = external + initial`` still holds;
* at loaded and prescribed dofs the kernel books ``½ (m a_n + f_int,n)·Δu`` as external
  work, and ``m a_n`` already holds the pass's force of the previous state: take that
  half back out of :attr:`StepperState.external_work` (:meth:`StepperState.add_external_work`;
  the contact and viscosity passes show how).

With passes, :meth:`NumpyBackend.advance` runs the kernel one substep at a time
(the pass must see every substep); without any, the kernel takes up to
65536 substeps per call as before.
"""

from __future__ import annotations

import abc
import math

import numpy as np


class StepperState:
    """The numpy backend's state as its substep passes see it.

    Every attribute reads the backend when it is accessed. The backend replaces arrays when
    the topology changes (ties, kills) or the active cells grow, and then calls each pass's
    :meth:`SubstepPass.rebuild`: a pass keeps no array of this view across a rebuild, except
    to recognise it (:attr:`site_of_node` is replaced when the ties change, never changed in
    place).

    Site dofs are interleaved: dof ``2 s + c`` is component c (0: x or r, 1: y or z) of site
    s. The state arrays (:attr:`u`, :attr:`v`, :attr:`a`, :attr:`inverse_mass`,
    :attr:`kind_stiffness`) are in the backend's ``precision`` (float64 or float32).

    A pass writes only :attr:`a`, in :meth:`SubstepPass.apply` and on free and loaded dofs,
    and the energy sums, through :meth:`add_kinetic` and :meth:`add_external_work`; every
    other array is read-only.

    Parameters
    ----------
    backend : icrit.adapters.numpy_backend.NumpyBackend
        The backend whose state this is.
    """

    def __init__(self, backend):
        self._backend = backend

    # ------------------------------------------------------------ the run
    @property
    def problem(self):
        """The :class:`~icrit.model.problem.Problem` of the run (mesh, materials, analysis, loads)."""
        return self._backend.problem

    @property
    def dt(self) -> float | None:
        """The substep, in s (None before ``start()``)."""
        return self._backend._dt

    @property
    def step_index(self) -> int:
        """Substeps taken since t = 0: the state is that of time ``step_index × dt``."""
        return self._backend.step_index

    @property
    def time(self) -> float:
        """Time of the state, in s."""
        return self._backend.time

    def critical_dt(self, released: bool = False) -> float:
        """The backend's stability limit, passes included (``NumpyBackend.critical_dt``)."""
        return self._backend.critical_dt(released=released)

    # ------------------------------------------------------------ cells
    @property
    def cell_sites(self) -> np.ndarray:
        """Site of each node of each cell, (n_cells, nodes_per_cell) int32; replaced when ties change."""
        return self._backend._cell_sites

    @property
    def cell_kind(self) -> np.ndarray:
        """Element kind of each cell, (n_cells,) int32, numbered 0..n_kinds-1: cells of one kind
        (same shape, material and, in axisymmetric runs, radius) share their element matrices."""
        return self._backend._ke_id

    @property
    def kind_stiffness(self) -> np.ndarray:
        """Element stiffness matrix of each kind, (n_kinds, nd, nd), nd = 2 nodes_per_cell,
        dofs ordered x0, y0, x1, ... (exactly symmetric)."""
        return self._backend._stiffness_table

    @property
    def kind_mass(self) -> np.ndarray:
        """Lumped mass of each node of a cell of each kind, (n_kinds, nodes_per_cell) float64, in kg
        (plane runs: for the problem's thickness; axisymmetric runs: per radian)."""
        return self._backend._cell_mass

    @property
    def alive(self) -> np.ndarray:
        """True for the cells not killed, (n_cells,) bool; replaced when cells are killed."""
        return self._backend._alive

    @property
    def live_cells(self) -> np.ndarray:
        """The cells not killed, ascending, (n_live,) int32."""
        return self._backend._live

    @property
    def active_cells(self) -> np.ndarray:
        """The cells the kernel visits, ascending, (n_active,) int32: the live cells, or, while
        dormant cells are skipped, those a disturbance may have reached (it grows, and each
        pass gets ``rebuild()`` then); all live cells while the passes give their ``dt_factor()``."""
        return self._backend._order

    @property
    def version(self) -> int:
        """A number that changes with every change of the cells or of :attr:`dof_code` (a
        released constraint changes the codes without a rebuild)."""
        return self._backend._version

    # ------------------------------------------------------------ sites and dofs
    @property
    def site_of_node(self) -> np.ndarray:
        """Site of each mesh node, (n_nodes,) int64; a new array whenever the ties change."""
        return self._backend._site_of_node

    @property
    def n_sites(self) -> int:
        """Number of sites (the number of dofs over the components per site: 2, 3 in a solid)."""
        return len(self._backend._u) // self._backend._dim

    @property
    def site_mass(self) -> np.ndarray:
        """Lumped mass of each site, (n_sites,) float64, in kg (0 for a site of killed cells only)."""
        return self._backend._mass

    @property
    def inverse_mass(self) -> np.ndarray:
        """1 / :attr:`site_mass`, (n_sites,), 0 for a site without mass."""
        return self._backend._inv_mass

    @property
    def dof_code(self) -> np.ndarray:
        """Code of each dof, (2 n_sites,) int32: ``DOF_FREE``, ``DOF_LOADED``, ``DOF_FIXED``
        (:mod:`icrit.discrete.dofs`) or, >= 0, the prescribed-motion group that drives it."""
        return self._backend._code

    @property
    def held_by_symmetry(self) -> np.ndarray:
        """True where component c of node n is held by a symmetry plane or the axis r = 0,
        (n_nodes, dim) bool (a new array; a released constraint is no longer held)."""
        return self._backend._node_symmetry | self._backend._node_axis

    # ------------------------------------------------------------ state
    @property
    def u(self) -> np.ndarray:
        """Displacement u_{n+1} of the site dofs, (2 n_sites,), in m."""
        return self._backend._u

    @property
    def v(self) -> np.ndarray:
        """Half-step velocity v_{n+½} of the site dofs, (2 n_sites,), in m/s."""
        return self._backend._v

    @property
    def a(self) -> np.ndarray:
        """Acceleration a_{n+1} of the site dofs, (2 n_sites,), in m/s²: a pass adds M⁻¹ g to it
        in :meth:`SubstepPass.apply`, on free and loaded dofs only."""
        return self._backend._a

    # ------------------------------------------------------------ energies
    @property
    def kinetic(self) -> float:
        """Leapfrog kinetic energy of the substep, ½ Σ m v_{n+½} (v_{n+½} + Δt a_{n+1}), in J."""
        return float(self._backend._acc[0])

    def add_kinetic(self, delta: float) -> None:
        """Add ``delta`` J to :attr:`kinetic`: ½ Σ m v_{n+½} Δt Δa over the dofs whose a changed."""
        self._backend._acc[0] += delta

    @property
    def external_work(self) -> float:
        """Work of the loads and of the prescribed motions since t = 0, in J."""
        return float(self._backend._acc[2])

    def add_external_work(self, delta: float) -> None:
        """Add ``delta`` J to :attr:`external_work` (e.g. take back out the part of a pass's own
        force that the kernel booked at loaded dofs)."""
        self._backend._acc[2] += delta

    @property
    def released(self) -> float:
        """Energy released by changes of topology since t = 0, in J."""
        return float(self._backend._released)

    @property
    def initial_energy(self) -> float:
        """Energy of the initial state, in J (``NumpyBackend.initial_energy``)."""
        return self._backend.initial_energy()

    @property
    def growth_cap(self) -> float:
        """Factor on the energy scale above which the run counts as unstable (the backend's
        growth check; a pass that can go unstable on its own checks its part against it)."""
        return self._backend._growth_cap


class SubstepPass(abc.ABC):
    """A force applied after each kernel pass of the numpy backend.

    Parameters
    ----------
    stepper : StepperState
        The backend's state as the pass sees it: what it reads, the accelerations it
        changes and the energy sums it books its work in.
    """

    #: True if the backend may skip dormant cells with this pass: the pass computes its forces
    #: over :attr:`StepperState.active_cells`, or only where sites move (a site it pushes
    #: away from the moving region joins them), and expects :meth:`rebuild` when they grow.
    supports_dormant_cells: bool = False

    def __init__(self, stepper):
        self.stepper = stepper
        #: Energy this pass has taken out of the mesh since t = 0, in J (>= 0).
        self.dissipated = 0.0

    @property
    def normal_force(self) -> float:
        """Normal contact force of this pass after the last substep, in N (0.0: no contact)."""
        return 0.0

    @property
    def pressure(self) -> float:
        """Mean contact pressure of this pass after the last substep, in Pa (NaN: no contact)."""
        return math.nan

    @property
    def escaped_nodes(self) -> int:
        """Nodes a contact left out after they crossed a symmetry plane of the model (0: none)."""
        return 0

    def reset(self) -> None:
        """Forget all history (called by ``start()`` before the initial evaluation)."""
        self.dissipated = 0.0

    def dt_factor(self) -> float:
        """Factor (<= 1) by which this pass lowers the stability limit of the elastic mesh."""
        return 1.0

    @abc.abstractmethod
    def apply(self, advanced: bool) -> None:
        """Add this pass's force to :attr:`StepperState.a` at the current state.

        ``advanced`` is True after a substep (book the work of the substep) and False
        after a re-evaluation of the same state (start, topology change, restore):
        then replace the force of the current state without booking work.
        """

    def rebuild(self) -> None:  # noqa: B027 - an optional hook, doing nothing by default
        """The node→site map, the alive cells, the constraints or the active cells changed.

        An optional hook: the default does nothing; a pass that keeps something derived from
        them (the contact and viscosity passes) overrides it."""

    def state(self):
        """What :meth:`set_state` needs to return to this instant (for checkpoints)."""
        return self.dissipated

    def set_state(self, state) -> None:
        self.dissipated = state
