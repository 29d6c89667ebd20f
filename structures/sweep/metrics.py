"""The figures a sweep records of one finished run (one results row), and which way each is better.

Every metric is a plain number, a bool or None (a figure the run does not have: an open-loop run has no
tracking error, a design without members in reach of each other no clearance). Tracking errors are over the
coordinates the position objectives set: final = at the last sample (max |L N R - Ybar(t_end)|, Eq. 3.11's
error, as :func:`structures.reports.control_summary` reports it), peak = the largest over every stored sample
of |N - Ybar(t)|; force densities gamma (N/m) and tensions gamma ||s|| (N, Eq. 2.37) are the strings' own over
the run.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from ..formats import Scenario
    from ..simulate import Trajectory

__all__ = ["METRICS", "RESERVED", "SENSE", "TYPES", "DEFAULT_PARETO", "STATUS_OK", "STATUS_DIVERGED",
           "STATUS_FAILED", "STATUSES", "run_metrics", "empty_metrics"]

#: a row's status: the run finished; it diverged (its figures are those up to there); it could not run
STATUS_OK, STATUS_DIVERGED, STATUS_FAILED = "ok", "diverged", "failed"
STATUSES = (STATUS_OK, STATUS_DIVERGED, STATUS_FAILED)

#: metric -> (type, better: "max" or "min", what it is)
_TABLE: dict[str, tuple[str, str, str]] = {
    "reached": ("bool", "max", "the run finished with its final tracking error within reach_tolerance"),
    "final_error_m": ("float", "min", "largest position-objective error at the last sample, m"),
    "peak_error_m": ("float", "min", "largest position-objective error over the run, m"),
    "peak_force_density_n_per_m": ("float", "min", "largest string force density gamma over the run, N/m"),
    "peak_tension_n": ("float", "min", "largest string tension over the run, N"),
    "infeasible_steps": ("int", "min", "controller answers with no exact solution in the bounds (fallback)"),
    "min_clearance_m": ("float", "max", "smallest member clearance over the run, m (negative: overlap)"),
    "mass_kg": ("float", "min", "the structure's mass, bars plus point masses, kg"),
    "wall_s": ("float", "min", "wall time of the case: build, run and figures, s"),
}
METRICS: tuple[str, ...] = tuple(_TABLE)
TYPES: dict[str, str] = {k: v[0] for k, v in _TABLE.items()}
SENSE: dict[str, str] = {k: v[1] for k, v in _TABLE.items()}
DOCS: dict[str, str] = {k: v[2] for k, v in _TABLE.items()}
#: results columns that are not metrics (a parameter may not take these names)
RESERVED = ("case", "key", "status", "message")
DEFAULT_PARETO = ("final_error_m", "peak_tension_n")


def _finite(x: Any) -> float | None:
    x = float(x)
    return x if math.isfinite(x) else None


def _peak(a: np.ndarray) -> float | None:
    return _finite(np.max(a)) if a.size else None


def _peak_error(traj: "Trajectory") -> float | None:
    """Largest |N - Ybar(t)| over the samples and the coordinates a position objective sets, m."""
    ref = traj.extra.get("reference")
    if ref is None or not np.isfinite(ref).any():
        return None
    T = min(len(ref), len(traj.N))
    err = np.abs(traj.N[:T] - ref[:T])
    return _finite(np.max(err[np.isfinite(ref[:T])]))


def _final_error(traj: "Trajectory", scenario: "Scenario") -> tuple[float | None, int | None]:
    """The largest final position error over the objectives, m, and the fallback count (control_summary)."""
    if scenario.control_spec is None:
        return None, None
    from ..reports import control_summary

    summary = control_summary(traj, scenario.control_spec)
    errors = [o["final_error_m"] for o in summary["objectives"] if "final_error_m" in o]
    if any(e is None for e in errors):  # not finite
        return math.inf, summary["steps_flagged"]
    return (max(errors) if errors else None), summary["steps_flagged"]


def _min_clearance(traj: "Trajectory") -> float | None:
    c = np.asarray(traj.extra.get("clearance_min", ()), dtype=float)
    c = c[np.isfinite(c)]
    return float(c.min()) if c.size else None


def run_metrics(traj: "Trajectory", scenario: "Scenario", reach_tolerance: float) -> dict[str, Any]:
    """Every metric of :data:`METRICS` but ``wall_s`` for a finished (or diverged) run."""
    final, flagged = _final_error(traj, scenario)
    reached = None if final is None else bool(traj.ok and final <= reach_tolerance)
    return {
        "reached": reached,
        "final_error_m": None if final is None else _finite(final),
        "peak_error_m": _peak_error(traj),
        "peak_force_density_n_per_m": _peak(traj.gamma),
        "peak_tension_n": _peak(traj.tension),
        "infeasible_steps": flagged,
        "min_clearance_m": _min_clearance(traj),
        "mass_kg": float(scenario.structure.total_mass),
    }


def empty_metrics() -> dict[str, Any]:
    """A failed case's figures: none."""
    return {m: None for m in METRICS}
