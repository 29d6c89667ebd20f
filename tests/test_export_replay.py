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


@pytest.fixture(scope="module")
def far_page(tbar_run, tmp_path_factory):
    """The T-bar (2 m bars, no radius of its own) carried 10 m along x over its second: a run whose extent
    (12 m) dwarfs its bars. The old visible minimum (1.2 % of the bar length) drew them about 2 px wide,
    thinner than the 4 px strings."""
    import dataclasses

    shift = np.zeros_like(tbar_run.N)
    shift[:, 0, :] = 10.0 * (tbar_run.t / tbar_run.t[-1])[:, None]
    run = dataclasses.replace(tbar_run, N=tbar_run.N + shift)
    path = tmp_path_factory.mktemp("replay_far") / "far.html"
    write_replay_html(run, path, fps=10)
    return path, run


def _open(browser, path):
    page = browser.new_page(viewport={"width": 1200, "height": 800})
    page.goto(path.resolve().as_uri())
    page.wait_for_function("(names) => !!(window.__viserMutable && window.__viserMutable.camera && "
                           "window.__viserMutable.canvas) && names.every(n => !!window.__viserMutable."
                           "nodeRefFromName[n])", arg=list(SCENE_NODES.values()), timeout=HANG_MS)
    return page


def test_bars_are_drawn_thicker_than_strings(far_page, browser):
    """On screen (the page's own camera, projection and canvas, read from three.js), every bar of the first
    frame is at least twice as wide as the strings' line width."""
    path, run = far_page
    page = _open(browser, path)
    try:
        got = page.evaluate("""([bars, strings]) => {
            const m = window.__viserMutable, st = window.__viserSceneTree.getState();
            const flat = (p) => Array.from(ArrayBuffer.isView(p) ? new Float32Array(p.buffer, p.byteOffset,
                                                                                    p.byteLength / 4) : p);
            const props = st[bars].message.props;
            m.camera.updateMatrixWorld();
            return {positions: flat(props.batched_positions), scales: flat(props.batched_scales),
                    world: Array.from(m.nodeRefFromName[bars].matrixWorld.elements),
                    view: Array.from(m.camera.matrixWorldInverse.elements),
                    proj: Array.from(m.camera.projectionMatrix.elements),
                    height: m.canvas.clientHeight, thickness: st[strings].message.props.thickness};
        }""", [SCENE_NODES["bars"], SCENE_NODES["strings"]])
    finally:
        page.close()
    beta = run.structure.beta
    centres = np.asarray(got["positions"]).reshape(beta, 3)
    radius = np.asarray(got["scales"]).reshape(beta, 3)[:, 0]  # (r, r, L) of the unit cylinder
    M = np.asarray(got["world"]).reshape(4, 4).T  # three.js matrices are column-major
    V = np.asarray(got["view"]).reshape(4, 4).T
    P = np.asarray(got["proj"]).reshape(4, 4).T
    cam = V @ M @ np.vstack([centres.T, np.ones(beta)])
    depth = -cam[2]  # three.js cameras look down their -z
    scale = np.linalg.norm(M[:3, 0])
    width_px = 2 * radius * scale * P[1, 1] * (got["height"] / 2) / depth
    assert (depth > 0).all()
    assert width_px.min() >= 2 * got["thickness"], (width_px, got["thickness"])


def test_page_has_a_tension_legend(far_page, browser):
    from structures.export import colors
    from structures.export.replay import LEGEND_ID

    path, run = far_page
    page = _open(browser, path)
    try:
        legend = page.locator(f"#{LEGEND_ID}")
        box = legend.bounding_box()
        text = legend.inner_text()
        vmax_text = legend.locator('[data-role="vmax"]').inner_text()
        gradient = legend.locator('[data-role="colorbar"]').evaluate("e => getComputedStyle(e).backgroundImage")
    finally:
        page.close()
    assert box is not None and box["width"] > 100 and box["height"] > 60  # shown, not hidden
    assert "tension" in text and "slack" in text and "bar" in text and "pinned" in text
    assert float(vmax_text) == pytest.approx(float(np.max(run.tension)), rel=1e-3)  # the range drawn
    lo, hi = colors.colormap(np.array([0.0, 1.0])).tolist()
    assert gradient.startswith("linear-gradient")
    assert f"rgb({lo[0]}, {lo[1]}, {lo[2]})" in gradient and f"rgb({hi[0]}, {hi[1]}, {hi[2]})" in gradient


def test_labels_toggle_shows_n_b_s_labels_on_the_structure(tbar_page, tbar_run, browser):
    """Off at first; ticked, every node, bar and string has its 1-based label, each node's label at the
    node as the page's camera projects it (computed here from three.js's matrices); unticked, gone."""
    from structures.export.replay import LABELS_ID

    path, _ = tbar_page
    s = tbar_run.structure
    layer = f"#{LABELS_ID}-layer"
    page = _open(browser, path)
    try:
        assert not page.locator(layer).is_visible()
        page.locator(f"#{LABELS_ID}").check()
        page.wait_for_function(f"(n) => document.querySelectorAll('{layer} span').length === n",
                               arg=s.n + s.beta + s.alpha, timeout=HANG_MS)
        got = page.evaluate(f"""(name) => {{
            window.__tensegrityPlaceLabels();  // placed now, from the state read below (the page plays on)
            const m = window.__viserMutable, st = window.__viserSceneTree.getState();
            const p = st[name].message.props.batched_positions;
            const flat = Array.from(ArrayBuffer.isView(p) ? new Float32Array(p.buffer, p.byteOffset,
                                                                             p.byteLength / 4) : p);
            m.camera.updateMatrixWorld();
            const r = m.canvas.getBoundingClientRect();
            const spans = Array.from(document.querySelectorAll('{layer} span'));
            return {{positions: flat, world: Array.from(m.nodeRefFromName[name].matrixWorld.elements),
                    view: Array.from(m.camera.matrixWorldInverse.elements),
                    proj: Array.from(m.camera.projectionMatrix.elements), rect: [r.left, r.top, r.width, r.height],
                    texts: spans.map(e => e.textContent), kinds: spans.map(e => e.dataset.kind),
                    at: spans.map(e => [parseFloat(e.style.left), parseFloat(e.style.top)])}};
        }}""", SCENE_NODES["nodes"])
        page.locator(f"#{LABELS_ID}").uncheck()
        page.wait_for_function(f"() => getComputedStyle(document.querySelector('{layer}')).display === 'none'",
                               timeout=HANG_MS)
    finally:
        page.close()
    expected = [f"n{i + 1}" for i in range(s.n)] + [f"b{k + 1}" for k in range(s.beta)] + \
        [f"s{k + 1}" for k in range(s.alpha)]
    assert sorted(got["texts"]) == sorted(expected)
    M, V, P = (np.asarray(got[k]).reshape(4, 4).T for k in ("world", "view", "proj"))
    X = np.vstack([np.asarray(got["positions"]).reshape(s.n, 3).T, np.ones(s.n)])
    clip = P @ V @ M @ X
    left, top, width, height = got["rect"]
    px = np.stack([left + (clip[0] / clip[3] + 1) / 2 * width, top + (1 - clip[1] / clip[3]) / 2 * height], axis=1)
    at = {t: xy for t, xy, k in zip(got["texts"], got["at"], got["kinds"]) if k == "nodes"}
    for i, label in enumerate(s.labels):
        assert np.hypot(*(np.asarray(at[label]) - px[i])) < 1.0, (label, at[label], px[i])


def test_labels_are_text_not_markup(tbar_run, tmp_path, browser):
    """A structure's labels are user text: a label that would close the script or open an element shows as
    that text in the labels overlay and runs nothing."""
    import dataclasses

    from structures.export.replay import LABELS_ID

    evil = '</script><script>window.__xss=1</script><img src=x onerror="window.__xss=2">'
    hostile = (evil,) + tuple(tbar_run.structure.labels[1:])
    run = dataclasses.replace(tbar_run, structure=tbar_run.structure.replace(labels=hostile))
    out = tmp_path / "hostile.html"
    write_replay_html(run, out, fps=5, max_frames=3)
    text = out.read_text()
    assert "window.__xss=1" in text  # the label is in the page, escaped ...
    assert "<script>window.__xss" not in text and "<img src=x" not in text  # ... never as markup
    page = _open(browser, out)
    try:
        page.locator(f"#{LABELS_ID}").check()
        page.wait_for_function(f"() => document.querySelectorAll('#{LABELS_ID}-layer span').length > 0",
                               timeout=HANG_MS)
        texts = page.evaluate(f"() => Array.from(document.querySelectorAll('#{LABELS_ID}-layer span'), "
                              f"e => e.textContent)")
        assert evil in texts
        assert page.evaluate("() => [window.__xss, document.querySelectorAll('img').length]") == [None, 0]
    finally:
        page.close()
