"""The stable time step (icrit.discrete.timestep): closed forms, and one substep for every backend.

The element bound and the tied limit are checked against a closed form: a strip one cell
high held at u_y on every node, a 1D lumped-mass chain whose two limits are both exactly h/c
(the element eigenvalues themselves against LAPACK and the element eigenvalue theorem in
tests/test_fem.py). Then every built-in case
is set up on small meshes and every backend it runs on must choose the same substep wherever
they solve the same discretisation: numpy and GetDP always (the same Q4 or T3 elements and
lumped masses; GetDP's own implicit scheme does not need the limit, but takes its substep
from it), numpy and FreeFEM on triangles (FreeFEM solves a quad mesh on its two-triangle
split, so its limit is that of the split, which the numpy backend must give on the split).
"""

from __future__ import annotations

import dataclasses
import tempfile

import numpy as np
import pytest
from conftest import require_solver

from icrit.adapters._external import triangulate_cells
from icrit.discrete import fem, timestep
from icrit.errors import InputError
from icrit.model.case import list_cases, load_case
from icrit.model.generators import get_generator
from icrit.model.mesh import Mesh, rectangle
from icrit.run.backend import get_backend
from icrit.run.orchestrator import choose_dt
from icrit.setups import build_setup

E, NU, RHO = 3.3e9, 0.35, 1180.0


# ------------------------------------------------------------------ the held strip: h/c exactly
def held_strip(n_cells: int, cell_type: str = "quad"):
    """A strip of n cells of size h one cell high, plane strain, u_y held on every node: the
    stiffness, node masses and free mask of its assembly, and per cell the matrices and free dofs."""
    h = 1e-3
    mesh = rectangle(n_cells * h, h, n_cells, 1, cell_type=cell_type)
    xy = mesh.points[mesh.cells]
    D = fem.elasticity_matrix(E, NU, "plane_strain")
    ke = fem.element_stiffness(xy, D, cell_type, "plane_strain")
    me = fem.lumped_mass(xy, RHO, cell_type, "plane_strain")
    dofs = fem.cell_dofs(mesh.cells)
    free = np.tile([True, False], mesh.n_nodes)            # u_x free, u_y held
    node_mass = np.bincount(mesh.cells.ravel(), weights=me.ravel(), minlength=mesh.n_nodes)
    return h, fem.assemble(ke, dofs, 2 * mesh.n_nodes), node_mass, free, ke, me, free[dofs]


def wave_speed() -> float:
    return float(np.sqrt(fem.elasticity_matrix(E, NU, "plane_strain")[0, 0] / RHO))


@pytest.mark.parametrize("n_cells", [10, 60])            # 22 free dofs: dense; 122: Lanczos
def test_strip_held_at_u_y_has_the_exact_limit_h_over_c(n_cells):
    h, K, node_mass, free, ke, me, cell_free = held_strip(n_cells)
    exact = h / wave_speed()
    # With u_y held a Q4 is a 1D bar element, ω_e = 2c/h exactly; the bound is lowered by the
    # safe margin 1e-10 and otherwise exact to eigvalsh's round-off (1e-13 leaves room for it).
    bound = timestep.element_bound(ke, me, cell_free=cell_free)
    assert bound == pytest.approx(exact * (1 - timestep.SAFE_MARGIN), rel=1e-13)
    assert timestep.element_bound(ke, me, cell_free=cell_free, margin=0.0) == pytest.approx(exact, rel=1e-13)
    # The free-free lumped chain's highest mode (neighbours in opposite phase) has ω = 2c/h
    # too, so the tied limit is h/c: to round-off from the dense path, to Lanczos' 1e-10 (rounded
    # up, so never above h/c beyond round-off) on the longer strip.
    tied = timestep.tied_limit(K, node_mass, free)
    assert tied == pytest.approx(exact, rel=1e-13 if n_cells == 10 else 2e-10)
    assert tied <= exact * (1 + 1e-13)
    assert bound <= tied
    # With u_y left in, the unconstrained quad's largest mode (Poisson coupling, shear) gives a
    # bound well below h/c (0.806 h/c at ν = 0.35): leaving the held dofs out gives the strip its limit.
    assert timestep.element_bound(ke, me) < 0.85 * exact


def test_cells_of_one_kind_and_pattern_share_an_eigenproblem():
    # The grouping by kind and free-dof pattern gives the value of the cell-by-cell computation.
    h, _, _, _, ke, me, cell_free = held_strip(6)
    cell_free = cell_free.copy()
    cell_free[2] = True                                    # one cell with its u_y free
    one_by_one = timestep.element_eigenvalues(ke, me, cell_free).max()
    grouped = timestep.largest_element_eigenvalue(ke[:1], me[:1], np.zeros(6, dtype=np.int64), cell_free)
    # Every cell of a uniform strip has the same matrices (to round-off), so kind 0 stands for all.
    assert grouped == pytest.approx(one_by_one, rel=1e-12)
    assert timestep.largest_element_eigenvalue(ke[:0], me[:0], np.zeros(0, dtype=np.int64)) == 0.0


def test_tied_limit_matrix_free_equals_assembled():
    h, K, node_mass, free, *_ = held_strip(60, "tri")
    assembled = timestep.tied_limit(K, node_mass, free)
    matrix_free = timestep.tied_limit(lambda x: K @ x, node_mass, free)
    # The same operator and the same seeded start vector: the same Lanczos run, to round-off.
    assert matrix_free == pytest.approx(assembled, rel=1e-12)
    assert timestep.tied_limit(K, node_mass, np.zeros_like(free)) == np.inf


# ------------------------------------------------------------------ one substep on every backend
#: Every built-in case: overrides that make its mesh small (a second or two per backend), and
#: the backends it runs on.
SMALL = {
    "freund": (["loads.face.history.amplitude=70e6", "study.size=0.005", "mesh.cells_per_d=1"],
               ("numpy", "getdp", "freefem")),
    "pmma-ballistic": (["mesh.cells_per_d=1"], ("numpy",)),                 # contact
    "pmma-crack-speed": (["mesh.cells_per_d=1", "mesh.coarse_size=0.01", "mesh.fine_length=0.005",
                          "mesh.growth=1.5", "fracture.tip.mirror=false"], ("numpy",)),   # a static preload
    "pulse-threshold": (["mesh.nx=40"], ("numpy", "getdp", "freefem")),
    "ravi-chandar-knauss": (["mesh.cells_per_d=1", "mesh.coarse_size=0.02", "mesh.fine_length=0.004",
                             "mesh.growth=1.5", "fracture.tip.mirror=false"], ("numpy", "getdp", "freefem")),
    # The same problem at another load level: numpy only.
    "ravi-chandar-knauss-experimental-k": (["mesh.cells_per_d=1", "mesh.coarse_size=0.02", "mesh.fine_length=0.004",
                                            "mesh.growth=1.5"], ("numpy",)),
    "smart1-crater": (["mesh.fracture_radius=1.0", "mesh.fracture_depth=0.5", "time.end=2e-4",
                       "mesh.coarse_size=0.3", "mesh.growth=1.5"], ("numpy", "freefem")),   # axisymmetric
    "spall": ([], ("numpy", "getdp", "freefem")),
    "strength-rate": ([], ("numpy", "getdp", "freefem")),
    # Solids: hexahedra on numpy and GetDP; their tetrahedra (below) on every backend.
    "strength-rate-3d": ([], ("numpy", "getdp")),
    "pulse-threshold-3d": (["mesh.nx=40"], ("numpy", "getdp")),
    # Solid impacts: contact in 3D is the numpy backend's.
    "pmma-ballistic-3d": (["mesh.width=8e-3", "mesh.thickness=2e-3"], ("numpy",)),
    "smart1-oblique": (["mesh.fracture_radius=0.6", "mesh.fracture_depth=0.3", "time.end=0.04e-3"], ("numpy",)),
}

#: The backends of a case's variant on the other cell type, where they differ from the case's.
OTHER_CELL = {"strength-rate-3d": ("numpy", "getdp", "freefem"), "pulse-threshold-3d": ("numpy", "getdp", "freefem")}

#: Relative agreement of the substeps of two backends on the same discretisation. The element
#: bound is eigvalsh of the same element matrices (the numpy backend's are shared by cells whose
#: shapes agree to 2^-40, so they differ from the others' by ~1e-12) and the tied limit a
#: Lanczos estimate to 1e-10 relative, rounded up: two estimates within 2e-10 of each other.
SAME = 1e-9


def _variants():
    """(case, overrides) of every case, and of its triangle mesh where the case offers one."""
    for name in sorted(SMALL):
        overrides, backends = SMALL[name]
        yield pytest.param(name, overrides, backends, id=name)
        mesh = load_case(name).data["mesh"]
        # The cell type is a key of a meshed file and of the generators that declare it.
        cell = mesh["cell"] if not mesh["generator"] or "cell" in get_generator(mesh["generator"]).keys else None
        if cell is not None:
            other = "tet" if cell == "hex" else "tri"
            yield pytest.param(name, overrides + [f'mesh.cell="{other}"'], OTHER_CELL.get(name, backends),
                               id=f"{name}-{other}")


def test_every_case_is_covered():
    assert set(SMALL) == set(list_cases())


def on_triangles(problem):
    """The problem on the two-triangle split of its quads, each cut along its diagonal 0-2 as the
    FreeFEM backend cuts it (triangles, groups, materials and ties carried over)."""
    mesh = problem.mesh
    triangles, owner = triangulate_cells(mesh)
    groups = {name: np.flatnonzero(np.isin(owner, cells)) for name, cells in mesh.cell_groups.items()}
    split = Mesh(mesh.points, triangles, "tri", edge_groups=mesh.edge_groups, cell_groups=groups,
                 node_groups=mesh.node_groups)
    return dataclasses.replace(problem, mesh=split, material_of_cell=problem.material_of_cell[owner])


def substeps(setup, name: str) -> dict:
    """``choose_dt`` and both limits of backend ``name`` on ``setup``."""
    with get_backend(name)(setup.problem, tempfile.mkdtemp()) as backend:
        return {"choose_dt": choose_dt(setup, backend), "tied": backend.critical_dt(),
                "element": backend.critical_dt(released=True)}


def assert_same(a: dict, b: dict, what: str) -> None:
    for key in a:
        assert b[key] == pytest.approx(a[key], rel=SAME), f"{what}: {key}"


@pytest.mark.parametrize("case, overrides, backends", list(_variants()))
def test_backends_choose_the_same_substep(case, overrides, backends):
    setup = build_setup(load_case(case, overrides))
    for name in ("getdp", "freefem"):
        if name in backends:
            require_solver(name)
        else:
            # The backends the table leaves out refuse the problem (and are not compared).
            with pytest.raises(InputError):
                get_backend(name)(setup.problem, tempfile.mkdtemp())
    reference = substeps(setup, "numpy")
    if "getdp" in backends:
        assert_same(reference, substeps(setup, "getdp"), f"{case}: getdp against numpy")
    if "freefem" in backends:
        freefem = substeps(setup, "freefem")
        if setup.problem.mesh.cell_type in ("tri", "tet"):
            assert_same(reference, freefem, f"{case}: freefem against numpy")
        else:
            # On quads FreeFEM solves the two-triangle split (its limit differs from the Q4 one):
            # that is the numpy backend's limit on the split.
            split = dataclasses.replace(setup, problem=on_triangles(setup.problem))
            assert_same(substeps(split, "numpy"), freefem, f"{case}: freefem against numpy on the split")
