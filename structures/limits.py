"""Limits on what a file, an upload and a run may hold, and the bounded readers that enforce them.

Hostile or absurd input must end in a one-line :class:`~structures.model.StructureError` that names the
field and the figure, before anything large is allocated: a file is read only up to its limit (so
``/dev/zero`` or a 100 MB upload stop at the limit), JSON nesting is measured before it is parsed (so a
10,000-deep list never reaches Python's recursion limit), and the figures here are the ones every face
(CLI, studio, exports) quotes.
"""

from __future__ import annotations

import json
import math
import os
import re
import stat
from typing import Any

import numpy as np

from .model import StructureError

__all__ = [
    "MAX_JSON_BYTES", "MAX_UPLOAD_BYTES", "MAX_JSON_DEPTH", "MAX_WS_MESSAGE_BYTES",
    "read_bounded", "check_json_depth", "parse_json", "read_json", "format_bytes",
    "MAX_STUDIO_RUN_BYTES", "run_sample_bytes",
    "MAX_RUN_STEPS", "MAX_RUN_BYTES", "trajectory_sample_bytes", "check_run_size",
    "MAX_RUN_FILE_BYTES", "MAX_NPZ_MEMBERS", "open_bounded", "read_npz",
    "FPS_RANGE", "SPEED_RANGE", "MAX_VIDEO_FRAMES", "check_playback",
    "MAX_MODAL_COORDINATES", "MAX_COMPOSED_MEMBERS", "MAX_RECIPE_STEPS", "MAX_MATERIALS_BYTES",
]

MAX_JSON_BYTES = 64 * 2**20  # a structure or scenario file read from disk (the T2D1 arm is ~20 kB)
MAX_UPLOAD_BYTES = 8 * 2**20  # a file uploaded into the studio
MAX_JSON_DEPTH = 64  # nesting of lists and objects (the formats need 4; meta and params a few more)
MAX_WS_MESSAGE_BYTES = 8 * 2**20  # one message a studio page may send (viser sends uploads in 512 KiB parts)

_STRING = re.compile(r'"(?:[^"\\]|\\.)*"', re.DOTALL)


def format_bytes(n: float) -> str:
    """``12345678`` -> ``'11.8 MiB'``: sizes in messages."""
    for unit in ("B", "KiB", "MiB", "GiB", "TiB"):
        if abs(n) < 1024 or unit == "TiB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1024
    return f"{n:.1f} TiB"  # pragma: no cover - loop returns


def read_bounded(path: str | os.PathLike, limit: int, label: str | None = None) -> bytes:
    """The bytes of ``path``, refusing a file larger than ``limit`` bytes without reading past the limit.

    Devices, pipes and other non-regular files are refused (``/dev/zero`` never ends). Every failure is a
    StructureError starting with ``label`` (default: the path).
    """
    label = str(path) if label is None else label
    with open_bounded(path, limit, label) as f:
        try:
            data = f.read(limit + 1)
        except OSError as exc:
            raise StructureError(f"{label}: cannot read ({exc.strerror or exc})") from None
    if len(data) > limit:  # grew while we looked
        raise StructureError(f"{label}: file too large (more than {format_bytes(limit)})")
    return data


def check_json_depth(text: str, label: str, limit: int = MAX_JSON_DEPTH) -> None:
    """Refuse JSON text whose lists and objects nest deeper than ``limit``, without parsing it (linear
    time, no recursion): string literals are removed, then the running count of brackets is taken."""
    if text.count("[") + text.count("{") <= limit:
        return
    bare = _STRING.sub("", text)
    codes = np.frombuffer(bare.encode("utf-8", "surrogatepass"), dtype=np.uint8)
    step = np.zeros(codes.shape, dtype=np.int32)
    step[(codes == ord("[")) | (codes == ord("{"))] = 1
    step[(codes == ord("]")) | (codes == ord("}"))] = -1
    depth = int(np.cumsum(step).max(initial=0))
    if depth > limit:
        raise StructureError(f"{label}: lists and objects nested {depth} deep; at most {limit} levels are read")


class _DuplicateKey(ValueError):
    pass


def _no_duplicate_keys(pairs: list[tuple[str, Any]]) -> dict:
    out: dict = {}
    for key, value in pairs:
        if key in out:
            raise _DuplicateKey(key)
        out[key] = value
    return out


def parse_json(data: bytes | str, label: str, max_bytes: int = MAX_JSON_BYTES) -> Any:
    """Parse JSON text (bytes are UTF-8, a BOM allowed): size, nesting and duplicate keys checked first.

    Every failure is a StructureError ``"<label>: ..."``.
    """
    if len(data) > max_bytes:
        raise StructureError(f"{label}: too large ({format_bytes(len(data))}; the limit is "
                             f"{format_bytes(max_bytes)})")
    if isinstance(data, bytes):
        try:
            text = data.decode("utf-8-sig")
        except UnicodeDecodeError as exc:
            raise StructureError(f"{label}: not UTF-8 text ({exc.reason} at byte {exc.start})") from None
    else:
        text = data[1:] if data.startswith("\ufeff") else data
    check_json_depth(text, label)
    try:
        return json.loads(text, object_pairs_hook=_no_duplicate_keys)
    except _DuplicateKey as exc:
        raise StructureError(f"{label}: invalid JSON: key {exc.args[0]!r} appears twice in one object") from None
    except json.JSONDecodeError as exc:
        raise StructureError(f"{label}: invalid JSON at line {exc.lineno}, column {exc.colno}: {exc.msg}") from None
    except RecursionError:  # pragma: no cover - the depth check comes first
        raise StructureError(f"{label}: invalid JSON: nested too deeply") from None


def read_json(path: str | os.PathLike, label: str | None = None, max_bytes: int = MAX_JSON_BYTES) -> Any:
    """Read and parse a JSON file within the limits (see :func:`read_bounded`, :func:`parse_json`)."""
    label = str(path) if label is None else label
    return parse_json(read_bounded(path, max_bytes, label), label, max_bytes)


# ====================================================================== runs kept in memory (the studio)

MAX_STUDIO_RUN_BYTES = 512 * 2**20  # the samples one studio tab keeps of its run (the T2D1 arm: ~65,000)
SAMPLE_OVERHEAD_BYTES = 1024  # per kept sample: Python objects around the arrays (measured ~880 B)


def run_sample_bytes(n: int, alpha: int, closed_loop: bool) -> int:
    """Bytes one kept sample of a live run costs (``structures.simulate.LiveRun``): float64 node positions
    and velocities (3 n each) and force densities (alpha); closed loop also the reference (3 n), the
    command (alpha) and the controller's precomputed references, plus per-object overhead. Measured on the
    T2D1 arm: 2.6 kB (free response) and 3.9 kB (closed loop) a sample; this gives 2.8 kB and 4.5 kB."""
    floats = 3 * n * (4 if closed_loop else 2) + alpha * (2 if closed_loop else 1)
    return 8 * floats + SAMPLE_OVERHEAD_BYTES


# ====================================================================== runs (simulate, LiveRun)

MAX_RUN_STEPS = 10**9  # integration steps of one run (the T-bar takes ~4 us a step, the T2D1 arm ~65 us)
MAX_RUN_BYTES = 2**30  # the samples one run keeps in memory (simulate, LiveRun): 1 GiB


def trajectory_sample_bytes(n: int, alpha: int, closed_loop: bool) -> int:
    """Bytes one sample of a :class:`~structures.simulate.Trajectory` holds: float64 t, N and N' (3 n each),
    gamma and tension (alpha each), bar error, energies and momenta (8); closed loop also the residual and
    timings (4), the commands (2 alpha) and the reference (3 n). ``n`` nodes, ``alpha`` strings."""
    floats = 6 * n + 2 * alpha + 9
    if closed_loop:
        floats += 3 * n + 2 * alpha + 4
    return 8 * floats


def camera_sample_bytes(n: int) -> int:
    """Bytes camera feedback adds to one sample, in a LiveRun's lists and again in its Trajectory: what the
    controller saw, float64 N_estimate and Nd_estimate (3 n each), and the markers matched (n bools)."""
    return 2 * (8 * 6 * n + n)


def check_run_size(duration: float, dt: float, every: int, n: int, alpha: int, closed_loop: bool,
                   budget: int = MAX_RUN_BYTES, live: bool = False,
                   hint: str = "use a larger output_dt/--output-dt or a shorter run",
                   camera: bool = False) -> tuple[int, int]:
    """(steps, samples kept) of a run of ``duration`` s at step ``dt`` s keeping every ``every``-th step
    (plus t = 0), refused with a StructureError naming the figures before anything is allocated: more than
    :data:`MAX_RUN_STEPS` steps, or samples that would take more than ``budget`` bytes
    (:func:`trajectory_sample_bytes`; with ``live`` also the sample lists of a LiveRun,
    :func:`run_sample_bytes`; with ``camera`` what camera feedback records, :func:`camera_sample_bytes`)."""
    steps = duration / dt
    if not math.isfinite(steps) or steps > MAX_RUN_STEPS:
        shown = f"{steps:.3g}" if math.isfinite(steps) else "more than 1e308"
        raise StructureError(f"duration: a {duration:g} s run at dt {dt:g} s would take {shown} steps; the limit "
                             f"is {MAX_RUN_STEPS:.0e} steps; {hint}")
    nsteps = int(round(steps))
    every = max(1, every)
    samples = nsteps // every + 1 + (nsteps % every != 0)  # t = 0, and a closed loop's final state off the grid
    each = trajectory_sample_bytes(n, alpha, closed_loop) + (run_sample_bytes(n, alpha, closed_loop) if live else 0)
    each += camera_sample_bytes(n) if camera else 0
    if samples * each > budget:
        raise StructureError(f"duration: a {duration:g} s run at dt {dt:g} s would keep {samples:,} samples "
                             f"({format_bytes(samples * each)}); the limit is {format_bytes(budget)} "
                             f"({budget // each:,} samples of this structure); {hint}")
    return nsteps, samples


# ====================================================================== run folders (Trajectory.load, export)

#: Arrays of one run folder read back into memory (trajectory.npz, uncompressed): what a run may keep
#: (:data:`MAX_RUN_BYTES`) plus room for the archive's and the arrays' headers.
MAX_RUN_FILE_BYTES = MAX_RUN_BYTES + 2**20
MAX_NPZ_MEMBERS = 64  # arrays in one trajectory.npz (a closed-loop run writes 17)
_NPY_HEADER_BYTES = 10_000  # numpy's own default bound on an .npy header
_ARRAY_NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_]{0,63}\.npy")


def open_bounded(path: str | os.PathLike, limit: int, label: str | None = None) -> Any:
    """``path`` opened for binary reading after checking, on the open file itself, that it is a regular
    file of at most ``limit`` bytes (a device or a pipe is refused, and opening one never blocks).
    Failures are StructureErrors starting with ``label`` (default: the path), as :func:`read_bounded`'s."""
    label = str(path) if label is None else label
    try:
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_BINARY", 0))
    except FileNotFoundError:
        raise StructureError(f"{label}: file not found") from None
    except IsADirectoryError:
        raise StructureError(f"{label}: is a folder, not a file") from None
    except OSError as exc:
        raise StructureError(f"{label}: cannot read ({exc.strerror or exc})") from None
    try:
        st = os.fstat(fd)
        if stat.S_ISDIR(st.st_mode):
            raise StructureError(f"{label}: is a folder, not a file")
        if not stat.S_ISREG(st.st_mode):
            raise StructureError(f"{label}: not a regular file (devices and pipes are not read)")
        if st.st_size > limit:
            raise StructureError(f"{label}: file too large ({format_bytes(st.st_size)}; the limit is "
                                 f"{format_bytes(limit)})")
        return os.fdopen(fd, "rb")
    except BaseException:
        os.close(fd)
        raise


def _one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


def _npy_header(member: Any, name: str, label: str) -> tuple[tuple[int, ...], np.dtype, int]:
    """(shape, dtype, header length in bytes) of the .npy member open at its start, read from its header
    alone (numpy.lib.format.read_magic / read_array_header_*), refusing what is not a plain numeric array."""
    from numpy.lib import format as npy

    version = npy.read_magic(member)
    if version == (1, 0):
        shape, _fortran, dtype = npy.read_array_header_1_0(member, max_header_size=_NPY_HEADER_BYTES)
    elif version == (2, 0):
        shape, _fortran, dtype = npy.read_array_header_2_0(member, max_header_size=_NPY_HEADER_BYTES)
    else:
        raise StructureError(f"{label}: {name}: unsupported .npy format version {version[0]}.{version[1]}")
    if dtype.hasobject or dtype.fields is not None or dtype.kind not in "biuf":
        raise StructureError(f"{label}: {name}: holds {dtype} data; only real numbers are read")
    return tuple(int(x) for x in shape), dtype, member.tell()


def _check_zip_directory(f: Any, label: str) -> None:
    """Refuse an archive whose end record announces more members, or a larger member directory, than
    :data:`MAX_NPZ_MEMBERS` arrays need, before zipfile builds an object for every entry."""
    import zipfile

    end_record = getattr(zipfile, "_EndRecData", None)  # zipfile's own reader of the end record (zip64 aware)
    if end_record is None:  # pragma: no cover - a Python without it: zipfile's own checks remain
        return
    end = end_record(f)  # None: not a zip
    if end is None:
        raise zipfile.BadZipFile("File is not a zip file")
    entries, size = end[zipfile._ECD_ENTRIES_TOTAL], end[zipfile._ECD_SIZE]
    if entries > MAX_NPZ_MEMBERS or size > MAX_NPZ_MEMBERS * 1024:
        raise StructureError(f"{label}: its directory lists {entries:,} members ({format_bytes(size)}); at "
                             f"most {MAX_NPZ_MEMBERS} arrays are read")
    f.seek(0)


def read_npz(path: str | os.PathLike, label: str | None = None,
             limit: int = MAX_RUN_FILE_BYTES) -> dict[str, np.ndarray]:
    """The arrays of an ``.npz`` archive (``numpy.savez``), read within ``limit`` bytes and trusting nothing.

    Before anything is expanded: the file is regular and at most ``limit`` bytes; the zip directory holds
    at most :data:`MAX_NPZ_MEMBERS` uniquely named ``NAME.npy`` members, neither encrypted nor compressed
    other than by deflate, whose uncompressed sizes add up to at most ``limit`` (so a zip bomb is refused
    unexpanded); each member's .npy header describes a numeric array whose shape x item size is exactly the
    member's size (so a header claiming 1e11 rows is refused before any allocation). Truncated, empty or
    damaged archives (bad CRC, broken deflate data) are StructureErrors naming the file and the fault.
    Returns name (without ``.npy``) -> array.
    """
    import zipfile
    import zlib
    from numpy.lib import format as npy

    label = str(path) if label is None else label
    damaged = (zipfile.BadZipFile, zipfile.LargeZipFile, EOFError, zlib.error, ValueError, OSError,
               NotImplementedError, RuntimeError, KeyError, OverflowError)
    member = ""  # the member being read, for messages
    with open_bounded(path, limit, label) as f:
        try:
            _check_zip_directory(f, label)
            with zipfile.ZipFile(f) as z:
                infos = z.infolist()
                if len(infos) > MAX_NPZ_MEMBERS:
                    raise StructureError(f"{label}: holds {len(infos):,} members; at most {MAX_NPZ_MEMBERS} "
                                         f"arrays are read")
                names = [i.filename for i in infos]
                for info in infos:
                    if not _ARRAY_NAME.fullmatch(info.filename):
                        raise StructureError(f"{label}: unexpected member {info.filename[:80]!r} (an .npz "
                                             f"holds NAME.npy arrays)")
                    if names.count(info.filename) > 1:
                        raise StructureError(f"{label}: member {info.filename!r} appears twice")
                    if info.flag_bits & 0x1:
                        raise StructureError(f"{label}: member {info.filename!r} is encrypted")
                    if info.compress_type not in (zipfile.ZIP_STORED, zipfile.ZIP_DEFLATED):
                        raise StructureError(f"{label}: member {info.filename!r} uses an unsupported "
                                             f"compression (method {info.compress_type})")
                total = sum(i.file_size for i in infos)
                if total > limit:
                    raise StructureError(f"{label}: its arrays would take {format_bytes(total)} in memory "
                                         f"(the limit is {format_bytes(limit)}); refused before expanding")
                for info in infos:
                    member = info.filename
                    with z.open(info) as m:
                        shape, dtype, head = _npy_header(m, info.filename, label)
                    nbytes = math.prod(shape) * dtype.itemsize
                    if nbytes > limit or head + nbytes != info.file_size:
                        raise StructureError(
                            f"{label}: {info.filename}: its header claims shape {shape} of {dtype} "
                            f"({format_bytes(nbytes)}) but the member holds {format_bytes(info.file_size)}")
                out = {}
                for info in infos:
                    member = info.filename
                    with z.open(info) as m:
                        out[info.filename[:-4]] = npy.read_array(m, allow_pickle=False,
                                                                 max_header_size=_NPY_HEADER_BYTES)
                return out
        except StructureError:
            raise
        except damaged as exc:
            where = f"{member}: damaged" if member else "damaged or not an .npz archive"
            raise StructureError(f"{label}: {where} ({_one_line(exc)})") from None


# ====================================================================== playback (video, replay page)

FPS_RANGE = (1.0, 240.0)  # frames per second of a video or a replay page
SPEED_RANGE = (1e-4, 1e4)  # simulated seconds per second of playback
MAX_VIDEO_FRAMES = 108_000  # frames of one video or replay page: an hour at 30 fps


def check_playback(duration_s: float, fps: float, speed: float, what: str = "the video") -> int:
    """The number of frames of a playback of ``duration_s`` simulated seconds at ``fps`` frames per second
    and ``speed`` (round(duration_s * fps / speed), at least 1), after checking fps within
    :data:`FPS_RANGE`, speed within :data:`SPEED_RANGE` and the count against :data:`MAX_VIDEO_FRAMES`.
    StructureErrors start ``fps:``, ``speed:`` or ``frames:``."""
    for name, v, (lo, hi), unit in (("fps", fps, FPS_RANGE, " frames per second"),
                                    ("speed", speed, SPEED_RANGE, " (simulated seconds per second)")):
        if not (isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, bool)
                and math.isfinite(v) and lo <= v <= hi):
            raise StructureError(f"{name}: must be a number from {lo:g} to {hi:g}{unit}, got {v!r}")
    frames = float(duration_s) * float(fps) / float(speed)
    if not frames <= MAX_VIDEO_FRAMES:
        raise StructureError(f"frames: {what} of this {duration_s:g} s run at {fps:g} fps and speed {speed:g} "
                             f"would have {frames:,.0f} frames; the limit is {MAX_VIDEO_FRAMES:,}; raise the "
                             f"speed or lower the fps")
    return max(1, int(math.floor(frames + 0.5 + 1e-9)))


#: free node coordinates (3 per free node) above which the dense modal analysis (``structures.analysis``:
#: eigh of the reduced K and M, SVDs of the equilibrium matrix) is refused: 3000 take ~30 s on two cores
#: and ~0.2 GB, the time growing with the cube
MAX_MODAL_COORDINATES = 3000


# ====================================================================== composition (structures.compose)

#: bars + strings a T-/D-iteration or a recipe may produce: T_6D_1 in 3D (1,396 members) takes ~8 s to
#: prestress on two cores; T_7D_1 (2,804) makes the prestress program's solver fail
MAX_COMPOSED_MEMBERS = 2000
#: steps of one design recipe (each adds members, so MAX_COMPOSED_MEMBERS bounds them too)
MAX_RECIPE_STEPS = 256


# ====================================================================== user materials (structures.materials)

#: a user-defined materials file (``tensegrity analyse --materials``): ~250 bytes a material, so thousands fit
MAX_MATERIALS_BYTES = 2**20


# ====================================================================== studio form fields (studio.panels.objective_list)

#: one text field of the studio's objectives editor (a target, a gain matrix, per-string bounds): the T2D1
#: arm's 25 x 25 gain matrix is ~15 kB
MAX_FORM_FIELD_BYTES = 2**20
