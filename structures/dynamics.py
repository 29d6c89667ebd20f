"""Class-1 and Class-k rigid-bar dynamics in non-minimal node coordinates (thesis Ch. 2, App. A, App. C).

The thesis writes the motion as  N'' M + N K = W + Omega P^T  (Eq. 2.41a) with
K = Cs^T diag(gamma) Cs - Cb^T diag(lambda) Cb  (Eq. 2.41c), splitting every Class-k joint into k coincident
copies tied by N P = D (Eq. 2.40) and solving a 3c x 3c system for the joint forces Omega (App. C).

Here the shared nodes stay merged (one column of N per physical node), which is the same mechanics with the
joint forces eliminated: the kinetic energy 1/2 tr(N' M N'^T) with M = Cb^T J Cb + Cr^T m Cr (Eq. 2.39b)
summed over the bars that meet at a node is exactly the split-node kinetic energy restricted to N P = D.
Pinned nodes are removed from the unknowns (their reactions are not needed for the motion). The only
multipliers left are the bar force densities lambda, one per bar, fixed by the second derivative of the
length constraint b_i^T b_i'' = -|b_i'|^2 (Eq. 2.17):

    N''_f = (W - S diag(gamma) Cs + B diag(lambda) Cb)_f M_ff^-1            (Eqs. 2.37, 2.39a)
    [(B^T B) o (Cb_f M_ff^-1 Cb_f^T)] lambda = -|B'|^2 - diag(B^T Y Cb^T)    (from Eq. 2.17)

with Y = (W - S diag(gamma) Cs)_f M_ff^-1 and o the elementwise product. M_ff is constant, so its inverse,
G = Cb_f M_ff^-1 Cb_f^T and H = Cb_f M_ff^-1 are made once. M_ff is block diagonal over the groups of nodes
that bars connect (a rigid-bar cluster, or a single point mass), so everything is done per cluster: the
beta x beta system splits into one small dense system per cluster. ``structures.thesis`` implements the
thesis's split-node path literally; the tests show both give the same accelerations to 1e-10.

For a Class-1 structure with no pins, the cluster systems are 1 x 1 and lambda reduces to Eq. 2.39d.

The compiled kernels live in ``structures.kernels`` (all of them in one module, see there why); the string
law (App. A) and its inverse in ``structures.strings``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import connected_components

from .kernels import _accel
from .model import Structure, StructureError, column_norms
from .strings import force_densities, string_arrays

__all__ = ["Dynamics", "gravity_forces"]


def gravity_forces(structure: Structure, g: np.ndarray) -> np.ndarray:
    """(3, n) node forces W of uniform gravity g (3,), m/s^2, N.

    A uniform bar's weight m g is equivalent to m g / 2 at each end (the generalised force of m g at the
    centre r = N Cr^T, Eq. 2.22); point masses carry their own weight.
    """
    g = np.asarray(g, dtype=float).reshape(3)
    half = np.repeat(structure.bar_mass / 2.0, 2)  # Cr^T m: half of each bar's mass at each end
    node_m = np.bincount(structure.bars.reshape(-1), weights=half, minlength=structure.n) + structure.node_mass
    return g[:, None] * node_m[None, :]


def _kernel_array(a: np.ndarray, dtype: type) -> np.ndarray:
    """``a`` as the compiled kernels take every array: C-contiguous, writable, of ``dtype`` (one type, so one
    specialisation of each kernel is compiled)."""
    return np.require(a, dtype=dtype, requirements=["C", "W"])


@dataclass(frozen=True)
class _Clusters:
    """Flat (CSR-like) description of the rigid-bar clusters, for the compiled kernels."""

    node_ptr: np.ndarray  # (C+1,) offsets into nodes
    nodes: np.ndarray  # (n_free,) free node indices grouped by cluster
    bar_ptr: np.ndarray  # (C+1,) offsets into bars
    bars: np.ndarray  # (beta_active,) bar indices grouped by cluster
    minv_ptr: np.ndarray  # (C+1,) offsets of the n_c x n_c blocks of M_ff^-1
    minv: np.ndarray
    g_ptr: np.ndarray  # (C+1,) offsets of the beta_c x beta_c blocks of G
    g: np.ndarray
    h_ptr: np.ndarray  # (C+1,) offsets of the beta_c x n_c blocks of H
    h: np.ndarray
    sizes: np.ndarray  # (C, 2) nodes and bars per cluster


def _clusters(structure: Structure) -> _Clusters:
    n, free, pm = structure.n, structure.free, structure.pinned_mask
    act = structure.active_bars
    bars = structure.bars
    both_free = act[~pm[bars[act, 0]] & ~pm[bars[act, 1]]] if len(act) else act
    adj = csr_matrix((np.ones(len(both_free)), (bars[both_free, 0], bars[both_free, 1])), shape=(n, n))
    _, label = connected_components(adj, directed=False)
    # cluster id for each free node, renumbered 0..C-1 in order of first appearance
    ids: dict[int, int] = {}
    node_cluster = np.full(n, -1)
    for j in free:
        node_cluster[j] = ids.setdefault(int(label[j]), len(ids))
    C = len(ids)
    bar_cluster = np.array([node_cluster[bars[i, 0]] if not pm[bars[i, 0]] else node_cluster[bars[i, 1]]
                            for i in act], dtype=np.int64)
    M = structure.mass_matrix_sparse
    node_ptr, bar_ptr, minv_ptr, g_ptr, h_ptr = ([0] for _ in range(5))
    nodes_l, bars_l, minv_l, g_l, h_l, sizes = [], [], [], [], [], []
    # members of each cluster, in increasing index order (a stable sort: linear in n, not n x clusters)
    free_c = node_cluster[free]
    node_groups = np.split(free[np.argsort(free_c, kind="stable")], np.cumsum(np.bincount(free_c, minlength=C))[:-1])
    bar_groups = np.split(act[np.argsort(bar_cluster, kind="stable")],
                          np.cumsum(np.bincount(bar_cluster, minlength=C))[:-1]) if len(act) else \
        [np.zeros(0, dtype=np.int64)] * C
    diag = M.diagonal()
    for c in range(C):
        nc, bc = node_groups[c], bar_groups[c]
        Mc = np.array([[diag[nc[0]]]]) if len(nc) == 1 else M[nc][:, nc].toarray()  # a point mass: 1 x 1
        try:
            Minv = np.linalg.inv(Mc)
        except np.linalg.LinAlgError:
            raise StructureError(f"nodes[{nc[0]}]: the mass matrix of its bar cluster is singular") from None
        Cbc = np.zeros((len(bc), len(nc)))  # Cb restricted to the cluster: -1 at a free first end, +1 second
        pos = {int(j): q for q, j in enumerate(nc)}
        for r, i in enumerate(bc):
            a, b = bars[i]
            if int(a) in pos:
                Cbc[r, pos[int(a)]] = -1.0
            if int(b) in pos:
                Cbc[r, pos[int(b)]] = 1.0
        H = Cbc @ Minv  # (beta_c, n_c)  Cb_f M_ff^-1
        G = H @ Cbc.T  # (beta_c, beta_c)  Cb_f M_ff^-1 Cb_f^T
        nodes_l.append(nc)
        bars_l.append(bc)
        minv_l.append(Minv.ravel())
        g_l.append(G.ravel())
        h_l.append(H.ravel())
        sizes.append((len(nc), len(bc)))
        node_ptr.append(node_ptr[-1] + len(nc))
        bar_ptr.append(bar_ptr[-1] + len(bc))
        minv_ptr.append(minv_ptr[-1] + Minv.size)
        g_ptr.append(g_ptr[-1] + G.size)
        h_ptr.append(h_ptr[-1] + H.size)

    def cat(parts: list, dtype: type) -> np.ndarray:
        return np.ascontiguousarray(np.concatenate(parts).astype(dtype)) if parts else np.zeros(0, dtype)

    return _Clusters(
        node_ptr=np.array(node_ptr, np.int64), nodes=cat(nodes_l, np.int64),
        bar_ptr=np.array(bar_ptr, np.int64), bars=cat(bars_l, np.int64),
        minv_ptr=np.array(minv_ptr, np.int64), minv=cat(minv_l, float),
        g_ptr=np.array(g_ptr, np.int64), g=cat(g_l, float),
        h_ptr=np.array(h_ptr, np.int64), h=cat(h_l, float),
        sizes=np.array(sizes, np.int64).reshape(-1, 2),
    )


# ---------------------------------------------------------------------------------------------- API
class Dynamics:
    """The equations of motion of one structure under constant external forces, built once per run.

    Args:
        structure: the structure.
        W: (3, n) constant external node forces, N (Eq. 2.37); default none.
        gravity: (3,) uniform gravity, m/s^2, added to W through :func:`gravity_forces`.

    All methods take and return arrays in the user's node numbering: N, Nd, Ndd are (3, n) in m, m/s,
    m/s^2; gamma is (alpha,) in N/m; lambda is (beta,) in N/m.
    """

    def __init__(self, structure: Structure, W: np.ndarray | None = None, gravity: np.ndarray | None = None):
        self.structure = structure
        #: (3,) m/s^2 or None: the uniform gravity folded into W (kept for what a run records)
        self.gravity = None if gravity is None else np.array(gravity, dtype=float).reshape(3)
        n = structure.n
        W_total = np.zeros((3, n)) if W is None else np.array(W, dtype=float).reshape(3, n)
        if gravity is not None:
            W_total = W_total + gravity_forces(structure, gravity)
        W_total[:, structure.pinned_mask] = 0.0  # loads on pinned nodes go straight to the support
        self.W = np.ascontiguousarray(W_total)
        self.clusters = _clusters(structure)
        s = structure
        cl = self.clusters
        # Arrays handed to the compiled kernels (also by structures.integrate).
        #: (e0, e1, l^2): bar ends and squared lengths, (beta,) each
        #: (copies, C-contiguous and writable: a one-bar column of the read-only structure would be a read-only
        #: view, another type for numba, compiled again)
        self.bar_args = (_kernel_array(s.bars[:, 0], np.int64), _kernel_array(s.bars[:, 1], np.int64),
                         _kernel_array(s.bar_lengths**2, float))
        #: (s0, s1, k, z, rho): string ends and properties, (alpha,) each (structures.strings.string_arrays)
        self.string_args = string_arrays(s)
        #: cluster tables (see _Clusters)
        self.cluster_args = (cl.node_ptr, cl.nodes, cl.bar_ptr, cl.bars, cl.minv_ptr, cl.minv,
                             cl.g_ptr, cl.g, cl.h_ptr, cl.h)
        self._check_regular()

    def _check_regular(self) -> None:
        """Refuse bar frameworks whose multiplier matrix is singular at the reference configuration: the
        structure's own verdict first (:meth:`Structure.check_self_stress`, as ``info`` gives it), then the
        conditioning of the matrices the kernels solve."""
        self.structure.check_self_stress()
        cl, s = self.clusters, self.structure
        N = s.N
        for c in range(len(cl.sizes)):
            bars = cl.bars[cl.bar_ptr[c]:cl.bar_ptr[c + 1]]
            if len(bars) == 0:
                continue
            B = (N[:, s.bars[bars, 1]] - N[:, s.bars[bars, 0]])
            G = cl.g[cl.g_ptr[c]:cl.g_ptr[c + 1]].reshape(len(bars), len(bars))
            A = (B.T @ B) * G
            if np.linalg.cond(A) > 1e12:
                raise StructureError(
                    f"bars[{bars[0]}]: the bars of its cluster ({len(bars)} bars) have a self-stress "
                    "(redundant length constraints); the bar forces are not unique")

    # -- pieces of the model -------------------------------------------------------------------------
    def string_force_densities(self, N: np.ndarray, Nd: np.ndarray,
                               rest_length: np.ndarray | None = None) -> np.ndarray:
        """(alpha,) force densities of the elastic strings, N/m (Eq. A.2; slack strings 0), with the
        structure's rest lengths or the (alpha,) ``rest_length`` given, m."""
        return force_densities(N, Nd, *self.string_args_with(rest_length))

    def string_args_with(self, rest_length: np.ndarray | None) -> tuple[np.ndarray, ...]:
        """:attr:`string_args` with the (alpha,) rest lengths ``rest_length``, m, in place of the structure's
        (None: unchanged)."""
        if rest_length is None:
            return self.string_args
        return (*self.string_args[:4], np.require(rest_length, dtype=float, requirements=["C", "W"]))

    def accelerations(self, N: np.ndarray, Nd: np.ndarray, gamma: np.ndarray | None = None,
                      return_lambda: bool = False):
        """(3, n) node accelerations N'' (Eq. 2.41a); gamma None means the strings' elastic law (Eq. A.2).

        With ``return_lambda`` also returns the (beta,) bar force densities lambda (0 for bars pinned at
        both ends, which carry no dynamics).
        """
        N = np.ascontiguousarray(N, dtype=float)
        Nd = np.ascontiguousarray(Nd, dtype=float)
        g = self.string_force_densities(N, Nd) if gamma is None else np.ascontiguousarray(gamma, float)
        Ndd = np.zeros_like(N)
        lam = np.zeros(self.structure.beta)
        self.accelerations_into(N, Nd, g, Ndd, lam)
        return (Ndd, lam) if return_lambda else Ndd

    def accelerations_into(self, N: np.ndarray, Nd: np.ndarray, gamma: np.ndarray, Ndd: np.ndarray,
                           lam: np.ndarray) -> None:
        """Hot-path form of :meth:`accelerations`: contiguous float arrays in, results written in place."""
        e0, e1, _ = self.bar_args
        _accel(N, Nd, gamma, self.W, e0, e1, self.string_args[0], self.string_args[1], *self.cluster_args,
               Ndd, lam)

    # -- invariants ----------------------------------------------------------------------------------
    def energy(self, N: np.ndarray, Nd: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(kinetic, potential) energy, J, of states N, Nd (..., 3, n) (one state or a block of samples):
        1/2 tr(N' M N'^T); 1/2 sum k (|s| - rho)_+^2 - tr(W^T N). The one implementation (the trajectory's
        ``energy`` and ``kinetic`` columns are computed with it)."""
        s = self.structure
        N, Nd = np.asarray(N, dtype=float), np.asarray(Nd, dtype=float)
        P = (s.mass_matrix_sparse @ Nd.reshape(-1, s.n).T).T.reshape(Nd.shape)  # N' M (M symmetric)
        T = 0.5 * np.einsum("...dj,...dj->...", Nd, P)
        L = column_norms(N[..., s.strings[:, 1]] - N[..., s.strings[:, 0]])
        V = 0.5 * np.sum(s.stiffness * np.maximum(L - s.rest_length, 0.0) ** 2, axis=-1) \
            - np.einsum("dj,...dj->...", self.W, N)
        return T, V

