"""Physics of the core, held against analytic solutions, the thesis's own formulation and invariants."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import cumulative_simpson, quad, solve_ivp
from scipy.special import ellipk

from structures import Structure, StructureError
from structures.dynamics import Dynamics, gravity_forces
from structures.generators import random_structure
from structures.integrate import project_state, rk4
from structures.simulate import simulate
from structures.thesis import (bar_inertia, class1_accelerations, classk_accelerations, lagrange_accelerations,
                               mass_matrix, split_nodes)

R2 = np.sqrt(2.0) / 2.0


def tbar() -> Structure:
    """Section 2.8."""
    return Structure.build([[-1, 0], [0, -1], [1, 0], [0, 1]], [(0, 2), (1, 3)],
                           [(0, 1), (1, 2), (2, 3), (3, 0)], rest_length=R2)


def dbar() -> Structure:
    """Section 2.9."""
    return Structure.build([[-1, 0], [0, -1], [1, 0], [0, 1]], [(3, 0), (0, 1), (1, 2), (2, 3)],
                           [(1, 3), (0, 2)], rest_length=1.0)


def double_pendulum() -> Structure:
    """Section 2.7: two 1 kg, 1 m bars at 45 degrees, node n1 pinned."""
    N = np.array([[0, R2, 2 * R2], [0, -R2, -2 * R2], [0, 0, 0]])
    return Structure.build(N, [(0, 1), (1, 2)], [], pinned=[0])


def crossing_frequency(t: np.ndarray, x: np.ndarray) -> float:
    """Mean frequency of upward mean-crossings of x(t), Hz (linear interpolation of the crossings)."""
    x = x - 0.5 * (x.max() + x.min())
    i = np.flatnonzero((x[:-1] < 0) & (x[1:] >= 0))
    tc = t[i] - x[i] * (t[i + 1] - t[i]) / (x[i + 1] - x[i])
    return (len(tc) - 1) / (tc[-1] - tc[0])


def one_dof_period(mass: float, V, q0: float, q_other_guess: float) -> float:
    """Period of q'' = -V'(q)/mass released at rest from q0 (turning points by root finding)."""
    from scipy.optimize import brentq
    E = V(q0)
    q1 = brentq(lambda q: V(q) - E, q_other_guess[0], q_other_guess[1])
    lo, hi = sorted((q0, q1))
    # substitute q = mid + half sin(u) to remove the end singularities
    mid, half = (lo + hi) / 2, (hi - lo) / 2
    f = lambda u: half * np.cos(u) / np.sqrt(max(2 * (E - V(mid + half * np.sin(u))) / mass, 1e-300))
    T, _ = quad(f, -np.pi / 2, np.pi / 2, limit=200, epsabs=1e-13, epsrel=1e-12)
    return 2 * T


# ------------------------------------------------------------------------------------ double pendulum
@pytest.fixture(scope="module")
def pendulum_reference():
    """Eqs. 2.52-2.53 (minimal coordinates) solved to 1e-12, as node positions at t = 1 ms .. 5 s."""
    g = 9.81

    def f(t, y):
        t1, t2, w1, w2 = y
        c, s = np.cos(t1 - t2), np.sin(t1 - t2)
        A = np.array([[8.0, 3 * c], [3 * c, 2.0]])
        b = np.array([-3 * w2**2 * s - 9 * g * np.sin(t1), 3 * w1**2 * s - 3 * g * np.sin(t2)])
        return [w1, w2, *np.linalg.solve(A, b)]

    T = np.arange(1, 5001) * 1e-3
    sol = solve_ivp(f, (0, 5), [np.pi / 4, np.pi / 4, 0, 0], method="DOP853", rtol=1e-13, atol=1e-14,
                    t_eval=T)
    t1, t2 = sol.y[0], sol.y[1]
    ref = np.zeros((len(T), 3, 3))
    ref[:, 0, 1], ref[:, 1, 1] = np.sin(t1), -np.cos(t1)
    ref[:, 0, 2], ref[:, 1, 2] = np.sin(t1) + np.sin(t2), -np.cos(t1) - np.cos(t2)
    return T, ref


def test_double_pendulum_rk4_matches_lagrangian(pendulum_reference):
    T, ref = pendulum_reference
    tr = simulate(double_pendulum(), duration=5.0, dt=1e-3, gravity=[0, -9.81, 0])
    assert tr.ok
    np.testing.assert_allclose(tr.t[1:], T, atol=1e-12)
    err = np.abs(tr.N[1:] - ref).max()
    assert err <= 5e-10, err  # MOTES with its length correction: 4.1e-10
    assert tr.bar_error.max() <= 1e-12
    assert tr.pin_error == 0.0


def test_double_pendulum_rk4_without_projection_is_worse(pendulum_reference):
    T, ref = pendulum_reference
    dyn = Dynamics(double_pendulum(), gravity=[0, -9.81, 0])
    s = dyn.structure
    r = rk4(dyn, s.N, np.zeros_like(s.N), 1e-3, 5000, project=False)
    err = np.abs(r.N_out - ref).max()
    assert 5e-10 < err < 1e-8, err  # the issue quotes about 2e-9 for uncorrected RK4


def test_double_pendulum_adaptive_to_1e12(pendulum_reference):
    T, ref = pendulum_reference
    tr = simulate(double_pendulum(), duration=5.0, dt=1e-3, gravity=[0, -9.81, 0], integrator="dop853",
                  rtol=1e-13, atol=1e-14)
    assert tr.ok
    assert np.abs(tr.N[1:] - ref).max() <= 1e-12
    assert tr.bar_error.max() <= 1e-12


# ------------------------------------------------------------------------------------ T-bar, D-bar
def test_tbar_free_response():
    s = tbar()
    N0 = np.array(s.N)
    N0[0, [1, 3]] -= 0.5  # vertical bar moved left by l0/2 (Fig. 2.6b)
    tr = simulate(s, duration=5.0, dt=1e-3, initial_nodes=N0)
    assert tr.ok
    assert np.abs(tr.N[:, 1, :] - N0[1]).max() <= 1e-12  # y stays put
    assert tr.gamma.min() == pytest.approx(36.75, abs=0.01)
    assert tr.gamma.max() == pytest.approx(60.78, abs=0.01)
    # Independent check: the motion is one relative coordinate u = x_v - x_h with (m/2) u'' = -V'(u).
    k, rho = 100.0, R2

    def V(u):
        left, right = np.hypot(1 + u, 1), np.hypot(1 - u, 1)
        return k * ((left - rho) ** 2 + (right - rho) ** 2)

    period = one_dof_period(0.5, V, -0.5, (0.01, 0.99))
    f = crossing_frequency(tr.t, tr.N[:, 0, 1])
    assert f == pytest.approx(1 / period, rel=1e-4)
    assert 1.02 < f / 3.73 < 1.05  # about 3 % above the thesis's 3.73 Hz (its bar mass is not stated)


def test_dbar_free_response():
    s = dbar()
    h = np.sqrt(1.75)
    N0 = np.array([[-0.5, 0, 0], [0, -h, 0], [0.5, 0, 0], [0, h, 0]]).T
    tr = simulate(s, duration=5.0, dt=1e-3, initial_nodes=N0)
    assert tr.ok
    assert tr.gamma.min() == pytest.approx(0.0, abs=1e-12)
    assert tr.gamma.max() == pytest.approx(62.20, abs=0.01)
    assert tr.bar_error.max() <= 1e-12
    # Independent check: symmetric motion, a = sqrt2 cos(phi), h = sqrt2 sin(phi), KE = (4m/3) phi'^2.
    k = 100.0

    def V(phi):
        a, hh = np.sqrt(2) * np.cos(phi), np.sqrt(2) * np.sin(phi)
        return 0.5 * k * (max(2 * hh - 1, 0) ** 2 + max(2 * a - 1, 0) ** 2)

    phi0 = np.arctan2(h, 0.5)
    period = one_dof_period(8.0 / 3.0, V, phi0, (0.2, np.pi / 4))
    f = crossing_frequency(tr.t, tr.N[:, 1, 3])
    assert f == pytest.approx(1 / period, rel=1e-4)
    assert 1.02 < f / 1.87 < 1.05


def test_pinned_bar_is_a_physical_pendulum():
    """One 2 kg, 1.5 m bar pinned at one end, released at 60 degrees: T = 4 sqrt(I/(m g d)) K(sin(theta0/2))."""
    l, m, g, th = 1.5, 2.0, 9.81, np.pi / 3
    s = Structure.build(np.array([[0, l * np.sin(th)], [0, -l * np.cos(th)], [0, 0]]), [(0, 1)], [],
                        bar_mass=m, pinned=[0])
    tr = simulate(s, duration=6.0, dt=1e-3, gravity=[0, -g, 0], integrator="dop853", rtol=1e-12, atol=1e-13)
    I, d = m * l**2 / 3, l / 2
    T = 4 * np.sqrt(I / (m * g * d)) * ellipk(np.sin(th / 2) ** 2)
    assert crossing_frequency(tr.t, tr.N[:, 0, 1]) == pytest.approx(1 / T, rel=1e-6)
    assert np.abs(tr.energy - tr.energy[0]).max() <= 1e-9


# ------------------------------------------------------------------------------------ thesis equivalence
def random_state(s: Structure, seed: int):
    rng = np.random.default_rng(seed)
    dyn = Dynamics(s, W=rng.normal(size=(3, s.n)))
    N, Nd, err = project_state(dyn, s.N, rng.normal(size=(3, s.n)))
    assert err < 1e-14
    return dyn, N, Nd, rng.uniform(0.0, 20.0, s.alpha)


@pytest.mark.parametrize("seed", range(6))
@pytest.mark.parametrize("k", [2, 3, 5])
def test_merged_nodes_equal_thesis_classk_path(seed, k):
    """Eqs. 2.40-2.48 + App. C (split nodes, Omega) and the merged-node multipliers agree to 1e-10."""
    s = random_structure(12, class_k=k, seed=seed, pinned=seed % 3)
    dyn, N, Nd, gamma = random_state(s, seed)
    ours = dyn.accelerations(N, Nd, gamma)
    theirs, info = classk_accelerations(s, N, Nd, gamma, W=dyn.W, return_all=True)
    scale = max(1.0, np.abs(theirs).max())
    assert np.abs(ours - theirs).max() <= 1e-10 * scale
    assert np.abs(info["NddP"]).max() <= 1e-10 * scale  # the split copies move together: N'' P = 0
    assert np.abs(info["direct"][:, split_nodes(s).first] - theirs).max() <= 1e-10 * scale  # Eq. 2.47 = 2.41a


@pytest.mark.parametrize("seed", range(4))
def test_class1_equals_eq_2_39(seed):
    s = random_structure(10, class_k=1, seed=seed)
    dyn, N, Nd, gamma = random_state(s, seed)
    ours = dyn.accelerations(N, Nd, gamma)
    np.testing.assert_allclose(ours, class1_accelerations(s, N, Nd, gamma, W=dyn.W), atol=1e-10, rtol=0)
    np.testing.assert_allclose(ours, classk_accelerations(s, N, Nd, gamma, W=dyn.W), atol=1e-10, rtol=0)


@pytest.mark.parametrize("k", [1, 2, 3])
def test_thick_bars_and_point_masses_equal_the_reference_paths(k):
    """Thick bars (J's radius term, up to 30 % of the length) against the thesis path, which assembles its own
    J (Eq. 2.12) and M (Eq. 2.39b); point masses on bar nodes (outside the closed forms of lambda, which
    refuse them) against the dense Lagrange-multiplier solve on the same M. Both to 1e-10."""
    s = random_structure(12, class_k=k, seed=7, pinned=k - 1)
    rng = np.random.default_rng(7)
    thick = s.replace(bar_radius=rng.uniform(0.1, 0.3, s.beta))
    dyn, N, Nd, gamma = random_state(thick, 7)
    ours = dyn.accelerations(N, Nd, gamma)
    theirs = classk_accelerations(thick, N, Nd, gamma, W=dyn.W)
    assert np.abs(ours - theirs).max() <= 1e-10 * max(1.0, np.abs(theirs).max())
    if k == 1:
        np.testing.assert_allclose(ours, class1_accelerations(thick, N, Nd, gamma, W=dyn.W), atol=1e-10, rtol=0)
    massive = thick.replace(node_mass=rng.uniform(0.1, 1.0, s.n))
    dyn = Dynamics(massive, W=dyn.W)
    heavy = dyn.accelerations(N, Nd, gamma)
    theirs = lagrange_accelerations(massive, N, Nd, gamma, W=dyn.W)
    assert np.abs(heavy - theirs).max() <= 1e-10 * max(1.0, np.abs(theirs).max())
    assert np.abs(heavy - ours).max() > 0.1 * np.abs(ours).max()  # the point masses matter
    with pytest.raises(ValueError, match="without point masses"):
        classk_accelerations(massive, N, Nd, gamma, W=dyn.W)


def test_bar_inertia_and_mass_matrix_by_hand():
    """Eq. 2.12 and Eq. 2.39b for one bar, by hand: m = 2 kg, l = 1.5 m, r = 0.1 m give
    I_b = 2 (1.5^2 / 12 + 0.1^2 / 4) = 0.38 kg m^2 and J = I_b / l^2 = 0.38 / 2.25 kg;
    M = J [[1, -1], [-1, 1]] + (m / 4) [[1, 1], [1, 1]], plus a 0.3 kg point mass on n1."""
    s = Structure.from_points([[0, 0, 0], [0.9, 1.2, 0]], bars=[(0, 1)], bar_mass=2.0, bar_radius=0.1,
                              node_mass=[0.3, 0.0])
    J = 0.38 / 2.25
    M = np.array([[J + 0.5 + 0.3, 0.5 - J], [0.5 - J, J + 0.5]])
    np.testing.assert_allclose(bar_inertia(s), [J], rtol=1e-15)
    np.testing.assert_allclose(mass_matrix(s.Cb, bar_inertia(s), s.bar_mass, s.node_mass), M, rtol=1e-15)
    np.testing.assert_allclose(s.J, [J], rtol=1e-15)  # the main path's own
    np.testing.assert_allclose(s.M, M, rtol=1e-15)
    np.testing.assert_allclose(s.mass_matrix_sparse.toarray(), M, rtol=1e-15)


def _class1_rk4_numpy(s: Structure, dyn: Dynamics, N: np.ndarray, Nd: np.ndarray, dt: float,
                      steps: int) -> np.ndarray:
    """Plain numpy RK4 on Eq. 2.39 (Class-1 closed form), projected after each step; final N."""

    def f(N, Nd):
        return Nd, class1_accelerations(s, N, Nd, dyn.string_force_densities(N, Nd))

    for _ in range(steps):
        k1 = f(N, Nd)
        k2 = f(N + dt / 2 * k1[0], Nd + dt / 2 * k1[1])
        k3 = f(N + dt / 2 * k2[0], Nd + dt / 2 * k2[1])
        k4 = f(N + dt * k3[0], Nd + dt * k3[1])
        N = N + dt / 6 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
        Nd = Nd + dt / 6 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])
        N, Nd, _ = project_state(dyn, N, Nd)
    return N


def test_class1_motion_same_directly_and_through_classk():
    """A Class-1 run by Eq. 2.39 and by the compiled Class-k path converge to the same motion.

    They are not bit-identical: Eq. 2.39d divides by the constant l^2 where the multiplier solve uses the
    current |b|^2, and the two differ at the RK stages, which sit O(dt^2) off the manifold. So the gap is
    of the integrator's order: it shrinks like dt^4 and stays below the integrator's own error. (The T-bar
    with a random 3D kick: its strings stay taut, so the motion is smooth and RK4 shows its order.)
    """
    s = tbar()
    dyn = Dynamics(s)
    N0 = np.array(s.N)
    N0[0, [1, 3]] -= 0.5
    N0, Nd0, _ = project_state(dyn, N0, np.random.default_rng(0).normal(size=(3, 4)) * 0.5)
    exact = simulate(s, duration=1.0, dt=1e-3, initial_nodes=N0, initial_velocities=Nd0, integrator="dop853",
                     rtol=1e-13, atol=1e-14)
    assert exact.gamma.min() > 30.0
    gaps, errors = [], []
    for dt in (2e-3, 1e-3):
        steps = int(round(1.0 / dt))
        ours = rk4(dyn, N0, Nd0, dt, steps).N
        gaps.append(np.abs(ours - _class1_rk4_numpy(s, dyn, N0, Nd0, dt, steps)).max())
        errors.append(np.abs(ours - exact.N[-1]).max())
    assert errors[0] / errors[1] > 12  # RK4 is fourth order here (16 in the limit)
    assert gaps[1] <= errors[1]
    assert gaps[1] <= 2e-8


# ------------------------------------------------------------------------------------ invariants
@pytest.mark.parametrize("k", [1, 2, 3])
def test_free_structure_conserves_momentum_and_energy(k):
    s = random_structure(15, class_k=k, seed=10 + k)
    rng = np.random.default_rng(k)
    Nd0 = rng.normal(size=(3, s.n)) * 0.3
    tr = simulate(s, duration=1.0, dt=1e-3, initial_velocities=Nd0, integrator="dop853", rtol=1e-12,
                  atol=1e-13)
    assert tr.ok
    p, L = tr.momentum, tr.angular_momentum
    assert np.abs(p - p[0]).max() <= 1e-10 * max(1, np.abs(p).max())
    assert np.abs(L - L[0]).max() <= 1e-9 * max(1, np.abs(L).max())
    assert np.abs(tr.energy - tr.energy[0]).max() <= 1e-9 * abs(tr.energy[0])
    # fixed-step RK4 at dt = 1 ms: linear momentum exactly (a linear invariant, and the M-metric projection
    # keeps it), the rest to the integrator's accuracy. These random structures collapse violently (every
    # string goes slack at some point, so the force law has kinks): energy drifts ~2e-5 relative here.
    tr4 = simulate(s, duration=1.0, dt=1e-3, initial_velocities=Nd0)
    assert np.abs(tr4.momentum - tr4.momentum[0]).max() <= 1e-11 * max(1, np.abs(p).max())
    assert np.abs(tr4.angular_momentum - tr4.angular_momentum[0]).max() <= 1e-6 * max(1, np.abs(L).max())
    assert np.abs(tr4.energy - tr4.energy[0]).max() <= 1e-4 * abs(tr4.energy[0])


def test_damping_dissipates():
    s = tbar().replace(damping=np.full(4, 2.0))
    N0 = np.array(s.N)
    N0[0, [1, 3]] -= 0.5
    tr = simulate(s, duration=3.0, dt=1e-3, initial_nodes=N0)
    assert np.all(np.diff(tr.energy) <= 1e-9)
    E_rest = sum(Dynamics(s).energy(s.N, np.zeros((3, 4))))  # 100 J of prestress at equilibrium
    assert E_rest == pytest.approx(100.0, rel=1e-12)
    assert tr.energy[-1] - E_rest < 0.1 * (tr.energy[0] - E_rest)


def test_damped_string_is_the_analytic_damped_oscillator():
    """Eq. A.2 along a line is exactly the linear damped oscillator: a point mass m on a string (k, z, rho)
    from a pinned node, pulled by a constant force F, has tension k (x - rho) + z x' (gamma ||s|| with
    gamma = k (1 - rho/x) + z x x' / x^2), so m x'' = F - k (x - rho) - z x' about x_e = rho + F/k:
    x - x_e = A e^(-zeta wn t) (cos wd t + zeta / sqrt(1 - zeta^2) sin wd t), wn = sqrt(k/m),
    zeta = z / (2 sqrt(k m)), wd = wn sqrt(1 - zeta^2). Released at x_e + A with A < F/k the string stays
    taut. Measured: 2.8e-12 m (DOP853), 9.2e-11 m (RK4, dt = 1 ms)."""
    k, z, m, rho, F, A = 100.0, 2.0, 1.0, 1.5, 50.0, 0.3
    x_e = rho + F / k  # 2 m: a law mis-scaled by |s| (z s.s'/|s| for z s.s'/|s|^2) is off by a factor 2
    s = Structure.from_points([[0, 0, 0], [x_e + A, 0, 0]], strings=[(0, 1)], stiffness=k, damping=z,
                              rest_length=rho, node_mass=[0.0, m], pinned=[0])
    W = np.zeros((3, 2))
    W[0, 1] = F
    wn, zeta = np.sqrt(k / m), z / (2 * np.sqrt(k * m))
    wd = wn * np.sqrt(1 - zeta**2)
    for integrator, tol in (("dop853", 1e-10), ("rk4", 1e-9)):
        tr = simulate(s, duration=3.0, dt=1e-3, W=W, integrator=integrator, rtol=1e-12, atol=1e-13)
        t = tr.t
        x = x_e + A * np.exp(-zeta * wn * t) * (np.cos(wd * t) + zeta / np.sqrt(1 - zeta**2) * np.sin(wd * t))
        assert tr.N[:, 0, 1].min() > rho + 0.2  # taut all along
        assert np.abs(tr.N[:, 0, 1] - x).max() <= tol, integrator
        assert np.all(tr.N[:, 1:, 1] == 0.0)


@pytest.mark.parametrize("name,params", [("tkd1", {"k": 2, "dim": 3}), ("tbar", {"dim": 3})])
def test_damping_dissipates_at_the_rate_of_app_a(name, params):
    """The energy lost equals the work of Eq. A.2's damping term: the string force on the ends is
    -+gamma s, so its power is -gamma (s . s'); the elastic part k (1 - rho/||s||) s is the gradient of
    1/2 k (||s|| - rho)^2 (in the energy), the bar forces do no work (b . b' = 0), so
    dE/dt = -sum_j z_j (s_j . s_j')^2 / ||s_j||^2 while every string is taut. A prestressed Class-k structure
    (thick bars) kicked gently, so no string goes slack; the dissipation integrated (Simpson) over 1 s
    matches the energy drop to 2e-7 relative here."""
    from structures import presets

    rng = np.random.default_rng(1)
    s = presets.build(name, params)
    s = s.replace(damping=rng.uniform(0.2, 1.0, s.alpha), bar_radius=np.full(s.beta, 0.03))
    tr = simulate(s, duration=1.0, dt=1e-3, initial_velocities=rng.normal(size=(3, s.n)) * 0.1,
                  integrator="dop853", rtol=1e-12, atol=1e-13)
    assert tr.ok
    S = tr.N[:, :, s.strings[:, 1]] - tr.N[:, :, s.strings[:, 0]]
    Sd = tr.Nd[:, :, s.strings[:, 1]] - tr.Nd[:, :, s.strings[:, 0]]
    L = np.linalg.norm(S, axis=1)
    assert (L - s.rest_length).min() > 0 and tr.gamma.min() > 0  # taut all along: no clamp involved
    power = np.sum(s.damping * np.sum(S * Sd, axis=1) ** 2 / L**2, axis=1)  # W
    dissipated = cumulative_simpson(power, x=tr.t, initial=0.0)
    assert dissipated[-1] > 0.1 * tr.kinetic[0]  # the damping matters in this run
    assert np.abs(tr.energy - tr.energy[0] + dissipated).max() <= 1e-6 * dissipated[-1]


def test_free_fall_under_gravity():
    """With no strings every node of a free structure falls at g (bar forces cancel)."""
    s = random_structure(9, class_k=3, seed=1).replace(strings=np.zeros((0, 2), int), stiffness=[],
                                                       damping=[], rest_length=[])
    dyn = Dynamics(s, gravity=[0, 0, -9.81])
    a = dyn.accelerations(s.N, np.zeros((3, s.n)))
    np.testing.assert_allclose(a, np.tile([[0], [0], [-9.81]], (1, s.n)), atol=1e-12)
    assert gravity_forces(s, [0, 0, -9.81]).sum() == pytest.approx(-9.81 * s.total_mass, rel=1e-14)


def test_slack_string_carries_no_tension():
    s = tbar().replace(rest_length=np.full(4, 2.0))  # every string shorter than its rest length
    dyn = Dynamics(s)
    assert np.all(dyn.string_force_densities(s.N, np.zeros((3, 4))) == 0.0)
    assert np.abs(dyn.accelerations(s.N, np.zeros((3, 4)))).max() == 0.0


def test_bar_pinned_at_both_ends_is_left_out():
    """The T2D1 base case: a bar between two pinned nodes stays in the structure but not in the solve."""
    N = np.array([[0, 1, 0.5, 0.5], [0, 0, 0, 1], [0, 0, 0, 0.0]])
    s = Structure.build(N, [(0, 1), (2, 3)], [(0, 3), (1, 3)], pinned=[0, 1, 2], rest_length=0.5)
    assert s.beta == 2 and list(s.active_bars) == [1]
    tr = simulate(s, duration=0.5, dt=1e-3)
    assert tr.ok and tr.bar_error.max() <= 1e-12 and tr.pin_error == 0.0


@pytest.mark.parametrize("integrator", ["rk4", "dop853"])
def test_pins_hold_exactly_and_pin_error_measures_them(integrator):
    """The pinned D-bar of Sec. 3.8 under gravity, started with its pin off by 5e-13 m and moving at 1e-17 m/s
    (round-off, accepted): the pin is put back on its support and stays there, at rest, exactly, while the
    rest swings by decimetres. Then a pin moved by hand by (3, 4) mm is reported as 5 mm, in summary.json
    too (whose old joint figure, zero by construction, is gone)."""
    from structures import presets

    s = presets.build("dbar", {"pinned": [0]})
    N0, Nd0 = np.array(s.N), np.zeros((3, s.n))
    N0[1, 0] += 5e-13
    Nd0[0, 0] = 1e-17
    tr = simulate(s, duration=1.0, dt=1e-3, gravity=[0, -9.81, 0], initial_nodes=N0, initial_velocities=Nd0,
                  integrator=integrator)
    assert tr.ok
    assert np.abs(tr.N[:, :, 1:] - tr.N[0][None, :, 1:]).max() > 0.1  # the free nodes do move
    assert np.all(tr.N[:, :, 0] == s.N[:, 0]) and np.all(tr.Nd[:, :, 0] == 0.0)
    assert tr.pin_error == 0.0
    tr.N[500, :2, 0] += [3e-3, 4e-3]
    assert tr.pin_error == pytest.approx(5e-3, rel=1e-9)
    summary = tr.summary()
    assert summary["max_pin_error_m"] == tr.pin_error and "max_joint_error_m" not in summary


def test_divergence_is_reported_not_returned_as_garbage():
    s = tbar().replace(stiffness=np.full(4, 1e9))
    N0 = np.array(s.N)
    N0[0, [1, 3]] -= 0.5
    tr = simulate(s, duration=2.0, dt=0.05, initial_nodes=N0)
    assert tr.status.startswith("diverged")
    assert np.all(np.isfinite(tr.N)) and len(tr.t) < 41


def test_initial_velocity_off_the_constraints_is_projected_with_a_warning():
    s = tbar()
    Nd0 = np.zeros((3, 4))
    Nd0[0, 2] = 1.0  # stretches bar 0 (nodes 0-2)
    tr = simulate(s, duration=0.01, dt=1e-3, initial_velocities=Nd0)
    assert any("initial_velocities: projected by up to 0.5 m/s" in w for w in tr.warnings), tr.warnings
    B = tr.N[0][:, 2] - tr.N[0][:, 0]
    assert abs(B @ (tr.Nd[0][:, 2] - tr.Nd[0][:, 0])) <= 1e-14


def test_pinned_node_moved_is_refused():
    s = double_pendulum()
    N0 = np.array(s.N)
    N0[0, 0] = 0.1
    with pytest.raises(StructureError, match=r"initial_nodes\[0\]: node index 0 \(n1\) is pinned but moved by 0.1 m"):
        simulate(s, duration=0.1, initial_nodes=N0)


def test_redundant_bar_framework_is_refused_with_the_member_named():
    # a braced square: 6 bars on 4 nodes in the plane has a self-stress
    N = np.array([[0, 1, 1, 0], [0, 0, 1, 1], [0, 0, 0, 0.0]])
    s = Structure.build(N, [(0, 1), (1, 2), (2, 3), (3, 0), (0, 2), (1, 3)], [])
    with pytest.raises(StructureError, match=r"bars\[0\]: .*self-stress"):
        Dynamics(s)


@pytest.mark.parametrize("name,params", [("t2d1-arm", {}), ("tbar", {"dim": 3}), ("dbar", {"dim": 3}),
                                         ("tkd1", {"k": 2, "dim": 2}), ("tkd1", {"k": 1, "dim": 3})])
def test_prestressed_presets_stay_at_rest(name, params):
    """statics.prestress (Eq. 3.2) and the dynamics agree: a prestressed preset does not move."""
    from structures import presets

    s = presets.build(name, params)
    tr = simulate(s, duration=1.0, dt=1e-3)
    assert tr.ok
    assert np.abs(tr.N - tr.N[0]).max() <= 1e-12
    assert tr.gamma.min() >= 1.0 - 1e-9  # every string taut at the prescribed least force density
