"""The closed loop compiled: controller and RK4 step in one kernel call for a batch of steps.

:class:`~structures.simulate.LiveRun` (and so :func:`~structures.simulate.simulate`, the CLI and the studio)
takes the closed loop's steps here in batches when the run is covered, and through the Python path
(``Controller.step`` and ``integrate.rk4``, one step at a time) otherwise. Both are the same laws: the exact
affine map (Eq. 3.10, ``control.affine_map``), the error dynamics (Eqs. 3.8, 3.20, 3.24,
``Controller.desired``), Eq. 3.28 by semismooth Newton on its dual (``control.projection_l2``) and one RK4
step with gamma held (``kernels._rk4_steps``, the very kernel ``rk4`` calls); the kernels are in
``structures.kernels`` (:func:`~structures.kernels.closed_loop_steps`). The answers agree with the Python
path to round-off (the matrix products and the Cholesky are summed in another order than BLAS/LAPACK's):
tests/test_fastloop.py holds the T-bar and D-bar runs to 1e-12 at every sample (they agree to 1e-15), the
arm deployment to 1e-12 of each field's scale for 2 s (3e-13) and, over its 5 s, to within twice what the
Python path makes of a start displaced by 1e-15 m at one node (3e-11 m against up to 1e-10 m: the arm's hold
amplifies round-off 1e5-fold — no other order of summation can agree closer).

Speed (benchmarks/bench_fastloop.py): the arm's 5 s run 106x real time end to end (47 ms), 137x for the loop
alone (63 us a step: RK4 with projection 37 us, controller 26 us); a batch records its samples at once
(:meth:`FastLoop.reference_nodes`). Newton converges at every step of the arm (``control.projection_l2``'s
regularisation), so no step goes back to Python there.

Covered (:func:`uncovered` says why not): mode "exact", cost "l2", actuation "gamma", rows on x/y/z only,
no avoidance, the references tabulated on the run's grid (``Controller.precompute``: a LiveRun with a
horizon that fits), the warm start set (every step after the first), no push acting. Everything else is the
Python path's, and so is any single step the compiled one cannot certify (Newton not converged, a singular
bar system, a non-finite answer): the batch stops at that state and hands it back, so the fallbacks
(Clarabel, the least squares of a fallback step) keep exactly one implementation.

Set ``TENSEGRITY_PYTHON_LOOP=1`` to force the Python path (tests compare the two).
"""

from __future__ import annotations

import dataclasses
import os
import time

import numpy as np

from .control import KINDS, Controller
from .dynamics import Dynamics
from .integrate import DIVERGED_BAR_ERROR, PROJECT_TOL
from .kernels import (_NEWTON_BACKTRACKS, _NEWTON_ITERATIONS, LOOP_DONE, LOOP_HANDBACK, LOOP_RK4_FAILED,
                      NEWTON_CONVERGED, NEWTON_EXHAUSTED, _affine_rows, _desired_rows, _projection_l2,
                      closed_loop_steps)

__all__ = ["PYTHON_LOOP_ENV", "uncovered", "FastLoop", "Batch", "LOOP_DONE", "LOOP_HANDBACK", "LOOP_RK4_FAILED",
           "NEWTON_CONVERGED", "NEWTON_EXHAUSTED"]

#: environment variable: "1" forces the Python path for every run
PYTHON_LOOP_ENV = "TENSEGRITY_PYTHON_LOOP"
#: Eq. 3.28's dual solved to ||Gamma gamma - mu|| <= tol max(1, max |mu|) (``control.projection_l2``'s)
NEWTON_TOL = 1e-10
#: bytes the compiled loop's copy of the tabulated references (3, T, m) may take; a longer run (a LiveRun
#: tabulates up to limits.MAX_RUN_BYTES / 4) stays on the Python path rather than hold them twice
MAX_PACKED_REFERENCE_BYTES = 64 * 2**20


def uncovered(ctrl: Controller, dt: float) -> str | None:
    """Why the compiled loop does not cover the closed loop of ``ctrl`` at step dt, s (None: it does)."""
    spec = ctrl.spec
    if os.environ.get(PYTHON_LOOP_ENV, "") == "1":
        return f"{PYTHON_LOOP_ENV}=1"
    if spec.mode != "exact" or spec.cost != "l2":
        return f"mode '{spec.mode}', cost '{spec.cost}' (compiled: exact, l2)"
    if spec.actuation != "gamma":
        return f"actuation '{spec.actuation}'"
    if spec.avoidance is not None:
        return "avoidance"
    if ctrl.row_coordinates() is None:
        return "rows about an axis ('t', 'r')"
    times, _ = ctrl.tabulated_references()
    if times is None or len(times) < 2 or times[0] != 0.0 or times[1] != dt:
        return "references not tabulated on the run's grid"
    if 3 * 8 * len(times) * ctrl.m > MAX_PACKED_REFERENCE_BYTES:
        return f"references of {len(times)} steps x {ctrl.m} rows too large to pack"
    return None


@dataclasses.dataclass
class Batch:
    """What one compiled batch did.

    steps: steps taken; code: LOOP_DONE (all asked), LOOP_HANDBACK (the last state's answer is the Python
    path's to give; newton_exhausted: because Newton ran out of iterations there) or LOOP_RK4_FAILED (the
    next step failed: rk_status, the RK4 loop's status code).
    N, Nd (3, n): the state after the steps; gamma (alpha,) N/m and residual (m/s^2): the answer there
    (unless handed back). samples: (N (w, 3, n), Nd (w, 3, n), gamma (w, alpha), residual (w,)) of the
    steps whose count is a multiple of keep_every, in order; wall_s: the batch's wall time, s.
    """

    steps: int
    code: int
    rk_status: int
    newton_exhausted: bool
    N: np.ndarray
    Nd: np.ndarray
    gamma: np.ndarray
    residual: float
    samples: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]
    wall_s: float


def _rows(ctrl: Controller) -> tuple[np.ndarray, np.ndarray]:
    """(rows (4, m): per row of Gamma (objectives stacked, node by node, axes within: Eq. 3.27) its kind
    (0 position, 1 velocity, 2 acceleration), coordinate, column in ctrl.nodes and node; gains (2, m, m):
    Psi and Theta acting on the row vector of errors, block diagonal (objective, then axis))."""
    kind, node, off = [], [], 0
    m = ctrl.m
    gains = np.zeros((2, m, m))
    for o in ctrl.spec.objectives:
        j = len(o.axes)
        for i in o.nodes:
            for _ in o.axes:
                kind.append(KINDS.index(o.kind))
                node.append(i)
        for c in range(j):  # row off + p*j + c is node p, axis c: E (j, h) @ psi (h, h) row by row
            idx = np.ix_(off + c + j * np.arange(len(o.nodes)), off + c + j * np.arange(len(o.nodes)))
            if o.kind != "acceleration":
                gains[0][idx] = o.psi
            if o.kind == "position":
                gains[1][idx] = o.theta
        off += o.rows
    dims, cols = ctrl.row_coordinates()
    return np.ascontiguousarray(np.array([kind, dims, cols, node], dtype=np.int64)), gains


def _target_rows(rows: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(row, coordinate, node) of each coordinate a position row of Gamma targets (rows as :func:`_rows`), the
    last such row where two set the same coordinate (as ``Controller.reference_nodes`` writes them in turn)."""
    last: dict[tuple[int, int], int] = {}
    for r in np.flatnonzero(rows[0] == KINDS.index("position")):
        last[(int(rows[1, r]), int(rows[3, r]))] = int(r)
    picked = np.array(sorted(last.values()), dtype=np.int64)
    return picked, rows[1, picked], rows[3, picked]


def _tables(ctrl: Controller) -> np.ndarray:
    """(3, T, m) Ybar, Ybar', Ybar'' on the run's grid, row r as Gamma's row r."""
    _, cache = ctrl.tabulated_references()
    out = []
    for i in range(3):
        cols = [np.asarray(ref[i], dtype=float).transpose(0, 2, 1).reshape(len(ref[i]), -1) for ref in cache]
        out.append(np.concatenate(cols, axis=1))
    return np.ascontiguousarray(np.stack(out))


class FastLoop:
    """The compiled closed loop of one controller and load, its arrays packed once (build once, step many).

    :meth:`run` takes a batch of steps from a state; :attr:`horizon` is the last step the tabulated
    references reach. Build it only where :func:`uncovered` is None.
    """

    def __init__(self, dyn: Dynamics, ctrl: Controller, dt: float):
        self.dyn, self.ctrl, self.dt = dyn, ctrl, float(dt)
        ops = ctrl.ops
        H, Ds, Y0 = ops.restricted(ctrl.nodes)
        c = np.ascontiguousarray
        bars = c(np.array([ops.e0, ops.e1], dtype=np.int64).reshape(2, -1))
        self._ops = (bars, H, c(Ds.T), Y0, c(ops.G), c(ops.Q), c(ops.Y0b))
        self._rows, self._gains = _rows(ctrl)
        self._refs = _tables(ctrl)
        #: the last step whose references are tabulated (a batch ends there)
        self.horizon = self._refs.shape[1] - 1
        hi = np.full(len(ctrl.lo), np.inf) if ctrl.hi is None else ctrl.hi
        self._bounds = c(np.array([ctrl.lo, hi], dtype=float))
        self._alpha, self._n = dyn.structure.alpha, dyn.structure.n
        self._targets = _target_rows(self._rows)

    def reference_nodes(self, steps: np.ndarray) -> np.ndarray:
        """(w, 3, n) the position objectives' targets Ybar at the grid steps ``steps`` (w,), m, NaN where no
        position objective sets a coordinate: ``Controller.reference_nodes`` of those steps, gathered from the
        packed tables for a batch's samples at once."""
        rows, dims, nodes = self._targets
        out = np.full((len(steps), 3, self._n), np.nan)
        out[:, dims, nodes] = self._refs[0][np.asarray(steps, dtype=np.int64)][:, rows]
        return out

    def assemble(self, step: int, N: np.ndarray, Nd: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
        """Gamma (m, alpha) and mu (m,) of Eq. 3.27 at step ``step`` and state (N, N'), m/s^2, by the kernels
        each batch step runs (None: the bar system is singular there); for checks against
        ``Controller.assemble``."""
        m, alpha = self.ctrl.m, self._alpha
        Gamma, a0, mu = np.empty((m, alpha)), np.empty(m), np.empty(m)
        N, Nd = np.array(N, dtype=float), np.array(Nd, dtype=float)
        bars, H, DsT, Y0, G, Q, Y0b = self._ops
        s0, s1 = self.dyn.string_args[:2]
        if not _affine_rows(N, Nd, bars, s0, s1, H, DsT, Y0, G, Q, Y0b, self._rows, Gamma, a0):
            return None
        _desired_rows(N, Nd, np.int64(step), self._rows, self._refs, self._gains,
                      bool(self.ctrl.spec.feedforward), mu)
        return Gamma, mu - a0

    def solve(self, Gamma: np.ndarray, mu: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray, int]:
        """(gamma (alpha,) N/m, multiplier (m,), NEWTON_* outcome) of Eq. 3.28 by the kernels' semismooth
        Newton from the warm start y, within this controller's bounds; for checks against
        ``control.projection_l2``."""
        x, y = np.empty(Gamma.shape[1]), np.array(y, dtype=float)
        outcome = _projection_l2(np.ascontiguousarray(Gamma, float), np.ascontiguousarray(mu, float), self._bounds,
                                 y, x, NEWTON_TOL, np.int64(_NEWTON_ITERATIONS), np.int64(_NEWTON_BACKTRACKS))
        return x, y, int(outcome)

    def run(self, N: np.ndarray, Nd: np.ndarray, gamma: np.ndarray, step0: int, nsteps: int,
            keep_every: int) -> Batch:
        """Up to ``nsteps`` steps (fewer at the horizon) from the state (N, N') at step ``step0`` with the
        answer ``gamma`` (alpha,) there; the controller's warm start advances with them. Nothing passed in
        is modified."""
        nsteps = max(0, min(int(nsteps), self.horizon - int(step0)))
        N, Nd, gamma = np.array(N, dtype=float), np.array(Nd, dtype=float), np.array(gamma, dtype=float)
        y = np.array(self.ctrl.warm_start, dtype=float)
        w = nsteps // keep_every + 1
        N_out, Nd_out = np.empty((w, 3, self._n)), np.empty((w, 3, self._n))
        g_out, r_out = np.empty((w, self._alpha)), np.empty(w)
        last = np.zeros(3)
        dyn = self.dyn
        t0 = time.perf_counter()
        taken, written, code = closed_loop_steps(
            N, Nd, gamma, np.int64(step0), np.int64(nsteps), np.int64(keep_every), dyn.W, self.dt, True,
            PROJECT_TOL, DIVERGED_BAR_ERROR, *dyn.bar_args, *dyn.string_args, *dyn.cluster_args, *self._ops,
            self._rows, self._refs, self._gains, bool(self.ctrl.spec.feedforward), self._bounds, y, NEWTON_TOL,
            N_out, Nd_out, g_out, r_out, last)
        self.ctrl.warm_start = y
        return Batch(int(taken), int(code), int(last[1]), int(last[2]) == NEWTON_EXHAUSTED, N, Nd, gamma,
                     float(last[0]),
                     (N_out[:written], Nd_out[:written], g_out[:written], r_out[:written]),
                     time.perf_counter() - t0)

