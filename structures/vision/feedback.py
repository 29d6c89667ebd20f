"""The closed loop on the camera's estimate (Sec. 5.2.1): the controller sees what the stereo camera tracks.

The thesis's experiment closes its shape controller on the node positions a stereo camera above the triplex
measures. This module is that loop's schedule, between the simulator's true state and the controller:

* frames: frame k is exposed at t_k = k / rate_hz of the TRUE state (cubic Hermite between the two RK4 steps
  around t_k, exact at the steps), seen by the rig (:class:`CameraSettings`' ``rig``) either as rendered
  images with their marker detections (``images`` true: :func:`structures.vision.images.render_stereo` +
  :func:`structures.vision.detection.detect_markers`) or, fast, as the true projections plus Gaussian pixel
  noise of ``noise_px`` (``images`` false: no occlusion, no blur);
* latency: frame k's detections reach the estimator (:class:`structures.vision.tracking.Tracker`) at
  t_k + latency_s, not before — frames are fed in order as they become available;
* the controller: at ``control_hz`` (None: every step) it solves Eq. 3.28 (the force densities meeting
  Eq. 3.27's objectives at least norm, gamma >= 0) at Tracker.predict(t_now) of the latest estimate fed
  (before the first: the known start, held) in place of the state; between its updates its gamma (or, with
  actuation "rest_length", its rest lengths, Eq. A.2) is held — the zero-order hold the thesis's per-step
  controller already applies over one step.

Sec. 5.2.1: "a stereo camera will be mounted above the structure ... computer vision will be used to track
the (x, y) position of nodes ... Z-position data will be obtained by comparing images taken by the
different lenses"; its error along z is the depth law sigma_z = z^2 sqrt(2) sigma_px / (f b)
(:func:`structures.vision.cameras.depth_sigma`).

:class:`CameraObserver` is that schedule as an object :class:`structures.simulate.LiveRun` calls once per step
(``observe``) and asks whether the controller acts (``control_due``); it keeps the per-frame record
(:meth:`CameraObserver.frame_arrays`). :func:`camera_summary` is the run's ``"camera"`` block of
summary.json. The estimator triangulates with the calibration's rig (``calibration``: a
``tensegrity-calibration/1`` file) or, without one, with the true rig (a perfect calibration).

Units SI (m, s, px); nodes 0-based in code and files. No printing, no GUI.
"""

from __future__ import annotations

import collections
import dataclasses
import math
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from .. import limits
from ..model import Structure, StructureError
from .cameras import (DEFAULT_BASELINE, DEFAULT_FOCAL_PX, DEFAULT_HEIGHT, DEFAULT_WIDTH, Intrinsics, StereoRig,
                      rig_above, rig_for)

if TYPE_CHECKING:
    from ..simulate import Trajectory
    from .tracking import TrackerSettings

__all__ = ["CameraSettings", "RigSettings", "camera_from_dict", "camera_settings_from_summary", "CAMERA_FIELDS",
           "RIG_FIELDS", "CameraObserver", "camera_summary", "check_camera_run", "hermite", "CAMERA_ARRAYS",
           "FRAME_ARRAYS", "MAX_RATE_HZ", "MAX_LATENCY_S", "stays_planar", "manoeuvre"]

CAMERA_FIELDS = ("rate_hz", "latency_s", "control_hz", "noise_px", "images", "rig", "calibration", "style", "seed",
                 "process_noise", "gate_px")
RIG_FIELDS = ("height", "baseline", "focal_px", "width", "height_px", "target")
#: the camera's frame rate may be at most this, Hz (a lab's high-speed stereo camera)
MAX_RATE_HZ = 1000.0
#: exposure-to-estimate latency at most this, s
MAX_LATENCY_S = 1.0
#: the controller's own rate at most this, Hz (a rate above 1/dt means every step)
MAX_CONTROL_HZ = 100_000.0
#: Gaussian pixel noise of the fast measurement model at most this, px
MAX_NOISE_PX = 50.0
#: image sides of a simulated camera, px (two images are rendered per frame)
IMAGE_SIDE_RANGE = (64, 4096)
#: per stored sample (LiveRun's lists, trajectory.npz): what the controller saw (N_estimate (T, 3, n) m,
#: Nd_estimate (T, 3, n) m/s) and which markers the estimate in use had matched in both images (seen (T, n))
CAMERA_ARRAYS = ("N_estimate", "Nd_estimate", "seen")
#: per frame fed to the estimator: its exposure time (s), the markers matched (F, n), the last stored sample
#: at or before its exposure, the largest node error of the filtered estimate at its exposure (m)
FRAME_ARRAYS = ("frame_times", "frame_seen", "frame_sample", "frame_error")
#: the estimator's measurement sigma at least this, px (TrackerSettings needs a positive one)
MIN_SIGMA_PX = 1e-6
#: two times closer than this fraction of the step are the same instant (frame k / rate_hz on the step grid)
_SAME_TIME = 1e-9


def _in_range(value: Any, field: str, lo: float, hi: float, lo_open: bool = True, unit: str = "") -> float:
    """``value`` as a float in (lo, hi] (``lo_open``) or [lo, hi]; a one-line StructureError naming ``field``
    and the figure otherwise ("camera.rate_hz: must be > 0 and <= 1000, got -3")."""
    number = isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, (bool, np.bool_))
    x = float(value) if number else math.nan
    ok = math.isfinite(x) and (x > lo if lo_open else x >= lo) and x <= hi
    if not ok:
        got = repr(value) if not number else f"{x:g}"
        raise StructureError(f"{field}: must be {'>' if lo_open else '>='} {lo:g} and <= {hi:g}{unit}, got {got}")
    return x


def _whole(value: Any, field: str, lo: int, hi: int) -> int:
    """``value`` as an int in [lo, hi] (2 and 2.0 are whole numbers, True is not)."""
    ok = isinstance(value, (int, np.integer)) and not isinstance(value, (bool, np.bool_)) or \
        isinstance(value, float) and value.is_integer()
    if not ok or not lo <= int(value) <= hi:
        raise StructureError(f"{field}: must be a whole number in {lo}..{hi}, got {value!r}")
    return int(value)


@dataclasses.dataclass(frozen=True)
class RigSettings:
    """The simulated stereo rig (Fig. 5.2: two cameras side by side looking straight down on the structure).

    height: the cameras' height above the target, m (None: :func:`~structures.vision.cameras.rig_for` frames
    the structure); baseline m; focal_px px; width, height_px: the image size, px; target: (3,) m the point
    straight below the rig's centre (None: the centre of the top of the structure's bounding box) — a rig
    placed to see a whole manoeuvre, not only the start."""

    height: float | None = None
    baseline: float = DEFAULT_BASELINE
    focal_px: float = DEFAULT_FOCAL_PX
    width: int = DEFAULT_WIDTH
    height_px: int = DEFAULT_HEIGHT
    target: tuple[float, float, float] | None = None

    def __post_init__(self) -> None:
        if self.target is not None:
            t = self.target
            if not (isinstance(t, (list, tuple, np.ndarray)) and len(t) == 3):
                raise StructureError(f"camera.rig.target: expected [x, y, z] in m, got {t!r}")
            object.__setattr__(self, "target", tuple(_in_range(v, f"camera.rig.target[{i}]", -1e4, 1e4, False, " m")
                                                     for i, v in enumerate(t)))
            if self.height is None:
                raise StructureError("camera.rig.target: give the rig's height above it too (camera.rig.height)")
        if self.height is not None:
            object.__setattr__(self, "height", _in_range(self.height, "camera.rig.height", 0.0, 100.0, unit=" m"))
        object.__setattr__(self, "baseline", _in_range(self.baseline, "camera.rig.baseline", 0.0, 10.0, unit=" m"))
        object.__setattr__(self, "focal_px", _in_range(self.focal_px, "camera.rig.focal_px", 0.0, 1e5, unit=" px"))
        for name in ("width", "height_px"):
            object.__setattr__(self, name, _whole(getattr(self, name), f"camera.rig.{name}", *IMAGE_SIDE_RANGE))

    def rig(self, N: np.ndarray) -> StereoRig:
        """The rig over nodes N (3, n) m: centred above their bounding box, ``height`` above its top (or
        framed by :func:`rig_for`)."""
        intr = Intrinsics.ideal(self.width, self.height_px, self.focal_px)
        if self.height is None:
            return rig_for(N, self.baseline, intr)
        lo, hi = N.min(axis=1), N.max(axis=1)
        target = np.array([(lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, hi[2]]) if self.target is None else \
            np.array(self.target)
        return rig_above(target, self.height, self.baseline, intr)

    def to_dict(self) -> dict[str, Any]:
        return {"height": self.height, "baseline": self.baseline, "focal_px": self.focal_px, "width": self.width,
                "height_px": self.height_px, "target": None if self.target is None else list(self.target)}


@dataclasses.dataclass(frozen=True)
class CameraSettings:
    """The scenario's ``"camera"`` section: camera feedback (the controller sees the stereo estimate).

    Attributes:
        rate_hz: frame rate, Hz, in (0, 1000]. latency_s: exposure to estimate, s, in [0, 1].
        control_hz: the controller's rate, Hz (None: every step; gamma held between updates).
        noise_px: pixel noise, px: the fast model's Gaussian sigma on each coordinate (images false), and
            the estimator's measurement sigma.
        images: True: render both images and detect the markers (occlusion, blur, exposure of ``style``);
            False: true projections plus Gaussian noise (fast).
        rig: the simulated rig (:class:`RigSettings`; None: the defaults, framed on the structure).
        calibration: a ``tensegrity-calibration/1`` file as written in the scenario (None: the estimator
            uses the true rig); ``calibration_file`` is where it resolved to (not written back).
        style: :class:`structures.vision.images.MarkerStyle` fields (marker radius, noise, blur ...).
        seed: the pixel noise's random seed (a run is reproducible).
        process_noise: the estimator's white-noise acceleration density q, m^2/s^3
            (:class:`~structures.vision.tracking.TrackerSettings`); the loop's default 0.01 suits a shape
            controller's slow manoeuvres (measured on the triplex: q = 1 lets 0.5 px of noise through to the
            velocities, 0.46 m/s RMS, and the loop is lost; 0.01: 7 mm/s).
        gate_px: a detection farther than this from a marker's predicted pixel is not that marker, px.
    """

    rate_hz: float = 60.0
    latency_s: float = 0.02
    control_hz: float | None = None
    noise_px: float = 0.5
    images: bool = True
    rig: RigSettings | None = None
    calibration: str | None = None
    style: dict[str, Any] = dataclasses.field(default_factory=dict)
    seed: int = 0
    process_noise: float = 0.01
    gate_px: float = 12.0
    calibration_file: Path | None = dataclasses.field(default=None, compare=False, repr=False)

    def __post_init__(self) -> None:
        set_ = lambda k, v: object.__setattr__(self, k, v)  # noqa: E731 (frozen)
        set_("rate_hz", _in_range(self.rate_hz, "camera.rate_hz", 0.0, MAX_RATE_HZ, unit=" Hz"))
        set_("latency_s", _in_range(self.latency_s, "camera.latency_s", 0.0, MAX_LATENCY_S, False, " s"))
        if self.control_hz is not None:
            set_("control_hz", _in_range(self.control_hz, "camera.control_hz", 0.0, MAX_CONTROL_HZ, unit=" Hz"))
        set_("noise_px", _in_range(self.noise_px, "camera.noise_px", 0.0, MAX_NOISE_PX, False, " px"))
        if not isinstance(self.images, (bool, np.bool_)):
            raise StructureError(f"camera.images: expected true or false, got {self.images!r}")
        set_("images", bool(self.images))
        if self.rig is not None and not isinstance(self.rig, RigSettings):
            raise StructureError(f"camera.rig: expected RigSettings or null, got {type(self.rig).__name__}")
        if self.calibration is not None and not (isinstance(self.calibration, str) and self.calibration):
            raise StructureError(f"camera.calibration: expected a file path or null, got {self.calibration!r}")
        if not isinstance(self.style, dict):
            raise StructureError(f"camera.style: expected an object of marker style fields, got {self.style!r}")
        set_("style", dict(self.style))
        if self.style:
            _marker_style(self.style)  # its fields checked now, not at the first frame
        set_("seed", _whole(self.seed, "camera.seed", 0, 2**32 - 1))
        set_("process_noise", _in_range(self.process_noise, "camera.process_noise", 0.0, 1e6, unit=" m^2/s^3"))
        set_("gate_px", _in_range(self.gate_px, "camera.gate_px", 0.0, 1000.0, unit=" px"))

    def rig_for(self, N: np.ndarray) -> StereoRig:
        """The true rig over the structure at N (3, n) m."""
        return (self.rig or RigSettings()).rig(N)

    def to_dict(self) -> dict[str, Any]:
        """The settings as a scenario's ``"camera"`` section (every field written)."""
        return {"rate_hz": self.rate_hz, "latency_s": self.latency_s, "control_hz": self.control_hz,
                "noise_px": self.noise_px, "images": self.images,
                "rig": None if self.rig is None else self.rig.to_dict(), "calibration": self.calibration,
                "style": dict(self.style), "seed": self.seed, "process_noise": self.process_noise,
                "gate_px": self.gate_px}


def _marker_style(style: dict[str, Any]) -> Any:
    """``style`` as a :class:`~structures.vision.images.MarkerStyle`; its errors name ``camera.style``."""
    from .images import MarkerStyle

    known = [f.name for f in dataclasses.fields(MarkerStyle)]
    for key in style:
        if key not in known:
            raise StructureError(f"unknown field {key!r} in camera.style (known: {', '.join(known)})")
    try:
        return MarkerStyle(**style)
    except (StructureError, ValueError, TypeError) as exc:
        text = str(exc)
        raise StructureError(f"camera.{text}" if text.startswith("style.") else f"camera.style: {text}") from None


def camera_from_dict(d: Any, where: str = "camera", base_dir: str | Path | None = None,
                     files_allowed: bool = True, read_calibration: bool = True) -> CameraSettings | None:
    """A scenario's ``"camera"`` section (absent or null: None, no camera feedback) as :class:`CameraSettings`.

    Absent fields take the defaults; ``rig`` null frames the structure. ``calibration`` is resolved relative
    to ``base_dir`` (the scenario's folder) and, with ``read_calibration``, read and checked now; with
    ``files_allowed`` False (a scenario from an untrusted client) naming a file is refused without touching
    the disk."""
    if d is None:
        return None
    if not isinstance(d, dict):
        raise StructureError(f"{where}: expected an object (or null: no camera feedback), got {type(d).__name__}")
    for key in d:
        if key not in CAMERA_FIELDS:
            raise StructureError(f"unknown field {key!r} in {where} (known: {', '.join(CAMERA_FIELDS)})")
    fields = {k: v for k, v in d.items() if v is not None and k not in ("rig", "calibration", "style")}
    if d.get("control_hz") is not None:
        fields["control_hz"] = d["control_hz"]
    if d.get("rig") is not None:
        r = d["rig"]
        if not isinstance(r, dict):
            raise StructureError(f"{where}.rig: expected an object of {', '.join(RIG_FIELDS)} (or null), got "
                                 f"{type(r).__name__}")
        for key in r:
            if key not in RIG_FIELDS:
                raise StructureError(f"unknown field {key!r} in {where}.rig (known: {', '.join(RIG_FIELDS)})")
        fields["rig"] = RigSettings(**{k: v for k, v in r.items() if v is not None or k == "height"})
    if d.get("style") is not None:
        fields["style"] = d["style"]
    if d.get("calibration") is not None:
        path = d["calibration"]
        if not isinstance(path, str) or not path:
            raise StructureError(f"{where}.calibration: expected a file path or null, got {path!r}")
        if not files_allowed:
            raise StructureError(f"{where}.calibration: a file cannot be named here (a scenario from the browser "
                                 f"may not read this machine's files); leave it null")
        fields["calibration"] = path
        fields["calibration_file"] = Path(base_dir or ".") / path
        if read_calibration:
            _load_calibration(fields["calibration_file"], f"{where}.calibration")
    return CameraSettings(**fields)


def _load_calibration(path: Path, where: str = "camera.calibration") -> Any:
    """The :class:`~structures.vision.calibration.Calibration` in ``path``; its errors name ``where``."""
    from .calibration import load_calibration

    try:
        return load_calibration(path)
    except StructureError as exc:
        raise StructureError(f"{where}: {exc}") from None


def _calibrated_rig(calibration: Any, rig: StereoRig, points: np.ndarray, gate_px: float) -> StereoRig:
    """The calibration's rig, when it can stand in for the simulated ``rig``: in the structure's world (a
    board on the floor registered it, world "board"), of the same image size, and of the same cameras: points
    (3, m) m (the manoeuvre framed) projected by both rigs within ``gate_px`` px of each other (else every
    marker would fall outside the association gate and the loop would run blind); else a StructureError."""
    if calibration.world != "board":
        raise StructureError(f"camera.calibration: its world is the {calibration.world!r} frame; the controller "
                             f"needs the estimate in the structure's world: register the rig with a board on "
                             f"the floor (world 'board')")
    size = (rig.left.intrinsics.width, rig.left.intrinsics.height)
    if tuple(calibration.image_size) != size:
        raise StructureError(f"camera.calibration: calibrated for {calibration.image_size[0]} x "
                             f"{calibration.image_size[1]} px images, the rig's are {size[0]} x {size[1]} px")
    apart = _rig_disagreement(calibration.rig, rig, points)
    if not apart <= gate_px:
        centre = ", ".join(f"{v:.3g}" for v in rig.left.center)
        raise StructureError(f"camera.calibration: not of the simulated rig (left camera at {centre} m): the "
                             f"structure's nodes project {apart:.0f} px from where its cameras see them (gate "
                             f"{gate_px:g} px); set camera.rig to the rig calibrated (calibrate --simulate's: "
                             f'{{"height": 1, "target": [0, 0, 0]}})')
    return calibration.rig


def _rig_disagreement(a: StereoRig, b: StereoRig, points: np.ndarray) -> float:
    """The largest distance between the pixels of points (3, m) m in rig a's and rig b's images (left with
    left, right with right), px; inf where a camera of either does not have a point in front of it."""
    gap = np.concatenate([np.linalg.norm(ca.project(points)[0] - cb.project(points)[0], axis=1)
                          for ca, cb in zip(a.cameras, b.cameras)])
    return float(np.inf) if np.isnan(gap).any() else float(gap.max(initial=0.0))


# ---------------------------------------------------------------------------------------------- the loop
@dataclasses.dataclass
class _Frame:
    """One exposure in flight: its time t_k (s), when the estimator may have it (s), the detections (k, 2) px
    of each image, and the true nodes (3, n) m at t_k (for the record's error only)."""

    t: float
    available: float
    left: np.ndarray
    right: np.ndarray
    truth: np.ndarray


def hermite(t: float, t0: float, N0: np.ndarray, Nd0: np.ndarray, t1: float, N1: np.ndarray,
            Nd1: np.ndarray) -> np.ndarray:
    """(3, n) positions at t in [t0, t1] by the cubic Hermite interpolant of two states (positions m,
    velocities m/s): exact at t0 and t1, O(dt^4) between (the true state between two RK4 steps)."""
    h = t1 - t0
    s = (t - t0) / h
    h00, h10, h01, h11 = 2 * s**3 - 3 * s**2 + 1, s**3 - 2 * s**2 + s, -2 * s**3 + 3 * s**2, s**3 - s**2
    return h00 * N0 + h10 * h * Nd0 + h01 * N1 + h11 * h * Nd1


class CameraObserver:
    """The stereo camera between the true state and the controller (the module docstring's schedule).

    :class:`structures.simulate.LiveRun` calls :meth:`observe` once per step with the true state, in time
    order, and :meth:`control_due` to know whether the controller acts at that step.

    Args:
        structure: what is tracked (markers at its nodes; its bars and pins for the estimator's model).
        settings: the scenario's camera section.
        N0, Nd0: (3, n) the run's start, m and m/s: the estimator starts from it (a lab knows where the
            structure stands), and the rig is framed on N0.
        dt: the run's step, s (the controller's rate is at most one update a step).
    """

    def __init__(self, structure: Structure, settings: CameraSettings, N0: np.ndarray, Nd0: np.ndarray,
                 dt: float, *, frame: np.ndarray | None = None, planar: bool = False):
        from .tracking import Tracker

        self.structure, self.settings, self.dt = structure, settings, float(dt)
        #: the true rig: framed on ``frame`` (3, m) m — the manoeuvre (:func:`manoeuvre`) — else on N0
        framed = np.asarray(N0 if frame is None else frame, float)
        self.rig = settings.rig_for(framed)
        #: whether the estimator holds the plane z = 0 (:func:`stays_planar`)
        self.planar = bool(planar)
        #: the rig the estimator triangulates with: the lab's calibration, else the true one
        self.estimator_rig = self.rig if settings.calibration_file is None else \
            _calibrated_rig(_load_calibration(settings.calibration_file), self.rig, framed, settings.gate_px)
        self.tracker = Tracker(structure, self.estimator_rig, _tracker_settings(settings, self.planar))
        self.tracker.reset(np.array(N0, float), 0.0, np.array(Nd0, float))  # a lab knows where it starts
        self.rng = np.random.default_rng(settings.seed)
        self.style = _marker_style(settings.style) if settings.images else None
        self._in_flight: collections.deque[_Frame] = collections.deque()
        self._next_frame = 0  # index k of the next exposure
        self._last: tuple[float, np.ndarray, np.ndarray] | None = None  # the previous step's true state
        self._last_control = -1  # index j of the controller's last update (t_j = j / control_hz)
        self.seen = np.zeros(structure.n, dtype=bool)  # the latest estimate's matched markers
        self.frame_times: list[float] = []
        self.frame_seen: list[np.ndarray] = []
        self.frame_error: list[float] = []

    # -- the schedule ------------------------------------------------------------------------------------
    def control_due(self, t: float) -> bool:
        """Whether the controller updates at step time t, s (every step without ``control_hz``; else at
        the first step at or after each t_j = j / control_hz). Call once per step, in time order."""
        hz = self.settings.control_hz
        if hz is None:
            return True
        j = math.floor(t * hz + _SAME_TIME)
        if j > self._last_control:
            self._last_control = j
            return True
        return False

    def observe(self, t: float, N: np.ndarray, Nd: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The state the controller sees at step time t, s, given the true state (N, N') (3, n) there:
        the frames exposed up to t are taken, those available by t fed to the estimator, and its
        prediction at t returned as (N (3, n) m, N' (3, n) m/s)."""
        self._expose_until(t, N, Nd)
        self._feed_until(t)
        self._last = (t, np.array(N, float), np.array(Nd, float))
        Nh, Ndh = self.tracker.predict(t)  # before the first frame is fed: the known start, predicted
        return np.asarray(Nh, float), np.asarray(Ndh, float)

    def _expose_until(self, t: float, N: np.ndarray, Nd: np.ndarray) -> None:
        rate, eps = self.settings.rate_hz, _SAME_TIME * self.dt
        while self._next_frame / rate <= t + eps:
            tk = self._next_frame / rate
            self._next_frame += 1
            if abs(tk - t) <= eps or self._last is None:  # on the step (or the start): the state itself
                truth = np.array(N, float)
                tk = t if self._last is None else tk
            else:
                t0, N0, Nd0 = self._last
                truth = hermite(tk, t0, N0, Nd0, t, N, Nd)
            left, right = self.measure(truth)
            self._in_flight.append(_Frame(tk, tk + self.settings.latency_s, left, right, truth))

    def _feed_until(self, t: float) -> None:
        eps = _SAME_TIME * self.dt
        while self._in_flight and self._in_flight[0].available <= t + eps:
            f = self._in_flight.popleft()
            est = self.tracker.update(f.t, f.left, f.right)
            self.seen = np.asarray(est.seen, dtype=bool).copy()
            err = np.linalg.norm(np.asarray(est.N, float) - f.truth, axis=0)
            self.frame_seen.append(self.seen)
            self.frame_error.append(float(err[~self.structure.pinned_mask].max(initial=0.0)))
            self.frame_times.append(f.t)  # last: a reader on another thread counts the frames by it

    # -- one exposure ------------------------------------------------------------------------------------
    def measure(self, N: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The marker detections (k, 2) px of each camera looking at nodes N (3, n) m: rendered images
        through the detector (``images``), or the true projections with Gaussian noise, shuffled (the
        estimator must associate them), markers outside an image or behind a camera dropped."""
        if self.settings.images:
            from .detection import detect_markers
            from .images import render_stereo

            left, right = render_stereo(self.rig, self.structure, N, self.style, self.rng)
            return detect_markers(left), detect_markers(right)
        return tuple(self._projected(cam, N) for cam in self.rig.cameras)  # type: ignore[return-value]

    def _projected(self, camera: Any, N: np.ndarray) -> np.ndarray:
        uv, depth = camera.project(N)
        if self.settings.noise_px > 0:
            uv = uv + self.rng.normal(0.0, self.settings.noise_px, uv.shape)
        keep = camera.visible(uv) & (depth > 0)
        return uv[keep][self.rng.permutation(int(keep.sum()))]

    # -- the record ---------------------------------------------------------------------------------------
    def frame_arrays(self, t: np.ndarray) -> dict[str, np.ndarray]:
        """The frames fed so far (:data:`FRAME_ARRAYS`), for the stored sample times t (T,) s."""
        n = self.structure.n
        F = len(self.frame_times)
        times = np.array(self.frame_times[:F], dtype=float)
        sample = np.clip(np.searchsorted(t, times + _SAME_TIME * self.dt, side="right") - 1, 0, max(len(t) - 1, 0))
        return {"frame_times": times, "frame_seen": np.array(self.frame_seen[:F], dtype=bool).reshape(F, n),
                "frame_sample": sample.astype(np.int64), "frame_error": np.array(self.frame_error[:F], dtype=float)}


def _tracker_settings(settings: CameraSettings, planar: bool = False) -> "TrackerSettings":
    """The estimator's settings: its defaults, with the camera's pixel noise as the measurement sigma (at
    least :data:`MIN_SIGMA_PX`: a noise-free camera is trusted all but exactly)."""
    from .tracking import TrackerSettings

    return TrackerSettings(sigma_px=max(settings.noise_px, MIN_SIGMA_PX), process_noise=settings.process_noise,
                           gate_px=settings.gate_px, planar=planar)


def stays_planar(structure: Structure, W: np.ndarray, N0: np.ndarray, Nd0: np.ndarray) -> bool:
    """Whether a run stays in the plane z = 0 whatever its controller does: a planar structure (every node at
    z = 0) starting in the plane at rest out of it (N0, Nd0 (3, n) with zero z rows) under loads W (3, n) N
    with no z component. String forces act along members lying in the plane and bar forces along bars (Eqs.
    2.37-2.41), so z'' = 0 and the plane is invariant — what a lab's planar arm on an air table does."""
    return bool(structure.planar and not np.any(np.asarray(W)[2]) and not np.any(np.asarray(N0)[2])
                and not np.any(np.asarray(Nd0)[2]))


#: how many times over a run :func:`manoeuvre` samples the position references
MANOEUVRE_SAMPLES = 51


def manoeuvre(N0: np.ndarray, reference_nodes: Any, duration: float) -> np.ndarray:
    """(3, m) m the points a framed rig must see over a run: the start N0 (3, n) and, at MANOEUVRE_SAMPLES
    times over [0, duration] s, the nodes where the position objectives send them (``reference_nodes(t)``:
    (3, n) targets, NaN where no objective sets a coordinate — ``Controller.reference_nodes``; the other
    coordinates kept at the start's). A rig framed on the start alone loses the T2D1 arm as it deploys."""
    N0 = np.asarray(N0, float)
    points = [N0]
    for t in np.linspace(0.0, max(float(duration), 0.0), MANOEUVRE_SAMPLES):
        Y = np.asarray(reference_nodes(float(t)), float)
        set_ = np.isfinite(Y)
        if set_.any():
            cols = set_.any(axis=0)
            points.append(np.where(set_, Y, N0)[:, cols])
    return np.concatenate(points, axis=1)


def check_camera_run(settings: CameraSettings, duration: float) -> int:
    """The frames a run of ``duration`` s takes; a StructureError when more than a run may hold
    (:data:`structures.limits.MAX_VIDEO_FRAMES`)."""
    frames = int(math.floor(duration * settings.rate_hz + _SAME_TIME)) + 1
    if frames > limits.MAX_VIDEO_FRAMES:
        raise StructureError(f"camera.rate_hz: {settings.rate_hz:g} Hz over {duration:g} s is {frames} frames; a "
                             f"run takes at most {limits.MAX_VIDEO_FRAMES} (lower the rate or the duration)")
    return frames


def camera_settings_from_summary(block: Any, label: str) -> CameraSettings | None:
    """The settings a run's summary.json ``"camera"`` block records (its calibration file named, not read:
    the run is done); a one-line StructureError naming ``label`` and the field when it is malformed."""
    if not isinstance(block, dict) or block.get("settings") is None:
        raise StructureError(f"{label}: camera: expected an object with the run's camera settings (the run has "
                             f"camera arrays)")
    try:
        return camera_from_dict(block["settings"], "camera.settings", read_calibration=False)
    except StructureError as exc:
        raise StructureError(f"{label}: {exc}") from None


# ---------------------------------------------------------------------------------------------- summary
def camera_summary(traj: "Trajectory") -> dict[str, Any]:
    """summary.json's ``"camera"`` block of a run with camera feedback: the settings, the frames fed, the
    estimation error of what the controller saw against the truth (over stored samples and free nodes,
    Euclidean per node: RMS and max, m; latency and prediction included), the filter's error at the
    exposures (max, m), and the markers lost (frame x node pairs not matched in both images)."""
    e, s = traj.extra, traj.structure
    free = ~s.pinned_mask
    err = np.linalg.norm(e["N_estimate"] - traj.N, axis=1)[:, free]  # (T, free nodes) m
    lost = ~e["frame_seen"]
    per_node = lost.sum(axis=0)
    settings = traj.camera
    return {
        "settings": settings.to_dict() if settings is not None else None,
        "frames": int(len(e["frame_times"])),
        "rate_hz": None if settings is None else settings.rate_hz,
        "latency_s": None if settings is None else settings.latency_s,
        "estimate_error_rms_m": float(np.sqrt(np.mean(err**2))) if err.size else 0.0,
        "estimate_error_max_m": float(err.max()) if err.size else 0.0,
        "filter_error_max_m": float(e["frame_error"].max()) if len(e["frame_error"]) else 0.0,
        "markers_lost": int(lost.sum()),
        "markers_lost_by_node": {s.labels[i]: int(per_node[i]) for i in np.flatnonzero(per_node)[:20]},
    }
