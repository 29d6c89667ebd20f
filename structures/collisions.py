"""Member clearance: how close the members of a structure come to each other (and to the ground), frame by
frame — the interference that Sec. 5.1 warns of (strings added for reachability running into other members)
and Sec. 5.2.2 names as the constraint that breaks physical actuation.

Members are capsules: a bar is its centre line swept by ``structure.bar_radius``, a string by a radius of
its own (``string_radius``, default 0: a line). The clearance of two members is the distance between their
centre lines minus both radii, m (negative: they overlap by that much). Only pairs that share no node are
measured: members meeting at a node touch by construction. The centre-line distance is the exact closest
distance of two segments (Ericson, *Real-Time Collision Detection*, 2005, Sec. 5.1.9), robust for parallel,
crossing, touching and zero-length segments; a sort-and-sweep broad phase on the members' boxes keeps the
cost about linear in the member count. The compiled parts are ``kernels.segment_distances`` and
``kernels.member_clearance`` (one module compiles, see ``kernels``).

Build once, measure many: :func:`member_pairs` holds what a structure fixes (the members' ends, radii and
labels); :func:`clearance` measures one shape N, :func:`run_clearance` every frame of a run (arrays ready
for trajectory.npz, figures for summary.json). Members are numbered bars first, then strings, 0-based;
what a person reads names them b1.., s1.. (and ``ground``).
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np

from . import kernels
from .model import MAX_DENSE_BYTES, Structure, StructureError

__all__ = ["GROUND", "SegmentDistance", "segment_distance", "MemberPairs", "member_pairs", "Clearance",
           "clearance", "RunClearance", "run_clearance", "member_label", "ClearanceSettings", "DESIGN_CROSSINGS"]

#: the index that stands for the ground plane in a pair (a member's clearance to z = z0)
GROUND = -1
#: least room for pairs below the threshold a first call makes (a second call makes room for all of them)
_HIT_ROOM = 64
#: what to do with pairs that already touch or cross in the design's reference shape (``structure.N``):
#: "exempt" (default) leaves them out — planar T-bars and D-bars cross members by design (the thesis's bars
#: cross at a T-bar's joint, a D-bar's strings cross each other) and are built in layers, so those pairs
#: never meet; "count" measures them like any other pair
DESIGN_CROSSINGS = ("exempt", "count")
#: a pair is a design crossing when its clearance in the reference shape is at most this fraction of the
#: structure's size (round-off of an exact crossing)
_CROSSING_RTOL = 1e-9


def _f64(a: Any, shape_tail: tuple[int, ...], field: str) -> np.ndarray:
    """``a`` as the kernels take it: float64, C-contiguous, writable (one specialisation), finite, of shape
    (k, *shape_tail); StructureError naming ``field`` otherwise."""
    try:
        out = np.array(a, dtype=np.float64, order="C", copy=True)
    except (TypeError, ValueError) as exc:
        raise StructureError(f"{field}: not an array of numbers ({exc})") from None
    if out.ndim != 1 + len(shape_tail) or out.shape[1:] != shape_tail:
        want = ", ".join(["k", *map(str, shape_tail)])
        raise StructureError(f"{field}: shape {out.shape}, expected ({want})")
    if not np.isfinite(out).all():
        raise StructureError(f"{field}: holds a non-finite value (NaN or inf)")
    return out


def _finite(value: float, field: str, minimum: float | None = None) -> float:
    """``value`` as a float, finite and at least ``minimum``; StructureError naming ``field`` otherwise."""
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise StructureError(f"{field}: {value!r} is not a number") from None
    if not math.isfinite(x) or (minimum is not None and x < minimum):
        bound = "" if minimum is None else f" >= {minimum:g}"
        raise StructureError(f"{field}: {x!r} must be a finite number{bound}")
    return x


# ---------------------------------------------------------------------------------------------- segments
@dataclasses.dataclass(frozen=True)
class SegmentDistance:
    """Closest points of k segment pairs P0P1, Q0Q1.

    Attributes:
        distance: (k,) m.  s, t: (k,) in [0, 1], the closest points' parameters on P and Q.
        p, q: (k, 3) the closest points P0 + s (P1 - P0) and Q0 + t (Q1 - Q0), m.
    """

    distance: np.ndarray
    s: np.ndarray
    t: np.ndarray
    p: np.ndarray
    q: np.ndarray


def segment_distance(P0: Any, P1: Any, Q0: Any, Q1: Any) -> SegmentDistance:
    """Exact closest distance and closest points of the segments P0P1 and Q0Q1, vectorised over k pairs
    ((k, 3) arrays, or (3,) for one pair; m). Ericson's clamped solution (Real-Time Collision Detection,
    Sec. 5.1.9); parallel pairs get one of their closest pairs of points, zero-length segments are points.
    When several pairs of points are closest (parallel overlap) the distance is exact, the points one of them."""
    args = [np.atleast_2d(np.asarray(x, dtype=float)) if np.ndim(x) == 1 else x for x in (P0, P1, Q0, Q1)]
    P0a, P1a, Q0a, Q1a = (_f64(x, (3,), name) for x, name in zip(args, ("P0", "P1", "Q0", "Q1")))
    if not P0a.shape[0] == P1a.shape[0] == Q0a.shape[0] == Q1a.shape[0]:
        raise StructureError(f"P0, P1, Q0, Q1: {P0a.shape[0]}, {P1a.shape[0]}, {Q0a.shape[0]}, {Q1a.shape[0]} "
                             "rows; they must hold as many segments each")
    out = np.empty((P0a.shape[0], 3))
    kernels.segment_distances(P0a, P1a, Q0a, Q1a, out)
    s, t = out[:, 0], out[:, 1]
    return SegmentDistance(distance=out[:, 2], s=s, t=t, p=P0a + s[:, None] * (P1a - P0a),
                           q=Q0a + t[:, None] * (Q1a - Q0a))


# ---------------------------------------------------------------------------------------------- members
def member_label(i: int, n_bars: int) -> str:
    """The label a person reads for member ``i`` (bars first, then strings; 0-based): b1.., s1.., or
    ``ground`` for :data:`GROUND`."""
    if i == GROUND:
        return "ground"
    return f"b{i + 1}" if i < n_bars else f"s{i - n_bars + 1}"


@dataclasses.dataclass(frozen=True)
class MemberPairs:
    """What a structure fixes for its clearance, built once and used for every frame.

    Attributes:
        ends: (m, 2) int64 node indices of the members, bars first then strings.
        radius: (m,) capsule radii, m (bars: ``bar_radius``; strings: ``string_radius``).
        n_bars: how many of the members are bars.
        n_nodes: the structure's node count (a shape N must have as many columns).
        exempt: (e,) int64 sorted keys i * m + j (i < j) of the pairs left unmeasured: the design's own
            crossings (see :data:`DESIGN_CROSSINGS`); empty when none.
    """

    ends: np.ndarray
    radius: np.ndarray
    n_bars: int
    n_nodes: int
    exempt: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(0, np.int64))

    @property
    def count(self) -> int:
        """How many members."""
        return len(self.ends)

    def label(self, i: int) -> str:
        """Member ``i``'s label (b1.., s1.., ground)."""
        return member_label(i, self.n_bars)

    def pair_array(self) -> np.ndarray:
        """(p, 2) every pair (i < j) of members that share no node: the pairs :func:`clearance` measures."""
        m = self.count
        if m * (m - 1) // 2 * 8 * 8 > MAX_DENSE_BYTES:
            raise StructureError(f"members: {m} members make {m * (m - 1) // 2} pairs, too many to list "
                                 f"(clearance measures them without listing)")
        i, j = np.triu_indices(m, 1)
        a, b = self.ends[i], self.ends[j]
        apart = ((a[:, 0] != b[:, 0]) & (a[:, 0] != b[:, 1]) & (a[:, 1] != b[:, 0]) & (a[:, 1] != b[:, 1]))
        apart &= ~np.isin(i * m + j, self.exempt)
        return np.stack([i[apart], j[apart]], axis=1).astype(np.int64)

    def exempt_pairs(self) -> np.ndarray:
        """(e, 2) the exempt pairs (i < j): the design's own crossings."""
        return np.stack([self.exempt // self.count, self.exempt % self.count], axis=1).astype(np.int64)


def member_pairs(structure: Structure, string_radius: float = 0.0,
                 design_crossings: str = "exempt") -> MemberPairs:
    """The members of ``structure`` as capsules (bars of ``structure.bar_radius``, strings of
    ``string_radius``, m, default 0) for :func:`clearance` and :func:`run_clearance`. ``design_crossings``:
    "exempt" leaves out the pairs that touch or cross in the reference shape ``structure.N`` (members a
    planar design crosses on purpose, built in layers), "count" measures every pair."""
    r = _finite(string_radius, "string_radius", minimum=0.0)
    if design_crossings not in DESIGN_CROSSINGS:
        raise StructureError(f"design_crossings: unknown {design_crossings!r} (expected one of "
                             f"{', '.join(DESIGN_CROSSINGS)})")
    ends = np.ascontiguousarray(np.concatenate([structure.bars, structure.strings]).reshape(-1, 2), np.int64)
    radius = np.concatenate([np.asarray(structure.bar_radius, float), np.full(len(structure.strings), r)])
    model = MemberPairs(ends=ends, radius=np.ascontiguousarray(radius), n_bars=len(structure.bars),
                        n_nodes=structure.n)
    if design_crossings == "count" or model.count < 2:
        return model
    N = _shape(structure.N, model, "structure.N")
    size = float(np.ptp(N, axis=1).max(initial=0.0)) if N.size else 0.0
    lines = dataclasses.replace(model, radius=np.zeros(model.count))  # crossing centre lines, not capsules
    _, _, hp, _ = _measure(N, lines, _CROSSING_RTOL * max(size, 1e-300))
    keys = np.unique(hp[:, 0] * model.count + hp[:, 1]).astype(np.int64)
    return dataclasses.replace(model, exempt=np.ascontiguousarray(keys))


@dataclasses.dataclass(frozen=True)
class ClearanceSettings:
    """How a run's clearance is measured: a scenario's ``"clearance"`` section.

    Attributes:
        string_radius: the strings' capsule radius, m (bars use their own ``radius``); default 0, a line.
        margin: pairs closer than this are "close": recorded per frame, drawn red, listed, m (default 0:
            the pairs in contact).
        ground: the height z0 of a ground plane the members must clear too, m; None (default): no ground.
        design_crossings: one of :data:`DESIGN_CROSSINGS` (default "exempt").
    """

    string_radius: float = 0.0
    margin: float = 0.0
    ground: float | None = None
    design_crossings: str = "exempt"

    def __post_init__(self) -> None:
        object.__setattr__(self, "string_radius", _finite(self.string_radius, "clearance.string_radius", 0.0))
        object.__setattr__(self, "margin", _finite(self.margin, "clearance.margin", 0.0))
        if self.ground is not None:
            object.__setattr__(self, "ground", _finite(self.ground, "clearance.ground"))
        if self.design_crossings not in DESIGN_CROSSINGS:
            raise StructureError(f"clearance.design_crossings: unknown {self.design_crossings!r} (expected one "
                                 f"of {', '.join(DESIGN_CROSSINGS)})")

    def pairs(self, structure: Structure) -> MemberPairs:
        """``structure``'s :func:`member_pairs` under these settings (build once per structure)."""
        return member_pairs(structure, self.string_radius, self.design_crossings)

    def to_dict(self) -> dict[str, Any]:
        """The settings as a scenario's ``"clearance"`` section."""
        return {"string_radius": self.string_radius, "margin": self.margin, "ground": self.ground,
                "design_crossings": self.design_crossings}


# ---------------------------------------------------------------------------------------------- one shape
@dataclasses.dataclass(frozen=True)
class Clearance:
    """The clearance of one shape.

    Attributes:
        minimum: the least clearance, m (negative: penetration depth); inf when nothing can touch.
        pair: (i, j) the members that have it (j = :data:`GROUND` for the ground; (-1, -1) when none).
        labels: the pair as a person reads it, e.g. ("b3", "s7").
        points: (2, 3) their closest points, m (on the centre lines; on the plane for the ground).
        close_pairs: (h, 2) every pair with clearance below the threshold, in no particular order.
        close_clearance: (h,) their clearances, m.  close_points: (h, 2, 3) their closest points, m.
        threshold: the threshold, m.
    """

    minimum: float
    pair: tuple[int, int]
    labels: tuple[str, str]
    points: np.ndarray
    close_pairs: np.ndarray
    close_clearance: np.ndarray
    close_points: np.ndarray
    threshold: float

    def close_labels(self, n_bars: int) -> list[tuple[str, str]]:
        """The close pairs' labels (b1.., s1.., ground), for a structure of ``n_bars`` bars."""
        return [(member_label(int(i), n_bars), member_label(int(j), n_bars)) for i, j in self.close_pairs]


def _shape(N: Any, model: MemberPairs, field: str = "N") -> np.ndarray:
    N = np.asarray(N, dtype=np.float64)
    if N.shape != (3, model.n_nodes):
        raise StructureError(f"{field}: shape {N.shape}, expected (3, {model.n_nodes}) for this structure")
    return _f64(N, (model.n_nodes,), field)


def _points(N: np.ndarray, ends: np.ndarray, pairs: np.ndarray, st: np.ndarray) -> np.ndarray:
    """(h, 2, 3) the points at parameters st (h, 2) on members pairs (h, 2), m."""
    a, b = N[:, ends[pairs, 0]], N[:, ends[pairs, 1]]  # (3, h, 2)
    return np.moveaxis(a + st[None] * (b - a), 0, -1)


def _ground(N: np.ndarray, model: MemberPairs, z0: float) -> tuple[np.ndarray, np.ndarray]:
    """Each member's clearance to the plane z = z0 (its lower end's height less its radius, m) and the index
    (0 or 1) of that end; N (..., 3, n)."""
    z = N[..., 2, :][..., model.ends]  # (..., m, 2)
    low = np.argmin(z, axis=-1)
    return np.min(z, axis=-1) - model.radius - z0, low


def _ground_points(N: np.ndarray, model: MemberPairs, members: np.ndarray, low: np.ndarray,
                   z0: float) -> np.ndarray:
    """(h, 2, 3) the lower end of each of ``members`` (on its centre line) and the point of the plane z = z0
    under it, m."""
    p = N[:, model.ends[members, low[members]]].T.reshape(-1, 3)
    q = p.copy()
    q[:, 2] = z0
    return np.stack([p, q], axis=1)


def clearance(structure: Structure, N: Any, pairs: MemberPairs | None = None, threshold: float = 0.0,
              string_radius: float = 0.0, ground: float | None = None) -> Clearance:
    """The clearance of ``structure``'s members in the shape N ((3, n), m): the least of them, its pair and
    closest points, and every pair below ``threshold`` (m; default 0: the pairs in contact). ``pairs``: the
    structure's :func:`member_pairs` built once (``string_radius`` is then ignored); ``ground``: the height
    z0 of a ground plane (m) the members must clear too (None: no ground)."""
    model = member_pairs(structure, string_radius) if pairs is None else pairs
    th = _finite(threshold, "threshold")
    Nf = _shape(N, model)
    pair, val, hp, hv = _measure(Nf, model, th)
    points = _points(Nf, model.ends, pair[None], val[None, :2])[0] if pair[0] >= 0 else np.full((2, 3), np.nan)
    close_points = _points(Nf, model.ends, hp, hv[:, :2])
    minimum, best, close_c = float(val[2]), (int(pair[0]), int(pair[1])), hv[:, 2]
    if ground is not None:
        z0 = _finite(ground, "ground")
        gc, low = _ground(Nf, model, z0)
        below = np.flatnonzero(gc < th)
        hp = np.concatenate([hp, np.stack([below, np.full(len(below), GROUND)], 1)])
        close_c = np.concatenate([close_c, gc[below]])
        close_points = np.concatenate([close_points, _ground_points(Nf, model, below, low, z0)])
        k = int(np.argmin(gc)) if len(gc) else -1
        if k >= 0 and gc[k] < minimum:
            minimum, best = float(gc[k]), (k, GROUND)
            points = _ground_points(Nf, model, np.array([k]), low, z0)[0]
    labels = (model.label(best[0]), model.label(best[1])) if best[0] >= 0 else ("", "")
    return Clearance(minimum=minimum, pair=best, labels=labels, points=points, close_pairs=hp.astype(np.int64),
                     close_clearance=close_c, close_points=close_points.reshape(-1, 2, 3), threshold=th)


def _measure(N: np.ndarray, model: MemberPairs, threshold: float,
             room: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The kernel's answer for shape N: best pair (2,), its (s, t, clearance) (3,), and the pairs below the
    threshold (h, 2) with their (s, t, clearance) (h, 3). ``room``: how many hits to make room for (default
    as many as members, at least :data:`_HIT_ROOM`: a second call only when more pairs than that are close)."""
    room = room or max(_HIT_ROOM, model.count)
    best_pair = np.empty(2, np.int64)
    best_val = np.empty(3)
    hit_pair = np.empty((room, 2), np.int64)
    hit_val = np.empty((room, 3))
    count = kernels.member_clearance(N, model.ends, model.radius, model.exempt, threshold, best_pair, best_val,
                                     hit_pair, hit_val)
    if count > room:
        return _measure(N, model, threshold, room=count)
    return best_pair, best_val, hit_pair[:count], hit_val[:count]


def _measure_frames(Ns: np.ndarray, model: MemberPairs, threshold: float,
                    room: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """:func:`_measure` of every frame of Ns ((T, 3, n), m) in one kernel call: best pair (T, 2) and least
    clearance (T,) per frame, m, and the hits of all frames: frame (h,), pair (h, 2), (s, t, clearance)
    (h, 3). ``room``: hits to make room for (default :func:`_measure`'s for one frame: a second call only when
    more pairs than that are close over the whole run)."""
    T = len(Ns)
    room = room or max(_HIT_ROOM, model.count)
    best_pair, best_val = np.empty((T, 2), np.int64), np.empty((T, 3))
    hit_frame, hit_pair, hit_val = np.empty(room, np.int64), np.empty((room, 2), np.int64), np.empty((room, 3))
    count = kernels.member_clearance_frames(Ns, model.ends, model.radius, model.exempt, threshold, best_pair,
                                            best_val, hit_frame, hit_pair, hit_val)
    if count > room:
        return _measure_frames(Ns, model, threshold, room=count)
    return best_pair, best_val[:, 2].copy(), hit_frame[:count], hit_pair[:count], hit_val[:count]


# ---------------------------------------------------------------------------------------------- a run
@dataclasses.dataclass(frozen=True)
class RunClearance:
    """The clearance of every frame of a run (arrays ready for trajectory.npz, :meth:`summary` for
    summary.json).

    Attributes:
        t: (T,) frame times, s.
        minimum: (T,) least clearance of each frame, m.  pair: (T, 2) its members (:data:`GROUND`: ground).
        close_frame, close_pair, close_clearance: (h,), (h, 2), (h,) every pair below the threshold, with
            the frame it is in, m.
        threshold: m.  n_bars: for the labels.
    """

    t: np.ndarray
    minimum: np.ndarray
    pair: np.ndarray
    close_frame: np.ndarray
    close_pair: np.ndarray
    close_clearance: np.ndarray
    threshold: float
    n_bars: int

    @property
    def contact_frames(self) -> np.ndarray:
        """Indices of the frames in which members touch or overlap (least clearance <= 0)."""
        return np.flatnonzero(self.minimum <= 0.0)

    def arrays(self) -> dict[str, np.ndarray]:
        """The arrays under the names trajectory.npz would keep them."""
        return {"clearance_min": self.minimum, "clearance_pair": self.pair,
                "clearance_close_frame": self.close_frame, "clearance_close_pair": self.close_pair,
                "clearance_close": self.close_clearance}

    def summary(self) -> dict[str, Any]:
        """summary.json's figures: least clearance (when, which pair), first contact, deepest penetration."""
        lab = lambda f: [member_label(int(i), self.n_bars) for i in self.pair[f]]
        out: dict[str, Any] = {"threshold_m": self.threshold, "min_clearance_m": None, "min_clearance_t": None,
                               "min_clearance_pair": None, "first_contact_t": None, "first_contact_pair": None,
                               "deepest_penetration_m": 0.0, "deepest_penetration_t": None,
                               "deepest_penetration_pair": None, "contact_frames": int(len(self.contact_frames))}
        if len(self.minimum) and np.isfinite(self.minimum).any():
            f = int(np.argmin(self.minimum))
            out.update(min_clearance_m=float(self.minimum[f]), min_clearance_t=float(self.t[f]),
                       min_clearance_pair=lab(f))
            if self.minimum[f] < 0.0:
                out.update(deepest_penetration_m=float(-self.minimum[f]), deepest_penetration_t=float(self.t[f]),
                           deepest_penetration_pair=lab(f))
        if len(self.contact_frames):
            f = int(self.contact_frames[0])
            out.update(first_contact_t=float(self.t[f]), first_contact_pair=lab(f))
        return out


def run_clearance(structure: Structure, N_samples: Any, t: Any = None, threshold: float = 0.0,
                  string_radius: float = 0.0, ground: float | None = None,
                  pairs: MemberPairs | None = None) -> RunClearance:
    """The clearance of every frame of ``N_samples`` ((T, 3, n), m) at times ``t`` ((T,), s; default the
    frame numbers): the least clearance and pair per frame, every pair below ``threshold`` (m), and from
    them first contact and deepest penetration (:meth:`RunClearance.summary`). Other arguments as
    :func:`clearance`."""
    model = member_pairs(structure, string_radius) if pairs is None else pairs
    th = _finite(threshold, "threshold")
    Ns = np.asarray(N_samples, dtype=np.float64)
    if Ns.ndim != 3 or Ns.shape[1:] != (3, model.n_nodes):
        raise StructureError(f"N_samples: shape {Ns.shape}, expected (T, 3, {model.n_nodes}) for this structure")
    Ns = _f64(Ns, (3, model.n_nodes), "N_samples")
    T = len(Ns)
    times = np.arange(T, dtype=float) if t is None else _f64(np.reshape(t, (-1, 1)), (1,), "t")[:, 0]
    if len(times) != T:
        raise StructureError(f"t: {len(times)} times for {T} frames")
    pair, minimum, hit_frame, hit_pair, hit_val = _measure_frames(Ns, model, th)
    frames, close_pairs, close_c = [hit_frame], [hit_pair], [hit_val[:, 2]]
    if ground is not None:
        gc, _ = _ground(Ns, model, _finite(ground, "ground"))  # (T, m)
        if gc.shape[1]:
            k = np.argmin(gc, axis=1)
            g = gc[np.arange(T), k]
            lower = g < minimum
            minimum[lower], pair[lower] = g[lower], np.stack([k[lower], np.full(lower.sum(), GROUND)], 1)
            fr, mem = np.nonzero(gc < th)
            frames.append(fr.astype(np.int64))
            close_pairs.append(np.stack([mem, np.full(len(mem), GROUND)], 1).astype(np.int64))
            close_c.append(gc[fr, mem])
    join = lambda parts, shape: np.concatenate(parts) if parts else np.empty(shape)
    return RunClearance(t=times, minimum=minimum, pair=pair, close_frame=join(frames, (0,)).astype(np.int64),
                        close_pair=join(close_pairs, (0, 2)).astype(np.int64).reshape(-1, 2),
                        close_clearance=join(close_c, (0,)), threshold=th, n_bars=model.n_bars)
