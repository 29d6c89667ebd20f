"""A run with camera feedback counts what the camera records (N_estimate, Nd_estimate, seen) in the run's size
check, so a studio run cannot take more than its budget by switching the camera on."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from structures import limits
from structures.control import Controller
from structures.dynamics import Dynamics
from structures.formats import load_scenario
from structures.model import StructureError
from structures.simulate import LiveRun
from structures.vision.feedback import CameraObserver, CameraSettings

ASSETS = Path(__file__).resolve().parent.parent / "assets"


def test_the_camera_records_count_in_a_runs_size():
    sc = load_scenario(ASSETS / "triplex_height.json")
    s = sc.structure
    steps = 500
    plain = (steps + 1) * (limits.trajectory_sample_bytes(s.n, s.alpha, True)
                           + limits.run_sample_bytes(s.n, s.alpha, True))
    budget = plain + (steps + 1) * limits.camera_sample_bytes(s.n) // 2  # room for half the camera's records
    dyn = Dynamics(s, gravity=sc.gravity)
    Nd0 = np.zeros((3, s.n))
    LiveRun(dyn, Controller(dyn, sc.control_spec), s.N, Nd0, sc.dt, horizon=steps, budget=budget)  # fits
    obs = CameraObserver(s, CameraSettings(images=False), s.N, Nd0, sc.dt)
    with pytest.raises(StructureError, match=r"^duration: .* would keep 501 samples"):
        LiveRun(dyn, Controller(dyn, sc.control_spec), s.N, Nd0, sc.dt, horizon=steps, budget=budget, observer=obs)
