"""structures.formats: exact round trips, defaults, scenarios, every validation message, atomic writes."""

from __future__ import annotations

import copy
import json
import math
import os
import re
import stat
from pathlib import Path

import numpy as np
import pytest

from structures import formats
from structures.formats import (
    Scenario,
    load_any,
    load_scenario,
    load_structure,
    save_scenario,
    save_structure,
    scenario_from_dict,
    structure_from_dict,
    structure_to_dict,
)
from structures.model import Structure, StructureError

ASSETS = Path(__file__).resolve().parents[1] / "assets"
SQRT2_2 = 0.7071067811865476


def tbar_dict() -> dict:
    """The Sec. 2.8 T-bar as a plain structure/1 dict (a fresh copy each time)."""
    return {
        "format": "tensegrity-structure/1",
        "name": "T-bar",
        "nodes": [[-1, 0, 0], [0, -1, 0], [1, 0, 0], [0, 1, 0]],
        "bars": [{"nodes": [0, 2], "mass": 1.0}, {"nodes": [1, 3], "mass": 1.0}],
        "strings": [{"nodes": [a, b], "stiffness": 100, "damping": 0, "rest_length": SQRT2_2}
                    for a, b in ((0, 1), (1, 2), (2, 3), (3, 0))],
    }


def run_dict(structure="tbar.json", **fields) -> dict:
    d = {"format": "tensegrity-scenario/1", "structure": structure, "duration": 1.0}
    d.update(fields)
    return d


def write(path: Path, obj) -> Path:
    path.write_text(obj if isinstance(obj, str) else json.dumps(obj))
    return path


def load_error(path: Path, loader=load_any) -> str:
    with pytest.raises(StructureError) as info:
        loader(path)
    message = str(info.value)
    assert "\n" not in message
    return message


def assert_same_structure(a: Structure, b: Structure) -> None:
    """Bit-for-bit equality of every field."""
    for f in ("N", "bars", "strings", "bar_mass", "bar_radius", "stiffness", "damping", "rest_length", "node_mass"):
        x, y = getattr(a, f), getattr(b, f)
        assert x.dtype == y.dtype and x.shape == y.shape, f
        assert x.tobytes() == y.tobytes(), f
    assert a.pinned == b.pinned
    assert a.labels == b.labels
    assert a.name == b.name
    assert a.meta == b.meta


# ====================================================================== round trips and defaults

def awkward_structure() -> Structure:
    N = np.array([[0.1 + 0.2, 1 / 3, -0.0, 123456789.123456789, 2.0],
                  [1e-300, -2.5, 7.0, 0.0, math.pi],
                  [math.e, 0.0, -1e-17, 5.0, 1.0]])
    return Structure.build(
        N, bars=[(0, 1), (2, 3)], strings=[(0, 2), (1, 3), (3, 4), (4, 0)],
        bar_mass=[1.1, 0.3], bar_radius=[0.01, 1 / 7], stiffness=[100.0, 1e4, 0.5, 2 / 3],
        damping=[0.0, 0.1, 1 / 9, 3.0], rest_length=[0.5, math.sqrt(3), 1e-3, 0.0], pinned=[4, 1],
        node_mass=[0.0, 0.25, 0.0, 1 / 3, 0.0], labels=["a", "b", "c", "tip", "base"], name="awkward é",
        meta={"preset": "x", "params": {"k": 3, "angles": [30.5, 45.0], "flag": True, "none": None},
              "note": "über"})


def test_round_trip_is_bit_exact(tmp_path):
    s = awkward_structure()
    path = tmp_path / "s.json"
    save_structure(s, path)
    back = load_structure(path)
    assert_same_structure(s, back)
    assert back.pinned == (4, 1)  # order kept as written
    assert back.node_mass[3] == 1 / 3
    assert math.copysign(1.0, back.N[0, 2]) == -1.0  # -0.0 survives
    # saving what was loaded writes the same bytes
    path2 = tmp_path / "s2.json"
    save_structure(back, path2)
    assert path.read_bytes() == path2.read_bytes()


def test_saved_file_writes_every_field_explicitly(tmp_path):
    path = tmp_path / "t.json"
    save_structure(structure_from_dict(tbar_dict()), path)
    d = json.loads(path.read_text())
    assert list(d) == ["format", "name", "nodes", "labels", "bars", "strings", "pinned", "node_mass", "meta"]
    assert d["bars"][0] == {"nodes": [0, 2], "mass": 1.0, "radius": 0.0}
    assert d["strings"][3] == {"nodes": [3, 0], "stiffness": 100.0, "damping": 0.0, "rest_length": SQRT2_2}
    assert d["nodes"][1] == [0.0, -1.0, 0.0]
    assert d["labels"] == ["n1", "n2", "n3", "n4"]
    assert d["pinned"] == [] and d["node_mass"] == [] and d["meta"] == {}


def test_node_mass_list_round_trip(tmp_path):
    d = tbar_dict()
    d["nodes"].append([0, 0, 1])
    d["strings"].append({"nodes": [4, 0]})
    d["node_mass"] = [{"node": 4, "mass": 0.5}]
    s = structure_from_dict(d)
    assert s.node_mass.tolist() == [0, 0, 0, 0, 0.5]
    assert structure_to_dict(s)["node_mass"] == [{"node": 4, "mass": 0.5}]


@pytest.mark.parametrize("name", [e["name"] for e in __import__("structures.presets").presets.describe()])
def test_every_preset_round_trips(tmp_path, name):
    presets = pytest.importorskip("structures.presets")
    s = presets.build(name, None)
    save_structure(s, tmp_path / "p.json")
    assert_same_structure(s, load_structure(tmp_path / "p.json"))


def test_defaults_applied():
    s = structure_from_dict({
        "format": "tensegrity-structure/1",
        "nodes": [[-1, 0], [0, -1], [1, 0], [0, 1]],
        "bars": [{"nodes": [0, 2]}, {"nodes": [1, 3]}],
        "strings": [{"nodes": [0, 1]}, {"nodes": [1, 2], "rest_length": 0.5}],
    })
    assert s.N.tolist() == [[-1, 0, 1, 0], [0, -1, 0, 1], [0, 0, 0, 0]]  # 2-element points: z = 0
    assert s.bar_mass.tolist() == [1.0, 1.0]
    assert s.bar_radius.tolist() == [0.0, 0.0]
    assert s.stiffness.tolist() == [100.0, 100.0]
    assert s.damping.tolist() == [0.0, 0.0]
    # rest length defaults to the string's length (tension-free), exactly as Structure.build computes it
    assert s.rest_length[0] == Structure.build(s.N, s.bars, s.strings[:1]).rest_length[0] == math.sqrt(2)
    assert s.rest_length[1] == 0.5
    assert s.labels == ("n1", "n2", "n3", "n4")
    assert s.pinned == () and s.node_mass.tolist() == [0, 0, 0, 0]
    assert s.name == "" and s.meta == {}


def test_three_nodes_are_rows_not_a_node_matrix():
    """An n x 3 list with n = 3 must still be read one node per row (not as a (3, n) matrix)."""
    s = structure_from_dict({"format": "tensegrity-structure/1", "nodes": [[0, 0, 0], [1, 0, 0], [2, 5, 0]],
                             "bars": [{"nodes": [0, 1]}, {"nodes": [1, 2]}]})
    assert s.N[:, 2].tolist() == [2, 5, 0]
    s2 = structure_from_dict({"format": "tensegrity-structure/1", "nodes": [[0, 0], [1, 0], [2, 5]],
                              "bars": [{"nodes": [0, 1]}, {"nodes": [1, 2]}]})
    assert s2.N.shape == (3, 3) and s2.N[:, 2].tolist() == [2, 5, 0]


def test_tbar_asset_is_the_thesis_tbar():
    s = load_structure(ASSETS / "tbar.json")
    assert s.N.tolist() == [[-1, 0, 1, 0], [0, -1, 0, 1], [0, 0, 0, 0]]
    assert s.bars.tolist() == [[0, 2], [1, 3]]
    assert s.strings.tolist() == [[0, 1], [1, 2], [2, 3], [3, 0]]
    assert s.rest_length.tolist() == [math.sqrt(2) / 2] * 4
    assert s.stiffness.tolist() == [100.0] * 4 and s.damping.tolist() == [0.0] * 4
    assert s.bar_mass.tolist() == [1.0, 1.0]
    assert '"rest_length": 0.7071067811865476' in (ASSETS / "tbar.json").read_text()


def test_dbar_asset_is_the_thesis_dbar():
    s = load_structure(ASSETS / "dbar.json")
    assert s.bars.tolist() == [[3, 0], [0, 1], [1, 2], [2, 3]]
    assert s.strings.tolist() == [[1, 3], [0, 2]]
    assert s.rest_length.tolist() == [1.0, 1.0] and s.stiffness.tolist() == [100.0, 100.0]
    assert s.class_k == 2


@pytest.mark.parametrize("name", ["tbar", "dbar"])
def test_assets_match_presets(name):
    presets = pytest.importorskip("structures.presets")
    a, p = load_structure(ASSETS / f"{name}.json"), presets.build(name, None)
    for f in ("N", "bars", "strings", "bar_mass", "stiffness", "damping", "rest_length"):
        assert np.array_equal(getattr(a, f), getattr(p, f)), f


def test_free_response_assets():
    t = load_scenario(ASSETS / "tbar_free.json")
    assert t.initial_nodes.tolist() == [[-1, -0.5, 1, -0.5], [0, -1, 0, 1], [0, 0, 0, 0]]  # (3, n)
    assert (t.duration, t.dt, t.integrator, t.structure_ref) == (5.0, 0.001, "rk4", "tbar.json")
    d = load_scenario(ASSETS / "dbar_free.json")
    assert d.initial_nodes[:, 1].tolist() == [0, -1.3228756555322954, 0]
    lengths = np.linalg.norm(d.initial_nodes @ d.structure.Cb.T, axis=0)
    assert np.allclose(lengths, math.sqrt(2), rtol=0, atol=1e-15)
    assert (d.duration, d.dt) == (5.0, 0.001)


def test_double_pendulum_asset_uses_the_preset():
    pytest.importorskip("structures.presets")
    sc = load_scenario(ASSETS / "double_pendulum.json")
    assert sc.structure_ref == "preset double-pendulum"
    assert sc.structure.n == 3 and sc.structure.beta == 2 and sc.structure.pinned == (0,)
    assert sc.gravity.tolist() == [0.0, -9.81, 0.0]
    assert (sc.duration, sc.dt, sc.integrator) == (5.0, 0.001, "rk4")


# ====================================================================== scenarios

def test_scenario_relative_path_is_read_from_the_scenario_folder(tmp_path, monkeypatch):
    (tmp_path / "shapes").mkdir()
    write(tmp_path / "shapes" / "t.json", tbar_dict())
    write(tmp_path / "run.json", run_dict("shapes/t.json", gravity=[0, -9.81, 0]))
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)
    sc = load_any(tmp_path / "run.json")
    assert isinstance(sc, Scenario)
    assert sc.structure.name == "T-bar" and sc.structure_ref == "shapes/t.json"
    assert sc.source == str(tmp_path / "run.json")


def test_scenario_defaults(tmp_path):
    sc = scenario_from_dict(run_dict(tbar_dict()), tmp_path, "run.json")
    assert (sc.dt, sc.integrator, sc.rtol, sc.atol) == (0.001, "rk4", 1e-10, 1e-12)
    assert sc.output_dt is None and sc.output_step == 0.001
    assert sc.initial_nodes is None and sc.initial_velocities is None
    assert sc.gravity is None and sc.external_forces is None and sc.control is None
    assert sc.structure_ref == "inline" and sc.name == "" and sc.description == ""
    assert sc.start_nodes is sc.structure.N


def test_scenario_fields_are_converted_to_node_matrices(tmp_path):
    sc = scenario_from_dict(run_dict(
        tbar_dict(), initial_velocities=[[0, 0, 0], [0.1, 0, 0], [0, 0, 0], [0.1, 0, 0]],
        external_forces=[[1, 2, 3], [0, 0, 0], [0, 0, 0], [0, 0, 0]], output_dt=0.01, integrator="dop853",
        rtol=1e-8, atol=1e-9, name="n", description="d"), tmp_path, "run.json")
    assert sc.initial_velocities.shape == (3, 4) and sc.initial_velocities[:, 1].tolist() == [0.1, 0, 0]
    assert sc.external_forces[:, 0].tolist() == [1, 2, 3]
    assert (sc.output_step, sc.integrator, sc.rtol, sc.atol) == (0.01, "dop853", 1e-8, 1e-9)
    assert sc.control is None and sc.control_spec is None
    kw = sc.simulate_kwargs()
    assert kw["W"] is sc.external_forces and kw["output_dt"] == 0.01 and kw["duration"] == 1.0
    assert kw["control"] is None
    with pytest.raises(ValueError):
        sc.external_forces[0, 0] = 5.0  # read-only


def test_inline_structure_needs_no_format_tag(tmp_path):
    d = tbar_dict()
    del d["format"]
    assert scenario_from_dict(run_dict(d), tmp_path, "run.json").structure.alpha == 4


def test_preset_structure_with_params(tmp_path):
    pytest.importorskip("structures.presets")
    sc = scenario_from_dict(run_dict({"preset": "dbar", "params": {"pinned": [0]}}), tmp_path, "run.json")
    assert sc.structure.pinned == (0,) and sc.structure_ref == "preset dbar"


def test_scenario_round_trip(tmp_path):
    s = awkward_structure()
    N0 = np.array(s.N)
    Nd0 = np.zeros_like(N0)
    Nd0[:, 0] = [0.1, 1 / 3, 0]
    sc = Scenario(structure=s, duration=2.5, dt=1 / 1024, integrator="dop853", rtol=1e-9, atol=1e-11,
                  output_dt=0.125, initial_nodes=N0, initial_velocities=Nd0, gravity=np.array([0, -9.81, 0]),
                  external_forces=np.full((3, 5), 0.1), name="rt", description="x")
    save_scenario(sc, tmp_path / "run.json")
    back = load_scenario(tmp_path / "run.json")
    assert_same_structure(s, back.structure)
    for f in ("initial_nodes", "initial_velocities", "gravity", "external_forces"):
        assert getattr(sc, f).tobytes() == getattr(back, f).tobytes(), f
    for f in ("duration", "dt", "integrator", "rtol", "atol", "output_dt", "control", "name", "description"):
        assert getattr(sc, f) == getattr(back, f), f


# ====================================================================== validation: structure files

STRUCTURE_ERRORS = [
    # (id, mutate(d) -> None, exact message after "x.json: ")
    ("unknown member field", lambda d: d["strings"][2].update(stiffnes=5),
     "unknown field 'stiffnes' in strings[2] (known: nodes, stiffness, damping, rest_length)"),
    ("unknown bar field", lambda d: d["bars"][0].update(lenght=2),
     "unknown field 'lenght' in bars[0] (known: nodes, mass, radius)"),
    ("unknown top-level field", lambda d: d.update(colour="red"),
     "unknown field 'colour' (known: format, name, nodes, labels, bars, strings, pinned, node_mass, meta)"),
    ("unknown format", lambda d: d.update(format="tensegrity-structure/9"),
     "unknown format 'tensegrity-structure/9' (expected tensegrity-structure/1)"),
    ("missing format", lambda d: d.pop("format"), "missing field 'format' (expected tensegrity-structure/1)"),
    ("missing nodes", lambda d: d.pop("nodes"), "missing field 'nodes'"),
    ("bar mass a string", lambda d: d["bars"][1].update(mass="heavy"), "bars[1].mass: expected a number, got 'heavy'"),
    ("stiffness a bool", lambda d: d["strings"][0].update(stiffness=True),
     "strings[0].stiffness: expected a number, got true"),
    ("damping null", lambda d: d["strings"][1].update(damping=None), "strings[1].damping: expected a number, got null"),
    ("coordinate a string", lambda d: d["nodes"][1].__setitem__(0, "a"), "nodes[1][0]: expected a number, got 'a'"),
    ("point of 4 coordinates", lambda d: d["nodes"][2].append(0),
     "nodes[2]: expected 2 or 3 coordinates, got 4 (points are listed one per row as [x, y, z])"),
    ("nodes not a list", lambda d: d.update(nodes={"0": [0, 0]}),
     "nodes: expected a list of [x, y, z] points, got an object"),
    ("no nodes", lambda d: d.update(nodes=[], bars=[], strings=[]), "nodes: a structure needs at least one node"),
    ("member as a bare pair", lambda d: d["bars"].__setitem__(0, [0, 2]),
     'bars[0]: expected an object like {"nodes": [0, 1]}, got a list'),
    ("member without nodes", lambda d: d["bars"][1].pop("nodes"), "missing field 'nodes' in bars[1]"),
    ("member of 3 nodes", lambda d: d["strings"][0].update(nodes=[0, 1, 2]),
     "strings[0].nodes: expected 2 node indices, got 3"),
    ("index out of range", lambda d: d["strings"][3].update(nodes=[3, 4]),
     "strings[3].nodes[1]: node index 4 is out of range (the structure has 4 nodes: indices 0..3, n1..n4)"),
    ("negative index", lambda d: d["bars"][0].update(nodes=[-1, 2]),
     "bars[0].nodes[0]: node index -1 is out of range (the structure has 4 nodes: indices 0..3, n1..n4)"),
    ("fractional index", lambda d: d["bars"][0].update(nodes=[0, 1.5]),
     "bars[0].nodes[1]: expected a node index (a whole number), got 1.5"),
    ("member joins a node to itself", lambda d: d["strings"][1].update(nodes=[2, 2]),
     "strings[1].nodes: joins node index 2 (n3) to itself"),
    ("duplicate strings", lambda d: d["strings"][3].update(nodes=[1, 0]),
     "strings[3]: duplicates strings[0] (both join nodes 0 and 1)"),
    ("duplicate bars", lambda d: d["bars"].append({"nodes": [2, 0]}),
     "bars[2]: duplicates bars[0] (both join nodes 0 and 2)"),
    ("zero-length bar", lambda d: d["nodes"].__setitem__(2, [-1, 0, 0]), "bars[0]: zero length: nodes 0 and 2 coincide"),
    ("negative stiffness", lambda d: d["strings"][3].update(stiffness=-5.0),
     "strings[3].stiffness: must not be negative, got -5.0"),
    ("negative damping", lambda d: d["strings"][2].update(damping=-0.1),
     "strings[2].damping: must not be negative, got -0.1"),
    ("negative rest length", lambda d: d["strings"][3].update(rest_length=-1),
     "strings[3].rest_length: must not be negative, got -1.0"),
    ("negative bar mass", lambda d: d["bars"][1].update(mass=-1), "bars[1].mass: must not be negative, got -1.0"),
    ("zero bar mass", lambda d: d["bars"][0].update(mass=0), "bars[0].mass: must be positive"),
    ("negative radius", lambda d: d["bars"][1].update(radius=-0.5), "bars[1].radius: must not be negative, got -0.5"),
    ("free node with no mass", lambda d: (d["nodes"].append([5, 5, 0]), d["strings"].append({"nodes": [4, 0]})),
     "nodes[4]: free node with no mass: it belongs to no bar; pin it or give it a node_mass"),
    ("pin out of range", lambda d: d.update(pinned=[0, 9]),
     "pinned[1]: node index 9 is out of range (the structure has 4 nodes: indices 0..3, n1..n4)"),
    ("pinned twice", lambda d: d.update(pinned=[0, 2, 0]), "pinned[2]: node index 0 (n1) is pinned twice (also pinned[0])"),
    ("pin not an index", lambda d: d.update(pinned=["n1"]),
     "pinned[0]: expected a node index (a whole number), got 'n1'"),
    ("node_mass as a map", lambda d: d.update(node_mass={"3": 0.5}),
     'node_mass: expected a list of {"node": i, "mass": m} objects, got an object'),
    ("node_mass twice", lambda d: d.update(node_mass=[{"node": 1, "mass": 1}, {"node": 1, "mass": 2}]),
     "node_mass[1].node: node index 1 (n2) already has a mass (node_mass[0])"),
    ("node_mass negative", lambda d: d.update(node_mass=[{"node": 1, "mass": -0.5}]),
     "node_mass[0].mass: must not be negative, got -0.5"),
    ("node_mass out of range", lambda d: d.update(node_mass=[{"node": 7, "mass": 1}]),
     "node_mass[0].node: node index 7 is out of range (the structure has 4 nodes: indices 0..3, n1..n4)"),
    ("node_mass unknown field", lambda d: d.update(node_mass=[{"node": 1, "kg": 1}]),
     "unknown field 'kg' in node_mass[0] (known: node, mass)"),
    ("labels count", lambda d: d.update(labels=["a", "b"]), "labels: expected 4 labels (one per node), got 2"),
    ("label not a string", lambda d: d.update(labels=["a", "b", 3, "d"]), "labels[2]: expected a string, got 3"),
    ("name not a string", lambda d: d.update(name=7), "name: expected a string, got 7"),
    ("meta not an object", lambda d: d.update(meta=[1]), "meta: expected an object, got a list"),
]


@pytest.mark.parametrize("mutate, expected", [c[1:] for c in STRUCTURE_ERRORS], ids=[c[0] for c in STRUCTURE_ERRORS])
def test_structure_validation_messages(tmp_path, mutate, expected):
    d = tbar_dict()
    mutate(d)
    path = write(tmp_path / "x.json", d)
    assert load_error(path, load_structure) == f"{path}: {expected}"


def test_message_names_the_file_as_given(tmp_path, monkeypatch):
    d = tbar_dict()
    d["strings"][3]["stiffness"] = -5.0
    write(tmp_path / "tbar.json", d)
    monkeypatch.chdir(tmp_path)
    assert load_error(Path("tbar.json")) == "tbar.json: strings[3].stiffness: must not be negative, got -5.0"


def test_dict_source_defaults_to_dict_marker():
    with pytest.raises(StructureError, match=r"^<dict>: missing field 'nodes'$"):
        structure_from_dict({"format": "tensegrity-structure/1"})


@pytest.mark.parametrize("text, expected", [
    ('{"format": "tensegrity-structure/1", "nodes": [[0, 0], [1, 0]], "bars": [{"nodes": [0, 1]}], '
     '"strings": [{"nodes": [0, 1], "damping": NaN}]}',
     "strings[0].damping: must be a finite number, got NaN"),
    ('{"format": "tensegrity-structure/1", "nodes": [[0, 0], [Infinity, 0]], "bars": [{"nodes": [0, 1]}]}',
     "nodes[1][0]: must be a finite number, got Infinity"),
    ('{"format": "tensegrity-structure/1", "nodes": [[0, 0], [1, 0]], "bars": [{"nodes": [0, 1], '
     '"mass": -Infinity}]}', "bars[0].mass: must be a finite number, got -Infinity"),
    ('{"format": "tensegrity-structure/1", "nodes": [[0, 0], [1, 0]], "bars": [{"nodes": [0, 1]}], '
     '"meta": {"x": [1, NaN]}}', "meta.x[1]: must be a finite number, got NaN (JSON files may not hold NaN or Infinity)"),
])
def test_nan_and_infinity_are_rejected(tmp_path, text, expected):
    path = write(tmp_path / "x.json", text)
    assert load_error(path) == f"{path}: {expected}"


def test_invalid_json_reports_line_and_column(tmp_path):
    path = write(tmp_path / "x.json", '{\n  "format": "tensegrity-structure/1",\n  "nodes": [[0, 0],\n}\n')
    assert load_error(path) == f"{path}: invalid JSON at line 4, column 1: Expecting value"


def test_duplicate_json_key(tmp_path):
    path = write(tmp_path / "x.json", '{"format": "tensegrity-structure/1", "nodes": [[0, 0]], "nodes": [[1, 0]]}')
    assert load_error(path) == f"{path}: invalid JSON: key 'nodes' appears twice in one object"


def test_missing_file_and_folder(tmp_path):
    assert load_error(tmp_path / "nope.json") == f"{tmp_path / 'nope.json'}: file not found"
    assert load_error(tmp_path) == f"{tmp_path}: is a folder, not a file"


def test_not_utf8(tmp_path):
    path = tmp_path / "x.json"
    path.write_bytes(b'{"name": "\xff"}')
    assert load_error(path).startswith(f"{path}: not UTF-8 text (invalid start byte at byte 10)")


def test_top_level_not_an_object(tmp_path):
    path = write(tmp_path / "x.json", [1, 2])
    assert load_error(path) == f"{path}: expected a JSON object at the top level, got a list"
    assert load_error(path, load_structure) == f"{path}: expected a JSON object at the top level, got a list"


def test_load_any_dispatches_on_the_format_tag(tmp_path):
    assert isinstance(load_any(ASSETS / "tbar.json"), Structure)
    assert isinstance(load_any(ASSETS / "tbar_free.json"), Scenario)
    path = write(tmp_path / "x.json", {"format": "tensegrity-movie/1"})
    assert load_error(path) == (f"{path}: unknown format 'tensegrity-movie/1' "
                                "(expected tensegrity-structure/1 or tensegrity-scenario/1)")
    path = write(tmp_path / "y.json", {"nodes": []})
    assert load_error(path) == (f"{path}: missing field 'format' "
                                "(expected tensegrity-structure/1 or tensegrity-scenario/1)")


def test_wrong_kind_of_file(tmp_path):
    assert load_error(ASSETS / "tbar_free.json", load_structure) == (
        f"{ASSETS / 'tbar_free.json'}: format: this is a scenario file (tensegrity-scenario/1), "
        "expected a structure (tensegrity-structure/1)")
    assert load_error(ASSETS / "tbar.json", load_scenario) == (
        f"{ASSETS / 'tbar.json'}: format: this is a structure file (tensegrity-structure/1), "
        "expected a scenario (tensegrity-scenario/1)")


# ====================================================================== validation: scenario files

def pinned_tbar() -> dict:
    d = tbar_dict()
    d["pinned"] = [0, 2]
    return d


FREE_N0 = [[-1, 0, 0], [-0.5, -1, 0], [1, 0, 0], [-0.5, 1, 0]]

SCENARIO_ERRORS = [
    ("initial_nodes rows", run_dict(initial_nodes=FREE_N0[:3]), "initial_nodes: expected 4 rows (one per node), got 3"),
    ("initial_velocities rows", run_dict(initial_velocities=[[0, 0, 0]] * 5),
     "initial_velocities: expected 4 rows (one per node), got 5"),
    ("external_forces entry", run_dict(external_forces=[[0, 0, 0], [0, "x", 0], [0, 0, 0], [0, 0, 0]]),
     "external_forces[1][1]: expected a number, got 'x'"),
    ("velocity of a pinned node", run_dict(pinned_tbar(), initial_velocities=[[0, 0, 0], [0, 0, 0], [0, 0.1, 0],
                                                                              [0, 0, 0]]),
     "initial_velocities[2]: node index 2 (n3) is pinned but given a velocity [0.0, 0.1, 0.0]"),
    ("initial_nodes moving a pinned node",
     run_dict(pinned_tbar(), initial_nodes=[[-1.1, 0, 0], [0, -1, 0], [0.9, 0, 0], [0, 1, 0]]),
     "initial_nodes[0]: node index 0 (n1) is pinned at [-1.0, 0.0, 0.0] but moved to [-1.1, 0.0, 0.0]"),
    ("initial_nodes stretching a bar", run_dict(initial_nodes=[[-1, 0, 0], [0, -1, 0], [1, 0, 0], [0, 2, 0]]),
     "initial_nodes: bars[1] (nodes 1-3) has length 2.0 m in the structure but 3.0 m here; bars are rigid"),
    ("missing duration", {"format": "tensegrity-scenario/1", "structure": "tbar.json"}, "missing field 'duration'"),
    ("missing structure", {"format": "tensegrity-scenario/1", "duration": 1}, "missing field 'structure'"),
    ("zero duration", run_dict(duration=0), "duration: must be positive, got 0.0 s"),
    ("duration a string", run_dict(duration="5 s"), "duration: expected a number, got '5 s'"),
    ("negative dt", run_dict(dt=-0.001), "dt: must be positive, got -0.001 s"),
    ("dt beyond duration", run_dict(duration=0.1, dt=0.5), "dt: must not exceed duration (0.1 s), got 0.5 s"),
    ("unknown integrator", run_dict(integrator="euler"), "integrator: unknown integrator 'euler' (known: rk4, dop853)"),
    ("rtol zero", run_dict(integrator="dop853", rtol=0), "rtol: must be positive, got 0.0"),
    ("output_dt beyond duration", run_dict(output_dt=2.0), "output_dt: must not exceed duration (1.0 s), got 2.0 s"),
    ("output_dt not a multiple of dt", run_dict(output_dt=0.0015),
     "output_dt: must be a whole multiple of dt (0.001 s) for rk4, got 0.0015 s"),
    ("gravity of 2 components", run_dict(gravity=[0, -9.81]), "gravity: expected 3 components [x, y, z], got 2"),
    ("gravity NaN", run_dict(gravity=[0, float("nan"), 0]), "gravity[1]: must be a finite number, got NaN"),
    ("unknown top-level field", run_dict(steps=100),
     "unknown field 'steps' (known: format, name, description, structure, initial_nodes, initial_velocities, "
     "gravity, external_forces, duration, dt, integrator, rtol, atol, output_dt, control, clearance, camera)"),
    ("unknown format", run_dict(format="tensegrity-scenario/2"),
     "unknown format 'tensegrity-scenario/2' (expected tensegrity-scenario/1)"),
    ("control with NaN", run_dict(control={"gain": float("inf")}),
     "control.gain: must be a finite number, got Infinity (JSON files may not hold NaN or Infinity)"),
    ("description not a string", run_dict(description=["a"]), "description: expected a string, got a list"),
    ("structure a number", run_dict(structure=3),
     'structure: expected a file path, a structure object or {"preset": NAME}, got 3'),
    ("inline structure error", run_dict({"nodes": [[0, 0], [1, 0]], "bars": [{"nodes": [0, 1], "mass": "x"}]}),
     "structure: bars[0].mass: expected a number, got 'x'"),
    ("inline unknown field", run_dict({"nodes": [[0, 0], [1, 0]], "bars": [{"nodes": [0, 1]}], "pins": []}),
     "structure: unknown field 'pins' (known: format, name, nodes, labels, bars, strings, pinned, node_mass, meta)"),
    ("preset with unknown field", run_dict({"preset": "tbar", "parms": {}}),
     "unknown field 'parms' in structure (known: preset, params)"),
]


@pytest.mark.parametrize("d, expected", [c[1:] for c in SCENARIO_ERRORS], ids=[c[0] for c in SCENARIO_ERRORS])
def test_scenario_validation_messages(tmp_path, d, expected):
    write(tmp_path / "tbar.json", tbar_dict())
    path = write(tmp_path / "run.json", d)
    assert load_error(path, load_scenario) == f"{path}: {expected}"


def test_referenced_structure_errors_name_both_files(tmp_path):
    bad = tbar_dict()
    bad["strings"][3]["stiffness"] = -5.0
    write(tmp_path / "tbar.json", bad)
    path = write(tmp_path / "run.json", run_dict("tbar.json"))
    assert load_error(path) == (f"{path}: structure: {tmp_path / 'tbar.json'}: "
                                "strings[3].stiffness: must not be negative, got -5.0")
    path = write(tmp_path / "run2.json", run_dict("missing.json"))
    assert load_error(path) == f"{path}: structure: {tmp_path / 'missing.json'}: file not found"


def test_preset_errors_in_scenarios(tmp_path):
    presets = pytest.importorskip("structures.presets")
    known = ", ".join(p["name"] for p in presets.describe())
    path = write(tmp_path / "run.json", run_dict({"preset": "tbarr"}))
    assert load_error(path) == f"{path}: structure: preset: unknown preset 'tbarr' (known: {known})"
    path = write(tmp_path / "run2.json", run_dict({"preset": "tbar", "params": {"dim": 7}}))
    message = load_error(path)
    assert message.startswith(f"{path}: structure: ") and "dim" in message


def test_scenario_built_in_python_is_validated_too():
    s = structure_from_dict(tbar_dict())
    with pytest.raises(StructureError, match=r"^<scenario>: dt: must not exceed duration \(0\.1 s\), got 1\.0 s$"):
        Scenario(structure=s, duration=0.1, dt=1.0)
    with pytest.raises(StructureError, match=r"^<scenario>: initial_nodes: expected a \(3, 4\) matrix"):
        Scenario(structure=s, duration=1.0, initial_nodes=np.zeros((4, 3)))
    sc = Scenario(structure=s, duration=1.0)
    assert sc.replace(duration=2.0).duration == 2.0
    with pytest.raises(StructureError, match="integrator: unknown integrator 'euler'"):
        sc.replace(integrator="euler")



def test_pinned_velocity_round_off_is_zeroed_and_a_real_velocity_refused(tmp_path):
    """A pinned node's 1e-17 m/s (round-off of a user's own projection) is accepted and zeroed; the bound is
    1e-12 of the scenario's velocity scale max(1 m/s, max |v|), and anything above it is refused."""
    write(tmp_path / "tbar.json", pinned_tbar())
    v = [[0, 0, 0], [0.3, 0, 0], [1e-17, -1e-17, 0], [0, 0, 0]]  # node 2 is pinned
    sc = load_scenario(write(tmp_path / "run.json", run_dict(initial_velocities=v)))
    assert sc.initial_velocities[:, 2].tolist() == [0.0, 0.0, 0.0]
    assert sc.initial_velocities[0, 1] == 0.3  # the free nodes' velocities are kept
    # relative to the scale: with a 5e3 m/s node, 4e-9 m/s (< 1e-12 * 5e3 = 5e-9) is round-off too
    fast = [[0, 0, 0], [5e3, 0, 0], [0, 4e-9, 0], [0, 0, 0]]
    assert not load_scenario(write(tmp_path / "fast.json", run_dict(initial_velocities=fast))) \
        .initial_velocities[:, 2].any()
    # ... but 2e-12 m/s at the 1 m/s scale is a velocity, refused with the message it always had
    slow = [[0, 0, 0], [0.3, 0, 0], [0, 2e-12, 0], [0, 0, 0]]
    path = write(tmp_path / "slow.json", run_dict(initial_velocities=slow))
    assert load_error(path, load_scenario) == \
        f"{path}: initial_velocities[2]: node index 2 (n3) is pinned but given a velocity [0.0, 2e-12, 0.0]"
    # built in Python, the same: zeroed on construction and on replace
    s = structure_from_dict(pinned_tbar())
    V = np.zeros((3, 4))
    V[1, 0] = -3e-17
    sc = Scenario(structure=s, duration=1.0, initial_velocities=V)
    assert not sc.initial_velocities.any() and V[1, 0] == -3e-17  # the caller's array is not touched
    assert not sc.replace(duration=2.0, initial_velocities=V).initial_velocities.any()
    with pytest.raises(StructureError, match=r"initial_velocities\[0\]: node index 0 \(n1\) is pinned but given a velocity"):
        sc.replace(initial_velocities=np.full((3, 4), 1e-3))


NODE_MASS_ERRORS = [
    ("negative", [0.0, -0.5, 0.0, 0.0], "node_mass[1]: must not be negative, got -0.5"),
    ("NaN", [0.0, 0.0, np.nan, 0.0], "node_mass[2]: must be a finite number, got nan"),
    ("infinite", [np.inf, 0.0, 0.0, 0.0], "node_mass[0]: must be a finite number, got inf"),
    ("too short", [1.0, 1.0, 1.0], "node_mass: expected 4 values"),
    ("too long", [1.0] * 5, "node_mass: expected 4 values"),
    ("a matrix", [[1.0, 1.0], [1.0, 1.0]], "node_mass: expected"),
    ("text", "heavy", "node_mass: expected numbers, got 'heavy'"),
    ("an object", {"n1": 1.0}, "node_mass: expected numbers, got dict"),
]


@pytest.mark.parametrize("value, expected", [c[1:] for c in NODE_MASS_ERRORS], ids=[c[0] for c in NODE_MASS_ERRORS])
def test_node_mass_is_validated_in_the_model(value, expected):
    """Structure.build and Structure.replace both refuse bad node masses naming node_mass (a (2, 2)
    matrix was flattened into 4 masses by replace, text raised a bare ValueError)."""
    s = structure_from_dict(tbar_dict())
    with pytest.raises(StructureError, match="^" + re.escape(expected)):
        Structure.build(s.N, s.bars, s.strings, node_mass=value)
    with pytest.raises(StructureError, match="^" + re.escape(expected)):
        s.replace(node_mass=value)


@pytest.mark.parametrize("mass, expected", [
    (True, "node_mass[0].mass: expected a number, got true"),
    ("0.5", "node_mass[0].mass: expected a number, got '0.5'"),
    (None, "node_mass[0].mass: expected a number, got null"),
    (1e400, "node_mass[0].mass: must be a finite number"),
])
def test_node_mass_is_validated_in_files(tmp_path, mass, expected):
    d = tbar_dict()
    d["node_mass"] = [{"node": 1, "mass": mass}]
    path = tmp_path / "s.json"
    path.write_text(json.dumps(d).replace("Infinity", "1e400"))
    assert load_error(path).startswith(f"{path}: {expected}")


def test_from_matrices_is_the_member_lists_of_cb_and_cs():
    """Structure.from_matrices reads Cb, Cs (one -1 and one +1 a row) into the member lists, and refuses
    rows that are not incidence rows or have the wrong width, naming the row."""
    s = structure_from_dict(tbar_dict())
    Cb = np.array([[-1, 0, 1, 0], [0, -1, 0, 1]])  # Sec. 2.8: b1 = n3 - n1, b2 = n4 - n2
    Cs = np.array([[-1, 1, 0, 0], [0, -1, 1, 0], [0, 0, -1, 1], [1, 0, 0, -1]])
    m = Structure.from_matrices(s.N, Cb, Cs, rest_length=s.rest_length)
    assert m.bars.tolist() == [[0, 2], [1, 3]] and m.strings.tolist() == [[0, 1], [1, 2], [2, 3], [3, 0]]
    np.testing.assert_array_equal(m.Cb, Cb)
    np.testing.assert_array_equal(m.Cs, Cs)
    np.testing.assert_array_equal(m.rest_length, s.rest_length)
    with pytest.raises(StructureError, match=r"^Cs\[1\]: each row needs exactly one -1 and one \+1$"):
        Structure.from_matrices(s.N, Cb, [[-1, 1, 0, 0], [0, 1, 1, 0]])
    with pytest.raises(StructureError, match=r"^Cb\[0\]: each row needs"):
        Structure.from_matrices(s.N, [[-1, 0, 2, 0]], Cs)
    with pytest.raises(StructureError, match=r"^Cb: expected 4 columns"):
        Structure.from_matrices(s.N, np.zeros((2, 3)), Cs)
    assert Structure.from_matrices(s.N, Cb, np.zeros((0, 4))).alpha == 0


# ====================================================================== atomic writes

def test_save_leaves_no_temporary_files(tmp_path):
    save_structure(structure_from_dict(tbar_dict()), tmp_path / "t.json")
    save_structure(structure_from_dict(tbar_dict()), tmp_path / "t.json")  # overwrite
    assert os.listdir(tmp_path) == ["t.json"]


def test_failed_serialization_leaves_the_old_file_untouched(tmp_path):
    path = tmp_path / "t.json"
    path.write_text("old content")
    s = structure_from_dict(tbar_dict()).replace(meta={"bad": object()})
    with pytest.raises(StructureError) as info:
        save_structure(s, path)
    assert str(info.value) == f"{path}: meta.bad: cannot be written to JSON (type object)"
    assert path.read_text() == "old content"
    assert os.listdir(tmp_path) == ["t.json"]


def test_failed_rename_leaves_the_old_file_and_no_temporary(tmp_path, monkeypatch):
    path = tmp_path / "t.json"
    path.write_text("old content")

    def broken_replace(src, dst):
        raise PermissionError(13, "Permission denied")

    monkeypatch.setattr(formats.os, "replace", broken_replace)
    with pytest.raises(StructureError) as info:
        save_structure(structure_from_dict(tbar_dict()), path)
    assert str(info.value) == f"{path}: cannot write (Permission denied)"
    assert path.read_text() == "old content"
    assert os.listdir(tmp_path) == ["t.json"]


def test_interrupted_write_leaves_no_temporary(tmp_path, monkeypatch):
    path = tmp_path / "run.json"
    path.write_text("old content")

    def interrupted(fd):
        raise KeyboardInterrupt

    monkeypatch.setattr(formats.os, "fsync", interrupted)
    sc = Scenario(structure=structure_from_dict(tbar_dict()), duration=1.0)
    with pytest.raises(KeyboardInterrupt):
        save_scenario(sc, path)
    assert path.read_text() == "old content"
    assert os.listdir(tmp_path) == ["run.json"]


def test_write_into_missing_folder(tmp_path):
    path = tmp_path / "no" / "t.json"
    with pytest.raises(StructureError) as info:
        save_structure(structure_from_dict(tbar_dict()), path)
    assert str(info.value) == f"{path}: cannot write: folder {str(tmp_path / 'no')!r} does not exist"


def test_overwrite_keeps_permissions(tmp_path):
    path = tmp_path / "t.json"
    path.write_text("{}")
    path.chmod(0o640)
    save_structure(structure_from_dict(tbar_dict()), path)
    assert stat.S_IMODE(path.stat().st_mode) == 0o640
    assert load_structure(path).name == "T-bar"


def test_structure_to_dict_is_plain_json():
    d = structure_to_dict(awkward_structure())
    assert json.loads(json.dumps(d, allow_nan=False)) == d
    assert copy.deepcopy(d) == d
