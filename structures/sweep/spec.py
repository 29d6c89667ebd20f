"""The ``tensegrity-sweep/1`` file: a base scenario, the parameters to vary, how to sample them, what to record.

A sweep file (JSON)::

    {"format": "tensegrity-sweep/1", "name": "...", "description": "...",
     "scenario": "t2d1_deploy.json",          # a scenario file (relative to the sweep's folder) or inline
     "recipe": {...},                          # optional: the design as a recipe (structures.compose)
     "parameters": [
        {"name": "psi", "path": "control.objectives[0].psi", "values": [10, 20, 30]},
        {"name": "theta", "path": "control.objectives[0].theta", "range": [10, 40], "num": 4}],
     "sampling": {"method": "grid"},          # or {"method": "lhs", "samples": 64, "seed": 1}
     "metrics": ["reached", "final_error_m"], # default: all of structures.sweep.metrics.METRICS
     "reach_tolerance": 0.05,                  # m: "reached" when the final tracking error is at most this
     "pareto": ["final_error_m", "peak_tension_n"]}

A parameter's ``path`` addresses the base scenario (``control.gains.psi``, ``structure.params.alpha_T``,
``structure.strings[3].stiffness``, ``structure.strings[*].stiffness`` for every string), or, starting with
``recipe.``, the design's recipe (``recipe.steps[0].params.alpha_T``): each case then rebuilds its structure
from its recipe. Every path must exist in the base (a preset's parameter may be left to its default). Files
are parsed as :mod:`structures.formats` parses the others: a mistake is one :class:`StructureError` line
naming the file and the field (``sweep.json: parameters[1].range: expected [low, high], got ...``).
"""

from __future__ import annotations

import copy
import dataclasses
import difflib
import inspect
import json
import math
import os
import re
from pathlib import Path
from typing import Any

from .. import limits
from ..formats import (
    SCENARIO_FORMAT,
    _fail,
    _list,
    _number,
    _object,
    _prefixed,
    _required,
    _show,
    _string,
    _sub,
    scenario_from_dict,
)
from ..model import StructureError
from . import metrics as metrics_mod

__all__ = ["SWEEP_FORMAT", "SAMPLING_METHODS", "MAX_CASES", "Parameter", "Sweep", "sweep_from_dict", "load_sweep",
           "parse_path", "get_path", "set_path"]

SWEEP_FORMAT = "tensegrity-sweep/1"
SWEEP_FIELDS = ("format", "name", "description", "scenario", "recipe", "parameters", "sampling", "metrics",
                "reach_tolerance", "pareto")
PARAMETER_FIELDS = ("name", "path", "values", "range", "num", "integer")
SAMPLING_FIELDS = ("method", "samples", "seed")
#: ``grid``: every combination of the parameters' values; ``lhs``: a Latin hypercube over their ranges.
SAMPLING_METHODS = ("grid", "lhs")
#: the most cases one sweep may hold (a grid's product is checked before any case is made)
MAX_CASES = 100_000
MAX_PARAMETERS = 32
MAX_VALUES = 100_000  # values of one parameter
#: m: the default ``reach_tolerance``
DEFAULT_REACH_TOLERANCE = 0.05
_NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_.\-]{0,63}")
_STEP = re.compile(r"\.([A-Za-z_][A-Za-z0-9_\-]*)|\[(\d{1,9}|\*)\]")
_FIRST = re.compile(r"[A-Za-z_][A-Za-z0-9_\-]*")
#: a path step: an object key (str), a list index (int) or every element (``"*"`` as WILDCARD)
WILDCARD = "*"


@dataclasses.dataclass(frozen=True)
class Parameter:
    """One varied quantity. ``path``: parsed steps (keys, indices, :data:`WILDCARD`) below ``root``
    ("scenario" or "recipe"). ``values``: the grid's values (JSON values); ``low``/``high``: a range (the
    Latin hypercube's, or the grid's with ``num`` points); ``integer``: round sampled values to whole numbers."""

    name: str
    text: str
    root: str
    path: tuple
    values: tuple = ()
    low: float | None = None
    high: float | None = None
    integer: bool = False

    @property
    def column_type(self) -> str:
        """The results column's type: "int", "float", "bool" or "json" (anything else, as JSON text)."""
        if self.low is not None and not self.values:
            return "int" if self.integer else "float"
        kinds = {"bool" if isinstance(v, bool) else "int" if isinstance(v, int) else
                 "float" if isinstance(v, float) else "json" for v in self.values}
        if kinds <= {"int", "float"}:
            return "int" if kinds == {"int"} else "float"
        return kinds.pop() if len(kinds) == 1 else "json"


@dataclasses.dataclass(frozen=True, eq=False)
class Sweep:
    """A parsed sweep file. ``base``: the base scenario as a plain JSON dict, its structure inline (a
    structure file it names is read in), so a case's scenario is self-contained; ``recipe``: the recipe
    dict (None when no parameter addresses one); ``metrics``: the recorded metric names, in order."""

    name: str
    description: str
    base: dict
    recipe: dict | None
    parameters: tuple[Parameter, ...]
    method: str
    samples: int
    seed: int
    metrics: tuple[str, ...]
    reach_tolerance: float
    pareto: tuple[str, str]
    source: str = "<sweep>"

    @property
    def case_count(self) -> int:
        if self.method == "lhs":
            return self.samples
        return math.prod(len(p.values) for p in self.parameters)

    def to_dict(self) -> dict:
        """The sweep as a ``tensegrity-sweep/1`` object, scenario (and recipe) inline."""
        return {"format": SWEEP_FORMAT, "name": self.name, "description": self.description, "scenario": self.base,
                **({"recipe": self.recipe} if self.recipe is not None else {}),
                "parameters": [_parameter_dict(p) for p in self.parameters],
                "sampling": {"method": self.method, **({"samples": self.samples, "seed": self.seed}
                                                       if self.method == "lhs" else {})},
                "metrics": list(self.metrics), "reach_tolerance": self.reach_tolerance, "pareto": list(self.pareto)}


def _parameter_dict(p: Parameter) -> dict:
    """A parameter as written back: a grid's values listed (exactly what ran), a hypercube's range."""
    d: dict[str, Any] = {"name": p.name, "path": p.text}
    if p.values:
        d["values"] = list(p.values)
    else:
        d["range"] = [p.low, p.high]
    if p.integer:
        d["integer"] = True
    return d


# ====================================================================== paths

def parse_path(text: Any, where: str) -> tuple[str, tuple]:
    """``control.objectives[0].psi`` -> ("scenario", ("control", "objectives", 0, "psi")); a leading
    ``recipe.`` -> root "recipe". ``[*]`` is :data:`WILDCARD` (every element of a list)."""
    text = _string(text, where)
    m = _FIRST.match(text)
    if m is None or len(text) > 300:
        _fail(where, f"expected a path like control.objectives[0].psi, got {_show(text)}")
    steps: list = [m.group(0)]
    pos = m.end()
    while pos < len(text):
        s = _STEP.match(text, pos)
        if s is None:
            _fail(where, f"cannot read the path {_show(text)} at character {pos + 1} (use a.b[0].c, [*] for "
                         f"every element)")
        key, index = s.groups()
        steps.append(key if key is not None else (WILDCARD if index == "*" else int(index)))
        pos = s.end()
    if steps[0] == "recipe":
        if len(steps) < 2:
            _fail(where, "a recipe path names a field of the recipe, e.g. recipe.steps[0].params.alpha_T")
        return "recipe", tuple(steps[1:])
    return "scenario", tuple(steps)


def _show_path(steps: tuple) -> str:
    out = ""
    for s in steps:
        out += "[*]" if s == WILDCARD else f"[{s}]" if isinstance(s, int) else (f".{s}" if out else s)
    return out


def _did_you_mean(key: str, obj: Any) -> str:
    """``"; did you mean 'psi'?"`` when ``obj`` (an object) has a key close to the mistyped ``key``, else ""."""
    near = difflib.get_close_matches(key, [k for k in obj if isinstance(k, str)], n=1) if isinstance(obj, dict) \
        else []
    return f"; did you mean {near[0]!r}?" if near else ""


def _targets(obj: Any, steps: tuple, where: str, create_last: bool) -> list[tuple[Any, Any]]:
    """The (container, key) pairs ``steps`` address in ``obj`` (several through a wildcard). Each step must
    exist, except the last object key when ``create_last``."""
    if not steps:
        raise StructureError(f"{where}: empty path")
    head, rest = steps[0], steps[1:]
    if head == WILDCARD:
        if not isinstance(obj, list) or not obj:
            raise StructureError(f"{where}: [*] needs a non-empty list there")
        keys = list(range(len(obj)))
    elif isinstance(head, int):
        if not isinstance(obj, list) or head >= len(obj):
            size = f"a list of {len(obj)}" if isinstance(obj, list) else "not a list"
            raise StructureError(f"{where}: [{head}] does not exist ({size})")
        keys = [head]
    else:
        if not isinstance(obj, dict) or (head not in obj and not (create_last and not rest)):
            raise StructureError(f"{where}: {head!r} is not in the base{_did_you_mean(head, obj)}")
        keys = [head]
    if not rest:
        return [(obj, k) for k in keys]
    return [t for k in keys for t in _targets(obj[k], rest, where, create_last)]


def get_path(obj: Any, steps: tuple) -> list[Any]:
    """The values ``steps`` address in ``obj`` (a list: several through a wildcard)."""
    return [c[k] for c, k in _targets(obj, steps, "path", False)]


def set_path(obj: Any, steps: tuple, value: Any) -> None:
    """Set every place ``steps`` address in ``obj`` (in place) to a copy of ``value``; a missing last key of
    an object is created."""
    for container, key in _targets(obj, steps, "path", True):
        container[key] = copy.deepcopy(value)


# ====================================================================== the base

def _base_scenario(value: Any, base_dir: Path) -> dict:
    """The base scenario as a JSON dict with its structure inline: a scenario file (relative to the sweep's
    folder) or an inline object, whose ``structure`` file, if it names one, is read in."""
    if isinstance(value, str):
        d = limits.read_json(base_dir / value, label=value)
        folder = (base_dir / value).parent
    else:
        d = copy.deepcopy(_object(value, "scenario", None, "a scenario file name or a scenario object"))
        folder = base_dir
    if not isinstance(d, dict) or d.get("format") != SCENARIO_FORMAT:
        tag = d.get("format") if isinstance(d, dict) else d
        _fail("scenario", f"expected a {SCENARIO_FORMAT} object, got {_show(tag)}")
    if isinstance(d.get("structure"), str):
        name = d["structure"]
        d["structure"] = limits.read_json(folder / name, label=name)
    scenario_from_dict(d, base_dir=folder, source=f"scenario: {value}" if isinstance(value, str) else "scenario")
    return d  # the base itself is a valid scenario


def _base_recipe(value: Any, base: dict) -> dict | None:
    """The sweep's ``recipe``, or the base structure's own (``meta.recipe``, as the studio saves designs)."""
    if value is not None:
        return copy.deepcopy(_object(value, "recipe", None))
    meta = base["structure"].get("meta") if isinstance(base.get("structure"), dict) else None
    recipe = meta.get("recipe") if isinstance(meta, dict) else None
    return copy.deepcopy(recipe) if isinstance(recipe, dict) else None


def _preset_params(base: dict) -> list[str] | None:
    """The parameter names of the base's preset (None: the structure is not a preset)."""
    st = base.get("structure")
    if not (isinstance(st, dict) and "preset" in st):
        return None
    from .. import presets

    preset = presets.PRESETS.get(st["preset"])
    return None if preset is None else [p.name for p in preset.params]


def _recipe_step_params(recipe: dict, j: Any) -> list[str]:
    """The keyword parameters step ``j`` of ``recipe`` takes (t_iterate / d_iterate / add_strings)."""
    from .. import compose

    steps = recipe.get("steps")
    ok = isinstance(steps, list) and isinstance(j, int) and 0 <= j < len(steps) and isinstance(steps[j], dict)
    fn = {"T": compose.t_iterate, "D": compose.d_iterate, "S": compose.add_strings}.get(steps[j].get("op")) \
        if ok else None
    return [] if fn is None else [k for k in inspect.signature(fn).parameters if k not in ("structure", "bars")]


def _optional_key(p: Parameter, base: dict, recipe: dict | None, where: str) -> bool:
    """Whether the path's last key may be absent: a preset's parameter (``structure.params.NAME``, the name
    checked) or a recipe step's (``recipe.steps[j].params.NAME``), which then takes its default."""
    steps = p.path
    if p.root == "recipe":
        return len(steps) == 4 and steps[0] == "steps" and steps[2] == "params" \
            and steps[3] in _recipe_step_params(recipe, steps[1])
    names = _preset_params(base)
    if names is None or len(steps) != 3 or steps[:2] != ("structure", "params"):
        return False
    if steps[2] not in names:
        _fail(where, f"preset {base['structure']['preset']!r} has no parameter {steps[2]!r} "
                     f"(known: {', '.join(names)})")
    base["structure"].setdefault("params", {})
    return True


def _check_address(p: Parameter, base: dict, recipe: dict | None, where: str) -> None:
    """A path must exist in the base (or the recipe), but for :func:`_optional_key`."""
    if p.root == "recipe" and recipe is None:
        _fail(where, "a recipe path, but the sweep has no recipe (give one, or a structure with meta.recipe)")
    optional = _optional_key(p, base, recipe, where)
    try:
        _targets(recipe if p.root == "recipe" else base, p.path, where, create_last=optional)
    except StructureError as exc:
        text = str(exc).split(": ", 1)[1]
        _fail(where, f"{p.text}: {text} (add it to the base with its default value to sweep it)")


def _check_recipe(recipe: dict) -> None:
    """The base recipe must build (each case's values aside)."""
    from .. import compose

    try:
        compose.build_recipe(recipe)
    except StructureError as exc:
        raise _prefixed("recipe", exc) from None


# ====================================================================== parameters and sampling

def _values(value: Any, where: str) -> tuple:
    vals = _list(value, where)
    if not vals:
        _fail(where, "expected at least one value")
    if len(vals) > MAX_VALUES:
        _fail(where, f"{len(vals):,} values; the limit is {MAX_VALUES:,}")
    from ..formats import _raw

    return tuple(_raw(v, _sub(where, i)) for i, v in enumerate(vals))


def _range(value: Any, where: str) -> tuple[float, float]:
    r = _list(value, where, "[low, high]")
    if len(r) != 2:
        _fail(where, f"expected [low, high], got {len(r)} numbers")
    lo, hi = _number(r[0], _sub(where, 0)), _number(r[1], _sub(where, 1))
    if not lo < hi:
        _fail(where, f"low must be below high, got [{lo!r}, {hi!r}]")
    return lo, hi


def _grid_values(lo: float, hi: float, num: int, integer: bool) -> tuple:
    """``num`` evenly spaced values from ``lo`` to ``hi`` (both included); whole numbers when ``integer``."""
    import numpy as np

    xs = [float(x) for x in np.linspace(lo, hi, num)]
    return tuple(dict.fromkeys(int(round(x)) for x in xs)) if integer else tuple(xs)


def _parameter(e: Any, where: str, method: str) -> Parameter:
    e = _object(e, where, PARAMETER_FIELDS)
    text = _required(e, "path", where)
    root, steps = parse_path(text, _sub(where, "path"))
    name = _string(e.get("name", text), _sub(where, "name"))
    if not _NAME.fullmatch(name):
        _fail(_sub(where, "name"), f"expected a short name (letters, digits, _ . -), got {_show(name)}")
    integer = e.get("integer", False)
    if not isinstance(integer, bool):
        _fail(_sub(where, "integer"), f"expected true or false, got {_show(integer)}")
    has_values, has_range = e.get("values") is not None, e.get("range") is not None
    if has_values == has_range:
        _fail(where, "give either values (a list) or range ([low, high])")
    if has_values:
        if method == "lhs":
            _fail(_sub(where, "values"), "a Latin hypercube samples ranges: give range [low, high]")
        if e.get("num") is not None:
            _fail(_sub(where, "num"), "num goes with range, not values")
        return Parameter(name, text, root, steps, values=_values(e["values"], _sub(where, "values")), integer=integer)
    lo, hi = _range(e["range"], _sub(where, "range"))
    if method == "lhs":
        if e.get("num") is not None:
            _fail(_sub(where, "num"), "a Latin hypercube draws sampling.samples points: leave num out")
        return Parameter(name, text, root, steps, low=lo, high=hi, integer=integer)
    num = _count(_required(e, "num", where), _sub(where, "num"), 1, MAX_VALUES)
    return Parameter(name, text, root, steps, values=_grid_values(lo, hi, num, integer), low=lo, high=hi,
                     integer=integer)


def _count(value: Any, where: str, lo: int, hi: int) -> int:
    x = _number(value, where)
    if not x.is_integer() or not lo <= x <= hi:
        _fail(where, f"expected a whole number from {lo} to {hi:,}, got {_show(value)}")
    return int(x)


def _sampling(value: Any) -> tuple[str, int, int]:
    d = _object(value if value is not None else {"method": "grid"}, "sampling", SAMPLING_FIELDS)
    method = _string(d.get("method", "grid"), "sampling.method")
    if method not in SAMPLING_METHODS:
        _fail("sampling.method", f"unknown method {method!r} (known: {', '.join(SAMPLING_METHODS)})")
    if method == "grid":
        for key in ("samples", "seed"):
            if d.get(key) is not None:
                _fail(f"sampling.{key}", "goes with method lhs (a grid takes every combination)")
        return method, 0, 0
    samples = _count(_required(d, "samples", "sampling"), "sampling.samples", 1, MAX_CASES)
    seed = _count(d.get("seed", 0), "sampling.seed", 0, 2**32 - 1)
    return method, samples, seed


def _metric_names(value: Any, where: str, count: int | None = None) -> tuple[str, ...]:
    names = _list(value, where)
    if count is not None and len(names) != count:
        _fail(where, f"expected {count} metric names, got {len(names)}")
    for i, m in enumerate(names):
        if _string(m, _sub(where, i)) not in metrics_mod.METRICS:
            _fail(_sub(where, i), f"unknown metric {m!r} (known: {', '.join(metrics_mod.METRICS)})")
    if len(set(names)) != len(names):
        _fail(where, "lists a metric twice")
    return tuple(names)


def _check_names(parameters: tuple[Parameter, ...]) -> None:
    seen: set[str] = set()
    for i, p in enumerate(parameters):
        if p.name in metrics_mod.RESERVED or p.name in metrics_mod.METRICS:
            _fail(f"parameters[{i}].name", f"{p.name!r} is a results column; name the parameter otherwise")
        if p.name in seen:
            _fail(f"parameters[{i}].name", f"{p.name!r} names two parameters")
        seen.add(p.name)


def sweep_from_dict(d: Any, base_dir: str | os.PathLike = ".", source: str = "<dict>") -> Sweep:
    """Parse a ``tensegrity-sweep/1`` object (``base_dir``: the folder its scenario file is read from).
    Raises StructureError ``"<source>: <field>: <message>"``."""
    try:
        obj = _object(d, "", None, "a JSON object at the top level")
        if "format" not in obj:
            raise StructureError(f"missing field 'format' (expected {SWEEP_FORMAT})")
        if obj["format"] != SWEEP_FORMAT:
            _fail("format", f"expected {SWEEP_FORMAT}, got {_show(obj['format'])}")
        _object(obj, "", SWEEP_FIELDS)
        base = _base_scenario(_required(obj, "scenario", ""), Path(base_dir))
        recipe = _base_recipe(obj.get("recipe"), base)
        method, samples, seed = _sampling(obj.get("sampling"))
        entries = _list(_required(obj, "parameters", ""), "parameters")
        if not entries or len(entries) > MAX_PARAMETERS:
            _fail("parameters", f"expected 1 to {MAX_PARAMETERS} parameters, got {len(entries)}")
        params = tuple(_parameter(e, f"parameters[{i}]", method) for i, e in enumerate(entries))
        _check_names(params)
        for i, p in enumerate(params):
            _check_address(p, base, recipe, f"parameters[{i}].path")
        uses_recipe = any(p.root == "recipe" for p in params)
        if uses_recipe:
            _check_recipe(recipe)
        if method == "grid":
            total = math.prod(len(p.values) for p in params)
            if total > MAX_CASES:
                _fail("parameters", f"the grid holds {total:,} cases; the limit is {MAX_CASES:,}")
        tol = obj.get("reach_tolerance")
        tol = DEFAULT_REACH_TOLERANCE if tol is None else _number(tol, "reach_tolerance")
        if tol <= 0:
            _fail("reach_tolerance", f"must be positive, got {tol!r} m")
        names = metrics_mod.METRICS if obj.get("metrics") is None else _metric_names(obj["metrics"], "metrics")
        pareto = metrics_mod.DEFAULT_PARETO if obj.get("pareto") is None else _metric_names(obj["pareto"], "pareto", 2)
        for m in pareto:
            if m not in names:
                _fail("pareto", f"{m!r} is not among the metrics recorded (metrics: {', '.join(names)})")
        return Sweep(name=_string(obj.get("name") or "", "name"),
                     description=_string(obj.get("description") or "", "description"), base=base,
                     recipe=recipe if uses_recipe else None, parameters=params,
                     method=method, samples=samples, seed=seed, metrics=tuple(names), reach_tolerance=tol,
                     pareto=(pareto[0], pareto[1]), source=source)
    except StructureError as exc:
        raise _prefixed(source, exc) from None


def load_sweep(path: str | os.PathLike) -> Sweep:
    """Read a ``tensegrity-sweep/1`` file; its scenario file is read from the sweep's folder."""
    return sweep_from_dict(limits.read_json(path), base_dir=Path(path).parent, source=str(path))


def canonical_json(value: Any) -> str:
    """JSON with sorted keys and no spaces: the text a case's key hashes (floats as ``repr``, exact)."""
    return json.dumps(value, sort_keys=True, separators=(",", ":"), allow_nan=False, ensure_ascii=False)
