"""Materials: the six constants of the incubation-time approach and what follows from them.

A material is given by exactly six constants: density ``rho``, Young's modulus
``E``, Poisson's ratio ``nu``, the quasistatic ultimate tensile strength
``sigma_c``, the quasistatic mode-I toughness ``K_IC`` and the incubation time
``tau``. Everything else is derived: the process-zone size
``d = (2/pi) K_IC**2 / sigma_c**2`` (the element size and the unit of crack
growth), and the dilatational, shear and Rayleigh wave speeds for the chosen
2D idealisation.

Examples
--------
>>> from icrit.model.materials import get_material
>>> m = get_material("homalite-100")
>>> round(m.d * 1e6, 1)            # process-zone size in micrometres
63.7
>>> m.c_R("plane_stress") < m.c_s("plane_stress") < m.c_d("plane_stress")
True
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from icrit.errors import InputError, UnknownNameError

#: The 2D idealisations every backend supports.
ANALYSES = ("plane_strain", "plane_stress", "axisymmetric")


def check_analysis(analysis: str) -> str:
    """Return ``analysis`` if it is one of :data:`ANALYSES`, else raise."""
    if analysis not in ANALYSES:
        raise UnknownNameError("analysis", analysis, ANALYSES)
    return analysis


@dataclass(frozen=True)
class Material:
    """An isotropic linear-elastic brittle material.

    Out-of-range values raise :class:`~icrit.errors.InputError` naming the
    field and the allowed range.
    """

    #: Short name, used in case files and reports.
    name: str
    #: Density ρ in kg/m³ (> 0).
    rho: float
    #: Young's modulus E in Pa (> 0).
    E: float
    #: Poisson's ratio ν (0 <= ν < 0.5).
    nu: float
    #: Quasistatic ultimate tensile strength σc in Pa (> 0).
    sigma_c: float
    #: Quasistatic mode-I fracture toughness K_IC in Pa·√m (> 0).
    K_IC: float
    #: Incubation time of brittle fracture τ in s (> 0).
    tau: float
    #: Where the values come from (free text, reported in results).
    source: str = field(default="", compare=False)

    def __post_init__(self):
        for key in ("rho", "E", "sigma_c", "K_IC", "tau"):
            value = getattr(self, key)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise InputError(f"material.{key}", value, "a finite number > 0")
        if not (isinstance(self.nu, (int, float)) and 0.0 <= self.nu < 0.5):
            raise InputError("material.nu", self.nu, "0 <= nu < 0.5")
        # Each constant may be finite and the quantities made of them still overflow or vanish
        # (E = 1e300 gives an infinite wave speed squared, K_IC = 1e-300 a zero process zone).
        derived = {"process-zone size d = (2/pi) K_IC^2/sigma_c^2": (lambda: self.d, ("K_IC", "sigma_c")),
                   "squared wave speed (lambda + 2 mu)/rho":
                       (lambda: (self.lame_lambda + 2 * self.shear_modulus) / self.rho, ("E", "rho")),
                   "time scale tau": (lambda: self.tau, ("tau",))}
        for what, (compute, keys) in derived.items():
            try:
                value = compute()
                good = math.isfinite(value) and value > 0 and math.isfinite(1.0 / value)
            except (OverflowError, ZeroDivisionError):
                value, good = "an overflow", False
            if not good:
                raise InputError("material." + "/".join(keys), tuple(getattr(self, k) for k in keys),
                                 f"constants whose {what} is a finite number > 0 (these give {value})")
        # Linear elasticity up to fracture: the strain at the strength must be small.
        if not self.sigma_c / self.E < 1.0:
            raise InputError("material.sigma_c/E", (self.sigma_c, self.E),
                             "a strength below Young's modulus (a brittle solid fails at a small strain)")

    # ------------------------------------------------------------------ derived
    @property
    def d(self) -> float:
        """Fracture process-zone size d = (2/π) K_IC² / σc² in m."""
        return 2.0 / math.pi * self.K_IC**2 / self.sigma_c**2

    @property
    def lame_lambda(self) -> float:
        """First Lamé parameter λ (3D) in Pa."""
        return self.E * self.nu / ((1 + self.nu) * (1 - 2 * self.nu))

    @property
    def shear_modulus(self) -> float:
        """Shear modulus μ in Pa."""
        return self.E / (2 * (1 + self.nu))

    def c_d(self, analysis: str = "plane_strain") -> float:
        """Dilatational (P) wave speed in m/s.

        Plane strain and axisymmetric use the 3D constrained modulus λ + 2μ;
        plane stress uses E / (1 - ν²).
        """
        check_analysis(analysis)
        if analysis == "plane_stress":
            return math.sqrt(self.E / (self.rho * (1 - self.nu**2)))
        return math.sqrt((self.lame_lambda + 2 * self.shear_modulus) / self.rho)

    def c_s(self, analysis: str = "plane_strain") -> float:
        """Shear (S) wave speed in m/s (the same in every idealisation)."""
        check_analysis(analysis)
        return math.sqrt(self.shear_modulus / self.rho)

    def c_R(self, analysis: str = "plane_strain") -> float:
        """Rayleigh wave speed in m/s, the root of the Rayleigh equation.

        Solves ``(2 - ξ)² = 4 sqrt(1 - ξ k²) sqrt(1 - ξ)`` for ξ = (c_R/c_s)²
        with k = c_s/c_d of the chosen idealisation, by bisection on (0, 1).
        """
        k2 = (self.c_s(analysis) / self.c_d(analysis)) ** 2

        def rayleigh(xi: float) -> float:
            return (2 - xi) ** 2 - 4 * math.sqrt(1 - xi * k2) * math.sqrt(1 - xi)

        lo, hi = 1e-6, 1.0 - 1e-15  # rayleigh(lo) < 0 < rayleigh(hi) for 0 <= nu < 0.5
        for _ in range(200):
            mid = 0.5 * (lo + hi)
            if rayleigh(mid) > 0:
                hi = mid
            else:
                lo = mid
        return self.c_s(analysis) * math.sqrt(0.5 * (lo + hi))

    def as_dict(self) -> dict:
        """The six constants (plus name and source) as a plain dict."""
        return {
            "name": self.name, "rho": self.rho, "E": self.E, "nu": self.nu,
            "sigma_c": self.sigma_c, "K_IC": self.K_IC, "tau": self.tau, "source": self.source,
        }


_MPa = 1.0e6
_GPa = 1.0e9
_us = 1.0e-6

#: The library's constants, one row per material: ρ, E, ν, σc, K_IC, τ and where they come from.
_LIBRARY_ROWS = {
    # Paper, Table 1 (Ravi-Chandar-Knauss; Homalite-100 datasheet values; tau from the paper's ref. [52]).
    "homalite-100": (1230.0, 3900 * _MPa, 0.35, 48 * _MPa, 0.48 * _MPa, 9 * _us, "seed paper Table 1"),
    # Paper, Table 2 (PMMA of the crack speed vs extension study; tau from the paper's ref. [53]).
    "pmma-crack-speed": (1200.0, 3500 * _MPa, 0.32, 60 * _MPa, 1.1 * _MPa, 1.5 * _us, "seed paper Table 2"),
    # Paper, Table 3 (SMART-1 lunar impact: earth basalt standing in for the lunar surface; tau from ref. [49]).
    "basalt": (2850.0, 60 * _GPa, 0.25, 10.5 * _MPa, 2.94 * _MPa, 80 * _us, "seed paper Table 3"),
    # Paper, Table 4 (ballistic impact of PMMA plates; tau from ref. [24]).
    "pmma-ballistic": (1180.0, 3300 * _MPa, 0.35, 72 * _MPa, 1.7 * _MPa, 1 * _us, "seed paper Table 4"),
    # Impactor steel: handbook elastic constants of a structural steel (rho, E, nu). The impactor
    # is never checked for fracture; its strength constants are those of a high-strength steel
    # (sigma_c ~ 1 GPa, K_IC ~ 50 MPa*sqrt(m), tau ~ 1 us) only so that the material is complete.
    "steel": (7850.0, 210 * _GPa, 0.30, 1000 * _MPa, 50 * _MPa, 1 * _us, "handbook steel, nominal fracture constants"),
}

#: The material library. Keys are the names used in case files.
LIBRARY: dict[str, Material] = {
    name: Material(name, rho=rho, E=E, nu=nu, sigma_c=sigma_c, K_IC=K_IC, tau=tau, source=source)
    for name, (rho, E, nu, sigma_c, K_IC, tau, source) in _LIBRARY_ROWS.items()
}


def get_material(name: str) -> Material:
    """Return the library material called ``name``.

    Raises
    ------
    UnknownNameError
        If ``name`` is not in :data:`LIBRARY`; the message lists the valid names.
    """
    try:
        return LIBRARY[name]
    except KeyError:
        raise UnknownNameError("material", name, LIBRARY) from None
