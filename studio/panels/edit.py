"""Edit panel: select nodes and members (in the scene, or strings from a list), add strings and bars,
delete, pin, move nodes with a gizmo in edit mode, member properties, prestress, undo and redo."""

from __future__ import annotations

import numpy as np

from ..text import md_text
from . import Context


def build(ctx: Context) -> None:
    gui, session = ctx.gui, ctx.session
    with gui.add_folder("Edit"):
        sel = gui.add_markdown("nothing selected")
        edit_mode = gui.add_checkbox("Edit mode (drag the selected node)", False)
        row = gui.add_button_group("Add", ["string", "bar"])
        delete = gui.add_button("Delete selected members")
        pin = gui.add_button("Pin / unpin selected nodes")
        clear = gui.add_button("Clear selection")
        strings = gui.add_dropdown("Select string", ["-"] + _string_labels(session))
        with gui.add_folder("Member properties", expand_by_default=False):
            stiffness = gui.add_number("stiffness k (N/m)", 100.0, min=0.0, step=1.0)
            damping = gui.add_number("damping z (N s/m)", 0.0, min=0.0, step=0.1)
            rest = gui.add_number("rest length (m)", 1.0, min=0.0, step=0.01)
            prestress = gui.add_number("prestress gamma (N/m)", 1.0, min=0.0, step=0.1)
            mass = gui.add_number("bar mass (kg)", 1.0, min=1e-6, step=0.1)
            radius = gui.add_number("bar radius (m)", 0.0, min=0.0, step=0.005)
            apply_s = gui.add_button_group("Apply to strings", ["k", "z", "rest", "prestress"])
            apply_b = gui.add_button_group("Apply to bars", ["mass", "radius"])
        solve = gui.add_button("Re-solve prestress (gamma >= 1 N/m)")
        history = gui.add_button_group("History", ["undo", "redo"])

    session.view.on_node_click(session.click_node)
    session.view.on_bar_click(session.click_bar)
    session.view.on_string_click(session.click_string)
    gizmo = {"handle": None, "node": None}

    @row.on_click
    def _(_) -> None:
        session.add_member(row.value)

    @delete.on_click
    def _(_) -> None:
        session.delete_selected()

    @pin.on_click
    def _(_) -> None:
        session.toggle_pin()

    @clear.on_click
    def _(_) -> None:
        session.clear_selection()

    @strings.on_update
    def _(_) -> None:
        if strings.value != "-":
            session.select_strings([int(strings.value.split(":")[0][1:]) - 1])

    @apply_s.on_click
    def _(_) -> None:
        key = {"k": "stiffness", "z": "damping", "rest": "rest_length", "prestress": "prestress"}[apply_s.value]
        val = {"stiffness": stiffness, "damping": damping, "rest_length": rest, "prestress": prestress}[key].value
        session.set_member_properties(**{key: float(val)})

    @apply_b.on_click
    def _(_) -> None:
        val = mass.value if apply_b.value == "mass" else radius.value
        session.set_member_properties(**{apply_b.value: float(val)})

    @solve.on_click
    def _(_) -> None:
        session.resolve_prestress(1.0)

    @history.on_click
    def _(_) -> None:
        (session.undo if history.value == "undo" else session.redo)()

    @edit_mode.on_update
    def _(_) -> None:
        session.edit_mode = bool(edit_mode.value)
        _sync_gizmo()

    def _sync_gizmo() -> None:
        want = session.selected_nodes[-1] if session.edit_mode and session.selected_nodes else None
        if want == gizmo["node"]:
            return
        if gizmo["handle"] is not None:
            gizmo["handle"].remove()
            gizmo["handle"] = None
        gizmo["node"] = want
        if want is None:
            return
        h = ctx.client.scene.add_transform_controls("/edit/gizmo", scale=0.4, disable_rotations=True,
                                                     position=tuple(session.structure.N[:, want]))
        gizmo["handle"] = h

        @h.on_update
        def _(event) -> None:  # the node moves when the drag ends: one validated, undoable edit
            if event.phase == "end":
                session.move_node(want, np.asarray(event.target.position, dtype=float))

    def refresh() -> None:
        s = session.structure
        parts = []
        if session.selected_nodes:
            parts.append("nodes " + ", ".join(s.labels[i] for i in session.selected_nodes))
        if session.selected_bars:
            parts.append("bars " + ", ".join(f"b{i + 1}" for i in session.selected_bars))
        if session.selected_strings:
            parts.append("strings " + ", ".join(f"s{j + 1}" for j in session.selected_strings))
        sel.content = "selected: " + md_text("; ".join(parts) if parts else "nothing")  # labels come from files
        labels = ["-"] + _string_labels(session)
        if list(strings.options) != labels:
            strings.options = labels
        _sync_gizmo()

    ctx.refreshers.append(refresh)


def _string_labels(session) -> list[str]:
    s = session.structure
    return [f"s{j + 1}: {s.labels[a]}-{s.labels[b]}" for j, (a, b) in enumerate(s.strings)]
