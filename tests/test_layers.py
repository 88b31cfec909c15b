"""The package's layers, enforced on its import statements.

Lowest first: model → discrete → criterion → rules → run → results → setups → tools → cli.
A module may import its own layer and the layers below it, never one above. The base
modules (errors, budget, templating, registry) sit below everything. The adapters sit beside the
run layer: they map the discrete layer onto a solver, the core finds them through the
registry only (never by import), and no adapter module imports another's private names.
Nothing but the CLI and the tools themselves imports a tool.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

#: Layer rank of each subpackage of icrit (a lower rank never imports a higher one).
RANKS = {"base": 0, "model": 1, "discrete": 2, "criterion": 3, "rules": 4, "run": 5, "adapters": 5,
         "results": 6, "setups": 7, "tools": 8, "cli": 9}
#: Modules at the top of the package that belong to the base layer.
BASE = {"errors", "budget", "templating", "registry", "__init__"}


def _layer(module: str) -> str:
    """The layer of a dotted module name inside icrit (``icrit.model.mesh`` → ``model``)."""
    parts = module.split(".")
    if len(parts) == 1:
        return "base"
    head = parts[1]
    if head in BASE:
        return "base"
    if head in ("cases", "templates"):
        return "base"      # data packages
    return head


def _modules():
    """(file, dotted module name) of every module of the package, adapters included."""
    for path in sorted((ROOT / "icrit").rglob("*.py")):
        rel = path.relative_to(ROOT).with_suffix("")
        yield path, ".".join(rel.parts)
    for path in sorted((ROOT / "adapters").glob("*.py")):
        yield path, "icrit.adapters." + path.stem


def _imports(path: Path, module: str):
    """(line, imported module, imported names) of every import statement, relative ones resolved."""
    tree = ast.parse(path.read_text(), filename=str(path))
    package = module.split(".")[:-1] if path.name != "__init__.py" else module.split(".")[:-1]
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield node.lineno, alias.name, ()
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package[: len(package) - (node.level - 1)]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            names = tuple(a.name for a in node.names)
            yield node.lineno, target, names
            # ``from icrit.run import checkpoint`` imports the module icrit.run.checkpoint.
            for name in names:
                yield node.lineno, f"{target}.{name}", ()


def _is_module(dotted: str) -> bool:
    parts = dotted.split(".")
    if parts[0] != "icrit":
        return False
    if len(parts) > 1 and parts[1] == "adapters":
        return (ROOT / "adapters" / ("/".join(parts[2:]) + ".py")).exists() or len(parts) == 2
    rel = Path(*parts)
    return (ROOT / rel.with_suffix(".py")).exists() or (ROOT / rel / "__init__.py").exists()


def _violations():
    found = []
    for path, module in _modules():
        layer = _layer(module)
        for line, target, names in _imports(path, module):
            if not _is_module(target) or target == module:
                continue
            where = f"{path.relative_to(ROOT)}:{line} imports {target}"
            target_layer = _layer(target)
            if RANKS[target_layer] > RANKS[layer]:
                found.append(f"{where} ({layer} may not import {target_layer})")
            if layer == "adapters" and target_layer == "adapters":
                private = [n for n in names if n.startswith("_")]
                if private:
                    found.append(f"{where} private names {private} of another adapter module")
            if layer in ("run", "results", "rules", "criterion", "discrete", "model", "base") \
                    and target_layer == "adapters":
                found.append(f"{where} (the core finds adapters through the registry only)")
    return found


def test_no_module_imports_a_layer_above_its_own():
    assert _violations() == []


def test_the_rule_catches_an_upward_import(tmp_path, monkeypatch):
    # The checker itself: a model module that imports the run layer is reported.
    fake = ROOT / "icrit" / "model" / "_layer_probe.py"
    fake.write_text("from icrit.run.backend import Backend\nfrom icrit.adapters.numpy_backend import NumpyBackend\n")
    try:
        found = _violations()
    finally:
        fake.unlink()
    assert any("_layer_probe.py:1" in f and "model may not import run" in f for f in found)
    assert any("_layer_probe.py:2" in f for f in found)


@pytest.mark.parametrize("layer", sorted(set(RANKS) - {"base", "cli"}))
def test_every_layer_exists(layer):
    # A renamed layer must be renamed here too, or the rule above checks nothing for it.
    folder = ROOT / ("adapters" if layer == "adapters" else f"icrit/{layer}")
    assert any(folder.glob("*.py")), folder
