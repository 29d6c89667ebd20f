"""The examples/ scripts run as a newcomer runs them (one line each) and print what they promise."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def run(name: str, *args: str, cwd: Path) -> str:
    p = subprocess.run([sys.executable, str(EXAMPLES / name), *args], cwd=cwd, capture_output=True, text=True,
                       timeout=600)
    assert p.returncode == 0, p.stderr
    return p.stdout


def test_every_example_is_numbered_and_documented():
    names = sorted(p.name for p in EXAMPLES.glob("*.py"))
    assert len(names) >= 5 and all(re.match(r"\d\d_[a-z_]+\.py$", n) for n in names), names
    for n in names:
        text = (EXAMPLES / n).read_text()
        assert text.startswith('"""') and f"python examples/{n}" in text, n  # says how to run it


def test_free_response_prints_the_tbar_frequency(tmp_path):
    out = run("01_free_response.py", cwd=tmp_path)
    f = float(re.search(r"oscillates at ([\d.]+) Hz", out).group(1))
    assert f == pytest.approx(3.855, abs=0.01)  # the T-bar's mode (tests/test_dynamics.py, the CLI's figure)
    assert float(re.search(r"energy drift ([\d.e+-]+)", out).group(1)) < 1e-6


def test_closed_loop_deploys_the_arm(tmp_path):
    out = run("02_closed_loop.py", cwd=tmp_path)
    err = float(re.search(r"final error ([\d.e+-]+) m", out).group(1))
    assert out.splitlines()[-1].startswith("ok:") and err < 1e-3, out


def test_export_writes_a_run_a_mesh_and_a_video(tmp_path):
    run("03_export.py", str(tmp_path / "out"), cwd=tmp_path)
    from structures.simulate import Trajectory

    traj = Trajectory.load(tmp_path / "out" / "run")  # a sealed run folder
    assert traj.t[-1] == pytest.approx(1.0)
    assert (tmp_path / "out" / "tbar.glb").read_bytes()[:4] == b"glTF"
    import av

    with av.open(str(tmp_path / "out" / "tbar.mp4")) as c:
        assert c.streams.video[0].codec_context.name == "h264"


def test_design_check_finds_the_dbar_infeasible_and_suggests_anchors(tmp_path):
    out = run("04_design_check.py", cwd=tmp_path)
    assert "INFEASIBLE" in out and "rows that cannot be met: y(n3)" in out
    assert re.search(r"add a string from n\d to an anchor at", out), out


def test_collision_avoidance_keeps_the_bar_off_the_string(tmp_path):
    out = run("07_collision_avoidance.py", cwd=tmp_path).splitlines()
    plain, kept = out[-2], out[-1]
    assert "dbar_cross.json" in plain and "first contact at t =" in plain
    assert float(re.search(r"least clearance (-?[\d.]+) mm", plain).group(1)) < 0
    assert "dbar_cross_avoid.json (d_min 10 mm)" in kept and "no contact" in kept
    assert float(re.search(r"least clearance (-?[\d.]+) mm", kept).group(1)) >= 10.0 - 1e-3


def test_camera_loop_tracks_the_triplex_within_twice_perfect_feedback(tmp_path):
    out = run("09_camera_loop.py", cwd=tmp_path)
    est = float(re.search(r"estimate: rms ([\d.]+) mm", out).group(1))
    perfect, camera = (float(x) for x in re.search(r"perfect state ([\d.]+) mm, camera ([\d.]+) mm", out).groups())
    assert 0 < est < 1.0  # sub-millimetre estimate of the lab model
    assert perfect > 0.1 and camera < 2 * perfect  # the goal: within 2x perfect state feedback
