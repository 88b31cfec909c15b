"""What fractured, for other tools: the event ledger as CSV and the fracture as a VTK file.

After every run (:func:`icrit.tools.run.run_case`, also one that stopped early) two files are
written beside ``results.h5``:

``events.csv``
    The ledger, one row per event, in the order of :data:`icrit.results.files.EVENT_COLUMNS`
    (time in s, step, x and y in m, direction, kind, criterion value and threshold in Pa, index,
    energy in J, form, z in m).
``fracture.vtu``
    A VTK unstructured grid that ParaView (and meshio) read, in the coordinates of the mesh at
    rest: every event as a point cell (cell data ``time`` and ``kind_code``, the code of its kind as
    the file's field data ``kind_<name>`` gives it), and, when the run stored snapshots of ``tie``
    or ``alive``, the crack faces opened by the last snapshot as line cells and the eroded cells as
    polygons (cell data ``part``: 0 event, 1 crack face, 2 eroded cell). Solid (3D) runs: the
    events at (x, y, z), the released faces (:func:`released_faces`, the crack surfaces of
    split-node fracture) as quadrilaterals (hexahedra) or triangles (tetrahedra), and the eroded
    cells as hexahedra or tetrahedra.

Examples
--------
>>> import tempfile, pathlib
>>> from icrit.model.case import load_case
>>> from icrit.tools.run import run_case
>>> out = pathlib.Path(tempfile.mkdtemp()) / "run"
>>> _ = run_case(load_case("strength-rate"), out, progress=False)
>>> sorted(p.name for p in out.iterdir() if not p.name.startswith("."))    # (.icrit.lock: the folder's lock)
['events.csv', 'fields.xdmf', 'fracture.vtu', 'results.h5']
"""

from __future__ import annotations

import csv
import os
from pathlib import Path

import numpy as np

from icrit.model.volume_mesh import HEX_FACES, TET_FACES

#: The ledger's file name.
EVENTS_FILE = "events.csv"
#: The fracture's file name.
FRACTURE_FILE = "fracture.vtu"

#: Codes of the ``part`` cell data of ``fracture.vtu``.
PARTS = {"event": 0, "crack face": 1, "eroded cell": 2}

#: The faces of each solid cell type (local nodes, outward normals) and their VTK (meshio) types.
CELL_FACES = {"hex": HEX_FACES, "tet": TET_FACES}
#: meshio's names of the cells of ``fracture.vtu``: faces and cells by the mesh's cell type.
FACE_TYPES = {"hex": "quad", "tet": "triangle"}
VTK_CELL_TYPES = {"quad": "quad", "tri": "triangle", "hex": "hexahedron", "tet": "tetra"}


def released_faces(points: np.ndarray, cells: np.ndarray, cell_type: str, tie: np.ndarray,
                   keep: np.ndarray) -> np.ndarray:
    """The released faces of a solid split-node mesh: ``(n, 4|3)`` nodes of one side of each.

    A face that two live cells share in space (its corners at the same positions) is released
    when none of its corners is any more in one couple set on both sides (``tie`` differs at
    every corner), as :func:`icrit.results.cracks.crack_faces` asks of both ends of an edge in
    2D. Conforming neighbours share their nodes, so their faces never open. The nodes are those
    of the first of the two cells, in its outward order.

    Parameters
    ----------
    points : (N, 3) array
        Node coordinates at rest.
    cells : (M, 8|4) array
        Hexahedra or tetrahedra.
    cell_type : str
        ``"hex"`` or ``"tet"``.
    tie : (N,) array
        Site of each node now.
    keep : (M,) bool array
        Live cells (the faces of eroded cells are not crack faces).

    Examples
    --------
    >>> from icrit.model.meshing import split_nodes
    >>> from icrit.model.volume_mesh import box
    >>> mesh, tie = split_nodes(box(2.0, 1.0, 1.0, 2, 1, 1))
    >>> keep = np.ones(2, dtype=bool)
    >>> len(released_faces(mesh.points, mesh.cells, "hex", tie, keep))       # all tied: no crack
    0
    >>> apart = np.arange(mesh.n_nodes)                                       # every node its own set
    >>> mesh.points[released_faces(mesh.points, mesh.cells, "hex", apart, keep)][0, :, 0].tolist()
    [1.0, 1.0, 1.0, 1.0]
    """
    local = CELL_FACES[cell_type]
    cells = np.asarray(cells)
    faces = cells[:, local].reshape(-1, local.shape[1])
    owner = np.repeat(np.arange(len(cells)), len(local))
    faces = faces[np.asarray(keep, dtype=bool)[owner]]
    if not len(faces):
        return np.zeros((0, local.shape[1]), dtype=np.int64)
    # Coincident nodes (the copies of one mesh node) get one position number: positions on a
    # grid of 1e-9 of the body's extent, so that round-off of the coordinates does not matter.
    extent = max(float(np.ptp(points, axis=0).max()), 1e-300)
    grid = np.round(np.asarray(points) / (1e-9 * extent)).astype(np.int64)
    _, position = np.unique(grid, axis=0, return_inverse=True)
    corners = position.ravel()[faces]
    # One key per geometric face: its corner positions sorted; the sort also pairs the corners
    # of the two sides.
    order = np.argsort(corners, axis=1, kind="stable")
    key = np.take_along_axis(corners, order, axis=1)
    _, inverse, count = np.unique(key, axis=0, return_inverse=True, return_counts=True)
    inverse = inverse.ravel()
    shared = np.flatnonzero(count[inverse] == 2)
    if not len(shared):
        return np.zeros((0, local.shape[1]), dtype=np.int64)
    pairs = shared[np.argsort(inverse[shared], kind="stable")].reshape(-1, 2)
    mine, theirs = pairs[:, 0], pairs[:, 1]
    sorted_nodes = np.take_along_axis(faces, order, axis=1)
    tie = np.asarray(tie)
    opened = np.all(tie[sorted_nodes[mine]] != tie[sorted_nodes[theirs]], axis=1)
    return faces[mine[opened]]


def export_run(folder) -> list[Path]:
    """Write ``events.csv`` and ``fracture.vtu`` of the run in ``folder``; returns the files written.

    Each file is written to a temporary name and renamed, so that a reader never sees half of one.
    """
    from icrit.results.files import EVENT_COLUMNS, read_results

    folder = Path(folder)
    results = read_results(folder, fields=False)
    written = [_write_events(folder / EVENTS_FILE, results.events, EVENT_COLUMNS)]
    written.append(_write_fracture(folder / FRACTURE_FILE, folder, results))
    return written


def _replace(path: Path, write) -> Path:
    temporary = path.with_name(path.name + ".tmp")
    write(temporary)
    os.replace(temporary, path)
    return path


def _write_events(path: Path, events: dict, columns) -> Path:
    def write(target):
        with open(target, "w", newline="") as f:
            writer = csv.writer(f)
            writer.writerow(columns)
            n = len(events.get("time", ()))
            for i in range(n):
                writer.writerow([_text(events[c][i]) for c in columns])

    return _replace(path, write)


def _text(value) -> str:
    if isinstance(value, (float, np.floating)):
        return repr(float(value))
    return str(value.item() if hasattr(value, "item") else value)


def _write_fracture(path: Path, folder: Path, results) -> Path:
    import meshio

    events = results.events
    n_events = len(events.get("time", ()))
    kinds_of_events = np.asarray(events.get("kind", []), dtype=str)
    kinds = sorted(set(kinds_of_events))
    solid = results.dim == 3
    # The events at (x, y), or at (x, y, z) in solid runs.
    coordinates = ("x", "y", "z") if solid else ("x", "y")
    points = [np.column_stack([np.asarray(events.get(c, np.zeros(0)), float) for c in coordinates])]
    # (cell type, connectivity, part, time, kind code) of each block of cells.
    blocks = []
    if n_events:
        blocks.append(("vertex", np.arange(n_events).reshape(-1, 1), PARTS["event"],
                       np.asarray(events["time"], float), np.array([kinds.index(k) for k in kinds_of_events])))
    offset = n_events
    faces, eroded, cell_type = _last_snapshot(folder, results)
    t_last = float(results.field_time[-1]) if len(results.field_time) else 0.0
    # (No snapshot: no faces and cells to draw, and no cell type read with them.)
    face_type = FACE_TYPES.get(cell_type, "quad") if solid else "line"
    for shape, found, name in ((face_type, faces, "crack face"), (cell_type, eroded, "eroded cell")):
        if found is None or not len(found[1]):
            continue
        mesh_points, cells = found
        points.append(mesh_points)
        vtk_type = VTK_CELL_TYPES.get(shape, shape)
        blocks.append((vtk_type, cells + offset, PARTS[name], np.full(len(cells), t_last), np.full(len(cells), -1)))
        offset += len(mesh_points)
    if not blocks:
        # No event and nothing to draw: a file without cells still says so to a reader.
        blocks.append(("vertex", np.zeros((0, 1), dtype=np.int64), PARTS["event"], np.zeros(0), np.zeros(0)))
    xyz = np.vstack(points)
    if not solid:
        xyz = np.column_stack([xyz, np.zeros(len(xyz))])      # the plane z = 0
    mesh = meshio.Mesh(
        xyz, [(kind, cells) for kind, cells, *_ in blocks],
        cell_data={"part": [np.full(len(cells), part, dtype=np.int64) for _, cells, part, _, _ in blocks],
                   "time": [np.asarray(t, float) for *_, t, _ in blocks],
                   "kind_code": [np.asarray(k, dtype=np.int64) for *_, k in blocks]},
        # The event kinds by code (kind_code -1: not an event).
        field_data={f"kind_{kind}": np.array([code], dtype=np.int64) for code, kind in enumerate(kinds)})
    return _replace(path, lambda target: meshio.write(target, mesh, file_format="vtu"))


def _last_snapshot(folder: Path, results):
    """The crack faces and eroded cells of the last snapshot: ``((points, faces), (points, cells), type)``
    (faces: node pairs in 2D, :func:`released_faces` in solid runs)."""
    from icrit.results.cracks import crack_faces
    from icrit.results.files import ResultsReader

    if results.mesh_points is None or not len(results.field_time):
        return None, None, None
    with ResultsReader(folder) as reader:
        names = reader.field_names
        last = len(reader.snapshot_times) - 1
        alive = reader.field("alive", last).astype(bool) if "alive" in names else None
        tie = reader.field("tie", last) if "tie" in names else None
    points, cells = results.mesh_points, results.mesh_cells
    keep = alive if alive is not None else np.ones(len(cells), dtype=bool)
    if tie is None:
        faces = None
    elif results.dim == 3:
        faces = (points, released_faces(points, cells, results.cell_type, tie, keep))
    else:
        faces = (points, crack_faces(points, cells, tie, keep))
    eroded = (points, cells[~keep]) if alive is not None else None
    return faces, eroded, results.cell_type
