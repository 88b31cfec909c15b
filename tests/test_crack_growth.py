"""Crack growth along a line: K_I of a moving crack, the two growth cases, bad input.

The closed forms are derived here again:

* Freund: a semi-infinite crack whose faces get a step pressure p has
  K_I = A sqrt(t), A = 2p sqrt(c_d (1-2ν)/π)/(1-ν) (plane stress: ν → ν/(1+ν)); if the
  tip then runs at constant speed v with the faces it opens loaded too (the
  equivalent of a plane tensile wave), K_I(t) = k(v) A sqrt(t) (Freund's universal
  function).
* k(v) from the Wiener-Hopf factorisation of the Rayleigh function
  R(ζ) = (b² − 2ζ²)² + 4ζ² sqrt(a² − ζ²) sqrt(b² − ζ²) (slownesses a = 1/c_d, b = 1/c_s):
  R = 2(b² − a²)(c² − ζ²) S(ζ) with c = 1/c_R and S → 1 at infinity; S = S₊S₋ by a
  Cauchy integral of the phase Θ of R over the cut a < η < b,
  S₊(ζ) = exp{−(1/π)∫Θ/(η + ζ)dη}, S₋(ζ) = S₊(−ζ). The factor regular for Re ζ < a holds
  the zero ζ = c, so k(v) = (1 − v/c_R)/sqrt(1 − v/c_d) · S₋(1/v). The factorisation is
  checked below at ζ = 0 (S₊(0)² = S(0) = b⁴/(2(b² − a²)c²)) and at ζ = 2b.
* Criterion (1) ahead of a tip running steadily under a dynamic K: a point the tip
  approaches from distance s sees σ̄(s) = K sqrt(2/π)(sqrt(s + d) − sqrt(s))/d; when the
  tip reaches it its window is (1/(vτ))∫_0^{vτ} σ̄ ds, which equals σc at the speed v(K).
"""

from __future__ import annotations

import math

import h5py
import numpy as np
import pytest

from icrit.adapters._contact import GAP_TOLERANCE
from icrit.criterion.lefm import universal_function_k
from icrit.discrete.fem import lumped_mass
from icrit.errors import InputError
from icrit.model.case import load_case
from icrit.model.materials import get_material
from icrit.results.crack_history import crack_history, moving_average
from icrit.results.files import ResultsWriter
from icrit.rules.base import FractureRule
from icrit.rules.crack_line import advance_speeds
from icrit.run.orchestrator import Orchestrator
from icrit.setups import build_setup
from icrit.setups.crack_faces import FACE_CONTACT, MIRROR_CELL_SIZE
from icrit.setups.crack_growth import moving_crack_setup
from icrit.tools.run import run_case

HOMALITE = get_material("homalite-100")
PMMA = get_material("pmma-crack-speed")
STRESS = "plane_stress"


# ------------------------------------------------------------------ k(v), derived here
def _gauss(f, lo, hi, n=200):
    """∫_lo^hi f by Gauss-Legendre after η = lo + (hi - lo)(1 - cos θ)/2 (end-point square roots)."""
    x, w = np.polynomial.legendre.leggauss(n)
    theta = 0.5 * math.pi * (x + 1)
    eta = lo + 0.5 * (hi - lo) * (1 - np.cos(theta))
    jac = 0.5 * (hi - lo) * np.sin(theta) * 0.5 * math.pi
    return float(np.sum(w * f(eta) * jac))


def _slownesses(material):
    return 1 / material.c_d(STRESS), 1 / material.c_s(STRESS)


def _phase(eta, a, b):
    # Phase of R on the upper side of the cut, from complex arithmetic (sqrt(a² − η²) = i sqrt(η² − a²)).
    alpha = 1j * np.sqrt(eta**2 - a**2)
    beta = np.sqrt(b**2 - eta**2)
    return np.angle((b**2 - 2 * eta**2) ** 2 + 4 * eta**2 * alpha * beta)


def _log_s_plus(zeta, a, b):
    kink = b / math.sqrt(2)        # Θ = π/2 there: split the integral
    f = lambda eta: _phase(eta, a, b) / (eta + zeta)          # noqa: E731
    return -(_gauss(f, a, kink) + _gauss(f, kink, b)) / math.pi


def _rayleigh_real(zeta, a, b):
    """R(ζ) for real ζ > b, where both square roots are imaginary and R is real."""
    return (b**2 - 2 * zeta**2) ** 2 - 4 * zeta**2 * math.sqrt(zeta**2 - a**2) * math.sqrt(zeta**2 - b**2)


def k_of_v(v, material):
    a, b = _slownesses(material)
    from scipy.optimize import brentq

    c = brentq(lambda z: _rayleigh_real(z, a, b), b * (1 + 1e-9), 2 * b)     # Rayleigh slowness
    c_R = 1 / c
    return (1 - v / c_R) / math.sqrt(1 - v / material.c_d(STRESS)) * math.exp(_log_s_plus(-1 / v, a, b))


def test_wiener_hopf_factorisation_and_k():
    m = HOMALITE
    a, b = _slownesses(m)
    c = 1 / m.c_R(STRESS)
    # At ζ = 0: S₊(0) = S₋(0) and S(0) = R(0)/(2(b² − a²)c²) = b⁴/(2(b² − a²)c²).
    s0 = b**4 / (2 * (b**2 - a**2) * c**2)
    # 1e-6: Gauss-Legendre with 2 x 200 points on the smooth (substituted) integrand.
    assert math.exp(2 * _log_s_plus(0.0, a, b)) == pytest.approx(s0, rel=1e-6)
    # At ζ = 2b (off the cuts, R real): S₊(2b) S₋(2b) = R(2b) / (2(b² − a²)(c² − 4b²)).
    z = 2 * b
    product = math.exp(_log_s_plus(z, a, b) + _log_s_plus(-z, a, b))
    assert product == pytest.approx(_rayleigh_real(z, a, b) / (2 * (b**2 - a**2) * (c**2 - z**2)), rel=1e-6)
    # The library's k(v) is the same function (1e-6: two quadratures of the same integral).
    for fraction in (0.1, 0.3, 0.6, 0.9):
        v = fraction * m.c_R(STRESS)
        assert universal_function_k(v, m, STRESS) == pytest.approx(k_of_v(v, m), rel=1e-6)
    assert universal_function_k(0.0, m, STRESS) == 1.0
    assert universal_function_k(m.c_R(STRESS), m, STRESS) == pytest.approx(0.0, abs=1e-12)


def _moving_run(tmp_path, fraction):
    m = HOMALITE
    v = fraction * m.c_R(STRESS)
    setup = moving_crack_setup(m, analysis=STRESS, pressure=10e6, speed=v, cells=300, size=0.01)
    summary = Orchestrator(setup, "numpy", tmp_path / f"v{fraction}", store=ResultsWriter, progress=False).run()
    with h5py.File(tmp_path / f"v{fraction}" / "results.h5", "r") as f:
        t, k, x = f["time"][:], f["crack/sif"][:], f["crack/tip_x"][:]
    return summary, t, k, x


def test_release_frees_the_old_tip_and_holds_the_new_one(tmp_path):
    from icrit.run.backend import get_backend

    m = HOMALITE
    setup = moving_crack_setup(m, analysis=STRESS, pressure=10e6, speed=0.5 * m.c_R(STRESS), cells=80,
                               size=0.004, start_fraction=0.0)
    backend = get_backend("numpy")(setup.problem, tmp_path, {})
    dt = 0.9 * backend.critical_dt(released=True)
    backend.start(dt)
    rule = setup.rules[0]
    rule.attach(backend, setup.problem, dt)
    step = 0
    while rule.advances < 3:
        backend.advance(1)
        step += 1
        rule.after_substep(backend, step)
    for _ in range(20):                     # let the released faces open
        backend.advance(1)
    u = backend.nodal_field("displacement")
    line = rule.line_nodes
    at_tip = line[np.isclose(rule.line_x, rule.x_tip, rtol=0, atol=1e-12)]
    behind = line[(rule.line_x >= rule.x_tip0 - 1e-12) & (rule.line_x < rule.x_tip - 1e-12)]
    # The node at the tip is still held; every node behind it, the initial tip's included, is free
    # and opened by the face pressure.
    assert np.all(u[at_tip, 1] == 0.0)
    assert len(behind) == 3 and np.all(u[behind, 1] > 0.0)


@pytest.mark.parametrize("fraction", [0.3, 0.6])
def test_moving_crack_sif_against_freund_and_k(tmp_path, fraction):
    m = HOMALITE
    summary, t, k, x = _moving_run(tmp_path, fraction)
    nu = m.nu / (1 + m.nu)
    amplitude = 2 * 10e6 * math.sqrt(m.c_d(STRESS) * (1 - 2 * nu) / math.pi) / (1 - nu)
    ratio = k / (amplitude * np.sqrt(np.maximum(t, 1e-300)))
    t_start, t_end = summary["t_start"], t[-1]
    # Stationary phase (after 20 cell transits, when the √t field spans the J domain's inner
    # part; before the start): Freund's K_I within 1 % (the J domain integral at 30 cells of radius).
    h = 0.01 / 300
    still = (t > 20 * h / m.c_d(STRESS)) & (t < t_start)
    assert np.all(np.abs(ratio[still] - 1) < 0.01)
    # Running phase: each node release makes K_I swing by tens of per cent within the release
    # interval; over the last 40 % of the run (> 10 releases, after the start transient) its mean
    # is k(v) within 3 % (measured within 1 % at 0.3 and 0.6 c_R).
    late = t > t_end - 0.4 * (t_end - t_start)
    expected = k_of_v(fraction * m.c_R(STRESS), m)
    assert float(np.mean(ratio[late])) == pytest.approx(expected, rel=0.03)
    # The common approximation (1 − v/c_R)/sqrt(1 − v/c_d) would be off by more than that.
    v = fraction * m.c_R(STRESS)
    approximation = (1 - fraction) / math.sqrt(1 - v / m.c_d(STRESS))
    assert abs(approximation - expected) / expected > 0.05
    # The tip ran at the prescribed speed: one node spacing per h/v.
    moved = x[-1] - x[0]
    assert moved == pytest.approx(v * (t_end - t_start), abs=h)


# ------------------------------------------------------------------ ledger helpers
def test_crack_history_and_speeds():
    times = [1.0, 2.0, 3.0, 4.0, 20.0, 22.0, 24.0]
    x = [1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0]
    history = crack_history(times, x, arrest_gap=5.0, window=2)
    assert history.initiation_time == 1.0
    assert history.arrest_times == [4.0] and history.reinitiation_times == [20.0]
    assert [r.mean_speed for r in history.runs] == [1.0, 0.5]
    assert np.allclose(advance_speeds(times[:4], x[:4], 2)[1:], 1.0)
    with pytest.raises(InputError):
        crack_history(times, x, arrest_gap=0.0)


def test_moving_average_of_a_line_is_the_line():
    t = np.linspace(0.0, 10.0, 101)
    values = 3.0 * t + 1.0
    mean = moving_average(t, values, 2.0)
    inner = (t >= 1.0) & (t <= 9.0)
    # A centred average of a linear function is the function itself (to round-off).
    assert np.allclose(mean[inner], values[inner], rtol=1e-12)


# ------------------------------------------------------------------ Ravi-Chandar & Knauss (coarse)
#: Coarse but meaningful: h = d, a coarser far field; the crack-length history is within
#: 2 % of the h = d/2 default (see icrit bench convergence).
RCK_COARSE = ["mesh.cells_per_d=1", "mesh.coarse_size=0.01", "mesh.growth=1.3", "mesh.fine_length=0.01"]


#: Substeps between two readings of the momentum (it is conserved exactly, so a sample shows it).
MOMENTUM_EVERY = 8


class LineWatch(FractureRule):
    """Watches every substep of a run: the lowest u_y of the line nodes, the body's x momentum
    and the force of the faces' contact (it changes nothing)."""

    def __init__(self, mesh, body_cells, line_nodes, material, analysis):
        self.line_nodes = line_nodes
        xy = mesh.points[mesh.cells[body_cells]]
        mass = lumped_mass(xy, material.rho, mesh.cell_type, analysis)
        self.node_mass = np.bincount(mesh.cells[body_cells].ravel(), weights=mass.ravel(), minlength=mesh.n_nodes)
        self.min_uy = math.inf
        self.min_uy_at = None
        self.worst_momentum = 0.0
        self.worst_tangential = 0.0
        self.min_normal_force = math.inf
        self.max_active = 0

    def attach(self, backend, problem, dt):
        self.contact = None
        if problem.contacts:
            (contact_pass,) = backend.passes()
            self.contact = contact_pass.surface(FACE_CONTACT)

    def after_substep(self, backend, step):
        u = backend.nodal_field("displacement")
        low = int(np.argmin(u[self.line_nodes, 1]))
        if u[self.line_nodes[low], 1] < self.min_uy:
            self.min_uy = float(u[self.line_nodes[low], 1])
            self.min_uy_at = (backend.time, float(backend.problem.mesh.points[self.line_nodes[low], 0]))
        if step % MOMENTUM_EVERY == 0:
            # Σ m v_x against Σ m |v_x|: no load, constraint or contact force acts along x.
            v = backend.nodal_field("velocity")[:, 0]
            scale = float(self.node_mass @ np.abs(v))
            if scale > 0:
                self.worst_momentum = max(self.worst_momentum, abs(float(self.node_mass @ v)) / scale)
        if self.contact is not None:
            self.worst_tangential = max(self.worst_tangential, abs(float(self.contact.force[0])))
            self.min_normal_force = min(self.min_normal_force, self.contact.normal_force)
            self.max_active = max(self.max_active, self.contact.active_nodes)
        return []

    def state(self):
        return None

    def set_state(self, state):
        pass


def watched_run(case, out):
    """Run a crack-growth case with a :class:`LineWatch`: (summary, watch)."""
    setup = build_setup(case)
    mesh = setup.problem.mesh
    body = mesh.cell_groups.get("body", np.arange(mesh.n_cells))
    watch = LineWatch(mesh, body, np.unique(mesh.edge_groups["bottom"]), setup.problem.materials[0],
                      setup.problem.analysis)
    setup.rules.append(watch)
    summary = Orchestrator(setup, "numpy", out, store=ResultsWriter, case_name=case.name, case_hash=case.hash,
                           parameters=case.data, progress=False).run()
    return summary, watch


@pytest.fixture(scope="module")
def rck(tmp_path_factory):
    out = tmp_path_factory.mktemp("rck") / "run"
    case = load_case("ravi-chandar-knauss", RCK_COARSE)
    summary, watch = watched_run(case, out)
    with h5py.File(out / "results.h5", "r") as f:
        kinds = f["events/kind"].asstr()[:]
        adv = kinds == "tip-advance"
        data = {"t": f["time"][:], "k": f["crack/sif"][:], "length": f["crack/length"][:],
                "t_adv": f["events/time"][:][adv], "x_adv": f["events/x"][:][adv],
                "energy": {name: f[f"energy/{name}"][:] for name in f["energy"]},
                "line_min_uy": f["probes/line_min_uy"][:]}
    data["watch"] = watch
    # The pulses of loads.face by the names the assertions use: pulse1_start, pulse2_rise, ...
    pulses = case.data["loads"]["face"]["history"]["pulses"]
    load = {f"pulse{i + 1}_{key}": value for i, pulse in enumerate(pulses) for key, value in pulse.items()}
    return load, summary, data


@pytest.mark.long
def test_rck_initiation_run_arrest_reinitiation(rck):
    load, summary, data = rck
    end_1 = load["pulse1_start"] + load["pulse1_rise"] + load["pulse1_plateau"] + load["pulse1_decay"]
    start_2 = load["pulse2_start"]
    end_2 = start_2 + load["pulse2_rise"] + load["pulse2_plateau"] + load["pulse2_decay"]
    # Initiation while the first pulse acts (measured 27 µs, on the plateau).
    assert load["pulse1_start"] < summary["initiation_time"] < end_1
    # Exactly one arrest and one reinitiation: two runs.
    assert len(summary["arrest_times"]) == 1 and len(summary["reinitiation_times"]) == 1
    arrest, again = summary["arrest_times"][0], summary["reinitiation_times"][0]
    # The arrest follows the end of the first pulse's plateau (the crack runs on the stored
    # energy a little longer) and comes before the second pulse; the reinitiation is driven
    # by the second pulse.
    assert end_1 - load["pulse1_decay"] < arrest < start_2
    assert start_2 < again < end_2
    # The pause is real: no advance for longer than the arrest gap, the length constant then.
    pause = (data["t"] > arrest + 1e-9) & (data["t"] < again - 1e-9)
    assert np.ptp(data["length"][pause]) == 0.0
    # Each run grows the crack by many d (measured 67 and 56 advances).
    assert all(n >= 20 for n in summary["run_advances"])


@pytest.mark.long
def test_rck_near_constant_speed_and_the_speed_sif_relation(rck):
    _, summary, _ = rck
    m = HOMALITE
    for i in range(2):
        duration = summary["steady_end"][i] - summary["steady_start"][i]
        # A stretch of at least 3 τ (and > 10 advances) at near-constant speed: by its definition
        # within 10 % of the run's peak speed; measured spread (max − min)/mean = 9.9 % and 10.3 %.
        assert duration > 3 * m.tau
        assert summary["steady_speed_variation"][i] < 0.12
        # The speed on that stretch is the steady law of criterion (1) at the causal window mean
        # K̄_w of K_I: v = (d/τ)(K̄_w/K_IC)² within the 10 % asked of the full runs.
        assert summary["steady_speed_over_law"][i] == pytest.approx(1.0, rel=0.10)
        # ... so K̄ on the stretch moves with the speed, as sqrt(v): it does not change markedly
        # at near-constant speed in this model (measured max/min 1.10 and 1.13; 1.10 and 1.08
        # without the faces' contact).
        assert summary["steady_sif_max"][i] / summary["steady_sif_min"][i] < 1.3


@pytest.mark.long
def test_rck_speed_below_rayleigh_at_every_advance(rck):
    _, summary, data = rck
    c_R = HOMALITE.c_R(STRESS)
    # The raw speed of every single step (d over the time since the previous advance).
    raw = advance_speeds(data["t_adv"], data["x_adv"], window=1)
    assert np.nanmax(raw) < c_R
    assert summary["max_advance_speed"] < c_R
    # Every advance is exactly d.
    assert np.allclose(np.diff(data["x_adv"]), HOMALITE.d, rtol=1e-9)


# ------------------------------------------------------------------ contact of the crack faces (coarse RCK)
@pytest.mark.long
def test_rck_faces_never_cross_the_symmetry_line(rck):
    _, summary, data = rck
    watch = data["watch"]
    h = summary["h"]
    edge = MIRROR_CELL_SIZE * h
    # Between the pulses the crack closes: the faces meet the mirror (measured: up to 49 line
    # nodes in contact from 180 to 272 µs, between the arrest and the reinitiation).
    assert watch.max_active > 0
    # The run stops once a node is found behind the mirror by more than tolerance x edge; the
    # contact closes every predicted gap to GAP_TOLERANCE x edge, so no line node ever goes lower
    # (the lowest u_y over all substeps: measured -1e-22 m, round-off; without the contact
    # the faces cross the line by 17.5 µm = 0.27 h at the mouth, t = 243 µs).
    assert watch.min_uy >= -GAP_TOLERANCE * edge
    assert float(data["line_min_uy"].min()) >= -GAP_TOLERANCE * edge
    assert summary["face_contact"] is True


@pytest.mark.long
def test_rck_face_contact_books_its_energy_and_keeps_momentum(rck):
    _, summary, data = rck
    energy, watch = data["energy"], data["watch"]
    # The faces' inelastic closure takes energy out (measured 0.373 J of 14.5 J of external work),
    # booked as dissipated: the balance with it closes to round-off at every record (measured
    # 2.1e-14; 1e-12 leaves room for the summation order of ~2e4 substeps).
    assert energy["dissipated"][-1] > 1e-3 * energy["external"][-1]
    assert summary["energy_error_max"] < 1e-12
    # It only grows (records ~11 substeps apart; a single increment may be round-off below zero).
    assert np.all(np.diff(energy["dissipated"]) >= -1e-12 * energy["dissipated"][-1])
    # Frictionless on the flat mirror: no force along x, and the faces are pushed, never pulled.
    assert watch.worst_tangential == 0.0
    assert watch.min_normal_force >= 0.0
    # Nothing acts along x on the body (pressure and contact along y, no x constraint): its x
    # momentum stays zero to round-off relative to Σ m |v_x| (measured 3e-14 at most).
    assert watch.worst_momentum < 1e-11


@pytest.mark.slow
def test_rck_without_face_contact_the_faces_cross(tmp_path):
    # The defect the contact removes: with a free line behind the tip the closing faces cross
    # the symmetry line (measured 17.5 µm = 0.27 h below it, at the mouth, t = 243 µs).
    case = load_case("ravi-chandar-knauss", RCK_COARSE + ["fracture.tip.mirror=false", "time.end=2.6e-4"])
    summary, watch = watched_run(case, tmp_path / "free")
    assert summary["face_contact"] is False
    assert watch.min_uy < -0.1 * summary["h"]


def test_face_contact_off_leaves_the_body_alone_and_external_backends_refuse_it(tmp_path):
    from icrit.run.backend import get_backend

    small = ["mesh.cells_per_d=1", "mesh.width=0.1", "mesh.height=0.05", "mesh.fine_length=0.004",
             "mesh.method='grid'", "mesh.coarse_size=0.005", "mesh.growth=1.3"]
    on = build_setup(load_case("ravi-chandar-knauss", small))
    off = build_setup(load_case("ravi-chandar-knauss", small + ["fracture.tip.mirror=false"]))
    body, mirrored = off.problem.mesh, on.problem.mesh
    assert off.problem.contacts == () and len(on.problem.contacts) == 1
    # The body keeps its nodes and cells; the mirror comes after, sharing no node with it.
    n = body.n_nodes
    assert np.array_equal(mirrored.points[:n], body.points)
    assert np.array_equal(mirrored.cells[mirrored.cell_groups["body"]], body.cells)
    mirror_nodes = mirrored.nodes_of("mirror")
    assert mirror_nodes.min() == n and not np.isin(mirrored.cells[mirrored.cell_groups["mirror"]], np.arange(n)).any()
    # The mirror covers the line from before its start to past the reach of the crack; its top is y = 0.
    contact = on.problem.contacts[0]
    slaves_x = mirrored.points[contact.slave_nodes, 0]
    top = mirror_nodes[mirrored.points[mirror_nodes, 1] == 0.0]
    assert mirrored.points[top, 0].min() < slaves_x.min() and mirrored.points[top, 0].max() > slaves_x.max()
    assert slaves_x.max() >= on.rules[0].rule.x_stop
    # Held on every node, the mirror does not change the stability limit: the element bound is
    # exactly the same (the mirror's cells have no free dof); the tied limit is a Lanczos estimate
    # from a random start (accurate to 1e-10 relative).
    backends = [get_backend("numpy")(s.problem, tmp_path / name, {}) for s, name in ((off, "off"), (on, "on"))]
    dt = backends[0].critical_dt(released=True)
    assert backends[1].critical_dt(released=True) == dt
    assert backends[0].critical_dt() == pytest.approx(backends[1].critical_dt(), rel=1e-9)
    # Until a face touches the mirror the run is the one without it, bit for bit (the body's cells
    # meet the same sums in the same order; the contact adds no force).
    for backend, setup in zip(backends, (off, on), strict=True):
        backend.start(0.9 * dt)
        setup.rules[0].attach(backend, setup.problem, 0.9 * dt)
        for step in range(1, 201):
            backend.advance(1)
            setup.rules[0].after_substep(backend, step)
    u_off, u_on = (b.nodal_field("displacement") for b in backends)
    assert np.array_equal(u_on[:n], u_off) and np.all(u_on[n:] == 0.0)
    assert backends[1].energies() == backends[0].energies()
    line = off.rules[0].rule.line_nodes
    assert np.array_equal(backends[1].constraint_force(line, 1), backends[0].constraint_force(line, 1))
    assert on.rules[0].series()["crack/sif"] == off.rules[0].series()["crack/sif"] > 0
    # A backend without contact (GetDP) refuses the problem, naming what it lacks; FreeFEM refuses
    # the mirror's contact on quads.
    for name in ("freefem", "getdp"):
        with pytest.raises(InputError) as info:
            get_backend(name)(on.problem, tmp_path / name, {})
        assert "contact" in str(info.value)


# ------------------------------------------------------------------ PMMA crack speed (coarse)
@pytest.fixture(scope="module")
def pmma(tmp_path_factory):
    out = tmp_path_factory.mktemp("pmma") / "run"
    case = load_case("pmma-crack-speed", ["mesh.cells_per_d=1"])
    summary = run_case(case, out, progress=False)
    with h5py.File(out / "results.h5", "r") as f:
        kinds = f["events/kind"].asstr()[:]
        adv = kinds == "tip-advance"
        data = {"t": f["time"][:], "k": f["crack/sif"][:], "kinetic": f["energy/kinetic"][:],
                "strain": f["energy/strain"][:], "t_adv": f["events/time"][:][adv], "x_adv": f["events/x"][:][adv],
                "line_min_uy": f["probes/line_min_uy"][:]}
    return case.data, summary, data


@pytest.mark.long
def test_pmma_preload_is_static_and_wave_free(pmma):
    _, summary, data = pmma
    before = data["t"] < summary["initiation_time"]
    assert before.sum() > 10
    # A suddenly applied load would put about as much energy into motion as into strain;
    # the static preload plus the slow ramp keeps the kinetic energy below 1e-3 of the strain
    # energy up to initiation (measured 6.5e-4, the quasi-static motion of the ramp).
    assert np.max(data["kinetic"][before] / data["strain"][before]) < 1e-3
    # The run starts in equilibrium at the preload: K_I(0) is the static value at
    # preload_fraction x the critical load (1e-9: the same field, two evaluations).
    assert data["k"][0] == pytest.approx(0.99 * summary["static_sif_at_critical_load"][0], rel=1e-9)


@pytest.mark.long
def test_pmma_geometry_and_speed_growing_with_extension(pmma):
    _, summary, data = pmma
    m = PMMA
    # The geometry makes the static K_I grow as the crack extends.
    assert np.all(np.diff(summary["static_sif_at_critical_load"]) > 0)
    # Criterion (1) on the h = d mesh holds statically at K_I within 10 % of K_IC (the discrete
    # average over d; measured 9 % low at h = d, 4 % at h = d/2).
    assert summary["static_sif_at_critical_load"][0] == pytest.approx(m.K_IC, rel=0.10)
    speeds = advance_speeds(data["t_adv"], data["x_adv"], window=5)
    extension = data["x_adv"] - data["x_adv"][0]
    thirds = np.array_split(np.arange(len(speeds))[1:], 3)
    first, last = (float(np.nanmean(speeds[idx])) for idx in (thirds[0], thirds[-1]))
    # Speed vs extension rises (measured 93 → 186 m/s from the first to the last third).
    assert last > 1.5 * first
    assert extension[-1] > 100 * m.d
    # K_I vs speed: the τ-averaged K_I is larger at the fast third than at the slow one
    # (measured 0.93 and 1.16 MPa m^0.5).
    k_mean = moving_average(data["t"], data["k"], m.tau)
    k_at = np.interp(data["t_adv"], data["t"], k_mean)
    order = np.argsort(speeds[1:]) + 1
    slow, fast = order[: len(order) // 3], order[-(len(order) // 3):]
    assert np.mean(k_at[fast]) > np.mean(k_at[slow])
    # Below the Rayleigh speed at every step.
    assert np.nanmax(advance_speeds(data["t_adv"], data["x_adv"], window=1)) < m.c_R(STRESS)
    # K_w at each advance against the K the steady law of (1) gives for its speed: K_IC on the law's
    # foot (v <= d/τ = 143 m/s), where the discretised criterion holds a little below K_IC (statically
    # at 0.91 K_IC on this mesh), the law's curve above: median 0.90 here (0.94 at h = d/2).
    assert 0.85 < summary["sif_over_law_median"] < 1.05


@pytest.mark.long
def test_pmma_faces_stay_on_their_side(pmma):
    _, summary, data = pmma
    # The load near the mouth keeps the crack open: no face reaches the mirror (measured: the
    # lowest line node is the held ligament at u_y = 0; the run is the same as without the contact).
    assert summary["face_contact"] is True
    assert float(data["line_min_uy"].min()) >= -GAP_TOLERANCE * MIRROR_CELL_SIZE * summary["h"]


# ------------------------------------------------------------------ bad input, refused before anything runs
def _refused(case_name, overrides, field):
    with pytest.raises(InputError) as info:
        build_setup(load_case(case_name, overrides))
    assert field in str(info.value)
    return str(info.value)


def test_crack_longer_than_body_is_refused():
    _refused("ravi-chandar-knauss", ["mesh.crack_length=0.6"], "mesh.crack_length")
    _refused("pmma-crack-speed", ["mesh.crack_length=0.2"], "mesh.crack_length")


def rck_file(tmp_path, name: str, change) -> str:
    """A case file: ravi-chandar-knauss with ``change(data)`` applied to its tables (tables replaced
    whole, which an override cannot do)."""
    import tomllib

    import tomli_w

    from icrit.model.case import _case_files

    data = tomllib.loads(_case_files()["ravi-chandar-knauss"].read_text())
    change(data)
    path = tmp_path / f"{name}.toml"
    path.write_text(tomli_w.dumps(data))
    return str(path)


def rck_on_file(tmp_path, mesh_path, tip: float, stop: float, name: str = "on-file") -> str:
    """A case file: ravi-chandar-knauss on the mesh file ``mesh_path`` (h = d), its crack faces and
    ligament the bottom edge left and right of the tip at x = ``tip``, the crack stopping at ``stop``."""
    def change(data):
        data["mesh"] = {"file": str(mesh_path), "cells_per_d": 1}
        data["groups"] = {"faces": {"of": "bottom", "x": [-math.inf, tip]},
                          "ligament": {"of": "bottom", "x": [tip, math.inf]}}
        data["fracture"]["tip"].update(tip=[tip, 0.0], stop=stop)

    return rck_file(tmp_path, name, change)


#: One pulse of the face pressure of ravi-chandar-knauss, as an inline TOML table (start first).
PULSE = "{start = 0.0, amplitude = 3.5e6, rise = 25.0e-6, plateau = 100.0e-6, decay = 25.0e-6}"


def test_pulse_times_must_increase(tmp_path):
    def table(data):
        data["loads"]["face"]["history"] = {"kind": "table", "times": [0.0, 2e-5, 1e-5], "values": [0.0, 1e6, 0.0]}

    message = _refused(rck_file(tmp_path, "table", table), [], "loads.face.history.times")
    assert "increasing" in message
    # A second pulse that starts before the first has ended.
    _refused("ravi-chandar-knauss", [f"loads.face.history.pulses=[{PULSE}, {PULSE.replace('0.0', '1e-4', 1)}]"],
             "loads.face.history.pulses[1].start")
    _refused("ravi-chandar-knauss", [f"loads.face.history.pulses=[{PULSE.replace('25.0e-6', '-1e-6', 1)}]"],
             "loads.face.history.pulses[0].rise")


def test_face_contact_must_be_true_or_false():
    _refused("ravi-chandar-knauss", ["fracture.tip.mirror=1"], "fracture.tip.mirror")
    _refused("pmma-crack-speed", ["fracture.tip.mirror='yes'"], "fracture.tip.mirror")




def test_crack_line_off_element_edges_is_refused(tmp_path):
    from icrit.model.mesh import rectangle
    from icrit.model.meshing import write_mesh

    # Line nodes every 0.7 d: no node at the tip + d.
    d = HOMALITE.d
    spacing = 0.7 * d
    n = 120
    path = tmp_path / "off.msh"
    write_mesh(rectangle(n * spacing, 20 * spacing, n, 20), path)
    tip = 60 * spacing
    message = _refused(rck_on_file(tmp_path, path, tip, tip + 0.002 - d, "off"), ["fracture.tip.j_radius=0.0003"],
                       "fracture.tip.line")
    assert "line node" in message
    # A mesh whose line y = 0 is not a boundary of element edges (a full model around it): the tip
    # on y = 0 is no node of the ligament (the bottom edge, y = -0.005).
    path2 = tmp_path / "full.msh"
    write_mesh(rectangle(0.01, 0.01, 20, 20, y0=-0.005), path2)
    _refused(rck_on_file(tmp_path, path2, 0.005, 0.006, "full"), [], "fracture.tip.tip")


def test_crack_line_and_study_keys_are_checked():
    # The crack line stops ahead of its tip (0: no stop, or the study's end of the fine strip).
    _refused("ravi-chandar-knauss", ["fracture.tip.stop=0.01"], "fracture.tip.stop")
    # The tip of the crack line is the generator's.
    _refused("ravi-chandar-knauss", ["fracture.tip.tip=[0.02, 0.0]"], "fracture.tip.tip")
    # The pin's stretch lies on the crack faces; the preload and the rise act on it.
    _refused("pmma-crack-speed", ["groups.pin.x=[0.002, 0.06]"], "groups.pin.x")
    _refused("pmma-crack-speed", ["loads.rise.group='faces'"], "loads.rise")


def test_derived_stop_and_length_are_the_fine_strip_and_the_tip():
    small = ["mesh.cells_per_d=1", "mesh.width=0.1", "mesh.height=0.05", "mesh.fine_length=0.004",
             "mesh.method='grid'", "mesh.coarse_size=0.005", "mesh.growth=1.3"]
    setup = build_setup(load_case("ravi-chandar-knauss", small))
    rule, points = setup.rules[0].rule, setup.problem.mesh.points
    d = HOMALITE.d
    # The strip ends a whole, even number of cells h = d past the tip (0.004 m = 62.8 d: 62 d);
    # the tip stops d before its end; crack/length starts at the tip's x (the crack runs from x = 0).
    # 1e-12: the grid's node coordinates are sums of cell sizes.
    cells = 2 * math.floor(0.004 / (2 * d))
    assert cells == 62
    assert rule.x_stop == pytest.approx(0.03 + (cells - 1) * d, rel=1e-12)
    assert rule.initial_length == 0.03
    # Only the release form is evaluated every substep (both_forms = false).
    assert rule.forms == ("1",)
    # The candidate line ends at the end of the strip.
    assert points[rule.line_nodes, 0].max() == pytest.approx(0.03 + cells * d, rel=1e-12)


def test_report_reads_the_growth_settings_of_the_description(tmp_path):
    from icrit.tools.report import run_figures

    short = ["mesh.cells_per_d=1", "time.end=4e-5", "mesh.width=0.1", "mesh.height=0.05", "mesh.fine_length=0.004",
             "mesh.method='grid'", "mesh.coarse_size=0.005", "mesh.growth=1.3", "study.arrest_gap=1e-6"]
    summary = run_case(load_case("ravi-chandar-knauss", short), tmp_path / "run", progress=False)
    figures = run_figures(tmp_path / "run")
    # The report takes the arrest gap (study.arrest_gap), the speed window and the form
    # (fracture.tip) of the run: its figures of the advance ledger are the summary's, exactly.
    assert summary["tip_advances"] >= 3
    for key in ("initiation_time", "arrest_times", "reinitiation_times", "run_advances"):
        assert figures[key] == summary[key], key
    assert len(summary["arrest_times"]) >= 1          # a 1 µs gap splits the few advances into runs


def test_cli_refuses_before_running(tmp_path):
    from click.testing import CliRunner

    from icrit.cli import main

    result = CliRunner().invoke(main, ["run", "ravi-chandar-knauss", "--out", str(tmp_path / "r"), "--quiet",
                                       "--set", "mesh.crack_length=0.7"])
    assert result.exit_code != 0 and "mesh.crack_length" in result.output
    assert not (tmp_path / "r" / "results.h5").exists()


def test_a_user_mesh_file_runs_like_the_generated_mesh(tmp_path):
    from icrit.model.crack_mesh import crack_line_mesh
    from icrit.model.meshing import write_mesh

    m = HOMALITE
    h = m.d
    short = ["mesh.cells_per_d=1", "time.end=4e-5", "mesh.width=0.1", "mesh.height=0.05", "mesh.fine_length=0.004",
             "mesh.method='grid'", "mesh.coarse_size=0.005", "mesh.growth=1.3"]
    generated = run_case(load_case("ravi-chandar-knauss", short), tmp_path / "generated", progress=False)
    mesh = crack_line_mesh(0.1, 0.05, 0.03, h, 0.034, coarse_size=0.005, growth=1.3, generator="grid")
    path = tmp_path / "sheet.msh"
    write_mesh(mesh, path)
    # The mesh file's case stops the crack where the generated mesh's does (the end of its fine strip less d).
    stop = build_setup(load_case("ravi-chandar-knauss", short)).rules[0].rule.x_stop
    from_file = run_case(load_case(rck_on_file(tmp_path, path, 0.03, stop), short[:2]), tmp_path / "file",
                         progress=False)
    # The same grid read back through meshio: the same run, event for event.
    assert from_file["tip_advances"] == generated["tip_advances"] > 0
    assert from_file["initiation_time"] == pytest.approx(generated["initiation_time"], rel=1e-9)


@pytest.mark.long
def test_rck_with_criterion_3(tmp_path):
    # Form (3) restarts its window at each new tip: the crack runs, below c_R, at the speed
    # (d/τ)(K̄/K_IC) that this implies (measured within 0.4 % on the steady stretch).
    case = load_case("ravi-chandar-knauss", RCK_COARSE + ["fracture.tip.form='stress-intensity'", "time.end=1.4e-4"])
    summary = run_case(case, tmp_path / "f3", progress=False)
    assert summary["initiation_time"] < 5e-5
    assert summary["max_advance_speed"] < HOMALITE.c_R(STRESS)
    assert summary["steady_speed_over_law"][0] == pytest.approx(1.0, rel=0.10)


def test_rule_state_round_trip(tmp_path):
    from icrit.run.backend import get_backend

    m = HOMALITE
    setup = moving_crack_setup(m, analysis=STRESS, speed=0.5 * m.c_R(STRESS), cells=80, size=0.004,
                               start_fraction=0.0)
    backend = get_backend("numpy")(setup.problem, tmp_path, {})
    dt = 0.9 * backend.critical_dt(released=True)
    backend.start(dt)
    rule = setup.rules[0]
    rule.attach(backend, setup.problem, dt)
    k_before = rule.series()["crack/sif"]
    saved, checkpoint = rule.state(), backend.checkpoint()
    for step in range(1, 40):
        backend.advance(1)
        rule.after_substep(backend, step)
        rule.series()
    assert rule.advances > 0
    # Roll back (block stepping does): the rule is where it was, ledger and K samples included.
    backend.restore(checkpoint)
    rule.set_state(saved)
    assert rule.advances == 0 and rule.advance_times == [] and rule.x_tip == rule.x_tip0
    assert rule.k_values == [k_before]
    assert rule.jint.tip == (rule.x_tip0, 0.0)
