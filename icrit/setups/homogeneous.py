"""Closed-form check of criterion (5): a homogeneous stress ramp.

``homogeneous-tension`` (case ``strength-rate``)
    A bar of cells of size d in uniaxial stress, driven by prescribed end
    velocities together with the matching initial velocity field, so that the
    motion is exactly homogeneous and free of waves: σxx(t) = rate·t in every
    cell. The first fracture event gives the fracture time t* and the dynamic
    strength rate·t*, compared with the closed form of the linear ramp.

The rectangular pulse of case ``pulse-threshold`` is a problem description with the study
``pulse-threshold`` (:mod:`icrit.setups.studies`).
"""

from __future__ import annotations

import numpy as np

from icrit.criterion.closed_forms import ramp_fracture_time
from icrit.model.case import get, optional
from icrit.model.loads import Constant, InitialVelocity, PrescribedVelocity
from icrit.model.mesh import rectangle
from icrit.model.problem import Problem
from icrit.rules.element import ElementStressRule
from icrit.run.orchestrator import Setup
from icrit.setups import register_model
from icrit.setups.common import plane_body, user_dt


def _bar_mesh(data, material, cells_along):
    ny = get(data, "mesh.ny", int, low=1)
    cell = get(data, "mesh.cell", str, choices=("quad", "tri"))
    h = material.d
    return rectangle(cells_along * h, ny * h, cells_along, ny, cell_type=cell)


@register_model("homogeneous-tension")
def homogeneous_tension(case):
    data = case.data
    material, analysis = plane_body(data)
    rate = get(data, "load.rate", float, low=0.0, low_open=True)
    nx = get(data, "mesh.nx", int, low=1)
    mesh = _bar_mesh(data, material, nx)
    length = mesh.points[:, 0].max()
    # Effective uniaxial modulus: plane stress E; plane strain with free sides E/(1-nu^2).
    if analysis == "plane_stress":
        modulus, lateral = material.E, material.nu
    else:
        modulus, lateral = material.E / (1 - material.nu**2), material.nu / (1 - material.nu)
    strain_rate = rate / modulus
    x_mid = 0.5 * length
    y_mid = 0.5 * mesh.points[:, 1].max()

    def velocity(points):
        # u = eps(t) (x - x_mid), v_y = -lateral eps(t) (y - y_mid): zero acceleration everywhere.
        return np.column_stack([strain_rate * (points[:, 0] - x_mid), -lateral * strain_rate * (points[:, 1] - y_mid)])

    loads = (
        InitialVelocity(velocity),
        PrescribedVelocity("left", 0, Constant(-strain_rate * x_mid)),
        PrescribedVelocity("right", 0, Constant(strain_rate * (length - x_mid))),
    )
    problem = Problem(mesh, (material,), analysis, loads,
                      description=f"bar of {nx} cells of size d under sigma_xx = {rate:g} Pa/s * t")
    # Accuracy: resolve the shorter of the incubation time and the time to reach sigma_c.
    resolution = get(data, "time.resolution", int, low=10)
    load_time = min(material.tau, material.sigma_c / rate)
    # The ramp's fracture time is at most sigma_c/rate + tau/2 (criterion average lags the ramp by <= tau/2).
    t_end = 1.5 * (material.sigma_c / rate + material.tau)
    rule = ElementStressRule(directions=("x",), action="none", max_blocks=optional(data, "numerics.max_blocks"))

    def post(summary):
        t_star = summary.get("first_event_time")
        exact = ramp_fracture_time(rate, material.sigma_c, material.tau)
        out = {"closed_form_fracture_time": exact, "rate": rate}
        if t_star is not None:
            out.update(fracture_time=t_star, dynamic_strength=rate * t_star,
                       closed_form_dynamic_strength=rate * exact,
                       relative_error=abs(t_star - exact) / exact)
        return out

    return Setup(problem=problem, rules=[rule], t_end=t_end, dt=user_dt(data),
                 dt_max=load_time / resolution, stop_after_events=1, post=post,
                 snapshot_fields=tuple(get(data, "output.fields", list)))
