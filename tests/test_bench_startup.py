"""The start-up clock of a run and ``icrit bench startup``."""

from __future__ import annotations

import json
import subprocess
import sys
import time

from click.testing import CliRunner

from icrit.cli import main
from icrit.tools.bench_startup import run_startup_benchmark


def test_process_age_counts_from_the_process_start():
    # A child that sleeps 0.3 s before it imports icrit: its age then is at least the sleep
    # (less one 10 ms clock tick of /proc's start time) and at most what the parent saw pass.
    code = ("import time; time.sleep(0.3)\n"
            "from icrit.run.clock import process_age_s, ORIGIN\n"
            "print(process_age_s(), ORIGIN)")
    t0 = time.perf_counter()
    done = subprocess.run([sys.executable, "-P", "-c", code], capture_output=True, text=True, check=True)
    outside = time.perf_counter() - t0
    age_text, origin = done.stdout.split(maxsplit=1)
    age = float(age_text)
    if origin.strip() == "process start":
        assert 0.3 - 0.011 <= age <= outside + 0.011, (age, outside)
    else:                                   # counted from the import: the sleep is before it
        assert 0.0 <= age <= outside


def test_startup_benchmark_reads_each_run_s_own_clock(tmp_path):
    out = tmp_path / "startup.json"
    report = run_startup_benchmark(["strength-rate"], repeats=1, overrides=["mesh.nx=2"], out=out, launches=1)
    assert json.loads(out.read_text()) == report
    row = report["cases"]["strength-rate"]
    assert len(row["runs"]) == 2            # the warm-up and one warm run
    for run in row["runs"]:
        # The three parts are the run's own clocks (summary) and the rest of the process: each is
        # positive and start-up plus run never exceed the process's wall time, measured outside it.
        assert run["startup_s"] > 0 and run["run_s"] > 0 and run["finish_s"] >= 0
        assert run["startup_s"] + run["run_s"] <= run["process_s"]
    assert row["startup_s_least"] <= row["startup_s_median"]
    # Importing icrit's commands takes longer than starting the interpreter alone.
    assert report["import_cli_s"] > report["interpreter_s"] > 0


def test_startup_benchmark_refuses_an_unknown_case_before_any_run(tmp_path):
    out = tmp_path / "startup.json"
    result = CliRunner().invoke(main, ["bench", "startup", "--cases", "strength-rate,no-such-case",
                                       "--out", str(out)])
    assert result.exit_code == 1 and "no-such-case" in result.output and "strength-rate" in result.output
    assert not out.exists()
    result = CliRunner().invoke(main, ["bench", "startup", "--repeats", "0", "--out", str(out)])
    assert result.exit_code == 1 and "--repeats" in result.output


def test_a_second_process_loads_the_stepping_kernel_from_numba_s_cache(tmp_path):
    # The start-up figure assumes a warm cache: the compiled stepping kernel must come back from
    # numba's disk cache in a new process (wherever the install put it, or the fallback folder
    # of a read-only one), not be compiled again.
    code = (
        "import tempfile, pathlib, numpy as np\n"
        "from icrit.model.loads import InitialVelocity\n"
        "from icrit.model.materials import get_material\n"
        "from icrit.model.mesh import rectangle\n"
        "from icrit.model.problem import Problem\n"
        "from icrit.run.backend import get_backend\n"
        "import icrit.adapters._numpy_kernel as kernels\n"
        "m = get_material('homalite-100')\n"
        "p = Problem(rectangle(4 * m.d, 4 * m.d, 4, 4), (m,), 'plane_strain',\n"
        "            (InitialVelocity(lambda x: np.column_stack([x[:, 1], 0 * x[:, 0]])),))\n"
        "with tempfile.TemporaryDirectory() as w:\n"
        "    b = get_backend('numpy')(p, pathlib.Path(w)); b.start(0.5 * b.critical_dt()); b.advance(2)\n"
        "s = kernels.SERIAL_SUBSTEPS.stats\n"
        "print(sum(s.cache_hits.values()), sum(s.cache_misses.values()), s.cache_path)\n")
    runs = [subprocess.run([sys.executable, "-P", "-c", code], capture_output=True, text=True, check=True)
            for _ in range(2)]
    hits, misses, path = runs[1].stdout.split(maxsplit=2)
    assert int(hits) >= 1 and int(misses) == 0, (runs[0].stdout, runs[1].stdout, path)
