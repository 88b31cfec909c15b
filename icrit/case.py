"""Case files: TOML documents that say what to simulate.

A case file has a ``[case]`` table naming the ``model`` (the set-up builder, see
:mod:`icrit.setups`) and tables of parameters (``[material]``, ``[load]``,
``[mesh]``, ``[time]``, ``[criterion]``, ``[output]``, ...). The values in the
file are the defaults; ``--set table.key=value`` overrides one of them, and the
override must have the type of the default (an integer is accepted where a
float is expected). Unknown tables or keys are refused with the list of the
valid ones.

Examples
--------
>>> from icrit.case import load_case
>>> case = load_case("strength-rate", overrides=["load.rate=1e12"])
>>> case.data["load"]["rate"]
1000000000000.0
"""

from __future__ import annotations

import hashlib
import tomllib
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import tomli_w

from .errors import InputError, UnknownNameError


@dataclass(frozen=True)
class Case:
    """A resolved case: its name, where it came from and its parameters."""

    #: Case name (file stem).
    name: str
    #: Where the case file was read from.
    source: str
    #: The parameters after overrides, as nested dicts.
    data: dict

    @property
    def text(self) -> str:
        """The resolved parameters as TOML (what the hash is taken of)."""
        return tomli_w.dumps(self.data)

    @property
    def hash(self) -> str:
        """SHA-256 of :attr:`text`: two runs with the same hash ran the same case."""
        return hashlib.sha256(self.text.encode()).hexdigest()

    @property
    def model(self) -> str:
        return self.data["case"]["model"]


def _case_files() -> dict[str, Path]:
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

    Parameters
    ----------
    name_or_path : str
        A built-in case name (see :func:`list_cases`) or the path of a TOML file.
    overrides : iterable of str
        ``"table.key=value"`` strings; ``value`` is parsed as a TOML value (a bare word
        that is not valid TOML is taken as a string).
    """
    files = _case_files()
    path = Path(name_or_path)
    if name_or_path in files:
        text = files[name_or_path].read_text()
        name, source = name_or_path, f"built-in case {name_or_path}"
    elif path.suffix == ".toml" and path.is_file():
        text = path.read_text()
        name, source = path.stem, str(path.resolve())
    else:
        raise UnknownNameError("case", name_or_path, list(files) + ["<path to a .toml file>"])
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise InputError("case file", source, f"valid TOML ({exc})") from None
    if "case" not in data or "model" not in data["case"]:
        raise InputError("case.model", None, "a [case] table with a 'model' key")
    for item in overrides:
        apply_override(data, item)
    return Case(name=name, source=source, data=data)


def _parse_value(text: str):
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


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
        raise InputError("--set", item, "a dotted key table.key=value (e.g. load.rate=1e12)")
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
    value = _parse_value(raw.strip())
    default = node[leaf]
    if not _same_type(default, value):
        raise InputError(key.strip(), value, f"a value of type {type(default).__name__} "
                                            f"(the default is {default!r})")
    if isinstance(default, float) and not isinstance(value, bool):
        value = float(value)
    node[leaf] = value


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
    if choices is not None and value not in choices:
        raise InputError(dotted, value, "one of " + ", ".join(map(repr, choices)))
    if low is not None and (value < low or (low_open and value == low)):
        rng = f"{'>' if low_open else '>='} {low}" + (f" and <= {high}" if high is not None else "")
        raise InputError(dotted, value, f"a value {rng}")
    if high is not None and value > high:
        raise InputError(dotted, value, f"a value <= {high}")
    return value
