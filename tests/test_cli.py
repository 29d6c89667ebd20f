"""The ``tensegrity`` command line, run in-process through ``studio.cli.main`` (and once as a subprocess)."""

from __future__ import annotations

import json
import math
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from structures.formats import load_structure
from tests.helpers import assert_user_error, run

ROOT = Path(__file__).resolve().parents[1]
ASSETS = ROOT / "assets"
PRESET_NAMES = ["tbar", "dbar", "double-pendulum", "tkd1", "t2d1-arm", "triplex"]


def field(out: str, name: str) -> str:
    """The value printed after ``name:`` in ``tensegrity info`` output."""
    m = re.search(rf"^{re.escape(name)}:\s+(.*)$", out, re.M)
    assert m, (name, out)
    return m.group(1)


# ====================================================================== preset

def test_preset_listing_names_every_preset_and_its_params(capsys):
    presets = pytest.importorskip("structures.presets")
    code, out, err = run(capsys, "preset")
    assert code == 0 and err == ""
    for entry in presets.describe():
        assert re.search(rf"^{re.escape(entry['name'])}$", out, re.M), entry["name"]
        for p in entry["params"]:
            assert f"{p['name']}=" in out
    assert set(PRESET_NAMES) <= {e["name"] for e in presets.describe()}
    assert "stiffness=100 N/m" in out


def test_preset_written_to_a_file(capsys, tmp_path):
    presets = pytest.importorskip("structures.presets")
    path = tmp_path / "t.json"
    code, out, err = run(capsys, "preset", "tbar", "-o", path)
    assert code == 0 and err == ""
    assert out.strip() == f"wrote {path}: T-bar (Sec. 2.8): 4 nodes, 2 bars, 4 strings, 0 pinned, class 1"
    s, ref = load_structure(path), presets.build("tbar", None)
    assert np.array_equal(s.N, ref.N) and np.array_equal(s.rest_length, ref.rest_length)
    assert os.listdir(tmp_path) == ["t.json"]


def test_preset_with_set(capsys, tmp_path):
    pytest.importorskip("structures.presets")
    path = tmp_path / "d.json"
    code, _, err = run(capsys, "preset", "dbar", "--set", "pinned=0", "--set", "stiffness=250", "-o", path)
    assert code == 0, err
    s = load_structure(path)
    assert s.pinned == (0,) and s.stiffness.tolist() == [250.0, 250.0]


def test_preset_printed_without_output_file(capsys):
    pytest.importorskip("structures.presets")
    code, out, _ = run(capsys, "preset", "double-pendulum")
    assert code == 0
    d = json.loads(out)
    assert d["format"] == "tensegrity-structure/1" and len(d["nodes"]) == 3 and d["pinned"] == [0]


def test_unknown_preset(capsys, tmp_path):
    pytest.importorskip("structures.presets")
    code, out, err = run(capsys, "preset", "nope", "-o", tmp_path / "x.json")
    assert_user_error(code, err, "preset: unknown preset 'nope' (known: tbar, dbar, double-pendulum, tkd1, t2d1-arm")
    assert out == "" and not (tmp_path / "x.json").exists()


@pytest.mark.parametrize("setting, fragments", [
    ("k", ["--set 'k': expected KEY=VALUE"]),
    ("=3", ["--set '=3': expected KEY=VALUE"]),
    ("bogus=1", ["bogus"]),
    ("dim=7", ["dim", "7"]),
])
def test_bad_set(capsys, tmp_path, setting, fragments):
    pytest.importorskip("structures.presets")
    code, _, err = run(capsys, "preset", "tbar", "--set", setting, "-o", tmp_path / "x.json")
    assert_user_error(code, err, *fragments)
    assert not (tmp_path / "x.json").exists()


def test_set_given_twice(capsys):
    code, _, err = run(capsys, "preset", "tbar", "--set", "dim=2", "--set", "dim=3")
    assert_user_error(code, err, "--set dim: given twice ('2' and '3')")


def test_set_without_a_name(capsys):
    code, _, err = run(capsys, "preset", "--set", "k=3")
    assert_user_error(code, err, "--set and -o need a preset NAME")


# ====================================================================== info

def test_info_on_a_preset(capsys, tmp_path):
    pytest.importorskip("structures.presets")
    path = tmp_path / "d.json"
    assert run(capsys, "preset", "dbar", "-o", path)[0] == 0
    code, out, err = run(capsys, "info", path)
    assert code == 0 and err == ""
    assert field(out, "file") == f"{path} (structure)"
    assert field(out, "name") == "D-bar (Sec. 2.9)"
    assert field(out, "nodes") == "4 (planar, z = 0)"
    assert field(out, "bars") == "4"
    assert field(out, "strings") == "2"
    assert field(out, "pinned") == "0"
    assert field(out, "class") == "2"
    assert field(out, "dof") == "12 (3 x 4 free nodes)"
    assert field(out, "mechanism dof") == "8"
    assert field(out, "total mass") == "4 kg"
    assert field(out, "joints") == "4 class-2"


def test_info_on_the_tbar_asset(capsys):
    pytest.importorskip("structures.statics")
    code, out, _ = run(capsys, "info", ASSETS / "tbar.json")
    assert code == 0
    assert (field(out, "bars"), field(out, "strings"), field(out, "class")) == ("2", "4", "1")
    assert field(out, "mechanism dof") == "10" and field(out, "joints") == "4 class-1"
    m = re.fullmatch(r"in static equilibrium \(residual (\S+) N\)", field(out, "equilibrium"))
    assert m and float(m.group(1)) < 1e-9


def unbalanced_force(N: np.ndarray, bars, strings, stiffness: float, rest: float) -> float:
    """Largest free-node force component, N, in N (3, n) with the bars' axial forces chosen by least squares:
    the strings pull with k (||s|| - rho)_+ along themselves (App. A at rest), written here member by member."""
    n = N.shape[1]
    F = np.zeros((3, n))
    for a, b in strings:
        s = N[:, b] - N[:, a]
        L = np.linalg.norm(s)
        f = stiffness * max(L - rest, 0.0) * s / L
        F[:, a] += f  # a string pulls its end nodes towards each other
        F[:, b] -= f
    A = np.zeros((3 * n, len(bars)))  # a bar pushes (or pulls) its end nodes along itself, any magnitude
    for i, (a, b) in enumerate(bars):
        u = N[:, b] - N[:, a]
        A[3 * a:3 * a + 3, i] -= u
        A[3 * b:3 * b + 3, i] += u
    f = F.T.reshape(-1)
    lam = np.linalg.lstsq(A, -f, rcond=None)[0]
    return float(np.abs(f + A @ lam).max())


def test_info_on_a_scenario_reports_the_initial_imbalance(capsys):
    # the T-bar of Sec. 2.8 (k = 100 N/m, rho = sqrt(2)/2 m) with its vertical bar moved left by 0.5 m
    N0 = np.array([[-1.0, -0.5, 1.0, -0.5], [0.0, -1.0, 0.0, 1.0], [0.0, 0.0, 0.0, 0.0]])
    residual = unbalanced_force(N0, [(0, 2), (1, 3)], [(0, 1), (1, 2), (2, 3), (3, 0)], 100.0, math.sqrt(2) / 2)
    # ... and at the reference square every string pulls equally: balanced by the bars
    square = np.array([[-1.0, 0.0, 1.0, 0.0], [0.0, -1.0, 0.0, 1.0], [0.0, 0.0, 0.0, 0.0]])
    assert unbalanced_force(square, [(0, 2), (1, 3)], [(0, 1), (1, 2), (2, 3), (3, 0)], 100.0, 0.7) < 1e-12
    code, out, _ = run(capsys, "info", ASSETS / "tbar_free.json")
    assert code == 0
    assert field(out, "file") == f"{ASSETS / 'tbar_free.json'} (scenario)"
    assert field(out, "structure from") == "tbar.json"
    assert field(out, "run") == "5 s, dt 0.001 s, rk4, output every 0.001 s"
    assert field(out, "equilibrium") == f"NOT in equilibrium (residual {residual:.2g} N) at the initial nodes"
    assert residual > 10


def test_info_json(capsys):
    pytest.importorskip("structures.presets")
    code, out, _ = run(capsys, "info", ASSETS / "double_pendulum.json", "--json")
    assert code == 0
    r = json.loads(out)
    assert r["kind"] == "scenario"
    assert (r["nodes"], r["bars"], r["strings"], r["pinned"], r["class"]) == (3, 2, 0, 1, 2)
    assert (r["dof"], r["mechanism_dof"], r["total_mass_kg"]) == (6, 4, 2.0)
    assert r["joints"] == {"class-1": 2, "class-2": 1}
    assert r["scenario"]["gravity"] == [0.0, -9.81, 0.0] and r["scenario"]["structure"] == "preset double-pendulum"
    if r["equilibrium"] is not None:  # hanging at 45 degrees under gravity: not in equilibrium
        assert r["equilibrium"]["in_equilibrium"] is False and r["equilibrium"]["loads"] == ["gravity"]
        assert r["equilibrium"]["residual_N"] > 1


def test_info_missing_file(capsys, tmp_path):
    code, out, err = run(capsys, "info", tmp_path / "nope.json")
    assert_user_error(code, err, f"{tmp_path / 'nope.json'}: file not found")
    assert out == ""


def test_info_bad_file(capsys, tmp_path):
    path = tmp_path / "bad.json"
    path.write_text('{"format": "tensegrity-structure/1",\n "nodes": [[0, 0], [1, 0]],\n "bars": [{"nodes": [0, 1], '
                    '"mass": "heavy"}]}')
    code, _, err = run(capsys, "info", path)
    assert_user_error(code, err, f"{path}: bars[0].mass: expected a number, got 'heavy'")
    path.write_text('{"format": \n')
    code, _, err = run(capsys, "info", path)
    assert_user_error(code, err, f"{path}: invalid JSON at line 2, column 1")


def test_no_command_and_unknown_command(capsys):
    code, _, err = run(capsys)
    assert code == 2 and "COMMAND" in err
    code, _, err = run(capsys, "frobnicate")
    assert_user_error(code, err, "invalid choice: 'frobnicate'")


def test_help_exits_zero(capsys):
    code, out, _ = run(capsys, "--help")
    assert code == 0 and "preset" in out and "simulate" in out


def test_subprocess_bad_file_exits_2_without_traceback(tmp_path):
    path = tmp_path / "bad.json"
    path.write_text('{"format": "tensegrity-structure/9"}')
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    proc = subprocess.run([sys.executable, "-m", "studio", "info", str(path)], capture_output=True, text=True,
                          cwd=tmp_path, env=env, timeout=120)
    assert proc.returncode == 2
    assert proc.stdout == ""
    assert "Traceback" not in proc.stderr
    assert proc.stderr.strip() == (f"tensegrity: error: {path}: unknown format 'tensegrity-structure/9' "
                                   "(expected tensegrity-structure/1 or tensegrity-scenario/1)")


# ====================================================================== simulate

def test_simulate_tbar_free_response(capsys, tmp_path):
    pytest.importorskip("structures.simulate")
    out_dir = tmp_path / "out"
    code, out, err = run(capsys, "simulate", ASSETS / "tbar_free.json", "--out", out_dir, "--duration", "0.1",
                         "--quiet")
    assert code == 0, err
    assert "Traceback" not in err and "%|" not in err  # --quiet: no progress bar
    assert out.splitlines()[0] == "T-bar free response: ok"
    assert f"wrote {out_dir / 'trajectory.npz'}, {out_dir / 'summary.json'}" in out
    with np.load(out_dir / "trajectory.npz") as z:
        T = len(z["t"])
        assert T == 101  # t = 0, 0.001, ..., 0.1
        assert z["t"][0] == 0.0 and abs(z["t"][-1] - 0.1) < 1e-12
        assert z["N"].shape == (T, 3, 4) and z["Nd"].shape == (T, 3, 4)
        assert z["gamma"].shape == (T, 4) and z["tension"].shape == (T, 4)
        assert np.array_equal(z["N"][0], [[-1, -0.5, 1, -0.5], [0, -1, 0, 1], [0, 0, 0, 0]])
        # Sec. 2.8: t_left = 100 (sqrt(1.25) - sqrt(2)/2) in strings 1 and 4 at t = 0
        assert z["tension"][0, 0] == pytest.approx(100 * (np.sqrt(1.25) - np.sqrt(2) / 2), rel=1e-12)
    summary = json.loads((out_dir / "summary.json").read_text())
    assert summary["status"] == "ok"
    counts = summary.get("structure", summary)
    assert (counts["nodes"], counts["bars"], counts["strings"]) == (4, 2, 4)
    assert sorted(os.listdir(out_dir)) == ["structure.json", "summary.json", "trajectory.npz"]


def test_simulate_progress_bar_and_overwrite(capsys, tmp_path):
    pytest.importorskip("structures.simulate")
    out_dir = tmp_path / "out"
    out_dir.mkdir()
    (out_dir / "summary.json").write_text("stale")
    code, _, err = run(capsys, "simulate", ASSETS / "dbar_free.json", "--out", out_dir, "--duration", "0.02",
                       "--integrator", "dop853")
    assert code == 0, err
    assert "100%" in err and "t = 0.020/0.020 s" in err
    summary = json.loads((out_dir / "summary.json").read_text())
    assert summary["status"] == "ok" and summary["integrator"] == "dop853"
    assert sorted(os.listdir(out_dir)) == ["structure.json", "summary.json", "trajectory.npz"]


def test_simulate_divergence_exits_1(capsys, tmp_path):
    pytest.importorskip("structures.simulate")
    d = json.loads((ASSETS / "tbar.json").read_text())
    for s in d["strings"]:
        s["stiffness"] = 1e12  # RK4 at dt = 0.01 s is far outside its stability region
    (tmp_path / "stiff.json").write_text(json.dumps(d))
    run_file = tmp_path / "run.json"
    run_file.write_text(json.dumps({"format": "tensegrity-scenario/1", "structure": "stiff.json", "duration": 1.0,
                                    "dt": 0.01, "initial_nodes": [[-1, 0], [-0.5, -1], [1, 0], [-0.5, 1]]}))
    code, out, err = run(capsys, "simulate", run_file, "--out", tmp_path / "out", "--quiet")
    assert code == 1
    assert "Traceback" not in err
    assert "tensegrity: the simulation diverged" in err
    assert json.loads((tmp_path / "out" / "summary.json").read_text())["status"].startswith("diverged")


def test_simulate_user_errors(capsys, tmp_path):
    code, _, err = run(capsys, "simulate", ASSETS / "tbar.json", "--out", tmp_path / "o", "--quiet")
    assert_user_error(code, err, "this is a structure file (tensegrity-structure/1), expected a scenario")
    code, _, err = run(capsys, "simulate", ASSETS / "tbar_free.json", "--out", tmp_path / "o", "--duration", "0.1",
                       "--dt", "0.5")
    assert_user_error(code, err, "--dt: the step (0.5 s) exceeds the duration (0.1 s)")
    code, _, err = run(capsys, "simulate", ASSETS / "tbar_free.json", "--out", tmp_path / "o", "--dt", "-1")
    assert_user_error(code, err, "argument --dt: must be a positive number of seconds, got '-1'")
    code, _, err = run(capsys, "simulate", ASSETS / "tbar_free.json", "--out", tmp_path / "o", "--integrator", "euler")
    assert_user_error(code, err, "argument --integrator: invalid choice: 'euler'")
    code, _, err = run(capsys, "simulate", ASSETS / "tbar_free.json")
    assert_user_error(code, err, "the following arguments are required: --out")
    blocker = tmp_path / "file"
    blocker.write_text("x")
    code, _, err = run(capsys, "simulate", ASSETS / "tbar_free.json", "--out", blocker, "--quiet")
    assert_user_error(code, err, f"--out {blocker}: exists and is not a folder")
    assert not (tmp_path / "o").exists()


# ====================================================================== closed loop

def test_simulate_closed_loop_reports_the_controller(capsys, tmp_path, monkeypatch):
    pytest.importorskip("structures.control")
    monkeypatch.setenv("TENSEGRITY_PYTHON_LOOP", "1")  # the Python path times assembly and program apart
    out_dir = tmp_path / "out"
    code, out, err = run(capsys, "simulate", ASSETS / "tbar_control.json", "--out", out_dir, "--duration", "0.5",
                         "--quiet")
    assert code == 0, err
    assert re.search(r"^  control: 0 steps flagged \(fallback\) of 51 controller calls; residual median \S+, "
                     r"max \S+ m/s\^2$", out, re.M), out
    assert re.search(r"^  controller time per step: solve median \S+ ms, assemble median \S+ ms$", out, re.M), out
    assert re.search(r"^  objective 1 \(position xy of n1, n2\): final error \S+ m$", out, re.M), out
    summary = json.loads((out_dir / "summary.json").read_text())
    c = summary["control"]
    assert summary["status"] == "ok" and summary["steps"] == 50
    assert (c["calls"], c["every_step"], c["steps_flagged"], c["steps_soft"]) == (51, True, 0, 0)
    assert c["residual_max"] < 1e-9 and c["solve_ms_median"] > 0 and c["assemble_ms_median"] > 0
    assert (c["mode"], c["cost"], c["feedforward"], c["actuation"]) == ("exact", "l2", True, "gamma")
    (o,) = c["objectives"]
    assert (o["kind"], o["nodes"], o["axes"]) == ("position", [0, 1], "xy")
    with np.load(out_dir / "trajectory.npz") as z:
        assert z["residual"].shape == (51,) and z["control_status"].shape == (51,)
        expected = np.abs(z["N"][-1][:2, :2] - 0.5).max()  # nodes 0 and 1 towards (0.5, 0.5)
    assert o["final_error_m"] == pytest.approx(expected, rel=1e-12)
    assert c["t_end_s"] == pytest.approx(0.5)


def test_closed_loop_reports_energy_against_string_work_not_a_drift(capsys, tmp_path):
    """The controller adds energy on purpose (the T2D1 deployment: E0 = 5 J, E(T) - E0 = 3.3 kJ, a
    "relative energy drift" of 653): the closed-loop summary gives the energy change and the work of the
    strings beyond their elastic law instead, and the two agree (energy is conserved: the balance is the
    integration error); a free response keeps its drift line."""
    pytest.importorskip("structures.control")
    code, out, err = run(capsys, "simulate", ASSETS / "t2d1_deploy.json", "--out", tmp_path / "arm", "--quiet")
    assert code == 0, err
    assert "energy drift" not in out, out
    m = re.search(r"^  energy change (\S+) J, work of the strings beyond their elastic law (\S+) J "
                  r"\(balance (\S+) J\)$", out, re.M)
    assert m, out
    change, work, balance = (float(x) for x in m.groups())
    summary = json.loads((tmp_path / "arm" / "summary.json").read_text())
    E = summary["control"]["energy"]
    assert "energy_drift_relative" not in summary and "energy_drift_J" not in summary  # no drift of a closed loop
    with np.load(tmp_path / "arm" / "trajectory.npz") as z:  # the stored energies themselves
        assert summary["energy_change_J"] == pytest.approx(float(z["energy"][-1] - z["energy"][0]), rel=1e-12)
    assert change == pytest.approx(summary["energy_change_J"], rel=2e-3)
    assert change == pytest.approx(E["energy_change_J"], rel=2e-3) and change > 1e3  # deploying stores energy
    assert work == pytest.approx(change, rel=2e-3)  # the strings' extra work is where it came from
    assert abs(balance) < 1e-3 * abs(change) and balance == pytest.approx(change - work, abs=0.01 * abs(change))
    code, out, err = run(capsys, "simulate", ASSETS / "tbar_free.json", "--out", tmp_path / "free",
                         "--duration", "0.5", "--quiet")
    assert code == 0, err
    assert re.search(r"relative energy drift \S+", out) and "work of the strings" not in out, out


def test_energy_balance_of_a_free_run_is_zero_work():
    """Without a controller the strings follow their law: no work beyond it, and the energy change is the
    integrator's drift alone."""
    from structures.formats import load_scenario
    from structures.reports import energy_balance
    from structures.simulate import simulate

    sc = load_scenario(ASSETS / "tbar_free.json").replace(duration=0.5)
    traj = simulate(sc.structure, **sc.simulate_kwargs())
    e = energy_balance(traj)
    assert abs(e["string_work_J"]) < 1e-9
    assert abs(e["energy_change_J"]) < 1e-6 * abs(float(traj.energy[0]))


def test_control_summary_of_a_velocity_objective():
    pytest.importorskip("structures.control")
    from structures.formats import scenario_from_dict
    from structures.reports import control_summary
    from structures.simulate import simulate

    sc = scenario_from_dict({"format": "tensegrity-scenario/1", "structure": {"preset": "tbar"}, "duration": 0.05,
                             "dt": 0.01, "output_dt": 0.02, "control": {"objectives": [
                                 {"kind": "velocity", "nodes": [1], "axes": "x", "target": [[0.1]]}]}})
    traj = simulate(sc.structure, **sc.simulate_kwargs())
    c = control_summary(traj, sc.control_spec)
    assert c["every_step"] is False and c["calls"] == len(traj.t)
    (o,) = c["objectives"]
    assert o["final_error_m_per_s"] == pytest.approx(abs(traj.Nd[-1][0, 1] - 0.1), rel=1e-12)
    json.dumps(c, allow_nan=False)


class _FakeDiagnostics:
    def __init__(self, feasible: bool):
        self.feasible = feasible

    def lines(self) -> list[str]:
        return ["objectives: 4 rows, 4 strings", "feasible" if self.feasible else "INFEASIBLE"]

    def as_dict(self) -> dict:
        return {"feasible": self.feasible, "rows": 4}


def _fake_diagnostics(monkeypatch, feasible: bool) -> list[dict]:
    import types

    calls: list[dict] = []

    def diagnose(structure, spec, **kwargs):
        calls.append({"structure": structure, "spec": spec, **kwargs})
        return _FakeDiagnostics(feasible)

    monkeypatch.setitem(sys.modules, "structures.diagnostics", types.SimpleNamespace(diagnose=diagnose))
    return calls


def test_check_prints_the_diagnosis_and_exits_by_feasibility(capsys, monkeypatch):
    calls = _fake_diagnostics(monkeypatch, feasible=True)
    code, out, err = run(capsys, "check", ASSETS / "dbar_control.json")
    assert code == 0, err
    assert out.splitlines()[:3] == ["objectives: 4 rows, 4 strings", "feasible",
                                    "clearance of the initial shape: least 1 m (s2-s3)"]
    (call,) = calls
    assert call["suggest"] is True and call["spec"].objectives[0].nodes == (2,)
    assert call["structure"].pinned == (0, 4, 5)
    assert call["initial_nodes"] is None and call["gravity"] is None and call["W"] is None

    calls = _fake_diagnostics(monkeypatch, feasible=False)
    code, out, err = run(capsys, "check", ASSETS / "dbar_control.json", "--json", "--no-suggest")
    assert code == 1, err
    report = json.loads(out)
    assert report.pop("clearance")["initial"]["min_clearance_pair"] == ["s2", "s3"]
    assert report == {"feasible": False, "rows": 4}
    assert calls[0]["suggest"] is False


def test_check_user_errors(capsys, monkeypatch, tmp_path):
    _fake_diagnostics(monkeypatch, feasible=True)
    code, _, err = run(capsys, "check", ASSETS / "tbar_free.json")
    assert_user_error(code, err, f"{ASSETS / 'tbar_free.json'}: control: the scenario has no control section "
                                 "(nothing to check)")
    bad = tmp_path / "arm.json"
    d = json.loads((ASSETS / "tbar_control.json").read_text())
    d["control"]["objectives"][0]["axes"] = "xx"
    bad.write_text(json.dumps(d))
    code, _, err = run(capsys, "check", bad)
    assert_user_error(code, err, f"{bad}: control.objectives[0].axes: expected distinct letters from 'xyz', got 'xx'")
    code, _, err = run(capsys, "check")
    assert_user_error(code, err, "the following arguments are required: SCENARIO.json")
    monkeypatch.setitem(sys.modules, "structures.diagnostics", None)  # not installed
    code, _, err = run(capsys, "check", ASSETS / "tbar_control.json")
    assert_user_error(code, err, "check: not available (structures.diagnostics is not installed)")


@pytest.mark.parametrize("name", ["tbar_control.json", "dbar_control.json"])
def test_check_with_the_real_diagnostics(capsys, name):
    pytest.importorskip("structures.diagnostics")
    code, out, err = run(capsys, "check", ASSETS / name)
    assert code in (0, 1), err
    assert out.strip() and "Traceback" not in err
    code, out, err = run(capsys, "check", ASSETS / name, "--json", "--no-suggest")
    assert code in (0, 1), err
    json.loads(out)
