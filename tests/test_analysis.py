"""Small oscillations and stability (structures.analysis), checked against analytic solutions, finite
differences of the string law, the simulator's free response and invariances - never against its own output."""

from __future__ import annotations

import numpy as np
import pytest

from structures import analysis, formats, presets, statics
from structures.dynamics import Dynamics
from structures.generators import random_structure
from structures.limits import MAX_MODAL_COORDINATES
from structures.model import Structure, StructureError
from structures.simulate import simulate

ASSETS = __import__("pathlib").Path(__file__).resolve().parents[1] / "assets"
TWO_PI = 2.0 * np.pi


def _crossing_frequency(t: np.ndarray, q: np.ndarray) -> float:
    """Frequency, Hz, of an oscillation q(t) from its zero crossings (linear interpolation between samples)."""
    q = q - 0.5 * (q.max() + q.min())
    i = np.flatnonzero(np.sign(q[:-1]) * np.sign(q[1:]) < 0)
    tc = t[i] - q[i] * (t[i + 1] - t[i]) / (q[i + 1] - q[i])
    assert len(tc) >= 3, "fewer than two half periods simulated"
    return (len(tc) - 1) / (2.0 * (tc[-1] - tc[0]))


# ---------------------------------------------------------------------------------------------- analytic
def test_mass_between_two_stretched_strings_axial_and_transverse_frequencies():
    """A point mass m between two pinned anchors by stretched strings: axial omega^2 = 2 k / m, transverse
    2 gamma / m (the geometric stiffness alone, gamma = k (1 - rho / L))."""
    k, rho, L, m = 200.0, 0.6, 1.0, 2.0
    s = Structure.from_points([[-L, 0, 0], [0, 0, 0], [L, 0, 0]], [], [[0, 1], [1, 2]], stiffness=k, rest_length=rho,
                        node_mass=[0, m, 0], pinned=[0, 2])
    gamma = k * (1 - rho / L)
    md = analysis.modes(s)
    assert md.zero_modes == 0 and md.rigid_body_modes == 0
    expect = np.sqrt(np.array([2 * gamma / m, 2 * gamma / m, 2 * k / m])) / TWO_PI
    np.testing.assert_allclose(md.frequencies_hz, expect, rtol=1e-10)


def test_two_free_masses_on_a_string_at_rest_length():
    """Two free point masses joined by a string at its rest length: axial omega^2 = k / mu, mu = m1 m2 /
    (m1 + m2); the collinear free body has 5 rigid-body zero modes (no rotation about its own axis)."""
    k, m1, m2 = 200.0, 2.0, 3.0
    s = Structure.build([[0, 0, 0], [1, 0, 0]], [], [[0, 1]], stiffness=k, node_mass=[m1, m2])
    md = analysis.modes(s)
    assert md.zero_modes == 5 and md.rigid_body_modes == 5
    np.testing.assert_array_equal(md.frequencies_hz[:5], 0.0)
    np.testing.assert_allclose(md.frequencies_hz[5:], [np.sqrt(k * (m1 + m2) / (m1 * m2)) / TWO_PI], rtol=1e-10)


def test_pinned_bar_held_by_a_string_in_line_tension_softens_nothing():
    """A bar (mass m, length l) pinned at n1 along x, pulled on by a string to an anchor further along x:
    the bar is in tension (lambda = -gamma L_s / l < 0). A rotation theta moves the tip l theta sideways
    (string stiffness gamma) and l theta^2 / 2 back (string energy T l theta^2 / 2): transverse stiffness
    gamma (1 + L_s / l) at the tip over the rod's m / 3, omega^2 = 3 gamma (1 + L_s / l) / m. This fixes the
    sign of the bars' geometric term (a wrong sign gives 3 gamma (1 - L_s / l) / m = 0)."""
    l, Ls, k, rho, m = 1.0, 0.5, 100.0, 0.4, 2.0
    s = Structure.from_points([[0, 0, 0], [l, 0, 0], [l + Ls, 0, 0]], [[0, 1]], [[1, 2]], bar_mass=m, stiffness=k,
                        rest_length=rho, pinned=[0, 2])
    gamma = k * (1 - rho / Ls)
    model = analysis.modal_model(s)
    np.testing.assert_allclose(model.lam, [-gamma * Ls / l], rtol=1e-12)
    md = analysis.modes(s, model=model)
    expect = np.sqrt(3 * gamma * (1 + Ls / l) / m) / TWO_PI
    np.testing.assert_allclose(md.frequencies_hz, [expect, expect], rtol=1e-10)
    assert md.zero_modes == 0 and md.rigid_body_modes == 0  # the pins' axis passes through the tip


def test_pinned_bar_with_a_side_string_and_rigid_rotation_about_the_pins():
    """A string at rest length (gamma 0, taut) across the tip: omega^2 = k l^2 / (m l^2 / 3) = 3 k / m; the
    rotation about the line through the two pins is a rigid-body motion (zero mode, counted as such)."""
    k, m = 50.0, 1.5
    s = Structure.from_points([[0, 0, 0], [1, 0, 0], [1, 1, 0]], [[0, 1]], [[1, 2]], bar_mass=m, stiffness=k,
                        pinned=[0, 2])
    md = analysis.modes(s)
    assert (md.zero_modes, md.rigid_body_modes) == (1, 1)
    np.testing.assert_allclose(md.frequencies_hz[1], np.sqrt(3 * k / m) / TWO_PI, rtol=1e-10)
    z = md.shapes[0][:, 1]  # the zero mode moves the tip out of the plane of the pins and the bar
    assert abs(z[2]) > 0 and np.allclose(z[:2], 0, atol=1e-12)


# ---------------------------------------------------------------------------------------------- the stiffness
def _generalised_force(s: Structure, N: np.ndarray, lam: np.ndarray) -> np.ndarray:
    """The gradient of the Lagrangian V - sum lambda_i c_i in N, free coordinates node-major: the string
    law's forces (statics.force_densities, App. A) and the bars' constraint forces, Eqs. 2.37-2.38."""
    g = statics.force_densities(s, N)
    S = N[:, s.strings[:, 1]] - N[:, s.strings[:, 0]]
    B = N[:, s.bars[:, 1]] - N[:, s.bars[:, 0]]
    F = np.zeros((3, s.n))
    for d in range(3):
        F[d] += np.bincount(s.strings[:, 1], g * S[d], s.n) - np.bincount(s.strings[:, 0], g * S[d], s.n)
        F[d] -= np.bincount(s.bars[:, 1], lam * B[d], s.n) - np.bincount(s.bars[:, 0], lam * B[d], s.n)
    return F[:, s.free].T.reshape(-1)


@pytest.mark.parametrize("make", [lambda: presets.build("tbar", {"dim": 3}), lambda: presets.build("t2d1-arm"),
                                  lambda: random_structure(30, class_k=3, seed=4, pinned=2)])
def test_tangent_stiffness_is_the_jacobian_of_the_string_law_forces(make):
    """K equals the central-difference Jacobian of the forces the string law gives (any lambda; slack and
    taut strings alike, away from the slack point)."""
    s = make()
    lam = np.linspace(-3.0, 5.0, s.beta)
    K = analysis.tangent_stiffness(s, lam=lam)
    h = 1e-6
    J = np.zeros_like(K)
    for c, (node, d) in enumerate((j, d) for j in s.free for d in range(3)):
        Np, Nm = np.array(s.N), np.array(s.N)
        Np[d, node] += h
        Nm[d, node] -= h
        J[:, c] = (_generalised_force(s, Np, lam) - _generalised_force(s, Nm, lam)) / (2 * h)
    np.testing.assert_allclose(K, J, atol=1e-6 * np.abs(K).max())


def test_bar_force_densities_are_the_dynamics_lagrange_multipliers():
    """At an equilibrium at rest the statics' lambda (used in K) are Dynamics' multipliers, accelerations 0."""
    s = presets.build("t2d1-arm")
    Ndd, lam = Dynamics(s).accelerations(s.N, np.zeros_like(s.N), return_lambda=True)
    model = analysis.modal_model(s)
    assert np.abs(Ndd).max() < 1e-8
    np.testing.assert_allclose(model.lam, lam, atol=1e-8 * np.abs(lam).max())


# ---------------------------------------------------------------------------------------------- simulator
def test_tbar_free_response_at_small_amplitude_has_the_modal_frequency():
    """assets/tbar_free.json's motion (vertical bar moved left) scaled to 1 mm: the simulator's oscillation
    frequency is one of the T-bar's natural frequencies (3.8985 Hz; the file's 0.5 m gives 3.855 Hz, the
    nonlinear response)."""
    sc = formats.load_scenario(ASSETS / "tbar_free.json")
    s = sc.structure
    d = (np.asarray(sc.initial_nodes) - s.N) / 0.5 * 1e-3
    tr = simulate(s, duration=2.0, dt=1e-3, initial_nodes=s.N + d)
    x = tr.N[:, 0, 1] - 0.5 * (tr.N[:, 0, 0] + tr.N[:, 0, 2])
    f_sim = _crossing_frequency(tr.t, x)
    f = analysis.modes(s).frequencies_hz
    assert np.min(np.abs(f - f_sim)) / f_sim < 1e-4, (f_sim, f)
    assert abs(f_sim - 3.8985) < 1e-3


def _modal_response(s: Structure, which: int, periods: float = 3.0, dt: float = 1e-3) -> tuple[float, float]:
    """(f of mode ``which``, the frequency the simulator gives started along that mode at small amplitude)."""
    md = analysis.modes(s)
    f, phi = md.frequencies_hz[which], md.shapes[which]
    eps = 1e-4 * np.ptp(s.N, axis=1).max() / np.abs(phi).max()
    tr = simulate(s, duration=periods / f, dt=dt, initial_nodes=s.N + eps * phi)
    model = analysis.modal_model(s)
    X = (tr.N - s.N)[:, :, s.free].transpose(0, 2, 1).reshape(len(tr.t), -1)
    q = X @ model.Mx @ phi[:, s.free].T.reshape(-1)  # modal coordinate phi^T M (x - x0)
    return f, _crossing_frequency(tr.t, q)


@pytest.mark.parametrize("name, params", [("tbar", {}), ("tbar", {"dim": 3}), ("dbar", {}), ("dbar", {"dim": 3}),
                                          ("t2d1-arm", {})])
def test_free_response_along_the_lowest_mode_oscillates_at_its_frequency(name, params):
    """The key check: started along the lowest non-zero (stable) mode, the nonlinear simulation oscillates
    at that mode's frequency (zero crossings of the modal coordinate)."""
    s = presets.build(name, params)
    md = analysis.modes(s)
    which = int(np.flatnonzero(md.frequencies_hz > 0)[0])
    f, f_sim = _modal_response(s, which)
    assert abs(f_sim - f) / f < 1e-4, (f, f_sim)  # measured: 1e-8 to 9e-6


def test_unstable_mode_of_the_planar_dbar_grows_in_the_simulator():
    """The planar D-bar's negative-stiffness mode (out of plane, its bars buckling in z) grows: the
    simulator started 1e-6 m along it leaves by orders of magnitude, where a stable mode would stay."""
    s = presets.build("dbar")
    md = analysis.modes(s)
    assert md.frequencies_hz[0] < 0 and md.out_of_plane[0]
    rate = TWO_PI * abs(md.frequencies_hz[0])  # e-folding rate 1/s
    tr = simulate(s, duration=5.0 / rate, dt=1e-3, initial_nodes=s.N + 1e-6 * md.shapes[0] / np.abs(md.shapes[0]).max())
    grown = np.abs(tr.N[-1, 2]).max() / 1e-6
    assert grown > 20  # cosh(5) = 74 at linear order


# ---------------------------------------------------------------------------------------------- invariances
def test_rigid_rotation_leaves_frequencies_unchanged():
    s = presets.build("t2d1-arm")
    a, b = 0.7, -0.4
    Rz = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])
    Rx = np.array([[1, 0, 0], [0, np.cos(b), -np.sin(b)], [0, np.sin(b), np.cos(b)]])
    r = s.with_nodes(Rx @ Rz @ s.N + np.array([[1.0], [2.0], [-3.0]]))
    f0, f1 = analysis.modes(s).frequencies_hz, analysis.modes(r).frequencies_hz
    np.testing.assert_allclose(f1, f0, atol=1e-9 * f0.max())


def test_scaling_every_stiffness_scales_frequencies_by_its_square_root():
    """k -> c k with the rest lengths kept: gamma = k (1 - rho/L) -> c gamma, lambda -> c lambda (linear
    statics), so K -> c K exactly and f -> sqrt(c) f (material and geometric parts alike). Keeping the
    prestress gamma instead would not (the geometric part stays)."""
    s = presets.build("tbar", {"dim": 3})
    c = 4.0
    f0 = analysis.modes(s).frequencies_hz
    f1 = analysis.modes(s.replace(stiffness=c * s.stiffness)).frequencies_hz
    np.testing.assert_allclose(f1, np.sqrt(c) * f0, rtol=1e-9, atol=1e-12)
    kept = analysis.modes(s.replace(stiffness=c * s.stiffness), gamma=statics.force_densities(s)).frequencies_hz
    assert np.abs(kept - np.sqrt(c) * f0).max() > 1e-3 * f0.max()


# ---------------------------------------------------------------------------------------------- stability
def test_stability_verdicts_of_the_presets():
    st = analysis.stability(presets.build("tbar", {"dim": 3}))
    assert st.verdict == "stable" and st.zero_modes == 6 and st.rigid_body_modes == 6
    assert st.lines()[0] == f"stable: lowest frequency {st.lowest_hz:.3g} Hz"
    d = analysis.stability(presets.build("dbar"))
    assert d.verdict == "unstable" and d.out_of_plane_unstable == 1 and "out of its plane" in d.lines()[0]


def test_a_mechanism_is_named_by_its_nodes_and_axis_never_nan():
    """A bar pinned at n1 with a side string at n2 and two more pins: n2 can swing in z with no stiffness."""
    s = Structure.build([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 0, 1]], [[0, 1]], [[1, 2]], pinned=[0, 2, 3])
    md = analysis.modes(s)
    assert md.zero_modes == 1 and md.rigid_body_modes == 0 and np.isfinite(md.frequencies_hz).all()
    st = analysis.stability(s)
    assert st.verdict == "mechanism" and st.mechanisms == 1
    assert st.lines()[0] == "mechanism: 1 zero mode(s) (n2 moves freely in z)"


def test_counts_of_mechanisms_and_self_stresses_follow_calladine_maxwell():
    """2D T-bar in 3D: 12 coordinates, 6 members of rank 5: one self-stress (the uniform prestress) and
    12 - 5 - 6 = 1 infinitesimal mechanism (out of plane), which the prestress stiffens."""
    st = analysis.stability(presets.build("tbar"))
    assert (st.self_stresses, st.mechanisms, st.prestress_stable) == (1, 1, True)


# ---------------------------------------------------------------------------------------------- bad input
def test_not_in_equilibrium_is_refused_by_modes_and_a_verdict_of_stability():
    s = presets.build("tbar", {"dim": 3})
    bad = s.replace(rest_length=s.rest_length * np.linspace(0.9, 1.0, s.alpha))
    with pytest.raises(StructureError, match=r"not in equilibrium: residual \d"):
        analysis.modes(bad)
    st = analysis.stability(bad)
    assert st.verdict == "not in equilibrium" and st.residual > 0.1
    assert st.lines() == [f"not in equilibrium: residual {st.residual:.3g} N - analyse an equilibrium "
                          "(prestress the design, or give the loads it carries)"]


def test_too_large_a_problem_is_refused_with_the_figure_before_any_matrix():
    s = random_structure(MAX_MODAL_COORDINATES // 3 + 20, seed=1)
    with pytest.raises(StructureError, match=rf"{3 * s.n:,} coordinates; .* limited to {MAX_MODAL_COORDINATES:,}"):
        analysis.modes(s)


@pytest.mark.parametrize("kwargs, message", [
    ({"N": np.zeros((3, 2))}, r"N: expected a \(3, 6\) node matrix"),
    ({"gamma": [1.0]}, r"gamma: expected 9 values"),
    ({"gamma": [np.nan] * 9}, r"gamma\[0\]: a string force density must be finite"),
    ({"count": 0}, r"count: expected a positive whole number"),
    ({"count": True}, r"count: expected a positive whole number"),
    ({"W": np.full((3, 6), np.nan)}, r"W\[0\]: node loads must be finite"),
    ({"W": np.zeros((2, 6))}, r"W: expected a \(3, 6\) matrix"),
])
def test_bad_arguments_are_one_line_errors(kwargs, message):
    with pytest.raises(StructureError, match=message):
        analysis.modes(presets.build("tbar", {"dim": 3}), **kwargs)


def test_a_configuration_the_bars_do_not_allow_is_refused():
    s = presets.build("tbar", {"dim": 3})
    N = np.array(s.N)
    N[:, 0] *= 1.1
    with pytest.raises(StructureError, match=r"N: bars\[\d\] has length"):
        analysis.modes(s, N=N)


def test_count_returns_the_lowest_modes_of_the_full_solve():
    s = presets.build("t2d1-arm")
    full = analysis.modes(s).frequencies_hz
    np.testing.assert_allclose(analysis.modes(s, count=10).frequencies_hz, full[:10], atol=1e-9 * full.max())


def test_a_slack_string_adds_no_stiffness():
    """The side string of the pinned bar made slack (rest length 1.2 m > 1 m): no material part, no
    geometric part, so the in-plane swing is a mechanism as well (it was 3 k / m taut)."""
    s = Structure.from_points([[0, 0, 0], [1, 0, 0], [1, 1, 0]], [[0, 1]], [[1, 2]], stiffness=50.0,
                              rest_length=[1.2], pinned=[0, 2])
    md = analysis.modes(s)
    assert (md.zero_modes, md.rigid_body_modes) == (2, 1)
    np.testing.assert_array_equal(md.frequencies_hz, 0.0)


def test_results_are_json_without_nan():
    """What the faces export: plain JSON, no NaN (json refuses it with allow_nan=False), labels 1-based."""
    import json

    s = Structure.from_points([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 0, 1]], [[0, 1]], [[1, 2]], pinned=[0, 2, 3])
    st = analysis.stability(s).as_dict()
    json.dumps(analysis.modes(s).as_dict(), allow_nan=False)
    json.dumps(st, allow_nan=False)
    assert st["verdict"] == "mechanism" and st["loose"] == ["n2 moves freely in z"]
