"""The Clearance folder in real Chromium: a scenario in which a bar swings through a string is opened,
run, its contact event listed by the pair's 1-based labels, the pair drawn red on the canvas at that time
(and not at the start), and Go jumps the timeline to the event."""

from __future__ import annotations

import json

import numpy as np
import pytest

from structures import formats
from studio.scene import CONTACT
from tests.browser.conftest import close_notifications, on_screen, wait_until
from tests.test_clearance_panel import G, swing

pytestmark = pytest.mark.browser

MARGIN = 0.01  # m: the scenario's clearance margin (close pairs are drawn red and listed)


@pytest.fixture
def studio(tmp_path):
    """The studio opened on the swinging bar's scenario (overrides the plain studio of the conftest)."""
    from studio.app import Studio

    sc = formats.Scenario(structure=swing(), duration=0.6, dt=0.005, gravity=G, source="test",
                          clearance=formats.clearance_from_dict({"margin": MARGIN}), name="bar through string")
    path = tmp_path / "swing.json"
    path.write_text(json.dumps(formats.scenario_to_dict(sc)))
    app = Studio(path, port=0, workspace=tmp_path / "workspace", light=True)
    yield app
    app.stop()


def _field(tab, label: str):
    """The input in the row of ``label`` (viser ties an input to no label: found by its row)."""
    return tab.page.locator(f'xpath=//label[normalize-space(.)="{label}"]'
                            '/ancestor::div[contains(@class, "mantine-Flex-root")][1]//input').first


def _red_pixels(tab) -> int:
    """How many canvas pixels show the contact red (a line drawn unlit in CONTACT, tone-mapped)."""
    want = on_screen(CONTACT[None])[0]
    px = tab.canvas_shot().astype(int).reshape(-1, 3)
    return int((np.abs(px - want).max(axis=1) <= 12).sum())


def test_a_bar_through_a_string_is_listed_drawn_red_and_reached_from_the_list(open_tab):
    tab = open_tab()
    session = tab.session
    assert session.clearance_settings.margin == MARGIN and not session.run_settings["closed_loop"]
    wait_until(lambda: (tab.canvas_shot().min(axis=2) < 245).sum() > 500, what="the design drawn")
    assert _red_pixels(tab) < 20  # at rest: nothing close
    tab.open_folder("Clearance")
    tab.button("Run (restart)").click()
    listed = tab.page.get_by_text("b1-s1  deepest", exact=False)
    wait_until(lambda: listed.count() > 0, what="the contact event listed in the Clearance folder")
    wait_until(lambda: not session.computing, what="the run to finish")
    (event,) = session.contact_events()
    assert event.labels == ("b1", "s1")
    run_least = tab.page.get_by_text("least over the run -", exact=False)  # the run's least, as the CLI's
    wait_until(lambda: run_least.count() > 0 and run_least.first.inner_text().endswith(
        f": b1-s1 at t = {event.t_least:.2f} s"), what="the run's least clearance in the folder")
    marks = ".mantine-Slider-markLabel"  # the timeline's marks: set after the slider was made, they never showed
    wait_until(lambda: "b1-s1" in tab.page.eval_on_selector_all(marks, "els => els.map(e => e.textContent)"),
               what="the contact marked on the timeline")
    close_notifications(tab.page)
    session.pause()
    session.seek(0.0)  # the start: the bar horizontal, far from the string
    wait_until(lambda: tab.array("/design/strings", "colors", 3)[0].tolist() != [255, 0, 0],
               what="the start's colours in the page")
    assert _red_pixels(tab) < 20
    # the event from the dropdown, then Go: the timeline jumps to the event's deepest sample
    tab.page.get_by_label("contact event", exact=True).click()
    tab.page.get_by_role("option", name=f"1. t = {event.t0:.2f}", exact=False).click()
    tab.button("Go to event").click()
    wait_until(lambda: abs(session.play_t - event.t_least) < 1e-9 and not session.playing,
               what="the playback at the event")
    wait_until(lambda: abs(float(_field(tab, "time (s)").input_value()) - round(event.t_least, 2)) < 1e-9,
               what="the timeline showing the event's time")
    wait_until(lambda: tab.array("/design/strings", "colors", 3)[0].tolist() == [255, 0, 0],
               what="the string sent red")  # CONTACT linearised is itself
    assert tab.array("/design/bars", "batched_colors", 3)[0].tolist() == [255, 0, 0]
    assert tab.mounted("/clearance/contacts")  # the closest points' segment
    wait_until(lambda: _red_pixels(tab) >= 100, what="the pair red on the canvas")
    least = tab.page.get_by_text("least -", exact=False)
    wait_until(lambda: least.count() > 0 and ": b1-s1" in least.first.inner_text(), what="the frame's least")


def test_the_replays_list_of_contacts_leaves_the_playback_bar_usable(browser, tmp_path):
    """The replay page's list of close pairs sat at 12 px from the bottom, over viser's playback bar: the
    play button, the frame field and the start of the scrubber could not be clicked. Each point of the
    bar's row must now reach the bar, while the list stays on screen."""
    from structures.export.replay import CONTACTS_ID, write_replay_html
    from structures.simulate import Trajectory
    from studio.cli import main
    from tests.test_run_clearance import FALL  # a bar falling through a string: one close pair, b1-s1

    path = tmp_path / "fall.json"
    path.write_text(json.dumps(FALL))
    assert main(["simulate", str(path), "--out", str(tmp_path / "run"), "--quiet"]) == 0
    page_path = tmp_path / "fall.html"
    write_replay_html(Trajectory.load(tmp_path / "run"), page_path, fps=30)
    context = browser.new_context(viewport={"width": 1440, "height": 900})
    try:
        page = context.new_page()
        page.goto(page_path.as_uri())
        listed = page.locator(f"#{CONTACTS_ID}")
        wait_until(lambda: listed.is_visible() and "b1-s1: t = " in listed.inner_text(), what="the list of contacts")
        scrubber = page.locator(".mantine-Slider-root").first
        wait_until(lambda: scrubber.bounding_box() is not None, what="the playback bar")
        bar = scrubber.bounding_box()
        y = bar["y"] + bar["height"] / 2
        xs = [8.0, 20.0, 40.0, 65.0] + [bar["x"] + k * 20.0 for k in range(12)]  # play, frame field, scrubber
        covered = page.evaluate(f"""([xs, y]) => xs.filter(x => {{
            const e = document.elementFromPoint(x, y); return !!(e && e.closest('#{CONTACTS_ID}')); }})""", [xs, y])
        assert covered == [], f"the list covers the playback bar at x = {covered}"
    finally:
        context.close()
