"""Shared test helpers: external solvers are real dependencies.

:func:`require_solver` skips a test whose solver binary is missing on a user's machine,
with the reason printed; with ``ICRIT_REQUIRE_SOLVERS=1`` (set by ``.ci/run``) a missing
binary fails the test instead, so that CI never passes by skipping.
"""

from __future__ import annotations

import os
import shutil

import pytest

#: Binary of each external solver backend.
SOLVER_BINARIES = {"freefem": "FreeFem++", "getdp": "getdp"}


def solvers_required() -> bool:
    return os.environ.get("ICRIT_REQUIRE_SOLVERS", "").strip() not in ("", "0", "false", "no")


def require_solver(name: str) -> str:
    """Path of the binary of solver backend ``name``; skip (or fail, in CI) when it is missing."""
    binary = SOLVER_BINARIES[name]
    path = shutil.which(binary)
    if path is None:
        reason = f"{binary} (the {name} backend's solver) is not installed: apt-get install " \
                 f"{'freefem++ libfreefem++' if name == 'freefem' else 'getdp'}"
        if solvers_required():
            pytest.fail(f"ICRIT_REQUIRE_SOLVERS=1 but {reason}", pytrace=False)
        print(f"\nSKIP: {reason}")
        pytest.skip(reason)
    return path


@pytest.fixture
def freefem():
    """The FreeFem++ binary (skips or fails when it is missing, see :func:`require_solver`)."""
    return require_solver("freefem")


@pytest.fixture
def getdp():
    """The getdp binary (skips or fails when it is missing, see :func:`require_solver`)."""
    return require_solver("getdp")


def pytest_report_header(config):
    found = {name: shutil.which(binary) or "missing" for name, binary in SOLVER_BINARIES.items()}
    return f"external solvers: {found}; ICRIT_REQUIRE_SOLVERS={'1' if solvers_required() else '0'}"
