"""Cross-backend agreement on the key figures of the closed-form cases.

FreeFEM runs the same explicit central-difference scheme as the numpy backend; on a quad
mesh it solves the two-triangle split (T3 instead of Q4: a different discretisation of the
same problem), on a triangle mesh exactly the same discrete system. GetDP runs implicit
Newmark (average acceleration) with a consistent mass: unconditionally stable and without
numerical damping, but with period elongation where the explicit lumped-mass scheme at
0.9 of its limit slightly leads; fronts arrive O((cΔt/h)²) later and are less sharp (no
overshoot). Each tolerance below says what it covers.
"""

from __future__ import annotations

import h5py
import numpy as np
import pytest
from conftest import require_solver

from icrit.model.case import load_case
from icrit.model.materials import get_material
from icrit.results.files import ResultsWriter
from icrit.run.orchestrator import Orchestrator
from icrit.setups import build_setup

BACKENDS = ("freefem", "getdp")


def run(tmp_path, case, overrides, backend, options=None):
    setup = build_setup(load_case(case, overrides))
    if options:
        setup.backend_options = dict(options)
    out = tmp_path / f"{case}-{backend}"
    summary = Orchestrator(setup, backend, out, store=ResultsWriter, case_name=case, progress=False).run()
    with h5py.File(out / "results.h5", "r") as f:
        series = {k: f[k][:] for k in ("time", "crack/sif") if k in f}
    return summary, series


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """numpy results of the three cases (shared by the backends)."""
    tmp = tmp_path_factory.mktemp("numpy")
    return {"strength-rate": run(tmp, "strength-rate", [], "numpy"),
            "pulse-threshold": run(tmp, "pulse-threshold", [], "numpy"),
            "freund": run(tmp, "freund", FREUND, "numpy"),
            "spall": run(tmp, "spall", [], "numpy")}


# A smaller Freund model (3k cells, h = d) keeps the GetDP launches short; the pressure is
# raised so that (3) is met before the first reflection.
FREUND = ["loads.face.history.amplitude=70e6", "study.size=0.005", "mesh.cells_per_d=1"]
OPTIONS = {"freefem": None, "getdp": {"block_substeps": 200}}


@pytest.mark.parametrize("backend", BACKENDS)
def test_strength_rate(tmp_path, reference, backend):
    require_solver(backend)
    summary, _ = run(tmp_path, "strength-rate", [], backend, OPTIONS[backend])
    expected = reference["strength-rate"][0]
    # The motion is homogeneous and wave-free: every scheme integrates it exactly (GetDP too,
    # since its restarts are corrected), so the figures agree to round-off (measured 2e-16 on
    # FreeFEM, 9e-16 on GetDP); 1e-9 leaves room for the solvers' summation order.
    assert summary["fracture_time"] == pytest.approx(expected["fracture_time"], rel=1e-9)
    assert summary["dynamic_strength"] == pytest.approx(expected["dynamic_strength"], rel=1e-9)
    assert summary["relative_error"] < 1e-2


#: GetDP's runs of the two strips take 6-8 s each: run with -m long (FreeFEM's and GetDP's own tests of
#: its blocks and launches are the fast siblings).
GETDP_LONG = [pytest.param("getdp", marks=pytest.mark.long, id="getdp")]


@pytest.mark.parametrize("backend", ["freefem", *GETDP_LONG])
def test_pulse_threshold(tmp_path, reference, backend):
    require_solver(backend)
    summary, _ = run(tmp_path, "pulse-threshold", [], backend, OPTIONS[backend])
    expected = reference["pulse-threshold"][0]
    # 2 %: FreeFEM (T3 split of the strip) measured 0.045 %; GetDP measured 0.85 %: implicit
    # Newmark with a consistent mass does not overshoot the rectangular front as the explicit
    # lumped-mass scheme does (+0.45 % in the numpy result), so its peak window is lower.
    assert summary["threshold_amplitude"] == pytest.approx(expected["threshold_amplitude"], rel=2e-2)


@pytest.mark.parametrize("backend", BACKENDS)
def test_freund_fracture_time_and_sif(tmp_path, reference, backend):
    require_solver(backend)
    summary, series = run(tmp_path, "freund", FREUND, backend, OPTIONS[backend])
    expected, ref_series = reference["freund"]
    # Time to fracture by (3): measured 0.007 % (FreeFEM, T3 split) and 0.57 % later (GetDP: the
    # J integral's velocities and accelerations are central differences of its displacements,
    # and its waves lag the explicit ones slightly).
    assert summary["fracture_time_K"] == pytest.approx(expected["fracture_time_K"], rel=2e-2)
    if backend == "getdp":
        # Time to fracture by (1) from the ligament's constraint forces (GetDP: the residuals of
        # its own equations at the held dofs, same Q4 mesh): measured 0.013 %. FreeFEM's T3 split
        # gives other ligament forces at h = d (5.7 % here); on a triangle mesh it equals numpy
        # (test_freund_on_triangles_freefem_equals_numpy).
        assert summary["fracture_time_stress"] == pytest.approx(expected["fracture_time_stress"], rel=2e-2)
    m = get_material("homalite-100")
    t, k = ref_series["time"], ref_series["crack/sif"]
    if backend == "freefem":
        late = t > 5 * m.d / m.c_d("plane_strain")          # the near-tip field spans a few cells first
        # K_I(t) after five transit times: T3 and Q4 fields at h = d differ by < 2 % (measured 1.7 %).
    else:
        # Implicit Newmark trails the front with a dispersive tail; once the front is 1.5 J-domain
        # radii past the tip the tail has left the domain (measured 1.25 % after, 2.1 % at 1 radius).
        radius = 0.2 * 0.005                                 # study.j_radius x study.size
        late = t > 1.5 * radius / m.c_d("plane_strain")
    k_other = np.interp(t[late], series["time"], series["crack/sif"])
    assert late.sum() > 0.3 * len(t)
    assert np.max(np.abs(k_other / k[late] - 1)) < 2e-2


def test_freund_on_triangles_freefem_equals_numpy(tmp_path):
    require_solver("freefem")
    overrides = FREUND + ['mesh.cell="tri"']
    ref, ref_series = run(tmp_path / "np", "freund", overrides, "numpy")
    ff, ff_series = run(tmp_path / "ff", "freund", overrides, "freefem")
    # The same discrete system: K_I(t) and both fracture times agree to round-off.
    np.testing.assert_allclose(ff_series["crack/sif"], ref_series["crack/sif"], rtol=1e-7,
                               atol=1e-7 * np.abs(ref_series["crack/sif"]).max())
    assert ff["fracture_time_K"] == pytest.approx(ref["fracture_time_K"], rel=1e-9)
    assert ff["fracture_time_stress"] == pytest.approx(ref["fracture_time_stress"], rel=1e-9)


# ------------------------------------------------------------------ solids: one tetrahedral mesh on all three
TETS = ['mesh.cell="tet"']


@pytest.mark.parametrize("backend", BACKENDS)
def test_strength_rate_3d_on_tetrahedra(tmp_path, backend):
    require_solver(backend)
    expected, _ = run(tmp_path / "np", "strength-rate-3d", TETS, "numpy")
    summary, _ = run(tmp_path / backend, "strength-rate-3d", TETS, backend, OPTIONS[backend])
    # Homogeneous and wave-free on any of the schemes: round-off (measured 2e-16 FreeFEM, 2e-15 GetDP).
    assert summary["fracture_time"] == pytest.approx(expected["fracture_time"], rel=1e-9)
    assert summary["relative_error"] < 1e-9


@pytest.mark.parametrize("backend", ["freefem", *GETDP_LONG])
def test_pulse_threshold_3d_on_tetrahedra(tmp_path, backend):
    require_solver(backend)
    expected, _ = run(tmp_path / "np", "pulse-threshold-3d", TETS, "numpy")
    summary, _ = run(tmp_path / backend, "pulse-threshold-3d", TETS, backend, OPTIONS[backend])
    if backend == "freefem":
        # The same discrete system as numpy's on tetrahedra: round-off (measured 4e-13).
        assert summary["threshold_amplitude"] == pytest.approx(expected["threshold_amplitude"], rel=1e-9)
    else:
        # 1 %, the agreement asked of the solid strip: implicit consistent-mass Newmark does not
        # overshoot the front as the explicit lumped scheme does (measured -0.29 %).
        assert summary["threshold_amplitude"] == pytest.approx(expected["threshold_amplitude"], rel=1e-2)


@pytest.mark.parametrize("backend", ["freefem", *GETDP_LONG])
def test_spall(tmp_path, reference, backend):
    require_solver(backend)
    summary, _ = run(tmp_path, "spall", [], backend, OPTIONS[backend])
    expected = reference["spall"][0]
    d = get_material("pmma-ballistic").d
    # The spall plane is where the reflected tension first exceeds the criterion: a cell
    # boundary, the same one in every scheme (measured: identical).
    assert abs(summary["spall_plane"] - expected["spall_plane"]) < 0.5 * d
    # 2 %: FreeFEM solves the strip on triangles, GetDP with implicit Newmark and consistent
    # mass: the reflected front arrives a fraction of a cell transit later (measured 0.75 % and
    # 0.73 % later than numpy).
    assert summary["spall_time"] == pytest.approx(expected["spall_time"], rel=2e-2)


# A coarse Ravi-Chandar–Knauss run (h = d, a coarser far field) on a triangle mesh, which
# FreeFEM solves as it is: the same discrete system as the numpy backend. No face contact:
# GetDP has no contact, and the mirror's coarser nodes under the line make a mesh FreeFEM refuses.
RCK_COARSE_TRI = ["mesh.cell='tri'", "mesh.cells_per_d=1", "mesh.coarse_size=0.01", "mesh.growth=1.3",
                  "mesh.fine_length=0.01", "fracture.tip.mirror=false"]


@pytest.fixture(scope="module")
def rck_reference(tmp_path_factory):
    """The coarse Ravi-Chandar–Knauss run on the numpy backend (shared by the two backends)."""
    return run(tmp_path_factory.mktemp("rck"), "ravi-chandar-knauss", RCK_COARSE_TRI, "numpy")


@pytest.mark.slow
@pytest.mark.freefem
def test_ravi_chandar_knauss_crack_history_freefem(tmp_path, rck_reference):
    """Initiation, propagation, arrest and reinitiation on FreeFEM and numpy: the same history.

    About 50 s with its numpy reference: ``slow``, run in CI by ``.ci/run`` after the default
    suite (the default suite keeps FreeFEM's criterion (1) agreement on a crack line:
    ``test_freund_on_triangles_freefem_equals_numpy``).
    """
    require_solver("freefem")
    numpy_summary, numpy_series = rck_reference
    freefem_summary, freefem_series = run(tmp_path / "ff", "ravi-chandar-knauss", RCK_COARSE_TRI, "freefem")
    # Same mesh, same explicit scheme, same criterion in Python: every tip advance falls on the
    # same substep, so the event times agree to the round-off of the two solvers (measured 2e-10
    # relative on the arrest time); 1e-6 leaves room for a different summation order.
    for key in ("initiation_time",):
        assert freefem_summary[key] == pytest.approx(numpy_summary[key], rel=1e-6)
    for key in ("arrest_times", "reinitiation_times", "run_mean_speeds"):
        assert len(freefem_summary[key]) == len(numpy_summary[key]) >= 1
        assert freefem_summary[key] == pytest.approx(numpy_summary[key], rel=1e-6)
    assert freefem_summary["run_advances"] == numpy_summary["run_advances"]
    # K_I(t) from the J integral on the transferred nodal fields: same to round-off as well,
    # 2 % (the agreement figure) of its peak as the bound.
    k_np, k_ff = numpy_series["crack/sif"], freefem_series["crack/sif"]
    n = min(len(k_np), len(k_ff))
    assert np.nanmax(np.abs(k_ff[:n] - k_np[:n])) < 0.02 * np.nanmax(np.abs(k_np[:n]))


@pytest.mark.slow
@pytest.mark.getdp
def test_ravi_chandar_knauss_crack_history_getdp(tmp_path, rck_reference):
    """The same crack history on GetDP (implicit Newmark, consistent mass) as on numpy, within 2 %.

    About 6 minutes (128 tip advances, each a new mesh and a -pre launch): ``slow``, and run
    in CI by ``.ci/run`` after the default suite.
    """
    require_solver("getdp")
    numpy_summary, _ = rck_reference
    getdp_summary, _ = run(tmp_path / "gd", "ravi-chandar-knauss", RCK_COARSE_TRI, "getdp", {"block_substeps": 200})
    # 2 % (the figure) on every event time and run speed. What differs is the scheme:
    # GetDP's waves lag the explicit ones (period elongation), its ligament stresses are the
    # residuals of its own equations with a consistent mass; measured: initiation -0.19 %,
    # arrest -0.80 %, reinitiation -0.04 %, mean speeds +0.9 % and +0.4 %.
    assert getdp_summary["initiation_time"] == pytest.approx(numpy_summary["initiation_time"], rel=2e-2)
    for key in ("arrest_times", "reinitiation_times", "run_mean_speeds"):
        assert len(getdp_summary[key]) == len(numpy_summary[key]) >= 1
        assert getdp_summary[key] == pytest.approx(numpy_summary[key], rel=2e-2)
    # Advances per run: measured equal; an advance near an arrest may fall either side of it.
    assert np.all(np.abs(np.subtract(getdp_summary["run_advances"], numpy_summary["run_advances"])) <= 1)
