"""Loads and start panel: what the scenario does to the design besides its objectives — gravity (on/off,
its vector), constant node loads (the scenario's ``external_forces``, N per node: listed by node label,
added on the selected nodes, edited numerically or by dragging the arrow's tip with a gizmo, drawn in the
scene as arrows under ``/loads``), the start (initial velocities per node, or a seeded perturbation of the
velocities or the positions: random or along a natural mode) and the integrator.

Everything lives in ``Session.run_settings`` through :meth:`~studio.session.Session.set_run_fields`: each
change is checked as a scenario file's field would be, is one undoable step, is what "Save scenario"
writes and what ``tensegrity simulate`` runs.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np
import viser

from structures import formats
from structures.analysis import modes
from structures.dynamics import Dynamics
from structures.export.colors import viser_rgb
from structures.integrate import project_state
from structures.model import Structure, StructureError

from ..text import md_text
from . import Context
from .analysis import DEFAULT_GRAVITY, PLANAR_GRAVITY, design_size

NONE = "-"  # the load dropdown when no node carries a load
ARROW_FRACTION = 0.25  # the largest load's arrow is this fraction of the design's size long
LOAD_COLOR = np.array([[200, 30, 160]], dtype=np.uint8)  # magenta: apart from tension colours and amber
ARROWS = "/loads/arrows"  # scene path of the load arrows
TIP = "/loads/tip"  # scene path of the gizmo on the chosen load's arrow tip
DEFAULT_LOAD_N = 1.0  # N: a new load's size when the force field is zero, along gravity's default direction
DRAG_ROUNDOFF = 1e-9  # a dragged load's components this small relative to its largest are round-off
PERTURBATIONS = ("random", "mode")
PERTURBED = {"velocity": "initial_velocities", "position": "initial_nodes"}  # what a perturbation sets
DEFAULT_PERTURBATION = 0.01  # m/s or m: the largest node speed or offset of a perturbation


# ============================================================================ pure parts
def default_gravity(s: Structure) -> tuple[float, float, float]:
    """m/s^2: gravity when switched on without a vector of its own: -z, or -y in a planar design's plane
    (the Analysis panel's convention)."""
    return PLANAR_GRAVITY if s.planar else DEFAULT_GRAVITY


def loaded_nodes(W: np.ndarray | None) -> list[int]:
    """The nodes (0-based) that carry a nonzero load in ``W`` (3, n) N, in order."""
    if W is None:
        return []
    return [int(i) for i in np.flatnonzero(np.any(np.asarray(W) != 0, axis=0))]


def with_load(W: np.ndarray | None, n: int, nodes: list[int], force: np.ndarray) -> np.ndarray | None:
    """(3, n) N: ``W`` (None: no loads) with the load on each of ``nodes`` set to ``force`` (3,) N; None
    when no load is left (the format's default)."""
    out = np.zeros((3, n)) if W is None else np.array(W, dtype=float)
    out[:, nodes] = np.asarray(force, dtype=float).reshape(3, 1)
    return out if out.any() else None


def arrow_scale(W: np.ndarray | None, size: float) -> float:
    """m/N: arrows drawn this long per newton, so that the largest load's arrow is :data:`ARROW_FRACTION`
    of the design's ``size`` (m); 0 without loads."""
    top = float(np.linalg.norm(W, axis=0).max(initial=0.0)) if W is not None else 0.0
    return ARROW_FRACTION * size / top if top > 0 else 0.0


def arrow_points(N: np.ndarray, W: np.ndarray | None, scale: float) -> np.ndarray:
    """(k, 2, 3) m: one arrow per loaded node, from the node at N (3, n) to N + scale W (scale m/N)."""
    nodes = loaded_nodes(W)
    start = N[:, nodes].T
    return np.stack([start, start + scale * np.asarray(W)[:, nodes].T], axis=1) if nodes else np.zeros((0, 2, 3))


def dragged_force(tip: np.ndarray, base: np.ndarray, scale: float) -> np.ndarray:
    """(3,) N: the load whose arrow from ``base`` (3,) m ends at ``tip`` (3,) m at ``scale`` m/N; components
    below :data:`DRAG_ROUNDOFF` of the largest are round-off of the gizmo's pose (a drag in a design's plane
    leaves the load in it) and set to 0."""
    F = (np.asarray(tip, dtype=float) - np.asarray(base, dtype=float)) / scale
    F[np.abs(F) <= DRAG_ROUNDOFF * np.abs(F).max(initial=0.0)] = 0.0
    return F


def loads_text(W: np.ndarray | None, labels: tuple[str, ...], scale: float) -> str:
    """The loads by node label with their components (N), and the arrows' scale (markdown)."""
    nodes = loaded_nodes(W)
    if not nodes:
        return "no node loads"
    rows = [f"{md_text(labels[i])}: [{', '.join(f'{x:.4g}' for x in W[:, i])}] N (|F| = "
            f"{float(np.linalg.norm(W[:, i])):.4g} N)" for i in nodes]
    return "  \n".join(rows) + f"  \narrows: 1 N is drawn {scale:.3g} m long (largest load = " \
                               f"{ARROW_FRACTION:g} of the design's size)"


def _positive(value: float, field: str, unit: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not (math.isfinite(value) and value > 0):
        raise StructureError(f"{field}: must be a positive number of {unit}, got {value!r}")
    return float(value)


def perturbation_shape(s: Structure, kind: str, seed: int = 0, mode: int = 1,
                       N: np.ndarray | None = None) -> np.ndarray:
    """(3, n) a direction of small motion of ``s`` at N (3, n, default the reference shape), its largest
    node norm 1, along which the bars keep their lengths to first order (b_i . b_i' = 0, Eq. 2.37's
    constraint).

    "random": standard normal values at the free nodes (in the plane of a planar design) from
    ``numpy.random.default_rng(seed)``, projected onto those constraints in the M metric
    (:func:`structures.integrate.project_state`). "mode": natural mode ``mode`` (1-based, lowest first) of
    small oscillation about the reference shape (:func:`structures.analysis.modes`, Eq. 2.39b mass).
    StructureError (naming the field) for a bad figure or a design without such a motion."""
    N = s.N if N is None else np.asarray(N, dtype=float)
    if kind == "random":
        if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
            raise StructureError(f"perturbation seed: must be a whole number >= 0, got {seed!r}")
        V = np.random.default_rng(int(seed)).standard_normal((3, s.n))
        if s.planar:
            V[2] = 0.0
        _, V, _ = project_state(Dynamics(s), N, V)
    elif kind == "mode":
        m = modes(s)
        if isinstance(mode, bool) or not isinstance(mode, (int, np.integer)) or not 1 <= mode <= len(m.shapes):
            raise StructureError(f"perturbation mode: must be 1 to {len(m.shapes)} (the design's modes), "
                                 f"got {mode!r}")
        V = np.array(m.shapes[int(mode) - 1])
    else:
        raise StructureError(f"perturbation: unknown kind {kind!r} (known: {', '.join(PERTURBATIONS)})")
    top = float(np.linalg.norm(V, axis=0).max(initial=0.0))
    if not top > 1e-12:
        raise StructureError("perturbation: the design has no free motion to perturb (every node pinned or "
                             "held by the bars)")
    return V / top


def perturbation_velocities(s: Structure, kind: str, speed: float, seed: int = 0, mode: int = 1,
                            N: np.ndarray | None = None) -> np.ndarray:
    """(3, n) m/s: an initial velocity along :func:`perturbation_shape` whose largest node speed is
    ``speed`` (m/s); it keeps the bar lengths (exactly: the constraint on velocities is linear)."""
    speed = _positive(speed, "perturbation speed", "m/s")
    return speed * perturbation_shape(s, kind, seed, mode, N)


def perturbed_nodes(s: Structure, kind: str, offset: float, seed: int = 0, mode: int = 1,
                    N: np.ndarray | None = None) -> np.ndarray:
    """(3, n) m: the start N (default the reference shape) moved ``offset`` m (the largest node's, to first
    order) along :func:`perturbation_shape`, then brought back onto the bar lengths (the M-metric projection
    of :func:`structures.integrate.project_state`; pins stay)."""
    offset = _positive(offset, "perturbation offset", "m")
    N = s.N if N is None else np.asarray(N, dtype=float)
    moved, _, err = project_state(Dynamics(s), N + offset * perturbation_shape(s, kind, seed, mode, N),
                                  np.zeros_like(N))
    if not err <= 1e-12:
        raise StructureError(f"perturbation offset: {offset:g} m is too large to keep the bar lengths "
                             f"(error {err:.3g}); try a smaller one")
    return moved


def perturbation_note(kind: str, field: str, size: float, seed: int, mode: int) -> str:
    """How a perturbation was made, in words (what the panel states beside the start): ``field``
    "velocity" (``size`` m/s) or "position" (``size`` m)."""
    how = f"random, seed {seed}" if kind == "random" else f"along mode {mode}"
    what = f"largest node speed {size:g} m/s" if field == "velocity" else f"largest node offset {size:g} m"
    return f"perturbation {how}, {what}"


def start_text(s: Structure, N0: np.ndarray | None, V: np.ndarray | None, note: str = "") -> str:
    """Where and how the run starts, in words (markdown): at the reference shape or offset from it (the
    nodes by label, the largest offset), at rest or with initial velocities (the nodes, the largest speed),
    with ``note`` (how the panel made them) when known."""
    def nodes(d: np.ndarray) -> str:
        moving = [s.labels[i] for i in np.flatnonzero(d > 0)]
        return md_text(", ".join(moving[:8]) + (f" and {len(moving) - 8} more" if len(moving) > 8 else ""))

    parts = []
    if N0 is not None and np.any(N0 != s.N):
        d = np.linalg.norm(np.asarray(N0) - s.N, axis=0)
        parts.append(f"offset from the reference shape on {nodes(d)} (largest {float(d.max()):.3g} m)")
    if V is not None and np.any(V):
        v = np.linalg.norm(V, axis=0)
        parts.append(f"initial velocities on {nodes(v)} (largest {float(v.max()):.3g} m/s)")
    text = "start: " + ("; ".join(parts) if parts else "at rest")
    return text + (f" · {md_text(note)}" if note else "")


def integrator_text(integrator: str, dt: float, closed_loop: bool) -> str:
    """What runs with which integrator: the studio always steps RK4 at dt; the CLI runs the file's."""
    if integrator == "rk4":
        return (f"rk4 at dt = {dt:g} s (dt: Simulation panel): the studio and `tensegrity simulate` take the "
                "same steps")
    return (f"the studio previews with rk4 at dt = {dt:g} s; `tensegrity simulate` runs {integrator} "
            "(adaptive, rtol/atol) as saved" + ("; closed-loop runs need rk4" if closed_loop else ""))


# ============================================================================ the panel
@dataclasses.dataclass
class LoadsPanel:
    """The panel's controls and what it draws (see the module doc)."""

    gravity_on: viser.GuiCheckboxHandle
    gravity: viser.GuiVector3Handle
    loads: viser.GuiMarkdownHandle
    load_node: viser.GuiDropdownHandle
    force: viser.GuiVector3Handle
    add_load: viser.GuiButtonHandle
    remove_load: viser.GuiButtonHandle
    start: viser.GuiMarkdownHandle
    velocity: viser.GuiVector3Handle
    set_velocity: viser.GuiButtonHandle
    perturbation: viser.GuiDropdownHandle
    perturb_field: viser.GuiDropdownHandle
    speed: viser.GuiNumberHandle
    seed: viser.GuiNumberHandle
    mode: viser.GuiNumberHandle
    perturb: viser.GuiButtonHandle
    at_rest: viser.GuiButtonHandle
    at_reference: viser.GuiButtonHandle
    integrator: viser.GuiDropdownHandle
    rtol: viser.GuiNumberHandle
    atol: viser.GuiNumberHandle
    integrator_note: viser.GuiMarkdownHandle
    arrows: Any = None  # viser ArrowsHandle of the loads drawn, or None
    gizmo: viser.TransformControlsHandle | None = None
    gizmo_for: tuple[Structure, int] | None = None  # the design and node whose load the gizmo drags
    tip_base: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(3))  # the node drawn there, m
    scale: float = 0.0  # m/N of the arrows drawn
    dragging: bool = False
    following: bool = False  # the widgets are being set from the session (not a user's change)
    made: tuple[str, Any, str] | None = None  # (field, its value, how): the perturbation this panel set last


def build(ctx: Context) -> None:
    panel = _make_controls(ctx.gui, ctx.session)
    ctx.loads_panel = panel
    _attach_gravity(panel, ctx)
    _attach_loads(panel, ctx)
    _attach_start(panel, ctx)
    _attach_integrator(panel, ctx)
    ctx.session.design_listeners.append(lambda: _follow(panel, ctx))
    ctx.session.view.frame_listeners.append(lambda N: _draw(panel, ctx, N))
    ctx.refreshers.append(lambda: _refresh(panel, ctx.session))
    _follow(panel, ctx)


def _make_controls(gui, session) -> LoadsPanel:
    s, r = session.structure, session.run_settings
    g = r.get("gravity")
    with gui.add_folder("Loads and start", expand_by_default=False):
        gravity_on = gui.add_checkbox("gravity in the run", g is not None)
        gravity = gui.add_vector3("g (m/s^2)", tuple(default_gravity(s) if g is None else g), step=0.01)
        loads = gui.add_markdown("")
        load_node = gui.add_dropdown("load at node", [NONE])
        force = gui.add_vector3("force (N)", (0.0, 0.0, 0.0), step=0.01,
                                hint="the chosen node's load; drag the arrow's tip in the scene to change it")
        add_load = gui.add_button("Add load on selected nodes")
        remove_load = gui.add_button("Remove load")
        start = gui.add_markdown("")
        velocity = gui.add_vector3("velocity (m/s)", (0.0, 0.0, 0.0), step=0.001)
        set_velocity = gui.add_button("Set velocity of selected nodes")
        perturbation = gui.add_dropdown("perturbation", list(PERTURBATIONS), initial_value="random")
        perturb_field = gui.add_dropdown("perturb the", list(PERTURBED), initial_value="velocity")
        speed = gui.add_number("largest node speed (m/s) or offset (m)", DEFAULT_PERTURBATION, min=1e-9,
                               step=0.001)
        seed = gui.add_number("seed", 0, min=0, step=1)
        mode = gui.add_number("along mode (1 = lowest)", 1, min=1, step=1)
        perturb = gui.add_button("Apply perturbation")
        at_rest = gui.add_button("Start at rest")
        at_reference = gui.add_button("Start at the reference shape")
        integrator = gui.add_dropdown("integrator", list(formats.INTEGRATORS),
                                      initial_value=r.get("integrator", formats.DEFAULT_INTEGRATOR))
        rtol = gui.add_number("rtol", float(r.get("rtol", formats.DEFAULT_RTOL)), min=1e-14, step=1e-10)
        atol = gui.add_number("atol", float(r.get("atol", formats.DEFAULT_ATOL)), min=1e-16, step=1e-12)
        integrator_note = gui.add_markdown("")
    return LoadsPanel(gravity_on, gravity, loads, load_node, force, add_load, remove_load, start, velocity,
                      set_velocity, perturbation, perturb_field, speed, seed, mode, perturb, at_rest, at_reference,
                      integrator, rtol, atol, integrator_note)


def _user(panel: LoadsPanel) -> bool:
    """Whether a widget's update is a user's (viser calls on_update for the server's own sets too)."""
    return not panel.following


# ---------------------------------------------------------------------------- gravity
def _attach_gravity(panel: LoadsPanel, ctx: Context) -> None:
    session = ctx.session

    def apply(_) -> None:
        if _user(panel):
            g = np.array(panel.gravity.value, dtype=float) if panel.gravity_on.value else None
            if not session.set_run_fields({"gravity": g}, "gravity"):
                _follow(panel, ctx)

    panel.gravity_on.on_update(apply)
    panel.gravity.on_update(apply)


# ---------------------------------------------------------------------------- node loads
def _attach_loads(panel: LoadsPanel, ctx: Context) -> None:
    session = ctx.session

    @panel.add_load.on_click
    def _(_) -> None:
        nodes, s, W = _selected(session, "external_forces", "load", "load")
        if not nodes:
            return
        F = np.array(panel.force.value, dtype=float)
        if not F.any():
            F = DEFAULT_LOAD_N * np.array(default_gravity(s)) / np.linalg.norm(default_gravity(s))
        labels = ", ".join(s.labels[i] for i in nodes)
        if session.set_run_fields({"external_forces": with_load(W, s.n, nodes, F)}, f"load on {labels}"):
            _choose(panel, ctx, nodes[0])

    @panel.remove_load.on_click
    def _(_) -> None:
        node = _chosen(panel, session.structure)
        if node is None:
            session.notify("load", "choose a loaded node first", True)
            return
        with session.lock:
            s, W = session.structure, session.run_settings.get("external_forces")
        session.set_run_fields({"external_forces": with_load(W, s.n, [node], np.zeros(3))},
                               f"remove the load on {s.labels[node]}")

    @panel.load_node.on_update
    def _(_) -> None:
        if _user(panel):
            _follow(panel, ctx)

    @panel.force.on_update
    def _(_) -> None:
        node = _chosen(panel, session.structure)
        if _user(panel) and node is not None:
            _set_load(panel, ctx, node, np.array(panel.force.value, dtype=float))


def _selected(session, field: str, title: str, verb: str) -> tuple[list[int], Structure, Any]:
    """(selected nodes, design, the run setting ``field``) read together; no nodes: the user is told to
    select the nodes to ``verb`` first."""
    with session.lock:
        nodes, s = list(session.selected_nodes), session.structure
        value = session.run_settings.get(field)
    if not nodes:
        session.notify(f"{title}: refused", f"select the nodes to {verb} first (click them in the scene)", True)
    return nodes, s, value


def _chosen(panel: LoadsPanel, s: Structure) -> int | None:
    """The node (0-based) chosen in the load dropdown, or None."""
    value = panel.load_node.value
    return s.labels.index(value) if value in s.labels else None


def _choose(panel: LoadsPanel, ctx: Context, node: int) -> None:
    panel.following = True
    try:
        panel.load_node.value = ctx.session.structure.labels[node]
    finally:
        panel.following = False
    _follow(panel, ctx)


def _set_load(panel: LoadsPanel, ctx: Context, node: int, F: np.ndarray) -> bool:
    session = ctx.session
    with session.lock:
        s, W = session.structure, session.run_settings.get("external_forces")
    ok = session.set_run_fields({"external_forces": with_load(W, s.n, [node], F)}, f"load on {s.labels[node]}")
    if not ok:
        _follow(panel, ctx)
    return ok


# ---------------------------------------------------------------------------- the start
def _attach_start(panel: LoadsPanel, ctx: Context) -> None:
    session = ctx.session

    @panel.set_velocity.on_click
    def _(_) -> None:
        nodes, s, V = _selected(session, "initial_velocities", "velocity", "set moving")
        if not nodes:
            return
        out = np.zeros((3, s.n)) if V is None else np.array(V, dtype=float)
        out[:, nodes] = np.array(panel.velocity.value, dtype=float).reshape(3, 1)
        session.set_run_fields({"initial_velocities": out if out.any() else None},
                               "velocity of " + ", ".join(s.labels[i] for i in nodes))

    @panel.perturb.on_click
    def _(_) -> None:
        _perturb(panel, ctx)

    @panel.at_rest.on_click
    def _(_) -> None:
        session.set_run_fields({"initial_velocities": None}, "start at rest")

    @panel.at_reference.on_click
    def _(_) -> None:
        session.set_run_fields({"initial_nodes": None}, "start at the reference shape")


def _perturb(panel: LoadsPanel, ctx: Context) -> None:
    """Set the perturbation the widgets describe (velocity or position) and say how it was made."""
    session = ctx.session
    kind, field, size = panel.perturbation.value, panel.perturb_field.value, float(panel.speed.value)
    seed, mode = panel.seed.value, panel.mode.value
    with session.lock:
        s, N0 = session.structure, session.run_settings.get("initial_nodes")
    try:
        seed, mode = _whole(seed, "perturbation seed"), _whole(mode, "perturbation mode")
        make = perturbation_velocities if field == "velocity" else perturbed_nodes
        value = make(s, kind, size, seed, mode, N0 if field == "velocity" else None)
    except StructureError as exc:
        session.notify("perturbation: refused", str(exc), True)
        return
    note = perturbation_note(kind, field, size, seed, mode)
    previous, panel.made = panel.made, (PERTURBED[field], value, note)
    if session.set_run_fields({PERTURBED[field]: value}, "perturbation"):
        session.notify("perturbation", f"{field} set: {note}", False)
    else:
        panel.made = previous


def _whole(value: float, field: str) -> int:
    """A number widget's value as a whole number; StructureError naming ``field`` when it is none."""
    if not (math.isfinite(value) and float(value).is_integer()):
        raise StructureError(f"{field}: must be a whole number, got {value!r}")
    return int(value)


# ---------------------------------------------------------------------------- integrator
def _attach_integrator(panel: LoadsPanel, ctx: Context) -> None:
    session = ctx.session

    def apply(_) -> None:
        if _user(panel):
            if not session.set_run_fields({"integrator": panel.integrator.value, "rtol": float(panel.rtol.value),
                                           "atol": float(panel.atol.value)}, "integrator"):
                _follow(panel, ctx)

    for h in (panel.integrator, panel.rtol, panel.atol):
        h.on_update(apply)


# ---------------------------------------------------------------------------- following the session
def _follow(panel: LoadsPanel, ctx: Context) -> None:
    """Show the session's run settings in the widgets (after any change: this panel's, an undo, a file) and
    redraw the arrows and the gizmo."""
    session = ctx.session
    with session.lock:
        s, r = session.structure, dict(session.run_settings)
    W = r.get("external_forces")
    chosen = _show_settings(panel, s, r)
    panel.remove_load.disabled = chosen == NONE
    made = panel.made
    note = made[2] if made is not None and _same(r.get(made[0]), made[1]) else ""
    panel.start.content = start_text(s, r.get("initial_nodes"), r.get("initial_velocities"), note)
    _refresh(panel, session)
    panel.scale = arrow_scale(W, design_size(s.N))
    panel.loads.content = loads_text(W, tuple(s.labels), panel.scale)
    with session.lock:  # as the frame listener draws: one writer of the arrows and the gizmo at a time
        _draw(panel, ctx, session.view.N if session.view.N is not None else s.N)


def _same(a: np.ndarray | None, b: np.ndarray) -> bool:
    return a is not None and np.shape(a) == np.shape(b) and bool(np.array_equal(a, b))


def _show_settings(panel: LoadsPanel, s: Structure, r: dict[str, Any]) -> str:
    """Set the widgets to the run settings ``r`` of design ``s`` (not taken for a user's change); returns the
    load dropdown's choice (a loaded node's label, or :data:`NONE`)."""
    g, W = r.get("gravity"), r.get("external_forces")
    options = [NONE, *(s.labels[i] for i in loaded_nodes(W))]
    chosen = panel.load_node.value if panel.load_node.value in options else options[min(1, len(options) - 1)]
    panel.following = True
    try:
        panel.gravity_on.value = g is not None
        panel.gravity.value = tuple(float(x) for x in (default_gravity(s) if g is None else g))
        if list(panel.load_node.options) != options:
            panel.load_node.options = options
        panel.load_node.value = chosen
        if chosen != NONE:
            panel.force.value = tuple(float(x) for x in W[:, s.labels.index(chosen)])
        panel.integrator.value = r.get("integrator", formats.DEFAULT_INTEGRATOR)
        panel.rtol.value = float(r.get("rtol", formats.DEFAULT_RTOL))
        panel.atol.value = float(r.get("atol", formats.DEFAULT_ATOL))
    finally:
        panel.following = False
    panel.rtol.visible = panel.atol.visible = panel.integrator.value in formats.ADAPTIVE_INTEGRATORS
    return chosen


def _refresh(panel: LoadsPanel, session) -> None:
    """The integrator's note (dt and the run's mode are set in the Simulation panel: read a few times a second)."""
    r = session.run_settings
    text = integrator_text(r.get("integrator", formats.DEFAULT_INTEGRATOR), float(r["dt"]),
                           bool(r.get("closed_loop", True)) and bool(session.control))
    if panel.integrator_note.content != text:
        panel.integrator_note.content = text


def _draw(panel: LoadsPanel, ctx: Context, N: np.ndarray) -> None:
    """The load arrows at the nodes as drawn (N (3, n) m: at rest or the playback's frame), and the gizmo on
    the chosen load's tip while the design is still (a frame listener: called on every frame drawn, under
    the session's lock)."""
    session = ctx.session
    s, W = session.structure, session.run_settings.get("external_forces")
    if W is None or np.shape(W) != (3, s.n) or np.shape(N) != (3, s.n) or not loaded_nodes(W):
        _remove_arrows(panel)
        _remove_gizmo(panel)
        return
    pts = arrow_points(N, W, panel.scale)
    if panel.arrows is None or len(panel.arrows.points) != len(pts):
        _remove_arrows(panel)
        size = design_size(s.N)
        panel.arrows = ctx.client.scene.add_arrows(ARROWS, pts, viser_rgb(LOAD_COLOR)[0], shaft_radius=0.006 * size,
                                                   head_radius=0.015 * size, head_length=0.04 * size)
    else:
        panel.arrows.points = pts.astype(np.float32)
    node = _chosen(panel, s)
    if node is None or not W[:, node].any() or session.playing:
        _remove_gizmo(panel)
        return
    if panel.dragging and _gizmo_on(panel, s, node):
        return  # the user holds it: it is not moved under the mouse
    tip = N[:, node] + panel.scale * W[:, node]
    if panel.gizmo is None or not _gizmo_on(panel, s, node):
        _place_gizmo(panel, ctx, node, N[:, node], tip)
    else:
        panel.tip_base = np.array(N[:, node], dtype=float)
        panel.gizmo.position = tuple(float(x) for x in tip)


def _gizmo_on(panel: LoadsPanel, s: Structure, node: int) -> bool:
    """Whether the gizmo drags the load on ``node`` of the design ``s`` (that very design object)."""
    return panel.gizmo_for is not None and panel.gizmo_for[0] is s and panel.gizmo_for[1] == node


def _place_gizmo(panel: LoadsPanel, ctx: Context, node: int, base: np.ndarray, tip: np.ndarray) -> None:
    _remove_gizmo(panel)
    size = design_size(ctx.session.structure.N)
    h = ctx.client.scene.add_transform_controls(TIP, scale=0.3 * size, disable_rotations=True,
                                                position=tuple(float(x) for x in tip))
    structure = ctx.session.structure
    panel.gizmo, panel.gizmo_for, panel.tip_base = h, (structure, node), np.array(base, dtype=float)

    @h.on_update
    def _(event) -> None:  # the load follows the tip at the drag's end: F = (tip - node) / scale
        if panel.gizmo is not h:
            return
        panel.dragging = event.phase != "end"
        if event.phase != "end":
            return
        if structure is not ctx.session.structure or panel.scale <= 0:
            _remove_gizmo(panel)  # a stale gizmo never sets a load on an old design's node
            return
        _set_load(panel, ctx, node, dragged_force(event.target.position, panel.tip_base, panel.scale))


def _remove_gizmo(panel: LoadsPanel) -> None:
    h, panel.gizmo, panel.gizmo_for, panel.dragging = panel.gizmo, None, None, False
    if h is not None:
        h.remove()


def _remove_arrows(panel: LoadsPanel) -> None:
    h, panel.arrows = panel.arrows, None
    if h is not None:
        h.remove()
