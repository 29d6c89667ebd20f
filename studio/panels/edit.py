"""Edit panel: select nodes and members (in the scene, or strings from a list), add strings and bars,
delete, pin, move nodes with a gizmo in edit mode, member properties, prestress, undo and redo."""

from __future__ import annotations

import dataclasses
import threading
from typing import Any

import numpy as np

from structures import statics
from structures.model import Structure, StructureError

from ..text import md_text
from . import Context


def member_values(s: Structure, bars: list[int], strings: list[int]) -> tuple[dict[str, float], str]:
    """The member-property fields' values for a selection (the first selected string and the first selected
    bar, each shown when one is selected) and a markdown line naming whose values they are.

    A string shows its stiffness k (N/m), damping z (N s/m), rest length (m) and its force density gamma
    (N/m) at the design's shape by the string law (App. A, ``statics.force_densities``); a bar its mass
    (kg) and radius (m). ``({}, "")`` when no member is selected."""
    values: dict[str, float] = {}
    whose: list[str] = []
    for kind, idx, prefix in (("string", strings, "s"), ("bar", bars, "b")):
        if not idx:
            continue
        i = idx[0]
        more = f" (the first of {len(idx)} selected {kind}s)" if len(idx) > 1 else ""
        whose.append(f"{prefix}{i + 1}{more}")
        if kind == "string":
            try:
                gamma = float(statics.force_densities(s)[i])
            except StructureError:
                gamma = float("nan")
            values.update(stiffness=float(s.stiffness[i]), damping=float(s.damping[i]),
                          rest_length=float(s.rest_length[i]), prestress=gamma)
        else:
            values.update(mass=float(s.bar_mass[i]), radius=float(s.bar_radius[i]))
    shape = " (gamma at the design's shape)" if strings else ""
    return values, f"values of {', '.join(whose)}{shape}" if whose else ""  # member labels: no user text


@dataclasses.dataclass
class Gizmo:
    """The edit-mode gizmo of one tab: its handle (None when not shown), the node it moves, and a lock (the
    refresh thread and design listeners both place it)."""

    handle: Any = None
    node: int | None = None
    lock: threading.RLock = dataclasses.field(default_factory=threading.RLock)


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
            stiffness = gui.add_number("stiffness k (N/m)", 100.0, min=0.0, step=0.01)
            damping = gui.add_number("damping z (N s/m)", 0.0, min=0.0, step=0.01)
            rest = gui.add_number("rest length (m)", 1.0, min=0.0, step=1e-4)
            prestress = gui.add_number("prestress gamma (N/m)", 1.0, min=0.0, step=1e-3)
            mass = gui.add_number("bar mass (kg)", 1.0, min=1e-6, step=1e-3)
            radius = gui.add_number("bar radius (m)", 0.0, min=0.0, step=1e-4)
            whose = gui.add_markdown("select a member to see its values")
            apply_s = gui.add_button_group("Apply to strings", ["k", "z", "rest", "prestress"])
            apply_b = gui.add_button_group("Apply to bars", ["mass", "radius"])
        solve = gui.add_button("Re-solve prestress (gamma >= 1 N/m)")
        history = gui.add_button_group("History", ["undo", "redo"])

    session.view.on_node_click(session.click_node)
    session.view.on_bar_click(session.click_bar)
    session.view.on_string_click(session.click_string)
    gizmo = Gizmo()
    fields = {"stiffness": stiffness, "damping": damping, "rest_length": rest, "prestress": prestress,
              "mass": mass, "radius": radius}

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
        session.set_member_properties(**{key: float(fields[key].value)})

    @apply_b.on_click
    def _(_) -> None:
        session.set_member_properties(**{apply_b.value: float(fields[apply_b.value].value)})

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
        with gizmo.lock:
            want = session.selected_nodes[-1] if session.edit_mode and session.selected_nodes else None
            if want == gizmo.node:
                return
            _remove_gizmo(gizmo)
            if want is not None:
                _place_gizmo(ctx, gizmo, want)

    def _follow_design() -> None:  # a design listener: the gizmo never outlives the node it moves
        with gizmo.lock:
            node = gizmo.node
            if node is None:
                return
            _remove_gizmo(gizmo)  # a new one where the node now is (the page's drag state goes with the old)
            if node < session.structure.n and session.edit_mode and node in session.selected_nodes:
                _place_gizmo(ctx, gizmo, node)

    session.design_listeners.append(_follow_design)

    shown: dict[str, Any] = {}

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
        _show_member_values(session, fields, whose, shown)
        labels = ["-"] + _string_labels(session)
        if list(strings.options) != labels:
            strings.options = labels
        _sync_gizmo()

    ctx.refreshers.append(refresh)


def _string_labels(session) -> list[str]:
    s = session.structure
    return [f"s{j + 1}: {s.labels[a]}-{s.labels[b]}" for j, (a, b) in enumerate(s.strings)]


def _show_member_values(session, fields: dict[str, Any], whose, shown: dict[str, Any]) -> None:
    """Fill the member-property fields with the selected member's values (:func:`member_values`) when the
    selection or the design changed since they were last filled (``shown`` remembers what was)."""
    key = (session.structure, tuple(session.selected_bars), tuple(session.selected_strings))
    if shown.get("key") == key:
        return
    shown["key"] = key
    values, note = member_values(session.structure, list(key[1]), list(key[2]))
    for name, v in values.items():
        if np.isfinite(v):
            fields[name].value = v
    whose.content = note or "select a member to see its values"


def _remove_gizmo(gizmo: Gizmo) -> None:
    if gizmo.handle is not None:
        gizmo.handle.remove()
    gizmo.handle, gizmo.node = None, None


def _place_gizmo(ctx: Context, gizmo: Gizmo, node: int) -> None:
    """Show the gizmo on ``node``; a drag moves the node when it ends (one validated, undoable edit), and a
    refused move puts the gizmo back on the node (a new gizmo there: the page's drag state goes with the
    old one, so the gizmo is drawn where the node is)."""
    session = ctx.session
    h = ctx.client.scene.add_transform_controls("/edit/gizmo", scale=0.4, disable_rotations=True,
                                                 position=tuple(float(v) for v in session.structure.N[:, node]))
    gizmo.handle, gizmo.node = h, node

    @h.on_update
    def _(event) -> None:
        if event.phase != "end":
            return
        if not session.move_node(node, np.asarray(event.target.position, dtype=float)):
            with gizmo.lock:
                if gizmo.handle is h and node < session.structure.n:
                    _remove_gizmo(gizmo)
                    _place_gizmo(ctx, gizmo, node)
