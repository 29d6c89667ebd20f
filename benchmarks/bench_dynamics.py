"""Wall time per RK4 step (with the constraint projection) for the thesis's structures and random Class-k ones.

Run:  python benchmarks/bench_dynamics.py
Two figures per structure: the compiled loop (many steps per call: a free-response run) and one call per
step from Python (what a closed-loop run pays, the controller between steps). Also the adaptive
integrator on the double pendulum (Section 2.7) to 1e-12.
"""

from __future__ import annotations

import time

import numpy as np

from structures import presets
from structures.dynamics import Dynamics
from structures.generators import random_structure
from structures.integrate import rk4
from structures.simulate import simulate


def per_step(dyn: Dynamics, steps: int, batched: bool, repeats: int = 5) -> float:
    """Best-of-repeats wall time per RK4 step, microseconds."""
    s = dyn.structure
    rng = np.random.default_rng(0)
    from structures.integrate import project_state
    N0, Nd0, _ = project_state(dyn, s.N, rng.normal(size=(3, s.n)) * 0.01)
    rk4(dyn, N0, Nd0, 1e-4, 2)  # compile / warm up
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        if batched:
            rk4(dyn, N0, Nd0, 1e-4, steps, out_every=steps)
        else:
            N, Nd = N0, Nd0
            for _ in range(steps):
                r = rk4(dyn, N, Nd, 1e-4, 1)
                N, Nd = r.N, r.Nd
        best = min(best, (time.perf_counter() - t0) / steps)
    return best * 1e6


def main() -> None:
    cases = [
        ("T-bar (Sec. 2.8)", presets.build("tbar")),
        ("D-bar (Sec. 2.9)", presets.build("dbar")),
        ("3D T-bar (Class 5)", presets.build("tbar", {"dim": 3})),
        ("T2D1 arm (Sec. 4.3)", presets.build("t2d1-arm")),
        ("T_3D_1 3D", presets.build("tkd1", {"k": 3, "dim": 3})),
    ]
    for n in (30, 100, 300):
        cases.append((f"random Class-3, {n} nodes", random_structure(n, class_k=3, seed=1)))
    cases.append(("random Class-1, 300 nodes", random_structure(300, class_k=1, seed=1)))
    print(f"{'structure':28s} {'n':>4s} {'bars':>5s} {'strings':>7s} {'class':>5s} "
          f"{'loop us/step':>12s} {'call us/step':>12s}")
    for name, s in cases:
        dyn = Dynamics(s)
        loop = per_step(dyn, 2000 if s.n < 50 else 300, True)
        call = per_step(dyn, 500 if s.n < 50 else 100, False)
        print(f"{name:28s} {s.n:4d} {s.beta:5d} {s.alpha:7d} {s.class_k:5d} {loop:12.1f} {call:12.1f}")
    dp = presets.build("double-pendulum")
    simulate(dp, duration=0.01, dt=1e-3, gravity=[0, -9.81, 0], integrator="dop853")  # warm up
    t0 = time.perf_counter()
    tr = simulate(dp, duration=5.0, dt=1e-3, gravity=[0, -9.81, 0], integrator="dop853", rtol=1e-13, atol=1e-14)
    print(f"double pendulum, DOP853 rtol 1e-13, 5 s: {time.perf_counter() - t0:.3f} s wall, "
          f"{tr.steps} steps, {tr.evaluations} evaluations")
    t0 = time.perf_counter()
    tr = simulate(dp, duration=5.0, dt=1e-3, gravity=[0, -9.81, 0])
    print(f"double pendulum, RK4 dt 1e-3, 5 s: {time.perf_counter() - t0:.3f} s wall")


if __name__ == "__main__":
    main()
