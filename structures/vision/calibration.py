"""Calibration of the stereo rig as a lab does it (Sec. 5.2.1): checkerboard views seen by both cameras, the
inner corners found (``cv2.findChessboardCorners`` and ``cv2.cornerSubPix``), each camera calibrated on its own
(``cv2.calibrateCamera``: Zhang 2000's planar method with Brown-Conrady distortion, k3 held at 0 as OpenCV
advises for ordinary lenses), then the pose of the right camera relative to the left
(``cv2.stereoCalibrate`` with the intrinsics fixed). The root-mean-square reprojection errors of the three
fits, px, and the number of views used and skipped (the board not found in one of the two images) are kept.

The world frame. :func:`calibrate_stereo` returns the rig in the left camera's frame (``world =
"left-camera"``: left R = I, t = 0). The loop needs the estimate in the structure's world, so
:func:`world_from_board` registers the rig to the lab's world by one more view of the board lying at a
known pose (on the floor): the board's pose is fitted to its corners in both images (``cv2.solvePnP``, then
refined on both cameras' reprojection), and both cameras are re-expressed in the world (``world =
"board"``). :func:`simulated_calibration` does all of it on rendered views (``structures.vision.images``):
it renders, detects and fits; it never reads the true parameters, only the true rig to render with.

File format ``tensegrity-calibration/1`` (JSON)::

    {"format": "tensegrity-calibration/1", "world": "board" | "left-camera", "image_size": [W, H],
     "board": {"cols": 9, "rows": 6, "square": 0.04},
     "rms_px": {"left": ..., "right": ..., "stereo": ...}, "views": {"used": 18, "skipped": 0},
     "left":  {"fx": px, "fy": px, "cx": px, "cy": px, "dist": [k1, k2, p1, p2, k3], "R": [[3 x 3]], "t": [3] m},
     "right": {...}}

(R, t map the world into each camera: X_c = R X + t.) Floats are written as Python's repr, so a file read
back gives the same numbers exactly; a bad file is refused in one line naming the field.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from scipy.optimize import least_squares

from .. import limits
from ..fileio import atomic_write_text
from ..model import StructureError
from .cameras import Camera, Intrinsics, StereoRig
from .images import Board, MarkerStyle, board_outline, board_points, render_board

__all__ = ["Calibration", "calibrate_stereo", "find_board", "world_from_board", "simulated_views",
           "board_on_floor", "floor_pose", "floor_views", "simulated_calibration", "read_image_folder", "save_calibration",
           "load_calibration", "calibration_to_dict", "calibration_from_dict", "CALIBRATION_FORMAT", "DEFAULT_BOARD", "MIN_VIEWS", "MAX_VIEWS", "WORLDS"]

CALIBRATION_FORMAT = "tensegrity-calibration/1"
#: 9 x 6 inner corners of 40 mm: a 0.48 x 0.36 m card (with its margin) that fills a third to a half of a
#: 1280 x 720 image at 0.5 to 1.2 m
DEFAULT_BOARD = Board(9, 6, 0.04)
MIN_VIEWS = 5  # views with the board found in both images below which calibration is refused
MAX_VIEWS = 200  # views one calibration reads (a lab takes 15-20)
WORLDS = ("left-camera", "board")
MAX_CALIBRATION_BYTES = 2**20
_SUBPIX = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 50, 1e-4)
_STEREO = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 100, 1e-9)
_FIELDS = ("format", "world", "image_size", "board", "rms_px", "views", "left", "right")
_CAMERA_FIELDS = ("fx", "fy", "cx", "cy", "dist", "R", "t")


@dataclasses.dataclass(frozen=True)
class Calibration:
    """A calibrated stereo rig: ``rig`` (both cameras in the ``world`` frame: "left-camera" or "board", see
    the module docstring), the reprojection RMS of each camera's fit and of the stereo fit, px, the views
    used and skipped, and the ``board`` measured."""

    rig: StereoRig
    rms_left: float
    rms_right: float
    rms_stereo: float
    views_used: int
    views_skipped: int
    board: Board
    world: str = "left-camera"

    @property
    def image_size(self) -> tuple[int, int]:
        """(width, height) px."""
        return self.rig.left.intrinsics.width, self.rig.left.intrinsics.height


# ---------------------------------------------------------------------------------------------- corners
def _grey(image: Any, where: str, size: tuple[int, int]) -> np.ndarray:
    img = np.asarray(image)
    if img.ndim == 3 and img.shape[2] in (3, 4):
        img = cv2.cvtColor(np.ascontiguousarray(img[..., :3]), cv2.COLOR_BGR2GRAY)
    if img.ndim != 2 or img.dtype != np.uint8:
        raise StructureError(f"{where}: expected an 8-bit grey or colour image, got shape {img.shape} {img.dtype}")
    if (img.shape[1], img.shape[0]) != tuple(size):
        raise StructureError(f"{where}: {img.shape[1]}x{img.shape[0]} px, but the calibration is of "
                             f"{size[0]}x{size[1]} px images")
    return np.ascontiguousarray(img)


def _patch(img: np.ndarray, p: np.ndarray) -> float | None:
    """Mean grey level of the 3 x 3 pixels around p (2,) px; None outside the image."""
    c, r = int(round(float(p[0]))), int(round(float(p[1])))
    if not (1 <= r < img.shape[0] - 1 and 1 <= c < img.shape[1] - 1):
        return None
    return float(img[r - 1:r + 2, c - 1:c + 2].mean())


def _outer(g: np.ndarray, r: int, c: int, dr: int, dc: int) -> np.ndarray:
    """The centre of the square diagonally outside grid corner g[r, c] (its inner neighbour g[r+dr, c+dc])."""
    return g[r, c] + 0.5 * (g[r, c] - g[r + dr, c + dc])


def _oriented(grid: np.ndarray, img: np.ndarray, board: Board) -> np.ndarray | None:
    """The corners (rows, cols, 2) px in the board's own order (corner 0: the one whose outer square is black,
    the board's x then y axes turning as the image's u then v do: its printed face seen), whichever of the
    four orders a detection came in; None if no order fits (not the board's face)."""
    for g in (grid, grid[::-1, ::-1], grid[:, ::-1], grid[::-1, :]):
        ex, ey = g[0, -1] - g[0, 0], g[-1, 0] - g[0, 0]
        if ex[0] * ey[1] - ex[1] * ey[0] <= 0:  # mirrored: the face would be seen from behind
            continue
        dark = _patch(img, _outer(g, 0, 0, 1, 1))
        light = _patch(img, _outer(g, 0, -1, 1, -1) if board.cols % 2 else _outer(g, -1, 0, -1, 1))
        if dark is not None and light is not None and dark < light - 10.0:
            return g
    return None


def find_board(image: np.ndarray, board: Board) -> np.ndarray | None:
    """(cols rows, 2) float32 the board's inner corners in ``image`` (uint8 grey), px, in
    :func:`~structures.vision.images.board_points`' order: cv2.findChessboardCorners, refined by
    cv2.cornerSubPix in a window of 0.4 of the corner spacing (2..11 px); None when not found."""
    flags = cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE | cv2.CALIB_CB_FAST_CHECK
    found, corners = cv2.findChessboardCorners(image, board.pattern, None, flags)
    if not found or corners is None or len(corners) != board.cols * board.rows:
        return None
    grid = corners.reshape(board.rows, board.cols, 2)
    spacing = float(min(np.linalg.norm(np.diff(grid, axis=1), axis=2).min(),
                        np.linalg.norm(np.diff(grid, axis=0), axis=2).min()))
    half = int(np.clip(0.4 * spacing, 2, 11))
    corners = cv2.cornerSubPix(image, corners, (half, half), (-1, -1), _SUBPIX)
    g = _oriented(corners.reshape(board.rows, board.cols, 2).astype(np.float64), image, board)
    return None if g is None else g.reshape(-1, 2).astype(np.float32)


# ---------------------------------------------------------------------------------------------- fits
def _intrinsics(K: np.ndarray, dist: np.ndarray, size: tuple[int, int]) -> Intrinsics:
    d = np.zeros(5)
    d[:min(5, dist.size)] = dist.ravel()[:5]
    return Intrinsics(float(K[0, 0]), float(K[1, 1]), float(K[0, 2]), float(K[1, 2]), int(size[0]), int(size[1]),
                      tuple(float(x) for x in d))


def _rotation(R: np.ndarray) -> np.ndarray:
    """The rotation nearest R (3, 3) (SVD): OpenCV's are rotations to rounding."""
    U, _, Vt = np.linalg.svd(np.asarray(R, float))
    return U @ np.diag([1.0, 1.0, np.linalg.det(U @ Vt)]) @ Vt


def _corner_views(left: Sequence[Any], right: Sequence[Any], board: Board, size: tuple[int, int],
                  progress: Callable[[int, int], None] | None) -> tuple[list[np.ndarray], list[np.ndarray], int]:
    """The corners of the views whose board is found in both images: (left list, right list, skipped)."""
    ptsL, ptsR, skipped = [], [], 0
    total = len(left)
    for k, (L, R) in enumerate(zip(left, right)):
        cl = find_board(_grey(L, f"left_images[{k}]", size), board)
        cr = find_board(_grey(R, f"right_images[{k}]", size), board) if cl is not None else None
        if cl is None or cr is None:
            skipped += 1
        else:
            ptsL.append(cl)
            ptsR.append(cr)
        if progress is not None:
            progress(k + 1, total)
    return ptsL, ptsR, skipped


def calibrate_stereo(left_images: Sequence[np.ndarray], right_images: Sequence[np.ndarray], board: Board,
                     image_size: tuple[int, int], progress: Callable[[int, int], None] | None = None) -> Calibration:
    """Calibrate a stereo rig from pairs of board views (uint8 grey or BGR images, ``image_size`` = (width,
    height) px): corners found in both images of a pair, or the pair skipped (counted); each camera by
    cv2.calibrateCamera (Zhang 2000), then the right's pose relative to the left by cv2.stereoCalibrate with
    CALIB_FIX_INTRINSIC. The rig comes in the left camera's frame (world "left-camera").
    ``progress(done, total)`` is called after each pair. Fewer than :data:`MIN_VIEWS` usable pairs is a
    StructureError saying how many were found."""
    n = len(left_images)
    if n != len(right_images):
        raise StructureError(f"calibration: {n} left images but {len(right_images)} right images; they go in pairs")
    if not 0 < n <= MAX_VIEWS:
        raise StructureError(f"calibration: {n} views; give 1 to {MAX_VIEWS} (a lab takes 15-20)")
    size = (int(image_size[0]), int(image_size[1]))
    ptsL, ptsR, skipped = _corner_views(left_images, right_images, board, size, progress)
    if len(ptsL) < MIN_VIEWS:
        raise StructureError(f"calibration: the {board.cols}x{board.rows} board was found in both images of only "
                             f"{len(ptsL)} of {n} views; at least {MIN_VIEWS} are needed (the whole card in both "
                             f"cameras' view, at varied tilts and positions)")
    obj = [board_points(board).T.astype(np.float32)] * len(ptsL)
    flags = cv2.CALIB_FIX_K3
    rmsL, K1, d1, _, _ = cv2.calibrateCamera(obj, ptsL, size, None, None, flags=flags)  # Zhang 2000
    rmsR, K2, d2, _, _ = cv2.calibrateCamera(obj, ptsR, size, None, None, flags=flags)
    rmsS, K1, d1, K2, d2, R, T, _, _ = cv2.stereoCalibrate(obj, ptsL, ptsR, K1, d1, K2, d2, size,
                                                           flags=cv2.CALIB_FIX_INTRINSIC, criteria=_STEREO)
    try:
        left = Camera(_intrinsics(K1, d1, size), np.eye(3), np.zeros(3))
        right = Camera(_intrinsics(K2, d2, size), _rotation(R), np.asarray(T, float).ravel())
    except ValueError as exc:
        raise StructureError(f"calibration: the fit is not a camera ({exc}); the views may be too alike") from None
    return Calibration(StereoRig(left, right), float(rmsL), float(rmsR), float(rmsS), len(ptsL), skipped, board)


def _pose_residuals(x: np.ndarray, obj: np.ndarray, rig: StereoRig, uvL: np.ndarray, uvR: np.ndarray) -> np.ndarray:
    """Reprojection residuals, px, in both images of the board posed x = (rvec, t) in the left camera's frame."""
    R_lb = cv2.Rodrigues(x[:3])[0]
    R_rl = rig.right.R @ rig.left.R.T
    t_rl = rig.right.t - R_rl @ rig.left.t
    X_left = R_lb @ obj + x[3:, None]
    out = []
    for cam, Xc, uv in ((rig.left, X_left, uvL), (rig.right, R_rl @ X_left + t_rl[:, None], uvR)):
        p, _ = cv2.projectPoints(Xc.T.copy(), np.zeros(3), np.zeros(3), cam.intrinsics.K, cam.intrinsics.distortion)
        out.append((p.reshape(-1, 2) - uv).ravel())
    return np.concatenate(out)


def world_from_board(calibration: Calibration, left_image: np.ndarray, right_image: np.ndarray,
                     R_wb: np.ndarray, t_wb: np.ndarray) -> Calibration:
    """The calibration re-expressed in the lab's world, given one view of the calibration's board lying at
    the known pose X_world = R_wb X_board + t_wb (R_wb (3, 3), t_wb (3,) m: e.g. flat on the floor). The
    board's pose in the left camera comes from cv2.solvePnP on the left image, refined by least squares on
    the reprojection in both images; then X_left = R_lb X_board + t_lb gives the left camera's world pose
    R = R_lb R_wb^T, t = t_lb - R t_wb, and the right's follows by the stereo pose."""
    board, rig = calibration.board, calibration.rig
    uv = []
    for name, img in (("left", left_image), ("right", right_image)):
        c = find_board(_grey(img, f"floor view: {name} image", calibration.image_size), board)
        if c is None:
            raise StructureError(f"floor view: the {board.cols}x{board.rows} board was not found in the {name} image")
        uv.append(c.astype(np.float64))
    obj = board_points(board)
    ok, rvec, tvec = cv2.solvePnP(obj.T.copy(), uv[0], rig.left.intrinsics.K, rig.left.intrinsics.distortion)
    if not ok:
        raise StructureError("floor view: the board's pose could not be fitted to its corners")
    # the board's pose in the left camera's frame (rig.left may not be the identity: compose with it)
    fit = least_squares(_pose_residuals, np.concatenate([rvec.ravel(), tvec.ravel()]), method="lm",
                        args=(obj, rig, uv[0], uv[1]))
    R_lb, t_lb = cv2.Rodrigues(fit.x[:3])[0], fit.x[3:]
    R_wb, t_wb = _rotation(np.asarray(R_wb, float).reshape(3, 3)), np.asarray(t_wb, float).reshape(3)
    R_L = R_lb @ R_wb.T
    t_L = t_lb - R_L @ t_wb
    R_rl = rig.right.R @ rig.left.R.T  # the stereo pose: X_right = R_rl X_left + t_rl
    t_rl = rig.right.t - R_rl @ rig.left.t
    left = Camera(rig.left.intrinsics, _rotation(R_L), t_L)
    right = Camera(rig.right.intrinsics, _rotation(R_rl @ R_L), R_rl @ t_L + t_rl)
    return dataclasses.replace(calibration, rig=StereoRig(left, right), world="board")


# ---------------------------------------------------------------------------------------------- simulated lab
def _rot(axis: np.ndarray, angle: float) -> np.ndarray:
    return cv2.Rodrigues(np.asarray(axis, float) * angle)[0]


def _board_in_view(rig: StereoRig, board: Board, R_wb: np.ndarray, t_wb: np.ndarray, margin: float = 10.0) -> bool:
    """Whether the whole card is in front of both cameras, inside both images by ``margin`` px, its face
    towards them."""
    corners = R_wb @ board_outline(board) + t_wb[:, None]
    for cam in rig.cameras:
        if float((cam.center - t_wb) @ R_wb[:, 2]) >= 0:  # the camera is behind the printed face
            return False
        uv, z = cam.project(corners)
        if not (np.all(z > 0.05) and np.all(cam.visible(uv, margin))):
            return False
    return True


def _board_pose(rig: StereoRig, board: Board, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray] | None:
    """A random plausible pose of a hand-held board: facing the rig, tilted 5-40 degrees about a random axis
    in its plane, turned any way in its plane, centred on a ray near the rig's axis at a depth where the card
    spans 30-70 % of the image width."""
    intr = rig.left.intrinsics
    mid = (rig.left.center + rig.right.center) / 2
    Rc = rig.left.R.T  # columns: the left camera's axes in the world
    card = (board.cols + 3) * board.square
    d = rng.uniform(intr.fx * card / (0.7 * intr.width), intr.fx * card / (0.3 * intr.width))
    ray = Rc @ np.array([rng.uniform(-0.25, 0.25), rng.uniform(-0.2, 0.2), 1.0])
    centre = mid + d * ray / np.linalg.norm(ray)
    phi = rng.uniform(0, 2 * math.pi)
    tilt = _rot([math.cos(phi), math.sin(phi), 0.0], math.radians(rng.uniform(5.0, 40.0)))
    spin = _rot([0.0, 0.0, 1.0], rng.uniform(-math.pi, math.pi))
    R_wb = Rc @ tilt @ spin
    c_board = np.array([(board.cols - 1) * board.square / 2, (board.rows - 1) * board.square / 2, 0.0])
    t_wb = centre - R_wb @ c_board
    return (R_wb, t_wb) if _board_in_view(rig, board, R_wb, t_wb) else None


def simulated_views(rig: StereoRig, board: Board = DEFAULT_BOARD, views: int = 18, style: MarkerStyle | None = None,
                    seed: int = 0, progress: Callable[[int, int], None] | None = None
                    ) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """(left images, right images) of ``views`` hand-held board poses (:func:`_board_pose`, seeded) rendered by
    the rig's cameras (:func:`~structures.vision.images.render_board`); ``progress(done, total)`` after each."""
    if not (isinstance(views, (int, np.integer)) and 1 <= views <= MAX_VIEWS):
        raise StructureError(f"views: must be a whole number from 1 to {MAX_VIEWS}, got {views!r}")
    rng = np.random.default_rng(seed)
    lefts, rights = [], []
    for _ in range(int(views)):
        pose = None
        for _try in range(500):
            pose = _board_pose(rig, board, rng)
            if pose is not None:
                break
        if pose is None:
            raise StructureError(f"board: a {board.cols}x{board.rows} board of {board.square:g} m squares does not fit "
                                 f"in both cameras' view at any pose tried (a smaller square, or a wider view)")
        lefts.append(render_board(rig.left, board, *pose, style, rng))
        rights.append(render_board(rig.right, board, *pose, style, rng))
        if progress is not None:
            progress(len(lefts), int(views))
    return lefts, rights


def board_on_floor(board: Board, centre: np.ndarray = (0.0, 0.0, 0.0)) -> tuple[np.ndarray, np.ndarray]:
    """(R_wb, t_wb): the board lying face up on a horizontal floor, the middle of its inner corners at
    ``centre`` (3,) m, its x (along the cols side) along world +x and its y along world -y (so its z, into
    the card, points down)."""
    R_wb = np.diag([1.0, -1.0, -1.0])
    c_board = np.array([(board.cols - 1) * board.square / 2, (board.rows - 1) * board.square / 2, 0.0])
    return R_wb, np.asarray(centre, float).reshape(3) - R_wb @ c_board


def floor_pose(rig: StereoRig, board: Board, floor_z: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """(R_wb, t_wb): :func:`board_on_floor` on the floor z = ``floor_z`` m, centred below the rig's midpoint."""
    mid = (rig.left.center + rig.right.center) / 2
    return board_on_floor(board, (mid[0], mid[1], floor_z))


def simulated_calibration(rig_true: StereoRig, board: Board = DEFAULT_BOARD, views: int = 18,
                          style: MarkerStyle | None = None, seed: int = 0, floor_z: float | None = 0.0,
                          progress: Callable[[int, int], None] | None = None) -> Calibration:
    """The lab's calibration on a simulated rig: ``views`` rendered board views (:func:`simulated_views`)
    through :func:`calibrate_stereo`, then (unless ``floor_z`` is None) registered to the world by a rendered
    view of the board on the floor z = ``floor_z`` m (:func:`floor_pose`, :func:`world_from_board`). The
    true rig only renders: every parameter is recovered from the images."""
    lefts, rights = simulated_views(rig_true, board, views, style, seed)
    size = (rig_true.left.intrinsics.width, rig_true.left.intrinsics.height)
    cal = calibrate_stereo(lefts, rights, board, size, progress)
    if floor_z is None:
        return cal
    L, R, R_wb, t_wb = floor_views(rig_true, board, floor_z, style, seed)
    return world_from_board(cal, L, R, R_wb, t_wb)


def floor_views(rig: StereoRig, board: Board, floor_z: float = 0.0, style: MarkerStyle | None = None,
                seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(left image, right image, R_wb, t_wb): the rig's view of the board on the floor (:func:`floor_pose`),
    its noise drawn from its own stream of ``seed``."""
    R_wb, t_wb = floor_pose(rig, board, floor_z)
    if not _board_in_view(rig, board, R_wb, t_wb, margin=2.0):
        up = float((rig.left.center[2] + rig.right.center[2]) / 2 - floor_z)
        raise StructureError(f"floor view: the {board.cols}x{board.rows} board of {board.square:g} m squares on the "
                             f"floor is not whole in both cameras' view from {up:.2f} m above it (a smaller square, "
                             f"or a higher rig)")
    rng = np.random.default_rng([seed, 1])
    L = render_board(rig.left, board, R_wb, t_wb, style, rng)
    return L, render_board(rig.right, board, R_wb, t_wb, style, rng), R_wb, t_wb


# ---------------------------------------------------------------------------------------------- file
def _camera_dict(cam: Camera) -> dict:
    i = cam.intrinsics
    return {"fx": i.fx, "fy": i.fy, "cx": i.cx, "cy": i.cy, "dist": list(i.dist), "R": cam.R.tolist(),
            "t": cam.t.tolist()}


def calibration_to_dict(cal: Calibration) -> dict:
    """The ``tensegrity-calibration/1`` JSON object of ``cal``."""
    return {"format": CALIBRATION_FORMAT, "world": cal.world, "image_size": list(cal.image_size),
            "board": {"cols": cal.board.cols, "rows": cal.board.rows, "square": cal.board.square},
            "rms_px": {"left": cal.rms_left, "right": cal.rms_right, "stereo": cal.rms_stereo},
            "views": {"used": cal.views_used, "skipped": cal.views_skipped},
            "left": _camera_dict(cal.rig.left), "right": _camera_dict(cal.rig.right)}


def _object(value: Any, where: str, fields: Sequence[str]) -> dict:
    if not isinstance(value, dict):
        raise StructureError(f"{where}: expected an object, got {type(value).__name__}")
    for key in value:
        if key not in fields:
            raise StructureError(f"{where}.{key}: unknown field (expected {', '.join(fields)})")
    for key in fields:
        if key not in value:
            raise StructureError(f"{where}.{key}: missing")
    return value


def _finite(value: Any, where: str, positive: bool = False, lo: float = -math.inf) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value < lo \
            or (positive and value <= 0):
        need = "a positive number" if positive else ("a number >= 0" if lo == 0 else "a finite number")
        raise StructureError(f"{where}: must be {need}, got {value!r}")
    return float(value)


def _count(value: Any, where: str, lo: int, hi: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or not lo <= value <= hi:
        raise StructureError(f"{where}: must be a whole number from {lo} to {hi}, got {value!r}")
    return value


def _array(value: Any, where: str, shape: tuple[int, ...]) -> np.ndarray:
    try:
        items = np.ravel(np.array(value, dtype=object))
        ok = all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in items)
        a = np.array(value, dtype=float) if ok else None
    except (ValueError, TypeError):
        a = None
    if a is None or a.shape != shape or not np.all(np.isfinite(a)):
        raise StructureError(f"{where}: expected {' x '.join(map(str, shape))} finite numbers")
    return a


def _camera_from(obj: Any, where: str, size: tuple[int, int]) -> Camera:
    c = _object(obj, where, _CAMERA_FIELDS)
    fx, fy = (_finite(c[k], f"{where}.{k}", positive=True) for k in ("fx", "fy"))
    cx, cy = (_finite(c[k], f"{where}.{k}") for k in ("cx", "cy"))
    dist = _array(c["dist"], f"{where}.dist", (5,))
    R, t = _array(c["R"], f"{where}.R", (3, 3)), _array(c["t"], f"{where}.t", (3,))
    if np.abs(R @ R.T - np.eye(3)).max() > 1e-6 or np.linalg.det(R) < 0:
        raise StructureError(f"{where}.R: not a rotation (R R^T = I, det R = +1)")
    return Camera(Intrinsics(fx, fy, cx, cy, size[0], size[1], tuple(float(x) for x in dist)), R, t)


def calibration_from_dict(obj: Any, source: str = "calibration") -> Calibration:
    """A :class:`Calibration` from its JSON object; StructureError "<source>: <field>: ..." if it is not one."""
    try:
        o = _object(obj, "calibration", _FIELDS)
        if o["format"] != CALIBRATION_FORMAT:
            raise StructureError(f"format: expected {CALIBRATION_FORMAT!r}, got {o['format']!r}")
        if o["world"] not in WORLDS:
            raise StructureError(f"world: expected one of {', '.join(WORLDS)}, got {o['world']!r}")
        size_v = o["image_size"]
        if not (isinstance(size_v, list) and len(size_v) == 2):
            raise StructureError(f"image_size: expected [width, height] in px, got {size_v!r}")
        size = (_count(size_v[0], "image_size[0]", 16, 8192), _count(size_v[1], "image_size[1]", 16, 8192))
        b = _object(o["board"], "board", ("cols", "rows", "square"))
        board = Board(_count(b["cols"], "board.cols", 3, 100), _count(b["rows"], "board.rows", 3, 100),
                      _finite(b["square"], "board.square", positive=True))
        rms = _object(o["rms_px"], "rms_px", ("left", "right", "stereo"))
        views = _object(o["views"], "views", ("used", "skipped"))
        rig = StereoRig(_camera_from(o["left"], "left", size), _camera_from(o["right"], "right", size))
        return Calibration(rig, *(_finite(rms[k], f"rms_px.{k}", lo=0.0) for k in ("left", "right", "stereo")),
                           _count(views["used"], "views.used", 0, MAX_VIEWS),
                           _count(views["skipped"], "views.skipped", 0, MAX_VIEWS), board, o["world"])
    except StructureError as exc:
        message = str(exc).removeprefix("calibration.") if str(exc).startswith("calibration.") else str(exc)
        raise StructureError(f"{source}: {message}") from None
    except ValueError as exc:  # a camera the Intrinsics / Camera checks refuse
        raise StructureError(f"{source}: {exc}") from None


def save_calibration(cal: Calibration, path: str | os.PathLike) -> None:
    """Write ``cal`` as a ``tensegrity-calibration/1`` file, atomically (structures.fileio)."""
    atomic_write_text(path, json.dumps(calibration_to_dict(cal), indent=1) + "\n")


def load_calibration(path: str | os.PathLike) -> Calibration:
    """Read a ``tensegrity-calibration/1`` file (at most 1 MiB); a bad one is a one-line StructureError
    naming the file and the field."""
    return calibration_from_dict(limits.read_json(path, str(path), MAX_CALIBRATION_BYTES), str(path))


# ---------------------------------------------------------------------------------------------- a lab's images
IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg")
MAX_IMAGE_BYTES = 64 * 2**20  # one image file
MAX_IMAGE_PIXELS = 8192 * 8192  # one decoded image (as Intrinsics' 8192 px a side)


def _image_file(path: Path) -> np.ndarray:
    """The grey image at ``path``: its header's size checked before decoding (no decompression bomb)."""
    import io
    import warnings

    from PIL import Image, UnidentifiedImageError

    data = limits.read_bounded(path, MAX_IMAGE_BYTES, str(path))
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", Image.DecompressionBombWarning)  # the size is checked below
            with Image.open(io.BytesIO(data)) as im:
                w, h = im.size
    except Image.DecompressionBombError:
        raise StructureError(f"{path}: too large an image (more than {MAX_IMAGE_PIXELS:,} pixels)") from None
    except (UnidentifiedImageError, OSError, ValueError) as exc:
        raise StructureError(f"{path}: not a PNG or JPEG image ({exc})") from None
    if w * h > MAX_IMAGE_PIXELS:
        raise StructureError(f"{path}: {w}x{h} px is too large (at most {MAX_IMAGE_PIXELS:,} pixels)")
    img = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_GRAYSCALE)
    if img is None:
        raise StructureError(f"{path}: cannot be decoded as an image")
    return img


def read_image_folder(folder: str | os.PathLike, progress: Callable[[int, int], None] | None = None
                      ) -> tuple[list[str], list[np.ndarray]]:
    """(file names, grey images) of the PNG and JPEG files in ``folder``, sorted by name (at most
    :data:`MAX_VIEWS`; all of one size); StructureError naming the folder or file otherwise."""
    folder = Path(folder)
    if not folder.is_dir():
        raise StructureError(f"{folder}: no such folder")
    files = sorted(p for p in folder.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES and p.is_file())
    if not files:
        raise StructureError(f"{folder}: holds no {', '.join(IMAGE_SUFFIXES)} images")
    if len(files) > MAX_VIEWS:
        raise StructureError(f"{folder}: {len(files)} images; at most {MAX_VIEWS} views are read")
    images = []
    for k, path in enumerate(files):
        img = _image_file(path)
        if images and img.shape != images[0].shape:
            raise StructureError(f"{path}: {img.shape[1]}x{img.shape[0]} px, but {files[0].name} is "
                                 f"{images[0].shape[1]}x{images[0].shape[0]} px; one camera's images are of one size")
        images.append(img)
        if progress is not None:
            progress(k + 1, len(files))
    return [p.name for p in files], images
