"""Solid (3D) problem descriptions: the box generator, the 3D keys, and the 3D closed-form cases.

The cases ``strength-rate-3d`` and ``pulse-threshold-3d`` are the 2D cases on a box of
hexahedra or tetrahedra. Closed forms and exact identities:

* the homogeneous ramp of the strength-rate bar is linear in x, y, z, which hexahedra and
  tetrahedra represent exactly, so the fracture time is the ramp's closed form (derived again in
  tests/test_cases.py) to round-off;
* the pulse-threshold strip in uniaxial strain one hexahedron thick, with u_y and u_z held on its
  long faces, is the plane-strain Q4 strip of the 2D case (same stiffness, same lumped masses
  per thickness: tests/test_solid_backend.py), so the threshold amplitude is the 2D case's to
  round-off, and both are the closed form sigma_c max(1, tau/T) to the discretisation's error.
"""

from __future__ import annotations

import json

import h5py
import numpy as np
import pytest
from test_cases import ramp_time

from icrit.errors import InputError, UnknownNameError
from icrit.model.case import load_case
from icrit.model.materials import get_material
from icrit.model.volume_mesh import VolumeMesh
from icrit.setups import build_setup
from icrit.tools.run import run_case


def run(tmp_path, case, overrides=(), name="run"):
    summary = run_case(load_case(case, list(overrides)), tmp_path / name, progress=False)
    with h5py.File(tmp_path / name / "results.h5", "r") as f:
        assert bool(f.attrs["complete"])
        assert json.loads(f.attrs["summary"])["n_events"] == summary["n_events"]
    return summary


# ------------------------------------------------------------------ the description
def test_box_generator_names_the_rectangles_groups_and_the_z_faces():
    setup = build_setup(load_case("strength-rate-3d", ["mesh.nx=3", "mesh.ny=2", "mesh.nz=2"]))
    mesh = setup.problem.mesh
    assert isinstance(mesh, VolumeMesh) and setup.problem.dim == 3
    d = get_material("homalite-100").d
    assert mesh.n_cells == 12
    assert np.allclose(mesh.points.max(axis=0), [3 * d, 2 * d, 2 * d], rtol=1e-14)
    # Each face group lies on its plane.
    for name, axis, value in (("left", 0, 0.0), ("right", 0, 3 * d), ("bottom", 1, 0.0), ("top", 1, 2 * d),
                              ("back", 2, 0.0), ("front", 2, 2 * d)):
        assert np.allclose(mesh.points[mesh.nodes_of(name), axis], value, atol=1e-15), name


def test_box_of_tetrahedra_and_groups_with_a_z_limit():
    d = get_material("homalite-100").d
    case = load_case("strength-rate-3d", ['mesh.cell="tet"', "mesh.nz=2", "mesh.ny=1", "mesh.nx=2"])
    case.data["groups"] = {"lower": {"of": "all", "x": [], "y": [], "z": [0.0, d]},
                           "lowface": {"of": "left", "x": [], "y": [], "z": [-1.0, d]}}
    mesh = build_setup(case).problem.mesh
    assert mesh.cell_type == "tet" and mesh.n_cells == 6 * 4
    # Cells by centroid, faces by midpoint: the lower of the two layers.
    assert len(mesh.cell_groups["lower"]) == 12
    assert np.all(mesh.centroids()[mesh.cell_groups["lower"], 2] < d)
    faces = mesh.face_groups["lowface"]
    assert len(faces) == len(mesh.face_groups["left"]) // 2
    assert np.all(mesh.points[faces].mean(axis=1)[:, 2] < d)


def test_a_z_limit_with_no_member_is_refused_with_the_limits():
    case = load_case("strength-rate-3d")
    case.data["groups"] = {"none": {"of": "all", "x": [], "y": [], "z": [5.0, 6.0]}}
    with pytest.raises(InputError, match=r"groups.none.*z \[5.0, 6.0\]"):
        build_setup(case)


@pytest.mark.parametrize("overrides, match", [
    (['body.analysis="plane_strain"'], r"body.analysis.*\"solid\" for a 3D mesh"),
    (["fracture.bar.directions=['t']"], r"fracture.bar.directions.*hoop stress"),
    (["loads.left.component='t'"], r"loads.left.component"),
])
def test_solid_case_refusals_name_the_key(overrides, match):
    with pytest.raises((InputError, UnknownNameError), match=match):
        build_setup(load_case("strength-rate-3d", overrides))


@pytest.mark.parametrize("overrides, match", [
    (['body.analysis="solid"'], r"body.analysis.*needs a 3D mesh"),
    (["fracture.bar.directions=['z']"], r"fracture.bar.directions = 'z'.*solid"),
])
def test_2d_case_refuses_the_solid_keys(overrides, match):
    with pytest.raises(InputError, match=match):
        build_setup(load_case("strength-rate", overrides))
    case = load_case("pulse-threshold", ["mesh.nx=4"])
    case.data["supports"]["top"] = {"kind": "roller", "group": "top", "component": "z"}
    with pytest.raises(InputError, match=r"supports.top.component = 'z'.*solid"):
        build_setup(case)


def test_a_2d_vector_in_a_solid_is_refused_with_its_shape():
    with pytest.raises(InputError, match=r"loads.pull.direction.*\[dx, dy, dz\]"):
        build_setup(load_case("pulse-threshold-3d", ["loads.pull.direction=[-1.0, 0.0]"]))
    case = load_case("strength-rate-3d")
    case.data["probes"] = {"p": {"at": [0.0, 0.0], "quantity": "u_z"}}
    with pytest.raises(InputError, match=r"probes.p.at.*\[x, y, z\]"):
        build_setup(case)


def test_a_solid_has_no_2d_only_parts():
    with pytest.raises(InputError, match=r"initial.state.*rest in a solid"):
        build_setup(load_case("strength-rate-3d", ['initial.state="static"']))


def test_symmetry_plane_of_a_z_face_holds_uz():
    setup = build_setup(load_case("pulse-threshold-3d", ["mesh.nx=4"]))
    held = {(load.group, load.component) for load in setup.problem.loads if type(load).__name__ == "Symmetry"}
    assert held == {("top", 1), ("bottom", 1), ("back", 2), ("front", 2)}


# ------------------------------------------------------------------ the closed forms in 3D
@pytest.mark.parametrize("cell", ["hex", "tet"])
def test_strength_rate_3d_is_the_ramps_closed_form(tmp_path, cell):
    m = get_material("homalite-100")
    for i, factor in enumerate((0.1, 10.0)):           # both branches of t*
        rate = factor * 2 * m.sigma_c / m.tau
        summary = run(tmp_path, "strength-rate-3d", [f'mesh.cell="{cell}"', f"study.rate={rate!r}", "mesh.ny=2"],
                      name=f"{cell}{i}")
        exact = ramp_time(rate, m.sigma_c, m.tau)
        # The homogeneous state is exact on either cell (a linear field) and the window integrates the
        # piecewise-linear history exactly: the error is round-off (2D: 3e-15), the substep's
        # crossing interpolation included; 1e-9 leaves room for the sums over more cells.
        assert summary["fracture_time"] == pytest.approx(exact, rel=1e-9)
        assert summary["first_event_kind"]


def test_pulse_threshold_3d_slab_is_the_plane_strain_strip(tmp_path):
    flat = run(tmp_path, "pulse-threshold", ["mesh.nx=60"], name="2d")
    solid = run(tmp_path, "pulse-threshold-3d", ["mesh.nx=60"], name="3d")
    # The slab one hexahedron thick with u_z held is the plane-strain Q4 strip: the same discrete
    # system, so the same threshold to round-off (sums in another order: 1e-12).
    assert solid["threshold_amplitude"] == pytest.approx(flat["threshold_amplitude"], rel=1e-12)
    # And both are the closed form to the discretisation's error (the 2D case's tolerance: the
    # window's block error and the front's spread over a cell, ~0.5 % at 32 blocks).
    assert solid["relative_error"] < 0.01


def test_a_solid_run_without_snapshots_exports_its_events(tmp_path):
    import meshio

    summary = run(tmp_path, "strength-rate-3d", ["output.snapshots=0"])
    vtu = meshio.read(tmp_path / "run" / "fracture.vtu")
    # Only the events (no snapshot: no faces or cells), at their (x, y, z).
    assert len(vtu.points) == summary["n_events"] > 0
    first = [summary["first_event_x"], summary["first_event_y"], summary["first_event_z"]]
    assert first in vtu.points.tolist()
