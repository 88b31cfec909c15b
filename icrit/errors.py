"""Exceptions raised by icrit.

Every error a user can provoke with bad input is an :class:`InputError` that
names the offending field and the allowed range, so that a message can be acted
on without reading the source.
"""

from __future__ import annotations

import difflib


class IcritError(Exception):
    """Base class of every error icrit raises on purpose."""


class InputError(IcritError, ValueError):
    """Bad user input.

    Parameters
    ----------
    field : str
        Dotted name of the offending field, e.g. ``"material.nu"``.
    value : object
        The value that was given.
    allowed : str
        Human-readable description of what is allowed, e.g. ``"0 <= nu < 0.5"``.
    """

    def __init__(self, field: str, value: object, allowed: str):
        self.field = field
        self.value = value
        self.allowed = allowed
        super().__init__(f"{field} = {value!r} is not allowed: expected {allowed}")

    def __reduce__(self):  # survive pickling (process pools, Dask)
        return (type(self), (self.field, self.value, self.allowed))


class ResultsFileError(InputError):
    """A results file (``results.h5``) that cannot be read as one: missing, not HDF5, not ours,
    or not in the documented layout.

    It is an :class:`InputError` (field ``"results"``, value the path, ``allowed`` the problem),
    so that code catching bad input catches it too, but its message is the file and the
    problem alone.

    Parameters
    ----------
    path : str or os.PathLike
        The results file (or run folder) concerned.
    problem : str
        What is wrong, phrased to follow the path: ``"is not an HDF5 file (truncated or corrupt)"``;
        or, about one part of the file, a sentence of its own that starts with ``"dataset "`` or
        ``"group "``, which then follows the path after a colon.

    Examples
    --------
    >>> str(ResultsFileError("runs/x/results.h5", "has no dataset 'time': not an icrit results file"))
    "runs/x/results.h5 has no dataset 'time': not an icrit results file"
    >>> str(ResultsFileError("runs/x/results.h5", "dataset energy/kinetic has 10 values, time has 12"))
    'runs/x/results.h5: dataset energy/kinetic has 10 values, time has 12'
    """

    def __init__(self, path, problem: str):
        self.path = str(path)
        self.problem = problem
        self.field = "results"
        self.value = self.path
        self.allowed = problem
        # Not InputError.__init__: "results = '...' is not allowed: expected ..." reads badly here.
        separator = ": " if problem.startswith(("dataset ", "group ")) else " "
        IcritError.__init__(self, f"{self.path}{separator}{problem}")

    def __reduce__(self):
        return (type(self), (self.path, self.problem))


class UnknownNameError(IcritError, KeyError):
    """A name (case, backend, key, material, ...) that is not known.

    The message names the closest valid names first (a typo is the usual cause), then lists
    all of them.

    Examples
    --------
    >>> str(UnknownNameError("key", "load.sped", ["load.speed", "load.angle"]))
    "unknown key 'load.sped' (did you mean 'load.speed'?); valid: load.angle, load.speed"
    """

    def __init__(self, kind: str, name: str, valid):
        self.kind = kind
        self.name = name
        self.valid = sorted(valid)
        #: The valid names closest to ``name`` (at most three, best first; may be empty).
        self.suggestions = closest_names(str(name), self.valid)
        hint = ""
        if self.suggestions:
            hint = " (did you mean " + " or ".join(repr(s) for s in self.suggestions) + "?)"
        super().__init__(f"unknown {kind} {name!r}{hint}; valid: {', '.join(self.valid) or '(none)'}")

    def __reduce__(self):
        return (type(self), (self.kind, self.name, self.valid))

    def __str__(self) -> str:  # KeyError would add quotes around the message
        return self.args[0]


def closest_names(name: str, valid, n: int = 3) -> list[str]:
    """The names of ``valid`` closest to ``name`` (difflib's ratio >= 0.6), best first.

    Dotted names are compared by their last part (``load.sped`` against ``load.angle`` would
    look alike by their common ``load.``), so ``output.feilds`` finds ``output.fields``.

    >>> closest_names("speeed", ["speed", "spread", "rate"])
    ['speed', 'spread']
    >>> closest_names("load.sped", ["load.speed", "load.angle"])
    ['load.speed']
    """
    valid = [str(v) for v in valid]
    if "." not in name:
        return difflib.get_close_matches(name, valid, n=n, cutoff=0.6)
    tail = name.rsplit(".", 1)[1]
    by_tail: dict[str, list[str]] = {}
    for v in valid:
        by_tail.setdefault(v.rsplit(".", 1)[-1], []).append(v)
    found = [v for t in difflib.get_close_matches(tail, list(by_tail), n=n, cutoff=0.6) for v in by_tail[t]]
    return found[:n]


class StabilityError(IcritError):
    """The explicit time integration became unstable or was asked to run above its limit."""


class EnergyBalanceError(StabilityError):
    """The energy balance of a run went beyond its limit (the run stops; its results so far are kept)."""

    def __init__(self, message: str, step: int = -1, time: float = float("nan")):
        self.step = step
        self.time = time
        super().__init__(message)

    def __reduce__(self):
        return (type(self), (str(self), self.step, self.time))


class SolverError(IcritError):
    """An external solver failed; the message names its log files."""

    def __init__(self, message: str, logs=()):
        self.logs = tuple(str(p) for p in logs)
        self.bare_message = message
        if self.logs:
            message = f"{message} (see {', '.join(self.logs)})"
        super().__init__(message)

    def __reduce__(self):
        return (type(self), (self.bare_message, self.logs))
