"""Objectives panel: nodes of interest from the selection, axes, a target set by dragging a gizmo (its
ghost drawn in the scene), trajectory and gains, and the controller's diagnostics with one-click fixes."""

from __future__ import annotations

import threading

import numpy as np

from structures.diagnostics import diagnose
from structures.model import StructureError

from ..text import md_text
from . import Context

TRAJECTORIES = ["hold", "minjerk", "ramp", "half-cosine", "deployment"]
AXES = ["x", "y", "z", "xy", "xz", "yz", "xyz"]


def build(ctx: Context) -> None:
    gui, session = ctx.gui, ctx.session
    with gui.add_folder("Objectives"):
        summary = gui.add_markdown(md_text(_summary(session)))
        kind = gui.add_dropdown("kind", ["position", "velocity", "acceleration"], initial_value="position")
        axes = gui.add_dropdown("axes", AXES, initial_value="xy")
        traj = gui.add_dropdown("trajectory", TRAJECTORIES, initial_value="minjerk")
        duration = gui.add_number("move time (s)", 3.0, min=0.05, step=0.1)
        psi = gui.add_number("Psi (damping gain)", 3.0, min=1e-6, step=0.5)
        theta = gui.add_number("Theta (stiffness gain)", 1.0, min=1e-6, step=0.5)
        feedforward = gui.add_checkbox("feed-forward (thesis: off)", True)
        robust = gui.add_checkbox("robust mode (twist damping, soft program)", False)
        set_from_sel = gui.add_button("Objective on selected nodes (target: drag the gizmo)")
        clear = gui.add_button("Remove all objectives")
        check = gui.add_button("Check (diagnostics)")
        diag = gui.add_markdown("")
        fixes = gui.add_dropdown("suggested strings", ["-"])
        add_fix = gui.add_button("Add the suggested string")
    state = {"gizmo": None, "origin": None, "nodes": [], "suggestions": []}

    def objective_dict(target_offset: np.ndarray) -> dict:
        s = session.structure
        nodes = state["nodes"]
        ax = axes.value
        idx = ["xyz".index(a) for a in ax]
        o = {"kind": kind.value, "nodes": nodes, "axes": ax, "psi": float(psi.value)}
        if kind.value == "position":
            o["theta"] = float(theta.value)
            if traj.value == "deployment":
                o.update(nodes="free", axes="x")
                o["trajectory"] = {"type": "deployment", "profile": "half-cosine", "x1": 7.0,
                                   "duration": float(duration.value), "hold": 2.0}
                return o
            target = (s.N[:, nodes] + target_offset[:, None])[idx].T
            o["target"] = target.tolist()
            o["trajectory"] = {"type": traj.value} if traj.value == "hold" else \
                {"type": traj.value, "duration": float(duration.value)}
        else:
            o["target"] = np.zeros((len(nodes), len(ax))).tolist()
            o["trajectory"] = {"type": "hold"}
        return o

    def apply(offset: np.ndarray) -> None:
        control = {"objectives": [objective_dict(offset)], "feedforward": bool(feedforward.value)}
        if robust.value:
            control["robust"] = {"twist_psi": 10.0, "twist_weight": 0.1}
        session.set_control(control)

    @set_from_sel.on_click
    def _(_) -> None:
        nodes = list(session.selected_nodes)
        if not nodes and traj.value != "deployment":
            ctx.client.add_notification(title="objective", body="select the nodes of interest first", color="red",
                                        auto_close_seconds=6)
            return
        state["nodes"] = nodes
        apply(np.zeros(3))
        _place_gizmo(nodes)

    def _place_gizmo(nodes) -> None:
        if state["gizmo"] is not None:
            state["gizmo"].remove()
            state["gizmo"] = None
        if not nodes or kind.value != "position" or traj.value == "deployment":
            return
        origin = session.structure.N[:, nodes].mean(axis=1)
        state["origin"] = origin
        h = ctx.client.scene.add_transform_controls("/objective/target", scale=0.5, disable_rotations=True,
                                                     position=tuple(origin))
        state["gizmo"] = h

        @h.on_update
        def _(event) -> None:  # at the drag's end the target follows the gizmo; the ghost shows it
            if event.phase != "end":
                return
            apply(np.asarray(event.target.position, dtype=float) - state["origin"])
            run_check()

    @clear.on_click
    def _(_) -> None:
        session.set_control(None)
        _place_gizmo([])

    def run_check() -> None:
        def work() -> None:
            try:
                spec = session.control_spec()
                if spec is None:
                    diag.content = "no objectives"
                    return
                diag.content = "checking ..."
                d = diagnose(session.structure, spec, suggest=True, max_candidates=400)
            except StructureError as exc:
                diag.content = f"refused: {md_text(exc)}"
                return
            lines = d.lines()
            diag.content = "  \n".join(md_text(line) for line in lines[:14])
            state["suggestions"] = [sg.nodes for sg in d.suggestions[:8]]
            fixes.options = ["-"] + [f"{a}-{b}" for a, b in state["suggestions"]]

        threading.Thread(target=work, daemon=True).start()

    @check.on_click
    def _(_) -> None:
        run_check()

    @add_fix.on_click
    def _(_) -> None:
        if fixes.value == "-":
            return
        a, b = (int(v) for v in fixes.value.split("-"))
        session.selected_nodes = [a, b]
        if session.add_member("string"):
            run_check()

    ctx.refreshers.append(lambda: setattr(summary, "content", md_text(_summary(session))))


def _summary(session) -> str:
    c = session.control
    if not c:
        return "no objectives (the run is a free response)"
    parts = []
    for o in c.get("objectives", []):
        nodes = o["nodes"] if isinstance(o["nodes"], str) else ", ".join(f"n{i + 1}" for i in o["nodes"])
        tr = o.get("trajectory", {}).get("type", "hold")
        parts.append(f"{o['kind']} {o['axes']} of {nodes} ({tr})")
    extra = " · robust" if c.get("robust") else ""
    return "; ".join(parts) + (" · feed-forward" if c.get("feedforward", True) else " · thesis form") + extra
