"""Replay pages: written atomically, resampled as asked, and (in a real headless Chromium, from file://) they
mount the scene, draw bars and tension-coloured strings, and play."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from structures.export.replay import SCENE_NODES, bar_poses, resample, write_replay_html
from structures.formats import load_scenario
from structures.simulate import simulate

ASSETS = Path(__file__).resolve().parents[1] / "assets"
HANG_MS = 120_000  # ms: bounds a hang only; every wait below is for a condition

@pytest.fixture(scope="module")
def tbar_run():
    sc = load_scenario(ASSETS / "tbar_free.json")
    return simulate(sc.structure, duration=1.0, dt=1e-3, initial_nodes=sc.initial_nodes, output_dt=0.01)


@pytest.fixture(scope="module")
def tbar_page(tbar_run, tmp_path_factory):
    path = tmp_path_factory.mktemp("replay") / "tbar.html"
    size = write_replay_html(tbar_run, path, fps=30)
    return path, size


def test_resample_grid_speed_and_cap(tbar_run):
    t, N, _, dt = resample(tbar_run, fps=30, speed=1.0)
    assert len(t) == 31 and dt == pytest.approx(1 / 30)
    assert t[0] == 0.0 and t[-1] == pytest.approx(1.0)
    k = 10  # t = 1/3 s lies between stored samples 0.33 and 0.34
    i = 33
    f = (t[k] - tbar_run.t[i]) / (tbar_run.t[i + 1] - tbar_run.t[i])
    assert np.allclose(N[k], (1 - f) * tbar_run.N[i] + f * tbar_run.N[i + 1])
    t2, _, _, dt2 = resample(tbar_run, fps=30, speed=0.5)
    assert len(t2) == 61 and dt2 == pytest.approx(1 / 30)  # half speed: 1 s of run over 2 s, 60 frames/s of run
    t3, _, _, dt3 = resample(tbar_run, fps=30, speed=1.0, max_frames=11)
    assert len(t3) == 11 and dt3 == pytest.approx(0.1) and t3[-1] == pytest.approx(1.0)


def test_bar_poses_turn_z_onto_the_bars():
    rng = np.random.default_rng(1)
    N = rng.normal(size=(3, 6))
    N[:, 5] = N[:, 4] - [0, 0, 1.0]  # a bar pointing straight down
    bars = np.array([[0, 1], [2, 3], [4, 5]])
    c, q, length = bar_poses(N, bars)
    for (a, b), qi, ci, li in zip(bars, q, c, length):
        w, x, y, z = qi
        R = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                      [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                      [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])
        assert np.allclose(ci + R @ [0, 0, li / 2], N[:, b]) and np.allclose(ci - R @ [0, 0, li / 2], N[:, a])


def test_page_is_written_atomically_and_standalone(tbar_page):
    path, size = tbar_page
    assert path.stat().st_size == size
    assert not list(path.parent.glob(".*.tmp"))
    html = path.read_text()
    assert "window.__VISER_EMBED_DATA__" in html
    assert "ws://" not in html.split("window.__VISER_EMBED_DATA__")[1][:100]
    assert size < 2_000_000


def test_page_plays_in_headless_chromium_from_file(tbar_page, tbar_run, browser):
    """Loads from file:// with no server, mounts bars/strings/nodes, draws them, and advances frames."""
    import cv2  # core dependency (opencv-python-headless)

    path, _ = tbar_page
    page = browser.new_page(viewport={"width": 1200, "height": 800})  # the session's browser (tests/conftest.py)
    try:
        page.goto(path.resolve().as_uri())
        page.wait_for_function("() => !!(window.__viserMutable && window.__viserMutable.camera && "
                               "window.__viserMutable.canvas)", timeout=HANG_MS)
        names = list(SCENE_NODES.values())
        page.wait_for_function("(names) => names.every(n => !!window.__viserMutable.nodeRefFromName[n])",
                               arg=names, timeout=HANG_MS)
        state_names = page.evaluate("() => Object.keys(window.__viserSceneTree.getState())")
        assert set(names) <= set(state_names)
        close = page.locator(".mantine-Notification-closeButton")
        if close.count():
            close.first.click()
        # playing: the strings' points change (waited for as a condition: a loaded machine plays slowly)
        read = ("(name) => { const p = window.__viserSceneTree.getState()[name].message.props.points; "
                "return Array.from(ArrayBuffer.isView(p) ? new Float32Array(p.buffer, p.byteOffset, "
                "p.byteLength / 4) : p); }")
        first = np.asarray(page.evaluate(read, SCENE_NODES["strings"]), dtype=float).reshape(-1)
        assert first.shape == (tbar_run.structure.alpha * 6,)
        page.wait_for_function(f"([name, first]) => ({read})(name).some((v, i) => Math.abs(v - first[i]) > 1e-3)",
                               arg=[SCENE_NODES["strings"], first.tolist()], timeout=HANG_MS)
        later = np.asarray(page.evaluate(read, SCENE_NODES["strings"]), dtype=float).reshape(-1)
        assert np.abs(later - first).max() > 1e-3  # the string end points moved: the page plays
        png = page.screenshot()
    finally:
        page.close()

    img = cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_COLOR)[:, :, ::-1].astype(int)  # RGB
    img = img[:-60]  # leave out the playback bar at the bottom
    r, g, b = img[..., 0], img[..., 1], img[..., 2]
    spread = img.max(axis=2) - img.min(axis=2)
    # bars (BAR = 70, 70, 78) and node spheres, shaded: grey, clearly darker than the white background
    grey = (spread < 24) & (img.max(axis=2) < 200)
    assert grey.sum() > 300, grey.sum()
    # strings: the viridis tension colours (purple, blue, teal, green, yellow), which the client's tone
    # mapping lightens and desaturates; never red-dominant like the pinned-node red or the orange UI accent
    viridis_like = (spread > 30) & ((g >= 0.8 * r) | (b > r))
    assert viridis_like.sum() > 300, viridis_like.sum()
