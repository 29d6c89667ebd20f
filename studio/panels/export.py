"""Export panel: the export module's formats as browser downloads — the frame's mesh (GLB/OBJ/STL), the
trajectory (NPZ/CSV), a video (H.264 MP4 or VP9 WebM), a replay page (HTML) and the scenario (JSON)."""

from __future__ import annotations

import io
import json
import tempfile
import threading
from pathlib import Path

import numpy as np

from structures.model import StructureError

from ..text import md_text
from . import Context


def build(ctx: Context) -> None:
    gui, session = ctx.gui, ctx.session
    with gui.add_folder("Export", expand_by_default=False):
        mesh = gui.add_button_group("Frame mesh", ["GLB", "OBJ", "STL"])
        table = gui.add_button_group("Trajectory", ["NPZ", "CSV nodes", "CSV strings"])
        media = gui.add_button_group("Media", ["MP4", "WebM", "HTML replay"])
        scenario = gui.add_button("Scenario (JSON)")
        status = gui.add_markdown("")

    def send(event, name: str, data: bytes) -> None:
        event.client.send_file_download(name, data, save_immediately=True)
        status.content = md_text(f"sent {name} ({len(data) / 1e3:.0f} kB)")

    def frame():
        """The structure, node positions and tensions of the frame on screen."""
        s = session.structure
        live = session.live
        k = session.frame_index()
        if live is not None and k >= 0 and live.dyn.structure is s:
            N = live.N_samples[k]
            L = np.linalg.norm(N[:, s.strings[:, 1]] - N[:, s.strings[:, 0]], axis=0)
            return s, N, live.gamma[k] * L
        return s, s.N, None

    def needs_run(event):
        traj = session.trajectory()
        if traj is None:
            event.client.add_notification(title="export", body="run a simulation first", color="red",
                                          auto_close_seconds=6)
        return traj

    @mesh.on_click
    def _(event) -> None:
        from structures.export.meshes import write_mesh

        s, N, tension = frame()
        fmt = mesh.value.lower()
        try:
            with tempfile.TemporaryDirectory() as d:
                path = Path(d) / f"frame.{fmt}"
                write_mesh(s, N, path, fmt, tension=tension)
                send(event, path.name, path.read_bytes())
        except (StructureError, ValueError) as exc:
            event.client.add_notification(title="export failed", body=str(exc), color="red", auto_close_seconds=8)

    @table.on_click
    def _(event) -> None:
        traj = needs_run(event)
        if traj is None:
            return
        from structures.export.tables import nodes_csv, strings_csv

        if table.value == "NPZ":
            buf = io.BytesIO()
            np.savez_compressed(buf, **traj.arrays())
            send(event, "trajectory.npz", buf.getvalue())
        elif table.value == "CSV nodes":
            send(event, "nodes.csv", nodes_csv(traj).encode())
        else:
            send(event, "strings.csv", strings_csv(traj).encode())

    @media.on_click
    def _(event) -> None:
        traj = needs_run(event)
        if traj is None:
            return
        choice = media.value
        status.content = f"rendering {choice} ..."

        def work() -> None:  # off the callback thread: a video takes seconds
            try:
                with tempfile.TemporaryDirectory() as d:
                    if choice in ("MP4", "WebM"):  # H.264 / VP9: both play in the browser
                        from structures.export.video import write_video

                        path = Path(d) / f"run.{choice.lower()}"
                        write_video(traj, path, width=960, height=540, fps=30)
                    else:
                        from structures.export.replay import write_replay_html

                        path = Path(d) / "replay.html"
                        write_replay_html(traj, path)
                    send(event, path.name, path.read_bytes())
            except (StructureError, OSError, ImportError) as exc:
                status.content = f"export failed: {md_text(exc)}"

        threading.Thread(target=work, daemon=True).start()

    @scenario.on_click
    def _(event) -> None:
        send(event, "scenario.json", (json.dumps(session.scenario_dict(), indent=1) + "\n").encode())
