"""A free response: the T-bar of Sec. 2.8 released from a displaced shape oscillates (about 3.86 Hz).

    python examples/01_free_response.py
"""

from pathlib import Path

import numpy as np

from structures.formats import load_scenario
from structures.simulate import simulate

ASSETS = Path(__file__).resolve().parents[1] / "assets"

scenario = load_scenario(ASSETS / "tbar_free.json")  # structure, initial shape, duration, dt
traj = simulate(scenario.structure, **scenario.simulate_kwargs())

x = traj.N[:, 0, 0] - traj.N[:, 0, 0].mean()  # x of node n1 about its mean, m
upward = np.flatnonzero((x[:-1] < 0) & (x[1:] >= 0))  # zero crossings going up: one per period
frequency = (len(upward) - 1) / (traj.t[upward[-1]] - traj.t[upward[0]])
drift = np.abs(traj.energy - traj.energy[0]).max() / abs(traj.energy[0])
print(f"{traj.status}: {len(traj.t)} samples over {traj.t[-1]:.2f} s, {traj.wall_time_s:.2f} s wall")
print(f"n1 oscillates at {frequency:.3f} Hz; relative energy drift {drift:.1e} (energy is conserved, App. A)")
