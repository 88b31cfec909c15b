"""The study ``crater``: normal impact of a cylinder on a half-space, the SMART-1 crater (case ``smart1-crater``).

The physics is a problem description (``cases/smart1-crater.toml``, seed paper section 9).
Axisymmetric (x = r, y = z): the generator ``half-space-and-impactor``
(:mod:`icrit.model.mesh_generators.half_space_and_impactor`) makes a cylinder of radius R_i and
height H (the group ``impactor``) standing on the surface z = 0 of a half-space (``target``)
truncated at r = R_b, z = −Z_b, its outer faces free; the impactor moves at V in −z at t = 0
(``loads.impact``, an initial velocity [0, −V]); the axis holds u_r = 0 (``supports.axis``).

The region that can fracture, r < R_f, −D_f < z < 0 (the group ``fracture``), holds square
cells of size h ≈ d with nodes of their own tied into couple sets (a ``split-node`` entry);
outside it the grid grows from h to ``mesh.coarse_size``. The impactor is meshed with the same
grid lines. It touches the target at t = 0 through the interface couple sets (an impactor node
and the target's copies at z = 0, r <= R_i), which the ``interface`` entry
(:class:`~icrit.rules.interface.UnilateralContactRule`, run before the criterion) opens as soon
as the normal stress across them turns tensile after having been compressive: contact without
adhesion, exact for bodies that touch at t = 0 and do not touch again (no contact algorithm).
The target fractures by criterion (5) (:class:`~icrit.rules.element.ElementStressRule`) on σrr
and σzz (directions x, y; couple sets split as in Fig. 8 of the paper). With the hoop stress
among the directions (``t``, action ``erode``) σθθ is checked as well and kills the cell: hoop
tension opens radial planes, which a couple set of the (r, z) mesh cannot.

What the study adds:

- ``study.impactor_mass`` > 0 sets the impactor's density ρ_i = m / (π R_i² H)
  (``materials.impactor.rho``, left at 0 in the file); its E and ν are the case's choice;
- ``mesh.cell_size = 0``: d / ``mesh.cells_per_d`` of the target (refused beyond a factor 2 of it);
- ``mesh.body_radius`` / ``mesh.body_depth`` = 0: the far field sized so that no reflection
  enters the region before (1 + ``study.margin``) ``time.end`` (*Far field*); a body whose
  reflection comes back before ``time.end`` is refused;
- ``time.dt_max = 0``: the target's τ / ``time.resolution`` (the impactor never fractures: its
  nominal τ does not cap the substep);
- the probes ``impactor_velocity`` (mass-weighted mean v_z of the impactor, m/s, negative
  downwards), ``momentum`` (total z momentum of the 3D bodies, N s), ``axis_pressure`` (Pa) and
  ``energy_error`` (relative balance error, as :func:`icrit.results.files.energy_balance_error`);
- the damage map and the zone sizes (:class:`CraterDamage`, an observer of the criterion):
  series ``crater/*``, the snapshot field ``damage``, the zone figures and the shape where one
  size matches the paper's;
- the figures: the closed-form contact pressure and its error, the momentum drift, the energy
  merged at t = 0, the far-field timing, the paper's zones.

Impactor
    The paper gives its size (1 m diameter, 1 m high), mass (366 kg) and speed (2000 m/s) only.
    Its elastic constants are a choice of the case, its density follows from the mass. It never
    fractures: its strength constants only complete its material.

Closed form (early contact pressure)
    Until relief waves from the edge of the contact reach the axis, the material there is in
    uniaxial strain: a plane compression wave runs into each body and the interface pressure is
    the impedance match

        p = Z_i Z_t V / (Z_i + Z_t),   Z = ρ c_d,  c_d = sqrt((λ + 2μ)/ρ).

    The relief from the impactor's free side reaches the axis at R_i / c_d,i, that from the edge
    of the contact through the target at R_i / c_d,t, the one reflected by the impactor's free
    top at 2H / c_d,i; the earliest ends the 1D phase (:func:`one_d_phase_end`). The probe
    ``axis_pressure`` is the contact pressure of the axis set (−σzz averaged over the impactor
    and target cells around it, the multiplier of the tie); the summary compares its mean over
    the last three quarters of the 1D phase with p (the discrete front rings about p by a
    decaying ±10 %, the dispersion of the velocity jump at t = 0).

Far field
    The outer faces are traction-free. A wave leaving the contact (r <= R_i, z = 0) needs at
    least R_b − R_i to reach r = R_b and R_b − R_f more to come back into the region
    (r <= R_f); downwards Z_b and Z_b − D_f. No reflection enters the region before

        t_refl = min(2 R_b − R_i − R_f, 2 Z_b − D_f) / c_d,t

    (:func:`reflection_time`).

Damage map and zone sizes
    A site is *damaged* when criterion (5) split its couple set (events of kind ``"release"``,
    form ``"5"``); a cell, when the criterion killed it (hoop erosion) or detected it (action
    ``off``). These are the nodes of the paper's Fig. 9. The opening of the contact interface
    is not damage. The damaged zone's diameter is 2 max r and its depth max(−z) over the
    damaged sites and the nodes of damaged cells.

    A cell is *fragmented* when it is cut free from every other cell: none of its nodes is still
    in a couple set with a node of another live cell (every corner set was released in the
    directions that part it from all its neighbours: both inside the body, one on the surface
    or the axis). Such a cell is a free body of size d, a fragment, whatever happens around it;
    cracks on some of its sides only are damage, not fragmentation. The fragmentation zone's
    diameter and depth are taken over the nodes of the fragmented cells.
    :meth:`CraterDamage.damage_map` gives the map per cell (0 intact, 1 damaged, 2 fragmented).

    The zones do not stop within the run: in this linear-elastic model the compression pulse
    stays far above σc over tens of metres (the window of an intact body still holds 15–20 σc
    at 5 m), and the damage front follows the wave at 0.9–1.0 c_d, some 0.6 m behind it. The
    summary therefore also gives the shape where one size matches the paper's
    (``*_depth_at_paper_diameter``, ``*_diameter_at_paper_depth`` and their times).

Energy at t = 0
    The interface sets tie impactor and target nodes that start at V and at rest: their velocity
    is the mass-weighted mean, which keeps the momentum and loses ½ m_i m_t V² / (m_i + m_t) per
    set (``interface_merge_energy_fraction``, 2 % of ½ M V² for the default mesh). From there
    the balance holds to round-off.
"""

from __future__ import annotations

import copy
import math
from typing import TypedDict

import numpy as np

from icrit.discrete.couples import CoupleSets
from icrit.discrete.fem import node_masses
from icrit.errors import InputError
from icrit.model.description import Key
from icrit.model.materials import Material
from icrit.model.mesh import REGION_CELL_REFUSE, Mesh, region_cell_sizes
from icrit.model.mesh_generators.half_space_and_impactor import NAME as GENERATOR
from icrit.model.mesh_generators.half_space_and_impactor import check_sizes
from icrit.rules.element import ElementStressRule
from icrit.rules.interface import UnilateralContactRule
from icrit.rules.observer import RuleObserver
from icrit.setups.studies import Built, Study, Watch, entry_of, register_study

#: The study's name (``[case] study``).
STUDY = "crater"

#: The idealisation: x = r >= 0, y = z; masses, momenta and energies of the backend are per radian.
ANALYSIS = "axisymmetric"

#: The entries the study reads: the interface between the bodies and the impactor's initial velocity.
INTERFACE = "interface"
IMPACT = "impact"


class PaperZones(TypedDict):
    """Sizes of the zones (m); the fragmented diameter is the range the paper gives."""

    damaged_diameter: float
    damaged_depth: float
    fragmented_diameter: tuple[float, float]
    fragmented_depth: float


#: The seed paper's result (section 9, Fig. 9), in m: damaged zone, complete fragmentation.
PAPER: PaperZones = {"damaged_diameter": 10.0, "damaged_depth": 3.0, "fragmented_diameter": (7.0, 10.0),
         "fragmented_depth": 3.0}


# ------------------------------------------------------------------ closed forms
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


def balance_error(backend, supply: dict) -> float:
    """:func:`icrit.results.files.energy_balance_error` of the backend now (on the conserved energy),
    the supply being that at t = 0: ``supply`` keeps the initial and kinetic energies of the first
    call; 0 while nothing is in play."""
    import dataclasses

    from icrit.discrete.energy import energy_balance_error, initial_energy

    e = dataclasses.asdict(backend.energies())
    if "initial" not in supply:
        supply["initial"] = initial_energy(e)
        supply["kinetic"] = e["kinetic"]
    value = float(energy_balance_error(e, supply["initial"]))
    return value if math.isfinite(value) else 0.0


# ------------------------------------------------------------------ damage bookkeeping
def fragmented_cells(couples: CoupleSets, cells) -> np.ndarray:
    """Mask over ``cells``: live cells none of whose nodes shares a couple set with another live cell.

    Examples
    --------
    >>> from icrit.model.mesh import rectangle
    >>> from icrit.model.meshing import split_nodes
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
    # np.take: the same gathers as fancy indexing, several times faster on rows of a large mesh.
    live_nodes = np.take(mesh.cells, np.flatnonzero(alive), axis=0).ravel()
    members = np.bincount(np.take(tie, live_nodes), minlength=mesh.n_nodes)
    alone = np.take(members, np.take(tie, np.take(mesh.cells, cells, axis=0))) == 1
    return alive[cells] & alone.all(axis=1)


def _extent(points: np.ndarray) -> tuple[float, float]:
    """(diameter 2 max r, depth max(−z)) of a set of (r, z) points, 0 for none."""
    if not len(points):
        return 0.0, 0.0
    return 2.0 * float(points[:, 0].max()), max(0.0, float(-points[:, 1].min()))




class CraterDamage(RuleObserver):
    """Watches criterion (5) on the region that can fracture: the damage map and the zone sizes.

    Every event of the :class:`~icrit.rules.element.ElementStressRule` passes through unchanged;
    the sites (releases) and cells (kills, detections) where the criterion was met are remembered
    for :meth:`damage_map` and :meth:`zone_figures`.

    Parameters
    ----------
    rule : icrit.rules.element.ElementStressRule
        The criterion; it shares ``couples`` with the interface rule.
    couples : icrit.discrete.couples.CoupleSets
    cells : array of int
        The region that can fracture.
    cell_size : float
        h, to tell whether damage reached the region's boundary.
    region : (float, float)
        R_f and D_f of the region, m.
    """

    #: The zone sizes of the history rows and the series (after the time), in m.
    MEASURES: tuple = ("damaged_diameter", "damaged_depth", "fragmented_diameter", "fragmented_depth")

    def __init__(self, rule: ElementStressRule, couples: CoupleSets, cells, cell_size: float, region: tuple):
        super().__init__(rule)
        self.snapshot_fields = tuple(dict.fromkeys((*self.snapshot_fields, "damage")))
        self.couples = couples
        self.cells = np.asarray(cells, dtype=np.int64)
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
        self._sizes: dict | None = None
        self._zone_parts: tuple = ()
        self._volume: np.ndarray | None = None
        self._cell_sites: np.ndarray | None = None

    def observe(self, events, backend, step):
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
            self._sizes = None
            sizes = self.zone_sizes()
            self.history.append((backend.time, *(sizes[key] for key in self.MEASURES)))

    # ------------------------------------------------------------------ read-outs
    def damage_map(self) -> np.ndarray:
        """Per cell of the mesh: 0 intact (or outside the region), 1 damaged, 2 fragmented (int8)."""
        mesh = self.couples.mesh
        out = np.zeros(mesh.n_cells, dtype=np.int8)
        if self._cell_sites is None:          # the initial site of every node of the region's cells
            self._cell_sites = np.take(self.initial_tie, np.take(mesh.cells, self.cells, axis=0))
        damaged = np.take(self.site_hit, self._cell_sites).any(axis=1) | self.cell_hit[self.cells]
        out[self.cells[damaged]] = 1
        out[self.cells[fragmented_cells(self.couples, self.cells)]] = 2
        return out

    def _damaged_points(self) -> np.ndarray:
        mesh = self.couples.mesh
        hit_cells = np.flatnonzero(self.cell_hit)
        return np.concatenate([mesh.points[np.flatnonzero(self.site_hit)],
                               mesh.points[mesh.cells[hit_cells]].reshape(-1, mesh.points.shape[1])])

    def own_snapshot_field(self, name: str):
        """The cell field ``"damage"`` (:meth:`damage_map`) for snapshots; ``None`` for other names."""
        return self.damage_map() if name == "damage" else None

    def zone_history(self) -> dict:
        """The zone sizes after every substep that changed them: arrays ``time`` and :attr:`MEASURES`
        (``damaged_diameter``, ``damaged_depth``, ``fragmented_diameter``, ``fragmented_depth``; s, m)."""
        keys = ("time",) + self.MEASURES
        rows = np.array(self.history, dtype=float).reshape(-1, len(keys))
        return {key: rows[:, i] for i, key in enumerate(keys)}

    def zone_sizes(self) -> dict:
        """What the zone history and the series read after every substep with events: the zones'
        diameters and depths (m), the damaged sites and the fragmented cells (counts), without the
        damage map and volumes of :meth:`zone_figures`."""
        if self._sizes is None:
            mesh = self.couples.mesh
            damaged_points = self._damaged_points()
            fragments = self.cells[fragmented_cells(self.couples, self.cells)]
            fragment_points = mesh.points[mesh.cells[fragments]].reshape(-1, 2)
            damaged_diameter, damaged_depth = _extent(damaged_points)
            fragmented_diameter, fragmented_depth = _extent(fragment_points)
            self._sizes = {"damaged_diameter": damaged_diameter, "damaged_depth": damaged_depth,
                           "damaged_sites": int(np.count_nonzero(self.site_hit)),
                           "fragmented_diameter": fragmented_diameter, "fragmented_depth": fragmented_depth,
                           "fragmented_cells": len(fragments)}
            # Kept for zone_figures, which adds the counts and volumes of the same zones.
            self._zone_parts = (damaged_points, fragments)
        return dict(self._sizes)

    def zone_figures(self) -> dict:
        """Sizes of the damaged and fragmentation zones (m), counts and 3D volumes (m³)."""
        if self._figures is None:
            self._figures = self._zone_figures()
        return dict(self._figures)

    def _zone_figures(self) -> dict:
        mesh = self.couples.mesh
        sizes = self.zone_sizes()
        damaged_points, fragments = self._zone_parts
        damaged_diameter, damaged_depth = sizes["damaged_diameter"], sizes["damaged_depth"]
        fragmented_diameter, fragmented_depth = sizes["fragmented_diameter"], sizes["fragmented_depth"]
        damage = self.damage_map()
        # Volume of revolution of each cell: 2π × area × r of its centroid (Pappus, exact for any cell).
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

    # ------------------------------------------------------------------ the observer's own outputs
    def own_series(self):
        figures = self.zone_sizes()
        return {f"crater/{key}": float(figures[key]) for key in self.MEASURES + ("damaged_sites", "fragmented_cells")}

    def own_summary(self):
        out = self.zone_figures()
        out["first_damage_time"] = self.first_time if math.isfinite(self.first_time) else None
        out["last_damage_time"] = self.last_time if math.isfinite(self.last_time) else None
        out.update(_paper_comparison(self.zone_history()))
        return out

    def own_state(self):
        # The zone history whole: a checkpoint restores a new observer, whose history starts empty.
        return {"site_hit": self.site_hit.copy(), "cell_hit": self.cell_hit.copy(),
                "times": (self.first_time, self.last_time), "history": list(self.history)}

    def set_own_state(self, state):
        self.site_hit = state["site_hit"].copy()
        self.cell_hit = state["cell_hit"].copy()
        self.first_time, self.last_time = state["times"]
        self.history[:] = state["history"]
        self._figures = None
        self._sizes = None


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


# ------------------------------------------------------------------ the study
def entry_on(data: dict, group: str, study: str = STUDY) -> str:
    """The name of the ``[materials.NAME]`` entry on the cell group ``group`` (refused naming ``study``)."""
    for name, table in data["materials"].items():
        if group in table["groups"]:
            return name
    raise InputError("materials", sorted(data["materials"]), f"a [materials.NAME] entry with groups = [{group!r}]: "
                     f"the study {study!r} reads the material of the {group}")


def _bodies(data: dict, materials: dict) -> tuple[Material, Material]:
    """The target's and the impactor's materials (the entries on the groups ``target`` and ``impactor``)."""
    return materials[entry_on(data, "target")], materials[entry_on(data, "impactor")]


def impact_speed(data: dict) -> float:
    """V of the impactor's initial velocity ``loads.impact`` = [0, −V] (V > 0)."""
    entry = entry_of(data, "loads", IMPACT, "initial_velocity", STUDY)
    value = entry["value"]
    if entry["gradient"] or len(value) != 2 or value[0] != 0.0 or not value[1] < 0.0:
        raise InputError(f"loads.{IMPACT}.value", value, "a uniform velocity [0, -V] with V > 0 m/s (the impactor "
                         "moves along -z onto the surface)")
    return -float(value[1])


def _far_field(mesh: dict, margin: float, c_t: float, t_end: float) -> float:
    """``mesh.body_radius`` / ``mesh.body_depth`` filled in where 0 (reflections back after
    (1 + margin) t_end), the sizes checked; returns the time the first reflection enters the
    region, refused when it comes before ``t_end``."""
    r_i, r_f, d_f, coarse = mesh["impactor_radius"], mesh["fracture_radius"], mesh["fracture_depth"], \
        mesh["coarse_size"]
    travel = (1.0 + margin) * c_t * t_end
    if mesh["body_radius"] == 0.0:
        mesh["body_radius"] = max(0.5 * (travel + r_i + r_f), r_f + 2 * coarse)
    if mesh["body_depth"] == 0.0:
        mesh["body_depth"] = max(0.5 * (travel + d_f), d_f + 2 * coarse)
    check_sizes(mesh, mesh["cell_size"])
    r_b, z_b = mesh["body_radius"], mesh["body_depth"]
    t_reflect = reflection_time(r_b, z_b, r_f, d_f, r_i, c_t)
    if t_reflect < t_end:
        raise InputError("time.end", t_end, f"an end time <= {t_reflect:.6g} s, when the first wave reflected by "
                         f"the far field (body {r_b:g} x {z_b:g} m) enters the region that can fracture; or a "
                         "larger body (mesh.body_radius, mesh.body_depth; 0 = sized automatically)")
    return t_reflect


def _prepare(data: dict, materials: dict) -> dict:
    if data["body"]["analysis"] != ANALYSIS:
        raise InputError("body.analysis", data["body"]["analysis"], f"{ANALYSIS!r} (the study {STUDY!r} is of a "
                         "cylinder on a half-space, a body of revolution)")
    if data["mesh"]["generator"] != GENERATOR:
        raise InputError("mesh.generator", data["mesh"]["generator"] or data["mesh"]["file"], f"{GENERATOR!r} (the "
                         f"study {STUDY!r} reads its sizes)")
    entry_of(data, "fracture", INTERFACE, "interface", STUDY)
    impact_speed(data)
    target_entry, impactor_entry = entry_on(data, "target"), entry_on(data, "impactor")
    if target_entry not in materials:
        raise InputError(f"materials.{target_entry}", "incomplete", "a library material for the target (name = ...; "
                         "the half-space and its region that can fracture need one) or all six constants")
    target = materials[target_entry]
    out = copy.deepcopy(data)
    mesh, study, time = out["mesh"], out["study"], out["time"]
    size = target.d / mesh["cells_per_d"]
    if mesh["cell_size"] == 0.0:
        mesh["cell_size"] = size
    else:
        ratio = mesh["cell_size"] / size
        if ratio > REGION_CELL_REFUSE or ratio < 1.0 / REGION_CELL_REFUSE:
            raise InputError("mesh.cell_size", mesh["cell_size"], f"a cell size within a factor {REGION_CELL_REFUSE:g} "
                             f"of d / cells_per_d = {size:.6g} m (criterion (5) needs cells of size d; 0 = that size)")
    mass = study["impactor_mass"]
    if mass > 0:
        if out["materials"][impactor_entry]["rho"] != 0.0:
            raise InputError("study.impactor_mass", mass, f"0 when materials.{impactor_entry}.rho is given (the mass "
                             "sets the density)")
        out["materials"][impactor_entry]["rho"] = mass / (math.pi * mesh["impactor_radius"] ** 2
                                                           * mesh["impactor_height"])
    if time["end"] == 0.0:
        raise InputError("time.end", 0.0, f"an end time > 0 s (the study {STUDY!r} does not derive it)")
    _far_field(mesh, study["margin"], target.c_d(ANALYSIS), time["end"])
    if time["dt_max"] == 0.0 and time["resolution"]:
        # Only the target fractures: its incubation time sets the accuracy cap, not the impactor's nominal one.
        time["dt_max"] = target.tau / time["resolution"]
    return out


def _watch(data: dict, materials: dict, built: Built) -> Watch:
    target = _bodies(data, materials)[0]
    spec = data["mesh"]
    problem = built.problem
    mesh = problem.mesh
    assert isinstance(mesh, Mesh)          # a plane set-up: its problem has a 2D mesh
    contact = next((rule for rule in built.rules if isinstance(rule, UnilateralContactRule)
                    and rule.name == INTERFACE), None)
    criteria = [rule for rule in built.rules if isinstance(rule, ElementStressRule)]
    couples = built.couples
    if contact is None or couples is None or len(criteria) != 1 or criteria[0].cells_arg is None:
        raise InputError("fracture", sorted(data["fracture"]), f"an interface entry [fracture.{INTERFACE}] and one "
                         f"split-node region on the target: the study {STUDY!r} reads both")
    criterion = criteria[0]
    cells = np.asarray(criterion.cells_arg, dtype=np.int64)
    damage = CraterDamage(criterion, couples, cells, spec["cell_size"],
                          (spec["fracture_radius"], spec["fracture_depth"]))
    impactor_cells = mesh.cell_groups["impactor"]
    masses = node_masses(problem)
    impactor_nodes = np.unique(mesh.cells[impactor_cells])
    impactor_mass = float(masses[impactor_nodes].sum())
    sizes = region_cell_sizes(mesh, cells, target.d, "mesh.cell_size", cells_per_d=spec["cells_per_d"])
    sizes.pop("warnings")                   # the description's check warned already
    record: dict = {"impactor_velocity": {}, "momentum": {}, "axis_pressure": {}, "energy_error": {}, "supply": {},
                    "mesh": {"impactor_mass_of_mesh": 2.0 * math.pi * impactor_mass, "n_cells": mesh.n_cells,
                             "n_cells_fracture": len(cells), "n_cells_impactor": len(impactor_cells),
                             "n_nodes": mesh.n_nodes, **sizes}}
    axis_row = int(np.argmin(mesh.points[contact.sites, 0]))
    supply = record["supply"]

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
        value = balance_error(backend, supply)
        record["energy_error"][backend.time] = value
        return value

    rules = tuple(damage if rule is criterion else rule for rule in built.rules)
    return Watch(probes={"impactor_velocity": impactor_velocity, "momentum": momentum, "axis_pressure": axis_pressure,
                         "energy_error": energy_error}, record=record, rules=rules)


def _figures(summary: dict, data: dict, materials: dict, record: dict) -> dict:
    target, impactor = _bodies(data, materials)
    speed = impact_speed(data)
    spec, t_end = data["mesh"], data["time"]["end"]
    r_i, height = spec["impactor_radius"], spec["impactor_height"]
    c_t = target.c_d(ANALYSIS)
    p_closed = impedance_match_pressure(impactor, target, speed)
    t_edge = one_d_phase_end(impactor, target, r_i, height)
    fixed = record["mesh"]
    total_mass_3d = fixed["impactor_mass_of_mesh"]
    out = {"impactor_speed": speed, "impactor_radius": r_i, "impactor_height": height,
           "impactor_density": impactor.rho, "impactor_E": impactor.E, "impactor_nu": impactor.nu,
           "impactor_mass_of_mesh": total_mass_3d, "impactor_wave_speed": impactor.c_d(ANALYSIS),
           "target_wave_speed": c_t, "impedance_impactor": impedance(impactor),
           "impedance_target": impedance(target), "d": target.d, "cell_size": spec["cell_size"],
           **{key: fixed[key] for key in ("cell_size_min", "cell_size_max", "cell_size_deviation", "n_cells",
                                          "n_cells_fracture", "n_cells_impactor", "n_nodes")},
           "fracture_radius": spec["fracture_radius"], "fracture_depth": spec["fracture_depth"],
           "body_radius": spec["body_radius"], "body_depth": spec["body_depth"],
           "reflection_time": reflection_time(spec["body_radius"], spec["body_depth"], spec["fracture_radius"],
                                              spec["fracture_depth"], r_i, c_t),
           "end_time": t_end, "closed_form_contact_pressure": p_closed, "one_d_phase_end": t_edge,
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
    initial_momentum = -total_mass_3d * speed
    if p.size:
        out["momentum_relative_drift"] = float(np.max(np.abs(p - initial_momentum)) / abs(initial_momentum))
    v = record["impactor_velocity"]
    if v:
        out["impactor_velocity_initial"] = v[min(v)]
        out["impactor_velocity_final"] = v[max(v)]
    supply = record["supply"]
    if supply:
        ideal = 0.5 * total_mass_3d * speed**2
        out["initial_energy_J"] = 2.0 * math.pi * supply["kinetic"]
        # Tying the interface nodes at t = 0 merges their masses (momentum kept, energy not).
        out["interface_merge_energy_fraction"] = 1.0 - 2.0 * math.pi * supply["initial"] / ideal
    return out


register_study(Study(
    STUDY,
    "normal impact of a cylinder on a half-space (mesh generator half-space-and-impactor; materials on the groups "
    "target and impactor; loads.impact: the impactor's initial velocity [0, -V]; fracture.interface: the contact "
    "without adhesion; a split-node region on fracture): study.impactor_mass > 0 sets the impactor's density "
    "(materials.impactor.rho = 0), mesh.cell_size = 0 takes d / cells_per_d of the target, mesh.body_radius and "
    "mesh.body_depth = 0 size the far field so that no reflection enters the region before (1 + study.margin) x "
    "time.end, time.dt_max = 0 takes the target's tau / time.resolution; records the impactor's velocity, the "
    "momentum, the contact pressure at the axis and the energy balance, the damage map (snapshot field damage) and "
    "the zone sizes (series crater/*), and compares the early contact pressure with the impedance match and the "
    "zones with the paper's",
    {"impactor_mass": Key("float", 0.0, "mass of the impactor, which sets its density (0: materials.impactor.rho "
                          "as given)", unit="kg", low=0.0, example=366.0),
     "margin": Key("float", 0.1, "automatic far field (mesh.body_radius, mesh.body_depth = 0): reflections come back "
                   "after (1 + margin) x time.end", low=0.0)},
    _prepare,
    _figures,
    _watch,
))
