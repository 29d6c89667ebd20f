"""Lab cameras: pinhole intrinsics with lens distortion, a pose, a stereo rig (Sec. 5.2.1, Fig. 5.2).

OpenCV's conventions throughout, so that a lab's own calibration drops in: a world point X (m) is seen at
X_c = R X + t in the camera's frame (x right, y down in the image, z forward along the optical axis), and at
pixel (u, v) = K (distorted normalised X_c) with K = [[fx, 0, cx], [0, fy, cy], [0, 0, 1]] and the Brown-Conrady
coefficients dist = (k1, k2, p1, p2, k3) (``cv2.projectPoints``' model). Pixel centres are at integers, u right,
v down.

The thesis mounts one stereo camera above the cylindrical triplex, looking down: (x, y) of the nodes from the
images and z from the two lenses' disparity. :func:`rig_above` builds that rig: two cameras side by side along
world x, ``baseline`` m apart, both looking straight down (-z world) from ``height`` m above a target point.
The depth error law of such a rig, sigma_z ~ z^2 sigma_px / (f b) (:func:`depth_sigma`), is what
``benchmarks/bench_vision.py`` holds the estimator against.

Pure data and pure functions; nothing here reads files (``structures.vision.calibration`` does).
"""

from __future__ import annotations

import dataclasses
import math

import cv2
import numpy as np

from ..model import StructureError

__all__ = ["Intrinsics", "Camera", "StereoRig", "rig_above", "rig_for", "depth_sigma", "look_at",
           "DEFAULT_WIDTH", "DEFAULT_HEIGHT", "DEFAULT_FOCAL_PX", "DEFAULT_BASELINE"]

#: Fig. 5.2's rig as this project defaults it: two 1280 x 720 sensors, f = 1000 px (a 65 degree horizontal
#: field of view), 0.25 m apart. Decided, not read from the thesis (which gives no figures): a baseline wide
#: enough that 0.5 px of noise at 1 m costs ~2 mm of raw depth (depth_sigma), which the model-based filter
#: brings under a millimetre.
DEFAULT_WIDTH, DEFAULT_HEIGHT = 1280, 720
DEFAULT_FOCAL_PX = 1000.0
DEFAULT_BASELINE = 0.25


def _check_finite(value: np.ndarray, field: str) -> None:
    if not np.all(np.isfinite(value)):
        raise StructureError(f"{field}: must be finite numbers")


@dataclasses.dataclass(frozen=True)
class Intrinsics:
    """A camera's pinhole intrinsics and lens distortion.

    fx, fy: focal lengths, px; cx, cy: principal point, px; width, height: image size, px;
    dist: (5,) Brown-Conrady coefficients (k1, k2, p1, p2, k3), dimensionless (zeros: an ideal lens).
    """

    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int
    dist: tuple[float, float, float, float, float] = (0.0, 0.0, 0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        for name in ("fx", "fy"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise StructureError(f"camera.{name}: must be a positive number of pixels, got {v!r}")
        for name in ("width", "height"):
            v = getattr(self, name)
            if not (isinstance(v, (int, np.integer)) and 16 <= v <= 8192):
                raise StructureError(f"camera.{name}: must be a whole number of pixels in 16..8192, got {v!r}")
        if len(self.dist) != 5:
            raise StructureError(f"camera.dist: expected 5 coefficients (k1, k2, p1, p2, k3), got {len(self.dist)}")
        _check_finite(np.array([self.cx, self.cy, *self.dist], dtype=float), "camera intrinsics")

    @property
    def K(self) -> np.ndarray:
        """(3, 3) the camera matrix, px."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def distortion(self) -> np.ndarray:
        """(5,) the distortion coefficients as OpenCV takes them."""
        return np.array(self.dist, dtype=float)

    @classmethod
    def ideal(cls, width: int = DEFAULT_WIDTH, height: int = DEFAULT_HEIGHT,
              focal_px: float = DEFAULT_FOCAL_PX) -> "Intrinsics":
        """Square pixels, the principal point at the image centre, no distortion."""
        return cls(float(focal_px), float(focal_px), (width - 1) / 2.0, (height - 1) / 2.0, int(width), int(height))


@dataclasses.dataclass(frozen=True)
class Camera:
    """One camera: intrinsics and pose (world -> camera: X_c = R X + t; R (3, 3) a rotation, t (3,) m)."""

    intrinsics: Intrinsics
    R: np.ndarray
    t: np.ndarray

    def __post_init__(self) -> None:
        R = np.asarray(self.R, dtype=float)
        t = np.asarray(self.t, dtype=float).reshape(3)
        if R.shape != (3, 3):
            raise StructureError(f"camera.R: expected a (3, 3) rotation, got shape {R.shape}")
        _check_finite(R, "camera.R")
        _check_finite(t, "camera.t")
        if np.abs(R @ R.T - np.eye(3)).max() > 1e-6 or np.linalg.det(R) < 0:
            raise StructureError("camera.R: not a rotation (R R^T = I, det R = +1)")
        object.__setattr__(self, "R", R)
        object.__setattr__(self, "t", t)

    @property
    def center(self) -> np.ndarray:
        """(3,) the camera's optical centre in the world, m: -R^T t."""
        return -self.R.T @ self.t

    @property
    def P(self) -> np.ndarray:
        """(3, 4) the projection matrix K [R | t] (for undistorted pixels), px."""
        return self.intrinsics.K @ np.hstack([self.R, self.t[:, None]])

    def to_camera(self, X: np.ndarray) -> np.ndarray:
        """(3, m) points X (3, m) in the world, m, expressed in the camera's frame, m."""
        return self.R @ np.asarray(X, dtype=float).reshape(3, -1) + self.t[:, None]

    def project(self, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(uv (m, 2) px with the lens distortion, depth (m,) m along the optical axis) of points X (3, m), m.
        Points at or behind the camera (depth <= 1 mm) get NaN pixels."""
        Xc = self.to_camera(X)
        z = Xc[2]
        front = z > 1e-3
        uv = np.full((Xc.shape[1], 2), np.nan)
        if front.any():
            pts, _ = cv2.projectPoints(Xc[:, front].T.copy(), np.zeros(3), np.zeros(3), self.intrinsics.K,
                                       self.intrinsics.distortion)
            uv[front] = pts.reshape(-1, 2)
        return uv, z

    def visible(self, uv: np.ndarray, margin: float = 0.0) -> np.ndarray:
        """(m,) bool: pixels uv (m, 2) inside the image by ``margin`` px (NaN: not visible)."""
        w, h = self.intrinsics.width, self.intrinsics.height
        u, v = uv[:, 0], uv[:, 1]
        with np.errstate(invalid="ignore"):
            return (u >= margin) & (u <= w - 1 - margin) & (v >= margin) & (v <= h - 1 - margin)


@dataclasses.dataclass(frozen=True)
class StereoRig:
    """Two cameras (Fig. 5.2's stereo camera: left and right lenses)."""

    left: Camera
    right: Camera

    @property
    def baseline(self) -> float:
        """Distance between the optical centres, m."""
        return float(np.linalg.norm(self.right.center - self.left.center))

    @property
    def cameras(self) -> tuple[Camera, Camera]:
        return self.left, self.right


def look_at(eye: np.ndarray, target: np.ndarray, up_hint: np.ndarray = (0.0, 1.0, 0.0)) -> tuple[np.ndarray, np.ndarray]:
    """(R (3, 3), t (3,)) of a camera at ``eye`` (3,) m looking at ``target`` (3,) m, its image's up (-y) as
    close to ``up_hint`` (3,) as the view allows (OpenCV frame: z forward, y down, x right)."""
    eye, target = np.asarray(eye, float), np.asarray(target, float)
    z = target - eye
    if np.linalg.norm(z) < 1e-9:
        raise StructureError("camera: the eye and the target are the same point")
    z = z / np.linalg.norm(z)
    up = np.asarray(up_hint, float)
    if abs(up @ z) > 0.999 * np.linalg.norm(up):  # looking along the hint: take another
        up = np.array([0.0, 1.0, 0.0]) if abs(z[1]) < 0.9 else np.array([1.0, 0.0, 0.0])
    x = np.cross(z, up)  # image right  (y down = z x x)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    R = np.stack([x, y, z])
    return R, -R @ eye


def rig_above(target: np.ndarray = (0.0, 0.0, 0.0), height: float = 1.0, baseline: float = DEFAULT_BASELINE,
              intrinsics: Intrinsics | None = None) -> StereoRig:
    """Fig. 5.2's rig: two cameras ``height`` m above ``target`` (3,) m, looking straight down (-z), the right
    one ``baseline`` m along +x world from the left, centred on the target; images' up is +y world."""
    if not (math.isfinite(height) and height > 0):
        raise StructureError(f"camera.height: must be a positive distance in m, got {height!r}")
    if not (math.isfinite(baseline) and baseline > 0):
        raise StructureError(f"camera.baseline: must be a positive distance in m, got {baseline!r}")
    intr = intrinsics or Intrinsics.ideal()
    target = np.asarray(target, float).reshape(3)
    cams = []
    for dx in (-baseline / 2, baseline / 2):
        eye = target + np.array([dx, 0.0, height])
        # straight down: image x = world +x, image y (down) = world -y, optical axis = world -z
        R = np.array([[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]])
        cams.append(Camera(intr, R, -R @ eye))
    return StereoRig(*cams)


def rig_for(points: np.ndarray, baseline: float = DEFAULT_BASELINE, intrinsics: Intrinsics | None = None,
            fill: float = 0.7) -> StereoRig:
    """A :func:`rig_above` framing points (3, m) m: centred over their bounding box, high enough that the box
    takes at most ``fill`` of each image's width and height in both cameras (and at least 0.3 m above its top)."""
    intr = intrinsics or Intrinsics.ideal()
    P = np.asarray(points, float).reshape(3, -1)
    lo, hi = P.min(axis=1), P.max(axis=1)
    c = (lo + hi) / 2
    span_x = hi[0] - lo[0] + baseline  # both cameras see the box: widen by the baseline
    span_y = hi[1] - lo[1]
    h = max(span_x * intr.fx / (fill * intr.width), span_y * intr.fy / (fill * intr.height), 0.3)
    return rig_above(np.array([c[0], c[1], hi[2]]), h + 0.0, baseline, intr)


def depth_sigma(z: float | np.ndarray, sigma_px: float, focal_px: float, baseline: float) -> float | np.ndarray:
    """The stereo depth-error law: sigma_z = z^2 sigma_d / (f b), m, for depth z m, focal length f px, baseline
    b m and disparity noise sigma_d px; with independent noise sigma_px on each image's u, sigma_d =
    sqrt(2) sigma_px."""
    return np.asarray(z, float) ** 2 * math.sqrt(2.0) * sigma_px / (focal_px * baseline)
