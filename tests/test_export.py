"""events.csv and fracture.vtu: the ledger and what fractured, beside every run's results."""

from __future__ import annotations

import csv

import meshio
import numpy as np

from icrit.model.case import load_case
from icrit.model.materials import get_material
from icrit.model.mesh import rectangle
from icrit.model.meshing import split_nodes
from icrit.results.export import PARTS, export_run
from icrit.results.files import EVENT_COLUMNS, ResultsWriter, read_results
from icrit.tools.run import run_case


def test_a_spall_run_leaves_its_ledger_and_its_cracks(tmp_path):
    out = tmp_path / "spall"
    run_case(load_case("spall", ["loads.flyer.value=[150.0, 0.0]", "output.snapshots=2",
                                 "output.fields=['displacement', 'tie']"]), out, progress=False)
    results = read_results(out, fields=False)
    with open(out / "events.csv", newline="") as f:
        rows = list(csv.reader(f))
    assert rows[0] == list(EVENT_COLUMNS) and len(rows) - 1 == len(results.events["time"]) > 0
    # Times are written in full (repr), so the file gives back the ledger's numbers exactly.
    assert [float(r[0]) for r in rows[1:]] == results.events["time"].tolist()
    fracture = meshio.read(out / "fracture.vtu")
    by_type = {block.type: block for block in fracture.cells}
    assert len(by_type["vertex"]) == len(results.events["time"])
    assert len(by_type["line"]) > 0                      # the spall's opened faces
    parts = dict(zip([b.type for b in fracture.cells], fracture.cell_data["part"], strict=True))
    assert set(parts["vertex"]) == {PARTS["event"]} and set(parts["line"]) == {PARTS["crack face"]}


def test_eroded_cells_are_exported_as_polygons_where_they_were(tmp_path):
    mesh, tie = split_nodes(rectangle(4.0, 2.0, nx=4, ny=2))
    alive = np.ones(mesh.n_cells, dtype=bool)
    alive[[1, 6]] = False
    with ResultsWriter(tmp_path / "r", case="synthetic", case_hash="", backend="numpy", parameters={},
                       materials=[get_material("basalt")], analysis="plane_strain") as writer:
        writer.write_mesh(mesh)
        for cell in (1, 6):
            x, y = mesh.centroids()[cell]
            writer.add_event(time=1e-6, step=3, x=x, y=y, direction="kill", kind="kill", value=2e7, threshold=1e7,
                             index=cell)
        writer.snapshot(1e-6, {"displacement": np.full((mesh.n_nodes, 2), 0.1), "alive": alive})
    export_run(tmp_path / "r")
    fracture = meshio.read(tmp_path / "r" / "fracture.vtu")
    quads = next(b for b in fracture.cells if b.type == "quad").data
    # At rest: the eroded cells' corners are the mesh's, not moved by the displacement.
    assert np.allclose(fracture.points[quads][:, :, :2], mesh.points[mesh.cells[[1, 6]]])
    assert len(next(b for b in fracture.cells if b.type == "vertex").data) == 2
