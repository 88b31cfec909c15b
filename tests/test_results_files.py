"""Bad results files: ``icrit show``, ``report`` and ``render`` name the problem, never a traceback.

Every entry of :data:`BAD_FILES` spoils a run folder in one way (a file that is not HDF5 at
all, an HDF5 file that is not ours, one of ours that breaks the documented layout, a path
that is not a readable regular file) and says which words the error must contain. Each is
driven through the command line, as a user would meet it. Valid files, complete or partial
(interrupted, or left "running" by a killed process), must still be shown and reported.
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import h5py
import numpy as np
import pytest
from click.testing import CliRunner

from icrit.cli import main
from icrit.model.case import load_case
from icrit.model.materials import get_material
from icrit.model.mesh import rectangle
from icrit.results.files import ResultsWriter
from icrit.tools.run import run_case

COMMANDS = ("show", "report", "render")


def write_base(folder: Path, status: str = "complete") -> Path:
    """A small valid results file: 3 records, 1 event, a mesh and one displacement snapshot."""
    with ResultsWriter(folder, case="unit", case_hash="", backend="numpy", parameters={"t_end": 1e-6},
                       materials=[get_material("homalite-100")], analysis="plane_strain") as w:
        w.set_attr("summary", {"fracture_time": 1.5e-7})
        w.write_mesh(rectangle(1.0, 1.0, 2, 2))
        for i in range(3):
            w.append(time=i * 1e-7, step=i, energy={"kinetic": 0.0, "strain": 0.0, "external": 0.0},
                     series={"crack/length": 1e-3 * i})
        w.add_event(time=1.5e-7, step=2, x=0.5, y=0.0, direction="y", kind="release")
        w.snapshot(2e-7, {"displacement": np.zeros((9, 2))})
        if status != "complete":
            w.close(status)
    return folder / "results.h5"


def invoke(command: str, folder: Path, tmp_path: Path):
    args = [command, str(folder)]
    if command == "report":
        args += ["--out", str(tmp_path / "report")]
    if command == "render":
        args += ["--out", str(tmp_path / "picture.png"), "--size", "64x64"]
    return CliRunner().invoke(main, args)


def assert_clean_failure(result, *words):
    """Exit code != 0, no traceback (only click's SystemExit), and every word in the message."""
    assert result.exception is None or isinstance(result.exception, SystemExit), (
        f"traceback: {type(result.exception).__name__}: {result.exception}")
    assert result.exit_code != 0, result.output
    assert "Traceback" not in result.output
    for word in words:
        assert word in result.output, f"{word!r} not in {result.output!r}"


# --------------------------------------------------------------------------- the table
def _edit(change):
    """A case that writes the valid base file and then changes it in place with h5py."""
    def make(folder, tmp_path):
        path = write_base(folder)
        with h5py.File(path, "r+") as f:
            change(f)
    return make


def _replace(name, data, **attrs):
    def change(f):
        del f[name]
        f[name] = data
        for key, value in attrs.items():
            f[name].attrs[key] = value
    return change


def _set_attr(key, value, target="/"):
    def change(f):
        f[target].attrs[key] = value
    return change


def _delete(name, attr=None):
    def change(f):
        if attr is None:
            del f[name]
        else:
            del f[name].attrs[attr]
    return change


def _resize(name, n):
    return lambda f: f[name].resize(n, axis=0)


def _no_file(folder, tmp_path):
    folder.mkdir()


def _bytes(content):
    def make(folder, tmp_path):
        folder.mkdir()
        (folder / "results.h5").write_bytes(content)
    return make


def _truncated(folder, tmp_path):
    path = write_base(folder)
    data = path.read_bytes()
    path.write_bytes(data[:len(data) // 2])


def _foreign(folder, tmp_path):
    folder.mkdir()
    with h5py.File(folder / "results.h5", "w") as f:
        f["temperature"] = np.arange(5.0)
        f.attrs["instrument"] = "thermometer"


def _directory(folder, tmp_path):
    (folder / "results.h5").mkdir(parents=True)


def _symlink_to(target_of):
    def make(folder, tmp_path):
        folder.mkdir()
        (folder / "results.h5").symlink_to(target_of(tmp_path))
    return make


def _text_file(tmp_path):
    (tmp_path / "elsewhere").mkdir(exist_ok=True)
    target = tmp_path / "elsewhere" / "notes.txt"
    target.write_text("not a results file\n")
    return target


def _fifo(folder, tmp_path):
    folder.mkdir()
    os.mkfifo(folder / "results.h5")


def _time_group(f):
    del f["time"]
    f.create_group("time")


#: id -> (how to make the bad folder, words the error must contain[, the commands that must notice]).
BAD_FILES = {
    "no results.h5": (_no_file, ["holds no results.h5"]),
    "zero-length": (_bytes(b""), ["results.h5", "empty"]),
    "random bytes": (_bytes(np.random.default_rng(1).bytes(4096)), ["results.h5", "not an HDF5 file"]),
    "text": (_bytes(b"time,energy\n0,1\n"), ["results.h5", "not an HDF5 file"]),
    "truncated": (_truncated, ["results.h5", "truncated"]),
    "foreign HDF5": (_foreign, ["results.h5", "has no dataset 'time'", "not an icrit results file"]),
    "a directory": (_directory, ["results.h5", "is a directory"]),
    "broken symlink": (_symlink_to(lambda tmp: tmp / "nowhere" / "results.h5"), ["results.h5", "broken symlink"]),
    "symlink to a text file": (_symlink_to(_text_file), ["results.h5", "notes.txt", "not an HDF5 file"]),
    "symlink to a directory": (_symlink_to(lambda tmp: tmp), ["results.h5", "directory"]),
    "symlink to a device": (_symlink_to(lambda tmp: Path(os.devnull)), ["results.h5", "not a regular file"]),
    "a FIFO": (_fifo, ["results.h5", "not a regular file"]),
    "missing time": (_edit(_delete("time")), ["results.h5", "has no dataset 'time'"]),
    "time is a group": (_edit(_time_group), ["results.h5", "time", "a group"]),
    "missing step": (_edit(_delete("step")), ["results.h5", "has no dataset 'step'"]),
    "missing energy": (_edit(_delete("energy/kinetic")), ["results.h5", "has no dataset 'energy/kinetic'"]),
    "time 2-D": (_edit(_replace("time", np.zeros((3, 2)), axis="time")), ["results.h5", "time", "shape (3, 2)"]),
    "time of strings": (_edit(_replace("time", np.array([b"a", b"b", b"c"]), axis="time")),
                        ["results.h5", "time", "dtype"]),
    "step of floats": (_edit(_replace("step", np.array([0.0, 1.0, 2.0]), axis="time")),
                       ["results.h5", "step", "dtype float64"]),
    "energy too short": (_edit(_resize("energy/kinetic", 2)),
                         ["results.h5", "energy/kinetic has 2 values, time has 3"]),
    "series too long": (_edit(_resize("crack/length", 5)), ["results.h5", "crack/length has 5 values, time has 3"]),
    "series of strings": (_edit(_replace("crack/length", np.array([b"a", b"b", b"c"]), axis="time")),
                          ["results.h5", "crack/length", "dtype"]),
    "missing event column": (_edit(_delete("events/kind")), ["results.h5", "events/kind"]),
    "event kind numeric": (_edit(_replace("events/kind", np.array([1.0]))), ["results.h5", "events/kind", "strings"]),
    "events ragged": (_edit(_resize("events/x", 0)), ["results.h5", "events/x has 0 values, events/time has 1"]),
    "summary not JSON": (_edit(_set_attr("summary", "{fracture_time: 1")),
                         ["results.h5", "attribute 'summary'", "not valid JSON"]),
    "summary not an object": (_edit(_set_attr("summary", "[1, 2]")),
                              ["results.h5", "attribute 'summary'", "a JSON object"]),
    "summary not text": (_edit(_set_attr("summary", np.arange(3))), ["results.h5", "attribute 'summary'"]),
    "parameters not JSON": (_edit(_set_attr("parameters", "t_end = 1e-6")),
                            ["results.h5", "attribute 'parameters'", "not valid JSON"]),
    "parameters not an object": (_edit(_set_attr("parameters", "3.5")),
                                 ["results.h5", "attribute 'parameters'", "a JSON object"]),
    "newer layout": (_edit(_set_attr("layout", 99)), ["results.h5", "layout 99"]),
    "unknown analysis": (_edit(_set_attr("analysis", "plane_wobble")), ["results.h5", "analysis", "plane_wobble"]),
    "material constant missing": (_edit(_delete("material/homalite-100", attr="E")),
                                  ["results.h5", "material/homalite-100", "E"]),
    "material constant nonsense": (_edit(_set_attr("nu", 0.7, target="material/homalite-100")),
                                   ["results.h5", "material/homalite-100", "nu"]),
    "mesh without cell_type": (_edit(_delete("fields/mesh/cells", attr="cell_type")),
                               ["results.h5", "fields/mesh/cells", "cell_type"]),
    "mesh points 3-D": (_edit(_replace("fields/mesh/points", np.zeros((9, 3)))),
                        ["results.h5", "fields/mesh/points", "shape (9, 3)"]),
    # Caught where the mesh is read anyway (the check reads no arrays that may be large).
    "cells out of range": (_edit(_replace("fields/mesh/cells", np.full((4, 4), 50, dtype=np.int64), cell_type="quad")),
                           ["results.h5", "fields/mesh/cells", "node 50"]),
    "field of the wrong size": (_edit(_replace("fields/displacement", np.zeros((1, 5, 2)), center="node")),
                                ["results.h5", "fields/displacement", "5"]),
}


@pytest.mark.parametrize("case, command", [(case, command) for case, entry in BAD_FILES.items()
                                           for command in (entry[2] if len(entry) > 2 else COMMANDS)])
def test_bad_results_file_is_named_without_a_traceback(tmp_path, case, command):
    make, words = BAD_FILES[case][:2]
    folder = tmp_path / "runs" / "x"
    folder.parent.mkdir(parents=True, exist_ok=True)
    make(folder, tmp_path)
    assert_clean_failure(invoke(command, folder, tmp_path), *words)


@pytest.mark.parametrize("command", COMMANDS)
def test_unreadable_results_file(tmp_path, command, monkeypatch):
    path = write_base(tmp_path / "x")
    path.chmod(0)
    if os.geteuid() == 0:
        # root reads any file regardless of its mode: make the open fail as HDF5 fails it for others.
        real_open = h5py.File

        def refuse(name, *args, **kwargs):
            if Path(str(name)).resolve() == path.resolve():
                raise PermissionError(13, "Unable to synchronously open file (Permission denied)", str(name))
            return real_open(name, *args, **kwargs)

        monkeypatch.setattr(h5py, "File", refuse)
    try:
        assert_clean_failure(invoke(command, tmp_path / "x", tmp_path), "results.h5", "permission denied")
    finally:
        path.chmod(0o644)


def test_report_of_several_runs_names_the_bad_one(tmp_path):
    write_base(tmp_path / "good")
    _bytes(b"garbage")(tmp_path / "bad", tmp_path)
    result = CliRunner().invoke(main, ["report", str(tmp_path / "good"), str(tmp_path / "bad"),
                                       "--out", str(tmp_path / "report")])
    assert_clean_failure(result, str(tmp_path / "bad" / "results.h5"), "not an HDF5 file")


@pytest.mark.parametrize("offset", [0.1, 0.3, 0.5, 0.7, 0.9])
def test_damaged_bytes_never_give_a_traceback(tmp_path, offset):
    # Zeros written over part of a valid file: the damage may hit metadata (an error) or data
    # only (the file still reads, with wrong numbers); either way no traceback.
    path = write_base(tmp_path / "x")
    data = bytearray(path.read_bytes())
    start = int(offset * len(data))
    data[start:start + 512] = bytes(min(512, len(data) - start))
    path.write_bytes(bytes(data))
    for command in COMMANDS:
        result = invoke(command, tmp_path / "x", tmp_path)
        assert result.exception is None or isinstance(result.exception, SystemExit), (
            f"{command}: traceback: {type(result.exception).__name__}: {result.exception}")
        assert "Traceback" not in result.output


# --------------------------------------------------------------------------- valid files
@pytest.fixture(scope="module")
def real_run(tmp_path_factory):
    """A tiny complete run of a built-in case."""
    out = tmp_path_factory.mktemp("real") / "sr"
    run_case(load_case("strength-rate", ["mesh.nx=2"]), out, progress=False)
    return out


def test_complete_run_is_shown_and_reported(real_run, tmp_path):
    shown = invoke("show", real_run, tmp_path)
    assert shown.exit_code == 0, shown.output
    assert "strength-rate" in shown.output and "complete" in shown.output and "incomplete" not in shown.output
    reported = invoke("report", real_run, tmp_path)
    assert reported.exit_code == 0, reported.output
    assert (tmp_path / "report" / "report.html").is_file()


def test_interrupted_real_run_is_shown_and_reported_with_its_status(real_run, tmp_path):
    folder = tmp_path / "partial"
    shutil.copytree(real_run, folder)
    with h5py.File(folder / "results.h5", "r+") as f:
        f.attrs["complete"] = False
        f.attrs["status"] = "interrupted"
    shown = invoke("show", folder, tmp_path)
    assert shown.exit_code == 0, shown.output
    assert "interrupted" in shown.output and "incomplete" in shown.output
    reported = invoke("report", folder, tmp_path)
    assert reported.exit_code == 0, reported.output
    assert "interrupted" in reported.output


def test_interrupted_file_is_shown_reported_and_rendered(tmp_path):
    write_base(tmp_path / "x", status="interrupted")
    shown = invoke("show", tmp_path / "x", tmp_path)
    assert shown.exit_code == 0, shown.output
    assert "interrupted" in shown.output and "incomplete" in shown.output and "3 records" in shown.output
    reported = invoke("report", tmp_path / "x", tmp_path)
    assert reported.exit_code == 0, reported.output
    rendered = invoke("render", tmp_path / "x", tmp_path)
    assert rendered.exit_code == 0, rendered.output
    assert (tmp_path / "picture.png").is_file()


def test_killed_run_with_ragged_columns_is_shown(tmp_path):
    # A process killed between the resizes of one batch leaves columns of unequal length and
    # status "running": a valid partial result, read up to the rows every column holds.
    path = write_base(tmp_path / "x")
    with h5py.File(path, "r+") as f:
        f.attrs["complete"] = False
        f.attrs["status"] = "running"
        f.attrs["finished"] = ""
        f["time"].resize(5, axis=0)
        f["events/time"].resize(2, axis=0)
    shown = invoke("show", tmp_path / "x", tmp_path)
    assert shown.exit_code == 0, shown.output
    assert "running" in shown.output and "incomplete" in shown.output and "3 records" in shown.output
    reported = invoke("report", tmp_path / "x", tmp_path)
    assert reported.exit_code == 0, reported.output


def test_symlink_to_a_valid_file_elsewhere_is_read(tmp_path):
    # A results file moved elsewhere and linked back is still the run's results.
    target = write_base(tmp_path / "storage")
    (tmp_path / "x").mkdir()
    (tmp_path / "x" / "results.h5").symlink_to(target)
    shown = invoke("show", tmp_path / "x", tmp_path)
    assert shown.exit_code == 0, shown.output
    assert "case unit" in shown.output
