"""The orchestrator: snapshots of only the fields asked for, the event ledger, the case overrides."""

from __future__ import annotations

import json

import h5py
import numpy as np
import pytest

from icrit.errors import InputError, UnknownNameError
from icrit.model.case import load_case
from icrit.tools.run import run_case


def test_snapshots_hold_only_the_requested_fields(tmp_path):
    case = load_case("freund", ["output.snapshots=2", "output.fields=['displacement']", "study.size=0.004",
                                "loads.face.history.amplitude=90e6"])
    run_case(case, tmp_path / "run", progress=False)
    with h5py.File(tmp_path / "run" / "results.h5", "r") as f:
        names = sorted(k for k in f["fields"].keys() if k not in ("mesh", "time", "views"))   # views: XDMF's
        assert names == ["displacement"]
        n_nodes = f["fields/mesh/points"].shape[0]
        # output.snapshots = 2: two evenly spaced up to the end, plus the state at t = 0.
        assert f["fields/displacement"].shape == (3, n_nodes, 2)
        times = f["fields/time"][:]
        assert times[0] == 0.0 and np.all(np.diff(times) > 0) and times[-1] <= f["time"][-1]
        assert f.attrs["case_hash"] == case.hash
        assert json.loads(f.attrs["parameters"])["loads"]["face"]["history"]["amplitude"] == 90e6
    assert (tmp_path / "run" / "fields.xdmf").exists()


def test_event_ledger_of_a_tip_detection(tmp_path):
    summary = run_case(load_case("freund", ["study.size=0.004", "loads.face.history.amplitude=90e6"]), tmp_path / "r",
                       progress=False)
    with h5py.File(tmp_path / "r" / "results.h5", "r") as f:
        kinds = [k.decode() if isinstance(k, bytes) else k for k in f["events/kind"][:]]
        forms = [k.decode() if isinstance(k, bytes) else k for k in f["events/form"][:]]
        times = f["events/time"][:]
        values, thresholds = f["events/value"][:], f["events/threshold"][:]
    assert kinds == ["detected"] * len(kinds) and "3" in forms
    # An event is reported once its criterion holds, with the time interpolated inside the substep.
    assert np.all(values >= thresholds)
    assert times[forms.index("3")] == pytest.approx(summary["fracture_time_K"], rel=1e-12)


def test_overrides_are_type_checked():
    case = load_case("strength-rate", ["study.rate=5", "mesh.nx=3", "output.fields=['stress']",
                                       "body.analysis='plane_strain'"])
    assert case.data["study"]["rate"] == 5.0 and isinstance(case.data["study"]["rate"], float)   # int accepted as float
    assert case.data["mesh"]["nx"] == 3
    with pytest.raises(InputError):
        load_case("strength-rate", ["mesh.nx=2.5"])                   # float where an int is expected
    with pytest.raises(UnknownNameError) as info:
        load_case("strength-rate", ["mesh.nz=2"])
    assert "mesh.nx" in str(info.value)
    with pytest.raises(InputError):
        load_case("strength-rate", ["study.rate"])                      # no value


def test_case_hash_changes_with_parameters():
    a = load_case("strength-rate")
    b = load_case("strength-rate", ["study.rate=2e13"])
    assert a.hash != b.hash and a.hash == load_case("strength-rate").hash


def test_case_file_from_path(tmp_path):
    text = load_case("strength-rate").text
    path = tmp_path / "mine.toml"
    path.write_text(text)
    case = load_case(str(path), ["study.rate=1e12"])
    assert case.name == "mine" and case.data["study"]["rate"] == 1e12


def test_event_energies_add_up_to_the_released_energy(tmp_path):
    # Element death under a homogeneous ramp: every kill books the energy of the removed cells;
    # the ledger's energies must add up to the backend's released energy.
    from icrit.model.loads import Constant, InitialVelocity, PrescribedVelocity
    from icrit.model.materials import get_material
    from icrit.model.mesh import rectangle
    from icrit.model.problem import Problem
    from icrit.results.files import ResultsWriter, read_results
    from icrit.rules.element import ElementStressRule
    from icrit.run.orchestrator import Orchestrator, Setup

    m = get_material("homalite-100")
    mesh = rectangle(6 * m.d, 2 * m.d, 6, 2)
    rate = 1e13 / m.E                                  # strain rate giving sigma_xx = 1e13 Pa/s * t
    length = 6 * m.d
    loads = (InitialVelocity(lambda p: np.column_stack([rate * p[:, 0], -m.nu * rate * p[:, 1]])),
             PrescribedVelocity("left", 0, Constant(0.0)), PrescribedVelocity("right", 0, Constant(rate * length)))
    problem = Problem(mesh, (m,), "plane_stress", loads)
    setup = Setup(problem=problem, rules=[ElementStressRule(("x",), action="erode")], t_end=2e-5,
                  dt_max=m.tau / 200)
    Orchestrator(setup, "numpy", tmp_path / "e", store=ResultsWriter, progress=False).run()
    r = read_results(tmp_path / "e")
    kills = r.events["kind"] == "kill"
    assert kills.sum() > 0
    released = r.energy["released"][-1]
    assert released > 0
    # Round-off only: the shares are the backend's own booked energies.
    assert r.events["energy"][kills].sum() == pytest.approx(released, rel=1e-12)


def test_a_run_keeps_blas_to_one_thread_and_records_its_start_up(tmp_path, monkeypatch):
    # While a run steps, BLAS has one thread (icrit.run.threads: waking a pool of BLAS threads for
    # each dot product between substeps costs more than the product); outside it, the pool is back.
    from threadpoolctl import threadpool_info

    from icrit.run.orchestrator import Orchestrator

    def blas_threads():
        return [pool["num_threads"] for pool in threadpool_info() if pool["user_api"] == "blas"]

    seen = []
    inner = Orchestrator._run

    def spy(self, overwrite, resume):
        seen.append(blas_threads())
        return inner(self, overwrite, resume)

    before = blas_threads()
    monkeypatch.setattr(Orchestrator, "_run", spy)
    summary = run_case(load_case("strength-rate", ["mesh.nx=2"]), tmp_path / "run", progress=False)
    assert seen and all(n == 1 for n in seen[0])
    # Afterwards every pool has the thread count it had (the run may have loaded another library).
    assert set(blas_threads()) == set(before)
    # The start-up is the process's age at the first substep.
    assert summary["startup_s"] > 0.0
