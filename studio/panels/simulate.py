"""Simulation panel: closed loop or free response, run / play / pause / stop / restart, playback speed,
a timeline over what has been computed, the status line and the tension legend."""

from __future__ import annotations

import numpy as np

from structures.export.colors import colormap

from ..session import SPEEDS
from ..text import md_text
from . import Context


def legend_markdown(vmax: float, drawn: tuple[float, float] | None = None) -> str:
    """The tension colour scale as a row of coloured blocks over [0, ``vmax``] N, the scale the strings are
    coloured with (``Session.vmax``, set where the colours are computed), and ``drawn`` (lowest, highest
    tension of the taut strings now drawn, N: ``Session.drawn_tensions``) when there are any."""
    cols = colormap(np.linspace(0, 1, 8))
    blocks = "".join(f'<span style="background:rgb({r},{g},{b});display:inline-block;width:14px;height:10px">'
                     f"</span>" for r, g, b in cols)
    now = f" · strings drawn {drawn[0]:.3g}-{drawn[1]:.3g} N" if drawn else ""
    return (f"tension 0 {blocks} {vmax:.3g} N{now} · slack strings grey · infeasible steps are counted in the "
            f"status line")


def flagged_marks(session, most: int = 12) -> tuple:
    """Timeline marks at the steps whose program was infeasible (the fallback's nearest gamma), at most
    ``most`` of them (the first of each cluster), labelled "!"."""
    live = session.live
    if live is None or not live.control_status:
        return ()
    n = len(live.t)
    codes = np.array(live.control_status[:n])
    t = np.array(live.t[:n])[codes == 1]
    if not len(t):
        return ()
    keep = [t[0]]
    span = max(float(live.t[n - 1]), 1e-9) / (4 * most)
    for v in t[1:]:
        if v - keep[-1] > span and len(keep) < most:
            keep.append(v)
    return tuple((round(float(v), 2), "!") for v in keep)


def build(ctx: Context) -> None:
    gui, session = ctx.gui, ctx.session
    with gui.add_folder("Simulation"):
        status = gui.add_markdown(md_text(session.status_line()))
        mode = gui.add_dropdown("run", ["closed loop", "free response"],
                                initial_value="closed loop" if session.run_settings.get("closed_loop", True)
                                else "free response")
        duration = gui.add_number("duration (s)", float(session.run_settings["duration"]), min=0.01, step=0.5)
        dt = gui.add_number("dt (s)", float(session.run_settings["dt"]), min=1e-5, max=0.1, step=0.001)
        run = gui.add_button("Run (restart)")
        controls = gui.add_button_group("Playback", ["play", "pause", "stop"])
        speed = gui.add_dropdown("speed", [f"{v:g}x" for v in SPEEDS], initial_value="1x")
        timeline = gui.add_slider("time (s)", 0.0, max(0.01, float(session.run_settings["duration"])), 0.01, 0.0)
        legend = gui.add_markdown(legend_markdown(session.vmax, session.drawn_tensions))
    guard = {"setting": False}

    def settings() -> None:
        session.run_settings.update(duration=float(duration.value), dt=float(dt.value),
                                    closed_loop=mode.value == "closed loop")
        guard["seen"] = shown_settings()

    for h in (mode, duration, dt):
        @h.on_update
        def _(_) -> None:
            if not guard.get("following"):
                settings()

    @run.on_click
    def _(_) -> None:
        follow_settings()  # a file loaded since the last refresh: its settings, not the fields' old values
        settings()
        guard["seen"] = shown_settings()
        timeline.max = max(0.01, float(duration.value))
        session.start()

    @controls.on_click
    def _(_) -> None:
        {"play": session.play, "pause": session.pause, "stop": session.stop}[controls.value]()

    @speed.on_update
    def _(_) -> None:
        session.speed = float(speed.value.rstrip("x"))

    @timeline.on_update
    def _(_) -> None:
        if not guard["setting"]:
            session.pause()
            session.seek(float(timeline.value))

    def shown_settings() -> tuple:
        r = session.run_settings
        return float(r["duration"]), float(r["dt"]), bool(r.get("closed_loop", True))

    guard["seen"] = shown_settings()

    def follow_settings() -> None:
        """A loaded file, a preset or an undo changed the run settings: show them (only then, so the user's
        typing is never overwritten)."""
        now = shown_settings()
        if now == guard["seen"]:
            return
        guard["seen"] = now
        guard["following"] = True  # viser calls on_update for server-side sets too: not a user's change
        try:
            duration.value, dt.value = now[0], now[1]
            mode.value = "closed loop" if now[2] else "free response"
        finally:
            guard["following"] = False
        timeline.max = max(0.01, now[0])

    def refresh() -> None:
        follow_settings()
        status.content = md_text(session.status_line())  # it carries error messages
        legend.content = legend_markdown(session.vmax, session.drawn_tensions)
        marks = flagged_marks(session)
        if marks != guard.get("marks"):
            guard["marks"] = marks
            timeline.marks = marks
        guard["setting"] = True
        try:
            if abs(timeline.value - session.play_t) > 0.005:
                timeline.value = round(session.play_t, 2)
        finally:
            guard["setting"] = False

    ctx.refreshers.append(refresh)
