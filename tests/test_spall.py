"""The spall case: flyer-plate impact, contact without adhesion, spall plane and threshold speed.

Closed form, derived here again (1D plane waves in uniaxial strain, c = sqrt((λ+2μ)/ρ)):

* Impact of equal plates at V: the interface moves at V/2 and compression σ0 = ρcV/2 runs
  both ways (momentum: ρc·(V − V/2) = σ0). The wave reflects from the flyer's free back face
  as unloading, which reaches the interface at T = 2h_f/c: the flyer is then at rest and
  unstressed, the interface carries nothing and opens (no adhesion); the target holds a
  compressive pulse of length 2h_f.
* At distance x from the target's free face the incident pulse −σ0 arrives at (h_t − x)/c
  and lasts T; its reflection +σ0 arrives 2x/c later. Superposed: −σ0 for min(2x/c, T),
  0 for 2|x − h_f|/c, +σ0 for min(2x/c, T) — a rectangular tensile pulse of amplitude ρcV/2
  and duration min(2x/c, T), first formed at x = h_f at t = (h_t + h_f)/c.
* Window (1/τ)∫_{t−τ}^t σ: its largest value is σ0·min(T, τ)/τ (a window can hold the whole
  tensile pulse and none of the compression), so V* = 2σc·max(1, τ/T)/(ρc).
* For T ≥ τ, at x = h_f a window ending s after the onset of tension holds s of tension and
  τ − s of compression: σ0(2s − τ)/τ = σc at s = (τ/2)(1 + σc/σ0), so
  t* = (h_t + h_f)/c + (τ/2)(1 + σc/σ0).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from icrit.errors import InputError
from icrit.model.case import load_case
from icrit.model.materials import get_material
from icrit.results.files import read_results
from icrit.setups import build_setup
from icrit.setups.spall import element_step_limit, first_crossing, threshold_speed
from icrit.tools.run import run_case

MATERIAL = get_material("pmma-ballistic")


def wave_speed(m):
    lam = m.E * m.nu / ((1 + m.nu) * (1 - 2 * m.nu))
    mu = m.E / (2 * (1 + m.nu))
    return math.sqrt((lam + 2 * mu) / m.rho)


def closed_threshold(m, h_f):
    c = wave_speed(m)
    return 2 * m.sigma_c * max(1.0, m.tau / (2 * h_f / c)) / (m.rho * c)


def closed_spall_time(m, h_f, h_t, V):
    """t* at x = h_f for T >= tau and V >= V* (module docstring)."""
    c = wave_speed(m)
    sigma0 = 0.5 * m.rho * c * V
    return (h_t + h_f) / c + 0.5 * m.tau * (1 + m.sigma_c / sigma0)


#: The dispersion-free step: for quads one cell high the limit is d/c, where central differences
#: carry the 1D pulse exactly; the tolerances of the figure tests rest on it. (The case's default,
#: 0.5, is for runs that go on after the spall; see cases/spall.toml.)
DISPERSION_FREE = "time.safety=0.999"


def run(tmp_path, overrides=(), name="run", monitor=True):
    """Run the case; ``monitor=False`` turns the energy monitor off (numerics.energy_error_limit = 0)."""
    case = load_case("spall", list(overrides))
    if not monitor:
        case.data["numerics"]["energy_error_limit"] = 0.0
    summary = run_case(case, tmp_path / name, progress=False)
    return case, summary, read_results(tmp_path / name, fields=False)


# ----------------------------------------------------------------- closed forms
def test_closed_forms_agree_with_the_derivation():
    m = MATERIAL
    c = wave_speed(m)
    for cells in (2, 3, 6, 10):
        h_f = cells * m.d
        # Same formula, written independently: round-off only.
        assert threshold_speed(m, h_f) == pytest.approx(closed_threshold(m, h_f), rel=1e-12)
    h_f, h_t = 6 * m.d, 16 * m.d
    assert 2 * h_f / c >= m.tau                       # the T >= tau branch
    for factor in (1.05, 1.2, 2.0):
        V = factor * closed_threshold(m, h_f)
        out = first_crossing(m, h_f, h_t, V)
        # first_crossing finds the kinks of the piecewise-linear window exactly: round-off only.
        assert out["time"] == pytest.approx(closed_spall_time(m, h_f, h_t, V), rel=1e-9)
        # The band where the continuum criterion is met at t*: |x - h_f| <= (c tau/2)(1 - sigma_c/sigma0),
        # resolved to the grid spacing of first_crossing (h_t - h_f)/4000.
        half = 0.5 * c * m.tau * (1 - m.sigma_c / (0.5 * m.rho * c * V))
        grid = (h_t - h_f) / 4000
        assert out["band"][0] == pytest.approx(h_f - half, abs=2 * grid)
        assert out["band"][1] == pytest.approx(h_f + half, abs=2 * grid)
        assert out["plane"] == pytest.approx(h_f, abs=2 * grid)
    below = first_crossing(m, h_f, h_t, 0.99 * closed_threshold(m, h_f))
    assert math.isnan(below["time"])
    # The largest window value sigma0 min(T, tau)/tau is sigma_c exactly at V*.
    assert first_crossing(m, h_f, h_t, closed_threshold(m, h_f))["peak"] == pytest.approx(m.sigma_c, rel=1e-12)


def test_quad_strip_step_limit_is_one_cell_transit():
    problem = build_setup(load_case("spall")).problem
    # A bilinear quad with u_y held at all four nodes is a 1D bar element: omega = 2c/h exactly.
    assert element_step_limit(problem) == pytest.approx(MATERIAL.d / wave_speed(MATERIAL), rel=1e-12)
    assert element_step_limit(problem, constrained=False) < element_step_limit(problem)


# ----------------------------------------------------------------- the default speed (spalls)
def test_spall_plane_time_momentum_and_separation(tmp_path):
    m = MATERIAL
    # At the dispersion-free step the cells cut free at the spall ring in the mesh's highest mode
    # (r = 0.999), their physical energies 45 x the impact energy within 18 substeps: the monitor
    # stops such a run (test_energy_monitor), so it is off here. Every figure checked below is set
    # at or before the first release, or belongs to the flyer and the interface (apart from the
    # target from T on, before any release), or is the momentum, which releases carry over exactly.
    case, summary, results = run(tmp_path, ["output.record_every=1", DISPERSION_FREE], monitor=False)
    d, c = m.d, wave_speed(m)
    n_f, n_t = case.data["mesh"]["columns"]["flyer"], case.data["mesh"]["columns"]["target"]
    h_f, h_t, V = n_f * d, n_t * d, case.data["loads"]["flyer"]["value"][0]
    assert V > closed_threshold(m, h_f)                        # the default spalls
    assert summary["spalled"]
    # The spall plane: one d, the accuracy asked (the continuum band is +-0.53 d here).
    assert abs(summary["spall_plane"] - h_f) <= d
    assert summary["closed_form_spall_plane"] == pytest.approx(h_f, abs=1e-3 * d)
    # Spall time: a set's criterion is the mean over the two cells around it (2d), so the
    # onset of tension there is spread over a cell transit d/c.
    assert abs(summary["spall_time"] - closed_spall_time(m, h_f, h_t, V)) <= d / c
    events = results.events
    kinds = set(events["kind"].tolist())
    assert kinds == {"separation", "release"}
    spalls = events["kind"] == "release"
    assert events["time"][spalls].min() == pytest.approx(summary["spall_time"], rel=1e-12)

    # The contact pressure is the impact stress rho c V / 2; at 0.999 of the dispersion-free step
    # the discrete front overshoots by O(1 - 0.999) (measured 1.0010 sigma0).
    assert summary["interface_peak_pressure"] == pytest.approx(0.5 * m.rho * c * V, rel=1e-2)
    # Contact opens once the unloading from the flyer's back face has crossed the cells either
    # side of the interface: between T and T + 2 d/c (a cell transit, plus the front's width).
    T = 2 * h_f / c
    t_open = summary["interface_open_time"]
    assert T <= t_open <= T + 2 * d / c
    # Momentum: no external force in x (the symmetry planes act in y), releases carry it over.
    p = results.series["probes/momentum"]
    mass_flyer = m.rho * h_f * d * case.data["mesh"]["ny"]
    assert np.max(np.abs(p - mass_flyer * V)) <= 1e-10 * mass_flyer * V
    # The flyer stops: at 0.999 of the dispersion-free step its leftover ringing is O(1e-3)
    # of the impact speed at most (measured 2e-5).
    v_flyer = results.series["probes/flyer_velocity"]
    after = results.time > t_open
    assert after.sum() >= 3
    assert np.max(np.abs(v_flyer[after])) <= 1e-3 * V
    # No interpenetration after opening (there is no re-contact): in the continuum the faces rest
    # at zero gap until the tension returns. The released face nodes ring in the (-1)^n mode that
    # the leapfrog carries undamped near its limit (+-1e-3 of V T/2 here); over two substeps that
    # mode averages out, and what is left must not close the gap (round-off aside).
    gap = results.series["interface/gap"][after]
    two_step_mean = 0.5 * (gap[1:] + gap[:-1])
    assert two_step_mean.min() >= -1e-9 * V * T / 2


# ----------------------------------------------------------------- threshold by linearity
@pytest.mark.parametrize("flyer_cells, target_cells", [(6, 16), (2, 8)])
def test_threshold_speed_from_linearity(tmp_path, flyer_cells, target_cells):
    m = MATERIAL
    h_f = flyer_cells * m.d
    exact = closed_threshold(m, h_f)
    T = 2 * h_f / wave_speed(m)
    assert (T >= m.tau) == (flyer_cells == 6)                 # both branches of max(1, tau/T)
    speeds = (0.4 * exact, 0.8 * exact)
    thresholds = []
    for i, V in enumerate(speeds):
        # No fracture, but at the dispersion-free step the sharp fronts of a 2-cell flyer hold up to
        # 11 % of the energy in motion the grid does not resolve (m Δv²/8 per front node; 3 % with
        # 6 cells, measured), beyond the monitor's 10 %: the energies are not what is tested here.
        _, summary, _ = run(tmp_path, [f"loads.flyer.value=[{V!r}, 0.0]", f"mesh.columns.flyer={flyer_cells}",
                                       f"mesh.columns.target={target_cells}", DISPERSION_FREE],
                            name=f"v{i}", monitor=False)
        assert not summary["spalled"]
        thresholds.append(summary["threshold_speed"])
        # 2 %: the accuracy asked (measured 4e-5 at the dispersion-free step, 0.999 of d/c).
        assert summary["threshold_speed"] == pytest.approx(exact, rel=2e-2)
    # Below the first fracture release the run is linear in V, the contact opening included
    # (it depends on the sign of the stress only): the two estimates agree to round-off.
    assert thresholds[0] == pytest.approx(thresholds[1], rel=1e-9)


def test_threshold_near_t_equal_tau_follows_the_cell_averaged_closed_form(tmp_path):
    """T = 1.005 tau: the set criterion averages over 2d, its fronts rise over 2d/c ~ tau/3.

    Derivation of the averaged peak for T >= tau: the tensile pulse averaged over [x-d, x+d]
    is a trapezoid with ramps r = 2d/c and plateau p = T - r; a window tau >= p centred on it
    reaches (tau - p)/2 = s into each ramp and holds sigma0 (tau - s^2/r), so
    V*_set = V* tau / (tau - s^2/r) (at positions far enough beyond h_f that the compression
    before the pulse lies outside that window; the 20-cell target has them).
    """
    m = MATERIAL
    c = wave_speed(m)
    h_f = 3 * m.d
    T = 2 * h_f / c
    r = 2 * m.d / c
    p_len = T - r
    s = 0.5 * (m.tau - p_len)
    assert T >= m.tau and 0 < s <= r
    v_set = closed_threshold(m, h_f) * m.tau / (m.tau - s * s / r)
    _, summary, _ = run(tmp_path, ["loads.flyer.value=[30.0, 0.0]", "mesh.columns.flyer=3", "mesh.columns.target=20",
                                   DISPERSION_FREE])
    # The averaged closed form of the module: same formula by a midpoint rule over 64 points of
    # the 2d (ramps as 64-step staircases): 1e-3.
    assert summary["closed_form_threshold_speed_set"] == pytest.approx(v_set, rel=1e-3)
    # The run against it: 0.999 of the dispersion-free step, O(1e-3) (measured 6e-5) ...
    assert summary["threshold_speed"] == pytest.approx(v_set, rel=1e-3)
    # ... and the point closed form, which does not see the spatial average, is 9 % lower.
    assert summary["threshold_speed"] / closed_threshold(m, h_f) - 1 > 0.05


def test_triangle_strip_spalls_at_the_flyer_thickness(tmp_path):
    m = MATERIAL
    case, summary, _ = run(tmp_path, ["mesh.cell='tri'"])
    h_f = case.data["mesh"]["columns"]["flyer"] * m.d
    assert summary["spalled"]
    assert abs(summary["spall_plane"] - h_f) <= m.d            # one d, the accuracy asked
    p_drift = summary["momentum_relative_drift"]
    assert p_drift <= 1e-10                                     # conserved to round-off


def test_thin_target_is_refused():
    with pytest.raises(InputError, match="mesh.columns.target"):
        build_setup(load_case("spall", ["mesh.columns.flyer=4", "mesh.columns.target=8"]))


def test_contact_stress_is_the_mean_of_the_adjacent_cells():
    """In 1D the rule's normal stress is the tie force: the mean σxx of the two cells at the interface."""
    import tempfile

    from icrit.run.backend import get_backend

    setup = build_setup(load_case("spall", ["loads.flyer.value=[30.0, 0.0]"]))
    contact = setup.rules[0]
    problem = setup.problem
    from icrit.run.orchestrator import choose_dt

    backend = get_backend("numpy")(problem, tempfile.mkdtemp(), setup.backend_options)
    dt = choose_dt(setup, backend)
    backend.start(dt)
    contact.attach(backend, problem, dt)
    backend.advance(5)
    stress = backend.cell_field("stress")[:, 0]
    x = problem.mesh.centroids()[:, 0]
    near = np.argsort(np.abs(x - contact.line))[:2]
    expected = stress[near].mean()
    assert expected < 0                                           # compressed at impact
    got = contact.normal_stress(backend.nodal_field("displacement"))
    # Same element formula on the same displacements: round-off only.
    assert np.allclose(got, expected, rtol=1e-12, atol=0.0)


# ----------------------------------------------------------------- bisection (slow)
@pytest.mark.slow
def test_threshold_by_bisection_matches_linearity(tmp_path):
    m = MATERIAL
    # The dispersion-free step, as for the linearity tests; the runs that spall go on after it,
    # where the monitor would stop them (see test_spall_plane_time_momentum_and_separation).
    _, summary, _ = run(tmp_path, ["loads.flyer.value=[30.0, 0.0]", DISPERSION_FREE], name="linear", monitor=False)
    v_lin = summary["threshold_speed"]
    # An off-centre bracket, so that no probe lands on v_lin itself (where the peak is sigma_c).
    lo, hi = 0.95 * v_lin, 1.07 * v_lin
    for i in range(5):                                          # 12 % -> 0.4 % bracket
        mid = 0.5 * (lo + hi)
        _, s, _ = run(tmp_path, [f"loads.flyer.value=[{mid!r}, 0.0]", DISPERSION_FREE], name=f"b{i}", monitor=False)
        if s["spalled"]:
            hi = mid
        else:
            lo = mid
    # The runs that fracture and those that do not are split at v_lin (to round-off).
    assert lo * (1 - 1e-9) <= v_lin <= hi * (1 + 1e-9)
    # 2 %: the accuracy asked, against the closed form.
    assert 0.5 * (lo + hi) == pytest.approx(closed_threshold(m, 6 * m.d), rel=2e-2)


def test_interface_and_columns_are_refused_where_they_cannot_hold():
    """The interface entry needs couple sets between two groups that touch, and the column
    blocks of the rectangle must not take its own group names: each refusal names the key."""
    from icrit.model.case import load_case

    def build(*sets, drop=None, columns=None):
        case = load_case("spall", list(sets))
        if columns:
            case.data["mesh"]["columns"] = columns         # a new block (--set changes a block's count only)
        if drop:
            # The description alone (the study would refuse the missing entry first).
            del case.data["fracture"][drop]
            case.data["case"]["study"] = ""
            case.data["time"]["end"] = 1e-6
        return build_setup(case)

    # Without the split-node target no couple set joins flyer and target.
    with pytest.raises(InputError, match=r"fracture.interface.between.*split-node"):
        build(drop="target")
    # The flyer and the interface's own group twice, or a group that touches nothing: refused.
    with pytest.raises(InputError, match=r"fracture.interface.between.*two different"):
        build("fracture.interface.between=['flyer', 'flyer']")
    with pytest.raises(InputError, match=r"fracture.interface.between.*touch"):
        build("fracture.target.groups=['target', 'gap']", columns={"flyer": 2, "gap": 1, "target": 8})
    with pytest.raises(InputError, match=r"mesh.columns.all"):
        build(columns={"flyer": 2, "all": 1, "target": 8})
    with pytest.raises(InputError, match=r"mesh.nx.*sum of mesh.columns"):
        build("mesh.nx=5")
    with pytest.raises(InputError, match=r"loads.flyer.value"):
        build("loads.flyer.value=[70.0, 1.0]")
