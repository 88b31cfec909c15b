"""The plain-numpy baseline of ``icrit bench --baseline``, and the machine's memory bandwidth.

:class:`PlainNumpyStep` is the numpy backend's explicit substep with criterion (5) written the
way a competent numpy user writes it: whole-array operations, no numba. The same mesh, the same
element matrices (from :mod:`icrit.discrete.fem`), the same lumped mass, the same central
differences and centroid stresses; one substep is

1. ``v += Δt a``, ``u += Δt v`` (central differences, lumped mass);
2. the element displacements gathered by ``np.take`` (rows of the nodal array);
3. per kind of cell (the same shape and material: one element matrix) one matrix product
   ``F_e = U_e K_eᵀ`` for the element forces and one ``Σ_e = U_e S_eᵀ`` for the centroid
   stresses σxx, σyy of all its cells (the cells are sorted by kind once, so each kind is a
   contiguous block of rows and each product one BLAS call);
4. the forces scattered to the nodes (``np.bincount`` with weights, or ``np.add.at``: the
   faster on the machine, chosen by :func:`fastest_scatter`) and ``a = −M⁻¹ f``;
5. the incubation-time window of every cell and direction as a ring of the last
   M = round(τ/Δt) stresses and their running sum (the new sample added, the one leaving the
   ring subtracted): the window mean (1/M) Σ σ, the rectangle rule of (1/τ)∫σ dt over the
   last M substeps, is compared with σc, and the cells and directions that reach it for the
   first time are recorded.

The baseline computes neither the energies nor the stability check the backend's pass yields
at each substep, nor does its window re-sum its running sum (the backend's windows do): what
it leaves out errs in its favour. Its ring holds M float64 per cell and direction (the backend's
block window ~32 per cell and direction).

:func:`stream_bandwidth` measures the memory bandwidth of one core the way STREAM does: copy
``a = b`` and triad ``a = b + s c`` on arrays well beyond the caches, best of several passes,
2 and 3 words per element counted.
"""

from __future__ import annotations

import math
import time

import numba
import numpy as np

from icrit.discrete import fem
from icrit.errors import InputError
from icrit.model.loads import InitialVelocity

__all__ = ["PlainNumpyStep", "SCATTERS", "fastest_scatter", "stream_bandwidth", "STREAM_WORDS"]

#: The two ways a numpy user scatter-adds element forces to the nodes.
SCATTERS = ("bincount", "add_at")

#: Words counted per element by STREAM: copy reads one and writes one, triad reads two and writes one.
STREAM_WORDS = {"copy": 2, "triad": 3}

# Cells whose coordinates relative to their first node agree to this fraction of the largest
# cell share one element matrix (a structured mesh: one or two kinds).
_SHAPE_QUANTUM = 1e-9

#: The normal stress components the criterion reads (rows of the centroid stress operator).
_COMPONENTS = (0, 1)        # xx, yy


def _kinds(problem) -> tuple[np.ndarray, np.ndarray]:
    """Kind of every cell (same material and shape up to :data:`_SHAPE_QUANTUM`) and the first
    cell of each kind."""
    mesh = problem.mesh
    xy = mesh.points[mesh.cells]
    rel = (xy - xy[:, :1, :]).reshape(mesh.n_cells, -1)
    quantum = _SHAPE_QUANTUM * max(float(np.abs(rel).max()), np.finfo(float).tiny)
    keys = np.column_stack([problem.material_of_cell, np.rint(rel / quantum).astype(np.int64)])
    _, first, kind = np.unique(keys, axis=0, return_index=True, return_inverse=True)
    return kind.reshape(-1), first


class PlainNumpyStep:
    """The explicit substep and criterion (5) of the benchmark, in plain vectorised numpy.

    Parameters
    ----------
    problem : icrit.model.problem.Problem
        A plane problem of a free body set in motion by :class:`~icrit.model.loads.InitialVelocity`
        loads (the benchmark's): no other loads, ties, contacts or viscosity.
    dt : float
        Substep in s (the backend's, for a like-for-like comparison).
    scatter : {"bincount", "add_at"}
        How the element forces are summed at the nodes.

    Examples
    --------
    >>> from icrit.model.mesh import rectangle
    >>> from icrit.model.materials import get_material
    >>> from icrit.model.problem import Problem
    >>> problem = Problem(rectangle(1.0, 1.0, 4, 4), (get_material("homalite-100"),), "plane_strain",
    ...                   (InitialVelocity((1.0, 0.0)),))
    >>> step = PlainNumpyStep(problem, 1e-7)
    >>> step.advance(3)
    >>> u = step.displacement()                            # rigid motion: u = 3 Δt v, to round-off
    >>> bool(np.allclose(u, [3e-7, 0.0], rtol=0.0, atol=1e-18))
    True
    >>> step.window_substeps                               # τ/Δt = 9e-6 / 1e-7
    90
    """

    def __init__(self, problem, dt: float, scatter: str = "bincount"):
        if not (isinstance(dt, (int, float, np.floating)) and math.isfinite(dt) and dt > 0):
            raise InputError("dt", dt, "a substep > 0 s")
        if scatter not in SCATTERS:
            raise InputError("scatter", scatter, "'bincount' or 'add_at'")
        others = [type(load).__name__ for load in problem.loads if not isinstance(load, InitialVelocity)]
        if (others or problem.contacts or problem.viscosity is not None or problem.analysis == "axisymmetric"
                or not np.array_equal(problem.tie, np.arange(problem.mesh.n_nodes))):
            raise InputError("problem", others or "ties, contacts, viscosity or an axisymmetric analysis",
                             "a plane free body set in motion by initial velocities (the benchmark's problem)")
        mesh = problem.mesh
        self.dt = float(dt)
        self.scatter = scatter
        self.n_cells = mesh.n_cells
        self.n_nodes = mesh.n_nodes
        kind, first = _kinds(problem)
        # Cells sorted by kind: each kind's rows are one contiguous block (one BLAS product each).
        self._order = np.argsort(kind, kind="stable")
        self._cells = np.ascontiguousarray(mesh.cells[self._order])
        bounds = np.searchsorted(kind[self._order], np.arange(len(first) + 1))
        xy = mesh.points[mesh.cells[first]]
        material = problem.material_of_cell[first]
        D = np.stack([fem.elasticity_matrix(problem.materials[m].E, problem.materials[m].nu, problem.analysis)
                      for m in material])
        stiffness = fem.element_stiffness(xy, D, mesh.cell_type, problem.analysis, problem.thickness)
        stress = fem.centroid_stress_operator(xy, D, mesh.cell_type, problem.analysis)[:, _COMPONENTS, :]
        #: (rows of the kind, K_eᵀ, S_eᵀ) per kind of cell.
        self._blocks = [(slice(int(bounds[k]), int(bounds[k + 1])), np.ascontiguousarray(stiffness[k].T),
                         np.ascontiguousarray(stress[k].T)) for k in range(len(first))]
        rho = np.array([m.rho for m in problem.materials])
        cell_mass = fem.lumped_mass(xy, rho[material], mesh.cell_type, problem.analysis, problem.thickness)
        node_mass = np.bincount(self._cells.ravel(), weights=cell_mass[kind[self._order]].ravel(),
                                minlength=self.n_nodes)
        inverse = np.divide(1.0, node_mass, out=np.zeros(self.n_nodes), where=node_mass > 0)
        self._minus_inv_mass = -np.repeat(inverse, 2)
        self._dofs = fem.cell_dofs(self._cells).ravel().astype(np.intp)
        nen = mesh.nodes_per_cell
        n_dof = 2 * self.n_nodes
        self.u = np.zeros(n_dof)
        self.v = np.zeros(n_dof)
        self.a = np.zeros(n_dof)
        self._scratch = np.zeros(n_dof)
        self._forces = np.zeros(n_dof)
        self._u_cells = np.zeros((self.n_cells, nen, 2))
        self._f_cells = np.zeros((self.n_cells, 2 * nen))
        # The window: the last M samples (zero before the start, as the backend's windows) and their sum.
        tau = np.array([m.tau for m in problem.materials])[problem.material_of_cell[self._order]]
        if np.ptp(tau) > 0:
            raise InputError("problem.materials", "several incubation times", "one τ (one window length)")
        #: Substeps M the window spans, round(τ/Δt).
        self.window_substeps = max(1, int(round(float(tau[0]) / self.dt)))
        # np.zeros of a large ring is mapped lazily: a row takes memory once it is first written.
        self._ring = np.zeros((self.window_substeps, self.n_cells, len(_COMPONENTS)))
        self._sum = np.zeros((self.n_cells, len(_COMPONENTS)))
        sigma_c = np.array([m.sigma_c for m in problem.materials])[problem.material_of_cell[self._order]]
        self._threshold = (self.window_substeps * sigma_c)[:, None]     # mean >= σc  <=>  sum >= M σc
        self._hit = np.zeros((self.n_cells, len(_COMPONENTS)), dtype=bool)
        self._fired = np.zeros((self.n_cells, len(_COMPONENTS)), dtype=bool)
        #: Substeps taken.
        self.step_count = 0
        # Initial velocity as the backend takes it (one site per node): later loads override earlier ones.
        velocity = np.zeros((self.n_nodes, 2))
        for load in problem.loads:
            nodes = np.arange(self.n_nodes) if load.group is None else mesh.nodes_of(load.group)
            velocity[nodes] = load.evaluate(mesh.points)[nodes]
        self.v[:] = velocity.ravel()
        # At u = 0 the acceleration is zero, so v_{-1/2} = v_0 (the backend's start).

    # ------------------------------------------------------------------ stepping
    def _scatter(self) -> np.ndarray:
        """Σ_e F_e at the nodal dofs."""
        weights = self._f_cells.reshape(-1)
        if self.scatter == "bincount":
            return np.bincount(self._dofs, weights=weights, minlength=len(self.u))
        self._forces.fill(0.0)
        np.add.at(self._forces, self._dofs, weights)
        return self._forces

    def advance(self, n_substeps: int = 1) -> None:
        """Take ``n_substeps`` substeps."""
        dt = self.dt
        u_cells = self._u_cells.reshape(self.n_cells, -1)
        for _ in range(int(n_substeps)):
            np.multiply(self.a, dt, out=self._scratch)
            self.v += self._scratch
            np.multiply(self.v, dt, out=self._scratch)
            self.u += self._scratch
            np.take(self.u.reshape(-1, 2), self._cells, axis=0, out=self._u_cells)
            # The new sample goes into the slot of the one leaving the window.
            self.step_count += 1
            sample = self._ring[self.step_count % self.window_substeps]
            self._sum -= sample
            for rows, stiffness_t, stress_t in self._blocks:
                np.matmul(u_cells[rows], stiffness_t, out=self._f_cells[rows])
                np.matmul(u_cells[rows], stress_t, out=sample[rows])
            self._sum += sample
            np.multiply(self._scatter(), self._minus_inv_mass, out=self.a)
            np.greater_equal(self._sum, self._threshold, out=self._hit)
            if self._hit.any():
                self._hit &= ~self._fired
                self._fired |= self._hit

    def touch_ring(self, n_substeps: int) -> None:
        """Map the memory of the ring rows that the next ``n_substeps`` substeps write for the
        first time, before a measurement (zeros written over zeros: the state is unchanged).

        A run pays for the first write of each row once, in its first M substeps; a measurement of
        a few substeps would pay it at every one (about 7 % of a substep at 10⁵ cells, measured).
        """
        for step in range(self.step_count + 1, min(self.step_count + int(n_substeps), self.window_substeps) + 1):
            self._ring[step % self.window_substeps].fill(0.0)

    # ------------------------------------------------------------------ read-outs
    def displacement(self) -> np.ndarray:
        """Nodal displacements, (n_nodes, 2) (a copy)."""
        return self.u.reshape(-1, 2).copy()

    def _in_mesh_order(self, values: np.ndarray) -> np.ndarray:
        out = np.empty_like(values)
        out[self._order] = values
        return out

    def cell_stress(self) -> np.ndarray:
        """Centroid σxx, σyy of every cell at the last substep, (n_cells, 2) in mesh order."""
        return self._in_mesh_order(self._ring[self.step_count % self.window_substeps])

    def window_mean(self) -> np.ndarray:
        """Mean of the last :attr:`window_substeps` stresses per cell and direction, (n_cells, 2)
        in mesh order (samples before the start count as 0)."""
        return self._in_mesh_order(self._sum / self.window_substeps)

    def fired(self) -> np.ndarray:
        """Cells and directions whose window mean has reached σc, (n_cells, 2) bool in mesh order."""
        return self._in_mesh_order(self._fired)

    @property
    def nbytes(self) -> int:
        """Bytes of the arrays this step holds (the ring counted in full)."""
        arrays = [value for value in vars(self).values() if isinstance(value, np.ndarray)]
        arrays += [matrix for block in self._blocks for matrix in block[1:]]
        return int(sum(a.nbytes for a in arrays))

    def scatter_seconds(self, repeats: int = 3) -> dict[str, float]:
        """Best wall time of one scatter of the current element forces by each way of :data:`SCATTERS`."""
        chosen = self.scatter
        seconds = {}
        try:
            for name in SCATTERS:
                self.scatter = name
                best = math.inf
                for _ in range(repeats):
                    t0 = time.perf_counter()
                    self._scatter()
                    best = min(best, time.perf_counter() - t0)
                seconds[name] = best
        finally:
            self.scatter = chosen
        return seconds


def fastest_scatter(step: PlainNumpyStep, repeats: int = 3) -> tuple[str, dict[str, float]]:
    """The faster way of :data:`SCATTERS` on ``step``'s mesh (it becomes its scatter), and the times."""
    seconds = step.scatter_seconds(repeats)
    step.scatter = min(seconds, key=seconds.__getitem__)
    return step.scatter, seconds


# ------------------------------------------------------------------------ bandwidth
@numba.njit(cache=True)
def _copy(a, b):
    for i in range(a.size):
        a[i] = b[i]


@numba.njit(cache=True)
def _triad(a, b, c, s):
    for i in range(a.size):
        a[i] = b[i] + s * c[i]


def stream_bandwidth(megabytes: float = 80.0, repeats: int = 5) -> dict:
    """Memory bandwidth of one core, STREAM-like: copy ``a = b`` and triad ``a = b + s c``.

    Three float64 arrays of ``megabytes`` each (well beyond the caches at the default 80 MB),
    compiled loops (one thread), the best of ``repeats`` passes of each. Bytes are counted as
    STREAM counts them: 2 words per element for copy, 3 for triad; the read of each written
    line that a cache with write-allocate makes first is not counted (with it a copy moves 3
    words and a triad 4). ``bandwidth_gb_s`` is the triad's, the figure the benchmark's
    bandwidth fraction refers to: like the substep's traffic model it reads several streams,
    writes one and does not count write-allocate.

    Examples
    --------
    >>> figures = stream_bandwidth(megabytes=1.0, repeats=2)
    >>> figures["bandwidth_gb_s"] == figures["triad_gb_s"] > 0
    True
    """
    if not (isinstance(megabytes, (int, float)) and math.isfinite(megabytes) and megabytes > 0):
        raise InputError("megabytes", megabytes, "array size in MB > 0")
    if not (isinstance(repeats, int) and repeats >= 1):
        raise InputError("repeats", repeats, "an integer >= 1")
    n = max(1, int(megabytes * 1e6) // 8)
    a = np.zeros(n)
    b = np.full(n, 1.0)
    c = np.full(n, 2.0)
    runs = {"copy": lambda: _copy(a, b), "triad": lambda: _triad(a, b, c, 3.0)}
    best = {}
    for name, run in runs.items():
        run()                                   # compile, map the pages of a
        best[name] = min(_timed(run) for _ in range(repeats))
    rates = {name: STREAM_WORDS[name] * a.itemsize * n / best[name] / 1e9 for name in runs}
    return {"copy_gb_s": rates["copy"], "triad_gb_s": rates["triad"], "bandwidth_gb_s": rates["triad"],
            "best_seconds": best, "array_bytes": int(a.nbytes), "arrays": 3, "repeats": repeats,
            "words_per_element": dict(STREAM_WORDS), "write_allocate_counted": False, "threads": 1}


def _timed(run) -> float:
    t0 = time.perf_counter()
    run()
    return time.perf_counter() - t0
