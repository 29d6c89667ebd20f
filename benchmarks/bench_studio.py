"""The studio's frame costs: server side per frame, and what a headless browser receives during a run.

Run:  python benchmarks/bench_studio.py        (needs /usr/bin/chromium and playwright)

1. Server side: ``Session.draw()`` for the T2D1 arm with a browser tab connected (so every frame is
   serialised and queued for a real client), over 200 frames of a computed run (the arrays change every
   frame, nothing is skipped as unchanged). Median and 90th percentile; target <= 2 ms.
2. Client side: a closed-loop run of the arm (60 s horizon, so it is still computing throughout) played at
   1x; in the page a requestAnimationFrame poll counts how often the nodes' ``batched_positions`` object in
   viser's scene tree is replaced (a new frame received), over 5 s; also the page's own animation-frame
   rate (the software-rendering ceiling on a machine without a GPU).
3. Whether the simulation stays ahead of the playback at 30 fps: sampled 10 times a second during (2),
   the lead computed_t - play_t, and the simulation's real-time factor.
"""

from __future__ import annotations

import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from studio.app import Studio

CHROMIUM = "/usr/bin/chromium"
ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
        "--disable-background-networking", "--disable-component-update", "--disable-sync"]

POLL_JS = """() => {
    const st = { changes: 0, frames: 0, last: null, t0: performance.now() };
    window.__bench = st;
    const tick = () => {
        const n = window.__viserSceneTree.getState()['/design/nodes'];
        const p = n && n.message.props.batched_positions;
        if (st.last !== null && p !== st.last) st.changes += 1;
        st.last = p;
        st.frames += 1;
        requestAnimationFrame(tick);
    };
    requestAnimationFrame(tick);
}"""


def wait_until(cond, timeout: float, what: str):
    end = time.monotonic() + timeout
    while not (v := cond()):
        if time.monotonic() > end:
            raise RuntimeError(f"timed out waiting for {what}")
        time.sleep(0.05)
    return v


def _frame_times(session, n_frames: int, count: int = 200) -> list[float]:
    """Sorted wall times (ms) of ``count`` Session.draw() calls, each on a different frame of the run."""
    times = []
    for i in range(count):
        session.play_t = (i * 3 % n_frames) * session.live.dt
        t0 = time.perf_counter()
        session.draw()
        times.append((time.perf_counter() - t0) * 1e3)
    return sorted(times)


def main() -> None:
    from playwright.sync_api import sync_playwright

    app = Studio(port=0, workspace=tempfile.mkdtemp(prefix="bench-studio-"), light=True)
    try:
        with sync_playwright() as p:
            browser = p.chromium.launch(executable_path=CHROMIUM, headless=True, args=ARGS)
            page = browser.new_page(viewport={"width": 1280, "height": 900})
            page.goto(app.url)
            page.wait_for_function("() => !!(window.__viserMutable && window.__viserMutable.canvas"
                                   " && window.__viserMutable.nodeRefFromName['/design/nodes'])", timeout=60000)
            (cid,) = wait_until(lambda: list(app.sessions), 15, "the session")
            session = app.sessions[cid]
            s = session.structure
            print(f"design: {s.name}: {s.n} nodes, {s.beta} bars, {s.alpha} strings")

            # -- 1. server side, 200 frames of a computed 5 s run --------------------------------------
            session.start()
            session.pause()
            wait_until(lambda: not session.computing, 120, "the 5 s run")
            time.sleep(0.3)
            n_frames = len(session.live.t)
            times = _frame_times(session, n_frames)
            print(f"server: Session.draw() with a client connected, 200 frames: median {statistics.median(times):.3f} ms, "
                  f"p90 {times[179]:.3f} ms, max {times[-1]:.3f} ms  (target <= 2 ms)")
            time.sleep(0.5)

            # -- 1b. the same with the viewer's aids on: a load on every free node (arrows that follow each
            # frame) and the previous run's ghost (the second of two runs shown over the first)
            free = [i for i in range(s.n) if i not in s.pinned]
            W = np.zeros((3, s.n))
            W[2, free] = -1.0
            session.set_run_fields({"external_forces": W}, "a load on every free node")
            for _ in range(2):
                session.start()
                session.pause()
                wait_until(lambda: not session.computing, 120, "a 5 s run")
            page.get_by_label("ghost of the previous run", exact=True).check()
            wait_until(lambda: page.evaluate("() => !!window.__viserMutable.nodeRefFromName['/previous_run/members']"),
                       30, "the ghost")
            times = _frame_times(session, n_frames)
            print(f"server: the same with {len(free)} load arrows and the previous run's ghost: median "
                  f"{statistics.median(times):.3f} ms, p90 {times[179]:.3f} ms, max {times[-1]:.3f} ms")
            page.get_by_label("ghost of the previous run", exact=True).uncheck()
            session.set_run_fields({"external_forces": None}, "no loads")
            time.sleep(0.5)

            # -- 2. and 3. a 60 s closed-loop run played at 1x ----------------------------------------
            session.run_settings.update(duration=60.0)
            page.evaluate(POLL_JS)
            page.wait_for_timeout(1000)
            idle = page.evaluate("() => ({frames: window.__bench.frames, ms: performance.now() - window.__bench.t0})")
            idle_fps = idle["frames"] / (idle["ms"] / 1e3)  # the page's frame rate before the run
            page.evaluate("() => { window.__bench.changes = 0; window.__bench.frames = 0;"
                          " window.__bench.t0 = performance.now(); }")
            session.start()
            t_start = time.perf_counter()
            samples = []
            while time.perf_counter() - t_start < 5.0:
                samples.append((time.perf_counter() - t_start, session.play_t, session.computed_t(),
                                session.computing, session._wall_rate))
                time.sleep(0.1)
            st = page.evaluate("() => ({changes: window.__bench.changes, frames: window.__bench.frames,"
                               " ms: performance.now() - window.__bench.t0})")
            secs = st["ms"] / 1e3
            print(f"client: {st['changes'] / secs:.1f} node-position updates received per second over {secs:.1f} s "
                  f"(server plays at 30 fps); page animation frames {st['frames'] / secs:.1f}/s "
                  f"(idle before the run: {idle_fps:.1f}/s)")
            arr = np.array([(a, b, c, float(d), e) for a, b, c, d, e in samples])
            lead = arr[2:, 2] - arr[2:, 1]
            computing = arr[:, 3].astype(bool)
            rates = arr[arr[:, 4] > 0, 4]
            print(f"simulation: computing throughout: {bool(computing.all())}; computed {arr[-1, 2]:.2f} s of "
                  f"simulated time in {arr[-1, 0]:.1f} s wall; playback at {arr[-1, 1]:.2f} s; lead "
                  f"computed - played: min {lead.min():.2f} s, final {lead[-1]:.2f} s; real-time factor "
                  f"median {np.median(rates):.1f}x (min {rates.min():.1f}x)")
            print("simulation stays ahead of real time while playing: "
                  f"{'yes' if lead.min() > 0 and np.median(rates) > 1.0 else 'NO'}")
            session.stop()
            browser.close()
    finally:
        app.stop()


if __name__ == "__main__":
    main()
