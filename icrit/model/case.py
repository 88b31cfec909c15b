"""Case files: TOML documents that say what to simulate.

Every case is a problem description (``[case] model = "problem"``, :mod:`icrit.model.description`):
the built-in ones (``icrit cases``) and a user's own, which may build on another case with
``extends``. ``--set table.key=value`` overrides one key; the override must have the type of the
value it replaces (an integer is accepted where a float is expected) and is checked against the
schema like the file. Unknown tables or keys are refused with the list of the valid ones. Every
number of a case, in a file or an override, must be finite: TOML's ``nan`` and ``inf`` are refused
with the key's name (a comparison with NaN is false, so no later range check would catch it), but
for the open limits of ``[groups]``.

Examples
--------
>>> from icrit.model.case import load_case
>>> case = load_case("strength-rate", overrides=["study.rate=1e12"])
>>> case.data["study"]["rate"]
1000000000000.0
"""

from __future__ import annotations

import hashlib
import math
import tomllib
from dataclasses import dataclass
from importlib import resources
from importlib.resources.abc import Traversable
from pathlib import Path

import tomli_w

from icrit.errors import InputError, UnknownNameError
from icrit.model.description import MODEL as PROBLEM_MODEL
from icrit.model.description import check_problem

#: Longest case file read (bytes): a case is a page of parameters, not data.
MAX_CASE_BYTES = 1 << 20


#: Longest chain of ``extends`` (a file extending a file extending ...): deeper is a loop or a mistake.
MAX_EXTENDS_DEPTH = 8


@dataclass(frozen=True)
class Case:
    """A resolved case: its name, where it came from and its parameters."""

    #: Case name (file stem).
    name: str
    #: Where the case file was read from.
    source: str
    #: The parameters after overrides, as nested dicts.
    data: dict
    #: Files the case reads besides itself (a problem's mesh or .geo), as (path, SHA-256) pairs:
    #: part of :attr:`hash`, so that an edited mesh file is a different case.
    inputs: tuple = ()

    @property
    def text(self) -> str:
        """The resolved parameters as TOML (what the hash is taken of)."""
        return tomli_w.dumps(self.data)

    @property
    def hash(self) -> str:
        """SHA-256 of :attr:`text` and of the input files: two runs with the same hash ran the same case."""
        digest = hashlib.sha256(self.text.encode())
        for path, sha in self.inputs:
            digest.update(f"\n{path} {sha}".encode())
        return digest.hexdigest()

    @property
    def model(self) -> str:
        return self.data["case"]["model"]


def _case_files() -> dict[str, Traversable]:
    root = resources.files("icrit.cases")
    return {p.name[:-5]: p for p in root.iterdir() if p.name.endswith(".toml")}


def list_cases() -> dict[str, str]:
    """The built-in cases: name → one-line description."""
    out = {}
    for name, path in sorted(_case_files().items()):
        data = tomllib.loads(path.read_text())
        out[name] = data.get("case", {}).get("description", "")
    return out


def load_case(name_or_path: str, overrides=()) -> Case:
    """Read a built-in case by name, or a case file by path, and apply overrides.

    A file may build on another case: ``extends = "spall"`` (a built-in case) or
    ``extends = "base.toml"`` (a file, relative to this one) at its top takes that case and
    changes only what this file states (tables merged key by key; a list is replaced whole).
    Every case is a problem description (:mod:`icrit.model.description`), checked against
    its schema before and after the overrides.

    Parameters
    ----------
    name_or_path : str
        A built-in case name (see :func:`list_cases`) or the path of a TOML file.
    overrides : iterable of str
        ``"table.key=value"`` strings; ``value`` is parsed as a TOML value (a bare word
        that is not valid TOML is taken as a string).

    Raises
    ------
    InputError
        For a file that is not UTF-8 TOML, tables of the wrong shape, values of the wrong
        type, non-finite numbers, or a bad override (each names the key).
    UnknownNameError
        For an unknown case, model, table or key (the valid ones are listed, the closest first).
    """
    files = _case_files()
    if name_or_path in files:
        name, source = name_or_path, f"built-in case {name_or_path}"
    elif Path(name_or_path).suffix == ".toml" and Path(name_or_path).is_file():
        source, name = str(Path(name_or_path).resolve()), Path(name_or_path).stem
    else:
        raise UnknownNameError("case", name_or_path, list(files) + ["<path to a .toml file>"])
    data = _resolved_data(name_or_path, None, ())
    if data["case"]["model"] != PROBLEM_MODEL:
        raise UnknownNameError("case.model", data["case"]["model"], [PROBLEM_MODEL])
    data = check_problem(data)
    for item in overrides:
        apply_override(data, item)
    data = check_problem(data)          # an override is type-checked; this checks its range too
    # Group limits may be open (-inf, inf); check_problem has checked them, NaN refused.
    check_finite({key: value for key, value in data.items() if key != "groups"})
    return Case(name=name, source=source, data=data, inputs=_input_files(data))


def _resolved_data(name_or_path: str, relative_to: Path | None, chain: tuple) -> dict:
    """The raw document of a case with its ``extends`` chain merged in (the base first).

    ``extends`` names a built-in case, or a ``.toml`` file relative to the file that says it;
    paths in a file (``mesh.file`` of a problem) are relative to that file.
    """
    files = _case_files()
    as_path = Path(name_or_path).expanduser()
    if relative_to is not None and not as_path.is_absolute():
        as_path = relative_to / as_path
    if name_or_path in files:
        source, folder = f"built-in case {name_or_path}", None
        text = files[name_or_path].read_text()
    elif as_path.suffix == ".toml" and as_path.is_file():
        source, folder = str(as_path.resolve()), as_path.resolve().parent
        text = _read_case_file(as_path, source)
    else:
        raise UnknownNameError("case to extend", name_or_path, list(files) + ["<path to a .toml file>"])
    if source in chain:
        raise InputError("extends", name_or_path, "a chain of cases without a loop (" +
                         " -> ".join([*chain, source]) + ")")
    if len(chain) >= MAX_EXTENDS_DEPTH:
        raise InputError("extends", name_or_path, f"a chain of at most {MAX_EXTENDS_DEPTH} cases")
    data = _parse_case_text(text, source, needs_model=False)
    base_name = data.pop("extends", None)
    if folder is not None:
        _resolve_paths(data, folder)
    if base_name is None:
        _require_model(data)
        return data
    if not isinstance(base_name, str) or not base_name:
        raise InputError("extends", _short(base_name), "the name of a built-in case or the path of a .toml file")
    base = _resolved_data(base_name, folder, (*chain, source))
    model = data.get("case", {}).get("model", base["case"]["model"])
    if model != base["case"]["model"]:
        raise InputError("case.model", model, f"the model of the case it extends, {base['case']['model']!r} "
                         "(or no model key)")
    merged = _merged(base, data)
    _require_model(merged)
    return merged


def _merged(base: dict, changes: dict) -> dict:
    """``base`` with ``changes`` laid over it: tables merged key by key, other values replaced."""
    out = dict(base)
    for key, value in changes.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = _merged(out[key], value)
        else:
            out[key] = value
    return out


def _resolve_paths(data: dict, folder: Path) -> None:
    """A problem's ``mesh.file`` made absolute against the folder of the file that gives it."""
    if data.get("case", {}).get("model", PROBLEM_MODEL) != PROBLEM_MODEL:
        return
    mesh = data.get("mesh")
    if isinstance(mesh, dict) and isinstance(mesh.get("file"), str) and mesh["file"]:
        path = Path(mesh["file"]).expanduser()
        mesh["file"] = str(path if path.is_absolute() else (folder / path).resolve())


def _input_files(data: dict) -> tuple:
    """(path, SHA-256) of a problem's mesh file (an empty digest when it cannot be read yet:
    the set-up then says why)."""
    if not data["mesh"]["file"]:
        return ()
    path = Path(data["mesh"]["file"])
    try:
        sha = hashlib.sha256(path.read_bytes()).hexdigest() if path.is_file() else ""
    except OSError:
        sha = ""
    return ((str(path), sha),)


def _read_case_file(path: Path, source: str) -> str:
    try:
        size = path.stat().st_size
        if size > MAX_CASE_BYTES:
            raise InputError("case file", source, f"a TOML file of at most {MAX_CASE_BYTES} bytes (it has {size})")
        raw = path.read_bytes()
    except OSError as exc:
        raise InputError("case file", source, f"a readable file ({exc.strerror})") from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise InputError("case file", source, f"UTF-8 text (byte {exc.start} is not UTF-8: a binary file?)") from None
    if "\x00" in text:
        raise InputError("case file", source, "text without NUL bytes (a binary file?)")
    return text


def _parse_case_text(text: str, source: str, needs_model: bool = True) -> dict:
    """The TOML document of a case, with the shape every case has: tables of values (and the
    top-level ``extends``), a model name (unless ``needs_model`` is false: a file that extends
    another takes its model)."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise InputError("case file", source, f"valid TOML ({exc})") from None
    except RecursionError:
        raise InputError("case file", source, "TOML nested at most a few levels deep") from None
    for table, value in data.items():
        if table == "extends":
            continue
        if not isinstance(value, dict):
            raise InputError(table, _short(value), f"a table [{table}] of keys (not a {_kind(value)})")
    if needs_model or "extends" not in data:
        _require_model(data)
    elif "case" in data and "model" in data["case"] and not isinstance(data["case"]["model"], str):
        raise InputError("case.model", _short(data["case"]["model"]), "a model name (a string)")
    return data


def _require_model(data: dict) -> None:
    case = data.get("case")
    if not isinstance(case, dict) or "model" not in case:
        raise InputError("case.model", None, "a [case] table with a 'model' key (or extends = a case)")
    if not isinstance(case["model"], str):
        raise InputError("case.model", _short(case["model"]), "a model name (a string)")


def _kind(value) -> str:
    return {list: "list (an array of tables [[...]] or a value list)", str: "string", bool: "boolean",
            int: "integer", float: "number"}.get(type(value), type(value).__name__)


def _short(value, limit: int = 80):
    """``value`` for a message: long texts and containers cut to ``limit`` characters."""
    text = repr(value)
    return value if len(text) <= limit else text[:limit] + "..."


def _checked_value(dotted: str, default, value):
    """``value`` if it has the type of ``default`` (ints promoted to float), else InputError."""
    if isinstance(default, dict) or isinstance(value, dict):
        if not (isinstance(default, dict) and isinstance(value, dict)):
            raise InputError(dotted, _short(value), f"a value of type {type(default).__name__} "
                                                   f"(the default is {_short(default)!r})")
        return value
    if not _same_type(default, value):
        raise InputError(dotted, _short(value), f"a value of type {type(default).__name__} "
                                               f"(the default is {_short(default)!r})")
    if isinstance(default, list) and default:
        element = default[0]
        for i, item in enumerate(value):
            if not _same_type(element, item):
                raise InputError(f"{dotted}[{i}]", _short(item), f"a {type(element).__name__} "
                                                                 f"(the default is {_short(default)!r})")
        if isinstance(element, float):
            value = [float(v) for v in value]
    if isinstance(default, float) and not isinstance(value, bool):
        value = float(value)
    return value


def check_finite(data, where: str = "") -> None:
    """Refuse NaN and infinities anywhere in ``data`` (nested tables and lists), naming the key."""
    if isinstance(data, dict):
        for key, value in data.items():
            check_finite(value, f"{where}.{key}" if where else str(key))
    elif isinstance(data, list):
        for i, value in enumerate(data):
            check_finite(value, f"{where}[{i}]")
    elif isinstance(data, float) and not math.isfinite(data):
        raise InputError(where, data, "a finite number (NaN and infinities are not allowed)")


def parse_value(text: str, field: str = "--set"):
    """One TOML value (a bare word that is not TOML is taken as a string).

    The text must be one value: a newline, or text that TOML reads as more than the value
    (``1 \\n[evil]``), is refused, so an override cannot add tables or keys of its own.
    """
    if any(c in text for c in "\n\r"):
        raise InputError(field, text, "one TOML value on one line")
    try:
        document = tomllib.loads(f"v = {text}")
    except tomllib.TOMLDecodeError:
        return text
    except RecursionError:
        raise InputError(field, text[:80], "a TOML value nested at most a few levels deep") from None
    if set(document) != {"v"}:
        raise InputError(field, text, "one TOML value")
    return document["v"]


def _same_type(default, value) -> bool:
    if isinstance(default, bool) or isinstance(value, bool):
        return isinstance(default, bool) and isinstance(value, bool)
    if isinstance(default, float):
        return isinstance(value, (int, float))
    if isinstance(default, list):
        return isinstance(value, list)
    return isinstance(value, type(default))


def apply_override(data: dict, item: str) -> None:
    """Apply one ``table.key=value`` override to ``data`` in place (type-checked)."""
    if "=" not in item:
        raise InputError("--set", item, "table.key=value")
    key, _, raw = item.partition("=")
    parts = key.strip().split(".")
    if len(parts) < 2:
        raise InputError("--set", item, "a dotted key table.key=value (e.g. study.rate=1e12)")
    node = data
    for depth, part in enumerate(parts[:-1]):
        if part not in node or not isinstance(node[part], dict):
            tables = [k for k, v in node.items() if isinstance(v, dict)]
            raise UnknownNameError("table", ".".join(parts[: depth + 1]), tables)
        node = node[part]
    leaf = parts[-1]
    if leaf not in node or isinstance(node[leaf], dict):
        keys = [f"{'.'.join(parts[:-1])}.{k}" for k, v in node.items() if not isinstance(v, dict)]
        raise UnknownNameError("key", key.strip(), keys)
    value = parse_value(raw.strip(), key.strip())
    node[leaf] = _checked_value(key.strip(), node[leaf], value)


def get(data: dict, dotted: str, kind=None, *, low=None, high=None, low_open=False, choices=None):
    """Read ``data[a][b]`` for ``dotted = "a.b"`` and check its range.

    Raises :class:`InputError` naming the field and the allowed range if the value is
    out of range, and :class:`UnknownNameError` if the key is missing.
    """
    node = data
    parts = dotted.split(".")
    for depth, part in enumerate(parts):
        if not isinstance(node, dict) or part not in node:
            valid = list(node) if isinstance(node, dict) else []
            raise UnknownNameError("key", dotted, [".".join(parts[:depth] + [k]) for k in valid])
        node = node[part]
    value = node
    if kind is float and isinstance(value, int) and not isinstance(value, bool):
        value = float(value)
    if kind is not None and not isinstance(value, kind):
        raise InputError(dotted, value, f"a value of type {kind.__name__}")
    if isinstance(value, float) and not math.isfinite(value):
        raise InputError(dotted, value, "a finite number (NaN and infinities are not allowed)")
    if choices is not None and value not in choices:
        raise InputError(dotted, value, "one of " + ", ".join(map(repr, choices)))
    if low is not None and (value < low or (low_open and value == low)):
        rng = f"{'>' if low_open else '>='} {low}" + (f" and <= {high}" if high is not None else "")
        raise InputError(dotted, value, f"a value {rng}")
    if high is not None and value > high:
        raise InputError(dotted, value, f"a value <= {high}")
    return value


