"""A sweep's cases: the parameter values of each (a grid's every combination, or a Latin hypercube's points by
scipy.stats.qmc), the scenario each stands for, and its key (the SHA-256 of its canonical JSON).

A case is its parameter values (:class:`Case`); every worker holds the sweep's base once (its scenario
object, structure inline, and recipe), so it needs neither the sweep file nor its folder.
"""

from __future__ import annotations

import copy
import dataclasses
import hashlib
import itertools
import json
from collections.abc import Mapping
from typing import Any

import numpy as np

from ..model import StructureError
from .spec import Parameter, Sweep, canonical_json, set_path

__all__ = ["Case", "cases", "case_values", "case_scenario", "apply_values", "resolve_recipe", "case_key",
           "fingerprint"]


@dataclasses.dataclass(frozen=True)
class Case:
    """One run of a sweep. ``index``: its place in the sweep (0-based); ``values``: parameter name -> value
    (JSON); ``key``: the SHA-256 (hex) of the case: the sweep's :func:`fingerprint` and the values at their
    paths (:func:`case_key`)."""

    index: int
    values: dict
    key: str


def fingerprint(sweep: Sweep) -> str:
    """SHA-256 (hex) of what every case shares: the base scenario, the recipe, the reach tolerance and the
    metrics recorded. Names, description and sampling do not enter: the same case in two sweeps is one."""
    shared = {"scenario": sweep.base, "recipe": sweep.recipe, "reach_tolerance": sweep.reach_tolerance,
              "metrics": list(sweep.metrics)}
    return hashlib.sha256(canonical_json(shared).encode("utf-8")).hexdigest()


def case_key(shared: str, sweep: Sweep, values: Mapping[str, Any]) -> str:
    """SHA-256 (hex) of a case's canonical JSON: the shared :func:`fingerprint` and each value at its path.
    Equal cases have equal keys wherever and whenever they run."""
    case = {"shared": shared, "set": [[p.text, values[p.name]] for p in sweep.parameters]}
    return hashlib.sha256(canonical_json(case).encode("utf-8")).hexdigest()


def _lhs_values(sweep: Sweep) -> list[dict]:
    """``sweep.samples`` points of a Latin hypercube (scipy.stats.qmc, seeded) scaled to the ranges."""
    from scipy.stats import qmc

    params = sweep.parameters
    unit = qmc.LatinHypercube(d=len(params), rng=np.random.default_rng(sweep.seed)).random(sweep.samples)
    points = qmc.scale(unit, [p.low for p in params], [p.high for p in params])
    return [{p.name: (int(round(x)) if p.integer else float(x)) for p, x in zip(params, row)} for row in points]


def case_values(sweep: Sweep) -> list[dict]:
    """Each case's parameter values, in case order: a grid's combinations with the last parameter varying
    fastest, or the Latin hypercube's points."""
    if sweep.method == "lhs":
        return _lhs_values(sweep)
    names = [p.name for p in sweep.parameters]
    return [dict(zip(names, combo)) for combo in itertools.product(*(p.values for p in sweep.parameters))]


def apply_values(sweep: Sweep, values: Mapping[str, Any]) -> tuple[dict, dict | None]:
    """The base scenario and recipe (copies) with ``values`` set at their parameters' paths."""
    scenario = copy.deepcopy(sweep.base)
    recipe = copy.deepcopy(sweep.recipe)
    for p in sweep.parameters:
        set_path(recipe if p.root == "recipe" else scenario, p.path, values[p.name])
    return scenario, recipe


def cases(sweep: Sweep) -> list[Case]:
    """Every case of ``sweep``, in order."""
    shared = fingerprint(sweep)
    return [Case(i, values, case_key(shared, sweep, values)) for i, values in enumerate(case_values(sweep))]


def resolve_recipe(scenario: dict, recipe: dict | None) -> dict:
    """The scenario object with its structure built from ``recipe`` (structures.compose) and put inline; the
    scenario as it is when there is no recipe."""
    if recipe is None:
        return scenario
    from .. import compose
    from ..formats import structure_to_dict

    return {**scenario, "structure": structure_to_dict(compose.build_recipe(recipe))}


def _row_value(p: Parameter, value: Any) -> Any:
    """A results row's parameter value as the case had it (JSON columns hold JSON text)."""
    if p.column_type == "json":
        return json.loads(value) if isinstance(value, str) else value
    if isinstance(value, np.generic):
        value = value.item()
    return value


def case_scenario(sweep: Sweep, row: Mapping[str, Any]) -> dict:
    """The ``tensegrity-scenario/1`` object of a results row's case (structure inline, recipe built): what
    loading that point of a sweep's plot opens. Raises StructureError when the row lacks a parameter or its
    recipe does not build."""
    missing = [p.name for p in sweep.parameters if p.name not in row]
    if missing:
        raise StructureError(f"the row has no value for {', '.join(missing)}")
    scenario, recipe = apply_values(sweep, {p.name: _row_value(p, row[p.name]) for p in sweep.parameters})
    return resolve_recipe(scenario, recipe)
