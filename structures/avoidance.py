"""Collision-avoiding shape control (thesis Sec. 5.2.2): members kept apart by a second-order barrier on
their clearance, added to the controller's per-step program (Eq. 3.28) beside the tension bounds.

For a pair of members (capsules, see ``structures.collisions``) let h = d - d_min, d their clearance. The
accelerations are affine in the force densities, N'' = a0 + sum_j gamma_j A_j (the exact map of
``structures.control``), so h'' is affine in gamma too, and the barrier condition

    h'' + 2 a h' + a^2 h >= 0                                   (a > 0: the rate, 1/s)

is one linear inequality G gamma >= g per pair. With psi = h' + a h it reads psi' + a psi >= 0: a pair
that starts with h >= 0 and psi >= 0 keeps both (continuous time), so it never comes closer than d_min.
Rows go to the pairs closer than d_min + margin, or heading there fast enough that h + h'/a < margin
(:func:`close_members`), so the program grows only near contact. Held with a small back-off
(:data:`BACKOFF`): gamma is held over each step, which the continuous condition does not see.

The derivatives are exact, closest points moving included. With w = P(s) - Q(t) the vector between the
members' points at parameters z = (s, t), D = |w|, n = w / D, f(z, tau) = |w|, and d = f(z*(tau), tau) at
the minimiser z*: where z* is interior in a coordinate it is stationary there, where it is clamped (an
end) it stays clamped, so over the free coordinates F (envelope theorem, implicit differentiation)

    d'  = f_tau = n . w'
    d'' = f_tautau - f_tauF^T (f_FF)^-1 f_Ftau,   f_tautau = n . w'' + (|w'|^2 - (n . w')^2) / D

with w' = P'(s) - Q'(t), w'' likewise (affine in gamma), f_ss = (|u|^2 - (n.u)^2)/D, f_tt = (|v|^2 -
(n.v)^2)/D, f_st = (-(u.v) + (n.u)(n.v))/D for u = dP/ds, v = dQ/dt, and f_stau = n.u' + (u.w' - (n.u)(n.w'))/D,
f_ttau = -n.v' - (v.w' - (n.v)(n.w'))/D. The correction term uses velocities only, so it is a constant of
the step. The ground (the plane z = z0) gives one row per member end within the margin, h'' = z''.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, Callable

import numpy as np

from . import kernels
from .collisions import GROUND, ClearanceSettings, MemberPairs, _measure
from .model import StructureError

__all__ = ["Avoidance", "Barrier", "barrier", "Near", "near", "close_members", "AVOIDANCE_DEFAULTS"]

#: defaults of a scenario's control.avoidance section
AVOIDANCE_DEFAULTS = {"d_min": 0.01, "margin": 0.05, "rate": 20.0}
#: a free closest-point coordinate is one strictly inside (0, 1) by more than this
_INTERIOR = 1e-9
#: the barrier holds h >= BACKOFF * margin, not h >= 0: it is exact in continuous time, but gamma is held
#: over each step (zero-order hold), and a binding row then lets h settle at about -(error of h'' over a
#: step) / a^2 instead of 0 — measured on the thickened T2D1 deployment at dt 0.01 s, a = 20/s: -1.8e-5 m.
#: 2 % of the margin (1 mm for the default 5 cm) keeps the sampled clearance at or above d_min.
BACKOFF = 0.02
#: pairs whose centre lines come closer than this fraction of the structure's size have no direction to
#: push along (they cross): they are recorded, not constrained
_TOUCH_RTOL = 1e-12


def _positive(value: Any, field: str, allow_zero: bool = False) -> float:
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise StructureError(f"{field}: {value!r} is not a number") from None
    if not math.isfinite(x) or x < 0 or (x == 0 and not allow_zero):
        raise StructureError(f"{field}: {x!r} must be a finite number {'>= 0' if allow_zero else '> 0'}")
    return x


@dataclasses.dataclass(frozen=True)
class Avoidance:
    """What the controller keeps: a scenario's ``control.avoidance`` section.

    Attributes:
        d_min: the least clearance allowed between members (and to the ground), m.
        margin: pairs closer than d_min + margin get a barrier row, m.
        rate: the barrier's rate a, 1/s (h'' + 2 a h' + a^2 h >= 0: larger lets pairs approach faster).
        clearance: the members' capsules and the ground (the scenario's ``clearance`` section).
    """

    d_min: float = AVOIDANCE_DEFAULTS["d_min"]
    margin: float = AVOIDANCE_DEFAULTS["margin"]
    rate: float = AVOIDANCE_DEFAULTS["rate"]
    clearance: ClearanceSettings = ClearanceSettings()

    def __post_init__(self) -> None:
        object.__setattr__(self, "d_min", _positive(self.d_min, "control.avoidance.d_min", allow_zero=True))
        object.__setattr__(self, "margin", _positive(self.margin, "control.avoidance.margin"))
        object.__setattr__(self, "rate", _positive(self.rate, "control.avoidance.rate"))
        if not isinstance(self.clearance, ClearanceSettings):
            raise StructureError("control.avoidance.clearance: expected ClearanceSettings")

    @property
    def backoff(self) -> float:
        """m: how far above d_min the barrier keeps the clearance (:data:`BACKOFF` of the margin)."""
        return BACKOFF * self.margin

    def to_dict(self) -> dict[str, float]:
        """The section as a scenario writes it (the clearance settings are the scenario's own section)."""
        return {"d_min": self.d_min, "margin": self.margin, "rate": self.rate}


@dataclasses.dataclass(frozen=True)
class Barrier:
    """The barrier rows of one step: G gamma >= g, one row per pair (or member end over the ground) closer
    than d_min + margin.

    Attributes:
        pairs: (k, 2) int64 the members of each row, bars first then strings (second = GROUND: the ground).
        h: (k,) clearance - d_min, m.  hd: (k,) its rate h', m/s.
        G: (k, alpha) per N/m, and g: (k,) m/s^2: the rows (h'' + 2 a h' + a^2 h >= 0 written G gamma >= g).
        ground_node: (k,) int64 the member end a ground row keeps up (-1 for a pair of members).
        skipped: (s, 2) int64 pairs within the margin that get no row: crossing centre lines (no direction to
            push along) or members the strings cannot move (pinned ends).
    """

    pairs: np.ndarray
    h: np.ndarray
    hd: np.ndarray
    G: np.ndarray
    g: np.ndarray
    ground_node: np.ndarray
    skipped: np.ndarray

    @property
    def rows(self) -> int:
        return len(self.g)

    def slack(self, gamma: np.ndarray) -> np.ndarray:
        """(k,) G gamma - g at force densities gamma: >= 0 where the barrier holds, m/s^2."""
        return self.G @ gamma - self.g


def _ends4(model: MemberPairs, pairs: np.ndarray) -> np.ndarray:
    """(k, 4) the end nodes a0, a1, b0, b1 of member pairs (k, 2)."""
    e = model.ends
    return np.stack([e[pairs[:, 0], 0], e[pairs[:, 0], 1], e[pairs[:, 1], 0], e[pairs[:, 1], 1]], axis=1)


def _motion(model: MemberPairs, N: np.ndarray, Nd: np.ndarray, pairs: np.ndarray, st: np.ndarray) -> np.ndarray:
    """(k, 6) per pair: centre-line distance D, normal n (3), d' and the acceleration-free part c of d''
    (compiled: ``kernels.pair_motion``; the formulas of the module doc)."""
    out = np.empty((len(pairs), 6))
    kernels.pair_motion(np.ascontiguousarray(N, dtype=np.float64), np.ascontiguousarray(Nd, dtype=np.float64),
                        model.ends, np.ascontiguousarray(pairs, dtype=np.int64),
                        np.ascontiguousarray(st, dtype=np.float64), out)
    return out


def close_members(model: MemberPairs, av: Avoidance, N: np.ndarray,
                  Nd: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The member pairs that need a barrier row at (N, N') (3, n): closer than d_min + margin, or heading
    there fast enough that h + h'/a < margin (a pair that entered the margin at h' < -a margin would
    already be past what the barrier can stop: h' + a h < 0 at its first row). Returns pairs (k, 2), their
    closest-point parameters (k, 2) and motion (k, 6) (:func:`_motion`) (the design's exempt crossings
    left out)."""
    # each member's capsule swept by its ends' speed over 1/a s: a pair can have h + h'/a < margin only if
    # these swept capsules are closer than d_min + margin (h' >= -(v_i + v_j)), so one sweep finds them all
    speed = np.sqrt((Nd * Nd).sum(axis=0))[model.ends].max(axis=1)
    swept = dataclasses.replace(model, radius=np.ascontiguousarray(model.radius + speed / av.rate))
    _, _, hp, hv = _measure(np.ascontiguousarray(N, dtype=np.float64), swept, av.d_min + av.margin)
    st = np.ascontiguousarray(hv[:, :2])
    motion = _motion(model, N, Nd, hp, st)
    h = motion[:, 0] - model.radius[hp[:, 0]] - model.radius[hp[:, 1]] - av.d_min
    keep = (h < av.margin) | (h + motion[:, 4] / av.rate < av.margin)
    return hp[keep], st[keep], motion[keep]


@dataclasses.dataclass(frozen=True)
class Near:
    """What needs barrier rows at one state (:func:`near`): member pairs (k, 2), their closest-point
    parameters (k, 2) and motion (k, 6) (:func:`_motion`); member end nodes over the ground (g,) and their
    radii (g,), m; and ``nodes``, every node these involve, sorted (the nodes whose accelerations the rows
    need)."""

    pairs: np.ndarray
    st: np.ndarray
    motion: np.ndarray
    ground_nodes: np.ndarray
    ground_r: np.ndarray
    nodes: np.ndarray


def near(model: MemberPairs, av: Avoidance, N: np.ndarray, Nd: np.ndarray) -> Near:
    """The pairs and ground ends that need a barrier row at (N, N') (:func:`close_members`)."""
    pairs, st, motion = close_members(model, av, N, Nd)
    ground_nodes, ground_r = _ground_ends(model, av, N, Nd)
    nodes = np.unique(np.concatenate([model.ends[pairs].reshape(-1), ground_nodes])).astype(np.int64)
    return Near(pairs, st, motion, ground_nodes, ground_r, nodes)


def barrier(model: MemberPairs, av: Avoidance, N: np.ndarray, Nd: np.ndarray,
            accelerations: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]],
            close: Near | None = None) -> Barrier:
    """The barrier rows at the state (N, N') (3, n) m, m/s.

    ``accelerations(nodes)`` returns (a0 (3, h), A (alpha, 3, h)) with N''[:, nodes] = a0 + sum_j gamma_j
    A[j] (the controller's exact affine map); it is called once, on ``close.nodes``. ``close``: what
    :func:`near` found at this state (found here when None)."""
    close = near(model, av, N, Nd) if close is None else close
    pairs, st, ground_nodes, ground_r, nodes = close.pairs, close.st, close.ground_nodes, close.ground_r, close.nodes
    empty = np.zeros((0, 2), np.int64)
    if not len(nodes):
        return Barrier(empty, np.zeros(0), np.zeros(0), np.zeros((0, 0)), np.zeros(0), np.zeros(0, np.int64),
                       empty)
    a0, A = accelerations(nodes)
    a, alpha = av.rate, A.shape[0]
    G_pairs, g_pairs, skipped = np.zeros((0, alpha)), np.zeros(0), np.zeros((0, 2), np.int64)
    h_pairs = hd_pairs = np.zeros(0)
    if len(pairs):
        i, j = pairs[:, 0], pairs[:, 1]
        s, t = st[:, 0], st[:, 1]
        D, n, nw, c = close.motion[:, 0], close.motion[:, 1:4].T, close.motion[:, 4], close.motion[:, 5]
        ok = D > _TOUCH_RTOL * max(float(np.ptp(N, axis=1).max(initial=0.0)), 1e-300)
        skipped = pairs[~ok]
        h = D - model.radius[i] - model.radius[j] - av.d_min
        # h'' = n . w'' + c with w'' = (1 - s) N''_a0 + s N''_a1 - (1 - t) N''_b0 - t N''_b1: the row's weights
        # on the nodes' accelerations, C (k, h, 3), then G = C . A and n . w''(0) = C . a0
        weights = np.stack([1.0 - s, s, t - 1.0, -t], axis=1)  # (k, 4)
        C = np.zeros((len(pairs), len(nodes), 3))
        cols, k = np.searchsorted(nodes, _ends4(model, pairs)), np.arange(len(pairs))
        for q in range(4):  # one end at a time: within it every pair k is its own row of C, so += is exact
            C[k, cols[:, q]] += weights[:, q, None] * n.T
        Ck = C.reshape(len(pairs), -1)
        G = Ck @ A.transpose(0, 2, 1).reshape(alpha, -1).T  # sum over nodes and axes of C A
        g0 = Ck @ a0.T.reshape(-1)
        rhs = -(g0 + c + 2.0 * a * nw + a * a * (h - av.backoff))  # h'' + 2a h' + a^2 (h - backoff) >= 0
        G_pairs, g_pairs, h_pairs, hd_pairs, pairs = G[ok], rhs[ok], h[ok], nw[ok], pairs[ok]
    # the ground: an end's height over the plane z0, h'' = z''
    cols = np.searchsorted(nodes, ground_nodes)
    h_ground = N[2, ground_nodes] - ground_r - (av.clearance.ground or 0.0) - av.d_min
    g_ground = -(a0[2, cols] + 2.0 * a * Nd[2, ground_nodes] + a * a * (h_ground - av.backoff))
    ground_pairs = np.stack([[_member_at(model, int(k)) for k in ground_nodes],
                             np.full(len(ground_nodes), GROUND)], axis=1).astype(np.int64).reshape(-1, 2)
    G = np.concatenate([G_pairs, A[:, 2, cols].T])
    g = np.concatenate([g_pairs, g_ground])
    pr = np.concatenate([pairs.reshape(-1, 2), ground_pairs])
    node = np.concatenate([np.full(len(g_pairs), -1, np.int64), ground_nodes.astype(np.int64)])
    h_all = np.concatenate([h_pairs, h_ground])
    hd_all = np.concatenate([hd_pairs, Nd[2, ground_nodes]])
    movable = np.abs(G).max(axis=1, initial=0.0) > 0.0  # a row of zeros: nothing the strings can do
    return Barrier(pr[movable], h_all[movable], hd_all[movable], G[movable], g[movable], node[movable],
                   np.concatenate([skipped.reshape(-1, 2), pr[~movable]]))


def _ground_ends(model: MemberPairs, av: Avoidance, N: np.ndarray, Nd: np.ndarray) -> tuple[np.ndarray,
                                                                                            np.ndarray]:
    """The member end nodes that need a ground row (as :func:`close_members`: h < margin or h + h'/a <
    margin, h their height over the plane less the largest radius of the members there, less d_min), one
    per node, and those radii, m. None without a ground."""
    z0 = av.clearance.ground
    if z0 is None or not model.count:
        return np.zeros(0, np.int64), np.zeros(0)
    nodes = model.ends.reshape(-1)
    r = np.zeros(model.n_nodes)
    np.maximum.at(r, nodes, np.repeat(model.radius, 2))
    used = np.unique(nodes)
    h = N[2, used] - r[used] - z0 - av.d_min
    near = used[(h < av.margin) | (h + Nd[2, used] / av.rate < av.margin)]
    return near.astype(np.int64), r[near]


def _member_at(model: MemberPairs, node: int) -> int:
    """The first member (bars first) with an end at ``node``: the one a ground row is named after."""
    return int(np.flatnonzero((model.ends == node).any(axis=1))[0])
