"""``tensegrity analyse``: modes, stability, member forces and minimal-mass sizing from the command line."""

from __future__ import annotations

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
