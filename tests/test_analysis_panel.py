"""The Analysis panel's pure parts (no server): mode labels, the animated frame, the load case, the report
the panel downloads (the one ``tensegrity analyse --json`` prints)."""

from __future__ import annotations

import contextlib
import io
import json
import math

import numpy as np
import pytest

from structures import formats, presets
from structures.analysis import Modes
from structures.model import StructureError
from structures.reports import analyse_design
from studio.panels import analysis as panel


def _modes(freqs, rigid):
    m = len(freqs)
    return Modes(frequencies_hz=np.array(freqs, float), eigenvalues=np.zeros(m), shapes=np.zeros((m, 3, 2)),
                 zero_modes=sum(f == 0 for f in freqs), rigid_body_modes=rigid, out_of_plane=np.zeros(m, bool),
                 dof=m, labels=("n1", "n2"))


def test_mode_options_are_1_based_and_name_zero_modes():
    opts = panel.mode_options(_modes([0.0, 0.0, 3.18309886, -1.5], rigid=1))
    assert list(opts) == ["mode 1: 0 Hz (rigid-body)", "mode 2: 0 Hz (mechanism)", "mode 3: 3.18 Hz",
                          "mode 4: -1.5 Hz (negative stiffness)"]
    assert list(opts.values()) == [0, 1, 2, 3]


def test_mode_frame_peaks_at_a_tenth_of_the_size_a_quarter_period_in():
    N = np.array([[0.0, 3.0], [0.0, 4.0], [0.0, 0.0]])  # size (diagonal) 5 m
    shape = np.array([[0.0, 0.0], [2.0, 0.0], [0.0, 0.0]])  # largest node amplitude 2
    f = 2.0
    assert np.allclose(panel.mode_frame(N, shape, f, 0.0), N)
    peak = panel.mode_frame(N, shape, f, 1.0 / (4 * f))
    assert np.allclose(peak - N, [[0, 0], [0.5, 0], [0, 0]])  # 0.1 x 5 m at the moving node
    assert np.allclose(panel.mode_frame(N, shape, f, 1.0 / (2 * f)), N)
    # a zero mode: a linear sweep, -a at t = 0, +a at half the period, through 0 at a quarter
    T = panel.SWEEP_PERIOD_S
    assert np.allclose(panel.mode_frame(N, shape, 0.0, 0.0)[1, 0], -0.5)
    assert np.allclose(panel.mode_frame(N, shape, 0.0, T / 4)[1, 0], 0.0)
    assert np.allclose(panel.mode_frame(N, shape, 0.0, T / 2)[1, 0], 0.5)
    assert np.allclose(panel.mode_frame(N, np.zeros((3, 2)), f, 0.3), N)  # no motion: no NaN


def test_load_case_uses_the_scenario_gravity_else_minus_z():
    assert panel.load_case(False, (0, -9.81, 0)) is None
    assert panel.load_case(True, None).gravity == (0.0, 0.0, -9.81)
    assert panel.load_case(True, None, planar=True).gravity == (0.0, -9.81, 0.0)  # in a planar design's plane
    assert panel.load_case(True, np.array([0.0, -1.62, 0.0])).gravity == (0.0, -1.62, 0.0)


def test_the_panel_report_is_what_the_cli_prints(tmp_path):
    from studio.cli import main

    s = presets.build("tbar", {"dim": 2})
    path = tmp_path / "tbar.json"
    path.write_text(formats.structure_to_json(s))
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        assert main(["analyse", str(path), "--json"]) == 0
    a = analyse_design(s, sizing=False).sized(None, 2.0, "aluminium_6061_t6", "dyneema_sk75")
    assert json.loads(panel.report_json(a)) == json.loads(out.getvalue())
    assert "| total |" in panel.mass_table(a)


def test_a_fibre_bar_is_refused_by_the_sizing_not_the_modes():
    a = analyse_design(presets.build("tbar", {"dim": 2}), sizing=False)
    assert a.stability.verdict == "stable" and a.modes is not None
    with pytest.raises(StructureError, match="bar_material: material 'dyneema_sk75' has no compressive"):
        a.sized(None, 2.0, "dyneema_sk75", "dyneema_sk75")
    assert math.isclose(a.stability.lowest_hz, 3.1831, rel_tol=1e-4)


class _Handle:
    """A stand-in for a viser handle: content, value, options, disabled."""

    def __init__(self, value=None):
        self.content, self.value, self.options, self.disabled = "", value, [], False


def _panel():
    names = ("analyse", "status", "verdict", "modes", "animate", "bar_material", "string_material",
             "safety_factor", "gravity", "bar_radius", "masses", "strength", "colour", "legend", "readout",
             "download", "download_csv")
    return panel.AnalysisPanel(**{k: _Handle(False if k in ("animate", "colour") else None) for k in names},
                               material_fields={})


@pytest.mark.parametrize("options, message", [
    (dict(safety_factor=float("nan"), bar_material="steel_s235", string_material="nylon_66"),
     "sizing refused: safety_factor: must be a positive finite number, got nan"),
    (dict(safety_factor=2.0, bar_material="unobtainium", string_material="nylon_66"), "sizing refused: "),
])
def test_hostile_sizing_options_are_one_line_refusals_and_keep_the_modes(options, message):
    import threading
    from types import SimpleNamespace

    s = presets.build("tbar", {"dim": 2})
    session = SimpleNamespace(lock=threading.RLock(), design_version=3, structure=s,
                              set_member_colors=lambda colors: None, release_member_colors=lambda colors: None)
    p = _panel()
    p.running = True
    panel._analysis_work(p, session, 3, s, None, options)
    import html

    shown = html.unescape(p.masses.content)  # md_text escapes markdown characters as HTML entities
    assert shown.startswith(message) and "\n" not in shown
    assert "unobtainium" in shown or options["bar_material"] != "unobtainium"
    assert html.unescape(p.verdict.content).startswith("stable: lowest frequency 3.18 Hz")
    assert "mode 7: 3.18 Hz" in p.modes.options and not p.running and p.download.disabled is False
