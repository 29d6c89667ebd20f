"""The run loop: a Structure and a run description in, a Trajectory out.

Everything that shows or saves results (CLI, export, studio) reads :class:`Trajectory` and the
:class:`~structures.model.Structure`; nothing reaches into the loop.
"""

from __future__ import annotations

import dataclasses
import json
import os
import time
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from threadpoolctl import ThreadpoolController

from .dynamics import Dynamics
from .fileio import atomic_write, json_default
from .integrate import StepResult, dop853, project_state, rk4
from .model import Structure, StructureError

if TYPE_CHECKING:
    from .control import ControlSpec, Controller

__all__ = ["Trajectory", "simulate", "INTEGRATORS"]

INTEGRATORS = ("rk4", "dop853")


@dataclasses.dataclass
class Trajectory:
    """A simulated run, in the user's node numbering.

    Arrays (T samples, n nodes, alpha strings):
        t (T,) s; N (T, 3, n) m; Nd (T, 3, n) m/s; gamma (T, alpha) N/m; tension (T, alpha) N;
        bar_error (T,) largest | |b_i| - l_i |, m; energy (T,) kinetic + potential, J;
        kinetic (T,) J; momentum (T, 3) kg m/s; angular_momentum (T, 3) kg m^2/s (about the origin).
    status: "ok" or "diverged: <why>" (the arrays then stop at the last good sample).
    """

    structure: Structure
    t: np.ndarray
    N: np.ndarray
    Nd: np.ndarray
    gamma: np.ndarray
    tension: np.ndarray
    bar_error: np.ndarray
    energy: np.ndarray
    kinetic: np.ndarray
    momentum: np.ndarray
    angular_momentum: np.ndarray
    status: str = "ok"
    integrator: str = "rk4"
    dt: float = 0.0
    duration: float = 0.0
    steps: int = 0
    evaluations: int = 0
    wall_time_s: float = 0.0
    warnings: list[str] = dataclasses.field(default_factory=list)
    extra: dict[str, np.ndarray] = dataclasses.field(default_factory=dict)

    @property
    def ok(self) -> bool:
        return self.status == "ok"

    @property
    def joint_error(self) -> float:
        """Largest distance between bar ends that share a joint, m: zero by construction, since a shared
        node is one column of N (the thesis's split copies never separate)."""
        return 0.0

    @property
    def pin_error(self) -> float:
        """Largest displacement of a pinned node from its support, m."""
        p = list(self.structure.pinned)
        if not p or len(self.t) == 0:
            return 0.0
        return float(np.abs(self.N[:, :, p] - self.structure.N[None, :, p]).max())

    def summary(self) -> dict[str, Any]:
        """Counts, status and quality figures (what summary.json holds)."""
        s = self.structure
        E0 = float(self.energy[0]) if len(self.energy) else 0.0
        drift = float(np.abs(self.energy - E0).max()) if len(self.energy) else 0.0
        simulated = float(self.t[-1] - self.t[0]) if len(self.t) else 0.0
        return {
            "structure": s.summary(),
            "status": self.status,
            "integrator": self.integrator,
            "dt_s": self.dt,
            "duration_s": self.duration,
            "simulated_s": simulated,
            "samples": int(len(self.t)),
            "steps": self.steps,
            "evaluations": self.evaluations,
            "max_bar_length_error_m": float(self.bar_error.max()) if len(self.bar_error) else 0.0,
            "max_joint_error_m": self.joint_error,
            "max_pin_error_m": self.pin_error,
            "energy_initial_J": E0,
            "energy_drift_J": drift,
            "energy_drift_relative": drift / max(abs(E0), 1e-300),
            "wall_time_s": self.wall_time_s,
            "realtime_factor": simulated / self.wall_time_s if self.wall_time_s > 0 else None,
            "warnings": list(self.warnings),
        }

    def arrays(self) -> dict[str, np.ndarray]:
        """The arrays written to trajectory.npz."""
        out = {"t": self.t, "N": self.N, "Nd": self.Nd, "gamma": self.gamma, "tension": self.tension,
               "bar_error": self.bar_error, "energy": self.energy, "kinetic": self.kinetic,
               "momentum": self.momentum, "angular_momentum": self.angular_momentum}
        out.update(self.extra)
        return out

    def save(self, directory: str | os.PathLike) -> tuple[Path, Path, Path]:
        """Write DIR/trajectory.npz, DIR/summary.json and DIR/structure.json (the structure it ran, so
        that exports need nothing else), each atomically (temporary file, then rename)."""
        from .formats import save_structure

        d = Path(directory)
        d.mkdir(parents=True, exist_ok=True)
        npz = d / "trajectory.npz"
        summ = d / "summary.json"
        atomic_write(npz, lambda f: np.savez_compressed(f, **self.arrays()))
        text = json.dumps(self.summary(), indent=2, allow_nan=False, default=json_default) + "\n"
        atomic_write(summ, lambda f: f.write(text.encode()))
        save_structure(self.structure, d / "structure.json")
        return npz, summ, d / "structure.json"

    @classmethod
    def load(cls, directory: str | os.PathLike) -> "Trajectory":
        """Read a run written by :meth:`save` back (arrays, status and figures from summary.json)."""
        from .formats import load_structure

        d = Path(directory)
        for name in ("trajectory.npz", "structure.json"):
            if not (d / name).is_file():
                raise StructureError(f"{d}: not a run directory (no {name}; write one with tensegrity simulate)")
        structure = load_structure(d / "structure.json")
        try:
            with np.load(d / "trajectory.npz") as z:
                arrays = {k: z[k] for k in z.files}
        except (OSError, ValueError) as exc:
            raise StructureError(f"{d / 'trajectory.npz'}: cannot be read ({exc})") from None
        summary: dict[str, Any] = {}
        if (d / "summary.json").is_file():
            try:
                summary = json.loads((d / "summary.json").read_text())
            except (OSError, ValueError) as exc:
                raise StructureError(f"{d / 'summary.json'}: cannot be read ({exc})") from None
        core = ("t", "N", "Nd", "gamma", "tension", "bar_error", "energy", "kinetic", "momentum",
                "angular_momentum")
        missing = [k for k in core if k not in arrays]
        if missing:
            raise StructureError(f"{d / 'trajectory.npz'}: missing arrays {', '.join(missing)}")
        T, n = arrays["N"].shape[0], structure.n
        if arrays["N"].shape != (T, 3, n) or arrays["gamma"].shape != (T, structure.alpha):
            raise StructureError(f"{d / 'trajectory.npz'}: arrays do not fit structure.json "
                                 f"({n} nodes, {structure.alpha} strings)")
        traj = cls(structure=structure, **{k: arrays[k] for k in core})
        traj.extra = {k: v for k, v in arrays.items() if k not in core}
        traj.status = summary.get("status", "ok")
        traj.integrator = summary.get("integrator", "rk4")
        traj.dt = float(summary.get("dt_s", 0.0))
        traj.duration = float(summary.get("duration_s", 0.0))
        traj.steps = int(summary.get("steps", 0))
        traj.evaluations = int(summary.get("evaluations", 0))
        traj.wall_time_s = float(summary.get("wall_time_s", 0.0))
        traj.warnings = list(summary.get("warnings", []))
        return traj


def _node_matrix(value: Any, n: int, field: str) -> np.ndarray | None:
    if value is None:
        return None
    arr = np.asarray(value, dtype=float)
    if arr.shape != (3, n):
        raise StructureError(f"{field}: expected a (3, {n}) node matrix, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise StructureError(f"{field}: must be finite numbers")
    return arr


def initial_state(dyn: Dynamics, initial_nodes: np.ndarray | None, initial_velocities: np.ndarray | None,
                  warnings: list[str]) -> tuple[np.ndarray, np.ndarray]:
    """(N0, Nd0) on the constraint manifold; what had to be corrected is described in ``warnings``."""
    s = dyn.structure
    N0 = np.array(s.N) if initial_nodes is None else np.array(initial_nodes, float)
    Nd0 = np.zeros_like(N0) if initial_velocities is None else np.array(initial_velocities, float)
    moved = np.abs(N0[:, s.pinned_mask] - s.N[:, s.pinned_mask])
    if moved.size and moved.max() > 1e-12:
        j = list(s.pinned)[int(np.argmax(moved.max(axis=0)))]
        raise StructureError(f"initial_nodes[{j}]: node {j} is pinned but moved by {moved.max():.3g} m")
    pin_v = np.abs(Nd0[:, s.pinned_mask])
    if pin_v.size and pin_v.max() > 0:
        j = list(s.pinned)[int(np.argmax(pin_v.max(axis=0)))]
        warnings.append(f"initial_velocities: pinned nodes given velocities up to {pin_v.max():.3g} m/s "
                        f"(node {j}); set to zero")
    Np, Ndp, err = project_state(dyn, N0, Nd0)
    if err > 1e-12:
        raise StructureError(f"initial_nodes: could not be brought onto the bar lengths (error {err:.3g})")
    dN = float(np.abs(Np - N0).max())
    if dN > 1e-12:
        warnings.append(f"initial_nodes: moved by up to {dN:.3g} m onto the bar lengths")
    Nd_pinfree = Nd0.copy()
    Nd_pinfree[:, s.pinned_mask] = 0.0
    dV = float(np.abs(Ndp - Nd_pinfree).max())
    if dV > 1e-12:
        warnings.append(f"initial_velocities: projected by up to {dV:.3g} m/s onto the bar-length constraints")
    return Np, Ndp


def simulate(structure: Structure, *, duration: float, dt: float = 1e-3,
             initial_nodes: np.ndarray | None = None, initial_velocities: np.ndarray | None = None,
             gravity: np.ndarray | None = None, W: np.ndarray | None = None, integrator: str = "rk4",
             rtol: float = 1e-10, atol: float = 1e-12, output_dt: float | None = None,
             progress: Callable[[float, float], None] | None = None,
             control: "ControlSpec | None" = None) -> Trajectory:
    """Free response of ``structure`` (strings follow their elastic law, Eq. A.2), or with ``control`` the
    closed loop: every dt the controller solves Eq. 3.28 at the current state and its gamma is held over
    the RK4 step (zero-order hold), or converted to rest lengths (actuation "rest_length").

    Args:
        duration: simulated time, s. dt: RK4 step (and the default output spacing), s.
        initial_nodes, initial_velocities: (3, n) m and m/s; default the reference configuration at rest.
            Both are projected onto the constraints, with a warning saying by how much.
        gravity: (3,) m/s^2. W: (3, n) constant external node forces, N.
        integrator: "rk4" (fixed step, projected) or "dop853" (adaptive, rtol/atol, projected).
        output_dt: spacing of the stored samples, s (a multiple of dt for RK4).
        progress: called as progress(fraction done, simulated time).
        control: a :class:`~structures.control.ControlSpec`; closed-loop runs need integrator "rk4".
            The trajectory then also holds, per sample, ``residual`` ||Gamma gamma - mu|| (m/s^2),
            ``solve_ms``, ``assemble_ms``, ``control_status`` (0 solved, 1 fallback: infeasible, nearest
            achievable gamma; 2 soft), ``gamma_command``, ``rest_length_command`` (m) and ``reference``
            (T, 3, n): the position objectives' targets Ybar(t), NaN for coordinates no objective sets.
    """
    s = structure
    if not (np.isfinite(duration) and duration > 0):
        raise StructureError(f"duration: must be a positive number of seconds, got {duration}")
    if not (np.isfinite(dt) and 0 < dt <= duration):
        raise StructureError(f"dt: must be positive and at most the duration ({duration} s), got {dt}")
    if integrator not in INTEGRATORS:
        raise StructureError(f"integrator: unknown '{integrator}' (expected one of {', '.join(INTEGRATORS)})")
    output_dt = dt if output_dt is None else float(output_dt)
    out_every = max(1, int(round(output_dt / dt)))
    if integrator == "rk4" and abs(out_every * dt - output_dt) > 1e-9 * output_dt:
        raise StructureError(f"output_dt: must be a multiple of dt ({dt} s) for rk4, got {output_dt}")
    W = _node_matrix(W, s.n, "external_forces")
    if gravity is not None:
        gravity = np.asarray(gravity, dtype=float)
        if gravity.shape != (3,) or not np.all(np.isfinite(gravity)):
            raise StructureError(f"gravity: expected 3 finite numbers, got {gravity.tolist()}")
    warnings: list[str] = []
    dyn = Dynamics(s, W=W, gravity=gravity)
    N0, Nd0 = initial_state(dyn, _node_matrix(initial_nodes, s.n, "initial_nodes"),
                            _node_matrix(initial_velocities, s.n, "initial_velocities"), warnings)
    nsteps = int(round(duration / dt))
    if abs(nsteps * dt - duration) > 1e-9 * duration:
        warnings.append(f"duration: {duration} s is not a whole number of steps; ran {nsteps * dt:.12g} s")
    if control is not None and integrator != "rk4":
        raise StructureError("integrator: closed-loop runs use rk4 (the controller acts once per step)")
    wall0 = time.perf_counter()
    if control is not None:
        from .control import Controller

        res, extra = _run_closed_loop(dyn, Controller(dyn, control), N0, Nd0, dt, nsteps, out_every, progress)
    elif integrator == "rk4":
        res = _run_rk4(dyn, N0, Nd0, dt, nsteps, out_every, progress)
    else:
        t_out = dt * out_every * np.arange(1, nsteps // out_every + 1)
        cb = (lambda t: progress(min(1.0, t / duration), t)) if progress else None
        res = dop853(dyn, N0, Nd0, t_out, rtol=rtol, atol=atol, progress=cb)
    wall = time.perf_counter() - wall0
    t = np.concatenate([[0.0], res.t])
    N = np.concatenate([N0[None], res.N_out])
    Nd = np.concatenate([Nd0[None], res.Nd_out])
    if control is None:
        g0 = dyn.string_force_densities(N0, Nd0)
        gamma = np.concatenate([g0[None], res.gamma_out])
        extra = {}
    else:
        gamma = res.gamma_out
    traj = _trajectory(dyn, t, N, Nd, gamma)
    traj.extra = extra
    traj.status, traj.integrator, traj.dt, traj.duration = res.status, integrator, dt, float(duration)
    traj.steps, traj.evaluations, traj.wall_time_s, traj.warnings = res.steps, res.evaluations, wall, warnings
    if progress is not None:
        progress(1.0, float(t[-1]))
    return traj


def _run_closed_loop(dyn: Dynamics, ctrl: "Controller", N0: np.ndarray, Nd0: np.ndarray, dt: float,
                     nsteps: int, out_every: int, progress: Callable[[float, float], None] | None
                     ) -> tuple[StepResult, dict[str, np.ndarray]]:
    """Controller and RK4 step by step (a :class:`LiveRun`), keeping every out_every-th sample."""
    run = LiveRun(dyn, ctrl, N0, Nd0, dt, horizon=nsteps)
    report = max(1, nsteps // 100)
    while run.steps < nsteps and run.status == "ok":
        run.advance(min(report, nsteps - run.steps))
        if progress is not None:
            progress(run.steps / nsteps, run.steps * dt)
    keep = np.arange(0, len(run.t), out_every)
    if keep[-1] != len(run.t) - 1:
        keep = np.append(keep, len(run.t) - 1)
    arr = run.arrays()
    result = StepResult(run.N, run.Nd, arr["t"][keep][1:], arr["N"][keep][1:], arr["Nd"][keep][1:],
                        arr["gamma"][keep], run.status, run.steps, 4 * run.steps)
    extra = {k: arr[k][keep] for k in ("residual", "solve_ms", "assemble_ms", "control_status",
                                         "gamma_command", "reference")}
    extra["rest_length_command"] = arr["rest_length_command"][keep]
    return result, extra


_BLAS = ThreadpoolController()


def _single_threaded_blas():
    """The controller's matrices are small: threaded BLAS only adds hand-offs (and stalls badly when another
    process holds the other core: a 33 x 33 Cholesky solve took 3.6 ms instead of 20 us), so the closed
    loop runs with one BLAS thread."""
    return _BLAS.limit(limits=1, user_api="blas")


class LiveRun:
    """A run that grows step by step: the closed loop (or, with ``ctrl`` None, the free response) from
    (N0, N0'), for callers that watch it as it goes (the studio's simulation thread) and for
    :func:`simulate`. One thread owns it and calls :meth:`advance`; others may read the sample lists
    (``t``, ``N_samples`` ...) by index while it runs: they only grow, and ``t`` grows last, so the first
    ``len(t)`` entries of every list are complete.

    Sample m holds the state at t_m and the gamma applied from t_m on (so sample 0 is the initial state).
    """

    CODES = {"solved": 0, "fallback": 1, "soft": 2}

    def __init__(self, dyn: Dynamics, ctrl: "Controller | None", N0: np.ndarray, Nd0: np.ndarray, dt: float,
                 horizon: int | None = None):
        self.dyn, self.ctrl, self.dt = dyn, ctrl, float(dt)
        self.N, self.Nd = np.array(N0, dtype=float), np.array(Nd0, dtype=float)
        self.status = "ok"
        self.steps = 0
        self.by_rest = ctrl is not None and ctrl.spec.actuation == "rest_length"
        if ctrl is not None and horizon is not None:
            ctrl.precompute(self.dt * np.arange(horizon + 1))
        self.t: list[float] = []
        self.N_samples: list[np.ndarray] = []
        self.Nd_samples: list[np.ndarray] = []
        self.gamma: list[np.ndarray] = []
        self.gamma_command: list[np.ndarray] = []
        self.rest_length_command: list[np.ndarray] = []
        self.residual: list[float] = []
        self.solve_ms: list[float] = []
        self.assemble_ms: list[float] = []
        self.control_status: list[int] = []
        self.reference: list[np.ndarray] = []
        with _single_threaded_blas():
            self._pending = self._sample()  # the controller's answer for the current state

    def _sample(self):
        """Record the current state (and, closed loop, the controller's answer there); returns what the
        next step needs: (gamma or None, rest lengths or None)."""
        t = self.steps * self.dt
        N, Nd = self.N, self.Nd
        self.N_samples.append(N)
        self.Nd_samples.append(Nd)
        if self.ctrl is None:
            self.gamma.append(self.dyn.string_force_densities(N, Nd))
            self.t.append(t)  # last: readers count the samples by len(t)
            return None, None
        ctrl = self.ctrl
        cs = ctrl.step(t, N, Nd)
        # the rest lengths that deliver the command: needed now to drive the strings by them; otherwise only
        # the motor schedule of the record, computed when the arrays are asked for (off the hot path)
        rho = ctrl.rest_lengths(N, Nd, cs.gamma, self.dt) if self.by_rest else None
        self.gamma_command.append(cs.gamma)
        self.rest_length_command.append(rho)
        self.gamma.append(self.dyn.string_force_densities(N, Nd, rest_length=rho) if self.by_rest else cs.gamma)
        self.reference.append(ctrl.reference_nodes(t))
        self.residual.append(cs.residual)
        self.solve_ms.append(cs.solve_ms)
        self.assemble_ms.append(cs.assemble_ms)
        self.control_status.append(self.CODES[cs.status])
        self.t.append(t)  # last: readers count the samples by len(t)
        return (None, rho) if self.by_rest else (cs.gamma, None)

    def advance(self, nsteps: int) -> int:
        """Take up to nsteps steps (stops early when the run diverges); returns the steps taken."""
        with _single_threaded_blas():
            return self._advance(nsteps)

    def _advance(self, nsteps: int) -> int:
        taken = 0
        while taken < nsteps and self.status == "ok":
            if self.ctrl is None:
                r = rk4(self.dyn, self.N, self.Nd, self.dt, nsteps - taken, t0=self.steps * self.dt)
                for i in range(len(r.t)):
                    self.steps += 1
                    self.N_samples.append(r.N_out[i])
                    self.Nd_samples.append(r.Nd_out[i])
                    self.gamma.append(r.gamma_out[i])
                    self.t.append(self.steps * self.dt)
                taken += r.steps
                self.N, self.Nd = r.N, r.Nd
                self.status = r.status
                break
            gamma, rho = self._pending
            r = rk4(self.dyn, self.N, self.Nd, self.dt, 1, gamma=gamma, rest_length=rho)
            if r.status != "ok":
                self.status = r.status
                break
            self.N, self.Nd = r.N, r.Nd
            self.steps += 1
            taken += 1
            self._pending = self._sample()
        return taken

    def arrays(self) -> dict[str, np.ndarray]:
        """The samples so far as arrays: t (T,), N, Nd (T, 3, n), gamma (T, alpha) and, closed loop,
        residual, solve_ms, assemble_ms, control_status, gamma_command, rest_length_command, reference."""
        s = self.dyn.structure
        T = len(self.t)
        out = {"t": np.array(self.t[:T]), "N": np.array(self.N_samples[:T]).reshape(-1, 3, s.n),
               "Nd": np.array(self.Nd_samples[:T]).reshape(-1, 3, s.n),
               "gamma": np.array(self.gamma[:T]).reshape(-1, s.alpha)}
        if self.ctrl is not None:
            out.update(residual=np.array(self.residual[:T]), solve_ms=np.array(self.solve_ms[:T]),
                       assemble_ms=np.array(self.assemble_ms[:T]),
                       control_status=np.array(self.control_status[:T], dtype=np.int8),
                       gamma_command=np.array(self.gamma_command[:T]).reshape(-1, s.alpha),
                       rest_length_command=np.array(
                           [rho if rho is not None else self.ctrl.rest_lengths(N, Nd, g, self.dt) for rho, N, Nd, g in
                            zip(self.rest_length_command[:T], self.N_samples[:T], self.Nd_samples[:T],
                                self.gamma_command[:T])]).reshape(-1, s.alpha),
                       reference=np.array(self.reference[:T]).reshape(-1, 3, s.n))
        return out

    def trajectory(self) -> Trajectory:
        """The run so far as a :class:`Trajectory` (derived figures included)."""
        arr = self.arrays()
        traj = _trajectory(self.dyn, arr["t"], arr["N"], arr["Nd"], arr["gamma"])
        traj.extra = {k: v for k, v in arr.items() if k not in ("t", "N", "Nd", "gamma")}
        traj.status, traj.dt, traj.steps, traj.evaluations = self.status, self.dt, self.steps, 4 * self.steps
        traj.duration = self.steps * self.dt
        return traj


def _run_rk4(dyn: Dynamics, N0: np.ndarray, Nd0: np.ndarray, dt: float, nsteps: int, out_every: int,
             progress: Callable[[float, float], None] | None) -> StepResult:
    """RK4 in chunks of whole output intervals, so that progress can be reported between chunks."""
    chunk = max(out_every, (nsteps // 100) // out_every * out_every) if progress else nsteps
    N, Nd = N0, Nd0
    parts: list[StepResult] = []
    done = 0
    while done < nsteps:
        m = min(chunk, nsteps - done)
        r = rk4(dyn, N, Nd, dt, m, t0=done * dt, out_every=out_every)
        parts.append(r)
        done += r.steps
        N, Nd = r.N, r.Nd
        if r.status != "ok":
            break
        if progress is not None:
            progress(done / nsteps, done * dt)
    return StepResult(
        N, Nd, np.concatenate([p.t for p in parts]), np.concatenate([p.N_out for p in parts]),
        np.concatenate([p.Nd_out for p in parts]), np.concatenate([p.gamma_out for p in parts]),
        parts[-1].status, done, sum(p.evaluations for p in parts))


def _trajectory(dyn: Dynamics, t: np.ndarray, N: np.ndarray, Nd: np.ndarray, gamma: np.ndarray) -> Trajectory:
    """Derived per-sample figures: tensions, bar-length error, energy and momenta."""
    s = dyn.structure
    S = N[:, :, s.strings[:, 1]] - N[:, :, s.strings[:, 0]]
    tension = gamma * np.linalg.norm(S, axis=1)
    if s.beta and len(s.active_bars):
        act = s.active_bars
        Bv = N[:, :, s.bars[act, 1]] - N[:, :, s.bars[act, 0]]
        bar_error = np.abs(np.linalg.norm(Bv, axis=1) - s.bar_lengths[act]).max(axis=1)
    else:
        bar_error = np.zeros(len(t))
    P = np.einsum("tdi,ij->tdj", Nd, s.M)  # (T, 3, n)
    kinetic = 0.5 * np.einsum("tdj,tdj->t", Nd, P)
    L = np.linalg.norm(S, axis=1)
    potential = 0.5 * np.sum(s.stiffness * np.maximum(L - s.rest_length, 0.0) ** 2, axis=1)
    potential = potential - np.einsum("dj,tdj->t", dyn.W, N)
    momentum = P.sum(axis=2)
    ang = np.cross(np.moveaxis(N, 1, 2), np.moveaxis(P, 1, 2)).sum(axis=1)
    return Trajectory(structure=s, t=t, N=N, Nd=Nd, gamma=gamma, tension=tension, bar_error=bar_error,
                      energy=kinetic + potential, kinetic=kinetic, momentum=momentum, angular_momentum=ang)
