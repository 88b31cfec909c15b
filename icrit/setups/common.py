"""Pieces shared by the set-up builders: materials from case tables, time steps, node masses."""

from __future__ import annotations

from dataclasses import replace

from icrit.criterion.lefm import PLANE_ANALYSES
from icrit.model.case import get
from icrit.model.materials import check_plausible, get_material

#: The six constants a case may override, with their units (for messages and docs).
MATERIAL_KEYS = {"rho": "kg/m^3", "E": "Pa", "nu": "-", "sigma_c": "Pa", "K_IC": "Pa*sqrt(m)", "tau": "s"}


def material_from(data: dict, table: str = "material"):
    """The material of a case table: a library ``name``, with any of the six constants
    overridden where the table gives a non-zero value (0 = keep the library value).

    The result is checked against :data:`icrit.model.materials.PLAUSIBLE_RANGES`
    (:func:`~icrit.model.materials.check_plausible`): a constant in a wrong unit (σc = 100
    for 100 MPa) is refused, naming ``f"{table}.{key}"`` and what the value would be in SI."""
    base = get_material(get(data, f"{table}.name", str))
    changes = {}
    for key in MATERIAL_KEYS:
        if key in data[table]:
            value = get(data, f"{table}.{key}", float)
            if value != 0.0:
                changes[key] = value
    if changes:
        # Material.__post_init__ range-checks the new values and names the field.
        base = replace(base, name=f"{base.name} (modified)", source=base.source + "; modified by the case", **changes)
    # After Material's own checks (finite, > 0, derived quantities), the physical ranges.
    return check_plausible(base, table)


def plane_body(data: dict) -> tuple:
    """The material of a plane case (:func:`material_from`) and its idealisation ``body.analysis``
    (``plane_strain`` or ``plane_stress``): ``(material, analysis)``."""
    return material_from(data), get(data, "body.analysis", str, choices=PLANE_ANALYSES)


def user_dt(data: dict):
    """``time.dt`` of a case (``None`` when 0 = automatic)."""
    dt = get(data, "time.dt", float, low=0.0)
    return dt if dt > 0 else None

