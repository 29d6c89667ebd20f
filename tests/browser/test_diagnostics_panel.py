"""The Diagnostics panel in real headless Chromium: Check runs off the GUI thread with progress, names nodes
by their labels, is discarded when the design changes under it; its suggestions apply in one click."""

from __future__ import annotations

import re
import threading

import numpy as np
import pytest

from structures import presets

from .conftest import HANG_MS, wait_until

pytestmark = [
    pytest.mark.browser,
    pytest.mark.filterwarnings("ignore:Queued a .* on a closed connection:UserWarning"),
]

CHECK = "Check (diagnostics)"
ROWS = re.compile(r"objective rows j\*h: \d+")


HOLD_N3 = {"objectives": [{"kind": "position", "nodes": [2], "axes": "xy", "target": [[0.5, 0.5]],
                           "trajectory": {"type": "hold"}}]}


def _shown(tab, pattern) -> int:
    return tab.page.get_by_text(pattern).count()


def test_check_shows_progress_ignores_a_second_click_and_labels_nodes(open_tab, monkeypatch):
    """The arm's deployment objective: while the Check runs (held here until the test has seen it), the
    button is disabled, a progress bar and the elapsed time show, a second click starts nothing; then the
    diagnosis names rows by labels (x(n5) ...), never by bare indices."""
    import studio.panels.diagnostics as panel_module

    real, release, calls = panel_module.diagnose, threading.Event(), []

    def held(*args, **kwargs):
        calls.append(kwargs)
        assert release.wait(60), "the test never released the Check"
        return real(*args, **kwargs)

    monkeypatch.setattr(panel_module, "diagnose", held)
    tab = open_tab()
    page, button = tab.page, tab.button(CHECK)
    button.click()
    wait_until(lambda: calls, what="the Check thread to start")
    page.get_by_text(re.compile(r"^checking: rank, self-stresses.* \d+\.\d s$")).wait_for(timeout=HANG_MS)
    wait_until(lambda: button.is_disabled(), what="the button to be disabled")
    assert page.locator(".mantine-Progress-root").first.is_visible()
    button.click(force=True)  # a click on the disabled button
    release.set()
    page.get_by_text("objective rows j*h: 25").wait_for(timeout=HANG_MS)
    assert len(calls) == 1 and calls[0]["max_candidates"] == 400
    wait_until(lambda: not button.is_disabled(), what="the button to come back")
    wait_until(lambda: not page.locator(".mantine-Progress-root").first.is_visible(), what="the bar to hide")
    lines = page.get_by_text("objective rows j*h: 25").inner_text().splitlines()
    assert any(x.startswith("redundant rows: 4 ") for x in lines), lines
    rows = [x.strip() for x in lines if x.strip().startswith(("x(", "- x(", "+ x("))]
    term = r"x\(n\d+\)"
    assert len(rows) == 4 and all(re.fullmatch(rf"{term}( [-+] (\d\.\d+ )?{term})*", r) for r in rows), rows
    assert any(r.startswith("x(n5) ") for r in rows), rows  # thesis n5 (file index 4), a D-bar end of the arm

def test_a_check_that_ends_after_a_design_change_is_discarded(open_tab, monkeypatch):
    import studio.panels.diagnostics as panel_module

    real, release, calls = panel_module.diagnose, threading.Event(), []

    def held(*args, **kwargs):
        calls.append(1)
        assert release.wait(60)
        return real(*args, **kwargs)

    monkeypatch.setattr(panel_module, "diagnose", held)
    tab = open_tab()
    session = tab.session
    tab.button(CHECK).click()
    wait_until(lambda: calls, what="the Check thread to start")
    tab.choose("Preset", "T-bar 2D (Sec. 2.8)")
    wait_until(lambda: session.structure.n == 4, what="the T-bar")
    release.set()  # the arm's diagnosis finishes now, for a design that is gone
    wait_until(lambda: not tab.button(CHECK).is_disabled(), what="the Check to end")
    wait_until(lambda: _shown(tab, re.compile(r"^checking")) == 0, what="the progress text to go")
    assert _shown(tab, ROWS) == 0  # the arm's 25 rows never show on the T-bar

def test_suggested_strings_by_label_and_added_with_one_click(open_tab):
    """Sec. 3.8's D-bar with its anchors n5, n6 but not its strings, n3 to (0.5, 0.5): Check offers the
    thesis's string n2-n5 among strings named by labels, one button each; one click adds it (file nodes 1
    and 4), and the Check that follows finds the program feasible, its buttons gone with the old design."""
    tab = open_tab()
    session, page = tab.session, tab.page
    s = presets.build("dbar", {"pinned": [0], "anchors": [[2, -1], [2, 1]]})
    session.set_design(s, HOLD_N3, "test design")
    tab.button(CHECK).click()
    page.get_by_text(re.compile(r"program \(Eq\. 3\.28\) at t = 0: INFEASIBLE")).wait_for(timeout=HANG_MS)
    offered = page.get_by_role("button", name=re.compile(r"^Add string ")).all_inner_texts()
    assert "Add string n2-n5" in offered and all(re.fullmatch(r"Add string n\d-n\d", o) for o in offered), offered
    alpha = session.structure.alpha
    tab.button("Add string n2-n5").click()
    wait_until(lambda: session.structure.alpha == alpha + 1, what="the string to be added")
    assert session.structure.strings[-1].tolist() == [1, 4]
    # the Check runs again on the new design: now feasible, and the old design's buttons are gone
    page.get_by_text(re.compile(r"program \(Eq\. 3\.28\) at t = 0: feasible")).wait_for(timeout=HANG_MS)
    page.get_by_text("unmet rows: 0", exact=False).wait_for(timeout=HANG_MS)
    assert tab.button("Add string n2-n5").count() == 0


def test_check_warns_first_that_nothing_is_pinned(open_tab):
    """T_3D_1 loaded with the old studio default (x1 = 7 m: a retraction of a structure pinned nowhere, which
    diverged at 0.29 s): Check's text opens with its warnings, that nothing is pinned among them."""
    from studio.session import arm_control

    tab = open_tab()
    session, page = tab.session, tab.page
    session.set_design(presets.build("tkd1", {"k": 3, "dim": 3}), arm_control(x1=7.0), "a scenario file")
    tab.button(CHECK).click()
    page.get_by_text(re.compile(r"program \(Eq\. 3\.28\) at t = 0: INFEASIBLE")).wait_for(timeout=HANG_MS)
    lines = page.get_by_text(ROWS).inner_text().splitlines()
    first = next(i for i, x in enumerate(lines) if x.startswith("objective rows"))
    assert any(x.startswith("warning: nothing is pinned") for x in lines[:first]), lines


# ============================================================================ the diagnosis in the scene
def _dbar_without_anchors():
    """Sec. 3.8's D-bar pinned at n1 before the thesis added its anchors: n3 held at (0.5, 0.5) cannot be,
    its y row is unmet (and redundant), and no string between existing nodes helps."""
    return presets.build("dbar", {"pinned": [0]})


def test_check_on_the_dbar_marks_its_unmet_row_at_the_node_along_the_axis(open_tab):
    from structures.export.colors import viser_rgb
    from studio.overlays import UNMET

    tab = open_tab()
    session, page = tab.session, tab.page
    session.set_design(_dbar_without_anchors(), HOLD_N3, "test design")
    tab.button(CHECK).click()
    page.get_by_text(re.compile(r"^unmet rows: 1 · ")).wait_for(timeout=HANG_MS)
    wait_until(lambda: tab.props("/diagnostics/axes", "points"), what="the row arrows in the page's scene")
    arrows = tab.array("/diagnostics/axes", "points", 3).reshape(-1, 2, 3)
    assert len(arrows) == 1  # y(n3) alone: x(n3) can be met
    start, end = arrows[0]
    assert np.allclose(start, [1.0, 0.0, 0.0])  # at n3 (the D-bar's right node, x = 1 m)
    direction = (end - start) / np.linalg.norm(end - start)
    assert np.allclose(direction, [0.0, 1.0, 0.0], atol=1e-6)  # along y
    colors = tab.props("/diagnostics/axes", "colors")["colors"]
    assert np.asarray(colors).reshape(-1, 3)[0].tolist() == viser_rgb(UNMET).tolist()
    halos = tab.array("/diagnostics/nodes", "batched_positions", 3)
    assert np.allclose(halos, [[1.0, 0.0, 0.0]])
    assert tab.mounted("/diagnostics/axes")
    # the marks belong to this design: a preset takes them out of the page's scene
    tab.choose("Preset", "T-bar 2D (Sec. 2.8)")
    wait_until(lambda: not tab.props("/diagnostics/axes", "points"), what="the marks to go")


def test_a_self_stress_mode_colours_the_strings_as_the_mode_says(open_tab):
    """The arm's deployment: 11 self-stress modes; mode 1 colours each string by the sign and size of its
    entry (red positive, blue negative, grey zero), bars grey; "none" gives the tension colours back."""
    from structures import formats
    from structures.diagnostics import diagnose
    from structures.export.colors import BAR, viser_rgb
    from studio.overlays import STRESS_POSITIVE, STRESS_ZERO

    tab = open_tab()
    session, page = tab.session, tab.page
    s = session.structure
    v = diagnose(s, formats.control_from_dict(session.control, s, source="test"), suggest=False).self_stresses[0]
    before = tab.array("/design/strings", "colors", 3).reshape(-1, 2, 3)[:, 0]
    tab.button(CHECK).click()
    page.get_by_text(re.compile(r"self-stress modes: 11 ")).wait_for(timeout=HANG_MS)
    tab.choose("self-stress mode", "mode 1 of 11")

    def mode_drawn():
        c = tab.array("/design/strings", "colors", 3).reshape(-1, 2, 3)[:, 0]
        return [c] if not np.array_equal(c, before) else None

    (c,) = wait_until(mode_drawn, what="the strings in the mode's colours")
    c = c.astype(int)
    assert len(c) == s.alpha == len(v)
    pos, neg = v > 1e-9, v < -1e-9
    assert pos.any() and neg.any()
    assert (c[pos, 0] > c[pos, 2]).all() and (c[neg, 2] > c[neg, 0]).all()  # red where +, blue where -
    top = int(np.argmax(v))
    assert v[top] == 1.0 and c[top].tolist() == viser_rgb(STRESS_POSITIVE).tolist()
    # the larger an entry, the further its colour from the grey of zero, within each sign
    reach = np.abs(c - viser_rgb(STRESS_ZERO).astype(int)).sum(axis=1)
    for mask in (pos, neg):
        order = np.argsort(np.abs(v[mask]))
        assert (np.diff(reach[mask][order]) >= 0).all()
    bars = tab.array("/design/bars", "batched_colors", 3)
    assert (bars == viser_rgb(BAR)).all()
    page.get_by_text(re.compile(r"^force density of the mode")).wait_for(timeout=HANG_MS)
    tab.choose("self-stress mode", "none")
    wait_until(lambda: np.array_equal(tab.array("/design/strings", "colors", 3).reshape(-1, 2, 3)[:, 0], before),
               what="the tension colours back")


def test_an_anchor_suggestion_applied_in_one_click_makes_the_unmet_rows_drop(open_tab):
    """The D-bar without anchors: Check's first fix is the thesis's (Sec. 3.8): a string from n4 to a new
    pinned anchor at (0, 2, 0); one click adds both (one undoable edit) and the Check that follows meets every
    row."""
    tab = open_tab()
    session, page = tab.session, tab.page
    session.set_design(_dbar_without_anchors(), HOLD_N3, "test design")
    tab.button(CHECK).click()
    page.get_by_text(re.compile(r"^unmet rows: 1 · ")).wait_for(timeout=HANG_MS)
    fix = "Add pinned anchor at (0, 2, 0) from n4"
    tab.button(fix).click()
    wait_until(lambda: session.structure.n == 5, what="the anchor node")
    s = session.structure
    assert s.N[:, 4].tolist() == [0.0, 2.0, 0.0] and 4 in s.pinned and s.strings[-1].tolist() == [3, 4]
    page.get_by_text(re.compile(r"^unmet rows: 0 · ")).wait_for(timeout=HANG_MS)
    wait_until(lambda: not tab.props("/diagnostics/axes", "points"), what="no unmet row left to mark")
    assert session.undo() and session.structure.n == 4  # one edit: node and string together
