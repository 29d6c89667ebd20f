"""Diagnostics panel: the controller's Check (run off the GUI thread, with progress), what it found shown in
the scene, and its suggestions applied in one click.

After a Check (:func:`structures.diagnostics.diagnose`, Sec. 3.4 and 3.8):
- the counts (unmet rows, redundant combinations, self-stress modes) and the diagnosis in words;
- the rows that cannot be met (crimson) and those of redundant combinations (violet) marked at their nodes
  in the scene, under ``/diagnostics`` (:mod:`studio.overlays`);
- the self-stress modes, one at a time: the strings coloured by the chosen mode (diverging map, bars grey)
  with a legend and the mode's entries by string label;
- one button per suggestion: a string between two nodes, or a new pinned anchor node with the string to it
  (the thesis's fix of the D-bar, Sec. 3.8), each one undoable edit, after which the Check runs again.

Everything here belongs to one design: every change of the design or its objectives (edit, preset, file,
undo, redo: ``Session.design_listeners``) empties the text, the marks, the mode colours and the suggestions;
a Check that finishes after such a change (``Session.design_version``) is discarded, and a suggestion made
for an older design is refused.
"""

from __future__ import annotations

import dataclasses
import re
import threading
import time

import numpy as np
import viser
from viser._gui_handles import GuiProgressBarHandle

from structures.diagnostics import Diagnostics, diagnose
from structures.model import Structure, StructureError

from ..overlays import (
    STRESS_NEGATIVE,
    STRESS_POSITIVE,
    STRESS_ZERO,
    DiagnosticsOverlay,
    RowMarks,
    row_marks,
    stress_member_colors,
)
from ..scene import MemberColors
from ..session import with_string
from ..text import md_text
from . import Context

CHECK_CANDIDATES = 400  # node pairs a Check tries as new strings
CHECK_LINES = 20  # lines of the diagnosis shown (warnings first)
SUGGESTIONS_SHOWN = 8  # suggested strings offered as buttons
ANCHORS_SHOWN = 6  # suggested anchor sets offered as buttons
MODES_SHOWN = 100  # self-stress modes offered in the dropdown
MODE_ENTRIES = 24  # a mode's largest entries listed under the legend
NO_MODE = "none"  # the mode dropdown's "strings by tension" entry
CHECKING = "checking: rank, self-stresses, feasibility at t = 0, strings that would fix it"  # while it runs
_STRESS_LINE = re.compile(r"^  s\d+ [-+]")  # a self-stress's entries in Diagnostics.lines ("  s1 +1, s2 -0.5")


# ============================================================================ pure parts
@dataclasses.dataclass(frozen=True)
class Fix:
    """One suggestion of a Check as a one-click edit: a string between two existing nodes (``string``,
    0-based), or new pinned anchor nodes, each with a string from an existing node (``anchors``: (node,
    point (3,) m) pairs)."""

    label: str
    string: tuple[int, int] | None = None
    anchors: tuple[tuple[int, tuple[float, float, float]], ...] = ()


def _point(p) -> str:
    return "(" + ", ".join(f"{float(v):.3g}" for v in p) + ")"


def fixes_of(d: Diagnostics, labels: tuple[str, ...]) -> list[Fix]:
    """The suggestions of ``d`` as buttons (labels by the nodes' labels, coordinates in m): strings first,
    then anchor sets (offered when no string between existing nodes helps)."""
    out = [Fix(f"Add string {labels[a]}-{labels[b]}", string=(int(a), int(b)))
           for a, b in (sg.nodes for sg in d.suggestions[:SUGGESTIONS_SHOWN])]
    for group in d.anchor_suggestions[:ANCHORS_SHOWN]:
        parts = [f"{_point(p)} from {labels[a]}" for a, p in group]
        what = "anchor" if len(group) == 1 else "anchors"
        out.append(Fix(f"Add pinned {what} at " + " and ".join(parts),
                       anchors=tuple((int(a), tuple(float(v) for v in p)) for a, p in group)))
    return out


def check_text(d: Diagnostics, most: int = CHECK_LINES) -> str:
    """The diagnosis as the panel shows it (markdown): warnings first, then at most ``most`` lines in all;
    the self-stresses counted, not listed (the mode dropdown shows them one at a time, in the scene)."""
    lines = [x for x in d.lines() if not _STRESS_LINE.match(x)]
    lines = [x for x in lines if x.startswith("warning:")] + [x for x in lines if not x.startswith("warning:")]
    shown = lines[:most] + ([f"... {len(lines) - most} more lines (tensegrity check prints all)"]
                            if len(lines) > most else [])
    return "  \n".join(md_text(x) for x in shown)


def counts_text(d: Diagnostics) -> str:
    """One line: how many rows cannot be met, redundant combinations, self-stress modes, suggestions."""
    fixes = len(d.suggestions[:SUGGESTIONS_SHOWN]) + len(d.anchor_suggestions[:ANCHORS_SHOWN])
    return (f"unmet rows: {len(d.unmet)} · redundant combinations: {len(d.redundant)} · self-stress modes: "
            f"{len(d.self_stresses)} · suggestions: {fixes}")


def mode_options(d: Diagnostics | None) -> list[str]:
    """The mode dropdown's entries: :data:`NO_MODE`, then "mode 1 of k" .. (at most :data:`MODES_SHOWN`)."""
    k = 0 if d is None else len(d.self_stresses)
    return [NO_MODE] + [f"mode {i + 1} of {k}" for i in range(min(k, MODES_SHOWN))]


def _swatch(rgb) -> str:
    r, g, b = (int(v) for v in rgb)
    return f'<span style="background:rgb({r},{g},{b});display:inline-block;width:14px;height:10px"></span>'


def mode_text(v: np.ndarray, most: int = MODE_ENTRIES) -> str:
    """A self-stress mode (alpha,) as the panel shows it (markdown with inline HTML): the colour legend and
    its largest entries by string label (s1 ..), the mode scaled to a largest entry of +1."""
    v = np.asarray(v, dtype=float)
    legend = (f"force density of the mode: {_swatch(STRESS_NEGATIVE)} -1 · {_swatch(STRESS_ZERO)} 0 · "
              f"{_swatch(STRESS_POSITIVE)} +1 (bars grey)")
    order = [j for j in np.argsort(-np.abs(v), kind="stable") if abs(v[j]) > 1e-9]
    entries = ", ".join(f"s{j + 1} {v[j]:+.3g}" for j in order[:most])
    more = f" ... {len(order) - most} more" if len(order) > most else ""
    return f"{legend}  \n{len(order)} strings: {entries}{more}"


# ============================================================================ the panel
@dataclasses.dataclass(frozen=True)
class CheckResult:
    """A finished Check: the design and ``design_version`` it was made for, what it found, its marks."""

    structure: Structure
    version: int
    diagnostics: Diagnostics
    marks: RowMarks
    fixes: tuple[Fix, ...]


@dataclasses.dataclass
class DiagnosticsPanel:
    """The panel's handles, and what belongs to the current design (dropped on each design change)."""

    check: viser.GuiButtonHandle
    progress: GuiProgressBarHandle
    counts: viser.GuiMarkdownHandle
    diag: viser.GuiMarkdownHandle
    show_rows: viser.GuiCheckboxHandle
    mode: viser.GuiDropdownHandle
    mode_text: viser.GuiMarkdownHandle
    fix_folder: viser.GuiFolderHandle
    overlay: DiagnosticsOverlay
    result: CheckResult | None = None
    fix_buttons: list[viser.GuiButtonHandle] = dataclasses.field(default_factory=list)
    colors: MemberColors | None = None  # the mode colours this panel set on the session (None: none)
    overlay_shown: bool = False
    checking_since: float | None = None  # time.monotonic() of the running Check's start
    check_version: int = -1  # the design_version the running Check works on
    lock: threading.RLock = dataclasses.field(default_factory=threading.RLock)


def build(ctx: Context) -> None:
    panel = ctx.diagnostics_panel = _make_controls(ctx.gui, ctx.client.scene)
    _attach(panel, ctx)
    ctx.session.design_listeners.append(lambda: _forget_design(panel, ctx.session))
    ctx.refreshers.append(lambda: _refresh(panel, ctx.session))


def start_check(ctx: Context) -> None:
    """Run a Check of the tab's design now (other panels call this after a change worth checking)."""
    if ctx.diagnostics_panel is not None:
        _start_check(ctx.diagnostics_panel, ctx)


def _make_controls(gui, scene) -> DiagnosticsPanel:
    with gui.add_folder("Diagnostics"):
        handles = dict(
            check=gui.add_button("Check (diagnostics)"),
            progress=gui.add_progress_bar(100.0, visible=False, animated=True),
            counts=gui.add_markdown(""),
            diag=gui.add_markdown(""),
            show_rows=gui.add_checkbox("show unmet and redundant rows in the scene", True,
                                       hint="crimson: rows that cannot be met; violet: rows of redundant "
                                            "combinations; an arrow along each row's axis at its node, in "
                                            "the initial state (hidden while a run is shown)"),
            mode=gui.add_dropdown("self-stress mode", [NO_MODE], initial_value=NO_MODE,
                                  hint="colour the strings by one self-stress (force densities causing no "
                                       "motion)"),
            mode_text=gui.add_markdown(""),
            fix_folder=gui.add_folder("Suggestions (one click applies)"),
        )
    return DiagnosticsPanel(overlay=DiagnosticsOverlay(scene), **handles)


def _attach(panel: DiagnosticsPanel, ctx: Context) -> None:
    session = ctx.session

    @panel.check.on_click
    def _(_) -> None:
        _start_check(panel, ctx)

    @panel.show_rows.on_update
    def _(_) -> None:
        _show_marks(panel, session)

    @panel.mode.on_update
    def _(_) -> None:
        _show_mode(panel, session)


# ---------------------------------------------------------------------------- Check
def _start_check(panel: DiagnosticsPanel, ctx: Context) -> None:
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
    threading.Thread(target=_check_work, args=(panel, ctx), name="tensegrity-check", daemon=True).start()


def _diagnose(session, s: Structure, version: int) -> tuple[str, CheckResult | None]:
    """The Check itself: the text to show and the result (None without objectives or when refused)."""
    with session.lock:
        spec = session.control_spec()
        sc = session.scenario() if spec is not None else None
    if spec is None:
        return "no objectives", None
    d = diagnose(s, spec, initial_nodes=sc.initial_nodes, initial_velocities=sc.initial_velocities,
                 W=sc.external_forces, gravity=sc.gravity, suggest=True, max_candidates=CHECK_CANDIDATES)
    N0 = s.N if sc.initial_nodes is None else np.asarray(sc.initial_nodes, dtype=float)
    marks = row_marks(d, spec, N0)
    return check_text(d), CheckResult(s, version, d, marks, tuple(fixes_of(d, tuple(s.labels))))


def _check_work(panel: DiagnosticsPanel, ctx: Context) -> None:
    """The Check thread: diagnose the design as it was when the Check began; show the result only if the
    design is still that one (else it is dropped, and the listener has emptied the text)."""
    session = ctx.session
    with session.lock:
        version, s = session.design_version, session.structure
    text, result = "no objectives", None
    try:
        text, result = _diagnose(session, s, version)
    except StructureError as exc:
        text = f"refused: {md_text(exc)}"
    except Exception as exc:  # noqa: BLE001 - a failed Check must leave the panel usable
        text = f"check failed: {md_text(str(exc) or type(exc).__name__)}"
    finally:
        with session.lock, panel.lock:
            panel.checking_since = None
            if session.design_version == version and session.structure is s:
                panel.diag.content = text
                _show_result(panel, ctx, result)
            elif panel.diag.content.startswith(CHECKING):
                panel.diag.content = ""
            panel.progress.visible = False
            panel.check.disabled = False


def _show_result(panel: DiagnosticsPanel, ctx: Context, result: CheckResult | None) -> None:
    """Counts, marks, modes and suggestion buttons of ``result`` (None: all emptied); under both locks."""
    panel.result = result
    panel.counts.content = "" if result is None else counts_text(result.diagnostics)
    _show_marks(panel, ctx.session)
    panel.mode.options = mode_options(None if result is None else result.diagnostics)
    panel.mode.value = NO_MODE
    _show_mode(panel, ctx.session)
    _show_fixes(panel, ctx, () if result is None else result.fixes)


def _forget_design(panel: DiagnosticsPanel, session) -> None:
    """A design listener (under the session's lock): the Check belonged to the old design or objectives."""
    with panel.lock:
        panel.diag.content = ""
        panel.result = None
        panel.counts.content = ""
        _show_marks(panel, session)
        panel.mode.options = [NO_MODE]
        panel.mode.value = NO_MODE
        _show_mode(panel, session)
        _remove_fix_buttons(panel)


# ---------------------------------------------------------------------------- the scene: marks and modes
def _current(panel: DiagnosticsPanel, session) -> CheckResult | None:
    """The Check's result if it belongs to the design shown, else None."""
    r = panel.result
    return r if r is not None and r.structure is session.structure and r.version == session.design_version \
        else None


def _show_marks(panel: DiagnosticsPanel, session) -> None:
    """Mark the rows of the current result in the scene (or take the marks away)."""
    with panel.lock:
        r = _current(panel, session)
        if r is not None and panel.show_rows.value and session.live is None:
            panel.overlay.show(r.structure, r.marks)
            panel.overlay_shown = True
        else:
            panel.overlay.clear()
            panel.overlay_shown = False


def _show_mode(panel: DiagnosticsPanel, session) -> None:
    """Colour the strings by the chosen self-stress mode, or give the colours back (only those it set)."""
    with session.lock, panel.lock:
        r = _current(panel, session)
        options = mode_options(None if r is None else r.diagnostics)
        k = options.index(panel.mode.value) - 1 if panel.mode.value in options else -1
        if r is None or k < 0:
            panel.mode_text.content = ""
            session.release_member_colors(panel.colors)
            panel.colors = None
            return
        v = r.diagnostics.self_stresses[k]
        panel.colors = stress_member_colors(r.structure, v)
        panel.mode_text.content = mode_text(v)
        session.set_member_colors(panel.colors)


# ---------------------------------------------------------------------------- suggestions, one click each
def _show_fixes(panel: DiagnosticsPanel, ctx: Context, fixes) -> None:
    _remove_fix_buttons(panel)
    version = panel.result.version if panel.result is not None else -1
    with panel.fix_folder:
        for fix in fixes:
            button = ctx.gui.add_button(fix.label)
            _bind_fix(panel, ctx, button, fix, version)
            panel.fix_buttons.append(button)


def _remove_fix_buttons(panel: DiagnosticsPanel) -> None:
    for b in panel.fix_buttons:
        b.remove()
    panel.fix_buttons = []


def _bind_fix(panel: DiagnosticsPanel, ctx: Context, button, fix: Fix, version: int) -> None:
    @button.on_click
    def _(_) -> None:
        if _apply_fix(ctx.session, fix, version):
            _start_check(panel, ctx)


def _apply_fix(session, fix: Fix, version: int) -> bool:
    """Make the suggested edit (one undoable step); refused when the design changed since the Check (the
    check and the edit under one hold of the session's lock, so no change slips between them)."""
    with session.lock:
        if version != session.design_version:
            session.notify(fix.label, "the design changed since the Check: run Check again", True)
            return False
        if fix.string is not None:
            a, b = fix.string
            return session.edit(lambda s: with_string(s, a, b), fix.label)
        points = np.array([p for _, p in fix.anchors], dtype=float)
        return session.add_nodes(points, pinned=True, string_from=[a for a, _ in fix.anchors], what=fix.label)


def _refresh(panel: DiagnosticsPanel, session) -> None:
    """Read-outs: how long the running Check has taken; the marks hidden while a run is shown (they mark
    the initial state)."""
    with panel.lock:
        since = panel.checking_since
        if since is not None and panel.check_version == session.design_version:
            panel.diag.content = f"{CHECKING} ... {time.monotonic() - since:.1f} s"
        want = _current(panel, session) is not None and bool(panel.show_rows.value) and session.live is None
    if want != panel.overlay_shown:
        _show_marks(panel, session)
