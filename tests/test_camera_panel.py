"""The Camera folder without a browser (studio/panels/camera.py): camera feedback on and off written as the
scenario's ``camera`` section through the session (saved, loaded back by the file parser, undone, refused with
the field named), the rig's fields, the frusta at the run's cameras, a studio run with camera feedback that is
the run ``tensegrity simulate`` makes of the saved scenario, its estimate drawn beside the truth with the
frame's error, and the camera images of the frame shown. (tests/browser/test_camera_panel.py drives the same
through real Chromium; tests/test_camera_view.py the drawing's pure parts.)"""

from __future__ import annotations

import json
import math
import types
from pathlib import Path

import numpy as np
import pytest

from structures import formats, presets
from structures.simulate import simulate
from structures.vision.feedback import CameraSettings, RigSettings
from studio.panels import Context
from studio.panels import camera as panel
from studio.session import Session, run_settings_of
from tests.browser.conftest import wait_until  # polls a condition; its timeout only bounds a hang
from tests.conftest import recording_session

ASSET = Path(__file__).resolve().parents[1] / "assets" / "triplex_height.json"


def _triplex(server, tmp_path, duration: float = 0.3) -> Session:
    sc = formats.load_any(ASSET)
    run = run_settings_of(sc) | {"duration": duration}
    return recording_session(server, tmp_path, sc.structure, sc.control, run)


@pytest.fixture
def triplex(server, tmp_path):
    sess = _triplex(server, tmp_path)
    yield sess
    sess.close()


def _panel(server, sess: Session) -> panel.CameraPanel:
    return panel.build(Context(session=sess, client=types.SimpleNamespace(gui=server.gui, scene=server.scene)))


def _saved(sess: Session, tmp_path: Path) -> formats.Scenario:
    """The session's scenario written as the studio saves it, read back by the file parser."""
    path = tmp_path / "saved.json"
    path.write_text(json.dumps(sess.scenario_dict()))
    return formats.load_any(path)


# ---------------------------------------------------------------------------- the section
def test_the_feedback_box_writes_the_camera_section_and_undo_removes_it(server, triplex, tmp_path):
    p = _panel(server, triplex)
    assert "camera" not in triplex.scenario_dict() and not p.feedback.value
    p.feedback.value = True  # viser calls on_update for a server-side set too: the user's tick
    assert triplex.run_settings["camera"] == CameraSettings()
    d = triplex.scenario_dict()["camera"]
    want = {"rate_hz": 60.0, "latency_s": 0.02, "control_hz": None, "noise_px": 0.5, "images": True, "rig": None,
            "calibration": None, "style": {}, "seed": 0}  # the contract's defaults, as a file holds them
    assert {k: d.get(k, "absent") for k in want} == want
    assert _saved(triplex, tmp_path).camera == CameraSettings()  # what tensegrity simulate reads
    assert triplex.undo()
    assert "camera" not in triplex.scenario_dict() and not p.feedback.value  # the box follows the undo
    assert triplex.redo() and p.feedback.value and triplex.run_settings["camera"] == CameraSettings()
    p.feedback.value = False
    assert "camera" not in triplex.scenario_dict()


def test_the_fields_write_the_section_in_its_units(server, triplex, tmp_path):
    p = _panel(server, triplex)
    p.feedback.value = True
    p.rate.value = 120.0
    p.latency.value = 35.0  # ms
    p.noise.value = 1.5
    p.baseline.value = 0.3
    p.render.value = False  # the fast model: projections plus pixel noise
    cam = _saved(triplex, tmp_path).camera
    assert (cam.rate_hz, cam.latency_s, cam.noise_px, cam.images) == (120.0, 0.035, 1.5, False)
    # the height stayed the framed one: the rig keeps framing the structure (no rig.height written)
    assert cam.rig == RigSettings(baseline=0.3)
    p.height.value = 0.8
    cam = _saved(triplex, tmp_path).camera
    assert cam.rig == RigSettings(baseline=0.3, height=0.8)
    # the frusta stand where the run's cameras will: 0.8 m above the start's highest node, 0.3 m apart
    top = float(np.max(np.asarray(triplex.run_settings["initial_nodes"])[2]))
    z = [float(f.position[2]) for f in p.overlay.frusta]
    assert z == pytest.approx([top + 0.8] * 2)
    assert abs(p.overlay.frusta[1].position[0] - p.overlay.frusta[0].position[0]) == pytest.approx(0.3)
    assert len(triplex.history) == 7  # one undoable step per change


def test_the_folder_states_the_depth_error_law_of_the_rig_and_follows_its_height(server, triplex):
    """The rig framed on the triplex height scenario: one frame's depth error by the law at its nodes' depths;
    raised 1 m higher, the figure grows as z^2 (about 5x at z 1.5 m against 0.7 m)."""
    from structures.vision.cameras import depth_sigma

    p = _panel(server, triplex)
    p.feedback.value = True
    rig, frame = panel._rig(p, triplex)
    z = rig.left.to_camera(frame)[2]
    far = depth_sigma(z.max(), 0.5, 1000.0, 0.25)
    shown = (lambda text: panel.md_text(text) in p.depth.content)  # the folder's markdown escapes the text
    assert shown("one frame's depth error") and shown(f"{far * 1e3:#.3g} mm at z")
    p.height.value = float(p.height.value) + 1.0
    rig, frame = panel._rig(p, triplex)
    far_high = depth_sigma(rig.left.to_camera(frame)[2].max(), 0.5, 1000.0, 0.25)
    assert far_high > 3 * far and shown(f"{far_high * 1e3:#.3g} mm at z")


def test_a_value_the_section_refuses_is_named_and_changes_nothing(server, triplex):
    p = _panel(server, triplex)
    p.feedback.value = True
    before = triplex.run_settings["camera"]
    p.rate.value = 5000.0  # more than a camera's 1000 Hz
    title, body, error = triplex.messages[-1]
    assert error and body.startswith("camera.rate_hz: ") and "5000" in body and "\n" not in body
    assert triplex.run_settings["camera"] is before
    assert p.rate.value == 60.0  # the field shows the session's value again


def test_feedback_without_objectives_is_refused(server, tmp_path):
    sess = recording_session(server, tmp_path, presets.build("triplex"), None,
                             {"duration": 0.3, "dt": 0.01, "closed_loop": False})
    try:
        p = _panel(server, sess)
        p.feedback.value = True
        assert "camera" not in sess.run_settings and not p.feedback.value
        title, body, error = sess.messages[-1]
        assert error and "add an objective first" in body and "assets/triplex_height.json" in body
    finally:
        sess.close()


def test_a_free_response_run_keeps_the_section_out_of_the_file(server, triplex, tmp_path):
    p = _panel(server, triplex)
    p.feedback.value = True
    triplex.run_settings["closed_loop"] = False  # the Simulation folder's "free response"
    saved = triplex.scenario_dict()
    assert "camera" not in saved and "control" not in saved  # camera feedback acts through the controller
    formats.scenario_from_dict(saved)  # and the file is valid
    panel._refresh(p, triplex)
    assert "free response" in p.error.content


# ---------------------------------------------------------------------------- a run with camera feedback
def test_a_studio_run_with_camera_feedback_is_the_one_simulate_makes(server, triplex, tmp_path):
    p = _panel(server, triplex)
    p.feedback.value = True
    sc = _saved(triplex, tmp_path)
    assert triplex.start()
    wait_until(lambda: not triplex.computing, what="the run to finish")
    assert triplex.sim_status == "done"
    live = triplex.live
    assert live.observer is not None and len(live.N_estimate) == len(live.t)
    traj = simulate(sc.structure, **sc.simulate_kwargs())
    est = np.array(live.N_estimate)
    assert est.shape == traj.extra["N_estimate"].shape
    assert np.allclose(est, traj.extra["N_estimate"], atol=1e-9)  # the same frames, noise and estimator
    assert np.allclose(np.array(live.N_samples), traj.N, atol=1e-9)
    # the estimate is not the truth (it is a camera's), but near it
    err = np.linalg.norm(est - traj.N, axis=1)[:, 3:]
    assert 0 < err.max() < 0.01


def test_the_estimate_is_drawn_beside_the_truth_with_the_frames_error(server, triplex):
    p = _panel(server, triplex)
    p.feedback.value = True
    assert triplex.start()
    wait_until(lambda: not triplex.computing, what="the run to finish")
    triplex.pause()
    triplex.seek(0.2)
    k = triplex.frame_index()
    live = triplex.live
    E, T = live.N_estimate[k], live.N_samples[k]
    assert np.allclose(p.overlay.estimate.batched_positions, E.T, atol=1e-6) and p.overlay.estimate.visible
    assert not np.allclose(E, T)  # two sets of markers, apart
    panel._refresh(p, triplex)
    d = np.sqrt(((E - T) ** 2).sum(axis=0))[3:]  # the free nodes n4-n6
    worst = 3 + int(np.argmax(d))
    want = (f"estimate at t = {live.t[k]:.2f} s: error rms {math.sqrt(np.mean(d ** 2)) * 1e3:#.3g} mm, max "
            f"{d.max() * 1e3:#.3g} mm (n{worst + 1}) · {int(np.sum(live.seen[k]))} of 6 markers seen")
    assert p.error.content == panel.md_text(want)
    triplex.stop()  # at rest: no estimate drawn
    assert not p.overlay.estimate.visible


def test_a_lost_camera_loop_is_said_in_words_once_and_a_good_run_says_nothing(server, tmp_path):
    """A camera too slow and too late for the triplex (10 Hz, 300 ms, 20 px): the run diverges at 1.10 s. The
    folder says the camera loop was lost, with the estimate's error at the end, and notifies once; a run with
    the default camera does neither."""
    sc = formats.load_any(ASSET)
    camera = CameraSettings(rate_hz=10.0, latency_s=0.3, noise_px=20.0, images=False, process_noise=100.0)
    sess = recording_session(server, tmp_path, sc.structure, sc.control,
                             run_settings_of(sc) | {"duration": 2.0, "camera": camera})
    try:
        p = _panel(server, sess)
        assert sess.start()
        wait_until(lambda: not sess.computing, what="the run to end")
        assert sess.live.status.startswith("diverged")
        panel._refresh(p, sess)
        panel._refresh(p, sess)  # the refresher runs 5 times a second: one notification a run
        lost = [m for m in sess.messages if m[0] == "camera loop lost"]
        assert len(lost) == 1 and lost[0][2]
        assert lost[0][1].startswith("camera loop lost: the run diverged at t = 1.10 s while the controller acted on "
                                     "an estimate ") and "markers seen" in lost[0][1]
        assert panel.md_text("camera loop lost: the run diverged at t = 1.10 s") in p.error.content
        sess.set_run_fields({"camera": CameraSettings(images=False)}, "camera feedback")  # a camera that keeps it
        assert sess.start()
        wait_until(lambda: not sess.computing, what="the second run to end")
        assert sess.live.status == "ok"
        panel._refresh(p, sess)
        assert panel.md_text("camera loop lost") not in p.error.content
        assert [m for m in sess.messages if m[0] == "camera loop lost"] == lost  # no new notification
    finally:
        sess.close()


def test_the_frusta_are_the_runs_cameras(server, triplex):
    p = _panel(server, triplex)
    assert p.overlay.frusta == []  # feedback off, nothing asked: no cameras in the scene
    p.show_cameras.value = True
    assert len(p.overlay.frusta) == 2
    p.show_cameras.value = False
    p.feedback.value = True
    assert len(p.overlay.frusta) == 2  # always drawn while feedback is on
    assert triplex.start()
    wait_until(lambda: not triplex.computing, what="the run to finish")
    for f, cam in zip(p.overlay.frusta, triplex.live.observer.rig.cameras):
        assert np.allclose(f.position, cam.center)


# ---------------------------------------------------------------------------- the images
def test_the_images_show_the_frame_shown_and_follow_it(server, triplex):
    p = _panel(server, triplex)
    p.show_images.value = True
    assert all(h.visible for h in p.images)
    panel._refresh(p, triplex)
    assert p.renders == 1
    first = [h.image.copy() for h in p.images]
    assert first[0].shape == (225, 400, 3) and first[0].max() > first[0].min()
    assert p.detections.content == panel.md_text("left: 6 of 6 markers detected · right: 6 of 6 markers detected")
    panel._refresh(p, triplex)
    assert p.renders == 1  # the same frame: not rendered again
    N = np.array(triplex.structure.N)
    N[:, 3:] += np.array([[0.03], [0.0], [0.0]])  # the top moved 3 cm along x
    triplex.view.N = N
    panel._refresh(p, triplex)
    assert p.renders == 2 and not np.array_equal(p.images[0].image, first[0])
    p.show_images.value = False
    assert not any(h.visible for h in p.images)


def test_the_images_of_a_run_are_taken_by_the_runs_cameras(server, triplex):
    p = _panel(server, triplex)
    p.show_images.value = True
    panel._refresh(p, triplex)
    p.feedback.value = True
    assert triplex.start()
    wait_until(lambda: not triplex.computing, what="the run to finish")
    triplex.pause()
    triplex.seek(0.25)
    panel._refresh(p, triplex)  # the rig is now the run's own (another object than the settings' preview)
    assert p.rig is triplex.live.observer.rig and p.renders == 2
    # the run's estimate crossed in the images (blue), at the projections of the estimated nodes
    rgb = p.images[0].image
    assert ((rgb[:, :, 2] > 150) & (rgb[:, :, 0] < 120) & (rgb[:, :, 1] < 200)).sum() > 10
    assert p.detections.content == panel.md_text("left: 6 of 6 markers detected · right: 6 of 6 markers detected")


@pytest.mark.parametrize("field,value,named", [("height", math.nan, "camera.rig.height"),
                                               ("baseline", math.inf, "camera.rig.baseline"),
                                               ("latency", 5000.0, "camera.latency_s"),
                                               ("noise", -1.0, "camera.noise_px")])
@pytest.mark.parametrize("on", [False, True])
def test_figures_a_crafted_client_sends_are_refused_in_one_line(server, triplex, field, value, named, on):
    """A page bypassing the number boxes' bounds (a crafted websocket message) sends NaN, inf or out-of-range
    figures: each is refused naming the section's field, the section (or the draft) is kept, and the cameras
    stay where they were."""
    p = _panel(server, triplex)
    p.show_cameras.value = True
    p.feedback.value = on
    before = (triplex.run_settings.get("camera"), p.draft)
    where = [f.position.copy() for f in p.overlay.frusta]
    getattr(p, field).value = value
    title, body, error = triplex.messages[-1]
    assert error and body.startswith(f"{named}: ") and "\n" not in body
    assert (triplex.run_settings.get("camera"), p.draft) == before
    assert len(where) == 2 and [f.position.tolist() for f in p.overlay.frusta] == [w.tolist() for w in where]
    assert math.isfinite(getattr(p, field).value)  # the field shows the value in force again


def test_a_scenario_file_with_a_camera_section_opens_with_feedback_on(server, tmp_path):
    d = json.loads(ASSET.read_text()) | {"duration": 0.3, "camera": {"rate_hz": 30, "latency_s": 0.05,
                                                                      "rig": {"height": 0.6, "baseline": 0.2}}}
    sc = formats.scenario_from_dict(d, ASSET.parent)
    sess = recording_session(server, tmp_path, sc.structure, sc.control, run_settings_of(sc))
    try:
        p = _panel(server, sess)
        assert p.feedback.value and (p.rate.value, p.latency.value, p.baseline.value, p.height.value) == (
            30.0, 50.0, 0.2, 0.6)
        assert len(p.overlay.frusta) == 2
        assert sess.scenario_dict()["camera"]["rig"]["height"] == 0.6  # saved back as it was read
    finally:
        sess.close()
