"""The studio's Session without a browser: edits through validation, undo/redo, autosave and restore,
runs in the background thread. (tests/browser/ drives the same through real Chromium.)"""

from __future__ import annotations

import json

import numpy as np
import pytest

from structures import presets
from studio.session import AUTOSAVE_DIR, Session
from tests.conftest import recording_session
from tests.browser.conftest import wait_until  # polls a condition; its timeout only bounds a hang


@pytest.fixture
def session(server, tmp_path):
    sess = recording_session(server, tmp_path, presets.build("tbar", {"numbering": "rotated"}),
                             {"objectives": [{"kind": "position", "nodes": [0, 1], "axes": "xy",
                                              "target": [[0.5, 0.5], [0.5, 0.5]], "psi": 3, "theta": 1}]},
                             {"duration": 2.0, "dt": 0.01, "closed_loop": True})
    yield sess
    sess.close()


def test_edit_that_breaks_the_objectives_is_refused(session):
    """Pinning a node an objective moves would make the objectives invalid: refused, with the reason."""
    s0 = session.structure
    session.click_node(1)
    assert session.toggle_pin() is False
    assert session.structure is s0
    assert "node index 1 (n2) is pinned and cannot be moved" in session.messages[-1][1]


def test_add_string_pin_delete_undo_redo(session):
    s0 = session.structure
    session.click_node(0)
    session.click_node(2)
    assert session.add_member("string")
    assert session.structure.alpha == s0.alpha + 1
    assert tuple(session.structure.strings[-1]) == (0, 2)
    assert session.structure.rest_length[-1] == pytest.approx(2.0)  # tension-free at its length
    session.click_node(3)
    assert session.toggle_pin() and session.structure.pinned == (3,)
    session.select_strings([0])
    assert session.delete_selected() and session.structure.alpha == s0.alpha
    assert session.undo() and session.structure.alpha == s0.alpha + 1
    assert session.undo() and session.structure.pinned == ()
    assert session.redo() and session.structure.pinned == (3,)


def test_invalid_edit_is_refused_and_the_design_kept(session):
    s0 = session.structure
    session.click_node(0)
    session.click_node(2)
    assert session.add_member("bar") is False  # a bar 0-2 already exists: duplicate
    assert session.structure is s0
    title, body, error = session.messages[-1]
    assert error and "refused" in title and "duplicates bars[0]" in body


def test_autosave_after_every_edit_and_restore(session, tmp_path):
    session.click_node(2)
    session.toggle_pin()
    assert session.autosave_path.parent == tmp_path / AUTOSAVE_DIR  # the session's own file
    saved = json.loads(session.autosave_path.read_text())
    assert saved["format"] == "tensegrity-scenario/1" and saved["structure"]["pinned"] == [2]
    assert not [p for p in session.autosave_path.parent.iterdir() if ".tmp" in p.name]  # no temporary left
    restored = Session.read_autosave(tmp_path)
    assert restored is not None and restored[0].pinned == (2,) and restored[1]["objectives"][0]["nodes"] == [0, 1]
    session.autosave_path.write_text("{ broken")
    assert Session.read_autosave(tmp_path) is None  # a broken autosave is ignored, not a crash


def test_run_computes_in_the_background_and_plays(session):
    assert session.start()
    wait_until(lambda: not session.computing, what="the run to finish")
    assert session.sim_status == "done"
    assert session.computed_t() == pytest.approx(2.0)
    traj = session.trajectory()
    assert traj.extra["residual"].max() <= 1e-9 and not np.any(traj.extra["control_status"])
    session.pause()
    session.seek(1.0)
    assert session.frame_index() == 100
    assert "solver ok" in session.status_line()


def test_refused_objectives_keep_the_old_ones(session):
    old = session.control
    assert not session.set_control({"objectives": [{"kind": "position", "nodes": [9], "axes": "x",
                                                    "target": [[0.0]]}]})
    assert session.control == old
    assert "out of range" in session.messages[-1][1]


def test_infeasible_steps_are_flagged_on_the_timeline(session):
    """gamma_max 0.2 N/m makes the T-bar manoeuvre infeasible at times: the timeline gets '!' marks there."""
    from studio.panels.simulate import flagged_marks

    control = dict(session.control, bounds={"gamma_max": 0.2})
    assert session.set_control(control)
    assert session.start()
    wait_until(lambda: not session.computing, what="the run to finish")
    assert session.sim_status == "done"
    codes = np.array(session.live.control_status)
    assert (codes == 1).any()
    marks = flagged_marks(session)
    first = session.live.t[int(np.argmax(codes == 1))]
    assert 1 <= len(marks) <= 12 and marks[0] == (round(first, 2), "!")
    assert "infeasible step(s)" in session.status_line()


def test_the_ghost_of_a_deployment_is_the_deployed_shape(server, tmp_path):
    """A deployment objective sets only the nodes' x; the ghost shows where the whole arm goes: x as the
    objective's references at the end, and a shape whose bars keep their lengths (the kinematic model of Sec.
    4.3 is rigid in its bars), with the end node at x1 = 7 m — not the stowed arm stretched along x."""
    from studio.session import arm_control

    s = presets.build("t2d1-arm")
    sess = recording_session(server, tmp_path, s, arm_control(), {"duration": 5.0, "dt": 0.01, "closed_loop": True})
    try:
        ref = sess.rest_reference()
        spec = sess.control_spec()
        (o,) = spec.objectives
        free = list(o.nodes)
        assert np.allclose(ref[0, free], np.asarray(o.reference(5.0)[0], dtype=float)[0], atol=1e-9)
        assert np.isclose(ref[0, free].max(), 7.0)
        ghost = np.where(np.isfinite(ref), ref, s.N)  # what the scene draws
        L = np.linalg.norm(ghost[:, s.bars[:, 1]] - ghost[:, s.bars[:, 0]], axis=0)
        assert np.allclose(L, s.bar_lengths, rtol=1e-9)  # a stretched stowed arm would change them
        assert np.abs(ghost[1:, free] - s.N[1:, free]).max() > 0.1  # y, z moved too
    finally:
        sess.close()


def test_member_colours_apply_at_rest_to_their_design_only(session):
    """Member colours (the Analysis panel's utilisation) replace bar grey and the tension colours at rest,
    and are dropped as soon as the design is another one."""
    from structures.export.colors import BAR, tension_colors, viser_rgb
    from studio.scene import MemberColors

    s = session.structure
    bars = np.tile(np.array([10, 20, 30], np.uint8), (s.beta, 1))
    strings = np.tile(np.array([40, 50, 60], np.uint8), (s.alpha, 1))
    session.set_member_colors(MemberColors(bars, strings))
    assert np.array_equal(session.view.bars.batched_colors, viser_rgb(bars))
    assert np.array_equal(session.view.strings.colors[:, 0], viser_rgb(strings))
    session.click_node(0)
    session.click_node(2)
    assert session.add_member("string")  # another design: its own colours again
    assert session.rest_member_colors() is None
    assert np.array_equal(session.view.bars.batched_colors, viser_rgb(np.tile(BAR, (s.beta, 1))))
    t = session.structure
    from structures import strings as string_law
    expected = viser_rgb(tension_colors(string_law.static_tensions(t, t.N), session.vmax))
    expected[-1] = viser_rgb(np.array([[255, 196, 0]], np.uint8))[0]  # the new string is selected
    assert np.array_equal(session.view.strings.colors[:, 0], expected)
