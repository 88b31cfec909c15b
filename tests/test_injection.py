"""No string becomes code in a generated solver script (see ``icrit.templating``).

Every template is rendered with the context its adapter really builds (captured while the
adapter starts), then once more with hostile text in each string it holds: strings in the body
must be refused, free text in the header must leave every non-comment line unchanged. Two
end-to-end runs put hostile text in the case name and the output path of real FreeFEM and
GetDP runs and check that nothing was executed.
"""

from __future__ import annotations

import dataclasses
import itertools
import shutil
from importlib import resources
from pathlib import Path

import numpy as np
import pytest
from conftest import require_solver

from icrit.errors import InputError
from icrit.templating import ScriptHeader, render, render_string

#: Text that would end a comment, a string literal, a block or a list in FreeFEM or GetDP and
#: run something after it, or start a jinja expression.
HOSTILE = (
    'x"\nexec("touch PWNED");\n//',
    '"; exec("touch PWNED"); string s = "',
    "\r\nexec(\"touch PWNED\");",
    '*/ } ] ) ; Printf["x"] > "PWNED"; /*',
    "}\nResolution { }\n// ",
    "a\\",
    "\u2028exec(\"touch PWNED\")\u2029",
    "{{ 7 * 7 }} {% raw %}",
    "\x00\x1b[2J",
    "../../etc/passwd",
    "x" * 5000,
)

#: Header fields that carry free text (the case name, its hash, the solver and the rerun line).
HEADER_FIELDS = ("case", "case_hash", "solver", "rerun")


class _Captured(Exception):
    pass


def _capture(module, monkeypatch, start) -> list:
    """The (template name, context, header) of every render an adapter does while ``start()`` runs."""
    seen = []

    def capturing_render(name, context, header):
        seen.append((name, context, header))
        raise _Captured

    monkeypatch.setattr(module, "render", capturing_render)
    with pytest.raises(_Captured):
        start()
    return seen


def _problem():
    from icrit.model.loads import InitialVelocity, Pressure, Step, Symmetry
    from icrit.model.materials import Material
    from icrit.model.mesh import rectangle
    from icrit.model.problem import Problem

    material = Material("test-pmma", rho=1180.0, E=3.3e9, nu=0.35, sigma_c=72e6, K_IC=1.7e6, tau=1e-6)
    h = 1e-3
    mesh = rectangle(4 * h, 2 * h, 4, 2, cell_type="quad")
    loads = (InitialVelocity(lambda p: np.column_stack([np.sin(p[:, 1] / h), np.zeros(len(p))])),
             Pressure("right", Step(1e6)), Symmetry("bottom", 1))
    return Problem(mesh, (material,), "plane_strain", loads)


def _solid_problem():
    """A tetrahedral solid: the templates' 3D branches."""
    from icrit.model.loads import Pressure, Step, Symmetry
    from icrit.model.materials import Material
    from icrit.model.problem import Problem
    from icrit.model.volume_mesh import box

    material = Material("test-pmma", rho=1180.0, E=3.3e9, nu=0.35, sigma_c=72e6, K_IC=1.7e6, tau=1e-6)
    h = 1e-3
    mesh = box(2 * h, h, h, 2, 1, 1, cell_type="tet")
    return Problem(mesh, (material,), "solid", (Pressure("xmax", Step(1e6)), Symmetry("zmin", 2)))


@pytest.fixture
def contexts(tmp_path, monkeypatch):
    """The contexts the FreeFEM and GetDP adapters render their templates with."""
    import icrit.adapters.freefem as freefem
    import icrit.adapters.getdp as getdp

    found = []
    for (name, module, cls), problem in itertools.product(
            (("freefem", freefem, freefem.FreeFemBackend), ("getdp", getdp, getdp.GetDPBackend)),
            (_problem, _solid_problem)):
        require_solver(name)
        backend = cls(problem(), tmp_path / f"{name}-{problem.__name__}", case_name="demo", case_hash="0" * 64)

        def start(backend=backend):
            backend.start(1e-9)
            backend.advance(1)

        try:
            found += _capture(module, monkeypatch, start)
        finally:
            backend.close()
    return found


def _strings(value, path=()):
    """Paths (tuples of field names / indices) of every string inside ``value``."""
    if isinstance(value, str):
        yield path
    elif dataclasses.is_dataclass(value) and not isinstance(value, type):
        for item in dataclasses.fields(value):
            yield from _strings(getattr(value, item.name), path + (item.name,))
    elif isinstance(value, (tuple, list)):
        for i, item in enumerate(value):
            yield from _strings(item, path + (i,))


def _replaced(value, path, text):
    """``value`` with the string at ``path`` replaced by ``text``."""
    if not path:
        return text
    head, rest = path[0], path[1:]
    if isinstance(head, int):
        items = list(value)
        items[head] = _replaced(items[head], rest, text)
        return type(value)(items)
    return dataclasses.replace(value, **{head: _replaced(getattr(value, head), rest, text)})


def test_every_template_is_covered(contexts):
    """A new template must come with its adapter's context here (else it is never checked)."""
    root = Path(str(resources.files("icrit.templates")))
    templates = {str(p.relative_to(root)) for p in root.rglob("*.j2")}
    assert {name for name, _, _ in contexts} == templates


def test_hostile_strings_in_the_body_are_refused(contexts):
    checked = 0
    for name, context, header in contexts:
        render(name, context, header)                  # the real context renders
        for key, value in context.items():
            for path in _strings(value, ()):
                for text in HOSTILE:
                    hostile = dict(context, **{key: _replaced(value, path, text)})
                    with pytest.raises(InputError, match="plain token"):
                        render(name, hostile, header)
                    checked += 1
    # Both adapters pass file names (and GetDP component names) to their templates, plane and solid.
    assert checked >= len(HOSTILE) * 4


def test_hostile_header_text_changes_no_line_of_code(contexts):
    for name, context, header in contexts:
        baseline = render(name, context, header).split("\n")
        n_header = len(header.lines())
        for field in HEADER_FIELDS:
            for text in HOSTILE:
                script = render(name, context, dataclasses.replace(header, **{field: text})).split("\n")
                # The code is the same, line by line, and the header has as many lines as before ...
                assert script[n_header:] == baseline[n_header:], (name, field, text)
                # ... each of them one comment line of printable ASCII.
                for line in script[:n_header]:
                    assert line.startswith(header.comment + " ")
                    assert all(32 <= ord(c) < 127 for c in line), (field, text, line)


def test_floats_in_the_context_must_be_finite():
    header = ScriptHeader(case="demo", case_hash="", solver="FreeFEM")
    for value in (float("nan"), float("inf")):
        with pytest.raises(InputError, match="finite"):
            render_string("real dt = {{ dt|num }};", {"dt": value}, header)


#: Case names that are code: one line that FreeFEM would run (it did, before the escaping: a PWNED
#: file in the run folder), and a mix of string, statement and block ends (no "/": it cannot
#: stand in a file name).
EVIL_NAMES = {"exec": 'x\nexec("touch PWNED");',
              "mixed": 'x\nexec("touch PWNED");\n"; exec("touch PWNED"); Printf["x"] > "PWNED"; } ]'}


@pytest.mark.parametrize("backend, evil", [
    ("freefem", "exec"), ("freefem", "mixed"),
    # ~8 s of GetDP launches; GetDP's escaping is checked fast by the header-text test.
    pytest.param("getdp", "mixed", marks=pytest.mark.long)])
def test_hostile_case_name_and_output_path_run_nothing(tmp_path, monkeypatch, backend, evil):
    """A real run whose case file name and output folder carry code: the run completes, the script
    header holds the text escaped, and nothing was executed."""
    require_solver(backend)
    from icrit.model.case import load_case
    from icrit.tools.run import run_case

    work = tmp_path / "work"
    work.mkdir()
    monkeypatch.chdir(work)
    evil = EVIL_NAMES[evil]
    case_dir = tmp_path / "cases"
    case_dir.mkdir()
    case_file = case_dir / f"{evil}.toml"
    shutil.copy(Path(str(resources.files("icrit.cases"))) / "strength-rate.toml", case_file)
    case = load_case(str(case_file), ["mesh.nx=2", "study.rate=1e14"])
    assert "\n" in case.name
    out = tmp_path / f"out{evil}"
    summary = run_case(case, out, backend=backend, progress=False)
    assert summary["status"] == "complete"
    assert not list(tmp_path.rglob("PWNED")) and not list(Path("/tmp").glob("PWNED"))
    script = out / "backend" / backend / {"freefem": "stepper.edp", "getdp": "newmark.pro"}[backend]
    lines = script.read_text().split("\n")
    assert lines[1] == "// case: " + evil.encode("unicode_escape").decode("ascii")
