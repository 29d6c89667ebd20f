"""``tensegrity analyse``: modes, stability, member forces and minimal-mass sizing from the command line."""

from __future__ import annotations

import csv
import json
import math
import re
from pathlib import Path

import numpy as np
import pytest

from structures.materials import MATERIALS
from tests.helpers import assert_user_error, run

ASSETS = Path(__file__).resolve().parents[1] / "assets"


def test_the_tbar_is_stable_with_six_rigid_body_modes_and_its_frequencies_listed(capsys):
    code, out, err = run(capsys, "analyse", ASSETS / "tbar.json", "--modes", "3")
    assert code == 0, err
    assert re.search(r"^stability: stable: lowest frequency [\d.]+ Hz$", out, re.M), out
    assert "6 zero (6 rigid-body, 0 mechanism)" in out  # a free body in 3D
    listed = re.findall(r"^  mode (\d+): ([\d.]+) Hz, largest at (n\d)", out, re.M)
    assert [int(k) for k, _, _ in listed] == [7, 8, 9]  # the three lowest non-zero ones, after the six
    f = [float(x) for _, x, _ in listed]
    assert f == sorted(f) and f[0] > 0


def test_json_sizes_each_bar_by_the_euler_formula_at_the_safety_factor(capsys):
    """The bars of the unloaded T-bar carry its prestress alone; each is sized as the lightest solid rod that
    does not buckle at twice its force: r = (4 SF P L^2 / (pi^3 E))^(1/4) (Euler, pinned ends)."""
    code, out, err = run(capsys, "analyse", ASSETS / "tbar.json", "--json", "--safety-factor", "2")
    assert code == 0, err
    r = json.loads(out)  # strict JSON (no NaN)
    assert r["stability"]["verdict"] == "stable" and r["modes"]["zero_modes"] == 6
    from structures.formats import load_structure

    s = load_structure(ASSETS / "tbar.json")
    E = MATERIALS["aluminium_6061_t6"].youngs_modulus
    P = np.asarray(r["forces"]["bar_force_N"])
    assert np.all(P > 0)  # the T-bar's bars are in compression under prestress
    want = (4 * 2.0 * P * s.bar_lengths ** 2 / (math.pi ** 3 * E)) ** 0.25
    assert np.allclose(r["sizing"]["bar_radius_m"], want, rtol=1e-9)
    assert r["sizing"]["bar_mode"] == ["buckling"] * s.beta
    T = np.asarray(r["forces"]["string_tension_N"])  # strings sized to break at twice their tension
    sigma = MATERIALS["dyneema_sk75"].breaking_strength
    assert np.allclose(r["sizing"]["string_area_m2"], 2.0 * T / sigma, rtol=1e-9)


def test_a_node_load_is_carried_by_the_strings_that_can_carry_it(capsys):
    """The Sec. 3.8 D-bar with its two anchored strings: unloaded, the anchored strings s3, s4 carry nothing;
    5 N pulling n3 down (-y) puts s3 in tension and changes the sizing; the loaded forces balance the load
    (the node equilibrium of Eq. 3.2, summed here by hand)."""
    code, out, err = run(capsys, "analyse", ASSETS / "dbar_control.json", "--json")
    assert code == 0, err
    free = json.loads(out)
    code, out, err = run(capsys, "analyse", ASSETS / "dbar_control.json", "--json", "--load", "n3=0,-5,0")
    assert code == 0, err
    loaded = json.loads(out)
    T0, T = (np.asarray(r["forces"]["string_tension_N"]) for r in (free, loaded))
    assert T0[2] == 0 and T[2] > 0.1  # an anchored string takes the load
    assert loaded["sizing"]["total_mass_kg"] != pytest.approx(free["sizing"]["total_mass_kg"])
    from structures.formats import load_scenario

    s = load_scenario(ASSETS / "dbar_control.json").structure
    P = np.asarray(loaded["forces"]["bar_force_N"])  # > 0 compression
    F = np.zeros((3, s.n))
    F[1, 2] = -5.0
    for j, (a, b) in enumerate(s.strings):  # a string pulls its ends together
        u = (s.N[:, b] - s.N[:, a]) / np.linalg.norm(s.N[:, b] - s.N[:, a])
        F[:, a] += T[j] * u
        F[:, b] -= T[j] * u
    for i, (a, b) in enumerate(s.bars):  # a compressed bar pushes them apart
        u = (s.N[:, b] - s.N[:, a]) / np.linalg.norm(s.N[:, b] - s.N[:, a])
        F[:, a] -= P[i] * u
        F[:, b] += P[i] * u
    assert np.abs(F[:, ~s.pinned_mask]).max() < 1e-6  # every free node in equilibrium


def test_a_mechanism_under_gravity_is_refused_in_one_line(capsys):
    code, out, err = run(capsys, "analyse", ASSETS / "double_pendulum.json")  # its own gravity: no strings
    assert_user_error(code, err, "load: no set of string tensions balances this load")


@pytest.mark.parametrize("argv, fragments", [
    (["--load", "n9=1,2,3"], ["--load n9=1,2,3", "n1 .. n4"]),
    (["--load", "n2"], ["--load n2: expected LABEL=FX,FY,FZ"]),
    (["--load", "n2=1,x,3"], ["three finite numbers"]),
    (["--gravity", "1,2"], ["--gravity 1,2: expected three finite numbers"]),
    (["--gravity", "0,0,nan"], ["--gravity 0,0,nan"]),
    (["--bar-material", "unobtainium"], ["unknown material 'unobtainium'", "aluminium_6061_t6"]),
    (["--bar-material", "dyneema_sk75"], ["no compressive strength"]),
    (["--safety-factor", "0"], ["safety_factor: must be a positive finite number"]),
    (["--modes", "0"], ["--modes 0: must be at least 1"]),
])
def test_bad_options_are_one_clear_line(capsys, argv, fragments):
    code, out, err = run(capsys, "analyse", ASSETS / "tbar.json", *argv)
    assert_user_error(code, err, *fragments)


# ------------------------------------------------------------------------------------------ --materials, --csv
def boom_file(tmp_path) -> Path:
    """The statically determinate boom of tests/test_reports_analysis.py (bar n1-n2 of radius 5 mm, string
    n2-n3 of stiffness 5000 N/m, n1 and n3 pinned), written as a structure file."""
    from structures.formats import save_structure
    from structures.model import Structure

    s = Structure.from_points([[0, 0], [1, 0], [0, 1]], [(0, 1)], [(1, 2)], pinned=[0, 2], bar_radius=0.005,
                              stiffness=5000.0)
    path = tmp_path / "boom.json"
    save_structure(s, path)
    return path


def materials_file(tmp_path) -> Path:
    path = tmp_path / "mats.json"
    path.write_text(json.dumps({"materials": [
        {"name": "soft_steel", "density": 7800, "youngs_modulus": 100e9, "yield_strength": 300e6,
         "breaking_strength": 400e6},
        {"name": "cord", "density": 1100, "youngs_modulus": 5e9, "yield_strength": None, "breaking_strength": 800e6},
    ]}))
    return path


def test_user_materials_and_csv_end_to_end(capsys, tmp_path):
    """n2 pulled down by 100 N: the bar carries 100 N, the string sqrt2 x 100 N. With the user steel
    (E 100 GPa) the bar's Euler load is pi^2 E pi r^4 / 4 = 484.5 N; the user cord (E 5 GPa, sigma_u 800 MPa)
    has A = k rho / E = 5000 sqrt2 / 5e9 m^2 and breaks at sigma_u A = 1131.4 N."""
    out_csv = tmp_path / "boom.csv"
    code, out, err = run(capsys, "analyse", boom_file(tmp_path), "--materials", materials_file(tmp_path),
                         "--bar-material", "soft_steel", "--string-material", "cord", "--load", "n2=0,-100,0",
                         "--csv", out_csv)
    assert code == 0, err
    p_cr = math.pi ** 2 * 100e9 * math.pi * 0.005 ** 4 / 4
    t_break = 800e6 * 5000 * math.sqrt(2) / 5e9
    assert p_cr == pytest.approx(484.5, rel=1e-3) and t_break == pytest.approx(1131.4, rel=1e-4)
    assert re.search(r"^as built \(bars soft_steel rods .* strings cord of area k rho / E", out, re.M), out
    assert f"safety factor {p_cr / 100:.3g}, governed by b1 (buckling)" in out
    assert f"    b1: 100 N compression, capacity {p_cr:.4g} N (buckling), utilisation {100 / p_cr:.3g}" in out
    assert f"    s1: 141.4 N tension, capacity {t_break:.4g} N (breaking)" in out
    assert out.rstrip().endswith(f"wrote {out_csv} (2 rows)")
    rows = list(csv.DictReader(out_csv.open()))
    assert [r["member"] for r in rows] == ["b1", "s1"] and rows[0]["nodes"] == "n1-n2"
    assert float(rows[0]["capacity_N"]) == pytest.approx(p_cr, rel=1e-12)
    assert float(rows[1]["utilisation"]) == pytest.approx(100 * math.sqrt(2) / t_break, rel=1e-9)
    code, out, err = run(capsys, "analyse", boom_file(tmp_path), "--materials", materials_file(tmp_path),
                         "--bar-material", "soft_steel", "--load", "n2=0,-100,0", "--json")
    assert code == 0, err
    r = json.loads(out)  # --json stays parsable JSON
    assert r["sizing"]["bar_material"] == "soft_steel"
    assert r["strength"]["bars"][0]["capacity_N"] == pytest.approx(p_cr, rel=1e-12)


def test_the_shipped_tbar_is_sized_and_says_why_it_is_not_checked_as_built(capsys):
    code, out, err = run(capsys, "analyse", ASSETS / "tbar.json")
    assert code == 0, err
    assert "not checked as built: bars[0].radius: 0 m" in out


@pytest.mark.parametrize("argv, fragments", [
    (["--bar-material", "soft_steel"], ["unknown material 'soft_steel'"]),  # no --materials: not known
    (["--materials", "/dev/zero"], ["/dev/zero: not a regular file"]),
    (["--materials", "MISSING.json"], ["MISSING.json: file not found"]),
    (["--csv", "NOFOLDER/out.csv"], ["--csv", "NOFOLDER/out.csv", "does not exist"]),
    (["--csv", "."], ["--csv .: is a folder"]),
])
def test_bad_materials_and_csv_options_are_one_line_and_write_nothing(capsys, tmp_path, monkeypatch, argv,
                                                                       fragments):
    monkeypatch.chdir(tmp_path)
    code, out, err = run(capsys, "analyse", ASSETS / "tbar.json", *argv)
    assert_user_error(code, err, *fragments)
    assert list(tmp_path.iterdir()) == []


def test_a_clashing_user_material_is_refused(capsys, tmp_path):
    path = tmp_path / "clash.json"
    path.write_text(json.dumps({"materials": [{"name": "steel_s235", "density": 7850, "youngs_modulus": 200e9,
                                               "yield_strength": 300e6, "breaking_strength": 400e6}]}))
    code, out, err = run(capsys, "analyse", ASSETS / "tbar.json", "--materials", path)
    assert_user_error(code, err, f"{path}: materials[0].name: 'steel_s235' is a built-in material")


# ------------------------------------------------------------------------------------------ export --analysis
def test_export_analysis_writes_the_analyse_json_report_and_its_csv(capsys, tmp_path):
    src = boom_file(tmp_path)
    code, out, err = run(capsys, "export", src, "--analysis", "--out", tmp_path / "ex")
    assert code == 0, err
    assert out.splitlines() == [f"wrote {tmp_path / 'ex' / 'analysis.json'}",
                                f"wrote {tmp_path / 'ex' / 'analysis.csv'} (2 rows)"]
    code, printed, err = run(capsys, "analyse", src, "--json")
    assert code == 0, err
    assert json.loads((tmp_path / "ex" / "analysis.json").read_text()) == json.loads(printed)
    rows = list(csv.DictReader((tmp_path / "ex" / "analysis.csv").open()))
    assert [r["member"] for r in rows] == ["b1", "s1"] and rows[0]["mode"] == "unloaded"  # no load: nothing carried


def test_export_analysis_of_a_run_uses_the_gravity_it_ran_with(capsys, tmp_path):
    run_dir = tmp_path / "run"
    assert run(capsys, "simulate", ASSETS / "tbar_free.json", "--out", run_dir, "--duration", "0.01",
               "--quiet")[0] == 0
    code, out, err = run(capsys, "export", run_dir, "--analysis")
    assert code == 0, err
    report = json.loads((run_dir / "analysis.json").read_text())
    from structures.simulate import Trajectory

    g = Trajectory.load(run_dir).gravity
    want = "no load (prestress only)" if g is None else f"gravity {np.round(np.asarray(g), 4).tolist()} m/s^2"
    assert report["load"] == want
    assert (run_dir / "analysis.csv").read_text().startswith("member,kind,nodes,length_m,force_N")


def test_export_analysis_refuses_an_unwritable_target_before_writing_either_file(capsys, tmp_path):
    out_dir = tmp_path / "ex"
    (out_dir / "analysis.csv").mkdir(parents=True)  # the second target cannot be written
    code, out, err = run(capsys, "export", boom_file(tmp_path), "--analysis", "--out", out_dir)
    assert_user_error(code, err, "analysis.csv: is a folder, expected a file name")
    assert sorted(p.name for p in out_dir.iterdir()) == ["analysis.csv"]  # no analysis.json either
    code, out, err = run(capsys, "export", boom_file(tmp_path), "--analysis", "--out", tmp_path / "no" / "ex")
    assert_user_error(code, err, "cannot create the folder")
    code, out, err = run(capsys, "export", boom_file(tmp_path), "--analysis", "--out", tmp_path / "one.json")
    assert_user_error(code, err, "--analysis writes two files; give a folder")


def test_export_analysis_refused_by_the_analysis_writes_nothing(capsys, tmp_path):
    """A scenario whose gravity no string can carry (the double pendulum): the analysis fails in the
    planning, before the mesh asked beside it is written."""
    out_dir = tmp_path / "ex"
    code, out, err = run(capsys, "export", ASSETS / "double_pendulum.json", "--analysis", "--mesh", "obj",
                         "--out", out_dir)
    assert_user_error(code, err, "load: no set of string tensions balances this load")
    assert not out_dir.exists() or list(out_dir.iterdir()) == []


def test_export_analysis_takes_the_bar_radius_for_bars_that_give_none(capsys, tmp_path):
    """The shipped designs have bar radius 0: export --analysis --bar-radius checks them as built, the same
    report as analyse --bar-radius; without --analysis the option is refused (it would do nothing)."""
    src = "assets/t2d1_deploy.json"
    code, out, err = run(capsys, "export", src, "--analysis", "--bar-radius", "0.01", "--out", tmp_path / "ex")
    assert code == 0, err
    code, printed, err = run(capsys, "analyse", src, "--json", "--bar-radius", "0.01")
    assert code == 0, err
    exported = json.loads((tmp_path / "ex" / "analysis.json").read_text())
    assert exported == json.loads(printed) and exported["strength"] is not None
    code, out, err = run(capsys, "export", src, "--json", "--bar-radius", "0.01", "--out", tmp_path / "ex2")
    assert code == 2 and "--bar-radius: only with --analysis" in err
    assert not (tmp_path / "ex2").exists()
