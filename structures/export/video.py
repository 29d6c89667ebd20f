"""Video of a run: frames drawn headless with OpenCV, encoded with PyAV (FFmpeg) into a file browsers play —
H.264 (libx264, yuv420p, moov atom first for progressive playback) in .mp4 / .m4v / .mov, VP9
(libvpx-vp9, yuv420p) in .webm.

A small perspective renderer: z is up; bars are thick shaded segments (a lighter core line gives a rod a
3D look), strings are coloured by tension with :func:`structures.export.colors.tension_colors` over
[0, vmax] (vmax = :func:`~structures.export.colors.tension_range` of the whole run, so a colour means the
same tension in every frame, and in the meshes), slack strings grey and thin, nodes are dots and pinned
nodes red with a support triangle. Bars, strings and nodes are drawn far to near (painter's order by
depth). Each frame carries a time stamp, a tension colour bar with its range in newtons, optional fading
trails of chosen nodes (the last second) and, for closed-loop runs, the position objectives' targets as
small orange crosses. Members in a close pair (below the run's clearance margin, or in contact) are drawn
in :data:`structures.export.colors.CONTACT` red over their own colours in the frames where they are
(:mod:`structures.export.contacts`), with a swatch under the colour bar when the run has any, and named
under the time stamp ("b4-s3  deepest 25.0 mm", the deepest few).

The camera looks at the whole run: it is framed once on the bounding box of every node position over the
trajectory (and of the targets), so the structure stays in view and the camera does not move.

Colours in :mod:`structures.export.colors` are RGB; OpenCV images (and everything returned here) are BGR.

Public API: :class:`Camera`, :func:`make_camera`, :func:`render_frame`, :func:`frame_times`,
:func:`write_video`, :func:`bar_width_px`, :func:`bar_core_color`, :data:`VIEWS`, :data:`ENCODINGS`.
"""

from __future__ import annotations

import contextlib
import dataclasses
import fractions
import math
import os
import sys
import tempfile
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path

import av
import cv2
import numpy as np

from .. import limits
from ..fileio import atomic_path
from ..model import StructureError, out_of_range
from . import colors
from .contacts import caption, run_contacts, sample_windows, with_contacts

__all__ = ["VIEWS", "Camera", "make_camera", "render_frame", "frame_times", "write_video", "VideoInfo",
           "bar_core_color", "bar_width_px", "painter_order", "TRAIL", "SUFFIXES", "ENCODINGS"]

#: Camera presets: name -> (azimuth, elevation) in degrees. The camera sits in direction
#: (cos el cos az, cos el sin az, sin el) from the target and looks back at it; z is up.
#: "front" looks along +y, "side" along -x, "top" down -z (x to the right, y up on screen), "iso" the
#: classic isometric direction (camera at +x, -y, +z).
VIEWS: dict[str, tuple[float, float]] = {
    "iso": (-45.0, math.degrees(math.atan(1 / math.sqrt(2)))),
    "front": (-90.0, 0.0),
    "side": (0.0, 0.0),
    "top": (-90.0, 90.0),
}

#: File name ending -> (container format, codec, container options) of the file written.
ENCODINGS: dict[str, tuple[str, str, dict[str, str]]] = {
    ".mp4": ("mp4", "libx264", {"movflags": "+faststart"}),
    ".m4v": ("mp4", "libx264", {"movflags": "+faststart"}),
    ".mov": ("mov", "libx264", {"movflags": "+faststart"}),
    ".webm": ("webm", "libvpx-vp9", {}),
}
#: Encoder options per codec: visually lossless enough for thin lines, quick on two cores.
CODEC_OPTIONS: dict[str, dict[str, str]] = {
    "libx264": {"preset": "veryfast", "crf": "18", "tune": "animation"},
    "libvpx-vp9": {"crf": "24", "b": "0", "deadline": "realtime", "cpu-used": "8", "row-mt": "1"},
}
#: File name endings written.
SUFFIXES = tuple(ENCODINGS)

TRAIL = np.array([31, 119, 180], dtype=np.uint8)  # RGB: node trails, blue (not used by colors.py)
TRAIL_SECONDS = 1.0  # s of history shown by a trail
TRAIL_POINTS = 40  # polyline vertices per trail
FOV_Y_DEG = 30.0  # vertical field of view
MARGIN = 0.1  # fraction of the half-width / half-height left free around the framed run
_SHIFT = 4  # fractional bits of the pixel coordinates handed to OpenCV (1/16 px)
_SCALE = 1 << _SHIFT


def _bgr(rgb: np.ndarray) -> tuple[int, int, int]:
    c = np.asarray(rgb).reshape(3)
    return int(c[2]), int(c[1]), int(c[0])


def bar_core_color() -> np.ndarray:
    """RGB uint8 (3,) of the lighter core line drawn along each bar: BAR blended 45 % toward white."""
    return np.round(colors.BAR + 0.45 * (255.0 - colors.BAR)).astype(np.uint8)


# ---------------------------------------------------------------------------------------------- camera
@dataclasses.dataclass(frozen=True)
class Camera:
    """A pinhole camera, z up.

    Attributes:
        eye: (3,) position, m.  right, up, forward: (3,) orthonormal axes (screen right, screen up, viewing
            direction).  focal: focal length in units of the image height (pixels = focal * height), so a
            camera framed for one size renders the same view at any size of the same aspect ratio.
        center: principal point as fractions of (width - 1, height - 1); (0.5, 0.5) is the image centre
            (:func:`make_camera` shifts it left to keep the structure clear of the colour bar).
    """

    eye: np.ndarray
    right: np.ndarray
    up: np.ndarray
    forward: np.ndarray
    focal: float
    center: tuple[float, float] = (0.5, 0.5)

    def project(self, P: np.ndarray, width: int, height: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Project points P (3, m) in m to pixel coordinates (u, v) (m,) each (u right, v down, pixel
        centres at integers) and depth (m,) along ``forward`` in m (points behind the camera: depth <= 0)."""
        P = np.asarray(P, dtype=float).reshape(3, -1)
        d = P - self.eye[:, None]
        x, y, z = self.right @ d, self.up @ d, self.forward @ d
        f = self.focal * height
        zs = np.where(z > 1e-9, z, np.nan)
        u = self.center[0] * (width - 1) + f * x / zs
        v = self.center[1] * (height - 1) - f * y / zs
        return u, v, z


def _axes(azimuth_deg: float, elevation_deg: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    az, el = math.radians(azimuth_deg), math.radians(elevation_deg)
    towards_camera = np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)])
    forward = -towards_camera
    right = np.array([-math.sin(az), math.cos(az), 0.0])  # horizontal, well defined even straight down
    up = np.cross(right, forward)
    return right, up / np.linalg.norm(up), forward


def _check_view(view: str, azimuth_deg: float | None, elevation_deg: float | None) -> tuple[float, float]:
    if view not in VIEWS:
        raise StructureError(f"view: unknown '{view}' (expected one of {', '.join(VIEWS)})")
    az, el = VIEWS[view]
    if azimuth_deg is not None:
        if not (isinstance(azimuth_deg, (int, float)) and math.isfinite(azimuth_deg)):
            raise StructureError(f"azimuth_deg: must be a finite number of degrees, got {azimuth_deg!r}")
        az = float(azimuth_deg)
    if elevation_deg is not None:
        if not (isinstance(elevation_deg, (int, float)) and math.isfinite(elevation_deg)
                and -90.0 <= elevation_deg <= 90.0):
            raise StructureError(f"elevation_deg: must be a number of degrees in [-90, 90], got {elevation_deg!r}")
        el = float(elevation_deg)
    return az, el


def _framed_points(traj) -> np.ndarray:
    """(3, m) every node position of the run, m, plus the targets drawn (what the camera must show)."""
    N = np.asarray(traj.N, dtype=float)
    pts = [np.moveaxis(N, 1, 0).reshape(3, -1)]
    ref = _reference(traj)
    if ref is not None:
        R = np.where(np.isnan(ref), N, ref)
        keep = ~np.isnan(ref).all(axis=1)  # (T, n): nodes with a target
        pts.append(np.moveaxis(R, 1, 0)[:, keep])
    P = np.concatenate(pts, axis=1)
    return P[:, np.isfinite(P).all(axis=0)]


def make_camera(traj, view: str = "iso", width: int = 1280, height: int = 720, *,
                azimuth_deg: float | None = None, elevation_deg: float | None = None) -> Camera:
    """The camera of a preset ``view`` (see :data:`VIEWS`; ``azimuth_deg`` / ``elevation_deg`` in degrees
    override the preset's), framed so that every node position of the whole trajectory ``traj`` (and every
    target) fits in a ``width`` x ``height`` pixel image with a margin, centred on their bounding box."""
    _check_size(width, height)
    az, el = _check_view(view, azimuth_deg, elevation_deg)
    right, up, forward = _axes(az, el)
    P = _framed_points(traj)
    if P.shape[1] == 0:
        raise StructureError("trajectory: no finite node positions to frame")
    pad = float(np.max(traj.structure.bar_radius, initial=0.0))
    E = np.stack([right, up, forward])  # camera-aligned axes
    C = E @ P  # (3, m)
    lo, hi = C.min(axis=1) - pad, C.max(axis=1) + pad
    extent = float(np.max(hi - lo))
    if extent <= 0:  # a single point: show a 1 m field
        extent = 1.0
    # keep a visible size for a degenerate (flat, edge-on) run
    half = np.maximum((hi - lo) / 2, 0.02 * extent)
    mid = (lo + hi) / 2
    target = E.T @ mid
    tan_v = math.tan(math.radians(FOV_Y_DEG) / 2) * (1 - MARGIN)
    view_w = width - _legend_width(traj.structure, width, height)  # px left of the colour bar
    tan_h = tan_v * view_w / height
    a = C[0] - mid[0]
    b = C[1] - mid[1]
    c = C[2] - mid[2]
    # a point at (a, b, c) about the target, camera at distance D behind it: |a| / (D + c) <= tan_h, ...
    D = max(float(np.max((np.abs(a) + pad) / tan_h - c)), float(np.max((np.abs(b) + pad) / tan_v - c)),
            half[0] / tan_h, half[1] / tan_v, float(np.max(-c)) + 0.05 * extent)
    eye = target - D * forward
    # exact fit: the points' normalised image coordinates (x/z, y/z) over the run mapped onto the viewport
    # with the margin (an off-axis lens: the principal point may leave the image centre)
    z = D + c
    xs, ys = a / z, b / z
    rx = (float(xs.max() - xs.min()) + 2 * pad / float(z.min())) / 2
    ry = (float(ys.max() - ys.min()) + 2 * pad / float(z.min())) / 2
    fx = (view_w / 2) * (1 - MARGIN) / max(rx, 1e-9)
    fy = (height / 2) * (1 - MARGIN) / max(ry, 1e-9)
    f_max = (height / 2) / math.tan(math.radians(FOV_Y_DEG) / 2) * 4  # no more than 4x zoom on a point
    f_px = min(fx, fy, f_max)
    cx = (view_w - 1) / 2 - f_px * float(xs.max() + xs.min()) / 2
    cy = (height - 1) / 2 + f_px * float(ys.max() + ys.min()) / 2
    for v in (eye, right, up, forward):
        v.setflags(write=False)
    return Camera(eye=eye, right=right, up=up, forward=forward, focal=f_px / height,
                  center=(cx / (width - 1), cy / (height - 1)))


def _legend_width(s, width: int, height: int) -> int:
    """px kept free at the right for the tension colour bar (none without strings)."""
    return 0 if s.alpha == 0 else min(int(round(135 * height / 720)), int(0.3 * width))


# ---------------------------------------------------------------------------------------------- sampling
def _reference(traj) -> np.ndarray | None:
    ref = traj.extra.get("reference") if traj.extra else None
    if ref is None:
        return None
    ref = np.asarray(ref, dtype=float)
    if ref.shape != np.shape(traj.N):
        raise StructureError(f"reference: expected shape {np.shape(traj.N)} like N, got {ref.shape}")
    return ref


def _interp(A: np.ndarray, k: float) -> np.ndarray:
    """A[k] for a fractional sample index k (linear between samples; NaN where either sample is NaN)."""
    T = len(A)
    k = min(max(float(k), 0.0), T - 1.0)
    i = min(int(math.floor(k)), T - 2) if T > 1 else 0
    f = k - i
    if f <= 0.0 or T == 1:
        return np.asarray(A[i], dtype=float)
    if f >= 1.0:
        return np.asarray(A[i + 1], dtype=float)
    return (1.0 - f) * A[i] + f * A[i + 1]


def frame_times(traj, fps: float = 30.0, speed: float = 1.0) -> np.ndarray:
    """(F,) simulated times, s, of the video frames: frame i shows t[0] + i * speed / fps.

    F = round(duration * fps / speed) with duration = t[-1] - t[0] s (halves round up; at least 1), so
    that the video lasts duration / speed seconds; the final sample appears only if it falls on a frame.
    fps, speed and F are checked against :func:`structures.limits.check_playback` before anything is
    allocated.
    """
    _check_rate(fps, speed)
    t = np.asarray(traj.t, dtype=float)
    if len(t) == 0:
        raise StructureError("trajectory: has no samples")
    duration = float(t[-1] - t[0])
    F = limits.check_playback(duration, fps, speed)
    return np.minimum(t[0] + np.arange(F) * (speed / fps), t[-1])


def bar_width_px(radius: float, depth: float, camera: Camera, height: int) -> int:
    """Drawn thickness, px, of a bar of ``radius`` m whose midpoint is ``depth`` m in front of ``camera``
    in an image ``height`` px high: its projected diameter, at least max(4, 6 * height / 720) px (so that
    thin rods stay visible) and at most height / 6. The lighter core line is max(1, thickness // 4) px."""
    lo = max(4, int(round(6 * height / 720)))
    hi = max(lo, height // 6)
    d = 2 * float(radius) * camera.focal * height / max(float(depth), 1e-9)
    return int(min(hi, max(lo, round(d))))


# ---------------------------------------------------------------------------------------------- renderer
def painter_order(z: np.ndarray, bars: np.ndarray, strings: np.ndarray,
                  node_depth: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The primitives far to near (painter's order): (kind (p,) 0 bar, 1 string, 2 node; index (p,) into
    bars, strings or nodes). A member's depth is its midpoint's, from the nodes' depths z (n,) m; a node's is
    ``node_depth`` (n,) m, default z. At equal depth (a planar run seen edge-on or from above) strings are
    drawn under bars under nodes. Shared by the video and the lab cameras' images (structures.vision.images)."""
    z = np.asarray(z, dtype=float)
    bars, strings = np.asarray(bars, dtype=int).reshape(-1, 2), np.asarray(strings, dtype=int).reshape(-1, 2)
    nodes = z if node_depth is None else np.asarray(node_depth, dtype=float)
    key = np.concatenate([(z[bars[:, 0]] + z[bars[:, 1]]) / 2, (z[strings[:, 0]] + z[strings[:, 1]]) / 2 + 1e-7,
                          nodes - 2e-7])
    kind = np.repeat(np.arange(3), (len(bars), len(strings), len(nodes)))
    ix = np.concatenate([np.arange(len(bars)), np.arange(len(strings)), np.arange(len(nodes))])
    order = np.argsort(-key, kind="stable")
    return kind[order], ix[order]


class _Renderer:
    """What stays fixed over a video: camera, sizes, colours, the overlay template."""

    def __init__(self, traj, camera: Camera, width: int, height: int, trails: Sequence[int | str] = (),
                 vmax: float | None = None) -> None:
        s = traj.structure
        self.traj, self.s, self.cam, self.w, self.h = traj, s, camera, width, height
        self.t = np.asarray(traj.t, dtype=float)
        if len(self.t) == 0:
            raise StructureError("trajectory: has no samples")
        self.N = np.asarray(traj.N, dtype=float)
        self.tension = np.asarray(traj.tension, dtype=float)
        self.ref = _reference(traj)
        self.vmax = colors.tension_range(self.tension) if vmax is None else float(vmax)
        self.trails = _trail_nodes(s, trails)
        unit = height / 720.0
        self.unit = unit
        self.string_w = max(1, int(round(2 * unit)))
        self.node_r = max(3, int(round(5 * unit)))
        self.font = 0.6 * max(unit, 0.5)
        self.text_w = max(1, int(round(1.5 * unit)))
        self.bar_bgr = _bgr(colors.BAR)
        self.core_bgr = _bgr(bar_core_color())
        self.node_bgr = _bgr(colors.NODE)
        self.pin_bgr = _bgr(colors.PINNED)
        self.ref_bgr = _bgr(colors.REFERENCE)
        self.slack_bgr = _bgr(colors.SLACK)
        self.bg = colors.BACKGROUND[::-1].astype(float)
        self.pinned = np.zeros(s.n, dtype=bool)
        self.pinned[list(s.pinned)] = True
        self.contacts = run_contacts(traj)  # members close (below the margin, or touching) per sample
        self.template = self._template()

    # ---- fixed overlay: background and tension colour bar
    def _template(self) -> np.ndarray:
        W, H, u = self.w, self.h, self.unit
        img = np.empty((H, W, 3), dtype=np.uint8)
        img[:] = colors.BACKGROUND[::-1]
        if self.s.alpha == 0:
            return img
        bw = max(8, int(round(18 * u)))
        bh = max(32, int(round(0.4 * H)))
        x1 = W - max(8, int(round(90 * u)))
        x0 = x1 - bw
        y0 = max(4, int(round(0.12 * H)))
        y1 = y0 + bh
        vals = np.linspace(1.0, 0.0, bh)  # top = vmax
        ramp = colors.colormap(vals)[:, ::-1]  # (bh, 3) BGR
        img[y0:y1, x0:x1] = ramp[:, None, :]
        cv2.rectangle(img, (x0 - 1, y0 - 1), (x1, y1), self.node_bgr, 1, cv2.LINE_AA)
        font, fs, tw = cv2.FONT_HERSHEY_SIMPLEX, self.font * 0.85, self.text_w
        tx = x1 + max(4, int(round(6 * u)))
        cv2.putText(img, f"{self.vmax:.3g} N", (tx, y0 + int(8 * u)), font, fs, self.node_bgr, tw, cv2.LINE_AA)
        cv2.putText(img, "0 N", (tx, y1), font, fs, self.node_bgr, tw, cv2.LINE_AA)
        (lw, _lh), _ = cv2.getTextSize("tension", font, fs, tw)
        cv2.putText(img, "tension", (max(0, (x0 + x1) // 2 - lw // 2), y0 - int(10 * u)), font, fs,
                    self.node_bgr, tw, cv2.LINE_AA)
        # slack swatch below the bar
        sy = y1 + max(8, int(round(16 * u)))
        cv2.line(img, (x0, sy), (x1, sy), _bgr(colors.SLACK), max(1, self.string_w // 2 + 1), cv2.LINE_AA)
        cv2.putText(img, "slack", (tx, sy + int(5 * u)), font, fs, self.node_bgr, tw, cv2.LINE_AA)
        if len(self.contacts.frame):  # the run has close pairs: their colour too
            cy = sy + max(8, int(round(16 * u)))
            cv2.line(img, (x0, cy), (x1, cy), _bgr(colors.CONTACT), self.string_w + 1, cv2.LINE_AA)
            th = self.contacts.threshold
            cv2.putText(img, "contact" if th <= 0 else f"< {1e3 * th:.3g} mm", (tx, cy + int(5 * u)), font, fs,
                        self.node_bgr, tw, cv2.LINE_AA)
        return img

    # ---- one frame
    def frame(self, k: float, window: tuple[int, int] | None = None) -> np.ndarray:
        """The frame at fractional sample index k (linear interpolation between samples); the members close
        in any sample of ``window`` (first, last; default the sample nearest k) drawn in contact red."""
        s, cam, W, H = self.s, self.cam, self.w, self.h
        img = self.template.copy()
        N = _interp(self.N, k)  # (3, n)
        u, v, z = cam.project(N, W, H)
        ok = np.isfinite(u) & np.isfinite(v)
        U = np.round(np.clip(np.nan_to_num(u), -1e6, 1e6) * _SCALE).astype(np.int64)
        V = np.round(np.clip(np.nan_to_num(v), -1e6, 1e6) * _SCALE).astype(np.int64)

        if self.trails:
            self._draw_trails(img, k)

        kind, ix = painter_order(z, s.bars, s.strings)

        nearest = int(round(min(max(k, 0.0), len(self.t) - 1.0)))
        close = self.contacts.mask(*(window or (nearest, nearest)))
        tension = _interp(self.tension, k) if s.alpha else np.zeros(0)
        scol = with_contacts(colors.tension_colors(tension, self.vmax), close[s.beta:])[:, ::-1] if s.alpha else None
        slack = ~(tension > 0) & ~close[s.beta:]
        bcol = with_contacts(np.tile(colors.BAR, (s.beta, 1)), close[:s.beta])[:, ::-1]
        radius = s.bar_radius
        line, circle, AA = cv2.line, cv2.circle, cv2.LINE_AA
        for kd, i in zip(kind.tolist(), ix.tolist()):
            if kd == 0:
                a, b = s.bars[i]
                if not (ok[a] and ok[b]):
                    continue
                w = bar_width_px(radius[i], (z[a] + z[b]) / 2, cam, H)
                p, q = (int(U[a]), int(V[a])), (int(U[b]), int(V[b]))
                line(img, p, q, tuple(int(x) for x in bcol[i]), w, AA, _SHIFT)
                if not close[i]:  # a bar in contact is red through
                    line(img, p, q, self.core_bgr, max(1, w // 4), AA, _SHIFT)
            elif kd == 1:
                a, b = s.strings[i]
                if not (ok[a] and ok[b]):
                    continue
                p, q = (int(U[a]), int(V[a])), (int(U[b]), int(V[b]))
                if slack[i]:
                    line(img, p, q, self.slack_bgr, 1, AA, _SHIFT)
                else:
                    c = scol[i]
                    line(img, p, q, (int(c[0]), int(c[1]), int(c[2])), self.string_w, AA, _SHIFT)
            else:
                if not ok[i]:
                    continue
                c = (int(U[i]), int(V[i]))
                if self.pinned[i]:
                    r = int(round(self.node_r * 1.4))
                    tri = np.array([[U[i], V[i]], [U[i] - 1.6 * r * _SCALE, V[i] + 2.4 * r * _SCALE],
                                    [U[i] + 1.6 * r * _SCALE, V[i] + 2.4 * r * _SCALE]], dtype=np.int32)
                    cv2.fillConvexPoly(img, tri, self.pin_bgr, AA, _SHIFT)
                    circle(img, c, r * _SCALE, self.pin_bgr, -1, AA, _SHIFT)
                else:
                    circle(img, c, self.node_r * _SCALE, self.node_bgr, -1, AA, _SHIFT)

        if self.ref is not None:
            self._draw_reference(img, k, N)
        t_now = float(np.interp(k, np.arange(len(self.t)), self.t)) if len(self.t) > 1 else float(self.t[0])
        cv2.putText(img, f"t = {t_now:.2f} s", (int(16 * self.unit) + 4, int(36 * self.unit) + 8),
                    cv2.FONT_HERSHEY_SIMPLEX, self.font * 1.2, self.node_bgr, self.text_w + 1, AA)
        self._draw_caption(img, window or (nearest, nearest))
        return img

    def _draw_caption(self, img: np.ndarray, window: tuple[int, int]) -> None:
        """Under the time: the pairs close in the frame's samples, named (b4-s3) and how deep, in contact red."""
        lines = caption(self.contacts, *window)
        if not lines:
            return
        font, x, y0 = cv2.FONT_HERSHEY_SIMPLEX, int(16 * self.unit) + 4, int(36 * self.unit) + 8
        step = max(12, int(round(22 * self.unit)))
        width = max(cv2.getTextSize(line, font, self.font, self.text_w)[0][0] for line in lines)
        pad = max(2, int(round(4 * self.unit)))
        r0, r1 = max(0, y0 + step // 3), min(self.h, y0 + len(lines) * step + 2 * pad)
        c0, c1 = max(0, x - pad), min(self.w, x + width + pad)
        box = img[r0:r1, c0:c1]  # a veil of the background under the text: readable over the members
        box[:] = (0.25 * box + 0.75 * self.bg).astype(np.uint8)
        for j, line in enumerate(lines):
            cv2.putText(img, line, (x, y0 + (j + 1) * step), font, self.font, _bgr(colors.CONTACT), self.text_w,
                        cv2.LINE_AA)

    def _draw_reference(self, img: np.ndarray, k: float, N: np.ndarray) -> None:
        # nearest sample: the NaN pattern of a target does not blend
        ref = self.ref[int(round(min(max(k, 0.0), len(self.ref) - 1.0)))]
        has = ~np.isnan(ref).all(axis=0)
        if not has.any():
            return
        R = np.where(np.isnan(ref), N, ref)[:, has]
        u, v, _ = self.cam.project(R, self.w, self.h)
        arm = max(4, int(round(7 * self.unit))) * _SCALE  # px, half the cross's size
        th = max(2, int(round(2 * self.unit)))
        for x, y in zip(u, v):
            if not (np.isfinite(x) and np.isfinite(y)):
                continue
            X, Y = int(round(x * _SCALE)), int(round(y * _SCALE))
            cv2.line(img, (X - arm, Y - arm), (X + arm, Y + arm), self.ref_bgr, th, cv2.LINE_AA, _SHIFT)
            cv2.line(img, (X - arm, Y + arm), (X + arm, Y - arm), self.ref_bgr, th, cv2.LINE_AA, _SHIFT)

    def _draw_trails(self, img: np.ndarray, k: float) -> None:
        t = self.t
        if len(t) < 2:
            return
        t_now = float(np.interp(k, np.arange(len(t)), t))
        times = t_now - TRAIL_SECONDS * np.linspace(1.0, 0.0, TRAIL_POINTS + 1)
        times = times[times >= t[0]]
        if len(times) < 2:
            return
        kk = np.interp(times, t, np.arange(len(t)))
        i0 = np.minimum(np.floor(kk).astype(int), len(t) - 2)
        f = (kk - i0)[:, None, None]
        hist = (1 - f) * self.N[i0][:, :, self.trails] + f * self.N[i0 + 1][:, :, self.trails]  # (m, 3, r)
        age = (t_now - times) / TRAIL_SECONDS  # 1 oldest .. 0 now
        c_full = TRAIL[::-1].astype(float)
        th = max(1, int(round(2 * self.unit)))
        for j in range(len(self.trails)):
            u, v, _ = self.cam.project(hist[:, :, j].T, self.w, self.h)
            for m in range(len(times) - 1):
                if not (np.isfinite(u[m]) and np.isfinite(v[m]) and np.isfinite(u[m + 1]) and np.isfinite(v[m + 1])):
                    continue
                fade = 1.0 - 0.5 * (age[m] + age[m + 1])
                col = self.bg + (c_full - self.bg) * fade
                cv2.line(img, (int(round(u[m] * _SCALE)), int(round(v[m] * _SCALE))),
                         (int(round(u[m + 1] * _SCALE)), int(round(v[m + 1] * _SCALE))),
                         (int(col[0]), int(col[1]), int(col[2])), th, cv2.LINE_AA, _SHIFT)


def _trail_nodes(s, trails: Sequence[int | str]) -> list[int]:
    if isinstance(trails, (str, int)):
        trails = [trails]
    out = []
    for j in trails:
        if isinstance(j, (int, np.integer)) and not isinstance(j, bool):
            if not 0 <= int(j) < s.n:
                raise StructureError(f"trails: {out_of_range(int(j), s.n)}")
            out.append(int(j))
        elif isinstance(j, str) and j in s.labels:
            out.append(s.labels.index(j))
        else:
            raise StructureError(f"trails: unknown node {j!r} (give 0-based indices or labels like "
                                 f"'{s.labels[0] if s.labels else 'n1'}')")
    return out


# ---------------------------------------------------------------------------------------------- checks
def _check_size(width: int, height: int) -> None:
    for name, v in (("width", width), ("height", height)):
        if not isinstance(v, (int, np.integer)) or isinstance(v, bool) or v < 64 or v % 2 or v > 8192:
            raise StructureError(f"{name}: must be an even whole number of pixels from 64 to 8192, got {v!r}")


def _check_rate(fps: float, speed: float) -> None:
    """fps and speed within :data:`structures.limits.FPS_RANGE` and :data:`~structures.limits.SPEED_RANGE`."""
    limits.check_playback(0.0, fps, speed)


@contextlib.contextmanager
def _stderr_captured(lines: list[str]) -> Iterator[None]:
    """Route file descriptor 2, where OpenCV and its FFmpeg backend print, to a temporary file for the
    block and append its lines to ``lines``: their C++ messages never reach the terminal, and a refusal
    can quote them in its one line."""
    try:
        sys.stderr.flush()
        saved = os.dup(2)
    except (OSError, ValueError):  # no usable descriptor 2: nothing to protect
        yield
        return
    with tempfile.TemporaryFile() as tmp:
        os.dup2(tmp.fileno(), 2)
        try:
            yield
        finally:
            os.dup2(saved, 2)
            os.close(saved)
            tmp.seek(0)
            lines += tmp.read(8192).decode("utf-8", "replace").splitlines()


# ---------------------------------------------------------------------------------------------- API
def render_frame(traj, k: float, camera: Camera | str = "iso", width: int = 1280, height: int = 720, *,
                 trails: Sequence[int | str] = (), vmax: float | None = None) -> np.ndarray:
    """Render sample ``k`` of ``traj`` (a fractional k interpolates N, tensions linearly between samples)
    as a (height, width, 3) uint8 BGR image.

    Args:
        traj: a :class:`~structures.simulate.Trajectory`.
        camera: a :class:`Camera` (see :func:`make_camera`) or a view name from :data:`VIEWS`.
        width, height: pixels, even, >= 64.
        trails: nodes (0-based indices or labels) whose last second is drawn as a fading line.
        vmax: top of the tension colour scale, N; default ``colors.tension_range(traj.tension)``.
    """
    _check_size(width, height)
    if isinstance(camera, str):
        camera = make_camera(traj, camera, width, height)
    T = len(traj.t)
    if not (isinstance(k, (int, float, np.integer, np.floating)) and 0 <= k <= T - 1):
        raise StructureError(f"k: sample index must be in [0, {T - 1}], got {k!r}")
    return _Renderer(traj, camera, width, height, trails, vmax).frame(float(k))


@dataclasses.dataclass(frozen=True)
class VideoInfo:
    """What :func:`write_video` wrote: path, frames, fps (1/s), size (px) and video duration (s)."""

    path: Path
    frames: int
    fps: float
    width: int
    height: int
    duration_s: float


def _encoder(tmp: Path, target: Path, fps: float, width: int, height: int, codec_options: dict[str, str] | None = None
             ) -> tuple[av.container.OutputContainer, av.video.stream.VideoStream]:
    """Open the temporary file ``tmp`` of ``target`` for writing in the container and codec of the target's
    suffix (:data:`ENCODINGS`): (container, stream); ``codec_options``: the codec's options in place of
    :data:`CODEC_OPTIONS` (the lab cameras' near-lossless videos, structures.vision.videos). Raises
    StructureError naming ``path`` when FFmpeg refuses."""
    fmt, codec, options = ENCODINGS[target.suffix.lower()]
    try:
        container = av.open(str(tmp), mode="w", format=fmt, options=options)
    except (av.FFmpegError, OSError) as exc:
        raise StructureError(f"path: {target}: cannot open a {fmt} file for writing ({exc})") from None
    try:
        rate = fractions.Fraction(float(fps)).limit_denominator(1001)
        stream = container.add_stream(codec, rate=rate, options=CODEC_OPTIONS.get(codec, {}) if codec_options is None
                                      else codec_options)
        stream.width, stream.height, stream.pix_fmt = width, height, "yuv420p"
        stream.codec_context.time_base = 1 / rate
    except (av.FFmpegError, ValueError) as exc:
        container.close()
        raise StructureError(f"path: {target}: FFmpeg has no {codec} encoder here ({exc})") from None
    return container, stream


def _encode(stream: av.video.stream.VideoStream, container: av.container.OutputContainer,
            bgr: np.ndarray | None) -> None:
    """Encode one BGR frame (None: flush the encoder) and mux the packets it gives."""
    frame = None if bgr is None else av.VideoFrame.from_ndarray(bgr, format="bgr24")
    for packet in stream.encode(frame):
        container.mux(packet)


def write_video(traj, path: str | os.PathLike, *, view: str = "iso", width: int = 1280, height: int = 720,
                fps: float = 30, speed: float = 1.0, trails: Sequence[int | str] = (),
                azimuth_deg: float | None = None, elevation_deg: float | None = None,
                progress: Callable[[int, int], None] | None = None) -> VideoInfo:
    """Write ``traj`` as a video at ``path``: H.264 (yuv420p, faststart) for .mp4, .m4v, .mov, VP9
    (yuv420p) for .webm (:data:`ENCODINGS`); Chromium, Firefox, Safari (H.264) and common players open it.

    Frames are taken at the playback times of :func:`frame_times` (``speed`` 1.0 plays in real time,
    2.0 twice as fast), N and tensions linearly interpolated between the trajectory's samples. The camera
    (:func:`make_camera`) is fixed and framed on the whole run. ``progress(done, total)`` is called with
    frame counts (0 first, then after each frame). The file is written to a temporary file in the target's
    folder and renamed over ``path`` at the end: a failure or KeyboardInterrupt leaves no partial file.

    Raises StructureError naming the field for a bad argument (width/height even and >= 64, fps > 0,
    speed > 0, view, azimuth_deg, elevation_deg, trails, path) or when the video cannot be written.
    """
    _check_size(width, height)
    _check_rate(fps, speed)
    _check_view(view, azimuth_deg, elevation_deg)
    target = Path(path)
    if target.suffix.lower() not in SUFFIXES:
        raise StructureError(f"path: {target}: a video file must end in {', '.join(SUFFIXES)}")
    if not target.parent.is_dir():
        raise StructureError(f"path: {target}: cannot write: folder {str(target.parent)!r} does not exist")
    if target.is_dir():
        raise StructureError(f"path: {target}: is a folder")
    times = frame_times(traj, fps, speed)
    camera = make_camera(traj, view, width, height, azimuth_deg=azimuth_deg, elevation_deg=elevation_deg)
    renderer = _Renderer(traj, camera, width, height, trails)
    t = renderer.t
    ks = np.interp(times, t, np.arange(len(t))) if len(t) > 1 else np.zeros(len(times))
    first, last = sample_windows(t, times)  # each frame marks the contacts since the previous one
    with atomic_path(target, "path") as tmp:
        with _stderr_captured([]):  # FFmpeg's C messages stay off the terminal
            container, stream = _encoder(tmp, target, fps, width, height)
        try:
            total = len(ks)
            if progress is not None:
                progress(0, total)
            for i, k in enumerate(ks):
                _encode(stream, container, renderer.frame(float(k), (int(first[i]), int(last[i]))))
                if progress is not None:
                    progress(i + 1, total)
            _encode(stream, container, None)
        except av.FFmpegError as exc:
            raise StructureError(f"path: {target}: encoding failed ({exc})") from None
        finally:
            container.close()
        if os.path.getsize(tmp) == 0:
            raise StructureError(f"path: {target}: the video writer produced an empty file")
    return VideoInfo(path=target, frames=len(ks), fps=float(fps), width=width, height=height,
                     duration_s=len(ks) / float(fps))
