"""Couple sets on solid meshes: split hexahedra and tetrahedra, releases by planes, element death.

Exact identities: a split box with its ties is the conforming box (same tied system, sums in
another order); a release conserves Σ m v and carries u over; the structured box has closed-form
candidate counts; the split faces cover the box's surface.
"""

from __future__ import annotations

import numpy as np
import pytest
from test_numpy_backend import MATERIAL, SAFETY, H, NumpyBackend, P
from test_solid_backend import velocity_3d

from icrit.discrete.couples import CoupleSets, coincident_tie
from icrit.discrete.fem3d import node_masses3d
from icrit.errors import InputError
from icrit.model.loads import InitialVelocity, Pressure, Symmetry, Trapezoid
from icrit.model.mesh import rectangle
from icrit.model.meshing import split_nodes
from icrit.model.problem import Problem
from icrit.model.volume_mesh import VolumeMesh, box

C_D = MATERIAL.c_d("plane_strain")              # sqrt((λ+2μ)/ρ): the dilatational speed in 3D too


def split_box(n=(3, 3, 3), cell_type="hex", size=None):
    """A box of n cells a side (1 m each unless ``size``), every cell with nodes of its own."""
    size = size or tuple(float(k) for k in n)
    mesh, tie = split_nodes(box(*size, *n, cell_type=cell_type))
    return mesh, CoupleSets(mesh, tie)


def owner_of_node(mesh):
    """In a fully split mesh every node belongs to exactly one cell."""
    owner = np.full(mesh.n_nodes, -1)
    owner[mesh.cells.ravel()] = np.repeat(np.arange(mesh.n_cells), mesh.nodes_per_cell)
    return owner


def site_at(sets, point):
    """The site whose position is ``point`` (before any release)."""
    distance = np.linalg.norm(sets.positions - np.asarray(point, float), axis=1)
    return int(sets.tie[int(np.argmin(distance))])


def octants_at(sets, point):
    """Sets of the nodes at ``point``, each a sorted tuple of the octants of its nodes' cells
    ('---' .. '+++', the signs of the cell centroid's offset in x, y, z)."""
    mesh = sets.mesh
    at = np.flatnonzero(np.linalg.norm(mesh.points - np.asarray(point, float), axis=1) == 0)
    offset = mesh.centroids()[owner_of_node(mesh)[at]] - np.asarray(point, float)
    label = {int(n): "".join("+" if d > 0 else "-" for d in row) for n, row in zip(at, offset, strict=True)}
    groups: dict = {}
    for n in at.tolist():
        groups.setdefault(int(sets.tie[n]), []).append(label[n])
    return sorted(tuple(sorted(g)) for g in groups.values())


def sides_fixed(groups, axes):
    """Does every group lie on one side of the planes through the point normal to ``axes``?"""
    return all(len({label[a] for label in g}) == 1 for g in groups for a in axes)


def assert_bookkeeping(sets):
    """``tie`` is a valid site labelling whose sets hold coincident nodes only."""
    tie = sets.tie
    assert np.array_equal(tie[tie], tie) and np.all(tie <= np.arange(len(tie)))
    assert np.array_equal(np.unique(tie), sets.sites())
    assert np.array_equal(sets.positions, sets.positions[tie])      # exact copies: zero distance


def face_area(mesh, faces):
    """Area of planar quads (half the cross product of the diagonals) or triangles."""
    xyz = mesh.points[faces]
    if faces.shape[1] == 4:
        cross = np.cross(xyz[:, 2] - xyz[:, 0], xyz[:, 3] - xyz[:, 1])
    else:
        cross = np.cross(xyz[:, 1] - xyz[:, 0], xyz[:, 2] - xyz[:, 0])
    return 0.5 * float(np.linalg.norm(cross, axis=1).sum())


# ---------------------------------------------------------------- split_nodes
@pytest.mark.parametrize("cell_type, around_interior_node", [("hex", 8), ("tet", 24)])
def test_split_nodes_on_a_box(cell_type, around_interior_node):
    lx, ly, lz = 3.0, 2.0, 2.0
    plain = box(lx, ly, lz, 3, 2, 2, cell_type=cell_type)
    middle = int(np.flatnonzero(np.all(plain.points == [1.0, 1.0, 1.0], axis=1))[0])
    base = VolumeMesh(plain.points, plain.cells, cell_type, face_groups=plain.face_groups,
                      cell_groups=plain.cell_groups, node_groups={"corner": [0], "middle": [middle]})
    mesh, tie = split_nodes(base)
    assert isinstance(mesh, VolumeMesh) and mesh.cell_type == cell_type
    # Every cell has private nodes.
    assert mesh.n_nodes == mesh.n_cells * mesh.nodes_per_cell
    assert len(np.unique(mesh.cells)) == mesh.n_nodes
    assert np.array_equal(tie[: base.n_nodes], np.arange(base.n_nodes))
    assert np.array_equal(mesh.points, base.points[tie])               # copies sit on their originals
    assert np.array_equal(mesh.cell_volumes(), base.cell_volumes())    # the same cells, bit for bit
    # The tie groups coincident nodes, and only them: the groups of coincident points.
    assert np.array_equal(coincident_tie(mesh.points, 1e-9), tie)
    assert np.count_nonzero(tie == middle) == around_interior_node
    # Face groups: the same faces in the same node order, on the owning cell's nodes (the split
    # VolumeMesh checked them against its cells' outward faces), covering the surface.
    areas = {"x": ly * lz, "y": lx * lz, "z": lx * ly}
    for name, faces in base.face_groups.items():
        assert np.array_equal(mesh.points[mesh.face_groups[name]], base.points[faces])
        # Sums of a few products of exact grid coordinates: round-off of order 1e-15.
        assert face_area(mesh, mesh.face_groups[name]) == pytest.approx(areas[name[0]], rel=1e-14)
    cells_of_faces = owner_of_node(mesh)[mesh.face_groups["xmin"]]
    assert np.all(cells_of_faces == cells_of_faces[:, :1])             # each face on one cell's nodes
    # Node groups list every copy.
    assert np.array_equal(mesh.node_groups["middle"], np.flatnonzero(tie == middle))
    assert np.array_equal(mesh.node_groups["corner"], np.flatnonzero(tie == 0))
    problem = Problem(mesh, (MATERIAL,), "solid", tie=tie)
    assert np.array_equal(problem.tie, tie)
    assert np.array_equal(CoupleSets(mesh, tie).tie, tie)


def test_split_a_region_of_a_box_keeps_the_rest_conforming():
    base = box(4.0, 2.0, 2.0, 4, 2, 2)
    region = np.flatnonzero(base.centroids()[:, 0] > 2.0)              # the half x > 2
    mesh, tie = split_nodes(base, region)
    outside = np.setdiff1d(np.arange(base.n_cells), region)
    assert np.array_equal(mesh.cells[outside], base.cells[outside])
    counts = np.bincount(mesh.cells.ravel(), minlength=mesh.n_nodes)
    assert np.all(counts[mesh.cells[region]] == 1)                      # private nodes
    # The 3 × 3 nodes of the plane x = 2 stay with the other half; the 2 × 3 × 3 nodes with
    # x > 2 are kept once by their first region cell: every other region corner is a copy.
    assert mesh.n_nodes == base.n_nodes + 8 * len(region) - 2 * 3 * 3
    sets = CoupleSets(mesh, tie)
    interface = site_at(sets, (2.0, 1.0, 1.0))
    # The original node still joins the four cells x < 2, on both sides of the planes y = 1 and
    # z = 1: only x separates it from the four region cells' copies, which can split further.
    assert len(sets.nodes_of(interface)) == 5 and sets.splits_left(interface) == ("x", "both")
    right = [s for s in sets.release([interface], "x")[0].new_sites if s != interface][0]
    assert len(sets.nodes_of(right)) == 4 and sets.splits_left(right) == ("y", "z", "both")
    assert np.array_equal(split_nodes(base, np.isin(np.arange(base.n_cells), region))[1], tie)


def test_a_split_box_steps_like_the_conforming_box(tmp_path):
    # Before any release the tied split mesh is the conforming mesh: the same masses and forces
    # per site, summed in another order.
    conforming = box(4 * H, 3 * H, 2 * H, 4, 3, 2)
    split, tie = split_nodes(conforming)
    pulse = Trapezoid(P, 2 * H / C_D, 3 * H / C_D, 2 * H / C_D)
    loads = (Pressure("xmax", pulse), Symmetry("xmin", 0), InitialVelocity(velocity_3d))
    runs = []
    for mesh, mesh_tie in ((conforming, None), (split, tie)):
        backend = NumpyBackend(Problem(mesh, (MATERIAL,), "solid", loads, tie=mesh_tie), tmp_path)
        backend.watch(None, ("xx", "yy", "zz", "yz", "xz", "xy"))
        runs.append(backend)
    # The same tied system: the same stability limit (Lanczos to 1e-10).
    assert runs[1].critical_dt() == pytest.approx(runs[0].critical_dt(), rel=1e-9)
    dt = SAFETY * runs[0].critical_dt()
    for backend in runs:
        backend.start(dt)
        backend.advance(150)
    u0, u1 = (b.nodal_field("displacement") for b in runs)
    v0, v1 = (b.nodal_field("velocity") for b in runs)
    # Sums in another order, accumulated over 150 substeps: round-off, which grows about linearly
    # with the substeps (relative to the largest value, seen: u 1e-14, v and stresses 3e-13).
    np.testing.assert_allclose(u1, u0[tie], rtol=0, atol=1e-12 * np.abs(u0).max())
    np.testing.assert_allclose(v1, v0[tie], rtol=0, atol=1e-11 * np.abs(v0).max())
    s0, s1 = (b.element_stress() for b in runs)
    np.testing.assert_allclose(s1, s0, rtol=0, atol=1e-11 * np.abs(s0).max())
    assert np.abs(u0).max() > 0 and np.abs(s0).max() > 0
    e0, e1 = runs[0].energies(), runs[1].energies()
    # The same round-off in the energies (seen: strain energy 4e-13 relative).
    for name in ("kinetic", "strain", "external"):
        assert getattr(e1, name) == pytest.approx(getattr(e0, name), rel=1e-11), name


# ---------------------------------------------------------------- releases by planes
def test_interior_hex_set_halves_quarters_and_singles():
    mesh, sets = split_box((2, 2, 2))
    point = (1.0, 1.0, 1.0)
    centre = site_at(sets, point)
    assert len(sets.nodes_of(centre)) == 8
    assert sets.splits_left(centre) == ("x", "y", "z", "both")
    assert all(centre in sets.candidates(d) for d in ("x", "y", "z", "both"))
    records = sets.release([centre], "z")
    assert len(records) == 1 and records[0].direction == "z" and records[0].position == point
    halves = records[0].new_sites
    assert [len(sets.nodes_of(s)) for s in halves] == [4, 4]
    groups = octants_at(sets, point)
    assert len(groups) == 2 and sides_fixed(groups, [2]) and not sides_fixed(groups, [0])
    for s in halves:
        assert sets.splits_left(s) == ("x", "y", "both")
        assert s not in sets.candidates("z") and s in sets.candidates("x")
    assert sets.release(halves, "z") == []                               # already apart in z
    # The second direction splits each half: quarters.
    records = sets.release(halves, "x")
    quarters = [s for r in records for s in r.new_sites]
    assert len(records) == 2 and sorted(len(sets.nodes_of(s)) for s in quarters) == [2, 2, 2, 2]
    groups = octants_at(sets, point)
    assert len(groups) == 4 and sides_fixed(groups, [0, 2]) and not sides_fixed(groups, [1])
    assert all(sets.splits_left(s) == ("y", "both") for s in quarters)
    records = sets.release(quarters, "y")
    groups = octants_at(sets, point)
    assert len(records) == 4 and len(groups) == 8 and all(len(g) == 1 for g in groups)
    assert sets.splits_left(centre) == ()
    assert_bookkeeping(sets)
    # "all" at once: 8 sites in one record.
    _, fresh = split_box((2, 2, 2))
    records = fresh.release([centre], "all")
    assert [r.direction for r in records] == ["both"] and len(records[0].new_sites) == 8
    assert octants_at(fresh, point) == octants_at(sets, point)


def test_candidates_count_on_a_structured_box():
    nx, ny, nz = 4, 3, 2
    _, sets = split_box((nx, ny, nz))
    # A plane split needs cells on both sides: every site off the two faces normal to it.
    assert len(sets.candidates("x")) == (nx - 1) * (ny + 1) * (nz + 1)
    assert len(sets.candidates("y")) == (nx + 1) * (ny - 1) * (nz + 1)
    assert len(sets.candidates("z")) == (nx + 1) * (ny + 1) * (nz - 1)
    assert len(sets.candidates("both")) == (nx + 1) * (ny + 1) * (nz + 1) - 8   # all but the corners
    edge = site_at(sets, (1.0, 0.0, 0.0))          # on the box's edge along x: two cells, x only
    assert len(sets.nodes_of(edge)) == 2 and sets.splits_left(edge) == ("x", "both")
    face = site_at(sets, (1.0, 1.0, 0.0))          # on the face z = 0: four cells above it
    assert sets.splits_left(face) == ("x", "y", "both") and sets.release([face], "z") == []


def test_interior_tet_set_splits_by_octants():
    mesh, sets = split_box((2, 2, 2), "tet")
    point = (1.0, 1.0, 1.0)
    centre = site_at(sets, point)
    assert len(sets.nodes_of(centre)) == 24          # 6 tetrahedra per cube at its 0-6 diagonal, 2 elsewhere
    parts = [centre]
    for direction in ("x", "y", "z"):
        parts = [s for r in sets.release(parts, direction) for s in r.new_sites]
    # Every tetrahedron lies in one octant around the node (no centroid on a plane): 8 sets.
    groups = octants_at(sets, point)
    assert len(groups) == 8 and all(len(set(g)) == 1 for g in groups)
    assert sorted(len(g) for g in groups) == [2, 2, 2, 2, 2, 2, 6, 6]
    big = [s for s in parts if len(sets.nodes_of(s)) == 6]
    assert all(sets.splits_left(s) == ("both",) for s in big)
    assert len(sets.release(big, "both")[0].new_sites) == 6
    assert_bookkeeping(sets)


def test_tet_centroid_on_the_split_plane_goes_to_the_positive_side():
    # The cube [-1, 1]³ as 24 tetrahedra around the origin: one per (face, edge of that face),
    # on the origin, the face centre and the edge's two corners. A tetrahedron on an edge
    # parallel to x of a face normal to y or z has its centroid at x = 0 exactly.
    corners = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], float)
    centres = np.vstack([np.eye(3), -np.eye(3)])
    points = np.vstack([np.zeros(3), centres, corners])
    tets = []
    for f, centre in enumerate(centres):
        on_face = np.flatnonzero(corners @ centre == 1)
        for a in on_face:
            for b in on_face:
                if a < b and np.count_nonzero(corners[a] != corners[b]) == 1:    # an edge of the face
                    tets.append([0, 1 + f, 7 + a, 7 + b])
    tets = np.array(tets)
    xyz = points[tets]
    negative = np.einsum("ij,ij->i", xyz[:, 1] - xyz[:, 0], np.cross(xyz[:, 2] - xyz[:, 0], xyz[:, 3] - xyz[:, 0])) < 0
    tets[negative] = tets[negative][:, [0, 2, 1, 3]]
    mesh, tie = split_nodes(VolumeMesh(points, tets, "tet"))
    owner = owner_of_node(mesh)
    centroid = mesh.centroids()
    for axis, direction in enumerate("xyz"):
        sets = CoupleSets(mesh, tie)
        assert len(sets.nodes_of(0)) == 24
        parts = sets.release([0], direction)[0].new_sites
        sides = [centroid[owner[sets.nodes_of(s)], axis] for s in parts]
        on_plane = np.abs(centroid[:, axis]) == 0
        assert np.count_nonzero(on_plane) == 8
        # The negative part: the 4 tetrahedra of the face -axis and one per face normal to another
        # axis; the positive part takes the 8 on the plane with the 8 of x_axis > 0.
        negative, positive = sorted(sides, key=len)
        assert len(negative) == 8 and np.all(negative < 0)
        assert len(positive) == 16 and np.count_nonzero(positive == 0) == 8 and np.all(positive >= 0)


@pytest.mark.parametrize("cell_type", ["hex", "tet"])
def test_random_releases_keep_sets_on_one_side(cell_type):
    rng = np.random.default_rng(11)
    mesh, sets = split_box((3, 3, 2), cell_type)
    owner = owner_of_node(mesh)
    centroids = mesh.centroids()
    for _ in range(20):
        direction = str(rng.choice(["x", "y", "z", "both"]))
        sites = sets.sites()
        chosen = rng.choice(sites, size=max(1, len(sites) // 8), replace=False)
        can = sets.can_split(chosen, direction)
        records = sets.release(chosen, direction)
        assert [r.site for r in records] == sorted(chosen[can].tolist())
        for r in records:
            if direction == "both":
                assert all(len(sets.nodes_of(s)) == 1 for s in r.new_sites)
                continue
            axis = "xyz".index(direction)
            for s in r.new_sites:
                offset = centroids[owner[sets.nodes_of(s)], axis] - sets.position(s)[axis]
                assert np.all(offset > 0) or np.all(offset < 0)
                assert direction not in sets.splits_left(s)
    assert_bookkeeping(sets)


def test_averaging_in_3d_follows_releases():
    rng = np.random.default_rng(5)
    mesh, sets = split_box((3, 2, 2))
    values = rng.standard_normal(mesh.n_cells)
    for step in range(3):
        for direction in ("x", "y", "z", "both"):
            A, candidates = sets.averaging_operator(direction), sets.candidates(direction)
            assert A.shape == (len(candidates), mesh.n_cells)
            for i, s in enumerate(candidates):
                # A mean of at most 8 numbers of order 1: round-off.
                assert A[i] @ values == pytest.approx(values[sets.cells_of(s)].mean(), abs=1e-14)
            np.testing.assert_allclose(sets.set_means(values, direction), A @ values, rtol=0, atol=1e-14)
            cells = rng.choice(mesh.n_cells, 3, replace=False)
            sites, rows = sets.averaging_rows(direction, cells)
            same = A[np.searchsorted(candidates, sites)]
            # The same rows entry for entry: the products are equal bit for bit.
            assert np.array_equal((same @ values), rows @ values)
        sets.release(sets.candidates("xyz"[step])[::2], "xyz"[step])


def test_state_round_trip_and_mass_weighted_merge():
    rng = np.random.default_rng(2)
    mesh, sets = split_box((2, 2, 2))
    saved, tie = sets.state(), sets.tie
    sets.release(sets.sites(), "z")
    sets.release(sets.sites(), "x")
    assert sets.n_sites > len(np.unique(tie))
    sets.set_state(saved)
    assert np.array_equal(sets.tie, tie) and sets.history == []
    assert sets.splits_left(site_at(sets, (1.0, 1.0, 1.0))) == ("x", "y", "z", "both")
    mass = rng.uniform(0.5, 2.0, mesh.n_nodes)
    velocity = rng.normal(size=(mesh.n_nodes, 3))
    merged = sets.merge_nodal(velocity, mass)
    # Momentum of a merge: round-off of a sum of 64 terms of order 1.
    np.testing.assert_allclose(mass @ merged, mass @ velocity, rtol=0, atol=1e-12)
    assert np.array_equal(merged, merged[sets.tie])


def test_release_conserves_momentum_and_carries_the_state(tmp_path):
    conforming = box(6 * H, 3 * H, 2 * H, 6, 3, 2)
    mesh, tie = split_nodes(conforming)
    sets = CoupleSets(mesh, tie)
    pulse = Trapezoid(P, 2 * H / C_D, 3 * H / C_D, 2 * H / C_D)
    loads = (Pressure("xmin", pulse), InitialVelocity(velocity_3d))
    backend = NumpyBackend(Problem(mesh, (MATERIAL,), "solid", loads, tie=tie), tmp_path)
    backend.start(SAFETY * backend.critical_dt(released=True))
    backend.advance(60)
    m = node_masses3d(mesh, MATERIAL.rho)
    # Split every set of the plane x = 3 h into its left and right parts, and those of the
    # line x = 3 h, z = h into quarters (two successive releases).
    plane = np.flatnonzero(np.abs(sets.positions[:, 0] - 3 * H) < 1e-9 * H)
    on_plane = np.unique(sets.tie[plane])
    records = sets.release(on_plane, "x")
    line = [s for r in records for s in r.new_sites if abs(sets.position(s)[2] - H) < 1e-9 * H]
    records += sets.release(line, "z")
    assert len(records) == len(on_plane) + len(line) and len(line) == 2 * 4     # 4 sites on the line, halved
    u0, v0 = backend.nodal_field("displacement"), backend.nodal_field("velocity")
    energy0 = backend.energies().conserved
    backend.set_tie(sets.tie)
    u1, v1 = backend.nodal_field("displacement"), backend.nodal_field("velocity")
    # Σ m v is unchanged to round-off: masses and forces of a split site add up to the old ones.
    np.testing.assert_allclose(m @ v1, m @ v0, rtol=0, atol=1e-14 * (m @ np.abs(v0)).max())
    assert np.array_equal(u1, u0)
    moved = np.flatnonzero(np.any(v1 != v0, axis=1))
    assert moved.size > 0 and np.all(np.isin(tie[moved], on_plane))      # only nodes of split sets
    # A release books no energy: u, v and the forces of every node are carried over.
    assert abs(backend.energies().released) <= 1e-12 * energy0
    # The released plane opens under the later motion and the energy balance still holds.
    e = backend.energies()
    before = e.conserved + e.released - e.external
    backend.advance(200)
    u = backend.nodal_field("displacement")
    gap = max(np.ptp(u[tie == s], axis=0).max() for s in on_plane)
    assert gap > 1e-6 * np.abs(u).max()
    e = backend.energies()
    # The leapfrog energy balance: exact up to round-off over 200 substeps.
    assert e.conserved + e.released - e.external == pytest.approx(before, rel=1e-10)


# ---------------------------------------------------------------- element death
def test_kill_in_3d_makes_dead_nodes_private():
    mesh, sets = split_box((3, 3, 3))
    cell = int(np.flatnonzero(np.all(mesh.centroids() == 1.5, axis=1))[0])     # the middle cell
    corner_sites = sets.tie[mesh.cells[cell]]
    alive = sets.kill([cell])
    assert alive.sum() == mesh.n_cells - 1 and not alive[cell]
    for n in mesh.cells[cell]:
        assert sets.nodes_of(int(sets.tie[n])).tolist() == [n]               # alone
    for s in corner_sites:
        at = np.flatnonzero(np.all(mesh.points == mesh.points[s], axis=1))
        remaining = {int(sets.tie[n]) for n in at if n not in mesh.cells[cell]}
        assert len(remaining) == 1 and len(at) == 8                          # the 7 others stay tied
        assert cell not in sets.cells_of(remaining.pop())
    assert len([r for r in sets.history if r.direction == "kill"]) == 8
    for d in ("x", "y", "z", "both"):
        assert sets.averaging_operator(d)[:, cell].nnz == 0
    assert np.array_equal(sets.kill([cell]), alive) and len(sets.history) == 8
    assert_bookkeeping(sets)


def test_kill_all_cells_of_a_shared_node_of_a_partly_split_box():
    base = box(2.0, 2.0, 2.0, 2, 2, 2)
    below = np.flatnonzero(base.centroids()[:, 2] < 1.0)
    mesh, tie = split_nodes(base, np.setdiff1d(np.arange(base.n_cells), below))
    sets = CoupleSets(mesh, tie)
    centre = site_at(sets, (1.0, 1.0, 1.0))
    # The original node joins the four cells below (conforming); the four above have copies.
    assert len(sets.nodes_of(centre)) == 5 and sets.splits_left(centre) == ("z", "both")
    sets.kill(below)
    # The original node has no live cell left: it becomes private; the copies stay tied.
    assert sets.nodes_of(centre).tolist() == [centre]
    rest = {int(sets.tie[n]) for n in np.flatnonzero(tie == centre) if n != centre}
    assert len(rest) == 1 and len(sets.nodes_of(rest.pop())) == 4
    assert [r.direction for r in sets.history if r.site == centre] == ["kill"]
    assert_bookkeeping(sets)


# ---------------------------------------------------------------- bad input
def test_bad_directions_name_the_field():
    flat = CoupleSets(*split_nodes(rectangle(2.0, 1.0, 2, 1)))
    for call in (lambda: flat.release([1], "z"), lambda: flat.candidates("z"),
                 lambda: flat.can_split([1], "z"), lambda: flat.averaging_operator("z"),
                 lambda: flat.set_means(np.zeros(2), "z")):
        with pytest.raises(InputError, match="release.direction") as error:
            call()
        assert error.value.allowed == "'x', 'y', 'both' or 'all'"
    assert flat.directions == ("x", "y", "both")
    _, solid = split_box((2, 1, 1))
    with pytest.raises(InputError, match="release.direction") as error:
        solid.release([0], "w")
    assert error.value.allowed == "'x', 'y', 'z', 'both' or 'all'"
    with pytest.raises(InputError, match="couple_sets.mesh"):
        CoupleSets(box(1.0, 1.0, 1.0, 1, 1, 1).points)
