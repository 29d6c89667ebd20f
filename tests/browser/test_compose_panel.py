"""The Compose panel in real headless Chromium: preview a T-iteration of a selected bar as a ghost (the
design untouched), apply it as one undoable edit, read the recipe it started, remove the step; and the
refusals a user meets (nothing selected, nothing previewed)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from studio.panels.compose import PREVIEW

from .conftest import wait_until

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
    # Fig. 4.1 in 2D: the bar's 2 halves + 2 radial bars replace it (+3 bars), 4 strings tie the tips
    assert len(tab.array(GHOST_BARS, "points", 3)) == 2 * (s0.beta + 3)
    assert len(tab.array(GHOST_STRINGS, "points", 3)) == 2 * (s0.alpha + 4)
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
    # the recipe it started: one step, in 1-based labels
    wait_until(lambda: _listed(tab, "T on b1 (alpha_T 30)") == 1, what="the recipe list")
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
    # D (Fig. 4.2) in 2D: the bar becomes 4 bars (+3), an axial and a middle string (+2)
    assert len(tab.array(GHOST_BARS, "points", 3)) == 2 * (s0.beta + 3)
    assert len(tab.array(GHOST_STRINGS, "points", 3)) == 2 * (s0.alpha + 2)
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
    wait_until(lambda: tab.page.get_by_text("is out of range", exact=False).count() >= 1,
               what="the refusal's reason")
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
