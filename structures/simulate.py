"""The run loop: a Structure and a run description in, a Trajectory out.

Everything that shows or saves results (CLI, export, studio) reads :class:`Trajectory` and the
:class:`~structures.model.Structure`; nothing reaches into the loop.
"""

from __future__ import annotations

import bisect
import contextlib
import copy
import dataclasses
import hashlib
import json
import os
import time
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from threadpoolctl import ThreadpoolController

from . import limits, strings
from .collisions import ClearanceSettings, RunClearance, member_label, run_clearance
from .dynamics import Dynamics
from .fileio import atomic_write, json_default
from .formats import INTEGRATORS  # one list of the integrators, the scenario format's
from .integrate import StepResult, dop853, project_state, rk4
from .model import Structure, StructureError, column_norms, node_ref

if TYPE_CHECKING:
    from .control import ControlSpec, ControlStep, Controller
    from .fastloop import FastLoop
    from .vision.feedback import CameraObserver, CameraSettings

__all__ = ["Trajectory", "simulate", "INTEGRATORS", "LiveRun", "Pull"]

#: an adaptive run may take at most this many steps per dt of the run (at least DOP853_MIN_STEPS): a stiffer
#: system (1e15 N/m strings shrink the steps to ~1e-8 s) ends "diverged" with what was computed, not in hours
DOP853_STEPS_PER_DT = 10
DOP853_MIN_STEPS = 10_000


@dataclasses.dataclass
class Trajectory:
    """A simulated run, in the user's node numbering.

    Arrays (T samples, n nodes, alpha strings):
        t (T,) s; N (T, 3, n) m; Nd (T, 3, n) m/s; gamma (T, alpha) N/m; tension (T, alpha) N;
        bar_error (T,) largest | |b_i| - l_i |, m; energy (T,) kinetic + potential, J;
        kinetic (T,) J; momentum (T, 3) kg m/s; angular_momentum (T, 3) kg m^2/s (about the origin).
    status: "ok" or "diverged: <why>" (the arrays then stop at the last good sample).
    extra: further arrays by name: a closed loop's (``residual`` ...), a push's, the members' clearance
        (:meth:`record_clearance`) and the controller's barrier record (see :data:`_EVENT_ARRAYS`).
    """

    structure: Structure
    t: np.ndarray
    N: np.ndarray
    Nd: np.ndarray
    gamma: np.ndarray
    tension: np.ndarray
    bar_error: np.ndarray
    energy: np.ndarray
    kinetic: np.ndarray
    momentum: np.ndarray
    angular_momentum: np.ndarray
    status: str = "ok"
    integrator: str = "rk4"
    dt: float = 0.0
    duration: float = 0.0
    steps: int = 0
    evaluations: int = 0
    wall_time_s: float = 0.0
    warnings: list[str] = dataclasses.field(default_factory=list)
    extra: dict[str, np.ndarray] = dataclasses.field(default_factory=dict)
    gravity: np.ndarray | None = None  # (3,) m/s^2 the run had, None for none (summary.json: gravity_m_s2)
    #: how the clearance arrays of ``extra`` were measured (:meth:`record_clearance`); None: not measured
    clearance: ClearanceSettings | None = None
    #: the camera feedback the run had (a scenario's ``camera`` section; the arrays of
    #: :data:`_EVENT_ARRAYS` "camera" in ``extra``); None: the controller read the exact state
    camera: "CameraSettings | None" = None

    @property
    def ok(self) -> bool:
        return self.status == "ok"

    @property
    def pin_error(self) -> float:
        """Largest distance of a pinned node from its support over the run, m (0 when nothing is pinned).

        There is no joint counterpart: a Class-k joint is one column of N shared by its bars, so bar ends
        that meet there cannot separate (the thesis's split copies, N P = D, hold by construction); what the
        integrator can get wrong is the bar lengths, reported as ``bar_error``."""
        p = list(self.structure.pinned)
        if not p or len(self.t) == 0:
            return 0.0
        return float(np.linalg.norm(self.N[:, :, p] - self.structure.N[None, :, p], axis=1).max())

    def record_clearance(self, settings: ClearanceSettings | None = None) -> None:
        """Measure the member clearance of every stored sample (:func:`structures.collisions.run_clearance`
        with ``settings``, a scenario's ``clearance`` section; None: the defaults): the pairs closer than
        ``settings.margin`` are recorded, and the arrays (``clearance_min`` m, ``clearance_pair``,
        ``clearance_close_frame``, ``clearance_close_pair``, ``clearance_close`` m) go into :attr:`extra`.
        One implementation for :func:`simulate` and :meth:`LiveRun.trajectory` (the studio's runs)."""
        settings = ClearanceSettings() if settings is None else settings
        rc = run_clearance(self.structure, self.N, self.t, threshold=settings.margin, ground=settings.ground,
                           pairs=settings.pairs(self.structure))
        self.extra.update(rc.arrays())
        self.clearance = settings

    def run_clearance(self) -> RunClearance:
        """The run's clearance per sample: the recorded arrays (:meth:`record_clearance`), or, for a run
        that has none (a run folder from before they were recorded), measured now with the default settings
        (not stored)."""
        if "clearance_min" not in self.extra:
            return run_clearance(self.structure, self.N, self.t, pairs=ClearanceSettings().pairs(self.structure))
        e = self.extra
        return RunClearance(t=self.t, minimum=e["clearance_min"], pair=e["clearance_pair"],
                            close_frame=e["clearance_close_frame"], close_pair=e["clearance_close_pair"],
                            close_clearance=e["clearance_close"],
                            threshold=self.clearance.margin if self.clearance is not None else 0.0,
                            n_bars=self.structure.beta)

    def summary(self) -> dict[str, Any]:
        """Counts, status and quality figures (what summary.json holds), sealed with the SHA-256 of the
        arrays (:func:`arrays_sha256`) and of the structure's file text (:func:`structure_sha256`), which
        :meth:`load` checks."""
        s = self.structure
        E0 = float(self.energy[0]) if len(self.energy) else 0.0
        drift = float(np.abs(self.energy - E0).max()) if len(self.energy) else 0.0
        simulated = float(self.t[-1] - self.t[0]) if len(self.t) else 0.0
        # a free response conserves E (App. A): its drift measures the integrator. A closed loop's controller
        # does work on purpose, so there the drift would measure the control; it records E(T) - E(0) instead
        # (set against the strings' work by structures.reports.energy_balance)
        if "control_status" in self.extra:
            energy = {"energy_change_J": float(self.energy[-1] - E0) if len(self.energy) else 0.0}
        else:
            energy = {"energy_drift_J": drift, "energy_drift_relative": drift / max(abs(E0), 1e-300)}
        return {
            "structure": s.summary(),
            "status": self.status,
            "integrator": self.integrator,
            "dt_s": self.dt,
            "duration_s": self.duration,
            "simulated_s": simulated,
            "samples": int(len(self.t)),
            "steps": self.steps,
            "evaluations": self.evaluations,
            "max_bar_length_error_m": float(self.bar_error.max()) if len(self.bar_error) else 0.0,
            "max_pin_error_m": self.pin_error,
            "energy_initial_J": E0,
            **energy,
            "gravity_m_s2": None if self.gravity is None else [float(g) for g in self.gravity],
            "wall_time_s": self.wall_time_s,
            "realtime_factor": simulated / self.wall_time_s if self.wall_time_s > 0 else None,
            "warnings": list(self.warnings),
            **_clearance_summary(self),
            **_camera_summary(self),
            "structure_sha256": structure_sha256(s),
            "arrays_sha256": arrays_sha256(self.arrays()),
        }

    def arrays(self) -> dict[str, np.ndarray]:
        """The arrays written to trajectory.npz."""
        out = {"t": self.t, "N": self.N, "Nd": self.Nd, "gamma": self.gamma, "tension": self.tension,
               "bar_error": self.bar_error, "energy": self.energy, "kinetic": self.kinetic,
               "momentum": self.momentum, "angular_momentum": self.angular_momentum}
        out.update(self.extra)
        return out

    def save(self, directory: str | os.PathLike) -> tuple[Path, Path, Path]:
        """Write DIR/trajectory.npz, DIR/structure.json (the structure it ran, so that exports need nothing
        else) and, last, DIR/summary.json, each atomically (temporary file, then rename).

        The run folder is one unit through its seal: summary.json, renamed in last, records the SHA-256 of
        the arrays and of structure.json, and :meth:`load` refuses a folder whose files do not match it. A
        kill between the renames therefore leaves a folder that is refused (new arrays, old summary), never
        one read as a mix; a folder is not swapped whole because run folders also hold the user's exports
        (the default --out) and may be any folder (``--out .``). Temporaries of killed writers are swept by
        :func:`structures.fileio.atomic_path`.
        """
        from .formats import save_structure

        d = Path(directory)
        d.mkdir(parents=True, exist_ok=True)
        npz, summ, struct = d / "trajectory.npz", d / "summary.json", d / "structure.json"
        text = json.dumps(self.summary(), indent=2, allow_nan=False, default=json_default) + "\n"
        atomic_write(npz, lambda f: np.savez_compressed(f, **self.arrays()))
        save_structure(self.structure, struct)
        atomic_write(summ, lambda f: f.write(text.encode()))
        return npz, summ, struct

    @classmethod
    def load(cls, directory: str | os.PathLike) -> "Trajectory":
        """Read a run written by :meth:`save` back (arrays, status and figures from summary.json), trusting
        nothing: file sizes are checked before reading (:func:`structures.limits.read_npz`: a zip bomb or an
        .npy header claiming absurd sizes is refused unexpanded), summary.json's fields are type-checked,
        every array's shape is checked against structure.json's nodes and strings and the sample count,
        node data must be finite and t increasing, and the arrays and structure.json must be the ones the
        summary's seal records. Every failure is a one-line StructureError naming the file and the fault.
        """
        from .formats import clearance_from_dict, structure_from_dict

        d = Path(directory)
        for name in ("trajectory.npz", "structure.json", "summary.json"):
            if not os.path.lexists(d / name):
                raise StructureError(f"{d}: not a run directory (no {name}; write one with tensegrity simulate)")
        summary = _read_run_summary(d / "summary.json")
        label = str(d / "structure.json")
        text = limits.read_bounded(d / "structure.json", limits.MAX_JSON_BYTES, label)
        if hashlib.sha256(text).hexdigest() != summary["structure_sha256"]:
            raise StructureError(f"{label}: changed after the run (it is not the structure summary.json "
                                 f"records); restore it, or simulate again")
        structure = structure_from_dict(limits.parse_json(text, label), source=label)
        label = str(d / "trajectory.npz")
        arrays = limits.read_npz(d / "trajectory.npz", label)
        T = _check_run_arrays(arrays, structure, label)
        if arrays_sha256(arrays) != summary["arrays_sha256"] or summary["samples"] != T:
            raise StructureError(f"{label}: does not match {d / 'summary.json'} (another run's, or a save that "
                                 f"was interrupted); simulate again")
        core = {k: arrays.pop(k).astype(float, copy=False) for k in _CORE_ARRAYS}
        traj = cls(structure=structure, **core)
        traj.extra = arrays
        traj.status, traj.integrator = summary["status"], summary["integrator"]
        traj.dt, traj.duration, traj.wall_time_s = summary["dt_s"], summary["duration_s"], summary["wall_time_s"]
        traj.steps, traj.evaluations = summary["steps"], summary["evaluations"]
        traj.warnings = list(summary["warnings"])
        traj.gravity = summary.get("gravity_m_s2")  # checked by _read_run_summary; absent in older runs
        if "clearance" in summary and "clearance_min" in traj.extra:  # both absent in older runs
            try:
                traj.clearance = clearance_from_dict(summary["clearance"]["settings"], "clearance.settings")
            except StructureError as exc:
                raise StructureError(f"{d / 'summary.json'}: {exc}") from None
        if "N_estimate" in traj.extra:  # camera feedback: its settings as the run had them
            from .vision.feedback import camera_settings_from_summary

            traj.camera = camera_settings_from_summary(summary.get("camera"), str(d / "summary.json"))
        return traj


def structure_sha256(structure: Structure) -> str:
    """SHA-256 (hex) of the structure's ``tensegrity-structure/1`` file text, as :meth:`Trajectory.save`
    writes it to structure.json."""
    from .formats import structure_to_json

    return hashlib.sha256(structure_to_json(structure).encode("utf-8")).hexdigest()


def arrays_sha256(arrays: dict[str, np.ndarray]) -> str:
    """SHA-256 (hex) of named arrays: each name, dtype, shape and bytes, in name order."""
    h = hashlib.sha256()
    for name in sorted(arrays):
        a = np.ascontiguousarray(arrays[name])
        h.update(f"{name}\0{a.dtype.str}\0{a.shape}\0".encode())
        h.update(a.reshape(-1).view(np.uint8))
    return h.hexdigest()


#: at most this many pairs are listed by name in summary.json's clearance and avoidance objects (the counts
#: are whole)
_MAX_LISTED_PAIRS = 20


def _camera_summary(traj: Trajectory) -> dict[str, Any]:
    """summary.json's "camera" block (:func:`structures.vision.feedback.camera_summary`) of a run with camera
    feedback; nothing for the others."""
    if "N_estimate" not in traj.extra:
        return {}
    from .vision.feedback import camera_summary

    return {"camera": camera_summary(traj)}


def _pair_text(i: int, j: int, n_bars: int) -> str:
    """A member pair as a person reads it: "b3-s7", "s2-ground"."""
    return f"{member_label(int(i), n_bars)}-{member_label(int(j), n_bars)}"


def _clearance_summary(traj: Trajectory) -> dict[str, Any]:
    """summary.json's "clearance" object (the run's :meth:`RunClearance.summary`, the settings, the design
    crossings left unmeasured) and, when the controller kept pairs apart, its "avoidance" object; {} for a
    run whose clearance was not recorded."""
    if traj.clearance is None or "clearance_min" not in traj.extra:
        return {}
    s, settings = traj.structure, traj.clearance
    exempt = settings.pairs(s).exempt_pairs()
    out: dict[str, Any] = {"clearance": {
        **traj.run_clearance().summary(), "settings": settings.to_dict(),
        "design_crossings_exempt": int(len(exempt)),
        "exempt_pairs": [_pair_text(i, j, s.beta) for i, j in exempt[:_MAX_LISTED_PAIRS]]}}
    if "avoidance_rows" in traj.extra:
        out["avoidance"] = _avoidance_summary(traj.extra, traj.t, s.beta)
    return out


def _avoidance_summary(e: dict[str, np.ndarray], t: np.ndarray, n_bars: int) -> dict[str, Any]:
    """What the controller's barrier rows did (structures.avoidance's arrays, per stored sample): samples
    with a row, with a binding row, with the objectives given up so that clearance holds ("clearance
    wins"), where not even clearance could be kept within the tension bounds ("lost"), the least barrier
    value h = clearance - d_min (m), and per constrained pair (most samples first, :data:`_MAX_LISTED_PAIRS`
    of them) the first and last time it had a row, s, and in how many samples it had one and was binding."""
    frame, pair, bound = e["avoidance_frame"], e["avoidance_pair"], e["avoidance_bound"].astype(bool)
    keys, inverse = np.unique(pair, axis=0, return_inverse=True)
    inverse = np.reshape(inverse, -1)
    pairs = []
    for k, (i, j) in enumerate(keys):
        rows = inverse == k
        pairs.append({"pair": _pair_text(i, j, n_bars), "first_t": float(t[frame[rows].min()]),
                      "last_t": float(t[frame[rows].max()]), "samples": int(len(np.unique(frame[rows]))),
                      "binding": int(len(np.unique(frame[rows & bound])))})
    pairs.sort(key=lambda p: (-p["samples"], p["first_t"]))
    h = e["avoidance_h"]
    return {"samples_with_rows": int((e["avoidance_rows"] > 0).sum()),
            "samples_binding": int((e["avoidance_binding"] > 0).sum()),
            "samples_yielded": int(np.count_nonzero(e["avoidance_yielded"])),
            "samples_lost": int(np.count_nonzero(e["avoidance_lost"])),
            "least_h_m": float(h.min()) if len(h) else None, "pairs_total": int(len(keys)),
            "pairs": pairs[:_MAX_LISTED_PAIRS]}


#: The arrays of trajectory.npz: name -> (shape over T samples, n nodes and alpha strings; what the values
#: may be: "finite", "nan" (finite or NaN: no target), "status" (control_status codes 0, 1, 2)).
_CORE_ARRAYS: dict[str, tuple[tuple[str | int, ...], str]] = {
    "t": (("T",), "finite"), "N": (("T", 3, "n"), "finite"), "Nd": (("T", 3, "n"), "finite"),
    "gamma": (("T", "alpha"), "finite"), "tension": (("T", "alpha"), "finite"),
    "bar_error": (("T",), "finite"), "energy": (("T",), "finite"), "kinetic": (("T",), "finite"),
    "momentum": (("T", 3), "finite"), "angular_momentum": (("T", 3), "finite"),
}
_CLOSED_LOOP_ARRAYS: dict[str, tuple[tuple[str | int, ...], str]] = {
    "residual": (("T",), "finite"), "solve_ms": (("T",), "finite"), "assemble_ms": (("T",), "finite"),
    "control_status": (("T",), "status"), "gamma_command": (("T", "alpha"), "finite"),
    "rest_length_command": (("T", "alpha"), "finite"), "reference": (("T", 3, "n"), "nan"),
}
#: a run pushed in the studio (LiveRun.set_pull) also holds the push held from each sample on, N
_PUSH_ARRAYS: dict[str, tuple[tuple[str | int, ...], str]] = {"push_force": (("T", 3, "n"), "finite")}
#: Groups of arrays a run holds all or none of, with per-event rows ("h": as many as the group's events):
#: the members' clearance per sample (Trajectory.record_clearance; structures.collisions.RunClearance) and
#: the controller's barrier rows (structures.avoidance). Values: "clearance" (m: finite, or +inf when no
#: pair can touch), "member" (whole numbers from -1, the ground or none, to m - 1: members numbered bars
#: first, then strings), "sample" (a sample index, 0 to T - 1), "count" (whole number >= 0), "flag" (bool),
#: "finite" (m).
_EVENT_ARRAYS: dict[str, dict[str, tuple[tuple[str | int, ...], str]]] = {
    "clearance": {"clearance_min": (("T",), "clearance"), "clearance_pair": (("T", 2), "member"),
                  "clearance_close_frame": (("h",), "sample"), "clearance_close_pair": (("h", 2), "member"),
                  "clearance_close": (("h",), "finite")},
    "avoidance": {"avoidance_rows": (("T",), "count"), "avoidance_binding": (("T",), "count"),
                  "avoidance_yielded": (("T",), "flag"), "avoidance_lost": (("T",), "flag"),
                  "avoidance_frame": (("h",), "sample"),
                  "avoidance_pair": (("h", 2), "member"), "avoidance_h": (("h",), "finite"),
                  "avoidance_bound": (("h",), "flag")},
    # camera feedback (structures.vision.feedback): per sample what the controller saw and the markers its
    # estimate had matched; per frame fed to the estimator its exposure time (s), matched markers, sample
    # and the filter's error there (m)
    "camera": {"N_estimate": (("T", 3, "n"), "finite"), "Nd_estimate": (("T", 3, "n"), "finite"),
               "seen": (("T", "n"), "flag"), "frame_times": (("h",), "finite"), "frame_seen": (("h", "n"), "flag"),
               "frame_sample": (("h",), "sample"), "frame_error": (("h",), "finite")},
}
#: every array a run may hold
_RUN_ARRAYS = [*_CORE_ARRAYS, *_CLOSED_LOOP_ARRAYS, *_PUSH_ARRAYS, *(k for g in _EVENT_ARRAYS.values() for k in g)]


def _check_event_arrays(arrays: dict[str, np.ndarray], s: Structure, T: int, label: str) -> None:
    """Each group of :data:`_EVENT_ARRAYS` in ``arrays`` whole, of shapes fitting T samples and the
    members of ``s``, with values of their kind; a one-line StructureError naming the array otherwise."""
    m = s.beta + s.alpha
    for group, spec in _EVENT_ARRAYS.items():
        present = [k for k in spec if k in arrays]
        if not present:
            continue
        if len(present) != len(spec):
            absent = [k for k in spec if k not in arrays]
            raise StructureError(f"{label}: {group} arrays incomplete (no {', '.join(absent)})")
        events = [arrays[k] for k, (dims, _) in spec.items() if dims[0] == "h"]
        h = len(events[0]) if events[0].ndim else -1
        for name, (dims, values) in spec.items():
            a = arrays[name]
            shape = tuple({"T": T, "h": h, "n": s.n}.get(x, x) for x in dims)
            if a.shape != shape:
                raise StructureError(f"{label}: {name}: shape {a.shape} does not fit {T} samples and {h} "
                                     f"{group} records: expected {shape}")
            why = _event_values(a, values, T, m)
            if why:
                raise StructureError(f"{label}: {name}: {why}")


def _event_values(a: np.ndarray, kind: str, T: int, m: int) -> str | None:
    """Why the values of ``a`` are not of ``kind`` (see :data:`_EVENT_ARRAYS`), or None when they are."""
    if kind == "flag":
        return None if a.dtype == bool else f"expected true/false flags, got {a.dtype}"
    if kind in ("clearance", "finite"):
        if a.dtype.kind != "f":
            return f"expected floating-point numbers (m), got {a.dtype}"
        bad = np.isnan(a) | (a == -np.inf) | ((a == np.inf) if kind == "finite" else False)
        return "holds NaN or infinite values; expected finite numbers (m)" if bad.any() else None
    if a.dtype.kind not in "iu":
        return f"expected whole numbers, got {a.dtype}"
    lo, hi = {"member": (-1, m - 1), "sample": (0, T - 1), "count": (0, 2**62)}[kind]
    if a.size and (a.min() < lo or a.max() > hi):
        what = {"member": f"member indices -1 (ground or none) to {m - 1}", "sample": f"sample indices 0 to {T - 1}",
                "count": "counts >= 0"}[kind]
        return f"holds {int(a.min()) if a.min() < lo else int(a.max())}; expected {what}"
    return None


def _check_run_arrays(arrays: dict[str, np.ndarray], s: Structure, label: str) -> int:
    """The number of samples T, after checking that ``arrays`` are exactly a run's (the core arrays, and
    the closed-loop ones all or none) with shapes fitting ``s`` and T, numeric types, finite node data
    (NaN only where a target may be absent) and increasing times."""
    missing = [k for k in _CORE_ARRAYS if k not in arrays]
    if missing:
        raise StructureError(f"{label}: missing arrays {', '.join(missing)}")
    unknown = [k for k in arrays if k not in _RUN_ARRAYS]
    if unknown:
        raise StructureError(f"{label}: unexpected array {unknown[0]!r} (a run holds {', '.join(_RUN_ARRAYS)})")
    loop = [k for k in _CLOSED_LOOP_ARRAYS if k in arrays]
    if loop and len(loop) != len(_CLOSED_LOOP_ARRAYS):
        absent = [k for k in _CLOSED_LOOP_ARRAYS if k not in arrays]
        raise StructureError(f"{label}: closed-loop arrays incomplete (no {', '.join(absent)})")
    t = arrays["t"]
    if t.ndim != 1:
        raise StructureError(f"{label}: t: expected one time per sample, got shape {t.shape}")
    T = len(t)
    if T == 0:
        raise StructureError(f"{label}: holds no samples")
    sizes = {"T": T, "n": s.n, "alpha": s.alpha}
    for name, (dims, values) in {**_CORE_ARRAYS, **_CLOSED_LOOP_ARRAYS, **_PUSH_ARRAYS}.items():
        if name not in arrays:
            continue
        a = arrays[name]
        shape = tuple(sizes.get(x, x) for x in dims)
        if a.shape != shape:
            raise StructureError(f"{label}: {name}: shape {a.shape} does not fit {T} samples of structure.json "
                                 f"({s.n} nodes, {s.alpha} strings): expected {shape}")
        if values == "status":
            if a.dtype.kind not in "iu" or not np.isin(a, (0, 1, 2)).all():
                raise StructureError(f"{label}: {name}: expected codes 0, 1 or 2 (whole numbers)")
            continue
        if a.dtype.kind != "f":
            raise StructureError(f"{label}: {name}: expected floating-point numbers, got {a.dtype}")
        bad = np.isinf(a) if values == "nan" else ~np.isfinite(a)
        if bad.any():
            k = int(np.argmax(bad.reshape(T, -1).any(axis=1)))
            what = "NaN" if np.isnan(a[k][bad[k]]).any() else "infinite values"
            raise StructureError(f"{label}: {name}[{k}] holds {what}{_at_time(t, k, name)}; a run's data "
                                 f"must be finite numbers")
    step = np.diff(t)
    if (step <= 0).any():
        k = int(np.argmax(step <= 0)) + 1
        raise StructureError(f"{label}: t[{k}] = {t[k]:.17g} s does not come after t[{k - 1}] = {t[k - 1]:.17g} s")
    _check_event_arrays(arrays, s, T, label)
    return T


def _at_time(t: np.ndarray, k: int, name: str) -> str:
    return "" if name == "t" else f" (t = {t[k]:.6g} s)"


#: summary.json fields Trajectory.load reads, and their types: "text", "number" (finite), "seconds" (finite,
#: >= 0), "count" (whole number >= 0), "texts" (list of text), "sha256" (64 hex digits).
_SUMMARY_FIELDS = {
    "status": "text", "integrator": "text", "dt_s": "seconds", "duration_s": "seconds",
    "samples": "count", "steps": "count", "evaluations": "count", "wall_time_s": "seconds",
    "warnings": "texts", "structure_sha256": "sha256", "arrays_sha256": "sha256",
}
#: figures summary.json may hold that load does not use, type-checked all the same
_SUMMARY_FIGURES = ("simulated_s", "max_bar_length_error_m", "max_pin_error_m",
                    "energy_initial_J", "energy_drift_J", "energy_drift_relative", "energy_change_J")


#: summary.json's "clearance" and "avoidance" objects (Trajectory.summary; optional: older runs have none):
#: field -> kind as :data:`_SUMMARY_FIELDS`, a kind ending in "?" may be null; "pair" is two labels,
#: "object" and "objects" are checked where they are read
_SUMMARY_SECTIONS: dict[str, dict[str, str]] = {
    "clearance": {"threshold_m": "seconds", "min_clearance_m": "number?", "min_clearance_t": "number?",
                  "min_clearance_pair": "pair?", "first_contact_t": "number?", "first_contact_pair": "pair?",
                  "deepest_penetration_m": "seconds", "deepest_penetration_t": "number?",
                  "deepest_penetration_pair": "pair?", "contact_frames": "count", "settings": "object",
                  "design_crossings_exempt": "count", "exempt_pairs": "texts"},
    "avoidance": {"samples_with_rows": "count", "samples_binding": "count", "samples_yielded": "count",
                  "samples_lost": "count", "least_h_m": "number?", "pairs_total": "count", "pairs": "objects"},
}
_AVOIDANCE_PAIR_FIELDS = {"pair": "text", "first_t": "number", "last_t": "number", "samples": "count",
                          "binding": "count"}


def _check_section(section: dict[str, Any], fields: dict[str, str], where: str) -> None:
    """Every field of ``fields`` in ``section`` (when the section is not empty) of its kind; a one-line
    StructureError naming ``where`` and the field otherwise."""
    if not section:
        return
    if not isinstance(section, dict):
        raise StructureError(f"{where}: expected an object, got {_short(section)}")
    for key, kind in fields.items():
        if key not in section:
            raise StructureError(f"{where}.{key}: missing")
        value = section[key]
        if kind.endswith("?") and value is None:
            continue
        kind = kind.rstrip("?")
        if kind == "pair":
            ok = isinstance(value, list) and len(value) == 2 and all(isinstance(v, str) for v in value)
            why = None if ok else "expected two member labels"
        elif kind in ("object", "objects"):
            ok = isinstance(value, dict) if kind == "object" else (
                isinstance(value, list) and all(isinstance(v, dict) for v in value))
            why = None if ok else f"expected {'an object' if kind == 'object' else 'a list of objects'}"
        else:
            why = _summary_value(value, kind)
        if why:
            raise StructureError(f"{where}.{key}: {why}, got {_short(value)}")


def _summary_value(value: Any, kind: str) -> str | None:
    """Why ``value`` is not of ``kind`` (see :data:`_SUMMARY_FIELDS`), or None when it is."""
    number = isinstance(value, (int, float)) and not isinstance(value, bool)
    if kind == "text":
        return None if isinstance(value, str) else "expected text"
    if kind == "texts":
        ok = isinstance(value, list) and all(isinstance(w, str) for w in value)
        return None if ok else "expected a list of texts"
    if kind == "sha256":
        ok = isinstance(value, str) and len(value) == 64 and all(c in "0123456789abcdef" for c in value)
        return None if ok else "expected a SHA-256 (64 hex digits)"
    if kind == "count":
        ok = isinstance(value, int) and not isinstance(value, bool) and 0 <= value < 2**63
        return None if ok else "expected a whole number >= 0"
    if not number or not abs(value) <= 1e300:  # NaN, infinities and whole numbers beyond any float
        return "expected a finite number"
    return "expected a number >= 0" if kind == "seconds" and value < 0 else None


def _read_run_summary(path: Path) -> dict[str, Any]:
    """summary.json read within the limits with every field Trajectory.load uses type-checked."""
    label = str(path)
    summary = limits.read_json(path, label)
    if not isinstance(summary, dict):
        raise StructureError(f"{label}: expected a JSON object, got {type(summary).__name__}")
    for key in ("arrays_sha256", "structure_sha256"):
        if key not in summary:
            raise StructureError(f"{label}: no {key} (written before run folders were sealed, or edited); "
                                 f"simulate the run again")
    for key, kind in _SUMMARY_FIELDS.items():
        if key not in summary:
            raise StructureError(f"{label}: {key}: missing")
        why = _summary_value(summary[key], kind)
        if why:
            raise StructureError(f"{label}: {key}: {why}, got {_short(summary[key])}")
    for key in _SUMMARY_FIGURES:
        why = _summary_value(summary[key], "number") if key in summary else None
        if why:
            raise StructureError(f"{label}: {key}: {why}, got {_short(summary[key])}")
    for key in ("structure", "control", "clearance", "avoidance"):
        if key in summary and not isinstance(summary[key], dict):
            raise StructureError(f"{label}: {key}: expected an object, got {_short(summary[key])}")
    for key, fields in _SUMMARY_SECTIONS.items():
        _check_section(summary.get(key, {}), fields, f"{label}: {key}")
    for k, p in enumerate(summary.get("avoidance", {}).get("pairs", [])):
        _check_section(p, _AVOIDANCE_PAIR_FIELDS, f"{label}: avoidance.pairs[{k}]")
    g = summary.get("gravity_m_s2")
    if g is not None:
        if not (isinstance(g, list) and len(g) == 3 and all(_summary_value(v, "number") is None for v in g)):
            raise StructureError(f"{label}: gravity_m_s2: expected null or 3 finite numbers, got {_short(g)}")
        summary["gravity_m_s2"] = np.array(g, dtype=float)
    status = summary["status"]
    if status != "ok" and not status.startswith("diverged"):
        raise StructureError(f"{label}: status: expected 'ok' or 'diverged: ...', got {_short(status)}")
    if summary["integrator"] not in INTEGRATORS:
        raise StructureError(f"{label}: integrator: expected one of {', '.join(INTEGRATORS)}, "
                             f"got {_short(summary['integrator'])}")
    summary["dt_s"], summary["duration_s"] = float(summary["dt_s"]), float(summary["duration_s"])
    summary["wall_time_s"] = float(summary["wall_time_s"])
    return summary


def _short(value: Any, width: int = 60) -> str:
    text = json.dumps(value)
    return text if len(text) <= width else text[: width - 3] + "..."


def _node_matrix(value: Any, n: int, field: str) -> np.ndarray | None:
    if value is None:
        return None
    arr = np.asarray(value, dtype=float)
    if arr.shape != (3, n):
        raise StructureError(f"{field}: expected a (3, {n}) node matrix, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise StructureError(f"{field}: must be finite numbers")
    return arr


def initial_state(dyn: Dynamics, initial_nodes: np.ndarray | None, initial_velocities: np.ndarray | None,
                  warnings: list[str]) -> tuple[np.ndarray, np.ndarray]:
    """(N0, Nd0) on the constraint manifold; what had to be corrected is described in ``warnings``."""
    s = dyn.structure
    N0 = np.array(s.N) if initial_nodes is None else np.array(initial_nodes, float)
    Nd0 = np.zeros_like(N0) if initial_velocities is None else np.array(initial_velocities, float)
    moved = np.abs(N0[:, s.pinned_mask] - s.N[:, s.pinned_mask])
    if moved.size and moved.max() > 1e-12:
        j = list(s.pinned)[int(np.argmax(moved.max(axis=0)))]
        raise StructureError(f"initial_nodes[{j}]: {node_ref(j, s.labels)} is pinned but moved by "
                             f"{moved.max():.3g} m")
    pin_v = np.abs(Nd0[:, s.pinned_mask])
    if pin_v.size and pin_v.max() > 0:
        j = list(s.pinned)[int(np.argmax(pin_v.max(axis=0)))]
        warnings.append(f"initial_velocities: pinned nodes given velocities up to {pin_v.max():.3g} m/s "
                        f"({node_ref(j, s.labels)}); set to zero")
    Np, Ndp, err = project_state(dyn, N0, Nd0)
    if err > 1e-12:
        raise StructureError(f"initial_nodes: could not be brought onto the bar lengths (error {err:.3g})")
    dN = float(np.abs(Np - N0).max())
    if dN > 1e-12:
        warnings.append(f"initial_nodes: moved by up to {dN:.3g} m onto the bar lengths")
    Nd_pinfree = Nd0.copy()
    Nd_pinfree[:, s.pinned_mask] = 0.0
    dV = float(np.abs(Ndp - Nd_pinfree).max())
    if dV > 1e-12:
        warnings.append(f"initial_velocities: projected by up to {dV:.3g} m/s onto the bar-length constraints")
    return Np, Ndp


def simulate(structure: Structure, *, duration: float, dt: float = 1e-3,
             initial_nodes: np.ndarray | None = None, initial_velocities: np.ndarray | None = None,
             gravity: np.ndarray | None = None, W: np.ndarray | None = None, integrator: str = "rk4",
             rtol: float = 1e-10, atol: float = 1e-12, output_dt: float | None = None,
             progress: Callable[[float, float], None] | None = None,
             control: "ControlSpec | None" = None, clearance: ClearanceSettings | None = None,
             camera: "CameraSettings | None" = None) -> Trajectory:
    """Free response of ``structure`` (strings follow their elastic law, Eq. A.2), or with ``control`` the
    closed loop: every dt the controller solves Eq. 3.28 at the current state and its gamma is held over
    the RK4 step (zero-order hold), or converted to rest lengths (actuation "rest_length").

    Args:
        duration: simulated time, s. dt: RK4 step (and the default output spacing), s.
        initial_nodes, initial_velocities: (3, n) m and m/s; default the reference configuration at rest.
            Both are projected onto the constraints, with a warning saying by how much.
        gravity: (3,) m/s^2. W: (3, n) constant external node forces, N.
        integrator: "rk4" (fixed step, projected) or "dop853" (adaptive, rtol/atol, projected).
        output_dt: spacing of the stored samples, s (a multiple of dt for RK4).
        progress: called as progress(fraction done, simulated time).
        control: a :class:`~structures.control.ControlSpec`; closed-loop runs need integrator "rk4".
            The trajectory then also holds, per sample, ``residual`` ||Gamma gamma - mu|| (m/s^2),
            ``solve_ms``, ``assemble_ms``, ``control_status`` (0 solved, 1 fallback: infeasible, nearest
            achievable gamma; 2 soft), ``gamma_command``, ``rest_length_command`` (m) and ``reference``
            (T, 3, n): the position objectives' targets Ybar(t), NaN for coordinates no objective sets.
        clearance: how the members' clearance is measured at every stored sample (a scenario's
            ``clearance`` section; None: the defaults): see :meth:`Trajectory.record_clearance`.
        camera: camera feedback (a scenario's ``camera`` section, needs ``control``): the controller sees
            the stereo camera's estimate (:class:`structures.vision.feedback.CameraObserver`); the trajectory
            then also holds ``N_estimate``, ``Nd_estimate``, ``seen`` and the frames' arrays, and
            summary.json a ``camera`` block. The Python path (the compiled loop does not cover it).
    """
    s = structure
    if not (np.isfinite(duration) and duration > 0):
        raise StructureError(f"duration: must be a positive number of seconds, got {duration}")
    if not (np.isfinite(dt) and 0 < dt <= duration):
        raise StructureError(f"dt: must be positive and at most the duration ({duration} s), got {dt}")
    if integrator not in INTEGRATORS:
        raise StructureError(f"integrator: unknown '{integrator}' (expected one of {', '.join(INTEGRATORS)})")
    output_dt = dt if output_dt is None else float(output_dt)
    if not (np.isfinite(output_dt) and 0 < output_dt):
        raise StructureError(f"output_dt: must be a positive number of seconds, got {output_dt}")
    out_every = max(1, int(round(min(output_dt / dt, float(limits.MAX_RUN_STEPS) + 1))))
    if control is not None and integrator != "rk4":
        raise StructureError("integrator: closed-loop runs use rk4 (the controller acts once per step)")
    if camera is not None and control is None:
        raise StructureError("camera: camera feedback needs a control section (the controller sees the estimate)")
    nsteps, _ = limits.check_run_size(duration, dt, out_every, s.n, s.alpha, control is not None,
                                      live=control is not None, camera=camera is not None)
    if integrator == "rk4" and abs(out_every * dt - output_dt) > 1e-9 * output_dt:
        raise StructureError(f"output_dt: must be a multiple of dt ({dt} s) for rk4, got {output_dt}")
    W = _node_matrix(W, s.n, "external_forces")
    if gravity is not None:
        gravity = np.asarray(gravity, dtype=float)
        if gravity.shape != (3,) or not np.all(np.isfinite(gravity)):
            raise StructureError(f"gravity: expected 3 finite numbers, got {gravity.tolist()}")
    warnings: list[str] = []
    dyn = Dynamics(s, W=W, gravity=gravity)
    N0, Nd0 = initial_state(dyn, _node_matrix(initial_nodes, s.n, "initial_nodes"),
                            _node_matrix(initial_velocities, s.n, "initial_velocities"), warnings)
    if abs(nsteps * dt - duration) > 1e-9 * duration:
        warnings.append(f"duration: {duration} s is not a whole number of steps; ran {nsteps * dt:.12g} s")
    # an initial state whose energy or momentum overflows is refused before the run
    _cut_at_overflow(_trajectory(dyn, np.zeros(1), N0[None], Nd0[None], dyn.string_force_densities(N0, Nd0)[None]))
    wall0 = time.perf_counter()
    extra: dict[str, np.ndarray] = {}
    if control is not None:
        from .control import Controller

        ctrl = Controller(dyn, control)
        observer = camera_observer(dyn, ctrl, camera, N0, Nd0, dt, duration)
        res, extra = _run_closed_loop(dyn, ctrl, N0, Nd0, dt, nsteps, out_every, progress, observer)
    elif integrator == "rk4":
        res = _run_rk4(dyn, N0, Nd0, dt, nsteps, out_every, progress)
    else:
        t_out = dt * out_every * np.arange(1, nsteps // out_every + 1)
        cb = (lambda t: progress(min(1.0, t / duration), t)) if progress else None
        r = dop853(dyn, N0, Nd0, t_out, rtol=rtol, atol=atol, progress=cb,
                   max_steps=min(limits.MAX_RUN_STEPS, max(DOP853_MIN_STEPS, DOP853_STEPS_PER_DT * nsteps)))
        res = dataclasses.replace(
            r, t=np.concatenate([[0.0], r.t]), N_out=np.concatenate([N0[None], r.N_out]),
            Nd_out=np.concatenate([Nd0[None], r.Nd_out]),
            gamma_out=np.concatenate([dyn.string_force_densities(N0, Nd0)[None], r.gamma_out]))
    wall = time.perf_counter() - wall0
    traj = _trajectory(dyn, res.t, res.N_out, res.Nd_out, res.gamma_out)
    traj.extra = extra
    traj.status, traj.integrator, traj.dt, traj.duration = res.status, integrator, dt, float(duration)
    traj.steps, traj.evaluations, traj.wall_time_s, traj.warnings = res.steps, res.evaluations, wall, warnings
    traj = _cut_at_overflow(traj)
    traj.record_clearance(clearance)
    traj.camera = camera if control is not None else None
    if progress is not None:
        progress(1.0, float(traj.t[-1]))
    return traj


def camera_observer(dyn: Dynamics, ctrl: "Controller", camera: "CameraSettings | None", N0: np.ndarray,
                     Nd0: np.ndarray, dt: float, duration: float) -> "CameraObserver | None":
    """The camera between the state and the controller (None without a camera section): its rig framed on
    the manoeuvre (the start and where the objectives send the nodes), the plane held by the estimator when
    the run cannot leave it (``structures.vision.feedback.stays_planar``). The studio builds its runs' the
    same way (it calls this)."""
    if camera is None:
        return None
    from .vision.feedback import CameraObserver, check_camera_run, manoeuvre, stays_planar

    check_camera_run(camera, duration)
    return CameraObserver(dyn.structure, camera, N0, Nd0, dt, frame=manoeuvre(N0, ctrl.reference_nodes, duration),
                          planar=stays_planar(dyn.structure, dyn.W, N0, Nd0))


def _figures_finite(traj: Trajectory) -> np.ndarray:
    """(T,) True where every derived figure of a sample (tensions, energies, momenta) is a finite number
    (a state can be finite while they overflow: 1e200 m/s squared)."""
    ok = np.isfinite(traj.tension).all(axis=1) & np.isfinite(traj.bar_error) & np.isfinite(traj.kinetic)
    ok &= np.isfinite(traj.momentum).all(axis=1) & np.isfinite(traj.angular_momentum).all(axis=1)
    with np.errstate(over="ignore", invalid="ignore"):
        ok &= np.isfinite(traj.energy) & np.isfinite(traj.energy - traj.energy[0])  # the drift too
    return ok


def _cut_at_overflow(traj: Trajectory) -> Trajectory:
    """The trajectory up to the last sample whose figures are finite, status "diverged" when cut there (so
    that summary.json never holds an infinity); a StructureError when already the initial state overflows."""
    ok = _figures_finite(traj)
    if ok.all():
        return traj
    k = int(np.argmin(ok))
    t_cut = float(traj.t[k])
    if k == 0:
        s = traj.structure
        raise StructureError("initial state: its energy or momentum overflows (string stiffness up to "
                             f"{float(s.stiffness.max(initial=0.0)):.3g} N/m, velocities up to "
                             f"{float(np.abs(traj.Nd[0]).max()):.3g} m/s, coordinates up to "
                             f"{float(np.abs(traj.N[0]).max()):.3g} m)")
    for f in ("t", "N", "Nd", "gamma", "tension", "bar_error", "energy", "kinetic", "momentum", "angular_momentum"):
        setattr(traj, f, getattr(traj, f)[:k])
    traj.extra = _cut_extra(traj.extra, k)
    if traj.status == "ok":
        traj.status = f"diverged: the energy overflowed at t = {t_cut:.6g} s"
    return traj


def _cut_extra(extra: dict[str, np.ndarray], k: int) -> dict[str, np.ndarray]:
    """``extra`` up to sample k (excluded): per-sample arrays cut at k, the per-event rows of a group of
    :data:`_EVENT_ARRAYS` kept where their sample index is below k."""
    out = {name: v[:k] for name, v in extra.items()}
    for spec in _EVENT_ARRAYS.values():
        flat = [name for name, (dims, _) in spec.items() if dims[0] == "h" and name in extra]
        frame = next((extra[name] for name in flat if spec[name][1] == "sample"), None)
        if frame is not None:
            keep = frame < k
            out.update({name: extra[name][keep] for name in flat})
    return out


def _run_closed_loop(dyn: Dynamics, ctrl: "Controller", N0: np.ndarray, Nd0: np.ndarray, dt: float,
                     nsteps: int, out_every: int, progress: Callable[[float, float], None] | None,
                     observer: "CameraObserver | None" = None) -> tuple[StepResult, dict[str, np.ndarray]]:
    """Controller and RK4 step by step (a :class:`LiveRun`), keeping every out_every-th sample and the
    last state; the result's arrays start with sample 0 (t = 0)."""
    run = LiveRun(dyn, ctrl, N0, Nd0, dt, horizon=nsteps, keep_every=out_every, observer=observer)
    report = max(1, nsteps // 100) if progress is not None else nsteps  # 1 % steps for a progress bar
    while run.steps < nsteps and run.status == "ok":
        run.advance(min(report, nsteps - run.steps))
        if progress is not None:
            progress(run.steps / nsteps, run.steps * dt)
    run.finish()
    arr = run.arrays()
    result = StepResult(run.N, run.Nd, arr.pop("t"), arr.pop("N"), arr.pop("Nd"), arr.pop("gamma"),
                        run.status, run.steps, 4 * run.steps)
    return result, arr


_BLAS = ThreadpoolController()


@contextlib.contextmanager
def _single_threaded_blas():
    """The controller's matrices are small: threaded BLAS only adds hand-offs (and stalls badly when another
    process holds the other core: a 33 x 33 Cholesky solve took 3.6 ms instead of 20 us), so the closed
    loop runs with one BLAS thread. Floating-point warnings are silenced too: a run that blows up overflows
    on its way, and what it becomes is reported by its status ("diverged"), not by numpy's warnings."""
    with _BLAS.limit(limits=1, user_api="blas"), np.errstate(all="ignore"):
        yield


class LiveRun:
    """A run that grows step by step: the closed loop (or, with ``ctrl`` None, the free response) from
    (N0, N0'), for callers that watch it as it goes (the studio's simulation thread) and for
    :func:`simulate`. One thread owns it and calls :meth:`advance`; others may read the sample lists
    (``t``, ``N_samples`` ...) by index while it runs: they only grow, and ``t`` grows last, so the first
    ``len(t)`` entries of every list are complete.

    Sample m holds the state at t_m and the gamma applied from t_m on (so sample 0 is the initial state).
    A closed loop may keep only every ``keep_every``-th step (:meth:`finish` adds the last state); the
    controller still acts at every step. With ``horizon`` (steps) the run's size is checked up front
    (:func:`structures.limits.check_run_size` against ``budget`` bytes): an oversize run is a StructureError
    before anything is allocated, and the controller's references are tabulated once when they fit.

    A push (an external force the controller does not know of, as a hand on the structure) acts from the
    next step on: a spring pulling a free node (:meth:`set_pull`, the studio's drag) or, replayed, the rows
    of ``forces`` (S, 3, n) N, row i held over step i. Each is recorded; :meth:`arrays` then holds
    ``push_force`` (T, 3, n), the push held from each sample on, so ``forces=traj.extra["push_force"]``
    reproduces a pushed run.
    """

    CODES = {"solved": 0, "fallback": 1, "soft": 2}

    def __init__(self, dyn: Dynamics, ctrl: "Controller | None", N0: np.ndarray, Nd0: np.ndarray, dt: float,
                 horizon: int | None = None, keep_every: int = 1, budget: int = limits.MAX_RUN_BYTES,
                 forces: np.ndarray | None = None, observer: "CameraObserver | None" = None):
        self.dyn, self.ctrl, self.dt = dyn, ctrl, float(dt)
        #: camera feedback (:class:`structures.vision.feedback.CameraObserver`): the controller sees its
        #: estimate of the state, not the state; None: the exact state
        if observer is not None and ctrl is None:
            raise ValueError("LiveRun: camera feedback (an observer) needs a controller")
        self.observer = observer
        #: with an observer, per sample: the state the controller saw and the markers its estimate matched
        self.N_estimate: list[np.ndarray] = []
        self.Nd_estimate: list[np.ndarray] = []
        self.seen: list[np.ndarray] = []
        self._held: tuple[Any, np.ndarray | None] | None = None  # the controller's last (answer, rest lengths)
        #: (S, 3, n) N: a recorded push replayed, row i held over step i (a run's ``push_force``), or None
        self.forces = None if forces is None else push_schedule(forces, dyn.structure)
        #: the steps the replayed push acts over (its nonzero rows), increasing
        self._forced = None if self.forces is None else np.flatnonzero(self.forces.any(axis=(1, 2)))
        #: the spring pull acting now (:class:`Pull`; :meth:`set_pull`), read once per step by the owner
        self.pull: Pull | None = None
        #: the pushes applied: step i and its (3, n) force, N, held over that step (append-only lists,
        #: ``push_steps`` last, so the first ``len(push_steps)`` entries of both are complete)
        self.push_forces: list[np.ndarray] = []
        self.push_steps: list[int] = []
        if keep_every < 1 or (ctrl is None and keep_every != 1):
            raise ValueError("LiveRun: keep_every must be 1, or at least 1 for a closed loop")
        self.keep_every = int(keep_every)
        if horizon is not None:
            s = dyn.structure
            limits.check_run_size(horizon * self.dt, self.dt, self.keep_every, s.n, s.alpha, ctrl is not None,
                                  budget=budget, live=True, camera=observer is not None)
        self.N, self.Nd = np.array(N0, dtype=float), np.array(Nd0, dtype=float)
        self.status = "ok"
        self.steps = 0
        self.by_rest = ctrl is not None and ctrl.spec.actuation == "rest_length"
        if ctrl is not None and horizon is not None and \
                (horizon + 1) * _reference_bytes(ctrl) <= budget // 4:  # else evaluated step by step
            with np.errstate(all="ignore"):
                ctrl.precompute(self.dt * np.arange(horizon + 1))
        self.t: list[float] = []
        self.N_samples: list[np.ndarray] = []
        self.Nd_samples: list[np.ndarray] = []
        self.gamma: list[np.ndarray] = []
        self.gamma_command: list[np.ndarray] = []
        self.rest_length_command: list[np.ndarray] = []
        self.residual: list[float] = []
        self.solve_ms: list[float] = []
        self.assemble_ms: list[float] = []
        self.control_status: list[int] = []
        self.reference: list[np.ndarray] = []
        #: with avoidance, per sample: barrier rows, binding rows, yielded, lost, and (pairs, h, binding) rows
        self.avoids = ctrl is not None and ctrl.member_pairs is not None
        self.avoidance_rows: list[int] = []
        self.avoidance_binding: list[int] = []
        self.avoidance_yielded: list[bool] = []
        self.avoidance_lost: list[bool] = []
        self.avoidance_events: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
        self._unrecorded: dict[str, Any] | None = None
        with _single_threaded_blas():
            self._pending = self._sample()  # the controller's answer for the current state

    def _sample(self):
        """Take the current state (and, closed loop, the controller's answer there) and record it when the
        step is one to keep; returns what the next step needs: (gamma or None, rest lengths or None)."""
        t = self.steps * self.dt
        N, Nd = self.N, self.Nd
        if self.ctrl is None:
            self._unrecorded = {"N_samples": N, "Nd_samples": Nd, "gamma": self.dyn.string_force_densities(N, Nd)}
            self._record(t)
            return None, None
        ctrl, obs = self.ctrl, self.observer
        held = False
        if obs is None:
            Nc, Ndc = N, Nd
            cs = ctrl.step(t, N, Nd)
        else:  # camera feedback: the controller sees the estimate, at its rate; between updates its answer holds
            Nc, Ndc = obs.observe(t, N, Nd)
            held = not obs.control_due(t) and self._held is not None
            cs = self._held[0] if held else ctrl.step(t, Nc, Ndc)
        if not (np.isfinite(cs.residual) and np.all(np.isfinite(cs.gamma))):  # gains or targets far too large
            why = f"the controller's answer at t = {t:.6g} s is not finite (residual {cs.residual:.3g} m/s^2)"
            if self.steps == 0:
                raise StructureError(f"control: {why}; are the gains or targets sensible?")
            self.status = f"diverged: {why}"
            return None, None
        # the rest lengths that deliver the command (from the state the controller knows): needed now to
        # drive the strings by them; otherwise only the motor schedule of the record, computed when the arrays
        # are asked for (off the hot path)
        if held:
            rho = self._held[1]
        else:
            rho = ctrl.rest_lengths(Nc, Ndc, cs.gamma, self.dt) if self.by_rest else None
            if obs is not None:
                self._held = (cs, rho)
        self._unrecorded = {
            "N_samples": N, "Nd_samples": Nd, "gamma_command": cs.gamma, "rest_length_command": rho,
            "gamma": self.dyn.string_force_densities(N, Nd, rest_length=rho) if self.by_rest else cs.gamma,
            "reference": ctrl.reference_nodes(t), "residual": cs.residual,
            "solve_ms": 0.0 if held else cs.solve_ms, "assemble_ms": 0.0 if held else cs.assemble_ms,
            "control_status": self.CODES[cs.status]}
        if obs is not None:
            self._unrecorded.update(N_estimate=Nc, Nd_estimate=Ndc, seen=obs.seen.copy())
        if self.avoids:
            self._unrecorded.update(_avoidance_record(cs))
        if self.steps % self.keep_every == 0:
            self._record(t)
        return (None, rho) if self.by_rest else (cs.gamma, None)

    def _record(self, t: float) -> None:
        """Append the sample taken last to the lists (``t`` last: readers count the samples by len(t))."""
        for name, value in self._unrecorded.items():
            getattr(self, name).append(value)
        self._unrecorded = None
        self.t.append(t)

    def finish(self) -> None:
        """Record the current state if it is not yet (a closed loop keeping every k-th step ends off the grid)."""
        if self._unrecorded is not None:
            self._record(self.steps * self.dt)

    def advance(self, nsteps: int) -> int:
        """Take up to nsteps steps (stops early when the run diverges); returns the steps taken."""
        with _single_threaded_blas():
            return self._advance(nsteps)

    def _advance(self, nsteps: int) -> int:
        taken = 0
        while taken < nsteps and self.status == "ok":
            F = self._push_force()
            dyn = self.dyn if F is None else with_push(self.dyn, F)
            if self.ctrl is None:  # free response: unpushed steps in one compiled batch, a pushed one alone
                batch = 1 if F is not None else min(nsteps - taken, self._unforced_steps())
                r = rk4(dyn, self.N, self.Nd, self.dt, batch, t0=self.steps * self.dt)
                for i in range(len(r.t)):
                    self.steps += 1
                    self.N_samples.append(r.N_out[i])
                    self.Nd_samples.append(r.Nd_out[i])
                    self.gamma.append(r.gamma_out[i])
                    self.t.append(self.steps * self.dt)
                taken += r.steps
                self.N, self.Nd = r.N, r.Nd
                self.status = r.status
                if not r.steps:
                    break
                continue
            if F is None and self._compiled_loop() is not None:  # unpushed steps in compiled batches
                done = self._advance_compiled(min(nsteps - taken, self._unforced_steps()))
                taken += done
                if done:
                    continue
            gamma, rho = self._pending
            r = rk4(dyn, self.N, self.Nd, self.dt, 1, gamma=gamma, rest_length=rho)
            if r.status != "ok":
                self.status = r.status
                break
            self.N, self.Nd = r.N, r.Nd
            self.steps += 1
            taken += 1
            self._pending = self._sample()
        return taken

    def _compiled_loop(self) -> "FastLoop | None":
        """The compiled closed loop (:class:`structures.fastloop.FastLoop`) when it covers this run (after the
        first step's answer, which sets the warm start), built on first use; None: the Python path."""
        if not hasattr(self, "_fast"):
            from .fastloop import FastLoop, uncovered

            ctrl = self.ctrl
            covered = self.observer is None and len(ctrl.warm_start) == ctrl.m and uncovered(ctrl, self.dt) is None
            self._fast = FastLoop(self.dyn, ctrl, self.dt) if covered else None
        return self._fast

    #: why a run with camera feedback takes the Python path (:meth:`python_path_reason`)
    CAMERA_UNCOVERED = "camera feedback (frames, the estimator and held answers run in Python)"

    def python_path_reason(self) -> str | None:
        """Why this closed loop is not the compiled one, in one line (:func:`structures.fastloop.uncovered`,
        or camera feedback: the kernel cannot take the camera's frames and estimator); None when covered."""
        if self.ctrl is None:
            return None
        if self.observer is not None:
            return self.CAMERA_UNCOVERED
        from .fastloop import uncovered

        return uncovered(self.ctrl, self.dt)

    def _advance_compiled(self, nsteps: int) -> int:
        """Up to nsteps unpushed closed-loop steps in one compiled batch, recorded as the Python path records
        them (a state whose answer the batch hands back gets it from :meth:`_sample`); returns the steps
        taken (0: the next step is the Python path's). A sample's solve_ms is the batch's wall time per step
        (the controller and the RK4 step: the kernel cannot time its parts), its assemble_ms 0."""
        from .fastloop import LOOP_HANDBACK

        b = self._fast.run(self.N, self.Nd, self._pending[0], self.steps, nsteps, self.keep_every)
        if not b.steps:
            return 0
        ms, keep = b.wall_s * 1e3 / b.steps, self.keep_every
        first = (self.steps // keep + 1) * keep  # the first kept step of the batch
        Ns, Nds, gs, rs = b.samples
        for name, values in self._compiled_entries(first + keep * np.arange(len(rs)), Ns, Nds, gs, rs, ms).items():
            getattr(self, name).extend(values)
        self.t.extend((first + w * keep) * self.dt for w in range(len(rs)))  # t last: readers count len(t)
        self.N, self.Nd, self.steps = b.N, b.Nd, self.steps + b.steps
        if b.code == LOOP_HANDBACK:
            if b.newton_exhausted:  # the same Newton from the same warm start would only fail again
                self.ctrl.skip_newton()
            self._pending = self._sample()
        else:
            self._pending = (b.gamma, None)
            if self.steps % keep:
                one = self._compiled_entries(np.array([self.steps]), b.N[None], b.Nd[None], b.gamma[None],
                                             np.array([b.residual]), ms)
                self._unrecorded = {name: values[0] for name, values in one.items()}
        return b.steps

    def _compiled_entries(self, steps: np.ndarray, N: np.ndarray, Nd: np.ndarray, gamma: np.ndarray,
                          residual: np.ndarray, ms: float) -> dict[str, list[Any]]:
        """The sample lists' entries of the compiled steps ``steps`` (w,) from their states N, Nd (w, 3, n) m,
        m/s, answers gamma (w, alpha) N/m and residuals (w,) m/s^2, as :meth:`_sample` records a solved step:
        the references gathered from the packed tables for all w at once, the rest lengths left to
        :meth:`arrays` (the motor schedule of the whole run in one call)."""
        w = len(steps)
        commands = list(gamma)
        return {"N_samples": list(N), "Nd_samples": list(Nd), "gamma_command": commands,
                "rest_length_command": [None] * w, "gamma": commands,
                "reference": list(self._fast.reference_nodes(steps)), "residual": residual.tolist(),
                "solve_ms": [ms] * w, "assemble_ms": [0.0] * w, "control_status": [self.CODES["solved"]] * w}

    # -- pushes (the studio's spring drag; a recorded push replayed) ----------------------------------------
    def set_pull(self, pull: "Pull | None") -> None:
        """Pull a free node with a spring from the next step on (None: let go); StructureError naming the
        node when it is not one of the structure's free nodes. Any thread may call it."""
        s = self.dyn.structure
        if pull is not None and not (0 <= pull.node < s.n and not s.pinned_mask[pull.node]):
            what = node_ref(pull.node, s.labels) if 0 <= pull.node < s.n else f"node index {pull.node}"
            raise StructureError(f"push: {what} is {'pinned' if 0 <= pull.node < s.n else 'not in the design'}; "
                                 "pull a free node")
        self.pull = pull

    def _push_force(self) -> np.ndarray | None:
        """(3, n) the push held over the coming step, N (the replayed row plus the pull at the current
        state), recorded; None when nothing pushes."""
        F = None
        if self.forces is not None and self.steps < len(self.forces) and self.forces[self.steps].any():
            F = self.forces[self.steps].copy()
        pull = self.pull
        if pull is not None:
            P = pull.force(self.N)
            F = P if F is None else F + P
        if F is not None:
            self.push_forces.append(F)
            self.push_steps.append(self.steps)
        return F

    def _unforced_steps(self) -> int:
        """Steps from now to the next replayed push (a large number when none is left)."""
        if self._forced is None:
            return limits.MAX_RUN_STEPS
        i = int(np.searchsorted(self._forced, self.steps))
        return int(self._forced[i]) - self.steps if i < len(self._forced) else limits.MAX_RUN_STEPS

    def push_at(self, m: int) -> np.ndarray | None:
        """(3, n) the push held from sample ``m`` on, N, or None when there was none."""
        k = len(self.push_steps)
        step = m * self.keep_every
        i = bisect.bisect_left(self.push_steps, step, 0, k)
        return self.push_forces[i] if i < k and self.push_steps[i] == step else None

    def _push_samples(self, T: int) -> np.ndarray:
        """(T, 3, n) the push held from each sample on, N (zero where there was none)."""
        s = self.dyn.structure
        out = np.zeros((T, 3, s.n))
        k = len(self.push_steps)
        for step, F in zip(self.push_steps[:k], self.push_forces[:k]):
            if step % self.keep_every == 0 and step // self.keep_every < T:
                out[step // self.keep_every] = F
        return out

    def arrays(self) -> dict[str, np.ndarray]:
        """The samples so far as arrays: t (T,), N, Nd (T, 3, n), gamma (T, alpha) and, closed loop,
        residual, solve_ms, assemble_ms, control_status, gamma_command, rest_length_command, reference."""
        s = self.dyn.structure
        T = len(self.t)
        out = {"t": np.array(self.t[:T]), "N": np.array(self.N_samples[:T]).reshape(-1, 3, s.n),
               "Nd": np.array(self.Nd_samples[:T]).reshape(-1, 3, s.n),
               "gamma": np.array(self.gamma[:T]).reshape(T, s.alpha)}
        if self.ctrl is not None:
            command = np.array(self.gamma_command[:T]).reshape(T, s.alpha)
            out.update(residual=np.array(self.residual[:T]), solve_ms=np.array(self.solve_ms[:T]),
                       assemble_ms=np.array(self.assemble_ms[:T]),
                       control_status=np.array(self.control_status[:T], dtype=np.int8), gamma_command=command,
                       rest_length_command=self._rest_length_schedule(out["N"], out["Nd"], command),
                       reference=np.array(self.reference[:T]).reshape(-1, 3, s.n))
        if self.avoids:
            out.update(self._avoidance_arrays(T))
        if self.push_steps:
            out["push_force"] = self._push_samples(T)
        if self.observer is not None:  # what the controller saw per sample, and the camera's frames
            out.update(N_estimate=np.array(self.N_estimate[:T]).reshape(-1, 3, s.n),
                       Nd_estimate=np.array(self.Nd_estimate[:T]).reshape(-1, 3, s.n),
                       seen=np.array(self.seen[:T], dtype=bool).reshape(-1, s.n),
                       **self.observer.frame_arrays(out["t"]))
        return out

    def _rest_length_schedule(self, N: np.ndarray, Nd: np.ndarray, command: np.ndarray) -> np.ndarray:
        """(T, alpha) the rest lengths that deliver each sample's command, m, from the samples' arrays N, Nd
        (T, 3, n) m, m/s and commands (T, alpha) N/m (:meth:`arrays`): those the strings were driven by
        (actuation "rest_length"), else the motor schedule computed for all samples in one call
        (``Controller.rest_lengths`` over samples: each row what the sample alone gives)."""
        T = len(command)
        driven = [m for m, rho in enumerate(self.rest_length_command[:T]) if rho is not None]
        if not driven:  # the motor schedule of every sample: the arrays as they are, no gathered copies
            return self.ctrl.rest_lengths(N, Nd, command, self.dt)
        out = np.empty((T, self.dyn.structure.alpha))
        out[driven] = [self.rest_length_command[m] for m in driven]
        todo = np.setdiff1d(np.arange(T), driven)
        if len(todo):
            out[todo] = self.ctrl.rest_lengths(N[todo], Nd[todo], command[todo], self.dt)
        return out

    def _avoidance_arrays(self, T: int) -> dict[str, np.ndarray]:
        """The avoidance record of the first T samples: per sample avoidance_rows, avoidance_binding (int32),
        avoidance_yielded, avoidance_lost (bool); per barrier row avoidance_frame (h,), avoidance_pair
        (h, 2) (members, bars first; GROUND for the ground), avoidance_h (h,) m, avoidance_bound (h,) bool."""
        events = self.avoidance_events[:T]
        frame = np.concatenate([np.full(len(e[1]), f, np.int64) for f, e in enumerate(events)] + [np.zeros(0, np.int64)])
        cat = lambda i, empty: np.concatenate([e[i] for e in events] + [empty])
        return {"avoidance_rows": np.array(self.avoidance_rows[:T], dtype=np.int32),
                "avoidance_binding": np.array(self.avoidance_binding[:T], dtype=np.int32),
                "avoidance_yielded": np.array(self.avoidance_yielded[:T], dtype=bool),
                "avoidance_lost": np.array(self.avoidance_lost[:T], dtype=bool),
                "avoidance_frame": frame, "avoidance_pair": cat(0, np.zeros((0, 2), np.int64)).reshape(-1, 2),
                "avoidance_h": cat(1, np.zeros(0)), "avoidance_bound": cat(2, np.zeros(0, bool)).astype(bool)}

    def trajectory(self, clearance: ClearanceSettings | None = None) -> Trajectory:
        """The run so far as a :class:`Trajectory` (derived figures included; the members' clearance
        measured with ``clearance``, a scenario's section, None: the defaults, as :func:`simulate` does)."""
        arr = self.arrays()
        traj = _trajectory(self.dyn, arr["t"], arr["N"], arr["Nd"], arr["gamma"])
        traj.extra = {k: v for k, v in arr.items() if k not in ("t", "N", "Nd", "gamma")}
        traj.status, traj.dt, traj.steps, traj.evaluations = self.status, self.dt, self.steps, 4 * self.steps
        traj.duration = self.steps * self.dt
        traj.record_clearance(clearance)
        traj.camera = None if self.observer is None else self.observer.settings  # summary.json's camera block
        return traj


def _avoidance_record(cs: "ControlStep") -> dict[str, Any]:
    """One sample's avoidance entries (LiveRun's lists of the same names) from the controller's step."""
    av = cs.avoidance
    if av is None:
        empty = (np.zeros((0, 2), np.int64), np.zeros(0), np.zeros(0, bool))
        return {"avoidance_rows": 0, "avoidance_binding": 0, "avoidance_yielded": False, "avoidance_lost": False,
                "avoidance_events": empty}
    b = av.barrier
    return {"avoidance_rows": b.rows, "avoidance_binding": int(av.binding.sum()), "avoidance_yielded": av.yielded,
            "avoidance_lost": av.lost, "avoidance_events": (b.pairs, b.h, av.binding)}


@dataclasses.dataclass(frozen=True)
class Pull:
    """A spring pulling free node ``node`` (0-based) towards ``anchor`` (3,), m, with stiffness ``k``, N/m:
    the external force F = k (anchor - x_node) on that node alone (the perturbation of MuJoCo's viewer),
    evaluated at the start of each step and held over it (zero-order hold, as the controller's gamma)."""

    node: int
    anchor: np.ndarray
    k: float

    def __post_init__(self) -> None:
        a = np.asarray(self.anchor, dtype=float)
        if a.shape != (3,) or not np.all(np.isfinite(a)):
            raise StructureError(f"push: the anchor must be 3 finite coordinates (m), got {a.tolist()}")
        if not (np.isfinite(self.k) and self.k > 0):
            raise StructureError(f"push: the stiffness must be a positive number of N/m, got {self.k}")
        object.__setattr__(self, "anchor", a)

    def force(self, N: np.ndarray) -> np.ndarray:
        """(3, n) the spring's force at node positions N (3, n), N."""
        F = np.zeros_like(N)
        F[:, self.node] = self.k * (self.anchor - N[:, self.node])
        return F


def push_schedule(forces: np.ndarray, s: Structure) -> np.ndarray:
    """``forces`` checked as a push to replay: (S, 3, n) finite newtons (a run's ``push_force``)."""
    F = np.asarray(forces, dtype=float)
    if F.ndim != 3 or F.shape[1:] != (3, s.n):
        raise StructureError(f"push_force: expected (steps, 3, {s.n}) node forces, got shape {F.shape}")
    if not np.all(np.isfinite(F)):
        raise StructureError("push_force: must be finite numbers (N)")
    return F


def with_push(dyn: Dynamics, F: np.ndarray) -> Dynamics:
    """``dyn`` with the push F (3, n), N, added to its external forces W (pinned nodes' share dropped, as
    :class:`Dynamics` drops a load on a support); a shallow copy: the kernels' tables are shared."""
    pushed = copy.copy(dyn)
    W = dyn.W + F
    W[:, dyn.structure.pinned_mask] = 0.0
    pushed.W = np.ascontiguousarray(W)
    return pushed


def _reference_bytes(ctrl: "Controller") -> int:
    """Bytes the controller's tabulated references take per time step (Ybar, Ybar', Ybar'' of each objective)."""
    return 3 * 8 * sum(len(o.nodes) * len(o.axes) for o in ctrl.spec.objectives)


def _run_rk4(dyn: Dynamics, N0: np.ndarray, Nd0: np.ndarray, dt: float, nsteps: int, out_every: int,
             progress: Callable[[float, float], None] | None) -> StepResult:
    """RK4 in chunks of whole output intervals (progress is reported between chunks), recording straight
    into arrays allocated once for the samples kept; the result's arrays start with sample 0 (t = 0)."""
    s = dyn.structure
    m = nsteps // out_every + 1
    N_all, Nd_all, g_all = np.empty((m, 3, s.n)), np.empty((m, 3, s.n)), np.empty((m, s.alpha))
    N_all[0], Nd_all[0], g_all[0] = N0, Nd0, dyn.string_force_densities(N0, Nd0)
    chunk = max(out_every, (nsteps // 100) // out_every * out_every) if progress else nsteps
    N, Nd = N0, Nd0
    done = written = evaluations = 0
    status = "ok"
    while done < nsteps:
        r = rk4(dyn, N, Nd, dt, min(chunk, nsteps - done), t0=done * dt, out_every=out_every,
                out=(N_all[1 + written:], Nd_all[1 + written:], g_all[1 + written:]))
        written += len(r.t)
        done += r.steps
        evaluations += r.evaluations
        N, Nd, status = r.N, r.Nd, r.status
        if status != "ok":
            break
        if progress is not None:
            progress(done / nsteps, done * dt)
    k = written + 1
    return StepResult(N, Nd, dt * out_every * np.arange(k), N_all[:k], Nd_all[:k], g_all[:k], status, done,
                      evaluations)


#: samples per block when the derived figures are computed (keeps the temporaries small on long runs)
_BLOCK = 256


def _trajectory(dyn: Dynamics, t: np.ndarray, N: np.ndarray, Nd: np.ndarray, gamma: np.ndarray) -> Trajectory:
    """Derived per-sample figures: tensions, bar-length error, energy and momenta, computed a block of
    samples at a time (the temporaries stay a few MB whatever the run's length)."""
    s = dyn.structure
    T = len(t)
    tension, bar_error = np.empty((T, s.alpha)), np.zeros(T)
    kinetic, potential = np.empty(T), np.empty(T)
    momentum, ang = np.empty((T, 3)), np.empty((T, 3))
    act = s.active_bars if s.beta else np.zeros(0, dtype=np.int64)
    M = s.mass_matrix_sparse
    with np.errstate(over="ignore", invalid="ignore"):  # a run that blew up: its figures may overflow
        for a in range(0, T, _BLOCK):
            b = min(T, a + _BLOCK)
            Nb, Ndb = N[a:b], Nd[a:b]
            tension[a:b] = strings.tensions(s, Nb, gamma[a:b])
            if len(act):
                Bv = Nb[:, :, s.bars[act, 1]] - Nb[:, :, s.bars[act, 0]]
                bar_error[a:b] = np.abs(column_norms(Bv) - s.bar_lengths[act]).max(axis=1)
            P = (M @ Ndb.reshape(-1, s.n).T).T.reshape(Ndb.shape)  # (block, 3, n): N' M (M symmetric)
            kinetic[a:b], potential[a:b] = dyn.energy(Nb, Ndb)
            momentum[a:b] = P.sum(axis=2)
            ang[a:b] = np.cross(np.moveaxis(Nb, 1, 2), np.moveaxis(P, 1, 2)).sum(axis=1)
    return Trajectory(structure=s, t=t, N=N, Nd=Nd, gamma=gamma, tension=tension, bar_error=bar_error,
                      energy=kinetic + potential, kinetic=kinetic, momentum=momentum, angular_momentum=ang,
                      gravity=dyn.gravity)
