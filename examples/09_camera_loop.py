"""Camera in the loop (Sec. 5.2.1, Figs. 5.1-5.2): the cylindrical triplex's height control closed on a stereo
camera's estimate (rendered images, marker detection, triangulation, the model-based filter) against the same
controller reading the exact state.

    python examples/09_camera_loop.py
"""

import dataclasses
from pathlib import Path

import numpy as np

from structures.formats import load_scenario
from structures.simulate import simulate
from structures.vision.feedback import CameraSettings

ASSETS = Path(__file__).resolve().parents[1] / "assets"


def tracking_rms(traj) -> float:
    """RMS over the run of the position objectives' error |N - Ybar|, m."""
    R = traj.extra["reference"]
    set_ = np.isfinite(R)
    return float(np.sqrt(np.mean((traj.N[set_] - R[set_]) ** 2)))


scenario = load_scenario(ASSETS / "triplex_height.json")
perfect = simulate(scenario.structure, **scenario.simulate_kwargs())
camera = CameraSettings(rate_hz=60.0, latency_s=0.02)  # two 1280 x 720 cameras above it, 60 Hz, 20 ms
seen = simulate(scenario.structure, **dataclasses.replace(scenario, camera=camera).simulate_kwargs())
c = seen.summary()["camera"]
print(f"estimate: rms {c['estimate_error_rms_m'] * 1e3:.3f} mm, max {c['estimate_error_max_m'] * 1e3:.3f} mm over "
      f"{c['frames']} frames")
print(f"tracking error: perfect state {tracking_rms(perfect) * 1e3:.3f} mm, camera {tracking_rms(seen) * 1e3:.3f} mm")
