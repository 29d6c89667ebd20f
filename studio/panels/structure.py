"""Structure panel: presets (with the self-similar parameters, rebuilt live), files in assets/, upload and
download of JSON, and a read-out of the design."""

from __future__ import annotations

import json
from pathlib import Path

from structures import formats, presets, statics
from structures.model import StructureError

from ..session import arm_control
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


def asset_files() -> list[str]:
    return sorted(p.name for p in ASSETS.glob("*.json")) if ASSETS.is_dir() else []


_READOUT: dict[int, tuple[object, str]] = {}  # id -> (structure, text): the structure is kept so its id is not reused


def readout(session) -> str:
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
        eq = f"equilibrium unknown ({exc})"
    text = (f"**{s.name or 'design'}** — {s.n} nodes, {s.beta} bars, {s.alpha} strings, {len(s.pinned)} pinned  \n"
            f"class {s.class_k} · DOF {s.dof} (mechanism {s.mechanism_dof}) · mass {s.total_mass:.3g} kg  \n"
            f"{eq}")
    _READOUT[id(s)] = (s, text)
    return text


def build(ctx: Context) -> None:
    gui, session = ctx.gui, ctx.session
    with gui.add_folder("Structure"):
        info = gui.add_markdown(readout(session))
        preset = gui.add_dropdown("Preset", list(PRESET_MENU) + ["file: " + f for f in asset_files()],
                                  initial_value="T2D1 arm (Sec. 4.3)")
        with gui.add_folder("T_kD_1 parameters", expand_by_default=False):
            k = gui.add_slider("k (stages)", 1, 4, 1, 2)
            dim = gui.add_dropdown("dimension", ["2", "3"], initial_value="3")
            alpha_t = gui.add_slider("T-bar angle (deg)", 10.0, 80.0, 1.0, 45.0)
            alpha_d = gui.add_slider("D-bar angle (deg)", 5.0, 85.0, 1.0, 30.0)
            ell_d = gui.add_number("D-bar length (m)", 1.0, min=0.05, max=10.0, step=0.05)
        upload = gui.add_upload_button("Load JSON", mime_type="application/json", icon=None)
        download = gui.add_button("Save JSON")

    def load_preset(label: str) -> None:
        if label.startswith("file: "):
            path = ASSETS / label[len("file: "):]
            try:
                obj = formats.load_any(path)
            except StructureError as exc:
                ctx.client.add_notification(title="load refused", body=str(exc), color="red", auto_close_seconds=8)
                return
            _set_loaded(ctx, obj, path.name)
            return
        name, params = PRESET_MENU[label]
        if name == "tkd1":
            params = {"k": int(k.value), "dim": int(dim.value), "alpha_T": float(alpha_t.value),
                      "alpha_D": float(alpha_d.value), "ell_D": float(ell_d.value)}
        try:
            s = presets.build(name, params)
        except StructureError as exc:
            ctx.client.add_notification(title="preset refused", body=str(exc), color="red", auto_close_seconds=8)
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

    @upload.on_upload
    def _(event) -> None:
        f = upload.value
        try:
            text = f.content.decode("utf-8")
            d = json.loads(text)
            obj = (formats.scenario_from_dict(d, ASSETS, f.name) if isinstance(d, dict)
                   and d.get("format") == "tensegrity-scenario/1" else formats.structure_from_dict(d, f.name))
        except (UnicodeDecodeError, json.JSONDecodeError) as exc:
            ctx.client.add_notification(title="upload refused", body=f"{f.name}: not JSON ({exc})", color="red",
                                        auto_close_seconds=8)
            return
        except StructureError as exc:
            ctx.client.add_notification(title="upload refused", body=str(exc), color="red", auto_close_seconds=8)
            return
        _set_loaded(ctx, obj, f.name)

    @download.on_click
    def _(event) -> None:
        text = json.dumps(session.scenario_dict(), indent=1) + "\n"
        event.client.send_file_download("design.json", text.encode(), save_immediately=True)

    ctx.refreshers.append(lambda: setattr(info, "content", readout(session)))


def _set_loaded(ctx: Context, obj, source: str) -> None:
    from structures.model import Structure

    if isinstance(obj, Structure):
        ctx.session.set_design(obj, None, f"load {source}")
    else:
        ctx.session.set_design(obj.structure, obj.control, f"load {source}")
        ctx.session.run_settings.update(duration=obj.duration, dt=obj.dt, closed_loop=obj.control is not None)
