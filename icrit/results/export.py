"""What fractured, for other tools: the event ledger as CSV and the fracture as a VTK file.

After every run (:func:`icrit.tools.run.run_case`, also one that stopped early) two files are
written beside ``results.h5``:

``events.csv``
    The ledger, one row per event, in the order of :data:`icrit.results.files.EVENT_COLUMNS`
    (time in s, step, x and y in m, direction, kind, criterion value and threshold in Pa, index,
    energy in J, form).
``fracture.vtu``
    A VTK unstructured grid that ParaView (and meshio) read, in the coordinates of the mesh at
    rest: every event as a point cell (cell data ``time`` and ``kind_code``, the code of its kind as
    the file's field data ``kind_<name>`` gives it), and, when the run stored snapshots of ``tie``
    or ``alive``, the crack faces opened by the last snapshot as line cells and the eroded cells as
    polygons (cell data ``part``: 0 event, 1 crack face, 2 eroded cell).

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

#: The ledger's file name.
EVENTS_FILE = "events.csv"
#: The fracture's file name.
FRACTURE_FILE = "fracture.vtu"

#: Codes of the ``part`` cell data of ``fracture.vtu``.
PARTS = {"event": 0, "crack face": 1, "eroded cell": 2}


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
    points = [np.column_stack([np.asarray(events.get("x", np.zeros(0)), float),
                               np.asarray(events.get("y", np.zeros(0)), float)])]
    # (cell type, connectivity, part, time, kind code) of each block of cells.
    blocks = []
    if n_events:
        blocks.append(("vertex", np.arange(n_events).reshape(-1, 1), PARTS["event"],
                       np.asarray(events["time"], float), np.array([kinds.index(k) for k in kinds_of_events])))
    offset = n_events
    faces, eroded, cell_type = _last_snapshot(folder, results)
    t_last = float(results.field_time[-1]) if len(results.field_time) else 0.0
    for shape, found, name in (("line", faces, "crack face"), (cell_type, eroded, "eroded cell")):
        if found is None or not len(found[1]):
            continue
        mesh_points, cells = found
        points.append(mesh_points)
        vtk_type = {"tri": "triangle"}.get(shape, shape)
        blocks.append((vtk_type, cells + offset, PARTS[name], np.full(len(cells), t_last), np.full(len(cells), -1)))
        offset += len(mesh_points)
    if not blocks:
        # No event and nothing to draw: a file without cells still says so to a reader.
        blocks.append(("vertex", np.zeros((0, 1), dtype=np.int64), PARTS["event"], np.zeros(0), np.zeros(0)))
    xy = np.vstack(points)
    mesh = meshio.Mesh(
        np.column_stack([xy, np.zeros(len(xy))]), [(kind, cells) for kind, cells, *_ in blocks],
        cell_data={"part": [np.full(len(cells), part, dtype=np.int64) for _, cells, part, _, _ in blocks],
                   "time": [np.asarray(t, float) for *_, t, _ in blocks],
                   "kind_code": [np.asarray(k, dtype=np.int64) for *_, k in blocks]},
        # The event kinds by code (kind_code -1: not an event).
        field_data={f"kind_{kind}": np.array([code], dtype=np.int64) for code, kind in enumerate(kinds)})
    return _replace(path, lambda target: meshio.write(target, mesh, file_format="vtu"))


def _last_snapshot(folder: Path, results):
    """The crack faces and eroded cells of the last snapshot: ``((points, pairs), (points, cells), type)``."""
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
    faces = (points, crack_faces(points, cells, tie, keep)) if tie is not None else None
    eroded = (points, cells[~keep]) if alive is not None else None
    return faces, eroded, results.cell_type
