"""Form-finding of the cylindrical tensegrity prism (the triplex of Fig. 5.1 is the prism of p = 3 bars).

The prism of ``p`` bars, as built here (0-based indices; a person reads n1.., b1.., s1..):

- nodes ``0 .. p-1`` the bottom polygon, ``i`` at angle ``2 pi i / p`` on a circle of radius ``r_bottom`` in the
  plane ``z = 0``; nodes ``p .. 2p-1`` the top polygon, top node ``p + i`` at angle ``2 pi i / p + twist`` on
  radius ``r_top`` at ``z = height`` (the axis is +z: the prism stands on a table, the camera looks down);
- bars ``i``: bottom node ``i`` to top node ``p + i``;
- strings ``0 .. p-1`` the bottom polygon ``(i, i+1)``, ``p .. 2p-1`` the top polygon ``(p+i, p+i+1)``,
  ``2p .. 3p-1`` the verticals ``(i, p + i-1)`` (mod p): bottom node i to the top node *behind* its bar's top.

The twist convention: ``twist`` is the angle, counter-clockwise seen from above (+z), from a bar's bottom end
to its top end about the axis, i.e. the rotation of the top polygon relative to the bottom one with the bars
joining equal indices. With the verticals as above, the prism admits a self-stress with every string in
tension and every bar in compression exactly at ``twist = pi/2 + pi/p`` (150 deg for the triplex), for any
radii and height: the node's tangential and axial balance ask ``sin(twist) = sin(twist - 2 pi / p)``
(:func:`analytic_twist`; the known value of the regular prism, e.g. Tibert & Pellegrino 2003, the review of
form-finding methods; the thesis's refs. [50], [51] on the triplex). The mirror prism (verticals to
``p + i+1``) has the twist ``-(pi/2 + pi/p)``.

Form-finding here does not use that law: :func:`form_find_twist` looks for the twist at which the equilibrium
matrix ``[A_s A_b]`` of Eq. 3.2 (``statics.equilibrium_matrices``, every node free) loses rank, i.e. where its
smallest singular value vanishes (the force density method: a self-stress is a null vector of the
equilibrium matrix); the law is what the tests check the answer against.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable

import numpy as np

from . import statics
from .model import Structure, StructureError

__all__ = [
    "Prism",
    "prism",
    "prism_members",
    "analytic_twist",
    "smallest_singular_value",
    "form_find_twist",
    "self_stress",
    "prism_height",
]

#: the search grid over the twist in (0, pi): the minimum of sigma_min is bracketed on it, then refined
_GRID = 180
#: the refinement's tolerance on the twist, rad
_XATOL = 1e-13


@dataclasses.dataclass(frozen=True)
class Prism:
    """A cylindrical prism's geometry: ``N`` (3, 2p) m, ``bars`` (p, 2), ``strings`` (3p, 2) (module order)."""

    p: int
    N: np.ndarray
    bars: list[tuple[int, int]]
    strings: list[tuple[int, int]]


def _check_p(p: int) -> int:
    if isinstance(p, bool) or not isinstance(p, (int, np.integer)) or p < 3:
        raise StructureError(f"prism: the number of bars p must be a whole number >= 3, got {p!r}")
    return int(p)


def prism_members(p: int) -> tuple[list[tuple[int, int]], list[tuple[int, int]]]:
    """Bars and strings of the p-bar prism (0-based, the order of the module docstring)."""
    p = _check_p(p)
    bars = [(i, p + i) for i in range(p)]
    bottom = [(i, (i + 1) % p) for i in range(p)]
    top = [(p + i, p + (i + 1) % p) for i in range(p)]
    vertical = [(i, p + (i - 1) % p) for i in range(p)]
    return bars, bottom + top + vertical


def prism(p: int, twist: float, height: float = 1.0, r_bottom: float = 1.0, r_top: float | None = None) -> Prism:
    """The p-bar prism at ``twist`` rad, ``height`` m, radii ``r_bottom`` and ``r_top`` (default: equal) m."""
    p = _check_p(p)
    r_top = r_bottom if r_top is None else r_top
    for name, v in (("height", height), ("r_bottom", r_bottom), ("r_top", r_top)):
        if not (math.isfinite(v) and v > 0):
            raise StructureError(f"prism: {name} must be a positive length in m, got {v!r}")
    if not math.isfinite(twist):
        raise StructureError(f"prism: twist must be a finite angle in rad, got {twist!r}")
    a = 2.0 * np.pi * np.arange(p) / p
    bottom = np.vstack([r_bottom * np.cos(a), r_bottom * np.sin(a), np.zeros(p)])
    top = np.vstack([r_top * np.cos(a + twist), r_top * np.sin(a + twist), np.full(p, float(height))])
    bars, strings = prism_members(p)
    return Prism(p=p, N=np.hstack([bottom, top]), bars=bars, strings=strings)


def analytic_twist(p: int) -> float:
    """The known equilibrium twist of the regular p-bar prism, rad: ``pi/2 + pi/p`` (module convention).

    At bottom node 0, with force densities q_v (its vertical, to the top node at ``twist - 2 pi/p``) and q_b
    (its bar, to the top node at ``twist``): axial balance ``(q_v + q_b) h = 0``, tangential ``q_b sin(twist)
    + q_v sin(twist - 2 pi/p) = 0``, so ``sin(twist) = sin(twist - 2 pi/p)``; radial balance then gives the
    polygon strings ``q_v / (2 sin(pi/p))`` (Eq. 3.2 at one node; the rest follow by symmetry).
    """
    return math.pi / 2 + math.pi / _check_p(p)


def prism_height(bar_length: float, twist: float, r_bottom: float, r_top: float | None = None) -> float:
    """Height, m, at which bars of ``bar_length`` m join the polygons of radii ``r_bottom``, ``r_top`` m at
    ``twist`` rad: ``h^2 = L^2 - (r_b^2 + r_t^2 - 2 r_b r_t cos(twist))`` (the bar's horizontal projection).
    Raises :class:`StructureError` when the bar is too short to reach."""
    r_top = r_bottom if r_top is None else r_top
    span2 = r_bottom**2 + r_top**2 - 2.0 * r_bottom * r_top * math.cos(twist)
    if not (math.isfinite(bar_length) and bar_length**2 > span2):
        raise StructureError(f"prism: a bar of {bar_length:g} m cannot join the polygons (radii {r_bottom:g} and "
                             f"{r_top:g} m, twist {math.degrees(twist):g} deg): it needs more than "
                             f"{math.sqrt(span2):.4g} m")
    return math.sqrt(bar_length**2 - span2)


def _equilibrium_matrix(geometry: Prism) -> np.ndarray:
    """``[A_s A_b]`` (6p, 4p) of Eq. 3.2 with every node free (statics.equilibrium_matrices)."""
    s = Structure.build(geometry.N, geometry.bars, geometry.strings)
    A_s, A_b, _, _ = statics.equilibrium_matrices(s)
    return np.hstack([A_s, A_b])


def smallest_singular_value(p: int, twist: float, height: float = 1.0, r_bottom: float = 1.0,
                            r_top: float | None = None) -> float:
    """Smallest singular value of the equilibrium matrix (Eq. 3.2, every node free) of the prism at ``twist``
    rad, N/m per unit force density: zero where the prism admits a self-stress."""
    A = _equilibrium_matrix(prism(p, twist, height, r_bottom, r_top))
    return float(np.linalg.svd(A, compute_uv=False)[-1])


def form_find_twist(p: int, height: float = 1.0, r_bottom: float = 1.0, r_top: float | None = None) -> float:
    """The twist in (0, pi) rad at which the p-bar prism admits a self-stress (force density method).

    ``sigma_min(twist)`` of the equilibrium matrix (:func:`smallest_singular_value`) is scanned on a grid over
    (0, pi), its least value bracketed by the grid's neighbours and refined by golden-section search to
    ``_XATOL`` (sigma_min is V-shaped at a simple root, so the minimiser is located to round-off; scipy's
    bounded Brent stops at a relative 1.5e-8). Raises :class:`StructureError` when no twist makes it vanish
    (no self-stress).
    """
    def f(t: float) -> float:
        return smallest_singular_value(p, t, height, r_bottom, r_top)

    grid = np.linspace(0.0, math.pi, _GRID + 1)[1:-1]
    values = np.array([f(t) for t in grid])
    i = int(np.argmin(values))
    lo, hi = grid[max(i - 1, 0)], grid[min(i + 1, len(grid) - 1)]
    twist = _golden_min(f, lo, hi, _XATOL)
    least = f(twist)
    if least > 1e-9 * float(np.max(values)):
        raise StructureError(f"prism: no twist in (0, 180) deg gives a self-stress (least sigma_min "
                             f"{least:.3g} at {math.degrees(twist):.6g} deg)")
    return twist


def _golden_min(f: Callable[[float], float], lo: float, hi: float, tol: float) -> float:
    """Minimiser of a unimodal ``f`` on [lo, hi] by golden-section search, to ``tol`` in x."""
    g = (math.sqrt(5.0) - 1.0) / 2.0
    a, b = lo, hi
    c, d = b - g * (b - a), a + g * (b - a)
    fc, fd = f(c), f(d)
    while b - a > tol:
        if fc <= fd:
            b, d, fd = d, c, fc
            c = b - g * (b - a)
            fc = f(c)
        else:
            a, c, fc = c, d, fd
            d = a + g * (b - a)
            fd = f(d)
    return (a + b) / 2.0


def self_stress(geometry: Prism) -> tuple[np.ndarray, np.ndarray]:
    """The prism's self-stress at its geometry: ``(gamma (3p,), lambda (p,))`` N/m, the null vector of the
    equilibrium matrix (Eq. 3.2) scaled so the largest string force density is 1 and gamma's sum is positive.

    Conventions of ``structures.statics``: gamma > 0 a string in tension, lambda > 0 a bar in compression.
    Raises :class:`StructureError` when the geometry admits no self-stress (not form-found).
    """
    A = _equilibrium_matrix(geometry)
    _, sv, Vt = np.linalg.svd(A)
    if sv[-1] > 1e-9 * sv[0]:
        raise StructureError(f"prism: this geometry admits no self-stress (smallest singular value of the "
                             f"equilibrium matrix {sv[-1]:.3g} of {sv[0]:.3g}); form-find its twist first")
    x = Vt[-1]
    alpha = len(geometry.strings)
    x = x if x[:alpha].sum() > 0 else -x
    x = x / np.abs(x[:alpha]).max()
    return x[:alpha], x[alpha:]
