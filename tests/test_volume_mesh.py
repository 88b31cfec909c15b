"""3D meshes (icrit.model.volume_mesh): the box generator's cells and faces, volumes, and bad input.

Expected values are exact identities of the box's geometry: its volume, the areas and outward
normals of its six sides, and the face-to-face matching of a conforming tetrahedral split.
"""

from __future__ import annotations

import numpy as np
import pytest

from icrit.errors import InputError, UnknownNameError
from icrit.model.volume_mesh import (
    HEX_CORNERS,
    TET_FACES,
    VolumeMesh,
    box,
    hex_jacobian_determinants,
    hex_volumes,
)

LX, LY, LZ = 3.0, 2.0, 1.5
ORIGIN = np.array([1.0, -2.0, 0.5])
#: Outward normal and the coordinate of each side of the box.
SIDES = {"xmin": ((-1, 0, 0), 0, ORIGIN[0]), "xmax": ((1, 0, 0), 0, ORIGIN[0] + LX),
         "ymin": ((0, -1, 0), 1, ORIGIN[1]), "ymax": ((0, 1, 0), 1, ORIGIN[1] + LY),
         "zmin": ((0, 0, -1), 2, ORIGIN[2]), "zmax": ((0, 0, 1), 2, ORIGIN[2] + LZ)}
CELL_TYPES = ("hex", "tet")


def make_box(cell_type):
    return box(LX, LY, LZ, 4, 3, 2, origin=tuple(ORIGIN), cell_type=cell_type)


def face_vectors(points, faces):
    """Area-weighted normals of plane faces: half the cross product of the diagonals of a
    quadrilateral, of two edges of a triangle (exact areas for plane faces)."""
    x = points[faces]
    if faces.shape[1] == 4:
        return 0.5 * np.cross(x[:, 2] - x[:, 0], x[:, 3] - x[:, 1])
    return 0.5 * np.cross(x[:, 1] - x[:, 0], x[:, 2] - x[:, 0])


@pytest.mark.parametrize("cell_type", CELL_TYPES)
def test_box_counts_volume_and_sizes(cell_type):
    m = make_box(cell_type)
    per_hex = 6 if cell_type == "tet" else 1
    assert (m.n_nodes, m.n_cells, m.nodes_per_cell) == (5 * 4 * 3, 24 * per_hex, 8 if cell_type == "hex" else 4)
    # Round-off: a sum of 24 (or 144) products of exact grid spacings.
    assert m.cell_volumes().sum() == pytest.approx(LX * LY * LZ, rel=1e-13)
    assert np.all(m.cell_volumes() > 0)
    # The shortest edge of every cell is the smallest grid spacing, LY / 3 (round-off of linspace).
    assert np.allclose(m.cell_sizes(), min(LX / 4, LY / 3, LZ / 2), rtol=0, atol=1e-14)
    # The mean of the cells' centroids, weighted by volume, is the box's centre (round-off).
    centre = (m.centroids() * m.cell_volumes()[:, None]).sum(axis=0) / m.cell_volumes().sum()
    assert np.allclose(centre, ORIGIN + 0.5 * np.array([LX, LY, LZ]), rtol=0, atol=1e-13)
    assert np.array_equal(m.cell_groups["all"], np.arange(m.n_cells))


@pytest.mark.parametrize("cell_type", CELL_TYPES)
def test_box_faces_are_outward_and_cover_the_surface(cell_type):
    m = make_box(cell_type)
    total = 0.0
    for name, (normal, axis, coordinate) in SIDES.items():
        faces = m.faces_of(name)
        # Every node of the side's faces lies in the side's plane (exact grid coordinates).
        assert np.all(m.points[faces][..., axis] == coordinate)
        vectors = face_vectors(m.points, faces)
        areas = np.linalg.norm(vectors, axis=1)
        # Outward: each face's right-hand normal is the side's outward normal (round-off).
        assert np.allclose(vectors / areas[:, None], normal, rtol=0, atol=1e-14)
        sizes = [LX, LY, LZ]
        side_area = np.prod([s for a, s in enumerate(sizes) if a != axis])
        assert areas.sum() == pytest.approx(side_area, rel=1e-13)        # round-off of a short sum
        total += areas.sum()
        # No face twice, and the nodes of the group are those on the side.
        assert len(np.unique(np.sort(faces, axis=1), axis=0)) == len(faces)
        assert np.array_equal(m.nodes_of(name), np.flatnonzero(m.points[:, axis] == coordinate))
    # Round-off: the six sides cover the surface exactly once.
    assert total == pytest.approx(2 * (LX * LY + LY * LZ + LX * LZ), rel=1e-13)


def test_tetrahedra_are_conforming_and_the_groups_are_the_boundary():
    # Every face of the split is either shared by two tetrahedra, in opposite orders (they
    # meet face to face: the hexahedra's shared faces are cut along the same diagonal), or on
    # the boundary, and then in exactly one face group.
    m = make_box("tet")
    faces = m.cells[:, TET_FACES].reshape(-1, 3)
    _, inverse, counts = np.unique(np.sort(faces, axis=1), axis=0, return_inverse=True, return_counts=True)
    assert counts.max() == 2
    boundary = np.sort(faces[counts[inverse.reshape(-1)] == 1], axis=1)
    grouped = np.sort(np.concatenate([m.faces_of(n) for n in SIDES]), axis=1)
    assert np.array_equal(np.unique(boundary, axis=0), np.unique(grouped, axis=0))
    assert len(boundary) == len(grouped) == 2 * 2 * (4 * 3 + 3 * 2 + 4 * 2)
    # A shared face seen from its two cells: their outward normals are opposite.
    shared = np.flatnonzero(counts[inverse.reshape(-1)] == 2)
    vectors = face_vectors(m.points, faces[shared])
    order = np.argsort(inverse.reshape(-1)[shared], kind="stable")
    pairs = vectors[order].reshape(-1, 2, 3)
    assert np.allclose(pairs[:, 0], -pairs[:, 1], rtol=0, atol=1e-14)


def test_hex_volume_is_the_integral_of_the_jacobian_on_warped_cells():
    # A 4×4×4 Gauss rule integrates det J (degree <= 2 per coordinate) exactly as well: it
    # checks the 2×2×2 rule of hex_volumes on cells whose faces are not plane.
    rng = np.random.default_rng(3)
    xyz = HEX_CORNERS[None] + 0.25 * rng.uniform(-1.0, 1.0, (20, 8, 3))
    g, w = np.polynomial.legendre.leggauss(4)
    points = np.array([[a, b, c] for a in g for b in g for c in g])
    weights = np.array([a * b * c for a in w for b in w for c in w])
    reference = hex_jacobian_determinants(xyz, points) @ weights
    assert np.allclose(hex_volumes(xyz), reference, rtol=1e-13, atol=0)     # round-off
    # And a cell of known volume: the unit cube sheared (volume 1, unchanged by shear).
    sheared = 0.5 * (HEX_CORNERS + 1.0) @ np.array([[1.0, 0.0, 0.0], [0.4, 1.0, 0.0], [0.2, 0.3, 1.0]])
    assert hex_volumes(sheared[None])[0] == pytest.approx(1.0, rel=1e-14)


def test_groups_and_lookups():
    m = box(1.0, 1.0, 1.0, 2, 2, 2)
    mesh = VolumeMesh(m.points, m.cells, "hex", face_groups=m.face_groups,
                      cell_groups={"corner": [0]}, node_groups={"origin": [0]})
    assert mesh.nodes_of("origin").tolist() == [0]
    assert np.array_equal(mesh.nodes_of("corner"), np.sort(m.cells[0]))
    assert len(mesh.nodes_of("zmin")) == 9
    # An empty face group is a group of no faces, of the right width.
    empty = VolumeMesh(m.points, m.cells, "hex", face_groups={"none": []})
    assert empty.faces_of("none").shape == (0, 4) and empty.nodes_of("none").size == 0
    with pytest.raises(UnknownNameError, match="zmin"):
        mesh.faces_of("z_min")
    with pytest.raises(UnknownNameError, match="origin"):
        mesh.nodes_of("orign")


# ------------------------------------------------------------------ bad input
UNIT = 0.5 * (HEX_CORNERS + 1.0)


def folded_hex():
    # Node 0 pulled into the cell: the volume stays positive (0.55) but the cell folds over
    # at a corner, where det J < 0.
    x = UNIT.copy()
    x[0] = [0.6, 0.6, 0.6]
    assert hex_volumes(x[None])[0] > 0 and hex_jacobian_determinants(x[None], HEX_CORNERS).min() < 0
    return x


@pytest.mark.parametrize("points, cells, cell_type, field", [
    (np.where(np.arange(24).reshape(8, 3) == 5, np.nan, UNIT), np.arange(8)[None], "hex", "mesh.points"),
    (np.where(np.arange(24).reshape(8, 3) == 0, np.inf, UNIT), np.arange(8)[None], "hex", "mesh.points"),
    (UNIT[:, :2], np.arange(8)[None], "hex", "mesh.points"),
    (UNIT, np.arange(8)[None, :6], "hex", "mesh.cells"),
    (UNIT, np.arange(8)[None], "tet", "mesh.cells"),
    (UNIT, np.array([[0, 1, 2, 3, 4, 5, 6, 8]]), "hex", "mesh.cells"),
    (UNIT, np.array([[0, 1, 2, 3, 4, 5, 6, 7.5]]), "hex", "mesh.cells"),
    (UNIT, np.array([[4, 5, 6, 7, 0, 1, 2, 3]]), "hex", "mesh.cells"),      # upside down: inverted
    (folded_hex(), np.arange(8)[None], "hex", "mesh.cells"),
    (UNIT, np.array([[0, 1, 2, 3, 0, 1, 2, 3]]), "hex", "mesh.cells"),      # flat
    (UNIT[[0, 1, 3, 4]], np.array([[0, 3, 2, 1]]), "tet", "mesh.cells"),     # mirrored: negative volume
    (UNIT, np.arange(8)[None], "wedge", "mesh.cell_type"),
])
def test_bad_mesh_is_refused_naming_the_field(points, cells, cell_type, field):
    with pytest.raises(InputError) as info:
        VolumeMesh(points, cells, cell_type)
    assert info.value.field == field


@pytest.mark.parametrize("groups, field", [
    ({"face_groups": {"bottom": [[0, 3, 2]]}}, "mesh.face_groups['bottom']"),           # 3 nodes on a hex
    ({"face_groups": {"bottom": [[0, 1, 2, 3]]}}, "mesh.face_groups['bottom']"),        # inward order
    ({"face_groups": {"bottom": [[0, 3, 2, 9]]}}, "mesh.face_groups['bottom']"),        # out of range
    ({"face_groups": {"cut": [[0, 1, 6, 7]]}}, "mesh.face_groups['cut']"),              # no cell's face
    ({"cell_groups": {"all": [1]}}, "mesh.cell_groups['all']"),
    ({"node_groups": {"pin": [-1]}}, "mesh.node_groups['pin']"),
])
def test_bad_groups_are_refused_naming_the_group(groups, field):
    with pytest.raises(InputError) as info:
        VolumeMesh(UNIT, np.arange(8)[None], "hex", **groups)
    assert info.value.field == field
    # The outward order of the same face is accepted.
    VolumeMesh(UNIT, np.arange(8)[None], "hex", face_groups={"bottom": [[0, 3, 2, 1]], "top": [[5, 6, 7, 4]]})


@pytest.mark.parametrize("kwargs, field", [
    ({"lx": float("nan")}, "box.lx"), ({"ly": -1.0}, "box.ly"), ({"lz": float("inf")}, "box.lz"),
    ({"nx": 0}, "box.nx"), ({"ny": 2.5}, "box.ny"), ({"nz": True}, "box.nz"),
    ({"origin": (0.0, float("nan"), 0.0)}, "box.origin"), ({"origin": (0.0, 1.0)}, "box.origin"),
    ({"cell_type": "quad"}, "mesh.cell_type"),
])
def test_bad_box_is_refused_naming_the_argument(kwargs, field):
    args = {"lx": 1.0, "ly": 1.0, "lz": 1.0, "nx": 1, "ny": 1, "nz": 1} | kwargs
    origin = args.pop("origin", (0.0, 0.0, 0.0))
    cell_type = args.pop("cell_type", "hex")
    with pytest.raises(InputError) as info:
        box(**args, origin=origin, cell_type=cell_type)
    assert info.value.field == field
