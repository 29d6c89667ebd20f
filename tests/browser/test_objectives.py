"""The Objectives panel in real headless Chromium: what belongs to one design (the target gizmo, the Check
text) goes with it; the deployment target defaults from the design and is the one the objective uses. The
Check itself is tested in test_diagnostics_panel.py."""

from __future__ import annotations

import re

import numpy as np
import pytest

from structures import presets

from .conftest import HANG_MS, close_notifications, wait_until

pytestmark = [
    pytest.mark.browser,
    pytest.mark.filterwarnings("ignore:Queued a .* on a closed connection:UserWarning"),
]

OBJECTIVE = "Add objective"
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


def _remove_all(tab) -> None:
    """Remove the design's objectives (the arm's deployment): the form starts afresh (position xy minjerk)."""
    tab.button("Remove all objectives").click()
    wait_until(lambda: tab.session.control is None, what="no objectives")
    _fresh_form(tab)


def _fresh_form(tab) -> None:
    """Wait until the page shows the fresh form (a choice made before would be overwritten by it)."""
    wait_until(lambda: tab.page.get_by_label("trajectory", exact=True).input_value() == "minjerk",
               what="the fresh form on the page")


def test_a_preset_change_drops_the_gizmo_and_the_check_text(open_tab):
    tab = open_tab()
    session, page = tab.session, tab.page
    _remove_all(tab)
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
    _remove_all(tab)
    tab.click_node(25)
    tab.button(OBJECTIVE).click()
    wait_until(lambda: tab.mounted(GIZMO), what="the gizmo")
    tab.button(CHECK).click()
    page.get_by_text("objective rows j*h: 2").wait_for(timeout=HANG_MS)
    assert _in_tree(tab, GIZMO)  # a Check is no design change
    assert session.undo()
    assert session.control is None  # back to no objectives (the arm's deployment was removed before)
    wait_until(lambda: not _in_tree(tab, GIZMO), what="undo to remove the gizmo")
    wait_until(lambda: _shown(tab, ROWS) == 0, what="undo to empty the Check text")


def test_deployment_target_defaults_from_the_design_and_is_used(open_tab):
    tab = open_tab()
    session, page = tab.session, tab.page
    assert _number(tab, "deploy to x1 (m)") == pytest.approx(7.0)  # the arm's deployed span (Sec. 4.3)
    _remove_all(tab)
    tab.choose("trajectory", "deployment")
    tab.button(OBJECTIVE).click()
    wait_until(lambda: session.control and session.control["objectives"][0]["psi"] == 3.0,
               what="the panel's deployment objective")
    assert session.control["objectives"][0]["trajectory"]["x1"] == pytest.approx(7.0)
    # T_3D_1 (k = 3, 3D): a 13.86 m span of a 16 m reach; nothing pinned
    t3 = presets.build("tkd1", {"k": 3, "dim": 3})
    session.set_design(t3, None, "preset tkd1")
    close_notifications(page)
    _fresh_form(tab)
    tab.choose("trajectory", "deployment")  # the objectives went with the arm: the form started afresh
    wait_until(lambda: abs(_number(tab, "deploy to x1 (m)") - 15.68) < 1e-9, what="the T_3D_1 default")
    assert _number(tab, "deploy to x1 (m)") > t3.N[0].max()  # an extension, not the arm's 7 m retraction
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
    tab.button("Update objective").click()
    wait_until(lambda: session.control["objectives"][0]["trajectory"]["x1"] == 15.0, what="x1 = 15 m used")
    assert np.isclose(session.rest_reference()[0, _end_node(t3)], 15.0)  # the ghost: the end node at 15 m


def _end_node(s) -> int:
    from structures.trajectories import DeploymentModel

    return DeploymentModel(s).end_node
