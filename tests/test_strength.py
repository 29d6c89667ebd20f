"""Strength and mass (structures/strength.py): member forces under a load case against analytic statics,
Euler buckling, yield and breaking, sizing, and the refusals. Expected values are written out by hand."""

import json
import math

import numpy as np
import pytest

from structures import presets, statics
from structures import strength as S
from structures.materials import Rod, Tube
from structures.model import Structure, StructureError

G = 9.81
STEEL_ROD = S.MemberSpec("steel_s235", Rod(0.005))  # r 5 mm: A = 7.854e-5 m^2, I = 4.909e-10 m^4


def strut(length=1.0, push=500.0):
    """A bar along x, n1 pinned, n2 loaded along the bar by ``push`` N towards n1 (negative: pulled away)."""
    s = Structure.from_points([[0, 0], [length, 0]], [(0, 1)], [], pinned=[0])
    W = np.zeros((3, 2))
    W[0, 1] = -push
    return s, S.LoadCase(W=W)


def v_hanger(scale=1.0):
    """A 1 kg point mass n3 at (0, -1) hanging from pinned n1 (-1, 0) and n2 (2, 0) by strings s1, s2."""
    pts = np.array([[-1, 0], [2, 0], [0, -1]]) * scale
    return Structure.from_points(pts, [], [(2, 0), (2, 1)], pinned=[0, 1], node_mass=[0, 0, 1.0])


# ------------------------------------------------------------------------------------------ bars
def test_strut_under_end_load_buckles_at_the_euler_load():
    s, load = strut(1.0, 500.0)
    r = S.check(s, load, bars=STEEL_ROD)
    assert r.forces.bar_force[0] == pytest.approx(500.0, rel=1e-9)  # compression is positive
    # P_cr = pi^2 E I / L^2 = 9.8696 * 210e9 * (pi 0.005^4 / 4) / 1^2
    assert r.bar_capacity[0] == pytest.approx(1017.3934, rel=1e-6)
    assert r.bar_mode == ("buckling",)
    assert r.bar_utilisation[0] == pytest.approx(500.0 / 1017.3934, rel=1e-6)
    assert r.safety_factor == pytest.approx(2.034787, rel=1e-6)
    assert r.governing == "b1 (buckling)"
    assert r.bar_mass[0] == pytest.approx(7850 * math.pi * 0.005 ** 2 * 1.0, rel=1e-12)  # 0.6165 kg
    assert r.structure_bar_mass == 1.0
    assert any(line.startswith("  b1: 500 N compression, capacity 1017 N (buckling)") for line in r.lines())


def test_short_strut_yields_before_it_buckles():
    s, load = strut(0.05, 10_000.0)  # P_cr = 1017 / 0.05^2 = 4.07e5 N > A sigma_y = 18457 N
    r = S.check(s, load, bars=STEEL_ROD)
    assert r.bar_mode == ("yield",)
    assert r.bar_capacity[0] == pytest.approx(18456.857, rel=1e-6)  # pi 0.005^2 * 235e6


def test_a_pulled_bar_is_in_tension_and_checked_for_yield_only():
    """The sign matters: the same 500 N pulling the strut is tension (negative), checked against yield
    (18.5 kN), not buckling (1 kN); a flipped sign would report buckling at utilisation 0.49."""
    s, load = strut(1.0, -500.0)
    r = S.check(s, load, bars=STEEL_ROD)
    assert r.forces.bar_force[0] == pytest.approx(-500.0, rel=1e-9)
    assert r.bar_mode == ("yield",)
    assert r.bar_utilisation[0] == pytest.approx(500.0 / 18456.857, rel=1e-6)
    assert "  b1: 500 N tension" in "\n".join(r.lines())


# ------------------------------------------------------------------------------------------ strings
def test_two_strings_carry_a_hanging_mass_as_the_statics_of_a_v():
    """n3 hangs at (0, -1): s1 to (-1, 0) along (-1, 1)/sqrt2, s2 to (2, 0) along (2, 1)/sqrt5. Balance:
    x: -T1/sqrt2 + 2 T2/sqrt5 = 0, y: T1/sqrt2 + T2/sqrt5 = m g, so T2 = sqrt5 m g / 3, T1 = 2 sqrt2 m g / 3."""
    s = v_hanger()
    r = S.check(s, S.LoadCase(gravity=[0, -G, 0]), strings=S.MemberSpec("dyneema_sk75", Rod(0.0005)))
    np.testing.assert_allclose(r.forces.string_tension, [2 * math.sqrt(2) * G / 3, math.sqrt(5) * G / 3], rtol=1e-7)
    np.testing.assert_allclose(r.string_capacity, 2591.8139, rtol=1e-6)  # 3.3e9 Pa * pi (0.5 mm)^2
    assert r.governing == "s1 (breaking)"
    np.testing.assert_allclose(r.string_mass, 970 * math.pi * 0.0005 ** 2 * np.array([math.sqrt(2), math.sqrt(5)]))


def test_strings_cannot_push_a_load_they_cannot_carry_is_refused():
    with pytest.raises(StructureError, match="^load: no set of string tensions balances this load") as e:
        S.member_forces(v_hanger(), S.LoadCase(gravity=[0, +G, 0]))  # "hanging" upwards: only pushes hold it
    assert "9.81 N" in str(e.value)


def test_a_free_structure_refuses_an_unbalanced_load():
    s = tbar3d()
    W = np.zeros((3, s.n))
    W[1, 2] = 0.5
    with pytest.raises(StructureError, match="^load: nothing is pinned, so the loads must balance each other; "
                                             "their resultant is 0.5 N"):
        S.member_forces(s, S.LoadCase(W=W))


def test_units_are_metres_a_structure_drawn_in_millimetres_is_a_thousand_times_larger():
    """The V drawn in mm but read as m: the same angles give the same tensions, strings 1000x longer weigh
    1000x more; a 1 m strut read as 1000 m buckles at 1e-6 of the load."""
    spec = S.MemberSpec("dyneema_sk75", Rod(0.0005))
    load = S.LoadCase(gravity=[0, -G, 0])
    m, mm = S.check(v_hanger(), load, strings=spec), S.check(v_hanger(1000.0), load, strings=spec)
    np.testing.assert_allclose(mm.forces.string_tension, m.forces.string_tension, rtol=1e-7)
    np.testing.assert_allclose(mm.string_mass, 1000 * m.string_mass, rtol=1e-12)
    s, push = strut(1000.0, 5e-4)
    assert S.check(s, push, bars=STEEL_ROD).bar_capacity[0] == pytest.approx(1017.3934e-6, rel=1e-6)


# ------------------------------------------------------------------------------------------ the force model
def tbar3d():
    return presets.build("tbar", {"dim": "3", "stiffness": "1000"})


def test_unloaded_design_carries_its_prestress():
    s = tbar3d()
    f = S.member_forces(s)
    gamma = statics.force_densities(s)
    np.testing.assert_allclose(f.string_tension, gamma * s.string_lengths, rtol=1e-12)
    assert (f.string_tension > 0).all() and (f.bar_force > 0).all()  # a tensegrity: bars pushed, strings pulled


def test_load_on_a_prestressed_design_is_the_least_change_of_tensions_closed_form():
    """With no string going slack, min ||t - t0|| s.t. Us t + Ub p = -f has the closed form
    t = t0 + pinv(Q Us) Q r, Q the projector off the bars' directions, r = -f - Us t0: an independent check
    of the convex program."""
    s = tbar3d()
    W = np.zeros((3, s.n))
    W[:, 2] = 0.2 * (s.N[:, 3] - s.N[:, 2])  # two radial tips drawn together, N (a balanced pair: the
    W[:, 3] = -W[:, 2]  # structure is free-floating), and the axial tips pulled apart
    W[0, 0], W[0, 5] = -0.1, 0.1
    f = S.member_forces(s, S.LoadCase(W=W))
    A_s, A_b, w, bars = statics.equilibrium_matrices(s, W)
    Us, Ub = A_s / s.string_lengths, A_b / s.bar_lengths[bars]
    Q = np.eye(len(w)) - Ub @ np.linalg.pinv(Ub)
    t0 = statics.force_densities(s) * s.string_lengths
    t = t0 + np.linalg.pinv(Q @ Us) @ (Q @ (-w - Us @ t0))
    assert (t > 0).all()  # the closed form applies: no string slack
    np.testing.assert_allclose(f.string_tension, t, rtol=1e-6, atol=1e-9)
    assert statics.equilibrium_residual(s, f.gamma, W) < 1e-9


def test_arm_under_gravity_gives_finite_figures_and_json():
    arm = presets.build("t2d1-arm")
    r = S.check(arm, S.LoadCase(gravity=[0, 0, -G]), bars=S.MemberSpec("aluminium_6061_t6", Tube(0.01, 0.001)),
                strings=S.MemberSpec("dyneema_sk75", Rod(0.001)))
    d = r.as_dict()
    json.dumps(d, allow_nan=False)
    assert np.isfinite(r.bar_utilisation).all() and np.isfinite(r.string_utilisation).all()
    assert 0 < r.safety_factor < math.inf and len(d["bars"]) == arm.beta and d["bars"][0]["label"] == "b1"
    assert (r.forces.string_tension >= 0).all()
    assert statics.equilibrium_residual(arm, r.forces.gamma, S.LoadCase(gravity=[0, 0, -G]).forces(arm)) < 1e-6


def test_nothing_loaded_gives_an_unbounded_safety_factor_never_nan():
    s = Structure.from_points([[0, 0], [1, 0]], [(0, 1)], [], pinned=[0])
    r = S.check(s, None, bars=STEEL_ROD)
    assert r.safety_factor == math.inf and r.as_dict()["safety_factor"] is None
    json.dumps(r.as_dict(), allow_nan=False)
    assert "no member is loaded" in r.lines()[2]


# ------------------------------------------------------------------------------------------ bad input
def test_a_nan_load_is_refused_naming_the_entry():
    s, _ = strut()
    W = np.zeros((3, 2))
    W[1, 1] = math.nan
    with pytest.raises(StructureError, match=r"^load.W\[1\]\[1\]: must be a finite number, got nan"):
        S.member_forces(s, S.LoadCase(W=W))
    with pytest.raises(StructureError, match=r"^load.gravity\[2\]: must be a finite number"):
        S.member_forces(s, S.LoadCase(gravity=[0, 0, math.inf]))
    with pytest.raises(StructureError, match=r"^load.W: expected shape \(3, 2\)"):
        S.member_forces(s, S.LoadCase(W=np.zeros((3, 5))))


def test_a_structure_not_in_equilibrium_under_its_prestress_is_refused():
    s = tbar3d()
    rho = s.rest_length.copy()
    rho[0] *= 0.9  # one string shortened: its tension no longer balances
    with pytest.raises(StructureError, match="^prestress: the structure is not in equilibrium under its own"):
        S.member_forces(s.replace(rest_length=rho))


def test_an_out_of_plane_load_on_a_planar_design_is_refused():
    s, _ = strut()
    W = np.zeros((3, 2))
    W[2, 1] = 1.0
    with pytest.raises(StructureError, match="^load: the structure is planar .* node n2 carries 1 N along z"):
        S.member_forces(s, S.LoadCase(W=W))


def test_bad_member_specs_are_refused():
    s, load = strut()
    with pytest.raises(StructureError, match="^bars\\[0\\]: material 'dyneema_sk75' has no compressive strength"):
        S.check(s, load, bars=S.MemberSpec("dyneema_sk75", Rod(0.005)))
    with pytest.raises(StructureError, match="^material: unknown material 'unobtainium'; known: aluminium_6061_t6"):
        S.check(s, load, bars=S.MemberSpec("unobtainium", Rod(0.005)))
    with pytest.raises(StructureError, match="^bars: expected one member spec or 1"):
        S.check(s, load, bars=[STEEL_ROD, STEEL_ROD])
    with pytest.raises(StructureError, match="^safety_factor: must be a positive finite number, got nan"):
        S.size_minimal_mass(s, load, math.nan, "steel_s235", "dyneema_sk75")


# ------------------------------------------------------------------------------------------ sizing
def test_sized_strut_has_exactly_the_asked_safety_factor():
    s, load = strut(1.0, 500.0)
    z = S.size_minimal_mass(s, load, 2.0, "steel_s235", "dyneema_sk75")
    # r = (4 SF P L^2 / (pi^3 E))^(1/4) = (4 * 2 * 500 / (31.006 * 210e9))^(1/4)
    assert z.bar_radius[0] == pytest.approx((4000 / (math.pi ** 3 * 210e9)) ** 0.25, rel=1e-12)
    assert z.bar_radius[0] == pytest.approx(4.978e-3, rel=1e-3)
    spec = z.bar_specs("steel_s235")[0]
    assert S.check(s, load, bars=spec).safety_factor == pytest.approx(2.0, rel=1e-9)
    tube = S.size_minimal_mass(s, load, 2.0, "steel_s235", "dyneema_sk75", wall_ratio=0.1)
    assert S.check(s, load, bars=tube.bar_specs("steel_s235")[0]).safety_factor == pytest.approx(2.0, rel=1e-9)
    assert tube.total_mass < z.total_mass  # a thin tube is the lighter strut (local buckling not modelled)


SPAN, P, SF = 2.0, 1000.0, 2.0  # the stated case: span 2 m, 1 kN compressive end load, safety factor 2
AL, SK75 = "aluminium_6061_t6", "dyneema_sk75"


def tbar_2d():
    """Fig. 4.1: the bar n1-n2 (span 2 m along x) becomes two bars to its middle n3, a vertical bar each way
    from n3 to n4 (0, 1) and n5 (0, -1), and four strings from the ends to n4 and n5."""
    s = Structure.from_points([[-1, 0], [1, 0], [0, 0], [0, 1], [0, -1]], [(0, 2), (2, 1), (2, 3), (2, 4)],
                              [(0, 3), (3, 1), (1, 4), (4, 0)])
    return s, _end_load(s.n, 0, 1)


def dbar_2d():
    """Sec. 2.9: the D-bar of span 2 m between n1 (-1, 0) and n3 (1, 0), four bars at 45 deg."""
    s = Structure.from_points([[-1, 0], [0, -1], [1, 0], [0, 1]], [(3, 0), (0, 1), (1, 2), (2, 3)], [(1, 3), (0, 2)])
    return s, _end_load(s.n, 0, 2)


def _end_load(n, a, b):
    W = np.zeros((3, n))
    W[0, a], W[0, b] = P, -P  # the ends pushed towards each other along the span
    return S.LoadCase(W=W, name=f"{P:g} N compressive end load along the {SPAN:g} m span")


def test_tbar_is_lighter_than_dbar_for_a_compressive_end_load():
    """Sec. 4.1 cites the T-bar as more mass-efficient than the D-bar [39]. Both sized minimal-mass
    (aluminium 6061-T6 rods, Dyneema SK75 strings, SF 2, no prestress) for the same stated end load."""
    (t, tl), (d, dl) = tbar_2d(), dbar_2d()
    tz = S.size_minimal_mass(t, tl, SF, AL, SK75)
    dz = S.size_minimal_mass(d, dl, SF, AL, SK75)
    # hand check of one D-bar bar: force P / (2 cos 45) = 707.1 N over l = sqrt2 m, buckling-governed:
    # r = (4 SF F l^2 / (pi^3 E))^(1/4), mass = rho pi r^2 l
    F, l = P / math.sqrt(2), math.sqrt(2)
    r = (4 * SF * F * l ** 2 / (math.pi ** 3 * 68.9e9)) ** 0.25
    assert dz.bar_mode == ("buckling",) * 4
    assert dz.bar_mass[0] == pytest.approx(2700 * math.pi * r ** 2 * l, rel=1e-9)
    assert dz.bar_mass[0] == pytest.approx(0.8730, rel=1e-3)
    # its vertical string s1 holds P tan 45 = 1 kN: area SF T / sigma_u
    assert dz.string_area[0] == pytest.approx(SF * P / 3.3e9, rel=1e-9)
    # the T-bar: each half carries P over half the span, so its bars weigh half of one bar of the full span
    single = 2700 * math.pi * math.sqrt(4 * SF * P * SPAN ** 2 / (math.pi ** 3 * 68.9e9)) * SPAN
    assert tz.bar_mass[:2].sum() == pytest.approx(single / 2, rel=1e-9)
    assert tz.bar_mode[2:] == ("unloaded", "unloaded") and not tz.string_mass.any()  # round-off sizes nothing
    assert tz.total_mass == pytest.approx(1.0383, rel=1e-3)
    assert dz.total_mass == pytest.approx(3.4932, rel=1e-3)
    assert tz.total_mass < dz.total_mass
    # the Class-1 cross of Sec. 2.8 (one bar over the whole span, crossed by the lateral bar): one full bar
    cross = Structure.from_points([[-1, 0], [0, -1], [1, 0], [0, 1]], [(0, 2), (1, 3)],
                                  [(0, 1), (1, 2), (2, 3), (3, 0)])
    cz = S.size_minimal_mass(cross, _end_load(4, 0, 2), SF, AL, SK75)
    assert cz.total_mass == pytest.approx(single, rel=1e-9)
    assert tz.total_mass < cz.total_mass < dz.total_mass
