"""Small oscillations about an equilibrium and its stability: tangent stiffness, natural modes, a verdict.

The motion of Eq. 2.41a linearised about a static equilibrium (N, gamma, lambda of Eq. 3.2) is
``M_r q'' + K_r q = 0`` on the motions the rigid bars and the pins allow. Coordinates are the free nodes'
(node-major, x y z of the first free node, then the next: the order of ``statics.equilibrium_matrices``);
a Class-k joint is one shared node, so shared nodes are included as they are.

Tangent stiffness (the Hessian of the Lagrangian V - sum_i lambda_i c_i, with the string energy
V = 1/2 sum k_j (||s_j|| - rho_j)_+^2 of App. A and the bar constraints c_i = 1/2 (b_i.b_i - l_i^2)):

    K = sum_j (k_j - gamma_j) C_j^T C_j (x) e_j e_j^T      material part, taut strings only
      + (Cs^T diag(gamma) Cs - Cb^T diag(lambda) Cb) (x) I_3  geometric part (the K of Eq. 2.41c)

e_j = s_j / ||s_j||; (x) is the Kronecker product over node pairs. ``k_j - gamma_j`` is Guest's "modified
axial stiffness" (Guest 2011, "The stiffness of tensegrity structures", IMA J. Appl. Math. 76, Eq. 12;
Zhang & Ohsaki 2015, "Tensegrity Structures", Ch. 4): the Hessian of 1/2 k (L - rho)^2 in s is
k e e^T + gamma (I - e e^T), since d(k (L - rho))/dL = k and the tension is gamma L. Signs: gamma >= 0
(strings pull) stiffens, lambda > 0 (a bar in compression, the statics' and Dynamics' convention) softens.
A string with rho_j <= ||s_j|| counts as taut (the law's rule; at rho = ||s|| it is taut with gamma 0);
a slack one contributes nothing. Dead loads W add no stiffness.

The bars and pins: pinned coordinates are removed; the bars' length constraints linearised, b_i.db_i = 0,
are the rows of ``A_b^T`` (``statics.equilibrium_matrices``); their null space Z (orthonormal) carries the
motions. Mass: M (x) I_3 with M of Eq. 2.39b (``Structure.mass_matrix_sparse``). ``scipy.linalg.eigh`` solves
``Z^T K Z y = omega^2 Z^T M Z y``; mode shapes ``Z y`` are mass-normalised (phi^T (M (x) I_3) phi = 1).

Stability: the structure is stable when K_r is positive on every motion but the rigid-body ones;
prestress stable (Connelly & Whiteley 1996; Guest 2011 Sec. 5) when K, which reduces to its geometric part
there, is positive on the infinitesimal mechanisms (motions that stretch no bar and no taut string at first
order) other than rigid-body motions. Mechanisms and self-stress states are counted from the rank of the
equilibrium matrix [A_s A_b] (taut strings and bars) by the Calladine-Maxwell rule.

Equilibrium: :func:`modes` refuses a configuration that is not one (the residual in N and the tolerance);
:func:`stability` gives the verdict "not in equilibrium" with that residual instead.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np
import scipy.linalg
from scipy.sparse import coo_matrix, identity, kron

from . import statics
from .limits import MAX_MODAL_COORDINATES
from .model import Structure, StructureError, member_lengths

__all__ = ["Modal", "Modes", "Stability", "modal_model", "tangent_stiffness", "modes", "stability",
           "EQUILIBRIUM_TOL", "ZERO_TOL"]

#: a configuration is an equilibrium when no free node coordinate is left with more than this fraction of
#: the largest member force (or of 1 N, whichever is larger) unbalanced
EQUILIBRIUM_TOL = 1e-6
#: an eigenvalue omega^2 is zero when |omega^2| <= ZERO_TOL x (an upper bound of the largest one)
ZERO_TOL = 1e-9


# ---------------------------------------------------------------------------------------------- results
@dataclasses.dataclass(frozen=True)
class Modes:
    """Natural modes of small oscillation, lowest first.

    Attributes:
        frequencies_hz: (m,) f = omega / 2 pi, Hz; 0 for zero modes; negative (-sqrt(-omega^2) / 2 pi) for a
            mode of negative stiffness (an unstable equilibrium): never NaN.
        eigenvalues: (m,) omega^2, (rad/s)^2, as solved (zero modes set to 0).
        shapes: (m, 3, n) mode shapes in node coordinates, mass-normalised: tr(phi M phi^T) = 1 with M of
            Eq. 2.39b (so in m kg^-1/2), M-orthogonal to each other; pinned nodes 0.
        zero_modes: how many modes have omega^2 = 0 (rigid-body motions and mechanisms).
        rigid_body_modes: the dimension of the rigid-body motions the pins allow (6 free in 3D, 5 for a
            collinear structure, 0 when three non-collinear nodes are pinned).
        out_of_plane: (m,) for a planar structure (every z = 0), True where the mode moves only in z (the
            in-plane and out-of-plane problems decouple there); all False otherwise.
        dof: the dimension of the motion space (free coordinates less the independent bar constraints).
        labels: the structure's node labels (n1 ..).
    """

    frequencies_hz: np.ndarray
    eigenvalues: np.ndarray
    shapes: np.ndarray
    zero_modes: int
    rigid_body_modes: int
    out_of_plane: np.ndarray
    dof: int
    labels: tuple[str, ...]

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready figures (shapes as nested lists, (m, 3, n))."""
        return {"frequencies_hz": self.frequencies_hz.tolist(), "eigenvalues": self.eigenvalues.tolist(),
                "zero_modes": self.zero_modes, "rigid_body_modes": self.rigid_body_modes,
                "out_of_plane": self.out_of_plane.tolist(), "dof": self.dof, "shapes": self.shapes.tolist()}


@dataclasses.dataclass(frozen=True)
class Stability:
    """What :func:`stability` found; :meth:`lines` says it in words with the labels n1 ...

    Attributes:
        verdict: "stable", "mechanism", "unstable" or "not in equilibrium".
        residual: the largest unbalanced node force at the configuration, N.
        lowest_hz: the lowest non-zero natural frequency, Hz (None when there is none or no equilibrium).
        zero_modes: zero-frequency modes on the bars' motion space, rigid-body ones included.
        rigid_body_modes: rigid-body motions the pins allow.
        unstable_modes: modes of negative stiffness.
        mechanisms: infinitesimal mechanisms (first-order motions stretching no bar and no taut string),
            rigid-body motions excluded (Calladine-Maxwell: 3 nf - rank [A_s A_b] - rigid).
        self_stresses: independent self-stress states of the taut strings and bars (members - rank).
        prestress_stable: K positive on the infinitesimal mechanisms (None when there are none to test).
        loose: one description per zero mode that is not rigid-body: which nodes move, and along which axis.
        labels: node labels.
        out_of_plane_unstable: for a planar structure, how many unstable modes move only in z (a planar
            design buckling out of its plane; in its plane it may be stable).
    """

    verdict: str
    residual: float
    lowest_hz: float | None
    zero_modes: int
    rigid_body_modes: int
    unstable_modes: int
    mechanisms: int
    self_stresses: int
    prestress_stable: bool | None
    loose: tuple[str, ...]
    labels: tuple[str, ...]
    out_of_plane_unstable: int = 0

    def lines(self) -> list[str]:
        """The verdict first, then the counts; nodes named n1 .. (the thesis's 1-based labels)."""
        if self.verdict == "not in equilibrium":
            return [f"not in equilibrium: residual {self.residual:.3g} N - analyse an equilibrium "
                    "(prestress the design, or give the loads it carries)"]
        loose = self.zero_modes - self.rigid_body_modes
        if self.verdict == "stable":
            head = f"stable: lowest frequency {self.lowest_hz:.3g} Hz"
        elif self.verdict == "unstable":
            head = f"unstable: {self.unstable_modes} mode(s) of negative stiffness"
            if self.out_of_plane_unstable:
                head += f" ({self.out_of_plane_unstable} out of its plane, in z)"
        else:
            head = f"mechanism: {loose} zero mode(s)" + (f" ({'; '.join(self.loose[:3])})" if self.loose else "")
        out = [head,
               f"zero modes: {self.zero_modes} ({self.rigid_body_modes} rigid-body, {loose} mechanism)",
               f"infinitesimal mechanisms: {self.mechanisms}; self-stress states: {self.self_stresses}"]
        if self.prestress_stable is not None:
            out.append("prestress stable: " + ("yes (the prestress stiffens every mechanism)" if self.prestress_stable
                                               else "no (some mechanism is not stiffened by the prestress)"))
        if self.verdict != "stable" and self.lowest_hz is not None:
            out.append(f"lowest non-zero frequency: {self.lowest_hz:.3g} Hz")
        return out

    def as_dict(self) -> dict[str, Any]:
        return {"verdict": self.verdict, "residual": self.residual, "lowest_hz": self.lowest_hz,
                "zero_modes": self.zero_modes, "rigid_body_modes": self.rigid_body_modes,
                "unstable_modes": self.unstable_modes, "mechanisms": self.mechanisms,
                "self_stresses": self.self_stresses, "prestress_stable": self.prestress_stable,
                "loose": list(self.loose), "out_of_plane_unstable": self.out_of_plane_unstable,
                "lines": self.lines()}


# ---------------------------------------------------------------------------------------------- model
@dataclasses.dataclass(frozen=True)
class Modal:
    """The linearised problem about one equilibrium, built once (:func:`modal_model`), solved many times.

    Attributes:
        structure: the structure. N: (3, n) configuration, m. gamma: (alpha,) string force densities, N/m.
        lam: (beta,) bar force densities, N/m (> 0 compression), from the statics. taut: (alpha,) bool.
        residual: the equilibrium residual, N. free: (nf,) free nodes.
        K: (3 nf, 3 nf) tangent stiffness on the free coordinates, N/m. Mx: (3 nf, 3 nf) mass, kg.
        Z: (3 nf, r) orthonormal basis of the bars' motion space. Kr, Mr: (r, r) Z^T K Z, Z^T Mx Z.
        rigid: (3 nf, q) orthonormal basis of the rigid-body motions the pins allow.
    """

    structure: Structure
    N: np.ndarray
    gamma: np.ndarray
    lam: np.ndarray
    taut: np.ndarray
    residual: float
    free: np.ndarray
    K: np.ndarray
    Mx: np.ndarray
    Z: np.ndarray
    Kr: np.ndarray
    Mr: np.ndarray
    rigid: np.ndarray

    @property
    def scale(self) -> float:
        """The scale of omega^2, (rad/s)^2, zero modes are measured against: the largest Gershgorin row sum of
        K_r over the least diagonal mass of M_r (about the largest omega^2 or above; no factorisation)."""
        if not len(self.Kr):
            return 1.0
        kmax = float(np.abs(self.Kr).sum(axis=1).max())
        mmin = float(np.diag(self.Mr).min())
        return max(kmax / max(mmin, 1e-300), 1e-300)


def _check_configuration(s: Structure, N: np.ndarray | None) -> np.ndarray:
    """N (3, n) m as given (default the structure's), refused unless finite, pins in place, bars at length."""
    if N is None:
        return np.array(s.N)
    N = np.asarray(N, dtype=float)
    if N.shape != (3, s.n):
        raise StructureError(f"N: expected a (3, {s.n}) node matrix, got shape {N.shape}")
    if not np.isfinite(N).all():
        raise StructureError("N: must be finite numbers")
    if s.pinned and np.abs(N[:, s.pinned_mask] - s.N[:, s.pinned_mask]).max() > 1e-12 * max(1.0, np.abs(s.N).max()):
        raise StructureError("N: pinned nodes must stay where the structure pins them")
    if s.beta:
        err = np.abs(member_lengths(N, s.bars) - s.bar_lengths) / s.bar_lengths
        if err.max() > 1e-9:
            i = int(np.argmax(err))
            raise StructureError(f"N: bars[{i}] has length {member_lengths(N, s.bars)[i]:.6g} m there, not its "
                                 f"{s.bar_lengths[i]:.6g} m (a configuration the bars allow is needed)")
    return N


def _at(s: Structure, N: np.ndarray) -> Structure:
    """The structure on the nodes N (3, n) m (itself when they are its own): what the statics solve at."""
    return s if np.array_equal(N, s.N) else s.with_nodes(N)


def _check_size(s: Structure) -> None:
    """Refuse dense eigenproblems beyond :data:`structures.limits.MAX_MODAL_COORDINATES`, with the figure."""
    c = 3 * len(s.free)
    if c > MAX_MODAL_COORDINATES:
        raise StructureError(f"analysis: {len(s.free):,} free nodes make {c:,} coordinates; the dense modal "
                             f"analysis is limited to {MAX_MODAL_COORDINATES:,} ({MAX_MODAL_COORDINATES // 3:,} "
                             "free nodes)")


def _free_index(s: Structure) -> np.ndarray:
    """(n,) position of each node among the free ones, -1 for pinned."""
    pos = np.full(s.n, -1)
    pos[s.free] = np.arange(len(s.free))
    return pos


def _pair_blocks(pos: np.ndarray, ends: np.ndarray, blocks: np.ndarray) -> tuple[np.ndarray, ...]:
    """COO triplets of sum_m C_m^T C_m (x) blocks[m] on the free coordinates: (m, 2) node pairs, (m, 3, 3)."""
    rows, cols, vals = [], [], []
    d = np.arange(3)
    for ea, eb, sign in ((0, 0, 1.0), (1, 1, 1.0), (0, 1, -1.0), (1, 0, -1.0)):
        pa, pb = pos[ends[:, ea]], pos[ends[:, eb]]
        keep = (pa >= 0) & (pb >= 0)
        r = 3 * pa[keep, None, None] + d[None, :, None]
        c = 3 * pb[keep, None, None] + d[None, None, :]
        rows.append(np.broadcast_to(r, (int(keep.sum()), 3, 3)).ravel())
        cols.append(np.broadcast_to(c, (int(keep.sum()), 3, 3)).ravel())
        vals.append((sign * blocks[keep]).ravel())
    return np.concatenate(rows), np.concatenate(cols), np.concatenate(vals)


def tangent_stiffness(structure: Structure, N: np.ndarray | None = None, gamma: np.ndarray | None = None,
                      lam: np.ndarray | None = None) -> np.ndarray:
    """(3 nf, 3 nf) tangent stiffness K on the free node coordinates (node-major), N/m: the material part of
    the taut strings plus the geometric part (module docstring; Guest 2011 Eq. 12, Eq. 2.41c).

    Args:
        N: (3, n) configuration, m (default the structure's). gamma: (alpha,) string force densities, N/m
            (default the string law at rest there, App. A; given: strings with gamma > 0 are the taut ones).
        lam: (beta,) bar force densities, N/m, > 0 compression (default the statics' least-squares lambda).
    """
    s = structure
    _check_size(s)
    N = _check_configuration(s, N)
    g, taut = _string_state(s, N, gamma)
    if lam is None:
        lam = statics.bar_force_densities(_at(s, N), g)[0]
    return _stiffness(s, N, g, taut, np.asarray(lam, dtype=float).reshape(s.beta))


def _string_state(s: Structure, N: np.ndarray, gamma: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
    """(gamma (alpha,) N/m, taut (alpha,) bool) at rest in N: the string law, or the gamma given."""
    if gamma is None:
        g = statics.force_densities(s, N)
        return g, s.rest_length <= member_lengths(N, s.strings)
    g = np.asarray(gamma, dtype=float).reshape(-1)
    if g.shape != (s.alpha,):
        raise StructureError(f"gamma: expected {s.alpha} values, got {g.shape[0]}")
    if not np.isfinite(g).all() or (g < 0).any():
        j = int(np.flatnonzero(~np.isfinite(g) | (g < 0))[0])
        raise StructureError(f"gamma[{j}]: a string force density must be finite and >= 0, got {g[j]}")
    return g, g > 0


def _stiffness(s: Structure, N: np.ndarray, g: np.ndarray, taut: np.ndarray, lam: np.ndarray) -> np.ndarray:
    """Dense K on the free coordinates (see :func:`tangent_stiffness`)."""
    pos = _free_index(s)
    c = 3 * len(s.free)
    I3 = np.eye(3)
    Sv = N[:, s.strings[:, 1]] - N[:, s.strings[:, 0]]
    L = member_lengths(N, s.strings)
    e = Sv / np.where(L > 0, L, 1.0)
    mat = np.where(taut, s.stiffness - g, 0.0)  # Guest's modified axial stiffness k - gamma, taut strings
    string_blocks = mat[:, None, None] * np.einsum("dj,ej->jde", e, e) + g[:, None, None] * I3
    bar_blocks = -lam[:, None, None] * I3
    parts = [_pair_blocks(pos, s.strings, string_blocks), _pair_blocks(pos, s.bars, bar_blocks)]
    r, cc, v = (np.concatenate(x) for x in zip(*parts))
    K = coo_matrix((v, (r, cc)), shape=(c, c)).toarray()
    return 0.5 * (K + K.T)


def _rigid_motions(s: Structure, N: np.ndarray) -> np.ndarray:
    """(3 nf, q) orthonormal basis of the rigid-body velocities v_j = t + w x n_j that vanish at the pins."""
    X = N - N.mean(axis=1, keepdims=True)
    G = np.zeros((3, s.n, 6))
    for d in range(3):
        G[d, :, d] = 1.0
    for d in range(3):  # w = unit vector along axis d: v = e_d x X
        ax = np.zeros(3)
        ax[d] = 1.0
        G[:, :, 3 + d] = np.cross(ax, X.T).T
    G = G.transpose(1, 0, 2)  # (n, 3, 6) node-major
    C = np.eye(6)
    if s.pinned:
        C = scipy.linalg.null_space(G[list(s.pinned)].reshape(-1, 6))
    V = G[s.free].reshape(-1, 6) @ C
    if not V.size:
        return np.zeros((3 * len(s.free), 0))
    U, sv, _ = np.linalg.svd(V, full_matrices=False)
    return U[:, sv > 1e-9 * max(sv.max(initial=0.0), 1e-300)]


def modal_model(structure: Structure, N: np.ndarray | None = None, gamma: np.ndarray | None = None,
                W: np.ndarray | None = None) -> Modal:
    """Build the linearised problem about (N, gamma) under the dead loads W (3, n) N (default none):
    lambda from the statics (Eq. 3.2), K, the bars' motion space and the reduced K and M. Refuses (one-line
    StructureError) a structure too large (:data:`MAX_MODAL_COORDINATES`) or a bad N or gamma; does not
    refuse a configuration out of equilibrium (see :attr:`Modal.residual`)."""
    s = structure
    _check_size(s)
    N = _check_configuration(s, N)
    at = _at(s, N)
    W = _check_loads(s, W)
    g, taut = _string_state(s, N, gamma)
    lam, residual = statics.bar_force_densities(at, g, W)
    K = _stiffness(s, N, g, taut, lam)
    Mff = s.mass_matrix_sparse[s.free][:, s.free]
    Mx = kron(Mff, identity(3), format="csr").toarray()
    _, A_b, _, _ = statics.equilibrium_matrices(at, W, N)
    Z = scipy.linalg.null_space(A_b.T) if A_b.shape[1] else np.eye(K.shape[0])
    return Modal(structure=s, N=N, gamma=g, lam=lam, taut=taut, residual=residual, free=s.free, K=K, Mx=Mx,
                 Z=Z, Kr=Z.T @ K @ Z, Mr=Z.T @ Mx @ Z, rigid=_rigid_motions(s, N))


def _check_loads(s: Structure, W: np.ndarray | None) -> np.ndarray | None:
    """W (3, n) N as given, refused unless of that shape and finite (a NaN load would pass for balanced)."""
    if W is None:
        return None
    W = np.asarray(W, dtype=float)
    if W.shape != (3, s.n):
        raise StructureError(f"W: expected a (3, {s.n}) matrix of node loads, got shape {W.shape}")
    if not np.isfinite(W).all():
        j = int(np.flatnonzero(~np.isfinite(W).all(axis=0))[0])
        raise StructureError(f"W[{j}]: node loads must be finite numbers, got {W[:, j].tolist()}")
    return W


def _force_scale(m: Modal) -> float:
    """The largest member force, N (1 N at least): what the equilibrium residual is measured against."""
    s = m.structure
    t = m.gamma * member_lengths(m.N, s.strings)
    b = np.abs(m.lam) * s.bar_lengths if s.beta else np.zeros(0)
    return max(1.0, float(np.max(np.concatenate([t, b]), initial=0.0)))


def _check_equilibrium(m: Modal) -> None:
    """Refuse a configuration that is not an equilibrium, naming the residual and the tolerance, N."""
    if not m.residual <= EQUILIBRIUM_TOL * _force_scale(m):  # NaN is not an equilibrium either
        raise StructureError(f"analysis: not in equilibrium: residual {m.residual:.3g} N (tolerance "
                             f"{EQUILIBRIUM_TOL * _force_scale(m):.3g} N) - small oscillations are about an "
                             "equilibrium; prestress the design (or give the loads it carries) first")


def _solve(m: Modal, count: int | None) -> tuple[np.ndarray, np.ndarray]:
    """(omega^2 (c,), y (r, c)) of the reduced problem, lowest c (all when count is None)."""
    r = len(m.Kr)
    if r == 0:
        return np.zeros(0), np.zeros((0, 0))
    sub = None if count is None or count >= r else [0, max(int(count), 1) - 1]
    try:
        w2, Y = scipy.linalg.eigh(m.Kr, m.Mr, subset_by_index=sub)
    except (np.linalg.LinAlgError, ValueError) as exc:
        raise StructureError(f"analysis: the mass matrix on the motion space is not positive definite ({exc})"
                             " - every free node needs mass (a bar or a node_mass)") from None
    return w2, Y


def modes(structure: Structure, N: np.ndarray | None = None, gamma: np.ndarray | None = None,
          count: int | None = None, *, W: np.ndarray | None = None, model: Modal | None = None) -> Modes:
    """The natural modes of small oscillation about the equilibrium (N, gamma), lowest first.

    Args:
        structure: the structure. N: (3, n) m, default its nodes. gamma: (alpha,) N/m, default the string
            law at rest (App. A). W: (3, n) dead loads, N, the equilibrium carries (default none).
        count: how many of the lowest modes (default all).
        model: a :func:`modal_model` built before (then N, gamma, W are ignored): build once, solve many.

    Returns :class:`Modes`. Raises StructureError when (N, gamma) is not an equilibrium (the residual in N),
    when the structure is too large, or when a free node has no mass.
    """
    if count is not None and (isinstance(count, bool) or not isinstance(count, (int, np.integer)) or count < 1):
        raise StructureError(f"count: expected a positive whole number of modes, got {count!r}")
    m = modal_model(structure, N, gamma, W) if model is None else model
    _check_equilibrium(m)
    w2, Y = _solve(m, count)
    zero = np.abs(w2) <= ZERO_TOL * m.scale
    w2 = np.where(zero, 0.0, w2)
    f = np.sign(w2) * np.sqrt(np.abs(w2)) / (2.0 * np.pi)
    s = m.structure
    shapes = np.zeros((len(w2), 3, s.n))
    if len(w2):
        X = (m.Z @ Y).T.reshape(len(w2), len(m.free), 3)
        shapes[:, :, m.free] = X.transpose(0, 2, 1)
    oop = np.zeros(len(w2), dtype=bool)
    if s.planar and len(w2):
        amp = np.abs(shapes).max(axis=2)  # (m, 3)
        oop = amp[:, :2].max(axis=1) <= 1e-8 * amp.max(axis=1)
    return Modes(frequencies_hz=f, eigenvalues=w2, shapes=shapes, zero_modes=int(zero.sum()),
                 rigid_body_modes=m.rigid.shape[1], out_of_plane=oop, dof=len(m.Kr), labels=s.labels)


def _describe_zero_modes(m: Modal, Y: np.ndarray) -> tuple[str, ...]:
    """One phrase per non-rigid zero mode: the nodes that move most (labels n1 ..) and their axis."""
    s = m.structure
    X = m.Z @ Y
    if m.rigid.shape[1]:  # remove the rigid-body part; what is left spans the mechanisms
        X = X - m.rigid @ (m.rigid.T @ X)
    U, sv, _ = np.linalg.svd(X, full_matrices=False)
    U = U[:, sv > 1e-6 * max(sv.max(initial=0.0), 1e-300)]
    out = []
    for v in U.T:
        d = v.reshape(len(m.free), 3)
        amp = np.linalg.norm(d, axis=1)
        moving = np.flatnonzero(amp >= 0.3 * amp.max())
        share = (d[moving] ** 2).sum(axis=0) / max((d[moving] ** 2).sum(), 1e-300)
        axis = " in " + "xyz"[int(np.argmax(share))] if share.max() > 0.9 else ""
        names = ", ".join(s.labels[int(m.free[i])] for i in moving[:6]) + (" ..." if len(moving) > 6 else "")
        out.append(f"{names} move{'s' if len(moving) == 1 else ''} freely{axis}")
    return tuple(dict.fromkeys(out))  # one phrase per distinct description


def _mechanism_counts(m: Modal, W: np.ndarray | None) -> tuple[int, int, bool | None]:
    """(infinitesimal mechanisms less rigid-body ones, self-stress states, prestress stable or None)."""
    s = m.structure
    at = _at(s, m.N)
    A_s, A_b, _, _ = statics.equilibrium_matrices(at, W, m.N)
    A = np.hstack([A_s[:, m.taut], A_b])
    c = A.shape[0]
    if A.shape[1] == 0:
        Q, rank = np.eye(c), 0
    else:
        U, sv, _ = np.linalg.svd(A, full_matrices=True)
        rank = int(np.count_nonzero(sv > max(A.shape) * np.finfo(float).eps * sv.max(initial=0.0)))
        Q = U[:, rank:]  # left null space of A: the infinitesimal mechanisms (rigid-body ones included)
    q = m.rigid.shape[1]
    mech = max(c - rank - q, 0)
    if mech == 0:
        return 0, A.shape[1] - rank, None
    if q:
        Q = Q - m.rigid @ (m.rigid.T @ Q)
        U, sv, _ = np.linalg.svd(Q, full_matrices=False)
        Q = U[:, sv > 1e-6]
    ev = np.linalg.eigvalsh(Q.T @ m.K @ Q)
    return mech, A.shape[1] - rank, bool(ev.min(initial=np.inf) > ZERO_TOL * max(np.abs(ev).max(), 1e-300))


def stability(structure: Structure, N: np.ndarray | None = None, gamma: np.ndarray | None = None, *,
              W: np.ndarray | None = None, model: Modal | None = None) -> Stability:
    """The stability verdict about (N, gamma) (arguments as for :func:`modes`): stable, mechanism (zero modes
    beyond the rigid-body ones), unstable (negative stiffness) or not in equilibrium (then nothing else is
    computed and the residual, N, is given)."""
    m = modal_model(structure, N, gamma, W) if model is None else model
    s = m.structure
    try:
        _check_equilibrium(m)
    except StructureError:
        return Stability("not in equilibrium", m.residual, None, 0, m.rigid.shape[1], 0, 0, 0, None, (), s.labels)
    w2, Y = _solve(m, None)
    zero = np.abs(w2) <= ZERO_TOL * m.scale
    down = ~zero & (w2 < 0)
    unstable = int(np.count_nonzero(down))
    oop = 0
    if s.planar and unstable:
        Xz = (m.Z @ Y[:, down]).reshape(len(m.free), 3, -1)
        oop = int(np.count_nonzero(np.abs(Xz[:, :2]).max(axis=(0, 1)) <= 1e-8 * np.abs(Xz).max(axis=(0, 1))))
    positive = w2[~zero & (w2 > 0)]
    lowest = float(np.sqrt(positive.min()) / (2 * np.pi)) if len(positive) else None
    q = m.rigid.shape[1]
    nzero = int(zero.sum())
    loose = _describe_zero_modes(m, Y[:, zero]) if nzero > q else ()
    mech, self_stresses, pstable = _mechanism_counts(m, W)
    verdict = "unstable" if unstable else ("mechanism" if nzero > q else "stable")
    return Stability(verdict, m.residual, lowest, nzero, q, unstable, mech, self_stresses, pstable, loose, s.labels,
                     oop)
