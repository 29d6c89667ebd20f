"""What the lab camera sees (structures.vision.images): markers where the nodes project, members that hide
markers behind them, sizes from depth, and the sensor's blur, exposure and noise."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from structures.model import Structure, StructureError
from structures.vision.cameras import Camera, Intrinsics, rig_above
from structures.vision.images import MarkerStyle, render_stereo, render_view

RIG = rig_above(height=1.0)  # both cameras 1 m above the origin, looking down; f = 1000 px
CAM = RIG.left  # optical centre at (-0.125, 0, 1)
F = 1000.0


def _pixel(camera: Camera, X) -> tuple[int, int]:
    """(row, col) of the pixel where world point X projects (pinhole arithmetic, written out here)."""
    Xc = camera.R @ np.asarray(X, float) + camera.t
    u = F * Xc[0] / Xc[2] + camera.intrinsics.cx
    v = F * Xc[1] / Xc[2] + camera.intrinsics.cy
    return int(round(v)), int(round(u))


def _on_sight_line(X, depth: float) -> np.ndarray:
    """The point at ``depth`` m along the left camera's line of sight to X (its depth is 1 m)."""
    C = CAM.center
    return C + depth * (np.asarray(X, float) - C)


def _structure(nodes, bars=(), strings=()) -> Structure:
    return Structure.build(np.asarray(nodes, float).T, bars=bars, strings=strings)


MARKER = (0.0, 0.0, 0.0)  # depth 1 m from the left camera


def test_a_marker_is_bright_at_its_node_and_a_bar_dark_along_it():
    s = _structure([MARKER, (0.2, 0.0, 0.0)], bars=[(0, 1)])
    style = MarkerStyle()
    img = render_view(CAM, s, s.N, style)
    assert img.shape == (720, 1280) and img.dtype == np.uint8
    assert img[_pixel(CAM, MARKER)] == style.marker
    assert img[_pixel(CAM, (0.1, 0.0, 0.0))] == style.member
    assert img[5, 5] == style.background


@pytest.mark.parametrize("depth, hidden", [(0.7, True), (1.3, False)])
def test_a_bar_between_the_camera_and_a_marker_hides_it(depth, hidden):
    """A bar crossing the line of sight to node n1 in front of it (0.7 m from the camera) hides the marker;
    the same bar behind it (1.3 m) does not."""
    c = _on_sight_line(MARKER, depth)
    s = _structure([MARKER, (0.2, 0.0, 0.0), c + (0, -0.1, 0), c + (0, 0.1, 0)], bars=[(0, 1), (2, 3)])
    style = MarkerStyle()
    value = render_view(CAM, s, s.N, style)[_pixel(CAM, MARKER)]
    assert value == (style.member if hidden else style.marker)


def test_a_string_in_front_hides_a_marker_too():
    c = _on_sight_line(MARKER, 0.6)
    style = MarkerStyle(string_width=0.004)  # 6.7 px at 0.6 m: covers the centre pixel
    s = Structure.build(np.array([MARKER, (0.2, 0, 0), c + (0, -0.1, 0), c + (0, 0.1, 0)]).T, bars=[(0, 1)],
                        strings=[(2, 3)], pinned=[2, 3])
    assert render_view(CAM, s, s.N, style)[_pixel(CAM, MARKER)] == style.member


def test_a_marker_caps_its_own_bar_even_when_the_bar_points_at_the_camera():
    """The bar from n1 runs straight towards the lens: its midpoint is nearer than the marker, but the
    marker is the node's end cap and stays visible."""
    s = _structure([MARKER, _on_sight_line(MARKER, 0.5)], bars=[(0, 1)])
    style = MarkerStyle()
    assert render_view(CAM, s, s.N, style)[_pixel(CAM, MARKER)] == style.marker


@pytest.mark.parametrize("z", [0.0, 0.5])
def test_the_marker_disc_has_the_projected_size_of_the_ball(z):
    """Area of the bright disc = pi (f R / sqrt(d^2 - R^2))^2 at depth d = 1 - z m (a sphere's silhouette)."""
    style = MarkerStyle(marker_radius=0.01)
    node = (-0.125, 0.0, z)  # straight below the left camera
    s = _structure([node, (-0.125, 0.3, z)], bars=[(0, 1)])
    img = render_view(CAM, s, s.N, style)
    d = 1.0 - z
    r = F * 0.01 / math.sqrt(d * d - 0.01 ** 2)
    row, col = _pixel(CAM, node)
    patch = img[row - 60:row + 61, col - 60:col + 61].astype(float)
    # the marker's light above the background, counted in units of the full marker level (antialiased edge)
    light = np.clip((patch - style.background) / (style.marker - style.background), 0, 1)
    light[patch < style.background] = 0  # the dark bar is no light
    assert light.sum() == pytest.approx(math.pi * r * r, rel=0.03)


def test_noise_has_the_asked_sigma_and_is_reproducible():
    s = _structure([MARKER, (0.2, 0.0, 0.0)], bars=[(0, 1)])
    style = MarkerStyle(noise=4.0)
    a = render_view(CAM, s, s.N, style, np.random.default_rng(7))
    b = render_view(CAM, s, s.N, style, np.random.default_rng(7))
    c = render_view(CAM, s, s.N, style, np.random.default_rng(8))
    assert np.array_equal(a, b) and not np.array_equal(a, c)
    bg = a[:200, :400].astype(float)  # nothing drawn there
    assert bg.mean() == pytest.approx(style.background, abs=0.05)
    # whole grey levels: the variance is sigma^2 plus the rounding's 1/12 level^2
    assert bg.std() == pytest.approx(math.sqrt(16.0 + 1 / 12), rel=0.03)


def test_exposure_is_a_gain_that_saturates():
    s = _structure([MARKER, (0.2, 0.0, 0.0)], bars=[(0, 1)])
    img = render_view(CAM, s, s.N, MarkerStyle(exposure=2.0))
    assert img[5, 5] == 120  # 2 x 60
    assert img[_pixel(CAM, MARKER)] == 255  # 2 x 235 saturates
    assert img[_pixel(CAM, (0.1, 0, 0))] == 40


def test_blur_spreads_a_marker_but_keeps_its_centroid():
    node = (0.0123, -0.0311, 0.0)
    s = _structure([node, (0.0123, -0.3, 0.0)], bars=[(0, 1)])
    sharp = render_view(CAM, s, s.N, MarkerStyle())
    blurred = render_view(CAM, s, s.N, MarkerStyle(blur_px=2.0))
    Xc = CAM.R @ np.array(node) + CAM.t
    u0 = F * Xc[0] / Xc[2] + 639.5
    row, col = _pixel(CAM, node)
    top = lambda img: int(np.count_nonzero(img[row - 20:row - 5, col - 20:col + 21] > 61))
    assert top(blurred) > top(sharp)  # light spread beyond the disc
    # the centroid of the light in the rows above the bar: the marker's half-disc is symmetric in u
    patch = np.clip(blurred[row - 20:row - 2, col - 25:col + 26].astype(float) - 60, 0, None)
    cu = (patch.sum(axis=0) * np.arange(col - 25, col + 26)).sum() / patch.sum()
    assert cu == pytest.approx(u0, abs=0.05)
    assert blurred[5, 5] == 60  # the background far away is untouched


def test_the_marker_sits_where_the_distorted_lens_puts_it():
    dist = (-0.25, 0.08, 0.001, -0.001, 0.0)
    intr = Intrinsics(1000.0, 1000.0, 639.5, 359.5, 1280, 720, dist)
    cam = Camera(intr, CAM.R, CAM.t)
    node = np.array([0.3, 0.2, 0.0])  # far off axis: ~70 px of distortion
    s = _structure([node, node + (0.0, 0.1, 0.0)], bars=[(0, 1)])
    img = render_view(cam, s, s.N, MarkerStyle())
    expected, _ = cv2.projectPoints((cam.R @ node + cam.t)[None, :], np.zeros(3), np.zeros(3), intr.K, intr.distortion)
    u, v = expected.ravel()
    ideal_u = 1000.0 * (cam.R @ node + cam.t)[0] / (cam.R @ node + cam.t)[2] + 639.5
    assert abs(u - ideal_u) > 20  # the test means something: the lens moves the marker
    assert img[int(round(v)) - 4, int(round(u))] == 235  # the marker's upper half (the bar runs down)


def test_render_stereo_is_two_views_of_one_scene():
    s = _structure([MARKER, (0.2, 0.0, 0.0)], bars=[(0, 1)])
    left, right = render_stereo(RIG, s, s.N, MarkerStyle())
    assert left[_pixel(RIG.left, MARKER)] == 235 and right[_pixel(RIG.right, MARKER)] == 235
    # disparity f b / z = 250 px between the two images of the marker
    assert _pixel(RIG.left, MARKER)[1] - _pixel(RIG.right, MARKER)[1] == 250


def test_nodes_behind_the_camera_are_not_drawn_and_do_not_crash():
    s = _structure([MARKER, (0.0, 0.0, 2.0)], bars=[(0, 1)])  # n2 above the camera (behind it)
    img = render_view(CAM, s, s.N, MarkerStyle())
    assert img[_pixel(CAM, MARKER)] == 235


@pytest.mark.parametrize("field, value", [("noise", -1.0), ("blur_px", float("nan")), ("exposure", 0.0),
                                          ("marker_radius", 0.0), ("background", 300), ("member", 1.5)])
def test_a_bad_style_is_refused_naming_the_field(field, value):
    with pytest.raises(StructureError, match=rf"style\.{field}:"):
        MarkerStyle(**{field: value})


def test_node_positions_of_the_wrong_shape_or_not_finite_are_refused():
    s = _structure([MARKER, (0.2, 0.0, 0.0)], bars=[(0, 1)])
    with pytest.raises(StructureError, match=r"N: expected node positions of shape \(3, 2\)"):
        render_view(CAM, s, np.zeros((3, 3)))
    N = s.N.copy()
    N[1, 1] = np.nan
    with pytest.raises(StructureError, match="node n2"):
        render_view(CAM, s, N)


def test_a_board_seen_through_a_distorted_lens_has_its_corners_where_the_lens_puts_them():
    from structures.vision.calibration import board_on_floor, find_board
    from structures.vision.images import Board, board_points, render_board

    dist = (-0.2, 0.05, 0.0005, -0.0005, 0.0)
    intr = Intrinsics(1000.0, 1000.0, 639.5, 359.5, 1280, 720, dist)
    cam = rig_above((0.0, 0.0, 0.0), 1.0, 0.25, intr).left
    board = Board(9, 6, 0.05)
    R_b, t_b = board_on_floor(board, (-0.05, 0.05, 0.0))
    found = find_board(render_board(cam, board, R_b, t_b), board)
    assert found is not None
    expected, _ = cam.project(R_b @ board_points(board) + t_b[:, None])
    err = np.linalg.norm(found.reshape(-1, 2) - expected, axis=1)
    ideal, _ = Camera(Intrinsics.ideal(), cam.R, cam.t).project(R_b @ board_points(board) + t_b[:, None])
    assert np.abs(ideal - expected).max() > 5  # the lens bends the board by pixels: the test can tell
    assert err.max() < 0.2, err.max()
