"""The studio's status line says the tracking error of the frame shown: at the end of a closed-loop run it is
the run's final error (reports.control_summary's final_error_m, the objectives' own reference, an independent
formulation of the same figure)."""

from __future__ import annotations

import re

import pytest

from structures import presets, reports
from studio.session import arm_control, tracking_error

from tests.browser.conftest import wait_until  # polls a condition; its timeout only bounds a hang
from tests.conftest import recording_session


@pytest.fixture
def arm(server, tmp_path):
    sess = recording_session(server, tmp_path, presets.build("t2d1-arm"), arm_control(),
                             {"duration": 0.5, "dt": 0.01, "closed_loop": True})
    yield sess
    sess.close()


def test_the_status_line_ends_a_run_on_its_final_tracking_error(arm):
    assert arm.start()
    wait_until(lambda: not arm.computing, what="the run to finish")
    arm.pause()
    arm.seek(arm.computed_t())
    line = arm.status_line()
    found = re.search(r"tracking error ([0-9.e+-]+) (mm|m)\b", line)
    assert found, line
    shown = float(found.group(1)) * (1e-3 if found.group(2) == "mm" else 1.0)
    traj = arm.trajectory()
    final = max(o["final_error_m"] for o in reports.control_summary(traj, arm.live.ctrl.spec)["objectives"]
                if "final_error_m" in o)
    assert final > 1e-6  # a 0.5 s deployment is still on its way: a figure worth showing
    assert shown == pytest.approx(final, rel=2e-3)  # three significant figures


def test_tracking_error_counts_only_the_coordinates_the_reference_sets():
    import numpy as np

    N = np.zeros((3, 2))
    R = np.full((3, 2), np.nan)
    assert tracking_error(N, R) == 0.0
    R[1, 0] = 0.25
    N[2, 1] = 9.0  # a coordinate no objective sets
    assert tracking_error(N, R) == 0.25


def test_the_tension_legend_writes_its_range_with_to_not_a_hyphen():
    from studio.panels.simulate import legend_markdown

    text = legend_markdown(1.0, (1.81e-15, 4.53e-05))
    assert "strings drawn 1.81e-15 to 4.53e-05 N" in text  # "1.81e-15-4.53e-05" read as a subtraction
    assert "strings drawn" not in legend_markdown(1.0, None)  # no taut string drawn: no range
