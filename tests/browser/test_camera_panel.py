"""The Camera folder in real Chromium, on the thesis's experiment (Sec. 5.2.1: the cylindrical triplex under
a stereo camera, assets/triplex_height.json): the folder appears; ticking "camera feedback" writes the
scenario's camera section (the file format's) and draws the two cameras as frusta in the page's scene; undo
takes both away; the camera images appear in the panel and change as the run plays; the run's estimate is
drawn beside the true nodes, with the frame's estimation error in the folder. Screenshots in $STUDIO_SHOTS
(default: none) for a person to look at."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest

from structures import formats
from tests.browser.conftest import close_notifications, wait_until

pytestmark = pytest.mark.browser

ASSET = Path(__file__).resolve().parents[2] / "assets" / "triplex_height.json"
SHOTS = os.environ.get("STUDIO_SHOTS")  # a folder for screenshots of the folder open, images shown
FRUSTA = ("/camera/left", "/camera/right")

_IMAGES_JS = """() => Array.from(document.querySelectorAll('img'))
    .filter(i => i.naturalWidth === 400 && i.getBoundingClientRect().width > 0).map(i => i.src)"""


@pytest.fixture
def studio(tmp_path):
    """The studio opened on the triplex's height-control scenario, 1.5 s of it (overrides the conftest's)."""
    from studio.app import Studio

    d = json.loads(ASSET.read_text()) | {"duration": 1.5}
    path = tmp_path / "triplex.json"
    path.write_text(json.dumps(d))
    app = Studio(path, port=0, workspace=tmp_path / "workspace", light=True)
    yield app
    app.stop()


def _shot(tab, name: str) -> None:
    """With $STUDIO_SHOTS set: the page, seen from the side so that the cameras above the design show, with
    the Camera folder's images scrolled into the panel."""
    if not SHOTS:
        return
    rig = tab.session.live.observer.rig
    top = rig.left.center
    cam = tab.client.camera
    cam.up_direction = (0.0, 0.0, 1.0)
    h = float(top[2])
    right = np.array([1.9, 1.6, 0.0]) / np.hypot(1.9, 1.6)  # the view's right: the design goes left of the panel
    cam.look_at = tuple(np.array([0.0, 0.0, 0.45 * h]) + 0.3 * h * right)
    cam.position = tuple(np.array([2.0 * h, -2.4 * h, 1.0 * h]) + 0.3 * h * right)
    tab.page.get_by_text("show camera images", exact=True).scroll_into_view_if_needed()
    wait_until(tab.camera_still, what="the camera to stand still")
    wait_until(tab.camera_still, what="the camera to stand still")
    Path(SHOTS).mkdir(parents=True, exist_ok=True)
    tab.page.screenshot(path=str(Path(SHOTS) / name))


_TO_DESIGN_JS = """([name, pts]) => {
    const m = window.__viserMutable, o = m.nodeRefFromName[name], d = m.nodeRefFromName['/design/nodes'];
    o.updateWorldMatrix(true, false); d.updateWorldMatrix(true, false);
    const V = m.camera.position.constructor;
    return pts.map(([x, y, z]) => d.worldToLocal(o.localToWorld(new V(x, y, z))).toArray());
}"""


def _in_design_frame(tab, name: str, points) -> np.ndarray:
    """Points given in scene node ``name``'s own frame, where the page puts them in the design's frame (the
    structure's world, m: the design's nodes are drawn in it)."""
    return np.asarray(tab.page.evaluate(_TO_DESIGN_JS, [name, points]))


def _rig_now(tab):
    """The rig the tab's Camera folder draws (the run's cameras as the scenario frames them: on its start and
    where its objectives send the nodes)."""
    from studio.panels.camera import framed_points

    s = tab.session
    return s.run_settings["camera"].rig_for(framed_points(s.structure, s.run_settings, s.control))


def _shown_images(tab) -> list[str]:
    """The sources of the camera images the panel shows (400 px wide thumbnails, visible)."""
    return tab.page.evaluate(_IMAGES_JS)


def test_camera_feedback_writes_the_section_draws_the_cameras_and_undo_removes_both(open_tab, tmp_path):
    tab = open_tab()
    session = tab.session
    assert session.run_settings.get("camera") is None
    tab.open_folder("Camera")
    box = tab.page.get_by_label("camera feedback", exact=True)
    wait_until(lambda: box.is_visible(), what="the Camera folder open")
    assert not any(tab.mounted(f) for f in FRUSTA)
    box.check()
    wait_until(lambda: session.run_settings.get("camera") is not None, what="the camera section written")
    d = session.scenario_dict()["camera"]
    assert (d["rate_hz"], d["latency_s"], d["noise_px"], d["rig"]) == (60.0, 0.02, 0.5, None)
    path = tmp_path / "saved.json"
    path.write_text(json.dumps(session.scenario_dict()))
    assert formats.load_any(path).camera == session.run_settings["camera"]  # what tensegrity simulate reads
    wait_until(lambda: all(tab.mounted(f) for f in FRUSTA), what="the two frusta in the page's scene")
    # the rig's depth-error law read in the folder, at the depth of the farthest node framed (by hand from the rig)
    from structures.vision.cameras import depth_sigma
    from studio.panels.camera import framed_points

    framed = framed_points(session.structure, session.run_settings, session.control)
    far = depth_sigma(_rig_now(tab).left.to_camera(framed)[2].max(), 0.5, 1000.0, 0.25)
    depth = tab.page.get_by_text("one frame's depth error", exact=False)
    wait_until(lambda: depth.count() > 0 and f"{far * 1e3:#.3g} mm at z" in depth.first.inner_text(),
               what="the depth-error law's figure in the folder")
    # the frusta stand at the cameras above the triplex, looking down: the page maps each frustum's origin and
    # its +z (the camera's forward) to the design's frame at the camera's centre and 1 m straight below it
    for name, cam in zip(FRUSTA, _rig_now(tab).cameras):
        def placed() -> bool:  # a node is mounted a frame before its pose is applied: poll for it
            origin, ahead = _in_design_frame(tab, name, [[0.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
            return np.allclose(origin, cam.center, atol=1e-5) and np.allclose(ahead - origin, [0.0, 0.0, -1.0],
                                                                             atol=1e-5)

        wait_until(placed, what=f"{name} at the camera's centre, looking straight down")
    # undo (the Edit folder's History): the section and the cameras go
    tab.button("undo").click()
    wait_until(lambda: session.run_settings.get("camera") is None, what="undo to remove the section")
    assert "camera" not in session.scenario_dict()
    wait_until(lambda: not any(tab.mounted(f) for f in FRUSTA), what="the frusta to go")
    wait_until(lambda: not box.is_checked(), what="the box to follow the undo")


def test_the_camera_images_play_with_the_run_and_the_estimate_is_drawn_beside_the_truth(open_tab):
    tab = open_tab()
    session = tab.session
    tab.open_folder("Camera")
    tab.page.get_by_label("camera feedback", exact=True).check()
    wait_until(lambda: session.run_settings.get("camera") is not None, what="camera feedback on")
    tab.page.get_by_label("show camera images", exact=True).check()
    wait_until(lambda: len(_shown_images(tab)) == 2, what="the two camera images in the panel")
    detected = tab.page.get_by_text("left: 6 of 6 markers detected", exact=False)
    wait_until(lambda: detected.count() > 0, what="the detections counted")
    at_rest = _shown_images(tab)
    close_notifications(tab.page)
    tab.button("Run (restart)").click()
    wait_until(lambda: session.live is not None and session.live.observer is not None, what="a run with the camera")
    wait_until(lambda: _shown_images(tab) != at_rest and len(_shown_images(tab)) == 2,
               what="the images to change as the run plays")
    wait_until(lambda: tab.mounted("/camera/estimate"), what="the estimate's markers in the page")
    line = tab.page.get_by_text("estimate at t = ", exact=False)
    wait_until(lambda: line.count() > 0 and "markers seen" in line.first.inner_text(), what="the frame's error line")
    wait_until(lambda: not session.computing, what="the run to finish")
    session.pause()
    session.seek(1.0)
    k = session.frame_index()
    want = np.asarray(session.live.N_estimate[k]).T
    wait_until(lambda: np.allclose(tab.array("/camera/estimate", "batched_positions", 3), want, atol=1e-5),
               what="the page's estimate at the frame shown")
    truth = tab.node_positions()
    assert not np.allclose(truth, want, atol=1e-6)  # beside the truth, not on it
    assert np.abs(truth - want).max() < 0.01  # but within a centimetre of it
    wait_until(lambda: "t = 1.00 s" in line.first.inner_text(), what="the error line of the frame shown")
    _shot(tab, "camera_folder.png")
