"""Criterion (5) releasing the couple sets of solid meshes (split hexahedra and tetrahedra).

Closed forms and exact identities: a box in a homogeneous stress ramp σ_ii = σ̇_i t (prescribed
end velocities with the matching initial velocity field: no waves, every cell has the same
stress) fractures at t* = σc/σ̇ + τ/2 (``ramp_fracture_time``, t* >= τ); in a wave-driven bar the
rule's first releases are those of the windows of the sets' mean stresses, computed here from
the cells' recorded stresses by exact integration of their piecewise-linear histories; a
set split in two or three directions is the partition of its nodes by the sides of their cells;
a release conserves Σ m v and the leapfrog energy balance holds after it.
"""

from __future__ import annotations

import math

import h5py
import numpy as np
import pytest
from test_numpy_backend import MATERIAL, H, NumpyBackend
from test_results import new_writer
from test_solid_backend import velocity_3d

from icrit.criterion.closed_forms import ramp_fracture_time
from icrit.discrete.couples import CoupleSets
from icrit.discrete.fem3d import node_masses3d
from icrit.errors import InputError
from icrit.model.loads import Constant, InitialVelocity, PrescribedVelocity, Step, Symmetry, Traction
from icrit.model.mesh import rectangle
from icrit.model.meshing import split_nodes
from icrit.model.problem import Problem
from icrit.model.volume_mesh import box
from icrit.results.files import RESULTS_FILE, ResultsWriter, read_results
from icrit.rules.element import ElementStressRule
from icrit.rules.events import Event

TAU, SIGMA_C = MATERIAL.tau, MATERIAL.sigma_c
#: The substep: τ/20, well below the stability limit of 1 mm cells (3e-7 s), and the windows in
#: their exact mode (τ/Δt = 20 substeps of history).
DT = TAU / 20
AXES = "xyz"


class Recording:
    """The backend, with Σ m v taken before and after every set_tie (the rule's releases)."""

    def __init__(self, backend, mass):
        self.backend = backend
        self.mass = mass
        #: (Σ m v before, Σ m v after, Σ m |v| before) of each release.
        self.momenta: list[tuple] = []

    def __getattr__(self, name):
        return getattr(self.backend, name)

    def set_tie(self, tie):
        before = self.backend.nodal_field("velocity")
        self.backend.set_tie(tie)
        after = self.backend.nodal_field("velocity")
        self.momenta.append((self.mass @ before, self.mass @ after, self.mass @ np.abs(before)))


def split_box(n, cell_type="hex"):
    """A box of n cells of size H a side, every cell with nodes of its own, and its couple sets."""
    mesh, tie = split_nodes(box(*(k * H for k in n), *n, cell_type=cell_type))
    return mesh, CoupleSets(mesh, tie)


def ramp_loads(n, rates):
    """A homogeneous stress ramp σ_ii = rates[i] t: the strain rates of that stress, the matching
    initial velocity field and, on each loaded axis, the min face held and the max face moving."""
    rates = np.asarray(rates, dtype=float)
    nu = MATERIAL.nu
    strain_rate = ((1 + nu) * rates - nu * rates.sum()) / MATERIAL.E
    loads = [InitialVelocity(lambda points: points * strain_rate)]     # the box starts at the origin
    for i, axis in enumerate(AXES):
        if rates[i]:
            loads += [Symmetry(f"{axis}min", i),
                      PrescribedVelocity(f"{axis}max", i, Constant(float(strain_rate[i] * n[i] * H)))]
    return loads


def run(mesh, couples, loads, steps, tmp_path, stop_at_first=False):
    """Step ``steps`` substeps with the rule releasing ties in x, y and z; also records the
    watched stresses σxx, σyy, σzz of every substep (row 0: t = 0)."""
    problem = Problem(mesh, (MATERIAL,), "solid", tuple(loads), tie=couples.tie)
    backend = Recording(NumpyBackend(problem, tmp_path), node_masses3d(mesh, MATERIAL.rho))
    backend.start(DT)
    rule = ElementStressRule(AXES, "ties", couples=couples)
    rule.attach(backend, problem, DT)
    stresses = [np.zeros((mesh.n_cells, len(AXES)))]
    events = []
    for step in range(1, steps + 1):
        backend.advance(1)
        stresses.append(backend.element_stress().copy())
        found = rule.after_substep(backend, step)
        events += found
        if found and stop_at_first:
            break
    return backend, events, np.array(stresses)


def assert_momentum_kept(backend):
    """Σ m v before and after each release: masses and forces of a split site add up to the old
    ones, so only round-off of the sums over the nodes differs, relative to the largest component
    of Σ m |v| (seen up to 2e-15)."""
    assert backend.momenta
    for before, after, scale in backend.momenta:
        np.testing.assert_allclose(after, before, rtol=0, atol=1e-14 * scale.max())


def crossing_times(rates):
    """Closed-form t* of each rate, and the substep each falls in."""
    times = [ramp_fracture_time(rate, SIGMA_C, TAU) for rate in rates]
    return times, [math.ceil(t / DT) for t in times]


def rates_crossing_at(thetas, step):
    """Stress rates whose ramp fracture times lie at the fractions ``thetas`` of substep ``step``
    (t* = σc/σ̇ + τ/2 for t* >= τ)."""
    return [SIGMA_C / ((step - 1 + theta) * DT - TAU / 2) for theta in thetas]


def window(history, step):
    """(1/τ) ∫ of the piecewise-linear history (samples at kΔt, k = 0..) over [t - τ, t] ∩ [0, t],
    t = step Δt: the trapezoid rule on the samples and the trailing edge, exact for a linear
    interpolant."""
    t = step * DT
    start = max(0.0, t - TAU)
    knots = np.arange(step + 1) * DT
    inside = knots > start
    times = np.concatenate([[start], knots[inside]])
    values = np.concatenate([[np.interp(start, knots, history[: step + 1])], history[: step + 1][inside]])
    return float(np.sum(0.5 * (values[1:] + values[:-1]) * np.diff(times))) / TAU


def expected_splits(mesh, tie, met):
    """What the releases should make of every starting set, from the sides of its nodes' cells
    alone: site -> (the partition of its nodes, the event direction or None when it stays whole).

    ``met`` gives the directions each set was met in, earliest crossing first: in three, every
    node apart ("both"); else the partition by the side of each direction in turn, which names
    the directions that did separate nodes.
    """
    owner = np.empty(mesh.n_nodes, dtype=np.int64)
    owner[mesh.cells.ravel()] = np.repeat(np.arange(mesh.n_cells), mesh.nodes_per_cell)
    offset = mesh.centroids()[owner] - mesh.points
    # No cell centroid of these boxes lies on a plane through one of its nodes.
    assert np.all(np.abs(offset) > 1e-6 * H)
    out = {}
    for site in np.unique(tie).tolist():
        nodes = np.flatnonzero(tie == site).tolist()
        axes = met.get(site, ())
        if len(axes) == 3:
            out[site] = ({(n,) for n in nodes}, "both")
            continue
        parts, done = [nodes], []
        for axis in axes:
            column = AXES.index(axis)
            finer = [[n for n in part if (offset[n, column] > 0) == side] for part in parts for side in (False, True)]
            finer = [part for part in finer if part]
            if len(finer) > len(parts):
                done.append(axis)
            parts = finer
        out[site] = ({tuple(part) for part in parts}, "+".join(done) or None)
    return out


def partition(tie, nodes):
    """The sets ``tie`` makes of ``nodes``, as a set of sorted tuples."""
    groups: dict = {}
    for n in nodes:
        groups.setdefault(int(tie[n]), []).append(int(n))
    return {tuple(g) for g in groups.values()}


# ---------------------------------------------------------------- one direction
def test_a_bar_pulled_along_z_releases_in_z_only_at_the_ramp_fracture_time(tmp_path):
    n = (2, 2, 6)
    # σzz = σ̇ t with t* at 0.4 of substep 31 (never on a substep's end, where round-off would
    # choose between two substeps).
    (rate,) = rates_crossing_at([0.4], 31)
    mesh, couples = split_box(n)
    tie, z_candidates = couples.tie, couples.candidates("z").copy()
    backend, events, stresses = run(mesh, couples, ramp_loads(n, (0.0, 0.0, rate)), 45, tmp_path)
    (t_star,), (step,) = crossing_times([rate])
    assert step == 31
    # Up to the release the ramp is homogeneous: every cell's σzz is σ̇ t, σxx and σyy are zero
    # (round-off of the element sums, seen 7e-15 σzz).
    t = np.arange(step + 1) * DT
    np.testing.assert_allclose(stresses[: step + 1, :, 2], np.repeat((rate * t)[:, None], mesh.n_cells, 1),
                               rtol=1e-12, atol=0)
    assert np.abs(stresses[: step + 1, :, :2]).max() < 1e-12 * rate * t[-1]
    # Every set that can split in z (the 5 interior planes of 3 x 3 sites) opens then, in z only,
    # and nothing opens in the 14 substeps after (the freed slabs' σxx and σyy are compressive).
    assert sorted(e.index for e in events) == sorted(z_candidates.tolist()) and len(events) == 5 * 9
    assert {e.direction for e in events} == {"z"} and {e.step for e in events} == {31}
    assert {e.kind for e in events} == {"release"} and {e.form for e in events} == {"5"}
    # The window of a linear ramp is exact and so is the interpolation inside the substep (the
    # window is linear in t for t >= τ): round-off of the sums over 20 samples, seen 2e-15.
    for e in events:
        assert e.time == pytest.approx(t_star, rel=1e-12)
        assert e.value >= SIGMA_C == e.threshold
    # The events carry their site's position, z included: the planes z = H .. 5H.
    positions = np.array([(e.x, e.y, e.z) for e in events])
    np.testing.assert_array_equal(positions, couples.positions[[e.index for e in events]])
    assert sorted({round(e.z / H, 9) for e in events}) == [1.0, 2.0, 3.0, 4.0, 5.0]
    assert_momentum_kept(backend)
    # Each set now lies on one side of its plane, still tied across x and y.
    for site, (parts, direction) in expected_splits(mesh, tie, {int(s): ("z",) for s in z_candidates}).items():
        assert partition(couples.tie, [n for p in parts for n in p]) == parts
        assert direction == ("z" if site in z_candidates else None)


def test_first_releases_in_a_wave_follow_the_windows_of_the_set_means(tmp_path):
    # A step of tension on zmax, zmin held: the wave reaches the planes one by one, the cells
    # around a set have different histories, and σxx, σyy are not zero (lateral inertia; their
    # set windows reach 8 % of σc by the first release).
    n = (2, 2, 8)
    mesh, couples = split_box(n)
    reference = CoupleSets(mesh, couples.tie)            # the sets before any release
    loads = [Symmetry("zmin", 2), Traction("zmax", tz=Step(1.5 * SIGMA_C))]
    backend, events, stresses = run(mesh, couples, loads, 80, tmp_path, stop_at_first=True)
    step = events[0].step
    assert len(stresses) == step + 1 and {e.step for e in events} == {step}
    # The windows of every candidate set's mean stress, per direction, at the release substep and
    # the one before.
    expected: dict = {}
    for column, axis in enumerate(AXES):
        for site in reference.candidates(axis):
            mean = stresses[:, reference.cells_of(int(site)), column].mean(axis=1)
            before, now = window(mean, step - 1), window(mean, step)
            assert before < SIGMA_C                   # no set of any direction had opened earlier
            if now >= SIGMA_C:
                t = (step - 1) * DT + DT * (SIGMA_C - before) / (now - before)
                expected.setdefault(int(site), []).append((t, axis, now))
    assert expected
    found = {e.index: e for e in events}
    assert sorted(found) == sorted(expected)
    for site, crossings in expected.items():
        t, axis, value = min(crossings)
        event = found[site]
        labels = [a for _, a, _ in sorted(crossings)]
        assert event.direction == ("both" if len(labels) == 3 else "+".join(labels))
        # The two windows sum the same samples in another order: round-off (seen: equal); the
        # crossing time inherits it divided by the window's rise in the substep (seen 4e-15 Δt).
        assert event.value == pytest.approx(value, rel=1e-12)
        assert event.time == pytest.approx(t, abs=1e-9 * DT)
        assert (event.x, event.y, event.z) == tuple(reference.position(site))
    # The wave comes from zmax: the first plane it opens is the one below zmax.
    assert {e.z for e in events} == {reference.positions[:, 2].max() - H}


# ---------------------------------------------------------------- two and three directions
@pytest.mark.parametrize("cell_type", ["hex", "tet"])
@pytest.mark.parametrize("thetas", [
    {"y": 0.2, "x": 0.5},            # σyy crosses first, then σxx, in the same substep: quarters
    {"y": 0.2, "x": 0.5, "z": 0.8},  # all three in one substep: all apart
])
def test_a_set_met_in_several_directions_in_one_substep(tmp_path, cell_type, thetas):
    n = (3, 3, 2)
    step = 30
    rates = [rates_crossing_at([thetas[a]], step)[0] if a in thetas else 0.0 for a in AXES]
    mesh, couples = split_box(n, cell_type)
    tie = couples.tie
    candidate = {axis: set(couples.candidates(axis).tolist()) for axis in AXES}
    backend, events, _ = run(mesh, couples, ramp_loads(n, rates), step, tmp_path)
    times, steps = crossing_times([r for r in rates if r])
    assert set(steps) == {step}
    t_star = dict(zip([a for a in AXES if a in thetas], times, strict=True))
    # A set is met in every loaded direction in which it can split; the order is that of the
    # closed-form crossings: y, then x, then z.
    met = {site: tuple(sorted((a for a in thetas if site in candidate[a]), key=t_star.__getitem__))
           for site in np.unique(tie).tolist()}
    met = {site: axes for site, axes in met.items() if axes}
    expected = expected_splits(mesh, tie, met)
    assert {e.step for e in events} == {step}
    assert sorted(e.index for e in events) == sorted(met)
    for e in events:
        assert e.direction == expected[e.index][1]
        # Round-off as in the single ramp: sums over 20 samples of a linear history (seen 4e-16).
        assert e.time == pytest.approx(t_star[met[e.index][0]], rel=1e-12)
        assert e.threshold == SIGMA_C and e.value >= SIGMA_C
    # Every set split by the sides of its cells in the directions it was met (every node apart
    # when met in all three); the sets met nowhere are whole.
    for site, (parts, _) in expected.items():
        assert partition(couples.tie, [n for p in parts for n in p]) == parts, site
    counts: dict = {}
    for e in events:
        counts[e.direction] = counts.get(e.direction, 0) + 1
    if cell_type == "hex":
        # Closed-form counts: a plane split needs cells on both sides of the plane.
        nx, ny, nz = n
        if len(thetas) == 2:
            assert counts == {"y+x": (nx - 1) * (ny - 1) * (nz + 1), "x": 2 * (nx - 1) * (nz + 1),
                              "y": 2 * (ny - 1) * (nz + 1)}
        else:
            assert counts["both"] == (nx - 1) * (ny - 1) * (nz - 1)
    assert counts.get("y+x", 0) + counts.get("both", 0) > 0
    # The order of the splits: a set met in y and x split by y first, then its halves by x.
    history = couples.history
    for e in events:
        if e.direction == "y+x":
            (first,) = [i for i, r in enumerate(history) if r.site == e.index and r.direction == "y"]
            then = [i for i, r in enumerate(history) if r.site in history[first].new_sites and r.direction == "x"]
            assert then and first < min(then)
    assert_momentum_kept(backend)


# ---------------------------------------------------------------- momentum and energy
def test_releases_conserve_momentum_and_the_energy_balance(tmp_path):
    # The step of tension on zmax opens the plane below it, then the wave reflected (doubled) at
    # the held zmin opens the plane above that; a smooth initial velocity gives every node its own
    # motion, momentum in x and y included.
    n = (2, 2, 8)
    mesh, couples = split_box(n)
    loads = [Symmetry("zmin", 2), Traction("zmax", tz=Step(1.2 * SIGMA_C)),
             InitialVelocity(velocity_3d)]
    backend, events, _ = run(mesh, couples, loads, 200, tmp_path)
    assert len(backend.momenta) >= 2 and len({e.step for e in events}) == len(backend.momenta)
    assert sorted({round(e.z / H, 9) for e in events}) == [1.0, n[2] - 1.0]
    assert_momentum_kept(backend)
    # A split books no energy (u, v and every node's forces are carried over).
    assert all(abs(e.energy) <= 1e-12 * backend.energies().conserved for e in events)
    e = backend.energies()
    # The leapfrog balance after the releases: exact up to round-off (200 substeps, seen 3e-15).
    assert e.conserved + e.released + e.dissipated == pytest.approx(e.external + backend.initial_energy(),
                                                                     rel=1e-10)
    assert e.external > 0 and abs(backend.momenta[0][0][0]) > 0


# ---------------------------------------------------------------- refusals and the results file
def test_hoop_and_2d_z_ties_are_refused(tmp_path):
    mesh, tie = split_nodes(rectangle(2 * H, 2 * H, 2, 2))
    flat = CoupleSets(mesh, tie)
    with pytest.raises(InputError, match="hoop tension cannot split"):
        ElementStressRule(("x", "t"), {"x": "ties", "t": "ties"}, couples=flat)
    with pytest.raises(InputError, match="2D mesh") as err:
        ElementStressRule(("x", "z"), "ties", couples=flat)
    assert err.value.field == "criterion.directions"
    _, solid = split_box((2, 2, 2))
    with pytest.raises(InputError, match="hoop tension cannot split"):
        ElementStressRule(("z", "t"), {"z": "ties", "t": "ties"}, couples=solid)
    # The couple sets of a solid mesh on a 2D problem (and the other way round) are refused.
    rule = ElementStressRule(("x",), "ties", couples=solid)
    problem = Problem(mesh, (MATERIAL,), "plane_strain", tie=tie)
    with pytest.raises(InputError, match="couple sets of the problem's 2D mesh"):
        rule.attach(NumpyBackend(problem, tmp_path), problem, DT)


def test_event_z_is_written_and_files_without_it_stay_valid(tmp_path):
    with new_writer(tmp_path / "new") as w:
        w.add_event(Event(1e-6, 3, 1e-3, 2e-3, "y+x", "release", 8e7, 7.2e7, 5, z=4e-3))
        w.add_event(Event(2e-6, 4, 0.5, 0.25, "x", "release", 8e7, 7.2e7, 6))        # a 2D event
    events = read_results(tmp_path / "new").events
    np.testing.assert_array_equal(events["z"], [4e-3, 0.0])
    assert events["direction"].tolist() == ["y+x", "x"]
    # A file written before the column existed: the same file without events/z.
    with new_writer(tmp_path / "old") as w:
        w.add_event(time=1e-6, step=3, x=1e-3, y=2e-3, direction="y", kind="release")
    with h5py.File(tmp_path / "old" / RESULTS_FILE, "r+") as f:
        del f["events/z"]
    old = read_results(tmp_path / "old")                 # the layout check passes
    np.testing.assert_array_equal(old.events["z"], [0.0])
    np.testing.assert_array_equal(old.events["x"], [1e-3])
    # Resumed, such a file gets the column, with the default for the events it kept.
    with ResultsWriter.reopen(tmp_path / "old", n_rows=0, n_events=1, n_snapshots=0) as w:
        w.add_event(Event(2e-6, 5, 0.5, 0.25, "z", "release", 8e7, 7.2e7, 6, z=3e-3))
    resumed = read_results(tmp_path / "old").events
    np.testing.assert_array_equal(resumed["z"], [0.0, 3e-3])
    assert resumed["direction"].tolist() == ["y", "z"]
