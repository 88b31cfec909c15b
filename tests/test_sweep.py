"""``icrit sweep``: the grid, the local pool, a Dask cluster, resumption, the table and the plot.

The physics check of each point is the linear-ramp closed form of criterion (5) (derived in
tests/test_cases.py): t* = sqrt(2σcτ/σ̇) when σ̇ >= 2σc/τ, else σc/σ̇ + τ/2.
"""

from __future__ import annotations

import csv
import json
import math

import h5py
import pytest
from click.testing import CliRunner

from icrit.cli import main
from icrit.errors import InputError, UnknownNameError
from icrit.model.materials import get_material
from icrit.tools.sweep import default_figure, grid_points, parse_vary, plan_sweep, point_name, run_sweep

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def ramp_time(rate, sigma_c, tau):
    t_short = math.sqrt(2 * sigma_c * tau / rate)
    return t_short if t_short <= tau else sigma_c / rate + tau / 2


def invoke(*args):
    return CliRunner().invoke(main, [str(a) for a in args], catch_exceptions=False)


def png_size(path):
    data = path.read_bytes()
    assert data[:8] == PNG_SIGNATURE
    return int.from_bytes(data[16:20], "big"), int.from_bytes(data[20:24], "big")


def check_ramp_rows(rows):
    m = get_material("homalite-100")
    for row in rows:
        assert row["status"] == "complete"
        exact = ramp_time(row["study.rate"], m.sigma_c, m.tau)
        # 1 %: the accuracy asked of the fracture time (the homogeneous ramp is exact, see test_cases).
        assert row["fracture_time"] == pytest.approx(exact, rel=1e-2)


# ----------------------------------------------------------------- the grid
def test_grid_is_the_cartesian_product_in_order():
    grid = parse_vary(["study.rate=1e12,2e12,3e12", "mesh.cell=quad,'tri'"])
    points = grid_points(grid)
    assert len(points) == 6
    assert points[0] == {"study.rate": 1e12, "mesh.cell": "quad"}
    assert points[1] == {"study.rate": 1e12, "mesh.cell": "tri"}          # last key fastest
    names = [point_name(p) for p in points]
    assert len(set(names)) == 6
    assert all(set(n) <= set("abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789._=+-") for n in names)


def test_bad_values_are_refused_before_anything_runs(tmp_path):
    with pytest.raises(UnknownNameError, match="study.rate"):
        plan_sweep("strength-rate", parse_vary(["study.nope=1,2"]), tmp_path / "s")
    with pytest.raises(InputError, match="mesh.nx"):
        plan_sweep("strength-rate", parse_vary(["mesh.nx=2,'many'"]), tmp_path / "s")
    result = CliRunner().invoke(main, ["sweep", "strength-rate", "--vary", "study.nope=1", "--out",
                                       str(tmp_path / "s")])
    assert result.exit_code != 0 and "study.rate" in result.output
    assert not (tmp_path / "s").exists()                               # nothing written


# ----------------------------------------------------------------- local pool + resumption
@pytest.mark.long      # ~6 s; the crack-speed study's test runs run_sweep's pool and its resume in the default run
def test_pool_sweep_table_plot_and_resume(tmp_path):
    out = tmp_path / "sweep"
    args = ("sweep", "strength-rate", "--vary", "study.rate=1e12,1e13", "--vary", "mesh.cell=quad,tri",
            "--set", "mesh.nx=2", "--out", out, "--workers", 2, "--quiet")
    first = invoke(*args)
    assert first.exit_code == 0, first.output
    assert "4 points: 4 run, 0 reused, 0 failed" in first.output
    folders = sorted(p for p in out.iterdir() if p.is_dir())
    assert len(folders) == 4
    for folder in folders:
        with h5py.File(folder / "results.h5", "r") as f:
            assert bool(f.attrs["complete"])
    rows = json.loads((out / "sweep.json").read_text())["points"]
    assert [(r["study.rate"], r["mesh.cell"]) for r in rows] == [(1e12, "quad"), (1e12, "tri"),
                                                                 (1e13, "quad"), (1e13, "tri")]
    check_ramp_rows(rows)
    with open(out / "sweep.csv") as f:
        table = list(csv.DictReader(f))
    assert len(table) == 4 and list(table[0])[:4] == ["point", "study.rate", "mesh.cell", "status"]
    assert float(table[2]["fracture_time"]) == pytest.approx(rows[2]["fracture_time"], rel=1e-12)
    assert png_size(out / "sweep.png") == (640, 440)                 # 6.4 x 4.4 in at 100 dpi

    # Second invocation: everything is complete with the same case hash, nothing runs again.
    stamps = {p.name: (p / "results.h5").stat().st_mtime_ns for p in folders}
    again = invoke(*args)
    assert again.exit_code == 0 and "0 run, 4 reused" in again.output
    assert {p.name: (p / "results.h5").stat().st_mtime_ns for p in folders} == stamps

    # An incomplete point (as a crash leaves it) is run again, and only that one.
    broken = folders[1]
    with h5py.File(broken / "results.h5", "r+") as f:
        f.attrs["complete"] = False
    third = invoke(*args, "--plot-y", "dynamic_strength")
    assert third.exit_code == 0 and "1 run, 3 reused" in third.output
    assert (broken / "results.h5").stat().st_mtime_ns != stamps[broken.name]
    assert all((p / "results.h5").stat().st_mtime_ns == stamps[p.name] for p in folders if p != broken)
    check_ramp_rows(json.loads((out / "sweep.json").read_text())["points"])


# ----------------------------------------------------------------- Dask
def test_dask_local_cluster(tmp_path):
    distributed = pytest.importorskip("dask.distributed")
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=False,
                                  dashboard_address=None) as cluster:
        report = run_sweep("strength-rate", parse_vary(["study.rate=1e11,1e12,1e13"]), tmp_path / "dask",
                           sets=["mesh.nx=2"], scheduler=cluster.scheduler_address, progress=False)
    assert sorted(report.ran) == sorted(p.name for p in report.points) and not report.failed
    check_ramp_rows(report.rows)
    assert default_figure(report.rows) == "fracture_time"
    assert (tmp_path / "dask" / "sweep.png").read_bytes()[:8] == PNG_SIGNATURE


def test_a_failing_point_is_reported_and_the_others_run(tmp_path):
    out = tmp_path / "fail"
    # 8 target cells with 4 flyer cells breaks h_t > 2 h_f: refused when that point's set-up is built.
    result = CliRunner().invoke(main, ["sweep", "spall", "--vary", "mesh.columns.target=8,16", "--set",
                                       "mesh.columns.flyer=4", "--out", str(out), "--workers", "1", "--quiet"])
    assert result.exit_code == 1
    assert "1 run, 0 reused, 1 failed" in result.output
    rows = {r["mesh.columns.target"]: r for r in json.loads((out / "sweep.json").read_text())["points"]}
    assert rows[8]["status"].startswith("failed: InputError: mesh.columns.target")
    assert rows[16]["status"] == "complete" and rows[16]["spalled"] is True
