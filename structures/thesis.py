"""The thesis's own formulations, written literally in dense numpy: the reference the fast kernel is held to.

- :func:`class1_accelerations`: Eqs. 2.37-2.39 (Class-1, no pins): lambda in closed form (Eq. 2.39d).
- :func:`classk_accelerations`: Eqs. 2.40-2.48 with Appendix C: every Class-k joint split into one node copy
  per bar, the copies tied by N P = D (pinned nodes too), the joint forces Omega from the 3c x 3c system
  of Eq. C.10/C.11, lambda from Eq. 2.41d, and N'' from the reduced-order model of Eq. 2.47.
- :func:`lagrange_accelerations`: M (Eq. 2.39b) and the bar lengths (Eq. 2.16) as one dense saddle-point
  system: the reference where the closed forms of lambda do not hold (point masses on bar nodes).

Slow (dense, rebuilt per call) and meant for verification, not for simulation. It stands on its own: the
bar lengths, the inertias J (Eq. 2.12) and the mass matrix M (Eq. 2.39b) are assembled here from the bar
masses, radii and the reference node matrix, not taken from :class:`~structures.model.Structure`, so that a
wrong inertia or mass matrix on the main path cannot pass the cross-checks.

Typos of the thesis met on the way (the code follows the corrected form):
- Eq. 2.27 prints ``B J^-2 |B'^T B'|``; it is ``B J l^-2 |B'^T B'|`` (Eqs. 2.26, 2.28).
- Eq. 2.50 prints V = -m g (y1 + y2); with y up it is +m g (y1 + y2) (Eqs. 2.52-2.53 are right).
- Eq. 2.48's second line drops the N''-term only because N'' U1 = 0 (Eq. 2.45).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .model import Structure

__all__ = ["class1_accelerations", "classk_accelerations", "class1_gamma_mu", "SplitStructure", "split_nodes",
           "bar_lengths", "bar_inertia", "mass_matrix", "lagrange_accelerations"]


def _diag_floor(X: np.ndarray) -> np.ndarray:
    """The thesis's floor operator: keep the diagonal of a square matrix, as a vector."""
    return np.diag(X).copy()


def bar_lengths(structure: Structure) -> np.ndarray:
    """(beta,) bar lengths l = ||b_i||, m, of the reference node matrix: the columns of B = N Cb^T (Eq. 2.16)."""
    return np.sqrt(np.sum((structure.N @ structure.Cb.T) ** 2, axis=0))


def bar_inertia(structure: Structure) -> np.ndarray:
    """(beta,) J, kg (Section 2.3, Eq. 2.12): a bar of mass m_b, length l and radius r_b has the transverse
    moment of inertia I_b = m_b l^2 / 12 + m_b r_b^2 / 4 about its centre, and h = I_b omega_b with
    omega_b = b x b' / l^2 (Eq. 2.11) gives h = J b x b' with J = I_b / l^2."""
    m, r, l = structure.bar_mass, structure.bar_radius, bar_lengths(structure)
    I_b = m * l**2 / 12.0 + m * r**2 / 4.0  # kg m^2
    return I_b / l**2


def mass_matrix(Cb: np.ndarray, J: np.ndarray, m: np.ndarray, node_mass: np.ndarray | None = None) -> np.ndarray:
    """M = Cb^T J^ Cb + Cr^T m^ Cr (Eq. 2.39b, Cr = |Cb| / 2 as in Eq. 2.22), kg, plus the point masses
    ``node_mass`` on the diagonal (nodes of Cb's columns; none in the thesis)."""
    Cr = np.abs(Cb) / 2.0
    M = Cb.T @ np.diag(J) @ Cb + Cr.T @ np.diag(m) @ Cr
    if node_mass is not None:
        M = M + np.diag(node_mass)
    return M


def _check_bar_point_masses(s: Structure, what: str) -> None:
    """The closed forms of lambda (Eqs. 2.39d, 2.41d) come from the bar's own dynamics (Eq. 2.14): a point
    mass on a bar's node changes them, so it is refused (a point mass on a node of no bar is fine)."""
    on_bar = np.flatnonzero((s.bars_per_node > 0) & (s.node_mass > 0))
    if len(on_bar):
        raise ValueError(f"{what} holds for bars without point masses (node {on_bar[0]} has one); "
                         "use lagrange_accelerations")


def _class1_setup(s: Structure, N: np.ndarray, Nd: np.ndarray, W: np.ndarray | None, what: str):
    """W (zeros if None), B, B', S (Section 2.4) for the Class-1 forms, which take no pins."""
    if s.class_k > 1 or s.pinned:
        raise ValueError(f"{what} holds for Class-1 structures without pins only")
    _check_bar_point_masses(s, what)
    W = np.zeros_like(N) if W is None else W
    return W, N @ s.Cb.T, Nd @ s.Cb.T, N @ s.Cs.T


def class1_accelerations(structure: Structure, N: np.ndarray, Nd: np.ndarray, gamma: np.ndarray,
                         W: np.ndarray | None = None) -> np.ndarray:
    """(3, n) N'' of a Class-1 structure without pins by Eq. 2.39 (lambda in closed form, Eq. 2.39d)."""
    s = structure
    W, B, Bd, S = _class1_setup(s, N, Nd, W, "Eq. 2.39")
    Cb, Cs = s.Cb, s.Cs
    l, J = bar_lengths(s), bar_inertia(s)
    F = W - S @ np.diag(gamma) @ Cs  # Eq. 2.37
    lam = -J / l**2 * _diag_floor(Bd.T @ Bd) - 0.5 / l**2 * _diag_floor(B.T @ F @ Cb.T)  # Eq. 2.39d
    K = Cs.T @ np.diag(gamma) @ Cs - Cb.T @ np.diag(lam) @ Cb  # Eq. 2.39c
    return (W - N @ K) @ np.linalg.inv(mass_matrix(Cb, J, s.bar_mass, s.node_mass))  # Eq. 2.39a


@dataclass(frozen=True)
class SplitStructure:
    """A structure with every shared node split into one copy per bar (thesis Section 2.5).

    copies[i]: the split-node indices of user node i; first[i] = copies[i][0].
    Cb, Cs, Cr: (beta, n_s), (alpha, n_s), (beta, n_s) on the split nodes (bar i: copies i and beta + i as in
    Section 2.4's N = [N1 N2]; a node in no bar gets one copy at the end).
    P (n_s, c), D (3, c): N_s P = D (Eq. 2.40): copy - first copy = 0 for shared nodes, copy = position for
    pinned nodes. M (n_s, n_s): Eq. 2.41b on the copies (point masses on the first copy).
    """

    copies: tuple[tuple[int, ...], ...]
    first: np.ndarray
    Cb: np.ndarray
    Cs: np.ndarray
    Cr: np.ndarray
    M: np.ndarray
    J: np.ndarray
    P: np.ndarray
    D: np.ndarray

    def split(self, X: np.ndarray) -> np.ndarray:
        """(3, n_s) copies of the user-numbered (3, n) X (node positions or velocities)."""
        out = np.zeros((X.shape[0], self.M.shape[0]))
        for i, cs in enumerate(self.copies):
            out[:, list(cs)] = X[:, [i]]
        return out

    def loads(self, W: np.ndarray) -> np.ndarray:
        """(3, n_s) external forces: each user node's load on its first copy."""
        out = np.zeros((3, self.M.shape[0]))
        out[:, self.first] = W
        return out


def split_nodes(structure: Structure) -> SplitStructure:
    """Split the joints of ``structure`` the thesis's way (Eq. 2.40)."""
    s = structure
    beta = s.beta
    copies: list[list[int]] = [[] for _ in range(s.n)]
    for i, (a, b) in enumerate(s.bars):
        copies[a].append(i)
        copies[b].append(beta + i)
    extra = 2 * beta
    for i in range(s.n):
        if not copies[i]:
            copies[i].append(extra)
            extra += 1
    n_s = extra
    first = np.array([c[0] for c in copies])
    Cb = np.zeros((beta, n_s))
    Cb[np.arange(beta), np.arange(beta)] = -1.0
    Cb[np.arange(beta), beta + np.arange(beta)] = 1.0
    Cr = np.abs(Cb) / 2.0
    Cs = np.zeros((s.alpha, n_s))
    for j, (a, b) in enumerate(s.strings):
        Cs[j, first[a]] = -1.0
        Cs[j, first[b]] = 1.0
    cols, dcols = [], []
    for i, cs in enumerate(copies):
        if i in s.pinned:
            for c in cs:
                p = np.zeros(n_s)
                p[c] = 1.0
                cols.append(p)
                dcols.append(s.N[:, i])
        else:
            for c in cs[1:]:
                p = np.zeros(n_s)
                p[cs[0]], p[c] = 1.0, -1.0
                cols.append(p)
                dcols.append(np.zeros(3))
    P = np.array(cols).T if cols else np.zeros((n_s, 0))
    D = np.array(dcols).T if dcols else np.zeros((3, 0))
    J = bar_inertia(s)
    M = mass_matrix(Cb, J, s.bar_mass)  # Eq. 2.41b
    M[first, first] += s.node_mass
    return SplitStructure(tuple(tuple(c) for c in copies), first, Cb, Cs, Cr, M, J, P, D)


def classk_accelerations(structure: Structure, N: np.ndarray, Nd: np.ndarray, gamma: np.ndarray,
                         W: np.ndarray | None = None, return_all: bool = False):
    """(3, n) N'' by the thesis's Class-k path (Eqs. 2.40-2.48, App. C), in the user's numbering.

    With ``return_all`` also returns a dict with the split-node N'' (3, n_s), Omega (3, c), lambda (beta,)
    and the constraint acceleration N''_s P (should vanish).
    """
    s = structure
    _check_bar_point_masses(s, "Eq. 2.41d")
    sp = split_nodes(s)
    Ns, Nds = sp.split(N), sp.split(Nd)
    W = np.zeros_like(N) if W is None else W
    Ws = sp.loads(W)
    Cb, Cs, M, P = sp.Cb, sp.Cs, sp.M, sp.P
    c = P.shape[1]
    B, Bd, S = Ns @ Cb.T, Nds @ Cb.T, Ns @ Cs.T
    l = bar_lengths(s)
    l2inv = np.diag(1.0 / l**2)
    Jh = np.diag(sp.J)
    G = np.diag(gamma)
    Minv = np.linalg.inv(M)
    # Eq. 2.42: P = U Sigma V^T; U1 spans the constrained directions, U2 the motion space.
    U, sig, Vt = np.linalg.svd(P, full_matrices=True)
    U1, U2 = U[:, :c], U[:, c:]
    if c:
        # Appendix C: (1/2) B |l^-2 B^T Omega Cc| Dd - Omega Ee = Aa  (Eq. C.5)
        Cc = P.T @ Cb.T  # (c, beta)
        Dd = Cb @ Minv @ U1  # (beta, c)
        Ee = P.T @ Minv @ U1  # (c, c)
        inner = 0.5 * l2inv @ B.T @ (S @ G @ Cs - Ws) @ Cb.T - l2inv @ Jh @ Bd.T @ Bd
        Aa = (-S @ G @ Cs @ Minv @ U1 + B @ np.diag(np.diag(inner)) @ Cb @ Minv @ U1 + Ws @ Minv @ U1)
        # Eq. C.10: sum_j ( sum_i b_mi Dd_in Cc_ji / (2 l_i^2) b_i^T - Ee_jn e_m^T ) omega_j = Aa_mn
        Theta = np.zeros((3, c, c, 3))  # rows (m, n), columns (j, component)
        for i in range(s.beta):
            Theta += np.einsum("m,n,j,k->mnjk", B[:, i], Dd[i], Cc[:, i], B[:, i]) / (2.0 * l[i] ** 2)
        Theta -= np.einsum("jn,mk->mnjk", Ee, np.eye(3))
        omega = np.linalg.solve(Theta.reshape(3 * c, 3 * c), Aa.reshape(3 * c))
        Omega = omega.reshape(c, 3).T  # (3, c): column j is omega_j
    else:
        Omega = np.zeros((3, 0))
    F = Ws + Omega @ P.T - S @ G @ Cs
    lam = -np.diag(Jh @ l2inv @ Bd.T @ Bd) - 0.5 * np.diag(l2inv @ B.T @ F @ Cb.T)  # Eq. 2.41d
    K = Cs.T @ G @ Cs - Cb.T @ np.diag(lam) @ Cb  # Eq. 2.41c
    # Reduced-order dynamics, Eq. 2.47: eta2'' M2 + eta2 K2 = W U2 - eta1 U1^T K U2
    eta1, eta2 = Ns @ U1, Ns @ U2
    M2, K2 = U2.T @ M @ U2, U2.T @ K @ U2
    Wt = Ws @ U2 - eta1 @ U1.T @ K @ U2
    eta2dd = (Wt - eta2 @ K2) @ np.linalg.inv(M2)
    Ndd_s = eta2dd @ U2.T  # eta1'' = 0 (Eq. 2.45)
    Ndd = Ndd_s[:, sp.first]
    if return_all:
        return Ndd, {"Ndd_split": Ndd_s, "Omega": Omega, "lambda": lam, "NddP": Ndd_s @ P,
                     "direct": (Ws + Omega @ P.T - Ns @ K) @ Minv}
    return Ndd


def lagrange_accelerations(structure: Structure, N: np.ndarray, Nd: np.ndarray, gamma: np.ndarray,
                           W: np.ndarray | None = None) -> np.ndarray:
    """(3, n) N'' from the kinetic energy 1/2 tr(N' M N'^T) (M of Eq. 2.39b with the point masses on its
    diagonal) and the bar-length constraints |b_i|^2 = l_i^2 (Eq. 2.16) by Lagrange multipliers, as one dense
    saddle-point system on the free node coordinates (pinned nodes fixed):

        [ M_ff (x) I3   A^T ] [ vec N''_f ]   [ vec F_f   ]
        [ A             0   ] [ nu        ] = [ -|b_i'|^2 ],   F = W - S diag(gamma) Cs  (Eq. 2.37),

    A's row i holding b_i^T at bar i's free second end and -b_i^T at its free first end (b_i . b_i'' =
    -|b_i'|^2, Eq. 2.17). Not the thesis's closed forms: valid with point masses on bar nodes too, which
    Eqs. 2.39d and 2.41d assume away. Pinned nodes have N'' = 0.
    """
    s = structure
    W = np.zeros_like(N) if W is None else W
    free = np.flatnonzero(~s.pinned_mask)
    col = np.full(s.n, -1)
    col[free] = np.arange(len(free))
    M = mass_matrix(s.Cb, bar_inertia(s), s.bar_mass, s.node_mass)[np.ix_(free, free)]
    F = W - N @ s.Cs.T @ np.diag(gamma) @ s.Cs
    bars = [i for i, (a, b) in enumerate(s.bars) if col[a] >= 0 or col[b] >= 0]
    nf = 3 * len(free)
    A = np.zeros((len(bars), nf))
    rhs = np.zeros(len(bars))
    for r, i in enumerate(bars):
        a, b = s.bars[i]
        bv, bdv = N[:, b] - N[:, a], Nd[:, b] - Nd[:, a]
        if col[b] >= 0:
            A[r, 3 * col[b]:3 * col[b] + 3] = bv
        if col[a] >= 0:
            A[r, 3 * col[a]:3 * col[a] + 3] = -bv
        rhs[r] = -bdv @ bdv
    K = np.block([[np.kron(M, np.eye(3)), A.T], [A, np.zeros((len(bars), len(bars)))]])
    x = np.linalg.solve(K, np.concatenate([F[:, free].T.reshape(-1), rhs]))
    Ndd = np.zeros_like(N, dtype=float)
    Ndd[:, free] = x[:nf].reshape(len(free), 3).T
    return Ndd


def class1_gamma_mu(structure: Structure, N: np.ndarray, Nd: np.ndarray, L: np.ndarray, R: np.ndarray,
                    Ybar: np.ndarray, Psi: np.ndarray, Theta: np.ndarray,
                    W: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Gamma (j h, alpha) and mu (j h,) of Eq. 3.17 for a Class-1 structure without pins (U2 = I, M2 = M,
    Omega = 0), with Lambda and tau of Eq. 3.10, written literally. Rows: node of interest i, then axis.

    The thesis's system is the negative of ``structures.control``'s (it keeps L N K M^-1 R on the left of
    Eq. 3.12, we keep L N'' R): the same equations, Gamma_thesis = -Gamma, mu_thesis = -mu. Its error
    dynamics have no feed-forward terms (Eq. 3.11).
    """
    s = structure
    W, B, Bd, S = _class1_setup(s, N, Nd, W, "this literal form of Eq. 3.17")
    Cb, Cs = s.Cb, s.Cs
    l, J = bar_lengths(s), bar_inertia(s)
    Minv = np.linalg.inv(mass_matrix(Cb, J, s.bar_mass, s.node_mass))
    beta = s.beta
    E = np.eye(beta)
    # Eq. 3.10: lambda = Lambda gamma + tau
    Lam = np.array([0.5 / l[i] ** 2 * B[:, i] @ S @ np.diag(Cs @ Cb.T @ E[:, i]) for i in range(beta)])
    tau = np.array([-J[i] / l[i] ** 2 * Bd[:, i] @ Bd[:, i] - 0.5 / l[i] ** 2 * B[:, i] @ W @ Cb.T @ E[:, i]
                    for i in range(beta)])
    h = R.shape[1]
    Gs, mus = [], []
    for i in range(h):
        e = np.eye(h)[:, i]
        cs = np.diag(Cs @ Minv @ R @ e)
        cb = np.diag(Cb @ Minv @ R @ e)
        Gs.append(L @ N @ Cs.T @ cs - L @ N @ Cb.T @ cb @ Lam)
        mus.append((L @ W @ Minv @ R + L @ Nd @ R @ Psi + (L @ N @ R - Ybar) @ Theta) @ e
                   + L @ N @ Cb.T @ cb @ tau)
    return np.vstack(Gs), np.concatenate(mus)
