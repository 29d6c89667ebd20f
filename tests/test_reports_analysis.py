"""The design as built (strength.as_built), its strength in the design analysis (DesignAnalysis.strength, the
report's "strength" block) and the analysis as CSV (reports.analysis_csv). Expected values are worked out
here by formula from the figures of the materials' sources, never taken from the code under test."""

import csv
import io
import json
import math

import numpy as np
import pytest

from structures import presets
from structures import strength as S
from structures.materials import Material
from structures.model import Structure, StructureError
from structures.reports import CSV_COLUMNS, analyse_design, analysis_csv

E_AL, SY_AL, RHO_AL = 68.9e9, 276e6, 2700.0  # aluminium 6061-T6 (MatWeb/ASM)
E_SK75, SU_SK75, RHO_SK75 = 109e9, 3.3e9, 970.0  # Dyneema SK75 fibre (DSM)
F = 100.0  # N, the node load of the boom


def boom(bar_radius=0.005, stiffness=5000.0):
    """A statically determinate 2D boom: bar b1 from pinned n1 (0, 0) to n2 (1, 0), string s1 from n2 to
    pinned n3 (0, 1), n2 pulled down by F. At n2: x: P - T/sqrt2 = 0, y: T/sqrt2 - F = 0, so the bar
    carries P = F in compression and the string T = sqrt2 F. No prestress (rest length = length)."""
    s = Structure.from_points([[0, 0], [1, 0], [0, 1]], [(0, 1)], [(1, 2)], pinned=[0, 2], bar_radius=bar_radius,
                              stiffness=stiffness)
    W = np.zeros((3, 3))
    W[1, 1] = -F
    return s, S.LoadCase(W=W)


# ------------------------------------------------------------------------------------------ as built
def test_as_built_string_areas_are_k_rho_over_E_and_bars_are_rods_of_the_design_radius():
    s = Structure.from_points([[0, 0], [1, 0], [1, 2], [0, 2]], [(0, 2), (1, 3)], [(0, 1), (1, 2), (2, 3)],
                              bar_radius=[0.004, 0.006], stiffness=[1000.0, 2500.0, 400.0],
                              rest_length=[0.9, 1.5, 0.25])
    bars, strings = S.as_built(s, "aluminium_6061_t6", "dyneema_sk75")
    # A_j = k_j rho_j / E: 1000 * 0.9 / 109e9, 2500 * 1.5 / 109e9, 400 * 0.25 / 109e9
    want = [900.0 / 109e9, 3750.0 / 109e9, 100.0 / 109e9]
    assert [sp.section.area for sp in strings] == pytest.approx(want, rel=1e-12)
    assert strings[0].section.area == pytest.approx(8.2569e-9, rel=1e-4)
    assert all(sp.material.name == "dyneema_sk75" for sp in strings)
    assert [sp.section.radius for sp in bars] == [0.004, 0.006]
    assert bars[1].section.second_moment == pytest.approx(math.pi * 0.006 ** 4 / 4, rel=1e-12)
    assert all(sp.material.name == "aluminium_6061_t6" for sp in bars)
    # a user material's modulus is the one used: E = 10 GPa, areas 10.9x larger
    soft = Material("soft_cord", 1100.0, 10e9, None, 500e6)
    _, soft_strings = S.as_built(s, "steel_s235", soft)
    assert soft_strings[2].section.area == pytest.approx(100.0 / 10e9, rel=1e-12)


@pytest.mark.parametrize("change, fragment", [
    ({"rest_length": [0.0]}, "strings[0]: no cross-section as built: A = k rho / E = 5000 N/m x 0 m / 1.09e+11 Pa"),
    ({"stiffness": [0.0]}, "strings[0]: no cross-section as built: A = k rho / E = 0 N/m"),
    ({"bar_radius": [0.0]}, "bars[0].radius: 0 m; a bar as built needs a positive radius"),
])
def test_a_member_without_a_section_as_built_is_refused_by_name(change, fragment):
    s, _ = boom()
    s = s.replace(**{k: np.array(v) for k, v in change.items()})
    with pytest.raises(StructureError) as e:
        S.as_built(s, "aluminium_6061_t6", "dyneema_sk75")
    assert str(e.value).startswith(fragment), str(e.value)
    assert "\n" not in str(e.value)


def test_as_built_refuses_a_fibre_for_bars():
    s, _ = boom()
    with pytest.raises(StructureError, match="^bar_material: material 'dyneema_sk75' has no compressive strength"):
        S.as_built(s, "dyneema_sk75", "dyneema_sk75")


# ------------------------------------------------------------------------------------------ strength as built
def test_boom_as_built_utilisation_against_a_hand_calculation():
    s, load = boom()
    a = analyse_design(s, load)
    r = a.strength
    assert r is not None and a.strength_note == ""
    np.testing.assert_allclose(r.forces.bar_force, [F], rtol=1e-9)
    np.testing.assert_allclose(r.forces.string_tension, [math.sqrt(2) * F], rtol=1e-9)
    # bar: Euler load pi^2 E I / L^2, I = pi r^4 / 4, r 5 mm, L 1 m: 333.80 N (< yield pi r^2 sigma_y = 21.7 kN)
    p_cr = math.pi ** 2 * E_AL * (math.pi * 0.005 ** 4 / 4) / 1.0 ** 2
    assert p_cr == pytest.approx(333.80, rel=1e-4)
    assert r.bar_capacity[0] == pytest.approx(p_cr, rel=1e-12) and r.bar_mode == ("buckling",)
    assert r.bar_utilisation[0] == pytest.approx(F / p_cr, rel=1e-9)  # 0.2996
    # string: A = k rho / E = 5000 * sqrt2 / 109e9; capacity sigma_u A = 214.08 N; utilisation 141.42 / 214.08
    area = 5000.0 * math.sqrt(2) / E_SK75
    assert r.string_capacity[0] == pytest.approx(SU_SK75 * area, rel=1e-12)
    assert r.string_utilisation[0] == pytest.approx(math.sqrt(2) * F / (SU_SK75 * area), rel=1e-9)  # 0.6606
    assert r.safety_factor == pytest.approx(SU_SK75 * area / (math.sqrt(2) * F), rel=1e-9)  # 1.514
    assert r.governing == "s1 (breaking)"
    assert r.bar_mass[0] == pytest.approx(RHO_AL * math.pi * 0.005 ** 2 * 1.0, rel=1e-12)
    assert r.string_mass[0] == pytest.approx(RHO_SK75 * area * math.sqrt(2), rel=1e-12)
    block = a.report()["strength"]
    assert block["governing"] == "s1 (breaking)" and block["safety_factor"] == pytest.approx(1.51376, rel=1e-5)
    assert block["bars"][0]["capacity_N"] == pytest.approx(p_cr, rel=1e-12)
    json.dumps(a.report(), allow_nan=False)


def test_a_thin_bar_fails_and_the_report_says_so():
    """r 2 mm: P_cr = pi^2 E pi r^4 / 4 = 8.55 N, far below the 100 N it carries: utilisation 11.7."""
    s, load = boom(bar_radius=0.002)
    r = analyse_design(s, load).strength
    p_cr = math.pi ** 2 * E_AL * math.pi * 0.002 ** 4 / 4
    assert r.bar_utilisation[0] == pytest.approx(F / p_cr, rel=1e-9)
    assert r.governing == "b1 (buckling)" and r.safety_factor < 1
    assert "below 1, the design fails under this load" in r.lines()[2]


def test_material_objects_are_used_and_named_in_the_report():
    """A user steel of E 100 GPa (half of S235's): the bar's Euler load halves against the table steel."""
    s, load = boom()
    mine = Material("my_steel", 7800.0, 100e9, 300e6, 400e6, "own test")
    a = analyse_design(s, load, bar_material=mine)
    assert a.bar_material == "my_steel" and a.report()["sizing"]["bar_material"] == "my_steel"
    p_cr = math.pi ** 2 * 100e9 * math.pi * 0.005 ** 4 / 4
    assert a.strength.bar_capacity[0] == pytest.approx(p_cr, rel=1e-12)
    b = analyse_design(s, sizing=False).sized(load, 2.0, "steel_s235", "dyneema_sk75")
    assert b.strength.bar_capacity[0] == pytest.approx(2.1 * p_cr, rel=1e-12)  # E 210 GPa


def test_a_design_without_bar_radii_is_sized_but_not_checked_as_built():
    """The shipped designs give their bars radius 0 (thin-rod inertia): the sizing stands, strength is None
    and the note says why in one line; the report carries both."""
    a = analyse_design(presets.build("tbar", {"dim": "3", "stiffness": "1000"}))
    assert a.sizing is not None and a.strength is None
    assert a.strength_note.startswith("not checked as built: bars[0].radius: 0 m")
    r = a.report()
    assert r["strength"] is None and r["strength_note"] == a.strength_note
    assert analyse_design(presets.build("tbar", {"dim": "3"}), sizing=False).report().get("strength") is None


# ------------------------------------------------------------------------------------------ CSV
def _rows(text: str) -> list[dict[str, str]]:
    reader = csv.DictReader(io.StringIO(text))
    assert tuple(reader.fieldnames) == CSV_COLUMNS
    return list(reader)


def test_csv_rows_hold_the_report_values_bars_then_strings():
    s = presets.build("tbar", {"dim": "3", "stiffness": "1000"})
    s = s.replace(bar_radius=np.full(s.beta, 0.004))
    W = np.zeros((3, s.n))
    W[0, 0], W[0, 5] = -0.5, 0.5  # the axial tips pulled apart
    a = analyse_design(s, S.LoadCase(W=W))
    report = a.report()
    rows = _rows(analysis_csv(a))
    assert len(rows) == s.beta + s.alpha
    assert [r["member"] for r in rows] == [f"b{i + 1}" for i in range(s.beta)] + [f"s{j + 1}" for j in range(s.alpha)]
    assert {r["kind"] for r in rows[:s.beta]} == {"bar"} and {r["kind"] for r in rows[s.beta:]} == {"string"}
    a0, b0 = s.bars[0]
    assert rows[0]["nodes"] == f"n{a0 + 1}-n{b0 + 1}"
    a0, b0 = s.strings[0]
    assert rows[s.beta]["nodes"] == f"n{a0 + 1}-n{b0 + 1}"
    st, z = report["strength"], report["sizing"]
    for i in range(s.beta):
        row, e = rows[i], st["bars"][i]
        a0, b0 = s.bars[i]
        assert float(row["length_m"]) == pytest.approx(float(np.linalg.norm(s.N[:, b0] - s.N[:, a0])), rel=1e-15)
        assert float(row["force_N"]) == e["force_N"] == report["forces"]["bar_force_N"][i]
        assert (float(row["capacity_N"]), row["mode"], float(row["utilisation"]), float(row["mass_kg"])) == \
            (e["capacity_N"], e["mode"], e["utilisation"], e["mass_kg"])
        assert float(row["sized_radius_m"]) == z["bar_radius_m"][i] and row["sized_area_m2"] == ""
        assert float(row["sized_mass_kg"]) == z["bar_mass_kg"][i]
    for j in range(s.alpha):
        row, e = rows[s.beta + j], st["strings"][j]
        assert float(row["force_N"]) == e["tension_N"] == report["forces"]["string_tension_N"][j]
        assert (float(row["capacity_N"]), row["mode"], float(row["utilisation"]), float(row["mass_kg"])) == \
            (e["capacity_N"], e["mode"], e["utilisation"], e["mass_kg"])
        assert float(row["sized_area_m2"]) == z["string_area_m2"][j] and row["sized_radius_m"] == ""
        assert float(row["sized_mass_kg"]) == z["string_mass_kg"][j]
    assert {r["mode"] for r in rows[s.beta:]} == {"breaking"}


def test_csv_marks_unloaded_members_and_leaves_missing_figures_empty():
    """The V of two strings (s1, s2) holding 9.81 N at n3, and a bar b1 and string s3 beside it that
    nothing loads: mode "unloaded"; without sizing every as-built and sized field is empty."""
    s = Structure.from_points([[-1, 0], [2, 0], [0, -1], [0, 1]], [(3, 1)], [(2, 0), (2, 1), (3, 0)],
                              pinned=[0, 1], node_mass=[0, 0, 1.0, 0], bar_radius=0.003, stiffness=2000.0)
    W = np.zeros((3, s.n))
    W[1, 2] = -9.81
    a = analyse_design(s, S.LoadCase(W=W))
    rows = {r["member"]: r for r in _rows(analysis_csv(a))}
    assert rows["s3"]["mode"] == "unloaded" and float(rows["s3"]["force_N"]) == 0.0
    assert rows["s1"]["mode"] == "breaking"
    assert float(rows["s1"]["force_N"]) == pytest.approx(2 * math.sqrt(2) * 9.81 / 3, rel=1e-7)  # T1 of the V
    assert rows["b1"]["mode"] == "unloaded" and float(rows["b1"]["sized_radius_m"]) == 0.0
    assert a.report()["strength"]["strings"][2]["mode"] == "unloaded"
    bare = _rows(analysis_csv(analyse_design(s, sizing=False)))
    assert bare[0]["length_m"] != "" and all(bare[0][k] == "" for k in CSV_COLUMNS[4:])
