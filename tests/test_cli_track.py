"""``tensegrity simulate --camera-videos`` and ``tensegrity track``: a run the project films, tracked back.

The tolerance comes from the stereo depth law (structures.vision.cameras.depth_sigma): a marker centre
detected to sigma px at depth z is triangulated to sigma_z = z^2 sqrt(2) sigma / (f b) along the ray. The
detector's centroids on clean renders, through near-lossless H.264 (crf 4), are 0.039 px RMS from the true
projections (measured, the same as on the renders), so the tracks are held to the law's figure for 0.25 px
(RMS) and twice that (max): about 6x headroom (measured: 35 um RMS, 77 um max, against 0.34 mm).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from structures.simulate import Trajectory
from structures.vision.cameras import depth_sigma
from structures.vision.calibration import DEFAULT_BOARD, Calibration, load_calibration, save_calibration
from structures.vision.videos import camera_frames
from tests.helpers import assert_user_error, run

ASSETS = Path(__file__).resolve().parent.parent / "assets"


@pytest.fixture(scope="module")
def filmed(tmp_path_factory):
    """A 0.5 s triplex run with camera feedback, filmed at 60 Hz, and its scenario file."""
    root = tmp_path_factory.mktemp("filmed")
    d = json.loads((ASSETS / "triplex_height.json").read_text())
    d.update(duration=0.5, camera={"rate_hz": 60, "latency_s": 0.02})
    (root / "s.json").write_text(json.dumps(d))
    from studio.cli import main

    assert main(["simulate", str(root / "s.json"), "--out", str(root / "run"), "--camera-videos",
                 str(root / "vid"), "--quiet"]) == 0
    return root


def test_a_filmed_run_tracked_back_matches_its_truth(filmed, capsys):
    root = filmed
    vid = root / "vid"
    assert {p.name for p in vid.iterdir()} == {"left.mp4", "right.mp4", "rig_true.json"}
    code, out, err = run(capsys, "track", vid / "left.mp4", vid / "right.mp4", "--calibration",
                         vid / "rig_true.json", "--structure", root / "s.json", "--out", root / "tracked",
                         "--quiet")
    assert code == 0, err
    last = out.strip().splitlines()[-1]
    assert last.startswith("tracked 31 frames (60 Hz, 6 markers): 0 marker-frames lost; ") and "frames/s" in last
    truth = Trajectory.load(root / "run")
    tracked = Trajectory.load(root / "tracked")  # a run folder: export replays it
    times, N = camera_frames(truth, 60.0)
    np.testing.assert_allclose(tracked.t, times - times[0], atol=1e-9)
    rig = load_calibration(vid / "rig_true.json").rig
    z = float(rig.left.to_camera(truth.N[0])[2].max())
    law = float(depth_sigma(z, 0.25, rig.left.intrinsics.fx, rig.baseline))
    free = ~truth.structure.pinned_mask
    err_m = np.linalg.norm(tracked.N - N, axis=1)[:, free]
    assert np.sqrt(np.mean(err_m**2)) < law and err_m.max() < 2 * law, (err_m.max(), law)
    np.testing.assert_allclose(tracked.N[:, :, ~free], N[:, :, ~free], atol=1e-12)  # pins held exactly
    code, out, err = run(capsys, "export", root / "tracked", "--csv", "--out", root / "csv")
    assert code == 0, err


def test_track_refuses_what_it_cannot_use_in_one_line(filmed, capsys, tmp_path):
    vid = filmed / "vid"
    args = ["--calibration", vid / "rig_true.json", "--structure", filmed / "s.json", "--out", tmp_path / "o",
            "--quiet"]
    not_video = tmp_path / "notes.mp4"
    not_video.write_bytes(b"\x00 this is not a video \x00" * 100)
    code, _, err = run(capsys, "track", not_video, vid / "right.mp4", *args)
    assert_user_error(code, err, f"LEFT {not_video}: not a video this machine can read")
    code, _, err = run(capsys, "track", vid / "left.mp4", tmp_path / "missing.mp4", *args)
    assert_user_error(code, err, "RIGHT", "no such video file")
    # a calibration of other cameras (smaller images), and one in the left camera's frame
    cal = load_calibration(vid / "rig_true.json")
    from structures.vision.cameras import Intrinsics, rig_above

    small = rig_above((0, 0, 0.23), 0.5, 0.25, Intrinsics.ideal(640, 480, 500.0))
    save_calibration(Calibration(small, 0, 0, 0, 0, 0, DEFAULT_BOARD, "board"), tmp_path / "small.json")
    code, _, err = run(capsys, "track", vid / "left.mp4", vid / "right.mp4", "--calibration", tmp_path / "small.json",
                       *args[2:])
    assert_user_error(code, err, "frames of 1280 x 720 px, the calibration's cameras take 640 x 480 px")
    save_calibration(Calibration(cal.rig, 0, 0, 0, 0, 0, DEFAULT_BOARD, "left-camera"), tmp_path / "lc.json")
    code, _, err = run(capsys, "track", vid / "left.mp4", vid / "right.mp4", "--calibration", tmp_path / "lc.json",
                       *args[2:])
    assert_user_error(code, err, "its world is the 'left-camera' frame")
    (tmp_path / "bad_cal.json").write_text("{")
    code, _, err = run(capsys, "track", vid / "left.mp4", vid / "right.mp4", "--calibration",
                       tmp_path / "bad_cal.json", *args[2:])
    assert_user_error(code, err, "--calibration")
    assert not (tmp_path / "o").exists()  # nothing written by a refused track


def test_track_refuses_videos_in_which_no_marker_is_ever_matched(filmed, capsys, tmp_path):
    """A calibration of another rig (calibrate --simulate's, 1 m above the origin), or LEFT given twice: not a
    marker matched in a frame, so the 'tracks' would be the start held; refused, nothing written."""
    from structures.vision.cameras import rig_above

    vid = filmed / "vid"
    save_calibration(Calibration(rig_above((0.0, 0.0, 0.0), 1.0), 0, 0, 0, 0, 0, DEFAULT_BOARD, "board"),
                     tmp_path / "other.json")
    tail = ["--structure", filmed / "s.json", "--out", tmp_path / "o", "--quiet"]
    code, _, err = run(capsys, "track", vid / "left.mp4", vid / "right.mp4", "--calibration", tmp_path / "other.json",
                       *tail)
    assert_user_error(code, err, "no marker matched in any of the 31 frame pairs", "--calibration")
    code, _, err = run(capsys, "track", vid / "left.mp4", vid / "left.mp4", "--calibration", vid / "rig_true.json",
                       *tail)
    assert_user_error(code, err, "no marker matched in any of the 31 frame pairs of left.mp4 and left.mp4")
    assert not (tmp_path / "o").exists()


def test_camera_videos_refuses_a_folder_that_is_a_file(filmed, capsys, tmp_path):
    (tmp_path / "taken").write_text("x")
    code, _, err = run(capsys, "simulate", filmed / "s.json", "--out", tmp_path / "run", "--camera-videos",
                       tmp_path / "taken", "--quiet")
    assert_user_error(code, err, "--camera-videos", "exists and is not a folder")
    assert not (tmp_path / "run").exists()  # refused before the run, not after it


def test_videos_of_different_lengths_are_tracked_pairwise_with_a_warning(filmed, capsys, tmp_path):
    d = json.loads((filmed / "s.json").read_text())
    d["duration"] = 0.25
    (tmp_path / "short.json").write_text(json.dumps(d))
    code, _, err = run(capsys, "simulate", tmp_path / "short.json", "--out", tmp_path / "run", "--camera-videos",
                       tmp_path / "vid", "--quiet")
    assert code == 0, err
    vid = filmed / "vid"
    code, out, err = run(capsys, "track", vid / "left.mp4", tmp_path / "vid" / "right.mp4", "--calibration",
                         vid / "rig_true.json", "--structure", filmed / "s.json", "--out", tmp_path / "o", "--quiet")
    assert code == 0, err
    assert "tensegrity: warning: LEFT holds 31 frames, RIGHT 16: tracked the first 16 pairs" in err
    assert out.strip().splitlines()[-1].startswith("tracked 16 frames")
