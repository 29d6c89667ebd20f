"""One numbering in every face a person reads: the thesis's 1-based labels (n3, s2) in `tensegrity check`,
`info` and `simulate`; files (and --json output) stay 0-based."""

import json
import math
import re
from pathlib import Path

import pytest

from studio.cli import main

ASSETS = Path(__file__).resolve().parents[1] / "assets"
#: the D-bar of Sec. 2.9 by hand, thesis labels: n1 (-1, 0), n2 (0, -1), n3 (1, 0), n4 (0, 1)
DBAR = {"n1": (-1.0, 0.0), "n2": (0.0, -1.0), "n3": (1.0, 0.0), "n4": (0.0, 1.0)}


def _run(capsys, *argv):
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def _dbar_scenario(tmp_path, params: dict) -> Path:
    d = json.loads((ASSETS / "dbar_control.json").read_text())
    d["structure"]["params"] = params
    path = tmp_path / "dbar.json"
    path.write_text(json.dumps(d))
    return path


def _no_bare_indices(text: str) -> None:
    assert not re.search(r"\bnodes? \d", text), text
    assert not re.search(r"\bstrings? \d", text), text


def test_check_dbar_control_names_strings_by_label(capsys):
    code, out, _ = _run(capsys, "check", ASSETS / "dbar_control.json")
    assert code == 0
    stresses = out.split("self-stresses (gamma causing no motion): ")[1].splitlines()
    count = int(stresses[0])
    assert count == 2
    for line in stresses[1:1 + count]:  # each self-stress names its strings s1 .. s4 (the D-bar's 4 strings)
        names = re.findall(r"\bs(\d+) [+-]", line)
        assert names and all(1 <= int(j) <= 4 for j in names), line
        assert "s1 +1" in line or "s3 +1" in line or "s4 +1" in line  # scaled to a largest entry of 1
    _no_bare_indices(out)


def test_check_names_rows_and_anchor_strings_by_the_same_labels(tmp_path, capsys):
    """The D-bar with n1 pinned and no extra strings: the objective on file node 2 is n3 in every line, and
    the anchor strings' nodes are labels whose hand-placed positions fit the anchors offered."""
    path = _dbar_scenario(tmp_path, {"pinned": [0]})
    code, out, _ = _run(capsys, "check", path)
    assert code == 1
    assert "rows that cannot be met: y(n3)" in out  # objective nodes [2] -> n3
    found = re.findall(r"a string from (n\d) to an anchor at \(([-\d.e]+), ([-\d.e]+), ([-\d.e]+)\)", out)
    assert found, out
    for label, *_ in found:
        assert label in ("n2", "n3", "n4")  # n1 is pinned: never the free end of a suggested string
    _no_bare_indices(out)
    # --json stays 0-based, as the files are, and says the label beside it
    _, js, _ = _run(capsys, "check", path, "--json")
    d = json.loads(js)
    first = d["anchor_suggestions"][0][0]
    assert f"n{first['node'] + 1}" == first["label"] == found[0][0]


def test_check_suggested_strings_join_the_labelled_nodes(tmp_path, capsys):
    """With Sec. 3.8's anchors n5 (2, -1) and n6 (2, 1) but not its strings, check suggests node pairs; each
    printed length is the distance between the nodes its labels name in the thesis's numbering."""
    path = _dbar_scenario(tmp_path, {"pinned": [0], "anchors": [[2, -1], [2, 1]]})
    code, out, _ = _run(capsys, "check", path)
    assert code == 1
    nodes = DBAR | {"n5": (2.0, -1.0), "n6": (2.0, 1.0)}
    pairs = re.findall(r"add string (n\d)-(n\d) \(length ([\d.e+-]+) m\)", out)
    assert pairs, out
    for a, b, length in pairs:
        assert float(length) == pytest.approx(math.dist(nodes[a], nodes[b]), rel=5e-3), (a, b, length)
    _no_bare_indices(out)


def test_info_names_pinned_nodes_by_label(capsys):
    code, out, _ = _run(capsys, "info", ASSETS / "dbar_control.json")
    assert code == 0
    # n1 pinned, and the anchors (file nodes 4 and 5) are n5 and n6
    assert re.search(r"^pinned:\s+3 \(n1, n5, n6\)$", out, re.M), out
    _, js, _ = _run(capsys, "info", ASSETS / "dbar_control.json", "--json")
    assert json.loads(js)["pinned_nodes"] == [0, 4, 5]  # machine output stays 0-based


def test_simulate_names_objective_nodes_by_label(tmp_path, capsys):
    code, out, _ = _run(capsys, "simulate", ASSETS / "tbar_control.json", "--out", tmp_path / "run",
                        "--duration", "0.5", "--quiet")
    assert code == 0
    # the file's objective is on nodes [0, 1]: n1 and n2; the first objective is objective 1
    assert re.search(r"objective 1 \(position xy of n1, n2\): final error", out), out
    _no_bare_indices(out)


def test_readme_says_files_are_0_based():
    text = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    assert re.search(r"0-based", text) and re.search(r"1-based", text)
