"""Criterion (5) on element stresses: :class:`ElementStressRule`."""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import TYPE_CHECKING

import numpy as np

from icrit.criterion.blocks import DEFAULT_MAX_BLOCKS
from icrit.criterion.crossing import crossing_time, substep_time
from icrit.criterion.window import RING_PRECISIONS, IncubationWindow
from icrit.errors import InputError
from icrit.rules.base import FractureRule
from icrit.rules.events import Event

if TYPE_CHECKING:
    from icrit.discrete.couples import CoupleSets

#: Stress component evaluated for each release direction.
DIRECTION_COMPONENT = {"x": "xx", "y": "yy", "z": "zz", "t": "tt"}

#: What a fulfilled criterion (5) can do in a direction.
ACTIONS = ("none", "ties", "erode")


def _material_groups(problem, cells: np.ndarray):
    """Split ``cells`` by material: list of (material, positions into ``cells``)."""
    mats = problem.material_of_cell[cells]
    return [(problem.materials[m], np.flatnonzero(mats == m)) for m in np.unique(mats)]


class ElementStressRule(FractureRule):
    """Criterion (5): (1/τ)∫σ_ii dt ≥ σc in the elements, per direction i.

    Every substep the watched cells' centroid stresses go into one incubation-time
    window per material (a cell of size d: its one-point stress is the mean over d, so
    the spatial integral of (1) drops out, paper section 8). The windows keep a history
    only for the cells whose stress has not always been exactly zero (``sparse``): a cell
    no wave has reached costs 16 bytes per direction, not the whole history.

    Parameters
    ----------
    directions : sequence of {"x", "y", "z", "t"}
        Which normal stresses are checked ("z": σzz, solid runs; "t": hoop stress σθθ,
        axisymmetric runs).
    action : {"none", "ties", "erode"} or mapping direction -> action
        What a fulfilled criterion does: ``"none"`` records where and when it is met
        (first time per cell and direction), ``"ties"`` releases couple sets by
        direction (``"x"``, ``"y"``, and ``"z"`` on solid meshes; see :meth:`after_substep`),
        ``"erode"`` kills the cell. A mapping gives each direction of
        ``directions`` its own action, e.g. ``{"x": "ties", "y": "ties", "t": "erode"}``
        (hoop tension cannot split a 2D couple set). In a substep where both happen,
        the couple sets are released first, then the cells killed, each batch with its
        own energy.
    cells : array of int, optional
        The cells that can fracture (default: all).
    couples : icrit.discrete.couples.CoupleSets, optional
        Required for ``action="ties"``. A couple set's value is the mean of the windows
        of the cells around it (the window is linear, so this is the window of the mean
        stress; see :meth:`icrit.discrete.couples.CoupleSets.averaging_operator`).
    max_blocks : int
        History memory cap of the windows (see :class:`~icrit.criterion.window.IncubationWindow`;
        a case's ``numerics.max_blocks``).
    ring_precision : {"float64", "float32"}
        Precision of the windows' rings (a case's ``numerics.window_precision``): float32 halves
        the history's memory, W and its sums stay float64 (see
        :class:`~icrit.criterion.window.IncubationWindow`).
    track_peak : bool
        Keep the largest window value reached (costs one pass over the values per substep).
    sparse : bool
        Keep no history for cells whose stress has always been exactly zero (default True;
        the results are the same to the last bit, see :class:`~icrit.criterion.window.IncubationWindow`).

    Examples
    --------
    >>> from icrit.discrete.couples import CoupleSets
    >>> from icrit.model.mesh import rectangle
    >>> from icrit.model.meshing import split_nodes
    >>> mesh, tie = split_nodes(rectangle(1.0, 1.0, 2, 2))
    >>> rule = ElementStressRule(("x", "y", "t"), {"x": "ties", "y": "ties", "t": "erode"},
    ...                          couples=CoupleSets(mesh, tie))
    >>> rule.actions, rule.changes_topology
    (('ties', 'ties', 'erode'), True)
    """

    def __init__(self, directions=("x", "y"), action="none", cells=None, couples=None,
                 max_blocks=DEFAULT_MAX_BLOCKS, track_peak=False, sparse=True, ring_precision="float64"):
        directions = tuple(directions)
        if ring_precision not in RING_PRECISIONS:
            raise InputError("numerics.window_precision", ring_precision, " or ".join(map(repr, RING_PRECISIONS)))
        self.ring_precision = ring_precision
        for d in directions:
            if d not in DIRECTION_COMPONENT:
                raise InputError("criterion.directions", d, "'x', 'y', 'z' (solid runs) or 't' (axisymmetric runs)")
        if isinstance(action, Mapping):
            if set(action) != set(directions) or len(set(directions)) != len(directions):
                raise InputError("criterion.action", sorted(action),
                                 f"one action for each of the directions {list(directions)}")
            for d in directions:
                if action[d] not in ACTIONS:
                    raise InputError(f"criterion.action ({d})", action[d], "'none', 'ties' or 'erode'")
            actions = tuple(action[d] for d in directions)
        else:
            if action not in ACTIONS:
                raise InputError("criterion.action", action, "'none', 'ties' or 'erode'")
            actions = (action,) * len(directions)
        if "ties" in actions and couples is None:
            raise InputError("criterion.action", "ties", "a split-node mesh (couple sets) for 'ties'")
        if couples is not None and "z" not in couples.directions and any(
                d == "z" and a == "ties" for d, a in zip(directions, actions, strict=True)):
            raise InputError("criterion.directions", "z", "'x'/'y' with action 'ties' on a 2D mesh (σzz splits "
                             "the couple sets of solid meshes only)")
        if any(d == "t" and a == "ties" for d, a in zip(directions, actions, strict=True)):
            raise InputError("criterion.directions", "t", "'x'/'y' with action 'ties' "
                             "(hoop tension cannot split a 2D couple set: use action 'erode')")
        self.directions = directions
        #: The action of each direction, in the order of :attr:`directions`.
        self.actions = actions
        self.action = dict(action) if isinstance(action, Mapping) else action
        self.cells_arg = cells
        self.couples = couples
        self.max_blocks = max_blocks
        self.track_peak = track_peak
        self.sparse = bool(sparse)
        self.changes_topology = any(a != "none" for a in actions)
        self.peak = -math.inf
        #: (material, positions into self.cells or None for all of them, window), from :meth:`attach`.
        self.groups: list = []

    # ------------------------------------------------------------------ set-up
    def attach(self, backend, problem, dt):
        n = problem.mesh.n_cells
        self.problem = problem
        self.dt = dt
        self.cells = np.arange(n) if self.cells_arg is None else np.asarray(self.cells_arg, dtype=np.int64)
        components = tuple(DIRECTION_COMPONENT[d] for d in self.directions)
        if "tt" in components and problem.analysis != "axisymmetric":
            raise InputError("criterion.directions", "t", "hoop stress only in axisymmetric runs")
        if "zz" in components and problem.dim != 3:
            raise InputError("criterion.directions", "z", "σzz only in solid (3D) runs")
        if self.couples is not None and self.couples.mesh.points.shape[1] != problem.dim:
            raise InputError("criterion.couples", f"couple sets of a {self.couples.mesh.points.shape[1]}D mesh",
                             f"couple sets of the problem's {problem.dim}D mesh")
        self.n_dirs = len(components)
        backend.watch(self.cells, components)
        self.groups = []
        groups = _material_groups(problem, self.cells)
        for material, pos in groups:
            window = IncubationWindow(len(pos) * self.n_dirs, material.tau, dt, max_blocks=self.max_blocks,
                                      sparse=self.sparse, ring_precision=self.ring_precision)
            window.reset()
            self.groups.append((material, None if len(groups) == 1 else pos, window))
        self.alive = np.ones(n, dtype=bool)
        self.fired = np.zeros((len(self.cells), self.n_dirs), dtype=bool)
        self._min_threshold = min(m.sigma_c for m, _, _ in self.groups)

    def largest_window(self) -> float:
        """The largest window value (1/τ)∫σ dt of any watched cell and direction now, in Pa."""
        return max(float(w.value.max()) for _, _, w in self.groups)

    # ------------------------------------------------------------------ stepping
    def after_substep(self, backend, step):
        """Push the substep's stresses into the windows; release the couple sets and kill the cells
        whose criterion holds; return the events.

        A couple set whose mean window reaches its strength in one "ties" direction splits in
        that direction. Met in two in one substep, it opens at the earlier crossing: in 2D it
        goes all apart (``"both"``); on a solid mesh it splits by the plane of the earlier
        crossing, then its parts by the other (quarters, event direction e.g. ``"y+x"``), and met
        in all three it goes all apart. One event per set, at its earliest crossing.
        """
        stress = backend.element_stress()
        for _, pos, window in self.groups:
            # One material: the backend's (n, dirs) buffer is pushed as it is (no copy).
            window.push(stress.reshape(-1) if pos is None else np.ascontiguousarray(stress[pos]).reshape(-1))
        if self.track_peak:
            self.peak = max(self.peak, self.largest_window())
        # Both kinds of hits are found on the windows of this substep, before any change.
        tie_columns = [c for c, a in enumerate(self.actions) if a == "ties"]
        sites = self._tie_hits(tie_columns) if tie_columns else {}
        cells = self._cell_hits(backend) if len(tie_columns) < self.n_dirs else None
        events = self._release_ties(backend, step, sites) if sites else []
        if cells is not None:
            events += self._cells_events(backend, step, *cells)
        return events

    def _window_arrays(self):
        """Window values and previous values as (n_watched, n_dirs) arrays (copies)."""
        if len(self.groups) == 1:
            w = self.groups[0][2]
            return w.value.reshape(-1, self.n_dirs).copy(), w.previous_value.reshape(-1, self.n_dirs).copy()
        values = np.empty((len(self.cells), self.n_dirs))
        previous = np.empty_like(values)
        for _, pos, w in self.groups:
            values[pos] = w.value.reshape(-1, self.n_dirs)
            previous[pos] = w.previous_value.reshape(-1, self.n_dirs)
        return values, previous

    def _cell_hits(self, backend):
        """Crossings of the directions that act on cells ("none", "erode"), not yet acted on:
        (rows into :attr:`cells`, direction columns, θ, values, thresholds), or None."""
        rows, cols, thetas, values, thresholds = [], [], [], [], []
        for material, pos, window in self.groups:
            idx, theta = window.crossing(material.sigma_c)
            if idx.size == 0:
                continue
            local, col = np.divmod(idx, self.n_dirs)
            rows.append(local if pos is None else pos[local])
            cols.append(col)
            thetas.append(theta)
            values.append(window.value[idx])
            thresholds.append(np.full(idx.size, material.sigma_c))
        if not rows:
            return None
        rows, cols, thetas = np.concatenate(rows), np.concatenate(cols), np.concatenate(thetas)
        values, thresholds = np.concatenate(values), np.concatenate(thresholds)
        action = np.array(self.actions)[cols]
        keep = (action != "ties") & ~self.fired[rows, cols]
        keep &= (action != "erode") | self.alive[self.cells[rows]]
        if not keep.any():
            return None
        return rows[keep], cols[keep], thetas[keep], values[keep], thresholds[keep]

    def _cells_events(self, backend, step, rows, cols, thetas, values, thresholds):
        self.fired[rows, cols] = True
        mesh = self.problem.mesh
        cells = self.cells[rows]
        # The centroids of the cells met only (the whole mesh's would cost more than the rest here).
        centroids = mesh.points[mesh.cells[cells]].mean(axis=1)
        erode = np.array(self.actions)[cols] == "erode"
        times = substep_time(backend.time, self.dt, thetas)
        solid = centroids.shape[1] > 2
        events = [Event(time=float(t), step=step, x=float(xc[0]), y=float(xc[1]), z=float(xc[2]) if solid else 0.0,
                        direction=self.directions[col], kind="kill" if kill else "detected", value=float(v),
                        threshold=float(th), index=int(c), form="5")
                  for t, c, xc, col, v, th, kill in zip(times, cells, centroids, cols, values, thresholds, erode,
                                                        strict=True)]
        if erode.any():
            killed = np.unique(self.cells[rows[erode]])
            self.alive[killed] = False
            before = backend.released_energy()
            if self.couples is not None:
                self.couples.kill(killed)
                backend.set_tie(self.couples.tie)
            backend.set_alive(self.alive)
            kills = _share_energy([e for e, kill in zip(events, erode, strict=True) if kill],
                                  backend.released_energy() - before)
            found = iter(kills)
            events = [next(found) if kill else e for e, kill in zip(events, erode, strict=True)]
        return events

    def _tie_hits(self, columns):
        """Couple sets whose mean window reached their strength in the "ties" directions
        ``columns``: site -> [(direction, value, previous value, strength)]."""
        # A set's mean can reach σc only if one of its cells' windows has: cheap early exit.
        if max(float(w.value.max()) for _, _, w in self.groups) < self._min_threshold:
            return {}
        values, previous = self._window_arrays()
        n = self.problem.mesh.n_cells
        full_value = np.zeros((n, self.n_dirs))
        full_prev = np.zeros_like(full_value)
        full_value[self.cells] = values
        full_prev[self.cells] = previous
        threshold_of_cell = np.full(n, np.inf)
        for material, pos, _ in self.groups:
            threshold_of_cell[self.cells if pos is None else self.cells[pos]] = material.sigma_c
        # Only the sets around a cell at or above the weakest strength can reach theirs (a mean is at
        # most its largest term); the margin covers the round-off of the mean (k <= 8 terms, ~1e-15).
        hot_level = self._min_threshold * (1.0 - 1e-12)
        hits = {}
        for c in columns:
            direction = self.directions[c]
            hot = self.cells[values[:, c] >= hot_level]
            if hot.size == 0:
                continue
            sites, op = self.couples.averaging_rows(direction, hot)
            if op.shape[0] == 0:
                continue
            value = op @ full_value[:, c]
            # The strength of a set: the smallest σc among its cells (the weakest material opens); with
            # one material its σc where the set has a cell of the rule, inf where it has none.
            if len(self.groups) == 1:
                covered = op @ np.isfinite(threshold_of_cell).astype(float) > 0
                strength = np.where(covered, self._min_threshold, np.inf)
            else:
                strength = _row_min((op != 0).multiply(threshold_of_cell[None, :]).tocsr())
            hit = np.flatnonzero(value >= strength)
            if hit.size:
                prev = op[hit] @ full_prev[:, c]
                for i, p_i in zip(hit, prev, strict=True):
                    hits.setdefault(int(sites[i]), []).append((direction, float(value[i]), float(p_i),
                                                               float(strength[i])))
        return hits

    def _release_ties(self, backend, step, hits):
        # Met in several directions in one substep, a set opens at the earliest crossing: each
        # direction's crossing is placed by its own previous value, value and strength.
        order = {}
        crossing = {}
        for site, found in hits.items():
            times = [crossing_time(backend.time, self.dt, prev, value, strength)
                     for _, value, prev, strength in found]
            # Stable: directions crossing at the same instant keep the order of the rule's directions.
            ranked = sorted(range(len(found)), key=times.__getitem__)
            order[site] = tuple(found[i][0] for i in ranked)
            first = ranked[0]
            crossing[site] = (times[first], found[first][1], found[first][3])
        opened = self._split(order)
        events = []
        for site in hits:
            if site not in opened:
                continue
            position, directions = opened[site]
            t, value, threshold = crossing[site]
            events.append(Event(time=float(t), step=step, x=float(position[0]), y=float(position[1]),
                                z=float(position[2]) if len(position) > 2 else 0.0, direction="+".join(directions),
                                kind="release", value=value, threshold=threshold, index=int(site), form="5"))
        if events:
            before = backend.released_energy()
            backend.set_tie(self.couples.tie)
            events = _share_energy(events, backend.released_energy() - before)
        return events

    def _split(self, order: dict) -> dict:
        """Release the sets ``order`` names (site -> the directions it was met in, earliest
        crossing first): site -> (its position, the release directions that changed it, in order).

        One release per direction and stage for the whole substep: the sets are disjoint, so
        releasing them together is releasing them one by one. In 2D a set met in both
        directions goes all apart (``"both"``). On a solid mesh a set met in one direction
        splits by that plane; in two, by the plane of the earlier crossing, then its parts
        (or the set itself, had the first split left it whole) by the other: quarters; in all
        three, all apart (``"both"``).
        """
        solid = "z" in self.couples.directions
        first: dict[str, list] = {}
        second: dict[str, list] = {}
        for site, directions in order.items():
            if len(directions) == 1 or (solid and len(directions) == 2):
                first.setdefault(directions[0], []).append(site)
                if len(directions) == 2:
                    second.setdefault(directions[1], []).append(site)
            else:
                first.setdefault("both", []).append(site)
        opened: dict[int, tuple] = {}
        parts: dict[int, tuple] = {}
        for direction, sites in first.items():
            for rec in self.couples.release(sites, direction):
                opened[rec.site] = (rec.position, (rec.direction,))
                parts[rec.site] = rec.new_sites
        for direction, sites in second.items():
            origin = {part: site for site in sites for part in parts.get(site, (site,))}
            for rec in self.couples.release(list(origin), direction):
                site = origin[rec.site]
                position, done = opened.get(site, (rec.position, ()))
                if direction not in done:
                    opened[site] = (position, done + (direction,))
        return opened

    def summary(self):
        out = {"peak_criterion": self.peak} if self.track_peak else {}
        out.update(self.window_summary())
        return out

    def window_summary(self) -> dict:
        """What the windows cost in accuracy (:meth:`icrit.criterion.blocks.BlockLayout.summary`),
        with ``window_error_bound_stress``: the bound in Pa for a stress that jumps by σc.

        With several materials (several τ) the coarsest layout is reported and the bound is the
        largest; empty before :meth:`attach`.
        """
        if not self.groups:
            return {}
        coarsest = max((window.layout for _, _, window in self.groups), key=lambda layout: layout.jump_error)
        bound = max(window.layout.jump_error * material.sigma_c for material, _, window in self.groups)
        return {**coarsest.summary(), "window_error_bound_stress": bound}

    def alive_cells(self) -> np.ndarray:
        return self.alive

    def couple_sets(self) -> CoupleSets | None:
        return self.couples

    def state(self):
        return {"windows": [w.state() for _, _, w in self.groups], "alive": self.alive.copy(),
                "fired": self.fired.copy(), "peak": self.peak,
                "couples": None if self.couples is None else self.couples.state()}

    def set_state(self, state):
        for (_, _, w), s in zip(self.groups, state["windows"], strict=True):
            w.set_state(s)
        self.alive = state["alive"].copy()
        self.fired = state["fired"].copy()
        self.peak = state["peak"]
        if self.couples is not None:
            self.couples.set_state(state["couples"])

    def window_traffic(self) -> dict[str, int]:
        """Bytes one substep of this rule streams through memory, by array: the sum over its
        windows of :meth:`~icrit.criterion.window.IncubationWindow.push_traffic`, the test for
        crossings (``crossing``: the current window values read for their largest; the scan of the
        previous ones too comes only at a substep where some value reaches the strength) and, with
        several materials, the copy of each material's rows of the stresses (``gather``: read and
        written). Empty before :meth:`attach`."""
        traffic: dict[str, int] = {}

        def add(name: str, n_bytes: int) -> None:
            traffic[name] = traffic.get(name, 0) + int(n_bytes)

        for _, pos, window in self.groups:
            for name, n_bytes in window.push_traffic().items():
                add(name, n_bytes)
            add("crossing", window.value.nbytes)
            if pos is not None:
                add("gather", 2 * window.value.nbytes)
        return traffic


def _share_energy(events: list, energy: float) -> list:
    """Attach the energy the backend booked for one substep's batch of changes to its events.

    The backend measures the batch (strain and kinetic energy of killed cells; 0 for a split
    of couple sets, whose freed strain energy stays in the mesh as motion of the new faces);
    a batch of several events shares it equally: a per-event split is not measured.
    """
    from dataclasses import replace

    share = float(energy) / len(events) if events else 0.0
    return [replace(event, energy=share) for event in events]


def _row_min(matrix) -> np.ndarray:
    """Smallest stored entry of each row of a CSR matrix (inf for an empty row)."""
    out = np.full(matrix.shape[0], np.inf)
    nonempty = np.diff(matrix.indptr) > 0
    if nonempty.any():
        out[nonempty] = np.minimum.reduceat(matrix.data, matrix.indptr[:-1][nonempty])
    return out
