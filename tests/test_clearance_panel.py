"""Clearance and avoidance in the studio without a browser: the scenario's clearance section and
control.avoidance kept by the Session (saved, loaded, undone, refused with the field named), the contact
events of a run in which a bar swings through a string (against an independent distance), drawn red at
the frames they happen, the panel's read-outs (1-based labels) and its widgets writing the session.
(tests/browser/test_clearance_browser.py drives the same through real Chromium.)"""

from __future__ import annotations

import html
import json
import types
from pathlib import Path

import numpy as np
import pytest

from structures import formats, presets
from structures.collisions import GROUND, ClearanceSettings
from structures.model import Structure
from studio.contacts import ContactEvent, ContactLog, event_text, least_text
from studio.panels import Context
from studio.panels import clearance as panel
from studio.panels.simulate import contact_timeline_marks
from studio.scene import CONTACT, viser_rgb
from studio.session import Session, arm_control, read_autosaves, run_settings_of
from tests.browser.conftest import wait_until  # polls a condition; its timeout only bounds a hang
from tests.conftest import recording_session
from tests.test_collisions import reference_distance

BAR_RADIUS = 0.02  # m
G = np.array([0.0, 0.0, -9.81])


def swing() -> Structure:
    """Bar b1 pinned at n1 (origin), free end n2 starting at (1, 0, 0), and string s1 between pinned n3
    (0.5, -0.5, -0.5) and n4 (0.5, 0.5, -0.5): under gravity the bar swings down in the plane y = 0 and
    passes through the string (its line crosses (0.5, 0, -0.5), 0.71 m from the pivot)."""
    N = np.array([[0, 0, 0], [1, 0, 0], [0.5, -0.5, -0.5], [0.5, 0.5, -0.5]], float).T
    return Structure.build(N, [[0, 1]], [[2, 3]], pinned=[0, 2, 3], bar_radius=BAR_RADIUS, bar_mass=1.0)


@pytest.fixture
def swinging(server, tmp_path):
    sess = recording_session(server, tmp_path, swing(), None,
                             {"duration": 0.6, "dt": 0.005, "closed_loop": False, "gravity": G})
    yield sess
    sess.close()


@pytest.fixture
def arm(server, tmp_path):
    sess = recording_session(server, tmp_path, presets.build("t2d1-arm"), arm_control(),
                             {"duration": 1.0, "dt": 0.01, "closed_loop": True})
    yield sess
    sess.close()


def _run(sess: Session) -> None:
    assert sess.start()
    wait_until(lambda: not sess.computing, what="the run to finish")
    assert sess.sim_status == "done"


def _independent_clearance(sess: Session) -> np.ndarray:
    """(T,) b1-s1 clearance of every sample, m: the independent segment distance less the bar's radius."""
    N = np.array(sess.live.N_samples)
    b, s = sess.structure.bars[0], sess.structure.strings[0]
    return reference_distance(N[:, :, b[0]], N[:, :, b[1]], N[:, :, s[0]], N[:, :, s[1]]) - BAR_RADIUS


# ---------------------------------------------------------------------------- settings in the scenario
def test_clearance_settings_round_trip_through_save_load_undo_and_autosave(swinging, tmp_path):
    want = ClearanceSettings(string_radius=0.003, margin=0.012, ground=-0.8, design_crossings="count")
    assert swinging.set_clearance(string_radius=0.003, margin=0.012, ground=-0.8, design_crossings="count")
    d = swinging.scenario_dict()
    assert d["clearance"] == {"string_radius": 0.003, "margin": 0.012, "ground": -0.8, "design_crossings": "count"}
    path = tmp_path / "saved.json"
    path.write_text(json.dumps(d))
    loaded = formats.load_any(path)  # what tensegrity simulate reads
    assert loaded.clearance == want
    assert run_settings_of(loaded)["clearance"] == want  # what a tab keeps of a loaded file
    (restored,) = read_autosaves(tmp_path)  # the tab's autosave holds the section too
    assert restored.design[2]["clearance"] == want
    assert swinging.undo() and swinging.clearance_settings == ClearanceSettings()
    assert "clearance" not in swinging.scenario_dict()  # the default is not written
    assert swinging.redo() and swinging.clearance_settings == want


@pytest.mark.parametrize("fields, named", [
    ({"margin": -0.001}, "clearance.margin: -0.001 must be a finite number >= 0"),
    ({"string_radius": float("nan")}, "clearance.string_radius: nan must be a finite number >= 0"),
    ({"ground": float("inf")}, "clearance.ground: inf must be a finite number"),
    ({"design_crossings": "layers"}, "clearance.design_crossings: unknown 'layers'"),
    ({"margins": 1.0}, "clearance: unknown field 'margins' (expected one of string_radius, margin, ground, "
                       "design_crossings)"),
])
def test_bad_clearance_settings_are_refused_naming_the_field(swinging, fields, named):
    before = len(swinging.history)
    assert swinging.set_clearance(**fields) is False
    title, body, error = swinging.messages[-1]
    assert error and title == "clearance: refused" and named in body and "\n" not in body
    assert swinging.clearance_settings == ClearanceSettings() and len(swinging.history) == before


def test_avoidance_options_are_the_saved_scenarios_control_avoidance(arm, tmp_path):
    values = panel.avoidance_values(20.0, 40.0, 15.0)  # mm, mm, 1/s
    assert values == {"d_min": 0.02, "margin": 0.04, "rate": 15.0}
    assert arm.set_avoidance(values)
    d = arm.scenario_dict()
    assert d["control"]["avoidance"] == {"d_min": 0.02, "margin": 0.04, "rate": 15.0}
    assert d["control"]["objectives"] == arm_control()["objectives"]  # the objectives stay as they were
    path = tmp_path / "avoid.json"
    path.write_text(json.dumps(d))
    spec = formats.load_any(path).control_spec  # the CLI's parse of the saved file
    assert (spec.avoidance.d_min, spec.avoidance.margin, spec.avoidance.rate) == (0.02, 0.04, 15.0)
    assert arm.undo() and "avoidance" not in arm.control
    assert arm.redo() and arm.avoidance() == values
    assert arm.set_avoidance(None) and "avoidance" not in arm.scenario_dict()["control"]


@pytest.mark.parametrize("values, named", [
    ({"d_min": -0.01}, "control.avoidance.d_min: -0.01 must be a finite number >= 0"),
    ({"rate": 0.0}, "control.avoidance.rate: 0.0 must be a finite number > 0"),
    ({"d_min": 0.01, "radius": 1.0}, "radius"),
])
def test_bad_avoidance_options_are_refused_naming_the_field(arm, values, named):
    control = arm.control
    assert arm.set_avoidance(values) is False
    title, body, error = arm.messages[-1]
    assert error and "refused" in title and named in body and "\n" not in body
    assert arm.control == control and "avoidance" not in arm.control


def test_avoidance_without_objectives_is_refused(swinging):
    assert swinging.set_avoidance({"d_min": 0.01}) is False
    assert "add an objective first" in swinging.messages[-1][1] and swinging.control is None


# ---------------------------------------------------------------------------- a run's contact events
def test_a_bar_swung_through_a_string_is_one_contact_event_at_the_right_samples(swinging):
    assert swinging.set_clearance(margin=0.01)
    _run(swinging)
    c = _independent_clearance(swinging)
    close = np.flatnonzero(c < 0.01)
    assert len(close) >= 2 and (np.diff(close) == 1).all()  # one pass: consecutive samples
    (e,) = swinging.contact_events()
    assert e.labels == ("b1", "s1") and e.pair == (0, 1)
    assert (e.first, e.last) == (close[0], close[-1])
    t = np.array(swinging.live.t)
    assert e.t0 == t[close[0]] and e.t1 == t[close[-1]]
    assert e.least == pytest.approx(c.min(), abs=1e-9) and e.t_least == t[np.argmin(c)]
    assert e.least < 0  # the bar's capsule overlaps the string: penetration
    assert event_text(e) == (f"t = {e.t0:.2f}-{e.t1:.2f} s  b1-s1  deepest {-c.min() * 1e3:.1f} mm")
    assert contact_timeline_marks([e]) == ((round(e.t0, 2), "b1-s1"),)


def test_contact_frames_are_drawn_red_and_others_keep_their_colours(swinging):
    _run(swinging)
    (e,) = swinging.contact_events()
    red = viser_rgb(CONTACT[None])[0]
    swinging.pause()
    swinging.seek(e.t_least)
    assert swinging.frame_clearance[0] == e.first + int(np.argmin(
        _independent_clearance(swinging)[e.first:e.last + 1]))
    assert (swinging.view.strings.colors[0] == red).all()
    assert (swinging.view.bars.batched_colors[0] == red).all()
    seg = swinging._contact_overlay.handle
    assert seg is not None and seg.visible and len(seg.points) == 1  # b1-s1's closest points
    assert least_text(swinging.frame_clearance[1]).endswith(": b1-s1")
    swinging.seek(0.0)  # the bar horizontal, 0.5 m above the string
    assert not (swinging.view.strings.colors[0] == red).all()
    assert not (swinging.view.bars.batched_colors[0] == red).all()
    assert not seg.visible
    assert least_text(swinging.frame_clearance[1]).startswith("least ")
    swinging.seek(e.t_least)
    swinging.show_contacts(False)  # the panel's "draw close pairs red" off: redrawn at once
    assert not (swinging.view.strings.colors[0] == red).all() and swinging.frame_clearance is None


def _falling_bars():
    """Bar b1 along x at height 0, bar b2 along y over its middle falling through it: heights 1.03 ..
    -0.97 m in steps of 0.1 m (radius 0.05 each: clearance |z| - 0.1)."""
    def nodes(z):
        return np.array([[0, 0, 0], [1, 0, 0], [0.5, -0.5, z], [0.5, 0.5, z]], float).T
    s = Structure.build(nodes(1.0), [[0, 1], [2, 3]], [], bar_radius=[0.05, 0.05])
    return s, [nodes(z) for z in 1.03 - 0.1 * np.arange(21)]


def test_the_log_grows_incrementally_and_starts_over_when_the_settings_change():
    s, frames = _falling_bars()
    live = types.SimpleNamespace(dyn=types.SimpleNamespace(structure=s), t=[], N_samples=[])
    log, settings = ContactLog(), ClearanceSettings(margin=0.05)
    pairs = settings.pairs(s)
    for k in range(11):  # up to z = 0.03: the pair became close at z = 0.13 (sample 9)
        live.N_samples.append(frames[k])
        live.t.append(0.01 * k)
    (e,) = log.update(live, s, pairs, settings)
    assert (e.first, e.last, log.measured) == (9, 10, 11)
    for k in range(11, 21):
        live.N_samples.append(frames[k])
        live.t.append(0.01 * k)
    (e,) = log.update(live, s, pairs, settings, most=3)  # three more samples only
    assert log.measured == 14 and (e.first, e.last) == (9, 11)  # z = -0.07 still close, -0.17 not
    assert e.least == pytest.approx(0.03 - 0.1, abs=1e-12) and e.t_least == pytest.approx(0.10)
    (e,) = log.update(live, s, pairs, ClearanceSettings(margin=0.0))  # contact only: measured afresh
    assert (e.first, e.last, log.measured) == (10, 11, 21)
    ground = ClearanceSettings(margin=0.0, ground=-0.5)
    events = log.update(live, s, pairs, ground)
    assert [x.labels for x in events] == [("b1", "b2"), ("b2", "ground")]
    assert events[1].pair == (1, GROUND) and events[1].first == 15  # z = -0.47: its capsule 0.02 below


# ---------------------------------------------------------------------------- the panel's read-outs
def _event(first, last, least, labels=("b3", "s7")):
    return ContactEvent((2, 12), labels, first, last, first * 0.01, last * 0.01, least, first * 0.01)


def test_the_list_and_the_dropdown_name_events_1_based():
    events = [_event(120, 131, -0.0021), _event(200, 200, 0.003, ("s2", "ground"))]
    assert event_text(events[0]) == "t = 1.20-1.31 s  b3-s7  deepest 2.1 mm"
    assert event_text(events[1]) == "t = 2.00 s  s2-ground  closest 3.0 mm"
    assert panel.event_options(events) == ["1. t = 1.20-1.31 s  b3-s7  deepest 2.1 mm",
                                           "2. t = 2.00 s  s2-ground  closest 3.0 mm"]
    assert panel.chosen_event(events, "2. t = 2.00 s  s2-ground  closest 3.0 mm") is events[1]
    assert panel.chosen_event(events, panel.NO_EVENT) is None and panel.chosen_event(events, "9. x") is None
    assert panel.chosen_number("2. t = 2.00-2.05 s  s2-ground") == 1  # the entry of an event that grew
    text = html.unescape(panel.events_text(events * 15, most=20))
    assert text.startswith("contact events: 30") and "... 10 more" in text
    assert panel.events_text([]) == "contact events: none so far"


def test_avoidance_spans_name_the_pairs_and_the_yielded_steps():
    t = 0.1 * np.arange(10)
    e = {"avoidance_rows": np.array([0, 1, 1, 2, 1, 0, 0, 1, 1, 0], np.int32),
         "avoidance_binding": np.array([0, 0, 1, 1, 0, 0, 0, 0, 1, 0], np.int32),
         "avoidance_yielded": np.array([0, 0, 0, 1, 1, 0, 0, 0, 1, 0], bool),
         # b3-s7 at samples 1-4 and 7-8; s2-ground at sample 3
         "avoidance_frame": np.array([1, 2, 3, 3, 4, 7, 8]),
         "avoidance_pair": np.array([[2, 12], [2, 12], [2, 12], [11, GROUND], [2, 12], [2, 12], [2, 12]]),
         "avoidance_h": np.full(7, 0.001), "avoidance_bound": np.array([0, 1, 1, 0, 0, 0, 1], bool),
         "avoidance_lost": np.array([0, 0, 0, 0, 0, 0, 0, 0, 1, 1], bool)}
    spans, yielded = panel.avoidance_spans(e, t)
    assert [(s.pair, s.first, s.last, s.binding) for s in spans] == [
        ((2, 12), 1, 4, 2), ((11, GROUND), 3, 3, 0), ((2, 12), 7, 8, 1)]
    assert [(s.first, s.last) for s in yielded] == [(3, 4), (8, 8)]
    text = html.unescape(panel.avoidance_text(e, t, n_bars=10))  # markdown-escaped for the panel
    assert "barrier rows in 6 of 10 samples, binding in 3, clearance won over the objectives in 3" in text
    assert "t = 0.10-0.40 s  b3-s3  constrained (binding in 2)" in text  # member 12 of 10 bars: s3
    assert "t = 0.30 s  s2-ground  constrained (binding in 0)" in text
    assert "t = 0.30-0.40 s  yielded: objectives given up so that clearance holds" in text
    assert "clearance could not be kept within the tension bounds in 2 samples:  \nt = 0.80-0.90 s  lost" in text
    assert panel.avoidance_text(None, t, 10).startswith("avoidance in the run: not recorded")


# ---------------------------------------------------------------------------- the panel's widgets
def test_the_panels_fields_write_the_sessions_scenario_in_metres(server, swinging):
    ctx = Context(session=swinging, client=types.SimpleNamespace(gui=server.gui, scene=server.scene))
    p = panel.build(ctx)
    p.margin.value = 12.5  # mm; viser calls the update callbacks of a server-side set at once
    assert swinging.clearance_settings.margin == pytest.approx(0.0125)
    assert p.ground.visible is False  # no plane: no height to read as one at z = 0
    p.ground_on.value = True
    assert swinging.clearance_settings.ground == 0.0 and p.ground.visible is True
    assert swinging.undo() and swinging.clearance_settings.ground is None
    assert p.ground_on.value is False and p.ground.visible is False  # the panel follows the undo
    p.ground_on.value = True
    p.ground.value = float("inf")  # refused: the fields show the session's settings again
    assert any("clearance.ground: inf" in m[1] for m in swinging.messages)
    assert p.ground.value == 0.0 and swinging.clearance_settings.ground == 0.0
    p.d_min.value, p.avoid_on.value = 30.0, True  # no objectives in this scenario: refused, box unticked
    assert "add an objective first" in swinging.messages[-1][1] and p.avoid_on.value is False
    p.crossings.value = "count"
    assert swinging.clearance_settings.design_crossings == "count"
    assert p.exempt.content == "design crossings: 0 pairs cross in the reference shape (planar layers)"


def test_the_avoidance_box_writes_control_avoidance_in_metres_and_follows_undo(server, arm):
    p = panel.build(Context(session=arm, client=types.SimpleNamespace(gui=server.gui, scene=server.scene)))
    assert p.avoid_on.value is False and p.d_min.value == 10.0  # off; the format's default d_min, in mm
    p.d_min.value, p.avoid_margin.value, p.rate.value = 20.0, 40.0, 15.0
    assert arm.avoidance() is None  # the numbers alone change nothing until the box (or Apply)
    p.avoid_on.value = True
    assert arm.avoidance() == {"d_min": 0.02, "margin": 0.04, "rate": 15.0}
    assert arm.scenario_dict()["control"]["avoidance"] == {"d_min": 0.02, "margin": 0.04, "rate": 15.0}
    assert arm.undo() and arm.avoidance() is None
    assert p.avoid_on.value is False and p.d_min.value == 10.0  # the fields show the session's section again


def test_the_avoidance_record_of_a_finished_run_is_listed(server, arm):
    """A run with avoidance (its record faked: the arrays of the contract) is listed once it has finished;
    while it computes the panel says when it will be."""
    p = panel.build(Context(session=arm, client=types.SimpleNamespace(gui=server.gui, scene=server.scene)))
    assert arm.set_avoidance({"d_min": 0.01})
    record = {"t": 0.1 * np.arange(4), "avoidance_rows": np.array([0, 1, 1, 0], np.int32),
              "avoidance_binding": np.array([0, 1, 0, 0], np.int32), "avoidance_yielded": np.zeros(4, bool),
              "avoidance_frame": np.array([1, 2]), "avoidance_pair": np.array([[0, 40], [0, 40]]),
              "avoidance_h": np.array([0.002, 0.004]), "avoidance_bound": np.array([True, False])}
    fake = types.SimpleNamespace(ctrl=object(), t=list(record["t"]), arrays=lambda: record,
                                 dyn=types.SimpleNamespace(structure=arm.structure), N_samples=[arm.structure.N] * 4)
    with arm.lock:
        arm.live, arm.computing = fake, True
    try:
        panel._refresh_record(p, arm)
        assert p.avoid_record.content == "avoidance in the run: listed when the run has finished computing"
        arm.computing = False
        panel._refresh_record(p, arm)
        text = html.unescape(p.avoid_record.content)
        assert "barrier rows in 2 of 4 samples, binding in 1" in text
        assert "t = 0.10-0.20 s  b1-s5  constrained (binding in 1)" in text  # member 40 of the arm's 36 bars
    finally:
        with arm.lock:
            arm.live = None


def test_a_margin_that_makes_every_pair_close_is_bounded_in_the_log_and_the_drawing(arm):
    """A 100 m margin makes every pair of the arm's members close (thousands a frame): the log follows
    and the overlay draws only the closest MOST_PER_SAMPLE of them, all close members red."""
    from studio.contacts import MOST_PER_SAMPLE

    assert arm.set_clearance(margin=100.0)
    arm.draw()
    k, c = arm.frame_clearance
    assert k == -1 and len(c.close_pairs) > 10 * MOST_PER_SAMPLE  # at rest: the arm's own shape
    assert len(arm._contact_overlay.handle.points) == MOST_PER_SAMPLE
    red = viser_rgb(CONTACT[None])[0]
    assert (arm.view.bars.batched_colors == red).all() and (arm.view.strings.colors == red).all()
    nearest = np.sort(c.close_clearance)[:MOST_PER_SAMPLE]
    live = types.SimpleNamespace(dyn=types.SimpleNamespace(structure=arm.structure), t=[0.0],
                                 N_samples=[arm.structure.N])
    events = ContactLog().update(live, arm.structure, arm.member_pairs(), arm.clearance_settings)
    assert len(events) == MOST_PER_SAMPLE
    np.testing.assert_array_equal(np.sort([e.least for e in events]), nearest)


# ---------------------------------------------------------------------------- walk-through fixes (issue 13)
def _panel(server, sess: Session) -> panel.ClearancePanel:
    return panel.build(Context(session=sess, client=types.SimpleNamespace(gui=server.gui, scene=server.scene)))


def test_the_events_read_out_is_written_before_any_run_and_says_when_a_finished_run_had_none(server, swinging):
    """The list was blank until the first event (its text was written only when the events changed), and a
    finished run without contacts still read "none so far"."""
    p = _panel(server, swinging)
    panel._refresh(p, swinging)
    assert p.events.content == "contact events: none so far" and p.run_least.content == ""
    rest = swinging.structure.N  # the bar horizontal, 0.5 m above the string: nothing close
    fake = types.SimpleNamespace(ctrl=None, t=[0.0, 0.01], N_samples=[rest, rest],
                                 dyn=types.SimpleNamespace(structure=swinging.structure))
    with swinging.lock:
        swinging.live, swinging.computing = fake, False
    try:
        panel._refresh(p, swinging)
        assert p.events.content == "contact events: none in the run"
        # b1 (radius 20 mm) at z = 0 against s1 at z = -0.5 m: 480 mm, the least of the run
        assert html.unescape(p.run_least.content) == "least over the run 480.0 mm: b1-s1 at t = 0.00 s"
    finally:
        with swinging.lock:
            swinging.live = None


def test_the_runs_least_clearance_is_shown_as_the_cli_prints_it(server, swinging):
    """The frame's least alone did not tell whether a run kept its clearance (the CLI's "clearance: least
    11.2 mm (b4-s3 at t = 3.05 s)" line had no counterpart in the studio)."""
    assert swinging.set_clearance(margin=0.01)
    p = _panel(server, swinging)
    _run(swinging)
    wait_until(lambda: swinging.contact_log.measured == len(swinging.live.t) or panel._refresh(p, swinging),
               what="every sample measured")
    panel._refresh(p, swinging)
    c = _independent_clearance(swinging)
    t = np.array(swinging.live.t)
    least = swinging.contact_log.least
    assert least.value == pytest.approx(c.min(), abs=1e-9) and least.t == t[np.argmin(c)]
    assert html.unescape(p.run_least.content) == (f"least over the run {c.min() * 1e3:.1f} mm: b1-s1 at "
                                                  f"t = {t[np.argmin(c)]:.2f} s")


def test_an_event_that_opens_at_the_margin_says_when_the_contact_began():
    """The studio's event began at the margin (2.83 s on dbar_cross.json) where the CLI's "first contact"
    is the first overlap (2.89 s): the list now gives both."""
    s, frames = _falling_bars()  # clearance |z| - 0.1: 0.03 at sample 9 (z = 0.13), -0.07 at 10 (z = 0.03)
    live = types.SimpleNamespace(dyn=types.SimpleNamespace(structure=s), t=[0.01 * k for k in range(21)],
                                 N_samples=frames)
    settings = ClearanceSettings(margin=0.05)
    (e,) = ContactLog().update(live, s, settings.pairs(s), settings)
    assert e.t0 == pytest.approx(0.09) and e.t_contact == pytest.approx(0.10)
    assert event_text(e) == "t = 0.09-0.11 s  b1-b2  deepest 70.0 mm, contact from 0.10 s"
    (touch,) = ContactLog().update(live, s, settings.pairs(s), ClearanceSettings(margin=0.0))
    assert touch.t_contact == touch.t0 and "contact from" not in event_text(touch)  # opens at the contact


@pytest.mark.parametrize("preset, pair", [("dbar", "s1-s2"), ("tbar", "b1-b2")])
def test_the_design_crossings_are_named_and_said_to_be_exempt(server, tmp_path, preset, pair):
    """The folder said "1 pair crosses" without naming it or saying that it is left out (the CLI's check
    names them). D-bar: the strings n2-n4 and n1-n3 cross at the centre; T-bar: its two bars."""
    sess = recording_session(server, tmp_path, presets.build(preset))
    try:
        p = _panel(server, sess)
        assert p.exempt.content == (f"design crossings: 1 pair crosses in the reference shape (planar layers): "
                                    f"{pair} — exempt: not measured, never drawn red")
        p.crossings.value = "count"
        assert p.exempt.content.endswith(f": {pair} — counted (measured like any other pair)")
    finally:
        sess.close()
    many = panel.settings_text([f"s{k}-s{k + 1}" for k in range(1, 10)], False)
    assert "s6-s7 and 3 more — exempt" in many and "s7-s8" not in many


def test_the_avoidance_record_lists_the_binding_pairs_before_the_watched_ones():
    """On the thick arm the first 12 spans listed were pairs watched from t = 0 that never bound, the pairs
    that did act hidden in "... 145 more"."""
    t = 0.1 * np.arange(10)
    n_watched = panel.SPANS_SHOWN + 1  # pairs (k, 20 + k) with rows at samples 0 and 1, never binding
    rows = [(f, (k, 20 + k), False) for f in (0, 1) for k in range(n_watched)]
    rows += [(6, (3, 40), True), (7, (3, 40), False)]  # b4-s5 (member 40 of 36 bars) binding at sample 6
    e = {"avoidance_rows": np.bincount([r[0] for r in rows], minlength=10).astype(np.int32),
         "avoidance_binding": np.array([0, 0, 0, 0, 0, 0, 1, 0, 0, 0], np.int32),
         "avoidance_yielded": np.zeros(10, bool), "avoidance_frame": np.array([r[0] for r in rows]),
         "avoidance_pair": np.array([r[1] for r in rows]), "avoidance_h": np.full(len(rows), 0.001),
         "avoidance_bound": np.array([r[2] for r in rows])}
    lines = html.unescape(panel.avoidance_text(e, t, n_bars=36)).split("  \n")
    assert lines[1] == "t = 0.60-0.70 s  b4-s5  constrained (binding in 1)"
    assert lines[2] == "t = 0.00-0.10 s  b1-b21  constrained (binding in 0)"  # then the watched, by time
    assert lines[-1] == "... 2 more constrained spans"


def test_avoidance_warns_when_a_pair_starts_closer_than_d_min(server, tmp_path):
    """A d_min above the start shape's least clearance was taken silently; the run then fought the
    structure from the first step. The thick arm's stowed b1-b36 (1 cm bars) start 42 mm apart."""
    sc = formats.load_any(Path(__file__).resolve().parents[1] / "assets" / "t2d1_deploy_thick.json")
    sess = recording_session(server, tmp_path, sc.structure, formats.scenario_to_dict(sc)["control"],
                             run_settings_of(sc))
    try:
        s = sess.structure
        N, b1, b36 = s.N, s.bars[0], s.bars[35]
        ends = [N[:, [i]].T for i in (b1[0], b1[1], b36[0], b36[1])]  # (1, 3) each
        gap = float(reference_distance(*ends)[0] - s.bar_radius[0] - s.bar_radius[35])  # less both radii
        p = _panel(server, sess)
        p.d_min.value = 10.0  # mm: below every start clearance
        p.avoid_on.value = True  # viser runs the update callbacks of a server-side set at once
        assert sess.avoidance()["d_min"] == pytest.approx(0.01)
        assert not [m for m in sess.messages if m[0] == "avoidance"]
        p.avoid_on.value = False
        p.d_min.value = 50.0
        p.avoid_on.value = True
        assert sess.avoidance()["d_min"] == pytest.approx(0.05)  # taken, and the user told why it may not hold
        ((_, body, error),) = [m for m in sess.messages if m[0] == "avoidance"]
        assert not error and body.startswith(f"d_min 50 mm, but b1-b36 start {gap * 1e3:.1f} mm apart")
    finally:
        sess.close()


def test_apply_turns_avoidance_on_with_the_fields_values(server, arm):
    """Apply with the box unticked did nothing and said nothing: it now writes control.avoidance (and the
    box follows)."""
    p = _panel(server, arm)
    assert p.avoid_on.value is False and arm.avoidance() is None
    p.d_min.value, p.avoid_margin.value, p.rate.value = 20.0, 40.0, 15.0
    for press in p.apply_avoid._impl.update_cb:  # what viser calls when the button is pressed
        press(None)
    assert arm.avoidance() == {"d_min": 0.02, "margin": 0.04, "rate": 15.0} and p.avoid_on.value is True


def test_timeline_marks_are_spaced_so_that_their_labels_do_not_overlap():
    """dbar_cross.json's marks: contacts b4-s3 at 2.83 s and s2-s3 at 2.92 s, infeasible steps every 0.13 s
    from 4.84 s: on a 6 s timeline they overlapped into "b4s3" and "!!!!!!!!6". Kept: one a 0.72 s gap."""
    from studio.panels.simulate import spaced_marks

    marks = ((2.83, "b4-s3"), (2.92, "s2-s3")) + tuple((round(4.84 + 0.13 * k, 2), "!") for k in range(9))
    assert spaced_marks(marks, 6.0) == ((0.0, "0"), (2.83, "b4-s3"), (4.84, "!"), (5.62, "!"))
    assert spaced_marks((), 6.0) == ((0.0, "0"), (6.0, "6"))  # the slider's own end labels
