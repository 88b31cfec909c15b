"""The numpy backend on solid (3D) meshes: hexahedra and tetrahedra, three dofs per site.

Closed forms and exact identities: the stability limit h/c_d of a uniaxial-strain column
(the lumped-mass chain has ω_max = 2c/h); a slab of hexahedra one cell thick with u_z held
on both faces is the plane-strain Q4 mesh (same stiffness, same lumped masses per
thickness), so it steps to the same displacements, stresses and energies; exact discrete
energy conservation of the leapfrog scheme; the threaded kernel follows the serial one.
"""

from __future__ import annotations

import numba
import numpy as np
import pytest
from test_numpy_backend import MATERIAL, SAFETY, H, NumpyBackend, P, smooth_velocity

from icrit.errors import InputError, UnknownNameError
from icrit.model.loads import Constant, InitialVelocity, Pressure, Symmetry, Trapezoid
from icrit.model.mesh import rectangle
from icrit.model.problem import Problem
from icrit.model.volume_mesh import box

C_D = MATERIAL.c_d("plane_strain")              # sqrt((λ+2μ)/ρ): the dilatational speed in 3D too


def solid(mesh, loads=(), tmp_path=".", **options):
    return NumpyBackend(Problem(mesh, (MATERIAL,), "solid", tuple(loads)), tmp_path, options)


def velocity_3d(points):
    x, y, z = (points[:, i] / H for i in range(3))
    return np.column_stack([np.sin(0.7 * x + 0.3 * y), np.cos(0.4 * x - 0.9 * z), np.sin(0.5 * y + 0.6 * z)])


def without_drift(mesh, backend_factory, field):
    # Without net momentum: a drifting body would add the round-off of K applied to an ever
    # larger rigid displacement.
    probe = backend_factory()
    m = probe._node_mass
    v = field(mesh.points)
    return lambda points: field(points) - (m @ v) / m.sum()


# ------------------------------------------------------------------ stability and energy
@pytest.mark.parametrize("cell_type", ["hex", "tet"])
def test_stability_limit_of_a_uniaxial_strain_column(tmp_path, cell_type):
    mesh = box(30 * H, H, H, 30, 1, 1, cell_type=cell_type)
    holds = [Symmetry(face, comp) for face, comp in (("ymin", 1), ("ymax", 1), ("zmin", 2), ("zmax", 2))]
    backend = solid(mesh, holds, tmp_path)
    if cell_type == "hex":
        # Held laterally, the column is a 1D chain with lumped masses: ω_max = 2 c_d / h, so
        # 2/ω_max = h / c_d. Lanczos converges to 1e-10; the estimate is rounded to the safe side.
        assert backend.critical_dt() == pytest.approx(H / C_D, rel=1e-8)
    # Tetrahedra are stiffer per lumped mass than the chain: never above it.
    assert backend.critical_dt() <= H / C_D * (1 + 1e-14)
    assert backend.critical_dt(released=True) <= backend.critical_dt()


@pytest.mark.parametrize("cell_type", ["hex", "tet"])
def test_free_vibration_conserves_the_leapfrog_energy(tmp_path, cell_type):
    mesh = box(5 * H, 4 * H, 3 * H, 5, 4, 3, cell_type=cell_type)
    field = without_drift(mesh, lambda: solid(mesh, tmp_path=tmp_path), velocity_3d)
    backend = solid(mesh, [InitialVelocity(field)], tmp_path)
    backend.start(SAFETY * backend.critical_dt())
    e0 = backend.energies()
    assert e0.strain == 0.0 and e0.kinetic > 0
    backend.advance(1500)
    middle = backend.energies()
    backend.advance(1500)
    e1 = backend.energies()
    assert middle.strain > 0.1 * e0.kinetic                # energy is exchanged
    # The leapfrog energy is conserved exactly up to round-off (3000 substeps: ~1e-14 seen).
    assert e1.conserved == pytest.approx(e0.conserved, rel=1e-12)
    assert backend.nodal_field("displacement").shape == (mesh.n_nodes, 3)


# ------------------------------------------------------------------ the plane-strain slab
def test_a_slab_held_in_z_is_the_plane_strain_mesh(tmp_path):
    # One hexahedron through the thickness, u_z = 0 on both faces, loads independent of z:
    # the 2×2×2 hexahedron reduces to the 2×2 Q4 in plane strain and each of its nodes carries
    # half the Q4 node's mass per thickness, so the slab steps like the Q4 mesh of thickness H.
    pulse = Trapezoid(P, 3 * H / C_D, 5 * H / C_D, 3 * H / C_D)
    flat = rectangle(8 * H, 4 * H, 8, 4)
    plane = NumpyBackend(Problem(flat, (MATERIAL,), "plane_strain",
                                 (Pressure("right", pulse), Symmetry("left", 0), InitialVelocity(smooth_velocity)),
                                 thickness=H), tmp_path)
    slab_mesh = box(8 * H, 4 * H, H, 8, 4, 1)

    def slab_velocity(points):
        return np.column_stack([smooth_velocity(points[:, :2]), np.zeros(len(points))])

    slab = solid(slab_mesh, [Pressure("xmax", pulse), Symmetry("xmin", 0), Symmetry("zmin", 2), Symmetry("zmax", 2),
                             InitialVelocity(slab_velocity)], tmp_path)
    slab.watch(None, ("xx", "yy", "xy", "zz"))
    plane.watch(None, ("xx", "yy", "xy"))
    dt = SAFETY * min(plane.critical_dt(), slab.critical_dt())
    for backend in (plane, slab):
        backend.start(dt)
        backend.advance(200)
    # Each slab node above the Q4 node at its (x, y).
    index = {tuple(np.round(p / H, 6)): i for i, p in enumerate(flat.points)}
    below = np.array([index[tuple(np.round(p[:2] / H, 6))] for p in slab_mesh.points])
    u2, u3 = plane.nodal_field("displacement"), slab.nodal_field("displacement")
    # The same sums in another order (three dofs a site, 24-entry element rows): round-off.
    np.testing.assert_allclose(u3[:, :2], u2[below], rtol=0, atol=1e-12 * np.abs(u2).max())
    assert np.all(u3[:, 2] == 0.0)
    s2, s3 = plane.element_stress(), slab.element_stress()
    np.testing.assert_allclose(s3[:, :3], s2, rtol=0, atol=1e-11 * np.abs(s2).max())
    # Plane strain: σzz = ν (σxx + σyy).
    np.testing.assert_allclose(s3[:, 3], MATERIAL.nu * (s2[:, 0] + s2[:, 1]), rtol=0, atol=1e-11 * np.abs(s2).max())
    e2, e3 = plane.energies(), slab.energies()
    # Sums over the same terms in another order (by site and by dof lane): round-off.
    for name in ("kinetic", "strain", "external"):
        assert getattr(e3, name) == pytest.approx(getattr(e2, name), rel=1e-11), name


# ------------------------------------------------------------------ threads, fields, errors
@pytest.mark.skipif(numba.config.NUMBA_NUM_THREADS < 2, reason="the machine has one core")
# The threaded kernel of each cell shape compiles in ~5-10 s on a cold cache: the default run
# compiles the threaded plane one only (tests/test_threads.py), the long run these.
@pytest.mark.long
@pytest.mark.parametrize("cell_type", ["hex", "tet"])
def test_threaded_solid_kernel_follows_the_serial_one(tmp_path, cell_type):
    mesh = box(6 * H, 5 * H, 4 * H, 6, 5, 4, cell_type=cell_type)
    loads = [Pressure("xmax", Constant(P)), Symmetry("zmin", 2), InitialVelocity(velocity_3d)]
    runs = {}
    for threads in (1, 2):
        backend = solid(mesh, loads, tmp_path, threads=threads)
        backend.watch(None, ("xx", "yy", "zz", "xy"))
        backend.start(0.8 * backend.critical_dt())
        backend.advance(120)
        runs[threads] = (backend.nodal_field("displacement"), backend.element_stress().copy(), backend.energies())
    # The seam sums and energies in another order: round-off (~1e-15 seen).
    for a, b in zip(runs[1][:2], runs[2][:2], strict=True):
        np.testing.assert_allclose(b, a, rtol=0, atol=1e-11 * np.abs(a).max())
    assert runs[2][2].conserved == pytest.approx(runs[1][2].conserved, rel=1e-11)


def test_solid_stress_components_and_bad_components(tmp_path):
    mesh = box(2 * H, 2 * H, 2 * H, 2, 2, 2)
    backend = solid(mesh, [InitialVelocity(velocity_3d)], tmp_path)
    backend.watch(None, ("xx", "yy", "zz", "yz", "xz", "xy"))
    backend.start(SAFETY * backend.critical_dt())
    backend.advance(5)
    assert backend.element_stress().shape == (8, 6)
    assert backend.cell_field("stress").shape == (8, 6)
    with pytest.raises(UnknownNameError, match="zz"):
        backend.watch(None, ("tt",))
    with pytest.raises(InputError, match="component"):
        backend.constraint_force(np.array([0]), 3)


def test_one_point_hexahedra_are_softer_and_conserve_energy(tmp_path):
    # The one-point hexahedron with its hourglass control is the incompatible-mode element on a
    # box of cubes: its energy is the full element's minimised over the incompatible modes, so
    # no eigenvalue of M⁻¹K exceeds the full element's and the stability limit is not smaller.
    mesh = box(5 * H, 4 * H, 3 * H, 5, 4, 3)
    field = without_drift(mesh, lambda: solid(mesh, tmp_path=tmp_path), velocity_3d)
    full = solid(mesh, [InitialVelocity(field)], tmp_path)
    one = solid(mesh, [InitialVelocity(field)], tmp_path, solid_integration="one_point")
    # Lanczos estimates to 1e-10, rounded to the safe side.
    assert one.critical_dt() >= full.critical_dt() * (1 - 1e-9)
    one.start(SAFETY * one.critical_dt())
    e0 = one.energies()
    one.advance(2000)
    e1 = one.energies()
    assert e1.strain > 0.01 * e0.kinetic
    # Exact leapfrog energy conservation (round-off; ~1e-14 seen).
    assert e1.conserved == pytest.approx(e0.conserved, rel=1e-12)
    with pytest.raises(InputError, match="solid_integration"):
        solid(mesh, tmp_path=tmp_path, solid_integration="reduced")
