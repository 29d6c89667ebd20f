"""Calibration as a lab does it (structures.vision.calibration) on rendered checkerboard views: the rig comes
back from the images alone, noise degrades it gracefully, unusable views are skipped and counted, and the
tensegrity-calibration/1 file round-trips exactly and refuses bad input in one line naming the field.

Tolerances (noise 0, 18 views, 5-40 degree tilts, the default rig: f = 1000 px, b = 0.25 m, 1 m up):
Zhang's method on sub-pixel corners (RMS ~0.05 px, the renderer's anti-aliasing) recovers f to ~0.01 % and
the baseline to ~0.05 mm here; f is held to 0.5 % and the baseline to 1 mm, an order of magnitude of room.
The principal point is the least determined intrinsic (it trades against the board poses' tilt): 2 px.
Rotations to 0.1 degree, the world registration (one floor view) to 1 mm in the cameras' centres."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from structures.model import StructureError
from structures.vision.calibration import (
    CALIBRATION_FORMAT,
    DEFAULT_BOARD,
    MIN_VIEWS,
    Calibration,
    calibrate_stereo,
    calibration_to_dict,
    find_board,
    floor_pose,
    load_calibration,
    save_calibration,
    simulated_calibration,
    simulated_views,
    world_from_board,
)
from structures.vision.cameras import rig_above
from structures.vision.images import Board, MarkerStyle, board_points, render_board

TRUE = rig_above(height=1.0)  # f = 1000 px, principal point (639.5, 359.5), baseline 0.25 m
SIZE = (1280, 720)


def _angle_deg(Ra: np.ndarray, Rb: np.ndarray) -> float:
    """The angle of the rotation between Ra and Rb, degrees."""
    c = (np.trace(Ra.T @ Rb) - 1) / 2
    return math.degrees(math.acos(min(1.0, max(-1.0, c))))


def _relative(rig) -> tuple[np.ndarray, np.ndarray]:
    """(R, t) of the right camera in the left's frame."""
    R = rig.right.R @ rig.left.R.T
    return R, rig.right.t - R @ rig.left.t


@pytest.fixture(scope="module")
def clean() -> Calibration:
    return simulated_calibration(TRUE, views=18, seed=0)


def test_the_intrinsics_come_back_from_the_images(clean):
    assert clean.views_used == 18 and clean.views_skipped == 0
    for cam in clean.rig.cameras:
        i = cam.intrinsics
        assert i.fx == pytest.approx(1000.0, rel=0.005) and i.fy == pytest.approx(1000.0, rel=0.005)
        assert abs(i.cx - 639.5) < 2.0 and abs(i.cy - 359.5) < 2.0
        assert np.abs(i.dist).max() < 0.01
        assert (i.width, i.height) == SIZE
    for rms in (clean.rms_left, clean.rms_right, clean.rms_stereo):
        assert 0 < rms < 0.2


def test_the_baseline_and_relative_pose_come_back(clean):
    assert abs(clean.rig.baseline - 0.25) < 1e-3
    R, t = _relative(clean.rig)
    R0, t0 = _relative(TRUE)
    assert _angle_deg(R, R0) < 0.1
    assert np.abs(t - t0).max() < 1e-3


def test_the_floor_view_puts_the_rig_in_the_world(clean):
    assert clean.world == "board"
    for cam, true in zip(clean.rig.cameras, TRUE.cameras):
        assert np.abs(cam.center - true.center).max() < 1e-3
        assert _angle_deg(cam.R, true.R) < 0.1


def test_noise_degrades_the_calibration_gracefully(clean):
    noisy = simulated_calibration(TRUE, views=18, style=MarkerStyle(noise=12.0, blur_px=0.8), seed=0)
    assert noisy.views_used == 18
    assert noisy.rms_left > clean.rms_left and noisy.rms_right > clean.rms_right
    assert noisy.rms_stereo < 0.5  # still sub-pixel
    for cam in noisy.rig.cameras:
        assert cam.intrinsics.fx == pytest.approx(1000.0, rel=0.01)
    assert abs(noisy.rig.baseline - 0.25) < 3e-3


def test_the_corners_are_found_where_the_board_projects_whatever_its_spin():
    """find_board returns the corners in the board's own order for any turn of the card in its plane (a
    half-turned order would put corner 0 at the far end: 400 px off)."""
    board = DEFAULT_BOARD
    cam = TRUE.left
    for spin_deg in (0, 90, 180, 270, 135):
        a = math.radians(spin_deg)
        Rz = np.array([[math.cos(a), -math.sin(a), 0], [math.sin(a), math.cos(a), 0], [0, 0, 1]])
        R_wb = np.diag([1.0, -1.0, -1.0]) @ Rz
        centre = np.array([(board.cols - 1) * board.square / 2, (board.rows - 1) * board.square / 2, 0])
        t_wb = np.array([-0.125, 0.0, 0.2]) - R_wb @ centre
        img = render_board(cam, board, R_wb, t_wb)
        found = find_board(img, board)
        assert found is not None, spin_deg
        expected, _ = cam.project(R_wb @ board_points(board) + t_wb[:, None])
        assert np.abs(found - expected).max() < 0.2, spin_deg


def test_a_detection_in_any_of_the_four_orders_is_put_back_in_the_boards_own():
    """OpenCV 5 orders an odd x even board itself; older versions gave some views half-turned or mirrored,
    which would pair corner k of the left image with another corner of the right. find_board's check (the
    black outer square at corner 0, the face seen from the front) undoes any of the four orders."""
    from structures.vision.calibration import _oriented

    board, cam = DEFAULT_BOARD, TRUE.left
    R_wb, t_wb = floor_pose(TRUE, board, floor_z=0.3)
    img = render_board(cam, board, R_wb, t_wb)
    expected, _ = cam.project(R_wb @ board_points(board) + t_wb[:, None])
    grid = expected.reshape(board.rows, board.cols, 2)
    for order in (grid, grid[::-1, ::-1], grid[:, ::-1], grid[::-1, :]):
        got = _oriented(order.copy(), img, board)
        assert got is not None and np.abs(got - grid).max() < 1e-12


def test_a_view_without_the_board_is_skipped_and_counted():
    lefts, rights = simulated_views(TRUE, views=7, seed=3)
    blank = np.full((720, 1280), 60, np.uint8)
    cal = calibrate_stereo(lefts + [blank], rights + [rights[0]], DEFAULT_BOARD, SIZE)
    assert (cal.views_used, cal.views_skipped) == (7, 1)


def test_too_few_views_is_a_clear_error():
    lefts, rights = simulated_views(TRUE, views=MIN_VIEWS - 1, seed=1)
    with pytest.raises(StructureError, match=rf"found in both images of only {MIN_VIEWS - 1} of {MIN_VIEWS - 1} "
                                             rf"views; at least {MIN_VIEWS} are needed"):
        calibrate_stereo(lefts, rights, DEFAULT_BOARD, SIZE)


def test_unpaired_or_wrongly_sized_images_are_refused():
    lefts, rights = simulated_views(TRUE, views=2, seed=1)
    with pytest.raises(StructureError, match="2 left images but 1 right images"):
        calibrate_stereo(lefts, rights[:1], DEFAULT_BOARD, SIZE)
    with pytest.raises(StructureError, match=r"left_images\[1\]: 640x360 px, but the calibration is of 1280x720"):
        calibrate_stereo([lefts[0], lefts[1][::2, ::2]], rights, DEFAULT_BOARD, SIZE)


def test_an_ambiguous_board_is_refused():
    with pytest.raises(StructureError, match="one of the two must be even and the other odd"):
        Board(8, 6, 0.04)


def test_a_floor_view_without_the_board_is_a_clear_error(clean):
    blank = np.full((720, 1280), 60, np.uint8)
    R_wb, t_wb = floor_pose(TRUE, DEFAULT_BOARD)
    with pytest.raises(StructureError, match="floor view: the 9x6 board was not found in the left image"):
        world_from_board(clean, blank, blank, R_wb, t_wb)


# ---------------------------------------------------------------------------------------------- the file
def test_the_file_round_trips_exactly(clean, tmp_path):
    path = tmp_path / "cal.json"
    save_calibration(clean, path)
    back = load_calibration(path)
    assert calibration_to_dict(back) == calibration_to_dict(clean)
    for a, b in zip(back.rig.cameras, clean.rig.cameras):
        assert np.array_equal(a.R, b.R) and np.array_equal(a.t, b.t) and a.intrinsics == b.intrinsics
    assert json.loads(path.read_text())["format"] == CALIBRATION_FORMAT
    assert [p.name for p in tmp_path.iterdir()] == ["cal.json"]  # no temporary left behind


def test_saving_into_a_missing_folder_is_a_clear_error(clean, tmp_path):
    with pytest.raises(StructureError, match="cannot write: folder .* does not exist"):
        save_calibration(clean, tmp_path / "nope" / "cal.json")


def _edited(clean, edit) -> dict:
    obj = json.loads(json.dumps(calibration_to_dict(clean)))
    edit(obj)
    return obj


BAD = [
    ("format", lambda o: o.update(format="tensegrity-structure/1"), "format: expected 'tensegrity-calibration/1'"),
    ("missing", lambda o: o.pop("right"), "right: missing"),
    ("unknown", lambda o: o.update(extra=1), "extra: unknown field"),
    ("fx", lambda o: o["left"].update(fx=-1000.0), "left.fx: must be a positive number"),
    ("fx-string", lambda o: o["right"].update(fx="1000"), "right.fx: must be a positive number"),
    ("dist", lambda o: o["left"].update(dist=[0.0, 0.0]), "left.dist: expected 5 finite numbers"),
    ("R", lambda o: o["right"].update(R=[[2, 0, 0], [0, 1, 0], [0, 0, 1]]), "right.R: not a rotation"),
    ("t-nan", lambda o: o["left"].update(t=[0.0, "nan", 0.0]), "left.t: expected 3 finite numbers"),
    ("size", lambda o: o.update(image_size=[1280]), "image_size: expected [width, height]"),
    ("huge", lambda o: o.update(image_size=[10**9, 720]), "image_size[0]: must be a whole number from 16 to 8192"),
    ("world", lambda o: o.update(world="moon"), "world: expected one of left-camera, board"),
    ("board", lambda o: o["board"].update(cols=8), "board: 8x6 inner corners"),
    ("rms", lambda o: o["rms_px"].update(stereo=-1.0), "rms_px.stereo: must be a number >= 0"),
    ("views", lambda o: o["views"].update(used=2.5), "views.used: must be a whole number"),
]


@pytest.mark.parametrize("name, edit, message", BAD, ids=[b[0] for b in BAD])
def test_a_bad_file_is_refused_in_one_line_naming_the_field(clean, tmp_path, name, edit, message):
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(_edited(clean, edit)))
    with pytest.raises(StructureError) as err:
        load_calibration(path)
    text = str(err.value)
    assert text.startswith(f"{path}: ") and message in text and "\n" not in text


@pytest.mark.parametrize("content, message", [("{", "invalid JSON"), ("[]", "expected an object"),
                                              ("x" * (2**20 + 1), "file too large")])
def test_a_file_that_is_not_a_calibration_is_refused(tmp_path, content, message):
    path = tmp_path / "bad.json"
    path.write_text(content)
    with pytest.raises(StructureError, match=message):
        load_calibration(path)


def test_a_device_is_not_read():
    with pytest.raises(StructureError, match="/dev/zero"):
        load_calibration("/dev/zero")
