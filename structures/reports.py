"""Figures about a finished run, as JSON-ready dicts, shared by the CLI and the studio (no printing).

:func:`control_summary` condenses a closed-loop :class:`~structures.simulate.Trajectory`: how often the
controller had to fall back (no exact solution of Gamma gamma = mu within the bounds, Eq. 3.28), the
residual ||Gamma gamma - mu||, the controller's wall times, and how far each objective ended from its
reference, and :func:`energy_balance` what the controlled strings did to the energy (where a relative
energy drift means nothing: the controller adds and removes energy on purpose).

:func:`analyse_design` / :func:`analysis_report` judge a design (stability, modes, minimal-mass sizing and the
strength as built under a load case): the report ``tensegrity analyse --json`` prints and the studio's
Analysis panel downloads; :func:`analysis_csv` the same per member as CSV.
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
    from .materials import Material
    from .strength import LoadCase, Sizing, StrengthReport

__all__ = ["control_summary", "energy_balance", "DesignAnalysis", "analyse_design", "analysis_report",
           "analysis_rows", "analysis_csv", "CSV_COLUMNS"]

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
            under it (None for a design without members). bar_material, string_material: the names of the
            materials asked (a Material object's ``name``).
        strength: :func:`structures.strength.check` of the design as built
            (:func:`structures.strength.as_built`: its bar radii, string areas from their stiffness) under
            the same load and materials as the sizing; None before sizing, or when the design cannot be
            built as it stands, and then ``strength_note`` says why in one line (e.g. bars of radius 0).
    """

    structure: "Structure"
    stability: "Stability"
    modes: "Modes | None"
    load: "LoadCase | None"
    sizing: "Sizing | None"
    bar_material: str
    string_material: str
    strength: "StrengthReport | None" = None
    strength_note: str = ""

    def sized(self, load: "LoadCase | None", safety_factor: float, bar_material: "str | Material",
              string_material: "str | Material", wall_ratio: float = 1.0,
              bar_radius: float | None = None) -> "DesignAnalysis":
        """This analysis with the minimal-mass sizing under ``load`` at ``safety_factor`` (bars as tubes of
        wall ``wall_ratio`` x outer radius, 1: solid; :func:`structures.strength.size_minimal_mass`) and the
        strength of the design as built under the same load and materials (materials: table names or
        Material objects); itself for a design without members. StructureError (one line) when the sizing is
        refused; a design that cannot be built as it stands gets ``strength`` None and ``strength_note``.
        ``bar_radius`` (m): the as-built radius of bars whose own is 0 (:func:`structures.strength.as_built`)."""
        from .materials import material, positive
        from .model import StructureError
        from .strength import as_built, check, size_minimal_mass

        s = self.structure
        if not (s.beta or s.alpha):
            return self
        z = size_minimal_mass(s, load, safety_factor, bar_material, string_material, wall_ratio=wall_ratio)
        if bar_radius is not None:  # a bad option is the user's mistake, not a design that cannot be built
            positive(bar_radius, "bar_radius", "m")
        try:
            r, note = check(s, load, *as_built(s, bar_material, string_material, bar_radius), forces=z.forces), ""
        except StructureError as exc:  # the design's own sections (sizing has checked the load and materials)
            r, note = None, f"not checked as built: {exc}"
        return dataclasses.replace(self, load=load, sizing=z, bar_material=material(bar_material).name,
                                   string_material=material(string_material).name, strength=r, strength_note=note)

    def report(self) -> dict[str, Any]:
        """The JSON-ready report ``tensegrity analyse --json`` prints: structure, stability, modes (without
        the shapes), and with members load, forces (N), sizing (m, m^2, kg) and strength as built
        (:meth:`structures.strength.StrengthReport.as_dict`; null with ``strength_note`` when not checked)."""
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
            out["strength"] = None if self.strength is None else self.strength.as_dict()
            if self.strength_note:
                out["strength_note"] = self.strength_note
        return out


#: the columns of :func:`analysis_csv`, in order
CSV_COLUMNS = ("member", "kind", "nodes", "length_m", "force_N", "capacity_N", "mode", "utilisation", "mass_kg",
               "sized_radius_m", "sized_area_m2", "sized_mass_kg")


def _csv_number(x: Any) -> str:
    """A figure as CSV text: the shortest repr that reads back to the same float ('' for None)."""
    return "" if x is None else repr(float(x))


def analysis_rows(a: DesignAnalysis) -> list[dict[str, str]]:
    """One row per member (bars b1.., then strings s1..) of :data:`CSV_COLUMNS`: the member's label, kind,
    end nodes ("n1-n2"), length (m); as built (:attr:`DesignAnalysis.strength`) its force (N; bars > 0
    compression, < 0 tension; strings tension), capacity (N), mode (buckling/yield/breaking/unloaded),
    utilisation and mass (kg); sized (:attr:`DesignAnalysis.sizing`) its radius (bars, m) or area (strings,
    m^2) and mass (kg). Fields without a figure (no sizing, not checked as built) are empty."""
    s, r, z = a.structure, a.strength, a.sizing
    built = r.as_dict() if r is not None else None
    rows = []
    for kind, members, lengths in (("bar", s.bars, s.bar_lengths), ("string", s.strings, s.string_lengths)):
        for i, (u, v) in enumerate(members):
            row = dict.fromkeys(CSV_COLUMNS, "")
            row.update(member=f"{kind[0]}{i + 1}", kind=kind, nodes=f"{s.labels[u]}-{s.labels[v]}",
                       length_m=_csv_number(lengths[i]))
            if built is not None:
                e = built["bars" if kind == "bar" else "strings"][i]
                row.update(force_N=_csv_number(e["force_N" if kind == "bar" else "tension_N"]),
                           capacity_N=_csv_number(e["capacity_N"]), mode=e["mode"],
                           utilisation=_csv_number(e["utilisation"]), mass_kg=_csv_number(e["mass_kg"]))
            elif z is not None:
                row["force_N"] = _csv_number((z.forces.bar_force if kind == "bar" else z.forces.string_tension)[i])
            if z is not None and kind == "bar":
                row.update(sized_radius_m=_csv_number(z.bar_radius[i]), sized_mass_kg=_csv_number(z.bar_mass[i]))
            elif z is not None:
                row.update(sized_area_m2=_csv_number(z.string_area[i]), sized_mass_kg=_csv_number(z.string_mass[i]))
            rows.append(row)
    return rows


def analysis_csv(a: DesignAnalysis) -> str:
    """The analysis as CSV text (header row, then :func:`analysis_rows`; LF line ends), for
    ``csv.DictReader`` and spreadsheets."""
    import csv
    import io

    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=CSV_COLUMNS, lineterminator="\n")
    writer.writeheader()
    writer.writerows(analysis_rows(a))
    return buf.getvalue()


def analyse_design(structure: "Structure", load: "LoadCase | None" = None, *, sizing: bool = True,
                   safety_factor: float = 2.0, bar_material: "str | Material" = "aluminium_6061_t6",
                   string_material: "str | Material" = "dyneema_sk75", wall_ratio: float = 1.0,
                   bar_radius: float | None = None) -> DesignAnalysis:
    """Stability and modes about the design's prestressed equilibrium (its reference shape, no loads), and,
    when ``sizing`` and it has members, :meth:`DesignAnalysis.sized` under ``load`` (the sizing and the
    strength as built). StructureError (one line) for an unknown material, a bad factor or a load the
    design cannot carry."""
    from . import analysis
    from .materials import material

    st = analysis.stability(structure)
    m = analysis.modes(structure) if st.verdict != "not in equilibrium" else None
    a = DesignAnalysis(structure, st, m, None, None, material(bar_material).name, material(string_material).name)
    return a.sized(load, safety_factor, bar_material, string_material, wall_ratio, bar_radius) if sizing else a


def analysis_report(structure: "Structure", load: "LoadCase | None" = None, **options: Any) -> dict[str, Any]:
    """:func:`analyse_design` as the JSON-ready report (:meth:`DesignAnalysis.report`)."""
    return analyse_design(structure, load, **options).report()
