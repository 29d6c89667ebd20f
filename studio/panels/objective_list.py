"""The objectives editor's model, without a GUI: a scenario's control section (the format of
:func:`structures.formats.control_from_dict`) read into form values and written back from them.

- :func:`objective_entries`: the list the editor shows, one line per objective (kind, axes, nodes by their
  labels n1.., reference type), 1-based as a person counts them;
- :class:`ObjectiveForm` / :func:`form_of` / :func:`objective_of`: one objective's real values, every
  field the format has (kind, nodes, axes, constant target, minjerk / ramp / profiles, sine, keyframes,
  deployment, hold, Psi / Theta gains of Eq. 3.8, soft-mode weight), and back;
- :class:`SettingsForm` / :func:`settings_of` / :func:`with_settings`: the control section's global fields
  (force-density bounds, cost, gamma_ref, exact or soft mode, epsilon, feed-forward, robust mode,
  actuation);
- :func:`with_objective`, :func:`without_objective`, :func:`set_keyframe`, :func:`dragged`: new control
  sections (the input is never changed), for ``Session.set_control`` to validate and keep undoably.

Nothing here decides whether a section is valid: the parser does, and its one-line reason is what the user
reads. What this module refuses (StructureError naming the form's field) is text it cannot read: a node
label the design lacks, text that is not a number or a list of numbers.
"""

from __future__ import annotations

import copy
import dataclasses
import itertools
import json
import math
import re
from collections.abc import Sequence
from typing import Any

import numpy as np

from structures import control as ctl
from structures import formats, limits, trajectories
from structures.model import StructureError

__all__ = ["AXES_CHOICES", "TRAJECTORIES", "TARGETED", "FREE", "DEPLOY_DEFAULTS", "ObjectiveForm", "SettingsForm",
           "objective_entry", "objective_entries", "nodes_text", "parse_nodes", "form_of", "objective_of",
           "start_values", "filled", "new_objective", "switched", "settings_of", "with_settings", "with_objective",
           "without_objective", "set_keyframe", "remove_keyframe", "dragged", "gizmo_point", "values_text",
           "parse_values", "rows_text", "parse_rows"]

#: the axes a form offers: every set of distinct letters of "xyz" in the format's order (L, Eq. 3.3)
AXES_CHOICES = tuple("".join(c) for k in (1, 2, 3) for c in itertools.combinations(ctl.AXES, k))
#: every reference type of the format: the library's (trajectories.TRAJECTORY_TYPES) and the deployment
TRAJECTORIES = (*trajectories.TRAJECTORY_TYPES, "deployment")
#: the types whose reference goes to the objective's ``target``
TARGETED = tuple(t for t in TRAJECTORIES if t not in formats.UNTARGETED_TRAJECTORIES)
FREE = "free"  # the nodes field's word for every free node (the format's "nodes": "free")
_LABEL_SPLIT = re.compile(r"[\s,;]+")
#: what a deployment writes when its fields are left at the format's defaults (formats._deployment_reference)
DEPLOY_DEFAULTS = {"profile": formats.DEPLOYMENT_PROFILES[0], "x1": 7.0, "duration": 3.0, "hold": 2.0}


# ============================================================================ text <-> values
def values_text(value: Any) -> str:
    """A number or a (nested) list of numbers as the form shows it: JSON with the shortest text that
    reads back to the same float (``0.1`` not ``0.1000000000000000055``); "" for None."""
    return "" if value is None else json.dumps(value)


def parse_values(text: str, field: str) -> Any:
    """A form's number-or-list field: a number, or a JSON list of numbers (per axis, node, string, or the
    rows of a gain matrix). StructureError ``"<field>: ..."`` for anything else; None for blank text."""
    text = str(text).strip()
    if not text:
        return None
    value = limits.parse_json(text, field, limits.MAX_FORM_FIELD_BYTES)
    _check_numbers(value, field)
    return value


def _check_numbers(value: Any, field: str) -> None:
    if isinstance(value, list):
        for i, v in enumerate(value):
            _check_numbers(v, f"{field}[{i}]")
        return
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise StructureError(f"{field}: expected a number or a list of numbers, got {json.dumps(value)[:40]}")


def rows_text(rows: Any) -> str:
    """A target (h rows, one per node, of j values) as the form shows it: ``"0.5, 0.2; 1, 0"``."""
    return "; ".join(", ".join(json.dumps(x) for x in row) for row in rows or [])


def parse_rows(text: str, field: str) -> list[list[float]]:
    """``"0.5, 0.2; 1, 0"`` (rows split by ";", values by ",") or a JSON list of rows -> rows of numbers."""
    text = str(text).strip()
    if not text.startswith("["):
        text = "[" + ", ".join(f"[{row}]" for row in text.split(";")) + "]"
    value = parse_values(text, field)
    if not isinstance(value, list) or not all(isinstance(r, list) for r in value):
        raise StructureError(f"{field}: expected rows of numbers (one per node), like 0.5, 0.2; 1, 0")
    return value


def nodes_text(nodes: Any, labels: Sequence[str]) -> str:
    """An objective's nodes by their labels (``"n3, n26"``), or ``"free"`` for every free node."""
    if isinstance(nodes, str):
        return nodes
    return ", ".join(labels[i] if isinstance(i, int) and 0 <= i < len(labels) else f"n{i + 1}" for i in nodes)


def parse_nodes(text: str, labels: Sequence[str], field: str = "nodes") -> list[int] | str:
    """The nodes field: labels separated by commas or spaces (``"n3, n26"``) -> 0-based indices, or
    ``"free"``. StructureError naming the label that the design lacks."""
    tokens = [t for t in _LABEL_SPLIT.split(str(text).strip()) if t]
    if tokens == [FREE]:
        return FREE
    if not tokens:
        raise StructureError(f"{field}: name the nodes by their labels (n1, n2, ...) or write {FREE!r}")
    index = {str(label): i for i, label in enumerate(labels)}
    out = []
    for t in tokens:
        if t not in index:
            shown = f"{labels[0]}..{labels[-1]}" if labels else "none"
            raise StructureError(f"{field}: no node is labelled {t[:40]!r} (the design's labels: {shown})")
        out.append(index[t])
    return out


# ============================================================================ the list
def objective_entry(k: int, o: dict[str, Any], labels: Sequence[str], most: int = 4) -> str:
    """Line ``k`` (0-based) of the list as a person reads it: ``"1: position xy of n26 (minjerk)"``."""
    nodes = o.get("nodes")
    if isinstance(nodes, str):
        who = "every free node" if nodes == FREE else nodes
    else:
        nodes = list(nodes or [])
        who = nodes_text(nodes[:most], labels) + (f" +{len(nodes) - most}" if len(nodes) > most else "")
    ttype = (o.get("trajectory") or {}).get("type", "hold")
    return f"{k + 1}: {o.get('kind')} {o.get('axes')} of {who} ({ttype})"


def objective_entries(control: dict[str, Any] | None, labels: Sequence[str]) -> list[str]:
    """The list's lines, one per objective of ``control`` in order."""
    return [objective_entry(k, o, labels) for k, o in enumerate((control or {}).get("objectives", []))]


# ============================================================================ one objective
@dataclasses.dataclass(frozen=True)
class ObjectiveForm:
    """One objective as the editor's fields hold it. Texts are what the fields show (numbers as JSON,
    nodes by label); seconds, metres, hertz and radians as the format writes them.

    ``target``: h rows of j values (m, m/s or m/s^2 by kind) for the targeted types; ``duration`` (s): the
    move time of ramp / minjerk / profiles / deployment, the sine's length (0: forever); ``start_time`` and
    ``hold`` (s, 0: none; a deployment holds 2 s unless told); sine ``amplitude``, ``phase`` (rad),
    ``offset`` (blank: where it starts) as numbers or per-coordinate lists, ``frequency`` (Hz);
    ``keyframes``: ((t s, values (j rows of h)), ...); deployment ``profile``, ``x0`` (blank: stowed),
    ``x1`` (m); ``psi`` (1/s), ``theta`` (1/s^2): gains of Eq. 3.8 (a number, h values or an h x h matrix);
    ``weight``: the row weight of the soft mode."""

    kind: str = "position"
    nodes: str = ""
    axes: str = "xy"
    trajectory: str = "minjerk"
    target: str = ""
    duration: float = 3.0
    start_time: float = 0.0
    hold: float = 0.0
    amplitude: str = "0.1"
    frequency: float = 0.5
    phase: str = "0"
    offset: str = ""
    keyframes: tuple[tuple[float, Any], ...] = ()
    interpolation: str = trajectories.INTERPOLATIONS[0]
    profile: str = DEPLOY_DEFAULTS["profile"]
    x0: str = ""
    x1: float = DEPLOY_DEFAULTS["x1"]
    psi: str = "3"
    theta: str = "1"
    weight: float = 1.0


def _gain_text(o: dict[str, Any], control: dict[str, Any], name: str) -> str:
    """The gain an objective runs with: its own, else the section's default (``gains``), else 1."""
    value = o.get(name)
    if value is None:
        value = (control.get("gains") or {}).get(name)
    return values_text(1.0 if value is None else value)


def form_of(o: dict[str, Any], control: dict[str, Any], labels: Sequence[str]) -> ObjectiveForm:
    """The form of objective ``o`` of ``control``: every field at the value the run uses (the format's
    defaults where the section leaves one out)."""
    tr = dict(o.get("trajectory") or {"type": "hold"})
    ttype = tr.get("type", "hold")
    deploying = ttype == "deployment"
    omega = tr.get("omega")
    f = ObjectiveForm()
    return ObjectiveForm(
        kind=o.get("kind", "position"), nodes=nodes_text(o.get("nodes", []), labels), axes=o.get("axes", "xy"),
        trajectory=ttype, target=rows_text(o.get("target")),
        duration=float(tr.get("duration", DEPLOY_DEFAULTS["duration"] if deploying else
                              (0.0 if ttype == "sine" else f.duration))),
        start_time=float(tr.get("start_time", 0.0)),
        hold=float(tr.get("hold", DEPLOY_DEFAULTS["hold"] if deploying else 0.0)),
        amplitude=values_text(tr.get("amplitude", json.loads(f.amplitude))),
        frequency=float(omega / (2 * math.pi) if omega is not None else tr.get("frequency", f.frequency)),
        phase=values_text(tr.get("phase", 0)), offset=values_text(tr.get("offset")),
        keyframes=tuple(zip((float(t) for t in tr.get("times", ())), tr.get("values", ()))),
        interpolation=tr.get("interpolation", f.interpolation),
        profile=tr.get("profile", f.profile), x0=values_text(tr.get("x0")),
        x1=float(tr.get("x1", DEPLOY_DEFAULTS["x1"])),
        psi=_gain_text(o, control, "psi"), theta=_gain_text(o, control, "theta"),
        weight=float(o.get("weight", 1.0)),
    )


def _trajectory_of(f: ObjectiveForm) -> dict[str, Any]:
    """The ``trajectory`` object of a form: the keys its type takes; optional ones only when set."""
    tr: dict[str, Any] = {"type": f.trajectory}
    if f.trajectory == "deployment":
        tr.update(profile=f.profile, x1=float(f.x1), duration=float(f.duration), hold=float(f.hold))
        x0 = parse_values(f.x0, "x0")
        if x0 is not None:
            tr["x0"] = x0
        return tr
    if f.trajectory in ("ramp", "minjerk", "quarter-sine", "half-cosine"):
        tr["duration"] = float(f.duration)
    elif f.trajectory == "sine":
        tr.update(amplitude=parse_values(f.amplitude, "amplitude"), frequency=float(f.frequency),
                  phase=parse_values(f.phase, "phase") or 0)
        offset = parse_values(f.offset, "offset")
        if offset is not None:
            tr["offset"] = offset
        if f.duration > 0:
            tr["duration"] = float(f.duration)
    elif f.trajectory == "keyframes":
        frames = sorted(f.keyframes, key=lambda kv: kv[0])
        tr.update(times=[float(t) for t, _ in frames], values=[copy.deepcopy(v) for _, v in frames],
                  interpolation=f.interpolation)
    if f.start_time > 0 and "start_time" in trajectories.TRAJECTORY_TYPES.get(f.trajectory, ()):
        tr["start_time"] = float(f.start_time)
    if f.hold > 0:
        tr["hold"] = float(f.hold)
    return tr


def objective_of(f: ObjectiveForm, labels: Sequence[str]) -> dict[str, Any]:
    """The objective a form describes, in the format's terms (``Session.set_control`` validates it): gains
    written only where the kind uses them (no Theta for velocity, neither for acceleration, Eq. 3.20 /
    3.24), the target only for the targeted types, the weight when it is not 1."""
    o: dict[str, Any] = {"kind": f.kind, "nodes": parse_nodes(f.nodes, labels), "axes": f.axes}
    if f.trajectory in TARGETED:
        o["target"] = parse_rows(f.target, "target")
    o["trajectory"] = _trajectory_of(f)
    if f.kind != "acceleration":
        o["psi"] = parse_values(f.psi, "Psi")
    if f.kind == "position":
        o["theta"] = parse_values(f.theta, "Theta")
    if f.weight != 1.0:
        o["weight"] = float(f.weight)
    return o


def start_values(f: ObjectiveForm, N: np.ndarray, nodes: list[int]) -> np.ndarray:
    """(j, h) the objective's coordinates where the run starts: the nodes' positions ``N`` (3, n) on its
    axes for a position objective, 0 for velocity and acceleration ones (at rest)."""
    idx = [ctl.AXES.index(a) for a in f.axes]
    Y = np.asarray(N, dtype=float)[np.ix_(idx, nodes)]
    return Y if f.kind == "position" else np.zeros_like(Y)


def filled(f: ObjectiveForm, labels: Sequence[str], N: np.ndarray, free: Sequence[int]) -> ObjectiveForm:
    """The form with what its reference type needs and it lacks taken from where the objective starts
    (``N`` (3, n) m, :func:`start_values`): a blank target becomes the nodes' coordinates now; fewer than
    two keyframes become two, at 0 and at the move time, from there to the target when one is given."""
    nodes = parse_nodes(f.nodes, labels)
    Y = start_values(f, N, list(free) if nodes == FREE else nodes)
    if f.trajectory in TARGETED and not f.target.strip():
        f = dataclasses.replace(f, target=rows_text(Y.T.tolist()))
    if f.trajectory == "keyframes" and len(f.keyframes) < 2:
        end = np.asarray(parse_rows(f.target, "target"), dtype=float).T if f.target.strip() else Y
        end = end if end.shape == Y.shape else Y
        f = dataclasses.replace(f, keyframes=((0.0, Y.tolist()), (max(float(f.duration), 0.1), end.tolist())))
    return f


def new_objective(f: ObjectiveForm, labels: Sequence[str], N: np.ndarray, free: Sequence[int]) -> dict[str, Any]:
    """A new objective from the form's choices on its nodes, at rest where it starts: its target (targeted
    types) or its keyframes (two, at 0 and at the move time) are the nodes' coordinates now (``N`` (3, n)
    m), for the user to move (gizmo, fields); a sine without an offset swings about them."""
    return objective_of(filled(dataclasses.replace(f, target="", keyframes=()), labels, N, free), labels)


def switched(f: ObjectiveForm, trajectory: str) -> ObjectiveForm:
    """The form after its reference type is changed to ``trajectory`` by a person: the move time and the
    hold go to what the new type means by default where the old values mean nothing for it (a sine runs
    for ever: 0, and holds nothing after it — the format refuses a hold after an endless sine —; a move
    needs a time: 3 s; a deployment holds 2 s, Sec. 4.3)."""
    duration, hold = f.duration, f.hold
    if trajectory == "sine":
        duration, hold = 0.0, 0.0
    elif duration <= 0:
        duration = DEPLOY_DEFAULTS["duration"]
    if trajectory == "deployment" and hold <= 0:
        hold = DEPLOY_DEFAULTS["hold"]
    return dataclasses.replace(f, trajectory=trajectory, duration=duration, hold=hold)


# ============================================================================ keyframes and the gizmo
def set_keyframe(o: dict[str, Any], t: float, values: Any) -> dict[str, Any]:
    """Objective ``o`` (keyframes) with the keyframe at ``t`` s set to ``values`` (j rows of h), replacing
    one at the same time (within 1 us) or inserted in time order."""
    out = copy.deepcopy(o)
    tr = out["trajectory"]
    frames = [(float(a), v) for a, v in zip(tr.get("times", []), tr.get("values", [])) if abs(float(a) - t) > 1e-6]
    frames = sorted([*frames, (float(t), np.asarray(values, dtype=float).tolist())], key=lambda kv: kv[0])
    tr["times"], tr["values"] = [a for a, _ in frames], [v for _, v in frames]
    return out


def remove_keyframe(o: dict[str, Any], t: float) -> dict[str, Any]:
    """Objective ``o`` (keyframes) without its keyframe at ``t`` s (within 1 us); unchanged if none is."""
    out = copy.deepcopy(o)
    tr = out["trajectory"]
    kept = [(a, v) for a, v in zip(tr.get("times", []), tr.get("values", [])) if abs(float(a) - t) > 1e-6]
    tr["times"], tr["values"] = [a for a, _ in kept], [v for _, v in kept]
    return out


def dragged(o: dict[str, Any], delta: np.ndarray, reference_at_t: np.ndarray | None = None,
            t: float = 0.0) -> dict[str, Any]:
    """Objective ``o`` after its gizmo moved by ``delta`` (3,) m: a targeted type's target moves by delta
    on the objective's axes (every node alike); a keyframes one gets the keyframe at ``t`` s set to
    ``reference_at_t`` (j, h: the reference there before the drag) moved the same way."""
    d = np.asarray(delta, dtype=float)[[ctl.AXES.index(a) for a in o["axes"]]]
    if o["trajectory"]["type"] == "keyframes":
        return set_keyframe(o, t, np.asarray(reference_at_t, dtype=float) + d[:, None])
    out = copy.deepcopy(o)
    out["target"] = (np.asarray(o["target"], dtype=float) + d[None, :]).tolist()
    return out


def gizmo_point(o: dict[str, Any], N: np.ndarray, nodes: Sequence[int], Y: np.ndarray) -> np.ndarray:
    """(3,) where an objective's gizmo sits: the mean of its nodes (``N`` (3, n)), moved on its axes to
    the mean of ``Y`` (j, h), the reference it shows (the target, or the keyframe at the chosen time)."""
    p = np.asarray(N, dtype=float)[:, list(nodes)].mean(axis=1)
    for c, a in enumerate(o["axes"]):
        p[ctl.AXES.index(a)] = float(np.mean(Y[c]))
    return p


# ============================================================================ the list's edits
def with_objective(control: dict[str, Any] | None, k: int | None, o: dict[str, Any]) -> dict[str, Any]:
    """``control`` with objective ``k`` (0-based) replaced by ``o``, or ``o`` appended (``k`` None); a new
    section (feed-forward on, the format's default) when there was none."""
    out = copy.deepcopy(control) if control else {"objectives": [], "feedforward": True}
    objectives = out.setdefault("objectives", [])
    if k is None:
        objectives.append(copy.deepcopy(o))
    else:
        objectives[k] = copy.deepcopy(o)
    return out


def without_objective(control: dict[str, Any] | None, k: int) -> dict[str, Any] | None:
    """``control`` without objective ``k`` (0-based); None (a free response) when it was the last one."""
    out = copy.deepcopy(control) or {"objectives": []}
    del out["objectives"][k]
    return out if out["objectives"] else None


# ============================================================================ the section's settings
@dataclasses.dataclass(frozen=True)
class SettingsForm:
    """The control section's global fields as the editor holds them: ``gamma_min`` / ``gamma_max``
    (N/m: a number or one per string; blank max: none), ``cost``, ``gamma_ref`` (N/m, blank: none),
    ``mode`` (exact or soft), ``epsilon``, ``feedforward``, ``robust`` with ``twist_psi`` (1/s),
    ``twist_weight``, ``axis_point`` (m) and ``axis_dir``, ``actuation`` (gamma or rest_length)."""

    gamma_min: str = "0"
    gamma_max: str = ""
    cost: str = ctl.COSTS[0]
    gamma_ref: str = ""
    mode: str = ctl.MODES[0]
    epsilon: float = 1e-9
    feedforward: bool = True
    robust: bool = False
    twist_psi: float = 10.0
    twist_weight: float = 0.1
    axis_point: tuple[float, float, float] = (0.0, 0.0, 0.0)
    axis_dir: tuple[float, float, float] = (1.0, 0.0, 0.0)
    actuation: str = ctl.ACTUATIONS[0]


def settings_of(control: dict[str, Any] | None) -> SettingsForm:
    """The global fields of ``control`` at the values the run uses (the format's defaults for the absent)."""
    c, d = control or {}, SettingsForm()
    bounds = c.get("bounds") or {}
    r = c.get("robust")
    rb = r or {}
    return SettingsForm(
        gamma_min=values_text(bounds.get("gamma_min", 0)), gamma_max=values_text(bounds.get("gamma_max")),
        cost=c.get("cost", d.cost), gamma_ref=values_text(c.get("gamma_ref")), mode=c.get("mode", d.mode),
        epsilon=float(c.get("epsilon", d.epsilon)), feedforward=bool(c.get("feedforward", True)),
        robust=r is not None, twist_psi=float(rb.get("twist_psi", d.twist_psi)),
        twist_weight=float(rb.get("twist_weight", d.twist_weight)),
        axis_point=tuple(float(x) for x in rb.get("axis_point", d.axis_point)),
        axis_dir=tuple(float(x) for x in rb.get("axis_dir", d.axis_dir)),
        actuation=c.get("actuation", d.actuation),
    )


def with_settings(control: dict[str, Any] | None, f: SettingsForm) -> dict[str, Any]:
    """``control`` with its global fields set from ``f``: a field at the format's default is left out
    (the section stays as short as a hand-written one), the objectives and ``gains`` are kept.
    StructureError when there is no objective to control."""
    if not control or not control.get("objectives"):
        raise StructureError("control settings: add an objective first (a run without one is a free response)")
    d = SettingsForm()
    out = {k: copy.deepcopy(v) for k, v in control.items()
           if k not in ("bounds", "cost", "gamma_ref", "mode", "epsilon", "feedforward", "robust", "actuation")}
    bounds = {"gamma_min": parse_values(f.gamma_min, "gamma_min"), "gamma_max": parse_values(f.gamma_max, "gamma_max")}
    bounds = {k: v for k, v in bounds.items() if v is not None and not (k == "gamma_min" and v == 0)}
    if bounds:
        out["bounds"] = bounds
    gamma_ref = parse_values(f.gamma_ref, "gamma_ref")
    for key, value, default in (("cost", f.cost, d.cost), ("gamma_ref", gamma_ref, None), ("mode", f.mode, d.mode),
                                ("epsilon", float(f.epsilon), d.epsilon), ("actuation", f.actuation, d.actuation)):
        if value is not None and value != default:
            out[key] = value
    out["feedforward"] = bool(f.feedforward)
    if f.robust:
        robust: dict[str, Any] = {"twist_psi": float(f.twist_psi), "twist_weight": float(f.twist_weight)}
        for key, value, default in (("axis_point", f.axis_point, d.axis_point), ("axis_dir", f.axis_dir, d.axis_dir)):
            if tuple(float(x) for x in value) != default:
                robust[key] = [float(x) for x in value]
        out["robust"] = robust
    return out
