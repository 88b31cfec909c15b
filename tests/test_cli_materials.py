"""``icrit materials``: the library with its constants, d and c_d, as a table and as JSON."""

from __future__ import annotations

import json

import pytest
from click.testing import CliRunner

from icrit.cli import MATERIAL_COLUMNS, main
from icrit.model.materials import LIBRARY


def invoke(*args):
    return CliRunner().invoke(main, list(args), catch_exceptions=False)


def test_json_gives_every_library_material_in_si_units():
    result = invoke("materials", "--json")
    assert result.exit_code == 0, result.output
    listing = json.loads(result.output)
    assert set(listing["materials"]) == set(LIBRARY)
    assert listing["units"] == {"rho": "kg/m^3", "E": "Pa", "nu": "-", "sigma_c": "Pa", "K_IC": "Pa*sqrt(m)",
                                "tau": "s", "d": "m", "c_d": "m/s (plane strain)"}
    for name, row in listing["materials"].items():
        m = LIBRARY[name]
        # JSON keeps floats exactly: the values read back are the library's.
        assert {key: row[key] for key in ("rho", "E", "nu", "sigma_c", "K_IC", "tau")} == {
            "rho": m.rho, "E": m.E, "nu": m.nu, "sigma_c": m.sigma_c, "K_IC": m.K_IC, "tau": m.tau}
        assert row["d"] == m.d
        assert row["c_d"] == m.c_d("plane_strain")
        assert row["source"] == m.source


def test_table_lists_every_material_in_readable_units():
    result = invoke("materials")
    assert result.exit_code == 0, result.output
    lines = result.output.splitlines()
    header, units = lines[0].split(), lines[1].split()
    keys = [key for key, _, _ in MATERIAL_COLUMNS]
    assert header == ["name", *keys, "source"]
    assert units == ["[kg/m³]", "[GPa]", "[-]", "[MPa]", "[MPa·√m]", "[µs]", "[mm]", "[m/s]"]
    rows = {line.split()[0]: line for line in lines[2:]}
    assert set(rows) == set(LIBRARY)
    for name, line in rows.items():
        m = LIBRARY[name]
        fields = line.split()
        shown = dict(zip(keys, map(float, fields[1:1 + len(keys)]), strict=True))
        expected = {"rho": m.rho, "E": m.E / 1e9, "nu": m.nu, "sigma_c": m.sigma_c / 1e6, "K_IC": m.K_IC / 1e6,
                    "tau": m.tau / 1e-6, "d": m.d * 1e3, "c_d": m.c_d("plane_strain")}
        for key, value in expected.items():
            assert shown[key] == pytest.approx(value, rel=1e-5), (name, key)   # six significant digits
        assert line.endswith(m.source)


def test_materials_is_listed_in_the_help():
    result = invoke("--help")
    assert "materials" in result.output
