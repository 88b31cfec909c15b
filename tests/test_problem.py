"""Problem descriptions (``model = "problem"``): a user's own specimen from a mesh file and groups.

The strongest check is equivalence: a built-in set-up posed again as a problem description
(same mesh written to a gmsh file, same loads, same substep) must give the same run.
"""

from __future__ import annotations

import textwrap

import numpy as np
import pytest

from icrit.errors import InputError, UnknownNameError
from icrit.model.case import load_case
from icrit.model.materials import get_material
from icrit.model.mesh import rectangle
from icrit.model.meshing import write_mesh
from icrit.setups import build_setup
from icrit.tools.run import run_case

HOMALITE = get_material("homalite-100")


def _write(folder, name, text):
    path = folder / name
    path.write_text(textwrap.dedent(text))
    return path


def _strip_mesh(folder, nx=40, ny=1, name="strip.msh"):
    """The pulse-threshold strip: nx x ny cells of size d, its groups written as gmsh physical groups."""
    h = HOMALITE.d
    mesh = rectangle(nx * h, ny * h, nx, ny)
    write_mesh(mesh, folder / name)
    return folder / name


def _strip_problem(folder, amplitude, duration, dt, t_end, nx):
    _strip_mesh(folder, nx=nx)
    return _write(folder, "strip.toml", f"""
        [case]
        model = "problem"
        description = "the pulse-threshold strip, posed as a problem"

        [mesh]
        file = "strip.msh"

        [materials.homalite]
        name = "homalite-100"

        [loads.pull]
        kind = "traction"
        group = "left"
        direction = [-1.0, 0.0]        # outward normal of the left end is -x: a pull
        history = {{ kind = "trapezoid", amplitude = {amplitude!r}, plateau = {duration!r} }}

        [supports.top]
        kind = "symmetry"
        group = "top"

        [supports.bottom]
        kind = "roller"
        group = "bottom"
        component = "y"

        [fracture.strip]
        kind = "element-death"
        groups = ["all"]
        directions = ["x"]
        action = "off"

        [time]
        end = {t_end!r}
        dt = {dt!r}
        """)


def test_pulse_strip_as_a_problem_gives_the_built_in_run(tmp_path):
    """Same mesh, loads, supports, criterion and substep: the same events, to round-off.

    The built-in pulse-threshold set-up and its description differ only in how they are
    written down, so the first fracture times per cell must agree to the last bits
    (rtol 1e-12: the two runs do the same floating-point operations in the same order,
    except the traction's direction factor -1 applied to the history instead of the amplitude).
    """
    # T = tau: the closed-form threshold is sigma_c = 48 MPa; 150 MPa crosses it within the run
    # (which ends before the wave reflected at the far end returns: 6.5 us for 120 cells).
    amplitude, duration = 150.0e6, 9.0e-6
    built_in = load_case("pulse-threshold", [f"load.amplitude={amplitude}", f"load.duration={duration}",
                                             "mesh.nx=120"])
    reference = run_case(built_in, tmp_path / "built-in", progress=False)
    setup = build_setup(built_in)
    folder = tmp_path / "own"
    folder.mkdir()
    path = _strip_problem(folder, amplitude, duration, reference["dt"], setup.t_end, nx=120)
    own = run_case(load_case(str(path)), tmp_path / "own-run", progress=False)
    assert own["n_substeps"] == reference["n_substeps"]
    assert reference["n_events"] > 0
    assert own["n_events"] == reference["n_events"]
    assert own["first_event_time"] == pytest.approx(reference["first_event_time"], rel=1e-12)


def test_problem_refuses_unknown_keys_with_the_closest(tmp_path):
    path = _strip_problem(tmp_path, 1e6, 1e-6, 0.0, 1e-6, nx=4)
    text = path.read_text().replace('kind = "symmetry"', 'kind = "symmetry"\nsymetry = true')
    path.write_text(text)
    with pytest.raises(UnknownNameError, match="supports.top.symetry"):
        load_case(str(path))
    # A key of another kind of the same table: refused, and the message says why.
    path.write_text(text.replace("symetry = true", 'component = "x"'))
    with pytest.raises(UnknownNameError, match="does not take 'component'"):
        load_case(str(path))
    path.write_text(text.replace("symetry = true\n", "").replace("[time]", "[time]\nsaftey = 0.5"))
    with pytest.raises(UnknownNameError, match="did you mean 'time.safety'"):
        load_case(str(path))


@pytest.mark.parametrize("change, field", [
    ("end = 1e-06", "time.end = nan"),
    ('kind = "trapezoid"', "kind of loads.pull.history"),
    ('group = "left"', "boundary group"),
])
def test_problem_bad_values_name_the_key(tmp_path, change, field):
    path = _strip_problem(tmp_path, 1e6, 1e-6, 0.0, 1e-6, nx=4)
    bad = {"end = 1e-06": "end = nan", 'kind = "trapezoid"': 'kind = "trapezium"',
           'group = "left"': 'group = "lefft"'}[change]
    path.write_text(path.read_text().replace(change, bad, 1))
    with pytest.raises((InputError, UnknownNameError), match=field.replace("(", r"\(")):
        build_setup(load_case(str(path)))


def test_extends_overrides_only_what_it_states(tmp_path):
    base = _strip_problem(tmp_path, 1e6, 1e-6, 0.0, 1e-6, nx=4)
    child = _write(tmp_path, "child.toml", """
        extends = "strip.toml"
        [loads.pull.history]
        amplitude = 2e6
        """)
    parent = load_case(str(base))
    case = load_case(str(child))
    assert case.data["loads"]["pull"]["history"]["amplitude"] == 2e6
    assert case.data["loads"]["pull"]["history"]["plateau"] == 1e-6
    assert case.data["mesh"] == parent.data["mesh"]          # the path stays the parent's file
    assert case.hash != parent.hash
    # A built-in case extended by a partial file.
    spall = _write(tmp_path, "fast-spall.toml", 'extends = "spall"\n[load]\nspeed = 90.0\n')
    assert load_case(str(spall)).data["load"]["speed"] == 90.0
    assert load_case(str(spall)).data["mesh"] == load_case("spall").data["mesh"]
    # A loop is refused, naming the chain.
    _write(tmp_path, "a.toml", 'extends = "b.toml"\n')
    _write(tmp_path, "b.toml", 'extends = "a.toml"\n')
    with pytest.raises(InputError, match="without a loop"):
        load_case(str(tmp_path / "a.toml"))


def test_mesh_file_is_part_of_the_hash(tmp_path):
    path = _strip_problem(tmp_path, 1e6, 1e-6, 0.0, 1e-6, nx=4)
    before = load_case(str(path)).hash
    _strip_mesh(tmp_path, nx=5)
    assert load_case(str(path)).hash != before


def test_split_node_region_and_static_preload(tmp_path):
    """A split-node plate under a static preload starts in equilibrium: with loads constant in
    time nothing moves (kinetic energy stays at round-off of the strain energy)."""
    h = HOMALITE.d
    mesh = rectangle(8 * h, 4 * h, 8, 4)
    write_mesh(mesh, tmp_path / "plate.msh")
    path = _write(tmp_path, "plate.toml", """
        [case]
        model = "problem"
        [mesh]
        file = "plate.msh"
        [materials.m]
        name = "homalite-100"
        [loads.p]
        kind = "pressure"
        group = "right"
        history = { kind = "constant", value = -1.0e6 }
        [supports.left]
        kind = "symmetry"
        group = "left"
        [supports.bottom]
        kind = "symmetry"
        group = "bottom"
        [initial]
        state = "static"
        [fracture.all]
        kind = "split-node"
        groups = ["all"]
        [time]
        end = 2e-6
        """)
    out = run_case(load_case(str(path)), tmp_path / "run", progress=False)
    from icrit.results.files import read_results

    run = read_results(tmp_path / "run")
    strain = np.asarray(run.energy["strain"])
    kinetic = np.asarray(run.energy["kinetic"])
    assert out["n_events"] == 0                      # 1 MPa << sigma_c = 48 MPa
    assert strain[0] > 0
    # Equilibrium to the solver's precision: the kinetic energy stays ~1e-20 of the strain energy.
    assert kinetic.max() < 1e-12 * strain[0]
    assert strain[-1] == pytest.approx(strain[0], rel=1e-9)


def test_reference_page_is_the_schema():
    """cases/README.md's table-by-table part is written from the schema: regenerate it with
    ``python -c "from icrit.model.description import reference_markdown; print(reference_markdown())"``."""
    from pathlib import Path

    from icrit.model.description import reference_markdown

    page = (Path(__file__).parents[1] / "cases" / "README.md").read_text()
    start = page.index("<!-- generated from icrit.model.description.SCHEMA")
    part = page[page.index("\n", start) + 1:page.index("<!-- end of the generated part -->")]
    assert part.strip() == reference_markdown().strip()


def test_new_writes_a_file_that_checks(tmp_path):
    """`icrit new` writes a problem description that loads as it is (its mesh is the user's to make),
    and one extending a built-in case that loads to that case; it never overwrites."""
    from click.testing import CliRunner

    from icrit.cli import main

    runner = CliRunner()
    out = tmp_path / "mine.toml"
    refused = runner.invoke(main, ["new", "plate\n[evil]", "--out", str(out)])
    assert refused.exit_code != 0 and "NAME" in refused.output and not out.exists()
    result = runner.invoke(main, ["new", 'my "plate" \\ [evil]', "--out", str(out)])
    assert result.exit_code == 0, result.output
    case = load_case(str(out))
    assert case.model == "problem"
    assert case.data["case"]["description"] == 'my "plate" \\ [evil]'      # escaped, not a table
    again = runner.invoke(main, ["new", "x", "--out", str(out)])
    assert again.exit_code != 0 and "never overwrites" in again.output
    based = tmp_path / "fast-spall.toml"
    assert runner.invoke(main, ["new", "fast", "--from", "spall", "--out", str(based)]).exit_code == 0
    assert load_case(str(based)).data == load_case("spall").data


def test_check_reports_the_run_without_running(tmp_path):
    """`icrit check` gives the figures of the run and writes nothing: the substep equals the
    one the run takes, and the estimate uses the bench file when there is one."""
    import json

    from click.testing import CliRunner

    from icrit.cli import main
    from icrit.tools.check import check_case

    case = load_case("spall")
    report = check_case(case, bench_file=None)
    run = run_case(case, tmp_path / "run", progress=False)
    assert report["dt"] == run["dt"]
    assert report["substeps"] >= run["n_substeps"]
    assert report["dt"] <= report["stability_limit"]
    bench = tmp_path / "bench.json"
    bench.write_text(json.dumps({"runs": [{"cell_type": "quad", "n_cells": 10, "element_steps_per_s": 1.0}]}))
    slow = check_case(case, bench_file=bench)
    assert slow["cell_steps_per_second"] == 1.0 and str(bench) in slow["throughput_source"]
    result = CliRunner().invoke(main, ["check", "spall", "--bench", str(bench)])
    assert result.exit_code == 0 and "substep" in result.output and "memory" in result.output
