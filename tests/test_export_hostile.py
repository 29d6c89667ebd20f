"""Video and replay options that cannot be honoured, and the temporaries of killed exports (issue 8, item 11).

Absurd ``--fps``/``--speed`` end in one clean line naming the option and the bounds, before OpenCV or viser
sees them (so no C++ noise reaches the terminal); a writer killed outright leaves a recognisable hidden
temporary that the next write into that folder sweeps.
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from structures import fileio, limits
from structures.model import StructureError
from structures.simulate import Trajectory
from studio.cli import main
from tests.helpers import assert_user_error

ROOT = Path(__file__).resolve().parents[1]
ASSETS = ROOT / "assets"
HOUR = 3600.0


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    """The T-bar free response, 0.1 s at dt 1 ms."""
    d = tmp_path_factory.mktemp("tbar") / "run"
    assert main(["simulate", str(ASSETS / "tbar_free.json"), "--out", str(d), "--duration", "0.1", "--quiet"]) == 0
    return d


def export(capfd, *argv) -> tuple[int, str, str]:
    """``tensegrity export ARGV`` in-process, with what reached file descriptors 1 and 2 (not only
    Python's sys.stdout/sys.stderr: OpenCV's C++ messages bypass those)."""
    code = main(["export", *map(str, argv)])
    out, err = capfd.readouterr()
    return code, out, err


# ---------------------------------------------------------------------- fps, speed, frame counts

@pytest.mark.parametrize("options, fragments", [
    (["--fps", "1e-300"], ["--fps: must be a number from 1 to 240 frames per second, got 1e-300"]),
    (["--fps", "1e9", "--speed", "1e-9"], ["--fps: must be a number from 1 to 240"]),
    (["--fps", "30", "--speed", "1e-9"], ["--speed: must be a number from 0.0001 to 10000"]),
    (["--fps", "241"], ["--fps: must be a number from 1 to 240"]),
    (["--speed", "1e5"], ["--speed: must be a number from 0.0001 to 10000"]),
    (["--fps", "240", "--speed", "1e-4"], ["--fps/--speed", "0.1 s run at 240 fps and speed 0.0001",
                                           "240,000 frames; the limit is 108,000"]),
])
@pytest.mark.parametrize("output", ["--video", "--html"])
def test_playback_options_are_checked_up_front_in_one_line(capfd, run_dir, tmp_path, output, options, fragments):
    target = tmp_path / ("v.mp4" if output == "--video" else "r.html")
    code, out, err = export(capfd, run_dir, output, target, *options, "--quiet")
    assert_user_error(code, err, *fragments)
    assert err.count("\n") == 1, err  # nothing else on stderr: no usage, no OpenCV or FFmpeg lines
    assert out == "" and list(tmp_path.iterdir()) == []


def test_the_largest_allowed_frame_count_is_accepted_by_the_check():
    # 0.1 s at 240 fps and speed 0.1 s per s: 240 frames
    assert limits.check_playback(0.1, 240, 0.1) == 240
    assert limits.check_playback(450.0, 240, 1.0) == limits.MAX_VIDEO_FRAMES
    with pytest.raises(StructureError, match=r"^frames: .* 108,001 frames"):
        limits.check_playback(450.0 + 1 / 240, 240, 1.0)


def test_the_video_module_refuses_absurd_rates_before_allocating(run_dir, tmp_path):
    from structures.export import video as V

    traj = Trajectory.load(run_dir)
    with pytest.raises(StructureError, match=r"^fps: must be a number from 1 to 240"):
        V.frame_times(traj, fps=1e9, speed=1e-9)  # was a 711 PiB allocation
    with pytest.raises(StructureError, match=r"^speed: must be a number from 0.0001"):
        V.write_video(traj, tmp_path / "v.mp4", width=64, height=64, fps=30, speed=1e-9)
    with pytest.raises(StructureError, match=r"^frames: .* would have 240,000 frames"):
        V.write_video(traj, tmp_path / "v.mp4", width=64, height=64, fps=240, speed=1e-4)
    assert list(tmp_path.iterdir()) == []


def test_ffmpeg_messages_are_kept_off_the_terminal_and_quoted_in_the_refusal(capfd, run_dir, tmp_path,
                                                                            monkeypatch):
    import av

    from structures.export import video as V

    def noisy(*args, **kwargs):
        """av.open failing the way FFmpeg does: C lines on fd 2, then an FFmpegError."""
        os.write(2, b"[mp4 @ 0x55] Could not find tag for codec h264 in stream #0\n")
        raise av.FFmpegError(-22, "Invalid argument")

    monkeypatch.setattr(V.av, "open", noisy)
    code, out, err = export(capfd, run_dir, "--video", tmp_path / "v.mp4", "--width", "64", "--height", "64",
                            "--quiet")
    assert_user_error(code, err, "--video", "cannot open a mp4 file for writing", "Invalid argument")
    assert err.count("\n") == 1 and "Could not find tag" not in err, err
    assert list(tmp_path.iterdir()) == []


# ---------------------------------------------------------------------- temporaries of killed writers

def dead_pid() -> int:
    """A process id that no process can have (above the kernel's pid_max)."""
    return int(Path("/proc/sys/kernel/pid_max").read_text()) + 1


def touch(path: Path, age_s: float = 0.0) -> Path:
    path.write_bytes(b"partial video")
    t = time.time() - age_s
    os.utime(path, (t, t))
    return path


def test_an_export_sweeps_stale_temporaries_beside_its_target(capfd, run_dir, tmp_path):
    me = os.getpid()
    stale = [touch(tmp_path / f".tensegrity-tmp.{dead_pid()}.v.k3j2a9x0.mp4"),  # its writer is gone
             touch(tmp_path / f".tensegrity-tmp.{me}.v.old0old0.mp4", 2 * HOUR),  # running pid, untouched 2 h
             touch(tmp_path / ".v.abcd1234.tmp.mp4", 2 * HOUR)]  # an earlier version's, untouched 2 h
    kept = [touch(tmp_path / f".tensegrity-tmp.{me}.v.live0000.mp4"),  # a writer at work (this process)
            touch(tmp_path / ".v.abcd5678.tmp.mp4"),  # an earlier version's, recent: maybe at work
            touch(tmp_path / ".notes", 2 * HOUR), touch(tmp_path / "v.tmp.mp4", 2 * HOUR)]  # the user's
    (tmp_path / f".tensegrity-tmp.{dead_pid()}.folder").mkdir()  # folders are never removed
    code, out, err = export(capfd, run_dir, "--video", tmp_path / "v.mp4", "--width", "64", "--height", "64",
                            "--fps", "10", "--quiet")
    assert code == 0, err
    names = {p.name for p in tmp_path.iterdir()}
    assert names == {"v.mp4", f".tensegrity-tmp.{dead_pid()}.folder", *(p.name for p in kept)}
    assert not any(p.exists() for p in stale)


def test_a_run_save_sweeps_what_a_killed_save_left(run_dir, tmp_path):
    d = tmp_path / "run"
    shutil.copytree(run_dir, d)
    left = touch(d / f".tensegrity-tmp.{dead_pid()}.trajectory.x1y2z3w4.npz")
    Trajectory.load(d).save(d)
    assert not left.exists()
    assert sorted(p.name for p in d.iterdir()) == ["structure.json", "summary.json", "trajectory.npz"]


def test_a_video_export_killed_outright_is_swept_by_the_next_one(capfd, run_dir, tmp_path):
    """kill -9 of a real ``tensegrity export --video`` while it encodes: its temporary stays (nothing can
    remove it then); the next export into the folder removes it."""
    target = tmp_path / "v.mp4"
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    # 0.1 s at 240 fps and speed 0.001: 24,000 frames, long enough to be caught at work
    proc = subprocess.Popen([sys.executable, "-m", "studio", "export", str(run_dir), "--video", str(target),
                             "--width", "64", "--height", "64", "--fps", "240", "--speed", "0.001", "--quiet"],
                            cwd=ROOT, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        deadline = time.monotonic() + 120
        temps: list[Path] = []
        while time.monotonic() < deadline and proc.poll() is None:
            temps = [p for p in tmp_path.iterdir() if p.name.startswith(fileio.TEMP_PREFIX)
                     and p.stat().st_size > 0]
            if temps:
                break
            time.sleep(0.05)
        assert temps, f"the export never started writing: {proc.poll()} {proc.stderr.read() if proc.poll() else ''}"
        assert all(p.name.startswith(f"{fileio.TEMP_PREFIX}{proc.pid}.") for p in temps)
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait()
    assert all(p.exists() for p in temps) and not target.exists()
    code, _, err = export(capfd, run_dir, "--video", target, "--width", "64", "--height", "64", "--fps", "10",
                          "--quiet")
    assert code == 0, err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["v.mp4"]


def test_temporaries_are_named_for_their_writer_and_target(tmp_path):
    with fileio.atomic_path(tmp_path / "arm.mp4") as tmp:
        assert tmp.name.startswith(f".tensegrity-tmp.{os.getpid()}.arm.") and tmp.suffix == ".mp4"
        with fileio.atomic_path(tmp) as inner:  # a writer that itself writes atomically (write_video)
            assert inner.name.startswith(f".tensegrity-tmp.{os.getpid()}.arm.") and inner.suffix == ".mp4"
            inner.write_bytes(b"x")
    assert (tmp_path / "arm.mp4").read_bytes() == b"x"
    assert [p.name for p in tmp_path.iterdir()] == ["arm.mp4"]
