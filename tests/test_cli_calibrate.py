"""``tensegrity calibrate``: the simulated lab (--simulate, --save-images) and a lab's own image folders, and
the one-line refusals of a mistake."""

from __future__ import annotations

import re
import struct
import zlib
from pathlib import Path

import numpy as np
import pytest

from structures.vision.calibration import load_calibration
from tests.helpers import assert_user_error, run


@pytest.fixture(scope="module")
def simulated(tmp_path_factory) -> tuple[Path, Path]:
    """(calibration file, folder of the saved pairs) of ``calibrate --simulate --views 10``."""
    from studio.cli import main

    d = tmp_path_factory.mktemp("calibrate")
    code = main(["calibrate", "--simulate", "--views", "10", "--out", str(d / "sim.json"), "--save-images",
                 str(d / "pairs"), "--quiet"])
    assert code == 0
    return d / "sim.json", d / "pairs"


def _baseline_mm(out: str) -> float:
    return float(re.search(r"baseline (\d+\.\d+) mm", out).group(1))


def test_simulate_writes_a_calibration_in_the_world(simulated):
    path, pairs = simulated
    cal = load_calibration(path)
    assert cal.world == "board" and cal.views_used == 10
    assert abs(cal.rig.baseline - 0.25) < 1e-3
    assert sorted(p.name for p in (pairs / "left").iterdir())[:3] == ["floor.png", "view_000.png", "view_001.png"]
    assert len(list((pairs / "right").iterdir())) == 11  # and floor.png


def test_the_saved_pairs_calibrate_through_the_lab_form(simulated, capsys, tmp_path):
    """The lab form on the pairs --simulate saved, its floor view named: the same calibration, in the world."""
    sim, pairs = simulated
    out = tmp_path / "lab.json"
    code, stdout, err = run(capsys, "calibrate", pairs / "left", pairs / "right", "--board", "9x6", "--square", "0.04",
                            "--floor", "floor.png", "--floor-at", "0,0,0", "--out", out, "--quiet")
    assert code == 0, err
    line = stdout.strip()
    assert "\n" not in line and "10 of 10 views used" in line and "world board" in line
    assert re.search(r"RMS left 0\.\d+ px, right 0\.\d+ px, stereo 0\.\d+ px", line)
    assert abs(_baseline_mm(line) - 250.0) < 1.0
    lab, ref = load_calibration(out), load_calibration(sim)
    for a, b in zip(lab.rig.cameras, ref.rig.cameras):  # PNG is lossless: the same images, the same fit
        assert np.allclose(a.center, b.center, atol=1e-9) and np.allclose(a.R, b.R, atol=1e-9)


def test_without_a_floor_view_the_rig_is_in_the_left_cameras_frame(simulated, capsys, tmp_path):
    _, pairs = simulated
    code, stdout, err = run(capsys, "calibrate", pairs / "left", pairs / "right", "--board", "9x6", "--square", "0.04",
                            "--out", tmp_path / "lab.json", "--quiet")
    assert code == 0, err
    assert "11 of 11 views used" in stdout and "world left-camera" in stdout  # floor.png is one more board view
    assert err.strip() == (f"tensegrity: warning: {tmp_path / 'lab.json'}: the rig is in the left camera's frame; "
                           "camera feedback and tensegrity track need it registered to the world: add --floor NAME "
                           "(a pair of the board lying on the floor)")  # said now, not by the loop's refusal later
    cal = load_calibration(tmp_path / "lab.json")
    assert np.array_equal(cal.rig.left.R, np.eye(3)) and abs(cal.rig.baseline - 0.25) < 1e-3


def test_a_floor_view_that_is_not_there_is_named(simulated, capsys, tmp_path):
    _, pairs = simulated
    code, _, err = run(capsys, "calibrate", pairs / "left", pairs / "right", "--board", "9x6", "--square", "0.04",
                       "--floor", "ground.png", "--out", tmp_path / "lab.json", "--quiet")
    assert_user_error(code, err, "--floor ground.png: no such image in")


def test_simulate_prints_one_line_and_shows_progress(capsys, tmp_path):
    code, stdout, err = run(capsys, "calibrate", "--simulate", "--views", "6", "--baseline", "0.3", "--height", "1.2",
                            "--noise", "2", "--seed", "4", "--out", tmp_path / "c.json")
    assert code == 0, err
    assert len(stdout.strip().splitlines()) == 1 and abs(_baseline_mm(stdout) - 300.0) < 1.5
    assert "render" in err and "calibrate" in err  # the progress bars


def _png_header(width: int, height: int) -> bytes:
    """A PNG whose header claims width x height (its data is a few bytes): a decompression bomb's shape."""
    ihdr = struct.pack(">IIBBBBB", width, height, 8, 0, 0, 0, 0)
    chunk = lambda kind, data: struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))
    return b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", zlib.compress(b"\0")) + chunk(b"IEND", b"")


def _folders(tmp_path: Path, left: dict[str, bytes], right: dict[str, bytes]) -> tuple[Path, Path]:
    out = []
    for side, files in (("L", left), ("R", right)):
        d = tmp_path / side
        d.mkdir()
        for name, data in files.items():
            (d / name).write_bytes(data)
        out.append(d)
    return out[0], out[1]


def test_lab_folders_with_different_counts_are_refused(simulated, capsys, tmp_path):
    _, pairs = simulated
    left = {p.name: p.read_bytes() for p in sorted((pairs / "left").iterdir())[:3]}
    L, R = _folders(tmp_path, left, dict(list(left.items())[:2]))
    code, _, err = run(capsys, "calibrate", L, R, "--board", "9x6", "--square", "0.04", "--out", tmp_path / "c.json")
    assert_user_error(code, err, "holds 3 images but", "holds 2; pairs are matched by sorted file name")
    assert not (tmp_path / "c.json").exists()


@pytest.mark.parametrize("data, fragment", [(b"not an image", "not a PNG or JPEG image"),
                                            (_png_header(100_000, 100_000), "too large an image"),
                                            (_png_header(9000, 9000), "9000x9000 px is too large")])
def test_a_hostile_image_is_refused_before_it_is_decoded(capsys, tmp_path, data, fragment):
    L, R = _folders(tmp_path, {"a.png": data}, {"a.png": data})
    code, _, err = run(capsys, "calibrate", L, R, "--board", "9x6", "--square", "0.04", "--out", tmp_path / "c.json")
    assert_user_error(code, err, "a.png", fragment)


def test_too_few_views_is_refused_and_nothing_written(capsys, tmp_path):
    out = tmp_path / "c.json"
    code, _, err = run(capsys, "calibrate", "--simulate", "--views", "3", "--out", out, "--quiet")
    assert_user_error(code, err, "found in both images of only 3 of 3 views; at least 5 are needed")
    assert not out.exists()


@pytest.mark.parametrize("argv, fragments", [
    (["--simulate", "L", "R"], ["give either --simulate or LEFT_DIR RIGHT_DIR, not both"]),
    (["L", "R", "--noise", "2"], ["--noise: only applies with --simulate"]),
    (["L"], ["give LEFT_DIR RIGHT_DIR (two folders), got 1"]),
    (["L", "R"], ["need --board COLSxROWS and --square M"]),
    (["--simulate", "--floor", "f.png"], ["--floor: the lab form's"]),
    (["L", "R", "--floor-at", "0,0,0"], ["--floor-at: only applies with --floor"]),
    (["--simulate", "--board", "8x6"], ["--board 8x6:", "one of the two must be even and the other odd"]),
    (["--simulate", "--board", "nine"], ["--board nine: expected COLSxROWS"]),
    (["--simulate", "--square", "5"], ["--square 5: must be a size in m from 0.0001 to 1"]),
    (["--simulate", "--noise", "-1"], ["--noise -1.0: must be a number in [0, 40]"]),
    (["--simulate", "--height", "0.4"], ["floor view: the 9x6 board of 0.04 m squares on the floor is not whole in "
                                         "both cameras' view from 0.40 m above it"]),
])
def test_mistakes_are_one_line_errors(capsys, tmp_path, argv, fragments):
    code, _, err = run(capsys, "calibrate", *argv, "--out", tmp_path / "c.json", "--quiet")
    assert_user_error(code, err, *fragments)


def test_missing_folder_is_named(capsys, tmp_path):
    code, _, err = run(capsys, "calibrate", tmp_path / "nope", tmp_path, "--board", "9x6", "--square", "0.04",
                       "--out", tmp_path / "c.json")
    assert_user_error(code, err, "nope: no such folder")
