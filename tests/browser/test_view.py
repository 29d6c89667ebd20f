"""The studio's view in real headless Chromium: every design opens framed in the part of the canvas left of
the control panel (the arm stowed, T_3D_1 with k = 3, the planar T-bar face-on), on a preset change too;
the View panel's buttons turn the camera as named; the labels, the grid and the triad are there when asked
for. Positions are projected with the page's own camera (``__viserMutable.camera``), and each framed view
is saved as a small PNG in benchmarks/screens/.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from structures import presets

from .conftest import wait_until

pytestmark = [pytest.mark.browser,
              pytest.mark.filterwarnings("ignore:Queued a .* on a closed connection:UserWarning")]

_PANEL_JS = """() => {
    const canvas = window.__viserMutable.canvas.getBoundingClientRect();
    let left = canvas.right;
    for (const e of document.querySelectorAll('.mantine-Paper-root')) {
        const r = e.getBoundingClientRect();
        if (r.width > 200 && r.height > 300 && r.left > canvas.left + canvas.width / 2) left = Math.min(left, r.left);
    }
    return [canvas.left, canvas.top, left, canvas.bottom];
}"""


def visible_area(tab) -> tuple[float, float, float, float]:
    """(left, top, right, bottom) page pixels of the canvas not covered by the control panel."""
    return tuple(tab.page.evaluate(_PANEL_JS))


def nodes_inside(tab, margin: float = 2.0) -> bool:
    """Whether every node of the design (as the browser holds it) projects inside the visible area."""
    left, top, right, bottom = visible_area(tab)
    px = tab.to_pixels("/design/nodes", tab.node_positions())
    return bool(np.all(px[:, 0] >= left + margin) and np.all(px[:, 0] <= right - margin)
                and np.all(px[:, 1] >= top + margin) and np.all(px[:, 1] <= bottom - margin))


def spread(tab) -> tuple[float, float]:
    """Width and height, px, the design's nodes and its targets (when shown) take on the page."""
    px = tab.to_pixels("/design/nodes", tab.node_positions())
    if tab.session.rest_reference() is not None and tab.mounted("/design/targets"):
        ghosts = tab.array("/design/targets", "batched_positions", 3)
        px = np.concatenate([px, tab.to_pixels("/design/targets", ghosts)])
    return float(np.ptp(px[:, 0])), float(np.ptp(px[:, 1]))


def save_screen(tab, name: str) -> np.ndarray:
    """The visible canvas (h, w, 3) RGB; saved at half size as NAME.png in the folder the environment
    variable TENSEGRITY_SCREENS names (``TENSEGRITY_SCREENS=benchmarks/screens`` refreshes the committed ones),
    so that a test run leaves the tree as it was."""
    import os

    import cv2

    left, top, right, bottom = visible_area(tab)
    img = tab.canvas_shot()[int(top):int(bottom), int(left):int(right)]
    if not os.environ.get("TENSEGRITY_SCREENS"):
        return img
    folder = Path(os.environ["TENSEGRITY_SCREENS"])
    folder.mkdir(parents=True, exist_ok=True)
    small = cv2.resize(img, (img.shape[1] // 2, img.shape[0] // 2), interpolation=cv2.INTER_AREA)
    cv2.imwrite(str(folder / f"{name}.png"), small[:, :, ::-1])
    return img


def framed(tab, what: str) -> None:
    """Wait until the design is framed: inside the visible area and filling a good part of it."""
    left, top, right, bottom = visible_area(tab)
    wait_until(lambda: nodes_inside(tab) and max(spread(tab)[0] / (right - left), spread(tab)[1] / (bottom - top))
               > 0.5, what=f"{what} framed in the canvas left of the panel")


def _shown(tab, n: int) -> bool:
    return tab.node_positions().shape[0] == n


def test_the_stowed_arm_opens_framed(open_tab):
    tab = open_tab()
    s = tab.session.structure
    assert s.name.startswith("T2D1 robotic arm, stowed")
    framed(tab, "the stowed arm")
    # its targets too: the ghosts project inside the visible area
    ghosts = tab.array("/design/targets", "batched_positions", 3)
    left, top, right, bottom = visible_area(tab)
    gp = tab.to_pixels("/design/targets", ghosts)
    assert np.all((gp[:, 0] > left) & (gp[:, 0] < right) & (gp[:, 1] > top) & (gp[:, 1] < bottom))
    img = save_screen(tab, "arm_stowed_framed")
    assert (img.min(axis=2) < 200).sum() > 2000  # the structure is drawn, not only the grid


def test_t3d1_k3_is_framed_when_it_replaces_the_arm(open_tab):
    tab = open_tab()
    framed(tab, "the arm")
    s = presets.build("tkd1", {"k": 3, "dim": 3})
    tab.session.set_design(s, None, "preset tkd1")  # what the T_kD_1 widgets do
    wait_until(lambda: _shown(tab, s.n), what="T_3D_1 in the browser")
    framed(tab, "T_3D_1 (k = 3)")
    save_screen(tab, "t3d1_k3_framed")


def test_the_2d_tbar_is_seen_face_on_after_the_preset_change(open_tab):
    tab = open_tab()
    framed(tab, "the arm")
    tab.choose("Preset", "T-bar 2D (Sec. 2.8)")
    s = wait_until(lambda: tab.session.structure if tab.session.structure.n == 4 else None, what="the T-bar")
    assert np.ptp(s.N[2]) == 0  # planar in z = 0
    wait_until(lambda: _shown(tab, 4), what="the T-bar in the browser")
    framed(tab, "the T-bar")
    # face-on: the screen shows x to the right and y up in the same proportions as the design (a grazing
    # view would squash one of them)
    px = tab.to_pixels("/design/nodes", tab.node_positions())
    w, h = np.ptp(px, axis=0)
    assert w / h == pytest.approx(np.ptp(s.N[0]) / np.ptp(s.N[1]), rel=0.03)
    save_screen(tab, "tbar_2d_face_on")


_CAMERA_AXES_JS = """() => {
    const m = window.__viserMutable, cam = m.camera, obj = m.nodeRefFromName['/design/nodes'];
    obj.updateWorldMatrix(true, false);
    cam.updateMatrixWorld();
    const inv = obj.matrixWorld.clone().invert(), V = cam.position.constructor;
    const col = (k) => new V().setFromMatrixColumn(cam.matrixWorld, k).transformDirection(inv).toArray();
    return [col(0), col(1), col(2).map((v) => -v)];
}"""


def camera_axes(tab) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The page camera's screen-right, screen-up and viewing directions in the design's (world) frame."""
    r, u, f = (np.asarray(v) for v in tab.page.evaluate(_CAMERA_AXES_JS))
    return r, u, f


@pytest.mark.parametrize("button,forward", [("top", (0, 0, -1)), ("front", (0, 1, 0)), ("side", (-1, 0, 0)),
                                            ("iso", (-1, 1, -1))])
def test_view_buttons_turn_the_camera_as_named(open_tab, button, forward):
    """top looks down -z (x to the right, y up on screen), front along +y, side along -x, iso from
    (+x, -y, +z); each keeps the design framed, z up on screen for the side views."""
    tab = open_tab()
    framed(tab, "the arm")
    want = np.asarray(forward, dtype=float) / np.linalg.norm(forward)
    tab.button(button).click()
    wait_until(lambda: camera_axes(tab)[2] @ want > 0.999, what=f"the {button} view")
    framed(tab, f"the arm in the {button} view")
    right, up, _ = camera_axes(tab)
    if button == "top":
        assert right @ [1, 0, 0] > 0.999 and up @ [0, 1, 0] > 0.999
    else:
        assert up @ [0, 0, 1] > 0.7 and abs(right[2]) < 1e-6  # z up, the horizon level
    save_screen(tab, f"arm_{button}")


def in_tree(tab, name: str) -> bool:
    """Whether the page's scene tree holds node ``name`` (labels are drawn as HTML, not three.js objects)."""
    return tab.props(name, "text") is not None


def test_labels_grid_and_triad_toggle(open_tab):
    tab = open_tab()
    s = tab.session.structure
    wait_until(lambda: tab.mounted("/view/grid") and tab.mounted("/view/axes"), what="the grid and the triad")
    assert not in_tree(tab, "/design/labels/n1")
    labels = tab.page.get_by_label("Labels n1.., b1.., s1..")
    labels.check()
    names = ["n1", f"n{s.n}", "b1", f"b{s.beta}", "s1", f"s{s.alpha}"]
    wait_until(lambda: all(in_tree(tab, f"/design/labels/{n}") for n in names), what="the labels")
    assert not in_tree(tab, f"/design/labels/n{s.n + 1}") and not in_tree(tab, "/design/labels/n0")
    assert tab.props("/design/labels/n5", "text")["text"] == "n5"
    # n5 is at node index 4, b1 at bar 0's midpoint (the label's position, as the page holds it)
    # where the server put them: n5 at node index 4, b1 at bar 0's midpoint, s1 at string 0's
    at = {h.name.rsplit("/", 1)[1]: np.asarray(h.position) for h in tab.session.view._labels}
    assert np.allclose(at["n5"], s.N[:, 4], atol=1e-6)
    assert np.allclose(at["b1"], s.N[:, s.bars[0]].mean(axis=1), atol=1e-6)
    assert np.allclose(at["s1"], s.N[:, s.strings[0]].mean(axis=1), atol=1e-6)
    labels.uncheck()
    wait_until(lambda: not in_tree(tab, "/design/labels/n1"), what="the labels removed")
    tab.page.get_by_label("Ground grid").uncheck()
    wait_until(lambda: tab.page.evaluate("() => !window.__viserMutable.nodeRefFromName['/view/grid'].visible"),
               what="the grid hidden")


_CAMERA_AND_CENTROID_JS = """() => {
    const m = window.__viserMutable, cam = m.camera, obj = m.nodeRefFromName['/design/nodes'];
    obj.updateWorldMatrix(true, false);
    const inv = obj.matrixWorld.clone().invert();
    const p = cam.position.clone().applyMatrix4(inv).toArray();
    const P = window.__viserSceneTree.getState()['/design/nodes'].message.props.batched_positions;
    const c = [0, 0, 0], n = P.length / 3;
    for (let i = 0; i < n; i++) for (let k = 0; k < 3; k++) c[k] += P[3 * i + k] / n;
    return [p, c];
}"""


def test_follow_mode_moves_the_camera_with_the_design_and_a_run_is_framed(open_tab):
    tab = open_tab()
    session = tab.session
    # a T-bar drifting along x at 0.5 m/s: it moves without changing its shape, so following keeps it framed
    # (a design that grows out of its frame makes the view zoom out: test_a_swinging_pendulum_stays_in_view)
    s = presets.build("tbar")
    V = np.zeros((3, s.n))
    V[0] = 0.5
    session.set_design(s, None, "drifting T-bar", run={"initial_velocities": V, "closed_loop": False,
                                                       "duration": 5.0})
    wait_until(lambda: _shown(tab, s.n), what="the T-bar drawn")
    framed(tab, "the T-bar")
    tab.page.get_by_label("Follow the design in playback").check()
    wait_until(lambda: session.view.frame_listeners and tab.page.get_by_label(
        "Follow the design in playback").is_checked(), what="follow mode on")
    # the user looks away; a run's start frames the design (at rest, with its targets) again
    from studio.framing import Pose
    from studio.panels.view import apply_pose

    apply_pose(tab.client, Pose(np.array([300.0, -300.0, 200.0]), np.zeros(3), np.array([0, 0, 1.0])))
    wait_until(lambda: max(spread(tab)) < 50, what="the design a speck far away")
    before = session.live

    def run_started() -> bool:  # a click the page lost (a loaded machine) is tried again; one that arrived is not
        if session.live is not before and session.live is not None:
            return True
        tab.button("Run (restart)").click()
        try:
            wait_until(lambda: session.live is not before and session.live is not None, timeout=10.0,
                       what="the run to start")
        except AssertionError:
            return False
        return True

    wait_until(run_started, what="the run started by the click")
    # framed again: the camera glides back. Held still meanwhile (a loaded machine plays the drift on while the
    # page is slow to glide, and the follow below is a test of its own); then played on
    session.pause()
    framed(tab, "the run")
    session.play()
    wait_until(lambda: session.play_t > 0.3, what="the run playing")
    # while it plays, the camera moves with the design's centroid (both read from the page)
    cam0, c0 = (np.asarray(v) for v in tab.page.evaluate(_CAMERA_AND_CENTROID_JS))

    def moved():
        cam, c = (np.asarray(v) for v in tab.page.evaluate(_CAMERA_AND_CENTROID_JS))
        return (cam, c) if np.linalg.norm(c - c0) > 0.3 else None
    wait_until(moved, what="the design to move by 0.3 m")
    session.pause()  # the page's camera glides: once it settles it is where the centroid took it

    def followed():
        cam, c = (np.asarray(v) for v in tab.page.evaluate(_CAMERA_AND_CENTROID_JS))
        return np.linalg.norm((cam - cam0) - (c - c0)) < 0.03 * np.linalg.norm(c - c0) + 0.01
    wait_until(followed, what="the camera moved as the centroid did")


def test_a_swinging_pendulum_stays_in_view(open_tab):
    """The double pendulum under gravity swings far from its starting pose: while it plays the camera zooms
    out to keep every pose it reached in view, so afterwards every frame of the run, sought one by one,
    projects inside the canvas left of the panel (framed on its starting pose alone, the tip left the view)."""
    from structures.formats import load_scenario
    from studio.session import run_settings_of

    tab = open_tab()
    session = tab.session
    sc = load_scenario(Path(__file__).resolve().parents[2] / "assets" / "double_pendulum.json")
    session.set_design(sc.structure, sc.control, "load double_pendulum.json", run=run_settings_of(sc))
    wait_until(lambda: _shown(tab, sc.structure.n), what="the pendulum drawn")
    framed(tab, "the pendulum")
    session.run_settings["dt"] = 0.005  # the studio steps rk4 at this dt (coarser than the file's: faster)
    assert session.start()
    wait_until(lambda: not session.computing and not session.playing and session.play_t > 4.9,
               what="the run played to its end")
    T = session.live.N_samples
    for t in np.linspace(0.0, session.computed_t(), 11):
        session.seek(float(t))
        k = session.frame_index()
        wait_until(lambda: np.allclose(tab.node_positions(), T[k].T, atol=1e-6), what=f"the page at t = {t:.1f} s")
        assert nodes_inside(tab), f"the pendulum left the view at t = {t:.1f} s"


def test_the_arms_ghost_is_its_deployed_shape_with_its_bars(open_tab):
    """The stowed arm's deployment target is drawn as the deployed design: ghost nodes and the ghost's bars
    (thin orange lines), each as long as the bar it shadows (the kinematic model keeps bar lengths)."""
    tab = open_tab()
    s = tab.session.structure
    wait_until(lambda: tab.mounted("/design/target_bars"), what="the ghost's bars in the page")
    seg = tab.array("/design/target_bars", "points", 3).reshape(-1, 2, 3)
    moving = ~(s.pinned_mask[s.bars[:, 0]] & s.pinned_mask[s.bars[:, 1]])  # bars with a free (targeted) end
    assert len(seg) == int(moving.sum()) == s.beta - 3  # all but the pinned base's three
    L = np.linalg.norm(seg[:, 1] - seg[:, 0], axis=1)
    assert np.allclose(np.sort(L), np.sort(s.bar_lengths[moving]), rtol=1e-5)
    assert np.ptp(seg[:, :, 0]) == pytest.approx(7.0, abs=1e-4)  # from the base at x = 0 to x1 = 7 m
