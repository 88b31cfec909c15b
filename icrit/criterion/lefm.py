"""Linear elastic fracture mechanics: the closed forms the crack runs are checked against.

Freund's K_I(t) of a semi-infinite crack whose faces are loaded by a step pressure
(:func:`freund_k`), the universal functions of a running mode-I crack, A_I(v) of the
energy flux ``J = A_I(v) K_I² / E'`` (:func:`universal_function_a_i`) and k(v) of
``K_I(t, v) = k(v) K_I(t, 0)`` (:func:`universal_function_k`), and the plane modulus E'
and effective Poisson's ratio of the plane idealisations (:func:`plane_modulus`,
:func:`effective_poisson`). K_I from finite-element fields is
:class:`~icrit.criterion.jintegral.JIntegral`.

Examples
--------
>>> from icrit.model.materials import get_material
>>> m = get_material("homalite-100")
>>> round(freund_k(1e6, 10e-6, m, "plane_strain") / 1e6, 4)    # MPa·√m after 10 µs
0.1428
>>> universal_function_a_i(0.0, m), universal_function_k(0.0, m)
(1.0, 1.0)
"""

from __future__ import annotations

import math

import numpy as np

from icrit.errors import InputError
from icrit.model.materials import Material, check_analysis

__all__ = ["PLANE_ANALYSES", "check_plane", "effective_poisson", "plane_modulus", "freund_k",
           "universal_function_a_i", "universal_function_k"]

#: The idealisations for which K_I can be extracted (J and the A_I relation are 2D plane results).
PLANE_ANALYSES = ("plane_strain", "plane_stress")


# ------------------------------------------------------------------ material helpers
def check_plane(analysis: str) -> str:
    """``analysis`` if it is a plane idealisation (:data:`PLANE_ANALYSES`), else InputError."""
    check_analysis(analysis)
    if analysis not in PLANE_ANALYSES:
        raise InputError("analysis", analysis, "'plane_strain' or 'plane_stress' (K_I extraction is 2D plane)")
    return analysis


def effective_poisson(material: Material, analysis: str) -> float:
    """Poisson's ratio of the plane-strain formulas: ν, or ν/(1+ν) in plane stress.

    >>> from icrit.model.materials import get_material
    >>> round(effective_poisson(get_material("basalt"), "plane_stress"), 3)
    0.2
    """
    check_plane(analysis)
    nu = material.nu
    return nu if analysis == "plane_strain" else nu / (1.0 + nu)


def plane_modulus(material: Material, analysis: str) -> float:
    """E' of ``J = K_I² / E'``: E/(1 − ν²) in plane strain, E in plane stress.

    >>> from icrit.model.materials import get_material
    >>> plane_modulus(get_material("basalt"), "plane_stress") / 1e9
    60.0
    """
    check_plane(analysis)
    if analysis == "plane_strain":
        return material.E / (1.0 - material.nu**2)
    return material.E


def freund_k(p, t, material: Material, analysis: str = "plane_strain"):
    """Freund's K_I(t) for a semi-infinite crack whose faces get a step pressure p at t = 0.

    ``K_I = 2 p sqrt(c_d t (1 − 2ν) / π) / (1 − ν)`` in plane strain; plane stress
    replaces ν by ν/(1+ν) and uses the plane-stress c_d. Zero for t < 0. Valid until
    the first wave reflected from a boundary reaches the tip.

    Parameters
    ----------
    p : float
        Face pressure in Pa (positive opens the crack).
    t : float or array_like
        Time since the step in s.
    material : Material
    analysis : {"plane_strain", "plane_stress"}

    Returns
    -------
    float or numpy.ndarray
        K_I in Pa·√m, shaped like ``t``.

    Examples
    --------
    >>> from icrit.model.materials import get_material
    >>> m = get_material("pmma-crack-speed")
    >>> k = freund_k(1e6, [1e-6, 4e-6], m)
    >>> round(float(k[1] / k[0]), 12)     # K grows as sqrt(t)
    2.0
    """
    check_plane(analysis)
    nu = effective_poisson(material, analysis)
    c_d = material.c_d(analysis)
    t_arr = np.maximum(np.asarray(t, dtype=float), 0.0)
    k = 2.0 * p * np.sqrt(c_d * t_arr * (1.0 - 2.0 * nu) / math.pi) / (1.0 - nu)
    return float(k) if k.ndim == 0 else k


def universal_function_a_i(crack_speed, material: Material, analysis: str = "plane_strain"):
    """The universal function A_I(v) of a running mode-I crack: ``J = A_I(v) K_I² / E'``.

    With ``α_d = sqrt(1 − v²/c_d²)``, ``α_s = sqrt(1 − v²/c_s²)`` and the Rayleigh
    function ``D(v) = 4 α_d α_s − (1 + α_s²)²``,
    ``A_I = v² α_d / ((1 − ν) c_s² D)`` in plane strain (ν → ν/(1+ν) and the
    plane-stress c_d in plane stress). Since ``1/(1 − ν) = 2 (1 − k²)`` with
    ``k = c_s/c_d`` in either idealisation, and ``D`` is evaluated in the rationalised
    form ``D = b N(b) / (4 α_d α_s + (2 − b)²)``, ``b = v²/c_s²``,
    ``N(b) = 16 (1 − k²) − (24 − 16 k²) b + 8 b² − b³``, this is computed as::

        A_I = 2 (1 − k²) α_d (4 α_d α_s + (2 − b)²) / N(b)

    which has no 0/0 at v = 0 (A_I(0) = 1 exactly) and no cancellation at small v.
    A_I grows without bound as v → c_R (N(b_R) = 0).

    Parameters
    ----------
    crack_speed : float or array_like
        Crack-tip speed v in m/s, 0 <= v < c_R.

    Raises
    ------
    InputError
        If a speed is negative or not below the Rayleigh speed.

    Examples
    --------
    >>> from icrit.model.materials import get_material
    >>> m = get_material("homalite-100")
    >>> universal_function_a_i(0.0, m)
    1.0
    >>> bool(universal_function_a_i(0.9 * m.c_R(), m) > universal_function_a_i(0.5 * m.c_R(), m) > 1)
    True
    """
    check_plane(analysis)
    v = np.asarray(crack_speed, dtype=float)
    c_R = material.c_R(analysis)
    if np.any(~np.isfinite(v)) or np.any(v < 0) or np.any(v >= c_R):
        raise InputError("crack_speed", crack_speed, f"0 <= v < c_R = {c_R:.6g} m/s")
    c_s, c_d = material.c_s(analysis), material.c_d(analysis)
    k2 = (c_s / c_d) ** 2
    b = (v / c_s) ** 2
    alpha_d = np.sqrt(1.0 - k2 * b)
    alpha_s = np.sqrt(1.0 - b)
    numerator_n = 16.0 * (1.0 - k2) - (24.0 - 16.0 * k2) * b + 8.0 * b**2 - b**3
    a = 2.0 * (1.0 - k2) * alpha_d * (4.0 * alpha_d * alpha_s + (2.0 - b) ** 2) / numerator_n
    return float(a) if a.ndim == 0 else a


# ------------------------------------------------------------------ a running crack
def _rayleigh_phase(eta, a, b):
    """Phase of the Rayleigh function on its branch cut a < η < b (slownesses)."""
    root = np.sqrt(np.maximum(eta * eta - a * a, 0.0)) * np.sqrt(np.maximum(b * b - eta * eta, 0.0))
    return np.arctan2(4.0 * eta * eta * root, (b * b - 2.0 * eta * eta) ** 2)


def universal_function_k(crack_speed, material, analysis: str = "plane_strain"):
    """The universal function k(v) of LEFM: K_I(t, v) = k(v) K_I(t, 0) for a crack running at speed v.

    With slownesses a = 1/c_d, b = 1/c_s, c = 1/c_R, the Rayleigh function
    ``R(ζ) = (b² − 2ζ²)² + 4ζ² sqrt(a² − ζ²) sqrt(b² − ζ²)`` is written
    ``R = 2(b² − a²)(c² − ζ²) S(ζ)`` with ``S → 1`` at infinity, and ``S = S₊S₋`` is split
    by a Cauchy integral over the branch cut a < η < b, on which R has the phase
    ``Θ(η) = atan[4η² sqrt(η² − a²) sqrt(b² − η²) / (b² − 2η²)²]``. The factor of the
    kernel that is regular for Re ζ < a carries the zero ζ = c and gives::

        k(v) = (1 − v/c_R) / sqrt(1 − v/c_d) · S₋(1/v),
        S₋(1/v) = exp{ (1/π) ∫_a^b Θ(η) dη / (1/v − η) } ,

    k(0) = 1 and k(c_R) = 0. ``(1 − v/c_R)/sqrt(1 − v/c_d)`` alone is the common
    approximation. Plane stress uses the plane-stress c_d and c_R.

    Parameters
    ----------
    crack_speed : float or array_like
        v in m/s, 0 <= v <= c_R.

    Examples
    --------
    >>> from icrit.model.materials import get_material
    >>> m = get_material("homalite-100")
    >>> universal_function_k(0.0, m), round(universal_function_k(m.c_R(), m), 12)   # k(0) = 1, k(c_R) = 0
    (1.0, 0.0)
    """
    from scipy.integrate import quad

    check_analysis(analysis)
    v_arr = np.asarray(crack_speed, dtype=float)
    c_d, c_s, c_R = material.c_d(analysis), material.c_s(analysis), material.c_R(analysis)
    if np.any(~np.isfinite(v_arr)) or np.any(v_arr < 0) or np.any(v_arr > c_R * (1 + 1e-12)):
        raise InputError("crack_speed", crack_speed, f"0 <= v <= c_R = {c_R:.6g} m/s")
    a, b = 1.0 / c_d, 1.0 / c_s
    # The phase reaches pi/2 at eta = b/sqrt(2), where (b² - 2η²)² vanishes: a breakpoint for quad.
    kink = b / math.sqrt(2.0)
    out = np.empty(v_arr.shape)
    for i, v in np.ndenumerate(v_arr):
        if v == 0.0:
            out[i] = 1.0
            continue
        v = min(float(v), c_R)
        integral, _ = quad(lambda eta, speed: float(_rayleigh_phase(eta, a, b)) / (1.0 / speed - eta), a, b,
                           args=(v,), points=[kink], limit=200)
        out[i] = (1.0 - v / c_R) / math.sqrt(1.0 - v / c_d) * math.exp(integral / math.pi)
    return float(out) if out.ndim == 0 else out
