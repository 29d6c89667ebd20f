"""The Analysis panel in real headless Chromium, on the 2D T-bar: Analyse runs off the GUI thread (a second
click is ignored, a result that finishes after a design change is dropped), shows the stability verdict and
the modes by frequency; Animate moves the page's nodes along a mode and, unticked, puts them back on the
design; a preset change clears the result; the JSON download is the analysis."""

from __future__ import annotations

import json
import threading

import numpy as np
import pytest

from .conftest import HANG_MS, wait_until

pytestmark = [
    pytest.mark.browser,
    pytest.mark.filterwarnings("ignore:Queued a .* on a closed connection:UserWarning"),
]

TBAR = "T-bar 2D (Sec. 2.8)"
VERDICT = "stable: lowest frequency 3.18 Hz"


def _tbar_analysed(open_tab):
    """A tab on the 2D T-bar with the Analysis folder open and Analyse done."""
    tab = open_tab()
    tab.choose("Preset", TBAR)
    wait_until(lambda: tab.session.structure.n == 4, what="the T-bar")
    tab.open_folder("Analysis")
    tab.button("Analyse").click()
    tab.page.get_by_text(VERDICT).wait_for(timeout=HANG_MS)
    return tab


def _shown(tab, text: str) -> int:
    return tab.page.get_by_text(text).count()


def test_analyse_lists_the_verdict_and_the_modes_and_downloads_the_report(open_tab, tmp_path):
    tab = _tbar_analysed(open_tab)
    page = tab.page
    assert _shown(tab, "zero modes: 6 (6 rigid-body, 0 mechanism)") == 1
    page.get_by_label("mode", exact=True).click()
    page.get_by_role("option", name="mode 7: 3.18 Hz", exact=True).wait_for(timeout=HANG_MS)
    assert page.get_by_role("option", name="mode 1: 0 Hz (rigid-body)", exact=True).count() == 1
    page.keyboard.press("Escape")
    with page.expect_download(timeout=HANG_MS) as dl:
        tab.button("Download analysis (JSON)").click()
    path = tmp_path / "analysis.json"
    dl.value.save_as(path)
    report = json.loads(path.read_text())
    assert report["stability"]["verdict"] == "stable"
    assert report["structure"]["nodes"] == 4 and report["structure"]["bars"] == 2
    assert abs(report["modes"]["frequencies_hz"][6] - 3.1831) < 1e-3
    assert report["sizing"]["bar_material"] == "aluminium_6061_t6"


def test_animate_moves_the_nodes_and_untick_puts_them_back(open_tab):
    tab = _tbar_analysed(open_tab)
    N = tab.session.structure.N.T
    tab.page.get_by_label("Animate mode", exact=True).check()
    (first,) = wait_until(lambda: [P for P in [tab.node_positions()] if np.abs(P - N).max() > 1e-3],
                          what="the nodes to move along the mode")
    wait_until(lambda: np.abs(tab.node_positions() - first).max() > 1e-3, what="a later frame of the mode")
    # the amplitude: a tenth of the design's size at most
    size = float(np.linalg.norm(N.max(axis=0) - N.min(axis=0)))
    assert np.abs(first - N).max() <= 0.1 * size + 1e-6
    tab.page.get_by_label("Animate mode", exact=True).uncheck()
    wait_until(lambda: np.allclose(tab.node_positions(), N, atol=1e-6), what="the design drawn again")
    for _ in range(10):  # and it stays there: no frame of the stopped animation lands later
        assert np.allclose(tab.node_positions(), N, atol=1e-6)
        tab.page.wait_for_timeout(100)


def test_a_preset_change_clears_the_result_and_stops_the_animation(open_tab):
    tab = _tbar_analysed(open_tab)
    tab.page.get_by_label("Animate mode", exact=True).check()
    N = tab.session.structure.N.T
    wait_until(lambda: np.abs(tab.node_positions() - N).max() > 1e-3, what="the animation")
    tab.choose("Preset", "D-bar 2D (Sec. 2.9)")
    wait_until(lambda: tab.session.structure.name.startswith("D-bar"), what="the D-bar")
    wait_until(lambda: _shown(tab, VERDICT) == 0, what="the verdict to go")
    assert not tab.page.get_by_label("Animate mode", exact=True).is_checked()
    assert tab.button("Download analysis (JSON)").is_disabled()
    D = tab.session.structure.N.T
    wait_until(lambda: tab.node_positions().shape == D.shape and np.allclose(tab.node_positions(), D, atol=1e-6),
               what="the D-bar drawn at rest")


def test_a_second_click_is_ignored_and_a_stale_result_is_dropped(open_tab, monkeypatch):
    import studio.panels.analysis as panel_module

    real, release, calls = panel_module.analyse_design, threading.Event(), []

    def held(*args, **kwargs):
        calls.append(args)
        release.wait(timeout=120)
        return real(*args, **kwargs)

    monkeypatch.setattr(panel_module, "analyse_design", held)
    tab = open_tab()
    tab.choose("Preset", TBAR)
    wait_until(lambda: tab.session.structure.n == 4, what="the T-bar")
    tab.open_folder("Analysis")
    tab.button("Analyse").click()
    tab.page.get_by_text("analysing: stability, modes").wait_for(timeout=HANG_MS)
    assert tab.button("Analyse").is_disabled()
    tab.button("Analyse").click(force=True)  # disabled in the page; the server ignores it as well
    assert len(calls) == 1
    tab.choose("Preset", "D-bar 2D (Sec. 2.9)")  # the design changes while the T-bar's analysis runs
    wait_until(lambda: tab.session.structure.name.startswith("D-bar"), what="the D-bar")
    release.set()
    wait_until(lambda: tab.button("Analyse").is_enabled(), what="the analysis to end")
    tab.page.get_by_text("not analysed yet").wait_for(timeout=HANG_MS)
    assert _shown(tab, VERDICT) == 0 and tab.button("Download analysis (JSON)").is_disabled()
    assert len(calls) == 1


def test_a_run_start_stops_the_animation(open_tab):
    tab = _tbar_analysed(open_tab)
    session = tab.session
    box = tab.page.get_by_label("Animate mode", exact=True)
    box.check()
    N = session.structure.N.T
    wait_until(lambda: np.abs(tab.node_positions() - N).max() > 1e-3, what="the animation")
    tab.button("Run (restart)").click()
    wait_until(lambda: session.playing, what="the run to play")
    wait_until(lambda: not box.is_checked(), what="the run to untick Animate mode")
    session.pause()  # a still frame of the run, not of the mode: the run's sample at the playback time
    wait_until(lambda: np.allclose(tab.node_positions(), session.live.N_samples[session.frame_index()].T, atol=1e-6),
               what="the run's frame drawn")
