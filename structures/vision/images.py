"""What a lab camera sees (Sec. 5.2.1, Fig. 5.2): grey images of the structure with a bright marker at every
node, and of the checkerboard a lab calibrates with.

A marker is a retro-reflective ball (``MarkerStyle.marker_radius`` m) lit by a ring light around the lens: a
bright disc of its projected size, f R / sqrt(z^2 - R^2) px at depth z (the silhouette of a sphere on the optical
axis). Bars and strings are dark members, drawn with their projected width. Everything is drawn with the
project's video renderer's approach (``structures.export.video``): OpenCV primitives at 1/16 px
(sub-pixel shift), anti-aliased, in painter's order by depth per primitive
(:func:`structures.export.video.painter_order`), so a member nearer the camera than a marker covers it. A
marker is the end cap of its node: it is drawn over the members that meet at that node (their midpoint may
be nearer than the ball's centre when they point at the camera), under every member nearer than both.

Then the sensor (in this order, as light reaches it): optical blur (Gaussian, ``blur_px`` sigma), exposure
(a gain on the grey levels, saturating at 255), noise (Gaussian, ``noise`` grey levels sigma, drawn from the
256 mid-quantiles of the normal law scaled to the exact variance — tails end at 2.7 sigma — and quantised to
whole grey levels as an 8-bit sensor does). Blur is applied only inside the box the primitives touch: the
background is uniform, so outside it blurring changes nothing. Lens distortion (``Intrinsics.dist``) bends
members: they are drawn as polylines through distorted points when the lens has any.

The checkerboard (:class:`Board`) is printed on a white card: inner corners ``cols`` x ``rows``, squares
``square`` m, a white margin of one square around the squares; the square diagonally outside inner corner 0 is
black. Its frame: corner (i, j) at (i square, j square, 0), the printed face seen from the side of -z (OpenCV's
convention: a camera looking along +z sees it). With one of cols, rows even and the other odd, the four outer
squares tell the corners apart, so a detection's orientation is never ambiguous
(``structures.vision.calibration``).

Images are (height, width) uint8; deterministic for a given ``rng`` (numpy Generator). Nothing here prints.
"""

from __future__ import annotations

import dataclasses
import functools
import math

import cv2
import numpy as np
from scipy.special import ndtri

from ..export.video import _SHIFT, painter_order
from ..model import Structure, StructureError
from .cameras import Camera, Intrinsics, StereoRig

__all__ = ["MarkerStyle", "render_view", "render_stereo", "Board", "board_points", "board_outline",
           "render_board"]

_SCALE = 1 << _SHIFT
_NEAR = 1e-3  # m: what is nearer the camera than this is not drawn (Camera.project's own cut)
_MAX_PX = 1e6  # px: projected coordinates are clipped to +-this before the fixed-point shift (int32-safe)
_DISTORTED_PIECES = 8  # a member under lens distortion is drawn as this many straight pieces
_MAX_RADIUS_PX = 2e4  # px: a marker nearer than this allows (the lens inside the ball's reach) is capped
_AA_GROWTH_PX = 0.5  # px: how much wider than asked cv2.circle(..., LINE_AA) fills a disc's radius


@dataclasses.dataclass(frozen=True)
class MarkerStyle:
    """How a lab camera renders: sizes in m, grey levels 0..255, sensor effects.

    marker_radius: m, the retro-reflective ball at each node (0.008).
    bar_radius: m, bars whose own radius is 0 (unset) are drawn with this (0.006).
    string_width: m, drawn diameter of a string (0.002), at least 1 px.
    background, marker, member: grey levels of the scene behind, of the lit markers, of the members.
    noise: sensor noise, Gaussian sigma in grey levels (0: none).
    blur_px: optical blur (defocus, motion), Gaussian sigma in px (0: none).
    exposure: gain on the grey levels, saturating at 255 (1: as drawn).
    """

    marker_radius: float = 0.008
    bar_radius: float = 0.006
    string_width: float = 0.002
    background: int = 60
    marker: int = 235
    member: int = 20
    noise: float = 0.0
    blur_px: float = 0.0
    exposure: float = 1.0

    def __post_init__(self) -> None:
        for name, hi in (("marker_radius", 1.0), ("bar_radius", 1.0), ("string_width", 1.0)):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) and 0 < v <= hi):
                raise StructureError(f"style.{name}: must be a positive size in m up to {hi:g}, got {v!r}")
        for name in ("background", "marker", "member"):
            v = getattr(self, name)
            if not (isinstance(v, (int, np.integer)) and not isinstance(v, bool) and 0 <= v <= 255):
                raise StructureError(f"style.{name}: must be a whole grey level in 0..255, got {v!r}")
        for name, hi in (("noise", 40.0), ("blur_px", 50.0), ("exposure", 100.0)):
            v = getattr(self, name)
            lo_ok = v > 0 if name == "exposure" else v >= 0
            if not (isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) and lo_ok
                    and v <= hi):
                raise StructureError(f"style.{name}: must be a number in {'(0' if name == 'exposure' else '[0'}, "
                                     f"{hi:g}], got {v!r}")


# ---------------------------------------------------------------------------------------------- sensor
@functools.lru_cache(maxsize=32)
def _noise_table(sigma: float) -> np.ndarray:
    """(1, 256) uint8: 128 + whole grey levels of Gaussian noise of ``sigma`` grey levels, indexed by a
    uniform random byte (the normal law's 256 mid-quantiles, scaled to variance sigma^2, then rounded)."""
    q = ndtri((np.arange(256) + 0.5) / 256.0)
    q *= sigma / q.std()
    return (128 + np.round(q)).astype(np.uint8).reshape(1, 256)  # |q| <= 2.7 sigma <= 108: no wrap


def _blur_box(roi: tuple[int, int, int, int], sigma: float, shape: tuple[int, int]) -> tuple[slice, slice]:
    """The rows and columns to blur: ``roi`` (r0, r1, c0, c1) grown by 4 sigma + 1 px, within the image."""
    pad = int(math.ceil(4 * sigma)) + 1
    r0, r1, c0, c1 = roi
    return slice(max(0, r0 - pad), min(shape[0], r1 + pad)), slice(max(0, c0 - pad), min(shape[1], c1 + pad))


def _finish(img: np.ndarray, roi: tuple[int, int, int, int] | None, style: MarkerStyle,
            rng: np.random.Generator | None) -> np.ndarray:
    """Blur (inside ``roi`` only: the background is uniform), exposure gain, sensor noise; in place."""
    if style.blur_px > 0 and roi is not None:
        rows, cols = _blur_box(roi, style.blur_px, img.shape)
        img[rows, cols] = cv2.GaussianBlur(img[rows, cols], (0, 0), style.blur_px, borderType=cv2.BORDER_REPLICATE)
    if style.exposure != 1.0:
        cv2.convertScaleAbs(img, img, alpha=float(style.exposure))  # saturates at 255
    if style.noise > 0:
        rng = np.random.default_rng() if rng is None else rng
        words = rng.bit_generator.random_raw(-(-img.size // 8))  # uniform bytes, 8 a draw (fast)
        u = words.view(np.uint8)[:img.size].reshape(img.shape)
        cv2.addWeighted(img, 1.0, cv2.LUT(u, _noise_table(float(style.noise))), 1.0, -128.0, img)  # saturates
    return img


# ---------------------------------------------------------------------------------------------- structure
def _clip_near(A: np.ndarray, B: np.ndarray, zA: np.ndarray,
               zB: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Segments A -> B (3, m) in the world cut to the part in front of the camera (depth >= _NEAR; depths
    zA, zB (m,) m): (A', B', keep (m,) bool: some part is in front)."""
    keep = (zA >= _NEAR) | (zB >= _NEAR)
    f = np.clip((_NEAR - zA) / np.where(zB != zA, zB - zA, 1.0), 0.0, 1.0)  # where it crosses the near plane
    cut = A + f * (B - A)
    return np.where(zA < _NEAR, cut, A), np.where(zB < _NEAR, cut, B), keep


def _fixed(uv: np.ndarray) -> np.ndarray:
    """(m, 2) int32 pixel coordinates at 1/16 px for OpenCV's ``shift`` (NaN -> 0; clipped to +-_MAX_PX)."""
    return np.round(np.clip(np.nan_to_num(uv), -_MAX_PX, _MAX_PX) * _SCALE).astype(np.int32)


def _member_paths(camera: Camera, A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """(m, k + 1, 2) int32 fixed-point pixel paths of segments A -> B (3, m), m: k = 1 straight (an ideal
    lens), k = _DISTORTED_PIECES pieces through distorted points otherwise."""
    pieces = _DISTORTED_PIECES if any(camera.intrinsics.dist) else 1
    f = np.linspace(0.0, 1.0, pieces + 1)
    P = A[:, :, None] + (B - A)[:, :, None] * f[None, None, :]  # (3, m, k + 1)
    uv, _ = camera.project(P.reshape(3, -1))
    return _fixed(uv).reshape(A.shape[1], pieces + 1, 2)


def _members(camera: Camera, N: np.ndarray, pairs: np.ndarray, z: np.ndarray,
             width_m: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Members joining node pairs (m, 2) of N (3, n) m: (paths (m, k+1, 2) fixed-point px, thickness (m,) px,
    drawn (m,) bool); thickness is the projected diameter ``width_m`` (m,) m at the midpoint's depth, >= 1 px."""
    if len(pairs) == 0:
        return np.zeros((0, 2, 2), np.int32), np.zeros(0, int), np.zeros(0, bool)
    a, b = pairs[:, 0], pairs[:, 1]
    A, B, keep = _clip_near(N[:, a], N[:, b], z[a], z[b])
    f = math.sqrt(camera.intrinsics.fx * camera.intrinsics.fy)
    zm = np.maximum((np.maximum(z[a], _NEAR) + np.maximum(z[b], _NEAR)) / 2, _NEAR)
    thick = np.clip(np.round(width_m * f / zm), 1, 1000).astype(int)
    return _member_paths(camera, A, B), thick, keep


def _marker_depths(structure: Structure, z: np.ndarray) -> np.ndarray:
    """(n,) painter's depth of each node's marker: its own, or nearer, so that it is drawn over every member
    that meets at its node (the marker is the node's end cap)."""
    key = z.copy()
    for pairs in (structure.bars, structure.strings):
        if len(pairs):
            mid = (z[pairs[:, 0]] + z[pairs[:, 1]]) / 2
            np.minimum.at(key, pairs[:, 0], mid - 1e-6)
            np.minimum.at(key, pairs[:, 1], mid - 1e-6)
    return key


def _check_nodes(structure: Structure, N: np.ndarray) -> np.ndarray:
    N = np.asarray(N, dtype=float)
    if N.shape != (3, structure.n):
        raise StructureError(f"N: expected node positions of shape (3, {structure.n}), got {N.shape}")
    if not np.all(np.isfinite(N)):
        bad = int(np.flatnonzero(~np.isfinite(N).all(axis=0))[0])
        raise StructureError(f"N: node n{bad + 1} has a position that is not a finite number")
    return N


def _roi(points: np.ndarray, pad: float, shape: tuple[int, int]) -> tuple[int, int, int, int] | None:
    """(r0, r1, c0, c1) the pixels within ``pad`` px of finite points (m, 2) px, inside the image; None
    when none falls near it."""
    ok = np.isfinite(points).all(axis=1)
    if not ok.any():
        return None
    p = points[ok]
    c0, r0 = np.floor(p.min(axis=0) - pad).astype(int)
    c1, r1 = np.ceil(p.max(axis=0) + pad).astype(int) + 1
    r0, c0 = max(0, int(r0)), max(0, int(c0))
    r1, c1 = min(shape[0], int(r1)), min(shape[1], int(c1))
    return (r0, r1, c0, c1) if r1 > r0 and c1 > c0 else None


def _draw_structure(img: np.ndarray, camera: Camera, structure: Structure, N: np.ndarray,
                    style: MarkerStyle) -> tuple[int, int, int, int] | None:
    """Draw members and markers of N (3, n) m into ``img`` in painter's order; the box they touch."""
    s = structure
    uv, z = camera.project(N)
    bar_r = np.where(s.bar_radius > 0, s.bar_radius, style.bar_radius)
    bars = _members(camera, N, s.bars, z, 2 * bar_r)
    strings = _members(camera, N, s.strings, z, np.full(s.alpha, style.string_width))
    f = math.sqrt(camera.intrinsics.fx * camera.intrinsics.fy)
    R = style.marker_radius
    with np.errstate(invalid="ignore"):
        r_px = np.where(z > R, np.minimum(f * R / np.sqrt(np.maximum(z * z - R * R, 1e-12)), _MAX_RADIUS_PX), np.nan)
    # OpenCV's anti-aliased discs come out ~0.55 px wider in radius (measured for 1.5-20 px): drawn 0.5 px less
    centres, radii = _fixed(uv), np.round(np.maximum(np.nan_to_num(r_px) - _AA_GROWTH_PX, 0.0) * _SCALE).astype(int)
    seen = np.isfinite(uv).all(axis=1) & np.isfinite(r_px) & (radii > 0)
    member, marker, AA = int(style.member), int(style.marker), cv2.LINE_AA
    kind, ix = painter_order(z, s.bars, s.strings, _marker_depths(s, z))
    for kd, i in zip(kind.tolist(), ix.tolist()):
        if kd == 2:
            if seen[i]:
                cv2.circle(img, (int(centres[i, 0]), int(centres[i, 1])), int(radii[i]), marker, -1, AA, _SHIFT)
            continue
        paths, thick, keep = bars if kd == 0 else strings
        if keep[i]:
            cv2.polylines(img, [paths[i]], False, member, int(thick[i]), AA, _SHIFT)
    extent = [uv[seen]]
    for paths, thick, keep in (bars, strings):
        if keep.any():
            extent.append(paths[keep].reshape(-1, 2) / _SCALE)
    pad = max([float(np.nanmax(r_px[seen], initial=0.0))] + [float(t.max(initial=0)) for _, t, _ in (bars, strings)])
    return _roi(np.concatenate(extent), pad + 2.0, img.shape)


def render_view(camera: Camera, structure: Structure, N: np.ndarray, style: MarkerStyle | None = None,
                rng: np.random.Generator | None = None) -> np.ndarray:
    """The (height, width) uint8 grey image ``camera`` takes of ``structure`` with its nodes at N (3, n), m:
    a bright marker at every node, dark bars and strings occluding what is behind them, then blur,
    exposure and noise (see the module docstring). ``rng`` draws the noise (None: a fresh generator)."""
    style = style or MarkerStyle()
    N = _check_nodes(structure, N)
    intr = camera.intrinsics
    img = np.full((intr.height, intr.width), style.background, dtype=np.uint8)
    roi = _draw_structure(img, camera, structure, N, style)
    return _finish(img, roi, style, rng)


def render_stereo(rig: StereoRig, structure: Structure, N: np.ndarray, style: MarkerStyle | None = None,
                  rng: np.random.Generator | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(left, right) images of :func:`render_view` by the rig's two cameras (left's noise drawn first)."""
    rng = np.random.default_rng() if rng is None else rng
    return (render_view(rig.left, structure, N, style, rng), render_view(rig.right, structure, N, style, rng))


# ---------------------------------------------------------------------------------------------- checkerboard
@dataclasses.dataclass(frozen=True)
class Board:
    """A calibration checkerboard: ``cols`` x ``rows`` inner corners (one even, one odd: no ambiguous
    orientation), squares of ``square`` m."""

    cols: int
    rows: int
    square: float

    def __post_init__(self) -> None:
        for name in ("cols", "rows"):
            v = getattr(self, name)
            if not (isinstance(v, (int, np.integer)) and not isinstance(v, bool) and 3 <= v <= 100):
                raise StructureError(f"board.{name}: must be a whole number of inner corners in 3..100, got {v!r}")
        if (self.cols + self.rows) % 2 == 0:
            raise StructureError(f"board: {self.cols}x{self.rows} inner corners: one of the two must be even and "
                                 f"the other odd (e.g. 9x6), or the board looks the same turned half round")
        v = self.square
        if not (isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) and 1e-4 <= v <= 1.0):
            raise StructureError(f"board.square: must be a size in m from 0.0001 to 1, got {v!r}")

    @property
    def pattern(self) -> tuple[int, int]:
        """(cols, rows): OpenCV's patternSize."""
        return int(self.cols), int(self.rows)


def board_points(board: Board) -> np.ndarray:
    """(3, cols rows) the inner corners in the board's frame, m: corner (i, j) at (i, j, 0) squares, row by
    row (j outer), OpenCV's order of the corners it finds."""
    j, i = np.mgrid[0:board.rows, 0:board.cols]
    return np.stack([i.ravel() * board.square, j.ravel() * board.square, np.zeros(board.cols * board.rows)])


def board_outline(board: Board) -> np.ndarray:
    """(3, 4) the corners of the card (squares and white margin) in the board's frame, m."""
    s = board.square
    x0, y0, x1, y1 = -2 * s, -2 * s, (board.cols + 1) * s, (board.rows + 1) * s
    return np.array([[x0, x1, x1, x0], [y0, y0, y1, y1], [0.0, 0.0, 0.0, 0.0]])


def _board_texture(board: Board, px: int, style: MarkerStyle) -> np.ndarray:
    """The printed card, ``px`` texture pixels a square: white (style.marker) margin, black (style.member)
    squares; square (a, b) (a = 0..cols, b = 0..rows; square (0, 0) diagonally outside inner corner 0) black
    when a + b is even."""
    a, b = np.meshgrid(np.arange(board.cols + 3) - 1, np.arange(board.rows + 3) - 1)
    inside = (a >= 0) & (a <= board.cols) & (b >= 0) & (b <= board.rows)
    squares = np.where(inside & ((a + b) % 2 == 0), style.member, style.marker).astype(np.uint8)
    return cv2.resize(squares, None, fx=px, fy=px, interpolation=cv2.INTER_NEAREST)


@functools.lru_cache(maxsize=8)
def _undistortion_maps(intr: Intrinsics) -> tuple[np.ndarray, np.ndarray]:
    """(map_u, map_v) (height, width) float32: where each pixel of the real (distorted) image falls in the
    ideal pinhole image of the same K (for cv2.remap)."""
    v, u = np.mgrid[0:intr.height, 0:intr.width].astype(np.float64)
    pts = np.stack([u.ravel(), v.ravel()], axis=1).reshape(-1, 1, 2)
    crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 20, 1e-6)
    ideal = cv2.undistortPoints(pts, intr.K, intr.distortion, None, None, intr.K, crit).reshape(intr.height,
                                                                                                 intr.width, 2)
    return ideal[..., 0].astype(np.float32), ideal[..., 1].astype(np.float32)


def render_board(camera: Camera, board: Board, R_b: np.ndarray, t_b: np.ndarray, style: MarkerStyle | None = None,
                 rng: np.random.Generator | None = None) -> np.ndarray:
    """The (height, width) uint8 image ``camera`` takes of ``board`` posed in the world at X = R_b X_board +
    t_b (R_b (3, 3), t_b (3,) m) on the style's background, then blur, exposure and noise as
    :func:`render_view`. The card is drawn through the homography of its plane, K [r1 r2 t] (Zhang 2000,
    Eq. 2), then bent by the lens's distortion. The whole card must be in front of the camera."""
    style = style or MarkerStyle()
    intr = camera.intrinsics
    R = camera.R @ np.asarray(R_b, float).reshape(3, 3)  # board -> camera
    t = camera.R @ np.asarray(t_b, float).reshape(3) + camera.t
    corners = R @ board_outline(board) + t[:, None]
    if not np.all(corners[2] > _NEAR):
        raise StructureError("board: part of the card is behind the camera")
    H_plane = intr.K @ np.column_stack([R[:, 0], R[:, 1], t])  # board (x, y, 1) m -> ideal pixels
    px = int(np.clip(math.ceil(intr.fx * board.square / float(corners[2].mean())), 4, 64))  # ~1 texel a pixel
    tex = _board_texture(board, px, style)
    d = board.square / px  # m a texel; texel (p, q) (centres at integers) covers x from -2 square + p d
    texel = np.array([[d, 0.0, -2 * board.square + 0.5 * d], [0.0, d, -2 * board.square + 0.5 * d], [0.0, 0.0, 1.0]])
    H = H_plane @ texel
    img = cv2.warpPerspective(tex, H, (intr.width, intr.height), flags=cv2.INTER_LINEAR,
                              borderMode=cv2.BORDER_CONSTANT, borderValue=int(style.background))
    if any(intr.dist):
        map_u, map_v = _undistortion_maps(intr)
        img = cv2.remap(img, map_u, map_v, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT,
                        borderValue=int(style.background))
    uv, _ = camera.project(R_b @ board_outline(board) + np.asarray(t_b, float).reshape(3, 1))
    return _finish(img, _roi(uv, 2.0, img.shape), style, rng)
