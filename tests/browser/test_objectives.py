"""The Objectives panel in real headless Chromium: what belongs to one design (the target gizmo, the Check
text, the suggested strings) goes with it; Check runs off the GUI thread with progress and names nodes by
their labels; the deployment target defaults from the design and is the one the objective uses."""

from __future__ import annotations

import re
import threading

import numpy as np
import pytest

from structures import presets

from .conftest import HANG_MS, close_notifications, wait_until

pytestmark = [
    pytest.mark.browser,
    pytest.mark.filterwarnings("ignore:Queued a .* on a closed connection:UserWarning"),
]

OBJECTIVE = "Objective on selected nodes (target: drag the gizmo)"
CHECK = "Check (diagnostics)"
GIZMO = "/objective/target"
ROWS = re.compile(r"objective rows j\*h: \d+")


def _in_tree(tab, name: str) -> bool:
    """Whether the browser's scene tree holds ``name`` at all (mounted or not)."""
    return bool(tab.page.evaluate("(n) => !!window.__viserSceneTree.getState()[n]", name))


def _shown(tab, pattern) -> int:
    return tab.page.get_by_text(pattern).count()


def _number(tab, label: str) -> float:
    return float(tab.page.get_by_label(label, exact=True).input_value())


def test_a_preset_change_drops_the_gizmo_and_the_check_text(open_tab):
    tab = open_tab()
    session, page = tab.session, tab.page
    tab.click_node(25)
    tab.button(OBJECTIVE).click()
    wait_until(lambda: session.control and session.control["objectives"][0]["nodes"] == [25], what="the objective")
    wait_until(lambda: tab.mounted(GIZMO), what="the gizmo")
    tab.button(CHECK).click()
    page.get_by_text("objective rows j*h: 2").wait_for(timeout=HANG_MS)
    tab.choose("Preset", "T-bar 2D (Sec. 2.8)")
    wait_until(lambda: session.structure.n == 4, what="the T-bar")
    # the gizmo of n26 is gone from the page's scene tree (a drag on it would target node 25 of a 4-node design)
    wait_until(lambda: not _in_tree(tab, GIZMO), what="the gizmo to leave the scene tree")
    wait_until(lambda: _shown(tab, ROWS) == 0, what="the Check text to go")
    assert session.control is None  # the T-bar preset has no objectives; the panel set none behind its back


def test_undo_of_an_objective_drops_its_gizmo_but_a_drag_keeps_it(open_tab):
    """The gizmo belongs to the objectives it set: a Check after the objective keeps it; undo removes it."""
    tab = open_tab()
    session, page = tab.session, tab.page
    tab.click_node(25)
    tab.button(OBJECTIVE).click()
    wait_until(lambda: tab.mounted(GIZMO), what="the gizmo")
    tab.button(CHECK).click()
    page.get_by_text("objective rows j*h: 2").wait_for(timeout=HANG_MS)
    assert _in_tree(tab, GIZMO)  # a Check is no design change
    assert session.undo()
    assert session.control and session.control["objectives"][0]["trajectory"]["type"] == "deployment"
    wait_until(lambda: not _in_tree(tab, GIZMO), what="undo to remove the gizmo")
    wait_until(lambda: _shown(tab, ROWS) == 0, what="undo to empty the Check text")


def test_check_shows_progress_ignores_a_second_click_and_labels_nodes(open_tab, monkeypatch):
    """The arm's deployment objective: while the Check runs (held here until the test has seen it), the
    button is disabled, a progress bar and the elapsed time show, a second click starts nothing; then the
    diagnosis names rows by labels (x(n5) ...), never by bare indices."""
    import studio.panels.objectives as panel_module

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
    import studio.panels.objectives as panel_module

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
    thesis's string n2-n5 among strings named by labels; adding it joins file nodes 1 and 4."""
    tab = open_tab()
    session, page = tab.session, tab.page
    s = presets.build("dbar", {"pinned": [0], "anchors": [[2, -1], [2, 1]]})
    session.set_design(s, {"objectives": [{"kind": "position", "nodes": [2], "axes": "xy", "target": [[0.5, 0.5]],
                                           "trajectory": {"type": "hold"}}]}, "test design")
    tab.button(CHECK).click()
    page.get_by_text(re.compile(r"program \(Eq\. 3\.28\) at t = 0: INFEASIBLE")).wait_for(timeout=HANG_MS)
    page.get_by_label("suggested strings", exact=True).click()
    options = page.get_by_role("option").all_inner_texts()
    assert "n2-n5" in options and all(o == "-" or re.fullmatch(r"n\d-n\d", o) for o in options), options
    page.get_by_role("option", name="n2-n5", exact=True).click()
    alpha = session.structure.alpha
    tab.button("Add the suggested string").click()
    wait_until(lambda: session.structure.alpha == alpha + 1, what="the string to be added")
    assert session.structure.strings[-1].tolist() == [1, 4]
    # the Check runs again on the new design: now feasible, and the dropdown was emptied meanwhile
    page.get_by_text(re.compile(r"program \(Eq\. 3\.28\) at t = 0: feasible")).wait_for(timeout=HANG_MS)


def test_deployment_target_defaults_from_the_design_and_is_used(open_tab):
    tab = open_tab()
    session, page = tab.session, tab.page
    assert _number(tab, "deploy to x1 (m)") == pytest.approx(7.0)  # the arm's deployed span (Sec. 4.3)
    tab.choose("trajectory", "deployment")
    tab.button(OBJECTIVE).click()
    wait_until(lambda: session.control["objectives"][0]["psi"] == 3.0, what="the panel's deployment objective")
    assert session.control["objectives"][0]["trajectory"]["x1"] == pytest.approx(7.0)
    # T_3D_1 (k = 3, 3D): a 13.86 m span of a 16 m reach; nothing pinned
    t3 = presets.build("tkd1", {"k": 3, "dim": 3})
    session.set_design(t3, None, "preset tkd1")
    wait_until(lambda: abs(_number(tab, "deploy to x1 (m)") - 15.68) < 1e-9, what="the T_3D_1 default")
    assert _number(tab, "deploy to x1 (m)") > t3.N[0].max()  # an extension, not the arm's 7 m retraction
    close_notifications(page)
    tab.button(OBJECTIVE).click()
    page.get_by_text(re.compile(r"^deployment: nothing is pinned")).wait_for(timeout=HANG_MS)
    assert session.control is None
    # pinned at n1 the deployment is accepted, with the design's x1, and then with one the user types
    session.set_design(t3.replace(pinned=(0,)), None, "pin n1")
    tab.button(OBJECTIVE).click()
    wait_until(lambda: session.control is not None, what="the deployment objective")
    assert session.control["objectives"][0]["trajectory"]["x1"] == pytest.approx(15.68)
    box = page.get_by_label("deploy to x1 (m)", exact=True)
    box.fill("15")
    box.press("Tab")
    wait_until(lambda: _number(tab, "deploy to x1 (m)") == 15.0, what="the typed x1")
    panel = tab.app.contexts[tab.client_id].objectives_panel
    wait_until(lambda: panel.deploy_x1.value == 15.0, what="the typed x1 to reach the server")
    tab.button(OBJECTIVE).click()
    wait_until(lambda: session.control["objectives"][0]["trajectory"]["x1"] == 15.0, what="x1 = 15 m used")
    assert np.isclose(session.rest_reference()[0, _end_node(t3)], 15.0)  # the ghost: the end node at 15 m


def _end_node(s) -> int:
    from structures.trajectories import DeploymentModel

    return DeploymentModel(s).end_node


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
