"""Collision-avoiding control (structures.avoidance and the controller's barrier rows).

The barrier rows are checked against an independent formulation: the clearance of each pair measured by the
exact segment distance along the motion N(tau) = N + tau N' + tau^2/2 N'' (N'' from the simulator's own
dynamics, not the controller's affine map), differentiated by finite differences."""

from __future__ import annotations

import numpy as np
import pytest

from structures import avoidance, collisions
from structures.avoidance import Avoidance, barrier
from structures.collisions import GROUND, ClearanceSettings, segment_distance
from structures.control import Controller, ControlSpec, Objective
from structures.dynamics import Dynamics
from structures.generators import random_structure
from structures.model import Structure, StructureError


def pair_clearance(model: collisions.MemberPairs, N: np.ndarray, pair: np.ndarray, node: int = -1) -> float:
    """Clearance of one pair in shape N by the segment distance (or, for the ground z = 0, of ``node``: its
    height less the thickest radius of the members that end there)."""
    i, j = (int(x) for x in pair)
    if j == GROUND:
        at = (model.ends == node).any(axis=1)
        assert at[i]  # the row is named after a member that ends there
        return float(N[2, node] - model.radius[at].max())
    a, b = model.ends[i], model.ends[j]
    d = segment_distance(N[:, a[0]], N[:, a[1]], N[:, b[0]], N[:, b[1]]).distance[0]
    return float(d - model.radius[i] - model.radius[j])


def accelerations_of(ctrl: Controller, N: np.ndarray, Nd: np.ndarray):
    def acc(nodes: np.ndarray):
        am = ctrl.affine(N, Nd, nodes)
        return am.a0, am.A
    return acc


@pytest.mark.parametrize("seed, ground", [(0, None), (1, None), (2, 0.0), (3, None)])
def test_barrier_rows_match_the_clearance_along_the_true_motion(seed, ground):
    s = random_structure(14, class_k=1 + seed % 2, seed=seed, pinned=2)
    rng = np.random.default_rng(seed)
    N = s.N.copy()
    if ground is not None:
        N[2] -= N[2].min() - 0.02  # the lowest end 2 cm over the ground
        s = Structure.build(N, s.bars, s.strings, bar_mass=s.bar_mass, bar_radius=s.bar_radius * 0.1,
                            stiffness=s.stiffness, rest_length=s.rest_length, pinned=s.pinned)
    Nd = rng.normal(scale=0.5, size=N.shape)
    Nd[:, list(s.pinned)] = 0.0
    dyn = Dynamics(s, gravity=np.array([0.0, 0.0, -9.81]))
    target = lambda t: (np.zeros((1, 1)), np.zeros((1, 1)), np.zeros((1, 1)))
    free = int(s.free[0])
    ctrl = Controller(dyn, ControlSpec((Objective.make("position", [free], "x", target),)))
    av = Avoidance(d_min=0.001, margin=5.0, rate=7.0, clearance=ClearanceSettings(ground=ground))
    model = av.clearance.pairs(s)
    bar = barrier(model, av, N, Nd, accelerations_of(ctrl, N, Nd))
    assert bar.rows >= 5  # the case measures many pairs (and ground ends)
    if ground is not None:
        assert (bar.pairs[:, 1] == GROUND).any()
    gamma = rng.uniform(0.0, 30.0, s.alpha)
    Ndd = dyn.accelerations(N, Nd, gamma)  # the simulator's dynamics, not the controller's map
    path = lambda tau: N + tau * Nd + 0.5 * tau * tau * Ndd
    hdd = bar.slack(gamma) - 2 * av.rate * bar.hd - av.rate ** 2 * (bar.h - av.backoff)  # the rows' h''

    def derivatives(pair: np.ndarray, node: int, eps: float) -> tuple[float, float]:
        d = [pair_clearance(model, path(tau), pair, node) for tau in (-eps, 0.0, eps)]
        return (d[2] - d[0]) / (2 * eps), (d[2] - 2 * d[1] + d[0]) / eps ** 2

    for k, (pair, node) in enumerate(zip(bar.pairs, bar.ground_node)):
        assert bar.h[k] == pytest.approx(pair_clearance(model, N, pair, node) - av.d_min, abs=1e-12)
        (d1a, d2a), (d1b, d2b) = derivatives(pair, node, 2e-5), derivatives(pair, node, 1e-5)
        # Richardson: central differences err by O(eps^2); (4 f(eps/2) - f(eps)) / 3 by O(eps^4)
        assert bar.hd[k] == pytest.approx((4 * d1b - d1a) / 3, rel=1e-8, abs=1e-9)
        assert hdd[k] == pytest.approx((4 * d2b - d2a) / 3, rel=1e-5, abs=1e-4)


# ---------------------------------------------------------------------------------------------- closed loop
def run_scenario(name: str, **changes):
    from structures.formats import load_scenario
    from structures.simulate import simulate

    sc = load_scenario(f"assets/{name}.json")
    if changes:
        sc = sc.replace(**changes)
    traj = simulate(sc.structure, **sc.simulate_kwargs())
    clear = collisions.run_clearance(sc.structure, traj.N, traj.t, pairs=sc.clearance.pairs(sc.structure),
                                     ground=sc.clearance.ground)
    return sc, traj, clear


@pytest.mark.parametrize("plain, kept", [("dbar_cross", "dbar_cross_avoid"),
                                         ("t2d1_deploy_thick", "t2d1_deploy_thick_avoid")])
def test_the_plain_controller_runs_members_into_each_other_and_avoidance_keeps_them_clear(plain, kept):
    _, traj, clear = run_scenario(plain)
    assert traj.ok and clear.minimum.min() < 0  # members overlap: contact
    sc, traj, clear = run_scenario(kept)
    av = sc.control_spec.avoidance
    assert traj.ok and len(traj.t) == len(clear.minimum)
    assert clear.minimum.min() >= av.d_min - 1e-6  # over the whole run
    assert traj.extra["avoidance_binding"].sum() > 0  # the barrier did the work
    assert traj.extra["control_status"].max() <= 1


def test_clearance_wins_when_the_target_itself_would_cross():
    """n3 sent to (1.0, -1.1): the target shape has bar b4 across string s3, so objectives and clearance cannot
    both hold; the run keeps the clearance, records the steps that yielded, and stops short of the target."""
    from structures.formats import load_scenario

    sc = load_scenario("assets/dbar_cross_avoid.json")
    control = {**sc.control, "objectives": [{**sc.control["objectives"][0], "target": [[1.0, -1.1]]}]}
    sc, traj, clear = run_scenario("dbar_cross_avoid", control=control)
    assert clear.minimum.min() >= sc.control_spec.avoidance.d_min - 1e-6
    yielded = traj.extra["avoidance_yielded"]
    assert yielded.sum() > 100  # steps where the barrier bound and the objectives gave way
    assert (traj.extra["control_status"][yielded] == 1).all()  # recorded as fallback steps
    assert (traj.extra["avoidance_binding"][yielded] > 0).all()
    b4, s3 = 3, 4 + 2
    frames = traj.extra["avoidance_frame"][traj.extra["avoidance_bound"]]
    pairs = traj.extra["avoidance_pair"][traj.extra["avoidance_bound"]]
    assert ((pairs == [b4, s3]).all(axis=1)).any() and frames.max() > len(traj.t) // 2
    assert np.linalg.norm(traj.N[-1][:2, 2] - [1.0, -1.1]) > 0.01


def test_avoidance_changes_nothing_while_no_pair_comes_near(monkeypatch):
    """The T-bar manoeuvre never brings members within the margin: with avoidance it is the same run, to the
    bit (both on the Python path: the compiled loop, which the plain run would take, sums in its own order)."""
    from structures.formats import load_scenario

    monkeypatch.setenv("TENSEGRITY_PYTHON_LOOP", "1")

    sc = load_scenario("assets/tbar_control.json")
    _, plain, _ = run_scenario("tbar_control")
    kept_control = {**sc.control, "avoidance": {"d_min": 0.001, "margin": 0.01, "rate": 20.0}}
    _, kept, clear = run_scenario("tbar_control", control=kept_control)
    assert clear.minimum.min() > 0.011 + 1e-3  # never within d_min + margin
    assert kept.extra["avoidance_rows"].sum() == 0
    np.testing.assert_array_equal(kept.N, plain.N)
    np.testing.assert_array_equal(kept.gamma, plain.gamma)


def test_avoidance_is_refused_with_costs_it_cannot_join():
    target = lambda t: (np.zeros((1, 1)), np.zeros((1, 1)), np.zeros((1, 1)))
    obj = (Objective.make("position", [1], "x", target),)
    with pytest.raises(StructureError, match="control.avoidance: needs cost 'l2'"):
        ControlSpec(obj, cost="l1", avoidance=Avoidance())
    for field, value, message in (("d_min", -0.1, "d_min: -0.1 must be a finite number >= 0"),
                                  ("margin", 0.0, "margin: 0.0 must be a finite number > 0"),
                                  ("rate", float("nan"), "rate: nan must be a finite number > 0")):
        with pytest.raises(StructureError, match=f"control.avoidance.{message}"):
            Avoidance(**{field: value})
