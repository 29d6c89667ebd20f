"""``tensegrity export``, in-process through ``studio.cli.main``, on the T-bar free run (assets/tbar_free.json,
0.1 s: 101 samples at dt 1 ms)."""

from __future__ import annotations

import csv
import json
import os
import sys
import types
import zipfile
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("trimesh")

from structures.simulate import Trajectory
from studio.cli import main
from tests.helpers import assert_user_error, run

ROOT = Path(__file__).resolve().parents[1]
ASSETS = ROOT / "assets"
SPOT = 50  # sample checked value by value: t = 0.05 s


def listing(d: Path) -> set[str]:
    return {str(p.relative_to(d)) for p in d.rglob("*")}


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    d = tmp_path_factory.mktemp("tbar") / "run"
    assert main(["simulate", str(ASSETS / "tbar_free.json"), "--out", str(d), "--duration", "0.1", "--quiet"]) == 0
    return d


@pytest.fixture(scope="module")
def traj(run_dir):
    return Trajectory.load(run_dir)


def read_csv(path: Path) -> tuple[list[str], list[list[str]]]:
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    return rows[0], rows[1:]


# ---------------------------------------------------------------------- tables

def test_csv_holds_T_by_n_and_T_by_alpha_rows_with_the_runs_values(capsys, run_dir, traj, tmp_path):
    code, out, err = run(capsys, "export", run_dir, "--csv", "--out", tmp_path / "tables")
    assert code == 0, err
    s = traj.structure
    T = len(traj.t)
    assert T == 101 and s.n == 4 and s.alpha == 4
    head, rows = read_csv(tmp_path / "tables" / "nodes.csv")
    assert head == ["t_s", "node", "label", "x_m", "y_m", "z_m"]
    assert len(rows) == T * s.n == 404
    for i in range(s.n):
        r = rows[SPOT * s.n + i]
        assert float(r[0]) == traj.t[SPOT] == pytest.approx(0.05)
        assert int(r[1]) == i and r[2] == s.labels[i]
        assert [float(x) for x in r[3:]] == traj.N[SPOT, :, i].tolist()  # exact: round-trip repr
    assert [float(x) for x in rows[0][3:]] == [-1.0, 0.0, 0.0]  # n1 starts at x = -1 (moved by l0/2)
    head, rows = read_csv(tmp_path / "tables" / "strings.csv")
    assert head == ["t_s", "string", "a", "b", "gamma_N_per_m", "tension_N", "rest_length_command_m"]
    assert len(rows) == T * s.alpha == 404
    for j in range(s.alpha):
        r = rows[SPOT * s.alpha + j]
        assert float(r[0]) == traj.t[SPOT]
        assert (int(r[1]), int(r[2]), int(r[3])) == (j, *s.strings[j])
        assert float(r[4]) == traj.gamma[SPOT, j] and float(r[5]) == traj.tension[SPOT, j]
        assert float(r[5]) > 0
        # a free run: Eq. A.2 inverted gives back the constant rest length of a taut string
        assert float(r[6]) == pytest.approx(s.rest_length[j], rel=1e-12)
    assert "404 rows" in out


def test_csv_frames_select_rows(capsys, run_dir, traj, tmp_path):
    code, _, err = run(capsys, "export", run_dir, "--csv", "--frames", "0::10", "--out", tmp_path)
    assert code == 0, err
    _, rows = read_csv(tmp_path / "nodes.csv")
    assert len(rows) == 11 * 4
    assert sorted({float(r[0]) for r in rows}) == traj.t[::10].tolist()


def test_json_document(capsys, run_dir, traj, tmp_path):
    code, _, err = run(capsys, "export", run_dir, "--json", "--out", tmp_path / "run.json")
    assert code == 0, err
    doc = json.loads((tmp_path / "run.json").read_text())
    assert doc["format"] == "tensegrity-trajectory/1"
    assert doc["units"]["positions"] == "m" and doc["units"]["tension"] == "N" and doc["units"]["t"] == "s"
    assert len(doc["t"]) == 101 and doc["t"][SPOT] == traj.t[SPOT]
    assert doc["nodes"]["positions"][SPOT][2] == traj.N[SPOT, :, 2].tolist()
    assert doc["strings"]["tension"][SPOT] == traj.tension[SPOT].tolist()
    assert doc["strings"]["nodes"] == traj.structure.strings.tolist()
    np.testing.assert_allclose(doc["strings"]["rest_length_command"][SPOT], traj.structure.rest_length, rtol=1e-12)


def test_closed_loop_rest_length_command_comes_from_the_run(capsys, tmp_path):
    d = tmp_path / "ctl"
    assert main(["simulate", str(ASSETS / "tbar_control.json"), "--out", str(d), "--duration", "0.05",
                 "--quiet"]) == 0
    capsys.readouterr()
    traj = Trajectory.load(d)
    rho = traj.extra["rest_length_command"]
    code, _, err = run(capsys, "export", d, "--csv")
    assert code == 0, err
    _, rows = read_csv(d / "strings.csv")
    alpha = traj.structure.alpha
    assert len(rows) == len(traj.t) * alpha
    k = len(traj.t) - 1
    assert [float(r[6]) for r in rows[k * alpha:(k + 1) * alpha]] == rho[k].tolist()


# ---------------------------------------------------------------------- meshes

def test_mesh_frames_zip_from_a_run(capsys, run_dir, traj, tmp_path):
    code, out, err = run(capsys, "export", run_dir, "--mesh", "glb", "--frames", "0::10", "--out", tmp_path,
                         "--quiet")
    assert code == 0, err
    with zipfile.ZipFile(tmp_path / "frames_glb.zip") as z:
        names = sorted(z.namelist())
        index = list(csv.DictReader(z.read("frames.csv").decode().splitlines()))
    assert names == sorted([f"frame_{m:04d}.glb" for m in range(11)] + ["frames.csv"])
    assert [int(r["sample"]) for r in index] == list(range(0, 101, 10))
    assert "(11 frames)" in out


def test_mesh_single_sample_and_structure_files(capsys, run_dir, traj, tmp_path):
    import trimesh

    code, out, err = run(capsys, "export", run_dir, "--mesh", "ply", "--frames", "100", "--out", tmp_path)
    assert code == 0, err
    mesh = trimesh.load(tmp_path / "mesh.ply", process=False)
    assert mesh.bounds[0][0] == pytest.approx(traj.N[100, 0].min() - 0.015, abs=1e-6)
    assert "sample 100" in out
    code, out, err = run(capsys, "export", ASSETS / "tbar.json", "--mesh", "obj", "--out", tmp_path / "tbar.obj")
    assert code == 0, err
    mesh = trimesh.load(tmp_path / "tbar.obj", process=False, force="mesh")
    assert len(mesh.vertices) == 2 * 34 + 4 * 34 + 4 * 162  # bars + strings (16-sided) + node spheres
    np.testing.assert_allclose(mesh.bounds, [[-1.015, -1.015, -0.015], [1.015, 1.015, 0.015]], atol=1e-6)
    # a scenario file exports its structure at its initial nodes (tbar_free moves n1 to x = -1, n2 to x = -0.5)
    code, _, err = run(capsys, "export", ASSETS / "tbar_free.json", "--mesh", "stl", "--out", tmp_path)
    assert code == 0, err
    mesh = trimesh.load(tmp_path / "tbar_free.stl")
    np.testing.assert_allclose(mesh.bounds[:, 0], [-1.015, 1.015], atol=1e-6)


# ---------------------------------------------------------------------- the lazily imported exporters

def fake_module(monkeypatch, name: str, function: str, calls: list, fail: bool = False) -> None:
    mod = types.ModuleType(f"structures.export.{name}")

    def write(*args, **kwargs):
        calls.append((args, kwargs))
        Path(args[1]).write_bytes(b"partial")
        if fail:
            raise RuntimeError("encoder crashed")

    setattr(mod, function, write)
    monkeypatch.setitem(sys.modules, f"structures.export.{name}", mod)


def test_video_html_mjcf_are_wired_with_their_options(capsys, monkeypatch, run_dir, tmp_path):
    calls: dict[str, list] = {"video": [], "replay": [], "mjcf": []}
    fake_module(monkeypatch, "video", "write_video", calls["video"])
    fake_module(monkeypatch, "replay", "write_replay_html", calls["replay"])
    fake_module(monkeypatch, "mjcf", "write_mjcf", calls["mjcf"])
    code, _, err = run(capsys, "export", run_dir, "--video", tmp_path / "v.mp4", "--view", "top", "--width", "640",
                         "--height", "480", "--fps", "24", "--speed", "0.5", "--html", tmp_path / "r.html",
                         "--mjcf", tmp_path / "m.xml", "--quiet")
    assert code == 0, err
    (args, kw), = calls["video"]
    assert isinstance(args[0], Trajectory) and len(args[0].t) == 101
    assert kw["view"] == "top" and (kw["width"], kw["height"]) == (640, 480)
    assert kw["fps"] == 24.0 and kw["speed"] == 0.5
    (args, kw), = calls["replay"]
    assert kw == {"fps": 24.0, "speed": 0.5}
    (args, kw), = calls["mjcf"]
    assert args[0].n == 4
    for name in ("v.mp4", "r.html", "m.xml"):
        assert (tmp_path / name).read_bytes() == b"partial"
    assert listing(tmp_path) == {"v.mp4", "r.html", "m.xml"}  # no temporary files left
    # defaults when only the flag is given
    code, _, err = run(capsys, "export", run_dir, "--video", tmp_path / "w.mp4", "--quiet")
    assert code == 0, err
    kw = calls["video"][-1][1]
    assert (kw["view"], kw["width"], kw["height"], kw["fps"], kw["speed"]) == ("iso", 1280, 720, 30.0, 1.0)


def test_a_failing_exporter_leaves_no_file(capsys, monkeypatch, run_dir, tmp_path):
    calls: list = []
    fake_module(monkeypatch, "mjcf", "write_mjcf", calls, fail=True)
    with pytest.raises(RuntimeError, match="encoder crashed"):
        main(["export", str(ASSETS / "tbar.json"), "--mjcf", str(tmp_path / "m.xml")])
    assert len(calls) == 1 and listing(tmp_path) == set()


def test_missing_exporter_module_is_not_available_and_nothing_is_written(capsys, monkeypatch, run_dir, tmp_path):
    monkeypatch.setitem(sys.modules, "structures.export.video", None)  # import fails: ModuleNotFoundError
    code, _, err = run(capsys, "export", run_dir, "--csv", "--out", tmp_path, "--video", tmp_path / "v.mp4")
    assert_user_error(code, err, "--video: not available")
    assert listing(tmp_path) == set()


# ---------------------------------------------------------------------- user errors

@pytest.mark.parametrize("argv, fragments", [
    (["{tmp}/no-such-run", "--csv"], ["no such run folder or structure file"]),
    (["{run}", "--mesh", "fbx"], ["--mesh", "invalid choice", "'fbx'"]),
    (["{run}", "--mesh", "glb", "--frames", "0:500", "--out", "{tmp}"], ["--frames 0:500: stop 500 is out of range",
                                                                          "101 samples"]),
    (["{run}", "--csv", "--frames", "200", "--out", "{tmp}"], ["start 200 is out of range"]),
    (["{run}", "--csv", "--frames", "x:y", "--out", "{tmp}"], ["--frames 'x:y'"]),
    (["{run}", "--mesh", "glb", "--out", "/nonexistent/dir/a.zip"], ["/nonexistent/dir", "does not exist"]),
    (["{run}", "--csv", "--out", "/nonexistent/dir/tables"], ["cannot create the folder"]),
    (["{run}", "--csv", "--out", "{tmp}/t.csv"], ["--csv writes two files; give a folder"]),
    (["{run}", "--json", "--out", "{tmp}/t.glb"], ["expected a .json file name"]),
    (["{run}", "--video", "/nonexistent/v.mp4"], ["--video", "does not exist"]),
    (["{run}"], ["nothing to export"]),
    (["{run}", "--csv", "--view", "top", "--out", "{tmp}"], ["--view: only applies to --video"]),
    (["{run}", "--mesh", "glb", "--fps", "10", "--out", "{tmp}"], ["--fps: only applies to --video and --html"]),
    (["{run}", "--video", "{tmp}/v.mp4", "--width", "0"], ["--width", "must be positive"]),
    (["{assets}/tbar.json", "--csv", "--out", "{tmp}"], ["--csv: needs a run folder"]),
    (["{assets}/tbar.json", "--mesh", "glb", "--frames", "0::2", "--out", "{tmp}"], ["--frames: needs a run folder"]),
    (["{assets}", "--mesh", "glb", "--out", "{tmp}"], ["not a run directory"]),
])
def test_bad_arguments_exit_2_with_one_line_and_write_nothing(capsys, run_dir, tmp_path, argv, fragments):
    out_dir = tmp_path / "out"
    out_dir.mkdir()
    before = listing(run_dir)
    subst = {"{tmp}": str(out_dir), "{run}": str(run_dir), "{assets}": str(ASSETS)}
    args = []
    for a in argv:
        for k, v in subst.items():
            a = a.replace(k, v)
        args.append(a)
    code, _, err = run(capsys, "export", *args)
    assert_user_error(code, err, *fragments)
    assert listing(out_dir) == set()
    assert listing(run_dir) == before
    assert not Path("/nonexistent").exists()


def test_help_documents_every_option(capsys):
    code, out, _ = run(capsys, "export", "--help")
    assert code == 0
    for flag in ("--mesh", "--frames", "--out", "--csv", "--json", "--video", "--view", "--width", "--height",
                 "--fps", "--speed", "--html", "--mjcf", "--min-radius", "--quiet"):
        assert flag in out
    assert "z up" in out and "y up" in out and "frame_0000" in out


def test_real_video_and_mjcf_exporters(capsys, run_dir, tmp_path):
    pytest.importorskip("cv2")
    pytest.importorskip("structures.export.video")
    pytest.importorskip("structures.export.mjcf")
    code, _, err = run(capsys, "export", run_dir, "--video", tmp_path / "v.mp4", "--width", "64", "--height", "64",
                         "--fps", "10", "--mjcf", tmp_path / "m.xml", "--quiet")
    assert code == 0, err
    assert (tmp_path / "v.mp4").stat().st_size > 0 and "<mujoco" in (tmp_path / "m.xml").read_text()
    assert listing(tmp_path) == {"v.mp4", "m.xml"}
    umask = os.umask(0)
    os.umask(umask)
    assert (tmp_path / "v.mp4").stat().st_mode & 0o777 == 0o666 & ~umask  # not mkstemp's 0600


def test_video_rejecting_its_options_comes_before_any_other_file(capsys, run_dir, tmp_path):
    pytest.importorskip("cv2")
    pytest.importorskip("structures.export.video")
    code, _, err = run(capsys, "export", run_dir, "--video", tmp_path / "v.mp4", "--width", "65", "--csv",
                       "--mesh", "glb", "--out", tmp_path, "--quiet")
    assert_user_error(code, err, "width")
    assert listing(tmp_path) == set()
    code, _, err = run(capsys, "export", run_dir, "--video", tmp_path / "v.avi", "--quiet")
    assert_user_error(code, err, "--video", "must end in .mp4")
    assert listing(tmp_path) == set()
