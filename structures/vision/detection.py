"""Marker detection: the bright retro-reflective balls at the nodes, found in one grey camera image.

What a lab's tracker does on every frame, with OpenCV: threshold the image, label its bright blobs with
``cv2.connectedComponents`` (8-connected), gate them by size and shape, and give each blob's sub-pixel centre
as the intensity-weighted centroid of its pixels, u = sum w_i u_i / sum w_i with w_i = I_i - threshold (grey
levels above the threshold: a blurred or anti-aliased disc's rim counts less than its core, so the centre is
found to a small fraction of a pixel; the standard centroid estimator, e.g. Shortis, Clarke & Short 1994).

The threshold is the settings' or, by default, half-way between the image's background (the median of a
sparse grid of its pixels: markers and members cover little of it) and its brightest pixel — so an exposure
change or a grey background does not need retuning; an image whose brightest pixel is within
``min_contrast`` grey levels of its background has no markers (noise alone never makes detections).
Every step is a whole-image OpenCV call or a vectorised sum over the bright pixels only (the blob statistics
are summed with ``np.bincount`` over ``cv2.findNonZero``'s pixels: ``cv2.connectedComponentsWithStats``
costs 3-4 ms on a 1280 x 720 image, the labels alone ~0.6 ms), so the cost does not grow with the number of
blobs (a hostile image of a million specks costs what a clean one does, and
only the ``max_markers`` strongest blobs are returned).

Pixels: OpenCV's convention, u right, v down, pixel centres at integers (:mod:`structures.vision.cameras`).
"""

from __future__ import annotations

import dataclasses
import math

import cv2
import numpy as np

from ..materials import positive
from ..model import StructureError

__all__ = ["DetectionSettings", "detect_markers"]

#: background sampling stride, px: the median of every 8th pixel of every 8th row (14,400 of a 1280 x 720
#: image) is the background level to within a grey level, at a fiftieth of a full median's cost
_BACKGROUND_STRIDE = 8


@dataclasses.dataclass(frozen=True)
class DetectionSettings:
    """How markers are found in a grey image.

    Attributes:
        threshold: grey level (0..254) a marker pixel exceeds; None (default): half-way between the image's
            background and its brightest pixel.
        min_contrast: grey levels the brightest pixel must exceed the background by for the automatic
            threshold to find anything (else: no markers).
        min_area_px, max_area_px: a blob's pixel count must lie in this range (specks of noise and large
            bright regions — a reflection, a lamp — are not markers), px.
        max_elongation: the largest ratio of a blob's principal axes (square roots of the eigenvalues of
            its weighted second moments) accepted. A ball is round (1; up to ~1.35 when it is only 2 px in
            radius, from the pixel grid, blur and noise); a ball cut by a bar in front is not, and its centroid
            is off: by 0.13 of its radius at 1.23, 0.27 at 1.5, 0.42 when half hidden (1.89). The default 1.5
            refuses the worse cuts (the marker is then lost in that image, not misplaced), and streaks.
        max_markers: at most this many detections are returned (the strongest: largest total weight).
    """

    threshold: float | None = None
    min_contrast: float = 40.0
    min_area_px: float = 3.0
    max_area_px: float = 20000.0
    max_elongation: float = 1.5
    max_markers: int = 1000

    def __post_init__(self) -> None:
        t = self.threshold
        if t is not None and (isinstance(t, bool) or not isinstance(t, (int, float)) or not 0 <= t < 255):
            raise StructureError(f"detection.threshold: must be a grey level in 0..254 or null, got {t!r}")
        positive(self.min_contrast, "detection.min_contrast", "grey levels")
        lo = positive(self.min_area_px, "detection.min_area_px", "pixels")
        hi = positive(self.max_area_px, "detection.max_area_px", "pixels")
        if hi < lo:
            raise StructureError(f"detection.max_area_px: {hi:g} is below min_area_px {lo:g}")
        if positive(self.max_elongation, "detection.max_elongation") < 1:
            raise StructureError(f"detection.max_elongation: must be >= 1 (a circle), got {self.max_elongation!r}")
        if isinstance(self.max_markers, bool) or not isinstance(self.max_markers, (int, np.integer)) \
                or not 1 <= self.max_markers <= 100_000:
            raise StructureError(f"detection.max_markers: must be a whole number in 1..100000, got "
                                 f"{self.max_markers!r}")


def _grey(image: np.ndarray) -> np.ndarray:
    """The (H, W) uint8 grey image of ``image`` ((H, W) grey or (H, W, 3) BGR, uint8); else a one-line error."""
    a = np.asarray(image)
    if a.dtype != np.uint8:
        raise StructureError(f"image: expected 8-bit pixels (uint8), got {a.dtype}")
    if a.ndim == 3 and a.shape[2] == 3:
        return cv2.cvtColor(a, cv2.COLOR_BGR2GRAY)
    if a.ndim == 3 and a.shape[2] == 1:
        a = a[:, :, 0]
    if a.ndim != 2 or min(a.shape) < 1:
        raise StructureError(f"image: expected a (H, W) grey or (H, W, 3) colour image, got shape {a.shape}")
    return np.ascontiguousarray(a)


def _threshold(img: np.ndarray, settings: DetectionSettings) -> float | None:
    """The grey level marker pixels exceed (None: the image has no markers by the contrast rule)."""
    if settings.threshold is not None:
        return float(settings.threshold)
    background = float(np.median(img[::_BACKGROUND_STRIDE, ::_BACKGROUND_STRIDE]))
    peak = float(cv2.minMaxLoc(img)[1])
    if peak - background < settings.min_contrast:
        return None
    return math.floor((background + peak) / 2.0)


def _blob_sums(img: np.ndarray, thr: float) -> tuple[int, np.ndarray]:
    """(blobs k, the background's label 0 included; sums (7, k)): per blob the sums of 1, w, w u, w v, w u^2,
    w v^2 and w u v over its pixels (u, v) px, w = I - thr grey levels. The sums run over the bright pixels
    only (cv2.findNonZero), never over the whole image."""
    _, mask = cv2.threshold(img, thr, 255, cv2.THRESH_BINARY)
    k, labels = cv2.connectedComponents(mask, connectivity=8, ltype=cv2.CV_32S)
    pts = cv2.findNonZero(mask)
    if pts is None:
        return 1, np.zeros((7, 1))
    pts = pts.reshape(-1, 2)
    u, v = pts[:, 0].astype(float), pts[:, 1].astype(float)
    lab = labels[pts[:, 1], pts[:, 0]]
    w = img[pts[:, 1], pts[:, 0]].astype(float) - thr
    sums = np.stack([np.bincount(lab, weights=x, minlength=k)
                     for x in (np.ones_like(w), w, w * u, w * v, w * u * u, w * v * v, w * u * v)])
    return k, sums


def _elongation(sums: np.ndarray, cu: np.ndarray, cv: np.ndarray) -> np.ndarray:
    """(k,) ratio of principal axes of each blob from its weighted second central moments (discs: 1)."""
    W = sums[1]
    suu = sums[4] / W - cu * cu
    svv = sums[5] / W - cv * cv
    suv = sums[6] / W - cu * cv
    half_tr = (suu + svv) / 2.0
    root = np.sqrt(np.maximum(half_tr * half_tr - (suu * svv - suv * suv), 0.0))
    lo = np.maximum(half_tr - root, 1e-12)
    return np.sqrt(np.maximum(half_tr + root, 1e-12) / lo)


def detect_markers(image: np.ndarray, settings: DetectionSettings | None = None) -> np.ndarray:
    """(k, 2) float sub-pixel centres (u, v), px, of the markers in ``image`` ((H, W) uint8 grey, or BGR),
    strongest first; (0, 2) when there are none. ``settings`` default :class:`DetectionSettings`."""
    settings = settings or DetectionSettings()
    img = _grey(image)
    thr = _threshold(img, settings)
    if thr is None:
        return np.zeros((0, 2))
    k, sums = _blob_sums(img, thr)
    if k <= 1:
        return np.zeros((0, 2))
    sums = sums[:, 1:]  # label 0 is the background
    area, W = sums[0], sums[1]
    with np.errstate(invalid="ignore", divide="ignore"):
        cu, cv = sums[2] / W, sums[3] / W
        keep = (area >= settings.min_area_px) & (area <= settings.max_area_px) & (W > 0)
        keep &= _elongation(sums, cu, cv) <= settings.max_elongation
    idx = np.flatnonzero(keep)
    idx = idx[np.argsort(-W[idx], kind="stable")][: settings.max_markers]
    return np.stack([cu[idx], cv[idx]], axis=1)
