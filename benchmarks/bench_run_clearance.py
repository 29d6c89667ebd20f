"""What recording the members' clearance adds to a run (``Trajectory.record_clearance``, called by every
``simulate`` and by the studio's ``LiveRun.trajectory``), on ``tensegrity simulate assets/t2d1_deploy.json``.

Run: ``python benchmarks/bench_run_clearance.py`` (the kernels compiled, about a minute: the closed loop runs
3 times). No test asserts a time. Figures: the whole ``simulate`` (its wall time, clearance included), the
clearance record alone (best of 5 on that run's samples) per run and per sample, and its share of the run;
then the save (``Trajectory.save``: the arrays compressed, summary.json with its clearance object) with and
without the clearance arrays.
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

from structures.formats import load_scenario
from structures.simulate import simulate

ROOT = Path(__file__).resolve().parents[1]
CLEARANCE = ("clearance_min", "clearance_pair", "clearance_close_frame", "clearance_close_pair", "clearance_close")


def best(fn, repeats: int = 5) -> float:
    """Least wall time of ``repeats`` calls of ``fn``, s."""
    out = float("inf")
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        out = min(out, time.perf_counter() - t)
    return out


def main() -> None:
    sc = load_scenario(ROOT / "assets" / "t2d1_deploy.json")
    kwargs = sc.simulate_kwargs()
    runs = []
    for _ in range(3):
        t = time.perf_counter()
        runs.append((simulate(sc.structure, **kwargs), time.perf_counter() - t))
    traj, wall = min(runs, key=lambda r: r[1])
    T = len(traj.t)
    record = best(lambda: traj.record_clearance(sc.clearance))
    print(f"t2d1_deploy.json: {T} samples, {sc.structure.beta + sc.structure.alpha} members")
    print(f"  simulate (best of 3, clearance included) {wall:.3f} s")
    print(f"  clearance record {1e3 * record:.1f} ms = {1e6 * record / T:.1f} us a sample, "
          f"{100 * record / (wall - record):.2f} % on top of the run without it")
    with tempfile.TemporaryDirectory() as d:
        with_arrays = best(lambda: traj.save(Path(d) / "a"), 3)
        bare = dict(traj.extra)
        for k in CLEARANCE:
            traj.extra.pop(k)
        clearance, traj.clearance = traj.clearance, None
        without = best(lambda: traj.save(Path(d) / "b"), 3)
        traj.extra, traj.clearance = bare, clearance
    print(f"  save: {1e3 * with_arrays:.1f} ms with the clearance arrays and summary, {1e3 * without:.1f} ms without")


if __name__ == "__main__":
    main()
