"""The threaded stepping kernel of the numpy backend (option ``threads``, ``icrit run --threads``).

The threaded kernel steps contiguous chunks of cells at once and sums the forces on the sites
the chunks share after them (:mod:`icrit.adapters._numpy_chunks`). It solves the same
equations as the serial kernel; only the order of those sums changes, so the two agree to
round-off, through loads of every kind, ties released, cells killed and the dormant cells
the kernel skips.
"""

from __future__ import annotations

import numba
import numpy as np
import pytest
from test_numpy_backend import C_D, H, P, graded_mesh, make, smooth_velocity, split_mesh

from icrit.errors import InputError
from icrit.model.loads import (
    Constant,
    InitialVelocity,
    PrescribedDisplacement,
    PrescribedVelocity,
    Pressure,
    Ramp,
    Symmetry,
    Trapezoid,
)
from icrit.model.mesh import rectangle

try:
    from icrit.adapters._numpy_chunks import chunk_plan
except ModuleNotFoundError:       # source tree without an install: icrit.adapters is the top-level adapters/
    from adapters._numpy_chunks import chunk_plan  # type: ignore[no-redef]

two_cores = pytest.mark.skipif(numba.config.NUMBA_NUM_THREADS < 2, reason="the machine has one core")

# Round-off bound of the comparisons: the two kernels sum the force on a seam site and the
# energies in another order (each sum a few ulps apart, ~1e-16 relative); a stable explicit
# scheme carries such differences along without growth over these few hundred substeps, so
# 1e-11 of each field's largest value leaves a margin of ~1e4 over what is seen (~1e-15).
ROUND_OFF = 1e-11


def _state(backend):
    return {"u": backend.nodal_field("displacement"), "v": backend.nodal_field("velocity"),
            "a": backend.nodal_field("acceleration"), "stress": backend.element_stress().copy()}


def _assert_round_off(serial, threaded):
    for name, value in serial.items():
        scale = np.abs(value).max()
        assert scale > 0, name
        np.testing.assert_allclose(threaded[name], value, rtol=0, atol=ROUND_OFF * scale, err_msg=name)


def _energies_close(a, b):
    scale = abs(a.kinetic) + abs(a.strain) + abs(a.external) + abs(a.released)
    for name in ("kinetic", "strain", "external", "released", "conserved"):
        assert abs(getattr(a, name) - getattr(b, name)) <= ROUND_OFF * scale, name


# ------------------------------------------------------------------ the plan
@pytest.mark.parametrize("n_chunks", [1, 2, 3])
def test_every_site_moves_and_finishes_once_per_pass(n_chunks):
    # A site of one chunk moves at one cell and finishes at one cell of that chunk; a shared site
    # at none (the kernel moves it before the chunks and finishes it after), and every chunk that
    # uses it adds its forces to its own ghost row.
    mesh = graded_mesh("tri")
    cell_sites = mesh.cells.astype(np.int32)
    order = np.arange(mesh.n_cells, dtype=np.int32)
    plan = chunk_plan(order, cell_sites, mesh.n_nodes, 2, n_chunks, np.float64)
    assert plan.n_chunks == n_chunks and plan.bounds[0] == 0 and plan.bounds[-1] == mesh.n_cells
    assert np.ptp(np.diff(plan.bounds)) <= 1                      # equal chunks
    nen = cell_sites.shape[1]
    bits = (plan.first[:, None] >> np.arange(nen)) & 1, (plan.last[:, None] >> np.arange(nen)) & 1
    moves = np.bincount(cell_sites[bits[0] == 1], minlength=mesh.n_nodes)
    finishes = np.bincount(cell_sites[bits[1] == 1], minlength=mesh.n_nodes)
    shared = np.zeros(mesh.n_nodes, dtype=bool)
    shared[plan.shared_sites] = True
    assert np.all(moves[~shared] == 1) and np.all(finishes[~shared] == 1)
    assert np.all(moves[shared] == 0) and np.all(finishes[shared] == 0)
    ghost = (plan.ghost[:, None] >> np.arange(nen)) & 1
    assert np.array_equal(ghost == 1, shared[cell_sites])
    chunk_of_cell = np.searchsorted(plan.bounds, np.arange(mesh.n_cells), side="right") - 1
    for s in plan.shared_sites:
        assert len(np.unique(chunk_of_cell[np.any(cell_sites == s, axis=1)])) >= 2
    assert (len(plan.shared_sites) == 0) == (n_chunks == 1)
    assert np.all(plan.ghost_slot[plan.shared_sites] == np.arange(len(plan.shared_sites)))


# ------------------------------------------------------------------ the kernel
@two_cores
# The threaded kernel of each cell shape compiles in ~5-10 s on a cold cache: the default run
# takes the quadrilateral one, the long run the triangle one too.
@pytest.mark.parametrize("cell_type", ["quad", pytest.param("tri", marks=pytest.mark.long)])
def test_threaded_kernel_follows_the_serial_one(tmp_path, cell_type):
    # Every kind of dof crosses the seam between the two chunks (they split the graded mesh
    # into a lower and an upper half): loaded (left), held (bottom), a velocity group (right),
    # a displacement group (top) and free ones; the couple sets of a split mesh are tied.
    split, tie, _ = split_mesh(graded_mesh(cell_type))
    loads = [Pressure("left", Trapezoid(P, 3 * H / C_D, 5 * H / C_D, 3 * H / C_D)), Symmetry("bottom", 1),
             PrescribedVelocity("right", 0, Constant(-0.1)), PrescribedDisplacement("top", 1, Ramp(0.2)),
             InitialVelocity(smooth_velocity)]
    runs = {}
    for threads in (1, 2):
        backend = make(split, loads, tie=tie, tmp_path=tmp_path, threads=threads)
        backend.watch(None, ("xx", "yy", "xy"))
        backend.start(0.8 * backend.critical_dt())
        backend.advance(150)
        runs[threads] = (_state(backend), backend.energies())
        assert backend.kernel_threads() == threads
    plan = backend._plan
    assert plan is not None and len(plan.shared_sites) > 0
    _assert_round_off(runs[1][0], runs[2][0])
    _energies_close(runs[1][1], runs[2][1])


@two_cores
def test_threaded_kernel_follows_releases_kills_and_dormant_cells(tmp_path):
    # A pulse from the left edge into a long strip: the kernel first visits only the cells near
    # the edge and more as the pulse runs (the chunks are cut again each time), then a line of
    # couple sets is released and cells are killed (new sites, new cells: new chunks).
    mesh = rectangle(40 * H, 6 * H, 40, 6)
    split, tie, _ = split_mesh(mesh)
    loads = [Pressure("left", Trapezoid(P, 3 * H / C_D, 5 * H / C_D, 3 * H / C_D)), Symmetry("bottom", 1)]
    runs = {}
    for threads in (1, 2):
        backend = make(split, loads, tie=tie, tmp_path=tmp_path, threads=threads)
        backend.start(0.8 * backend.critical_dt(released=True))
        backend.advance(30)
        active_early = len(backend.active_cells())
        backend.advance(30)
        assert active_early < len(backend.active_cells()) <= split.n_cells
        # Release the couple sets on the line x = 10 h.
        on_line = np.abs(split.points[:, 0] - 10 * H) < 1e-9 * H
        right = on_line & (split.centroids()[np.arange(split.n_nodes) // 4, 0] > 10 * H)
        new_tie = tie.copy()
        for site in np.unique(tie[right]):
            members = np.flatnonzero(right & (tie == site))
            new_tie[members] = members.min()
        backend.set_tie(new_tie)
        backend.advance(60)
        alive = np.ones(split.n_cells, dtype=bool)
        alive[[3, 50, 51]] = False
        backend.set_alive(alive)
        backend.advance(100)
        runs[threads] = (_state(backend), backend.energies())
    _assert_round_off(runs[1][0], runs[2][0])
    _energies_close(runs[1][1], runs[2][1])


# ------------------------------------------------------------------ the option
@pytest.mark.parametrize("value", [0, -1, 1.5, True, "2", float("nan"), float("inf"), 10**6])
def test_bad_thread_counts_are_refused_with_the_range(tmp_path, value):
    with pytest.raises(InputError, match="threads") as info:
        make(graded_mesh(), tmp_path=tmp_path, threads=value)
    assert "1" in str(info.value)


@two_cores
def test_a_run_records_its_threads_and_finds_the_same_events(tmp_path):
    import h5py

    from icrit.model.case import load_case
    from icrit.tools.run import run_case

    events = {}
    for threads in (1, 2):
        out = tmp_path / f"t{threads}"
        run_case(load_case("strength-rate"), out, backend="numpy", progress=False,
                 backend_options={"threads": threads})
        with h5py.File(out / "results.h5") as f:
            assert int(f.attrs["threads"]) == threads
            events[threads] = {k: f["events"][k][()] for k in ("kind", "step", "index", "time", "value")}
    assert len(events[1]["step"]) > 0
    for key in ("kind", "step", "index"):
        assert np.array_equal(events[1][key], events[2][key]), key
    # Event times and values are interpolated from the windows: round-off, as the fields.
    for key in ("time", "value"):
        np.testing.assert_allclose(events[2][key], events[1][key], rtol=ROUND_OFF)


def test_threads_is_refused_for_an_external_solver(tmp_path):
    from click.testing import CliRunner

    from icrit.cli import main

    result = CliRunner().invoke(main, ["run", "strength-rate", "--out", str(tmp_path / "x"), "--backend", "freefem",
                                       "--threads", "2"])
    assert result.exit_code != 0
    assert "--threads" in result.output and "numpy backend only" in result.output
    assert not (tmp_path / "x").exists()
