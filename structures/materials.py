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
    read_materials("my_materials.json")      # {"materials": [{"name": ..., "density": ..., ...}]}: user table
"""

from __future__ import annotations

import dataclasses
import math
import os
from collections.abc import Mapping
from typing import Any, Union

from .model import StructureError

__all__ = ["Material", "MATERIALS", "material", "material_from_dict", "read_materials", "Rod", "Tube", "Section",
           "section_from_ratio", "positive"]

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


#: the figures of a material: (plausible range, unit, an example in SI units); yield_strength may be None
FIGURES: dict[str, tuple[tuple[float, float], str, str]] = {
    "density": (DENSITY_RANGE, "kg/m^3", "2700 for aluminium"),
    "youngs_modulus": (MODULUS_RANGE, "Pa", "69e9 for 69 GPa"),
    "yield_strength": (STRENGTH_RANGE, "Pa", "276e6 for 276 MPa"),
    "breaking_strength": (STRENGTH_RANGE, "Pa", "3.3e9 for 3.3 GPa"),
}
MAX_NAME_CHARS = 80  # a material's name (it appears in one-line messages and on the command line)


def _check_name(name: Any, where: str) -> None:
    """A material name: non-empty text of at most :data:`MAX_NAME_CHARS` characters, no control characters."""
    if not isinstance(name, str) or not name.strip():
        raise StructureError(f"{where}: must be a non-empty text, got {repr(name)[:40]}")
    if len(name) > MAX_NAME_CHARS or not name.isprintable():
        raise StructureError(f"{where}: at most {MAX_NAME_CHARS} printable characters, got {name[:40]!r}"
                             f"{'...' if len(name) > 40 else ''} ({len(name)} characters)")


def _check_figure(field: str, value: Any, where: str) -> None:
    """One figure of :data:`FIGURES`: a positive finite number inside its plausible range (``None`` allowed
    for ``yield_strength``: a fibre); a StructureError starting with ``where`` otherwise."""
    if value is None and field == "yield_strength":
        return
    (lo, hi), unit, example = FIGURES[field]
    positive(value, where, unit)
    if not lo <= value <= hi:
        raise StructureError(f"{where}: {value:g} {unit} is outside the plausible {lo:g}..{hi:g} {unit} "
                             f"(give SI units, e.g. {example})")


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
        _check_name(self.name, "material.name")
        for field in FIGURES:
            _check_figure(field, getattr(self, field), f"material {self.name!r}: {field}")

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


def material(spec: "str | Material", extra: Mapping[str, Material] | None = None) -> Material:
    """The material named ``spec`` in :data:`MATERIALS` or in ``extra`` (user materials, e.g. from
    :func:`read_materials`); ``spec`` itself when it is a :class:`Material`. An unknown name is a
    StructureError listing the known ones."""
    if isinstance(spec, Material):
        return spec
    if isinstance(spec, str) and spec in MATERIALS:
        return MATERIALS[spec]
    if isinstance(spec, str) and extra and spec in extra:
        return extra[spec]
    shown = repr(spec)[:60]
    users = sorted(extra or ())
    more = f" and {len(users) - 10} more" if len(users) > 10 else ""  # a long user table: one readable line
    known = ", ".join([*sorted(MATERIALS), *users[:10]]) + more
    raise StructureError(f"material: unknown material {shown}; known: {known} "
                         f"(or define one with structures.materials.Material)")


_REQUIRED = ("name", *FIGURES)  # yield_strength included: null for a fibre, never left out by accident
_OPTIONAL = ("source",)
MAX_SOURCE_CHARS = 2000  # a material's source text


def material_from_dict(d: Any, where: str) -> Material:
    """A user-defined :class:`Material` from a JSON object ``d`` with the fields of Material (SI units;
    ``yield_strength`` null for a fibre that cannot be a bar; ``source`` optional). Every figure is checked
    as the table's are (positive, finite, in its plausible range); an unknown or missing key, or a wrong
    type, is a StructureError starting ``<where>.<field>``."""
    if not isinstance(d, dict):
        raise StructureError(f"{where}: expected an object with {', '.join(_REQUIRED)}, got {type(d).__name__}")
    for key in d:
        if key not in _REQUIRED and key not in _OPTIONAL:
            raise StructureError(f"{where}.{str(key)[:40]}: unknown field (a material has "
                                 f"{', '.join(_REQUIRED + _OPTIONAL)})")
    for key in _REQUIRED:
        if key not in d:
            hint = " (null for a fibre that cannot be a bar)" if key == "yield_strength" else ""
            raise StructureError(f"{where}.{key}: missing{hint}")
    _check_name(d["name"], f"{where}.name")
    for field in FIGURES:
        _check_figure(field, d[field], f"{where}.{field}")
    source = d.get("source", "user-defined")
    if not isinstance(source, str) or len(source) > MAX_SOURCE_CHARS:
        raise StructureError(f"{where}.source: must be a text of at most {MAX_SOURCE_CHARS} characters")
    return Material(d["name"], float(d["density"]), float(d["youngs_modulus"]),
                    None if d["yield_strength"] is None else float(d["yield_strength"]),
                    float(d["breaking_strength"]), source)


def read_materials(path: str | os.PathLike) -> dict[str, Material]:
    """The user-defined materials of a JSON file ``{"materials": [{"name": ..., "density": ..., ...}, ...]}``
    (:func:`material_from_dict` each), name -> Material, read within
    :data:`structures.limits.MAX_MATERIALS_BYTES`. A name of the built-in table or given twice is refused;
    every failure is a one-line StructureError starting with the path."""
    from .limits import MAX_MATERIALS_BYTES, read_json

    label = str(path)
    doc = read_json(path, label, max_bytes=MAX_MATERIALS_BYTES)
    if not isinstance(doc, dict) or set(doc) != {"materials"}:
        got = sorted(doc)[:5] if isinstance(doc, dict) else type(doc).__name__
        raise StructureError(f'{label}: expected an object with one key "materials" (a list), got {got}')
    entries = doc["materials"]
    if not isinstance(entries, list):
        raise StructureError(f"{label}: materials: expected a list of materials, got {type(entries).__name__}")
    out: dict[str, Material] = {}
    for i, entry in enumerate(entries):
        m = material_from_dict(entry, f"{label}: materials[{i}]")
        if m.name in MATERIALS:
            raise StructureError(f"{label}: materials[{i}].name: {m.name!r} is a built-in material; choose "
                                 f"another name")
        if m.name in out:
            raise StructureError(f"{label}: materials[{i}].name: {m.name!r} is given twice")
        out[m.name] = m
    return out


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
