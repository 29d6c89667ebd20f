"""Materials and sections: the cited table, user materials (validated, SI units; read from a file within the
limits), rod and tube properties."""

import json
import math

import pytest

from structures.materials import (MATERIALS, Material, Rod, Tube, material, material_from_dict, read_materials,
                                  section_from_ratio)
from structures.model import StructureError


def test_table_holds_the_five_materials_with_their_cited_figures():
    assert set(MATERIALS) == {"steel_s235", "aluminium_6061_t6", "cfrp_pultruded", "dyneema_sk75", "nylon_66"}
    al = material("aluminium_6061_t6")  # MatWeb/ASM: 2.70 g/cm^3, 68.9 GPa, yield 276 MPa, ultimate 310 MPa
    assert (al.density, al.youngs_modulus, al.yield_strength, al.breaking_strength) == (2700.0, 68.9e9, 276e6, 310e6)
    steel = material("steel_s235")  # EN 10025-2 / EN 1993-1-1
    assert (steel.density, steel.youngs_modulus, steel.yield_strength) == (7850.0, 210e9, 235e6)
    assert material("dyneema_sk75").yield_strength is None  # a fibre: never a bar
    assert all(m.source for m in MATERIALS.values())


def test_unknown_material_lists_the_known_ones():
    with pytest.raises(StructureError, match="unknown material 'titanium'") as e:
        material("titanium")
    for name in MATERIALS:
        assert name in str(e.value)
    assert "\n" not in str(e.value)


def test_user_material_is_validated_field_by_field():
    m = Material("my_steel", 7850, 200e9, 350e6, 450e6)
    assert material(m) is m
    with pytest.raises(StructureError, match=r"'x': density: must be a positive finite number of kg/m\^3, got nan"):
        Material("x", math.nan, 200e9, 350e6, 450e6)
    with pytest.raises(StructureError, match="breaking_strength: must be a positive"):
        Material("x", 7850, 200e9, 350e6, -1.0)
    with pytest.raises(StructureError, match="yield_strength: must be a positive"):
        Material("x", 7850, 200e9, "350 MPa", 450e6)


def test_a_modulus_in_gpa_or_a_strength_in_mpa_is_refused_as_a_unit_mistake():
    with pytest.raises(StructureError, match=r"youngs_modulus: 210 Pa is outside the plausible .* \(give SI units"):
        Material("steel_gpa", 7850, 210, 235e6, 360e6)
    with pytest.raises(StructureError, match=r"yield_strength: 235 Pa is outside"):
        Material("steel_mpa", 7850, 210e9, 235, 360e6)
    with pytest.raises(StructureError, match=r"density: 7.85 kg/m\^3 is outside"):  # g/cm^3 by mistake
        Material("steel_gcc", 7.85, 210e9, 235e6, 360e6)


def test_rod_and_tube_area_and_second_moment():
    r = Rod(0.01)
    assert r.area == pytest.approx(3.14159265e-4, rel=1e-8)  # pi r^2
    assert r.second_moment == pytest.approx(7.85398163e-9, rel=1e-8)  # pi r^4 / 4
    t = Tube(0.01, 0.002)  # ri = 8 mm
    assert t.area == pytest.approx(math.pi * (1e-4 - 0.64e-4), rel=1e-12)  # 1.131e-4 m^2
    assert t.area == pytest.approx(1.13097336e-4, rel=1e-8)
    assert t.second_moment == pytest.approx(math.pi * (1e-8 - 0.4096e-8) / 4, rel=1e-12)  # 4.637e-9 m^4
    full = Tube(0.01, 0.01)  # a wall as thick as the radius is a solid rod
    assert full.area == pytest.approx(r.area) and full.second_moment == pytest.approx(r.second_moment)
    assert section_from_ratio(0.01, 0.2) == t and section_from_ratio(0.01, 1.0) == r


@pytest.mark.parametrize("radius, wall, fragment", [
    (0.01, 0.0, "section.wall: a tube wall must be a positive"),
    (0.01, -0.001, "section.wall: a tube wall must be a positive"),
    (0.01, math.nan, "section.wall: a tube wall must be a positive"),
    (0.01, 0.02, "section.wall: 0.02 m is thicker than the tube's outer radius 0.01 m"),
    (1.0, 1e-20, "section.wall: 1e-20 m is too thin"),
    (0.0, 0.001, "section.radius: must be a positive finite number of metres"),
    (math.inf, 0.001, "section.radius: must be a positive finite number of metres"),
])
def test_a_section_too_thin_or_impossible_is_refused(radius, wall, fragment):
    with pytest.raises(StructureError, match="^" + fragment.replace("(", r"\(").replace(".", r"\.")):
        Tube(radius, wall)


def test_rod_radius_and_wall_ratio_validated():
    with pytest.raises(StructureError, match="section.radius"):
        Rod(-0.01)
    with pytest.raises(StructureError, match=r"wall_ratio: must be in \(0, 1\]"):
        section_from_ratio(0.01, 1.5)


# ------------------------------------------------------------------------------------------ user materials
MY_STEEL = {"name": "my_s355", "density": 7850, "youngs_modulus": 210e9, "yield_strength": 355e6,
            "breaking_strength": 470e6, "source": "EN 10025-2 S355 minimum"}
MY_CORD = {"name": "my_cord", "density": 1140, "youngs_modulus": 3e9, "yield_strength": None,
           "breaking_strength": 600e6}


def write_materials(tmp_path, entries, name="materials.json"):
    path = tmp_path / name
    path.write_text(json.dumps({"materials": entries}))
    return path


def test_user_materials_round_trip_through_a_file(tmp_path):
    path = write_materials(tmp_path, [MY_STEEL, MY_CORD])
    got = read_materials(path)
    assert list(got) == ["my_s355", "my_cord"]
    s = got["my_s355"]
    assert (s.density, s.youngs_modulus, s.yield_strength, s.breaking_strength, s.source) == \
        (7850.0, 210e9, 355e6, 470e6, "EN 10025-2 S355 minimum")
    assert got["my_cord"].yield_strength is None and got["my_cord"].source == "user-defined"
    assert material_from_dict(s.as_dict(), "x") == s  # as_dict -> from_dict is the identity
    assert material("my_cord", got) is got["my_cord"]  # names usable beside the table
    with pytest.raises(StructureError, match="unknown material 'nope'; known: .*steel_s235.*my_cord"):
        material("nope", got)


@pytest.mark.parametrize("change, fragment", [
    ({"density": -7850}, "m.json: materials[0].density: must be a positive finite number of kg/m^3, got -7850"),
    ({"density": 7.85}, "m.json: materials[0].density: 7.85 kg/m^3 is outside the plausible"),
    ({"youngs_modulus": "210 GPa"}, "m.json: materials[0].youngs_modulus: must be a positive finite number"),
    ({"yield_strength": True}, "m.json: materials[0].yield_strength: must be a positive finite number"),
    ({"colour": "grey"}, "m.json: materials[0].colour: unknown field (a material has name, density"),
    ({"name": ""}, "m.json: materials[0].name: must be a non-empty text"),
    ({"name": "a\nb"}, "m.json: materials[0].name: at most 80 printable characters"),
    ({"name": "steel_s235"}, "m.json: materials[0].name: 'steel_s235' is a built-in material"),
    ({"source": 5}, "m.json: materials[0].source: must be a text"),
])
def test_a_bad_user_material_is_refused_naming_file_entry_and_field(tmp_path, change, fragment):
    path = write_materials(tmp_path, [{**MY_STEEL, **change}], "m.json")
    with pytest.raises(StructureError) as e:
        read_materials(path)
    message = str(e.value)
    assert message.startswith(str(tmp_path) + "/" + fragment), message
    assert "\n" not in message


@pytest.mark.parametrize("missing", ["name", "density", "youngs_modulus", "yield_strength", "breaking_strength"])
def test_a_missing_field_is_refused(tmp_path, missing):
    entry = {k: v for k, v in MY_STEEL.items() if k != missing}
    with pytest.raises(StructureError, match=rf"materials\[0\]\.{missing}: missing"):
        read_materials(write_materials(tmp_path, [entry]))


@pytest.mark.parametrize("text, fragment", [
    ('{"materials": {}}', "materials: expected a list of materials, got dict"),
    ('{"materials": [], "extra": 1}', 'expected an object with one key "materials"'),
    ('[1, 2]', 'expected an object with one key "materials"'),
    ('{"materials": [5]}', "materials[0]: expected an object with name"),
    ('{"materials": [{"name": "a"}], "materials": []}', "key 'materials' appears twice"),
    ('{"materials": [1e999]}', "materials[0]: expected an object"),
])
def test_a_malformed_materials_file_is_one_line(tmp_path, text, fragment):
    path = tmp_path / "bad.json"
    path.write_text(text)
    with pytest.raises(StructureError, match=fragment.replace("[", r"\[").replace("]", r"\]")):
        read_materials(path)


def test_a_name_given_twice_a_device_and_a_huge_file_are_refused(tmp_path):
    with pytest.raises(StructureError, match=r"materials\[1\]\.name: 'my_s355' is given twice"):
        read_materials(write_materials(tmp_path, [MY_STEEL, MY_STEEL]))
    with pytest.raises(StructureError, match="^/dev/zero: not a regular file"):
        read_materials("/dev/zero")
    big = tmp_path / "big.json"
    big.write_text('{"materials": [' + ", ".join([json.dumps(MY_STEEL)] * 10_000) + "]}")  # 1.5 MiB
    with pytest.raises(StructureError, match="file too large .* the limit is 1.0 MiB"):
        read_materials(big)
