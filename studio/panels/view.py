"""View panel: the camera framed on the design and its targets (on load, on a preset or file, at a run's
start; the "fit" button), the named views of the CLI's videos (iso, top, front, side), a follow mode for
playback, a ground grid, an axis triad and the labels n1.., b1.., s1..

A design is framed from its bounding box and its targets' (:func:`studio.framing.frame_points`) into the part
of the canvas left of the control panel; planar designs open face-on. The camera is set from the refresh
thread (a tab's camera is known only once its page has reported it); every change of the design marks the
view for a new frame, applied when the design's box moved or grew (:func:`studio.framing.needs_reframe`),
so an added string or a nudged node leaves the user's camera alone.
"""

from __future__ import annotations

import dataclasses
import math
import threading
from typing import Any

import numpy as np

from .. import framing
from . import Context

VIEW_BUTTONS = ("fit", "iso", "top", "front", "side")
PANEL_PX = 420.0  # px: the control panel's width (control_width="large") over the canvas's right side
MIN_CANVAS_PX = 1000.0  # below this viser's layout puts the panel under the canvas (mobile)
GRID_CELLS = 10  # about this many cells across the design
TRIAD_FRACTION = 0.12  # the axis triad's length, as a fraction of the design's diagonal
FOV_DEG = 45.0  # vertical field of view set when framing (viser's 75 deg distorts a framed design)


@dataclasses.dataclass
class ViewState:
    """One tab's view: which named view frames the design, the box framed last (lo, hi), whether a new
    frame is due (``pending``: "auto" after a design change, "force" for a button or a run's start), the run
    seen last (a new one is framed) and the follow mode's last centroid (m)."""

    view: str = "iso"
    framed: tuple[np.ndarray, np.ndarray] | None = None
    pending: str | None = "force"
    run: Any = None
    follow: bool = False
    centroid: tuple[np.ndarray, np.ndarray] | None = None  # follow mode: camera and look-at minus centroid
    box_offset: tuple[np.ndarray, np.ndarray] | None = None  # follow mode: the framed box minus the centroid
    lock: threading.Lock = dataclasses.field(default_factory=threading.Lock)


def visible_fraction(width_px: float) -> float:
    """The fraction of a canvas ``width_px`` wide not under the control panel (all of it on a narrow,
    mobile layout)."""
    if width_px < MIN_CANVAS_PX:
        return 1.0
    return max(0.3, (width_px - PANEL_PX) / width_px)


def design_points(session) -> np.ndarray:
    """(3, m) what a frame must show: the nodes as drawn and the targets (``Session.rest_reference``, NaN
    coordinates taken from the node)."""
    N = session.view.N if session.view.N is not None else session.structure.N
    ref = session.rest_reference()
    if ref is None or ref.shape != N.shape:
        return N
    keep = np.isfinite(ref).any(axis=0)
    return np.concatenate([N, np.where(np.isfinite(ref), ref, N)[:, keep]], axis=1)


def nice_step(length: float) -> float:
    """A round grid cell (1, 2 or 5 x 10^k m) near ``length`` / GRID_CELLS."""
    raw = max(length / GRID_CELLS, 1e-6)
    k = math.floor(math.log10(raw))
    return min((m * 10.0 ** k for m in (1, 2, 5, 10)), key=lambda v: abs(math.log(v / raw)))


def apply_pose(client, pose: framing.Pose) -> None:
    """Move the tab's camera to ``pose`` in one update.

    The order matters to the page's orbit controls: a new position is re-aimed at the current look-at
    point, and a new look-at point turns the camera where it stands; viser's ``position`` setter also sends
    the look-at point shifted by the move. So: up, look-at, position, look-at again (the last one undoes the
    shifted look-at)."""
    cam = client.camera
    with client.atomic():
        cam.up_direction = pose.up
        cam.look_at = pose.look_at
        cam.position = pose.position
        cam.look_at = pose.look_at


def frame(ctx: Context, state: ViewState, view: str | np.ndarray, points: np.ndarray | None = None) -> None:
    """Frame the design and its targets (or ``points`` (3, m), m) in ``view`` (a name, or a viewing
    direction (3,)); raises AssertionError while the tab's camera is unknown."""
    cam = ctx.client.camera
    P = design_points(ctx.session) if points is None else points
    pad = float(np.max(ctx.session.view.sizes.node)) if ctx.session.view.sizes is not None else 0.0
    fov = math.radians(FOV_DEG)
    pose = framing.frame_points(P, view, fov, float(cam.aspect),
                                visible_width=visible_fraction(float(cam.image_width)), pad=pad)
    cam.fov = fov
    apply_pose(ctx.client, pose)
    state.framed = framing.bounding_box(P)
    state.centroid = state.box_offset = None  # follow mode takes its offsets from this frame


def outside(box: tuple[np.ndarray, np.ndarray], framed: tuple[np.ndarray, np.ndarray], tol: float = 0.02) -> bool:
    """Whether ``box`` (lo, hi), m, reaches out of ``framed`` by more than ``tol`` of its diagonal."""
    flo, fhi = framed
    slack = tol * max(float(np.linalg.norm(fhi - flo)), 1e-6)
    return bool(np.any(box[0] < flo - slack) or np.any(box[1] > fhi + slack))


def _keep_in_view(ctx: Context, state: ViewState) -> None:
    """During playback: when the design as drawn leaves the box framed last (a pendulum swinging wide, an
    arm deploying past its targets), frame the union of the two boxes — zooming out, never in — along the
    camera's own direction, so the user's orbit is kept. Not while the push tool is on: a camera moving
    under a gizmo being dragged makes the gizmo jump."""
    session = ctx.session
    N = session.view.N
    if not session.playing or session.push_mode or state.framed is None or N is None or not np.all(np.isfinite(N)):
        return
    box = framing.bounding_box(N)
    if not outside(box, state.framed):
        return
    cam = ctx.client.camera
    union = np.column_stack([state.framed[0], state.framed[1], box[0], box[1]])
    frame(ctx, state, cam.look_at - cam.position, points=union)  # AssertionError: camera unknown, next time


def _pending_frame(ctx: Context, state: ViewState, aids) -> None:
    """The refresher: frame when due (a design change that moved or grew the box, a button, a new run)."""
    session = ctx.session
    live = session.live
    with state.lock:
        if live is not None and live is not state.run:
            state.pending = "force"
        state.run = live
        due = state.pending
    if due is None:
        _keep_in_view(ctx, state)
        return
    box = framing.bounding_box(design_points(session))
    if due == "auto" and not framing.needs_reframe(state.framed, box):
        with state.lock:
            state.pending = None
        return
    if due == "auto" or state.framed is None:
        state.view = framing.default_view(session.structure.N)
    frame(ctx, state, state.view)  # AssertionError (camera not known yet): tried again next time
    aids.update(box)
    with state.lock:
        if state.pending == due:
            state.pending = None


class SceneAids:
    """The ground grid and the axis triad of a tab, sized to the design's box."""

    def __init__(self, scene):
        self.scene = scene
        self.grid = None
        self.triad = None
        self.show_grid = True
        self.show_triad = True
        self.box: tuple[np.ndarray, np.ndarray] | None = None

    def update(self, box: tuple[np.ndarray, np.ndarray]) -> None:
        """Grid under the design (at its lowest z, a little below a flat one), its cells round numbers;
        the triad at the origin, a fraction of the diagonal long."""
        lo, hi = box
        self.box = box
        diag = max(float(np.linalg.norm(hi - lo)), 1e-3)
        span = max(float(np.max(hi[:2] - lo[:2])), 0.2 * diag) * 1.6
        cell = nice_step(span)
        size = cell * math.ceil(span / cell)
        centre = np.round(0.5 * (lo[:2] + hi[:2]) / cell) * cell
        z = float(lo[2]) - 0.01 * diag
        if self.grid is not None:
            self.grid.remove()
        self.grid = self.scene.add_grid("/view/grid", width=size, height=size, plane="xy", cell_size=cell,
                                        section_size=5 * cell, position=(float(centre[0]), float(centre[1]), z),
                                        visible=self.show_grid, shadow_opacity=0.0)
        if self.triad is not None:
            self.triad.remove()
        L = TRIAD_FRACTION * diag
        self.triad = self.scene.add_frame("/view/axes", axes_length=L, axes_radius=0.04 * L,
                                          visible=self.show_triad)

    def set_visible(self, grid: bool, triad: bool) -> None:
        self.show_grid, self.show_triad = grid, triad
        if self.grid is not None:
            self.grid.visible = grid
        if self.triad is not None:
            self.triad.visible = triad


def _follow(ctx: Context, state: ViewState, N: np.ndarray) -> None:
    """Follow mode (a frame listener): during playback the camera keeps the offset from the design's
    centroid it had when the playback began (pause to aim it anew). The offset is the studio's own, not the
    page's reported camera, which lags behind a camera in motion."""
    session = ctx.session
    if not (state.follow and session.playing and session.live is not None):
        state.centroid = None
        return
    c = np.asarray(N, dtype=float).mean(axis=1)
    if not np.all(np.isfinite(c)):
        return
    cam = ctx.client.camera
    try:
        if state.centroid is None:  # playback began: take the offsets
            state.centroid = (cam.position - c, cam.look_at - c)
            if state.framed is not None:
                state.box_offset = (state.framed[0] - c, state.framed[1] - c)
            return
        to_eye, to_target = state.centroid
        apply_pose(ctx.client, framing.Pose(position=c + to_eye, look_at=c + to_target, up=cam.up_direction))
        if state.box_offset is not None:  # what is framed moves with the camera (_keep_in_view checks it)
            state.framed = (c + state.box_offset[0], c + state.box_offset[1])
    except (AssertionError, ValueError):  # the camera is not known yet
        state.centroid = None


def build(ctx: Context) -> ViewState:
    gui, session = ctx.gui, ctx.session
    state = ViewState()
    aids = SceneAids(ctx.client.scene)
    with gui.add_folder("View"):
        views = gui.add_button_group("Camera", list(VIEW_BUTTONS))
        follow = gui.add_checkbox("Follow the design in playback", False)
        grid = gui.add_checkbox("Ground grid", True)
        triad = gui.add_checkbox("Axis triad", True)
        labels = gui.add_checkbox("Labels n1.., b1.., s1..", False)

    @views.on_click
    def _(_) -> None:
        if views.value == "fit":
            try:
                state.view = ctx.client.camera.look_at - ctx.client.camera.position  # keep the direction
            except AssertionError:
                pass
        else:
            state.view = views.value
        with state.lock:
            state.pending = "force"  # applied by the refresher (one thread moves the camera)

    @follow.on_update
    def _(_) -> None:
        state.follow = bool(follow.value)

    @grid.on_update
    @triad.on_update
    def _(_) -> None:
        aids.set_visible(bool(grid.value), bool(triad.value))

    @labels.on_update
    def _(_) -> None:
        with session.lock:
            session.view.set_labels(bool(labels.value))
        session.draw()

    def design_changed() -> None:
        with state.lock:
            if state.pending is None:
                state.pending = "auto"

    session.design_listeners.append(design_changed)
    session.view.on_empty_click(session.clear_selection)
    session.view.frame_listeners.append(lambda N: _follow(ctx, state, N))
    ctx.refreshers.append(lambda: _pending_frame(ctx, state, aids))
    return state
