"""The command line: cases, run, show, errors, overwrite protection, interruption."""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import h5py
import pytest
from click.testing import CliRunner

from icrit.cli import main


def invoke(*args):
    return CliRunner().invoke(main, [str(a) for a in args], catch_exceptions=False)


def test_cases_lists_builtin_cases():
    result = invoke("cases")
    assert result.exit_code == 0
    for name in ("strength-rate", "pulse-threshold", "freund"):
        assert name in result.output


def test_backends_lists_numpy():
    result = invoke("backends")
    assert result.exit_code == 0 and "numpy" in result.output


def test_run_and_show(tmp_path):
    out = tmp_path / "sr"
    result = invoke("run", "strength-rate", "--out", out, "--quiet", "--set", "study.rate=1e12")
    assert result.exit_code == 0, result.output
    assert (out / "results.h5").exists()
    with h5py.File(out / "results.h5", "r") as f:
        assert bool(f.attrs["complete"]) and f.attrs["backend"] == "numpy" and f.attrs["case"] == "strength-rate"
    shown = invoke("show", out)
    assert shown.exit_code == 0 and "strength-rate" in shown.output and "complete" in shown.output


def test_existing_results_refused_without_overwrite(tmp_path):
    out = tmp_path / "sr"
    assert invoke("run", "strength-rate", "--out", out, "--quiet").exit_code == 0
    before = (out / "results.h5").read_bytes()
    again = invoke("run", "strength-rate", "--out", out, "--quiet", "--set", "study.rate=1e12")
    assert again.exit_code != 0 and "--overwrite" in again.output
    assert (out / "results.h5").read_bytes() == before          # earlier results untouched
    assert invoke("run", "strength-rate", "--out", out, "--quiet", "--overwrite").exit_code == 0


@pytest.mark.parametrize("args, expected", [
    (("run", "no-such-case"), "valid: "),
    (("run", "strength-rate", "--backend", "nope"), "numpy"),
    (("run", "strength-rate", "--set", "study.nope=1"), "study.rate"),
    (("run", "strength-rate", "--set", "nope.rate=1"), "study"),
    (("run", "strength-rate", "--set", "study.rate='fast'"), "float"),
    (("run", "strength-rate", "--set", "study.rate=-1"), "study.rate"),
    (("run", "strength-rate", "--set", "materials.bar.nu=0.7"), "materials.bar.nu"),
    (("run", "strength-rate", "--set", "materials.bar.name='unobtainium'"), "homalite-100"),
])
def test_bad_input_names_field_and_valid_values(tmp_path, args, expected):
    out = tmp_path / "bad"
    result = invoke(*args, "--out", out, "--quiet")
    assert result.exit_code != 0
    assert expected in result.output
    assert not (out / "results.h5").exists()


def test_dt_above_stability_limit_refused(tmp_path):
    result = invoke("run", "pulse-threshold", "--out", tmp_path / "x", "--quiet", "--set", "time.dt=1e-6")
    assert result.exit_code != 0 and "time.dt" in result.output and "stability limit" in result.output


def _icrit_command() -> str:
    exe = Path(sys.executable).parent / "icrit"
    return str(exe) if exe.exists() else shutil.which("icrit")


def test_installed_command_finds_cases_and_adapters(tmp_path):
    # Run the console script from an unrelated folder, so that only the installed package can
    # provide the cases (icrit.cases), adapters (icrit.adapters) and templates.
    command = _icrit_command()
    assert command, "the icrit console script is not installed"
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    listing = subprocess.run([command, "cases"], cwd=tmp_path, env=env, capture_output=True, text=True, check=True)
    assert "freund" in listing.stdout
    probe = subprocess.run([sys.executable, "-c", "import icrit.templates, icrit.adapters.numpy_backend, "
                            "icrit.cases; print(icrit.__file__)"], cwd=tmp_path, env=env,
                           capture_output=True, text=True, check=True)
    assert probe.stdout.strip()


def test_interrupt_leaves_readable_incomplete_results(tmp_path):
    # A long run interrupted by Ctrl-C (SIGINT) must leave results.h5 readable with complete = false.
    out = tmp_path / "long"
    command = _icrit_command()
    proc = subprocess.Popen([command, "run", "strength-rate", "--out", str(out), "--quiet",
                             "--set", "study.rate=1e9", "--set", "study.resolution=20000",
                             # hours of substeps on purpose: lift the run-size limit
                             "--set", "numerics.max_hours=1000"],
                            cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            # A test run started in the background inherits SIGINT ignored, and Python
                            # then keeps ignoring it: give the child the default disposition back.
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    deadline = time.time() + 60
    while not (out / "results.h5").exists() and time.time() < deadline:
        time.sleep(0.1)
    time.sleep(1.0)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert "interrupted" in err
    with h5py.File(out / "results.h5", "r") as f:
        assert not bool(f.attrs["complete"])
        assert f.attrs["status"] == "interrupted"
        assert len(f["time"]) > 0


def test_every_subpackage_is_packaged():
    # A sub-package missing from pyproject's package list works in a checkout but not when
    # installed: compare the source tree with the list.
    import tomllib

    root = Path(__file__).resolve().parent.parent
    listed = set(tomllib.loads((root / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"])
    found = {".".join(("icrit",) + p.parent.relative_to(root / "icrit").parts)
             if p.parent != root / "icrit" else "icrit"
             for p in (root / "icrit").rglob("__init__.py")}
    assert found <= listed, f"not packaged: {sorted(found - listed)}"


def test_run_passes_backend_options_and_refuses_unknown_ones(tmp_path):
    runner = CliRunner()
    ok = runner.invoke(main, ["run", "spall", "--out", str(tmp_path / "a"), "--quiet", "--set",
                              "mesh.columns.target=14", "--option", "skip_dormant=false"])
    assert ok.exit_code == 0, ok.output
    bad = runner.invoke(main, ["run", "spall", "--out", str(tmp_path / "b"), "--quiet", "--option", "no_such=1"])
    assert bad.exit_code != 0 and "no_such" in bad.output and "skip_dormant" in bad.output
    # Refused while the backend is built, before any results file is opened.
    assert not (tmp_path / "b" / "results.h5").exists()
