"""Collision avoidance (Sec. 5.2.2): a D-bar bar sweeps through an added string under the plain controller;
with control.avoidance the same manoeuvre keeps every pair of members at least d_min apart.

    python examples/07_collision_avoidance.py
"""

from pathlib import Path

from structures.formats import load_scenario
from structures.simulate import simulate

ASSETS = Path(__file__).resolve().parents[1] / "assets"

for name in ("dbar_cross.json", "dbar_cross_avoid.json"):  # the same run, without and with avoidance
    scenario = load_scenario(ASSETS / name)
    traj = simulate(scenario.structure, **scenario.simulate_kwargs())
    clear = traj.run_clearance().summary()  # the run's clearance record (first contact, deepest overlap)
    avoid = scenario.control_spec.avoidance
    goal = f"d_min {avoid.d_min * 1e3:g} mm" if avoid else "no avoidance"
    print(f"{name} ({goal}): least clearance {clear['min_clearance_m'] * 1e3:.1f} mm "
          f"({'-'.join(clear['min_clearance_pair'])} at t = {clear['min_clearance_t']:.2f} s); "
          + (f"first contact at t = {clear['first_contact_t']:.2f} s" if clear["first_contact_t"] is not None
             else "no contact"))
