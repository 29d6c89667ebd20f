"""The compiled closed loop (structures.fastloop) against the Python path it stands in for.

Each run is made twice: with ``TENSEGRITY_PYTHON_LOOP=1`` (Controller.step and rk4, step by step: the loop
as it was) and compiled. Every sample's N, N', gamma and residual must agree; the compiled samples are told
apart by their assemble_ms of 0 (the kernel times the batch, not its parts), so each test also checks which
path ran. Round-off: the kernels sum products in another order than BLAS/LAPACK, which agrees to 1e-15 on
the T-bar and the D-bar. The arm's run is ill-conditioned for round-off itself: one node displaced by 1e-15
m at t = 0 (about an ulp of its 7 m coordinates) ends 1e-10 m away at 5 s, under either path, and the Python
path against itself with its affine map's products reordered differs by 5e-11 m (benchmarks/README.md). So
the arm is held to 1e-12 of each field's scale for its first 2 s and, over its 5 s, to no more than that
displacement makes of the Python path.
"""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest

from structures import fastloop, formats, kernels
from structures.control import ControlSpec, Controller, Objective, with_twist_damping
from structures.dynamics import Dynamics
from structures.simulate import LiveRun, Pull, simulate

ASSETS = Path(__file__).resolve().parent.parent / "assets"
FIELDS = ("N", "Nd", "gamma", "residual")


def scenario(name: str) -> formats.Scenario:
    return formats.load_scenario(ASSETS / name)


def run(sc: formats.Scenario, monkeypatch, python: bool, **overrides):
    """The scenario's trajectory by the Python path (python=True) or the compiled one."""
    monkeypatch.setenv(fastloop.PYTHON_LOOP_ENV, "1" if python else "0")
    kw = {**sc.simulate_kwargs(), **overrides}
    return simulate(sc.structure, **kw)


def fields(traj) -> dict[str, np.ndarray]:
    return {"N": traj.N, "Nd": traj.Nd, "gamma": traj.gamma, "residual": traj.extra["residual"]}


def worst(a: dict[str, np.ndarray], b: dict[str, np.ndarray], upto: int | None = None) -> dict[str, float]:
    """Per field, the largest difference of the samples (up to sample ``upto``) relative to the field's
    scale max(1, max |a|)."""
    return {k: float(np.abs(a[k][:upto] - b[k][:upto]).max() / max(1.0, np.abs(a[k][:upto]).max())) for k in a}


def compiled_share(traj) -> float:
    """The share of samples after the first whose answer the compiled loop gave."""
    return float(np.mean(traj.extra["assemble_ms"][1:] == 0.0))


@pytest.mark.parametrize("name", ["tbar_control.json", "dbar_control.json"])
def test_the_tbar_and_dbar_control_assets_agree_to_1e_12(name, monkeypatch):
    sc = scenario(name)
    py, fast = run(sc, monkeypatch, True), run(sc, monkeypatch, False)
    assert compiled_share(py) == 0.0 and compiled_share(fast) == 1.0
    assert py.status == fast.status == "ok" and len(py.t) == len(fast.t)
    assert {k: v for k, v in worst(fields(py), fields(fast)).items() if v > 1e-12} == {}
    assert np.array_equal(py.extra["control_status"], fast.extra["control_status"])
    assert np.array_equal(py.extra["reference"], fast.extra["reference"], equal_nan=True)


def test_every_kth_sample_kept_is_the_same_sample(monkeypatch):
    """output_dt 7 dt (the controller still acts every step; 1000 steps end off the grid, so the last state
    is added by finish()): the same samples, the same times."""
    sc = scenario("dbar_control.json")
    py, fast = (run(sc, monkeypatch, python, output_dt=7 * sc.dt) for python in (True, False))
    assert len(py.t) == len(fast.t) == 1000 // 7 + 2 and np.array_equal(py.t, fast.t)
    assert compiled_share(fast) == 1.0
    assert {k: v for k, v in worst(fields(py), fields(fast)).items() if v > 1e-12} == {}
    rho = {"rho": py.extra["rest_length_command"]}
    assert worst(rho, {"rho": fast.extra["rest_length_command"]})["rho"] <= 1e-12


def test_the_arm_deployment_agrees_with_the_python_path(monkeypatch):
    """T2D1, 5 s at dt 0.01: the compiled loop answers every step (Newton converges at each, as it does on
    the Python path); the first 2 s agree to 1e-12 of each field's scale (3e-13 here), and the whole run lies
    within twice as far from the Python path's as the Python path's own runs from starts with one node
    displaced by 1e-15 m (see the module doc)."""
    sc = scenario("t2d1_deploy.json")
    py, fast = run(sc, monkeypatch, True), run(sc, monkeypatch, False)
    assert py.status == fast.status == "ok" and len(py.t) == len(fast.t) == 501
    assert compiled_share(fast) == 1.0
    a, b = fields(py), fields(fast)
    assert {k: v for k, v in worst(a, b, upto=201).items() if v > 1e-12} == {}
    floor = {k: 0.0 for k in a}
    for axis, node in ((1, 5), (2, 10)):  # y of n6, z of n11
        N0 = sc.structure.N.copy()
        N0[axis, node] += 1e-15
        for k, v in worst(a, fields(run(sc, monkeypatch, True, initial_nodes=N0))).items():
            floor[k] = max(floor[k], v)
    assert floor["N"] > 1e-12  # the nudge is felt: the floor is not zero
    # within twice the floor (one sample of round-off each: 6e-12 of N's scale against 1.5e-11 here)
    assert {k: v for k, v in worst(a, b).items() if k != "residual" and v > 2.0 * floor[k]} == {}
    assert np.abs(a["residual"] - b["residual"]).max() <= fastloop.NEWTON_TOL  # each Newton's certificate
    assert not fast.extra["control_status"].any()


def test_a_diverging_run_diverges_the_same(monkeypatch):
    """The arm tilted 1 degree under the exact controller (Gamma's rank 21 trap) blows up at 0.76 s: the
    compiled run ends with the same status at the same sample, and agrees to 1e-10 of each field's scale
    over the first 0.5 s (an unstable run: round-off grows from the start, 4e-12 of gamma's scale by then)."""
    sc = scenario("t2d1_deploy_tilted_exact.json")
    py, fast = run(sc, monkeypatch, True), run(sc, monkeypatch, False)
    assert py.status == fast.status and py.status.startswith("diverged") and len(py.t) == len(fast.t)
    assert compiled_share(fast) >= 0.5
    assert {k: v for k, v in worst(fields(py), fields(fast), upto=51).items() if v > 1e-10} == {}


def test_a_step_newton_cannot_certify_is_handed_back_to_python(monkeypatch):
    """The D-bar through its crossing: steps with no solution within the bounds (fallback, status 1) are
    answered by the Python path's fallback inside a compiled run; the statuses match the Python run's
    sample by sample and the runs agree."""
    sc = scenario("dbar_cross.json")
    py, fast = run(sc, monkeypatch, True), run(sc, monkeypatch, False)
    status = fast.extra["control_status"]
    assert np.array_equal(py.extra["control_status"], status) and status.any()
    handed = fast.extra["assemble_ms"] > 0.0
    assert handed[status == 1].all()  # every fallback answer is the Python path's
    assert 0.5 <= compiled_share(fast) < 1.0
    assert {k: v for k, v in worst(fields(py), fields(fast)).items() if k != "gamma" and v > 1e-8} == {}


@pytest.mark.parametrize("name, why", [("t2d1_deploy_tilted.json", "mode 'soft'"),
                                       ("dbar_cross_avoid.json", "avoidance")])
def test_what_the_compiled_loop_does_not_cover_runs_the_python_path(name, why, monkeypatch):
    """The robust mode (soft program) and collision avoidance: not covered, said why; the run is the Python
    path's, bit for bit."""
    monkeypatch.setenv(fastloop.PYTHON_LOOP_ENV, "0")
    sc = scenario(name)
    dyn = Dynamics(sc.structure, gravity=sc.gravity)
    ctrl = Controller(dyn, sc.control_spec)
    live = LiveRun(dyn, ctrl, sc.structure.N, np.zeros((3, sc.structure.n)), sc.dt, horizon=20)
    assert why in fastloop.uncovered(ctrl, sc.dt)
    assert live._compiled_loop() is None
    short = {"duration": 20 * sc.dt, "output_dt": None}
    py, fast = run(sc, monkeypatch, True, **short), run(sc, monkeypatch, False, **short)
    assert compiled_share(fast) == 0.0
    assert all(np.array_equal(a, b) for a, b in zip(fields(py).values(), fields(fast).values()))


def test_rest_length_actuation_and_axis_rows_are_not_covered():
    """Rest-length actuation (the string law inverted every step) and rows about an axis ('t': the
    direction depends on the state) stay the Python path's, said why; the plain specs are covered."""
    cases = [(scenario("tbar_control.json"), lambda spec, s: dataclasses.replace(spec, actuation="rest_length"),
              "actuation 'rest_length'"),
             (scenario("t2d1_deploy.json"),
              lambda spec, s: dataclasses.replace(with_twist_damping(spec, s), mode="exact"),
              "rows about an axis ('t', 'r')")]
    for sc, change, why in cases:
        for spec, expected in ((sc.control_spec, None), (change(sc.control_spec, sc.structure), why)):
            ctrl = Controller(Dynamics(sc.structure), spec)
            ctrl.precompute(sc.dt * np.arange(3))
            assert fastloop.uncovered(ctrl, sc.dt) == expected


def test_a_run_too_long_to_pack_its_references_stays_on_the_python_path(monkeypatch):
    """The compiled loop copies the tabulated references; past MAX_PACKED_REFERENCE_BYTES (here made 1 KiB:
    the T-bar's 1001 steps x 4 rows take 94 KiB) the run is the Python path's, said why."""
    sc = scenario("tbar_control.json")
    ctrl = Controller(Dynamics(sc.structure), sc.control_spec)
    ctrl.precompute(sc.dt * np.arange(1001))
    assert fastloop.uncovered(ctrl, sc.dt) is None
    monkeypatch.setattr(fastloop, "MAX_PACKED_REFERENCE_BYTES", 1024)
    assert fastloop.uncovered(ctrl, sc.dt) == "references of 1001 steps x 4 rows too large to pack"


def test_the_studio_path_and_the_cli_path_are_the_same_run(tmp_path, monkeypatch):
    """The studio grows a LiveRun 10 steps at a time, simulate() in 1 % chunks, the CLI writes simulate()'s
    trajectory: all three the same, bit for bit, with the compiled loop."""
    monkeypatch.setenv(fastloop.PYTHON_LOOP_ENV, "0")
    sc = scenario("t2d1_deploy.json")
    kw = {**sc.simulate_kwargs(), "duration": 1.0}
    api = simulate(sc.structure, **kw)
    dyn = Dynamics(sc.structure)
    live = LiveRun(dyn, Controller(dyn, sc.control_spec), api.N[0], api.Nd[0], sc.dt, horizon=100)
    while live.steps < 100 and live.status == "ok":
        live.advance(min(10, 100 - live.steps))
    live.finish()
    studio = live.trajectory()
    from studio.cli import main

    assert main(["simulate", str(ASSETS / "t2d1_deploy.json"), "--out", str(tmp_path / "run"),
                 "--duration", "1.0"]) == 0
    with np.load(tmp_path / "run" / "trajectory.npz") as saved:
        cli = {k: saved[k] for k in ("N", "Nd", "gamma", "residual")}
    assert compiled_share(api) == 1.0 and compiled_share(studio) == 1.0
    control = json.loads((tmp_path / "run" / "summary.json").read_text())["control"]
    assert control["solve_ms_median"] > 0 and control["assemble_ms_median"] == 0  # the step's time, whole
    for k in FIELDS:
        assert np.array_equal(fields(api)[k], fields(studio)[k]), k
        assert np.array_equal(fields(api)[k], cli[k]), k


def test_a_push_is_taken_by_the_python_path_and_the_batches_resume(monkeypatch):
    """A spring pull on the D-bar's controlled node from step 20 to 40: those steps go step by step (the push
    is read at each), the rest in batches; the run agrees with the Python path's to 1e-12 and records the
    same push. (Not the arm nor the T-bar: a push leaves them no exact answer — fallback steps, whose least
    squares the arm's Python path reproduces only to 1e-7 with its own products reordered.)"""
    sc = scenario("dbar_control.json")
    s = sc.structure
    tip = int(sc.control_spec.objectives[0].nodes[0])
    runs = []
    for python in (True, False):
        monkeypatch.setenv(fastloop.PYTHON_LOOP_ENV, "1" if python else "0")
        dyn = Dynamics(s)
        live = LiveRun(dyn, Controller(dyn, sc.control_spec), s.N, np.zeros((3, s.n)), sc.dt, horizon=80)
        for steps, pull in ((20, None), (20, Pull(tip, s.N[:, tip] + [0.01, 0.0, 0.0], 1.0)), (40, None)):
            live.set_pull(pull)
            live.advance(steps)
        live.finish()
        runs.append(live.trajectory())
    py, fast = runs
    assert 0.0 < compiled_share(fast) < 1.0 and compiled_share(py) == 0.0
    assert not py.extra["control_status"].any()
    push = {"push_force": py.extra["push_force"]}
    assert push["push_force"].any() and worst(push, {"push_force": fast.extra["push_force"]})["push_force"] <= 1e-12
    assert {k: v for k, v in worst(fields(py), fields(fast)).items() if v > 1e-12} == {}


def _mixed_controller(seed: int) -> tuple[Controller, float]:
    """A random Class-2 structure under gravity, with a position objective (xyz of two nodes, full 2 x 2
    gains, not symmetric), a velocity one and an acceleration one, moving references, bounds on both sides;
    references tabulated on a grid of dt 0.01 s (as a LiveRun does)."""
    from structures.generators import random_structure

    s = random_structure(14, class_k=2, seed=seed)
    f = [int(i) for i in s.free[:4]]
    Y = s.N[:, f[:2]]
    wave = lambda a, t: (a * np.sin(t), a * np.cos(t), -a * np.sin(t))
    pos = Objective.make("position", f[:2], "xyz", lambda t: tuple(Y + v for v in wave(0.01, t)),
                         psi=[[3.0, 0.8], [-0.2, 2.0]], theta=[[1.0, 0.0], [0.4, 2.0]])
    vel = Objective.make("velocity", [f[2]], "yz", lambda t: tuple(np.full((2, 1), v) for v in wave(0.02, t)), psi=4.0)
    acc = Objective.make("acceleration", [f[3]], "x", lambda t: tuple(np.full((1, 1), v) for v in wave(0.1, t)))
    spec = ControlSpec((pos, vel, acc), gamma_min=0.5, gamma_max=80.0, feedforward=seed % 2 == 0)
    ctrl = Controller(Dynamics(s, gravity=np.array([0.0, 0.0, -9.81])), spec)
    ctrl.precompute(0.01 * np.arange(20))
    return ctrl, 0.01


@pytest.mark.parametrize("seed", range(4))
def test_the_compiled_assembly_is_controller_assemble(seed):
    """Gamma and mu by the kernels (the affine map, Eq. 3.10 exact; the error dynamics of every kind, Eqs.
    3.8, 3.20, 3.24, feed-forward on and off) equal Controller.assemble at random states to 1e-12 of their
    scale."""
    ctrl, dt = _mixed_controller(seed)
    assert fastloop.uncovered(ctrl, dt) is None
    fast = fastloop.FastLoop(ctrl.dyn, ctrl, dt)
    rng = np.random.default_rng(seed)
    s = ctrl.structure
    for k in (0, 7, 19):
        N, Nd = s.N + 0.05 * rng.normal(size=(3, s.n)), rng.normal(size=(3, s.n))
        Gamma, mu = ctrl.assemble(k * dt, N, Nd)
        G2, mu2 = fast.assemble(k, N, Nd)
        assert np.abs(G2 - Gamma).max() <= 1e-12 * np.abs(Gamma).max()
        assert np.abs(mu2 - mu).max() <= 1e-12 * max(1.0, np.abs(mu).max())


@pytest.mark.parametrize("seed", range(4))
def test_the_compiled_newton_is_projection_l2(seed):
    """Eq. 3.28 on random reachable programs with both bounds active: the kernels' Newton converges where
    control.projection_l2 does, to the same minimiser (unique: strictly convex) to 1e-9 N/m."""
    from structures.control import projection_l2

    ctrl, dt = _mixed_controller(seed)
    fast = fastloop.FastLoop(ctrl.dyn, ctrl, dt)
    rng = np.random.default_rng(seed)
    m, a = ctrl.m, ctrl.structure.alpha
    C = rng.normal(size=(m, a))
    d = C @ np.where(rng.random(a) < 0.7, 80.0, rng.uniform(0.5, 80.0, a))  # reachable within the bounds
    y0 = np.linalg.lstsq(C @ C.T, d, rcond=None)[0]
    x, _, ok = projection_l2(C, d, ctrl.lo, ctrl.hi, y0)
    x2, _, outcome = fast.solve(C, d, y0)
    assert ok and outcome == fastloop.NEWTON_CONVERGED
    assert np.sum(x2 <= 0.5) >= 1 and np.sum(x2 >= 80.0) >= 1
    assert np.abs(x2 - x).max() <= 1e-9


@pytest.mark.parametrize("seed", range(2))
def test_the_packed_reference_nodes_are_the_controllers(seed):
    """A compiled batch records its samples' targets gathered from the packed tables at once
    (FastLoop.reference_nodes): Controller.reference_nodes at every step, bit for bit — NaN where no position
    objective sets a coordinate (the velocity and acceleration objectives' nodes), and where two position
    objectives set the same coordinate, the later one's (as the controller writes them in turn)."""
    ctrl, dt = _mixed_controller(seed)
    s = ctrl.structure
    tip = int(s.free[0])
    later = Objective.make("position", [tip], "x", lambda t: tuple(np.full((1, 1), v) for v in (0.3 + t, 1.0, 0.0)))
    spec = dataclasses.replace(ctrl.spec, objectives=(*ctrl.spec.objectives, later))
    for c in (ctrl, Controller(ctrl.dyn, spec)):
        c.precompute(dt * np.arange(20))
        packed = fastloop.FastLoop(c.dyn, c, dt).reference_nodes(np.arange(20))
        for k in range(20):
            assert np.array_equal(packed[k], c.reference_nodes(k * dt), equal_nan=True), k
    assert packed[3][0, tip] == 0.3 + 3 * dt  # the later objective's target
    assert np.isnan(packed[0][:, int(s.free[3])]).all()  # an acceleration objective's node: no target


def _inner_product_cholesky(A: np.ndarray) -> np.ndarray:
    """L of A = L L^T in plain Python floats by the inner-product form, L[j, i] = (A[j, i] - sum_p<i L[j, p]
    L[i, p]) / L[i, i] with p increasing: the order of operations the kernels' factorisation keeps."""
    n = len(A)
    L = [[0.0] * n for _ in range(n)]
    for j in range(n):
        for i in range(j + 1):
            v = float(A[j, i])
            for p in range(i):
                v -= L[j][p] * L[i][p]
            L[j][i] = v / L[i][i] if i < j else math.sqrt(v)
    return np.array(L)


def _substitution(L: np.ndarray, x: np.ndarray) -> np.ndarray:
    """(L L^T)^-1 x in plain Python floats: forward, then back substitution, each sum in increasing index."""
    n = len(x)
    y = [0.0] * n
    for i in range(n):
        v = float(x[i])
        for p in range(i):
            v -= L[i, p] * y[p]
        y[i] = v / L[i, i]
    z = [0.0] * n
    for i in range(n - 1, -1, -1):
        v = y[i]
        for p in range(i + 1, n):
            v -= L[p, i] * z[p]
        z[i] = v / L[i, i]
    return np.array(z)


@pytest.mark.parametrize("n", [1, 5, 11, 12, 13, 33, 46])
def test_the_reorganised_linear_algebra_keeps_every_bit(n):
    """The kernels' Cholesky takes four rows together from order 12 on: it, the substitutions and Newton's
    residual must give the plain sums' numbers bit for bit (the RK4 kernel is the Python path's too, and the
    compiled loop's agreement with it rests on that), and the factorisation must still refuse a matrix that is
    not positive definite."""
    rng = np.random.default_rng(n)
    M = rng.normal(size=(n, n))
    A = M @ M.T + 0.1 * np.eye(n)
    L = np.empty((n, n))
    assert kernels._cholesky(A, L)
    assert np.array_equal(np.tril(L), _inner_product_cholesky(A))
    X = rng.normal(size=(n, 7))
    solved = X.copy()
    kernels._cholesky_solve(L, solved)
    assert np.array_equal(solved, np.stack([_substitution(L, X[:, c]) for c in range(7)], axis=1))
    C, x, d, F = rng.normal(size=(n, 9)), rng.normal(size=9), rng.normal(size=n), np.empty(n)
    rows = [sum((C[r, j] * x[j] for j in range(9)), 0.0) - d[r] for r in range(n)]
    assert kernels._newton_residual(C, x, d, F) == math.sqrt(sum((v * v for v in rows), 0.0))
    assert np.array_equal(F, rows)
    A[n // 2, n // 2] = -1.0
    assert not kernels._cholesky(A, L)


# ---------------------------------------------------------------------------------------------- the motor schedule
def _every_element_every_step(x, a, b, g, xmin, iterations):
    """The step-averaged inversion's Newton as written before it skipped fixed points: every element takes
    every step (strings.rest_lengths); also how many elements each step moved."""
    moved = []
    for _ in range(iterations):
        lx = np.log(x)
        slope = a * lx - b / x
        step = np.divide(a * (1.0 - x + x * lx) - b * lx - g, slope, out=np.zeros_like(x), where=slope < 0)
        new = np.clip(x - step, xmin, 1.0)
        moved.append(int((new != x).sum()))
        x = new
    return x, moved


def test_the_schedule_newton_stopping_elements_at_their_fixed_points_keeps_every_bit():
    """Strings slack for part of a step over a wide range of stiffness, damping and length change: the
    inversion that iterates only the elements still moving gives every element's 8th iterate bit for bit.
    The data make it matter: elements settle at every step, a third still alternate by an ulp at the last
    (dropping an element one step early, or one that moved, changes bits)."""
    from structures import strings

    rng = np.random.default_rng(11)
    size = 20000
    k = 10.0 ** rng.uniform(1, 5, size)
    hi = rng.uniform(0.1, 2.0, size)
    lo = hi * (1.0 - 10.0 ** rng.uniform(-6, -1, size))
    a = k * hi / (hi - lo)
    b = np.where(rng.random(size) < 0.5, 10.0 ** rng.uniform(-1, 3, size), 0.0)
    g = k * rng.uniform(0.0, 0.2, size) * (hi - lo) / hi
    xmin = lo / hi
    x0 = np.maximum(1.0 - np.sqrt(2.0 * g / a), xmin)
    want, moved = _every_element_every_step(x0.copy(), a, b, g, xmin, strings._NEWTON_ITERATIONS)
    assert moved[0] > moved[3] > moved[-1] > 0  # elements settling at different steps, some never
    got = strings._newton_fraction(x0.copy(), a, b, g, xmin)
    assert np.array_equal(got, want)
