"""The FreeFEM backend: same discrete scheme as the numpy reference, pipes, run folder, failures.

On a triangle mesh the FreeFEM backend and the numpy backend solve the same discrete system
(linear triangles, row-sum lumped mass, central differences, the same nodal loads), so their
states agree to round-off, before and after tie releases, element kills, freed constraints
and roll-backs. Every failure of the solver process must end in a SolverError within a bounded
time, naming the log files, with no FreeFem++ process left behind.
"""

from __future__ import annotations

import os
import signal
import time

import numpy as np
import pytest
from conftest import require_solver

from icrit.adapters.freefem import PLUGINS, plugin_folder
from icrit.discrete.couples import CoupleSets
from icrit.errors import SolverError
from icrit.model.loads import InitialVelocity, PrescribedVelocity, Pressure, Step, Symmetry, Traction, Trapezoid
from icrit.model.materials import Material
from icrit.model.mesh import rectangle
from icrit.model.meshing import split_nodes
from icrit.model.problem import Problem
from icrit.run.backend import get_backend

MATERIAL = Material("test-pmma", rho=1180.0, E=3.3e9, nu=0.35, sigma_c=72e6, K_IC=1.7e6, tau=1e-6)
H = 1e-3
P = 1e6


@pytest.fixture(autouse=True)
def _solver():
    require_solver("freefem")


def pair(problem, tmp_path, **options):
    numpy_backend = get_backend("numpy")(problem, tmp_path / "np")
    freefem_backend = get_backend("freefem")(problem, tmp_path / "ff", options)
    return numpy_backend, freefem_backend


def start_pair_at_the_same_limit(a, b, cells, components):
    """Check that both backends give the same stability limits, start both at 0.9 of it and watch
    ``cells`` (``None``: all) and ``components``; the substep."""
    # The same matrices: Lanczos to 1e-10 relative for the tied limit, eigvalsh round-off for the bound.
    assert b.critical_dt() == pytest.approx(a.critical_dt(), rel=1e-8)
    assert b.critical_dt(released=True) == pytest.approx(a.critical_dt(released=True), rel=1e-12)
    dt = 0.9 * a.critical_dt()
    for backend in (a, b):
        backend.start(dt)
        backend.watch(cells, components)
    return dt


def assert_same_state(a, b, rel=1e-9):
    """Nodal fields and energies equal up to round-off (relative to the largest value)."""
    for name in ("displacement", "velocity", "acceleration"):
        x, y = a.nodal_field(name), b.nodal_field(name)
        scale = max(float(np.abs(x).max()), 1e-300)
        np.testing.assert_allclose(y, x, rtol=0, atol=rel * scale, err_msg=name)
    ea, eb = a.energies(), b.energies()
    scale = max(abs(ea.kinetic) + abs(ea.strain), abs(ea.external), 1e-300)
    # Every energy both backends book; a backend gives NaN for a term it does not book (the
    # FreeFEM script sums the leapfrog kinetic product, i.e. the conserved energy, not ½ v_nᵀMv_n).
    compared = []
    for field in ("kinetic", "strain", "external", "released", "conserved"):
        x, y = getattr(ea, field, np.nan), getattr(eb, field, np.nan)
        if np.isnan(x) or np.isnan(y):
            continue
        assert y == pytest.approx(x, rel=0, abs=rel * scale), field
        compared.append(field)
    assert {"strain", "external", "released"} <= set(compared) and {"kinetic", "conserved"} & set(compared), compared


def smooth_velocity(points):
    x, y = points[:, 0] / H, points[:, 1] / H
    return np.column_stack([np.sin(0.7 * x + 0.3 * y), np.cos(0.4 * x - 0.9 * y)])


@pytest.mark.parametrize("analysis", ["plane_strain", "plane_stress"])
def test_same_scheme_as_numpy_with_loads_and_constraints(tmp_path, analysis):
    mesh = rectangle(8 * H, 4 * H, 8, 4, cell_type="tri")
    loads = (InitialVelocity(smooth_velocity), Pressure("right", Step(P)), Symmetry("bottom", 1),
             PrescribedVelocity("left", 0, Trapezoid(0.5, rise=2e-7, plateau=5e-7, decay=2e-7)),
             Traction("top", tx=Step(0.3 * P)))
    a, b = pair(Problem(mesh, (MATERIAL,), analysis, loads), tmp_path)
    with a, b:
        start_pair_at_the_same_limit(a, b, np.arange(0, mesh.n_cells, 3), ("xx", "yy", "xy"))
        assert_same_state(a, b)
        for _ in range(3):
            a.advance(40)
            b.advance(40)
            # Round-off grows slowly over 120 steps; 1e-9 of the largest value is far above it.
            assert_same_state(a, b)
            s = a.element_stress()
            np.testing.assert_allclose(b.element_stress(), s, rtol=0, atol=1e-9 * np.abs(s).max())
        nodes = mesh.nodes_of("bottom")
        f = a.constraint_force(nodes, 1)
        np.testing.assert_allclose(b.constraint_force(nodes, 1), f, rtol=0, atol=1e-9 * np.abs(f).max())
        np.testing.assert_allclose(b.cell_field("stress"), a.cell_field("stress"), rtol=0,
                                   atol=1e-9 * np.abs(a.cell_field("stress")).max())


def test_element_bound_leaves_held_dofs_out_as_numpy_does(tmp_path):
    """A strip one cell high, u_y held on every node: the element bound of the released mesh is
    that of the held triangles, equal on both backends (before, FreeFEM's was 20 % lower)."""
    mesh, tie = split_nodes(rectangle(10 * H, H, 10, 1, cell_type="tri"))
    loads = (InitialVelocity((1.0, 0.0)), Symmetry("top", 1), Symmetry("bottom", 1))
    a, b = pair(Problem(mesh, (MATERIAL,), "plane_strain", loads, tie=tie), tmp_path)
    with a, b:
        # Both take the same eigenvalues of the same masked element matrices (eigvalsh, round-off).
        assert b.critical_dt(released=True) == pytest.approx(a.critical_dt(released=True), rel=1e-12)
        # Held dofs left out, the bound lies above that of the free triangle.
        free = Problem(mesh, (MATERIAL,), "plane_strain", (InitialVelocity((1.0, 0.0)),), tie=tie)
        c, _ = pair(free, tmp_path / "free")
        with c, _:
            assert a.critical_dt(released=True) > 1.05 * c.critical_dt(released=True)


def test_ties_kills_constraints_and_rollback_match_numpy(tmp_path):
    base = rectangle(6 * H, 3 * H, 6, 3, cell_type="tri")
    mesh, tie = split_nodes(base)
    loads = (InitialVelocity(smooth_velocity), Symmetry("bottom", 1), Pressure("left", Step(P)))
    a, b = pair(Problem(mesh, (MATERIAL,), "plane_strain", loads, tie=tie), tmp_path)
    sets = CoupleSets(mesh, tie)
    with a, b:
        dt = 0.9 * a.critical_dt(released=True)
        assert b.critical_dt(released=True) == pytest.approx(a.critical_dt(released=True), rel=1e-12)
        for backend in (a, b):
            backend.start(dt)
            backend.advance(30)
        assert_same_state(a, b)
        saved_a, saved_b = a.checkpoint(), b.checkpoint()
        # A batch of releases in one update, then a kill, then a freed constraint.
        sites = sets.sites()[::5]
        sets.release(sites, "both")
        for backend in (a, b):
            backend.set_tie(sets.tie)
            backend.advance(20)
        assert_same_state(a, b)
        alive = np.ones(mesh.n_cells, dtype=bool)
        alive[[3, 4, 17]] = False
        sets.kill(~alive)
        for backend in (a, b):
            backend.set_tie(sets.tie)
            backend.set_alive(alive)
            backend.advance(20)
        assert_same_state(a, b)
        assert b.energies().released == pytest.approx(a.energies().released, rel=1e-9)
        bottom = mesh.nodes_of("bottom")
        for backend in (a, b):
            backend.release_constraint(bottom[:4], 1)
            backend.advance(20)
        assert_same_state(a, b)
        # Roll back across all these topology changes and step again: same as the first time.
        for backend, saved in ((a, saved_a), (b, saved_b)):
            backend.restore(saved)
            assert backend.time == pytest.approx(30 * dt)
        assert_same_state(a, b)
        for backend in (a, b):
            backend.advance(15)
        assert_same_state(a, b)


def test_axisymmetric_column_in_uniaxial_strain(tmp_path):
    # u_r = 0 everywhere (held on both sides of a one-cell-wide column): the hoop strain vanishes and the axial
    # wave is exactly one-dimensional; both must agree to round-off.
    mesh = rectangle(H, 12 * H, 1, 12, x0=H, cell_type="tri")     # every node on the axis side or the wall
    loads = (Symmetry("left", 0), Symmetry("right", 0), Pressure("top", Step(P)), Symmetry("bottom", 1))
    a, b = pair(Problem(mesh, (MATERIAL,), "axisymmetric", loads), tmp_path)
    with a, b:
        dt = 0.9 * a.critical_dt()
        for backend in (a, b):
            backend.start(dt)
            backend.watch(None, ("yy", "tt"))
            backend.advance(60)
        assert_same_state(a, b)
        s = a.element_stress()
        np.testing.assert_allclose(b.element_stress(), s, rtol=0, atol=1e-9 * np.abs(s).max())


def test_axisymmetric_mesh_touching_the_axis_is_the_numpy_discretisation(tmp_path):
    """Nodes on r = 0 (smart1-crater's mesh does this): FreeFEM once stopped with "Div by 0",
    its qf7pT rule evaluating 1/r at the vertices. Both backends integrate the 1/r terms with
    the same three interior points and hold u_r = 0 on the axis, so they solve the same system:
    measured 1e-14 of the largest value after 120 substeps, hoop stress of the axis cells included."""
    mesh = rectangle(6 * H, 4 * H, 6, 4, cell_type="tri")
    loads = (InitialVelocity(smooth_velocity), Pressure("top", Step(P)), Traction("right", tx=Step(0.3 * P)),
             Symmetry("bottom", 1))
    a, b = pair(Problem(mesh, (MATERIAL,), "axisymmetric", loads), tmp_path)
    axis = np.flatnonzero(mesh.points[:, 0] == 0.0)
    # Cells with a vertex on the axis: there the hoop strain u_r / r is largest relative to the others.
    axis_cells = np.flatnonzero(np.isin(mesh.cells, axis).any(axis=1))
    with a, b:
        start_pair_at_the_same_limit(a, b, None, ("xx", "yy", "xy", "tt"))
        for _ in range(3):
            a.advance(40)
            b.advance(40)
            # Round-off grows slowly over 120 steps; 1e-9 of the largest value is far above it.
            assert_same_state(a, b)
            s = a.element_stress()
            np.testing.assert_allclose(b.element_stress(), s, rtol=0, atol=1e-9 * np.abs(s).max())
            hoop = s[axis_cells, 3]
            np.testing.assert_allclose(b.element_stress()[axis_cells, 3], hoop, rtol=0,
                                       atol=1e-9 * np.abs(hoop).max())
        assert np.abs(s[axis_cells, 3]).max() > 0.1 * np.abs(s[:, 3]).max()   # the axis cells do carry hoop stress
        # The axis condition: u_r stays exactly 0 on r = 0 in both (held dofs never move).
        for backend in (a, b):
            assert not np.any(backend.nodal_field("displacement")[axis, 0])
        np.testing.assert_allclose(b.cell_field("stress"), a.cell_field("stress"), rtol=0,
                                   atol=1e-9 * np.abs(a.cell_field("stress")).max())


def test_axisymmetric_fracture_at_the_axis_matches_numpy(tmp_path):
    """Split nodes on the axis, a tensile pad load around it (r <= 2 d): the first couple set to
    open sits on the axis, then hoop stress is detected in axis cells. The event ledger (substep,
    couple set, direction), the fracture times and the energies must be those of numpy."""
    import dataclasses

    import h5py

    from icrit.model.materials import get_material
    from icrit.results.files import ResultsWriter
    from icrit.rules.element import ElementStressRule
    from icrit.run.orchestrator import Orchestrator, Setup

    material = get_material("homalite-100")
    d = material.d

    def setup():
        base = rectangle(6 * d, 4 * d, 6, 4, cell_type="tri")
        top = base.edge_groups["top"]
        pad = top[base.points[top, 0].max(axis=1) <= 2 * d * (1 + 1e-9)]    # the two top edges nearest the axis
        base = dataclasses.replace(base, edge_groups={**base.edge_groups, "pad": pad})
        mesh, tie = split_nodes(base)
        pull = Trapezoid(4.0 * material.sigma_c, rise=0.0, plateau=3 * material.tau, decay=0.0)
        problem = Problem(mesh, (material,), "axisymmetric", (Traction("pad", ty=pull), Symmetry("bottom", 1)),
                          tie=tie)
        # As smart1-crater: couple sets split by sigma_rr and sigma_zz; the hoop stress is only detected.
        rule = ElementStressRule(("x", "y", "t"), {"x": "ties", "y": "ties", "t": "none"},
                                 couples=CoupleSets(mesh, tie))
        # No energy monitor: the test compares the two backends' energies itself, below, and must
        # not hang on the monitor's judgement of the step load's first substeps.
        return Setup(problem=problem, rules=[rule], t_end=0.8 * material.tau, dt_max=material.tau / 50,
                     snapshot_fields=("displacement", "velocity", "stress"), snapshot_times=(0.8 * material.tau,),
                     energy_error_limit=None)

    runs = {}
    for name in ("numpy", "freefem"):
        summary = Orchestrator(setup(), name, tmp_path / name, store=ResultsWriter, progress=False).run()
        with h5py.File(tmp_path / name / "results.h5", "r") as f:
            events = {k: f["events"][k][:] for k in ("time", "step", "index", "direction", "kind", "x")}
            # Kinetic energy left out: the backends book it in different forms (see Energies).
            energy = {k: f["energy"][k][:] for k in ("strain", "external", "released")}
            fields = {k: f["fields"][k][-1] for k in ("displacement", "velocity", "stress")}
        runs[name] = summary, events, energy, fields
    (sa, ea, na, fa), (sb, eb, nb, fb) = runs["numpy"], runs["freefem"]
    kinds = set(zip(ea["kind"].tolist(), ea["direction"].tolist(), strict=True))
    assert {(b"release", b"y"), (b"detected", b"t")} <= kinds        # the test needs both kinds of event
    assert sa["first_event_x"] == 0.0                                # the first fracture is on the axis
    for key in ("step", "index", "direction", "kind"):
        np.testing.assert_array_equal(eb[key], ea[key], err_msg=key)
    # Same substeps: the times differ by the round-off of step * dt (measured 4e-21 s against 1.5e-8 s).
    np.testing.assert_allclose(eb["time"], ea["time"], rtol=1e-12, atol=0)
    assert sb["first_event_time"] == pytest.approx(sa["first_event_time"], rel=1e-12)
    # Round-off only (measured 1e-14 of the largest value after 487 substeps and 4 releases, in
    # the energies and the final fields); 1e-9 leaves room for its slow growth.
    scale = max(np.abs(na["strain"]).max(), np.abs(na["external"]).max())
    for key in na:
        np.testing.assert_allclose(nb[key], na[key], rtol=0, atol=1e-9 * scale, err_msg=key)
    for key in fa:
        np.testing.assert_allclose(fb[key], fa[key], rtol=0, atol=1e-9 * np.abs(fa[key]).max(), err_msg=key)


def test_quads_are_solved_on_their_triangles(tmp_path):
    # A quad mesh runs on its two-triangle split: the same as the numpy backend on the
    # triangle mesh with the same nodes, cell stresses being the mean of the two triangles.
    quads = rectangle(6 * H, 3 * H, 6, 3)
    tris = rectangle(6 * H, 3 * H, 6, 3, cell_type="tri")
    loads = (InitialVelocity(smooth_velocity), Symmetry("bottom", 1))
    ff = get_backend("freefem")(Problem(quads, (MATERIAL,), "plane_strain", loads), tmp_path / "ff")
    ref = get_backend("numpy")(Problem(tris, (MATERIAL,), "plane_strain", loads), tmp_path / "np")
    with ff, ref:
        dt = 0.9 * ref.critical_dt()
        for backend in (ff, ref):
            backend.start(dt)
            backend.advance(50)
        assert_same_state(ref, ff)
        tri_stress = ref.cell_field("stress")
        np.testing.assert_allclose(ff.cell_field("stress"), 0.5 * (tri_stress[0::2] + tri_stress[1::2]),
                                   rtol=0, atol=1e-9 * np.abs(tri_stress).max())


def test_run_folder_keeps_script_command_and_logs(tmp_path):
    from icrit.model.case import load_case
    from icrit.tools.run import run_case

    case = load_case("strength-rate", ['mesh.cell="tri"'])
    summary = run_case(case, tmp_path / "run", backend="freefem", progress=False)
    assert summary["relative_error"] < 1e-2
    folder = tmp_path / "run" / "backend" / "freefem"
    script = (folder / "stepper.edp").read_text().splitlines()
    assert script[0].startswith("// Generated by icrit ")
    assert script[1] == "// case: strength-rate" and script[2] == f"// case hash: {case.hash}"
    command = (folder / "command.txt").read_text()
    assert f"FF_LOADPATH={plugin_folder(require_solver('freefem'))}" in command and "stepper.edp" in command
    assert (folder / "freefem.stdout.log").exists() and (folder / "freefem.stderr.log").exists()
    assert "stepper.edp" in (folder / "RERUN.txt").read_text()


# ------------------------------------------------------------------ transport
def loaded_problem():
    """Every kind of load the schedule carries: two load terms and a prescribed-velocity group."""
    mesh = rectangle(8 * H, 4 * H, 8, 4, cell_type="tri")
    loads = (InitialVelocity(smooth_velocity), Pressure("right", Step(P)), Traction("top", tx=Step(0.3 * P)),
             PrescribedVelocity("left", 0, Trapezoid(0.5, rise=2e-7, plateau=5e-7, decay=2e-7)),
             Symmetry("bottom", 1))
    return Problem(mesh, (MATERIAL,), "plane_strain", loads)


def test_long_round_streams_command_and_results_through_the_pipes(tmp_path):
    # 2500 substeps in one round: the command line carries ~10^4 load values (~200 kB, more
    # than a pipe holds) and the answer ~3.8 MB of stresses (more than the data pipe holds),
    # so both ends must stream. Every frame must be that substep's state.
    problem = loaded_problem()
    a, b = pair(problem, tmp_path)
    with a, b:
        dt = 0.9 * a.critical_dt()
        for backend in (a, b):
            backend.start(dt)
            # Explicit cells, as a rule watches them: the stresses then travel with every round.
            backend.watch(np.arange(problem.mesh.n_cells), ("xx", "yy", "xy"))
        b.advance(2500)
        frames = b.last_frames
        assert frames.stress.shape == (2500, problem.mesh.n_cells, 3)
        done = 0
        for k in (1, 1000, 2500):
            a.advance(k - done)
            done = k
            s, e = a.element_stress(), a.energies()
            # Round-off grows slowly with the substeps; 1e-9 of the largest value is far above it.
            np.testing.assert_allclose(frames.stress[k - 1], s, rtol=0, atol=1e-9 * np.abs(s).max())
            scale = abs(e.kinetic) + abs(e.strain) + abs(e.external)
            # Strain and external work; the kinetic column is NaN where FreeFEM does not book it,
            # then its conserved energy (leapfrog kinetic + strain) is compared instead.
            np.testing.assert_allclose(frames.energy[k - 1, 1:], [e.strain, e.external], rtol=0, atol=1e-9 * scale)
            if np.isnan(frames.energy[k - 1, 0]):
                assert frames.conserved is not None
                assert frames.conserved[k - 1] == pytest.approx(e.conserved, rel=0, abs=1e-9 * scale)
            else:
                assert frames.energy[k - 1, 0] == pytest.approx(e.kinetic, rel=0, abs=1e-9 * scale)
        assert_same_state(a, b)


def test_compute_only_round_is_the_same_physics_with_fewer_bytes(tmp_path):
    # The benchmark's compute rounds must do the work of coupled rounds (stresses evaluated at
    # every substep, FreeFEM's clock says so) and end in the same state.
    problem = loaded_problem()
    a, b = pair(problem, tmp_path)
    with a, b:
        dt = 0.9 * a.critical_dt()
        for backend in (a, b):
            backend.start(dt)
            backend.watch(np.arange(0, problem.mesh.n_cells, 2), ("xx", "yy"))
        before = b.solver_clocks()
        b.advance_compute_only(300)
        after = b.solver_clocks()
        a.advance(300)
        assert after["substeps"] - before["substeps"] == 300 and after["rounds"] - before["rounds"] == 1
        assert after["stress"] > before["stress"]
        assert b.last_frames.stress is None and b.last_frames.energy.shape == (300, 3)
        s = a.element_stress()
        np.testing.assert_allclose(b.element_stress(), s, rtol=0, atol=1e-9 * np.abs(s).max())
        assert_same_state(a, b)


def test_element_stress_is_read_only(tmp_path):
    b = get_backend("freefem")(loaded_problem(), tmp_path)
    with b:
        b.start(0.5 * b.critical_dt())
        b.watch(None, ("xx", "yy"))
        b.advance(3)
        with pytest.raises(ValueError):
            b.element_stress()[0, 0] = 1.0


def test_watched_nodes_and_constraint_forces_transfer_only_what_is_asked(tmp_path):
    base = rectangle(6 * H, 3 * H, 6, 3, cell_type="tri")
    mesh, tie = split_nodes(base)
    loads = (InitialVelocity(smooth_velocity), Symmetry("bottom", 1), Pressure("left", Step(P)))
    a, b = pair(Problem(mesh, (MATERIAL,), "plane_strain", loads, tie=tie), tmp_path)
    sets = CoupleSets(mesh, tie)
    nodes = np.array([0, 5, 11, 17, mesh.n_nodes - 1])
    bottom = mesh.nodes_of("bottom")
    with a, b:
        dt = 0.9 * a.critical_dt(released=True)
        for backend in (a, b):
            backend.start(dt)
            backend.advance(25)
        b.watch_nodes(nodes)
        for release in (False, True):
            if release:
                # New site dofs: the selections must follow the ties.
                sets.release(sets.sites()[::4], "both")
                for backend in (a, b):
                    backend.set_tie(sets.tie)
                    backend.advance(10)
            for name in ("displacement", "velocity", "acceleration"):
                x, y = a.nodal_field(name), b.nodal_field(name)
                scale = np.abs(x).max()
                np.testing.assert_allclose(y[nodes], x[nodes], rtol=0, atol=1e-9 * scale, err_msg=name)
                others = np.setdiff1d(np.arange(mesh.n_nodes), nodes)
                assert np.isnan(y[others]).all()
            f = a.constraint_force(bottom, 1)
            np.testing.assert_allclose(b.constraint_force(bottom, 1), f, rtol=0, atol=1e-9 * np.abs(f).max())
        b.watch_nodes(None)
        x = a.nodal_field("displacement")
        np.testing.assert_allclose(b.nodal_field("displacement"), x, rtol=0, atol=1e-9 * np.abs(x).max())


def test_non_finite_load_values_are_refused(tmp_path):
    from icrit.errors import InputError
    from icrit.model.loads import TimeFunction

    class Broken(TimeFunction):
        def __call__(self, t):
            t = np.asarray(t, dtype=float)
            return np.where(t > 5.5e-8, np.nan, P)

    mesh = rectangle(4 * H, 2 * H, 4, 2, cell_type="tri")
    backend = get_backend("freefem")(Problem(mesh, (MATERIAL,), "plane_strain", (Pressure("right", Broken()),)),
                                     tmp_path)
    with backend:
        backend.start(1e-8)
        backend.advance(5)
        with pytest.raises(InputError, match="load history"):
            backend.advance(1)


# ------------------------------------------------------------------ failures
def small_problem():
    return Problem(rectangle(4 * H, 2 * H, 4, 2, cell_type="tri"), (MATERIAL,), "plane_strain",
                   (InitialVelocity((1.0, 0.0)),))


def freefem_processes(folder) -> list:
    """PIDs of live processes whose working directory is ``folder``."""
    found = []
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                if os.readlink(f"/proc/{entry}/cwd") == str(folder):
                    found.append(int(entry))
            except OSError:
                continue
    return found


def test_plugin_folder_is_found_or_named_in_the_error(tmp_path, monkeypatch):
    import icrit.adapters.freefem as module

    binary = require_solver("freefem")
    monkeypatch.delenv("FF_LOADPATH", raising=False)
    found = plugin_folder(binary)
    assert all(os.path.isfile(os.path.join(found, f"{name}.so")) for name in PLUGINS)
    # A folder given in FF_LOADPATH that holds the plugins is taken as given.
    monkeypatch.setenv("FF_LOADPATH", found)
    assert plugin_folder(binary) == found
    # One that holds none is refused, naming the variable, when the backend is built.
    monkeypatch.setenv("FF_LOADPATH", str(tmp_path))
    with pytest.raises(SolverError, match="FF_LOADPATH"):
        get_backend("freefem")(small_problem(), tmp_path)
    # A FreeFem++ installed where no plugin folder is (this machine's preference files left out):
    # the error names the folders searched and how to install the plugins.
    monkeypatch.delenv("FF_LOADPATH")
    monkeypatch.setattr(module, "_preference_folders", lambda pref: [])
    fake = tmp_path / "opt" / "bin" / "FreeFem++"
    fake.parent.mkdir(parents=True)
    fake.touch()
    with pytest.raises(SolverError, match=r"opt/lib/freefem\+\+.*libfreefem\+\+"):
        plugin_folder(str(fake))


def test_missing_binary_is_a_solver_error(tmp_path):
    with pytest.raises(SolverError, match="not found"):
        get_backend("freefem")(small_problem(), tmp_path, {"executable": "no-such-FreeFem++"})


def test_killed_solver_is_reported_at_once_and_leaves_nothing(tmp_path):
    backend = get_backend("freefem")(small_problem(), tmp_path)
    backend.start(0.5 * backend.critical_dt())
    backend.advance(5)
    pid = backend._process.pid
    os.kill(pid, signal.SIGKILL)
    started = time.monotonic()
    with pytest.raises(SolverError) as info:
        backend.advance(1)
    # Death is noticed by polling the process between select slices (0.1 s), not by a timeout.
    assert time.monotonic() - started < 5.0
    assert "freefem.stdout.log" in str(info.value) and "freefem.stderr.log" in str(info.value)
    backend.close()
    assert not freefem_processes(tmp_path / "freefem")


def test_script_error_is_a_solver_error_naming_the_logs(tmp_path, monkeypatch):
    import icrit.adapters.freefem as module

    monkeypatch.setattr(module, "render", lambda *args, **kwargs: "real x = ;\n")
    backend = module.FreeFemBackend(small_problem(), tmp_path)
    with pytest.raises(SolverError) as info:
        backend.start(1e-9)
    assert "Compile error" in str(info.value) and "freefem.stdout.log" in str(info.value)
    backend.close()
    assert not freefem_processes(tmp_path / "freefem")


def test_hanging_solver_is_killed_after_the_timeout(tmp_path, monkeypatch):
    import icrit.adapters.freefem as module

    monkeypatch.setattr(module, "render", lambda *args, **kwargs: "while (1) { real x = 1.; }\n")
    backend = module.FreeFemBackend(small_problem(), tmp_path, {"timeout": 1.5})
    started = time.monotonic()
    with pytest.raises(SolverError, match="within 1.5 s"):
        backend.start(1e-9)
    assert time.monotonic() - started < 10.0
    backend.close()
    assert not freefem_processes(tmp_path / "freefem")


def test_garbage_answer_is_a_solver_error(tmp_path, monkeypatch):
    import icrit.adapters.freefem as module

    garbage = ('load "BinaryIO"\nreal[int] lay(3); lay = 0.; SaveVec(lay, "layout.bin");\n'
               'ifstream cmd("cmd.fifo"); ofstream ack("ack.fifo");\n'
               'string w; cmd >> w; ack << "fine thanks" << endl; ack.flush; cmd >> w;\n')
    monkeypatch.setattr(module, "render", lambda *args, **kwargs: garbage)
    monkeypatch.setattr(module.FreeFemBackend, "_check_layout", lambda self, files: None)
    backend = module.FreeFemBackend(small_problem(), tmp_path, {"timeout": 5.0})
    with pytest.raises(SolverError, match="fine thanks"):
        backend.start(1e-9)
    backend.close()
    assert not freefem_processes(tmp_path / "freefem")


def test_answer_of_the_wrong_length_is_a_solver_error(tmp_path, monkeypatch):
    import icrit.adapters.freefem as module

    # Acknowledges the commands of start(), but answers a state dump with one value.
    script = ('load "bfstream"\nifstream cmd("cmd.fifo"); ofstream ack("ack.fifo"); '
              'ofstream out("data.fifo", binary);\n'
              'string w;\nwhile (1) { w = ""; cmd >> w; if (w == "") break;\n'
              '  if (w == "dump") { real[int] x(1); x = 0.; out.write(x); out.flush; }\n'
              '  if (w == "masks" || w == "watch" || w == "state" || w == "eval" || w == "dump")\n'
              '    { ack << "ok 0 0 0" << endl; ack.flush; } }\n')
    monkeypatch.setattr(module, "render", lambda *args, **kwargs: script)
    monkeypatch.setattr(module.FreeFemBackend, "_check_layout", lambda self, files: None)
    backend = module.FreeFemBackend(small_problem(), tmp_path, {"timeout": 5.0})
    started = time.monotonic()
    with pytest.raises(SolverError, match="a vector of 1 values where"):
        backend.start(1e-9)
    # The length field is checked before the values are awaited: no waiting for the timeout.
    assert time.monotonic() - started < 4.0
    backend.close()
    assert not freefem_processes(tmp_path / "freefem")


def test_round_results_of_the_wrong_length_are_a_solver_error(tmp_path, monkeypatch):
    import icrit.adapters.freefem as module

    # Plays start() through (dumps of the right size: 15 nodes, 30 site dofs), then answers a
    # round with a 4-value energy vector where one substep has 3.
    script = ('load "bfstream"\nofstream res("results.bin", binary);\n'
              'ifstream cmd("cmd.fifo"); ofstream ack("ack.fifo"); ofstream out("data.fifo", binary);\n'
              'string w;\nwhile (1) { w = ""; cmd >> w; if (w == "") break;\n'
              '  if (w == "dump") { int k, j; cmd >> k; for (int i = 0; i < k; i++) cmd >> j;\n'
              '    real[int] x(30 * k); x = 0.; out.write(x); out.flush; }\n'
              '  if (w == "step") { int n, mode, nsched; cmd >> n >> mode >> nsched;\n'
              '    real[int] x(4); x = 0.; res.seekp(0); res.write(x); res.flush; }\n'
              '  if (w == "masks" || w == "watch" || w == "state" || w == "eval" || w == "dump" || w == "step")\n'
              '    { ack << "ok 0 0 0" << endl; ack.flush; } }\n')
    monkeypatch.setattr(module, "render", lambda *args, **kwargs: script)
    monkeypatch.setattr(module.FreeFemBackend, "_check_layout", lambda self, files: None)
    backend = module.FreeFemBackend(small_problem(), tmp_path, {"timeout": 5.0})
    backend.start(1e-9)
    with pytest.raises(SolverError, match="a vector of 4 values where 3 were expected"):
        backend.advance(1)
    backend.close()
    assert not freefem_processes(tmp_path / "freefem")
