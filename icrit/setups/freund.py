"""The study ``freund``: a semi-infinite crack whose faces are loaded by a suddenly applied pressure.

The physics is a problem description (``cases/freund.toml``): the symmetric half model y >= 0
of the rectangle [-L/2, L/2] × [0, L/2] (the ``rectangle`` generator), tip at the origin; the
crack faces (group ``face``: y = 0, x < 0) carry the step pressure p (``loads.face``); the
ligament (``ligament``: y = 0, x > 0) is the crack line, held (u_y = 0) until the crack passes;
the left edge is a roller (u_x = 0), which is exactly the uniaxial-strain plane-wave state the
face pressure drives, so that edge sends nothing towards the tip. The first waves reflected
from the top, right and left edges reach the tip at t = L / c_d; the run stops before that
(``study.fraction_of_reflection``).

What the study adds:

- the sizes and times left at 0: with ``mesh.nx = 0`` the half model of ``study.size`` (an even
  number of cells of d / cells_per_d across, so that the tip x = 0 lies on a grid line);
  ``time.end = 0``: ``fraction_of_reflection`` · L / c_d; ``fracture.tip.j_radius = 0``:
  ``study.j_radius`` · L;
- the probe ``sif_freund``: Freund's closed form K_I = 2p sqrt(c_d t (1-2ν)/π)/(1-ν) (plane
  strain; plane stress with ν → ν/(1+ν)) at the backend's time, next to ``crack/sif``, K_I from
  the dynamic J domain integral (:class:`icrit.criterion.jintegral.JIntegral`);
- the figures: the closed-form time of criterion (3) for K = A√t against the time the tip meets
  it (``relative_error_K``), and the two-term estimate of the time of criterion (1).

Criterion (1) is equivalent to (3) only where the field is K-dominated over d. Here
the face pressure adds the regular term -p to σyy along the ligament (the plane
wave of the loaded faces), so (1) is met later: with the two-term field
σyy ≈ K/sqrt(2πr) - p, (1/d)∫_0^d σyy dr = K·sqrt(2/(πd)) - p = K σc/K_IC - p, and
(1) holds when (2/3)(A/K_IC)σc t^{3/2}/τ - p·t/τ = σc (for t <= τ). The summary gives
this estimate as ``two_term_fracture_time_stress``; the discrete (1) approaches it
from below under refinement (measured at p = 70 MPa, L = 5 mm: 1.76, 1.82, 1.86,
1.88 µs at h = d, d/2, d/4, d/8 against the two-term 1.94 µs).
"""

from __future__ import annotations

import copy
import math

from icrit.criterion.closed_forms import sqrt_history_fracture_time
from icrit.criterion.lefm import effective_poisson, freund_k
from icrit.errors import InputError
from icrit.model.description import Key
from icrit.setups.studies import Built, Study, Watch, entry_of, register_study, single_material


def freund_amplitude(p: float, material, analysis: str) -> float:
    """A of Freund's K_I = A sqrt(t): A = 2p sqrt(c_d (1-2ν)/π)/(1-ν) (ν effective in plane stress)."""
    nu = effective_poisson(material, analysis)
    return 2.0 * p * math.sqrt(material.c_d(analysis) * (1 - 2 * nu) / math.pi) / (1 - nu)


def _face_pressure(data: dict) -> float:
    """The step pressure p of ``loads.face`` (a step at t = 0, p > 0)."""
    history = entry_of(data, "loads", "face", "pressure", "freund")["history"]
    if history["kind"] != "step" or history["start"] != 0.0:
        raise InputError("loads.face.history", history, "a step at t = 0: {kind = \"step\", amplitude = p} "
                         "(the closed form is of a suddenly applied pressure)")
    if not history["amplitude"] > 0:
        raise InputError("loads.face.history.amplitude", history["amplitude"], "a face pressure p > 0 Pa")
    return history["amplitude"]


def _prepare(data: dict, materials: dict) -> dict:
    material = single_material(materials, "freund")
    p = _face_pressure(data)
    tip = entry_of(data, "fracture", "tip", "crack-line", "freund")
    analysis = data["body"]["analysis"]
    if analysis not in ("plane_strain", "plane_stress"):
        raise InputError("body.analysis", analysis, "'plane_strain' or 'plane_stress' (Freund's solution is plane)")
    out = copy.deepcopy(data)
    study, mesh = out["study"], out["mesh"]
    h = material.d / mesh["cells_per_d"]
    if mesh["nx"] == 0:
        n = 2 * int(round(0.5 * study["size"] / h))        # even: the tip x = 0 lies on a grid line
        if n < 2:
            raise InputError("study.size", study["size"], f"a half-model width of at least 2 cells ({2 * h:.3g} m)")
        mesh.update(nx=n, ny=n // 2, x0=-0.5 * n * h, y0=0.0)
    size = mesh["nx"] * h
    c_d = material.c_d(analysis)
    t_reflection = size / c_d
    if out["time"]["end"] == 0.0:
        out["time"]["end"] = study["fraction_of_reflection"] * t_reflection
    if tip["j_radius"] == 0.0:
        out["fracture"]["tip"]["j_radius"] = study["j_radius"] * size
    closed = sqrt_history_fracture_time(freund_amplitude(p, material, analysis), material.K_IC, material.tau)
    if closed > out["time"]["end"]:
        raise InputError("loads.face.history.amplitude", p, f"a pressure that fractures before the end of the run at "
                         f"{out['time']['end']:.3g} s (closed-form fracture time {closed:.3g} s): raise it or "
                         "study.size")
    return out


def _figures(summary: dict, data: dict, materials: dict, record: dict) -> dict:
    material = single_material(materials, "freund")
    p = _face_pressure(data)
    analysis = data["body"]["analysis"]
    A = freund_amplitude(p, material, analysis)
    closed = sqrt_history_fracture_time(A, material.K_IC, material.tau)
    size = data["mesh"]["nx"] * material.d / data["mesh"]["cells_per_d"]
    out = {"closed_form_fracture_time": closed, "freund_A": A, "t_reflection": size / material.c_d(analysis),
           "two_term_fracture_time_stress": two_term_stress_time(A, p, material, closed)}
    if summary.get("fracture_time_K") is not None:
        out["relative_error_K"] = abs(summary["fracture_time_K"] - closed) / closed
    return out


def two_term_stress_time(A: float, p: float, material, closed: float) -> float:
    """Root of (2/3)(A/K_IC) σc t^1.5/τ - p t/τ - σc on the branch t <= τ (NaN when (1) is not met by τ)."""
    from scipy.optimize import brentq

    def g(t):
        return (2 / 3) * (A / material.K_IC) * material.sigma_c * t**1.5 / material.tau \
            - p * t / material.tau - material.sigma_c

    hi = material.tau
    return brentq(g, 1e-3 * closed, hi) if g(hi) > 0 else float("nan")


def _watch(data: dict, materials: dict, built: Built) -> Watch:
    material = single_material(materials, "freund")
    p, analysis = _face_pressure(data), data["body"]["analysis"]

    def sif_freund(backend) -> float:
        return float(freund_k(p, backend.time, material, analysis))

    return Watch(probes={"sif_freund": sif_freund})


register_study(Study(
    "freund",
    "Freund's semi-infinite crack under a step face pressure (loads.face: a pressure on the group face with a "
    "step at t = 0; fracture.tip: a crack line): mesh.nx = 0 makes the half model of study.size, time.end = 0 "
    "ends the run at study.fraction_of_reflection x L / c_d, fracture.tip.j_radius = 0 takes study.j_radius x L; "
    "records the closed form K_I(t) as probes/sif_freund and compares the time criterion (3) is met at the tip "
    "with its closed form (relative_error_K)",
    {"size": Key("float", 0.01, "width L of the half model (L x L/2) when mesh.nx = 0", unit="m", low=0.0,
                 low_open=True),
     "fraction_of_reflection": Key("float", 0.9, "end of the run (time.end = 0) as a fraction of L / c_d, when "
                                   "the first reflection reaches the tip", low=0.1, high=1.0),
     "j_radius": Key("float", 0.2, "radius of the J domain as a fraction of L (fracture.tip.j_radius = 0)",
                     low=0.0, low_open=True, high=0.45)},
    _prepare,
    _figures,
    _watch,
))
