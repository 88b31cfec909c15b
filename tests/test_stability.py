"""Numerical stability under stress (icrit.tools.stress_test): the studies' building blocks and the command.

Closed forms: the uniaxial-strain strip has the stability limit h/c_d (lumped-mass
chain, ω_max = 2c_d/h); a stable leapfrog run keeps S <= H/(1 − r²); an unstable
mode grows by |λ| = c + sqrt(c² − 1), c = 2r² − 1, per substep; releases and
kills keep kinetic + strain + released − external equal to the initial energy.
"""

from __future__ import annotations

import json
import math
from dataclasses import replace

import numpy as np
import pytest
from click.testing import CliRunner

from icrit.cli import main
from icrit.model.loads import Symmetry
from icrit.model.mesh import rectangle
from icrit.model.problem import Problem
from icrit.tools.stress_test import (
    MATERIAL,
    QUICK,
    STUDIES,
    H,
    fracture_run,
    jittered_mesh,
    largest_stable_factor,
    node_masses,
    storm_run,
    white_noise_velocity,
    without_rigid_motion,
)

try:
    from icrit.adapters.numpy_backend import NumpyBackend
except ModuleNotFoundError:       # source tree without an install
    from adapters.numpy_backend import NumpyBackend

SMALL = replace(QUICK, plate_cells=(12, 6))


@pytest.mark.parametrize("cell_type", ["quad", "tri"])
def test_jittered_mesh_moves_interior_nodes_only_and_folds_no_cell(cell_type):
    mesh = rectangle(8 * H, 8 * H, 8, 8, cell_type=cell_type)
    moved = jittered_mesh(mesh, 0.3, seed=7)
    shift = moved.points - mesh.points
    boundary = np.any((mesh.points < 1e-12) | (mesh.points > 8 * H - 1e-12), axis=1)
    assert np.all(shift[boundary] == 0.0)
    assert np.abs(shift).max() <= 0.3 * H
    assert np.abs(shift[~boundary]).max() > 0.2 * H              # the jitter is not vacuous
    # Corner Jacobians (Q4) or areas (T3) positive: no folded cell.
    xy = moved.points[moved.cells]
    a, b = np.roll(xy, -1, axis=1) - xy, np.roll(xy, 1, axis=1) - xy
    assert np.all(a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0] > 0)


@pytest.mark.parametrize("analysis", ["plane_strain", "axisymmetric"])
def test_rigid_motion_is_removed_from_initial_velocities(analysis):
    mesh = rectangle(4 * H, 3 * H, 4, 3, x0=H)
    masses = node_masses(Problem(mesh, (MATERIAL,), analysis))
    v = without_rigid_motion(np.random.default_rng(1).standard_normal((mesh.n_nodes, 2)), masses,
                             mesh.points, analysis)
    scale = masses @ np.abs(v).sum(axis=1)
    # Mass-weighted projection: round-off only.
    assert abs(masses @ v[:, 1]) <= 1e-14 * scale
    if analysis == "plane_strain":
        assert np.abs(masses @ v).max() <= 1e-14 * scale
        r = mesh.points - (masses @ mesh.points) / masses.sum()
        assert abs(masses @ (r[:, 0] * v[:, 1] - r[:, 1] * v[:, 0])) <= 1e-14 * scale * 4 * H


def test_bisection_finds_the_exact_limit_of_a_uniaxial_strip(tmp_path):
    strip = rectangle(30 * H, H, 30, 1)
    base = Problem(strip, (MATERIAL,), "plane_strain", (Symmetry("top", 1), Symmetry("bottom", 1)))
    problem = replace(base, loads=base.loads + (white_noise_velocity(strip, node_masses(base), 2, "plane_strain"),))
    limit = NumpyBackend(problem, tmp_path).critical_dt()
    assert limit == pytest.approx(H / MATERIAL.c_d("plane_strain"), rel=1e-8)     # ω_max = 2 c_d / h
    factor, stable_at_upper = largest_stable_factor(problem, limit, 4000, 1e-4)
    # Stable at the limit; above it by more than the resolution the top mode grows as
    # exp(N sqrt(8δ)) and the growth check stops the run within the 4000 substeps.
    assert not stable_at_upper
    assert 1.0 <= factor <= 1.0 + 1e-4


@pytest.mark.parametrize("action", ["ties", "erode"])
def test_fracture_of_a_notched_plate_balances_the_energy(action):
    run = fracture_run(action, SMALL, t_end_over_tau=20.0)
    kind = "release" if action == "ties" else "kill"
    assert run["events"][kind] > 10                               # the plate does fracture
    # Releases book nothing (state carried over), kills book what they remove: the balance is
    # exact to round-off (~1e-13 measured); 1e-9 is far inside the 1 % asked.
    assert run["max_relative_imbalance"] <= 1e-9
    if action == "erode":
        assert run["released"] > 0 and run["energy_booked_by_kills"] == pytest.approx(run["released"], rel=1e-12)
    else:
        assert abs(run["released"]) <= 1e-12 * run["external_work"]


@pytest.mark.parametrize("kind", ["release", "kill"])
def test_storm_at_the_element_bound_stays_stable(kind):
    storm = storm_run(kind, SMALL, "released")
    assert storm["changed"] > 10
    assert storm["caught_at_substep"] is None
    assert storm["max_relative_imbalance"] <= 1e-9                # round-off, see above
    assert storm["finite"]


def test_release_storm_above_the_element_bound_is_caught_cleanly():
    # 0.9 x the tied limit exceeds the element bound of this mesh (ratio 0.82): once every set of
    # the block is apart, the released cells' top mode is unstable and the growth check stops it.
    storm = storm_run("release", SMALL, "tied")
    assert storm["caught_at_substep"] is not None and storm["caught_at_substep"] <= 50
    assert storm["finite"]


def test_stress_test_command_writes_its_report(tmp_path):
    out = tmp_path / "st"
    result = CliRunner().invoke(main, ["stress-test", "--quick", "--out", str(out), "--only", "long_run",
                                       "--only", "releases"])
    assert result.exit_code == 0, result.output
    report = json.loads((out / "stress_test.json").read_text())
    assert report["mode"] == "quick" and report["studies"] == ["long_run", "releases"]
    assert report["n_passed"] == report["n_checks"] > 0
    assert (out / "long_run.png").stat().st_size > 0 and (out / "releases.png").stat().st_size > 0
    text = (out / "stress_test.md").read_text()
    assert "## Long runs" in text and "## Releases" in text and "FAIL" not in text
    bad = CliRunner().invoke(main, ["stress-test", "--quick", "--out", str(out), "--only", "nothing"])
    assert bad.exit_code != 0


@pytest.mark.long
def test_stress_test_quick_runs_every_study(tmp_path):
    # The CI run of the command (~15 s on two cores; test_stress_test_command_writes_its_report is its
    # fast sibling).
    out = tmp_path / "quick"
    result = CliRunner().invoke(main, ["stress-test", "--quick", "--out", str(out)])
    assert result.exit_code == 0, result.output
    report = json.loads((out / "stress_test.json").read_text())
    assert report["studies"] == list(STUDIES)
    assert report["n_passed"] == report["n_checks"]
    rows = report["results"]["dt_limit"]["rows"]
    assert len(rows) == 8 and all(1.0 <= r["largest_stable_factor"] < 1.1 for r in rows)
    assert math.isfinite(report["results"]["precision"]["speed"]["backend"]["speed_up"])
    assert sorted(report["figures"]) == ["dt_limit.png", "long_run.png", "precision.png", "releases.png"]
