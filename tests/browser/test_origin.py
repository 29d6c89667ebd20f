"""A studio no other web page can drive (issue 8, item 2): the websocket handshake refuses a foreign
``Origin`` and a missing or wrong per-start token with HTTP 403, the page itself says the token is missing,
and no client session is ever created for a refused connection.

The attacks are real: a page served from another loopback port opens ``new WebSocket(...)`` to the studio
in headless Chromium, after the same browser has been given the studio's token cookie (browsers send a
host's cookies to all of its ports, so only the origin check stands in the way).
"""

from __future__ import annotations

import http.server
import json
import threading
import urllib.error
import urllib.request

import pytest
import viser
import websockets.exceptions
from websockets.sync.client import connect

from studio import access

from .conftest import VIEWPORT, wait_until

pytestmark = pytest.mark.browser

PROTOCOL = f"viser-v{viser.__version__}"  # what viser's own client offers: a reverted gate would accept it


def _base(studio) -> str:
    return f"http://127.0.0.1:{studio.port}"


def _handshake_status(studio, path: str, origin: str | None) -> int:
    """HTTP status of a websocket handshake to the studio (101 when it opened)."""
    headers = {"Origin": origin} if origin is not None else {}
    try:
        with connect(f"ws://127.0.0.1:{studio.port}{path}", additional_headers=headers, subprotocols=[PROTOCOL],
                     open_timeout=10):
            return 101
    except websockets.exceptions.InvalidStatus as exc:
        return exc.response.status_code


# ============================================================================ the rules, pure
@pytest.mark.parametrize("origin, ok", [
    ("http://127.0.0.1:8080", True),
    ("http://localhost:8080", True),  # loopback names are one machine
    ("http://[::1]:8080", True),
    ("http://LOCALHOST:8080", True),
    ("http://127.0.0.1:8081", False),  # another port is another origin (another app)
    ("http://127.0.0.1", False),  # port 80
    ("https://127.0.0.1:8080", False),
    ("http://evil.example:8080", False),  # DNS rebinding: right port, foreign name
    ("null", False),  # sandboxed frame, file://
    ("", False),
    (None, False),
    ("http://127.0.0.1:99999999", False),
    ("http://[::1:8080", False),
])
def test_origin_rules_on_a_loopback_server(origin, ok):
    assert access.origin_allowed(origin, "127.0.0.1", 8080) is ok


def test_origin_rules_on_other_hosts():
    assert access.origin_allowed("http://192.168.1.5:8080", "192.168.1.5", 8080)
    assert not access.origin_allowed("http://127.0.0.1:8080", "192.168.1.5", 8080)
    # every interface: the origin must be the address the browser connected to (its Host header)
    assert access.origin_allowed("http://192.168.1.5:8080", "0.0.0.0", 8080, "192.168.1.5:8080")
    assert not access.origin_allowed("http://evil.example:8080", "0.0.0.0", 8080, "192.168.1.5:8080")
    assert not access.origin_allowed("http://192.168.1.5:8080", "0.0.0.0", 8080, None)


def test_the_printed_url_carries_a_fresh_token(tmp_path):
    from studio.app import Studio

    a = Studio(port=0, workspace=tmp_path / "a", light=True)
    b = Studio(port=0, workspace=tmp_path / "b", light=True, token="chosen-by-the-test")
    try:
        assert a.url == f"http://127.0.0.1:{a.port}/?token={a.token}"
        assert len(a.token) >= 40 and a.token != b.token
        assert b.url.endswith("/?token=chosen-by-the-test")
    finally:
        a.stop()
        b.stop()


# ============================================================================ handshakes, without a browser
def test_websocket_needs_the_token_and_the_own_origin(studio):
    own = _base(studio)
    good = f"/?token={studio.token}"
    assert _handshake_status(studio, "/", own) == 403  # no token
    assert _handshake_status(studio, "/?token=wrong", own) == 403
    assert _handshake_status(studio, "/?token=%C3%A9%E2%82%AC", own) == 403  # non-ASCII: refused, not a 500
    assert _handshake_status(studio, good, "http://127.0.0.1:1") == 403  # right token, foreign page
    assert _handshake_status(studio, good, None) == 403  # no Origin at all
    assert _handshake_status(studio, good, "null") == 403
    assert studio.server.get_clients() == {}  # nothing refused ever became a session
    assert _handshake_status(studio, good, f"http://localhost:{studio.port}") == 101  # the control: it opens


def test_one_oversize_message_closes_the_connection_unread(studio):
    """viser would read a 50 MiB message whole before any handler runs; the studio reads at most
    MAX_WS_MESSAGE_BYTES: a larger frame closes the connection (1009, message too big), the server lives."""
    from structures.limits import MAX_WS_MESSAGE_BYTES

    with connect(f"ws://127.0.0.1:{studio.port}/?token={studio.token}", subprotocols=[PROTOCOL], open_timeout=10,
                 additional_headers={"Origin": _base(studio)}, max_size=None) as ws:
        ws.send(b"\0" * (MAX_WS_MESSAGE_BYTES + 1))
        with pytest.raises(websockets.exceptions.ConnectionClosed) as closed:
            while True:
                ws.recv(timeout=30)
    assert closed.value.rcvd is not None and closed.value.rcvd.code == 1009
    assert _handshake_status(studio, f"/?token={studio.token}", _base(studio)) == 101  # still serving


def test_the_page_without_the_token_says_so(studio):
    for url in (_base(studio) + "/", _base(studio) + "/?token=wrong", _base(studio) + "/index.html"):
        with pytest.raises(urllib.error.HTTPError) as err:
            urllib.request.urlopen(url, timeout=10)
        assert err.value.code == 403
        body = err.value.read().decode()
        assert "access token is missing or out of date" in body and studio.token not in body
    with urllib.request.urlopen(studio.url, timeout=10) as r:
        assert r.status == 200
        assert r.headers["Set-Cookie"].startswith(f"tensegrity-studio-{studio.port}={studio.token};")
        assert "HttpOnly" in r.headers["Set-Cookie"] and "SameSite=Strict" in r.headers["Set-Cookie"]


# ============================================================================ a page of another origin, in Chromium
_ATTACK_JS = """
window.__results = {};
function attempt(name, url) {
  const r = {opened: false, errored: false, closed: null, messages: 0};
  window.__results[name] = r;
  let ws;
  try { ws = new WebSocket(url, [PROTOCOL]); } catch (e) { r.errored = true; r.closed = -1; return; }
  ws.onopen = () => { r.opened = true; };
  ws.onerror = () => { r.errored = true; };
  ws.onmessage = () => { r.messages += 1; };
  ws.onclose = (e) => { r.closed = e.code; };
}
for (const [name, url] of Object.entries(TARGETS)) attempt(name, url);
"""


@pytest.fixture
def foreign_site():
    """``foreign_site(targets)``: the URL of a page served from another loopback port (another origin)
    whose script opens a websocket to each of ``targets`` ({name: ws url}) and records what happened in
    ``window.__results[name]`` (opened, errored, close code, messages received)."""
    pages: dict[str, bytes] = {}

    class Handler(http.server.BaseHTTPRequestHandler):
        def do_GET(self):  # noqa: N802 - http.server's name
            body = pages.get(self.path.split("?")[0])
            self.send_response(200 if body is not None else 404)
            self.send_header("Content-Type", "text/html; charset=utf-8")
            self.end_headers()
            self.wfile.write(body or b"")

        def log_message(self, *args):
            pass

    httpd = http.server.ThreadingHTTPServer(("127.0.0.1", 0), Handler)
    threading.Thread(target=httpd.serve_forever, daemon=True).start()

    def make(targets: dict[str, str]) -> str:
        script = (f"const PROTOCOL = {json.dumps(PROTOCOL)}; const TARGETS = {json.dumps(targets)};"
                  + _ATTACK_JS)
        pages["/attack.html"] = f"<!doctype html><title>elsewhere</title><script>{script}</script>".encode()
        return f"http://127.0.0.1:{httpd.server_address[1]}/attack.html"

    yield make
    httpd.shutdown()
    httpd.server_close()


def test_a_page_of_another_origin_is_refused_even_with_the_token(browser, studio, foreign_site):
    ctx = browser.new_context(viewport=VIEWPORT)
    try:
        # the user has the studio open in this browser: the token cookie is there, and it is sent to every
        # port of 127.0.0.1 — the foreign page's websockets carry it
        assert ctx.request.get(studio.url).status == 200
        assert any(c["name"] == access.cookie_name(studio.port) for c in ctx.cookies())
        ws = f"ws://127.0.0.1:{studio.port}/"
        page = ctx.new_page()
        page.goto(foreign_site({"plain": ws, "token": f"{ws}?token={studio.token}",
                                "localhost": f"ws://localhost:{studio.port}/?token={studio.token}"}))
        page.wait_for_function("() => Object.keys(window.__results).length === 3 && Object.values("
                               "window.__results).every(r => r.opened || r.closed !== null)", timeout=20000)
        results = page.evaluate("() => window.__results")
        for name, r in results.items():
            assert not r["opened"] and r["errored"] and r["messages"] == 0, (name, r)
            assert r["closed"] == 1006, (name, r)  # the handshake failed (a 403), not a close after opening
        assert studio.server.get_clients() == {}
    finally:
        ctx.close()


def test_the_studio_url_without_the_token_gives_no_gui(browser, studio):
    ctx = browser.new_context(viewport=VIEWPORT)
    try:
        page = ctx.new_page()
        response = page.goto(_base(studio) + "/")
        assert response.status == 403
        assert "access token is missing" in page.inner_text("body")
        assert page.evaluate("() => window.__viserMutable === undefined")  # no viser client on the page
        assert studio.server.get_clients() == {}
    finally:
        ctx.close()


def test_with_the_token_the_tab_gets_its_session(open_tab, studio):
    tab = open_tab()  # page.goto(studio.url): the token in the URL, then in the cookie of the websocket
    assert tab.session.structure.n == 29
    assert list(studio.server.get_clients()) == [tab.client_id]
    # a reload without the token keeps working: the page presents the cookie, as Jupyter's does
    known = set(studio.sessions)
    tab.page.goto(_base(studio) + "/")
    wait_until(lambda: [c for c in list(studio.sessions) if c not in known], 30.0, what="the reloaded tab")
