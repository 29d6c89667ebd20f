"""Strength and mass of a design under a load case: member forces, buckling/yield/breaking, sizing.

Member forces (the model, and why). A load case (uniform gravity and/or node loads W) acts on the structure
at its reference shape N (small deflections: the geometry does not change). Equilibrium is Eq. 3.2 with the
loads, ``A_s gamma + A_b lambda + w = 0`` on the free nodes (:func:`structures.statics.equilibrium_matrices`).
A tensegrity is usually statically indeterminate (self-stress states), so equilibrium alone does not fix the
forces; the elastic answer needs the tangent stiffness, which belongs to the modes analysis. Here the forces
are the statically admissible set *nearest the prestress*: the design's own prestress gamma0 (its rest
lengths, the string law of App. A at rest) plus the least change of string tensions that balances the
load, strings never pushing::

    minimise  || t - t0 ||_2      over string tensions t = gamma * ||s|| (N) and bar force densities lambda
    subject to  A_s gamma + A_b lambda + w = 0   (Eq. 3.2),   gamma >= 0.

It is exact whenever the forces are unique (a statically determinate design, or a load the prestress states
do not interact with), never makes a string push, keeps an unloaded design at its prestress, and is a convex
program (cvxpy + CLARABEL, like :func:`structures.statics.prestress`). A load no set of pulling strings can
carry is refused (a StructureError saying so), as is a design not in equilibrium under its own prestress.
By the lower-bound theorem of plastic design an admissible force set that the members can carry is a safe
design; it is not the elastic distribution of a redundant structure (stated in every report).

Checks (members pinned at their joints):
- a bar in compression P > 0: Euler buckling, pinned-pinned, P_cr = pi^2 E I / L^2 (Euler 1744; Timoshenko &
  Gere, *Theory of Elastic Stability*, 2nd ed., 1961, Sec. 2.1), and yield/crushing A sigma_y; in tension:
  yield A sigma_y. Local buckling of thin tube walls is not modelled.
- a string: its tension against breaking, A sigma_u.
Utilisation = force / capacity per member, the governing mode, and the design's safety factor 1 / max.

The design as built (:func:`as_built`): its bars solid rods of the structure's own bar radii, its strings
solid rods whose area gives their stiffness (k = E A / rho for the linear law of App. A, Eq. A.1).

Minimal-mass sizing for a load case at a safety factor SF: each bar's outer radius is the larger of the
buckling and yield requirements (solid rod: r = (4 SF P L^2 / (pi^3 E))^(1/4) and r = sqrt(SF P /
(pi sigma_y)); a tube of wall = ratio x radius scales these by its shape factors), each string's area
SF T / sigma_u. Unloaded members get no material (the minimal-mass answer; their mass is 0).

Labels in text are the thesis's 1-based b1.., s1..; arrays are 0-based.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from . import statics
from .dynamics import gravity_forces
from .materials import Material, Rod, Section, material, positive, section_from_ratio
from .model import Structure, StructureError

__all__ = ["LoadCase", "MemberForces", "MemberSpec", "StrengthReport", "Sizing", "member_forces", "check",
           "size_minimal_mass", "as_built", "euler_load", "EQUILIBRIUM_RTOL", "ROUNDOFF_RTOL", "MODEL"]

#: relative tolerance of an equilibrium (unbalanced force / largest member force or load)
EQUILIBRIUM_RTOL = 1e-6
#: member forces below this fraction of the largest force or load are round-off, reported as 0
ROUNDOFF_RTOL = 1e-9
#: the force model in one line (every report carries it)
MODEL = ("member forces: the prestress plus the least change of string tensions that balances the load "
         "(Eq. 3.2, strings only pull), at the reference shape; statically admissible, not the elastic "
         "distribution of a redundant design")
BUCKLING, YIELD, BREAKING, UNLOADED = "buckling", "yield", "breaking", "unloaded"


# ============================================================================================ load case
@dataclasses.dataclass(frozen=True)
class LoadCase:
    """Loads on a structure: uniform ``gravity`` (3,) m/s^2 acting on the bar and node masses (half of each
    bar's mass at each end, :func:`structures.dynamics.gravity_forces`) and node loads ``W`` (3, n) N.
    Loads on pinned nodes go into the supports."""

    gravity: Any = None
    W: Any = None
    name: str = ""

    def forces(self, structure: Structure) -> np.ndarray:
        """(3, n) node forces, N; a StructureError naming the field when a figure is not finite or a shape
        is wrong."""
        total = np.zeros((3, structure.n))
        if self.gravity is not None:
            g = _finite_array(self.gravity, "load.gravity")
            if g.shape != (3,):
                raise StructureError(f"load.gravity: expected 3 values (m/s^2), got shape {g.shape}")
            total += gravity_forces(structure, g)
        if self.W is not None:
            W = _finite_array(self.W, "load.W")
            if W.shape != (3, structure.n):
                raise StructureError(f"load.W: expected shape (3, {structure.n}) (N per node), got {W.shape}")
            total += W
        return total

    def describe(self) -> str:
        parts = []
        if self.gravity is not None:
            parts.append(f"gravity {np.round(np.asarray(self.gravity, dtype=float), 4).tolist()} m/s^2")
        if self.W is not None:
            parts.append(f"node loads (total {float(np.abs(np.asarray(self.W, dtype=float)).sum()):.4g} N)")
        return self.name or (", ".join(parts) if parts else "no load (prestress only)")


def _finite_array(value: Any, field: str) -> np.ndarray:
    try:
        a = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise StructureError(f"{field}: expected numbers, got {type(value).__name__}") from None
    bad = np.argwhere(~np.isfinite(a))
    if len(bad):
        where = "".join(f"[{i}]" for i in bad[0])
        raise StructureError(f"{field}{where}: must be a finite number, got {a[tuple(bad[0])]}")
    return a


# ============================================================================================ member forces
@dataclasses.dataclass(frozen=True)
class MemberForces:
    """Member forces of a structure under a load case (see the module's model).

    Attributes:
        bar_force: (beta,) N, > 0 compression, < 0 tension (lambda_i l_i).
        string_tension: (alpha,) N, >= 0 (gamma_j ||s_j||).
        gamma: (alpha,) N/m; lam: (beta,) N/m (Eq. 3.2's force densities).
        gamma0: (alpha,) N/m, the prestress the change is measured from.
        residual: largest unbalanced free-node force, N.
    """

    bar_force: np.ndarray
    string_tension: np.ndarray
    gamma: np.ndarray
    lam: np.ndarray
    gamma0: np.ndarray
    residual: float


def _tolerance(structure: Structure, gamma: np.ndarray, W: np.ndarray) -> float:
    scale = max(float(np.abs(gamma * structure.string_lengths).max(initial=0.0)),
                float(np.abs(W[:, structure.free]).max(initial=0.0)))
    return EQUILIBRIUM_RTOL * scale + 1e-12


def _check_prestress(structure: Structure, gamma0: np.ndarray) -> None:
    zero = np.zeros((3, structure.n))
    residual = statics.equilibrium_residual(structure, gamma0)
    if residual > _tolerance(structure, gamma0, zero):
        T = float((gamma0 * structure.string_lengths).max(initial=0.0))
        raise StructureError(f"prestress: the structure is not in equilibrium under its own prestress (unbalanced "
                             f"{residual:.3g} N at a node, largest string tension {T:.3g} N); re-prestress it "
                             f"(statics.prestressed) before a strength check")


def _check_planar_load(structure: Structure, W: np.ndarray) -> None:
    if structure.planar:
        bad = np.flatnonzero((W[2] != 0) & ~structure.pinned_mask)
        if len(bad):
            i = int(bad[0])
            raise StructureError(f"load: the structure is planar (z = 0) but node {structure.labels[i]} carries "
                                 f"{W[2, i]:.4g} N along z; a planar design carries in-plane loads only")


def _infeasible(W: np.ndarray, structure: Structure) -> StructureError:
    total = float(np.linalg.norm(W[:, structure.free].sum(axis=1)))
    if not structure.pinned and total > EQUILIBRIUM_RTOL * float(np.abs(W).max(initial=0.0)):
        return StructureError(f"load: nothing is pinned, so the loads must balance each other; their resultant is "
                              f"{total:.4g} N (pin a node or balance the load)")
    largest = float(np.linalg.norm(W[:, structure.free], axis=0).max(initial=0.0))
    return StructureError(f"load: no set of string tensions balances this load at the reference shape (strings only "
                          f"pull; largest node load {largest:.4g} N, resultant on the free nodes {total:.4g} N); "
                          f"add strings or supports, or reverse the load")


def _solve_tensions(structure: Structure, gamma0: np.ndarray, W: np.ndarray) -> np.ndarray:
    """gamma (alpha,) N/m nearest the prestress in tension (the module's program), or a StructureError."""
    import cvxpy as cp  # imported lazily: cvxpy is slow to import

    A_s, A_b, w, bars = statics.equilibrium_matrices(structure, W)
    keep = (np.abs(A_s).sum(axis=1) + np.abs(A_b).sum(axis=1)) > 0
    if np.abs(w[~keep]).max(initial=0.0) > 0:  # a load on a coordinate no member reaches
        raise _infeasible(W, structure)
    Ls = np.where(structure.string_lengths > 0, structure.string_lengths, 1.0)
    Lb = structure.bar_lengths[bars]
    Us, Ub = A_s[keep] / Ls, A_b[keep] / Lb  # unit member directions: the unknowns are forces, N
    F0 = max(float(np.abs(w).max(initial=0.0)), float(np.abs(gamma0 * Ls).max(initial=0.0)))
    t0, f = gamma0 * Ls / F0, w[keep] / F0  # forces in units of the largest one: a well-scaled program
    t, p = cp.Variable(structure.alpha), cp.Variable(len(bars))
    prob = cp.Problem(cp.Minimize(cp.norm(t - t0, 2)), [Us @ t + Ub @ p + f == 0, t >= 0])
    try:
        prob.solve(solver=cp.CLARABEL)
    except cp.error.SolverError:
        raise _infeasible(W, structure) from None
    if prob.status in statics.INFEASIBLE or t.value is None:
        raise _infeasible(W, structure)
    x = statics.polish(np.concatenate([t.value, p.value if len(bars) else np.zeros(0)]), Us, Ub, f,
                        np.zeros(structure.alpha), structure.alpha)
    return np.maximum(x[:structure.alpha], 0.0) * F0 / Ls


def member_forces(structure: Structure, load: LoadCase | None = None) -> MemberForces:
    """Member forces under ``load`` (default: none, the prestress alone), by the module's model.

    StructureErrors: a load figure not finite ("load.W[..]: ..."), a structure out of equilibrium under its
    own prestress ("prestress: ..."), an out-of-plane load on a planar design or a load no pulling strings
    can balance ("load: ...")."""
    load = LoadCase() if load is None else load
    W = load.forces(structure)
    gamma0 = statics.force_densities(structure)
    _check_prestress(structure, gamma0)
    _check_planar_load(structure, W)
    loaded = np.abs(W[:, structure.free]).max(initial=0.0) > 0
    gamma = _solve_tensions(structure, gamma0, W) if loaded and structure.alpha else gamma0
    lam, residual = statics.bar_force_densities(structure, gamma, W)
    if residual > _tolerance(structure, gamma, W):
        raise _infeasible(W, structure)
    P, T = lam * structure.bar_lengths, gamma * structure.string_lengths
    noise = ROUNDOFF_RTOL * max(float(np.abs(P).max(initial=0.0)), float(T.max(initial=0.0)),
                                float(np.abs(W).max(initial=0.0)))
    P[np.abs(P) <= noise], T[T <= noise] = 0.0, 0.0  # round-off is no load (it would size a member)
    return MemberForces(bar_force=P, string_tension=T, gamma=np.where(T > 0, gamma, 0.0),
                        lam=np.where(P != 0, lam, 0.0), gamma0=gamma0, residual=residual)


# ============================================================================================ checks
@dataclasses.dataclass(frozen=True)
class MemberSpec:
    """What a member is made of: a material (a :class:`~structures.materials.Material` or a table name) and
    a section (:class:`~structures.materials.Rod` or :class:`~structures.materials.Tube`)."""

    material: Material | str
    section: Section


def _specs(spec: MemberSpec | Sequence[MemberSpec], count: int, group: str) -> list[MemberSpec]:
    specs = [spec] * count if isinstance(spec, MemberSpec) else list(spec)
    if len(specs) != count:
        raise StructureError(f"{group}: expected one member spec or {count} (one per member), got {len(specs)}")
    for i, s in enumerate(specs):
        if not isinstance(s, MemberSpec):
            raise StructureError(f"{group}[{i}]: expected a MemberSpec(material, section), got {type(s).__name__}")
    return specs


def _bar_material(spec: Material | str, field: str) -> Material:
    """The material ``spec`` of a bar (``field`` names it in messages): it must have a yield strength."""
    m = material(spec)
    if m.yield_strength is None:
        raise StructureError(f"{field}: material {m.name!r} has no compressive strength (a fibre); a bar needs "
                             f"a material with a yield_strength")
    return m


@dataclasses.dataclass(frozen=True)
class StrengthReport:
    """Utilisation, governing modes, safety factor and mass of a design under a load case.

    Arrays per member (0-based); forces N (bars > 0 compression), capacities N (bars: in the force's sense),
    masses kg. ``safety_factor`` is 1 / max utilisation (inf when no member is loaded).
    """

    forces: MemberForces
    bar_capacity: np.ndarray
    bar_utilisation: np.ndarray
    bar_mode: tuple[str, ...]
    string_capacity: np.ndarray
    string_utilisation: np.ndarray
    bar_mass: np.ndarray
    string_mass: np.ndarray
    structure_bar_mass: float
    load: str

    @property
    def max_utilisation(self) -> float:
        return float(max(self.bar_utilisation.max(initial=0.0), self.string_utilisation.max(initial=0.0)))

    @property
    def safety_factor(self) -> float:
        u = self.max_utilisation
        return math.inf if u == 0 else 1.0 / u

    @property
    def governing(self) -> str:
        """The most utilised member and its mode, e.g. ``"b3 (buckling)"`` ("" when nothing is loaded)."""
        if self.max_utilisation == 0:
            return ""
        if self.bar_utilisation.max(initial=0.0) >= self.string_utilisation.max(initial=0.0):
            i = int(np.argmax(self.bar_utilisation))
            return f"b{i + 1} ({self.bar_mode[i]})"
        return f"s{int(np.argmax(self.string_utilisation)) + 1} ({BREAKING})"

    @property
    def total_mass(self) -> float:
        return float(self.bar_mass.sum() + self.string_mass.sum())

    def modes(self) -> tuple[tuple[str, ...], tuple[str, ...]]:
        """(bars, strings): what limits each loaded member (buckling/yield; breaking), ``"unloaded"`` for a
        member that carries no force (its capacity is then the compressive one, for a bar)."""
        bars = tuple(UNLOADED if P == 0 else m for P, m in zip(self.forces.bar_force, self.bar_mode))
        strings = tuple(UNLOADED if T == 0 else BREAKING for T in self.forces.string_tension)
        return bars, strings

    def lines(self, header: bool = True) -> list[str]:
        """The report as text lines (labels b1.., s1..); without ``header``, no load and model lines (when
        they have been said already)."""
        sf = self.safety_factor
        out = [f"load: {self.load}", MODEL] if header else []
        out += [f"safety factor {sf:.3g}" + (f", governed by {self.governing}" if math.isfinite(sf)
                                              else " (no member is loaded)")
                + (": below 1, the design fails under this load" if sf < 1 else ""),
                f"mass {self.total_mass:.4g} kg (bars {self.bar_mass.sum():.4g}, strings "
                f"{self.string_mass.sum():.4g}); the structure's own bar_mass {self.structure_bar_mass:.4g} kg"]
        for i, P in enumerate(self.forces.bar_force):
            sense = "compression" if P > 0 else "tension" if P < 0 else "unloaded"
            out.append(f"  b{i + 1}: {abs(P):.4g} N {sense}, capacity {self.bar_capacity[i]:.4g} N "
                       f"({self.bar_mode[i]}), utilisation {self.bar_utilisation[i]:.3g}, {self.bar_mass[i]:.4g} kg")
        for j, T in enumerate(self.forces.string_tension):
            out.append(f"  s{j + 1}: {T:.4g} N tension, capacity {self.string_capacity[j]:.4g} N ({BREAKING}), "
                       f"utilisation {self.string_utilisation[j]:.3g}, {self.string_mass[j]:.4g} kg")
        return out

    def as_dict(self) -> dict[str, Any]:
        """JSON-friendly figures (SI units; an unbounded safety factor is null)."""
        sf = self.safety_factor
        bar_modes, string_modes = self.modes()
        return {"load": self.load, "model": MODEL, "safety_factor": sf if math.isfinite(sf) else None,
                "governing": self.governing, "total_mass_kg": self.total_mass,
                "structure_bar_mass_kg": self.structure_bar_mass,
                "bars": [{"label": f"b{i + 1}", "force_N": float(self.forces.bar_force[i]),
                          "capacity_N": float(self.bar_capacity[i]), "mode": bar_modes[i],
                          "utilisation": float(self.bar_utilisation[i]), "mass_kg": float(self.bar_mass[i])}
                         for i in range(len(self.bar_mode))],
                "strings": [{"label": f"s{j + 1}", "tension_N": float(self.forces.string_tension[j]),
                             "capacity_N": float(self.string_capacity[j]), "mode": string_modes[j],
                             "utilisation": float(self.string_utilisation[j]), "mass_kg": float(self.string_mass[j])}
                            for j in range(len(self.string_mass))]}


def euler_load(E: float, I: float, L: float) -> float:
    """Euler's critical load of a pinned-pinned strut, P_cr = pi^2 E I / L^2, N (E Pa, I m^4, L m)."""
    return math.pi ** 2 * E * I / L ** 2


def _bar_capacity(m: Material, sec: Section, L: float, P: float) -> tuple[float, str]:
    """(capacity N, governing mode) of a bar carrying P N (> 0 compression)."""
    crush = sec.area * m.yield_strength
    if P < 0:
        return crush, YIELD
    buckle = euler_load(m.youngs_modulus, sec.second_moment, L)
    return (buckle, BUCKLING) if buckle <= crush else (crush, YIELD)


def check(structure: Structure, load: LoadCase | None, bars: MemberSpec | Sequence[MemberSpec] = (),
          strings: MemberSpec | Sequence[MemberSpec] = (), *, forces: MemberForces | None = None) -> StrengthReport:
    """Strength and mass of ``structure`` under ``load`` with bars and strings made as ``bars``/``strings``
    (one :class:`MemberSpec` for all, or one per member). See the module doc for the model and checks.
    ``forces``: the member forces of this very load, when already computed (e.g. ``Sizing.forces``: the
    convex program is not solved twice)."""
    bspecs = _specs(bars, structure.beta, "bars")
    sspecs = _specs(strings, structure.alpha, "strings")
    bmats = [_bar_material(s.material, f"bars[{i}]") for i, s in enumerate(bspecs)]
    smats = [material(s.material) for s in sspecs]
    f = member_forces(structure, load) if forces is None else forces
    Lb, Ls = structure.bar_lengths, structure.string_lengths
    caps = [_bar_capacity(m, s.section, float(Lb[i]), float(f.bar_force[i]))
            for i, (m, s) in enumerate(zip(bmats, bspecs))]
    bcap = np.array([c for c, _ in caps], dtype=float)
    scap = np.array([m.breaking_strength * s.section.area for m, s in zip(smats, sspecs)], dtype=float)
    return StrengthReport(
        forces=f, bar_capacity=bcap, bar_utilisation=np.abs(f.bar_force) / bcap if len(bcap) else np.zeros(0),
        bar_mode=tuple(mode for _, mode in caps), string_capacity=scap,
        string_utilisation=f.string_tension / scap if len(scap) else np.zeros(0),
        bar_mass=np.array([m.density * s.section.area * Lb[i] for i, (m, s) in enumerate(zip(bmats, bspecs))]),
        string_mass=np.array([m.density * s.section.area * Ls[j] for j, (m, s) in enumerate(zip(smats, sspecs))]),
        structure_bar_mass=float(structure.bar_mass.sum()), load=(load or LoadCase()).describe())


def as_built(structure: Structure, bar_material: Material | str, string_material: Material | str,
             bar_radius: float | None = None) -> tuple[list[MemberSpec], list[MemberSpec]]:
    """The design's own members as (bar specs, string specs) for :func:`check`: bar i a solid
    ``Rod(structure.bar_radius[i])`` of ``bar_material``; string j a solid rod of ``string_material`` whose
    area makes its stiffness: the string law of App. A (Eq. A.1) is linear, t = k (L - rho), and an elastic
    string of modulus E and area A has k = E A / rho, so A_j = k_j rho_j / E (m^2; k N/m, rho m, E Pa).

    Materials are names of :data:`~structures.materials.MATERIALS` or Material objects. A bar without a
    radius, or a string without a finite positive area (stiffness or rest length 0, or an area lost to
    floating point), is a StructureError naming ``bars[i].radius`` / ``strings[j]`` and the figures, unless
    ``bar_radius`` (m) is given: the radius of every bar whose own radius is 0 (a design that does not say;
    the shipped ones, whose radius only sets the inertia of Eq. 2.12, leave it 0)."""
    bm = _bar_material(bar_material, "bar_material")
    sm = material(string_material)
    fill = None if bar_radius is None else positive(bar_radius, "bar_radius", "m")
    bars = []
    for i, r in enumerate(structure.bar_radius):
        if r == 0 and fill is not None:
            r = fill
        if not (math.isfinite(r) and r > 0):
            raise StructureError(f"bars[{i}].radius: {float(r):g} m; a bar as built needs a positive radius "
                                 f"(its section is a solid rod of that radius; set the bars' radius)")
        bars.append(MemberSpec(bm, Rod(float(r))))
    strings = []
    for j, (k, rho) in enumerate(zip(structure.stiffness, structure.rest_length)):
        area = float(k) * float(rho) / sm.youngs_modulus
        if not (math.isfinite(area) and area > 0 and math.isfinite(math.sqrt(area / math.pi))
                and math.sqrt(area / math.pi) > 0):
            raise StructureError(f"strings[{j}]: no cross-section as built: A = k rho / E = {float(k):g} N/m x "
                                 f"{float(rho):g} m / {sm.youngs_modulus:g} Pa = {area:g} m^2 (needs a positive "
                                 f"stiffness and rest length)")
        strings.append(MemberSpec(sm, Rod(math.sqrt(area / math.pi))))
    return bars, strings


# ============================================================================================ sizing
@dataclasses.dataclass(frozen=True)
class Sizing:
    """Minimal-mass member sizes for a load case at a safety factor.

    Attributes:
        bar_radius: (beta,) outer radii, m (0: unloaded, no material).  bar_mode: what sized each bar.
        bar_mass: (beta,) kg.  string_area: (alpha,) m^2.  string_mass: (alpha,) kg.
        forces: the member forces sized for.  safety_factor, wall_ratio: as asked.
    """

    bar_radius: np.ndarray
    bar_mode: tuple[str, ...]
    bar_mass: np.ndarray
    string_area: np.ndarray
    string_mass: np.ndarray
    forces: MemberForces
    safety_factor: float
    wall_ratio: float
    structure_bar_mass: float

    @property
    def total_mass(self) -> float:
        return float(self.bar_mass.sum() + self.string_mass.sum())

    def bar_specs(self, bar_material: Material | str) -> list[MemberSpec | None]:
        """The sized sections as member specs (None for an unloaded bar)."""
        return [MemberSpec(bar_material, section_from_ratio(float(r), self.wall_ratio)) if r > 0 else None
                for r in self.bar_radius]

    def lines(self) -> list[str]:
        out = [f"minimal-mass sizing at safety factor {self.safety_factor:g} (wall / radius {self.wall_ratio:g}): "
               f"{self.total_mass:.4g} kg (bars {self.bar_mass.sum():.4g}, strings {self.string_mass.sum():.4g}); "
               f"the structure's own bar_mass {self.structure_bar_mass:.4g} kg", MODEL]
        for i, r in enumerate(self.bar_radius):
            out.append(f"  b{i + 1}: radius {r * 1e3:.4g} mm ({self.bar_mode[i]}), {self.bar_mass[i]:.4g} kg")
        for j, a in enumerate(self.string_area):
            out.append(f"  s{j + 1}: area {a * 1e6:.4g} mm^2, {self.string_mass[j]:.4g} kg")
        return out


def _bar_radius(P: float, L: float, m: Material, sf: float, ratio: float) -> tuple[float, str]:
    """(outer radius m, governing mode) of the lightest bar of wall ratio ``ratio`` carrying |P| N at ``sf``:
    Euler buckling pi^3 E c4 r^4 / (4 L^2) >= sf P (c4 = 1 - (1 - ratio)^4) when compressed, and
    yield pi c2 r^2 sigma_y >= sf |P| (c2 = 1 - (1 - ratio)^2)."""
    if P == 0:
        return 0.0, UNLOADED
    c2, c4 = 1.0 - (1.0 - ratio) ** 2, 1.0 - (1.0 - ratio) ** 4
    r_yield = math.sqrt(sf * abs(P) / (math.pi * m.yield_strength * c2))
    if P < 0:
        return r_yield, YIELD
    r_buckle = (4.0 * sf * P * L ** 2 / (math.pi ** 3 * m.youngs_modulus * c4)) ** 0.25
    return (r_buckle, BUCKLING) if r_buckle >= r_yield else (r_yield, YIELD)


def size_minimal_mass(structure: Structure, load: LoadCase | None, safety_factor: float,
                      bar_material: Material | str, string_material: Material | str,
                      wall_ratio: float = 1.0) -> Sizing:
    """The lightest bars (solid rods, or tubes of wall = ``wall_ratio`` x outer radius) and strings that carry
    the member forces of ``load`` at ``safety_factor`` (see the module doc). Every bar and every string gets
    one material."""
    sf = positive(safety_factor, "safety_factor")
    section_from_ratio(1.0, wall_ratio)  # validates the ratio
    bm = _bar_material(bar_material, "bar_material")
    sm = material(string_material)
    f = member_forces(structure, load)
    Lb, Ls = structure.bar_lengths, structure.string_lengths
    sized = [_bar_radius(float(P), float(L), bm, sf, wall_ratio) for P, L in zip(f.bar_force, Lb)]
    radius = np.array([r for r, _ in sized], dtype=float)
    area = math.pi * radius ** 2 * (1.0 - (1.0 - wall_ratio) ** 2)
    s_area = sf * f.string_tension / sm.breaking_strength
    return Sizing(bar_radius=radius, bar_mode=tuple(m for _, m in sized), bar_mass=bm.density * area * Lb,
                  string_area=s_area, string_mass=sm.density * s_area * Ls, forces=f, safety_factor=sf,
                  wall_ratio=float(wall_ratio), structure_bar_mass=float(structure.bar_mass.sum()))
