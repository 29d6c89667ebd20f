"""The studio's camera view without a browser (studio/camera_view.py): frusta placed at the cameras' poses in
viser's convention (checked by an independent quaternion rotation), the field of view of a pinhole, the camera
thumbnails with their detections circled where the markers are, the frame's estimation error and its line.
(tests/test_camera_panel.py drives the Camera folder; tests/browser/test_camera_panel.py the same in Chromium.)"""

from __future__ import annotations

import math

import numpy as np
import pytest

from structures.vision.cameras import Camera, Intrinsics, look_at, rig_above
from studio import camera_view as cv
from studio.camera_view import DETECTED


def _rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """v (3,) rotated by the unit quaternion q = (w, x, y, z): v' = q v q* written out (Hamilton product)."""
    w, x, y, z = q
    u = np.array([x, y, z])
    return v + 2.0 * np.cross(u, np.cross(u, v) + w * v)


@pytest.mark.parametrize("eye,target", [((0.1, -0.2, 1.0), (0.0, 0.0, 0.0)), ((1.0, 2.0, 0.5), (0.0, 0.5, 0.2)),
                                        ((-0.3, 0.0, -1.0), (0.0, 0.1, 0.0))])
def test_a_frustum_sits_at_the_optical_centre_looking_along_the_optical_axis(eye, target):
    R, t = look_at(np.array(eye), np.array(target))
    cam = Camera(Intrinsics.ideal(), R, t)
    wxyz, pos = cv.frustum_pose(cam)
    assert np.allclose(pos, eye, atol=1e-12)
    forward = np.subtract(target, eye) / np.linalg.norm(np.subtract(target, eye))
    # viser's frustum is drawn in the OpenCV camera frame: its +z (forward) must point at the target, its +x
    # along the image's right and +y along the image's down, as the camera projects them
    assert np.allclose(_rotate(wxyz, np.array([0.0, 0.0, 1.0])), forward, atol=1e-9)
    right = _rotate(wxyz, np.array([1.0, 0.0, 0.0]))
    down = _rotate(wxyz, np.array([0.0, 1.0, 0.0]))
    c = cam.intrinsics
    uv, _ = cam.project(np.column_stack([np.array(target), np.array(target) + 0.01 * right,
                                         np.array(target) + 0.01 * down]))
    assert uv[1, 0] > uv[0, 0] + 1 and abs(uv[1, 1] - uv[0, 1]) < 1e-6  # right in the world is right in the image
    assert uv[2, 1] > uv[0, 1] + 1 and abs(uv[2, 0] - uv[0, 0]) < 1e-6  # down in the world is down in the image
    assert abs(uv[0, 0] - c.cx) < 1e-6 and abs(uv[0, 1] - c.cy) < 1e-6


def test_the_rig_above_looks_straight_down():
    rig = rig_above(np.zeros(3), height=1.0, baseline=0.25)
    for cam, x in zip(rig.cameras, (-0.125, 0.125)):
        wxyz, pos = cv.frustum_pose(cam)
        assert np.allclose(pos, [x, 0.0, 1.0])
        assert np.allclose(_rotate(wxyz, np.array([0.0, 0.0, 1.0])), [0.0, 0.0, -1.0], atol=1e-12)


def test_field_of_view_of_a_pinhole():
    fov, aspect = cv.frustum_shape(Intrinsics.ideal(1280, 720, 1000.0))
    assert fov == pytest.approx(2 * math.atan(360 / 1000))  # half the 720 px height at f = 1000 px
    assert aspect == pytest.approx(16 / 9)


def test_the_frusta_scale_with_the_rigs_distance():
    N = np.array([[0.0, 0.2], [0.0, 0.0], [0.0, 0.0]])
    near, far = rig_above(np.array([0.1, 0.0, 0.0]), 1.0), rig_above(np.array([0.1, 0.0, 0.0]), 4.0)
    assert cv.frustum_size(far, N) / cv.frustum_size(near, N) == pytest.approx(
        np.hypot(4.0, 0.125) / np.hypot(1.0, 0.125))


def test_a_thumbnail_circles_each_detection_where_the_marker_is():
    img = np.zeros((720, 1280), np.uint8)
    img[300:311, 600:611] = 255  # a bright marker centred at (605, 305) px
    rgb = cv.camera_thumbnail(img, np.array([[605.0, 305.0]]), width=400)
    assert rgb.shape == (225, 400, 3) and rgb.dtype == np.uint8
    green = np.argwhere((rgb[:, :, 1] > 120) & (rgb[:, :, 0] < 80))  # the circle's pixels
    assert len(green) > 10
    centre = green.mean(axis=0)  # (row, col) of the ring
    s = 400 / 1280
    assert np.allclose(centre, [(305.5) * s - 0.5, (605.5) * s - 0.5], atol=1.0)
    # no detection: no circle, the image as it was (grey levels kept)
    plain = cv.camera_thumbnail(img, np.zeros((0, 2)), width=400)
    assert not ((plain[:, :, 1] > 120) & (plain[:, :, 0] < 80)).any()
    assert (plain[:, :, 0] == plain[:, :, 1]).all() and plain.max() > 200
    assert DETECTED[1] > 150 and DETECTED[0] < 50


def test_a_thumbnail_crosses_the_estimated_nodes_where_the_camera_sees_them():
    img = np.zeros((720, 1280), np.uint8)
    rgb = cv.camera_thumbnail(img, np.zeros((0, 2)), width=400, estimated=np.array([[320.0, 160.0], [np.nan, 5.0]]))
    blue = np.argwhere((rgb[:, :, 2] > 120) & (rgb[:, :, 0] < 120))  # the cross's pixels (ESTIMATED is blue)
    assert len(blue) > 4
    s = 400 / 1280
    assert np.allclose(blue.mean(axis=0), [160.5 * s - 0.5, 320.5 * s - 0.5], atol=1.0)  # one cross: NaN skipped
    assert cv.ESTIMATED[2] > 200 and cv.ESTIMATED[0] < 100


def test_a_thumbnail_refuses_a_colour_image():
    with pytest.raises(ValueError, match="grey"):
        cv.camera_thumbnail(np.zeros((10, 10, 3), np.uint8), np.zeros((0, 2)))


def test_the_frames_error_counts_the_free_nodes_and_names_the_worst():
    T = np.zeros((3, 4))
    E = T.copy()
    E[0, 1] = 0.003  # 3 mm on n2
    E[2, 3] = 0.004  # 4 mm on n4
    E[1, 0] = 0.5  # n1 is pinned: not counted
    err = cv.frame_error(T, E, seen=np.array([True, True, False, True]), free=np.array([False, True, True, True]))
    assert err.max == pytest.approx(0.004) and err.worst == 3
    assert err.rms == pytest.approx(math.sqrt((0.003 ** 2 + 0.004 ** 2) / 3))
    assert err.seen == 3 and err.n == 4
    line = cv.error_text(err, ("n1", "n2", "n3", "n4"), t=1.2)
    assert line == "estimate at t = 1.20 s: error rms 2.89 mm, max 4.00 mm (n4) · 3 of 4 markers seen"
    assert cv.frame_error(T, np.full((3, 4), np.nan)) is None
    assert "none" in cv.error_text(None, ())


def test_a_sub_millimetre_frame_error_keeps_three_significant_figures():
    """The testbed's errors are tens of um: 47.5 and 41.2 um must not both read "0.04 mm"."""
    line = cv.error_text(cv.FrameError(rms=4.12e-5, max=4.75e-5, worst=4, n=6, seen=6), ("n1", "n2", "n3", "n4",
                                                                                            "n5", "n6"), t=5.0)
    assert line == "estimate at t = 5.00 s: error rms 0.0412 mm, max 0.0475 mm (n5) · 6 of 6 markers seen"


def test_the_depth_error_law_is_stated_for_the_rig_at_the_nearest_and_farthest_node():
    """By hand: sigma_z = z^2 sqrt(2) sigma / (f b); 0.497 m: 0.497^2 * 1.41421 * 0.5 / (1000 * 0.25) = 0.699 mm,
    0.726 m: 1.49 mm (the triplex under its framed rig); 8 m up, as the arm's deployment frames it: 181 mm."""
    from structures.vision.cameras import rig_above

    rig = rig_above((0.0, 0.0, 0.2288), 0.497)  # cameras at z 0.7258 m
    N = np.array([[0.1, 0.0, 0.0], [0.0, 0.05, 0.2288]]).T  # a bottom node and a top one
    assert cv.depth_text(rig, N, 0.5) == ("one frame's depth error (z^2 sqrt2 sigma / f b): 0.699-1.49 mm at z "
                                          "497-726 mm (0.5 px, f 1000 px, b 250 mm); the filter averages frames")
    high = cv.depth_text(rig_above((0.0, 0.0, 0.0), 8.0), np.zeros((3, 1)), 0.5)
    assert "181 mm at z 8.00 m" in high
    assert cv.length_text(1.33725) == "1.34 m" and cv.length_text(4e-3) == "4.00 mm"

