"""Video export (structures.export.video): codec (H.264 / VP9, yuv420p, faststart), frame count, size and
fps of the file, what the frames show (bar, pinned node and target pixels, projected by a pinhole model
written here from the camera's documented placement, not with the renderer's own projection), and argument
checks."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import av
import cv2
import numpy as np
import pytest

from structures.export import colors
from structures.export import video as V
from structures.formats import load_scenario
from structures.model import StructureError
from structures.simulate import simulate

ROOT = Path(__file__).resolve().parents[1]
ASSETS = ROOT / "assets"
W, H = 320, 240  # px: small, quick to encode
BAR_RADIUS = 0.05  # m: thick enough on screen to sample a bar's body and core
MP4_TOL = 30  # per channel, 0-255: difference allowed after H.264 compression and YUV 4:2:0 round trip


def bgr(rgb) -> np.ndarray:
    return np.asarray(rgb, dtype=int)[::-1]


# The documented placement (video.VIEWS): the camera sits in direction (cos el cos az, cos el sin az, sin el)
# from its target, z up; top looks straight down with +x to the right and +y up on screen.
VIEW_ANGLES = {"iso": (-45.0, math.degrees(math.atan(1 / math.sqrt(2)))), "front": (-90.0, 0.0),
               "side": (0.0, 0.0), "top": (-90.0, 90.0)}


def look_axes(view: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(right, up, forward) of a camera looking back along the view direction, by the usual look-at
    construction with world up +z (for the top view, right = +x)."""
    az, el = (math.radians(a) for a in VIEW_ANGLES[view])
    forward = -np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)])
    side = np.cross(forward, [0.0, 0.0, 1.0])
    right = np.array([1.0, 0.0, 0.0]) if np.linalg.norm(side) < 1e-9 else side / np.linalg.norm(side)
    return right, np.cross(right, forward), forward


def pinhole(cam: V.Camera, view: str, P: np.ndarray, width: int = W, height: int = H):
    """Pixel (u right, v down) and depth of points P (3, m): the camera's eye, focal length (a fraction of the
    image height) and principal point (fractions of width - 1, height - 1) with this file's own axes."""
    right, up, forward = look_axes(view)
    d = np.asarray(P, dtype=float).reshape(3, -1) - np.asarray(cam.eye)[:, None]
    x, y, z = right @ d, up @ d, forward @ d
    f = cam.focal * height
    return cam.center[0] * (width - 1) + f * x / z, cam.center[1] * (height - 1) - f * y / z, z


@pytest.fixture(scope="module")
def tbar():
    """The T-bar free response (Sec. 2.8), 0.5 s at dt 1e-3 (501 samples), drawn with 5 cm bars."""
    sc = load_scenario(ASSETS / "tbar_free.json").replace(duration=0.5)
    tr = simulate(sc.structure, **sc.simulate_kwargs())
    assert tr.ok and len(tr.t) == 501
    return dataclasses.replace(tr, structure=tr.structure.replace(bar_radius=np.full(2, BAR_RADIUS)))


def read_all(path: Path) -> tuple[list[np.ndarray], float, float, int, int]:
    cap = cv2.VideoCapture(str(path))
    assert cap.isOpened()
    fps = cap.get(cv2.CAP_PROP_FPS)
    count = cap.get(cv2.CAP_PROP_FRAME_COUNT)
    w, h = int(cap.get(cv2.CAP_PROP_FRAME_WIDTH)), int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT))
    frames = []
    while True:
        ok, f = cap.read()
        if not ok:
            break
        frames.append(f)
    cap.release()
    return frames, fps, count, w, h


def bar_pixels(traj, k: float, cam: V.Camera, view: str, i: int = 0) -> tuple[tuple[int, int], tuple[int, int], int]:
    """Pixel (x, y) of bar i's midpoint at fractional sample k, a pixel 0.3 of the drawn thickness beside it
    (in the body, clear of the core line), and the thickness, px."""
    a, b = traj.structure.bars[i]
    f = k - math.floor(k)
    N = (1 - f) * traj.N[int(math.floor(k))] + f * traj.N[min(int(math.floor(k)) + 1, len(traj.t) - 1)]
    u, v, z = pinhole(cam, view, N[:, [a, b]])
    mid = np.array([u.mean(), v.mean()])
    d = np.array([u[1] - u[0], v[1] - v[0]])
    perp = np.array([-d[1], d[0]]) / np.hypot(*d)
    w = V.bar_width_px(traj.structure.bar_radius[i], z.mean(), cam, H)
    side = mid + 0.3 * w * perp
    return tuple(np.round(mid).astype(int)), tuple(np.round(side).astype(int)), w


def test_mp4_frame_count_size_fps_and_progress(tbar, tmp_path):
    calls = []
    out = tmp_path / "run.mp4"
    info = V.write_video(tbar, out, width=W, height=H, fps=30, progress=lambda d, t: calls.append((d, t)))
    frames, fps, count, w, h = read_all(out)
    # 0.5 s * 30 fps / speed 1 = 15 frames
    assert info.frames == 15 and count == 15 and len(frames) == 15
    assert (w, h) == (W, H) and frames[0].shape == (H, W, 3)
    assert abs(fps - 30.0) < 1e-3 and abs(info.duration_s - 0.5) < 1e-12
    assert calls[0] == (0, 15) and calls[-1] == (15, 15) and len(calls) == 16
    assert [d for d, _ in calls] == list(range(16))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.mp4"]  # no temporary left behind


def test_speed_and_rounding(tbar, tmp_path):
    # 0.5 s * 24 fps / 2.0 = 6 frames; 0.5 s * 30 / 2 = 7.5 -> 8 (halves round up); 0.5 * 25 / 0.5 = 25
    for fps, speed, expected in ((24, 2.0, 6), (30, 2.0, 8), (25, 0.5, 25)):
        t = V.frame_times(tbar, fps, speed)
        assert len(t) == expected
        np.testing.assert_allclose(np.diff(t), speed / fps, rtol=0, atol=1e-12)
        assert t[0] == 0.0 and t[-1] <= tbar.t[-1]
    out = tmp_path / "fast.mov"
    V.write_video(tbar, out, width=64, height=64, fps=30, speed=2.0)
    frames, fps, count, w, h = read_all(out)
    assert len(frames) == 8 and count == 8 and (w, h) == (64, 64) and abs(fps - 30) < 1e-3


def test_frames_not_blank_and_change(tbar, tmp_path):
    out = tmp_path / "run.mp4"
    V.write_video(tbar, out, width=W, height=H, fps=30, trails=["n3"])
    frames, *_ = read_all(out)
    for f in frames:
        assert f.std() > 8.0  # a blank (background-only) frame has std ~0
    first, last = frames[0].astype(float), frames[-1].astype(float)
    # the bar swings by ~0.4 m in x: the first and last frames differ clearly (measured ~4.9)
    assert np.abs(first - last).mean() > 1.5
    # a structure that does not move gives (nearly) identical frames, apart from the time stamp
    still = dataclasses.replace(tbar, N=np.repeat(tbar.N[:1], len(tbar.t), axis=0),
                                tension=np.repeat(tbar.tension[:1], len(tbar.t), axis=0))
    a, b = V.render_frame(still, 0, "iso", W, H), V.render_frame(still, 400, "iso", W, H)
    assert np.abs(a.astype(float) - b).mean() < 0.5


def test_bar_pixel_has_bar_colour_before_and_after_compression(tbar, tmp_path):
    cam = V.make_camera(tbar, "iso", W, H)
    body, core = bgr(colors.BAR), bgr(V.bar_core_color())
    times = V.frame_times(tbar, 30, 1.0)
    frame_i = 6
    k = float(np.interp(times[frame_i], tbar.t, np.arange(len(tbar.t))))
    img = V.render_frame(tbar, k, cam, W, H)
    (mx, my), (sx, sy), w = bar_pixels(tbar, k, cam, "iso")
    assert w >= 8  # the 5 cm bar is drawn by its projected diameter, well above the 4 px minimum
    assert np.abs(img[my, mx].astype(int) - core).max() <= 3
    assert np.abs(img[sy, sx].astype(int) - body).max() <= 3
    # ... and in the decoded MP4, frame 6 (t = 0.2 s), within the compression tolerance
    out = tmp_path / "run.mp4"
    V.write_video(tbar, out, width=W, height=H, fps=30)
    frames, *_ = read_all(out)
    dec = frames[frame_i].astype(int)
    assert np.abs(dec[sy, sx] - body).max() <= MP4_TOL
    # the video holds what render_frame draws at that frame's time (the YUV round trip shifts the
    # background by a few levels), and not what it draws at t = 0
    err = np.abs(dec - img.astype(int)).mean()
    assert err < 6.0
    assert err < 0.7 * np.abs(dec - V.render_frame(tbar, 0, cam, W, H).astype(int)).mean()
    # the background far from the structure is the background colour
    assert np.abs(img[H - 3, 2].astype(int) - bgr(colors.BACKGROUND)).max() == 0


def test_camera_presets_and_framing(tbar):
    fwd = {v: V.make_camera(tbar, v, W, H).forward for v in V.VIEWS}
    np.testing.assert_allclose(fwd["front"], [0, 1, 0], atol=1e-12)
    np.testing.assert_allclose(fwd["side"], [-1, 0, 0], atol=1e-12)
    np.testing.assert_allclose(fwd["top"], [0, 0, -1], atol=1e-12)
    assert set(V.VIEWS) == set(VIEW_ANGLES)
    for view in V.VIEWS:
        cam = V.make_camera(tbar, view, W, H)
        for got, want in zip((cam.right, cam.up, cam.forward), look_axes(view)):
            np.testing.assert_allclose(got, want, atol=1e-12)  # the documented placement, z up
        # every node of the whole run projects inside the image, left of the colour bar
        P = np.moveaxis(tbar.N, 1, 0).reshape(3, -1)
        u, v, z = pinhole(cam, view, P)
        assert z.min() > 0 and u.min() >= 0 and v.min() >= 0 and v.max() <= H - 1
        assert u.max() <= W - 1 - V._legend_width(tbar.structure, W, H)
    # overrides: azimuth 0, elevation 0 is the side view; elevation alone tilts the iso camera
    np.testing.assert_allclose(V.make_camera(tbar, "iso", W, H, azimuth_deg=0, elevation_deg=0).forward,
                               fwd["side"], atol=1e-12)
    up30 = V.make_camera(tbar, "iso", W, H, elevation_deg=30).forward
    assert abs(np.degrees(np.arcsin(-up30[2])) - 30) < 1e-9
    # top view: +x to the right, +y up on screen
    cam = V.make_camera(tbar, "top", W, H)
    u, v, _ = cam.project(np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [0.0, 0.0, 0.0]]), W, H)
    assert u[1] > u[0] and abs(v[1] - v[0]) < 1e-9 and v[2] < v[0]
    # the camera's own projection is the pinhole model of this file, for every view
    P = np.moveaxis(tbar.N, 1, 0).reshape(3, -1)[:, ::37]
    for view in V.VIEWS:
        cam = V.make_camera(tbar, view, W, H)
        np.testing.assert_allclose(np.array(cam.project(P, W, H)), np.array(pinhole(cam, view, P)), atol=1e-9)


def test_pinned_node_and_slack_colours(tbar):
    pinned = dataclasses.replace(tbar, structure=tbar.structure.replace(pinned=(1,)))
    cam = V.make_camera(pinned, "top", W, H)
    img = V.render_frame(pinned, 0, cam, W, H)
    u, v, _ = pinhole(cam, "top", pinned.N[0][:, [1]])
    x, y = int(round(u[0])), int(round(v[0]))
    assert np.abs(img[y, x].astype(int) - bgr(colors.PINNED)).max() <= 3
    # free nodes are NODE-coloured dots
    u, v, _ = pinhole(cam, "top", pinned.N[0][:, [3]])
    assert np.abs(img[int(round(v[0])), int(round(u[0]))].astype(int) - bgr(colors.NODE)).max() <= 3
    # all strings slack: no string pixel has a colormap colour, slack grey appears
    slack = dataclasses.replace(tbar, tension=np.zeros_like(tbar.tension))
    img = V.render_frame(slack, 0, cam, W, H).astype(int)
    grey = (np.abs(img - bgr(colors.SLACK)).max(axis=2) <= 3).sum()
    assert grey > 100


def test_reference_crosses_partial_axes(tbar):
    """A target on x only of node n1 is drawn at the node's actual y, z with x replaced."""
    ref = np.full_like(tbar.N, np.nan)
    ref[:, 0, 0] = 0.3  # node 0 (n1): x target 0.3 m; the node itself sits near x = -1 .. -1.5 m
    traj = dataclasses.replace(tbar, extra={"reference": ref})
    cam = V.make_camera(traj, "top", W, H)
    img = V.render_frame(traj, 0, cam, W, H).astype(int)
    target = traj.N[0][:, [0]].copy()
    target[0] = 0.3
    u, v, _ = pinhole(cam, "top", target)
    x, y = int(round(u[0])), int(round(v[0]))
    orange = np.abs(img - bgr(colors.REFERENCE)).max(axis=2) <= 40
    assert orange[y - 1:y + 2, x - 1:x + 2].any()
    assert 25 < orange.sum() < 200  # one small cross (measured 69 px)
    # no reference: no orange
    img0 = V.render_frame(tbar, 0, cam, W, H).astype(int)
    assert (np.abs(img0 - bgr(colors.REFERENCE)).max(axis=2) <= 40).sum() == 0


@pytest.mark.parametrize("kwargs, field", [
    ({"width": 63}, "width"), ({"width": 321}, "width"), ({"height": 62}, "height"),
    ({"height": 240.0}, "height"), ({"fps": 0}, "fps"), ({"fps": float("nan")}, "fps"),
    ({"speed": 0.0}, "speed"), ({"speed": -1}, "speed"), ({"view": "diagonal"}, "view"),
    ({"elevation_deg": 91}, "elevation_deg"), ({"azimuth_deg": float("inf")}, "azimuth_deg"),
    ({"trails": ["n9"]}, "trails"), ({"trails": [4]}, "trails"),
])
def test_bad_arguments_name_the_field_and_leave_no_file(tbar, tmp_path, kwargs, field):
    out = tmp_path / "bad.mp4"
    args = {"width": W, "height": H} | kwargs
    with pytest.raises(StructureError, match=rf"^{field}:"):
        V.write_video(tbar, out, **args)
    assert list(tmp_path.iterdir()) == []


def test_bad_paths(tbar, tmp_path):
    with pytest.raises(StructureError, match=r"^path: .*\.mp4"):
        V.write_video(tbar, tmp_path / "run.avi", width=W, height=H)
    with pytest.raises(StructureError, match=r"^path: .*does not exist"):
        V.write_video(tbar, tmp_path / "missing" / "run.mp4", width=W, height=H)
    assert list(tmp_path.iterdir()) == []


def test_encoder_that_cannot_open_raises_and_cleans_up(tbar, tmp_path, monkeypatch):
    monkeypatch.setitem(V.ENCODINGS, ".mp4", ("mp4", "no-such-codec", {}))
    with pytest.raises(StructureError, match=r"^path: .*run\.mp4: FFmpeg has no no-such-codec encoder"):
        V.write_video(tbar, tmp_path / "run.mp4", width=W, height=H)
    assert list(tmp_path.iterdir()) == []


def _boxes(data: bytes) -> list[str]:
    """Top-level ISO-BMFF box types of an MP4 file, in file order (size 1: 64-bit size follows)."""
    out, pos = [], 0
    while pos + 8 <= len(data):
        size, kind = int.from_bytes(data[pos:pos + 4], "big"), data[pos + 4:pos + 8].decode("latin-1")
        if size == 1:
            size = int.from_bytes(data[pos + 8:pos + 16], "big")
        out.append(kind)
        if size < 8:
            break
        pos += size
    return out


@pytest.mark.parametrize("name, codec", [("run.mp4", "h264"), ("run.mov", "h264"), ("run.webm", "vp9")])
def test_codec_pixel_format_and_faststart(tbar, tmp_path, name, codec):
    """What browsers need: H.264 or VP9 in yuv420p (Chromium refuses mp4v, readyState 0), and for MP4 the
    index (moov) ahead of the media (mdat) so playback starts before the whole file has arrived."""
    out = tmp_path / name
    V.write_video(tbar, out, width=W, height=H, fps=30)
    with av.open(str(out)) as c:
        (stream,) = c.streams.video
        assert stream.codec_context.name == codec
        assert stream.codec_context.pix_fmt == "yuv420p"
        assert (stream.codec_context.width, stream.codec_context.height) == (W, H)
        assert sum(1 for _ in c.decode(stream)) == 15
    if codec == "h264":
        boxes = _boxes(out.read_bytes())
        assert "moov" in boxes and "mdat" in boxes and boxes.index("moov") < boxes.index("mdat")


def test_interrupt_leaves_old_file_and_no_temporary(tbar, tmp_path):
    out = tmp_path / "run.mp4"
    out.write_bytes(b"old")

    def stop(done, total):
        if done == 5:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        V.write_video(tbar, out, width=W, height=H, progress=stop)
    assert out.read_bytes() == b"old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.mp4"]


def test_render_frame_shape_and_index_checks(tbar):
    img = V.render_frame(tbar, 250.5, "side", 128, 96)
    assert img.shape == (96, 128, 3) and img.dtype == np.uint8
    with pytest.raises(StructureError, match=r"^k:"):
        V.render_frame(tbar, len(tbar.t), "iso", W, H)
    with pytest.raises(StructureError, match=r"^view:"):
        V.render_frame(tbar, 0, "sideways", W, H)
