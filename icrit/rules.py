"""Fracture rules: how the criterion is evaluated and what a fulfilled criterion does.

A rule is attached to a running backend. After every substep the orchestrator
calls :meth:`FractureRule.after_substep`; the rule reads the stresses it needs,
pushes them into its incubation-time windows (:mod:`icrit.criterion`), and, where
the criterion holds, releases couple sets, kills elements or advances a crack,
returning the :class:`~icrit.events.Event` records.

Rules
-----
:class:`ElementStressRule`
    Criterion (5): the window of the element normal stresses, per direction.
    ``action="none"`` only records where and when it is met (first time per cell
    and direction); ``"ties"`` releases couple sets by direction (paper, section 8);
    ``"erode"`` kills the element (element death).
:class:`icrit.crack_line.CrackLineRule`
    A crack growing along a symmetry line of a half model, by constraint release;
    criterion (3) on K_I or (1) on the stress averaged over d ahead of the tip.
"""

from __future__ import annotations

import abc
import math

import numpy as np

from .criterion import IncubationWindow
from .errors import InputError
from .events import Event

#: Stress component evaluated for each release direction.
DIRECTION_COMPONENT = {"x": "xx", "y": "yy", "t": "tt"}


class FractureRule(abc.ABC):
    """Base class of the fracture rules."""

    #: True if the rule changes couple sets or kills elements (the stable time step must
    #: then hold for the fully released mesh).
    changes_topology: bool = False

    @abc.abstractmethod
    def attach(self, backend, problem, dt: float) -> None:
        """Called once, after ``backend.start(dt)`` and before the first substep."""

    @abc.abstractmethod
    def after_substep(self, backend, step: int) -> list:
        """Evaluate the criterion after substep ``step``; apply releases; return the events."""

    def series(self) -> dict:
        """Scalars recorded on the time axis (e.g. ``crack/length``); names → float."""
        return {}

    def summary(self) -> dict:
        """Figures for the run summary (e.g. the peak criterion value)."""
        return {}

    @abc.abstractmethod
    def state(self):
        """A copy of the rule's state, for roll-back."""

    @abc.abstractmethod
    def set_state(self, state) -> None:
        """Return to a state from :meth:`state`."""


def _material_groups(problem, cells: np.ndarray):
    """Split ``cells`` by material: list of (material, positions into ``cells``)."""
    mats = problem.material_of_cell[cells]
    return [(problem.materials[m], np.flatnonzero(mats == m)) for m in np.unique(mats)]


class ElementStressRule(FractureRule):
    """Criterion (5): (1/τ)∫σ_ii dt ≥ σc in the elements, per direction i.

    Parameters
    ----------
    directions : sequence of {"x", "y", "t"}
        Which normal stresses are checked ("t": hoop stress σθθ, axisymmetric runs).
    action : {"none", "ties", "erode"}
        What a fulfilled criterion does.
    cells : array of int, optional
        The cells that can fracture (default: all).
    couples : icrit.couples.CoupleSets, optional
        Required for ``action="ties"``.
    max_blocks : int
        History memory cap of the windows (see :class:`~icrit.criterion.IncubationWindow`).
    """

    def __init__(self, directions=("x", "y"), action="none", cells=None, couples=None, max_blocks=32):
        for d in directions:
            if d not in DIRECTION_COMPONENT:
                raise InputError("criterion.directions", d, "'x', 'y' or 't'")
        if action not in ("none", "ties", "erode"):
            raise InputError("criterion.action", action, "'none', 'ties' or 'erode'")
        if action == "ties" and couples is None:
            raise InputError("criterion.action", action, "a split-node mesh (couple sets) for 'ties'")
        if action == "ties" and "t" in directions:
            raise InputError("criterion.directions", "t", "'x'/'y' with action 'ties' "
                             "(hoop tension cannot split a 2D couple set: use action 'erode')")
        self.directions = tuple(directions)
        self.action = action
        self.cells_arg = cells
        self.couples = couples
        self.max_blocks = max_blocks
        self.changes_topology = action != "none"
        self.peak = -math.inf

    # ------------------------------------------------------------------ set-up
    def attach(self, backend, problem, dt):
        n = problem.mesh.n_cells
        self.problem = problem
        self.cells = np.arange(n) if self.cells_arg is None else np.asarray(self.cells_arg, dtype=np.int64)
        components = tuple(DIRECTION_COMPONENT[d] for d in self.directions)
        if "tt" in components and problem.analysis != "axisymmetric":
            raise InputError("criterion.directions", "t", "hoop stress only in axisymmetric runs")
        backend.watch(self.cells, components)
        self.groups = []
        for material, pos in _material_groups(problem, self.cells):
            window = IncubationWindow(len(pos) * len(components), material.tau, dt, max_blocks=self.max_blocks)
            window.reset()
            self.groups.append((material, pos, window))
        self.alive = np.ones(n, dtype=bool)
        self.fired = np.zeros((len(self.cells), len(components)), dtype=bool)
        self.dt = dt
        self._window_values = np.zeros((len(self.cells), len(components)))
        self._window_previous = np.zeros_like(self._window_values)
        self._threshold = np.empty(len(self.cells))
        for material, pos, _ in self.groups:
            self._threshold[pos] = material.sigma_c

    # ------------------------------------------------------------------ stepping
    def _push(self, backend):
        stress = backend.element_stress()
        for _, pos, window in self.groups:
            window.push(np.ascontiguousarray(stress[pos]).ravel())
            self._window_values[pos] = window.value.reshape(len(pos), -1)
            self._window_previous[pos] = window.previous_value.reshape(len(pos), -1)

    def after_substep(self, backend, step):
        self._push(backend)
        values = self._window_values
        current_peak = float(values.max()) if values.size else -math.inf
        self.peak = max(self.peak, current_peak)
        if current_peak < self._threshold.min():
            return []
        if self.action == "ties":
            return self._release_ties(backend, step)
        return self._cells_events(backend, step)

    def _crossing_time(self, backend, previous, value, threshold):
        theta = np.clip((threshold - previous) / np.where(value > previous, value - previous, 1.0), 0.0, 1.0)
        return backend.time - (1.0 - theta) * self.dt

    def _cells_events(self, backend, step):
        hit = (self._window_values >= self._threshold[:, None]) & ~self.fired
        if self.action == "erode":
            hit &= self.alive[self.cells][:, None]
        rows, cols = np.nonzero(hit)
        if rows.size == 0:
            return []
        self.fired[rows, cols] = True
        centroids = self.problem.mesh.centroids()
        kind = "kill" if self.action == "erode" else "detected"
        events = []
        for r, c in zip(rows, cols):
            cell = int(self.cells[r])
            t = self._crossing_time(backend, self._window_previous[r, c], self._window_values[r, c],
                                    self._threshold[r])
            events.append(Event(time=float(t), step=step, x=float(centroids[cell, 0]),
                                y=float(centroids[cell, 1]), direction=self.directions[c], kind=kind,
                                value=float(self._window_values[r, c]), threshold=float(self._threshold[r]),
                                index=cell, form="5"))
        if self.action == "erode":
            killed = np.unique(self.cells[rows])
            self.alive[killed] = False
            if self.couples is not None:
                self.couples.kill(killed)
                backend.set_tie(self.couples.tie)
            backend.set_alive(self.alive)
        return events

    def _release_ties(self, backend, step):
        # Couple-set values are means of the cells' windows (the window is linear in its input).
        full_value = np.zeros((self.problem.mesh.n_cells, len(self.directions)))
        full_prev = np.zeros_like(full_value)
        full_value[self.cells] = self._window_values
        full_prev[self.cells] = self._window_previous
        threshold_of_cell = np.full(self.problem.mesh.n_cells, np.inf)
        threshold_of_cell[self.cells] = self._threshold
        hits = {}
        for c, direction in enumerate(self.directions):
            op = self.couples.averaging_operator(direction)
            if op.shape[0] == 0:
                continue
            sites = self.couples.candidates(direction)
            value = op @ full_value[:, c]
            threshold = (op != 0).multiply(threshold_of_cell[None, :]).max(axis=1).toarray().ravel()
            hit = np.flatnonzero(value >= threshold)
            for i in hit:
                prev = float(op[i] @ full_prev[:, c])
                hits.setdefault(int(sites[i]), []).append((direction, float(value[i]), prev, float(threshold[i])))
        if not hits:
            return []
        events = []
        for site, found in hits.items():
            direction = "both" if len(found) > 1 else found[0][0]
            value = max(f[1] for f in found)
            prev = max(f[2] for f in found)
            threshold = found[0][3]
            records = self.couples.release([site], direction)
            for rec in records:
                t = self._crossing_time(backend, prev, value, threshold)
                events.append(Event(time=float(t), step=step, x=float(rec.position[0]), y=float(rec.position[1]),
                                    direction=rec.direction, kind="release", value=value, threshold=threshold,
                                    index=int(rec.site), form="5"))
        if events:
            backend.set_tie(self.couples.tie)
        return events

    def summary(self):
        return {"peak_criterion": self.peak}

    def state(self):
        return {"windows": [w.state() for _, _, w in self.groups], "alive": self.alive.copy(),
                "fired": self.fired.copy(), "peak": self.peak,
                "couples": None if self.couples is None else self.couples.state()}

    def set_state(self, state):
        for (_, _, w), s in zip(self.groups, state["windows"]):
            w.set_state(s)
        self.alive = state["alive"].copy()
        self.fired = state["fired"].copy()
        self.peak = state["peak"]
        if self.couples is not None:
            self.couples.set_state(state["couples"])

