"""A scenario file loads whole into the studio: the Session keeps every field (initial state, gravity,
loads, integrator, tolerances, control, name, description) through load, save, autosave and undo, and
its runs are the CLI's runs of the same file."""

from __future__ import annotations

import json
from pathlib import Path
from unittest.mock import MagicMock

import numpy as np
import pytest

from structures import formats, limits, presets
from structures.simulate import Trajectory
from studio.cli import main
from studio.panels import Context
from studio.panels.structure import asset_files, design_from_json, readout, _set_loaded
from studio.session import Session, read_autosaves
from tests.browser.conftest import wait_until  # polls a condition; its timeout only bounds a hang

ASSETS = Path(__file__).resolve().parents[1] / "assets"
FILES = sorted(p.name for p in ASSETS.glob("*.json"))


@pytest.fixture
def session(tmp_path):
    sess = Session(MagicMock(), tmp_path)  # a stand-in scene: what is drawn is not tested here
    sess.messages = []
    sess.notify = lambda title, body, error: sess.messages.append((title, body, error))
    yield sess
    sess.close()


def _load_as_the_studio_does(session: Session, name: str) -> None:
    """The "file: NAME" menu entry's path: the menu's files, the upload parser, then ``_set_loaded``."""
    files = asset_files()
    obj = design_from_json(limits.read_json(files[name], label=name), name, files)
    _set_loaded(Context(session, MagicMock()), obj, name)


def test_every_asset_has_a_case():
    assert len(FILES) == 19 and "tbar_free.json" in FILES and "double_pendulum.json" in FILES


@pytest.mark.parametrize("name", FILES)
def test_a_loaded_file_saves_back_whole(session, name):
    obj = formats.load_any(ASSETS / name)
    _load_as_the_studio_does(session, name)
    saved = session.scenario_dict()
    if isinstance(obj, formats.Structure):
        assert saved["structure"] == formats.structure_to_dict(obj)
        for field in ("initial_nodes", "initial_velocities", "gravity", "external_forces", "control"):
            assert field not in saved, f"a structure file gave the design a {field}"
        return
    want = formats.scenario_to_dict(obj)
    assert set(saved) == set(want)
    for field in want:  # field by field, the structure inline
        assert saved[field] == want[field], f"{name}: {field} was not kept"
    # and the file written from it reads back as the same scenario
    again = formats.scenario_from_dict(json.loads(json.dumps(saved)), ASSETS, name, structure_files={})
    assert formats.scenario_to_dict(again) == want


def test_the_fields_that_were_dropped_are_kept(session):
    """The reproduction of the issue: tbar_free's displaced start, the pendulum's gravity, the tilted arm's
    tilt (each compared with the file's own text, not with the code under test)."""
    raw = {n: json.loads((ASSETS / n).read_text()) for n in
           ("tbar_free.json", "double_pendulum.json", "t2d1_deploy_tilted_exact.json")}
    _load_as_the_studio_does(session, "tbar_free.json")
    assert session.scenario_dict()["initial_nodes"] == raw["tbar_free.json"]["initial_nodes"]
    _load_as_the_studio_does(session, "double_pendulum.json")
    assert session.scenario_dict()["gravity"] == raw["double_pendulum.json"]["gravity"] != [0, 0, 0]
    assert "initial_nodes" not in session.scenario_dict()  # the previous file's start is gone
    _load_as_the_studio_does(session, "t2d1_deploy_tilted_exact.json")
    d = session.scenario_dict()
    assert d["initial_nodes"] == raw["t2d1_deploy_tilted_exact.json"]["initial_nodes"]
    assert d["control"] == raw["t2d1_deploy_tilted_exact.json"]["control"]
    assert d["name"] == raw["t2d1_deploy_tilted_exact.json"]["name"]
    # a preset afterwards starts at rest at its reference shape, without the file's extras
    session.set_design(presets.build("tbar"), None, "preset tbar")
    d = session.scenario_dict()
    assert not {"initial_nodes", "gravity", "initial_velocities", "external_forces"} & set(d)
    assert d["description"] == ""


def test_undo_and_the_autosave_keep_the_scenario(session, tmp_path):
    _load_as_the_studio_does(session, "double_pendulum.json")
    gravity = json.loads((ASSETS / "double_pendulum.json").read_text())["gravity"]
    on_disk = json.loads(session.autosave_path.read_text())
    assert on_disk["gravity"] == gravity and on_disk["description"].startswith("Thesis Sec. 2.7")
    (found,) = read_autosaves(tmp_path)
    restored = Session(MagicMock(), tmp_path / "other", *found.design)
    try:
        assert restored.scenario_dict() == session.scenario_dict()
    finally:
        restored.close()
    session.set_design(presets.build("tbar"), None, "preset tbar")
    assert "gravity" not in session.scenario_dict()
    assert session.undo() and session.scenario_dict()["gravity"] == gravity
    assert session.redo() and "gravity" not in session.scenario_dict()


def test_an_edit_that_breaks_the_initial_state_drops_it_and_says_so(session):
    _load_as_the_studio_does(session, "tbar_free.json")
    session.click_node(0)
    session.click_node(2)
    assert session.add_member("string")  # the initial shape still fits: kept
    assert "initial_nodes" in session.scenario_dict()
    assert session.move_node(0, np.array([-1.5, 0.0, 0.0]))  # the bar is longer now: the start no longer fits
    assert "initial_nodes" not in session.scenario_dict()
    title, body, error = session.messages[-1]
    assert not error and "no longer fits" in body and "bars[0]" in body
    assert session.undo() and "initial_nodes" in session.scenario_dict()


def test_the_readout_shows_name_and_description_escaped(session):
    _load_as_the_studio_does(session, "tbar_free.json")
    text = readout(session)
    assert "T&#45;bar free response" in text and "3&#46;73 Hz" in text and "initial shape" in text
    hostile = formats.scenario_to_dict(formats.load_scenario(ASSETS / "tbar_free.json"))
    hostile.update(name="<img src=x onerror=alert(1)>", description="**bold** [link](http://x)")
    _set_loaded(Context(session, MagicMock()), formats.scenario_from_dict(hostile, ASSETS, "up.json"), "up.json")
    text = readout(session)
    assert "<img" not in text and "**bold**" not in text and "](http" not in text


def _cli_run(name: str, tmp_path: Path, duration: float) -> Trajectory:
    out = tmp_path / "run"
    assert main(["simulate", str(ASSETS / name), "--duration", str(duration), "--out", str(out), "--quiet"]) == 0
    return Trajectory.load(out)


@pytest.mark.parametrize("name", ["tbar_free.json", "double_pendulum.json", "t2d1_deploy_tilted_exact.json"])
def test_a_run_in_the_studio_is_the_clis_run(session, tmp_path, name):
    duration = 0.2
    ref = _cli_run(name, tmp_path, duration)
    _load_as_the_studio_does(session, name)
    session.run_settings["duration"] = duration
    assert session.start(), session.messages
    wait_until(lambda: not session.computing, what="the run to finish")
    assert session.sim_status == "done"
    live = session.live  # its samples (LiveRun.trajectory() fails on a structure without strings)
    t, N = np.array(live.t), np.array(live.N_samples)
    every = int(round(ref.t[1] / live.dt))  # the CLI stores every output_dt, the studio every step
    assert np.allclose(t[::every], ref.t, atol=1e-12)
    assert np.abs(N[::every] - ref.N).max() < 1e-10
    raw = json.loads((ASSETS / name).read_text())
    s = session.structure
    if name == "tbar_free.json":  # starts displaced (the file's shape), then oscillates
        assert np.allclose(N[0].T, np.array(raw["initial_nodes"]), atol=1e-12)
        assert np.abs(N[:, 0] - N[0, 0]).max() > 0.05
    elif name == "double_pendulum.json":  # falls under gravity: the free end goes down
        g = np.array(raw["gravity"])
        drop = (N[-1] - N[0]).T @ g / np.linalg.norm(g)
        assert drop.max() > 0.05
    else:  # starts tilted: off the untilted reference
        assert np.allclose(N[0].T, np.array(raw["initial_nodes"]), atol=1e-9)
        assert np.abs(N[0] - s.N).max() > 1e-3


def test_restoring_an_autosave_brings_back_the_whole_scenario(session, tmp_path):
    from studio.app import Studio

    _load_as_the_studio_does(session, "double_pendulum.json")
    (found,) = read_autosaves(tmp_path)
    other = Session(MagicMock(), tmp_path / "other")
    try:
        clicked = []
        button = MagicMock()
        button.on_click = lambda fn: clicked.append(fn) or fn
        Studio._bind_restore(Context(other, MagicMock()), found, MagicMock(), button)
        clicked[0](None)  # the "Restore design 1" button
        assert other.scenario_dict() == session.scenario_dict()
        gravity = json.loads((ASSETS / "double_pendulum.json").read_text())["gravity"]
        assert json.loads(other.autosave_path.read_text())["gravity"] == gravity  # its own autosave, whole
    finally:
        other.close()
