"""Closed-loop cost: wall time of the thesis's controlled runs, split into dynamics, Gamma/mu assembly and
the convex program, and the controller step of a 300-node structure.

Run:  python benchmarks/bench_control.py
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
from threadpoolctl import threadpool_limits

from structures.control import ControlSpec, Controller, Objective
from structures.dynamics import Dynamics
from structures.formats import load_scenario
from structures.generators import random_structure
from structures.integrate import rk4
from structures.simulate import simulate

ASSETS = Path(__file__).resolve().parent.parent / "assets"


def python_step_parts(sc, steps: int) -> dict[str, float]:
    """The closed loop of scenario ``sc`` by hand on the Python path, ``steps`` steps, timing its parts: total
    s of the assembly (Gamma, mu), the solve (Eq. 3.28) and the RK4 step."""
    s = sc.structure
    dyn = Dynamics(s)
    ctrl = Controller(dyn, sc.control_spec)
    ctrl.precompute(sc.dt * np.arange(steps + 1))
    N, Nd = (np.array(sc.initial_nodes) if sc.initial_nodes is not None else np.array(s.N)), np.zeros((3, s.n))
    parts = {"assembly (Gamma, mu)": 0.0, "solve (Eq. 3.28)": 0.0, "dynamics (RK4 step)": 0.0}
    with threadpool_limits(limits=1, user_api="blas"):
        for k in range(steps):
            a = time.perf_counter()
            Gamma, mu = ctrl.assemble(k * sc.dt, N, Nd)
            b = time.perf_counter()
            gamma, _, _ = ctrl.solve(Gamma, mu)
            c = time.perf_counter()
            r = rk4(dyn, N, Nd, sc.dt, 1, gamma=gamma)
            N, Nd = r.N, r.Nd
            d = time.perf_counter()
            parts["assembly (Gamma, mu)"] += b - a
            parts["solve (Eq. 3.28)"] += c - b
            parts["dynamics (RK4 step)"] += d - c
    return parts


def run_case(name: str, file: str, repeats: int = 3) -> None:
    sc = load_scenario(ASSETS / file)
    s, kw = sc.structure, sc.simulate_kwargs()
    simulate(s, **kw)  # warm up (compilation, imports)
    walls = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        tr = simulate(s, **kw)
        walls.append(time.perf_counter() - t0)
    wall = min(walls)
    steps = int(round(sc.duration / sc.dt))
    parts = python_step_parts(sc, steps)
    print(f"{name}: {sc.duration:g} s at dt {sc.dt:g} ({steps} steps): {wall:.3f} s wall, "
          f"{sc.duration / wall:.1f}x real time, status {tr.status}")
    for k, v in parts.items():
        print(f"    {k:22s} {v / steps * 1e6:8.1f} us/step")


def big_step(n: int = 300, h: int = 30) -> None:
    s = random_structure(n, class_k=3, seed=1)
    nodes = [int(i) for i in s.free[:h]]
    Y = s.N[:, nodes]
    z = np.zeros_like(Y)
    spec = ControlSpec((Objective.make("position", nodes, "xyz", lambda t: (Y, z, z), psi=2, theta=1),),
                       mode="soft")
    dyn = Dynamics(s)
    ctrl = Controller(dyn, spec)
    N, Nd = np.array(s.N), np.zeros((3, s.n))
    with threadpool_limits(limits=1, user_api="blas"):
        ctrl.step(0.0, N, Nd)
        times = []
        for _ in range(20):
            t0 = time.perf_counter()
            cs = ctrl.step(0.0, N, Nd)
            times.append(time.perf_counter() - t0)
    print(f"controller step, random Class-3 structure: {s.n} nodes, {s.beta} bars, {s.alpha} strings, "
          f"{spec.rows} objective rows: {np.median(times) * 1e3:.2f} ms "
          f"(assembly {cs.assemble_ms:.2f} ms, solve {cs.solve_ms:.2f} ms, {cs.status})")


def main() -> None:
    run_case("T-bar position control (Sec. 3.7)", "tbar_control.json")
    run_case("D-bar position control (Sec. 3.8)", "dbar_control.json")
    run_case("T2D1 arm deployment (Sec. 4.3)", "t2d1_deploy.json")
    run_case("T2D1 arm tilted 1 deg, robust mode", "t2d1_deploy_tilted.json", repeats=1)
    big_step()


if __name__ == "__main__":
    main()
