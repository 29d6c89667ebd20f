"""Mass against complexity (structures.complexity): the bar, the T-bar and the D-bar against hand statics and
hand minimal masses, the regime where T-iteration pays, and bad input refused in one line.

Hand figures use the material table's numbers typed here (aluminium 6061-T6: rho 2700 kg/m^3, E 68.9 GPa,
sigma_y 276 MPa; Dyneema SK75: rho 970 kg/m^3, sigma_u 3.3 GPa), not the code's."""

from __future__ import annotations

import json
import math

import pytest

from structures import complexity, compose, strength
from structures.model import StructureError
from tests.helpers import assert_user_error, run

RHO, E, SY = 2700.0, 68.9e9, 276e6  # aluminium 6061-T6
RHO_S, SU = 970.0, 3.3e9  # Dyneema SK75
SF = 2.0


def rod_mass(P: float, L: float) -> float:
    """Hand minimal mass of a solid aluminium rod of length L carrying P in compression at SF: the larger of
    the Euler radius r = (4 SF P L^2 / (pi^3 E))^(1/4) and the yield radius sqrt(SF P / (pi sigma_y)),
    m = rho L pi r^2."""
    r = max((4 * SF * P * L ** 2 / (math.pi ** 3 * E)) ** 0.25, math.sqrt(SF * P / (math.pi * SY)))
    return RHO * L * math.pi * r ** 2


def string_mass(T: float, L: float) -> float:
    """Hand minimal mass of a Dyneema string of length L carrying T: area SF T / sigma_u."""
    return RHO_S * L * SF * T / SU


@pytest.mark.parametrize("P", [1000.0, 1e6])  # buckling governs at 1 kN, yield at 1 MN (1 m)
def test_the_single_bar_matches_the_closed_form(P):
    st = complexity.mass_study(1.0, P, q_max=0)
    (bar,) = st.rows
    assert (bar.op, bar.q, bar.nodes, bar.bars, bar.strings) == ("bar", 0, 2, 1, 0)
    assert bar.total_mass == pytest.approx(rod_mass(P, 1.0), rel=1e-9)
    assert bar.governing == ("buckling" if P == 1000.0 else "yield")
    # at 1 kN: r = (4*2*1000/(pi^3*68.9e9))^(1/4) = 7.825 mm, m = 2700 * pi r^2 = 0.5191 kg
    assert complexity.mass_study(1.0, 1000.0, q_max=0).rows[0].total_mass == pytest.approx(0.5191, abs=1e-4)


def test_buckling_limit_is_the_hand_regime_boundary():
    """4 sigma_y^2 / (pi E SF) = 4 (276e6)^2 / (pi 68.9e9 2) = 7.04e5 N/m^2 for aluminium at SF 2."""
    assert complexity.buckling_limit("aluminium_6061_t6", SF) == pytest.approx(4 * SY ** 2 / (math.pi * E * SF))
    assert complexity.buckling_limit("aluminium_6061_t6", SF) == pytest.approx(7.04e5, rel=1e-3)


@pytest.mark.parametrize("alpha_T", [30.0, 45.0])
def test_t1_matches_the_hand_statics_of_the_symmetric_tbar(alpha_T):
    """Fig. 4.1, 2D, L = 1 m, P = 1 kN. Nodes a = (0, 0), b = (L, 0), centre c = (L/2, 0), tips t+- = (L/2, +-v)
    with v = (L/2) tan(alpha_T); bars a-c, c-b (horizontal), c-t+, c-t- (vertical); strings a-t+-, t+--b.

    Prestress: one uniform force density gamma on the four strings is a self-stress. At a tip the two strings
    pull along (-L/2, -v) and (L/2, -v) times gamma: x cancels, y gives 2 gamma v towards c, so the vertical bar
    is compressed by 2 gamma v = gamma L tan(alpha_T). At a, the two strings pull gamma (L/2, +-v): y cancels,
    x gives gamma L towards b, so each horizontal bar is compressed by gamma L. The study's gamma_min is
    1e-4 P / L = 0.1 N/m.

    Load: +P at a, -P at b along the bar. The horizontal bars are collinear with the load: a and c balance it
    through the horizontal bars alone, so the strings and vertical bars keep their prestress (the force set
    nearest the prestress changes nothing else) and each horizontal bar carries P + gamma L.

    Hand minimal mass: two rods of length L/2 carrying P + gamma L, two rods of length v carrying
    gamma L tan(alpha_T), four strings of length sqrt((L/2)^2 + v^2) carrying gamma sqrt((L/2)^2 + v^2)."""
    L, P = 1.0, 1000.0
    g = complexity.PRESTRESS_FRACTION * P / L
    v = L / 2 * math.tan(math.radians(alpha_T))
    ls = math.hypot(L / 2, v)
    s = complexity.iterated("T", 1, L, alpha_T, 2, P)
    f = strength.member_forces(s, complexity.end_loads(s, P))
    assert f.bar_force[[0, 1]] == pytest.approx([P + g * L] * 2, rel=1e-6)  # bars 0, 1: the horizontal halves
    assert f.bar_force[[2, 3]] == pytest.approx([g * L * math.tan(math.radians(alpha_T))] * 2, rel=1e-4)
    assert f.string_tension == pytest.approx([g * ls] * 4, rel=1e-4)
    hand = 2 * rod_mass(P + g * L, L / 2) + 2 * rod_mass(g * L * math.tan(math.radians(alpha_T)), v) \
        + 4 * string_mass(g * ls, ls)
    row = complexity.mass_study(L, P, q_max=1, alpha_T=alpha_T, ops=("T",)).rows[1]
    assert (row.nodes, row.bars, row.strings) == (5, 4, 4)
    assert row.total_mass == pytest.approx(hand, rel=1e-4)
    assert row.prestress_ratio < 1e-3  # the prestress is small against the load, as stated


def test_d1_matches_the_hand_statics_of_the_dbar():
    """Sec. 2.9 / Fig. 4.2, 2D: each of the four bars makes alpha_D with the axis; at a the two bars balance P,
    2 F cos(alpha_D) = P, so F = P / (2 cos alpha_D) on bars of length L / (2 cos alpha_D); at a middle node the
    two bars push outwards 2 F sin(alpha_D) = P tan(alpha_D), the middle string's tension (length L tan alpha_D).
    (The prestress is 1e-4 P: these hold to 1e-3.)"""
    L, P, a = 1.0, 1000.0, math.radians(30.0)
    s = complexity.iterated("D", 1, L, 30.0, 2, P)
    f = strength.member_forces(s, complexity.end_loads(s, P))
    assert f.bar_force == pytest.approx([P / (2 * math.cos(a))] * 4, rel=1e-3)
    assert f.string_tension[1] == pytest.approx(P * math.tan(a), rel=1e-3)  # strings: the axial, the middle
    hand = 4 * rod_mass(P / (2 * math.cos(a)), L / (2 * math.cos(a))) + string_mass(P * math.tan(a), L * math.tan(a))
    row = complexity.mass_study(L, P, q_max=1, ops=("D",)).rows[1]
    assert row.total_mass == pytest.approx(hand, rel=2e-3)


def test_t_beats_the_bar_only_where_buckling_governs_and_beats_d_there():
    """1 m at 1 kN (P/L^2 = 1e3, far below 7.04e5): each T-iteration nearly halves the mass; the D-bar at the
    presets' 30 deg is heavier than the bar (2D ratio 1/(sqrt 2 cos^2.5 30deg) = 1.013 per iteration).
    At 1 MN (above the limit) yield sizes the bar: T1 saves nothing and D1 costs 1/cos^2 30deg = 4/3."""
    light = complexity.mass_study(1.0, 1000.0, q_max=2)
    t1, t2, d1, d2 = light.rows[1:]
    assert (t1.op, t2.op, d1.op, d2.op) == ("T", "T", "D", "D")
    assert t1.relative == pytest.approx(0.5, abs=0.01) and t2.relative == pytest.approx(0.25, abs=0.01)
    ratio = 1 / (math.sqrt(2) * math.cos(math.radians(30.0)) ** 2.5)
    assert d1.relative == pytest.approx(ratio, rel=2e-3) and d2.relative == pytest.approx(ratio ** 2, rel=4e-3)
    assert t2.total_mass < t1.total_mass < d1.total_mass
    heavy = complexity.mass_study(1.0, 1e6, q_max=1)
    assert heavy.rows[0].governing == "yield"
    assert 1.0 <= heavy.rows[1].relative < 1.01  # T1: no saving once yield governs (prestress members only)
    assert heavy.rows[2].relative == pytest.approx(4 / 3, rel=0.02)


def test_3d_dbar_at_30_degrees_is_heavier_than_the_bar():
    """3D D-bar: six bars, three at each end carrying P / (3 cos alpha_D): mass ratio sqrt(3) / (2 cos^2.5
    alpha_D) = 1.240 at 30 deg, while the 3D T-bar still halves it."""
    st = complexity.mass_study(1.0, 1000.0, q_max=1, dim=3)
    t1, d1 = st.rows[1:]
    assert (t1.nodes, t1.bars, t1.strings, d1.nodes, d1.bars, d1.strings) == (6, 5, 9, 5, 6, 4)  # Sec. 4.2
    assert d1.relative == pytest.approx(math.sqrt(3) / (2 * math.cos(math.radians(30.0)) ** 2.5), rel=2e-3)
    assert t1.relative == pytest.approx(0.5, abs=0.02)


def test_best_angle_of_the_dbar_is_the_smallest_swept():
    """Smaller alpha_D shortens the bars, lowers their force and the middle string's P tan(alpha_D): the sizing
    drives the D-bar towards parallel bars (limit 1/sqrt 2 in 2D), still heavier than the T-bar's 1/2."""
    st = complexity.best_angles(1.0, 1000.0, q_max=1, angles=(10.0, 30.0, 45.0))
    t1, d1 = st.rows[1:]
    assert d1.alpha_deg == 10.0 and d1.relative == pytest.approx(
        1 / (math.sqrt(2) * math.cos(math.radians(10.0)) ** 2.5), rel=2e-3)
    assert t1.total_mass < d1.total_mass


def test_the_designs_are_recipes_that_rebuild():
    s = complexity.iterated("T", 2, 1.0, 45.0, 2, 1000.0)
    recipe = compose.Recipe.from_dict(s.meta["recipe"])
    assert [st.op for st in recipe.steps] == ["T", "T"]
    assert recipe.steps[1].bars == {"step": 0, "role": "horizontal"}
    again = compose.build_recipe(recipe)
    assert (again.N == s.N).all() and (again.bars == s.bars).all()


def test_text_table_lists_every_row_with_its_mass():
    st = complexity.mass_study(1.0, 1000.0, q_max=1)
    lines = st.lines()
    assert "1000 N" in lines[0] and "7.04e+05" in lines[0]
    assert len(lines) == 2 + len(st.rows)
    assert lines[2].split()[:2] == ["bar", "0"] and "519.1" in lines[2]
    assert st.as_dict()["rows"][1]["op"] == "T"


@pytest.mark.parametrize("kwargs, message", [
    ({"length": 0.0}, "length: must be a positive finite number of m, got 0.0"),
    ({"load": -5.0}, "load: must be a positive finite number of N, got -5.0"),
    ({"load": float("nan")}, "load: must be a positive finite number of N"),
    ({"load": 1e300}, "load: 1e+300 N is outside the 0.001..1e+09 N a study takes"),  # prestress program fails
    ({"length": 1e-300}, "length: 1e-300 m is outside the 0.001..1000 m a study takes"),
    ({"q_max": 9}, f"q_max: must be an integer complexity 0..{complexity.MAX_Q}, got 9"),
    ({"q_max": 1.5}, "q_max: must be an integer complexity"),
    ({"alpha_T": 95.0, "q_max": 1}, "alpha_T must be in (0, 90) deg (open), got 95.0"),
    ({"bar_material": "unobtainium"}, "unobtainium"),
    ({"bar_material": "dyneema_sk75"}, "has no compressive strength"),
    ({"ops": ("X",)}, "ops: each must be one of T, D, got 'X'"),
    ({"dim": 4, "q_max": 0}, "dim: must be 2 or 3, got 4"),
    ({"safety_factor": 0}, "safety_factor: must be a positive finite number"),
])
def test_bad_input_is_refused_in_one_line(kwargs, message):
    with pytest.raises(StructureError) as e:
        complexity.mass_study(**kwargs)
    assert message in str(e.value) and "\n" not in str(e.value)


@pytest.mark.parametrize("load, length", [(1e9, 1e-3), (1e-3, 1e3)])
def test_the_extremes_of_the_ranges_are_solved(load, length):
    """P/L from 1e12 to 1e-6 N/m: the prestress (gamma_min = 1e-4 P / L, strings 1e3 x stiffer) stays
    deliverable and small against P; the bar and T1 still match the hand figures."""
    st = complexity.mass_study(length, load, q_max=1, ops=("T",))
    assert st.rows[0].total_mass == pytest.approx(rod_mass(load, length), rel=1e-9)
    assert st.rows[1].prestress_ratio < 1e-3 and 0.49 < st.rows[1].relative < 1.01


def test_cli_prints_the_table_and_json(capsys):
    code, out, err = run(capsys, "complexity", "--q-max", "1", "--load", "1000")
    assert code == 0, err
    rows = [line.split() for line in out.splitlines()[2:]]
    assert [r[:2] for r in rows] == [["bar", "0"], ["T", "1"], ["D", "1"]]
    assert float(rows[0][-3]) == pytest.approx(rod_mass(1000.0, 1.0) * 1e3, rel=1e-3)  # grams
    code, out, err = run(capsys, "complexity", "--q-max", "1", "--dim", "3", "--best-angles", "10,30", "--json")
    assert code == 0, err
    d = json.loads(out)
    assert d["dim"] == 3 and [r["alpha_deg"] for r in d["rows"]] == [None, 10.0, 10.0]


@pytest.mark.parametrize("argv, fragment", [
    (["--q-max", "9"], "q_max: must be an integer complexity 0..4, got 9"),
    (["--q-max", "4", "--dim", "3"], "D4 (3D, angle 30 deg): recipe.steps[3] (D): the result would have 2,332 members"),
    (["--best-angles", "10,x"], "--best-angles 10,x: expected 1 to 20 angles"),
    (["--load", "1e300"], "load: 1e+300 N is outside"),
    (["--bar-material", "unobtainium"], "unobtainium"),
])
def test_cli_refuses_bad_flags_in_one_line(capsys, argv, fragment):
    code, out, err = run(capsys, "complexity", *argv)
    assert_user_error(code, err, fragment)


def test_the_example_prints_the_table_and_the_verdict(tmp_path):
    """``python examples/06_mass_vs_complexity.py`` as a newcomer runs it (this tree on the path)."""
    import os
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    env = {**os.environ, "PYTHONPATH": str(root)}
    p = subprocess.run([sys.executable, str(root / "examples" / "06_mass_vs_complexity.py")], cwd=tmp_path,
                       capture_output=True, text=True, timeout=600, env=env)
    assert p.returncode == 0, p.stderr
    rows = [line.split() for line in p.stdout.splitlines() if line[:4] in ("bar ", "T   ", "D   ")]
    assert [r[:2] for r in rows[:9]] == [["bar", "0"]] + [["T", str(q)] for q in range(1, 5)] + [
        ["D", str(q)] for q in range(1, 5)]
    assert float(rows[0][-3]) == pytest.approx(rod_mass(1000.0, 1.0) * 1e3, rel=1e-3)
    assert "T-iteration is lighter than D-iteration at every q here" in p.stdout


def test_a_user_defined_material_is_studied_by_its_own_figures():
    """A bar material not in the table (steel-like, typed here): the single bar matches its closed form."""
    from structures.materials import Material

    mine = Material("my_steel", 7850.0, 200e9, 350e6, 450e6)
    st = complexity.mass_study(1.0, 1000.0, q_max=1, bar_material=mine, ops=("T",))
    r = (4 * SF * 1000.0 / (math.pi ** 3 * 200e9)) ** 0.25
    assert st.rows[0].total_mass == pytest.approx(7850.0 * math.pi * r ** 2, rel=1e-9)
    assert st.lines()[0].count("my_steel") == 1 and st.buckling_limit == pytest.approx(
        4 * 350e6 ** 2 / (math.pi * 200e9 * SF))


@pytest.mark.parametrize("alpha_T", [30.0, 45.0])
def test_the_minimal_mass_tbar_needs_string_stiffness_the_hand_hinge_gives(alpha_T):
    """2D T1 held as an Euler strut (n1 fixed, n2 sliding along the bar), bars rigid, under SF P. Move the
    centre c (and the tips, rigidly joined to it) sideways by d: each half-bar turns by d / (L/2) and its
    compression P' = SF P pushes c outwards by P' d / (L/2): together -4 P' d / L. Each of the four strings
    a-t+-, t+--b of stiffness k = E_s A / l_s (l_s = L / (2 cos alpha)) stretches by d sin(alpha) along itself
    and pulls back k d sin^2(alpha): together 4 k sin^2(alpha) d. Stable iff 4 k sin^2 alpha >= 4 SF P / L,
    i.e. A >= SF P l_s / (E_s L sin^2 alpha) = SF P / (2 E_s sin^2 alpha cos alpha) (the prestress' own
    geometric stiffness, ~1e-4 P / L, is negligible). The strength sizing gives the strings only their
    prestress area, ~1e-11 m^2: far below, so the sized T-bar is unstable and the search adds about this."""
    L, P, a = 1.0, 1000.0, math.radians(alpha_T)
    hand = SF * P / (2 * 109e9 * math.sin(a) ** 2 * math.cos(a))  # Dyneema E = 109 GPa
    s = complexity.iterated("T", 1, L, alpha_T, 2, P)
    area = complexity.stabilising_area(s, P, SF)
    assert area == pytest.approx(hand, rel=5e-3)
    row = complexity.mass_study(L, P, q_max=1, alpha_T=alpha_T, ops=("T",), stability=True).rows[1]
    assert row.stabilising_mass == pytest.approx(RHO_S * area * 4 * L / (2 * math.cos(a)), rel=1e-6)


def test_the_sized_dbar_is_stable_and_the_table_says_so():
    """The D-bar's middle string carries P tan(alpha_D) and is sized for it: its stiffness holds the middle
    nodes, so no string needs more (0 in the stability column); the bar alone has no strings ("-")."""
    st = complexity.mass_study(1.0, 1000.0, q_max=1, stability=True)
    bar, t1, d1 = st.rows
    assert bar.stabilising_mass is None and d1.stabilising_mass == 0.0 and t1.stabilising_mass > 0
    lines = st.lines()
    assert lines[1].endswith("+ strings for stability g") and lines[4].endswith("  0")
    assert st.as_dict()["rows"][2]["stabilisable"] is True
