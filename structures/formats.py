"""Structure and scenario files: JSON <-> :class:`Structure` / :class:`Scenario`. The only module that parses files.

Two formats, told apart by their ``"format"`` tag:

- ``tensegrity-structure/1``: what is built (nodes, bars, strings, pins, masses); see :func:`structure_from_dict`.
- ``tensegrity-scenario/1``: what to do with it (initial state, loads, duration, step, integrator, control);
  see :func:`scenario_from_dict`. Its ``"structure"`` is a path relative to the scenario's folder, an
  inline structure object, or ``{"preset": NAME, "params": {...}}``. Its ``"control"`` section becomes a
  :class:`~structures.control.ControlSpec` (see :func:`control_from_dict`); the raw section is kept and
  written back unchanged.

Files list nodes one per row (n x 3, metres); in memory node matrices are (3, n) as in the thesis.
Every user mistake raises :class:`StructureError` with one line naming the file, the field and the
member, e.g. ``tbar.json: strings[3].stiffness: must not be negative, got -5.0``. Writing is atomic:
a temporary file in the same folder is renamed over the target, so a failed save leaves no partial file.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from . import limits
from .collisions import ClearanceSettings
from .fileio import atomic_write_text
from .model import (
    DEFAULT_BAR_MASS,
    DEFAULT_BAR_RADIUS,
    DEFAULT_DAMPING,
    DEFAULT_STIFFNESS,
    Structure,
    StructureError,
    member_lengths,
    node_ref,
    out_of_range,
)

if TYPE_CHECKING:
    from .control import ControlSpec
    from .vision.feedback import CameraSettings

__all__ = [
    "STRUCTURE_FORMAT", "SCENARIO_FORMAT", "INTEGRATORS", "Scenario",
    "structure_to_dict", "structure_from_dict", "structure_to_json", "save_structure", "load_structure",
    "scenario_to_dict", "scenario_from_dict", "save_scenario", "load_scenario", "load_any",
    "build_preset", "atomic_write_text", "control_from_dict", "clearance_from_dict",
]

STRUCTURE_FORMAT = "tensegrity-structure/1"
SCENARIO_FORMAT = "tensegrity-scenario/1"
#: Integrators a scenario may name: fixed-step RK4 (the thesis's) and adaptive Dormand-Prince 8(5,3).
INTEGRATORS = ("rk4", "dop853")
ADAPTIVE_INTEGRATORS = ("dop853",)
DEFAULT_DT = 0.001  # s
DEFAULT_INTEGRATOR = "rk4"
DEFAULT_RTOL = 1e-10
DEFAULT_ATOL = 1e-12
#: A pinned node may not be moved by ``initial_nodes`` by more than this, m (as ``simulate`` checks).
PIN_TOLERANCE = 1e-12
#: ``initial_nodes`` must keep every bar's length to this relative tolerance (bars are rigid). Smaller
#: mismatches (rounded coordinates) are left to ``simulate``, which projects onto the bar lengths and warns.
BAR_LENGTH_RTOL = 1e-3
#: A pinned node's ``initial_velocities`` up to this fraction of the scenario's velocity scale
#: (max(1 m/s, its largest |v|)) is round-off (of a user's own projection, say) and is zeroed; more is refused.
PIN_VELOCITY_RTOL = 1e-12

STRUCTURE_FIELDS = ("format", "name", "nodes", "labels", "bars", "strings", "pinned", "node_mass", "meta")
BAR_FIELDS = ("nodes", "mass", "radius")
STRING_FIELDS = ("nodes", "stiffness", "damping", "rest_length")
NODE_MASS_FIELDS = ("node", "mass")
PRESET_FIELDS = ("preset", "params")
SCENARIO_FIELDS = (
    "format", "name", "description", "structure", "initial_nodes", "initial_velocities", "gravity",
    "external_forces", "duration", "dt", "integrator", "rtol", "atol", "output_dt", "control", "clearance",
    "camera",
)
CONTROL_FIELDS = ("objectives", "gains", "bounds", "cost", "gamma_ref", "feedforward", "mode", "epsilon",
                  "actuation", "robust", "avoidance")
CLEARANCE_FIELDS = ("string_radius", "margin", "ground", "design_crossings")
AVOIDANCE_FIELDS = ("d_min", "margin", "rate")
ROBUST_FIELDS = ("twist_psi", "twist_weight", "axis_point", "axis_dir")
OBJECTIVE_FIELDS = ("kind", "nodes", "axes", "target", "trajectory", "psi", "theta", "weight")
GAIN_FIELDS = ("psi", "theta")
BOUND_FIELDS = ("gamma_min", "gamma_max")
DEPLOYMENT_FIELDS = ("type", "profile", "x0", "x1", "duration", "hold")
DEPLOYMENT_PROFILES = ("half-cosine", "quarter-sine")
#: Trajectory types whose reference comes from their own fields, not from the objective's ``target``.
UNTARGETED_TRAJECTORIES = ("sine", "keyframes", "deployment")
#: Closed-loop runs act once per fixed step.
CONTROL_INTEGRATOR = "rk4"


# ====================================================================== small checkers
# Each raises StructureError("<where>: <message>"); the public entry points prefix the file name.

def _fail(where: str, message: str) -> None:
    raise StructureError(f"{where}: {message}" if where else message)


def _show(value: Any) -> str:
    """A short rendering of a user's value for a message: strings quoted, numbers as JSON spells them."""
    if isinstance(value, str):
        text = repr(value)
    elif isinstance(value, float) and not math.isfinite(value):
        text = "NaN" if math.isnan(value) else ("Infinity" if value > 0 else "-Infinity")
    elif isinstance(value, dict):
        text = "an object"
    elif isinstance(value, (list, tuple)):
        text = "a list" if value else "an empty list"
    else:
        try:
            text = json.dumps(value)
        except (TypeError, ValueError):
            text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def _sub(where: str, key: str | int) -> str:
    """The path of a child: ``bars`` + 1 -> ``bars[1]``, ``bars[1]`` + ``mass`` -> ``bars[1].mass``."""
    if isinstance(key, int):
        return f"{where}[{key}]"
    return f"{where}.{key}" if where else key


def _number(value: Any, where: str) -> float:
    """A finite JSON number (bools are not numbers)."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, float, np.integer, np.floating)):
        _fail(where, f"expected a number, got {_show(value)}")
    try:
        x = float(value)
    except OverflowError:
        x = math.inf
    if not math.isfinite(x):
        _fail(where, f"must be a finite number, got {_show(x)}")
    return x


def _positive(value: Any, where: str, unit: str = "") -> float:
    x = _number(value, where)
    if x <= 0:
        _fail(where, f"must be positive, got {x!r}{unit}")
    return x


def _index(value: Any, where: str) -> int:
    """A node index: a whole number (``2`` or ``2.0``)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        _fail(where, f"expected a node index (a whole number), got {_show(value)}")
    if isinstance(value, float) and not (math.isfinite(value) and value.is_integer()):
        _fail(where, f"expected a node index (a whole number), got {_show(value)}")
    return int(value)


def _node_in_range(value: Any, where: str, n: int) -> int:
    i = _index(value, where)
    if not 0 <= i < n:
        _fail(where, out_of_range(i, n))
    return i


def _string(value: Any, where: str) -> str:
    if not isinstance(value, str):
        _fail(where, f"expected a string, got {_show(value)}")
    return value


def _list(value: Any, where: str, what: str = "a list") -> list:
    if not isinstance(value, list):
        _fail(where, f"expected {what}, got {_show(value)}")
    return value


def _object(value: Any, where: str, known: Sequence[str] | None, what: str = "an object") -> dict:
    """A JSON object whose keys are all in ``known`` (any keys when ``known`` is None)."""
    if not isinstance(value, dict):
        _fail(where, f"expected {what}, got {_show(value)}")
    if known is not None:
        for key in value:
            if key not in known:
                inside = f" in {where}" if where else ""
                raise StructureError(f"unknown field {key!r}{inside} (known: {', '.join(known)})")
    return value


def _required(obj: dict, key: str, where: str) -> Any:
    if key not in obj:
        inside = f" in {where}" if where else ""
        raise StructureError(f"missing field {key!r}{inside}")
    return obj[key]


def _raw(value: Any, where: str, _depth: int = 0, _top: str | None = None) -> Any:
    """Free-form JSON (``meta``, ``control``, preset ``params``), checked to be writable back as strict JSON.

    Returns a plain copy: tuples become lists, numpy scalars and arrays become Python numbers and lists.
    Lists and objects nested deeper than :data:`structures.limits.MAX_JSON_DEPTH` are refused, naming the
    field (so a 10,000-deep ``meta`` never reaches Python's recursion limit, here or when it is written).
    """
    top = where if _top is None else _top
    if _depth >= limits.MAX_JSON_DEPTH and isinstance(value, (dict, list, tuple, np.ndarray)):
        _fail(top, f"lists and objects nested more than {limits.MAX_JSON_DEPTH} levels deep (at {where[:60]}"
                   f"{'...' if len(where) > 60 else ''})")
    if isinstance(value, dict):
        out = {}
        for k, v in value.items():
            if not isinstance(k, str):
                _fail(where, f"object keys must be strings, got {_show(k)}")
            out[k] = _raw(v, _sub(where, k), _depth + 1, top)
        return out
    if isinstance(value, np.ndarray):
        value = value.tolist()
    if isinstance(value, (list, tuple)):
        return [_raw(v, _sub(where, i), _depth + 1, top) for i, v in enumerate(value)]
    if isinstance(value, np.generic):
        value = value.item()
    if value is None or isinstance(value, (str, bool, int)):
        return value
    if isinstance(value, float):
        if not math.isfinite(value):
            _fail(where, f"must be a finite number, got {_show(value)} (JSON files may not hold NaN or Infinity)")
        return value
    _fail(where, f"cannot be written to JSON (type {type(value).__name__})")


def _points(value: Any, where: str, rows: int | None = None) -> np.ndarray:
    """An n x 2|3 list of points (2-element points get z = 0) -> a (3, n) float matrix."""
    pts = _list(value, where, "a list of [x, y, z] points")
    if rows is not None and len(pts) != rows:
        _fail(where, f"expected {rows} rows (one per node), got {len(pts)}")
    out = np.zeros((3, len(pts)))
    for i, p in enumerate(pts):
        w = _sub(where, i)
        if not isinstance(p, list):
            _fail(w, f"expected a point [x, y, z], got {_show(p)}")
        if len(p) not in (2, 3):
            _fail(w, f"expected 2 or 3 coordinates, got {len(p)} (points are listed one per row as [x, y, z])")
        for j, c in enumerate(p):
            out[j, i] = _number(c, _sub(w, j))
    return out


def _vector3(value: Any, where: str) -> np.ndarray:
    v = _list(value, where, "a list [x, y, z]")
    if len(v) != 3:
        _fail(where, f"expected 3 components [x, y, z], got {len(v)}")
    return np.array([_number(c, _sub(where, j)) for j, c in enumerate(v)])


def _check_format(obj: dict, expected: str, required: bool) -> None:
    if "format" not in obj:
        if required:
            raise StructureError(f"missing field 'format' (expected {expected})")
        return
    tag = _string(obj["format"], "format")
    if tag == expected:
        return
    other = {STRUCTURE_FORMAT: "a structure", SCENARIO_FORMAT: "a scenario"}
    if tag in other:
        raise StructureError(f"format: this is {other[tag]} file ({tag}), expected {other[expected]} ({expected})")
    raise StructureError(f"unknown format {tag!r} (expected {expected})")


def _prefixed(prefix: str, exc: StructureError) -> StructureError:
    return StructureError(f"{prefix}: {exc}")


# ====================================================================== reading and writing files

def _read_json(path: str | os.PathLike) -> Any:
    """Parse a JSON file; every failure (missing, unreadable, too large, too deep, not UTF-8, bad JSON) is a
    StructureError. The limits are :mod:`structures.limits`'s."""
    return limits.read_json(path)


def _dumps(value: Any, indent: int = 0, width: int = 100, expand: bool = True) -> str:
    """Readable strict JSON: a list or object goes on one line when it fits, else one item per line.

    Floats are written by ``repr`` (via :mod:`json`), so they read back bit for bit.
    """
    flat = json.dumps(value, allow_nan=False, ensure_ascii=False)
    if not isinstance(value, (dict, list)) or not value or (not expand and indent + len(flat) <= width):
        return flat
    pad = " " * (indent + 2)
    if isinstance(value, dict):
        # At the top level, lists of points or members go one item per line even when they would fit.
        items = [f"{pad}{json.dumps(k, ensure_ascii=False)}: "
                 f"{_dumps(v, indent + 2, width, expand and _is_table(v))}" for k, v in value.items()]
        return "{\n" + ",\n".join(items) + "\n" + " " * indent + "}"
    items = [pad + _dumps(v, indent + 2, width, False) for v in value]
    return "[\n" + ",\n".join(items) + "\n" + " " * indent + "]"


def _is_table(value: Any) -> bool:
    return isinstance(value, list) and len(value) > 1 and all(isinstance(v, (list, dict)) for v in value)


# ====================================================================== structures

def structure_to_dict(structure: Structure) -> dict[str, Any]:
    """The structure as a ``tensegrity-structure/1`` object, every field written explicitly.

    Point masses are listed for nodes whose mass is not +0.0 (so ``-0.0`` survives too).
    Raises StructureError if ``meta`` holds something JSON cannot store.
    """
    s = structure
    node_mass = [{"node": i, "mass": float(m)} for i, m in enumerate(s.node_mass)
                 if m != 0.0 or math.copysign(1.0, m) < 0]
    return {
        "format": STRUCTURE_FORMAT,
        "name": s.name,
        "nodes": [[float(x) for x in col] for col in s.N.T],
        "labels": list(s.labels),
        "bars": [{"nodes": [int(a), int(b)], "mass": float(m), "radius": float(r)}
                 for (a, b), m, r in zip(s.bars, s.bar_mass, s.bar_radius)],
        "strings": [{"nodes": [int(a), int(b)], "stiffness": float(k), "damping": float(z), "rest_length": float(rho)}
                    for (a, b), k, z, rho in zip(s.strings, s.stiffness, s.damping, s.rest_length)],
        "pinned": [int(p) for p in s.pinned],
        "node_mass": node_mass,
        "meta": _raw(s.meta, "meta"),
    }


def _members(value: Any, field: str, known: Sequence[str], n: int) -> tuple[np.ndarray, list[dict]]:
    """Parse ``bars`` or ``strings``: (m, 2) node pairs and each member's object (for its properties)."""
    entries = _list(value, field)
    pairs = np.zeros((len(entries), 2), dtype=np.int64)
    for i, e in enumerate(entries):
        w = _sub(field, i)
        _object(e, w, known, 'an object like {"nodes": [0, 1]}')
        nodes = _list(_required(e, "nodes", w), _sub(w, "nodes"), "a list of 2 node indices")
        if len(nodes) != 2:
            _fail(_sub(w, "nodes"), f"expected 2 node indices, got {len(nodes)}")
        a, b = (_node_in_range(v, _sub(_sub(w, "nodes"), j), n) for j, v in enumerate(nodes))
        if a == b:
            _fail(_sub(w, "nodes"), f"joins {node_ref(a)} to itself")
        pairs[i] = a, b
    return pairs, entries


def _member_values(entries: list[dict], field: str, key: str, default: float | None) -> np.ndarray:
    """One property of every member; ``default`` where absent (NaN marks 'compute later' when None)."""
    out = np.empty(len(entries))
    for i, e in enumerate(entries):
        out[i] = _number(e[key], _sub(_sub(field, i), key)) if key in e else (np.nan if default is None else default)
    return out


def _pins(value: Any, n: int) -> list[int]:
    pins: list[int] = []
    first: dict[int, int] = {}
    for i, v in enumerate(_list(value, "pinned", "a list of node indices")):
        p = _node_in_range(v, _sub("pinned", i), n)
        if p in first:
            _fail(_sub("pinned", i), f"{node_ref(p)} is pinned twice (also pinned[{first[p]}])")
        first[p] = i
        pins.append(p)
    return pins


def _node_masses(value: Any, n: int) -> np.ndarray:
    masses = np.zeros(n)
    entries = _list(value, "node_mass", 'a list of {"node": i, "mass": m} objects')
    first: dict[int, int] = {}
    for i, e in enumerate(entries):
        w = _sub("node_mass", i)
        _object(e, w, NODE_MASS_FIELDS, 'an object like {"node": 0, "mass": 0.5}')
        node = _node_in_range(_required(e, "node", w), _sub(w, "node"), n)
        if node in first:
            _fail(_sub(w, "node"), f"{node_ref(node)} already has a mass (node_mass[{first[node]}])")
        first[node] = i
        mass = _number(_required(e, "mass", w), _sub(w, "mass"))
        if mass < 0:
            _fail(_sub(w, "mass"), f"must not be negative, got {mass!r}")
        masses[node] = mass
    return masses


def _labels(value: Any, n: int) -> list[str]:
    labels = _list(value, "labels", "a list of strings")
    if len(labels) != n:
        _fail("labels", f"expected {n} labels (one per node), got {len(labels)}")
    return [_string(s, _sub("labels", i)) for i, s in enumerate(labels)]


def _string_lengths(N: np.ndarray, pairs: np.ndarray) -> np.ndarray:
    """String lengths exactly as :meth:`Structure.build` computes its default rest lengths."""
    return member_lengths(N, pairs)


def _parse_structure(d: Any, require_format: bool) -> Structure:
    """Parse a structure object; errors carry the field and member but not the file."""
    obj = _object(d, "", None, "a JSON object at the top level")
    _check_format(obj, STRUCTURE_FORMAT, require_format)  # before the fields: a scenario is not a typo'd structure
    _object(obj, "", STRUCTURE_FIELDS)
    name = _string(obj.get("name", ""), "name")
    N = _points(_required(obj, "nodes", ""), "nodes")
    n = N.shape[1]
    if n == 0:
        _fail("nodes", "a structure needs at least one node")
    labels = _labels(obj["labels"], n) if "labels" in obj else None
    bars, bar_entries = _members(obj.get("bars", []), "bars", BAR_FIELDS, n)
    strings, string_entries = _members(obj.get("strings", []), "strings", STRING_FIELDS, n)
    rest = _member_values(string_entries, "strings", "rest_length", None)
    missing = np.isnan(rest)
    rest[missing] = _string_lengths(N, strings)[missing]
    pins = _pins(obj.get("pinned", []), n)
    node_mass = _node_masses(obj.get("node_mass", []), n)
    meta = _object(obj.get("meta", {}), "meta", None)
    return Structure.build(
        N, bars, strings,
        bar_mass=_member_values(bar_entries, "bars", "mass", DEFAULT_BAR_MASS),
        bar_radius=_member_values(bar_entries, "bars", "radius", DEFAULT_BAR_RADIUS),
        stiffness=_member_values(string_entries, "strings", "stiffness", DEFAULT_STIFFNESS),
        damping=_member_values(string_entries, "strings", "damping", DEFAULT_DAMPING),
        rest_length=rest, pinned=pins, node_mass=node_mass, labels=labels, name=name,
        meta=_raw(meta, "meta"),
    )


def structure_from_dict(d: Any, source: str = "<dict>") -> Structure:
    """Build a :class:`Structure` from a ``tensegrity-structure/1`` object (as :func:`json.load` gives it).

    Defaults: bar mass 1 kg, radius 0 m, stiffness 100 N/m, damping 0 N s/m, rest length = the string's
    length in ``nodes``. Raises StructureError ``"<source>: <field>: <message>"`` on any mistake.
    """
    try:
        return _parse_structure(d, require_format=True)
    except StructureError as exc:
        raise _prefixed(source, exc) from None


def structure_to_json(structure: Structure) -> str:
    """The structure as readable ``tensegrity-structure/1`` JSON text (what :func:`save_structure` writes)."""
    return _dumps(structure_to_dict(structure)) + "\n"


def save_structure(structure: Structure, path: str | os.PathLike) -> None:
    """Write ``structure`` to ``path`` as ``tensegrity-structure/1`` JSON, atomically."""
    try:
        text = structure_to_json(structure)
    except StructureError as exc:
        raise _prefixed(str(path), exc) from None
    atomic_write_text(path, text)


def load_structure(path: str | os.PathLike) -> Structure:
    """Read a ``tensegrity-structure/1`` file. Raises StructureError naming the file, field and member."""
    return structure_from_dict(_read_json(path), source=str(path))


# ====================================================================== presets

def build_preset(name: Any, params: Any = None) -> Structure:
    """``structures.presets.build(name, params)`` with every failure turned into a one-line StructureError.

    An unknown name lists the known presets; a preset's own ValueError/KeyError/TypeError about its
    parameters is reported as ``params: ...``.
    """
    name = _string(name, "preset")
    params = _raw(_object(params if params is not None else {}, "params", None), "params")
    try:
        from . import presets
    except ModuleNotFoundError as exc:
        if exc.name != f"{__package__}.presets":
            raise
        raise StructureError("presets are not available (structures.presets is not installed)") from None
    known = [str(p["name"]) for p in presets.describe()]
    if name not in known:
        _fail("preset", f"unknown preset {name!r} (known: {', '.join(known)})")
    try:
        return presets.build(name, params)
    except StructureError:
        raise
    except KeyError as exc:
        raise StructureError(f"params: preset {name!r}: unknown parameter {exc.args[0]!r}") from None
    except (ValueError, TypeError) as exc:
        raise StructureError(f"params: preset {name!r}: {exc}") from None


# ====================================================================== control

def _opt(obj: dict, key: str, default: Any = None) -> Any:
    """``obj[key]``, or ``default`` when the key is absent or null."""
    value = obj.get(key)
    return default if value is None else value


def _gain(value: Any, where: str) -> float | list:
    """A gain as written: a number, a list of diagonal values or a list of matrix rows (numbers checked)."""
    if not isinstance(value, list):
        return _number(value, where)
    if value and all(isinstance(row, list) for row in value):
        rows = [[_number(x, _sub(_sub(where, i), j)) for j, x in enumerate(row)] for i, row in enumerate(value)]
        if len({len(r) for r in rows}) > 1:
            _fail(where, f"matrix rows differ in length ({', '.join(str(len(r)) for r in rows)})")
        return rows
    return [_number(x, _sub(where, i)) for i, x in enumerate(value)]


def _per_string(value: Any, where: str, alpha: int) -> float | np.ndarray:
    """A force density: one number for every string, or a list of ``alpha`` values (one per string), N/m."""
    if not isinstance(value, list):
        return _number(value, where)
    if len(value) != alpha:
        _fail(where, f"expected a number or {alpha} values (one per string), got {len(value)} values")
    return np.array([_number(x, _sub(where, i)) for i, x in enumerate(value)])


def _objective_nodes(value: Any, where: str, s: Structure) -> list[int]:
    """The nodes of interest: a list of free node indices, or ``"free"`` for every free node."""
    if isinstance(value, str):
        if value != "free":
            _fail(where, f'expected a list of node indices or "free", got {_show(value)}')
        if not len(s.free):
            _fail(where, '"free": the structure has no free nodes')
        return [int(i) for i in s.free]
    items = _list(value, where, 'a list of node indices or "free"')
    if not items:
        _fail(where, "needs at least one node")
    first: dict[int, int] = {}
    for i, v in enumerate(items):
        p = _node_in_range(v, _sub(where, i), s.n)
        if p in first:
            _fail(_sub(where, i), f"{node_ref(p, s.labels)} is listed twice (also {where}[{first[p]}])")
        if s.pinned_mask[p]:
            _fail(_sub(where, i), f"{node_ref(p, s.labels)} is pinned and cannot be moved")
        first[p] = i
    return list(first)


def _plural(count: int, word: str) -> str:
    return f"{count} {word}" + ("" if count == 1 else "s")


def _target(value: Any, where: str, h: int, j: int) -> np.ndarray:
    """``target``: one row per node of its j selected axes -> Ybar (j, h)."""
    expected = f"expected {_plural(h, 'row')} (one per node) of {_plural(j, 'value')}"
    if not isinstance(value, list):
        _fail(where, f"{expected}, got {_show(value)}")
    if len(value) != h:
        _fail(where, f"{expected}, got {_plural(len(value), 'row')}")
    out = np.zeros((j, h))
    for i, row in enumerate(value):
        if not isinstance(row, list):
            _fail(where, f"{expected}, got row {i} = {_show(row)}")
        if len(row) != j:
            _fail(where, f"{expected}, got row {i} with {_plural(len(row), 'value')}")
        for a, x in enumerate(row):
            out[a, i] = _number(x, _sub(_sub(where, i), a))
    return out


def _deployment_reference(traj: dict, where: str, s: Structure, axes_idx: list[int], nodes: list[int]) -> Any:
    """``{"type": "deployment", ...}``: L N(t) R of the T_kD_1 kinematic model (Sec. 4.3)."""
    from . import trajectories

    _object(traj, where, DEPLOYMENT_FIELDS)
    try:
        trajectories.DeploymentModel(s)
    except StructureError as exc:
        preset = s.meta.get("preset") if isinstance(s.meta, dict) else None
        if preset in ("tkd1", "t2d1-arm"):
            _fail(_sub(where, "type"), f"'deployment': {exc}")
        got = f"preset {preset!r}" if isinstance(preset, str) else "a structure from no preset"
        _fail(_sub(where, "type"), f"'deployment' needs a structure of the tkd1 or t2d1-arm presets, got {got}")
    profile = _string(_opt(traj, "profile", "half-cosine"), _sub(where, "profile"))
    if profile not in DEPLOYMENT_PROFILES:
        _fail(_sub(where, "profile"), f"unknown profile {profile!r} (known: {', '.join(DEPLOYMENT_PROFILES)})")
    x0 = None if traj.get("x0") is None else _number(traj["x0"], _sub(where, "x0"))
    x1 = _number(_opt(traj, "x1", 7.0), _sub(where, "x1"))
    T = _positive(_opt(traj, "duration", 3.0), _sub(where, "duration"), " s")
    trajectories._check_rates(_sub(where, "duration"), 2.0 * max(abs(x1), abs(x0 or 0.0)), 1.0 / T)
    hold = _number(_opt(traj, "hold", 2.0), _sub(where, "hold"))
    if hold < 0:
        _fail(_sub(where, "hold"), f"must not be negative, got {hold!r} s")
    try:
        node_ref = trajectories.arm_deployment_reference(s, profile=profile, x0=x0, x1=x1, T=T, hold=hold)
    except StructureError as exc:
        key = str(exc).partition(":")[0]
        if key in DEPLOYMENT_FIELDS:  # "x1: must be in ..." -> "<where>.x1: must be in ..."
            raise StructureError(f"{where}.{exc}") from None
        raise _prefixed(where, exc) from None
    R = np.zeros((s.n, len(nodes)))
    R[nodes, np.arange(len(nodes))] = 1.0
    return trajectories.Projected(node_ref, np.eye(3)[axes_idx], R)


def _objective(e: Any, where: str, s: Structure, N0: np.ndarray, Nd0: np.ndarray, gains: dict) -> Any:
    from . import control, trajectories

    o = _object(e, where, OBJECTIVE_FIELDS, 'an object like {"kind": "position", "nodes": [0], "axes": "xy"}')
    kind = _string(_required(o, "kind", where), _sub(where, "kind"))
    if kind not in control.KINDS:
        _fail(_sub(where, "kind"), f"unknown kind {kind!r} (known: {', '.join(control.KINDS)})")
    nodes = _objective_nodes(_required(o, "nodes", where), _sub(where, "nodes"), s)
    axes = _string(_required(o, "axes", where), _sub(where, "axes"))
    if not axes or any(a not in control.AXES for a in axes) or len(set(axes)) != len(axes):
        _fail(_sub(where, "axes"), f"expected distinct letters from 'xyz', got {axes!r}")
    h, j = len(nodes), len(axes)
    ax = [control.AXES.index(a) for a in axes]
    traj = _raw(_object(_opt(o, "trajectory", {"type": "hold"}), _sub(where, "trajectory"), None,
                        'an object like {"type": "hold"}'), _sub(where, "trajectory"))
    tw = _sub(where, "trajectory")
    ttype = traj.get("type")
    known = (*trajectories.TRAJECTORY_TYPES, "deployment")
    if ttype not in known:
        what = "missing" if ttype is None else f"unknown type {_show(ttype)}"
        _fail(_sub(tw, "type"), f"{what} (known: {', '.join(known)})")
    target = None
    if o.get("target") is not None:
        if ttype in UNTARGETED_TRAJECTORIES:
            _fail(_sub(where, "target"), f"not used by trajectory type {ttype!r} (its own fields set the reference)")
        target = _target(o["target"], _sub(where, "target"), h, j)
    if ttype == "deployment":
        if kind != "position":
            _fail(_sub(tw, "type"), f"'deployment' gives positions; it needs a position objective, not {kind!r}")
        reference = _deployment_reference(traj, tw, s, ax, nodes)
    else:
        # ramps and profiles start from the objective's coordinates now: positions, velocities, or zero
        base = {"position": N0, "velocity": Nd0}.get(kind, np.zeros_like(N0))
        reference = trajectories.reference_from_dict(traj, base[np.ix_(ax, nodes)], target, tw)
    try:
        reference(0.0)
    except StructureError as exc:
        raise _prefixed(tw, exc) from None
    used = {"psi": kind != "acceleration", "theta": kind == "position"}
    gain_values: dict[str, Any] = {}
    for name in GAIN_FIELDS:
        if o.get(name) is not None:
            if not used[name]:
                why = "E_a = 0 has no gains (Eq. 3.24)" if kind == "acceleration" else \
                    "only position objectives have a stiffness gain (Eq. 3.20 has psi only)"
                _fail(_sub(where, name), f"not used by a{'n' if kind[0] in 'aeiou' else ''} {kind} objective: {why}")
            gain_values[name] = _gain(o[name], _sub(where, name))
        elif used[name] and gains.get(name) is not None:
            gain_values[name] = _gain(gains[name], f"control.gains.{name}")
            try:  # a default that does not fit this objective
                control.as_gain(gain_values[name], h, f"control.gains.{name}")
            except StructureError as exc:
                raise StructureError(f"{exc} (the default for {where}, which has {_plural(h, 'node')})") from None
        else:
            gain_values[name] = 1.0
    weight = _positive(_opt(o, "weight", 1.0), _sub(where, "weight"))
    return control.Objective.make(kind, nodes, axes, reference, psi=gain_values["psi"], theta=gain_values["theta"],
                                  weight=weight, field=where)


def clearance_from_dict(d: Any, where: str = "clearance") -> ClearanceSettings:
    """A scenario's ``"clearance"`` section (None: the defaults) as :class:`ClearanceSettings`:
    ``string_radius`` m, ``margin`` m, ``ground`` (z0 m or null), ``design_crossings`` ("exempt"/"count")."""
    if d is None:
        return ClearanceSettings()
    c = _object(d, where, CLEARANCE_FIELDS)
    fields: dict[str, Any] = {}
    for key in ("string_radius", "margin"):
        if _opt(c, key) is not None:
            fields[key] = _number(c[key], _sub(where, key))
    if _opt(c, "ground") is not None:
        fields["ground"] = _number(c["ground"], _sub(where, "ground"))
    if _opt(c, "design_crossings") is not None:
        fields["design_crossings"] = _string(c["design_crossings"], _sub(where, "design_crossings"))
    return ClearanceSettings(**fields)


def _avoidance(d: Any, clearance: ClearanceSettings) -> "Avoidance":
    """``control.avoidance`` (an object of d_min, margin, rate; absent fields take the defaults)."""
    from .avoidance import AVOIDANCE_DEFAULTS, Avoidance

    a = _object(d, "control.avoidance", AVOIDANCE_FIELDS)
    values = {key: _number(_opt(a, key, default), _sub("control.avoidance", key))
              for key, default in AVOIDANCE_DEFAULTS.items()}
    return Avoidance(clearance=clearance, **values)


def _parse_control(d: Any, s: Structure, N0: np.ndarray, Nd0: np.ndarray,
                   clearance: ClearanceSettings | None = None) -> "ControlSpec":
    from . import control

    c = _object(d, "control", CONTROL_FIELDS, 'an object like {"objectives": [...]}')
    if s.alpha == 0:
        _fail("control", "the structure has no strings to actuate")
    gains = _object(_opt(c, "gains", {}), "control.gains", GAIN_FIELDS)
    entries = _list(_required(c, "objectives", "control"), "control.objectives", "a list of objectives")
    if not entries:
        _fail("control.objectives", "needs at least one objective")
    objectives = tuple(_objective(e, _sub("control.objectives", k), s, N0, Nd0, gains)
                       for k, e in enumerate(entries))
    bounds = _object(_opt(c, "bounds", {}), "control.bounds", BOUND_FIELDS)
    lo = _per_string(_opt(bounds, "gamma_min", 0.0), "control.bounds.gamma_min", s.alpha)
    lo_all = np.broadcast_to(lo, (s.alpha,))
    if lo_all.min() < 0:
        i = int(np.argmin(lo_all))
        where = "control.bounds.gamma_min" + (f"[{i}]" if np.ndim(lo) else "")
        _fail(where, f"must not be negative (strings cannot push), got {float(lo_all[i])!r}")
    hi = None
    if bounds.get("gamma_max") is not None:
        hi = _per_string(bounds["gamma_max"], "control.bounds.gamma_max", s.alpha)
        bad = np.flatnonzero(np.broadcast_to(hi, (s.alpha,)) < lo_all)
        if len(bad):
            i = int(bad[0])
            where = "control.bounds.gamma_max" + (f"[{i}]" if np.ndim(hi) else "")
            _fail(where, f"must be at least gamma_min ({float(lo_all[i])!r}), got "
                         f"{float(np.broadcast_to(hi, (s.alpha,))[i])!r}")
    gamma_ref = None
    if c.get("gamma_ref") is not None:
        gamma_ref = _per_string(c["gamma_ref"], "control.gamma_ref", s.alpha)
    fields: dict[str, Any] = {}
    for key, default, known in (("cost", "l2", control.COSTS), ("mode", "exact", control.MODES),
                                ("actuation", "gamma", control.ACTUATIONS)):
        fields[key] = _string(_opt(c, key, default), _sub("control", key))
        if fields[key] not in known:
            _fail(_sub("control", key), f"unknown {key} {fields[key]!r} (known: {', '.join(known)})")
    feedforward = _opt(c, "feedforward", True)
    if not isinstance(feedforward, bool):
        _fail("control.feedforward", f"expected true or false, got {_show(feedforward)}")
    epsilon = _number(_opt(c, "epsilon", 1e-9), "control.epsilon")
    if fields["actuation"] == "rest_length":
        bad = np.flatnonzero(s.stiffness <= 0)
        if len(bad):
            _fail("control.actuation", f"strings[{bad[0]}] has no stiffness, so it cannot be driven through its "
                                       "rest length")
    if _opt(c, "avoidance") is not None:
        fields["avoidance"] = _avoidance(c["avoidance"], clearance or ClearanceSettings())
    spec = control.ControlSpec(objectives, gamma_min=lo, gamma_max=hi, gamma_ref=gamma_ref,
                               feedforward=feedforward, epsilon=epsilon, **fields)
    if c.get("robust") is not None:
        r = _object(c["robust"], "control.robust", ROBUST_FIELDS)
        psi = _number(_opt(r, "twist_psi", 10.0), "control.robust.twist_psi")
        weight = _number(_opt(r, "twist_weight", 0.1), "control.robust.twist_weight")
        point = _vector3(_opt(r, "axis_point", [0.0, 0.0, 0.0]), "control.robust.axis_point")
        axis = _vector3(_opt(r, "axis_dir", [1.0, 0.0, 0.0]), "control.robust.axis_dir")
        if not np.any(axis):
            _fail("control.robust.axis_dir", "must not be zero")
        if psi <= 0 or weight <= 0:
            _fail("control.robust", f"twist_psi and twist_weight must be positive, got {psi!r}, {weight!r}")
        spec = control.with_twist_damping(spec, s, psi=psi, weight=weight, axis_point=point, axis_dir=axis)
    return spec


def control_from_dict(d: Any, structure: Structure, initial_nodes: np.ndarray | None = None,
                      source: str = "<scenario>", initial_velocities: np.ndarray | None = None,
                      clearance: ClearanceSettings | None = None) -> "ControlSpec":
    """A scenario's ``"control"`` section as a :class:`~structures.control.ControlSpec`.

    ``initial_nodes`` (3, n) (default ``structure.N``) and ``initial_velocities`` (default at rest) are where
    the run starts: references that move (ramp, minjerk, profiles) start from the objective's coordinates
    there (``L N0 R`` for position objectives, ``L N0' R`` for velocity ones, 0 for acceleration ones).
    ``target`` lists one row per node of its selected axes, so Ybar = target^T is (j, h). ``"nodes": "free"``
    means every free node. ``clearance``: the scenario's member capsules and ground, which
    ``control.avoidance`` keeps clear (default :class:`ClearanceSettings`). Raises StructureError
    ``"<source>: control.<field>: <message>"``.
    """
    N0 = np.asarray(structure.N if initial_nodes is None else initial_nodes, dtype=float)
    Nd0 = np.zeros_like(N0) if initial_velocities is None else np.asarray(initial_velocities, dtype=float)
    try:
        return _parse_control(d, structure, N0, Nd0, clearance)
    except StructureError as exc:
        raise _prefixed(source, exc) from None


# ====================================================================== scenarios

def _read_only(a: np.ndarray | None) -> np.ndarray | None:
    if a is None:
        return None
    a = np.array(a, dtype=float, copy=True)
    a.setflags(write=False)
    return a


@dataclasses.dataclass(frozen=True, eq=False)
class Scenario:
    """A run: a resolved :class:`Structure` plus what to do with it. Validated on construction.

    Attributes (arrays read-only, node matrices (3, n) like ``Structure.N``):
        structure: the structure to simulate.
        duration: simulated time, s (> 0).
        dt: integration step, s (0 < dt <= duration); the first step for adaptive integrators.
        integrator: one of :data:`INTEGRATORS`.
        rtol, atol: tolerances of adaptive integrators (ignored by rk4).
        output_dt: sampling of the stored trajectory, s; None means every ``dt`` (see :attr:`output_step`).
        initial_nodes: (3, n) starting positions, m; None means ``structure.N``.
        initial_velocities: (3, n) starting velocities, m/s; None means at rest.
        gravity: (3,) acceleration, m/s^2; None means none.
        external_forces: (3, n) constant external node forces W, N; None means none.
        control: the raw ``control`` section as written (what :func:`save_scenario` writes back), or None.
        control_spec: the :class:`~structures.control.ControlSpec` parsed from ``control`` at the initial
            state (:func:`control_from_dict`), or None for an open-loop run. Given explicitly (with or
            without ``control``), it is kept as is; only ``control`` is ever saved.
        name, description: free text.
        source: the file it came from (used in messages), or ``"<scenario>"``.
        structure_ref: where the structure came from: a path as written, ``"inline"`` or ``"preset NAME"``.
        clearance: how the run's member clearance is measured (and what ``control.avoidance`` keeps clear):
            the ``clearance`` section, :class:`~structures.collisions.ClearanceSettings`.
        camera: camera feedback, the ``camera`` section (:class:`structures.vision.feedback.CameraSettings`:
            the controller sees the stereo camera's estimate), or None: it reads the exact state.
    """

    structure: Structure
    duration: float
    dt: float = DEFAULT_DT
    integrator: str = DEFAULT_INTEGRATOR
    rtol: float = DEFAULT_RTOL
    atol: float = DEFAULT_ATOL
    output_dt: float | None = None
    initial_nodes: np.ndarray | None = None
    initial_velocities: np.ndarray | None = None
    gravity: np.ndarray | None = None
    external_forces: np.ndarray | None = None
    control: Any = None
    control_spec: "ControlSpec | None" = None
    name: str = ""
    description: str = ""
    source: str = "<scenario>"
    structure_ref: str = "inline"
    clearance: ClearanceSettings = ClearanceSettings()
    camera: "CameraSettings | None" = None

    def __post_init__(self) -> None:
        for f in ("initial_nodes", "initial_velocities", "gravity", "external_forces"):
            object.__setattr__(self, f, _read_only(getattr(self, f)))
        try:
            _check_run(self)
        except StructureError as exc:
            raise _prefixed(self.source, exc) from None
        if self.initial_velocities is not None:  # checked above: what a pin holds is round-off
            object.__setattr__(self, "initial_velocities", _read_only(
                _pinned_velocities_zeroed(self.structure, self.initial_velocities)))
        for f in ("duration", "dt", "rtol", "atol", "output_dt"):
            if getattr(self, f) is not None:
                object.__setattr__(self, f, float(getattr(self, f)))
        if self.control is not None and self.control_spec is None:
            object.__setattr__(self, "control_spec", control_from_dict(
                self.control, self.structure, self.start_nodes, self.source, self.initial_velocities,
                self.clearance))

    @property
    def output_step(self) -> float:
        """The trajectory's sampling interval, s: ``output_dt``, or ``dt`` when that is None."""
        return self.dt if self.output_dt is None else self.output_dt

    @property
    def start_nodes(self) -> np.ndarray:
        """(3, n) positions at t = 0: ``initial_nodes`` or the structure's reference ``N``."""
        return self.structure.N if self.initial_nodes is None else self.initial_nodes

    def replace(self, **changes: Any) -> "Scenario":
        """A copy with some fields replaced, validated again. The control section is parsed again when the
        structure, the initial state or ``control`` change (unless ``control_spec`` is given too)."""
        if "control_spec" not in changes and (self.control is not None or changes.get("control") is not None) \
                and changes.keys() & {"structure", "initial_nodes", "initial_velocities", "control", "clearance"}:
            changes["control_spec"] = None
        return dataclasses.replace(self, **changes)

    def simulate_kwargs(self) -> dict[str, Any]:
        """Keyword arguments for ``structures.simulate.simulate(structure, **kwargs)`` (closed loop when the
        scenario has control)."""
        return {
            "duration": self.duration, "dt": self.dt, "initial_nodes": self.initial_nodes,
            "initial_velocities": self.initial_velocities, "gravity": self.gravity, "W": self.external_forces,
            "integrator": self.integrator, "rtol": self.rtol, "atol": self.atol, "output_dt": self.output_step,
            "control": self.control_spec, "clearance": self.clearance,
            **({"camera": self.camera} if self.camera is not None else {}),
        }


def _check_run(sc: Scenario) -> None:
    """Check a scenario's run fields against each other and against its structure (no file prefix)."""
    if not isinstance(sc.structure, Structure):
        _fail("structure", f"expected a Structure, got {type(sc.structure).__name__}")
    duration = _positive(sc.duration, "duration", " s")
    dt = _positive(sc.dt, "dt", " s")
    if dt > duration:
        _fail("dt", f"must not exceed duration ({duration!r} s), got {dt!r} s")
    if sc.integrator not in INTEGRATORS:
        _fail("integrator", f"unknown integrator {_show(sc.integrator)} (known: {', '.join(INTEGRATORS)})")
    if (sc.control is not None or sc.control_spec is not None) and sc.integrator != CONTROL_INTEGRATOR:
        _fail("integrator", f"closed-loop runs (a control section) use {CONTROL_INTEGRATOR}, the controller acting "
                            f"once per step; got {sc.integrator!r}")
    _positive(sc.rtol, "rtol")
    _positive(sc.atol, "atol")
    if sc.output_dt is not None:
        out = _positive(sc.output_dt, "output_dt", " s")
        if out > duration:
            _fail("output_dt", f"must not exceed duration ({duration!r} s), got {out!r} s")
        ratio = out / dt  # beyond 2^53 (or inf) every float is a whole number; simulate refuses the step count
        if sc.integrator not in ADAPTIVE_INTEGRATORS and ratio < 2.0**53 \
                and abs(max(1, round(ratio)) * dt - out) > 1e-9 * out:
            _fail("output_dt", f"must be a whole multiple of dt ({dt!r} s) for {sc.integrator}, got {out!r} s")
    s = sc.structure
    for field in ("initial_nodes", "initial_velocities", "external_forces"):
        a = getattr(sc, field)
        if a is None:
            continue
        if a.shape != (3, s.n):
            _fail(field, f"expected a (3, {s.n}) matrix (one column per node), got shape {a.shape}")
        bad = np.flatnonzero(~np.isfinite(a).all(axis=0))
        if len(bad):
            _fail(_sub(field, int(bad[0])), f"must be finite numbers, got {a[:, bad[0]].tolist()}")
    if sc.gravity is not None:
        if sc.gravity.shape != (3,):
            _fail("gravity", f"expected 3 components [x, y, z], got shape {sc.gravity.shape}")
        if not np.isfinite(sc.gravity).all():
            _fail("gravity", f"must be finite numbers, got {sc.gravity.tolist()}")
    _check_initial_state(sc)
    _raw(sc.control, "control")
    if not isinstance(sc.clearance, ClearanceSettings):
        _fail("clearance", f"expected ClearanceSettings, got {type(sc.clearance).__name__}")
    _check_camera(sc)
    _string(sc.name, "name")
    _string(sc.description, "description")


def _check_camera(sc: Scenario) -> None:
    """Camera feedback needs a closed loop (the controller is what sees the estimate) and a frame count
    within the limits."""
    if sc.camera is None:
        return
    from .vision.feedback import CameraSettings, check_camera_run

    if not isinstance(sc.camera, CameraSettings):
        _fail("camera", f"expected CameraSettings, got {type(sc.camera).__name__}")
    if sc.control is None and sc.control_spec is None:
        _fail("camera", "camera feedback needs a control section (the controller is what sees the estimate)")
    check_camera_run(sc.camera, sc.duration)


def _check_initial_state(sc: Scenario) -> None:
    """Pins may not move or have a velocity, and ``initial_nodes`` must keep every bar's length."""
    s = sc.structure
    if sc.initial_nodes is not None:
        N0 = sc.initial_nodes
        for p in s.pinned:
            if np.abs(N0[:, p] - s.N[:, p]).max() > PIN_TOLERANCE:
                _fail(f"initial_nodes[{p}]", f"{node_ref(p, s.labels)} is pinned at {s.N[:, p].tolist()} "
                      f"but moved to {N0[:, p].tolist()}")
        if s.beta:
            lengths = member_lengths(N0, s.bars)
            bad = np.flatnonzero(np.abs(lengths - s.bar_lengths) > BAR_LENGTH_RTOL * s.bar_lengths)
            if len(bad):
                i = int(bad[0])
                a, b = s.bars[i]
                _fail("initial_nodes", f"bars[{i}] (nodes {a}-{b}) has length {float(s.bar_lengths[i])!r} m in "
                      f"the structure but {float(lengths[i])!r} m here; bars are rigid")
    if sc.initial_velocities is not None:
        _pinned_velocities_zeroed(s, sc.initial_velocities)


def _pinned_velocities_zeroed(s: Structure, V: np.ndarray) -> np.ndarray:
    """``V`` (3, n) m/s with the pinned nodes' columns set to zero, when what they hold is round-off: at most
    :data:`PIN_VELOCITY_RTOL` times max(1 m/s, max |V|). A larger velocity of a pinned node is refused."""
    tol = PIN_VELOCITY_RTOL * max(1.0, float(np.abs(V).max(initial=0.0)))
    for p in s.pinned:
        if np.abs(V[:, p]).max() > tol:
            _fail(f"initial_velocities[{p}]", f"{node_ref(p, s.labels)} is pinned but given a velocity {V[:, p].tolist()}")
    if not s.pinned or not np.any(V[:, list(s.pinned)]):
        return V
    out = np.array(V, dtype=float)
    out[:, list(s.pinned)] = 0.0
    return out


def _scenario_structure(value: Any, base_dir: Path,
                        structure_files: Mapping[str, str | os.PathLike] | None = None) -> tuple[Structure, str]:
    """Resolve a scenario's ``structure``: a relative path, an inline object or a preset reference. With
    ``structure_files`` a path must be one of its names (read from the path it maps to, errors naming only
    the name); anything else is refused with the same message whether or not such a file exists."""
    if isinstance(value, str) and structure_files is not None:
        if value not in structure_files:
            names = sorted(structure_files)
            shown = ", ".join(names[:6]) + (", ..." if len(names) > 6 else "") if names else "none"
            _fail("structure", f"only these files can be named here ({shown}); put the structure inline "
                               f"or name a preset")
        try:
            return structure_from_dict(limits.read_json(structure_files[value], label=value), source=value), value
        except StructureError as exc:
            raise _prefixed("structure", exc) from None
    if isinstance(value, str):
        try:
            return load_structure(base_dir / value), value
        except StructureError as exc:
            raise _prefixed("structure", exc) from None
    if isinstance(value, dict) and "preset" in value:
        _object(value, "structure", PRESET_FIELDS)
        try:
            return build_preset(value["preset"], value.get("params")), f"preset {value['preset']}"
        except StructureError as exc:
            raise _prefixed("structure", exc) from None
    if not isinstance(value, dict):
        _fail("structure", f'expected a file path, a structure object or {{"preset": NAME}}, got {_show(value)}')
    try:
        return _parse_structure(value, require_format=False), "inline"
    except StructureError as exc:
        raise _prefixed("structure", exc) from None


def scenario_from_dict(d: Any, base_dir: str | os.PathLike = ".", source: str = "<dict>", *,
                       structure_files: Mapping[str, str | os.PathLike] | None = None) -> Scenario:
    """Build a :class:`Scenario` from a ``tensegrity-scenario/1`` object.

    ``base_dir`` is the folder relative structure paths are read from (the scenario file's folder).
    ``structure_files`` (name -> path), when given, confines a ``structure`` path to those names: absolute
    paths, ``..`` and other names are refused without touching the disk (for scenarios from untrusted
    clients, such as the studio's uploads).
    Optional fields may be absent or null. Raises StructureError ``"<source>: <field>: <message>"``.
    """
    try:
        obj = _object(d, "", None, "a JSON object at the top level")
        _check_format(obj, SCENARIO_FORMAT, required=True)
        _object(obj, "", SCENARIO_FIELDS)
        structure, ref = _scenario_structure(_required(obj, "structure", ""), Path(base_dir), structure_files)
        n = structure.n
        fields: dict[str, Any] = {}
        for key in ("initial_nodes", "initial_velocities", "external_forces"):
            if _opt(obj, key) is not None:
                fields[key] = _points(obj[key], key, rows=n)
        if _opt(obj, "gravity") is not None:
            fields["gravity"] = _vector3(obj["gravity"], "gravity")
        fields["duration"] = _number(_required(obj, "duration", ""), "duration")
        for key, default in (("dt", DEFAULT_DT), ("rtol", DEFAULT_RTOL), ("atol", DEFAULT_ATOL)):
            fields[key] = _number(obj[key], key) if _opt(obj, key) is not None else default
        if _opt(obj, "output_dt") is not None:
            fields["output_dt"] = _number(obj["output_dt"], "output_dt")
        integrator = obj.get("integrator")
        fields["integrator"] = DEFAULT_INTEGRATOR if integrator is None else _string(integrator, "integrator")
        fields["control"] = _raw(obj.get("control"), "control")
        fields["clearance"] = clearance_from_dict(obj.get("clearance"))
        if obj.get("camera") is not None:
            from .vision.feedback import camera_from_dict

            fields["camera"] = camera_from_dict(obj["camera"], "camera", Path(base_dir), structure_files is None)
        for key in ("name", "description"):
            fields[key] = "" if obj.get(key) is None else _string(obj[key], key)
    except StructureError as exc:
        raise _prefixed(source, exc) from None
    return Scenario(structure=structure, source=source, structure_ref=ref, **fields)


def scenario_to_dict(scenario: Scenario) -> dict[str, Any]:
    """The scenario as a ``tensegrity-scenario/1`` object with its structure inline; None fields are left out."""
    sc = scenario
    d: dict[str, Any] = {"format": SCENARIO_FORMAT, "name": sc.name, "description": sc.description,
                         "structure": structure_to_dict(sc.structure)}
    for key in ("initial_nodes", "initial_velocities", "external_forces"):
        a = getattr(sc, key)
        if a is not None:
            d[key] = [[float(x) for x in col] for col in a.T]
    if sc.gravity is not None:
        d["gravity"] = [float(x) for x in sc.gravity]
    d.update(duration=float(sc.duration), dt=float(sc.dt), integrator=sc.integrator,
             rtol=float(sc.rtol), atol=float(sc.atol))
    if sc.output_dt is not None:
        d["output_dt"] = float(sc.output_dt)
    if sc.control is not None:
        d["control"] = _raw(sc.control, "control")
    if sc.clearance != ClearanceSettings():
        d["clearance"] = sc.clearance.to_dict()
    if sc.camera is not None:
        d["camera"] = sc.camera.to_dict()
    return d


def save_scenario(scenario: Scenario, path: str | os.PathLike) -> None:
    """Write ``scenario`` to ``path`` as ``tensegrity-scenario/1`` JSON (structure inline), atomically."""
    try:
        text = _dumps(scenario_to_dict(scenario)) + "\n"
    except StructureError as exc:
        raise _prefixed(str(path), exc) from None
    atomic_write_text(path, text)


def load_scenario(path: str | os.PathLike) -> Scenario:
    """Read a ``tensegrity-scenario/1`` file; a relative ``structure`` path is read from the file's folder."""
    return scenario_from_dict(_read_json(path), base_dir=Path(path).parent, source=str(path))


def load_any(path: str | os.PathLike) -> Structure | Scenario:
    """Read a structure or a scenario file, whichever its ``format`` tag says."""
    d = _read_json(path)
    tag = d.get("format") if isinstance(d, dict) else None
    if tag == SCENARIO_FORMAT:
        return scenario_from_dict(d, base_dir=Path(path).parent, source=str(path))
    if tag == STRUCTURE_FORMAT:
        return structure_from_dict(d, source=str(path))
    if not isinstance(d, dict):
        raise StructureError(f"{path}: expected a JSON object at the top level, got {_show(d)}")
    if tag is None:
        raise StructureError(f"{path}: missing field 'format' (expected {STRUCTURE_FORMAT} or {SCENARIO_FORMAT})")
    raise StructureError(f"{path}: unknown format {_show(tag)} (expected {STRUCTURE_FORMAT} or {SCENARIO_FORMAT})")
