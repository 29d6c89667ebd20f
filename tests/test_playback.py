"""A viewer's playback without a browser: a push (a spring pulling a node) acts on the run from the next
step, is recorded per sample and replays exactly (free response and closed loop, through a saved run
folder); stepping moves by one sample; loop returns to t = 0; the previous run is kept for its ghost; the
plots' CSV reads back as the numbers plotted. (tests/browser/test_playback.py drives the same in Chromium.)"""

from __future__ import annotations

import csv
import io

import numpy as np
import pytest

from structures import presets
from structures.dynamics import Dynamics
from structures.model import StructureError
from structures.simulate import LiveRun, Pull, Trajectory, initial_state
from studio.panels.plots import plot_csv
from studio.session import PUSH_HZ
from tests.browser.conftest import wait_until  # polls a condition; its timeout only bounds a hang
from tests.conftest import recording_session

DT = 0.01


def _free_run(s, forces=None) -> LiveRun:
    dyn = Dynamics(s)
    N0, Nd0 = initial_state(dyn, None, None, [])
    return LiveRun(dyn, None, N0, Nd0, DT, horizon=200, forces=forces)


def test_a_pull_is_the_spring_force_from_the_next_step_recorded_and_replayed_exactly():
    s = presets.build("dbar")  # free-floating: every node is free
    j = s.n - 1
    run = _free_run(s)
    run.advance(30)
    x_at_pull = run.N[:, j].copy()
    anchor = x_at_pull + np.array([0.5, 0.0, 0.0])
    run.set_pull(Pull(j, anchor, 40.0))
    run.advance(20)
    run.set_pull(None)
    run.advance(150)
    F = run.arrays()["push_force"]
    assert F.shape == (201, 3, s.n)
    pushed = np.flatnonzero(F.any(axis=(1, 2)))
    assert pushed.tolist() == list(range(30, 50))  # from the step after the pull, for as long as it was held
    # the spring's law at the sample it acts from: F = k (anchor - x_node), on that node alone
    assert np.allclose(F[30][:, j], 40.0 * np.array([0.5, 0.0, 0.0]), atol=1e-12)
    N = run.arrays()["N"]
    for m in pushed:
        assert np.allclose(F[m][:, j], 40.0 * (anchor - N[m][:, j]), atol=1e-12)
        assert not np.delete(F[m], j, axis=1).any()
    # the recorded force replayed gives the same run, bit for bit; without it the node is elsewhere
    replay = _free_run(s, forces=F)
    replay.advance(200)
    assert np.array_equal(replay.arrays()["N"], N)
    free = _free_run(s)
    free.advance(200)
    dx = N[-1][0, j] - free.arrays()["N"][-1][0, j]
    assert dx > 0.05  # pulled along +x, the node went that way


def test_a_pull_on_a_pinned_node_or_with_bad_figures_is_refused():
    s = presets.build("double-pendulum")  # pinned at n1
    pinned = s.pinned[0]
    run = _free_run(s)
    with pytest.raises(StructureError, match=rf"push: .*n{pinned + 1}.* is pinned"):
        run.set_pull(Pull(pinned, np.zeros(3), 1.0))
    with pytest.raises(StructureError, match="push: the stiffness must be a positive number of N/m"):
        Pull(0, np.zeros(3), float("nan"))
    with pytest.raises(StructureError, match="push: the anchor must be 3 finite coordinates"):
        Pull(0, np.array([0.0, np.inf, 0.0]), 1.0)
    with pytest.raises(StructureError, match=r"push_force: expected \(steps, 3, 3\)"):
        _free_run(s, forces=np.zeros((5, 3, 2)))


def test_a_pushed_closed_loop_saved_and_loaded_replays_the_same_states(tmp_path):
    from structures.control import Controller
    from structures.formats import control_from_dict

    s = presets.build("tbar", {"numbering": "rotated"})
    spec = control_from_dict({"objectives": [{"kind": "position", "nodes": [0, 1], "axes": "xy",
                                              "target": [[0.5, 0.5], [0.5, 0.5]], "psi": 3, "theta": 1}]}, s)
    dyn = Dynamics(s)
    N0, Nd0 = initial_state(dyn, None, None, [])
    run = LiveRun(dyn, Controller(dyn, spec), N0, Nd0, DT, horizon=80)
    run.advance(10)
    run.set_pull(Pull(2, run.N[:, 2] + [0.0, 0.3, 0.0], 25.0))
    run.advance(15)
    run.set_pull(None)
    run.advance(55)
    traj = run.trajectory()
    traj.save(tmp_path / "run")
    back = Trajectory.load(tmp_path / "run")
    assert np.array_equal(back.extra["push_force"], traj.extra["push_force"])
    again = LiveRun(dyn, Controller(dyn, spec), N0, Nd0, DT, horizon=80, forces=back.extra["push_force"])
    again.advance(80)
    assert np.allclose(again.arrays()["N"], back.N, rtol=0, atol=1e-12)
    plain = LiveRun(dyn, Controller(dyn, spec), N0, Nd0, DT, horizon=80)
    plain.advance(80)
    assert np.abs(plain.arrays()["N"] - back.N).max() > 1e-3  # the push did move it


@pytest.fixture
def session(server, tmp_path):
    sess = recording_session(server, tmp_path, presets.build("dbar"), None,
                             {"duration": 0.5, "dt": DT, "closed_loop": False})
    yield sess
    sess.close()


def test_step_moves_by_one_sample_and_loop_returns_to_the_start(session):
    session.start()
    wait_until(lambda: session.sim_status == "done", what="the run")
    session.pause()
    session.seek(0.2)
    k = session.frame_index()
    session.step_frame(1)
    assert session.frame_index() == k + 1 and session.play_t == pytest.approx((k + 1) * DT, abs=1e-12)
    session.step_frame(-1)
    session.step_frame(-1)
    assert session.frame_index() == k - 1 and not session.playing
    session.seek(0.0)
    session.step_frame(-1)
    assert session.frame_index() == 0  # not before the first sample
    session.seek(10.0)
    session.step_frame(1)
    assert session.frame_index() == len(session.live.t) - 1  # nor past the last
    session.loop = True
    session.seek(0.45)
    session.play()
    wait_until(lambda: session.play_t < 0.2, what="the playback to start again at t = 0")
    assert session.playing


def test_the_previous_run_is_kept_for_its_ghost(session):
    session.start()
    wait_until(lambda: session.sim_status == "done", what="the first run")
    first = session.live
    session.run_settings["initial_velocities"] = np.tile([[0.0], [0.5], [0.0]], (1, session.structure.n))
    session.start()
    wait_until(lambda: session.sim_status == "done", what="the second run")
    assert session.previous is first and session.live is not first
    session.seek(0.3)
    assert np.array_equal(session.previous_frame(), first.N_samples[30])
    session.set_design(presets.build("tbar"), None, "another design")
    assert session.previous_frame() is None  # the ghost belongs to the design it ran ...
    assert session.previous is None  # ... and is let go with it (a tab holds at most two runs)


def test_the_push_stiffness_follows_the_mass(session):
    light = session.structure
    k_light = session.push_stiffness()
    assert k_light == pytest.approx(light.total_mass * (2 * np.pi * PUSH_HZ) ** 2)
    session.set_design(light.replace(bar_mass=10 * light.bar_mass), None, "heavier bars")
    assert session.push_stiffness() == pytest.approx(10 * k_light)


def test_plot_csv_reads_back_as_the_numbers_plotted():
    t = np.array([0.0, 0.1, 0.2])
    y = np.array([1 / 3, -2e-17, np.nan])
    text = plot_csv(("t (s)", 'n4 "tip" (mm)'), (t, y))
    rows = list(csv.reader(io.StringIO(text)))
    assert rows[0] == ["t (s)", 'n4 "tip" (mm)']
    back = np.array(rows[1:], dtype=float)
    assert np.array_equal(back[:, 0], t) and back[0, 1] == 1 / 3 and back[1, 1] == -2e-17
    assert np.isnan(back[2, 1])


def test_a_push_needs_a_running_run_of_the_design_and_a_free_node(server, tmp_path):
    s = presets.build("double-pendulum")  # n1 pinned
    sess = recording_session(server, tmp_path, s, None, {"duration": 3.0, "dt": DT, "closed_loop": False})
    try:
        assert sess.pull(1, np.zeros(3), 10.0) is False  # no run yet: nothing to push
        sess.push_mode = True  # computed at the playback's pace: the run is still going below
        sess.start()
        wait_until(lambda: sess.computing and sess.live.steps > 0, what="the run under way")
        assert sess.pull(0, np.zeros(3), 10.0) is False
        title, body, error = sess.messages[-1]
        assert error and title == "push: refused" and "n1" in body and "pinned" in body
        assert sess.pull(2, np.array([1.0, 0.0, 0.0]), float("inf")) is False
        assert "stiffness must be a positive number" in sess.messages[-1][1]
        assert sess.live.pull is None  # nothing pulls after the refusals
        assert sess.pull(2, np.array([1.0, 0.0, 0.0]), 10.0) is True
        assert sess.live.pull.node == 2
        sess.release()
        assert sess.live.pull is None
    finally:
        sess.close()


def test_the_push_tool_paces_the_run_to_the_playback(session):
    from studio.session import PUSH_LEAD_S

    session.run_settings["duration"] = 5.0
    session.push_mode = True
    session.speed = 0.25
    session.start()
    leads = []

    def sample() -> bool:
        leads.append(session.computed_t() - session.play_t)
        return session.play_t > 0.5

    wait_until(sample, what="the playback under way")
    # never far ahead of the frame shown (at most one advance of 10 steps beyond the lead), so it still
    # computes: unpaced, the D-bar's 5 s take well under the 2 s the playback took to reach 0.5 s
    assert max(leads) <= PUSH_LEAD_S + 10 * DT + 1e-9
    assert session.computing and session.computed_t() < 1.0
