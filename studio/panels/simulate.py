"""Simulation panel: closed loop or free response, run / play / pause / stop / restart, playback speed,
a timeline over what has been computed, the status line and the tension legend; and a viewer's tools
(MuJoCo's viewer as the model): one frame forward or back (buttons, Shift+Right / Shift+Left), loop, a
ghost of the previous run at the same time, a push (a spring dragged from a node with a gizmo, recorded
by the run) and a screenshot of the canvas as a PNG download."""

from __future__ import annotations

import dataclasses
import threading
from typing import Any

import numpy as np

from structures.export.colors import colormap, viser_rgb

from ..contacts import ContactEvent
from ..scene import CONTACT
from ..session import SPEEDS
from ..text import md_text
from . import Context

PREVIOUS_RUN = np.array([120, 110, 190], dtype=np.uint8)  # the previous run's ghost: a muted violet
PUSH = np.array([220, 30, 30], dtype=np.uint8)  # the push spring's line: red
GHOST_WIDTH = 1.2  # px: the previous run's members, thinner than the strings
PUSH_WIDTH = 3.0  # px
GIZMO_SCALE = 0.4
SCREENSHOT_TIMEOUT_S = 30.0  # s: a tab that does not send its render by then is told so


#: the legend while the members are drawn in another panel's colours (utilisation, a self-stress mode)
RECOLOURED = ("members drawn in the Analysis or Diagnostics panel's colours (their legend is there); "
              "strings come back coloured by tension when those are switched off or a run plays")


def legend_markdown(vmax: float, drawn: tuple[float, float] | None = None) -> str:
    """The tension colour scale as a row of coloured blocks over [0, ``vmax``] N, the scale the strings are
    coloured with (``Session.vmax``, set where the colours are computed), and ``drawn`` (lowest, highest
    tension of the taut strings now drawn, N: ``Session.drawn_tensions``) when there are any."""
    cols = colormap(np.linspace(0, 1, 8))
    blocks = "".join(f'<span style="background:rgb({r},{g},{b});display:inline-block;width:14px;height:10px">'
                     f"</span>" for r, g, b in cols)
    now = f" · strings drawn {drawn[0]:.3g} to {drawn[1]:.3g} N" if drawn else ""  # "-" would read as a sign
    r, g, b = (int(v) for v in CONTACT)
    contact = (f'<span style="background:rgb({r},{g},{b});display:inline-block;width:14px;height:10px"></span> '
               "members in contact or within the clearance margin (Clearance folder)")
    return (f"tension 0 {blocks} {vmax:.3g} N{now} · slack strings grey · {contact} · infeasible steps are "
            f"counted in the status line")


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


def contact_timeline_marks(events: list[ContactEvent], most: int = 8) -> tuple:
    """Timeline marks at the first ``most`` contact events' starts (s, rounded as the slider's step),
    labelled with the pair ("b3-s7"); an event starting where an earlier mark is gets none."""
    out: dict[float, str] = {}
    for e in events:
        t = round(float(e.t0), 2)
        if t not in out and len(out) < most:
            out[t] = f"{e.labels[0]}-{e.labels[1]}"
    return tuple(out.items())


#: the least gap between two labelled timeline marks, as a fraction of the timeline: a label ("b4-s3", "!")
#: is about 5 characters of a ~250 px slider; closer marks overlapped into one unreadable smear
MARK_GAP = 0.12


def spaced_marks(marks: tuple, end: float, gap: float = MARK_GAP) -> tuple:
    """The timeline's marks ((t s, label), ...) sorted, each at least ``gap`` x ``end`` (s, the timeline's
    length) after the previous one kept (the first of a cluster stays), with the ends 0 and ``end``
    labelled where no mark is that close to them (a slider with marks shows no other labels)."""
    span = gap * max(float(end), 1e-9)
    kept: list[tuple[float, str]] = []
    for t, label in sorted(marks):
        if not kept or t - kept[-1][0] >= span:
            kept.append((float(t), str(label)))
    head = [(0.0, "0")] if not kept or kept[0][0] >= span else []
    tail = [(float(end), f"{end:g}")] if not kept or end - kept[-1][0] >= span else []
    return tuple(head + kept + tail)


def set_marks(slider, marks: tuple) -> None:
    """Show ``marks`` ((t, label), ...) under ``slider``. viser 1.1 takes marks only at ``add_slider``; a
    later ``slider.marks = ...`` sets a plain attribute that never reaches the page: the prop is ``_marks``."""
    from viser._messages import GuiSliderMark

    slider._marks = tuple(GuiSliderMark(value=float(t), label=label) for t, label in marks)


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
        _viewer_controls(ctx)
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
        legend.content = (RECOLOURED if session.recoloured
                          else legend_markdown(session.vmax, session.drawn_tensions))
        marks = spaced_marks(flagged_marks(session) + contact_timeline_marks(session.contact_events()), timeline.max)
        if marks != guard.get("marks"):
            guard["marks"] = marks
            set_marks(timeline, marks)
        guard["setting"] = True
        try:
            if abs(timeline.value - session.play_t) > 0.005:
                timeline.value = round(session.play_t, 2)
        finally:
            guard["setting"] = False

    ctx.refreshers.append(refresh)


# ============================================================================ a viewer's tools
def _viewer_controls(ctx: Context) -> None:
    """Step, loop, the previous run's ghost, the push tool and the screenshot (inside the Simulation folder)."""
    gui, session = ctx.gui, ctx.session
    frame = gui.add_button_group("Frame", ["back", "forward"])
    loop = gui.add_checkbox("loop", session.loop)
    ghost = Ghost(ctx.client.scene)
    show_ghost = gui.add_checkbox("ghost of the previous run", ghost.on)
    shot = gui.add_button("Screenshot (PNG)")
    for label, key, delta in (("Step one frame back", "arrowleft", -1), ("Step one frame forward", "arrowright", 1)):
        _bind_step(gui.add_command(label, hotkey=key, modifier="shift"), session, delta)

    @frame.on_click
    def _(_) -> None:
        session.step_frame(1 if frame.value == "forward" else -1)

    @loop.on_update
    def _(_) -> None:
        session.loop = bool(loop.value)

    @show_ghost.on_update
    def _(_) -> None:
        ghost.on = bool(show_ghost.value)
        session.draw()

    @shot.on_click
    def _(event) -> None:
        screenshot(event.client or ctx.client, session)

    session.view.frame_listeners.append(lambda N: ghost.show(session))
    _push_tool(ctx)


def _bind_step(command, session, delta: int) -> None:
    @command.on_trigger
    def _(_) -> None:
        session.step_frame(delta)


@dataclasses.dataclass
class Ghost:
    """The previous run's frame at the playback time (:meth:`studio.session.Session.previous_frame`): its
    bars and strings as thin lines and its nodes as points under ``/previous_run``, while ``on``."""

    scene: Any
    on: bool = False
    members: Any = None
    nodes: Any = None
    structure: Any = None

    def show(self, session) -> None:
        """Draw (or hide) the ghost for the frame the session shows (called from every frame it draws)."""
        N = session.previous_frame() if self.on else None
        if N is None:
            for h in (self.members, self.nodes):
                if h is not None:
                    h.visible = False
            return
        s = session.structure
        ends = np.vstack([s.bars, s.strings]) if s.beta + s.alpha else np.zeros((0, 2), int)
        pts = np.stack([N[:, ends[:, 0]].T, N[:, ends[:, 1]].T], axis=1).astype(np.float32)
        if self.structure is not s:
            self.remove()
            self.structure = s
            if len(pts):
                self.members = self.scene.add_line_segments(
                    "/previous_run/members", pts, viser_rgb(np.tile(PREVIOUS_RUN, (len(pts), 2, 1))),
                    thickness=GHOST_WIDTH, thickness_units="screen")
            size = 0.02 * float(np.linalg.norm(np.ptp(s.N, axis=1))) or 0.02
            self.nodes = self.scene.add_point_cloud("/previous_run/nodes", N.T.astype(np.float32),
                                                    viser_rgb(PREVIOUS_RUN[None])[0], point_size=size,
                                                    point_shape="circle", precision="float32")
            return
        if self.members is not None:
            self.members.points = pts
            self.members.visible = True
        self.nodes.points = N.T.astype(np.float32)
        self.nodes.visible = True

    def remove(self) -> None:
        for h in (self.members, self.nodes):
            if h is not None:
                h.remove()
        self.members = self.nodes = self.structure = None


def screenshot(client, session) -> bool:
    """Ask ``client`` for a render of its canvas at the canvas's size (viser's ``get_render``) and send it
    as a PNG download named after the design and the time shown; a tab that cannot render is told why."""
    import cv2

    h, w = int(client.camera.image_height), int(client.camera.image_width)
    if h <= 0 or w <= 0:
        session.notify("screenshot", "the page has not reported its canvas size yet; try again", True)
        return False
    try:
        rgba = client.get_render(h, w, transport_format="png", timeout=SCREENSHOT_TIMEOUT_S)
    except TimeoutError:
        session.notify("screenshot", f"the page sent no render within {SCREENSHOT_TIMEOUT_S:g} s", True)
        return False
    ok, png = cv2.imencode(".png", cv2.cvtColor(np.ascontiguousarray(rgba), cv2.COLOR_RGBA2BGRA))
    if not ok:
        session.notify("screenshot", "the render could not be encoded as PNG", True)
        return False
    name = "".join(c if c.isalnum() or c in "-_" else "_" for c in (session.structure.name or "design"))[:60]
    client.send_file_download(f"{name}-t{session.play_t:.2f}s.png", png.tobytes(), save_immediately=True)
    return True


# ---------------------------------------------------------------------------- push
@dataclasses.dataclass
class PushTool:
    """The push: a gizmo on the chosen node; dragging it pulls the node with a spring F = k (x_gizmo -
    x_node) while the run computes (:meth:`studio.session.Session.pull`), and the frame's recorded push is
    drawn as a line from the node to where the spring's other end was (node + F / k)."""

    node: Any  # dropdown of the free nodes' labels
    k: Any  # number, N/m
    on: Any  # checkbox
    gizmo: Any = None
    line: Any = None
    dragging: bool = False  # set in order on the event loop (an async callback): the page holds the gizmo
    placed: np.ndarray | None = None  # (3,) m: where the server put the gizmo last
    told: bool = False  # this drag was told that a push needs a running run
    mass: float = 0.0  # kg: the design mass the stiffness field's default was set for
    lock: threading.RLock = dataclasses.field(default_factory=threading.RLock)


def free_labels(structure) -> list[str]:
    """The push tool's choices: the free nodes' labels n1 .. (1-based), in index order."""
    return [f"n{i + 1}" for i in range(structure.n) if not structure.pinned_mask[i]]


def _push_tool(ctx: Context) -> None:
    gui, session = ctx.gui, ctx.session
    labels = free_labels(session.structure) or ["(no free node)"]
    tool = PushTool(node=gui.add_dropdown("push node", labels, initial_value=labels[-1]),
                    k=gui.add_number("push k (N/m)", round(session.push_stiffness(), 3), min=1e-6),
                    on=gui.add_checkbox("push tool (drag the gizmo)", False), mass=session.structure.total_mass)
    gui.add_markdown("push: while a run computes, drag the gizmo; a spring F = k (x_gizmo - x_node) pulls "
                     "the node from the next step on and the run records it (push_force). The default k makes "
                     "the design's whole mass ring at 1 Hz.")

    @tool.on.on_update
    def _(_) -> None:
        with tool.lock:
            session.push_mode = bool(tool.on.value)
            _place_gizmo(ctx, tool)

    @tool.node.on_update
    def _(_) -> None:
        with tool.lock:
            _place_gizmo(ctx, tool)

    def follow_design() -> None:  # a design listener: the choices are the new design's free nodes
        with tool.lock:
            labels = free_labels(session.structure) or ["(no free node)"]
            if list(tool.node.options) != labels:
                tool.node.options = labels
                tool.node.value = labels[-1]
            if session.structure.total_mass != tool.mass:  # the user's k stays while the mass does
                tool.mass = session.structure.total_mass
                tool.k.value = round(session.push_stiffness(), 3)
            _place_gizmo(ctx, tool)

    session.design_listeners.append(follow_design)
    session.view.frame_listeners.append(lambda N: _follow_frame(ctx, tool, N))


def _chosen_node(tool: PushTool, structure) -> int | None:
    label = str(tool.node.value)
    return int(label[1:]) - 1 if label in free_labels(structure) else None


def _place_gizmo(ctx: Context, tool: PushTool) -> None:
    """A new gizmo on the chosen node where it is drawn (none while the tool is off)."""
    if tool.gizmo is not None:
        tool.gizmo.remove()
        tool.gizmo = None
    tool.dragging = False
    session = ctx.session
    node = _chosen_node(tool, session.structure)
    if not tool.on.value or node is None:
        return
    N = session.view.N if session.view.N is not None else session.structure.N
    tool.placed = np.array(N[:, node], dtype=float)
    h = ctx.client.scene.add_transform_controls("/push/gizmo", scale=GIZMO_SCALE, disable_rotations=True,
                                                 position=tuple(float(v) for v in tool.placed))
    tool.gizmo = h

    @h.on_update
    async def _(event) -> None:  # on the event loop, in the order of the page's messages: never blocks
        if tool.gizmo is h:
            tool.dragging = event.phase != "end"

    @h.on_update
    def _(event) -> None:  # on the thread pool: phases may arrive out of order, a late one of an old gizmo too
        if event.phase == "end":
            session.release()
            with tool.lock:
                if tool.gizmo is h:
                    tool.told = False
                    _place_gizmo(ctx, tool)  # back on the node (the page's drag state goes with the old one)
            return
        if tool.gizmo is not h:  # a late update of a drag that has ended
            return
        try:
            k = float(tool.k.value)
        except (TypeError, ValueError):
            k = session.push_stiffness()
        pulled = session.pull(node, np.asarray(event.target.position, dtype=float), k)
        if not pulled and not session.computing and not tool.told:
            tool.told = True
            session.notify("push", "a push acts on a run while it computes: press Run, then drag", False)


def _follow_frame(ctx: Context, tool: PushTool, N: np.ndarray) -> None:
    """Each frame drawn: the gizmo stays on its node (unless dragged) and the frame's recorded push shows."""
    session = ctx.session
    node, gizmo, placed = _chosen_node(tool, session.structure), tool.gizmo, tool.placed
    # the gizmo follows its node unless the page holds it (dragging, or moved since the server placed it)
    if gizmo is not None and node is not None and not tool.dragging and placed is not None \
            and np.allclose(gizmo.position, placed) and not np.allclose(N[:, node], placed):
        tool.placed = np.array(N[:, node], dtype=float)
        gizmo.position = tuple(float(v) for v in tool.placed)
    live = session.live
    k_frame = session.frame_index()
    F = live.push_at(k_frame) if live is not None and k_frame >= 0 and live.dyn.structure is session.structure \
        else None
    try:
        k = float(tool.k.value)
    except (TypeError, ValueError):
        k = 0.0
    cols = np.flatnonzero(np.abs(F).max(axis=0) > 0) if F is not None and k > 0 else ()
    if not len(cols):
        if tool.line is not None:
            tool.line.visible = False
        return
    pts = np.stack([N[:, cols].T, (N[:, cols] + F[:, cols] / k).T], axis=1).astype(np.float32)
    if tool.line is None or len(tool.line.points) != len(pts):
        if tool.line is not None:
            tool.line.remove()
        tool.line = ctx.client.scene.add_line_segments("/push/line", pts, viser_rgb(np.tile(PUSH, (len(pts), 2, 1))),
                                                       thickness=PUSH_WIDTH, thickness_units="screen")
    else:
        tool.line.points = pts
        tool.line.visible = True
