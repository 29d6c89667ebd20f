"""A viewer's playback in real headless Chromium, on the 2D D-bar (free response, four free nodes): one
frame forward and back (buttons and Shift+arrows) moves the page's nodes by exactly one sample; loop starts
the playback again at t = 0; the ghost shows the previous run's nodes at the time shown; a push dragged
with the gizmo acts on the node as F = k (x_gizmo - x_node) says (at every pushed sample the gizmo was
where the recorded force points to, the run replayed from that force through the library gives the same
states, and the free-floating D-bar's momentum is the push's impulse); the plots' CSV downloads equal what
the page plots; the screenshot is a PNG of the canvas's size."""

from __future__ import annotations

import csv
import io

import numpy as np
import pytest

from structures import presets
from structures.simulate import LiveRun, initial_state

from .conftest import HANG_MS, wait_until

pytestmark = [
    pytest.mark.browser,
    pytest.mark.filterwarnings("ignore:Queued a .* on a closed connection:UserWarning"),
]

DT = 0.01


def _dbar_tab(open_tab, duration: float = 0.6, velocities: float = 0.0):
    """A tab on the D-bar, free response of ``duration`` s, its nodes started at ``velocities`` m/s in y
    (opposite at the two ends of each bar's pair, so that the D-bar breathes)."""
    tab = open_tab()
    s = presets.build("dbar")
    run = {"duration": duration, "dt": DT, "closed_loop": False}
    if velocities:
        run["initial_velocities"] = _breathing(s, velocities)
    tab.session.set_design(s, None, "the D-bar", run=run)
    wait_until(lambda: tab.node_positions().shape[0] == s.n, what="the D-bar drawn")
    return tab


def _breathing(s, v: float) -> np.ndarray:
    V = np.zeros((3, s.n))
    V[1] = v * np.sign(s.N[1] - s.N[1].mean())
    return V


def _run_to_end(tab) -> None:
    """Press Run and wait until that run (not an earlier one) is computed and played to its end."""
    session, before = tab.session, tab.session.live
    tab.button("Run (restart)").click()
    wait_until(lambda: session.live is not before and session.sim_status == "done" and not session.playing,
               what="the run to end")


def _page_shows(tab, N: np.ndarray) -> bool:
    return np.allclose(tab.node_positions(), N.T, atol=1e-5)


# ============================================================================ step and loop
def test_step_forward_and_back_moves_the_page_by_one_sample(open_tab):
    tab = _dbar_tab(open_tab, velocities=0.4)
    session = tab.session
    _run_to_end(tab)
    session.seek(0.2)
    live = session.live
    k = session.frame_index()
    assert k == 20
    wait_until(lambda: _page_shows(tab, live.N_samples[k]), what="the frame at 0.2 s")
    assert not np.allclose(live.N_samples[k], live.N_samples[k + 1], atol=1e-4)  # consecutive frames differ
    tab.button("forward").click()
    wait_until(lambda: session.frame_index() == k + 1, what="one frame forward")
    wait_until(lambda: _page_shows(tab, live.N_samples[k + 1]), what="the page one frame on")
    tab.button("back").click()
    tab.button("back").click()
    wait_until(lambda: session.frame_index() == k - 1, what="two frames back")
    wait_until(lambda: _page_shows(tab, live.N_samples[k - 1]), what="the page two frames back")
    assert not session.playing and session.play_t == pytest.approx((k - 1) * DT, abs=1e-12)
    # the keyboard: Shift+Right, Shift+Left (viser's command hotkeys), with the focus on the canvas
    tab.page.mouse.click(300, 700)
    tab.page.keyboard.press("Shift+ArrowRight")
    wait_until(lambda: session.frame_index() == k, what="Shift+Right: one frame forward")
    tab.page.keyboard.press("Shift+ArrowLeft")
    wait_until(lambda: session.frame_index() == k - 1, what="Shift+Left: one frame back")
    wait_until(lambda: _page_shows(tab, live.N_samples[k - 1]), what="the page back there")


def test_loop_starts_the_playback_again_at_t_0(open_tab):
    tab = _dbar_tab(open_tab, duration=0.5, velocities=0.4)
    session = tab.session
    drawn: list[int] = []
    session.view.frame_listeners.append(lambda N: drawn.append(session.frame_index()))
    tab.page.get_by_label("loop", exact=True).check()
    wait_until(lambda: session.loop, what="loop on")
    tab.button("Run (restart)").click()
    last = 50  # 0.5 s at 0.01 s: samples 0 .. 50

    def wrapped() -> bool:
        seen = list(drawn)
        return last in seen and 0 in seen[seen.index(last):]

    wait_until(wrapped, what="the frame at the end, then the one at t = 0")
    assert session.playing  # and it goes on
    tab.page.get_by_label("loop", exact=True).uncheck()
    wait_until(lambda: not session.playing, what="without loop the playback stops at the end")
    assert session.frame_index() == last


# ============================================================================ the previous run's ghost
def _ghost_nodes(tab) -> np.ndarray | None:
    p = tab.props("/previous_run/nodes", "points")
    return None if p is None or not p["points"] else np.asarray(p["points"], dtype=float).reshape(-1, 3)


def _drawn(tab, name: str) -> bool:
    """Whether the page draws scene node ``name`` (mounted and visible)."""
    return bool(tab.page.evaluate("(n) => { const o = window.__viserMutable.nodeRefFromName[n]; "
                                  "return !!o && o.visible; }", name))


def test_the_ghost_shows_the_previous_runs_nodes_at_the_same_time(open_tab):
    tab = _dbar_tab(open_tab, velocities=0.4)
    session = tab.session
    _run_to_end(tab)
    first = session.live
    session.run_settings["initial_velocities"] = _breathing(session.structure, -0.4)  # the other way
    tab.page.get_by_label("ghost of the previous run", exact=True).check()
    _run_to_end(tab)
    assert session.previous is first
    assert wait_until(lambda: _drawn(tab, "/previous_run/nodes"), what="the ghost drawn")
    for t in (0.3, 0.5):
        session.seek(t)
        k = session.frame_index()
        assert not np.allclose(first.N_samples[k], session.live.N_samples[k], atol=1e-3)  # two runs apart
        wait_until(lambda: _ghost_nodes(tab) is not None and np.allclose(_ghost_nodes(tab), first.N_samples[k].T,
                                                                         atol=1e-6),
                   what=f"the ghost at the previous run's nodes at t = {t}")
        assert _page_shows(tab, session.live.N_samples[k])  # the design at this run's
        members = tab.array("/previous_run/members", "points", 3).reshape(-1, 2, 3)
        s = session.structure
        assert np.allclose(members[:s.beta, 0], first.N_samples[k][:, s.bars[:, 0]].T, atol=1e-6)
    tab.page.get_by_label("ghost of the previous run", exact=True).uncheck()
    wait_until(lambda: not _drawn(tab, "/previous_run/nodes") and not _drawn(tab, "/previous_run/members"),
               what="the ghost hidden")


# ============================================================================ push
def _drag_gizmo_x(tab, name: str, pixels: float) -> None:
    """Drag the gizmo ``name``'s x arrow by ``pixels`` along its screen direction, slowly (the run goes on)."""
    c, tip = tab.to_pixels(name, np.array([[0.0, 0, 0], [0.3, 0, 0]]))
    d = (tip - c) / np.linalg.norm(tip - c)
    grab = c + d * 0.75 * np.linalg.norm(tip - c) * (0.4 / 0.3) * 0.6  # on the arrow's shaft (scale 0.4)
    tab.page.mouse.move(*grab)
    tab.page.mouse.down()
    for f in np.linspace(0, 1, 25)[1:]:
        tab.page.mouse.move(*(grab + d * pixels * f))
    tab.page.mouse.up()


def _camera_settled(tab) -> None:
    """Wait until the studio's refreshers have run twice (the view frames a new run there) and the page's
    camera stands still: a camera moving under a drag would move the gizmo with it."""
    cycles: list[int] = []
    tab.app.contexts[tab.client_id].refreshers.append(lambda: cycles.append(1))
    wait_until(lambda: len(cycles) >= 2, what="two refresh cycles")
    for _ in range(3):
        wait_until(tab.camera_still, what="the camera to stand still")


def test_a_push_with_the_gizmo_moves_the_node_as_the_recorded_force_says(open_tab):
    tab = _dbar_tab(open_tab, duration=4.0)
    session, page = tab.session, tab.page
    s = session.structure
    j = s.n - 1
    assert session.push_stiffness() == pytest.approx(s.total_mass * (2 * np.pi) ** 2)  # 1 Hz on the whole mass
    tab.choose("push node", f"n{j + 1}")
    box = page.get_by_label("push k (N/m)", exact=True)
    box.fill("0.5")  # a soft spring: the D-bar stays in the framed box (the view would zoom out under the drag)
    box.press("Enter")
    page.get_by_label("push tool (drag the gizmo)", exact=True).check()
    wait_until(lambda: tab.mounted("/push/gizmo") and session.push_mode, what="the push gizmo")
    asked: list[tuple[int, np.ndarray, float]] = []  # what the gizmo asked for: node, anchor (m), k (N/m)
    pull = session.pull
    session.pull = lambda node, anchor, k: (asked.append((node, np.array(anchor), k)), pull(node, anchor, k))[1]
    tab.choose("speed", "0.1x")  # time to drag while it runs
    tab.button("Run (restart)").click()
    wait_until(lambda: session.computing and session.computed_t() > 0.02, what="the run under way")
    _camera_settled(tab)
    _drag_gizmo_x(tab, "/push/gizmo", 100.0)
    wait_until(lambda: session.live.push_steps, what="the push recorded")
    wait_until(lambda: session.live.pull is None, what="the spring let go at the drag's end")
    tab.choose("speed", "4x")
    wait_until(lambda: session.sim_status == "done" and not session.playing, what="the run to end")
    live = session.live
    F = live.arrays()["push_force"]
    N = live.arrays()["N"]
    pushed = np.flatnonzero(F.any(axis=(1, 2)))
    assert len(pushed) >= 2 and {a[0] for a in asked} == {j} and {a[2] for a in asked} == {0.5}
    assert not np.delete(F[pushed], j, axis=2).any()  # on the chosen node alone
    # F = k (x_gizmo - x_node): at every pushed sample x_node + F / k is a position the page's gizmo reported
    anchors = np.array([a[1] for a in asked])
    for m in pushed:
        at = N[m][:, j] + F[m][:, j] / 0.5
        assert np.abs(anchors - at).max(axis=1).min() < 1e-9, (m, at)
    x0 = s.N[:, j]
    assert np.allclose(anchors[:, 1:], x0[1:], atol=1e-6)  # dragged along the x arrow only ...
    assert anchors[:, 0].max() - x0[0] > 0.05  # ... towards +x
    # the push is drawn as a line from the node to the spring's other end (node + F / k)
    session.seek(float(live.t[pushed[-1]]))
    m = session.frame_index()
    want = np.stack([N[m][:, j], N[m][:, j] + F[m][:, j] / 0.5])
    assert m == pushed[-1]
    wait_until(lambda: np.allclose(tab.array("/push/line", "points", 3), want, atol=1e-5), what="the push line")
    # the run replayed through the library with the recorded force gives the same states ...
    dyn = live.dyn
    N0, Nd0 = initial_state(dyn, None, None, [])
    replay = LiveRun(dyn, None, N0, Nd0, DT, horizon=session.horizon, forces=F)
    replay.advance(session.horizon)
    assert np.allclose(replay.arrays()["N"], N, rtol=0, atol=1e-12)
    # ... and the D-bar (free-floating, at rest without the push) took up the push's impulse: its momentum
    # is dt times the sum of the forces held over the steps (Newton; the strings and bars are internal)
    traj = session.trajectory()
    impulse = DT * F[:-1].sum(axis=(0, 2))
    assert impulse[0] > 1e-3 and np.allclose(traj.momentum[-1], impulse, rtol=1e-6, atol=1e-9)
    plain = LiveRun(dyn, None, N0, Nd0, DT, horizon=session.horizon)
    plain.advance(session.horizon)
    assert np.abs(plain.trajectory().momentum).max() < 1e-9


# ============================================================================ plots and downloads
_UPLOT_JS = """(title) => {
    const reg = (window.__viserTestpoints || {}).uplots || {};
    for (const k of Object.keys(reg)) {
        const c = reg[k].chart;
        const el = c.root.querySelector('.u-title');
        if (el && el.textContent === title) return c.data.map(a => Array.from(a, v => v === null ? NaN : v));
    }
    return null;
}"""


def _plotted(tab, title: str) -> np.ndarray | None:
    data = tab.page.evaluate(_UPLOT_JS, title)
    return None if data is None else np.array(data, dtype=float).T


def _download_csv(tab, tmp_path, plot: str) -> tuple[list[str], np.ndarray]:
    tab.choose("CSV of", plot)
    with tab.page.expect_download(timeout=HANG_MS) as dl:
        tab.button("Download plot CSV").click()
    path = tmp_path / dl.value.suggested_filename
    dl.value.save_as(path)
    rows = list(csv.reader(io.StringIO(path.read_text())))
    return rows[0], np.array(rows[1:], dtype=float)


def test_the_plots_csv_is_what_the_page_plots(open_tab, tmp_path):
    tab = _dbar_tab(open_tab, velocities=0.4)
    session = tab.session
    tab.open_folder("Plots")
    tab.choose("string", "s2")
    _run_to_end(tab)
    s = session.structure
    T = len(session.live.t)
    for title, columns in (("string tension", 2), ("energy", 4)):
        wait_until(lambda: (p := _plotted(tab, title)) is not None and p.shape == (T, columns),
                   what=f"the {title} plot of the whole run")
        header, table = _download_csv(tab, tmp_path, title)
        assert header[0] == "t (s)" and len(header) == columns
        assert np.array_equal(table, _plotted(tab, title), equal_nan=True)  # the numbers the page plots
    header, table = _download_csv(tab, tmp_path, "string tension")
    assert header[1].startswith("s2 (")
    traj = session.trajectory()
    unit = header[1].split("(")[1].rstrip(")")
    scale = {"N": 1.0, "mN": 1e3, "kN": 1e-3}[unit]
    assert np.allclose(table[:, 1], traj.tension[:, 1] * scale, rtol=1e-9, atol=1e-12)  # string 2's tension
    header, table = _download_csv(tab, tmp_path, "energy")
    assert [h.split(" (")[0] for h in header] == ["t", "kinetic", "potential", "total"]
    unit = header[3].split("(")[1].rstrip(")")
    scale = {"J": 1.0, "mJ": 1e3, "µJ": 1e6, "kJ": 1e-3}[unit]
    assert np.allclose(table[:, 3], traj.energy * scale, rtol=1e-9, atol=1e-12)  # the trajectory's energy
    assert np.allclose(table[:, 1], traj.kinetic * scale, rtol=1e-9, atol=1e-12)
    assert s.alpha == 2


def test_the_screenshot_is_a_png_of_the_canvas_size(open_tab, tmp_path):
    import cv2

    tab = _dbar_tab(open_tab)
    with tab.page.expect_download(timeout=HANG_MS) as dl:
        tab.button("Screenshot (PNG)").click()
    path = tmp_path / dl.value.suggested_filename
    dl.value.save_as(path)
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and path.suffix == ".png"
    img = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
    w, h = tab.page.evaluate("() => { const c = window.__viserMutable.canvas; "
                             "return [c.clientWidth, c.clientHeight]; }")
    assert img.shape[:2] == (h, w)
    drawn = img[:, :, 3] > 0 if img.shape[2] == 4 else np.ones(img.shape[:2], bool)
    assert drawn.any()  # the design is in it


def test_a_newcomer_sees_run_and_the_objectives_first(open_tab):
    """The panel's order on a fresh tab: the Structure, then the Simulation with Run on the first screen
    (no scrolling: the page shows the button at its centre), the Objectives before the editing tools."""
    tab = open_tab()
    run = tab.button("Run (restart)")
    run.wait_for(timeout=HANG_MS)
    box = run.bounding_box()
    on_top = tab.page.evaluate("([x, y]) => { const e = document.elementFromPoint(x, y); "
                               "return !!e && !!e.closest('button') && e.closest('button').textContent; }",
                               [box["x"] + box["width"] / 2, box["y"] + box["height"] / 2])
    assert on_top == "Run (restart)", (box, on_top)
    y = {name: tab.page.get_by_text(name, exact=True).first.bounding_box()["y"]
         for name in ("Structure", "Simulation", "Objectives", "Loads and start", "Diagnostics", "Edit", "Compose")}
    assert sorted(y, key=y.get) == ["Structure", "Simulation", "Objectives", "Loads and start", "Diagnostics",
                                    "Edit", "Compose"], y
