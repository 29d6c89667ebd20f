"""Mass against complexity q: one compressive member as a bar, as T-iterations and as D-iterations (Sec. 4.1).

The study (thesis Sec. 4.1: "The T-bar structure has been shown to exhibit a higher mass efficiency than the
D-bar structure"; the design knobs are the bar lengths and the T-bar angle). A member of length L (m) carries
an axial compressive load P (N), applied as **equal and opposite node loads at its two ends** (+P e_x at the
end at x = 0, -P e_x at x = L): a balanced load case, nothing pinned (:func:`end_loads`). The member is

- q = 0: the bar itself;
- ``"T"``, q_T = 1..k: T-iterated (Fig. 4.1, :func:`structures.compose.t_iterate`) k times, each time on
  the horizontal bars of the last T step (the T_kD_1 recipe of :func:`structures.compose.tkd1_recipe`
  without its final D), T-bar angle ``alpha_T``;
- ``"D"``, q_D = 1..k: D-iterated (Sec. 2.9, Fig. 4.2, :func:`structures.compose.d_iterate`) k times, each time
  on every bar, D-bar angle ``alpha_D``;

each prestressed (Eq. 3.2) at ``gamma_min = PRESTRESS_FRACTION * P / L`` (N/m), so that the prestress forces
stay below 1e-3 P (each row reports its ratio), and minimal-mass sized for the same load, safety factor and
materials by :func:`structures.strength.size_minimal_mass` (bars solid rods or tubes against Euler buckling
and yield, strings against breaking; default aluminium 6061-T6 bars, Dyneema SK75 strings, SF 2).

What it shows (and the trap in the claim). With member forces from the statics at the reference shape
(:data:`structures.strength.MODEL`), the T-bar's strings and vertical bars carry only the prestress: its two
collinear horizontal bars take the whole load, P each, at half the length. A buckling-sized solid rod has
m = rho L^2 sqrt(4 SF P / (pi E)), so each T-iteration halves the bar mass, whatever ``alpha_T``, until the bars
are short enough that yield governs (then m = rho L SF P / sigma_y, which no subdivision lowers). A D-iteration
in 2D replaces a bar by 4 bars of length L / (2 cos alpha_D) carrying P / (2 cos alpha_D): a mass ratio
1 / (sqrt(2) cos^2.5 alpha_D) per iteration (1.01 at 30 deg), and in 3D 6 bars carrying P / (3 cos alpha_D):
sqrt(3) / (2 cos^2.5 alpha_D) (1.24 at 30 deg), plus the middle strings' P tan alpha_D. So T beats D, as the
thesis cites, but only while buckling governs (P / L^2 below :func:`buckling_limit`; above it T ties with the
bar and D costs 1 / cos^2 alpha_D more). Three traps in reading the claim: (1) the T-bar's margin comes from
halving the bar length, not from its angle or strings: ``alpha_T`` hardly matters, and the sizing drives it
(and ``alpha_D``) to the smallest angle swept (:func:`best_angles`), a degenerate design; (2) members that
carry only the prestress are sized by buckling too, and a buckling mass grows as sqrt(force), so a prestress of
1e-4 P still puts 0.5 % of the bar's mass in T1's two vertical bars (T4: 0.070 of the bar, not
1/16 = 0.0625); (3) the sizing checks strength, not stability. Where the two horizontal bars meet, the
centre node is a hinge under compression (lateral stiffness -4 P / L), held straight only by its strings'
stiffness, 4 k sin^2(alpha_T) in 2D; the minimal-mass strings, sized for the prestress alone, are far too
soft, so the minimal-mass T-bar is unstable under its design load. By hand (2D) it needs
k >= SF P / (L sin^2 alpha_T) per string, an area SF P / (2 E_s sin^2 alpha_T cos alpha_T) on each: 2.6e-8 m^2
of Dyneema, 0.07 g for 1 m and 1 kN at 45 deg, unbounded as alpha_T -> 0. :func:`stabilising_area` finds it
from the tangent stiffness (``mass_study(stability=True)`` reports it per row); the D-bars, whose strings
carry the load, are stable as sized. Cheap here, but not in the minimal-mass rows.

Labels in text are the thesis's 1-based ones; arrays are 0-based.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np
import scipy.linalg

from . import compose, formats, statics, strength
from .materials import Material, material, positive
from .model import Structure, StructureError
from .strength import LoadCase, size_minimal_mass

__all__ = ["Row", "Study", "mass_study", "iterated", "end_loads", "buckling_limit", "best_angles",
           "PRESTRESS_FRACTION", "MAX_Q", "OPS",
           "LOAD_RANGE", "LENGTH_RANGE", "stabilising_area", "STIFFEST"]

#: gamma_min = PRESTRESS_FRACTION * P / L (N/m): the prestress is small against the load (below 1e-3 P)
PRESTRESS_FRACTION = 1e-4
#: the new strings' stiffness is STIFFNESS_FACTOR * gamma_min (N/m): the string law of App. A delivers a force
#: density gamma only below the stiffness (gamma = k (1 - rho / l)); the sizing does not use it (strength only)
STIFFNESS_FACTOR = 1e3
#: the loads (N) and lengths (m) a study takes: the prestress program (Eq. 3.2, scaled by P / L) is solved
#: reliably inside these; outside, a figure is almost surely a typo
LOAD_RANGE = (1e-3, 1e9)
LENGTH_RANGE = (1e-3, 1e3)
#: the largest complexity a study builds: D at q = 4 has 256 bars in 2D (D5, 1024 bars, took minutes to size on
#: the 2-core machine) and is refused in 3D by compose's member limit (1296 bars, 2332 members)
MAX_Q = 4
#: the iterations compared
OPS = ("T", "D")


@dataclasses.dataclass(frozen=True)
class Row:
    """One design of the study: ``op`` ("bar", "T", "D") at complexity ``q`` and angle ``alpha_deg`` (None for
    the bar); member counts; minimal masses, kg; ``relative`` = total mass / the single bar's;
    ``governing``: what sized the bars ("buckling", "yield" or "buckling+yield"); ``prestress_ratio``: the
    largest prestress member force / P; ``stabilising_mass``: with ``mass_study(stability=True)``, the string
    mass, kg, that keeps the sized design stable under SF x P (:func:`stabilising_area` on every string; 0 when
    it is already; NaN when string stiffness cannot), else None."""

    op: str
    q: int
    alpha_deg: float | None
    nodes: int
    bars: int
    strings: int
    bar_mass: float
    string_mass: float
    total_mass: float
    relative: float
    governing: str
    prestress_ratio: float
    stabilising_mass: float | None = None

    def as_dict(self) -> dict[str, Any]:
        """JSON-friendly (a NaN stabilising mass, no cure by string stiffness, is null with
        ``stabilisable`` false)."""
        d = dataclasses.asdict(self)
        m = self.stabilising_mass
        d["stabilisable"] = None if m is None else not math.isnan(m)
        d["stabilising_mass"] = None if m is None or math.isnan(m) else m
        return d


@dataclasses.dataclass(frozen=True)
class Study:
    """The rows of :func:`mass_study` and what they were computed for (SI units; ``buckling_limit``: the P / L^2,
    N/m^2, below which buckling sizes a solid bar of the bar material, :func:`buckling_limit`)."""

    rows: tuple[Row, ...]
    length: float
    load: float
    safety_factor: float
    bar_material: str
    string_material: str
    dim: int
    wall_ratio: float
    buckling_limit: float

    def header(self) -> str:
        return (f"a {self.dim}D member of length {self.length:g} m under {self.load:g} N end loads (compression), "
                f"minimal-mass sized at safety factor {self.safety_factor:g}: bars {self.bar_material} "
                f"({'solid rods' if self.wall_ratio == 1 else f'tubes, wall {self.wall_ratio:g} x radius'}), "
                f"strings {self.string_material}; buckling governs a solid bar while P/L^2 < "
                f"{self.buckling_limit:.3g} N/m^2")

    def lines(self) -> list[str]:
        """The study as a text table (masses in g)."""
        stab = any(r.stabilising_mass is not None for r in self.rows)
        out = [self.header(),
               f"{'op':<4}{'q':>2}{'angle':>7}{'nodes':>7}{'bars':>6}{'strings':>8}{'bars g':>11}"
               f"{'strings g':>11}{'total g':>11}{'vs bar':>8}  sized by" + ("  + strings for stability g" * stab)]
        for r in self.rows:
            angle = "-" if r.alpha_deg is None else f"{r.alpha_deg:g}"
            extra = "" if not stab else "  -" if r.stabilising_mass is None else f"  {r.stabilising_mass * 1e3:.4g}"
            out.append(f"{r.op:<4}{r.q:>2}{angle:>7}{r.nodes:>7}{r.bars:>6}{r.strings:>8}{r.bar_mass * 1e3:>11.4g}"
                       f"{r.string_mass * 1e3:>11.4g}{r.total_mass * 1e3:>11.4g}{r.relative:>8.3f}  {r.governing}"
                       + extra)
        return out

    def as_dict(self) -> dict[str, Any]:
        return {"length_m": self.length, "load_N": self.load, "safety_factor": self.safety_factor,
                "bar_material": self.bar_material, "string_material": self.string_material, "dim": self.dim,
                "wall_ratio": self.wall_ratio, "buckling_limit_N_per_m2": self.buckling_limit,
                "rows": [r.as_dict() for r in self.rows]}


def buckling_limit(bar_material: Material | str, safety_factor: float) -> float:
    """P / L^2 (N/m^2) below which a minimal-mass solid rod is sized by Euler buckling rather than yield:
    (4 SF P L^2 / (pi^3 E))^(1/4) >= sqrt(SF P / (pi sigma_y))  <=>  P / L^2 <= 4 sigma_y^2 / (pi E SF)."""
    m = material(bar_material)
    if m.yield_strength is None:
        raise StructureError(f"bar_material: material {m.name!r} has no compressive strength (a fibre)")
    return 4.0 * m.yield_strength ** 2 / (math.pi * m.youngs_modulus * positive(safety_factor, "safety_factor"))


def end_loads(structure: Structure, load: float) -> LoadCase:
    """The study's load case: +``load`` N along +x at node n1 (x = 0) and -``load`` N at n2 (x = L), the two
    ends of the original bar (an iteration keeps their indices 0 and 1): compression, balanced, nothing pinned."""
    W = np.zeros((3, structure.n))
    W[0, 0], W[0, 1] = load, -load
    return LoadCase(W=W, name=f"{load:g} N compression between n1 and n2 (end loads)")


def _in_range(value: Any, name: str, unit: str, bounds: tuple[float, float]) -> float:
    """``value`` as a positive float within ``bounds``, else a StructureError naming ``name`` and the range."""
    x = positive(value, name, unit)
    if not bounds[0] <= x <= bounds[1]:
        raise StructureError(f"{name}: {x:g} {unit} is outside the {bounds[0]:g}..{bounds[1]:g} {unit} "
                             f"a study takes")
    return x


def _check_q(q: Any, where: str) -> int:
    if isinstance(q, bool) or not isinstance(q, (int, np.integer)) or not 0 <= q <= MAX_Q:
        raise StructureError(f"{where}: must be an integer complexity 0..{MAX_Q}, got {q!r:.40}")
    return int(q)


def _steps(op: str, q: int, alpha: float, dim: int, stiffness: float) -> list[compose.Step]:
    """T: the first step on the bar, then each on the last T step's horizontal bars; D: every bar each time.
    New strings get ``stiffness`` N/m."""
    if op == "T":
        p = {"alpha_T": alpha, "dim": dim, "stiffness": stiffness}
        return [compose.Step("T", [0] if j == 0 else {"step": j - 1, "role": "horizontal"}, p) for j in range(q)]
    p = {"alpha_D": alpha, "dim": dim, "stiffness": stiffness}
    return [compose.Step("D", [0] if j == 0 else "all", p) for j in range(q)]


def iterated(op: str, q: int, length: float, alpha: float, dim: int = 2, load: float = 1000.0) -> Structure:
    """The member of ``length`` m along +x from the origin, ``op``-iterated ("T" or "D") ``q`` times at angle
    ``alpha`` deg (module docstring), built as a :class:`structures.compose.Recipe` (kept in meta) and
    prestressed at ``gamma_min = PRESTRESS_FRACTION * load / length`` N/m (new strings of stiffness
    ``STIFFNESS_FACTOR * gamma_min``); q = 0 is the bar itself."""
    if op not in OPS:
        raise StructureError(f"op: must be one of {', '.join(OPS)}, got {op!r:.40}")
    q, L = _check_q(q, "q"), _in_range(length, "length", "m", LENGTH_RANGE)
    bar = Structure.build(np.array([[0.0, L], [0.0, 0.0], [0.0, 0.0]]), [(0, 1)], name=f"{op}^{q} of a bar")
    if q == 0:
        return bar
    gamma_min = PRESTRESS_FRACTION * _in_range(load, "load", "N", LOAD_RANGE) / L
    steps = _steps(op, q, alpha, dim, STIFFNESS_FACTOR * gamma_min)
    recipe = compose.Recipe({"structure": formats.structure_to_dict(bar)}, tuple(steps), gamma_min)
    try:
        return compose.build_recipe(recipe)
    except StructureError as exc:  # e.g. too many members: say which design of the study
        raise StructureError(f"{op}{q} ({dim}D, angle {alpha:g} deg): {exc}") from None


def _prestress_ratio(s: Structure, load: float) -> float:
    """The largest prestress member force (string tension or bar force, N) of ``s`` over ``load``."""
    if s.alpha == 0:
        return 0.0
    gamma = statics.force_densities(s)
    lam, _ = statics.bar_force_densities(s, gamma, np.zeros((3, s.n)))
    return float(max(np.abs(gamma * s.string_lengths).max(), np.abs(lam * s.bar_lengths).max())) / load


def _row(s: Structure, op: str, q: int, alpha: float | None, load: float, sf: float, bar_m: Material,
         string_m: Material, wall: float, reference: float | None, stability: bool = False) -> Row:
    sized = size_minimal_mass(s, end_loads(s, load), sf, bar_m, string_m, wall)
    modes = sorted({m for m in sized.bar_mode if m != "unloaded"})
    total = sized.total_mass
    return Row(op=op, q=q, alpha_deg=alpha, nodes=s.n, bars=s.beta, strings=s.alpha,
               bar_mass=float(sized.bar_mass.sum()), string_mass=float(sized.string_mass.sum()), total_mass=total,
               relative=1.0 if reference is None else total / reference, governing="+".join(modes),
               prestress_ratio=_prestress_ratio(s, load),
               stabilising_mass=_stabilising_mass(s, load, sf, string_m, sized.string_area) if stability and s.alpha
               else None)


def mass_study(length: float = 1.0, load: float = 1000.0, q_max: int = 4, *, alpha_T: float = 45.0,
               alpha_D: float = 30.0, safety_factor: float = 2.0, bar_material: Material | str = "aluminium_6061_t6",
               string_material: Material | str = "dyneema_sk75", dim: int = 2, wall_ratio: float = 1.0,
               ops: tuple[str, ...] = OPS, stability: bool = False) -> Study:
    """Minimal mass of one compressive member (``length`` m, ``load`` N, module docstring) as a bar (q = 0) and
    as each iteration of ``ops`` at q = 1..``q_max``: a :class:`Study` (rows in that order, masses relative to
    the bar). ``stability``: also each design's :attr:`Row.stabilising_mass`. StructureErrors name the
    argument (``length``, ``load``, ``q_max``, an angle, a material)."""
    L, P = _in_range(length, "length", "m", LENGTH_RANGE), _in_range(load, "load", "N", LOAD_RANGE)
    sf = positive(safety_factor, "safety_factor")
    q_max = _check_q(q_max, "q_max")
    bm, sm = material(bar_material), material(string_material)
    for op in ops:
        if op not in OPS:
            raise StructureError(f"ops: each must be one of {', '.join(OPS)}, got {op!r:.40}")
    if isinstance(dim, bool) or dim not in (2, 3):
        raise StructureError(f"dim: must be 2 or 3, got {dim!r:.40}")
    bar = _row(iterated("T", 0, L, 45.0), "bar", 0, None, P, sf, bm, sm, wall_ratio, None)
    rows = [bar]
    for op in ops:
        alpha = alpha_T if op == "T" else alpha_D
        rows += [_row(iterated(op, q, L, alpha, dim, P), op, q, float(alpha), P, sf, bm, sm, wall_ratio,
                      bar.total_mass, stability) for q in range(1, q_max + 1)]
    return Study(tuple(rows), L, P, sf, bm.name, sm.name, int(dim), float(wall_ratio), buckling_limit(bm, sf))


def best_angles(length: float = 1.0, load: float = 1000.0, q_max: int = 2, angles: tuple[float, ...] = (
        10.0, 20.0, 30.0, 45.0, 60.0), **options: Any) -> Study:
    """For each op and q = 1..``q_max``, the row of the lightest design over ``angles`` (deg): a small sweep of
    :func:`mass_study` (``options`` as there, except the angles)."""
    if not angles:
        raise StructureError("angles: give at least one angle (deg)")
    studies = [mass_study(length, load, q_max, **{**options, "alpha_T": a, "alpha_D": a}) for a in angles]
    rows = [studies[0].rows[0]]
    for j in range(1, len(studies[0].rows)):
        rows.append(min((st.rows[j] for st in studies), key=lambda r: r.total_mass))
    return dataclasses.replace(studies[0], rows=tuple(rows))


# ============================================================================================ stability
#: the stiffest strings a stability search tries: k = STIFFEST * SF P / L (N/m)
STIFFEST = 1e4


#: a reduced stiffness eigenvalue below -ZERO_TOL x the largest one is a negative stiffness (not round-off)
ZERO_TOL = 1e-9


def _stable_under(s: Structure, k: np.ndarray, gamma: np.ndarray, W: np.ndarray) -> bool:
    """The tangent stiffness about (N, gamma) under W with string stiffnesses ``k`` N/m
    (:func:`structures.analysis.modal_model`: material and geometric parts, bars rigid) is positive
    semi-definite on the motions the bars allow with the member's ends supported as the Euler strut is:
    n1 held, n2 free only along the bar (this removes the rigid motions, which dead end loads make unstable
    for any free body); a planar design is studied in its plane (z held), as Figs. 4.1/4.2."""
    from . import analysis  # imported lazily: the study itself needs no modes

    m = analysis.modal_model(s.replace(stiffness=k), gamma=gamma, W=W)
    if m.residual > 1e-6 * max(1.0, float(np.abs(W).max())):
        raise StructureError(f"stability: the loaded design is not in equilibrium (unbalanced {m.residual:.3g} N)")
    col = {int(j): 3 * i for i, j in enumerate(m.free)}  # first coordinate of each free node
    held = [col[0], col[0] + 1, col[0] + 2, col[1] + 1, col[1] + 2]
    if s.planar:
        held += [c + 2 for c in col.values()]
    C = np.zeros((len(held), m.K.shape[0]))
    C[np.arange(len(held)), held] = 1.0
    Z = m.Z @ scipy.linalg.null_space(C @ m.Z)
    w = np.linalg.eigvalsh(Z.T @ m.K @ Z)
    return bool(len(w) == 0 or w.min() >= -ZERO_TOL * np.abs(w).max())


def stabilising_area(s: Structure, load: float, safety_factor: float = 2.0,
                     string_material: Material | str = "dyneema_sk75", steps: int = 16,
                     string_area: np.ndarray | None = None) -> float | None:
    """The least area A_min (m^2) that, added to every string's minimal-mass area, keeps ``s`` (a design of
    :func:`iterated`) stable under ``safety_factor`` x the end loads ``load`` N: the tangent stiffness
    (:mod:`structures.analysis`: material k = E A / l and geometric parts, the bars rigid and pinned) has no
    mode of negative stiffness. 0.0 when the strength sizing is already stable; None when even strings of
    stiffness ``STIFFEST`` x SF P / L do not stabilise it (a geometric instability string stiffness cannot
    cure). ``string_area`` (alpha,) m^2: the minimal-mass areas when already sized (default: sized here, bars
    aluminium). Bisection in log area between 1e-8 and 1 x the stiffest over ``steps`` halvings (relative
    precision 1e-8^(1/2^steps): 3e-4 at 16)."""
    sf, P = positive(safety_factor, "safety_factor"), _in_range(load, "load", "N", LOAD_RANGE)
    sm = material(string_material)
    if s.alpha == 0:
        return None
    if string_area is None:
        string_area = size_minimal_mass(s, end_loads(s, P), sf, "aluminium_6061_t6", sm).string_area
    f = strength.member_forces(s, end_loads(s, sf * P))
    W = end_loads(s, sf * P).forces(s)
    Ls = s.string_lengths
    base = np.asarray(string_area, dtype=float)

    def stable(extra: float) -> bool:
        return _stable_under(s, sm.youngs_modulus * (base + extra) / Ls, f.gamma, W)

    if stable(0.0):
        return 0.0
    span = float(np.linalg.norm(s.N[:, 1] - s.N[:, 0]))
    hi = STIFFEST * sf * P / span * float(Ls.max()) / sm.youngs_modulus
    if not stable(hi):
        return None
    lo = hi * 1e-8
    if stable(lo):
        return lo
    for _ in range(steps):
        mid = math.sqrt(lo * hi)
        lo, hi = (lo, mid) if stable(mid) else (mid, hi)
    return hi


def _stabilising_mass(s: Structure, load: float, sf: float, string_m: Material, area: np.ndarray) -> float:
    """kg of string material :func:`stabilising_area` adds to the sized ``area`` (NaN when no string stiffness
    stabilises ``s``)."""
    a = stabilising_area(s, load, sf, string_m, string_area=area)
    return math.nan if a is None else string_m.density * a * float(s.string_lengths.sum())
