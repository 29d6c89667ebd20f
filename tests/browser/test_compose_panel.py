"""The Compose panel in real headless Chromium: preview a T-iteration of a selected bar as a ghost (the
design untouched), apply it as one undoable edit, read the recipe it started, remove the step; and the
refusals a user meets (nothing selected, nothing previewed)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.optimize import linear_sum_assignment

from studio.panels.compose import PREVIEW

from .conftest import close_notifications, wait_until

pytestmark = [pytest.mark.browser,
              pytest.mark.filterwarnings("ignore:Queued a .* on a closed connection:UserWarning")]

GHOST_BARS, GHOST_STRINGS = f"{PREVIEW}/bars", f"{PREVIEW}/strings"


def _tbar_2d(tab):
    tab.choose("Preset", "T-bar 2D (Sec. 2.8)")
    wait_until(lambda: tab.session.structure.n == 4, what="the 2D T-bar")
    wait_until(lambda: tab.node_positions().shape[0] == 4, what="the page to show it")
    return tab.session.structure


def _listed(tab, text: str) -> int:
    """How many items of the recipe's numbered list read ``text`` (the number is the list's marker)."""
    return tab.page.locator("li").get_by_text(text, exact=True).count()


def _set_number(tab, label: str, value: float) -> None:
    box = tab.page.get_by_label(label, exact=True)
    box.fill(f"{value:g}")
    box.press("Enter")


def test_preview_apply_undo_and_remove_the_step(open_tab):
    tab = open_tab()
    session = tab.session
    s0 = _tbar_2d(tab)
    session.click_bar(0)
    _set_number(tab, "T angle alpha_T (deg)", 30.0)
    history = len(session.history)
    # Preview T: a ghost of the iterated structure; the design is untouched
    tab.button("Preview T").click()
    wait_until(lambda: tab.mounted(GHOST_BARS) and tab.mounted(GHOST_STRINGS), what="the preview ghost")
    # the ghost is what the iteration makes (Fig. 4.1 in 2D): the bar's 2 halves + 2 radial bars, 4 strings
    # tying the tips; the design's other members are not drawn again under it
    ghost = tab.array(GHOST_BARS, "points", 3).reshape(-1, 2, 3)
    assert len(ghost) == 4 and len(tab.array(GHOST_STRINGS, "points", 3)) == 2 * 4
    ends = s0.N[:, s0.bars[0]].T
    assert np.allclose(np.sort(ghost[:2].reshape(-1, 3), axis=0),
                       np.sort(np.vstack([ends, [ends.mean(axis=0)] * 2]), axis=0), atol=1e-6)  # the halves
    assert session.structure is s0 and len(session.history) == history
    assert tab.node_positions().shape[0] == s0.n
    # Apply: the design is the iteration, one edit; the ghost goes
    tab.button("Apply").click()
    wait_until(lambda: session.structure.n == s0.n + 3, what="the applied T-iteration")
    s1 = session.structure
    assert (s1.beta, s1.alpha) == (s0.beta + 3, s0.alpha + 4) and len(session.history) == history + 1
    a, b = s0.N[:, s0.bars[0, 0]], s0.N[:, s0.bars[0, 1]]
    c = (a + b) / 2  # the new joint at the bar's middle, the tips at (l/2) tan(alpha_T) from it (the field's 30)
    assert np.allclose(s1.N[:, s0.n], c)
    assert np.allclose(np.linalg.norm(s1.N[:, s0.n + 1:] - c[:, None], axis=0),
                       0.5 * np.linalg.norm(b - a) * math.tan(math.radians(30.0)))
    wait_until(lambda: not tab.mounted(GHOST_BARS), what="the ghost to go")
    wait_until(lambda: tab.node_positions().shape[0] == s1.n, what="the page to show the new design")
    # the recipe it started: one step, in 1-based labels, on the preset itself (compact and replayable, not a
    # dump of its structure)
    assert s1.meta["recipe"]["base"] == {"preset": "tbar", "params": s0.meta["params"]}
    wait_until(lambda: _listed(tab, "T on b1 (alpha_T 30)") == 1, what="the recipe list")
    assert tab.page.get_by_text("base: preset tbar", exact=False).count() == 1
    # undo restores the design, redo brings the iteration back
    session.undo()
    wait_until(lambda: session.structure is s0, what="undo")
    wait_until(lambda: _listed(tab, "T on b1 (alpha_T 30)") == 0, what="the list to follow")
    session.redo()
    wait_until(lambda: session.structure is s1, what="redo")
    # Remove step 1: rebuilt from the base, the 2D T-bar again (one more undoable edit)
    wait_until(lambda: _listed(tab, "T on b1 (alpha_T 30)") == 1, what="the recipe list")
    tab.choose("Recipe step", "1")
    tab.button("Remove step").click()
    wait_until(lambda: session.structure.n == s0.n, what="the step removed")
    s2 = session.structure
    assert np.allclose(s2.N, s0.N) and np.array_equal(s2.bars, s0.bars) and np.array_equal(s2.strings, s0.strings)
    assert s2.meta["recipe"]["steps"] == []
    wait_until(lambda: tab.page.get_by_text("recipe: the base alone (no steps)").count() == 1,
               what="the empty recipe shown")
    session.undo()
    wait_until(lambda: session.structure is s1, what="undo of the removal")


def test_the_preview_says_what_it_adds_and_warns_of_nodes_on_nodes(open_tab):
    tab = open_tab()
    session = tab.session
    _tbar_2d(tab)
    session.click_bar(0)
    # alpha_T 45 deg (the default) on the 2D T-bar's b1: the tips fall on b2's ends, the ghost hides in the design
    tab.button("Preview T").click()
    wait_until(lambda: tab.mounted(GHOST_BARS), what="the preview")
    added = "preview: T-iterate b1 adds 3 nodes, 3 bars, 4 strings"
    wait_until(lambda: tab.page.get_by_text(added, exact=False).count() == 1, what="what the preview adds")
    assert tab.page.get_by_text("warning: new nodes lie on others (n6 on n", exact=False).count() == 1
    _set_number(tab, "T angle alpha_T (deg)", 30.0)
    tab.button("Preview T").click()
    wait_until(lambda: tab.page.get_by_text(added, exact=False).count() == 1
               and tab.page.get_by_text("warning: new nodes lie", exact=False).count() == 0,
               what="the new preview, without a warning at 30 deg")
    tab.button("Cancel").click()
    wait_until(lambda: tab.page.get_by_text(added, exact=False).count() == 0, what="Cancel to clear the summary")


def test_refusals_and_the_ghost_goes_with_cancel_and_design_changes(open_tab):
    tab = open_tab()
    session = tab.session
    s0 = _tbar_2d(tab)
    # nothing selected: a notification saying what to do, no ghost
    tab.button("Preview T").click()
    wait_until(lambda: tab.page.get_by_text("select the bars to T-iterate first", exact=False).count() >= 1,
               what="the nothing-selected notification")
    tab.button("Apply").click()
    wait_until(lambda: tab.page.get_by_text("nothing to apply", exact=False).count() >= 1,
               what="the nothing-previewed notification")
    assert not tab.mounted(GHOST_BARS) and session.structure is s0
    # Preview D, then Cancel: the ghost goes, the design stays
    session.click_bar(1)
    tab.button("Preview D").click()
    wait_until(lambda: tab.mounted(GHOST_BARS), what="the D preview")
    # D (Fig. 4.2) in 2D: the bar becomes 4 bars, with an axial and a middle string: that alone is the ghost
    assert len(tab.array(GHOST_BARS, "points", 3)) == 2 * 4
    assert len(tab.array(GHOST_STRINGS, "points", 3)) == 2 * 2
    tab.button("Cancel").click()
    wait_until(lambda: not tab.mounted(GHOST_BARS), what="Cancel to remove the ghost")
    # a preview, then any design change (here a preset): the ghost goes and Apply has nothing to apply
    tab.button("Preview D").click()
    wait_until(lambda: tab.mounted(GHOST_BARS), what="the D preview again")
    tab.choose("Preset", "D-bar 2D (Sec. 2.9)")
    wait_until(lambda: not tab.mounted(GHOST_BARS), what="the ghost to go with the design change")
    s3 = session.structure
    tab.button("Apply").click()
    wait_until(lambda: tab.page.get_by_text("nothing to apply", exact=False).count() >= 1,
               what="Apply refused after the design changed")
    assert session.structure is s3
    # compose's own refusal (a bar with both ends pinned) reaches the page as its one-line message
    a, b = (int(i) for i in s3.bars[0])
    session.click_node(a)
    session.click_node(b)
    assert session.toggle_pin()
    session.clear_selection()
    session.click_bar(0)
    tab.button("Preview T").click()
    wait_until(lambda: tab.page.get_by_text("(b1) has both ends pinned", exact=False).count() >= 1,
               what="the pinned-bar refusal")
    assert not tab.mounted(GHOST_BARS)


def test_removing_a_step_a_later_one_needs_is_refused_with_the_reason(open_tab):
    tab = open_tab()
    session = tab.session
    s0 = _tbar_2d(tab)
    for bar, n in ((0, s0.n + 3), (4, s0.n + 6)):  # T on b1, then T on b5 (a radial bar the first step made)
        session.clear_selection()
        session.click_bar(bar)
        tab.button("Preview T").click()
        wait_until(lambda: tab.mounted(GHOST_BARS), what=f"the preview of b{bar + 1}")
        tab.button("Apply").click()
        wait_until(lambda: session.structure.n == n, what=f"T on b{bar + 1} applied")
    wait_until(lambda: _listed(tab, "T on b5 (alpha_T 45)") == 1, what="the second step listed")
    assert _listed(tab, "T on b1 (alpha_T 45)") == 1
    s2, history = session.structure, len(session.history)
    # without step 1, b5 does not exist when step 2 runs: refused, the reason shown, the design kept
    tab.choose("Recipe step", "1")
    tab.button("Remove step").click()
    # the library says recipe.steps[0] (0-based, the rebuilt recipe's first step); the page names the list's
    # step 2, whose b5 is gone, 1-based
    wait_until(lambda: tab.page.get_by_text("step 2 (T): bars[0] = 4 is out of range", exact=False).count() >= 1,
               what="the refusal's reason, its step 1-based")
    assert tab.page.get_by_text("recipe.steps[", exact=False).count() == 0
    assert session.structure is s2 and len(session.history) == history
    # the last step can go: the design after step 1
    tab.choose("Recipe step", "2")
    tab.button("Remove step").click()
    wait_until(lambda: session.structure.n == s0.n + 3, what="step 2 removed")
    wait_until(lambda: _listed(tab, "T on b5 (alpha_T 45)") == 0, what="the list to follow")
    # a node moved by hand: the recipe no longer describes the design, so removing a step is refused
    s1 = session.structure
    assert session.move_node(0, s1.N[:, 0] + [0.0, 0.3, 0.0])
    moved = session.structure
    tab.choose("Recipe step", "1")
    tab.button("Remove step").click()
    wait_until(lambda: tab.page.get_by_text("edited by hand after its recipe", exact=False).count() >= 1,
               what="the hand-edit refusal")
    assert session.structure is moved


def _field(tab, label: str) -> float:
    return float(tab.page.get_by_label(label, exact=True).input_value())


def _t_tips_2d(s, bar: int, alpha_deg: float) -> np.ndarray:
    """(3, 3) Fig. 4.1 by hand: the centre of bar ``bar`` of ``s`` and its two tips at (l/2) tan(alpha_T) from
    it, up (e_z x d) then down."""
    a, b = s.N[:, s.bars[bar, 0]], s.N[:, s.bars[bar, 1]]
    c, d = (a + b) / 2, (b - a) / np.linalg.norm(b - a)
    up = np.array([-d[1], d[0], 0.0])
    v = 0.5 * np.linalg.norm(b - a) * math.tan(math.radians(alpha_deg))
    return np.column_stack([c, c + v * up, c - v * up])


def test_update_a_step_rebuilds_the_design_and_undo_brings_back_the_old_one(open_tab):
    tab = open_tab()
    session = tab.session
    s0 = _tbar_2d(tab)
    session.click_bar(0)
    _set_number(tab, "T angle alpha_T (deg)", 30.0)
    tab.button("Preview T").click()
    wait_until(lambda: tab.mounted(GHOST_BARS), what="the preview")
    tab.button("Apply").click()
    wait_until(lambda: session.structure.n == s0.n + 3, what="T on b1 applied")
    s1 = session.structure
    np.testing.assert_allclose(s1.N[:, s0.n:], _t_tips_2d(s0, 0, 30.0), atol=1e-12)
    # picking step 1 fills the fields from it (the angle field was changed meanwhile: it is put back)
    _set_number(tab, "T angle alpha_T (deg)", 45.0)
    tab.choose("Recipe step", "1")
    wait_until(lambda: _field(tab, "T angle alpha_T (deg)") == 30.0, what="the field filled from step 1")
    assert _field(tab, "T vertical length (m, 0 = from the angle)") == 0.0
    wait_until(lambda: tab.page.get_by_text("step 1 (T): its parameters are in the fields", exact=False).count(),
               what="the note on the picked step")
    # alpha_T 60 for step 1, Update: the tips move to (l/2) tan 60 from the centre, one undoable edit
    history = len(session.history)
    _set_number(tab, "T angle alpha_T (deg)", 60.0)
    tab.button("Update step").click()
    wait_until(lambda: session.structure is not s1, what="the step updated")
    s2 = session.structure
    assert len(session.history) == history + 1 and (s2.n, s2.beta, s2.alpha) == (s1.n, s1.beta, s1.alpha)
    np.testing.assert_allclose(s2.N[:, s0.n:], _t_tips_2d(s0, 0, 60.0), atol=1e-12)
    np.testing.assert_allclose(s2.N[:, :s0.n], s0.N, atol=0)
    assert s2.meta["recipe"]["steps"][0]["params"]["alpha_T"] == 60.0
    wait_until(lambda: np.allclose(tab.node_positions(), s2.N.T, atol=1e-5), what="the page to draw it")
    wait_until(lambda: _listed(tab, "T on b1 (alpha_T 60)") == 1, what="the list to follow")
    # undo: the alpha_T 30 design again, on the page too
    session.undo()
    wait_until(lambda: session.structure is s1, what="undo")
    wait_until(lambda: np.allclose(tab.node_positions(), s1.N.T, atol=1e-5), what="the page to draw the old one")
    wait_until(lambda: _listed(tab, "T on b1 (alpha_T 30)") == 1, what="the list to follow the undo")
    # step 1 is still picked: its fields follow the undone design (alpha_T 30, not the 60 undone)
    wait_until(lambda: _field(tab, "T angle alpha_T (deg)") == 30.0, what="the field to follow the undo")
    # a node moved by hand: Update is refused with the reason, nothing changes
    assert session.move_node(0, s1.N[:, 0] + [0.0, 0.2, 0.0])
    moved, history = session.structure, len(session.history)
    close_notifications(tab.page)
    tab.choose("Recipe step", "1")
    tab.button("Update step").click()
    wait_until(lambda: tab.page.get_by_text("edited by hand after its recipe", exact=False).count() >= 1,
               what="the hand-edit refusal")
    assert session.structure is moved and len(session.history) == history


def _matching(a, b) -> np.ndarray:
    """Index in ``b`` of each node of ``a`` by position (optimal assignment; every pair within 1e-9 m)."""
    D = np.linalg.norm(a.N[:, :, None] - b.N[:, None, :], axis=0)
    rows, cols = linear_sum_assignment(D)
    assert D[rows, cols].max() < 1e-9
    perm = np.empty(a.n, dtype=int)
    perm[rows] = cols
    return perm


def test_expand_a_preset_into_steps_remaps_the_objectives_and_undoes(open_tab):
    tab = open_tab()
    session = tab.session
    expand = tab.button("Expand preset into steps")
    # the arm (the studio's first design) with its deployment objective: refused, the reason shown
    arm = session.structure
    wait_until(expand.is_enabled, what="Expand enabled on the arm preset")
    expand.click()
    wait_until(lambda: tab.page.get_by_text("follows the deployment model", exact=False).count() >= 1,
               what="the deployment refusal")
    assert session.structure is arm
    close_notifications(tab.page)
    # T_kD_1 (k = 2, 2D) with an objective on an explicit node
    tab.choose("Preset", "T_kD_1 (Sec. 4.1)")
    wait_until(lambda: session.structure.name.startswith("T2D1 (2D"), what="the T_kD_1 preset")
    wait_until(lambda: not tab.app.contexts[tab.client_id].tkd1_builder.busy, what="the preset's build")
    s0 = session.structure
    node = 5
    control = {"objectives": [{"kind": "position", "nodes": [node], "axes": "y",
                               "target": [[float(s0.N[1, node]) + 0.1]]}]}
    assert session.set_control(control)
    session.click_node(node)  # a selection in the preset's numbering
    history = len(session.history)
    wait_until(expand.is_enabled, what="Expand enabled on T_kD_1")
    expand.click()
    wait_until(lambda: "recipe" in session.structure.name, what="the preset expanded")
    s1 = session.structure
    # the renumbering would have it mark another node: it is cleared
    wait_until(lambda: session.selected_nodes == [], what="the selection cleared")
    assert len(session.history) == history + 1
    perm = _matching(s0, s1)  # the same nodes, numbered by the recipe
    assert not np.array_equal(perm, np.arange(s0.n))
    assert {frozenset(p) for p in perm[s0.bars].tolist()} == {frozenset(p) for p in s1.bars.tolist()}
    assert session.control["objectives"][0]["nodes"] == [int(perm[node])]  # the objective follows its node
    for text in ("T on b1 (alpha_T 45)", "T on the horizontal bars of step 1 (alpha_T 45)",
                 "D on the horizontal bars of step 2 (alpha_D 30)"):
        wait_until(lambda: _listed(tab, text) == 1, what=f"the step {text!r} listed")
    wait_until(lambda: tab.page.get_by_text("numbering: the recipe's", exact=False).count() >= 1,
               what="the numbering in force shown")
    wait_until(lambda: expand.is_disabled(), what="Expand disabled (no longer a preset)")
    # a D step's field is filled from it; an edit of step 3 works on the expanded design
    tab.choose("Recipe step", "3")
    wait_until(lambda: _field(tab, "D angle alpha_D (deg)") == 30.0, what="alpha_D from step 3")
    # undo: the preset, its numbering and its objective back
    session.undo()
    wait_until(lambda: session.structure is s0, what="undo")
    assert session.control["objectives"][0]["nodes"] == [node]
    # a preset without a recipe form: the button is disabled
    tab.choose("Preset", "D-bar 2D (Sec. 2.9)")
    wait_until(lambda: session.structure.n == 4, what="the D-bar")
    wait_until(lambda: expand.is_disabled(), what="Expand disabled on the D-bar")


def test_an_s_step_has_no_fields_to_fill(open_tab):
    tab = open_tab()
    session = tab.session
    assert session.set_control(None)  # the arm without its deployment objective expands
    tab.button("Expand preset into steps").click()
    wait_until(lambda: "recipe" in session.structure.name, what="the arm expanded")
    wait_until(lambda: _listed(tab, "strings n3-n11, n4-n12, n5-n13") == 1, what="the S step listed")
    tab.choose("Recipe step", "4")
    wait_until(lambda: tab.page.get_by_text("step 4 adds strings: it has no parameters to edit",
                                            exact=False).count() >= 1, what="the S-step note")
    close_notifications(tab.page)
    tab.button("Update step").click()
    wait_until(lambda: tab.page.get_by_text("no parameters to edit", exact=False).count() >= 2,
               what="Update refused on the S step")
    # the arm's D step: its angle atan(r / h) = atan(1 / 0.125) (stowed) fills the field
    tab.choose("Recipe step", "3")
    wait_until(lambda: abs(_field(tab, "D angle alpha_D (deg)") - math.degrees(math.atan2(1.0, 0.125))) < 0.06,
               what="alpha_D from the arm's D step")
