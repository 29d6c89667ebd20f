"""The Compose panel's pure helpers (no server): step texts with 1-based labels, a recipe started on a design
without one, a stale recipe (the design edited by hand since) replaced by the design as it is."""

from __future__ import annotations

import math

import numpy as np
import pytest

from structures import compose, presets
from structures.model import StructureError
from studio.panels import compose as panel


def test_step_text_uses_thesis_labels():
    assert panel.step_text(0, compose.Step("T", [0], {"alpha_T": 45.0, "dim": 2})) == "1. T on b1 (alpha_T 45)"
    assert panel.step_text(2, compose.Step("D", [2, 4], {"alpha_D": 30.0})) == "3. D on b3, b5 (alpha_D 30)"
    assert panel.step_text(1, compose.Step("T", {"step": 0, "role": "horizontal"}, {"vertical": 1.0})) == \
        "2. T on the horizontal bars of step 1 (vertical 1)"
    assert panel.step_text(3, compose.Step("S", [], {"pairs": [[2, 10]]})) == "4. strings n3-n11"


def test_iterate_starts_a_recipe_whose_removal_gives_back_the_base():
    s = presets.build("tbar", {"dim": 2})
    assert panel.recipe_of(s) is None
    out = panel.iterate(s, panel.iteration_step("T", [0], 30.0, 0.0, 2))
    # Fig. 4.1 in 2D: one bar -> centre + 2 tips (3 nodes), 2 halves + 2 radial bars (3 more), 4 strings
    assert (out.n, out.beta, out.alpha) == (s.n + 3, s.beta + 3, s.alpha + 4)
    a, b = s.N[:, s.bars[0, 0]], s.N[:, s.bars[0, 1]]
    c = (a + b) / 2
    v = 0.5 * np.linalg.norm(b - a) * math.tan(math.radians(30.0))
    assert np.allclose(out.N[:, s.n], c)
    assert np.allclose(np.linalg.norm(out.N[:, s.n + 1:s.n + 3] - c[:, None], axis=0), v)
    r = panel.recipe_of(out)
    assert r is not None and len(r.steps) == 1 and r.steps[0].bars == [0]
    back = compose.build_recipe(r.remove_step(0))
    assert np.allclose(back.N, s.N) and np.array_equal(back.bars, s.bars) and np.array_equal(back.strings, s.strings)


def test_a_recipe_edited_by_hand_is_restarted_from_the_design_as_it_is():
    s = panel.iterate(presets.build("tbar", {"dim": 2}), panel.iteration_step("T", [0], 30.0, 0.0, 2))
    N = np.array(s.N)
    N[0, 0] -= 0.25  # a node moved in the Edit panel: the old recipe no longer rebuilds this design
    moved = s.with_nodes(N)
    assert "recipe" in moved.meta
    r = panel.recipe_for(moved)
    assert r.steps == ()
    assert "recipe" not in r.base["structure"].get("meta", {})  # no recipe nested in the base
    assert panel.live_recipe(moved) is None  # Remove step refuses it: a rebuild would lose the move
    assert len(panel.recipe_for(s).steps) == 1  # an untouched design keeps its recipe


def test_library_messages_name_steps_one_based():
    msg = "recipe.steps[0] (T): bars[0] = 4 is out of range (the structure has 2 bars: indices 0..1, b1..b2)"
    assert panel.one_based(msg) == "step 1 (T): bars[0] = 4 is out of range (the structure has 2 bars: indices " \
                                   "0..1, b1..b2)"  # a field path (bars[0]) stays 0-based, as files write it
    # rebuilt without step 1 (0-based 0): the failing steps[0] is the list's step 2
    assert panel.one_based(msg, removed=0).startswith("step 2 (T): bars[0] = 4 is out of range")
    assert panel.one_based("recipe.steps[2] (D).bars: selector {'step': 1, 'role': 'dbar'} must name an earlier "
                           "step (0..1) and a role") == \
        "step 3 (D).bars: selector {'step': 1, 'role': 'dbar'} must name an earlier step (1..2) and a role"
    assert panel.one_based("recipe.steps[1] (D).bars: step 0 created no bars of role 'dbar' (its roles: none)") == \
        "step 2 (D).bars: step 1 created no bars of role 'dbar' (its roles: none)"
    assert panel.one_based("recipe: step 5 does not exist (the recipe has 3 steps: 0..2)") == \
        "recipe: step 6 does not exist (the recipe has 3 steps: 1..3)"
    # the real library message, end to end
    r = compose.Recipe({"preset": "tbar", "params": {"dim": 2}}, (compose.Step("T", [0]), compose.Step("T", [4])))
    with pytest.raises(StructureError) as exc:
        compose.build_recipe(r.remove_step(0))
    shown = panel.one_based(str(exc.value), removed=0)
    assert shown.startswith("step 2 (T): bars[0] = 4 is out of range") and "recipe.steps" not in shown


def test_step_fields_and_the_edited_step():
    t = compose.Step("T", {"step": 0, "role": "horizontal"}, {"alpha_T": 30.0, "dim": 3, "phase_deg": 10.0})
    assert panel.step_fields(t) == {"alpha_T": 30.0, "vertical": 0.0}
    assert panel.step_fields(compose.Step("T", [0], {"vertical": 1.5})) == {"alpha_T": 45.0, "vertical": 1.5}
    assert panel.step_fields(compose.Step("D", [1], {})) == {"alpha_D": 30.0}  # compose's default
    assert panel.step_fields(compose.Step("S", [], {"pairs": [[0, 1]]})) is None
    e = panel.edited_step(t, 20.0, 0.0, 99.0)
    assert e.bars == t.bars and e.params == {"alpha_T": 20.0, "dim": 3, "phase_deg": 10.0}
    assert panel.edited_step(t, 20.0, 0.7, 99.0).params == {"vertical": 0.7, "dim": 3, "phase_deg": 10.0}
    assert panel.edited_step(compose.Step("D", [1], {"alpha_D": 30.0}), 1.0, 1.0, 40.0).params == {"alpha_D": 40.0}
    with pytest.raises(StructureError, match="no parameters to edit"):
        panel.edited_step(compose.Step("S", [], {"pairs": [[0, 1]]}), 1.0, 0.0, 1.0)


def test_an_unedited_preset_is_the_recipe_base_and_an_edited_one_is_not():
    s = presets.build("tkd1", {"k": 2, "dim": 3})
    assert panel.preset_base(s) == {"preset": "tkd1", "params": s.meta["params"]}
    out = panel.iterate(s, panel.iteration_step("D", [0], 20.0, 0.0, 3))
    assert out.meta["recipe"]["base"] == {"preset": "tkd1", "params": s.meta["params"]}  # compact, no dump
    assert panel.live_recipe(out) is not None and "preset" in panel.recipe_markdown(panel.recipe_of(out))
    stiffer = s.replace(stiffness=s.stiffness * 2)  # a hand edit the preset does not rebuild
    assert "preset" in stiffer.meta and panel.preset_base(stiffer) is None
    assert "structure" in panel.recipe_for(stiffer).base
    # a stiffness edit after an iteration: the recipe no longer describes the design (a rebuild would lose it)
    assert panel.live_recipe(out.replace(stiffness=out.stiffness * 2)) is None


def test_expand_preset_renumbers_and_refuses_what_it_cannot():
    s = presets.build("tkd1", {"k": 2, "dim": 2})
    new, perm = panel.expand_preset(s)
    assert len(new.meta["recipe"]["steps"]) == 3  # T, T, D
    np.testing.assert_allclose(new.N[:, perm], s.N, atol=1e-9)  # old node i sits where new node perm[i] does
    assert not np.array_equal(perm, np.arange(s.n))  # the numbering differs, so the objectives must follow
    assert "numbering: the recipe's" in panel.recipe_markdown(panel.recipe_of(new))
    with pytest.raises(StructureError, match=r"expand preset: only the tkd1 and t2d1-arm presets expand into steps; "
                                             r"this design is preset 'dbar'"):
        panel.expand_preset(presets.build("dbar"))
    N = np.array(s.N)
    N[1, 3] += 0.1
    with pytest.raises(StructureError, match=r"expand preset: the design was edited after preset tkd1 built it"):
        panel.expand_preset(s.with_nodes(N))
    arm = {"objectives": [{"kind": "position", "nodes": "free", "axes": "x",
                           "trajectory": {"type": "deployment", "x1": 7.0, "duration": 3.0}}]}
    assert panel.deployment_objective(arm) == 0 and panel.deployment_objective(None) is None


def test_renumbering_moves_the_objectives_nodes_and_the_initial_state():
    from studio.session import renumber_nodes

    perm = np.array([2, 0, 1])  # old node 0 -> new 2, 1 -> 0, 2 -> 1
    control = {"objectives": [{"kind": "position", "nodes": [0, 2], "axes": "x", "target": [[1.0], [2.0]]},
                               {"kind": "position", "nodes": "free", "axes": "y"}]}
    N0 = np.array([[0.0, 1.0, 2.0], [0.0, 0.0, 0.0], [5.0, 6.0, 7.0]])
    c, run = renumber_nodes(control, {"duration": 1.0, "initial_nodes": N0}, perm)
    assert c["objectives"][0]["nodes"] == [2, 1] and c["objectives"][0]["target"] == [[1.0], [2.0]]
    assert c["objectives"][1]["nodes"] == "free" and control["objectives"][0]["nodes"] == [0, 2]  # a copy
    np.testing.assert_array_equal(run["initial_nodes"], [[1.0, 2.0, 0.0], [0, 0, 0], [6.0, 7.0, 5.0]])
    with pytest.raises(StructureError, match=r"control\.gamma_ref: a per-string list cannot follow"):
        renumber_nodes({"objectives": [], "gamma_ref": [1.0, 2.0]}, {}, perm)


def test_the_ghost_is_only_what_the_iteration_makes():
    s = presets.build("tkd1", {"k": 1, "dim": 3})
    out = panel.iterate(s, panel.iteration_step("D", [2], 30.0, 0.0, 3))
    bars, strings = panel.ghost_segments(out, s)
    # Sec. 4.2's 3D D-bar in place of b3: 6 bars (one of them keeps index 2), the axial string + the triangle
    assert bars.shape == (6, 2, 3) and strings.shape == (4, 2, 3)
    # the first new string is the axial one, between the old bar's ends
    np.testing.assert_allclose(np.sort(strings[0], axis=0), np.sort(s.N[:, s.bars[2]].T, axis=0), atol=1e-6)
    full_bars, full_strings = panel.ghost_segments(out)
    assert (len(full_bars), len(full_strings)) == (out.beta, out.alpha)


def test_the_preview_says_what_it_adds_and_warns_when_new_nodes_land_on_others():
    s = presets.build("tbar", {"dim": 2})
    assert s.N[:, s.bars[0]].T.tolist() == [[-1.0, 0.0, 0.0], [1.0, 0.0, 0.0]]  # b1 along x, half-length 1
    # alpha_T 45 deg: the tips at (l/2) tan 45 = 1 m from b1's middle, i.e. at (0, +-1): the ends of b2
    top = int(np.flatnonzero(np.all(np.isclose(s.N.T, [0.0, 1.0, 0.0]), axis=1))[0])
    bottom = int(np.flatnonzero(np.all(np.isclose(s.N.T, [0.0, -1.0, 0.0]), axis=1))[0])
    at45 = panel.iterate(s, panel.iteration_step("T", [0], 45.0, 0.0, 2))
    assert sorted(panel.coincident_nodes(at45, s.n)) == sorted([(5, top), (6, bottom)])
    text = panel.preview_text(s, at45, "T-iterate b1")
    assert text.startswith("preview: T-iterate b1 adds 3 nodes, 3 bars, 4 strings (the new members in magenta)")
    assert f"n6 on n{top + 1}" in text and f"n7 on n{bottom + 1}" in text and "warning" in text
    # alpha_T 30 deg: the tips at tan 30 = 0.577 m, on no other node: no warning
    at30 = panel.iterate(s, panel.iteration_step("T", [0], 30.0, 0.0, 2))
    assert panel.coincident_nodes(at30, s.n) == []
    assert "warning" not in panel.preview_text(s, at30, "T-iterate b1")
