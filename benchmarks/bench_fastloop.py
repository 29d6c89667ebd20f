"""The compiled closed loop (structures.fastloop) against the Python path: real-time factor of the thesis's
controlled runs before/after, the per-step breakdown, and how far the two paths' answers lie apart next to
the Python path's own round-off floor.

Run:  python benchmarks/bench_fastloop.py [--repeat R]

1. ``simulate`` of each scenario (best of R): the Python path (``TENSEGRITY_PYTHON_LOOP=1``) and the compiled
   one; real time / wall. Also the loop alone (a LiveRun advanced over the horizon, without building the
   Trajectory: tensions, energies, clearance, the motor schedule).
2. Per step on the arm: the compiled batch (controller + RK4) against RK4 alone with gamma held (the same
   kernel), the controller the difference; the Python path's parts (assembly, program, RK4 call).
3. Round-off on the arm (5 s): the largest difference of N (m), N' (m/s) and gamma (N/m) between the paths,
   next to the Python path against itself with its affine map's products in another order (all three axes
   assembled: the other branch of ``control.affine_map``) — the floor below which "the same answer" cannot go.
4. Where the arm's ``simulate`` spends its wall time (the compiled path, the fastest of R runs): the kernel
   batches, the Python controller's steps (step 0 and the hand-backs), the clearance record, the run's arrays
   (the motor schedule), the Trajectory's figures, the references tabulated, and the rest.
"""

from __future__ import annotations

import argparse
import contextlib
import functools
import os
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from bench_control import python_step_parts
from structures import fastloop
from structures import simulate as simulate_module
from structures.control import Controller
from structures.dynamics import Dynamics
from structures.formats import load_scenario
from structures.integrate import rk4
from structures.simulate import LiveRun, simulate

ASSETS = Path(__file__).resolve().parent.parent / "assets"
CASES = (("T-bar position control (Sec. 3.7)", "tbar_control.json"),
         ("D-bar position control (Sec. 3.8)", "dbar_control.json"),
         ("T2D1 arm deployment (Sec. 4.3)", "t2d1_deploy.json"))


def _path(python: bool) -> None:
    os.environ[fastloop.PYTHON_LOOP_ENV] = "1" if python else "0"


def _best(f, repeat: int, clock=time.perf_counter) -> float:
    """The best of ``repeat`` timings of f() by ``clock`` (wall; time.process_time: CPU, steadier on a shared
    machine), after one untimed call."""
    f()  # warm: compilation, imports
    times = []
    for _ in range(repeat):
        t0 = clock()
        f()
        times.append(clock() - t0)
    return min(times)


def _live(sc, dims=None) -> LiveRun:
    """The scenario's closed loop as a LiveRun over its horizon (``dims``: the controller's assembled axes)."""
    dyn = Dynamics(sc.structure, gravity=sc.gravity)
    ctrl = Controller(dyn, sc.control_spec)
    if dims is not None:
        ctrl._dims = dims  # the reordered products of part 3 (the same rows)
    steps = int(round(sc.duration / sc.dt))
    N0 = sc.structure.N if sc.initial_nodes is None else sc.initial_nodes
    live = LiveRun(dyn, ctrl, N0, np.zeros((3, sc.structure.n)), sc.dt, horizon=steps)
    live.advance(steps)
    live.finish()
    return live


def real_time(repeat: int) -> None:
    print("1. real-time factor (simulated s / wall s; CPU: / CPU s), best of", repeat)
    print(f"   {'scenario':36s} {'steps':>5s} {'python':>15s} {'compiled':>15s} {'loop alone':>15s} "
          f"{'CPU: python':>15s} {'compiled':>15s} {'loop alone':>15s}")
    for name, file in CASES:
        sc = load_scenario(ASSETS / file)
        kw = sc.simulate_kwargs()
        steps = int(round(sc.duration / sc.dt))
        figures = []
        for clock in (time.perf_counter, time.process_time):
            _path(True)
            figures.append(_best(lambda: simulate(sc.structure, **kw), repeat, clock))
            _path(False)
            figures.append(_best(lambda: simulate(sc.structure, **kw), repeat, clock))
            figures.append(_best(lambda: _live(sc), repeat, clock))
        f = lambda w: f"{w * 1e3:6.1f} ms {sc.duration / w:5.0f}x"
        print(f"   {name:36s} {steps:5d} " + " ".join(f"{f(w):>15s}" for w in figures))


def breakdown(repeat: int) -> None:
    sc = load_scenario(ASSETS / "t2d1_deploy.json")
    s = sc.structure
    steps = int(round(sc.duration / sc.dt))
    _path(False)
    dyn = Dynamics(s)
    ctrl = Controller(dyn, sc.control_spec)
    live = LiveRun(dyn, ctrl, s.N, np.zeros((3, s.n)), sc.dt, horizon=steps)
    fast = live._compiled_loop()
    y, gamma = ctrl.warm_start.copy(), live._pending[0]

    def batch():
        ctrl.warm_start = y.copy()
        return fast.run(live.N, live.Nd, gamma, 0, steps, steps)  # one sample kept: the loop's own cost

    b = batch()
    whole = _best(batch, repeat) / b.steps
    held = _best(lambda: rk4(dyn, live.N, live.Nd, sc.dt, b.steps, gamma=gamma, out_every=0), repeat) / b.steps
    # the Python path's parts, step by step (benchmarks/bench_control.py's loop)
    _path(True)
    parts = np.array(list(python_step_parts(sc, steps).values())) * 1e6 / steps
    print(f"2. per step on the arm ({b.steps} steps in one batch; {steps - b.steps} left to Python at a hand-back)")
    print(f"   compiled: {whole * 1e6:6.1f} us = RK4 {held * 1e6:6.1f} us + controller {(whole - held) * 1e6:6.1f} us")
    print(f"   python:   {parts.sum():6.1f} us = assembly {parts[0]:6.1f} + program {parts[1]:6.1f} "
          f"+ RK4 call {parts[2]:6.1f} us")


def roundoff() -> None:
    sc = load_scenario(ASSETS / "t2d1_deploy.json")
    _path(True)
    ref, reordered = _live(sc).arrays(), _live(sc, dims=(0, 1, 2)).arrays()
    _path(False)
    fast = _live(sc).arrays()
    print("3. round-off on the arm, 5 s: largest difference from the Python path")
    for name, other in (("compiled", fast), ("python, reordered", reordered)):
        print(f"   {name:18s} " + "  ".join(f"{k} {np.abs(ref[k] - other[k]).max():.1e}" for k in ("N", "Nd", "gamma")))


#: the parts of a run part 4 times: (owner, attribute, label)
PARTS = ((fastloop.FastLoop, "run", "kernel batches"), (Controller, "step", "python controller steps"),
         (simulate_module.Trajectory, "record_clearance", "clearance record"),
         (simulate_module.LiveRun, "arrays", "run arrays (motor schedule)"),
         (simulate_module, "_trajectory", "Trajectory figures"), (Controller, "precompute", "references tabulated"))


@contextlib.contextmanager
def _timing(totals: dict[str, float]) -> Iterator[None]:
    """While inside, every call of the PARTS adds its wall time (s) to totals[label]; restored after."""
    saved = [(owner, name, getattr(owner, name)) for owner, name, _ in PARTS]

    def timed(f, label):
        @functools.wraps(f)
        def call(*args, **kwargs):
            t0 = time.perf_counter()
            try:
                return f(*args, **kwargs)
            finally:
                totals[label] = totals.get(label, 0.0) + time.perf_counter() - t0
        return call

    try:
        for (owner, name, f), (_, _, label) in zip(saved, PARTS):
            setattr(owner, name, timed(f, label))
        yield
    finally:
        for owner, name, f in saved:
            setattr(owner, name, f)


def where(repeat: int) -> None:
    sc = load_scenario(ASSETS / "t2d1_deploy.json")
    kw = sc.simulate_kwargs()
    _path(False)
    simulate(sc.structure, **kw)  # warm
    best: tuple[float, dict[str, float]] | None = None
    for _ in range(repeat):
        totals: dict[str, float] = {}
        with _timing(totals):
            t0 = time.perf_counter()
            simulate(sc.structure, **kw)
            wall = time.perf_counter() - t0
        if best is None or wall < best[0]:
            best = (wall, totals)
    wall, totals = best
    print(f"4. where the arm's simulate goes ({wall * 1e3:.1f} ms, {sc.duration / wall:.0f}x; fastest of {repeat})")
    for label, s in totals.items():
        print(f"   {label:30s} {s * 1e3:6.1f} ms")
    print(f"   {'the rest':30s} {(wall - sum(totals.values())) * 1e3:6.1f} ms")


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()
    real_time(args.repeat)
    breakdown(args.repeat)
    roundoff()
    where(args.repeat)


if __name__ == "__main__":
    main()
