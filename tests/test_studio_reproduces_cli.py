"""The scenario saved from the studio reproduces the studio's run exactly from the CLI: a studio Session with
gravity, a node load and an initial velocity (set as the Loads panel sets them, through
``Session.set_run_fields``) and a closed-loop objective runs to its end in the studio's simulation thread
(``LiveRun``); its scenario (``Session.scenario_dict``, what "Save scenario" downloads) is written to a file,
``tensegrity simulate`` runs that file, and the arrays of both runs are compared bit for bit at every sample.

Bitwise is what the code paths allow: the studio and the CLI parse the same scenario (the file's JSON floats
round-trip exactly), project the same initial state (``simulate.initial_state``) and step the same compiled
RK4 kernel with the same controller step by step (``LiveRun`` in both); the studio only advances it in
batches of steps, which changes no arithmetic.
"""

from __future__ import annotations

import json
import time

import numpy as np
import pytest

from structures import presets
from structures.simulate import simulate
from studio.cli import main
from studio.panels.loads import perturbation_velocities

from tests.conftest import recording_session

HANG_S = 300.0  # s: a run that has not finished by then hangs (a loaded machine is slower, not failing)
#: the arrays compared: the state and force densities, and for a closed loop what the controller decided
STATE = ("t", "N", "Nd", "gamma")
CONTROL = ("gamma_command", "rest_length_command", "control_status", "reference")
GRAVITY = [0.0, -9.81, 0.0]  # m/s^2: the T-bar is planar (x-y)
LOAD = [0.4, -0.25, 0.0]  # N on n3
VELOCITY = [0.05, 0.02, 0.0]  # m/s of n2


def _finished(sess) -> None:
    end = time.monotonic() + HANG_S
    while sess.sim_status in ("idle", "computing") and sess.live is not None:
        assert time.monotonic() < end, f"the studio's run hangs at t = {sess.computed_t()} s"
        time.sleep(0.02)
    assert sess.sim_status == "done", (sess.sim_status, sess.messages)


def _cli_run(sess, tmp_path) -> tuple[dict, dict[str, np.ndarray]]:
    """Save the session's scenario as the studio does, run it with ``tensegrity simulate``; (the saved file's
    object, the run's arrays)."""
    saved = sess.scenario_dict()
    path = tmp_path / "scenario.json"
    path.write_text(json.dumps(saved, indent=1) + "\n")
    assert main(["simulate", str(path), "--out", str(tmp_path / "run"), "--quiet"]) == 0
    with np.load(tmp_path / "run" / "trajectory.npz") as z:
        return json.loads(path.read_text()), {k: z[k] for k in z.files}


def _assert_same(studio: dict[str, np.ndarray], cli: dict[str, np.ndarray], names: tuple[str, ...]) -> None:
    for name in names:
        a, b = studio[name], cli[name]
        assert a.shape == b.shape, (name, a.shape, b.shape)
        assert np.array_equal(a, b, equal_nan=a.dtype.kind == "f"), \
            f"{name}: differs by up to {np.nanmax(np.abs(a.astype(float) - b.astype(float)))}"


def _tbar_session(server, tmp_path):
    s = presets.build("tbar")
    sess = recording_session(server, tmp_path / "ws", s, None, {"duration": 0.6, "dt": 0.01, "closed_loop": True})
    W = np.zeros((3, s.n))
    W[:, 2] = LOAD
    V = np.zeros((3, s.n))
    V[:, 1] = VELOCITY
    assert sess.set_run_fields({"gravity": GRAVITY}, "gravity")
    assert sess.set_run_fields({"external_forces": W}, "load")
    assert sess.set_run_fields({"initial_velocities": V}, "velocity")
    return sess


def test_a_closed_loop_with_gravity_a_load_and_a_velocity_runs_the_same_from_the_saved_file(server, tmp_path):
    sess = _tbar_session(server, tmp_path)
    control = {"objectives": [{"kind": "position", "nodes": [0], "axes": "xy", "psi": 3.0, "theta": 1.0,
                               "target": [[-1.1, 0.1]], "trajectory": {"type": "minjerk", "duration": 0.4}}],
               "feedforward": True}
    try:
        assert sess.set_control(control)
        assert sess.start(), sess.messages
        _finished(sess)
        studio = sess.live.arrays()
        saved, cli = _cli_run(sess, tmp_path)
    finally:
        sess.close()
    # the file says what was set (0-based columns: n3's load, n2's velocity)
    assert saved["gravity"] == GRAVITY
    assert saved["external_forces"][2] == LOAD and not any(map(any, saved["external_forces"][:2]))
    assert saved["initial_velocities"][1] == VELOCITY
    assert saved["control"]["objectives"][0]["nodes"] == [0] and saved["integrator"] == "rk4"
    assert len(studio["t"]) == 61
    _assert_same(studio, cli, STATE + CONTROL)


def test_a_free_response_with_a_perturbation_runs_the_same_from_the_saved_file(server, tmp_path):
    sess = _tbar_session(server, tmp_path)
    s = sess.structure
    V = perturbation_velocities(s, "random", 0.03, seed=7)
    try:
        sess.run_settings["closed_loop"] = False  # the Simulation panel's "free response"
        assert sess.set_run_fields({"initial_velocities": V}, "perturbation")
        assert sess.start(), sess.messages
        _finished(sess)
        studio = sess.live.arrays()
        saved, cli = _cli_run(sess, tmp_path)
    finally:
        sess.close()
    assert "control" not in saved and saved["gravity"] == GRAVITY
    assert np.array_equal(np.array(saved["initial_velocities"]).T, V)
    _assert_same(studio, cli, STATE)
    # the comparison sees the loads: the same start without gravity and load ends elsewhere
    bare = simulate(s, duration=0.6, dt=0.01, initial_velocities=V)
    assert np.abs(bare.N[-1] - studio["N"][-1]).max() > 1e-3


@pytest.mark.parametrize("field, value, says", [
    ("gravity", [0.0, float("nan"), 0.0], "gravity: must be finite numbers"),
    ("external_forces", np.full((3, 2), 1.0), "external_forces: expected a (3, 4) matrix"),
    ("initial_velocities", "fast", "initial_velocities: expected numbers, got 'fast'"),
])
def test_a_bad_run_field_is_refused_in_one_line_and_changes_nothing(server, tmp_path, field, value, says):
    s = presets.build("tbar")
    sess = recording_session(server, tmp_path / "ws", s, None, {"duration": 1.0, "dt": 0.01})
    try:
        before, steps = dict(sess.run_settings), len(sess.history)
        assert not sess.set_run_fields({field: value}, "test")
        assert sess.run_settings.keys() == before.keys() and len(sess.history) == steps
        title, body, error = sess.messages[-1]
        assert error and says in body and "\n" not in body
    finally:
        sess.close()


CLEARANCE = ("clearance_min", "clearance_pair", "clearance_close_frame", "clearance_close_pair", "clearance_close")
AVOIDANCE = ("avoidance_rows", "avoidance_binding", "avoidance_yielded", "avoidance_lost", "avoidance_frame",
             "avoidance_pair", "avoidance_h", "avoidance_bound")


def test_the_clearance_record_and_the_avoidance_are_the_same_from_the_saved_file(server, tmp_path):
    """A session's clearance settings (thick strings, a wide margin) and avoidance options reach the saved file,
    and the studio's run record (what it saves and exports) equals the CLI's, clearance and barrier included."""
    sess = _tbar_session(server, tmp_path)
    control = {"objectives": [{"kind": "position", "nodes": [0], "axes": "xy", "psi": 3.0, "theta": 1.0,
                               "target": [[-0.6, 0.4]], "trajectory": {"type": "minjerk", "duration": 0.4}}],
               "avoidance": {"d_min": 0.05, "margin": 0.5, "rate": 20.0}}
    try:
        assert sess.set_clearance(string_radius=0.02, margin=0.6)
        assert sess.set_control(control)
        assert sess.start(), sess.messages
        _finished(sess)
        studio = sess.trajectory().arrays()
        saved, cli = _cli_run(sess, tmp_path)
    finally:
        sess.close()
    assert saved["clearance"]["string_radius"] == 0.02 and saved["clearance"]["margin"] == 0.6
    assert saved["control"]["avoidance"] == control["avoidance"]
    assert len(cli["clearance_close"]) and cli["avoidance_rows"].sum() > 0  # the case exercises both
    _assert_same(studio, cli, STATE + CONTROL + CLEARANCE + AVOIDANCE)
