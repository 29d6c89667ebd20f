"""The string law of Appendix A held against hand-computed numbers and an independent implementation.

App. A: gamma = k (1 - rho/||s||) + z s.s'/||s||^2 (Eq. A.2); "if rho > ||s||, Eq. (A.2) yields a negative
value and the string tension should be set to zero" — a slack string carries no force, however fast it
lengthens. The reference below is written here from the thesis alone (numpy, no code of the package): the
law literally, and the Class-1 rigid-bar motion from its Lagrangian (centre r and bar vector b, J = I_b/l^2
of Eq. 2.12), integrated by scipy's DOP853 at rtol 1e-11.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from structures import Structure, StructureError, kernels, presets, statics, strings
from structures.control import ControlSpec, Objective
from structures.dynamics import Dynamics
from structures.integrate import dop853, rk4
from structures.simulate import simulate

# ------------------------------------------------------------------------------------ the reference
N_NODES, N_BARS, N_STRINGS = 10, 5, 20


def random_class1(seed: int, rest_fraction: tuple[float, float]) -> tuple[Structure, np.ndarray, np.ndarray]:
    """A random Class-1 structure (10 nodes, 5 disjoint bars, 20 strings) with rest lengths at
    ``rest_fraction`` of the string lengths, damping 0-0.5 N s/m, bar radii 0-0.05 m, and a random initial
    velocity that keeps every bar's length (b . b' = 0): (structure, N0, Nd0)."""
    rng = np.random.default_rng(seed)
    N = np.zeros((3, N_NODES))
    Nd = np.zeros((3, N_NODES))
    for i in range(N_BARS):
        centre = rng.uniform(0.0, 2.0, 3)
        b = rng.normal(size=3)
        b *= rng.uniform(0.6, 1.2) / np.linalg.norm(b)
        N[:, 2 * i], N[:, 2 * i + 1] = centre - b / 2, centre + b / 2
        rd = rng.normal(size=3) * 0.3  # centre velocity, m/s
        bd = rng.normal(size=3)
        bd -= (bd @ b) / (b @ b) * b  # b . b' = 0
        Nd[:, 2 * i], Nd[:, 2 * i + 1] = rd - bd / 2, rd + bd / 2
    pairs = [(a, b) for a in range(N_NODES) for b in range(a + 1, N_NODES) if not (a % 2 == 0 and b == a + 1)]
    strings = [pairs[j] for j in rng.choice(len(pairs), N_STRINGS, replace=False)]
    L = np.array([np.linalg.norm(N[:, b] - N[:, a]) for a, b in strings])
    s = Structure.build(N, [(2 * i, 2 * i + 1) for i in range(N_BARS)], strings,
                        bar_mass=rng.uniform(0.5, 2.0, N_BARS), bar_radius=rng.uniform(0.0, 0.05, N_BARS),
                        stiffness=rng.uniform(20.0, 200.0, N_STRINGS), damping=rng.uniform(0.0, 0.5, N_STRINGS),
                        rest_length=rng.uniform(*rest_fraction, N_STRINGS) * L)
    return s, N, Nd


def appendix_a(S: np.ndarray, Sd: np.ndarray, k: np.ndarray, z: np.ndarray, rho: np.ndarray) -> np.ndarray:
    """Eq. A.2 literally on (3, alpha) string vectors and their rates; slack (rho > ||s||) -> 0, and never
    negative."""
    L = np.sqrt(np.sum(S * S, axis=0))
    gamma = k * (1.0 - rho / L) + z * np.sum(S * Sd, axis=0) / L**2
    return np.where(rho > L, 0.0, np.maximum(gamma, 0.0))


def reference_rhs(s: Structure, law=appendix_a):
    """d/dt (N, N') of a Class-1 structure without pins under the string ``law``, from the Lagrangian of its
    bars: n_a = r - b/2, n_b = r + b/2, T = 1/2 m |r'|^2 + 1/2 J |b'|^2 with J = (m l^2/12 + m r_b^2/4)/l^2
    (Eq. 2.12), so m r'' = f_a + f_b and J b'' = (f_b - f_a)/2 + Lambda b with Lambda fixed by
    b . b'' = -|b'|^2."""
    n = s.n
    s0, s1 = s.strings[:, 0], s.strings[:, 1]
    a, b = s.bars[:, 0], s.bars[:, 1]
    m = np.asarray(s.bar_mass)
    l2 = np.sum((s.N[:, b] - s.N[:, a]) ** 2, axis=0)
    J = (m * l2 / 12.0 + m * np.asarray(s.bar_radius) ** 2 / 4.0) / l2
    k, z, rho = (np.asarray(v) for v in (s.stiffness, s.damping, s.rest_length))

    def f(t: float, y: np.ndarray) -> np.ndarray:
        N, Nd = y[:3 * n].reshape(3, n), y[3 * n:].reshape(3, n)
        S, Sd = N[:, s1] - N[:, s0], Nd[:, s1] - Nd[:, s0]
        T = S * law(S, Sd, k, z, rho)  # tension vectors: pull s0 towards s1 and s1 towards s0
        F = np.zeros((3, n))
        np.add.at(F.T, s0, T.T)
        np.add.at(F.T, s1, -T.T)
        B, Bd = N[:, b] - N[:, a], Nd[:, b] - Nd[:, a]
        rdd = (F[:, a] + F[:, b]) / m
        Q = (F[:, b] - F[:, a]) / 2.0 / J
        bdd = Q - B * (np.sum(B * Q, axis=0) + np.sum(Bd * Bd, axis=0)) / np.sum(B * B, axis=0)
        Ndd = np.zeros((3, n))
        Ndd[:, a], Ndd[:, b] = rdd - bdd / 2, rdd + bdd / 2
        return np.concatenate([Nd.ravel(), Ndd.ravel()])

    return f




def reference_states(s: Structure, N0: np.ndarray, Nd0: np.ndarray, T: np.ndarray,
                     law=appendix_a) -> tuple[np.ndarray, np.ndarray]:
    """(m, 3, n) node positions and velocities at the times T (m,), s, by scipy's DOP853 at rtol 1e-11."""
    sol = solve_ivp(reference_rhs(s, law), (0.0, T[-1]), np.concatenate([N0.ravel(), Nd0.ravel()]),
                    method="DOP853", rtol=1e-11, atol=1e-13, t_eval=T)
    assert sol.success, sol.message
    y = sol.y.T
    return y[:, :3 * s.n].reshape(len(T), 3, s.n), y[:, 3 * s.n:].reshape(len(T), 3, s.n)


def ours_rk4(s: Structure, N0: np.ndarray, Nd0: np.ndarray, T: np.ndarray, dt: float = 1e-4) -> np.ndarray:
    """(m, 3, n) node positions at T (evenly spaced, a multiple of dt) by the package's compiled RK4."""
    every = int(round((T[1] - T[0]) / dt))
    r = rk4(Dynamics(s), N0, Nd0, dt, every * len(T), out_every=every)
    assert r.status == "ok"
    return r.N_out


def ours_dop853(s: Structure, N0: np.ndarray, Nd0: np.ndarray, T: np.ndarray) -> np.ndarray:
    """(m, 3, n) node positions at T by the package's DOP853 (rtol 1e-11)."""
    r = dop853(Dynamics(s), N0, Nd0, T, rtol=1e-11, atol=1e-13)
    assert r.status == "ok"
    return r.N_out


def slack_events(s: Structure, N: np.ndarray, Nd: np.ndarray) -> tuple[int, int]:
    """(slack <-> taut transitions between samples, samples where a slack string would pull under a law that
    only clamps a negative total: Eq. A.2 > 0 with rho > ||s||)."""
    S = N[:, :, s.strings[:, 1]] - N[:, :, s.strings[:, 0]]
    Sd = Nd[:, :, s.strings[:, 1]] - Nd[:, :, s.strings[:, 0]]
    L2 = np.sum(S * S, axis=1)
    slack = s.rest_length > np.sqrt(L2)
    clamp_only = s.stiffness * (1 - s.rest_length / np.sqrt(L2)) + s.damping * np.sum(S * Sd, axis=1) / L2
    pulling = slack & (clamp_only > 0)
    return int(np.sum(slack[1:] != slack[:-1])), int(pulling.any(axis=1).sum())


# ------------------------------------------------------------------------------------ the law itself
def two_masses(rest_length: float, damping: float, stiffness: float = 10.0) -> Structure:
    """Two 1 kg point masses 1 m apart on one string (no bars): N'' = string force / mass exactly."""
    return Structure.build([[0, 0, 0], [1, 0, 0]], [], [(0, 1)], stiffness=stiffness, damping=damping,
                           rest_length=rest_length, node_mass=1.0)


def state(s_vec, s_rate) -> tuple[np.ndarray, np.ndarray]:
    """(N, Nd) of two nodes whose string vector is s_vec with rate s_rate (node 0 at rest at the origin)."""
    N = np.zeros((3, 2))
    Nd = np.zeros((3, 2))
    N[:, 1], Nd[:, 1] = s_vec, s_rate
    return N, Nd


def every_form(s: Structure, N: np.ndarray, Nd: np.ndarray) -> list[float]:
    """gamma of string 0 by every path the package has: the scalar kernel, the numpy wrapper, statics, the
    dynamics."""
    S, Sd = N[:, 1] - N[:, 0], Nd[:, 1] - Nd[:, 0]
    return [kernels.string_gamma(float(S @ S), float(S @ Sd), float(s.stiffness[0]), float(s.damping[0]),
                                 float(s.rest_length[0])),
            float(strings.force_densities(N, Nd, *strings.string_arrays(s))[0]),
            float(statics.force_densities(s, N, Nd)[0]),
            float(Dynamics(s).string_force_densities(N, Nd)[0])]


def test_a_slack_string_lengthening_fast_carries_nothing():
    """rho = 1.5 m > ||s|| = 1 m, lengthening at 2 m/s with z = 5 N s/m: Eq. A.2 gives 10 (1 - 1.5) + 5 * 2 =
    +5 N/m (a law that only clamps a negative total pulls); App. A: the string is slack, gamma = 0."""
    s = two_masses(rest_length=1.5, damping=5.0)
    N, Nd = state([1.0, 0, 0], [2.0, 0, 0])
    assert every_form(s, N, Nd) == [0.0, 0.0, 0.0, 0.0]


def test_a_taut_damped_string_follows_eq_a2():
    """Hand-computed: s = (3, 4, 0) m (||s|| = 5), s' = (1, 2, 0) m/s (s.s' = 11), k = 100 N/m, rho = 4 m,
    z = 0.5 N s/m: gamma = 100 (1 - 4/5) + 0.5 * 11/25 = 20.22 N/m."""
    s = Structure.build([[0, 0, 0], [3, 4, 0]], [], [(0, 1)], stiffness=100.0, damping=0.5, rest_length=4.0,
                        node_mass=1.0)
    N, Nd = state([3.0, 4.0, 0], [1.0, 2.0, 0])
    np.testing.assert_allclose(every_form(s, N, Nd), 20.22, rtol=1e-14, atol=0)
    # shortening fast: 20 + 3 * (-250)/25 = -10 N/m: a string never pushes
    s3 = s.replace(damping=np.array([3.0]))
    N, Nd = state([3.0, 4.0, 0], [-30.0, -40.0, 0])
    assert every_form(s3, N, Nd) == [0.0, 0.0, 0.0, 0.0]
    # at its rest length exactly (taut, no elastic force), lengthening: the damping term alone, 0.5 * 11/25
    s5 = s.replace(rest_length=np.array([5.0]))
    N, Nd = state([3.0, 4.0, 0], [1.0, 2.0, 0])
    np.testing.assert_allclose(every_form(s5, N, Nd), 0.22, rtol=1e-14, atol=0)


@pytest.mark.parametrize("integrator", ["rk4", "dop853"])
def test_the_integrators_let_a_slack_string_go(integrator):
    """The two masses fly apart on the slack string above (taut only at t = 0.25 s): ballistic to round-off
    over 0.2 s, in the compiled RK4 loop and in DOP853 (a pulling slack string decelerates them by ~0.3 m)."""
    s = two_masses(rest_length=1.5, damping=5.0)
    Nd0 = np.array([[-1.0, 1.0], [0, 0], [0, 0]])
    T = np.arange(1, 201) * 1e-3
    dyn = Dynamics(s)
    r = (rk4(dyn, s.N, Nd0, 1e-3, 200, out_every=1) if integrator == "rk4" else
         dop853(dyn, s.N, Nd0, T, rtol=1e-12, atol=1e-14))
    assert r.status == "ok"
    ballistic = s.N[None] + T[:, None, None] * Nd0[None]
    np.testing.assert_allclose(r.N_out, ballistic, rtol=0, atol=1e-12)
    assert np.all(r.gamma_out == 0.0)


# ------------------------------------------------------------------------------------ against App. A, independently
CASES = [(0, (0.1, 0.3)), (1, (0.1, 0.3)), (2, (0.8, 1.3))]  # taut at first; and starting partly slack


@pytest.fixture(scope="module", params=CASES, ids=["taut-0", "taut-1", "slack-2"])
def random_case(request):
    seed, frac = request.param
    s, N0, Nd0 = random_class1(seed, frac)
    T = np.arange(1, 301) * 1e-3  # 0.3 s
    ref_N, ref_Nd = reference_states(s, N0, Nd0, T)
    return s, N0, Nd0, T, ref_N, ref_Nd


def test_the_random_cases_go_through_slack_transitions(random_case):
    """The comparison below means something: strings go slack and taut again, and slack strings lengthen
    under damping (where a law that only clamps the total would pull)."""
    s, _, _, _, ref_N, ref_Nd = random_case
    transitions, pulling = slack_events(s, ref_N, ref_Nd)
    assert transitions >= 10 and pulling >= 5


def test_rk4_matches_the_independent_appendix_a_reference(random_case):
    """RK4 at dt = 1e-4 s (the compiled loop, switches of the law located within the step) within 1e-7 m of
    the reference over 0.3 s (measured: 7e-10 m; before the slack rule, 4e-3 to 3e-2 m)."""
    s, N0, Nd0, T, ref_N, _ = random_case
    assert np.abs(ours_rk4(s, N0, Nd0, T) - ref_N).max() <= 1e-7


def test_dop853_matches_the_independent_appendix_a_reference(random_case):
    """DOP853 at rtol 1e-11 within 1e-7 m of the reference (measured: 1e-9 m)."""
    s, N0, Nd0, T, ref_N, _ = random_case
    assert np.abs(ours_dop853(s, N0, Nd0, T) - ref_N).max() <= 1e-7


def test_rk4_is_fourth_order_through_the_switches(random_case):
    """Halving dt from 1e-3 s cuts the error about 16-fold (a step straddling the law's jump would make it
    first order: measured 6e-5 m at dt = 1e-4 s without locating the switches)."""
    s, N0, Nd0, T, ref_N, _ = random_case
    e1 = np.abs(ours_rk4(s, N0, Nd0, T, 1e-3) - ref_N).max()
    e2 = np.abs(ours_rk4(s, N0, Nd0, T, 5e-4) - ref_N).max()
    assert e2 <= e1 / 8


def test_the_reference_tells_the_slack_rule_apart():
    """The comparison catches the bug it is for: the reference with a law that only clamps a negative total
    (the kernel before this fix) is millimetres away from ours."""
    s, N0, Nd0 = random_class1(*CASES[0])
    T = np.arange(1, 301) * 1e-3

    def clamp_only(S, Sd, k, z, rho):
        ss = np.sum(S * S, axis=0)
        return np.maximum(k * (1 - rho / np.sqrt(ss)) + z * np.sum(S * Sd, axis=0) / ss, 0.0)

    wrong, _ = reference_states(s, N0, Nd0, T, law=clamp_only)
    assert np.abs(ours_dop853(s, N0, Nd0, T) - wrong).max() >= 1e-4


# ------------------------------------------------------------------------------------ the law solved for rho
def test_rest_lengths_at_an_instant_invert_the_law():
    """rho from gamma (damping and rates included) gives gamma back through the law, to round-off."""
    rng = np.random.default_rng(3)
    L = rng.uniform(0.5, 2.0, 50)
    v = rng.uniform(-1.0, 1.0, 50)
    k, z = rng.uniform(20.0, 200.0, 50), rng.uniform(0.0, 0.5, 50)
    gamma = z * np.maximum(v, 0) / L + rng.uniform(0.0, 10.0, 50)  # above the damping term: taut
    rho = strings.rest_lengths(gamma, L, k, z, v)
    S = np.vstack([L, np.zeros(50), np.zeros(50)])
    np.testing.assert_allclose(appendix_a(S, S / L * v, k, z, rho), gamma, rtol=1e-12)


def test_a_command_below_the_damping_term_gets_the_nearer_of_slack_and_taut():
    """Lengthening at 1 m/s at L = 1 m with z = 0.5: taut, the string gives at least 0.5 N/m; slack, 0.
    A command of 0.3 N/m is held at rho = L (0.5 N/m); 0.2 N/m lets it go slack (rho > L: 0)."""
    k, z, L, v = np.array([100.0]), np.array([0.5]), np.array([1.0]), np.array([1.0])
    assert strings.rest_lengths(np.array([0.3]), L, k, z, v) == 1.0
    rho = strings.rest_lengths(np.array([0.2]), L, k, z, v)
    assert rho > 1.0
    S, Sd = np.array([[1.0], [0], [0]]), np.array([[1.0], [0], [0]])
    assert appendix_a(S, Sd, k, z, rho) == 0.0 and appendix_a(S, Sd, k, z, np.array([1.0])) == 0.5


@pytest.mark.parametrize("L0, v, z, gamma", [
    (1.0, 0.5, 0.0, 2.0),    # lengthening, taut throughout
    (1.0, -0.5, 0.3, 2.0),   # shortening, taut throughout, damped
    (1.0, 2.0, 0.0, 0.05),   # lengthening from slack: taut for the end of the step
    (1.0, 2.0, 0.4, 0.3),    # the same, damped: the damping term switches on at rho (the law's jump)
    (1.0, -2.0, 0.0, 0.05),  # shortening into slack
    (1.0, -2.0, 0.4, 0.05),  # the same, damped: off where Eq. A.2's value reaches 0, before rho
    (1.0, 1.0, 0.2, 0.0),    # nothing wanted
])
def test_rest_lengths_over_a_step_average_the_command(L0, v, z, gamma):
    """Held over a step of dt = 0.05 s while the length goes L0 + v t, the string law (App. A, the
    reference's own) averages to the command: quadrature of it, to 1e-9 N/m."""
    from scipy.integrate import quad
    dt, k = 0.05, np.array([100.0])
    rho = strings.rest_lengths(np.array([gamma]), np.array([L0]), k, np.array([z]), np.array([v]), over=dt)

    def law(t: float) -> float:
        S = np.array([[L0 + v * t], [0.0], [0.0]])
        return float(appendix_a(S, np.array([[v], [0.0], [0.0]]), k, np.array([z]), rho)[0])

    mean = quad(law, 0.0, dt, limit=500, epsabs=1e-14, epsrel=1e-13, points=[dt * f for f in (0.25, 0.5, 0.75)])[0] / dt
    assert abs(mean - gamma) <= 1e-9


@pytest.mark.parametrize("damping, gap_max", [(0.0, 2e-3), (0.3, 0.025)])
def test_rest_length_actuation_follows_the_ideal_run(damping, gap_max):
    """The T-bar manoeuvre of Section 3.7 (n1, n2 to (0.5, 0.5); k = 100 N/m against commands of 0.5 N/m and
    less, string s1 shrinking towards zero length) driven through rest lengths held over steps of 0.01 s
    follows the run that gets its gamma exactly: 0.7 mm at worst undamped, 1.4 cm with z = 0.3 N s/m
    (inverting the law at the mid-step length instead: 9 cm both)."""
    Y, zero = np.full((2, 2), 0.5), np.zeros((2, 2))
    spec = dict(objectives=(Objective.make("position", [0, 1], "xy", lambda t: (Y, zero, zero), psi=3, theta=1),))
    s = presets.build("tbar", {"numbering": "rotated"}).replace(damping=np.full(4, damping))
    ideal = simulate(s, duration=10.0, dt=0.01, control=ControlSpec(**spec))
    real = simulate(s, duration=10.0, dt=0.01, control=ControlSpec(**spec, actuation="rest_length"))
    assert ideal.ok and real.ok
    assert np.abs(real.N - ideal.N).max() <= gap_max


def test_statics_refuses_what_no_rest_length_delivers():
    """The checks live beside the inversion: one message per kind, naming the string."""
    s = Structure.from_points([[0, 0, 0], [1, 0, 0], [0, 1, 0]], [], [(0, 1), (1, 2)], stiffness=[10.0, 0.0],
                              node_mass=1.0)
    for gamma, fragment in (([-1.0, 0.0], "strings[0]: force density must not be negative"),
                            ([10.0, 0.0], "strings[0]: force density 10 N/m >= stiffness 10 N/m"),
                            ([1.0, 1.0], "strings[1]: zero stiffness cannot carry"),
                            ([np.nan, 0.0], "strings[0]: force density must be finite")):
        with pytest.raises(StructureError, match=fragment.replace("[", r"\[").replace("]", r"\]")):
            statics.rest_lengths_from_gamma(s, np.array(gamma))
    np.testing.assert_allclose(statics.rest_lengths_from_gamma(s, np.array([2.5, 0.0])), [0.75, np.sqrt(2)])
