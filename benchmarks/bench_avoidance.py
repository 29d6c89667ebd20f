"""What collision avoidance (``control.avoidance``, Sec. 5.2.2) costs a closed loop: wall time, solve time,
tracking, and the clearance it keeps, against the same scenario run by the plain controller.

Run: ``python benchmarks/bench_avoidance.py`` (~1 min). Cases: the T2D1 deployment (Sec. 4.3) of zero-thickness
members with the default avoidance (d_min 1 cm), over its first 2 s (no pair near yet: what watching costs) and
whole (its strings meet as it deploys, so clearance wins over the last 2.4 s); the same arm with members of real thickness
(assets/t2d1_deploy_thick.json, plain vs _avoid); the D-bar whose bar sweeps through an added string
(assets/dbar_cross.json, plain vs _avoid). Target from issue 13: the closed loop with avoidance no more than
1.5x the plain one on the arm. Wall times are the best of 3 runs; no test asserts a time.

Columns: ``wall`` s; ``solve`` mean controller solve per step, ms (the barrier's rows and programs included);
``rows`` mean barrier rows a step; ``yield`` steps where the objectives gave way to the clearance; ``least``
the least clearance over the run, mm (negative: overlap); ``track`` RMS over the run of the position
objectives' error |L N R - Ybar|, mm.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

from structures import collisions
from structures.formats import Scenario, load_scenario, scenario_from_dict
from structures.simulate import simulate

ASSETS = Path(__file__).resolve().parent.parent / "assets"


def with_default_avoidance(name: str) -> Scenario:
    """The asset with ``"avoidance": {}`` (the defaults) added to its control section."""
    d = json.loads((ASSETS / f"{name}.json").read_text())
    d["control"]["avoidance"] = {}
    return scenario_from_dict(d, ASSETS, source=f"{name} + avoidance")


def measure(sc: Scenario, repeats: int = 3) -> dict[str, float]:
    best, traj = np.inf, None
    for _ in range(repeats):
        t0 = time.perf_counter()
        traj = simulate(sc.structure, **sc.simulate_kwargs())
        best = min(best, time.perf_counter() - t0)
    clear = collisions.run_clearance(sc.structure, traj.N, traj.t, pairs=sc.clearance.pairs(sc.structure),
                                     ground=sc.clearance.ground)
    ref = traj.extra["reference"]
    err = np.where(np.isnan(ref), 0.0, traj.N - np.nan_to_num(ref))
    ex = traj.extra
    return {"wall": best, "solve": float(ex["solve_ms"].mean()),
            "rows": float(ex["avoidance_rows"].mean()) if "avoidance_rows" in ex else 0.0,
            "yield": int(ex["avoidance_yielded"].sum()) if "avoidance_yielded" in ex else 0,
            "least": float(clear.minimum.min()) * 1e3,
            "track": float(np.sqrt(np.mean(np.sum(err * err, axis=1)))) * 1e3}


def main() -> None:
    arm, arm_kept = load_scenario(ASSETS / "t2d1_deploy.json"), with_default_avoidance("t2d1_deploy")
    cases = [("T2D1 deployment, first 2 s", arm.replace(duration=2.0), arm_kept.replace(duration=2.0)),
             ("T2D1 deployment", arm, arm_kept),
             ("T2D1 deployment, thick members", load_scenario(ASSETS / "t2d1_deploy_thick.json"),
              load_scenario(ASSETS / "t2d1_deploy_thick_avoid.json")),
             ("D-bar, bar through added string", load_scenario(ASSETS / "dbar_cross.json"),
              load_scenario(ASSETS / "dbar_cross_avoid.json"))]
    simulate(cases[0][1].structure, **cases[0][1].replace(duration=0.05).simulate_kwargs())  # compile first
    print(f"{'case':34s} {'run':9s} {'wall s':>7s} {'solve ms':>9s} {'rows':>6s} {'yield':>6s} {'least mm':>9s} "
          f"{'track mm':>9s}  ratio")
    for name, plain, kept in cases:
        p, k = measure(plain), measure(kept)
        for label, m in (("plain", p), ("avoid", k)):
            ratio = f"{k['wall'] / p['wall']:.2f}x" if label == "avoid" else ""
            print(f"{name:34s} {label:9s} {m['wall']:7.3f} {m['solve']:9.3f} {m['rows']:6.1f} {m['yield']:6d} "
                  f"{m['least']:9.3f} {m['track']:9.3f}  {ratio}")


if __name__ == "__main__":
    main()
