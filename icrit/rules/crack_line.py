"""A crack growing along a symmetry line: criteria (3) and (1) at the tip, growth by d.

:class:`CrackLineRule` is the fracture rule, :func:`ahead_operator` the space average
of form (1) at many points, :func:`advance_speeds` the speed estimate from the advance
times. The histories of finished runs (initiation, runs of propagation, arrests) are
taken apart by :mod:`icrit.results.crack_history`; the LEFM closed forms of a running
crack are in :mod:`icrit.criterion.lefm`.

Crack-tip speed
---------------
The tip advances in steps (d under a criterion, one node spacing on a prescribed
path). The speed at advance k is the slope of the last ``n`` steps,
``v_k = (x_k − x_{k−n}) / (t_k − t_{k−n})`` (``n`` = ``speed_window``, fewer at the
start of a run). Between advances the running estimate is
``min(v_k, Δx_k / (t − t_k))``: when the next advance is overdue the speed can be
no larger than one step over the time elapsed, so the estimate falls to zero
after an arrest instead of keeping its last value.

K_I of a moving crack
---------------------
``K_I = sign · sqrt(E' J / A_I(v))`` with J the dynamic J domain integral
(:class:`icrit.criterion.jintegral.JIntegral`, Freund's energy flux with the ``(W + T) n_1``
term, a disc of fixed physical radius that moves with the tip), ``A_I`` the
universal function of the running crack (:func:`icrit.criterion.lefm.universal_function_a_i`)
at the running speed estimate, and the sign of the crack opening. The face term
of J is taken over the loaded faces behind the current tip (the original faces,
or, with ``faces_follow_tip``, every face the crack has opened).
"""

from __future__ import annotations

import math

import numpy as np

from icrit.criterion.blocks import DEFAULT_MAX_BLOCKS
from icrit.criterion.crossing import crossing_time
from icrit.criterion.forms import form_number
from icrit.criterion.window import IncubationWindow
from icrit.errors import InputError
from icrit.rules.base import FractureRule
from icrit.rules.events import Event

#: The forms of the criterion a crack tip can be checked with: (1) "space-time", (3) "stress-intensity".
TIP_FORMS = ("1", "3")


def ahead_operator(x0: np.ndarray, x1: np.ndarray, points: np.ndarray, d: float):
    """Sparse operator of form (1): row k averages a piecewise-constant field over [points_k, points_k + d].

    Cell i covers [x0_i, x1_i] along the line; its weight in row k is its overlap with the
    interval divided by d, so each row integrates the field exactly (as
    :func:`icrit.criterion.window.ahead_average` does for one point).
    """
    import scipy.sparse as sp

    lo = np.maximum(x0[None, :], points[:, None])
    hi = np.minimum(x1[None, :], points[:, None] + d)
    overlap = np.clip(hi - lo, 0.0, None)
    return sp.csr_matrix(overlap / d)


def advance_speeds(times, positions, window: int = 3) -> np.ndarray:
    """Speed at each tip advance: slope of the last ``window`` steps (fewer at the start).

    Parameters
    ----------
    times, positions : array_like
        Times (s) and tip positions (m) of the advances, in order. A run of propagation is
        passed on its own: the first advance has no step behind it and gets NaN.
    window : int
        Steps per slope (>= 1).

    Examples
    --------
    >>> advance_speeds([1.0, 2.0, 3.0, 5.0], [0.0, 1.0, 2.0, 3.0], window=1).tolist()
    [nan, 1.0, 1.0, 0.5]
    """
    t = np.asarray(times, dtype=float)
    x = np.asarray(positions, dtype=float)
    if window < 1:
        raise InputError("speed_window", window, "an integer >= 1")
    out = np.full(len(t), np.nan)
    for k in range(1, len(t)):
        m = min(window, k)
        dt = t[k] - t[k - m]
        out[k] = (x[k] - x[k - m]) / dt if dt > 0 else np.inf
    return out


# ------------------------------------------------------------------ the rule
class CrackLineRule(FractureRule):
    """A crack growing along the symmetry line y = y_line of a half model.

    The crack faces lie on y = y_line for x < x_tip; ahead of the tip the line
    carries a symmetry constraint (u_y = 0), the node at the tip included. Two forms
    of the criterion can be evaluated at the tip every substep:

    * form (3): the window of K_I(t), K_I from the dynamic J domain integral
      (:class:`icrit.criterion.jintegral.JIntegral`, a domain of fixed physical size around the tip;
      see the module notes for a moving tip);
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

    Every candidate point of the line (the line nodes from the initial tip on) keeps its
    own form-(1) window from t = 0, so the history a point has when it becomes the tip
    is its own. Only the forms listed in ``forms`` are evaluated every substep; K_I is
    otherwise computed only when the time series are recorded.

    The first time each form is met at the initial tip it is recorded ("detected").
    With ``advance=True`` the form named by ``release_form`` advances the crack by
    exactly d each time it is met at the current tip: the symmetry constraint of the
    line nodes in [x_tip, x_tip + d) is released and the node at x_tip + d becomes the
    tip. Form (1) then reads the window of the candidate point at the new tip (its own
    history since t = 0); form (3) restarts its window at each advance, since K_I
    exists only at a tip: under a steady K ≥ K_IC it advances every τ K_IC/K, i.e. at
    v = (d/τ)(K/K_IC), where form (1) gives (d/τ)(K̄/K_IC)², K̄ the causal window mean of K_I
    (:mod:`icrit.criterion.crack_speed`, the laws derived and checked on a line model). With
    ``tip_path`` the tip instead follows a prescribed path x(t), one line node at a time,
    whatever the criterion says.

    Two documented variants of form (1), not criterion (1) as written, test what the speed
    depends on: ``history = "reset"`` starts the window of a point when it becomes the tip,
    ``history = "tip"`` keeps one window that travels with the tip and is never reset; and
    ``release_length`` advances the tip by L ≠ d while the stress is still averaged over d.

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
    y_line : float
        The line.
    release_form : {"stress-intensity", "space-time"}
        The form that advances the tip when ``advance`` is true: (3) or (1), by name or
        number (:func:`icrit.criterion.forms.form_number`).
    advance : bool
        Grow the crack (else only detect the first time each form is met).
    initial_length : float
        Crack length at x_tip (reported as ``crack/length``).
    max_blocks : int
        History memory cap of the windows (:class:`~icrit.criterion.window.IncubationWindow`).
    stress_source : {"constraint", "cells"}
        Where the σyy of form (1) comes from (see above).
    forms : sequence of {"stress-intensity", "space-time"}
        Forms evaluated every substep (``release_form`` must be among them when
        ``advance`` is true), by name or number.
    tip_path : callable, optional
        Prescribed tip position x(t) in m (non-decreasing): the tip is moved to every line
        node the path has passed (a crack made to run at a prescribed speed).
    faces_follow_tip : bool
        The face pressure also acts on every face the crack opens: the pressure group of
        the problem then covers the ligament too (a load on a held degree of freedom does
        nothing), the face term of J covers the opened faces, and form (1) removes the
        load that the backend's constraint force includes on the held ligament nodes.
    speed_window : int
        Advances per speed estimate (module notes).
    x_stop : float, optional
        The tip does not advance past this position (the end of the fine region of the
        mesh); the summary then reports ``reached_x_stop``.
    prefill : bool
        The run starts from a static preload: the windows start full of the t = 0 values
        (the history of a slowly applied load is its current value), not empty.
    history : {"point", "reset", "tip"}
        Whose window form (1) reads at the tip (:data:`icrit.criterion.crack_speed.HISTORIES`):
        each point's own from t = 0 (criterion (1) as written), restarted when the point becomes
        the tip, or one window travelling with the tip.
    release_length : float, optional
        The advance per release (m, a whole number of line cells; default d).
    """

    def __init__(self, line_nodes, face_edges, face_pressure, x_tip, j_radius, *, y_line=0.0,
                 release_form="3", advance=False, initial_length=0.0, max_blocks=DEFAULT_MAX_BLOCKS,
                 stress_source="constraint", forms=("3", "1"), tip_path=None, faces_follow_tip=False,
                 speed_window=3, x_stop=None, prefill=False, history="point", release_length=None) -> None:
        from icrit.criterion.crack_speed import checked_history

        # Forms by name or number; the rule keeps (and its events record) the numbers.
        release_form = form_number(release_form, "criterion.form", allowed=TIP_FORMS)
        forms = tuple(form_number(form, "criterion.forms", allowed=TIP_FORMS) for form in forms)
        if advance and tip_path is None and release_form not in forms:
            raise InputError("criterion.forms", forms, f"a list that holds the release form {release_form!r}")
        if stress_source not in ("constraint", "cells"):
            raise InputError("criterion.stress_source", stress_source, "'constraint' or 'cells'")
        checked_history(history)
        if release_length is not None and not (math.isfinite(release_length) and release_length > 0):
            raise InputError("criterion.release_length", release_length, "a length > 0 m (default d)")
        if int(speed_window) < 1:
            raise InputError("criterion.speed_window", speed_window, "an integer >= 1")
        self.line_nodes = np.asarray(line_nodes, dtype=np.int64)
        self.face_edges = np.asarray(face_edges, dtype=np.int64).reshape(-1, 2)
        self.face_pressure = face_pressure
        self.x_tip0 = float(x_tip)
        self.x_tip = float(x_tip)
        self.y_line = float(y_line)
        self.j_radius = float(j_radius)
        self.stress_source = stress_source
        self.release_form = release_form
        self.advance = bool(advance)
        self.forms = forms
        self.tip_path = tip_path
        self.faces_follow_tip = bool(faces_follow_tip)
        self.speed_window = int(speed_window)
        self.x_stop = None if x_stop is None else float(x_stop)
        self.prefill = bool(prefill)
        self.history = history
        #: The advance per release (m): the given length, or d once attached.
        self.release_length = None if release_length is None else float(release_length)
        self.changes_topology = self.advance or tip_path is not None
        self.initial_length = float(initial_length)
        self.max_blocks = max_blocks
        self.k_current = 0.0
        self.j_current = 0.0
        self._k_time = -math.inf
        self.first: dict[str, float | None] = {"3": None, "1": None}
        self.peak_k = -math.inf
        self.peak_s = -math.inf
        self.peak_k_value = -math.inf
        self.advance_times: list = []
        self.advance_x: list = []
        #: K_I at every recorded instant (times and values), for the run's figures.
        self.k_times: list = []
        self.k_values: list = []
        self.reached_x_stop = False

    # ------------------------------------------------------------------ set-up
    def attach(self, backend, problem, dt):
        from icrit.criterion.jintegral import JIntegral
        from icrit.criterion.lefm import plane_modulus

        mesh = problem.mesh
        self.problem = problem
        self.dt = dt
        # Kept so that the recorded series can evaluate K_I when no form needs it every substep.
        self._backend = backend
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
        self.analysis = problem.analysis
        self.d = cell_material.d
        if self.release_length is None:
            self.release_length = self.d
        self.c_R = cell_material.c_R(problem.analysis)
        self.e_prime = plane_modulus(cell_material, problem.analysis)
        # A_I(v) tabulated once (it is smooth below the cap 0.99 c_R; evaluating it costs a c_R solve).
        from icrit.criterion.lefm import universal_function_a_i

        self._a_speeds = np.linspace(0.0, 0.99 * self.c_R, 2001)
        self._a_values = np.asarray(universal_function_a_i(self._a_speeds, cell_material, problem.analysis))
        x0 = cells_xy[self.row_cells, :, 0].min(axis=1)
        x1 = cells_xy[self.row_cells, :, 0].max(axis=1)
        # Candidate points: line nodes from the tip on, at which a window of d still lies on the row.
        reach = min(x1.max(), self.line_x.max()) + 1e-9 * self.d
        usable = (self.line_x >= self.x_tip0 - 1e-9 * self.d) & (self.line_x + self.d <= reach)
        self.points_x = self.line_x[usable]
        if self.points_x.size == 0 or abs(self.points_x[0] - self.x_tip0) > 1e-6 * self.d:
            raise InputError("crack tip", self.x_tip0, "a line node at the initial tip")
        if self.stress_source == "constraint":
            try:
                backend.constraint_force(self.line_nodes[:1], 1)
            except NotImplementedError:
                self.stress_source = "cells"
        if "1" in self.forms:
            if self.stress_source == "constraint":
                self.ahead = self._force_operator()
            else:
                self.ahead = ahead_operator(x0, x1, self.points_x, self.d)
        # Only the row of cells is read back, and only when form (1) needs it from the cells.
        if "1" in self.forms and self.stress_source == "cells":
            backend.watch(self.row_cells, ("yy",))
        else:
            backend.watch(np.zeros(0, dtype=np.int64), ("yy",))
        self.jint = JIntegral(mesh, cell_material, problem.analysis, tip=(self.x_tip0, self.y_line),
                              radius=self.j_radius)
        self._build_face_term()
        self.k_window = IncubationWindow(1, cell_material.tau, dt, max_blocks=self.max_blocks)
        self.s_window = IncubationWindow(max(len(self.points_x), 1), cell_material.tau, dt,
                                         max_blocks=self.max_blocks)
        # The travelling window of history = "tip": the stress at whichever point is the tip.
        self.t_window = IncubationWindow(1, cell_material.tau, dt, max_blocks=self.max_blocks)
        self.tip_point = 0
        self.advances = 0
        self.advance_times = []
        self.advance_x = []
        self.k_times = []
        self.k_values = []
        self.reached_x_stop = False
        if self.prefill:
            # The preload has acted for ever: fill each window with its t = 0 value.
            k0 = np.array([self._k_now(backend)]) if "3" in self.forms else np.zeros(1)
            s0 = self._line_stress(backend) if "1" in self.forms else np.zeros(self.s_window.n)
            self.k_window.reset(k0)
            self.s_window.reset(s0)
            self.t_window.reset(s0[:1])
            for _ in range(int(math.ceil(self.k_window.substeps_per_window)) + 1):
                self.k_window.push(k0)
                self.s_window.push(s0)
                self.t_window.push(s0[:1])
        else:
            self.k_window.reset()
            self.s_window.reset()
            self.t_window.reset()

    def _force_operator(self):
        """Rows: candidate points; columns: line nodes; ∫σyy over [x_k, x_k + d] = -(row · R)."""
        import scipy.sparse as sp

        tol = 1e-9 * self.d
        # Per point, the line nodes in [x_k, x_k + d] (the line is sorted): built sparse.
        lo = np.searchsorted(self.line_x, self.points_x - tol, side="left")
        hi = np.searchsorted(self.line_x, self.points_x + self.d + tol, side="right")
        counts = hi - lo
        rows = np.repeat(np.arange(len(self.points_x)), counts)
        cols = (np.concatenate([np.arange(a, b) for a, b in zip(lo, hi, strict=True)]) if len(lo)
                else np.zeros(0, np.int64))
        rel = self.line_x[cols] - self.points_x[rows]
        # 1 inside, ½ at a node at either end of the interval (its hat reaches past it).
        weights = np.where((np.abs(rel) <= tol) | (np.abs(rel - self.d) <= tol), 0.5, 1.0)
        return sp.csr_matrix((-weights / self.d, (rows, cols)), shape=(len(self.points_x), len(self.line_x)))

    def _build_face_term(self) -> None:
        """Nodal weights of ``-∫_F u_{y,1} q dx`` over the loaded faces behind the tip (upper half)."""
        pts = self.problem.mesh.points
        edges = self.face_edges
        if self.faces_follow_tip:
            # The faces the crack opens are loaded too: the ligament edges once behind the tip.
            edges = np.concatenate([edges, self._line_edges()])
        self._face_nodes = np.zeros(0, dtype=np.int64)
        self._face_weights = np.zeros(0)
        if len(edges) == 0:
            return
        q = self.jint.q
        xa, xb = pts[edges[:, 0], 0], pts[edges[:, 1], 0]
        tol = 1e-9 * self.d
        keep = (np.maximum(xa, xb) <= self.x_tip + tol) & ((q[edges[:, 0]] > 0) | (q[edges[:, 1]] > 0))
        edges, xa, xb = edges[keep], xa[keep], xb[keep]
        if len(edges) == 0:
            return
        dx = xb - xa
        q_int = 0.5 * np.abs(dx) * (q[edges[:, 0]] + q[edges[:, 1]])
        # -∫ u_{y,1} q dx with u_y linear on the edge: -(u_y(b) - u_y(a)) / Δx · ∫q ds.
        coef = q_int / dx
        nodes, index = np.unique(edges.ravel(), return_inverse=True)
        weights = np.zeros(len(nodes))
        np.add.at(weights, index.reshape(-1, 2)[:, 0], coef)
        np.add.at(weights, index.reshape(-1, 2)[:, 1], -coef)
        self._face_nodes, self._face_weights = nodes, weights

    def _line_edges(self) -> np.ndarray:
        """Edges between consecutive line nodes (the line is meshed along cell edges)."""
        if not hasattr(self, "_all_line_edges"):
            self._all_line_edges = np.column_stack([self.line_nodes[:-1], self.line_nodes[1:]])
        return self._all_line_edges

    # ------------------------------------------------------------------ evaluation
    def _line_stress(self, backend) -> np.ndarray:
        """σyy averaged over d ahead of every candidate point."""
        if self.stress_source == "cells":
            return self.ahead @ backend.element_stress()[:, 0]
        forces = backend.constraint_force(self.line_nodes, 1)
        values = self.ahead @ forces
        # At the tip the hat function has no ligament behind it: its whole force belongs ahead.
        tip_node = int(np.argmin(np.abs(self.line_x - self.points_x[self.tip_point])))
        values[self.tip_point] -= 0.5 * forces[tip_node] / self.d
        if self.faces_follow_tip:
            # The backend's constraint force includes the face load parked on the held nodes;
            # its weighted sum over the interval is exactly p d (partition of unity).
            values -= float(self.face_pressure(backend.time))
        return values

    def tip_speed(self, t: float) -> float:
        """The running speed estimate at time t, in m/s (module notes); 0 before two advances."""
        n = len(self.advance_times)
        if n < 2:
            return 0.0
        m = min(self.speed_window, n - 1)
        span = self.advance_times[-1] - self.advance_times[-1 - m]
        v = (self.advance_x[-1] - self.advance_x[-1 - m]) / span if span > 0 else math.inf
        since = t - self.advance_times[-1]
        if since > 0:
            v = min(v, (self.advance_x[-1] - self.advance_x[-2]) / since)
        return float(v)

    def _k_now(self, backend) -> float:
        t = backend.time
        if t == self._k_time:
            return self.k_current
        u = backend.nodal_field("displacement")
        j = self.jint.j(u, backend.nodal_field("velocity"), backend.nodal_field("acceleration"))
        if self._face_nodes.size:
            j += 2.0 * float(self.face_pressure(t)) * float(self._face_weights @ u[self._face_nodes, 1])
        v = self.tip_speed(t)
        # A_I grows without bound at c_R: an estimate at or above it (a burst of advances) is capped.
        a_i = float(np.interp(v, self._a_speeds, self._a_values)) if v > 0 else 1.0
        k = math.sqrt(max(j, 0.0) * self.e_prime / a_i)
        self.j_current = j
        self.k_current = -k if self.jint.opening(u) < 0 else k
        self._k_time = t
        self.peak_k_value = max(self.peak_k_value, self.k_current)
        return self.k_current

    def after_substep(self, backend, step):
        # The series of this substep are read from the same backend (or block-replay view).
        self._backend = backend
        events = []
        met = {}
        if "3" in self.forms:
            self.k_window.push(np.array([self._k_now(backend)]))
            met["3"] = (float(self.k_window.value[0]), float(self.k_window.previous_value[0]), self.material.K_IC)
            self.peak_k = max(self.peak_k, met["3"][0])
        if "1" in self.forms:
            stress = self._line_stress(backend)
            self.s_window.push(stress)
            if self.history == "tip":
                self.t_window.push(stress[self.tip_point:self.tip_point + 1])
                value, previous = float(self.t_window.value[0]), float(self.t_window.previous_value[0])
            else:
                value = float(self.s_window.value[self.tip_point])
                previous = float(self.s_window.previous_value[self.tip_point])
            met["1"] = (value, previous, self.material.sigma_c)
            self.peak_s = max(self.peak_s, value)
        if self.tip_path is not None:
            events.extend(self._follow_path(backend, step))
        for form, (value, prev, threshold) in met.items():
            if value < threshold:
                continue
            t = crossing_time(backend.time, self.dt, prev, value, threshold)
            releasing = self.advance and self.tip_path is None and form == self.release_form
            if self.first[form] is None:
                self.first[form] = t
                if not releasing:
                    events.append(Event(time=t, step=step, x=self.x_tip, y=self.y_line, direction="tip",
                                        kind="detected", value=value, threshold=threshold,
                                        index=int(self.tip_point), form=form))
            if releasing and not self.reached_x_stop:
                event = self._advance_tip(backend, t, step, value, threshold, form,
                                          self.x_tip + self.release_length)
                if event is not None:
                    events.append(event)
        return events

    def _follow_path(self, backend, step):
        events = []
        target = float(self.tip_path(backend.time))
        previous = float(self.tip_path(backend.time - self.dt))
        tol = 1e-9 * self.d
        while True:
            ahead = self.line_x[self.line_x > self.x_tip + tol]
            if ahead.size == 0 or ahead[0] > target + tol:
                break
            x_next = float(ahead[0])
            # The instant inside the substep at which the (linearly interpolated) path passed x_next.
            t = crossing_time(backend.time, self.dt, previous, target, x_next)
            event = self._advance_tip(backend, t, step, target, x_next, "path", x_next)
            if event is None:
                break
            events.append(event)
        return events

    def _advance_tip(self, backend, t, step, value, threshold, form, new_tip):
        tol = 1e-9 * self.d
        if self.x_stop is not None and new_tip > self.x_stop + tol:
            self.reached_x_stop = True
            return None
        try:
            self.jint.move_tip(new_tip)
        except InputError:
            # The J domain would leave the mesh: the crack has reached the end of the model.
            self.reached_x_stop = True
            return None
        free = self.line_nodes[(self.line_x > self.x_tip - tol) & (self.line_x < new_tip - tol)]
        backend.release_constraint(free, 1)
        self.x_tip = new_tip
        self.advances += 1
        self.advance_times.append(float(t))
        self.advance_x.append(float(new_tip))
        self._build_face_term()
        self._k_time = -math.inf
        # Form (1) moves to the candidate point at the new tip, whose window holds its own history.
        # K_I is a property of a tip: the new tip has none before it exists, so form (3) starts
        # a new incubation there (a window that kept the old tip's history would be met again at
        # once and the crack would run away, one d per substep).
        self.tip_point = int(np.argmin(np.abs(self.points_x - new_tip)))
        if self.history == "reset":
            # The variant: the new tip point's window starts now.
            self.s_window.reset_quantities([self.tip_point])
        self.k_window.reset()
        return Event(time=float(t), step=step, x=new_tip, y=self.y_line, direction="tip", kind="tip-advance",
                     value=float(value), threshold=float(threshold), index=int(self.tip_point), form=form)

    # ------------------------------------------------------------------ output
    def series(self):
        backend = self._backend
        k = self._k_now(backend)
        self.k_times.append(backend.time)
        self.k_values.append(k)
        return {"crack/length": self.initial_length + (self.x_tip - self.x_tip0), "crack/tip_x": self.x_tip,
                "crack/sif": k, "crack/speed": self.tip_speed(backend.time),
                "crack/j": self.j_current}

    def summary(self):
        speeds = advance_speeds(self.advance_times, self.advance_x, self.speed_window)
        finite = speeds[np.isfinite(speeds)]
        return {"fracture_time_K": self.first["3"], "fracture_time_stress": self.first["1"],
                "peak_window_K": self.peak_k, "peak_window_stress": self.peak_s,
                "peak_sif": self.peak_k_value,
                "tip_advances": self.advances,
                "initiation_time": self.advance_times[0] if self.advance_times else None,
                "crack_extension": self.x_tip - self.x_tip0,
                "max_speed": float(finite.max()) if finite.size else None,
                "c_R": self.c_R if hasattr(self, "c_R") else None,
                "reached_x_stop": self.reached_x_stop, "history": self.history,
                "release_length": self.release_length,
                **self.window_summary()}

    def window_summary(self) -> dict:
        """What the windows cost in accuracy (:meth:`icrit.criterion.blocks.BlockLayout.summary`),
        with the bound for a load that jumps by the threshold: ``window_error_bound_K`` in Pa√m
        (form 3, K_IC) and ``window_error_bound_stress`` in Pa (form 1, σc).

        Both windows have one layout (one τ and Δt); empty before :meth:`attach`.
        """
        if not hasattr(self, "k_window"):
            return {}
        layout = self.k_window.layout
        return {**layout.summary(), "window_error_bound_K": layout.jump_error * self.material.K_IC,
                "window_error_bound_stress": layout.jump_error * self.material.sigma_c}

    def state(self):
        """A copy of the rule's state, for roll-back and checkpoints (plain data only).

        The K_I samples are copied whole (a checkpoint restores a new rule, whose lists start
        empty); the backend the series read is not part of it: every substep sets it first.
        """
        return {"k": self.k_window.state(), "s": self.s_window.state(), "t": self.t_window.state(),
                "x_tip": self.x_tip,
                "tip_point": self.tip_point, "first": dict(self.first), "advances": self.advances,
                "advance_times": list(self.advance_times), "advance_x": list(self.advance_x),
                "k_times": list(self.k_times), "k_values": list(self.k_values),
                "peaks": (self.peak_k, self.peak_s, self.peak_k_value), "reached_x_stop": self.reached_x_stop}

    def set_state(self, state):
        self.k_window.set_state(state["k"])
        self.s_window.set_state(state["s"])
        self.t_window.set_state(state["t"])
        self.x_tip = state["x_tip"]
        self.tip_point = state["tip_point"]
        self.first = dict(state["first"])
        self.advances = state["advances"]
        self.advance_times = list(state["advance_times"])
        self.advance_x = list(state["advance_x"])
        self.k_times = list(state["k_times"])
        self.k_values = list(state["k_values"])
        self.peak_k, self.peak_s, self.peak_k_value = state["peaks"]
        self.reached_x_stop = state["reached_x_stop"]
        self.jint.move_tip(self.x_tip)
        self._build_face_term()
        self._k_time = -math.inf
