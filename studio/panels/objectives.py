"""Objectives panel: nodes of interest from the selection, axes, a target set by dragging a gizmo (its
ghost drawn in the scene), trajectory and gains, the deployment target (Sec. 4.3), and the controller's
diagnostics (Check, run off the GUI thread) with one-click fixes.

Everything here belongs to one design: every change of the design or its objectives (edit, preset, file,
undo, redo: ``Session.design_listeners``) removes the target gizmo unless it still belongs to the current
objectives, empties the Check text and the suggested strings, and resets the deployment target to the new
design's; a Check that finishes after such a change (``Session.design_version``) is discarded.
"""

from __future__ import annotations

import dataclasses
import threading
import time
from typing import Any

import numpy as np
import viser
from viser._gui_handles import GuiProgressBarHandle

from structures import presets
from structures.diagnostics import Diagnostics, diagnose
from structures.model import Structure, StructureError
from structures.trajectories import DeploymentModel

from ..session import arm_control
from ..text import md_text
from . import Context

TRAJECTORIES = ["hold", "minjerk", "ramp", "half-cosine", "deployment"]
AXES = ["x", "y", "z", "xy", "xz", "yz", "xyz"]
KINDS = ["position", "velocity", "acceleration"]
CHECK_CANDIDATES = 400  # node pairs a Check tries as new strings
CHECK_LINES = 20  # lines of the diagnosis shown (warnings first)
SUGGESTIONS_SHOWN = 8  # suggested strings offered in the dropdown
NONE = "-"  # the dropdown's "no suggestion" entry
CHECKING = "checking: rank, self-stresses, feasibility at t = 0, strings that would fix it"  # while it runs

#: Sec. 4.3: the stowed arm's end node n23 goes from x = 1 m to x1 = 7 m of the 8 * ell_D = 8.06 m its four
#: D-bars reach when flat; it covers this fraction of the reach left (0.850), which sets the default for any
#: design (:func:`deployment_default_x1`).
ARM_X0, ARM_X1 = 1.0, 7.0
ARM_REACH = 4 * 2.0 * presets.ARM_DBAR_LENGTH
DEPLOY_FRACTION = (ARM_X1 - ARM_X0) / (ARM_REACH - ARM_X0)


# ============================================================================ pure parts
def deployment_default_x1(structure: Structure) -> float | None:
    """The deployment target (end node's x, m) a design defaults to, or None when no deployment model
    applies (not a ``tkd1`` / ``t2d1-arm`` structure, or its nodes were moved).

    The design goes the arm's way (Sec. 4.3): from its own end x0 it covers :data:`DEPLOY_FRACTION` of the
    reach left, x1 = x0 + f (x_max - x0), x_max = 2^k 2 ell_D (flat D-bars). The stowed arm gets its
    deployed span 7 m; T_3D_1 (x0 = 13.86 m of 16 m) 15.68 m: always an extension within the D-bars' reach,
    never the retraction a fixed 7 m would be for a longer design. Rounded to the centimetre (the field's
    step)."""
    try:
        model = DeploymentModel(structure)
    except StructureError:
        return None
    x0 = float(structure.N[0, model.end_node])
    return round(x0 + DEPLOY_FRACTION * (model.span_max - x0), 2)


def deployment_x1_of(control: dict[str, Any] | None) -> float | None:
    """The x1 (m) of the first deployment objective of a control section, or None."""
    for o in (control or {}).get("objectives", []):
        traj = o.get("trajectory") or {}
        if traj.get("type") == "deployment":
            return float(traj.get("x1", ARM_X1))
    return None


@dataclasses.dataclass(frozen=True)
class ObjectiveChoice:
    """What the panel's widgets ask for: kind, axes, trajectory type, move time T (s), gains Psi (1/s) and
    Theta (1/s^2) of Eq. 3.8, and the deployment target x1 (m)."""

    kind: str
    axes: str
    trajectory: str
    duration: float
    psi: float
    theta: float
    deploy_x1: float


def objective_dict(choice: ObjectiveChoice, structure: Structure, nodes: list[int],
                   target_offset: np.ndarray) -> dict[str, Any]:
    """One objective of a scenario's control section: ``nodes`` (0-based) to their positions plus
    ``target_offset`` (3,) m on the chosen axes, or, for the deployment, every free node's x along the
    kinematic model to ``choice.deploy_x1`` (Sec. 4.3; :func:`studio.session.arm_control`)."""
    c = choice
    idx = ["xyz".index(a) for a in c.axes]
    o: dict[str, Any] = {"kind": c.kind, "nodes": list(nodes), "axes": c.axes, "psi": c.psi}
    if c.kind != "position":
        o["target"] = np.zeros((len(nodes), len(c.axes))).tolist()
        o["trajectory"] = {"type": "hold"}
        return o
    if c.trajectory == "deployment":
        return arm_control(x1=c.deploy_x1, T=c.duration, psi=c.psi, theta=c.theta)["objectives"][0]
    o["theta"] = c.theta
    o["target"] = (structure.N[:, nodes] + np.asarray(target_offset, float)[:, None])[idx].T.tolist()
    o["trajectory"] = {"type": c.trajectory} if c.trajectory == "hold" else \
        {"type": c.trajectory, "duration": c.duration}
    return o


def deployment_refusal(structure: Structure) -> str | None:
    """Why a deployment objective cannot be set on ``structure`` (one line), or None."""
    if not len(structure.pinned):
        return ("deployment: nothing is pinned, so the structure floats free and its strings cannot move its "
                "centre of mass; the deployment holds n1 at the origin while the rest moves out: pin n1 "
                "first (Edit panel)")
    return None


def check_text(d: Diagnostics, most: int = CHECK_LINES) -> str:
    """The diagnosis as the panel shows it (markdown): warnings first, then at most ``most`` lines in all."""
    lines = d.lines()
    lines = [x for x in lines if x.startswith("warning:")] + [x for x in lines if not x.startswith("warning:")]
    shown = lines[:most] + ([f"... {len(lines) - most} more lines (tensegrity check prints all)"]
                            if len(lines) > most else [])
    return "  \n".join(md_text(x) for x in shown)


def suggestion_options(d: Diagnostics, labels: tuple[str, ...]) -> dict[str, tuple[int, int]]:
    """The suggested strings as dropdown entries by the nodes' labels ("n3-n6") -> node pair (0-based)."""
    return {f"{labels[a]}-{labels[b]}": (a, b) for a, b in (sg.nodes for sg in d.suggestions[:SUGGESTIONS_SHOWN])}


# ============================================================================ the panel
@dataclasses.dataclass
class ObjectivesPanel:
    """The panel's handles, and what belongs to the current design (dropped on each design change)."""

    summary: viser.GuiMarkdownHandle
    kind: viser.GuiDropdownHandle
    axes: viser.GuiDropdownHandle
    trajectory: viser.GuiDropdownHandle
    duration: viser.GuiNumberHandle
    deploy_x1: viser.GuiNumberHandle
    psi: viser.GuiNumberHandle
    theta: viser.GuiNumberHandle
    feedforward: viser.GuiCheckboxHandle
    robust: viser.GuiCheckboxHandle
    set_from_selection: viser.GuiButtonHandle
    clear: viser.GuiButtonHandle
    check: viser.GuiButtonHandle
    progress: GuiProgressBarHandle
    diag: viser.GuiMarkdownHandle
    fixes: viser.GuiDropdownHandle
    add_fix: viser.GuiButtonHandle
    structure: Structure  # the design the x1 default and the nodes below belong to
    nodes: list[int] = dataclasses.field(default_factory=list)
    gizmo: viser.TransformControlsHandle | None = None
    origin: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(3))  # gizmo's start, m
    offset: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(3))  # target - origin, m
    applied: dict[str, Any] | None = None  # the control this panel set last (the gizmo's)
    suggestions: dict[str, tuple[int, int]] = dataclasses.field(default_factory=dict)
    suggestions_version: int = -1  # the design_version the suggestions were made for
    checking_since: float | None = None  # time.monotonic() of the running Check's start
    check_version: int = -1  # the design_version the running Check works on
    lock: threading.Lock = dataclasses.field(default_factory=threading.Lock)

    def choice(self) -> ObjectiveChoice:
        return ObjectiveChoice(self.kind.value, self.axes.value, self.trajectory.value, float(self.duration.value),
                               float(self.psi.value), float(self.theta.value), float(self.deploy_x1.value))


def build(ctx: Context) -> None:
    panel = ctx.objectives_panel = _make_controls(ctx.gui, ctx.session)
    _attach_objectives(panel, ctx)
    _attach_check(panel, ctx)
    ctx.session.design_listeners.append(lambda: _forget_design(panel, ctx.session))
    ctx.refreshers.append(lambda: _refresh(panel, ctx.session))


def _make_controls(gui, session) -> ObjectivesPanel:
    s = session.structure
    x1 = deployment_x1_of(session.control) or deployment_default_x1(s)
    with gui.add_folder("Objectives"):
        handles = dict(
            summary=gui.add_markdown(md_text(_summary(session))),
            kind=gui.add_dropdown("kind", KINDS, initial_value="position"),
            axes=gui.add_dropdown("axes", AXES, initial_value="xy"),
            trajectory=gui.add_dropdown("trajectory", TRAJECTORIES, initial_value="minjerk"),
            duration=gui.add_number("move time (s)", 3.0, min=0.05, step=0.1),
            deploy_x1=gui.add_number("deploy to x1 (m)", x1 or 0.0, min=0.0, step=0.01, disabled=x1 is None,
                                     hint="end node's x at the end of the deployment (Sec. 4.3); default: "
                                          "the arm's share of the design's reach"),
            psi=gui.add_number("Psi (damping gain)", 3.0, min=1e-6, step=0.5),
            theta=gui.add_number("Theta (stiffness gain)", 1.0, min=1e-6, step=0.5),
            feedforward=gui.add_checkbox("feed-forward (thesis: off)", True),
            robust=gui.add_checkbox("robust mode (twist damping, soft program)", False),
            set_from_selection=gui.add_button("Objective on selected nodes (target: drag the gizmo)"),
            clear=gui.add_button("Remove all objectives"),
            check=gui.add_button("Check (diagnostics)"),
            progress=gui.add_progress_bar(100.0, visible=False, animated=True),
            diag=gui.add_markdown(""),
            fixes=gui.add_dropdown("suggested strings", [NONE]),
            add_fix=gui.add_button("Add the suggested string"),
        )
    return ObjectivesPanel(structure=s, **handles)


# ---------------------------------------------------------------------------- objectives and the gizmo
def _attach_objectives(panel: ObjectivesPanel, ctx: Context) -> None:
    session = ctx.session

    @panel.set_from_selection.on_click
    def _(_) -> None:
        with session.lock:
            nodes, s = list(session.selected_nodes), session.structure
        deploying = panel.trajectory.value == "deployment" and panel.kind.value == "position"
        why = deployment_refusal(s) if deploying else None
        if why is None and not nodes and not deploying:
            why = "select the nodes of interest first"
        if why is not None:
            session.notify("objective: refused", why, True)
            return
        panel.nodes, panel.structure = nodes, s
        if _apply(panel, ctx, np.zeros(3)):
            _place_gizmo(panel, ctx)

    @panel.clear.on_click
    def _(_) -> None:
        panel.applied = None
        session.set_control(None)
        _remove_gizmo(panel)


def _apply(panel: ObjectivesPanel, ctx: Context, offset: np.ndarray) -> bool:
    """Set the panel's objective (target = the nodes plus ``offset``, m) as the design's objectives."""
    c = panel.choice()
    control: dict[str, Any] = {"objectives": [objective_dict(c, ctx.session.structure, panel.nodes, offset)],
                               "feedforward": bool(panel.feedforward.value)}
    if panel.robust.value:
        control["robust"] = {"twist_psi": 10.0, "twist_weight": 0.1}
    previous, panel.applied = panel.applied, control  # before set_control: its listeners compare with it
    if not ctx.session.set_control(control):
        panel.applied = previous
        return False
    panel.offset = np.asarray(offset, float)
    return True


def _place_gizmo(panel: ObjectivesPanel, ctx: Context) -> None:
    _remove_gizmo(panel)
    c = panel.choice()
    if not panel.nodes or c.kind != "position" or c.trajectory == "deployment":
        return
    s = ctx.session.structure
    panel.origin = s.N[:, panel.nodes].mean(axis=1)
    h = ctx.client.scene.add_transform_controls("/objective/target", scale=0.5, disable_rotations=True,
                                                position=tuple(panel.origin))
    panel.gizmo = h

    @h.on_update
    def _(event) -> None:  # at the drag's end the target follows the gizmo; the ghost shows it
        if event.phase != "end":
            return
        if panel.gizmo is not h or panel.structure is not ctx.session.structure:
            _remove_gizmo(panel, h)  # a stale gizmo never sets an objective on an old design's node
            return
        offset = np.asarray(event.target.position, dtype=float) - panel.origin
        if _apply(panel, ctx, offset):
            _start_check(panel, ctx)
        else:  # refused: the gizmo goes back to the target in force
            h.position = tuple(panel.origin + panel.offset)


def _remove_gizmo(panel: ObjectivesPanel, handle: viser.TransformControlsHandle | None = None) -> None:
    h = handle or panel.gizmo
    if h is panel.gizmo:
        panel.gizmo = None
    if h is not None:
        h.remove()


def _forget_design(panel: ObjectivesPanel, session) -> None:
    """A design listener: drop what belonged to the old design or objectives (runs under the session's
    lock, on the thread that made the change)."""
    s = session.structure
    if panel.gizmo is not None and (s is not panel.structure or not _same(session.control, panel.applied)):
        _remove_gizmo(panel)
    if s is not panel.structure:
        panel.structure, panel.nodes = s, []
        x1 = deployment_x1_of(session.control) or deployment_default_x1(s)
        panel.deploy_x1.value = x1 or 0.0
        panel.deploy_x1.disabled = x1 is None
    with panel.lock:
        panel.diag.content = ""
        panel.suggestions = {}
        panel.fixes.options = [NONE]
        panel.fixes.value = NONE


def _same(a: Any, b: Any) -> bool:
    """Whether two control sections are equal (one holding arrays is not what the panel set)."""
    try:
        return bool(a == b)
    except ValueError:
        return False


# ---------------------------------------------------------------------------- Check and the fixes
def _attach_check(panel: ObjectivesPanel, ctx: Context) -> None:
    session = ctx.session

    @panel.check.on_click
    def _(_) -> None:
        _start_check(panel, ctx)

    @panel.add_fix.on_click
    def _(_) -> None:
        pair = panel.suggestions.get(panel.fixes.value)
        if pair is None:
            return
        with session.lock:
            if panel.suggestions_version != session.design_version:
                return  # made for an older design (the listener clears them; a click may race it)
            session.selected_nodes = list(pair)
        if session.add_member("string"):
            _start_check(panel, ctx)


def _start_check(panel: ObjectivesPanel, ctx: Context) -> None:
    """Run a Check on its own thread; a Check already running makes this a no-op (the button is disabled
    meanwhile and the progress bar runs)."""
    with panel.lock:
        if panel.checking_since is not None:
            return
        panel.checking_since = time.monotonic()
        panel.check_version = ctx.session.design_version
    panel.check.disabled = True
    panel.progress.visible = True
    panel.diag.content = f"{CHECKING} ..."
    threading.Thread(target=_check_work, args=(panel, ctx.session), name="tensegrity-check", daemon=True).start()


def _check_work(panel: ObjectivesPanel, session) -> None:
    """The Check thread: diagnose the design as it was when the Check began; show the result only if the
    design is still that one (else it is dropped, and the listener has emptied the text)."""
    with session.lock:
        version, s = session.design_version, session.structure
    text, options = "no objectives", {}
    try:
        with session.lock:
            spec = session.control_spec()
            sc = session.scenario() if spec is not None else None
        if spec is not None:
            d = diagnose(s, spec, initial_nodes=sc.initial_nodes, initial_velocities=sc.initial_velocities,
                         W=sc.external_forces, gravity=sc.gravity, suggest=True, max_candidates=CHECK_CANDIDATES)
            text, options = check_text(d), suggestion_options(d, tuple(s.labels))
    except StructureError as exc:
        text, options = f"refused: {md_text(exc)}", {}
    except Exception as exc:  # noqa: BLE001 - a failed Check must leave the panel usable
        text, options = f"check failed: {md_text(str(exc) or type(exc).__name__)}", {}
    finally:
        with session.lock, panel.lock:
            panel.checking_since = None
            if session.design_version == version and session.structure is s:
                panel.diag.content = text
                panel.suggestions, panel.suggestions_version = options, version
                panel.fixes.options = [NONE, *options]
                panel.fixes.value = NONE
            elif panel.diag.content.startswith(CHECKING):
                panel.diag.content = ""
            panel.progress.visible = False
            panel.check.disabled = False


def _refresh(panel: ObjectivesPanel, session) -> None:
    """Read-outs: the objectives' summary, and how long the running Check has taken."""
    panel.summary.content = md_text(_summary(session))
    with panel.lock:
        since = panel.checking_since
        if since is not None and panel.check_version == session.design_version:
            panel.diag.content = f"{CHECKING} ... {time.monotonic() - since:.1f} s"


def _summary(session) -> str:
    c = session.control
    if not c:
        return "no objectives (the run is a free response)"
    labels = session.structure.labels
    parts = []
    for o in c.get("objectives", []):
        nodes = {"free": "every free node"}.get(o["nodes"], o["nodes"]) if isinstance(o["nodes"], str) else ", ".join(
            labels[i] if 0 <= i < len(labels) else f"n{i + 1}" for i in o["nodes"])
        tr = o.get("trajectory", {})
        what = tr.get("type", "hold") + (f" to x1 = {float(tr['x1']):g} m" if tr.get("type") == "deployment"
                                         and "x1" in tr else "")
        parts.append(f"{o['kind']} {o['axes']} of {nodes} ({what})")
    extra = " · robust" if c.get("robust") else ""
    return "; ".join(parts) + (" · feed-forward" if c.get("feedforward", True) else " · thesis form") + extra
