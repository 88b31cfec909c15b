"""Set-up builders: from a case's parameters to a :class:`~icrit.run.orchestrator.Setup`.

Each module of this package registers its builders with :func:`register_model`
under the model names that case files give in ``[case] model``.
"""

from __future__ import annotations

import importlib
import pkgutil

from icrit.errors import UnknownNameError

_MODELS: dict = {}


def register_model(name: str):
    """Decorator: register ``builder(case) -> Setup`` as model ``name``."""

    def decorate(builder):
        _MODELS[name] = builder
        return builder

    return decorate


def _load() -> None:
    for mod in pkgutil.iter_modules(__path__):
        if not mod.name.startswith("_"):
            importlib.import_module(f"{__name__}.{mod.name}")


def build_setup(case):
    """The :class:`~icrit.run.orchestrator.Setup` of a resolved case."""
    _load()
    if case.model not in _MODELS:
        raise UnknownNameError("case model", case.model, _MODELS)
    return _MODELS[case.model](case)
