"""The Loads and start panel's pure parts (loads, arrows, perturbations, a dragged tip) and the session's
run-field changes (``Session.set_run_fields``: checked as a file's fields, one undoable step each)."""

from __future__ import annotations

import numpy as np
import pytest

from structures import presets
from structures.analysis import modes
from structures.model import StructureError
from studio.panels.loads import (arrow_points, arrow_scale, dragged_force, loaded_nodes, loads_text,
                                 perturbation_velocities, perturbed_nodes, start_text, with_load)
from tests.conftest import recording_session


def test_loads_are_set_per_node_and_none_when_all_are_removed():
    W = with_load(None, 4, [1, 3], np.array([0.0, -2.0, 0.0]))
    assert W[:, 1].tolist() == W[:, 3].tolist() == [0.0, -2.0, 0.0] and not W[:, [0, 2]].any()
    assert loaded_nodes(W) == [1, 3]
    W2 = with_load(W, 4, [1], np.zeros(3))
    assert loaded_nodes(W2) == [3] and W[:, 1].tolist() == [0.0, -2.0, 0.0]  # the given matrix is kept
    assert with_load(W2, 4, [3], np.zeros(3)) is None  # no load left: the format's default


def test_arrows_start_at_the_nodes_and_the_largest_is_a_quarter_of_the_design():
    N = np.array([[0.0, 2.0, 0.0], [0.0, 0.0, 1.0], [0.0, 0.0, 0.0]])
    W = np.zeros((3, 3))
    W[:, 1] = [0.0, 0.0, -4.0]
    W[:, 2] = [2.0, 0.0, 0.0]
    scale = arrow_scale(W, 2.0)  # m/N
    assert scale == pytest.approx(0.25 * 2.0 / 4.0)
    pts = arrow_points(N, W, scale)
    assert pts.shape == (2, 2, 3)
    assert pts[0].tolist() == [[2.0, 0.0, 0.0], [2.0, 0.0, -0.5]] and pts[1].tolist() == [[0.0, 1.0, 0.0],
                                                                                          [0.25, 1.0, 0.0]]
    assert arrow_scale(None, 2.0) == 0.0 and arrow_points(N, None, 0.0).shape == (0, 2, 3)
    text = loads_text(W, ("n1", "n2", "n3"), scale)
    assert "n2: [0, 0, -4] N" in text and "n3: [2, 0, 0] N" in text and "1 N is drawn 0.125 m long" in text


def test_a_dragged_tip_gives_the_force_without_the_gizmos_round_off():
    F = dragged_force(np.array([1.0, -0.35, 7e-48]), np.array([1.0, 0.0, 0.0]), 0.5)
    assert F.tolist() == [0.0, -0.7, 0.0]


def test_a_random_perturbation_is_seeded_in_plane_on_the_constraints_and_scaled():
    s = presets.build("tbar")
    V = perturbation_velocities(s, "random", 0.02, seed=3)
    assert np.array_equal(V, perturbation_velocities(s, "random", 0.02, seed=3))  # the seed fixes it
    assert not np.allclose(V, perturbation_velocities(s, "random", 0.02, seed=4))
    assert np.linalg.norm(V, axis=0).max() == pytest.approx(0.02) and not V[2].any()  # planar: in its plane
    for a, b in s.bars:  # the bars keep their lengths: d/dt |b|^2 = 2 b . b' = 0
        assert abs(np.dot(s.N[:, b] - s.N[:, a], V[:, b] - V[:, a])) < 1e-12
    p = presets.build("double-pendulum")
    assert not perturbation_velocities(p, "random", 0.1, seed=0)[:, list(p.pinned)].any()  # pins stay


def test_a_mode_perturbation_moves_along_that_mode():
    s = presets.build("tbar")
    m = modes(s)
    k = int(np.flatnonzero(m.frequencies_hz > 0)[0])  # the lowest vibration (not a rigid motion)
    V = perturbation_velocities(s, "mode", 0.05, mode=k + 1)
    phi = m.shapes[k]
    assert np.allclose(V, phi * 0.05 / np.linalg.norm(phi, axis=0).max(), atol=1e-15)


@pytest.mark.parametrize("kwargs, says", [
    ({"kind": "random", "speed": float("nan")}, "perturbation speed: must be a positive number of m/s"),
    ({"kind": "random", "speed": 0.0}, "perturbation speed: must be a positive number of m/s"),
    ({"kind": "random", "speed": 0.1, "seed": -1}, "perturbation seed: must be a whole number >= 0"),
    ({"kind": "mode", "speed": 0.1, "mode": 99}, "perturbation mode: must be 1 to "),
    ({"kind": "wiggle", "speed": 0.1}, "perturbation: unknown kind 'wiggle'"),
])
def test_a_bad_perturbation_is_refused_in_one_line(kwargs, says):
    with pytest.raises(StructureError) as e:
        perturbation_velocities(presets.build("tbar"), **kwargs)
    assert str(e.value).startswith(says) and "\n" not in str(e.value)


def test_the_start_is_stated_by_label():
    s = presets.build("tbar")
    V = np.zeros((3, 4))
    assert start_text(s, None, None) == "start: at rest" == start_text(s, s.N, V)
    V[:, 2] = [0.0, 0.3, 0.4]
    assert start_text(s, None, V) == "start: initial velocities on n3 (largest 0.5 m/s)"
    N0 = np.array(s.N)
    N0[:, 1] += [0.0, 0.0, 0.02]
    assert start_text(s, N0, V, "how") == ("start: offset from the reference shape on n2 (largest 0.02 m); "
                                           "initial velocities on n3 (largest 0.5 m/s) · how")


def test_a_position_perturbation_keeps_the_bars_and_the_pins():
    p = presets.build("double-pendulum")
    N0 = perturbed_nodes(p, "random", 0.05, seed=2)
    assert np.array_equal(N0[:, list(p.pinned)], p.N[:, list(p.pinned)])
    lengths = np.linalg.norm(N0[:, p.bars[:, 1]] - N0[:, p.bars[:, 0]], axis=0)
    assert np.allclose(lengths, p.bar_lengths, rtol=1e-12, atol=0)
    moved = np.linalg.norm(N0 - p.N, axis=0).max()
    assert 0.045 < moved <= 0.0501 and not N0[2].any()  # about the offset asked (first order), in the plane
    assert np.array_equal(N0, perturbed_nodes(p, "random", 0.05, seed=2))
    with pytest.raises(StructureError, match=r"^perturbation offset: must be a positive number of m, got -1"):
        perturbed_nodes(p, "random", -1.0)


def test_run_fields_are_undoable_steps_and_a_no_change_is_none(server, tmp_path):
    sess = recording_session(server, tmp_path, presets.build("tbar"), None, {"duration": 1.0, "dt": 0.01})
    try:
        version = sess.design_version
        assert sess.set_run_fields({"gravity": [0.0, -9.81, 0.0]}, "gravity")
        assert sess.run_settings["gravity"].tolist() == [0.0, -9.81, 0.0] and sess.design_version == version + 1
        with pytest.raises(ValueError):  # kept read-only: an undo snapshot shares it
            sess.run_settings["gravity"][1] = 0.0
        steps = len(sess.history)
        assert sess.set_run_fields({"gravity": np.array([0.0, -9.81, 0.0])}, "gravity")  # the same: no step
        assert len(sess.history) == steps
        assert sess.scenario_dict()["gravity"] == [0.0, -9.81, 0.0]
        assert sess.undo() and "gravity" not in sess.run_settings and "gravity" not in sess.scenario_dict()
        assert sess.redo() and sess.run_settings["gravity"].tolist() == [0.0, -9.81, 0.0]
        assert sess.set_run_fields({"gravity": None}, "gravity off") and "gravity" not in sess.run_settings
        with pytest.raises(ValueError):
            sess.set_run_fields({"duration": 2.0}, "not a scenario field kept here")
    finally:
        sess.close()


def test_the_integrator_is_checked_against_the_closed_loop_and_noted(server, tmp_path):
    control = {"objectives": [{"kind": "position", "nodes": [0], "axes": "xy", "target": [[-1.0, 0.0]],
                               "trajectory": {"type": "hold"}}]}
    sess = recording_session(server, tmp_path, presets.build("tbar"), control,
                             {"duration": 0.05, "dt": 0.01, "closed_loop": True})
    try:
        assert not sess.set_run_fields({"integrator": "dop853"}, "integrator")
        title, body, error = sess.messages[-1]
        assert error and "integrator: closed-loop runs (a control section) use rk4" in body and "\n" not in body
        assert "integrator" not in sess.run_settings
        sess.run_settings["closed_loop"] = False  # free response: dop853 is the file's to run
        assert sess.set_run_fields({"integrator": "dop853", "rtol": 1e-8}, "integrator")
        assert sess.scenario_dict()["integrator"] == "dop853" and sess.scenario_dict()["rtol"] == 1e-8
        assert sess.start()
        assert any("the studio steps with rk4" in body for _, body, _ in sess.messages)
    finally:
        sess.close()
