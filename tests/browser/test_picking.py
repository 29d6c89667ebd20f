"""Picking in real headless Chromium: a click resolves to the item a user aims at — node before bar before
string — on the framed view: the T-bar's nodes (n2 among them, which once raised a TypeError and selected
nothing), the arm's nodes n3 and n10 (once taken by the bars b22 and b14), bar midpoints (once stolen by the
strings' see-through pick cylinders), a click on empty space clears the selection, and after "Add string"
the selection is the new string alone, so a Delete removes exactly it.
"""

from __future__ import annotations

import numpy as np
import pytest

from .conftest import wait_until
from .test_view import framed, visible_area

pytestmark = [pytest.mark.browser,
              pytest.mark.filterwarnings("ignore:Queued a .* on a closed connection:UserWarning")]


def _selection(session) -> tuple[list[int], list[int], list[int]]:
    return list(session.selected_nodes), list(session.selected_bars), list(session.selected_strings)


def click_at(tab, x: float, y: float) -> tuple[list[int], list[int], list[int]]:
    """Clear the selection, click page pixel (x, y), and return the selection it made (nodes, bars,
    strings); fails if the click selects nothing within the hang timeout."""
    tab.session.clear_selection()
    tab.page.mouse.click(float(x), float(y))
    return wait_until(lambda: (lambda sel: sel if any(sel) else None)(_selection(tab.session)),
                      what=f"a click at ({x:.0f}, {y:.0f}) to select something")


def node_pixels(tab) -> np.ndarray:
    return tab.to_pixels("/design/nodes", tab.node_positions())


def _segment_px_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Pixel distance (k,) from point p (2,) to the segments a-b (k, 2 each)."""
    v = b - a
    u = np.clip(np.einsum("ij,ij->i", p - a, v) / np.maximum(np.einsum("ij,ij->i", v, v), 1e-12), 0, 1)
    return np.linalg.norm(a + u[:, None] * v - p, axis=1)


def test_tbar_nodes_select_themselves(open_tab):
    tab = open_tab()
    tab.choose("Preset", "T-bar 2D (Sec. 2.8)")
    wait_until(lambda: tab.session.structure.n == 4 and tab.node_positions().shape[0] == 4, what="the T-bar")
    framed(tab, "the T-bar")
    px = node_pixels(tab)
    for i in range(4):  # n1..n4; n2 (index 1) once selected nothing (instance_index None)
        assert click_at(tab, *px[i]) == ([i], [], []), f"a click on n{i + 1}"


def test_arm_nodes_win_over_the_bars_that_end_there(open_tab):
    tab = open_tab()
    framed(tab, "the arm")
    s = tab.session.structure
    px = node_pixels(tab)
    depth = np.asarray(tab.page.evaluate(
        """([name, pts]) => { const m = window.__viserMutable, obj = m.nodeRefFromName[name];
        obj.updateWorldMatrix(true, false);
        return pts.map(([x, y, z]) => obj.localToWorld(new m.camera.position.constructor(x, y, z))
                                      .distanceTo(m.camera.position)); }""",
        ["/design/nodes", tab.node_positions().tolist()]))
    exact = 0
    for i in range(s.n):
        px = node_pixels(tab)  # read again: the page is the truth for where it draws
        nodes, bars, strings = click_at(tab, *px[i])
        assert bars == [] and strings == [] and len(nodes) == 1, f"a click on n{i + 1} took {nodes, bars, strings}"
        if nodes == [i]:
            exact += 1
        else:  # only a node drawn over it (on the same pixels, nearer to the camera) may take the click
            j = nodes[0]
            assert np.linalg.norm(px[j] - px[i]) < 25 and depth[j] < depth[i], f"n{i + 1} clicked, n{j + 1} taken"
    assert exact >= s.n - 4, f"{exact} of {s.n} nodes took their own click"
    for i in (2, 9):  # n3 and n10, once taken by b22 and b14
        assert click_at(tab, *node_pixels(tab)[i])[0] == [i]


@pytest.mark.parametrize("view", ["iso", "top", "front"])
def test_bar_midpoints_select_bars_not_strings(open_tab, view):
    tab = open_tab()
    framed(tab, "the arm")
    s = tab.session.structure
    if view != "iso":
        before = tab.to_pixels("/design/nodes", tab.node_positions())
        tab.button(view).click()
        wait_until(lambda: np.abs(tab.to_pixels("/design/nodes", tab.node_positions()) - before).max() > 20,
                   what=f"the {view} view")
        framed(tab, f"the arm in the {view} view")
    N = tab.node_positions()
    px = node_pixels(tab)
    mids = tab.to_pixels("/design/bars", 0.5 * (N[s.bars[:, 0]] + N[s.bars[:, 1]]))
    # bars whose midpoint is clear of every node and of every other bar on the screen
    ends = (px[s.bars[:, 0]], px[s.bars[:, 1]])
    clear = []
    for b in range(s.beta):
        others = np.arange(s.beta) != b
        d_bars = _segment_px_distance(mids[b], ends[0][others], ends[1][others])
        if np.linalg.norm(px - mids[b], axis=1).min() > 20 and d_bars.min() > 7:
            clear.append(b)
    assert len(clear) >= 3, f"only {len(clear)} bars clear of nodes and other bars"
    # these midpoints are crossed by strings or near them: the string must not take the click
    sa, sb = tab.to_pixels("/design/strings", N[s.strings[:, 0]]), tab.to_pixels("/design/strings", N[s.strings[:, 1]])
    near_string = [b for b in clear if _segment_px_distance(mids[b], sa, sb).min() < 12]
    assert near_string, "no string near a clear bar's midpoint: nothing to steal the click"
    for b in clear[:8]:
        assert click_at(tab, *mids[b]) == ([], [b], []), f"a click on b{b + 1}'s midpoint"
    for b in near_string[:4]:
        assert click_at(tab, *mids[b]) == ([], [b], [])


def test_click_on_empty_space_clears_the_selection(open_tab):
    tab = open_tab()
    framed(tab, "the arm")
    s = tab.session.structure
    tab.click_node(5)
    tab.click_node(7)
    assert tab.session.selected_nodes == [5, 7]
    N = tab.node_positions()
    pts = np.concatenate([N, N[s.bars].mean(axis=1), N[s.strings].mean(axis=1)])
    px = tab.to_pixels("/design/nodes", pts)
    allpts = np.concatenate([tab.to_pixels("/design/nodes", N[m[:, 0]] + f * (N[m[:, 1]] - N[m[:, 0]]))
                             for m in (s.bars, s.strings) for f in np.linspace(0, 1, 11)] + [px])
    ghosts = tab.array("/design/targets", "batched_positions", 3)
    allpts = np.concatenate([allpts, tab.to_pixels("/design/targets", ghosts)])
    left, top, right, bottom = visible_area(tab)
    grid = np.array([(x, y) for x in np.linspace(left + 40, right - 40, 12)
                     for y in np.linspace(top + 200, bottom - 40, 12)])  # below the notifications
    free = grid[np.array([np.linalg.norm(allpts - g, axis=1).min() for g in grid]) > 60]
    assert len(free), "no empty space on the canvas"
    x, y = free[0]
    tab.page.mouse.click(float(x), float(y))
    wait_until(lambda: _selection(tab.session) == ([], [], []), what="the selection cleared")


def test_after_add_string_only_the_new_string_is_selected(open_tab):
    tab = open_tab()
    framed(tab, "the arm")
    session = tab.session
    s0 = session.structure
    # a bar selected first, then two nodes: the state in which "Add string" once left the bar selected
    session.click_bar(3)
    a, b = 25, 4
    tab.click_node(a)
    tab.click_node(b)
    assert session.selected_bars == [3] and session.selected_nodes == [a, b]
    tab.button("string").click()
    wait_until(lambda: session.structure.alpha == s0.alpha + 1, what="the added string")
    wait_until(lambda: _selection(session) == ([], [], [s0.alpha]), what="the new string alone selected")
    tab.button("Delete selected members").click()
    wait_until(lambda: session.structure.alpha == s0.alpha, what="the deletion")
    assert session.structure.beta == s0.beta  # bar b4 is still there
    assert np.array_equal(session.structure.strings, s0.strings)
