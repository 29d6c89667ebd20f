"""The studio in real headless Chromium against a hostile user: a structure whose name and labels carry
HTML (opened from the autosave offer, by upload, and in the replay page) runs no script and puts no
element of its own in the page, while its text shows as typed; a crafted preset value and an uploaded
scenario cannot read a file outside assets/; an oversize upload is refused as it starts and the tab goes on
working; a run too long for the tab is refused with its figures.

Every test here starts on a workspace holding a hostile autosave (the module's ``studio`` fixture), so every
tab is offered it for restore.
"""

from __future__ import annotations

import json
import re

import pytest

from structures import formats, presets
from studio.session import AUTOSAVE_DIR

from .conftest import close_notifications, wait_until

pytestmark = [
    pytest.mark.browser,
    pytest.mark.filterwarnings("ignore:Queued a .* on a closed connection:UserWarning"),
]

PAYLOAD = '<iframe srcdoc="<script>parent.__xss=1</script>"> <img src=x onerror="window.__xss2=1">'
AUTOSAVED = f"Nice arm {PAYLOAD} (autosaved)"
UPLOADED = f"Nice arm {PAYLOAD} ![b](http://127.0.0.1:9/beacon.png) (uploaded)"
LABEL = '<img src=x onerror="window.__xss3=1">'

# what the page holds that the payloads would have made: script flags, and elements from the names
_PAGE_JS = """(needle) => ({
    flags: [window.__xss, window.__xss2, window.__xss3, window.__xss4].map(v => v === undefined ? null : v),
    iframes: document.querySelectorAll('iframe[srcdoc]').length,
    imgs: [...document.querySelectorAll('img')].filter(i => /^x$|beacon/.test(i.getAttribute('src') || '')).length,
    shown: document.body.innerText.includes(needle),
})"""


def _structure_json(name: str, labels: list[str] | None = None) -> dict:
    d = formats.structure_to_dict(presets.build("tbar").replace(name=name))
    if labels is not None:
        d["labels"] = labels
    return d


@pytest.fixture
def studio(tmp_path):
    """The studio on a workspace with one autosaved design whose name is an XSS payload."""
    from studio.app import Studio

    folder = tmp_path / "workspace" / AUTOSAVE_DIR
    folder.mkdir(parents=True)
    scenario = {"format": "tensegrity-scenario/1", "name": "x", "structure": _structure_json(AUTOSAVED),
                "duration": 1.0, "dt": 0.01}
    (folder / "20261215-000000-hostile.json").write_text(json.dumps(scenario))
    app = Studio(port=0, workspace=tmp_path / "workspace", light=True)
    yield app
    app.stop()


def _assert_inert(page, needle: str) -> None:
    """The needle's text is on the page (polled: it is how we know the page took the update) and nothing
    from any payload became an element or ran."""
    def settled():
        s = page.evaluate(_PAGE_JS, needle)
        return s if s["shown"] or any(s["flags"]) or s["iframes"] or s["imgs"] else None

    state = wait_until(settled, 10, what=f"the text {needle[:40]!r}... on the page")
    assert state["flags"] == [None] * 4 and state["iframes"] == 0 and state["imgs"] == 0, state
    assert state["shown"], state


def _upload(page, name: str, data: bytes) -> None:
    page.locator("input[type=file]").set_input_files(files=[{"name": name, "mimeType": "application/json",
                                                             "buffer": data}])


def test_hostile_names_and_labels_run_no_script_restored_or_uploaded(open_tab):
    tab = open_tab()
    page, session = tab.page, tab.session
    _assert_inert(page, AUTOSAVED)  # the restore offer shows the name
    tab.button("Restore design 1").click()
    wait_until(lambda: session.structure.name == AUTOSAVED, 10, what="the restore")
    wait_until(lambda: page.get_by_text(AUTOSAVED).count() >= 2, 10, what="the read-out of the restored design")
    _assert_inert(page, AUTOSAVED)

    # uploaded, with hostile node labels too; selecting a node shows its label in the edit panel
    data = json.dumps(_structure_json(UPLOADED, [LABEL, "n2", "n3", "n4"])).encode()
    _upload(page, '<img src=x onerror="window.__xss4=1">.json', data)
    wait_until(lambda: session.structure.name == UPLOADED, 10, what="the upload")
    _assert_inert(page, UPLOADED)
    session.click_node(0)
    _assert_inert(page, f"selected: nodes {LABEL}")

    # a refusal names the hostile file name: notifications are plain text
    _upload(page, '<img src=x onerror="window.__xss4=1">.json', b"{ broken")
    _assert_inert(page, '<img src=x onerror="window.__xss4=1">.json: invalid JSON')


def test_a_crafted_preset_value_and_scenario_read_no_server_file(open_tab, tmp_path):
    """The crafted value is sent as the page's own client sends a dropdown change: a ``GuiUpdateMessage``
    through ``window.__viserMutable.sendMessage`` (what viser's GUI calls), with a value the dropdown
    never offered. The server-side notification echoing it shows it arrived."""
    secret = tmp_path / "secret.json"
    secret.write_text(formats.structure_to_json(presets.build("dbar", {"dim": 2}).replace(name="SECRET")))
    tab = open_tab()
    page, session = tab.page, tab.session
    s0, history = session.structure, len(session.history)
    uuid = page.get_by_label("Preset", exact=True).get_attribute("id")
    crafted = [f"file: {secret}", "file: " + "../" * 10 + str(secret).lstrip("/"), "file: ../pyproject.toml",
               "made up"]
    for k, value in enumerate(crafted, 1):
        page.evaluate("([uuid, v]) => window.__viserMutable.sendMessage({type: 'GuiUpdateMessage', uuid, "
                      "updates: {value: v}})", [uuid, value])
        wait_until(lambda: page.get_by_text("is not one of the menu's entries").count() >= k, 10,
                   what=f"the refusal of {value!r}")
    assert session.structure is s0 and len(session.history) == history

    # an uploaded scenario naming it, absolutely or by ../, gets one message that shows no server path
    close_notifications(page)
    for value in (str(secret), "../" * 10 + str(secret).lstrip("/")):
        scenario = {"format": "tensegrity-scenario/1", "structure": value, "duration": 1}
        _upload(page, "scenario.json", json.dumps(scenario).encode())
    wait_until(lambda: page.get_by_text("only these files can be named here").count() >= 2, 10,
               what="both refusals")
    bodies = page.get_by_text("only these files can be named here").all_inner_texts()
    assert len(set(bodies)) == 1 and str(tmp_path) not in bodies[0], bodies
    assert session.structure is s0 and "SECRET" not in page.evaluate("() => document.body.innerText")
    # the menu's own files still load
    tab.choose("Preset", "file: dbar.json")
    wait_until(lambda: session.structure.beta == 4, 10, what="the menu's dbar.json")


def test_an_oversize_upload_is_refused_as_it_starts_and_the_tab_goes_on(open_tab, studio):
    tab = open_tab()
    page, session = tab.page, tab.session
    s0, history = session.structure, len(session.history)
    autosaves = sorted(p.name for p in (studio.workspace / AUTOSAVE_DIR).iterdir())
    _upload(page, "huge.json", b" " * (9 * 2**20))
    page.get_by_text("huge.json: too large (9.0 MiB; the limit is 8.0 MiB); nothing was kept").wait_for(
        timeout=20000)
    wait_until(lambda: tab.client.gui._current_file_upload_states == {}, 10, what="no transfer buffered")
    assert session.structure is s0 and len(session.history) == history
    assert sorted(p.name for p in (studio.workspace / AUTOSAVE_DIR).iterdir()) == autosaves  # nothing saved
    # the button was released: a deep upload is read and refused clearly, then a good one loads
    _upload(page, "deep.json", b"[" * 500 + b"]" * 500)
    page.get_by_text("deep.json: lists and objects nested 500 deep; at most 64 levels are read").wait_for(
        timeout=10000)
    _upload(page, "fine.json", json.dumps(_structure_json("fine")).encode())
    wait_until(lambda: session.structure.name == "fine", 10, what="the good upload")


def test_a_run_too_long_for_the_tab_is_refused_with_its_figures(open_tab):
    tab = open_tab()
    page, session = tab.page, tab.session
    box = page.get_by_label("duration (s)", exact=True)
    box.fill("100000")
    box.press("Tab")
    wait_until(lambda: session.run_settings["duration"] == 100000, 10, what="the duration to arrive")
    tab.button("Run (restart)").click()
    page.get_by_text(re.compile(r"a 100000 s run at dt 0\.01 s would keep 10,000,001 samples \(.* GiB\); the limit "
                                r"is 512\.0 MiB")).wait_for(timeout=10000)
    assert session.live is None and not session.computing


def test_the_replay_page_of_a_hostile_name_runs_no_script(browser, tmp_path):
    from structures.export.replay import write_replay_html
    from structures.simulate import simulate

    name = f"Nice arm {PAYLOAD} </title><script>window.__xss4=1</script>"
    s = presets.build("tbar").replace(name=name)
    path = tmp_path / "replay.html"
    write_replay_html(simulate(s, duration=0.05, dt=0.01), path)
    assert "<script>window.__xss4" not in path.read_text()
    page = browser.new_page(viewport={"width": 1200, "height": 800})
    try:
        page.goto(path.resolve().as_uri())
        page.wait_for_function("() => !!(window.__viserMutable && window.__viserMutable.canvas)", timeout=20000)
        assert page.title() == f"{name} (replay)"  # the name as text
        state = page.evaluate(_PAGE_JS, "")
        assert state["flags"] == [None] * 4 and state["iframes"] == 0 and state["imgs"] == 0, state
    finally:
        page.close()
