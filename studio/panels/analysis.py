"""Analysis panel: judge the design (thesis Sec. 4.1's considerations) by its stability verdict, natural modes
and minimal-mass sizing, all computed by :mod:`structures.reports` (:func:`~structures.reports.analyse_design`)
off the GUI thread; a mode animated in the scene on demand; the report downloaded as the JSON
``tensegrity analyse --json`` prints.

Everything here belongs to one design: every change of the design or its objectives
(``Session.design_listeners``) empties the results and stops the animation; an analysis that finishes after
such a change (``Session.design_version``) is discarded.
"""

from __future__ import annotations

import dataclasses
import json
import math
import threading
import time
from typing import Any

import numpy as np
import viser

from structures import strings
from structures.analysis import Modes
from structures.export.colors import UTILISATION_BANDS, utilisation_colors
from structures.fileio import json_default
from structures.materials import MATERIALS, Material
from structures.model import Structure, StructureError
from structures.reports import DesignAnalysis, analyse_design, analysis_csv
from structures.strength import BREAKING, LoadCase, StrengthReport

from ..scene import MemberColors
from ..text import md_text
from . import Context

ANALYSING = "analysing: stability, modes, minimal-mass sizing"  # the status line while it runs
ANIMATE_FPS = 20.0  # frames a second of a mode's animation
AMPLITUDE_FRACTION = 0.1  # the largest node excursion of an animated mode, as a fraction of the design's size
SWEEP_PERIOD_S = 4.0  # s: a zero mode (no frequency) is swept linearly back and forth over this period
DEFAULT_GRAVITY = (0.0, 0.0, -9.81)  # m/s^2, when the scenario has none (z up, as the designs are built)
PLANAR_GRAVITY = (0.0, -9.81, 0.0)  # m/s^2, for a planar design (z = 0: its plane is x-y, "down" is -y)
NO_MODES = "-"  # the modes dropdown before an analysis
#: appended to the status line when a sizing input was changed after the analysis shown
INPUTS_CHANGED = "**inputs changed since (materials, safety factor, gravity or bar radius): press Analyse to update**"
BAR_MATERIAL, STRING_MATERIAL = "aluminium_6061_t6", "dyneema_sk75"  # the CLI's defaults
DEFAULT_BAR_RADIUS_MM = 10.0  # as built: bars of no radius of their own are solid rods of this radius


# ============================================================================ pure parts
def mode_options(m: Modes) -> dict[str, int]:
    """The modes as dropdown entries ("mode 7: 3.18 Hz", 1-based as the CLI lists them) -> index, lowest
    first; zero modes say whether they are rigid-body motions or mechanisms."""
    out: dict[str, int] = {}
    for k, f in enumerate(m.frequencies_hz):
        if f == 0:
            what = "rigid-body" if k < m.rigid_body_modes else "mechanism"
            out[f"mode {k + 1}: 0 Hz ({what})"] = k
        else:
            out[f"mode {k + 1}: {f:.3g} Hz" + (" (negative stiffness)" if f < 0 else "")] = k
    return out


def design_size(N: np.ndarray) -> float:
    """The design's size, m: the diagonal of its nodes' bounding box (1 m for a single point)."""
    d = float(np.linalg.norm(N.max(axis=1) - N.min(axis=1))) if N.size else 0.0
    return d if d > 0 else 1.0


def mode_frame(N: np.ndarray, shape: np.ndarray, f_hz: float, t: float) -> np.ndarray:
    """(3, n) nodes at time ``t`` (s) of mode ``shape`` (3, n) animated about ``N`` (3, n):
    N + a w(t) phi with a = :data:`AMPLITUDE_FRACTION` x the design's size over the mode's largest node
    amplitude, w = sin(2 pi |f| t) (the small-oscillation solution of M q'' + K q = 0 along a mode), or for a
    zero mode (f = 0: no restoring force) a linear sweep, a triangle wave of period :data:`SWEEP_PERIOD_S`."""
    amp = float(np.linalg.norm(shape, axis=0).max(initial=0.0))
    if amp == 0:
        return np.array(N, dtype=float)
    a = AMPLITUDE_FRACTION * design_size(N) / amp
    if f_hz != 0:
        w = math.sin(2.0 * math.pi * abs(f_hz) * t)
    else:
        u = (t / SWEEP_PERIOD_S) % 1.0
        w = 4.0 * u - 1.0 if u < 0.5 else 3.0 - 4.0 * u
    return N + a * w * shape


def load_case(gravity_on: bool, scenario_gravity, planar: bool = False) -> LoadCase | None:
    """The sizing's load case: the scenario's gravity when on (else :data:`DEFAULT_GRAVITY`, or in the plane
    of a ``planar`` design :data:`PLANAR_GRAVITY`: a planar design carries in-plane loads only), else none."""
    if not gravity_on:
        return None
    default = PLANAR_GRAVITY if planar else DEFAULT_GRAVITY
    g = default if scenario_gravity is None else tuple(float(x) for x in np.asarray(scenario_gravity))
    return LoadCase(gravity=g)


def verdict_text(a: DesignAnalysis) -> str:
    """The stability verdict and counts (markdown; nodes named n1 ..)."""
    return "  \n".join(md_text(x) for x in a.stability.lines())


def mass_table(a: DesignAnalysis) -> str:
    """The sizing's masses as a markdown table, kg: total, bars, strings, and the design's own bar mass."""
    z = a.sizing
    if z is None:
        return "no members to size"
    load = (a.load or LoadCase()).describe()
    return (f"minimal-mass sizing at safety factor {z.safety_factor:g}, {md_text(load)} "
            f"(bars {md_text(a.bar_material)}, strings {md_text(a.string_material)})\n\n"
            "| mass | kg |\n|---|---|\n"
            f"| total | {z.total_mass:.4g} |\n| bars | {float(z.bar_mass.sum()):.4g} |\n"
            f"| strings | {float(z.string_mass.sum()):.4g} |\n| the design's own bars | {z.structure_bar_mass:.4g} |")


def utilisation_member_colors(r: StrengthReport) -> MemberColors:
    """The members coloured by their utilisation as built (:data:`UTILISATION_BANDS`)."""
    return MemberColors(bars=utilisation_colors(r.bar_utilisation), strings=utilisation_colors(r.string_utilisation))


def utilisation_legend() -> str:
    """The utilisation bands as a row of coloured blocks with their ranges (markdown with inline HTML)."""
    blocks = [f'<span style="background:rgb({r},{g},{b});display:inline-block;width:14px;height:10px"></span> '
              f"{text}" for _, (r, g, b), text in UTILISATION_BANDS]
    return "utilisation (force / capacity): " + " · ".join(blocks) + " · unloaded grey"


def strength_text(a: DesignAnalysis) -> str:
    """The design as built (its bar radii, string areas from their stiffness) under the load: its safety
    factor and governing member, markdown."""
    r = a.strength
    if r is None:
        return md_text(a.strength_note)
    sf = r.safety_factor
    head = (f"as built ({md_text(r.load)}): safety factor {sf:.3g}, governed by {md_text(r.governing)}"
            if math.isfinite(sf) else f"as built ({md_text(r.load)}): no member is loaded")
    if math.isfinite(sf) and sf < 1:
        head += " · **fails**"
    return head + f" · mass {r.total_mass:.4g} kg"


def _utilisation_text(u: float) -> str:
    return f"utilisation {u:.3g}" + (f" (safety factor {1 / u:.3g})" if u > 0 else "")


def _bar_line(a: DesignAnalysis, r: StrengthReport, i: int) -> str:
    P = float(r.forces.bar_force[i])
    sense = "compression" if P > 0 else "tension" if P < 0 else "unloaded"
    line = (f"b{i + 1}: {abs(P):.4g} N {sense}, capacity {r.bar_capacity[i]:.4g} N ({r.bar_mode[i]}), "
            + _utilisation_text(float(r.bar_utilisation[i])))
    sized = "" if a.sizing is None else f"; sized radius {a.sizing.bar_radius[i] * 1e3:.3g} mm"
    return line + sized


def _string_line(a: DesignAnalysis, r: StrengthReport, j: int) -> str:
    line = (f"s{j + 1}: {float(r.forces.string_tension[j]):.4g} N tension, capacity {r.string_capacity[j]:.4g} N "
            f"({BREAKING}), " + _utilisation_text(float(r.string_utilisation[j])))
    sized = "" if a.sizing is None else f"; sized area {a.sizing.string_area[j] * 1e6:.3g} mm^2"
    return line + sized


def member_readout(a: DesignAnalysis | None, bars: list[int], strings_: list[int]) -> str:
    """Force, capacity, utilisation and safety factor (as built) of the selected members, one line each
    (labels b1.., s1..; markdown); a hint when none is selected."""
    if a is None or a.strength is None:
        return ""
    if not bars and not strings_:
        return "select members in the scene to read their utilisation"
    r = a.strength
    lines = [_bar_line(a, r, i) for i in bars if i < len(r.bar_mode)]
    lines += [_string_line(a, r, j) for j in strings_ if j < len(r.string_mass)]
    return "  \n".join(md_text(x) for x in lines)


def custom_material(name: str, density: float, modulus_gpa: float, yield_mpa: float, breaking_mpa: float,
                    known: dict[str, Material]) -> Material:
    """A user-defined material from the panel's fields (E in GPa, strengths in MPa; yield 0: none, a fibre
    that cannot be a bar); StructureError naming the field (the Material's own checks) or a taken name."""
    name = name.strip()
    if name in known:
        raise StructureError(f"material name: {name!r} is taken (built-in or already added); choose another")
    return Material(name, float(density), float(modulus_gpa) * 1e9, float(yield_mpa) * 1e6 if yield_mpa else None,
                    float(breaking_mpa) * 1e6, "user-defined in the studio")


def report_csv(a: DesignAnalysis) -> bytes:
    """The analysis as CSV (a row per member: :func:`structures.reports.analysis_csv`), UTF-8."""
    return analysis_csv(a).encode()


def report_json(a: DesignAnalysis) -> bytes:
    """The report as ``tensegrity analyse --json`` prints it, UTF-8."""
    return (json.dumps(a.report(), indent=2, allow_nan=False, default=json_default) + "\n").encode()


# ============================================================================ the panel
@dataclasses.dataclass
class AnalysisPanel:
    """The panel's handles, the result (of the design :attr:`result_version`) and the animation."""

    analyse: viser.GuiButtonHandle
    status: viser.GuiMarkdownHandle
    verdict: viser.GuiMarkdownHandle
    modes: viser.GuiDropdownHandle
    animate: viser.GuiCheckboxHandle
    bar_material: viser.GuiDropdownHandle
    string_material: viser.GuiDropdownHandle
    safety_factor: viser.GuiNumberHandle
    gravity: viser.GuiCheckboxHandle
    bar_radius: viser.GuiNumberHandle
    masses: viser.GuiMarkdownHandle
    strength: viser.GuiMarkdownHandle
    colour: viser.GuiCheckboxHandle
    legend: viser.GuiMarkdownHandle
    readout: viser.GuiMarkdownHandle
    download: viser.GuiButtonHandle
    download_csv: viser.GuiButtonHandle
    material_fields: dict[str, Any]
    materials: dict[str, Material] = dataclasses.field(default_factory=lambda: dict(MATERIALS))
    shown_readout: tuple = ()  # (result, selection) the read-out was made for
    colors: MemberColors | None = None  # the utilisation colours this panel set last
    result: DesignAnalysis | None = None
    analysed_inputs: tuple = ()  # the sizing inputs (:func:`_sizing_inputs`) the result was made with
    done_status: str = ""  # the status line of the result ("analysed in ... s")
    result_version: int = -1
    options: dict[str, int] = dataclasses.field(default_factory=dict)
    running: bool = False
    stop_animation: threading.Event | None = None  # the running animation's stop flag
    lock: threading.Lock = dataclasses.field(default_factory=threading.Lock)


def build(ctx: Context) -> None:
    panel = ctx.analysis_panel = _make_controls(ctx.gui)
    _attach(panel, ctx)
    _attach_materials(panel, ctx.session)
    ctx.session.design_listeners.append(lambda: _forget_design(panel))
    ctx.refreshers.append(lambda: _refresh_readout(panel, ctx.session))
    ctx.refreshers.append(lambda: _refresh_colour_box(panel, ctx.session))


def _make_controls(gui) -> AnalysisPanel:
    names = list(MATERIALS)
    with gui.add_folder("Analysis", expand_by_default=False):
        handles = dict(
            analyse=gui.add_button("Analyse"),
            status=gui.add_markdown("not analysed yet"),
            verdict=gui.add_markdown(""),
            modes=gui.add_dropdown("mode", [NO_MODES], disabled=True),
            animate=gui.add_checkbox("Animate mode", False, disabled=True),
            bar_material=gui.add_dropdown("bar material", names, initial_value=BAR_MATERIAL),
            string_material=gui.add_dropdown("string material", names, initial_value=STRING_MATERIAL),
            safety_factor=gui.add_number("safety factor", 2.0, min=1.0, step=0.1),
            gravity=gui.add_checkbox("gravity", False, hint="the scenario's gravity, else (0, 0, -9.81) m/s^2 (planar designs: (0, -9.81, 0))"),
            bar_radius=gui.add_number("bar radius where unset (mm)", DEFAULT_BAR_RADIUS_MM, min=0.01, step=0.5,
                                      hint="as built: bars whose own radius is 0 (the shipped designs) are solid "
                                           "rods of this radius"),
            strength=gui.add_markdown(""),
            colour=gui.add_checkbox("Colour members by utilisation", False, disabled=True,
                                    hint="the design as built: its bar radii, string areas from their stiffness"),
            legend=gui.add_markdown(""),
            readout=gui.add_markdown(""),
            masses=gui.add_markdown(""),
            download=gui.add_button("Download analysis (JSON)", disabled=True),
            download_csv=gui.add_button("Download analysis (CSV)", disabled=True),
        )
        handles["material_fields"] = _material_controls(gui)
    return AnalysisPanel(**handles)


def _material_controls(gui) -> dict[str, Any]:
    """The fields of a user-defined material (figures in the units engineers quote)."""
    with gui.add_folder("New material", expand_by_default=False):
        return dict(name=gui.add_text("name", "my_material"),
                    density=gui.add_number("density (kg/m^3)", 1000.0, min=0.0, step=10.0),
                    modulus=gui.add_number("Young's modulus (GPa)", 10.0, min=0.0, step=0.1),
                    yield_=gui.add_number("yield strength (MPa, 0: none)", 100.0, min=0.0, step=1.0,
                                          hint="0 for a fibre: no compressive strength, strings only"),
                    breaking=gui.add_number("breaking strength (MPa)", 100.0, min=0.0, step=1.0),
                    add=gui.add_button("Add material"))


def _attach(panel: AnalysisPanel, ctx: Context) -> None:
    @panel.analyse.on_click
    def _(_) -> None:
        _start_analysis(panel, ctx.session)

    @panel.animate.on_update
    def _(_) -> None:
        if panel.animate.value:
            _start_animation(panel, ctx.session)
        else:
            _stop_animation(panel, ctx.session)

    @panel.modes.on_update
    def _(_) -> None:  # another mode: the animation follows it
        if panel.animate.value:
            _start_animation(panel, ctx.session)

    @panel.colour.on_update
    def _(_) -> None:
        _show_utilisation(panel, ctx.session)

    for h in (panel.bar_material, panel.string_material, panel.safety_factor, panel.gravity, panel.bar_radius):
        h.on_update(lambda _: _note_inputs(panel))

    def download(name: str, content) -> None:
        def send(event) -> None:
            with panel.lock:
                a = panel.result
            if a is not None and event.client is not None:
                event.client.send_file_download(name, content(a), save_immediately=True)
        return send

    panel.download.on_click(download("analysis.json", report_json))
    panel.download_csv.on_click(download("analysis.csv", report_csv))


def _attach_materials(panel: AnalysisPanel, session) -> None:
    f = panel.material_fields

    @f["add"].on_click
    def _(_) -> None:
        try:
            with panel.lock:
                m = custom_material(f["name"].value, f["density"].value, f["modulus"].value, f["yield_"].value,
                                    f["breaking"].value, panel.materials)
                panel.materials[m.name] = m
        except StructureError as exc:
            session.notify("new material: refused", str(exc), True)
            return
        names = list(panel.materials)
        panel.bar_material.options = names
        panel.string_material.options = names
        session.notify("new material", f"{m.name} added to the bar and string materials"
                       + ("" if m.yield_strength else " (strings only: it has no yield strength)"), False)


def _sizing_inputs(panel: AnalysisPanel) -> tuple:
    """The fields a sizing and the strength as built depend on, as they stand now."""
    return (panel.bar_material.value, panel.string_material.value, float(panel.safety_factor.value),
            bool(panel.gravity.value), float(panel.bar_radius.value))


def status_line(done: str, inputs_changed: bool) -> str:
    """The status line of a shown result: ``done`` ("analysed in 0.16 s"), and :data:`INPUTS_CHANGED` when
    a sizing input differs from the ones the result was made with (its masses and utilisations are then not
    those of the fields)."""
    return f"{done} · {INPUTS_CHANGED}" if inputs_changed else done


def _note_inputs(panel: AnalysisPanel) -> None:
    """A sizing field changed: say whether the shown result still matches the fields."""
    with panel.lock:
        if panel.result is None or panel.running:
            return
        panel.status.content = status_line(panel.done_status, _sizing_inputs(panel) != panel.analysed_inputs)


def _show_utilisation(panel: AnalysisPanel, session) -> None:
    """Colour the members by utilisation (or back to grey bars and tension-coloured strings)."""
    with session.lock, panel.lock:
        a = panel.result
        on = bool(panel.colour.value) and a is not None and a.strength is not None \
            and a.structure is session.structure
        panel.legend.content = utilisation_legend() if on else ""
        if on:
            panel.colors = utilisation_member_colors(a.strength)
            session.set_member_colors(panel.colors)
        else:  # another panel's colours (a self-stress mode) are left alone
            session.release_member_colors(panel.colors)


def _refresh_colour_box(panel: AnalysisPanel, session) -> None:
    """A refresher: another panel took over the member colours (e.g. a self-stress mode): untick."""
    with session.lock:
        taken = panel.colour.value and panel.colors is not None and not session.shows_member_colors(panel.colors)
    if taken:
        panel.colour.value = False


def _refresh_readout(panel: AnalysisPanel, session) -> None:
    """A refresher: the selected members' utilisation, remade when the result or the selection changes."""
    with session.lock:
        key = (id(panel.result), tuple(session.selected_bars), tuple(session.selected_strings))
        bars, strings_ = list(session.selected_bars), list(session.selected_strings)
    if key == panel.shown_readout:
        return
    panel.shown_readout = key
    panel.readout.content = member_readout(panel.result, bars, strings_)


def _forget_design(panel: AnalysisPanel) -> None:
    """A design listener (under the session's lock): the results and the animation belonged to the old
    design. Unticking the checkbox stops the animation and redraws the design."""
    with panel.lock:
        panel.result, panel.options = None, {}
        if not panel.running:
            panel.status.content = "not analysed yet"
    panel.animate.value = False
    panel.masses.content = panel.strength.content = panel.legend.content = ""
    panel.colour.value = False
    _show_result(panel, None)


def _show_result(panel: AnalysisPanel, a: DesignAnalysis | None) -> None:
    options = mode_options(a.modes) if a is not None and a.modes is not None else {}
    panel.options = options
    panel.verdict.content = verdict_text(a) if a is not None else ""
    chosen = panel.modes.value  # a re-analysis of the same design keeps the user's mode
    panel.modes.options = list(options) or [NO_MODES]
    first = next((k for k, i in options.items() if a.modes.frequencies_hz[i] != 0), None) if options else None
    panel.modes.value = chosen if chosen in options else first or (next(iter(options)) if options else NO_MODES)
    panel.modes.disabled = panel.animate.disabled = not options
    panel.download.disabled = panel.download_csv.disabled = a is None
    panel.strength.content = strength_text(a) if a is not None else ""
    panel.colour.disabled = a is None or a.strength is None


# ---------------------------------------------------------------------------- the analysis thread
def _start_analysis(panel: AnalysisPanel, session) -> None:
    """Analyse on a thread of its own; a click while one runs is ignored."""
    with panel.lock:
        if panel.running:
            return
        panel.running = True
    panel.analyse.disabled = True
    panel.status.content = f"{ANALYSING} ..."
    with session.lock:
        version, s = session.design_version, session.structure
        load = load_case(bool(panel.gravity.value), session.run_settings.get("gravity"), session.structure.planar)
    with panel.lock:
        inputs = _sizing_inputs(panel)
        options = dict(safety_factor=float(panel.safety_factor.value),
                       bar_material=panel.materials[panel.bar_material.value],
                       string_material=panel.materials[panel.string_material.value],
                       bar_radius=float(panel.bar_radius.value) * 1e-3)
    threading.Thread(target=_analysis_work, args=(panel, session, version, s, load, options, inputs),
                     name="tensegrity-analysis", daemon=True).start()


def _analysis_work(panel: AnalysisPanel, session, version: int, s: Structure, load: LoadCase | None,
                   options: dict, inputs: tuple | None = None) -> None:
    """The analysis thread: stability and modes, then the sizing (its refusal shown, the rest kept); the
    result is shown only if the design is still the one it began on."""
    t0 = time.perf_counter()
    a, status, masses = None, "", ""
    try:
        a = analyse_design(s, sizing=False)
        try:
            a = a.sized(load, **options)
            masses = mass_table(a)
        except StructureError as exc:
            masses = f"sizing refused: {md_text(exc)}"
        status = f"analysed in {time.perf_counter() - t0:.2f} s"
    except StructureError as exc:
        status = f"refused: {md_text(exc)}"
    except Exception as exc:  # noqa: BLE001 - a failed analysis must leave the panel usable
        status = f"analysis failed: {md_text(str(exc) or type(exc).__name__)}"
    with session.lock:
        with panel.lock:
            panel.running = False
            stale = session.design_version != version or session.structure is not s
            if not stale:
                panel.result, panel.result_version = a, version
                panel.analysed_inputs, panel.done_status = inputs or (), status
        panel.analyse.disabled = False
        if stale:
            panel.status.content = "not analysed yet"  # made for an older design: dropped
            return
        changed = a is not None and inputs is not None and _sizing_inputs(panel) != inputs  # edited meanwhile
        panel.status.content = status_line(status, changed)
        panel.masses.content = masses
        _show_result(panel, a)  # outside the panel's lock: a new mode choice restarts a running animation
        _show_utilisation(panel, session)  # a re-analysis (other materials, load) recolours at once


# ---------------------------------------------------------------------------- the animation thread
def _start_animation(panel: AnalysisPanel, session) -> None:
    """(Re)start animating the chosen mode; refused while a run plays."""
    _stop_animation(panel, session, redraw=False)
    with session.lock, panel.lock:
        a, k = panel.result, panel.options.get(panel.modes.value)
        ok = a is not None and a.modes is not None and k is not None and panel.result_version == session.design_version
        playing = session.playing
        if ok and not playing:
            stop = panel.stop_animation = threading.Event()
    if playing:
        session.notify("animate mode", "a run is playing: pause or stop it first", True)
    if not ok or playing:
        panel.animate.value = False
        return
    threading.Thread(target=_animate, args=(panel, session, a, k, stop), name="tensegrity-mode", daemon=True).start()


def _stop_animation(panel: AnalysisPanel, session, redraw: bool = True) -> None:
    with panel.lock:
        stop, panel.stop_animation = panel.stop_animation, None
    if stop is not None:
        stop.set()
        if redraw:
            session.draw()


def _animate(panel: AnalysisPanel, session, a: DesignAnalysis, k: int, stop: threading.Event) -> None:
    """The animation thread: the mode's frames through the session's view at :data:`ANIMATE_FPS`, each under
    the session's lock after checking that it is still wanted (so no frame lands after the redraw of a stop
    or a design change); a run that starts ends it."""
    s, shape, f = a.structure, a.modes.shapes[k], float(a.modes.frequencies_hz[k])
    tension = strings.static_tensions(s, s.N) if s.alpha else None
    t0 = time.monotonic()
    while not stop.wait(1.0 / ANIMATE_FPS):
        with session.lock:
            if stop.is_set() or session.structure is not s:
                return
            if session.playing:
                break
            session.view.show(s, mode_frame(s.N, shape, f, time.monotonic() - t0), tension, session.vmax,
                              selected_nodes=session.selected_nodes, selected_bars=session.selected_bars,
                              selected_strings=session.selected_strings, reference=session.rest_reference(),
                              pickable=False, member_colors=session.rest_member_colors())
    if not stop.is_set():  # a run started: untick (its callback stops this animation and redraws)
        panel.animate.value = False
