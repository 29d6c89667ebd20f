"""Structure panel: presets (with the self-similar parameters, rebuilt live), files in assets/, upload and
download of JSON, and a read-out of the design."""

from __future__ import annotations

import json
import threading
import time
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
    "cylindrical triplex (Sec. 5.2.1)": ("triplex", {}),
}


#: The T_kD_1 parameters the studio offers, spec name -> widget label; their ranges, steps and defaults are
#: the preset's own (structures.presets, the same specs ``tensegrity preset`` lists), never repeated here.
TKD1_WIDGETS = {"k": "k (stages)", "dim": "dimension", "alpha_T": "T-bar angle (deg)",
                "alpha_D": "D-bar angle (deg)", "ell_D": "D-bar length (m)"}


REBUILD_DEBOUNCE_S = 0.3  # s: a slider at rest this long is rebuilt (arrow keys held or dragged: once)
REBUILDER_IDLE_S = 5.0  # s: the rebuild worker ends after this long without requests (started again on demand)


class LatestBuilder:
    """Builds designs off the GUI thread, only ever the latest request: one worker takes the newest
    parameters once no newer ones came for ``debounce`` s, builds them with ``make(params)`` (which may raise
    :class:`StructureError`, passed to ``refused(message)``) and hands the result to ``apply(result)`` under
    the session's lock, unless newer parameters arrived meanwhile or the design changed by other means
    (``Session.design_version``): such a build is stale and dropped. ``status(text)`` says what it is doing
    ("" when idle). ``builds`` counts the builds started (stale ones included), ``dropped`` the stale ones."""

    def __init__(self, session, make: Callable[[dict], Any], apply: Callable[[Any], None],
                 status: Callable[[str], None], refused: Callable[[str], None],
                 debounce: float = REBUILD_DEBOUNCE_S):
        self.session, self.make, self.apply, self.status, self.refused = session, make, apply, status, refused
        self.debounce = debounce
        self.builds = 0
        self.dropped = 0
        self._cond = threading.Condition()
        #: (request number, params, what, when (monotonic s), the design version it was asked on)
        self._latest: tuple[int, dict, str, float, int] | None = None
        self._requests = 0
        self._worker: threading.Thread | None = None

    def request(self, params: dict, what: str) -> None:
        """Ask for a build of ``params`` (``what`` names it in the status line); earlier pending requests
        are forgotten. A request is for the design it was made on: any other change of the design before
        its build is applied makes it stale."""
        with self.session.lock, self._cond:  # the version read in step with the changes (made under the lock)
            self._requests += 1
            self._latest = (self._requests, dict(params), what, time.monotonic(), self.session.design_version)
            if self._worker is None or not self._worker.is_alive():
                self._worker = threading.Thread(target=self._loop, name="tensegrity-rebuild", daemon=True)
                self._worker.start()
            self._cond.notify_all()
        self.status(f"building {what} ...")

    @property
    def busy(self) -> bool:
        with self._cond:
            return self._latest is not None

    def _next(self) -> tuple[int, dict, str, int] | None:
        """The newest request once it has rested ``debounce`` s; None after an idle spell (the worker ends)."""
        with self._cond:
            idle_since = time.monotonic()
            while True:
                if self._latest is None:
                    if time.monotonic() - idle_since > REBUILDER_IDLE_S:
                        self._worker = None
                        return None
                    self._cond.wait(REBUILDER_IDLE_S)
                    continue
                number, params, what, when, version = self._latest
                wait = when + self.debounce - time.monotonic()
                if wait <= 0:
                    return number, params, what, version
                self._cond.wait(wait)

    def _loop(self) -> None:
        while (job := self._next()) is not None:
            number, params, what, version = job
            self.builds += 1
            try:
                result = self.make(params)
            except Exception as exc:  # noqa: BLE001 - a failed build is refused, the worker lives on
                result, error = None, str(exc) or type(exc).__name__
            else:
                error = ""
            with self.session.lock:  # held from the check to the change: no design can slip in between
                with self._cond:
                    stale = number != self._requests or version != self.session.design_version
                    if number == self._requests:  # the newest request: done (or dropped for a newer design)
                        self._latest = None
                if stale:
                    self.dropped += 1
                elif error:
                    self.refused(error)
                else:
                    self.apply(result)
            if not self.busy:
                self.status("")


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
        eq = (f"in equilibrium (residual {res:.1e} N)" if res < 1e-6 else f"**not** in equilibrium ({res:.3g} N)")
        eq = "at its reference shape, without loads: " + eq  # a scenario's start and loads: scenario_note
    except StructureError as exc:
        eq = f"equilibrium unknown ({md_text(exc)})"
    text = (f"**{md_text(s.name or 'design', 200)}** — {s.n} nodes, {s.beta} bars, {s.alpha} strings, "
            f"{len(s.pinned)} pinned  \n"
            f"class {s.class_k} · DOF {s.dof} (mechanism {s.mechanism_dof}) · mass {s.total_mass:.3g} kg  \n"
            f"{eq}")
    _READOUT[id(s)] = (s, text)
    return text


def build(ctx: Context) -> None:
    """The Structure panel. T_kD_1 designs are built by a :class:`LatestBuilder` (kept as
    ``ctx.tkd1_builder``), so its sliders never hold the GUI thread nor queue stale rebuilds."""
    gui, session = ctx.gui, ctx.session
    with gui.add_folder("Structure"):
        info = gui.add_markdown(readout(session))
        building = gui.add_markdown("", visible=False)
        files = asset_files()
        preset = gui.add_dropdown("Preset", list(PRESET_MENU) + ["file: " + f for f in files],
                                  initial_value="T2D1 arm (Sec. 4.3)")
        tkd1_folder = gui.add_folder("T_kD_1 parameters", expand_by_default=False,
                                     visible=preset_is_tkd1("T2D1 arm (Sec. 4.3)"))
        with tkd1_folder:
            k, dim, alpha_t, alpha_d, ell_d = (param_widget(gui, presets.PRESETS["tkd1"].param(name), label)
                                               for name, label in TKD1_WIDGETS.items())
        widgets = dict(zip(TKD1_WIDGETS, (k, dim, alpha_t, alpha_d, ell_d)))
        _fit_k_range(k, int(dim.value))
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
        if name == "tkd1":  # off the GUI thread, only the latest parameters (the sliders fire on every tick)
            params = {"k": int(k.value), "dim": int(dim.value), "alpha_T": float(alpha_t.value),
                      "alpha_D": float(alpha_d.value), "ell_D": float(ell_d.value)}
            asked.update({name: h.value for name, h in widgets.items()})
            tkd1.request(params, f"T_kD_1 k={params['k']} ({params['dim']}D)")
            return
        try:
            s = presets.build(name, params)
        except StructureError as exc:
            refuse("preset refused", str(exc))
            return
        control = arm_control() if name == "t2d1-arm" else None
        session.set_design(s, control, f"preset {name}")

    built = {name: h.value for name, h in widgets.items()}  # the parameters of the last T_kD_1 built
    resetting = threading.Event()  # set while the widgets are put back: their on_update is not the user's

    asked: dict[str, Any] = {}  # the widgets' values of the newest request (the only one ever applied)

    def applied(s: Structure) -> None:
        built.update(asked)
        session.set_design(s, None, "preset tkd1")

    def refused(body: str) -> None:  # a refused build puts the widgets back on the design shown
        refuse("preset refused", body)
        resetting.set()
        try:
            _fit_k_range(k, int(built["dim"]))
            for name, h in widgets.items():
                h.value = built[name]
        finally:
            resetting.clear()

    tkd1 = ctx.tkd1_builder = LatestBuilder(
        session, lambda params: presets.build("tkd1", params), applied,
        lambda text: _show_building(building, text), refused)

    @preset.on_update
    def _(_) -> None:
        tkd1_folder.visible = preset_is_tkd1(preset.value)
        load_preset(preset.value)

    @dim.on_update
    def _(_) -> None:
        _fit_k_range(k, int(dim.value))

    for h in (k, dim, alpha_t, alpha_d, ell_d):
        @h.on_update
        def _(_) -> None:
            if preset_is_tkd1(preset.value) and not resetting.is_set():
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


def preset_is_tkd1(label: str) -> bool:
    """Whether the menu entry ``label`` is the T_kD_1 generator (its parameter widgets are shown only then)."""
    return PRESET_MENU.get(label, ("",))[0] == "tkd1"


def _fit_k_range(k_slider, dim: int) -> None:
    """The k slider's range for ``dim``: 1 .. TKD1_K_MAX in 3D, 1 .. TKD1_K_MAX_2D in 2D (the force densities
    double per stage; at the default stiffness a 2D k = 6 has no rest lengths), its value clamped."""
    hi = presets.TKD1_K_MAX_2D if dim == 2 else presets.TKD1_K_MAX
    if k_slider.max != hi:
        k_slider.max = hi
    if k_slider.value > hi:
        k_slider.value = hi


def _show_building(markdown, text: str) -> None:
    """The Structure panel's build status: ``text`` shown ("building T_kD_1 k=3 (2D) ..."), hidden when ""."""
    if text:
        markdown.content = md_text(text)
    markdown.visible = bool(text)
