"""Fixtures for the studio's real-browser tests: headless Debian Chromium driven by playwright, one
:class:`~studio.app.Studio` per test (port 0, a temporary workspace, the software-rendering friendly
scene), and helpers to read what the page holds and to click scene objects.

The tests skip only when ``/usr/bin/chromium`` (``$STUDIO_CHROMIUM`` if set) or playwright is missing *and*
the ``CI`` environment variable is unset; in CI a missing browser is an error. Never ``playwright install`` here: the Debian
browser is launched by path.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
import pytest

from tests.conftest import CHROMIUM, LAUNCH_ARGS  # noqa: F401  (the shared browser fixture lives there)

VIEWPORT = {"width": 1280, "height": 900}  # >= 1000 px: below that viser switches to its mobile layout
#: s: how long a wait may last before it counts as a hang. Waits are for conditions (a state reached), never
#: for a time to pass, so this only bounds a hang: a loaded machine is slower, not failing.
HANG_S = 120.0
HANG_MS = int(HANG_S * 1000)
CLICK_S = 10.0  # s: how long a click is given to reach the server before it is taken for a miss and tried again


@pytest.fixture
def studio(tmp_path):
    from studio.app import Studio

    app = Studio(port=0, workspace=tmp_path / "workspace", light=True)
    yield app
    app.stop()


# ============================================================================ colours on screen
_ACES_IN = np.array([[0.59719, 0.07600, 0.02840], [0.35458, 0.90834, 0.13383], [0.04823, 0.01566, 0.83777]]).T
_ACES_OUT = np.array([[1.60475, -0.10208, -0.00327], [-0.53108, 1.10813, -0.07276], [-0.07367, -0.00605, 1.07602]]).T


def on_screen(rgb: np.ndarray) -> np.ndarray:
    """The sRGB colour (k, 3) the page shows for an unlit object (a line) the studio colours ``rgb`` (k, 3):
    the studio sends linearised values (``studio.scene.viser_rgb``), three.js (react-three-fiber's
    default) applies ACES filmic tone mapping at exposure 1 and encodes to sRGB."""
    u = np.asarray(rgb, dtype=float) / 255.0
    lin = np.round(np.where(u <= 0.04045, u / 12.92, ((u + 0.055) / 1.055) ** 2.4) * 255.0) / 255.0  # uint8 sent
    c = lin / 0.6 @ _ACES_IN.T
    c = (c * (c + 0.0245786) - 0.000090537) / (c * (0.983729 * c + 0.4329510) + 0.238081)
    u = np.clip(c @ _ACES_OUT.T, 0.0, 1.0)
    return np.round(np.where(u <= 0.0031308, u * 12.92, 1.055 * u ** (1 / 2.4) - 0.055) * 255).astype(int)


# ============================================================================ waiting and reading
def wait_until(cond: Callable[[], Any], timeout: float = HANG_S, interval: float = 0.05, what: str = "") -> Any:
    """Poll ``cond`` until it returns something truthy (returned); fail after ``timeout`` seconds (by
    default :data:`HANG_S`: a hang, not a slow machine). An
    AssertionError inside ``cond`` (e.g. a scene node caught between removal and re-creation while the
    scene rebuilds) counts as "not yet"."""
    end = time.monotonic() + timeout
    while True:
        try:
            v = cond()
        except AssertionError:
            v = None
        if v:
            return v
        if time.monotonic() > end:
            raise AssertionError(f"timed out after {timeout:g} s waiting for {what or cond}")
        time.sleep(interval)


_PROPS_JS = """([name, keys]) => {
    const node = window.__viserSceneTree.getState()[name];
    if (!node || !node.message) return null;
    const out = {};
    for (const k of keys) {
        const v = node.message.props[k];
        out[k] = (v && ArrayBuffer.isView(v)) ? Array.from(v) : v;
    }
    return out;
}"""

_PROJECT_JS = """([name, pts]) => {
    const m = window.__viserMutable;
    const obj = m.nodeRefFromName[name];
    const cam = m.camera;
    const r = m.canvas.getBoundingClientRect();
    const V = cam.position.constructor;
    obj.updateWorldMatrix(true, false);
    return pts.map(([x, y, z]) => {
        const v = obj.localToWorld(new V(x, y, z)).project(cam);
        return [r.left + (v.x + 1) / 2 * r.width, r.top + (1 - v.y) / 2 * r.height, v.z];
    });
}"""


@dataclass
class Tab:
    """One browser tab of the studio: its page, and the server side of it (session, client, panels)."""

    page: Any
    app: Any
    client_id: int

    @property
    def session(self):
        return self.app.sessions[self.client_id]

    @property
    def client(self):
        return self.app.contexts[self.client_id].client

    # -- the scene as the browser holds it ------------------------------------------------------------
    def props(self, name: str, *keys: str) -> dict[str, Any] | None:
        return self.page.evaluate(_PROPS_JS, [name, list(keys)])

    def array(self, name: str, key: str, width: int) -> np.ndarray:
        p = self.props(name, key)
        assert p is not None, f"{name} is not in the client's scene tree"
        return np.asarray(p[key], dtype=float).reshape(-1, width)

    def node_positions(self) -> np.ndarray:
        """(n, 3) node positions the browser holds."""
        return self.array("/design/nodes", "batched_positions", 3)

    def mounted(self, name: str) -> bool:
        return bool(self.page.evaluate("(n) => !!window.__viserMutable.nodeRefFromName[n]", name))

    def to_pixels(self, name: str, points: np.ndarray) -> np.ndarray:
        """Page pixel coordinates (k, 2) of points (k, 3) given in the frame of scene node ``name``."""
        out = self.page.evaluate(_PROJECT_JS, [name, np.asarray(points, dtype=float).tolist()])
        return np.asarray(out)[:, :2]

    def camera_still(self) -> bool:
        """Whether the page's camera stands still (the same pose in two reads): a reframe glides."""
        pose = self.page.evaluate("() => { const c = window.__viserMutable.camera; "
                                  "return [...c.position.toArray(), ...c.quaternion.toArray()]; }")
        still = getattr(self, "_last_pose", None) == pose
        self._last_pose = pose
        return still

    def click_node(self, i: int) -> None:
        """Click node i of the design where the browser draws it (toggling it into the selection, or out of
        it when it was selected). The pixel is taken once the camera stands still; a click that misses (the
        view moved under it: a reframe after a design change) is tried again from a fresh pixel."""
        toggled_off = i in self.session.selected_nodes

        def done() -> bool:
            return (i in self.session.selected_nodes) != toggled_off

        def attempt() -> bool:
            wait_until(self.camera_still, what="the camera to stand still")
            x, y = self.to_pixels("/design/nodes", self.node_positions()[[i]])[0]
            self.page.mouse.click(float(x), float(y))
            try:
                wait_until(done, timeout=CLICK_S, what="the click to arrive")
            except AssertionError:
                return done()
            return True

        wait_until(attempt, what=f"a click on node {i} to select it")

    # -- GUI -------------------------------------------------------------------------------------------
    def button(self, label: str):
        return self.page.get_by_role("button", name=label, exact=True)

    def choose(self, dropdown: str, option: str) -> None:
        self.page.get_by_label(dropdown, exact=True).click()
        self.page.get_by_role("option", name=option, exact=True).click()

    def open_folder(self, title: str) -> None:
        """Expand a collapsed GUI folder (its title is a clickable legend)."""
        self.page.get_by_text(title, exact=True).first.click()

    def canvas_shot(self) -> np.ndarray:
        """(h, w, 3) uint8 screenshot of the canvas left of the control panel."""
        import cv2

        png = self.page.screenshot(clip={"x": 0, "y": 0, "width": 860, "height": VIEWPORT["height"]})
        bgr = cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_COLOR)
        return np.ascontiguousarray(bgr[:, :, ::-1])


def close_notifications(page) -> None:
    for b in page.locator(".mantine-Notification-closeButton").all():
        try:
            b.click(timeout=1000)
        except Exception:  # noqa: BLE001 - it may close itself meanwhile
            pass


@pytest.fixture
def open_tab(browser, studio):
    """``open_tab()`` opens a new tab (its own browser context) on the test's studio and waits until its
    session exists and the design is mounted in its scene."""
    contexts = []

    def open_() -> Tab:
        ctx = browser.new_context(viewport=VIEWPORT, accept_downloads=True)
        contexts.append(ctx)
        page = ctx.new_page()
        known = set(studio.sessions)
        page.goto(studio.url)
        page.wait_for_function("() => !!(window.__viserMutable && window.__viserMutable.camera"
                               " && window.__viserMutable.canvas)", timeout=HANG_MS)
        (cid,) = wait_until(lambda: [c for c in list(studio.contexts) if c not in known and c in studio.sessions],
                            what="the tab's session")  # a list: client id 0 is falsy
        tab = Tab(page, studio, cid)
        page.wait_for_function("() => !!window.__viserMutable.nodeRefFromName['/design/nodes']", timeout=HANG_MS)
        try:  # shown on software rendering (this machine), not on a GPU
            page.get_by_text("Software WebGL rendering detected").wait_for(timeout=3000)
        except Exception:  # noqa: BLE001
            pass
        close_notifications(page)
        return tab

    yield open_
    for c in contexts:
        c.close()


def pytest_configure(config):
    config.addinivalue_line("markers", "browser: drives the studio in headless Chromium")
