"""Sweep throughput on Dask (``structures.sweep.run_sweep``): cases per second on a LocalCluster of 1 and of 2
single-threaded worker processes, the speed-up, and the engine's overhead per case.

Run: ``python benchmarks/bench_sweep.py [CASES]`` (default 96; about a minute). No test asserts a time. The
cases are the T2D1 arm's deployment (``assets/t2d1_deploy.json``, 5 s at dt 0.01 s) with Psi and Theta drawn
from a Latin hypercube, each written to a results folder as ``tensegrity sweep`` writes it. The cluster is
started and its workers warmed (kernels, controller imports, then a few cases each) before the clock starts:
the figures are the steady state of a long sweep. "overhead" = (workers x sweep wall - sum of the case walls)
/ cases: the worker time per case spent outside the case (scheduling, pickling, results, writing parts),
against the mean case wall. Measure with the machine otherwise idle (``uptime``): the 2-worker figure needs
both cores; "workers had N % of their cores" (their CPU time over workers x wall) says whether they did.
"""

from __future__ import annotations

import json
import os
import sys
import tempfile
import time
from pathlib import Path

from structures.sweep import run_serial, run_sweep, sweep_from_dict

ROOT = Path(__file__).resolve().parents[1]


def arm_sweep(cases: int, seed: int = 14):
    d = {"format": "tensegrity-sweep/1", "name": "bench: arm deployment gains", "scenario": "t2d1_deploy.json",
         "parameters": [{"name": "psi", "path": "control.objectives[0].psi", "range": [5.0, 80.0]},
                        {"name": "theta", "path": "control.objectives[0].theta", "range": [10.0, 60.0]}],
         "sampling": {"method": "lhs", "samples": cases, "seed": seed}}
    return sweep_from_dict(d, base_dir=ROOT / "assets", source="bench")


def on_cluster(sweep, workers: int) -> dict:
    from distributed import Client, LocalCluster

    cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                           scheduler_kwargs={"dashboard": False}, dashboard_address=None)
    client = Client(cluster)
    try:
        run_sweep(arm_sweep(4 * workers, seed=15), client=client)  # every worker through a few cases first
        cpu0, main0 = client.run(time.process_time), time.process_time()
        with tempfile.TemporaryDirectory() as tmp:
            run = run_sweep(sweep, Path(tmp) / "out", client=client)
        cpu1, main1 = client.run(time.process_time), time.process_time()
    finally:
        client.close()
        cluster.close()
    case_walls = sum(r["wall_s"] for r in run.rows)
    n = len(run.rows)
    worker_cpu = sum(cpu1[w] - cpu0[w] for w in cpu0)
    return {"workers": workers, "wall_s": run.wall_s, "cases_per_s": n / run.wall_s,
            "case_s": case_walls / n, "overhead_s": (workers * run.wall_s - case_walls) / n,
            "core_share": worker_cpu / (workers * run.wall_s), "main_cpu_s_per_case": (main1 - main0) / n}


def main() -> None:
    cases = int(sys.argv[1]) if len(sys.argv) > 1 else 96
    sweep = arm_sweep(cases)
    print(f"{cases} cases of the T2D1 arm's deployment (5 s at dt 0.01), load {os.getloadavg()[0]:.2f}")
    warm = run_serial(arm_sweep(2, seed=15))  # this process's kernels and imports, for the serial reference
    serial = run_serial(sweep)
    s_case = sum(r["wall_s"] for r in serial.rows) / cases
    print(f"serial (no engine)   {cases / serial.wall_s:6.2f} cases/s   case {s_case * 1e3:6.1f} ms"
          f"  ({len(warm.rows)} warm-up cases first)")
    figures = [on_cluster(sweep, w) for w in (1, 2)]
    for f in figures:
        print(f"LocalCluster, {f['workers']} worker{'s' if f['workers'] > 1 else ' '} {f['cases_per_s']:6.2f} cases/s"
              f"   case {f['case_s'] * 1e3:6.1f} ms   overhead {f['overhead_s'] * 1e3:6.1f} ms/case "
              f"({100 * f['overhead_s'] / f['case_s']:.1f} % of a case)   wall {f['wall_s']:.2f} s   workers had "
              f"{100 * f['core_share']:.0f} % of their cores; client+scheduler {f['main_cpu_s_per_case'] * 1e3:.1f} ms "
              f"CPU/case")
    print(f"speed-up 2 workers / 1: {figures[1]['cases_per_s'] / figures[0]['cases_per_s']:.2f}x")
    c = figures[0]["case_s"] + figures[0]["overhead_s"]
    print(f"on paper, 10,000 such cases on 64 workers: 10,000 x {c * 1e3:.0f} ms / 64 = {10_000 * c / 64:.0f} s")
    print(json.dumps(figures))


if __name__ == "__main__":
    main()
