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
            out.append(f"redundant rows: {len(self.redundant)} combinations of the rows' accelerations that no "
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
             max_candidates: int = 2000, tol: float = 1e-8) -> Diagnostics:
    """Diagnose ``spec`` on ``structure`` at its initial state (default: reference configuration at rest)."""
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
    rtol = max(m, alpha) * np.finfo(float).eps * (sv[0] if len(sv) else 0.0) * 1e3
    rank = int(np.sum(sv > rtol))
    redundant = [_combination(v, labels) for v in _sparse_basis(U[:, rank:])]
    if m > alpha:
        warnings.append(f"{m} objective rows for {alpha} strings (Section 3.4: j*h <= alpha)")
    if rank < m:
        warnings.append(f"Gamma has rank {rank} < {m} rows: the program is solvable only while mu stays in "
                        f"its range; a disturbance that moves mu out of it makes the steps infeasible")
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
    unmet = [labels[i] for i in np.flatnonzero(per_row > tol * max(1.0, float(np.abs(mu).max())))] \
        if not feasible else []
    suggestions: list[Suggestion] = []
    anchors: list = []
    if suggest and not feasible:
        suggestions = _suggest(ctrl, N0, Nd0, Gamma, mu, t, max_candidates, tol)
        if not suggestions:
            anchors = suggest_anchor_strings(ctrl, N0, Gamma, mu, tol)
    return Diagnostics(m, alpha, rank, redundant, stresses, feasible, res, f"{status} ({solver_status})",
                       unmet, suggestions, anchors, labels, sv, warnings, tuple(s.labels))


def _string_column(ctrl: Controller, N: np.ndarray, B: np.ndarray, A: np.ndarray, a: int, b: int | None,
                   point: np.ndarray | None) -> np.ndarray:
    """(m,) the column of Gamma a new string from node a to node b, or to the fixed ``point`` (an anchor),
    would add: the affine map's column for it (the mass matrix does not change). An anchor is a pinned end,
    so its rows of M^-1 and of H vanish."""
    ops, nodes = ctrl.ops, ctrl.nodes
    end = N[:, b] if b is not None else point
    sv = end - N[:, a]
    Minv_b = ops.Minv[b] if b is not None else 0.0
    H_b = ops.H[:, b] if b is not None else 0.0
    col = sv[:, None] * (ops.Minv[a] - Minv_b)[None, nodes]  # s (x) Ds: the string's own pull
    if len(ops.act):
        r = (B.T @ sv) * (H_b - ops.H[:, a])
        lam = np.linalg.lstsq(A, r, rcond=None)[0]
        col = col + B @ (lam[:, None] * ops.H[:, nodes])
    return ctrl.columns(col[None], N)[:, 0]


def _suggest(ctrl: Controller, N: np.ndarray, Nd: np.ndarray, Gamma: np.ndarray, mu: np.ndarray, t: float,
             max_candidates: int, tol: float) -> list[Suggestion]:
    """Try each node pair not yet joined (at least one end free) as a new string (one small solve each).
    Returns those that make the program feasible, best first."""
    s = ctrl.structure
    ops = ctrl.ops
    joined = {tuple(sorted(p)) for p in np.vstack([s.bars, s.strings]).tolist()}
    pm = s.pinned_mask
    pairs = [(a, b) for a in range(s.n) for b in range(a + 1, s.n)
             if (a, b) not in joined and not (pm[a] and pm[b])]
    pairs = pairs[:max_candidates]
    B = N[:, ops.e1] - N[:, ops.e0]
    A = (B.T @ B) * ops.G if len(ops.act) else np.zeros((0, 0))
    lo_ext, hi_ext = _bounds_plus(ctrl, 1)
    out = []
    for a, b in pairs:
        length = float(np.linalg.norm(N[:, b] - N[:, a]))
        if length < 1e-9:
            continue
        G2 = np.column_stack([Gamma, _string_column(ctrl, N, B, A, a, b, None)])
        g, ok = _feasible(G2, mu, lo_ext, hi_ext)
        if ok:
            out.append(Suggestion((a, b), float(np.linalg.norm(G2 @ g - mu)), length))
    return sorted(out, key=lambda x: (x.residual > tol, x.length))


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
                           tol: float = 1e-8, pairs_of: int = 12, most: int = 6) -> list[tuple[tuple[int, tuple], ...]]:
    """When no string between existing nodes helps: strings from free nodes to new fixed anchors
    (:func:`anchor_points`), one or, failing that, two at a time (from the ``pairs_of`` singles that reduce
    the soft residual most) — the thesis's fix for the D-bar (Sec. 3.8). Returns up to ``most`` sets, each a
    tuple of (node, anchor point (3,)) strings, that make the program feasible, shortest first."""
    from .control import bounded_least_squares

    s = ctrl.structure
    ops = ctrl.ops
    B = N[:, ops.e1] - N[:, ops.e0]
    A = (B.T @ B) * ops.G if len(ops.act) else np.zeros((0, 0))
    cands = [(int(a), tuple(float(v) for v in p)) for a in s.free for p in anchor_points(N)]
    cols = {c: _string_column(ctrl, N, B, A, c[0], None, np.array(c[1])) for c in cands}
    found: list[tuple[float, tuple]] = []
    lo1, hi1 = _bounds_plus(ctrl, 1)
    scored = []
    for c in cands:
        G2 = np.column_stack([Gamma, cols[c]])
        g, ok = _feasible(G2, mu, lo1, hi1)
        if ok:
            found.append((_length(N, [c]), (c,)))
        else:
            x, _ = bounded_least_squares(G2, mu, np.ones(len(mu)), 1e-9, lo1, hi1)
            scored.append((float(np.linalg.norm(G2 @ x - mu)), c))
    if not found:
        lo2, hi2 = _bounds_plus(ctrl, 2)
        best = [c for _, c in sorted(scored)[:pairs_of]]
        for i in range(len(best)):
            for j in range(i + 1, len(best)):
                G3 = np.column_stack([Gamma, cols[best[i]], cols[best[j]]])
                if _feasible(G3, mu, lo2, hi2)[1]:
                    found.append((_length(N, [best[i], best[j]]), (best[i], best[j])))
    return [f for _, f in sorted(found)[:most]]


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
    return g, bool(np.linalg.norm(G @ g - mu) <= 1e-7 * max(1.0, float(np.linalg.norm(mu))))
