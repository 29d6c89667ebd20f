"""Diagnostics of a control problem before a run (thesis Section 3.4 and what it leaves out).

- objective rows against strings: j h <= alpha is the thesis's condition for solvability (Sec. 3.4);
- the rank of Gamma at the initial state, and its redundant rows: combinations of objective rows that no
  gamma can change (left null vectors of Gamma). The thesis's "25 objectives < 46 strings guarantees a
  solution" for the T2D1 arm fails here: Gamma has rank 21, and the program is solvable only while mu lies
  in its range;
- self-stresses: force densities that cause no motion at all (the null space of gamma -> N''), e.g. the
  uniform gamma of the 2D T-bar, which is why its 4 x 4 Gamma has rank 3;
- feasibility of Eq. 3.28 at the initial state, the rows that cannot be met, and, where it is infeasible,
  strings whose addition makes it feasible (the thesis added two to the D-bar by hand, Sec. 3.8).
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from .control import Controller, ControlSpec, affine_map
from .dynamics import Dynamics
from .integrate import project_state
from .model import Structure

__all__ = ["Diagnostics", "Suggestion", "diagnose"]


@dataclasses.dataclass(frozen=True)
class Suggestion:
    """A string (node pair, 0-based indices as in the files) whose addition makes the program feasible; the
    residual left."""

    nodes: tuple[int, int]
    residual: float
    length: float


@dataclasses.dataclass
class Diagnostics:
    """What :func:`diagnose` found. Residuals in m/s^2 (the units of L N'' R)."""

    rows: int
    strings: int
    rank: int
    redundant: list[str]
    self_stresses: np.ndarray  # (k, alpha), each normalised to a largest entry of 1
    feasible: bool
    residual: float
    status: str
    unmet: list[str]
    suggestions: list[Suggestion]
    anchor_suggestions: list  # tuples of (node, anchor point) strings, when no node pair helps
    row_labels: list[str]
    singular_values: np.ndarray
    warnings: list[str]
    node_labels: tuple[str, ...] = ()  # the structure's labels (n1 ..): what :meth:`lines` names nodes by
    unmet_rows: tuple[int, ...] = ()  # the rows (0-based, in ``row_labels``' order) listed in ``unmet``
    redundant_rows: tuple[tuple[int, ...], ...] = ()  # the rows each combination of ``redundant`` involves

    @property
    def count_ok(self) -> bool:
        """j h <= alpha (Section 3.4)."""
        return self.rows <= self.strings

    def node(self, i: int) -> str:
        """Node ``i`` (0-based) as a person reads it: its label, ``n{i + 1}`` by default (the thesis's)."""
        return self.node_labels[i] if i < len(self.node_labels) else f"n{i + 1}"

    def lines(self) -> list[str]:
        """The diagnosis in words; nodes and strings by the thesis's 1-based labels (n3, s2)."""
        out = [f"objective rows j*h: {self.rows}; strings alpha: {self.strings} "
               f"({'ok' if self.count_ok else 'MORE ROWS THAN STRINGS: no solution is guaranteed'})",
               f"rank of Gamma at t = 0: {self.rank} of {self.rows} rows"]
        if self.redundant:
            k = len(self.redundant)
            out.append(f"redundant rows: {k} combination{'s' if k != 1 else ''} of the rows' accelerations that no "
                       "gamma can change:")
            out += [f"  {r}" for r in self.redundant[:12]]
            if len(self.redundant) > 12:
                out.append(f"  ... and {len(self.redundant) - 12} more")
        out.append(f"self-stresses (gamma causing no motion): {len(self.self_stresses)}")
        for v in self.self_stresses[:4]:
            out.append("  " + ", ".join(f"s{j + 1} {x:+.3g}" for j, x in enumerate(v) if abs(x) > 1e-9))
        out.append(f"program (Eq. 3.28) at t = 0: {'feasible' if self.feasible else 'INFEASIBLE'} "
                   f"(residual {self.residual:.3g} m/s^2, {self.status})")
        if self.unmet:
            out.append("rows that cannot be met: " + ", ".join(self.unmet))
        if self.suggestions:
            out.append("strings that make it feasible (nodes, residual left):")
            out += [f"  add string {self.node(a)}-{self.node(b)} (length {ln:.3g} m): residual {r:.3g}"
                    for (a, b), r, ln in ((s.nodes, s.residual, s.length) for s in self.suggestions[:10])]
        if self.anchor_suggestions:
            out.append("no string between existing nodes helps; strings to new fixed anchors that do:")
            for group in self.anchor_suggestions[:6]:
                out.append("  add " + " and ".join(f"a string from {self.node(a)} to an anchor at "
                                                   f"({p[0]:.3g}, {p[1]:.3g}, {p[2]:.3g})" for a, p in group))
        out += [f"warning: {w}" for w in self.warnings]
        return out

    def as_dict(self) -> dict[str, Any]:
        return {"rows": self.rows, "strings": self.strings, "count_ok": self.count_ok, "rank": self.rank,
                "redundant": self.redundant, "self_stresses": self.self_stresses.tolist(),
                "feasible": self.feasible, "residual": self.residual, "status": self.status,
                "unmet": self.unmet, "row_labels": self.row_labels,
                "singular_values": self.singular_values.tolist(),
                "suggestions": [{"nodes": list(s.nodes), "labels": [self.node(i) for i in s.nodes],
                                 "residual": s.residual, "length": s.length} for s in self.suggestions],
                "anchor_suggestions": [[{"node": a, "label": self.node(a), "anchor": list(p)} for a, p in g]
                                       for g in self.anchor_suggestions],
                "warnings": self.warnings}


def _combination(v: np.ndarray, labels: list[str]) -> str:
    """'x(n2) + x(n3) - 0.75 x(n1) ...' from a left null vector of Gamma (largest |coefficient| scaled to
    1): the same combination of the rows' accelerations is fixed whatever gamma does."""
    v = v / v[np.argmax(np.abs(v))]
    terms = []
    for c, lab in sorted(((c, lab) for c, lab in zip(v, labels) if abs(c) > 1e-8), key=lambda p: -abs(p[0])):
        mag = "" if abs(abs(c) - 1) < 1e-9 else f"{abs(c):.4g} "
        terms.append(f"{'-' if c < 0 else '+'} {mag}{lab}")
    text = " ".join(terms)
    return text[2:] if text.startswith("+ ") else text


def _terms(v: np.ndarray) -> tuple[int, ...]:
    """The rows a combination ``v`` involves: those :func:`_combination` names."""
    return tuple(int(i) for i in np.flatnonzero(np.abs(v / v[np.argmax(np.abs(v))]) > 1e-8))


def _sparse_basis(Z: np.ndarray) -> list[np.ndarray]:
    """A sparser basis of span(Z) (m, k): reduced row echelon form of Z^T with largest-entry pivots, so
    that each vector involves few rows (for the arm: one D-bar's middle nodes and ends each)."""
    X = Z.T.copy()
    k, m = X.shape
    used: list[int] = []
    for r in range(k):
        free = [c for c in range(m) if c not in used]
        c = max(free, key=lambda c: abs(X[r, c]))
        X[r] /= X[r, c]
        for q in range(k):
            if q != r:
                X[q] -= X[q, c] * X[r]
        used.append(c)
    X[np.abs(X) < 1e-10] = 0.0
    return list(X)


def diagnose(structure: Structure, spec: ControlSpec, *, initial_nodes: np.ndarray | None = None,
             initial_velocities: np.ndarray | None = None, W: np.ndarray | None = None,
             gravity: np.ndarray | None = None, t: float = 0.0, suggest: bool = True,
             max_candidates: int = 2000, tol: float = 1e-8, exhaustive: bool = False) -> Diagnostics:
    """Diagnose ``spec`` on ``structure`` at its initial state (default: reference configuration at rest).

    Suggested strings are screened first (:func:`_range_residuals`: a candidate that cannot even bring mu
    into the range of Gamma, bounds aside, is never solved; :class:`_Farkas`: nor one that a certificate of
    infeasibility already rules out); ``exhaustive=True`` solves every candidate (the reference the screen
    is tested against: both report the same suggestions)."""
    s = structure
    dyn = Dynamics(s, W=W, gravity=gravity)
    N0 = s.N if initial_nodes is None else np.asarray(initial_nodes, float)
    Nd0 = np.zeros((3, s.n)) if initial_velocities is None else np.asarray(initial_velocities, float)
    N0, Nd0, _ = project_state(dyn, N0, Nd0)
    ctrl = Controller(dyn, spec)
    Gamma, mu = ctrl.assemble(t, N0, Nd0)
    labels = ctrl.row_labels()
    warnings: list[str] = []
    m, alpha = Gamma.shape
    U, sv, Vt = np.linalg.svd(Gamma)
    rank = _rank(sv, Gamma.shape)
    basis = _sparse_basis(U[:, rank:])
    redundant = [_combination(v, labels) for v in basis]
    redundant_rows = tuple(_terms(v) for v in basis)
    if m > alpha:
        warnings.append(f"{m} objective rows for {alpha} strings (Section 3.4: j*h <= alpha)")
    if rank < m:
        warnings.append(f"Gamma has rank {rank} < {m} rows: the program is solvable only while mu stays in "
                        f"its range; a disturbance that moves mu out of it makes the steps infeasible")
    warnings += _free_floating_warnings(s, spec)
    # self-stresses: null space of gamma -> N'' on every free node
    full = affine_map(ctrl.ops, N0, Nd0, s.free)
    Amat = full.A.reshape(alpha, -1).T
    _, sv2, Vt2 = np.linalg.svd(Amat, full_matrices=True)
    r2 = int(np.sum(sv2 > max(Amat.shape) * np.finfo(float).eps * (sv2[0] if len(sv2) else 0.0) * 1e3))
    stresses = Vt2[r2:]
    stresses = np.array([v / v[np.argmax(np.abs(v))] for v in stresses]).reshape(-1, alpha)
    gamma, status, solver_status = ctrl.solve(Gamma, mu)
    res = float(np.linalg.norm(Gamma @ gamma - mu))
    feasible = status == "solved" and res <= tol * max(1.0, float(np.linalg.norm(mu)))
    per_row = np.abs(Gamma @ gamma - mu)
    unmet_rows = tuple(int(i) for i in np.flatnonzero(per_row > tol * max(1.0, float(np.abs(mu).max())))) \
        if not feasible else ()
    unmet = [labels[i] for i in unmet_rows]
    suggestions: list[Suggestion] = []
    anchors: list = []
    if suggest and not feasible:
        Z = None if exhaustive else U[:, rank:]
        suggestions = _suggest(ctrl, N0, Gamma, mu, max_candidates, tol, Z)
        if not suggestions:
            anchors = suggest_anchor_strings(ctrl, N0, Gamma, mu, tol, exhaustive=exhaustive)
    return Diagnostics(m, alpha, rank, redundant, stresses, feasible, res, f"{status} ({solver_status})",
                       unmet, suggestions, anchors, labels, sv, warnings, tuple(s.labels), unmet_rows,
                       redundant_rows)


def _free_floating_warnings(s: Structure, spec: ControlSpec) -> list[str]:
    """Position objectives on a structure with nothing pinned: its strings and bars are internal forces,
    which cancel in pairs (Newton's third law), so no gamma accelerates its centre of mass; targets (or a
    deployment) that move the centre of mass cannot be reached. The 2D T-bar of Sec. 3.7 floats free and
    its symmetric targets are fine: a warning, not a refusal."""
    if len(s.pinned) or not any(o.kind == "position" for o in spec.objectives):
        return []
    return ["nothing is pinned: the structure floats free, and its strings' forces cancel in pairs, so no "
            "gamma can move its centre of mass; targets that move it (a deployment does) cannot be reached: "
            "pin a node (e.g. n1) first"]


#: ``_feasible`` accepts gamma when ||G gamma - mu|| <= LP_RTOL max(1, ||mu||).
LP_RTOL = 1e-7


def _screen_tol(mu: np.ndarray) -> float:
    """The residual above which a candidate cannot pass :func:`_feasible` (twice its acceptance bound, a
    margin for the rounding of the screen), m/s^2."""
    return 2.0 * LP_RTOL * max(1.0, float(np.linalg.norm(mu)))


def _range_residuals(Z: np.ndarray, mu: np.ndarray, cols: np.ndarray) -> np.ndarray:
    """(c,) for each new column c_i of ``cols`` (m, c): min over gamma, t of ||Gamma gamma + c_i t - mu||,
    bounds aside: a lower bound on any residual with the column added (m/s^2), by a rank-one update.

    ``Z`` (m, k) is an orthonormal basis of the left null space of Gamma; r = Z^T mu is what Gamma cannot
    reach and w = Z^T c_i what the new column reaches of it, so the residual is ||r||^2 - (w.r)^2 / ||w||^2.
    No solve per candidate: O(m k) each."""
    r = Z.T @ mu
    W = Z.T @ cols
    ww = np.einsum("kc,kc->c", W, W)
    wr = W.T @ r
    with np.errstate(divide="ignore", invalid="ignore"):
        gain = np.where(ww > 0.0, wr**2 / ww, 0.0)
    return np.sqrt(np.maximum(float(r @ r) - gain, 0.0))


def _span_residual(Z: np.ndarray, mu: np.ndarray, cols: np.ndarray) -> float:
    """min over t of ||Z^T (cols t - mu)||: :func:`_range_residuals` for several columns added together."""
    W, r = Z.T @ cols, Z.T @ mu
    t = np.linalg.lstsq(W, r, rcond=None)[0]
    return float(np.linalg.norm(W @ t - r))


class _Farkas:
    """Certificates that no gamma >= lo solves G gamma = mu (Farkas's lemma), kept to screen candidates.

    A y with G^T y >= 0 and y.b < 0, b = mu - G lo, proves it: y.(G gamma - mu) = y.G (gamma - lo) - y.b > 0.
    For new columns C (force densities t >= lo_c) with C^T y >= 0 it bounds every residual from below:
    ||G gamma + C t - mu|| >= -y.(b - C lo_c) for unit y, m/s^2. A y found for a program with more columns
    serves every other (G^T y >= 0 holds among them). Only without upper bounds (``enabled``); each y comes
    from one small LP (min y.b s.t. G^T y >= 0, |y_i| <= 1)."""

    MOST = 12  # certificates kept: each costs an LP, and the first few screen most of what they can

    def __init__(self, Gamma: np.ndarray, mu: np.ndarray, lo: np.ndarray, hi: np.ndarray | None):
        self.enabled = hi is None and len(mu) > 0
        self.mu = mu
        self.b0 = mu - Gamma @ lo
        self.Y = np.zeros((0, len(mu)))

    def bound(self, cols: np.ndarray, lo_c: float) -> np.ndarray:
        """(c,) lower bounds of the residual with each column of ``cols`` (m, c) added alone."""
        if not len(self.Y):
            return np.zeros(cols.shape[1])
        proj = self.Y @ cols  # (k, c)
        gap = -(self.Y @ self.b0)[:, None] + proj * lo_c
        return np.max(np.where(proj >= 0.0, gap, 0.0), axis=0).clip(min=0.0)

    def bound_all(self, cols: np.ndarray, lo_c: float) -> float:
        """Lower bound of the residual with every column of ``cols`` (m, p) added together."""
        if not len(self.Y):
            return 0.0
        proj = self.Y @ cols
        gap = -(self.Y @ self.b0) + proj.sum(axis=1) * lo_c
        return float(np.max(np.where(np.all(proj >= 0.0, axis=1), gap, 0.0), initial=0.0))

    def learn(self, G: np.ndarray, lo: np.ndarray) -> None:
        """Look for a certificate of the program G gamma = mu, gamma >= lo (G: Gamma and new columns)."""
        if not self.enabled or len(self.Y) >= self.MOST:
            return
        from scipy.optimize import linprog

        b = self.mu - G @ lo
        res = linprog(b, A_ub=-G.T, b_ub=np.zeros(G.shape[1]), bounds=[(-1.0, 1.0)] * len(b), method="highs")
        if res.status != 0 or res.fun >= -LP_RTOL * max(1.0, float(np.linalg.norm(b))):
            return
        y = res.x / np.linalg.norm(res.x)
        if np.min(G.T @ y) < -1e-12 * max(1.0, float(np.abs(G).max())):
            return  # not clean enough to prove anything
        self.Y = np.vstack([self.Y, y])


def _constraint_system(ctrl: Controller, N: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The bar vectors B (3, bars) at N and the pseudo-inverse of the bar-constraint matrix
    A = (B^T B) * G (one factorisation for every candidate string; lstsq's cut-off)."""
    ops = ctrl.ops
    B = N[:, ops.e1] - N[:, ops.e0]
    if not len(ops.act):
        return B, np.zeros((0, 0))
    A = (B.T @ B) * ops.G
    return B, np.linalg.pinv(A, rcond=np.finfo(float).eps * max(A.shape))


def _string_column(ctrl: Controller, N: np.ndarray, B: np.ndarray, A_pinv: np.ndarray, a: int, b: int | None,
                   point: np.ndarray | None) -> np.ndarray:
    """(m,) the column of Gamma a new string from node a to node b, or to the fixed ``point`` (an anchor),
    would add: the affine map's column for it (the mass matrix does not change). An anchor is a pinned end,
    so its rows of M^-1 and of H vanish. ``A_pinv`` from :func:`_constraint_system`."""
    ops, nodes = ctrl.ops, ctrl.nodes
    end = N[:, b] if b is not None else point
    sv = end - N[:, a]
    Minv_b = ops.Minv[b] if b is not None else 0.0
    H_b = ops.H[:, b] if b is not None else 0.0
    col = sv[:, None] * (ops.Minv[a] - Minv_b)[None, nodes]  # s (x) Ds: the string's own pull
    if len(ops.act):
        r = (B.T @ sv) * (H_b - ops.H[:, a])
        lam = A_pinv @ r
        col = col + B @ (lam[:, None] * ops.H[:, nodes])
    return ctrl.columns(col[None], N)[:, 0]


def _suggest(ctrl: Controller, N: np.ndarray, Gamma: np.ndarray, mu: np.ndarray, max_candidates: int,
             tol: float, Z: np.ndarray | None = None) -> list[Suggestion]:
    """Try each node pair not yet joined (at least one end free) as a new string. With ``Z`` (the left null
    space of Gamma) a pair is solved (one small LP) only if the rank-one screen and the certificates found
    so far (:class:`_Farkas`) leave it a chance. Returns those that make the program feasible, best first."""
    s = ctrl.structure
    joined = {tuple(sorted(p)) for p in np.vstack([s.bars, s.strings]).tolist()}
    pm = s.pinned_mask
    pairs = [(a, b) for a in range(s.n) for b in range(a + 1, s.n)
             if (a, b) not in joined and not (pm[a] and pm[b])]
    pairs = [(a, b) for a, b in pairs[:max_candidates] if np.linalg.norm(N[:, b] - N[:, a]) >= 1e-9]
    if not pairs:
        return []
    B, A_pinv = _constraint_system(ctrl, N)
    cols = np.column_stack([_string_column(ctrl, N, B, A_pinv, a, b, None) for a, b in pairs])
    thr = _screen_tol(mu)
    chance = np.ones(len(pairs), bool) if Z is None else _range_residuals(Z, mu, cols) <= thr
    lo_ext, hi_ext = _bounds_plus(ctrl, 1)
    farkas = None if Z is None else _Farkas(Gamma, mu, ctrl.lo, ctrl.hi)
    if farkas is not None:
        farkas.learn(Gamma, ctrl.lo)
    out = []
    for i in np.flatnonzero(chance):
        if farkas is not None and farkas.bound(cols[:, [i]], lo_ext[-1])[0] > thr:
            continue  # proved infeasible by a certificate found before
        a, b = pairs[i]
        G2 = np.column_stack([Gamma, cols[:, i]])
        g, ok = _feasible(G2, mu, lo_ext, hi_ext)
        if ok:
            out.append(Suggestion((a, b), float(np.linalg.norm(G2 @ g - mu)),
                                  float(np.linalg.norm(N[:, b] - N[:, a]))))
        elif farkas is not None:
            farkas.learn(G2, lo_ext)
    return sorted(out, key=lambda x: (x.residual > tol, x.length))


def _lowest(score, bounds: np.ndarray, keys: list, count: int) -> list[tuple[float, Any]]:
    """The ``count`` lowest (score(i), keys[i]), sorted, computing score(i) only while it can still place:
    candidates in increasing order of ``bounds`` (each a lower bound of its score), stopping once ``count``
    scores are found below the next bound. Exact, as sorting every score would be."""
    got: list[tuple[float, Any]] = []
    for i in np.argsort(bounds, kind="stable"):
        if len(got) >= count and sorted(got)[count - 1][0] < bounds[i]:
            break
        got.append((score(i), keys[i]))
    return sorted(got)[:count]


def anchor_points(N: np.ndarray, margin: float = 0.5) -> np.ndarray:
    """(k, 3) candidate anchor points, m: the corners, edge midpoints and face centres of the nodes'
    bounding box grown by ``margin`` of its size (in its plane for a planar structure: 8 points)."""
    lo, hi = N.min(axis=1), N.max(axis=1)
    size = max(float(np.max(hi - lo)), 1e-3)
    lo, hi = lo - margin * size, hi + margin * size
    planar = np.all(N[2] == N[2, 0])
    axes = [np.array([lo[d], 0.5 * (lo[d] + hi[d]), hi[d]]) for d in range(3)]
    if planar:
        axes[2] = np.array([N[2, 0]])
    grid = np.array(np.meshgrid(*axes, indexing="ij")).reshape(3, -1).T
    centre = 0.5 * (lo + hi)
    keep = ~np.all(np.isclose(grid[:, :2 if planar else 3], centre[:2 if planar else 3]), axis=1)
    return grid[keep]


def suggest_anchor_strings(ctrl: Controller, N: np.ndarray, Gamma: np.ndarray, mu: np.ndarray,
                           tol: float = 1e-8, pairs_of: int = 12, most: int = 6, *,
                           exhaustive: bool = False) -> list[tuple[tuple[int, tuple], ...]]:
    """When no string between existing nodes helps: strings from free nodes to new fixed anchors
    (:func:`anchor_points`), one or, failing that, two at a time (from the ``pairs_of`` singles that reduce
    the soft residual most) — the thesis's fix for the D-bar (Sec. 3.8). Returns up to ``most`` sets, each a
    tuple of (node, anchor point (3,)) strings, that make the program feasible, shortest first.

    Screened (unless ``exhaustive``): a candidate is solved only if :func:`_range_residuals` and the
    certificates found so far (:class:`_Farkas`) leave it a chance, singles are solved shortest first until
    ``most`` are found, and the soft residuals that rank the singles are computed only while they can still
    rank among the ``pairs_of`` best (:func:`_lowest`); the result is the same as solving every one."""
    from .control import bounded_least_squares

    s = ctrl.structure
    B, A_pinv = _constraint_system(ctrl, N)
    cands = [(int(a), tuple(float(v) for v in p)) for a in s.free for p in anchor_points(N)]
    if not cands:
        return []
    cols = np.column_stack([_string_column(ctrl, N, B, A_pinv, c[0], None, np.array(c[1])) for c in cands])
    Z = None if exhaustive else _left_null(Gamma)
    bound = np.zeros(len(cands)) if Z is None else _range_residuals(Z, mu, cols)
    thr = _screen_tol(mu)
    found: list[tuple[float, tuple]] = []
    lo1, hi1 = _bounds_plus(ctrl, 1)
    farkas = None if exhaustive else _Farkas(Gamma, mu, ctrl.lo, ctrl.hi)
    if farkas is not None:
        farkas.learn(Gamma, ctrl.lo)
    # shortest first (the order reported): once ``most`` singles are feasible no longer one can place
    for length, i in sorted((_length(N, [c]), i) for i, c in enumerate(cands)):
        if not exhaustive and len(found) >= most:
            break
        if bound[i] > thr or (farkas is not None and farkas.bound(cols[:, [i]], lo1[-1])[0] > thr):
            continue
        G2 = np.column_stack([Gamma, cols[:, i]])
        if _feasible(G2, mu, lo1, hi1)[1]:
            found.append((length, (cands[i],)))
        elif farkas is not None:
            farkas.learn(G2, lo1)
    if not found:
        def soft_residual(i: int) -> float:
            G2 = np.column_stack([Gamma, cols[:, i]])
            x, _ = bounded_least_squares(G2, mu, np.ones(len(mu)), 1e-9, lo1, hi1)
            return float(np.linalg.norm(G2 @ x - mu))

        if farkas is not None:  # the certificates bound the soft residuals too
            bound = np.maximum(bound, farkas.bound(cols, lo1[-1]))
        best = [i for _, i in _lowest(soft_residual, bound, list(range(len(cands))), pairs_of)]
        lo2, hi2 = _bounds_plus(ctrl, 2)
        for x, i in enumerate(best):
            for j in best[x + 1:]:
                pair = cols[:, [i, j]]
                if Z is not None and (_span_residual(Z, mu, pair) > thr or farkas.bound_all(pair, lo2[-1]) > thr):
                    continue
                if _feasible(np.column_stack([Gamma, pair]), mu, lo2, hi2)[1]:
                    found.append((_length(N, [cands[i], cands[j]]), (cands[i], cands[j])))
    return [f for _, f in sorted(found)[:most]]


def _left_null(Gamma: np.ndarray) -> np.ndarray:
    """(m, k) orthonormal basis of the left null space of Gamma (the rank rule of :func:`diagnose`)."""
    U, sv, _ = np.linalg.svd(Gamma)
    return U[:, _rank(sv, Gamma.shape):]


def _rank(sv: np.ndarray, shape: tuple[int, ...]) -> int:
    """Numerical rank from singular values ``sv`` of a matrix of ``shape``."""
    return int(np.sum(sv > max(shape) * np.finfo(float).eps * (sv[0] if len(sv) else 0.0) * 1e3))


def _length(N: np.ndarray, strings) -> float:
    return float(sum(np.linalg.norm(np.array(p) - N[:, a]) for a, p in strings))


def _bounds_plus(ctrl: Controller, extra: int) -> tuple[np.ndarray, np.ndarray | None]:
    """The bounds with ``extra`` new strings appended (at the loosest existing bounds)."""
    lo, hi = ctrl.lo, ctrl.hi
    lo_e = np.concatenate([lo, np.full(extra, float(lo.min()) if len(lo) else 0.0)])
    hi_e = None if hi is None else np.concatenate([hi, np.full(extra, float(hi.max()))])
    return lo_e, hi_e


def _feasible(G: np.ndarray, mu: np.ndarray, lo: np.ndarray, hi: np.ndarray | None) -> tuple[np.ndarray, bool]:
    """Is there gamma within the bounds with G gamma = mu? (a small LP feasibility test, scipy HiGHS)."""
    from scipy.optimize import linprog

    bounds = [(lo[j], None if hi is None else hi[j]) for j in range(G.shape[1])]
    res = linprog(np.ones(G.shape[1]), A_eq=G, b_eq=mu, bounds=bounds, method="highs")
    if res.status != 0:
        return np.zeros(G.shape[1]), False
    g = res.x
    return g, bool(np.linalg.norm(G @ g - mu) <= LP_RTOL * max(1.0, float(np.linalg.norm(mu))))
