"""Artificial bulk viscosity: a linear and a quadratic pressure in the volumetric strain rate.

Impacts at hundreds to thousands of m/s send steep compression fronts through
the mesh; linear explicit dynamics carries them with a train of oscillations
behind the front (the highest mesh modes, which travel slowest). Explicit codes
add a *bulk viscosity*: a pressure that acts on the volumetric strain rate only,
is not part of the material's stress (the fracture criterion never sees it) and
smears a front over a few cells. The form and the defaults are those of
Abaqus/Explicit [1]_; LS-DYNA [2]_ [3]_ uses the same two terms.

Formula
-------
For a cell with density ρ, dilatational wave speed c_d (of the analysis, see
:meth:`icrit.model.materials.Material.c_d`), characteristic length L and volumetric
strain rate ε̇_v (negative in compression), the viscous mean stress
(tension positive; it is added to every normal stress component that enters
ε_v) is

    s = b1 ρ c_d L ε̇_v  +  ρ (b2 L)² |ε̇_v| min(ε̇_v, 0),

i.e. the pressure q = −s = ρ L (−b1 c_d ε̇_v + b2² L min(ε̇_v, 0)²): the linear
term acts in compression and in expansion (Abaqus; LS-DYNA applies both only in
compression), the quadratic term only in compression. Both take energy out:
the viscous power per unit volume s ε̇_v = b1 ρ c_d L ε̇_v² + ρ b2² L² |min(ε̇_v, 0)|³
is never negative.

Defaults: b1 = 0.06, b2 = 1.2 (Abaqus/Explicit [1]_). LS-DYNA's defaults are
Q2 = 0.06 on the linear and Q1 = 1.5 on the quadratic term written as
ρ Q1 L² ε̇_v² [2]_, close to b2² = 1.44.

In the numpy backend (:mod:`icrit.adapters._viscosity`) ε̇_v is the trace of the
strain rate at the cell centroid from the half-step velocity v_{n+½}: in plane
strain and plane stress ε̇_xx + ε̇_yy (in plane stress the in-plane dilatation,
whose wave speed is the plane-stress c_d), in axisymmetric runs ε̇_rr + ε̇_zz +
v_r/r. L = sqrt(cell area), LS-DYNA's length for 2D cells [3]_.

Damping and the stable step
---------------------------
For the highest mode of a 1D two-node element of length L (the two nodes in
opposite motion, ω = 2c_d/L) the linear term is the fraction b1 of critical
damping; the quadratic term adds b2² (L/c_d)|ε̇_v| in compression [1]_:

    ξ = b1 − b2² (L / c_d) min(0, ε̇_v).

Central differences with the damping force taken at v_{n+½} (the velocity the
step has) are stable for ω Δt <= 2 (sqrt(1 + ξ²) − ξ), the limit Abaqus/Explicit
uses with damping [4]_: the characteristic polynomial of one mode,
z² + (Ω² + 2ξΩ − 2) z + 1 − 2ξΩ with Ω = ωΔt, has its roots in the unit disc iff
Ω² + 4ξΩ <= 4. :func:`step_factor` gives the factor sqrt(1 + ξ²) − ξ
(0.9418 for ξ = 0.06).

References
----------
.. [1] Abaqus/Explicit, Getting Started, "Bulk viscosity" (section "Damping of dynamic
   oscillations"): p1 = b1 ρ c_d L_e ε̇_vol, b1 = 0.06 by default;
   p2 = ρ (b2 L_e)² |ε̇_vol| min(0, ε̇_vol), compression only, b2 = 1.2 by default;
   fraction of critical damping ξ = b1 − b2² (L_e/c_d) min(0, ε̇_vol).
   http://doc.abaqus.its.qmul.ac.uk/English/SIMACAEGSARefMap/simagsa-c-ovwbulkvisc.htm
.. [2] ANSYS LS-DYNA command EDBVIS (global bulk viscosity): quadratic coefficient
   1.5, linear coefficient 0.06 by default.
   https://mm.bme.hu/~gyebro/files/ans_help_v182/ans_cmd/Hlp_C_EDBVIS.html
.. [3] "Bulk viscosity for shells and solids in LS-DYNA" (d3view): the pressure is added
   only where the trace of the strain rate is negative, with the element size
   sqrt(area) in 2D and the cube root of the volume in 3D.
   https://blog.d3view.com/bulk-viscosity-for-shells-and-solids-in-ls-dyna
.. [4] Abaqus Theory Manual, "Explicit dynamic analysis", stability: with the fraction ξ
   of critical damping in the highest mode the stable increment is
   Δt <= (2/ω_max)(sqrt(1 + ξ²) − ξ).
   https://docs.software.vt.edu/abaqusv2024/English/SIMACAETHERefMap/simathe-c-expdynamic.htm

Examples
--------
>>> from icrit.model.viscosity import BulkViscosity, step_factor
>>> q = BulkViscosity()                      # the Abaqus/Explicit defaults
>>> q.linear, q.quadratic
(0.06, 1.2)
>>> float(q.stress(-1e5, rho=1000.0, c_d=2000.0, length=1e-3))   # compression: both terms, s < 0
-26400000.0
>>> round(step_factor(q.damping_fraction()), 4)
0.9418
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from icrit.errors import InputError
from icrit.model.case import get

#: Default linear coefficient b1 (Abaqus/Explicit).
DEFAULT_LINEAR = 0.06
#: Default quadratic coefficient b2 (Abaqus/Explicit).
DEFAULT_QUADRATIC = 1.2


@dataclass(frozen=True)
class BulkViscosity:
    """Linear + quadratic artificial bulk viscosity (see the module notes for the formula).

    Out-of-range values raise :class:`~icrit.errors.InputError` naming the field and the
    allowed range.

    Examples
    --------
    >>> BulkViscosity(linear=0.1).quadratic
    1.2
    >>> BulkViscosity(linear=-0.1)
    Traceback (most recent call last):
    ...
    icrit.errors.InputError: viscosity.linear = -0.1 is not allowed: expected a number with 0 <= linear <= 1 ...
    """

    #: Linear coefficient b1: the fraction of critical damping it gives the highest mode of a
    #: 1D element. 0 <= b1 <= 1 (beyond critical damping the highest mode gains nothing and
    #: the stable step keeps shrinking, to sqrt(2) − 1 of the elastic one at b1 = 1).
    linear: float = DEFAULT_LINEAR
    #: Quadratic coefficient b2 (compression only): the pressure ρ (b2 L ε̇_v)². Finite, >= 0.
    quadratic: float = DEFAULT_QUADRATIC

    def __post_init__(self):
        b1, b2 = self.linear, self.quadratic
        if isinstance(b1, bool) or not isinstance(b1, (int, float)) or not (0.0 <= b1 <= 1.0):
            raise InputError("viscosity.linear", b1, "a number with 0 <= linear <= 1 (fraction of critical "
                             "damping of the highest mode; 0.06 is the usual default)")
        if isinstance(b2, bool) or not isinstance(b2, (int, float)) or not (math.isfinite(b2) and b2 >= 0.0):
            raise InputError("viscosity.quadratic", b2, "a finite number >= 0 (1.2 is the usual default)")
        object.__setattr__(self, "linear", float(b1))
        object.__setattr__(self, "quadratic", float(b2))

    def stress(self, rate, rho, c_d, length):
        """Viscous mean stress s in Pa (tension positive) at volumetric strain rate ``rate`` in 1/s.

        ``s = b1 ρ c_d L ε̇_v + ρ (b2 L)² |ε̇_v| min(ε̇_v, 0)``; arguments broadcast.

        Examples
        --------
        >>> q = BulkViscosity(0.06, 1.2)
        >>> float(q.stress(100.0, rho=1000.0, c_d=2000.0, length=1e-3))  # expansion: linear term only
        12000.0
        """
        rate = np.asarray(rate, dtype=float)
        linear = self.linear * rho * c_d * length * rate
        quadratic = rho * (self.quadratic * length) ** 2 * np.abs(rate) * np.minimum(rate, 0.0)
        return linear + quadratic

    def damping_fraction(self, rate=0.0, c_d=1.0, length=0.0):
        """Fraction of critical damping of the highest 1D element mode, ``b1 − b2² (L/c_d) min(0, ε̇_v)``.

        Examples
        --------
        >>> BulkViscosity().damping_fraction()                      # at rest: the linear term alone
        0.06
        >>> round(float(BulkViscosity().damping_fraction(-1e5, c_d=2000.0, length=1e-3)), 4)
        0.132
        """
        rate = np.asarray(rate, dtype=float)
        value = self.linear - self.quadratic**2 * (length / c_d) * np.minimum(rate, 0.0)
        return float(value) if value.ndim == 0 else value


def step_factor(xi: float) -> float:
    """Factor sqrt(1 + ξ²) − ξ (<= 1) by which damping ξ of the highest mode lowers the stable step.

    Examples
    --------
    >>> step_factor(0.0), round(step_factor(1.0), 6)
    (1.0, 0.414214)
    """
    xi = float(xi)
    if not (math.isfinite(xi) and xi >= 0.0):
        raise InputError("xi", xi, "a damping fraction >= 0")
    # sqrt(1 + ξ²) − ξ = 1 / (sqrt(1 + ξ²) + ξ), the form without cancellation for large ξ.
    return 1.0 / (math.sqrt(1.0 + xi * xi) + xi)


def viscosity_from(case) -> BulkViscosity | None:
    """The bulk viscosity a case asks for: ``[numerics] bulk_viscosity = [b1, b2]``.

    ``case`` is a :class:`~icrit.model.case.Case` or its ``data`` dict. An absent table or key,
    or an empty list, means no viscosity (``None``).

    Examples
    --------
    >>> viscosity_from({"numerics": {"bulk_viscosity": [0.06, 1.2]}})
    BulkViscosity(linear=0.06, quadratic=1.2)
    >>> viscosity_from({"numerics": {"bulk_viscosity": []}}) is None
    True
    >>> viscosity_from({"case": {"model": "x"}}) is None
    True
    """
    data = case.data if hasattr(case, "data") else case
    numerics = data.get("numerics") if isinstance(data, dict) else None
    if not isinstance(numerics, dict) or "bulk_viscosity" not in numerics:
        return None
    field = "numerics.bulk_viscosity"
    allowed = "[] (no viscosity) or [linear, quadratic] with 0 <= linear <= 1, quadratic >= 0, e.g. [0.06, 1.2]"
    value = get(data, field, list)
    if not value:
        return None
    if len(value) != 2 or not all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in value):
        raise InputError(field, value, allowed)
    try:
        return BulkViscosity(float(value[0]), float(value[1]))
    except InputError:
        raise InputError(field, value, allowed) from None
