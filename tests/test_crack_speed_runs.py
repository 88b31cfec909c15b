"""Full finite-element crack runs against the steady law of criterion (1) and its variants.

ravi-chandar-knauss on a mesh fine along the crack line and coarse elsewhere; the steady stretch of
each run of propagation (:func:`icrit.results.crack_history.steady_phase`) is compared with
v = (d/τ)(K̄_w/K_IC)² at its causal window mean K̄_w (:mod:`icrit.criterion.crack_speed`). The full
runs are ``long`` (20-45 s each), and so are the variants on a short coarse run (8 s).
"""

from __future__ import annotations

import math

import pytest

from icrit.model.case import load_case
from icrit.model.materials import get_material
from icrit.tools.run import run_case

HOMALITE = get_material("homalite-100")

#: The far field coarse, the crack line at h = d/2 over 10 mm (the default case's line is 12 mm).
LINE_AT_HALF_D = ["mesh.cells_per_d=2", "mesh.coarse_size=0.01", "mesh.growth=1.3", "mesh.fine_length=0.01"]

#: The same at h = d (the d-test changes d, so h follows it).
LINE_AT_D = ["mesh.cells_per_d=1", "mesh.coarse_size=0.01", "mesh.growth=1.3", "mesh.fine_length=0.01"]


def _steady(summary):
    """(K̄_w / K_IC, measured speed, speed / law) of every run with a steady stretch."""
    return [(k / HOMALITE.K_IC, v, ratio) for k, v, ratio in
            zip(summary["steady_sif_window_mean"], summary["steady_mean_speed"], summary["steady_speed_over_law"],
                strict=True) if ratio is not None]


@pytest.mark.long
def test_rck_steady_runs_follow_the_law_at_three_load_levels(tmp_path):
    found = []
    for scale in (0.5, 1.0, 2.0):
        summary = run_case(load_case("ravi-chandar-knauss", LINE_AT_HALF_D + [f"loads.face.history.scale={scale}"]),
                           tmp_path / f"x{scale}", progress=False)
        steady = _steady(summary)
        assert steady, scale
        for kappa, speed, ratio in steady:
            # The steady stretch follows the law within 10 % (measured at 0.5, 1, 2 × 3.5 MPa: 1.06 and 1.04
            # at K̄_w = 1.3 and 1.4 K_IC, 0.98 at 3.9 K_IC; the 10.5 MPa run at 5.1 K_IC is 0.90).
            assert ratio == pytest.approx(1.0, abs=0.10), (scale, kappa, speed)
        found += [kappa for kappa, _, _ in steady]
    # The three levels span K̄_w from near K_IC to ~4 K_IC.
    assert min(found) < 1.5 and max(found) > 3.5


@pytest.mark.long
def test_rck_steady_speed_does_not_depend_on_d(tmp_path):
    # d × {1/2, 1, 2} through K_IC × {1/√2, 1, √2} with σc, τ and the load fixed: the law
    # v = 2 K̄²/(π σc² τ) has no d in it (h = d follows d).
    speeds = {}
    for factor in (0.5, 1.0, 2.0):
        k_ic = HOMALITE.K_IC * math.sqrt(factor)
        summary = run_case(load_case("ravi-chandar-knauss", LINE_AT_D + [f"materials.sheet.K_IC={k_ic!r}"]),
                           tmp_path / f"d{factor}", progress=False)
        speeds[factor] = summary["steady_mean_speed"]
        assert len(speeds[factor]) == 2 and None not in speeds[factor]
    for run in range(2):
        values = [speeds[f][run] for f in speeds]
        # Within 10 % of each other (measured 38.5 / 39.1 / 40.0 m/s and 45.3 / 45.8 / 46.8 m/s).
        assert max(values) / min(values) < 1.10


# ------------------------------------------------------------------ the variants, short and coarse
#: h = d on an 8 mm line in a coarser far field, the first run only (to 105 µs): ~2.5 s a run.
SHORT = ["mesh.cells_per_d=1", "mesh.coarse_size=0.02", "mesh.growth=1.5", "mesh.fine_length=0.008",
         "time.end=1.05e-4", "output.snapshots=0"]


@pytest.fixture(scope="module")
def variant_runs(tmp_path_factory):
    base = tmp_path_factory.mktemp("variants")
    variants = {"point": [], "reset": ["fracture.tip.history='reset'"],
                "release": [f"fracture.tip.release_length={4 * HOMALITE.d!r}"]}
    return {name: run_case(load_case("ravi-chandar-knauss", SHORT + extra), base / name, progress=False)
            for name, extra in variants.items()}


@pytest.mark.long
def test_variants_run_at_their_own_laws(variant_runs):
    # (Its fast siblings: the laws on the line model, tests/test_crack_speed.py, and the point and
    # reset runs of the crack-speed study, tests/test_crack_speed_study.py.)
    point, reset, release = (variant_runs[name] for name in ("point", "reset", "release"))
    assert point["history"] == "point" and reset["history"] == "reset"
    assert release["release_length"] == pytest.approx(4 * HOMALITE.d)
    # Each steady stretch at its own law within 15 % on this coarse, short run (measured here: point
    # 1.02, reset 1.08, release 4d 1.08; on the full runs at h = d/2: 1.0-1.06).
    for summary in (point, reset, release):
        assert summary["steady_speed_over_law"][0] == pytest.approx(1.0, abs=0.15)
    # At K̄_w ≈ 2.3 K_IC the reset law (d/τ)κ is about κ times slower than (d/τ)κ², and four d per
    # release runs faster than one.
    kappa = point["steady_sif_window_mean"][0] / HOMALITE.K_IC
    assert reset["steady_mean_speed"][0] < point["steady_mean_speed"][0] / (0.8 * kappa)
    assert release["steady_mean_speed"][0] > 1.5 * point["steady_mean_speed"][0]


def test_a_release_length_off_the_mesh_is_refused(tmp_path):
    from icrit.errors import InputError

    with pytest.raises(InputError) as info:
        run_case(load_case("ravi-chandar-knauss", SHORT + [f"fracture.tip.release_length={1.5 * HOMALITE.d!r}"]),
                 tmp_path / "bad", progress=False)
    assert info.value.field == "fracture.tip.release_length"
    assert not (tmp_path / "bad" / "results.h5").exists()


@pytest.mark.long
def test_the_experimental_k_level(tmp_path):
    from icrit.criterion.crack_speed import steady_speed

    m = HOMALITE
    summary = run_case(load_case("ravi-chandar-knauss-experimental-k", LINE_AT_HALF_D), tmp_path / "k",
                       progress=False)
    # K_I as the experiment measured it: the window mean stays within 0.4-0.7 MPa√m over run 1
    # (measured 0.46-0.65 on the case's own mesh), K_I just before initiation near K_IC.
    assert 0.4e6 < summary["run_sif_mean_min"][0] < summary["run_sif_mean_max"][0] < 0.7e6
    assert summary["sif_at_initiation"] == pytest.approx(m.K_IC, rel=0.15)
    # Run 1 at the law's speed (the law at 0.6 MPa√m: 10.7 m/s), 1/40 of the experiment's ~0.45 c_R. Its
    # mean speed is not the law at one K: K_w moves over 0.46-0.65 MPa√m in the run, whose law speeds
    # span 0-13 m/s, so 25 % (measured 11.2 m/s, 4.5 % above the law at 0.6).
    assert summary["steady_speed_over_law"][0] == pytest.approx(1.0, abs=0.10)
    assert summary["run_mean_speeds"][0] == pytest.approx(steady_speed(0.6e6, m), rel=0.25)
    assert summary["run_mean_speeds"][0] < 0.05 * 0.45 * summary["c_R"]
