"""The viser server: one :class:`~studio.session.Session` per browser tab, built through viser's per-client
API (each tab has its own scene, GUI and simulation); closing a tab ends its simulation.

Run with ``tensegrity studio [FILE]`` or ``python -m studio``. It listens on 127.0.0.1 unless told otherwise.
"""

from __future__ import annotations

import threading
import time
from pathlib import Path
from typing import Any

import viser

from structures import formats
from structures.model import Structure, StructureError

from .panels import Context, edit, export, objectives, plots, simulate, structure
from .session import Session

__all__ = ["Studio", "serve", "DEFAULT_WORKSPACE"]

DEFAULT_WORKSPACE = Path.home() / ".tensegrity-studio"
REFRESH_HZ = 5.0


class Studio:
    """The app: a viser server and the sessions of its tabs.

    Args:
        design: a structure or scenario file to open each new tab on (default: the T2D1 arm, stowed, with
            its deployment objective).
        host, port: where to listen (127.0.0.1 by default; port 0 picks a free one).
        workspace: where designs autosave (``autosave.json``), offered for restore at the next start.
        light: software-rendering friendly scene (no HDRI environment map), for tests and slow machines.
    """

    def __init__(self, design: str | Path | None = None, *, host: str = "127.0.0.1", port: int = 8080,
                 workspace: str | Path | None = None, light: bool = False, verbose: bool = False):
        self.workspace = Path(workspace) if workspace is not None else DEFAULT_WORKSPACE
        self.initial = self._load(design) if design is not None else None
        self.restorable = Session.read_autosave(self.workspace) if design is None else None
        self.light = light
        self.server = viser.ViserServer(host=host, port=port, verbose=verbose)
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
        return obj.structure, obj.control, {"duration": obj.duration, "dt": obj.dt,
                                            "closed_loop": obj.control is not None}

    @property
    def port(self) -> int:
        return self.server.get_port()

    @property
    def url(self) -> str:
        return f"http://{self.server.get_host()}:{self.port}"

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
        for panel in (structure, edit, objectives, simulate, plots, export):
            panel.build(ctx)
        if self.restorable is not None:
            self._offer_restore(ctx)
        with self._lock:
            self.sessions[client.client_id] = session
            self.contexts[client.client_id] = ctx

    def _offer_restore(self, ctx: Context) -> None:
        s, c, r = self.restorable
        with ctx.gui.add_folder("Restore"):
            note = ctx.gui.add_markdown(f"An autosaved design is in {self.workspace}: "
                                        f"{s.name or 'design'} ({s.n} nodes, {s.beta} bars, {s.alpha} strings).")
            button = ctx.gui.add_button("Restore the autosaved design")

        @button.on_click
        def _(_) -> None:
            ctx.session.set_design(s, c, "restore autosave")
            ctx.session.run_settings.update(r)
            button.disabled = True
            note.content = "restored"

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


def serve(design: str | Path | None = None, *, host: str = "127.0.0.1", port: int = 8080,
          workspace: str | Path | None = None) -> None:
    """Serve the studio until interrupted (Ctrl-C)."""
    try:
        app = Studio(design, host=host, port=port, workspace=workspace)
    except StructureError:
        raise
    print(f"Tensegrity Studio: open {app.url}  (Ctrl-C to stop)", flush=True)
    try:
        while True:
            time.sleep(1.0)
    except KeyboardInterrupt:
        app.stop()
