"""The GetDP backend: restarts equal a straight run, roll-back, run folder, failures."""

from __future__ import annotations

import time

import numpy as np
import pytest
from conftest import require_solver

from icrit.errors import SolverError
from icrit.model.loads import InitialVelocity, Pressure, Step, Symmetry
from icrit.model.materials import Material
from icrit.model.mesh import rectangle
from icrit.model.problem import Problem
from icrit.run.backend import get_backend

MATERIAL = Material("test-pmma", rho=1180.0, E=3.3e9, nu=0.35, sigma_c=72e6, K_IC=1.7e6, tau=1e-6)
H = 1e-3


@pytest.fixture(autouse=True)
def _solver():
    require_solver("getdp")


def problem(cell_type="quad"):
    mesh = rectangle(8 * H, 4 * H, 8, 4, cell_type=cell_type)
    loads = (InitialVelocity(lambda p: np.column_stack([np.sin(p[:, 1] / H), np.zeros(len(p))])),
             Pressure("right", Step(1e6)), Symmetry("bottom", 1))
    return Problem(mesh, (MATERIAL,), "plane_strain", loads)


@pytest.mark.parametrize("cell_type", ["quad", "tri"])
def test_blocks_of_restarts_equal_one_launch(tmp_path, cell_type):
    one = get_backend("getdp")(problem(cell_type), tmp_path / "one")
    two = get_backend("getdp")(problem(cell_type), tmp_path / "two")
    dt = 0.9 * one.critical_dt()
    for backend in (one, two):
        backend.start(dt)
        backend.watch(None, ("xx", "yy"))
    one.advance(12)
    two.advance(5)
    two.advance(7)
    # A restart from the two last solutions written back to the .res continues the same
    # recurrence; only the 17-digit text round trip of the solutions differs.
    u1, u2 = one.nodal_field("displacement"), two.nodal_field("displacement")
    np.testing.assert_allclose(u2, u1, rtol=0, atol=1e-10 * np.abs(u1).max())
    np.testing.assert_allclose(two.element_stress(), one.element_stress(), rtol=0,
                               atol=1e-9 * np.abs(one.element_stress()).max())
    assert one.last_frames.n == 12 and one.last_frames.stress.shape == (12, one.problem.mesh.n_cells, 2)
    # The last frame is the state after the block.
    np.testing.assert_array_equal(one.last_frames.nodal["displacement"][-1], u1)


@pytest.mark.parametrize("cell_type", ["quad", "tri"])
def test_stability_limits_are_the_numpy_backends_after_kills_and_releases(tmp_path, cell_type):
    """The substep comes from the explicit limit of the same mesh (held dofs left out), as the
    numpy backend computes it, also after cells die and a symmetry plane is partly released."""
    from icrit.model.meshing import split_nodes

    # A strip in uniaxial strain (u_y held on every node), its nodes split into couple sets.
    mesh, tie = split_nodes(rectangle(40 * H, H, 40, 1, cell_type=cell_type))
    loads = (InitialVelocity((1.0, 0.0)), Pressure("right", Step(1e6)), Symmetry("top", 1), Symmetry("bottom", 1))
    tied = Problem(mesh, (MATERIAL,), "plane_strain", loads, tie=tie)
    reference = get_backend("numpy")(tied, tmp_path / "numpy")
    backend = get_backend("getdp")(tied, tmp_path / "getdp")

    def limits():
        # The same element matrices and lumped masses: the element bound agrees to eigvalsh's
        # round-off, the tied limit to the two Lanczos estimates' 1e-10 (their start vectors
        # differ: the backends number the sites differently).
        element, tied_limit = reference.critical_dt(released=True), reference.critical_dt()
        assert backend.critical_dt(released=True) == pytest.approx(element, rel=1e-12)
        assert backend.critical_dt() == pytest.approx(tied_limit, rel=1e-9)
        return element, tied_limit

    before = limits()
    # Every copy of the bottom nodes with x <= 5 h: their sites' u_y are free from then on.
    released = mesh.nodes_of("bottom")[mesh.points[mesh.nodes_of("bottom"), 0] <= 5.5 * H]
    for b in (reference, backend):
        b.release_constraint(released, 1)
    freed = limits()
    alive = np.ones(mesh.n_cells, dtype=bool)
    alive[[3, 4]] = False
    for b in (reference, backend):
        b.set_alive(alive)
    killed = limits()
    # Each change moves a limit (the freed u_y the element bound, the kills the tied limit), so
    # both backends are seen to follow the changes, not only to start alike.
    assert freed[0] < 0.99 * before[0] and abs(killed[1] / freed[1] - 1) > 1e-3


def test_checkpoint_restore_and_kill(tmp_path):
    backend = get_backend("getdp")(problem(), tmp_path)
    backend.start(0.9 * backend.critical_dt())
    backend.advance(4)
    saved = backend.checkpoint()
    backend.advance(6)
    first = backend.nodal_field("displacement").copy()
    alive = np.ones(32, dtype=bool)
    alive[[0, 9]] = False
    backend.set_alive(alive)
    backend.advance(3)
    assert np.all(backend.element_stress()[[0, 9]] == 0.0)       # dead cells carry no stress
    backend.restore(saved)
    backend.advance(6)
    np.testing.assert_allclose(backend.nodal_field("displacement"), first, rtol=0, atol=1e-10 * np.abs(first).max())


@pytest.mark.long          # ~6-9 s of GetDP launches; test_script_error_names_the_logs checks the logs fast
def test_run_folder_keeps_script_and_command(tmp_path):
    from icrit.model.case import load_case
    from icrit.results.files import ResultsWriter
    from icrit.run.orchestrator import Orchestrator
    from icrit.setups import build_setup

    # No snapshots: each would end a launch, and the run folder is what this checks.
    case = load_case("strength-rate", ["study.rate=1e14", "output.snapshots=0"])
    setup = build_setup(case)
    summary = Orchestrator(setup, "getdp", tmp_path / "run", store=ResultsWriter, case_name=case.name,
                           case_hash=case.hash, progress=False).run()
    assert summary["relative_error"] < 1e-2
    folder = tmp_path / "run" / "backend" / "getdp"
    script = (folder / "newmark.pro").read_text().splitlines()
    assert script[0].startswith("// Generated by icrit ") and script[2] == f"// case hash: {case.hash}"
    assert "-restart" in (folder / "command.txt").read_text()
    assert "getdp newmark.pro" in (folder / "RERUN.txt").read_text()
    assert (folder / "getdp.stdout.log").exists()


def test_missing_binary(tmp_path):
    with pytest.raises(SolverError, match="not found"):
        get_backend("getdp")(problem(), tmp_path, {"executable": "no-such-getdp"})


def test_script_error_names_the_logs(tmp_path, monkeypatch):
    import icrit.adapters.getdp as module

    monkeypatch.setattr(module, "render", lambda *args, **kwargs: "Group { Omega = Region[1] \n")
    backend = module.GetDPBackend(problem(), tmp_path)
    backend.start(1e-9)
    with pytest.raises(SolverError) as info:
        backend.advance(2)
    assert "getdp-pre.stdout.log" in str(info.value)


def test_hanging_launch_is_killed(tmp_path, monkeypatch):
    import icrit.adapters.getdp as module

    backend = module.GetDPBackend(problem(), tmp_path, {"timeout": 1.0})
    backend.start(1e-9)
    backend.executable = "sleep"
    monkeypatch.setattr(module.GetDPBackend, "_run", _sleeping_run(module.GetDPBackend._run))
    started = time.monotonic()
    with pytest.raises(SolverError, match="within 1 s"):
        backend.advance(2)
    assert time.monotonic() - started < 10.0


def _sleeping_run(original):
    def run(self, args, label):
        from icrit.adapters._external import SolverProcess

        process = SolverProcess(["sleep", "30"], self._folder, label)
        process.wait(self.timeout)
    return run


def _ramp_problem():
    from icrit.model.loads import Ramp

    mesh = rectangle(8 * H, 4 * H, 8, 4)
    loads = (Pressure("right", Ramp(1e13, 40e-9)), Symmetry("bottom", 1))      # 1 MPa after 140 ns
    return Problem(mesh, (MATERIAL,), "plane_strain", loads)


def test_launches_continue_the_three_level_equation(tmp_path):
    """A load changing across launch starts: the restart correction keeps every step's equation."""
    backend = get_backend("getdp")(_ramp_problem(), tmp_path / "blocks")
    straight = get_backend("getdp")(_ramp_problem(), tmp_path / "straight")
    assert backend.reuse_matrix                # one load, no prescribed motion: Update[] path
    dt = 0.9 * backend.critical_dt()
    for b in (backend, straight):
        b.start(dt)
    frames = []
    for n in (3, 4, 5):                         # launch starts inside the ramp
        backend.advance(n)
        frames.append(backend.last_frames.nodal["displacement"].reshape(n, -1))
    straight.advance(12)
    u_blocks = np.concatenate(frames)
    u_straight = straight.last_frames.nodal["displacement"].reshape(12, -1)
    # Without the correction the second and third launches start with (g_m - g_{m-1})/4 of the
    # load pattern too much (measured 2e-2 of |u| on this ramp); with it only the text round
    # trip of the restart solutions differs.
    np.testing.assert_allclose(u_blocks, u_straight, rtol=0, atol=1e-9 * np.abs(u_straight).max())
    # The residual of GetDP's equations, recomputed here from M, K and the averaged load, is
    # zero at the free dofs: the loads, the start and the look-ahead are the ones GetDP solved.
    seq = np.concatenate([np.zeros((1, u_straight.shape[1])), u_straight])
    residual = straight._residuals(seq, 0).reshape(len(seq) - 2, -1)
    free = straight._free_site_dofs()
    scale = np.abs(straight._load_vector(12 * dt)).max()
    assert np.abs(residual[:, free]).max() < 1e-8 * scale


def test_constraint_force_balances_the_load(tmp_path):
    """Quasi-static limit: the symmetry plane carries the pressure resultant on the opposite face."""
    from icrit.model.loads import Ramp

    mesh = rectangle(4 * H, 2 * H, 4, 2)
    rate = 1.25e10                                 # Pa/s: 1 MPa after 80 µs, ~100 transit times of the block
    loads = (Pressure("top", Ramp(rate)), Symmetry("bottom", 1), Symmetry("left", 0))
    problem = Problem(mesh, (MATERIAL,), "plane_strain", loads)
    backend = get_backend("getdp")(problem, tmp_path, {"block_substeps": 400})
    dt = 0.9 * backend.critical_dt()
    n = round(80e-6 / dt)
    backend.start(dt)
    backend.advance(n)
    bottom = mesh.nodes_of("bottom")
    history = backend.last_frames.nodal["reaction"][:, bottom, 1].sum(axis=1)
    assert backend.constraint_force(bottom, 1).sum() == history[-1]
    # The pressure on the top face (4 mm, unit thickness) pushes down; the plane pushes back
    # with the resultant rate t 4 mm. A ramp leaves ringing of relative amplitude ~ one
    # transit time over the elapsed time, 1/50 or less for t > 40 µs (measured 1.2 %); its
    # mean over that stretch cancels (measured 9e-5).
    t = backend.last_frames.times
    expected = rate * t * 4 * H
    late = t > 40e-6
    assert np.max(np.abs(history[late] / expected[late] - 1)) < 2.5e-2
    assert history[late].mean() == pytest.approx(expected[late].mean(), rel=1e-3)


@pytest.mark.long          # ~10 s of GetDP launches; test_blocks_of_restarts_equal_one_launch is the fast sibling
def test_roll_back_from_frames_equals_a_rerun(tmp_path, monkeypatch):
    """An event inside a block: setting the state from the block's frames = rerunning up to it."""
    import h5py

    import icrit.adapters.getdp as module
    from icrit.model.case import load_case
    from icrit.results.files import ResultsWriter
    from icrit.run.orchestrator import Orchestrator
    from icrit.setups import build_setup

    overrides = ["loads.face.history.amplitude=70e6", "study.size=0.005", "mesh.cells_per_d=1",
                 "fracture.tip.advance=true", "fracture.tip.form='space-time'"]

    def run(name):
        setup = build_setup(load_case("freund", overrides))
        setup.backend_options = {"block_substeps": 40}
        out = tmp_path / name
        summary = Orchestrator(setup, "getdp", out, store=ResultsWriter, case_name="freund", progress=False).run()
        with h5py.File(out / "results.h5", "r") as f:
            return summary, f["time"][:], f["crack/sif"][:]

    from_frames = run("frames")
    monkeypatch.setattr(module.GetDPBackend, "restore_frame", lambda self, k: False)
    rerun = run("rerun")
    assert from_frames[0]["tip_advances"] == rerun[0]["tip_advances"] >= 1
    assert from_frames[0]["n_rollbacks"] == rerun[0]["n_rollbacks"] >= 1
    # The same substeps (event times equal exactly) and the same fields: the rerun writes the
    # same solutions back to the .res (17 digits: exact), so only GetDP's own summation may differ.
    np.testing.assert_array_equal(from_frames[1], rerun[1])
    np.testing.assert_allclose(from_frames[2], rerun[2], rtol=1e-9, atol=1e-9 * np.abs(rerun[2]).max())
    assert from_frames[0]["fracture_time_stress"] == rerun[0]["fracture_time_stress"]


@pytest.mark.parametrize("cell_type", ["quad", "tri"])
def test_stresses_from_displacements_equal_getdp_print(tmp_path, cell_type):
    """Centroid stresses from GetDP's displacements = GetDP's own ElementTable print (Depth 0)."""
    backends = {}
    for source in ("python", "getdp"):
        backend = get_backend("getdp")(problem(cell_type), tmp_path / source, {"stresses": source})
        backend.start(0.9 * backend.critical_dt())
        backend.watch(np.arange(0, backend.problem.mesh.n_cells, 3), ("yy", "xy", "xx"))
        backend.advance(6)
        backends[source] = backend
    ours, theirs = (backends[s].last_frames.stress for s in ("python", "getdp"))
    # The same D B u at the same point; GetDP prints 16 significant digits.
    np.testing.assert_allclose(ours, theirs, rtol=0, atol=1e-12 * np.abs(theirs).max())
    assert np.abs(theirs).max() > 0


def test_unknown_stress_source(tmp_path):
    from icrit.errors import UnknownNameError

    with pytest.raises(UnknownNameError, match="python"):
        get_backend("getdp")(problem(), tmp_path, {"stresses": "abaqus"})


@pytest.mark.parametrize("reuse", [True, False])
def test_energy_balance_of_the_three_level_recurrence(tmp_path, reuse):
    """Kinetic + strain - work of the loads is GetDP's conserved energy: it balances to round-off,
    across launches, a kill (energy booked as released) and with either assembly path."""
    from icrit.model.loads import Ramp

    mesh = rectangle(8 * H, 4 * H, 8, 4)
    loads = (InitialVelocity(lambda p: np.column_stack([np.sin(p[:, 1] / H), np.zeros(len(p))])),
             Pressure("right", Ramp(1e13, 20e-9)), Symmetry("bottom", 1))
    backend = get_backend("getdp")(Problem(mesh, (MATERIAL,), "plane_strain", loads), tmp_path,
                                   {"reuse_matrix": reuse})
    backend.start(0.9 * backend.critical_dt())
    start = backend.energies()
    rows = []
    for n in (5, 7):
        backend.advance(n)
        rows.append(backend.last_frames.energy)
    alive = np.ones(mesh.n_cells, dtype=bool)
    alive[[3, 20]] = False
    backend.set_alive(alive)
    backend.advance(6)
    rows.append(backend.last_frames.energy)
    energy = np.concatenate(rows)
    released = np.r_[np.zeros(12), np.full(6, backend.energies().released)]
    balance = energy[:, 0] + energy[:, 1] + released - energy[:, 2] - (start.kinetic + start.strain)
    scale = np.max(energy[:, :2].sum(axis=1))
    assert backend.energies().released > 0                    # the killed cells were moving
    assert np.all(np.isfinite(energy[:, 2])) and energy[-1, 2] > 0
    # E_{k+1/2} - E_{k-1/2} = work exactly in exact arithmetic; what is left is GetDP's solver
    # error at the free dofs and the 17-digit restarts (measured 8e-15 of the energy).
    assert np.max(np.abs(balance)) < 1e-9 * scale


def test_prescribed_motion_across_launches(tmp_path):
    """strength-rate's homogeneous stretching: GetDP restarts give prescribed dofs at level m-1
    their value of level m; the correction of u_{m-1} makes every step exact again."""
    from icrit.model.case import load_case
    from icrit.setups import build_setup

    backend = get_backend("getdp")(build_setup(load_case("strength-rate", [])).problem, tmp_path)
    assert not backend.reuse_matrix                         # prescribed motion: Generate path
    backend.start(1.2e-8)
    start = backend.energies()
    rows = []
    for n in (3, 4):
        backend.advance(n)
        rows.append(backend.last_frames.energy)
    energy = np.concatenate(rows)
    m, seq = backend._block_sequence
    residual = backend._residuals(seq[1:], m - 1).reshape(len(seq) - 3, -1)[:, backend._free_site_dofs()]
    # A homogeneous motion at constant rate keeps its kinetic energy exactly (measured 1e-15;
    # without the correction it fell by 24 % in the first step of each launch), and GetDP's
    # equations hold at the free dofs to round-off (measured 1e-12 of |K u|; without: 0.49).
    np.testing.assert_allclose(energy[:, 0], start.kinetic, rtol=1e-9)
    assert np.abs(residual).max() < 1e-9 * np.abs(backend._K @ seq[3]).max()
    balance = energy[:, 0] + energy[:, 1] - energy[:, 2] - (start.kinetic + start.strain)
    assert np.abs(balance).max() < 1e-9 * energy[:, :2].sum(axis=1).max()


def _solver_processes_in(folder) -> list:
    """PIDs of processes whose working directory is inside ``folder``."""
    import os
    from pathlib import Path

    found = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                cwd = Path(os.readlink(entry / "cwd"))
            except OSError:
                continue
            if cwd == folder or folder in cwd.parents:
                found.append(int(entry.name))
    return found


@pytest.mark.long          # ~7 s; test_hanging_launch_is_killed is the fast sibling
def test_killed_child_is_reported_and_leaves_nothing_behind(tmp_path):
    """kill -9 of the GetDP child mid-run: the run fails naming the signal and the logs, no solver
    process is left, nothing is written outside the output folder, the results say failed."""
    import os
    import signal
    import subprocess
    import sys
    from pathlib import Path

    import h5py

    work = tmp_path / "work"
    work.mkdir()
    out = tmp_path / "run"
    icrit = str(Path(sys.executable).parent / "icrit")          # the installed console script
    proc = subprocess.Popen([icrit, "run", "freund",
                             "--backend", "getdp", "--out", str(out), "--quiet"], cwd=work,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.time() + 120
        children = []
        while not children and time.time() < deadline and proc.poll() is None:
            time.sleep(0.2)
            children = [pid for pid in _solver_processes_in(out) if pid != proc.pid]
        assert children, "no GetDP process started"
        for pid in children:
            os.kill(pid, signal.SIGKILL)
        _, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 1, err
    assert "killed by signal SIGKILL" in err and str(out / "backend" / "getdp" / "getdp") in err, err
    assert "Traceback" not in err
    assert _solver_processes_in(out) == []
    assert list(work.iterdir()) == [] and sorted(p.name for p in tmp_path.iterdir()) == ["run", "work"]
    with h5py.File(out / "results.h5", "r") as f:
        assert not bool(f.attrs["complete"]) and str(f.attrs["status"]).startswith("failed")
