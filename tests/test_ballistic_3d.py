"""The solid ballistic model (case ``pmma-ballistic-3d``): the generator ``plate-and-impactor-3d``,
the study ``ballistic`` on a quarter model, and ``icrit ballistic --3d``.

Closed forms and exact identities: the O-grid section is a polygon inscribed in the circle, its
area converges to πR²/4 at the second order in the cell size (the chord error); the bodies touch
on z = 0 and share no node; the region's cells are cubes of h; a fast impactor perforates a thin
plate and a slow one does not, the energy books closed to round-off.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from click.testing import CliRunner

from icrit.cli import main
from icrit.errors import InputError
from icrit.model.case import load_case
from icrit.model.generators import get_generator
from icrit.model.materials import get_material
from icrit.model.mesh_generators.plate_and_impactor_3d import disc_sector
from icrit.results.files import read_results
from icrit.setups import build_setup
from icrit.tools.run import run_case

GEOMETRY = {"thickness": 2e-3, "width": 8e-3, "fracture_radius": 0.0, "fracture_depth": 0.0,
            "impactor_radius": 2.5e-3, "impactor_length": 10e-3, "impactor_cell_size": 0.0, "growth": 1.2,
            "coarse_size": 0.0, "symmetry": "quarter", "cell_size": 0.0}

#: A small, thin plate: a few seconds a run.
THIN = ["mesh.thickness=1.5e-3", "mesh.width=6e-3", "output.snapshots=1"]


def polygon_area(points, quads):
    x, y = points[quads, 0], points[quads, 1]
    return 0.5 * np.sum(x * np.roll(y, -1, axis=1) - np.roll(x, -1, axis=1) * y, axis=1)


# ------------------------------------------------------------------ the O-grid section
@pytest.mark.parametrize("symmetry, share", [("quarter", 0.25), ("half", 0.5)])
def test_disc_sector_is_an_inscribed_polygon_converging_at_second_order(symmetry, share):
    errors, sizes = [], []
    for n in (2, 4, 8, 16):
        points, quads = disc_sector(1.0, n, n, symmetry)
        area = polygon_area(points, quads)
        assert np.all(area > 0)                                   # every quad counter-clockwise
        radius = np.hypot(points[:, 0], points[:, 1])
        assert radius.max() == pytest.approx(1.0, rel=1e-14)      # the rim on the circle
        assert points[:, 1].min() == 0.0 and (symmetry == "half" or points[:, 0].min() == 0.0)
        errors.append(share * math.pi - area.sum())
        sizes.append(1.0 / n)
    assert all(e > 0 for e in errors)                             # inscribed: always below the circle
    rate = np.polyfit(np.log(sizes), np.log(errors), 1)[0]
    # The chord error of a polygon with k sides is ~ R^2 (2 pi)^3 / (12 k^2): second order.
    assert rate == pytest.approx(2.0, abs=0.1)


# ------------------------------------------------------------------ the generator
@pytest.mark.parametrize("symmetry", ["quarter", "half"])
def test_generator_makes_two_bodies_touching_on_the_surface(symmetry):
    h = get_material("pmma-ballistic").d
    mesh = get_generator("plate-and-impactor-3d").build({**GEOMETRY, "symmetry": symmetry}, h)
    target, impactor = mesh.cell_groups["target"], mesh.cell_groups["impactor"]
    on_target = np.zeros(mesh.n_nodes, dtype=bool)
    on_target[mesh.cells[target]] = True
    assert not on_target[mesh.cells[impactor]].any()               # no shared node
    # The nose on z = 0, the plate's top on z = 0 too: touching, not overlapping.
    z = mesh.points[:, 2]
    assert z[mesh.cells[impactor]].min() == 0.0 == z[mesh.cells[target]].max()
    # Faces on their planes.
    for group, axis, value in (("target_top", 2, 0.0), ("target_bottom", 2, -2e-3), ("target_ysym", 1, 0.0),
                               ("impactor_nose", 2, 0.0), ("impactor_top", 2, 10e-3), ("impactor_ysym", 1, 0.0)):
        assert np.allclose(mesh.points[mesh.face_groups[group], axis], value, atol=1e-15), group
    assert ("target_xsym" in mesh.face_groups) == (symmetry == "quarter")
    # The region's cells are cubes of h (the plate's thickness a whole number of them here: 2 mm / h -> 6).
    fracture = mesh.cell_groups["fracture"]
    edge = np.cbrt(mesh.cell_volumes()[fracture])
    assert np.allclose(edge, edge.mean(), rtol=1e-9)
    assert abs(edge.mean() / h - 1) < 0.10


def test_generator_refuses_a_region_outside_the_plate():
    h = get_material("pmma-ballistic").d
    with pytest.raises(InputError, match="mesh.fracture_radius"):
        get_generator("plate-and-impactor-3d").build({**GEOMETRY, "fracture_radius": 1e-3}, h)
    with pytest.raises(InputError, match="mesh.width"):
        get_generator("plate-and-impactor-3d").build({**GEOMETRY, "width": 0.0}, h)


# ------------------------------------------------------------------ the study in 3D
def test_quarter_model_holds_its_symmetry_planes_and_keeps_the_mass():
    setup = build_setup(load_case("pmma-ballistic-3d", THIN + ["study.impactor_mass=1.54e-3"]))
    held = {(load.group, load.component) for load in setup.problem.loads if type(load).__name__ == "Symmetry"}
    assert {("target_xsym", 0), ("target_ysym", 1), ("impactor_xsym", 0), ("impactor_ysym", 1)} <= held
    mesh = setup.problem.mesh
    impactor = mesh.cell_groups["impactor"]
    rho = setup.problem.materials[1].rho
    # The density from the meshed volume: four quarters weigh the mass given, to round-off.
    assert 4 * rho * mesh.cell_volumes()[impactor].sum() == pytest.approx(1.54e-3, rel=1e-12)


def test_the_study_refuses_a_half_model():
    with pytest.raises(InputError, match="mesh.symmetry"):
        build_setup(load_case("pmma-ballistic-3d", THIN + ["mesh.symmetry='half'"]))


@pytest.mark.parametrize("speed, perforates", [(600.0, True), (30.0, False)])
def test_fast_impactor_perforates_a_thin_plate_and_a_slow_one_does_not(tmp_path, speed, perforates):
    case = load_case("pmma-ballistic-3d", THIN + [f"loads.impact.value=[0.0, 0.0, {-speed}]"])
    summary = run_case(case, tmp_path / "run", progress=False)
    assert summary["perforated"] is perforates
    assert summary["contact_escaped_nodes"] >= 0
    if perforates:
        assert 0 < summary["residual_velocity"] < speed and summary["eroded_cells"] > 0
    results = read_results(tmp_path / "run", fields=False)
    # Contact and erosion keep the energy books closed (round-off; the monitor's limit is 10 %).
    assert np.nanmax(results.energy_balance_error()) < 1e-9


@pytest.mark.long          # ~20 s: a 4 mm plate at 300 m/s
def test_fragments_across_a_symmetry_plane_leave_the_contact(tmp_path):
    """Loose fragments of the eroded plate drift across x = 0 or y = 0, where their mirror images
    would be; the contact leaves them out (else they come back through the opening inside the
    impactor and stop the run as tunnelled) and says how many."""
    case = load_case("pmma-ballistic-3d", ["mesh.thickness=4e-3", "loads.impact.value=[0.0, 0.0, -300.0]",
                                           "output.snapshots=0"])
    summary = run_case(case, tmp_path / "run", progress=False)
    assert summary["perforated"] is True
    assert summary["contact_escaped_nodes"] > 0
    results = read_results(tmp_path / "run", fields=False)
    assert np.nanmax(results.energy_balance_error()) < 1e-9


@pytest.mark.long          # two thin plates, each on both models, and the pictures
def test_ballistic_3d_command_compares_with_the_axisymmetric_model(tmp_path):
    out = tmp_path / "study"
    result = CliRunner().invoke(main, ["ballistic", "--3d", "--thickness", "1.5e-3", "--speeds", "100,600",
                                       "--tol", "0.5", "--workers", "1", "--out", str(out)])
    assert result.exit_code == 0, result.output
    comparison = json.loads((out / "comparison.json").read_text())
    (row,) = comparison["limits"]
    assert row["limit_solid"] > 0 and row["limit_axisymmetric"] > 0
    assert row["relative_difference"] == pytest.approx(
        (row["limit_solid"] - row["limit_axisymmetric"]) / row["limit_axisymmetric"], rel=1e-12)
    assert (out / "comparison.png").read_bytes()[:4] == b"\x89PNG"
    pytest.importorskip("pyvista")
    data = json.loads((out / "ballistic.json").read_text())
    (pattern,) = data["patterns"]
    assert len(pattern["files"]) == 2                         # the front and the side
    for name in pattern["files"]:
        assert (out / name).read_bytes()[:4] == b"\x89PNG"
