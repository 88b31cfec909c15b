"""Materials: the six constants of the incubation-time approach and what follows from them.

A material is given by exactly six constants: density ``rho``, Young's modulus
``E``, Poisson's ratio ``nu``, the quasistatic ultimate tensile strength
``sigma_c``, the quasistatic mode-I toughness ``K_IC`` and the incubation time
``tau``. Everything else is derived: the process-zone size
``d = (2/pi) K_IC**2 / sigma_c**2`` (the element size and the unit of crack
growth), and the dilatational, shear and Rayleigh wave speeds for the chosen
idealisation (a 2D one, or the 3D solid).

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
from typing import NamedTuple

from icrit.errors import InputError, UnknownNameError

#: The idealisations: three of a 2D mesh, which every backend supports, and ``"solid"``, 3D
#: linear elasticity on a :class:`~icrit.model.volume_mesh.VolumeMesh`, which only the
#: backends with the feature ``"solid"`` take (:meth:`icrit.model.problem.Problem.features`).
ANALYSES = ("plane_strain", "plane_stress", "axisymmetric", "solid")

#: Number of space dimensions (and of displacement components per node) of each analysis.
DIMENSION = {"plane_strain": 2, "plane_stress": 2, "axisymmetric": 2, "solid": 3}


def check_analysis(analysis: str) -> str:
    """Return ``analysis`` if it is one of :data:`ANALYSES`, else raise."""
    if analysis not in ANALYSES:
        raise UnknownNameError("analysis", analysis, ANALYSES)
    return analysis


def dimension(analysis: str) -> int:
    """Space dimension of an analysis: 2, or 3 for ``"solid"``.

    Examples
    --------
    >>> dimension("axisymmetric"), dimension("solid")
    (2, 3)
    """
    return DIMENSION[check_analysis(analysis)]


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

        Plane strain, axisymmetric and solid runs use the 3D constrained modulus λ + 2μ;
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


# ------------------------------------------------------------------ plausibility
class PlausibleRange(NamedTuple):
    """Bounds (inclusive) of one constant over the brittle solids this field studies."""

    #: Smallest plausible value, in ``unit``.
    low: float
    #: Largest plausible value, in ``unit``.
    high: float
    #: The SI unit the constant is given in.
    unit: str
    #: What the range covers, from its low end to its high end (for messages).
    covers: str


#: Plausible values of the six constants (SI units) over every brittle solid this field studies:
#: polymers, glasses, ceramics, rocks, ice and snow, concrete, and the metals used as impactors.
#: A value outside is almost always a wrong unit (σc = 100 typed for 100 MPa gives a time step
#: of days); :func:`check_plausible` refuses it. The bounds are an order of magnitude or so
#: beyond the extreme real materials named, and each sits where a value in the usual wrong unit
#: of the constant cannot reach it (the hints of :data:`WRONG_UNITS`).
PLAUSIBLE_RANGES: dict[str, PlausibleRange] = {
    # Low: snow, balsa and rigid foams, the lightest solids treated as continua (~100-500 kg/m^3);
    # aerogels and ultralight foams below are cellular structures. High: above osmium and iridium
    # (22 590, 22 560 kg/m^3, the densest elements); tungsten alloys, uranium, gold are 17 000-19 300.
    # A density in g/cm^3 (0.1 .. 22.6) is always below the low bound.
    "rho": PlausibleRange(100.0, 25_000.0, "kg/m^3",
                          "snow and rigid foams ~100 kg/m^3 up to tungsten alloys and osmium, 22 590 kg/m^3"),
    # Low: 10 MPa, soft snow and polymer foams (tens of MPa); ice ~9 GPa, polymers >= 0.2 GPa.
    # Hydrogels (1e4-1e6 Pa) are left out. High: diamond, 1050-1220 GPa, the stiffest bulk solid.
    # A modulus in GPa (<= 1220) or in MPa (<= 1.22e6) is always below the low bound.
    "E": PlausibleRange(1.0e7, 1.5e12, "Pa", "soft snow and foams ~1e7 Pa up to diamond, 1.2e12 Pa"),
    # Poisson's ratio has no unit to get wrong; Material itself refuses values outside 0 <= nu < 0.5
    # (cork ~0, beryllium 0.03, ceramics 0.2, polymers 0.35-0.4, near-incompressible rubbers -> 0.5).
    "nu": PlausibleRange(0.0, 0.5, "-", "cork ~0 up to the incompressible limit 0.5"),
    # Low: 10 kPa, weak snow (tens of kPa); chalk and weak rocks 0.1-1 MPa, ice 0.7-3 MPa,
    # concrete 2-5 MPa. High: 30 GPa, above pristine silica fibres (~14 GPa) and whiskers
    # (~20 GPa). A strength in MPa (<= 1e4) or GPa is always below the low bound.
    "sigma_c": PlausibleRange(1.0e4, 3.0e10, "Pa",
                              "weak snow ~1e4 Pa up to pristine glass fibres and whiskers, 1-2e10 Pa"),
    # Low: 1 kPa*sqrt(m), snow (of that order); ice ~0.1 MPa*sqrt(m), concrete 0.2-1.5, glass 0.7,
    # rocks 0.5-3, ceramics 3-10. High: 300 MPa*sqrt(m), the toughest steels; beyond that a metal
    # tears in a ductile way and has no K_IC. A toughness in MPa*sqrt(m) (<= 300) is always below.
    "K_IC": PlausibleRange(1.0e3, 3.0e8, "Pa*sqrt(m)",
                           "snow ~1e3 Pa*sqrt(m) up to the toughest steels, 3e8 Pa*sqrt(m)"),
    # Low: 0.1 ns, an order below the nanosecond windows of spall in metals (and the 1 ns of
    # icrit.tools.stress_test's extreme-parameter study). High: 0.1 s; polymers and ceramics
    # 1-10 us, rocks 10-100 us (basalt 80 us), concrete and ice up to ms; a window of 0.1 s is
    # quasistatic for any specimen. An incubation time in us (>= 0.1 us) is always above.
    "tau": PlausibleRange(1.0e-10, 1.0e-1, "s", "nanosecond windows of metals up to ms for concrete and ice"),
}

#: The usual wrong units of each constant: (unit, factor to SI). A value outside
#: :data:`PLAUSIBLE_RANGES` that lands inside once multiplied by the factor is reported as such.
WRONG_UNITS: dict[str, tuple[tuple[str, float], ...]] = {
    "rho": (("g/cm^3", 1.0e3),),
    "E": (("GPa", 1.0e9), ("MPa", 1.0e6)),
    "sigma_c": (("MPa", 1.0e6), ("GPa", 1.0e9)),
    "K_IC": (("MPa*sqrt(m)", 1.0e6),),
    "tau": (("us", 1.0e-6),),
}


def wrong_unit_hint(key: str, value: float) -> str:
    """What ``value`` of constant ``key`` would be in SI had it been given in a usual wrong unit
    (those of :data:`WRONG_UNITS` that bring it into :data:`PLAUSIBLE_RANGES`); ``""`` if none does.

    Examples
    --------
    >>> wrong_unit_hint("sigma_c", 100.0)
    'sigma_c = 100 looks like MPa: 100 MPa = 1e+08 Pa'
    >>> wrong_unit_hint("sigma_c", 100e6)
    ''
    """
    bounds = PLAUSIBLE_RANGES[key]
    guesses = [f"{unit}: {value:g} {unit} = {value * factor:g} {bounds.unit}"
               for unit, factor in WRONG_UNITS.get(key, ())
               if bounds.low <= value * factor <= bounds.high]
    return f"{key} = {value:g} looks like " + "; or ".join(guesses) if guesses else ""


def check_plausible(material: Material, table: str = "material") -> Material:
    """Refuse a material whose constants lie outside :data:`PLAUSIBLE_RANGES`; return it otherwise.

    Not part of :class:`Material` itself (unit materials, E = 1, are built on purpose in tests and
    closed-form checks): the set-ups call it on the materials of case files
    (:func:`icrit.setups.problem.materials_of`).

    Parameters
    ----------
    material : Material
        The material to check.
    table : str
        The case table it comes from: errors name ``f"{table}.{key}"``.

    Raises
    ------
    InputError
        For the first constant outside its range: the field, the value, the range with its unit,
        and, when the value is that of a usual wrong unit, what it would be in SI.

    Examples
    --------
    >>> from dataclasses import replace
    >>> check_plausible(replace(get_material("basalt"), sigma_c=10.5), "material")
    Traceback (most recent call last):
    ...
    icrit.errors.InputError: material.sigma_c = 10.5 is not allowed: ... looks like MPa: 10.5 MPa = 1.05e+07 Pa; ...
    """
    for key, bounds in PLAUSIBLE_RANGES.items():
        value = getattr(material, key)
        if bounds.low <= value <= bounds.high:
            continue
        allowed = (f"{bounds.low:g} .. {bounds.high:g} {bounds.unit}, the plausible range ({bounds.covers}; "
                   "the constants are in SI units)")
        hint = wrong_unit_hint(key, value)
        raise InputError(f"{table}.{key}", value, f"{allowed}; {hint}" if hint else allowed)
    return material
