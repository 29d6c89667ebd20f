"""The studio in real headless Chromium: what the page draws and holds, and what clicking, dragging,
uploading and downloading in it does to the tab's session. Every test drives the GUI as a user would
(buttons, dropdowns, sliders, clicks on scene objects projected with the page's camera) and checks
numbers on both sides: the session on the server, and the scene tree in the browser.
"""

from __future__ import annotations

import re

import numpy as np
import pytest

from structures import statics
from structures.export.colors import BAR, tension_colors, tension_range
from studio.scene import viser_rgb

from .conftest import HANG_MS, on_screen, wait_until

pytestmark = [
    pytest.mark.browser,
    # a tab closed mid-playback may get one last frame queued before viser reports the disconnect
    pytest.mark.filterwarnings("ignore:Queued a .* on a closed connection:UserWarning"),
]


def _free_nodes(s) -> list[int]:
    return [i for i in range(s.n) if i not in s.pinned]


def _duration_shown(tab) -> float | None:
    """The Simulation panel's duration field as the page shows it, s (None while it is not a number)."""
    try:
        return float(tab.page.get_by_label("duration (s)", exact=True).input_value())
    except ValueError:
        return None


def _status(tab) -> str:
    """The simulation status line as the page shows it."""
    return tab.page.get_by_text(re.compile(r"^(t = |idle: press Run)")).first.inner_text()


# ============================================================================ rendering
def test_page_renders_the_arm_with_bar_and_tension_colours(open_tab):
    tab = open_tab()
    s = tab.session.structure
    assert s.n == 29 and s.beta == 36 and s.alpha == 46  # the T2D1 arm, the default design
    # what the browser holds: every node, at the design's positions
    assert np.allclose(tab.node_positions(), s.N.T, atol=1e-6)
    assert tab.array("/design/strings", "points", 3).shape == (2 * s.alpha, 3)
    # the first frames rendered: strings and bars cover part of the white canvas
    wait_until(lambda: (tab.canvas_shot().min(axis=2) < 245).sum() > 5000, what="the arm drawn on the canvas")
    img = tab.canvas_shot().astype(int)
    px = img.reshape(-1, 3)
    # strings: the arm at rest is prestressed, so every string has a tension colour (viridis, not grey)
    tension = statics.force_densities(s) * s.string_lengths
    assert np.all(tension > 0)
    cols = tension_colors(tension, tension_range(tension))
    assert not np.any(np.all(cols == cols[:, :1], axis=1)), "a string is coloured grey"
    sent = tab.array("/design/strings", "colors", 3)[::2]
    assert np.array_equal(sent, viser_rgb(cols))  # what the page got: the tension colours, linearised
    want = on_screen(cols)
    ink = px[px.min(axis=1) < 245]  # what is drawn (the background is white)
    dist = np.abs(ink[:, None, :] - want[None]).max(axis=2)  # (drawn pixels, strings)
    close = dist.min(axis=1) <= 8
    matched = np.unique(dist[close].argmin(axis=1))
    assert close.sum() >= 200, f"only {close.sum()} pixels in the strings' tension colours"
    assert len(np.unique(want[matched], axis=0)) >= 4, "too few distinct tension colours on screen"
    # bars: BAR (70, 70, 78), lit -> grey with the same slight blue cast, over a range of shades
    assert np.array_equal(tab.array("/design/bars", "batched_colors", 3), np.tile(viser_rgb(BAR), (s.beta, 1)))
    r, g, b = px.T
    bar_like = (np.abs(r - g) <= 3) & (b - r >= 3) & (b - r <= 16) & (r >= 35) & (r <= 215)
    assert bar_like.sum() >= 1500, f"only {bar_like.sum()} bar-coloured pixels"
    shades = r[bar_like]
    assert np.percentile(shades, 90) - np.percentile(shades, 10) >= 15, "bars are not shaded"
    assert BAR[2] > BAR[0]  # the cast the test relies on
    # the background is the page's light grey/white, not covered by an environment map
    assert (px.min(axis=1) >= 245).mean() > 0.8


# ============================================================================ presets
def test_preset_and_k_slider_rebuild_the_scene(open_tab):
    tab = open_tab()
    session = tab.session
    tab.choose("Preset", "T_kD_1 (Sec. 4.1)")
    wait_until(lambda: session.structure.name.startswith("T2D1 (2D"), what="the T_kD_1 preset")
    n2 = session.structure.n
    wait_until(lambda: tab.node_positions().shape[0] == n2, what="the browser's nodes to follow")
    P2 = tab.node_positions()
    assert np.allclose(P2, session.structure.N.T, atol=1e-6)
    assert tab.array("/design/bars", "batched_positions", 3).shape[0] == session.structure.beta
    # k = 2 -> 3 on the slider (keyboard on its thumb, as a user would)
    tab.open_folder("T_kD_1 parameters")
    row = tab.page.get_by_text("k (stages)", exact=True).locator("xpath=ancestor::div[2]")
    row.get_by_role("slider").focus()
    tab.page.keyboard.press("ArrowRight")
    wait_until(lambda: session.structure.name.startswith("T3D1"), what="k = 3")
    n3 = session.structure.n
    assert n3 > n2
    wait_until(lambda: tab.node_positions().shape[0] == n3, what="the browser's nodes to follow k")
    P3 = tab.node_positions()
    assert np.allclose(P3, session.structure.N.T, atol=1e-6)
    assert np.ptp(P3[:, 0]) > np.ptp(P2[:, 0]) + 0.1  # one stage longer
    assert len(tab.array("/design/strings", "points", 3)) == 2 * session.structure.alpha


# ============================================================================ simulation
def test_run_plays_and_pause_freezes_the_frame(open_tab):
    tab = open_tab()
    session = tab.session
    # a run long enough that playback cannot run out before the pause below, however slow the machine
    session.run_settings["duration"] = 60.0  # the Simulation panel follows it (as after loading a file)
    wait_until(lambda: tab.session is session and _duration_shown(tab) == 60.0, what="the panel to show 60 s")
    P0 = tab.node_positions()
    tab.button("Run (restart)").click()
    wait_until(lambda: session.play_t > 0.6, what="playback time to advance")
    assert session.computed_t() >= session.play_t > 0
    P1 = tab.node_positions()
    wait_until(lambda: session.play_t > 1.2, what="playback time to advance further")
    P2 = tab.node_positions()
    assert np.abs(P1 - P0).max() > 1e-3 and np.abs(P2 - P1).max() > 1e-3, "nodes did not move in the page"
    # the status line reports the simulation time and advances
    t_a = float(re.search(r"t = ([\d.]+) s", wait_until(lambda: _status(tab) if "computed" in _status(tab)
                                                       else None)).group(1))
    wait_until(lambda: float(re.search(r"t = ([\d.]+) s", _status(tab)).group(1)) > t_a + 0.2,
               what="the status line's time to advance")
    # pause: the playback time and the page's nodes stay put
    pause = tab.button("pause")
    pause.scroll_into_view_if_needed()
    t_click = session.play_t
    pause.click()
    wait_until(lambda: not session.playing, what="pause")
    t_paused = session.play_t
    assert t_click <= t_paused < session.horizon * session.live.dt  # paused, not run out
    # the page settles on the paused frame (frames already sent arrive) ...
    still = session.live.N_samples[session.frame_index()].T
    wait_until(lambda: np.allclose(tab.node_positions(), still, atol=1e-6), what="the page to show the paused frame")
    Pp = tab.node_positions()
    # ... and stays there while the simulation computes ahead: a second of the run's time is computed (the
    # playback thread ticked throughout) or the run finishes
    t_computed = session.computed_t()
    wait_until(lambda: session.computed_t() >= t_computed + 1.0 or not session.computing,
               what="the simulation to compute ahead while paused")
    assert session.play_t == t_paused and not session.playing
    assert np.array_equal(tab.node_positions(), Pp)
    assert session.computed_t() >= t_paused


# ============================================================================ editing
def test_click_nodes_add_string_pin_delete_and_undo(open_tab):
    tab = open_tab()
    session = tab.session
    s0 = session.structure
    a, b = 25, 4  # two free nodes of the arm with no member between them
    assert a in _free_nodes(s0) and b in _free_nodes(s0)
    pairs = {tuple(sorted(m)) for m in np.vstack([s0.strings, s0.bars]).tolist()}
    assert (min(a, b), max(a, b)) not in pairs
    tab.click_node(a)
    tab.click_node(b)
    assert session.selected_nodes == [a, b]
    tab.page.get_by_role("button", name="string", exact=True).click()
    wait_until(lambda: session.structure.alpha == s0.alpha + 1, what="the added string")
    s1 = session.structure
    assert sorted(s1.strings[-1]) == sorted([a, b])
    assert s1.rest_length[-1] == pytest.approx(np.linalg.norm(s0.N[:, a] - s0.N[:, b]))
    wait_until(lambda: len(tab.array("/design/strings", "points", 3)) == 2 * s1.alpha,
               what="the page's strings")
    seg = tab.array("/design/strings", "points", 3)[-2:]
    assert np.allclose(sorted(seg.tolist()), sorted([s0.N[:, a].tolist(), s0.N[:, b].tolist()]), atol=1e-6)

    # pin a node: click it, then the pin button; the page draws it larger
    c = 10
    tab.click_node(c)
    tab.button("Pin / unpin selected nodes").click()
    wait_until(lambda: c in session.structure.pinned, what="the pin")
    r_free = tab.array("/design/nodes", "batched_scales", 1)[a, 0]
    wait_until(lambda: tab.array("/design/nodes", "batched_scales", 1)[c, 0] > 1.5 * r_free,
               what="the pinned node drawn larger")
    assert session.structure.alpha == s1.alpha

    # delete a string picked from the list
    s2 = session.structure
    tab.choose("Select string", f"s1: {s2.labels[s2.strings[0, 0]]}-{s2.labels[s2.strings[0, 1]]}")
    wait_until(lambda: session.selected_strings == [0], what="the string selection")
    tab.button("Delete selected members").click()
    wait_until(lambda: session.structure.alpha == s2.alpha - 1, what="the deletion")
    assert np.array_equal(session.structure.strings, s2.strings[1:])
    wait_until(lambda: len(tab.array("/design/strings", "points", 3)) == 2 * (s2.alpha - 1))

    # undo twice: the deletion, then the pin
    undo = tab.page.get_by_role("button", name="undo", exact=True)
    undo.click()
    wait_until(lambda: session.structure.alpha == s2.alpha, what="undo of the deletion")
    assert np.array_equal(session.structure.strings, s2.strings)
    undo.click()
    wait_until(lambda: c not in session.structure.pinned, what="undo of the pin")
    assert session.structure.alpha == s1.alpha
    assert len(session.history) == 1 and len(session.future) == 2
    wait_until(lambda: len(tab.array("/design/strings", "points", 3)) == 2 * s1.alpha)


# ============================================================================ objectives
def test_objective_gizmo_drag_moves_the_target_and_diagnostics_update(open_tab):
    tab = open_tab()
    session, page = tab.session, tab.page
    node = 25
    tab.button("Remove all objectives").click()  # the arm's deployment: the form starts afresh (xy minjerk)
    wait_until(lambda: session.control is None, what="no objectives")
    tab.click_node(node)
    tab.button("Add objective").click()
    wait_until(lambda: session.control and session.control["objectives"][0]["nodes"] == [node],
               what="the objective")
    o = session.control["objectives"][0]
    assert o["axes"] == "xy" and o["kind"] == "position"
    target0 = np.array(o["target"], dtype=float)
    assert np.allclose(target0, [session.structure.N[:2, node]])
    wait_until(lambda: tab.mounted("/objective/target"), what="the gizmo")
    # the ghost of the target: on the node itself before the drag
    N = session.structure.N
    wait_until(lambda: tab.props("/design/targets", "batched_positions") is not None, what="the ghost")
    assert np.allclose(tab.array("/design/targets", "batched_positions", 3), [N[:, node]], atol=1e-6)

    # diagnostics of this objective: one node, two axes -> two objective rows; the program is feasible
    page.get_by_role("button", name="Check (diagnostics)").click()
    page.get_by_text("objective rows j*h: 2").wait_for(timeout=HANG_MS)
    page.get_by_text(re.compile(r"program \(Eq\. 3\.28\) at t = 0: feasible")).wait_for(timeout=HANG_MS)

    # drag the gizmo's x arrow: project the gizmo's origin and a point along its x axis to pixels
    c, tip = tab.to_pixels("/objective/target", np.array([[0.0, 0, 0], [0.3, 0, 0]]))
    d = (tip - c) / np.linalg.norm(tip - c)
    grab = c + d * 0.75 * np.linalg.norm(tip - c) * (0.5 / 0.3) * 0.6  # on the arrow's shaft
    page.mouse.move(*grab)
    page.mouse.down()
    for f in np.linspace(0, 1, 12)[1:]:
        page.mouse.move(*(grab + d * 120 * f))
    page.mouse.up()
    wait_until(lambda: not np.allclose(np.array(session.control["objectives"][0]["target"]), target0),
               what="the dragged target")
    target1 = np.array(session.control["objectives"][0]["target"], dtype=float)
    assert target1[0, 0] - target0[0, 0] > 0.05, (target0, target1)  # moved along +x
    assert abs(target1[0, 1] - target0[0, 1]) < 0.02  # ... and only along x
    # the ghost in the page moved with it (x and y from the target, z the node's)
    want = [target1[0, 0], target1[0, 1], N[2, node]]
    wait_until(lambda: np.allclose(tab.array("/design/targets", "batched_positions", 3), [want], atol=1e-5),
               what="the ghost to follow the target")
    # diagnostics again, for the moved target
    page.get_by_role("button", name="Check (diagnostics)").click()
    page.get_by_text("objective rows j*h: 2").wait_for(timeout=HANG_MS)


# ============================================================================ files
def test_glb_download_and_malformed_upload(open_tab, tmp_path):
    trimesh = pytest.importorskip("trimesh")
    tab = open_tab()
    session, page = tab.session, tab.page
    s = session.structure
    tab.open_folder("Export")
    with page.expect_download(timeout=HANG_MS) as dl:
        page.get_by_role("button", name="GLB", exact=True).click()
    path = tmp_path / dl.value.suggested_filename
    dl.value.save_as(path)
    assert path.name == "frame.glb" and path.stat().st_size > 1000
    scene = trimesh.load(path, force="scene")
    names = list(scene.geometry)
    assert sum(k.startswith("bar_") for k in names) == s.beta
    assert sum(k.startswith("string_") for k in names) == s.alpha
    assert sum(k.startswith("node_") for k in names) == s.n
    # glTF is y up: (x, y, z) of the design -> (x, z, -y); the mesh spans the nodes plus at most a radius
    Y = np.stack([s.N[0], s.N[2], -s.N[1]])
    lo, hi = scene.bounds
    assert np.all(lo <= Y.min(axis=1) + 1e-6) and np.all(hi >= Y.max(axis=1) - 1e-6)
    assert np.all(lo >= Y.min(axis=1) - 0.05) and np.all(hi <= Y.max(axis=1) + 0.05), (scene.bounds, Y)

    # a malformed upload: a notification, and the design stays as it was
    history = len(session.history)
    page.locator("input[type=file]").set_input_files(
        files=[{"name": "broken.json", "mimeType": "application/json", "buffer": b'{"nodes": [1, 2,'}])
    page.get_by_text("upload refused").wait_for(timeout=HANG_MS)
    page.get_by_text(re.compile(r"broken\.json: invalid JSON at line 1")).wait_for(timeout=HANG_MS)
    assert session.structure is s and len(session.history) == history
    assert tab.node_positions().shape == (s.n, 3)
    # well-formed JSON that is no structure: refused with the structure's reason, design unchanged
    page.locator("input[type=file]").set_input_files(
        files=[{"name": "empty.json", "mimeType": "application/json", "buffer": b'{"format": "nothing"}'}])
    wait_until(lambda: page.get_by_text("upload refused").count() >= 2, what="the second refusal")
    assert session.structure is s and len(session.history) == history


# ============================================================================ tabs
def test_two_tabs_have_independent_sessions(open_tab):
    a = open_tab()
    b = open_tab()
    assert a.session is not b.session
    b.choose("Preset", "T-bar 2D (Sec. 2.8)")
    wait_until(lambda: b.session.structure.n == 4, what="tab B's preset")
    wait_until(lambda: b.node_positions().shape[0] == 4, what="tab B's page")
    a.button("Run (restart)").click()
    wait_until(lambda: a.session.play_t > 0.5, what="tab A's run")
    PA, PB = a.node_positions(), b.node_positions()
    assert a.session.structure.n == 29 and PA.shape == (29, 3)
    wait_until(lambda: np.abs(a.node_positions() - PA).max() > 1e-4, what="tab A's page to play")
    assert np.array_equal(b.node_positions(), PB)  # B idle, untouched
    assert b.session.live is None and not b.session.playing and b.session.play_t == 0.0
    assert a.session.live is not None and a.session.playing
    assert _status(b).startswith("idle")
    assert _status(a).startswith("t = ")


def test_click_a_string_selects_it(open_tab):
    """Strings are one line-segments object (not clickable in viser): a see-through batched cylinder per
    string takes the click, so clicking a string selects it (and the page colours it amber)."""
    tab = open_tab()
    session = tab.session
    s = session.structure
    # a string whose midpoint is not hidden behind a bar or node: try them in turn until one selects
    mids = 0.5 * (s.N[:, s.strings[:, 0]] + s.N[:, s.strings[:, 1]]).T
    pixels = tab.to_pixels("/design/strings", mids)
    for j in range(s.alpha):
        x, y = pixels[j]
        tab.page.mouse.click(float(x), float(y))
        try:
            wait_until(lambda: session.selected_strings, 5.0)  # this string missed: try the next
        except AssertionError:
            continue
        break
    assert len(session.selected_strings) == 1
    k = session.selected_strings[0]
    cols = tab.array("/design/strings", "colors", 3)  # (2 alpha, 3) per end
    from studio.scene import SELECTED, viser_rgb

    wait_until(lambda: np.all(tab.array("/design/strings", "colors", 3)[2 * k] == viser_rgb(SELECTED)),
               what="the selected string to turn amber")
    assert cols.shape[0] == 2 * s.alpha
