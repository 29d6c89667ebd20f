"""Reference trajectories Ybar(t) for shape control, and the kinematic deployment model of the T_kD_1 arm.

Shape control (thesis Ch. 3) regulates the node coordinates of interest ``L N R`` to a reference ``Ybar``:
``E = L N R - Ybar`` (Eq. 3.3) with ``Edot = L Ndot R - Ybar_v`` and ``Eddot = L Nddot R - Ybar_a``, driven by
``Eddot + Edot Psi + E Theta = 0`` (Eq. 3.8). A control law therefore needs ``Ybar`` *and its first two time
derivatives* (the thesis's ``Ybar_p``, ``Ybar_v``, ``Ybar_a``); every :class:`Reference` here returns all three,
exactly (closed form, no finite differences).

Common interface of every reference::

    Y, Yd, Ydd = ref(t)          # arrays of ref.shape: m, m/s, m/s^2
    Y, Yd, Ydd = ref.sample(ts)  # (len(ts), *ref.shape) each, vectorised
    ref.duration                 # s: constant for t >= duration (math.inf for an endless sinusoid)

Types: :class:`Hold`, :class:`Ramp`, :class:`MinimumJerk`, :class:`Sinusoid` (with :func:`quarter_sine` and
:func:`half_cosine`, the two arm profiles of Sec. 4.3), :class:`Keyframes`, :class:`WithHold` (the thesis's
"2-second buffer"), :class:`Affine` and :class:`Projected` (``L Y R``, Eq. 3.3). :func:`reference_from_dict`
parses a scenario's ``"trajectory"`` object.

Deployment (Sec. 4.3): the thesis moves the end effector n23 of the T2D1 arm from the stowed x = 1 to x = 7 and
"uses a kinematics model" for the other nodes. :class:`DeploymentModel` is that model for any structure of the
``tkd1`` or ``t2d1-arm`` presets: one scalar, the common D-bar angle theta (from the x axis), places every node
(:func:`structures.presets.deployment_basis`: ``N = C + ell_D (cos theta H + sin theta R)``), keeping every bar's
length; :meth:`DeploymentModel.reference` turns an end-effector x(t) into ``N(t), Ndot(t), Nddot(t)`` by the
chain rule (:class:`NodeReference`). :func:`arm_deployment_reference` is the Sec. 4.3 set-up in one call.
"""

from __future__ import annotations

import abc
import dataclasses
import math
from collections.abc import Mapping
from typing import Any

import numpy as np
from scipy.interpolate import CubicSpline

from . import presets
from .model import Structure, StructureError

__all__ = [
    "Reference",
    "Hold",
    "Ramp",
    "MinimumJerk",
    "Sinusoid",
    "quarter_sine",
    "half_cosine",
    "Keyframes",
    "WithHold",
    "Affine",
    "Projected",
    "reference_from_dict",
    "TRAJECTORY_TYPES",
    "DeploymentModel",
    "NodeReference",
    "arm_deployment_reference",
]

Triple = tuple[np.ndarray, np.ndarray, np.ndarray]


# ============================================================================================== helpers
def _array(value: Any, field: str) -> np.ndarray:
    """A read-only float array of finite values (any shape)."""
    try:
        a = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise StructureError(f"{field}: must be a number or an array of numbers, got {value!r}") from None
    if not np.all(np.isfinite(a)):
        raise StructureError(f"{field}: must be finite, got {value!r}")
    a.setflags(write=False)
    return a


def _broadcast(field: str, *arrays: np.ndarray) -> tuple[np.ndarray, ...]:
    try:
        out = np.broadcast_arrays(*arrays)
    except ValueError:
        shapes = ", ".join(str(a.shape) for a in arrays)
        raise StructureError(f"{field}: shapes {shapes} do not broadcast together") from None
    res = []
    for a in out:
        a = np.array(a, dtype=float)
        a.setflags(write=False)
        res.append(a)
    return tuple(res)


def _seconds(value: Any, field: str, *, positive: bool = False, allow_inf: bool = False) -> float:
    """A time in seconds: finite (or +inf when allowed), >= 0 or > 0."""
    kind = "a positive" if positive else "a non-negative"
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise StructureError(f"{field}: must be {kind} number of seconds, got {value!r}")
    x = float(value)
    if math.isnan(x) or (math.isinf(x) and not (allow_inf and x > 0)) or x < 0 or (positive and x == 0):
        raise StructureError(f"{field}: must be {kind} number of seconds, got {value!r}")
    return x


def _check_rates(field: str, amplitude: float, rate: float) -> None:
    """Refuse a reference too fast to follow: a move of ``amplitude`` (m) at ``rate`` (1/s: omega, or one
    over a duration) whose speed amplitude x rate or acceleration amplitude x rate^2 would not be a finite
    number (with a margin of 100 for the profiles' peak factors), before any run evaluates it."""
    rate, amplitude = float(rate), float(amplitude)
    worst = max(rate, 100.0 * amplitude * rate * rate)  # float products overflow to inf, they do not raise
    if not math.isfinite(worst):
        raise StructureError(f"{field}: too fast to follow: a move of {amplitude:.3g} at a rate of {rate:.3g} /s "
                             f"has an acceleration of about {amplitude:.3g} x {rate:.3g}^2, which overflows")


def _time_vector(ts: Any) -> np.ndarray:
    t = np.asarray(ts, dtype=float)
    if t.ndim > 1:
        raise StructureError(f"ts: expected a scalar or a 1-D array of times, got shape {t.shape}")
    return np.atleast_1d(t)


def _col(s: np.ndarray, ndim: int) -> np.ndarray:
    """(m,) -> (m, 1, ..., 1) to broadcast against (m, *shape)."""
    return s.reshape(s.shape + (1,) * ndim)


def _blend(start: np.ndarray, delta: np.ndarray, s: np.ndarray, sd: np.ndarray, sdd: np.ndarray) -> Triple:
    """``start + delta * s(t)`` and its derivatives, (m, *shape) each."""
    k = start.ndim
    return start + delta * _col(s, k), delta * _col(sd, k), delta * _col(sdd, k)


def _minjerk_profile(u: np.ndarray, T: np.ndarray | float) -> Triple:
    """Quintic s(u) = 10u^3 - 15u^4 + 6u^5 of u = (t - t0)/T in [0, 1]; returns s, ds/dt, d2s/dt2."""
    s = u**3 * (10.0 + u * (-15.0 + 6.0 * u))
    sd = 30.0 * u**2 * (1.0 - u) ** 2 / T
    with np.errstate(over="ignore"):  # T^2 of a huge T overflows to inf: the acceleration is then 0
        sdd = 60.0 * u * (1.0 - u) * (1.0 - 2.0 * u) / (T * T)  # not T**2: a float power raises OverflowError
    return s, sd, sdd


# ============================================================================================== references
@dataclasses.dataclass(frozen=True, eq=False)
class Reference(abc.ABC):
    """A reference trajectory Ybar(t) with exact first and second time derivatives (thesis Eq. 3.3).

    Subclasses implement :meth:`_eval` on a vector of times and define :attr:`shape` and :attr:`duration`.
    """

    @property
    @abc.abstractmethod
    def shape(self) -> tuple[int, ...]:
        """Shape of Y (typically (j, h): axes of interest x nodes of interest)."""

    @property
    @abc.abstractmethod
    def duration(self) -> float:
        """Time, s, after which the reference is constant (zero rate); ``math.inf`` if never."""

    @abc.abstractmethod
    def _eval(self, t: np.ndarray) -> Triple:
        """(m,) times -> Y, Yd, Ydd, each (m, *shape)."""

    def sample(self, ts: Any) -> Triple:
        """Y, Yd, Ydd at the times ``ts`` (s), each of shape (len(ts), *shape): m, m/s, m/s^2."""
        return self._eval(_time_vector(ts))

    def __call__(self, t: float) -> Triple:
        """Y (m), Yd (m/s), Ydd (m/s^2) at time ``t`` (s), each of :attr:`shape`."""
        Y, Yd, Ydd = self._eval(np.array([float(t)]))
        return Y[0], Yd[0], Ydd[0]


@dataclasses.dataclass(frozen=True, eq=False)
class Hold(Reference):
    """The constant ``value`` (m) from t = 0: a step from wherever the structure starts (duration 0)."""

    value: Any

    def __post_init__(self) -> None:
        object.__setattr__(self, "value", _array(self.value, "Hold.value"))

    @property
    def shape(self) -> tuple[int, ...]:
        return self.value.shape

    @property
    def duration(self) -> float:
        return 0.0

    def _eval(self, t: np.ndarray) -> Triple:
        Y = np.broadcast_to(self.value, t.shape + self.value.shape).copy()
        return Y, np.zeros_like(Y), np.zeros_like(Y)


@dataclasses.dataclass(frozen=True, eq=False)
class _Segment(Reference):
    """Shared fields of a point-to-point move from ``start`` to ``end`` (m) over [t0, t0 + T] (s)."""

    start: Any
    end: Any
    t0: float = 0.0
    T: float = 1.0

    def __post_init__(self) -> None:
        name = type(self).__name__
        start, end = _broadcast(name, _array(self.start, f"{name}.start"), _array(self.end, f"{name}.end"))
        object.__setattr__(self, "start", start)
        object.__setattr__(self, "end", end)
        object.__setattr__(self, "t0", _seconds(self.t0, f"{name}.t0"))
        object.__setattr__(self, "T", _seconds(self.T, f"{name}.T", positive=True))

    @property
    def shape(self) -> tuple[int, ...]:
        return self.start.shape

    @property
    def duration(self) -> float:
        return self.t0 + self.T


@dataclasses.dataclass(frozen=True, eq=False)
class Ramp(_Segment):
    """Linear from ``start`` to ``end`` over [t0, t0 + T], constant outside.

    The velocity is discontinuous: (end - start)/T on [t0, t0 + T) and 0 elsewhere (right-continuous at both
    corners); the acceleration is reported as 0 everywhere (the two velocity jumps are impulses, not modelled).
    Prefer :class:`MinimumJerk` when the controller should not see velocity steps.
    """

    def _eval(self, t: np.ndarray) -> Triple:
        u = np.clip((t - self.t0) / self.T, 0.0, 1.0)
        inside = (t >= self.t0) & (t < self.t0 + self.T)
        sd = np.where(inside, 1.0 / self.T, 0.0)
        return _blend(self.start, self.end - self.start, u, sd, np.zeros_like(u))


@dataclasses.dataclass(frozen=True, eq=False)
class MinimumJerk(_Segment):
    """Minimum-jerk move: ``start + (end - start) s(u)``, s = 10u^3 - 15u^4 + 6u^5, u = (t - t0)/T clipped to [0, 1].

    Zero velocity and acceleration at both ends, so the reference is C2 in time; peak speed 1.875 |end - start|/T
    at u = 1/2.
    """

    def _eval(self, t: np.ndarray) -> Triple:
        u = np.clip((t - self.t0) / self.T, 0.0, 1.0)
        return _blend(self.start, self.end - self.start, *_minjerk_profile(u, self.T))


@dataclasses.dataclass(frozen=True, eq=False)
class Sinusoid(Reference):
    """``offset + amplitude sin(omega (t - t0) + phase)`` on [t0, t0 + T]; held (zero rate) outside.

    ``offset``, ``amplitude`` (m) and ``phase`` (rad) broadcast together to the reference's shape; ``omega`` rad/s
    (> 0). Before t0 the value is that at t0; after t0 + T (T finite) that at t0 + T. Rates jump where it is held
    unless the sinusoid is at a turning point there (see :func:`half_cosine`). ``duration`` is t0 + T.
    """

    offset: Any
    amplitude: Any
    omega: float
    phase: Any = 0.0
    t0: float = 0.0
    T: float = math.inf

    def __post_init__(self) -> None:
        off, amp, ph = _broadcast("Sinusoid", _array(self.offset, "Sinusoid.offset"),
                                  _array(self.amplitude, "Sinusoid.amplitude"), _array(self.phase, "Sinusoid.phase"))
        object.__setattr__(self, "offset", off)
        object.__setattr__(self, "amplitude", amp)
        object.__setattr__(self, "phase", ph)
        w = self.omega
        if isinstance(w, bool) or not isinstance(w, (int, float, np.integer, np.floating)) \
                or not math.isfinite(float(w)) or float(w) <= 0:
            raise StructureError(f"Sinusoid.omega: must be a positive number of rad/s, got {w!r}")
        object.__setattr__(self, "omega", float(w))
        object.__setattr__(self, "t0", _seconds(self.t0, "Sinusoid.t0"))
        object.__setattr__(self, "T", _seconds(self.T, "Sinusoid.T", positive=True, allow_inf=True))

    @property
    def shape(self) -> tuple[int, ...]:
        return self.offset.shape

    @property
    def duration(self) -> float:
        return self.t0 + self.T

    def _eval(self, t: np.ndarray) -> Triple:
        tau = np.clip(t - self.t0, 0.0, self.T)  # time into the sinusoid, s
        active = _col((t >= self.t0) & (t - self.t0 < self.T), self.offset.ndim)
        arg = self.omega * _col(tau, self.offset.ndim) + self.phase
        A, w = self.amplitude, self.omega
        Y = self.offset + A * np.sin(arg)
        Yd = np.where(active, A * w * np.cos(arg), 0.0)
        Ydd = np.where(active, -A * (w * w) * np.sin(arg), 0.0)  # not w**2: a float power raises OverflowError
        return Y, Yd, Ydd


def quarter_sine(x0: Any = 1.0, x1: Any = 7.0, T: float = 3.0, t0: float = 0.0) -> Sinusoid:
    """Sec. 4.3 arm profile ``x0 + (x1 - x0) sin(pi (t - t0) / (2 T))`` on [t0, t0 + T], then held at x1.

    Starts at x0 with velocity (x1 - x0) pi/(2T) (a velocity step from rest: pi m/s for the default 1 -> 7 m in
    3 s) and reaches x1 at t0 + T with zero velocity but acceleration -(x1 - x0)(pi/(2T))^2 (a step to 0 at the
    hold). The thesis writes x(t) = A sin(omega t), which starts at x = 0, not at the stowed x = 1; this is that
    quarter period shifted to start at x0 (A = x1 - x0, omega = pi/(2T)).
    """
    x0a, x1a = np.asarray(x0, dtype=float), np.asarray(x1, dtype=float)
    T = _seconds(T, "quarter_sine.T", positive=True)
    return Sinusoid(offset=x0a, amplitude=x1a - x0a, omega=math.pi / (2.0 * T), phase=0.0, t0=t0, T=T)


def half_cosine(x0: Any = 1.0, x1: Any = 7.0, T: float = 3.0, t0: float = 0.0) -> Sinusoid:
    """Sec. 4.3 arm profile ``x0 + (x1 - x0)/2 (1 - cos(pi (t - t0) / T))`` on [t0, t0 + T], then held at x1.

    Zero velocity at both ends (C1); the acceleration +-(x1 - x0)/2 (pi/T)^2 steps at the ends. Like
    :func:`quarter_sine`, a sinusoid shifted so that it starts at the stowed x0: the thesis's literal
    x(t) = A sin(omega t) starts at 0.
    """
    x0a, x1a = np.asarray(x0, dtype=float), np.asarray(x1, dtype=float)
    T = _seconds(T, "half_cosine.T", positive=True)
    d = x1a - x0a
    # -d/2 cos(w t) = -d/2 sin(w t + pi/2)
    return Sinusoid(offset=x0a + d / 2.0, amplitude=-d / 2.0, omega=math.pi / T, phase=math.pi / 2.0, t0=t0, T=T)


INTERPOLATIONS = ("minjerk", "cubic", "linear")


@dataclasses.dataclass(frozen=True, eq=False)
class Keyframes(Reference):
    """Piecewise reference through ``values[i]`` (m) at ``times[i]`` (s); constant before the first, after the last.

    ``times``: (K,) strictly increasing, K >= 2; ``values``: (K, *shape). ``interpolation``:

    - ``"minjerk"``: a :class:`MinimumJerk` segment between consecutive keyframes (at rest at every keyframe; C2);
    - ``"cubic"``: one C2 cubic spline through all keyframes (``scipy.interpolate.CubicSpline`` with clamped, i.e.
      zero, end velocities; its end accelerations are generally nonzero, so Ydd steps at the first/last keyframe);
    - ``"linear"``: piecewise linear (velocity steps at each keyframe, right-continuous; Ydd reported 0).
    """

    times: Any
    values: Any
    interpolation: str = "minjerk"
    _spline: Any = dataclasses.field(default=None, init=False, repr=False)

    def __post_init__(self) -> None:
        t = _array(self.times, "Keyframes.times")
        v = _array(self.values, "Keyframes.values")
        if t.ndim != 1 or len(t) < 2:
            raise StructureError(f"Keyframes.times: expected a list of at least 2 times, got shape {t.shape}")
        if np.any(np.diff(t) <= 0):
            raise StructureError(f"Keyframes.times: must be strictly increasing, got {t.tolist()}")
        if v.ndim < 1 or v.shape[0] != len(t):
            raise StructureError(f"Keyframes.values: expected {len(t)} keyframe values (one per time), "
                                 f"got shape {v.shape}")
        if self.interpolation not in INTERPOLATIONS:
            raise StructureError(f"Keyframes.interpolation: must be one of {', '.join(INTERPOLATIONS)}, "
                                 f"got {self.interpolation!r}")
        object.__setattr__(self, "times", t)
        object.__setattr__(self, "values", v)
        if self.interpolation == "cubic":
            object.__setattr__(self, "_spline", CubicSpline(t, v, axis=0, bc_type="clamped"))

    @property
    def shape(self) -> tuple[int, ...]:
        return self.values.shape[1:]

    @property
    def duration(self) -> float:
        return float(self.times[-1])

    def _eval(self, t: np.ndarray) -> Triple:
        tk, v = self.times, self.values
        k = v.ndim - 1
        if self.interpolation == "cubic":
            tc = np.clip(t, tk[0], tk[-1])
            inside = _col((t >= tk[0]) & (t <= tk[-1]), k)
            sp = self._spline
            return sp(tc), np.where(inside, sp(tc, 1), 0.0), np.where(inside, sp(tc, 2), 0.0)
        i = np.clip(np.searchsorted(tk, t, side="right") - 1, 0, len(tk) - 2)
        dt = tk[i + 1] - tk[i]
        u = np.clip((t - tk[i]) / dt, 0.0, 1.0)
        start, delta = v[i], v[i + 1] - v[i]
        if self.interpolation == "minjerk":
            s, sd, sdd = _minjerk_profile(u, dt)
        else:
            s = u
            sd = np.where((t >= tk[0]) & (t < tk[-1]), 1.0 / dt, 0.0)
            sdd = np.zeros_like(u)
        return start + delta * _col(s, k), delta * _col(sd, k), delta * _col(sdd, k)


@dataclasses.dataclass(frozen=True, eq=False)
class WithHold(Reference):
    """``ref`` up to ``ref.duration``, then its final value with zero rate for ``hold`` more seconds.

    The thesis's "2-second buffer ... to ensure that the desired shape has been reached" (Sec. 4.3):
    ``duration = ref.duration + hold`` tells a simulation how long to run. ``ref.duration`` must be finite.
    """

    ref: Reference
    hold: float

    def __post_init__(self) -> None:
        if not isinstance(self.ref, Reference):
            raise StructureError(f"WithHold.ref: must be a Reference, got {type(self.ref).__name__}")
        if not math.isfinite(self.ref.duration):
            raise StructureError("WithHold.ref: needs a reference of finite duration (give the sinusoid a duration)")
        object.__setattr__(self, "hold", _seconds(self.hold, "WithHold.hold"))

    @property
    def shape(self) -> tuple[int, ...]:
        return self.ref.shape

    @property
    def duration(self) -> float:
        return self.ref.duration + self.hold

    def _eval(self, t: np.ndarray) -> Triple:
        end = self.ref.duration
        after = t > end
        Y, Yd, Ydd = self.ref._eval(np.where(after, end, t))
        mask = _col(after, len(self.shape))
        return Y, np.where(mask, 0.0, Yd), np.where(mask, 0.0, Ydd)


@dataclasses.dataclass(frozen=True, eq=False)
class Affine(Reference):
    """``scale * ref + offset`` (elementwise, broadcast): e.g. a unit profile scaled to metres and shifted."""

    ref: Reference
    scale: Any = 1.0
    offset: Any = 0.0

    def __post_init__(self) -> None:
        sc, off = _array(self.scale, "Affine.scale"), _array(self.offset, "Affine.offset")
        try:
            shape = np.broadcast_shapes(self.ref.shape, sc.shape, off.shape)
        except ValueError:
            raise StructureError(f"Affine: shapes {self.ref.shape}, {sc.shape}, {off.shape} do not broadcast "
                                 f"together") from None
        object.__setattr__(self, "scale", sc)
        object.__setattr__(self, "offset", off)
        object.__setattr__(self, "_shape", shape)

    @property
    def shape(self) -> tuple[int, ...]:
        return self._shape  # type: ignore[attr-defined]

    @property
    def duration(self) -> float:
        return self.ref.duration

    def _eval(self, t: np.ndarray) -> Triple:
        pad = (1,) * (len(self.shape) - len(self.ref.shape))  # align ref's axes with the trailing ones
        Y, Yd, Ydd = (a.reshape(t.shape + pad + self.ref.shape) for a in self.ref._eval(t))
        full = t.shape + self.shape
        return (np.broadcast_to(self.scale * Y + self.offset, full).copy(),
                np.broadcast_to(self.scale * Yd, full).copy(), np.broadcast_to(self.scale * Ydd, full).copy())


@dataclasses.dataclass(frozen=True, eq=False)
class Projected(Reference):
    """``L Y R`` of a (3, n) node reference: the node coordinates of interest of Eq. 3.3 (and their rates).

    ``L``: (j, 3) axes of interest; ``R``: (n, h) nodes of interest; the result has shape (j, h).
    """

    ref: Reference
    L: Any
    R: Any

    def __post_init__(self) -> None:
        L, R = _array(self.L, "Projected.L"), _array(self.R, "Projected.R")
        if len(self.ref.shape) != 2 or L.ndim != 2 or R.ndim != 2 or L.shape[1] != self.ref.shape[0] \
                or R.shape[0] != self.ref.shape[1]:
            raise StructureError(f"Projected: L {L.shape} @ Y {self.ref.shape} @ R {R.shape} do not multiply")
        object.__setattr__(self, "L", L)
        object.__setattr__(self, "R", R)

    @property
    def shape(self) -> tuple[int, ...]:
        return (self.L.shape[0], self.R.shape[1])

    @property
    def duration(self) -> float:
        return self.ref.duration

    def _eval(self, t: np.ndarray) -> Triple:
        return tuple(self.L @ a @ self.R for a in self.ref._eval(t))  # type: ignore[return-value]


# ============================================================================================== parser
#: Keys each ``"trajectory"`` type accepts (besides ``"type"`` and ``"hold"``).
TRAJECTORY_TYPES: dict[str, tuple[str, ...]] = {
    "hold": (),
    "ramp": ("duration", "start_time"),
    "minjerk": ("duration", "start_time"),
    "sine": ("amplitude", "omega", "frequency", "phase", "offset", "start_time", "duration"),
    "keyframes": ("times", "values", "interpolation"),
    "quarter-sine": ("duration", "start_time"),
    "half-cosine": ("duration", "start_time"),
}


def _coords(value: Any, shape: tuple[int, ...], field: str) -> np.ndarray:
    """A number or array broadcastable to ``shape`` (m), returned at ``shape``."""
    if isinstance(value, bool):
        raise StructureError(f"{field}: must be a number or an array of numbers, got {value!r}")
    a = _array(value, field)
    try:
        return np.broadcast_to(a, shape).copy()
    except ValueError:
        raise StructureError(f"{field}: expected a number or shape {list(shape)}, got shape {list(a.shape)}") from None


def reference_from_dict(d: Mapping[str, Any], start: np.ndarray, target: np.ndarray | None, field: str) -> Reference:
    """The :class:`Reference` described by a scenario's ``"trajectory"`` object.

    ``start``: the objective's initial coordinates ``L N0 R`` (m), which ramps and profiles start from and which
    fixes the reference's shape; ``target``: the objective's target ``Ybar`` of the same shape (m), or None if the
    objective has none. ``field`` (e.g. ``"control.objectives[0].trajectory"``) prefixes every error message.

    Types (``hold`` seconds may be added to any, see :class:`WithHold`):
    ``{"type": "hold"}`` the target from t = 0; ``{"type": "ramp"|"minjerk", "duration": T, "start_time": t0}``
    start -> target; ``{"type": "sine", "amplitude": A, "omega": w | "frequency": f, "phase": p, "offset": c,
    "start_time": t0, "duration": T}`` (offset defaults to start, duration to forever);
    ``{"type": "keyframes", "times": [...], "values": [...], "interpolation": "minjerk"|"cubic"|"linear"}``;
    ``{"type": "quarter-sine"|"half-cosine", "duration": T, "start_time": t0}`` start -> target.
    Raises :class:`StructureError` (one line naming the field) on any mistake.
    """
    if not isinstance(d, Mapping):
        raise StructureError(f"{field}: must be an object with a \"type\", got {d!r}")
    start = _array(start, f"{field} (start)")
    shape = start.shape
    kind = d.get("type")
    if kind not in TRAJECTORY_TYPES:
        what = "missing" if kind is None else f"unknown type {kind!r}"
        raise StructureError(f"{field}.type: {what} (known: {', '.join(TRAJECTORY_TYPES)})")
    allowed = ("type",) + TRAJECTORY_TYPES[kind] + ("hold",)
    for key in d:
        if key not in allowed:
            raise StructureError(f"{field}.{key}: unknown key for type {kind!r} (known: {', '.join(allowed)})")

    def need_target() -> np.ndarray:
        if target is None:
            raise StructureError(f"{field}.type: {kind!r} needs the objective's target")
        tgt = _array(target, f"{field} (target)")
        if tgt.shape != shape:
            raise StructureError(f"{field}: target shape {list(tgt.shape)} differs from the start's {list(shape)}")
        return tgt

    def seconds(key: str, default: float | None = None, *, positive: bool = False) -> float:
        if key not in d:
            if default is None:
                raise StructureError(f"{field}.{key}: required for type {kind!r}")
            return default
        return _seconds(d[key], f"{field}.{key}", positive=positive)

    def number(key: str, default: float | None = None) -> float:
        if key not in d:
            if default is None:
                raise StructureError(f"{field}.{key}: required for type {kind!r}")
            return default
        v = d[key]
        if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)) or not math.isfinite(v):
            raise StructureError(f"{field}.{key}: must be a number, got {v!r}")
        return float(v)

    ref: Reference
    if kind == "hold":
        ref = Hold(need_target())
    elif kind in ("ramp", "minjerk"):
        cls = Ramp if kind == "ramp" else MinimumJerk
        ref = cls(start, need_target(), t0=seconds("start_time", 0.0), T=seconds("duration", positive=True))
        _check_rates(f"{field}.duration", np.abs(ref.end - ref.start).max(initial=0.0), 1.0 / ref.T)
    elif kind in ("quarter-sine", "half-cosine"):
        make = quarter_sine if kind == "quarter-sine" else half_cosine
        T = seconds("duration", positive=True)
        _check_rates(f"{field}.duration", np.abs(need_target() - np.asarray(start, float)).max(initial=0.0), 1.0 / T)
        ref = make(start, need_target(), T=T, t0=seconds("start_time", 0.0))
    elif kind == "sine":
        if "amplitude" not in d:
            raise StructureError(f"{field}.amplitude: required for type 'sine'")
        amp = _coords(d["amplitude"], shape, f"{field}.amplitude")
        if ("omega" in d) == ("frequency" in d):
            raise StructureError(f"{field}: type 'sine' needs exactly one of omega (rad/s) or frequency (Hz)")
        key = "omega" if "omega" in d else "frequency"
        w = number(key)
        if w <= 0:
            raise StructureError(f"{field}.{key}: must be a positive number, got {d[key]!r}")
        omega = w if key == "omega" else 2.0 * math.pi * w
        _check_rates(f"{field}.{key}", np.abs(amp).max(initial=0.0), omega)
        offset = _coords(d["offset"], shape, f"{field}.offset") if "offset" in d else start
        phase = _coords(d.get("phase", 0.0), shape, f"{field}.phase")
        T = seconds("duration", math.inf, positive=True) if "duration" in d else math.inf
        ref = Sinusoid(offset, amp, omega, phase=phase, t0=seconds("start_time", 0.0), T=T)
    else:  # keyframes
        for key in ("times", "values"):
            if key not in d:
                raise StructureError(f"{field}.{key}: required for type 'keyframes'")
        times = d["times"]
        if not isinstance(times, (list, tuple, np.ndarray)) or len(times) < 2:
            raise StructureError(f"{field}.times: must be a list of at least 2 times (s), got {times!r}")
        tk = [_seconds(x, f"{field}.times[{i}]") for i, x in enumerate(times)]
        if any(b <= a for a, b in zip(tk, tk[1:])):
            raise StructureError(f"{field}.times: must be strictly increasing, got {list(times)!r}")
        values = d["values"]
        if not isinstance(values, (list, tuple, np.ndarray)) or len(values) != len(tk):
            n_got = len(values) if isinstance(values, (list, tuple, np.ndarray)) else values
            raise StructureError(f"{field}.values: expected {len(tk)} values (one per time), got {n_got!r}")
        vk = np.stack([_coords(v, shape, f"{field}.values[{i}]") for i, v in enumerate(values)])
        _check_rates(f"{field}.times", np.abs(np.diff(vk, axis=0)).max(initial=0.0), 1.0 / np.diff(tk).min())
        interp = d.get("interpolation", "minjerk")
        if interp not in INTERPOLATIONS:
            raise StructureError(f"{field}.interpolation: must be one of {', '.join(INTERPOLATIONS)}, "
                                 f"got {interp!r}")
        ref = Keyframes(np.array(tk), vk, interpolation=interp)
    if "hold" in d:
        h = _seconds(d["hold"], f"{field}.hold")
        if not math.isfinite(ref.duration):
            raise StructureError(f"{field}.hold: needs a finite duration (give the sine a \"duration\")")
        ref = WithHold(ref, h)
    return ref


# ============================================================================================== deployment
@dataclasses.dataclass(frozen=True, eq=False)
class DeploymentModel:
    """Kinematic deployment of a ``tkd1`` or ``t2d1-arm`` structure by its common D-bar angle theta (rad).

    ``N(theta) = C + ell_D (cos(theta) H + sin(theta) R)`` (:class:`structures.presets.DeploymentBasis`): the
    D-bar half-span is ``ell_D cos theta`` and its middle radius ``ell_D sin theta``, so every D-bar bar keeps the
    length ell_D; radial T-bar bars move with their centre node, stay perpendicular to the x axis and keep their
    length; node 0 (the arm's pinned n1) stays at the origin and the arm's pinned base n27-n29 stays put. The
    end node's x is ``dbars * 2 ell_D cos theta``.

    Build with ``DeploymentModel(structure)``; raises :class:`StructureError` for any other structure.
    """

    structure: Structure
    basis: presets.DeploymentBasis = dataclasses.field(init=False, repr=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "basis", presets.deployment_basis(self.structure))

    # ---------------------------------------------------------------------------------------- properties
    @property
    def end_node(self) -> int:
        """Index of the end effector (the last axial node; 22 = thesis n23 for the arm)."""
        return self.basis.end_node

    @property
    def theta0(self) -> float:
        """The D-bar angle of :attr:`structure`, rad."""
        return self.basis.theta

    @property
    def span_max(self) -> float:
        """End-node x at theta = 0 (fully extended, D-bars flat), m: ``dbars * 2 ell_D``."""
        return self.basis.dbars * 2.0 * self.basis.ell_D

    @property
    def middles(self) -> tuple[tuple[int, ...], ...]:
        """Per D-bar, its middle node indices (the first of each is at 90 deg: y = 0, z > 0 in 3D)."""
        return self.basis.middles

    # ---------------------------------------------------------------------------------------- kinematics
    def nodes(self, theta: float) -> np.ndarray:
        """(3, n) node matrix at D-bar angle ``theta`` (rad), m."""
        b = self.basis
        return b.C + b.ell_D * (math.cos(theta) * b.H + math.sin(theta) * b.R)

    def derivatives(self, theta: float) -> tuple[np.ndarray, np.ndarray]:
        """(dN/dtheta, d2N/dtheta2), each (3, n), m/rad and m/rad^2 (analytic)."""
        b = self.basis
        c, s = math.cos(theta), math.sin(theta)
        return b.ell_D * (-s * b.H + c * b.R), -b.ell_D * (c * b.H + s * b.R)

    def end_x(self, theta: float) -> float:
        """End-node x at ``theta``, m: ``dbars * 2 ell_D cos theta``."""
        return self.span_max * math.cos(theta)

    def theta_from_end_x(self, x: float) -> float:
        """The D-bar angle (rad, in [0, pi/2]) that puts the end node at ``x`` (m, in [0, :attr:`span_max`])."""
        x = float(x)
        if not (math.isfinite(x) and 0.0 <= x <= self.span_max):
            raise StructureError(f"end_x: must be in [0, {self.span_max:g}] m (the D-bars' reach), got {x:g}")
        return math.acos(x / self.span_max)

    def reference(self, end_x: Reference) -> "NodeReference":
        """All nodes' reference N(t), Nd(t), Ndd(t) (3, n) following the end node's x(t) (a scalar reference)."""
        return NodeReference(self, end_x)


@dataclasses.dataclass(frozen=True, eq=False)
class NodeReference(Reference):
    """The (3, n) node reference of a :class:`DeploymentModel` driven by the end node's x(t).

    theta = arccos(x / x_max) with x_max = dbars * 2 ell_D, so (from x = x_max cos theta)
    theta' = -x' / (x_max sin theta) and theta'' = -(x'' / x_max + cos theta theta'^2) / sin theta;
    Nd = N_theta theta' and Ndd = N_thetatheta theta'^2 + N_theta theta''. x must stay in [0, x_max)
    (theta = 0, the flat D-bar, is a singularity of the map). Use :class:`Projected` for ``L N R``.
    """

    model: DeploymentModel
    end_x: Reference

    def __post_init__(self) -> None:
        if not isinstance(self.end_x, Reference) or math.prod(self.end_x.shape) != 1:
            raise StructureError("NodeReference.end_x: must be a scalar Reference (the end node's x, m)")

    @property
    def shape(self) -> tuple[int, ...]:
        return self.model.structure.N.shape

    @property
    def duration(self) -> float:
        return self.end_x.duration

    def thetas(self, ts: Any) -> Triple:
        """theta (rad), theta' (rad/s), theta'' (rad/s^2) at times ``ts``, each (len(ts),)."""
        x, xd, xdd = (a.reshape(-1) for a in self.end_x.sample(ts))
        xm = self.model.span_max
        bad = ~((x >= 0.0) & (x < xm))
        if np.any(bad):
            raise StructureError(f"end_x: the end node's x must stay in [0, {xm:g}) m, got {x[bad][0]:g}")
        th = np.arccos(x / xm)
        c, s = np.cos(th), np.sin(th)
        thd = -xd / (xm * s)
        thdd = -(xdd / xm + c * thd**2) / s
        return th, thd, thdd

    def _eval(self, t: np.ndarray) -> Triple:
        th, thd, thdd = self.thetas(t)
        b = self.model.basis
        c, s = np.cos(th)[:, None, None], np.sin(th)[:, None, None]
        N = b.C + b.ell_D * (c * b.H + s * b.R)
        dN = b.ell_D * (-s * b.H + c * b.R)
        d2N = -b.ell_D * (c * b.H + s * b.R)
        thd, thdd = thd[:, None, None], thdd[:, None, None]
        return N, dN * thd, d2N * thd**2 + dN * thdd


def arm_deployment_reference(structure: Structure, profile: str = "half-cosine", x0: float | None = None,
                             x1: float = 7.0, T: float = 3.0, hold: float = 2.0) -> NodeReference:
    """Sec. 4.3: the end node goes from x0 to x1 (m) in T s along ``profile``, then holds ``hold`` s.

    ``profile``: ``"half-cosine"`` (zero velocity at both ends, the default) or ``"quarter-sine"`` (the thesis's
    sinusoid, starting with a velocity step). ``x0`` defaults to the stowed end x (1 m for the ``t2d1-arm``; for a
    ``tkd1`` structure its own end-node x). Returns the (3, n) :class:`NodeReference` of all nodes, with
    duration T + hold (5 s by default, as in the thesis).
    """
    model = DeploymentModel(structure)
    if x0 is None:
        if structure.meta.get("preset") == "t2d1-arm":
            x0 = float(presets.t2d1_arm_geometry(0.0)[0, model.end_node])
        else:
            x0 = float(structure.N[0, model.end_node])
    makers = {"half-cosine": half_cosine, "quarter-sine": quarter_sine}
    if profile not in makers:
        raise StructureError(f"profile: must be one of {', '.join(makers)}, got {profile!r}")
    for name, v in (("x0", x0), ("x1", x1)):
        if not (isinstance(v, (int, float)) and 0.0 <= float(v) < model.span_max):
            raise StructureError(f"{name}: must be in [0, {model.span_max:g}) m (the D-bars' reach), got {v!r}")
    ref = WithHold(makers[profile](float(x0), float(x1), T=T), hold)
    return model.reference(ref)
