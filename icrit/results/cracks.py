"""Cracks in a split-node mesh: the cell faces that have opened (for pictures and exports)."""

from __future__ import annotations

import numpy as np


def crack_faces(points: np.ndarray, cells: np.ndarray, tie: np.ndarray, keep: np.ndarray) -> np.ndarray:
    """The cell faces that have opened: ``(n, 2)`` node pairs of one side of each.

    A face shared by two live cells (same end positions) is open when neither end of one cell
    shares a couple set with the matching end of the other (``tie`` differs at both ends).
    Conforming neighbours share their nodes, so their faces never open.

    Examples
    --------
    >>> from icrit.model.mesh import rectangle
    >>> from icrit.model.meshing import split_nodes
    >>> mesh, tie = split_nodes(rectangle(2.0, 1.0, nx=2, ny=1))
    >>> keep = np.ones(2, dtype=bool)
    >>> len(crack_faces(mesh.points, mesh.cells, tie, keep))              # all tied: no crack
    0
    >>> apart = np.arange(mesh.n_nodes)                                   # every node its own set
    >>> mesh.points[crack_faces(mesh.points, mesh.cells, apart, keep)][0, :, 0].tolist()
    [1.0, 1.0]
    """
    cells = np.asarray(cells)
    k = cells.shape[1]
    faces = np.concatenate([cells[:, [i, (i + 1) % k]] for i in range(k)])
    owner = np.tile(np.arange(len(cells)), k)
    faces, owner = faces[keep[owner]], owner[keep[owner]]
    extent = max(float(np.ptp(points, axis=0).max()), 1e-300)
    grid = np.round(points / (1e-9 * extent)).astype(np.int64)
    a, b = grid[faces[:, 0]], grid[faces[:, 1]]
    # One key per geometric face, whatever its direction: the two end positions, sorted.
    swap = (a[:, 0] > b[:, 0]) | ((a[:, 0] == b[:, 0]) & (a[:, 1] > b[:, 1]))
    ends = np.where(swap[:, None], faces[:, ::-1], faces)
    key = np.column_stack([np.where(swap[:, None], b, a), np.where(swap[:, None], a, b)])
    _, first, inverse, count = np.unique(key, axis=0, return_index=True, return_inverse=True, return_counts=True)
    inverse = inverse.ravel()
    shared = count[inverse] == 2
    if not shared.any():
        return np.zeros((0, 2), dtype=np.int64)
    index = np.flatnonzero(shared)
    partner = np.full(len(key), -1)
    order = index[np.argsort(inverse[index], kind="stable")]
    pairs = order.reshape(-1, 2)
    partner[pairs[:, 0]], partner[pairs[:, 1]] = pairs[:, 1], pairs[:, 0]
    mine, theirs = ends[pairs[:, 0]], ends[pairs[:, 1]]
    tie = np.asarray(tie)
    opened = (tie[mine[:, 0]] != tie[theirs[:, 0]]) & (tie[mine[:, 1]] != tie[theirs[:, 1]])
    return mine[opened]
