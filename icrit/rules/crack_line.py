"""A crack growing along a symmetry line: criteria (3) and (1) at the tip, growth by d.

:class:`CrackLineRule` is the fracture rule; :func:`crack_history` splits the
tip-advance ledger of a run into runs of propagation (initiation, speed, arrest,
reinitiation); :func:`universal_function_k` is the LEFM factor k(v) of a crack
running at speed v, :func:`advance_speeds` the speed estimate from the advance
times.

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
(:class:`icrit.criterion.lefm.JIntegral`, Freund's energy flux with the ``(W + T) n_1``
term, a disc of fixed physical radius that moves with the tip), ``A_I`` the
universal function of the running crack (:func:`icrit.criterion.lefm.universal_function_a_i`)
at the running speed estimate, and the sign of the crack opening. The face term
of J is taken over the loaded faces behind the current tip (the original faces,
or, with ``faces_follow_tip``, every face the crack has opened).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from icrit.criterion.window import IncubationWindow
from icrit.errors import InputError
from icrit.rules.events import Event
from icrit.rules.base import FractureRule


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


# ------------------------------------------------------------------ LEFM of a running crack
def _rayleigh_phase(eta, a, b):
    """Phase of the Rayleigh function on its branch cut a < η < b (slownesses)."""
    root = np.sqrt(np.maximum(eta * eta - a * a, 0.0)) * np.sqrt(np.maximum(b * b - eta * eta, 0.0))
    return np.arctan2(4.0 * eta * eta * root, (b * b - 2.0 * eta * eta) ** 2)


def universal_function_k(crack_speed, material, analysis: str = "plane_strain"):
    """The universal function k(v) of LEFM: K_I(t, v) = k(v) K_I(t, 0) for a crack running at speed v.

    With slownesses a = 1/c_d, b = 1/c_s, c = 1/c_R, the Rayleigh function
    ``R(ζ) = (b² − 2ζ²)² + 4ζ² sqrt(a² − ζ²) sqrt(b² − ζ²)`` is written
    ``R = 2(b² − a²)(c² − ζ²) S(ζ)`` with ``S → 1`` at infinity, and ``S = S₊S₋`` is split
    by a Cauchy integral over the branch cut a < η < b, on which R has the phase
    ``Θ(η) = atan[4η² sqrt(η² − a²) sqrt(b² − η²) / (b² − 2η²)²]``. The factor of the
    kernel that is regular for Re ζ < a carries the zero ζ = c and gives::

        k(v) = (1 − v/c_R) / sqrt(1 − v/c_d) · S₋(1/v),
        S₋(1/v) = exp{ (1/π) ∫_a^b Θ(η) dη / (1/v − η) } ,

    k(0) = 1 and k(c_R) = 0. ``(1 − v/c_R)/sqrt(1 − v/c_d)`` alone is the common
    approximation. Plane stress uses the plane-stress c_d and c_R.

    Parameters
    ----------
    crack_speed : float or array_like
        v in m/s, 0 <= v <= c_R.

    Examples
    --------
    >>> from icrit.model.materials import get_material
    >>> m = get_material("homalite-100")
    >>> universal_function_k(0.0, m)
    1.0
    >>> round(universal_function_k(m.c_R(), m), 12)
    0.0
    """
    from scipy.integrate import quad

    from icrit.model.materials import check_analysis

    check_analysis(analysis)
    v_arr = np.asarray(crack_speed, dtype=float)
    c_d, c_s, c_R = material.c_d(analysis), material.c_s(analysis), material.c_R(analysis)
    if np.any(~np.isfinite(v_arr)) or np.any(v_arr < 0) or np.any(v_arr > c_R * (1 + 1e-12)):
        raise InputError("crack_speed", crack_speed, f"0 <= v <= c_R = {c_R:.6g} m/s")
    a, b = 1.0 / c_d, 1.0 / c_s
    # The phase reaches pi/2 at eta = b/sqrt(2), where (b² - 2η²)² vanishes: a breakpoint for quad.
    kink = b / math.sqrt(2.0)
    out = np.empty(v_arr.shape)
    for i, v in np.ndenumerate(v_arr):
        if v == 0.0:
            out[i] = 1.0
            continue
        v = min(float(v), c_R)
        integral, _ = quad(lambda eta: float(_rayleigh_phase(eta, a, b)) / (1.0 / v - eta), a, b,
                           points=[kink], limit=200)
        out[i] = (1.0 - v / c_R) / math.sqrt(1.0 - v / c_d) * math.exp(integral / math.pi)
    return float(out) if out.ndim == 0 else out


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


@dataclass(frozen=True)
class PropagationRun:
    """One run of crack propagation: from an initiation to the next arrest."""

    #: Time of the first advance of the run (initiation or reinitiation), in s.
    start: float
    #: Time of the last advance of the run, in s.
    end: float
    #: Tip position at the start and at the end (m).
    x_start: float
    x_end: float
    #: Number of advances in the run.
    n_advances: int
    #: Mean speed (x_end − x_start)/(end − start) in m/s (NaN for a single advance).
    mean_speed: float
    #: Speed at each advance of the run (:func:`advance_speeds`; NaN for the first).
    speeds: np.ndarray = field(repr=False)
    #: Times of those advances.
    times: np.ndarray = field(repr=False)


@dataclass(frozen=True)
class CrackHistory:
    """The tip-advance ledger of a run split into runs of propagation.

    A gap longer than ``arrest_gap`` between two advances is an arrest: the run before it
    ends at its last advance (the arrest time) and the next advance is a reinitiation.
    """

    #: The runs of propagation, in time order.
    runs: tuple
    #: The gap (s) that separates two runs.
    arrest_gap: float

    @property
    def initiation_time(self) -> float:
        """First advance, in s (NaN without one)."""
        return self.runs[0].start if self.runs else math.nan

    @property
    def arrest_times(self) -> list:
        """End of every run followed by another one (s)."""
        return [r.end for r in self.runs[:-1]]

    @property
    def reinitiation_times(self) -> list:
        """Start of every run after the first (s)."""
        return [r.start for r in self.runs[1:]]

    def as_dict(self) -> dict:
        """Plain figures for a summary (times in s, speeds in m/s)."""
        return {"initiation_time": self.initiation_time,
                "arrest_times": self.arrest_times, "reinitiation_times": self.reinitiation_times,
                "run_mean_speeds": [r.mean_speed for r in self.runs],
                "run_advances": [r.n_advances for r in self.runs],
                "run_starts": [r.start for r in self.runs], "run_ends": [r.end for r in self.runs]}


def crack_history(times, positions, arrest_gap: float, window: int = 3) -> CrackHistory:
    """Split tip advances (times, positions) into runs of propagation separated by arrests.

    Parameters
    ----------
    times, positions : array_like
        The tip-advance events of a run, in time order.
    arrest_gap : float
        A pause longer than this (s) between two advances is an arrest (> 0).
    window : int
        Steps per speed estimate (:func:`advance_speeds`).

    Examples
    --------
    >>> h = crack_history([1, 2, 3, 10, 11], [1, 2, 3, 4, 5], arrest_gap=5.0, window=1)
    >>> h.initiation_time, h.arrest_times, h.reinitiation_times
    (1.0, [3.0], [10.0])
    >>> [r.mean_speed for r in h.runs]
    [1.0, 1.0]
    """
    t = np.asarray(times, dtype=float)
    x = np.asarray(positions, dtype=float)
    if not (math.isfinite(arrest_gap) and arrest_gap > 0):
        raise InputError("arrest_gap", arrest_gap, "a time > 0 s")
    if len(t) == 0:
        return CrackHistory((), float(arrest_gap))
    breaks = np.flatnonzero(np.diff(t) > arrest_gap) + 1
    runs = []
    for part_t, part_x in zip(np.split(t, breaks), np.split(x, breaks)):
        span = part_t[-1] - part_t[0]
        mean = (part_x[-1] - part_x[0]) / span if span > 0 else math.nan
        runs.append(PropagationRun(start=float(part_t[0]), end=float(part_t[-1]), x_start=float(part_x[0]),
                                   x_end=float(part_x[-1]), n_advances=len(part_t), mean_speed=float(mean),
                                   speeds=advance_speeds(part_t, part_x, window), times=part_t.copy()))
    return CrackHistory(tuple(runs), float(arrest_gap))


# ------------------------------------------------------------------ the rule
class CrackLineRule(FractureRule):
    """A crack growing along the symmetry line y = y_line of a half model.

    The crack faces lie on y = y_line for x < x_tip; ahead of the tip the line
    carries a symmetry constraint (u_y = 0), the node at the tip included. Two forms
    of the criterion can be evaluated at the tip every substep:

    * form (3): the window of K_I(t), K_I from the dynamic J domain integral
      (:class:`icrit.criterion.lefm.JIntegral`, a domain of fixed physical size around the tip; see
      the module notes for a moving tip);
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
    v = (d/τ)(K/K_IC), where form (1) gives about (d/τ)(K/K_IC)²
    (:func:`quasi_steady_speed`). With ``tip_path`` the tip instead follows a prescribed path x(t), one line
    node at a time, whatever the criterion says.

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
    release_form : {"3", "1"}
        The form that advances the tip when ``advance`` is true.
    advance : bool
        Grow the crack (else only detect the first time each form is met).
    initial_length : float
        Crack length at x_tip (reported as ``crack/length``).
    max_blocks : int
        History memory cap of the windows.
    stress_source : {"constraint", "cells"}
        Where the σyy of form (1) comes from (see above).
    forms : sequence of {"3", "1"}
        Forms evaluated every substep (``release_form`` must be among them when
        ``advance`` is true).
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
    """

    def __init__(self, line_nodes, face_edges, face_pressure, x_tip, j_radius, *, y_line=0.0,
                 release_form="3", advance=False, initial_length=0.0, max_blocks=32,
                 stress_source="constraint", forms=("3", "1"), tip_path=None, faces_follow_tip=False,
                 speed_window=3, x_stop=None, prefill=False):
        if release_form not in ("3", "1"):
            raise InputError("criterion.form", release_form, "'3' (K_I) or '1' (stress over d ahead of the tip)")
        forms = tuple(forms)
        for form in forms:
            if form not in ("3", "1"):
                raise InputError("criterion.forms", form, "'3' or '1'")
        if advance and tip_path is None and release_form not in forms:
            raise InputError("criterion.forms", forms, f"a list that holds the release form {release_form!r}")
        if stress_source not in ("constraint", "cells"):
            raise InputError("criterion.stress_source", stress_source, "'constraint' or 'cells'")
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
        self.changes_topology = self.advance or tip_path is not None
        self.initial_length = float(initial_length)
        self.max_blocks = max_blocks
        self.k_current = 0.0
        self.j_current = 0.0
        self._k_time = -math.inf
        self.first = {"3": None, "1": None}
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
        from icrit.criterion.lefm import JIntegral, plane_modulus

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
            for _ in range(int(math.ceil(self.k_window.substeps_per_window)) + 1):
                self.k_window.push(k0)
                self.s_window.push(s0)
        else:
            self.k_window.reset()
            self.s_window.reset()

    def _force_operator(self):
        """Rows: candidate points; columns: line nodes; ∫σyy over [x_k, x_k + d] = -(row · R)."""
        import scipy.sparse as sp

        tol = 1e-9 * self.d
        # Per point, the line nodes in [x_k, x_k + d] (the line is sorted): built sparse.
        lo = np.searchsorted(self.line_x, self.points_x - tol, side="left")
        hi = np.searchsorted(self.line_x, self.points_x + self.d + tol, side="right")
        counts = hi - lo
        rows = np.repeat(np.arange(len(self.points_x)), counts)
        cols = np.concatenate([np.arange(a, b) for a, b in zip(lo, hi)]) if len(lo) else np.zeros(0, np.int64)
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
            self.s_window.push(self._line_stress(backend))
            value = float(self.s_window.value[self.tip_point])
            met["1"] = (value, float(self.s_window.previous_value[self.tip_point]), self.material.sigma_c)
            self.peak_s = max(self.peak_s, value)
        if self.tip_path is not None:
            events.extend(self._follow_path(backend, step))
        for form, (value, prev, threshold) in met.items():
            if value < threshold:
                continue
            theta = (threshold - prev) / (value - prev) if value > prev else 1.0
            t = backend.time - (1.0 - min(max(theta, 0.0), 1.0)) * self.dt
            releasing = self.advance and self.tip_path is None and form == self.release_form
            if self.first[form] is None:
                self.first[form] = t
                if not releasing:
                    events.append(Event(time=t, step=step, x=self.x_tip, y=self.y_line, direction="tip",
                                        kind="detected", value=value, threshold=threshold,
                                        index=int(self.tip_point), form=form))
            if releasing and not self.reached_x_stop:
                event = self._advance_tip(backend, t, step, value, threshold, form, self.x_tip + self.d)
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
            theta = (x_next - previous) / (target - previous) if target > previous else 1.0
            t = backend.time - (1.0 - min(max(theta, 0.0), 1.0)) * self.dt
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
                "reached_x_stop": self.reached_x_stop}

    def state(self):
        """A copy of the rule's state, for roll-back and checkpoints (plain data only).

        The K_I samples are copied whole (a checkpoint restores a new rule, whose lists start
        empty); the backend the series read is not part of it: every substep sets it first.
        """
        return {"k": self.k_window.state(), "s": self.s_window.state(), "x_tip": self.x_tip,
                "tip_point": self.tip_point, "first": dict(self.first), "advances": self.advances,
                "advance_times": list(self.advance_times), "advance_x": list(self.advance_x),
                "k_times": list(self.k_times), "k_values": list(self.k_values),
                "peaks": (self.peak_k, self.peak_s, self.peak_k_value), "reached_x_stop": self.reached_x_stop}

    def set_state(self, state):
        self.k_window.set_state(state["k"])
        self.s_window.set_state(state["s"])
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


# ------------------------------------------------------------------ comparing histories
def extension_history(times, positions, x_start: float):
    """The crack extension as a staircase: breakpoints (times) and the extension after each.

    Returns ``(t, a)`` with ``a[i]`` the extension (m) from ``t[i]`` until ``t[i + 1]``;
    before ``t[0]`` the extension is 0.
    """
    t = np.asarray(times, dtype=float)
    x = np.asarray(positions, dtype=float)
    order = np.argsort(t, kind="stable")
    return t[order], x[order] - float(x_start)


def history_difference(run, reference, t_end: float) -> float:
    """Relative L1 difference of two crack-extension histories over [0, t_end].

    ``run`` and ``reference`` are ``(times, extensions)`` staircases
    (:func:`extension_history`). The result is ``∫|a − a_ref| dt / ∫|a_ref| dt``, both
    integrals exact for the staircases: the area between the two extension-vs-time
    curves over the area under the reference. Two runs whose advances are all shifted
    by δ in time differ by about δ·(final extension)/(mean extension · t_end).

    Examples
    --------
    >>> ref = ([1.0, 2.0], [1.0, 2.0])
    >>> history_difference(([1.5, 2.0], [1.0, 2.0]), ref, 4.0)    # half a unit late on a 5-unit area
    0.1
    """
    t_run, a_run = (np.asarray(v, dtype=float) for v in run)
    t_ref, a_ref = (np.asarray(v, dtype=float) for v in reference)
    if not (math.isfinite(t_end) and t_end > 0):
        raise InputError("t_end", t_end, "a time > 0 s")
    grid = np.unique(np.concatenate([[0.0, t_end], t_run[t_run < t_end], t_ref[t_ref < t_end]]))
    grid = grid[(grid >= 0) & (grid <= t_end)]

    def value(t_break, a, at):
        # Extension in force at each time: the last breakpoint at or before it (0 before the first).
        if len(a) == 0:
            return np.zeros(len(at))
        idx = np.searchsorted(t_break, at, side="right") - 1
        return np.where(idx >= 0, a[np.clip(idx, 0, len(a) - 1)], 0.0)

    left = grid[:-1]
    widths = np.diff(grid)
    a1 = value(t_run, a_run, left)
    a2 = value(t_ref, a_ref, left)
    area = float(np.sum(np.abs(a2) * widths))
    if area <= 0:
        return 0.0 if float(np.sum(np.abs(a1) * widths)) == 0 else math.inf
    return float(np.sum(np.abs(a1 - a2) * widths)) / area


def moving_average(t, values, width: float) -> np.ndarray:
    """Centred moving average of a sampled series over a window of ``width`` (s), by trapezoids.

    Used for K_I(t) of a growing crack, whose J-integral value swings with every node
    release: averaged over τ it is the quantity form (3) compares with K_IC.
    """
    t = np.asarray(t, dtype=float)
    v = np.asarray(values, dtype=float)
    if len(t) < 2 or width <= 0:
        return v.copy()
    good = np.isfinite(v)
    t, vv = t[good], v[good]
    cumulative = np.concatenate([[0.0], np.cumsum(0.5 * (vv[1:] + vv[:-1]) * np.diff(t))])
    lo = np.clip(t - 0.5 * width, t[0], t[-1])
    hi = np.clip(t + 0.5 * width, t[0], t[-1])
    span = hi - lo
    integral = np.interp(hi, t, cumulative) - np.interp(lo, t, cumulative)
    mean = np.where(span > 0, integral / np.where(span > 0, span, 1.0), vv)
    out = np.full(len(good), np.nan)
    out[good] = mean
    return out


def steady_phase(run: PropagationRun, fraction: float = 0.9):
    """The stretch of a run at near-constant speed: the advances from the first to the last
    whose speed is at least ``fraction`` × the run's peak speed.

    Returns ``(start, end, speeds)`` (times in s, the speeds of those advances), or ``None``
    for a run with fewer than three speeds.
    """
    speeds = run.speeds
    good = np.flatnonzero(np.isfinite(speeds))
    if good.size < 3:
        return None
    peak = float(np.max(speeds[good]))
    fast = good[speeds[good] >= fraction * peak]
    first, last = int(fast[0]), int(fast[-1])
    return float(run.times[first]), float(run.times[last]), speeds[first:last + 1]


def growth_figures(advance_times, advance_x, k_times, k_values, material, analysis: str, arrest_gap: float,
                   window: int = 3, form: str = "1") -> dict:
    """The figures of a crack-growth run, from its tip advances and its K_I(t) series.

    Keys: ``initiation_time``, ``arrest_times``, ``reinitiation_times`` (s);
    ``run_mean_speeds`` (m/s) and ``run_mean_speeds_over_c_R``; ``max_advance_speed``
    (and ``_over_c_R``, the largest speed estimate at any advance); ``peak_sif`` (largest
    K_I sample) and ``peak_sif_mean`` (largest K_I averaged over τ, :func:`moving_average`);
    and per run the steady phase (:func:`steady_phase`): ``steady_start``, ``steady_end``,
    ``steady_mean_speed``, ``steady_speed_variation`` (max − min over the mean) and the τ-averaged
    K_I over it (``steady_sif_min``, ``steady_sif_max``), plus ``steady_speed_from_sif``: the
    quasi-steady speed of the criterion ``form`` at the mean K̄ of the steady phase,
    (d/τ)(K̄/K_IC)² for (1), (d/τ)(K̄/K_IC) for (3) (:func:`quasi_steady_speed`).
    """
    history = crack_history(advance_times, advance_x, arrest_gap, window)
    c_R = material.c_R(analysis)
    out = history.as_dict()
    out["c_R"] = c_R
    out["run_mean_speeds_over_c_R"] = [s / c_R for s in out["run_mean_speeds"]]
    speeds = np.concatenate([r.speeds for r in history.runs]) if history.runs else np.zeros(0)
    speeds = speeds[np.isfinite(speeds)]
    out["max_advance_speed"] = float(speeds.max()) if speeds.size else None
    out["max_advance_speed_over_c_R"] = float(speeds.max()) / c_R if speeds.size else None
    k_t = np.asarray(k_times, dtype=float)
    k_v = np.asarray(k_values, dtype=float)
    k_mean = moving_average(k_t, k_v, material.tau) if len(k_t) else np.zeros(0)
    out["peak_sif"] = float(np.nanmax(k_v)) if len(k_v) else None
    out["peak_sif_mean"] = float(np.nanmax(k_mean)) if len(k_mean) else None
    keys = ("steady_start", "steady_end", "steady_mean_speed", "steady_speed_variation", "steady_sif_min",
            "steady_sif_max", "steady_speed_from_sif", "run_sif_mean_min", "run_sif_mean_max")
    per_run = {key: [] for key in keys}
    for run in history.runs:
        phase = steady_phase(run)
        inside_run = (k_t >= run.start) & (k_t <= run.end)
        if inside_run.any():
            per_run["run_sif_mean_min"].append(float(np.nanmin(k_mean[inside_run])))
            per_run["run_sif_mean_max"].append(float(np.nanmax(k_mean[inside_run])))
        else:
            per_run["run_sif_mean_min"].append(None)
            per_run["run_sif_mean_max"].append(None)
        if phase is None:
            for key in keys[:7]:
                per_run[key].append(None)
            continue
        start, end, steady = phase
        mean = float(np.mean(steady))
        inside = (k_t >= start) & (k_t <= end)
        k_steady = k_mean[inside] if inside.any() else np.array([np.nan])
        per_run["steady_start"].append(start)
        per_run["steady_end"].append(end)
        per_run["steady_mean_speed"].append(mean)
        per_run["steady_speed_variation"].append(float((np.max(steady) - np.min(steady)) / mean))
        per_run["steady_sif_min"].append(float(np.nanmin(k_steady)))
        per_run["steady_sif_max"].append(float(np.nanmax(k_steady)))
        per_run["steady_speed_from_sif"].append(quasi_steady_speed(float(np.nanmean(k_steady)), material, form))
    out.update(per_run)
    return out


def quasi_steady_speed(k_dynamic: float, material, form: str = "1") -> float:
    """Crack speed at which the criterion holds at each new tip under a steady dynamic K_I.

    Form (3), whose window restarts at each advance (:class:`CrackLineRule`), is met after
    τ K_IC / K: ``v = (d/τ)(K/K_IC)`` for K >= K_IC. Form (1):

    Ahead of a tip running at speed v, σyy = K/sqrt(2πr) (K the dynamic stress-intensity
    factor, whatever v). A candidate point the tip approaches from distance s sees the
    average over [s, s + d], σ̄(s) = K sqrt(2/π)(sqrt(s + d) − sqrt(s))/d. The tip reaches it
    at t_k; its window at that instant covers the approach over the last τ, s = v(t_k − t'):
    W = (1/(vτ)) ∫_0^{vτ} σ̄(s) ds, and for vτ >> d, ∫_0^S σ̄ ds → K sqrt(2S/π). Criterion
    (1), W = σc = K_IC sqrt(2/(πd)), then gives K = K_IC sqrt(vτ/d), i.e.
    ``v = (d/τ)(K/K_IC)²``, the asymptote for vτ >> d. At moderate vτ/d the pure K-field
    estimate lies below it (by 13 % at K = 10 K_IC, 56 % at 2.3 K_IC, with the exact integral),
    but the node-release runs follow the asymptote closely down to K ≈ 2 K_IC (measured within
    2 % on ``ravi-chandar-knauss`` and 10 % on ``pmma-crack-speed``, with K the τ-averaged
    K_I): the stress field after each release overshoots the steady K field.

    Examples
    --------
    >>> from icrit.model.materials import get_material
    >>> m = get_material("homalite-100")
    >>> round(quasi_steady_speed(2 * m.K_IC, m) / (m.d / m.tau), 12)
    4.0
    >>> round(quasi_steady_speed(2 * m.K_IC, m, form="3") / (m.d / m.tau), 12)
    2.0
    """
    if form not in ("1", "3"):
        raise InputError("form", form, "'1' or '3'")
    ratio = k_dynamic / material.K_IC
    return float(material.d / material.tau * (ratio**2 if form == "1" else ratio))
