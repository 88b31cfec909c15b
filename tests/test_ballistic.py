"""Case pmma-ballistic: a steel cylinder onto a PMMA plate, element death, contact; icrit ballistic.

The case is a problem description with the study ``ballistic`` (:mod:`icrit.setups.ballistic`)
on the mesh generator ``plate-and-impactor``; the generic key ``materials.NAME.rigid`` it uses
is tested here too.
"""

from __future__ import annotations

import json
import math
from dataclasses import replace

import numpy as np
import pytest
from click.testing import CliRunner

from icrit.cli import main
from icrit.errors import InputError
from icrit.model.case import load_case
from icrit.model.generators import get_generator
from icrit.model.loads import PrescribedDisplacement, Symmetry
from icrit.model.materials import get_material
from icrit.results.files import read_results
from icrit.setups import build_setup
from icrit.setups.ballistic import dilatational_speed
from icrit.tools.ballistic import ballistic_limit
from icrit.tools.run import run_case

#: A thin plate keeps each run to a few seconds.
THIN = ["mesh.thickness=4e-3", "output.snapshots=0", "mesh.radius=20e-3"]


def _run(tmp_path, name, speed, extra=()):
    case = load_case("pmma-ballistic", THIN + [f"loads.impact.value=[0.0, {-speed}]"] + list(extra))
    summary = run_case(case, tmp_path / name, progress=False)
    return summary, read_results(tmp_path / name, fields=False)


@pytest.fixture(scope="module")
def fast(tmp_path_factory):
    return _run(tmp_path_factory.mktemp("fast"), "run", 600.0)


@pytest.mark.long
def test_fast_impact_perforates_and_slows_down(fast):
    summary, results = fast
    assert summary["perforated"] is True
    # The plate takes momentum and energy: the residual speed is below the impact speed,
    # and the impactor's nose has passed the plate's back face.
    assert 0 < summary["residual_velocity"] < 600.0
    assert summary["final_nose_position"] < -summary["thickness"]
    assert summary["eroded_cells"] > 0
    # Contact, viscosity and erosion keep the energy books closed (round-off; the monitor's limit is 10 %).
    assert np.nanmax(results.energy_balance_error()) < 1e-9
    assert results.energy["dissipated"][-1] > 0


@pytest.mark.long
def test_impactor_velocity_history_is_recorded_and_decreasing_on_the_whole(fast):
    _, results = fast
    v = -results.series["probes/impactor_velocity"]
    # The record at t = 0 is the full-step velocity v_{-1/2} + (dt/2) a_0, and a_0 already holds
    # the contact force of the touching faces: half a substep of deceleration (measured 0.06 %).
    assert v[0] == pytest.approx(600.0, rel=1e-2) and v[0] <= 600.0
    # The plate only pushes back (contact without adhesion): the impactor never speeds up
    # beyond its start, and ends slower.
    assert v.max() <= 600.0 * (1 + 1e-9) and v[-1] < v[0]


def test_slow_impact_does_not_perforate(tmp_path):
    summary, _ = _run(tmp_path, "slow", 20.0)
    assert summary["perforated"] is False and summary["residual_velocity"] == 0.0


def test_bisection_brackets_the_limit(tmp_path):
    result = ballistic_limit("pmma-ballistic", 4e-3, 50.0, 600.0, 0.3, tmp_path / "limit", sets=THIN[1:])
    lo, hi = result["bracket"]
    by_speed = {r["speed"]: r["perforated"] for r in result["runs"]}
    # The last bracket's ends are runs that did not / did perforate, and it is as narrow as asked.
    assert by_speed[lo] is False and by_speed[hi] is True
    assert hi - lo <= 0.3 * hi
    assert lo < result["limit"] < hi


@pytest.mark.long          # ~9 s: curves and limits of two plates; the bisection's own test is fast
def test_ballistic_command_writes_curves_limits_and_plot(tmp_path):
    out = tmp_path / "study"
    result = CliRunner().invoke(main, ["ballistic", "--thickness", "4e-3", "--speeds", "100,600", "--tol", "0.4",
                                       "--workers", "1", "--out", str(out), "--set", "mesh.radius=20e-3"])
    assert result.exit_code == 0, result.output
    data = json.loads((out / "ballistic.json").read_text())
    assert len(data["curves"]) == 2 and len(data["limits"]) == 1
    assert (out / "ballistic.png").read_bytes()[:4] == b"\x89PNG"
    # The fracture pattern of the slowest perforating run, drawn from its snapshots.
    pytest.importorskip("pyvista")
    (pattern,) = data["patterns"]
    assert pattern["speed"] == data["limits"][0]["bracket"][1] and pattern["eroded_cells"] > 0
    assert (out / pattern["files"][0]).read_bytes()[:4] == b"\x89PNG"
    assert "ballistic limit" in result.output


@pytest.mark.parametrize("override, field", [
    ("mesh.thickness=0.1e-3", "mesh.thickness"),               # one cell of 0.28 d across: refused (> 2x off d)
    ("mesh.fracture_radius=0.5", "mesh.fracture_radius"),       # beyond the plate
    ("mesh.impactor_radius=0.05", "mesh.impactor_radius"),      # wider than the plate
])
def test_bad_geometry_is_refused_before_running(override, field):
    with pytest.raises(InputError, match=field):
        build_setup(load_case("pmma-ballistic", [override]))


def test_rigid_impactor_perforates_with_closed_energy_books(tmp_path):
    """A rigid impactor (all its nodes one site) runs through the same contact and erosion."""
    summary, results = _run(tmp_path, "rigid", 600.0, ["materials.impactor.rigid=true"])
    assert summary["perforated"] is True
    assert np.nanmax(results.energy_balance_error()) < 1e-9
    assert np.ptp(results.series["probes/contact_force"]) > 0


# ------------------------------------------------------------------ the generator plate-and-impactor
GEOMETRY = {"thickness": 4e-3, "radius": 20e-3, "fracture_radius": 0.0, "impactor_radius": 2.5e-3,
            "impactor_length": 10e-3, "growth": 1.2, "impactor_cell_size": 0.0}


@pytest.mark.parametrize("cell, per_quad", [("quad", 1), ("tri", 2)])
def test_generator_makes_a_plate_and_an_impactor_sharing_no_node(cell, per_quad):
    """The two bodies touch along y = 0, share no node, and the fracture cells are of size h."""
    h = get_material("pmma-ballistic").d
    mesh = get_generator("plate-and-impactor").build({**GEOMETRY, "cell": cell}, h)
    target, impactor, fracture = (mesh.cell_groups[g] for g in ("target", "impactor", "fracture"))
    assert len(target) + len(impactor) == mesh.n_cells
    assert not np.intersect1d(np.unique(mesh.cells[target]), np.unique(mesh.cells[impactor])).size
    # The plate below y = 0, the impactor above, touching there.
    assert mesh.points[np.unique(mesh.cells[target]), 1].max() == 0.0
    assert mesh.points[np.unique(mesh.cells[impactor]), 1].min() == 0.0
    # Default fracture radius min(R_p, 3 R_i + H) = 11.5 mm: the plate's cells within it, of
    # width R_f / round(R_f / h) and height H / round(H / h) (the extents of a triangle are those
    # of its quad); 1e-9: round-off of the grid lines' coordinates.
    centres = mesh.centroids()
    assert np.all(centres[fracture, 0] < 11.5e-3) and np.isin(fracture, target).all()
    assert np.sum(centres[target, 0] < 11.5e-3) == len(fracture)
    n_z = round(4e-3 / h)
    extents = np.ptp(mesh.points[mesh.cells[fracture]], axis=1)
    np.testing.assert_allclose(extents[:, 0], 11.5e-3 / round(11.5e-3 / h), rtol=1e-9)
    np.testing.assert_allclose(extents[:, 1], 4e-3 / n_z, rtol=1e-9)
    assert len(fracture) == per_quad * n_z * round(11.5e-3 / h)
    # At least 4 impactor cells across its radius (h < R_i / 4 here: ceil(R_i / h) = 8).
    assert len(impactor) == per_quad * math.ceil(2.5e-3 / h) * math.ceil(10e-3 / h)
    for name in ("target_right", "target_left", "impactor_bottom", "impactor_top"):
        assert len(mesh.edge_groups[name]) > 0
    rim = mesh.points[mesh.nodes_of("target_right"), 0]
    assert np.all(rim == 20e-3)


@pytest.mark.parametrize("change, field", [
    ({"thickness": 0.1e-3}, "mesh.thickness"),                # one cell of 0.28 h across: refused (> 2x off h)
    ({"fracture_radius": 0.5}, "mesh.fracture_radius"),       # beyond the plate
    ({"impactor_radius": 0.05}, "mesh.impactor_radius"),      # wider than the plate
])
def test_generator_refuses_bad_geometry(change, field):
    with pytest.raises(InputError, match=field):
        get_generator("plate-and-impactor").build({**GEOMETRY, "cell": "quad", **change}, 0.355e-3)


# ------------------------------------------------------------------ the study ballistic
def test_study_derives_end_time_impactor_cells_and_density():
    """time.end, mesh.impactor_cell_size and the impactor's density from study.impactor_mass."""
    plate, steel = get_material("pmma-ballistic"), get_material("steel")
    R_i, L_i, H, V, mass = 2.5e-3, 10e-3, 4e-3, 300.0, 2.0e-3
    case = load_case("pmma-ballistic", THIN + [f"loads.impact.value=[0.0, {-V}]", f"study.impactor_mass={mass}"])
    setup = build_setup(case)
    rho = mass / (math.pi * R_i**2 * L_i)
    impactor = setup.problem.materials[1]
    # The same formulas as the study's (and the old builder's): equal to the last bit.
    assert impactor.rho == rho and (impactor.E, impactor.nu) == (steel.E, steel.nu)
    # 2 (H + L_i / 2) / V + 4 H / c_d(plate).
    assert setup.t_end == 2.0 * (H + 0.5 * L_i) / V + 4.0 * H / dilatational_speed(plate)
    # h c_i / c_t = 0.87 mm > R_i / 4: four cells across the radius, L_i / (R_i / 4) = 16 along.
    assert plate.d * dilatational_speed(replace(steel, rho=rho)) / dilatational_speed(plate) > R_i / 4
    assert case.data["mesh"]["impactor_cell_size"] == 0.0          # the file leaves it to the study
    assert len(setup.problem.mesh.cell_groups["impactor"]) == 4 * 16
    # The clamped rim: both components of the rim held.
    assert Symmetry("target_right", 0) in setup.problem.loads and Symmetry("target_right", 1) in setup.problem.loads


@pytest.mark.parametrize("overrides, field", [
    (["loads.impact.value=[10.0, -300.0]"], "loads.impact.value"),     # not along the axis
    (["loads.impact.value=[0.0, 300.0]"], "loads.impact.value"),       # away from the plate
    (["loads.impact.gradient=[0.0, 0.0, 0.0, 1.0]"], "loads.impact.gradient"),
    (["study.impactor_mass=1e-3", "materials.impactor.rho=8000.0"], "study.impactor_mass"),   # two densities
    (["body.analysis=plane_strain"], "body.analysis"),                 # the study's impactor is a cylinder
])
def test_study_refuses_what_it_cannot_read(overrides, field):
    with pytest.raises(InputError, match=field):
        build_setup(load_case("pmma-ballistic", overrides))


def test_clamped_rim_equals_zero_prescribed_displacements(tmp_path, monkeypatch):
    """supports.rim (kind fixed) gives the run the old case's two zero PrescribedDisplacements gave."""
    case = load_case("pmma-ballistic", THIN + ["loads.impact.value=[0.0, -600.0]"])
    fixed = run_case(case, tmp_path / "fixed", progress=False)
    setup = build_setup(case)
    zero = lambda t: 0.0 * np.asarray(t)                     # noqa: E731  (a history of value 0, as the old case)
    loads = tuple(load for load in setup.problem.loads if not isinstance(load, Symmetry))
    loads += (PrescribedDisplacement("target_right", 0, zero), PrescribedDisplacement("target_right", 1, zero))
    assert len(loads) == len(setup.problem.loads)
    setup.problem = replace(setup.problem, loads=loads)
    monkeypatch.setattr("icrit.tools.run.build_setup", lambda case: setup)
    prescribed = run_case(case, tmp_path / "prescribed", progress=False)
    a, b = read_results(tmp_path / "fixed", fields=False), read_results(tmp_path / "prescribed", fields=False)
    # Both hold u = v = 0 on the rim nodes and do no work there: measured identical to the last
    # bit; 1e-12 leaves room for a summation order only.
    for name in a.energy:
        scale = np.abs(a.energy[name]).max()
        np.testing.assert_allclose(b.energy[name], a.energy[name], rtol=1e-12, atol=1e-12 * scale)
    np.testing.assert_allclose(b.series["probes/impactor_velocity"], a.series["probes/impactor_velocity"], rtol=1e-12)
    assert prescribed["eroded_cells"] == fixed["eroded_cells"] > 0
    assert prescribed["residual_velocity"] == pytest.approx(fixed["residual_velocity"], rel=1e-12)


# ------------------------------------------------------------------ the generic key materials.NAME.rigid
def _two_materials(tmp_path, fracture: str = "") -> str:
    """A bar of 4 cells of size d: the left two of material soft, the right two of hard (rigid)."""
    path = tmp_path / "two.toml"
    path.write_text(f"""
[case]
model = "problem"
[mesh]
generator = "rectangle"
nx = 4
ny = 1
[groups.a]
of = "all"
x = [-inf, 0.7e-3]
[groups.b]
of = "all"
x = [0.7e-3, inf]
[materials.soft]
name = "pmma-ballistic"
groups = ["a"]
[materials.hard]
name = "pmma-ballistic"
groups = ["b"]
rigid = true
[time]
end = 1e-6
{fracture}
""")
    return str(path)


def test_rigid_material_moves_as_one_site(tmp_path):
    """Every node of the rigid material's cells is one site; the other nodes keep their own."""
    setup = build_setup(load_case(_two_materials(tmp_path)))
    mesh, tie = setup.problem.mesh, setup.problem.tie
    hard = np.unique(mesh.cells[mesh.cell_groups["b"]])
    soft_only = np.setdiff1d(np.unique(mesh.cells[mesh.cell_groups["a"]]), hard)
    assert len(hard) == 6 and len(np.unique(tie[hard])) == 1
    assert np.array_equal(tie[soft_only], soft_only)
    # Not rigid: every node its own site.
    plain = build_setup(load_case(_two_materials(tmp_path), ["materials.hard.rigid=false"]))
    assert np.array_equal(plain.problem.tie, np.arange(mesh.n_nodes))


def test_rigid_material_tied_to_another_body_is_refused(tmp_path):
    """In a split-node region the rigid body's nodes are tied to its neighbour's: refused, naming the key."""
    fracture = '[fracture.all]\nkind = "split-node"\ngroups = ["all"]\ndirections = ["x"]'
    with pytest.raises(InputError, match=r"materials\.hard\.rigid"):
        build_setup(load_case(_two_materials(tmp_path, fracture)))
