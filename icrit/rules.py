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
:class:`CrackLineRule`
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


def ahead_operator(x0: np.ndarray, x1: np.ndarray, points: np.ndarray, d: float):
    """Sparse operator of form (1): row k averages a piecewise-constant field over [points_k, points_k + d].

    Cell i covers [x0_i, x1_i] along the line; its weight in row k is its overlap with the
    interval divided by d, so each row integrates the field exactly (as
    :func:`icrit.criterion.ahead_average` does for one point).
    """
    import scipy.sparse as sp

    lo = np.maximum(x0[None, :], points[:, None])
    hi = np.minimum(x1[None, :], points[:, None] + d)
    overlap = np.clip(hi - lo, 0.0, None)
    return sp.csr_matrix(overlap / d)


class CrackLineRule(FractureRule):
    """A crack growing along the symmetry line y = y_line of a half model.

    The crack faces lie on y = y_line for x < x_tip; ahead of the tip the line
    carries a symmetry constraint (u_y = 0). Two forms of the criterion are
    evaluated at the tip every substep:

    * form (3): the window of K_I(t), from the dynamic J domain integral
      (:class:`icrit.sif.JIntegral`, a domain of fixed physical size around the tip);
    * form (1): the window of the stress σyy averaged over [x_tip, x_tip + d]. The
      integral of σyy over the interval is taken from the forces the symmetry constraint
      exerts on the line nodes (their weak tractions: with the hat functions' partition of
      unity, ∫σyy dx = Σ w_k R_k with w = 1 inside, ½ at a node at either end whose hat
      reaches past it, 1 at the tip, whose hat has no ligament behind it). This converges
      far faster at a crack tip than the centroid stresses of the row of cells along the
      line, which smooth the singular field (measured on ``freund``: the cell estimate is
      still 20 % low at h = d/8, the force estimate within 2 % of the K-equivalent
      already at h = d/2). Backends without constraint forces fall back to the cell
      estimate (``stress_source = "cells"``).

    The first time each form is met at the initial tip it is recorded ("detected").
    With ``advance=True`` the form named by ``release_form`` advances the crack by
    exactly d each time it is met at the current tip: the symmetry constraint of the
    line nodes in (x_tip, x_tip + d] is released.

    Parameters
    ----------
    line_nodes : array of int
        Nodes on the line ahead of (and at) the initial tip.
    face_edges : array (k, 2)
        Loaded crack-face edges (for the face term of J).
    face_pressure : callable
        p(t) on the faces, in Pa.
    x_tip : float
        Initial tip position.
    j_radius : float
        Radius of the J domain (fixed physical size).
    release_form : {"3", "1"}
    advance : bool
    """

    def __init__(self, line_nodes, face_edges, face_pressure, x_tip, j_radius, *, y_line=0.0,
                 release_form="3", advance=False, initial_length=0.0, max_blocks=32,
                 stress_source="constraint"):
        if release_form not in ("3", "1"):
            raise InputError("criterion.form", release_form, "'3' (K_I) or '1' (stress over d ahead of the tip)")
        self.line_nodes = np.asarray(line_nodes, dtype=np.int64)
        self.face_edges = np.asarray(face_edges, dtype=np.int64)
        self.face_pressure = face_pressure
        self.x_tip0 = float(x_tip)
        self.x_tip = float(x_tip)
        self.y_line = float(y_line)
        self.j_radius = float(j_radius)
        if stress_source not in ("constraint", "cells"):
            raise InputError("criterion.stress_source", stress_source, "'constraint' or 'cells'")
        self.stress_source = stress_source
        self.release_form = release_form
        self.advance = advance
        self.initial_length = float(initial_length)
        self.max_blocks = max_blocks
        self.k_current = 0.0
        self.first = {"3": None, "1": None}
        self.peak_k = -math.inf
        self.peak_s = -math.inf

    def attach(self, backend, problem, dt):
        from .sif import JIntegral

        mesh = problem.mesh
        self.problem = problem
        self.dt = dt
        xs = mesh.points[self.line_nodes, 0]
        order = np.argsort(xs)
        self.line_nodes = self.line_nodes[order]
        self.line_x = xs[order]
        # The row of cells along the line, ahead of the initial tip.
        centroids = mesh.centroids()
        cells_xy = mesh.points[mesh.cells]
        touches = np.any(np.abs(cells_xy[:, :, 1] - self.y_line) <= 1e-9 * mesh.cell_sizes()[:, None], axis=1)
        ahead = touches & (centroids[:, 0] > self.x_tip0)
        self.row_cells = np.flatnonzero(ahead)
        if self.row_cells.size == 0:
            raise InputError("crack line", self.y_line, "a line along cell edges with cells ahead of the tip")
        cell_material = problem.material_of(int(self.row_cells[0]))
        self.material = cell_material
        self.d = cell_material.d
        x0 = cells_xy[self.row_cells, :, 0].min(axis=1)
        x1 = cells_xy[self.row_cells, :, 0].max(axis=1)
        # Candidate points: line nodes from the tip on, at which a window of d still lies on the row.
        usable = (self.line_x >= self.x_tip0 - 1e-12) & (self.line_x + self.d <= x1.max() + 1e-12 * self.d)
        self.points_x = self.line_x[usable]
        if self.stress_source == "constraint":
            try:
                backend.constraint_force(self.line_nodes[:1], 1)
            except NotImplementedError:
                self.stress_source = "cells"
        if self.stress_source == "constraint":
            self.ahead = self._force_operator()
        else:
            self.ahead = ahead_operator(x0, x1, self.points_x, self.d)
            backend.watch(self.row_cells, ("yy",))
        self.jint = JIntegral(mesh, cell_material, problem.analysis, tip=(self.x_tip0, self.y_line),
                              radius=self.j_radius, face_edges=self.face_edges)
        self.k_window = IncubationWindow(1, cell_material.tau, dt, max_blocks=self.max_blocks)
        self.k_window.reset()
        self.s_window = IncubationWindow(len(self.points_x), cell_material.tau, dt, max_blocks=self.max_blocks)
        self.s_window.reset()
        self.tip_point = 0
        self.advances = 0

    def _force_operator(self):
        """Rows: candidate points; columns: line nodes; ∫σyy over [x_k, x_k + d] = -(row · R)."""
        import scipy.sparse as sp

        tol = 1e-9 * self.d
        rel = self.line_x[None, :] - self.points_x[:, None]
        weights = np.where((rel > tol) & (rel < self.d - tol), 1.0, 0.0)
        weights = weights + np.where((np.abs(rel) <= tol) | (np.abs(rel - self.d) <= tol), 0.5, 0.0)
        return sp.csr_matrix(-weights / self.d)

    def _line_stress(self, backend) -> np.ndarray:
        """σyy averaged over d ahead of every candidate point."""
        if self.stress_source == "cells":
            return self.ahead @ backend.element_stress()[:, 0]
        forces = backend.constraint_force(self.line_nodes, 1)
        values = self.ahead @ forces
        # At the tip the hat function has no ligament behind it: its whole force belongs ahead.
        tip_node = int(np.argmin(np.abs(self.line_x - self.points_x[self.tip_point])))
        values[self.tip_point] -= 0.5 * forces[tip_node] / self.d
        return values

    def _k_now(self, backend) -> float:
        return float(self.jint.k_I(backend.nodal_field("displacement"), backend.nodal_field("velocity"),
                                   backend.nodal_field("acceleration"),
                                   face_pressure=float(self.face_pressure(backend.time))))

    def after_substep(self, backend, step):
        self.k_current = self._k_now(backend)
        self.k_window.push(np.array([self.k_current]))
        self.s_window.push(self._line_stress(backend))
        k_value, k_prev = float(self.k_window.value[0]), float(self.k_window.previous_value[0])
        s_value = float(self.s_window.value[self.tip_point])
        self.peak_k = max(self.peak_k, k_value)
        self.peak_s = max(self.peak_s, s_value)
        s_prev = float(self.s_window.previous_value[self.tip_point])
        met = {"3": (k_value, k_prev, self.material.K_IC), "1": (s_value, s_prev, self.material.sigma_c)}
        events = []
        for form, (value, prev, threshold) in met.items():
            if value < threshold:
                continue
            theta = (threshold - prev) / (value - prev) if value > prev else 1.0
            t = backend.time - (1.0 - min(max(theta, 0.0), 1.0)) * self.dt
            releasing = self.advance and form == self.release_form
            if self.first[form] is None:
                self.first[form] = t
                if not releasing:
                    events.append(Event(time=t, step=step, x=self.x_tip, y=self.y_line, direction="tip",
                                        kind="detected", value=value, threshold=threshold,
                                        index=int(self.tip_point), form=form))
            if releasing:
                events.append(self._advance_tip(backend, t, step, value, threshold, form))
        return events

    def _advance_tip(self, backend, t, step, value, threshold, form):
        new_tip = self.x_tip + self.d
        free = self.line_nodes[(self.line_x > self.x_tip + 1e-9 * self.d) & (self.line_x <= new_tip + 1e-9 * self.d)]
        backend.release_constraint(free, 1)
        self.x_tip = new_tip
        self.advances += 1
        self.jint.move_tip(new_tip)
        # The K window follows the moving tip (form (3) on the tip's K history); form (1) moves
        # to the candidate point at the new tip, whose window holds its own history.
        self.tip_point = int(np.argmin(np.abs(self.points_x - new_tip)))
        return Event(time=t, step=step, x=new_tip, y=self.y_line, direction="tip", kind="tip-advance",
                     value=value, threshold=threshold, index=int(self.tip_point), form=form)

    def series(self):
        return {"crack/length": self.initial_length + (self.x_tip - self.x_tip0), "crack/tip_x": self.x_tip,
                "crack/sif": self.k_current}

    def summary(self):
        return {"fracture_time_K": self.first["3"], "fracture_time_stress": self.first["1"],
                "peak_window_K": self.peak_k, "peak_window_stress": self.peak_s,
                "tip_advances": self.advances}

    def state(self):
        return {"k": self.k_window.state(), "s": self.s_window.state(), "x_tip": self.x_tip,
                "tip_point": self.tip_point, "first": dict(self.first), "advances": self.advances}

    def set_state(self, state):
        self.k_window.set_state(state["k"])
        self.s_window.set_state(state["s"])
        self.x_tip = state["x_tip"]
        self.tip_point = state["tip_point"]
        self.first = dict(state["first"])
        self.advances = state["advances"]
