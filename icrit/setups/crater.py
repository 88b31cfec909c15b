"""Normal impact of a cylinder on a half-space: the SMART-1 crater (case ``smart1-crater``).

``normal-impact`` (case ``smart1-crater``, seed paper section 9)
    Axisymmetric (x = r, y = z). A cylinder of radius R_i and height H (the
    impactor, its density chosen so that its mass is ``impactor.mass``) stands
    on the surface z = 0 of a half-space and moves at ``impactor.speed`` in −z
    at t = 0. The half-space is truncated at r = R_b, z = −Z_b, its outer faces
    free and far enough that no wave reflected there enters the region that can
    fracture before the end of the run (*Far field*).

    The region that can fracture, r < R_f, −D_f < z < 0, holds square cells of
    size h ≈ d (``mesh.cell_size`` = 0: h = d, the process-zone size) with nodes
    of their own (:func:`icrit.model.meshing.split_nodes`) tied into couple sets;
    outside it the mesh is an ordinary conforming grid graded from h to
    ``mesh.coarse_size`` (:func:`icrit.model.meshing.graded_coords`). The impactor is
    meshed with the same grid lines and is conforming in itself. It touches the
    target at t = 0 through the interface couple sets (an impactor node and the
    target's copies at z = 0, r <= R_i), which a
    :class:`~icrit.rules.interface.UnilateralContactRule` opens as soon as the normal
    stress across them turns tensile after having been compressive: contact
    without adhesion, exact for bodies that touch at t = 0 and do not touch
    again (no contact algorithm is used). The target fractures by criterion (5)
    (:class:`~icrit.rules.element.ElementStressRule`) on σrr and σzz (directions
    ``("x", "y")``, couple sets split as in Fig. 8 of the paper). With
    ``criterion.hoop = "erode"`` the hoop stress σθθ is checked as well and kills
    the cell (``action = {"x": "ties", "y": "ties", "t": "erode"}``): hoop
    tension opens radial planes, which a couple set of the (r, z) mesh cannot.

Impactor
    The paper gives its size (1 m diameter, 1 m high), mass (366 kg) and speed
    (2000 m/s) only. Its elastic constants are a choice of the case
    (``impactor.E``, ``impactor.nu``), its density ρ_i = mass / (π R_i² H). It
    never fractures: :data:`IMPACTOR_STRENGTH` only completes its
    :class:`~icrit.model.materials.Material`.

Closed form (early contact pressure)
    Until relief waves from the edge of the contact reach the axis, the material
    there is in uniaxial strain: a plane compression wave runs into each body and
    the interface pressure is the impedance match

        p = Z_i Z_t V / (Z_i + Z_t),   Z = ρ c_d,  c_d = sqrt((λ + 2μ)/ρ).

    The relief from the impactor's free side reaches the axis at R_i / c_d,i, that
    from the edge of the contact through the target at R_i / c_d,t, the one
    reflected by the impactor's free top at 2H / c_d,i; the earliest ends the 1D
    phase (:func:`one_d_phase_end`). The probe ``axis_pressure`` is the contact
    pressure of the axis set (−σzz averaged over the impactor and target cells
    around it, the multiplier of the tie); the summary compares its mean over the
    last three quarters of the 1D phase with p (the discrete front rings about p
    by a decaying ±10 %, the dispersion of the velocity jump at t = 0).

Far field
    The outer faces are traction-free. A wave leaving the contact (r <= R_i,
    z = 0) needs at least R_b − R_i to reach r = R_b and R_b − R_f more to come
    back into the region (r <= R_f); downwards Z_b and Z_b − D_f. No reflection
    enters the region before

        t_refl = min(2 R_b − R_i − R_f, 2 Z_b − D_f) / c_d,t

    (:func:`reflection_time`). ``body.radius`` / ``body.depth`` = 0 size the body
    so that t_refl = (1 + ``body.margin``) t_end; a given size with t_refl < t_end
    is refused.

Damage map and zone sizes
    A site is *damaged* when criterion (5) split its couple set (events of kind
    ``"release"``, form ``"5"``); a cell, when the criterion killed it (hoop
    erosion) or detected it (``criterion.action = "none"``). These are the nodes
    of the paper's Fig. 9. The opening of the contact interface is not damage.
    The damaged zone's diameter is 2 max r and its depth max(−z) over the damaged
    sites and the nodes of damaged cells.

    A cell is *fragmented* when it is cut free from every other cell: none of its
    nodes is still in a couple set with a node of another live cell (every corner
    set was released in the directions that part it from all its neighbours:
    both inside the body, one on the surface or the axis). Such a cell is a free
    body of size d, a fragment, whatever happens around it; cracks on some of its
    sides only are damage, not fragmentation. The fragmentation zone's diameter
    and depth are taken over the nodes of the fragmented cells.
    :meth:`CraterDamage.damage_map` gives the map per cell (0 intact, 1 damaged,
    2 fragmented).

    The zones do not stop within the run: in this linear-elastic model the
    compression pulse stays far above σc over tens of metres (the window of an
    intact body still holds 15–20 σc at 5 m), and the damage front follows the
    wave at 0.9–1.0 c_d, some 0.6 m behind it. The summary therefore also gives the shape where one size
    matches the paper's (``*_depth_at_paper_diameter``, ``*_diameter_at_paper_depth``
    and their times).

Outputs
    Probes ``impactor_velocity`` (mass-weighted mean v_z of the impactor, m/s,
    negative downwards), ``momentum`` (total z momentum of the 3D bodies, N s),
    ``axis_pressure`` (Pa) and ``energy_error`` (relative balance error, as
    :func:`icrit.results.files.energy_balance_error`); series ``crater/*`` (zone sizes
    and counts on the time axis); the summary with the zone sizes, the paper's
    values, the closed-form pressure and its error, the momentum drift, the
    energy balance and the far-field timing. The map: the events hold every
    release with its position and direction, and with ``"tie"`` among
    ``output.fields`` and ``output.snapshots`` > 0 (plus one snapshot at t = 0)
    ``icrit render`` draws the released nodes.

Energy at t = 0
    The interface sets tie impactor and target nodes that start at V and at rest:
    their velocity is the mass-weighted mean, which keeps the momentum and loses
    ½ m_i m_t V² / (m_i + m_t) per set (``interface_merge_energy_fraction``, 2 % of
    ½ M V² for the default mesh). From there the balance holds to round-off.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass
from typing import TypedDict

import numpy as np

from icrit.discrete.couples import CoupleSets
from icrit.discrete.fem import node_masses
from icrit.errors import InputError
from icrit.model.case import get, optional
from icrit.model.contact import boundary_edges
from icrit.model.loads import InitialVelocity, Symmetry
from icrit.model.materials import Material
from icrit.model.mesh import REGION_CELL_REFUSE, Mesh, rectangle, region_cell_sizes
from icrit.model.meshing import graded_coords, split_nodes
from icrit.model.problem import Problem
from icrit.rules.base import FractureRule
from icrit.rules.element import ElementStressRule
from icrit.rules.interface import UnilateralContactRule, sites_between
from icrit.run.orchestrator import Setup
from icrit.setups import register_model
from icrit.setups.common import material_from, user_dt

#: The idealisation: x = r >= 0, y = z; masses, momenta and energies of the backend are per radian.
ANALYSIS = "axisymmetric"

class PaperZones(TypedDict):
    """Sizes of the zones (m); the fragmented diameter is the range the paper gives."""

    damaged_diameter: float
    damaged_depth: float
    fragmented_diameter: tuple[float, float]
    fragmented_depth: float


#: The seed paper's result (section 9, Fig. 9), in m: damaged zone, complete fragmentation.
PAPER: PaperZones = {"damaged_diameter": 10.0, "damaged_depth": 3.0, "fragmented_diameter": (7.0, 10.0),
         "fragmented_depth": 3.0}

#: Strength constants that complete the impactor's Material (σc in Pa, K_IC in Pa√m, τ in s):
#: nominal aluminium-alloy values; the impactor is never checked for fracture.
IMPACTOR_STRENGTH = {"sigma_c": 300.0e6, "K_IC": 30.0e6, "tau": 1.0e-6}

#: Snapshot fields a case may ask for (those the orchestrator writes for this set-up).
SNAPSHOT_FIELDS = ("displacement", "velocity", "acceleration", "stress", "alive", "tie", "damage")


# ------------------------------------------------------------------ closed forms
def impactor_material(mass: float, radius: float, height: float, E: float, nu: float,
                      name: str = "impactor") -> Material:
    """The impactor's material: E and ν as given, the density that gives ``mass`` to a cylinder.

    Examples
    --------
    >>> m = impactor_material(366.0, 0.5, 1.0, 70e9, 0.33)
    >>> round(m.rho * math.pi * 0.5**2 * 1.0, 9)
    366.0
    """
    volume = math.pi * radius**2 * height
    return Material(name, rho=mass / volume, E=E, nu=nu, source="case [impactor]: E, nu as given, "
                    "density = mass / volume; strength constants nominal (never checked)", **IMPACTOR_STRENGTH)


def impedance(material: Material) -> float:
    """Acoustic impedance ρ c_d in uniaxial strain, in Pa s/m."""
    return material.rho * material.c_d(ANALYSIS)


def impedance_match_pressure(impactor: Material, target: Material, speed: float) -> float:
    """Interface pressure of a 1D (uniaxial-strain) impact, p = Z_i Z_t V / (Z_i + Z_t), in Pa.

    Examples
    --------
    >>> from icrit.model.materials import get_material
    >>> b = get_material("basalt")
    >>> round(impedance_match_pressure(b, b, 2.0) / (impedance(b) * 1.0), 12)   # equal bodies: Z V / 2
    1.0
    """
    z_i, z_t = impedance(impactor), impedance(target)
    return z_i * z_t * speed / (z_i + z_t)


def one_d_phase_end(impactor: Material, target: Material, radius: float, height: float) -> float:
    """End of the uniaxial-strain phase at the axis of the interface, in s.

    The earliest of: the relief from the edge of the contact, R_i / max(c_d,i, c_d,t) (it runs
    through the faster body), and the relief reflected by the impactor's free top, 2H / c_d,i.

    Examples
    --------
    >>> from icrit.model.materials import get_material
    >>> b = get_material("basalt")
    >>> round(one_d_phase_end(b, b, 0.5, 1.0) * b.c_d("axisymmetric"), 12)   # the edge: R_i / c
    0.5
    """
    c_i = impactor.c_d(ANALYSIS)
    return min(radius / max(c_i, target.c_d(ANALYSIS)), 2.0 * height / c_i)


def reflection_time(body_radius: float, body_depth: float, fracture_radius: float, fracture_depth: float,
                    impactor_radius: float, wave_speed: float) -> float:
    """Earliest time a wave from the contact, reflected by an outer face, enters the region, in s.

    ``min(2 R_b − R_i − R_f, 2 Z_b − D_f) / c`` (see the module notes).

    Examples
    --------
    >>> reflection_time(10.0, 8.0, 6.0, 4.0, 0.5, 5000.0) * 1e3   # the bottom comes back first
    2.4
    """
    radial = 2.0 * body_radius - impactor_radius - fracture_radius
    downward = 2.0 * body_depth - fracture_depth
    return min(radial, downward) / wave_speed


# ------------------------------------------------------------------ mesh
@dataclass(frozen=True)
class CraterGeometry:
    """Sizes of the impactor, the region that can fracture and the truncated half-space (m)."""

    #: Impactor radius R_i.
    impactor_radius: float
    #: Impactor height H.
    impactor_height: float
    #: Radius R_f of the region that can fracture (split nodes, cells of size h).
    fracture_radius: float
    #: Depth D_f of that region below the surface.
    fracture_depth: float
    #: Radius R_b of the truncated half-space.
    body_radius: float
    #: Depth Z_b of the truncated half-space.
    body_depth: float
    #: Cell size h in the region and in the impactor (≈ d).
    cell_size: float
    #: Largest cell size of the graded far field.
    coarse_size: float
    #: Growth factor between neighbouring far-field cells (> 1).
    growth: float = 1.1

    def grid_lines(self) -> tuple[np.ndarray, np.ndarray]:
        """Grid lines in r and z: uniform in [0, R_i], [R_i, R_f], [−D_f, 0] and [0, H] (each with
        round(L/h) cells, so R_i, R_f, D_f and H are lines), graded outside."""
        h = self.cell_size

        def uniform(a, b):
            return np.linspace(a, b, max(1, round((b - a) / h)) + 1)

        r_fine = np.concatenate([uniform(0.0, self.impactor_radius), uniform(self.impactor_radius,
                                                                            self.fracture_radius)[1:]])
        step_r = r_fine[-1] - r_fine[-2]
        r_far = graded_coords(self.fracture_radius, self.body_radius, step_r, max(self.coarse_size, step_r),
                              self.fracture_radius, self.fracture_radius, ratio=self.growth)
        z_fine = uniform(-self.fracture_depth, 0.0)
        step_z = z_fine[1] - z_fine[0]
        z_far = graded_coords(-self.body_depth, -self.fracture_depth, step_z, max(self.coarse_size, step_z),
                              -self.fracture_depth, -self.fracture_depth, ratio=self.growth)
        z_impactor = uniform(0.0, self.impactor_height)
        return np.concatenate([r_fine, r_far[1:]]), np.concatenate([z_far[:-1], z_fine, z_impactor[1:]])

    def mesh(self) -> Mesh:
        """The conforming mesh of impactor and half-space (before the nodes are split).

        Cell groups ``impactor`` (z > 0), ``target`` (z < 0), ``fracture`` (the target's cells
        with r < R_f, z > −D_f) and ``all``; edge groups ``axis`` (r = 0), ``surface`` (the
        free top of the target, z = 0 beyond R_i), ``impactor_face`` (the impactor's free
        top and side), ``far`` (r = R_b and z = −Z_b).

        Examples
        --------
        >>> g = CraterGeometry(0.5, 1.0, 1.0, 1.0, 2.0, 2.0, 0.25, 0.5)
        >>> m = g.mesh()
        >>> len(m.cell_groups["impactor"]), len(m.cell_groups["fracture"])
        (8, 16)
        """
        r_lines, z_lines = self.grid_lines()
        box = rectangle(0.0, 0.0, 1, 1, x_coords=r_lines, y_coords=z_lines)
        centre = box.centroids()
        tol = 1e-9 * max(self.body_radius, self.body_depth)
        keep = (centre[:, 1] < 0.0) | (centre[:, 0] < self.impactor_radius)
        used = np.zeros(box.n_nodes, dtype=bool)
        used[box.cells[keep].ravel()] = True
        new_index = np.cumsum(used) - 1
        points = box.points[used]
        cells = new_index[box.cells[keep]]
        centre = centre[keep]
        edges = boundary_edges(Mesh(points, cells, "quad"), np.arange(len(cells)))
        a, b = points[edges[:, 0]], points[edges[:, 1]]

        def on(axis, value):
            return (np.abs(a[:, axis] - value) <= tol) & (np.abs(b[:, axis] - value) <= tol)

        top_of_target = on(1, 0.0) & (np.minimum(a[:, 0], b[:, 0]) >= self.impactor_radius - tol)
        axis = on(0, 0.0)
        far = on(0, self.body_radius) | on(1, -self.body_depth)
        impactor_face = ~axis & (np.minimum(a[:, 1], b[:, 1]) >= -tol) & ~top_of_target
        target = np.flatnonzero(centre[:, 1] < 0.0)
        fracture = target[(centre[target, 0] < self.fracture_radius) & (centre[target, 1] > -self.fracture_depth)]
        return Mesh(points, cells, "quad",
                    edge_groups={"axis": edges[axis], "surface": edges[top_of_target],
                                 "impactor_face": edges[impactor_face], "far": edges[far]},
                    cell_groups={"all": np.arange(len(cells)), "impactor": np.flatnonzero(centre[:, 1] > 0.0),
                                 "target": target, "fracture": fracture})


# ------------------------------------------------------------------ damage bookkeeping
def fragmented_cells(couples: CoupleSets, cells) -> np.ndarray:
    """Mask over ``cells``: live cells none of whose nodes shares a couple set with another live cell.

    Examples
    --------
    >>> from icrit.model.mesh import rectangle
    >>> sets = CoupleSets(*split_nodes(rectangle(2.0, 1.0, 2, 1)))
    >>> fragmented_cells(sets, [0, 1]).tolist()
    [False, False]
    >>> _ = sets.release(sets.sites(), "x")
    >>> fragmented_cells(sets, [0, 1]).tolist()
    [True, True]
    """
    mesh = couples.mesh
    cells = np.asarray(cells, dtype=np.int64)
    alive = couples.alive
    tie = couples.tie
    live_nodes = mesh.cells[alive].ravel()
    members = np.bincount(tie[live_nodes], minlength=mesh.n_nodes)
    alone = members[tie[mesh.cells[cells]]] == 1
    return alive[cells] & alone.all(axis=1)


def _extent(points: np.ndarray) -> tuple[float, float]:
    """(diameter 2 max r, depth max(−z)) of a set of (r, z) points, 0 for none."""
    if not len(points):
        return 0.0, 0.0
    return 2.0 * float(points[:, 0].max()), max(0.0, float(-points[:, 1].min()))


class CraterDamage(FractureRule):
    """Criterion (5) on the region that can fracture, with the damage map and the zone sizes.

    Wraps the :class:`~icrit.rules.element.ElementStressRule` of the run: every event passes
    through unchanged, and the sites (releases) and cells (kills, detections) where the
    criterion was met are remembered for :meth:`damage_map` and :meth:`zone_figures`.

    Parameters
    ----------
    rule : icrit.rules.element.ElementStressRule
        The criterion; it shares ``couples`` with the contact rule.
    couples : icrit.discrete.couples.CoupleSets
    cells : array of int
        The region that can fracture.
    cell_size : float
        h, to tell whether damage reached the region's boundary.
    region : (float, float)
        R_f and D_f of the region, m.
    """

    def __init__(self, rule: ElementStressRule, couples: CoupleSets, cells, cell_size: float, region: tuple):
        self.rule = rule
        self.couples = couples
        self.cells = np.asarray(cells, dtype=np.int64)
        self.changes_topology = rule.changes_topology
        self.cell_size = float(cell_size)
        self.region = tuple(float(v) for v in region)
        mesh = couples.mesh
        #: Site of every node before any release.
        self.initial_tie = couples.tie
        #: Initial sites where criterion (5) split the couple set.
        self.site_hit = np.zeros(mesh.n_nodes, dtype=bool)
        #: Cells the criterion killed or detected.
        self.cell_hit = np.zeros(mesh.n_cells, dtype=bool)
        self.first_time = math.nan
        self.last_time = math.nan
        #: (time, damaged diameter, damaged depth, fragmented diameter, fragmented depth) after every
        #: substep that changed the damage, in s and m.
        self.history: list[tuple] = []
        # The zone figures change only with events: kept until the next one (series read them every record).
        self._figures: dict | None = None
        self._volume: np.ndarray | None = None

    def alive_cells(self) -> np.ndarray:
        return self.rule.alive_cells()

    def couple_sets(self):
        return self.rule.couple_sets()

    def attach(self, backend, problem, dt):
        self.rule.attach(backend, problem, dt)

    def after_substep(self, backend, step):
        events = self.rule.after_substep(backend, step)
        for event in events:
            if event.kind == "release":
                self.site_hit[self.initial_tie[event.index]] = True
            elif event.index >= 0:
                self.cell_hit[event.index] = True
            if not math.isfinite(self.first_time) or event.time < self.first_time:
                self.first_time = event.time
            if not math.isfinite(self.last_time) or event.time > self.last_time:
                self.last_time = event.time
        if events:
            self._figures = None
            f = self.zone_figures()
            self.history.append((backend.time, f["damaged_diameter"], f["damaged_depth"], f["fragmented_diameter"],
                                 f["fragmented_depth"]))
        return events

    # ------------------------------------------------------------------ read-outs
    def damage_map(self) -> np.ndarray:
        """Per cell of the mesh: 0 intact (or outside the region), 1 damaged, 2 fragmented (int8)."""
        mesh = self.couples.mesh
        out = np.zeros(mesh.n_cells, dtype=np.int8)
        damaged = self.site_hit[self.initial_tie[mesh.cells[self.cells]]].any(axis=1) | self.cell_hit[self.cells]
        out[self.cells[damaged]] = 1
        out[self.cells[fragmented_cells(self.couples, self.cells)]] = 2
        return out

    def _damaged_points(self) -> np.ndarray:
        mesh = self.couples.mesh
        hit_cells = np.flatnonzero(self.cell_hit)
        return np.concatenate([mesh.points[np.flatnonzero(self.site_hit)],
                               mesh.points[mesh.cells[hit_cells]].reshape(-1, 2)])

    snapshot_fields = ("damage",)

    def snapshot_field(self, name: str):
        """The cell field ``"damage"`` (:meth:`damage_map`) for snapshots; ``None`` for other names."""
        return self.damage_map() if name == "damage" else None

    def zone_history(self) -> dict:
        """The zone sizes after every substep that changed them: arrays ``time``, ``damaged_diameter``,
        ``damaged_depth``, ``fragmented_diameter``, ``fragmented_depth`` (s, m)."""
        rows = np.array(self.history, dtype=float).reshape(-1, 5)
        keys = ("time", "damaged_diameter", "damaged_depth", "fragmented_diameter", "fragmented_depth")
        return {key: rows[:, i] for i, key in enumerate(keys)}

    def zone_figures(self) -> dict:
        """Sizes of the damaged and fragmentation zones (m), counts and 3D volumes (m³)."""
        if self._figures is None:
            self._figures = self._zone_figures()
        return dict(self._figures)

    def _zone_figures(self) -> dict:
        mesh = self.couples.mesh
        damaged_points = self._damaged_points()
        fragments = self.cells[fragmented_cells(self.couples, self.cells)]
        fragment_points = mesh.points[mesh.cells[fragments]].reshape(-1, 2)
        damaged_diameter, damaged_depth = _extent(damaged_points)
        fragmented_diameter, fragmented_depth = _extent(fragment_points)
        damage = self.damage_map()
        # Volume of revolution of each cell: 2π × area × r of its centroid (Pappus; exact for rectangles).
        if self._volume is None:
            self._volume = 2.0 * math.pi * mesh.cell_areas() * mesh.centroids()[:, 0]
        volume = self._volume
        radius, depth = self.region
        edge = 0.5 * self.cell_size
        reaches = bool(len(damaged_points) and (damaged_points[:, 0].max() >= radius - edge
                                                or damaged_points[:, 1].min() <= -depth + edge))
        return {"damaged_diameter": damaged_diameter, "damaged_depth": damaged_depth,
                "damaged_sites": int(np.count_nonzero(self.site_hit)),
                "damaged_cells": int(np.count_nonzero(damage >= 1)), "damaged_volume": float(volume[damage >= 1].sum()),
                "fragmented_diameter": fragmented_diameter, "fragmented_depth": fragmented_depth,
                "fragmented_cells": len(fragments), "fragmented_volume": float(volume[fragments].sum()),
                "damage_reaches_region_edge": reaches}

    # ------------------------------------------------------------------ rule protocol
    def series(self):
        out = dict(self.rule.series())
        figures = self.zone_figures()
        for key in ("damaged_diameter", "damaged_depth", "fragmented_diameter", "fragmented_depth",
                    "damaged_sites", "fragmented_cells"):
            out[f"crater/{key}"] = float(figures[key])
        return out

    def summary(self):
        out = dict(self.rule.summary())
        out.update(self.zone_figures())
        out["first_damage_time"] = self.first_time if math.isfinite(self.first_time) else None
        out["last_damage_time"] = self.last_time if math.isfinite(self.last_time) else None
        return out

    def state(self):
        # The zone history whole: a checkpoint restores a new rule, whose history starts empty.
        return {"rule": self.rule.state(), "site_hit": self.site_hit.copy(), "cell_hit": self.cell_hit.copy(),
                "times": (self.first_time, self.last_time), "history": list(self.history)}

    def set_state(self, state):
        self.rule.set_state(state["rule"])
        self.site_hit = state["site_hit"].copy()
        self.cell_hit = state["cell_hit"].copy()
        self.first_time, self.last_time = state["times"]
        self.history[:] = state["history"]
        self._figures = None


# ------------------------------------------------------------------ the case
def _impactor(data) -> tuple[Material, float, float, float]:
    """The impactor's material, radius, height and speed from ``[impactor]``, checked."""
    radius = get(data, "impactor.radius", float, low=0.0, low_open=True)
    height = get(data, "impactor.height", float, low=0.0, low_open=True)
    mass = get(data, "impactor.mass", float, low=0.0, low_open=True)
    speed = get(data, "impactor.speed", float, low=0.0, low_open=True)
    E = get(data, "impactor.E", float)
    nu = get(data, "impactor.nu", float)
    if not E > 0:
        raise InputError("impactor.E", E, "a Young's modulus > 0 Pa (the impactor region needs a material)")
    if not 0.0 <= nu < 0.5:
        raise InputError("impactor.nu", nu, "0 <= nu < 0.5 (the impactor region needs a material)")
    standoff = get(data, "impactor.standoff", float)
    if standoff < 0:
        raise InputError("impactor.standoff", standoff, "0 m: the impactor overlaps the target by "
                         f"{-standoff:g} m (its face must touch the surface z = 0 at t = 0)")
    if standoff > 0:
        raise InputError("impactor.standoff", standoff, "0 m: the impactor must touch the target at t = 0 (it is "
                         "tied to it through the interface couple sets; a gap would need a contact algorithm)")
    return impactor_material(mass, radius, height, E, nu), radius, height, speed


def _target(data) -> Material:
    name = get(data, "material.name", str)
    if not name.strip():
        raise InputError("material.name", name, "a library material for the target (the half-space and its "
                         "region that can fracture need one), e.g. 'basalt'")
    return material_from(data)


def _cell_size(data, material) -> float:
    """h from ``mesh.cell_size`` (0: d), warned about beyond 10 % of d and refused beyond 2x."""
    h = get(data, "mesh.cell_size", float, low=0.0)
    if h == 0.0:
        return material.d
    ratio = h / material.d
    if ratio > REGION_CELL_REFUSE or ratio < 1.0 / REGION_CELL_REFUSE:
        raise InputError("mesh.cell_size", h, f"a cell size within a factor {REGION_CELL_REFUSE:g} of d = "
                         f"{material.d:.6g} m (criterion (5) needs cells of size d; 0 = d)")
    return h


def _check_region_cells(mesh: Mesh, cells: np.ndarray, d: float) -> dict:
    """Sizes of the region's cells against d (:func:`icrit.model.mesh.region_cell_sizes`): warned
    about beyond 10 %, refused beyond 2x. Returns the figures ``cell_size_min``, ``cell_size_max``,
    ``cell_size_deviation``."""
    figures = region_cell_sizes(mesh, cells, d, "mesh.cell_size")
    for text in figures.pop("warnings"):
        warnings.warn(text, stacklevel=3)
    return figures


def _paper_comparison(history: dict) -> dict:
    """When the zones first reached the paper's sizes, and the other size at that instant.

    The zones grow as long as the run lasts (their front follows the compression wave), so
    the shape is compared where one size matches: e.g. ``damaged_depth_at_paper_diameter`` is
    the depth of the damaged zone when it first is as wide as the paper's.
    """
    out = {}
    t = history["time"]
    for zone, diameter, depth in (("damaged", PAPER["damaged_diameter"], PAPER["damaged_depth"]),
                                  ("fragmented", PAPER["fragmented_diameter"][0], PAPER["fragmented_depth"])):
        widths, depths = history[f"{zone}_diameter"], history[f"{zone}_depth"]
        wide = np.flatnonzero(widths >= diameter)
        deep = np.flatnonzero(depths >= depth)
        out[f"{zone}_time_at_paper_diameter"] = float(t[wide[0]]) if wide.size else None
        out[f"{zone}_depth_at_paper_diameter"] = float(depths[wide[0]]) if wide.size else None
        out[f"{zone}_time_at_paper_depth"] = float(t[deep[0]]) if deep.size else None
        out[f"{zone}_diameter_at_paper_depth"] = float(widths[deep[0]]) if deep.size else None
    return out


def _far_field(data, r_i, r_f, d_f, h, coarse, c_t, t_end) -> tuple[float, float, float]:
    """Radius and depth of the truncated half-space (0: sized for (1 + margin) t_end) and the time
    the first reflection enters the region; a body too small for the region or the run is refused."""
    margin = get(data, "body.margin", float, low=0.0)
    r_b = get(data, "body.radius", float, low=0.0)
    z_b = get(data, "body.depth", float, low=0.0)
    travel = (1.0 + margin) * c_t * t_end
    if r_b == 0.0:
        r_b = max(0.5 * (travel + r_i + r_f), r_f + 2 * coarse)
    if z_b == 0.0:
        z_b = max(0.5 * (travel + d_f), d_f + 2 * coarse)
    for key, size, inner in (("body.radius", r_b, r_f), ("body.depth", z_b, d_f)):
        if size < inner + h:
            raise InputError(key, size, f"a size > the region that can fracture ({inner:g} m) by a cell: cells of "
                             "the region outside the body would have no material")
    t_reflect = reflection_time(r_b, z_b, r_f, d_f, r_i, c_t)
    if t_reflect < t_end:
        raise InputError("time.end", t_end, f"an end time <= {t_reflect:.6g} s, when the first wave reflected by "
                         f"the far field (body {r_b:g} x {z_b:g} m) enters the region that can fracture; or a "
                         "larger body (0 = sized automatically)")
    return r_b, z_b, t_reflect


@register_model("normal-impact")
def normal_impact(case):
    data = case.data
    target = _target(data)
    impactor, r_i, height, speed = _impactor(data)
    h = _cell_size(data, target)
    r_f = get(data, "mesh.fracture_radius", float, low=0.0, low_open=True)
    d_f = get(data, "mesh.fracture_depth", float, low=0.0, low_open=True)
    if r_f < r_i + h * (1 - 1e-9):
        raise InputError("mesh.fracture_radius", r_f, f"a radius >= impactor.radius + one cell = {r_i + h:.6g} m "
                         "(the whole contact must lie on split nodes)")
    if d_f < 2 * h * (1 - 1e-9):
        raise InputError("mesh.fracture_depth", d_f, f"a depth >= two cells = {2 * h:.6g} m")
    coarse = get(data, "mesh.coarse_size", float, low=0.0, low_open=True)
    growth = get(data, "mesh.growth", float, low=1.0, low_open=True)
    t_end = get(data, "time.end", float, low=0.0, low_open=True)
    c_t = target.c_d(ANALYSIS)
    r_b, z_b, t_reflect = _far_field(data, r_i, r_f, d_f, h, coarse, c_t, t_end)
    fields = tuple(get(data, "output.fields", list))
    for name in fields:
        if name not in SNAPSHOT_FIELDS:
            raise InputError("output.fields", name, "snapshot fields among " + ", ".join(SNAPSHOT_FIELDS))

    geometry = CraterGeometry(r_i, height, r_f, d_f, r_b, z_b, h, coarse, growth)
    base = geometry.mesh()
    impactor_cells = base.cell_groups["impactor"]
    target_cells = base.cell_groups["target"]
    fracture_cells = base.cell_groups["fracture"]
    material_of_cell = np.full(base.n_cells, -1, dtype=np.int64)
    material_of_cell[target_cells] = 0
    material_of_cell[impactor_cells] = 1
    if np.any(material_of_cell < 0):
        bad = int(np.flatnonzero(material_of_cell < 0)[0])
        raise InputError("mesh", f"cell {bad} at {base.centroids()[bad].tolist()} in no body",
                         "every cell in the impactor or the target (a region without material)")
    cell_figures = _check_region_cells(base, fracture_cells, target.d)
    mesh, tie = split_nodes(base, cells=fracture_cells)
    couples = CoupleSets(mesh, tie)
    loads = (InitialVelocity((0.0, -speed), group="impactor"), Symmetry("axis", 0))
    problem = Problem(mesh, (target, impactor), ANALYSIS, loads, material_of_cell=material_of_cell,
                      tie=couples.tie,
                      description=f"cylinder {2 * r_i:g} x {height:g} m, {get(data, 'impactor.mass', float):g} kg at "
                                  f"{speed:g} m/s onto {target.name}, axisymmetric, h = {h:.4g} m")
    interface = sites_between(couples, impactor_cells, target_cells)
    contact = UnilateralContactRule(couples, interface, "y")

    action = get(data, "criterion.action", str, choices=("ties", "none"))
    hoop = get(data, "criterion.hoop", str, choices=("off", "erode"))
    directions, rule_action = ("x", "y"), action
    if hoop == "erode":
        directions = ("x", "y", "t")
        if action == "ties":
            # Hoop tension opens radial planes, which a 2D couple set cannot: the cell is eroded.
            rule_action = {"x": "ties", "y": "ties", "t": "erode"}
    criterion = ElementStressRule(directions=directions, action=rule_action, cells=fracture_cells,
                                  couples=couples, track_peak=True, max_blocks=optional(data, "numerics.max_blocks"))
    damage = CraterDamage(criterion, couples, fracture_cells, h, (r_f, d_f))

    masses = node_masses(problem)
    impactor_nodes = np.unique(mesh.cells[impactor_cells])
    impactor_mass = float(masses[impactor_nodes].sum())
    total_mass_3d = 2.0 * math.pi * impactor_mass
    initial_momentum = -total_mass_3d * speed
    axis_row = int(np.argmin(mesh.points[contact.sites, 0]))
    p_closed = impedance_match_pressure(impactor, target, speed)
    t_edge = one_d_phase_end(impactor, target, r_i, height)
    record = {"impactor_velocity": {}, "momentum": {}, "axis_pressure": {}, "energy_error": {}}
    supply = {}

    def impactor_velocity(backend):
        v = backend.nodal_field("velocity")[impactor_nodes, 1]
        value = float(masses[impactor_nodes] @ v) / impactor_mass
        record["impactor_velocity"][backend.time] = value
        return value

    def momentum(backend):
        value = 2.0 * math.pi * float(masses @ backend.nodal_field("velocity")[:, 1])
        record["momentum"][backend.time] = value
        return value

    def axis_pressure(backend):
        value = -float(contact.normal_stress(backend.nodal_field("displacement"))[axis_row])
        record["axis_pressure"][backend.time] = value
        return value

    def energy_error(backend):
        # icrit.results.files.energy_balance_error (on the conserved energy), the supply being that at t = 0.
        import dataclasses

        from icrit.discrete.energy import energy_balance_error, initial_energy

        e = dataclasses.asdict(backend.energies())
        if "initial" not in supply:
            supply["initial"] = initial_energy(e)
            supply["kinetic"] = e["kinetic"]
        value = float(energy_balance_error(e, supply["initial"]))
        value = value if math.isfinite(value) else 0.0          # nothing in play yet
        record["energy_error"][backend.time] = value
        return value

    def post(summary):
        out = {"impactor_speed": speed, "impactor_radius": r_i, "impactor_height": height,
               "impactor_density": impactor.rho, "impactor_E": impactor.E, "impactor_nu": impactor.nu,
               "impactor_mass_of_mesh": total_mass_3d, "impactor_wave_speed": impactor.c_d(ANALYSIS),
               "target_wave_speed": c_t, "impedance_impactor": impedance(impactor),
               "impedance_target": impedance(target), "d": target.d, "cell_size": h, **cell_figures,
               "n_cells": mesh.n_cells, "n_cells_fracture": len(fracture_cells),
               "n_cells_impactor": len(impactor_cells), "n_nodes": mesh.n_nodes,
               "fracture_radius": r_f, "fracture_depth": d_f, "body_radius": r_b, "body_depth": z_b,
               "reflection_time": t_reflect, "end_time": t_end,
               "closed_form_contact_pressure": p_closed, "one_d_phase_end": t_edge,
               "paper_damaged_diameter": PAPER["damaged_diameter"], "paper_damaged_depth": PAPER["damaged_depth"],
               "paper_fragmented_diameter": list(PAPER["fragmented_diameter"]),
               "paper_fragmented_depth": PAPER["fragmented_depth"]}
        # The 1D phase, its first quarter left out: the front rings about p (dispersion of the
        # velocity jump at t = 0) and the mean over several periods of that ringing is what compares.
        pressure = record["axis_pressure"]
        early = [p for t, p in pressure.items() if 0.25 * t_edge <= t <= t_edge]
        if early:
            mean = float(np.mean(early))
            out.update(axis_pressure_1d=mean, relative_error_contact_pressure=abs(mean - p_closed) / p_closed)
        p = np.array(list(record["momentum"].values()))
        if p.size:
            out["momentum_relative_drift"] = float(np.max(np.abs(p - initial_momentum)) / abs(initial_momentum))
        v = record["impactor_velocity"]
        if v:
            out["impactor_velocity_initial"] = v[min(v)]
            out["impactor_velocity_final"] = v[max(v)]
        if supply:
            ideal = 0.5 * total_mass_3d * speed**2
            out["initial_energy_J"] = 2.0 * math.pi * supply["kinetic"]
            # Tying the interface nodes at t = 0 merges their masses (momentum kept, energy not).
            out["interface_merge_energy_fraction"] = 1.0 - 2.0 * math.pi * supply["initial"] / ideal
        out.update(_paper_comparison(damage.zone_history()))
        return out

    dt = user_dt(data)
    snapshots = get(data, "output.snapshots", int, low=0)
    return Setup(problem=problem, rules=[contact, damage], t_end=t_end, dt=dt,
                 safety=get(data, "time.safety", float, low=0.1, high=1.0),
                 record_every=get(data, "output.record_every", int, low=0),
                 probes={"impactor_velocity": impactor_velocity, "momentum": momentum,
                         "axis_pressure": axis_pressure, "energy_error": energy_error}, post=post,
                 probe_state={"record": record, "supply": supply},      # what the probes kept, for checkpoints
                 snapshot_times=tuple(np.linspace(0.0, t_end, snapshots + 1)) if snapshots else (),
                 snapshot_fields=fields)
