"""Statics of tensegrity structures: string force densities, rest lengths, equilibrium and prestress.

Pure functions on :class:`~structures.model.Structure` and numpy arrays. Conventions as in ``model.py``:
``s_j = n_b - n_a`` for ``strings[j] = (a, b)``, ``b_i = n_b - n_a`` for ``bars[i] = (a, b)``.

Static equilibrium (thesis Eq. 3.2 with ``Nd = Ndd = 0``), written as node forces in the merged-node form
(a Class-k joint is one shared node, so the constraint term ``Omega P^T`` of Eq. 3.2 is not needed)::

    F(gamma, lambda) = W - S diag(gamma) Cs + B diag(lambda) Cb  = 0   on the free columns,   (Eqs. 2.37, 2.38)

with ``S = N Cs^T`` and ``B = N Cb^T``. ``gamma`` (alpha,) are string force densities (N/m, >= 0: a string only
pulls); ``lambda`` (beta,) are bar force densities (N/m, either sign; ``lambda > 0`` pushes a bar's ends apart,
i.e. compression). Pinned nodes take reactions: their columns are ignored, and so are bars with both ends pinned.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import numpy as np

from . import strings as string_law
from .model import Structure, StructureError, member_lengths

__all__ = [
    "Prestress",
    "force_densities",
    "rest_lengths_from_gamma",
    "equilibrium_matrices",
    "equilibrium_residual",
    "bar_force_densities",
    "prestress",
    "prestressed",
    "polish",
    "INFEASIBLE",
]


#: the per-cluster equilibrium solve is refused above these (dense bytes; rows x cols x min operations)
_MAX_CLUSTER_BYTES = 512 * 2**20
_MAX_CLUSTER_WORK = 3e10


def _member_vectors(N: np.ndarray, members: np.ndarray) -> np.ndarray:
    """(3, m) member vectors n_b - n_a of (m, 2) node pairs: N Cs^T or N Cb^T without the dense matrix."""
    return N[:, members[:, 1]] - N[:, members[:, 0]] if len(members) else np.zeros((3, 0))


# ---------------------------------------------------------------------------------------------- strings
def force_densities(structure: Structure, N: np.ndarray | None = None, Nd: np.ndarray | None = None) -> np.ndarray:
    """String force densities gamma (alpha,), N/m, at node positions ``N`` and velocities ``Nd``.

    The string law of App. A (:mod:`structures.strings`): ``gamma_j = k_j (1 - rho_j/||s_j||) + z_j
    s_j.sd_j / ||s_j||^2`` (Eq. A.2) for a taut string, 0 for a slack one (``rho_j > ||s_j||``) whatever its
    rate, and never negative. ``N`` (3, n) m defaults to ``structure.N``; ``Nd`` (3, n) m/s defaults to zero.
    A string of zero length exerts no force; its gamma is reported as 0.
    """
    N = structure.N if N is None else np.asarray(N, dtype=float)
    _check_shape(N, (3, structure.n), "N")
    if Nd is not None:
        Nd = np.asarray(Nd, dtype=float)
        _check_shape(Nd, (3, structure.n), "Nd")
    return string_law.force_densities(N, Nd, *string_law.string_arrays(structure))


def rest_lengths_from_gamma(structure: Structure, gamma: np.ndarray, N: np.ndarray | None = None) -> np.ndarray:
    """Rest lengths rho (alpha,), m, that give force densities ``gamma`` (alpha,) N/m at rest in ``N`` (3, n) m.

    Eq. A.2 solved for rho at ``sd = 0`` (:func:`structures.strings.rest_lengths`): ``rho_j = ||s_j|| (1 -
    gamma_j / k_j)``. A string with ``k_j = 0`` and ``gamma_j = 0`` keeps its length as rest length. Raises
    :class:`StructureError` naming ``strings[j]`` when ``gamma_j < 0``, when ``gamma_j >= k_j`` (the rest
    length would be <= 0) or when ``k_j = 0 < gamma_j``.
    """
    N = structure.N if N is None else np.asarray(N, dtype=float)
    _check_shape(N, (3, structure.n), "N")
    gamma = np.asarray(gamma, dtype=float).reshape(-1)
    if gamma.shape != (structure.alpha,):
        raise StructureError(f"gamma: expected {structure.alpha} values, got {gamma.shape[0]}")
    return string_law.rest_lengths(gamma, member_lengths(N, structure.strings), structure.stiffness, check=True)


# ---------------------------------------------------------------------------------------------- equilibrium
def equilibrium_matrices(structure: Structure, W: np.ndarray | None = None,
                         N: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The linear equilibrium equations ``A_s gamma + A_b lambda + w = 0`` on the free node coordinates.

    Vectorised Eq. 3.2 (``Nd = Ndd = 0``): the free columns of ``W - S diag(gamma) Cs + B diag(lambda) Cb``,
    stacked column by column (node-major: x, y, z of the first free node, then the next).

    Returns ``(A_s, A_b, w, bars)``: ``A_s`` (3 nf, alpha) N/m -> N, ``A_b`` (3 nf, nb) for the bars listed in
    ``bars`` (indices of bars with at least one free end), ``w`` (3 nf,) N. ``W`` (3, n) N defaults to zero.
    """
    N = structure.N if N is None else np.asarray(N, dtype=float)
    _check_shape(N, (3, structure.n), "N")
    W = np.zeros((3, structure.n)) if W is None else np.asarray(W, dtype=float)
    _check_shape(W, (3, structure.n), "W")
    free = structure.free
    bars = np.asarray(structure.active_bars, dtype=np.int64)
    S = N @ structure.Cs.T
    B = N @ structure.Cb.T
    # column j of A_s: -vec(s_j Cs[j, free]);  column i of A_b: +vec(b_i Cb[i, free])   (Eq. 2.37, 2.38)
    A_s = -np.einsum("dj,jn->ndj", S, structure.Cs[:, free]).reshape(3 * len(free), structure.alpha)
    A_b = np.einsum("di,in->ndi", B[:, bars], structure.Cb[bars][:, free]).reshape(3 * len(free), len(bars))
    w = W[:, free].T.reshape(-1)
    return A_s, A_b, w, bars


def bar_force_densities(structure: Structure, gamma: np.ndarray | None = None,
                        W: np.ndarray | None = None) -> tuple[np.ndarray, float]:
    """Least-squares bar force densities lambda (beta,), N/m, and the residual (max-abs node force, N).

    Solves ``min_lambda ||A_b lambda + (A_s gamma + w)||_2`` (Eq. 3.2) by ``lstsq``, one bar cluster at a
    time (a bar moves only its cluster's free nodes, so the problem is block diagonal; no dense matrix over
    the whole structure is formed). Bars with both ends pinned get lambda = 0. ``gamma`` (alpha,) N/m
    defaults to :func:`force_densities`; ``W`` (3, n) N to zero. A cluster too large to solve densely is a
    StructureError naming its first bar and the figure.
    """
    gamma = force_densities(structure) if gamma is None else np.asarray(gamma, dtype=float).reshape(-1)
    if gamma.shape != (structure.alpha,):
        raise StructureError(f"gamma: expected {structure.alpha} values, got {gamma.shape[0]}")
    s = structure
    W = np.zeros((3, s.n)) if W is None else np.asarray(W, dtype=float)
    _check_shape(W, (3, s.n), "W")
    F = np.array(W, dtype=float)  # W - S diag(gamma) Cs  (Eq. 2.37), accumulated member by member
    if s.alpha:
        T = _member_vectors(s.N, s.strings) * gamma
        for d in range(3):
            F[d] += np.bincount(s.strings[:, 0], T[d], s.n) - np.bincount(s.strings[:, 1], T[d], s.n)
    lam = np.zeros(s.beta)
    F[:, s.pinned_mask] = 0.0  # reactions
    if len(s.active_bars) and len(s.free):
        B = _member_vectors(s.N, s.bars)
        for bars in s.bar_clusters():
            nodes = np.unique(s.bars[bars].reshape(-1))
            nodes = nodes[~s.pinned_mask[nodes]]
            rows, cols = 3 * len(nodes), len(bars)
            if 8 * rows * cols > _MAX_CLUSTER_BYTES or float(rows) * cols * min(rows, cols) > _MAX_CLUSTER_WORK:
                raise StructureError(f"bars[{bars[0]}]: its bar cluster ({cols:,} bars, {len(nodes):,} free nodes) "
                                     f"is too large for the equilibrium solve ({rows:,} x {cols:,}; the limit is "
                                     f"{_MAX_CLUSTER_WORK:.2g} operations)")
            pos = np.full(s.n, -1)
            pos[nodes] = np.arange(len(nodes))
            A = np.zeros((len(nodes), 3, cols))  # column i: +b_i at its second end, -b_i at its first (Eq. 2.38)
            for end, sign in ((1, 1.0), (0, -1.0)):
                at = pos[s.bars[bars, end]]
                keep = at >= 0
                A[at[keep], :, np.flatnonzero(keep)] += sign * B[:, bars[keep]].T
            A = A.reshape(rows, cols)
            f = F[:, nodes].T.reshape(-1)
            sol, *_ = np.linalg.lstsq(A, -f, rcond=None)
            lam[bars] = sol
            F[:, nodes] = (f + A @ sol).reshape(len(nodes), 3).T
    return lam, float(np.abs(F).max(initial=0.0))


def equilibrium_residual(structure: Structure, gamma: np.ndarray | None = None, W: np.ndarray | None = None) -> float:
    """Largest unbalanced force on any free node coordinate, N, with the best bar force densities.

    Static equilibrium Eq. 3.2 (``Nd = Ndd = 0``) in merged-node form: the free columns of
    ``W - S diag(gamma) Cs + B diag(lambda) Cb`` must vanish for some lambda (free sign). lambda is solved by
    least squares and the infinity norm of what is left is returned (0 for an exact equilibrium).
    ``gamma`` (alpha,) N/m defaults to :func:`force_densities` of the structure at rest; ``W`` (3, n) N to zero.
    """
    return bar_force_densities(structure, gamma, W)[1]


# ---------------------------------------------------------------------------------------------- prestress
@dataclasses.dataclass(frozen=True)
class Prestress:
    """Result of :func:`prestress`.

    Attributes:
        gamma: (alpha,) string force densities, N/m.
        rho: (alpha,) rest lengths giving ``gamma`` at the reference configuration (Eq. A.2 inverted), m.
        lam: (beta,) bar force densities, N/m (> 0 compression; 0 for bars with both ends pinned).
        residual: largest unbalanced free-node force at (gamma, lam), N.
        all_taut: True when every requested string reached ``gamma >= gamma_min``; False when the fallback
            (``gamma >= 0``, ``sum(gamma) = gamma_min * alpha``) was used.
        slack: indices of strings whose gamma is (numerically) zero.
        message: a one-line human-readable account of what was solved.
    """

    gamma: np.ndarray
    rho: np.ndarray
    lam: np.ndarray
    residual: float
    all_taut: bool
    slack: tuple[int, ...]
    message: str

    def as_meta(self) -> dict:
        """JSON-friendly summary for ``Structure.meta['prestress']``."""
        lo, hi = (float(self.gamma.min()), float(self.gamma.max())) if self.gamma.size else (0.0, 0.0)
        return {"all_taut": self.all_taut, "residual_N": self.residual, "slack": list(self.slack),
                "gamma_range_N_per_m": [lo, hi], "message": self.message}


#: cvxpy statuses of a program with no solution (the prestress program's, and structures.strength's)
INFEASIBLE = ("infeasible", "infeasible_inaccurate", "unbounded", "unbounded_inaccurate")


def prestress(structure: Structure, gamma_min: float = 1.0, W: np.ndarray | None = None,
              strings: Sequence[int] | None = None) -> Prestress:
    """Smallest self-stress (or stress balancing loads ``W``) in the reference configuration.

    Convex program (the same form as the control law's Eq. 3.28), solved with cvxpy + CLARABEL::

        minimise ||gamma||_2  over gamma (alpha,), lambda (beta,)
        subject to  A_s gamma + A_b lambda + w = 0      (Eq. 3.2 on the free nodes)
                    gamma_j >= gamma_min  for j in ``strings`` (default: all),  gamma_j >= 0 otherwise.

    If that is infeasible and every string was asked to be taut, it falls back to ``gamma >= 0`` with
    ``sum(gamma) = gamma_min * alpha`` (so not the zero solution), and the result says ``all_taut=False``
    and lists the slack strings. The solver's answer is then polished onto the equality constraints (active
    bounds kept) so the residual is at round-off level. ``W`` (3, n) N defaults to zero; ``gamma_min`` N/m.

    Raises :class:`StructureError` ("prestress: ...") when no non-trivial equilibrium with non-negative string
    force densities exists, or ("strings[j]: ...") when a force density reaches the string's stiffness (no
    positive rest length; lower ``gamma_min`` or raise the stiffness).
    """
    import cvxpy as cp  # imported lazily: cvxpy is slow to import

    if not np.isfinite(gamma_min) or gamma_min <= 0:
        raise StructureError(f"prestress: gamma_min must be a positive number of N/m, got {gamma_min}")
    alpha = structure.alpha
    if alpha == 0:
        raise StructureError("prestress: the structure has no strings")
    chosen = np.zeros(alpha, dtype=bool)
    if strings is None:
        chosen[:] = True
    else:
        for i, j in enumerate(strings):
            if not (isinstance(j, (int, np.integer)) and 0 <= j < alpha):
                raise StructureError(f"prestress: strings[{i}] = {j!r} is not a string index 0..{alpha - 1}")
            chosen[j] = True
    A_s, A_b, w, bars = equilibrium_matrices(structure, W)
    keep = (np.abs(A_s).sum(axis=1) + np.abs(A_b).sum(axis=1) + np.abs(w)) > 0  # drop 0 = 0 rows (2D z rows)
    A_s, A_b, w = A_s[keep], A_b[keep], w[keep]
    lower = np.where(chosen, float(gamma_min), 0.0)
    scale = max(1.0, float(np.abs(structure.N).max()))  # metres -> O(1) equations

    def solve(fallback: bool) -> np.ndarray | None:
        g = cp.Variable(alpha)
        lam = cp.Variable(A_b.shape[1])
        cons = [(A_s @ g + A_b @ lam + w) / scale == 0]
        if fallback:
            cons += [g >= 0, cp.sum(g) == gamma_min * alpha]
        else:
            cons += [g >= lower]
        prob = cp.Problem(cp.Minimize(cp.norm(g, 2)), cons)
        try:
            prob.solve(solver=cp.CLARABEL)
        except cp.error.SolverError:
            return None
        if prob.status in INFEASIBLE or g.value is None:
            return None
        return np.concatenate([g.value, lam.value if A_b.shape[1] else np.zeros(0)])

    x = solve(False)
    all_taut = x is not None
    bounds = lower
    if x is None:
        if strings is not None and not chosen.all():
            raise StructureError(f"prestress: no equilibrium with gamma >= {gamma_min} N/m on the chosen strings")
        x = solve(True)
        bounds = np.zeros(alpha)
        if x is None:
            raise StructureError("prestress: no non-trivial equilibrium with non-negative string force densities "
                                 "exists in this configuration")
    x = polish(x, A_s, A_b, w, bounds, alpha)
    gamma = np.maximum(x[:alpha], 0.0)
    lam, residual = bar_force_densities(structure, gamma, W)
    tol = 1e-7 * max(1.0, float(gamma.max(initial=0.0)))
    slack = tuple(int(j) for j in np.flatnonzero(gamma <= tol))
    if not all_taut and gamma.max(initial=0.0) <= tol:
        raise StructureError("prestress: only the zero solution exists (no self-stress)")
    rho = rest_lengths_from_gamma(structure, gamma)
    if all_taut:
        message = (f"all {int(chosen.sum())} requested strings taut (gamma >= {gamma_min:g} N/m); "
                   f"residual {residual:.2e} N")
    else:
        message = (f"no equilibrium with every string at gamma >= {gamma_min:g} N/m; fell back to gamma >= 0 with "
                   f"mean gamma {gamma_min:g} N/m: {len(slack)} of {alpha} strings slack "
                   f"({', '.join(f'strings[{j}]' for j in slack[:8])}{', ...' if len(slack) > 8 else ''}); "
                   f"residual {residual:.2e} N")
    return Prestress(gamma=gamma, rho=rho, lam=lam, residual=residual, all_taut=all_taut, slack=slack,
                     message=message)


def polish(x: np.ndarray, A_s: np.ndarray, A_b: np.ndarray, w: np.ndarray, bounds: np.ndarray,
           alpha: int) -> np.ndarray:
    """Smallest correction of the solver's x = [gamma; lambda] satisfying the equalities exactly.

    The strings at their bound (active set) are held there; interior-point answers are accurate to ~1e-8,
    this brings the equilibrium residual down to round-off.
    """
    G = np.hstack([A_s, A_b])
    gamma = x[:alpha]
    tol = 1e-6 * max(1.0, float(np.abs(gamma).max(initial=0.0)))
    active = np.flatnonzero(gamma <= bounds + tol)
    E = np.zeros((len(active), G.shape[1]))
    E[np.arange(len(active)), active] = 1.0
    M = np.vstack([G, E])
    target = np.concatenate([-w, bounds[active]])
    dx, *_ = np.linalg.lstsq(M, target - M @ x, rcond=None)
    y = x + dx
    # keep the correction only if it improved the equalities and respects the bounds
    if np.abs(G @ y + w).max(initial=0) <= np.abs(G @ x + w).max(initial=0) and (y[:alpha] >= bounds - tol).all():
        return y
    return x


def prestressed(structure: Structure, gamma_min: float = 1.0, W: np.ndarray | None = None) -> Structure:
    """A copy of ``structure`` with rest lengths from :func:`prestress` (meta gains a ``'prestress'`` summary)."""
    p = prestress(structure, gamma_min=gamma_min, W=W)
    meta = dict(structure.meta)
    meta["prestress"] = p.as_meta()
    return structure.replace(rest_length=p.rho, meta=meta)


# ---------------------------------------------------------------------------------------------- helpers
def _check_shape(a: np.ndarray, shape: tuple[int, ...], field: str) -> None:
    if a.shape != shape:
        raise StructureError(f"{field}: expected shape {shape}, got {a.shape}")
