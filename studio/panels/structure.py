"""Structure panel: presets (with the self-similar parameters, rebuilt live), files in assets/, upload and
download of JSON, and a read-out of the design."""

from __future__ import annotations

import json
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

from structures import formats, limits, presets, statics
from structures.model import Structure, StructureError

from ..session import arm_control, run_settings_of
from ..text import md_text
from . import Context

ASSETS = Path(__file__).resolve().parents[2] / "assets"

PRESET_MENU = {
    "T2D1 arm (Sec. 4.3)": ("t2d1-arm", {}),
    "T_kD_1 (Sec. 4.1)": ("tkd1", {}),
    "T-bar 2D (Sec. 2.8)": ("tbar", {"dim": 2}),
    "T-bar 3D (Sec. 4.2)": ("tbar", {"dim": 3}),
    "D-bar 2D (Sec. 2.9)": ("dbar", {"dim": 2}),
    "D-bar 3D (Sec. 4.2)": ("dbar", {"dim": 3}),
    "double pendulum (Sec. 2.7)": ("double-pendulum", {}),
}


#: The T_kD_1 parameters the studio offers, spec name -> widget label; their ranges, steps and defaults are
#: the preset's own (structures.presets, the same specs ``tensegrity preset`` lists), never repeated here.
TKD1_WIDGETS = {"k": "k (stages)", "dim": "dimension", "alpha_T": "T-bar angle (deg)",
                "alpha_D": "D-bar angle (deg)", "ell_D": "D-bar length (m)"}


def param_widget(gui, param: presets.Param, label: str):
    """A widget for a preset parameter, from its spec: a dropdown of its choices, a slider over a bounded
    range, else a number field (:meth:`structures.presets.Param.widget` gives range, step and default)."""
    if param.kind == "choice":
        return gui.add_dropdown(label, [str(c) for c in param.choices], initial_value=str(param.default))
    lo, hi, step, initial = param.widget()
    if lo is not None and hi is not None:
        return gui.add_slider(label, lo, hi, step, initial)
    return gui.add_number(label, initial, min=lo, max=hi, step=step)


def asset_files() -> dict[str, Path]:
    """The menu's own files: name -> path of every ``assets/*.json``. Only these are ever read from the
    server's disk on a client's behalf (the "file: NAME" presets, and the files an uploaded scenario may
    name)."""
    if not ASSETS.is_dir():
        return {}
    return {p.name: p for p in sorted(ASSETS.glob("*.json")) if p.is_file()}


def design_from_json(d: Any, source: str, files: Mapping[str, Path]) -> Structure | formats.Scenario:
    """A structure or a scenario from parsed JSON (an upload or a menu file), whichever its ``format`` tag
    says; a scenario's ``structure`` may name only ``files`` (or be inline, or a preset). Errors start with
    ``source`` and never show a server path."""
    if isinstance(d, dict) and d.get("format") == formats.SCENARIO_FORMAT:
        return formats.scenario_from_dict(d, ASSETS, source, structure_files=files)
    return formats.structure_from_dict(d, source)


def limit_uploads(client, handle, limit: int, refuse: Callable[[str], None]) -> bool:
    """Refuse uploads to ``handle`` larger than ``limit`` bytes as they start, before viser buffers any of
    their parts, and drop the tab's transfers once more than ``limit`` bytes are in flight (a client that
    understates the size); ``refuse(message)`` says why. The page's upload button is released (its
    progress acknowledged) so the next upload works.

    viser 1.1 buffers a whole upload in memory before ``on_upload`` fires and has no size limit, so this
    hooks the tab's connection and its transfer bookkeeping (private API). Returns whether the hook is in
    place; without it the ``on_upload`` check still refuses, only after the bytes arrived.
    """
    from viser import _messages

    conn = getattr(client, "_websock_connection", None)
    states = getattr(client.gui, "_current_file_upload_states", None)
    uuid = getattr(getattr(handle, "_impl", None), "uuid", None)
    if conn is None or not isinstance(states, dict) or uuid is None:
        return False

    def drop(transfer_uuid: str, size: int) -> None:
        states.pop(transfer_uuid, None)  # later parts of it are ignored by viser
        conn.queue_message(_messages.FileTransferPartAck(source_component_uuid=uuid, transfer_uuid=transfer_uuid,
                                                         transferred_bytes=max(size, 0), total_bytes=max(size, 0)))

    def on_start(_client_id, message) -> None:
        size = message.size_bytes
        if message.source_component_uuid != uuid:
            return
        if not isinstance(size, int) or size > limit:
            drop(message.transfer_uuid, size if isinstance(size, int) else 0)
            shown = limits.format_bytes(size) if isinstance(size, int) else "of no stated size"
            refuse(f"{message.filename}: too large ({shown}; the limit is {limits.format_bytes(limit)}); "
                   f"nothing was kept")

    def on_part(client_id, message) -> None:
        if message.source_component_uuid != uuid or message.transfer_uuid not in states:
            return
        mine = {k: v for k, v in states.items() if v.get("client_id", client_id) == client_id}
        if sum(v["transferred_bytes"] for v in mine.values()) > limit:
            for k, v in mine.items():
                drop(k, int(v["total_bytes"]))
            refuse(f"uploads of more than {limits.format_bytes(limit)} at a time are refused; nothing was kept")

    conn.register_handler(_messages.FileTransferStartUpload, on_start)
    conn.register_handler(_messages.FileTransferPart, on_part)
    return True


_READOUT: dict[int, tuple[object, str]] = {}  # id -> (structure, text): the structure is kept so its id is not reused


def scenario_note(run: Mapping[str, Any], structure_name: str = "") -> str:
    """The loaded scenario's name (unless it is the structure's) and description, escaped, and what it sets
    beyond the structure, as markdown lines for the read-out; "" when there is none of it."""
    name, text = run.get("name") or "", run.get("description") or ""
    name = "" if name in (structure_name, "studio design") else name
    set_ = [label for key, label in (("initial_nodes", "initial shape"), ("initial_velocities", "initial velocities"),
                                     ("gravity", "gravity"), ("external_forces", "loads")) if run.get(key) is not None]
    lines = [f"scenario **{md_text(name, 200)}**"] if name else []
    lines += [md_text(text, 2000)] if text else []
    lines += [f"starts with: {', '.join(set_)}"] if set_ else []
    return "".join(line + "  \n" for line in lines)


def readout(session) -> str:
    return scenario_note(getattr(session, "run_settings", None) or {}, session.structure.name) \
        + _structure_readout(session)


def _structure_readout(session) -> str:
    s = session.structure
    hit = _READOUT.get(id(s))
    if hit is not None and hit[0] is s:
        return hit[1]
    if len(_READOUT) > 64:
        _READOUT.clear()
    try:
        res = statics.equilibrium_residual(s)
        eq = f"in equilibrium (residual {res:.1e} N)" if res < 1e-6 else f"**not** in equilibrium ({res:.3g} N)"
    except StructureError as exc:
        eq = f"equilibrium unknown ({md_text(exc)})"
    text = (f"**{md_text(s.name or 'design', 200)}** — {s.n} nodes, {s.beta} bars, {s.alpha} strings, "
            f"{len(s.pinned)} pinned  \n"
            f"class {s.class_k} · DOF {s.dof} (mechanism {s.mechanism_dof}) · mass {s.total_mass:.3g} kg  \n"
            f"{eq}")
    _READOUT[id(s)] = (s, text)
    return text


def build(ctx: Context) -> None:
    gui, session = ctx.gui, ctx.session
    with gui.add_folder("Structure"):
        info = gui.add_markdown(readout(session))
        files = asset_files()
        preset = gui.add_dropdown("Preset", list(PRESET_MENU) + ["file: " + f for f in files],
                                  initial_value="T2D1 arm (Sec. 4.3)")
        with gui.add_folder("T_kD_1 parameters", expand_by_default=False):
            k, dim, alpha_t, alpha_d, ell_d = (param_widget(gui, presets.PRESETS["tkd1"].param(name), label)
                                               for name, label in TKD1_WIDGETS.items())
        upload = gui.add_upload_button("Load JSON", mime_type="application/json", icon=None)
        download = gui.add_button("Save JSON")

    def refuse(title: str, body: str) -> None:  # notifications are plain text: no escaping
        ctx.client.add_notification(title=title, body=body, color="red", auto_close_seconds=8)

    def load_preset(label: str) -> None:
        file = label[len("file: "):] if isinstance(label, str) and label.startswith("file: ") else None
        if file is not None and file in files:  # only what the menu offered: a crafted value never reads
            try:
                obj = design_from_json(limits.read_json(files[file], label=file), file, files)
            except StructureError as exc:
                refuse("load refused", str(exc))
                return
            _set_loaded(ctx, obj, file)
            return
        if label not in PRESET_MENU:
            refuse("preset refused", f"{str(label)[:80]!r} is not one of the menu's entries")
            return
        name, params = PRESET_MENU[label]
        if name == "tkd1":
            params = {"k": int(k.value), "dim": int(dim.value), "alpha_T": float(alpha_t.value),
                      "alpha_D": float(alpha_d.value), "ell_D": float(ell_d.value)}
        try:
            s = presets.build(name, params)
        except StructureError as exc:
            refuse("preset refused", str(exc))
            return
        control = arm_control() if name == "t2d1-arm" else None
        session.set_design(s, control, f"preset {name}")

    @preset.on_update
    def _(_) -> None:
        load_preset(preset.value)

    for h in (k, dim, alpha_t, alpha_d, ell_d):
        @h.on_update
        def _(_) -> None:
            if preset.value.startswith("T_kD_1"):
                load_preset(preset.value)

    limit_uploads(ctx.client, upload, limits.MAX_UPLOAD_BYTES, lambda body: refuse("upload refused", body))

    @upload.on_upload
    def _(event) -> None:
        f = event.target.value
        try:  # size (again: the hook may be missing), UTF-8, nesting depth and duplicate keys, then the format
            d = limits.parse_json(f.content, f.name, limits.MAX_UPLOAD_BYTES)
            obj = design_from_json(d, f.name, files)
        except StructureError as exc:
            refuse("upload refused", str(exc))
            return
        _set_loaded(ctx, obj, f.name)

    @download.on_click
    def _(event) -> None:
        text = json.dumps(session.scenario_dict(), indent=1) + "\n"
        event.client.send_file_download("design.json", text.encode(), save_immediately=True)

    ctx.refreshers.append(lambda: setattr(info, "content", readout(session)))


def _set_loaded(ctx: Context, obj, source: str) -> None:
    """Make a loaded structure or scenario the tab's design; a scenario whole (initial state, gravity, loads,
    integrator, objectives, name and description: :func:`~studio.session.run_settings_of`)."""
    if isinstance(obj, Structure):
        ctx.session.set_design(obj, None, f"load {source}")
    else:
        ctx.session.set_design(obj.structure, obj.control, f"load {source}", run=run_settings_of(obj))
