"""Members coloured by utilisation (the Analysis panel's view of strength): the bands, the legend, a
user-defined material from the panel's fields."""

from __future__ import annotations

import math

import numpy as np
import pytest

from structures.export.colors import SLACK, UTILISATION_BANDS, utilisation_colors
from structures.materials import MATERIALS
from structures.model import StructureError
from studio.panels import analysis as panel

BLUE, GREEN, ORANGE, MAGENTA = (tuple(rgb) for _, rgb, _ in UTILISATION_BANDS)


def test_utilisation_bands_with_inclusive_upper_ends():
    u = np.array([0.0, 1e-9, 0.5, 0.5000001, 0.8, 0.81, 1.0, 1.0000001, 7.0, math.inf, math.nan])
    got = [tuple(c) for c in utilisation_colors(u)]
    assert got == [tuple(SLACK), BLUE, BLUE, GREEN, GREEN, ORANGE, ORANGE, MAGENTA, MAGENTA, MAGENTA, tuple(SLACK)]
    assert utilisation_colors(np.zeros(0)).shape == (0, 3)


def test_the_legend_names_every_band_with_its_colour():
    text = panel.utilisation_legend()
    for _, (r, g, b), label in UTILISATION_BANDS:
        assert f"rgb({r},{g},{b})" in text and label in text
    assert text.index("up to 0.5") < text.index("0.5-0.8") < text.index("0.8-1") < text.index("over 1: fails")


def test_a_custom_material_converts_the_panel_units():
    m = panel.custom_material(" rope ", 1140.0, 2.5, 0.0, 600.0, dict(MATERIALS))
    assert m.name == "rope" and m.density == 1140.0
    assert m.youngs_modulus == pytest.approx(2.5e9) and m.breaking_strength == pytest.approx(6.0e8)
    assert m.yield_strength is None  # 0: a fibre, strings only
    bar = panel.custom_material("strut", 2000.0, 70.0, 250.0, 300.0, dict(MATERIALS))
    assert bar.yield_strength == pytest.approx(2.5e8)


@pytest.mark.parametrize("args, field", [
    (("steel_s235", 7850.0, 210.0, 235.0, 360.0), "is taken"),
    (("x", 0.0, 210.0, 235.0, 360.0), "density"),
    (("x", 7850.0, 0.0, 235.0, 360.0), "youngs_modulus"),
    (("x", 7850.0, 210.0, 235.0, 0.0), "breaking_strength"),
    (("", 7850.0, 210.0, 235.0, 360.0), "name"),
])
def test_a_bad_custom_material_is_refused_naming_the_field(args, field):
    with pytest.raises(StructureError, match=field):
        panel.custom_material(*args, dict(MATERIALS))


def _analysis_with(report):
    """A DesignAnalysis carrying a hand-made strength report (the read-out only formats it)."""
    from types import SimpleNamespace

    return SimpleNamespace(strength=report, sizing=None, strength_note="")


def _report(bar_force, bar_cap, bar_mode, tension, string_cap):
    from structures.strength import MemberForces, StrengthReport

    bf, t = np.array(bar_force, float), np.array(tension, float)
    f = MemberForces(bar_force=bf, string_tension=t, gamma=np.zeros(len(t)), lam=np.zeros(len(bf)),
                     gamma0=np.zeros(len(t)), residual=0.0)
    bc, sc = np.array(bar_cap, float), np.array(string_cap, float)
    return StrengthReport(forces=f, bar_capacity=bc, bar_utilisation=np.abs(bf) / bc, bar_mode=tuple(bar_mode),
                          string_capacity=sc, string_utilisation=t / sc, bar_mass=np.zeros(len(bf)),
                          string_mass=np.zeros(len(t)), structure_bar_mass=0.0, load="gravity")


def test_the_readout_names_members_1_based_with_their_safety_factor():
    import html

    a = _analysis_with(_report([100.0, -50.0, 0.0], [400.0, 1000.0, 1.0], ["buckling", "yield", "buckling"],
                               [30.0, 0.0], [10.0, 5.0]))
    text = html.unescape(panel.member_readout(a, [0, 1], [0]))
    lines = text.split("  \n")
    assert lines[0].startswith("b1: 100 N compression, capacity 400 N (buckling), utilisation 0.25 (safety factor 4)")
    assert lines[1].startswith("b2: 50 N tension, capacity 1000 N (yield), utilisation 0.05 (safety factor 20)")
    assert lines[2].startswith("s1: 30 N tension, capacity 10 N (breaking), utilisation 3 (safety factor 0.333)")
    assert len(lines) == 3
    unloaded = html.unescape(panel.member_readout(a, [2], [1]))
    assert "b3: 0 N unloaded" in unloaded and "s2: 0 N tension" in unloaded and "safety factor" not in unloaded
    assert "select members" in panel.member_readout(a, [], [])
    assert panel.member_readout(None, [0], []) == ""
    colors = panel.utilisation_member_colors(a.strength)
    assert [tuple(c) for c in colors.bars] == [BLUE, BLUE, tuple(SLACK)]
    assert [tuple(c) for c in colors.strings] == [MAGENTA, tuple(SLACK)]
