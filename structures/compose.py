"""Composition by self-similar iteration (thesis Ch. 4): T- and D-iteration of chosen bars, and design recipes.

Usage::

    s = compose.t_iterate(bar, [0], alpha_T=45.0)            # Fig. 4.1: one bar -> a T-bar
    s = compose.d_iterate(s, [0, 1], alpha_D=30.0)           # Fig. 4.2: each half -> a D-bar (T_1D_1)
    r = compose.tkd1_recipe(2, dim=3)                        # T^2 then D on the last stage, as a Recipe
    s = compose.build_recipe(r)                              # the structure; s.meta["recipe"] is r.to_dict()
    s = compose.build_recipe(r.replace_step(1, compose.Step("T", [0], {"alpha_T": 30.0})))
    s = compose.build_recipe(compose.preset_recipe("t2d1-arm", {}))  # a preset, step by step
    perm = compose.node_permutation(presets.build("t2d1-arm"), s)  # its nodes' indices in s

The operators (a bar ``(a, b)`` of length ``l`` and direction ``d``; ``m`` = 2 in 2D, 3 in 3D):

- **T** (Fig. 4.1; 3D: the Sec. 4.2 T-bar): a new centre node ``c = (a + b)/2``; the bar becomes the two
  collinear horizontal bars ``(a, c)``, ``(c, b)``; ``m`` new tips at ``c + v u_i`` with the vertical
  (radial) length ``v = (l/2) tan(alpha_T)`` (or ``vertical``); radial bars ``(c, tip_i)``, strings
  ``(a, tip_i)``, ``(tip_i, b)`` (4 strings in 2D) and, in 3D, the tip triangle. ``c`` is a Class-k joint
  (two horizontal and ``m`` radial bars meet there).
- **D** (Sec. 2.9, Fig. 4.2; 3D: the Sec. 4.2 D-bar): the bar's ends stay the D-bar's ends; ``m`` middle
  nodes at ``c + r u_i`` with ``r = (l/2) tan(alpha_D)``; bars ``(a, mid_i)``, ``(mid_i, b)``; strings: the
  axial ``(a, b)`` and the middle string (2D) or middle triangle (3D).

Directions ``u_i``: 2D (the structure's z = 0 plane) ``u_1 = e_z x d`` ("up" for a bar along +x) and
``u_2 = -u_1``; 3D a ring around ``d`` at angles ``phase_deg + 0, 120, 240`` deg measured from ``e_1`` towards
``e_2 = d x e_1``, with ``e_1`` the unit part of +y normal to ``d`` (+z when ``d`` is along y). For a bar along
+x this is the presets' convention ``(x, r cos t, r sin t)``; defaults 150 deg for T tips and 90 deg for D
middles are those of ``presets.build("tkd1")`` (middles at 90/210/330, tips ``tip_phase_deg`` = 60 further).

**Numbering rule** (what a later step may name): existing nodes, bars and strings keep their indices. The
chosen bars are processed in ascending index order. Bar ``i`` keeps its index for its first new member (T: the
horizontal half ``(a, c)``; D: the D-bar bar ``(a, mid_1)``); every other new bar is appended after all
existing bars, operation after operation: T appends ``(c, b)`` then the ``m`` radial bars; D appends
``(a, mid_2..m)`` then ``(mid_1..m, b)``. New nodes are appended likewise (T: ``c`` then the tips; D: the
middles) and labelled ``n{n+1}..``; new strings are appended in the order listed above.

**Meta**: an operation's result drops the input's ``preset``, ``params``, ``prestress`` and ``recipe`` entries
(it is no longer that preset, and a recipe edited outside :func:`build_recipe` would lie); :func:`build_recipe`
writes ``meta["recipe"]`` (JSON, :meth:`Recipe.to_dict`) and the final ``meta["prestress"]``.

**Member properties**: ``mass="length"`` (default) gives each new bar its parent's mass per length times its
own length; ``mass="inherit"`` gives it the parent's mass. Radii are inherited. New strings get ``stiffness``
and ``damping`` if given, else the structure's mean (the project defaults when it has no strings). Existing
members keep theirs. With ``prestress=True`` (default) the result's rest lengths come from
:func:`structures.statics.prestressed` (Eq. 3.2, least-norm self-stress at ``gamma_min``).

Against the thesis: the 2D T-bar of Sec. 2.8 is Class-1 (its two bars cross without a joint), while Fig. 4.1's
iteration, like ``presets.build("tkd1")``, joins the vertical bars at the centre (here: two radial bars, up
and down), so the centre is a Class-k node. The presets' generator is matched, not Sec. 2.8.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np

from . import formats, limits, presets, statics
from .model import DEFAULT_DAMPING, DEFAULT_STIFFNESS, Structure, StructureError, member_lengths

__all__ = ["Step", "Recipe", "t_iterate", "d_iterate", "add_strings", "build_recipe", "tkd1_recipe",
           "arm_recipe", "preset_recipe", "node_permutation", "OPS", "ROLES", "MASS_RULES", "PRESET_RECIPES"]

#: step operations: T-iteration, D-iteration, and strings added between existing nodes
OPS = ("T", "D", "S")
#: roles of the bars a step creates, for selectors ``{"step": j, "role": ...}``
ROLES = {"T": ("horizontal", "radial"), "D": ("dbar",), "S": ()}
#: how a new bar's mass follows from its parent's
MASS_RULES = ("length", "inherit")
_T_DEFAULT_PHASE = 90.0 + presets.PRESETS["tkd1"].param("tip_phase_deg").default  # 150 deg: the tkd1 T tips
_D_DEFAULT_PHASE = 90.0  # the tkd1 D-bar middles


# ============================================================================================== checks
def _angle(value: Any, name: str, where: str) -> float:
    """An angle in (0, 90) deg, else a StructureError naming ``where.name`` and the figure."""
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise StructureError(f"{where}: {name} must be a number of degrees in (0, 90), got {value!r}") from None
    if isinstance(value, bool) or not (0.0 < x < 90.0):
        raise StructureError(f"{where}: {name} must be in (0, 90) deg (open), got {value!r}")
    return x


def _positive(value: Any, name: str, where: str, unit: str) -> float:
    try:
        x = float(value)
    except (TypeError, ValueError):
        x = math.nan
    if isinstance(value, bool) or not (math.isfinite(x) and x > 0.0):
        raise StructureError(f"{where}: {name} must be a positive number of {unit}, got {value!r}")
    return x


def _finite(value: Any, name: str, where: str) -> float:
    try:
        x = float(value)
    except (TypeError, ValueError):
        x = math.nan
    if isinstance(value, bool) or not math.isfinite(x):
        raise StructureError(f"{where}: {name} must be a finite number of degrees, got {value!r:.40}")
    return x


def _bar_selection(structure: Structure, bars: Any, where: str) -> list[int]:
    """The chosen bar indices, ascending; refuses an empty selection, non-integers, duplicates, indices out of
    range and bars with both ends pinned, naming ``where.bars[i]`` and the bar's label ``b{i+1}``."""
    if isinstance(bars, (int, np.integer)) and not isinstance(bars, bool):
        bars = [bars]
    if not isinstance(bars, (list, tuple, np.ndarray)) or len(bars) == 0:
        raise StructureError(f"{where}: bars must be a non-empty list of bar indices (0-based), got {bars!r:.60}")
    beta, out = structure.beta, []
    pinned = structure.pinned_mask
    for i, b in enumerate(bars):
        if isinstance(b, bool) or not isinstance(b, (int, np.integer)):
            raise StructureError(f"{where}: bars[{i}] must be a bar index (an integer), got {b!r:.40}")
        b = int(b)
        if not 0 <= b < beta:
            raise StructureError(f"{where}: bars[{i}] = {b} is out of range (the structure has {beta} bars: "
                                 f"indices 0..{beta - 1}, b1..b{beta})")
        if b in out:
            raise StructureError(f"{where}: bars[{i}] = {b} (b{b + 1}) is chosen twice")
        if pinned[structure.bars[b]].all():
            raise StructureError(f"{where}: bars[{i}] = {b} (b{b + 1}) has both ends pinned (fixed ground); "
                                 f"iterating it would leave its new members hanging on no free node")
        out.append(b)
    return sorted(out)


#: members one operation adds per chosen bar, by (op, dim): T m + 1 bars and 2m strings (+ the 3D tip triangle);
#: D 2m bars in place of one and the axial string plus the middle string (2D) or triangle (3D)
_ADDED_MEMBERS = {("T", 2): 3 + 4, ("T", 3): 4 + 9, ("D", 2): 3 + 2, ("D", 3): 5 + 4}


def _check_size(structure: Structure, added: int, where: str) -> None:
    """Refuse an operation whose result would exceed :data:`limits.MAX_COMPOSED_MEMBERS` (bars + strings)."""
    total = structure.beta + structure.alpha + added
    if total > limits.MAX_COMPOSED_MEMBERS:
        raise StructureError(f"{where}: the result would have {total:,} members (bars + strings); the limit is "
                             f"{limits.MAX_COMPOSED_MEMBERS:,} (its prestress would not be solved in reasonable time)")


def _dim(structure: Structure, dim: Any, where: str) -> int:
    if dim is None:
        return 2 if structure.planar else 3
    if isinstance(dim, bool) or dim not in (2, 3):
        raise StructureError(f"{where}: dim must be 2 or 3, got {dim!r}")
    if dim == 2 and not structure.planar:
        raise StructureError(f"{where}: dim=2 needs a planar structure (every node at z = 0); this one is not")
    return int(dim)


# ============================================================================================== geometry
def _ring(center: np.ndarray, d: np.ndarray, radius: float, dim: int, phase_deg: float) -> np.ndarray:
    """(3, m) points at ``radius`` m from ``center`` normal to the unit bar direction ``d`` (module docstring:
    2D up then down; 3D at ``phase_deg + 0/120/240`` deg)."""
    if dim == 2:
        u = np.array([-d[1], d[0], 0.0])  # e_z x d
        u /= np.linalg.norm(u)
        dirs = np.column_stack([u, -u])
    else:
        ref = np.array([0.0, 1.0, 0.0]) if abs(d[1]) < 0.9 else np.array([0.0, 0.0, 1.0])
        e1 = ref - (ref @ d) * d
        e1 /= np.linalg.norm(e1)
        e2 = np.cross(d, e1)
        t = np.radians(phase_deg + np.array([0.0, 120.0, 240.0]))
        c, s = np.cos(t), np.sin(t)
        c[np.abs(c) < 1e-15], s[np.abs(s) < 1e-15] = 0.0, 0.0  # cos 90 deg is 0, not 6e-17
        dirs = np.outer(e1, c) + np.outer(e2, s)
    return center[:, None] + radius * dirs


def _ring_strings(nodes: list[int]) -> list[tuple[int, int]]:
    """The strings closing a ring: one between the 2 nodes of 2D, the triangle of 3D."""
    if len(nodes) == 2:
        return [(nodes[0], nodes[1])]
    return [(nodes[0], nodes[1]), (nodes[1], nodes[2]), (nodes[2], nodes[0])]


# ============================================================================================== assembly
@dataclasses.dataclass
class _Draft:
    """A structure under construction: lists that the operators grow (module docstring's numbering rule)."""

    N: list[np.ndarray]
    bars: list[tuple[int, int]]
    bar_mass: list[float]
    bar_radius: list[float]
    strings: list[tuple[int, int]]
    stiffness: list[float]
    damping: list[float]
    rest: list[float]

    @classmethod
    def of(cls, s: Structure) -> "_Draft":
        return cls(list(s.N.T), [tuple(map(int, b)) for b in s.bars], s.bar_mass.tolist(), s.bar_radius.tolist(),
                   [tuple(map(int, q)) for q in s.strings], s.stiffness.tolist(), s.damping.tolist(),
                   s.rest_length.tolist())

    def node(self, p: np.ndarray) -> int:
        self.N.append(np.asarray(p, dtype=float))
        return len(self.N) - 1

    def bar(self, pair: tuple[int, int], mass: float, radius: float, at: int | None = None) -> int:
        if at is not None:
            self.bars[at], self.bar_mass[at], self.bar_radius[at] = pair, mass, radius
            return at
        self.bars.append(pair)
        self.bar_mass.append(mass)
        self.bar_radius.append(radius)
        return len(self.bars) - 1

    def string(self, pair: tuple[int, int], k: float, z: float) -> None:
        self.strings.append(pair)
        self.stiffness.append(k)
        self.damping.append(z)
        ends = np.column_stack([self.N[pair[0]], self.N[pair[1]]])
        self.rest.append(float(member_lengths(ends, np.array([[0, 1]]))[0]))  # tension-free until prestress


@dataclasses.dataclass(frozen=True)
class _Props:
    """The member rules of one operation (module docstring)."""

    mass: str
    stiffness: float
    damping: float

    def bar_mass(self, parent_mass: float, parent_length: float, length: float) -> float:
        """kg: the parent's mass per length times ``length`` (rule "length"), or the parent's (rule "inherit")."""
        return parent_mass * length / parent_length if self.mass == "length" else parent_mass


def _props(s: Structure, mass: str, stiffness: Any, damping: Any, where: str) -> _Props:
    if mass not in MASS_RULES:
        raise StructureError(f"{where}: mass must be one of {', '.join(MASS_RULES)}, got {mass!r}")
    if stiffness is None:
        k = float(s.stiffness.mean()) if s.alpha else DEFAULT_STIFFNESS
    else:
        k = _positive(stiffness, "stiffness", where, "N/m")
    if damping is None:
        z = float(s.damping.mean()) if s.alpha else DEFAULT_DAMPING
    else:
        try:
            z = float(damping)
        except (TypeError, ValueError):
            z = math.nan
        if isinstance(damping, bool) or not (math.isfinite(z) and z >= 0.0):
            raise StructureError(f"{where}: damping must be a number of N s/m >= 0, got {damping!r}")
    return _Props(mass, k, z)


def _t_one(dr: _Draft, i: int, dim: int, alpha_T: float, vertical: float | None, phase: float,
           pr: _Props) -> dict[str, list[int]]:
    """T-iterate bar ``i`` of the draft in place (Fig. 4.1); returns the new bars by role."""
    a, b = dr.bars[i]
    pa, pb = dr.N[a], dr.N[b]
    length = float(np.linalg.norm(pb - pa))
    d = (pb - pa) / length
    v = vertical if vertical is not None else 0.5 * length * math.tan(math.radians(alpha_T))
    m0, r0 = dr.bar_mass[i], dr.bar_radius[i]
    c = dr.node(0.5 * (pa + pb))
    tips = [dr.node(p) for p in _ring(dr.N[c], d, v, dim, phase).T]
    half = pr.bar_mass(m0, length, 0.5 * length)
    horizontal = [dr.bar((a, c), half, r0, at=i), dr.bar((c, b), half, r0)]
    radial = [dr.bar((c, q), pr.bar_mass(m0, length, v), r0) for q in tips]
    for pair in [(a, q) for q in tips] + [(q, b) for q in tips] + (_ring_strings(tips) if dim == 3 else []):
        dr.string(pair, pr.stiffness, pr.damping)
    return {"horizontal": horizontal, "radial": radial}


def _d_one(dr: _Draft, i: int, dim: int, alpha_D: float, phase: float, pr: _Props) -> dict[str, list[int]]:
    """D-iterate bar ``i`` of the draft in place (Sec. 2.9, Fig. 4.2); returns the new bars by role."""
    a, b = dr.bars[i]
    pa, pb = dr.N[a], dr.N[b]
    length = float(np.linalg.norm(pb - pa))
    d = (pb - pa) / length
    r = 0.5 * length * math.tan(math.radians(alpha_D))
    m0, r0 = dr.bar_mass[i], dr.bar_radius[i]
    mids = [dr.node(p) for p in _ring(0.5 * (pa + pb), d, r, dim, phase).T]
    each = pr.bar_mass(m0, length, 0.5 * length / math.cos(math.radians(alpha_D)))
    new = [dr.bar((a, mids[0]), each, r0, at=i)]
    new += [dr.bar((a, q), each, r0) for q in mids[1:]] + [dr.bar((q, b), each, r0) for q in mids]
    for pair in [(a, b)] + _ring_strings(mids):
        dr.string(pair, pr.stiffness, pr.damping)
    return {"dbar": new}


def _finish(s: Structure, dr: _Draft, prestress: bool, gamma_min: float, where: str) -> Structure:
    """The draft as a validated Structure (old labels kept, new nodes n{n+1}..), prestressed if asked."""
    n = len(dr.N)
    labels = list(s.labels) + [f"n{j + 1}" for j in range(s.n, n)]
    meta = {key: v for key, v in s.meta.items() if key not in ("preset", "params", "prestress", "recipe")}
    node_mass = np.concatenate([s.node_mass, np.zeros(n - s.n)])
    try:
        out = Structure.build(np.column_stack(dr.N), dr.bars, dr.strings, bar_mass=dr.bar_mass,
                              bar_radius=dr.bar_radius, stiffness=dr.stiffness, damping=dr.damping,
                              rest_length=dr.rest, pinned=s.pinned, node_mass=node_mass, labels=labels,
                              name=s.name, meta=meta)
        return statics.prestressed(out, gamma_min=gamma_min) if prestress else out
    except StructureError as exc:
        raise StructureError(f"{where}: {exc}") from None


def _iterate(structure: Structure, op: str, bars: Any, params: dict, where: str
             ) -> tuple[Structure, dict[str, list[int]]]:
    """Apply one T or D operation; returns the structure and the new bars by role (ascending bar order)."""
    p = dict(params)
    known = {"T": ("alpha_T", "vertical", "phase_deg"), "D": ("alpha_D", "phase_deg")}[op] + (
        "dim", "mass", "stiffness", "damping", "prestress", "gamma_min")
    unknown = sorted(set(p) - set(known))
    if unknown:
        raise StructureError(f"{where}: unknown parameter {unknown[0]!r} (known: {', '.join(known)})")
    chosen = _bar_selection(structure, bars, where)
    dim = _dim(structure, p.get("dim"), where)
    _check_size(structure, len(chosen) * _ADDED_MEMBERS[op, dim], where)
    pr = _props(structure, p.get("mass", "length"), p.get("stiffness"), p.get("damping"), where)
    phase = _finite(p.get("phase_deg", _T_DEFAULT_PHASE if op == "T" else _D_DEFAULT_PHASE), "phase_deg", where)
    gamma_min = _positive(p.get("gamma_min", 1.0), "gamma_min", where, "N/m")
    dr = _Draft.of(structure)
    roles: dict[str, list[int]] = {r: [] for r in ROLES[op]}
    if op == "T":
        alpha = _angle(p.get("alpha_T", 45.0), "alpha_T", where)
        vertical = p.get("vertical")
        vertical = None if vertical is None else _positive(vertical, "vertical", where, "m")
        for i in chosen:
            for r, ids in _t_one(dr, i, dim, alpha, vertical, phase, pr).items():
                roles[r] += ids
    else:
        alpha = _angle(p.get("alpha_D", 30.0), "alpha_D", where)
        for i in chosen:
            roles["dbar"] += _d_one(dr, i, dim, alpha, phase, pr)["dbar"]
    out = _finish(structure, dr, bool(p.get("prestress", True)), gamma_min, where)
    return out, {r: sorted(ids) for r, ids in roles.items()}


def t_iterate(structure: Structure, bars: Any, *, alpha_T: float = 45.0, vertical: float | None = None,
              dim: int | None = None, phase_deg: float = _T_DEFAULT_PHASE, mass: str = "length",
              stiffness: float | None = None, damping: float | None = None, prestress: bool = True,
              gamma_min: float = 1.0) -> Structure:
    """Replace each chosen bar by a T-bar (Fig. 4.1; module docstring for the layout and numbering).

    ``bars``: 0-based bar indices. ``alpha_T`` deg in (0, 90): vertical (radial) length = half the bar's length
    times tan(alpha_T), as ``presets.build("tkd1")``'s ``alpha_T``; ``vertical`` m overrides it. ``dim`` 2 or 3
    (default: 2 for a planar structure). ``phase_deg``: 3D angle of the first tip. ``mass`` "length" or
    "inherit"; ``stiffness`` N/m, ``damping`` N s/m of the new strings (default the structure's mean).
    ``prestress``: rest lengths from :func:`statics.prestressed` at ``gamma_min`` N/m. Raises StructureError
    ("t_iterate: ...") naming the field and figure for a bad selection or parameter.
    """
    params = {"alpha_T": alpha_T, "vertical": vertical, "dim": dim, "phase_deg": phase_deg, "mass": mass,
              "stiffness": stiffness, "damping": damping, "prestress": prestress, "gamma_min": gamma_min}
    return _iterate(structure, "T", bars, params, "t_iterate")[0]


def d_iterate(structure: Structure, bars: Any, *, alpha_D: float = 30.0, dim: int | None = None,
              phase_deg: float = _D_DEFAULT_PHASE, mass: str = "length", stiffness: float | None = None,
              damping: float | None = None, prestress: bool = True, gamma_min: float = 1.0) -> Structure:
    """Replace each chosen bar by a D-bar (Sec. 2.9, Fig. 4.2): the bar's ends become the D-bar's ends, its
    middle nodes at half the bar's length times tan(``alpha_D``) (deg, in (0, 90)) from its midpoint, so each
    D-bar bar makes ``alpha_D`` with the old bar. Other arguments as in :func:`t_iterate`."""
    params = {"alpha_D": alpha_D, "dim": dim, "phase_deg": phase_deg, "mass": mass, "stiffness": stiffness,
              "damping": damping, "prestress": prestress, "gamma_min": gamma_min}
    return _iterate(structure, "D", bars, params, "d_iterate")[0]


def add_strings(structure: Structure, pairs: Any, *, stiffness: float | None = None, damping: float | None = None,
                prestress: bool = True, gamma_min: float = 1.0, where: str = "add_strings") -> Structure:
    """Append strings joining existing node pairs (0-based), e.g. the arm's base-to-tip strings; new strings'
    properties as in :func:`t_iterate`."""
    if not isinstance(pairs, (list, tuple)) or not pairs:
        raise StructureError(f"{where}: pairs must be a non-empty list of node pairs, got {pairs!r:.60}")
    _check_size(structure, len(pairs), where)
    pr = _props(structure, "length", stiffness, damping, where)
    dr = _Draft.of(structure)
    for i, pair in enumerate(pairs):
        ok = isinstance(pair, (list, tuple)) and len(pair) == 2 and all(
            isinstance(q, (int, np.integer)) and not isinstance(q, bool) and 0 <= q < structure.n for q in pair)
        if not ok:
            raise StructureError(f"{where}: pairs[{i}] must be two node indices in 0..{structure.n - 1} "
                                 f"(n1..n{structure.n}), got {pair!r:.40}")
        dr.string((int(pair[0]), int(pair[1])), pr.stiffness, pr.damping)
    return _finish(structure, dr, prestress, _positive(gamma_min, "gamma_min", where, "N/m"), where)


# ============================================================================================== recipes
@dataclasses.dataclass(frozen=True)
class Step:
    """One operation of a recipe.

    ``op``: "T", "D" (bars: a list of 0-based bar indices, or a selector ``{"step": j, "role": r}`` naming the
    bars step ``j`` (0-based) created in role ``r`` ("horizontal"/"radial" of a T step, "dbar" of a D step),
    or ``"all"``) or "S" (``params["pairs"]``: node pairs to join by strings; ``bars`` unused, ``[]``).
    ``params``: the keyword arguments of :func:`t_iterate` / :func:`d_iterate` (``prestress`` excepted: a
    recipe prestresses once, at the end).
    """

    op: str
    bars: Any
    params: dict = dataclasses.field(default_factory=dict)

    def to_dict(self) -> dict:
        return {"op": self.op, "bars": self.bars, "params": dict(self.params)}

    @classmethod
    def from_dict(cls, d: Any, where: str = "step") -> "Step":
        if not isinstance(d, dict) or set(d) - {"op", "bars", "params"} or "op" not in d:
            raise StructureError(f"{where}: expected an object with op, bars, params, got {d!r:.60}")
        if d["op"] not in OPS:
            raise StructureError(f"{where}.op: must be one of {', '.join(OPS)}, got {d['op']!r}")
        params = d.get("params", {})
        if not isinstance(params, dict):
            raise StructureError(f"{where}.params: expected an object, got {params!r:.40}")
        return cls(d["op"], d.get("bars", []), dict(params))


@dataclasses.dataclass(frozen=True)
class Recipe:
    """A design as its recipe: a base and the steps applied to it, in order (JSON: :meth:`to_dict`).

    ``base``: ``{"preset": name, "params": {...}}`` (:func:`presets.build`) or ``{"structure": {...}}`` (a
    ``tensegrity-structure/1`` object). ``prestress``/``gamma_min``: the final prestress (Eq. 3.2).
    """

    base: dict
    steps: tuple[Step, ...] = ()
    gamma_min: float = 1.0
    prestress: bool = True

    def to_dict(self) -> dict:
        return {"base": self.base, "steps": [s.to_dict() for s in self.steps], "gamma_min": self.gamma_min,
                "prestress": self.prestress}

    @classmethod
    def from_dict(cls, d: Any) -> "Recipe":
        """The recipe of a structure file's ``meta["recipe"]``; StructureError naming the field otherwise."""
        if not isinstance(d, dict) or "base" not in d or set(d) - {"base", "steps", "gamma_min", "prestress"}:
            raise StructureError(f"recipe: expected an object with base, steps, gamma_min, prestress, got {d!r:.60}")
        steps = d.get("steps", [])
        if not isinstance(steps, list):
            raise StructureError(f"recipe.steps: expected a list, got {steps!r:.40}")
        if len(steps) > limits.MAX_RECIPE_STEPS:
            raise StructureError(f"recipe.steps: {len(steps):,} steps; the limit is {limits.MAX_RECIPE_STEPS}")
        prestress = d.get("prestress", True)
        if not isinstance(prestress, bool):
            raise StructureError(f"recipe.prestress: expected true or false, got {prestress!r:.40}")
        return cls(d["base"], tuple(Step.from_dict(s, f"recipe.steps[{j}]") for j, s in enumerate(steps)),
                   d.get("gamma_min", 1.0), prestress)

    def replace_step(self, j: int, step: Step) -> "Recipe":
        """The recipe with step ``j`` (0-based) replaced; rebuild with :func:`build_recipe`."""
        self._check_index(j)
        return dataclasses.replace(self, steps=self.steps[:j] + (step,) + self.steps[j + 1:])

    def remove_step(self, j: int) -> "Recipe":
        """The recipe without step ``j`` (0-based); later steps whose selection no longer exists are refused by
        :func:`build_recipe`."""
        self._check_index(j)
        return dataclasses.replace(self, steps=self.steps[:j] + self.steps[j + 1:])

    def append(self, step: Step) -> "Recipe":
        return dataclasses.replace(self, steps=self.steps + (step,))

    def _check_index(self, j: int) -> None:
        if isinstance(j, bool) or not isinstance(j, int) or not 0 <= j < len(self.steps):
            raise StructureError(f"recipe: step {j!r} does not exist (the recipe has {len(self.steps)} steps: "
                                 f"0..{len(self.steps) - 1})")


def _base(base: Any) -> Structure:
    if isinstance(base, dict) and set(base) <= {"preset", "params"} and "preset" in base:
        return presets.build(base["preset"], base.get("params"))
    if isinstance(base, dict) and set(base) == {"structure"}:
        return formats.structure_from_dict(base["structure"], "recipe.base.structure")
    raise StructureError(f"recipe.base: expected {{'preset': name, 'params': {{...}}}} or {{'structure': {{...}}}}, "
                         f"got {base!r:.60}")


def _resolve_bars(bars: Any, created: list[dict[str, list[int]]], s: Structure, where: str) -> list[int]:
    """A step's bar selection as indices: a list as given, ``"all"``, or ``{"step": j, "role": r}``."""
    if isinstance(bars, str) and bars == "all":
        return list(range(s.beta))
    if isinstance(bars, dict):
        j, role = bars.get("step"), bars.get("role")
        if set(bars) != {"step", "role"} or isinstance(j, bool) or not isinstance(j, int) \
                or not 0 <= j < len(created):
            earlier = f"0..{len(created) - 1}" if created else "there is none"
            raise StructureError(f"{where}.bars: selector {bars!r:.60} must name an earlier step ({earlier}) "
                                 f"and a role")
        if not isinstance(role, str) or role not in created[j]:
            raise StructureError(f"{where}.bars: step {j} created no bars of role {role!r} "
                                 f"(its roles: {', '.join(created[j]) or 'none'})")
        return list(created[j][role])
    return bars


def build_recipe(recipe: Recipe | dict) -> Structure:
    """The structure a recipe describes: its base, then each step (numbering rule: module docstring), then one
    prestress (:func:`statics.prestressed`). ``meta["recipe"]`` holds the recipe (JSON). A step that fails
    (e.g. a bar that no longer exists after an edit) raises StructureError "recipe.steps[j] (T): ...".
    """
    r = recipe if isinstance(recipe, Recipe) else Recipe.from_dict(recipe)
    if len(r.steps) > limits.MAX_RECIPE_STEPS:
        raise StructureError(f"recipe.steps: {len(r.steps):,} steps; the limit is {limits.MAX_RECIPE_STEPS}")
    s = _base(r.base)
    created: list[dict[str, list[int]]] = []
    for j, step in enumerate(r.steps):
        where = f"recipe.steps[{j}] ({step.op})"
        if step.op == "S":
            s = add_strings(s, step.params.get("pairs"), stiffness=step.params.get("stiffness"),
                            damping=step.params.get("damping"), prestress=False, where=where)
            created.append({})
            continue
        if "prestress" in step.params:
            raise StructureError(f"{where}: prestress is set once for the recipe, not per step")
        s, roles = _iterate(s, step.op, _resolve_bars(step.bars, created, s, where),
                            {**step.params, "prestress": False}, where)
        created.append(roles)
    if r.prestress:
        s = statics.prestressed(s, gamma_min=_positive(r.gamma_min, "gamma_min", "recipe", "N/m"))
    return s.replace(meta={**s.meta, "recipe": r.to_dict()})


# ============================================================================================== thesis recipes
def _bar_base(length: float, dim: int, name: str) -> dict:
    """A recipe base: one bar from the origin to (length, 0, 0) m."""
    s = Structure.build(np.array([[0.0, length], [0.0, 0.0], [0.0, 0.0]]), [(0, 1)], name=name)
    return {"structure": formats.structure_to_dict(s)}


def tkd1_recipe(k: int, dim: int = 2, alpha_T: float = 45.0, alpha_D: float = 30.0, ell_D: float = 1.0,
                gamma_min: float = 1.0) -> Recipe:
    """T_kD_1 (Sec. 4.1) as a recipe: one bar of span L = 2^k 2 ell_D cos(alpha_D) m, T-iterated k times (each
    time on the horizontal bars of the last T step), then D-iterated on the last stage's horizontal bars, as
    ``presets.build("tkd1", {"k": k, "dim": dim, "alpha_T": alpha_T, "alpha_D": alpha_D, "ell_D": ell_D})``."""
    span = 2 ** k * 2 * ell_D * math.cos(math.radians(alpha_D))
    steps = [Step("T", [0], {"alpha_T": alpha_T, "dim": dim, "mass": "inherit"})]
    steps += [Step("T", {"step": j, "role": "horizontal"}, {"alpha_T": alpha_T, "dim": dim, "mass": "inherit"})
              for j in range(k - 1)]
    steps.append(Step("D", {"step": k - 1, "role": "horizontal"}, {"alpha_D": alpha_D, "dim": dim,
                                                                   "mass": "inherit"}))
    return Recipe(_bar_base(span, dim, f"T{k}D1 ({dim}D, recipe)"), tuple(steps), gamma_min)


def arm_recipe(deployed: bool = False) -> Recipe:
    """The T2D1 arm of Sec. 4.3 as a recipe: a base of the axial bar n1-n2 (x = 0 to 1 stowed, 7 deployed;
    n1 pinned) and the pinned base triangle n3-n5 at x = 0, radius 1; T twice (vertical 1 m), D on the last
    stage at the arm's D-bar angle, then the three base-to-tip strings to the tips of the T-bar nearest the
    base (the second step's first T-bar: centre n10, tips n11-n13 in this numbering, at the base nodes'
    angles; the thesis's n6-n8)."""
    h, r = (0.875, 0.5) if deployed else (0.125, 1.0)
    base = np.hstack([[[0.0, 8 * h], [0.0, 0.0], [0.0, 0.0]],
                      _ring(np.zeros(3), np.array([1.0, 0.0, 0.0]), presets.ARM_RADIAL_LENGTH, 3, 150.0)])
    s = Structure.build(base, [(0, 1), (2, 3), (3, 4), (4, 2)], pinned=[0, 2, 3, 4],
                        name=f"T2D1 robotic arm, {'deployed' if deployed else 'stowed'} (recipe)")
    t = {"vertical": presets.ARM_RADIAL_LENGTH, "dim": 3, "mass": "inherit"}
    steps = (Step("T", [0], t), Step("T", {"step": 0, "role": "horizontal"}, t),
             Step("D", {"step": 1, "role": "horizontal"}, {"alpha_D": math.degrees(math.atan2(r, h)), "dim": 3,
                                                           "mass": "inherit"}),
             Step("S", [], {"pairs": [[2, 10], [3, 11], [4, 12]]}))
    return Recipe({"structure": formats.structure_to_dict(s)}, steps)


# ============================================================================================== presets as recipes
#: the presets that :func:`preset_recipe` writes as recipes, and the parameters each understands
PRESET_RECIPES = {"tkd1": ("k", "dim", "alpha_T", "radial_length", "alpha_D", "ell_D", "tip_phase_deg",
                           "gamma_min", "stiffness", "damping", "bar_mass", "bar_radius"),
                  "t2d1-arm": ("deployed", "gamma_min", "stiffness", "damping", "bar_mass", "bar_radius")}


def _per_stage(value: Any, k: int, name: str) -> list[Any]:
    """A preset's per-stage list (k values, or one for all) as k values; None stays k Nones."""
    if value is None:
        return [None] * k
    values = list(value) if isinstance(value, (list, tuple)) else [value]
    if len(values) == 1:
        values = values * k
    if len(values) != k:
        raise StructureError(f"preset_recipe: {name} must have 1 or {k} values (one per stage), got {len(values)}")
    return values


def _with_members(r: Recipe, p: dict) -> Recipe:
    """``r`` with the preset's member properties: the base's bars get ``bar_mass`` kg and ``bar_radius`` m
    (each step inherits them: mass rule "inherit"), every step's new strings ``stiffness`` N/m and ``damping``
    N s/m, and the final prestress at ``gamma_min`` N/m."""
    base = formats.structure_from_dict(r.base["structure"], "preset_recipe.base")
    base = base.replace(bar_mass=np.full(base.beta, float(p.get("bar_mass", 1.0))),
                        bar_radius=np.full(base.beta, float(p.get("bar_radius", 0.0))))
    strings = {key: float(p[key]) for key in ("stiffness", "damping") if p.get(key) is not None}
    steps = tuple(dataclasses.replace(st, params={**st.params, **strings}) for st in r.steps)
    return dataclasses.replace(r, base={"structure": formats.structure_to_dict(base)}, steps=steps,
                               gamma_min=float(p.get("gamma_min", r.gamma_min)))


def preset_recipe(name: str, params: dict | None = None) -> Recipe:
    """The recipe that builds ``presets.build(name, params)`` step by step (the same structure up to node
    numbering: :func:`node_permutation`), for the presets of :data:`PRESET_RECIPES`: ``"tkd1"`` through
    :func:`tkd1_recipe` (per-stage ``alpha_T`` or ``radial_length`` as each T step's ``alpha_T`` /
    ``vertical``, ``tip_phase_deg`` as the T steps' ``phase_deg`` = 90 + it) and ``"t2d1-arm"`` through
    :func:`arm_recipe`; member properties as :func:`_with_members`. ``params`` as resolved by the preset
    (``Structure.meta["params"]``). StructureError for another preset or a parameter it does not know."""
    if name not in PRESET_RECIPES:
        raise StructureError(f"preset_recipe: preset {name!r} has no recipe (those that do: "
                             f"{', '.join(PRESET_RECIPES)})")
    p = dict(presets.build(name, params).meta["params"])  # resolved and checked by the preset itself
    unknown = sorted(set(p) - set(PRESET_RECIPES[name]))
    if unknown:
        raise StructureError(f"preset_recipe: preset {name!r} parameter {unknown[0]!r} has no recipe equivalent")
    if name == "t2d1-arm":
        return _with_members(arm_recipe(bool(p["deployed"])), p)
    k, dim = int(p["k"]), int(p["dim"])
    r = tkd1_recipe(k, dim, alpha_D=float(p["alpha_D"]), ell_D=float(p["ell_D"]))
    angles, radial = _per_stage(p["alpha_T"], k, "alpha_T"), _per_stage(p.get("radial_length"), k, "radial_length")
    steps = list(r.steps)
    for j in range(k):
        knob = {"vertical": float(radial[j])} if radial[j] is not None else {"alpha_T": float(angles[j])}
        rest = {key: v for key, v in steps[j].params.items() if key not in ("alpha_T", "vertical")}
        if dim == 3:
            rest["phase_deg"] = 90.0 + float(p.get("tip_phase_deg", 60.0))
        steps[j] = dataclasses.replace(steps[j], params={**knob, **rest})
    return _with_members(dataclasses.replace(r, steps=tuple(steps)), p)


def node_permutation(a: Structure, b: Structure, atol: float = 1e-9) -> np.ndarray:
    """(a.n,) int: the index in ``b`` of each node of ``a``, matched by position (within ``atol`` m): the
    renumbering between two builds of one design (a preset and its recipe, :func:`preset_recipe`).
    StructureError when the node sets differ (another count, a node of one with no node of the other within
    ``atol``, or two nodes within ``atol`` of one another, which makes the matching ambiguous)."""
    if a.n != b.n:
        raise StructureError(f"node_permutation: the structures have {a.n} and {b.n} nodes")
    from scipy.spatial import cKDTree

    tree = cKDTree(b.N.T)
    dist, idx = tree.query(a.N.T, k=min(2, b.n))
    dist, idx = dist.reshape(a.n, -1), idx.reshape(a.n, -1)
    far = int(np.argmax(dist[:, 0]))
    if dist[far, 0] > atol:
        raise StructureError(f"node_permutation: node {a.labels[far]} at {np.round(a.N[:, far], 6).tolist()} m has "
                             f"no node of the other structure within {atol:g} m (nearest {dist[far, 0]:.3g} m)")
    if b.n > 1 and dist[:, 1].min() <= atol:
        i = int(np.argmin(dist[:, 1]))
        raise StructureError(f"node_permutation: nodes {b.labels[idx[i, 0]]} and {b.labels[idx[i, 1]]} lie within "
                             f"{atol:g} m of one another: the matching by position is ambiguous")
    perm = idx[:, 0].astype(int)
    if len(np.unique(perm)) != a.n:  # cannot happen once each node has one near neighbour, but say so if it does
        raise StructureError("node_permutation: two nodes match the same node of the other structure")
    return perm
