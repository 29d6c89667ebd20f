"""Figures about a finished run, as JSON-ready dicts, shared by the CLI and the studio (no printing).

:func:`control_summary` condenses a closed-loop :class:`~structures.simulate.Trajectory`: how often the
controller had to fall back (no exact solution of Gamma gamma = mu within the bounds, Eq. 3.28), the
residual ||Gamma gamma - mu||, the controller's wall times, and how far each objective ended from its
reference, and :func:`energy_balance` what the controlled strings did to the energy (where a relative
energy drift means nothing: the controller adds and removes energy on purpose).

:func:`analyse_design` / :func:`analysis_report` judge a design (stability, modes, minimal-mass sizing under
a load case): the report ``tensegrity analyse --json`` prints and the studio's Analysis panel downloads.
"""

from __future__ import annotations

import dataclasses
import math
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from .analysis import Modes, Stability
    from .control import ControlSpec
    from .model import Structure
    from .simulate import Trajectory
    from .strength import LoadCase, Sizing

__all__ = ["control_summary", "energy_balance", "DesignAnalysis", "analyse_design", "analysis_report"]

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


# ============================================================================ a design's analysis
@dataclasses.dataclass(frozen=True)
class DesignAnalysis:
    """What ``tensegrity analyse`` and the studio's Analysis panel compute for one design (no printing).

    Attributes:
        structure: the design. stability: :func:`structures.analysis.stability` about its prestressed
            equilibrium. modes: :func:`structures.analysis.modes` (None when it is not in equilibrium).
        load: the load case (None: prestress only). sizing: :func:`structures.strength.size_minimal_mass`
            under it (None for a design without members). bar_material, string_material: the names asked.
    """

    structure: "Structure"
    stability: "Stability"
    modes: "Modes | None"
    load: "LoadCase | None"
    sizing: "Sizing | None"
    bar_material: str
    string_material: str

    def sized(self, load: "LoadCase | None", safety_factor: float, bar_material: str, string_material: str,
              wall_ratio: float = 1.0) -> "DesignAnalysis":
        """This analysis with the minimal-mass sizing under ``load`` at ``safety_factor`` (bars as tubes of
        wall ``wall_ratio`` x outer radius, 1: solid; :func:`structures.strength.size_minimal_mass`); itself
        for a design without members. StructureError (one line) when the sizing is refused."""
        from .strength import size_minimal_mass

        s = self.structure
        if not (s.beta or s.alpha):
            return self
        z = size_minimal_mass(s, load, safety_factor, bar_material, string_material, wall_ratio=wall_ratio)
        return dataclasses.replace(self, load=load, sizing=z, bar_material=bar_material,
                                   string_material=string_material)

    def report(self) -> dict[str, Any]:
        """The JSON-ready report ``tensegrity analyse --json`` prints: structure, stability, modes (without
        the shapes), and with members load, forces (N) and sizing (m, m^2, kg)."""
        from .strength import LoadCase

        out: dict[str, Any] = {"structure": self.structure.summary(), "stability": self.stability.as_dict()}
        if self.modes is not None:
            out["modes"] = {k: v for k, v in self.modes.as_dict().items() if k != "shapes"}
        z = self.sizing
        if z is not None:
            f = z.forces
            out["load"] = (self.load or LoadCase()).describe()
            out["forces"] = {"bar_force_N": f.bar_force.tolist(), "string_tension_N": f.string_tension.tolist()}
            out["sizing"] = {"safety_factor": z.safety_factor, "wall_ratio": z.wall_ratio,
                             "bar_material": self.bar_material, "string_material": self.string_material,
                             "bar_radius_m": z.bar_radius.tolist(), "bar_mode": list(z.bar_mode),
                             "bar_mass_kg": z.bar_mass.tolist(), "string_area_m2": z.string_area.tolist(),
                             "string_mass_kg": z.string_mass.tolist(), "total_mass_kg": z.total_mass}
        return out


def analyse_design(structure: "Structure", load: "LoadCase | None" = None, *, sizing: bool = True,
                   safety_factor: float = 2.0, bar_material: str = "aluminium_6061_t6",
                   string_material: str = "dyneema_sk75", wall_ratio: float = 1.0) -> DesignAnalysis:
    """Stability and modes about the design's prestressed equilibrium (its reference shape, no loads), and,
    when ``sizing`` and it has members, :meth:`DesignAnalysis.sized` under ``load``. StructureError (one
    line) for an unknown material, a bad factor or a load the design cannot carry."""
    from . import analysis

    st = analysis.stability(structure)
    m = analysis.modes(structure) if st.verdict != "not in equilibrium" else None
    a = DesignAnalysis(structure, st, m, None, None, bar_material, string_material)
    return a.sized(load, safety_factor, bar_material, string_material, wall_ratio) if sizing else a


def analysis_report(structure: "Structure", load: "LoadCase | None" = None, **options: Any) -> dict[str, Any]:
    """:func:`analyse_design` as the JSON-ready report (:meth:`DesignAnalysis.report`)."""
    return analyse_design(structure, load, **options).report()
