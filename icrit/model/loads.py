"""Load histories and boundary conditions.

Time functions are small frozen dataclasses with a vectorised ``__call__(t)``.
Boundary conditions name mesh groups (see :class:`icrit.model.mesh.Mesh`) and carry a
time function. Backends read these objects; nothing here knows about a backend.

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

from icrit.errors import InputError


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
    """Pressure on an edge group: positive pushes into the body (against the outward normal)."""

    #: Name of an edge group of the mesh.
    group: str
    #: Pressure history in Pa.
    history: TimeFunction


@dataclass(frozen=True)
class Traction:
    """A traction vector (tx, ty) in Pa on an edge group; ``None`` components are zero."""

    group: str
    tx: TimeFunction | None = None
    ty: TimeFunction | None = None


@dataclass(frozen=True)
class PrescribedMotion:
    """A history prescribed to one component (0 = x/r, 1 = y/z) of the nodes of a group."""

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
    """Zero normal displacement on a symmetry plane: component 0 for x = const, 1 for y = const."""

    group: str
    component: int


@dataclass(frozen=True)
class InitialVelocity:
    """Initial nodal velocity: a constant vector, or a function of the node coordinates.

    ``value`` is either a pair (vx, vy) or a callable ``f(points) -> (n, 2)``; ``group``
    limits it to the nodes of one group (``None``: every node).
    """

    value: tuple | Callable
    group: str | None = None

    def evaluate(self, points: np.ndarray) -> np.ndarray:
        if callable(self.value):
            v = np.asarray(self.value(points), dtype=float)
        else:
            v = np.broadcast_to(np.asarray(self.value, dtype=float), points.shape)
        if v.shape != points.shape:
            raise InputError("initial_velocity", v.shape, f"shape {points.shape}")
        return np.array(v)


@dataclass(frozen=True)
class InitialDisplacement:
    """Initial nodal displacement (e.g. a static preload solved beforehand).

    ``value`` is an array (n_nodes, 2) or a callable ``f(points) -> (n, 2)``; the body
    starts from it at rest unless an :class:`InitialVelocity` is given too.
    """

    value: np.ndarray | Callable

    def evaluate(self, points: np.ndarray) -> np.ndarray:
        v = self.value(points) if callable(self.value) else self.value
        v = np.asarray(v, dtype=float)
        if v.shape != points.shape:
            raise InputError("initial_displacement", v.shape, f"shape {points.shape}")
        return np.array(v)


#: Boundary conditions that fix a degree of freedom (kinematic constraints).
KINEMATIC = (PrescribedVelocity, PrescribedDisplacement, Symmetry)
