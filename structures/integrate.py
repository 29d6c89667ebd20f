"""Time steppers for the node-coordinate dynamics: fixed-step RK4 (compiled) and adaptive DOP853 (scipy),
both projecting onto the constraint manifold after every step, with a divergence check.

The constraints are the bar lengths |b_i| = l_i (Eq. 2.16) and, at the velocity level, b_i . b_i' = 0
(Eq. 2.17); joints hold exactly because shared nodes are one column of N, and pinned nodes are never moved.
The projection is the M-metric one (the smallest change in kinetic-energy norm): a Newton iteration
dN = B diag(mu) Cb_f M^-1 for the positions, then one linear correction of the same form for the velocities
— the same matrices the multiplier solve uses, so it costs one small solve per cluster.

The compiled parts (the RK4 loop, the projection) are in ``structures.kernels``. The RK4 loop holds each
string's branch of the law (pulling or not) over the stages and cuts a step where one switches, so the law's
jump (a slack string turning taut while lengthening) and kink (the clamp at 0) keep it fourth-order: RK4 at
dt 1e-4 s follows an independent App. A reference through slack transitions to 1e-9 m (tests/
test_string_law.py). DOP853's step control handles them by itself.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import numpy as np
from scipy.integrate import DOP853

from .dynamics import Dynamics
from .kernels import _project, _rk4_steps, string_gammas

__all__ = ["project_state", "rk4", "dop853", "StepResult", "DIVERGED_BAR_ERROR"]


#: a relative bar-length error above this after projection means the run has diverged
DIVERGED_BAR_ERROR = 1e-6
#: the projection after each RK4 step ends when | |b_i|^2 / l_i^2 - 1 | <= this for every bar (or at the
#: round-off floor, a few eps: 1e-15 lay on that floor, and the steps spent there changed N by an ulp or not
#: at all — the arm's closed-loop RK4 step 42 -> 37 us, T_3D_1's free response 317 -> 133 us; the bars'
#: lengths are then held to 5e-15 of themselves)
PROJECT_TOL = 1e-14


# ---------------------------------------------------------------------------------------------- API
@dataclasses.dataclass
class StepResult:
    """What a stepper returns.

    N, Nd: (3, n) final state. samples: (t (m,), N (m,3,n), Nd (m,3,n), gamma (m,alpha)) recorded states.
    status: "ok" or "diverged: <why>". steps: steps taken. evaluations: right-hand-side evaluations.
    """

    N: np.ndarray
    Nd: np.ndarray
    t: np.ndarray
    N_out: np.ndarray
    Nd_out: np.ndarray
    gamma_out: np.ndarray
    status: str
    steps: int
    evaluations: int


def project_state(dyn: Dynamics, N: np.ndarray, Nd: np.ndarray, tol: float = 1e-15,
            max_iter: int = 50) -> tuple[np.ndarray, np.ndarray, float]:
    """Copies of (N, N') projected onto the bar-length constraints (M metric) and the relative bar-length
    error left, max | |b_i|/l_i - 1 |. Pinned nodes keep their positions and get zero velocity."""
    N = np.array(N, dtype=float)
    Nd = np.array(Nd, dtype=float)
    Nd[:, dyn.structure.pinned_mask] = 0.0
    N[:, dyn.structure.pinned_mask] = dyn.structure.N[:, dyn.structure.pinned_mask]
    cl = dyn.cluster_args
    err = _project(N, Nd, *dyn.bar_args, cl[0], cl[1], cl[2], cl[3], cl[6], cl[7], cl[8], cl[9], tol, max_iter)
    return N, Nd, float(err)


_STATUS = {1: "diverged: the state became non-finite", 2: "diverged: bar-length constraint violation blew up"}


def rk4(dyn: Dynamics, N: np.ndarray, Nd: np.ndarray, dt: float, nsteps: int, *, t0: float = 0.0,
        gamma: np.ndarray | None = None, rest_length: np.ndarray | None = None, out_every: int = 1,
        project: bool = True, tol: float = PROJECT_TOL, bar_error_limit: float = DIVERGED_BAR_ERROR,
        out: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None) -> StepResult:
    """nsteps classical RK4 steps of size dt, s (compiled loop), recording every out_every steps.

    gamma: (alpha,) force densities held over the steps (the control input), N/m; None uses the strings'
    elastic law (Eq. A.2) at every stage, with the structure's rest lengths or the (alpha,) ``rest_length``
    commands given (m). project: correct onto the constraints after each step.
    out: C-contiguous buffers (N_out (m, 3, n), Nd_out (m, 3, n), gamma_out (m, alpha)) with at least
    nsteps // out_every rows to record into (the result's arrays are views of them); default new arrays.
    """
    s = dyn.structure
    N = np.array(N, dtype=float)
    Nd = np.array(Nd, dtype=float)
    m = nsteps // out_every if out_every > 0 else 0
    if out is None:
        N_out, Nd_out, g_out = np.empty((m, 3, s.n)), np.empty((m, 3, s.n)), np.empty((m, s.alpha))
    else:
        N_out, Nd_out, g_out = out
        if min(len(N_out), len(Nd_out), len(g_out)) < m:
            raise ValueError(f"rk4: out buffers hold fewer than the {m} samples asked for")
    use_strings = gamma is None
    g = np.zeros(s.alpha) if gamma is None else np.ascontiguousarray(gamma, float)
    strings = dyn.string_args_with(rest_length)
    taken, written, status = _rk4_steps(
        N, Nd, g, use_strings, dyn.W, float(dt), int(nsteps), bool(project), float(tol),
        *dyn.bar_args, *strings, *dyn.cluster_args, int(out_every), N_out, Nd_out, g_out,
        np.zeros(s.beta), float(bar_error_limit))
    t = t0 + dt * out_every * np.arange(1, written + 1)
    return StepResult(N, Nd, t, N_out[:written], Nd_out[:written], g_out[:written],
                      _STATUS.get(int(status), "ok"), int(taken), 4 * int(taken))


def dop853(dyn: Dynamics, N: np.ndarray, Nd: np.ndarray, t_out: np.ndarray, *, t0: float = 0.0,
           rtol: float = 1e-10, atol: float = 1e-12, gamma: np.ndarray | None = None, project: bool = True,
           max_step: float = np.inf, progress: Callable[[float], None] | None = None,
           bar_error_limit: float = DIVERGED_BAR_ERROR, max_steps: int | None = None) -> StepResult:
    """Adaptive 8th-order Dormand-Prince (scipy's DOP853) from t0 to t_out[-1], s, sampling at t_out (m,).

    After every accepted step the state is projected onto the constraints and the solver restarted from
    the projected state (its derivative recomputed), so the drift never accumulates; the samples are taken
    from the step's dense output and projected too. progress(t) is called after each step. A run that
    needs more than ``max_steps`` steps (a stiff one: 1e15 N/m strings) stops there, status "diverged";
    floating-point warnings of a run blowing up are silenced (its status says what happened).
    """
    s = dyn.structure
    free = s.free
    nf = len(free)
    Nfull = np.array(N, dtype=float)
    Ndfull = np.array(Nd, dtype=float)
    Ndd = np.zeros((3, s.n))
    lam = np.zeros(s.beta)
    g = np.zeros(s.alpha) if gamma is None else np.ascontiguousarray(gamma, float)
    counter = [0]

    def unpack(y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        Nfull[:, free] = y[:3 * nf].reshape(3, nf)
        Ndfull[:, free] = y[3 * nf:].reshape(3, nf)
        return Nfull, Ndfull

    def pack(Nx: np.ndarray, Ndx: np.ndarray) -> np.ndarray:
        return np.concatenate([Nx[:, free].ravel(), Ndx[:, free].ravel()])

    def fun(t: float, y: np.ndarray) -> np.ndarray:
        counter[0] += 1
        Nx, Ndx = unpack(y)
        if gamma is None:
            string_gammas(Nx, Ndx, *dyn.string_args, g)
        dyn.accelerations_into(Nx, Ndx, g, Ndd, lam)
        return np.concatenate([y[3 * nf:], Ndd[:, free].ravel()])

    def projected(y: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
        Nx, Ndx = unpack(y)
        return project_state(dyn, Nx, Ndx) if project else (Nx.copy(), Ndx.copy(), 0.0)

    t_out = np.asarray(t_out, dtype=float)
    m = len(t_out)
    N_out = np.empty((m, 3, s.n))
    Nd_out = np.empty((m, 3, s.n))
    g_out = np.empty((m, s.alpha))
    i = 0
    steps = 0
    status = "ok"
    with np.errstate(all="ignore"):  # a run blowing up overflows on its way: its status says so
        solver = DOP853(fun, t0, pack(Nfull, Ndfull), float(t_out[-1]), rtol=rtol, atol=atol, max_step=max_step)
        while i < m:
            if max_steps is not None and steps >= max_steps:
                status = (f"diverged: dop853 took {steps} steps (the limit) by t = {solver.t:.6g} s: too stiff at "
                          f"rtol {rtol:g}; use rk4 with a small dt")
                break
            msg = solver.step()
            steps += 1
            if solver.status == "failed":
                status = f"diverged: adaptive step failed at t = {solver.t:.6g} s ({msg})"
                break
            if not np.all(np.isfinite(solver.y)):
                status = "diverged: the state became non-finite"
                break
            dense = solver.dense_output()
            while i < m and t_out[i] <= solver.t + 1e-12 * max(1.0, abs(solver.t)):
                Nx, Ndx, _ = projected(dense(t_out[i]))
                N_out[i], Nd_out[i] = Nx, Ndx
                if gamma is None:
                    string_gammas(Nx, Ndx, *dyn.string_args, g)
                g_out[i] = g
                i += 1
            Nx, Ndx, err = projected(solver.y)
            if err > bar_error_limit:
                status = "diverged: bar-length constraint violation blew up"
                break
            if project:
                solver.y = pack(Nx, Ndx)
                solver.f = fun(solver.t, solver.y)
            if progress is not None:
                progress(solver.t)
            if solver.status == "finished" and i < m:  # floating-point end effects: take the last state
                while i < m:
                    N_out[i], Nd_out[i] = Nx, Ndx
                    g_out[i] = g
                    i += 1
    Nx, Ndx = (N_out[i - 1], Nd_out[i - 1]) if i else (np.array(N, float), np.array(Nd, float))
    return StepResult(Nx.copy(), Ndx.copy(), t_out[:i], N_out[:i], Nd_out[:i], g_out[:i], status, steps,
                      counter[0])
