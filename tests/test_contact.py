"""Kinematic node-to-segment contact (icrit.model.contact, adapters/_contact.py) against closed forms.

Closed forms used below (plane waves in uniaxial strain, c = sqrt((λ + 2μ)/ρ), the
plane-strain dilatational speed, impedance Z = ρ c):

* Two bodies of the same material meet at relative speed V. Momentum and continuity of
  velocity and traction at the contact give the contact velocity V/2 and the contact
  stress σ = Z V/2. The compressive pulse reaches the flyer's free back face at h_f/c and
  returns as a release; when it arrives back at the contact, at t = 2 h_f/c, the flyer is
  at rest and the contact would have to pull: the bodies separate, the flyer stays at rest.
* A rigid flyer of mass M pushes the face of a long elastic target with its own velocity
  v(t); the face radiates a plane wave, whose traction on the face is Z v. Hence
  M dv/dt = -Z A v and v(t) = V exp(-Z A t / M) until the wave reflected from the target's
  far end returns, at 2 L_t / c (A the contact area: height × thickness).
"""

from __future__ import annotations

import math
import tempfile

import numpy as np
import pytest

from icrit.errors import InputError, StabilityError
from icrit.model.contact import Contact, boundary_edges, check_no_overlap, impact_contact, rigid_tie
from icrit.model.loads import Constant, InitialVelocity, PrescribedVelocity, Pressure, Symmetry
from icrit.model.materials import get_material
from icrit.model.mesh import Mesh, rectangle
from icrit.model.meshing import split_nodes
from icrit.model.problem import Problem
from icrit.run.backend import get_backend

PMMA = get_material("pmma-ballistic")
STEEL = get_material("steel")
C_D = PMMA.c_d("plane_strain")


# ------------------------------------------------------------------ meshes and measures
def two_body_strip(h_f, L_t, H, nx_f, nx_t, ny, gap=0.0):
    """A flyer [-h_f - gap, -gap] and a target [0, L_t] of height H, meshed apart (no shared node).

    Edge groups ``top``/``bottom`` (both bodies), ``flyer_left``, ``target_left``; cell groups
    ``flyer`` and ``target``.
    """
    flyer = rectangle(h_f, H, nx_f, ny, x0=-h_f - gap)
    target = rectangle(L_t, H, nx_t, ny)
    n = flyer.n_nodes
    groups = {side: np.vstack([flyer.edge_groups[side], target.edge_groups[side] + n]) for side in ("top", "bottom")}
    groups["flyer_left"] = flyer.edge_groups["left"]
    groups["target_left"] = target.edge_groups["left"] + n
    return Mesh(np.vstack([flyer.points, target.points]), np.vstack([flyer.cells, target.cells + n]), "quad",
                edge_groups=groups,
                cell_groups={"flyer": np.arange(flyer.n_cells), "target": flyer.n_cells + np.arange(target.n_cells)})


def strip_problem(mesh, loads, tie=None, materials=(PMMA,)):
    contact = impact_contact(mesh, mesh.cell_groups["flyer"], mesh.cell_groups["target"], name="flyer")
    return Problem(mesh, materials, "plane_strain", tuple(loads) + (Symmetry("top", 1), Symmetry("bottom", 1)),
                   tie=tie, contacts=(contact,))


def numpy_backend(problem, options=None):
    return get_backend("numpy")(problem, tempfile.mkdtemp(), options)


def momentum(backend, component):
    """Σ m v_{n+½} over the sites: what the leapfrog conserves exactly when the forces sum to zero."""
    return float(backend._mass @ backend._v.reshape(-1, 2)[:, component])


def balance_error(backend):
    """|conserved + released + dissipated − external − initial| over |initial|."""
    e = backend.energies()
    initial = backend.initial_energy()
    return abs(e.conserved + e.released + e.dissipated - e.external - initial) / abs(initial)


def mean_velocity(backend, nodes, component):
    """Mass-weighted full-step velocity of the sites of ``nodes``."""
    sites = np.unique(backend._site_of_node[nodes])
    v = (backend._v + 0.5 * backend._dt * backend._a).reshape(-1, 2)[sites, component]
    return float(backend._mass[sites] @ v / backend._mass[sites].sum())


# ------------------------------------------------------------------ Contact and the mesh tools
def test_contact_refuses_bad_surfaces():
    with pytest.raises(InputError, match="master_edges"):
        Contact(np.zeros((0, 2), dtype=int), [5])
    with pytest.raises(InputError, match="to itself"):
        Contact([[0, 0], [0, 1]], [5])
    with pytest.raises(InputError, match="starts 2 edges"):
        Contact([[0, 1], [0, 2]], [5])
    with pytest.raises(InputError, match="also a master node"):
        Contact([[0, 1], [1, 2], [2, 0]], [2, 5])
    with pytest.raises(InputError, match="tolerance"):
        Contact([[0, 1], [1, 2], [2, 0]], [5], tolerance=1.5)
    mesh = rectangle(2.0, 1.0, 2, 1)
    with pytest.raises(InputError, match=r"node indices in \[0, 6\)"):
        Contact([[0, 1], [1, 2], [2, 0]], [9]).check_mesh(mesh)
    # Clockwise loops (body on the right of the edges) are refused.
    with pytest.raises(InputError, match="on their left"):
        Contact(boundary_edges(mesh, [0])[:, ::-1], [4, 5]).check_mesh(mesh)


def test_boundary_edges_are_outward_and_see_through_split_nodes():
    mesh = rectangle(3.0, 2.0, 3, 2)
    edges = boundary_edges(mesh, np.arange(mesh.n_cells))
    assert len(edges) == 2 * (3 + 2)
    xa, xb = mesh.points[edges[:, 0]], mesh.points[edges[:, 1]]
    # Shoelace over loops with the body on the left is the body's area, exactly here.
    assert 0.5 * np.sum(xa[:, 0] * xb[:, 1] - xb[:, 0] * xa[:, 1]) == pytest.approx(6.0, rel=1e-14)
    normal = np.column_stack([xb[:, 1] - xa[:, 1], xa[:, 0] - xb[:, 0]])      # (t_y, -t_x): outward
    midpoint = 0.5 * (xa + xb)
    assert np.all(np.sum((midpoint - [1.5, 1.0]) * normal, axis=1) > 0)        # away from the centre
    # A split-node copy has every inner edge twice by node index; the tie shows they are inner.
    split, tie = split_nodes(mesh)
    split_edges = boundary_edges(split, np.arange(split.n_cells), tie=tie)
    def key(m, e):
        return sorted(map(tuple, np.round(np.hstack([m.points[e[:, 0]], m.points[e[:, 1]]]), 12)))

    assert key(split, split_edges) == key(mesh, edges)
    assert len(boundary_edges(split, np.arange(split.n_cells))) == 4 * split.n_cells


def test_check_no_overlap_allows_touching_and_refuses_overlap():
    mesh = two_body_strip(1.0, 2.0, 1.0, 2, 4, 2)
    check_no_overlap(mesh, mesh.cell_groups["flyer"], mesh.cell_groups["target"])   # touching along x = 0
    overlapping = two_body_strip(1.0, 2.0, 1.0, 2, 4, 2, gap=-0.25)
    with pytest.raises(InputError, match="impactor") as info:
        check_no_overlap(overlapping, overlapping.cell_groups["flyer"], overlapping.cell_groups["target"])
    # The first overlapping pair: a flyer cell of the front column and a target cell of the first.
    assert "by an area of 0.125" in str(info.value)
    # Coincident cells (all nodes on each other's boundary) overlap completely.
    cell = rectangle(1.0, 1.0, 1, 1)
    twin = Mesh(np.vstack([cell.points, cell.points]), np.vstack([cell.cells, cell.cells + 4]), "quad")
    with pytest.raises(InputError, match="area of 1"):
        check_no_overlap(twin, [0], [1])


def test_rigid_tie_moves_a_body_as_one_site():
    mesh = rectangle(3.0, 1.0, 3, 1)            # nodes 0..7, cells 0..2 left to right
    tie = rigid_tie(None, [0, 1], mesh)
    assert tie.tolist() == [0, 0, 0, 0, 0, 0, 6, 7]
    # Tied across the body's boundary: the rigid body would drag the other node along.
    bonded = np.arange(8)
    bonded[6] = 4
    with pytest.raises(InputError, match="rigid_tie.tie"):
        rigid_tie(bonded, [0, 1], mesh)


# ------------------------------------------------------------------ 1D impacts
def test_same_material_impact_stress_separation_momentum_energy():
    h_f, V = 2e-3, 10.0
    mesh = two_body_strip(h_f, 3 * h_f, 0.4e-3, 40, 120, 4)
    backend = numpy_backend(strip_problem(mesh, [InitialVelocity((V, 0.0), group="flyer")]))
    dt = 0.9 * backend.critical_dt()
    backend.start(dt)
    (contact,) = backend.passes()
    T = 2 * h_f / C_D
    p0 = momentum(backend, 0)
    times, pressure, drift, error = [], [], 0.0, 0.0
    while backend.time < 1.5 * T:
        backend.advance(1)
        times.append(backend.time)
        pressure.append(contact.pressure)
        drift = max(drift, abs(momentum(backend, 0) - p0) / abs(p0))
        error = max(error, balance_error(backend))
    times, pressure = np.array(times), np.array(pressure)
    plateau = (times > 0.25 * T) & (times < 0.75 * T)
    # ρcV/2 within 2 %: the discrete plateau carries the leapfrog's dispersive ringing behind the
    # front (a few 0.1 % after averaging over the middle half of the plateau at 40 cells).
    assert np.mean(pressure[plateau]) == pytest.approx(PMMA.rho * C_D * V / 2, rel=0.02)
    # Separation when the release returns, t = 2 h_f/c; dispersion spreads the release front
    # over a few cells (2 of the flyer's 40 cells are 5 % of its length).
    t_last = times[np.flatnonzero(np.isfinite(pressure))[-1]]
    assert T <= t_last <= 1.05 * T
    # The flyer at rest: what is left is the dispersive tail of the release (a few % of V).
    assert abs(mean_velocity(backend, mesh.nodes_of("flyer"), 0)) < 0.02 * V
    assert drift < 1e-10                     # forces in equal and opposite sets: round-off only
    assert error < 1e-10                     # exact bookkeeping: round-off only
    # The collision at t = 0 lies inside the initial evaluation (its loss is in the leapfrog
    # initial energy) and a closed pair does no work: zero up to round-off of the balance.
    assert backend.energies().dissipated >= -1e-12 * backend.initial_energy()


def test_rigid_flyer_decays_exponentially():
    h_f, L_t, H, V = 3e-3, 6e-3, 0.4e-3, 10.0
    mesh = two_body_strip(h_f, L_t, H, 2, 60, 4)
    tie = rigid_tie(None, mesh.cell_groups["flyer"], mesh)
    backend = numpy_backend(strip_problem(mesh, [InitialVelocity((V, 0.0), group="flyer")], tie=tie))
    dt = 0.9 * backend.critical_dt()
    backend.start(dt)
    site = backend._site_of_node[mesh.nodes_of("flyer")]
    assert np.all(site == site[0])           # one site: no strain, translation only
    M = backend._mass[site[0]]
    assert M == pytest.approx(PMMA.rho * h_f * H, rel=1e-12)
    rate = PMMA.rho * C_D * H / M             # Z A / M, per unit thickness
    worst = 0.0
    while backend.time < 3.5 * h_f / C_D:    # the reflection from the far end returns at 4 h_f/c
        backend.advance(1)
        v = mean_velocity(backend, mesh.nodes_of("flyer"), 0)
        worst = max(worst, abs(v - V * math.exp(-rate * backend.time)) / V)
    # Bounded by the target's face node riding with the flyer (half a cell, dx/(2 h_f) = 1/60
    # of M): an error up to V e^-1 dx/(2 h_f) = 0.6 % of V; measured 0.05 %.
    assert worst < 0.006
    assert balance_error(backend) < 1e-10


def test_recontact_after_erosion_of_the_face():
    h_f, V = 2e-3, 100.0
    mesh = two_body_strip(h_f, 3 * h_f, 0.2e-3, 20, 60, 2)
    dx = h_f / 20
    backend = numpy_backend(strip_problem(mesh, [InitialVelocity((V, 0.0), group="flyer")]))
    backend.start(0.9 * backend.critical_dt())
    (contact,) = backend.passes()
    T = 2 * h_f / C_D
    while backend.time < 0.3 * T:
        backend.advance(1)
    assert contact.active_nodes == 3          # the whole face (3 nodes across) in contact
    target = mesh.cell_groups["target"]
    alive = np.ones(mesh.n_cells, dtype=bool)
    alive[target[mesh.centroids()[target, 0] < dx]] = False
    backend.set_alive(alive)
    assert contact.active_nodes == 0          # a gap of one cell opened
    t_kill, p_kill, d_kill = backend.time, momentum(backend, 0), backend.energies().dissipated
    flyer_front = mesh.nodes_of("flyer")[np.isclose(mesh.points[mesh.nodes_of("flyer"), 0], 0.0)]
    target_nodes = np.unique(mesh.cells[target[alive[target]]])
    touched_at = None
    while backend.time < t_kill + 4 * dx / V:
        backend.advance(1)
        if touched_at is None and contact.active_nodes:
            touched_at = backend.time
        x = mesh.points[:, 0] + backend.nodal_field("displacement")[:, 0]
        # No target node behind the flyer's front face (beyond round-off of the positions).
        assert x[target_nodes].min() >= x[flyer_front].max() - 1e-12 * dx
        assert abs(momentum(backend, 0) - p_kill) < 1e-10 * abs(p_kill)
        assert balance_error(backend) < 1e-10
    # The released front face moves at about V, the new target face at about 0: the gap of
    # one cell closes after about dx/V (release waves and ringing: within a factor 2).
    assert touched_at is not None and 0.5 * dx / V < touched_at - t_kill < 2 * dx / V
    # The re-impact is inelastic: it takes energy out (positive, far above round-off).
    assert backend.energies().dissipated - d_kill > 1e-6 * backend.initial_energy()


def test_a_pair_that_no_force_can_separate_is_reported_as_tunnelling():
    # The flyer is driven at a given velocity and the target's face is held in x: the contact
    # cannot move either side, the face nodes end up inside the flyer and the run stops.
    mesh = two_body_strip(1e-3, 2e-3, 0.2e-3, 10, 20, 2)
    loads = [PrescribedVelocity("flyer", 0, Constant(100.0)), Symmetry("target_left", 0)]
    backend = numpy_backend(strip_problem(mesh, loads))
    backend.start(0.9 * backend.critical_dt())
    face = mesh.nodes_of("target_left")
    with pytest.raises(StabilityError) as info:
        for _ in range(1000):
            backend.advance(1)
    message = str(info.value)
    node = int(message.split("slave node ")[1].split()[0])
    assert node in face
    assert "contact 'flyer'" in message and "t = " in message and "behind the master surface" in message
    # It stops once the depth passes the tolerance (0.1 of the 0.1 mm edge), not later.
    assert 100.0 * backend.time < 0.1 * 0.1e-3 + 2 * 100.0 * backend._dt


def test_bodies_that_overlap_at_start_are_refused():
    mesh = two_body_strip(1e-3, 2e-3, 0.2e-3, 10, 20, 2, gap=-0.5e-4)
    backend = numpy_backend(strip_problem(mesh, [InitialVelocity((1.0, 0.0), group="flyer")]))
    with pytest.raises(InputError, match="inside the master body at t = 0"):
        backend.start(0.9 * backend.critical_dt())


def test_energy_is_exact_with_loads_on_contact_nodes():
    # A pressure on the flyer's back face drives it into the target; a smaller pressure on the
    # target's face (its contact nodes carry a load) pushes that face away from the flyer.
    mesh = two_body_strip(1e-3, 2e-3, 0.2e-3, 10, 20, 2)
    loads = [Pressure("flyer_left", Constant(2e6)), Pressure("target_left", Constant(1e6))]
    backend = numpy_backend(strip_problem(mesh, loads))
    backend.start(0.9 * backend.critical_dt())
    (contact,) = backend.passes()
    active = 0
    for _ in range(200):
        backend.advance(1)
        active = max(active, contact.active_nodes)
        # External work is the loads' alone; the scale is the work done so far.
        e = backend.energies()
        assert abs(e.conserved + e.released + e.dissipated - e.external - backend.initial_energy()) \
            < 1e-10 * abs(e.external)
    assert active == 3


def test_contact_follows_released_couple_sets():
    # A target of split nodes (every cell its own nodes, tied into couple sets); mid-run the
    # set at the middle of its face, (0, H/2), splits into an upper and a lower site.
    h_f, H, V = 1e-3, 0.2e-3, 10.0
    base = two_body_strip(h_f, 2e-3, H, 10, 20, 4)
    mesh, tie = split_nodes(base, cells=base.cell_groups["target"])
    problem = strip_problem(mesh, [InitialVelocity((V, 0.0), group="flyer")], tie=tie)
    backend = numpy_backend(problem)
    backend.start(0.9 * backend.critical_dt(released=True))
    (contact,) = backend.passes()
    backend.advance(20)
    assert contact.active_nodes == 5                  # the face: 5 sites across 4 cells
    owner = np.empty(mesh.n_nodes, dtype=np.int64)
    owner[mesh.cells.ravel()] = np.repeat(np.arange(mesh.n_cells), 4)
    upper = mesh.centroids()[owner, 1] > H / 2
    on_line = (np.isclose(mesh.points[:, 1], H / 2) & np.isclose(mesh.points[:, 0], 0.0)
               & np.isin(owner, mesh.cell_groups["target"]))
    released = tie.copy()
    for site in np.unique(tie[on_line]):
        for half in (False, True):
            group = np.flatnonzero(on_line & (tie == site) & (upper == half))
            released[group] = group.min()
    p_before = momentum(backend, 0)
    backend.set_tie(released)
    assert backend.last_change_energy() == 0.0        # a split carries u and v over
    for _ in range(20):
        backend.advance(1)
        assert abs(momentum(backend, 0) - p_before) < 1e-10 * abs(p_before)
        assert balance_error(backend) < 1e-10
    # The split site is two slave points now, both pressed by the flyer.
    assert contact.active_nodes == 6
    assert set(np.flatnonzero(on_line)) <= set(contact.surfaces[0].active_node_ids())


def test_checkpoint_and_restore_repeat_the_run():
    mesh = two_body_strip(1e-3, 2e-3, 0.2e-3, 10, 20, 2)
    backend = numpy_backend(strip_problem(mesh, [InitialVelocity((20.0, 0.0), group="flyer")]))
    backend.start(0.9 * backend.critical_dt())
    (contact,) = backend.passes()
    backend.advance(15)
    state = backend.checkpoint()
    backend.advance(30)
    first = (backend.nodal_field("displacement").copy(), backend.energies(), contact.normal_force)
    backend.restore(state)
    backend.advance(30)
    assert np.array_equal(backend.nodal_field("displacement"), first[0])
    assert backend.energies() == first[1] and contact.normal_force == first[2]


# ------------------------------------------------------------------ axisymmetric
def cylinder_on_plate(h=0.25e-3, rigid=False):
    R, L, R_p, H = 2e-3, 4e-3, 8e-3, 2e-3
    impactor = rectangle(R, L, round(R / h), round(L / h))
    plate = rectangle(R_p, H, round(R_p / h), round(H / h), y0=-H)
    n = plate.n_nodes
    mesh = Mesh(np.vstack([plate.points, impactor.points]), np.vstack([plate.cells, impactor.cells + n]), "quad",
                cell_groups={"plate": np.arange(plate.n_cells),
                             "impactor": plate.n_cells + np.arange(impactor.n_cells)})
    check_no_overlap(mesh, mesh.cell_groups["impactor"], mesh.cell_groups["plate"])
    contact = impact_contact(mesh, mesh.cell_groups["impactor"], mesh.cell_groups["plate"])
    material = np.zeros(mesh.n_cells, dtype=np.int64)
    material[mesh.cell_groups["impactor"]] = 1
    tie = rigid_tie(None, mesh.cell_groups["impactor"], mesh) if rigid else None
    return Problem(mesh, (PMMA, STEEL), "axisymmetric", (InitialVelocity((0.0, -50.0), group="impactor"),),
                   material_of_cell=material, tie=tie, contacts=(contact,)), R


@pytest.mark.parametrize("rigid", [False, True])
def test_axisymmetric_cylinder_on_plate_conserves_axial_momentum(rigid):
    problem, R = cylinder_on_plate(rigid=rigid)
    backend = numpy_backend(problem)
    backend.start(0.9 * backend.critical_dt())
    (contact,) = backend.passes()
    p0 = momentum(backend, 1)
    c_plate = PMMA.c_d("axisymmetric")
    pressure = []
    while backend.time < 3 * R / c_plate:
        backend.advance(1)
        # No external force along z (the axis holds u_r only): round-off only.
        assert abs(momentum(backend, 1) - p0) < 1e-10 * abs(p0)
        assert balance_error(backend) < 1e-10
        pressure.append(contact.pressure)
    assert contact.active_nodes > 0
    assert contact.surfaces[0].relative_penetration < 1e-6      # linearisation residual only
    assert backend.energies().dissipated > 0
    # The pressure is that of two impedances in series, Z_p Z_i V / (Z_p + Z_i) for plane waves,
    # until release waves from the rim arrive; over the run it stays of that order.
    z_p, z_i = PMMA.rho * c_plate, STEEL.rho * STEEL.c_d("axisymmetric")
    plane = z_p * z_i * 50.0 / (z_p + z_i)
    assert 0.5 * plane < np.nanmean(pressure) < 2 * plane


def test_dormant_cells_do_not_change_the_contact_run():
    problem, R = cylinder_on_plate()
    runs = []
    for skip in (False, True):
        backend = numpy_backend(problem, {"skip_dormant": skip})
        backend.start(0.9 * backend.critical_dt())
        backend.advance(40)
        runs.append((backend.nodal_field("displacement"), backend.energies().dissipated))
    scale = np.abs(runs[0][0]).max()
    # Skipped cells are at rest and carry no force: the runs differ by round-off (summation order).
    assert np.abs(runs[0][0] - runs[1][0]).max() < 1e-9 * scale
    assert runs[1][1] == pytest.approx(runs[0][1], rel=1e-9)


# ------------------------------------------------------------------ backends without contact
@pytest.mark.parametrize("name, reason", [("getdp", r"contact\)"), ("freefem", r"mesh.cell = 'quad'.*contacts")])
def test_external_backends_refuse_contacts(name, reason):
    # GetDP has no contact; FreeFEM has, on triangles only (it solves quads on their split).
    mesh = two_body_strip(1e-3, 2e-3, 0.2e-3, 4, 8, 1)
    problem = strip_problem(mesh, [InitialVelocity((1.0, 0.0), group="flyer")])
    with pytest.raises(InputError, match=reason):
        get_backend(name)(problem, tempfile.mkdtemp())
