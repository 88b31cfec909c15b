"""Backend adapters. Importing this package registers every adapter it holds.

Each module registers its class with :func:`icrit.run.backend.register_backend`;
the core finds them through the registry only.
"""

import importlib
import pkgutil

for _mod in pkgutil.iter_modules(__path__):
    if not _mod.name.startswith("_"):
        importlib.import_module(f"{__name__}.{_mod.name}")
