"""Run folders as one unit, and ``tensegrity export`` trusting nothing it reads (issue 8, item 10).

Every test crafts a damaged run folder the way an interrupted save, a hand edit or a hostile file would,
then runs ``tensegrity export RUN ...`` in-process and expects one clean ``tensegrity: error:`` line (exit
2) naming the file and the fault, and nothing written. The run is the T-bar free response, 0.1 s at dt
1 ms: 101 samples, 4 nodes, 4 strings.
"""

from __future__ import annotations

import dataclasses
import io
import json
import os
import resource
import shutil
import struct
import zipfile
import zlib
from pathlib import Path

import numpy as np
import pytest
from numpy.lib import format as npy

from structures import limits, simulate as sim
from structures.model import StructureError
from structures.simulate import Trajectory
from studio.cli import main
from tests.helpers import assert_user_error, run

ROOT = Path(__file__).resolve().parents[1]
ASSETS = ROOT / "assets"
T, NODES, STRINGS = 101, 4, 4


@pytest.fixture(scope="module")
def good_run(tmp_path_factory):
    d = tmp_path_factory.mktemp("tbar") / "run"
    assert main(["simulate", str(ASSETS / "tbar_free.json"), "--out", str(d), "--duration", "0.1", "--quiet"]) == 0
    return d


@pytest.fixture
def run_dir(good_run, tmp_path):
    """A fresh copy of the good run to damage."""
    d = tmp_path / "run"
    shutil.copytree(good_run, d)
    return d


def listing(d: Path) -> set[str]:
    return {p.name for p in d.iterdir()}


def export_refused(capsys, run_dir: Path, tmp_path: Path, *fragments: str) -> str:
    """``tensegrity export RUN --csv --out OUT`` must end in one clean line holding every fragment and
    write nothing; returns that line."""
    out = tmp_path / "tables"
    before = listing(run_dir)
    code, _, err = run(capsys, "export", run_dir, "--csv", "--out", out)
    assert_user_error(code, err, *fragments)
    assert len(err.strip().splitlines()) == 1, err
    assert not out.exists() and listing(run_dir) == before
    return err.strip()


def npz_members(path: Path) -> dict[str, np.ndarray]:
    with np.load(path) as z:
        return {k: z[k] for k in z.files}


def write_npz(path: Path, arrays: dict[str, np.ndarray]) -> None:
    """An npz as numpy writes it (no seal: what a hostile or damaged file is)."""
    with open(path, "wb") as f:
        np.savez_compressed(f, **arrays)


# ---------------------------------------------------------------------- the seal

def test_a_saved_run_is_sealed_and_reads_back(capsys, run_dir, tmp_path):
    summary = json.loads((run_dir / "summary.json").read_text())
    assert len(summary["arrays_sha256"]) == 64 and len(summary["structure_sha256"]) == 64
    code, out, err = run(capsys, "export", run_dir, "--csv", "--out", tmp_path / "ok")
    assert code == 0, err
    assert f"({T * NODES} rows)" in out


class Killed(BaseException):
    """Stands for kill -9 between two renames: nothing after it runs."""


@pytest.mark.parametrize("killed_at", ["structure.json", "summary.json"])
def test_a_save_killed_between_renames_leaves_a_folder_that_is_refused(capsys, monkeypatch, run_dir, tmp_path,
                                                                       killed_at):
    """A new run saved over an old one, killed after trajectory.npz (or structure.json too) was renamed in:
    the folder holds the new arrays and the old summary. Export refuses it instead of reporting the old
    figures with the new arrays."""
    old = Trajectory.load(run_dir)
    new = dataclasses.replace(old, N=old.N + 0.001, status="diverged: at t = 0.1 s")
    import structures.formats

    real_write, real_structure = sim.atomic_write, structures.formats.save_structure

    def write(path, fn):
        if Path(path).name == killed_at:
            raise Killed
        real_write(path, fn)

    def save_structure(s, path):
        if Path(path).name == killed_at:
            raise Killed
        real_structure(s, path)

    monkeypatch.setattr(sim, "atomic_write", write)
    monkeypatch.setattr(structures.formats, "save_structure", save_structure)
    with pytest.raises(Killed):
        new.save(run_dir)
    monkeypatch.undo()
    assert np.array_equal(npz_members(run_dir / "trajectory.npz")["N"], new.N)  # the new arrays are in
    assert json.loads((run_dir / "summary.json").read_text())["status"] == "ok"  # with the old summary
    export_refused(capsys, run_dir, tmp_path, "trajectory.npz", "does not match", "summary.json",
                   "simulate again")
    new.save(run_dir)  # the save completed: the new run, whole
    back = Trajectory.load(run_dir)
    assert back.status == "diverged: at t = 0.1 s" and np.array_equal(back.N, new.N)


def test_a_structure_edited_after_the_run_is_refused(capsys, run_dir, tmp_path):
    d = json.loads((run_dir / "structure.json").read_text())
    d["bars"] = d["bars"][:1]  # a bar removed: still 4 nodes and 4 strings, the arrays would fit
    (run_dir / "structure.json").write_text(json.dumps(d))
    export_refused(capsys, run_dir, tmp_path, "structure.json", "changed after the run")


def test_moved_nodes_in_structure_json_are_refused(capsys, run_dir, tmp_path):
    text = (run_dir / "structure.json").read_text()
    d = json.loads(text)
    d["nodes"][1] = [x + 0.5 for x in d["nodes"][1]]
    (run_dir / "structure.json").write_text(json.dumps(d))
    export_refused(capsys, run_dir, tmp_path, "structure.json", "changed after the run")


def test_a_summary_without_a_seal_is_refused(capsys, run_dir, tmp_path):
    s = json.loads((run_dir / "summary.json").read_text())
    del s["arrays_sha256"]
    (run_dir / "summary.json").write_text(json.dumps(s))
    export_refused(capsys, run_dir, tmp_path, "summary.json", "no arrays_sha256")


@pytest.mark.parametrize("missing", ["summary.json", "structure.json", "trajectory.npz"])
def test_a_folder_missing_a_file_is_not_a_run(capsys, run_dir, tmp_path, missing):
    (run_dir / missing).unlink()
    export_refused(capsys, run_dir, tmp_path, "not a run directory", f"no {missing}")


# ---------------------------------------------------------------------- damaged archives

def test_a_truncated_npz_is_refused(capsys, run_dir, tmp_path):
    p = run_dir / "trajectory.npz"
    data = p.read_bytes()
    p.write_bytes(data[: len(data) // 2])
    export_refused(capsys, run_dir, tmp_path, "trajectory.npz", "damaged or not an .npz archive")


def test_a_zero_byte_npz_is_refused(capsys, run_dir, tmp_path):
    (run_dir / "trajectory.npz").write_bytes(b"")
    export_refused(capsys, run_dir, tmp_path, "trajectory.npz", "damaged or not an .npz archive")


def test_a_crc_damaged_npz_is_refused(capsys, run_dir, tmp_path):
    p = run_dir / "trajectory.npz"
    data = bytearray(p.read_bytes())
    with zipfile.ZipFile(p) as z:
        info = z.getinfo("N.npy")
    start = info.header_offset + 30 + len(info.filename.encode()) + len(info.extra)
    data[start + info.compress_size // 2] ^= 0xFF  # one byte in the middle of N's deflate data
    p.write_bytes(bytes(data))
    export_refused(capsys, run_dir, tmp_path, "trajectory.npz: N.npy: damaged")


def test_a_stored_member_with_a_bad_crc_is_refused(capsys, run_dir, tmp_path):
    """Uncompressed (np.savez) members have no deflate check: only the CRC catches the flipped byte."""
    arrays = npz_members(run_dir / "trajectory.npz")
    p = run_dir / "trajectory.npz"
    np.savez(p, **arrays)
    data = bytearray(p.read_bytes())
    with zipfile.ZipFile(p) as z:
        info = z.getinfo("N.npy")
    start = info.header_offset + 30 + len(info.filename.encode()) + len(info.extra)
    data[start + info.file_size - 3] ^= 0x01  # a low bit of the last node coordinate: a valid float still
    p.write_bytes(bytes(data))
    export_refused(capsys, run_dir, tmp_path, "trajectory.npz: N.npy: damaged", "Bad CRC-32")


def test_not_a_regular_file_is_refused_without_blocking(capsys, run_dir, tmp_path):
    p = run_dir / "trajectory.npz"
    p.unlink()
    os.mkfifo(p)  # opening a pipe for reading would wait for a writer forever
    export_refused(capsys, run_dir, tmp_path, "trajectory.npz", "not a regular file")
    p.unlink()
    p.symlink_to("/dev/zero")
    export_refused(capsys, run_dir, tmp_path, "trajectory.npz", "not a regular file")


def test_an_npz_larger_than_the_limit_is_refused_before_reading(capsys, run_dir, tmp_path):
    with open(run_dir / "trajectory.npz", "r+b") as f:
        f.truncate(limits.MAX_RUN_FILE_BYTES + 1)  # sparse: no disk is used
    export_refused(capsys, run_dir, tmp_path, "trajectory.npz", "file too large", "the limit is 1.0 GiB")


def raw_zip(path: Path, name: str, deflated: bytes, size: int, crc: int) -> None:
    """A one-member zip whose member ``name`` is the raw deflate stream ``deflated`` of ``size`` bytes."""
    n = name.encode()
    local = struct.pack("<4s5H3L2H", b"PK\x03\x04", 20, 0, 8, 0, 0, crc, len(deflated), size, len(n), 0)
    central = struct.pack("<4s6H3L5H2L", b"PK\x01\x02", 20, 20, 0, 8, 0, 0, crc, len(deflated), size, len(n),
                          0, 0, 0, 0, 0, 0)
    offset = len(local) + len(n) + len(deflated)
    end = struct.pack("<4s4H2LH", b"PK\x05\x06", 0, 0, 1, 1, len(central) + len(n), offset, 0)
    path.write_bytes(local + n + deflated + central + n + end)


def test_a_zip_bomb_is_refused_before_expanding(capsys, run_dir, tmp_path):
    """N.npy: a valid header for (23 million, 3, 4) float64 and 2.2 GB of zeros, deflated to ~2.2 MB."""
    rows = 23_000_000
    header = io.BytesIO()
    npy.write_array_header_1_0(header, {"descr": "<f8", "fortran_order": False, "shape": (rows, 3, NODES)})
    head = header.getvalue()
    body = rows * 3 * NODES * 8
    block = bytes(2**24)
    c = zlib.compressobj(9, zlib.DEFLATED, -15)
    first = c.compress(head) + c.flush(zlib.Z_FULL_FLUSH)
    repeat = c.compress(block) + c.flush(zlib.Z_FULL_FLUSH)  # identical for every further block of zeros
    full, rest = divmod(body, len(block))
    stream = first + repeat * full + c.compress(bytes(rest)) + c.flush()
    crc = zlib.crc32(head)
    for _ in range(full):
        crc = zlib.crc32(block, crc)
    crc = zlib.crc32(bytes(rest), crc)
    raw_zip(run_dir / "trajectory.npz", "N.npy", stream, len(head) + body, crc)
    assert (run_dir / "trajectory.npz").stat().st_size < 3 * 2**20
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss  # KiB
    export_refused(capsys, run_dir, tmp_path, "trajectory.npz", "would take 2.1 GiB in memory",
                   "the limit is 1.0 GiB", "refused before expanding")
    assert resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - peak < 256 * 1024


def test_an_npy_header_claiming_1e11_rows_is_refused_before_allocating(capsys, run_dir, tmp_path):
    arrays = npz_members(run_dir / "trajectory.npz")
    p = run_dir / "trajectory.npz"
    write_npz(p, {k: v for k, v in arrays.items() if k != "N"})
    header = io.BytesIO()
    npy.write_array_header_1_0(header, {"descr": "<f8", "fortran_order": False, "shape": (10**11, 3, NODES)})
    with zipfile.ZipFile(p, "a", zipfile.ZIP_DEFLATED) as z:
        z.writestr("N.npy", header.getvalue() + arrays["N"].tobytes())
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    export_refused(capsys, run_dir, tmp_path, "trajectory.npz", "N.npy", "claims shape (100000000000, 3, 4)",
                   "8.7 TiB")
    assert resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - peak < 256 * 1024


@pytest.mark.parametrize("craft, fragments", [
    (lambda z, a: z.writestr("N.npy", b"not an npy file"), ["N.npy: damaged", "magic string is not correct"]),
    (lambda z, a: z.writestr("../../etc/x.npy", b""), ["unexpected member '../../etc/x.npy'"]),
    (lambda z, a: z.writestr("N.npy", a["t"].astype(object).dumps()), ["N.npy: damaged"]),
])
def test_strange_members_are_refused(capsys, run_dir, tmp_path, craft, fragments):
    arrays = npz_members(run_dir / "trajectory.npz")
    p = run_dir / "trajectory.npz"
    write_npz(p, {k: v for k, v in arrays.items() if k != "N"})
    with zipfile.ZipFile(p, "a") as z:
        craft(z, arrays)
    export_refused(capsys, run_dir, tmp_path, "trajectory.npz", *fragments)


def test_object_arrays_and_duplicate_members_are_refused(capsys, run_dir, tmp_path):
    arrays = npz_members(run_dir / "trajectory.npz")
    p = run_dir / "trajectory.npz"
    write_npz(p, {**arrays, "t": arrays["t"].astype(object)})
    with pytest.raises(StructureError, match=r"t\.npy: holds object data; only real numbers are read"):
        limits.read_npz(p)
    write_npz(p, arrays)
    with zipfile.ZipFile(p, "a") as z, pytest.warns(UserWarning, match="Duplicate name"):
        z.writestr("t.npy", (run_dir / "summary.json").read_bytes())
    export_refused(capsys, run_dir, tmp_path, "trajectory.npz", "member 't.npy' appears twice")


# ---------------------------------------------------------------------- arrays against the structure

def damaged_arrays(run_dir: Path, **changes) -> None:
    arrays = npz_members(run_dir / "trajectory.npz")
    arrays.update(changes)
    write_npz(run_dir / "trajectory.npz", {k: v for k, v in arrays.items() if v is not None})


def good(run_dir: Path, name: str) -> np.ndarray:
    return npz_members(run_dir / "trajectory.npz")[name]


def test_zero_samples_are_refused(capsys, run_dir, tmp_path):
    arrays = npz_members(run_dir / "trajectory.npz")
    write_npz(run_dir / "trajectory.npz", {k: v[:0] for k, v in arrays.items()})
    export_refused(capsys, run_dir, tmp_path, "trajectory.npz: holds no samples")


@pytest.mark.parametrize("name, cut, fragments", [
    ("N", lambda a: a[:-1], ["N: shape (100, 3, 4) does not fit 101 samples", "(4 nodes, 4 strings)",
                             "expected (101, 3, 4)"]),
    ("Nd", lambda a: a[:, :, :3], ["Nd: shape (101, 3, 3)", "expected (101, 3, 4)"]),
    ("gamma", lambda a: a[:, :3], ["gamma: shape (101, 3)", "expected (101, 4)"]),
    ("tension", lambda a: a[:-2], ["tension: shape (99, 4)"]),
    ("energy", lambda a: a[:, None], ["energy: shape (101, 1)", "expected (101,)"]),
    ("t", lambda a: a[:, None], ["t: expected one time per sample, got shape (101, 1)"]),
    ("kinetic", lambda a: a.astype(np.int64), ["kinetic: expected floating-point numbers, got int64"]),
    ("energy", lambda a: a.astype(np.complex128), ["energy.npy: holds complex128 data; only real numbers"]),
])
def test_arrays_that_do_not_fit_the_structure_are_refused(capsys, run_dir, tmp_path, name, cut, fragments):
    damaged_arrays(run_dir, **{name: cut(good(run_dir, name))})
    export_refused(capsys, run_dir, tmp_path, "trajectory.npz", *fragments)


def test_missing_and_unexpected_arrays_are_refused(capsys, run_dir, tmp_path):
    damaged_arrays(run_dir, momentum=None)
    export_refused(capsys, run_dir, tmp_path, "trajectory.npz: missing arrays momentum")
    damaged_arrays(run_dir, momentum=np.zeros((T, 3)), shellcode=np.zeros(3))
    export_refused(capsys, run_dir, tmp_path, "unexpected array 'shellcode'")
    damaged_arrays(run_dir, shellcode=None, residual=np.zeros(T))
    export_refused(capsys, run_dir, tmp_path, "closed-loop arrays incomplete", "no solve_ms")


@pytest.mark.parametrize("name, sample, value, fragments", [
    ("N", 5, np.nan, ["N[5] holds NaN (t = 0.005 s); a run's data must be finite numbers"]),
    ("Nd", 100, np.inf, ["Nd[100] holds infinite values (t = 0.1 s)"]),
    ("gamma", 0, -np.inf, ["gamma[0] holds infinite values"]),
    ("t", 7, np.nan, ["t[7] holds NaN;"]),
])
def test_nan_or_inf_node_data_is_refused_naming_array_and_sample(capsys, run_dir, tmp_path, name, sample, value,
                                                                  fragments):
    """Also when the folder is sealed over the bad data (Trajectory.save of a doctored trajectory)."""
    traj = Trajectory.load(run_dir)
    a = getattr(traj, name).copy()
    a.reshape(len(a), -1)[sample, -1] = value
    dataclasses.replace(traj, **{name: a}).save(run_dir)
    export_refused(capsys, run_dir, tmp_path, "trajectory.npz", *fragments)


def test_times_that_do_not_increase_are_refused(capsys, run_dir, tmp_path):
    traj = Trajectory.load(run_dir)
    t = traj.t.copy()
    t[40] = t[39]
    dataclasses.replace(traj, t=t).save(run_dir)
    export_refused(capsys, run_dir, tmp_path, "t[40] = 0.039", "does not come after t[39]")


# ---------------------------------------------------------------------- summary.json

@pytest.mark.parametrize("edit, fragments", [
    (lambda s: s.update(status=5), ["status: expected text, got 5"]),
    (lambda s: s.update(status="fine"), ["status: expected 'ok' or 'diverged: ...'"]),
    (lambda s: s.update(integrator="euler"), ["integrator: expected one of rk4, dop853"]),
    (lambda s: s.update(dt_s="x"), ["dt_s: expected a finite number, got \"x\""]),
    (lambda s: s.update(dt_s=-1e-3), ["dt_s: expected a number >= 0"]),
    (lambda s: s.update(duration_s=float("inf")), ["duration_s: expected a finite number, got Infinity"]),
    (lambda s: s.update(wall_time_s=10**400), ["wall_time_s: expected a finite number"]),
    (lambda s: s.update(steps=1e400), ["steps: expected a whole number >= 0"]),
    (lambda s: s.update(steps=2.5), ["steps: expected a whole number >= 0"]),
    (lambda s: s.update(evaluations=True), ["evaluations: expected a whole number >= 0, got true"]),
    (lambda s: s.update(samples="101"), ["samples: expected a whole number"]),
    (lambda s: s.update(warnings="careful"), ["warnings: expected a list of texts"]),
    (lambda s: s.update(warnings=[1, 2]), ["warnings: expected a list of texts"]),
    (lambda s: s.update(energy_drift_J=[]), ["energy_drift_J: expected a finite number"]),
    (lambda s: s.update(structure=3), ["structure: expected an object"]),
    (lambda s: s.update(gravity_m_s2=[0, 0]), ["gravity_m_s2: expected null or 3 finite numbers"]),
    (lambda s: s.update(gravity_m_s2=[0, 0, "down"]), ["gravity_m_s2: expected null or 3 finite numbers"]),
    (lambda s: s.update(gravity_m_s2=[0, 0, 1e999]), ["gravity_m_s2: expected null or 3 finite numbers"]),
    (lambda s: s.update(arrays_sha256="abc"), ["arrays_sha256: expected a SHA-256"]),
    (lambda s: s.pop("steps"), ["steps: missing"]),
    (lambda s: s.update(samples=100), ["does not match"]),
])
def test_summary_fields_of_the_wrong_type_are_refused(capsys, run_dir, tmp_path, edit, fragments):
    s = json.loads((run_dir / "summary.json").read_text())
    edit(s)
    (run_dir / "summary.json").write_text(json.dumps(s))
    export_refused(capsys, run_dir, tmp_path, "summary.json", *fragments)


@pytest.mark.parametrize("text, fragments", [
    ("[1, 2]", ["expected a JSON object, got list"]),
    ("", ["invalid JSON"]),
    ("{" * 5000, ["nested 5000 deep"]),
    ('{"status": "ok", "status": "ok"}', ["key 'status' appears twice"]),
])
def test_a_summary_that_is_not_an_object_is_refused(capsys, run_dir, tmp_path, text, fragments):
    (run_dir / "summary.json").write_text(text)
    export_refused(capsys, run_dir, tmp_path, "summary.json", *fragments)


def test_a_closed_loop_run_round_trips_through_the_cli(capsys, tmp_path):
    """The CLI rewrites summary.json with the control block after saving: the seal survives it."""
    d = tmp_path / "loop"
    code, _, err = run(capsys, "simulate", ASSETS / "tbar_control.json", "--out", d, "--duration", "0.05", "--quiet")
    assert code == 0, err
    summary = json.loads((d / "summary.json").read_text())
    assert "control" in summary and len(summary["arrays_sha256"]) == 64
    back = Trajectory.load(d)
    assert back.extra["control_status"].dtype == np.int8 and len(back.extra["reference"]) == len(back.t)
    code, _, err = run(capsys, "export", d, "--json", "--out", tmp_path / "t.json")
    assert code == 0, err
    back.extra["control_status"][3] = 7
    back.save(d)
    code, _, err = run(capsys, "export", d, "--json", "--out", tmp_path / "u.json")
    assert_user_error(code, err, "control_status: expected codes 0, 1 or 2")
