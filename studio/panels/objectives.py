"""Objectives panel: the design's objectives as a list, each selectable, editable and removable, and a
form that shows the selected one's real values (kind, nodes by their labels, axes, every reference type of
the format with its parameters, the Psi / Theta gains of Eq. 3.8, the soft mode's weight); the control
section's settings (bounds, cost, exact or soft program, feed-forward, robust mode, actuation, with the
motor schedule of a rest-length run). A target, or a keyframe at a chosen time, is set by dragging a gizmo
(its ghost drawn in the scene). The controller's diagnostics (Check) are the Diagnostics panel's
(:mod:`studio.panels.diagnostics`); a drag of the target starts one.

The form's model (values <-> the control section) is :mod:`studio.panels.objective_list`; every change goes
through ``Session.set_control`` (validated by the scenario parser, refused with its reason, undoable).
Everything here belongs to one design: every change of the design or its objectives (edit, preset, file,
undo, redo: ``Session.design_listeners``) shows the new objectives in the list and the form, moves the
target gizmo to the selected objective's target or removes it, and resets the deployment target to the
new design's.
"""

from __future__ import annotations

import copy
import dataclasses
import math
import threading
from typing import Any

import numpy as np
import viser

from structures import presets
from structures.control import ACTUATIONS, COSTS, KINDS, MODES
from structures.formats import DEPLOYMENT_PROFILES
from structures.model import Structure, StructureError
from structures.trajectories import INTERPOLATIONS, TRAJECTORY_TYPES, DeploymentModel

from ..text import md_text
from . import Context, diagnostics
from . import objective_list as ol
from .plots import X_AXIS, coloured_series, decimate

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


def deployment_refusal(structure: Structure) -> str | None:
    """Why a deployment objective cannot be set on ``structure`` (one line), or None."""
    if not len(structure.pinned):
        return ("deployment: nothing is pinned, so the structure floats free and its strings cannot move its "
                "centre of mass; the deployment holds n1 at the origin while the rest moves out: pin n1 "
                "first (Edit panel)")
    return None


# ============================================================================ the panel
NO_OBJECTIVE = "(none: the run is a free response)"  # the list's entry when there is no objective
GIZMO = "/objective/target"
#: how many strings the motor schedule plots when none is selected (the first ones)
SCHEDULE_STRINGS = 6
#: which fields each reference type uses (besides kind, nodes, axes, gains, weight and hold)
_TYPE_FIELDS = {
    "target": ol.TARGETED,
    "duration": ("ramp", "minjerk", "quarter-sine", "half-cosine", "sine", "keyframes", "deployment"),
    "start_time": tuple(t for t, keys in TRAJECTORY_TYPES.items() if "start_time" in keys),
    "amplitude": ("sine",), "frequency": ("sine",), "phase": ("sine",), "offset": ("sine",),
    "interpolation": ("keyframes",), "key_t": ("keyframes",), "key_from_timeline": ("keyframes",),
    "keyframes": ("keyframes",), "key_set": ("keyframes",), "key_remove": ("keyframes",),
    "profile": ("deployment",), "x0": ("deployment",), "deploy_x1": ("deployment",),
}


@dataclasses.dataclass
class ObjectiveFields:
    """The form of one objective (the selected one's real values; what Add and Update read)."""

    kind: viser.GuiDropdownHandle
    nodes: viser.GuiTextHandle
    from_selection: viser.GuiButtonHandle
    axes: viser.GuiDropdownHandle
    trajectory: viser.GuiDropdownHandle
    target: viser.GuiTextHandle
    duration: viser.GuiNumberHandle
    start_time: viser.GuiNumberHandle
    hold: viser.GuiNumberHandle
    amplitude: viser.GuiTextHandle
    frequency: viser.GuiNumberHandle
    phase: viser.GuiTextHandle
    offset: viser.GuiTextHandle
    interpolation: viser.GuiDropdownHandle
    key_t: viser.GuiNumberHandle
    key_from_timeline: viser.GuiButtonHandle
    keyframes: viser.GuiMarkdownHandle
    key_set: viser.GuiButtonHandle
    key_remove: viser.GuiButtonHandle
    profile: viser.GuiDropdownHandle
    x0: viser.GuiTextHandle
    deploy_x1: viser.GuiNumberHandle
    psi: viser.GuiTextHandle
    theta: viser.GuiTextHandle
    weight: viser.GuiNumberHandle

    def form(self, keyframes: tuple) -> ol.ObjectiveForm:
        """The form's values (``keyframes``: the selected objective's, kept by the panel)."""
        return ol.ObjectiveForm(
            kind=self.kind.value, nodes=self.nodes.value, axes=self.axes.value, trajectory=self.trajectory.value,
            target=self.target.value, duration=float(self.duration.value), start_time=float(self.start_time.value),
            hold=float(self.hold.value), amplitude=self.amplitude.value, frequency=float(self.frequency.value),
            phase=self.phase.value, offset=self.offset.value, keyframes=keyframes,
            interpolation=self.interpolation.value, profile=self.profile.value, x0=self.x0.value,
            x1=float(self.deploy_x1.value), psi=self.psi.value, theta=self.theta.value,
            weight=float(self.weight.value))

    def show(self, f: ol.ObjectiveForm) -> None:
        """Put ``f`` in the fields (the axes list grows to hold an axes string it lacks)."""
        for name in ("kind", "nodes", "trajectory", "target", "duration", "start_time", "hold", "amplitude",
                     "frequency", "phase", "offset", "interpolation", "profile", "x0", "psi", "theta", "weight"):
            getattr(self, name).value = getattr(f, name)
        if f.axes not in self.axes.options:
            self.axes.options = (*self.axes.options, f.axes)
        self.axes.value = f.axes
        self.deploy_x1.value = f.x1
        self.keyframes.content = keyframes_markdown(f)
        self.show_fields()

    def show_fields(self) -> None:
        """Only the fields the kind and the reference type use are visible."""
        for name, types in _TYPE_FIELDS.items():
            getattr(self, name).visible = self.trajectory.value in types
        self.psi.visible = self.kind.value != "acceleration"  # E_a = 0 has no gains (Eq. 3.24)
        self.theta.visible = self.kind.value == "position"  # Eq. 3.20 has Psi only


@dataclasses.dataclass
class SettingsFields:
    """The control section's global fields, and the motor schedule of a rest-length run."""

    gamma_min: viser.GuiTextHandle
    gamma_max: viser.GuiTextHandle
    cost: viser.GuiDropdownHandle
    gamma_ref: viser.GuiTextHandle
    mode: viser.GuiDropdownHandle
    epsilon: viser.GuiNumberHandle
    feedforward: viser.GuiCheckboxHandle
    robust: viser.GuiCheckboxHandle
    twist_psi: viser.GuiNumberHandle
    twist_weight: viser.GuiNumberHandle
    axis_point: viser.GuiVector3Handle
    axis_dir: viser.GuiVector3Handle
    actuation: viser.GuiDropdownHandle
    apply: viser.GuiButtonHandle
    schedule_text: viser.GuiMarkdownHandle
    schedule: viser.GuiUplotHandle

    def form(self) -> ol.SettingsForm:
        return ol.SettingsForm(
            gamma_min=self.gamma_min.value, gamma_max=self.gamma_max.value, cost=self.cost.value,
            gamma_ref=self.gamma_ref.value, mode=self.mode.value, epsilon=float(self.epsilon.value),
            feedforward=bool(self.feedforward.value), robust=bool(self.robust.value),
            twist_psi=float(self.twist_psi.value), twist_weight=float(self.twist_weight.value),
            axis_point=tuple(self.axis_point.value), axis_dir=tuple(self.axis_dir.value),
            actuation=self.actuation.value)

    def show(self, f: ol.SettingsForm) -> None:
        for name in ("gamma_min", "gamma_max", "cost", "gamma_ref", "mode", "epsilon", "feedforward", "robust",
                     "twist_psi", "twist_weight", "axis_point", "axis_dir", "actuation"):
            getattr(self, name).value = getattr(f, name)
        self.show_fields()

    def show_fields(self) -> None:
        for h in (self.twist_psi, self.twist_weight, self.axis_point, self.axis_dir):
            h.visible = bool(self.robust.value)
        self.gamma_ref.visible = self.cost.value == "l2-ref"
        self.schedule.visible = self.schedule_text.visible = self.actuation.value == "rest_length"


@dataclasses.dataclass
class ObjectivesPanel:
    """The panel's handles, and what belongs to the current design (dropped on each design change):
    the selected objective (0-based), its keyframes, the target gizmo and what it was placed for."""

    summary: viser.GuiMarkdownHandle
    objective: viser.GuiDropdownHandle
    add: viser.GuiButtonHandle
    update: viser.GuiButtonHandle
    remove: viser.GuiButtonHandle
    clear: viser.GuiButtonHandle
    fields: ObjectiveFields
    settings: SettingsFields
    structure: Structure  # the design the list, the x1 default and the gizmo belong to
    selected: int | None = None
    pending: int | None = None  # the objective to select after this panel's own change
    keyframes: tuple = ()  # the selected objective's (t, values) keyframes
    loading: bool = False  # the fields are being set from the session (their callbacks are no user's)
    gizmo: viser.TransformControlsHandle | None = None
    gizmo_for: tuple = ()  # (structure, objective index, objective dict, keyframe time) the gizmo was placed for
    gizmo_origin: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(3))  # m
    gizmo_reference: np.ndarray | None = None  # (j, h) the reference the gizmo shows (before a drag)
    schedule_seen: tuple = ()  # (run, samples, strings) the motor schedule last drew
    lock: threading.RLock = dataclasses.field(default_factory=threading.RLock)

    @property
    def deploy_x1(self) -> viser.GuiNumberHandle:
        return self.fields.deploy_x1

    def selected_objective(self, session) -> dict[str, Any] | None:
        objectives = (session.control or {}).get("objectives", [])
        k = self.selected
        return objectives[k] if k is not None and 0 <= k < len(objectives) else None


def _short(value: Any) -> Any:
    """A (nested) list of numbers at 6 significant digits, for reading (a dragged keyframe's 1.7164445739142962
    m reads 1.71644); the objective keeps the exact values."""
    return [_short(v) for v in value] if isinstance(value, list) else float(f"{float(value):.6g}")


def keyframes_markdown(f: ol.ObjectiveForm) -> str:
    """The keyframes of a form as the panel lists them: one line a keyframe, its time and values."""
    if not f.keyframes:
        return "no keyframes yet: Add or Update the objective with this type (two are made, at 0 and at the move time)"
    lines = [f"t = {float(t):g} s: {md_text(ol.values_text(_short(v)), 200)}" for t, v in f.keyframes]
    return "keyframes (values: one row per axis, one value per node, m):  \n" + "  \n".join(lines)


def build(ctx: Context) -> None:
    panel = ctx.objectives_panel = _make_controls(ctx.gui, ctx.session)
    _attach_list(panel, ctx)
    _attach_form(panel, ctx)
    _attach_settings(panel, ctx)
    ctx.session.design_listeners.append(lambda: _follow_design(panel, ctx))
    ctx.refreshers.append(lambda: _refresh(panel, ctx.session))
    with ctx.session.lock:
        _follow_design(panel, ctx)


def _make_controls(gui, session) -> ObjectivesPanel:
    s = session.structure
    with gui.add_folder("Objectives"):
        summary = gui.add_markdown(md_text(_summary(session)))
        objective = gui.add_dropdown("objective", [NO_OBJECTIVE])
        add = gui.add_button("Add objective", hint="a new objective on the selected nodes, of the form's kind, "
                                                   "axes and reference; its target starts at the nodes")
        update = gui.add_button("Update objective", hint="the selected objective takes the form's values")
        remove = gui.add_button("Remove objective")
        clear = gui.add_button("Remove all objectives")
        fields = _make_fields(gui, s)
        with gui.add_folder("Control settings", expand_by_default=False):
            settings = _make_settings(gui)
    return ObjectivesPanel(summary, objective, add, update, remove, clear, fields, settings, structure=s)


def _make_fields(gui, s: Structure) -> ObjectiveFields:
    x1 = deployment_default_x1(s)
    return ObjectiveFields(
        kind=gui.add_dropdown("kind", KINDS, initial_value="position"),
        nodes=gui.add_text("nodes (labels, or free)", "", hint="n1, n2, ... as the scene labels them, or 'free' "
                                                               "for every free node"),
        from_selection=gui.add_button("Nodes from the selection"),
        axes=gui.add_dropdown("axes", ol.AXES_CHOICES, initial_value="xy"),
        trajectory=gui.add_dropdown("trajectory", ol.TRAJECTORIES, initial_value="minjerk"),
        target=gui.add_text("target (rows per node)", "", hint="one row per node of one value per axis (m, m/s or "
                                                               "m/s^2 by kind), rows split by ';'"),
        duration=gui.add_number("move time (s)", 3.0, min=0.0, step=0.1,
                                hint="ramp, minjerk, profiles, deployment; the sine's length (0: forever)"),
        start_time=gui.add_number("start time (s)", 0.0, min=0.0, step=0.1),
        hold=gui.add_number("hold after (s)", 0.0, min=0.0, step=0.5, hint="the reference held at its end"),
        amplitude=gui.add_text("amplitude (m)", "0.1", hint="a number, or a list per axis / node"),
        frequency=gui.add_number("frequency (Hz)", 0.5, min=1e-6, step=0.05),
        phase=gui.add_text("phase (rad)", "0"),
        offset=gui.add_text("offset (m, blank: the start)", ""),
        interpolation=gui.add_dropdown("interpolation", INTERPOLATIONS, initial_value=INTERPOLATIONS[0]),
        key_t=gui.add_number("keyframe at t (s)", 1.0, min=0.0, step=0.1,
                             hint="drag the target gizmo to set the keyframe at this time"),
        key_from_timeline=gui.add_button("Keyframe time from the timeline"),
        keyframes=gui.add_markdown(""),
        key_set=gui.add_button("Keyframe at t (where the reference is)"),
        key_remove=gui.add_button("Remove keyframe at t"),
        profile=gui.add_dropdown("deployment profile", DEPLOYMENT_PROFILES, initial_value=DEPLOYMENT_PROFILES[0]),
        x0=gui.add_text("deploy from x0 (m, blank: stowed)", ""),
        deploy_x1=gui.add_number("deploy to x1 (m)", x1 or 0.0, min=0.0, step=0.01, disabled=x1 is None,
                                 hint="end node's x at the end of the deployment (Sec. 4.3); default: "
                                      "the arm's share of the design's reach"),
        psi=gui.add_text("Psi (damping gain)", "3", hint="1/s: a number, h values or an h x h matrix (Eq. 3.8)"),
        theta=gui.add_text("Theta (stiffness gain)", "1", hint="1/s^2: a number, h values or an h x h matrix"),
        weight=gui.add_number("weight (soft mode)", 1.0, min=1e-9, step=0.1),
    )


def _make_settings(gui) -> SettingsFields:
    d = ol.SettingsForm()
    return SettingsFields(
        gamma_min=gui.add_text("gamma_min (N/m)", d.gamma_min, hint="a number, or one per string"),
        gamma_max=gui.add_text("gamma_max (N/m, blank: none)", d.gamma_max),
        cost=gui.add_dropdown("cost", COSTS, initial_value=d.cost),
        gamma_ref=gui.add_text("gamma_ref (N/m)", d.gamma_ref),
        mode=gui.add_dropdown("program", MODES, initial_value=d.mode,
                              hint="exact: Eq. 3.28 (least squares when infeasible); soft: weighted least squares"),
        epsilon=gui.add_number("epsilon", d.epsilon, min=1e-15, step=1e-9),
        feedforward=gui.add_checkbox("feed-forward (thesis: off)", d.feedforward),
        robust=gui.add_checkbox("robust mode (twist damping, soft program)", d.robust),
        twist_psi=gui.add_number("twist Psi (1/s)", d.twist_psi, min=1e-6, step=1.0),
        twist_weight=gui.add_number("twist weight", d.twist_weight, min=1e-9, step=0.05),
        axis_point=gui.add_vector3("twist axis point (m)", d.axis_point, step=0.01),
        axis_dir=gui.add_vector3("twist axis direction", d.axis_dir, step=0.01),
        actuation=gui.add_dropdown("actuation", ACTUATIONS, initial_value=d.actuation,
                                   hint="gamma: force densities; rest_length: motors set rest lengths (Eq. A.2)"),
        apply=gui.add_button("Apply control settings"),
        schedule_text=gui.add_markdown(""),
        schedule=gui.add_uplot(data=(np.zeros(1), np.zeros(1)), series=({"label": "t (s)"}, {"label": "-"}),
                               scales={"x": {"time": False}}, axes=(X_AXIS, {"label": "m"}),
                               title="motor schedule: rest lengths", aspect=1.8),
    )


# ---------------------------------------------------------------------------- the list
def _attach_list(panel: ObjectivesPanel, ctx: Context) -> None:
    session = ctx.session

    @panel.objective.on_update
    def _(_) -> None:
        if panel.loading:
            return
        with session.lock:
            entries = ol.objective_entries(session.control, session.structure.labels)
            if panel.objective.value in entries:
                panel.selected = entries.index(panel.objective.value)
                _load(panel, ctx)

    @panel.add.on_click
    def _(_) -> None:
        _add(panel, ctx)

    @panel.update.on_click
    def _(_) -> None:
        k = panel.selected
        if panel.selected_objective(session) is None:
            session.notify("update objective: refused", "no objective is selected: Add one first", True)
            return
        try:
            with session.lock:
                o = ol.objective_of(ol.filled(panel.fields.form(panel.keyframes), session.structure.labels,
                                              _start_nodes(session), session.structure.free), session.structure.labels)
        except StructureError as exc:
            session.notify(f"objective {k + 1}: refused", str(exc), True)
            return
        _set(panel, ctx, ol.with_objective(session.control, k, o), k, f"objective {k + 1}")

    @panel.remove.on_click
    def _(_) -> None:
        k = panel.selected
        if panel.selected_objective(session) is not None:
            _set(panel, ctx, ol.without_objective(session.control, k), max(k - 1, 0), f"remove objective {k + 1}")

    @panel.clear.on_click
    def _(_) -> None:
        _set(panel, ctx, None, None, "remove all objectives")


def _start_nodes(session) -> np.ndarray:
    """(3, n) where the run starts (the scenario's initial nodes, else the design), m."""
    N0 = session.run_settings.get("initial_nodes")
    return np.asarray(session.structure.N if N0 is None else N0, dtype=float)


def new_objective_nodes(selected: list[int], typed: str, labels: list[str]) -> str:
    """The nodes field of a new objective: the selected nodes (0-based) by label, else the nodes typed in
    the form's field (labels or "free"). StructureError when neither names a node (one line: what to do)."""
    if selected:
        return ol.nodes_text(selected, labels)
    if not str(typed).strip():
        raise StructureError("select the nodes of interest first (click them in the scene) or type their "
                             "labels in 'nodes (labels, or free)'")
    return ol.nodes_text(ol.parse_nodes(typed, labels, "nodes (labels, or free)"), labels)


def _add(panel: ObjectivesPanel, ctx: Context) -> None:
    """A new objective from the form on the selected nodes, else on those typed in its nodes field (every
    free node's x for a deployment)."""
    session = ctx.session
    with session.lock:
        s, nodes, control = session.structure, list(session.selected_nodes), session.control
        f = panel.fields.form(())
        deploying = f.trajectory == "deployment"
        why = deployment_refusal(s) if deploying and f.kind == "position" else None
        if why is not None:
            session.notify("add objective: refused", why, True)
            return
        try:
            f = dataclasses.replace(f, nodes=ol.FREE, axes="x") if deploying else \
                dataclasses.replace(f, nodes=new_objective_nodes(nodes, f.nodes, list(s.labels)))
            o = ol.new_objective(f, s.labels, _start_nodes(session), s.free)
        except StructureError as exc:
            session.notify("add objective: refused", str(exc), True)
            return
        k = len((control or {}).get("objectives", []))
        _set(panel, ctx, ol.with_objective(control, None, o), k, f"add objective {k + 1}")


def _set(panel: ObjectivesPanel, ctx: Context, control: dict[str, Any] | None, select: int | None,
         what: str) -> bool:
    """``Session.set_control`` (validated, undoable; refused with the parser's reason) with ``select`` the
    objective the list shows afterwards."""
    panel.pending = select
    ok = ctx.session.set_control(control, what)
    panel.pending = None
    return ok


def _follow_design(panel: ObjectivesPanel, ctx: Context) -> None:
    """A design listener (under the session's lock, on the thread that made the change): the list shows
    the design's objectives, the form the selected one's values, the settings the section's; the gizmo
    follows the selected objective, and goes with a design that is gone."""
    session = ctx.session
    s = session.structure
    had = panel.selected is not None
    if s is not panel.structure:  # an edit, a preset, a file: the gizmo of the old design goes
        panel.structure = s
        _remove_gizmo(panel)
    n = len((session.control or {}).get("objectives", []))
    k = panel.pending if panel.pending is not None else (panel.selected if panel.selected is not None else 0)
    panel.selected = min(k, n - 1) if n else None
    _load(panel, ctx, fresh_form=had and not n)


def _load(panel: ObjectivesPanel, ctx: Context, fresh_form: bool = False) -> None:
    """Show the session's objectives in the list and the selected one (and the settings) in the form;
    with none selected, the form keeps what a person set up for the next objective, unless
    ``fresh_form`` (the objectives are all gone): then it shows the defaults."""
    session = ctx.session
    s, control = session.structure, session.control
    entries = ol.objective_entries(control, s.labels)
    o = panel.selected_objective(session)
    panel.loading = True
    try:
        panel.objective.options = entries or [NO_OBJECTIVE]
        panel.objective.value = entries[panel.selected] if o is not None else NO_OBJECTIVE
        if o is not None:
            f = ol.form_of(o, control, s.labels)
            panel.keyframes = f.keyframes
            panel.fields.show(f)
        else:
            panel.keyframes = ()
            if fresh_form:
                panel.fields.show(ol.ObjectiveForm(nodes=""))
            panel.fields.keyframes.content = keyframes_markdown(ol.ObjectiveForm())
        x1 = deployment_default_x1(s)
        if o is None or o.get("trajectory", {}).get("type") != "deployment":
            panel.fields.deploy_x1.value = deployment_x1_of(control) or x1 or 0.0
        panel.fields.deploy_x1.disabled = x1 is None and deployment_x1_of(control) is None
        panel.settings.show(ol.settings_of(control))
    finally:
        panel.loading = False
    _place_gizmo(panel, ctx)


# ---------------------------------------------------------------------------- the form, keyframes, the gizmo
def _attach_form(panel: ObjectivesPanel, ctx: Context) -> None:
    session, f = ctx.session, panel.fields

    f.kind.on_update(lambda _: f.show_fields())

    @f.trajectory.on_update
    def _(_) -> None:
        if not panel.loading:  # a person's choice: the move time and the hold the new type means
            was = f.form(panel.keyframes)
            g = ol.switched(was, f.trajectory.value)
            if g.duration != was.duration:
                f.duration.value = g.duration
            if g.hold != was.hold:
                f.hold.value = g.hold
        f.show_fields()

    @f.from_selection.on_click
    def _(_) -> None:
        with session.lock:
            f.nodes.value = ol.nodes_text(list(session.selected_nodes), session.structure.labels)

    @f.key_t.on_update
    def _(_) -> None:
        if not panel.loading:
            _place_gizmo(panel, ctx)

    @f.key_from_timeline.on_click
    def _(_) -> None:
        f.key_t.value = round(float(session.play_t), 3)

    @f.key_set.on_click
    def _(_) -> None:
        _keyframe(panel, ctx, remove=False)

    @f.key_remove.on_click
    def _(_) -> None:
        _keyframe(panel, ctx, remove=True)


def _keyframe(panel: ObjectivesPanel, ctx: Context, remove: bool) -> None:
    """Set a keyframe of the selected objective at the chosen time where its reference is now, or remove
    the one there."""
    session = ctx.session
    with session.lock:
        k, o = panel.selected, panel.selected_objective(session)
        if o is None or o.get("trajectory", {}).get("type") != "keyframes":
            session.notify("keyframe: refused", "select an objective with a keyframes reference first", True)
            return
        t = float(panel.fields.key_t.value)
        if remove:
            new = ol.remove_keyframe(o, t)
        else:
            Y = _reference_at(session, k, t)
            if Y is None:
                session.notify("keyframe: refused", "the objectives are refused by the parser; fix them first", True)
                return
            new = ol.set_keyframe(o, t, Y[0])
        _set(panel, ctx, ol.with_objective(session.control, k, new), k, f"objective {k + 1}: keyframe at {t:g} s")


def _reference_at(session, k: int, t: float) -> tuple[np.ndarray, list[int]] | None:
    """(Y (j, h) m, nodes) of objective ``k``'s reference at ``t`` s, as the run computes it; None when
    the objectives do not parse."""
    try:
        spec = session.control_spec()
    except StructureError:
        return None
    o = spec.objectives[k]
    return np.asarray(o.reference(t)[0], dtype=float), [int(i) for i in o.nodes]


def _gizmo_plan(panel: ObjectivesPanel, session) -> tuple[np.ndarray, np.ndarray, float] | None:
    """(point (3,), reference (j, h), keyframe time) of the selected objective's gizmo, or None when it
    has none (not a position objective, a sine or a deployment, objectives that do not parse)."""
    o = panel.selected_objective(session)
    if o is None or o.get("kind") != "position":
        return None
    ttype = o.get("trajectory", {}).get("type", "hold")
    if ttype not in (*ol.TARGETED, "keyframes"):
        return None
    t = float(panel.fields.key_t.value) if ttype == "keyframes" else math.inf
    ref = _reference_at(session, panel.selected, t if math.isfinite(t) else 1e9)
    if ref is None:
        return None
    Y, nodes = ref
    if ttype in ol.TARGETED:
        Y = np.asarray(o["target"], dtype=float).T
    return ol.gizmo_point(o, _start_nodes(session), nodes, Y), Y, t


def _place_gizmo(panel: ObjectivesPanel, ctx: Context) -> None:
    """The target gizmo at the selected objective's target (or keyframe at the chosen time): moved if it
    is there already, made if not, removed when the objective has none."""
    session = ctx.session
    with session.lock:
        plan = _gizmo_plan(panel, session)
        if plan is None:
            _remove_gizmo(panel)
            return
        point, Y, t = plan
        panel.gizmo_for = (session.structure, panel.selected, copy.deepcopy(panel.selected_objective(session)), t)
        panel.gizmo_origin, panel.gizmo_reference = point, Y
        if panel.gizmo is not None:
            panel.gizmo.position = tuple(point)
            return
        h = ctx.client.scene.add_transform_controls(GIZMO, scale=0.5, disable_rotations=True, position=tuple(point))
        panel.gizmo = h
    h.on_update(lambda event: _dragged(panel, ctx, h, event))


def _dragged(panel: ObjectivesPanel, ctx: Context, h: viser.TransformControlsHandle, event) -> None:
    """At the drag's end the target (or the keyframe at the chosen time) follows the gizmo; a gizmo of
    an objective or design that is gone sets nothing."""
    if event.phase != "end":
        return
    session = ctx.session
    with session.lock:
        s, k, o, t = panel.gizmo_for if panel.gizmo_for else (None, None, None, 0.0)
        if panel.gizmo is not h or s is not session.structure or o != panel.selected_objective(session):
            if panel.gizmo is not h:
                _remove_gizmo(panel, h)
            else:
                _place_gizmo(panel, ctx)
            return
        delta = np.asarray(event.target.position, dtype=float) - panel.gizmo_origin
        new = ol.dragged(o, delta, panel.gizmo_reference, t)
        what = f"objective {k + 1}: " + (f"keyframe at {t:g} s" if o["trajectory"]["type"] == "keyframes" else "target")
        ok = _set(panel, ctx, ol.with_objective(session.control, k, new), k, what)
        if not ok:  # refused: the gizmo goes back to the target in force
            h.position = tuple(panel.gizmo_origin)
    if ok:
        diagnostics.start_check(ctx)


def _remove_gizmo(panel: ObjectivesPanel, handle: viser.TransformControlsHandle | None = None) -> None:
    h = handle or panel.gizmo
    if h is panel.gizmo:
        panel.gizmo, panel.gizmo_for = None, ()
    if h is not None:
        h.remove()


# ---------------------------------------------------------------------------- the section's settings
def _attach_settings(panel: ObjectivesPanel, ctx: Context) -> None:
    session, st = ctx.session, panel.settings
    for h in (st.robust, st.cost, st.actuation):
        h.on_update(lambda _: st.show_fields())

    @st.apply.on_click
    def _(_) -> None:
        try:
            with session.lock:
                control = ol.with_settings(session.control, st.form())
        except StructureError as exc:
            session.notify("control settings: refused", str(exc), True)
            return
        _set(panel, ctx, control, panel.selected, "control settings")


def schedule_strings(session, most: int = SCHEDULE_STRINGS) -> list[int]:
    """The strings the motor schedule plots: the selected ones, else the first ``most``."""
    alpha = session.structure.alpha
    chosen = [j for j in session.selected_strings if j < alpha]
    return chosen or list(range(min(alpha, most)))


def schedule_markdown(t: np.ndarray, rho: np.ndarray, strings: list[int]) -> str:
    """The motor schedule in words: each string's commanded rest length (m) at the start and the end and
    its range, from ``rho`` (T, len(strings)) at times ``t`` (T,) s."""
    if not len(t):
        return ("motor schedule: run the scenario with rest-length actuation to see each string's commanded "
                "rest length (Eq. A.2 solved for rho)")
    lines = [f"s{j + 1}: {rho[0, c]:.5f} m at 0 s -> {rho[-1, c]:.5f} m at {t[-1]:.2f} s (range "
             f"{rho[:, c].min():.5f} .. {rho[:, c].max():.5f} m)" for c, j in enumerate(strings)]
    return "motor schedule (commanded rest lengths; select strings to choose them):  \n" + "  \n".join(lines)


def _refresh_schedule(panel: ObjectivesPanel, session) -> None:
    """The motor schedule of the run (``LiveRun.rest_length_command``), redrawn when the run grows."""
    st = panel.settings
    if not st.schedule.visible:
        return
    live = session.live
    by_rest = live is not None and getattr(live, "by_rest", False) and live.dyn.structure is session.structure
    strings = schedule_strings(session)
    T = len(live.rest_length_command) if by_rest else 0
    key = (id(live) if by_rest else 0, T, tuple(strings))
    if key == panel.schedule_seen:
        return
    panel.schedule_seen = key
    idx = decimate(T)
    t = np.asarray(live.t, dtype=float)[idx] if T else np.zeros(0)
    rho = np.array([live.rest_length_command[i][strings] for i in idx]).reshape(len(idx), len(strings))
    st.schedule_text.content = schedule_markdown(t, rho, strings)
    if T:
        st.schedule.series = coloured_series([f"s{j + 1} (m)" for j in strings])
        st.schedule.data = (t, *(rho[:, c] for c in range(len(strings))))


def _refresh(panel: ObjectivesPanel, session) -> None:
    """Read-outs: the objectives' summary and the motor schedule."""
    panel.summary.content = md_text(_summary(session))
    with panel.lock:
        _refresh_schedule(panel, session)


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
