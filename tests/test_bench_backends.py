"""``icrit bench backends``: the figures are what the module says they are.

No timing is asserted (speed is measured by the benchmark, not by tests): only that every
figure is there, finite, and that the figures are put together as documented
(overhead = coupled − compute over the same blocks, per substep = coupled + criterion).
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from click.testing import CliRunner
from conftest import require_solver

from icrit.errors import InputError
from icrit.tools.bench_backends import backends_bench_command, bench_problem, run_benchmark


def test_bench_problem_is_a_square_of_cells_of_size_d():
    problem = bench_problem(100)
    assert problem.mesh.n_cells == 100 and problem.mesh.cell_type == "quad"
    d = problem.materials[0].d
    np.testing.assert_allclose(problem.mesh.points.max(axis=0), [10 * d, 10 * d], rtol=1e-12)


def test_numpy_figures_are_assembled_as_documented():
    report = run_benchmark([64], ["numpy"], steps=4, launch_block=2, echo=lambda line: None, repeats=2)
    (run,) = report["runs"]
    assert run["backend"] == "numpy" and run["n_cells"] == 64
    assert run["overhead_s"] == 0.0 and run["overhead_fraction"] == 0.0
    assert run["per_substep_s"] == pytest.approx(run["compute_s"] + run["criterion_s"], rel=1e-12)
    assert set(report["definitions"]) == {"compute", "overhead", "criterion"}


def test_freefem_figures_are_assembled_as_documented():
    require_solver("freefem")
    lines = []
    report = run_benchmark([64], ["freefem"], steps=6, launch_block=2, echo=lines.append, repeats=3)
    (run,) = report["runs"]
    wall, cpu = np.array(run["coupled_blocks_s"]), np.array(run["compute_blocks_s"])
    long_wall = np.array(run["compute_wall_blocks_s"])
    assert len(wall) == len(cpu) == len(long_wall) == 3
    assert all(math.isfinite(x) and x > 0 for x in (*wall, *cpu, *long_wall, run["criterion_s"], run["start_s"]))
    # Medians over the same blocks (float sums: equal up to round-off).
    assert run["coupled_s"] == pytest.approx(np.median(wall), rel=1e-12)
    assert run["compute_s"] == pytest.approx(np.median(cpu), rel=1e-12)
    assert run["overhead_s"] == pytest.approx(np.median(wall - cpu), rel=1e-12)
    assert run["overhead_fraction"] == pytest.approx(np.median(wall / cpu - 1.0), rel=1e-12)
    assert run["overhead_fraction_wall"] == pytest.approx(np.median(wall / long_wall - 1.0), rel=1e-12)
    assert run["per_substep_s"] == pytest.approx(run["coupled_s"] + run["criterion_s"], rel=1e-12)
    cpu_split = run["freefem_cpu_per_round_s"]
    assert set(cpu_split) == {"step", "stress", "write", "read", "ack"} and all(v >= 0 for v in cpu_split.values())
    # Every coupled round evaluated stresses, so their clock is part of compute.
    assert cpu_split["stress"] > 0
    assert len(run["load_average"]["before"]) == 3
    assert len(lines) == 1 and "overhead/compute" in lines[0] and "cross-check" in lines[0]
    # Rounds of the backend's block size (8), cut to the measured block of 6 substeps.
    assert run["block_substeps"] == 6 and math.isfinite(run["blocked_overhead_fraction"])
    assert run["blocked_per_substep_s"] > run["criterion_s"] and "in rounds of 6" in lines[0]


def test_command_writes_the_json_report(tmp_path):
    out = tmp_path / "bench.json"
    result = CliRunner().invoke(backends_bench_command, ["--sizes", "16", "--backends", "numpy", "--steps", "3",
                                                         "--repeats", "1", "--out", str(out)])
    assert result.exit_code == 0, result.output
    report = json.loads(out.read_text())
    assert report["runs"][0]["backend"] == "numpy" and "written" in result.output


def test_bad_arguments_are_refused():
    with pytest.raises(InputError):
        run_benchmark([16], ["numpy"], steps=0, launch_block=2, echo=lambda line: None)
    result = CliRunner().invoke(backends_bench_command, ["--sizes", "many", "--backends", "numpy"])
    assert result.exit_code != 0 and "--sizes" in result.output
