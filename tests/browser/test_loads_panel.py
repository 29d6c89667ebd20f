"""The Loads and start panel in real headless Chromium: gravity switched on in the panel makes a pinned double
pendulum fall (and off again leaves it at rest); a node load added on the selected node is drawn as an arrow
from that node as the page holds it; dragging the arrow's tip with the gizmo changes the load; undo puts it
back; the scenario downloaded from the studio carries the load; a perturbation of the velocities or of the
positions is seeded, stated, keeps the bars' lengths and is what the run starts from."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest

from studio.panels.loads import ARROW_FRACTION, ARROWS, TIP

from .conftest import HANG_MS, wait_until

pytestmark = [
    pytest.mark.browser,
    pytest.mark.filterwarnings("ignore:Queued a .* on a closed connection:UserWarning"),
]

FOLDER = "Loads and start"
GRAVITY = "gravity in the run"
PLANAR_G = [0.0, -9.81, 0.0]  # m/s^2: gravity in a planar design's plane, as the panel defaults it


def _run_to_end(tab) -> np.ndarray:
    """Press Run, wait for the run to finish; (T, 3, n) its nodes."""
    session = tab.session
    tab.button("Run (restart)").click()
    wait_until(lambda: session.live is not None and session.sim_status == "done", what="the run to finish")
    return np.array(session.live.N_samples)


def test_gravity_from_the_panel_makes_the_pinned_pendulum_fall(open_tab):
    tab = open_tab()
    session, page = tab.session, tab.page
    tab.choose("Preset", "double pendulum (Sec. 2.7)")
    wait_until(lambda: session.structure.beta == 2 and session.structure.alpha == 0, what="the pendulum")
    tab.choose("run", "free response")
    duration = page.get_by_label("duration (s)", exact=True)
    duration.fill("1")
    duration.press("Enter")
    wait_until(lambda: session.run_settings["duration"] == 1.0, what="the duration")
    N0 = session.structure.N
    # without gravity the pendulum, at rest, stays where it is
    assert "gravity" not in session.run_settings
    still = _run_to_end(tab)
    assert np.abs(still - N0).max() < 1e-9
    tab.open_folder(FOLDER)
    page.get_by_label(GRAVITY, exact=True).check()
    wait_until(lambda: session.run_settings.get("gravity") is not None, what="gravity on")
    assert session.run_settings["gravity"].tolist() == PLANAR_G  # the panel's default for a planar design
    fallen = _run_to_end(tab)
    tip = fallen[:, 1, 2]  # y of n3, the free end
    assert tip.min() < N0[1, 2] - 0.3, (N0[1, 2], tip.min())  # it swings down
    assert np.abs(fallen[:, :, 0] - N0[:, [0]].T).max() < 1e-12  # the pin holds
    # the page drew it falling (the frame shown is the run's)
    wait_until(lambda: tab.node_positions()[2, 1] < N0[1, 2] - 0.05, what="the page to show it fallen")
    # off again: the setting goes, undo brings it back
    page.get_by_label(GRAVITY, exact=True).uncheck()
    wait_until(lambda: "gravity" not in session.run_settings, what="gravity off")
    assert session.undo()
    assert session.run_settings["gravity"].tolist() == PLANAR_G
    wait_until(lambda: page.get_by_label(GRAVITY, exact=True).is_checked(), what="the checkbox to follow undo")


def _drag_tip_y(tab, scale: float, pixels: float = 80.0) -> None:
    """Drag the load gizmo's y arrow by ``pixels`` along its screen direction (``scale``: the gizmo's, m)."""
    c, ax = tab.to_pixels(TIP, np.array([[0.0, 0, 0], [0, 0.45 * scale, 0]]))
    d = (ax - c) / np.linalg.norm(ax - c)
    page = tab.page
    page.mouse.move(*ax)
    page.mouse.down()
    for f in np.linspace(0, 1, 12)[1:]:
        page.mouse.move(*(ax + d * pixels * f))
    page.mouse.up()


def test_a_load_is_drawn_at_its_node_dragged_by_its_tip_undone_and_saved(open_tab, tmp_path):
    tab = open_tab()
    session, page = tab.session, tab.page
    tab.choose("Preset", "T-bar 2D (Sec. 2.8)")
    wait_until(lambda: session.structure.n == 4, what="the T-bar")
    tab.open_folder(FOLDER)
    tab.click_node(2)
    tab.button("Add load on selected nodes").click()
    # a new load: 1 N along the default gravity direction (-y in the T-bar's plane), on n3 alone
    wait_until(lambda: session.run_settings.get("external_forces") is not None, what="the load")
    W = session.run_settings["external_forces"]
    assert W[:, 2].tolist() == [0.0, -1.0, 0.0] and not W[:, [0, 1, 3]].any()
    page.get_by_text("n3: [0, -1, 0] N", exact=False).wait_for(timeout=HANG_MS)
    # the arrow, as the page holds it: from n3 (as the page draws it) to n3 + scale F; the T-bar spans
    # x, y in [-1, 1], so its size is 2 sqrt(2) m and the only load's arrow is ARROW_FRACTION of that
    scale = ARROW_FRACTION * 2 * np.sqrt(2)
    wait_until(lambda: tab.props(ARROWS, "points") is not None, what="the arrow in the page")
    arrow = tab.array(ARROWS, "points", 3)
    node = tab.node_positions()[2]
    assert np.allclose(arrow[0], node, atol=1e-6) and np.allclose(node, [1.0, 0.0, 0.0], atol=1e-6)
    assert np.allclose(arrow[1], node + scale * np.array([0.0, -1.0, 0.0]), atol=1e-5)
    page.get_by_text(f"1 N is drawn {scale:.3g} m long", exact=False).wait_for(timeout=HANG_MS)
    # the gizmo sits on the tip; dragging it up (+y, towards the node) shortens the load
    wait_until(lambda: tab.mounted(TIP), what="the gizmo on the tip")
    tip = tab.page.evaluate(f"() => window.__viserMutable.nodeRefFromName['{TIP}'].position.toArray()")
    assert np.allclose(tip, node + scale * np.array([0.0, -1.0, 0.0]), atol=1e-6)
    gizmo_scale = 0.3 * 2 * np.sqrt(2)  # the panel sizes its gizmo 0.3 of the design
    wait_until(tab.camera_still, what="a still camera")
    wait_until(tab.camera_still, what="a still camera")
    _drag_tip_y(tab, gizmo_scale)
    wait_until(lambda: session.run_settings["external_forces"][1, 2] > -0.95, what="the dragged load")
    F = session.run_settings["external_forces"][:, 2]
    assert F[1] < 0 and abs(F[0]) < 1e-3 and F[2] == 0.0, F  # along y only, still downwards
    wait_until(lambda: np.allclose(tab.array(ARROWS, "points", 3)[1], node + scale / np.linalg.norm(F) * F,
                                   atol=1e-4), what="the arrow to follow the drag")
    # the downloaded scenario carries the load and what the file format needs to run it
    tab.open_folder("Export")
    with page.expect_download(timeout=HANG_MS) as dl:
        tab.button("Scenario (JSON)").click()
    path = tmp_path / "scenario.json"
    dl.value.save_as(path)
    saved = json.loads(path.read_text())
    assert np.array_equal(np.array(saved["external_forces"]).T, session.run_settings["external_forces"])
    # undo: the load drawn before the drag again
    assert session.undo()
    assert session.run_settings["external_forces"][:, 2].tolist() == [0.0, -1.0, 0.0]
    wait_until(lambda: np.allclose(tab.array(ARROWS, "points", 3)[1], node + scale * np.array([0, -1.0, 0]),
                                   atol=1e-5), what="the arrow to follow undo")
    # removed: no arrow left in the page
    tab.button("Remove load").click()
    wait_until(lambda: "external_forces" not in session.run_settings, what="the load removed")
    wait_until(lambda: tab.props(ARROWS, "points") is None, what="the arrow to go")


def test_a_seeded_perturbation_of_the_velocities_or_the_positions_is_stated_and_runs(open_tab):
    tab = open_tab()
    session, page = tab.session, tab.page
    tab.choose("Preset", "T-bar 2D (Sec. 2.8)")
    wait_until(lambda: session.structure.n == 4, what="the T-bar")
    tab.open_folder(FOLDER)
    seed = page.get_by_label("seed", exact=True)
    seed.fill("5")
    seed.press("Enter")
    tab.button("Apply perturbation").click()
    wait_until(lambda: session.run_settings.get("initial_velocities") is not None, what="the perturbation")
    V = session.run_settings["initial_velocities"]
    assert np.isclose(np.linalg.norm(V, axis=0).max(), 0.01) and not V[2].any()  # 0.01 m/s, in the plane
    stated = re.compile(r"^start: initial velocities on n1, n2, n3, n4 \(largest 0\.01 m/s\) · "
                        r"perturbation random, seed 5, largest node speed 0\.01 m/s$")
    page.get_by_text(stated).wait_for(timeout=HANG_MS)
    # the bars keep their lengths along it: d/dt |b|^2 = 2 b . b' = 0
    s = session.structure
    for a, b in s.bars:
        assert abs(np.dot(s.N[:, b] - s.N[:, a], V[:, b] - V[:, a])) < 1e-12
    # the run starts with it (the studio projects nothing away: it is already on the constraints)
    tab.choose("run", "free response")
    run = _run_to_end(tab)
    assert np.array_equal(session.live.Nd_samples[0], V) and np.abs(run[-1] - s.N).max() > 1e-3
    tab.button("Start at rest").click()
    wait_until(lambda: "initial_velocities" not in session.run_settings, what="at rest")
    page.get_by_text("start: at rest", exact=True).wait_for(timeout=HANG_MS)
    # a position perturbation: the page draws the design where the run now starts, off its reference shape
    tab.choose("perturb the", "position")
    tab.button("Apply perturbation").click()
    wait_until(lambda: session.run_settings.get("initial_nodes") is not None, what="the offset start")
    N0 = session.run_settings["initial_nodes"]
    assert 0.009 < np.linalg.norm(N0 - s.N, axis=0).max() <= 0.0101 and not N0[2].any()
    lengths = np.linalg.norm(N0[:, s.bars[:, 1]] - N0[:, s.bars[:, 0]], axis=0)
    assert np.allclose(lengths, s.bar_lengths, rtol=1e-12, atol=0)  # the bars are rigid
    wait_until(lambda: np.allclose(tab.node_positions(), N0.T, atol=1e-6), what="the page to draw the start")
    page.get_by_text(re.compile(r"^start: offset from the reference shape on .* · perturbation random, seed 5, "
                                r"largest node offset 0\.01 m$")).wait_for(timeout=HANG_MS)
    tab.button("Start at the reference shape").click()
    wait_until(lambda: "initial_nodes" not in session.run_settings, what="the reference start")
    wait_until(lambda: np.allclose(tab.node_positions(), s.N.T, atol=1e-6), what="the page to draw it")
