"""The example problems of cases/examples: user geometries (.geo) meshed by icrit and run.

Each asserts what its header says it shows, on numpy and (within what it supports) FreeFEM.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from conftest import require_solver

from icrit.errors import InputError
from icrit.model.case import load_case
from icrit.model.materials import get_material
from icrit.results.files import read_results
from icrit.tools.check import check_case
from icrit.tools.run import run_case

EXAMPLES = Path(__file__).parents[1] / "cases" / "examples"
D = get_material("pmma-ballistic").d
HOLE_RADIUS = 1.0e-3
# Allowed distance of an event from where it is expected: half a cell (d) around the point.
WITHIN = 0.5 * D


def _events(folder):
    events = read_results(folder).events
    return np.asarray(events["x"]), np.asarray(events["y"]), np.asarray(events["time"])


@pytest.fixture(scope="module")
def hole_plate_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("hole-plate") / "run"
    with pytest.warns(UserWarning, match="criterion \\(5\\) assumes cells of size d"):
        summary = run_case(load_case(str(EXAMPLES / "hole-plate.toml")), out, progress=False)
    return summary, out


def test_hole_plate_cracks_start_at_the_poles(hole_plate_run):
    """30 MPa far field (below sigma_c = 72 MPa): the first releases are at the hole's poles
    x = 0, y = +-r (the stress concentration), every release in the annulus r <= 3 mm."""
    summary, out = hole_plate_run
    assert summary["status"] == "complete"
    assert summary["n_events"] > 0
    assert abs(summary["first_event_x"]) < WITHIN
    assert abs(abs(summary["first_event_y"]) - HOLE_RADIUS) < WITHIN
    x, y, _ = _events(out)
    assert np.all(np.hypot(x, y) <= 3.0e-3 + WITHIN)
    # The cracks grow away from the hole along x = 0: every release is nearer the y axis than the hole's radius.
    assert np.all(np.abs(x) < HOLE_RADIUS)


def test_hole_plate_below_the_concentrated_strength_does_not_break(tmp_path):
    """Half the pull (15 MPa: about 45 MPa at the poles, below sigma_c): no release at all."""
    case = load_case(str(EXAMPLES / "hole-plate.toml"), ["loads.pull-left.history.amplitude=-15e6",
                                                         "loads.pull-right.history.amplitude=-15e6"])
    with pytest.warns(UserWarning):
        summary = run_case(case, tmp_path / "run", progress=False)
    assert summary["n_events"] == 0


def test_hole_plate_on_freefem_equals_numpy(tmp_path):
    """On triangles FreeFEM solves the same discrete system as numpy: the same releases at the
    same times (rtol 1e-9: round-off of two solvers on the same matrices)."""
    require_solver("freefem")
    runs = {}
    for backend in ("numpy", "freefem"):
        case = load_case(str(EXAMPLES / "hole-plate.toml"), ['mesh.cell="tri"'])
        with pytest.warns(UserWarning):
            runs[backend] = run_case(case, tmp_path / backend, backend=backend, progress=False)
    assert runs["numpy"]["n_events"] > 0
    assert runs["freefem"]["n_events"] == runs["numpy"]["n_events"]
    assert runs["freefem"]["first_event_time"] == pytest.approx(runs["numpy"]["first_event_time"], rel=1e-9)
    _, _, t_numpy = _events(tmp_path / "numpy")
    _, _, t_freefem = _events(tmp_path / "freefem")
    np.testing.assert_allclose(np.sort(t_freefem), np.sort(t_numpy), rtol=1e-9)


def test_three_point_bend_cracks_from_the_notch(tmp_path):
    """The striker's impact bends the beam: the first release is at the notch tip (x = 0,
    y = 3 mm); the striker slows down (its momentum goes into the beam through the contact)."""
    with pytest.warns(UserWarning):
        summary = run_case(load_case(str(EXAMPLES / "three-point-bend.toml")), tmp_path / "run", progress=False)
    assert summary["n_events"] > 0
    assert abs(summary["first_event_x"]) < WITHIN
    assert abs(summary["first_event_y"] - 3.0e-3) < WITHIN
    x, y, _ = _events(tmp_path / "run")
    assert np.all((np.abs(x) <= 3.0e-3 + WITHIN) & (y <= 8.0e-3 + WITHIN))      # inside the zone
    run = read_results(tmp_path / "run")
    velocity = np.asarray(run.series["probes/striker"])
    assert velocity[0] == pytest.approx(-20.0)
    # Slower by far: most of its momentum is in the beam (the top node's velocity rings, so only
    # a bound: measured -1.6 m/s at 30 us).
    assert abs(velocity[-1]) < 0.5 * 20.0
    # Contact forces do no net work: the balance holds to round-off (measured 1e-13).
    assert np.max(np.abs(run.energy_balance_error())) < 1e-9


def test_three_point_bend_on_freefem_equals_numpy(tmp_path):
    """FreeFEM runs the contact with the numpy backend's pass on its contact sites: on triangles
    the same releases at the same times, the same striker velocity and energies. Tolerances
    1e-9: round-off of two solvers on the same matrices (measured over the whole run: event
    times 8e-14, striker velocity 4e-12 of 20 m/s, energies 5e-13 of the conserved energy)."""
    require_solver("freefem")
    runs = {}
    for backend in ("numpy", "freefem"):
        case = load_case(str(EXAMPLES / "three-point-bend.toml"), ['mesh.cell="tri"'])
        with pytest.warns(UserWarning):
            runs[backend] = run_case(case, tmp_path / backend, backend=backend, progress=False)
    assert runs["numpy"]["n_events"] > 0
    assert abs(runs["numpy"]["first_event_y"] - 3.0e-3) < WITHIN          # at the notch tip
    assert runs["freefem"]["n_events"] == runs["numpy"]["n_events"]
    assert runs["freefem"]["first_event_time"] == pytest.approx(runs["numpy"]["first_event_time"], rel=1e-9)
    _, _, t_numpy = _events(tmp_path / "numpy")
    _, _, t_freefem = _events(tmp_path / "freefem")
    np.testing.assert_allclose(np.sort(t_freefem), np.sort(t_numpy), rtol=1e-9)
    a, b = read_results(tmp_path / "numpy"), read_results(tmp_path / "freefem")
    np.testing.assert_allclose(b.series["probes/striker"], a.series["probes/striker"], rtol=0, atol=1e-9 * 20.0)
    scale = np.abs(a.energy["conserved"]).max()
    for term in ("strain", "released", "dissipated", "conserved"):
        np.testing.assert_allclose(b.energy[term], a.energy[term], rtol=0, atol=1e-9 * scale, err_msg=term)
    # The contact's work is in dissipated: the balance holds to round-off (measured 3e-13).
    assert np.nanmax(np.abs(b.energy_balance_error())) < 1e-9


def test_three_point_bend_is_refused_where_contact_is_missing(tmp_path):
    """GetDP has no contact: refused before the run, naming the feature and the key."""
    with pytest.raises(InputError, match=r"contact\) \(contacts.impact\)"), pytest.warns(UserWarning):
        run_case(load_case(str(EXAMPLES / "three-point-bend.toml")), tmp_path / "run", backend="getdp",
                 progress=False)
    assert not (tmp_path / "run").exists()


@pytest.mark.parametrize("name", ["hole-plate", "three-point-bend"])
def test_examples_check(name):
    """`icrit check` figures of the examples: the substep the run takes, within its limit."""
    with pytest.warns(UserWarning):
        report = check_case(load_case(str(EXAMPLES / f"{name}.toml")), bench_file=None)
    assert 0 < report["dt"] <= report["stability_limit"]
    assert report["cells"] > 100 and report["memory_bytes"] > 0
