"""Three-dimensional problems (``analysis = "solid"``): the problem, its loads and their nodal form.

Every expected value is a closed form or an exact identity: the consistent forces of a
uniform pressure or traction sum to the load times the loaded area, and on a uniform grid of
hexahedra each node of a face takes the area of its quarter-tiles; lumped masses sum to
ρ times the volume; constraint masks hold exactly the nodes of their planes.
"""

from __future__ import annotations

import numpy as np
import pytest

from icrit.discrete import fem, fem3d
from icrit.discrete.dofs import DOF_FIXED, DOF_FREE, DOF_LOADED, cell_free_dofs, dof_codes, site_dofs
from icrit.discrete.loading import DISPLACEMENT, VELOCITY, LoadModel
from icrit.errors import InputError
from icrit.model.contact import Contact
from icrit.model.loads import (
    Constant,
    InitialDisplacement,
    InitialVelocity,
    PrescribedDisplacement,
    PrescribedVelocity,
    Pressure,
    Ramp,
    Symmetry,
    Traction,
)
from icrit.model.materials import ANALYSES, Material, dimension, get_material
from icrit.model.mesh import rectangle
from icrit.model.problem import Problem
from icrit.model.viscosity import BulkViscosity
from icrit.model.volume_mesh import box

BASALT = get_material("basalt")
#: The box of every test: unequal sides and counts, so that no two directions look alike.
LX, LY, LZ, NX, NY, NZ = 2.0, 1.5, 0.5, 4, 3, 2
CELL_TYPES = ("hex", "tet")
#: Relative round-off of sums of a few hundred nodal forces or masses (each a product of a few
#: rounded numbers): far above 1e-16 per term, far below any error of a wrong weight.
ROUND_OFF = 1e-12


def solid_box(cell_type: str = "hex"):
    return box(LX, LY, LZ, NX, NY, NZ, cell_type=cell_type)


def solid(loads=(), cell_type: str = "hex", **kwargs) -> Problem:
    return Problem(solid_box(cell_type), (BASALT,), "solid", tuple(loads), **kwargs)


def nodes_at(mesh, axis: int, value: float) -> np.ndarray:
    """The nodes whose coordinate ``axis`` is ``value`` (the grid's planes are exact in floating point)."""
    return np.flatnonzero(mesh.points[:, axis] == value)


# ------------------------------------------------------------------ the problem
def test_solid_is_an_analysis_of_three_dimensions():
    assert "solid" in ANALYSES and dimension("solid") == 3
    problem = solid()
    assert problem.dim == 3 and problem.thickness == 1.0
    assert problem.features() == {"solid": "a 3D (solid) analysis"}
    assert problem.material_of_cell.shape == (problem.mesh.n_cells,)
    flat = Problem(rectangle(1.0, 1.0, 2, 2), (BASALT,), "plane_strain")
    assert flat.dim == 2 and "solid" not in flat.features()
    # The 3D elasticity matrix and its six stress components, where the analysis names them.
    assert fem.n_stress_components("solid") == fem3d.N_STRESS_3D == 6
    assert np.array_equal(fem.elasticity_matrix(BASALT.E, BASALT.nu, "solid"),
                          fem3d.elasticity_matrix_3d(BASALT.E, BASALT.nu))


def _contact():
    return Contact([[0, 1], [1, 2]], [3], name="pad")


@pytest.mark.parametrize("build, field, allowed", [
    (lambda: Problem(rectangle(1.0, 1.0, 2, 2), (BASALT,), "solid"), "problem.mesh", "a VolumeMesh"),
    (lambda: Problem(solid_box(), (BASALT,), "plane_strain"), "problem.analysis", "'solid' for a VolumeMesh"),
    (lambda: Problem(solid_box(), (BASALT,), "axisymmetric"), "problem.analysis", "'solid' for a VolumeMesh"),
    (lambda: solid(thickness=2.0), "problem.thickness", "1.0 in 3D runs"),
    (lambda: solid(thickness=float("nan")), "problem.thickness", "a finite thickness"),
    (lambda: solid(contacts=(_contact(),)), "problem.contacts", "3D .* do not have contact yet"),
    (lambda: solid(viscosity=BulkViscosity()), "problem.viscosity", "3D .* do not have bulk viscosity yet"),
    (lambda: solid((Symmetry("zmin", 3),)), r"problem.loads\[0\].component", r"0 \(x\), 1 \(y\) or 2 \(z\) in 3D"),
    (lambda: solid((Pressure("xmax", Constant(1.0)), PrescribedVelocity("xmin", -1, Constant(1.0)))),
     r"problem.loads\[1\].component", "in 3D runs"),
    (lambda: Problem(rectangle(1.0, 1.0, 2, 2), (BASALT,), "plane_strain", (Symmetry("bottom", 2),)),
     r"problem.loads\[0\].component", r"0 \(x or r\) or 1 \(y or z\) in 2D runs"),
    (lambda: Problem(rectangle(1.0, 1.0, 2, 2), (BASALT,), "plane_stress",
                     (PrescribedDisplacement("left", 2, Constant(0.0)),)),
     r"problem.loads\[0\].component", "in 2D runs"),
    (lambda: Problem(rectangle(1.0, 1.0, 2, 2), (BASALT,), "plane_strain", (Traction("top", tz=Constant(1.0)),)),
     r"problem.loads\[0\].tz", "None in 2D runs"),
    (lambda: solid((Pressure("xmaxx", Constant(1.0)),)), r"problem.loads\[0\].group",
     r"a face group of the mesh \(did you mean 'xmax'.*\?\): xmax, xmin, ymax, ymin, zmax, zmin"),
    # A cell group is a group of the mesh, but no surface to load.
    (lambda: solid((Traction("all", tx=Constant(1.0)),)), r"problem.loads\[0\].group", "a face group"),
    (lambda: solid((Symmetry("zmni", 2),)), r"problem.loads\[0\].group", "did you mean 'zmin'"),
    (lambda: solid((InitialVelocity((0.0, 0.0, 1.0), group="top"),)), r"problem.loads\[0\].group",
     "a node, boundary or cell group"),
    (lambda: Problem(rectangle(1.0, 1.0, 2, 2), (BASALT,), "plane_strain", (Pressure("xmax", Constant(1.0)),)),
     r"problem.loads\[0\].group", "an edge group of the mesh: bottom, left, right, top"),
])
def test_bad_problems_are_refused_naming_the_field(build, field, allowed):
    with pytest.raises(InputError, match=f"^{field} = .*{allowed}"):
        build()


def test_vectors_of_the_wrong_dimension_are_refused_by_name():
    # A 2D velocity on a 3D mesh, and a 2D displacement field: named, not a numpy broadcast error.
    with pytest.raises(InputError, match=r"^initial_velocity = \(2,\) .*shape \(3,\)"):
        LoadModel(solid((InitialVelocity((1.0, 0.0)),)))
    mesh = solid_box()
    with pytest.raises(InputError, match=rf"^initial_displacement = .*shape \({mesh.n_nodes}, 3\)"):
        InitialDisplacement(np.zeros((mesh.n_nodes, 2))).evaluate(mesh.points)
    # dof_codes of 3D masks refuses 2D ones (a forgotten dim=3), naming the argument.
    with pytest.raises(InputError, match=r"^loaded = .*3 components per node"):
        dof_codes(np.arange(4), np.ones(4), loaded=np.zeros((4, 2), dtype=bool), dim=3)
    with pytest.raises(InputError, match="^dim = 0"):
        site_dofs(np.arange(3), dim=0)


# ------------------------------------------------------------------ loads
@pytest.mark.parametrize("cell_type", CELL_TYPES)
def test_uniform_pressure_sums_to_pressure_times_area_against_the_normal(cell_type):
    p = 3.0e6
    problem = solid((Pressure("xmax", Constant(p)),), cell_type)
    mesh, loads = problem.mesh, LoadModel(problem)
    assert loads.dim == 3 and loads.schedule.n_terms == 1
    force = loads.pattern.forces(0.0, mesh.n_nodes)
    assert force.shape == (mesh.n_nodes, 3)
    total = force.sum(axis=0)
    assert total[0] == pytest.approx(-p * LY * LZ, rel=ROUND_OFF)
    # The faces of x = LX have normals along x exactly (their diagonals have no x part): no y or z.
    assert np.all(force[:, 1:] == 0.0)
    on_face = nodes_at(mesh, 0, LX)
    assert np.all(force[on_face, 0] < 0.0)                      # pushes into the body, along -x
    assert np.all(force[np.setdiff1d(np.arange(mesh.n_nodes), on_face)] == 0.0)
    # Every component of every node of a loaded face carries an entry (its work is booked).
    assert np.array_equal(np.flatnonzero(loads.loaded.any(axis=1)), on_face) and loads.loaded[on_face].all()
    # The dense patterns are the same forces, dof 3 n + c.
    assert loads.patterns.shape == (3 * mesh.n_nodes, 1)
    assert np.array_equal(loads.patterns[:, 0] * p, force.ravel())
    if cell_type == "hex":
        # Each node of a uniform quadrilateral grid takes a quarter of each of its faces:
        # p hy hz times 1/2 per grid line it sits at the end of (corner 1/4, edge 1/2, interior 1).
        hy, hz = LY / NY, LZ / NZ
        y, z = mesh.points[on_face, 1], mesh.points[on_face, 2]
        share = np.where((y == 0) | (y == LY), 0.5, 1.0) * np.where((z == 0) | (z == LZ), 0.5, 1.0)
        np.testing.assert_allclose(force[on_face, 0], -p * hy * hz * share, rtol=ROUND_OFF)


@pytest.mark.parametrize("cell_type", CELL_TYPES)
def test_uniform_traction_sums_to_its_vector_times_area(cell_type):
    tx, ty, tz = 1.0e6, -2.5e6, 4.0e5
    problem = solid((Traction("ymin", tx=Constant(tx), ty=Constant(ty), tz=Ramp(tz)),), cell_type)
    mesh, loads = problem.mesh, LoadModel(problem)
    # One pattern per time function, each along its own axis.
    assert loads.schedule.n_terms == 3 and sorted(set(loads.pattern.comp.tolist())) == [0, 1, 2]
    per_term = loads.patterns.reshape(mesh.n_nodes, 3, 3).sum(axis=0)      # [component, term]
    area = LX * LZ
    np.testing.assert_allclose(per_term, area * np.eye(3), rtol=ROUND_OFF, atol=ROUND_OFF * area)
    # The ramp tz t is worth tz at t = 1 s.
    np.testing.assert_allclose(loads.pattern.forces(1.0, mesh.n_nodes).sum(axis=0), area * np.array([tx, ty, tz]),
                               rtol=ROUND_OFF)
    assert np.array_equal(np.flatnonzero(loads.loaded.any(axis=1)), nodes_at(mesh, 1, 0.0))


@pytest.mark.parametrize("cell_type", CELL_TYPES)
def test_constraints_groups_and_initial_fields_have_three_components(cell_type):
    v0 = np.array([1.0, -2.0, 3.0])
    problem = solid((Symmetry("zmin", 2), PrescribedVelocity("xmin", 0, Constant(5.0)),
                     PrescribedDisplacement("ymax", 1, Ramp(1e-3)),
                     InitialVelocity(tuple(v0)),
                     InitialVelocity(lambda p: np.column_stack([p[:, 2], p[:, 0], -p[:, 1]]), group="zmax"),
                     InitialDisplacement(lambda p: 1e-6 * p)), cell_type)
    mesh, loads = problem.mesh, LoadModel(problem)
    n = mesh.n_nodes
    for name in ("fixed", "symmetry", "axis", "loaded", "node_group", "initial_velocity"):
        assert getattr(loads, name).shape == (n, 3), name
    # Symmetry("zmin", 2) holds exactly the z component of the nodes of z = 0.
    assert np.array_equal(np.flatnonzero(loads.fixed[:, 2]), nodes_at(mesh, 2, 0.0))
    assert not loads.fixed[:, :2].any() and not loads.axis.any()
    # Prescribed groups, in order: velocity of x on x = 0, displacement of y on y = LY.
    assert loads.group_kind.tolist() == [VELOCITY, DISPLACEMENT]
    expected = np.full((n, 3), -1)
    expected[nodes_at(mesh, 0, 0.0), 0] = 0
    expected[nodes_at(mesh, 1, LY), 1] = 1
    assert np.array_equal(loads.node_group, expected)
    # Initial velocity: the constant vector, overridden by the field on the nodes of z = LZ.
    top = nodes_at(mesh, 2, LZ)
    rest = np.setdiff1d(np.arange(n), top)
    assert np.array_equal(loads.initial_velocity[rest], np.tile(v0, (len(rest), 1)))
    p = mesh.points[top]
    assert np.array_equal(loads.initial_velocity[top], np.column_stack([p[:, 2], p[:, 0], -p[:, 1]]))
    assert loads.initial_displacement.evaluate(mesh.points).shape == (n, 3)
    assert not loads.loaded.any() and loads.patterns.shape == (3 * n, 0)
    # The dof codes of these masks, three per site: z held on z = 0, x and y driven by their groups.
    codes = dof_codes(problem.tie, fem.node_masses(problem), loaded=loads.loaded, fixed=loads.fixed,
                      group=loads.node_group, dim=3).reshape(n, 3)
    assert np.array_equal(codes[:, 2], np.where(loads.fixed[:, 2], DOF_FIXED, DOF_FREE))
    assert np.array_equal(codes[:, :2], np.where(expected[:, :2] >= 0, expected[:, :2], DOF_FREE))
    # Per cell, interleaved as fem3d's element matrices (dof 3 n + c of each of its nodes).
    free = cell_free_dofs(mesh.cells, codes.ravel(), dim=3)
    moving = np.isin(codes, (DOF_FREE, DOF_LOADED)).ravel()
    assert np.array_equal(free, moving[fem3d.cell_dofs3d(mesh.cells)])


def test_dof_codes_of_tied_sites_in_3d():
    # Nodes 0 and 1 on site 0, node 2 on site 1, site 2 without mass: the 2D rules, three per site.
    codes = dof_codes(np.array([0, 0, 1]), np.array([1.0, 2.0, 0.0]),
                      loaded=np.array([[True, False, False], [False, False, False], [False, False, True]]),
                      fixed=np.array([[False, False, False], [False, True, False], [False, False, False]]),
                      group=np.array([[-1, -1, -1], [-1, -1, -1], [-1, 0, -1]]), dim=3)
    assert codes.tolist() == [DOF_LOADED, DOF_FIXED, DOF_FREE, DOF_FREE, 0, DOF_LOADED] + [DOF_FIXED] * 3


# ------------------------------------------------------------------ masses
@pytest.mark.parametrize("cell_type", CELL_TYPES)
def test_node_masses_of_a_solid_sum_to_density_times_volume(cell_type):
    problem = solid(cell_type=cell_type)
    mass = fem.node_masses(problem)
    assert mass.shape == (problem.mesh.n_nodes,) and np.all(mass > 0)
    assert mass.sum() == pytest.approx(BASALT.rho * LX * LY * LZ, rel=ROUND_OFF)
    # Two materials and dead cells: Σ ρ_e V_e over the live cells.
    light = Material("light", rho=1000.0, E=1e9, nu=0.25, sigma_c=1e6, K_IC=1e6, tau=1e-6)
    mesh = problem.mesh
    upper = (mesh.centroids()[:, 2] > LZ / 2).astype(np.int64)
    two = Problem(mesh, (BASALT, light), "solid", material_of_cell=upper)
    alive = mesh.centroids()[:, 0] < LX / 2
    expected = (np.where(upper == 1, light.rho, BASALT.rho) * mesh.cell_volumes())[alive].sum()
    assert fem.node_masses(two, alive).sum() == pytest.approx(expected, rel=ROUND_OFF)
    assert np.array_equal(fem.node_masses(two, alive), fem3d.node_masses3d(
        mesh, np.where(upper == 1, light.rho, BASALT.rho) * alive))
