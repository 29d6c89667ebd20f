"""The add-node tool in real headless Chromium: a click on empty space in placement mode adds a pinned node
where the click's ray meets the design's plane (z = 0); a click on a node selects it and adds nothing; typed
coordinates add a node there; each is undoable."""

from __future__ import annotations

import numpy as np
import pytest

from structures import presets

from .conftest import wait_until

pytestmark = [
    pytest.mark.browser,
    pytest.mark.filterwarnings("ignore:Queued a .* on a closed connection:UserWarning"),
]

PLACE = "place nodes by clicking the plane"


def _open_tool(tab) -> None:
    tab.open_folder("Add node")
    tab.page.get_by_text(PLACE, exact=True).wait_for()


def test_a_click_on_the_plane_adds_a_pinned_node_where_the_ray_meets_it(open_tab):
    tab = open_tab()
    session, page = tab.session, tab.page
    session.set_design(presets.build("dbar", {"pinned": [0]}), None, "test design")
    wait_until(lambda: len(tab.node_positions()) == 4, what="the D-bar in the page")
    _open_tool(tab)
    rays: list = []  # what viser reports of each click: the test meets the plane itself
    tab.client.scene.on_click()(lambda e: rays.append((np.array(e.ray_origin), np.array(e.ray_direction))))
    page.get_by_label(PLACE, exact=True).check()
    wait_until(tab.camera_still, what="the camera to stand still")
    wait_until(tab.camera_still, what="the camera to stand still")
    target = np.array([[0.6, 0.7, 0.0]])  # inside the rhombus, on no member
    x, y = tab.to_pixels("/design/nodes", target)[0]

    def placed() -> bool:  # a click the page lost (a frame of a reframe) is tried again; one that arrived is not
        if session.structure.n > 4:
            return True
        rays.clear()
        page.mouse.click(float(x), float(y))
        return _settled(lambda: rays) and _settled(lambda: session.structure.n > 4, timeout=60.0)

    wait_until(placed, what="a node placed by the click")
    s = session.structure
    assert s.n == 5 and len(rays) == 1
    o, d = rays[-1]
    expected = o + (-o[2] / d[2]) * d  # the ray meets z = 0
    assert np.allclose(s.N[:, 4], [expected[0], expected[1], 0.0], atol=1e-9) and s.N[2, 4] == 0.0
    assert np.allclose(s.N[:, 4], target[0], atol=0.05)  # where the test aimed, to a few pixels
    assert 4 in s.pinned
    wait_until(lambda: len(tab.node_positions()) == 5, what="the new node in the page")
    assert np.allclose(tab.node_positions()[4], s.N[:, 4], atol=1e-6)
    # a click on a node in placement mode selects it and places nothing
    tab.click_node(2)
    assert session.structure.n == 5 and 2 in session.selected_nodes
    assert session.undo() and session.structure.n == 4


def _settled(cond, timeout: float = 5.0) -> bool:
    try:
        wait_until(cond, timeout=timeout, what="the click's effect")
    except AssertionError:
        return False
    return True


def test_typed_coordinates_add_a_free_node_with_its_mass(open_tab):
    tab = open_tab()
    session, page = tab.session, tab.page
    session.set_design(presets.build("dbar", {"pinned": [0]}), None, "test design")
    _open_tool(tab)
    boxes = page.get_by_text("position (m)", exact=True).locator("xpath=../../..").locator("input").all()
    assert len(boxes) == 3
    for box, value in zip(boxes, ("2.5", "-0.5", "0.25")):
        box.fill(value)
        box.press("Tab")
    wait_until(lambda: [b.input_value() for b in boxes] == ["2.5", "-0.5", "0.25"], what="the typed figures")
    page.get_by_label("pinned (an anchor)", exact=True).uncheck()
    box = page.get_by_label("mass if free (kg)", exact=True)
    box.fill("0.3")
    box.press("Tab")
    wait_until(lambda: not page.get_by_label("pinned (an anchor)", exact=True).is_checked(), what="unticked")
    tab.button("Add node at the position").click()
    wait_until(lambda: session.structure.n == 5, what="the typed node")
    s = session.structure
    assert s.N[:, 4].tolist() == [2.5, -0.5, 0.25] and 4 not in s.pinned and s.node_mass[4] == 0.3
