"""Load histories and boundary conditions.

Time functions are small frozen dataclasses with a vectorised ``__call__(t)``.
Boundary conditions name mesh groups (see :class:`icrit.model.mesh.Mesh` and
:class:`icrit.model.volume_mesh.VolumeMesh`) and carry a time function. Surface loads act on
a boundary group: edges of a 2D mesh, faces of a 3D one. Components are 0 (x, or r), 1 (y, or
z of an axisymmetric run) and, in 3D, 2 (z). Backends read these objects; nothing here knows
about a backend.

Examples
--------
>>> from icrit.model.loads import Trapezoid, Pulses
>>> p = Pulses((Trapezoid(1.0, rise=1.0, plateau=2.0, decay=1.0),
...             Trapezoid(0.5, rise=1.0, plateau=1.0, decay=1.0, start=6.0)))
>>> [float(p(t)) for t in (0.5, 2.0, 3.5, 5.0, 7.5)]
[0.5, 1.0, 0.5, 0.0, 0.5]
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from icrit.errors import InputError, closest_names


# ----------------------------------------------------------------- time functions
class TimeFunction:
    """Base class: a scalar history f(t), vectorised over t."""

    def __call__(self, t):  # pragma: no cover - abstract
        raise NotImplementedError


@dataclass(frozen=True)
class Constant(TimeFunction):
    #: The value at every time.
    value: float

    def __call__(self, t):
        return np.full_like(np.asarray(t, dtype=float), self.value)


@dataclass(frozen=True)
class Step(TimeFunction):
    """``amplitude`` for t >= ``start``, 0 before."""

    #: Value after the step.
    amplitude: float
    #: Time of the step in s.
    start: float = 0.0

    def __call__(self, t):
        t = np.asarray(t, dtype=float)
        return np.where(t >= self.start, self.amplitude, 0.0)


@dataclass(frozen=True)
class Ramp(TimeFunction):
    """``rate * (t - start)`` for t >= start, 0 before (unbounded linear ramp)."""

    #: Slope in units per second.
    rate: float
    #: Time the ramp starts in s.
    start: float = 0.0

    def __call__(self, t):
        t = np.asarray(t, dtype=float)
        return self.rate * np.maximum(t - self.start, 0.0)


@dataclass(frozen=True)
class Trapezoid(TimeFunction):
    """A pulse: linear rise to ``amplitude``, plateau, linear decay to zero.

    ``rise = decay = 0`` gives a rectangular pulse of duration ``plateau``.
    """

    #: Plateau value.
    amplitude: float
    #: Rise time in s (>= 0).
    rise: float
    #: Plateau duration in s (>= 0).
    plateau: float
    #: Decay time in s (>= 0).
    decay: float
    #: Time the rise starts in s.
    start: float = 0.0

    def __post_init__(self):
        for key in ("rise", "plateau", "decay"):
            if getattr(self, key) < 0:
                raise InputError(f"load.{key}", getattr(self, key), "a duration >= 0 s")

    def __call__(self, t):
        t = np.asarray(t, dtype=float) - self.start
        t1 = self.rise
        t2 = t1 + self.plateau
        t3 = t2 + self.decay
        out = np.zeros_like(t)
        if self.rise > 0:
            m = (t >= 0) & (t < t1)
            out = np.where(m, self.amplitude * t / self.rise, out)
        out = np.where((t >= t1) & (t < t2), self.amplitude, out)
        if self.decay > 0:
            m = (t >= t2) & (t < t3)
            out = np.where(m, self.amplitude * (t3 - t) / self.decay, out)
        return out


@dataclass(frozen=True)
class Pulses(TimeFunction):
    """The sum of several time functions (e.g. two consecutive pulses)."""

    #: The summed functions.
    parts: tuple

    def __call__(self, t):
        t = np.asarray(t, dtype=float)
        out = np.zeros_like(t)
        for part in self.parts:
            out = out + part(t)
        return out


@dataclass(frozen=True)
class Tabulated(TimeFunction):
    """Piecewise-linear interpolation of a table; constant beyond its ends."""

    #: Strictly increasing times in s.
    times: tuple
    #: Values at those times.
    values: tuple

    def __post_init__(self):
        times = np.asarray(self.times, dtype=float)
        values = np.asarray(self.values, dtype=float)
        if times.ndim != 1 or len(times) < 2 or times.shape != values.shape:
            raise InputError("load.table", (times.shape, values.shape),
                             "two 1D arrays of equal length >= 2 (times, values)")
        if np.any(np.diff(times) <= 0):
            raise InputError("load.table.times", list(times), "strictly increasing times")

    def __call__(self, t):
        return np.interp(np.asarray(t, dtype=float), self.times, self.values)


# ----------------------------------------------------------------- boundary conditions
@dataclass(frozen=True)
class Pressure:
    """Pressure on a boundary group (edges in 2D, faces in 3D): positive pushes into the body
    (against the outward normal)."""

    #: Name of an edge group (2D) or a face group (3D) of the mesh.
    group: str
    #: Pressure history in Pa.
    history: TimeFunction


@dataclass(frozen=True)
class Traction:
    """A traction vector (tx, ty) in 2D, (tx, ty, tz) in 3D, in Pa on a boundary group (edges
    in 2D, faces in 3D); ``None`` components are zero."""

    #: Name of an edge group (2D) or a face group (3D) of the mesh.
    group: str
    #: History of the x (or r) component.
    tx: TimeFunction | None = None
    #: History of the y (or z, axisymmetric) component.
    ty: TimeFunction | None = None
    #: History of the z component: 3D runs only (a 2D problem refuses it).
    tz: TimeFunction | None = None


@dataclass(frozen=True)
class PrescribedMotion:
    """A history prescribed to one component (0 = x/r, 1 = y/z; 2 = z in 3D) of the nodes of a group."""

    group: str
    component: int
    history: TimeFunction


@dataclass(frozen=True)
class PrescribedVelocity(PrescribedMotion):
    """Velocity of one component of the nodes of a group, in m/s."""


@dataclass(frozen=True)
class PrescribedDisplacement(PrescribedMotion):
    """Displacement of one component of the nodes of a group, in m."""


@dataclass(frozen=True)
class Symmetry:
    """Zero normal displacement on a symmetry plane: component 0 for x = const, 1 for y = const,
    2 for z = const (3D)."""

    group: str
    component: int


@dataclass(frozen=True)
class InitialVelocity:
    """Initial nodal velocity: a constant vector, or a function of the node coordinates.

    ``value`` is either a vector (vx, vy), (vx, vy, vz) in 3D, or a callable
    ``f(points) -> (n, dim)``; ``group`` limits it to the nodes of one group (``None``: every node).

    Examples
    --------
    >>> InitialVelocity((1.0, 0.0, -2.0)).evaluate(np.zeros((2, 3))).tolist()
    [[1.0, 0.0, -2.0], [1.0, 0.0, -2.0]]
    """

    #: A constant vector of one component per dimension, or ``f(points) -> (n, dim)``.
    value: tuple | Callable
    #: The group whose nodes start with it (``None``: every node).
    group: str | None = None

    def evaluate(self, points: np.ndarray) -> np.ndarray:
        """The velocity of every node of ``points`` (n, dim), shape (n, dim)."""
        if callable(self.value):
            v = np.asarray(self.value(points), dtype=float)
        else:
            v = np.asarray(self.value, dtype=float)
            try:
                v = np.broadcast_to(v, points.shape)
            except ValueError:                     # e.g. a pair (vx, vy) for a 3D mesh
                raise InputError("initial_velocity", v.shape,
                                 f"one component per dimension, shape {points.shape[1:]}") from None
        if v.shape != points.shape:
            raise InputError("initial_velocity", v.shape, f"shape {points.shape}")
        return np.array(v)


@dataclass(frozen=True)
class InitialDisplacement:
    """Initial nodal displacement (e.g. a static preload solved beforehand).

    ``value`` is an array (n_nodes, dim) or a callable ``f(points) -> (n, dim)``, dim = 2, or 3
    in 3D; the body starts from it at rest unless an :class:`InitialVelocity` is given too.
    """

    #: The displacement of every node (n_nodes, dim), or ``f(points) -> (n, dim)``.
    value: np.ndarray | Callable

    def evaluate(self, points: np.ndarray) -> np.ndarray:
        """The displacement of every node of ``points`` (n, dim), shape (n, dim)."""
        v = self.value(points) if callable(self.value) else self.value
        v = np.asarray(v, dtype=float)
        if v.shape != points.shape:
            raise InputError("initial_displacement", v.shape, f"shape {points.shape}")
        return np.array(v)


#: Boundary conditions that fix a degree of freedom (kinematic constraints).
KINEMATIC = (PrescribedVelocity, PrescribedDisplacement, Symmetry)

#: What the component numbers of each dimension mean (for messages).
COMPONENTS = {2: "0 (x or r) or 1 (y or z)", 3: "0 (x), 1 (y) or 2 (z)"}


def check_component(component, dim: int, field: str = "load.component"):
    """``component`` if it names a displacement component of a ``dim``-dimensional problem
    (0 .. dim - 1), else :class:`~icrit.errors.InputError` naming ``field`` and the allowed values.

    Examples
    --------
    >>> check_component(2, 3)
    2
    >>> check_component(2, 2)
    Traceback (most recent call last):
    ...
    icrit.errors.InputError: load.component = 2 is not allowed: expected 0 (x or r) or 1 (y or z) in 2D runs
    """
    if component not in range(dim):
        raise InputError(field, component, f"{COMPONENTS[dim]} in {dim}D runs")
    return component


def _check_group(group, groups: dict, field: str, what: str) -> None:
    if group not in groups:
        near = closest_names(str(group), groups)
        hint = f" (did you mean {' or '.join(repr(n) for n in near)}?)" if near else ""
        raise InputError(field, group, f"{what}{hint}: {', '.join(sorted(groups)) or '(none)'}")


def check_loads(loads, mesh, dim: int) -> None:
    """Refuse the loads that do not fit a mesh of dimension ``dim``.

    A surface load (:class:`Pressure`, :class:`Traction`) must name a boundary group: an edge
    group of a 2D mesh, a face group of a 3D one; a traction has no ``tz`` in 2D. A
    prescribed motion or a symmetry plane must take a component of the dimension and a group
    of the mesh (node, boundary or cell group), as must the group of an initial velocity.
    Loads of other kinds are left to their readers.

    Raises
    ------
    InputError
        Naming the load (``problem.loads[i].group`` etc.) and what is allowed: the valid
        groups, closest first, or the components of the dimension.

    Examples
    --------
    >>> from icrit.model.mesh import rectangle
    >>> check_loads((Pressure("rihgt", Constant(1.0)),), rectangle(1.0, 1.0, 1, 1), 2)
    Traceback (most recent call last):
    ...
    icrit.errors.InputError: problem.loads[0].group = 'rihgt' is not allowed: expected an edge group ...
    (did you mean 'right'?): bottom, left, right, top
    """
    if not loads:
        return
    boundary = mesh.face_groups if dim == 3 else mesh.edge_groups
    boundary_kind = "a face group of the mesh" if dim == 3 else "an edge group of the mesh"
    every = {**mesh.node_groups, **boundary, **mesh.cell_groups}
    for i, load in enumerate(loads):
        field = f"problem.loads[{i}]"
        if isinstance(load, (Pressure, Traction)):
            _check_group(load.group, boundary, f"{field}.group", boundary_kind)
            if isinstance(load, Traction) and load.tz is not None and dim != 3:
                raise InputError(f"{field}.tz", load.tz, "None in 2D runs (a traction in the plane has tx and ty)")
        elif isinstance(load, (PrescribedMotion, Symmetry)):
            check_component(load.component, dim, f"{field}.component")
            _check_group(load.group, every, f"{field}.group", "a node, boundary or cell group of the mesh")
        elif isinstance(load, InitialVelocity) and load.group is not None:
            _check_group(load.group, every, f"{field}.group", "a node, boundary or cell group of the mesh")
