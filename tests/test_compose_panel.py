"""The Compose panel's pure helpers (no server): step texts with 1-based labels, a recipe started on a design
without one, a stale recipe (the design edited by hand since) replaced by the design as it is."""

from __future__ import annotations

import math

import numpy as np

from structures import compose, presets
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
