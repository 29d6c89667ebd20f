"""Sweep panel (``tensegrity studio --sweep DIR``): a sweep's results browsed on the sweep board
(:mod:`studio.sweepboard`), a scatter plot in the scene whose points load their case.

"Browse the sweep" hides the design, draws the board (the chosen columns on x and y, points coloured by
status or by a metric, the Pareto front ringed in red) and frames the camera on it; a click on a point shows its
case (parameters and metrics) and loads its design and scenario as a file would load (undoable), the
design view coming back with the camera the user had; "Back to the design" returns without loading, and so
does anything that shows the run (Run, play, a seek, a frame step: :attr:`Session.show_listeners`). The
board takes the scene's clicks while it is shown through :attr:`studio.scene.StructureView.pickers` (the
design's one click handler asks it first), so a click on the board never selects or adds anything of the
hidden design.
"""

from __future__ import annotations

import dataclasses
import math
import threading
from typing import Any

import numpy as np

from structures.model import StructureError

from .. import framing
from ..session import run_settings_of
from ..sweepboard import STATUS, Board, BoardView, Placement, SweepData, case_design, column_label, layout, \
    numeric_columns, placement_for, readout, recorded, status_counts
from ..text import md_text
from . import Context
from .view import FOV_DEG, apply_pose, visible_fraction

__all__ = ["SweepPanel", "build", "browse", "back", "choose", "STATUS_LABEL"]

STATUS_LABEL = "status"  # the colour-by entry that colours points by status
NOTHING = "No point chosen yet: browse the sweep and click a point."
CHANGED = "*The design shown is no longer this case: it was undone or edited after loading.*"


@dataclasses.dataclass
class SweepPanel:
    """One tab's Sweep folder: the sweep read at start (``data``), its widgets, the board drawn and its
    placement, whether the board is shown (``browsing``), the camera the user had before (position, look-at,
    up, fov) and the row chosen last (index into ``data.rows``). ``lock``: the session's own (one lock, so
    a design change, which calls the panel under it, and a click, which changes the design, cannot wait on
    each other)."""

    data: SweepData
    labels: dict[str, str]  # what the dropdowns show -> column
    x: Any
    y: Any
    colour: Any
    browse: Any
    back: Any
    counts: Any
    legend: Any
    picked: Any
    view: BoardView
    board: Board | None = None
    place: Placement | None = None
    browsing: bool = False
    camera: tuple | None = None
    chosen: int | None = None
    loaded: tuple[int, int] | None = None  # (row index, the session's design_version) of the case loaded last
    lock: Any = dataclasses.field(default_factory=threading.RLock)


def _default_axes(data: SweepData, columns: list[str]) -> tuple[str, str]:
    """x: the first numeric parameter (else the first column); y: the sweep's first Pareto metric when it has
    figures, else the first other column."""
    params = [p.name for p in data.sweep.parameters if p.name in columns]
    x = params[0] if params else columns[0]
    others = [c for c in columns if c != x] or [x]
    y = data.sweep.pareto[0] if data.sweep.pareto[0] in others else others[0]
    return x, y


def _make_controls(ctx: Context, data: SweepData) -> SweepPanel:
    gui = ctx.gui
    columns = numeric_columns(data)
    labels = {column_label(data, c): c for c in columns}
    names = {c: lab for lab, c in labels.items()}
    with gui.add_folder("Sweep"):
        name = md_text(data.sweep.name or data.folder.name, 200)
        gui.add_markdown(f"**{name}** — {md_text(recorded(data), 200)}")
        counts = gui.add_markdown(md_text(status_counts(data.rows), 200))
        if columns:
            x0, y0 = _default_axes(data, columns)
            x = gui.add_dropdown("x axis", list(labels), initial_value=names[x0])
            y = gui.add_dropdown("y axis", list(labels), initial_value=names[y0])
        else:  # no figures at all (every case failed, no numeric parameter): nothing to plot
            x = y = gui.add_dropdown("x axis", ["(no numeric column)"], disabled=True)
        colour = gui.add_dropdown("colour by", [STATUS_LABEL, *labels], initial_value=STATUS_LABEL)
        browse_button = gui.add_button("Browse the sweep", disabled=not columns)
        back_button = gui.add_button("Back to the design", disabled=True)
        legend = gui.add_markdown("")
        picked = gui.add_markdown(NOTHING)
    return SweepPanel(data, labels, x, y, colour, browse_button, back_button, counts, legend, picked,
                      BoardView(ctx.client.scene), lock=ctx.session.lock)


# ====================================================================== the design and the camera

def _show_design(session, visible: bool) -> None:
    """Show or hide the design's scene objects (the targets' ghost follows the next draw)."""
    v = session.view
    for h in (v.bars, v.nodes, v.strings, v.ghost, v.ghost_bars):
        if h is not None:
            h.visible = visible
    if visible:
        session.draw()


def _save_camera(client) -> tuple | None:
    """The tab's camera (position, look-at, up, fov), or None while the page has not reported it."""
    try:
        cam = client.camera
        return (np.array(cam.position), np.array(cam.look_at), np.array(cam.up_direction), float(cam.fov))
    except (AssertionError, AttributeError):
        return None


def _restore_camera(client, saved: tuple | None) -> None:
    if saved is None:
        return
    position, look_at, up, fov = saved
    try:
        client.camera.fov = fov
        apply_pose(client, framing.Pose(position=position, look_at=look_at, up=up))
    except (AssertionError, AttributeError):
        pass


def _frame_board(client, place: Placement) -> None:
    """Aim the tab's camera at the board, face-on (the ``front`` view), framed left of the control panel."""
    try:
        cam = client.camera
        fov = math.radians(FOV_DEG)
        pose = framing.frame_points(place.frame_points(), "front", fov, float(cam.aspect),
                                    visible_width=visible_fraction(float(cam.image_width)))
        cam.fov = fov
        apply_pose(client, pose)
    except (AssertionError, AttributeError):  # the page has not reported its camera yet
        pass


# ====================================================================== browsing

def _redraw(ctx: Context, panel: SweepPanel) -> bool:
    """Draw the board of the chosen columns; a choice with nothing to plot is said and leaves it as it was."""
    x, y = panel.labels.get(panel.x.value), panel.labels.get(panel.y.value)
    colour = panel.labels.get(panel.colour.value, STATUS)
    if x is None or y is None:
        return False
    try:
        board = layout(panel.data, x, y, colour)
    except StructureError as exc:
        ctx.session.notify("sweep board", str(exc), True)
        return False
    panel.board = board
    panel.view.show(board, panel.place)
    notes = [board.legend]
    if board.dropped:
        notes.append(f"{board.dropped} cases without both figures are not drawn")
    if board.thinned:
        notes.append(f"{board.thinned} more cases left out (at most {len(board.rows)} points are drawn)")
    panel.legend.content = md_text("; ".join(notes), 1000)
    return True


def browse(ctx: Context, panel: SweepPanel) -> None:
    """Show the board instead of the design and frame the camera on it (the playback paused)."""
    session = ctx.session
    with panel.lock:
        if panel.browsing:
            return
        panel.place = placement_for(framing.bounding_box(session.structure.N))
        if not _redraw(ctx, panel):
            return
        panel.browsing = True
        panel.camera = _save_camera(ctx.client)
        session.pause()
        _show_design(session, False)
        _frame_board(ctx.client, panel.place)
        panel.browse.disabled, panel.back.disabled = True, False


def back(ctx: Context, panel: SweepPanel) -> None:
    """Hide the board; the design and the camera the user had before come back."""
    with panel.lock:
        if not panel.browsing:
            return
        panel.browsing = False
        panel.view.hide()
        panel.board = None
        _show_design(ctx.session, True)
        _restore_camera(ctx.client, panel.camera)
        panel.browse.disabled, panel.back.disabled = False, True


def choose(ctx: Context, panel: SweepPanel, k: int) -> bool:
    """The board's point ``k`` clicked: show its case, then load its design and scenario (undoable) and go
    back to the design; a case that no longer builds is said in one line and the board stays. Returns
    whether the case loaded."""
    with panel.lock:
        if panel.board is None or not 0 <= k < len(panel.board.rows):
            return False
        i = panel.board.rows[k]
        row = panel.data.rows[i]
        panel.chosen = i
        panel.picked.content = readout(panel.data, row)
    case = f"sweep case {row['case'] + 1}" if isinstance(row.get("case"), int) else "sweep case"
    try:
        sc = case_design(panel.data, row)  # outside the lock: a recipe may take a while to build
    except StructureError as exc:
        ctx.session.notify(f"{case}: cannot load", str(exc), True)
        return False
    with panel.lock:
        if not panel.browsing or panel.chosen != i:  # gone back, or another point clicked meanwhile
            return False
        back(ctx, panel)  # first: the design view's own framing then follows the new design
        panel.loaded = None
        ctx.session.set_design(sc.structure, sc.control, f"load {case}", run=run_settings_of(sc))
        panel.loaded = (i, ctx.session.design_version)
    return True


def _claim(ctx: Context, panel: SweepPanel):
    """The board's part of the scene-wide click (:attr:`StructureView.pickers`): while it is shown it takes
    every click, and a click on a point chooses that point."""
    def claim(origin, direction, pixel_angle: float) -> bool:
        if not panel.browsing:
            return False
        k = panel.view.pick(origin, direction, pixel_angle)
        if k is not None:
            choose(ctx, panel, k)
        return True

    return claim


def build(ctx: Context, data: SweepData) -> SweepPanel:
    """The Sweep folder of a tab, for the sweep ``data`` (read once at the studio's start)."""
    panel = ctx.sweep_panel = _make_controls(ctx, data)
    session = ctx.session

    @panel.browse.on_click
    def _(_) -> None:
        browse(ctx, panel)

    @panel.back.on_click
    def _(_) -> None:
        back(ctx, panel)

    @panel.x.on_update
    @panel.y.on_update
    @panel.colour.on_update
    def _(_) -> None:
        with panel.lock:
            if panel.browsing:
                _redraw(ctx, panel)

    def design_changed() -> None:  # an undo or a preset while browsing: the design view comes back
        if panel.browsing:
            back(ctx, panel)
        if panel.loaded is not None and panel.loaded[1] != session.design_version:  # undone or edited since
            panel.picked.content = readout(panel.data, panel.data.rows[panel.loaded[0]]) + "\n\n" + CHANGED
            panel.loaded = None

    session.design_listeners.append(design_changed)
    session.show_listeners.append(lambda: back(ctx, panel))  # Run, play, a seek: the design and its run show
    session.view.pickers.insert(0, _claim(ctx, panel))  # first: while shown, the board takes every click
    return panel
