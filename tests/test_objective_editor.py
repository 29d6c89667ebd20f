"""The objectives editor's model (studio.panels.objective_list, no server): every field of the format read
into the form at the value the run uses and written back so that the parser builds the same controller;
nodes named by their labels; text it cannot read refused in one line naming the field; the list's edits."""

from __future__ import annotations

import copy
import html
import math

import numpy as np
import pytest

from structures import formats, presets
from structures.model import StructureError
from studio.panels import objective_list as ol
from studio.session import arm_control

TIMES = np.linspace(0.0, 6.0, 25)  # s: where the references are compared


def _tbar():
    return presets.build("tbar", {"dim": 2})


#: one objective of every reference type the format has on the T-bar (nodes 0 and 1 free), written by hand
RICH = {
    "objectives": [
        {"kind": "position", "nodes": [0, 1], "axes": "xy", "target": [[0.5, 0.5], [0.4, 0.6]],
         "trajectory": {"type": "hold"}, "psi": [[3, 0.5], [0.5, 3]], "theta": [1, 2]},
        {"kind": "position", "nodes": [1], "axes": "x", "target": [[0.3]],
         "trajectory": {"type": "ramp", "duration": 2.0, "start_time": 0.5, "hold": 1.0}, "psi": 2, "theta": 4},
        {"kind": "position", "nodes": [0], "axes": "y", "target": [[0.2]],
         "trajectory": {"type": "quarter-sine", "duration": 1.5}, "psi": 2, "theta": 1, "weight": 0.5},
        {"kind": "position", "nodes": [0], "axes": "x",
         "trajectory": {"type": "sine", "amplitude": 0.05, "frequency": 0.5, "phase": 0.3, "offset": 0.9,
                        "duration": 4.0, "start_time": 0.25}, "psi": 3, "theta": 1},
        {"kind": "position", "nodes": [0, 1], "axes": "y",
         "trajectory": {"type": "keyframes", "times": [0.0, 1.0, 2.5], "interpolation": "cubic",
                        "values": [[[0.0, 1.0]], [[0.1, 0.9]], [[0.2, 0.8]]]}, "psi": 3, "theta": 1},
        {"kind": "velocity", "nodes": [1], "axes": "xy", "target": [[0.0, 0.1]],
         "trajectory": {"type": "minjerk", "duration": 1.0}, "psi": 5},
        {"kind": "acceleration", "nodes": [0], "axes": "z", "target": [[0.0]], "trajectory": {"type": "hold"}},
    ],
    "bounds": {"gamma_min": 0.5, "gamma_max": [50.0, 60.0, 70.0, 80.0]},
    "cost": "l2-ref", "gamma_ref": 10.0, "mode": "soft", "epsilon": 1e-6, "feedforward": False,
    "robust": {"twist_psi": 8.0, "twist_weight": 0.2, "axis_point": [0.0, 0.0, 0.5]},
    "actuation": "rest_length",
}


def _same_controller(a, b, alpha: int) -> None:
    """Two ControlSpecs drive alike: every objective's kind, nodes, axes, gains, weight and reference at
    TIMES; the bounds and the section's fields."""
    assert len(a.objectives) == len(b.objectives)
    for x, y in zip(a.objectives, b.objectives):
        assert (x.kind, x.nodes, x.axes, x.weight) == (y.kind, y.nodes, y.axes, y.weight)
        assert np.array_equal(x.psi, y.psi) and np.array_equal(x.theta, y.theta)
        for t in TIMES:  # the robust mode's twist rows have a plain function for a reference
            for u, v in zip(x.reference(t), y.reference(t)):
                assert np.allclose(u, v, rtol=0, atol=1e-12)
    for f in ("cost", "mode", "epsilon", "feedforward", "actuation"):
        assert getattr(a, f) == getattr(b, f), f
    for u, v in zip(a.bounds(alpha), b.bounds(alpha)):
        assert (u is None and v is None) or np.array_equal(u, v)
    assert np.array_equal(np.asarray(a.gamma_ref), np.asarray(b.gamma_ref))


def _through_the_form(control: dict, labels) -> dict:
    """``control`` read into the editor's forms and written back, one objective and the settings."""
    out = copy.deepcopy(control)
    for k, o in enumerate(control["objectives"]):
        out = ol.with_objective(out, k, ol.objective_of(ol.form_of(o, control, labels), labels))
    return ol.with_settings(out, ol.settings_of(control))


def test_every_field_survives_the_form():
    s = _tbar()
    back = _through_the_form(RICH, s.labels)
    assert back == RICH  # written as a person writes the section: nothing added, nothing lost
    _same_controller(formats.control_from_dict(back, s), formats.control_from_dict(RICH, s), s.alpha)


def test_the_arm_deployments_survive_the_form():
    s = presets.build("t2d1-arm")
    tilted = formats.load_scenario("assets/t2d1_deploy_tilted.json").control
    for control in (arm_control(), tilted, arm_control(x1=6.5, T=2.0, hold=0.5, psi=7.0, theta=9.0)):
        assert _through_the_form(control, s.labels) == control


def test_the_form_shows_the_gains_the_run_uses():
    """An objective without gains of its own runs with the section's defaults (``gains``), else 1: the form
    shows those, not the widget's last value."""
    s = _tbar()
    o = {"kind": "position", "nodes": [0], "axes": "x", "target": [[0.5]]}
    assert (ol.form_of(o, {"objectives": [o]}, s.labels).psi, ol.form_of(o, {"objectives": [o]}, s.labels).theta) \
        == ("1.0", "1.0")
    c = {"objectives": [o], "gains": {"psi": 4, "theta": [2]}}
    f = ol.form_of(o, c, s.labels)
    assert (f.psi, f.theta, f.nodes, f.trajectory, f.target) == ("4", "[2]", "n1", "hold", "0.5")
    written = ol.objective_of(f, s.labels)
    _same_controller(formats.control_from_dict({"objectives": [written]}, s), formats.control_from_dict(c, s), 4)


def test_a_sine_given_by_omega_shows_its_frequency():
    s = _tbar()
    o = {"kind": "position", "nodes": [0], "axes": "x", "trajectory": {"type": "sine", "amplitude": 0.1, "omega": 2.0}}
    f = ol.form_of(o, {"objectives": [o]}, s.labels)
    assert f.frequency == pytest.approx(2.0 / (2 * math.pi)) and f.duration == 0.0  # 0: forever
    back = {"objectives": [ol.objective_of(f, s.labels)]}
    assert "duration" not in back["objectives"][0]["trajectory"]
    _same_controller(formats.control_from_dict(back, s), formats.control_from_dict({"objectives": [o]}, s), 4)


def test_nodes_by_label_both_ways():
    s = presets.build("t2d1-arm")
    assert ol.nodes_text([25, 2], s.labels) == "n26, n3"
    assert ol.parse_nodes("n26, n3", s.labels) == [25, 2]
    assert ol.parse_nodes(" n26 n3 ", s.labels) == [25, 2]
    assert ol.parse_nodes("free", s.labels) == "free"
    with pytest.raises(StructureError, match=r"^nodes: no node is labelled 'n30' \(the design's labels: n1\.\.n29\)$"):
        ol.parse_nodes("n3, n30", s.labels)
    with pytest.raises(StructureError, match="^nodes: name the nodes"):
        ol.parse_nodes("  ", s.labels)
    with pytest.raises(StructureError, match="no node is labelled '25'"):  # file indices are not labels
        ol.parse_nodes("25", s.labels)


@pytest.mark.parametrize("text, message", [
    ("NaN", "expected a number or a list of numbers"),
    ("[1, Infinity]", r"Psi\[1\]: expected a number"),
    ('"3"', "expected a number or a list of numbers"),
    ("[true]", r"Psi\[0\]: expected a number"),
    ("3 4", "invalid JSON"),
    ("[" * 100 + "]" * 100, "nested"),
])
def test_unreadable_text_is_refused_naming_the_field(text, message):
    with pytest.raises(StructureError, match=message) as info:
        ol.parse_values(text, "Psi")
    assert str(info.value).startswith("Psi") and "\n" not in str(info.value)


def test_a_huge_field_is_refused_before_it_is_parsed():
    text = "[" + "1," * (ol.limits.MAX_FORM_FIELD_BYTES // 2) + "1]"
    with pytest.raises(StructureError, match=r"^target: too large"):
        ol.parse_rows(text, "target")


def test_target_rows_read_both_ways():
    assert ol.rows_text([[0.5, 0.1], [1, 0]]) == "0.5, 0.1; 1, 0"
    assert ol.parse_rows("0.5, 0.1; 1, 0", "target") == [[0.5, 0.1], [1, 0]]
    assert ol.parse_rows("[[0.5, 0.1]]", "target") == [[0.5, 0.1]]
    with pytest.raises(StructureError, match="^target: expected rows of numbers"):
        ol.parse_rows("[0.5, 0.1]", "target")


def test_the_list_names_objectives_one_based_by_label():
    s = presets.build("t2d1-arm")
    c = ol.with_objective(arm_control(), None, {"kind": "velocity", "nodes": [24, 25], "axes": "xy",
                                                "target": [[0, 0], [0, 0]], "trajectory": {"type": "hold"}})
    assert ol.objective_entries(c, s.labels) == ["1: position x of every free node (deployment)",
                                                 "2: velocity xy of n25, n26 (hold)"]
    many = {"kind": "position", "nodes": list(range(20, 26)), "axes": "x", "target": [[0]] * 6}
    assert ol.objective_entry(2, many, s.labels) == "3: position x of n21, n22, n23, n24 +2 (hold)"
    assert ol.objective_entries(None, s.labels) == []


def test_add_replace_remove_leave_the_input_alone():
    c = arm_control()
    before = copy.deepcopy(c)
    o = {"kind": "position", "nodes": [25], "axes": "y", "target": [[1.0]], "trajectory": {"type": "hold"}}
    two = ol.with_objective(c, None, o)
    assert [x["axes"] for x in two["objectives"]] == ["x", "y"] and two["feedforward"] is True
    changed = ol.with_objective(two, 0, o)
    assert changed["objectives"] == [o, o]
    assert ol.without_objective(two, 1) == c
    assert ol.without_objective(c, 0) is None  # the last one: a free response
    assert c == before
    assert ol.with_objective(None, None, o) == {"objectives": [o], "feedforward": True}


def test_a_new_objective_starts_at_its_nodes():
    s = presets.build("t2d1-arm")
    f = ol.ObjectiveForm(kind="position", nodes="n26", axes="xy", trajectory="minjerk", duration=2.0, target="9, 9")
    o = ol.new_objective(f, s.labels, s.N, s.free)
    assert o == {"kind": "position", "nodes": [25], "axes": "xy", "target": [s.N[:2, 25].tolist()],
                 "trajectory": {"type": "minjerk", "duration": 2.0}, "psi": 3, "theta": 1}
    kf = ol.new_objective(ol.dataclasses.replace(f, trajectory="keyframes"), s.labels, s.N, s.free)
    start = s.N[:2, [25]].tolist()
    assert kf["trajectory"] == {"type": "keyframes", "times": [0.0, 2.0], "values": [start, start],
                                "interpolation": "minjerk"} and "target" not in kf
    v = ol.new_objective(ol.dataclasses.replace(f, kind="velocity"), s.labels, s.N, s.free)
    assert v["target"] == [[0.0, 0.0]] and "theta" not in v  # Eq. 3.20 has Psi only


def test_a_form_switched_to_a_sine_adds_one_the_parser_takes():
    """The arm's deployment form (hold 2 s) switched to a sine: an endless sine holds nothing after it (the
    format refuses a hold there), so the form's defaults add an objective the scenario parser accepts."""
    s = presets.build("t2d1-arm")
    deploy = ol.form_of(arm_control()["objectives"][0], arm_control(), s.labels)
    assert deploy.hold == 2.0
    f = ol.dataclasses.replace(ol.switched(deploy, "sine"), nodes="n26")
    assert (f.duration, f.hold) == (0.0, 0.0)
    o = ol.new_objective(f, s.labels, s.N, s.free)
    spec = formats.control_from_dict({"objectives": [o]}, s)  # would raise "...hold: needs a finite duration"
    assert o["trajectory"]["type"] == "sine" and len(spec.objectives) == 1


def test_a_new_objective_goes_on_the_selection_else_on_the_typed_nodes():
    from studio.panels.objectives import new_objective_nodes
    labels = presets.build("t2d1-arm").labels
    assert new_objective_nodes([25], "n3", labels) == "n26"  # the selection first
    assert new_objective_nodes([], "n3 n26", labels) == "n3, n26"
    assert new_objective_nodes([], "free", labels) == "free"
    with pytest.raises(StructureError, match="select the nodes of interest first .* or type their labels"):
        new_objective_nodes([], "  ", labels)
    with pytest.raises(StructureError, match=r"^nodes \(labels, or free\): no node is labelled 'n99'"):
        new_objective_nodes([], "n99", labels)


def test_dragged_keyframes_are_listed_readably():
    from studio.panels.objectives import keyframes_markdown
    f = ol.ObjectiveForm(kind="position", nodes="n1", axes="x", trajectory="keyframes",
                         keyframes=((0.0, [[0.75]]), (1.0, [[1.7164445739142962]]), (2.0, [[0.46644134338641696]])))
    text = html.unescape(keyframes_markdown(f))  # md_text escapes brackets and dots as entities
    assert "t = 1 s: [[1.71644]]" in text and "t = 2 s: [[0.466441]]" in text and "0.75]]" in text, text
    assert "1.7164445" not in text


def test_keyframes_set_in_time_order_and_removed():
    o = {"kind": "position", "nodes": [0], "axes": "x",
         "trajectory": {"type": "keyframes", "times": [0.0, 2.0], "values": [[[1.0]], [[1.0]]]}}
    a = ol.set_keyframe(o, 1.0, [[1.5]])
    assert a["trajectory"]["times"] == [0.0, 1.0, 2.0] and a["trajectory"]["values"][1] == [[1.5]]
    b = ol.set_keyframe(a, 1.0 + 1e-9, [[1.25]])  # the same time: replaced
    assert b["trajectory"]["times"] == [0.0, 1.0 + 1e-9, 2.0] and b["trajectory"]["values"][1] == [[1.25]]
    assert ol.remove_keyframe(b, 1.0)["trajectory"] == o["trajectory"]
    assert o["trajectory"]["times"] == [0.0, 2.0]  # the input is left alone


def test_a_drag_moves_the_target_or_the_keyframe_on_the_objectives_axes():
    o = {"kind": "position", "nodes": [0, 1], "axes": "xz", "target": [[1.0, 2.0], [3.0, 4.0]],
         "trajectory": {"type": "hold"}}
    moved = ol.dragged(o, np.array([0.5, 9.0, -1.0]))
    assert moved["target"] == [[1.5, 1.0], [3.5, 3.0]]  # y is no axis of it: ignored
    k = dict(o, trajectory={"type": "keyframes", "times": [0.0, 2.0], "values": [[[0, 0], [0, 0]]] * 2})
    k.pop("target")
    Y = np.array([[1.0, 3.0], [2.0, 4.0]])  # (j, h): the reference at t before the drag
    out = ol.dragged(k, np.array([0.5, 9.0, -1.0]), Y, 1.0)
    assert out["trajectory"]["times"] == [0.0, 1.0, 2.0]
    assert out["trajectory"]["values"][1] == [[1.5, 3.5], [1.0, 3.0]]


def test_settings_at_their_defaults_are_left_out():
    c = {"objectives": [{"kind": "position", "nodes": [0], "axes": "x", "target": [[0.5]]}], "gains": {"psi": 2}}
    assert ol.with_settings(c, ol.settings_of(c)) == dict(c, feedforward=True)
    f = ol.dataclasses.replace(ol.settings_of(c), gamma_max="100", actuation="rest_length", robust=True)
    assert ol.with_settings(c, f) == dict(c, feedforward=True, bounds={"gamma_max": 100}, actuation="rest_length",
                                          robust={"twist_psi": 10.0, "twist_weight": 0.1})
    with pytest.raises(StructureError, match="^control settings: add an objective first"):
        ol.with_settings(None, f)
    with pytest.raises(StructureError, match="^gamma_max: invalid JSON"):
        ol.with_settings(c, ol.dataclasses.replace(f, gamma_max="1e"))
