"""Presets: counts, geometry, prestress and parameter handling."""

import math

import numpy as np
import pytest

from structures import presets as P
from structures import statics as st
from structures.model import StructureError

COUNTS = [  # (name, params, nodes, bars, strings, pinned, class, dof)
    ("tbar", {}, 4, 2, 4, 0, 1, 12),
    ("tbar", {"numbering": "rotated"}, 4, 2, 4, 0, 1, 12),
    ("tbar", {"dim": 3}, 6, 5, 9, 0, 5, 18),
    ("dbar", {}, 4, 4, 2, 0, 2, 12),
    ("dbar", {"pinned": "0", "anchors": "1,-1;1,1", "extra_strings": "1-4,3-5"}, 6, 4, 4, 3, 2, 9),
    ("dbar", {"dim": 3}, 5, 6, 4, 0, 3, 15),
    ("double-pendulum", {}, 3, 2, 0, 1, 2, 6),
    ("tkd1", {}, 19, 22, 20, 0, 6, 57),
    ("tkd1", {"dim": 3}, 26, 33, 43, 0, 9, 78),
    ("t2d1-arm", {}, 29, 36, 46, 4, 9, 75),
    ("t2d1-arm", {"deployed": True}, 29, 36, 46, 4, 9, 75),
]


@pytest.mark.parametrize("name, params, n, beta, alpha, pins, cls, dof", COUNTS)
def test_counts(name, params, n, beta, alpha, pins, cls, dof):
    s = P.build(name, params)
    assert (s.n, s.beta, s.alpha, len(s.pinned), s.class_k, s.dof) == (n, beta, alpha, pins, cls, dof)
    assert s.meta["preset"] == name and s.name
    if s.meta["params"].get("dim", 3 if name == "t2d1-arm" else 2) == 2:
        assert np.all(s.N[2] == 0.0)  # 2D presets lie in the z = 0 plane


def test_tbar_2d_is_the_thesis_tbar():
    s = P.build("tbar")
    np.testing.assert_array_equal(s.N, [[-1, 0, 1, 0], [0, -1, 0, 1], [0, 0, 0, 0]])
    np.testing.assert_array_equal(s.Cb, [[-1, 0, 1, 0], [0, -1, 0, 1]])
    np.testing.assert_array_equal(s.Cs, [[-1, 1, 0, 0], [0, -1, 1, 0], [0, 0, -1, 1], [1, 0, 0, -1]])
    np.testing.assert_allclose(s.rest_length, math.sqrt(2) / 2, atol=1e-15)
    np.testing.assert_array_equal(s.stiffness, 100.0)
    np.testing.assert_array_equal(s.damping, 0.0)
    np.testing.assert_allclose(st.force_densities(s), 50.0, atol=1e-12)
    assert st.equilibrium_residual(s) < 1e-12
    r = P.build("tbar", {"numbering": "rotated"})
    np.testing.assert_array_equal(r.N[:2], [[1, 0, -1, 0], [0, 1, 0, -1]])
    np.testing.assert_array_equal(r.Cs, s.Cs)
    assert st.equilibrium_residual(r) < 1e-12


def test_dbar_2d_is_the_thesis_dbar():
    s = P.build("dbar")
    np.testing.assert_array_equal(s.Cb, [[1, 0, 0, -1], [-1, 1, 0, 0], [0, -1, 1, 0], [0, 0, -1, 1]])
    np.testing.assert_array_equal(s.Cs, [[0, -1, 0, 1], [-1, 0, 1, 0]])
    np.testing.assert_allclose(s.rest_length, 1.0, atol=1e-15)
    np.testing.assert_array_equal(s.bars_per_node, [2, 2, 2, 2])
    assert st.equilibrium_residual(s) < 1e-12
    m = P.build("dbar", {"pinned": [0], "anchors": [[1, -1], [1, 1]], "extra_strings": [[1, 4], [3, 5]]})
    assert m.pinned == (0, 4, 5)
    np.testing.assert_array_equal(m.N[:, 4:], [[1, 1], [-1, 1], [0, 0]])
    np.testing.assert_allclose(m.string_lengths[2:], 1.0, atol=1e-15)
    np.testing.assert_allclose(m.rest_length[2:], m.string_lengths[2:], atol=1e-15)  # extra strings tension-free
    assert st.equilibrium_residual(m) < 1e-12


def test_perturbed_helpers():
    T = P.thesis_tbar_perturbed()
    np.testing.assert_array_equal(T[:2], [[-1, -0.5, 1, -0.5], [0, -1, 0, 1]])
    s = P.build("tbar").with_nodes(T)
    t = 100 * (math.sqrt(2) - math.sqrt(2) / 2)
    tension = st.force_densities(s) * s.string_lengths
    np.testing.assert_allclose(tension / t, [0.5811, 1.5495, 1.5495, 0.5811], atol=1e-4)  # "0.58 t", "1.55 t"
    assert st.equilibrium_residual(s) > 10.0
    np.testing.assert_allclose(P.thesis_tbar_perturbed("rotated")[:2], -T[:2], atol=0)
    D = P.thesis_dbar_perturbed()
    d = P.build("dbar").with_nodes(D)
    np.testing.assert_allclose(d.bar_lengths, math.sqrt(2), atol=1e-15)  # bar lengths kept
    np.testing.assert_allclose(st.force_densities(d) * d.string_lengths,
                               [100 * (2 * math.sqrt(1.75) - 1), 0.0], atol=1e-12)  # "1.65 t" and slack
    assert st.equilibrium_residual(d) > 10.0


def test_double_pendulum_is_sec_2_7():
    s = P.build("double-pendulum")
    r = math.sqrt(2) / 2
    np.testing.assert_allclose(s.N, [[0, r, 2 * r], [0, -r, -2 * r], [0, 0, 0]], atol=1e-15)
    np.testing.assert_array_equal(s.Cb, [[-1, 1, 0], [0, -1, 1]])
    np.testing.assert_array_equal(s.bar_mass, 1.0)
    np.testing.assert_allclose(s.bar_lengths, 1.0, atol=1e-15)
    assert s.pinned == (0,) and s.alpha == 0
    q = P.build("double-pendulum", {"theta0_deg": "0", "length": 2})
    np.testing.assert_allclose(q.N[:2], [[0, 0, 0], [0, -2, -4]], atol=1e-15)


def test_tbar_3d_class5():
    s = P.build("tbar", {"dim": 3, "length": 4, "radius": 1.5})
    assert s.bars_per_node.tolist() == [1, 5, 1, 1, 1, 1]
    np.testing.assert_allclose(sorted(s.bar_lengths), [1.5, 1.5, 1.5, 2, 2], atol=1e-15)
    np.testing.assert_allclose(s.N[:, 2], [0, 0, 1.5], atol=1e-15)  # first radial tip at +z
    gamma = st.force_densities(s)
    assert gamma.min() >= 1.0 - 1e-9 and s.meta["prestress"]["all_taut"]
    assert st.equilibrium_residual(s) < 1e-8


def test_dbar_3d_joints():
    s = P.build("dbar", {"dim": 3})
    assert sorted(s.bars_per_node.tolist()) == [2, 2, 2, 3, 3]  # three Class-2 and two Class-3 joints
    np.testing.assert_allclose(s.bar_lengths, math.sqrt(2), atol=1e-15)
    np.testing.assert_allclose(s.N[:, [0, 4]], [[-1, 1], [0, 0], [0, 0]], atol=0)
    assert st.force_densities(s).min() >= 1.0 - 1e-9
    assert st.equilibrium_residual(s) < 1e-8


@pytest.mark.parametrize("k", [1, 2, 3])
@pytest.mark.parametrize("dim", [2, 3])
def test_tkd1_counts_formula(k, dim):
    s = P.build("tkd1", {"k": k, "dim": dim})
    m = 2 if dim == 2 else 3
    D, T = 2**k, 2**k - 1
    nodes = 2**k * (2 * m + 1) + 1 - m
    strings = T * (2 * m + (3 if dim == 3 else 0)) + D * (1 + (1 if dim == 2 else 3))
    assert (s.n, s.beta, s.alpha, s.class_k) == (nodes, m * T + 2 * m * D, strings, 3 * m)
    assert P.tkd1_counts(k, dim) == {"nodes": s.n, "bars": s.beta, "strings": s.alpha, "class": s.class_k}
    L = 2**k * 2 * math.cos(math.radians(30))  # derived span, ell_D = 1, alpha_D = 30 deg
    assert s.N[0].max() == pytest.approx(L, abs=1e-12) and s.N[0].min() == pytest.approx(0.0, abs=1e-15)
    # D-bar bars all ell_D = 1; radial bars of stage i: (L / 2^i) tan 45 deg
    radial = sorted({round(L / 2**i, 9) for i in range(1, k + 1)})
    lengths = np.round(s.bar_lengths, 9)
    assert sorted(set(lengths.tolist())) == sorted({1.0, *radial})
    assert np.count_nonzero(np.isclose(s.bar_lengths, 1.0, atol=1e-12)) >= 2 * m * D
    assert st.equilibrium_residual(s) < 1e-8
    assert st.force_densities(s).min() >= 1.0 - 1e-8  # all strings taut at gamma_min = 1
    assert s.meta["prestress"]["all_taut"] is True


# T_1D_1 of Sec. 4.1 with the defaults (ell_D = 1, alpha_D = 30 deg, alpha_T = 45 deg), derived by hand:
# D-bar half-span h = cos 30 = sqrt(3)/2, middle radius r = sin 30 = 1/2, span L = 2 D-bars * 2h = 2 sqrt(3);
# one T-bar centred at x = L/2 = sqrt(3) with radial length (L/2) tan 45 = sqrt(3).
_H, _R3 = math.sqrt(3) / 2, math.sqrt(3)
T1D1_2D_NODES = [  # axial n1, D-bar 1 middles up/down, axial n4 (the T-bar centre), tips up/down, D-bar 2, n9
    (0, 0), (_H, 0.5), (_H, -0.5), (2 * _H, 0), (2 * _H, _R3), (2 * _H, -_R3), (3 * _H, 0.5), (3 * _H, -0.5),
    (4 * _H, 0)]
T1D1_2D_BARS = [(0, 1), (0, 2), (1, 3), (2, 3), (3, 4), (3, 5), (3, 6), (3, 7), (6, 8), (7, 8)]
T1D1_2D_STRINGS = [(0, 3), (1, 2), (0, 4), (0, 5), (4, 8), (5, 8), (3, 8), (6, 7)]
# 3D: middles at 90/210/330 deg (r = 1/2: (0, 1/2), (-sqrt(3)/4, -1/4), (sqrt(3)/4, -1/4) in (y, z)), the tips
# 60 deg on, at 150/270/30 deg (radius sqrt(3): (-3/2, sqrt(3)/2), (0, -sqrt(3)), (3/2, sqrt(3)/2))
_MID3 = [(0.0, 0.5), (-_R3 / 4, -0.25), (_R3 / 4, -0.25)]
_TIP3 = [(-1.5, _R3 / 2), (0.0, -_R3), (1.5, _R3 / 2)]
T1D1_3D_NODES = ([(0, 0, 0)] + [(_H, y, z) for y, z in _MID3] + [(2 * _H, 0, 0)] + [(2 * _H, y, z) for y, z in _TIP3]
                 + [(3 * _H, y, z) for y, z in _MID3] + [(4 * _H, 0, 0)])


def test_t1d1_2d_is_the_hand_derived_geometry():
    s = P.build("tkd1", {"k": 1, "dim": 2})
    np.testing.assert_allclose(s.N[:2].T, T1D1_2D_NODES, atol=1e-15, rtol=0)
    assert not s.N[2].any()
    assert [tuple(b) for b in s.bars.tolist()] == T1D1_2D_BARS
    assert [tuple(x) for x in s.strings.tolist()] == T1D1_2D_STRINGS
    # the T-bar's radial bars are perpendicular to the axis, the D-bar bars all ell_D = 1 long
    np.testing.assert_allclose(s.bar_lengths, [1, 1, 1, 1, _R3, _R3, 1, 1, 1, 1], atol=1e-15)


def test_t1d1_3d_is_the_hand_derived_geometry():
    s = P.build("tkd1", {"k": 1, "dim": 3})
    np.testing.assert_allclose(s.N.T, T1D1_3D_NODES, atol=1e-15, rtol=0)
    # D-bar 1: n1 to each middle, each middle to n5; the T-bar at n5: three radial bars; D-bar 2 likewise
    bars = [(0, 1), (0, 2), (0, 3), (1, 4), (2, 4), (3, 4), (4, 5), (4, 6), (4, 7),
            (4, 8), (4, 9), (4, 10), (8, 11), (9, 11), (10, 11)]
    assert [tuple(b) for b in s.bars.tolist()] == bars
    strings = [(0, 4), (1, 2), (2, 3), (3, 1), (0, 5), (0, 6), (0, 7), (5, 11), (6, 11), (7, 11),
               (5, 6), (6, 7), (7, 5), (4, 11), (8, 9), (9, 10), (10, 8)]
    assert [tuple(x) for x in s.strings.tolist()] == strings


def test_t2d1_2d_axial_nodes_and_t_bar_radii():
    """T_2D_1: four D-bars (span 8h = 4 sqrt(3)), the stage-1 T-bar at L/2 (radius L/2 = 2 sqrt(3)) and the
    two stage-2 T-bars at L/4 and 3L/4 (radius L/4 = sqrt(3)), each tip straight above / below its centre."""
    s = P.build("tkd1", {"k": 2, "dim": 2})
    on_axis = np.flatnonzero(np.abs(s.N[1]) < 1e-12)
    np.testing.assert_allclose(s.N[0, on_axis], [0, 2 * _H, 4 * _H, 6 * _H, 8 * _H], atol=1e-12)
    tips = {round(float(x), 9): sorted(np.round(s.N[1, np.abs(s.N[0] - x) < 1e-12], 9).tolist())
            for x in (2 * _H, 4 * _H, 6 * _H)}
    r1, r2 = round(2 * _R3, 9), round(_R3, 9)
    assert tips == {round(2 * _H, 9): [-r2, 0.0, r2], round(4 * _H, 9): [-r1, 0.0, r1], round(6 * _H, 9): [-r2, 0.0, r2]}
    # the stage-1 T-bar's strings run from its tips to the structure's ends n1 and the last axial node
    tip_up = int(np.flatnonzero(np.isclose(s.N[1], r1, atol=1e-9))[0])
    ends = {0, int(on_axis[-1])}
    assert {a for a, b in s.strings.tolist() if b == tip_up} | {b for a, b in s.strings.tolist() if a == tip_up} == ends


@pytest.mark.parametrize("dim, k", [(2, 5), (3, 6)])
def test_tkd1_largest_advertised_k_builds(dim, k):
    """The top of the advertised range builds with the default parameters (k = 6 in 3D; in 2D the default
    stiffness holds k = 5, as the k parameter says)."""
    s = P.build("tkd1", {"k": k, "dim": dim})
    assert s.n == P.tkd1_counts(k, dim)["nodes"] and s.meta["prestress"]["all_taut"] is True
    assert st.force_densities(s).max() < s.stiffness.min()
    k_param = next(p for p in P.describe() if p["name"] == "tkd1")["params"][0]
    assert k_param["range"] == f"in [1, {P.TKD1_K_MAX}]" and f"k <= {P.TKD1_K_MAX_2D}" in k_param["doc"]


def test_tkd1_2d_k6_needs_a_stiffer_string_and_says_so():
    with pytest.raises(StructureError, match=r"^preset tkd1: strings\[\d+\]: force density 127 N/m >= stiffness "
                                             r"100 N/m"):
        P.build("tkd1", {"k": 6, "dim": 2})
    assert P.build("tkd1", {"k": 6, "dim": 2, "stiffness": 300}).meta["prestress"]["all_taut"] is True


def test_tkd1_params():
    s = P.build("tkd1", {"k": "2", "dim": "3", "alpha_T": "30,40", "alpha_D": "45", "ell_D": "2",
                         "tip_phase_deg": 0, "gamma_min": "0.5"})
    assert s.meta["params"]["alpha_T"] == [30.0, 40.0] and s.meta["params"]["k"] == 2
    L = 4 * 2 * 2 * math.cos(math.radians(45))
    assert s.meta["span_m"] == pytest.approx(L, abs=1e-12)
    np.testing.assert_allclose(s.meta["radial_m"], [L / 2 * math.tan(math.radians(30)),
                                                    L / 4 * math.tan(math.radians(40))], atol=1e-12)
    assert st.force_densities(s).min() >= 0.5 - 1e-9
    r = P.build("tkd1", {"k": 2, "radial_length": 0.7})
    assert r.meta["params"]["radial_length"] == [0.7, 0.7]
    assert np.count_nonzero(np.isclose(r.bar_lengths, 0.7, atol=1e-12)) == 2 * 3  # 3 T-bars, 2 radial bars each


def test_arm_geometry():
    s = P.build("t2d1-arm")
    N = s.N
    assert s.pinned == (0, 26, 27, 28)
    for label in (2, 9, 16, 20):  # D-bar nodes in the y = 0, z > 0 half-plane
        assert abs(N[1, label - 1]) < 1e-12 and N[2, label - 1] == pytest.approx(1.0, abs=1e-12)
    np.testing.assert_allclose(N[0, [0, 4, 11, 18, 22]], [0, 0.25, 0.5, 0.75, 1.0], atol=1e-12)  # n1 n5 n12 n19 n23
    np.testing.assert_allclose(N[1:, [0, 4, 11, 18, 22]], 0.0, atol=1e-12)
    B = N @ s.Cb.T
    radial = np.isclose(s.bar_lengths, 1.0, atol=1e-12)
    assert np.count_nonzero(radial) == 9
    np.testing.assert_allclose(B[0, radial], 0.0, atol=1e-12)  # perpendicular to x
    dbar = np.isclose(s.bar_lengths, math.sqrt(0.875**2 + 0.5**2), atol=1e-12)
    assert np.count_nonzero(dbar) == 24
    np.testing.assert_allclose(N[0, 26:], 0.0, atol=0)
    np.testing.assert_allclose(np.hypot(N[1, 26:], N[2, 26:]), 1.0, atol=1e-12)
    np.testing.assert_allclose(N[1:, 26:], N[1:, 5:8], atol=1e-12)  # base under the tips n6-n8
    d = P.build("t2d1-arm", {"deployed": "yes"})
    assert d.N[0, 22] == pytest.approx(7.0, abs=1e-12)
    for label in (2, 9, 16, 20):
        assert abs(d.N[1, label - 1]) < 1e-12 and d.N[2, label - 1] == pytest.approx(0.5, abs=1e-12)
    np.testing.assert_allclose(d.bar_lengths, s.bar_lengths, atol=1e-12)


def test_arm_deployment_keeps_bar_lengths():
    ref = P.build("t2d1-arm")
    x_end = []
    for frac in np.linspace(0.0, 1.0, 7):
        N = P.t2d1_arm_geometry(frac)
        moved = ref.with_nodes(N)
        np.testing.assert_allclose(moved.bar_lengths, ref.bar_lengths, atol=1e-12, rtol=0)
        np.testing.assert_allclose(N[:, list(ref.pinned)], ref.N[:, list(ref.pinned)], atol=1e-15)
        x_end.append(N[0, 22])
    assert x_end[0] == pytest.approx(1.0, abs=1e-12) and x_end[-1] == pytest.approx(7.0, abs=1e-12)
    assert np.all(np.diff(x_end) > 0)
    with pytest.raises(StructureError, match="deployment fraction"):
        P.t2d1_arm_geometry(1.5)


@pytest.mark.parametrize("name, params", [
    ("tbar", {"dim": 3}), ("dbar", {"dim": 3}), ("tkd1", {"dim": 2}), ("tkd1", {"dim": 3}),
    ("t2d1-arm", {}), ("t2d1-arm", {"deployed": True}),
])
def test_prestressed_presets_in_equilibrium(name, params):
    s = P.build(name, params)
    assert st.equilibrium_residual(s) < 1e-8
    gamma = st.force_densities(s)
    assert gamma.min() >= 1.0 - 1e-8 and gamma.max() < 100.0
    assert s.meta["prestress"]["all_taut"] is True and s.meta["prestress"]["slack"] == []


@pytest.mark.parametrize("name, params, match", [
    ("tkd1", {"k": 0}, r"preset tkd1: param 'k' must be an integer in \[1, 6\], got 0"),
    ("tkd1", {"k": 7}, r"preset tkd1: param 'k' must be an integer in \[1, 6\], got 7"),
    ("tkd1", {"k": "two"}, r"param 'k' must be an integer"),
    ("tkd1", {"k": 2.5}, r"param 'k'"),
    ("tkd1", {"alpha_T": "30,40,50"}, r"param 'alpha_T' needs 1 or k = 2 values, got 3"),
    ("tkd1", {"alpha_T": 90}, r"param 'alpha_T' must be a number or a list of numbers in \(0, 90\)"),
    ("tkd1", {"dim": 4}, r"param 'dim' must be one of 2, 3"),
    ("tkd1", {"tip_phase_deg": 10}, r"param 'tip_phase_deg' applies only with dim=3"),
    ("tkd1", {"ell_D": -1}, r"param 'ell_D' must be a number > 0, got -1"),
    ("tkd1", {"bogus": 1}, r"preset tkd1: unknown param 'bogus'"),
    ("tbar", {"numbering": "upside"}, r"param 'numbering' must be one of 'thesis', 'rotated'"),
    ("tbar", {"length": 3}, r"param 'length' applies only with dim=3"),
    ("tbar", {"stiffness": "stiff"}, r"param 'stiffness' must be a number >= 0"),
    ("dbar", {"pinned": "7"}, r"preset dbar: param 'pinned' node index 7 is out of range"),
    ("dbar", {"extra_strings": "0-2"}, r"param 'extra_strings' pair 0 \(0, 2\) duplicates"),
    ("dbar", {"extra_strings": "0-1-2"}, r"param 'extra_strings' must be a list of node pairs"),
    ("dbar", {"extra_strings": "0-4"}, r"param 'extra_strings' pair 0 \(0, 4\) must join two node indices in 0..3"),
    ("dbar", {"anchors": "1,2,3,4"}, r"param 'anchors' must be a list of points"),
    ("dbar", {"anchors": "1,2,3"}, r"param 'anchors' must lie in the z = 0 plane"),
    ("t2d1-arm", {"deployed": "maybe"}, r"param 'deployed' must be true or false"),
    ("double-pendulum", {"mass": 0}, r"param 'mass' must be a number > 0"),
    ("nonesuch", {}, r"preset: unknown preset 'nonesuch'"),
])
def test_bad_params(name, params, match):
    with pytest.raises(StructureError, match=match):
        P.build(name, params)


def test_describe_and_meta():
    listing = P.describe()
    assert [d["name"] for d in listing] == ["tbar", "dbar", "double-pendulum", "tkd1", "t2d1-arm", "triplex"]
    tk = next(d for d in listing if d["name"] == "tkd1")
    k = next(p for p in tk["params"] if p["name"] == "k")
    assert (k["default"], k["type"]) == (2, "int")
    stiff = next(p for p in tk["params"] if p["name"] == "stiffness")
    assert (stiff["default"], stiff["unit"]) == (100.0, "N/m")
    s = P.build("tkd1", {"k": "1", "dim": "3"})
    assert s.meta["params"]["k"] == 1 and s.meta["params"]["dim"] == 3
    assert s.meta["params"]["alpha_T"] == [45.0] and s.meta["params"]["tip_phase_deg"] == 60.0
    assert "numbering" not in P.build("tbar", {"dim": 3}).meta["params"]  # dim-3 params only


# ------------------------------------------------------------------ one source of truth: the studio's widgets
class _Handle:
    def __init__(self, kind, label, args, kwargs):
        self.kind, self.label, self.args, self.kwargs = kind, label, args, kwargs
        self.value = kwargs.get("initial_value", args[-1] if args else None)
        if kind == "slider":  # viser's add_slider(label, min, max, step, initial_value)
            self.min, self.max = args[0], args[1]

    def __getattr__(self, name):  # on_update, on_click, on_upload: decorators that keep the callback
        if name.startswith("on_"):
            return lambda f: f
        raise AttributeError(name)


class _Gui:
    """Records the widgets a panel adds (viser's add_* signatures), nothing else."""

    def __init__(self):
        self.widgets = {}

    def add_folder(self, *args, **kwargs):
        import contextlib

        return contextlib.nullcontext()

    def __getattr__(self, name):
        if not name.startswith("add_"):
            raise AttributeError(name)

        def add(label, *args, **kwargs):
            h = _Handle(name[4:], label, args, kwargs)
            self.widgets[label] = h
            return h
        return add


def test_the_studio_tkd1_widgets_are_the_preset_specs(monkeypatch):
    """The T_kD_1 sliders of the studio's Structure panel offer exactly what `tensegrity preset` lists for
    tkd1 (defaults and accepted ranges), and every end of their ranges builds."""
    import types

    from studio.panels import Context
    from studio.panels import structure as panel

    gui = _Gui()
    monkeypatch.setattr(panel, "readout", lambda session: "")  # the design read-out is not under test
    session = types.SimpleNamespace(structure=P.build("tbar"), run_settings={})
    panel.build(Context(session=session, client=types.SimpleNamespace(gui=gui)))
    listed = {p["name"]: p for p in next(d for d in P.describe() if d["name"] == "tkd1")["params"]}
    w = {name: gui.widgets[label] for name, label in panel.TKD1_WIDGETS.items()}
    # the listing's figures, read as the CLI prints them: k in [1, 6], angles in (0, 90), ell_D > 0, dim 2|3
    assert listed["k"]["range"] == "in [1, 6]" and w["k"].kind == "slider"
    assert w["k"].args == (1, 6, 1, listed["k"]["default"]) == (1, 6, 1, 2)
    assert w["k"].max == P.TKD1_K_MAX_2D == 5  # the default dimension is 2: k = 6 needs stiffer strings there
    assert listed["dim"]["choices"] == [2, 3]
    assert w["dim"].kind == "dropdown" and list(w["dim"].args[0]) == ["2", "3"]
    assert w["dim"].kwargs["initial_value"] == str(listed["dim"]["default"]) == "2"
    for name, default in (("alpha_T", 45.0), ("alpha_D", 30.0)):
        assert listed[name]["range"] == "in (0, 90)"
        assert w[name].kind == "slider" and w[name].args == (1.0, 89.0, 1.0, default)
    assert listed["alpha_T"]["default"] == [45.0] and listed["alpha_D"]["default"] == 30.0
    assert listed["ell_D"]["range"] == "> 0" and listed["ell_D"]["default"] == 1.0
    assert w["ell_D"].kind == "number" and w["ell_D"].args == (1.0,)
    assert w["ell_D"].kwargs["min"] == 0.05 and w["ell_D"].kwargs["max"] is None
    # every value the widgets offer at their ends is accepted by the preset
    tk = P.PRESETS["tkd1"]
    for name in ("k", "alpha_T", "alpha_D", "ell_D"):
        lo, hi, _, _ = tk.param(name).widget()
        for v in (lo, hi):
            if v is not None:
                P._resolve(tk, {name: v, "dim": 3})
    with pytest.raises(StructureError):  # and one step past an open end is not
        P._resolve(tk, {"alpha_T": 89.0 + 1.0})
