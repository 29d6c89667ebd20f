"""Diagnostics (structures/diagnostics.py): the screened search for strings that fix an infeasible program
reports what solving every candidate reports, while solving only a few; a free-floating structure given
position objectives is warned about."""

from __future__ import annotations

import numpy as np
import pytest

import structures.diagnostics as diagnostics
from structures import formats, presets
from structures.diagnostics import diagnose
from studio.session import arm_control


def _position(s, nodes, target, axes="xy"):
    """A hold position objective on ``nodes`` (0-based) at ``target`` (one row per node)."""
    return formats.control_from_dict({"objectives": [{"kind": "position", "nodes": nodes, "axes": axes,
                                                      "target": target, "trajectory": {"type": "hold"}}]},
                                     s, None, "test")


def _dbar_with_anchors():
    """Sec. 3.8's D-bar: n1 pinned, anchors n5 (2, -1) and n6 (2, 1) without the thesis's two strings; n3
    to (0.5, 0.5)."""
    s = presets.build("dbar", {"pinned": [0], "anchors": [[2, -1], [2, 1]]})
    return s, _position(s, [2], [[0.5, 0.5]])


def _dbar_plain():
    s = presets.build("dbar", {"pinned": [0]})
    return s, _position(s, [2], [[0.5, 0.5]])


def _floating_deployment():
    """T_2D_1 in 3D, nothing pinned, given the arm's deployment objective (x1 = 7 m)."""
    s = presets.build("tkd1", {"k": 2, "dim": 3})
    return s, formats.control_from_dict(arm_control(x1=7.0), s, None, "test")


@pytest.mark.parametrize("case", [_dbar_with_anchors, _dbar_plain, _floating_deployment])
def test_screened_suggestions_are_those_of_solving_every_candidate(case):
    s, spec = case()
    fast = diagnose(s, spec, max_candidates=400)
    full = diagnose(s, spec, max_candidates=400, exhaustive=True)
    assert not fast.feasible
    assert fast.suggestions or fast.anchor_suggestions  # something to compare
    assert fast.suggestions == full.suggestions
    assert repr(fast.anchor_suggestions) == repr(full.anchor_suggestions)


def test_thesis_dbar_strings_are_still_suggested():
    """Sec. 3.8: with the anchors but not the strings, the thesis's string n2-n5 is among the node pairs that
    make the program feasible (0-based (1, 4)); every suggestion joins a free node to an anchor or n3."""
    s, spec = _dbar_with_anchors()
    d = diagnose(s, spec)
    pairs = [sg.nodes for sg in d.suggestions]
    assert (1, 4) in pairs
    assert all(sg.residual <= 1e-9 for sg in d.suggestions)
    assert all(0 not in p for p in pairs)  # n1 is pinned and so are the anchors: one end free


def test_screen_solves_a_few_programs_where_the_search_solved_hundreds(monkeypatch):
    """The floating deployment: 925 candidate programs before the screen, a dozen after."""
    calls = []
    real = diagnostics._feasible
    monkeypatch.setattr(diagnostics, "_feasible", lambda *a: calls.append(1) or real(*a))
    s, spec = _floating_deployment()
    diagnose(s, spec, max_candidates=400, exhaustive=True)
    exhaustive = len(calls)
    calls.clear()
    d = diagnose(s, spec, max_candidates=400)
    assert len(d.anchor_suggestions) == 6
    assert exhaustive >= 500 and len(calls) <= 30, (exhaustive, len(calls))


def test_range_residual_matches_a_least_squares_solve():
    """The rank-one screen is the least-squares residual of mu against [Gamma, c] (numpy's lstsq)."""
    rng = np.random.default_rng(3)
    G = rng.normal(size=(6, 3)) @ rng.normal(size=(3, 8))  # rank 3
    mu, cols = rng.normal(size=6), rng.normal(size=(6, 5))
    Z = diagnostics._left_null(G)
    assert Z.shape == (6, 3)
    want = [np.linalg.norm(np.column_stack([G, c]) @ np.linalg.lstsq(np.column_stack([G, c]), mu, rcond=None)[0]
                           - mu) for c in cols.T]
    np.testing.assert_allclose(diagnostics._range_residuals(Z, mu, cols), want, rtol=1e-9, atol=1e-12)


def test_nothing_pinned_is_warned_for_position_objectives():
    s, spec = _floating_deployment()
    assert any(w.startswith("nothing is pinned") for w in diagnose(s, spec, suggest=False).warnings)
    pinned = s.replace(pinned=(0,))
    spec_p = formats.control_from_dict(arm_control(x1=7.0), pinned, None, "test")
    assert not any("nothing is pinned" in w for w in diagnose(pinned, spec_p, suggest=False).warnings)
    # the line reaches what a person reads
    assert any(line.startswith("warning: nothing is pinned") for line in diagnose(s, spec, suggest=False).lines())


def _arm_acceleration():
    """The arm, n2 asked to accelerate 1 m/s^2 in x, y and z: infeasible with gamma >= 0 (rank 2 of 3),
    and no string, single anchor or pair of anchors fixes it."""
    s = presets.build("t2d1-arm")
    return s, formats.control_from_dict({"objectives": [{"kind": "acceleration", "nodes": [1], "axes": "xyz",
                                                         "target": [[1.0, 1.0, 1.0]],
                                                         "trajectory": {"type": "hold"}}]}, s, None, "test")


def test_certificates_spare_most_programs_and_change_nothing(monkeypatch):
    calls = []
    real = diagnostics._feasible
    monkeypatch.setattr(diagnostics, "_feasible", lambda *a: calls.append(1) or real(*a))
    s, spec = _arm_acceleration()
    full = diagnose(s, spec, max_candidates=400, exhaustive=True)
    exhaustive = len(calls)
    calls.clear()
    fast = diagnose(s, spec, max_candidates=400)
    assert not fast.feasible and fast.suggestions == full.suggestions == [] and \
        fast.anchor_suggestions == full.anchor_suggestions == []
    assert exhaustive >= 1000 and len(calls) <= exhaustive // 2, (exhaustive, len(calls))


def test_a_farkas_certificate_bounds_every_residual_from_below():
    """For x >= 0, t >= 0: ||G x + c t - mu|| >= the certificate's bound, on random programs (checked by
    sampling, independently of the LP that found the certificate)."""
    rng = np.random.default_rng(7)
    G = np.abs(rng.normal(size=(3, 6)))  # every column points into the positive orthant
    mu = np.array([-1.0, -0.5, 0.2])  # so gamma >= 0 cannot reach a negative mu
    lo = np.zeros(6)
    f = diagnostics._Farkas(G, mu, lo, None)
    f.learn(G, lo)
    assert len(f.Y) == 1
    cols = rng.normal(size=(3, 40))
    bounds = f.bound(cols, 0.0)
    assert (bounds > 0).sum() >= 5  # some columns are proved useless
    for j in range(cols.shape[1]):
        for _ in range(200):
            x, t = np.abs(rng.normal(size=6)) * rng.uniform(0, 5), abs(rng.normal()) * rng.uniform(0, 5)
            assert np.linalg.norm(G @ x + cols[:, j] * t - mu) >= bounds[j] - 1e-12
