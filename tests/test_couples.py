"""Couple sets: release rules of section 8 (Fig. 8), bookkeeping, averaging, element death."""

import numpy as np
import pytest

from icrit.discrete.couples import CoupleSets, ReleaseRecord, coincident_tie
from icrit.errors import InputError
from icrit.model.materials import get_material
from icrit.model.mesh import Mesh, rectangle
from icrit.model.meshing import split_nodes
from icrit.model.problem import Problem


def split_block(nx=4, ny=4, cell_type="quad", width=None, height=None):
    mesh, tie = split_nodes(rectangle(width or float(nx), height or float(ny), nx, ny, cell_type=cell_type))
    return mesh, CoupleSets(mesh, tie)


def site_at(sets, point):
    """The site whose position is ``point`` (before any release)."""
    distance = np.hypot(*(sets.positions - np.asarray(point, float)).T)
    return int(sets.tie[int(np.argmin(distance))])


def cell_of_node(mesh):
    """In a fully split mesh every node belongs to exactly one cell."""
    owner = np.full(mesh.n_nodes, -1)
    owner[mesh.cells.ravel()] = np.repeat(np.arange(mesh.n_cells), mesh.nodes_per_cell)
    return owner


def quadrant_of(mesh, nodes, point):
    """Label nodes by the quadrant of their cell's centroid around ``point``: 'BL', 'TR', ..."""
    owner = cell_of_node(mesh)
    c = mesh.centroids()[owner[nodes]] - np.asarray(point, float)
    return [f"{'B' if dy < 0 else 'T'}{'L' if dx < 0 else 'R'}" for dx, dy in c]


def groups_at(sets, point):
    """Sets (as frozensets of quadrant labels) of the nodes at ``point``."""
    mesh = sets.mesh
    at = np.flatnonzero(np.hypot(*(mesh.points - np.asarray(point, float)).T) < 1e-12)
    labels = dict(zip(at.tolist(), quadrant_of(mesh, at, point), strict=True))
    tie = sets.tie
    groups = {}
    for n in at.tolist():
        groups.setdefault(int(tie[n]), []).append(labels[n])
    return sorted(tuple(sorted(g)) for g in groups.values())


def assert_bookkeeping(sets):
    """The tie array is a valid site labelling: representatives are members of their own sets."""
    tie = sets.tie
    n = len(tie)
    assert tie.shape == (n,) and tie.dtype == np.int64
    assert np.array_equal(tie[tie], tie)                          # every site id is its own site
    assert np.array_equal(np.unique(tie), sets.sites())           # sites listed = sites used
    assert np.all(tie <= np.arange(n))                            # represented by the smallest node
    sites, index = sets.site_index()
    assert np.array_equal(sites[index], tie)
    assert sets.n_sites == len(sites)
    # All nodes of a set coincide (exact copies from split_nodes: zero distance).
    assert np.array_equal(sets.positions, sets.positions[tie])


# ---------------------------------------------------------------- Fig. 8 rules, quads
def test_interior_site_x_then_y():
    mesh, sets = split_block()
    centre = site_at(sets, (2.0, 2.0))
    assert groups_at(sets, (2, 2)) == [("BL", "BR", "TL", "TR")]
    records = sets.release([centre], "x")
    assert len(records) == 1 and records[0].direction == "x" and records[0].site == centre
    assert records[0].position == (2.0, 2.0)
    assert groups_at(sets, (2, 2)) == [("BL", "TL"), ("BR", "TR")]
    # Each new set keeps only the splits that can still separate its nodes.
    left, right = records[0].new_sites
    for s in (left, right):
        assert sets.splits_left(s) == ("y", "both")
    left_site = [s for s in (left, right) if sets.position(s)[0] == 2.0
                 and "BL" in quadrant_of(mesh, sets.nodes_of(s), (2, 2))][0]
    records = sets.release([left_site], "y")
    assert len(records) == 1 and len(records[0].new_sites) == 2
    assert groups_at(sets, (2, 2)) == [("BL",), ("BR", "TR"), ("TL",)]
    assert_bookkeeping(sets)


def test_interior_site_y_then_x_is_symmetric():
    _, sets = split_block()
    centre = site_at(sets, (1.0, 3.0))
    sets.release([centre], "y")
    assert groups_at(sets, (1, 3)) == [("BL", "BR"), ("TL", "TR")]
    sets.release(sets.sites(), "x")           # every set at once: only the two halves split
    assert groups_at(sets, (1, 3)) == [("BL",), ("BR",), ("TL",), ("TR",)]


def test_both_gives_four_singletons():
    _, sets = split_block()
    centre = site_at(sets, (2.0, 1.0))
    records = sets.release([centre], "all")
    assert [r.direction for r in records] == ["both"]
    assert len(records[0].new_sites) == 4 and records[0].new_sites[0] == centre
    assert groups_at(sets, (2, 1)) == [("BL",), ("BR",), ("TL",), ("TR",)]
    assert sets.splits_left(centre) == ()


def test_release_of_separated_direction_is_a_no_op():
    _, sets = split_block()
    centre = site_at(sets, (2.0, 2.0))
    sets.release([centre], "x")
    before, version, n_history = sets.tie, sets.version, len(sets.history)
    for s in sets.sites():
        if sets.position(s).tolist() == [2.0, 2.0]:
            assert sets.release([s], "x") == []
    assert np.array_equal(sets.tie, before)
    assert sets.version == version and len(sets.history) == n_history


def test_boundary_sites():
    _, sets = split_block()
    bottom = site_at(sets, (2.0, 0.0))        # two cells, both above the site
    assert len(sets.nodes_of(bottom)) == 2
    assert sets.splits_left(bottom) == ("x", "both")
    assert sets.release([bottom], "y") == []
    assert groups_at(sets, (2, 0)) == [("TL", "TR")]
    assert len(sets.release([bottom], "x")) == 1
    assert groups_at(sets, (2, 0)) == [("TL",), ("TR",)]
    left = site_at(sets, (0.0, 3.0))          # two cells, both right of the site
    assert sets.splits_left(left) == ("y", "both")
    corner = site_at(sets, (4.0, 4.0))        # one node: nothing to split
    assert sets.splits_left(corner) == ()
    assert sets.release([corner], "both") == []


def test_candidates_count_on_structured_block():
    nx, ny = 5, 3
    _, sets = split_block(nx, ny)
    # x splits: every site not on the left or right edge; y: not on the bottom or top edge.
    assert len(sets.candidates("x")) == (nx - 1) * (ny + 1)
    assert len(sets.candidates("y")) == (nx + 1) * (ny - 1)
    assert len(sets.candidates("both")) == (nx + 1) * (ny + 1) - 4     # all but the corners


# ---------------------------------------------------------------- triangles
def test_structured_triangles_interior_site():
    mesh, sets = split_block(cell_type="tri")
    point = (2.0, 2.0)
    # Each quad is cut along its rising diagonal: around an interior node, 6 triangles.
    assert groups_at(sets, point) == [("BL", "BL", "BR", "TL", "TR", "TR")]
    centre = site_at(sets, point)
    sets.release([centre], "x")
    assert groups_at(sets, point) == [("BL", "BL", "TL"), ("BR", "TR", "TR")]
    left = [s for s in sets.sites() if np.allclose(sets.position(s), point)
            and "TL" in quadrant_of(mesh, sets.nodes_of(s), point)][0]
    sets.release([left], "y")
    # The two bottom-left triangles share an edge: they stay together.
    assert groups_at(sets, point) == [("BL", "BL"), ("BR", "TR", "TR"), ("TL",)]
    assert_bookkeeping(sets)


def test_triangle_centroid_on_the_split_line_goes_to_the_positive_side():
    # A fan of 4 triangles around the origin whose centroids lie on the axes.
    points = np.array([[0, 0], [-1, -1], [1, -1], [1, 1], [-1, 1]], float)
    fan = np.array([[0, 1, 2], [0, 2, 3], [0, 3, 4], [0, 4, 1]])     # bottom, right, top, left
    mesh, tie = split_nodes(Mesh(points, fan, "tri"))
    owner = cell_of_node(mesh)
    at_origin = np.flatnonzero(np.hypot(*mesh.points.T) == 0)

    def parts(sets):
        return sorted(sorted(owner[sets.nodes_of(s)].tolist()) for s in set(sets.tie[at_origin].tolist()))

    sets = CoupleSets(mesh, tie)
    sets.release([0], "x")
    # Bottom (0) and top (2) have centroids at x = 0 exactly: they go right with cell 1.
    assert parts(sets) == [[0, 1, 2], [3]]
    sets = CoupleSets(mesh, tie)
    sets.release([0], "y")
    # Left (3) and right (1) have centroids at y = 0: they go to the top with cell 2.
    assert parts(sets) == [[0], [1, 2, 3]]


# ---------------------------------------------------------------- invariants under random releases
@pytest.mark.parametrize("cell_type", ["quad", "tri"])
def test_random_releases_keep_sets_consistent(cell_type):
    rng = np.random.default_rng(7)
    mesh, sets = split_block(6, 5, cell_type)
    owner = cell_of_node(mesh)
    centroids = mesh.centroids()
    for _ in range(30):
        direction = ["x", "y", "both"][rng.integers(3)]
        sites = sets.sites()
        chosen = rng.choice(sites, size=max(1, len(sites) // 10), replace=False)
        can = sets.can_split(chosen, direction)
        records = sets.release(chosen, direction)
        # Exactly the sets that could split were recorded, and each one changed.
        assert [r.site for r in records] == sorted(chosen[can].tolist())
        assert all(len(r.new_sites) >= 2 for r in records)
        for r in records:
            if direction == "both":
                assert all(len(sets.nodes_of(s)) == 1 for s in r.new_sites)
                continue
            axis = 0 if direction == "x" else 1
            for s in r.new_sites:
                # A new set lies wholly on one side of the split line.
                offset = centroids[owner[sets.nodes_of(s)], axis] - sets.position(s)[axis]
                assert np.all(offset > 0) or np.all(offset < 0)
    assert_bookkeeping(sets)
    assert len(sets.history) > 0 and all(isinstance(r, ReleaseRecord) for r in sets.history)


def test_mass_weighted_merge_is_preserved_by_releases():
    rng = np.random.default_rng(3)
    mesh, sets = split_block(5, 4)
    mass = rng.uniform(0.5, 2.0, mesh.n_nodes)
    velocity = rng.normal(size=(mesh.n_nodes, 2))
    merged = sets.merge_nodal(velocity, mass)
    # Merging conserves momentum (to round-off of a sum of ~100 terms of order 1).
    assert np.allclose((mass[:, None] * merged).sum(0), (mass[:, None] * velocity).sum(0), rtol=0, atol=1e-12)
    # Every node of a set moves with the set.
    assert np.array_equal(merged, merged[sets.tie])
    sets.release(sets.sites()[::3], "x")
    sets.release(sets.sites()[::2], "both")
    # A node that leaves its set starts from the state of its old site: merging again changes nothing.
    assert np.allclose(sets.merge_nodal(merged, mass), merged, rtol=0, atol=1e-14)


def test_tie_is_valid_for_problem():
    mesh, sets = split_block(3, 3)
    sets.release(sets.sites()[::2], "y")
    problem = Problem(mesh, (get_material("homalite-100"),), "plane_strain", tie=sets.tie)
    assert np.array_equal(problem.tie, sets.tie)


# ---------------------------------------------------------------- averaging
def test_averaging_operator_rows_match_candidates():
    mesh, sets = split_block(4, 3)
    values = np.random.default_rng(1).normal(size=mesh.n_cells)
    for direction in ("x", "y", "both"):
        A = sets.averaging_operator(direction)
        candidates = sets.candidates(direction)
        assert A.shape == (len(candidates), mesh.n_cells)
        for i, s in enumerate(candidates):
            # Row i: mean over the cells around set i (a mean of a few numbers: round-off only).
            assert A[i] @ values == pytest.approx(values[sets.cells_of(s)].mean(), abs=1e-14)
        assert np.allclose(sets.set_means(values, direction), A @ values, rtol=0, atol=1e-14)


def test_window_of_the_mean_is_the_mean_of_windows():
    mesh, sets = split_block(4, 4)
    rng = np.random.default_rng(5)
    history = rng.normal(size=(50, mesh.n_cells))          # a cell stress history over 50 substeps
    A = sets.averaging_operator("x")
    window_of_mean = np.mean([A @ h for h in history], axis=0)
    mean_of_windows = A @ history.mean(axis=0)
    # Linearity; the two differ by round-off of sums of 50 terms of order 1.
    assert np.allclose(window_of_mean, mean_of_windows, rtol=0, atol=1e-13)


def test_operator_follows_releases():
    mesh, sets = split_block(4, 4)
    centre = site_at(sets, (2.0, 2.0))
    before = sets.averaging_operator("y")
    assert before.shape[0] == len(sets.candidates("y"))
    left, right = sets.release([centre], "x")[0].new_sites
    A = sets.averaging_operator("y")
    candidates = list(sets.candidates("y"))
    assert A.shape[0] == before.shape[0] + 1               # one set became two candidates
    for s in (left, right):
        row = A[candidates.index(s)]
        assert row.nnz == 2 and np.allclose(row.data, 0.5)
    assert centre not in list(sets.candidates("x"))


def test_storm_every_site_of_a_100_by_100_block():
    mesh, sets = split_block(100, 100)
    n_candidates = len(sets.candidates("both"))
    records = sets.release(sets.sites(), "both")
    assert len(records) == n_candidates
    assert sets.n_sites == mesh.n_nodes                     # every node alone
    assert sets.averaging_operator("x").shape == (0, mesh.n_cells)


# ---------------------------------------------------------------- element death
def test_kill_makes_dead_nodes_private():
    mesh, sets = split_block(3, 3)
    cell = 4                                                # the middle cell
    corner_sites = sets.tie[mesh.cells[cell]]
    alive = sets.kill([cell])
    assert alive.sum() == mesh.n_cells - 1 and not alive[cell]
    for n in mesh.cells[cell]:
        assert list(sets.nodes_of(int(sets.tie[n]))) == [n]     # alone
    for s in corner_sites:
        remaining = [int(sets.tie[n]) for n in np.flatnonzero(np.hypot(*(mesh.points - mesh.points[s]).T) == 0)
                     if n not in mesh.cells[cell]]
        assert len(set(remaining)) == 1 and len(remaining) == 3  # the 3 other cells stay tied
        assert cell not in sets.cells_of(remaining[0])
    kills = [r for r in sets.history if r.direction == "kill"]
    assert len(kills) == 4
    # The averaging no longer sees the dead cell.
    for d in ("x", "y", "both"):
        assert sets.averaging_operator(d)[:, cell].nnz == 0
    assert np.array_equal(sets.kill([cell]), alive)        # killing again: nothing changes
    assert len(sets.history) == 4
    assert_bookkeeping(sets)


def test_kill_in_a_conforming_region_keeps_shared_nodes():
    base = rectangle(2.0, 1.0, 2, 1)
    sets = CoupleSets(base)                                  # ordinary mesh: every node alone
    sets.kill([0])
    assert sets.n_sites == base.n_nodes and sets.history == []
    assert list(sets.cells_of(int(sets.tie[base.cells[0, 1]]))) == [1]


def test_kill_of_the_representative_node():
    mesh, sets = split_block(2, 2)
    centre = site_at(sets, (1.0, 1.0))
    owner = cell_of_node(mesh)
    sets.kill([owner[centre]])                               # the cell that holds the site's node
    record = [r for r in sets.history if r.site == centre][0]
    assert record.direction == "kill" and centre in record.new_sites
    others = [s for s in record.new_sites if s != centre]
    assert len(others) == 1 and len(sets.nodes_of(others[0])) == 3
    assert sets.splits_left(others[0]) == ("x", "y", "both")


# ---------------------------------------------------------------- partially split meshes
def test_interface_site_of_a_partly_split_mesh():
    base = rectangle(2.0, 2.0, 2, 2)
    top = np.flatnonzero(base.centroids()[:, 1] > 1.0)
    mesh, tie = split_nodes(base, top)
    sets = CoupleSets(mesh, tie)
    centre = site_at(sets, (1.0, 1.0))
    # The original node still joins the two bottom cells: no x split, but y separates the top.
    assert len(sets.nodes_of(centre)) == 3
    assert sets.splits_left(centre) == ("y", "both")
    top_part = [s for s in sets.release([centre], "y")[0].new_sites if s != centre][0]
    assert len(sets.nodes_of(top_part)) == 2 and sets.splits_left(top_part) == ("x", "both")


# ---------------------------------------------------------------- construction
def test_from_mesh_finds_coincident_nodes():
    mesh, tie = split_nodes(rectangle(3.0, 2.0, 3, 2, cell_type="tri"))
    assert np.array_equal(CoupleSets.from_mesh(mesh).tie, tie)
    assert coincident_tie(mesh.points, 1e-9).tolist() == tie.tolist()


def test_arbitrary_labels_are_renumbered():
    mesh, tie = split_nodes(rectangle(2.0, 1.0, 2, 1))
    relabelled = 1000 - 7 * tie                             # same sets, other labels
    assert np.array_equal(CoupleSets(mesh, relabelled).tie, tie)


def test_bad_input_names_the_field():
    mesh, tie = split_nodes(rectangle(2.0, 1.0, 2, 1))
    wrong = tie.copy()
    wrong[0] = 1                                            # ties two nodes 0.5 m apart
    with pytest.raises(InputError, match="couple_sets.tie"):
        CoupleSets(mesh, wrong)
    with pytest.raises(InputError, match="couple_sets.tie"):
        CoupleSets(mesh, tie[:-1])
    sets = CoupleSets(mesh, tie)
    with pytest.raises(InputError, match="release.direction"):
        sets.release([1], "z")
    not_a_site = int(np.flatnonzero(sets.tie != np.arange(mesh.n_nodes))[0])
    with pytest.raises(InputError, match="release.sites"):
        sets.release([not_a_site], "x")
    with pytest.raises(InputError, match="kill.cells"):
        sets.kill([mesh.n_cells])


@pytest.mark.parametrize("cell_type", ["quad", "tri"])
def test_releasing_many_sets_at_once_equals_one_at_a_time(cell_type):
    # What a rule does with every set the criterion met in one substep: one release per direction.
    rng = np.random.default_rng(7)
    _, together = split_block(8, 6, cell_type)
    _, apart = split_block(8, 6, cell_type)
    for direction in ("x", "y", "both", "x"):
        sites = together.candidates(direction)
        chosen = rng.choice(sites, size=max(1, len(sites) // 3), replace=False)
        batch = together.release(chosen, direction)
        single = [rec for site in chosen for rec in apart.release([site], direction)]
        assert sorted(batch, key=lambda r: r.site) == sorted(single, key=lambda r: r.site)
        assert np.array_equal(together.tie, apart.tie)
        assert_bookkeeping(together)


@pytest.mark.parametrize("cell_type", ["quad", "tri"])
def test_averaging_rows_are_the_operator_s_rows_entry_for_entry(cell_type):
    # The rows for the sets around a few cells, built from the starting groups, must be the full
    # operator's rows exactly (same columns, order and 1/k: the products are then equal bit for
    # bit), through releases in every direction and element deaths, and hold every candidate set
    # with a node in those cells.
    rng = np.random.default_rng(7)
    mesh, tie = split_nodes(rectangle(1.0, 1.0, 10, 7, cell_type=cell_type))
    sets = CoupleSets(mesh, tie)
    for it in range(25):
        for direction in ("x", "y", "both"):
            full, candidates = sets.averaging_operator(direction), sets.candidates(direction)
            cells = rng.choice(mesh.n_cells, size=int(rng.integers(1, 15)), replace=False)
            sites, rows = sets.averaging_rows(direction, cells)
            near = np.unique(sets.tie[mesh.cells[cells].ravel()])
            assert sites.tolist() == near[np.isin(near, candidates)].tolist()
            same = full[np.searchsorted(candidates, sites)]
            assert same.indptr.tolist() == rows.indptr.tolist()
            assert same.indices.tolist() == rows.indices.tolist() and same.data.tolist() == rows.data.tolist()
            values = rng.standard_normal(mesh.n_cells)
            assert ((full @ values)[np.searchsorted(candidates, sites)] == rows @ values).all()
        open_sets = sets.candidates("x")
        if len(open_sets):
            sets.release(rng.choice(open_sets, size=min(3, len(open_sets)), replace=False),
                         str(rng.choice(["x", "y", "both"])))
        if it % 6 == 2:
            sets.kill(rng.choice(mesh.n_cells, 2, replace=False))
