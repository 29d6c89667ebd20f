"""The sweep board in real headless Chromium: ``tensegrity studio --sweep DIR`` on a tiny T-bar sweep run in
the test; "Browse the sweep" draws the board (the design hidden, the camera on the board), a click on a
point where the browser draws it loads that case's design and scenario (its gains show in the Objectives
form), "Browse" then "Back to the design" returns to the design untouched, and Run pressed while the board
is shown leaves it the same way, so the design and its run show."""

from __future__ import annotations

import re

import pytest

from studio.panels.sweep import NOTHING
from tests.test_sweep_panel import make_folder

from .conftest import CLICK_S, HANG_MS, close_notifications, wait_until

pytestmark = [
    pytest.mark.browser,
    pytest.mark.filterwarnings("ignore:Queued a .* on a closed connection:UserWarning"),
]

POINTS = "/sweep_board/points"


@pytest.fixture(scope="module")
def sweep_folder(tmp_path_factory):
    return make_folder(tmp_path_factory.mktemp("sweep") / "out")


@pytest.fixture
def studio(tmp_path, sweep_folder):
    """The studio as ``tensegrity studio --sweep DIR`` starts it (on the T2D1 arm: psi 20, theta 30)."""
    from studio.app import Studio

    app = Studio(port=0, workspace=tmp_path / "workspace", light=True, sweep=sweep_folder)
    yield app
    app.stop()


def _field(tab, label: str):
    """The input in the row of ``label`` (viser 1.1 ties a text input to no label: found by its row)."""
    return tab.page.locator(f'xpath=//label[normalize-space(.)="{label}"]'
                            '/ancestor::div[contains(@class, "mantine-Flex-root")][1]//input').first


def _gains(tab) -> tuple[float, ...] | None:
    """(Psi, Theta) as the page's Objectives form shows them; None while either is not a number."""
    try:
        return tuple(float(_field(tab, label).input_value()) for label in ("Psi (damping gain)",
                                                                           "Theta (stiffness gain)"))
    except ValueError:
        return None


def _panel(tab):
    return wait_until(lambda: tab.app.contexts[tab.client_id].sweep_panel, what="the Sweep panel")


def _browse(tab):
    panel = _panel(tab)
    tab.choose("y axis", "theta (control.objectives[0].theta)")  # x: psi, the first parameter
    wait_until(lambda: panel.y.value.startswith("theta"), what="the y axis on the server")
    tab.button("Browse the sweep").click()
    wait_until(lambda: panel.browsing and tab.mounted(POINTS), what="the board drawn in the page")
    wait_until(lambda: tab.page.evaluate("(n) => !window.__viserMutable.nodeRefFromName[n].visible",
                                         "/design/nodes"), what="the design hidden in the page")
    return panel


def _click_point(tab, panel, k: int, done) -> None:
    """Click board point k where the page draws it, once the camera stands still (the framing glides);
    a click that does not arrive in CLICK_S is tried again from a fresh pixel."""
    def attempt() -> bool:
        wait_until(tab.camera_still, what="the camera to stand still")
        P = tab.array(POINTS, "batched_positions", 3)
        x, y = tab.to_pixels(POINTS, P[[k]])[0]
        assert 0 < x < 860 and 0 < y < 900, (x, y)  # on the canvas, left of the control panel
        tab.page.mouse.click(float(x), float(y))
        try:
            wait_until(done, timeout=CLICK_S, what="the click to arrive")
        except AssertionError:
            return bool(done())
        return True

    wait_until(attempt, what=f"a click on board point {k}")


def test_a_click_on_a_board_point_loads_its_case(open_tab):
    tab = open_tab()
    arm = tab.session.structure
    assert tab.session.control["objectives"][0]["psi"] == 20.0  # the arm's deployment gains to begin with
    panel = _browse(tab)
    assert panel.picked.content == NOTHING
    k = panel.board.rows.index(3)  # case 4 of the grid: psi 2, theta 3 (tests/test_sweep_panel.py CASES)
    close_notifications(tab.page)

    def loaded() -> bool:
        o = (tab.session.control or {"objectives": [{}]})["objectives"][0]
        return tab.session.structure is not arm and (o.get("psi"), o.get("theta")) == (2.0, 3.0)

    _click_point(tab, panel, k, loaded)
    assert tab.session.structure.n == 4 and tab.session.structure.beta == 2  # the T-bar
    assert not panel.browsing
    wait_until(lambda: not tab.mounted(POINTS), what="the board gone from the page")
    wait_until(lambda: tab.page.evaluate("(n) => window.__viserMutable.nodeRefFromName[n].visible",
                                         "/design/nodes"), what="the design shown again")
    # the scenario's changed parameters show in the studio: the Objectives form, and the case's read-out
    wait_until(lambda: _gains(tab) == (2.0, 3.0), what="Psi 2 and Theta 3 in the Objectives form")
    wait_until(lambda: tab.page.get_by_text("case 4 of 6").count() > 0, what="the case's read-out")
    assert tab.session.undo() and tab.session.structure is arm  # undoable like loading a file


def test_browse_then_back_returns_to_the_design(open_tab):
    tab = open_tab()
    arm, history = tab.session.structure, len(tab.session.history)
    panel = _browse(tab)
    tab.button("Back to the design").click()
    wait_until(lambda: not panel.browsing and not tab.mounted(POINTS), what="the board gone")
    wait_until(lambda: tab.page.evaluate("(n) => window.__viserMutable.nodeRefFromName[n].visible",
                                         "/design/nodes"), what="the design shown again")
    assert tab.session.structure is arm and len(tab.session.history) == history


def _shown(tab, name: str) -> bool:
    """Whether the page has scene node ``name`` mounted and visible."""
    return bool(tab.page.evaluate("(n) => { const o = window.__viserMutable.nodeRefFromName[n]; "
                                  "return !!o && o.visible; }", name))


def test_run_while_browsing_leaves_the_board_and_shows_the_run(open_tab):
    tab = open_tab()
    page, session = tab.page, tab.session
    duration = page.get_by_label("duration (s)", exact=True)  # a short run of the arm's deployment
    duration.fill("0.3")
    duration.press("Enter")
    wait_until(lambda: session.run_settings["duration"] == 0.3, what="the duration on the server")
    panel = _browse(tab)
    close_notifications(page)
    tab.button("Run (restart)").click()
    page.get_by_text(re.compile(r"computed 0\.30 s of 0\.30 s .*· done")).wait_for(timeout=HANG_MS)
    for name in ("/design/nodes", "/design/bars", "/design/strings"):
        wait_until(lambda: _shown(tab, name), what=f"{name} shown in the page")
    wait_until(lambda: not tab.mounted(POINTS), what="the board gone from the page")
    assert not panel.browsing and session.live is not None
    wait_until(lambda: tab.button("Back to the design").is_disabled(), what="Back to the design disabled")
    assert tab.button("Browse the sweep").is_enabled()
