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


def _strip_mesh(folder, nx=40, ny=1, name="strip.msh", cell="quad"):
    """The pulse-threshold strip: nx x ny cells of size d, its groups written as gmsh physical groups."""
    h = HOMALITE.d
    mesh = rectangle(nx * h, ny * h, nx, ny, cell_type=cell)
    write_mesh(mesh, folder / name)
    return folder / name


def _strip_problem(folder, amplitude, duration, dt, t_end, nx, cell="quad", fracture=None):
    _strip_mesh(folder, nx=nx, cell=cell)
    fracture = fracture or 'kind = "element-death"\ngroups = ["all"]\ndirections = ["x"]\naction = "off"'
    fracture = textwrap.indent(fracture, " " * 8).lstrip()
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
        {fracture}

        [time]
        end = {t_end!r}
        dt = {dt!r}
        """)


def test_pulse_strip_as_a_problem_gives_the_built_in_run(tmp_path):
    """Same mesh, loads, supports, criterion and substep: the same events, to round-off.

    The built-in pulse-threshold case (a generated strip, the study's derived sizes) and a
    description of the same strip read from a mesh file differ only in how they are
    written down, so the first fracture times per cell must agree to the last bits
    (rtol 1e-12: the two runs do the same floating-point operations in the same order,
    except the traction's direction factor -1 applied to the history instead of the amplitude).
    """
    # T = tau: the closed-form threshold is sigma_c = 48 MPa; 150 MPa crosses it within the run
    # (which ends before the wave reflected at the far end returns: 6.5 us for 120 cells).
    amplitude, duration = 150.0e6, 9.0e-6
    built_in = load_case("pulse-threshold", [f"loads.pull.history.amplitude={amplitude}",
                                             f"loads.pull.history.plateau={duration}", "mesh.nx=120"])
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
    spall = _write(tmp_path, "fast-spall.toml", 'extends = "spall"\n[loads.flyer]\nvalue = [90.0, 0.0]\n')
    assert load_case(str(spall)).data["loads"]["flyer"]["value"] == [90.0, 0.0]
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
    """cases/README.md's table-by-table part is written from the schema (and the studies'
    parameters): regenerate it with
    ``python -c "from icrit.setups.studies import reference_markdown; print(reference_markdown())"``."""
    from pathlib import Path

    from icrit.setups.studies import reference_markdown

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
    for base in ("spall", "strength-rate"):          # a built-in set-up's keys, a problem description's
        based = tmp_path / f"from-{base}.toml"
        assert runner.invoke(main, ["new", "fast", "--from", base, "--out", str(based)]).exit_code == 0
        assert load_case(str(based)).data == load_case(base).data
        # Every key of the base is there, commented out: uncommented, the file is the base again.
        lines = based.read_text().splitlines()[2:]           # past the two header lines
        uncommented = tmp_path / f"all-{base}.toml"
        uncommented.write_text("\n".join(line[2:] if line.startswith("# ") else line for line in lines))
        assert load_case(str(uncommented)).data == load_case(base).data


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


@pytest.mark.parametrize("backend", ["freefem", "getdp"])
def test_problem_runs_on_the_external_backends(tmp_path, backend):
    """The same problem description on FreeFEM and GetDP as on numpy: a split-node strip whose
    couple sets release under a tensile pulse (criterion (5), action ties).

    On triangles FreeFEM solves the same discrete system as numpy (explicit central differences,
    lumped mass): the same substeps and releases, the first at the same time to round-off. GetDP
    integrates with implicit Newmark and consistent mass: its front arrives a fraction of a cell
    transit later (the spall case measures 0.75 %), so its first release is compared to 2 %.
    """
    from conftest import require_solver

    require_solver(backend)
    split = 'kind = "split-node"\ngroups = ["all"]\ndirections = ["x"]'
    runs = {}
    for name in ("numpy", backend):
        folder = tmp_path / name
        folder.mkdir()
        path = _strip_problem(folder, 150.0e6, 9.0e-6, 0.0, 3.5e-6, nx=30, cell="tri", fracture=split)
        runs[name] = run_case(load_case(str(path)), folder / "run", backend=name, progress=False)
    assert runs["numpy"]["n_events"] > 0
    assert runs[backend]["n_events"] > 0
    if backend == "freefem":
        assert runs[backend]["n_substeps"] == runs["numpy"]["n_substeps"]
        assert runs[backend]["first_event_time"] == pytest.approx(runs["numpy"]["first_event_time"], rel=1e-9)
    else:
        assert runs[backend]["first_event_time"] == pytest.approx(runs["numpy"]["first_event_time"], rel=2e-2)


def test_backend_without_a_feature_refuses_before_the_run(tmp_path):
    """A static preload on GetDP (which has no initial displacement): refused before any folder is
    made, naming the feature and the key that asks for it."""
    path = _strip_problem(tmp_path, 1e6, 1e-6, 0.0, 1e-6, nx=4)
    held = '[supports.right]\nkind = "roller"\ngroup = "right"\ncomponent = "x"\n\n'
    path.write_text(path.read_text().replace("[time]", held + '[initial]\nstate = "static"\n\n[time]'))
    with pytest.raises(InputError, match=r"initial_displacement\) \(initial.state\)"):
        run_case(load_case(str(path)), tmp_path / "run", backend="getdp", progress=False)
    assert not (tmp_path / "run").exists()


@pytest.mark.parametrize("mirror", [False, True])
def test_freund_from_a_mesh_file_gives_the_built_in_run(tmp_path, mirror):
    """A crack line (criterion (1) and (3) at the tip) on a mesh read from a file: Freund's half
    model (the built-in case meshes it with the rectangle generator), written with the groups
    faces and ligament and posed without the study, gives the built-in freund run.

    rtol 1e-9 on K_I(t) and the two fracture times: the same discrete system; only the order
    of the crack-face edges (a mesh file stores them sorted) changes the round-off of J's face term.
    With ``mirror = true`` the faces rest on a rigid mirror when they close; under a step
    pressure they never do, so the mirror (held cells, an idle contact) must change nothing.
    """
    from icrit.model.mesh import Mesh
    from icrit.results.files import read_results

    overrides = ["loads.face.history.amplitude=70e6", "study.size=0.005", "mesh.cells_per_d=1"]
    built_in = load_case("freund", overrides)
    setup = build_setup(built_in)
    reference = run_case(built_in, tmp_path / "built-in", progress=False)
    mesh = setup.problem.mesh
    size = float(np.ptp(mesh.points[:, 0]))
    faces, ligament = mesh.edge_groups["face"], mesh.edge_groups["ligament"]
    write_mesh(Mesh(mesh.points, mesh.cells, mesh.cell_type,
                    edge_groups={"left": mesh.edge_groups["left"], "faces": faces, "ligament": ligament},
                    cell_groups={"sheet": np.arange(mesh.n_cells)}), tmp_path / "freund.msh")
    path = _write(tmp_path, "freund.toml", f"""
        [case]
        model = "problem"
        [mesh]
        file = "freund.msh"
        [materials.homalite]
        name = "homalite-100"
        [loads.faces]
        kind = "pressure"
        group = "faces"
        history = {{ kind = "step", amplitude = 70e6 }}
        [supports.left]
        kind = "symmetry"
        group = "left"
        [fracture.crack]
        kind = "crack-line"
        line = "ligament"
        faces = "faces"
        tip = [0.0, 0.0]
        form = "stress-intensity"
        advance = false
        j_radius = {0.2 * size!r}
        mirror = {"true" if mirror else "false"}
        [time]
        end = {setup.t_end!r}
        dt = {reference["dt"]!r}
        """)
    own_case = load_case(str(path))
    assert len(build_setup(own_case).problem.contacts) == int(mirror)
    own = run_case(own_case, tmp_path / "own", progress=False)
    assert own["n_substeps"] == reference["n_substeps"]
    for key in ("fracture_time_K", "fracture_time_stress"):
        assert reference[key] is not None
        assert own[key] == pytest.approx(reference[key], rel=1e-9)
    k_ref = np.asarray(read_results(tmp_path / "built-in").series["crack/sif"])
    k_own = np.asarray(read_results(tmp_path / "own").series["crack/sif"])
    np.testing.assert_allclose(k_own, k_ref, rtol=1e-9, atol=1e-9 * np.abs(k_ref).max())


# Each row: text of the strip problem -> replacement, and what the error must name. Every one is
# an InputError or UnknownNameError (the CLI prints its message), none another exception.
BAD_PROBLEMS = [
    ('group = "left"', 'group = "all"', "boundary group"),                  # a pressure on cells
    ('groups = ["all"]', 'groups = ["left"]', "cell group"),                # fracture on edges
    ('groups = ["all"]', "groups = []", "fracture.strip.groups"),
    ('group = "top"', 'group = "nowhere"', "supports.top.group"),
    ('kind = "symmetry"\ngroup = "top"', 'kind = "symmetry"\ngroup = "all"', "supports.top.group"),  # not straight
    ('direction = [-1.0, 0.0]', "direction = [0.0, 0.0]", "loads.pull.direction"),
    ('direction = [-1.0, 0.0]', "direction = [1.0]", "loads.pull.direction"),
    ('name = "homalite-100"', 'name = "homalite-100"\nsigma_c = 48.0', "materials.homalite.sigma_c"),
    ('name = "homalite-100"', 'name = "glass"', "unknown material"),
    ('name = "homalite-100"', 'name = ""\nE = 3e9', "all six constants"),
    ('file = "strip.msh"', 'file = "missing.msh"', "mesh.file"),
    ('file = "strip.msh"', 'file = "strip.msh"\ngenerator = "rectangle"', "mesh"),
    ('file = "strip.msh"', 'generator = "rectangel"', "did you mean 'rectangle'"),
    ('action = "off"', 'action = "ties"', "fracture.strip.action"),
    ('directions = ["x"]', 'directions = ["t"]', "hoop stress"),
    ('directions = ["x"]', 'directions = ["x", "x"]', "distinct directions"),
    ("[time]", '[probes.p]\nat = [1.0]\nquantity = "u_x"\n\n[time]', "probes.p.at"),
    ("[time]", '[probes.p]\nat = [0.0, 0.0]\nquantity = "sigma_xx"\n\n[time]', "probes.p.quantity"),
    ("[time]", '[groups.g]\nof = "left"\nx = [1.0, 0.0]\n\n[time]', "groups.g.x"),
    ("[time]", '[groups.g]\nof = "left"\nx = [5.0, 6.0]\n\n[time]', "groups.g"),
    ("[time]", '[groups.left]\nof = "all"\n\n[time]', "groups.left"),
    ("[time]", '[contacts.c]\nimpactor = "all"\ntarget = "all"\n\n[time]', "contacts.c"),
    ("[time]", "[initial]\nstate = \"static\"\n\n[time]", "rigid-body motion"),
    ("[time]", "[numerics]\nmax_blocks = 1\n\n[time]", "numerics.max_blocks"),
    ("end = 1e-06", "end = 1e3", "numerics.max_hours"),
    ("dt = 0.0", "dt = 1.0", "time.dt"),
]


@pytest.mark.parametrize("old, new, field", BAD_PROBLEMS, ids=[row[2] for row in BAD_PROBLEMS])
def test_bad_problems_get_errors_naming_the_key(tmp_path, old, new, field):
    path = _strip_problem(tmp_path, 1e6, 1e-6, 0.0, 1e-6, nx=4)
    text = path.read_text()
    assert old in text
    path.write_text(text.replace(old, new, 1))
    with pytest.raises((InputError, UnknownNameError)) as caught:
        run_case(load_case(str(path)), tmp_path / "run", progress=False)
    assert field in str(caught.value)
    assert not (tmp_path / "run" / "results.h5").exists()


def test_a_history_scale_is_a_load_level():
    from icrit.setups.problem import history_of

    # The case's two 3.5 MPa pulses, as written and at twice the level (the key a load sweep varies).
    base = load_case("ravi-chandar-knauss").data["loads"]["face"]["history"]
    doubled = load_case("ravi-chandar-knauss", ["loads.face.history.scale=2"]).data["loads"]["face"]["history"]
    for t in (10e-6, 60e-6, 300e-6):
        assert history_of(doubled)(t) == 2 * history_of(base)(t)
    assert history_of(base)(60e-6) == 3.5e6
    with pytest.raises(InputError) as info:
        load_case("ravi-chandar-knauss", ["loads.face.history.scale=nan"])
    assert info.value.field == "loads.face.history.scale"
