"""Kinematic node-to-face contact in 3D (icrit.model.contact.FaceContact, adapters/_contact3d.py).

Closed forms and exact identities used below (plane waves in uniaxial strain: a column whose
lateral faces are held normal to themselves; c = c_d = sqrt((λ + 2μ)/ρ), Z = ρ c):

* Two bodies of the same material meet at relative speed V: the contact stress is Z V/2; the
  release from the flyer's free back face returns to the contact at t = 2 L_f/c, when the
  flyer is at rest and the bodies separate.
* A rigid flyer of mass M pushing the face of a long target radiates a plane wave whose
  traction on the face is Z v(t), the stress of a rigid wall moving at v; hence
  M dv/dt = −Z A v and v(t) = V exp(−Z A t / M) until the reflection from the far end returns.
* The forces come in equal and opposite sets (momentum exact), their work is booked in
  ``dissipated`` (the energy balance exact), and a frictionless force on a rigid flat face is
  along its normal: a block sliding on it keeps its tangential momentum exactly.
"""

from __future__ import annotations

import math
import tempfile

import numpy as np
import pytest

from icrit.errors import InputError, StabilityError
from icrit.model.contact import Contact, FaceContact, boundary_faces, impact_contact, rigid_tie
from icrit.model.loads import Constant, InitialVelocity, PrescribedVelocity, Symmetry
from icrit.model.materials import get_material
from icrit.model.mesh import rectangle
from icrit.model.problem import Problem
from icrit.model.volume_mesh import VolumeMesh, box
from icrit.run.backend import get_backend

PMMA = get_material("pmma-ballistic")
STEEL = get_material("steel")
C_D = PMMA.c_d("plane_strain")
H = 0.4e-3
#: The lateral faces of both columns held normal to themselves: uniaxial strain.
HOLDS = tuple(Symmetry(side, comp) for side, comp in (("xmin", 0), ("xmax", 0), ("ymin", 1), ("ymax", 1)))


# ------------------------------------------------------------------ meshes and measures
def two_columns(L_f, L_t, n, n_f, n_t, gap=0.0, cell_type="hex", width=H):
    """A flyer [gap, gap + L_f] above a target [-L_t, 0] in z, both of section width², meshed apart.

    Face groups ``xmin``.. ``ymax`` (both bodies), ``target_top``; cell groups ``flyer``, ``target``.
    """
    flyer = box(width, width, L_f, n, n, n_f, origin=(0.0, 0.0, gap), cell_type=cell_type)
    target = box(width, width, L_t, n, n, n_t, origin=(0.0, 0.0, -L_t), cell_type=cell_type)
    k = flyer.n_nodes
    groups = {side: np.vstack([flyer.face_groups[side], target.face_groups[side] + k])
              for side in ("xmin", "xmax", "ymin", "ymax")}
    groups["target_top"] = target.face_groups["zmax"] + k
    return VolumeMesh(np.vstack([flyer.points, target.points]), np.vstack([flyer.cells, target.cells + k]),
                      cell_type, face_groups=groups,
                      cell_groups={"flyer": np.arange(flyer.n_cells),
                                   "target": flyer.n_cells + np.arange(target.n_cells)})


def column_problem(mesh, loads, tie=None, materials=(PMMA,)):
    contact = impact_contact(mesh, mesh.cell_groups["flyer"], mesh.cell_groups["target"], name="flyer")
    return Problem(mesh, materials, "solid", HOLDS + tuple(loads), tie=tie, contacts=(contact,))


def numpy_backend(problem):
    return get_backend("numpy")(problem, tempfile.mkdtemp())


def momentum(backend, sites=None):
    """Σ m v_{n+½} over the sites (or some of them), (3,)."""
    v = backend._v.reshape(-1, 3).astype(float)
    if sites is None:
        return backend._mass @ v
    return backend._mass[sites] @ v[sites]


def balance_error(backend):
    """|conserved + released + dissipated − external − initial| over |initial|."""
    e = backend.energies()
    initial = backend.initial_energy()
    return abs(e.conserved + e.released + e.dissipated - e.external - initial) / abs(initial)


def mean_velocity_z(backend, nodes):
    """Mass-weighted full-step velocity along z of the sites of ``nodes``."""
    sites = np.unique(backend._site_of_node[nodes])
    v = (backend._v + 0.5 * backend._dt * backend._a).reshape(-1, 3)[sites, 2]
    return float(backend._mass[sites] @ v / backend._mass[sites].sum())


def slave_forces(contact_pass):
    """The contact force on each site of the last substep, {site: (3,)}, from the pass's dofs."""
    out: dict[int, np.ndarray] = {}
    for dof, g in zip(contact_pass._prev_dofs, contact_pass._prev_forces, strict=True):
        out.setdefault(int(dof) // 3, np.zeros(3))[int(dof) % 3] += g
    return out


# ------------------------------------------------------------------ FaceContact and boundary_faces
def test_boundary_faces_are_outward_triangles_that_close_the_body():
    mesh = box(3.0, 2.0, 1.0, 3, 2, 1)
    faces = boundary_faces(mesh, np.arange(mesh.n_cells))
    assert faces.shape == (2 * 2 * (6 + 3 + 2), 3)           # 22 squares, two triangles each
    x = mesh.points[faces]
    # Divergence theorem with outward normals: Σ x0·(x1 × x2)/6 is the volume, exactly here.
    assert np.einsum("ij,ij->", x[:, 0], np.cross(x[:, 1], x[:, 2])) / 6 == pytest.approx(6.0, rel=1e-14)
    normal = np.cross(x[:, 1] - x[:, 0], x[:, 2] - x[:, 0])
    assert np.all(np.sum((x.mean(axis=1) - [1.5, 1.0, 0.5]) * normal, axis=1) > 0)   # away from the centre
    # Tetrahedra of the same box: the same surface area and volume.
    tets = box(3.0, 2.0, 1.0, 3, 2, 1, cell_type="tet")
    xt = tets.points[boundary_faces(tets, np.arange(tets.n_cells))]
    area = 0.5 * np.linalg.norm(np.cross(xt[:, 1] - xt[:, 0], xt[:, 2] - xt[:, 0]), axis=1).sum()
    assert area == pytest.approx(2 * (6 + 3 + 2), rel=1e-14)
    # A split-node copy of every cell: the tie shows which faces are inner.
    split = VolumeMesh(mesh.points[mesh.cells].reshape(-1, 3), np.arange(8 * mesh.n_cells).reshape(-1, 8))
    tie = mesh.cells.ravel()
    assert len(boundary_faces(split, np.arange(split.n_cells))) == 2 * 6 * mesh.n_cells
    mapped = tie[boundary_faces(split, np.arange(split.n_cells), tie)]
    assert sorted(map(tuple, mapped.tolist())) == sorted(map(tuple, faces.tolist()))


def test_face_contact_refuses_bad_surfaces():
    tet = [[0, 2, 1], [0, 1, 3], [1, 2, 3], [0, 3, 2]]
    for faces, slaves, match in [
        ([[0, 1]], [5], "shape"),
        ([[0, 1, 1]], [5], "repeats a node"),
        ([[0, 1, 2], [0, 1, 3]], [5], "walked the same way"),
        (tet, [3], "also a master node"),
        (tet, [], "non-empty"),
    ]:
        with pytest.raises(InputError, match=match):
            FaceContact(faces, slaves, name="x")
    with pytest.raises(InputError, match="tolerance"):
        FaceContact(tet, [4], name="x", tolerance=float("nan"))
    # Faces oriented inwards enclose a negative volume.
    mesh = two_columns(H, H, 1, 1, 1)
    inward = FaceContact(boundary_faces(mesh, [0])[:, ::-1], np.unique(mesh.cells[1]), name="x")
    with pytest.raises(InputError, match="enclosing volume"):
        inward.check_mesh(mesh)
    # A contact of edges in a 3D problem, a contact of faces in a 2D run.
    with pytest.raises(InputError, match="problem.contacts.*FaceContact"):
        Problem(mesh, (PMMA,), "solid", contacts=(Contact([[0, 1], [1, 2]], [9], name="edges"),))
    flat = rectangle(2.0, 1.0, 2, 1)
    with pytest.raises(InputError, match="problem.contacts.*Contact"):
        numpy_backend(Problem(flat, (PMMA,), "plane_strain", contacts=(FaceContact([[0, 1, 3]], [5], "faces"),)))
    # An open surface must open along symmetry planes only (here the whole lower half is missing).
    faces = boundary_faces(mesh, [0])
    top = mesh.points[faces][:, :, 2].min(axis=1) > 0.5 * H
    problem = Problem(mesh, (PMMA,), "solid", contacts=(FaceContact(faces[top], np.unique(mesh.cells[1]), "x"),))
    with pytest.raises(InputError, match="an opening along edge"):
        numpy_backend(problem)


# ------------------------------------------------------------------ 1D impacts
@pytest.mark.parametrize("cell_type", ["hex", "tet"])
def test_same_material_impact_stress_separation_momentum_energy(cell_type):
    L_f, V = 2e-3, 10.0
    mesh = two_columns(L_f, 2 * L_f, 2, 20, 40, cell_type=cell_type)
    backend = numpy_backend(column_problem(mesh, [InitialVelocity((0.0, 0.0, -V), group="flyer")]))
    backend.start(0.9 * backend.critical_dt())
    (contact,) = backend.passes()
    T = 2 * L_f / C_D
    p0 = momentum(backend)
    times, pressure, force, drift, error, lateral = [], [], [], 0.0, 0.0, 0.0
    while backend.time < 1.5 * T:
        backend.advance(1)
        times.append(backend.time)
        pressure.append(contact.pressure)
        force.append(contact.normal_force)
        # The z momentum; x and y are held at the lateral faces (their reactions take it).
        drift = max(drift, abs(momentum(backend)[2] - p0[2]) / abs(p0[2]))
        error = max(error, balance_error(backend))
        lateral = max(lateral, float(np.hypot(*contact.surfaces[0].force[:2])) / max(contact.normal_force, 1e-300))
    times, pressure = np.array(times), np.array(pressure)
    plateau = (times > 0.25 * T) & (times < 0.75 * T)
    # ρcV/2 within 2 %: the plateau carries the leapfrog's dispersive ringing behind the front
    # (0.001 % for hexahedra, 0.05 % for tetrahedra after averaging over the middle half).
    assert np.mean(pressure[plateau]) == pytest.approx(PMMA.rho * C_D * V / 2, rel=0.02)
    # Separation when the release returns, 2 L_f/c; dispersion spreads the release front over
    # a few cells (2 of the flyer's 20 cells are 10 % of its length; seen: 3.5 % and 5.3 %).
    t_last = times[np.flatnonzero(np.array(force) > 0)[-1]]
    assert T <= t_last <= 1.1 * T
    # The flyer at rest: what is left is the dispersive tail of the release (a few % of V).
    assert abs(mean_velocity_z(backend, mesh.nodes_of("flyer"))) < 0.03 * V
    assert drift < 1e-10                     # forces in equal and opposite sets: round-off only
    assert error < 1e-10                     # exact bookkeeping: round-off only
    if cell_type == "hex":
        # Flat faces stay flat in uniaxial strain: the force is along z to round-off.
        assert lateral < 1e-12
    # The collision at t = 0 lies in the initial evaluation and a closed pair does no work.
    assert backend.energies().dissipated >= -1e-12 * backend.initial_energy()


def test_rigid_flyer_sees_the_wall_stress():
    # A rigid steel flyer (one site) on a PMMA column: the face stress is Z v of the flyer's v(t).
    L_f, L_t, V = 2e-3, 6e-3, 10.0
    mesh = two_columns(L_f, L_t, 2, 2, 60)
    tie = rigid_tie(None, mesh.cell_groups["flyer"], mesh)
    material = np.r_[np.zeros(len(mesh.cell_groups["flyer"]), int), np.ones(len(mesh.cell_groups["target"]), int)]
    contact = impact_contact(mesh, mesh.cell_groups["flyer"], mesh.cell_groups["target"], name="flyer")
    problem = Problem(mesh, (STEEL, PMMA), "solid", HOLDS + (InitialVelocity((0.0, 0.0, -V), group="flyer"),),
                      tie=tie, material_of_cell=material, contacts=(contact,))
    backend = numpy_backend(problem)
    backend.start(0.9 * backend.critical_dt())
    (contact_pass,) = backend.passes()
    flyer = mesh.nodes_of("flyer")
    site = backend._site_of_node[flyer]
    assert np.all(site == site[0])           # one site: no strain, translation only
    M = backend._mass[site[0]]
    assert M == pytest.approx(STEEL.rho * L_f * H * H, rel=1e-12)
    Z = PMMA.rho * C_D
    rate = Z * H * H / M                     # Z A / M
    worst_v, times, ratio = 0.0, [], []
    while backend.time < 1.9 * L_t / C_D:    # the reflection from the far end returns at 2 L_t/c
        backend.advance(1)
        v = -mean_velocity_z(backend, flyer)
        worst_v = max(worst_v, abs(v - V * math.exp(-rate * backend.time)) / V)
        times.append(backend.time)
        ratio.append(contact_pass.pressure / (Z * v))
    late = np.array(times) > 0.1 * L_t / C_D
    ratio = np.array(ratio)[late]
    # The wall stress Z v: within 1 % on average once the front has left the first cells (the
    # first 6 of 60 carry the start-up ringing, 10 %), within 3 % at every later substep
    # (ringing behind the front; seen 0.8 % and 0.01 % on average).
    assert np.mean(ratio) == pytest.approx(1.0, rel=0.01)
    assert np.abs(ratio - 1).max() < 0.03
    # The target's face node rides with the flyer: half a PMMA cell, 0.2 % of M, so an error up
    # to V e^-1 × 0.2 % in v (seen 0.008 %).
    assert worst_v < 2e-3
    assert balance_error(backend) < 1e-10


def test_recontact_after_erosion_skips_the_killed_sites():
    L_f, V = 2e-3, 100.0
    mesh = two_columns(L_f, 2 * L_f, 2, 10, 20)
    dz = L_f / 10
    backend = numpy_backend(column_problem(mesh, [InitialVelocity((0.0, 0.0, -V), group="flyer")]))
    backend.start(0.9 * backend.critical_dt())
    (contact,) = backend.passes()
    T = 2 * L_f / C_D
    while backend.time < 0.3 * T:
        backend.advance(1)
    assert contact.active_nodes == 9          # the whole face (3 × 3 nodes) in contact
    target = mesh.cell_groups["target"]
    alive = np.ones(mesh.n_cells, dtype=bool)
    alive[target[mesh.points[mesh.cells[target]][:, :, 2].mean(axis=1) > -dz]] = False
    backend.set_alive(alive)
    assert contact.active_nodes == 0          # a gap of one cell opened
    killed_sites = backend._site_of_node[np.setdiff1d(mesh.nodes_of("target"), np.unique(mesh.cells[alive]))]
    assert killed_sites.size == 9 and np.all(backend._mass[killed_sites] == 0)
    p_kill, d_kill = momentum(backend)[2], backend.energies().dissipated
    flyer_front = mesh.nodes_of("flyer")[np.isclose(mesh.points[mesh.nodes_of("flyer"), 2], 0.0)]
    exposed = np.unique(mesh.cells[target[alive[target]]])
    t_kill, touched_at, most = backend.time, None, 0
    while backend.time < t_kill + 4 * dz / V:
        backend.advance(1)
        if touched_at is None and contact.active_nodes:
            touched_at = backend.time
        most = max(most, contact.active_nodes)
        z = mesh.points[:, 2] + backend.nodal_field("displacement")[:, 2]
        # No target node above the flyer's front face (beyond round-off of the positions).
        assert z[exposed].max() <= z[flyer_front].min() + 1e-12 * dz
        # The massless sites of the killed cells get no force and are no pair.
        assert not np.isin(killed_sites, list(slave_forces(contact))).any()
        assert np.all(backend._mass[backend._site_of_node[contact.surfaces[0].active_node_ids()]] > 0)
        assert abs(momentum(backend)[2] - p_kill) < 1e-10 * abs(p_kill)
        assert balance_error(backend) < 1e-10
    # The released front moves at about V, the new face at about 0: the gap of one cell closes
    # after about dz/V (release waves and ringing: within a factor 2).
    assert touched_at is not None and 0.5 * dz / V < touched_at - t_kill < 2 * dz / V
    assert most == 9                          # the exposed face caught whole
    # The re-impact is inelastic: it takes energy out (positive, far above round-off).
    assert backend.energies().dissipated - d_kill > 1e-6 * backend.initial_energy()


def test_free_cubes_meeting_rim_to_rim_take_energy_out():
    # Two equal cubes with free sides: their rims meet node on node and bulge alike, so the
    # target's rim nodes end up on the flyer's side edges, behind the plane of its nose but not
    # inside it. They must not be pushed back through the rim (that would do work on them).
    cubes = [box(1e-3, 1e-3, 1e-3, 3, 3, 3, origin=(0.0, 0.0, z)) for z in (1e-3, 0.0)]
    k, n = cubes[0].n_nodes, cubes[0].n_cells
    mesh = VolumeMesh(np.vstack([c.points for c in cubes]), np.vstack([cubes[0].cells, cubes[1].cells + k]),
                      cell_groups={"flyer": np.arange(n)})
    contact = impact_contact(mesh, np.arange(n), n + np.arange(n), name="flyer")
    backend = numpy_backend(Problem(mesh, (STEEL,), "solid", (InitialVelocity((0.0, 0.0, -10.0), group="flyer"),),
                                    contacts=(contact,)))
    backend.start(0.5 * backend.critical_dt())
    (contact_pass,) = backend.passes()
    initial, p0 = backend.initial_energy(), momentum(backend)
    lowest = 0.0
    for _ in range(300):
        backend.advance(1)
        lowest = min(lowest, contact_pass.dissipated)
        assert balance_error(backend) < 1e-10
    # Never below zero but for a pair that opens and closes within one substep (a slightly
    # negative increment, see icrit.model.contact; seen -3e-9 of the initial energy here,
    # -15 % without the rule). The impact at t = 0 is part of the initial energy.
    assert lowest >= -1e-8 * initial
    assert np.linalg.norm(momentum(backend) - p0) < 1e-10 * np.linalg.norm(p0)     # free bodies
    assert contact_pass.surfaces[0].relative_penetration < 1e-6


# ------------------------------------------------------------------ sliding on an inclined face
def test_block_sliding_on_an_inclined_rigid_face_feels_only_the_normal_force():
    # A rigid base (master) and an elastic block on it (slaves), the pair turned by 30° about y;
    # the block moves along the face and into it. Frictionless: the force on every slave site
    # is along the face normal and pushes (λ >= 0); the block's tangential momentum stays.
    base = box(4 * H, 2 * H, H, 4, 2, 1, origin=(0.0, 0.0, -H))
    block = box(H, H, H, 2, 2, 2, origin=(1.5 * H, 0.5 * H, 0.0))
    k = base.n_nodes
    angle = math.radians(30.0)
    turn = np.array([[math.cos(angle), 0.0, math.sin(angle)], [0.0, 1.0, 0.0],
                     [-math.sin(angle), 0.0, math.cos(angle)]])
    points = np.vstack([base.points, block.points]) @ turn.T
    mesh = VolumeMesh(points, np.vstack([base.cells, block.cells + k]),
                      cell_groups={"base": np.arange(base.n_cells), "block": base.n_cells + np.arange(8)})
    normal, along, across = turn[:, 2], turn[:, 0], turn[:, 1]
    contact = impact_contact(mesh, mesh.cell_groups["base"], mesh.cell_groups["block"], name="slope")
    tie = rigid_tie(None, mesh.cell_groups["base"], mesh)
    velocity = 5.0 * along + 1.0 * across - 2.0 * normal
    problem = Problem(mesh, (STEEL,), "solid", (InitialVelocity(tuple(velocity), group="block"),),
                      tie=tie, contacts=(contact,))
    backend = numpy_backend(problem)
    backend.start(0.9 * backend.critical_dt())
    (contact_pass,) = backend.passes()
    block_sites = np.unique(backend._site_of_node[mesh.nodes_of("block")])
    base_site = backend._site_of_node[0]
    p0, b0 = momentum(backend), momentum(backend, block_sites)
    scale = np.linalg.norm(b0)
    pushes = 0
    for _ in range(200):
        backend.advance(1)
        forces = slave_forces(contact_pass)
        for site, g in forces.items():
            if site == base_site:
                continue
            size = np.linalg.norm(g)
            pushes += 1
            assert g @ normal >= 0.0                                       # λ >= 0: it pushes
            assert np.linalg.norm(g - (g @ normal) * normal) <= 1e-12 * size   # along n: round-off
        # No external force; frictionless: no tangential change of the block's momentum. Round-off
        # of sums of many site forces over 200 substeps (seen ~1e-12 of the block's momentum).
        assert np.linalg.norm(momentum(backend) - p0) < 1e-10 * scale
        p_block = momentum(backend, block_sites)
        for t in (along, across):
            assert abs((p_block - b0) @ t) < 1e-10 * scale
        assert balance_error(backend) < 1e-10
    # The face stopped the block's normal motion (and the elastic block bounced back).
    assert pushes > 0 and (momentum(backend, block_sites) - b0) @ normal > -0.5 * (b0 @ normal)
    # It slid: the block's centre moved along the face by about 5 m/s × the time.
    u = backend.nodal_field("displacement")[mesh.nodes_of("block")].mean(axis=0)
    assert u @ along == pytest.approx(5.0 * backend.time, rel=0.05)


# ------------------------------------------------------------------ tunnelling and overlap
def test_a_pair_that_no_force_can_separate_is_reported_as_tunnelling():
    # The flyer is driven and the target's top face held in z: nothing can move apart.
    mesh = two_columns(1e-3, 2e-3, 1, 5, 10)
    loads = [PrescribedVelocity("flyer", 2, Constant(-100.0)), Symmetry("target_top", 2)]
    backend = numpy_backend(column_problem(mesh, loads))
    backend.start(0.9 * backend.critical_dt())
    with pytest.raises(StabilityError) as info:
        for _ in range(1000):
            backend.advance(1)
    message = str(info.value)
    node = int(message.split("slave node ")[1].split()[0])
    assert node in mesh.nodes_of("target_top")
    assert "contact 'flyer'" in message and "behind the master surface" in message
    # It stops once the depth passes the tolerance (0.1 of the triangle's longest edge, the
    # diagonal of the flyer's square face), within two substeps, not later.
    assert 0.1 * H * math.sqrt(2) < 100.0 * backend.time < 0.1 * H * math.sqrt(2) + 2 * 100.0 * backend._dt


def test_bodies_that_overlap_at_start_are_refused():
    mesh = two_columns(1e-3, 2e-3, 1, 5, 10, gap=-0.3 * H)      # beyond the tolerance (0.1 × 1.41 H)
    backend = numpy_backend(column_problem(mesh, [InitialVelocity((0.0, 0.0, -1.0), group="flyer")]))
    with pytest.raises(InputError, match="contact 'flyer'.*inside the master body at t = 0"):
        backend.start(0.9 * backend.critical_dt())


# ------------------------------------------------------------------ a quarter model
def quarter_cylinder(radius, length, n_r, n_z, z0):
    """A quarter of a cylinder (x, y >= 0) of hexahedra: a box [0, R]² squeezed onto the disc."""
    mesh = box(radius, radius, length, n_r, n_r, n_z, origin=(0.0, 0.0, z0))
    p = mesh.points.copy()
    r = np.hypot(p[:, 0], p[:, 1])
    scale = np.divide(np.maximum(p[:, 0], p[:, 1]), r, out=np.ones_like(r), where=r > 0)
    p[:, :2] *= scale[:, None]
    return VolumeMesh(p, mesh.cells, face_groups={k: mesh.face_groups[k] for k in ("xmin", "ymin")})


def quarter_model(R=1e-3):
    """A quarter-cylinder steel impactor (4 × 4 × 4 cells) at 200 m/s on a PMMA plate (12 × 12 × 6
    cells), both held on x = 0 and y = 0; returns the problem and the impactor's node count."""
    impactor = quarter_cylinder(R, R, 4, 4, 0.0)
    plate = box(2 * R, 2 * R, R, 12, 12, 6, origin=(0.0, 0.0, -R))
    k = impactor.n_nodes
    groups = {side: np.vstack([impactor.face_groups[side], plate.face_groups[side] + k]) for side in ("xmin", "ymin")}
    mesh = VolumeMesh(np.vstack([impactor.points, plate.points]), np.vstack([impactor.cells, plate.cells + k]),
                      face_groups=groups,
                      cell_groups={"impactor": np.arange(impactor.n_cells),
                                   "plate": impactor.n_cells + np.arange(plate.n_cells)})
    contact = impact_contact(mesh, mesh.cell_groups["impactor"], mesh.cell_groups["plate"], name="nose")
    problem = Problem(mesh, (STEEL, PMMA), "solid",
                      (Symmetry("xmin", 0), Symmetry("ymin", 1), InitialVelocity((0.0, 0.0, -200.0), group="impactor")),
                      material_of_cell=np.r_[np.zeros(impactor.n_cells, int), np.ones(plate.n_cells, int)],
                      contacts=(contact,))
    return problem, k


def test_quarter_model_catches_the_nodes_on_its_symmetry_planes():
    R = 1e-3
    problem, k = quarter_model(R)
    mesh, contact = problem.mesh, problem.contacts[0]
    plate_points = mesh.points[k:]
    backend = numpy_backend(problem)
    backend.start(0.9 * backend.critical_dt())
    (contact_pass,) = backend.passes()
    surface = contact_pass.surfaces[0]
    # The impactor's faces on x = 0 and y = 0 (4 × 4 squares each, two triangles a square) are no
    # surface: only its nose, side and back remain.
    assert len(contact.master_faces) - len(surface._f_loc) == 2 * 4 * 4 * 2
    points = mesh.points
    nose = np.flatnonzero(np.isclose(points[:k, 2], 0.0))
    plate_top = k + np.flatnonzero(np.isclose(plate_points[:, 2], 0.0))
    on_plane = {c: plate_top[np.isclose(points[plate_top, c], 0.0) & (points[plate_top, 1 - c] < 0.9 * R)]
                for c in (0, 1)}
    caught = set()
    for _ in range(60):
        backend.advance(1)
        x = points + backend.nodal_field("displacement")
        caught |= set(surface.active_node_ids().tolist())
        for c in (0, 1):
            # Along the plane the nose is the polyline of its nodes on it: no plate node above it.
            edge = nose[np.isclose(points[nose, c], 0.0)]
            edge = edge[np.argsort(x[edge, 1 - c])]
            below = np.interp(x[on_plane[c], 1 - c], x[edge, 1 - c], x[edge, 2])
            # The residual of the linearised constraint (second order in the corrections).
            assert np.all(x[on_plane[c], 2] <= below + 1e-6 * R / 4)
        # The residual of the linearised constraint, second order in the corrections (seen 1e-6).
        assert surface.relative_penetration < 1e-5
        assert balance_error(backend) < 1e-10
    # The plate nodes on both planes under the nose carried forces.
    for c in (0, 1):
        assert set(on_plane[c].tolist()) <= caught
    assert contact_pass.normal_force > 0 and surface.force[2] < 0   # the plate pushed down


def test_dormant_cells_and_checkpoints_repeat_the_3d_run():
    problem, _ = quarter_model()
    runs = []
    for skip in (False, True):
        backend = get_backend("numpy")(problem, tempfile.mkdtemp(), {"skip_dormant": skip})
        backend.start(0.9 * backend.critical_dt())
        backend.advance(20)
        if skip:
            assert backend.skips_dormant_cells()
            state = backend.checkpoint()
        backend.advance(20)
        runs.append((backend.nodal_field("displacement").copy(), backend.energies(), backend.passes()[0].normal_force))
    scale = np.abs(runs[0][0]).max()
    # Skipped cells are at rest and carry no force: the runs differ by round-off (summation order).
    assert np.abs(runs[0][0] - runs[1][0]).max() < 1e-9 * scale
    assert runs[1][1].dissipated == pytest.approx(runs[0][1].dissipated, rel=1e-9)
    # A restored checkpoint repeats the run exactly.
    backend.restore(state)
    backend.advance(20)
    assert np.array_equal(backend.nodal_field("displacement"), runs[1][0])
    assert backend.energies() == runs[1][1] and backend.passes()[0].normal_force == runs[1][2]


# ------------------------------------------------------------------ backends without 3D contact
@pytest.mark.parametrize("name", ["getdp", "freefem"])
def test_external_backends_refuse_3d_contacts(name):
    # 3D contact is the numpy backend's: the others refuse it, naming the contact (tetrahedra, which
    # FreeFEM solves in 3D, so that the refusal is the contact's).
    mesh = two_columns(1e-3, 2e-3, 1, 2, 2, cell_type="tet")
    problem = column_problem(mesh, [InitialVelocity((0.0, 0.0, -1.0), group="flyer")])
    with pytest.raises(InputError, match="contact"):
        get_backend(name)(problem, tempfile.mkdtemp())
