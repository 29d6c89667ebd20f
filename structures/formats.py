"""Structure and scenario files: JSON <-> :class:`Structure` / :class:`Scenario`. The only module that parses files.

Two formats, told apart by their ``"format"`` tag:

- ``tensegrity-structure/1``: what is built (nodes, bars, strings, pins, masses); see :func:`structure_from_dict`.
- ``tensegrity-scenario/1``: what to do with it (initial state, loads, duration, step, integrator, control);
  see :func:`scenario_from_dict`. Its ``"structure"`` is a path relative to the scenario's folder, an
  inline structure object, or ``{"preset": NAME, "params": {...}}``.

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
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .fileio import atomic_write_text
from .model import (
    DEFAULT_BAR_MASS,
    DEFAULT_BAR_RADIUS,
    DEFAULT_DAMPING,
    DEFAULT_STIFFNESS,
    Structure,
    StructureError,
)

__all__ = [
    "STRUCTURE_FORMAT", "SCENARIO_FORMAT", "INTEGRATORS", "Scenario",
    "structure_to_dict", "structure_from_dict", "structure_to_json", "save_structure", "load_structure",
    "scenario_to_dict", "scenario_from_dict", "save_scenario", "load_scenario", "load_any",
    "build_preset", "atomic_write_text",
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

STRUCTURE_FIELDS = ("format", "name", "nodes", "labels", "bars", "strings", "pinned", "node_mass", "meta")
BAR_FIELDS = ("nodes", "mass", "radius")
STRING_FIELDS = ("nodes", "stiffness", "damping", "rest_length")
NODE_MASS_FIELDS = ("node", "mass")
PRESET_FIELDS = ("preset", "params")
SCENARIO_FIELDS = (
    "format", "name", "description", "structure", "initial_nodes", "initial_velocities", "gravity",
    "external_forces", "duration", "dt", "integrator", "rtol", "atol", "output_dt", "control",
)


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
        _fail(where, f"node {i} is out of range (structure has {n} nodes, 0..{n - 1})")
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


def _raw(value: Any, where: str) -> Any:
    """Free-form JSON (``meta``, ``control``, preset ``params``), checked to be writable back as strict JSON.

    Returns a plain copy: tuples become lists, numpy scalars and arrays become Python numbers and lists.
    """
    if isinstance(value, dict):
        out = {}
        for k, v in value.items():
            if not isinstance(k, str):
                _fail(where, f"object keys must be strings, got {_show(k)}")
            out[k] = _raw(v, _sub(where, k))
        return out
    if isinstance(value, np.ndarray):
        value = value.tolist()
    if isinstance(value, (list, tuple)):
        return [_raw(v, _sub(where, i)) for i, v in enumerate(value)]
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

class _DuplicateKey(ValueError):
    pass


def _no_duplicate_keys(pairs: list[tuple[str, Any]]) -> dict:
    out: dict = {}
    for key, value in pairs:
        if key in out:
            raise _DuplicateKey(key)
        out[key] = value
    return out


def _read_json(path: str | os.PathLike) -> Any:
    """Parse a JSON file; every failure (missing, unreadable, not UTF-8, bad JSON) is a StructureError."""
    label = str(path)
    try:
        text = Path(path).read_text(encoding="utf-8-sig")
    except FileNotFoundError:
        raise StructureError(f"{label}: file not found") from None
    except IsADirectoryError:
        raise StructureError(f"{label}: is a folder, not a file") from None
    except UnicodeDecodeError as exc:
        raise StructureError(f"{label}: not UTF-8 text ({exc.reason} at byte {exc.start})") from None
    except OSError as exc:
        raise StructureError(f"{label}: cannot read ({exc.strerror or exc})") from None
    try:
        return json.loads(text, object_pairs_hook=_no_duplicate_keys)
    except _DuplicateKey as exc:
        raise StructureError(f"{label}: invalid JSON: key {exc.args[0]!r} appears twice in one object") from None
    except json.JSONDecodeError as exc:
        raise StructureError(f"{label}: invalid JSON at line {exc.lineno}, column {exc.colno}: {exc.msg}") from None
    except RecursionError:
        raise StructureError(f"{label}: invalid JSON: nested too deeply") from None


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
            _fail(_sub(w, "nodes"), f"joins node {a} to itself")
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
            _fail(_sub("pinned", i), f"node {p} is pinned twice (also pinned[{first[p]}])")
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
            _fail(_sub(w, "node"), f"node {node} already has a mass (node_mass[{first[node]}])")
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
    if not len(pairs):
        return np.zeros(0)
    return np.linalg.norm(N[:, pairs[:, 1]] - N[:, pairs[:, 0]], axis=0)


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
        control: the raw ``control`` section (validated later by the controller), or None.
        name, description: free text.
        source: the file it came from (used in messages), or ``"<scenario>"``.
        structure_ref: where the structure came from: a path as written, ``"inline"`` or ``"preset NAME"``.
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
    name: str = ""
    description: str = ""
    source: str = "<scenario>"
    structure_ref: str = "inline"

    def __post_init__(self) -> None:
        for f in ("initial_nodes", "initial_velocities", "gravity", "external_forces"):
            object.__setattr__(self, f, _read_only(getattr(self, f)))
        try:
            _check_run(self)
        except StructureError as exc:
            raise _prefixed(self.source, exc) from None
        for f in ("duration", "dt", "rtol", "atol", "output_dt"):
            if getattr(self, f) is not None:
                object.__setattr__(self, f, float(getattr(self, f)))

    @property
    def output_step(self) -> float:
        """The trajectory's sampling interval, s: ``output_dt``, or ``dt`` when that is None."""
        return self.dt if self.output_dt is None else self.output_dt

    @property
    def start_nodes(self) -> np.ndarray:
        """(3, n) positions at t = 0: ``initial_nodes`` or the structure's reference ``N``."""
        return self.structure.N if self.initial_nodes is None else self.initial_nodes

    def replace(self, **changes: Any) -> "Scenario":
        """A copy with some fields replaced, validated again."""
        return dataclasses.replace(self, **changes)

    def simulate_kwargs(self) -> dict[str, Any]:
        """Keyword arguments for ``structures.simulate.simulate(structure, **kwargs)``."""
        return {
            "duration": self.duration, "dt": self.dt, "initial_nodes": self.initial_nodes,
            "initial_velocities": self.initial_velocities, "gravity": self.gravity, "W": self.external_forces,
            "integrator": self.integrator, "rtol": self.rtol, "atol": self.atol, "output_dt": self.output_step,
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
    _positive(sc.rtol, "rtol")
    _positive(sc.atol, "atol")
    if sc.output_dt is not None:
        out = _positive(sc.output_dt, "output_dt", " s")
        if out > duration:
            _fail("output_dt", f"must not exceed duration ({duration!r} s), got {out!r} s")
        every = max(1, round(out / dt))
        if sc.integrator not in ADAPTIVE_INTEGRATORS and abs(every * dt - out) > 1e-9 * out:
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
    _string(sc.name, "name")
    _string(sc.description, "description")


def _check_initial_state(sc: Scenario) -> None:
    """Pins may not move or have a velocity, and ``initial_nodes`` must keep every bar's length."""
    s = sc.structure
    if sc.initial_nodes is not None:
        N0 = sc.initial_nodes
        for p in s.pinned:
            if np.abs(N0[:, p] - s.N[:, p]).max() > PIN_TOLERANCE:
                _fail(f"initial_nodes[{p}]", f"node {p} is pinned at {s.N[:, p].tolist()} "
                      f"but moved to {N0[:, p].tolist()}")
        if s.beta:
            lengths = np.linalg.norm(N0 @ s.Cb.T, axis=0)
            bad = np.flatnonzero(np.abs(lengths - s.bar_lengths) > BAR_LENGTH_RTOL * s.bar_lengths)
            if len(bad):
                i = int(bad[0])
                a, b = s.bars[i]
                _fail("initial_nodes", f"bars[{i}] (nodes {a}-{b}) has length {float(s.bar_lengths[i])!r} m in "
                      f"the structure but {float(lengths[i])!r} m here; bars are rigid")
    if sc.initial_velocities is not None:
        for p in s.pinned:
            if np.any(sc.initial_velocities[:, p] != 0):
                _fail(f"initial_velocities[{p}]", f"node {p} is pinned but given a velocity "
                      f"{sc.initial_velocities[:, p].tolist()}")


def _scenario_structure(value: Any, base_dir: Path) -> tuple[Structure, str]:
    """Resolve a scenario's ``structure``: a relative path, an inline object or a preset reference."""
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


def _optional(obj: dict, key: str) -> Any:
    """A field's value, None when absent or null."""
    return obj.get(key)


def scenario_from_dict(d: Any, base_dir: str | os.PathLike = ".", source: str = "<dict>") -> Scenario:
    """Build a :class:`Scenario` from a ``tensegrity-scenario/1`` object.

    ``base_dir`` is the folder relative structure paths are read from (the scenario file's folder).
    Optional fields may be absent or null. Raises StructureError ``"<source>: <field>: <message>"``.
    """
    try:
        obj = _object(d, "", None, "a JSON object at the top level")
        _check_format(obj, SCENARIO_FORMAT, required=True)
        _object(obj, "", SCENARIO_FIELDS)
        structure, ref = _scenario_structure(_required(obj, "structure", ""), Path(base_dir))
        n = structure.n
        fields: dict[str, Any] = {}
        for key in ("initial_nodes", "initial_velocities", "external_forces"):
            if _optional(obj, key) is not None:
                fields[key] = _points(obj[key], key, rows=n)
        if _optional(obj, "gravity") is not None:
            fields["gravity"] = _vector3(obj["gravity"], "gravity")
        fields["duration"] = _number(_required(obj, "duration", ""), "duration")
        for key, default in (("dt", DEFAULT_DT), ("rtol", DEFAULT_RTOL), ("atol", DEFAULT_ATOL)):
            fields[key] = _number(obj[key], key) if _optional(obj, key) is not None else default
        if _optional(obj, "output_dt") is not None:
            fields["output_dt"] = _number(obj["output_dt"], "output_dt")
        integrator = obj.get("integrator")
        fields["integrator"] = DEFAULT_INTEGRATOR if integrator is None else _string(integrator, "integrator")
        fields["control"] = _raw(obj.get("control"), "control")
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
