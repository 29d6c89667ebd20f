"""A scenario file loads whole in real Chromium: the page draws it where it starts, shows its name and
description, runs it as the CLI does (the T-bar oscillates, the pendulum falls) and saves it back whole."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from structures import formats

from .conftest import HANG_MS, wait_until

pytestmark = [
    pytest.mark.browser,
    pytest.mark.filterwarnings("ignore:Queued a .* on a closed connection:UserWarning"),
]

ASSETS = Path(__file__).resolve().parents[2] / "assets"


def test_a_scenario_file_loads_runs_and_saves_whole(open_tab, tmp_path):
    tab = open_tab()
    page, session = tab.page, tab.session
    raw = json.loads((ASSETS / "tbar_free.json").read_text())
    start = np.array(raw["initial_nodes"], dtype=float)  # (n, 3): the bar moved left by 0.5 m

    tab.choose("Preset", "file: tbar_free.json")
    wait_until(lambda: session.structure.n == 4, what="the T-bar to load")
    # drawn where the scenario starts, not at the reference shape; its name and description shown
    wait_until(lambda: tab.node_positions().shape == start.shape
               and np.allclose(tab.node_positions(), start, atol=1e-6), what="the page to draw the start")
    assert np.abs(start - session.structure.N.T).max() > 0.4
    page.get_by_text("T-bar free response", exact=False).first.wait_for(timeout=HANG_MS)
    page.get_by_text("oscillate at about 3.73 Hz", exact=False).first.wait_for(timeout=HANG_MS)

    # saved back whole: the download is the file's scenario
    with page.expect_download(timeout=HANG_MS) as dl:
        tab.button("Save JSON").click()
    path = tmp_path / "saved.json"
    dl.value.save_as(path)
    saved = json.loads(path.read_text())
    assert saved["initial_nodes"] == raw["initial_nodes"] and saved["name"] == raw["name"]
    assert saved == formats.scenario_to_dict(formats.load_scenario(ASSETS / "tbar_free.json"))

    tab.button("Run (restart)").click()
    wait_until(lambda: session.live is not None and session.play_t > 0.05, what="the run to play")
    x0 = start[:, 0]
    wait_until(lambda: np.abs(tab.node_positions()[:, 0] - x0).max() > 0.05, what="the T-bar to move on the page")

    # the double pendulum keeps its gravity: it falls on the page
    g = np.array(json.loads((ASSETS / "double_pendulum.json").read_text())["gravity"], dtype=float)
    tab.choose("Preset", "file: double_pendulum.json")
    wait_until(lambda: session.structure.beta == 2 and session.structure.alpha == 0, what="the pendulum to load")
    wait_until(lambda: tab.node_positions().shape[0] == session.structure.n, what="the pendulum drawn")
    P0 = tab.node_positions()
    tab.button("Run (restart)").click()
    wait_until(lambda: ((tab.node_positions() - P0) @ (g / np.linalg.norm(g))).max() > 0.05,
               what="the pendulum to fall on the page")


def test_run_keeps_the_loaded_scenarios_step(open_tab):
    tab = open_tab()
    session = tab.session
    tab.choose("Preset", "file: tbar_free.json")
    wait_until(lambda: session.structure.n == 4, what="the T-bar to load")
    assert session.run_settings["dt"] == 0.001  # the file's step, loaded
    tab.button("Run (restart)").click()
    wait_until(lambda: session.live is not None, what="the run to start")
    assert session.live.dt == 0.001
