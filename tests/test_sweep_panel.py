"""The studio's sweep board without a browser (studio.sweepboard, studio.panels.sweep): a results folder read
or refused in one line naming it, values mapped onto the board (linear and logarithmic axes, colours by
status, the Pareto front), a click's ray picking a point through the design's one scene-wide click handler,
the picked case loaded into the session (undoable) and a case that no longer builds said in one line.
(tests/browser/test_sweep_browser.py drives the same through real Chromium.)"""

from __future__ import annotations

import json
import shutil
import types
from pathlib import Path

import numpy as np
import pytest

from helpers import assert_user_error, run
from structures import presets
from structures.export.colors import colormap
from structures.model import StructureError
from structures.sweep import run_serial, sweep_from_dict
from studio import sweepboard as sb
from studio.panels import Context
from studio.panels import sweep as panel_mod
from tests.browser.conftest import wait_until  # polls a condition; its timeout only bounds a hang
from tests.conftest import recording_session

ASSETS = Path(__file__).resolve().parent.parent / "assets"
#: the sweep's cases in order (grid, theta fastest): psi -1 is refused by the scenario's parser (a failed row)
CASES = [(-1.0, 1.0), (-1.0, 3.0), (2.0, 1.0), (2.0, 3.0), (4.0, 1.0), (4.0, 3.0)]


def tiny_sweep() -> dict:
    """The T-bar's position control (Sec. 3.7), 0.3 s a case, psi x theta on a 3 x 2 grid."""
    base = json.loads((ASSETS / "tbar_control.json").read_text())
    base["duration"] = 0.3
    return {"format": "tensegrity-sweep/1", "name": "tiny T-bar", "scenario": base,
            "parameters": [{"name": "psi", "path": "control.objectives[0].psi", "values": [-1.0, 2.0, 4.0]},
                           {"name": "theta", "path": "control.objectives[0].theta", "values": [1.0, 3.0]}]}


def make_folder(out: Path) -> Path:
    """A results folder as ``tensegrity sweep tiny.json --out OUT`` writes it."""
    run_serial(sweep_from_dict(tiny_sweep()), out)
    return out


@pytest.fixture(scope="module")
def folder(tmp_path_factory) -> Path:
    return make_folder(tmp_path_factory.mktemp("sweep") / "out")


@pytest.fixture
def data(folder) -> sb.SweepData:
    return sb.load_folder(folder)


# ====================================================================== reading a folder

def test_a_results_folder_is_read_in_case_order(data):
    assert data.source == "results.parquet"
    assert [(r["psi"], r["theta"]) for r in data.rows] == CASES
    assert [r["status"] for r in data.rows] == ["failed", "failed", "ok", "ok", "ok", "ok"]
    assert sb.status_counts(data.rows) == "ok 4 · failed 2 · diverged 0"


def test_an_unfinished_sweep_is_read_from_its_parts(folder, tmp_path):
    copy = tmp_path / "running"
    shutil.copytree(folder, copy)
    (copy / "results.parquet").unlink()
    d = sb.load_folder(copy)
    assert d.source == "parts/"
    assert [(r["psi"], r["theta"]) for r in d.rows] == CASES


def test_an_interrupted_sweep_says_how_many_of_its_cases_were_recorded(folder, data, tmp_path):
    from structures.sweep import results

    assert sb.recorded(data) == "6 cases (results.parquet)"  # all of them: nothing to finish
    cut = tmp_path / "interrupted"  # as a sweep killed after four cases leaves it: parts/, no results.parquet
    cut.mkdir()
    shutil.copy(folder / "sweep.json", cut / "sweep.json")
    results.write_part(cut, list(data.rows[:4]), results.schema(data.sweep))
    d = sb.load_folder(cut)
    assert sb.recorded(d) == ("4 of 6 cases recorded (interrupted or still running: run the same sweep command "
                              "again to finish)")
    assert sb.readout(d, d.rows[3]).startswith("**case 4 of 6** · ok")  # of the sweep's cases, not of the rows


def test_a_message_is_not_prefixed_by_the_status_it_repeats(data):
    row = {**data.rows[2], "status": "diverged", "message": "diverged: bar-length constraint violation blew up"}
    assert sb.message_text(row) == "bar-length constraint violation blew up"
    text = sb.readout(data, row)
    assert "**case 3 of 6** · diverged\nmessage: bar-length constraint violation blew up\n" in text
    failed = sb.readout(data, data.rows[0])  # a message that does not begin with its status stays whole
    assert "message: case 1: control.objectives[0].psi: must be positive" in failed


def _other_sweeps_results(folder: Path, tmp_path: Path) -> Path:
    """sweep.json of the tiny sweep beside the results of a sweep with another parameter name."""
    other = tiny_sweep()
    other["parameters"] = [{"name": "gain", "path": "control.objectives[0].psi", "values": [2.0]}]
    out = tmp_path / "mixed"
    run_serial(sweep_from_dict(other), out)
    shutil.copy(folder / "sweep.json", out / "sweep.json")
    return out


def _garbage_results(folder: Path, tmp_path: Path) -> Path:
    out = tmp_path / "garbage"
    out.mkdir()
    shutil.copy(folder / "sweep.json", out / "sweep.json")
    (out / "results.parquet").write_bytes(b"PAR1 this is not a parquet file")
    return out


def _no_results(folder: Path, tmp_path: Path) -> Path:
    out = tmp_path / "empty"
    out.mkdir()
    shutil.copy(folder / "sweep.json", out / "sweep.json")
    return out


def _no_sweep_file(folder: Path, tmp_path: Path) -> Path:
    out = tmp_path / "bare"
    out.mkdir()
    shutil.copy(folder / "results.parquet", out / "results.parquet")
    return out


def _a_file(folder: Path, tmp_path: Path) -> Path:
    return folder / "results.csv"


@pytest.mark.parametrize("make, problem", [
    (lambda f, t: t / "missing", "no such folder"),
    (_a_file, "not a folder"),
    (_no_sweep_file, "no sweep.json in it"),
    (_no_results, "no results in it yet"),
    (_garbage_results, "cannot read the results"),
    (_other_sweeps_results, "results.parquet is not this sweep's table (no column psi, theta)"),
])
def test_a_folder_without_a_sweeps_results_is_refused_in_one_line(folder, tmp_path, capsys, make, problem):
    bad = make(folder, tmp_path)
    with pytest.raises(StructureError) as err:
        sb.load_folder(bad)
    assert problem in str(err.value) and "\n" not in str(err.value)
    code, _, stderr = run(capsys, "studio", "--port", "0", "--workspace", tmp_path / "ws", "--sweep", bad)
    assert_user_error(code, stderr, str(bad), problem)  # refused before the studio listens


# ====================================================================== the board's mapping

def test_values_map_linearly_onto_the_board_with_status_colours(data):
    board = sb.layout(data, "psi", "theta")
    assert board.rows == (0, 1, 2, 3, 4, 5) and board.dropped == 0
    # psi over [-1, 4] and theta over [1, 3] onto [PAD, 1 - PAD] = [0.05, 0.95]: -1 -> 0.05, 2 -> 0.59, 4 -> 0.95
    np.testing.assert_allclose(board.uv[:, 0], [0.05, 0.05, 0.59, 0.59, 0.95, 0.95], rtol=0, atol=1e-12)
    np.testing.assert_allclose(board.uv[:, 1], [0.05, 0.95] * 3, rtol=0, atol=1e-12)
    grey, blue = (127, 127, 127), (31, 119, 180)
    assert [tuple(c) for c in board.colors] == [grey, grey, blue, blue, blue, blue]
    assert [t for _, t in board.x.ticks] == ["-1", "0", "1", "2", "3", "4"]
    assert board.titles == ("psi (control.objectives[0].psi)", "theta (control.objectives[0].theta)")


def test_rows_without_the_figures_are_left_out_and_said(data):
    board = sb.layout(data, "psi", "final_error_m")
    assert board.rows == (2, 3, 4, 5) and board.dropped == 2  # the failed cases have no final error
    assert board.titles[1] == "final error (m)"
    with pytest.raises(StructureError, match="no case has both"):
        sb.layout(sb.SweepData(data.folder, data.sweep, data.rows[:2], "results.parquet"), "psi", "final_error_m")


def test_a_metric_colours_the_points_from_purple_to_yellow(data):
    board = sb.layout(data, "psi", "theta", "peak_tension_n")
    purple, yellow, grey = (68, 1, 84), (253, 231, 37), sb.NO_FIGURE
    tension = [data.rows[i]["peak_tension_n"] for i in board.rows]
    low, high = min(t for t in tension if t is not None), max(t for t in tension if t is not None)
    expected = [grey if t is None else purple if t == low else yellow if t == high else None for t in tension]
    assert [tuple(c) for c in board.colors] == expected
    assert "peak tension (N) from" in board.legend


def test_a_metric_spanning_decades_is_coloured_on_a_log_scale(data):
    rows = tuple({**data.rows[2], "case": k, "final_error_m": e} for k, e in enumerate([1e-4, 1e-2, 1.0]))
    board = sb.layout(sb.SweepData(data.folder, data.sweep, rows, "results.parquet"), "psi", "theta",
                      "final_error_m")
    # 1e-4, 1e-2, 1 are 0, 1/2, 1 of the way in log10: viridis's two ends and its middle
    assert np.array_equal(board.colors, colormap(np.array([0.0, 0.5, 1.0])))
    assert "log scale" in board.legend


def test_the_pareto_front_is_the_rows_no_other_beats_on_both(data):
    board = sb.layout(data, "final_error_m", "peak_tension_n")
    ok = [i for i, r in enumerate(data.rows) if r["status"] == "ok"]

    def beaten(i: int) -> bool:
        a, b = data.rows[i]["final_error_m"], data.rows[i]["peak_tension_n"]
        return any(data.rows[j]["final_error_m"] <= a and data.rows[j]["peak_tension_n"] <= b
                   and (data.rows[j]["final_error_m"], data.rows[j]["peak_tension_n"]) != (a, b) for j in ok)

    assert sorted(board.rows[k] for k in board.front) == sorted(i for i in ok if not beaten(i))
    assert len(board.front) == 2  # the lowest error (psi 2, theta 3) and the lowest tension (psi 2, theta 1)


def test_the_legend_says_the_front_as_it_is_drawn_ringed_in_red(server, data):
    board = sb.layout(data, "final_error_m", "peak_tension_n")
    assert board.front_line and len(board.front) == 2
    assert board.legend.endswith("; Pareto front of final error (m) and peak tension (N): points ringed in red, "
                                 "joined by a red line")
    marked = sb.layout(data, "psi", "theta")  # the sweep's own pair, marked but not joined
    assert marked.legend.endswith("; Pareto front of final error (m) and peak tension (N): points ringed in red")
    view = sb.BoardView(server.scene, "/test_board")
    view.show(board, sb.placement_for((np.zeros(3), np.ones(3))))
    try:
        (halo,) = [h for h in view.handles if h.name == "/test_board/front"]
        assert halo.opacity is None  # opaque: the red the legend says, not pink
        assert tuple(halo.batched_colors[0]) == tuple(sb.viser_rgb(np.array([sb.FRONT], np.uint8))[0])
        front = view.points[list(board.front)]
        behind = halo.batched_positions - front  # seen face-on (the camera looks along +y)
        np.testing.assert_allclose(behind[:, [0, 2]], 0.0, atol=1e-6)
        r, R = view.radius, float(halo.batched_scales[0])
        # behind the whole visible half of its point: a red ring around the point's own colour
        assert R == pytest.approx(sb.HALO_SCALE * r)
        assert np.all(behind[:, 1] > np.sqrt(R ** 2 - r ** 2)), (behind[:, 1], r, R)
    finally:
        view.hide()


def test_a_log_axis_when_positive_values_span_decades():
    axis = sb.make_axis("e", [1e-4, 1e-2, 10.0])
    assert axis.log
    np.testing.assert_allclose(axis.unit(np.array([1e-4, 1e-2, 10.0])), [0.05, 0.05 + 0.9 * 2 / 5, 0.95])
    assert [t for _, t in axis.ticks] == ["0.0001", "0.001", "0.01", "0.1", "1", "10"]
    flat = sb.make_axis("m", [2.0, 2.0])  # one value: widened +-10 %, drawn mid-board
    assert not flat.log and flat.unit(np.array([2.0]))[0] == pytest.approx(0.5)


def test_too_many_points_are_thinned_keeping_the_front(data):
    board = sb.layout(data, "final_error_m", "peak_tension_n", most=2)
    assert len(board.rows) == 2 and board.thinned == 2
    assert sorted(board.front) == [0, 1]  # the two drawn are the front


def test_readout_and_labels_as_people_read_them(data):
    text = sb.readout(data, data.rows[3])
    assert text.startswith("**case 4 of 6** · ok")  # case index 3, shown 1-based
    assert "- psi (control.objectives[0].psi) = 2" in text
    assert f"- peak tension (N): {data.rows[3]['peak_tension_n']:.6g}" in text
    assert "- reached: no" in text and "- wall time (s): " in text
    assert "message: case 1: control.objectives[0].psi: must be positive" in sb.readout(data, data.rows[0])


# ====================================================================== picking by a ray

def test_a_ray_picks_the_point_it_passes_closest_to_in_pixels():
    P = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [1.05, 0.0, 0.0]])
    eye = np.array([0.0, -10.0, 0.0])
    aim = lambda p: (eye, (p - eye) / np.linalg.norm(p - eye))  # noqa: E731
    px = 1e-3  # rad per pixel: at 10 m depth a pixel is 1 cm
    assert sb.pick_point(*aim(P[0]), P, 0.01, px) == 0
    assert sb.pick_point(*aim(np.array([0.0, 0.0, 0.01 + 0.05])), P, 0.01, px) == 0  # 5 px beside its sphere
    assert sb.pick_point(*aim(np.array([0.0, 0.0, 0.01 + 0.10])), P, 0.01, px) is None  # 10 px: a miss
    assert sb.pick_point(*aim(np.array([1.04, 0.0, 0.0])), P, 0.01, px) == 2  # the nearer of two close ones
    assert sb.pick_point(eye, -aim(P[0])[1], P, 0.01, px) is None  # looking away
    assert sb.pick_point(eye, np.array([np.nan, 1.0, 0.0]), P, 0.01, px) is None


@pytest.fixture
def tab(server, tmp_path, data):
    """A session on the T2D1 arm with the Sweep panel of the tiny sweep (no browser: no camera)."""
    sess = recording_session(server, tmp_path, presets.build("t2d1-arm"), None,
                             {"duration": 1.0, "dt": 0.01, "closed_loop": False})
    ctx = Context(session=sess, client=types.SimpleNamespace(gui=server.gui, scene=server.scene))
    panel = panel_mod.build(ctx, data)
    yield sess, ctx, panel
    panel_mod.back(ctx, panel)
    sess.close()


def _click_towards(sess, point: np.ndarray) -> None:
    """A scene click whose ray goes from a camera 3 board widths in front of the board through ``point``,
    delivered to the design's one scene-wide handler (as viser delivers it)."""
    eye = point + np.array([0.0, -30.0, 0.0])
    d = (point - eye) / np.linalg.norm(point - eye)
    event = types.SimpleNamespace(ray_origin=tuple(eye), ray_direction=tuple(d),
                                  client=types.SimpleNamespace(camera=types.SimpleNamespace(fov=0.8, image_height=900)))
    sess.view._clicked(event)


def _choose_axes(panel, x: str, y: str) -> None:
    names = {c: label for label, c in panel.labels.items()}
    panel.x.value, panel.y.value = names[x], names[y]


def test_browsing_hides_the_design_and_takes_the_scenes_clicks(tab):
    sess, ctx, panel = tab
    empty = []
    sess.view.on_empty_click(lambda: empty.append(1))
    _click_towards(sess, np.array([50.0, 0.0, 50.0]))
    assert empty == [1]  # not browsing: the design resolves the click (empty space)
    _choose_axes(panel, "psi", "theta")
    panel_mod.browse(ctx, panel)
    assert panel.browsing and not sess.view.nodes.visible and not sess.view.bars.visible
    assert len(panel.view.points) == 6
    top = panel.place.origin[2] + panel.place.width
    assert top < float(sess.structure.N[2].min()) - 9 * panel.place.width  # far below the design
    _click_towards(sess, panel.view.points[2] + np.array([0.0, 0.0, 0.3 * panel.place.width]))
    assert empty == [1] and panel.browsing and len(sess.history) == 0  # a miss on the board: nothing happens
    panel_mod.back(ctx, panel)
    assert not panel.browsing and sess.view.nodes.visible and len(panel.view.points) == 0


def test_a_click_on_a_point_loads_its_case_undoably(tab, data):
    sess, ctx, panel = tab
    arm = sess.structure
    _choose_axes(panel, "psi", "theta")
    panel_mod.browse(ctx, panel)
    k = panel.board.rows.index(3)  # case 4: psi 2, theta 3
    _click_towards(sess, panel.view.points[k])
    assert not panel.browsing and sess.view.nodes.visible  # the design view is back
    assert sess.structure.n == 4 and sess.structure.beta == 2  # the T-bar
    objective = sess.control["objectives"][0]
    assert (objective["psi"], objective["theta"]) == (2.0, 3.0)
    assert sess.run_settings["duration"] == 0.3 and sess.run_settings["closed_loop"]
    assert "**case 4 of 6** · ok" in panel.picked.content
    # the scenario's description says which case and its values first (the base's text names the base's)
    assert sess.run_settings["description"].startswith("Sweep 'tiny T-bar', case 4 of 6: psi = 2, theta = 3.")
    assert panel_mod.CHANGED not in panel.picked.content
    assert sess.undo() and sess.structure is arm  # loading a case is undoable like loading a file
    assert "**case 4 of 6**" in panel.picked.content and panel_mod.CHANGED in panel.picked.content


def test_a_case_that_no_longer_builds_is_said_in_one_line(tab):
    sess, ctx, panel = tab
    _choose_axes(panel, "psi", "theta")
    panel_mod.browse(ctx, panel)
    k = panel.board.rows.index(0)  # case 1: psi -1, refused by the scenario's parser
    _click_towards(sess, panel.view.points[k])
    assert len(sess.messages) == 1
    title, body, error = sess.messages[0]
    assert error and title == "sweep case 1: cannot load"
    assert "\n" not in body and "control.objectives[0].psi: must be positive definite" in body
    assert panel.browsing and len(sess.history) == 0  # the design stays; the board stays up
    assert "**case 1 of 6** · failed" in panel.picked.content


def test_changing_the_columns_while_browsing_redraws_the_board(tab):
    sess, ctx, panel = tab
    _choose_axes(panel, "psi", "theta")
    panel_mod.browse(ctx, panel)
    assert len(panel.view.points) == 6
    _choose_axes(panel, "psi", "final_error_m")  # viser runs the update callbacks of a server-side set
    assert panel.board.rows == (2, 3, 4, 5) and len(panel.view.points) == 4
    assert "2 cases without both figures are not drawn" in panel.legend.content


@pytest.mark.parametrize("show", [
    lambda sess: sess.start(),  # Run
    lambda sess: sess.play(),  # play (a run is started when there is none)
    lambda sess: sess.seek(0.0),  # the timeline, a contact event of the Clearance folder
])
def test_showing_the_run_while_browsing_leaves_the_board_first(tab, show):
    sess, ctx, panel = tab
    _choose_axes(panel, "psi", "theta")
    panel_mod.browse(ctx, panel)
    assert panel.browsing and not sess.view.nodes.visible and not panel.back.disabled
    show(sess)
    assert not panel.browsing and len(panel.view.points) == 0 and panel.board is None  # the board is gone
    assert sess.view.nodes.visible and sess.view.bars.visible and sess.view.strings.visible
    assert panel.back.disabled and not panel.browse.disabled
    sess.stop()


def test_a_frame_step_while_browsing_leaves_the_board_first(tab):
    sess, ctx, panel = tab
    assert sess.start()
    wait_until(lambda: sess.live is not None and len(sess.live.t) > 2, what="a few samples")
    panel_mod.browse(ctx, panel)
    assert panel.browsing
    sess.step_frame(1)
    assert not panel.browsing and sess.view.nodes.visible
    sess.stop()


def test_a_design_change_while_browsing_brings_the_design_back(tab):
    sess, ctx, panel = tab
    panel_mod.browse(ctx, panel)
    sess.set_design(presets.build("tbar"), None, "preset tbar")
    assert not panel.browsing and sess.view.nodes.visible and len(panel.view.points) == 0


def test_placement_mode_adds_no_node_through_the_board_and_still_places_on_the_design(tab):
    from studio.panels import nodes as nodes_mod

    sess, ctx, panel = tab
    tool = nodes_mod._make_controls(ctx.gui, sess.structure)  # the Add node folder, as build makes it
    nodes_mod._attach(tool, ctx)
    tool.place.value = True
    n = sess.structure.n
    down = lambda p: types.SimpleNamespace(  # noqa: E731  a ray straight down through p, onto z = 0
        ray_origin=(p[0], p[1], 5.0), ray_direction=(0.0, 0.0, -1.0),
        client=types.SimpleNamespace(camera=types.SimpleNamespace(fov=0.8, image_height=900)))
    _choose_axes(panel, "psi", "theta")
    panel_mod.browse(ctx, panel)
    sess.view._clicked(down(np.array([40.0, 40.0])))  # empty space while the board is shown: the board's
    assert sess.structure.n == n
    panel_mod.back(ctx, panel)
    sess.view._clicked(down(np.array([40.0, 40.0])))  # the design again: placement places
    assert sess.structure.n == n + 1
