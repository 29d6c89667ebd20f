"""The scenario's "control" section -> ControlSpec (structures.formats.control_from_dict): what it builds,
the references' start and shape, exact round trips, the assets, and every error message."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from structures.control import ControlSpec, Objective
from structures.formats import (
    build_preset,
    control_from_dict,
    load_scenario,
    save_scenario,
    scenario_from_dict,
)
from structures.model import StructureError

ASSETS = Path(__file__).resolve().parents[1] / "assets"
CONTROL_ASSETS = ["tbar_control.json", "tbar_control_thesis_numbering.json", "dbar_control.json",
                  "t2d1_deploy.json", "t2d1_deploy_thesis.json"]
DBAR_PARAMS = {"pinned": [0], "anchors": [[2, -1], [2, 1]], "extra_strings": [[1, 4], [3, 5]]}
DEL = object()


@pytest.fixture(scope="module")
def structures():
    """The structures the cases use, built once (the arm's prestress takes a moment)."""
    return {"tbar": build_preset("tbar", {"numbering": "rotated"}), "dbar": build_preset("dbar", DBAR_PARAMS),
            "arm": build_preset("t2d1-arm"), "pendulum": build_preset("double-pendulum"),
            "slack": build_preset("tbar", {"stiffness": 0})}


def obj(**kw) -> dict:
    """A T-bar position objective (nodes 0 and 1 to (0.5, 0.5)) with fields replaced (DEL removes one)."""
    o = {"kind": "position", "nodes": [0, 1], "axes": "xy", "target": [[0.5, 0.5], [0.5, 0.5]]}
    o.update(kw)
    return {k: v for k, v in o.items() if v is not DEL}


def ctl(*objs, **kw) -> dict:
    d = {"objectives": list(objs) or [obj()]}
    d.update(kw)
    return d


def deploy(kind="position", **trajectory) -> dict:
    """A deployment objective on the x of every free node of the arm."""
    return ctl(obj(kind=kind, nodes="free", axes="x", target=DEL, trajectory={"type": "deployment", **trajectory}))


def scenario(control, structure=None, **fields) -> dict:
    d = {"format": "tensegrity-scenario/1", "structure": structure or {"preset": "tbar", "params": {"numbering":
         "rotated"}}, "duration": 1.0, "dt": 0.01, "control": control}
    d.update(fields)
    return d


# ====================================================================== what it builds

def test_tbar_section_builds_the_thesis_objective(structures):
    s = structures["tbar"]
    spec = control_from_dict(ctl(obj(psi=3, theta=1)), s, s.N, "x.json")
    assert isinstance(spec, ControlSpec) and len(spec.objectives) == 1
    o = spec.objectives[0]
    assert isinstance(o, Objective)
    assert (o.kind, o.nodes, o.axes, o.weight) == ("position", (0, 1), "xy", 1.0)
    np.testing.assert_array_equal(o.psi, 3 * np.eye(2))
    np.testing.assert_array_equal(o.theta, np.eye(2))
    Y, Yd, Ydd = o.reference(4.0)
    np.testing.assert_array_equal(Y, np.full((2, 2), 0.5))
    assert not Yd.any() and not Ydd.any()
    assert (spec.gamma_min, spec.gamma_max, spec.cost, spec.gamma_ref) == (0.0, None, "l2", None)
    assert (spec.feedforward, spec.mode, spec.epsilon, spec.actuation) == (True, "exact", 1e-9, "gamma")


def test_target_rows_are_nodes_so_ybar_is_its_transpose(structures):
    s = structures["tbar"]
    spec = control_from_dict(ctl(obj(target=[[0.1, 0.2], [0.3, 0.4]])), s)
    Y = spec.objectives[0].reference(0.0)[0]
    assert Y.shape == (2, 2)  # (j axes, h nodes)
    np.testing.assert_array_equal(Y, [[0.1, 0.3], [0.2, 0.4]])


def test_moving_references_start_at_the_initial_state(structures):
    s = structures["tbar"]
    N0 = np.array(s.N)
    N0[0] -= 0.25  # shifted left
    Nd0 = np.zeros_like(N0)
    Nd0[1, 2] = 0.3
    spec = control_from_dict(ctl(obj(nodes=[2, 0], axes="yx", target=[[1, 2], [3, 4]],
                                     trajectory={"type": "minjerk", "duration": 2.0}),
                                 obj(kind="velocity", nodes=[2], axes="y", target=[[0.0]],
                                     trajectory={"type": "ramp", "duration": 1.0})),
                             s, N0, "x.json", initial_velocities=Nd0)
    pos, vel = spec.objectives
    np.testing.assert_array_equal(pos.reference(0.0)[0], N0[np.ix_([1, 0], [2, 0])])
    np.testing.assert_allclose(pos.reference(2.0)[0], [[1, 3], [2, 4]])
    np.testing.assert_array_equal(vel.reference(0.0)[0], [[0.3]])
    np.testing.assert_array_equal(vel.reference(1.0)[0], [[0.0]])


def test_gains_defaults_overrides_diagonals_and_matrices(structures):
    s = structures["tbar"]
    spec = control_from_dict(ctl(obj(), obj(psi=[2, 5]), obj(theta=[[2, 1], [0, 2]]),
                                 obj(kind="velocity", target=[[0, 0], [0, 0]]),
                                 obj(kind="acceleration", target=[[0, 0], [0, 0]], weight=2.5),
                                 gains={"psi": 4, "theta": 7}), s)
    a, b, c, v, acc = spec.objectives
    np.testing.assert_array_equal(a.psi, 4 * np.eye(2))
    np.testing.assert_array_equal(a.theta, 7 * np.eye(2))
    np.testing.assert_array_equal(b.psi, np.diag([2.0, 5.0]))
    np.testing.assert_array_equal(c.theta, [[2, 1], [0, 2]])
    np.testing.assert_array_equal(v.psi, 4 * np.eye(2))
    assert acc.weight == 2.5 and acc.kind == "acceleration"


def test_free_nodes_bounds_and_options(structures):
    s = structures["dbar"]  # nodes 0, 4, 5 pinned
    spec = control_from_dict(ctl(obj(nodes="free", axes="x", target=[[0], [0.5], [0]]),
                                 bounds={"gamma_min": [0, 0, 0.5, 0.5], "gamma_max": 10},
                                 cost="l2-ref", gamma_ref=1.5, feedforward=False, mode="soft", epsilon=1e-6,
                                 actuation="rest_length"), s)
    assert spec.objectives[0].nodes == (1, 2, 3)
    np.testing.assert_array_equal(spec.gamma_min, [0, 0, 0.5, 0.5])
    assert spec.gamma_max == 10.0 and spec.gamma_ref == 1.5
    assert (spec.cost, spec.feedforward, spec.mode, spec.epsilon, spec.actuation) == \
        ("l2-ref", False, "soft", 1e-6, "rest_length")
    lo, hi = spec.bounds(s.alpha)
    assert lo.tolist() == [0, 0, 0.5, 0.5] and hi.tolist() == [10] * 4


def test_nulls_mean_defaults(structures):
    s = structures["tbar"]
    spec = control_from_dict(ctl(obj(trajectory=None, psi=None, weight=None), gains=None, bounds={"gamma_max": None},
                                 cost=None, feedforward=None), s)
    assert spec.gamma_max is None and spec.cost == "l2" and spec.feedforward is True
    np.testing.assert_array_equal(spec.objectives[0].psi, np.eye(2))


def test_arm_deployment_follows_the_kinematic_model(structures):
    from structures.trajectories import arm_deployment_reference

    s = structures["arm"]
    spec = control_from_dict(ctl(obj(nodes="free", axes="x", target=DEL, psi=20, theta=30,
                                     trajectory={"type": "deployment", "profile": "half-cosine", "x1": 7,
                                                 "duration": 3, "hold": 2})), s, s.N)
    o = spec.objectives[0]
    free = [int(i) for i in s.free]
    assert len(free) == 25 and o.nodes == tuple(free) and o.axes == "x"
    model = arm_deployment_reference(s, profile="half-cosine", x1=7.0, T=3.0, hold=2.0)
    for t in (0.0, 1.2, 3.0, 4.5):
        Y, Yd, Ydd = o.reference(t)
        N, Nd, Ndd = model(t)
        assert Y.shape == (1, 25)
        np.testing.assert_allclose(Y, N[[0]][:, free], atol=1e-15)
        np.testing.assert_allclose(Yd, Nd[[0]][:, free], atol=1e-15)
        np.testing.assert_allclose(Ydd, Ndd[[0]][:, free], atol=1e-15)
    np.testing.assert_allclose(o.reference(0.0)[0], s.N[[0]][:, free], atol=1e-12)  # starts stowed
    assert o.reference(5.0)[0][0, free.index(22)] == pytest.approx(7.0)  # n23 deployed


def test_source_prefixes_every_message(structures):
    with pytest.raises(StructureError, match=r"^arm\.json: control\.objectives\[0\]\.axes: "):
        control_from_dict(ctl(obj(axes="xx")), structures["tbar"], None, "arm.json")


# ====================================================================== scenarios

def test_scenario_parses_control_and_keeps_the_raw_section(tmp_path):
    raw = ctl(obj(psi=3, theta=[1, 1]), gains={"psi": 1}, bounds={"gamma_min": 0, "gamma_max": None}, cost="l2")
    sc = scenario_from_dict(scenario(raw), tmp_path, "run.json")
    assert sc.control == raw
    assert isinstance(sc.control_spec, ControlSpec)
    assert sc.simulate_kwargs()["control"] is sc.control_spec
    save_scenario(sc, tmp_path / "again.json")
    back = load_scenario(tmp_path / "again.json")
    assert back.control == raw
    assert json.loads((tmp_path / "again.json").read_text())["control"] == raw
    np.testing.assert_array_equal(back.control_spec.objectives[0].psi, 3 * np.eye(2))


def test_scenario_without_control_has_no_spec(tmp_path):
    sc = scenario_from_dict(scenario(None), tmp_path, "run.json")
    assert sc.control is None and sc.control_spec is None and sc.simulate_kwargs()["control"] is None


def test_scenario_start_is_its_initial_nodes_and_replace_reparses(tmp_path):
    N0 = [[1, 0, 0], [-0.25, 1, 0], [-1, 0, 0], [-0.25, -1, 0]]  # the vertical bar moved left
    raw = ctl(obj(nodes=[1], axes="x", target=[[0.5]], trajectory={"type": "ramp", "duration": 1}))
    sc = scenario_from_dict(scenario(raw, initial_nodes=N0), tmp_path, "run.json")
    assert sc.control_spec.objectives[0].reference(0.0)[0].tolist() == [[-0.25]]
    longer = sc.replace(duration=2.0)
    assert longer.control_spec is sc.control_spec
    moved = sc.replace(initial_nodes=None)
    assert moved.control_spec is not sc.control_spec
    assert moved.control_spec.objectives[0].reference(0.0)[0].tolist() == [[0.0]]
    spec = sc.control_spec
    assert sc.replace(initial_nodes=None, control_spec=spec).control_spec is spec
    assert sc.replace(control=None).control_spec is None


def test_scenario_control_errors_name_the_file(tmp_path):
    path = tmp_path / "arm.json"
    path.write_text(json.dumps(scenario(ctl(obj(), obj(), obj(axes="xx")))))
    with pytest.raises(StructureError) as info:
        load_scenario(path)
    assert str(info.value) == f"{path}: control.objectives[2].axes: expected distinct letters from 'xyz', got 'xx'"


def test_closed_loop_scenarios_need_rk4(tmp_path):
    with pytest.raises(StructureError) as info:
        scenario_from_dict(scenario(ctl(), integrator="dop853"), tmp_path, "run.json")
    assert str(info.value) == ("run.json: integrator: closed-loop runs (a control section) use rk4, the controller "
                               "acting once per step; got 'dop853'")


def test_control_with_a_non_json_value_is_still_reported_as_such(tmp_path):
    with pytest.raises(StructureError) as info:
        scenario_from_dict(scenario(ctl(epsilon=float("nan"))), tmp_path, "run.json")
    assert str(info.value) == ("run.json: control.epsilon: must be a finite number, got NaN (JSON files may not hold "
                               "NaN or Infinity)")


@pytest.mark.parametrize("name", CONTROL_ASSETS)
def test_control_assets_load(name):
    sc = load_scenario(ASSETS / name)
    assert sc.control_spec is not None and sc.integrator == "rk4" and sc.dt == 0.01
    assert sc.description and sc.name


def test_control_assets_say_what_the_thesis_says():
    tbar = load_scenario(ASSETS / "tbar_control.json")
    o = tbar.control_spec.objectives[0]
    assert tbar.duration == 10.0 and o.nodes == (0, 1) and o.axes == "xy"
    assert tbar.structure.N[:2, 0].tolist() == [1.0, 0.0]  # rotated numbering: n1 = (1, 0)
    np.testing.assert_array_equal(o.psi, 3 * np.eye(2))
    np.testing.assert_array_equal(o.theta, np.eye(2))
    assert set(tbar.structure.stiffness) == {100.0} and set(tbar.structure.damping) == {0.0}
    thesis = load_scenario(ASSETS / "tbar_control_thesis_numbering.json")
    assert thesis.structure.N[:2, 0].tolist() == [-1.0, 0.0]
    assert thesis.control == tbar.control
    dbar = load_scenario(ASSETS / "dbar_control.json")
    s = dbar.structure
    assert s.pinned == (0, 4, 5) and s.alpha == 4 and dbar.duration == 10.0
    for string, anchor in ((2, 4), (3, 5)):  # horizontal, from n2 and n4 to the anchors right of the D-bar
        a, b = s.strings[string]
        assert b == anchor and s.N[1, a] == s.N[1, b] and s.N[0, b] == 2.0
    assert dbar.control_spec.objectives[0].nodes == (2,)
    ff = load_scenario(ASSETS / "t2d1_deploy.json")
    fb = load_scenario(ASSETS / "t2d1_deploy_thesis.json")
    assert ff.control_spec.feedforward is True and fb.control_spec.feedforward is False
    for sc in (ff, fb):
        o = sc.control_spec.objectives[0]
        assert sc.duration == 5.0 and len(o.nodes) == 25 and o.axes == "x"
        np.testing.assert_array_equal(o.psi, 20 * np.eye(25))
        np.testing.assert_array_equal(o.theta, 30 * np.eye(25))


# ====================================================================== every error message

ERRORS = [
    # (id, structure, control section, exact message after "x.json: ")
    ("not an object", "tbar", [1],
     'control: expected an object like {"objectives": [...]}, got a list'),
    ("unknown control key", "tbar", ctl(gain=1),
     "unknown field 'gain' in control (known: objectives, gains, bounds, cost, gamma_ref, feedforward, mode, "
     'epsilon, actuation, robust, avoidance)'),
    ("missing objectives", "tbar", {"cost": "l2"},
     "missing field 'objectives' in control"),
    ("empty objectives", "tbar", {"objectives": []},
     'control.objectives: needs at least one objective'),
    ("objectives not a list", "tbar", {"objectives": {"kind": "position"}},
     'control.objectives: expected a list of objectives, got an object'),
    ("objective not an object", "tbar", {"objectives": [obj(), "position"]},
     'control.objectives[1]: expected an object like {"kind": "position", "nodes": [0], "axes": "xy"}, got '
     "'position'"),
    ("unknown objective key", "tbar", ctl(obj(), obj(taget=[[1, 1]])),
     "unknown field 'taget' in control.objectives[1] (known: kind, nodes, axes, target, trajectory, psi, theta, "
     'weight)'),
    ("missing kind", "tbar", ctl(obj(kind=DEL)),
     "missing field 'kind' in control.objectives[0]"),
    ("unknown kind", "tbar", ctl(obj(kind="pose")),
     "control.objectives[0].kind: unknown kind 'pose' (known: position, velocity, acceleration)"),
    ("kind not a string", "tbar", ctl(obj(kind=1)),
     'control.objectives[0].kind: expected a string, got 1'),
    ("node out of range", "tbar", ctl(obj(nodes=[0, 4])),
     'control.objectives[0].nodes[1]: node index 4 is out of range (the structure has 4 nodes: indices 0..3, n1..n4)'),
    ("node not an index", "tbar", ctl(obj(nodes=[0, 1.5])),
     'control.objectives[0].nodes[1]: expected a node index (a whole number), got 1.5'),
    ("pinned node", "dbar", ctl(obj(nodes=[2, 0])),
     'control.objectives[0].nodes[1]: node index 0 (n1) is pinned and cannot be moved'),
    ("node twice", "tbar", ctl(obj(nodes=[1, 1])),
     'control.objectives[0].nodes[1]: node index 1 (n2) is listed twice (also control.objectives[0].nodes[0])'),
    ("nodes bad word", "tbar", ctl(obj(nodes="all")),
     'control.objectives[0].nodes: expected a list of node indices or "free", got \'all\''),
    ("nodes empty", "tbar", ctl(obj(nodes=[])),
     'control.objectives[0].nodes: needs at least one node'),
    ("nodes not a list", "tbar", ctl(obj(nodes=2)),
     'control.objectives[0].nodes: expected a list of node indices or "free", got 2'),
    ("axes repeated", "tbar", ctl(obj(), obj(), obj(axes="xx")),
     "control.objectives[2].axes: expected distinct letters from 'xyz', got 'xx'"),
    ("axes unknown letter", "tbar", ctl(obj(axes="xw")),
     "control.objectives[0].axes: expected distinct letters from 'xyz', got 'xw'"),
    ("axes empty", "tbar", ctl(obj(axes="")),
     "control.objectives[0].axes: expected distinct letters from 'xyz', got ''"),
    ("axes not a string", "tbar", ctl(obj(axes=["x", "y"])),
     'control.objectives[0].axes: expected a string, got a list'),
    ("missing axes", "tbar", ctl(obj(axes=DEL)),
     "missing field 'axes' in control.objectives[0]"),
    ("target rows", "tbar", ctl(obj(target=[[0.5, 0.5]])),
     'control.objectives[0].target: expected 2 rows (one per node) of 2 values, got 1 row'),
    ("target row length", "tbar", ctl(obj(target=[[0.5, 0.5], [0.5]])),
     'control.objectives[0].target: expected 2 rows (one per node) of 2 values, got row 1 with 1 value'),
    ("target flat", "tbar", ctl(obj(target=[0.5, 0.5])),
     'control.objectives[0].target: expected 2 rows (one per node) of 2 values, got row 0 = 0.5'),
    ("target not a list", "tbar", ctl(obj(target=0.5)),
     'control.objectives[0].target: expected 2 rows (one per node) of 2 values, got 0.5'),
    ("target one node", "dbar", ctl(obj(nodes=[2], target=[[0.5, 0.5], [0.5, 0.5]])),
     'control.objectives[0].target: expected 1 row (one per node) of 2 values, got 2 rows'),
    ("target entry", "tbar", ctl(obj(target=[[0.5, 0.5], [0.5, "a"]])),
     "control.objectives[0].target[1][1]: expected a number, got 'a'"),
    ("target without a trajectory needing it", "tbar", ctl(obj(target=DEL)),
     "control.objectives[0].trajectory.type: 'hold' needs the objective's target"),
    ("trajectory unknown type", "tbar", ctl(obj(trajectory={"type": "spline"})),
     "control.objectives[0].trajectory.type: unknown type 'spline' (known: hold, ramp, minjerk, sine, keyframes, "
     'quarter-sine, half-cosine, deployment)'),
    ("trajectory missing type", "tbar", ctl(obj(trajectory={"duration": 2})),
     'control.objectives[0].trajectory.type: missing (known: hold, ramp, minjerk, sine, keyframes, quarter-sine, '
     'half-cosine, deployment)'),
    ("trajectory not an object", "tbar", ctl(obj(trajectory="hold")),
     'control.objectives[0].trajectory: expected an object like {"type": "hold"}, got \'hold\''),
    ("ramp without duration", "tbar", ctl(obj(trajectory={"type": "ramp"})),
     "control.objectives[0].trajectory.duration: required for type 'ramp'"),
    ("ramp unknown key", "tbar", ctl(obj(trajectory={"type": "ramp", "duration": 1, "speed": 2})),
     "control.objectives[0].trajectory.speed: unknown key for type 'ramp' (known: type, duration, start_time, hold)"),
    ("target with sine", "tbar", ctl(obj(trajectory={"type": "sine", "amplitude": 0.1, "omega": 1})),
     "control.objectives[0].target: not used by trajectory type 'sine' (its own fields set the reference)"),
    ("deployment on a T-bar", "tbar", ctl(obj(target=DEL, trajectory={"type": "deployment"})),
     "control.objectives[0].trajectory.type: 'deployment' needs a structure of the tkd1 or t2d1-arm presets, got "
     "preset 'tbar'"),
    ("deployment needs position", "arm", deploy("velocity"),
     "control.objectives[0].trajectory.type: 'deployment' gives positions; it needs a position objective, not "
     "'velocity'"),
    ("deployment with target", "arm", ctl(obj(nodes=[22], axes="x", target=[[7]], trajectory={"type": "deployment"})),
     "control.objectives[0].target: not used by trajectory type 'deployment' (its own fields set the reference)"),
    ("deployment unknown key", "arm", deploy(x2=7),
     "unknown field 'x2' in control.objectives[0].trajectory (known: type, profile, x0, x1, duration, hold)"),
    ("deployment profile", "arm", deploy(profile="sine"),
     "control.objectives[0].trajectory.profile: unknown profile 'sine' (known: half-cosine, quarter-sine)"),
    ("deployment x1 out of reach", "arm", deploy(x1=9),
     "control.objectives[0].trajectory.x1: must be in [0, 8.06226) m (the D-bars' reach), got 9.0"),
    ("deployment duration", "arm", deploy(duration=0),
     'control.objectives[0].trajectory.duration: must be positive, got 0.0 s'),
    ("deployment hold", "arm", deploy(hold=-1),
     'control.objectives[0].trajectory.hold: must not be negative, got -1.0 s'),
    ("psi not positive definite", "tbar", ctl(obj(), obj(), obj(psi=-3)),
     'control.objectives[2].psi: must be positive definite (Section 3.3); smallest eigenvalue of its symmetric '
     'part is -3'),
    ("theta matrix not positive definite", "tbar", ctl(obj(theta=[[1, 0], [0, 0]])),
     'control.objectives[0].theta: must be positive definite (Section 3.3); smallest eigenvalue of its symmetric '
     'part is 0'),
    ("psi wrong size", "tbar", ctl(obj(psi=[1, 2, 3])),
     'control.objectives[0].psi: expected a number, 2 diagonal values or a 2x2 matrix, got shape (3,)'),
    ("psi ragged", "tbar", ctl(obj(psi=[[1, 0], [0]])),
     'control.objectives[0].psi: matrix rows differ in length (2, 1)'),
    ("psi not a number", "tbar", ctl(obj(psi="fast")),
     "control.objectives[0].psi: expected a number, got 'fast'"),
    ("psi entry", "tbar", ctl(obj(psi=[1, True])),
     'control.objectives[0].psi[1]: expected a number, got true'),
    ("default gain not positive definite", "tbar", ctl(gains={"theta": 0}),
     'control.gains.theta: must be positive definite (Section 3.3); smallest eigenvalue of its symmetric part is 0 '
     '(the default for control.objectives[0], which has 2 nodes)'),
    ("default gain wrong size", "tbar", ctl(obj(), obj(nodes=[2], target=[[0, 0]]), gains={"psi": [1, 2]}),
     'control.gains.psi: expected a number, 1 diagonal values or a 1x1 matrix, got shape (2,) (the default for '
     'control.objectives[1], which has 1 node)'),
    ("unknown gains key", "tbar", ctl(gains={"kp": 1}),
     "unknown field 'kp' in control.gains (known: psi, theta)"),
    ("theta on a velocity objective", "tbar", ctl(obj(kind="velocity", target=[[0, 0], [0, 0]], theta=2)),
     'control.objectives[0].theta: not used by a velocity objective: only position objectives have a stiffness '
     'gain (Eq. 3.20 has psi only)'),
    ("psi on an acceleration objective", "tbar", ctl(obj(kind="acceleration", target=[[0, 0], [0, 0]], psi=2)),
     'control.objectives[0].psi: not used by an acceleration objective: E_a = 0 has no gains (Eq. 3.24)'),
    ("weight", "tbar", ctl(obj(weight=0)),
     'control.objectives[0].weight: must be positive, got 0.0'),
    ("unknown bounds key", "tbar", ctl(bounds={"gamma_low": 0}),
     "unknown field 'gamma_low' in control.bounds (known: gamma_min, gamma_max)"),
    ("gamma_min negative", "tbar", ctl(bounds={"gamma_min": -1}),
     'control.bounds.gamma_min: must not be negative (strings cannot push), got -1.0'),
    ("gamma_min list negative", "tbar", ctl(bounds={"gamma_min": [0, 0, -1, 0]}),
     'control.bounds.gamma_min[2]: must not be negative (strings cannot push), got -1.0'),
    ("gamma_min list length", "tbar", ctl(bounds={"gamma_min": [0, 0, 0]}),
     'control.bounds.gamma_min: expected a number or 4 values (one per string), got 3 values'),
    ("gamma_max below gamma_min", "tbar", ctl(bounds={"gamma_min": 2, "gamma_max": 1}),
     'control.bounds.gamma_max: must be at least gamma_min (2.0), got 1.0'),
    ("gamma_max list below gamma_min", "tbar", ctl(bounds={"gamma_min": [0, 0, 2, 0], "gamma_max": [5, 5, 1, 5]}),
     'control.bounds.gamma_max[2]: must be at least gamma_min (2.0), got 1.0'),
    ("gamma_max not a number", "tbar", ctl(bounds={"gamma_max": "inf"}),
     "control.bounds.gamma_max: expected a number, got 'inf'"),
    ("bounds not an object", "tbar", ctl(bounds=[0, 1]),
     'control.bounds: expected an object, got a list'),
    ("unknown cost", "tbar", ctl(cost="l3"),
     "control.cost: unknown cost 'l3' (known: l2, l1, l2-ref, max)"),
    ("cost not a string", "tbar", ctl(cost=2),
     'control.cost: expected a string, got 2'),
    ("unknown mode", "tbar", ctl(mode="hard"),
     "control.mode: unknown mode 'hard' (known: exact, soft)"),
    ("unknown actuation", "tbar", ctl(actuation="tension"),
     "control.actuation: unknown actuation 'tension' (known: gamma, rest_length)"),
    ("gamma_ref required", "tbar", ctl(cost="l2-ref"),
     "control.gamma_ref: required by cost 'l2-ref'"),
    ("gamma_ref length", "tbar", ctl(cost="l2-ref", gamma_ref=[1, 2]),
     'control.gamma_ref: expected a number or 4 values (one per string), got 2 values'),
    ("feedforward not a bool", "tbar", ctl(feedforward="yes"),
     "control.feedforward: expected true or false, got 'yes'"),
    ("epsilon zero", "tbar", ctl(epsilon=0),
     'control.epsilon: must be positive, got 0.0'),
    ("no strings", "pendulum", ctl(obj(nodes=[1], target=[[0, 0]])),
     'control: the structure has no strings to actuate'),
    ("rest_length without stiffness", "slack", ctl(actuation="rest_length"),
     'control.actuation: strings[0] has no stiffness, so it cannot be driven through its rest length'),
]


@pytest.mark.parametrize("name, key, control, message", ERRORS, ids=[e[0] for e in ERRORS])
def test_control_errors(structures, name, key, control, message):
    with pytest.raises(StructureError) as info:
        control_from_dict(control, structures[key], None, "x.json")
    assert str(info.value) == f"x.json: {message}"


def test_robust_section_adds_twist_damping(tmp_path):
    """"robust": {...} adds the tangential velocity objectives (nodes off the x axis) and the soft program."""
    import json
    from pathlib import Path

    from structures.formats import load_scenario

    src = Path(__file__).parent.parent / "assets" / "t2d1_deploy.json"
    d = json.loads(src.read_text())
    d["structure"] = {"preset": "t2d1-arm"}
    d["control"]["robust"] = {"twist_psi": 8, "twist_weight": 0.2}
    p = tmp_path / "robust.json"
    p.write_text(json.dumps(d))
    spec = load_scenario(p).control_spec
    assert spec.mode == "soft" and len(spec.objectives) == 2
    twist = spec.objectives[1]
    assert twist.kind == "velocity" and twist.axes == "t" and len(twist.nodes) == 21
    assert twist.weight == 0.2 and np.allclose(twist.psi, 8 * np.eye(21))
    d["control"]["robust"] = {"twist_psi": -1}
    p.write_text(json.dumps(d))
    with pytest.raises(StructureError, match=r"robust.json: control.robust: twist_psi and twist_weight must be "
                                             r"positive, got -1.0, 0.1"):
        load_scenario(p)
