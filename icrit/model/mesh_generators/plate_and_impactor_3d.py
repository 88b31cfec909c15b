"""The generator ``plate-and-impactor-3d``: a block and a cylinder standing on it, solid, a quarter or a half.

The solid counterpart of ``plate-and-impactor`` for the 3D impact cases, cut by symmetry planes
through the impactor's axis (the z axis): ``symmetry = "quarter"`` keeps x >= 0, y >= 0 (planes
x = 0 and y = 0: a normal impact), ``"half"`` keeps y >= 0 (the plane y = 0: an oblique impact
in the x–z plane). The target fills -``thickness`` <= z <= 0 and |x|, y <= ``width`` (x >= 0 in a
quarter): hexahedra of the fracture size h = d / ``cells_per_d`` (or ``cell_size``) within ``fracture_radius`` of the
axis in x and y (a square region) and ``fracture_depth`` below the surface, graded by ``growth``
beyond, up to ``coarse_size``. The impactor, a cylinder of radius ``impactor_radius`` and length
``impactor_length`` (0 <= z <= L), stands on the surface, touching it and sharing no node (a
contact keeps them apart); its cross-section is an O-grid: a square around the axis and a ring
of cells out to the circle, so that no cell degenerates and the nose is flat.

Groups: cells ``target``, ``impactor`` and ``fracture`` (the target's cells of size h); faces
``target_top`` (z = 0), ``target_bottom``, ``target_side`` (the outer faces |x| = width,
y = width), ``target_xsym`` (x = 0, quarter only), ``target_ysym`` (y = 0), ``impactor_nose``
(z = 0), ``impactor_top``, ``impactor_side`` (the cylinder), ``impactor_xsym``, ``impactor_ysym``.

Examples
--------
>>> from icrit.model.generators import get_generator
>>> params = {"thickness": 1.0, "width": 6.0, "fracture_radius": 2.0, "fracture_depth": 0.0,
...           "impactor_radius": 1.0, "impactor_length": 2.0, "impactor_cell_size": 0.0, "growth": 1.5,
...           "coarse_size": 0.0, "symmetry": "quarter", "cell_size": 0.0}
>>> mesh = get_generator("plate-and-impactor-3d").build(params, 0.5)
>>> len(mesh.cell_groups["fracture"]), mesh.cell_type
(32, 'hex')
>>> round(float(mesh.cell_volumes()[mesh.cell_groups["impactor"]].sum()), 2)   # pi R^2 L / 4 = 1.57
1.55
"""

from __future__ import annotations

import math

import numpy as np

from icrit.errors import InputError
from icrit.model.description import REQUIRED, Key
from icrit.model.generators import Generator, register_generator
from icrit.model.mesh_generators.plate_and_impactor import IMPACTOR_CELL_SIZE_KEY, IMPACTOR_RADIUS_KEY
from icrit.model.meshing import graded_coords
from icrit.model.volume_mesh import HEX_FACES, VolumeMesh, grid_box

#: The generator's name (``[mesh] generator``).
NAME = "plate-and-impactor-3d"

#: The symmetry cuts: the quarter (x >= 0, y >= 0) and the half (y >= 0).
SYMMETRIES = ("quarter", "half")

#: How many copies of the model make the whole body, by symmetry cut.
COPIES = {"quarter": 4, "half": 2}

#: Fewest cells of the impactor across its radius and along its length.
MIN_IMPACTOR_CELLS = 4

#: Side of the O-grid's inner square over the radius: the ring's cells then have about the
#: same radial size at 0° (1 - s) and at 45° (1 - s sqrt 2), both well shaped.
INNER_SQUARE = 0.55


def disc_sector(radius: float, n_square: int, n_ring: int, symmetry: str) -> tuple[np.ndarray, np.ndarray]:
    """An O-grid of quadrilaterals on a quarter (x, y >= 0) or a half (y >= 0) disc.

    The inner square [0, s]^2 (s = :data:`INNER_SQUARE` radius) has ``n_square`` cells a side;
    the ring between it and the arc ``n_ring`` cells across; the half is the quarter and its
    mirror in x = 0. Returns the points (n, 2) and the quads (m, 4), counter-clockwise.

    Examples
    --------
    >>> points, quads = disc_sector(1.0, 2, 2, "quarter")
    >>> len(quads), round(float(np.hypot(*points.T).max()), 12)
    (12, 1.0)
    """
    s = INNER_SQUARE * radius
    t = np.linspace(0.0, 1.0, n_square + 1)
    blocks = []
    # The inner square: P(i, j) = s (t_i, t_j).
    blocks.append(np.stack(np.meshgrid(s * t, s * t, indexing="ij"), axis=-1))
    # The ring under the diagonal: from the square's edge x = s (angle 0..45°) out to the arc.
    r = np.linspace(0.0, 1.0, n_ring + 1)
    inner = np.stack([np.full_like(t, s), s * t], axis=-1)                          # (n+1, 2)
    arc = radius * np.stack([np.cos(t * np.pi / 4), np.sin(t * np.pi / 4)], axis=-1)
    ring = (1 - r[:, None, None]) * inner[None] + r[:, None, None] * arc[None]    # (radial, along, 2)
    blocks.append(ring)
    # Above the diagonal: the same block mirrored in the diagonal (x <-> y), its index order
    # reversed so that its quads stay counter-clockwise.
    blocks.append(ring[..., ::-1].transpose(1, 0, 2))
    points, quads = [], []
    offset = 0
    for block in blocks:
        a, b = block.shape[:2]
        index = offset + np.arange(a * b).reshape(a, b)
        quads.append(np.stack([index[:-1, :-1], index[1:, :-1], index[1:, 1:], index[:-1, 1:]], axis=-1).reshape(-1, 4))
        points.append(block.reshape(-1, 2))
        offset += a * b
    points_all, quads_all = np.vstack(points), np.vstack(quads)
    if symmetry == "half":
        mirrored = points_all * [-1.0, 1.0]
        # The mirror image's quads turn clockwise: reverse them.
        points_all = np.vstack([points_all, mirrored])
        quads_all = np.vstack([quads_all, quads_all[:, ::-1] + len(mirrored)])
    return _merged(points_all, quads_all, radius)


def _merged(points: np.ndarray, quads: np.ndarray, scale: float) -> tuple[np.ndarray, np.ndarray]:
    """The points that coincide (to 1e-9 of ``scale``) made one, and the quads renumbered."""
    keys = np.round(points / (1e-9 * scale)).astype(np.int64)
    _, first, inverse = np.unique(keys, axis=0, return_index=True, return_inverse=True)
    quads = inverse.ravel()[quads]
    # Orientation check: every quad counter-clockwise (positive area), as the mesh layer requires.
    p = points[first]
    flip = quad_areas(p, quads) < 0
    quads[flip] = quads[flip][:, ::-1]
    return p, quads


def quad_areas(points: np.ndarray, quads: np.ndarray) -> np.ndarray:
    """Signed areas of plane quadrilaterals (shoelace formula; > 0 counter-clockwise)."""
    x, y = points[quads, 0], points[quads, 1]
    return 0.5 * np.sum(x * np.roll(y, -1, axis=1) - np.roll(x, -1, axis=1) * y, axis=1)


def impactor_volume(params: dict, h: float) -> float:
    """Volume of the whole impactor as meshed: its O-grid section (a polygon inside the circle)
    times its length, the modelled quarter or half taken 4 or 2 times."""
    n_square, n_ring, _ = impactor_divisions(params, h)
    points, quads = disc_sector(params["impactor_radius"], n_square, n_ring, params["symmetry"])
    return COPIES[params["symmetry"]] * float(quad_areas(points, quads).sum()) * params["impactor_length"]


def extruded(points: np.ndarray, quads: np.ndarray, z_lines: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Hexahedra of the quads (counter-clockwise seen from +z) between successive z lines:
    the bottom face 0-1-2-3, the top face 4-7 above it (the mesh layer's node order)."""
    n, layers = len(points), len(z_lines)
    xyz = np.column_stack([np.tile(points, (layers, 1)), np.repeat(z_lines, n)])
    k = np.arange(layers - 1)[:, None, None] * n
    hexes = np.concatenate([quads[None] + k, quads[None] + k + n], axis=2).reshape(-1, 8)
    return xyz, hexes


def _boundary_faces(cells: np.ndarray) -> np.ndarray:
    """The faces of hexahedra that belong to one cell only, in that cell's outward order."""
    faces = cells[:, HEX_FACES].reshape(-1, 4)
    keys = np.sort(faces, axis=1)
    _, inverse, counts = np.unique(keys, axis=0, return_inverse=True, return_counts=True)
    return faces[counts[inverse.ravel()] == 1]


def _on(points: np.ndarray, faces: np.ndarray, axis: int, value: float, tol: float) -> np.ndarray:
    """Which faces lie on the plane ``x_axis = value``."""
    return np.all(np.abs(points[faces, axis] - value) <= tol, axis=1)


def impactor_divisions(params: dict, h: float) -> tuple[int, int, int]:
    """Cells of the impactor's inner square side, its ring and its length (at least
    :data:`MIN_IMPACTOR_CELLS` across the radius and along the length)."""
    R, L = params["impactor_radius"], params["impactor_length"]
    size = min(params["impactor_cell_size"] or h, R / MIN_IMPACTOR_CELLS, L / MIN_IMPACTOR_CELLS)
    n_square = max(2, math.ceil(INNER_SQUARE * R / size))
    n_ring = max(2, math.ceil((1 - INNER_SQUARE) * R / size))
    return n_square, n_ring, max(MIN_IMPACTOR_CELLS, math.ceil(L / size))


def fracture_radius(params: dict) -> float:
    """``mesh.fracture_radius``, or when 0: min(width, 3 impactor_radius + thickness)."""
    if params["fracture_radius"] > 0:
        return float(params["fracture_radius"])
    return min(params["width"], 3.0 * params["impactor_radius"] + params["thickness"])


def fracture_band(params: dict, h: float) -> tuple[float, float]:
    """The region's half-width and depth on the grid: whole cells of h, nearest to the asked ones."""
    H = params["thickness"]
    depth = params["fracture_depth"] or H
    return (min(params["width"], h * max(1, round(fracture_radius(params) / h))),
            min(H, h * max(1, round(depth / h))))


def _target_lines(params: dict, h: float) -> list[np.ndarray]:
    W, H = params["width"], params["thickness"]
    R_f, D_f = fracture_band(params, h)
    coarse = params["coarse_size"] or max(h, W / 8)
    if coarse < h:
        raise InputError("mesh.coarse_size", coarse, f">= the fracture cell size h = {h:.4g} m (0 = width / 8)")
    growth = params["growth"]
    ys = graded_coords(0.0, W, h, coarse, 0.0, R_f, ratio=growth)
    xs = ys if params["symmetry"] == "quarter" else graded_coords(-W, W, h, coarse, -R_f, R_f, ratio=growth)
    zs = graded_coords(-H, 0.0, h, coarse, -D_f, 0.0, ratio=growth)
    return [xs, ys, zs]


def _build(params: dict, h: float) -> VolumeMesh:
    # The region's cell size: the description's h (the smallest d of its materials), unless given.
    h = params["cell_size"] or h
    W, H = params["width"], params["thickness"]
    for key in ("width", "thickness"):
        if params[key] <= 0.0:
            raise InputError(f"mesh.{key}", params[key], "a size > 0 m (0 only when the case's study derives it)")
    R_i, L_i = params["impactor_radius"], params["impactor_length"]
    R_f, D_f = fracture_radius(params), params["fracture_depth"] or H
    symmetry = params["symmetry"]
    if symmetry not in SYMMETRIES:
        raise InputError("mesh.symmetry", symmetry, " or ".join(map(repr, SYMMETRIES)))
    if not R_i < R_f <= W:
        raise InputError("mesh.fracture_radius", R_f, f"between mesh.impactor_radius = {R_i:g} m and mesh.width = "
                         f"{W:g} m (the region under the impactor, inside the block)")
    if D_f > H:
        raise InputError("mesh.fracture_depth", D_f, f"<= mesh.thickness = {H:g} m (0 = the whole thickness)")
    target = grid_box(_target_lines(params, h))
    n_square, n_ring, n_length = impactor_divisions(params, h)
    disc, quads = disc_sector(R_i, n_square, n_ring, symmetry)
    imp_points, imp_cells = extruded(disc, quads, np.linspace(0.0, L_i, n_length + 1))
    offset = target.n_nodes
    points = np.vstack([target.points, imp_points])
    cells = np.vstack([target.cells, imp_cells + offset])
    tol = 1e-9 * max(W, H, L_i)
    t_faces = target.face_groups
    face_groups = {"target_top": t_faces["zmax"], "target_bottom": t_faces["zmin"],
                   "target_side": np.vstack([t_faces["xmax"], t_faces["ymax"]] +
                                            ([] if symmetry == "quarter" else [t_faces["xmin"]])),
                   "target_ysym": t_faces["ymin"]}
    if symmetry == "quarter":
        face_groups["target_xsym"] = t_faces["xmin"]
    faces = _boundary_faces(imp_cells) + offset
    nose = _on(points, faces, 2, 0.0, tol)
    top = _on(points, faces, 2, L_i, tol)
    ysym = _on(points, faces, 1, 0.0, tol)
    xsym = _on(points, faces, 0, 0.0, tol) if symmetry == "quarter" else np.zeros(len(faces), dtype=bool)
    face_groups.update(impactor_nose=faces[nose], impactor_top=faces[top], impactor_ysym=faces[ysym],
                       impactor_side=faces[~(nose | top | ysym | xsym)])
    if symmetry == "quarter":
        face_groups["impactor_xsym"] = faces[xsym]
    n_target = target.n_cells
    centroids = target.centroids()
    R_band, D_band = fracture_band(params, h)
    fine = (np.abs(centroids[:, 0]) < R_band) & (centroids[:, 1] < R_band) & (centroids[:, 2] > -D_band)
    return VolumeMesh(points, cells, "hex", face_groups=face_groups,
                      cell_groups={"target": np.arange(n_target), "impactor": n_target + np.arange(len(imp_cells)),
                                   "fracture": np.flatnonzero(fine)})


register_generator(Generator(
    NAME,
    "a block -thickness <= z <= 0, |x|, y <= width (x >= 0 in a quarter) and a cylinder of impactor_radius and "
    "impactor_length standing on it along z (an O-grid section), sharing no nodes, cut by the symmetry planes "
    "of symmetry (quarter: x = 0 and y = 0; half: y = 0); hexahedra of the fracture size h = d / cells_per_d "
    "within fracture_radius of the axis in x and y and fracture_depth below the surface, graded by growth beyond "
    "up to coarse_size; groups: target, impactor, fracture (cells), target_top, target_bottom, target_side, "
    "target_xsym (quarter), target_ysym, impactor_nose, impactor_top, impactor_side, impactor_xsym (quarter), "
    "impactor_ysym (faces); for body.analysis = \"solid\"",
    {
        "thickness": Key("float", REQUIRED, "block thickness (depth; 0 only when the case's study derives it)",
                         unit="m", low=0.0, example=6.0e-3),
        "width": Key("float", REQUIRED, "half-width of the block in x and y (0 only when the case's study derives "
                     "it)", unit="m", low=0.0, example=40.0e-3),
        "fracture_radius": Key("float", 0.0, "half-width of the region of cells of size h (the fracture group) in "
                               "x and y, moved onto the nearest grid line; 0 = min(width, 3 impactor_radius + "
                               "thickness)", unit="m", low=0.0, example=13.5e-3),
        "fracture_depth": Key("float", 0.0, "depth of that region below the surface; 0 = the whole thickness",
                              unit="m", low=0.0),
        "impactor_radius": IMPACTOR_RADIUS_KEY,
        "impactor_length": Key("float", REQUIRED, "impactor length (along z)", unit="m", low=0.0, low_open=True,
                               example=10.0e-3),
        "impactor_cell_size": IMPACTOR_CELL_SIZE_KEY,
        "growth": Key("float", 1.2, "size ratio of neighbouring cells outside the region", low=1.0, low_open=True,
                      high=2.0),
        "coarse_size": Key("float", 0.0, "largest cell outside the region; 0 = width / 8", unit="m", low=0.0),
        "cell_size": Key("float", 0.0, "cell size in the region; 0 = h = d / cells_per_d of the material of the "
                         "smallest d (a study may set its target's)", unit="m", low=0.0),
        "symmetry": Key("str", "quarter", "the symmetry cut: quarter (planes x = 0, y = 0) or half (y = 0)",
                        choices=SYMMETRIES),
    },
    _build,
))
