"""Marker detection (structures.vision.detection): sub-pixel centres of discs drawn here with cv2.circle at
known positions, the gates (specks, large bright regions, streaks, the contrast rule), hostile images, and
the project's own camera renders (structures.vision.images)."""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np
import pytest

from structures import StructureError, presets
from structures.vision.cameras import rig_above
from structures.vision.detection import DetectionSettings, detect_markers

SHIFT = 8  # cv2 drawing at 1/256 px
BACKGROUND, MARKER = 60, 235


def disc_image(centres: np.ndarray, radius: float, blur: float = 0.0, noise: float = 0.0, seed: int = 0,
               shape: tuple[int, int] = (720, 1280)) -> np.ndarray:
    """A grey image with bright anti-aliased discs of ``radius`` px at sub-pixel ``centres`` (k, 2) (u, v)."""
    img = np.full(shape, BACKGROUND, np.uint8)
    for u, v in centres:
        cv2.circle(img, (round(u * 2**SHIFT), round(v * 2**SHIFT)), round(radius * 2**SHIFT), MARKER, -1,
                   cv2.LINE_AA, SHIFT)
    if blur:
        img = cv2.GaussianBlur(img, (0, 0), blur)
    if noise:
        rng = np.random.default_rng(seed)
        img = np.clip(img + rng.normal(0.0, noise, img.shape), 0, 255).astype(np.uint8)
    return img


def nearest(found: np.ndarray, true: np.ndarray) -> np.ndarray:
    """(m,) distance from each true centre (m, 2) to the nearest found one (k, 2), px."""
    return np.sqrt(((true[:, None, :] - found[None, :, :]) ** 2).sum(axis=2)).min(axis=1)


def grid_centres(rng: np.random.Generator, k: int = 20) -> np.ndarray:
    """k sub-pixel centres on a jittered grid (well apart, inside a 1280 x 720 image)."""
    cells = np.array([(100 + 200 * (i % 6), 100 + 170 * (i // 6)) for i in range(k)], float)
    return cells + rng.uniform(-40, 40, cells.shape)


@pytest.mark.parametrize("blur,noise,tol", [(0.0, 0.0, 0.09), (1.0, 3.0, 0.07), (2.0, 8.0, 0.16)])
def test_sub_pixel_centres_of_drawn_discs(blur, noise, tol):
    true = grid_centres(np.random.default_rng(1))
    found = detect_markers(disc_image(true, 6.0, blur, noise))
    assert found.shape == (20, 2)
    # the intensity-weighted centroid finds a 6 px disc's centre to a small fraction of a pixel: worst
    # 0.057, 0.042, 0.120 px on these images, where the unweighted centroid of the thresholded blob is off
    # by 0.148, 0.103, 0.207 px (measured once) and the blob's integer centre by up to 0.5 px
    assert nearest(found, true).max() < tol


def test_small_blurred_markers_are_found():
    """A ball at 4 m is ~2 px in radius; with blur it is still found, to a tenth of its radius."""
    true = grid_centres(np.random.default_rng(2))
    found = detect_markers(disc_image(true, 2.0, blur=0.8, noise=2.0))
    assert len(found) == 20
    assert nearest(found, true).max() < 0.2


def test_nothing_to_find():
    assert detect_markers(np.full((720, 1280), BACKGROUND, np.uint8)).shape == (0, 2)
    assert detect_markers(np.full((720, 1280), 255, np.uint8)).shape == (0, 2)
    # sensor noise alone (sigma 8 grey levels, tails clipped at 3.5 sigma) is below the contrast rule
    rng = np.random.default_rng(3)
    noise = np.clip(BACKGROUND + np.clip(rng.normal(0, 8, (720, 1280)), -28, 28), 0, 255).astype(np.uint8)
    assert detect_markers(noise).shape == (0, 2)


def test_specks_regions_and_streaks_are_not_markers():
    img = disc_image(np.array([[300.25, 200.5]]), 6.0, blur=1.0)
    img[500, 100] = img[501, 101] = MARKER  # a two-pixel speck: below min_area_px
    img[100:300, 700:900] = MARKER  # a lamp: above max_area_px
    img[600:602, 300:380] = MARKER  # a bright streak, 40:1: beyond max_elongation
    found = detect_markers(img)
    assert found.shape == (1, 2)
    assert np.abs(found[0] - (300.25, 200.5)).max() < 0.1
    assert len(detect_markers(img, DetectionSettings(max_elongation=100.0))) == 2  # the streak counts then


def test_a_marker_cut_by_a_bar_in_front():
    """A bar in front hiding half a ball moves its centroid by 0.42 of the radius (3.4 px here): refused by the
    roundness gate, the marker is lost in this image rather than misplaced. A bar clipping a quarter of the
    radius off (elongation ~1.15) moves it by ~0.1 r and the marker is kept."""
    u, v, r = 400.0, 300.0, 8.0
    half = disc_image(np.array([[u, v]]), r)
    half[:, int(u):] = 20  # a dark member over the right half
    assert detect_markers(half).shape == (0, 2)
    clipped = disc_image(np.array([[u, v]]), r)
    clipped[:, int(u + 0.8 * r):] = 20
    found = detect_markers(clipped)
    assert found.shape == (1, 2) and np.abs(found[0] - (u, v)).max() < 0.15 * r


def test_fixed_threshold_and_colour_images():
    true = grid_centres(np.random.default_rng(4))
    img = disc_image(true, 5.0, blur=1.0, noise=2.0)
    auto = detect_markers(img)
    bgr = cv2.cvtColor(img, cv2.COLOR_GRAY2BGR)
    np.testing.assert_array_equal(detect_markers(bgr), auto)
    fixed = detect_markers(img, DetectionSettings(threshold=150))
    assert len(fixed) == 20 and nearest(fixed, true).max() < 0.15
    # a threshold above the markers finds nothing
    assert detect_markers(img, DetectionSettings(threshold=250)).shape == (0, 2)


def test_a_million_specks_cost_no_more_than_a_frame():
    """Hostile image: 230,400 isolated bright pixels (each its own blob). The sums run over the bright
    pixels, vectorised: no per-blob Python loop, so this ends like any frame, and with nothing found."""
    img = np.full((720, 1280), BACKGROUND, np.uint8)
    img[::2, ::3] = MARKER
    assert detect_markers(img).shape == (0, 2)


def test_at_most_max_markers_are_returned():
    v, u = np.mgrid[6:720:12, 6:1280:12]
    centres = np.stack([u.ravel(), v.ravel()], axis=1).astype(float)  # 6,360 discs
    img = disc_image(centres, 2.5)
    assert len(detect_markers(img, DetectionSettings(max_markers=100_000))) == len(centres)
    assert detect_markers(img).shape == (DetectionSettings().max_markers, 2)


@pytest.mark.parametrize("image,fragment", [
    (np.zeros((10, 10), np.float32), "image: expected 8-bit pixels (uint8), got float32"),
    (np.zeros((10, 10, 4), np.uint8), "image: expected a (H, W) grey or (H, W, 3) colour image, got shape (10, 10, 4)"),
    (np.zeros(10, np.uint8), "image: expected a (H, W) grey"),
    (np.zeros((0, 10), np.uint8), "got shape (0, 10)"),
])
def test_bad_images_refused_in_one_line(image, fragment):
    with pytest.raises(StructureError) as err:
        detect_markers(image)
    assert fragment in str(err.value) and "\n" not in str(err.value)


@pytest.mark.parametrize("field,value", [
    ("threshold", 300), ("threshold", -1), ("threshold", "high"), ("min_contrast", 0),
    ("min_area_px", float("nan")), ("max_area_px", 1.0), ("max_elongation", 0.5), ("max_markers", 0),
    ("max_markers", 2.5),
])
def test_bad_settings_refused_naming_the_field(field, value):
    with pytest.raises(StructureError, match=f"detection.{field}"):
        DetectionSettings(**{field: value})


# ---------------------------------------------------------------------------------------------- renders
def test_markers_in_the_project_renders_are_found():
    """The lab camera's images (structures.vision.images): every marker not hidden is found at the projection
    of its node, to a third of a pixel through sensor noise and blur (a ball's silhouette is centred on the
    projection of its centre only on the optical axis: off axis it shifts outward by a fraction of a pixel)."""
    from structures.vision.images import MarkerStyle, render_stereo

    s = presets.build("tbar", {"dim": 3})
    s = dataclasses.replace(s, N=s.N * 0.15)
    rig = rig_above(s.N.mean(axis=1), height=1.0)
    left, right = render_stereo(rig, s, s.N, MarkerStyle(noise=3.0, blur_px=1.0), np.random.default_rng(5))
    for cam, img in zip(rig.cameras, (left, right)):
        uv, _ = cam.project(s.N)
        found = detect_markers(img)
        assert len(found) == s.n
        assert nearest(found, uv).max() < 0.35
