"""The FreeFEM backend on solid (3D) meshes of linear tetrahedra: the numpy backend's scheme.

On a tetrahedral mesh FreeFEM (``Element_P1dc1``'s vertex-placed ``P1dc3d1``, tied to sites by
``T = N Z``) and the numpy backend solve the same discrete system: the same element stiffness
(constant strains), the same row-sum lumped masses ρV/4, the same consistent nodal loads and
central differences. Their states agree to round-off before and after tie releases and element
death, and the criterion's first events of a homogeneous ramp and of a pulse-driven strip come
at the same substeps. Hexahedra are refused (FreeFEM solves tetrahedra only; a cut hexahedron is
another discretisation than numpy's trilinear one).
"""

from __future__ import annotations

import numpy as np
import pytest
from conftest import require_solver
from test_numpy_backend import MATERIAL, SAFETY, H, P
from test_solid_backend import velocity_3d

from icrit.adapters.freefem import FreeFemBackend
from icrit.criterion.closed_forms import ramp_fracture_time
from icrit.discrete.couples import CoupleSets
from icrit.discrete.fem3d import elasticity_matrix_3d, stiffness_matrix3d
from icrit.errors import InputError
from icrit.model.loads import Constant, InitialVelocity, PrescribedVelocity, Pressure, Symmetry, Traction, Trapezoid
from icrit.model.meshing import split_nodes
from icrit.model.problem import Problem
from icrit.model.volume_mesh import box
from icrit.results.files import ResultsWriter
from icrit.rules.element import ElementStressRule
from icrit.run.backend import get_backend
from icrit.run.orchestrator import Orchestrator, Setup

C_D = MATERIAL.c_d("plane_strain")              # sqrt((λ+2μ)/ρ): the dilatational speed in 3D too
COMPONENTS = ("xx", "yy", "zz", "yz", "xz", "xy")


def needs_freefem():
    require_solver("freefem")


def pair(problem, tmp_path):
    return get_backend("numpy")(problem, tmp_path / "np"), get_backend("freefem")(problem, tmp_path / "ff")


def box_loads():
    """A pressure pulse on xmax, symmetry on the three min faces, a smooth initial velocity."""
    pulse = Trapezoid(P, 2 * H / C_D, 3 * H / C_D, 2 * H / C_D)
    return (Pressure("xmax", pulse), Symmetry("xmin", 0), Symmetry("ymin", 1), Symmetry("zmin", 2),
            InitialVelocity(velocity_3d))


def assert_same_state(a, b, tie=None, rel=1e-11):
    """Nodal fields, the six stresses and the energies equal up to round-off (relative to the
    largest value); ``tie`` maps b's nodes to a's when b runs a split copy of a's mesh.

    ``rel``: the two backends sum the same element terms in other orders, and the round-off
    accumulates over the substeps (seen up to 4e-14 after 150 substeps): 1e-11 leaves a margin
    of 250."""
    index = slice(None) if tie is None else tie
    for name in ("displacement", "velocity", "acceleration"):
        x, y = a.nodal_field(name)[index], b.nodal_field(name)
        assert y.shape == x.shape and x.shape[1] == 3
        assert np.abs(x).max() > 0, name
        np.testing.assert_allclose(y, x, rtol=0, atol=rel * np.abs(x).max(), err_msg=name)
    sa, sb = a.cell_field("stress"), b.cell_field("stress")
    assert sa.shape == sb.shape and sa.shape[1] == 6
    np.testing.assert_allclose(sb, sa, rtol=0, atol=rel * np.abs(sa).max())
    ea, eb = a.energies(), b.energies()
    for name in ("strain", "external", "released", "conserved"):
        assert getattr(eb, name) == pytest.approx(getattr(ea, name), rel=rel, abs=rel * ea.conserved), name


# ---------------------------------------------------------------- the same scheme
def test_a_tet_box_steps_as_on_numpy(tmp_path):
    needs_freefem()
    mesh = box(3 * H, 2 * H, 2 * H, 3, 2, 2, cell_type="tet")
    a, b = pair(Problem(mesh, (MATERIAL,), "solid", box_loads()), tmp_path)
    # The same matrices from the discrete layer: Lanczos to 1e-10 for the tied limit (both run it
    # on the same matrix: seen 1e-16), eigvalsh round-off for the element bound.
    assert b.critical_dt() == pytest.approx(a.critical_dt(), rel=1e-10)
    assert b.critical_dt(released=True) == pytest.approx(a.critical_dt(released=True), rel=1e-12)
    dt = SAFETY * a.critical_dt()
    watched = np.arange(0, mesh.n_cells, 5)
    with b:
        for backend in (a, b):
            backend.start(dt)
            backend.watch(watched, ("zz", "xy", "xx"))
            backend.advance(50)
        # 50 substeps of sums in another order: round-off, seen 4e-14 relative to the largest value.
        assert_same_state(a, b)
        sa, sb = a.element_stress(), b.element_stress()
        assert sb.shape == (len(watched), 3)
        np.testing.assert_allclose(sb, sa, rtol=0, atol=1e-11 * np.abs(sa).max())
        # The reaction of the held faces (f_int - f_ext at their dofs), z included.
        for face, comp in (("xmin", 0), ("zmin", 2)):
            nodes = mesh.nodes_of(face)
            ra, rb = a.constraint_force(nodes, comp), b.constraint_force(nodes, comp)
            assert np.abs(ra).max() > 0
            np.testing.assert_allclose(rb, ra, rtol=0, atol=1e-11 * np.abs(ra).max())
        # The mesh FreeFEM reads: medit's format, every face of the six groups labelled with its group.
        text = (tmp_path / "ff" / "freefem" / "mesh.mesh").read_text().split("Triangles\n")[1].splitlines()
        labels = np.array([int(line.split()[3]) for line in text[1:1 + int(text[0])]])
        sizes = [len(mesh.face_groups[name]) for name in sorted(mesh.face_groups)]
        assert np.bincount(labels, minlength=7).tolist() == [0, *sizes]


def test_the_tied_split_box_has_the_conforming_stiffness(tmp_path):
    # T' Kd T, with T = N Z the vertex-placed P1dc3d1 dofs gathered to the sites, is the
    # conforming stiffness: its product with any displacement of the sites is K u.
    needs_freefem()
    conforming = box(2 * H, 2 * H, H, 2, 2, 1, cell_type="tet")
    mesh, tie = split_nodes(conforming)
    backend = FreeFemBackend(Problem(mesh, (MATERIAL,), "solid", (), tie=tie), tmp_path)
    rng = np.random.default_rng(7)
    u_sites = rng.standard_normal(3 * conforming.n_nodes) * 1e-6
    with backend:
        backend.start(SAFETY * backend.critical_dt())
        u = np.zeros(3 * mesh.n_nodes)
        u[:3 * conforming.n_nodes] = u_sites           # the sites are the conforming nodes (tie[:n] = arange)
        zeros = np.zeros_like(u)
        backend._send_state(u, zeros, zeros, zeros, (0.0, 0.0, 0.0))
        backend._evaluate()
        f = backend._dump(("f",))["f"]
    expected = stiffness_matrix3d(conforming, elasticity_matrix_3d(MATERIAL.E, MATERIAL.nu)) @ u_sites
    # Element sums in another order: round-off relative to the largest force (seen 1e-15).
    np.testing.assert_allclose(f[:3 * conforming.n_nodes], expected, rtol=0, atol=1e-13 * np.abs(expected).max())
    assert not f[3 * conforming.n_nodes:].any()          # node ids that name no site carry nothing


def test_ties_releases_and_element_death_as_on_numpy(tmp_path):
    needs_freefem()
    conforming = box(3 * H, 2 * H, 2 * H, 3, 2, 2, cell_type="tet")
    mesh, tie = split_nodes(conforming)
    loads = box_loads()
    reference = get_backend("numpy")(Problem(conforming, (MATERIAL,), "solid", loads), tmp_path / "conf")
    a, b = pair(Problem(mesh, (MATERIAL,), "solid", loads, tie=tie), tmp_path)
    # Element bound: valid whatever ties are released (eigvalsh round-off).
    dt = SAFETY * a.critical_dt(released=True)
    assert b.critical_dt(released=True) == pytest.approx(a.critical_dt(released=True), rel=1e-12)
    sets = CoupleSets(mesh, tie)
    with b:
        for backend in (reference, a, b):
            backend.start(dt)
            backend.advance(40)
        # Tied, the split mesh steps as the conforming one (sums in another order, seen 1e-14).
        assert_same_state(reference, b, tie)
        # Release the sets of the plane y = H by y, one interior set by "both", then kill a cell.
        plane = np.unique(sets.tie[np.abs(sets.positions[:, 1] - H) < 1e-9 * H])
        assert sets.release(plane, "y")
        centre = int(sets.tie[np.flatnonzero(np.linalg.norm(sets.positions - [H, H, H], axis=1) < 1e-9 * H)[0]])
        assert sets.release([centre], "both")
        for backend in (a, b):
            backend.set_tie(sets.tie)
            backend.advance(30)
        # Releases carry u and v over exactly and the sums stay round-off (seen 2e-14).
        assert_same_state(a, b)
        alive = sets.kill([int(np.argmin(np.linalg.norm(mesh.centroids() - [1.5 * H, H, H], axis=1)))])
        for backend in (a, b):
            backend.set_alive(alive)
            backend.set_tie(sets.tie)
            backend.advance(30)
        assert_same_state(a, b)                          # seen 4e-14
        assert b.energies().released == pytest.approx(a.energies().released, rel=1e-10)
        assert abs(a.energies().released) > 0             # the kill took energy out
        # Freeing u_z of part of the held face zmin.
        freed = mesh.nodes_of("zmin")[::2]
        for backend in (a, b):
            backend.release_constraint(freed, 2)
            backend.advance(20)
        assert_same_state(a, b)
        assert np.abs(b.nodal_field("displacement")[freed, 2]).max() > 0     # they move now
        with pytest.raises(InputError, match="component"):
            b.release_constraint(freed, 3)


# ---------------------------------------------------------------- the criterion in orchestrated runs
def orchestrated(tmp_path, problem, rules, t_end, dt, backend, stop_after_events=None):
    setup = Setup(problem=problem, rules=rules, t_end=t_end, dt=dt, stop_after_events=stop_after_events)
    return Orchestrator(setup, backend, tmp_path / backend, store=ResultsWriter, progress=False).run()


def strength_rate_bar(rate):
    """A bar of 8 x 1 x 1 cells in uniaxial stress σxx = rate t with free sides: end velocities
    along x and the matching initial velocity field u = ε(t) (x - x_mid), the lateral contraction
    -ν ε(t) (y - y_mid), (z - z_mid) (no acceleration anywhere: no waves)."""
    n = 8
    mesh = box(n * H, H, H, n, 1, 1, cell_type="tet")
    strain_rate = rate / MATERIAL.E
    middle = np.array([0.5 * n * H, 0.5 * H, 0.5 * H])
    gradient = np.diag([strain_rate, -MATERIAL.nu * strain_rate, -MATERIAL.nu * strain_rate])
    loads = (InitialVelocity(lambda points: (points - middle) @ gradient.T),
             PrescribedVelocity("xmin", 0, Constant(-strain_rate * middle[0])),
             PrescribedVelocity("xmax", 0, Constant(strain_rate * (n * H - middle[0]))))
    return Problem(mesh, (MATERIAL,), "solid", loads)


def first_events(tmp_path, problem, rule, t_end, dt, stop_after_events=None):
    """The summaries of the numpy and the FreeFEM runs of ``problem`` with a fresh ``rule()`` each."""
    return [orchestrated(tmp_path, problem, [rule()], t_end, dt, name, stop_after_events)
            for name in ("numpy", "freefem")]


def test_strength_rate_bar_fractures_at_the_same_time(tmp_path):
    needs_freefem()
    rate = 1e13
    # 200 substeps per σc / rate (7.2 µs): well inside the stability limit (0.2 µs).
    dt = MATERIAL.sigma_c / rate / 200
    t_end = 1.5 * (MATERIAL.sigma_c / rate + MATERIAL.tau)
    expected, summary = first_events(tmp_path, strength_rate_bar(rate), lambda: ElementStressRule(("x", "y", "z")),
                                     t_end, dt, stop_after_events=1)
    # The motion is homogeneous and wave-free: both integrate it exactly, so the first event
    # comes at the same substep and the same interpolated time (round-off; 1e-9 leaves room for
    # the solvers' summation order).
    assert summary["first_event_time"] == pytest.approx(expected["first_event_time"], rel=1e-9)
    # The closed form of the ramp, σc/rate + τ/2: the window of a linear ramp is exact.
    assert expected["first_event_time"] == pytest.approx(ramp_fracture_time(rate, MATERIAL.sigma_c, MATERIAL.tau),
                                                         rel=1e-9)


def pulse_strip(amplitude, duration, n):
    """A strip of n x 1 x 1 cells in uniaxial strain (y and z held on the sides) pulled on xmin
    by a rectangular traction pulse of ``duration``."""
    mesh = box(n * H, H, H, n, 1, 1, cell_type="tet")
    loads = (Traction("xmin", tx=Trapezoid(-amplitude, 0.0, duration, 0.0)),
             *(Symmetry(face, comp) for face, comp in (("ymin", 1), ("ymax", 1), ("zmin", 2), ("zmax", 2))))
    return Problem(mesh, (MATERIAL,), "solid", loads)


def test_pulse_threshold_strip_first_event_as_on_numpy(tmp_path):
    needs_freefem()
    tau = MATERIAL.tau
    # A pulse of τ above the threshold σc max(1, τ/T) = σc: criterion (5) is met at the loaded end.
    duration, amplitude = tau, 1.5 * MATERIAL.sigma_c
    travel = duration + 2 * tau
    n = int(np.ceil(0.5 * C_D * travel / H)) + 10           # no reflection back in time (the study's length)
    dt = min(tau, duration) / 100
    expected, summary = first_events(tmp_path, pulse_strip(amplitude, duration, n),
                                     lambda: ElementStressRule(("x",), track_peak=True), travel, dt)
    assert expected["n_events"] > 0 and summary["n_events"] == expected["n_events"]
    # The same discrete system: the same first substep and interpolated time to round-off (the
    # brief's bound is 1 %; 1e-9 leaves room for the summation order), the same peak window.
    assert summary["first_event_time"] == pytest.approx(expected["first_event_time"], rel=1e-9)
    assert summary["first_event_x"] == expected["first_event_x"]
    assert summary["peak_criterion"] == pytest.approx(expected["peak_criterion"], rel=1e-9)


# ---------------------------------------------------------------- refusals
def test_a_hex_mesh_is_refused_with_the_cell_type(tmp_path):
    problem = Problem(box(2 * H, H, H, 2, 1, 1), (MATERIAL,), "solid", box_loads())
    with pytest.raises(InputError, match="mesh.cell_type = 'hex'") as error:
        FreeFemBackend(problem, tmp_path)
    assert "'tet'" in str(error.value)
    # Refused before anything is built, as the run commands ask.
    with pytest.raises(InputError, match="'tet'"):
        FreeFemBackend.refuse_unsupported(problem)
