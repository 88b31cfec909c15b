"""A crack growing along a symmetry line: criteria (3) and (1) at the tip, growth by d.

See :class:`CrackLineRule`.
"""

from __future__ import annotations

import math

import numpy as np

from .criterion import IncubationWindow
from .errors import InputError
from .events import Event
from .rules import FractureRule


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
