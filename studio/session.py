"""One browser tab's studio: its design (with undo history and autosave), its objectives, its simulation
thread and its playback. The physics is all in ``structures``; this module holds state and threads.

Threads: GUI callbacks (viser's thread pool) change the design or post commands; one simulation thread
owns the running :class:`~structures.simulate.LiveRun` and grows it ahead of the playback; one playback
thread draws the frame at the playback time, 30 times a second. They share state under ``self.lock``.
"""

from __future__ import annotations

import copy
import dataclasses
import hashlib
import json
import secrets
import threading
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from structures import formats, limits, presets, statics, strings
from structures.collisions import Clearance, ClearanceSettings, MemberPairs, clearance
from structures.dynamics import Dynamics
from structures.export.colors import drawn_span, tension_range
from structures.fileio import atomic_write_text
from structures.model import DEFAULT_DAMPING, DEFAULT_STIFFNESS, Structure, StructureError
from structures.simulate import LiveRun, Trajectory, initial_state

from .contacts import ContactEvent, ContactLog
from .overlays import ContactMarks, ContactOverlay, contact_marks
from .scene import MemberColors, StructureView
from .text import length_text

__all__ = ["Session", "Autosaved", "default_design", "read_autosaves", "prune_autosaves", "run_settings_of",
           "AUTOSAVE", "AUTOSAVE_DIR", "SCENARIO_FIELDS"]

AUTOSAVE = "autosave.json"  # the one shared autosave of earlier versions: still offered for restore
AUTOSAVE_DIR = "autosave"  # one file per session (tab) in here: <session id>.json
KEEP_AUTOSAVES = 10  # the newest autosaves kept; older ones are deleted when a tab saves
OFFER_AUTOSAVES = 5  # offered for restore at a start, newest first
FPS = 30.0
SPEEDS = (0.1, 0.25, 0.5, 1.0, 2.0, 4.0)
SIM_POLL_S = 0.01  # s: how long the simulation thread waits when it has nothing to do
#: s: while the push tool is on, the run is computed at most this far ahead of the frame shown, so that a
#: push acts at the time the user sees (as in MuJoCo's viewer, where the physics runs at the display's pace)
PUSH_LEAD_S = 0.1
PUSH_HZ = 1.0  # Hz: the push spring's default stiffness makes the design's whole mass ring at this frequency


def arm_control(x1: float = 7.0, T: float = 3.0, hold: float = 2.0, psi: float = 20.0,
                theta: float = 30.0) -> dict[str, Any]:
    """The Section 4.3 deployment objective, as a scenario's control section: every free node's x follows
    the kinematic deployment model (:class:`structures.trajectories.DeploymentModel`) while the end node goes
    to ``x1`` (m) in ``T`` s (half-cosine), then holds ``hold`` s; gains ``psi`` (1/s) and ``theta`` (1/s^2)
    of Eq. 3.8 (the arm's 20 and 30 by default). The thesis's arm deploys to x1 = 7 m; for other designs see
    :func:`studio.panels.objectives.deployment_default_x1`."""
    return {"objectives": [{"kind": "position", "nodes": "free", "axes": "x", "psi": psi, "theta": theta,
                            "trajectory": {"type": "deployment", "profile": "half-cosine", "x1": x1,
                                           "duration": T, "hold": hold}}],
            "feedforward": True}


Design = tuple[Structure, dict[str, Any] | None, dict[str, Any]]  # (structure, control, run settings)

#: A scenario's fields a Session keeps in its run settings besides duration, dt and closed_loop (the
#: structure and the control section are kept apart). Absent (or None) means the format's default: at rest
#: at the reference shape, no gravity, no loads, rk4, the default tolerances, no name or description, no
#: camera feedback (the ``camera`` section, written only with the objectives: it acts through the controller).
SCENARIO_FIELDS = ("initial_nodes", "initial_velocities", "gravity", "external_forces", "integrator", "rtol",
                   "atol", "output_dt", "name", "description", "clearance", "camera")
_DEFAULTS = {"integrator": formats.DEFAULT_INTEGRATOR, "rtol": formats.DEFAULT_RTOL,
             "atol": formats.DEFAULT_ATOL, "name": "", "description": "", "clearance": ClearanceSettings()}
#: The fields tied to the structure's nodes: dropped when an edit leaves them invalid for the new design.
_STATE_FIELDS = ("initial_nodes", "initial_velocities", "external_forces")


def tracking_error(N: np.ndarray, reference: np.ndarray) -> float:
    """The largest |N - Ybar| over the coordinates a sample's reference (3, n) m sets (NaN elsewhere), m;
    0 when it sets none (the studio's "tracking error" of a frame: the plot's and the status line's)."""
    m = np.isfinite(reference)
    return float(np.abs(N[m] - reference[m]).max()) if m.any() else 0.0


def _observer(sc: formats.Scenario, dyn: Dynamics, ctrl, N0: np.ndarray, Nd0: np.ndarray):
    """The stereo camera the run's controller sees the state through (the scenario's ``camera`` section,
    built by ``structures.simulate.camera_observer`` as ``tensegrity simulate`` builds it), or None."""
    if sc.camera is None or ctrl is None:
        return None
    from structures.simulate import camera_observer

    return camera_observer(dyn, ctrl, sc.camera, N0, Nd0, sc.dt, sc.duration)


def run_settings_of(sc: formats.Scenario) -> dict[str, Any]:
    """A scenario's run settings as a Session keeps them: duration (s), dt (s), closed_loop and every field of
    :data:`SCENARIO_FIELDS` that differs from the format's default (node matrices (3, n) read-only)."""
    run: dict[str, Any] = {"duration": sc.duration, "dt": sc.dt, "closed_loop": sc.control is not None}
    for f in SCENARIO_FIELDS:
        v = getattr(sc, f)
        if v is not None and not (f in _DEFAULTS and v == _DEFAULTS[f]):
            run[f] = v
    return run


def _deployed_shape(s: Structure, ref: np.ndarray) -> np.ndarray:
    """(3, n) the kinematic deployment model's shape (:class:`structures.trajectories.DeploymentModel`, Sec.
    4.3) with the end node at the x that ``ref`` (3, n) targets: what a deployment objective, which sets only
    the x of the nodes, leads the whole design to."""
    from structures.trajectories import DeploymentModel

    model = DeploymentModel(s)
    x = float(ref[0, model.end_node])
    return model.nodes(model.theta_from_end_x(min(max(x, 0.0), model.span_max)))


def renumber_nodes(control: dict[str, Any] | None, run: dict[str, Any], perm: np.ndarray
                   ) -> tuple[dict[str, Any] | None, dict[str, Any]]:
    """The objectives and run settings of a design whose nodes are renumbered (old node i is new node
    ``perm[i]``): explicit node lists remapped (selectors such as "free" stay), the scenario's (3, n) node
    fields' columns moved. StructureError for a per-string control field (``gamma_ref``, ``bounds``), whose
    strings this cannot follow."""
    perm = np.asarray(perm, dtype=int)
    out = copy.deepcopy(control)
    if out:
        for key, value in (("gamma_ref", out.get("gamma_ref")), *(out.get("bounds") or {}).items()):
            if isinstance(value, list):
                raise StructureError(f"control.{key}: a per-string list cannot follow the renumbering; set one "
                                     "value for every string first")
        for o in out.get("objectives", []):
            if isinstance(o, dict) and isinstance(o.get("nodes"), list):
                o["nodes"] = [int(perm[int(i)]) for i in o["nodes"]]
    moved = dict(run)
    for f in _STATE_FIELDS:
        v = run.get(f)
        if v is not None and np.shape(v) == (3, len(perm)):
            arr = np.empty((3, len(perm)))
            arr[:, perm] = np.asarray(v, dtype=float)
            moved[f] = arr
    return out, moved




def _scenario_part(run: dict[str, Any]) -> dict[str, Any]:
    """The :data:`SCENARIO_FIELDS` set in ``run`` (what undo and redo restore with a design)."""
    return {f: run[f] for f in SCENARIO_FIELDS if run.get(f) is not None}


def with_string(s: Structure, a: int, b: int) -> Structure:
    """``s`` with a string from node a to node b (0-based), tension-free at its current length (rest length =
    length, m), of the design's mean stiffness (N/m; the default without strings) and no damping."""
    L = float(np.linalg.norm(s.N[:, b] - s.N[:, a]))
    return s.replace(strings=np.vstack([s.strings, [[a, b]]]),
                     stiffness=np.append(s.stiffness, s.stiffness.mean() if s.alpha else DEFAULT_STIFFNESS),
                     damping=np.append(s.damping, DEFAULT_DAMPING), rest_length=np.append(s.rest_length, L))


def with_new_nodes(s: Structure, points: np.ndarray, pinned: bool, node_mass: float = 0.0,
                   string_from: Sequence[int | None] = ()) -> Structure:
    """``s`` with nodes appended at ``points`` (k, 3), m: pinned, or free with a point mass ``node_mass`` (kg;
    a free node in no bar needs one); new node i gets a string from node ``string_from[i]`` when that is not
    None (:func:`with_string`). New labels continue the thesis's n1.. (a label already taken gets primes)."""
    P = np.asarray(points, dtype=float).reshape(-1, 3)
    n, k = s.n, len(P)
    labels: list[str] = list(s.labels)
    for i in range(n, n + k):
        label = f"n{i + 1}"
        while label in labels:
            label += "'"
        labels.append(label)
    masses = np.zeros(n) if s.node_mass is None else np.asarray(s.node_mass, dtype=float)
    out = s.replace(N=np.hstack([s.N, P.T]), labels=tuple(labels),
                    node_mass=np.append(masses, np.full(k, 0.0 if pinned else float(node_mass))),
                    pinned=tuple(sorted(set(s.pinned) | (set(range(n, n + k)) if pinned else set()))))
    for i, a in enumerate(string_from):
        if a is not None:
            out = with_string(out, int(a), n + i)
    return out


def grow_node_fields(run: dict[str, Any], points: np.ndarray) -> dict[str, Any]:
    """The run settings of a design given new nodes at ``points`` (k, 3), m: the scenario's (3, n) node
    fields grow by them (initial positions at the points, at rest, unloaded)."""
    P = np.asarray(points, dtype=float).reshape(-1, 3)
    grown = dict(run)
    for f, new in (("initial_nodes", P.T), ("initial_velocities", np.zeros((3, len(P)))),
                   ("external_forces", np.zeros((3, len(P))))):
        if run.get(f) is not None:
            grown[f] = np.hstack([np.asarray(run[f], dtype=float), new])
    return grown


def _kept_value(field: str, v: Any) -> Any:
    """A run setting as kept: the node matrices and gravity as read-only float arrays (an undo snapshot
    shares them; StructureError naming ``field`` when they are not numbers), anything else as given."""
    if field not in ("gravity", *_STATE_FIELDS):
        return v
    try:
        a = np.array(v, dtype=float)
    except (TypeError, ValueError):
        raise StructureError(f"{field}: expected numbers, got {str(v)[:40]!r}") from None
    a.flags.writeable = False
    return a


def _same_value(a: Any, b: Any) -> bool:
    """Whether two run settings are equal (arrays by shape and values; None only equals None)."""
    if a is None or b is None:
        return a is b
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return np.shape(a) == np.shape(b) and bool(np.array_equal(a, b))
    return bool(a == b)


@dataclasses.dataclass(frozen=True)
class Autosaved:
    """A design found among the workspace's autosaves: the design, its file, size (bytes) and when it was
    saved (seconds since the epoch)."""

    path: Path
    design: Design
    size: int
    mtime: float


def _autosave_files(workspace: Path) -> list[Path]:
    """The workspace's autosave files (the per-session ones and the old shared one), newest first."""
    folder = workspace / AUTOSAVE_DIR
    paths = [p for p in folder.glob("*.json") if not p.name.startswith(".")] if folder.is_dir() else []
    paths += [workspace / AUTOSAVE] if (workspace / AUTOSAVE).is_file() else []

    def mtime(p: Path) -> float:
        try:
            return p.stat().st_mtime
        except OSError:
            return 0.0

    return sorted(paths, key=mtime, reverse=True)


def read_autosaves(workspace: str | Path, most: int = OFFER_AUTOSAVES) -> list[Autosaved]:
    """The newest ``most`` distinct designs autosaved in ``workspace`` (identical files count once; broken
    or unreadable ones are skipped), newest first."""
    out: list[Autosaved] = []
    seen: set[bytes] = set()
    for path in _autosave_files(Path(workspace)):
        if len(out) >= most:
            break
        try:
            st = path.stat()
            data = limits.read_bounded(path, limits.MAX_JSON_BYTES, path.name)
            digest = hashlib.sha256(data).digest()
            if digest in seen:
                continue
            # an autosave holds its structure inline: it may name no file
            sc = formats.scenario_from_dict(limits.parse_json(data, path.name), path.parent, path.name,
                                            structure_files={})
        except (OSError, StructureError):
            continue
        seen.add(digest)
        out.append(Autosaved(path, (sc.structure, sc.control, run_settings_of(sc)), st.st_size, st.st_mtime))
    return out


def prune_autosaves(workspace: str | Path, keep: int = KEEP_AUTOSAVES) -> None:
    """Delete all but the newest ``keep`` per-session autosaves (temporary files left by killed writes are
    swept by :func:`structures.fileio.atomic_path` on the next write)."""
    folder = Path(workspace) / AUTOSAVE_DIR
    if not folder.is_dir():
        return
    for p in _autosave_files(Path(workspace)):
        if p.parent == folder:
            keep -= 1
            if keep < 0:
                p.unlink(missing_ok=True)


def default_design() -> tuple[Structure, dict[str, Any], dict[str, Any]]:
    """The T2D1 arm, stowed, with its deployment objective ready to run: (structure, control, run)."""
    return presets.build("t2d1-arm"), arm_control(), {"duration": 5.0, "dt": 0.01, "closed_loop": True}


class Session:
    """A tab: its design, edits, objectives, simulation and playback (see the module doc).

    ``notify(title, body, error)`` shows a message in the tab; ``on_change()`` is called (from any thread)
    when the GUI should refresh its read-outs. Both are set by the app.
    """

    def __init__(self, scene, workspace: Path, structure: Structure | None = None,
                 control: dict[str, Any] | None = None, run: dict[str, Any] | None = None):
        s0, c0, r0 = default_design()
        self.lock = threading.RLock()
        self.workspace = Path(workspace)
        self.session_id = f"{time.strftime('%Y%m%d-%H%M%S')}-{secrets.token_hex(4)}"
        self.autosave_path = self.workspace / AUTOSAVE_DIR / f"{self.session_id}.json"  # this tab's alone
        self.structure: Structure = structure if structure is not None else s0
        self.control: dict[str, Any] | None = copy.deepcopy(control if structure is not None else c0)
        self.run_settings: dict[str, Any] = dict(r0 | (run or {}))
        # undo and redo: (structure, control, the scenario's fields of the run settings) before each change
        self.history: list[tuple[Structure, Any, dict[str, Any]]] = []
        self.future: list[tuple[Structure, Any, dict[str, Any]]] = []
        self.selected_nodes: list[int] = []
        self.selected_bars: list[int] = []
        self.selected_strings: list[int] = []
        self.edit_mode = False
        self.view = StructureView(scene)
        self.notify: Callable[[str, str, bool], None] = lambda title, body, error: None
        self.on_change: Callable[[], None] = lambda: None
        #: called (under the lock, on the thread that made the change) after every change of the design or
        #: its objectives (edit, preset, file, undo, redo): panels drop or refresh what belonged to the old one
        self.design_listeners: list[Callable[[], None]] = []
        self.design_version = 0  # counts those changes: work begun on an older design is stale
        #: called (before it is drawn) when the tab is about to show its run: Run, play, a seek, a frame step;
        #: a panel that hides the design for a view of its own (the sweep board) gives the design view back
        self.show_listeners: list[Callable[[], None]] = []
        # simulation
        self.live: LiveRun | None = None
        self.horizon = 0
        self.computing = False
        self.playing = False
        self.play_t = 0.0
        self.speed = 1.0
        self.vmax = 1.0
        self.sim_status = "idle"
        self.last_error = ""
        self._wall_rate = 0.0
        self._stop = threading.Event()
        self._sim_thread = threading.Thread(target=self._simulate_loop, name="tensegrity-sim", daemon=True)
        self._play_thread = threading.Thread(target=self._playback_loop, name="tensegrity-play", daemon=True)
        self.frame_ms = 0.0  # server-side cost of the last frame update
        self.loop = False  # playback starts again at t = 0 when it reaches the end of a finished run
        #: the run before the current one (its samples, for the ghost that compares them), or None
        self.previous: LiveRun | None = None
        self.push_mode = False  # the push tool is on: the run is computed just ahead of the frame shown
        self._rest_ref: tuple[Structure, Any, float, np.ndarray | None] | None = None  # rest_reference's cache
        self.deferred_start: int | None = None  # a Run pressed while the solver warms up: the run count it awaits
        self._runs_asked = 0
        self.drawn_tensions: tuple[float, float] | None = None  # (lowest, highest) N of the taut strings drawn
        #: (design, colours) the members are drawn with at rest instead of bar grey and tension (e.g. by
        #: utilisation, the Analysis panel's): used only while that design is the session's
        self.member_colors: tuple[Structure, MemberColors] | None = None
        self.recoloured = False  # the last frame drew the members in those colours, not by tension
        #: the members' capsules of (design, clearance settings), built once per pair of them
        self._pairs: tuple[Structure, ClearanceSettings, MemberPairs] | None = None
        self.contacts_on = True  # a run's frames draw the pairs in contact (or within the margin) red
        #: (run sample index, -1 at rest; its clearance) of the frame drawn last; None with contacts off
        self.frame_clearance: tuple[int, Clearance] | None = None
        self.contact_log = ContactLog()  # the run's contact events, grown by contact_events()
        self._contact_overlay = ContactOverlay(self.view.scene)
        self.draw()
        self._sim_thread.start()
        self._play_thread.start()

    # ============================================================================ design and edits
    def edit(self, change: Callable[[Structure], Structure], what: str,
             renumbered: np.ndarray | None = None, added: np.ndarray | None = None) -> bool:
        """Apply ``change`` to the design through the structure's validation; an invalid edit is refused
        with a notification that says why and the design stays as it was. Returns whether it applied.
        ``renumbered`` (n,): the change renumbers the nodes, old node i being new node ``renumbered[i]``; the
        objectives and the scenario's node fields follow (:func:`renumber_nodes`), in the same undoable step.
        ``added`` (k, 3): the change appends nodes at these points; the scenario's node fields grow by them
        (:func:`grow_node_fields`)."""
        with self.lock:
            try:
                new = change(self.structure)
                if not isinstance(new, Structure):
                    raise StructureError(f"{what}: the edit gave no structure")
                Dynamics(new)  # refuse frameworks the dynamics cannot take (self-stressed bar clusters)
                control, run = self.control, self.run_settings
                if renumbered is not None:
                    control, run = renumber_nodes(control, run, renumbered)
                if added is not None:
                    run = grow_node_fields(run, added)
                if control:  # and edits that would leave the objectives invalid (e.g. pinning a target)
                    formats.control_from_dict(control, new, source="objectives")
            except StructureError as exc:
                self.notify(f"{what}: refused", str(exc), True)
                return False
            self.history.append(self._snapshot())
            self.future.clear()
            self.structure, self.control, self.run_settings = new, control, run
            dropped = self._fit_initial_state(new)
            self._after_design_change()
        if dropped:
            self.notify(what, f"the scenario's initial state no longer fits the design ({dropped}); runs now "
                              "start from the design at rest", False)
        return True

    def _snapshot(self) -> tuple[Structure, Any, dict[str, Any]]:
        """What undo and redo bring back: the structure, the objectives and the scenario's run fields."""
        return self.structure, copy.deepcopy(self.control), _scenario_part(self.run_settings)

    def _restore(self, snap: tuple[Structure, Any, dict[str, Any]]) -> None:
        self.structure, self.control, part = snap
        self.run_settings = {k: v for k, v in self.run_settings.items() if k not in SCENARIO_FIELDS} | part

    def _fit_initial_state(self, structure: Structure) -> str:
        """Drop the initial state and loads (``_STATE_FIELDS``) when they no longer fit ``structure`` (the
        scenario format's own checks: shape, pins, bar lengths); returns why, or "" when they were kept."""
        state = {f: self.run_settings[f] for f in _STATE_FIELDS if self.run_settings.get(f) is not None}
        if not state:
            return ""
        try:
            formats.Scenario(structure=structure, duration=1.0, dt=1.0, source="design", **state)
        except StructureError as exc:
            for f in state:
                self.run_settings.pop(f, None)
            return str(exc)
        return ""

    def set_design(self, structure: Structure, control: dict[str, Any] | None, what: str,
                   run: dict[str, Any] | None = None) -> None:
        """Replace the whole design (a preset, a file); undoable. ``run`` (see :func:`run_settings_of`) is
        the new design's run settings: the scenario fields it lacks go back to the format's defaults (a
        preset starts at rest, without gravity); duration, dt and closed_loop stay unless it sets them."""
        with self.lock:
            self.history.append(self._snapshot())
            self.future.clear()
            self.structure = structure
            self.control = copy.deepcopy(control)
            kept = {k: v for k, v in self.run_settings.items() if k not in SCENARIO_FIELDS}
            self.run_settings = kept | dict(run or {})
            self.selected_nodes, self.selected_bars, self.selected_strings = [], [], []
            self._after_design_change()

    def undo(self) -> bool:
        with self.lock:
            if not self.history:
                return False
            self.future.append(self._snapshot())
            self._restore(self.history.pop())
            self._after_design_change()
            return True

    def redo(self) -> bool:
        with self.lock:
            if not self.future:
                return False
            self.history.append(self._snapshot())
            self._restore(self.future.pop())
            self._after_design_change()
            return True

    def _after_design_change(self) -> None:
        n = self.structure.n
        self.selected_nodes = [i for i in self.selected_nodes if i < n]
        self.selected_bars = [i for i in self.selected_bars if i < self.structure.beta]
        self.selected_strings = [i for i in self.selected_strings if i < self.structure.alpha]
        self.stop()
        self.design_version += 1
        self.autosave()
        self.draw()
        self._call(self.design_listeners)
        self.on_change()

    def _call(self, listeners: list[Callable[[], None]]) -> None:
        """Call each of ``listeners``; one that raises is said in a notification, the others still run."""
        for listener in list(listeners):
            try:
                listener()
            except Exception as exc:  # noqa: BLE001 - one panel's refresh must not undo the change
                self.notify("refresh failed", str(exc) or type(exc).__name__, True)

    # -- the edits a user makes ----------------------------------------------------------------------------
    def add_member(self, kind: str) -> bool:
        """A string or bar between the two selected nodes (string: tension-free at the current length)."""
        with self.lock:
            if len(self.selected_nodes) != 2:
                self.notify(f"add {kind}", "select exactly two nodes first", True)
                return False
            a, b = self.selected_nodes

        def change(s: Structure) -> Structure:
            if kind == "string":
                return with_string(s, a, b)
            return s.replace(bars=np.vstack([s.bars, [[a, b]]]),
                             bar_mass=np.append(s.bar_mass, s.bar_mass.mean() if s.beta else 1.0),
                             bar_radius=np.append(s.bar_radius, s.bar_radius.mean() if s.beta else 0.0))

        lab = self.structure.labels
        ok = self.edit(change, f"add {kind} {lab[a]}-{lab[b]}")
        if ok:  # the selection is the new member alone: a Delete now removes exactly what was added
            with self.lock:
                self.selected_nodes, self.selected_bars, self.selected_strings = [], [], []
                if kind == "string":
                    self.selected_strings = [self.structure.alpha - 1]
                else:
                    self.selected_bars = [self.structure.beta - 1]
            self.draw()
            self.on_change()
        return ok

    def add_nodes(self, points: np.ndarray, pinned: bool, node_mass: float = 0.0,
                  string_from: Sequence[int | None] = (), what: str | None = None) -> bool:
        """Add nodes at ``points`` (k, 3), m, pinned or free (point mass ``node_mass``, kg), each with a string
        from ``string_from[i]`` if given (:func:`with_new_nodes`): one undoable edit. The selection stays
        (a click that places a node is also a click on empty space, which clears it)."""
        P = np.asarray(points, dtype=float).reshape(-1, 3)
        label = what or (f"add {'pinned' if pinned else 'free'} node" + ("s" if len(P) > 1 else ""))
        return self.edit(lambda s: with_new_nodes(s, P, pinned, node_mass, string_from), label, added=P)

    def add_node(self, position: np.ndarray, pinned: bool, node_mass: float = 0.0,
                 string_from: int | None = None) -> bool:
        """One node at ``position`` (3,), m (:meth:`add_nodes`)."""
        return self.add_nodes(np.reshape(position, (1, 3)), pinned, node_mass, [string_from])

    def delete_selected(self) -> bool:
        """Delete the selected bars and strings."""
        with self.lock:
            bars, strings = set(self.selected_bars), set(self.selected_strings)
        if not bars and not strings:
            self.notify("delete", "select bars or strings first (click a bar, or pick a string in the list)", True)
            return False

        def change(s: Structure) -> Structure:
            kb = [i for i in range(s.beta) if i not in bars]
            ks = [j for j in range(s.alpha) if j not in strings]
            return s.replace(bars=s.bars[kb].reshape(-1, 2), bar_mass=s.bar_mass[kb], bar_radius=s.bar_radius[kb],
                             strings=s.strings[ks].reshape(-1, 2), stiffness=s.stiffness[ks],
                             damping=s.damping[ks], rest_length=s.rest_length[ks])

        ok = self.edit(change, f"delete {len(bars)} bar(s), {len(strings)} string(s)")
        if ok:
            with self.lock:
                self.selected_bars, self.selected_strings = [], []
        return ok

    def toggle_pin(self) -> bool:
        """Pin the selected nodes that are free, unpin those that are pinned."""
        with self.lock:
            nodes = list(self.selected_nodes)
        if not nodes:
            self.notify("pin", "select nodes first", True)
            return False

        def change(s: Structure) -> Structure:
            pins = set(s.pinned) ^ set(nodes)
            return s.replace(pinned=tuple(sorted(pins)))

        return self.edit(change, "pin/unpin " + ", ".join(self.structure.labels[i] for i in nodes))

    def move_node(self, i: int, position: np.ndarray) -> bool:
        """Move node i (edit mode); bar lengths follow the new position."""
        def change(s: Structure) -> Structure:
            N = np.array(s.N)
            N[:, i] = position
            return s.with_nodes(N)

        return self.edit(change, f"move node {self.structure.labels[i]}")

    def set_member_properties(self, **props: float) -> bool:
        """Set properties of the selected members: stiffness, damping, rest_length, prestress (a force
        density, N/m, converted to rest lengths by Eq. A.2), mass, radius."""
        with self.lock:
            bars, strings = list(self.selected_bars), list(self.selected_strings)
        if not bars and not strings:
            self.notify("properties", "select bars or strings first", True)
            return False

        def change(s: Structure) -> Structure:
            kw: dict[str, Any] = {}
            for key, field, idx in (("stiffness", "stiffness", strings), ("damping", "damping", strings),
                                    ("rest_length", "rest_length", strings), ("mass", "bar_mass", bars),
                                    ("radius", "bar_radius", bars)):
                if key in props and idx:
                    arr = np.array(getattr(s, field))
                    arr[idx] = props[key]
                    kw[field] = arr
            out = s.replace(**kw) if kw else s
            if "prestress" in props and strings:
                gamma = statics.force_densities(out)
                gamma[strings] = props["prestress"]
                rho = statics.rest_lengths_from_gamma(out, gamma)
                arr = np.array(out.rest_length)
                arr[strings] = rho[strings]
                out = out.replace(rest_length=arr)
            return out

        return self.edit(change, "member properties")

    def resolve_prestress(self, gamma_min: float = 1.0) -> bool:
        """Rest lengths for static equilibrium with every string at least gamma_min (Eq. 3.2, App. A)."""
        return self.edit(lambda s: statics.prestressed(s, gamma_min=gamma_min), "prestress")

    # -- selection -----------------------------------------------------------------------------------------
    def _toggle(self, name: str, i: int | None) -> None:
        """Select ``i`` in the selection list ``name``, or deselect it if it was selected; an index that is
        not one of the design's (None, out of range: a click that raced an edit) is ignored."""
        with self.lock:
            count = {"selected_nodes": self.structure.n, "selected_bars": self.structure.beta,
                     "selected_strings": self.structure.alpha}[name]
            if not isinstance(i, (int, np.integer)) or not 0 <= int(i) < count:
                return
            selection = getattr(self, name)
            if int(i) in selection:
                selection.remove(int(i))
            else:
                selection.append(int(i))
        self.draw()
        self.on_change()

    def click_node(self, i: int | None) -> None:
        """A click on node i (0-based) toggles it in the selection."""
        self._toggle("selected_nodes", i)

    def click_bar(self, i: int | None) -> None:
        """A click on bar i (0-based) toggles it in the selection."""
        self._toggle("selected_bars", i)

    def click_string(self, j: int | None) -> None:
        """A click on string j (0-based) toggles it in the selection."""
        self._toggle("selected_strings", j)

    def select_strings(self, strings: list[int]) -> None:
        with self.lock:
            self.selected_strings = [j for j in strings if 0 <= j < self.structure.alpha]
        self.draw()
        self.on_change()

    def clear_selection(self) -> None:
        """Nothing selected (the Clear button; a click on empty space)."""
        with self.lock:
            if not (self.selected_nodes or self.selected_bars or self.selected_strings):
                return
            self.selected_nodes, self.selected_bars, self.selected_strings = [], [], []
        self.draw()
        self.on_change()

    # ============================================================================ objectives and runs
    def control_spec(self):
        """The ControlSpec of the current objectives, through the scenario parser (the files' rules)."""
        if not self.control:
            return None
        r = self.run_settings  # references that move start where the scenario starts
        return formats.control_from_dict(self.control, self.structure, r.get("initial_nodes"), "studio",
                                         r.get("initial_velocities"), self.clearance_settings)

    def set_control(self, control: dict[str, Any] | None, what: str = "objectives") -> bool:
        """New objectives; refused (with the reason) if the parser or the controller would refuse them."""
        with self.lock:
            try:
                if control:
                    formats.control_from_dict(control, self.structure, source="studio")
            except StructureError as exc:
                self.notify(f"{what}: refused", str(exc), True)
                return False
            self.history.append(self._snapshot())
            self.future.clear()
            self.control = copy.deepcopy(control)
            self._after_design_change()
        return True

    def scenario(self, run: dict[str, Any] | None = None) -> formats.Scenario:
        """The tab's whole scenario, validated as a file's would be (StructureError naming the field): the
        structure, the objectives when the run is closed-loop, and every run setting (initial state,
        gravity, loads, integrator, tolerances, output step, name, description). ``run``: these run settings
        instead of the tab's (a change checked before it is made)."""
        with self.lock:
            r = self.run_settings if run is None else run
            control = copy.deepcopy(self.control) if self.control and r.get("closed_loop", True) else None
            fields = _scenario_part(r)
            if control is None:  # camera feedback acts through the controller: kept, as the objectives are
                fields.pop("camera", None)
            fields["name"] = fields.get("name") or self.structure.name or "studio design"
            return formats.Scenario(structure=self.structure, duration=float(r["duration"]), dt=float(r["dt"]),
                                    control=control, source="run", **fields)

    def set_run_fields(self, fields: dict[str, Any], what: str) -> bool:
        """Set some of the scenario's fields kept in the run settings (:data:`SCENARIO_FIELDS`: gravity,
        loads, initial state, integrator, ...; None, or the format's default, removes a field) as one
        undoable step, checked as a file's would be (:meth:`scenario`): a refused change is notified with the
        reason and changes nothing; one that changes nothing is no step. Returns whether the settings now
        hold ``fields``. Node matrices and vectors are kept as read-only float copies."""
        unknown = sorted(set(fields) - set(SCENARIO_FIELDS))
        if unknown:
            raise ValueError(f"set_run_fields: not scenario fields: {', '.join(unknown)}")
        with self.lock:
            run = {k: v for k, v in self.run_settings.items() if k not in fields}
            try:
                run |= {k: _kept_value(k, v) for k, v in fields.items()
                        if v is not None and not (k in _DEFAULTS and _same_value(v, _DEFAULTS[k]))}
                if all(_same_value(run.get(k), self.run_settings.get(k)) for k in fields):
                    return True
                self.scenario(run)
            except StructureError as exc:
                self.notify(f"{what}: refused", str(exc), True)
                return False
            self.history.append(self._snapshot())
            self.future.clear()
            self.run_settings = run
            self._after_design_change()
        return True

    # -- clearance (the scenario's "clearance" section) and collision avoidance (control.avoidance) ----------
    @property
    def clearance_settings(self) -> ClearanceSettings:
        """How the members' clearance is measured: the scenario's ``clearance`` section (default settings
        when it has none)."""
        return self.run_settings.get("clearance") or ClearanceSettings()

    def set_clearance(self, what: str = "clearance", **fields: Any) -> bool:
        """Change fields of the ``clearance`` section (``string_radius``, ``margin``, ``ground`` in m,
        ``design_crossings``) as one undoable step (:meth:`set_run_fields`); a bad value is refused with a
        notification naming the field, and nothing changes. Returns whether the settings now hold them."""
        known = [f.name for f in dataclasses.fields(ClearanceSettings)]
        try:
            unknown = sorted(set(fields) - set(known))
            if unknown:
                raise StructureError(f"clearance: unknown field {unknown[0]!r} (expected one of {', '.join(known)})")
            settings = dataclasses.replace(self.clearance_settings, **fields)
        except StructureError as exc:
            self.notify(f"{what}: refused", str(exc), True)
            return False
        return self.set_run_fields({"clearance": settings}, what)

    def avoidance(self) -> dict[str, Any] | None:
        """The control section's ``avoidance`` (d_min, margin m; rate 1/s) as written, or None (off)."""
        a = (self.control or {}).get("avoidance")
        return copy.deepcopy(a) if a is not None else None

    def set_avoidance(self, avoidance: dict[str, Any] | None, what: str = "avoidance") -> bool:
        """Turn collision avoidance on with ``avoidance`` (the scenario's ``control.avoidance``: d_min,
        margin, rate) or off (None), as one undoable control edit checked by the parser
        (:meth:`set_control`). Refused, with a notification, without objectives (avoidance acts through the
        controller). Returns whether the control section now holds it."""
        with self.lock:
            if not (self.control or {}).get("objectives"):
                if avoidance is None:
                    return True
                self.notify(f"{what}: refused", "avoidance acts through the controller: add an objective first "
                            "(a run without one is a free response)", True)
                return False
            new = copy.deepcopy(self.control)
            if avoidance is None:
                new.pop("avoidance", None)
            else:
                new["avoidance"] = dict(avoidance)
            return new == self.control or self.set_control(new, what)

    def member_pairs(self) -> MemberPairs:
        """The design's members as capsules under the clearance settings, built once per design and
        settings (:meth:`structures.collisions.ClearanceSettings.pairs`)."""
        s, settings = self.structure, self.clearance_settings
        cached = self._pairs
        if cached is None or cached[0] is not s or cached[1] != settings:
            cached = self._pairs = (s, settings, settings.pairs(s))
        return cached[2]

    def contact_events(self) -> list[ContactEvent]:
        """The contact events of the run so far (pairs in contact or within the margin, over spans of
        samples), measured incrementally: each call measures only the samples added since the last
        (:class:`studio.contacts.ContactLog`). For a refresher, not a GUI callback; it holds the session's
        lock only to read what to measure."""
        with self.lock:
            live, s = self.live, self.structure
            pairs, settings = self.member_pairs(), self.clearance_settings
        return self.contact_log.update(live, s, pairs, settings)

    def show_contacts(self, on: bool) -> None:
        """Draw the pairs in contact (or within the margin) red, or not (the Clearance panel's box)."""
        with self.lock:
            self.contacts_on = bool(on)
            self.draw()

    def _frame_contacts(self, s: Structure, k: int, N: np.ndarray) -> ContactMarks | None:
        """The close pairs of the shape N (3, n) drawn (run sample ``k``; -1 at rest) as red marks, its
        clearance kept in :attr:`frame_clearance`; None with contacts off or a shape that cannot be measured."""
        self.frame_clearance = None
        if not self.contacts_on:
            return None
        settings = self.clearance_settings
        try:
            c = clearance(s, N, pairs=self.member_pairs(), threshold=settings.margin, ground=settings.ground)
        except StructureError:
            return None
        self.frame_clearance = (k, c)
        return contact_marks(c, s.beta) if len(c.close_pairs) else None

    def scenario_dict(self) -> dict[str, Any]:
        """The design as a tensegrity-scenario/1 object (structure inline): :meth:`scenario` written as
        ``formats.scenario_to_dict`` writes a file."""
        return formats.scenario_to_dict(self.scenario())

    def start(self) -> bool:
        """(Re)start the run as ``tensegrity simulate`` runs the scenario (:meth:`scenario`): its initial
        state (projected by :func:`structures.simulate.initial_state`), gravity, loads and objectives; the
        simulation thread grows it, RK4 at dt, every step kept.

        While the studio's warm-up still compiles the kernels (:mod:`structures.warmup`), the run is started
        by a thread of its own once they are ready (the caller, a GUI callback, never waits holding the
        session), unless a later Run or Stop comes first. Returns whether it started or was scheduled."""
        from structures import warmup

        self._call(self.show_listeners)
        prep = warmup.current()
        with self.lock:
            self._runs_asked += 1
            ticket = self._runs_asked
            if prep is not None and not prep.ready.is_set():
                self.stop()
                self.deferred_start = ticket
                threading.Thread(target=self._start_when_ready, args=(prep, ticket), name="tensegrity-deferred",
                                 daemon=True).start()
                self.on_change()
                return True
            self.deferred_start = None
        return self._start_now()

    def _start_when_ready(self, prep, ticket: int) -> None:
        prep.ready.wait()
        with self.lock:
            if self.deferred_start != ticket or self._stop.is_set():  # a later Run, a Stop, or the tab closed
                return
            self.deferred_start = None
        self._start_now()

    def _start_now(self) -> bool:
        notes: list[str] = []
        with self.lock:
            try:
                sc = self.scenario()
                s, spec = sc.structure, sc.control_spec
                # the samples this tab would keep, against its memory budget, before anything is allocated
                nsteps, _ = limits.check_run_size(sc.duration, sc.dt, 1, s.n, s.alpha, spec is not None,
                                                  budget=limits.MAX_STUDIO_RUN_BYTES, live=True,
                                                  hint="a studio tab keeps every step: shorten the run or raise dt")
                dyn = Dynamics(s, W=sc.external_forces, gravity=sc.gravity)
                N0, Nd0 = initial_state(dyn, sc.initial_nodes, sc.initial_velocities, notes)
                if sc.integrator != "rk4":
                    notes.append(f"integrator {sc.integrator}: the studio steps with rk4 at dt = {sc.dt:g} s "
                                 "(tensegrity simulate runs it as written)")
                ctrl = None
                if spec is not None:
                    from structures.control import Controller

                    ctrl = Controller(dyn, spec)
                self.horizon = nsteps
                self._keep_previous()
                self.live = LiveRun(dyn, ctrl, N0, Nd0, sc.dt, horizon=self.horizon,
                                    budget=limits.MAX_STUDIO_RUN_BYTES, observer=_observer(sc, dyn, ctrl, N0, Nd0))
            except StructureError as exc:
                self.notify("run: refused", str(exc), True)
                self.live = None
                return False
            except MemoryError:
                self.live = None
                self.notify("run: refused", "out of memory while preparing the run; shorten it or raise dt", True)
                return False
            self.vmax = max(1.0, float(np.max(strings.tensions(s, N0, self.live.gamma[0]))) if s.alpha else 1.0)
            self.play_t = 0.0
            self.playing = True
            self.computing = True
            self.sim_status = "computing"
        for note in notes:  # what the CLI prints as warnings
            self.notify("run", note, False)
        self.on_change()
        return True

    def pause(self) -> None:
        self.playing = False
        self.draw()  # a still frame: the strings' click targets catch up
        self.on_change()

    def play(self) -> None:
        if self.live is None:
            self.start()
            return
        self._call(self.show_listeners)
        if self.play_t >= self.computed_t() - 1e-12 and not self.computing:
            self.play_t = 0.0
        self.playing = True
        self.on_change()

    def stop(self) -> None:
        """Stop computing and playing (and a run waiting for the solver); the design is shown at rest."""
        with self.lock:
            self.deferred_start = None
            self.computing = False
            self.playing = False
            self._keep_previous()
            self.live = None
            self.play_t = 0.0
            self.sim_status = "idle"
        self.draw()

    def seek(self, t: float) -> None:
        self._call(self.show_listeners)
        self.play_t = float(min(max(t, 0.0), self.computed_t()))
        self.draw()

    def step_frame(self, delta: int) -> None:
        """Pause and show the sample ``delta`` samples after (before, when negative) the one shown, within
        what has been computed: one frame forward or back."""
        if self.live is None or not self.live.t:
            return
        self._call(self.show_listeners)  # outside the lock: a listener takes its panel's lock, then this one
        with self.lock:
            live = self.live
            if live is None or not live.t:
                return
            self.playing = False
            k = min(max(self.frame_index() + int(delta), 0), len(live.t) - 1)
            self.play_t = float(live.t[k])
        self.draw()
        self.on_change()

    def _keep_previous(self) -> None:
        """The run being replaced or stopped becomes the previous run (the ghost's) when it has samples of
        the design shown; a previous run of another design is let go (a tab holds at most two runs)."""
        live = self.live
        if live is not None and live.t:
            self.previous = live if live.dyn.structure is self.structure else None
        elif self.previous is not None and self.previous.dyn.structure is not self.structure:
            self.previous = None

    def previous_frame(self) -> np.ndarray | None:
        """(3, n) the previous run's nodes at the playback time (its last sample past its end), or None
        when there is no previous run of this design or no run is shown."""
        with self.lock:
            prev, live = self.previous, self.live
            if prev is None or live is None or prev.dyn.structure is not self.structure or not prev.t:
                return None
            k = int(min(len(prev.t) - 1, max(0, round(self.play_t / prev.dt))))
            return prev.N_samples[k]

    def push_stiffness(self) -> float:
        """N/m: the push spring's default stiffness, k = m (2 pi f)^2 with m the design's total mass and f
        :data:`PUSH_HZ`: on the whole mass it would ring at f, so the same drag accelerates a light design
        and a heavy one alike (k / m = (2 pi f)^2, s^-2)."""
        return max(self.structure.total_mass, 1e-9) * (2.0 * np.pi * PUSH_HZ) ** 2

    def pull(self, node: int, anchor: np.ndarray, k: float) -> bool:
        """Pull free ``node`` towards ``anchor`` (3,), m, with a spring of ``k`` N/m from the run's next step
        on (:class:`structures.simulate.Pull`; the run records the force). Refused, with a notification,
        for a pinned node or a bad figure; False too when no run is computing (a push needs a running run)."""
        from structures.simulate import Pull

        with self.lock:
            live = self.live
            if live is None or not self.computing or live.dyn.structure is not self.structure:
                return False
            try:
                live.set_pull(Pull(int(node), np.asarray(anchor, dtype=float), float(k)))
            except StructureError as exc:
                self.notify("push: refused", str(exc), True)
                return False
        return True

    def release(self) -> None:
        """Let go of the pulled node (the spring acts no more from the next step on)."""
        live = self.live
        if live is not None:
            live.set_pull(None)

    def computed_t(self) -> float:
        live = self.live
        return live.t[-1] if live is not None and live.t else 0.0

    def trajectory(self) -> Trajectory | None:
        live = self.live
        return live.trajectory(self.clearance_settings) if live is not None and live.t else None

    def _simulate_loop(self) -> None:
        """The simulation thread: grows the run ahead of the playback, never blocking the interface."""
        while not self._stop.is_set():
            live = self.live
            if live is None or not self.computing or (
                    self.push_mode and (not self.playing or self.computed_t() - self.play_t > PUSH_LEAD_S)):
                time.sleep(SIM_POLL_S)
                continue
            try:
                t0 = time.perf_counter()
                taken = live.advance(min(10, self.horizon - live.steps))
                wall = time.perf_counter() - t0
                if self.live is not live:  # restarted or stopped meanwhile: this run's news is stale
                    continue
                if taken:
                    self._wall_rate = taken * live.dt / max(wall, 1e-9)
                    s = live.dyn.structure
                    if s.alpha:
                        self.vmax = max(self.vmax, float(np.max(strings.tensions(s, live.N, live.gamma[-1]))))
                if live.status != "ok":
                    self.sim_status = live.status
                    self.computing = False
                    self.notify("simulation stopped", live.status, True)
                elif live.steps >= self.horizon:
                    self.sim_status = "done"
                    self.computing = False
            except MemoryError:  # the samples are what filled memory: let them go, keep the tab
                self.computing = False
                self.playing = False
                t_end = self.computed_t()
                self.live = None
                self.sim_status = "out of memory"
                self.last_error = "MemoryError"
                self.notify("simulation stopped", f"out of memory after {t_end:.3g} s of the run; the run was "
                            "dropped (shorten it or raise dt)", True)
            except Exception as exc:  # noqa: BLE001 - a crashed run must leave the session usable
                self.computing = False
                self.sim_status = f"crashed: {exc}"
                self.last_error = repr(exc)
                self.notify("simulation crashed", str(exc) or type(exc).__name__, True)
            self.on_change()

    def _playback_loop(self) -> None:
        """The playback thread: draws the frame at the playback time, 30 frames a second."""
        last = time.perf_counter()
        while not self._stop.is_set():
            time.sleep(1.0 / FPS)
            now = time.perf_counter()
            if self.playing and self.live is not None:
                end = self.computed_t()
                if self.loop and not self.computing and self.play_t >= end:
                    self.play_t = 0.0  # from the start again: the end's frame was drawn on the last tick
                else:
                    self.play_t = min(self.play_t + self.speed * (now - last), end)
                    if not self.computing and self.play_t >= end and not self.loop:
                        self.playing = False
                self.draw()
            last = now

    # ============================================================================ drawing
    def frame_index(self) -> int:
        live = self.live
        if live is None or not live.t:
            return -1
        return int(min(len(live.t) - 1, max(0, round(self.play_t / live.dt))))

    def draw(self) -> None:
        """Draw the design (at rest) or the run's frame at the playback time."""
        t0 = time.perf_counter()
        with self.lock:
            s = self.structure
            live = self.live
            k = self.frame_index()
            colors = None
            shown = -1  # the run sample drawn (-1: the design at rest)
            if live is not None and k >= 0 and live.dyn.structure is s:
                shown = k
                N = live.N_samples[k]
                tension = strings.tensions(s, N, live.gamma[k]) if s.alpha else None
                ref = live.reference[k] if live.reference else None
                vmax = self.vmax
            else:  # at rest: where the scenario starts (the reference shape while editing nodes)
                N0 = self.run_settings.get("initial_nodes")
                N = s.N if N0 is None or self.edit_mode else N0
                tension = strings.static_tensions(s, N) if s.alpha else None
                ref = self.rest_reference()
                vmax = tension_range(tension) if tension is not None else 1.0
                colors = self.rest_member_colors()
            marks = self._frame_contacts(s, shown, N)
            self.vmax = vmax  # the colour scale drawn is the one the legend reads: one value, set here
            self.drawn_tensions = None if colors is not None else drawn_span(tension)
            self.recoloured = colors is not None  # the tension legend does not read the members drawn
            self.view.show(s, N, tension, vmax, selected_nodes=self.selected_nodes,
                           selected_bars=self.selected_bars, selected_strings=self.selected_strings,
                           reference=ref, pickable=not self.playing, member_colors=colors,
                           contact_bars=() if marks is None else marks.bars,
                           contact_strings=() if marks is None else marks.strings)
            self._contact_overlay.show(marks)
        self.frame_ms = (time.perf_counter() - t0) * 1e3

    def set_member_colors(self, colors: MemberColors | None) -> None:
        """Draw the current design's members at rest in ``colors`` (None: bars grey, strings by tension)."""
        with self.lock:
            self.member_colors = None if colors is None else (self.structure, colors)
            self.draw()

    def shows_member_colors(self, colors: MemberColors | None) -> bool:
        """Whether the members are drawn in ``colors`` (one panel's, set by :meth:`set_member_colors`)."""
        mc = self.member_colors
        return colors is not None and mc is not None and mc[1] is colors

    def release_member_colors(self, colors: MemberColors | None) -> None:
        """Give back the default colours if the members are drawn in ``colors``: a panel lets go of its own
        colours only, never of another panel's."""
        with self.lock:
            if self.shows_member_colors(colors):
                self.set_member_colors(None)

    def rest_member_colors(self) -> MemberColors | None:
        """The member colours set for the current design (:meth:`set_member_colors`), else None."""
        mc = self.member_colors
        return mc[1] if mc is not None and mc[0] is self.structure else None

    def rest_reference(self) -> np.ndarray | None:
        """(3, n) where the position objectives lead (their references at the end of the run), NaN
        elsewhere: the ghost drawn while the design is at rest, so that a target dragged with the gizmo
        shows before any run. None without position objectives (or with objectives the parser refuses)."""
        s, control, t_end = self.structure, self.control, float(self.run_settings["duration"])
        cached = self._rest_ref
        if cached is not None and cached[0] is s and cached[1] is control and cached[2] == t_end:
            return cached[3]
        ref = None
        try:
            spec = self.control_spec()
            if spec is not None:
                ref = np.full((3, s.n), np.nan)
                given = (control or {}).get("objectives", [])
                for k, o in enumerate(spec.objectives):
                    if o.kind == "position":
                        Y = np.asarray(o.reference(t_end)[0], dtype=float)
                        for c, a in enumerate(o.axes):
                            ref["xyz".index(a), list(o.nodes)] = Y[c]
                        kind = given[k].get("trajectory", {}).get("type") if k < len(given) else None
                        if kind == "deployment":  # the whole deployed shape, not the stowed one moved along x
                            ref[:, list(o.nodes)] = _deployed_shape(s, ref)[:, list(o.nodes)]
        except (StructureError, ValueError, KeyError):
            ref = None
        self._rest_ref = (s, control, t_end, ref)
        return ref

    def status_line(self) -> str:
        """Simulation time, real-time factor and solver status, for the status line; while the studio's
        warm-up (:mod:`structures.warmup`) compiles or loads the kernels, that, and that a run waits for it."""
        from structures import warmup

        live = self.live
        prep = warmup.current()
        if prep is not None and not prep.ready.is_set() and (live is None or not live.steps):  # not moving yet
            doing = "preparing the solver, first start only" if prep.cold else "loading the solver"
            waiting = "the run starts" if self.deferred_start is not None or self.computing else "Run starts"
            return f"{doing} · {waiting} when it is ready"
        if live is None:
            return "idle: press Run"
        k = self.frame_index()
        flag = ""
        if live.control_status:
            flags = int(np.count_nonzero(np.array(live.control_status) == 1))
            flag = f" · {flags} infeasible step(s)" if flags else " · solver ok"
            if 0 <= k < len(live.residual):
                flag += f" · residual {live.residual[k]:.1e}"
            if 0 <= k < min(len(live.reference), len(live.N_samples)):
                flag += f" · tracking error {length_text(tracking_error(live.N_samples[k], live.reference[k]))}"
        return (f"t = {self.play_t:.2f} s / computed {self.computed_t():.2f} s of "
                f"{self.horizon * live.dt:.2f} s · {self.speed:g}x · sim {self._wall_rate:.1f}x real time · "
                f"{self.sim_status}{flag}")

    # ============================================================================ persistence
    def autosave(self) -> None:
        """Write the design to this session's own autosave file (temporary file, then rename) after every
        edit, so tabs never overwrite each other's; then prune the oldest autosaves."""
        try:
            self.autosave_path.parent.mkdir(parents=True, exist_ok=True)
            atomic_write_text(self.autosave_path, json.dumps(self.scenario_dict(), indent=1) + "\n")
            prune_autosaves(self.workspace)
        except (OSError, StructureError) as exc:
            self.notify("autosave failed", str(exc), True)

    @staticmethod
    def read_autosave(workspace: Path) -> Design | None:
        """The newest autosaved design, or None (broken files are ignored); see :func:`read_autosaves`."""
        found = read_autosaves(workspace, most=1)
        return found[0].design if found else None

    def close(self) -> None:
        """The tab closed: end its simulation and playback."""
        self._stop.set()
        self.computing = False
        self.playing = False
        for t in (self._sim_thread, self._play_thread):
            if t.is_alive() and t is not threading.current_thread():
                t.join(timeout=2.0)
