"""Bad input against the command line, class by class: a clear error every time.

Each row is one input a user (or an attacker) might give. For each the command must fail
with an exit status of 1 and a message that names what is wrong (the row's ``expect``),
never a Python traceback and never the "internal error" of an unforeseen exception; and
nothing outside the output folder may be written or changed. Results files that are
damaged are the table of ``test_results_files.py``; strings in generated scripts are
``test_injection.py``.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import h5py
import pytest
from click.testing import CliRunner

from icrit.cli import main


@dataclass(frozen=True)
class Row:
    #: Command-line arguments; ``{tmp}`` is the test's folder, ``{out}`` the output folder.
    args: tuple
    #: A text the error message must contain (names the field or the problem).
    expect: str


def _rows(group: str, rows) -> list:
    return [pytest.param(row, id=f"{group}-{i}") for i, row in enumerate(rows)]


def run(*args):
    return ("run", *args, "--out", "{out}", "--quiet")


#: NaN and infinities in every kind of number of a case: each refused with its key's name.
NON_FINITE = [
    Row(run("strength-rate", "--set", "study.rate=nan"), "study.rate"),
    Row(run("strength-rate", "--set", "time.dt=nan"), "time.dt"),
    Row(run("spall", "--set", "time.safety=inf"), "time.safety"),
    Row(run("pulse-threshold", "--set", "loads.pull.history.plateau=nan"), "loads.pull.history.plateau"),
    Row(run("pulse-threshold", "--set", "loads.pull.history.amplitude=-inf"), "loads.pull.history.amplitude"),
    Row(run("spall", "--set", "loads.flyer.value=[inf, 0.0]"), "loads.flyer.value"),
    Row(run("freund", "--set", "mesh.size=1.0"), "mesh.size"),      # a .geo's key, ignored by a generator
    Row(run("freund", "--set", "study.size=nan"), "study.size"),
    Row(run("ravi-chandar-knauss", "--set",
            "loads.face.history.pulses=[{start = nan, amplitude = 3.5e6, plateau = 1e-4}]"),
        "loads.face.history.pulses[0].start"),
    Row(run("ravi-chandar-knauss", "--set", "loads.face.history.pulses=[{amplitude = nan, plateau = 1e-4}]"),
        "loads.face.history.pulses[0].amplitude"),
    Row(run("ravi-chandar-knauss", "--set", "time.end=inf"), "time.end"),
    Row(run("smart1-crater", "--set", "mesh.impactor_height=nan"), "mesh.impactor_height"),
    Row(run("smart1-crater", "--set", "study.impactor_mass=inf"), "study.impactor_mass"),
    Row(run("pmma-ballistic", "--set", "study.impactor_mass=nan"), "study.impactor_mass"),
    Row(run("strength-rate", "--set", "materials.bar.E=nan"), "materials.bar.E"),
    Row(run("strength-rate", "--set", "materials.bar.tau=inf"), "materials.bar.tau"),
    Row(run("{tmp}/nan.toml"), "study.rate"),
]

#: Files and TOML of the wrong shape, values that overflow, broken meshes: errors, not tracebacks.
MALFORMED = [
    Row(run("{tmp}/binary.toml"), "UTF-8"),
    Row(run("{tmp}/nul.toml"), "NUL"),
    Row(run("{tmp}/case-string.toml"), "a table [case]"),
    Row(run("{tmp}/case-array.toml"), "a table [case]"),
    Row(run("{tmp}/model-list.toml"), "case.model"),
    Row(run("{tmp}/no-model.toml"), "case.model"),
    Row(run("{tmp}/deep.toml"), "nested"),
    Row(run("{tmp}/bad-toml.toml"), "valid TOML"),
    Row(run("{tmp}/unknown-model.toml"), "unknown case.model"),
    Row(run("no-such-case"), "unknown case"),
    # E = 1e300 Pa is outside every brittle solid's range: refused as implausible, before its
    # vanishing substep would reach the run-time limit (numerics.max_hours: the SIZES rows).
    Row(run("strength-rate", "--set", "materials.bar.E=1e300"), "materials.bar.E = 1e+300"),
    Row(run("strength-rate", "--set", "materials.bar.sigma_c=1e300"), "materials.bar.K_IC/sigma_c"),
    Row(run("strength-rate", "--set", "materials.bar.K_IC=1e-300"), "materials.bar.K_IC/sigma_c"),
    Row(run("strength-rate", "--set", "materials.bar.rho=1e-320"), "materials.bar.E/rho"),
    Row(run("strength-rate", "--set", "materials.bar.E=1e-300"), "materials.bar.sigma_c/E"),
    Row(run("strength-rate", "--set", "materials.bar.tau=1e-320"), "materials.bar.tau"),
    Row(run("{tmp}/on-garbage.toml"), "mesh.file"),
    Row(run("{tmp}/on-truncated.toml"), "mesh.file"),
    Row(run("{tmp}/on-missing.toml"), "mesh.file"),
    Row(("bench", "--sizes", "-5", "--out", "{out}/bench.json"), "--sizes"),
    Row(("bench", "--sizes", "0", "--out", "{out}/bench.json"), "--sizes"),
    Row(("bench", "--sizes", "nan", "--out", "{out}/bench.json"), "--sizes"),
    Row(("show", "{tmp}"), "results.h5"),
]

#: Output folders a run must not use.
OUTPUT_PATHS = [
    Row(("run", "strength-rate", "--out", "/dev/null", "--quiet"), "/dev"),
    Row(("run", "strength-rate", "--out", "/proc/icrit-test", "--quiet"), "/proc"),
    Row(("run", "strength-rate", "--out", "/sys/icrit-test", "--quiet"), "/sys"),
    Row(("run", "strength-rate", "--out", "{tmp}/" + "x" * 300, "--quiet"), "too long"),
    Row(("run", "strength-rate", "--out", "{tmp}/a-file", "--quiet"), "is a file"),
    Row(("run", "strength-rate", "--out", "{tmp}/a-file/below", "--quiet"), "--out"),
    Row(("run", "strength-rate", "--out", "{tmp}/h5-link", "--quiet", "--overwrite"), "results.h5 is not a symbolic"),
    Row(("run", "strength-rate", "--out", "{tmp}/xdmf-link", "--quiet", "--overwrite"), "fields.xdmf is not a"),
    Row(("run", "strength-rate", "--out", "{tmp}/backend-link", "--quiet"), "backend is not a symbolic link"),
    Row(("run", "strength-rate", "--out", "{tmp}/h5-folder", "--quiet", "--overwrite"), "results.h5 is a regular file"),
    Row(("run", "strength-rate", "--out", "{tmp}/backend-file", "--quiet"), "backend is a folder"),
]

#: Sizes that cannot run: refused at once with the estimate and the key to change.
SIZES = [
    Row(run("strength-rate", "--set", "mesh.nx=1000000000"), "fits in memory"),
    Row(run("spall", "--set", "mesh.columns.target=100000000000"), "fits in memory"),
    Row(run("ravi-chandar-knauss", "--set", "mesh.width=1e5", "--set", "mesh.height=1e5"), "fits in memory"),
    Row(run("spall", "--set", "time.dt_max=1e-18"), "numerics.max_hours"),
    Row(run("pulse-threshold", "--set", "study.resolution=1000000000"), "numerics.max_hours"),
    Row(run("smart1-crater", "--set", "time.end=1e3"), "fits in memory"),
    Row(run("pmma-crack-speed", "--set", "time.end=1e3"), "numerics.max_hours"),
    Row(("bench", "--sizes", "1e30", "--out", "{out}/bench.json"), "fits in memory"),
    Row(("sweep", "spall", "--vary", "mesh.columns.target=" + ",".join(str(v) for v in range(1, 1001)),
         "--vary", "mesh.columns.flyer=" + ",".join(str(v) for v in range(1, 1001)), "--out", "{out}"), "points"),
]

#: Nonsense that used to be accepted in silence.
SILENT = [
    Row(run("{tmp}/unknown-table.toml"), "unknown table"),
    Row(run("{tmp}/unknown-key.toml"), "study.bogus"),
    Row(run("{tmp}/wrong-type.toml"), "study.rate"),
    Row(run("strength-rate", "--set", "output.fields=['bogus']"), "output.fields entry 'bogus'"),
    Row(run("strength-rate", "--set", "output.fields=3"), "output.fields"),
    Row(run("strength-rate", "--set", "study.rate=1e12\n[evil]\nx = 1"), "one TOML value"),
    Row(run("strength-rate", "--set", "mesh.nx=2.5"), "mesh.nx"),
    Row(run("strength-rate", "--set", "mesh.nx=true"), "mesh.nx"),
    Row(run("strength-rate", "--backend", "freefem", "--option", "block_substeps=1.5"), "block_substeps"),
    Row(run("strength-rate", "--backend", "freefem", "--option", "block_substeps=true"), "block_substeps"),
    Row(run("strength-rate", "--backend", "freefem", "--option", "executable=''"), "executable"),
    Row(run("strength-rate", "--backend", "getdp", "--option", "timeout=nan"), "timeout"),
    Row(run("strength-rate", "--option", "skip_dormant=1"), "skip_dormant"),
    Row(run("strength-rate", "--option", "x=1\n[y]"), "one TOML value"),
    Row(run("strength-rate", "--backend", "no-such-backend"), "unknown backend"),
]

ALL = (_rows("non-finite", NON_FINITE) + _rows("malformed", MALFORMED) + _rows("output", OUTPUT_PATHS)
       + _rows("size", SIZES) + _rows("silent", SILENT))

#: What the case files and folders of the table hold.
FILES = {
    "nan.toml": b'extends = "strength-rate"\n[study]\nrate = nan\n',
    "binary.toml": b"\xff\xfe[case\x00\x01",
    "nul.toml": b'[case]\nmodel = "ravi-chandar-knauss"\x00\n',
    "case-string.toml": b'case = "x"\n',
    "case-array.toml": b'[[case]]\nmodel = "ravi-chandar-knauss"\n',
    "model-list.toml": b'[case]\nmodel = ["ravi-chandar-knauss"]\n',
    "no-model.toml": b"[load]\npressure = 1e6\n",
    "deep.toml": b"a = " + b"[" * 50000 + b"]" * 50000 + b"\n",
    "bad-toml.toml": b"[case\nmodel = \n",
    "unknown-model.toml": b'[case]\nmodel = "no-such-model"\n',
    "unknown-table.toml": b'extends = "ravi-chandar-knauss"\n[lode]\npressure = 1e6\n',
    # A problem of one's own on a mesh file that is damaged or missing (relative to the case file).
    **{f"on-{name}.toml": b'[case]\nmodel = "problem"\n[mesh]\nfile = "' + name.encode() + b'.msh"\n'
       b'[materials.sheet]\nname = "homalite-100"\n[time]\nend = 1e-6\n'
       for name in ("garbage", "truncated", "missing")},
    "unknown-key.toml": b'extends = "strength-rate"\n[study]\nrate = 1e12\nbogus = 1\n',
    "wrong-type.toml": b'extends = "strength-rate"\n[study]\nrate = "fast"\n',
    "garbage.msh": bytes(range(256)) * 40,
    "truncated.msh": b"$MeshFormat\n4.1 0 8\n$EndMeshFormat\n$Nodes\n1 20 1 20\n2 1 0 20\n1\n2\n",
    "a-file": b"not a folder\n",
    "victim.h5": b"precious data that must survive\n",
}


@pytest.fixture
def sandbox(tmp_path):
    """The table's files, the folders of the wrong kind, and a victim outside every output folder."""
    for name, data in FILES.items():
        (tmp_path / name).write_bytes(data)
    for name, entry, target in (("h5-link", "results.h5", "victim.h5"), ("xdmf-link", "fields.xdmf", "victim.h5"),
                                ("backend-link", "backend", "elsewhere")):
        (tmp_path / name).mkdir()
        (tmp_path / name / entry).symlink_to(tmp_path / target)
    (tmp_path / "elsewhere").mkdir()
    (tmp_path / "h5-folder" / "results.h5").mkdir(parents=True)
    (tmp_path / "backend-file").mkdir()
    (tmp_path / "backend-file" / "backend").write_text("a file\n")
    return tmp_path


def _tree(root: Path) -> dict:
    """Every entry under ``root`` (links not followed) with its size and modification time."""
    found = {}
    for path in sorted(root.rglob("*")):
        info = path.lstat()
        found[str(path.relative_to(root))] = (info.st_mode, info.st_size, info.st_mtime_ns)
    return found


@pytest.mark.parametrize("row", ALL)
def test_bad_input_gets_a_clear_error(row, sandbox, monkeypatch):
    monkeypatch.chdir(sandbox)
    out = sandbox / "out"
    args = [a.replace("{tmp}", str(sandbox)).replace("{out}", str(out)) for a in row.args]
    before = _tree(sandbox)
    result = CliRunner().invoke(main, args)
    # A clear error: exit status 1 through click (2: click's own usage error), with no
    # traceback, and the field named.
    assert result.exit_code in (1, 2), result.output
    assert isinstance(result.exception, SystemExit), repr(result.exception)
    assert "Traceback" not in result.output and "internal error" not in result.output, result.output
    assert row.expect in result.output, result.output
    # Nothing outside the output folder changed (a refused run may leave its folder or lock).
    after = _tree(sandbox)
    outside = {k: v for k, v in after.items() if not k.startswith("out")}
    assert outside == {k: v for k, v in before.items() if not k.startswith("out")}
    assert (sandbox / "victim.h5").read_bytes() == FILES["victim.h5"]


def test_scheduler_without_dask_names_the_extra(sandbox, monkeypatch):
    # dask is part of the test extra; a user without it must be told which extra brings it.
    monkeypatch.setitem(sys.modules, "dask.distributed", None)
    result = CliRunner().invoke(main, ["sweep", "spall", "--vary", "loads.flyer.value=[40.0, 0.0],[70.0, 0.0]", "--out",
                                       str(sandbox / "sweep"), "--scheduler", "tcp://127.0.0.1:1"])
    assert result.exit_code == 1 and isinstance(result.exception, SystemExit), result.output
    assert "icrit[distributed]" in result.output
    assert not (sandbox / "sweep").exists()


def test_debug_shows_the_traceback(sandbox):
    result = CliRunner().invoke(main, ["--debug", "run", "strength-rate", "--set", "study.rate=nan",
                                       "--out", str(sandbox / "o")])
    assert result.exit_code == 1 and not isinstance(result.exception, SystemExit)
    assert "study.rate" in str(result.exception)


# ------------------------------------------------------------------ processes
def _icrit():
    # The installed console script: ``python -c`` would import icrit from the working folder
    # first, which in a checkout is the source tree, not the installed package.
    return [str(Path(sys.executable).parent / "icrit")]


def _long_run(out: Path) -> subprocess.Popen:
    """A run of a minute or more (interrupted by the tests), with results on disk within seconds."""
    proc = subprocess.Popen([*_icrit(), "run", "strength-rate", "--out", str(out), "--quiet",
                             "--set", "study.rate=1e9", "--set", "study.resolution=20000",
                             "--set", "numerics.max_hours=1000"],
                            cwd=out.parent, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    deadline = time.time() + 60
    while not (out / "results.h5").exists() and time.time() < deadline and proc.poll() is None:
        time.sleep(0.1)
    assert (out / "results.h5").exists(), proc.communicate()
    return proc


def test_sigterm_ends_a_run_as_ctrl_c_does(tmp_path):
    out = tmp_path / "run"
    proc = _long_run(out)
    time.sleep(0.5)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 128 + signal.SIGTERM, err      # as a shell reports a signal's end
    assert "interrupted" in err
    with h5py.File(out / "results.h5", "r") as f:
        assert f.attrs["status"] == "interrupted" and not bool(f.attrs["complete"])


def test_second_writer_is_refused_with_the_holders_pid(tmp_path):
    out = tmp_path / "run"
    first = _long_run(out)
    try:
        result = CliRunner().invoke(main, ["run", "strength-rate", "--out", str(out), "--overwrite", "--quiet"])
        assert result.exit_code == 1 and isinstance(result.exception, SystemExit), result.output
        assert f"PID {first.pid}" in result.output
    finally:
        first.send_signal(signal.SIGINT)
        _, first_err = first.communicate(timeout=60)
    # The first run's file was not touched by the refused one.
    with h5py.File(out / "results.h5", "r") as f:
        assert f.attrs["status"] == "interrupted" and len(f["time"]) > 0, (first.returncode, first_err[-2000:])
    # Once the holder is gone the folder is free again (the kernel dropped its lock).
    result = CliRunner().invoke(main, ["run", "strength-rate", "--out", str(out), "--overwrite", "--quiet",
                                       "--set", "mesh.nx=2"])
    assert result.exit_code == 0, result.output


def test_lock_of_a_killed_run_is_released(tmp_path):
    out = tmp_path / "run"
    proc = _long_run(out)
    os.kill(proc.pid, signal.SIGKILL)
    proc.communicate(timeout=60)
    result = CliRunner().invoke(main, ["run", "strength-rate", "--out", str(out), "--overwrite", "--quiet",
                                       "--set", "mesh.nx=2"])
    assert result.exit_code == 0, result.output


def test_read_only_install_gets_a_numba_cache_folder(monkeypatch, tmp_path):
    # A read-only install (and no writable ~/.cache): numba's decorators would fail at import
    # ("no locator available"); icrit points numba at a private folder under the temp dir.
    import icrit

    # A private copy of the environment: the folder set here must not reach later tests' child
    # processes (their numba would compile every kernel again into an empty cache).
    monkeypatch.setattr(os, "environ", {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"})
    monkeypatch.setattr(os, "access", lambda path, mode: str(path).startswith(str(tmp_path)))
    monkeypatch.setattr("tempfile.gettempdir", lambda: str(tmp_path))
    icrit._numba_cache_folder()
    folder = os.environ["NUMBA_CACHE_DIR"]
    assert folder.startswith(str(tmp_path)) and os.path.isdir(folder)
    # A user's own choice is kept.
    os.environ["NUMBA_CACHE_DIR"] = "/somewhere/else"
    icrit._numba_cache_folder()
    assert os.environ["NUMBA_CACHE_DIR"] == "/somewhere/else"


@pytest.mark.parametrize("option", ["block_substeps=1.5", "no_such_option=1"])
def test_bad_backend_option_leaves_no_folder_behind(tmp_path, option):
    # Options are checked before the output folder is made (not only when the backend is built).
    out = tmp_path / "never"
    result = CliRunner().invoke(main, ["run", "strength-rate", "--backend", "freefem", "--option", option,
                                       "--out", str(out), "--quiet"])
    assert result.exit_code == 1 and isinstance(result.exception, SystemExit), result.output
    assert option.split("=")[0] in result.output
    assert not out.exists()
