"""Materials and cross-sections of bars and strings: a small cited table, user materials, rods and tubes.

One job: the figures :mod:`structures.strength` needs to turn member forces into capacities and masses.

A :class:`Material` has a density (kg/m^3), a Young's modulus E (Pa), a compressive/yield strength for bars
(Pa; ``None`` for a fibre, which cannot be a bar) and a breaking strength for strings (Pa). A section is a
:class:`Rod` (solid, radius) or a :class:`Tube` (outer radius, wall thickness), with area A (m^2) and second
moment of area I (m^4). Everything is SI: a modulus given in GPa or a radius in mm is caught by the
plausibility ranges below with a message that says which unit is expected.

Usage::

    material("aluminium_6061_t6")           # from the table; an unknown name lists the known ones
    Material("my_steel", 7850, 200e9, yield_strength=350e6, breaking_strength=450e6, source="own test")
    Tube(0.01, 0.001).second_moment          # pi (ro^4 - ri^4) / 4, m^4
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, Union

from .model import StructureError

__all__ = ["Material", "MATERIALS", "material", "Rod", "Tube", "Section", "section_from_ratio", "positive"]

#: plausible ranges of the SI figures (a value outside is almost surely in the wrong unit): kg/m^3, Pa, Pa
DENSITY_RANGE = (10.0, 3e4)  # aerogels ~ 10 kg/m^3 .. osmium 2.26e4
MODULUS_RANGE = (1e5, 2e12)  # soft rubber ~ 1 MPa .. diamond 1.2 TPa
STRENGTH_RANGE = (1e4, 2e11)  # 10 kPa .. far above any fibre (carbon nanotubes ~ 1e11 Pa at most)


def positive(value: Any, where: str, unit: str = "") -> float:
    """``value`` as a float when it is a positive finite number (not a bool), else a StructureError naming
    ``where`` (and the ``unit`` expected)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value <= 0:
        of = f" of {unit}" if unit else ""
        raise StructureError(f"{where}: must be a positive finite number{of}, got {value!r}")
    return float(value)


@dataclasses.dataclass(frozen=True)
class Material:
    """A member material (SI units).

    Attributes:
        name: the key it is known by.
        density: kg/m^3.
        youngs_modulus: E, Pa (enters Euler buckling of bars).
        yield_strength: Pa; the stress a bar may carry (yield for metals, longitudinal compressive strength
            for composites); ``None`` for a material that cannot be a bar (a fibre).
        breaking_strength: Pa; the tensile stress at which a string breaks.
        source: where the figures come from and on what basis.
    """

    name: str
    density: float
    youngs_modulus: float
    yield_strength: float | None
    breaking_strength: float
    source: str = "user-defined"

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name.strip():
            raise StructureError(f"material.name: must be a non-empty text, got {self.name!r}")
        for field, value, (lo, hi), unit, example in (
            ("density", self.density, DENSITY_RANGE, "kg/m^3", "2700 for aluminium"),
            ("youngs_modulus", self.youngs_modulus, MODULUS_RANGE, "Pa", "69e9 for 69 GPa"),
            ("yield_strength", self.yield_strength, STRENGTH_RANGE, "Pa", "276e6 for 276 MPa"),
            ("breaking_strength", self.breaking_strength, STRENGTH_RANGE, "Pa", "3.3e9 for 3.3 GPa"),
        ):
            if value is None and field == "yield_strength":
                continue
            where = f"material {self.name!r}: {field}"
            positive(value, where, unit)
            if not lo <= value <= hi:
                raise StructureError(f"{where}: {value:g} {unit} is outside the plausible {lo:g}..{hi:g} {unit} "
                                     f"(give SI units, e.g. {example})")

    def as_dict(self) -> dict[str, Any]:
        """JSON-friendly figures (SI units)."""
        return dataclasses.asdict(self)


# The table. Each figure is the lower end or the typical value of its source, as stated.
MATERIALS: dict[str, Material] = {m.name: m for m in (
    # EN 10025-2:2019 S235JR: minimum yield 235 MPa (t <= 16 mm), minimum tensile 360 MPa (3 < t <= 100 mm);
    # E = 210 GPa (EN 1993-1-1:2005, 3.2.6); density 7850 kg/m^3 (EN 1991-1-1, Table A.4: 77 kN/m^3).
    Material("steel_s235", 7850.0, 210e9, 235e6, 360e6,
             "EN 10025-2 S235 minimum yield/tensile; E from EN 1993-1-1 3.2.6"),
    # Aluminium 6061-T6/T651, Aluminum Association typical values as listed by MatWeb / ASM Aerospace
    # Specification Metals: density 2.70 g/cm^3, E 68.9 GPa (average of tension and compression),
    # tensile yield 276 MPa, ultimate 310 MPa.
    Material("aluminium_6061_t6", 2700.0, 68.9e9, 276e6, 310e6,
             "MatWeb/ASM 'Aluminum 6061-T6; 6061-T651', Aluminum Association typical values"),
    # CFRP: pultruded unidirectional carbon/epoxy tube or rod, Goodwinds 'Carbon Tubes, minimum properties'
    # datasheet: tensile modulus 134 GPa, tensile strength 1.65 GPa, density 1.5 g/cm^3. The datasheet gives no
    # compressive strength; a bar's limit is taken as 1.0 GPa, about 60 % of the tensile minimum, the usual
    # ratio for unidirectional carbon/epoxy (an assumption, stated here; use a user material for real data).
    Material("cfrp_pultruded", 1500.0, 134e9, 1.0e9, 1.65e9,
             "Goodwinds pultruded carbon tube minimum properties; compressive limit assumed 60 % of tensile"),
    # Dyneema SK75 (DSM Dyneema fact sheet CIS YA100, 2010): fibre tensile strength 3.3-3.9 GPa, modulus
    # 109-132 GPa, density 0.97 g/cm^3; the lower ends are tabulated. These are FIBRE figures: a braided or
    # spliced rope realises markedly less per fibre area (knots lose 50-75 %); use a user material with the
    # rope maker's breaking load / fibre area for a rope. A fibre has no compressive strength: no bars.
    Material("dyneema_sk75", 970.0, 109e9, None, 3.3e9,
             "DSM Dyneema fact sheet CIS YA100 (SK75 fibre, lower ends); fibre, not rope"),
    # Nylon 6,6, unreinforced, dry as moulded: typical values of MatWeb's 'Overview of materials for Nylon 66,
    # Unreinforced': density 1.14 g/cm^3, E about 2.8 GPa, tensile strength (yield and break) about 75 MPa.
    # Bulk polymer, not drawn fibre (fishing line / monofilament is several times stronger).
    Material("nylon_66", 1140.0, 2.8e9, 75e6, 75e6,
             "MatWeb 'Overview of materials for Nylon 66, Unreinforced', typical, dry as moulded; bulk, not fibre"),
)}


def material(spec: "str | Material") -> Material:
    """The material named ``spec`` in :data:`MATERIALS` (``spec`` itself when it is a :class:`Material`);
    an unknown name is a StructureError listing the known ones."""
    if isinstance(spec, Material):
        return spec
    if isinstance(spec, str) and spec in MATERIALS:
        return MATERIALS[spec]
    shown = repr(spec)[:60]
    raise StructureError(f"material: unknown material {shown}; known: {', '.join(sorted(MATERIALS))} "
                         f"(or define one with structures.materials.Material)")


def _check_length(field: str, value: Any) -> float:
    return positive(value, f"section.{field}", "metres")


@dataclasses.dataclass(frozen=True)
class Rod:
    """A solid circular section of ``radius`` m: A = pi r^2, I = pi r^4 / 4."""

    radius: float

    def __post_init__(self) -> None:
        _check_length("radius", self.radius)

    @property
    def area(self) -> float:
        """Cross-sectional area A, m^2."""
        return math.pi * self.radius ** 2

    @property
    def second_moment(self) -> float:
        """Second moment of area I about a diameter, m^4."""
        return math.pi * self.radius ** 4 / 4.0

    def describe(self) -> str:
        return f"rod r {self.radius * 1e3:.4g} mm"


@dataclasses.dataclass(frozen=True)
class Tube:
    """A circular tube of outer radius ``radius`` m and wall thickness ``wall`` m (0 < wall <= radius; a wall
    equal to the radius is a solid rod): A = pi (ro^2 - ri^2), I = pi (ro^4 - ri^4) / 4, ri = ro - wall."""

    radius: float
    wall: float

    def __post_init__(self) -> None:
        _check_length("radius", self.radius)
        if isinstance(self.wall, bool) or not isinstance(self.wall, (int, float)) or not math.isfinite(self.wall) \
                or self.wall <= 0:
            raise StructureError(f"section.wall: a tube wall must be a positive finite number of metres, got "
                                 f"{self.wall!r} (too thin)")
        if self.wall > self.radius:
            raise StructureError(f"section.wall: {self.wall:g} m is thicker than the tube's outer radius "
                                 f"{self.radius:g} m (at most the radius: a solid rod)")
        if self.area <= 0 or self.second_moment <= 0:  # a wall lost to round-off next to the radius
            raise StructureError(f"section.wall: {self.wall:g} m is too thin for a tube of radius {self.radius:g} m "
                                 f"(its area vanishes in floating point)")

    @property
    def inner_radius(self) -> float:
        """ri = ro - wall, m."""
        return self.radius - self.wall

    @property
    def area(self) -> float:
        """Cross-sectional area A, m^2."""
        return math.pi * (self.radius ** 2 - self.inner_radius ** 2)

    @property
    def second_moment(self) -> float:
        """Second moment of area I about a diameter, m^4."""
        return math.pi * (self.radius ** 4 - self.inner_radius ** 4) / 4.0

    def describe(self) -> str:
        return f"tube r {self.radius * 1e3:.4g} mm, wall {self.wall * 1e3:.4g} mm"


Section = Union[Rod, Tube]


def section_from_ratio(radius: float, wall_ratio: float) -> Section:
    """The section of outer ``radius`` m and wall = ``wall_ratio`` x radius (0 < ratio <= 1; 1 is a solid rod)."""
    if isinstance(wall_ratio, bool) or not isinstance(wall_ratio, (int, float)) or not 0 < wall_ratio <= 1:
        raise StructureError(f"wall_ratio: must be in (0, 1] (wall thickness / outer radius; 1 = solid rod), "
                             f"got {wall_ratio!r}")
    return Rod(radius) if wall_ratio == 1 else Tube(radius, wall_ratio * radius)
