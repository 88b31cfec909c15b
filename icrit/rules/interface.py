"""Contact without adhesion between bodies that touch at t = 0 (no contact algorithm needed).

Two bodies meshed as one, touching along a line, are joined by couple sets
(:class:`icrit.discrete.couples.CoupleSets`) along that line. :class:`UnilateralContactRule`
keeps each interface set tied while it carries compression and releases it
(splits it across the line) as soon as the normal stress across it turns
tensile, so that the bodies can push on each other but never pull: a flyer
plate that hits a target, delivers its momentum and flies off (or stops).

Why this is exactly unilateral contact here
-------------------------------------------
Unilateral (Signorini) contact asks, with the gap g >= 0 and the contact
pressure p = -σnn >= 0, that g·p = 0. While a set is tied g = 0, and the rule
watches p; the moment p would turn negative (adhesion, which contact cannot
carry) the set is released, after which g >= 0 and p = 0. For bodies that touch
at t = 0 this is the exact contact solution as long as the released surfaces do
not come back into contact: there is no re-contact here, so the rule reports the
gap after opening (series ``interface/gap``, smallest value ``interface_min_gap``),
which must not close for the result to hold. In 1D (plane waves) the bodies only
separate once. Near the stability limit the released face nodes ring in the
(−1)^n mode of the leapfrog, by a small fraction of the displacement: judge the
gap over two consecutive substeps.

What is "the normal stress across" a set
-----------------------------------------
The mean σnn of the live cells around the set (both sides), each cell's stress
taken at its centroid from the nodal displacements with the element formula
σ = D B u (:func:`icrit.discrete.fem.centroid_stress_operator`; in uniaxial strain this is
σxx = (λ + 2μ) ∂u/∂x). It is read from ``backend.nodal_field("displacement")``, so
the rule needs no :meth:`~icrit.run.backend.Backend.watch` of its own and runs next
to an :class:`~icrit.rules.element.ElementStressRule` that has one (one watch per
backend). In 1D with cells of one size on both sides this mean is exactly the
discrete tie force per unit area: with lumped nodal masses m/2 on each side of
the interface site and adjacent cell stresses σ₋, σ₊, the site moves with
m a = σ₊ − σ₋, and the force the positive side exerts on the negative half is
(m/2) a + σ₋ = (σ₋ + σ₊)/2, i.e. the Lagrange multiplier of the tie.

Cost: one copy of the nodal displacement per substep while a set is closed (and
while the gap is monitored), plus small sparse products over the interface
cells and nodes; fine for strips and moderate meshes.

Examples
--------
>>> import tempfile
>>> import numpy as np
>>> from icrit.model.mesh import rectangle
>>> from icrit.model.meshing import split_nodes
>>> from icrit.discrete.couples import CoupleSets
>>> from icrit.model.problem import Problem
>>> from icrit.model.materials import get_material
>>> from icrit.model.loads import InitialVelocity, Symmetry
>>> from icrit.run.backend import get_backend
>>> from icrit.model.mesh import Mesh
>>> base = rectangle(4.0e-3, 1.0e-3, nx=4, ny=1)
>>> left, right = np.arange(2), np.arange(2, 4)          # cells 0, 1 at x < 2 mm
>>> base = Mesh(base.points, base.cells, "quad", edge_groups=base.edge_groups,
...             cell_groups={"left": left, "right": right})
>>> mesh, tie = split_nodes(base, cells=right)
>>> couples = CoupleSets(mesh, tie)
>>> problem = Problem(mesh, (get_material("pmma-ballistic"),), "plane_strain",
...                   (InitialVelocity((10.0, 0.0), group="left"), Symmetry("top", 1), Symmetry("bottom", 1)),
...                   tie=couples.tie)
>>> rule = UnilateralContactRule(couples, sites_between(couples, left, right))
>>> backend = get_backend("numpy")(problem, tempfile.mkdtemp())
>>> dt = 0.5 * backend.critical_dt(released=True)
>>> backend.start(dt)
>>> rule.attach(backend, problem, dt)
>>> events = []
>>> for step in range(1, 400):
...     backend.advance(1)
...     events += rule.after_substep(backend, step)
>>> len(events) == 2, {e.kind for e in events}, rule.summary()["interface_open"]
(True, {'separation'}, True)
"""

from __future__ import annotations

import math

import numpy as np
import scipy.sparse as sp

from icrit.criterion.crossing import crossing_time
from icrit.discrete import fem
from icrit.errors import InputError
from icrit.rules.base import FractureRule
from icrit.rules.events import Event

#: Normal of the interface line for each direction ("x": a line x = const, normal +x).
_AXIS = {"x": 0, "y": 1}


def sites_between(couples, cells_negative, cells_positive) -> np.ndarray:
    """Sites of the couple sets that hold nodes of both groups of cells, increasing.

    Parameters
    ----------
    couples : icrit.discrete.couples.CoupleSets
    cells_negative, cells_positive : array_like of int
        The cells of the two bodies (e.g. flyer and target).

    Examples
    --------
    >>> from icrit.model.mesh import rectangle
    >>> from icrit.model.meshing import split_nodes
    >>> from icrit.discrete.couples import CoupleSets
    >>> couples = CoupleSets(*split_nodes(rectangle(3.0, 1.0, nx=3, ny=1)))
    >>> sites_between(couples, [0], [1, 2]).tolist()          # the two nodes of the line x = 1
    [2, 3]
    """
    mesh = couples.mesh
    tie = couples.tie
    marks = []
    for cells, name in ((cells_negative, "cells_negative"), (cells_positive, "cells_positive")):
        cells = np.asarray(cells, dtype=np.int64).ravel()
        if cells.size and (cells.min() < 0 or cells.max() >= mesh.n_cells):
            raise InputError(f"interface.{name}", "cell index out of range", f"indices in [0, {mesh.n_cells})")
        member = np.zeros(mesh.n_nodes, dtype=bool)
        member[tie[mesh.cells[cells].ravel()]] = True
        marks.append(member)
    return np.flatnonzero(marks[0] & marks[1])


class UnilateralContactRule(FractureRule):
    """Release interface couple sets when the normal stress across them turns tensile.

    Parameters
    ----------
    couples : icrit.discrete.couples.CoupleSets
        The couple sets of the run, shared with the other rules (one tie state for the
        backend: every rule that releases calls ``backend.set_tie(couples.tie)``).
    sites : array_like of int
        Site ids of the interface sets (e.g. :func:`sites_between`), on one straight line
        normal to ``direction``.
    direction : {"x", "y"}
        Normal of the interface: ``"x"`` for a line x = const (σxx across it, sets split
        left/right), ``"y"`` for y = const (σyy, bottom/top).
    require_compression : bool
        Release a set only after it has carried compression (σnn < 0) at least once.
        This keeps an interface that starts unloaded from opening on round-off; with
        ``False`` any tension (σnn > 0) opens it.
    pressure_tolerance : float
        A compressed set opens once σnn >= −pressure_tolerance × (the largest contact
        pressure it has carried): when the bodies behind an interface come to rest
        unstressed, the pressure falls to zero only to round-off, and its sign there
        is noise; 1e-9 is far above that noise and far below any load.
    monitor_gap : bool
        After a set opens, keep reading the displacement to report the gap (opening
        along the normal); the smallest one is ``interface_min_gap`` in the summary.
    name : str
        Prefix of the recorded series (``<name>/stress``, ``<name>/gap``) and summary keys.

    Notes
    -----
    Events: ``kind = "separation"``, ``form = "contact"``, ``value`` the normal stress
    after the substep, ``threshold`` the opening level (−tolerance × peak pressure, ~0),
    ``time`` interpolated to the crossing of that level.
    """

    changes_topology = True

    def __init__(self, couples, sites, direction: str = "x", *, require_compression: bool = True,
                 pressure_tolerance: float = 1e-9, monitor_gap: bool = True, name: str = "interface"):
        if direction not in _AXIS:
            raise InputError("interface.direction", direction, "'x' or 'y'")
        sites = np.unique(np.asarray(sites, dtype=np.int64).ravel())
        if sites.size == 0:
            raise InputError("interface.sites", "none", "at least one couple-set site on the interface")
        tie = couples.tie
        if sites.min() < 0 or sites.max() >= len(tie) or np.any(tie[sites] != sites):
            raise InputError("interface.sites", sites.tolist()[:5], "current site ids (tie[n] == n)")
        if not np.all(couples.can_split(sites, direction)):
            bad = int(sites[~couples.can_split(sites, direction)][0])
            raise InputError("interface.sites", bad, f"sets with nodes on both sides of the line (split '{direction}')")
        self.couples = couples
        self.sites = sites
        self.direction = direction
        self.require_compression = bool(require_compression)
        if not (0.0 <= pressure_tolerance < 1.0):
            raise InputError("interface.pressure_tolerance", pressure_tolerance, "0 <= tolerance < 1")
        self.pressure_tolerance = float(pressure_tolerance)
        self.monitor_gap = bool(monitor_gap)
        self.name = name

    # ------------------------------------------------------------------ set-up
    def attach(self, backend, problem, dt):
        mesh = problem.mesh
        axis = _AXIS[self.direction]
        self.backend = backend
        self.dt = dt
        self.problem = problem
        line = mesh.points[self.sites, axis]
        scale = float(mesh.cell_sizes().min())
        if np.ptp(line) > 1e-9 * scale:
            raise InputError("interface.sites", f"spread {np.ptp(line):.3g} m across the line",
                             f"sites on one line {self.direction} = const")
        self.line = float(line.mean())
        # Cells around each site (rows: sites, columns: the interface cells) and the nodes
        # of each side, fixed now: the later releases of other rules do not move the line.
        tie = self.couples.tie
        alive = self.couples.alive
        nen = mesh.nodes_per_cell
        flat = mesh.cells.ravel()
        flat_cell = np.repeat(np.arange(mesh.n_cells), nen)
        row_of_site = np.full(mesh.n_nodes, -1, dtype=np.int64)
        row_of_site[self.sites] = np.arange(len(self.sites))
        rows = row_of_site[tie[flat]]
        keep = (rows >= 0) & alive[flat_cell]
        pairs = np.unique(np.column_stack([rows[keep], flat_cell[keep]]), axis=0)   # (site row, cell)
        self.cells, column = np.unique(pairs[:, 1], return_inverse=True)
        counts = np.bincount(pairs[:, 0], minlength=len(self.sites))
        self.average = sp.csr_matrix((1.0 / counts[pairs[:, 0]], (pairs[:, 0], column.ravel())),
                                     shape=(len(self.sites), len(self.cells)))
        # Side of each node: the mean centroid coordinate of its cells against the line.
        centroid_axis = np.repeat(mesh.centroids()[:, axis], nen)
        count = np.bincount(flat, minlength=mesh.n_nodes)
        mean_axis = np.bincount(flat, weights=centroid_axis, minlength=mesh.n_nodes) / np.maximum(count, 1)
        members = np.flatnonzero(row_of_site[tie] >= 0)
        positive = mean_axis[members] > self.line
        member_rows = row_of_site[tie[members]]
        n_sites = len(self.sites)
        #: Interface nodes, their site rows and their side (True: positive side of the line).
        self.members, self.member_rows, self.member_positive = members, member_rows, positive
        self._side_count = (np.bincount(member_rows[~positive], minlength=n_sites),
                            np.bincount(member_rows[positive], minlength=n_sites))
        # σnn of each interface cell = S[k] · u_e (row of the centroid stress operator).
        xy = mesh.points[mesh.cells[self.cells]]
        component = axis                       # stress vector order xx, yy, ...
        rows = np.empty((len(self.cells), 2 * mesh.nodes_per_cell))
        for m_index in np.unique(problem.material_of_cell[self.cells]):
            material = problem.materials[int(m_index)]
            pick = problem.material_of_cell[self.cells] == m_index
            D = fem.elasticity_matrix(material.E, material.nu, problem.analysis)
            S = fem.centroid_stress_operator(xy[pick], D, mesh.cell_type, problem.analysis)
            rows[pick] = S[:, component, :]
        self.operator = rows
        self.closed = np.ones(len(self.sites), dtype=bool)
        self.armed = np.zeros(len(self.sites), dtype=bool) if self.require_compression \
            else np.ones(len(self.sites), dtype=bool)
        self.stress = np.zeros(len(self.sites))
        self.peak_pressure = np.zeros(len(self.sites))
        self.open_time = math.nan
        self.min_gap = math.inf
        self.gap = 0.0

    # ------------------------------------------------------------------ measures
    def normal_stress(self, displacement: np.ndarray) -> np.ndarray:
        """σnn across each interface set from the nodal displacement (n_nodes, 2), in Pa."""
        u_e = displacement[self.problem.mesh.cells[self.cells]].reshape(len(self.cells), -1)
        return self.average @ np.einsum("ej,ej->e", self.operator, u_e)

    def gaps(self, displacement: np.ndarray) -> np.ndarray:
        """Opening of each interface set along the normal (positive side minus negative), in m."""
        axis = _AXIS[self.direction]
        n_sites = len(self.sites)
        along = displacement[self.members, axis]
        pos = self.member_positive
        mean_neg = np.bincount(self.member_rows[~pos], weights=along[~pos], minlength=n_sites) / self._side_count[0]
        mean_pos = np.bincount(self.member_rows[pos], weights=along[pos], minlength=n_sites) / self._side_count[1]
        return mean_pos - mean_neg

    # ------------------------------------------------------------------ stepping
    def after_substep(self, backend, step):
        watching_stress = bool(self.closed.any())
        if not watching_stress and not self.monitor_gap:
            return []
        u = backend.nodal_field("displacement")
        if not watching_stress:
            self._update_gap(u)
            return []
        previous = self.stress
        stress = self.normal_stress(u)
        self.stress = stress
        # Compression arms a set; the first tension after it opens the set.
        self.armed |= self.closed & (stress < 0.0)
        self.peak_pressure = np.maximum(self.peak_pressure, -stress)
        if self.require_compression:
            opening = self.closed & self.armed & (stress >= -self.pressure_tolerance * self.peak_pressure)
        else:
            opening = self.closed & (stress > 0.0)
        events = []
        if opening.any():
            opened = self.sites[opening]
            records = self.couples.release(opened, self.direction)
            self.closed &= ~opening
            t_now = backend.time
            by_site = {int(s): i for i, s in enumerate(self.sites)}
            for rec in records:
                i = by_site[rec.site]
                level = -self.pressure_tolerance * float(self.peak_pressure[i])
                before, after = float(previous[i]), float(stress[i])
                t = crossing_time(t_now, self.dt, before, after, level)
                events.append(Event(time=float(t), step=step, x=float(rec.position[0]), y=float(rec.position[1]),
                                    direction=rec.direction, kind="separation", value=after, threshold=level,
                                    index=int(rec.site), form="contact"))
                if not math.isfinite(self.open_time) or t < self.open_time:
                    self.open_time = float(t)
            backend.set_tie(self.couples.tie)        # u is carried over: the gap starts at 0
        self._update_gap(u)
        return events

    def _update_gap(self, u):
        gaps = self.gaps(u)
        self.gap = float(gaps.mean())
        if (~self.closed).any():
            self.min_gap = min(self.min_gap, float(gaps[~self.closed].min()))

    # ------------------------------------------------------------------ output
    def series(self):
        stress = float(self.stress[self.closed].mean()) if self.closed.any() else 0.0
        return {f"{self.name}/stress": stress, f"{self.name}/gap": self.gap}

    def summary(self):
        return {f"{self.name}_open": bool(not self.closed.any()),
                f"{self.name}_open_time": self.open_time if math.isfinite(self.open_time) else None,
                f"{self.name}_min_gap": self.min_gap if math.isfinite(self.min_gap) else None,
                f"{self.name}_peak_pressure": float(self.peak_pressure.max())}

    def couple_sets(self):
        return self.couples

    def state(self):
        return {"closed": self.closed.copy(), "armed": self.armed.copy(), "stress": self.stress.copy(),
                "peak_pressure": self.peak_pressure.copy(),
"open_time": self.open_time, "min_gap": self.min_gap,
                "gap": self.gap, "couples": self.couples.state()}

    def set_state(self, state):
        self.closed = state["closed"].copy()
        self.armed = state["armed"].copy()
        self.stress = state["stress"].copy()
        self.peak_pressure = state["peak_pressure"].copy()
        self.open_time = state["open_time"]
        self.min_gap = state["min_gap"]
        self.gap = state["gap"]
        self.couples.set_state(state["couples"])
