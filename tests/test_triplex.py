"""The cylindrical triplex of Fig. 5.1: its twist form-found (structures.formfind) against the analytic law of the
regular prism, its preset (counts, class, pins, equilibrium) and its two shape-control scenarios in assets/."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from structures import formats, formfind, presets, statics
from structures.model import StructureError
from structures.simulate import simulate

ASSETS = Path(__file__).resolve().parents[1] / "assets"


# ------------------------------------------------------------------------------------ form-finding
@pytest.mark.parametrize("p", range(3, 9))
def test_the_twist_comes_out_at_the_analytic_law(p):
    """The rank loss of the equilibrium matrix is found at pi/2 + pi/p (150 deg for the triplex), to 1e-9 rad."""
    assert abs(formfind.form_find_twist(p) - (math.pi / 2 + math.pi / p)) < 1e-9


@pytest.mark.parametrize("height, r_bottom, r_top", [(0.23, 0.1, 0.1), (2.0, 1.0, 0.4), (0.5, 0.7, 1.3)])
def test_the_twist_does_not_depend_on_height_or_radii(height, r_bottom, r_top):
    twist = formfind.form_find_twist(3, height=height, r_bottom=r_bottom, r_top=r_top)
    assert abs(twist - math.radians(150.0)) < 1e-9


def test_off_the_law_there_is_no_self_stress():
    """sigma_min vanishes only at the law's twist: 10 deg away it is far from round-off."""
    at = formfind.smallest_singular_value(3, math.radians(150.0))
    off = formfind.smallest_singular_value(3, math.radians(140.0))
    assert at < 1e-12 and off > 1e-3


@pytest.mark.parametrize("p", [3, 4, 6])
def test_the_self_stress_pulls_the_strings_and_pushes_the_bars(p):
    """Strings in tension, bars in compression (statics' sign: lambda > 0), in the ratios of the node balance:
    vertical / polygon = bar / polygon = 2 sin(pi/p) (worked by hand from a bottom node's three equations)."""
    gamma, lam = formfind.self_stress(formfind.prism(p, math.pi / 2 + math.pi / p, height=0.7))
    polygon, vertical = gamma[:2 * p], gamma[2 * p:]
    assert (gamma > 0).all() and (lam > 0).all()
    ratio = 2 * math.sin(math.pi / p)
    np.testing.assert_allclose(vertical / polygon[0], ratio, rtol=1e-9)
    np.testing.assert_allclose(lam / polygon[0], ratio, rtol=1e-9)
    np.testing.assert_allclose(polygon, polygon[0], rtol=1e-9)


def test_an_unfound_prism_has_no_self_stress_to_offer():
    with pytest.raises(StructureError, match="admits no self-stress"):
        formfind.self_stress(formfind.prism(3, math.radians(140.0)))


@pytest.mark.parametrize("p", [2, 2.5, True, "3"])
def test_a_prism_needs_three_bars_or_more(p):
    with pytest.raises(StructureError, match="p must be a whole number >= 3"):
        formfind.form_find_twist(p)


# ------------------------------------------------------------------------------------ the preset
def test_the_preset_is_the_form_found_triplex():
    s = presets.build("triplex")
    assert (s.n, s.beta, s.alpha, s.class_k, s.pinned, s.dof) == (6, 3, 9, 1, (0, 1, 2), 9)
    assert s.labels == ("n1", "n2", "n3", "n4", "n5", "n6") and not s.planar
    np.testing.assert_allclose(s.bar_lengths, 0.3, rtol=1e-12)
    assert np.all(s.N[2, :3] == 0.0) and np.ptp(s.N[2, 3:]) < 1e-15  # stands on the table, top level
    # the twist of each bar about the axis (bottom end -> top end, counter-clockwise from above): 150 deg
    ang = np.degrees(np.arctan2(s.N[1], s.N[0]))
    np.testing.assert_allclose((ang[3:] - ang[:3]) % 360.0, 150.0, atol=1e-9)
    assert abs(s.meta["twist_deg"] - 150.0) < 1e-9


def test_the_preset_is_in_equilibrium_with_every_string_taut():
    s = presets.build("triplex", {"gamma_min": 2.0})
    assert s.meta["prestress"]["all_taut"] and s.meta["prestress"]["slack"] == []
    assert statics.equilibrium_residual(s) < 1e-10
    assert (s.rest_length < s.string_lengths).all()  # all nine stretched


def test_a_twist_off_the_form_found_one_has_no_prestress():
    """The same triplex at 140 deg: the prestress program finds no all-taut equilibrium (what form-finding
    is for)."""
    s = presets.build("triplex")
    g = formfind.prism(3, math.radians(140.0), height=formfind.prism_height(0.3, math.radians(140.0), 0.1),
                       r_bottom=0.1)
    p = statics.prestress(s.replace(N=g.N))
    assert not p.all_taut and set(p.slack) == {3, 4, 5, 6, 7, 8}  # every string on a free node slack


def test_the_triplex_round_trips_through_its_file(tmp_path):
    s = presets.build("triplex")
    formats.save_structure(s, tmp_path / "triplex.json")
    back = formats.load_structure(tmp_path / "triplex.json")
    for field in ("N", "bars", "strings", "rest_length", "stiffness", "bar_mass", "bar_radius"):
        assert np.array_equal(getattr(back, field), getattr(s, field)), field
    assert back.pinned == (0, 1, 2)


@pytest.mark.parametrize("params, match", [
    ({"radius": 0.2}, r"preset triplex: prism: a bar of 0.3 m cannot join the polygons .*needs more than 0.3864 m"),
    ({"bar_length": 0}, r"preset triplex: param 'bar_length' must be a number > 0"),
    ({"radius": "wide"}, r"preset triplex: param 'radius' must be a number > 0"),
])
def test_bad_triplex_params_are_one_line(params, match):
    with pytest.raises(StructureError, match=match) as info:
        presets.build("triplex", params)
    assert "\n" not in str(info.value)


# ------------------------------------------------------------------------------------ the scenarios
@pytest.mark.parametrize("name", ["triplex_height.json", "triplex_twist.json"])
def test_the_scenarios_load_and_track(name):
    """A short horizon of each scenario: every controller step feasible (no fallback), the top nodes n4-n6
    within 3 mm of their reference while it moves some 3 cm (gamma is held over each 10 ms step), and
    closing on the file's target."""
    raw = json.loads((ASSETS / name).read_text())
    sc = formats.load_any(ASSETS / name)
    assert sc.structure.meta["preset"] == "triplex" and (sc.dt, sc.duration) == (0.01, 5.0)
    kw = sc.simulate_kwargs()
    kw["duration"] = 2.0  # two thirds of the minimum-jerk move
    traj = simulate(sc.structure, **kw)
    assert traj.status == "ok"
    assert (traj.extra["control_status"] == 0).all()
    ref = traj.extra["reference"][:, :2, 3:]
    assert np.abs(traj.N[:, :2, 3:] - ref).max() < 3e-3
    target = np.array(raw["control"]["objectives"][0]["target"]).T  # (2, 3): the file's own figures
    start = np.abs(traj.N[0, :2, 3:] - target).max()
    assert start > 0.01 and np.abs(traj.N[-1, :2, 3:] - target).max() < 0.5 * start
