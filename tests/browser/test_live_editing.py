"""Live editing that keeps up, in real Chromium: the T_kD_1 sliders rebuild off the GUI thread and only for
the latest value, the edit gizmo never outlives a refused move or the design it belonged to, the member
fields show the selected member, the tension legend reads the range the strings are drawn over, and the
plots choose their node by label and label their ticks readably."""

from __future__ import annotations

import re
import threading

import numpy as np
import pytest

from .conftest import HANG_MS, wait_until

pytestmark = [
    pytest.mark.browser,
    pytest.mark.filterwarnings("ignore:Queued a .* on a closed connection:UserWarning"),
]


def _slider(tab, label: str):
    row = tab.page.get_by_text(label, exact=True).locator("xpath=ancestor::div[2]")
    return row.get_by_role("slider")


def _hold_builds(builder) -> tuple[threading.Event, list]:
    """Make ``builder``'s builds wait for the returned event (the real build runs once it is set), so a
    test can act while one is in progress; the list collects the parameters each build was given."""
    release, seen = threading.Event(), []
    make = builder.make

    def held(params):
        seen.append(dict(params))
        assert release.wait(120), "the test never released the build"
        return make(params)

    builder.make = held
    return release, seen


def _on_tkd1(tab):
    """Choose the T_kD_1 preset and wait until it is built and the builder idle: (session, page, builder)."""
    session, page = tab.session, tab.page
    builder = tab.app.contexts[tab.client_id].tkd1_builder
    tab.choose("Preset", "T_kD_1 (Sec. 4.1)")
    wait_until(lambda: session.structure.name.startswith("T2D1 (2D"), what="the T_kD_1 preset")
    wait_until(lambda: not builder.busy, what="the preset's build to finish")
    return session, page, builder


# ============================================================================ T_kD_1 rebuilds
def test_k_slider_builds_only_the_latest_value_off_the_gui_thread(open_tab):
    tab = open_tab()
    session, page, builder = _on_tkd1(tab)
    builds0, history0 = builder.builds, len(session.history)
    release, seen = _hold_builds(builder)

    tab.open_folder("T_kD_1 parameters")
    slider = _slider(tab, "k (stages)")
    slider.focus()
    for key in ["ArrowRight"] * 3 + ["ArrowLeft"] * 2:  # k 2 -> 5 -> 3, as fast as the keyboard goes
        page.keyboard.press(key)
    # the page says it is working, and a build is under way (held by the test)
    page.get_by_text(re.compile(r"^building T_kD_1 k=\d")).wait_for(timeout=HANG_MS)
    wait_until(lambda: len(seen) >= 1, what="a build to start")
    # the GUI stays responsive while it builds: another widget's change is handled meanwhile
    assert not session.edit_mode
    page.get_by_label("Edit mode (drag the selected node)").check()
    wait_until(lambda: session.edit_mode, what="the edit-mode checkbox handled during the build")
    assert session.structure.name.startswith("T2D1")  # still the old design: nothing applied yet
    release.set()
    wait_until(lambda: session.structure.name.startswith("T3D1 (2D"), what="the design of the final k = 3")
    wait_until(lambda: not builder.busy, what="the builds to settle")
    assert seen[-1]["k"] == 3
    # five key presses, few builds (the debounce gathers them; a build overtaken by newer keys is dropped),
    # and exactly one design change per applied build
    assert builder.builds - builds0 == len(seen) <= 3, seen
    assert len(session.history) - history0 == builder.builds - builds0 - builder.dropped
    n3 = session.structure.n
    wait_until(lambda: tab.node_positions().shape[0] == n3, what="the page to draw k = 3")
    page.get_by_text(re.compile(r"^building T_kD_1")).wait_for(state="hidden", timeout=HANG_MS)


def test_a_build_overtaken_by_another_design_is_dropped(open_tab):
    tab = open_tab()
    session, page, builder = _on_tkd1(tab)
    release, seen = _hold_builds(builder)
    tab.open_folder("T_kD_1 parameters")
    _slider(tab, "k (stages)").focus()
    page.keyboard.press("ArrowRight")
    wait_until(lambda: len(seen) == 1, what="the k = 3 build to start")
    tab.choose("Preset", "T-bar 2D (Sec. 2.8)")  # the user moves on while T_kD_1 k = 3 builds
    wait_until(lambda: session.structure.n == 4, what="the T-bar")
    dropped = builder.dropped
    release.set()
    wait_until(lambda: builder.dropped == dropped + 1, what="the stale build to be dropped")
    assert session.structure.n == 4 and not builder.busy  # the T-bar stays
    page.get_by_text(re.compile(r"^building T_kD_1")).wait_for(state="hidden", timeout=HANG_MS)


# ============================================================================ the edit gizmo
def _gizmo_position(tab) -> np.ndarray | None:
    p = tab.page.evaluate("""() => {
        const o = window.__viserMutable.nodeRefFromName['/edit/gizmo'];
        return o ? [o.position.x, o.position.y, o.position.z] : null;  // in the design's frame
    }""")
    return None if p is None else np.asarray(p, dtype=float)


def _drag_gizmo_x(tab, pixels: float = 120.0) -> None:
    """Drag the edit gizmo's x arrow by ``pixels`` along its screen direction."""
    c, tip = tab.to_pixels("/edit/gizmo", np.array([[0.0, 0, 0], [0.3, 0, 0]]))
    d = (tip - c) / np.linalg.norm(tip - c)
    grab = c + d * 0.75 * np.linalg.norm(tip - c) * (0.4 / 0.3) * 0.6  # on the arrow's shaft (scale 0.4)
    tab.page.mouse.move(*grab)
    tab.page.mouse.down()
    for f in np.linspace(0, 1, 12)[1:]:
        tab.page.mouse.move(*(grab + d * pixels * f))
    tab.page.mouse.up()


def _select_for_editing(tab, node: int) -> np.ndarray:
    """Select ``node``, turn edit mode on and wait for the gizmo on it; returns the node's position."""
    tab.click_node(node)
    cb = tab.page.get_by_label("Edit mode (drag the selected node)")
    if not cb.is_checked():
        cb.check()
    N0 = tab.session.structure.N[:, node].copy()
    wait_until(lambda: _gizmo_position(tab) is not None and np.allclose(_gizmo_position(tab), N0, atol=1e-6),
               what="the gizmo on the node")
    return N0


def test_a_refused_drag_puts_the_gizmo_back_and_design_changes_move_or_remove_it(open_tab):
    tab = open_tab()
    session, page = tab.session, tab.page
    # the arm with its deployment objective: a moved node leaves the preset's geometry, which the
    # objective's deployment model needs, so the move is refused
    node = 25
    N0 = _select_for_editing(tab, node)
    asked = []
    move = session.move_node
    session.move_node = lambda i, position: (asked.append(np.array(position)), move(i, position))[1]
    _drag_gizmo_x(tab)
    wait_until(lambda: asked, what="the drag to end")
    assert np.abs(asked[0] - N0).max() > 0.05  # the gizmo was dragged away ...
    assert np.array_equal(session.structure.N[:, node], N0) and len(session.history) == 0  # ... refused ...
    wait_until(lambda: _gizmo_position(tab) is not None and np.allclose(_gizmo_position(tab), N0, atol=1e-6),
               what="the gizmo back on the node after the refusal")  # ... and the gizmo is back on the node
    del session.move_node

    # another design: the gizmo belonged to the old one and goes
    tab.choose("Preset", "T-bar 3D (Sec. 4.2)")
    wait_until(lambda: session.structure.name != "" and session.structure.n != 29, what="the T-bar")
    wait_until(lambda: not tab.mounted("/edit/gizmo"), what="the gizmo to be removed")
    # an accepted move (no objectives): the node moves, and the gizmo sits on its new position
    node = next(i for i in range(session.structure.n) if i not in session.structure.pinned)
    N0 = _select_for_editing(tab, node)
    _drag_gizmo_x(tab)
    wait_until(lambda: not np.allclose(session.structure.N[:, node], N0), what="the node to move")
    N1 = session.structure.N[:, node].copy()
    wait_until(lambda: np.allclose(_gizmo_position(tab), N1, atol=1e-6), what="the gizmo on the moved node")
    # undo: the node goes back, and so does the gizmo (a design change it follows)
    page.get_by_role("button", name="undo", exact=True).click()
    wait_until(lambda: np.allclose(session.structure.N[:, node], N0), what="the undo")
    wait_until(lambda: np.allclose(_gizmo_position(tab), N0, atol=1e-6), what="the gizmo to follow the undo")


# ============================================================================ member properties
def _field(tab, label: str) -> float:
    return float(tab.page.get_by_label(label, exact=True).input_value())


def test_member_fields_show_the_selected_members_values(open_tab):
    tab = open_tab()
    session, page = tab.session, tab.page
    session.select_strings([1])
    assert session.set_member_properties(stiffness=123.5, damping=0.75)  # s2 differs from s1
    s = session.structure
    tab.open_folder("Member properties")

    def law_gamma(j: int) -> float:  # the string law at rest by hand: k max(L - rho, 0) / L (Eq. A.1)
        a, b = s.strings[j]
        L = float(np.linalg.norm(s.N[:, b] - s.N[:, a]))
        return s.stiffness[j] * max(L - s.rest_length[j], 0.0) / L

    for j in (0, 1):
        a, b = s.strings[j]
        tab.choose("Select string", f"s{j + 1}: {s.labels[a]}-{s.labels[b]}")
        wait_until(lambda: session.selected_strings == [j], what=f"s{j + 1} selected")
        wait_until(lambda: _field(tab, "stiffness k (N/m)") == pytest.approx(s.stiffness[j], abs=0.005),
                   what=f"s{j + 1}'s stiffness in the field")
        # shown to the fields' steps (0.01 N s/m, 0.1 mm, 0.001 N/m)
        assert _field(tab, "damping z (N s/m)") == pytest.approx(s.damping[j], abs=0.005)
        assert _field(tab, "rest length (m)") == pytest.approx(s.rest_length[j], abs=5e-5)
        assert _field(tab, "prestress gamma (N/m)") == pytest.approx(law_gamma(j), abs=5e-4)
        page.get_by_text(f"values of s{j + 1}", exact=False).first.wait_for(timeout=HANG_MS)
    assert s.stiffness[0] != 123.5  # the two strings showed different values

    # several strings: the first's values, and the panel says so
    session.select_strings([1, 0])
    page.get_by_text("the first of 2 selected strings", exact=False).first.wait_for(timeout=HANG_MS)
    assert _field(tab, "stiffness k (N/m)") == pytest.approx(123.5)
    # a bar: its mass and radius
    session.clear_selection()
    session.select_strings([])
    i = 3
    with session.lock:
        session.selected_bars = [i]
    assert session.set_member_properties(mass=2.25, radius=0.035)
    session.click_bar(0)  # two bars now: b4 first, then b1
    wait_until(lambda: _field(tab, "bar mass (kg)") == pytest.approx(2.25), what="b4's mass in the field")
    assert _field(tab, "bar radius (m)") == pytest.approx(0.035)
    page.get_by_text("b4 (the first of 2 selected bars)", exact=False).first.wait_for(timeout=HANG_MS)
    assert session.structure.bar_mass[0] != 2.25


# ============================================================================ tension legend
def test_the_legend_reads_the_range_the_strings_are_drawn_over(open_tab):
    tab = open_tab()
    s = tab.session.structure
    # the arm at rest, by hand: tension k max(L - rho, 0) (Eq. A.1)
    L = np.linalg.norm(s.N[:, s.strings[:, 1]] - s.N[:, s.strings[:, 0]], axis=0)
    T = s.stiffness * np.maximum(L - s.rest_length, 0.0)
    assert T.min() > 0 and T.max() > 2.0  # the report's case: a scale well beyond 1 N
    legend = tab.page.get_by_text(re.compile(r"^tension 0")).first
    legend.wait_for(timeout=HANG_MS)
    want = f"{T.max():.3g} N · strings drawn {T.min():.3g} to {T.max():.3g} N"
    wait_until(lambda: want in legend.inner_text(), what=f"the legend to read {want!r}")
    # and the strings are coloured over that same scale: the brightest is the one at the top of it
    from structures.export.colors import colormap
    from studio.scene import viser_rgb

    sent = tab.array("/design/strings", "colors", 3)[::2]
    assert np.array_equal(sent[int(np.argmax(T))], viser_rgb(colormap(np.array([1.0])))[0])


# ============================================================================ plots
_CHART_JS = """(title) => {
    const reg = (window.__viserTestpoints || {}).uplots || {};
    for (const {chart} of Object.values(reg)) {
        const t = chart.root.querySelector('.u-title');
        if (t && t.textContent === title) {
            return {data: chart.data.map((s) => Array.from(s)), labels: chart.series.map((s) => s.label),
                    ticks: chart.axes.map((a) => (a._values || []).map(String)),
                    x: [chart.scales.x.min, chart.scales.x.max]};
        }
    }
    return null;
}"""


def _chart(tab, title: str):
    return tab.page.evaluate(_CHART_JS, title)


def _options(tab, label: str) -> list[str]:
    tab.page.get_by_label(label, exact=True).click()
    names = [o.inner_text() for o in tab.page.get_by_role("option").all()]
    tab.page.keyboard.press("Escape")
    return names


def test_plots_choose_the_node_by_label_and_label_their_ticks(open_tab):
    tab = open_tab()
    session, page = tab.session, tab.page
    tab.open_folder("Plots")
    assert page.get_by_label("node", exact=True).input_value() == "n26"  # the arm's objective's last node
    # a 4-node T-bar: the choices are its labels, and the choice is reset to one of them
    tab.choose("Preset", "T-bar 2D (Sec. 2.8)")
    wait_until(lambda: session.structure.n == 4, what="the T-bar")
    wait_until(lambda: page.get_by_label("node", exact=True).input_value() == "n4", what="the reset choice")
    assert _options(tab, "node") == ["n1", "n2", "n3", "n4"]
    # back to the arm, run it: the plotted series is the chosen node's
    tab.choose("Preset", "T2D1 arm (Sec. 4.3)")
    wait_until(lambda: session.structure.n == 29, what="the arm")
    tab.button("Run (restart)").click()
    wait_until(lambda: session.computed_t() > 0.5, what="half a second of the run")
    tab.button("pause").click()
    s = session.structure

    def plotted(label: str):
        c = _chart(tab, "node coordinate")
        return c if c and c["labels"][1].startswith(label + " ") else None

    for label in ("n26", "n12"):
        tab.choose("node", label)
        c = wait_until(lambda: plotted(label), what=f"the plot of {label}")
        j = list(s.labels).index(label)
        live = session.live
        t = np.asarray(c["data"][0])
        k = np.searchsorted(np.asarray(live.t), t[-1])
        unit = re.search(r"\((\S*)m\)", c["labels"][1]).group(1)
        scale = {"": 1.0, "m": 1e3, "µ": 1e6, "k": 1e-3}[unit]
        assert c["data"][1][-1] == pytest.approx(live.N_samples[k][0, j] * scale, rel=1e-6, abs=1e-9)
    # readable ticks: the tracking error in an SI unit with distinct tick labels, the log residual by decades
    err = wait_until(lambda: _chart(tab, "tracking error"), what="the error plot")
    assert re.fullmatch(r"\|error\| \((m|mm|µm|nm)\)", err["labels"][1]), err["labels"]
    y_ticks = [v for v in err["ticks"][1] if v]
    assert len(y_ticks) >= 2 and len(set(y_ticks)) == len(y_ticks), y_ticks
    res = wait_until(lambda: _chart(tab, "residual (log)"), what="the residual plot")
    r_ticks = [v for v in res["ticks"][1] if v]
    assert len(r_ticks) >= 2 and len(set(r_ticks)) == len(r_ticks), r_ticks
    assert all(re.fullmatch(r"1e-?\d+", v) for v in r_ticks), r_ticks
    # every plot's time axis spans the run's 5 s (not what uPlot last auto-ranged, nor the samples so far)
    for title in ("node coordinate", "force densities over the strings", "tracking error", "residual (log)"):
        c = wait_until(lambda: _chart(tab, title), what=title)
        assert c["x"] == pytest.approx([0.0, 5.0]), (title, c["x"])
    # a new design empties the plots: no curve or unit of the arm's run is left on the T-bar
    tab.choose("Preset", "T-bar 2D (Sec. 2.8)")
    wait_until(lambda: session.structure.n == 4, what="the T-bar")
    for title, label in (("node coordinate", "node (m)"), ("force densities over the strings", "max (N/m)"),
                         ("tracking error", "|error| (m)")):
        wait_until(lambda: (c := _chart(tab, title)) and len(c["data"][0]) <= 1 and c["labels"][1] == label,
                   what=f"the {title} plot emptied")


def test_tkd1_widgets_show_for_tkd1_fit_k_to_the_dimension_and_a_refused_build_puts_them_back(open_tab):
    """The T_kD_1 parameters are shown only while the preset is T_kD_1; k runs to 5 in 2D (k = 6 has no rest
    lengths at the default stiffness) and to 6 in 3D; a build the preset refuses leaves the widgets on the
    design shown, not on the refused value."""
    from structures.model import StructureError

    tab = open_tab()
    session, page = tab.session, tab.page
    builder = tab.app.contexts[tab.client_id].tkd1_builder
    title = page.get_by_text("T_kD_1 parameters", exact=True)
    assert not title.is_visible()  # the arm: no T_kD_1 widgets
    tab.choose("Preset", "T_kD_1 (Sec. 4.1)")
    wait_until(lambda: session.structure.name.startswith("T2D1 (2D"), what="the T_kD_1 preset")
    title.wait_for(timeout=HANG_MS)
    tab.open_folder("T_kD_1 parameters")
    slider = _slider(tab, "k (stages)")
    wait_until(lambda: slider.get_attribute("aria-valuemax") == "5", what="k up to 5 in 2D")
    tab.choose("dimension", "3")
    wait_until(lambda: session.structure.name.startswith("T2D1 (3D"), what="the 3D T_kD_1")
    wait_until(lambda: slider.get_attribute("aria-valuemax") == "6", what="k up to 6 in 3D")
    wait_until(lambda: not builder.busy, what="the build to settle")
    shown = session.structure

    def refuse(params):
        raise StructureError(f"preset tkd1: k = {params['k']} refused by the test")

    builder.make = refuse
    slider.focus()
    page.keyboard.press("ArrowRight")  # k = 3: refused
    page.get_by_text(re.compile(r"k = 3 refused by the test")).first.wait_for(timeout=HANG_MS)
    wait_until(lambda: slider.get_attribute("aria-valuenow") == "2", what="the k slider back on the design's 2")
    wait_until(lambda: not builder.busy, what="the builder idle")
    assert session.structure is shown
    tab.choose("Preset", "T-bar 2D (Sec. 2.8)")
    wait_until(lambda: session.structure.n == 4, what="the T-bar")
    title.wait_for(state="hidden", timeout=HANG_MS)
