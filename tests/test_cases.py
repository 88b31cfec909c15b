"""Verification of the closed-form cases through the whole pipeline (case file → orchestrator → results).

The closed forms are derived here again, independently of icrit.criterion.closed_forms:

* linear ramp σ = σ̇t, criterion (5): for t <= τ the window holds all of the history,
  (1/τ)∫_0^t σ̇t' dt' = σ̇t²/(2τ) = σc → t* = sqrt(2σcτ/σ̇), valid when t* <= τ, i.e.
  σ̇ >= 2σc/τ; for t >= τ, (1/τ)∫_{t-τ}^t σ̇t' dt' = σ̇(t - τ/2) = σc → t* = σc/σ̇ + τ/2.
* rectangular pulse A on [0, T]: the window holds at most min(T, τ) of it, so the peak is
  A·min(T, τ)/τ and the threshold amplitude is σc for T >= τ, σcτ/T for T < τ.
* Freund, K = A√t with A = 2p sqrt(c_d(1-2ν)/π)/(1-ν): for t <= τ, (1/τ)∫_0^t A√t' dt' =
  2At^{3/2}/(3τ) = K_IC → t* = (3K_ICτ/(2A))^{2/3}.
"""

from __future__ import annotations

import json
import math

import h5py
import numpy as np
import pytest

from icrit.criterion.blocks import DEFAULT_MAX_BLOCKS
from icrit.errors import InputError, UnknownNameError
from icrit.model.case import list_cases, load_case
from icrit.model.materials import get_material
from icrit.setups import build_setup
from icrit.tools.run import run_case


def ramp_time(rate, sigma_c, tau):
    t_short = math.sqrt(2 * sigma_c * tau / rate)
    return t_short if t_short <= tau else sigma_c / rate + tau / 2


def run(tmp_path, case, overrides=(), name="run"):
    summary = run_case(load_case(case, overrides), tmp_path / name, progress=False)
    with h5py.File(tmp_path / name / "results.h5", "r") as f:
        stored = json.loads(f.attrs["summary"])
        assert bool(f.attrs["complete"])
    return summary, stored


@pytest.mark.parametrize("material", ["homalite-100", "basalt"])
def test_strength_rate_four_decades(tmp_path, material):
    m = get_material(material)
    critical_rate = 2 * m.sigma_c / m.tau            # where the two branches of t* meet
    rates = critical_rate * np.logspace(-2, 2, 5)    # four decades, both branches
    for i, rate in enumerate(rates):
        summary, _ = run(tmp_path, "strength-rate", [f"materials.bar.name='{material}'", f"study.rate={float(rate)!r}"],
                         name=f"r{i}")
        exact = ramp_time(rate, m.sigma_c, m.tau)
        # 1 %: the accuracy asked of the fracture time; the homogeneous state is exact and the
        # window integrates the piecewise-linear history exactly, so far less is expected.
        assert summary["fracture_time"] == pytest.approx(exact, rel=1e-2)
        assert summary["dynamic_strength"] == pytest.approx(rate * exact, rel=1e-2)


@pytest.mark.parametrize("duration_over_tau", [0.3, 2.5])
def test_pulse_threshold_both_branches(tmp_path, duration_over_tau):
    m = get_material("homalite-100")
    T = duration_over_tau * m.tau
    summary, _ = run(tmp_path, "pulse-threshold", [f"loads.pull.history.plateau={T!r}"])
    exact = m.sigma_c * max(1.0, m.tau / T)
    # 1 %: the accuracy asked; the remaining error is the dispersion overshoot of the discrete
    # pulse front at 0.9 x the stability limit (measured ≈ 0.4-0.5 %).
    assert summary["threshold_amplitude"] == pytest.approx(exact, rel=1e-2)


def freund_amplitude(p, m):
    nu = m.nu
    return 2 * p * math.sqrt(m.c_d("plane_strain") * (1 - 2 * nu) / math.pi) / (1 - nu)


def test_freund_sif_history_and_fracture_time(tmp_path):
    m = get_material("homalite-100")
    p = 25.0e6
    summary, _ = run(tmp_path, "freund", [f"loads.face.history.amplitude={p!r}"])
    with h5py.File(tmp_path / "run" / "results.h5", "r") as f:
        t = f["time"][:]
        k = f["crack/sif"][:]
    A = freund_amplitude(p, m)
    h = m.d / 2
    # Skip the first 5 element transit times h/c_d: the √t near-tip field spans only a few cells then.
    window = t > 5 * h / m.c_d("plane_strain")
    ratio = k[window] / (A * np.sqrt(t[window]))
    # 3 %: the accuracy asked of K_I(t) over the window before reflections.
    assert np.all(np.abs(ratio - 1) < 0.03)
    t_star = (3 * m.K_IC * m.tau / (2 * A)) ** (2 / 3)
    assert t_star <= m.tau                          # the branch used above
    # 2 %: the accuracy asked of the time to fracture by criterion (3).
    assert summary["fracture_time_K"] == pytest.approx(t_star, rel=2e-2)


def test_freund_error_converges(tmp_path):
    # Refine the mesh at fixed physical domain and J radius; the fracture-time error by (3)
    # must fall at an observed order close to one (the J domain integral of bilinear fields).
    m = get_material("homalite-100")
    p = 70.0e6
    A = freund_amplitude(p, m)
    t_star = (3 * m.K_IC * m.tau / (2 * A)) ** (2 / 3)
    errors, sizes, stress_times = [], [], []
    for n in (1, 2, 4):
        summary, _ = run(tmp_path, "freund", [f"loads.face.history.amplitude={p!r}", "study.size=0.005",
                                              f"mesh.cells_per_d={n}"], name=f"n{n}")
        errors.append(abs(summary["fracture_time_K"] - t_star) / t_star)
        sizes.append(m.d / n)
        stress_times.append(summary["fracture_time_stress"])
        two_term = summary["two_term_fracture_time_stress"]
    order = np.polyfit(np.log(sizes), np.log(errors), 1)[0]
    # Measured order ≈ 1.2; 0.7 leaves room for the noise of event timing within a substep.
    assert order > 0.7
    # The finest mesh must also meet the accuracy goal on its own (measured 4.5e-4).
    assert errors[-1] < 2e-3
    # Criterion (1) from the ligament's constraint forces: it approaches the two-term estimate
    # (K field plus the regular term -p, derived in icrit.setups.freund) from below, with
    # shrinking steps. Measured 1.758, 1.818, 1.861 µs against 1.94 µs.
    steps = np.diff(stress_times)
    assert np.all(steps > 0) and steps[1] < steps[0]
    assert stress_times[-1] < two_term
    # 5 %: the h = d/4 value is 4 % short of the two-term estimate, which itself neglects the
    # O(sqrt(r)) terms of the near-tip field.
    assert stress_times[-1] == pytest.approx(two_term, rel=5e-2)


# ------------------------------------------------------------------ names of the forms
TIP_CASES = ("freund", "ravi-chandar-knauss", "pmma-crack-speed")


@pytest.mark.parametrize("case", TIP_CASES)
def test_built_in_cases_name_their_forms(case):
    data = load_case(case).data
    form = data["fracture"]["tip"]["form"] if "fracture" in data else data["criterion"]["form"]
    assert form in ("space-time", "stress-intensity")


@pytest.mark.parametrize("given", ["1", 1, "space-time"])
def test_a_form_number_means_the_same_as_its_name(tmp_path, given):
    # A case file of one's own (checked against the description's schema, whose default is a name)
    # and an override may give the number, as an integer or a string (an override as a string: it
    # takes the type of the value it replaces).
    light = ["mesh.method='grid'", "mesh.cells_per_d=1"]
    path = tmp_path / "mine.toml"
    path.write_text(f'extends = "ravi-chandar-knauss"\n\n[fracture.tip]\nform = {json.dumps(given)}\n')
    from_file = build_setup(load_case(str(path), light)).rules[0].rule
    from_override = build_setup(load_case("ravi-chandar-knauss",
                                          [*light, f"fracture.tip.form={str(given)!r}"])).rules[0].rule
    assert from_file.release_form == from_override.release_form == "1"
    assert build_setup(load_case("freund")).rules[0].release_form == "3"


def test_an_unknown_form_is_refused_with_the_valid_names():
    with pytest.raises(UnknownNameError) as info:
        build_setup(load_case("ravi-chandar-knauss", ["fracture.tip.form=element"]))
    assert info.value.kind == "value of fracture.tip.form"
    assert info.value.valid == ["space-time (1)", "stress-intensity (3)"]
    with pytest.raises(UnknownNameError, match="space-time"):
        build_setup(load_case("ravi-chandar-knauss", ["fracture.tip.form='7'"]))
    # A problem description names the forms (its reference page lists them).
    with pytest.raises(UnknownNameError, match="fracture.tip.form.*stress-intensity"):
        load_case("freund", ["fracture.tip.form=element"])


# ------------------------------------------------------------------ the windows' block count
LIGHT = {"ravi-chandar-knauss": ["mesh.method='grid'", "mesh.cells_per_d=1"],
         "ravi-chandar-knauss-experimental-k": ["mesh.method='grid'", "mesh.cells_per_d=1"],
         "pmma-crack-speed": ["mesh.method='grid'", "mesh.cells_per_d=1"]}


@pytest.mark.parametrize("case", sorted(list_cases()))
def test_max_blocks_reaches_the_windows_of_every_setup(case):
    setup = build_setup(load_case(case, LIGHT.get(case, []) + ["numerics.max_blocks=7"]))
    # Wrappers (spall's first event, the crater's damage map) hold the rule with the windows.
    held = [getattr(rule, "rule", rule) for rule in setup.rules]
    windowed = [rule for rule in held if hasattr(rule, "max_blocks")]
    assert windowed and all(rule.max_blocks == 7 for rule in windowed)


@pytest.mark.parametrize("value", ["1", "1025", "2.5", "true", "'32'"])
def test_bad_max_blocks_is_refused_with_the_range(value):
    with pytest.raises(InputError) as info:
        load_case("strength-rate", [f"numerics.max_blocks={value}"])
    assert info.value.field == "numerics.max_blocks"


def test_default_max_blocks_is_the_windows_own():
    from icrit.model.description import SCHEMA

    assert SCHEMA["numerics"].keys["max_blocks"].default == DEFAULT_MAX_BLOCKS


def test_the_summary_says_what_the_window_costs(tmp_path):
    m = get_material("homalite-100")
    summaries = {}
    for blocks in (32, 64):
        summaries[blocks], stored = run(tmp_path, "strength-rate", [f"numerics.max_blocks={blocks}"], name=f"b{blocks}")
        assert stored["window_max_blocks"] == blocks
    coarse, fine = summaries[32], summaries[64]
    assert coarse["window_mode"] == fine["window_mode"] == "block"
    # Twice the blocks, half the block: h/τ and the jump bound (4/27)(h/τ) halve.
    assert coarse["window_block_size"] == 2 * fine["window_block_size"]
    h = coarse["window_block_size"] * coarse["dt"]
    assert coarse["window_error_bound_per_rate"] == pytest.approx(h**2 / (16 * m.tau), rel=1e-9)
    assert coarse["window_error_bound_relative"] == pytest.approx(4 / 27 * h / m.tau, rel=1e-9)
    assert coarse["window_error_bound_relative"] < 0.005            # ~0.46 % with 32 blocks
    assert coarse["window_error_bound_stress"] == pytest.approx(coarse["window_error_bound_relative"] * m.sigma_c)
    assert fine["window_error_bound_relative"] == pytest.approx(coarse["window_error_bound_relative"] / 2, rel=1e-9)
    # A linear ramp is exact in block mode too (the quadratic holds it): the fracture time stays.
    assert fine["fracture_time"] == pytest.approx(coarse["fracture_time"], rel=1e-9)
