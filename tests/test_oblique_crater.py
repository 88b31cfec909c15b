"""The study ``oblique-crater`` (case ``smart1-oblique``): the SMART-1 impact on a solid half model.

Checks: the incidence turns the velocity; the far field and the region are sized and refused as
the axisymmetric study's; at 90° the solid half model is the axisymmetric normal impact, so its
zones (length and width against the diameter, depth against depth) agree with smart1-crater's
on the same region at the same time, within 10 % (the issue's bound: the two discretisations
differ — cubes split by three planes against rings split by two, contact against interface
ties — and the zones are counted in whole cells of d); the contact pressure of the 1D phase is
the impedance match; momentum is conserved.
"""

from __future__ import annotations

import json
import math

import h5py
import numpy as np
import pytest

from icrit.errors import InputError
from icrit.model.case import load_case
from icrit.setups import build_setup
from icrit.setups.crater3d import extent3d, velocity_of
from icrit.tools.run import run_case

#: A small region and a short time, past the 1D phase at the axis (33.6 us).
SMALL = ["mesh.fracture_radius=0.6", "mesh.fracture_depth=0.3", "time.end=0.04e-3"]
#: Long enough (the front 0.75 m out) that both zones exist, in a region they do not reach.
ZONES = ["mesh.fracture_radius=1.0", "mesh.fracture_depth=1.0", "time.end=0.15e-3"]


def summary_of(folder):
    with h5py.File(folder / "results.h5", "r") as f:
        assert bool(f.attrs["complete"])
        return json.loads(f.attrs["summary"])


def test_velocity_and_extent():
    v = velocity_of(2000.0, 7.5)
    assert math.hypot(*v) == pytest.approx(2000.0, rel=1e-15)
    assert v[1] == 0.0 and v[2] < 0 < v[0]
    assert math.degrees(math.atan2(-v[2], v[0])) == pytest.approx(7.5, rel=1e-13)
    assert extent3d(np.array([[0.0, 0.0, 0.0], [0.5, 0.25, -0.1]])) == (0.5, 0.5, 0.1)


def test_the_study_writes_the_velocity_and_sizes_the_far_field():
    setup = build_setup(load_case("smart1-oblique", SMALL))
    problem = setup.problem
    impact = next(load for load in problem.loads if type(load).__name__ == "InitialVelocity")
    assert np.allclose(impact.value, velocity_of(2000.0, 7.5), rtol=1e-15)
    mesh = problem.mesh
    # The half model: nothing below y = 0, the impactor standing on z = 0.
    assert mesh.points[:, 1].min() == 0.0
    assert mesh.points[mesh.cells[mesh.cell_groups["impactor"]], 2].min() == pytest.approx(0.0, abs=1e-12)


@pytest.mark.parametrize("overrides, match", [
    (["study.incidence=0.0"], r"study.incidence"),
    (["study.incidence=95.0"], r"study.incidence"),
    (["mesh.symmetry='quarter'"], r"mesh.generator.*symmetry = 'half'"),
    (["time.end=0.0"], r"time.end.*does not derive"),
    (["mesh.width=3.0", "time.end=2e-3"], r"time.end.*reflected"),
    (["mesh.cell_size=0.2"], r"mesh.cell_size.*factor 2"),
])
def test_refusals_name_the_key(overrides, match):
    with pytest.raises(InputError, match=match):
        build_setup(load_case("smart1-oblique", SMALL + overrides))


@pytest.mark.parametrize("incidence", [90.0, 7.5])
def test_contact_pressure_momentum_and_energy(tmp_path, incidence):
    solid = run_case(load_case("smart1-oblique", SMALL + [f"study.incidence={incidence}"]), tmp_path / "3d",
                     progress=False)
    assert summary_of(tmp_path / "3d")["n_events"] == solid["n_events"]
    assert solid["normal_speed"] == pytest.approx(2000.0 * math.sin(math.radians(incidence)), rel=1e-14)
    if incidence == 90.0:
        # The 1D phase: the impedance match, to the front's ringing (2D: 0.8 %; 3 % measured on the
        # solid's contact, whose area counts whole faces). At a grazing incidence the contact moves
        # along the surface at V cos(theta), 0.7 of the Rayleigh speed: not a 1D state (not asserted).
        assert solid["relative_error_contact_pressure"] < 0.05
    # Momentum: exact to round-off through contact and releases; the energy balance too.
    assert solid["momentum_relative_drift"] < 1e-10
    assert solid["energy_error_max"] < 1e-10


@pytest.mark.long
def test_normal_incidence_is_the_axisymmetric_normal_impact(tmp_path):
    solid = run_case(load_case("smart1-oblique", ZONES + ["study.incidence=90.0"]), tmp_path / "3d", progress=False)
    flat = run_case(load_case("smart1-crater", ZONES), tmp_path / "axi", progress=False)
    for zone in ("damaged", "fragmented"):
        diameter, depth = flat[f"{zone}_diameter"], flat[f"{zone}_depth"]
        assert diameter > 0 and depth > 0, zone        # the zones exist at this time
        # Within 10 %, the bound the comparison is held to (see the module notes); the measured
        # gaps are a few per cent.
        assert solid[f"{zone}_length"] == pytest.approx(diameter, rel=0.10), zone
        assert solid[f"{zone}_width"] == pytest.approx(diameter, rel=0.10), zone
        assert solid[f"{zone}_depth"] == pytest.approx(depth, rel=0.10), zone
