"""The force-density shape controller of thesis Chapter 3: objectives -> Gamma gamma = mu -> a convex program.

The accelerations are affine in the string force densities at a given state, N'' = a0 + sum_j gamma_j a_j,
exactly, with the bar multipliers lambda (and so the joint forces the thesis calls Omega) solved as
functions of gamma (Eq. 3.10 contains Omega, which itself depends on gamma; taking Omega from the previous
step, as Eq. 3.17 read literally does, is not exact and makes the D-bar diverge). In the merged-node form of
``structures.dynamics``:

    Y(gamma)   = (W - S diag(gamma) Cs)_f M^-1 = Y0 + sum_j gamma_j s_j (x) Ds_j,  Ds = -Cs M^-1   (Eq. 2.37)
    r(gamma)   = r0 + [(B^T S) o (Cb M^-1 Cs^T)] gamma                           (from Eq. 2.17)
    lambda     = A^-1 r(gamma),  A = (B^T B) o (Cb M^-1 Cb^T)                     (Eq. 3.10, exact)
    N''        = Y(gamma) + B diag(lambda) Cb M^-1                                (Eq. 2.39a)

An objective selects coordinates L N R (Eq. 3.3) and asks for closed-loop error dynamics
E'' + E' Psi + E Theta = 0 (Eq. 3.8, position), E_v' + E_v Psi = 0 (Eq. 3.20, velocity) or E_a = 0
(Eq. 3.24, acceleration); stacking them gives Gamma gamma = mu (Eq. 3.27), solved each step by
min ||gamma||_2 s.t. Gamma gamma = mu, gamma_min <= gamma <= gamma_max (Eq. 3.28) with Clarabel.
With ``feedforward`` (default) the reference's derivatives enter the error dynamics (E = L N R - Ybar);
the thesis drops them (``feedforward=False`` reproduces its form).
"""

from __future__ import annotations

import dataclasses
import functools
import time
from collections.abc import Callable, Sequence
from typing import Any

import clarabel
import daqp
import numpy as np
import scipy.linalg as sla
from scipy import sparse

from .avoidance import Avoidance, Barrier, barrier, near
from .dynamics import Dynamics
from .kernels import NEWTON_FAST, NEWTON_LM
from .model import Structure, StructureError, column_dots, column_norms, node_ref, out_of_range
from .strings import rest_lengths as string_rest_lengths

__all__ = ["Objective", "ControlSpec", "Controller", "ControlStep", "AffineMap", "affine_map",
           "as_gain", "COSTS", "MODES"]

AXES = "xyz"
FRAME_AXES = "tr"  # tangential and radial about an objective's axis (velocity/acceleration objectives)
KINDS = ("position", "velocity", "acceleration")
COSTS = ("l2", "l1", "l2-ref", "max")
MODES = ("exact", "soft")
ACTUATIONS = ("gamma", "rest_length")

Reference = Callable[[float], tuple[np.ndarray, np.ndarray, np.ndarray]]


def as_gain(value: Any, h: int, field: str) -> np.ndarray:
    """An (h, h) gain from a scalar, a length-h diagonal or an (h, h) matrix; refuses gains that are not
    positive definite (x^T G x > 0 for all x, i.e. a positive definite symmetric part; Section 3.3)."""
    try:
        G = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise StructureError(f"{field}: expected a number or a matrix, got {value!r}") from None
    if G.ndim == 0:
        G = float(G) * np.eye(h)
    elif G.ndim == 1 and G.shape == (h,):
        G = np.diag(G)
    elif G.shape != (h, h):
        raise StructureError(f"{field}: expected a number, {h} diagonal values or a {h}x{h} matrix, "
                             f"got shape {G.shape}")
    if not np.all(np.isfinite(G)):
        raise StructureError(f"{field}: must be finite numbers")
    eig = np.linalg.eigvalsh(0.5 * (G + G.T))
    if eig.min() <= 0:
        raise StructureError(f"{field}: must be positive definite (Section 3.3); smallest eigenvalue of its "
                             f"symmetric part is {eig.min():.6g}")
    return G


@dataclasses.dataclass(frozen=True, eq=False)
class Objective:
    """One shape objective (Section 3.2): the coordinates L N R of some nodes follow a reference.

    kind: "position" (Eq. 3.3, error dynamics Eq. 3.8), "velocity" (Eq. 3.19, Eq. 3.20) or
        "acceleration" (Eq. 3.23, Eq. 3.24).
    nodes: the h nodes of interest (R selects them), user numbering; they must be free.
    axes: the j axes of interest, e.g. "xy" (L selects them); velocity and acceleration objectives may also
        use "t" and "r": the tangential and radial directions of each node about the line through
        ``axis_point`` along ``axis_dir`` (default: the x axis), taken at the current state. A velocity
        objective on "t" with target 0 damps twists about the axis that no string torques directly.
    reference: t -> (Ybar, Ybar', Ybar'') of shape (j, h): positions (m) for a position objective,
        velocities (m/s) for a velocity objective, accelerations (m/s^2) for an acceleration one.
    psi, theta: (h, h) gains (Eq. 3.8 right-multiplies E by them): psi the damping, theta the stiffness.
    weight: row weight in the soft program (mode "soft").
    """

    kind: str
    nodes: tuple[int, ...]
    axes: str
    reference: Reference
    psi: np.ndarray
    theta: np.ndarray
    weight: float = 1.0
    axis_point: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(3))
    axis_dir: np.ndarray = dataclasses.field(default_factory=lambda: np.array([1.0, 0.0, 0.0]))

    @classmethod
    def make(cls, kind: str, nodes: Sequence[int], axes: str, reference: Reference, psi: Any = 1.0,
             theta: Any = 1.0, weight: float = 1.0, field: str = "objective", axis_point: Any = (0, 0, 0),
             axis_dir: Any = (1, 0, 0)) -> "Objective":
        """Validated constructor: scalar or diagonal gains are expanded to (h, h)."""
        if kind not in KINDS:
            raise StructureError(f"{field}.kind: unknown '{kind}' (expected one of {', '.join(KINDS)})")
        nodes = tuple(int(v) for v in nodes)
        if not nodes:
            raise StructureError(f"{field}.nodes: needs at least one node")
        if len(set(nodes)) != len(nodes):
            raise StructureError(f"{field}.nodes: a node is listed twice")
        if not axes or any(a not in AXES + FRAME_AXES for a in axes) or len(set(axes)) != len(axes):
            raise StructureError(f"{field}.axes: expected distinct letters from 'xyz' (or 't', 'r'), got {axes!r}")
        if kind == "position" and any(a in FRAME_AXES for a in axes):
            raise StructureError(f"{field}.axes: 't' and 'r' (directions about an axis) are for velocity and "
                                 "acceleration objectives")
        p = np.asarray(axis_point, dtype=float).reshape(-1)
        a = np.asarray(axis_dir, dtype=float).reshape(-1)
        if p.shape != (3,) or a.shape != (3,) or not np.all(np.isfinite(p)) or not np.all(np.isfinite(a)) \
                or np.linalg.norm(a) == 0:
            raise StructureError(f"{field}.axis: expected a point and a nonzero direction, 3 numbers each")
        h = len(nodes)
        psi_m = as_gain(psi, h, f"{field}.psi") if kind != "acceleration" else np.eye(h)
        theta_m = as_gain(theta, h, f"{field}.theta") if kind == "position" else np.eye(h)
        if not (np.isfinite(weight) and weight > 0):
            raise StructureError(f"{field}.weight: must be positive, got {weight}")
        return cls(kind, nodes, axes, reference, psi_m, theta_m, float(weight), p, a / np.linalg.norm(a))

    @property
    def L(self) -> np.ndarray:
        """(j, 3) axis selection (x, y, z axes only)."""
        return np.eye(3)[[AXES.index(a) for a in self.axes]]

    def directions(self, N: np.ndarray) -> np.ndarray:
        """(h, j, 3) the unit direction of each row at the state N: a row is d . n_i (or its rates)."""
        h, j = len(self.nodes), len(self.axes)
        D = np.zeros((h, j, 3))
        rel = N[:, list(self.nodes)].T - self.axis_point  # (h, 3)
        for c, a in enumerate(self.axes):
            if a in AXES:
                D[:, c, AXES.index(a)] = 1.0
                continue
            radial = rel - np.outer(rel @ self.axis_dir, self.axis_dir)
            v = np.cross(self.axis_dir, radial) if a == "t" else radial
            norm = np.linalg.norm(v, axis=1, keepdims=True)
            D[:, c] = np.divide(v, norm, out=np.zeros_like(v), where=norm > 1e-12)
        return D

    def R(self, n: int) -> np.ndarray:
        """(n, h) node selection."""
        R = np.zeros((n, len(self.nodes)))
        R[list(self.nodes), np.arange(len(self.nodes))] = 1.0
        return R

    @property
    def rows(self) -> int:
        """j * h: the rows this objective adds to Gamma."""
        return len(self.axes) * len(self.nodes)

    def row_labels(self, labels: Sequence[str]) -> list[str]:
        """Names of the rows, e.g. "x(n3)", "x'(n3)" for velocity; ordered node by node, axes within."""
        tick = {"position": "", "velocity": "'", "acceleration": "''"}[self.kind]
        return [f"{a}{tick}({labels[i]})" for i in self.nodes for a in self.axes]

    def desired(self, t: float, N: np.ndarray, Nd: np.ndarray, feedforward: bool,
                ref: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None) -> np.ndarray:
        """(j, h) the L N'' R this objective asks for at time t (Eqs. 3.8, 3.20, 3.24); ``ref`` the
        reference's (Y, Y', Y'') at t if already evaluated."""
        idx = list(self.nodes)
        Y, Yd, Ydd = ref if ref is not None else (np.asarray(v, dtype=float) for v in self.reference(t))
        if all(a in AXES for a in self.axes):
            ax = [AXES.index(a) for a in self.axes]
            pos, vel = N[np.ix_(ax, idx)], Nd[np.ix_(ax, idx)]
        else:
            D = self.directions(N)  # (h, j, 3)
            pos = np.einsum("hjd,dh->jh", D, N[:, idx])
            vel = np.einsum("hjd,dh->jh", D, Nd[:, idx])
        if self.kind == "position":
            E = pos - Y
            Ed = vel - (Yd if feedforward else 0.0)
            return (Ydd if feedforward else 0.0) - Ed @ self.psi - E @ self.theta
        if self.kind == "velocity":
            Ev = vel - Y
            return (Yd if feedforward else 0.0) - Ev @ self.psi
        return Y


@dataclasses.dataclass(frozen=True, eq=False)
class ControlSpec:
    """What the controller is asked to do.

    objectives: the shape objectives, stacked in order (Eq. 3.27).
    gamma_min, gamma_max: (alpha,) or scalar bounds on the force densities, N/m (defaults 0 and none).
    cost: "l2" (Eq. 3.28, Clarabel directly), or through cvxpy: "l1", "l2-ref" (||gamma - gamma_ref||_2),
        "max" (the largest gamma).
    feedforward: include the reference's derivatives in the error dynamics (the thesis drops them).
    mode: "exact" (Gamma gamma = mu as constraints, falling back to least squares when infeasible) or
        "soft" (always min sum_rows w ||Gamma gamma - mu||^2 + epsilon ||gamma||^2 within the bounds).
    epsilon: the soft program's (and the fallback's) regularisation, (N/m)^-2 scaled.
    actuation: "gamma" (the strings deliver the commanded force densities) or "rest_length" (the commanded
        gamma is converted to rest lengths by inverting Eq. A.2 and the strings follow their elastic law).
    avoidance: keep the members apart (:class:`~structures.avoidance.Avoidance`: barrier rows on the
        clearance of pairs within a margin, Sec. 5.2.2), or None. Clearance wins over the objectives.
    """

    objectives: tuple[Objective, ...]
    gamma_min: Any = 0.0
    gamma_max: Any = None
    cost: str = "l2"
    gamma_ref: Any = None
    feedforward: bool = True
    mode: str = "exact"
    epsilon: float = 1e-9
    actuation: str = "gamma"
    avoidance: "Avoidance | None" = None

    def __post_init__(self) -> None:
        if not self.objectives:
            raise StructureError("control.objectives: needs at least one objective")
        if self.cost not in COSTS:
            raise StructureError(f"control.cost: unknown '{self.cost}' (expected one of {', '.join(COSTS)})")
        if self.mode not in MODES:
            raise StructureError(f"control.mode: unknown '{self.mode}' (expected one of {', '.join(MODES)})")
        if self.actuation not in ACTUATIONS:
            raise StructureError(f"control.actuation: unknown '{self.actuation}' "
                                 f"(expected one of {', '.join(ACTUATIONS)})")
        if self.cost == "l2-ref" and self.gamma_ref is None:
            raise StructureError("control.gamma_ref: required by cost 'l2-ref'")
        if not (np.isfinite(self.epsilon) and self.epsilon > 0):
            raise StructureError(f"control.epsilon: must be positive, got {self.epsilon}")
        if self.avoidance is not None and self.cost != "l2":
            raise StructureError(f"control.avoidance: needs cost 'l2' (the barrier rows join Eq. 3.28's program), "
                                 f"got cost '{self.cost}'")

    def bounds(self, alpha: int) -> tuple[np.ndarray, np.ndarray | None]:
        """(gamma_min (alpha,), gamma_max (alpha,) or None), validated."""
        lo = np.broadcast_to(np.asarray(self.gamma_min, dtype=float), (alpha,)).copy()
        hi = None if self.gamma_max is None else np.broadcast_to(np.asarray(self.gamma_max, float), (alpha,)).copy()
        if not np.all(np.isfinite(lo)):
            raise StructureError("control.bounds.gamma_min: must be finite")
        if hi is not None:
            bad = np.flatnonzero(~(hi >= lo))
            if len(bad):
                raise StructureError(f"control.bounds.gamma_max: strings[{bad[0]}]: {hi[bad[0]]} is below "
                                     f"gamma_min {lo[bad[0]]}")
        return lo, hi

    @property
    def rows(self) -> int:
        return sum(o.rows for o in self.objectives)


# ---------------------------------------------------------------------------------------------- affine map
@dataclasses.dataclass(frozen=True)
class AffineMap:
    """N'' = a0 + sum_j gamma_j A[j] at one state, on the nodes ``nodes``.

    a0: (3, h) m/s^2; A: (alpha, 3, h) m/s^2 per N/m; lam0 (beta_a,): the bar force densities of the active
    bars at gamma = 0 (lambda = lam0 + Lambda gamma, Eq. 3.10 made exact).
    """

    nodes: np.ndarray
    a0: np.ndarray
    A: np.ndarray
    lam0: np.ndarray

    def accelerations(self, gamma: np.ndarray) -> np.ndarray:
        """(3, h) N'' on the nodes for force densities gamma (alpha,)."""
        return self.a0 + np.einsum("j,jdh->dh", gamma, self.A)


class _Operators:
    """The state-independent matrices of the affine map, made once per structure and load."""

    def __init__(self, dyn: Dynamics):
        s = dyn.structure
        free = s.free
        self.act = s.active_bars
        Minv = np.zeros((s.n, s.n))
        if len(free):
            Minv[np.ix_(free, free)] = np.linalg.inv(s.M[np.ix_(free, free)])
        self.Minv = Minv
        Cb = s.Cb[self.act]
        self.e0, self.e1 = s.bars[self.act, 0], s.bars[self.act, 1]
        self.s0, self.s1 = s.strings[:, 0], s.strings[:, 1]
        self.H = Cb @ Minv  # (beta_a, n)   Cb_f M^-1
        self.G = self.H @ Cb.T  # (beta_a, beta_a)
        self.Q = self.H @ s.Cs.T  # (beta_a, alpha)  Cb M^-1 Cs^T
        self.Ds = -s.Cs @ Minv  # (alpha, n)
        self.Y0 = dyn.W @ Minv  # (3, n) the motion the loads alone cause
        self.Y0b = self.Y0 @ Cb.T  # (3, beta_a)
        self._restricted: dict[bytes, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}

    def restricted(self, nodes: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """H (beta_a, h), Ds (alpha, h), Y0 (3, h) on ``nodes``, made once per node set."""
        key = np.asarray(nodes, dtype=np.int64).tobytes()
        if key not in self._restricted:
            idx = np.asarray(nodes, dtype=np.int64)
            self._restricted[key] = (np.ascontiguousarray(self.H[:, idx]), np.ascontiguousarray(self.Ds[:, idx]),
                                     np.ascontiguousarray(self.Y0[:, idx]))
        return self._restricted[key]


def affine_map(ops: _Operators, N: np.ndarray, Nd: np.ndarray, nodes: np.ndarray,
               dims: Sequence[int] = (0, 1, 2)) -> AffineMap:
    """The exact affine dependence of N'' on gamma at (N, N'), restricted to ``nodes`` and to the
    coordinates ``dims`` (0 = x, 1 = y, 2 = z; the others are left zero) (see the module doc)."""
    H, Ds, Y0 = ops.restricted(nodes)
    B = N[:, ops.e1] - N[:, ops.e0]
    S = N[:, ops.s1] - N[:, ops.s0]
    alpha, h = S.shape[1], len(nodes)
    A_out = np.zeros((alpha, 3, h))
    for d in dims:
        A_out[:, d, :] = S[d][:, None] * Ds  # s_j (x) Ds_j: the string's own pull
    if len(ops.act):
        Bd = Nd[:, ops.e1] - Nd[:, ops.e0]
        A = (B.T @ B) * ops.G
        r0 = -np.einsum("di,di->i", Bd, Bd) - np.einsum("di,di->i", B, ops.Y0b)
        Rg = (B.T @ S) * ops.Q  # (beta_a, alpha): r(gamma) = r0 + Rg gamma
        try:
            factor = sla.cho_factor(A, check_finite=False)

            def solve(X: np.ndarray) -> np.ndarray:
                return sla.cho_solve(factor, X, check_finite=False)
        except np.linalg.LinAlgError:
            def solve(X: np.ndarray) -> np.ndarray:
                return np.linalg.lstsq(A, X, rcond=None)[0]
        # The bar part of a_j on the nodes is sum_i B[d, i] Lam[i, j] H[i, :] with Lam = A^-1 Rg. A is
        # symmetric, so it is also Rg^T A^-1 (diag(B[d]) H): solve for whichever has fewer columns.
        BH = [B[d][:, None] * H for d in dims]
        if len(dims) * h < alpha:
            sol = solve(np.column_stack([r0] + BH))
            lam0 = sol[:, 0]
            for k, d in enumerate(dims):
                A_out[:, d, :] += Rg.T @ sol[:, 1 + k * h:1 + (k + 1) * h]
        else:
            sol = solve(np.column_stack([r0, Rg]))
            lam0, Lam = sol[:, 0], sol[:, 1:]
            for k, d in enumerate(dims):
                A_out[:, d, :] += Lam.T @ BH[k]
        a0 = Y0 + B @ (lam0[:, None] * H)
    else:
        lam0 = np.zeros(0)
        a0 = Y0.copy()
    return AffineMap(np.asarray(nodes), a0, A_out, lam0)


# ---------------------------------------------------------------------------------------------- solver
@dataclasses.dataclass
class ControlStep:
    """The controller's answer at one step.

    gamma (alpha,) N/m; residual ||Gamma gamma - mu||_2 (m/s^2); status "solved", "fallback" (the
    constraints had no solution within the bounds: nearest achievable gamma) or "soft"; solver_status as
    the solver reported it; assemble_ms, solve_ms wall times (solve_ms includes the barrier rows);
    avoidance: what the clearance barrier did (None without avoidance or with no pair within the margin).
    """

    gamma: np.ndarray
    residual: float
    status: str
    solver_status: str
    assemble_ms: float
    solve_ms: float
    Gamma: np.ndarray
    mu: np.ndarray
    avoidance: "AvoidanceStep | None" = None


@dataclasses.dataclass(frozen=True)
class AvoidanceStep:
    """What the clearance barrier did at one step (:class:`~structures.avoidance.Barrier` rows).

    barrier: the rows; binding: (k,) bool, the rows the answer holds at equality (they shaped gamma);
    yielded: the objectives were given up (in part) so that the clearance holds — "clearance wins";
    lost: not even the clearance could be kept within the tension bounds (the answer ignores the rows).
    """

    barrier: Barrier
    binding: np.ndarray
    yielded: bool = False
    lost: bool = False


def _dense_csc(rows: int, cols: int, extra: Sequence[tuple[int, int, float]] = ()) -> sparse.csc_matrix:
    """A csc matrix whose first ``rows`` rows are a dense block (explicit zeros kept, so Clarabel can be
    updated in place) plus single entries (row, col, value)."""
    by_col: list[list[tuple[int, float]]] = [[(r, 0.0) for r in range(rows)] for _ in range(cols)]
    for r, c, v in extra:
        by_col[c].append((r, v))
    indptr, indices, data = [0], [], []
    height = rows
    for col in by_col:
        for r, v in col:
            indices.append(r)
            data.append(v)
            height = max(height, r + 1)
        indptr.append(len(indices))
    return sparse.csc_matrix((np.array(data), np.array(indices), np.array(indptr)), shape=(height, cols))


class _ClarabelQP:
    """min 1/2 x^T P x + q^T x  s.t.  C x = d (m rows, optional), lo <= x (<= hi), built once, updated.

    P is dense (upper triangle stored) or the identity; C dense. Data updates keep the sparsity pattern,
    so the factorisation's symbolic part is reused (presolve off, structural zeros kept).
    """

    def __init__(self, n: int, m: int, lo: np.ndarray, hi: np.ndarray | None, dense_P: bool):
        self.n, self.m, self.dense_P = n, m, dense_P
        extra = [(m + j, j, -1.0) for j in range(n)]
        if hi is not None:
            extra += [(m + n + j, j, 1.0) for j in range(n)]
        self.A = _dense_csc(m, n, extra)
        self.b = np.concatenate([np.zeros(m), -lo] + ([hi] if hi is not None else []))
        if dense_P:  # the full upper triangle, column by column (csc order)
            self._pc = np.repeat(np.arange(n), np.arange(1, n + 1))
            self._pr = np.concatenate([np.arange(c + 1) for c in range(n)])
            indptr = np.concatenate([[0], np.cumsum(np.arange(1, n + 1))])
            self.P = sparse.csc_matrix((np.zeros(len(self._pr)), self._pr, indptr), shape=(n, n))
        else:
            self.P = sparse.identity(n, format="csc")
        cones = ([clarabel.ZeroConeT(m)] if m else []) + [clarabel.NonnegativeConeT(len(self.b) - m)]
        st = clarabel.DefaultSettings()
        st.verbose = False
        st.presolve_enable = False
        st.input_sparse_dropzeros = False
        st.tol_feas = 1e-10
        st.tol_gap_abs = 1e-10
        st.tol_gap_rel = 1e-10
        st.max_iter = 100
        self._cones, self._settings = cones, st
        self._data_per_col = m + 1 + (1 if hi is not None else 0)
        self.solver: Any = None

    def solve(self, C: np.ndarray | None, d: np.ndarray | None, P: np.ndarray | None,
              q: np.ndarray) -> tuple[np.ndarray, str]:
        n, m = self.n, self.m
        data = self.A.data.reshape(n, self._data_per_col)
        if m:
            data[:, :m] = C.T
            self.b[:m] = d
        if self.dense_P:
            self.P.data[:] = P[self._pr, self._pc]
        if self.solver is None:
            self.solver = clarabel.DefaultSolver(self.P, q, self.A, self.b, self._cones, self._settings)
        else:
            kw: dict[str, Any] = {"q": q, "A": self.A.data, "b": self.b}
            if self.dense_P:
                kw["P"] = self.P.data
            self.solver.update(**kw)
        sol = self.solver.solve()
        return np.array(sol.x), str(sol.status)


def projection_l2(C: np.ndarray, d: np.ndarray, lo: np.ndarray, hi: np.ndarray | None, y: np.ndarray,
                  tol: float = 1e-10, max_iter: int = 30) -> tuple[np.ndarray, np.ndarray, bool]:
    """min 1/2 ||x||^2 s.t. C x = d, lo <= x <= hi (Eq. 3.28) by a regularised semismooth Newton method on
    its dual.

    The minimiser is x = clip(C^T y, lo, hi) for the multiplier y (m,) that minimises the convex dual
    objective theta(y) = v.x - 1/2 ||x||^2 - d.y (v = C^T y), whose gradient is F(y) = C x(y) - d; that x
    meets the KKT conditions exactly (its bound multipliers x - C^T y have the right signs by construction),
    so F(y) = 0 certifies optimality. Newton steps use J = C_F C_F^T over the strings strictly inside their
    bounds plus a Levenberg-Marquardt term (tr J / m) min(1, ||F|| / scale) NEWTON_LM I that vanishes as F
    does (J + that is positive definite, so the step descends theta). Without it a free set whose columns
    lose rank (the arm's first step: rank 15 of Gamma's 21) gives steps of 1e13 along J's null directions,
    and the method cycles between two free sets until it runs out of iterations. A step is taken whole
    when it cuts ||F|| by NEWTON_FAST; otherwise it backtracks to Armijo's decrease of theta (||F|| is no
    merit function for a piecewise-linear F: it may rise along every descent direction of theta). Warm-
    started from the previous step's y it takes one step or two. Returns (x, y, converged)."""
    scale = max(1.0, float(np.abs(d).max(initial=0.0)))
    m = len(d)
    eye = np.eye(m)

    def evaluate(y: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
        v = C.T @ y
        x = np.maximum(v, lo) if hi is None else np.clip(v, lo, hi)
        return v, x, C @ x - d, float(v @ x - 0.5 * (x @ x) - d @ y)

    v, x, F, theta = evaluate(y)
    nF = float(np.linalg.norm(F))
    for _ in range(max_iter):
        if nF <= tol * scale:
            return x, y, True
        free = (v > lo) if hi is None else ((v > lo) & (v < hi))
        CF = C[:, free]
        J = CF @ CF.T
        J += ((1e-13 + NEWTON_LM * min(1.0, nF / scale)) * max(1.0, float(np.trace(J)) / m)) * eye
        step = np.linalg.solve(J, -F)
        slope = float(F @ step)  # < 0: J is positive definite
        t = 1.0
        for _ in range(40):
            vn, xn, Fn, theta_n = evaluate(y + t * step)
            nFn = float(np.linalg.norm(Fn))
            if (t == 1.0 and nFn <= NEWTON_FAST * nF) or theta_n <= theta + 1e-4 * t * slope:
                break
            t *= 0.5
        y, v, x, F, theta, nF = y + t * step, vn, xn, Fn, theta_n, nFn
    return x, y, nF <= tol * scale


def bounded_least_squares(C: np.ndarray, d: np.ndarray, w: np.ndarray, eps: float, lo: np.ndarray,
                          hi: np.ndarray | None, x0: np.ndarray | None = None, tol: float = 1e-10,
                          max_iter: int = 200) -> tuple[np.ndarray, bool]:
    """min sum_r w_r (C x - d)_r^2 + eps ||x||^2 s.t. lo <= x <= hi: the soft program, by a primal active-set
    method warm-started at ``x0`` (clipped into the box; e.g. the previous step's answer).

    Every iterate stays in the box. With the working set held at its bounds, the free strings solve the
    normal equations, which the push-through identity turns into an m x m system (m rows, usually far fewer
    than the strings): x_F = C_F^T (W C_F C_F^T + eps I)^-1 W (d - C_A x_A). A step that would leave the box
    stops at the first bound (which joins the set); at a stationary point the string whose bound multiplier
    (the gradient lam = C^T W (C x - d) + eps x) has the wrong sign leaves the set. The program is strictly
    convex, so this ends at its minimiser, certified by the KKT conditions. Returns (x, converged).
    """
    m, n = C.shape
    hi_v = np.full(n, np.inf) if hi is None else hi
    x = np.clip(np.zeros(n) if x0 is None else x0, lo, hi_v)
    scale = max(1.0, float(np.abs(C).max(initial=0.0)) ** 2 * max(1.0, float(np.abs(x).max(initial=0.0))),
                float(np.abs(d).max(initial=0.0)))
    at_lo = x <= lo
    at_hi = (x >= hi_v) & ~at_lo
    for _ in range(max_iter):
        fixed = at_lo | at_hi
        free = ~fixed
        target = x.copy()
        if free.any():
            CF = C[:, free]
            K = w[:, None] * (CF @ CF.T)
            K[np.diag_indices(m)] += eps
            target[free] = CF.T @ np.linalg.solve(K, w * (d - C[:, fixed] @ x[fixed]))
        p = target - x
        # ratio test: the largest step in [0, 1] keeping lo <= x + t p <= hi
        with np.errstate(divide="ignore", invalid="ignore"):
            t_lo = np.where(free & (p < 0), (lo - x) / p, np.inf)
            t_hi = np.where(free & (p > 0), (hi_v - x) / p, np.inf)
        t_all = np.minimum(t_lo, t_hi)
        j = int(np.argmin(t_all))
        if t_all[j] < 1.0:
            x = x + max(t_all[j], 0.0) * p
            if t_lo[j] <= t_hi[j]:
                x[j], at_lo[j] = lo[j], True
            else:
                x[j], at_hi[j] = hi_v[j], True
            continue
        x = target
        lam = C.T @ (w * (C @ x - d)) + eps * x
        wrong = np.where(at_lo, -lam, 0.0) + np.where(at_hi, lam, 0.0)  # > 0: the bound should be released
        j = int(np.argmax(wrong))
        if wrong[j] <= tol * scale:
            return x, True
        at_lo[j] = at_hi[j] = False
    return x, False


class Controller:
    """The per-step convex program of Eq. 3.28 for one structure, spec and load, built once.

    ``step(t, N, Nd)`` assembles Gamma and mu from the exact affine map and returns a :class:`ControlStep`.
    """

    def __init__(self, dyn: Dynamics, spec: ControlSpec):
        s = dyn.structure
        self.dyn, self.spec, self.structure = dyn, spec, s
        for k, o in enumerate(spec.objectives):
            for i in o.nodes:
                if not 0 <= i < s.n:
                    raise StructureError(f"control.objectives[{k}].nodes: {out_of_range(i, s.n)}")
                if s.pinned_mask[i]:
                    raise StructureError(f"control.objectives[{k}].nodes: {node_ref(i, s.labels)} is pinned and "
                                         "cannot be moved")
        if s.alpha == 0:
            raise StructureError("control: the structure has no strings to actuate")
        self.ops = _Operators(dyn)
        self.nodes = np.array(sorted({i for o in spec.objectives for i in o.nodes}), dtype=np.int64)
        self._col = {int(i): c for c, i in enumerate(self.nodes)}
        self.lo, self.hi = spec.bounds(s.alpha)
        self.m = spec.rows
        letters = {a for o in spec.objectives for a in o.axes}
        self._gather: tuple[np.ndarray, np.ndarray] | None = None
        if not letters & set(FRAME_AXES):
            dim_idx = [AXES.index(a) for o in spec.objectives for i in o.nodes for a in o.axes]
            col_idx = [self._col[i] for o in spec.objectives for i in o.nodes for a in o.axes]
            self._gather = (np.array(dim_idx), np.array(col_idx))
        self._dims = (0, 1, 2) if letters & set(FRAME_AXES) else tuple(sorted(AXES.index(a) for a in letters))
        self.weights = np.concatenate([np.full(o.rows, o.weight) for o in spec.objectives])
        self._cvx: Any = None
        self._ref_times: np.ndarray | None = None  # references evaluated on the run's grid (precompute)
        self._ref_cache: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
        self._y = np.zeros(0)  # the dual multiplier of the last solved step (warm start)
        self._newton_fails = False  # the next step's Newton is known not to converge (skip_newton)
        #: the members as capsules (built once) when the spec keeps them apart
        self.member_pairs = None if spec.avoidance is None else spec.avoidance.clearance.pairs(s)
        self._yielding = False  # the last step kept clear by giving up objectives (clearance won)
        self._barrier_x = np.zeros(0)  # the barrier program's last answer (warm start)
        self._soft_x = np.zeros(0)  # the soft program's last answer (warm start)
        if spec.actuation == "rest_length":
            bad = np.flatnonzero(s.stiffness <= 0)
            if len(bad):
                raise StructureError(f"control.actuation: strings[{bad[0]}] has no stiffness, so it cannot be "
                                     "driven through its rest length")

    @functools.cached_property
    def _exact(self) -> _ClarabelQP:
        """Clarabel on Eq. 3.28, built when a step first needs it (a run whose every step Newton answers
        never does: 0.6 ms a controller, with the soft one)."""
        return _ClarabelQP(self.structure.alpha, self.m, self.lo, self.hi, dense_P=False)

    @functools.cached_property
    def _soft(self) -> _ClarabelQP:
        """Clarabel on the soft program, built when the active set first cannot certify its answer."""
        return _ClarabelQP(self.structure.alpha, 0, self.lo, self.hi, dense_P=True)

    def affine(self, N: np.ndarray, Nd: np.ndarray, nodes: np.ndarray | None = None) -> AffineMap:
        """The exact affine map N'' = a0 + A gamma at (N, N') on ``nodes`` (default: the objectives', on the
        coordinates they use; given nodes get all three)."""
        if nodes is None:
            return affine_map(self.ops, N, Nd, self.nodes, self._dims)
        return affine_map(self.ops, N, Nd, np.asarray(nodes))

    def assemble(self, t: float, N: np.ndarray, Nd: np.ndarray,
                 am: AffineMap | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Gamma (m, alpha) and mu (m,) of Eq. 3.27 at time t; rows node by node, axes within (Eq. 3.17).
        ``am``: the affine map at (N, N') on the objectives' nodes when already made."""
        am = self.affine(N, Nd) if am is None else am
        cols = self.columns(np.concatenate([am.a0[None], am.A]), N)  # a0 and every a_j in one gather
        return cols[:, 1:], self.desired(t, N, Nd) - cols[:, 0]

    def columns(self, A: np.ndarray, N: np.ndarray) -> np.ndarray:
        """(m, k) the objective rows of k acceleration patterns A (k, 3, h) on the objectives' nodes at the
        state N: L A R (or the rows' directions applied to A) stacked node by node, axes within."""
        if self._gather is not None:  # x/y/z rows only: one fancy index (rows node by node, axes within)
            return A[:, self._gather[0], self._gather[1]].T
        out = []
        for o in self.spec.objectives:
            cols = [self._col[i] for i in o.nodes]
            if all(a in AXES for a in o.axes):
                ax = [AXES.index(a) for a in o.axes]
                out.append(A[:, ax][:, :, cols].transpose(2, 1, 0).reshape(-1, A.shape[0]))
            else:
                out.append(np.einsum("hjd,kdh->hjk", o.directions(N), A[:, :, cols]).reshape(-1, A.shape[0]))
        return np.vstack(out)

    def desired(self, t: float, N: np.ndarray, Nd: np.ndarray) -> np.ndarray:
        """(m,) the L N'' R the objectives ask for at time t, stacked like :meth:`columns`."""
        return np.concatenate([o.desired(t, N, Nd, self.spec.feedforward, self._reference(k, o, t)).T.reshape(-1)
                               for k, o in enumerate(self.spec.objectives)])

    def precompute(self, times: np.ndarray) -> None:
        """Evaluate the references once on the run's time grid (s); later calls at those times look them up.
        References with a vectorised ``sample(ts)`` (those of structures.trajectories) use it."""
        times = np.asarray(times, dtype=float)
        cache = []
        for o in self.spec.objectives:
            if hasattr(o.reference, "sample"):
                Y, Yd, Ydd = (np.asarray(v, dtype=float) for v in o.reference.sample(times))
            else:
                vals = [tuple(np.asarray(v, dtype=float) for v in o.reference(t)) for t in times]
                Y, Yd, Ydd = (np.array([v[i] for v in vals]) for i in range(3))
            cache.append((Y, Yd, Ydd))
        self._ref_times, self._ref_cache = times, cache

    def _reference(self, k: int, o: Objective, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        times = self._ref_times
        if times is not None and len(times):
            i = int(round((t - times[0]) / (times[1] - times[0]))) if len(times) > 1 else 0
            if 0 <= i < len(times) and abs(times[i] - t) <= 1e-12 * max(1.0, abs(t)):
                Y, Yd, Ydd = self._ref_cache[k]
                return Y[i], Yd[i], Ydd[i]
        return None

    def reference_nodes(self, t: float) -> np.ndarray:
        """(3, n) the position objectives' targets Ybar(t) in node-matrix form, m; NaN elsewhere."""
        out = np.full((3, self.structure.n), np.nan)
        for k, o in enumerate(self.spec.objectives):
            if o.kind != "position":
                continue
            ref = self._reference(k, o, t)
            Y = ref[0] if ref is not None else np.asarray(o.reference(t)[0], dtype=float)
            for c, a in enumerate(o.axes):
                out[AXES.index(a), list(o.nodes)] = Y[c]
        return out

    # -- what structures.fastloop packs (the compiled loop runs the same laws on these) --------------------
    def row_coordinates(self) -> tuple[np.ndarray, np.ndarray] | None:
        """(coordinate 0/1/2 (m,), column in :attr:`nodes` (m,)) of each row of Gamma, or None when a row is
        a direction about an axis ('t', 'r': it depends on the state)."""
        return self._gather

    def tabulated_references(self) -> tuple[np.ndarray | None, list[tuple[np.ndarray, np.ndarray, np.ndarray]]]:
        """(times (T,) s or None, per objective (Ybar, Ybar', Ybar'') each (T, j, h)): the references
        :meth:`precompute` evaluated on the run's grid."""
        return self._ref_times, self._ref_cache

    @property
    def warm_start(self) -> np.ndarray:
        """(m,) the dual multiplier of the last solved step (empty before the first): Newton's warm start."""
        return self._y

    @warm_start.setter
    def warm_start(self, y: np.ndarray) -> None:
        self._y = y

    def skip_newton(self) -> None:
        """The next step's semismooth Newton solve is known not to converge (the compiled loop ran it out of
        iterations at that state from the same warm start, and :attr:`warm_start` holds its last iterate, as
        a failed solve leaves it): that step goes to Clarabel at once."""
        self._newton_fails = True

    def row_labels(self) -> list[str]:
        """(m,) names of the rows of Gamma, e.g. "x(n3)"."""
        return [lab for o in self.spec.objectives for lab in o.row_labels(self.structure.labels)]

    def step(self, t: float, N: np.ndarray, Nd: np.ndarray) -> ControlStep:
        """The answer at time t and state (N, N'). With avoidance and pairs near, one affine map on the
        objectives' and the pairs' nodes (all three axes) serves Gamma, mu and the barrier rows; the
        barrier's time counts in assemble_ms, its programs in solve_ms."""
        t0 = time.perf_counter()
        close = None if self.member_pairs is None else near(self.member_pairs, self.spec.avoidance, N, Nd)
        if close is None or not len(close.nodes):
            self._yielding = False
            Gamma, mu = self.assemble(t, N, Nd)
            t1 = time.perf_counter()
            gamma, status, solver_status = self.solve(Gamma, mu)
            avoid = None
        else:
            union = np.union1d(self.nodes, close.nodes)
            am = affine_map(self.ops, N, Nd, union)
            obj, rows = np.searchsorted(union, self.nodes), np.searchsorted(union, close.nodes)
            Gamma, mu = self.assemble(t, N, Nd, AffineMap(self.nodes, am.a0[:, obj], am.A[:, :, obj], am.lam0))
            bar = barrier(self.member_pairs, self.spec.avoidance, N, Nd,
                          lambda nodes: (am.a0[:, rows], am.A[:, :, rows]), close)
            t1 = time.perf_counter()
            gamma, status, solver_status, avoid = self._keep_clear(Gamma, mu, bar)
        t2 = time.perf_counter()
        res = float(np.linalg.norm(Gamma @ gamma - mu))
        return ControlStep(gamma, res, status, solver_status, (t1 - t0) * 1e3, (t2 - t1) * 1e3, Gamma, mu, avoid)

    def solve(self, Gamma: np.ndarray, mu: np.ndarray) -> tuple[np.ndarray, str, str]:
        """gamma for Gamma gamma = mu by the spec's cost and mode; (gamma, status, solver status)."""
        spec = self.spec
        if spec.mode == "soft":
            g, st = self._soft_solve(Gamma, mu)
            return g, "soft", st
        if spec.cost == "l2":
            # semismooth Newton on the dual, warm-started (its answer is KKT-certified); Clarabel otherwise
            st = "newton"
            if self._newton_fails:  # the compiled loop's Newton ran out of iterations here, from this warm start
                self._newton_fails, ok = False, False
            else:
                g, self._y, ok = self._newton(Gamma, mu)
            if not ok:
                g, st = self._exact.solve(Gamma, mu, None, np.zeros(len(self.lo)))
                ok = st == "Solved"
                if ok:
                    g = self._polish(Gamma, mu, g)
                    ok = np.linalg.norm(Gamma @ g - mu) <= 1e-8 * max(1.0, np.linalg.norm(mu))
        else:
            g, st = self._cvxpy_solve(Gamma, mu)
            ok = st in ("optimal", "optimal_inaccurate") and g is not None
            if ok:
                ok = np.linalg.norm(Gamma @ g - mu) <= 1e-6 * max(1.0, np.linalg.norm(mu))
        if ok:
            return self._clip(g), "solved", st
        g, st2 = self._soft_solve(Gamma, mu)
        return g, "fallback", f"{st}; fallback {st2}"

    def _newton(self, Gamma: np.ndarray, mu: np.ndarray) -> tuple[np.ndarray, np.ndarray, bool]:
        """Eq. 3.28 by the semismooth Newton method on its dual (:func:`projection_l2`) from the last step's
        multiplier (cold start: the multiplier of the bound-free least-norm solution); (gamma, multiplier,
        converged). The caller keeps the multiplier as the next warm start when it wants to."""
        if len(self._y) != len(mu):
            self._y = np.linalg.lstsq(Gamma @ Gamma.T, mu, rcond=1e-12)[0]
        return projection_l2(Gamma, mu, self.lo, self.hi, self._y)

    # -- the clearance barrier (Sec. 5.2.2) ----------------------------------------------------------------
    def _keep_clear(self, Gamma: np.ndarray, mu: np.ndarray,
                    bar: Barrier) -> tuple[np.ndarray, str, str, AvoidanceStep]:
        """The answer with the barrier rows G gamma >= g. Exact mode: Eq. 3.28 (semismooth Newton), kept
        when it keeps the rows; else Eq. 3.28 with the rows (an active set over them); when objectives and
        clearance cannot both hold — and in soft mode — the soft program with the rows as constraints:
        clearance wins. While it wins (rows binding), the next steps go to the soft program at once (the
        exact program failing first would cost a Newton solve that does not converge)."""
        tol = self._barrier_tol(bar)
        none = np.zeros(bar.rows, bool)
        if self.spec.mode == "exact" and not self._yielding:
            g, y, ok = self._newton(Gamma, mu)
            if ok:
                self._y = y
                g = self._clip(g)
                if np.all(bar.slack(g) >= -tol):
                    return g, "solved", "newton", AvoidanceStep(bar, none)
                kept = self._exact_with_barrier(Gamma, mu, bar, g, tol)
                if kept is not None:
                    x, binding = kept
                    return x, "solved", f"newton; barrier {int(binding.sum())} rows", AvoidanceStep(bar, binding)
        elif self.spec.mode == "soft" and not self._yielding:
            g, st = self._soft_solve(Gamma, mu)
            if np.all(bar.slack(g) >= -tol):
                return g, "soft", st, AvoidanceStep(bar, none)
        kind = "soft" if self.spec.mode == "soft" else "fallback"
        x, st = self._soft_with_barrier(Gamma, mu, bar)
        if x is None:  # the rows conflict with the tension bounds: the clearance cannot be kept
            self._yielding = False
            g, status, st2 = self.solve(Gamma, mu)
            return g, status, f"{st2}; barrier infeasible ({st})", AvoidanceStep(bar, none, lost=True)
        binding = bar.slack(x) <= tol
        self._yielding = bool(binding.any())
        return x, kind, f"barrier {st}", AvoidanceStep(bar, binding, yielded=self._yielding)

    def _barrier_tol(self, bar: Barrier) -> float:
        """m/s^2: how far a row may fall short and still count as kept (round-off of G gamma)."""
        return 1e-9 * max(1.0, float(np.abs(bar.g).max(initial=0.0)))

    def _exact_with_barrier(self, Gamma: np.ndarray, mu: np.ndarray, bar: Barrier, plain: np.ndarray,
                            tol: float) -> tuple[np.ndarray, np.ndarray] | None:
        """min ||gamma|| s.t. Gamma gamma = mu, G gamma >= g, bounds (Eq. 3.28 with the barrier rows), by an
        active set over the rows: the rows held at equality join Gamma in the semismooth Newton solve
        (:func:`projection_l2`), whose multipliers of the held rows must be >= 0 (x = clip(Gamma^T y +
        G_A^T z), z >= 0), while the rows left out must hold. Returns (gamma, binding rows) or None when the
        equalities and the rows have no common solution within the bounds (or the set does not settle)."""
        m = len(mu)
        held = bar.slack(plain) < -tol  # start from the rows the plain answer breaks
        y = np.concatenate([self._y, np.zeros(int(held.sum()))]) if len(self._y) == m else None
        for _ in range(2 * bar.rows + 4):
            C = np.vstack([Gamma, bar.G[held]])
            d = np.concatenate([mu, bar.g[held]])
            if y is None or len(y) != len(d):
                y = np.linalg.lstsq(C @ C.T, d, rcond=1e-12)[0]
            x, y, ok = projection_l2(C, d, self.lo, self.hi, y)
            if not ok:
                return None
            z = y[m:]
            slack = bar.slack(x)
            idx = np.flatnonzero(held)
            if len(z) and z.min() < -tol:  # a held row pulls the wrong way: let it go
                held[idx[int(np.argmin(z))]] = False
                y = np.delete(y, m + int(np.argmin(z)))
                continue
            short = np.flatnonzero(~held & (slack < -tol))
            if len(short):
                k = short[int(np.argmin(slack[short]))]
                held[k] = True
                pos = m + int(np.searchsorted(idx, k))
                y = np.insert(y, pos, 0.0)
                continue
            return self._clip(x), held
        return None

    def _soft_with_barrier(self, Gamma: np.ndarray, mu: np.ndarray,
                           bar: Barrier) -> tuple[np.ndarray | None, str]:
        """min sum w (Gamma gamma - mu)^2 + eps ||gamma||^2 s.t. G gamma >= g and the bounds: the objectives
        as well as the clearance allows, by DAQP (a dual active-set method for small dense strictly convex
        programs). None when the program has no solution (the rows conflict with the bounds)."""
        eps = self.spec.epsilon * max(1.0, float(np.abs(Gamma).max()) ** 2)
        w = self.weights[:, None]
        H = 2.0 * (Gamma.T @ (w * Gamma) + eps * np.eye(Gamma.shape[1]))
        f = -2.0 * Gamma.T @ (self.weights * mu)
        hi = np.full(len(self.lo), 1e30) if self.hi is None else self.hi
        upper = np.concatenate([hi, np.full(bar.rows, 1e30)])  # bounds first (DAQP's simple bounds), then rows
        lower = np.concatenate([self.lo, bar.g])
        warm = {"primal_start": self._barrier_x} if len(self._barrier_x) == len(self.lo) else {}
        x, _, flag, _ = daqp.solve(H, f, np.ascontiguousarray(bar.G), upper, lower,
                                   primal_tol=self._barrier_tol(bar) * 1e-2, **warm)
        if flag != 1 or not np.all(np.isfinite(x)):
            return None, f"daqp exit {flag}"
        self._barrier_x = np.asarray(x, dtype=float)  # the next step's warm start (its active set)
        return self._clip(self._barrier_x), "daqp"

    def _clip(self, g: np.ndarray) -> np.ndarray:
        g = np.maximum(g, self.lo)
        return g if self.hi is None else np.minimum(g, self.hi)

    def _polish(self, Gamma: np.ndarray, mu: np.ndarray, g: np.ndarray) -> np.ndarray:
        """Refine the interior-point answer on its active set: strings at a bound stay there, the others
        take the least-norm solution of the equalities (the KKT point of Eq. 3.28 with that active set)."""
        tol = 1e-7 * max(1.0, float(np.abs(g).max()))
        at_lo = g - self.lo <= tol
        at_hi = np.zeros_like(at_lo) if self.hi is None else (self.hi - g <= tol)
        fixed = at_lo | at_hi
        gf = np.where(at_lo, self.lo, g)
        if self.hi is not None:
            gf = np.where(at_hi, self.hi, gf)
        free = ~fixed
        if not free.any():
            return gf
        rhs = mu - Gamma[:, fixed] @ gf[fixed]
        x = np.linalg.lstsq(Gamma[:, free], rhs, rcond=1e-13)[0]
        out = gf.copy()
        out[free] = x
        if np.all(out >= self.lo - 1e-12) and (self.hi is None or np.all(out <= self.hi + 1e-12)) and \
                np.linalg.norm(Gamma @ out - mu) <= np.linalg.norm(Gamma @ g - mu):
            return self._clip(out)
        return g

    def _soft_solve(self, Gamma: np.ndarray, mu: np.ndarray) -> tuple[np.ndarray, str]:
        """min sum w (Gamma gamma - mu)^2 + eps ||gamma||^2 within the bounds (the fallback / soft mode):
        the warm-started active set first, Clarabel when it cannot certify its answer."""
        eps = self.spec.epsilon * max(1.0, float(np.abs(Gamma).max()) ** 2)
        x0 = self._soft_x if len(self._soft_x) == Gamma.shape[1] else None
        g, ok = bounded_least_squares(Gamma, mu, self.weights, eps, self.lo, self.hi, x0)
        if ok:
            self._soft_x = g
            return self._clip(g), "active set"
        w = self.weights[:, None]
        P = 2.0 * (Gamma.T @ (w * Gamma) + eps * np.eye(Gamma.shape[1]))
        q = -2.0 * Gamma.T @ (self.weights * mu)
        g, st = self._soft.solve(None, None, P, q)
        if st not in ("Solved", "AlmostSolved"):
            g = np.linalg.lstsq(Gamma, mu, rcond=None)[0]
        return self._clip(g), st

    def _cvxpy_solve(self, Gamma: np.ndarray, mu: np.ndarray) -> tuple[np.ndarray | None, str]:
        """The other costs, through a parameterised cvxpy problem built once (DPP)."""
        import cvxpy as cp

        if self._cvx is None:
            a = self.structure.alpha
            x = cp.Variable(a)
            Gp = cp.Parameter((self.m, a))
            mp = cp.Parameter(self.m)
            cost = {"l1": cp.norm1(x), "max": cp.max(x),
                    "l2-ref": cp.norm2(x - np.broadcast_to(np.asarray(self.spec.gamma_ref, float), (a,)))}
            cons = [Gp @ x == mp, x >= self.lo]
            if self.hi is not None:
                cons.append(x <= self.hi)
            self._cvx = (cp.Problem(cp.Minimize(cost[self.spec.cost]), cons), x, Gp, mp)
        prob, x, Gp, mp = self._cvx
        Gp.value, mp.value = Gamma, mu
        try:
            prob.solve(solver="CLARABEL")
        except Exception as exc:  # noqa: BLE001 - a solver failure is a flagged step, never a crash
            return None, f"error: {exc}"
        return (None if x.value is None else np.array(x.value)), str(prob.status)

    # -- actuation --------------------------------------------------------------------------------------
    def rest_lengths(self, N: np.ndarray, Nd: np.ndarray, gamma: np.ndarray, dt: float = 0.0) -> np.ndarray:
        """(alpha,) rest-length commands, m, that make the elastic strings deliver gamma (the string law
        solved for rho, :func:`structures.strings.rest_lengths`): held over a step of dt while each string's
        length changes at its present rate L', the force density they give averages to the command over the
        step, slack parts included (with dt = 0: at this instant, rho = L (1 - (gamma - z L'/L) / k)).
        With rho from the length now, stiff strings against small commands go slack or double their force
        within a step: the T-bar manoeuvre of the tests departs 0.7 mm from the ideal run, 5-9 cm with rho
        from the mid-step length. Clamped at 0. Samples at once: N, Nd (T, 3, n) and gamma (T, alpha) give
        (T, alpha), each row what the sample alone gives (element by element the same arithmetic)."""
        s = self.structure
        S = N[..., :, s.strings[:, 1]] - N[..., :, s.strings[:, 0]]
        Sd = Nd[..., :, s.strings[:, 1]] - Nd[..., :, s.strings[:, 0]]
        L = column_norms(S)
        Ld = np.divide(column_dots(S, Sd), L, out=np.zeros_like(L), where=L > 0)
        k, z = (np.broadcast_to(v, L.shape) for v in (s.stiffness, s.damping))
        return string_rest_lengths(gamma, L, k, z, Ld, over=dt)


def with_twist_damping(spec: ControlSpec, structure: Structure, *, psi: float = 10.0, weight: float = 0.1,
                       axis_point: Any = (0.0, 0.0, 0.0), axis_dir: Any = (1.0, 0.0, 0.0),
                       nodes: Sequence[int] | None = None) -> ControlSpec:
    """The robust mode: ``spec`` plus velocity objectives that damp the tangential motion about an axis of
    every free node off it (for the T2D1 arm: the D-bar middle nodes and the T-bar tips — twists no string
    torques directly), solved as the soft program min sum w ||Gamma gamma - mu||^2 + eps ||gamma||^2 within
    the bounds, so that steps whose mu leaves the range of Gamma degrade gracefully instead of failing.

    Why: the arm's Gamma (25 x-objectives) has rank 21, so Eq. 3.28 is solvable only while the arm stays
    exactly symmetric; a 1 degree tilt makes the exact controller (and the soft one without these rows)
    diverge within a second, while this mode deploys it to within a millimetre.
    """
    p = np.asarray(axis_point, dtype=float)
    a = np.asarray(axis_dir, dtype=float)
    a = a / np.abs(a).max()  # scaled first: the norm of a 1e300 direction does not overflow
    a = a / np.linalg.norm(a)
    if nodes is None:
        rel = structure.N[:, structure.free].T - p
        radius = np.linalg.norm(rel - np.outer(rel @ a, a), axis=1)
        nodes = [int(i) for i, r in zip(structure.free, radius) if r > 1e-9]
    nodes = list(nodes)
    zero = np.zeros((1, len(nodes)))
    twist = Objective.make("velocity", nodes, "t", lambda t: (zero, zero, zero), psi=psi, weight=weight,
                           field="control.robust", axis_point=p, axis_dir=a)
    return dataclasses.replace(spec, objectives=tuple(spec.objectives) + (twist,), mode="soft")
