"""Live editing without a browser: the rebuild worker builds only the latest request and drops stale ones,
the at-rest colour scale and the legend are one value, member fields and plot ticks are read from the
selection and the data (expected values written out by hand)."""

from __future__ import annotations

import threading

import numpy as np
import pytest

from structures import presets
from structures.export.colors import drawn_span
from studio.panels.edit import member_values
from studio.panels.plots import decade_ticks, node_labels, si_prefix
from studio.panels.simulate import legend_markdown
from studio.panels.structure import LatestBuilder
from tests.browser.conftest import wait_until
from tests.conftest import recording_session


@pytest.fixture
def session(server, tmp_path):
    s = recording_session(server, tmp_path, presets.build("tbar", {"dim": 2}))
    yield s
    s.close()


# ============================================================================ the rebuild worker
def _builder(session, gate: threading.Event | None = None, debounce: float = 0.05):
    built, applied, status, refused = [], [], [], []

    def make(params):
        built.append(params["x"])
        if gate is not None:
            assert gate.wait(60)
        if params["x"] < 0:
            raise ValueError("x: must not be negative")
        return params["x"]

    def apply(result):
        applied.append(result)
        session.design_version += 1  # what set_design does

    b = LatestBuilder(session, make, apply, status.append, refused.append, debounce=debounce)
    return b, built, applied, status, refused


def test_a_burst_of_requests_builds_once_the_latest(session):
    b, built, applied, status, _ = _builder(session, debounce=0.5)
    for x in range(20):  # within the debounce: one build, of the last
        b.request({"x": x}, f"x={x}")
    wait_until(lambda: applied and not b.busy, what="the build")
    assert built == [19] and applied == [19] and b.builds == 1 and b.dropped == 0
    assert status[0] == "building x=0 ..." and status[-1] == ""


def test_a_build_overtaken_by_newer_parameters_is_dropped(session):
    gate = threading.Event()
    b, built, applied, _, _ = _builder(session, gate)
    b.request({"x": 1}, "x=1")
    wait_until(lambda: built == [1], what="the first build to start")
    b.request({"x": 2}, "x=2")  # arrives while x=1 builds
    gate.set()
    wait_until(lambda: applied and not b.busy, what="the builds")
    assert built == [1, 2] and applied == [2] and b.dropped == 1


def test_a_build_overtaken_by_another_design_is_dropped(session):
    gate = threading.Event()
    b, built, applied, status, _ = _builder(session, gate)
    b.request({"x": 1}, "x=1")
    wait_until(lambda: built == [1], what="the build to start")
    session.set_design(presets.build("tbar", {"dim": 3}), None, "another preset")  # the user moves on
    gate.set()
    wait_until(lambda: b.dropped == 1, what="the stale build to be dropped")
    assert applied == [] and not b.busy and status[-1] == ""


def test_a_failed_build_is_refused_and_the_worker_lives_on(session):
    b, built, applied, _, refused = _builder(session)
    b.request({"x": -1}, "x=-1")
    wait_until(lambda: refused, what="the refusal")
    assert refused == ["x: must not be negative"] and applied == []
    b.request({"x": 3}, "x=3")
    wait_until(lambda: applied == [3], what="the next build")


# ============================================================================ legend and colour scale
def test_the_colour_scale_at_rest_is_the_legends(session):
    s = presets.build("t2d1-arm")
    assert session.set_design(s, None, "arm") is None
    L = np.linalg.norm(s.N[:, s.strings[:, 1]] - s.N[:, s.strings[:, 0]], axis=0)
    T = s.stiffness * np.maximum(L - s.rest_length, 0.0)  # Eq. A.1 by hand
    assert session.vmax == pytest.approx(T.max()) and T.max() > 1.0
    assert session.drawn_tensions == pytest.approx((T.min(), T.max()))
    text = legend_markdown(session.vmax, session.drawn_tensions)
    assert f"{T.max():.3g} N · strings drawn {T.min():.3g} to {T.max():.3g} N" in text


def test_drawn_span_counts_only_taut_strings():
    assert drawn_span(np.array([0.0, 0.25, 10.0, 0.0])) == (0.25, 10.0)
    assert drawn_span(np.zeros(3)) is None and drawn_span(None) is None and drawn_span(np.zeros(0)) is None


# ============================================================================ member fields
def test_member_values_are_the_first_selected_members():
    s = presets.build("tbar", {"dim": 2})
    s = s.replace(stiffness=np.array([10.0, 20.0, 30.0, 40.0])[: s.alpha], bar_mass=np.array([1.5, 2.5])[: s.beta])
    values, note = member_values(s, [1], [2, 0])
    a, b = s.strings[2]
    L = float(np.linalg.norm(s.N[:, b] - s.N[:, a]))
    assert values["stiffness"] == 30.0 and values["rest_length"] == s.rest_length[2]
    assert values["prestress"] == pytest.approx(30.0 * max(L - s.rest_length[2], 0.0) / L)
    assert values["mass"] == 2.5 and values["radius"] == s.bar_radius[1]
    assert "s3 (the first of 2 selected strings)" in note and "b2" in note
    assert member_values(s, [], []) == ({}, "")


# ============================================================================ plot ticks and node choices
def test_si_prefix_brings_the_data_into_one_to_a_thousand():
    assert si_prefix(np.array([2.4e-4, -1e-5])) == (1e6, "µ")  # 240 µm
    assert si_prefix(np.array([0.0012])) == (1e3, "m")
    assert si_prefix(np.array([3.5, np.nan])) == (1.0, "")
    assert si_prefix(np.array([8e7])) == (1e-6, "M")
    assert si_prefix(np.array([0.0, np.inf])) == (1.0, "")
    assert si_prefix(np.array([1e-13, -3e-14])) == (1.0, "")  # round-off (a planar design's y): no pico


def test_decade_ticks_are_distinct_powers_of_ten():
    rng, splits, labels = decade_ticks(np.array([3e-10, 2e-3, 0.0]))
    assert rng == (1e-10, 1e-2)
    assert labels == ["1e-10", "1e-8", "1e-6", "1e-4", "1e-2"]
    assert splits == pytest.approx([1e-10, 1e-8, 1e-6, 1e-4, 1e-2])
    rng, splits, labels = decade_ticks(np.array([2e-7, 5e-7]))
    assert rng == (1e-7, 1e-6) and labels == ["1e-7", "1e-6"]


def test_node_choices_are_the_designs_labels():
    s = presets.build("tbar", {"dim": 2})
    assert node_labels(s) == ["n1", "n2", "n3", "n4"]
    assert node_labels(s.replace(labels=("a", "b", "a", "c"))) == ["n1", "n2", "n3", "n4"]  # not distinct
