"""Clearance panel: how close the members come (thesis Sec. 5.1, 5.2.2) and the controller's collision
avoidance.

- Settings, the scenario's ``clearance`` section (:class:`structures.collisions.ClearanceSettings`): the
  margin (pairs closer than it are "close": drawn red, listed), the strings' capsule radius, the ground
  plane, whether the design's own crossings (planar layers) are exempt, and which pairs they are.
- The least clearance of the frame shown ("least 12.3 mm: b3-s7"), of the run so far (as ``tensegrity
  simulate`` prints it) and the run's contact events with their time spans ("t = 1.20-1.31 s  b3-s7  deepest
  2.1 mm, contact from 1.24 s": an event opens at the margin), measured sample by sample as the run grows
  (:meth:`studio.session.Session.contact_events`, from the refresher, never in a GUI callback); Go jumps
  the timeline to the chosen event's deepest sample.
- Avoidance (the scenario's ``control.avoidance``: d_min, margin, rate), written into the control section
  exactly as a file holds it, undoable, with a warning when a pair starts closer than d_min; and, when the
  run recorded the avoidance arrays, which pairs the barrier rows constrained over which time spans (the
  binding ones first), and the steps where clearance won over the objectives.

Inputs are in mm (the scenario holds m); every label a person reads is 1-based (b1.., s1..).
"""

from __future__ import annotations

import dataclasses
import threading
from typing import Any

import numpy as np
import viser

from structures.avoidance import AVOIDANCE_DEFAULTS
from structures.collisions import DESIGN_CROSSINGS, Clearance, clearance, member_label, member_pairs
from structures.model import StructureError

from ..contacts import ContactEvent, event_text, least_text, run_least_text
from ..text import md_text
from . import Context

EVENTS_SHOWN = 20  # events listed in the text (the dropdown offers EVENTS_OFFERED)
EVENTS_OFFERED = 100
SPANS_SHOWN = 12  # avoidance spans listed
CROSSINGS_NAMED = 6  # design crossings named in the settings' note
NO_EVENT = "(no contact yet)"
MM = 1e-3  # m per mm


# ============================================================================ pure parts
def settings_text(crossings: list[str], counted: bool, most: int = CROSSINGS_NAMED) -> str:
    """The design's own crossings (pairs crossing in the reference shape, labels like "s1-s2"), named (at
    most ``most``), and whether they are exempt (never measured, never drawn red) or counted."""
    n = len(crossings)
    what = "pair crosses" if n == 1 else "pairs cross"
    head = f"design crossings: {n} {what} in the reference shape (planar layers)"
    if not n:
        return head
    names = ", ".join(crossings[:most]) + (f" and {n - most} more" if n > most else "")
    how = "counted (measured like any other pair)" if counted else "exempt: not measured, never drawn red"
    return f"{head}: {names} — {how}"


def crossing_labels(structure) -> list[str]:
    """The pairs of ``structure``'s members that cross in its reference shape (what "exempt" leaves out),
    1-based labels ("b1-b2"), whatever the panel's setting."""
    pairs = member_pairs(structure, 0.0, "exempt")
    return [f"{pairs.label(int(i))}-{pairs.label(int(j))}" for i, j in pairs.exempt_pairs()]


def events_text(events: list[ContactEvent], dropped: int = 0, most: int = EVENTS_SHOWN,
                finished: bool = False) -> str:
    """The contact events as the panel lists them (markdown, one a line), at most ``most``; with none,
    "none so far" while the run computes and "none in the run" once ``finished``."""
    if not events:
        return "contact events: none in the run" if finished else "contact events: none so far"
    lines = [md_text(event_text(e)) for e in events[:most]]
    if len(events) > most:
        lines.append(f"... {len(events) - most} more")
    if dropped:
        lines.append("... and more contacts than the list keeps")
    return f"contact events: {len(events)}  \n" + "  \n".join(lines)


def event_options(events: list[ContactEvent], most: int = EVENTS_OFFERED) -> list[str]:
    """The dropdown's entries: "1. t = ..." per event (1-based), or :data:`NO_EVENT`."""
    return [f"{k + 1}. {event_text(e)}" for k, e in enumerate(events[:most])] or [NO_EVENT]


def chosen_number(option: str) -> int | None:
    """The 0-based index of the event a dropdown entry names ("3. t = ..." -> 2), or None."""
    head = str(option).split(".", 1)[0]
    return int(head) - 1 if head.isdigit() and int(head) > 0 else None


def chosen_event(events: list[ContactEvent], option: str) -> ContactEvent | None:
    """The event a dropdown entry names (its 1-based number), or None."""
    k = chosen_number(option)
    return events[k] if k is not None and k < len(events) else None


@dataclasses.dataclass(frozen=True)
class Span:
    """Consecutive samples ``first``..``last`` (0-based), times ``t0``..``t1`` (s), of one pair (or of the
    yielded steps: ``pair`` None), ``binding`` of them with the row binding."""

    pair: tuple[int, int] | None
    first: int
    last: int
    t0: float
    t1: float
    binding: int = 0


def _runs(frames: np.ndarray) -> list[tuple[int, int]]:
    """Runs of consecutive integers in sorted unique ``frames``: (first, last) each."""
    if not len(frames):
        return []
    cut = np.flatnonzero(np.diff(frames) > 1)
    starts = np.concatenate([[0], cut + 1])
    ends = np.concatenate([cut, [len(frames) - 1]])
    return [(int(frames[a]), int(frames[b])) for a, b in zip(starts, ends)]


def avoidance_spans(e: dict[str, np.ndarray], t: np.ndarray) -> tuple[list[Span], list[Span]]:
    """From a run's avoidance arrays (``avoidance_frame`` (h,), ``avoidance_pair`` (h, 2), ``avoidance_bound``
    (h,), ``avoidance_yielded`` (T,)) and sample times t (T,) s: the spans each pair had a barrier row
    (earliest first) and the spans the objectives were given up so that clearance holds."""
    frame = np.asarray(e["avoidance_frame"], dtype=np.int64)
    pair = np.asarray(e["avoidance_pair"], dtype=np.int64).reshape(-1, 2)
    bound = np.asarray(e["avoidance_bound"], dtype=bool)
    ok = (frame >= 0) & (frame < len(t))
    frame, pair, bound = frame[ok], pair[ok], bound[ok]
    spans: list[Span] = []
    for p in np.unique(pair, axis=0):
        rows = (pair == p).all(axis=1)
        binding = set(frame[rows & bound].tolist())
        for a, b in _runs(np.unique(frame[rows])):
            n_bind = sum(1 for f in binding if a <= f <= b)
            spans.append(Span((int(p[0]), int(p[1])), a, b, float(t[a]), float(t[b]), n_bind))
    spans.sort(key=lambda s: (s.t0, s.pair))
    return spans, flag_spans(e.get("avoidance_yielded"), t)


def flag_spans(flags: np.ndarray | None, t: np.ndarray) -> list[Span]:
    """The spans of samples whose flag (T,) is set (e.g. ``avoidance_yielded``); none for None."""
    on = np.flatnonzero(np.asarray([] if flags is None else flags, dtype=bool)[:len(t)])
    return [Span(None, a, b, float(t[a]), float(t[b])) for a, b in _runs(on)]


def _span_time(s: Span) -> str:
    return f"{s.t0:.2f} s" if s.first == s.last else f"{s.t0:.2f}-{s.t1:.2f} s"


def avoidance_text(e: dict[str, np.ndarray] | None, t: np.ndarray, n_bars: int, most: int = SPANS_SHOWN) -> str:
    """What the controller's barrier rows did in the run (markdown): samples with rows, binding, yielded
    ("clearance won"), then the pairs' spans and the yielded spans; why there is nothing when the run has
    no avoidance record."""
    if not e or "avoidance_rows" not in e:
        return "avoidance in the run: not recorded (avoidance off, or a run from before it was on)"
    spans, yielded = avoidance_spans(e, t)
    rows = np.asarray(e["avoidance_rows"])
    head = (f"avoidance in the run: barrier rows in {int((rows > 0).sum())} of {len(rows)} samples, binding in "
            f"{int((np.asarray(e['avoidance_binding']) > 0).sum())}, clearance won over the objectives in "
            f"{int(np.count_nonzero(e['avoidance_yielded']))}")
    shown = sorted(spans, key=lambda s: (s.binding == 0, s.t0))[:most]  # the binding ones first: they acted
    lines = [f"t = {_span_time(s)}  {member_label(s.pair[0], n_bars)}-{member_label(s.pair[1], n_bars)}  "
             f"constrained (binding in {s.binding})" for s in shown]
    if len(spans) > most:
        lines.append(f"... {len(spans) - most} more constrained spans")
    lines += [f"t = {_span_time(s)}  yielded: objectives given up so that clearance holds" for s in yielded[:most]]
    lost = flag_spans(e.get("avoidance_lost"), t)  # recorded by the controller when even clearance fails
    if lost:
        count = sum(s.last - s.first + 1 for s in lost)
        lines.append(f"clearance could not be kept within the tension bounds in {count} samples:")
        lines += [f"t = {_span_time(s)}  lost" for s in lost[:most]]
    return "  \n".join([head] + [md_text(x) for x in lines])


# ============================================================================ the panel
@dataclasses.dataclass
class ClearancePanel:
    """The panel's handles and what it follows."""

    margin: viser.GuiNumberHandle
    string_radius: viser.GuiNumberHandle
    ground_on: viser.GuiCheckboxHandle
    ground: viser.GuiNumberHandle
    crossings: viser.GuiDropdownHandle
    exempt: viser.GuiMarkdownHandle
    draw_red: viser.GuiCheckboxHandle
    least: viser.GuiMarkdownHandle
    run_least: viser.GuiMarkdownHandle
    events: viser.GuiMarkdownHandle
    event: viser.GuiDropdownHandle
    go: viser.GuiButtonHandle
    avoid_on: viser.GuiCheckboxHandle
    d_min: viser.GuiNumberHandle
    avoid_margin: viser.GuiNumberHandle
    rate: viser.GuiNumberHandle
    apply_avoid: viser.GuiButtonHandle
    avoid_record: viser.GuiMarkdownHandle
    following: bool = False  # the panel is showing the session's settings: updates are not the user's
    shown_events: list[ContactEvent] = dataclasses.field(default_factory=list)
    events_key: tuple[Any, ...] | None = None  # (events, dropped, finished) the list was written for
    record_key: tuple[Any, bool] | None = None  # (run, computing) the avoidance text was made for
    lock: threading.RLock = dataclasses.field(default_factory=threading.RLock)


def build(ctx: Context) -> ClearancePanel:
    """Build the Clearance folder in the tab's GUI; returns its handles (tests read them)."""
    panel = _make_controls(ctx.gui)
    _attach_settings(panel, ctx)
    _attach_events(panel, ctx)
    _attach_avoidance(panel, ctx)
    ctx.session.design_listeners.append(lambda: _follow(panel, ctx.session))
    ctx.refreshers.append(lambda: _refresh(panel, ctx.session))
    _follow(panel, ctx.session)
    return panel


def _make_controls(gui) -> ClearancePanel:
    with gui.add_folder("Clearance", expand_by_default=False):
        h: dict[str, Any] = dict(
            margin=gui.add_number("margin (mm)", 0.0, min=0.0, step=0.5,
                                  hint="pairs closer than this are close: drawn red and listed (0: contact)"),
            string_radius=gui.add_number("string radius (mm)", 0.0, min=0.0, step=0.1,
                                         hint="strings as capsules of this radius; bars use their own radius"),
            ground_on=gui.add_checkbox("ground plane", False),
            ground=gui.add_number("ground height z (m)", 0.0, step=0.01),
            crossings=gui.add_dropdown("design crossings", list(DESIGN_CROSSINGS), initial_value=DESIGN_CROSSINGS[0],
                                       hint="exempt: pairs that cross in the reference shape (planar layers) are "
                                            "not measured; count: measured like any other"),
            exempt=gui.add_markdown(""),
            draw_red=gui.add_checkbox("draw close pairs red", True),
            least=gui.add_markdown(""),
            run_least=gui.add_markdown(""),
            events=gui.add_markdown(""),
            event=gui.add_dropdown("contact event", [NO_EVENT], initial_value=NO_EVENT),
            go=gui.add_button("Go to event"),
        )
        gui.add_markdown("**Avoidance** (control.avoidance: barrier rows keep pairs at least d_min apart)")
        h.update(
            avoid_on=gui.add_checkbox("avoid collisions", False),
            d_min=gui.add_number("d_min (mm)", AVOIDANCE_DEFAULTS["d_min"] / MM, min=0.0, step=1.0),
            avoid_margin=gui.add_number("avoidance margin (mm)", AVOIDANCE_DEFAULTS["margin"] / MM, min=0.0,
                                        step=1.0, hint="pairs closer than d_min + this get a barrier row"),
            rate=gui.add_number("rate (1/s)", AVOIDANCE_DEFAULTS["rate"], min=0.0, step=1.0,
                                hint="the barrier's rate a: h'' + 2 a h' + a^2 h >= 0"),
            apply_avoid=gui.add_button("Apply avoidance"),
            avoid_record=gui.add_markdown(""),
        )
    return ClearancePanel(**h)


# ---------------------------------------------------------------------------- settings
def _attach_settings(panel: ClearancePanel, ctx: Context) -> None:
    session = ctx.session

    def apply(_) -> None:
        if panel.following:
            return
        ok = session.set_clearance(margin=float(panel.margin.value) * MM,
                                   string_radius=float(panel.string_radius.value) * MM,
                                   ground=float(panel.ground.value) if panel.ground_on.value else None,
                                   design_crossings=str(panel.crossings.value))
        if not ok:
            _follow(panel, session)

    for h in (panel.margin, panel.string_radius, panel.ground_on, panel.ground, panel.crossings):
        h.on_update(apply)

    @panel.draw_red.on_update
    def _(_) -> None:
        session.show_contacts(bool(panel.draw_red.value))


def _follow(panel: ClearancePanel, session) -> None:
    """Show the session's clearance and avoidance settings (after any change: this panel's, an undo, a file)."""
    with session.lock:
        st, avoid, structure = session.clearance_settings, session.avoidance(), session.structure
    with panel.lock:
        panel.following = True  # viser calls on_update for the server's own sets too
        try:
            panel.margin.value = round(st.margin / MM, 6)
            panel.string_radius.value = round(st.string_radius / MM, 6)
            panel.ground_on.value = st.ground is not None
            panel.ground.visible = st.ground is not None  # a height shown with no plane read as a plane at 0
            if st.ground is not None:
                panel.ground.value = st.ground
            panel.crossings.value = st.design_crossings
            panel.avoid_on.value = avoid is not None
            for handle, key, scale in ((panel.d_min, "d_min", MM), (panel.avoid_margin, "margin", MM),
                                       (panel.rate, "rate", 1.0)):
                value = (avoid or {}).get(key, AVOIDANCE_DEFAULTS[key])
                handle.value = round(float(value) / scale, 6)
        finally:
            panel.following = False
        panel.exempt.content = settings_text(crossing_labels(structure), st.design_crossings == "count")


# ---------------------------------------------------------------------------- events
def _attach_events(panel: ClearancePanel, ctx: Context) -> None:
    session = ctx.session

    @panel.go.on_click
    def _(_) -> None:
        e = chosen_event(panel.shown_events, panel.event.value)
        if e is None:
            session.notify("contact event", "no event chosen (the list fills as the run computes)", True)
            return
        session.pause()
        session.seek(e.t_least)  # the deepest sample of the event: the frame that shows it red
        session.on_change()


def _refresh(panel: ClearancePanel, session) -> None:
    """Read-outs: the frame's least clearance, the events so far (measured incrementally here, off the GUI
    callbacks), the avoidance record."""
    events = session.contact_events()
    log, fc = session.contact_log, session.frame_clearance
    live = session.live
    finished = live is not None and not session.computing and log.measured >= len(live.t)
    panel.least.content = md_text(least_text(None if fc is None else fc[1]))
    panel.run_least.content = md_text(run_least_text(log.least, finished))
    with panel.lock:
        key = (events, log.dropped, finished)
        if key != panel.events_key:  # the first refresh writes it too (the list is never blank)
            panel.events_key = key
            panel.shown_events = events
            panel.events.content = events_text(events, log.dropped, finished=finished)
            options = event_options(events)
            if list(panel.event.options) != options:
                k = chosen_number(panel.event.value)  # an open event's entry changes as it grows: keep its number
                panel.event.options = options
                panel.event.value = options[k] if k is not None and k < len(options) else options[0]
    _refresh_record(panel, session)


def _refresh_record(panel: ClearancePanel, session) -> None:
    """The avoidance text of the run shown, read once it has finished computing (a run's whole record,
    :meth:`structures.simulate.LiveRun.arrays`, costs ~0.15 ms a sample: not every refresh of a growing run)."""
    live, computing = session.live, session.computing
    key = (live, computing)
    if key == panel.record_key:
        return
    panel.record_key = key
    if live is None or live.ctrl is None or session.avoidance() is None:
        panel.avoid_record.content = "" if live is None else avoidance_text(None, np.zeros(0), 0)
    elif computing:
        panel.avoid_record.content = "avoidance in the run: listed when the run has finished computing"
    else:
        arrays = live.arrays()
        record = {k: v for k, v in arrays.items() if k.startswith("avoidance_")}
        panel.avoid_record.content = avoidance_text(record, arrays["t"], live.dyn.structure.beta)


# ---------------------------------------------------------------------------- avoidance
def start_warning(d_min: float, start: Clearance | None) -> str | None:
    """Why avoidance with ``d_min`` (m) may not hold from the first step: a pair of the start shape's
    clearance ``start`` is already closer than d_min (its barrier row then pushes the pair apart at once,
    which the structure may not allow: the run's record shows "lost" samples); None when none is."""
    if start is None or not np.isfinite(start.minimum) or start.minimum >= d_min:
        return None
    return (f"d_min {d_min / MM:.3g} mm, but {start.labels[0]}-{start.labels[1]} start {start.minimum / MM:.1f} mm "
            f"apart: the barrier pushes such pairs apart from the first step, which the structure may not allow")


def _start_clearance(session) -> Clearance | None:
    """The clearance of the shape the run starts from (the scenario's initial nodes, else the reference
    shape) under the session's settings; None when it cannot be measured."""
    with session.lock:
        s, settings = session.structure, session.clearance_settings
        N0 = session.run_settings.get("initial_nodes")
        pairs = session.member_pairs()
    try:
        return clearance(s, s.N if N0 is None else N0, pairs=pairs, ground=settings.ground)
    except StructureError:
        return None


def avoidance_values(d_min_mm: float, margin_mm: float, rate: float) -> dict[str, float]:
    """The ``control.avoidance`` section from the panel's fields (mm, mm, 1/s -> m, m, 1/s)."""
    return {"d_min": float(d_min_mm) * MM, "margin": float(margin_mm) * MM, "rate": float(rate)}


def _attach_avoidance(panel: ClearancePanel, ctx: Context) -> None:
    session = ctx.session

    def apply(on: bool) -> None:
        """Avoidance on with the fields' values (the box follows: a design listener), or off."""
        if panel.following:
            return
        values = avoidance_values(panel.d_min.value, panel.avoid_margin.value, panel.rate.value)
        if not session.set_avoidance(values if on else None):
            _follow(panel, session)
            return
        why = start_warning(values["d_min"], _start_clearance(session)) if on else None
        if why is not None:
            session.notify("avoidance", why, False)

    panel.avoid_on.on_update(lambda _: apply(bool(panel.avoid_on.value)))
    panel.apply_avoid.on_click(lambda _: apply(True))  # Apply with the box unticked turns avoidance on
