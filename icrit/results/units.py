"""The SI unit of every figure a run reports, from its name (for ``summary.json`` and the report).

icrit computes in SI units throughout: m, s, kg, Pa, J. The figures of a summary are named so that
their unit follows from the name: ``*_time`` is in s, ``*_speed`` and ``*velocity*`` in m/s,
``*sif*`` and ``K_*`` in Pa·√m, lengths (``*_plane``, ``*thickness``, ``*diameter``, ...) in m,
stresses (``*stress*``, ``*pressure*``, ``*criterion*``) in Pa, and ratios (``*_relative_*``,
``*_over_*``, ``*_fraction``) and counts (``n_*``, ``*_cells``, ...) carry none (``"1"``). The
rules are tried in order, exact names first; a name no rule knows gets ``""`` (unknown), never a
guess. Energies and forces of a plane run are per the body's thickness (``body.thickness``, 1 m
by default); of an axisymmetric run, per radian of the body of revolution: :func:`energy_unit`.

Examples
--------
>>> [unit_of(k) for k in ("spall_time", "residual_velocity", "peak_sif", "spall_plane", "peak_criterion")]
['s', 'm/s', 'Pa*m^0.5', 'm', 'Pa']
>>> unit_of("spall_time_relative_error"), unit_of("eroded_cells"), unit_of("interface_open_time")
('1', '1', 's')
>>> unit_of("perforated"), unit_of("window_mode")                  # a flag; a text has no unit
('bool', '')
>>> energy_unit("axisymmetric"), energy_unit("plane_strain")
('J/rad', 'J')
"""

from __future__ import annotations

import re

#: Names whose unit no pattern gives (or would give wrongly).
EXACT = {
    "dt": "s", "t_end": "s", "wall_time_s": "s", "startup_s": "s", "tau": "s", "d": "m", "h": "m", "c_R": "m/s",
    "E": "Pa",
    "rho": "kg/m^3", "nu": "1", "K_IC": "Pa*m^0.5", "sigma_c": "Pa", "freund_A": "Pa*m^0.5/s^0.5",
    "wave_speed": "m/s", "stress_amplitude": "Pa", "pulse_duration": "s", "impactor_mass": "kg",
    "momentum_relative_drift": "1", "energy_error_max": "1", "interface_merge_energy_fraction": "1",
    "window_error_bound_per_rate": "s", "window_error_bound_stress": "Pa", "window_error_bound_relative": "1",
    "window_block_size": "1", "window_blocks": "1", "window_max_blocks": "1", "critical_load": "Pa",
    "rate": "Pa/s", "threshold_amplitude": "Pa", "closed_form_threshold": "Pa",
    "dynamic_strength": "Pa", "closed_form_dynamic_strength": "Pa", "damaged_volume": "m^3",
    "fragmented_volume": "m^3", "contact_force": "N", "momentum": "N*s", "energy_error": "1",
}

#: (pattern, unit), tried in order on names EXACT does not hold.
PATTERNS = (
    (r"(relative|_over_|fraction|ratio|_error_over_d$|_error_relative)", "1"),
    (r"(^n_|_cells$|_nodes$|^cells$|^nodes$|_sites$|_released$|_count$|advances$|_steps$|^n$)", "1"),
    (r"(time|times|duration)(_|$)", "s"),
    (r"(^|_)(spalled|perforated|open|complete|fractured|reached|stopped|reaches)(_|$)", "bool"),
    (r"(speed|speeds|velocity)", "m/s"),
    (r"(sif|^k_|_k$|^peak_k|k_i)", "Pa*m^0.5"),
    (r"(stress|pressure|criterion|strength|amplitude)", "Pa"),
    (r"energy", "J"),
    (r"(mass)$", "kg"),
    (r"(plane|thickness|diameter|depth|radius|size|length|extension|position|gap|width|height|band|_x$|_y$"
     r"|_error$|^x_|^y_)", "m"),
)


def unit_of(name: str) -> str:
    """The SI unit of the figure ``name`` (``"1"``: dimensionless or a count; ``""``: unknown)."""
    if name in EXACT:
        return EXACT[name]
    base = name.split("/")[-1].lower()
    for pattern, unit in PATTERNS:
        if re.search(pattern, base):
            return unit
    return ""


def energy_unit(analysis: str) -> str:
    """Energies of a run: J for the body's thickness in plane analyses, J per radian axisymmetric."""
    return "J/rad" if analysis == "axisymmetric" else "J"


def units_of(figures: dict, analysis: str = "plane_strain") -> dict:
    """The unit of each figure of ``figures`` (energies and forces per radian when axisymmetric)."""
    out = {}
    for key in figures:
        unit = unit_of(key)
        if analysis == "axisymmetric" and unit in ("J", "N", "N*s", "kg") and key != "impactor_mass":
            unit += "/rad"
        out[key] = unit
    return out
