"""Freund's problem: a semi-infinite crack whose faces are loaded by a suddenly applied pressure.

Symmetric half model y >= 0 of the rectangle [-L/2, L/2] × [0, L/2], tip at the
origin. The crack faces (y = 0, x < 0) carry the step pressure p; the ligament
(y = 0, x > 0) is a symmetry line (u_y = 0); the left edge is a roller
(u_x = 0), which is exactly the uniaxial-strain plane-wave state the face
pressure drives, so that edge sends nothing towards the tip. The first waves
reflected from the top, right and left edges reach the tip at t = L / c_d;
the run stops before that (``time.fraction_of_reflection``).

K_I(t) is extracted by the dynamic J domain integral over a disc of fixed
physical radius around the tip (:class:`icrit.criterion.jintegral.JIntegral`) and compared with
Freund's closed form K_I = 2p sqrt(c_d t (1-2ν)/π)/(1-ν) (plane strain; plane
stress with ν → ν/(1+ν)). The criterion is evaluated at the tip in form (3)
(window of K_I) and in form (1) (window of σyy averaged over d ahead of the
tip); the time of (3) is compared with the closed form of (3) for K = A√t.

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

import math

import numpy as np

from icrit.criterion.closed_forms import sqrt_history_fracture_time
from icrit.criterion.lefm import effective_poisson, freund_k
from icrit.model.case import get, optional
from icrit.model.loads import Pressure, Step, Symmetry
from icrit.model.mesh import Mesh, rectangle
from icrit.model.problem import Problem
from icrit.rules.crack_line import CrackLineRule
from icrit.run.orchestrator import Setup
from icrit.setups import register_model
from icrit.setups.common import plane_body, user_dt
from icrit.setups.crack_growth import criterion_form


def freund_amplitude(p: float, material, analysis: str) -> float:
    """A of Freund's K_I = A sqrt(t): A = 2p sqrt(c_d (1-2ν)/π)/(1-ν) (ν effective in plane stress)."""
    nu = effective_poisson(material, analysis)
    return 2.0 * p * math.sqrt(material.c_d(analysis) * (1 - 2 * nu) / math.pi) / (1 - nu)


def crack_groups(mesh: Mesh, x_tip: float):
    """Split the bottom edges of ``mesh`` into crack-face edges (x < x_tip) and ligament edges."""
    bottom = mesh.edge_groups["bottom"]
    mid = mesh.points[bottom].mean(axis=1)[:, 0]
    return bottom[mid < x_tip], bottom[mid > x_tip]


@register_model("freund")
def freund(case):
    data = case.data
    material, analysis = plane_body(data)
    p = get(data, "load.pressure", float, low=0.0, low_open=True)
    size = get(data, "mesh.size", float, low=0.0, low_open=True)
    per_d = get(data, "mesh.cells_per_d", int, low=1)
    cell = get(data, "mesh.cell", str, choices=("quad", "tri"))
    h = material.d / per_d
    n = 2 * int(round(0.5 * size / h))          # even: the tip x = 0 lies on a grid line
    size = n * h
    base = rectangle(size, size / 2, nx=n, ny=n // 2, x0=-size / 2, cell_type=cell)
    faces, ligament = crack_groups(base, 0.0)
    mesh = Mesh(base.points, base.cells, base.cell_type,
                edge_groups={**base.edge_groups, "face": faces, "ligament": ligament},
                cell_groups=base.cell_groups)
    history = Step(p)
    problem = Problem(mesh, (material,), analysis,
                      loads=(Pressure("face", history), Symmetry("ligament", 1), Symmetry("left", 0)),
                      description=f"Freund half model {size:g} m, h = d/{per_d}, step pressure {p:g} Pa")
    c_d = material.c_d(analysis)
    t_reflection = size / c_d
    t_end = get(data, "time.fraction_of_reflection", float, low=0.1, high=1.0) * t_reflection
    form = criterion_form(data)
    radius = get(data, "criterion.j_radius", float, low=0.0, low_open=True, high=0.45) * size
    line_nodes = np.flatnonzero((np.abs(mesh.points[:, 1]) < 1e-12 * size) & (mesh.points[:, 0] >= -1e-12 * size))
    rule = CrackLineRule(line_nodes, faces, history, x_tip=0.0, j_radius=radius, release_form=form,
                         advance=get(data, "criterion.advance", bool), max_blocks=optional(data, "numerics.max_blocks"))
    A = freund_amplitude(p, material, analysis)
    closed = sqrt_history_fracture_time(A, material.K_IC, material.tau)
    if closed > t_end:
        from icrit.errors import InputError

        raise InputError("load.pressure", p, f"a pressure that fractures before the first reflection at "
                         f"{t_end:.3g} s (closed-form fracture time {closed:.3g} s): raise it or mesh.size")

    def two_term_stress_time() -> float:
        # Root of (2/3)(A/K_IC) sigma_c t^1.5 / tau - p t / tau - sigma_c on the branch t <= tau.
        from scipy.optimize import brentq

        def g(t):
            return (2 / 3) * (A / material.K_IC) * material.sigma_c * t**1.5 / material.tau \
                - p * t / material.tau - material.sigma_c

        hi = material.tau
        return brentq(g, 1e-3 * closed, hi) if g(hi) > 0 else float("nan")

    def sif_reference(backend):
        return float(freund_k(p, backend.time, material, analysis))

    def post(summary):
        out = {"closed_form_fracture_time": closed, "freund_A": A, "t_reflection": t_reflection,
               "two_term_fracture_time_stress": two_term_stress_time()}
        if summary.get("fracture_time_K") is not None:
            out["relative_error_K"] = abs(summary["fracture_time_K"] - closed) / closed
        return out

    return Setup(problem=problem, rules=[rule], t_end=t_end, dt=user_dt(data),
                 safety=get(data, "time.safety", float, low=0.1, high=1.0),
                 probes={"sif_freund": sif_reference}, post=post,
                 snapshot_times=tuple(np.linspace(0, t_end, get(data, "output.snapshots", int, low=0) + 1)[1:])
                 if get(data, "output.snapshots", int, low=0) else (),
                 snapshot_fields=tuple(get(data, "output.fields", list)))
