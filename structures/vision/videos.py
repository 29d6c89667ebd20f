"""A run as the stereo camera filmed it, and recorded stereo videos tracked back to node tracks.

:func:`write_camera_videos` renders a run's frames as the rig sees them (:func:`structures.vision.images.
render_stereo`, the run's ``camera`` section or the defaults) and writes LEFT and RIGHT videos with the
project's encoder (:mod:`structures.export.video`), H.264 at a near-lossless quality (crf 4, yuv420p: the grey
level, where the markers are, is kept at full resolution) so that the detections survive the compression
and Chromium plays them. Beside them it writes ``rig_true.json``: the simulated rig in the
``tensegrity-calibration/1`` format (world "board": the structure's own frame) — the ground truth a
calibration (``tensegrity calibrate``) is measured against, or used in its place in tests.

:func:`track_videos` is the other way (``tensegrity track``): a lab's two recorded videos (or those written
here) are decoded (PyAV), each frame's markers detected, associated, triangulated and filtered by the same
:class:`structures.vision.tracking.Tracker` the closed loop uses, starting from a known configuration; the node
tracks come back as a :class:`structures.simulate.Trajectory` (a run folder ``tensegrity export`` replays).

No printing; progress through callbacks.
"""

from __future__ import annotations

import dataclasses
import math
import os
import time
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from .. import limits
from ..model import Structure, StructureError
from .cameras import StereoRig
from .feedback import CameraSettings, check_camera_run, hermite, manoeuvre

if TYPE_CHECKING:
    from ..simulate import Trajectory
    from .calibration import Calibration
    from .tracking import TrackerSettings

__all__ = ["write_camera_videos", "CameraVideos", "camera_frames", "track_videos", "TrackResult",
           "CAMERA_VIDEO_OPTIONS", "RIG_FILE"]

#: libx264 near-lossless: at crf 4 the centres detected in the decoded frames are as far from the true
#: projections as those on the renders themselves (0.0387 px RMS both, a filmed triplex run; at libx264's
#: default crf 23 the tracks came out 30 % worse: 45 against 35 um RMS); "preset" fast enough for 1280 x 720
CAMERA_VIDEO_OPTIONS = {"preset": "veryfast", "crf": "4"}
#: the true rig, written beside the videos
RIG_FILE = "rig_true.json"
#: the videos' names in their folder
VIDEO_NAMES = ("left.mp4", "right.mp4")


@dataclasses.dataclass(frozen=True)
class CameraVideos:
    """What :func:`write_camera_videos` wrote: the two videos, the rig file, frames and their rate (Hz)."""

    left: Path
    right: Path
    rig_file: Path
    frames: int
    rate_hz: float


def camera_frames(traj: "Trajectory", rate_hz: float) -> tuple[np.ndarray, np.ndarray]:
    """(times (F,) s, N (F, 3, n) m): the run's true state at the frames t_k = t_0 + k / rate_hz within it,
    by the cubic Hermite interpolant between stored samples (positions and velocities; exact at samples)."""
    t = traj.t
    F = int(math.floor((t[-1] - t[0]) * rate_hz + 1e-9)) + 1
    times = t[0] + np.arange(F) / rate_hz
    times = np.minimum(times, t[-1])
    k = np.clip(np.searchsorted(t, times, side="right") - 1, 0, max(len(t) - 2, 0))
    if len(t) == 1:
        return times, np.repeat(traj.N[:1], F, axis=0)
    out = np.empty((F, 3, traj.structure.n))
    for f, (tf, i) in enumerate(zip(times, k)):
        out[f] = hermite(tf, t[i], traj.N[i], traj.Nd[i], t[i + 1], traj.N[i + 1], traj.Nd[i + 1])
    return times, out


def _rig_calibration(rig: StereoRig) -> "Calibration":
    """The simulated rig as a calibration record: no views, no residual, the structure's world."""
    from .calibration import DEFAULT_BOARD, Calibration

    return Calibration(rig=rig, rms_left=0.0, rms_right=0.0, rms_stereo=0.0, views_used=0, views_skipped=0,
                       board=DEFAULT_BOARD, world="board")


def run_frame(traj: "Trajectory") -> np.ndarray:
    """(3, m) m what a framed rig films of a recorded run: its start and its position references over the run
    (:func:`structures.vision.feedback.manoeuvre` on the run's recorded ``reference``, the same framing the run's
    own camera had), else its start alone."""
    ref = traj.extra.get("reference")
    if ref is None or not len(ref):
        return traj.N[0]
    ref = np.asarray(ref, float)
    t = np.asarray(traj.t, float)
    nearest = lambda time: ref[min(int(np.searchsorted(t, time - 1e-12)), len(ref) - 1)]  # noqa: E731
    return manoeuvre(traj.N[0], nearest, float(t[-1] - t[0]))


def write_camera_videos(traj: "Trajectory", directory: str | os.PathLike, settings: CameraSettings | None = None,
                        progress: Callable[[int, int], None] | None = None) -> CameraVideos:
    """Render the run ``traj`` as the stereo rig of ``settings`` (default: the run's camera section, else
    the defaults) films it at its rate_hz, and write DIR/left.mp4, DIR/right.mp4 (H.264, near-lossless) and
    DIR/rig_true.json (DIR created with its parents); ``progress(done, total)`` counts frames. Each file is
    written to a temporary file and renamed in (a failure leaves no partial video). StructureError naming
    DIR for a folder that cannot be written or a run with more frames than a video may hold."""
    import av

    from ..export.video import _encode, _encoder, _stderr_captured
    from ..fileio import atomic_path
    from .calibration import save_calibration
    from .images import MarkerStyle, render_stereo

    settings = settings or traj.camera or CameraSettings()
    d = Path(directory)
    if d.exists() and not d.is_dir():
        raise StructureError(f"{d}: exists and is not a folder")
    check_camera_run(settings, float(traj.t[-1] - traj.t[0]))  # at most a video's frames
    times, frames = camera_frames(traj, settings.rate_hz)
    rig = settings.rig_for(run_frame(traj))
    style = MarkerStyle(**settings.style)
    rng = np.random.default_rng(settings.seed)
    try:
        d.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise StructureError(f"{d}: cannot create the folder ({exc.strerror or exc})") from None
    left, right = d / VIDEO_NAMES[0], d / VIDEO_NAMES[1]
    w, h = rig.left.intrinsics.width, rig.left.intrinsics.height
    if w % 2 or h % 2:
        raise StructureError(f"camera.rig: H.264 needs even image sides, got {w} x {h} px")
    with atomic_path(left, "path") as tmp_l, atomic_path(right, "path") as tmp_r:
        with _stderr_captured([]):
            outs = [_encoder(tmp, target, settings.rate_hz, w, h, codec_options=CAMERA_VIDEO_OPTIONS)
                    for tmp, target in ((tmp_l, left), (tmp_r, right))]
        try:
            if progress is not None:
                progress(0, len(times))
            for f in range(len(times)):
                for (container, stream), img in zip(outs, render_stereo(rig, traj.structure, frames[f], style, rng)):
                    _encode(stream, container, np.repeat(img[:, :, None], 3, axis=2))
                if progress is not None:
                    progress(f + 1, len(times))
            for container, stream in outs:
                _encode(stream, container, None)
        except av.FFmpegError as exc:
            raise StructureError(f"{d}: encoding failed ({exc})") from None
        finally:
            for container, _ in outs:
                container.close()
    save_calibration(_rig_calibration(rig), d / RIG_FILE)
    return CameraVideos(left, right, d / RIG_FILE, len(times), settings.rate_hz)


# ---------------------------------------------------------------------------------------------- tracking
@dataclasses.dataclass
class TrackResult:
    """What :func:`track_videos` found: the node tracks (``trajectory``), frames tracked, the marker-frames
    lost per node (n,), the frames' rate (Hz, from the videos' time stamps) and the tracking speed (frames
    per second of wall time: decode, detect x2, associate, triangulate, filter)."""

    trajectory: "Trajectory"
    frames: int
    lost: np.ndarray
    rate_hz: float
    fps: float


def _open_video(path: Path, label: str) -> tuple[Any, Any]:
    """(container, its first video stream) of ``path``; StructureError naming ``label`` when it is not a
    readable video or its frames are larger than an image may be."""
    import av

    if not path.is_file():
        raise StructureError(f"{label} {path}: no such video file")
    try:
        container = av.open(str(path), mode="r")
    except (av.FFmpegError, OSError, ValueError) as exc:
        raise StructureError(f"{label} {path}: not a video this machine can read ({type(exc).__name__})") from None
    streams = container.streams.video
    if not streams:
        container.close()
        raise StructureError(f"{label} {path}: holds no video stream")
    stream = streams[0]
    w, h = stream.codec_context.width, stream.codec_context.height
    if not (16 <= w <= 8192 and 16 <= h <= 8192):
        container.close()
        raise StructureError(f"{label} {path}: frames of {w} x {h} px; expected 16..8192 px a side")
    return container, stream


def _grey_frames(container: Any, stream: Any, path: Path, label: str) -> Any:
    """Yield (t s, grey (h, w) uint8) of each decoded frame; StructureError naming the file on a decoding
    failure or beyond :data:`structures.limits.MAX_VIDEO_FRAMES` frames."""
    import av

    k = 0
    try:
        for frame in container.decode(stream):
            k += 1
            if k > limits.MAX_VIDEO_FRAMES:
                raise StructureError(f"{label} {path}: more than {limits.MAX_VIDEO_FRAMES} frames")
            t = frame.time if frame.time is not None else (k - 1) / float(stream.average_rate or 30)
            yield float(t), frame.to_ndarray(format="gray")
    except av.FFmpegError as exc:
        raise StructureError(f"{label} {path}: cannot decode frame {k} ({type(exc).__name__})") from None


def track_videos(left: str | os.PathLike, right: str | os.PathLike, calibration: "Calibration",
                 structure: Structure, N0: np.ndarray | None = None, settings: "TrackerSettings | None" = None,
                 progress: Callable[[int, int], None] | None = None) -> TrackResult:
    """Track ``structure``'s markers through two synchronised videos (frame k of LEFT with frame k of RIGHT;
    the left's time stamps are the frames' times): detect, associate from the estimator's prediction (at
    the first frame: N0 (3, n), default the structure's N, at rest), triangulate with the calibration's
    rig and filter (:class:`~structures.vision.tracking.Tracker`). The tracks come back as a Trajectory of
    the estimated N, N' (the strings' forces by their law at the estimated state); warnings name the nodes
    lost in some frames (labels n1..). ``progress(done, total)`` counts frames (total: the left's count as
    its container says, 0 when unknown)."""
    from ..dynamics import Dynamics
    from ..simulate import _trajectory
    from .detection import detect_markers
    from .tracking import Tracker

    lpath, rpath = Path(left), Path(right)
    if calibration.world != "board":
        raise StructureError(f"--calibration: its world is the {calibration.world!r} frame; node tracks in the "
                             f"structure's world need a rig registered by a board on the floor (world 'board')")
    tracker = Tracker(structure, calibration.rig, settings)
    N0 = np.array(structure.N if N0 is None else N0, dtype=float)
    (cl, sl), (cr, sr) = _open_video(lpath, "LEFT"), _open_video(rpath, "RIGHT")
    size = calibration.image_size
    try:
        for path, stream, label in ((lpath, sl, "LEFT"), (rpath, sr, "RIGHT")):
            got = (stream.codec_context.width, stream.codec_context.height)
            if tuple(got) != tuple(size):
                raise StructureError(f"{label} {path}: frames of {got[0]} x {got[1]} px, the calibration's "
                                     f"cameras take {size[0]} x {size[1]} px")
        counts = (int(sl.frames or 0), int(sr.frames or 0))  # as the containers say (0: unknown)
        total = counts[0]
        times, Ns, Nds, seen = [], [], [], []
        wall0 = time.perf_counter()
        for k, ((t, gl), (_, gr)) in enumerate(zip(_grey_frames(cl, sl, lpath, "LEFT"),
                                                   _grey_frames(cr, sr, rpath, "RIGHT"))):
            if times and t <= times[-1]:
                raise StructureError(f"LEFT {lpath}: frame {k} at t = {t:.6g} s does not come after the "
                                     f"previous one ({times[-1]:.6g} s)")
            if k == 0:
                tracker.reset(N0, t)
            est = tracker.update(t, detect_markers(gl), detect_markers(gr))
            times.append(t)
            Ns.append(est.N)
            Nds.append(est.Nd)
            seen.append(est.seen)
            if progress is not None:
                progress(k + 1, max(total, k + 1))
        wall = time.perf_counter() - wall0
    finally:
        cl.close()
        cr.close()
    if not times:
        raise StructureError(f"LEFT {lpath}: holds no frames")
    if not np.any(seen):  # the tracks would be the start held, not a measurement
        raise StructureError(f"no marker matched in any of the {len(times)} frame pairs of {lpath.name} and "
                             f"{rpath.name}: is --calibration the rig that filmed them (LEFT its left camera), "
                             f"and --structure where the structure stood at the first frame?")
    t = np.array(times) - times[0]
    N, Nd = np.array(Ns), np.array(Nds)
    dyn = Dynamics(structure)
    gamma = np.array([dyn.string_force_densities(N[k], Nd[k]) for k in range(len(t))]).reshape(len(t), structure.alpha)
    traj = _trajectory(dyn, t, N, Nd, gamma)
    lost = (~np.array(seen, dtype=bool)).sum(axis=0)
    rate = (len(t) - 1) / float(t[-1]) if len(t) > 1 and t[-1] > 0 else 0.0
    traj.dt = 1.0 / rate if rate else 0.0
    traj.duration, traj.steps, traj.wall_time_s = float(t[-1]), len(t), wall
    traj.warnings = [f"tracked from {lpath.name} and {rpath.name}: {structure.labels[i]} lost in {int(lost[i])} of "
                     f"{len(t)} frames" for i in np.flatnonzero(lost)[:20]]
    if all(counts) and counts[0] != counts[1]:  # pairs by index: the longer video's tail is not tracked
        traj.warnings.insert(0, f"LEFT holds {counts[0]} frames, RIGHT {counts[1]}: tracked the first {len(t)} pairs")
    return TrackResult(traj, len(t), lost, rate, len(t) / wall if wall > 0 else math.inf)
