"""Who may drive the studio: a page of the studio's own origin that presents the per-start token.

viser 1.1.1 checks neither the websocket's ``Origin`` nor any secret, so any web page the user visits could
connect to a studio on 127.0.0.1 and drive it. A :class:`Gate` sits in front of viser's ``process_request``
(the ``websockets`` opening-handshake hook, which also serves viser's HTTP page) and answers every request
before viser sees it:

- every request (the page, its files, the websocket) must present the token: ``?token=...`` in the URL the
  studio prints (as Jupyter does), or the cookie the page was given when it was fetched with it — viser's
  client drops the page's query string when it opens its websocket, so the cookie carries the token there;
- a websocket handshake must come from the studio's own origin (``http://host:port``, with 127.0.0.1,
  localhost and [::1] equivalent on a loopback server); the token cookie alone does not do, since browsers
  send cookies to every port of a host.

Anything else gets HTTP 403 with a one-line reason, and no client session is created. :func:`guarded` installs
the gate while viser starts its server; :func:`check_bindable` refuses a busy port before viser, which would
silently take the next free one, is asked.
"""

from __future__ import annotations

import contextlib
import errno
import http
import http.cookies
import ipaddress
import secrets
import socket
import threading
from collections.abc import Callable, Iterator
from typing import Any
from urllib.parse import parse_qs, urlsplit

import websockets.asyncio.server
from websockets.asyncio.server import ServerConnection
from websockets.http11 import Request, Response

from structures import limits
from structures.model import StructureError

__all__ = ["Gate", "guarded", "check_bindable", "new_token", "is_loopback", "is_wildcard", "url_host",
           "own_hosts", "origin_allowed", "cookie_name", "port_in_use_message", "TOKEN_PARAM", "LOOPBACK_HOSTS"]

TOKEN_PARAM = "token"
LOOPBACK_HOSTS = frozenset({"127.0.0.1", "localhost", "::1"})  # one machine: equivalent origins
WILDCARD_HOSTS = frozenset({"", "0.0.0.0", "::"})

ProcessRequest = Callable[[ServerConnection, Request], Any]


def new_token() -> str:
    """A fresh secret for one start of the studio (256 bits, URL-safe)."""
    return secrets.token_urlsafe(32)


def is_loopback(host: str) -> bool:
    """Whether ``host`` (a name or an address, IPv6 with or without brackets) is this machine only."""
    h = host.strip("[]").lower()
    if h == "localhost":
        return True
    try:
        return ipaddress.ip_address(h).is_loopback
    except ValueError:
        return False


def is_wildcard(host: str) -> bool:
    """Whether ``host`` means "every interface" (0.0.0.0, ::)."""
    return host.strip("[]") in WILDCARD_HOSTS


def url_host(host: str) -> str:
    """``host`` as it appears in a URL: an IPv6 address in brackets."""
    h = host.strip("[]")
    return f"[{h}]" if ":" in h else h


def own_hosts(host: str) -> frozenset[str] | None:
    """Host names (lower case, IPv6 without brackets) a page of the studio's own origin may carry when the
    studio listens on ``host``; None for a wildcard host, where the origin must match the ``Host`` header
    the browser sent instead (the address it was told to open)."""
    if is_wildcard(host):
        return None
    h = host.strip("[]").lower()
    return frozenset({h} | LOOPBACK_HOSTS) if is_loopback(h) else frozenset({h})


def _split_authority(authority: str, default_port: int = 80) -> tuple[str, int] | None:
    """(lower-case host, port) of ``scheme://host[:port]`` style text, None if it is not one."""
    try:
        parts = urlsplit(authority)
        name, port = parts.hostname, parts.port
    except ValueError:  # a port that is not a number, an unbalanced bracket
        return None
    if not name:
        return None
    return name.lower(), default_port if port is None else port


def origin_allowed(origin: str | None, host: str, port: int, host_header: str | None = None) -> bool:
    """Whether a request whose ``Origin`` header is ``origin`` comes from the studio's own page, the studio
    listening on ``host``:``port`` (``host_header``: the request's ``Host``, used for a wildcard host).
    A missing origin, ``null`` (sandboxed frames, ``file://``) or any other scheme, host or port is refused."""
    if not origin or not origin.startswith("http://"):
        return False
    got = _split_authority(origin)
    if got is None or got[1] != port:
        return False
    names = own_hosts(host)
    if names is None:  # every interface: the origin must be the address the browser connected to
        if not host_header:
            return False
        want = _split_authority("//" + host_header)
        return want is not None and want == got
    return got[0] in names


def cookie_name(port: int) -> str:
    """The cookie that carries the token of the studio on ``port`` (browsers share cookies across the ports
    of a host, so each port has its own)."""
    return f"tensegrity-studio-{port}"


def _presented(request: Request, port: int) -> list[str]:
    """Tokens a request presents: ``?token=`` values of its URL and its token cookie."""
    found = parse_qs(urlsplit(request.path).query).get(TOKEN_PARAM, [])
    cookies = http.cookies.SimpleCookie()
    try:
        cookies.load("; ".join(request.headers.get_all("Cookie")))
    except http.cookies.CookieError:
        pass
    morsel = cookies.get(cookie_name(port))
    if morsel is not None:
        found.append(morsel.value)
    return found


def _is_websocket(request: Request) -> bool:
    return any("websocket" in v.lower() for v in request.headers.get_all("Upgrade"))


class Gate:
    """The studio's door: the token every request must present and the origin a websocket must come from.

    Args:
        host: the address the studio listens on (decides which origins are its own).
        token: the secret of this start (:func:`new_token`).
    """

    def __init__(self, host: str, token: str):
        self.host = host
        self.token = token
        self.installed = threading.Event()  # set once viser's server runs behind this gate

    def _token_ok(self, presented: list[str]) -> bool:
        want = self.token.encode()
        ok = False
        for t in presented:  # bytes: compare_digest refuses non-ASCII str
            ok |= secrets.compare_digest(t.encode("utf-8", "surrogatepass"), want)
        return ok

    def refusal(self, connection: ServerConnection, request: Request) -> Response | None:
        """The HTTP 403 for a request that may not pass, or None (let viser answer it)."""
        port = int(connection.local_address[1])
        if _is_websocket(request) or request.headers.get("Origin") is not None:
            if not origin_allowed(request.headers.get("Origin"), self.host, port, request.headers.get("Host")):
                return connection.respond(http.HTTPStatus.FORBIDDEN,
                                          "Tensegrity Studio: refused: this page is not the studio's own "
                                          "origin.\n")
        if not self._token_ok(_presented(request, port)):
            return connection.respond(http.HTTPStatus.FORBIDDEN,
                                      "Tensegrity Studio: the access token is missing or out of date. Open "
                                      "the full address the studio printed when it started "
                                      f"(http://{url_host(self.host)}:{port}/?{TOKEN_PARAM}=...).\n")
        return None

    def wrap(self, process_request: ProcessRequest | None) -> ProcessRequest:
        """viser's ``process_request`` (its HTTP page, or None) behind this gate. A page fetched with the
        token in its URL gets the token cookie (HttpOnly, SameSite=Strict) for its websocket."""
        self.installed.set()

        def process(connection: ServerConnection, request: Request) -> Any:
            refused = self.refusal(connection, request)
            if refused is not None:
                return refused
            response = process_request(connection, request) if process_request is not None else None
            if isinstance(response, Response) and TOKEN_PARAM in parse_qs(urlsplit(request.path).query):
                response.headers["Set-Cookie"] = (f"{cookie_name(int(connection.local_address[1]))}="
                                                  f"{self.token}; Path=/; HttpOnly; SameSite=Strict")
            return response

        return process


_HOOK = threading.Lock()


@contextlib.contextmanager
def guarded(gate: Gate) -> Iterator[None]:
    """While the block runs (constructing a ``viser.ViserServer``), every ``websockets`` server started
    answers through ``gate`` and reads messages of at most ``limits.MAX_WS_MESSAGE_BYTES``. viser starts its server on its own thread and waits until it listens, so the
    server is behind the gate by the end of the block (check ``gate.installed``: if viser ever stopped
    calling ``websockets.asyncio.server.serve``, the caller must refuse to run rather than run open).
    The library's ``serve`` is restored afterwards; one construction at a time."""
    with _HOOK:
        original = websockets.asyncio.server.serve

        def serve(*args: Any, process_request: ProcessRequest | None = None, **kwargs: Any) -> Any:
            # one message is read whole before any handler runs: viser allows 50 MiB, the studio far less
            kwargs["max_size"] = min(kwargs.get("max_size") or limits.MAX_WS_MESSAGE_BYTES,
                                     limits.MAX_WS_MESSAGE_BYTES)
            return original(*args, process_request=gate.wrap(process_request), **kwargs)

        websockets.asyncio.server.serve = serve  # type: ignore[assignment,misc]
        try:
            yield
        finally:
            websockets.asyncio.server.serve = original  # type: ignore[misc]


def port_in_use_message(port: int) -> str:
    """The one line for a ``--port`` another program (or studio) already listens on."""
    return f"port {port} is in use (another studio?); choose another with --port, or --port 0 for a free one"


def check_bindable(host: str, port: int) -> None:
    """Refuse (StructureError) when the studio could not listen on ``host``:``port``: the port is taken, or
    the host is not an address of this machine. Checked the way asyncio will bind (SO_REUSEADDR, every
    address ``host`` resolves to); port 0 checks the host only."""
    try:
        infos = socket.getaddrinfo(host or None, port, type=socket.SOCK_STREAM, flags=socket.AI_PASSIVE)
    except (socket.gaierror, UnicodeError) as exc:
        raise StructureError(f"--host: cannot listen on {host!r} ({getattr(exc, 'strerror', None) or exc})") \
            from None
    for family, kind, proto, _, address in infos:
        try:
            with socket.socket(family, kind, proto) as s:
                s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
                if family == socket.AF_INET6:
                    s.setsockopt(socket.IPPROTO_IPV6, socket.IPV6_V6ONLY, 1)
                s.bind(address)
        except OSError as exc:
            if exc.errno == errno.EADDRINUSE:
                raise StructureError(port_in_use_message(port)) from None
            raise StructureError(f"cannot listen on {url_host(host)}:{port} ({exc.strerror or exc})") from None
