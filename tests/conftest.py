"""Fixtures shared by the tests: one headless Debian Chromium (driven by playwright) for every test that
needs a real browser — the studio's (tests/browser/) and the replay page's. It skips only when
``/usr/bin/chromium`` (``$STUDIO_CHROMIUM`` if set) or playwright is missing *and* the ``CI`` environment
variable is unset; in CI a missing browser is an error. One playwright instance serves the whole session
(a second sync instance cannot start inside the first one's event loop). Never ``playwright install``: the
Debian browser is launched by path.
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest

CHROMIUM = Path(os.environ.get("STUDIO_CHROMIUM", "/usr/bin/chromium"))  # the Debian package's browser
LAUNCH_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
               "--disable-background-networking", "--disable-component-update", "--disable-sync"]


def _unavailable() -> str | None:
    if not CHROMIUM.exists():
        return f"{CHROMIUM} is not installed"
    try:
        import playwright.sync_api  # noqa: F401
    except ImportError:
        return "playwright is not installed"
    return None


@pytest.fixture(scope="session")
def browser():
    why = _unavailable()
    if why is not None:
        if os.environ.get("CI"):
            pytest.fail(f"browser tests must run in CI, but {why}")
        pytest.skip(why)
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=str(CHROMIUM), headless=True, args=LAUNCH_ARGS)
        yield b
        b.close()


@pytest.fixture(scope="module")
def server():
    """A bare viser server on a free loopback port, for sessions tested without a browser."""
    import viser

    s = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    yield s
    s.stop()


def recording_session(server, workspace, structure, control=None, run=None):
    """A studio Session on ``server``'s scene whose notifications are kept in ``session.messages``
    (title, body, error); close it when done."""
    from studio.session import Session

    sess = Session(server.scene, workspace, structure, control, run)
    sess.messages = []
    sess.notify = lambda title, body, error: sess.messages.append((title, body, error))
    return sess
