"""Camera framing for the studio's view: from the points to show (a design's nodes and its targets) to a
camera pose (position, look-at point, up direction) that shows all of them, with a margin, in the part of
the canvas the control panel leaves visible. Pure numpy; no viser here.

Views are those of the CLI's videos (:data:`structures.export.video.VIEWS`, one table): ``iso``, ``front``
(looking along +y), ``side`` (along -x) and ``top`` (down -z, x to the right, y up on screen). A planar
design is shown face-on (:func:`default_view`).

Camera model: a pinhole with vertical field of view ``fov`` (rad) and canvas aspect ``aspect`` (width /
height); a point at camera coordinates (a, b, c) (right, up, forward; m) lands at normalised image
coordinates (a / c, b / c), visible when |b / c| <= tan(fov / 2) and |a / c| <= aspect tan(fov / 2).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from structures.export.video import VIEWS

__all__ = ["Pose", "VIEWS", "view_axes", "default_view", "frame_points", "needs_reframe", "bounding_box",
           "MARGIN", "TOP_TILT_DEG", "PLANAR_TOL"]

MARGIN = 0.12  # fraction of the visible half-width / half-height left free around the framed points
TOP_TILT_DEG = 0.5  # deg: the top view leans this much off the pole, so the orbit controls keep +z up
PLANAR_TOL = 1e-6  # a coordinate whose spread is below this fraction of the design's size is constant
REFRAME_SHIFT = 0.25  # fraction of the diagonal the box's centre or size may change before a reframe


@dataclasses.dataclass(frozen=True)
class Pose:
    """A camera pose in world coordinates (m): where it is, the point it looks at (its orbit centre) and
    the world's up direction for the orbit controls (+z)."""

    position: np.ndarray
    look_at: np.ndarray
    up: np.ndarray

    @property
    def forward(self) -> np.ndarray:
        """Unit viewing direction, from the camera towards the look-at point."""
        d = self.look_at - self.position
        return d / np.linalg.norm(d)


def view_axes(view: str | np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(right, up, forward) unit vectors of a named view (:data:`VIEWS`: azimuth and elevation of the
    direction from the target to the camera, z up) or of a viewing direction ``forward`` (3,)."""
    if isinstance(view, str):
        az, el = VIEWS[view]
        el = min(el, 90.0 - TOP_TILT_DEG)
        a, e = math.radians(az), math.radians(el)
        forward = -np.array([math.cos(e) * math.cos(a), math.cos(e) * math.sin(a), math.sin(e)])
    else:
        forward = np.asarray(view, dtype=float) / np.linalg.norm(view)
    right = np.cross(forward, [0.0, 0.0, 1.0])
    if np.linalg.norm(right) < 1e-9:  # straight down or up: x to the right
        right = np.array([1.0, 0.0, 0.0])
    right /= np.linalg.norm(right)
    up = np.cross(right, forward)
    return right, up / np.linalg.norm(up), forward


def bounding_box(P: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(lo, hi) corners (3,) of the finite columns of P (3, m); a unit box at the origin when none is."""
    P = np.asarray(P, dtype=float)
    P = P[:, np.isfinite(P).all(axis=0)] if P.size else np.zeros((3, 0))
    if P.shape[1] == 0:
        return -0.5 * np.ones(3), 0.5 * np.ones(3)
    return P.min(axis=1), P.max(axis=1)


def default_view(N: np.ndarray) -> str:
    """The view a design opens in: face-on when it is planar (all nodes share one coordinate: z -> top,
    y -> front, x -> side), else iso. N (3, n) node positions, m."""
    lo, hi = bounding_box(N)
    span = hi - lo
    size = max(float(np.linalg.norm(span)), 1e-12)
    for axis, view in ((2, "top"), (1, "front"), (0, "side")):
        if span[axis] <= PLANAR_TOL * size:
            return view
    return "iso"


def frame_points(P: np.ndarray, view: str | np.ndarray, fov: float, aspect: float, *,
                 visible_width: float = 1.0, margin: float = MARGIN, pad: float = 0.0) -> Pose:
    """The camera pose of ``view`` that shows every finite column of P (3, m) (m), each a sphere of radius
    ``pad`` m (a node), inside the left ``visible_width`` fraction of a canvas (the rest is under the
    control panel) with a ``margin`` fraction of the visible half-width and half-height free, as large as
    that allows.

    ``fov``: vertical field of view (rad); ``aspect``: canvas width / height. In camera-aligned coordinates
    (right, up, forward) a sphere at (X, Y, Z) is inside the image-plane slab k_lo <= x / z <= k_hi, seen from
    the eye (e_x, e_y, e_z), when e_x lies in [X - k_hi (Z - e_z) + pad sqrt(1 + k_hi^2),
    X - k_lo (Z - e_z) - pad sqrt(1 + k_lo^2)] (the same for y): for each distance the eye's sideways
    positions that fit form an interval, empty when too close. The distance is the smallest with both
    intervals non-empty (bisection), the eye their midpoint: a tight frame, centred in the visible part.
    """
    right, up, forward = view_axes(view)
    lo, hi = bounding_box(P)
    P = np.asarray(P, dtype=float)
    P = P[:, np.isfinite(P).all(axis=0)] if P.size else np.zeros((3, 0))
    if P.shape[1] == 0:
        P = np.stack([lo, hi], axis=1)
    size = max(float(np.linalg.norm(hi - lo)), 2.0 * pad, 1e-3)
    E = np.stack([right, up, forward])
    X, Y, Z = E @ P  # camera-aligned coordinates
    t = math.tan(fov / 2)
    half_w = t * aspect * visible_width  # the visible part's half-width, in image coordinates x / z
    centre = -t * aspect + half_w  # its centre (left of the optical axis when < 0)
    kx = (centre - half_w * (1 - margin), centre + half_w * (1 - margin))
    ky = (-t * (1 - margin), t * (1 - margin))

    def interval(A: np.ndarray, k: tuple[float, float], depth: np.ndarray) -> tuple[float, float]:
        lo_e = A - k[1] * depth + pad * math.hypot(1.0, k[1])
        hi_e = A - k[0] * depth - pad * math.hypot(1.0, k[0])
        return float(lo_e.max()), float(hi_e.min())

    def fits(ez: float) -> bool:
        depth = Z - ez
        if np.any(depth <= pad + 1e-9):
            return False
        ax, bx = interval(X, kx, depth)
        ay, by = interval(Y, ky, depth)
        return ax <= bx and ay <= by

    near = float(Z.min())
    d_lo, d_hi = 0.0, size
    while not fits(near - d_hi) and d_hi < 1e9:
        d_hi *= 2.0
    for _ in range(60):
        m = 0.5 * (d_lo + d_hi)
        d_lo, d_hi = (d_lo, m) if fits(near - m) else (m, d_hi)
    ez = near - d_hi
    depth = Z - ez
    ex = 0.5 * sum(interval(X, kx, depth))
    ey = 0.5 * sum(interval(Y, ky, depth))
    eye_c = np.array([ex, ey, ez])
    position = E.T @ eye_c
    look_at = position + forward * (0.5 * float(Z.min() + Z.max()) - ez)  # the orbit centre: the points' depth
    return Pose(position=position, look_at=look_at, up=np.array([0.0, 0.0, 1.0]))


def needs_reframe(old: tuple[np.ndarray, np.ndarray] | None, new: tuple[np.ndarray, np.ndarray],
                  shift: float = REFRAME_SHIFT) -> bool:
    """Whether a design whose bounding box went from ``old`` to ``new`` (each (lo, hi), m) should be framed
    again: always the first time; then when the centre moved or the diagonal changed by more than
    ``shift`` of the larger diagonal (a new preset or file, k changed; not an added string or a nudged
    node)."""
    if old is None:
        return True
    (lo0, hi0), (lo1, hi1) = old, new
    d0, d1 = float(np.linalg.norm(hi0 - lo0)), float(np.linalg.norm(hi1 - lo1))
    scale = max(d0, d1, 1e-9)
    moved = float(np.linalg.norm(0.5 * (lo1 + hi1) - 0.5 * (lo0 + hi0)))
    return moved > shift * scale or abs(d1 - d0) > shift * scale
