"""The viser server: one :class:`~studio.session.Session` per browser tab, built through viser's per-client
API (each tab has its own scene, GUI and simulation); closing a tab ends its simulation.

Run with ``tensegrity studio [FILE]`` or ``python -m studio``. It listens on 127.0.0.1 unless told otherwise,
and only a page of its own origin presenting this start's token (in the URL it prints) can drive it
(:mod:`studio.access`).
"""

from __future__ import annotations

import contextlib
import io
import sys
import threading
import time
from pathlib import Path
from typing import Any

import viser

from structures import formats, limits, warmup
from structures.model import Structure, StructureError

from . import access, sweepboard
from .panels import (Context, analysis, camera, clearance, compose, diagnostics, edit, export, loads, nodes,
                     objectives, plots, simulate, structure, sweep, view)
from .session import Autosaved, Session, read_autosaves, run_settings_of
from .text import md_text

__all__ = ["Studio", "serve", "DEFAULT_WORKSPACE"]

DEFAULT_WORKSPACE = Path.home() / ".tensegrity-studio"
REFRESH_HZ = 5.0


class Studio:
    """The app: a viser server and the sessions of its tabs.

    Args:
        design: a structure or scenario file to open each new tab on (default: the T2D1 arm, stowed, with
            its deployment objective).
        host, port: where to listen (127.0.0.1 by default; port 0 picks a free one; a busy port is refused).
        token: the secret a page must present (:attr:`url` carries it); default: a fresh one per start.
        workspace: where designs autosave (``autosave/<session>.json``, one file per tab; the newest are
            offered for restore at the next start, with an old shared ``autosave.json``).
        light: software-rendering friendly scene (no HDRI environment map), for tests and slow machines.
        sweep: a sweep's results folder (``tensegrity sweep --out DIR``) each tab can browse (the Sweep folder);
            read once here, refused (StructureError) when it holds no sweep's results.
    """

    def __init__(self, design: str | Path | None = None, *, host: str = "127.0.0.1", port: int = 8080,
                 workspace: str | Path | None = None, light: bool = False, verbose: bool = False,
                 token: str | None = None, sweep: str | Path | None = None):
        self.workspace = Path(workspace) if workspace is not None else DEFAULT_WORKSPACE
        self.initial = self._load(design) if design is not None else None
        self.sweep = sweepboard.load_folder(sweep) if sweep is not None else None
        self.restorable = read_autosaves(self.workspace) if design is None else []  # newest first
        self.light = light
        self.token = token if token is not None else access.new_token()
        self.server = _listen(access.Gate(host, self.token), host, port, verbose)
        # compile or load the solver now, in the background: a first Run then finds it ready (the status line
        # says so meanwhile); the controller's modules (cvxpy) are loaded with it
        self.warmup = warmup.start(modules=("structures.control",))
        self.server.gui.configure_theme(control_width="large", dark_mode=False, show_logo=False)
        self.sessions: dict[int, Session] = {}
        self.contexts: dict[int, Context] = {}
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self.server.on_client_connect(self._connect)
        self.server.on_client_disconnect(self._disconnect)
        self._refresher = threading.Thread(target=self._refresh_loop, name="studio-refresh", daemon=True)
        self._refresher.start()

    @staticmethod
    def _load(design: str | Path) -> tuple[Structure, dict[str, Any] | None, dict[str, Any]]:
        obj = formats.load_any(design)
        if isinstance(obj, Structure):
            return obj, None, {"closed_loop": False}
        return obj.structure, obj.control, run_settings_of(obj)

    @property
    def port(self) -> int:
        return self.server.get_port()

    @property
    def url(self) -> str:
        """The address to open, token included (``http://127.0.0.1:PORT/?token=...``); a wildcard host
        (0.0.0.0, ::) is shown as 127.0.0.1, the address that works on this machine."""
        host = self.server.get_host()
        shown = "127.0.0.1" if access.is_wildcard(host) else access.url_host(host)
        return f"http://{shown}:{self.port}/?{access.TOKEN_PARAM}={self.token}"

    # -- tabs ----------------------------------------------------------------------------------------------
    def _connect(self, client: viser.ClientHandle) -> None:
        if self.light:
            client.scene.configure_environment_map(None)
            client.scene.configure_default_lights(True, cast_shadow=False)
            client.scene.add_light_ambient("/ambient", intensity=1.2)
        client.scene.set_up_direction("+z")
        s, c, r = self.initial if self.initial is not None else (None, None, None)
        session = Session(client.scene, self.workspace, s, c, r)
        ctx = Context(session, client)

        def notify(title: str, body: str, error: bool) -> None:
            client.add_notification(title=title, body=body, color="red" if error else "blue",
                                    auto_close_seconds=8)

        session.notify = notify
        client.gui.add_markdown("**Tensegrity Studio** — Class-k dynamics and force-density shape control")
        if self.sweep is not None:  # first: the studio was started to browse it
            sweep.build(ctx, self.sweep)
        # a newcomer's order: the design, its run and playback (Run within the first screen), what the run
        # does (objectives, loads), why it may fail (diagnostics), then editing, composing, analysing
        for panel in (structure, simulate, plots, objectives, loads, diagnostics, clearance, camera, edit, nodes,
                      compose, analysis, export, view):
            panel.build(ctx)
        if self.restorable:
            self._offer_restore(ctx)
        with self._lock:
            self.sessions[client.client_id] = session
            self.contexts[client.client_id] = ctx

    @staticmethod
    def restore_note(saved: Autosaved) -> str:
        """One autosaved design as the restore offer shows it (markdown; the name escaped): name, size of
        the design, of the file, and when it was saved."""
        s = saved.design[0]
        when = time.strftime("%Y-%m-%d %H:%M", time.localtime(saved.mtime))
        return (f"**{md_text(s.name or 'design', 200)}** — {s.n} nodes, {s.beta} bars, {s.alpha} strings · "
                f"{limits.format_bytes(saved.size)} · saved {when}")

    def _offer_restore(self, ctx: Context) -> None:
        """Offer each autosaved design (newest first), one button each; restoring is an undoable edit."""
        with ctx.gui.add_folder("Restore"):
            ctx.gui.add_markdown(f"Autosaved designs ({len(self.restorable)}, newest first):")
            for k, saved in enumerate(self.restorable, 1):
                note = ctx.gui.add_markdown(self.restore_note(saved))
                button = ctx.gui.add_button(f"Restore design {k}")
                self._bind_restore(ctx, saved, note, button)

    @staticmethod
    def _bind_restore(ctx: Context, saved: Autosaved, note, button) -> None:
        @button.on_click
        def _(_) -> None:
            s, c, r = saved.design
            ctx.session.set_design(s, c, "restore autosave", run=r)  # the whole scenario, autosaved again
            button.disabled = True
            note.content = Studio.restore_note(saved) + " — restored"

    def _disconnect(self, client: viser.ClientHandle) -> None:
        with self._lock:
            session = self.sessions.pop(client.client_id, None)
            self.contexts.pop(client.client_id, None)
        if session is not None:
            session.close()

    def _refresh_loop(self) -> None:
        """Read-outs (status line, timeline, plots, selection) a few times a second, from one thread."""
        while not self._stop.is_set():
            time.sleep(1.0 / REFRESH_HZ)
            with self._lock:
                contexts = list(self.contexts.values())
            for ctx in contexts:
                for refresh in ctx.refreshers:
                    try:
                        refresh()
                    except Exception:  # noqa: BLE001 - a read-out must never take the tab down
                        pass

    def stop(self) -> None:
        self._stop.set()
        with self._lock:
            sessions = list(self.sessions.values())
            self.sessions.clear()
            self.contexts.clear()
        for s in sessions:
            s.close()
        self.server.stop()


def _listen(gate: access.Gate, host: str, port: int, verbose: bool) -> viser.ViserServer:
    """viser's server on ``host``:``port`` with ``gate`` in front of it (origin and token checks).

    Refuses (StructureError) a port that is taken, which viser would silently replace by the next free one,
    and a host that is not an address of this machine, on which viser would try ports forever."""
    access.check_bindable(host, port)
    with access.guarded(gate), contextlib.redirect_stdout(io.StringIO()):  # viser's banner: no token in it
        server = viser.ViserServer(host=host, port=port, verbose=verbose)
    if not gate.installed.is_set():  # fail closed: never serve without the checks
        server.stop()
        raise RuntimeError("viser did not start its server through websockets.asyncio.server.serve; the "
                           "studio will not run without its origin and token checks (see studio/access.py)")
    if port != 0 and server.get_port() != port:  # taken between the check and viser's bind
        server.stop()
        raise StructureError(access.port_in_use_message(port))
    return server


def serve(design: str | Path | None = None, *, host: str = "127.0.0.1", port: int = 8080,
          workspace: str | Path | None = None, sweep: str | Path | None = None) -> None:
    """Serve the studio until interrupted (Ctrl-C); print its address, token included, and a warning when
    it listens beyond this machine. ``sweep``: a sweep's results folder to browse."""
    app = Studio(design, host=host, port=port, workspace=workspace, sweep=sweep)
    if not access.is_loopback(host):
        print(f"Tensegrity Studio: warning: listening on {host}, the studio is reachable from the network "
              "(the token in its address still guards it)", file=sys.stderr, flush=True)
    print(f"Tensegrity Studio: open {app.url}  (Ctrl-C to stop)", flush=True)
    try:
        while True:
            time.sleep(1.0)
    except KeyboardInterrupt:
        app.stop()
