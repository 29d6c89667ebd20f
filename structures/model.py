"""The immutable description of a tensegrity structure (the thesis's N, Cb, Cs and member properties).

A :class:`Structure` is what is built: nodes, bars, strings, pins and their physical properties. It holds
no simulation state; that lives in :class:`State` (and in :class:`structures.simulate.Trajectory`), the way
MuJoCo keeps ``MjData`` apart from ``MjModel``.

Conventions (thesis Section 2.4):
- ``N``: (3, n) node matrix, metres; column i is node i (0-based here, ``n{i+1}`` in the thesis).
- bar i joins ``bars[i] = (a, b)``; its vector is ``b_i = n_b - n_a`` so that ``B = N Cb^T`` with
  ``Cb[i, a] = -1``, ``Cb[i, b] = +1``.
- string j joins ``strings[j] = (a, b)``; ``s_j = n_b - n_a`` and ``S = N Cs^T`` likewise.
- ``Cr[i, a] = Cr[i, b] = 1/2`` locates bar centres, ``R = N Cr^T`` (Eq. 2.22).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterable, Sequence
from functools import cached_property
from typing import Any

import numpy as np

__all__ = ["Structure", "State", "StructureError", "column_dots", "column_norms", "connectivity_matrix",
           "member_lengths", "MAX_DENSE_BYTES", "node_ref", "out_of_range"]

#: Defaults for member properties (documented in the README).
DEFAULT_BAR_MASS = 1.0  # kg
DEFAULT_BAR_RADIUS = 0.0  # m: thin-rod inertia J = m/12
DEFAULT_STIFFNESS = 100.0  # N/m (the thesis's k)
DEFAULT_DAMPING = 0.0  # N s/m (the thesis's z)


class StructureError(ValueError):
    """A user mistake in a structure or scenario: the message names the field and the member."""


def _fail(field: str, message: str) -> None:
    raise StructureError(f"{field}: {message}")


def node_ref(i: int, labels: Sequence[str] = ()) -> str:
    """A node named in a message: its 0-based index as the files write it, and the label a person reads,
    e.g. ``"node index 2 (n3)"`` (the thesis's 1-based label unless ``labels`` names it otherwise)."""
    label = labels[i] if 0 <= i < len(labels) else f"n{i + 1}"
    return f"node index {i} ({label})"


def out_of_range(i: int, n: int) -> str:
    """Why node index ``i`` is refused by a structure of ``n`` nodes (indices 0-based, labels 1-based)."""
    return f"node index {i} is out of range (the structure has {n} nodes: indices 0..{n - 1}, n1..n{n})"


#: dense matrices (Cb, Cs, Cr, M, Jacobians) larger than this are refused, bytes: they would not fit
MAX_DENSE_BYTES = 512 * 2**20
#: the rank of one bar cluster's rigidity matrix (rows x cols x min) is refused above this many operations
#: (2000 bars x 6000 coordinates, ~2.4e10, takes ~8 s on two cores)
MAX_RANK_WORK = 3e10


def _check_dense(rows: int, cols: int, what: str) -> None:
    """Refuse a dense float64 rows x cols matrix above :data:`MAX_DENSE_BYTES`, naming the figure."""
    need = 8 * rows * cols
    if need > MAX_DENSE_BYTES:
        raise StructureError(f"{what}: a dense {rows:,} x {cols:,} matrix would take {need / 2**30:.1f} GiB; "
                             f"the limit is {MAX_DENSE_BYTES / 2**30:.1f} GiB (the structure is too large for it)")


def column_dots(U: np.ndarray, V: np.ndarray) -> np.ndarray:
    """(..., k) the dot products of the 3-vectors in the columns of U and V (..., 3, k): the three products
    summed in ``np.sum(U * V, axis=-2)``'s order (the same bits) without a reduction's overhead (a run's
    samples at once: 0.35 -> 0.07 ms for the arm's 501 x 46 strings)."""
    return U[..., 0, :] * V[..., 0, :] + U[..., 1, :] * V[..., 1, :] + U[..., 2, :] * V[..., 2, :]


def column_norms(V: np.ndarray) -> np.ndarray:
    """(..., k) the lengths of the 3-vectors in the columns of V (..., 3, k): ``np.linalg.norm(V, axis=-2)``
    bit for bit (:func:`column_dots`)."""
    return np.sqrt(column_dots(V, V))


def member_lengths(N: np.ndarray, members: np.ndarray) -> np.ndarray:
    """(m,) lengths of the members (bars or strings, (m, 2) node pairs) at node positions N (3, n), m;
    as ``np.linalg.norm`` gives them, and without overflow where the squares would (1e300 coordinates give
    their length, not inf and a warning)."""
    if not len(members):
        return np.zeros(0)
    with np.errstate(over="ignore"):
        d = N[:, members[:, 1]] - N[:, members[:, 0]]
        L = np.linalg.norm(d, axis=0)
    big = np.isinf(L)  # the squares overflowed: take the length without squaring (inf only if it is)
    if big.any():
        with np.errstate(over="ignore"):
            L[big] = np.hypot(np.hypot(d[0, big], d[1, big]), d[2, big])
    return L


def connectivity_matrix(members: np.ndarray, n: int) -> np.ndarray:
    """(m, n) matrix with -1 at each member's first node and +1 at its second (``Cb`` or ``Cs``)."""
    _check_dense(len(members), n, "connectivity matrix")
    C = np.zeros((len(members), n))
    if len(members):
        rows = np.arange(len(members))
        C[rows, members[:, 0]] = -1.0
        C[rows, members[:, 1]] = 1.0
    return C


def _frozen(a: np.ndarray) -> np.ndarray:
    a = np.array(a, copy=True)
    a.setflags(write=False)
    return a


def _float_array(value: Any, field: str) -> np.ndarray:
    """``value`` as a float array; anything that is not numbers (text, objects) is a StructureError naming
    ``field``."""
    if isinstance(value, (str, bytes)):
        _fail(field, f"expected numbers, got {value!r:.40}")
    try:
        return np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        _fail(field, f"expected numbers, got {type(value).__name__}")


def _flat_vector(value: Any, field: str) -> np.ndarray:
    """A stored per-member (or per-node) property as a 1-D float array: a scalar is one value; a matrix
    is refused (not flattened into a vector of the right length by accident)."""
    arr = _float_array(value, field)
    if arr.ndim > 1:
        _fail(field, f"expected a list of values, got shape {arr.shape}")
    return arr.reshape(-1)


def _as_float_vector(value: Any, count: int, field: str, default: float | None) -> np.ndarray:
    if value is None:
        if default is None:
            raise StructureError(f"{field}: required")
        return np.full(count, float(default))
    arr = _float_array(value, field)
    if arr.ndim == 0:
        arr = np.full(count, float(arr))
    if arr.shape != (count,):
        _fail(field, f"expected {count} values, got shape {arr.shape}")
    return arr


def _as_pairs(value: Any, field: str) -> np.ndarray:
    arr = np.asarray(value if value is not None else np.zeros((0, 2)), dtype=float)
    if arr.size == 0:
        return np.zeros((0, 2), dtype=np.int64)
    if arr.ndim != 2 or arr.shape[1] != 2:
        _fail(field, f"expected a list of node pairs, got shape {arr.shape}")
    bad = np.flatnonzero(~np.isfinite(arr).all(axis=1) | (arr != np.round(arr)).any(axis=1))
    if len(bad):
        _fail(f"{field}[{bad[0]}].nodes", f"node indices must be whole numbers, got {arr[bad[0]].tolist()}")
    return arr.astype(np.int64)


@dataclasses.dataclass(frozen=True, eq=False)
class Structure:
    """An immutable tensegrity structure.

    Attributes (arrays are read-only):
        N: (3, n) node coordinates in the reference configuration, metres. Bar lengths are taken from here.
        bars: (beta, 2) node indices of each bar.
        bar_mass: (beta,) kg.  bar_radius: (beta,) m (enters the inertia J of Eq. 2.12).
        strings: (alpha, 2) node indices of each string.
        stiffness: (alpha,) k, N/m.  damping: (alpha,) z, N s/m.  rest_length: (alpha,) rho, m (Eq. A.1).
        pinned: sorted tuple of node indices fixed in space.
        node_mass: (n,) point masses, kg (needed for a free node that belongs to no bar).
        labels: node labels, default ``n1 .. nn`` as in the thesis.
        name: free text.
        meta: free-form metadata (e.g. the preset and parameters it was built from); not used by physics.
    """

    N: np.ndarray
    bars: np.ndarray
    strings: np.ndarray
    bar_mass: np.ndarray
    bar_radius: np.ndarray
    stiffness: np.ndarray
    damping: np.ndarray
    rest_length: np.ndarray
    pinned: tuple[int, ...] = ()
    node_mass: np.ndarray | None = None
    labels: tuple[str, ...] = ()
    name: str = ""
    meta: dict = dataclasses.field(default_factory=dict)

    # ------------------------------------------------------------------ construction
    @classmethod
    def build(
        cls,
        N: Any,
        bars: Any = (),
        strings: Any = (),
        *,
        bar_mass: Any = None,
        bar_radius: Any = None,
        stiffness: Any = None,
        damping: Any = None,
        rest_length: Any = None,
        pinned: Iterable[int] = (),
        node_mass: Any = None,
        labels: Sequence[str] | None = None,
        name: str = "",
        meta: dict | None = None,
    ) -> "Structure":
        """Build from member lists. ``N`` is a (3, n) matrix, or an (n, 2|3) list of points (2D points get z = 0);
        an input with 3 rows is always read as the (3, n) matrix (use :meth:`from_points` for 3 points).

        Scalars broadcast over members. ``rest_length`` defaults to each string's length in ``N``
        (no tension). Raises :class:`StructureError` on any invalid input.
        """
        Nm = _as_node_matrix(N, "nodes")
        n = Nm.shape[1]
        B = _as_pairs(bars, "bars")
        S = _as_pairs(strings, "strings")
        beta, alpha = len(B), len(S)
        bm = _as_float_vector(bar_mass, beta, "bars.mass", DEFAULT_BAR_MASS)
        br = _as_float_vector(bar_radius, beta, "bars.radius", DEFAULT_BAR_RADIUS)
        k = _as_float_vector(stiffness, alpha, "strings.stiffness", DEFAULT_STIFFNESS)
        z = _as_float_vector(damping, alpha, "strings.damping", DEFAULT_DAMPING)
        if rest_length is None:
            _check_indices(S, n, "strings")
            rho = member_lengths(Nm, S)
        else:
            rho = _as_float_vector(rest_length, alpha, "strings.rest_length", None)
        nm = _as_float_vector(node_mass, n, "node_mass", 0.0)
        pins = [int(p) for p in pinned]
        return cls(
            N=Nm, bars=B, strings=S, bar_mass=bm, bar_radius=br, stiffness=k, damping=z,
            rest_length=rho, pinned=tuple(pins), node_mass=nm,
            labels=tuple(labels) if labels is not None else (), name=name, meta=dict(meta or {}),
        )

    @classmethod
    def from_points(cls, points: Any, bars: Any = (), strings: Any = (), **kwargs: Any) -> "Structure":
        """Build from an (n, 2|3) list of points (2D points get z = 0); other arguments as in :meth:`build`.

        Unlike :meth:`build`, never reads the input as a (3, n) matrix, so three points are three nodes.
        """
        P = np.asarray(points, dtype=float)
        if P.ndim != 2 or P.shape[1] not in (2, 3):
            _fail("nodes", f"expected an (n, 2) or (n, 3) list of points, got shape {P.shape}")
        if P.shape[1] == 2:
            P = np.hstack([P, np.zeros((P.shape[0], 1))])
        return cls.build(P.T, bars, strings, **kwargs)

    @classmethod
    def from_matrices(cls, N: Any, Cb: Any, Cs: Any, **kwargs: Any) -> "Structure":
        """Build from the thesis's matrices: ``N`` (3, n), ``Cb`` (beta, n), ``Cs`` (alpha, n).

        Each row of ``Cb``/``Cs`` must hold exactly one -1 (first node) and one +1 (second node).
        Other keyword arguments as in :meth:`build`.
        """
        Nm = _as_node_matrix(N, "N")
        pairs = []
        for field, C in (("Cb", Cb), ("Cs", Cs)):
            C = _float_array(C, field) if np.size(C) else np.zeros((0, Nm.shape[1]))
            if C.ndim == 1:
                C = C[None, :]  # one member
            if C.ndim != 2 or C.shape[1] != Nm.shape[1]:
                _fail(field, f"expected {Nm.shape[1]} columns (one per node), got shape {C.shape}")
            rows = []
            for i, row in enumerate(C):
                neg, pos = np.flatnonzero(row == -1), np.flatnonzero(row == 1)
                if len(neg) != 1 or len(pos) != 1 or np.count_nonzero(row) != 2:
                    _fail(f"{field}[{i}]", "each row needs exactly one -1 and one +1")
                rows.append((neg[0], pos[0]))
            pairs.append(np.array(rows, dtype=np.int64).reshape(-1, 2))
        return cls.build(Nm, pairs[0], pairs[1], **kwargs)

    def __post_init__(self) -> None:
        n = np.asarray(self.N).shape[1] if np.ndim(self.N) == 2 else 0
        nm = self.node_mass if self.node_mass is not None else np.zeros(n)
        object.__setattr__(self, "N", _frozen(np.asarray(self.N, dtype=float)))
        for f in ("bars", "strings"):
            object.__setattr__(self, f, _frozen(np.asarray(getattr(self, f), dtype=np.int64).reshape(-1, 2)))
        for f, field in (("bar_mass", "bars.mass"), ("bar_radius", "bars.radius"), ("stiffness", "strings.stiffness"),
                         ("damping", "strings.damping"), ("rest_length", "strings.rest_length")):
            object.__setattr__(self, f, _frozen(_flat_vector(getattr(self, f), field)))
        object.__setattr__(self, "node_mass", _frozen(_flat_vector(nm, "node_mass")))
        object.__setattr__(self, "pinned", tuple(int(p) for p in self.pinned))
        if not self.labels:
            object.__setattr__(self, "labels", tuple(f"n{i + 1}" for i in range(n)))
        else:
            object.__setattr__(self, "labels", tuple(str(s) for s in self.labels))
        self._validate()

    # ------------------------------------------------------------------ validation
    def _validate(self) -> None:
        N = self.N
        if N.ndim != 2 or N.shape[0] != 3:
            _fail("nodes", f"expected a (3, n) node matrix, got shape {N.shape}")
        n = N.shape[1]
        if n == 0:
            _fail("nodes", "a structure needs at least one node")
        bad = np.flatnonzero(~np.isfinite(N).all(axis=0))
        if len(bad):
            _fail(f"nodes[{bad[0]}]", f"coordinates must be finite numbers, got {N[:, bad[0]].tolist()}")
        for field, members in (("bars", self.bars), ("strings", self.strings)):
            _check_indices(members, n, field)
            seen: dict[tuple[int, int], int] = {}
            for i, (a, b) in enumerate(members):
                key = (min(a, b), max(a, b))
                if key in seen:
                    _fail(f"{field}[{i}]", f"duplicates {field}[{seen[key]}] (both join nodes {key[0]} and {key[1]})")
                seen[key] = i
        beta, alpha = len(self.bars), len(self.strings)
        for field, arr, count in (
            ("bars.mass", self.bar_mass, beta), ("bars.radius", self.bar_radius, beta),
            ("strings.stiffness", self.stiffness, alpha), ("strings.damping", self.damping, alpha),
            ("strings.rest_length", self.rest_length, alpha), ("node_mass", self.node_mass, n),
        ):
            group, prop = field.split(".") if "." in field else (field, "")
            if arr.shape != (count,):
                _fail(field, f"expected {count} values, got {arr.shape[0]}")
            where = f"{group}[{{}}].{prop}" if prop else f"{group}[{{}}]"
            bad = np.flatnonzero(~np.isfinite(arr))
            if len(bad):
                _fail(where.format(bad[0]), f"must be a finite number, got {arr[bad[0]]}")
            bad = np.flatnonzero(arr < 0)
            if len(bad):
                _fail(where.format(bad[0]), f"must not be negative, got {arr[bad[0]]}")
        if beta:
            lengths = self.bar_lengths
            scale = max(1.0, float(np.abs(N).max()))
            bad = np.flatnonzero(lengths <= 1e-12 * scale)
            if len(bad):
                a, b = self.bars[bad[0]]
                if lengths[bad[0]] == 0:
                    _fail(f"bars[{bad[0]}]", f"zero length: nodes {a} and {b} coincide")
                _fail(f"bars[{bad[0]}]", f"length {lengths[bad[0]]:.3g} m is negligible next to the coordinates "
                                         f"(up to {scale:.3g} m): nodes {a} and {b} nearly coincide")
            bad = np.flatnonzero(~np.isfinite(lengths))
            if len(bad):
                _fail(f"bars[{bad[0]}]", "its length overflows (coordinates too far apart)")
            bad = np.flatnonzero(self.bar_mass <= 0)
            if len(bad):
                _fail(f"bars[{bad[0]}].mass", "must be positive")
            bad = np.flatnonzero(~np.isfinite(self.J))
            if len(bad):
                _fail(f"bars[{bad[0]}].radius", f"{self.bar_radius[bad[0]]:.3g} m gives an inertia that overflows "
                                               f"(a bar of length {lengths[bad[0]]:.3g} m)")
        pins = self.pinned
        for i, p in enumerate(pins):
            if not 0 <= p < n:
                _fail(f"pinned[{i}]", out_of_range(int(p), n))
        if len(set(pins)) != len(pins):
            dup = next(p for p in pins if pins.count(p) > 1)
            _fail("pinned", f"{node_ref(int(dup))} is pinned twice")
        if len(self.labels) != n:
            _fail("labels", f"expected {n} labels, got {len(self.labels)}")
        # A free node with no mass has no dynamics: it must belong to a bar or carry a point mass.
        in_bar = np.zeros(n, dtype=bool)
        in_bar[self.bars.reshape(-1)] = True
        massless = np.flatnonzero(~in_bar & (self.node_mass <= 0) & ~self.pinned_mask)
        if len(massless):
            _fail(f"nodes[{massless[0]}]", "free node with no mass: it belongs to no bar; pin it or give it a node_mass")
        # A bar with both ends pinned carries no dynamics; it is kept but left out of the solve.
        if not isinstance(self.meta, dict):
            _fail("meta", f"expected an object (a dict), got {type(self.meta).__name__}")
        _check_nesting(self.meta, "meta")

    # ------------------------------------------------------------------ derived quantities
    @property
    def n(self) -> int:
        """Number of nodes."""
        return self.N.shape[1]

    @property
    def beta(self) -> int:
        """Number of bars (the thesis's beta)."""
        return len(self.bars)

    @property
    def alpha(self) -> int:
        """Number of strings (the thesis's alpha)."""
        return len(self.strings)

    @cached_property
    def Cb(self) -> np.ndarray:
        """(beta, n) bar connectivity, B = N Cb^T (Section 2.4)."""
        return _frozen(connectivity_matrix(self.bars, self.n))

    @cached_property
    def Cs(self) -> np.ndarray:
        """(alpha, n) string connectivity, S = N Cs^T (Section 2.4)."""
        return _frozen(connectivity_matrix(self.strings, self.n))

    @cached_property
    def Cr(self) -> np.ndarray:
        """(beta, n) bar-centre connectivity, R = N Cr^T (Eq. 2.22)."""
        return _frozen(np.abs(self.Cb) / 2.0)

    @cached_property
    def bar_lengths(self) -> np.ndarray:
        """(beta,) bar lengths l in the reference configuration, m."""
        return _frozen(member_lengths(self.N, self.bars))

    @cached_property
    def string_lengths(self) -> np.ndarray:
        """(alpha,) string lengths ||s|| in the reference configuration, m."""
        return _frozen(member_lengths(self.N, self.strings))

    @cached_property
    def J(self) -> np.ndarray:
        """(beta,) J = m/12 + m r^2 / (4 l^2), kg (Eq. 2.12)."""
        m, r, l = self.bar_mass, self.bar_radius, self.bar_lengths
        with np.errstate(over="ignore"):  # an absurd radius overflows to inf (refused by validation)
            return _frozen(m / 12.0 + m * (r / l) ** 2 / 4.0)

    @cached_property
    def mass_matrix_sparse(self) -> "scipy.sparse.csr_matrix":
        """The (n, n) mass matrix M of :attr:`M` as a sparse matrix (a few entries per bar), kg: what the
        dynamics use, so that 10^6 point masses never need the dense n x n matrix."""
        from scipy.sparse import coo_matrix

        a, b = self.bars[:, 0], self.bars[:, 1]
        J, q = self.J, self.bar_mass / 4.0  # Cb^T J Cb (J on the diagonal, -J off it) + Cr^T m Cr (m/4 each)
        rows = np.concatenate([a, b, a, b, np.arange(self.n)])
        cols = np.concatenate([a, b, b, a, np.arange(self.n)])
        vals = np.concatenate([J + q, J + q, q - J, q - J, self.node_mass])
        return coo_matrix((vals, (rows, cols)), shape=(self.n, self.n)).tocsr()

    @cached_property
    def M(self) -> np.ndarray:
        """(n, n) mass matrix M = Cb^T J Cb + Cr^T m Cr (Eq. 2.39b), plus point masses on the diagonal, kg.
        Dense: refused (StructureError with the figure) above :data:`MAX_DENSE_BYTES`; see
        :attr:`mass_matrix_sparse`."""
        _check_dense(self.n, self.n, "the mass matrix M")
        return _frozen(self.mass_matrix_sparse.toarray())

    @cached_property
    def pinned_mask(self) -> np.ndarray:
        """(n,) True where a node is pinned."""
        mask = np.zeros(self.n, dtype=bool)
        mask[list(self.pinned)] = True
        return _frozen(mask)

    @cached_property
    def free(self) -> np.ndarray:
        """Indices of the free (not pinned) nodes."""
        return _frozen(np.flatnonzero(~self.pinned_mask))

    @cached_property
    def bars_per_node(self) -> np.ndarray:
        """(n,) how many bars meet at each node."""
        return _frozen(np.bincount(self.bars.reshape(-1), minlength=self.n))

    @property
    def class_k(self) -> int:
        """The class k: the most bars meeting at any node (Section 2.5); 1 when no bars share a node."""
        return int(max(1, self.bars_per_node.max(initial=0)))

    @cached_property
    def active_bars(self) -> np.ndarray:
        """Indices of bars with at least one free end (a bar pinned at both ends has no dynamics)."""
        pm = self.pinned_mask
        return _frozen(np.flatnonzero(~(pm[self.bars[:, 0]] & pm[self.bars[:, 1]])) if self.beta else np.zeros(0, int))

    @property
    def dof(self) -> int:
        """Node coordinates free to move, 3 x (free nodes): the thesis's count of degrees of freedom (Sec. 4.3)."""
        return 3 * len(self.free)

    @cached_property
    def _cluster_spectra(self) -> tuple[int, tuple[tuple[np.ndarray, tuple[int, int], np.ndarray], ...], str]:
        """(single-bar clusters, ((bars, shape, singular values of the rigidity matrix) per larger cluster),
        why a cluster was not factored ("" when all were)).

        The bars' rigidity matrix (one row per active bar, b_i^T on its free ends) is block diagonal over
        the bar clusters (bars joined through free nodes share columns, other bars none), so it is factored
        cluster by cluster: a class-1 structure of 10^5 bars is 10^5 rank-1 blocks, never a dense
        beta x 3n matrix. A cluster whose block is too large to factor (:data:`MAX_RANK_WORK`) is left out,
        the reason (naming its first bar and the figure) returned.
        """
        singles, blocks, refused = 0, [], ""
        if len(self.active_bars) == 0 or len(self.free) == 0:
            return 0, (), ""
        for bars in self.bar_clusters():
            if len(bars) == 1:  # a single bar of positive length: one independent constraint
                singles += 1
                continue
            nodes = np.unique(self.bars[bars].reshape(-1))
            nodes = nodes[~self.pinned_mask[nodes]]
            rows, cols = len(bars), 3 * len(nodes)
            work = float(rows) * cols * min(rows, cols)
            if work > MAX_RANK_WORK or 8 * rows * cols > MAX_DENSE_BYTES:
                refused = refused or (
                    f"bars[{bars[0]}]: its bar cluster ({rows:,} bars, {len(nodes):,} free nodes) is too large for "
                    f"the rank of its rigidity matrix ({work:.2g} operations; the limit is {MAX_RANK_WORK:.2g})")
                continue
            col = np.full(self.n, -1)
            col[nodes] = 3 * np.arange(len(nodes))
            Jac = np.zeros((rows, cols))
            for r, i in enumerate(bars):
                a, b = self.bars[i]
                v = self.N[:, b] - self.N[:, a]
                if col[b] >= 0:
                    Jac[r, col[b]:col[b] + 3] += v
                if col[a] >= 0:
                    Jac[r, col[a]:col[a] + 3] -= v
            blocks.append((bars, (rows, cols), np.linalg.svd(Jac, compute_uv=False)))
        return singles, tuple(blocks), refused

    @cached_property
    def mechanism_dof(self) -> int:
        """True degrees of freedom: free coordinates less the independent bar-length constraints (the rank
        of the bars' rigidity matrix, summed over the bar clusters; see :meth:`check_self_stress`).
        A StructureError naming the figure when a cluster is too large to factor (:data:`MAX_RANK_WORK`)."""
        singles, blocks, refused = self._cluster_spectra
        if refused:
            raise StructureError(refused)
        rank = singles
        for _, shape, sv in blocks:  # np.linalg.matrix_rank's tolerance
            rank += int(np.count_nonzero(sv > sv.max(initial=0.0) * max(shape) * np.finfo(float).eps))
        return self.dof - rank

    @property
    def mechanism_dof_unavailable(self) -> str:
        """Why :attr:`mechanism_dof` cannot be computed ("" when it can): a bar cluster too large to factor."""
        return self._cluster_spectra[2]

    def check_self_stress(self) -> None:
        """Refuse a bar framework with a self-stress: a cluster whose bar-length constraints are dependent
        (more bars than its rigidity matrix has rank, to a relative 1e-6), so the bar forces, and with them
        the dynamics, are not unique. The one verdict that ``info``, ``simulate`` and the studio give
        (clusters too large to factor are left to the dynamics' own check)."""
        for bars, _, sv in self._cluster_spectra[1]:
            if np.count_nonzero(sv > 1e-6 * sv.max(initial=0.0)) < len(bars):
                raise StructureError(
                    f"bars[{bars[0]}]: the bars of its cluster ({len(bars)} bars) have a self-stress "
                    "(redundant length constraints); the bar forces are not unique")

    def bar_clusters(self) -> list[np.ndarray]:
        """The active bars grouped by cluster (connected through free nodes), each group sorted."""
        from scipy.sparse import coo_matrix
        from scipy.sparse.csgraph import connected_components

        act, pm = self.active_bars, self.pinned_mask
        a, b = self.bars[act, 0], self.bars[act, 1]
        both = ~pm[a] & ~pm[b]
        adj = coo_matrix((np.ones(int(both.sum())), (a[both], b[both])), shape=(self.n, self.n))
        _, label = connected_components(adj, directed=False)
        key = np.where(pm[a], label[b], label[a])  # a bar with a pinned end belongs to its free end's cluster
        order = np.argsort(key, kind="stable")
        cuts = np.flatnonzero(np.diff(key[order])) + 1
        return np.split(act[order], cuts)

    @property
    def total_mass(self) -> float:
        """Total mass, kg: bars plus point masses."""
        return float(self.bar_mass.sum() + self.node_mass.sum())

    @cached_property
    def planar(self) -> bool:
        """True when every node has z = 0 (a 2D structure of the thesis's Chapters 2-3)."""
        return bool(np.all(self.N[2] == 0.0))

    # ------------------------------------------------------------------ editing (returns new structures)
    def replace(self, **changes: Any) -> "Structure":
        """A copy with some fields replaced; validated like any new structure."""
        return dataclasses.replace(self, **changes)

    def with_nodes(self, N: Any) -> "Structure":
        """The same members on new node positions (bar lengths follow the new positions)."""
        return self.replace(N=_as_node_matrix(N, "nodes"))

    def summary(self) -> dict[str, Any]:
        """Counts and derived figures, as ``tensegrity info`` prints them."""
        return {
            "name": self.name,
            "nodes": self.n,
            "bars": self.beta,
            "strings": self.alpha,
            "pinned": len(self.pinned),
            "class": self.class_k,
            "dof": self.dof,
            "mechanism_dof": None if self.mechanism_dof_unavailable else self.mechanism_dof,
            "total_mass_kg": self.total_mass,
        }

    def __repr__(self) -> str:  # a short one: arrays are long
        return (f"Structure({self.name!r}, n={self.n}, bars={self.beta}, strings={self.alpha}, "
                f"pinned={len(self.pinned)}, class={self.class_k})")


def _check_nesting(value: Any, field: str) -> None:
    """Refuse lists and dicts nested deeper than :data:`structures.limits.MAX_JSON_DEPTH` (iteratively: a
    10,000-deep value is measured without recursion), so that ``meta`` can always be written as JSON."""
    from .limits import MAX_JSON_DEPTH

    stack = [(value, 0)]
    while stack:
        v, depth = stack.pop()
        if isinstance(v, (dict, list, tuple)):
            if depth >= MAX_JSON_DEPTH:
                _fail(field, f"lists and objects nested more than {MAX_JSON_DEPTH} levels deep")
            stack.extend((c, depth + 1) for c in (v.values() if isinstance(v, dict) else v))


def _check_indices(members: np.ndarray, n: int, field: str) -> None:
    for i, (a, b) in enumerate(members):
        for v in (a, b):
            if not 0 <= v < n:
                _fail(f"{field}[{i}].nodes", out_of_range(int(v), n))
        if a == b:
            _fail(f"{field}[{i}].nodes", f"joins {node_ref(int(a))} to itself")


def _as_node_matrix(N: Any, field: str) -> np.ndarray:
    try:
        arr = np.array(N, dtype=float)
    except (TypeError, ValueError) as exc:
        raise StructureError(f"{field}: expected numbers ({exc})") from None
    if arr.ndim == 2 and arr.shape[0] == 3:
        pass  # a (3, n) node matrix (a 3x3 input is read this way too)
    elif arr.ndim == 2 and arr.shape[1] in (2, 3):
        if arr.shape[1] == 2:  # 2D points get z = 0
            arr = np.hstack([arr, np.zeros((arr.shape[0], 1))])
        arr = arr.T
    else:
        _fail(field, f"expected a (3, n) matrix or an (n, 3) list of points, got shape {arr.shape}")
    return np.ascontiguousarray(arr)


@dataclasses.dataclass(frozen=True, eq=False)
class State:
    """Simulation state, kept apart from the structure.

    Attributes:
        t: time, s.
        N: (3, n) node positions, m.
        Nd: (3, n) node velocities, m/s.
    """

    t: float
    N: np.ndarray
    Nd: np.ndarray

    @classmethod
    def rest(cls, structure: Structure, t: float = 0.0) -> "State":
        """The structure at its reference configuration, at rest."""
        return cls(t, np.array(structure.N), np.zeros_like(structure.N))
