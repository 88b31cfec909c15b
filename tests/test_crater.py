"""The SMART-1 crater case (normal impact of a cylinder on a basalt half-space, axisymmetric).

A problem description with the study ``crater`` (:mod:`icrit.setups.crater`): the mesh generator
``half-space-and-impactor``, materials on the groups ``target`` and ``impactor``, the impactor's
initial velocity ``loads.impact``, a split-node region ``fracture.region`` and the contact
without adhesion ``fracture.interface``.

Closed forms, derived here again:

* Impedance match. Near the axis, before any relief arrives, both bodies are in uniaxial
  strain: a plane wave σ = −Z v (Z = ρ c_d, c_d = sqrt((λ + 2μ)/ρ)) runs into each. With
  u the interface velocity, the target's particle velocity jumps from 0 to u and the
  impactor's from V to u, so the pressures are Z_t u and Z_i (V − u); equal tractions
  give u = Z_i V / (Z_i + Z_t) and p = Z_i Z_t V / (Z_i + Z_t).
* The uniaxial state at the axis of the interface lasts until the first relief arrives:
  from the impactor's free side (R_i / c_d,i), from the edge of the contact through the
  target (R_i / c_d,t) or reflected by the impactor's free top (2H / c_d,i).
* Momentum: no external force acts along z (the axis holds u_r only, the outer faces are
  free), so Σ m v_z stays −M V; masses are per radian, ×2π for the body of revolution.
* Energy at t = 0: an interface set ties an impactor node (mass m_i, velocity V) to target
  nodes (m_t, at rest); its velocity is the mass-weighted mean, which keeps m_i V and leaves
  ½ (m_i + m_t) (m_i V/(m_i + m_t))² = ½ m_i V² − ½ m_i m_t V²/(m_i + m_t) of kinetic energy.
* Criterion (5) with τ/Δt = 32 substeps: the window (1/τ)∫ σ dt of a piecewise-linear
  history is the trapezoid sum over the last 32 intervals, computed here from the cells'
  centroid stresses; a couple set's value is the mean over the cells around it.
"""

from __future__ import annotations

import json
import math
import warnings

import h5py
import numpy as np
import pytest

from icrit.discrete import fem
from icrit.discrete.couples import CoupleSets
from icrit.errors import InputError
from icrit.model.case import load_case
from icrit.model.materials import get_material
from icrit.model.mesh import rectangle
from icrit.model.meshing import split_nodes
from icrit.results.files import ResultsWriter
from icrit.rules.element import ElementStressRule
from icrit.run.backend import get_backend
from icrit.run.orchestrator import Orchestrator, choose_dt
from icrit.setups import build_setup
from icrit.setups.crater import fragmented_cells
from icrit.setups.problem import materials_of
from icrit.tools.run import run_case

BASALT = get_material("basalt")
DEFAULT = load_case("smart1-crater").data
#: A region of a few metres and a short run: the first releases, the interface opening.
SMALL = ["mesh.fracture_radius=2.0", "mesh.fracture_depth=1.5", "time.end=3.0e-4"]


def dilatational_speed(rho, E, nu):
    lam = E * nu / ((1 + nu) * (1 - 2 * nu))
    mu = E / (2 * (1 + nu))
    return math.sqrt((lam + 2 * mu) / rho)


#: The impactor as the default case gives it: mass (kg), radius and height (m), speed (m/s), E (Pa), nu.
MASS = DEFAULT["study"]["impactor_mass"]
RADIUS, HEIGHT = DEFAULT["mesh"]["impactor_radius"], DEFAULT["mesh"]["impactor_height"]
SPEED = -DEFAULT["loads"]["impact"]["value"][1]
E_IMPACTOR, NU_IMPACTOR = DEFAULT["materials"]["impactor"]["E"], DEFAULT["materials"]["impactor"]["nu"]


def default_impactor_density():
    return MASS / (math.pi * RADIUS ** 2 * HEIGHT)


def lumped_masses(problem):
    mesh = problem.mesh
    rho = np.array([m.rho for m in problem.materials])[problem.material_of_cell]
    cell = fem.lumped_mass(mesh.points[mesh.cells], rho, "quad", "axisymmetric")
    return np.bincount(mesh.cells.ravel(), weights=cell.ravel(), minlength=mesh.n_nodes)


def run(tmp_path, overrides, name="run", case="smart1-crater"):
    case = load_case(case, list(overrides))
    summary = run_case(case, tmp_path / name, progress=False)
    return case, summary, h5py.File(tmp_path / name / "results.h5", "r")


# ------------------------------------------------------------------ set-up
def test_default_geometry_mass_cells_and_far_field():
    setup = build_setup(load_case("smart1-crater"))
    problem = setup.problem
    mesh = problem.mesh
    impactor = problem.materials[1]
    rho_i = default_impactor_density()
    assert impactor.rho == pytest.approx(rho_i, rel=1e-12)          # same formula: round-off
    # The impactor's 3D mass from its cells (Pappus: 2π A r_centroid, exact for rectangles).
    cells = mesh.cell_groups["impactor"]
    mass = rho_i * np.sum(2 * math.pi * mesh.cell_areas()[cells] * mesh.centroids()[cells, 0])
    assert mass == pytest.approx(MASS, rel=1e-12)
    # Cells of the region: squares within 0.2 % of d (0.5, 9.5 and 6 m cut into whole numbers of cells).
    region = mesh.cell_groups["fracture"]
    xy = mesh.points[mesh.cells[region]]
    sizes = np.concatenate([np.ptp(xy[..., 0], axis=1), np.ptp(xy[..., 1], axis=1)])
    assert np.all(np.abs(sizes / BASALT.d - 1) < 2e-3)
    # Far field: the out-and-back time of the fastest wave exceeds the run.
    r_b, z_b = mesh.points[:, 0].max(), -mesh.points[:, 1].min()
    m = DEFAULT["mesh"]
    c = dilatational_speed(BASALT.rho, BASALT.E, BASALT.nu)
    back = min(2 * r_b - RADIUS - m["fracture_radius"], 2 * z_b - m["fracture_depth"]) / c
    assert back >= setup.t_end
    # The contact: every node of the impactor's face z = 0 is tied to target nodes.
    contact = setup.rules[0]
    face = np.flatnonzero(np.isclose(mesh.points[:, 1], 0.0) & (mesh.points[:, 0] <= 0.5 + 1e-9))
    assert set(problem.tie[face].tolist()) == set(contact.sites.tolist())


def test_the_study_completes_the_impactor_material():
    """The impactor's density is the study's (from study.impactor_mass) or the file's."""
    # The file leaves the impactor's density at 0: before the study's prepare the material is
    # left out (not refused), after it the density is the mass's.
    assert DEFAULT["materials"]["impactor"]["rho"] == 0.0
    assert sorted(materials_of(DEFAULT, incomplete=True)) == ["basalt"]
    with pytest.raises(InputError, match="missing materials.impactor.rho"):
        materials_of(DEFAULT)
    given = build_setup(load_case("smart1-crater", ["study.impactor_mass=0.0", "materials.impactor.rho=500.0"]))
    assert given.problem.materials[1].rho == 500.0


def test_triangle_cells_keep_the_groups_and_the_mass():
    """The generator's triangles (each grid square cut in two) keep the groups, the mass and the contact."""
    setup = build_setup(load_case("smart1-crater", ['mesh.cell="tri"', "mesh.fracture_radius=1.0",
                                                    "mesh.fracture_depth=0.5", "time.end=1.0e-4"]))
    mesh = setup.problem.mesh
    assert mesh.cell_type == "tri"
    cells = mesh.cell_groups["impactor"]
    # Two triangles per square of the quad grid: 10 x 20 squares of the impactor.
    assert len(cells) == 2 * 10 * 20
    # Pappus (2π A r_centroid) is exact for triangles too.
    mass = default_impactor_density() * np.sum(2 * math.pi * mesh.cell_areas()[cells] * mesh.centroids()[cells, 0])
    assert mass == pytest.approx(MASS, rel=1e-12)
    contact = setup.rules[0]
    face = np.flatnonzero(np.isclose(mesh.points[:, 1], 0.0) & (mesh.points[:, 0] <= RADIUS + 1e-9))
    assert set(setup.problem.tie[face].tolist()) == set(contact.sites.tolist())


# ------------------------------------------------------------------ closed form: early contact pressure
def test_early_axis_pressure_is_the_impedance_match(tmp_path):
    # A wider impactor of the default material (same density, E, nu) makes the 1D phase long
    # enough to average the ringing of the discrete front; the closed form is the same.
    R, H = 2.0, 1.5
    rho_i = default_impactor_density()
    E_i, nu_i = E_IMPACTOR, NU_IMPACTOR
    V = SPEED
    c_i = dilatational_speed(rho_i, E_i, nu_i)
    c_t = dilatational_speed(BASALT.rho, BASALT.E, BASALT.nu)
    z_i, z_t = rho_i * c_i, BASALT.rho * c_t
    p = z_i * z_t * V / (z_i + z_t)
    t_1d = min(R / max(c_i, c_t), 2 * H / c_i)
    _, summary, f = run(tmp_path, [f"mesh.impactor_radius={R}", f"mesh.impactor_height={H}",
                                   f"study.impactor_mass={rho_i * math.pi * R**2 * H!r}",
                                   f"mesh.fracture_radius={R + 0.25}",
                                   "mesh.fracture_depth=0.5", f"time.end={t_1d!r}", "output.record_every=1",
                                   "output.fields=[]", "output.snapshots=0"])
    with f:
        t = f["time"][:]
        pressure = f["probes/axis_pressure"][:]
    use = (t >= 0.25 * t_1d) & (t <= t_1d)
    assert use.sum() >= 40
    # 1 %: the front rings about p (period ~13 substeps, amplitude <= 8 % after the first
    # quarter, decaying); a mean over >= 3 periods leaves at most one unbalanced half-lobe,
    # 0.08 * (period / pi) / window ~ 0.8 %. Measured: 0.3 %.
    assert pressure[use].mean() == pytest.approx(p, rel=1e-2)
    assert summary["closed_form_contact_pressure"] == pytest.approx(p, rel=1e-12)


# ------------------------------------------------------------------ conservation
@pytest.fixture(scope="module")
def small_run(tmp_path_factory):
    """A short run of a small region; its set-up is kept (the rules hold the final damage)."""
    folder = tmp_path_factory.mktemp("crater")
    case = load_case("smart1-crater", SMALL + ["output.fields=['velocity']", "output.snapshots=1",
                                               "output.record_every=1"])
    setup = build_setup(case)
    summary = Orchestrator(setup, "numpy", folder / "run", store=ResultsWriter, case_name=case.name).run()
    with h5py.File(folder / "run" / "results.h5", "r") as f:
        data = {"time": f["time"][:], "momentum": f["probes/momentum"][:], "energy_error": f["probes/energy_error"][:],
                "velocity": f["fields/velocity"][-1], "stored": json.loads(f.attrs["summary"]),
                **{f"energy/{k}": f[f"energy/{k}"][:] for k in ("kinetic", "strain", "external", "released",
                                                                  "dissipated", "conserved")},
                "kinds": f["events/kind"][:].astype(str)}
    return setup, summary, data


def test_small_run_fractures_and_opens_the_interface(small_run):
    _, summary, data = small_run
    # The run the conservation checks look at has releases and the opened contact in it.
    assert np.count_nonzero(data["kinds"] == "release") > 100
    assert summary["interface_open"] is True


def test_momentum_is_conserved(small_run):
    setup, _, data = small_run
    masses = lumped_masses(setup.problem)
    M = MASS
    V = SPEED
    p_end = 2 * math.pi * float(masses @ data["velocity"][:, 1])
    # No external z force: round-off of ~130 substeps on momenta of 7e5 N s (measured 1e-13).
    assert p_end == pytest.approx(-M * V, rel=1e-10)
    assert np.max(np.abs(data["momentum"] + M * V)) <= 1e-10 * M * V


def test_energy_balance_and_the_initial_merge(small_run):
    setup, _, data = small_run
    total = data["energy/conserved"] + data["energy/released"] + data["energy/dissipated"]
    balance = total - data["energy/external"]
    # Round-off only: the leapfrog energy of the discrete system (energy/conserved) is conserved exactly.
    assert np.max(np.abs(balance - balance[0])) <= 1e-9 * balance[0]
    # t = 0: ½ M V² less the inelastic merge of each interface set (derivation in the module notes).
    problem = setup.problem
    masses = lumped_masses(problem)
    mesh = problem.mesh
    V = SPEED
    impactor_nodes = np.zeros(mesh.n_nodes, dtype=bool)
    impactor_nodes[np.unique(mesh.cells[mesh.cell_groups["impactor"]])] = True
    m_i = np.bincount(problem.tie, weights=masses * impactor_nodes, minlength=mesh.n_nodes)
    m_t = np.bincount(problem.tie, weights=masses * ~impactor_nodes, minlength=mesh.n_nodes)
    both = (m_i > 0) & (m_t > 0)
    merge = 0.5 * V**2 * np.sum(m_i[both] * m_t[both] / (m_i[both] + m_t[both]))
    ideal = 0.5 * float(masses[impactor_nodes].sum()) * V**2
    assert balance[0] == pytest.approx(ideal - merge, rel=1e-12)   # same sums: round-off
    assert data["stored"]["interface_merge_energy_fraction"] == pytest.approx(merge / ideal, rel=1e-9)
    # The probe of the relative balance error says the same.
    assert np.max(data["energy_error"]) < 1e-9


# ------------------------------------------------------------------ damage only where the criterion holds
def test_releases_happen_exactly_where_criterion_5_holds(tmp_path):
    # tau / dt = 32 substeps: the window is exact (no block interpolation), so it is recomputed
    # here from the centroid stresses to round-off.
    dt = BASALT.tau / 32
    case = load_case("smart1-crater", ["mesh.fracture_radius=1.5", "mesh.fracture_depth=1.0",
                                       "time.end=2.2e-4", f"time.dt={dt!r}"])
    setup = build_setup(case)
    problem = setup.problem
    mesh = problem.mesh
    contact, damage = setup.rules
    couples = damage.couples
    backend = get_backend("numpy")(problem, tmp_path)
    assert choose_dt(setup, backend) == dt
    backend.start(dt)
    for rule in setup.rules:
        rule.attach(backend, problem, dt)
    region = np.zeros(mesh.n_cells, dtype=bool)
    region[mesh.cell_groups["fracture"]] = True
    node_cell = np.repeat(np.arange(mesh.n_cells), 4)
    history = [np.zeros((mesh.n_cells, 2))]                 # σxx, σyy; at rest and unstressed at t = 0
    n_steps = round(setup.t_end / dt)
    checked_hits = checked_misses = 0
    events_at = set()
    initial_tie = couples.tie
    for step in range(1, n_steps + 1):
        backend.advance(1)
        history.append(backend.cell_field("stress")[:, :2].copy())
        q = np.array(history[-33:])
        window = (0.5 * (q[1:] + q[:-1])).sum(axis=0) * dt / BASALT.tau
        for event in contact.after_substep(backend, step):
            events_at.add(int(initial_tie[event.index]))
        # The sets as the criterion sees them this substep (after the contact rule).
        tie = couples.tie
        sites = couples.sites()
        cells_of = {}
        for node, cell in zip(mesh.cells.ravel(), node_cell, strict=True):
            cells_of.setdefault(int(tie[node]), []).append(cell)
        interior = np.array([all(region[c] for c in cells_of[s]) for s in sites])
        mean = np.array([window[cells_of[s]].mean(axis=0) for s in sites])
        can = {d: couples.can_split(sites, d) for d in ("x", "y")}
        released = {}
        for event in damage.after_substep(backend, step):
            assert event.kind == "release"
            released[int(event.index)] = event.direction
            events_at.add(int(initial_tie[event.index]))
        for k, site in enumerate(sites):
            if not interior[k]:
                continue
            direction = released.get(int(site))
            for axis, name in enumerate(("x", "y")):
                if not can[name][k]:
                    continue
                if direction in (name, "both"):
                    # Round-off of 32-term sums of stresses up to ~1e3 sigma_c.
                    assert mean[k, axis] >= BASALT.sigma_c * (1 - 1e-9)
                    checked_hits += 1
                else:
                    assert mean[k, axis] < BASALT.sigma_c * (1 + 1e-9)
                    checked_misses += 1
    assert checked_hits > 100 and checked_misses > 10000
    # Every set that came apart did so by an event at it (a release or the contact's separation).
    final = couples.tie
    split = {int(s) for s in np.unique(initial_tie) if len(np.unique(final[initial_tie == s])) > 1}
    assert split == events_at


# ------------------------------------------------------------------ fragmentation and the map
def test_fragmented_cells_are_cut_free_on_every_side():
    # 3 x 3 cells with split nodes: free the centre cell by releasing its four corner sets.
    mesh, tie = split_nodes(rectangle(3.0, 3.0, 3, 3))
    sets = CoupleSets(mesh, tie)
    centre = 4
    corners = np.unique(sets.tie[mesh.cells[centre]])
    sets.release(corners, "x")
    assert not fragmented_cells(sets, [centre])[0]        # still tied to the cells above and below
    sets.release(np.unique(sets.tie[mesh.cells[centre]]), "y")
    free = fragmented_cells(sets, np.arange(9))
    assert free.tolist() == [c == centre for c in range(9)]


def test_damage_map_and_zone_sizes_of_a_run(small_run):
    setup, summary, _ = small_run
    damage = setup.rules[1]
    mesh = setup.problem.mesh
    region = np.zeros(mesh.n_cells, dtype=bool)
    region[mesh.cell_groups["fracture"]] = True
    damage_map = damage.damage_map()
    assert not np.any(damage_map[~region])                  # nothing outside the region
    fragments = np.flatnonzero(damage_map == 2)
    assert len(fragments) == summary["fragmented_cells"] > 0
    assert np.count_nonzero(damage_map >= 1) == summary["damaged_cells"] > len(fragments)
    # A fragment's nodes are each alone in their couple set (counted over the live cells).
    tie = damage.couples.tie
    members = np.bincount(tie[mesh.cells.ravel()], minlength=mesh.n_nodes)
    assert np.all(members[tie[mesh.cells[fragments]]] == 1)
    # The fragmentation zone's size from the map's nodes: 2 max r, max(-z).
    nodes = mesh.points[mesh.cells[fragments]].reshape(-1, 2)
    assert summary["fragmented_diameter"] == pytest.approx(2 * nodes[:, 0].max(), rel=1e-12)
    assert summary["fragmented_depth"] == pytest.approx(-nodes[:, 1].min(), rel=1e-12)
    assert summary["fragmented_diameter"] <= summary["damaged_diameter"] <= 2 * 2.0   # inside the region
    assert summary["first_damage_time"] <= summary["last_damage_time"] <= summary["t_end"]


# ------------------------------------------------------------------ bad input
@pytest.mark.parametrize("overrides, field, words", [
    (["materials.basalt.name=''"], "materials.basalt", "target"),
    (["materials.impactor.E=0.0"], "materials.impactor", "materials.impactor.E"),
    (["materials.impactor.nu=0.5"], "materials.impactor.nu", "nu < 0.5"),
    (["mesh.body_radius=6.0"], "mesh.body_radius", "no material"),
    (["mesh.body_depth=5.0"], "mesh.body_depth", "no material"),
    (["mesh.cell_size=0.11"], "mesh.cell_size", "factor 2"),
    (["mesh.cell_size=0.02"], "mesh.cell_size", "factor 2"),
    (["mesh.fracture_radius=0.5"], "mesh.fracture_radius", "contact"),
    (["mesh.body_radius=12.0", "mesh.body_depth=8.0", "time.end=3.0e-3"], "time.end", "reflected"),
    # The hoop stress cannot split a couple set: it needs the action erode.
    (["fracture.region.directions=['x', 'y', 't']"], "fracture.region.actions.t", "erode"),
    (["loads.impact.value=[0.0, 2000.0]"], "loads.impact.value", "-V"),
    (["time.end=0.0"], "time.end", "does not derive"),
    (["body.analysis='plane_strain'"], "body.analysis", "axisymmetric"),
    # The density is the study's (from the mass) or the file's, not both and not neither.
    (["study.impactor_mass=0.0"], "materials.impactor", "materials.impactor.rho"),
    (["materials.impactor.rho=2700.0"], "study.impactor_mass", "0 when materials.impactor.rho"),
])
def test_bad_input_is_refused_before_anything_runs(overrides, field, words):
    with pytest.raises(InputError) as info:
        build_setup(load_case("smart1-crater", overrides))
    assert info.value.field == field
    assert words in str(info.value)


def test_cell_size_away_from_d_warns_beyond_ten_percent():
    small = ["mesh.fracture_radius=1.0", "mesh.fracture_depth=0.5", "time.end=1.0e-4"]
    with pytest.warns(UserWarning, match="away from d"):
        build_setup(load_case("smart1-crater", small + [f"mesh.cell_size={1.15 * BASALT.d!r}"]))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        build_setup(load_case("smart1-crater", small + [f"mesh.cell_size={1.05 * BASALT.d!r}"]))


# ------------------------------------------------------------------ hoop erosion
def _per_direction_actions() -> bool:
    mesh, tie = split_nodes(rectangle(1.0, 1.0, 1, 1))
    try:
        ElementStressRule(directions=("x", "y", "t"), action={"x": "ties", "y": "ties", "t": "erode"},
                          couples=CoupleSets(mesh, tie))
    except InputError:
        return False
    return True


@pytest.mark.skipif(not _per_direction_actions(), reason="ElementStressRule takes no per-direction actions yet")
def test_hoop_tension_erodes_cells(tmp_path):
    hoop = tmp_path / "hoop.toml"
    hoop.write_text('extends = "smart1-crater"\n\n[fracture.region]\ndirections = ["x", "y", "t"]\n'
                    'actions = {x = "ties", y = "ties", t = "erode"}\n')
    _, summary, f = run(tmp_path, SMALL + ["output.snapshots=0"], case=str(hoop))
    with f:
        kinds = f["events/kind"][:].astype(str)
        directions = f["events/direction"][:].astype(str)
        x, y = f["events/x"][:], f["events/y"][:]
    killed = (kinds == "kill") & (directions == "t")
    assert killed.any() and np.any(kinds == "release")
    # Hoop erosion only inside the region that can fracture (r < 2 m, z > -1.5 m).
    assert np.all((x[killed] < 2.0) & (y[killed] > -1.5) & (y[killed] < 0.0))
    assert summary["damaged_cells"] >= np.count_nonzero(killed)
