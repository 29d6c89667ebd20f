"""The stereo testbed's cameras in the studio (thesis Sec. 5.2.1, Fig. 5.2): the two cameras as frusta in the
scene, what each sees (an image of the frame's TRUE state, as :mod:`structures.vision.images` renders it, with
the markers :mod:`structures.vision.detection` finds circled) and the run's estimate of the nodes beside the
true ones (hollow blue spheres), with the frame's estimation error.

No physics and no vision here: the rig, the images, the detections and the estimate come from
``structures.vision``; this module converts conventions and draws.

Conventions: a :class:`structures.vision.cameras.Camera` maps the world to its frame by X_c = R X + t
(OpenCV: x right, y down, z forward). viser draws a frustum in the same OpenCV camera frame (its docstring:
"+Z forward, +X right, +Y down"), placed by the pose of that frame in the world: orientation R_wc = R^T and
position the optical centre c = -R^T t (:func:`frustum_pose`).
"""

from __future__ import annotations

import dataclasses
import math

import cv2
import numpy as np
import trimesh
import viser.transforms as vtf

from structures.model import Structure
from structures.vision.cameras import Camera, Intrinsics, StereoRig, depth_sigma
from structures.vision.detection import detect_markers
from structures.vision.images import MarkerStyle, render_stereo

from .scene import viser_rgb
from .text import length_text

__all__ = ["frustum_pose", "frustum_shape", "frustum_size", "camera_views", "camera_thumbnail", "FrameError",
           "frame_error", "error_text", "estimate_radius", "CameraOverlay", "FRUSTUM", "ESTIMATE", "DETECTED",
           "ESTIMATED", "THUMB_WIDTH", "CAMERA_NAMES", "length_text", "depth_text"]

FRUSTUM = (40, 90, 200)  # sRGB: the cameras' frusta, a steel blue
ESTIMATE = np.array([20, 110, 255], dtype=np.uint8)  # sRGB: the estimated nodes, blue wireframe ("hollow")
DETECTED = (0, 200, 60)  # RGB: a detected marker's circle in a camera image
ESTIMATED = (60, 140, 255)  # RGB: the estimate's nodes projected into a camera image, a cross each
CROSS_PX = 4  # px in the thumbnail: half the arms of an estimated node's cross
THUMB_WIDTH = 400  # px: a camera image as the panel shows it (1280 x 720 sensors shown at 400 x 225)
DETECTION_RADIUS_PX = 6  # px in the thumbnail: the circle around a detection
FRUSTUM_FRACTION = 0.25  # a frustum's depth, as a fraction of the camera's distance to the design's centre
ESTIMATE_SCALE = 1.35  # an estimated node's sphere, in node radii: around the true node, not hidden by it
CAMERA_NAMES = ("left", "right")


# ============================================================================ pure parts
def frustum_pose(camera: Camera) -> tuple[np.ndarray, np.ndarray]:
    """(wxyz (4,), position (3,) m): where viser puts a frustum drawing ``camera``: the camera frame's
    orientation in the world R_wc = R^T (the inverse of X_c = R X + t) as a unit quaternion, and its
    optical centre c = -R^T t (Hartley & Zisserman, Sec. 6.1: P = K R [I | -c])."""
    wxyz = vtf.SO3.from_matrix(np.asarray(camera.R, dtype=float).T).wxyz
    return np.asarray(wxyz, dtype=float), np.asarray(camera.center, dtype=float)


def frustum_shape(intrinsics: Intrinsics) -> tuple[float, float]:
    """(vertical field of view, rad; aspect width / height) of a pinhole camera: fov = 2 atan(h / (2 fy)), the
    angle the image's height h px subtends at the focal length fy px (Hartley & Zisserman, Sec. 6.1)."""
    return 2.0 * math.atan(intrinsics.height / (2.0 * intrinsics.fy)), intrinsics.width / intrinsics.height


def frustum_size(rig: StereoRig, N: np.ndarray) -> float:
    """m: the frusta's depth, :data:`FRUSTUM_FRACTION` of the left camera's distance to the centre of the
    nodes N (3, n) (so a rig 1 m above a design draws 25 cm frusta, one 5 m above 1.25 m ones)."""
    c = np.asarray(N, dtype=float).reshape(3, -1).mean(axis=1)
    return FRUSTUM_FRACTION * max(float(np.linalg.norm(rig.left.center - c)), 1e-3)


def camera_views(rig: StereoRig, structure: Structure, N: np.ndarray, style: dict, seed: int, frame: int
                 ) -> tuple[tuple[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]:
    """What each camera of ``rig`` sees of ``structure`` with its nodes at N (3, n) m: ((image (H, W) uint8,
    detections (k, 2) px) left, (...) right), rendered and detected as the closed loop does it
    (:func:`structures.vision.images.render_stereo` in ``style``, the camera section's MarkerStyle fields;
    :func:`structures.vision.detection.detect_markers`), the sensor noise drawn from (``seed``, ``frame``):
    the same frame shows the same noise every time it is drawn (not the run's own draw, which is sequential)."""
    rng = np.random.default_rng([int(seed), int(frame)])
    images = render_stereo(rig, structure, N, MarkerStyle(**style), rng)
    return tuple((img, detect_markers(img)) for img in images)  # type: ignore[return-value]


def _thumb_px(uv: np.ndarray, s: float) -> np.ndarray:
    """(k, 2) int: full-image pixels uv (k, 2) (finite rows only) in a thumbnail ``s`` times the size (pixel
    centres at integers in both: u' = (u + 0.5) s - 0.5)."""
    uv = np.asarray(uv, dtype=float).reshape(-1, 2)
    return np.round((uv[np.isfinite(uv).all(axis=1)] + 0.5) * s - 0.5).astype(int)


def camera_thumbnail(image: np.ndarray, detections: np.ndarray, width: int = THUMB_WIDTH,
                     estimated: np.ndarray | None = None) -> np.ndarray:
    """(h, width, 3) RGB uint8: a camera's grey image (H, W) uint8 shrunk to ``width`` px (area averaging),
    each detection (k, 2) (u, v) px of the full image circled in :data:`DETECTED` and each ``estimated`` node's
    projection (m, 2) px (NaN rows: not drawn) crossed in :data:`ESTIMATED`, at their scaled positions."""
    img = np.asarray(image)
    if img.ndim != 2:
        raise ValueError(f"camera image: expected a grey (H, W) image, got shape {img.shape}")
    H, W = img.shape
    s = width / W
    h = max(1, int(round(H * s)))
    small = cv2.resize(img, (int(width), h), interpolation=cv2.INTER_AREA)
    rgb = cv2.cvtColor(small, cv2.COLOR_GRAY2RGB)
    for u, v in _thumb_px(detections, s):
        cv2.circle(rgb, (int(u), int(v)), DETECTION_RADIUS_PX, DETECTED, 1, cv2.LINE_AA)
    if estimated is not None:
        for u, v in _thumb_px(estimated, s):
            cv2.drawMarker(rgb, (int(u), int(v)), ESTIMATED, cv2.MARKER_CROSS, 2 * CROSS_PX, 1, cv2.LINE_AA)
    return rgb


@dataclasses.dataclass(frozen=True)
class FrameError:
    """One frame's estimate against the truth: RMS and largest node error (m), the worst node (0-based),
    and how many of the n markers both cameras saw (``seen`` None: not recorded)."""

    rms: float
    max: float
    worst: int
    n: int
    seen: int | None = None


def frame_error(N_true: np.ndarray, N_est: np.ndarray, seen: np.ndarray | None = None,
                free: np.ndarray | None = None) -> FrameError | None:
    """The estimation error of one frame: |N_est_i - N_true_i| (m) over the nodes (``free`` (n,) bool: only
    those; pins are held at their known positions, their zero error would flatter the RMS); None when no
    node has a finite estimate."""
    T, E = np.asarray(N_true, dtype=float), np.asarray(N_est, dtype=float)
    d = np.linalg.norm(E - T, axis=0)
    use = np.isfinite(d) if free is None else np.isfinite(d) & np.asarray(free, dtype=bool)
    if not use.any():
        return None
    idx = np.flatnonzero(use)
    worst = int(idx[np.argmax(d[idx])])
    n_seen = None if seen is None else int(np.count_nonzero(np.asarray(seen, dtype=bool)))
    return FrameError(rms=float(np.sqrt(np.mean(d[idx] ** 2))), max=float(d[worst]), worst=worst, n=T.shape[1],
                      seen=n_seen)


def depth_text(rig: StereoRig, N: np.ndarray, sigma_px: float) -> str:
    """What one frame's triangulated depth is worth on ``rig`` for nodes N (3, m) m with ``sigma_px`` px of
    noise on each detection: the stereo depth-error law sigma_z = z^2 sqrt(2) sigma_px / (f b)
    (:func:`structures.vision.cameras.depth_sigma`; z the depth along the left camera's axis, f its focal
    length, b the baseline) at the nearest and farthest node, e.g. "one frame's depth error (z^2 sqrt2 sigma /
    f b): 0.699-1.49 mm at z 0.497-0.726 m (0.5 px, f 1000 px, b 0.250 m); the filter averages frames"."""
    z = rig.left.to_camera(N)[2]
    z = z[np.isfinite(z) & (z > 0)]
    if not z.size:
        return "one frame's depth error: no node in front of the cameras"
    f, b = float(rig.left.intrinsics.fx), rig.baseline
    near, far = float(z.min()), float(z.max())
    lo, hi = (float(depth_sigma(v, sigma_px, f, b)) for v in (near, far))
    return (f"one frame's depth error (z^2 sqrt2 sigma / f b): {length_text(lo, hi)} at z "
            f"{length_text(near, far)} ({sigma_px:g} px, f {f:.0f} px, b {length_text(b)}); the filter "
            f"averages frames")


def error_text(err: FrameError | None, labels: tuple[str, ...] | list[str], t: float | None = None) -> str:
    """The panel's line for one frame (labels 1-based, as the design's n1..): "estimate at t = 1.20 s: error
    rms 0.410 mm, max 1.20 mm (n3) · 8 of 9 markers seen" (3 significant figures: a tens-of-um error reads
    "0.0475 mm", as ``tensegrity simulate`` prints it); why there is none when ``err`` is None."""
    if err is None:
        return "estimate: none at this frame (run with camera feedback to see it)"
    when = "" if t is None else f" at t = {t:.2f} s"
    seen = "" if err.seen is None else f" · {err.seen} of {err.n} markers seen"
    return (f"estimate{when}: error rms {length_text(err.rms)}, max {length_text(err.max)} "
            f"({labels[err.worst]}){seen}")


# ============================================================================ scene objects
class CameraOverlay:
    """The cameras and the estimate in one client's scene, under ``name`` (``/camera``; never under
    ``/design``, which :class:`studio.scene.StructureView` owns): ``left`` and ``right`` frusta and
    ``estimate`` (one batched mesh of wireframe spheres, one per node)."""

    def __init__(self, scene, name: str = "/camera"):
        self.scene = scene
        self.name = name
        self.frusta: list = []
        self._rig: tuple[StereoRig, float] | None = None  # the rig drawn and its frusta's size
        self.estimate = None
        self._sphere = trimesh.creation.icosphere(subdivisions=1, radius=1.0)

    def show_rig(self, rig: StereoRig | None, size: float = 0.3) -> None:
        """The rig's two frusta (``size`` m deep), or none (None); a rig already drawn is not sent again."""
        if rig is None:
            self.hide_rig()
            return
        if self._rig is not None and self._rig[0] is rig and self._rig[1] == size and self.frusta:
            for h in self.frusta:
                h.visible = True
            return
        self.hide_rig()
        for label, cam in zip(CAMERA_NAMES, rig.cameras):
            fov, aspect = frustum_shape(cam.intrinsics)
            wxyz, pos = frustum_pose(cam)
            self.frusta.append(self.scene.add_camera_frustum(
                f"{self.name}/{label}", fov=fov, aspect=aspect, scale=size, thickness=2.0,
                thickness_units="screen", color=FRUSTUM, wxyz=wxyz, position=pos, cast_shadow=False,
                receive_shadow=False))
        self._rig = (rig, size)

    def hide_rig(self) -> None:
        for h in self.frusta:
            h.remove()
        self.frusta = []
        self._rig = None

    def show_estimate(self, N_est: np.ndarray | None, radius: float) -> None:
        """The estimated nodes N_est (3, n) m as wireframe spheres of ``radius`` m (NaN columns: not drawn,
        parked at the first finite one); None hides them."""
        if N_est is None or not np.isfinite(N_est).any():
            if self.estimate is not None and self.estimate.visible:  # hidden already: nothing sent
                self.estimate.visible = False
            return
        P = np.asarray(N_est, dtype=float).T.copy()
        ok = np.isfinite(P).all(axis=1)
        P[~ok] = P[ok][0]
        scales = np.where(ok, radius, 0.0).astype(np.float32)
        if self.estimate is None or len(self.estimate.batched_positions) != len(P):
            if self.estimate is not None:
                self.estimate.remove()
            self.estimate = self.scene.add_batched_meshes_simple(
                f"{self.name}/estimate", self._sphere.vertices, self._sphere.faces,
                batched_wxyzs=np.tile([1.0, 0.0, 0.0, 0.0], (len(P), 1)), batched_positions=P.astype(np.float32),
                batched_scales=scales, batched_colors=viser_rgb(np.tile(ESTIMATE, (len(P), 1))), wireframe=True,
                lod="off", cast_shadow=False, receive_shadow=False)
            return
        self.estimate.batched_positions = P.astype(np.float32)
        self.estimate.batched_scales = scales
        self.estimate.visible = True

    def clear(self) -> None:
        self.hide_rig()
        if self.estimate is not None:
            self.estimate.remove()
        self.estimate = None


def estimate_radius(s: Structure, node_radii: np.ndarray) -> float:
    """m: an estimated node's sphere, :data:`ESTIMATE_SCALE` times the largest free node's drawn radius."""
    free = ~np.asarray(s.pinned_mask, dtype=bool)
    r = np.asarray(node_radii, dtype=float)
    return ESTIMATE_SCALE * float(r[free].max() if free.any() else r.max(initial=0.01))
