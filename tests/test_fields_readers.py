"""fields.xdmf is read by meshio and by VTK's XDMF reader (ParaView's), with the values of results.h5."""

from __future__ import annotations

import shutil

import h5py
import numpy as np
import pytest

from icrit.model.case import load_case
from icrit.tools.run import run_case


@pytest.fixture(scope="module")
def run_folder(tmp_path_factory):
    out = tmp_path_factory.mktemp("fields") / "spall"
    run_case(load_case("spall", ["loads.flyer.value=[150.0, 0.0]", "output.snapshots=3",
                                 "output.fields=['displacement', 'stress', 'tie', 'alive']"]), out, progress=False)
    return out


def stored(folder):
    with h5py.File(folder / "results.h5", "r") as f:
        return (f["fields/time"][...], f["fields/displacement"][...], f["fields/stress"][...],
                f["fields/mesh/points"][...])


def test_meshio_reads_every_snapshot(run_folder, tmp_path):
    import meshio

    # Moved elsewhere, the file's views still point into it (same-file virtual datasets).
    moved = tmp_path / "moved"
    shutil.copytree(run_folder, moved)
    times, displacement, stress, points = stored(moved)
    reader = meshio.xdmf.TimeSeriesReader(str(moved / "fields.xdmf"))
    read_points, cells = reader.read_points_cells()
    assert np.array_equal(read_points[:, :2], points) and cells[0].type == "quad"
    assert reader.num_steps == len(times) == 4               # t = 0 and 3 snapshots
    for k in range(reader.num_steps):
        t, point_data, cell_data = reader.read_data(k)
        assert t == times[k]
        assert np.array_equal(point_data["displacement"], displacement[k])          # the same numbers
        for j, component in enumerate(("xx", "yy", "xy")):
            assert np.array_equal(cell_data[f"stress_{component}"][0], stress[k, :, j])


def test_vtk_xdmf_reader_reads_the_time_steps_and_arrays(run_folder):
    vtk = pytest.importorskip("vtk")
    from vtk.util.numpy_support import vtk_to_numpy

    times, displacement, stress, _ = stored(run_folder)
    reader = vtk.vtkXdmfReader()
    reader.SetFileName(str(run_folder / "fields.xdmf"))
    reader.UpdateInformation()
    steps = reader.GetOutputInformation(0).Get(vtk.vtkStreamingDemandDrivenPipeline.TIME_STEPS())
    assert np.allclose(steps, times, rtol=0, atol=0)
    reader.UpdateTimeStep(times[-1])
    grid = reader.GetOutputDataObject(0)
    assert grid.GetNumberOfCells() == stress.shape[1]
    # VTK pads 2-vectors to 3 components (z = 0).
    shown = vtk_to_numpy(grid.GetPointData().GetArray("displacement"))
    assert np.array_equal(shown[:, :2], displacement[-1]) and not shown[:, 2].any()
    assert np.array_equal(vtk_to_numpy(grid.GetCellData().GetArray("stress_yy")), stress[-1, :, 1])
