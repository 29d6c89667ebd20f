"""Reference trajectories (exact derivatives, parser) and the T_kD_1 / T2D1 kinematic deployment model."""

import math

import numpy as np
import pytest

from structures import presets as P
from structures import trajectories as T
from structures.model import StructureError

H = 1e-5  # s (or rad): central finite-difference step
FD_REL = 1e-6  # relative tolerance of analytic vs central finite differences
# sample times (s) at least 0.02 s from every breakpoint used below (0, 0.5, 1, 2, 2.5, 3, 3.5, 5)
TS = np.array([0.13, 0.41, 0.77, 1.23, 1.61, 2.2, 2.77, 3.14, 3.8, 4.43, 5.6])


def _fd_check(ref, ts=TS):
    """Yd and Ydd against central differences of Y and Yd, relative to the size of each quantity."""
    Y, Yd, Ydd = ref.sample(ts)
    Yp, Ydp, _ = ref.sample(ts + H)
    Ym, Ydm, _ = ref.sample(ts - H)
    fd_v, fd_a = (Yp - Ym) / (2 * H), (Ydp - Ydm) / (2 * H)
    np.testing.assert_allclose(Yd, fd_v, rtol=0, atol=FD_REL * max(1.0, np.abs(Yd).max()))
    np.testing.assert_allclose(Ydd, fd_a, rtol=0, atol=FD_REL * max(1.0, np.abs(Ydd).max()))
    return Y, Yd, Ydd


A0 = np.array([[0.0, 1.0, -2.0]])  # (1, 3): j = 1 axis x h = 3 nodes, m
A1 = np.array([[4.0, -1.0, 0.5]])

REFS = {
    "hold": T.Hold(A1),
    "ramp": T.Ramp(A0, A1, t0=0.5, T=2.5),
    "minjerk": T.MinimumJerk(A0, A1, t0=0.5, T=2.5),
    "sinusoid": T.Sinusoid(A0, A1, omega=1.7, phase=0.3, t0=0.5),
    "sinusoid-finite": T.Sinusoid(A0, A1, omega=1.7, phase=0.3, t0=0.5, T=2.5),
    "quarter-sine": T.quarter_sine(1.0, 7.0, 3.0),
    "half-cosine": T.half_cosine(1.0, 7.0, 3.0),
    "keyframes-minjerk": T.Keyframes([0.0, 1.0, 2.5, 3.5], np.stack([A0, A1, -A1, A0]), "minjerk"),
    "keyframes-cubic": T.Keyframes([0.0, 1.0, 2.5, 3.5], np.stack([A0, A1, -A1, A0]), "cubic"),
    "keyframes-linear": T.Keyframes([0.0, 1.0, 2.5, 3.5], np.stack([A0, A1, -A1, A0]), "linear"),
    "withhold": T.WithHold(T.MinimumJerk(A0, A1, T=2.0), 3.0),
    "affine": T.Affine(T.half_cosine(0.0, 1.0, 3.0), scale=A1, offset=A0),
    "projected": T.Projected(T.Sinusoid(np.ones((3, 4)), np.arange(12.0).reshape(3, 4), omega=2.0),
                             np.array([[1.0, 0.0, 0.0]]), np.eye(4)[:, [1, 3]]),
}


# ============================================================================================== references
@pytest.mark.parametrize("name", list(REFS))
def test_derivatives_match_finite_differences(name):
    ref = REFS[name]
    Y, Yd, Ydd = _fd_check(ref)
    assert Y.shape == (len(TS),) + ref.shape and Yd.shape == Y.shape and Ydd.shape == Y.shape
    for i, t in enumerate(TS):  # __call__ agrees with sample
        y, yd, ydd = ref(t)
        assert y.shape == ref.shape
        np.testing.assert_allclose(y, Y[i], atol=1e-15, rtol=0)
        np.testing.assert_allclose(ydd, Ydd[i], atol=1e-15, rtol=0)


@pytest.mark.parametrize("name", list(REFS))
def test_constant_after_duration(name):
    ref = REFS[name]
    if not math.isfinite(ref.duration):
        assert name in ("sinusoid", "projected")  # endless sinusoids
        return
    Y, Yd, Ydd = ref.sample(ref.duration + np.array([0.0, 0.3, 10.0]))
    np.testing.assert_allclose(Y - Y[0], 0.0, atol=1e-15, rtol=0)
    np.testing.assert_allclose(Yd[1:], 0.0, atol=0, rtol=0)
    np.testing.assert_allclose(Ydd[1:], 0.0, atol=0, rtol=0)


def test_hold_is_a_step_to_the_value():
    Y, Yd, Ydd = T.Hold(A1).sample([0.0, 2.0])
    np.testing.assert_array_equal(Y, [A1, A1])
    assert np.all(Yd == 0) and np.all(Ydd == 0) and T.Hold(A1).duration == 0.0


def test_ramp_values_and_piecewise_constant_rate():
    r = REFS["ramp"]  # A0 -> A1 over [0.5, 3.0]
    Y, Yd, Ydd = r.sample([0.0, 0.5, 1.75, 3.0, 4.0])
    np.testing.assert_allclose(Y[[0, 1]], [A0, A0], atol=1e-15)
    np.testing.assert_allclose(Y[2], (A0 + A1) / 2, atol=1e-15)
    np.testing.assert_allclose(Y[[3, 4]], [A1, A1], atol=1e-15)
    np.testing.assert_allclose(Yd[[1, 2]], [(A1 - A0) / 2.5] * 2, atol=1e-15)  # right-continuous at t0
    np.testing.assert_array_equal(Yd[[0, 3, 4]], 0.0)
    np.testing.assert_array_equal(Ydd, 0.0)
    assert r.duration == 3.0


def test_minimum_jerk_endpoints_rest_and_peak_speed():
    r = REFS["minjerk"]  # A0 -> A1 over [0.5, 3.0]
    Y, Yd, Ydd = r.sample([0.5, 3.0, 1.75])
    np.testing.assert_allclose(Y[0], A0, atol=1e-15)
    np.testing.assert_allclose(Y[1], A1, atol=1e-15)
    np.testing.assert_allclose(Yd[:2], 0.0, atol=1e-15)
    np.testing.assert_allclose(Ydd[:2], 0.0, atol=1e-15)
    np.testing.assert_allclose(Y[2], (A0 + A1) / 2, atol=1e-15)
    np.testing.assert_allclose(Yd[2], 1.875 * (A1 - A0) / 2.5, rtol=1e-14)  # peak speed 15/8 d/T
    np.testing.assert_allclose(Ydd[2], 0.0, atol=1e-14)
    # the two ends' derivative are continuous: just outside [t0, t0 + T] everything is at rest
    Yo, Ydo, Yddo = r.sample([0.5 - 1e-9, 3.0 + 1e-9])
    np.testing.assert_allclose(Ydo, 0.0, atol=0)
    np.testing.assert_allclose(Yo, [A0, A1], atol=1e-15)


def test_sinusoid_values_and_hold_after_T():
    s = REFS["sinusoid-finite"]  # A0 + A1 sin(1.7 (t - 0.5) + 0.3) on [0.5, 3.0]
    t = 1.9
    Y, Yd, Ydd = s(t)
    arg = 1.7 * (t - 0.5) + 0.3
    np.testing.assert_allclose(Y, A0 + A1 * math.sin(arg), atol=1e-15)
    np.testing.assert_allclose(Yd, A1 * 1.7 * math.cos(arg), atol=1e-14)
    np.testing.assert_allclose(Ydd, -A1 * 1.7**2 * math.sin(arg), atol=1e-14)
    before, after = s(0.0), s(4.0)
    np.testing.assert_allclose(before[0], A0 + A1 * math.sin(0.3), atol=1e-15)
    np.testing.assert_allclose(after[0], A0 + A1 * math.sin(1.7 * 2.5 + 0.3), atol=1e-15)
    assert np.all(before[1] == 0) and np.all(after[1] == 0) and np.all(after[2] == 0)
    assert s.duration == 3.0 and REFS["sinusoid"].duration == math.inf


def test_arm_profiles_start_and_end():
    x0, x1, Tp = 1.0, 7.0, 3.0
    hc, qs = T.half_cosine(x0, x1, Tp), T.quarter_sine(x0, x1, Tp)
    for prof in (hc, qs):
        y0, _, _ = prof(0.0)
        y1, v1, _ = prof(Tp)
        assert float(y0) == pytest.approx(x0, abs=1e-15) and float(y1) == pytest.approx(x1, abs=1e-14)
        assert abs(float(prof(Tp - 1e-12)[1])) < 1e-9  # arrives at rest
        assert prof.duration == Tp and abs(float(v1)) == 0.0
    # half-cosine: zero start velocity; start acceleration (x1 - x0)/2 (pi/T)^2
    _, v0, a0 = hc(0.0)
    assert abs(float(v0)) < 1e-15
    assert float(a0) == pytest.approx(3.0 * (math.pi / 3.0) ** 2, rel=1e-14)
    assert float(hc(1.5)[0]) == pytest.approx(4.0, abs=1e-14) and float(hc(1.5)[1]) == pytest.approx(math.pi, rel=1e-14)
    # quarter-sine: starts with velocity (x1 - x0) pi/(2T) = pi m/s, ends with acceleration -(x1 - x0)(pi/(2T))^2
    _, v0, _ = qs(0.0)
    assert float(v0) == pytest.approx(math.pi, rel=1e-14)
    assert float(qs(Tp - 1e-12)[2]) == pytest.approx(-6.0 * (math.pi / 6.0) ** 2, rel=1e-9)
    # x1 exactly reached and the mid point of the quarter sine: 1 + 6 sin(pi/4)
    assert float(qs(1.5)[0]) == pytest.approx(1.0 + 6.0 * math.sqrt(0.5), abs=1e-14)


@pytest.mark.parametrize("interp", T.INTERPOLATIONS)
def test_keyframes_pass_through_keyframes(interp):
    times = np.array([0.0, 1.0, 2.5, 3.5])
    values = np.stack([A0, A1, -A1, A0])
    k = T.Keyframes(times, values, interp)
    Y, Yd, _ = k.sample(times)
    np.testing.assert_allclose(Y, values, atol=1e-14, rtol=0)
    Yo, Ydo, Yddo = k.sample([-1.0, 9.0])
    np.testing.assert_allclose(Yo, values[[0, -1]], atol=1e-14, rtol=0)
    assert np.all(Ydo == 0) and np.all(Yddo == 0)
    assert k.shape == (1, 3) and k.duration == 3.5
    if interp == "minjerk":  # at rest at every keyframe
        np.testing.assert_allclose(Yd, 0.0, atol=1e-14)
    if interp == "cubic":  # clamped: zero end velocities; C2 across an interior knot
        np.testing.assert_allclose(Yd[[0, -1]], 0.0, atol=1e-12)
        a = k.sample([1.0 - 1e-9, 1.0 + 1e-9])[2]
        np.testing.assert_allclose(a[0], a[1], atol=1e-6)
    if interp == "linear":
        np.testing.assert_allclose(k(0.5)[1], (A1 - A0) / 1.0, atol=1e-14)


def test_withhold_holds_the_final_value():
    base = T.half_cosine(1.0, 7.0, 3.0)
    w = T.WithHold(base, 2.0)
    assert w.duration == 5.0 and w.shape == ()
    Y, Yd, Ydd = w.sample([1.2, 3.0, 3.5, 4.9, 5.0, 8.0])
    np.testing.assert_allclose(Y[0], base(1.2)[0], atol=0)
    np.testing.assert_allclose(Y[1:], 7.0, atol=1e-14)
    np.testing.assert_array_equal(Yd[2:], 0.0)
    np.testing.assert_array_equal(Ydd[2:], 0.0)
    with pytest.raises(StructureError, match="finite duration"):
        T.WithHold(T.Sinusoid(0.0, 1.0, omega=1.0), 2.0)
    with pytest.raises(StructureError, match=r"WithHold.hold: must be a non-negative number of seconds, got -1"):
        T.WithHold(base, -1)


def test_constructor_errors_name_the_field():
    with pytest.raises(StructureError, match=r"^MinimumJerk.T: must be a positive number of seconds, got 0$"):
        T.MinimumJerk(0.0, 1.0, T=0)
    with pytest.raises(StructureError, match=r"^Ramp: shapes \(2,\), \(3,\) do not broadcast"):
        T.Ramp([0.0, 1.0], [0.0, 1.0, 2.0], T=1.0)
    with pytest.raises(StructureError, match=r"^Keyframes.times: must be strictly increasing"):
        T.Keyframes([0.0, 2.0, 1.0], [0.0, 1.0, 2.0])
    with pytest.raises(StructureError, match=r"^Keyframes.interpolation: must be one of minjerk, cubic, linear"):
        T.Keyframes([0.0, 1.0], [0.0, 1.0], "spline")
    with pytest.raises(StructureError, match=r"^Sinusoid.omega: must be a positive number of rad/s"):
        T.Sinusoid(0.0, 1.0, omega=-2.0)


# ============================================================================================== parser
F = "control.objectives[0].trajectory"
START = np.array([[1.0, 2.0]])  # (1, 2)
TARGET = np.array([[7.0, -2.0]])


def test_parser_builds_each_type():
    r = T.reference_from_dict({"type": "hold"}, START, TARGET, F)
    assert isinstance(r, T.Hold) and np.array_equal(r(0.0)[0], TARGET)
    r = T.reference_from_dict({"type": "ramp", "duration": 2, "start_time": 1}, START, TARGET, F)
    assert isinstance(r, T.Ramp) and r.duration == 3.0
    np.testing.assert_allclose(r(2.0)[0], (START + TARGET) / 2, atol=1e-15)
    r = T.reference_from_dict({"type": "minjerk", "duration": 2.0, "hold": 1.5}, START, TARGET, F)
    assert isinstance(r, T.WithHold) and isinstance(r.ref, T.MinimumJerk) and r.duration == 3.5
    r = T.reference_from_dict({"type": "sine", "amplitude": 0.5, "frequency": 0.25, "phase": 0.1}, START, None, F)
    assert isinstance(r, T.Sinusoid) and r.omega == pytest.approx(math.pi / 2, rel=1e-15)
    np.testing.assert_allclose(r(1.0)[0], START + 0.5 * math.sin(math.pi / 2 + 0.1), atol=1e-15)  # offset = start
    r = T.reference_from_dict({"type": "sine", "amplitude": [[1, 2]], "omega": 3, "offset": 0, "duration": 2,
                               "hold": 1}, START, None, F)
    assert r.duration == 3.0 and r.shape == (1, 2)
    np.testing.assert_allclose(r(0.5)[0], [[math.sin(1.5), 2 * math.sin(1.5)]], atol=1e-15)
    r = T.reference_from_dict({"type": "keyframes", "times": [0, 1, 2], "values": [[[1, 2]], [[3, 3]], [[0, 0]]],
                               "interpolation": "cubic"}, START, None, F)
    assert isinstance(r, T.Keyframes) and r.interpolation == "cubic"
    np.testing.assert_allclose(r(1.0)[0], [[3.0, 3.0]], atol=1e-14)
    for kind, maker in (("quarter-sine", T.quarter_sine), ("half-cosine", T.half_cosine)):
        r = T.reference_from_dict({"type": kind, "duration": 3}, START, TARGET, F)
        ex = maker(START, TARGET, 3.0)
        for t in (0.0, 1.1, 3.0):
            np.testing.assert_allclose(r(t)[0], ex(t)[0], atol=1e-15)
        np.testing.assert_allclose(r(3.0)[0], TARGET, atol=1e-14)


@pytest.mark.parametrize("d, target, message", [
    ({"type": "ramp", "duration": -1}, TARGET, rf"^{F}.duration: must be a positive number of seconds, got -1$"),
    ({"type": "minjerk"}, TARGET, rf"^{F}.duration: required for type 'minjerk'$"),
    ({"type": "ramp", "duration": 1, "start_time": "soon"}, TARGET,
     rf"^{F}.start_time: must be a non-negative number of seconds, got 'soon'$"),
    ({"type": "spline"}, TARGET, rf"^{F}.type: unknown type 'spline' \(known: hold, ramp, minjerk, sine, keyframes, "
                                 r"quarter-sine, half-cosine\)$"),
    ({"duration": 1}, TARGET, rf"^{F}.type: missing \(known: hold, ramp"),
    ({"type": "ramp", "duration": 1, "speed": 2}, TARGET,
     rf"^{F}.speed: unknown key for type 'ramp' \(known: type, duration, start_time, hold\)$"),
    ({"type": "hold"}, None, rf"^{F}.type: 'hold' needs the objective's target$"),
    ({"type": "hold", "hold": -2}, TARGET, rf"^{F}.hold: must be a non-negative number of seconds, got -2$"),
    ({"type": "sine", "amplitude": 1}, None, rf"^{F}: type 'sine' needs exactly one of omega \(rad/s\) or frequency"),
    ({"type": "sine", "amplitude": 1, "omega": 1, "frequency": 1}, None, rf"^{F}: type 'sine' needs exactly one"),
    ({"type": "sine", "omega": 1}, None, rf"^{F}.amplitude: required for type 'sine'$"),
    ({"type": "sine", "amplitude": [1, 2, 3], "omega": 1}, None,
     rf"^{F}.amplitude: expected a number or shape \[1, 2\], got shape \[3\]$"),
    ({"type": "sine", "amplitude": 1, "frequency": 0}, None, rf"^{F}.frequency: must be a positive number, got 0$"),
    ({"type": "sine", "amplitude": 1, "omega": 1, "hold": 2}, None, rf"^{F}.hold: needs a finite duration"),
    ({"type": "keyframes", "times": [0, 1], "values": [0]}, None,
     rf"^{F}.values: expected 2 values \(one per time\), got 1$"),
    ({"type": "keyframes", "times": [0, 1, 1], "values": [0, 1, 2]}, None, rf"^{F}.times: must be strictly incr"),
    ({"type": "keyframes", "times": [0, 1], "values": [0, 1], "interpolation": "spline"}, None,
     rf"^{F}.interpolation: must be one of minjerk, cubic, linear, got 'spline'$"),
    ({"type": "half-cosine", "duration": 0}, TARGET, rf"^{F}.duration: must be a positive number of seconds, got 0$"),
    ({"type": "ramp", "duration": 1}, np.zeros((2, 2)), rf"^{F}: target shape \[2, 2\] differs from the start's"),
    ("ramp", TARGET, rf"^{F}: must be an object"),
])
def test_parser_errors_name_the_field(d, target, message):
    with pytest.raises(StructureError, match=message.replace("[0]", r"\[0\]")):
        T.reference_from_dict(d, START, target, F)


# ============================================================================================== deployment
@pytest.fixture(scope="module")
def arm():
    return P.build("t2d1-arm")


@pytest.fixture(scope="module")
def arm_deployed():
    return P.build("t2d1-arm", {"deployed": True})


THETAS = np.linspace(0.05, 1.52, 12)  # rad, well inside (0, pi/2)


def _check_lengths(model, s):
    for th in list(THETAS) + [model.theta0]:
        moved = s.with_nodes(model.nodes(th))
        np.testing.assert_allclose(moved.bar_lengths, s.bar_lengths, rtol=0, atol=1e-12)


def test_arm_deployment_keeps_bars_and_pins(arm):
    m = T.DeploymentModel(arm)
    assert m.end_node == 22 and m.span_max == pytest.approx(8 * P.ARM_DBAR_LENGTH, rel=1e-15)
    _check_lengths(m, arm)
    radial = np.isclose(arm.bar_lengths, 1.0, atol=1e-12)
    for th in THETAS:
        N = m.nodes(th)
        np.testing.assert_array_equal(N[:, list(arm.pinned)], arm.N[:, list(arm.pinned)])
        np.testing.assert_allclose((N @ arm.Cb.T)[0, radial], 0.0, atol=1e-15)  # radial bars stay perpendicular
        assert N[0, 22] == pytest.approx(4 * 2 * P.ARM_DBAR_LENGTH * math.cos(th), abs=1e-14)


@pytest.mark.parametrize("k, dim", [(1, 2), (2, 2), (1, 3), (2, 3)])
def test_tkd1_deployment_keeps_bars(k, dim):
    s = P.build("tkd1", {"k": k, "dim": dim, "alpha_D": 35.0, "ell_D": 1.3})
    m = T.DeploymentModel(s)
    np.testing.assert_allclose(m.nodes(math.radians(35.0)), s.N, atol=1e-12, rtol=0)
    assert m.end_node == s.n - 1  # the last axial node is numbered last
    assert s.N[0, m.end_node] == pytest.approx(2**k * 2 * 1.3 * math.cos(math.radians(35.0)), abs=1e-12)
    _check_lengths(m, s)
    # the model at another angle is the preset built at that angle with the same radial bars
    other = P.build("tkd1", {"k": k, "dim": dim, "alpha_D": 55.0, "ell_D": 1.3, "radial_length": s.meta["radial_m"]})
    np.testing.assert_allclose(m.nodes(math.radians(55.0)), other.N, atol=1e-12, rtol=0)


def test_arm_stowed_and_deployed_match_presets(arm, arm_deployed):
    m = T.DeploymentModel(arm)
    th_s, th_d = m.theta_from_end_x(1.0), m.theta_from_end_x(7.0)
    assert th_s == pytest.approx(m.theta0, abs=1e-14)
    assert th_d == pytest.approx(T.DeploymentModel(arm_deployed).theta0, abs=1e-14)
    np.testing.assert_allclose(m.nodes(th_s), arm.N, atol=1e-12, rtol=0)
    np.testing.assert_allclose(m.nodes(th_d), arm_deployed.N, atol=1e-12, rtol=0)
    for frac in (0.25, 0.5, 0.8):  # presets.t2d1_arm_geometry is the same family (linear in the angle)
        th = th_s + frac * (th_d - th_s)
        np.testing.assert_allclose(m.nodes(th), P.t2d1_arm_geometry(frac), atol=1e-12, rtol=0)


@pytest.mark.parametrize("which", ["arm", "tkd1-3d"])
def test_theta_derivatives_match_finite_differences(which, arm):
    s = arm if which == "arm" else P.build("tkd1", {"k": 2, "dim": 3})
    m = T.DeploymentModel(s)
    for th in (0.3, 0.9, 1.4):
        d1, d2 = m.derivatives(th)
        fd1 = (m.nodes(th + H) - m.nodes(th - H)) / (2 * H)
        fd2 = (m.derivatives(th + H)[0] - m.derivatives(th - H)[0]) / (2 * H)
        fd2b = (m.nodes(th + 1e-4) - 2 * m.nodes(th) + m.nodes(th - 1e-4)) / 1e-8
        np.testing.assert_allclose(d1, fd1, rtol=0, atol=FD_REL * np.abs(d1).max())
        np.testing.assert_allclose(d2, fd2, rtol=0, atol=FD_REL * np.abs(d2).max())
        np.testing.assert_allclose(d2, fd2b, rtol=0, atol=1e-5 * np.abs(d2).max())


@pytest.mark.parametrize("profile", ["half-cosine", "quarter-sine"])
def test_chain_rule_matches_finite_differences(profile, arm):
    ref = T.arm_deployment_reference(arm, profile=profile)
    assert ref.shape == (3, 29) and ref.duration == 5.0
    ts = np.array([0.13, 0.77, 1.5, 2.2, 2.9, 3.6])
    N, Nd, Ndd = _fd_check(ref, ts)
    prof = (T.half_cosine if profile == "half-cosine" else T.quarter_sine)(1.0, 7.0, 3.0)
    x, xd, _ = prof.sample(ts)
    np.testing.assert_allclose(N[:, 0, 22], x, atol=1e-13)  # the end effector follows the profile
    np.testing.assert_allclose(Nd[:, 0, 22], xd, atol=1e-12)
    for i in range(len(ts)):  # every node stays on the bar-preserving family
        np.testing.assert_allclose(arm.with_nodes(N[i]).bar_lengths, arm.bar_lengths, atol=1e-12, rtol=0)
    np.testing.assert_array_equal(Nd[:, :, list(arm.pinned)], 0.0)


def test_arm_reference_middle_nodes_and_end_points(arm, arm_deployed):
    ref = T.arm_deployment_reference(arm)  # half-cosine 1 -> 7 m in 3 s, 2 s hold
    ts = np.linspace(0.0, 5.0, 51)
    N, Nd, Ndd = ref.sample(ts)
    np.testing.assert_allclose(N[0], arm.N, atol=1e-12, rtol=0)
    np.testing.assert_allclose(N[-1], arm_deployed.N, atol=1e-12, rtol=0)
    np.testing.assert_allclose(Nd[0], 0.0, atol=1e-12)  # half-cosine starts at rest
    np.testing.assert_array_equal(Nd[ts > 3.0], 0.0)
    mids = [1, 8, 15, 19]  # thesis n2, n9, n16, n20
    assert [g[0] for g in T.DeploymentModel(arm).middles] == mids
    np.testing.assert_allclose(N[:, 1, mids], 0.0, atol=1e-15)  # y = 0 throughout (Sec. 4.3)
    np.testing.assert_allclose(N[0, 2, mids], 1.0, atol=1e-12)
    np.testing.assert_allclose(N[-1, 2, mids], 0.5, atol=1e-12)
    assert np.all(np.diff(N[ts <= 3.0][:, 2, mids], axis=0) < 0)  # z decreases monotonically
    axial = [0, 4, 11, 18, 22]  # n1 n5 n12 n19 n23 stay on the axis
    np.testing.assert_allclose(N[:, 1:, axial], 0.0, atol=1e-15)
    # the end effector has the highest peak speed (Fig. 4.7(b))
    speed = np.linalg.norm(Nd, axis=1).max(axis=0)
    assert speed.argmax() == 22 and speed[22] == pytest.approx(math.pi, rel=1e-3)
    # L N R of Sec. 4.3: x of the 25 free nodes, L (1, 3), R (29, 25)
    free = [i for i in range(29) if i not in arm.pinned]
    Y = T.Projected(ref, np.array([[1.0, 0.0, 0.0]]), np.eye(29)[:, free])
    assert Y.shape == (1, 25)
    np.testing.assert_allclose(Y(1.7)[1], ref(1.7)[1][[0]][:, free], atol=0)


def test_deployment_errors(arm):
    with pytest.raises(StructureError, match=r"^structure.meta.preset: a deployment model needs a 'tkd1' or "
                                             r"'t2d1-arm' structure, got 'tbar'$"):
        T.DeploymentModel(P.build("tbar"))
    with pytest.raises(StructureError, match=r"^structure.nodes: not the t2d1-arm preset's geometry"):
        T.DeploymentModel(arm.with_nodes(arm.N + 0.01))
    m = T.DeploymentModel(arm)
    with pytest.raises(StructureError, match=r"^end_x: must be in \[0, 8.06226\] m"):
        m.theta_from_end_x(9.0)
    with pytest.raises(StructureError, match=r"^end_x: the end node's x must stay in \[0, 8.06226\) m, got 9"):
        m.reference(T.Hold(9.0))(0.0)
    with pytest.raises(StructureError, match=r"^NodeReference.end_x: must be a scalar Reference"):
        m.reference(T.Hold([1.0, 2.0]))
    with pytest.raises(StructureError, match=r"^profile: must be one of half-cosine, quarter-sine, got 'cubic'$"):
        T.arm_deployment_reference(arm, profile="cubic")
