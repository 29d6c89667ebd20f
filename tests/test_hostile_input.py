"""Hostile and absurd input to the library and the CLI (issue 8, items 6-9 and 11): every attack ends in one
clean error line naming the field and the figure, or in a clean "diverged" run with what was computed —
never a traceback, a warning on the way, or an allocation of what cannot fit."""

from __future__ import annotations

import copy
import json
import time
import tracemalloc
import warnings
from pathlib import Path

import numpy as np
import pytest

from structures import presets
from structures.dynamics import Dynamics
from structures.kernels import _solve
from structures.formats import load_scenario, scenario_from_dict, structure_from_dict, structure_to_dict
from structures.generators import random_structure
from structures.model import Structure, StructureError
from structures.simulate import LiveRun, simulate
from tests.helpers import assert_user_error, run

ASSETS = Path(__file__).resolve().parent.parent / "assets"


def _json(name: str) -> dict:
    return json.loads((ASSETS / name).read_text())


def _stiff_tbar(k: float) -> dict:
    """The T-bar free-response scenario (structure inline) with every string's stiffness k, N/m."""
    d = _json("tbar_free.json")
    d["structure"] = _json("tbar.json")
    for s in d["structure"]["strings"]:
        s["stiffness"] = k
    d["duration"] = 0.2
    return d


def _nested(depth: int, kind: str) -> object:
    """A list or dict nested ``depth`` levels deep, built without recursion."""
    root: object = [] if kind == "list" else {}
    node = root
    for _ in range(depth - 1):
        child: object = [] if kind == "list" else {}
        if kind == "list":
            node.append(child)
        else:
            node["a"] = child
        node = child
    return root


@pytest.fixture
def no_warnings():
    """Every warning raised inside the test is an error (numpy's RuntimeWarnings in particular)."""
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        warnings.filterwarnings("ignore", category=DeprecationWarning)
        yield


# ====================================================================== 6. a diverging run
@pytest.mark.parametrize("k", [1e15, 1e50, 1e300])
def test_stiff_tbar_free_response_ends_diverged_with_what_was_computed(k, no_warnings):
    sc = scenario_from_dict(_stiff_tbar(k))
    tr = simulate(sc.structure, **sc.simulate_kwargs())  # was: ZeroDivisionError out of the RK4 kernel
    assert tr.status.startswith("diverged: ")
    assert len(tr.t) >= 1 and tr.t[0] == 0.0
    for name, a in tr.arrays().items():
        assert np.isfinite(a).all(), name
    json.dumps(tr.summary(), allow_nan=False)  # summary.json can be written


def test_stiff_dbar_multi_bar_cluster_diverges_cleanly(no_warnings):
    """The D-bar's bars form one cluster: its multiplier system is solved by LAPACK, which refused a NaN
    matrix with LinAlgError from inside the kernel."""
    s = presets.build("dbar", {})
    s = s.replace(stiffness=np.full(s.alpha, 1e300))
    tr = simulate(s, duration=0.1, dt=1e-3, initial_velocities=np.ones((3, s.n)) * [[1], [0], [0]])
    assert tr.status.startswith("diverged: ")
    assert np.isfinite(tr.N).all()


def test_cluster_solve_never_raises():
    assert np.isnan(_solve(np.zeros((2, 2)), np.ones(2))).all()
    assert np.isnan(_solve(np.full((3, 3), np.nan), np.ones(3))).all()
    assert not np.isfinite(_solve(np.zeros((1, 1)), np.ones(1))).any()  # 1/0: inf, not ZeroDivisionError


def test_stiff_tbar_cli_writes_the_run_and_exits_1(capsys, tmp_path):
    f = tmp_path / "stiff.json"
    f.write_text(json.dumps(_stiff_tbar(1e15)))
    code, out, err = run(capsys, "simulate", f, "--out", tmp_path / "out", "--quiet")
    assert code == 1, err
    assert "Traceback" not in err and "Warning" not in err
    assert err.strip().splitlines()[-1].startswith("tensegrity: the simulation diverged")
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert summary["status"].startswith("diverged")
    with np.load(tmp_path / "out" / "trajectory.npz") as z:
        assert len(z["t"]) == summary["samples"] >= 1


def test_closed_loop_blow_up_ends_diverged(no_warnings):
    d = _json("tbar_control.json")
    d["duration"], d["control"]["objectives"][0]["psi"], d["control"]["objectives"][0]["theta"] = 0.3, 1e100, 1e150
    sc = scenario_from_dict(d)
    tr = simulate(sc.structure, **sc.simulate_kwargs())
    assert tr.status.startswith("diverged: ")
    assert all(np.isfinite(a).all() for k, a in tr.arrays().items() if k != "reference")  # reference: NaN = unset


def test_a_controller_answer_that_overflows_at_the_start_is_refused(no_warnings):
    """Gains whose answer overflows: refused before the run. (With Theta = 1e250 the answer is finite, 5e249
    N/m, and the run diverges in its first step, as the test above.)"""
    d = _json("tbar_control.json")
    d["duration"], d["control"]["objectives"][0]["psi"], d["control"]["objectives"][0]["theta"] = 0.3, 1e300, 1e305
    sc = scenario_from_dict(d)
    with pytest.raises(StructureError, match=r"^control: the controller's answer at t = 0 s is not finite"):
        simulate(sc.structure, **sc.simulate_kwargs())


def test_stiff_dop853_stops_at_its_step_limit(no_warnings):
    sc = scenario_from_dict(_stiff_tbar(1e15) | {"integrator": "dop853", "duration": 0.01})
    t0 = time.perf_counter()
    tr = simulate(sc.structure, **sc.simulate_kwargs())
    assert tr.status.startswith("diverged: dop853 took 10000 steps (the limit)")
    assert time.perf_counter() - t0 < 120  # was: hours of 1e-12 s steps


# ====================================================================== 7. absurd sizes
@pytest.mark.parametrize("duration, dt, figure", [
    (1e12, 1e-3, "would take 1e+15 steps"), (1.0, 1e-300, "would take 1e+300 steps"),
    (1e300, 1e-300, "would take more than 1e308 steps"),
    (1e5, 1e-3, "would keep 100,000,001 samples (30.5 GiB); the limit is 1.0 GiB"),
    (1e9, 1.0, "would keep 1,000,000,001 samples (305.5 GiB)"),
])
def test_absurd_run_sizes_refused_before_allocating(duration, dt, figure):
    s = presets.build("tbar", {})
    tracemalloc.start()
    try:
        with pytest.raises(StructureError, match="^duration: ") as exc:
            simulate(s, duration=duration, dt=dt)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert figure in str(exc.value)
    assert "output_dt" in str(exc.value) or "larger dt" in str(exc.value)
    assert peak < 20 * 2**20  # nothing the size of the run was allocated


def test_a_long_run_fits_when_it_keeps_fewer_samples():
    s = presets.build("tbar", {})
    with pytest.raises(StructureError, match="would keep"):
        simulate(s, duration=1e4, dt=1e-3)
    tr = simulate(s, duration=20.0, dt=1e-3, output_dt=1.0)
    assert len(tr.t) == 21 and tr.ok


def test_free_response_memory_is_the_samples_kept():
    """The arrays are allocated once for the samples kept and the derived figures computed in blocks: the
    peak is the trajectory plus a little (it was 4x: chunks concatenated, then whole-run temporaries)."""
    s = random_structure(100, class_k=1, seed=3)
    simulate(s, duration=0.002, dt=1e-3)  # compile outside the measurement
    tracemalloc.start()
    try:
        tr = simulate(s, duration=4.0, dt=1e-3)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    kept = sum(a.nbytes for a in tr.arrays().values())
    assert len(tr.t) == 4001 and tr.ok
    assert peak < 1.6 * kept, (peak / 2**20, kept / 2**20)


def test_live_run_refuses_an_oversize_horizon():
    """200 s of closed loop at dt 1e-5 made the studio's start() allocate 13 GiB (a MemoryError the tab never
    reported); it is now a StructureError with the figures, before the references are tabulated."""
    from structures.control import Controller

    sc = load_scenario(ASSETS / "tbar_control.json")
    dyn = Dynamics(sc.structure)
    ctrl = Controller(dyn, sc.control_spec)
    tracemalloc.start()
    try:
        with pytest.raises(StructureError, match=r"would keep 20,000,001 samples .*the limit is 1\.0 GiB"):
            LiveRun(dyn, ctrl, sc.structure.N, np.zeros((3, 4)), 1e-5, horizon=20_000_000)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 20 * 2**20
    with pytest.raises(StructureError, match="would take 1e"):
        LiveRun(dyn, None, sc.structure.N, np.zeros((3, 4)), 1e-9, horizon=10**10)


def test_closed_loop_keeps_only_the_output_samples():
    sc = load_scenario(ASSETS / "tbar_control.json")
    tr = simulate(sc.structure, **(sc.simulate_kwargs() | {"duration": 1.0, "output_dt": 0.1}))
    assert tr.ok and tr.steps == 100
    assert np.allclose(tr.t, np.arange(11) * 0.1)
    assert len(tr.extra["residual"]) == 11


def test_mechanism_dof_of_a_large_class1_structure_is_sparse():
    """20,000 nodes: the dense Jacobian was 10,000 x 60,000 (4.5 GiB); per cluster it is 10,000 1 x 6 rows."""
    s = random_structure(20_000, class_k=1, seed=1)
    tracemalloc.start()
    try:
        mdof = s.mechanism_dof
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert mdof == 3 * 20_000 - 10_000  # one independent length constraint per bar
    assert peak < 100 * 2**20


def test_mechanism_dof_matches_the_dense_rank_on_class_k_structures():
    for k, pins in ((2, 0), (3, 2), (5, 3)):
        s = random_structure(40, class_k=k, seed=k, pinned=pins)
        Jac = np.zeros((len(s.active_bars), 3 * s.n))
        for r, i in enumerate(s.active_bars):
            a, b = s.bars[i]
            v = s.N[:, b] - s.N[:, a]
            Jac[r, 3 * b:3 * b + 3] += v
            Jac[r, 3 * a:3 * a + 3] -= v
        cols = np.concatenate([np.arange(3 * j, 3 * j + 3) for j in s.free])
        assert s.mechanism_dof == s.dof - np.linalg.matrix_rank(Jac[:, cols])


def test_a_million_point_masses_need_no_dense_mass_matrix(capsys, tmp_path):
    n = 10**6
    s = Structure.build(np.arange(3 * n, dtype=float).reshape(3, n), node_mass=np.ones(n))
    with pytest.raises(StructureError, match=r"the mass matrix M: a dense 1,000,000 x 1,000,000 matrix would take "
                                             r"7450\.6 GiB; the limit is 0\.5 GiB"):
        s.M
    assert s.mass_matrix_sparse.nnz == n
    assert s.summary()["mechanism_dof"] == 3 * n


def test_info_stays_useful_on_a_huge_bar_cluster(capsys, tmp_path, monkeypatch):
    from structures import model

    monkeypatch.setattr(model, "MAX_RANK_WORK", 1e3)  # the T2D1 arm's cluster counts as too large
    f = tmp_path / "arm.json"
    f.write_text(json.dumps(structure_to_dict(presets.build("t2d1-arm", {}))))
    code, out, err = run(capsys, "info", f)
    assert code == 0, err
    assert "mechanism dof: not computed (bars[" in out and "too large for the rank" in out
    assert "total mass:" in out


# ====================================================================== 8. deep JSON
@pytest.mark.parametrize("kind", ["list", "dict"])
def test_deep_meta_refused_at_load(kind):
    d = structure_to_dict(presets.build("tbar", {}))
    d["meta"] = {"deep": _nested(500, kind)}
    with pytest.raises(StructureError, match=r"^<dict>: meta: lists and objects nested more than 64 levels deep"):
        structure_from_dict(d)
    d["meta"] = {"ok": _nested(63, kind)}
    assert structure_from_dict(d).meta["ok"] == _nested(63, kind)


@pytest.mark.parametrize("kind", ["list", "dict"])
def test_deep_params_and_control_refused_at_load(kind):
    base = _json("tbar_control.json")
    d = copy.deepcopy(base)
    d["structure"]["params"]["numbering"] = _nested(500, kind)
    with pytest.raises(StructureError, match="structure: params: lists and objects nested more than 64"):
        scenario_from_dict(d)
    d = copy.deepcopy(base)
    d["control"]["objectives"][0]["trajectory"]["extra"] = _nested(500, kind)
    with pytest.raises(StructureError, match="control: lists and objects nested more than 64"):
        scenario_from_dict(d)


def test_deep_meta_given_from_python_refused_before_any_run():
    """A 10,000-deep dict used to load, run, then crash writing structure.json (RecursionError)."""
    with pytest.raises(StructureError, match="^meta: lists and objects nested more than 64"):
        presets.build("tbar", {}).replace(meta={"x": _nested(10_000, "dict")})


# ====================================================================== 9. the control section
def _control(**changes) -> dict:
    d = _json("tbar_control.json")
    d["control"].update(changes)
    return d


def _sine(**fields) -> dict:
    d = _json("tbar_control.json")
    ob = d["control"]["objectives"][0]
    del ob["target"]
    ob["trajectory"] = {"type": "sine", "amplitude": [[0.1, 0.1], [0.1, 0.1]], "omega": 2.0} | fields
    return d


def _move(kind: str, **fields) -> dict:
    d = _json("tbar_control.json")
    d["control"]["objectives"][0]["trajectory"] = {"type": kind} | fields
    return d


@pytest.mark.parametrize("d, where, fragment", [
    (_control(robust={"axis_point": ["a", "b", "c"]}), "control.robust.axis_point[0]", "expected a number, got 'a'"),
    (_control(robust={"axis_dir": {"x": 1}}), "control.robust.axis_dir", "expected a list [x, y, z], got an object"),
    (_control(robust={"axis_dir": [1, 2]}), "control.robust.axis_dir", "expected 3 components"),
    (_control(robust={"axis_dir": [0, 0, 0]}), "control.robust.axis_dir", "must not be zero"),
    (_sine(omega=1e300), "control.objectives[0].trajectory.omega", "too fast to follow"),
    (_move("minjerk", duration=1e-300), "control.objectives[0].trajectory.duration", "too fast to follow"),
    (_move("quarter-sine", duration=1e-300), "control.objectives[0].trajectory.duration", "too fast to follow"),
    (_move("ramp", duration=1e-300), "control.objectives[0].trajectory.duration", "too fast to follow"),
])
def test_control_holes_are_one_line_errors(d, where, fragment, no_warnings):
    with pytest.raises(StructureError) as exc:
        scenario_from_dict(d, source="c.json")
    msg = str(exc.value)
    assert msg.startswith(f"c.json: {where}") and fragment in msg and "\n" not in msg


def test_frequency_1e300_is_refused():
    d = _sine()
    tr = d["control"]["objectives"][0]["trajectory"]
    del tr["omega"]
    tr["frequency"] = 1e300
    with pytest.raises(StructureError, match=r"trajectory\.frequency: too fast to follow"):
        scenario_from_dict(d)


def test_huge_durations_do_not_overflow(no_warnings):
    """A minimum-jerk move over 1e300 s raised OverflowError (T**2); it is a legal, motionless reference."""
    for kind in ("minjerk", "ramp", "quarter-sine"):
        sc = scenario_from_dict(_move(kind, duration=1e300))
        Y, Yd, Ydd = sc.control_spec.objectives[0].reference(1.0)
        assert np.isfinite(Y).all() and np.allclose(Yd, 0) and np.allclose(Ydd, 0)


def test_deployment_of_no_duration_is_refused(no_warnings):
    d = _json("t2d1_deploy.json")
    d["control"]["objectives"][0]["trajectory"]["duration"] = 1e-300
    with pytest.raises(StructureError, match=r"trajectory\.duration: too fast to follow"):
        scenario_from_dict(d, base_dir=ASSETS)


def _braced_square() -> Structure:
    return Structure.build([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]],
                           bars=[[0, 1], [1, 2], [2, 3], [3, 0], [0, 2], [1, 3]])


def _k5() -> Structure:
    return Structure.build([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 1, 1]],
                           bars=[[i, j] for i in range(5) for j in range(i + 1, 5)])


@pytest.mark.parametrize("make, bars", [(_braced_square, 6), (_k5, 10)])
def test_info_and_simulate_give_one_verdict_on_a_self_stress(make, bars, capsys, tmp_path):
    (tmp_path / "s.json").write_text(json.dumps(structure_to_dict(make())))
    (tmp_path / "run.json").write_text(json.dumps({"format": "tensegrity-scenario/1", "structure": "s.json",
                                                   "duration": 0.1}))
    verdict = f"bars[0]: the bars of its cluster ({bars} bars) have a self-stress"
    for argv in (["info", tmp_path / "s.json"], ["info", tmp_path / "run.json"],
                 ["simulate", tmp_path / "run.json", "--out", tmp_path / "o", "--quiet"]):
        code, _, err = run(capsys, *argv)
        assert_user_error(code, err, verdict, f"{argv[1]}: ")


# ====================================================================== 11. no warnings on the way
def test_1e300_coordinates_give_no_runtime_warning(capsys, tmp_path, no_warnings):
    d = _json("tbar.json")
    d["nodes"] = [[1e300 * (i + 1), 1e300 * (i % 2), 0] for i in range(4)]
    (tmp_path / "far.json").write_text(json.dumps(d))
    code, out, err = run(capsys, "info", tmp_path / "far.json")
    assert code == 0 and "Warning" not in err


def test_a_coordinate_of_1e308_is_refused_without_a_warning(capsys, tmp_path, no_warnings):
    d = _json("tbar.json")
    d["nodes"][0][0] = 1.7e308
    (tmp_path / "huge.json").write_text(json.dumps(d))
    code, _, err = run(capsys, "info", tmp_path / "huge.json")
    assert_user_error(code, err, "huge.json: bars[1]: length 2 m is negligible next to the coordinates")


# ====================================================================== the CLI, table-driven
def _scenario(**changes) -> dict:
    d = _json("tbar_free.json")
    d["structure"] = _json("tbar.json")
    d["duration"] = 0.05
    for key, value in changes.items():
        d[key] = value
    return d


def _struct(path: tuple, value) -> dict:
    d = _scenario()
    node = d["structure"]
    for k in path[:-1]:
        node = node[k]
    node[path[-1]] = value
    return d


def _ctl(path: tuple, value) -> dict:
    d = _json("tbar_control.json")
    d["duration"] = 0.05
    node = d
    for k in path[:-1]:
        node = node[k]
    node[path[-1]] = value
    return d


def _untargeted(trajectory: dict) -> dict:
    d = _ctl(OBJ + ("trajectory",), trajectory)
    del d["control"]["objectives"][0]["target"]
    return d


OBJ = ("control", "objectives", 0)
HOSTILE = [  # (name, scenario dict, extra argv, fragments of the one error line; None: a clean "diverged")
    ("stiff 1e15", _stiff_tbar(1e15), [], None),
    ("stiff 1e50", _stiff_tbar(1e50), [], None),
    ("stiff 1e300", _stiff_tbar(1e300), [], None),
    ("stiff 1e308", _stiff_tbar(1.7e308), [], ["initial state: its energy", "string stiffness up to 1.7e+308 N/m"]),
    ("stiff dop853", _stiff_tbar(1e300), ["--integrator", "dop853"], None),
    ("gains 1e150", _ctl(OBJ + ("theta",), 1e150), [], None),
    ("gains 1e250", _ctl(OBJ + ("theta",), 1e250), [], None),  # a finite answer (5e249 N/m): diverged
    ("gains 1e305", _ctl(OBJ + ("theta",), 1e305), [], ["control: the controller's answer at t = 0 s"]),
    ("duration 1e12", _scenario(), ["--duration", "1e12"], ["duration: a 1e+12 s run", "1e+15 steps"]),
    ("1e5 s at 1 ms", _scenario(), ["--duration", "1e5", "--dt", "1e-3"], ["100,000,001 samples", "--output-dt"]),
    ("dt 1e-300", _scenario(), ["--dt", "1e-300"], ["would take 5e+298 steps", "limit is 1e+09"]),
    ("1e9 s at dt 1", _scenario(), ["--duration", "1e9", "--dt", "1"], ["1,000,000,001 samples (305.5 GiB)"]),
    ("1e300 / 1e-300", _scenario(), ["--duration", "1e300", "--dt", "1e-300"], ["more than 1e308 steps"]),
    ("1e300 out 1e300", _scenario(), ["--duration", "1e300", "--dt", "1e-300", "--output-dt", "1e300"],
     ["more than 1e308 steps"]),
    ("closed loop 1e5 s", _ctl(("duration",), 1e5), [], ["would keep 10,000,001 samples"]),
    ("output-dt > duration", _scenario(), ["--output-dt", "1"], ["--output-dt: 1 s exceeds the duration"]),
    ("output-dt not a multiple", _scenario(), ["--output-dt", "0.0015"], ["output_dt: must be a whole multiple"]),
    ("output-dt nan", _scenario(), ["--output-dt", "nan"], ["--output-dt", "must be a positive number"]),
    ("duration inf", _scenario(), ["--duration", "inf"], ["--duration", "must be a positive number"]),
    ("dt -1", _scenario(), ["--dt", "-1"], ["--dt", "must be a positive number"]),
    ("file duration 1e12", _scenario(duration=1e12), [], ["duration: a 1e+12 s run", "steps"]),
    ("file dt 1e-300", _scenario(dt=1e-300), [], ["would take 5e+298 steps"]),
    ("file output_dt 1e-300", _scenario(output_dt=1e-300), [], ["output_dt: must be a whole multiple"]),
    ("deep meta list", _struct(("meta",), {"x": _nested(500, "list")}), [], ["nested 503 deep; at most 64"]),
    ("deep meta dict", _struct(("meta",), {"x": _nested(500, "dict")}), [], ["nested 503 deep; at most 64"]),
    ("deep params", _ctl(("structure", "params", "x"), _nested(500, "list")), [], ["nested 503 deep"]),
    ("deep control", _ctl(OBJ + ("trajectory", "x"), _nested(500, "dict")), [], ["nested 505 deep"]),
    ("axis_point strings", _ctl(("control", "robust"), {"axis_point": ["a", "b", "c"]}), [],
     ["control.robust.axis_point[0]: expected a number, got 'a'"]),
    ("axis_dir object", _ctl(("control", "robust"), {"axis_dir": {"x": 1}}), [],
     ["control.robust.axis_dir: expected a list [x, y, z], got an object"]),
    ("axis_dir NaN", _ctl(("control", "robust"), {"axis_dir": [float("nan"), 0, 0]}), [],
     ["control.robust.axis_dir[0]: must be a finite number"]),
    ("axis_point 2", _ctl(("control", "robust"), {"axis_point": [0, 0]}), [], ["control.robust.axis_point"]),
    ("twist_psi str", _ctl(("control", "robust"), {"twist_psi": "x"}), [], ["control.robust.twist_psi"]),
    ("twist_weight -1", _ctl(("control", "robust"), {"twist_weight": -1}), [], ["twist_weight must be positive"]),
    ("sine omega 1e300", _sine(omega=1e300), [], ["trajectory.omega: too fast to follow"]),
    ("sine omega -1", _sine(omega=-1), [], ["trajectory.omega: must be a positive number"]),
    ("sine omega str", _sine(omega="fast"), [], ["trajectory.omega: must be a number"]),
    ("sine amplitude str", _sine(amplitude="x"), [], ["trajectory.amplitude"]),
    ("sine amplitude 3", _sine(amplitude=[1, 2, 3]), [], ["trajectory.amplitude"]),
    ("sine phase obj", _sine(phase={"a": 1}), [], ["trajectory.phase"]),
    ("sine duration 0", _sine(duration=0), [], ["trajectory.duration"]),
    ("minjerk T 1e-300", _move("minjerk", duration=1e-300), [], ["trajectory.duration: too fast to follow"]),
    ("ramp T NaN", _move("ramp", duration=float("nan")), [], ["trajectory.duration"]),
    ("ramp start str", _move("ramp", duration=1, start_time="x"), [], ["trajectory.start_time"]),
    ("keyframes 1e-300", _untargeted({"type": "keyframes", "times": [0, 1e-300],
                                      "values": [[[0.5, 0.5], [0.5, 0.5]], [[0.6, 0.6], [0.6, 0.6]]]}),
     [], ["trajectory.times: too fast to follow"]),
    ("psi str", _ctl(OBJ + ("psi",), "x"), [], ["control.objectives[0].psi"]),
    ("psi NaN", _ctl(OBJ + ("psi",), float("nan")), [], ["control.objectives[0].psi"]),
    ("theta 3x3", _ctl(OBJ + ("theta",), [[1, 0, 0], [0, 1, 0], [0, 0, 1]]), [], ["theta"]),
    ("weight 0", _ctl(OBJ + ("weight",), 0), [], ["control.objectives[0].weight: must be positive"]),
    ("target inf", _ctl(OBJ + ("target",), [[float("inf"), 0], [0, 0]]), [], ["target[0][0]"]),
    ("target short", _ctl(OBJ + ("target",), [[0.5, 0.5]]), [], ["target: expected 2 rows"]),
    ("gamma_min str", _ctl(("control", "bounds"), {"gamma_min": "x"}), [], ["control.bounds.gamma_min"]),
    ("gamma_max 3 values", _ctl(("control", "bounds"), {"gamma_max": [1, 2, 3]}), [],
     ["control.bounds.gamma_max: expected a number or 4 values"]),
    ("gamma_ref NaN", _ctl(("control", "gamma_ref"), float("nan")), [], ["control.gamma_ref"]),
    ("epsilon str", _ctl(("control", "epsilon"), "x"), [], ["control.epsilon"]),
    ("feedforward 1", _ctl(("control", "feedforward"), 1), [], ["control.feedforward: expected true or false"]),
    ("radius 1e300", _struct(("bars", 0, "radius"), 1e300), [], ["bars[0].radius: 1e+300 m gives an inertia"]),
    ("velocity 1e300", _scenario(initial_velocities=[[1e300, 0, 0]] + [[0, 0, 0]] * 3), [],
     ["initial state: its energy or momentum overflows"]),
    ("node 1.7e308", _struct(("nodes", 0, 0), 1.7e308), [], ["bars[1]: length 2 m is negligible"]),
    ("gravity 1e300", _scenario(gravity=[0, 1e300, 0]), [], None),
    ("gravity str", _scenario(gravity=["a", 0, 0]), [], ["gravity[0]: expected a number"]),
    ("external 1e308", _scenario(external_forces=[[1.7e308, 0, 0]] * 4), [], None),
    ("rest length 1.7e308", _struct(("strings", 0, "rest_length"), 1.7e308), [], "ok"),
]


@pytest.mark.parametrize("name, scenario, argv, expect", HOSTILE, ids=[h[0] for h in HOSTILE])
def test_hostile_cli_invocation(name, scenario, argv, expect, capsys, tmp_path, no_warnings):
    f = tmp_path / "run.json"
    f.write_text(json.dumps(scenario))
    code, out, err = run(capsys, "simulate", f, "--out", tmp_path / "out", "--quiet", *argv)
    assert "Traceback" not in err and "Warning" not in err, err
    if expect is None:  # a clean divergence: exit 1, the run written
        assert code == 1, err
        assert err.strip().splitlines()[-1].startswith("tensegrity: the simulation diverged")
        summary = json.loads((tmp_path / "out" / "summary.json").read_text())
        assert summary["status"].startswith("diverged") and summary["samples"] >= 1
    elif expect == "ok":
        assert code == 0, err
    else:
        assert_user_error(code, err, *expect)
        assert err.count("tensegrity: error:") == 1  # (an option error prints the usage before it)
