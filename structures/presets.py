"""Ready-made structures of the thesis: T-bar, D-bar, double pendulum, the T_kD_1 family, the T2D1 arm and the
cylindrical triplex.

Usage::

    build("tbar")                                  # Sec. 2.8, exactly as in the thesis
    build("tkd1", {"k": "3", "dim": "3"})          # values may be strings, as from ``--set k=3``
    describe()                                      # the listing printed by ``tensegrity preset``

Every preset returns a :class:`~structures.model.Structure` with ``name`` set and
``meta = {"preset": name, "params": {...resolved params...}, ...}``; prestressed presets also carry
``meta["prestress"]`` (see :class:`structures.statics.Prestress`). Coordinates are metres; 2D presets lie in
the z = 0 plane. Node indices are 0-based (the thesis's ``n1`` is node 0).

Member defaults (all presets): ``stiffness`` 100 N/m, ``damping`` 0 N s/m, ``bar_mass`` 1 kg and
``bar_radius`` 0 m (thin rods, as in the thesis's simulations, including the arm).

Angle convention in 3D: a node "at angle theta" around the x axis sits at ``(x, r cos theta, r sin theta)``,
theta measured in the y-z plane from +y towards +z, so theta = 90 deg is the y = 0, z > 0 half-plane.

Preset notes (choices the thesis leaves open are marked *):

- ``tbar`` dim 2: Sec. 2.8 exactly (rho = ``rest_ratio`` * ||s|| = sqrt(2)/2, not re-prestressed);
  ``numbering="rotated"`` turns the nodes by 180 deg (n1 = (1, 0)), keeping the member lists, which is how the
  Sec. 3.7 case study reads ("s1 and s4 on the right"). dim 3 (Sec. 4.2): n1 axial tip at -L/2, n2 centre
  (the Class-5 joint), n3-n5 radial tips at 90/210/330 deg, n6 axial tip at +L/2*.
- ``dbar`` dim 2: Sec. 2.9 exactly (rho = 1). Its 4 nodes are already all joined, so Sec. 3.8's extra strings
  need extra nodes: ``anchors`` adds pinned nodes and ``extra_strings`` joins them (tension-free)*.
  dim 3: n1 end at -L/2, n2-n4 middle ring, n5 end at +L/2*.
- ``double-pendulum``: Sec. 2.7 without its strings: the thesis's massless strings along the bars only
  satisfied its software's need for one string and exert no force.
- ``tkd1``: see :func:`_tkd1_layout`; the T-bar radial bars all attach at the centre node in 2D as in 3D
  (2D: two bars, up and down)*, so the centres are Class-6 (2D) / Class-9 (3D) joints; counts in
  :func:`tkd1_counts`. k runs over [1, 6] (:data:`TKD1_K_MAX`); in 2D the default stiffness holds k <= 5
  (:data:`TKD1_K_MAX_2D`: the force densities double per stage).
- ``t2d1-arm``: tkd1(k=2, dim=3) renumbered as in Sec. 4.3, plus a pinned base n27-n29 (x = 0, radius 1, at
  the radial-tip angles 150/270/30 deg) with a bar triangle and three strings n27-n6, n28-n7, n29-n8 to the
  first T-bar's tips at the same angles*; n1 is pinned. Stowed: D-bar span 0.25 m, middle radius 1; deployed:
  span 1.75 m, radius 0.5 (:func:`t2d1_arm_geometry` interpolates). Prestress is computed in the chosen
  configuration.
- Member order*: along x, each D-bar's bars/strings followed by those of the T-bar centred at its far end;
  the arm's base members come last.
- ``triplex`` (Fig. 5.1, Sec. 5.2.1): :mod:`structures.formfind`'s prism of 3 bars standing on z = 0 (axis +z),
  n1-n3 the bottom triangle (pinned: on the table), n4-n6 the top; b_i joins n_i to n_(i+3); s1-s3 bottom,
  s4-s6 top, s7-s9 verticals n1-n6, n2-n4, n3-n5. The twist is form-found (150 deg), the height follows from
  the bar length*. Lab-model defaults*: 0.3 m bars, radius 0.1 m, 50 g bars of 4 mm radius.
"""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Callable
from typing import Any

import numpy as np

from . import formfind, statics
from .model import Structure, StructureError, out_of_range

__all__ = [
    "PRESETS",
    "Param",
    "Preset",
    "build",
    "describe",
    "thesis_tbar_perturbed",
    "thesis_dbar_perturbed",
    "t2d1_arm_geometry",
    "tkd1_counts",
    "ARM_DBAR_LENGTH",
    "ARM_RADIAL_LENGTH",
    "ARM_PINNED",
    "DeploymentBasis",
    "deployment_basis",
]


# ============================================================================================== parameters
@dataclasses.dataclass(frozen=True)
class Param:
    """One preset parameter.

    ``kind``: ``float``, ``int``, ``bool``, ``choice`` (one of ``choices``), ``floats`` (a number or a list of
    numbers, given as ``"30,40"`` on a command line), ``ints`` (list of node indices) or ``pairs`` (list of node
    pairs, ``"0-2,1-3"`` or JSON ``"[[0,2],[1,3]]"``). ``lo``/``hi`` bound numbers (``open_lo``/``open_hi`` make
    the bound strict). ``optional`` allows ``None`` (``"none"``). ``dims`` limits the parameter to some ``dim``.
    ``step`` is the step of the studio's widget for it (:meth:`widget`), in the parameter's unit.
    """

    name: str
    kind: str
    default: Any
    unit: str = ""
    doc: str = ""
    lo: float | None = None
    hi: float | None = None
    open_lo: bool = False
    open_hi: bool = False
    choices: tuple = ()
    optional: bool = False
    dims: tuple[int, ...] | None = None
    step: float | None = None

    def widget(self) -> tuple[float | None, float | None, float, Any]:
        """(min, max, step, initial value) of a studio slider or number field for this parameter: the range
        :func:`build` accepts, an open bound moved in by one ``step`` (so every value offered is accepted),
        and the default (the first value of a list default, e.g. ``alpha_T``'s [45] -> 45)."""
        if self.step is None:
            raise ValueError(f"param {self.name!r} has no widget step")
        lo = None if self.lo is None else self.lo + (self.step if self.open_lo else 0)
        hi = None if self.hi is None else self.hi - (self.step if self.open_hi else 0)
        initial = self.default[0] if isinstance(self.default, (list, tuple)) else self.default
        return lo, hi, self.step, initial

    def range_text(self) -> str:
        if self.lo is not None and self.hi is not None:
            return f"in {'(' if self.open_lo else '['}{self.lo:g}, {self.hi:g}{')' if self.open_hi else ']'}"
        if self.lo is not None:
            return f"{'>' if self.open_lo else '>='} {self.lo:g}"
        if self.hi is not None:
            return f"{'<' if self.open_hi else '<='} {self.hi:g}"
        return ""

    def describe(self) -> dict:
        return {"name": self.name, "type": self.kind, "default": self.default, "unit": self.unit, "doc": self.doc,
                "range": self.range_text() or None, "choices": list(self.choices) or None,
                "dims": list(self.dims) if self.dims else None}


@dataclasses.dataclass(frozen=True)
class Preset:
    """A named structure generator: ``builder(resolved_params) -> Structure``."""

    name: str
    doc: str
    params: tuple[Param, ...]
    builder: Callable[[dict], Structure]

    def param(self, name: str) -> Param | None:
        return next((p for p in self.params if p.name == name), None)


_TRUE = {"true", "yes", "on", "1", "y", "t"}
_FALSE = {"false", "no", "off", "0", "n", "f"}
_NONE = {"", "none", "null", "-"}


class _BadValue(Exception):
    """Internal: raised by the coercers, turned into a StructureError naming the preset and param."""


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, (bool, np.bool_))


def _to_float(v: Any) -> float:
    if isinstance(v, str):
        try:
            v = float(v.strip())
        except ValueError:
            raise _BadValue from None
    if not _is_number(v) or not math.isfinite(float(v)):
        raise _BadValue
    return float(v)


def _to_int(v: Any) -> int:
    if isinstance(v, str):
        s = v.strip()
        try:
            v = int(s)
        except ValueError:
            try:
                v = float(s)
            except ValueError:
                raise _BadValue from None
    if not _is_number(v) or not math.isfinite(float(v)) or float(v) != round(float(v)):
        raise _BadValue
    return int(round(float(v)))


def _split_list(v: Any) -> list:
    """A list from a list/tuple/array, a JSON list string, or a comma/semicolon/space separated string."""
    if isinstance(v, str):
        s = v.strip()
        if s.startswith("["):
            try:
                v = json.loads(s)
            except json.JSONDecodeError:
                raise _BadValue from None
        else:
            return [t for t in s.replace(";", ",").replace(" ", ",").split(",") if t]
    if isinstance(v, np.ndarray):
        v = v.tolist()
    if isinstance(v, (list, tuple)):
        return list(v)
    return [v]


def _coerce(p: Param, v: Any) -> Any:
    """Coerce ``v`` to ``p``'s kind and check its range; raises _BadValue(expected text)."""
    if p.optional and (v is None or (isinstance(v, str) and v.strip().lower() in _NONE)):
        return None
    rng = p.range_text()
    if p.kind in ("float", "int"):
        convert, what = (_to_float, "a number") if p.kind == "float" else (_to_int, "an integer")
        try:
            x = convert(v)
        except _BadValue:
            raise _BadValue(f"{what}{' ' + rng if rng else ''}") from None
        _check_range(p, x, f"{what} {rng}")
        return x
    if p.kind == "bool":
        if isinstance(v, (bool, np.bool_)):
            return bool(v)
        if _is_number(v) and float(v) in (0.0, 1.0):
            return bool(v)
        if isinstance(v, str) and v.strip().lower() in _TRUE | _FALSE:
            return v.strip().lower() in _TRUE
        raise _BadValue("true or false")
    if p.kind == "choice":
        for c in p.choices:
            if v == c or (isinstance(v, str) and v.strip().lower() == str(c).lower()):
                return c
        raise _BadValue("one of " + ", ".join(repr(c) for c in p.choices))
    if p.kind == "floats":
        what = f"a number or a list of numbers{' ' + rng if rng else ''}"
        try:
            xs = [_to_float(x) for x in _split_list(v)]
        except _BadValue:
            raise _BadValue(what) from None
        if not xs:
            raise _BadValue(what)
        for x in xs:
            _check_range(p, x, what)
        return xs
    if p.kind == "ints":
        if v is None or (isinstance(v, str) and v.strip().lower() in _NONE):
            return []
        try:
            xs = [_to_int(x) for x in _split_list(v)]
        except _BadValue:
            raise _BadValue("a list of node indices (e.g. 0,2)") from None
        if any(x < 0 for x in xs):
            raise _BadValue("a list of node indices >= 0 (e.g. 0,2)")
        return xs
    if p.kind == "pairs":
        return _coerce_pairs(v)
    if p.kind == "points":
        return _coerce_points(v)
    raise AssertionError(f"unknown param kind {p.kind}")  # pragma: no cover - a programming error


def _coerce_pairs(v: Any) -> list[list[int]]:
    what = "a list of node pairs (e.g. 0-2,1-3 or [[0,2],[1,3]])"
    if v is None or (isinstance(v, str) and v.strip().lower() in _NONE):
        return []
    out: list[list[int]] = []
    try:
        if isinstance(v, str) and not v.strip().startswith("["):
            for tok in v.replace(";", " ").replace(",", " ").split():
                parts = tok.replace(":", "-").split("-")
                if len(parts) != 2:
                    raise _BadValue
                out.append([_to_int(parts[0]), _to_int(parts[1])])
        else:
            for item in _split_list(v):
                pair = _split_list(item)
                if len(pair) != 2:
                    raise _BadValue
                out.append([_to_int(pair[0]), _to_int(pair[1])])
    except _BadValue:
        raise _BadValue(what) from None
    if any(a < 0 or b < 0 for a, b in out):
        raise _BadValue(what)
    return out


def _coerce_points(v: Any) -> list[list[float]]:
    what = "a list of points (e.g. -1,1;1,1 or [[-1,1],[1,1]]), 2 or 3 coordinates each, m"
    if v is None or (isinstance(v, str) and v.strip().lower() in _NONE):
        return []
    try:
        items = [t for t in v.split(";") if t.strip()] if isinstance(v, str) and not v.strip().startswith("[") \
            else _split_list(v)
        out = [[_to_float(c) for c in _split_list(item)] for item in items]
    except _BadValue:
        raise _BadValue(what) from None
    if any(len(q) not in (2, 3) for q in out):
        raise _BadValue(what)
    return [q + [0.0] * (3 - len(q)) for q in out]


def _check_range(p: Param, x: float, what: str) -> None:
    if p.lo is not None and (x < p.lo or (p.open_lo and x == p.lo)):
        raise _BadValue(what)
    if p.hi is not None and (x > p.hi or (p.open_hi and x == p.hi)):
        raise _BadValue(what)


def _resolve(preset: Preset, params: dict | None) -> dict:
    """Defaults merged with ``params``, coerced and checked. Only parameters that apply to the dim are kept."""
    given = dict(params or {})
    for key in given:
        if preset.param(key) is None:
            known = ", ".join(p.name for p in preset.params)
            raise StructureError(f"preset {preset.name}: unknown param {key!r} (known: {known})")
    out: dict[str, Any] = {}
    dim_param = preset.param("dim")
    order = sorted(preset.params, key=lambda p: p.name != "dim")  # resolve dim first
    for p in order:
        dim = out.get("dim", dim_param.default if dim_param else None)
        applies = p.dims is None or dim in p.dims
        if p.name in given:
            if not applies:
                raise StructureError(f"preset {preset.name}: param {p.name!r} applies only with dim="
                                     f"{'|'.join(str(d) for d in p.dims)}, not dim={dim}")
            try:
                out[p.name] = _coerce(p, given[p.name])
            except _BadValue as exc:
                raise StructureError(f"preset {preset.name}: param {p.name!r} must be {exc.args[0]}, "
                                     f"got {given[p.name]!r}") from None
        elif applies:
            out[p.name] = _coerce(p, p.default) if p.default is not None else None
    return {p.name: out[p.name] for p in preset.params if p.name in out}


def _param_error(preset: str, name: str, message: str) -> StructureError:
    return StructureError(f"preset {preset}: param {name!r} {message}")


# common member parameters ------------------------------------------------------------------------------
def _members(bar_radius: float = 0.0) -> tuple[Param, ...]:
    return (
        Param("stiffness", "float", 100.0, "N/m", "string extensional stiffness k", lo=0.0),
        Param("damping", "float", 0.0, "N s/m", "string damping z", lo=0.0),
        Param("bar_mass", "float", 1.0, "kg", "mass of each bar", lo=0.0, open_lo=True),
        Param("bar_radius", "float", bar_radius, "m", "bar radius (inertia, Eq. 2.12); 0 = thin rod", lo=0.0),
    )


def _gamma_min(dims: tuple[int, ...] | None = None) -> Param:
    return Param("gamma_min", "float", 1.0, "N/m", "least string force density of the computed prestress",
                 lo=0.0, open_lo=True, dims=dims)


def _member_kwargs(p: dict) -> dict:
    return {"stiffness": p["stiffness"], "damping": p["damping"], "bar_mass": p["bar_mass"],
            "bar_radius": p["bar_radius"]}


def _with_prestress(s: Structure, gamma_min: float) -> Structure:
    """Rest lengths from statics.prestress; the fallback (not all taut) is recorded in meta['prestress']."""
    return statics.prestressed(s, gamma_min=gamma_min)


# ============================================================================================== geometry
#: Largest T_kD_1 stage count offered. k = 7 (3D: 1655 members) is where the prestress program (a dense
#: equilibrium matrix of rank 1273 among 1533 rows) makes Clarabel fail, and 6 already takes seconds.
TKD1_K_MAX = 6
#: Largest k a 2D T_kD_1 reaches with the default stiffness: its axial strings need a force density of
#: 2^(k+1) - 1 N/m at gamma_min = 1 N/m, at k = 6 127 N/m, beyond 100 N/m (no positive rest length).
TKD1_K_MAX_2D = 5
_THESIS_SQUARE = np.array([[-1.0, 0.0, 1.0, 0.0], [0.0, -1.0, 0.0, 1.0], [0.0, 0.0, 0.0, 0.0]])  # Secs. 2.8, 2.9


def _ring(x: float, r: float, angles_deg: list[float]) -> np.ndarray:
    """(3, m) points at ``x`` on a circle of radius ``r`` around the x axis (3D angle convention)."""
    t = np.radians(np.asarray(angles_deg, dtype=float))
    c, s = np.cos(t), np.sin(t)
    c[np.abs(c) < 1e-15], s[np.abs(s) < 1e-15] = 0.0, 0.0  # cos 90 deg is 0, not 6e-17
    return np.vstack([np.full(len(t), float(x)), r * c, r * s])


def _ring2(x: float, r: float) -> np.ndarray:
    """(3, 2) points up (+y) and down (-y) at ``x``, in the z = 0 plane (2D)."""
    return np.array([[x, x], [r, -r], [0.0, 0.0]], dtype=float)


def _rotate_180(N: np.ndarray) -> np.ndarray:
    """Nodes rotated by 180 deg about the z axis (the T-bar's 'rotated' numbering)."""
    out = np.array(N, dtype=float)
    out[:2] *= -1.0
    return out + 0.0  # no negative zeros


def thesis_tbar_perturbed(numbering: str = "thesis") -> np.ndarray:
    """(3, 4) node matrix of the perturbed T-bar (Sec. 2.8, Fig. 2.6(b)), m.

    The vertical bar (n2, n4) is moved left by l0/2 = 0.5 m: n2 = (-0.5, -1), n4 = (-0.5, 1). With
    ``numbering="rotated"`` the same shape rotated by 180 deg, matching ``build('tbar', {'numbering': 'rotated'})``.
    """
    N = np.array(_THESIS_SQUARE)
    N[0, [1, 3]] -= 0.5
    if numbering == "rotated":
        return _rotate_180(N)
    if numbering != "thesis":
        raise StructureError(f"numbering: must be 'thesis' or 'rotated', got {numbering!r}")
    return N


def thesis_dbar_perturbed() -> np.ndarray:
    """(3, 4) node matrix of the perturbed D-bar (Sec. 2.9, Fig. 2.8(b)), m.

    The n1-n3 distance is halved (n1 = (-0.5, 0), n3 = (0.5, 0)) and n2, n4 move to keep the bar length sqrt(2):
    n2 = (0, -sqrt(1.75)), n4 = (0, sqrt(1.75)).
    """
    h = math.sqrt(1.75)
    return np.array([[-0.5, 0.0, 0.5, 0.0], [0.0, -h, 0.0, h], [0.0, 0.0, 0.0, 0.0]])


# ----------------------------------------------------------------------------------- T_k D_1 layout
@dataclasses.dataclass(frozen=True)
class _Layout:
    """Nodes, members and node roles of a T_kD_1 structure (uniform numbering, see :func:`_tkd1_layout`)."""

    N: np.ndarray  # (3, n)
    bars: list[tuple[int, int]]
    strings: list[tuple[int, int]]
    axial: list[int]  # 2^k + 1 axial node indices, x = 0 .. L
    middles: list[list[int]]  # per D-bar (2^k), its middle nodes
    tips: dict[int, list[int]]  # axial position j (a T-bar centre) -> its radial tips
    span: float  # L, m


def _stage_of(j: int, k: int) -> int:
    """T-bar stage (1 = the main T-bar) of axial node j, 0 < j < 2^k: k minus the 2-adic valuation of j."""
    v = 0
    while j % 2 == 0:
        j //= 2
        v += 1
    return k - v


def _tkd1_layout(k: int, dim: int, h_D: float, r_D: float, radii: list[float], tip_phase_deg: float) -> _Layout:
    """Build the T_kD_1 structure along the x axis from x = 0 to x = L = 2^k * 2 h_D (Sec. 4.1, Fig. 4.2).

    k stages of T-bars (stage s has 2^(s-1) T-bars of half-span L / 2^s; ``radii[s-1]`` is its radial length),
    then each of the 2^k axial members is a D-bar of half-span ``h_D`` and middle radius ``r_D``.
    Node order: axial node 0, then for each D-bar along x its middle nodes, its far axial node and, if that is
    a T-bar centre, the centre's radial tips. Members: for each D-bar along x its bars then strings, each
    followed by the T-bar centred at its far end. 2D (dim=2): two middle nodes / tips, up (+y) then down (-y);
    3D: three, D-bar middles at 90, 210, 330 deg and radial tips offset by ``tip_phase_deg``.
    """
    m = 2 if dim == 2 else 3
    count = 2 ** k
    mid_angles = [90.0, 210.0, 330.0]
    tip_angles = [a + tip_phase_deg for a in mid_angles]

    def ring(x: float, r: float, angles: list[float]) -> np.ndarray:
        return _ring2(x, r) if dim == 2 else _ring(x, r, angles)

    # nodes ------------------------------------------------------------------------------------------
    cols: list[np.ndarray] = [np.zeros((3, 1))]
    n = 1
    axial, middles, tips = [0], [], {}
    for j in range(count):
        cols.append(ring((2 * j + 1) * h_D, r_D, mid_angles))
        middles.append(list(range(n, n + m)))
        n += m
        cols.append(np.array([[(2 * j + 2) * h_D], [0.0], [0.0]]))
        axial.append(n)
        n += 1
        c = j + 1
        if c < count:  # axial node c is a T-bar centre
            cols.append(ring((2 * c) * h_D, radii[_stage_of(c, k) - 1], tip_angles))
            tips[c] = list(range(n, n + m))
            n += m
    # members ----------------------------------------------------------------------------------------
    bars: list[tuple[int, int]] = []
    strings: list[tuple[int, int]] = []
    for j in range(count):
        a, b, mids = axial[j], axial[j + 1], middles[j]
        bars += [(a, q) for q in mids] + [(q, b) for q in mids]  # 2m D-bar bars
        strings.append((a, b))  # the D-bar's axial (end-to-end) string
        strings += [(mids[0], mids[1])] if m == 2 else [(mids[0], mids[1]), (mids[1], mids[2]), (mids[2], mids[0])]
        c = j + 1
        if c in tips:
            t, half = tips[c], 2 ** (k - _stage_of(c, k))  # the T-bar spans axial positions c - half .. c + half
            bars += [(axial[c], q) for q in t]  # radial bars, all attached at the centre
            strings += [(axial[c - half], q) for q in t] + [(q, axial[c + half]) for q in t]
            if m == 3:
                strings += [(t[0], t[1]), (t[1], t[2]), (t[2], t[0])]  # tip triangle
    return _Layout(N=np.hstack(cols), bars=bars, strings=strings, axial=axial, middles=middles, tips=tips,
                   span=count * 2.0 * h_D)


def tkd1_counts(k: int, dim: int) -> dict[str, int]:
    """Node, bar and string counts of T_kD_1 as built here.

    With D = 2^k D-bars, T = 2^k - 1 T-bars and m = 2 (2D) or 3 (3D) nodes per ring:
    nodes = (D + 1) axial + m T tips + m D middles = 2^k (2m + 1) + 1 - m;
    bars = m T radial + 2m D;
    strings = T (2m + t_m) + D (1 + d_m): each T-bar has 2m tip-to-end strings plus a tip triangle in 3D
    (t_3 = 3, t_2 = 0); each D-bar one axial string plus d_2 = 1 middle string or a d_3 = 3 middle triangle.
    3D, k = 2: 26 nodes, 33 bars, 43 strings. Class: max(2m, m + 2m) = 3m at the T-bar centres (k >= 1).
    """
    m = 2 if dim == 2 else 3
    D, T = 2 ** k, 2 ** k - 1
    tee = 2 * m + (3 if m == 3 else 0)
    dee = 1 + (1 if m == 2 else 3)
    return {"nodes": D * (2 * m + 1) + 1 - m, "bars": m * T + 2 * m * D, "strings": T * tee + D * dee,
            "class": 3 * m}


# ----------------------------------------------------------------------------------- the T2D1 arm (Sec. 4.3)
#: Length of every D-bar bar of the arm, m: stowed half-span 0.125 at radius 1, deployed 0.875 at radius 0.5.
ARM_DBAR_LENGTH = math.sqrt(0.875**2 + 0.5**2)
ARM_RADIAL_LENGTH = 1.0  # m, T-bar radial bars (perpendicular to x)
ARM_TIP_PHASE_DEG = 60.0  # radial tips sit 60 deg from the D-bar middle nodes
_ARM_STOWED_ANGLE = math.atan2(1.0, 0.125)  # D-bar bar angle from the x axis, rad (stowed: end effector x = 1)
_ARM_DEPLOYED_ANGLE = math.atan2(0.5, 0.875)  # deployed: end effector x = 7
ARM_PINNED = (0, 26, 27, 28)  # n1 and the base n27-n29


def _arm_layout(s: float) -> tuple[_Layout, list[int]]:
    """The T2D1 layout at deployment fraction ``s`` and the thesis node order (thesis index -> layout index)."""
    if s == 0.0:  # exact end points: D-bar half-span and middle radius (m)
        h, r = 0.125, 1.0
    elif s == 1.0:
        h, r = 0.875, 0.5
    else:
        ang = _ARM_STOWED_ANGLE + s * (_ARM_DEPLOYED_ANGLE - _ARM_STOWED_ANGLE)
        h, r = ARM_DBAR_LENGTH * math.cos(ang), ARM_DBAR_LENGTH * math.sin(ang)
    lay = _tkd1_layout(2, 3, h, r, [ARM_RADIAL_LENGTH, ARM_RADIAL_LENGTH], ARM_TIP_PHASE_DEG)
    a, mid, tip = lay.axial, lay.middles, lay.tips
    # n1 | n2-4 | n5 | n6-8 | n9-11 | n12 | n13-15 | n16-18 | n19 | n20-22 | n23 | n24-26  (Sec. 4.3 labels)
    order = ([a[0]] + mid[0] + [a[1]] + tip[1] + mid[1] + [a[2]] + tip[2] + mid[2] + [a[3]] + mid[3] + [a[4]]
             + tip[3])
    return lay, order


def _arm_base() -> np.ndarray:
    """(3, 3) base nodes n27-n29: x = 0, radius 1, at the radial-tip angles (150, 270, 30 deg)."""
    return _ring(0.0, ARM_RADIAL_LENGTH, [a + ARM_TIP_PHASE_DEG for a in (90.0, 210.0, 330.0)])


def t2d1_arm_geometry(s: float) -> np.ndarray:
    """(3, 29) node positions of the T2D1 arm at deployment fraction ``s`` in [0, 1], m (thesis numbering).

    ``s = 0`` is stowed (D-bar middle radius 1, end effector n23 at x = 1), ``s = 1`` deployed (radius 0.5,
    x = 7). The D-bar bar angle is interpolated linearly between the two, so every bar keeps its length exactly
    (D-bar bars ``ARM_DBAR_LENGTH``, radial bars 1 m, base bars fixed); the base n27-n29 and n1 stay put.
    """
    s = float(s)
    if not (math.isfinite(s) and 0.0 <= s <= 1.0):
        raise StructureError(f"s: deployment fraction must be in [0, 1], got {s}")
    lay, order = _arm_layout(s)
    return np.hstack([lay.N[:, order], _arm_base()])


def _arm_members() -> tuple[list[tuple[int, int]], list[tuple[int, int]]]:
    """Bars and strings of the arm in thesis numbering (0-based): the T2D1 members, then the base's."""
    lay, order = _arm_layout(0.0)
    new = {old: i for i, old in enumerate(order)}
    bars = [(new[a], new[b]) for a, b in lay.bars] + [(26, 27), (27, 28), (28, 26)]  # base triangle (both pinned)
    tips_n5 = [5, 6, 7]  # n6-n8
    strings = [(new[a], new[b]) for a, b in lay.strings] + [(26 + i, tips_n5[i]) for i in range(3)]
    return bars, strings


# ----------------------------------------------------------------------------------- deployment basis
@dataclasses.dataclass(frozen=True)
class DeploymentBasis:
    """The T_kD_1 / T2D1 node matrix as an explicit function of the D-bar half-span and middle radius.

    ``N(h, r) = C + h H + r R`` (each (3, n), m), with ``h = ell_D cos(theta)`` the D-bar half-span and
    ``r = ell_D sin(theta)`` the radius of the D-bar middle nodes, ``theta`` the D-bar angle from the x axis.
    ``H`` holds every node's x in units of h (node 0 at x = 0; axial node j at 2 j h, middles at (2 j + 1) h,
    radial tips at their centre's x), ``R`` the middle nodes' unit ring directions and ``C`` the fixed parts
    (radial tip offsets, the arm's base). Every bar keeps its length for any ``theta``.

    Attributes: ``ell_D`` D-bar bar length, m; ``dbars`` number of D-bars (2^k); ``end_node`` the last axial node
    (the arm's end effector n23 = 22), x = dbars * 2 h; ``middles`` per D-bar its middle node indices;
    ``theta`` the D-bar angle of the structure the basis was made from, rad.
    """

    C: np.ndarray
    H: np.ndarray
    R: np.ndarray
    ell_D: float
    dbars: int
    end_node: int
    middles: tuple[tuple[int, ...], ...]
    theta: float


def deployment_basis(structure: Structure) -> DeploymentBasis:
    """The :class:`DeploymentBasis` of a structure built by the ``tkd1`` or ``t2d1-arm`` preset.

    Reads ``structure.meta["preset"]`` and ``meta["params"]`` (tkd1: ``k``, ``dim``, ``alpha_D``, ``ell_D``,
    ``tip_phase_deg`` and the radial lengths ``meta["radial_m"]``). Raises :class:`StructureError` for other
    structures or when ``structure.N`` is not the preset's geometry (e.g. after ``with_nodes``).
    """
    meta = structure.meta or {}
    preset, p = meta.get("preset"), meta.get("params") or {}
    if preset == "t2d1-arm":
        k, dim, phase, ell = 2, 3, ARM_TIP_PHASE_DEG, ARM_DBAR_LENGTH
        radii = [ARM_RADIAL_LENGTH, ARM_RADIAL_LENGTH]
        theta = _ARM_DEPLOYED_ANGLE if p.get("deployed") else _ARM_STOWED_ANGLE
    elif preset == "tkd1":
        try:
            k, dim, ell = int(p["k"]), int(p["dim"]), float(p["ell_D"])
            theta = math.radians(float(p["alpha_D"]))
            phase = float(p.get("tip_phase_deg", 0.0) or 0.0)
            radii = [float(x) for x in meta["radial_m"]]
        except (KeyError, TypeError, ValueError) as exc:
            raise StructureError(f"structure.meta: tkd1 parameters incomplete ({exc})") from None
    else:
        raise StructureError(f"structure.meta.preset: a deployment model needs a 'tkd1' or 't2d1-arm' "
                             f"structure, got {preset!r}")
    zeros = [0.0] * k
    lay_h = _tkd1_layout(k, dim, 1.0, 0.0, zeros, phase)
    lay_r = _tkd1_layout(k, dim, 0.0, 1.0, zeros, phase)
    lay_c = _tkd1_layout(k, dim, 0.0, 0.0, radii, phase)
    H, R, C = lay_h.N + 0.0, lay_r.N + 0.0, lay_c.N + 0.0
    end, middles = lay_h.axial[-1], [tuple(m) for m in lay_h.middles]
    if preset == "t2d1-arm":
        _, order = _arm_layout(0.0)
        new = {old: i for i, old in enumerate(order)}
        base = _arm_base()
        H = np.hstack([H[:, order], np.zeros_like(base)])
        R = np.hstack([R[:, order], np.zeros_like(base)])
        C = np.hstack([C[:, order], base])
        end, middles = new[end], [tuple(new[q] for q in m) for m in middles]
    for a in (C, H, R):
        a.setflags(write=False)
    basis = DeploymentBasis(C=C, H=H, R=R, ell_D=ell, dbars=2 ** k, end_node=end, middles=tuple(middles),
                            theta=theta)
    N0 = C + ell * math.cos(theta) * H + ell * math.sin(theta) * R
    if N0.shape != structure.N.shape or not np.allclose(N0, structure.N, rtol=0.0, atol=1e-9):
        raise StructureError(f"structure.nodes: not the {preset} preset's geometry (moved nodes?), so no "
                             f"deployment model applies")
    return basis


# ============================================================================================== builders
def _tbar(p: dict) -> Structure:
    kw = _member_kwargs(p)
    if p["dim"] == 2:  # Sec. 2.8
        N = _THESIS_SQUARE if p["numbering"] == "thesis" else _rotate_180(_THESIS_SQUARE)
        bars, strings = [(0, 2), (1, 3)], [(0, 1), (1, 2), (2, 3), (3, 0)]  # Cb, Cs rows of Sec. 2.8
        lengths = np.linalg.norm(N[:, [b for _, b in strings]] - N[:, [a for a, _ in strings]], axis=0)
        return Structure.build(N, bars, strings, rest_length=p["rest_ratio"] * lengths, **kw,
                               name="T-bar (Sec. 2.8)")
    # Sec. 4.2, Fig. 4.3(a): n1 axial tip (-L/2), n2 centre (Class-5 joint), n3-n5 radial tips, n6 axial tip
    L, r = p["length"], p["radius"]
    N = np.hstack([[[-L / 2], [0], [0]], np.zeros((3, 1)), _ring(0.0, r, [90.0, 210.0, 330.0]), [[L / 2], [0], [0]]])
    bars = [(1, 0), (1, 5), (1, 2), (1, 3), (1, 4)]
    strings = [(2, 3), (3, 4), (4, 2)] + [(0, q) for q in (2, 3, 4)] + [(q, 5) for q in (2, 3, 4)]
    s = Structure.build(N, bars, strings, **kw, name="3D T-bar (Sec. 4.2)")
    return _with_prestress(s, p["gamma_min"])


def _dbar(p: dict) -> Structure:
    kw = _member_kwargs(p)
    if p["dim"] == 2:  # Sec. 2.9
        N = _THESIS_SQUARE
        bars, strings = [(3, 0), (0, 1), (1, 2), (2, 3)], [(1, 3), (0, 2)]  # Cb, Cs rows of Sec. 2.9
        name = "D-bar (Sec. 2.9)"
    else:  # Sec. 4.2, Fig. 4.3(b): n1 end (-L/2), n2-n4 middle nodes, n5 end (+L/2)
        L, r = p["length"], p["radius"]
        N = np.hstack([[[-L / 2], [0], [0]], _ring(0.0, r, [90.0, 210.0, 330.0]), [[L / 2], [0], [0]]])
        bars = [(0, 1), (0, 2), (0, 3), (1, 4), (2, 4), (3, 4)]
        strings = [(1, 2), (2, 3), (3, 1), (0, 4)]
        name = "3D D-bar (Sec. 4.2)"
    pinned = list(p["pinned"])
    if p["anchors"]:  # extra pinned nodes for the extra strings (Sec. 3.8, Fig. 3.4)
        A = np.array(p["anchors"], dtype=float).T
        if p["dim"] == 2 and np.any(A[2] != 0.0):
            raise _param_error("dbar", "anchors", "must lie in the z = 0 plane for dim=2")
        pinned += list(range(N.shape[1], N.shape[1] + A.shape[1]))
        N = np.hstack([N, A])
    n = N.shape[1]
    for i, q in enumerate(p["pinned"]):
        if q >= n:
            raise _param_error("dbar", "pinned", out_of_range(int(q), n))
    base = len(strings)
    for i, (a, b) in enumerate(p["extra_strings"]):
        if a >= n or b >= n or a == b:
            raise _param_error("dbar", "extra_strings", f"pair {i} ({a}, {b}) must join two node indices in 0..{n - 1} "
                                   f"(n1..n{n})")
        if {a, b} in [set(x) for x in bars + strings]:
            raise _param_error("dbar", "extra_strings", f"pair {i} ({a}, {b}) duplicates an existing member")
        strings.append((a, b))
    lengths = np.linalg.norm(N[:, [b for _, b in strings]] - N[:, [a for a, _ in strings]], axis=0)
    if p["dim"] == 2:
        rho = lengths.copy()  # extra strings start tension-free ...
        rho[:base] *= p["rest_ratio"]  # ... the thesis's two are at 50 % (rho = 1)
        return Structure.build(N, bars, strings, rest_length=rho, pinned=pinned, **kw, name=name)
    s = Structure.build(N, bars, strings, pinned=pinned, **kw, name=name)
    return _with_prestress(s, p["gamma_min"])


def _double_pendulum(p: dict) -> Structure:
    """Sec. 2.7: two bars hanging from the pinned node n1; no strings (see the preset doc)."""
    t, l = math.radians(p["theta0_deg"]), p["length"]
    d = np.array([l * math.sin(t), -l * math.cos(t), 0.0])
    N = np.column_stack([np.zeros(3), d, 2 * d])
    return Structure.build(N, [(0, 1), (1, 2)], [], bar_mass=p["mass"], bar_radius=p["bar_radius"], pinned=[0],
                           name="double pendulum (Sec. 2.7)")


def _angles(p: dict, key: str, k: int, preset: str) -> list[float]:
    v = p[key]
    if v is None:
        return []
    if len(v) == 1:
        return v * k
    if len(v) != k:
        raise _param_error(preset, key, f"needs 1 or k = {k} values, got {len(v)}")
    return list(v)


def _tkd1(p: dict) -> Structure:
    k, dim = p["k"], p["dim"]
    aD, lD = math.radians(p["alpha_D"]), p["ell_D"]
    h_D, r_D = lD * math.cos(aD), lD * math.sin(aD)
    L = 2 ** k * 2 * h_D  # derived span (Sec. 4.1): 2^k D-bars of span 2 ell_D cos(alpha_D)
    p["alpha_T"] = _angles(p, "alpha_T", k, "tkd1")
    radial = _angles(p, "radial_length", k, "tkd1")
    p["radial_length"] = radial or None
    radii = radial or [(L / 2 ** s) * math.tan(math.radians(p["alpha_T"][s - 1])) for s in range(1, k + 1)]
    lay = _tkd1_layout(k, dim, h_D, r_D, radii, p.get("tip_phase_deg", 0.0))
    s = Structure.build(lay.N, lay.bars, lay.strings, **_member_kwargs(p), name=f"T{k}D1 ({dim}D, Sec. 4.1)",
                        meta={"span_m": L, "radial_m": radii})
    return _with_prestress(s, p["gamma_min"])


def _arm(p: dict) -> Structure:
    s = 1.0 if p["deployed"] else 0.0
    bars, strings = _arm_members()
    st = Structure.build(t2d1_arm_geometry(s), bars, strings, pinned=ARM_PINNED, **_member_kwargs(p),
                         name=f"T2D1 robotic arm, {'deployed' if s else 'stowed'} (Sec. 4.3)")
    return _with_prestress(st, p["gamma_min"])


def _triplex(p: dict) -> Structure:
    """Fig. 5.1's cylindrical triplex standing on the table (z = 0, axis +z), bottom n1-n3 pinned.

    The twist comes out of form-finding (:func:`structures.formfind.form_find_twist`: the equilibrium matrix of
    Eq. 3.2 loses rank), the height from the bar length (:func:`structures.formfind.prism_height`), then the
    prestress program gives gamma >= gamma_min and the rest lengths (Eq. A.2).
    """
    L, r = p["bar_length"], p["radius"]
    twist = formfind.form_find_twist(3, height=L, r_bottom=r)  # the twist does not depend on the height
    h = formfind.prism_height(L, twist, r)
    g = formfind.prism(3, twist, height=h, r_bottom=r)
    s = Structure.build(g.N, g.bars, g.strings, pinned=TRIPLEX_PINNED, **_member_kwargs(p),
                        name="cylindrical triplex (Fig. 5.1)",
                        meta={"twist_deg": math.degrees(twist), "height_m": h, "radius_m": r})
    return _with_prestress(s, p["gamma_min"])


#: the triplex's bottom nodes n1-n3, pinned: it stands on the table under the camera (Fig. 5.2)
TRIPLEX_PINNED = (0, 1, 2)


def _lab_members() -> tuple[Param, ...]:
    """The member params with a lab model's defaults: 50 g bars of 4 mm radius (an aluminium tube with its
    end caps and markers), strings as the other presets."""
    lab = {"bar_mass": 0.05, "bar_radius": 0.004}
    return tuple(dataclasses.replace(q, default=lab.get(q.name, q.default)) for q in _members())


_DIM = Param("dim", "choice", 2, "", "2 (z = 0 plane, Ch. 2-3) or 3 (Sec. 4.2)", choices=(2, 3))

PRESETS: dict[str, Preset] = {
    p.name: p
    for p in (
        Preset("tbar", "T-bar: 2D of Sec. 2.8 (rho = sqrt(2)/2) or the prestressed 3D Class-5 T-bar of Sec. 4.2",
               (_DIM,
                Param("numbering", "choice", "thesis", "", "'thesis' (n1 = (-1,0)) or 'rotated' by 180 deg "
                      "(n1 = (1,0)), as the Sec. 3.7 case study reads", choices=("thesis", "rotated"), dims=(2,)),
                Param("rest_ratio", "float", 0.5, "", "rest length / string length (the thesis's 50 %)",
                      lo=0.0, hi=1.0, open_lo=True, dims=(2,)),
                Param("length", "float", 2.0, "m", "axial length (tip to tip)", lo=0.0, open_lo=True, dims=(3,)),
                Param("radius", "float", 1.0, "m", "radial bar length", lo=0.0, open_lo=True, dims=(3,)),
                _gamma_min((3,))) + _members(), _tbar),
        Preset("dbar", "D-bar: 2D Class-2 diamond of Sec. 2.9 (rho = 1) or the prestressed 3D D-bar of Sec. 4.2",
               (_DIM,
                Param("pinned", "ints", [], "", "nodes to pin (Sec. 3.8 pins n1: pinned=0)"),
                Param("anchors", "points", [], "m", "extra pinned nodes (numbered after the D-bar's), e.g. "
                      "anchors for extra strings"),
                Param("extra_strings", "pairs", [], "", "strings to add (node pairs, 0-based, may use anchors), "
                      "built tension-free (Sec. 3.8's two extra strings at n2 and n4)"),
                Param("rest_ratio", "float", 0.5, "", "rest length / length of the thesis's two strings",
                      lo=0.0, hi=1.0, open_lo=True, dims=(2,)),
                Param("length", "float", 2.0, "m", "end-to-end span", lo=0.0, open_lo=True, dims=(3,)),
                Param("radius", "float", 1.0, "m", "radius of the three middle nodes", lo=0.0, open_lo=True,
                      dims=(3,)),
                _gamma_min((3,))) + _members(), _dbar),
        Preset("double-pendulum", "Double pendulum of Sec. 2.7: two 1 kg, 1 m bars from pinned n1, no strings "
               "(the thesis's massless strings were a software artefact)",
               (Param("theta0_deg", "float", 45.0, "deg", "initial angle of both bars from the downward vertical"),
                Param("length", "float", 1.0, "m", "bar length", lo=0.0, open_lo=True),
                Param("mass", "float", 1.0, "kg", "bar mass", lo=0.0, open_lo=True),
                Param("bar_radius", "float", 0.0, "m", "bar radius (0 = thin rod, I = m l^2/12)", lo=0.0)),
               _double_pendulum),
        Preset("tkd1", "Self-similar T_kD_1 (Sec. 4.1, Fig. 4.2): k T-bar stages, last axial members D-bars; "
               "prestressed",
               (Param("k", "int", 2, "", "T-bar complexity q_T (stages); the force densities double per "
                      f"stage, so dim=2 with the default stiffness builds k <= {TKD1_K_MAX_2D} (k = 6 needs "
                      "stiffness > 127 N/m)", lo=1, hi=TKD1_K_MAX, step=1),
                _DIM,
                Param("alpha_T", "floats", [45.0], "deg", "T-bar angle per stage (k values, or one for all): "
                      "radial length = half-span * tan(alpha_T)", lo=0.0, hi=90.0, open_lo=True, open_hi=True,
                      step=1.0),
                Param("radial_length", "floats", None, "m", "radial bar length per stage (k values or one); "
                      "overrides alpha_T", lo=0.0, open_lo=True, optional=True),
                Param("alpha_D", "float", 30.0, "deg", "D-bar angle from the x axis", lo=0.0, hi=90.0,
                      open_lo=True, open_hi=True, step=1.0),
                Param("ell_D", "float", 1.0, "m", "D-bar bar length (span L = 2^k * 2 ell_D cos alpha_D)",
                      lo=0.0, open_lo=True, step=0.05),
                Param("tip_phase_deg", "float", 60.0, "deg", "angle of the radial tips from the D-bar middle "
                      "nodes (at 90, 210, 330 deg)", dims=(3,)),
                _gamma_min()) + _members(), _tkd1),
        Preset("t2d1-arm", "T2D1 robotic arm of Sec. 4.3 (29 nodes, 4 pinned, 36 bars, 46 strings), stowed or "
               "deployed; prestressed",
               (Param("deployed", "bool", False, "", "false: stowed (end effector x = 1); true: deployed (x = 7)"),
                _gamma_min()) + _members(), _arm),
        Preset("triplex", "Cylindrical triplex of Fig. 5.1 (6 nodes, bottom n1-n3 pinned, 3 bars, 9 strings): "
               "twist form-found (150 deg), sized as the lab model under the camera; prestressed",
               (Param("bar_length", "float", 0.3, "m", "bar length (0.3: a desk model 0.2 m across and 0.23 m "
                      "tall, under a third of the default 1280x720 camera's view height from 1 m up)", lo=0.0,
                      open_lo=True, step=0.01),
                Param("radius", "float", 0.1, "m", "radius of the bottom and top triangles; the height "
                      "follows from the bar length", lo=0.0, open_lo=True, step=0.005),
                _gamma_min()) + _lab_members(), _triplex),
    )
}


def build(name: str, params: dict | None = None) -> Structure:
    """The preset ``name`` with ``params`` (values may be strings, e.g. from ``--set k=2``).

    Raises :class:`StructureError` for an unknown preset or param, or a bad value (the message names the param).
    The result's ``meta`` holds ``{"preset": name, "params": resolved params}`` (plus preset extras).
    """
    preset = PRESETS.get(name)
    if preset is None:
        raise StructureError(f"preset: unknown preset {name!r} (known: {', '.join(PRESETS)})")
    resolved = _resolve(preset, params)
    work = dict(resolved)
    try:
        s = preset.builder(work)
    except StructureError as exc:
        msg = str(exc)
        raise StructureError(msg if msg.startswith(f"preset {name}") else f"preset {name}: {msg}") from None
    meta = {"preset": name, "params": work, **{k: v for k, v in s.meta.items() if k not in ("preset", "params")}}
    return s.replace(meta=meta)


def describe() -> list[dict]:
    """One entry per preset: ``{"name", "doc", "params": [{"name", "type", "default", "unit", "doc", ...}]}``."""
    return [{"name": p.name, "doc": p.doc, "params": [q.describe() for q in p.params]} for p in PRESETS.values()]
