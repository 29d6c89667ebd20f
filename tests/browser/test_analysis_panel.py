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


def _expected_utilisation(s, radius_m: float):
    """The T-bar's utilisations as built (library: strength.check on strength.as_built) under its prestress
    (the free T-bar carries no gravity: nothing is pinned), with the panel's default materials."""
    from structures import strength

    bars, strings = strength.as_built(s, "aluminium_6061_t6", "dyneema_sk75", radius_m)
    return strength.check(s, None, bars, strings)


def test_members_coloured_by_utilisation_with_a_legend_and_a_readout(open_tab, tmp_path):
    from structures.export.colors import BAR, utilisation_colors, viser_rgb

    tab = open_tab()
    tab.choose("Preset", TBAR)
    wait_until(lambda: tab.session.structure.n == 4, what="the T-bar")
    tab.open_folder("Analysis")
    page = tab.page
    tab.button("Analyse").click()
    page.get_by_text(VERDICT).wait_for(timeout=HANG_MS)
    s = tab.session.structure
    r = _expected_utilisation(s, 0.010)  # the panel's default: 10 mm where the design gives no radius
    page.get_by_text("as built (no load").wait_for(timeout=HANG_MS)
    colour = page.get_by_label("Colour members by utilisation", exact=True)
    colour.check()
    page.get_by_text("over 1: fails").wait_for(timeout=HANG_MS)  # the legend
    page.get_by_text("members drawn in the Analysis or Diagnostics panel's colours").wait_for(timeout=HANG_MS)
    want_bars = viser_rgb(utilisation_colors(r.bar_utilisation)).astype(float)
    want_strings = viser_rgb(utilisation_colors(r.string_utilisation)).astype(float)
    wait_until(lambda: np.array_equal(tab.array("/design/bars", "batched_colors", 3), want_bars),
               what="the bars in their utilisation colours")
    strings_drawn = tab.array("/design/strings", "colors", 3)[::2]  # two vertices a segment
    assert np.array_equal(strings_drawn, want_strings)
    assert not np.array_equal(want_bars, viser_rgb(np.tile(BAR, (s.beta, 1))).astype(float))  # a real change

    with tab.session.lock:
        tab.session.click_bar(0)
    line = f"b1: {abs(r.forces.bar_force[0]):.4g} N compression"
    page.get_by_text(line).wait_for(timeout=HANG_MS)
    assert page.get_by_text(f"utilisation {r.bar_utilisation[0]:.3g}").count() >= 1

    with page.expect_download(timeout=HANG_MS) as dl:
        tab.button("Download analysis (CSV)").click()
    path = tmp_path / "analysis.csv"
    dl.value.save_as(path)
    import csv

    rows = {row["member"]: row for row in csv.DictReader(path.open())}
    assert set(rows) == {f"b{i + 1}" for i in range(s.beta)} | {f"s{j + 1}" for j in range(s.alpha)}
    assert float(rows["b1"]["utilisation"]) == pytest.approx(r.bar_utilisation[0], rel=1e-12)

    colour.uncheck()
    wait_until(lambda: np.array_equal(tab.array("/design/bars", "batched_colors", 3)[1:],
                                      viser_rgb(np.tile(BAR, (s.beta - 1, 1))).astype(float)),
               what="the bars grey again")
    assert page.get_by_text("over 1: fails").count() == 0
    page.get_by_text("tension 0").first.wait_for(timeout=HANG_MS)  # the Simulation legend reads tension again


def test_a_user_material_is_offered_and_used(open_tab, tmp_path):
    tab = _tbar_analysed(open_tab)
    page = tab.page
    tab.open_folder("New material")
    # viser 1.1's text input is not tied to its label (the label's htmlFor names another id): find it by value
    (name,) = wait_until(lambda: [b for b in page.locator("input").all()
                                  if b.input_value() == "my_material"], what="the material's name field")
    name.fill("test_rod")
    for label, value in (("density (kg/m^3)", 4000), ("Young's modulus (GPa)", 100),
                         ("yield strength (MPa, 0: none)", 500), ("breaking strength (MPa)", 600)):
        box = page.get_by_label(label, exact=True)
        box.fill(str(value))
        box.press("Enter")
    fields = tab.app.contexts[tab.client_id].analysis_panel.material_fields
    wait_until(lambda: (fields["name"].value, fields["density"].value, fields["modulus"].value,
                        fields["yield_"].value, fields["breaking"].value) == ("test_rod", 4000, 100, 500, 600),
               what="the fields to arrive")
    tab.button("Add material").click()
    page.get_by_text("test_rod added").wait_for(timeout=HANG_MS)
    tab.choose("bar material", "test_rod")
    tab.button("Analyse").click()
    wait_until(lambda: tab.button("Analyse").is_enabled() and tab.button("Download analysis (JSON)").is_enabled(),
               what="the analysis")
    page.get_by_text("bars test\\_rod").or_(page.get_by_text("bars test_rod")).first.wait_for(timeout=HANG_MS)
    with page.expect_download(timeout=HANG_MS) as dl:
        tab.button("Download analysis (JSON)").click()
    path = tmp_path / "analysis.json"
    dl.value.save_as(path)
    report = json.loads(path.read_text())
    assert report["sizing"]["bar_material"] == "test_rod"
    # the sizing used its figures: a yielding bar's radius sqrt(SF |P| / (pi sigma_y)), a buckling one
    # (4 SF P L^2 / (pi^3 E))^(1/4): either way the larger, with E = 100 GPa and sigma_y = 500 MPa
    import math

    P = report["forces"]["bar_force_N"][0]
    L = float(tab.session.structure.bar_lengths[0])
    r_y = math.sqrt(2.0 * abs(P) / (math.pi * 500e6))
    r_b = (4 * 2.0 * P * L ** 2 / (math.pi ** 3 * 100e9)) ** 0.25 if P > 0 else 0.0
    assert report["sizing"]["bar_radius_m"][0] == pytest.approx(max(r_y, r_b), rel=1e-9)


def test_a_re_analysis_keeps_the_chosen_mode_and_changed_inputs_are_flagged(open_tab):
    tab = _tbar_analysed(open_tab)
    page = tab.page
    panel = tab.app.contexts[tab.client_id].analysis_panel
    # the last mode, not the default (the lowest non-zero one, mode 7)
    label = wait_until(lambda: list(panel.options)[-1:], what="the modes listed")[0]
    assert panel.modes.value != label
    tab.choose("mode", label)
    wait_until(lambda: panel.modes.value == label, what="the mode chosen")
    changed = "inputs changed since (materials, safety factor, gravity or bar radius)"
    assert _shown(tab, changed) == 0
    box = page.get_by_label("safety factor", exact=True)
    box.fill("3")
    box.press("Enter")
    # the masses shown were sized at safety factor 2: the status line says they no longer match the fields
    page.get_by_text(changed, exact=False).wait_for(timeout=HANG_MS)
    box.fill("2")
    box.press("Enter")
    wait_until(lambda: _shown(tab, changed) == 0, what="the note to go with the inputs back as analysed")
    tab.page.get_by_label("gravity", exact=True).check()
    page.get_by_text(changed, exact=False).wait_for(timeout=HANG_MS)
    tab.button("Analyse").click()
    wait_until(lambda: _shown(tab, changed) == 0 and tab.button("Analyse").is_enabled(),
               what="the re-analysis with the new inputs")
    # gravity on the free T-bar: nothing pinned carries it, so the sizing is refused (the re-analysis ran)
    page.get_by_text("sizing refused: load: nothing is pinned", exact=False).wait_for(timeout=HANG_MS)
    assert panel.modes.value == label  # the re-analysis kept the user's mode


def test_an_animated_mode_keeps_the_targets_and_the_utilisation_colours(open_tab):
    """The default arm has its deployment targets drawn; animating a mode keeps them (and the members'
    utilisation colours when they are on), as any still frame of the design does."""
    tab = open_tab()
    page = tab.page
    wait_until(lambda: tab.mounted("/design/targets"), what="the arm's targets")
    tab.open_folder("Analysis")
    tab.button("Analyse").click()
    page.get_by_text("analysed in").wait_for(timeout=HANG_MS)
    page.get_by_label("Colour members by utilisation", exact=True).check()
    from structures.export.colors import viser_rgb

    wait_until(lambda: tab.session.rest_member_colors() is not None, what="the utilisation colours")
    want = viser_rgb(tab.session.rest_member_colors().bars).astype(float)
    wait_until(lambda: np.array_equal(tab.array("/design/bars", "batched_colors", 3), want),
               what="the page to draw them")
    coloured = want
    N = tab.session.structure.N.T
    page.get_by_label("Animate mode", exact=True).check()
    wait_until(lambda: np.abs(tab.node_positions() - N).max() > 1e-3, what="the animation")
    for _ in range(5):  # frames of the animation: targets still there, colours unchanged
        assert tab.mounted("/design/targets")
        assert np.array_equal(tab.array("/design/bars", "batched_colors", 3), coloured)
        page.wait_for_timeout(100)


def test_a_self_stress_mode_takes_over_the_colours_and_the_box_unticks(open_tab):
    """Two panels colour members: a self-stress mode chosen while utilisation colours are on replaces them
    and unticks the Analysis box — and that untick leaves the mode's colours alone."""
    import re

    tab = open_tab()
    page, session = tab.page, tab.session
    tab.open_folder("Analysis")
    tab.button("Analyse").click()
    page.get_by_text("analysed in").wait_for(timeout=HANG_MS)
    box = page.get_by_label("Colour members by utilisation", exact=True)
    box.check()
    wait_until(lambda: session.rest_member_colors() is not None, what="the utilisation colours")
    utilisation = session.rest_member_colors()
    tab.button("Check (diagnostics)").click()
    page.get_by_text(re.compile(r"self-stress modes: 11 ")).wait_for(timeout=HANG_MS)
    tab.choose("self-stress mode", "mode 1 of 11")
    wait_until(lambda: not box.is_checked(), what="the Analysis box to untick")
    mode = session.rest_member_colors()
    assert mode is not None and mode is not utilisation
    for _ in range(5):  # the untick did not clear the mode's colours
        assert session.rest_member_colors() is mode
        page.wait_for_timeout(100)
