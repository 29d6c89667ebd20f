"""Videos people can open: the files of ``tensegrity export --video`` and of the studio's Export > Media
buttons play in real Chromium.

A tiny loopback http.server hands Chromium a page and the video; the page loads the file into a <video>
element (as a blob, so the frames are same-origin and readable), waits for readyState >= 2 (current
data), checks the decoded size, seeks to two frames and draws each into a canvas. Each decoded frame must
match the frame the renderer drew at that frame's time (the encode/decode round trip keeps the picture)
and the two frames must differ by far more than that round-trip error (the structure moved). With the
old 'mp4v' (MPEG-4 Part 2) files Chromium stayed at readyState 0 and the first wait failed.
"""

from __future__ import annotations

import base64
import dataclasses
import functools
import http.server
import threading
from pathlib import Path

import numpy as np
import pytest

from structures.export import video as V
from structures.formats import load_scenario
from structures.simulate import simulate
from tests.browser.conftest import HANG_MS, wait_until

pytestmark = [
    pytest.mark.browser,
    pytest.mark.filterwarnings("ignore:Queued a .* on a closed connection:UserWarning"),
]

ROOT = Path(__file__).resolve().parents[2]
W, H = 320, 240  # px
FPS = 30
FRAMES = (0, 4)  # frame 4 is t = 0.133 s, about half a period of the T-bar's 3.855 Hz oscillation

PAGE = """<!doctype html><html><body>
<video id="v" muted playsinline preload="auto"></video><canvas id="c"></canvas>
<script>
async function load(name) {
  const blob = await (await fetch(name)).blob();
  const v = document.getElementById("v");
  v.src = URL.createObjectURL(blob);
  await new Promise((ok, bad) => { v.onloadeddata = ok; v.onerror = () => bad(String(v.error && v.error.code)); });
  return {ready: v.readyState, w: v.videoWidth, h: v.videoHeight, duration: v.duration};
}
async function frameAt(t) {
  const v = document.getElementById("v");
  await new Promise(ok => { v.onseeked = ok; v.currentTime = t; });
  const c = document.getElementById("c");
  c.width = v.videoWidth; c.height = v.videoHeight;
  const g = c.getContext("2d", {willReadFrequently: true});
  g.drawImage(v, 0, 0);
  return Array.from(g.getImageData(0, 0, c.width, c.height).data);
}
</script></body></html>"""


@pytest.fixture(scope="module")
def tbar():
    """The T-bar free response (Sec. 2.8), 0.5 s, drawn with 5 cm bars (thick enough to see move)."""
    sc = load_scenario(ROOT / "assets" / "tbar_free.json").replace(duration=0.5)
    tr = simulate(sc.structure, **sc.simulate_kwargs())
    assert tr.ok
    return dataclasses.replace(tr, structure=tr.structure.replace(bar_radius=np.full(2, 0.05)))


@pytest.fixture
def site(tmp_path):
    """(folder, base URL) of a loopback http.server serving ``tmp_path``; stopped after the test."""
    (tmp_path / "index.html").write_text(PAGE)
    handler = functools.partial(_QuietHandler, directory=str(tmp_path))
    httpd = http.server.ThreadingHTTPServer(("127.0.0.1", 0), handler)
    thread = threading.Thread(target=httpd.serve_forever, daemon=True)
    thread.start()
    yield tmp_path, f"http://127.0.0.1:{httpd.server_address[1]}/"
    httpd.shutdown()
    httpd.server_close()
    thread.join()


class _QuietHandler(http.server.SimpleHTTPRequestHandler):
    def log_message(self, *args) -> None:  # no request lines in the test output
        pass


def _rgb(pixels: list[int]) -> np.ndarray:
    return np.asarray(pixels, dtype=np.int16).reshape(H, W, 4)[:, :, :3]


@pytest.mark.parametrize("name", ["run.mp4", "run.webm"])
def test_chromium_plays_the_video_and_its_frames_show_the_motion(tbar, site, browser, name):
    folder, url = site
    V.write_video(tbar, folder / name, width=W, height=H, fps=FPS)
    times = V.frame_times(tbar, FPS, 1.0)
    camera = V.make_camera(tbar, "iso", W, H)
    drawn = [V.render_frame(tbar, float(np.interp(times[f], tbar.t, np.arange(len(tbar.t)))), camera, W, H)
             [:, :, ::-1].astype(np.int16) for f in FRAMES]  # BGR -> RGB
    page = browser.new_page()
    try:
        page.set_default_timeout(HANG_MS)
        page.goto(url + "index.html")
        meta = page.evaluate("name => load(name)", name)
        assert meta["ready"] >= 2, meta  # HAVE_CURRENT_DATA: Chromium decodes it
        assert (meta["w"], meta["h"]) == (W, H)
        assert abs(meta["duration"] - len(times) / FPS) < 1.5 / FPS
        shown = [_rgb(page.evaluate("t => frameAt(t)", (f + 0.5) / FPS)) for f in FRAMES]
    finally:
        page.close()
    err = [float(np.abs(s - d).mean()) for s, d in zip(shown, drawn)]
    assert max(err) < 4.0, err  # mean per channel, 0-255: compression and YUV 4:2:0 only (measured 2.0-2.3)
    # where the renderer drew the structure in another place (measured 10 % of the pixels), each decoded
    # frame holds its own drawing, not the other one's
    moved = np.abs(drawn[1] - drawn[0]).sum(axis=2) > 120
    assert moved.mean() > 0.005, moved.mean()
    for k in (0, 1):
        own = np.abs(shown[k] - drawn[k]).sum(axis=2)[moved]
        other = np.abs(shown[k] - drawn[1 - k]).sum(axis=2)[moved]
        assert (own < other).mean() > 0.9, (k, (own < other).mean())


@pytest.mark.parametrize("button, codec", [("MP4", "h264"), ("WebM", "vp9")])
def test_the_studio_downloads_a_video_chromium_plays(open_tab, tmp_path, button, codec):
    """The studio's Export > Media buttons: after a Run, the download is H.264 / VP9 (yuv420p) at the
    panel's 960 x 540, and Chromium (the tab that downloaded it) plays it."""
    import av

    tab = open_tab()
    page, session = tab.page, tab.session
    tab.button("Run (restart)").click()
    wait_until(lambda: session.trajectory() is not None and len(session.trajectory().t) > 10,
               what="a run to export")
    tab.open_folder("Export")
    with page.expect_download(timeout=HANG_MS) as dl:
        page.get_by_role("button", name=button, exact=True).click()
    path = tmp_path / dl.value.suggested_filename
    dl.value.save_as(path)
    assert path.name == f"run.{button.lower()}"
    with av.open(str(path)) as c:
        (stream,) = c.streams.video
        assert (stream.codec_context.name, stream.codec_context.pix_fmt) == (codec, "yuv420p")
        assert (stream.codec_context.width, stream.codec_context.height) == (960, 540)
    # played by the tab's own Chromium: the bytes as a blob in a <video>
    data = base64.b64encode(path.read_bytes()).decode("ascii")
    meta = page.evaluate("""async (b64) => {
        const v = document.createElement("video");
        v.muted = true;
        v.src = URL.createObjectURL(new Blob([Uint8Array.from(atob(b64), c => c.charCodeAt(0))]));
        await new Promise((ok, bad) => {
            v.onloadeddata = ok;
            v.onerror = () => bad(String(v.error && v.error.code));
        });
        return [v.readyState, v.videoWidth, v.videoHeight];
    }""", data)
    assert meta[0] >= 2 and meta[1:] == [960, 540], meta
