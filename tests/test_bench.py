"""``icrit bench``: the plain-numpy baseline against the backend, the traffic models, the bandwidth,
the report's figures and the command's refusals."""

import json
import math
from dataclasses import replace

import numba
import numpy as np
import pytest
from click.testing import CliRunner

from icrit.adapters.numpy_backend import NumpyBackend
from icrit.cli import main
from icrit.criterion.window import IncubationWindow
from icrit.model.loads import InitialVelocity
from icrit.model.materials import get_material
from icrit.model.mesh import rectangle
from icrit.model.problem import Problem
from icrit.rules.element import ElementStressRule
from icrit.tools.bench import run_backend_benchmark, square_problem
from icrit.tools.bench_baseline import SCATTERS, STREAM_WORDS, PlainNumpyStep, fastest_scatter, stream_bandwidth


def _started(problem, tmp_path):
    backend = NumpyBackend(problem, tmp_path)
    dt = 0.9 * backend.critical_dt()
    backend.start(dt)
    return backend, dt


# ------------------------------------------------------------------ the baseline
@pytest.mark.parametrize("scatter", SCATTERS)
@pytest.mark.parametrize("cell_type", ["quad", "tri"])
def test_baseline_substeps_equal_the_backend(tmp_path, cell_type, scatter):
    problem = square_problem(64, cell_type)
    backend, dt = _started(problem, tmp_path)
    step = PlainNumpyStep(problem, dt, scatter=scatter)
    backend.advance(10)
    step.advance(10)
    u = backend.nodal_field("displacement")
    assert np.abs(u).max() > 0
    # The same terms summed in another order (and fused multiply-adds in the kernel): a few ulps
    # of |u| per substep; 1e-12 of the largest displacement leaves a factor ~100 over what is seen.
    assert np.abs(step.displacement() - u).max() <= 1e-12 * np.abs(u).max()
    sigma = backend.element_stress()
    # A stress is a difference of neighbouring displacements, about 1e-2 of |u| here, so its
    # round-off relative to the largest stress is ~100 times that of u: 1e-10.
    assert np.abs(step.cell_stress() - sigma).max() <= 1e-10 * np.abs(sigma).max()


def test_baseline_window_mean_is_the_mean_of_the_last_samples():
    # A window of 20 substeps (τ = 20 Δt) and a velocity of 500 sin(πx/L) m/s: the cells ring, and
    # the windows of some (not all: measured 14 of 32) reach σc = 48 MPa within 3 windows.
    dt = 2e-8
    material = replace(get_material("homalite-100"), tau=20 * dt)
    side, h = 4, material.d
    velocity = InitialVelocity(lambda p: np.column_stack([500.0 * np.sin(np.pi * p[:, 0] / (side * h)),
                                                          np.zeros(len(p))]))
    problem = Problem(rectangle(side * h, side * h, side, side), (material,), "plane_strain", (velocity,))
    step = PlainNumpyStep(problem, dt)
    m = step.window_substeps
    assert m == 20
    samples, fired = [], np.zeros((problem.mesh.n_cells, 2), dtype=bool)
    for _ in range(3 * m):
        step.advance(1)
        samples.append(step.cell_stress())
        # Before the window is full the missing samples are zeros.
        direct = np.sum(samples[-m:], axis=0) / m
        fired |= direct >= material.sigma_c
    # The running sum has added and subtracted 3 m samples: its round-off is a few tens of ulps
    # of the largest stress; 1e-13 of it is ~500 ulps.
    scale = np.abs(samples).max()
    assert np.abs(step.window_mean() - direct).max() <= 1e-13 * scale
    assert fired.any() and not fired.all()
    assert np.array_equal(step.fired(), fired)


def test_fastest_scatter_is_the_one_of_the_lower_time(tmp_path):
    step = PlainNumpyStep(square_problem(16, "quad"), 1e-8)
    step.advance(2)
    name, seconds = fastest_scatter(step, repeats=2)
    assert set(seconds) == set(SCATTERS) and step.scatter == name
    assert seconds[name] == min(seconds.values())


def test_baseline_refuses_what_it_does_not_model():
    from icrit.errors import InputError
    from icrit.model.loads import Pressure

    mesh = rectangle(1.0, 1.0, 2, 2)
    loaded = Problem(mesh, (get_material("homalite-100"),), "plane_strain", (Pressure("top", 1.0),))
    with pytest.raises(InputError, match="problem"):
        PlainNumpyStep(loaded, 1e-8)
    with pytest.raises(InputError, match="scatter"):
        PlainNumpyStep(square_problem(4), 1e-8, scatter="sort")
    with pytest.raises(InputError, match="dt"):
        PlainNumpyStep(square_problem(4), float("nan"))


# ------------------------------------------------------------------ traffic models
def test_backend_traffic_is_the_nbytes_of_the_arrays_it_names(tmp_path):
    problem = square_problem(100, "quad")
    backend, _ = _started(problem, tmp_path)
    backend.advance(2)
    assert len(backend.active_cells()) == problem.mesh.n_cells       # every cell visited: whole arrays
    traffic = backend.substep_traffic()
    read_and_written = {"u", "v", "a", "f"}
    for name in ("order", "cell_sites", "ke_id", "first", "last", "watch_slot", "stress_out", "code", "mass",
                 "inv_mass", "table", *read_and_written):
        assert traffic[name] == (2 if name in read_and_written else 1) * getattr(backend, "_" + name).nbytes, name
    assert traffic["fext"] == traffic["loads"] == 0                  # no applied loads
    # Per cell: 4 int32 sites + ids and masks, 2 stresses; per node 2 dofs of u, v, a, f read and
    # written, a dof code, the mass and its inverse.
    n, nodes = problem.mesh.n_cells, problem.mesh.n_nodes
    per_cell = 4 + 16 + 4 + 1 + 1 + 4 + 16
    per_node = 4 * 2 * 2 * 8 + 2 * 4 + 8 + 8
    assert sum(traffic.values()) == per_cell * n + per_node * nodes + backend._table.nbytes


@pytest.mark.parametrize("dt, per_quantity", [(1e-3, 8), (0.1, 9)])       # block mode, exact mode
def test_window_push_traffic_in_float64_streams(dt, per_quantity):
    window = IncubationWindow(10, tau=1.0, dt=dt)
    assert window.layout.exact == (per_quantity == 9)
    assert sum(window.push_traffic().values()) == 8 * per_quantity * 10


def test_sparse_window_traffic_adds_the_scan_and_the_column_map():
    window = IncubationWindow(10, tau=1.0, dt=1e-3, sparse=True)
    window.reset()
    q = np.zeros(10)
    q[[1, 4, 7]] = 1.0
    window.push(q)
    assert window.n_with_history == 3 and window.sparse
    # 8 float64 per column with a history, the scan of the 10 samples (float64) and flags (uint8),
    # the int64 column map.
    assert sum(window.push_traffic().values()) == 8 * 8 * 3 + 8 * 10 + 10 + 8 * 3


def test_rule_traffic_sums_its_windows_and_the_crossing_test(tmp_path):
    problem = square_problem(100, "tri")
    backend, dt = _started(problem, tmp_path)
    rule = ElementStressRule(directions=("x", "y"), action="none")
    assert rule.window_traffic() == {}
    rule.attach(backend, problem, dt)
    backend.advance(1)
    rule.after_substep(backend, 1)
    (_, _, window), = rule.groups
    traffic = rule.window_traffic()
    # The crossing test reads the current value of each quantity (for the largest; the scan of
    # the previous values too only runs at a substep where one reaches the strength).
    assert traffic["crossing"] == 8 * window.n
    assert sum(traffic.values()) == sum(window.push_traffic().values()) + 8 * window.n


# ------------------------------------------------------------------ bandwidth and report
def test_stream_bandwidth_counts_words_as_stream():
    figures = stream_bandwidth(megabytes=1.0, repeats=2)
    n = figures["array_bytes"] // 8
    for name, words in STREAM_WORDS.items():
        assert figures[f"{name}_gb_s"] == words * 8 * n / figures["best_seconds"][name] / 1e9
    assert figures["bandwidth_gb_s"] == figures["triad_gb_s"] > 0 and not figures["write_allocate_counted"]


def test_report_has_the_repeats_the_baseline_and_the_bandwidth_fraction(tmp_path):
    out = tmp_path / "bench.json"
    report = run_backend_benchmark([64], steps=3, out=out, repeats=2, baseline=True, bandwidth_megabytes=2.0)
    assert json.loads(out.read_text()) == report
    bandwidth = report["bandwidth"]["bandwidth_gb_s"]
    assert bandwidth > 0 and report["repeats"] == 2
    assert [row["cell_type"] for row in report["runs"]] == ["quad", "tri"]
    for row in report["runs"]:
        rates = row["element_steps_per_s_all"]
        assert len(rates) == 2 and all(r > 0 for r in rates)
        assert row["element_steps_per_s"] == np.median(rates) and row["element_steps_per_s_best"] == max(rates)
        by_array = row["bytes_moved_per_cell_by_array"]
        moved = sum(by_array["backend"].values()) + sum(by_array["criterion"].values())
        # A sum of the same terms in another order: equal to a few ulps.
        assert row["bytes_moved_per_cell"] == pytest.approx(moved, rel=1e-12) and moved > 0
        assert row["bandwidth_fraction"] == row["bytes_moved_per_cell"] * row["element_steps_per_s"] / (
            bandwidth * 1e9)
        base = row["baseline"]
        assert len(base["element_steps_per_s_all"]) == 2 and base["scatter"] in SCATTERS
        ratio = row["speed_ratio_vs_baseline"]
        assert math.isfinite(ratio) and ratio == row["element_steps_per_s"] / base["element_steps_per_s"] > 0
        assert len(row["load_average"]["before"]) == 3


# ------------------------------------------------------------------ the command
def test_bench_command_prints_the_bandwidth_first(tmp_path):
    out = tmp_path / "bench.json"
    result = CliRunner().invoke(main, ["bench", "--sizes", "50", "--steps", "2", "--repeats", "1", "--baseline",
                                       "--out", str(out)])
    assert result.exit_code == 0, result.output
    lines = result.output.splitlines()
    assert lines[0].startswith("memory bandwidth") and "triad" in lines[0]
    assert "numpy baseline" in lines[1] and "B/cell moved per substep" in lines[1]
    assert len(json.loads(out.read_text())["runs"]) == 2


@pytest.mark.parametrize("repeats", ["0", "-3"])
def test_bench_command_refuses_a_bad_repeats(tmp_path, repeats):
    out = tmp_path / "bench.json"
    result = CliRunner().invoke(main, ["bench", "--repeats", repeats, "--sizes", "50", "--out", str(out)])
    assert result.exit_code == 1 and "--repeats" in result.output and "Traceback" not in result.output
    assert not out.exists()


@pytest.mark.skipif(numba.config.NUMBA_NUM_THREADS < 2, reason="the machine has one core")
@pytest.mark.long          # compiles the threaded triangle kernel (~10 s on a cold cache)
def test_bench_measures_each_thread_count(tmp_path):
    out = tmp_path / "bench.json"
    result = CliRunner().invoke(main, ["bench", "--sizes", "64", "--steps", "2", "--repeats", "1", "--threads", "1,2",
                                       "--out", str(out)])
    assert result.exit_code == 0, result.output
    report = json.loads(out.read_text())
    assert report["kernel_threads"] == [1, 2]
    assert [(row["cell_type"], row["threads"]) for row in report["runs"]] == [
        ("quad", 1), ("quad", 2), ("tri", 1), ("tri", 2)]
    # The bandwidth measured is one core's: only the one-thread rows are set against it.
    assert all(("bandwidth_fraction" in row) == (row["threads"] == 1) for row in report["runs"])
    assert "2 threads" in result.output


@pytest.mark.parametrize("threads", ["0", "x", "1,99"])
def test_bench_command_refuses_bad_thread_counts(tmp_path, threads):
    out = tmp_path / "bench.json"
    result = CliRunner().invoke(main, ["bench", "--threads", threads, "--sizes", "50", "--out", str(out)])
    assert result.exit_code == 1 and "--threads" in result.output and "Traceback" not in result.output
    assert not out.exists()


def test_bench_in_3d_measures_hexahedra_and_tetrahedra(tmp_path):
    out = tmp_path / "bench.json"
    report = run_backend_benchmark([300], steps=2, out=out, repeats=1, bandwidth_megabytes=2.0, dim=3)
    assert "zz" in report["benchmark"]
    rows = report["runs"]
    assert [row["cell_type"] for row in rows] == ["hex", "tet"]
    for row in rows:
        assert row["element_steps_per_s"] > 0 and row["bytes_per_cell"] > 0
        by_array = row["bytes_moved_per_cell_by_array"]
        # Three dofs a site: u, v, a and f stream 3 x 8 bytes a site, read and written.
        n_sites = row["n_nodes"]
        assert by_array["backend"]["u"] * row["n_cells"] == pytest.approx(2 * 3 * 8 * n_sites)
    assert rows[0]["n_cells"] == 7 ** 3 and rows[1]["n_cells"] == 6 * 4 ** 3


def test_bench_refuses_the_baseline_in_3d(tmp_path):
    out = tmp_path / "bench.json"
    result = CliRunner().invoke(main, ["bench", "--dim", "3", "--baseline", "--sizes", "50", "--out", str(out)])
    assert result.exit_code == 1 and "--baseline" in result.output and "Traceback" not in result.output
    assert not out.exists()


def test_held_bytes_count_a_view_as_its_owner():
    from icrit.tools.bench import _array_bytes

    class Holder:
        def __init__(self):
            self.state = np.zeros(1000)
            self.view = self.state[:500]            # no memory of its own
            self.shape = self.state.reshape(10, 100)

    assert _array_bytes(Holder()) == 8000
