"""The closed loop on the camera's estimate (structures.vision.feedback, the scenario's "camera" section).

The schedule is checked against an estimator fed by hand (frames of the true state, available only from
t_k + latency), the noise-free fast camera against perfect state feedback, bad sections against one-line
errors, and the records against a save and load.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from structures.formats import load_scenario, save_scenario, scenario_from_dict, scenario_to_dict
from structures.model import StructureError
from structures.simulate import LiveRun, Trajectory, simulate
from structures.vision.cameras import depth_sigma
from structures.vision.feedback import CameraObserver, CameraSettings, RigSettings
from structures.vision.tracking import Tracker, TrackerSettings
from tests.helpers import assert_user_error, run

ASSETS = Path(__file__).resolve().parent.parent / "assets"


def _triplex(duration: float = 1.0, camera: dict | None = None, **changes) -> dict:
    """The triplex height scenario (V3's asset) as a dict, shortened, with a camera section."""
    d = json.loads((ASSETS / "triplex_height.json").read_text())
    d["duration"] = duration
    if camera is not None:
        d["camera"] = camera
    d.update(changes)
    return d


def _run(d: dict) -> Trajectory:
    sc = scenario_from_dict(d, ASSETS)
    return simulate(sc.structure, **sc.simulate_kwargs())


def _tracking_rms(traj: Trajectory) -> float:
    """RMS over samples of the largest objective error |N - Ybar| (the coordinates the objectives set), m."""
    ref = traj.extra["reference"]
    e = np.where(np.isfinite(ref), traj.N - ref, 0.0)
    return float(np.sqrt(np.mean(np.linalg.norm(e, axis=1).max(axis=1) ** 2)))


# ---------------------------------------------------------------------------------------------- the section
def test_the_camera_section_round_trips_through_the_file_format(tmp_path):
    d = _triplex(camera={"rate_hz": 30, "latency_s": 0.05, "control_hz": 50, "noise_px": 0.2, "images": False,
                         "rig": {"height": 0.6, "baseline": 0.2}, "style": {"noise": 2.0, "blur_px": 0.5},
                         "seed": 7, "process_noise": 0.02})
    sc = scenario_from_dict(d, ASSETS)
    assert sc.camera == CameraSettings(rate_hz=30, latency_s=0.05, control_hz=50, noise_px=0.2, images=False,
                                       rig=RigSettings(height=0.6, baseline=0.2),
                                       style={"noise": 2.0, "blur_px": 0.5}, seed=7, process_noise=0.02)
    written = scenario_to_dict(sc)["camera"]
    assert written["rig"] == {"height": 0.6, "baseline": 0.2, "focal_px": 1000.0, "width": 1280, "height_px": 720,
                             "target": None}
    save_scenario(sc, tmp_path / "s.json")
    assert load_scenario(tmp_path / "s.json").camera == sc.camera
    # an empty section is camera feedback with the defaults; none (or null) is the exact state
    assert scenario_from_dict(_triplex(camera={}), ASSETS).camera == CameraSettings()
    assert scenario_from_dict(_triplex(camera=None), ASSETS).camera is None
    assert "camera" not in scenario_to_dict(scenario_from_dict(_triplex(), ASSETS))


def test_a_rig_placed_over_a_target_looks_down_on_it():
    sc = scenario_from_dict(_triplex(camera={"rig": {"height": 2.0, "target": [1.0, -0.5, 0.1], "baseline": 0.4}}),
                            ASSETS)
    rig = sc.camera.rig_for(sc.start_nodes)
    np.testing.assert_allclose(rig.left.center, [0.8, -0.5, 2.1], atol=1e-12)
    np.testing.assert_allclose(rig.right.center, [1.2, -0.5, 2.1], atol=1e-12)
    uv, depth = rig.left.project(np.array([[0.8], [-0.5], [0.1]]))  # straight below the left lens
    np.testing.assert_allclose(uv[0], [rig.left.intrinsics.cx, rig.left.intrinsics.cy], atol=1e-9)
    assert depth[0] == pytest.approx(2.0)


BAD_SECTIONS = [
    ({"rig": {"target": [0, 0, 0]}}, "camera.rig.target: give the rig's height above it too"),
    ({"rig": {"height": 1, "target": [0, 0]}}, "camera.rig.target: expected [x, y, z] in m, got [0, 0]"),
    ({"rate_hz": -3}, "camera.rate_hz: must be > 0 and <= 1000 Hz, got -3"),
    ({"rate_hz": 5000}, "camera.rate_hz: must be > 0 and <= 1000 Hz, got 5000"),
    ({"rate_hz": "60"}, "camera.rate_hz: must be > 0 and <= 1000 Hz, got '60'"),
    ({"latency_s": -0.01}, "camera.latency_s: must be >= 0 and <= 1 s, got -0.01"),
    ({"latency_s": 1e300}, "camera.latency_s: must be >= 0 and <= 1 s"),
    ({"control_hz": 0}, "camera.control_hz: must be > 0"),
    ({"noise_px": -0.5}, "camera.noise_px: must be >= 0 and <= 50 px, got -0.5"),
    ({"images": "yes"}, "camera.images: expected true or false, got 'yes'"),
    ({"seed": -1}, "camera.seed: must be a whole number in 0..4294967295, got -1"),
    ({"seed": 1.5}, "camera.seed: must be a whole number"),
    ({"process_noise": 0}, "camera.process_noise: must be > 0"),
    ({"gate_px": -1}, "camera.gate_px: must be > 0"),
    ({"rig": {"baseline": 0}}, "camera.rig.baseline: must be > 0 and <= 10 m, got 0"),
    ({"rig": {"width": 20000}}, "camera.rig.width: must be a whole number in 64..4096, got 20000"),
    ({"rig": {"zoom": 2}}, "unknown field 'zoom' in camera.rig"),
    ({"rig": [1, 2]}, "camera.rig: expected an object"),
    ({"style": {"noise": -1}}, "camera.style.noise: must be a number in [0, 40]"),
    ({"style": {"glow": 1}}, "unknown field 'glow' in camera.style"),
    ({"fps": 60}, "unknown field 'fps' in camera"),
    ({"calibration": 3}, "camera.calibration: expected a file path or null, got 3"),
    ({"calibration": "no_such_rig.json"}, "camera.calibration"),
    ({"rate_hz": 1000}, "camera.rate_hz: 1000 Hz over 200 s is 200001 frames; a run takes at most 108000"),
]


@pytest.mark.parametrize("section, message", BAD_SECTIONS, ids=[m.split(":")[0] + str(i) for i, (_, m) in
                                                                 enumerate(BAD_SECTIONS)])
def test_bad_camera_sections_are_refused_naming_the_field(section, message):
    d = _triplex(duration=200.0 if section.get("rate_hz") == 1000 else 1.0, camera=section)
    with pytest.raises(StructureError) as exc:
        scenario_from_dict(d, ASSETS, source="s.json")
    text = str(exc.value)
    assert "\n" not in text and text.startswith("s.json: ")
    assert message in text, text


def test_a_camera_section_is_refused_without_control_and_as_a_list():
    d = _triplex(camera={})
    del d["control"]
    with pytest.raises(StructureError, match="camera: camera feedback needs a control section"):
        scenario_from_dict(d, ASSETS)
    with pytest.raises(StructureError, match="camera: expected an object"):
        scenario_from_dict(_triplex(camera=[60]), ASSETS)
    sc = scenario_from_dict(_triplex(), ASSETS)
    with pytest.raises(StructureError, match="camera: camera feedback needs a control section"):
        simulate(sc.structure, duration=0.1, dt=0.01, camera=CameraSettings())


def test_an_uploaded_scenario_may_not_name_a_calibration_file(tmp_path):
    """A scenario from the browser (structure_files given) names no file of this machine: refused before
    the disk is touched (the path names a file that exists, and it is still refused)."""
    secret = tmp_path / "secret.json"
    secret.write_text("{}")
    d = _triplex(camera={"calibration": str(secret)})
    with pytest.raises(StructureError, match="camera.calibration: a file cannot be named here"):
        scenario_from_dict(d, ASSETS, structure_files={})


def test_a_calibration_in_the_left_cameras_frame_is_refused_for_the_loop(tmp_path):
    from structures.vision.calibration import DEFAULT_BOARD, Calibration, save_calibration

    sc = scenario_from_dict(_triplex(camera={"images": False}), ASSETS)
    rig = sc.camera.rig_for(sc.start_nodes)
    save_calibration(Calibration(rig, 0.1, 0.1, 0.1, 18, 0, DEFAULT_BOARD, "left-camera"), tmp_path / "cal.json")
    d = _triplex(duration=0.1, camera={"images": False, "calibration": "cal.json"})
    sc = scenario_from_dict(d, tmp_path)  # the file is a good calibration file ...
    with pytest.raises(StructureError, match="camera.calibration: its world is the 'left-camera' frame"):
        simulate(sc.structure, **sc.simulate_kwargs())  # ... but not in the structure's world


def test_a_calibration_of_another_rig_than_the_simulated_one_is_refused(tmp_path):
    """calibrate --simulate's rig (1 m above the origin) against the rig framed on the triplex (about 0.5 m
    above its top): every marker would fall outside the gate and the loop would run blind, saying ok."""
    from structures.vision.calibration import DEFAULT_BOARD, Calibration, save_calibration
    from structures.vision.cameras import rig_above

    save_calibration(Calibration(rig_above((0.0, 0.0, 0.0), 1.0), 0.1, 0.1, 0.1, 18, 0, DEFAULT_BOARD, "board"),
                     tmp_path / "cal.json")
    framed = scenario_from_dict(_triplex(duration=0.1, camera={"images": False, "calibration": "cal.json"}),
                                tmp_path)
    with pytest.raises(StructureError, match=r"camera.calibration: not of the simulated rig .* set camera.rig"):
        simulate(framed.structure, **framed.simulate_kwargs())
    placed = scenario_from_dict(_triplex(duration=0.1, camera={"images": False, "calibration": "cal.json",
                                                               "rig": {"height": 1.0, "target": [0, 0, 0]}}),
                                tmp_path)
    traj = simulate(placed.structure, **placed.simulate_kwargs())  # the rig that was calibrated: it sees
    assert traj.extra["frame_seen"][-1].sum() >= 4


# ---------------------------------------------------------------------------------------------- the schedule
def _hand_fed(sc, latency: float, rate: float, t: float, traj: Trajectory) -> np.ndarray:
    """What the controller must see at t: a fresh estimator fed, in order, the exact projections of the true
    state at the frames k / rate available by t (k / rate + latency <= t), predicted to t."""
    settings = sc.camera
    rig = settings.rig_for(sc.start_nodes)
    tracker = Tracker(sc.structure, rig, TrackerSettings(sigma_px=1e-6, process_noise=settings.process_noise,
                                                          gate_px=settings.gate_px))
    tracker.reset(sc.start_nodes, 0.0)
    k = 0
    while k / rate + latency <= t + 1e-12:
        i = int(round(k / rate / sc.dt))  # the frames fall on the step grid here: sample i is the truth
        det = [cam.project(traj.N[i])[0] for cam in rig.cameras]
        tracker.update(k / rate, det[0], det[1])
        k += 1
    return tracker.predict(t)[0]


def test_an_estimate_is_never_used_before_its_exposure_plus_the_latency():
    latency, rate = 0.3, 10.0
    sc = scenario_from_dict(_triplex(duration=1.0, camera={"rate_hz": rate, "latency_s": latency, "noise_px": 0.0,
                                                          "images": False}), ASSETS)
    traj = simulate(sc.structure, **sc.simulate_kwargs())
    Ne, t = traj.extra["N_estimate"], traj.t
    # before the first frame arrives the controller sees the known start, although the truth has moved
    early = t < latency - 1e-9
    assert np.array_equal(Ne[early], np.broadcast_to(sc.start_nodes, Ne[early].shape))
    assert np.abs(traj.N[early][-1] - sc.start_nodes).max() > 1e-5  # 10 um: far above round-off
    # later: exactly what an estimator fed only the frames available by then predicts (stale by >= 0.3 s)
    for m in (40, 65, 99):
        expected = _hand_fed(sc, latency, rate, t[m], traj)
        np.testing.assert_allclose(Ne[m], expected, rtol=0, atol=1e-9)
        fresh = _hand_fed(sc, 0.0, rate, t[m], traj)  # had the latest frames been used
        assert np.abs(fresh - expected).max() > 10 * 1e-9 + 1e-5
    assert traj.extra["frame_times"][-1] <= t[-1] - latency + 1e-9  # frames still in flight are not recorded


def test_the_controller_holds_its_answer_between_updates_at_control_hz():
    sc = scenario_from_dict(_triplex(duration=0.5, camera={"images": False, "control_hz": 20, "noise_px": 0.2}),
                            ASSETS)
    traj = simulate(sc.structure, **sc.simulate_kwargs())
    g = traj.extra["gamma_command"]
    changed = np.flatnonzero(np.abs(np.diff(g, axis=0)).max(axis=1) > 0) + 1  # samples where gamma changed
    assert list(changed) == list(range(5, len(g), 5))  # dt 0.01 s, updates every 0.05 s
    assert np.all(traj.extra["solve_ms"][np.setdiff1d(np.arange(len(g)), np.arange(0, len(g), 5))] == 0.0)


def test_camera_feedback_takes_the_python_path_and_says_why():
    sc = scenario_from_dict(_triplex(duration=0.1, camera={"images": False}), ASSETS)
    from structures.control import Controller
    from structures.dynamics import Dynamics

    dyn = Dynamics(sc.structure, gravity=sc.gravity)
    obs = CameraObserver(sc.structure, sc.camera, sc.start_nodes, np.zeros_like(sc.start_nodes), sc.dt)
    live = LiveRun(dyn, Controller(dyn, sc.control_spec), sc.start_nodes, np.zeros_like(sc.start_nodes), sc.dt,
                   observer=obs)
    assert live.python_path_reason() == LiveRun.CAMERA_UNCOVERED
    assert live._compiled_loop() is None
    assert LiveRun(dyn, Controller(dyn, sc.control_spec), sc.start_nodes, np.zeros_like(sc.start_nodes),
                   sc.dt).python_path_reason() != LiveRun.CAMERA_UNCOVERED


def test_a_noise_free_camera_converges_to_perfect_state_feedback():
    """The independent check: no noise, no latency, a frame every step. The positions the controller sees
    are then the true ones to round-off (exact projections triangulated); the velocities are the filter's,
    O(dt a) off (a camera measures positions only), so the run differs from perfect state feedback by a
    first-order error: halving dt (and the frame period with it) must at least about halve the difference."""
    diffs = []
    for dt in (0.01, 0.005):
        perfect = _run(_triplex(duration=2.0, dt=dt))
        cam = _run(_triplex(duration=2.0, dt=dt, camera={"rate_hz": 1 / dt, "latency_s": 0.0, "noise_px": 0.0,
                                                         "images": False}))
        assert np.abs(cam.extra["N_estimate"] - cam.N).max() < 1e-9  # positions: round-off
        diffs.append(np.abs(cam.N - perfect.N).max())
        assert abs(_tracking_rms(cam) - _tracking_rms(perfect)) < 0.05 * _tracking_rms(perfect)
    assert diffs[0] < 1e-4 and diffs[0] / diffs[1] > 1.5, diffs  # measured: 19 um, then 5.9 um (3.3x)


def test_rendered_images_estimate_within_the_stereo_depth_law():
    """images true: render, detect, triangulate, filter. With the rig's geometry the depth law gives the raw
    error of one detection of sigma px; the filter's error at the frames stays under the law's figure for
    0.25 px (the detector's centroids on clean renders are better than that), and what the controller saw
    (latency and prediction included) stays within three times it."""
    sc = scenario_from_dict(_triplex(duration=0.5, camera={"rate_hz": 60, "latency_s": 0.02}), ASSETS)
    traj = simulate(sc.structure, **sc.simulate_kwargs())
    rig = sc.camera.rig_for(sc.start_nodes)
    z = float(rig.left.to_camera(sc.start_nodes)[2].max())  # the farthest marker's depth, m
    law = float(depth_sigma(z, 0.25, rig.left.intrinsics.fx, rig.baseline))
    c = traj.summary()["camera"]
    assert c["frames"] == 29 and c["markers_lost"] == 0  # k / 60 + 0.02 <= 0.5: k = 0..28
    assert c["filter_error_max_m"] < law, (c, law)
    assert c["estimate_error_max_m"] < 3 * law, (c, law)


# ---------------------------------------------------------------------------------------------- records
def test_the_records_are_saved_and_loaded(tmp_path):
    camera = {"rate_hz": 30, "latency_s": 0.05, "noise_px": 0.5, "images": False}
    traj = _run(_triplex(duration=0.5, camera=camera))
    n = traj.structure.n
    e = traj.extra
    T = len(traj.t)
    assert e["N_estimate"].shape == (T, 3, n) and e["Nd_estimate"].shape == (T, 3, n)
    assert e["seen"].shape == (T, n) and e["seen"].dtype == bool
    F = len(e["frame_times"])
    assert F == 14  # frames at 0 .. 13/30 s are available by 0.5 s (0.45 s + 0.05 s)
    np.testing.assert_allclose(e["frame_times"], np.arange(F) / 30, atol=1e-12)
    traj.save(tmp_path)
    back = Trajectory.load(tmp_path)
    for k in ("N_estimate", "Nd_estimate", "seen", "frame_times", "frame_seen", "frame_sample", "frame_error"):
        np.testing.assert_array_equal(back.extra[k], e[k])
    assert back.camera == CameraSettings(**{**camera})
    summary = json.loads((tmp_path / "summary.json").read_text())["camera"]
    err = np.linalg.norm(e["N_estimate"] - traj.N, axis=1)[:, ~traj.structure.pinned_mask]
    assert summary["frames"] == F and summary["rate_hz"] == 30 and summary["latency_s"] == 0.05
    assert math.isclose(summary["estimate_error_max_m"], float(err.max()), rel_tol=1e-12)
    assert math.isclose(summary["estimate_error_rms_m"], float(np.sqrt(np.mean(err**2))), rel_tol=1e-12)


def test_a_run_folder_with_a_broken_camera_block_is_refused(tmp_path):
    traj = _run(_triplex(duration=0.2, camera={"images": False}))
    traj.save(tmp_path)
    path = tmp_path / "summary.json"
    s = json.loads(path.read_text())
    s["camera"]["settings"]["rate_hz"] = -1
    path.write_text(json.dumps(s))
    with pytest.raises(StructureError, match=r"summary.json: camera.rate_hz: must be > 0"):
        Trajectory.load(tmp_path)
    del s["camera"]
    path.write_text(json.dumps(s))
    with pytest.raises(StructureError, match=r"summary.json: camera: expected an object"):
        Trajectory.load(tmp_path)


def test_simulate_prints_one_camera_line_and_refuses_a_bad_section(capsys, tmp_path):
    d = _triplex(duration=0.5, camera={"rate_hz": 60, "latency_s": 0.02, "images": False})
    d["structure"] = {"preset": "triplex"}
    (tmp_path / "s.json").write_text(json.dumps(d))
    code, out, err = run(capsys, "simulate", tmp_path / "s.json", "--out", tmp_path / "run", "--quiet")
    assert code == 0, err
    line = [x for x in out.splitlines() if x.strip().startswith("camera:")]
    assert len(line) == 1
    assert "frames at 60 Hz, 20 ms latency, estimate error rms" in line[0] and " mm, max " in line[0]
    d["camera"]["rate_hz"] = -3
    (tmp_path / "bad.json").write_text(json.dumps(d))
    code, out, err = run(capsys, "simulate", tmp_path / "bad.json", "--out", tmp_path / "run2", "--quiet")
    assert_user_error(code, err, "camera.rate_hz: must be > 0 and <= 1000 Hz, got -3")


def test_a_live_run_with_camera_feedback_saves_a_folder_that_loads(tmp_path):
    """The studio's path: a LiveRun grown step by step, its trajectory saved and read back (the camera
    settings travel with it, as simulate's do)."""
    from structures.control import Controller
    from structures.dynamics import Dynamics

    sc = scenario_from_dict(_triplex(duration=0.2, camera={"images": False, "rate_hz": 30}), ASSETS)
    dyn = Dynamics(sc.structure, gravity=sc.gravity)
    Nd0 = np.zeros_like(sc.start_nodes)
    live = LiveRun(dyn, Controller(dyn, sc.control_spec), sc.start_nodes, Nd0, sc.dt,
                   observer=CameraObserver(sc.structure, sc.camera, sc.start_nodes, Nd0, sc.dt))
    live.advance(20)
    live.trajectory().save(tmp_path)
    back = Trajectory.load(tmp_path)
    assert back.camera == sc.camera
    assert len(back.extra["frame_times"]) == 6  # 0 .. 1/6 s at 30 Hz; the 0.2 s frame is 20 ms in flight


class _ExactObserver:
    """A stand-in camera that sees the exact state: the hook itself must then change nothing."""

    def __init__(self, n: int):
        self.seen = np.ones(n, dtype=bool)

    def observe(self, t, N, Nd):
        return N.copy(), Nd.copy()

    def control_due(self, t):
        return True

    def frame_arrays(self, t):
        return {}


def test_the_observer_hook_with_an_exact_observer_is_the_perfect_run_to_round_off():
    """The plumbing of the hook (LiveRun._sample's observed branch: estimate in, answers held, records):
    fed the exact state it reproduces perfect state feedback (simulate, compiled) to round-off."""
    from structures.control import Controller
    from structures.dynamics import Dynamics

    sc = scenario_from_dict(_triplex(duration=1.0), ASSETS)
    perfect = simulate(sc.structure, **sc.simulate_kwargs())
    dyn = Dynamics(sc.structure, gravity=sc.gravity)
    Nd0 = np.zeros_like(sc.start_nodes)
    live = LiveRun(dyn, Controller(dyn, sc.control_spec), sc.start_nodes, Nd0, sc.dt, horizon=100,
                   observer=_ExactObserver(sc.structure.n))
    live.advance(100)
    a = live.arrays()
    np.testing.assert_allclose(a["N"], perfect.N, rtol=0, atol=1e-12)
    np.testing.assert_allclose(a["gamma_command"], perfect.extra["gamma_command"], rtol=1e-10, atol=1e-10)
    np.testing.assert_array_equal(a["N_estimate"], a["N"])


def test_a_framed_rig_sees_the_whole_manoeuvre_not_only_the_start():
    """The T2D1 arm deploys from x = 1 to 7 m: a rig framed on its stowed start loses the tip; the run's rig
    (camera_observer: framed on the start and the objectives' targets) keeps every node of the perfect-feedback
    run inside both images at every sample."""
    from structures.control import Controller
    from structures.dynamics import Dynamics
    from structures.simulate import camera_observer

    sc = load_scenario(ASSETS / "t2d1_deploy.json")
    traj = simulate(sc.structure, **sc.simulate_kwargs())  # the true motion, perfect feedback
    dyn = Dynamics(sc.structure)
    obs = camera_observer(dyn, Controller(dyn, sc.control_spec), CameraSettings(images=False), sc.structure.N,
                          np.zeros((3, sc.structure.n)), sc.dt, sc.duration)
    start_only = CameraSettings().rig_for(sc.structure.N)

    def outside(rig) -> int:
        return sum(int((~cam.visible(cam.project(N)[0])).sum()) for N in traj.N for cam in rig.cameras)

    assert outside(start_only) > 100
    assert outside(obs.rig) == 0


def test_only_a_run_that_cannot_leave_the_plane_is_tracked_as_planar():
    from structures import presets
    from structures.vision.feedback import stays_planar

    flat = presets.build("tbar", {"dim": 2})
    n = flat.n
    zero = np.zeros((3, n))
    assert stays_planar(flat, zero, flat.N, zero)
    pushed = zero.copy()
    pushed[2, 1] = 0.1  # a load out of the plane
    assert not stays_planar(flat, pushed, flat.N, zero)
    moving = zero.copy()
    moving[2, 1] = 0.01  # a start moving out of it
    assert not stays_planar(flat, zero, flat.N, moving)
    solid = presets.build("tbar", {"dim": 3})
    assert not stays_planar(solid, np.zeros((3, solid.n)), solid.N, np.zeros((3, solid.n)))
