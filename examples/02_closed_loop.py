"""A closed loop: the T2D1 arm deploys to x = 7 m under the force-density controller (Sec. 4.3, Eq. 3.28).

    python examples/02_closed_loop.py
"""

from pathlib import Path

from structures.formats import load_scenario
from structures.reports import control_summary
from structures.simulate import simulate

ASSETS = Path(__file__).resolve().parents[1] / "assets"

scenario = load_scenario(ASSETS / "t2d1_deploy.json")  # the arm, stowed, with its deployment objective
traj = simulate(scenario.structure, **scenario.simulate_kwargs())  # control=...: the closed loop

report = control_summary(traj, scenario.control_spec)
labels = scenario.structure.labels
for o in report["objectives"]:
    nodes = ", ".join(labels[i] for i in o["nodes"][:4]) + (" ..." if len(o["nodes"]) > 4 else "")
    print(f"{o['kind']} {o['axes']} of {nodes}: final error {o['final_error_m']:.2e} m")
print(f"{traj.status}: {report['calls']} controller calls, {report['steps_flagged']} infeasible, "
      f"median residual {report['residual_median']:.1e} m/s^2, {traj.wall_time_s:.2f} s wall")
