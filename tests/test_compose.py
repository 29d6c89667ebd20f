"""Composition (structures/compose.py): T- and D-iteration against geometry, counts and the presets' generator."""

import json
import math

import numpy as np
import pytest
from scipy.optimize import linear_sum_assignment

from structures import compose as C
from structures import formats, presets, statics
from structures.model import Structure, StructureError


def _bar(length=2.0, direction=(1.0, 0.0, 0.0), **kw):
    """One bar from the origin along ``direction``, ``length`` m, 1 kg."""
    d = np.asarray(direction, dtype=float)
    d = d / np.linalg.norm(d)
    return Structure.build(np.column_stack([np.zeros(3), length * d]), [(0, 1)], **kw)


def _matching(a: Structure, b: Structure) -> np.ndarray:
    """perm with a.N[:, i] == b.N[:, perm[i]] (optimal assignment on distances); asserts every pair coincides."""
    D = np.linalg.norm(a.N[:, :, None] - b.N[:, None, :], axis=0)
    rows, cols = linear_sum_assignment(D)
    assert D[rows, cols].max() < 1e-9, f"node sets differ by {D[rows, cols].max():.3g} m"
    perm = np.empty(a.n, dtype=int)
    perm[rows] = cols
    return perm


def _pairs(members, perm=None) -> set:
    m = members if perm is None else perm[members]
    return {frozenset(map(int, p)) for p in m}


def _assert_same_structure(a: Structure, b: Structure) -> np.ndarray:
    """Same counts, nodes up to numbering, connectivity and pins under that matching; returns the matching."""
    assert (a.n, a.beta, a.alpha, a.class_k, len(a.pinned)) == (b.n, b.beta, b.alpha, b.class_k, len(b.pinned))
    perm = _matching(a, b)
    assert _pairs(a.bars, perm) == _pairs(b.bars)
    assert _pairs(a.strings, perm) == _pairs(b.strings)
    assert {int(perm[p]) for p in a.pinned} == set(b.pinned)
    return perm


def _assert_same_prestress(a: Structure, b: Structure, perm: np.ndarray) -> None:
    """The least-norm self-stress (Eq. 3.2 program) is unique: the force densities agree string by string."""
    key = {frozenset(map(int, p)): j for j, p in enumerate(b.strings)}
    order = [key[frozenset(map(int, p))] for p in perm[a.strings]]
    np.testing.assert_allclose(statics.force_densities(a), statics.force_densities(b)[order], rtol=1e-6, atol=1e-6)


# ---------------------------------------------------------------------------------------- the generator
@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("k", [1, 2, 3])
def test_recipe_t_k_then_d_is_the_tkd1_generator(k, dim):
    s = C.build_recipe(C.tkd1_recipe(k, dim))
    g = presets.build("tkd1", {"k": k, "dim": dim})
    counts = presets.tkd1_counts(k, dim)  # the closed-form counts (thesis Sec. 4.1)
    assert (s.n, s.beta, s.alpha, s.class_k) == (counts["nodes"], counts["bars"], counts["strings"], counts["class"])
    perm = _assert_same_structure(s, g)
    assert statics.equilibrium_residual(s) < 1e-8
    assert s.meta["prestress"]["all_taut"]
    _assert_same_prestress(s, g, perm)
    np.testing.assert_allclose(np.sort(s.bar_lengths), np.sort(g.bar_lengths), atol=1e-12)


@pytest.mark.parametrize("deployed", [False, True])
def test_arm_recipe_is_the_t2d1_arm(deployed):
    s = C.build_recipe(C.arm_recipe(deployed))
    g = presets.build("t2d1-arm", {"deployed": deployed})
    assert (s.n, s.beta, s.alpha, len(s.pinned)) == (29, 36, 46, 4)  # Sec. 4.3
    _assert_same_prestress(s, g, _assert_same_structure(s, g))
    assert statics.equilibrium_residual(s) < 1e-8


def test_a_wrong_shared_node_is_caught_by_the_matching():
    """The equivalence check itself fails on a structure that differs in one string's end."""
    s = C.build_recipe(C.tkd1_recipe(1, 2))
    g = presets.build("tkd1", {"k": 1, "dim": 2})
    strings = s.strings.copy()
    strings[0, 1] = next(q for q in range(s.n) if {q, strings[0, 0]} not in [set(p) for p in s.strings.tolist()]
                         and q != strings[0, 0] and {q, strings[0, 0]} not in [set(p) for p in s.bars.tolist()])
    with pytest.raises(AssertionError):
        _assert_same_structure(s.replace(strings=strings), g)


# ---------------------------------------------------------------------------------------- geometry
@pytest.mark.parametrize("alpha", [30.0, 60.0])
def test_t_iteration_2d_geometry(alpha):
    s = C.t_iterate(_bar(2.0), [0], alpha_T=alpha)
    v = math.tan(math.radians(alpha))  # half-span 1 m times tan(alpha_T)
    np.testing.assert_allclose(s.N[:, 2:], [[1, 1, 1], [0, v, -v], [0, 0, 0]], atol=1e-12)  # centre, up, down
    assert _pairs(s.bars) == _pairs([(0, 2), (2, 1), (2, 3), (2, 4)])
    assert _pairs(s.strings) == _pairs([(0, 3), (0, 4), (3, 1), (4, 1)])  # four strings, bar ends to tips
    np.testing.assert_allclose(s.bar_lengths, [1, 1, v, v], atol=1e-12)
    assert s.class_k == 4 and statics.equilibrium_residual(s) < 1e-8


@pytest.mark.parametrize("alpha", [20.0, 50.0])
def test_d_iteration_2d_geometry(alpha):
    s = C.d_iterate(_bar(2.0), [0], alpha_D=alpha)
    r = math.tan(math.radians(alpha))
    np.testing.assert_allclose(s.N[:, 2:], [[1, 1], [r, -r], [0, 0]], atol=1e-12)
    assert _pairs(s.bars) == _pairs([(0, 2), (0, 3), (2, 1), (3, 1)])
    assert _pairs(s.strings) == _pairs([(0, 1), (2, 3)])  # the axial string and the middle string
    b = s.N[:, s.bars[:, 1]] - s.N[:, s.bars[:, 0]]
    angle = np.degrees(np.arccos(np.abs(b[0]) / np.linalg.norm(b, axis=0)))
    np.testing.assert_allclose(angle, alpha, atol=1e-9)  # every D-bar bar at alpha_D to the old bar
    assert statics.equilibrium_residual(s) < 1e-8


@pytest.mark.parametrize("direction", [(1, 0, 0), (1, 2, 2), (0, 1, 0), (0, 0, -1)])
def test_t_and_d_iteration_3d_rings_are_symmetric_about_any_bar(direction):
    bar = _bar(3.0, direction)
    d = bar.N[:, 1] / 3.0
    t = C.t_iterate(bar, [0], alpha_T=40.0, dim=3)
    v = 1.5 * math.tan(math.radians(40.0))
    c, tips = t.N[:, 2], t.N[:, 3:6]
    np.testing.assert_allclose(c, 1.5 * d, atol=1e-12)
    rel = tips - c[:, None]
    np.testing.assert_allclose(np.linalg.norm(rel, axis=0), v, atol=1e-12)
    np.testing.assert_allclose(d @ rel, 0.0, atol=1e-12)  # perpendicular to the bar
    np.testing.assert_allclose(rel.sum(axis=1), 0.0, atol=1e-12)  # 120 deg apart
    assert len(t.strings) == 9 and _pairs(t.strings[6:]) == _pairs([(3, 4), (4, 5), (5, 3)])  # tip triangle
    np.testing.assert_allclose(t.string_lengths[6:], v * math.sqrt(3), atol=1e-12)
    D = C.d_iterate(bar, [0], alpha_D=35.0, dim=3)
    mids = D.N[:, 2:5] - 1.5 * d[:, None]
    np.testing.assert_allclose(np.linalg.norm(mids, axis=0), 1.5 * math.tan(math.radians(35.0)), atol=1e-12)
    np.testing.assert_allclose(d @ mids, 0.0, atol=1e-12)
    np.testing.assert_allclose(mids.sum(axis=1), 0.0, atol=1e-12)
    assert (D.beta, D.alpha) == (6, 4)
    for s in (t, D):
        assert statics.equilibrium_residual(s) < 1e-8


def test_3d_phase_follows_the_presets_angle_convention():
    t = C.t_iterate(_bar(2.0), [0], dim=3, vertical=1.0)  # default phase 150 deg: tips at 150, 270, 30
    ang = np.degrees(np.arctan2(t.N[2, 3:6], t.N[1, 3:6])) % 360
    np.testing.assert_allclose(ang, [150.0, 270.0, 30.0], atol=1e-9)


# ---------------------------------------------------------------------------------------- numbering and rules
def test_numbering_rule_keeps_old_indices_and_appends():
    base = presets.build("dbar")  # 4 bars, 4 nodes, 2 strings
    s = C.t_iterate(base, [2, 0], alpha_T=30.0, prestress=False)
    old = base.bars
    np.testing.assert_array_equal(s.bars[[1, 3]], old[[1, 3]])  # unselected bars keep index and nodes
    np.testing.assert_array_equal(s.N[:, :4], base.N)
    # bar 0 first (ascending): centre node 4, tips 5, 6; then bar 2: centre 7, tips 8, 9
    assert tuple(s.bars[0]) == (old[0][0], 4) and tuple(s.bars[2]) == (old[2][0], 7)
    assert [tuple(b) for b in s.bars[4:]] == [(4, old[0][1]), (4, 5), (4, 6), (7, old[2][1]), (7, 8), (7, 9)]
    np.testing.assert_array_equal(s.strings[:2], base.strings)
    assert s.labels[4:] == ("n5", "n6", "n7", "n8", "n9", "n10")


def test_mass_radius_and_string_rules():
    base = _bar(2.0, bar_mass=3.0, bar_radius=0.01)
    by_length = C.t_iterate(base, [0], alpha_T=30.0)
    v = math.tan(math.radians(30.0))
    np.testing.assert_allclose(by_length.bar_mass, [1.5, 1.5, 1.5 * v, 1.5 * v])  # 1.5 kg/m times length
    np.testing.assert_allclose(by_length.bar_radius, 0.01)
    np.testing.assert_allclose(by_length.stiffness, 100.0)  # no strings before: the project default
    inherit = C.t_iterate(base, [0], alpha_T=30.0, mass="inherit", stiffness=250.0, damping=2.0)
    np.testing.assert_allclose(inherit.bar_mass, 3.0)
    np.testing.assert_allclose(inherit.stiffness, 250.0)
    np.testing.assert_allclose(inherit.damping, 2.0)
    mean = C.d_iterate(inherit, [1])  # inherits the structure's mean string stiffness
    np.testing.assert_allclose(mean.stiffness[4:], 250.0)
    d = C.d_iterate(base, [0], alpha_D=60.0)
    np.testing.assert_allclose(d.bar_mass, 3.0 / 2.0 * (1.0 / math.cos(math.radians(60.0))))


def test_pinned_end_stays_put_and_pinned():
    arm = presets.build("t2d1-arm")
    bar = next(i for i, (a, b) in enumerate(arm.bars) if 0 in (a, b))  # a bar at the pinned n1
    s = C.d_iterate(arm, [bar], alpha_D=45.0, dim=3)
    assert s.pinned == arm.pinned
    np.testing.assert_array_equal(s.N[:, :arm.n], arm.N)
    assert statics.equilibrium_residual(s) < 1e-8


def test_mixed_t_and_d_on_chosen_members():
    """T on a bar, then T on one half and D on the other: counts by hand, equilibrium, prestress taut."""
    r = C.Recipe({"structure": formats.structure_to_dict(_bar(4.0))},
                 (C.Step("T", [0], {"alpha_T": 45.0}), C.Step("T", [0], {"alpha_T": 30.0}),
                  C.Step("D", [1], {"alpha_D": 30.0})))
    s = C.build_recipe(r)
    # nodes 2 + T(3) + T(3) + D(2); bars 1 + 3 + 3 + 3; strings 4 + 4 + 2
    assert (s.n, s.beta, s.alpha) == (10, 10, 10)
    assert statics.equilibrium_residual(s) < 1e-8


# ---------------------------------------------------------------------------------------- recipes
def test_recipe_round_trips_through_the_structure_file(tmp_path):
    s = C.build_recipe(C.tkd1_recipe(2, 3))
    path = tmp_path / "design.json"
    formats.save_structure(s, path)
    back = formats.load_structure(path)
    assert back.meta["recipe"] == json.loads(json.dumps(s.meta["recipe"]))
    again = C.build_recipe(C.Recipe.from_dict(back.meta["recipe"]))
    np.testing.assert_allclose(again.N, s.N, atol=0)
    np.testing.assert_array_equal(again.bars, s.bars)
    np.testing.assert_allclose(again.rest_length, s.rest_length, rtol=1e-9)


def test_editing_a_step_in_the_middle_rebuilds():
    r = C.tkd1_recipe(2, 2)
    edited = r.replace_step(1, C.Step("T", {"step": 0, "role": "horizontal"}, {"alpha_T": 20.0, "dim": 2}))
    s = C.build_recipe(edited)
    g = presets.build("tkd1", {"k": 2, "dim": 2, "alpha_T": [45.0, 20.0]})
    _assert_same_structure(s, g)
    assert s.meta["recipe"]["steps"][1]["params"]["alpha_T"] == 20.0


def test_a_step_whose_bars_are_gone_is_refused():
    r = C.Recipe({"structure": formats.structure_to_dict(_bar())},
                 (C.Step("T", [0]), C.Step("D", [3])))
    assert C.build_recipe(r).beta == 4 + 3
    with pytest.raises(StructureError, match=r"recipe\.steps\[0\] \(D\): bars\[0\] = 3 is out of range .*b1\.\.b1"):
        C.build_recipe(r.remove_step(0))
    sel = C.tkd1_recipe(1, 2).remove_step(0)  # the D step named the T step's horizontals
    with pytest.raises(StructureError, match=r"recipe\.steps\[0\] \(D\)\.bars: selector"):
        C.build_recipe(sel)
    with pytest.raises(StructureError, match=r"recipe: step 5 does not exist"):
        r.remove_step(5)


# ---------------------------------------------------------------------------------------- bad input
@pytest.mark.parametrize("kwargs, message", [
    ({"bars": [5]}, r"t_iterate: bars\[0\] = 5 is out of range \(the structure has 1 bars: indices 0\.\.0, b1\.\.b1\)"),
    ({"bars": []}, r"t_iterate: bars must be a non-empty list"),
    ({"bars": [0, 0]}, r"t_iterate: bars\[1\] = 0 \(b1\) is chosen twice"),
    ({"bars": [0.5]}, r"t_iterate: bars\[0\] must be a bar index"),
    ({"bars": [0], "alpha_T": 90.0}, r"t_iterate: alpha_T must be in \(0, 90\) deg \(open\), got 90\.0"),
    ({"bars": [0], "alpha_T": 0.0}, r"alpha_T must be in \(0, 90\)"),
    ({"bars": [0], "alpha_T": float("nan")}, r"alpha_T must be in \(0, 90\)"),
    ({"bars": [0], "vertical": -1.0}, r"t_iterate: vertical must be a positive number of m, got -1\.0"),
    ({"bars": [0], "mass": "volume"}, r"t_iterate: mass must be one of length, inherit"),
    ({"bars": [0], "dim": 4}, r"t_iterate: dim must be 2 or 3"),
])
def test_bad_t_input_is_one_line(kwargs, message):
    with pytest.raises(StructureError, match=message) as exc:
        C.t_iterate(_bar(), **kwargs)
    assert "\n" not in str(exc.value)


def test_bad_d_input_and_grounded_bars():
    with pytest.raises(StructureError, match=r"d_iterate: alpha_D must be in \(0, 90\) deg \(open\), got -5"):
        C.d_iterate(_bar(), [0], alpha_D=-5)
    with pytest.raises(StructureError, match=r"d_iterate: dim=2 needs a planar structure"):
        C.d_iterate(_bar(direction=(0, 1, 1)), [0], dim=2)
    arm = presets.build("t2d1-arm")
    base_bar = next(i for i, (a, b) in enumerate(arm.bars) if {a, b} <= set(arm.pinned))
    with pytest.raises(StructureError, match=rf"d_iterate: bars\[0\] = {base_bar} \(b{base_bar + 1}\) has both ends "
                                             r"pinned"):
        C.d_iterate(arm, [base_bar])
    with pytest.raises(StructureError, match=r"recipe\.steps\[0\] \(T\): unknown parameter 'alpha_D'"):
        C.build_recipe(C.Recipe({"structure": formats.structure_to_dict(_bar())}, (C.Step("T", [0], {"alpha_D": 3}),)))
    with pytest.raises(StructureError, match=r"recipe\.steps\[0\]\.op: must be one of T, D, S"):
        C.Recipe.from_dict({"base": {"preset": "tbar"}, "steps": [{"op": "X", "bars": [0]}]})


def test_exponential_recipes_are_refused_before_they_are_built():
    """T on every bar, again and again, grows the members ~4x a step: refused at the limit, naming the step."""
    from structures import limits

    r = C.Recipe({"structure": formats.structure_to_dict(_bar())}, tuple(C.Step("T", "all") for _ in range(8)))
    with pytest.raises(StructureError, match=r"recipe\.steps\[\d\] \(T\): the result would have [\d,]+ members "
                                             r"\(bars \+ strings\); the limit is 2,000") as exc:
        C.build_recipe(r)
    assert limits.MAX_COMPOSED_MEMBERS == 2000 and "\n" not in str(exc.value)
    many = {"base": r.base, "steps": [{"op": "T", "bars": [0]}] * (limits.MAX_RECIPE_STEPS + 1)}
    with pytest.raises(StructureError, match=r"recipe\.steps: 257 steps; the limit is 256"):
        C.build_recipe(many)


def test_iterating_part_of_a_preset_base():
    """A preset as the base: D on one radial bar of the 3D T-bar; the result no longer claims the preset."""
    r = C.Recipe({"preset": "tbar", "params": {"dim": 3}}, (C.Step("D", [2], {"alpha_D": 30.0}),))
    s = C.build_recipe(r)
    base = presets.build("tbar", {"dim": 3})
    assert (s.n, s.beta, s.alpha) == (base.n + 3, base.beta + 5, base.alpha + 4)
    assert "preset" not in s.meta and s.meta["recipe"]["base"]["preset"] == "tbar"
    assert statics.equilibrium_residual(s) < 1e-8
    with pytest.raises(StructureError, match=r"deployment model needs"):
        presets.deployment_basis(C.t_iterate(presets.build("tkd1"), [0]))
    with pytest.raises(StructureError, match=r"preset: unknown preset 'nope'"):
        C.build_recipe({"base": {"preset": "nope"}})
    with pytest.raises(StructureError, match=r"recipe\.base\.structure: "):
        C.build_recipe({"base": {"structure": {"format": "tensegrity-structure/1", "nodes": "x"}}})


# ---------------------------------------------------------------------------------------- renumbering
def test_node_permutation_finds_a_hand_made_renumbering():
    s = presets.build("tkd1", {"k": 1, "dim": 3})
    order = np.array([3, 0, 7, 1, 5, 2, 11, 9, 4, 6, 8, 10])  # new node j is old node order[j]
    assert sorted(order) == list(range(s.n))  # T1D1 in 3D: 12 nodes
    inverse = np.empty(s.n, dtype=int)
    inverse[order] = np.arange(s.n)  # old node i is new node inverse[i]
    shuffled = Structure.build(s.N[:, order], inverse[s.bars], inverse[s.strings])
    np.testing.assert_array_equal(C.node_permutation(s, shuffled), inverse)
    np.testing.assert_array_equal(C.node_permutation(s, s), np.arange(s.n))


def test_node_permutation_refuses_node_sets_that_differ():
    s = presets.build("tkd1", {"k": 1, "dim": 2})
    N = np.array(s.N)
    N[1, 3] += 1e-6  # one node 1 um off: more than the 1e-9 m tolerance
    with pytest.raises(StructureError, match=r"node_permutation: node n4 at .* has no node of the other structure "
                                             r"within 1e-09 m \(nearest 1e-06 m\)"):
        C.node_permutation(s, s.with_nodes(N))
    assert C.node_permutation(s, s.with_nodes(N), atol=1e-5)[3] == 3  # within a looser tolerance it matches
    with pytest.raises(StructureError, match=rf"node_permutation: the structures have {s.n} and 2 nodes"):
        C.node_permutation(s, _bar())
    twins = Structure.build(np.array([[0.0, 1e-12, 1.0], [0, 0, 0], [0, 0, 0]]), [(0, 2), (1, 2)])
    with pytest.raises(StructureError, match=r"within 1e-09 m of one another: the matching by position is ambiguous"):
        C.node_permutation(twins, twins)


@pytest.mark.parametrize("name, params", [
    ("tkd1", {"k": 2, "dim": 3}),
    ("tkd1", {"k": 3, "dim": 2, "alpha_T": [40.0, 45.0, 50.0], "stiffness": 250.0, "bar_mass": 2.0}),
    ("tkd1", {"k": 2, "dim": 3, "radial_length": [0.9, 0.4], "tip_phase_deg": 30.0}),
    ("t2d1-arm", {"deployed": True, "gamma_min": 2.0, "damping": 0.5}),
])
def test_preset_recipe_builds_the_preset_up_to_numbering(name, params):
    g = presets.build(name, params)
    s = C.build_recipe(C.preset_recipe(name, params))
    perm = _assert_same_structure(g, s)
    np.testing.assert_array_equal(C.node_permutation(g, s), perm)  # the library's matching is the optimal one
    _assert_same_prestress(g, s, perm)
    for field in ("stiffness", "damping", "bar_mass", "bar_radius"):
        np.testing.assert_allclose(np.sort(getattr(s, field)), np.sort(getattr(g, field)), err_msg=field)


def test_preset_recipe_refuses_presets_without_one():
    with pytest.raises(StructureError, match=r"preset_recipe: preset 'dbar' has no recipe \(those that do: tkd1, "
                                             r"t2d1-arm\)"):
        C.preset_recipe("dbar", {})
