"""The studio against hostile input, without a browser (tests/browser/test_hostile_input.py drives the same
through real Chromium): user text made inert before it reaches viser's markdown (which renders raw HTML),
scenarios confined to the menu's own files, uploads refused by size as they start, runs refused up front
when their samples would not fit a tab's budget (and memory running out reported, never silent), and one
autosave per session with every autosaved design offered for restore."""

from __future__ import annotations

import html
import json
import os
import time
import tracemalloc
from pathlib import Path
from types import SimpleNamespace
from unittest.mock import MagicMock

import pytest
import viser

from structures import formats, limits, presets
from structures.model import StructureError
from studio import session as session_module
from studio.app import Studio
from studio.panels.structure import ASSETS, asset_files, design_from_json, limit_uploads, readout
from studio.session import AUTOSAVE, AUTOSAVE_DIR, Session, prune_autosaves, read_autosaves
from studio.text import md_text
from tests.browser.conftest import wait_until  # polls a condition; its timeout only bounds a hang
from tests.conftest import recording_session

XSS_NAME = ('Nice arm <iframe srcdoc="<script>parent.__xss=1</script>"> <img src=x onerror="window.__xss2=1"> '
            "![beacon](http://127.0.0.1:9/beacon.png) [link](javascript:alert(1)) **bold**")


# ============================================================================ escaping
def test_md_text_survives_a_real_commonmark_renderer_as_plain_text():
    """Rendered by a CommonMark parser with raw HTML allowed (as viser's markdown allows it), the escaped
    name makes no tag, link, image or emphasis, and reads exactly as typed."""
    from markdown_it import MarkdownIt

    rendered = MarkdownIt("commonmark", {"html": True}).render(f"**{md_text(XSS_NAME)}** — 4 nodes")
    for tag in ("<iframe", "<img", "<a ", "<script", "<em>"):
        assert tag not in rendered, rendered
    assert rendered.count("<strong>") == 1  # only our own bold
    assert html.unescape(rendered).startswith(f"<p><strong>{XSS_NAME}</strong>")
    # unescaped, the same renderer would have built the iframe and the image: the test can tell
    assert "<iframe" in MarkdownIt("commonmark", {"html": True}).render(XSS_NAME)


def test_md_text_one_line_and_bounded():
    assert "\n" not in md_text("a\n# heading\r\n    code")
    assert html.unescape(md_text("x" * 5000, max_chars=100)) == "x" * 99 + "\u2026"


def test_readout_escapes_the_name_and_keeps_its_own_bold():
    s = presets.build("tbar").replace(name=XSS_NAME)
    text = readout(SimpleNamespace(structure=s))
    assert "<" not in text and "](" not in text
    assert text.startswith("**") and html.unescape(text).startswith(f"**{XSS_NAME}**")


def test_restore_note_escapes_the_name(tmp_path):
    s = presets.build("tbar").replace(name=XSS_NAME)
    saved = session_module.Autosaved(tmp_path / "x.json", (s, None, {}), 2048, 0.0)
    note = Studio.restore_note(saved)
    assert "<" not in note and html.unescape(note).startswith(f"**{XSS_NAME}** — 4 nodes, 2 bars, 4 strings")
    assert "2.0 KiB" in note and str(tmp_path) not in note  # size shown, no server path


def test_replay_page_title_is_escaped():
    from structures.export.replay import page_title

    page = page_title("<html><head><title>Viser</title></head><body></body></html>",
                      "a</title><script>window.__xss=1</script>")
    assert "<script>" not in page and page.count("<title>") == 1
    assert "<title>a&lt;/title&gt;&lt;script&gt;window.__xss=1&lt;/script&gt;</title>" in page


# ============================================================================ files a client may name
@pytest.fixture
def secret(tmp_path) -> Path:
    """A valid structure file outside assets/ that no client may read."""
    path = tmp_path / "secret.json"
    path.write_text(formats.structure_to_json(presets.build("tbar").replace(name="SECRET")))
    return path


def _scenario(structure) -> dict:
    return {"format": "tensegrity-scenario/1", "structure": structure, "duration": 1}


def test_a_scenario_from_a_client_names_only_the_menus_files(secret):
    files = asset_files()
    assert "tbar.json" in files and all(p.parent == ASSETS for p in files.values())
    hostile = [str(secret), str(secret.with_name("missing.json")), "../" * 12 + str(secret)[1:],
               "../assets/tbar.json", "/etc/passwd", "/dev/zero"]
    messages = set()
    for value in hostile:
        with pytest.raises(StructureError) as e:
            design_from_json(_scenario(value), "upload.json", files)
        messages.add(str(e.value))
        assert str(secret.parent) not in str(e.value) and str(ASSETS) not in str(e.value)
    # one message whatever the path: it tells nothing about which files exist
    assert len(messages) == 1, messages
    (msg,) = messages
    assert msg.startswith("upload.json: structure: only these files can be named here (dbar.json, ")
    sc = design_from_json(_scenario("tbar.json"), "upload.json", files)  # the menu's own file: read
    assert sc.structure.n == 4 and sc.structure_ref == "tbar.json"
    preset = design_from_json(_scenario({"preset": "dbar", "params": {"dim": 2}}), "upload.json", files)
    assert preset.structure.beta == 4


def test_confinement_never_touches_the_disk(monkeypatch, secret):
    """A name outside the mapping is refused before any read (so /dev/zero or a FIFO cannot hang it)."""
    def no_read(*args, **kwargs):
        raise AssertionError("read the disk")

    monkeypatch.setattr(limits, "read_bounded", no_read)
    monkeypatch.setattr(formats, "load_structure", no_read)
    with pytest.raises(StructureError, match="only these files can be named here"):
        formats.scenario_from_dict(_scenario(str(secret)), ASSETS, "u.json", structure_files={"tbar.json": secret})


def test_without_confinement_files_still_load(secret):
    """The CLI's reading is unchanged: a scenario file may name a structure beside it."""
    sc = formats.scenario_from_dict(_scenario("secret.json"), secret.parent, "s.json")
    assert sc.structure.name == "SECRET"


# ============================================================================ uploads
class _Conn:
    def __init__(self):
        self.handlers: dict[type, list] = {}
        self.sent: list = []

    def register_handler(self, cls, cb):
        self.handlers.setdefault(cls, []).append(cb)

    def queue_message(self, m):
        self.sent.append(m)

    def deliver(self, m):  # viser's own handler (a transfer state) first, then the studio's
        for cb in self.handlers.get(type(m), []):
            cb(7, m)


def _guarded(limit: int = 1000):
    from viser import _messages

    states: dict = {}
    conn = _Conn()
    client = SimpleNamespace(_websock_connection=conn, gui=SimpleNamespace(_current_file_upload_states=states))
    handle = SimpleNamespace(_impl=SimpleNamespace(uuid="button"))
    refused: list[str] = []
    assert limit_uploads(client, handle, limit, refused.append)
    return _messages, conn, states, refused


def test_an_oversize_upload_is_dropped_as_it_starts():
    m, conn, states, refused = _guarded(limit=1000)
    states["t1"] = {"client_id": 7, "transferred_bytes": 0, "total_bytes": 5000}  # as viser records it
    conn.deliver(m.FileTransferStartUpload("button", "t1", "big.json", "application/json", 10, 5000))
    assert "t1" not in states  # viser ignores the parts that follow: nothing is buffered
    assert refused == ["big.json: too large (4.9 KiB; the limit is 1000 B); nothing was kept"]
    (ack,) = conn.sent  # the page's button is released
    assert (ack.transfer_uuid, ack.transferred_bytes, ack.total_bytes) == ("t1", 5000, 5000)
    # a small one passes untouched
    states["t2"] = {"client_id": 7, "transferred_bytes": 0, "total_bytes": 10}
    conn.deliver(m.FileTransferStartUpload("button", "t2", "ok.json", "application/json", 1, 10))
    assert "t2" in states and len(refused) == 1


def test_a_client_that_understates_the_size_is_cut_off():
    m, conn, states, refused = _guarded(limit=1000)
    states["t1"] = {"client_id": 7, "transferred_bytes": 0, "total_bytes": 10}
    conn.deliver(m.FileTransferStartUpload("button", "t1", "liar.json", "application/json", 100, 10))
    assert "t1" in states
    for i in range(3):
        states["t1"]["transferred_bytes"] += 400  # what viser's part handler adds
        conn.deliver(m.FileTransferPart("button", "t1", i, b"x" * 400))
    assert "t1" not in states and refused and "at a time are refused" in refused[0]


def test_the_guard_is_in_place_on_a_real_viser_client():
    """The private names the guard relies on exist in the installed viser (else it would be a no-op)."""
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    try:
        handle = server.gui.add_upload_button("Load JSON")
        conn = server._websock_server  # a server-level GuiApi stands in for a client's: same attributes
        fake_client = SimpleNamespace(_websock_connection=conn, gui=server.gui)
        assert isinstance(server.gui._current_file_upload_states, dict) and handle._impl.uuid
        assert limit_uploads(fake_client, handle, 10, lambda _: None)
    finally:
        server.stop()


# ============================================================================ runs
@pytest.fixture
def tab(server, tmp_path):
    sess = recording_session(server, tmp_path, presets.build("tbar"), None,
                             {"duration": 0.5, "dt": 0.01, "closed_loop": False})
    yield sess
    sess.close()


def test_a_run_too_long_for_the_tab_is_refused_with_the_figures(tab):
    tab.run_settings.update(duration=200.0, dt=1e-5)
    tracemalloc.start()
    try:
        assert tab.start() is False
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 64 * 2**20  # refused before anything was allocated (the run would need 29 GiB)
    assert tab.live is None and not tab.computing
    title, body, error = tab.messages[-1]
    assert error and title == "run: refused"
    assert "a 200 s run at dt 1e-05 s would keep 20,000,001 samples" in body
    assert "the limit is 512.0 MiB" in body and "shorten the run or raise dt" in body
    tab.run_settings.update(duration=1e300, dt=1e-300)  # duration / dt overflows
    assert tab.start() is False and "more than 1e308 steps" in tab.messages[-1][1]


def test_memory_running_out_in_start_is_a_notification(tab, monkeypatch):
    def boom(*args, **kwargs):
        raise MemoryError

    monkeypatch.setattr(session_module, "LiveRun", boom)
    assert tab.start() is False
    assert tab.live is None
    assert tab.messages[-1][:2] == ("run: refused", "out of memory while preparing the run; shorten it or raise dt")


def test_memory_running_out_in_the_simulation_thread_is_a_notification(tab):
    assert tab.start()
    live = tab.live

    def boom(nsteps):
        raise MemoryError

    live.advance = boom
    wait_until(lambda: tab.sim_status == "out of memory", what="the thread to report it")
    assert tab.live is None and not tab.computing
    title, body, error = tab.messages[-1]
    assert error and title == "simulation stopped" and body.startswith("out of memory after")


# ============================================================================ autosave per session
def _edit(sess: Session, name: str) -> None:
    assert sess.edit(lambda s: s.replace(name=name), "rename")


def test_each_session_autosaves_to_its_own_file_and_all_are_offered(tmp_path):
    a = Session(MagicMock(), tmp_path, presets.build("tbar"))  # a stand-in scene: what is drawn is not tested
    b = Session(MagicMock(), tmp_path, presets.build("dbar", {"dim": 2}))
    try:
        _edit(a, "design A")
        time.sleep(0.02)  # distinct modification times
        _edit(b, "design B")
        assert a.autosave_path != b.autosave_path
        assert {p.name for p in (tmp_path / AUTOSAVE_DIR).iterdir()} == {a.autosave_path.name, b.autosave_path.name}
        assert json.loads(a.autosave_path.read_text())["name"] == "design A"  # B's edit did not overwrite it
        found = read_autosaves(tmp_path)
        assert [f.design[0].name for f in found] == ["design B", "design A"]  # newest first
        assert found[1].size == a.autosave_path.stat().st_size
    finally:
        a.close()
        b.close()


def test_old_single_autosave_is_still_offered_and_duplicates_count_once(tmp_path):
    old = {"format": "tensegrity-scenario/1", "name": "old", "duration": 2.0, "dt": 0.01,
           "structure": formats.structure_to_dict(presets.build("tbar").replace(name="the old one"))}
    (tmp_path / AUTOSAVE).write_text(json.dumps(old))
    folder = tmp_path / AUTOSAVE_DIR
    folder.mkdir()
    (folder / "copy1.json").write_text(json.dumps(old))  # a restored design saved again, unchanged
    (folder / "broken.json").write_text("{ broken")
    found = read_autosaves(tmp_path)
    assert [f.design[0].name for f in found] == ["the old one"]
    assert found[0].design[2] == {"duration": 2.0, "dt": 0.01, "closed_loop": False, "name": "old"}


def test_an_autosave_may_not_name_a_file(tmp_path, secret):
    folder = tmp_path / AUTOSAVE_DIR
    folder.mkdir()
    (folder / "evil.json").write_text(json.dumps(_scenario(str(secret))))
    assert read_autosaves(tmp_path) == []


def test_stale_autosaves_are_pruned_to_the_newest_ten(tmp_path):
    folder = tmp_path / AUTOSAVE_DIR
    folder.mkdir()
    now = time.time()
    for k in range(13):
        p = folder / f"old{k:02d}.json"
        p.write_text("{}")
        os.utime(p, (now - 1000 + k, now - 1000 + k))
    stale_tmp = folder / ".old.k2j4x9q1.tmp.json"  # left by a killed write (mkstemp's name)
    stale_tmp.write_text("{")
    os.utime(stale_tmp, (now - 7200, now - 7200))
    prune_autosaves(tmp_path)
    assert sorted(p.name for p in folder.iterdir() if p != stale_tmp) == [f"old{k:02d}.json" for k in range(3, 13)]
    sess = Session(MagicMock(), tmp_path, presets.build("tbar"))
    try:
        _edit(sess, "new")  # a save prunes too, keeps the newest (its own) and sweeps the killed write's file
        names = sorted(p.name for p in folder.iterdir())
        assert len(names) == 10 and sess.autosave_path.name in names and "old03.json" not in names
        assert not stale_tmp.exists()
    finally:
        sess.close()
