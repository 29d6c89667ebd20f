"""Association, triangulation and the model-based estimator (structures.vision.tracking), checked against what
is known independently: exact projections of known points, hand-made assignment puzzles, the stereo depth
error law on 2000 noisy samples, and an analytic rigid motion written here (a pinned T-bar turning about a
tilted axis through its pin)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from structures import StructureError, presets
from structures.model import member_lengths
from structures.vision.cameras import Camera, Intrinsics, StereoRig, depth_sigma, look_at, rig_above
from structures.vision.tracking import (Tracker, TrackerSettings, associate, measurement_covariance,
                                        triangulate)

FPS = 60.0
SIGMA_PX = 0.5


# ---------------------------------------------------------------------------------------------- triangulation
def box_points(rng: np.random.Generator, m: int = 50) -> np.ndarray:
    """(3, m) points in a 0.6 x 0.4 x 0.4 m box around the origin."""
    return rng.uniform([-0.3, -0.2, -0.2], [0.3, 0.2, 0.2], (m, 3)).T


def verged_rig() -> StereoRig:
    """A rig unlike rig_above: a distorted lens, cameras 0.3 m apart, both turned towards the origin."""
    intr = Intrinsics(1100.0, 1090.0, 650.3, 355.8, 1280, 720, (-0.21, 0.06, 0.0012, -0.0008, 0.01))
    cams = [Camera(intr, *look_at(np.array([x, 0.1, 1.2]), np.zeros(3), (0.0, 1.0, 0.0))) for x in (-0.15, 0.15)]
    return StereoRig(*cams)


@pytest.mark.parametrize("rig", [rig_above(height=1.0), verged_rig()], ids=["above", "verged-distorted"])
def test_triangulation_is_exact_without_noise(rig):
    X = box_points(np.random.default_rng(0))
    uv = [cam.project(X)[0] for cam in rig.cameras]
    assert np.abs(triangulate(rig, *uv) - X).max() < 1e-9


def test_triangulation_of_nothing_and_of_nan():
    rig = rig_above()
    assert triangulate(rig, np.zeros((0, 2)), np.zeros((0, 2))).shape == (3, 0)
    X = box_points(np.random.default_rng(1), 3)
    uvl, uvr = (cam.project(X)[0] for cam in rig.cameras)
    uvl[1] = np.nan
    out = triangulate(rig, uvl, uvr)
    assert np.isnan(out[:, 1]).all() and np.abs(out[:, [0, 2]] - X[:, [0, 2]]).max() < 1e-9
    with pytest.raises(StructureError, match="3 left and 2 right points"):
        triangulate(rig, uvl, uvr[:2])
    with pytest.raises(StructureError, match=r"uv_left: expected \(k, 2\) pixel coordinates, got shape \(3, 3\)"):
        triangulate(rig, np.zeros((3, 3)), uvr)


@pytest.mark.parametrize("height", [0.8, 1.5])
def test_raw_depth_error_follows_the_stereo_law(height):
    """The law, an independent check: 2000 noisy stereo views of one point; the triangulated depth's sample
    standard deviation is within 20 % of sigma_z = z^2 sqrt(2) sigma_px / (f b) (its own sampling error is
    ~1.6 %), and the measurement covariance the filter uses gives the same depth variance."""
    rig = rig_above(height=height)
    X = np.array([[0.04], [-0.03], [0.0]])
    rng = np.random.default_rng(7)
    m = 2000
    uv = [np.repeat(cam.project(X)[0], m, axis=0) + rng.normal(0.0, SIGMA_PX, (m, 2)) for cam in rig.cameras]
    depth = height - triangulate(rig, *uv)[2]  # straight down: depth is the height above the point
    law = depth_sigma(height, SIGMA_PX, 1000.0, rig.baseline)
    assert abs(depth.std() / law - 1) < 0.2
    cov = measurement_covariance(rig, X, SIGMA_PX)[0]
    assert abs(math.sqrt(cov[2, 2]) / depth.std() - 1) < 0.2


# ---------------------------------------------------------------------------------------------- association
def scattered(rng: np.random.Generator, n: int = 12) -> np.ndarray:
    """(n, 2) pixels at least 40 px apart (a jittered grid)."""
    g = np.array([(100 + 80 * (i % 4), 100 + 80 * (i // 4)) for i in range(n)], float)
    return g + rng.uniform(-10, 10, g.shape)


def test_shuffled_detections_are_matched_back():
    rng = np.random.default_rng(2)
    P = scattered(rng)
    perm = rng.permutation(len(P))
    D = P[perm] + rng.normal(0, 1.0, P.shape)
    a = associate(P, D, 8.0)
    np.testing.assert_array_equal(perm[a], np.arange(len(P)))


def test_missing_spurious_and_beyond_the_gate():
    rng = np.random.default_rng(3)
    P = scattered(rng)
    D = P + rng.normal(0, 0.5, P.shape)
    D[5] = P[5] + (12.0, 0.0)  # node 5's detection lies beyond the 8 px gate
    D = np.delete(D, 2, axis=0)  # node 2's is missing
    D = np.vstack([D, [900.0, 600.0], P[7] + (6.0, 0.0)])  # clutter far away, and near node 7 (but farther)
    a = associate(P, D, 8.0)
    expect = np.array([0, 1, -1, 2, 3, -1, 5, 6, 7, 8, 9, 10])  # indices after the deletion
    np.testing.assert_array_equal(a, expect)


def test_the_assignment_is_optimal_not_greedy():
    """Node 0 is nearest to detection 0 (0.9 px) but taking it would leave node 1 with nothing in its gate;
    the optimal assignment gives node 0 detection 1 (1.0 px) and node 1 detection 0 (0.1 px)."""
    P = np.array([[0.0, 0.0], [1.0, 0.0]])
    D = np.array([[0.9, 0.0], [-1.0, 0.0]])
    np.testing.assert_array_equal(associate(P, D, 1.5), [1, 0])


def test_a_flood_of_clutter_costs_memory_by_markers_not_detections():
    """Hostile detections: 200,000 of clutter around 50 markers. The candidates come from a k-d tree (each
    marker's 8 nearest within its gate), so the peak memory is a few arrays of the detections' size — not
    the 50 x 200,000 distance matrix (160 MB of differences) a dense assignment would build."""
    import tracemalloc

    rng = np.random.default_rng(9)
    P = np.stack(np.meshgrid(np.arange(100, 1100, 100.0), np.arange(100, 600, 100.0)), -1).reshape(-1, 2)
    clutter = rng.uniform(0, [1280, 720], (200_000, 2))
    clutter = clutter[np.min(np.abs(clutter[:, None, :] - P[None, :3, :]).max(axis=2), axis=1) > 20]  # clear of 3
    D = np.vstack([clutter, P[:3] + 0.3])
    tracemalloc.start()
    a = associate(P, D, 3.0)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert peak < 40e6
    np.testing.assert_array_equal(a[:3], len(clutter) + np.arange(3))


def test_unseen_predictions_and_empty_inputs():
    P = np.array([[10.0, 10.0], [np.nan, np.nan], [50.0, 50.0]])
    D = np.array([[10.5, 10.0], [50.0, 49.0]])
    np.testing.assert_array_equal(associate(P, D, 5.0), [0, -1, 1])
    np.testing.assert_array_equal(associate(P, np.zeros((0, 2)), 5.0), [-1, -1, -1])
    assert associate(np.zeros((0, 2)), D, 5.0).shape == (0,)
    with pytest.raises(StructureError, match="tracker.gate_px"):
        associate(P, D, 0.0)
    with pytest.raises(StructureError, match=r"detections: expected \(k, 2\)"):
        associate(P, np.zeros((4, 3)), 5.0)


# ---------------------------------------------------------------------------------------------- the estimator
def pinned_tbar():
    """The 3D T-bar at lab size (0.15 of the preset: 0.3 m bars), pinned at n1, tipped 50 degrees about x (so
    that seen from above its upright bar does not hide one end's marker behind the other's): 6 nodes, 5 bars."""
    s = presets.build("tbar", {"dim": 3})
    a = math.radians(50.0)
    tip = np.array([[1.0, 0.0, 0.0], [0.0, math.cos(a), -math.sin(a)], [0.0, math.sin(a), math.cos(a)]])
    return dataclasses.replace(s, N=tip @ s.N * 0.15, pinned=(0,))


AXIS = np.array([0.3, 0.2, 1.0]) / np.linalg.norm([0.3, 0.2, 1.0])
OMEGA = 1.2  # rad/s


def rigid_motion(s, t: float) -> tuple[np.ndarray, np.ndarray]:
    """(N, Nd) of the structure turned by OMEGA t about AXIS through its pinned node n1 (Rodrigues): bar
    lengths and the pin hold exactly; Nd = omega x (N - p)."""
    p = s.N[:, :1]
    K = np.array([[0, -AXIS[2], AXIS[1]], [AXIS[2], 0, -AXIS[0]], [-AXIS[1], AXIS[0], 0]])
    a = OMEGA * t
    R = np.eye(3) + math.sin(a) * K + (1 - math.cos(a)) * K @ K
    N = R @ (s.N - p) + p
    return N, OMEGA * K @ (N - p)


def noisy_detections(rig, N, rng, sigma=SIGMA_PX):
    """Each camera's exact projections plus Gaussian pixel noise, in a shuffled order."""
    out = []
    for cam in rig.cameras:
        uv = cam.project(N)[0] + rng.normal(0.0, sigma, (N.shape[1], 2))
        out.append(uv[rng.permutation(len(uv))])
    return out


@dataclasses.dataclass
class Run:
    t: np.ndarray
    truth: np.ndarray
    truth_d: np.ndarray
    estimates: list


def track(s, rig, settings, frames=120, drop=None, seed=11) -> Run:
    """Track the rigid motion for ``frames`` frames at FPS; drop(k, dets) may edit frame k's detections."""
    rng = np.random.default_rng(seed)
    tracker = Tracker(s, rig, settings)
    ts, truth, truth_d, est = [], [], [], []
    for k in range(frames):
        t = k / FPS
        N, Nd = rigid_motion(s, t)
        dets = noisy_detections(rig, N, rng)
        if drop is not None:
            dets = drop(k, dets, rig, N)
        est.append(tracker.update(t, *dets))
        ts.append(t), truth.append(N), truth_d.append(Nd)
    return Run(np.array(ts), np.array(truth), np.array(truth_d), est)


@pytest.fixture(scope="module")
def setup():
    s = pinned_tbar()
    return s, rig_above(s.N.mean(axis=1), height=1.0)


def rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(x**2)))


def errors_after(s, run, start=0.5):
    """(raw, estimate) RMS 3D position errors of the free nodes from ``start`` s on (past the filter's
    start), m."""
    later = run.t >= start
    free = ~s.pinned_mask
    true = run.truth[later][:, :, free]
    out = []
    for field in ("raw", "N"):
        got = np.array([getattr(e, field) for e in run.estimates])[later][:, :, free]
        out.append(rms(np.linalg.norm(got - true, axis=1)))
    return out


def test_the_filter_beats_raw_triangulation(setup):
    s, rig = setup
    run = track(s, rig, TrackerSettings(process_noise=0.1))
    e_raw, e_est = errors_after(s, run)
    # raw: the law's ~2.8 mm of depth at 1 m; the filter with the model takes off half or more
    assert 1.5e-3 < e_raw < 4.5e-3
    assert e_est < 0.5 * e_raw
    # the model's share: the filter alone (no bar constraints) is left with markedly more
    _, e_alone = errors_after(s, track(s, rig, TrackerSettings(process_noise=0.1, project=False)))
    assert e_est < 0.7 * e_alone
    later, free = run.t >= 0.5, ~s.pinned_mask
    vel = np.array([e.Nd for e in run.estimates])[later][:, :, free]
    speed = rms(np.linalg.norm(run.truth_d[later][:, :, free], axis=1))
    assert rms(np.linalg.norm(vel - run.truth_d[later][:, :, free], axis=1)) < 0.2 * speed
    assert all(e.seen.all() for e in run.estimates)


def test_bar_lengths_and_pins_are_held(setup):
    s, rig = setup
    run = track(s, rig, TrackerSettings(), frames=40)
    for e in run.estimates:
        assert np.abs(member_lengths(e.N, s.bars) - s.bar_lengths).max() < 1e-9
        b, bd = e.N[:, s.bars[:, 1]] - e.N[:, s.bars[:, 0]], e.Nd[:, s.bars[:, 1]] - e.Nd[:, s.bars[:, 0]]
        assert np.abs((b * bd).sum(axis=0)).max() < 1e-9  # b . b' = 0 (Eq. 2.17)
        np.testing.assert_array_equal(e.N[:, 0], s.N[:, 0])  # the pin, exactly
        np.testing.assert_array_equal(e.Nd[:, 0], 0.0)
        assert e.bar_error < 1e-12
    # without the model the filter alone leaves the bar lengths to the noise
    free = track(s, rig, TrackerSettings(project=False), frames=40)
    assert max(np.abs(member_lengths(e.N, s.bars) - s.bar_lengths).max() for e in free.estimates[5:]) > 1e-4


def hide(node, frames, cameras):
    """A drop(k, dets, rig, N) that removes ``node``'s detection from the images of ``cameras`` (0 left,
    1 right) in ``frames``."""
    def drop(k, dets, rig, N):
        if k not in frames:
            return dets
        out = []
        for i, (cam, d) in enumerate(zip(rig.cameras, dets)):
            if i in cameras:
                uv = cam.project(N[:, node:node + 1])[0][0]
                d = d[np.linalg.norm(d - uv, axis=1) > 5 * SIGMA_PX]
            out.append(d)
        return out
    return drop


def test_a_lost_marker_is_predicted_flagged_and_found_again(setup):
    s, rig = setup
    node, lost = 3, range(30, 46)
    errors = {}
    for cameras in ((0,), (0, 1)):
        run = track(s, rig, TrackerSettings(process_noise=0.1), drop=hide(node, lost, cameras))
        for k, e in enumerate(run.estimates):
            assert e.seen[node] == (k not in lost), k
            if k in lost:
                assert e.left[node] == -1 and np.isnan(e.raw[:, node]).all()
                assert (e.right[node] == -1) == (1 in cameras)
        errors[cameras] = rms(np.array([np.linalg.norm(run.estimates[k].N[:, node] - run.truth[k][:, node])
                                        for k in lost]))
        assert run.estimates[lost[-1] + 1].seen.all()  # associated again at once
    # lost in both images: predicted and held by its bar, within a few raw depth sigmas (2.8 mm at 1 m)
    assert errors[(0, 1)] < 0.008
    # seen by the right camera alone: pulled onto that camera's ray, closer still
    assert errors[(0,)] < 0.75 * errors[(0, 1)]


def test_two_markers_in_one_blob_are_given_to_neither():
    """Two predictions 12 px apart and one detection between them (two balls overlapping in the image:
    its centre is neither's): both unmatched; a third marker far off keeps its detection."""
    P = np.array([[100.0, 100.0], [112.0, 100.0], [300.0, 300.0]])
    D = np.array([[106.0, 100.5], [300.5, 299.5]])
    np.testing.assert_array_equal(associate(P, D, 8.0), [-1, -1, 1])
    # two markers each with its own blob are both matched, however close (the balls of the T2D1 arm seen
    # from above at 4 m are 2 px in radius and 4-5 px apart); a marker with nothing in its gate changes nothing
    P = np.array([[100.0, 100.0], [105.0, 100.0], [200.0, 100.0]])
    np.testing.assert_array_equal(associate(P, np.array([[104.8, 100.2], [100.3, 99.9]]), 4.0), [1, 0, -1])
    # per-marker gates: the same detection inside a wide gate, outside a narrow one
    np.testing.assert_array_equal(associate(np.array([[0.0, 0.0]]), np.array([[3.0, 0.0]]), np.array([4.0])), [0])
    np.testing.assert_array_equal(associate(np.array([[0.0, 0.0]]), np.array([[3.0, 0.0]]), np.array([2.0])), [-1])


def test_clutter_does_not_disturb_the_track(setup):
    s, rig = setup

    def clutter(k, dets, rig, N):
        return [np.vstack([d, [[20.0, 20.0], [1200.0, 700.0]]]) for d in dets]

    clean = track(s, rig, TrackerSettings(), frames=30)
    noisy = track(s, rig, TrackerSettings(), frames=30, drop=clutter)
    for a, b in zip(clean.estimates, noisy.estimates):
        np.testing.assert_allclose(a.N, b.N, atol=1e-12)
        assert b.seen.all() and b.left.max() < s.n and b.right.max() < s.n


def test_predict_is_constant_velocity_and_changes_nothing(setup):
    s, rig = setup
    tracker = Tracker(s, rig)
    N0, Nd0 = rigid_motion(s, 0.0)
    tracker.reset(N0, 0.0, Nd0)
    N1, Nd1 = tracker.predict(0.05)
    again = tracker.predict(0.05)
    np.testing.assert_array_equal(again[0], N1)
    assert tracker.t == 0.0
    np.testing.assert_array_equal(N1[:, 0], s.N[:, 0])
    assert np.abs(member_lengths(N1, s.bars) - s.bar_lengths).max() < 1e-9
    # to first order the straight-line extrapolation N0 + dt Nd0, then back onto the bars: close to the
    # rigid motion (second order in OMEGA dt)
    assert np.abs(N1 - rigid_motion(s, 0.05)[0]).max() < 0.3 * (OMEGA * 0.05) ** 2


def test_bad_frames_and_settings_refused(setup):
    s, rig = setup
    tracker = Tracker(s, rig)
    d = np.zeros((0, 2))
    tracker.update(1.0, d, d)
    with pytest.raises(StructureError, match=r"frame at t = 0.5 s is before the last one \(1 s\)"):
        tracker.update(0.5, d, d)
    with pytest.raises(StructureError, match="time must be a finite number"):
        tracker.update(float("nan"), d, d)
    with pytest.raises(StructureError, match=r"det_right: expected \(k, 2\)"):
        tracker.update(2.0, d, np.zeros((5,)))
    with pytest.raises(StructureError, match=r"N0 must be \(3, 6\), got shape \(3, 5\)"):
        tracker.reset(s.N[:, :5], 0.0)
    for field in ("gate_px", "process_noise", "sigma_px", "init_sigma_m", "init_sigma_mps"):
        with pytest.raises(StructureError, match=f"tracker.{field}"):
            TrackerSettings(**{field: -1.0})
    with pytest.raises(StructureError, match="tracker.project"):
        TrackerSettings(project="yes")


def test_structures_too_large_to_track_are_refused_before_any_work():
    """The filter's joint covariance is (6 n)^2: 402 free nodes are refused in one line, before the
    dynamics or a 2412 x 2412 matrix are built."""
    from structures.generators import random_structure
    from structures.vision.tracking import MAX_TRACKED_NODES

    big = random_structure(MAX_TRACKED_NODES + 2, class_k=1, seed=1)
    with pytest.raises(StructureError, match=f"{MAX_TRACKED_NODES + 2} free nodes; at most {MAX_TRACKED_NODES}"):
        Tracker(big, rig_above())
    with pytest.raises(StructureError, match="expected a StereoRig"):
        Tracker(pinned_tbar(), "rig")


# ---------------------------------------------------------------------------------------------- on renders
def test_tracking_through_rendered_images(setup):
    """The whole chain on the project's camera images: render (noise 3 grey levels, blur 1 px), detect,
    associate, triangulate, filter, project. The rig looks at the structure obliquely from 1 m (seen from
    straight above, this T-bar's bars hide its markers for many frames as it turns). The detections are good
    to ~0.15 px (test_vision_detection): by the law that is ~0.85 mm of raw depth at 1 m, which the filter
    and the model must not exceed in RMS."""
    from structures.vision.detection import detect_markers
    from structures.vision.images import MarkerStyle, render_stereo

    s, _ = setup
    c = s.N.mean(axis=1)
    intr = Intrinsics.ideal()
    rig = StereoRig(*[Camera(intr, *look_at(c + np.array([dx, -0.6, 0.8]), c, (0.0, 0.0, 1.0)))
                      for dx in (-0.125, 0.125)])
    style = MarkerStyle(noise=3.0, blur_px=1.0)
    rng = np.random.default_rng(13)
    tracker = Tracker(s, rig, TrackerSettings(process_noise=1.0))
    errors, seen = [], []
    for k in range(60):
        t = k / FPS
        N, _ = rigid_motion(s, t)
        left, right = render_stereo(rig, s, N, style, rng)
        e = tracker.update(t, detect_markers(left), detect_markers(right))
        seen.append(e.seen)
        errors.append(np.linalg.norm(e.N - N, axis=0))
    assert np.mean(seen) > 0.95
    assert rms(np.array(errors[10:])) < depth_sigma(1.0, 0.15, 1000.0, rig.baseline)


def test_a_planar_run_holds_the_plane_and_keeps_the_depth_noise_out_of_the_plane():
    """A 2D T-bar turning in its plane z = 0 about its pinned n1, seen from 1.5 m: with ``planar`` the
    estimate's z and z' are 0 exactly and the in-plane error is well below the filter's without it (the
    depth's noise, z^2 sigma / (f b) ~ 4 times the in-plane z sigma / f here, no longer leaks through the bars)."""
    s = dataclasses.replace(presets.build("tbar", {"dim": 2}), pinned=(0,))
    s = s.with_nodes(s.N * 0.15)
    rig = rig_above(s.N.mean(axis=1), height=1.5)
    p = s.N[:, :1]

    def planar_motion(t: float) -> np.ndarray:  # turning about z through n1: stays in the plane
        a = OMEGA * t
        R = np.array([[math.cos(a), -math.sin(a), 0.0], [math.sin(a), math.cos(a), 0.0], [0.0, 0.0, 1.0]])
        return R @ (s.N - p) + p

    errors, z_error = {}, {}
    for planar in (False, True):
        rng = np.random.default_rng(5)
        tracker = Tracker(s, rig, TrackerSettings(sigma_px=0.5, process_noise=0.1, planar=planar))
        err = []
        for k in range(150):
            N = planar_motion(k / FPS)
            est = tracker.update(k / FPS, *noisy_detections(rig, N, rng, 0.5))
            if k >= 30:
                err.append(np.linalg.norm((est.N - N)[:2, ~s.pinned_mask], axis=0))
                z_error.setdefault(planar, []).append(est.N[2, ~s.pinned_mask])
            if planar:
                assert not est.N[2].any() and not est.Nd[2].any()
        errors[planar] = rms(np.array(err))
    assert rms(np.array(z_error[False])) > 2e-4  # the depth noise the plane removes (depth_sigma ~ 3 mm raw)
    assert errors[True] < 0.8 * errors[False], errors  # measured 0.49 against 0.65 mm (the plane rows dropped: 0.56)
    with pytest.raises(StructureError, match="tracker.planar: the structure is not planar"):
        Tracker(pinned_tbar(), rig, TrackerSettings(planar=True))
