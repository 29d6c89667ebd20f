"""The objectives editor in real headless Chromium: a list of objectives, each selectable (the form then
shows its real values), editable and removable; a sine and a keyframe reference set from the GUI give the
control section a person would write by hand, and the run follows it; the control section's settings
(bounds, actuation) and the motor schedule of a rest-length run; refusals name the field and lose nothing."""

from __future__ import annotations

import copy
import math

import numpy as np
import pytest

from .conftest import HANG_MS, close_notifications, wait_until

pytestmark = [
    pytest.mark.browser,
    pytest.mark.filterwarnings("ignore:Queued a .* on a closed connection:UserWarning"),
]

GIZMO = "/objective/target"
TBAR = "T-bar 2D (Sec. 2.8)"


_CHART_JS = """(title) => {
    const reg = (window.__viserTestpoints || {}).uplots || {};
    for (const k of Object.keys(reg)) {
        const c = reg[k].chart;
        const el = c.root.querySelector('.u-title');
        if (el && el.textContent === title)
            return {n: c.data[0].length, strokes: c.series.slice(1).map(s => s.show && typeof s.stroke === 'function'
                                                                     ? String(s.stroke(c, 1) || '') : '')};
    }
    return null;
}"""


def _field(tab, label: str):
    """The input in the row of ``label`` (viser 1.1 ties a text input to no label: found by its row)."""
    return tab.page.locator(f'xpath=//label[normalize-space(.)="{label}"]'
                            '/ancestor::div[contains(@class, "mantine-Flex-root")][1]//input').first


def _text(tab, label: str) -> str:
    return _field(tab, label).input_value()


def _fill(tab, label: str, value: str) -> None:
    box = _field(tab, label)
    box.fill(value)
    box.press("Tab")


def _typed(tab, name: str, value) -> None:
    """Wait until what was typed into field ``name`` of the form has reached the server."""
    panel = tab.app.contexts[tab.client_id].objectives_panel
    wait_until(lambda: getattr(panel.fields, name).value == value, what=f"{name} = {value!r} on the server")


def _synced(tab) -> None:
    """Wait until the page's form shows what the server loaded into it after a change (the list's entry,
    the target, the gains: the last fields it sets), so that what a test types next is not overwritten."""
    panel = tab.app.contexts[tab.client_id].objectives_panel
    f = panel.fields
    pairs = (("objective", panel.objective), ("target (rows per node)", f.target), ("Psi (damping gain)", f.psi),
             ("Theta (stiffness gain)", f.theta))
    wait_until(lambda: not panel.loading and all(_text(tab, label) == h.value for label, h in pairs if h.visible),
               what="the form on the page to show the server's values")


def _fresh_form(tab) -> None:
    """Wait until the page shows the fresh form of a design without objectives (position, xy, minjerk):
    a choice made before it arrives would be overwritten."""
    wait_until(lambda: (_text(tab, "trajectory"), _text(tab, "axes"), _text(tab, "Psi (damping gain)"))
               == ("minjerk", "xy", "3"), what="the fresh form on the page")


def _remove_all(tab) -> None:
    tab.button("Remove all objectives").click()
    wait_until(lambda: tab.session.control is None, what="no objectives")
    _fresh_form(tab)


def _on_the_tbar(tab):
    """The T-bar preset (4 free nodes, no objectives), its objectives list empty."""
    tab.choose("Preset", TBAR)
    wait_until(lambda: tab.session.structure.n == 4, what="the T-bar")
    assert tab.session.control is None
    close_notifications(tab.page)
    _fresh_form(tab)
    return tab.session


def _run(tab, duration: float):
    """Run ``duration`` s (the Simulation panel's fields and button) to its end: (t (T,), reference (T, 3, n))."""
    _fill(tab, "duration (s)", f"{duration:g}")
    wait_until(lambda: tab.session.run_settings["duration"] == duration, what="the run's duration")
    tab.button("Run (restart)").click()
    wait_until(lambda: tab.session.live is not None and tab.session.sim_status == "done", what="the run to end")
    live = tab.session.live
    return np.array(live.t), np.array(live.reference)


def test_two_objectives_selected_edited_and_one_removed(open_tab):
    tab = open_tab()
    session = tab.session
    _remove_all(tab)
    tab.click_node(25)  # n26, the arm's end
    tab.choose("kind", "position")
    tab.choose("axes", "xy")
    tab.choose("trajectory", "minjerk")
    _fill(tab, "Psi (damping gain)", "3")
    _typed(tab, "psi", "3")
    tab.button("Add objective").click()
    wait_until(lambda: session.control and len(session.control["objectives"]) == 1, what="the first objective")
    _synced(tab)
    first = copy.deepcopy(session.control["objectives"][0])
    assert first["nodes"] == [25] and first["axes"] == "xy" and first["trajectory"]["type"] == "minjerk"
    assert first["target"] == [session.structure.N[:2, 25].tolist()]  # the target starts at the node
    # the second: n25 alone, x only, its own gain
    session.clear_selection()  # (a click on n26 would land on the gizmo that sits on it now)
    tab.click_node(24)
    wait_until(lambda: session.selected_nodes == [24], what="n25 selected alone")
    tab.choose("axes", "x")
    tab.choose("trajectory", "hold")
    _fill(tab, "Psi (damping gain)", "7")
    _typed(tab, "psi", "7")
    tab.button("Add objective").click()
    wait_until(lambda: len(session.control["objectives"]) == 2, what="the second objective")
    _synced(tab)
    assert session.control["objectives"][0] == first  # adding never replaces
    second = session.control["objectives"][1]
    assert (second["nodes"], second["axes"], second["psi"]) == ([24], "x", 7)
    # select the first: the form shows its values, not what was typed last
    tab.choose("objective", "1: position xy of n26 (minjerk)")
    wait_until(lambda: _text(tab, "Psi (damping gain)") == "3", what="the first objective's Psi")
    assert _text(tab, "nodes (labels, or free)") == "n26"
    assert _text(tab, "axes") == "xy" and _text(tab, "trajectory") == "minjerk"
    x, y = (float(v) for v in session.structure.N[:2, 25])
    assert _text(tab, "target (rows per node)") == f"{x!r}, {y!r}"
    assert float(_text(tab, "move time (s)")) == first["trajectory"]["duration"]
    # edit its gain
    _fill(tab, "Psi (damping gain)", "5")
    _typed(tab, "psi", "5")
    tab.button("Update objective").click()
    wait_until(lambda: session.control["objectives"][0].get("psi") == 5, what="the edited gain")
    assert session.control["objectives"][0] == dict(first, psi=5)
    assert session.control["objectives"][1] == second
    # remove the second
    tab.choose("objective", "2: position x of n25 (hold)")
    wait_until(lambda: _text(tab, "Psi (damping gain)") == "7", what="the second objective's Psi")
    tab.button("Remove objective").click()
    wait_until(lambda: len(session.control["objectives"]) == 1, what="the removal")
    assert session.control["objectives"] == [dict(first, psi=5)]
    wait_until(lambda: _text(tab, "objective") == "1: position xy of n26 (minjerk)", what="the list to follow")
    assert session.undo() and session.control["objectives"][1] == second  # undoable


def test_a_sine_set_from_the_gui_is_the_hand_written_section_and_the_run_follows_it(open_tab):
    tab = open_tab()
    session = _on_the_tbar(tab)
    tab.click_node(0)
    tab.choose("axes", "x")
    tab.choose("trajectory", "sine")
    _fill(tab, "amplitude (m)", "0.05")
    _fill(tab, "frequency (Hz)", "0.5")
    _fill(tab, "phase (rad)", "0.3")
    _fill(tab, "Psi (damping gain)", "3")
    _fill(tab, "Theta (stiffness gain)", "1")
    for name, value in (("duration", 0.0), ("amplitude", "0.05"), ("frequency", 0.5), ("phase", "0.3"),
                        ("theta", "1")):  # a sine runs for ever unless given a length
        _typed(tab, name, value)
    tab.button("Add objective").click()
    wait_until(lambda: session.control is not None, what="the sine objective")
    assert session.control == {
        "objectives": [{"kind": "position", "nodes": [0], "axes": "x",
                        "trajectory": {"type": "sine", "amplitude": 0.05, "frequency": 0.5, "phase": 0.3},
                        "psi": 3, "theta": 1}],
        "feedforward": True,
    }
    assert session.scenario_dict()["control"] == session.control  # what Save writes, the CLI runs
    t, ref = _run(tab, 1.0)
    x0 = session.structure.N[0, 0]  # the sine swings about where n1 starts (no offset given)
    assert np.allclose(ref[:, 0, 0], x0 + 0.05 * np.sin(2 * math.pi * 0.5 * t + 0.3), rtol=0, atol=1e-12)


def test_a_sine_added_on_typed_nodes_from_the_arms_form(open_tab):
    """A newcomer on the arm: nothing selected, "n26" typed in the nodes field, the deployment's form (hold
    2 s) switched to a sine, Add objective: a second objective on n26 (the typed nodes, not a refusal
    asking for a selection), a sine without a hold (the format refuses a hold after an endless sine)."""
    tab = open_tab()
    session = tab.session
    wait_until(lambda: _text(tab, "trajectory") == "deployment" and _text(tab, "hold after (s)") == "2",
               what="the arm's deployment in the form")
    assert not session.selected_nodes
    _fill(tab, "nodes (labels, or free)", "n26")
    _typed(tab, "nodes", "n26")
    tab.choose("trajectory", "sine")
    _typed(tab, "hold", 0.0)
    tab.button("Add objective").click()
    wait_until(lambda: len(session.control["objectives"]) == 2, what="the sine objective")
    o = session.control["objectives"][1]
    assert o["nodes"] == [25] and o["trajectory"]["type"] == "sine" and "hold" not in o["trajectory"]
    tab.page.get_by_text("2: position x of n26 (sine)").first.wait_for(state="attached", timeout=HANG_MS)


def _drag_x(tab, pixels: float = 120.0) -> None:
    """Drag the target gizmo's x arrow by ``pixels`` along its screen direction."""
    page = tab.page
    c, tip = tab.to_pixels(GIZMO, np.array([[0.0, 0, 0], [0.3, 0, 0]]))
    d = (tip - c) / np.linalg.norm(tip - c)
    grab = c + d * 0.75 * np.linalg.norm(tip - c) * (0.5 / 0.3) * 0.6  # on the arrow's shaft
    page.mouse.move(*grab)
    page.mouse.down()
    for f in np.linspace(0, 1, 12)[1:]:
        page.mouse.move(*(grab + d * pixels * f))
    page.mouse.up()


def test_a_keyframe_set_by_dragging_at_a_chosen_time_and_the_run_follows_it(open_tab):
    tab = open_tab()
    session = _on_the_tbar(tab)
    tab.click_node(0)
    tab.choose("axes", "xy")
    tab.choose("trajectory", "keyframes")
    _fill(tab, "move time (s)", "2")
    _typed(tab, "duration", 2.0)
    tab.button("Add objective").click()
    wait_until(lambda: session.control is not None, what="the keyframes objective")
    _synced(tab)
    x0, y0 = session.structure.N[:2, 0]
    start = [[x0], [y0]]
    assert session.control["objectives"][0]["trajectory"] == {
        "type": "keyframes", "times": [0.0, 2.0], "values": [start, start], "interpolation": "minjerk"}
    # the keyframe at t = 1 s: choose the time, then drag the target there
    _fill(tab, "keyframe at t (s)", "1")
    _typed(tab, "key_t", 1.0)
    wait_until(lambda: tab.mounted(GIZMO), what="the gizmo")
    wait_until(tab.camera_still, what="a still camera")
    wait_until(tab.camera_still, what="a still camera")
    _drag_x(tab)
    wait_until(lambda: len(session.control["objectives"][0]["trajectory"]["times"]) == 3, what="the new keyframe")
    o = session.control["objectives"][0]
    d = o["trajectory"]["values"][1][0][0] - x0  # how far the drag took it
    assert d > 0.05
    assert o == {"kind": "position", "nodes": [0], "axes": "xy", "psi": 3, "theta": 1,
                 "trajectory": {"type": "keyframes", "times": [0.0, 1.0, 2.0],
                                "values": [start, [[x0 + d], [y0]], start], "interpolation": "minjerk"}}
    t, ref = _run(tab, 1.0)
    # minimum jerk from the first keyframe to the second (Sec. 3.4's smooth reference): 10u^3 - 15u^4 + 6u^5
    u = np.clip(t / 1.0, 0, 1)
    assert np.allclose(ref[:, 0, 0], x0 + d * (10 * u**3 - 15 * u**4 + 6 * u**5), rtol=0, atol=1e-12)
    assert np.allclose(ref[:, 1, 0], y0, rtol=0, atol=1e-12)
    assert ref[-1, 0, 0] == pytest.approx(x0 + d, abs=1e-12)  # at the keyframe's time, its value
    # a keyframe at a time taken from the timeline, where the reference passes then, and removed again
    session.pause()  # what the timeline slider does: pause, then seek
    session.seek(0.5)
    tab.button("Keyframe time from the timeline").click()
    _typed(tab, "key_t", 0.5)
    wait_until(lambda: _text(tab, "keyframe at t (s)") == "0.5", what="the timeline's time in the field")
    tab.button("Keyframe at t (where the reference is)").click()
    wait_until(lambda: len(session.control["objectives"][0]["trajectory"]["times"]) == 4, what="the 4th keyframe")
    tr = session.control["objectives"][0]["trajectory"]
    assert tr["times"] == [0.0, 0.5, 1.0, 2.0]
    assert np.allclose(tr["values"][1], [[x0 + d / 2], [y0]], rtol=0, atol=1e-12)  # minjerk halfway: s = 1/2
    tab.button("Remove keyframe at t").click()
    wait_until(lambda: len(session.control["objectives"][0]["trajectory"]["times"]) == 3, what="the removal")
    assert session.control["objectives"][0] == o


def test_control_settings_and_the_motor_schedule_of_a_rest_length_run(open_tab):
    tab = open_tab()
    session = _on_the_tbar(tab)
    tab.click_node(0)
    tab.button("Add objective").click()
    wait_until(lambda: session.control is not None, what="an objective")
    _synced(tab)
    _fill(tab, "target (rows per node)", "-0.9, 0.1")  # n1 starts at (-1, 0)
    _typed(tab, "target", "-0.9, 0.1")
    tab.button("Update objective").click()
    wait_until(lambda: session.control["objectives"][0]["target"] == [[-0.9, 0.1]], what="the typed target")
    _synced(tab)
    objective = copy.deepcopy(session.control["objectives"][0])
    tab.open_folder("Control settings")
    _fill(tab, "gamma_max (N/m, blank: none)", "100")
    tab.choose("actuation", "rest_length")
    tab.choose("program", "soft")
    tab.page.get_by_label("feed-forward (thesis: off)", exact=True).uncheck()
    panel = tab.app.contexts[tab.client_id].objectives_panel
    st = panel.settings
    wait_until(lambda: (st.gamma_max.value, st.actuation.value, st.mode.value, st.feedforward.value)
               == ("100", "rest_length", "soft", False), what="the settings on the server")
    tab.button("Apply control settings").click()
    wait_until(lambda: session.control.get("actuation") == "rest_length", what="the settings applied")
    assert session.control == {"objectives": [objective], "bounds": {"gamma_max": 100}, "feedforward": False,
                               "mode": "soft", "actuation": "rest_length"}
    assert session.control_spec().mode == "soft"  # as the parser reads it
    _run(tab, 0.5)
    live = session.live
    t_all, rho = np.array(live.t), np.array(live.rest_length_command)
    assert rho.shape == (len(t_all), 4)
    wait_until(lambda: "at 0.50 s" in panel.settings.schedule_text.content
               and panel.settings.schedule.data[0][-1] == t_all[-1], what="the whole run's schedule")
    assert np.ptp(rho, axis=0).max() > 5e-5  # the motors move (n1 is driven 0.14 m)
    # the strings' commanded rest lengths, as the run records them (LiveRun.rest_length_command)
    text = panel.settings.schedule_text.content
    for j in range(4):
        assert f"s{j + 1}: {rho[0, j]:.5f} m at 0 s -> {rho[-1, j]:.5f} m at 0.50 s (range " \
               f"{rho[:, j].min():.5f} .. {rho[:, j].max():.5f} m)" in text, text
    assert panel.settings.schedule.visible and panel.settings.schedule_text.visible  # shown with rest lengths
    data = panel.settings.schedule.data
    idx = np.searchsorted(t_all, data[0])
    assert len(data) == 1 + 4 and np.array_equal(t_all[idx], data[0]) and data[0][-1] == t_all[-1]
    for j in range(4):
        assert np.array_equal(data[1 + j], rho[idx, j])
    # ... and the page draws it: every string a line of its own colour (a series without a stroke is
    # invisible: only its legend shows), over the run's samples
    wait_until(lambda: (c := tab.page.evaluate(_CHART_JS, "motor schedule: rest lengths")) is not None
               and c["n"] == len(data[0]), what="the motor schedule on the page")
    strokes = tab.page.evaluate(_CHART_JS, "motor schedule: rest lengths")["strokes"]
    assert len(strokes) == 4 and all(strokes) and len(set(strokes)) == 4, strokes


def test_refusals_name_the_field_and_lose_nothing(open_tab):
    tab = open_tab()
    session = tab.session
    page = tab.page
    before = copy.deepcopy(session.control)  # the arm's deployment
    wait_until(lambda: _text(tab, "trajectory") == "deployment", what="the form on the deployment")
    _fill(tab, "nodes (labels, or free)", "n3, n99")
    _typed(tab, "nodes", "n3, n99")
    tab.button("Update objective").click()
    page.get_by_text("nodes: no node is labelled 'n99' (the design's labels: n1..n29)").wait_for(timeout=HANG_MS)
    assert session.control == before
    close_notifications(page)
    _fill(tab, "nodes (labels, or free)", "free")
    _fill(tab, "Psi (damping gain)", "-4")
    _typed(tab, "psi", "-4")
    tab.button("Update objective").click()
    page.get_by_text("studio: control.objectives[0].psi: must be positive", exact=False).wait_for(timeout=HANG_MS)
    assert session.control == before and len(session.history) == 0


def test_the_form_follows_the_kind_and_the_selection_survives_an_edit(open_tab):
    """A velocity objective has no Theta (Eq. 3.20): the field goes and none is written; its target starts
    at rest. An edit of the design (a node moved) keeps the list on the objective the user selected."""
    tab = open_tab()
    session = tab.session
    _remove_all(tab)
    tab.click_node(25)
    tab.button("Add objective").click()
    wait_until(lambda: session.control and len(session.control["objectives"]) == 1, what="the first objective")
    _synced(tab)
    session.clear_selection()
    tab.click_node(24)
    tab.button("Nodes from the selection").click()
    wait_until(lambda: _text(tab, "nodes (labels, or free)") == "n25", what="the selection's labels in the form")
    tab.choose("kind", "velocity")
    wait_until(lambda: not _field(tab, "Theta (stiffness gain)").is_visible(), what="Theta to go")
    tab.button("Add objective").click()
    wait_until(lambda: len(session.control["objectives"]) == 2, what="the velocity objective")
    _synced(tab)
    o = session.control["objectives"][1]
    assert (o["kind"], o["nodes"], o["target"]) == ("velocity", [24], [[0.0, 0.0]]) and "theta" not in o
    entry = "2: velocity xy of n25 (minjerk)"
    wait_until(lambda: _text(tab, "objective") == entry, what="the new objective selected in the list")
    N = session.structure.N
    assert session.move_node(2, N[:, 2] + np.array([0.0, 0.01, 0.0]))  # n3, no node of the objectives
    wait_until(lambda: session.structure.N[1, 2] == N[1, 2] + 0.01, what="the edit")
    _synced(tab)
    assert _text(tab, "objective") == entry and tab.app.contexts[tab.client_id].objectives_panel.selected == 1
