"""The shape controller (thesis Ch. 3): exactness, the case studies of Sections 3.7-3.8, bounds, fallback."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.linalg import expm

from structures import StructureError, presets
from structures.control import Controller, ControlSpec, Objective
from structures.diagnostics import diagnose
from structures.dynamics import Dynamics
from structures.generators import random_structure
from structures.integrate import project_state
from structures.simulate import LiveRun, simulate
from structures.thesis import class1_gamma_mu


def hold(Y):
    Y = np.asarray(Y, dtype=float)
    z = np.zeros_like(Y)
    return lambda t: (Y, z, z)


def tbar_spec(**kw) -> ControlSpec:
    """Section 3.7: n1, n2 to (0.5, 0.5), L = [[1,0,0],[0,1,0]], Psi = 3I, Theta = I."""
    return ControlSpec((Objective.make("position", [0, 1], "xy", hold([[0.5, 0.5], [0.5, 0.5]]), psi=3,
                                       theta=1),), **kw)


def dbar_controlled():
    """Section 3.8: n1 pinned at (-1, 0); the two added strings run from n2 and n4 to anchors at (2, -1) and
    (2, 1), horizontal, to the right of the D-bar (the thesis does not say where they end)."""
    return presets.build("dbar", {"pinned": [0], "anchors": [[2, -1], [2, 1]], "extra_strings": [[1, 4], [3, 5]]})


# ------------------------------------------------------------------------------------ exactness
@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize("k", [1, 2, 3])
def test_affine_map_is_exact(seed, k):
    """N'' = a0 + A gamma reproduces the dynamics for any gamma (lambda, i.e. the joint forces, solved as
    functions of gamma) to 1e-10."""
    s = random_structure(12, class_k=k, seed=seed, pinned=seed % 2)
    rng = np.random.default_rng(seed)
    dyn = Dynamics(s, W=rng.normal(size=(3, s.n)))
    N, Nd, _ = project_state(dyn, s.N, rng.normal(size=(3, s.n)))
    ctrl = Controller(dyn, ControlSpec((Objective.make("position", list(s.free[:3]), "xyz", hold(np.zeros((3, 3)))),)))
    am = ctrl.affine(N, Nd, s.free)
    for _ in range(3):
        gamma = rng.uniform(0, 30, s.alpha)
        ref = dyn.accelerations(N, Nd, gamma)[:, s.free]
        assert np.abs(am.accelerations(gamma) - ref).max() <= 1e-10 * max(1, np.abs(ref).max())


@pytest.mark.parametrize("seed", range(4))
def test_class1_gamma_mu_equal_eq_3_17(seed):
    """For Class-1 structures Gamma and mu equal Eq. 3.17 (thesis form: no feed-forward) to 1e-10."""
    s = random_structure(10, class_k=1, seed=seed)
    rng = np.random.default_rng(seed)
    dyn = Dynamics(s, W=rng.normal(size=(3, s.n)))
    N, Nd, _ = project_state(dyn, s.N, rng.normal(size=(3, s.n)))
    nodes, Y = [1, 4, 7], rng.normal(size=(2, 3))
    Psi, Theta = np.diag([1.0, 2.0, 3.0]), np.array([[2.0, 0.3, 0], [0.3, 1.0, 0], [0, 0, 1.5]])
    obj = Objective.make("position", nodes, "xz", hold(Y), psi=Psi, theta=Theta)
    G, mu = Controller(dyn, ControlSpec((obj,), feedforward=False)).assemble(0.0, N, Nd)
    G3, mu3 = class1_gamma_mu(s, N, Nd, np.eye(3)[[0, 2]], obj.R(s.n), Y, Psi, Theta, W=dyn.W)
    assert np.abs(G + G3).max() <= 1e-10 * np.abs(G).max()  # the thesis writes the system negated
    assert np.abs(mu + mu3).max() <= 1e-10 * max(1, np.abs(mu).max())


def test_non_positive_definite_gains_are_refused():
    with pytest.raises(StructureError, match=r"objective.psi: must be positive definite"):
        Objective.make("position", [0, 1], "xy", hold(np.zeros((2, 2))), psi=[[1, 0], [0, -1]])
    with pytest.raises(StructureError, match=r"objective.theta: must be positive definite"):
        Objective.make("position", [0], "x", hold([[0.0]]), theta=0.0)


def test_pinned_objective_node_is_refused():
    s = dbar_controlled()
    with pytest.raises(StructureError, match=r"control.objectives\[0\].nodes: node index 0 \(n1\) is pinned"):
        Controller(Dynamics(s), ControlSpec((Objective.make("position", [0], "x", hold([[0.0]])),)))


# ------------------------------------------------------------------------------------ case studies
def test_tbar_position_control_rotated_numbering():
    """Section 3.7 with the numbering rotated by 180 degrees (n1 = (1,0), n2 = (0,1)): the thesis's figures."""
    s = presets.build("tbar", {"numbering": "rotated"})
    tr = simulate(s, duration=10.0, dt=0.01, control=tbar_spec())
    assert tr.ok
    after8 = tr.t >= 8.0 - 1e-9
    assert np.abs(tr.N[after8][:, :2, :2] - 0.5).max() <= 0.05  # within 0.05 m by t = 8 s
    assert tr.gamma.min() >= -1e-6 and tr.gamma.max() <= 0.5 + 1e-6  # 0 <= gamma <= 0.5 N/m
    assert np.median(tr.extra["residual"]) <= 1e-12
    assert not np.any(tr.extra["control_status"])


def test_tbar_position_control_printed_numbering_differs():
    """With Section 2.8's numbering as printed the manoeuvre passes through a collinear pose: it takes two
    hundred times the force densities and ends further off (shipped for comparison)."""
    s = presets.build("tbar")
    tr = simulate(s, duration=10.0, dt=0.01, control=tbar_spec())
    assert tr.gamma.max() > 10.0
    assert np.abs(tr.N[-1][:2, :2] - 0.5).max() > 0.03


def test_dbar_position_control():
    """Section 3.8: n3 to (0.5, 0.5) within 5 mm by 10 s; the overshoot (thesis: about 0.1 m in x and y)."""
    s = dbar_controlled()
    spec = ControlSpec((Objective.make("position", [2], "xy", hold([[0.5], [0.5]]), psi=1, theta=1),))
    tr = simulate(s, duration=10.0, dt=0.01, control=spec)
    assert tr.ok
    assert np.abs(tr.N[-1][:2, 2] - 0.5).max() <= 5e-3
    overshoot_x = 0.5 - tr.N[:, 0, 2].min()
    overshoot_y = tr.N[:, 1, 2].max() - 0.5
    assert 0.05 < overshoot_x < 0.12 and 0.05 < overshoot_y < 0.12  # 0.082 m each here
    assert np.median(tr.extra["residual"]) <= 1e-12
    assert tr.bar_error.max() <= 1e-12


def test_dbar_without_added_strings_is_diagnosed_unreachable():
    """The plain pinned D-bar cannot move n3 off its axis; every node pair is already joined, so the
    diagnostics suggest strings to new fixed anchors (what the thesis did by hand, Sec. 3.8), and adding the
    first suggestion makes the program feasible at t = 0."""
    s = presets.build("dbar", {"pinned": [0]})
    spec = ControlSpec((Objective.make("position", [2], "xy", hold([[0.5], [0.5]])),))
    d = diagnose(s, spec)
    assert d.rows == 2 and d.strings == 2 and d.rank == 1
    assert not d.feasible and d.unmet == ["y(n3)"]
    assert d.suggestions == [] and len(d.anchor_suggestions) >= 1
    (node, point), = d.anchor_suggestions[0]
    fixed = presets.build("dbar", {"pinned": [0], "anchors": [list(point[:2])], "extra_strings": [[node, 4]]})
    assert diagnose(fixed, spec, suggest=False).feasible


def test_tbar_rank_and_self_stress():
    """The 2D T-bar's Gamma is 4 x 4 of rank 3: uniform gamma is a self-stress."""
    d = diagnose(presets.build("tbar", {"numbering": "rotated"}), tbar_spec())
    assert d.rank == 3 and d.rows == 4
    assert d.self_stresses.shape == (1, 4)
    np.testing.assert_allclose(d.self_stresses[0], np.ones(4), atol=1e-12)
    assert d.feasible


# ------------------------------------------------------------------------------------ closed-loop law
@pytest.mark.parametrize("seed", range(3))
def test_error_dynamics_follow_the_linear_law(seed):
    """Random reachable targets for n1, n2 of the rotated T-bar: while the program is feasible the error
    obeys E'' + E' Psi + E Theta = 0. Reachable: Gamma has rank 3 of 4 rows at every state (the uniform
    self-stress), so only targets that keep the mirror symmetry about y = x of the rotated T-bar
    (n1 = (a, b), n2 = (b, a)) are met exactly all along.
    With gamma held over each step (zero-order hold, what a digital controller does) the deviation is
    first order in dt."""
    s = presets.build("tbar", {"numbering": "rotated"})
    a, b = np.random.default_rng(seed).uniform(0.3, 0.7, 2)
    Y = np.array([[a, b], [b, a]])
    psi, theta = 3.0, 1.0
    spec = ControlSpec((Objective.make("position", [0, 1], "xy", hold(Y), psi=psi, theta=theta),))
    E0 = s.N[:2, :2] - Y
    devs = []
    for dt in (0.01, 0.005):
        tr = simulate(s, duration=6.0, dt=dt, control=spec)
        assert not np.any(tr.extra["control_status"]) and np.median(tr.extra["residual"]) <= 1e-12
        # each entry: e'' + psi e' + theta e = 0 from e(0) = E0, e'(0) = 0 (the structure starts at rest)
        C = np.array([[0.0, 1.0], [-theta, -psi]])
        phi = np.array([expm(C * t)[0, 0] for t in tr.t])
        devs.append(np.abs(tr.N[:, :2, :2] - Y - phi[:, None, None] * E0).max())
    assert devs[1] <= 5e-3 * np.abs(E0).max()
    assert 1.6 < devs[0] / devs[1] < 2.4  # first order in dt: the hold, not the law


def test_bounds_and_fallback():
    """gamma_max is respected; a target no gamma within the bounds can reach is flagged, not a crash."""
    s = presets.build("tbar", {"numbering": "rotated"})
    tr = simulate(s, duration=2.0, dt=0.01, control=tbar_spec(gamma_max=0.2))
    assert tr.gamma.max() <= 0.2 + 1e-9
    assert np.any(tr.extra["control_status"] == 1)  # steps the bound made infeasible are flagged
    assert np.all(np.isfinite(tr.N))


@pytest.mark.parametrize("cost", ["l1", "max", "l2-ref"])
def test_other_costs_meet_the_objectives(cost):
    s = presets.build("tbar", {"numbering": "rotated"})
    spec = tbar_spec(cost=cost, gamma_ref=0.1 if cost == "l2-ref" else None)
    ctrl = Controller(Dynamics(s), spec)
    step = ctrl.step(0.0, s.N, np.zeros((3, 4)))
    assert step.status == "solved" and step.residual <= 1e-6
    assert step.gamma.min() >= -1e-9


def test_rest_length_actuation_tracks_the_ideal_run():
    """Driving the strings through rest lengths (the string law solved for rho so that gamma averages to the
    command over each step, ``strings.rest_lengths(over=dt)``) instead of gamma: the same manoeuvre, 0.7 mm
    off the ideal run at worst (5 cm when rho came from the mid-step length, 15 cm from the step's start). A
    hard case: k = 100 N/m against commands of 0.5 N/m, and string s1 (n1-n2) shrinks towards zero length as
    both nodes go to (0.5, 0.5)."""
    s = presets.build("tbar", {"numbering": "rotated"})
    ideal = simulate(s, duration=10.0, dt=0.01, control=tbar_spec())
    real = simulate(s, duration=10.0, dt=0.01, control=tbar_spec(actuation="rest_length"))
    assert real.ok
    gap = np.abs(real.N - ideal.N).max()
    assert gap <= 0.002  # 0.00072 m here
    assert np.abs(real.N[-1][:2, :2] - 0.5).max() <= 0.015  # 0.0128 m, as the ideal run
    rho = real.extra["rest_length_command"]
    L = np.linalg.norm(real.N[:, :, s.strings[:, 1]] - real.N[:, :, s.strings[:, 0]], axis=1)
    assert np.all(rho > 0) and np.all(rho <= 1.05 * L)  # taut: rest lengths just under the lengths


def test_rest_length_actuation_with_damped_strings_and_thick_bars():
    """The same with damped strings (z = 1 N s/m: Eq. A.2's damping term is inverted along with the rest)
    and thick bars (r = 0.05 m): about a centimetre off the ideal run at worst, and at the target as closely
    as the ideal run (12.8 mm at t = 10 s). Inverting the law without its damping term is 0.14 m off the
    ideal run, with it negated 0.46 m. The worst gap is not a sharp figure: the run has a discrete event
    near t = 0.3 s that round-off decides (a 1e-14 N/m change of the first answer leaves the runs 2e-16 m
    apart for 20 steps, then 3e-5 m), and equally valid answers of Eq. 3.28 (within Newton's certificate)
    give 4.6 to 16.5 mm."""
    s = presets.build("tbar", {"numbering": "rotated"})
    s = s.replace(damping=np.full(s.alpha, 1.0), bar_radius=np.full(s.beta, 0.05))
    ideal = simulate(s, duration=10.0, dt=0.01, control=tbar_spec())
    real = simulate(s, duration=10.0, dt=0.01, control=tbar_spec(actuation="rest_length"))
    assert ideal.ok and real.ok
    assert np.abs(real.N - ideal.N).max() <= 0.025
    assert np.abs(real.N[-1][:2, :2] - 0.5).max() <= 0.015


# ------------------------------------------------------------------------------------ the T2D1 arm
def arm_case(feedforward=True):
    """Section 4.3: the x of all 25 free nodes follow the kinematic deployment model while the end
    effector goes from x = 1 to x = 7 along a half-cosine over 3 s, then holds 2 s; Psi = 20I, Theta = 30I."""
    from structures.trajectories import arm_deployment_reference

    s = presets.build("t2d1-arm")
    free = [int(i) for i in s.free]
    ref = arm_deployment_reference(s, profile="half-cosine", x1=7.0, T=3.0, hold=2.0)

    def xref(t):
        N, Nd, Ndd = ref(t)
        return N[[0]][:, free], Nd[[0]][:, free], Ndd[[0]][:, free]

    spec = ControlSpec((Objective.make("position", free, "x", xref, psi=20, theta=30),), feedforward=feedforward)
    return s, spec


def tilted(s, degrees=1.0):
    """The arm's free nodes turned about the z axis through the base end n1 (bar lengths kept)."""
    a = np.radians(degrees)
    Rz = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])
    N = np.array(s.N)
    N[:, s.free] = Rz @ N[:, s.free]
    return N


def test_arm_deployment_with_feedforward():
    s, spec = arm_case()
    tr = simulate(s, duration=5.0, dt=0.01, control=spec)
    assert tr.ok
    assert abs(tr.N[-1][0, 22] - 7.0) <= 3e-5  # end effector n23 (1.04e-5 m here)
    # tracking along the whole manoeuvre: every free node's x against the reference at every sample
    # (6.2e-4 m at worst, at t = 1.37 s: the lag of the zero-order hold; without feed-forward 1.8 m)
    track = np.abs(tr.N[:, 0, s.free] - tr.extra["reference"][:, 0, s.free])
    assert track.max() <= 1e-3
    assert track[tr.t >= 4.0].max() <= 1e-4  # settled during the hold (1.5e-5 m here)
    assert tr.extra["residual"].max() <= 1e-8  # every step
    mids = [1, 8, 15, 19]  # n2, n9, n16, n20: from z = 1 to z = 0.5 in the y = 0 plane (Sec. 4.3)
    np.testing.assert_allclose(tr.N[-1][2, mids], 0.5, atol=1e-3)
    assert np.abs(tr.N[:, 1, mids]).max() <= 1e-9
    assert tr.bar_error.max() <= 1e-12


def test_arm_deployment_thesis_form():
    """Without feed-forward (the thesis's Eq. 3.8 with a moving reference): peak force density near 47 N/m
    at t = 0.7 s (thesis: about 45 N/m at 1 s), and the end effector misses 1 cm by a few centimetres."""
    s, spec = arm_case(feedforward=False)
    tr = simulate(s, duration=5.0, dt=0.01, control=spec)
    assert tr.ok
    k, j = np.unravel_index(np.argmax(tr.gamma), tr.gamma.shape)
    assert 44.0 <= tr.gamma.max() <= 50.0 and 0.5 <= tr.t[k] <= 0.9
    assert 0.02 <= abs(tr.N[-1][0, 22] - 7.0) <= 0.06  # 0.037 m here
    track = np.abs(tr.N[:, 0, s.free] - tr.extra["reference"][:, 0, s.free]).max()
    assert 1.0 <= track <= 2.5  # 1.8 m at worst, at t = 2 s: what the feed-forward removes


def test_arm_trap_rank_21():
    """Gamma has 25 rows but rank 21: per D-bar, the x-accelerations of its middle nodes sum to 1.5 times
    those of its two ends."""
    s, spec = arm_case()
    d = diagnose(s, spec, suggest=False)
    assert d.rows == 25 and d.rank == 21 and len(d.redundant) == 4
    assert "x(n5) - 0.6667 x(n2) - 0.6667 x(n3) - 0.6667 x(n4)" in d.redundant[2] or any(
        r.startswith("x(n5)") and r.count("0.6667") == 3 for r in d.redundant)


def test_arm_tilted_diverges_exact_and_survives_robust():
    from structures.control import with_twist_damping

    s, spec = arm_case()
    N0 = tilted(s, 1.0)
    exact = simulate(s, duration=5.0, dt=0.01, control=spec, initial_nodes=N0)
    assert exact.status.startswith("diverged") and exact.t[-1] < 1.2
    robust = simulate(s, duration=5.0, dt=0.01, control=with_twist_damping(spec, s), initial_nodes=N0)
    assert robust.ok
    assert np.linalg.norm(robust.N[-1][:, 22] - [7.0, 0.0, 0.0]) <= 0.01  # 3e-4 m here
    assert robust.bar_error.max() <= 1e-12


def test_tilted_arm_scenario_file_survives_in_robust_mode():
    """assets/t2d1_deploy_tilted.json: the shipped tilted case, through the file format's "robust" section."""
    from pathlib import Path

    from structures.formats import load_scenario

    sc = load_scenario(Path(__file__).parent.parent / "assets" / "t2d1_deploy_tilted.json")
    assert sc.control_spec.mode == "soft" and len(sc.control_spec.objectives) == 2
    tr = simulate(sc.structure, **sc.simulate_kwargs())
    assert tr.ok
    assert np.linalg.norm(tr.N[-1][:, 22] - [7.0, 0.0, 0.0]) <= 0.01


# ------------------------------------------------------------------------------------ the fast solvers
@pytest.mark.parametrize("seed", range(5))
def test_fast_solvers_agree_with_clarabel(seed):
    """The warm-started solvers of the hot path (semismooth Newton for Eq. 3.28, a primal-dual active set
    for the soft program) return Clarabel's minimisers: they certify KKT, and the program is strictly convex."""
    from structures.control import _ClarabelQP, bounded_least_squares, projection_l2

    rng = np.random.default_rng(seed)
    m, n = 8, 20
    C = rng.normal(size=(m, n))
    C[-1] = C[0] + C[1]  # a redundant row, as the T-bar's and the arm's Gamma have
    d = C @ np.abs(rng.normal(size=n))  # reachable with gamma >= 0
    lo, hi = np.zeros(n), np.full(n, 2.0)
    x, _, ok = projection_l2(C, d, lo, hi, np.linalg.lstsq(C @ C.T, d, rcond=1e-12)[0])
    ref, st = _ClarabelQP(n, m, lo, hi, dense_P=False).solve(C, d, None, np.zeros(n))
    assert ok and st == "Solved"
    assert np.abs(x - ref).max() <= 1e-6 and np.linalg.norm(C @ x - d) <= 1e-9
    w, eps = rng.uniform(0.5, 2.0, m), 1e-3
    d2 = rng.normal(size=m) * 5  # generally not reachable: the soft program's job
    xs, ok = bounded_least_squares(C, d2, w, eps, lo, hi)
    P = 2 * (C.T @ (w[:, None] * C) + eps * np.eye(n))
    refs, st = _ClarabelQP(n, 0, lo, hi, dense_P=True).solve(None, None, P, -2 * C.T @ (w * d2))
    assert ok and st == "Solved"
    assert np.abs(xs - refs).max() <= 1e-6


def _kkt_violation(C: np.ndarray, d: np.ndarray, lo: np.ndarray, hi: np.ndarray, x: np.ndarray) -> float:
    """How far x is from the minimiser of 1/2 ||x||^2 s.t. C x = d, lo <= x <= hi (Eq. 3.28), by its KKT
    conditions: x = C^T y + z with z = 0 on the strings strictly inside their bounds, z >= 0 at lo, z <= 0
    at hi (y by least squares on the inside strings); the largest violation, N/m (with C x - d and the
    bounds' own violations)."""
    tol = 1e-7
    inside = (x > lo + tol) & (x < hi - tol)
    y = np.linalg.lstsq(C[:, inside].T, x[inside], rcond=None)[0]
    z = x - C.T @ y
    worst = [np.abs(C @ x - d).max(), np.abs(z[inside]).max(initial=0.0),
             (-z[~inside & (x <= lo + tol)]).max(initial=0.0), z[~inside & (x >= hi - tol)].max(initial=0.0),
             (lo - x).max(), (x - hi).max()]
    return float(max(worst))


def test_newton_converges_where_the_free_strings_lose_rank():
    """The arm's first answer, cold-started (Sec. 4.3, the stowed shape): the bound-free least-norm start
    leaves 21 strings free whose columns of Gamma have rank 15 of 21, and unregularised Newton steps of 1e13
    along J's null directions cycle between two free sets until the iterations run out. The regularised
    method converges, to the minimiser an independent OSQP solve finds (KKT met)."""
    import cvxpy as cp

    from structures.control import projection_l2

    s, spec = arm_case()
    ctrl = Controller(Dynamics(s), spec)
    Gamma, mu = ctrl.assemble(0.0, s.N, np.zeros((3, s.n)))
    y0 = np.linalg.lstsq(Gamma @ Gamma.T, mu, rcond=1e-12)[0]
    free = Gamma.T @ y0 > ctrl.lo
    assert np.linalg.matrix_rank(Gamma[:, free]) < np.linalg.matrix_rank(Gamma) == 21  # the hard start
    x, y, ok = projection_l2(Gamma, mu, ctrl.lo, ctrl.hi, y0)
    assert ok and np.linalg.norm(Gamma @ x - mu) <= 1e-10 * max(1.0, np.abs(mu).max())
    hi = np.full(s.alpha, np.inf)
    assert _kkt_violation(Gamma, mu, ctrl.lo, hi, x) <= 1e-8
    ref = cp.Variable(s.alpha)
    cp.Problem(cp.Minimize(cp.sum_squares(ref)), [Gamma @ ref == mu, ref >= ctrl.lo]).solve(
        solver="OSQP", eps_abs=1e-11, eps_rel=1e-11, max_iter=200000, polishing=True)
    assert np.abs(x - ref.value).max() <= 1e-6 * max(1.0, np.abs(x).max())


def test_the_arm_runs_on_newton_at_every_step(monkeypatch):
    """The deployment under the Python path: every step's answer is Newton's (none goes to Clarabel or the
    fallback), also in the thesis's form without feed-forward, whose answers ran out of Newton iterations
    at 205 of 501 steps before the regularisation."""
    monkeypatch.setenv("TENSEGRITY_PYTHON_LOOP", "1")
    for feedforward in (True, False):
        s, spec = arm_case(feedforward)
        dyn = Dynamics(s)
        ctrl = Controller(dyn, spec)
        solvers = []
        original = ctrl.solve

        def solve(Gamma, mu, original=original, solvers=solvers):
            g, status, solver = original(Gamma, mu)
            solvers.append(solver)
            return g, status, solver

        ctrl.solve = solve
        live = LiveRun(dyn, ctrl, s.N, np.zeros((3, s.n)), 0.01, horizon=500)
        live.advance(500)
        assert len(solvers) == 501 and set(solvers) == {"newton"}


def test_clarabel_answers_when_newton_fails(monkeypatch):
    """Newton made to report failure: Controller.solve's Clarabel path (with its polish) gives the minimiser
    of Eq. 3.28 on a reachable random program whose answer sits on both bounds: KKT met to 2e-8, the same
    point as an independent OSQP solve, status "solved". Then a closed loop run that way (the T-bar with
    gamma_max at 0.5 N/m, which its answers reach) matches the normal one."""
    import cvxpy as cp

    import structures.control as control

    calls = []

    def failing(C, d, lo, hi, y, **kw):
        calls.append(1)
        return np.zeros(C.shape[1]), y, False

    s = random_structure(12, class_k=1, seed=3)
    spec = ControlSpec((Objective.make("position", [0, 1, 2], "xyz", hold(np.zeros((3, 3)))),),
                       gamma_min=0.5, gamma_max=3.0)
    ctrl = Controller(Dynamics(s), spec)
    rng = np.random.default_rng(0)
    m, a = spec.rows, s.alpha
    C = rng.normal(size=(m, a))
    d = C @ np.where(rng.random(a) < 0.7, 3.0, rng.uniform(0.5, 3.0, a))  # reachable within the bounds
    lo, hi = np.full(a, 0.5), np.full(a, 3.0)
    monkeypatch.setattr(control, "projection_l2", failing)
    g, status, solver = ctrl.solve(C, d)
    assert calls and status == "solved" and solver == "Solved"
    assert np.sum(g - 0.5 <= 1e-9) >= 3 and np.sum(3.0 - g <= 1e-9) >= 3  # both bounds active (5 and 4)
    assert _kkt_violation(C, d, lo, hi, g) <= 2e-8  # 4.2e-9 N/m here (an interior point's accuracy)
    x = cp.Variable(a)
    cp.Problem(cp.Minimize(cp.sum_squares(x)), [C @ x == d, x >= lo, x <= hi]).solve(
        solver="OSQP", eps_abs=1e-11, eps_rel=1e-11, max_iter=200000, polishing=True)
    assert np.abs(g - x.value).max() <= 1e-6
    # the closed loop with Clarabel alone: the same run as with Newton (the minimiser is unique)
    rot = presets.build("tbar", {"numbering": "rotated"})
    monkeypatch.undo()
    newton = simulate(rot, duration=1.0, dt=0.01, control=tbar_spec(gamma_max=0.5))
    monkeypatch.setattr(control, "projection_l2", failing)
    monkeypatch.setenv("TENSEGRITY_PYTHON_LOOP", "1")  # the Python path's Newton (the compiled loop has its own)
    before = len(calls)
    clar = simulate(rot, duration=1.0, dt=0.01, control=tbar_spec(gamma_max=0.5))
    assert len(calls) - before == 101  # Newton "failed" at every step: Clarabel answered them all
    assert not np.any(clar.extra["control_status"])
    assert np.abs(clar.N - newton.N).max() <= 1e-8
    assert clar.extra["residual"].max() <= 1e-8


def test_run_directory_round_trip(tmp_path):
    """Trajectory.save writes trajectory.npz, summary.json and structure.json; Trajectory.load reads all
    back (the closed-loop extras, the reference targets included)."""
    from structures.simulate import Trajectory

    s = presets.build("tbar", {"numbering": "rotated"})
    tr = simulate(s, duration=0.5, dt=0.01, control=tbar_spec())
    tr.save(tmp_path / "run")
    back = Trajectory.load(tmp_path / "run")
    assert back.status == "ok" and back.structure.n == 4
    np.testing.assert_array_equal(back.N, tr.N)
    np.testing.assert_array_equal(back.extra["residual"], tr.extra["residual"])
    ref = back.extra["reference"]
    assert ref.shape == (51, 3, 4) and np.all(ref[:, :2, :2] == 0.5) and np.isnan(ref[:, :, 2:]).all()
    with pytest.raises(StructureError, match=r"not a run directory \(no trajectory.npz"):
        Trajectory.load(tmp_path)
