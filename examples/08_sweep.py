"""Design sweep (issue 14): the T2D1 arm's deployment over a 3 x 3 grid of its gain Psi and its deployment time, on
a Dask LocalCluster (one single-threaded worker process per core); the table and plots written, and the case
with the least peak error among those that stay under 500 N of peak tension loaded back as a scenario.

    python examples/08_sweep.py [OUT]

Uses: ``structures.sweep.load_sweep``, ``run_sweep``, ``case_scenario``, ``plots.write_plots``,
``structures.formats.scenario_from_dict``. The same from the shell: ``tensegrity sweep
assets/sweeps/arm_gains.json --out runs/sweep_arm``.
"""

import sys
from pathlib import Path

from structures.formats import scenario_from_dict
from structures.sweep import case_scenario, load_sweep, run_sweep
from structures.sweep.plots import write_plots

ASSETS = Path(__file__).resolve().parents[1] / "assets"

if __name__ == "__main__":  # Dask's worker processes import this file again: run the sweep only here
    out = Path(sys.argv[1] if len(sys.argv) > 1 else "runs/sweep_arm")
    sweep = load_sweep(ASSETS / "sweeps" / "arm_gains.json")
    done = run_sweep(sweep, out)  # rows are written as cases finish; run it again to resume
    print(f"{len(done.rows)} cases, {done.ran} run on {done.workers} workers in {done.wall_s:.1f} s")
    for r in done.rows:
        print(f"psi {r['psi']:>3}, deployed in {r['deploy_s']} s: {r['status']}, reached {r['reached']}, "
              f"peak error {r['peak_error_m'] * 1e3:.3f} mm, peak tension {r['peak_tension_n']:.1f} N")
    best = min((r for r in done.rows if r["reached"] and r["peak_tension_n"] < 500.0), key=lambda r: r["peak_error_m"])
    scenario = scenario_from_dict(case_scenario(sweep, best))  # what the studio opens for that point
    objective = scenario.control["objectives"][0]
    print(f"least peak error under 500 N: case {best['case'] + 1} of {len(done.rows)}, psi {objective['psi']}, deployed in "
          f"{objective['trajectory']['duration']} s")
    print("wrote", ", ".join(p.name for p in [*done.files, *write_plots(sweep, done.rows, out)]))
