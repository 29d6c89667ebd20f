"""Member clearance in the records, the CLI and the exports (issue 13, part A).

The case whose contact is known in closed form: a bar b1 (radius 20 mm) lies along y at height 0.5 m over a
string s1 (capsule radius 10 mm) stretched along x between two pinned nodes, and falls under gravity with
nothing attached, so it translates without turning: its height is z(t) = 0.5 - g t^2 / 2 (RK4 integrates
the quadratic exactly). The centre lines cross in plan at both midpoints, so their distance is |z|, the
clearance |z| - 30 mm: b1 passes through s1 between z = +30 mm and z = -30 mm, deepest (30 mm less the
sample's |z|) where z crosses 0. Every expected figure below comes from that formula, not from the code.
"""

from __future__ import annotations

import contextlib
import io
import json
import re
import shutil
from pathlib import Path

import av
import numpy as np
import pytest

from structures import simulate as sim
from structures.dynamics import Dynamics
from structures.export import colors
from structures.export import video as V
from structures.export.replay import CONTACTS_ID, write_replay_html
from structures.formats import scenario_from_dict
from structures.simulate import LiveRun, Trajectory, simulate
from studio.cli import main
from tests.helpers import assert_user_error, run

ROOT = Path(__file__).resolve().parents[1]
ASSETS = ROOT / "assets"
G = 9.81  # m/s^2
Z0 = 0.5  # m: the bar's starting height over the string
RADII = 0.02 + 0.01  # m: bar radius + string radius
MARGIN = 0.05  # m
DT, DURATION = 1e-3, 0.4  # s
W, H = 320, 240  # px

FALL = {"format": "tensegrity-scenario/1", "name": "bar through a string",
        "structure": {"nodes": [[-1, 0, 0], [1, 0, 0], [0, -1, Z0], [0, 1, Z0]],
                      "bars": [{"nodes": [2, 3], "mass": 1.0, "radius": 0.02}],
                      "strings": [{"nodes": [0, 1], "stiffness": 100.0, "rest_length": 2.0}],
                      "pinned": [0, 1]},
        "gravity": [0, 0, -G], "duration": DURATION, "dt": DT,
        "clearance": {"string_radius": 0.01, "margin": MARGIN}}


def expected_clearance(t: np.ndarray) -> np.ndarray:
    """b1-s1's clearance at times t, m, in closed form."""
    return np.abs(Z0 - 0.5 * G * t ** 2) - RADII


@pytest.fixture(scope="module")
def fall_run(tmp_path_factory):
    """(scenario path, run folder, simulate's stdout)."""
    d = tmp_path_factory.mktemp("fall")
    path = d / "fall.json"
    path.write_text(json.dumps(FALL))
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        assert main(["simulate", str(path), "--out", str(d / "run"), "--quiet"]) == 0
    return path, d / "run", out.getvalue()


@pytest.fixture
def run_dir(fall_run, tmp_path):
    d = tmp_path / "run"
    shutil.copytree(fall_run[1], d)
    return d


def test_a_bar_falling_through_a_string_is_recorded_with_its_contact_and_penetration(fall_run):
    _, d, _ = fall_run
    t = DT * np.arange(round(DURATION / DT) + 1)
    c = expected_clearance(t)
    contact = np.flatnonzero(c <= 0)
    deepest = int(np.argmin(c))
    summary = json.loads((d / "summary.json").read_text())["clearance"]
    assert summary["first_contact_t"] == pytest.approx(t[contact[0]], abs=1e-12)
    assert summary["first_contact_pair"] == ["b1", "s1"] == summary["deepest_penetration_pair"]
    assert summary["deepest_penetration_m"] == pytest.approx(-c[deepest], abs=1e-9)
    assert summary["deepest_penetration_t"] == pytest.approx(t[deepest], abs=1e-12)
    assert summary["contact_frames"] == len(contact) == 19  # z from +30 to -30 mm: 0.310 .. 0.328 s
    assert summary["threshold_m"] == MARGIN
    assert summary["settings"] == {"string_radius": 0.01, "margin": MARGIN, "ground": None,
                                   "design_crossings": "exempt"}
    assert summary["design_crossings_exempt"] == 0 and summary["exempt_pairs"] == []

    traj = Trajectory.load(d)  # the arrays read back, the settings too
    assert traj.clearance.margin == MARGIN and traj.clearance.string_radius == 0.01
    np.testing.assert_allclose(traj.extra["clearance_min"], c, atol=1e-9)
    assert (traj.extra["clearance_pair"] == [0, 1]).all()  # members: b1 = 0, s1 = 1 (bars first)
    close = np.flatnonzero(c < MARGIN)
    np.testing.assert_array_equal(np.sort(traj.extra["clearance_close_frame"]), close)
    np.testing.assert_allclose(traj.extra["clearance_close"], c[traj.extra["clearance_close_frame"]], atol=1e-9)
    assert traj.summary()["clearance"] == summary


def test_simulate_prints_the_contact_in_one_line(fall_run):
    _, _, out = fall_run
    t = DT * np.arange(round(DURATION / DT) + 1)
    c = expected_clearance(t)
    k = int(np.argmin(c))
    line = (f"  contact: b1-s1 first at t = {t[np.argmax(c <= 0)]:.2f} s, deepest {-1e3 * c[k]:.3g} mm at "
            f"{t[k]:.2f} s, 19 frames")
    assert line in out.splitlines(), out


def test_a_run_without_contact_prints_its_least_clearance(tmp_path, capsys):
    d = dict(FALL, duration=0.2)  # z(0.2 s) = 0.304 m: clear of the string throughout
    path = tmp_path / "short.json"
    path.write_text(json.dumps(d))
    code, out, err = run(capsys, "simulate", path, "--out", tmp_path / "run", "--quiet")
    assert code == 0, err
    least = expected_clearance(np.array([0.2]))[0]
    assert f"  clearance: least {1e3 * least:.3g} mm (b1-s1 at t = 0.20 s); no contact" in out.splitlines()


def test_the_studio_run_records_the_same_clearance_as_simulate():
    sc = scenario_from_dict(FALL)
    traj = simulate(sc.structure, **sc.simulate_kwargs())
    dyn = Dynamics(sc.structure, gravity=sc.gravity)
    N0, Nd0 = sim.initial_state(dyn, None, None, [])
    live = LiveRun(dyn, None, N0, Nd0, DT)
    live.advance(round(DURATION / DT))
    studio = live.trajectory(sc.clearance)
    for name in ("clearance_min", "clearance_pair", "clearance_close_frame", "clearance_close_pair",
                 "clearance_close"):
        np.testing.assert_array_equal(studio.extra[name], traj.extra[name])
    assert studio.summary()["clearance"] == traj.summary()["clearance"]


# ---------------------------------------------------------------------------------------------- hostile files
def reseal(d: Path, arrays: dict[str, np.ndarray] | None = None, edit=None) -> None:
    """Write ``arrays`` into d/trajectory.npz and seal summary.json over them again (as a hostile writer
    can: the seal is no signature), after ``edit(summary)``; only the new checks can refuse the folder."""
    if arrays is not None:
        with open(d / "trajectory.npz", "wb") as f:
            np.savez_compressed(f, **arrays)
    summary = json.loads((d / "summary.json").read_text())
    with np.load(d / "trajectory.npz") as z:
        summary["arrays_sha256"] = sim.arrays_sha256({k: z[k] for k in z.files})
    if edit is not None:
        edit(summary)
    (d / "summary.json").write_text(json.dumps(summary))


def members(d: Path) -> dict[str, np.ndarray]:
    with np.load(d / "trajectory.npz") as z:
        return {k: z[k] for k in z.files}


def refused(capsys, d: Path, tmp_path: Path, *fragments: str) -> None:
    code, _, err = run(capsys, "export", d, "--csv", "--out", tmp_path / "tables")
    assert_user_error(code, err, *fragments)
    assert len(err.strip().splitlines()) == 1 and not (tmp_path / "tables").exists()


HOSTILE_ARRAYS = [
    (lambda a: a.update(clearance_close_frame=a["clearance_close_frame"] + 400),
     ["clearance_close_frame: holds", "expected sample indices 0 to 400"]),
    (lambda a: a.update(clearance_pair=a["clearance_pair"] + 5), ["clearance_pair: holds 6",
                                                                  "member indices -1 (ground or none) to 1"]),
    (lambda a: a["clearance_min"].__setitem__(7, np.nan), ["clearance_min: holds NaN"]),
    (lambda a: a.update(clearance_close=a["clearance_close"].astype(np.float32) == 0),
     ["clearance_close: expected floating-point numbers"]),
    (lambda a: a.update(clearance_close_frame=a["clearance_close_frame"].astype(float)),
     ["clearance_close_frame: expected whole numbers"]),
    (lambda a: a.update(clearance_close_pair=np.zeros((3, 2), np.int64)),
     ["clearance_close_pair: shape (3, 2) does not fit", "expected ("]),
    (lambda a: a.update(clearance_min=a["clearance_min"][:-1]), ["clearance_min: shape (400,)", "expected (401,)"]),
    (lambda a: a.pop("clearance_close"), ["clearance arrays incomplete (no clearance_close)"]),
    (lambda a: a.update(avoidance_rows=np.zeros(401, np.int32)), ["avoidance arrays incomplete"]),
]


@pytest.mark.parametrize("craft, fragments", HOSTILE_ARRAYS)
def test_hostile_clearance_arrays_are_refused_in_one_line(capsys, run_dir, tmp_path, craft, fragments):
    arrays = members(run_dir)
    craft(arrays)
    reseal(run_dir, arrays)
    refused(capsys, run_dir, tmp_path, "trajectory.npz", *fragments)


HOSTILE_SUMMARIES = [
    (lambda s: s["clearance"].update(first_contact_t="soon"), ["clearance.first_contact_t: expected a finite number"]),
    (lambda s: s["clearance"].update(min_clearance_pair=["b1"]), ["clearance.min_clearance_pair: expected two"]),
    (lambda s: s["clearance"].update(contact_frames=-3), ["clearance.contact_frames: expected a whole number"]),
    (lambda s: s["clearance"].pop("settings"), ["clearance.settings: missing"]),
    (lambda s: s["clearance"]["settings"].update(margin=-1.0), ["clearance.margin", "-1.0"]),
    (lambda s: s["clearance"]["settings"].update(colour="red"), ["clearance.settings", "colour"]),
    (lambda s: s.update(clearance=[1, 2]), ["clearance: expected an object"]),
    (lambda s: s.update(avoidance={"samples_with_rows": 1.5}), ["avoidance.samples_with_rows: expected a whole"]),
    (lambda s: s.update(avoidance={"samples_with_rows": 1, "samples_binding": 0, "samples_yielded": 0,
                                   "samples_lost": 0, "least_h_m": None, "pairs_total": 1, "pairs": [{"pair": 3}]}),
     ["avoidance.pairs[0].pair: expected text"]),
]


@pytest.mark.parametrize("edit, fragments", HOSTILE_SUMMARIES)
def test_hostile_clearance_summaries_are_refused_in_one_line(capsys, run_dir, tmp_path, edit, fragments):
    reseal(run_dir, edit=edit)
    refused(capsys, run_dir, tmp_path, "summary.json", *fragments)


def old_folder(run_dir: Path) -> Path:
    """``run_dir`` as written before clearance was recorded: no clearance arrays, no summary object."""
    arrays = {k: v for k, v in members(run_dir).items() if not k.startswith("clearance")}
    reseal(run_dir, arrays, edit=lambda s: s.pop("clearance"))
    return run_dir


def test_a_run_folder_from_before_loads_and_its_exports_measure_the_contacts(run_dir, tmp_path):
    traj = Trajectory.load(old_folder(run_dir))
    assert traj.clearance is None and "clearance" not in traj.summary()
    rc = traj.run_clearance()  # measured now, default settings (string radius 0: only the bar's 20 mm)
    c = np.abs(Z0 - 0.5 * G * traj.t ** 2) - 0.02
    np.testing.assert_allclose(rc.minimum, c, atol=1e-9)
    # the video frame at 1/3 s stands for samples 301..333; b1 touches s1 in 0.313..0.325 s (|z| <= 20 mm)
    path = tmp_path / "old.mp4"
    V.write_video(traj, path, width=W, height=H, fps=30)
    frames = decoded(path)
    assert red_pixels(frames[10]) > 50 and red_pixels(frames[0]) == 0 and red_pixels(frames[8]) == 0


# ---------------------------------------------------------------------------------------------- exports
def decoded(path: Path) -> list[np.ndarray]:
    with av.open(str(path)) as c:
        return [f.to_ndarray(format="bgr24") for f in c.decode(c.streams.video[0])]


def red_pixels(bgr: np.ndarray, tol: int = 40) -> int:
    """Pixels of the scene within ``tol`` of the contact red (pinned nodes' red, (200, 40, 40), is not); the
    right of the frame, where the legend shows a contact swatch for a run with contacts, left out."""
    want = colors.CONTACT[::-1].astype(int)
    scene = bgr[:, : int(0.8 * bgr.shape[1])].astype(int)
    return int((np.abs(scene - want).max(axis=2) <= tol).sum())


def test_the_video_draws_the_pair_red_in_the_frames_where_it_is_close(fall_run, tmp_path):
    traj = Trajectory.load(fall_run[1])
    c = expected_clearance(traj.t)
    close = np.flatnonzero(c < MARGIN)  # samples within the margin: 0.293 .. 0.343 s
    assert red_pixels(V.render_frame(traj, int(close[5]), "iso", W, H)) > 50
    assert red_pixels(V.render_frame(traj, 0, "iso", W, H), tol=0) == 0
    assert red_pixels(V.render_frame(traj, int(close[0]) - 1, "iso", W, H), tol=0) == 0
    path = tmp_path / "fall.mp4"
    V.write_video(traj, path, width=W, height=H, fps=30)
    frames = decoded(path)
    # frame i shows t = i / 30 s and the samples since frame i - 1: frames 9 (0.3 s: samples 268..300), 10
    # and 11 (0.367 s: samples 334..367) hold close samples, frames 0..8 (to 0.267 s) none
    assert len(frames) == 12 and all(red_pixels(frames[i]) > 50 for i in (9, 10, 11))
    assert all(red_pixels(frames[i]) == 0 for i in range(9))


def test_the_replay_lists_the_close_pair_with_its_times(fall_run, tmp_path):
    traj = Trajectory.load(fall_run[1])
    path = tmp_path / "fall.html"
    write_replay_html(traj, path, fps=30)
    page = path.read_text()
    m = re.search(rf'<script type="application/json" id="{CONTACTS_ID}-data">(.*?)</script>', page, re.DOTALL)
    data = json.loads(m.group(1))
    c = expected_clearance(traj.t)
    close = np.flatnonzero(c < MARGIN)
    assert data["threshold_m"] == MARGIN
    (event,) = data["contacts"]
    assert event["pair"] == "b1-s1" and event["samples"] == len(close)
    assert event["first_t"] == pytest.approx(traj.t[close[0]]) and event["last_t"] == pytest.approx(traj.t[close[-1]])
    assert event["least_clearance_m"] == pytest.approx(c.min(), abs=1e-9)
    assert f"b1-s1: t = {traj.t[close[0]]:.2f}-{traj.t[close[-1]]:.2f} s" in page
    assert "members closer than 50 mm (drawn red)" in page


def test_the_replay_recolours_the_members_in_the_close_frames(fall_run, monkeypatch, tmp_path):
    """The colours the page records for bars and strings, frame by frame (caught as the replay sets them)."""
    from structures.export import replay

    seen = []
    real = replay._string_colors
    monkeypatch.setattr(replay, "_string_colors", lambda T, vmax, close: seen.append(close.copy()) or
                        real(T, vmax, close))
    traj = Trajectory.load(fall_run[1])
    write_replay_html(traj, tmp_path / "fall.html", fps=30)
    c = expected_clearance(traj.t)
    frame_t = np.arange(len(seen)) / 30
    # frame k marks s1 when a sample since frame k - 1 is within the margin
    want = [bool((c[(traj.t > frame_t[k - 1] + 1e-9) & (traj.t <= frame_t[k] + 1e-9)] < MARGIN).any())
            if k else bool(c[0] < MARGIN) for k in range(len(seen))]
    assert [bool(s[0]) for s in seen] == want and sum(want) == 3  # frames 9, 10, 11


# ---------------------------------------------------------------------------------------------- check
def test_check_reports_the_reference_trajectory_crossing_members(capsys, tmp_path):
    """The D-bar's n3 held at (1, 1.5): in that shape b3 (n2-n3) and s2 (n1-n3) cross s4 (n4-n6, along
    y = 1), s2 at x = 1/3: strings of 10 mm radius overlap by 20 mm there (s2-s4), b3 (radius 0) by 10 mm."""
    d = json.loads((ASSETS / "dbar_control.json").read_text())
    d["control"]["objectives"][0]["target"] = [[1.0, 1.5]]
    d["clearance"] = {"string_radius": 0.01}
    path = tmp_path / "cross.json"
    path.write_text(json.dumps(d))
    code, out, err = run(capsys, "check", path)
    assert code in (0, 1) and "Traceback" not in err, err
    lines = out.splitlines()
    # initial shape: s2 (n1-n3, y = 0) and s3 (n2-n5, y = -1) are 1 m apart, less two 10 mm radii
    assert "clearance of the initial shape: least 980 mm (s2-s3)" in lines
    i = next(k for k, line in enumerate(lines) if line.startswith("clearance of the reference trajectory"))
    assert "500 shapes over 10 s" in lines[i] and "held at their start" in lines[i]
    assert lines[i + 1] == "  contact: s2-s4 first at t = 0.00 s, deepest 20 mm at 0.00 s, 500 shapes"
    assert any(line.startswith("design crossings left unmeasured") and "s1-s2" in line for line in lines)
    code, out, _ = run(capsys, "check", path, "--json", "--no-suggest")
    report = json.loads(out)["clearance"]
    assert report["reference"]["first_contact_pair"] == ["s2", "s4"] and report["exempt_pairs"] == ["s1-s2"]
    assert report["initial"]["min_clearance_m"] == pytest.approx(0.98)


# ---------------------------------------------------------------------------------------------- avoidance record
def with_barrier_record(traj: Trajectory) -> Trajectory:
    """``traj`` with a controller's barrier record as structures.avoidance writes it: b1-s1 had a row in
    samples 290..299 (binding in 295..299, the objectives yielded in 297..299, clearance lost in 299),
    b1-ground in 298..299."""
    T = len(traj.t)
    frames = np.r_[np.arange(290, 300), [298, 299]]
    pair = np.r_[np.tile([0, 1], (10, 1)), [[0, -1], [0, -1]]].astype(np.int64)
    bound = np.r_[np.arange(290, 300) >= 295, [False, False]]
    rows, binding = np.zeros(T, np.int32), np.zeros(T, np.int32)
    np.add.at(rows, frames, 1)
    np.add.at(binding, frames[bound], 1)
    traj.extra.update(avoidance_rows=rows, avoidance_binding=binding,
                      avoidance_yielded=np.isin(np.arange(T), [297, 298, 299]), avoidance_lost=np.arange(T) == 299,
                      avoidance_frame=frames.astype(np.int64),
                      avoidance_pair=pair, avoidance_h=np.linspace(0.02, 0.001, len(frames)), avoidance_bound=bound)
    return traj


def test_the_barrier_record_is_summarised_saved_and_read_back(fall_run, tmp_path):
    traj = with_barrier_record(Trajectory.load(fall_run[1]))
    traj.save(tmp_path / "run")
    a = json.loads((tmp_path / "run" / "summary.json").read_text())["avoidance"]
    assert (a["samples_with_rows"], a["samples_binding"], a["samples_yielded"], a["pairs_total"]) == (10, 5, 3, 2)
    assert a["samples_lost"] == 1
    assert a["least_h_m"] == pytest.approx(0.001)
    assert a["pairs"] == [{"pair": "b1-s1", "first_t": pytest.approx(0.29), "last_t": pytest.approx(0.299),
                           "samples": 10, "binding": 5},
                          {"pair": "b1-ground", "first_t": pytest.approx(0.298), "last_t": pytest.approx(0.299),
                           "samples": 2, "binding": 0}]
    back = Trajectory.load(tmp_path / "run")
    np.testing.assert_array_equal(back.extra["avoidance_pair"], traj.extra["avoidance_pair"])
    assert back.extra["avoidance_yielded"].dtype == bool


def test_a_run_cut_at_an_overflow_keeps_the_barrier_rows_of_the_samples_kept():
    extra = {"avoidance_rows": np.array([1, 0, 0, 1, 0, 1], np.int32), "avoidance_frame": np.array([0, 3, 5]),
             "avoidance_pair": np.array([[0, 1], [0, 1], [0, 1]]), "avoidance_h": np.array([0.1, 0.2, 0.3]),
             "avoidance_bound": np.array([True, False, True])}
    cut = sim._cut_extra(extra, 4)  # samples 0..3 kept
    assert cut["avoidance_rows"].tolist() == [1, 0, 0, 1]
    assert cut["avoidance_frame"].tolist() == [0, 3] and cut["avoidance_h"].tolist() == [0.1, 0.2]
    assert cut["avoidance_bound"].tolist() == [True, False] and cut["avoidance_pair"].shape == (2, 2)


def test_the_replays_list_words_the_overlap_as_the_studio_does(fall_run, tmp_path):
    """The page said "least -60 mm" where the studio's list says "deepest 60.0 mm": one wording, from the
    closed-form clearance (the bar's capsule through the string's)."""
    traj = Trajectory.load(fall_run[1])
    path = tmp_path / "fall.html"
    write_replay_html(traj, path, fps=30)
    page = path.read_text()
    c = expected_clearance(traj.t)
    close = np.flatnonzero(c < MARGIN)
    assert (f"b1-s1: t = {traj.t[close[0]]:.2f}-{traj.t[close[-1]]:.2f} s ({len(close)} samples), "
            f"deepest {-c.min() * 1e3:.1f} mm</div>") in page
    assert "least -" not in page


def test_the_video_names_the_close_pair_and_its_depth_under_the_time(fall_run, monkeypatch):
    """The video drew the pair red but never said which pair it was, nor how deep: the frame now names it
    under the time stamp ("b1-s1  deepest 26.9 mm"), over the samples the frame stands for."""
    from structures.export.contacts import caption, run_contacts

    traj = Trajectory.load(fall_run[1])
    c = expected_clearance(traj.t)
    close = np.flatnonzero(c < MARGIN)
    assert caption(run_contacts(traj), int(close[0]), int(close[-1])) == [f"b1-s1  deepest {-c.min() * 1e3:.1f} mm"]
    assert caption(run_contacts(traj), 0, int(close[0]) - 1) == []
    drawn: list[str] = []
    real = V.cv2.putText
    monkeypatch.setattr(V.cv2, "putText", lambda img, text, *a, **kw: drawn.append(text) or real(img, text, *a, **kw))
    k = int(np.argmin(c))
    V.render_frame(traj, k, "iso", W, H)
    assert f"b1-s1  deepest {-c[k] * 1e3:.1f} mm" in drawn
    drawn.clear()
    V.render_frame(traj, int(close[0]) - 1, "iso", W, H)
    assert drawn and not any("b1-s1" in text for text in drawn)  # the time stamp only: nothing close


# ---------------------------------------------------------------------------------------------- one kernel call
def _per_frame(Ns, ends, radius, exempt, threshold):
    """The single-shape kernel frame by frame: (best pairs (T, 2), best values (T, 3), hits as
    (frame, i, j, s, t, clearance) rows in frame order)."""
    from structures import kernels

    pairs, vals, hits = [], [], []
    for f, N in enumerate(Ns):
        bp, bv = np.empty(2, np.int64), np.empty(3)
        hp, hv = np.empty((500, 2), np.int64), np.empty((500, 3))
        count = kernels.member_clearance(np.ascontiguousarray(N), ends, radius, exempt, threshold, bp, bv, hp, hv)
        assert count <= 500
        pairs.append(bp)
        vals.append(bv)
        hits += [(f, *hp[h], *hv[h]) for h in range(count)]
    return np.array(pairs), np.array(vals), np.array(hits).reshape(-1, 6)


def _all_frames(Ns, ends, radius, exempt, threshold, room):
    from structures import kernels

    T = len(Ns)
    bp, bv = np.empty((T, 2), np.int64), np.empty((T, 3))
    hf, hp, hv = np.empty(room, np.int64), np.empty((room, 2), np.int64), np.empty((room, 3))
    count = kernels.member_clearance_frames(np.ascontiguousarray(Ns), ends, radius, exempt, threshold, bp, bv,
                                            hf, hp, hv)
    return count, bp, bv, np.column_stack([hf, hp, hv])[:min(count, room)]


def _three_parallel(y_c: float, y_b: float = 1.0) -> np.ndarray:
    """(3, 6) members a, b, c of unit length along x: a on the x axis, b at height y_b, c at -y_c."""
    return np.array([[0.0, 1.0, 0.0, 1.0, 0.0, 1.0], [0.0, 0.0, y_b, y_b, -y_c, -y_c], [0.0] * 6])


@pytest.mark.parametrize("near", ["b", "c"])
def test_each_frame_bounded_by_the_last_gives_the_single_frame_answer_even_on_an_exact_tie(near):
    """Frame 0: one pair strictly least (a-c at 0.9 m, or a-b); frame 1: a-b and a-c both exactly 1 m apart
    (parallel unit segments: the box gap equals the clearance). The single-shape sweep keeps the tie's pair
    first in its sweep order; the run's sweep, which starts frame 1 bounded by frame 0's pair, must keep the
    same pair, whichever of the two that is (a bound that pruned boxes at exactly its value, or kept its own
    pair on a tie, reports the other one for one of the two parametrisations)."""
    ends = np.array([[0, 1], [2, 3], [4, 5]], np.int64)
    radius, exempt = np.zeros(3), np.zeros(0, np.int64)
    first = _three_parallel(0.9) if near == "c" else _three_parallel(1.0, 0.9)
    Ns = np.stack([first, _three_parallel(1.0)])
    pairs, vals, _ = _per_frame(Ns, ends, radius, exempt, 0.0)
    assert vals[1, 2] == 1.0 and vals[0, 2] == pytest.approx(0.9)  # the tie, in closed form
    count, bp, bv, _ = _all_frames(Ns, ends, radius, exempt, 0.0, 4)
    assert count == 0
    assert np.array_equal(bp, pairs) and np.array_equal(bv, vals)


def test_the_run_kernel_gives_every_frames_answer_bit_for_bit():
    """A random tangle of members moving over 40 frames, with a threshold that makes hits and exempt pairs:
    the one-call kernel's least pairs, values and hits (frame order, each frame's sweep order) are the
    single-shape kernel's frame by frame, exactly; too little room reports the count without writing past."""
    rng = np.random.default_rng(7)
    n, m, T = 30, 40, 40
    ends = np.array([rng.choice(n, 2, replace=False) for _ in range(m)], np.int64)
    radius = rng.uniform(0.0, 0.05, m)
    exempt = np.array(sorted({int(min(i, j) * m + max(i, j)) for i, j in rng.integers(0, m, (6, 2)) if i != j}),
                      np.int64)
    N0, V = rng.normal(size=(3, n)), rng.normal(size=(3, n))
    Ns = np.stack([N0 + 0.02 * f * V for f in range(T)])
    pairs, vals, hits = _per_frame(Ns, ends, radius, exempt, 0.3)
    assert len(hits) > 2 * T  # hits in most frames: the threshold does its work
    count, bp, bv, got = _all_frames(Ns, ends, radius, exempt, 0.3, len(hits) + 3)
    assert count == len(hits)
    assert np.array_equal(bp, pairs) and np.array_equal(bv, vals) and np.array_equal(got, hits)
    count, _, _, few = _all_frames(Ns, ends, radius, exempt, 0.3, 5)
    assert count == len(hits) and np.array_equal(few, hits[:5])


@pytest.mark.parametrize("seed", range(4))
def test_the_run_kernel_remembering_each_pair_gives_every_frames_answer(seed):
    """Members wandering (a random walk of each node, steps up to a tenth of the tangle's size, some frames
    still) with pairs approaching and parting: the kernel that leaves out pairs by their last measurement
    and the members' travel since gives the single-shape answers frame by frame, bit for bit (a bound that
    counted one member's travel, or none, or ignored a still frame's, would lose a pair that closed in)."""
    rng = np.random.default_rng(100 + seed)
    n, m, T = 24, 36, 60
    ends = np.array([rng.choice(n, 2, replace=False) for _ in range(m)], np.int64)
    radius, exempt = rng.uniform(0.0, 0.03, m), np.zeros(0, np.int64)
    steps = rng.normal(size=(T, 3, n)) * rng.uniform(0.0, 0.1, (T, 1, 1))
    steps[rng.random(T) < 0.2] = 0.0
    Ns = rng.uniform(-0.5, 0.5, (3, n)) + np.cumsum(steps, axis=0)
    pairs, vals, hits = _per_frame(Ns, ends, radius, exempt, 0.05)
    count, bp, bv, got = _all_frames(Ns, ends, radius, exempt, 0.05, len(hits) + 3)
    assert len(set(map(tuple, pairs))) >= 5  # the least pair changes hands
    assert count == len(hits) and np.array_equal(got, hits)
    assert np.array_equal(bp, pairs) and np.array_equal(bv, vals)


def test_run_clearance_makes_room_for_every_hit_of_a_crowded_run():
    """More close pairs over the run than the first call has room for: the second call gets them all, in
    frame order, as the single-shape measurement finds them."""
    from structures import collisions

    rng = np.random.default_rng(3)
    n, m, T = 12, 30, 25
    ends = np.array([rng.choice(n, 2, replace=False) for _ in range(m)], np.int64)
    model = collisions.MemberPairs(ends=ends, radius=np.zeros(m), n_bars=m, n_nodes=n, exempt=np.zeros(0, np.int64))
    Ns = np.ascontiguousarray(rng.normal(size=(T, 3, n)))
    pair, minimum, frame, close_pair, close = collisions._measure_frames(Ns, model, 1.0)
    assert len(frame) > collisions._HIT_ROOM
    for f in range(T):
        bp, bv, hp, hv = collisions._measure(Ns[f], model, 1.0)
        assert np.array_equal(pair[f], bp) and minimum[f] == bv[2]
        assert np.array_equal(close_pair[frame == f], hp) and np.array_equal(close[frame == f], hv)
