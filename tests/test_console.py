"""What a run and `icrit backends` tell the user on the console."""

from __future__ import annotations

import re

import pytest
from click.testing import CliRunner

from icrit.cli import main
from icrit.errors import EnergyBalanceError
from icrit.model.case import load_case
from icrit.tools.run import run_case


def last_line(text: str) -> str:
    return text.strip().splitlines()[-1]


def test_the_last_progress_line_says_why_the_run_ended(tmp_path, capsys):
    """End time, the event limit and the energy monitor each name themselves on the last line."""
    run_case(load_case("spall"), tmp_path / "end", progress=True)
    line = last_line(capsys.readouterr().err)
    assert "100.0%" in line and "end time reached (t = " in line

    # strength-rate stops at its first fracture (time.stop_after_events = 1).
    run_case(load_case("strength-rate"), tmp_path / "events", progress=True)
    # Its four cells reach the criterion in the same substep.
    assert "stopped on events: 4 reached time.stop_after_events = 1" in last_line(capsys.readouterr().err)

    # At 0.999 of the stability limit the spall's free cells breathe beyond the energy limit.
    with pytest.raises(EnergyBalanceError):
        run_case(load_case("spall", ["time.safety=0.999"]), tmp_path / "energy", progress=True)
    assert "stopped by the energy monitor" in last_line(capsys.readouterr().err)


def test_backends_say_which_solvers_are_found_and_their_versions():
    from conftest import require_solver

    result = CliRunner().invoke(main, ["backends"])
    assert result.exit_code == 0, result.output
    blocks = dict(re.findall(r"^(\w+) .*\n\s+solver: (.*)$", result.output, flags=re.M))
    assert blocks["numpy"].startswith("found (built in, version numpy ")
    for name in ("freefem", "getdp"):
        require_solver(name)
        # A version the solver itself reports: digits and dots (FreeFEM's banner, getdp --version).
        assert re.fullmatch(r"found \(/\S+, version \d+\.\d+(\.\d+)?\)", blocks[name]), blocks[name]


def test_backends_name_a_missing_solver_and_how_to_install_it(monkeypatch, tmp_path):
    monkeypatch.setenv("PATH", str(tmp_path))          # no solver binary on PATH
    result = CliRunner().invoke(main, ["backends"])
    assert result.exit_code == 0, result.output
    missing = re.findall(r"solver: MISSING \(not on PATH\); install: (.*)", result.output)
    assert len(missing) == 2 and all("apt-get install" in text for text in missing)
    assert "solver: found (built in" in result.output
