"""The load schedule of a problem at the level of mesh-node dofs, for every backend.

Node dof ``dim n + c`` is component ``c`` of node ``n`` (dim = 2, or 3 in solid runs). Edge
loads (face loads in 3D) become consistent nodal forces (:func:`icrit.discrete.fem.load_pattern`),
one pattern per time function; kinematic constraints become masks and prescribed-motion groups.
The schedule gives, per substep, the load values and the motion of the groups that the
explicit central-difference scheme takes: the loads at the full steps, a prescribed velocity
at the half steps (the midpoint of its history), a prescribed displacement as its difference
quotient over the step. Every backend drives its solver with these same numbers.

Examples
--------
>>> from icrit.model.mesh import rectangle
>>> from icrit.model.materials import get_material
>>> from icrit.model.problem import Problem
>>> from icrit.model.loads import Constant, PrescribedVelocity, Pressure, Symmetry
>>> problem = Problem(rectangle(2.0, 1.0, 2, 1), (get_material("basalt"),), "plane_strain",
...                   (Pressure("right", Constant(3.0)), Symmetry("bottom", 1),
...                    PrescribedVelocity("left", 0, Constant(0.5))))
>>> loads = LoadModel(problem)
>>> loads.schedule.n_terms, loads.schedule.n_groups, int(loads.fixed[:, 1].sum()), int(loads.loaded.sum())
(1, 1, 3, 4)
>>> loads.schedule.group_velocities(np.array([0, 1]), 1e-3).tolist()
[[0.5], [0.5]]

In 3D every per-node array has three columns:

>>> from icrit.model.volume_mesh import box
>>> solid = Problem(box(2.0, 1.0, 1.0, 2, 1, 1), (get_material("basalt"),), "solid",
...                 (Pressure("xmax", Constant(3.0)), Symmetry("zmin", 2)))
>>> loads = LoadModel(solid)
>>> loads.fixed.shape, int(loads.fixed[:, 2].sum()), loads.patterns.shape
((12, 3), 6, (36, 1))
"""

from __future__ import annotations

import numpy as np

from icrit.discrete import fem
from icrit.errors import InputError
from icrit.model.loads import check_component

#: Prescribed-motion kinds of :class:`LoadModel` groups.
VELOCITY, DISPLACEMENT = 0, 1


def _values(history, times: np.ndarray) -> np.ndarray:
    """A history at ``times``, broadcast to their shape (a constant history may give a scalar)."""
    return np.broadcast_to(np.asarray(history(times), dtype=float), times.shape)


class LoadSchedule:
    """The time functions of a problem's loads and prescribed motions, evaluated at substeps.

    What a backend reads every substep (or block): the values of the nodal load terms and the
    targets of the prescribed-motion groups. Kept apart from the per-node arrays of
    :class:`LoadModel` so that a backend can keep the schedule without them.

    Parameters
    ----------
    terms : list of TimeFunction
        Time function of each load term.
    groups : list of (kind, history)
        Prescribed-motion groups (:data:`VELOCITY` or :data:`DISPLACEMENT`).
    """

    def __init__(self, terms: list, groups: list):
        self.terms = list(terms)
        self.groups = list(groups)

    @property
    def n_terms(self) -> int:
        return len(self.terms)

    @property
    def n_groups(self) -> int:
        return len(self.groups)

    def term_values(self, times: np.ndarray) -> np.ndarray:
        """Values of the load terms at ``times``, shape (len(times), n_terms)."""
        times = np.asarray(times, dtype=float)
        out = np.empty((len(times), self.n_terms))
        for i, history in enumerate(self.terms):
            out[:, i] = _values(history, times)
        return out

    def group_velocities(self, half_steps: np.ndarray, dt: float) -> np.ndarray:
        """Target velocity of each group over [t_h, t_{h+1}], shape (len(half_steps), n_groups).

        A velocity group takes its history at the midpoint; a displacement group the
        difference quotient of its history over the step.
        """
        t0 = np.asarray(half_steps, dtype=float) * dt
        out = np.empty((len(t0), self.n_groups))
        for i, (kind, history) in enumerate(self.groups):
            if kind == VELOCITY:
                out[:, i] = _values(history, t0 + 0.5 * dt)
            else:
                out[:, i] = (_values(history, t0 + dt) - _values(history, t0)) / dt
        return out

    def group_displacements(self, steps: np.ndarray, dt: float) -> np.ndarray:
        """Target displacement of each group at ``steps`` (0 for velocity groups, which
        integrate their velocity instead)."""
        t = np.asarray(steps, dtype=float) * dt
        out = np.zeros((len(t), self.n_groups))
        for i, (kind, history) in enumerate(self.groups):
            if kind == DISPLACEMENT:
                out[:, i] = _values(history, t)
        return out


class SteppedSchedule:
    """A :class:`LoadSchedule` at the substeps t_k = k Δt of one Δt, evaluated a chunk ahead.

    A backend stepped one substep at a time would otherwise call every time function once per
    substep (a Python call and small arrays each time: a sixth of a crack run's time). Here
    each series is evaluated for ``chunk`` substeps in one vectorised call and sliced: the
    values are the same numbers (each is the history at k Δt, evaluated elementwise). Step
    indices that are not consecutive are evaluated directly.

    Parameters
    ----------
    schedule : LoadSchedule
    dt : float
        The substep (s).
    chunk : int
        Substeps evaluated per call (>= 1).

    Examples
    --------
    >>> from icrit.model.loads import Ramp
    >>> stepped = SteppedSchedule(LoadSchedule([Ramp(2.0)], []), 0.5, chunk=4)
    >>> stepped.terms(np.arange(3, 6)).ravel().tolist()
    [3.0, 4.0, 5.0]
    """

    def __init__(self, schedule: LoadSchedule, dt: float, chunk: int = 256):
        if int(chunk) < 1:
            raise InputError("chunk", chunk, "an integer >= 1")
        self.schedule = schedule
        self.dt = float(dt)
        self.chunk = int(chunk)
        #: Per series: (first step, values of that step and the next ones).
        self._ahead: dict[str, tuple[int, np.ndarray]] = {}

    def _series(self, name: str, steps, evaluate) -> np.ndarray:
        steps = np.asarray(steps, dtype=np.int64).reshape(-1)
        n = len(steps)
        if n == 0:
            return evaluate(steps)
        first = int(steps[0])
        # One or two steps (a backend stepped one substep at a time) need no pass over the array.
        consecutive = int(steps[-1]) - first == n - 1 and (n <= 2 or bool(np.all(np.diff(steps) == 1)))
        if not consecutive:
            return evaluate(steps)
        start, values = self._ahead.get(name, (0, np.zeros((0, 0))))
        if not (start <= first and first + n <= start + len(values)):
            start, values = first, evaluate(np.arange(first, first + max(n, self.chunk)))
            self._ahead[name] = (start, values)
        return values[first - start:first - start + n]

    def terms(self, steps) -> np.ndarray:
        """:meth:`LoadSchedule.term_values` at ``steps`` Δt, shape (len(steps), n_terms)."""
        return self._series("terms", steps, lambda k: self.schedule.term_values(k.astype(float) * self.dt))

    def velocities(self, half_steps) -> np.ndarray:
        """:meth:`LoadSchedule.group_velocities` over the half steps, shape (len(half_steps), n_groups)."""
        return self._series("velocities", half_steps, lambda k: self.schedule.group_velocities(k, self.dt))

    def displacements(self, steps) -> np.ndarray:
        """:meth:`LoadSchedule.group_displacements` at ``steps``, shape (len(steps), n_groups)."""
        return self._series("displacements", steps, lambda k: self.schedule.group_displacements(k, self.dt))


class LoadModel:
    """Loads, constraints and initial conditions of a :class:`~icrit.model.problem.Problem`.

    Per-node arrays have one column per displacement component, ``dim`` = ``problem.dim``:
    2, or 3 in solid runs; node dof ``dim n + c`` is component c of node n.

    Attributes
    ----------
    dim : int
        Components per node.
    pattern : icrit.discrete.fem.LoadPattern
        The nodal load entries (node, component, term, coefficient), adjacent edges (faces)
        summed.
    terms : list of TimeFunction
        Time function of each load pattern.
    groups : list of (kind, history)
        Prescribed-motion groups (:data:`VELOCITY` or :data:`DISPLACEMENT`).
    group_kind : numpy.ndarray of int
        The kind of each group.
    node_group : numpy.ndarray of int32, shape (n_nodes, dim)
        Group index of each node dof (-1: none).
    symmetry : numpy.ndarray of bool, shape (n_nodes, dim)
        Node dofs held by a symmetry plane (the constraints a crack may release).
    axis : numpy.ndarray of bool, shape (n_nodes, dim)
        u_r of the nodes on the axis r = 0 in axisymmetric runs (always held); all False in
        plane and solid runs.
    loaded : numpy.ndarray of bool, shape (n_nodes, dim)
        Node dofs with a nodal load entry: every component of every node of a loaded edge
        (face) (their work is booked).
    initial_velocity : numpy.ndarray, shape (n_nodes, dim)
        The initial velocity of every node (a later :class:`~icrit.model.loads.InitialVelocity`
        overrides an earlier one on its nodes).
    initial_displacement : icrit.model.loads.InitialDisplacement or None
        At most one (its field is (n_nodes, dim)).

    Raises
    ------
    InputError
        For a load of an unknown kind, a component beyond the problem's dimension, or two
        :class:`~icrit.model.loads.InitialDisplacement`.
    """

    def __init__(self, problem):
        from icrit.model.loads import (
            InitialDisplacement,
            InitialVelocity,
            PrescribedDisplacement,
            PrescribedVelocity,
            Pressure,
            Symmetry,
            Traction,
        )

        mesh = problem.mesh
        n = mesh.n_nodes
        self.dim = dim = problem.dim
        self.pattern = fem.load_pattern(mesh, problem.loads, problem.analysis, problem.thickness)
        self.terms = list(self.pattern.histories)
        self.groups = []
        self.node_group = np.full((n, dim), -1, dtype=np.int32)
        self.symmetry = np.zeros((n, dim), dtype=bool)
        self.axis = np.zeros((n, dim), dtype=bool)
        self.axis[:, 0] = fem.axis_nodes(mesh, problem.analysis)
        self.initial_velocity = np.zeros((n, dim))
        self.initial_displacement = None
        for load in problem.loads:
            if isinstance(load, (Pressure, Traction)):
                continue                          # in the load pattern
            if isinstance(load, (PrescribedVelocity, PrescribedDisplacement)):
                check_component(load.component, dim)
                kind = VELOCITY if isinstance(load, PrescribedVelocity) else DISPLACEMENT
                self.node_group[mesh.nodes_of(load.group), load.component] = len(self.groups)
                self.groups.append((kind, load.history))
            elif isinstance(load, Symmetry):
                check_component(load.component, dim)
                self.symmetry[mesh.nodes_of(load.group), load.component] = True
            elif isinstance(load, InitialVelocity):
                nodes = np.arange(n) if load.group is None else mesh.nodes_of(load.group)
                self.initial_velocity[nodes] = load.evaluate(mesh.points)[nodes]
            elif isinstance(load, InitialDisplacement):
                if self.initial_displacement is not None:
                    raise InputError("problem.loads", "two InitialDisplacement",
                                     "at most one InitialDisplacement (add the fields into one)")
                self.initial_displacement = load
            else:
                raise InputError("problem.loads", type(load).__name__,
                                 "Pressure, Traction, PrescribedVelocity, PrescribedDisplacement, "
                                 "Symmetry, InitialVelocity or InitialDisplacement")
        self.group_kind = np.array([g[0] for g in self.groups], dtype=np.int32)
        self.loaded = np.zeros((n, dim), dtype=bool)
        self.loaded[self.pattern.node, self.pattern.comp] = True
        #: The time functions of the terms and groups, evaluated at substeps.
        self.schedule = LoadSchedule(self.terms, self.groups)
        self._patterns = None

    @property
    def fixed(self) -> np.ndarray:
        """Node dofs held by a symmetry plane or the axis, (n_nodes, dim) bool (a new array)."""
        return self.symmetry | self.axis

    @property
    def patterns(self) -> np.ndarray:
        """Nodal force per unit value of each term, dense, shape (dim n_nodes, n_terms)."""
        if self._patterns is None:
            n_dofs = self.dim * len(self.symmetry)
            dense = np.zeros((n_dofs, self.schedule.n_terms))
            dense[self.dim * self.pattern.node + self.pattern.comp, self.pattern.term] = self.pattern.coef
            self._patterns = dense
        return self._patterns
