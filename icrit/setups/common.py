"""Pieces shared by the set-up builders."""

from __future__ import annotations

#: The six constants a case may override, with their units (for messages and docs).
MATERIAL_KEYS = {"rho": "kg/m^3", "E": "Pa", "nu": "-", "sigma_c": "Pa", "K_IC": "Pa*sqrt(m)", "tau": "s"}
