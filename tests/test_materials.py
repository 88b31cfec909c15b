"""Materials: derived quantities against closed forms, the library, range checks and plausible ranges."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import replace

import pytest

from icrit.errors import InputError, UnknownNameError
from icrit.model.materials import (
    LIBRARY,
    PLAUSIBLE_RANGES,
    WRONG_UNITS,
    Material,
    check_plausible,
    get_material,
    wrong_unit_hint,
)
from icrit.setups.common import MATERIAL_KEYS
from icrit.setups.problem import materials_of


def materials(tables: dict) -> dict:
    """The materials of a problem description whose [materials] are ``tables`` (checked as a case's)."""
    from icrit.model.description import check_problem

    doc = {"case": {"model": "problem"}, "mesh": {"generator": "rectangle"}, "time": {"end": 1e-6},
           "materials": tables}
    return materials_of(check_problem(doc))



def test_process_zone_size():
    m = get_material("homalite-100")
    assert m.d == pytest.approx(2 / math.pi * (0.48e6 / 48e6) ** 2, rel=1e-15)


def test_wave_speeds_closed_forms():
    m = get_material("basalt")
    lam = m.E * m.nu / ((1 + m.nu) * (1 - 2 * m.nu))
    mu = m.E / (2 * (1 + m.nu))
    assert m.c_d("plane_strain") == pytest.approx(math.sqrt((lam + 2 * mu) / m.rho), rel=1e-14)
    assert m.c_d("axisymmetric") == pytest.approx(m.c_d("plane_strain"), rel=1e-14)
    assert m.c_d("plane_stress") == pytest.approx(math.sqrt(m.E / (m.rho * (1 - m.nu**2))), rel=1e-14)
    assert m.c_s() == pytest.approx(math.sqrt(mu / m.rho), rel=1e-14)


def test_rayleigh_speed_poisson_solid():
    # For nu = 1/4 (k^2 = c_s^2/c_d^2 = 1/3) the Rayleigh equation reduces to
    # (xi - 4)(3 xi^2 - 12 xi + 8) = 0 with xi = (c_R/c_s)^2; the physical root is 2 - 2/sqrt(3).
    m = get_material("basalt")          # nu = 0.25
    assert m.nu == 0.25
    assert m.c_R("plane_strain") / m.c_s() == pytest.approx(math.sqrt(2 - 2 / math.sqrt(3)), rel=1e-10)


@pytest.mark.parametrize("name", sorted(LIBRARY))
@pytest.mark.parametrize("analysis", ["plane_strain", "plane_stress", "axisymmetric"])
def test_rayleigh_root_satisfies_equation(name, analysis):
    m = LIBRARY[name]
    xi = (m.c_R(analysis) / m.c_s(analysis)) ** 2
    k2 = (m.c_s(analysis) / m.c_d(analysis)) ** 2
    residual = (2 - xi) ** 2 - 4 * math.sqrt(1 - xi * k2) * math.sqrt(1 - xi)
    assert abs(residual) < 1e-9
    assert 0.87 < m.c_R(analysis) / m.c_s(analysis) < 0.96      # the known range for 0 <= nu < 0.5


def test_library_tables():
    # The paper's Tables 1-4, as printed.
    expected = {
        "homalite-100": (1230, 3.9e9, 0.35, 48e6, 0.48e6, 9e-6),
        "pmma-crack-speed": (1200, 3.5e9, 0.32, 60e6, 1.1e6, 1.5e-6),
        "basalt": (2850, 60e9, 0.25, 10.5e6, 2.94e6, 80e-6),
        "pmma-ballistic": (1180, 3.3e9, 0.35, 72e6, 1.7e6, 1e-6),
    }
    for name, values in expected.items():
        m = get_material(name)
        assert (m.rho, m.E, m.nu, m.sigma_c, m.K_IC, m.tau) == pytest.approx(values, rel=1e-12)
        assert m.source


@pytest.mark.parametrize("field, value, allowed", [
    ("E", 0.0, "> 0"), ("E", -1.0, "> 0"), ("rho", 0.0, "> 0"), ("tau", 0.0, "> 0"),
    ("sigma_c", -5.0, "> 0"), ("K_IC", float("nan"), "> 0"), ("nu", 0.5, "0 <= nu < 0.5"),
    ("nu", -0.1, "0 <= nu < 0.5"),
])
def test_out_of_range_values_name_field_and_range(field, value, allowed):
    with pytest.raises(InputError) as info:
        replace(get_material("homalite-100"), **{field: value})
    assert info.value.field == f"material.{field}"
    assert allowed in str(info.value)


def test_unknown_material_lists_valid_names():
    with pytest.raises(UnknownNameError) as info:
        get_material("unobtainium")
    assert "homalite-100" in str(info.value) and "basalt" in str(info.value)


def test_material_is_frozen():
    m = Material("x", 1.0, 1.0, 0.2, 1e-3, 1.0, 1.0)       # sigma_c < E: a brittle solid
    with pytest.raises(dataclasses.FrozenInstanceError):
        m.E = 2.0


def test_errors_survive_pickling():
    # Sweeps send errors back from worker processes and Dask workers.
    import pickle

    from icrit.errors import SolverError

    for error in (InputError("study.rate", -1.0, "a value > 0"), UnknownNameError("case", "x", ["a", "b"]),
                  SolverError("solver died", ["run/stderr.txt"])):
        again = pickle.loads(pickle.dumps(error))
        assert type(again) is type(error) and str(again) == str(error)


@pytest.mark.parametrize("changes, field", [
    ({"rho": 1e-320}, "material.E/rho"),
    ({"K_IC": 1e-300}, "material.K_IC/sigma_c"), # d underflows to 0
    ({"sigma_c": 1e300, "E": 1e301}, "material.K_IC/sigma_c"),
    ({"tau": 1e-320}, "material.tau"),           # 1/tau overflows
    ({"sigma_c": 5e9}, "material.sigma_c/E"),    # strength above the modulus
])
def test_constants_whose_derived_quantities_break_are_refused(changes, field):
    from dataclasses import replace

    from icrit.errors import InputError
    from icrit.model.materials import get_material

    with pytest.raises(InputError) as info:
        replace(get_material("pmma-ballistic"), **changes)
    assert info.value.field == field


# ------------------------------------------------------------------ plausible ranges


def test_plausible_ranges_cover_the_six_constants_in_their_units():
    assert list(PLAUSIBLE_RANGES) == list(MATERIAL_KEYS)
    for key, bounds in PLAUSIBLE_RANGES.items():
        assert 0 <= bounds.low < bounds.high, key
        assert bounds.unit == MATERIAL_KEYS[key]
        assert bounds.covers


@pytest.mark.parametrize("name", sorted(LIBRARY))
def test_library_materials_are_plausible(name):
    assert check_plausible(LIBRARY[name], "material") is LIBRARY[name]


@pytest.mark.parametrize("name", sorted(LIBRARY))
def test_library_values_in_a_wrong_unit_fall_outside_and_are_recognised(name):
    # The bounds sit where each usual wrong unit cannot reach them, for every library material.
    m = LIBRARY[name]
    for key, units in WRONG_UNITS.items():
        bounds = PLAUSIBLE_RANGES[key]
        for unit, factor in units:
            typed = getattr(m, key) / factor
            assert not bounds.low <= typed <= bounds.high, (key, unit)
            assert f"{unit}: {typed:g} {unit}" in wrong_unit_hint(key, typed), (key, unit)


@pytest.mark.parametrize("key, value, unit, si", [
    ("sigma_c", 100.0, "MPa", "1e+08 Pa"),           # sigma_c = 100 meaning 100 MPa: the mistake the check is for
    ("E", 3.3, "GPa", "3.3e+09 Pa"),
    ("E", 3300.0, "MPa", "3.3e+09 Pa"),
    ("tau", 9.0, "us", "9e-06 s"),
    ("rho", 2.85, "g/cm^3", "2850 kg/m^3"),
    ("K_IC", 1.7, "MPa*sqrt(m)", "1.7e+06 Pa*sqrt(m)"),
])
def test_wrong_unit_is_refused_with_a_hint(key, value, unit, si):
    # Through a case table: the field is named after the table, the message gives the range and the fix.
    data = {"target": {"name": "pmma-ballistic", key: value}}
    if key == "E":
        # sigma_c < E (Material's own check); E comes before sigma_c in the check and is the one named.
        data["target"]["sigma_c"] = value * 1e-3
    with pytest.raises(InputError) as info:
        materials(data)
    bounds = PLAUSIBLE_RANGES[key]
    assert info.value.field == f"materials.target.{key}"
    assert info.value.value == value
    message = str(info.value)
    assert f"{bounds.low:g} .. {bounds.high:g} {bounds.unit}" in message
    assert f"looks like {unit}" in message and si in message


def test_implausible_value_without_a_usual_wrong_unit_has_no_hint():
    with pytest.raises(InputError) as info:
        materials({"material": {"name": "steel", "E": 1e13}})
    assert info.value.field == "materials.material.E"
    assert "looks like" not in str(info.value)


def test_bounds_are_inclusive_and_library_values_are_kept():
    for key in ("rho", "E", "sigma_c", "K_IC", "tau"):
        bounds = PLAUSIBLE_RANGES[key]
        for value in (bounds.low, bounds.high):
            m = replace(get_material("steel"), **{key: value}, **({"sigma_c": 1e4} if key == "E" else {}))
            assert check_plausible(m, "material") is m
    # 0 keeps the library value, which passes.
    data = {"material": {"name": "basalt", "rho": 0.0, "E": 0.0, "nu": 0.0, "sigma_c": 0.0, "K_IC": 0.0, "tau": 0.0}}
    assert materials(data)["material"] == get_material("basalt")


def test_overrides_within_the_ranges_pass():
    m = materials({"material": {"name": "homalite-100", "sigma_c": 30e6, "tau": 20e-6}})["material"]
    assert (m.sigma_c, m.tau) == (30e6, 20e-6)


def test_unit_materials_are_still_built_on_purpose():
    # The check belongs to case files, not to Material: closed-form tests build E = 1 materials.
    m = Material("unit", rho=1.0, E=1.0, nu=0.25, sigma_c=1e-3, K_IC=1.0, tau=1.0)
    with pytest.raises(InputError) as info:
        check_plausible(m, "material")
    assert info.value.field == "material.rho"


def test_built_in_cases_pass_the_check():
    from icrit.model.case import list_cases, load_case
    from icrit.setups import build_setup

    for name in list_cases():
        # As the run reads them: after the case's study has derived what it leaves at 0 (e.g. the
        # crater's impactor density from its mass); implausible constants would be refused here.
        assert all(material.rho > 0 for material in build_setup(load_case(name)).problem.materials)


def test_a_run_with_a_strength_in_mpa_is_refused_before_anything_runs():
    from icrit.model.case import load_case
    from icrit.setups import build_setup

    with pytest.raises(InputError) as info:
        build_setup(load_case("strength-rate", ["materials.bar.sigma_c=48.0"]))
    assert info.value.field == "materials.bar.sigma_c" and "looks like MPa" in str(info.value)
