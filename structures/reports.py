"""Figures about a finished run, as JSON-ready dicts, shared by the CLI and the studio (no printing).

:func:`control_summary` condenses a closed-loop :class:`~structures.simulate.Trajectory`: how often the
controller had to fall back (no exact solution of Gamma gamma = mu within the bounds, Eq. 3.28), the
residual ||Gamma gamma - mu||, the controller's wall times, and how far each objective ended from its
reference, and :func:`energy_balance` what the controlled strings did to the energy (where a relative
energy drift means nothing: the controller adds and removes energy on purpose).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from .control import ControlSpec
    from .simulate import Trajectory

__all__ = ["control_summary", "energy_balance"]

#: control_status codes in Trajectory.extra (see structures.simulate.simulate)
STATUS_SOLVED, STATUS_FALLBACK, STATUS_SOFT = 0, 1, 2


def _finite(x: Any) -> float | None:
    """A float for JSON, or None when it is not finite (a diverged run)."""
    x = float(x)
    return x if math.isfinite(x) else None


def _stat(a: np.ndarray, how: str) -> float | None:
    if a.size == 0:
        return None
    return _finite(np.median(a) if how == "median" else np.max(a))


def control_summary(traj: "Trajectory", spec: "ControlSpec") -> dict[str, Any]:
    """What the controller did in a closed-loop run, as a JSON-ready dict (the ``control`` block of summary.json).

    Counts are over the recorded samples (``Trajectory.extra``): the controller's answer at every stored
    sample, which is every step when output_dt = dt (``every_step``), plus its answer at the final state.

    Keys: ``calls`` (controller answers recorded), ``every_step``, ``steps_flagged`` (status fallback: no exact
    solution within the bounds, the nearest achievable gamma was applied), ``steps_soft``,
    ``residual_median``/``residual_max`` ||Gamma gamma - mu||_2 (m/s^2), ``solve_ms_median``/``solve_ms_max``,
    ``assemble_ms_median``/``assemble_ms_max``, the spec's ``mode``, ``cost``, ``feedforward``, ``actuation``,
    and ``objectives``: per objective its ``kind``, ``nodes``, ``axes`` and, at the last sample t_end,
    ``final_error_m`` = max |L N R - Ybar(t_end)| (position) or ``final_error_m_per_s`` (velocity; the same
    with N'), and ``energy``: :func:`energy_balance`.
    """
    ex = traj.extra
    status = np.asarray(ex.get("control_status", ()), dtype=int)
    residual = np.asarray(ex.get("residual", ()), dtype=float)
    solve = np.asarray(ex.get("solve_ms", ()), dtype=float)
    assemble = np.asarray(ex.get("assemble_ms", ()), dtype=float)
    out: dict[str, Any] = {
        "calls": int(status.size),
        "every_step": bool(len(traj.t) and len(traj.t) - 1 == traj.steps),
        "steps_flagged": int(np.count_nonzero(status == STATUS_FALLBACK)),
        "steps_soft": int(np.count_nonzero(status == STATUS_SOFT)),
        "residual_median": _stat(residual, "median"),
        "residual_max": _stat(residual, "max"),
        "solve_ms_median": _stat(solve, "median"),
        "solve_ms_max": _stat(solve, "max"),
        "assemble_ms_median": _stat(assemble, "median"),
        "assemble_ms_max": _stat(assemble, "max"),
        "mode": spec.mode,
        "cost": spec.cost,
        "feedforward": bool(spec.feedforward),
        "actuation": spec.actuation,
    }
    objectives = []
    have_state = len(traj.t) > 0
    t_end = float(traj.t[-1]) if have_state else None
    for k, o in enumerate(spec.objectives):
        entry: dict[str, Any] = {"index": k, "kind": o.kind, "nodes": [int(i) for i in o.nodes], "axes": o.axes}
        if have_state and o.kind in ("position", "velocity"):
            state = traj.N[-1] if o.kind == "position" else traj.Nd[-1]
            D = o.directions(traj.N[-1])  # (h, j, 3): x/y/z, or tangential/radial about the objective's axis
            value = np.einsum("hjd,dh->jh", D, state[:, list(o.nodes)])
            Y = np.asarray(o.reference(t_end)[0], dtype=float)
            err = np.abs(value - Y).max()
            entry["final_error_m" if o.kind == "position" else "final_error_m_per_s"] = _finite(err)
        objectives.append(entry)
    out["t_end_s"] = t_end
    out["objectives"] = objectives
    out["energy"] = energy_balance(traj)
    return out


def energy_balance(traj: "Trajectory") -> dict[str, float | None]:
    """The energy of a closed-loop run against the work its strings did beyond their elastic law, J.

    The trajectory's energy is E = T + V with V the elastic energy of the structure's own rest lengths
    (App. A) minus the loads' work; the controller overrides that law, so E changes by the work of the
    difference between the strings' applied tensions t_j and the law's k_j (L_j - rho_j)_+:
    W = -int sum_j (t_j - k_j (L_j - rho_j)_+) dL_j/dt dt (trapezoidal rule over the stored samples, with
    dL/dt = s . s' / L). Keys: ``energy_change_J`` E(t_end) - E(0), ``string_work_J`` W, and
    ``balance_J`` their difference (integration and sampling error; None where a figure is not finite).
    """
    s = traj.structure
    if len(traj.t) < 2 or s.alpha == 0:
        return {"energy_change_J": 0.0, "string_work_J": 0.0, "balance_J": 0.0}
    a, b = s.strings[:, 0], s.strings[:, 1]
    S = traj.N[:, :, b] - traj.N[:, :, a]  # (T, 3, alpha) string vectors
    Sd = traj.Nd[:, :, b] - traj.Nd[:, :, a]
    L = np.linalg.norm(S, axis=1)
    Ld = np.einsum("tdj,tdj->tj", S, Sd) / np.maximum(L, 1e-300)
    elastic = np.asarray(s.stiffness) * np.maximum(L - np.asarray(s.rest_length), 0.0)
    power = -np.sum((np.asarray(traj.tension) - elastic) * Ld, axis=1)  # (T,) W
    work = float(np.sum(0.5 * (power[1:] + power[:-1]) * np.diff(traj.t)))
    change = float(traj.energy[-1] - traj.energy[0])
    return {"energy_change_J": _finite(change), "string_work_J": _finite(work),
            "balance_J": _finite(change - work)}
