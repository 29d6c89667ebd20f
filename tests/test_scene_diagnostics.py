"""Diagnostics in the scene without a browser: the rows a Check marks (node, axis), the self-stress colour
map, the suggestions as one-click fixes, the add-node tool's geometry and refusals, and ``Session.add_nodes``
(one undoable edit that grows the scenario's node fields)."""

from __future__ import annotations

import html
import types

import numpy as np
import pytest

from structures import formats, presets
from structures.diagnostics import diagnose
from studio import overlays
from studio.panels import diagnostics as panel
from studio.panels import nodes
from tests.conftest import recording_session

HOLD_N3 = {"objectives": [{"kind": "position", "nodes": [2], "axes": "xy", "target": [[0.5, 0.5]],
                           "trajectory": {"type": "hold"}}]}


@pytest.fixture(scope="module")
def dbar_check():
    """Sec. 3.8's D-bar pinned at n1 without its anchors, n3 held at (0.5, 0.5): y(n3) cannot be met."""
    s = presets.build("dbar", {"pinned": [0]})
    spec = formats.control_from_dict(HOLD_N3, s, source="test")
    return s, spec, diagnose(s, spec, suggest=True, max_candidates=400)


def test_the_rows_a_check_marks_are_the_unmet_ones_at_their_node_along_their_axis(dbar_check):
    s, spec, d = dbar_check
    assert d.unmet == ["y(n3)"] and [d.row_labels[i] for i in d.unmet_rows] == d.unmet
    nodes, dirs = overlays.row_geometry(spec, s.N)
    assert nodes.tolist() == [2, 2] and dirs.tolist() == [[1, 0, 0], [0, 1, 0]]  # x(n3), y(n3)
    marks = overlays.row_marks(d, spec, s.N)
    assert marks.nodes.tolist() == [2] and marks.unmet.tolist() == [True]
    assert marks.positions.tolist() == [[1.0, 0.0, 0.0]]  # n3 of the D-bar (Fig. 3.7): x = 1 m
    assert marks.directions.tolist() == [[0.0, 1.0, 0.0]]
    assert marks.colors.tolist() == [overlays.UNMET.tolist()]


def test_redundant_rows_name_the_rows_of_each_combination():
    """The arm's 25 deployment rows have 4 redundant combinations; each names exactly the rows it lists."""
    from studio.session import arm_control

    s = presets.build("t2d1-arm", {})
    spec = formats.control_from_dict(arm_control(), s, source="test")
    d = diagnose(s, spec, suggest=False)
    assert len(d.redundant_rows) == len(d.redundant) == 4
    for rows, text in zip(d.redundant_rows, d.redundant):
        named = {d.row_labels[r] for r in rows}
        assert all(lab in text for lab in named)
        assert text.count(")") == len(rows)  # one term per row, each ending with ")" as "x(n5)" does
    marks = overlays.row_marks(d, spec, s.N)
    assert not marks.unmet.any() and len(marks.nodes) == len({r for rows in d.redundant_rows for r in rows})
    # the panel's text counts the 11 self-stresses but leaves their 46 entries to the mode dropdown
    lines = html.unescape(panel.check_text(d)).split("  \n")
    assert "self-stresses (gamma causing no motion): 11" in lines, lines
    assert not any(x.startswith("  s1 ") or x.startswith("s1 ") for x in lines)
    assert len([x for x in d.lines() if x.startswith("  s")]) == 4  # what it leaves out: 4 of them listed


def test_the_self_stress_map_is_blue_grey_red():
    c = overlays.stress_colors(np.array([1.0, -1.0, 0.0, 0.5]))
    assert c.tolist() == [[178, 24, 43], [33, 102, 172], [200, 200, 200], [189, 112, 122]]
    assert overlays.stress_colors(np.array([-2.0, 4.0]))[1].tolist() == [178, 24, 43]  # scaled by the largest
    s = presets.build("tbar", {})
    mc = overlays.stress_member_colors(s, np.ones(s.alpha))
    assert mc.bars.shape == (s.beta, 3) and (mc.bars == mc.bars[0]).all()


def test_a_mode_reads_by_string_labels_largest_first():
    text = panel.mode_text(np.array([0.25, 0.0, -1.0]))
    assert text.endswith("2 strings: s3 -1, s1 +0.25")


def test_suggestions_become_one_click_fixes(dbar_check):
    s, _, d = dbar_check
    fixes = panel.fixes_of(d, tuple(s.labels))
    assert not d.suggestions and fixes  # no string between existing nodes helps: anchors (Sec. 3.8)
    assert fixes[0].label == "Add pinned anchor at (0, 2, 0) from n4"
    assert fixes[0].anchors == ((3, (0.0, 2.0, 0.0)),) and fixes[0].string is None
    s2 = presets.build("dbar", {"pinned": [0], "anchors": [[2, -1], [2, 1]]})
    d2 = diagnose(s2, formats.control_from_dict(HOLD_N3, s2, source="test"), max_candidates=400)
    f2 = panel.fixes_of(d2, tuple(s2.labels))
    assert "Add string n2-n5" in [f.label for f in f2] and f2[0].string is not None
    assert panel.counts_text(d2).startswith("unmet rows: 1 · redundant combinations: 1 · self-stress modes: ")


def test_a_click_ray_meets_the_plane_ahead_only():
    assert nodes.ray_plane((0, 0, 5), (1, 0, -1), 0.0).tolist() == [5.0, 0.0, 0.0]
    assert nodes.ray_plane((0, 0, 5), (1, 0, -1), 2.0).tolist() == [3.0, 0.0, 2.0]
    assert nodes.ray_plane((0, 0, 5), (1, 0, 0), 0.0) is None  # parallel
    assert nodes.ray_plane((0, 0, 5), (0, 0, 1), 0.0) is None  # the plane is behind the camera
    assert nodes.ray_plane((0, 0, float("nan")), (0, 0, -1), 0.0) is None
    s = presets.build("dbar", {})
    assert nodes.design_plane_z(s) == 0.0
    assert nodes.placement_refusal(s, np.array([2.0, 2.0, 0.0])) is None
    why = nodes.placement_refusal(s, np.array([1e6, 0.0, 0.0]))
    assert why.startswith("position: 1e+06 m from the design's centre, more than 100 times its size")


@pytest.fixture
def session(server, tmp_path):
    s = presets.build("dbar", {"pinned": [0]})
    sess = recording_session(server, tmp_path, s, HOLD_N3,
                             {"duration": 1.0, "dt": 0.01, "closed_loop": True, "initial_nodes": s.N})
    yield sess
    sess.close()


def test_add_nodes_is_one_undoable_edit_that_grows_the_node_fields(session):
    before = session.structure
    assert session.add_nodes(np.array([[0.0, 2.0, 0.0]]), pinned=True, string_from=[3], what="anchor")
    s = session.structure
    assert s.n == 5 and 4 in s.pinned and s.labels[4] == "n5"
    assert s.strings[-1].tolist() == [3, 4] and s.rest_length[-1] == pytest.approx(1.0)  # n4 (0, 1) to (0, 2)
    assert session.run_settings["initial_nodes"].shape == (3, 5)
    assert session.run_settings["initial_nodes"][:, 4].tolist() == [0.0, 2.0, 0.0]
    assert not [m for m in session.messages if m[2]]  # no error shown
    assert session.undo() and session.structure is before
    assert session.run_settings["initial_nodes"].shape == (3, 4)


def test_a_free_node_needs_a_mass_and_a_far_one_is_refused(session):
    before = session.structure
    assert not session.add_nodes(np.array([[3.0, 3.0, 0.0]]), pinned=False, node_mass=0.0)
    assert session.structure is before
    assert "free node with no mass" in session.messages[-1][1] and session.messages[-1][2]
    assert session.add_nodes(np.array([[3.0, 3.0, 0.0]]), pinned=False, node_mass=0.5)
    assert session.structure.node_mass[4] == 0.5 and 4 not in session.structure.pinned
    form = types.SimpleNamespace(pinned=types.SimpleNamespace(value=True), mass=types.SimpleNamespace(value=0.5))
    n = session.structure.n
    assert not nodes._add(form, session, np.array([0.0, 1e9, 0.0]))
    assert session.structure.n == n and session.messages[-1][0] == "add node: refused"


def test_a_suggestion_made_for_an_older_design_is_refused(session):
    """A fix button clicked after the design changed (a click racing the listener that removes the buttons)
    must not join nodes of the old numbering: refused, with a message, nothing changed."""
    fix = panel.Fix("Add pinned anchor at (0, 2, 0) from n4", anchors=((3, (0.0, 2.0, 0.0)),))
    version = session.design_version
    assert session.add_nodes(np.array([[5.0, 5.0, 0.0]]), pinned=True)  # the design changes
    before = session.structure
    assert not panel._apply_fix(session, fix, version)
    assert session.structure is before and session.messages[-1] == (
        fix.label, "the design changed since the Check: run Check again", True)
    assert panel._apply_fix(session, fix, session.design_version)  # made for this design: applied
    assert session.structure.n == before.n + 1 and session.structure.strings[-1].tolist() == [3, before.n]
