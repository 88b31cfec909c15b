"""Block stepping with roll-back gives the events of substep-by-substep control, at the same substeps.

A split-node strip pulled by a strong tensile pulse releases couple sets at many substeps;
the run is repeated with the backend advanced in blocks (the numpy backend through a
recording subclass, the FreeFEM backend natively) and must produce the same event ledger
(time, substep, site, direction) and the same final state. A rule that needs nodal fields
the frames do not hold (the crack-tip rule of ``freund``) ends block stepping for the run,
which then gives the results of plain stepping.
"""

from __future__ import annotations

import h5py
import numpy as np
import pytest

from icrit.discrete.couples import CoupleSets
from icrit.model.case import load_case
from icrit.model.loads import Symmetry, Traction, Trapezoid
from icrit.model.materials import get_material
from icrit.model.mesh import rectangle
from icrit.model.meshing import split_nodes
from icrit.model.problem import Problem
from icrit.results.files import ResultsWriter
from icrit.rules.element import ElementStressRule
from icrit.run.backend import _REGISTRY, register_backend
from icrit.run.blockstep import Frames, FrameView, RecordingBackend
from icrit.run.orchestrator import Orchestrator, Setup
from icrit.setups import build_setup

try:
    from icrit.adapters.numpy_backend import NumpyBackend
except ModuleNotFoundError:
    from adapters.numpy_backend import NumpyBackend

from conftest import require_solver

MATERIAL = get_material("homalite-100")


class RecordedNumpy(NumpyBackend):
    """The numpy backend advanced in blocks of 7 substeps, every substep recorded."""

    block_substeps = 7
    records_frames = True

    def advance(self, n_substeps=1):
        steps, stress, energy, conserved = [], [], [], []
        for _ in range(int(n_substeps)):
            super().advance(1)
            steps.append(self.step_index)
            stress.append(self.element_stress().copy())
            e = self.energies()
            energy.append((e.kinetic, e.strain, e.external))
            conserved.append(e.conserved)
        steps = np.array(steps)
        self.last_frames = Frames(steps=steps, times=steps * self._dt, stress=np.array(stress),
                                  energy=np.array(energy).reshape(-1, 3), released=self.energies().released,
                                  conserved=np.array(conserved))


@pytest.fixture(scope="module", autouse=True)
def recorded_numpy():
    register_backend("numpy-recorded", "test only")(RecordedNumpy)
    yield
    _REGISTRY.pop("numpy-recorded", None)


def strip_setup(cell_type="quad", block_substeps=0, backend_options=None):
    """A split-node strip in uniaxial strain pulled by 6 sigma_c: horizontal releases at many substeps.

    Only sigma_yy releases (0.54 sigma_xx in uniaxial strain), so the strip keeps carrying the
    pulse and the couple sets open one after the other as the front passes them."""
    h = MATERIAL.d
    base = rectangle(60 * h, 3 * h, 60, 3, cell_type=cell_type)
    mesh, tie = split_nodes(base)
    couples = CoupleSets(mesh, tie)
    pull = Trapezoid(-6.0 * MATERIAL.sigma_c, rise=0.0, plateau=3 * MATERIAL.tau, decay=0.0)
    problem = Problem(mesh, (MATERIAL,), "plane_strain",
                      (Traction("left", tx=pull), Symmetry("top", 1), Symmetry("bottom", 1)), tie=tie)
    rule = ElementStressRule(directions=("y",), action="ties", couples=couples)
    t_end = 0.9 * MATERIAL.tau
    return Setup(problem=problem, rules=[rule], t_end=t_end, dt_max=MATERIAL.tau / 100,
                 block_substeps=block_substeps, backend_options=backend_options or {})


def run(tmp_path, name, setup, backend):
    summary = Orchestrator(setup, backend, tmp_path / name, store=ResultsWriter, progress=False).run()
    with h5py.File(tmp_path / name / "results.h5", "r") as f:
        events = {k: f["events"][k][:] for k in ("time", "step", "index", "direction")}
        # The conserved energy, not the kinetic one: FreeFEM books no physical kinetic energy (NaN).
        energy = {k: f["energy"][k][:] for k in ("conserved", "strain", "external", "released")}
        steps = f["step"][:]
    return summary, events, energy, steps


def assert_same_run(a, b, rel=1e-12):
    summary_a, events_a, energy_a, steps_a = a
    summary_b, events_b, energy_b, steps_b = b
    assert len(events_a["step"]) > 10                      # the test needs many releases
    np.testing.assert_array_equal(events_b["step"], events_a["step"])
    np.testing.assert_array_equal(events_b["index"], events_a["index"])
    np.testing.assert_array_equal(events_b["direction"], events_a["direction"])
    np.testing.assert_allclose(events_b["time"], events_a["time"], rtol=rel)
    np.testing.assert_array_equal(steps_b, steps_a)        # the same records on the time axis
    # Relative to the energy in the body (a pure split books exactly 0 released energy in one
    # backend and round-off of the body's energy in another).
    scale = np.abs(energy_a["conserved"]).max()
    for name in energy_a:
        np.testing.assert_allclose(energy_b[name], energy_a[name], rtol=0, atol=rel * scale, err_msg=name)
    assert summary_b["n_substeps"] == summary_a["n_substeps"]


def test_numpy_blocks_give_the_events_of_plain_stepping(tmp_path):
    plain = run(tmp_path, "plain", strip_setup(), "numpy")
    blocked = run(tmp_path, "blocked", strip_setup(), "numpy-recorded")
    # Same arithmetic in the same order (the roll-back re-advances from an exact copy): equal to round-off.
    assert_same_run(plain, blocked, rel=1e-12)
    assert blocked[0]["n_blocks"] > 0 and blocked[0]["n_rollbacks"] > 0
    assert "n_blocks" not in plain[0]


def test_stop_after_events_inside_a_block(tmp_path):
    plain_setup, blocked_setup = strip_setup(), strip_setup()
    plain_setup.stop_after_events = blocked_setup.stop_after_events = 3
    plain = run(tmp_path, "plain", plain_setup, "numpy")
    blocked = run(tmp_path, "blocked", blocked_setup, "numpy-recorded")
    assert plain[0]["n_substeps"] == blocked[0]["n_substeps"]
    np.testing.assert_array_equal(blocked[1]["step"], plain[1]["step"])
    assert plain[0]["t_end"] == blocked[0]["t_end"]


def test_freefem_native_blocks_match_its_substeps_and_numpy(tmp_path):
    require_solver("freefem")
    reference = run(tmp_path, "numpy", strip_setup("tri"), "numpy")
    plain = run(tmp_path, "ff-plain", strip_setup("tri"), "freefem")
    blocked = run(tmp_path, "ff-blocked", strip_setup("tri", backend_options={"block_substeps": 9}), "freefem")
    # FreeFEM and numpy solve the same triangle system: equal up to round-off (1e-9 of the
    # largest value, as in test_freefem); the event ledger must be identical.
    assert_same_run(reference, plain, rel=1e-9)
    assert_same_run(plain, blocked, rel=1e-9)
    assert blocked[0]["n_rollbacks"] > 0


def test_rules_needing_nodal_fields_fall_back_to_substeps(tmp_path):
    case = load_case("freund", ["loads.face.history.amplitude=70e6", "study.size=0.005", "mesh.cells_per_d=1"])
    plain_setup, blocked_setup = build_setup(case), build_setup(case)
    blocked_setup.block_substeps = 7
    plain = Orchestrator(plain_setup, "numpy", tmp_path / "plain", store=ResultsWriter, progress=False).run()
    blocked = Orchestrator(blocked_setup, "numpy-recorded", tmp_path / "blocked", store=ResultsWriter,
                           progress=False).run()
    # The crack-tip rule reads nodal fields: the first block is rolled back and the run continues
    # substep by substep, so the figures are those of plain stepping exactly.
    assert blocked["fracture_time_K"] == plain["fracture_time_K"]
    assert blocked["fracture_time_stress"] == plain["fracture_time_stress"]
    assert blocked["n_substeps"] == plain["n_substeps"]


def test_frame_view_serves_frames_and_records_changes():
    frames = Frames(steps=np.array([4, 5]), times=np.array([4e-9, 5e-9]), stress=np.arange(8.0).reshape(2, 2, 2),
                    energy=np.array([[1.0, 2.0, 3.0], [4.0, 5.0, 9.0]]), released=0.5)
    view = FrameView(object(), frames)
    view.select(1)
    assert view.time == 5e-9 and view.element_stress().tolist() == [[4.0, 5.0], [6.0, 7.0]]
    assert view.energies().external == 9.0 and view.energies().released == 0.5
    view.set_alive(np.array([True, False]))
    assert [c[0] for c in view.changes] == ["set_alive"]


def test_recording_backend_wraps_any_backend(tmp_path):
    setup = strip_setup()
    inner = NumpyBackend(setup.problem, tmp_path)
    wrapped = RecordingBackend(inner, block_substeps=4, record=("displacement",))
    wrapped.start(0.5 * wrapped.critical_dt())
    wrapped.advance(4)
    assert wrapped.last_frames.n == 4
    np.testing.assert_array_equal(wrapped.last_frames.nodal["displacement"][-1], inner.nodal_field("displacement"))
