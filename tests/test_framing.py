"""Camera framing and click picking of the studio's view, without a browser: the framed points land inside
the visible part of the canvas (checked with a pinhole camera written here from the pose alone), the named
views look the way they are named, planar designs open face-on, and a click ray resolves to the node, bar
or string a user aims at (node before bar before string), or to nothing."""

from __future__ import annotations

import math

import numpy as np
import pytest

from structures import presets
from studio import framing
from studio.scene import member_sizes, pick, ray_point_distance, ray_segment_distance


def _project(pose: framing.Pose, P: np.ndarray, fov: float, aspect: float) -> np.ndarray:
    """Normalised device coordinates (m, 2) in [-1, 1] of points P (3, m) for a camera at ``pose`` (a
    pinhole: forward from position to look-at, right = forward x up)."""
    f = pose.look_at - pose.position
    f = f / np.linalg.norm(f)
    r = np.cross(f, pose.up)
    r /= np.linalg.norm(r)
    u = np.cross(r, f)
    Q = P.T - pose.position
    x, y, z = Q @ r, Q @ u, Q @ f
    assert np.all(z > 0), "a point behind the camera"
    t = math.tan(fov / 2)
    return np.column_stack([x / z / (t * aspect), y / z / t])


FOV = math.radians(75.0)  # viser's default vertical field of view
ASPECT = 1280 / 900
VISIBLE = 860 / 1280  # the canvas left of the control panel at 1280 x 900


@pytest.mark.parametrize("name,params", [("t2d1-arm", {}), ("tkd1", {"k": 3, "dim": 3}), ("tbar", {})])
@pytest.mark.parametrize("view", ["iso", "top", "front", "side"])
def test_framed_points_fill_the_visible_part(name, params, view):
    s = presets.build(name, params)
    pose = framing.frame_points(s.N, view, FOV, ASPECT, visible_width=VISIBLE)
    ndc = _project(pose, s.N, FOV, ASPECT)
    left, right = -1.0, -1.0 + 2 * VISIBLE  # the visible part in NDC x
    assert np.all(ndc[:, 0] >= left) and np.all(ndc[:, 0] <= right), "a node under the panel or off the canvas"
    assert np.all(np.abs(ndc[:, 1]) <= 1.0)
    # tight: the framed extent reaches the margin in x or in y (within 2 %), not a speck in the middle
    half_x = (ndc[:, 0].max() - ndc[:, 0].min()) / 2 / VISIBLE
    half_y = (ndc[:, 1].max() - ndc[:, 1].min()) / 2
    flat = min(half_x, half_y) < 1e-6  # an edge-on planar design in a side view: one extent is zero
    assert max(half_x, half_y) >= (1 - framing.MARGIN) * 0.98 or flat and max(half_x, half_y) > 0.5
    # centred in the visible part
    assert (ndc[:, 0].max() + ndc[:, 0].min()) / 2 == pytest.approx(left + VISIBLE, abs=0.05)


def test_named_views_look_as_named():
    P = np.random.default_rng(0).normal(size=(3, 20))
    fwd = {v: framing.frame_points(P, v, FOV, ASPECT).forward for v in ("top", "front", "side", "iso")}
    assert fwd["top"] @ np.array([0, 0, -1.0]) > 0.999  # down -z
    assert fwd["front"] @ np.array([0, 1.0, 0]) > 0.999  # along +y
    assert fwd["side"] @ np.array([-1.0, 0, 0]) > 0.999  # along -x
    assert fwd["iso"] == pytest.approx(np.array([-1.0, 1.0, -1.0]) / math.sqrt(3), abs=1e-9)
    # top: x to the right and y up on screen
    pose = framing.frame_points(P, "top", FOV, ASPECT)
    ndc = _project(pose, np.array([[0, 0, 0], [1.0, 0, 0], [0, 1.0, 0]]).T, FOV, ASPECT)
    assert ndc[1, 0] > ndc[0, 0] + 0.01 and abs(ndc[1, 1] - ndc[0, 1]) < 0.01 * abs(ndc[1, 0] - ndc[0, 0]) + 1e-3
    assert ndc[2, 1] > ndc[0, 1] + 0.01


def test_planar_designs_open_face_on():
    assert framing.default_view(presets.build("tbar").N) == "top"  # the T-bar lies in z = 0
    assert framing.default_view(presets.build("tkd1", {"k": 2, "dim": 2}).N) == "top"
    assert framing.default_view(presets.build("tkd1", {"k": 2, "dim": 3}).N) == "iso"
    N = np.array([[0, 1, 2.0], [3, 3, 3.0], [0, 1, 0.5]])  # y constant
    assert framing.default_view(N) == "front"
    assert framing.default_view(N[[1, 0, 2]]) == "side"


def test_reframe_only_when_the_box_moves_or_grows():
    box = (np.zeros(3), np.ones(3))
    assert framing.needs_reframe(None, box)
    assert not framing.needs_reframe(box, (np.zeros(3), np.array([1.0, 1.0, 1.1])))  # a nudged node
    assert framing.needs_reframe(box, (np.zeros(3), 3 * np.ones(3)))  # another preset, k grew
    assert framing.needs_reframe(box, (np.ones(3) * 2, np.ones(3) * 3))  # moved away


# ============================================================================ picking
def test_ray_distances_by_hand():
    o, d = np.zeros(3), np.array([0, 0, 1.0])
    dist, t = ray_point_distance(o, d, np.array([[3.0, 4.0, 10.0], [0, 0, -5.0]]))
    assert dist == pytest.approx([5.0, 5.0]) and t == pytest.approx([10.0, 0.0])  # behind: from the origin
    # a segment crossing the ray's line 2 m to the side, at depth 7; one wholly to the side
    A = np.array([[2.0, -1.0, 7.0], [3.0, 0.0, 1.0]])
    B = np.array([[2.0, 1.0, 7.0], [3.0, 0.0, 2.0]])
    dist, t = ray_segment_distance(o, d, A, B)
    assert dist == pytest.approx([2.0, 3.0]) and t[0] == pytest.approx(7.0)
    assert 1.0 <= t[1] <= 2.0


def _ray_to(target: np.ndarray, eye=np.array([0.3, -6.0, 0.4])):
    d = target - eye
    return eye, d / np.linalg.norm(d)


def test_pick_prefers_node_then_bar_then_string_and_empty_is_none():
    s = presets.build("t2d1-arm")
    sizes = member_sizes(s)
    N = s.N
    px = math.radians(75) / 900
    assert sizes.node.min() > sizes.bar.max()  # a node is the larger target where bars meet it
    # every node, aimed at its centre, picks itself (not a bar ending there)
    for i in range(s.n):
        o, d = _ray_to(N[:, i])
        hit = pick(o, d, N, s, sizes, px)
        assert hit is not None and hit[0] == "node"
        # an occluding node in front may take it: then it is nearer to the camera and on the ray
        if hit[1] != i:
            dist, t = ray_point_distance(o, d, N.T[[hit[1], i]])
            assert t[0] < t[1] and dist[0] <= sizes.node[hit[1]] + 6 * px * t[0]
    # a bar's midpoint picks a bar (the strings crossing it do not steal it) when no node is in the way
    bars_hit = 0
    for b in range(s.beta):
        mid = 0.5 * (N[:, s.bars[b, 0]] + N[:, s.bars[b, 1]])
        o, d = _ray_to(mid)
        hit = pick(o, d, N, s, sizes, px)
        assert hit is not None and hit[0] in ("node", "bar")  # never a string crossing it
        if hit == ("bar", b):
            bars_hit += 1
        elif hit[0] == "node":  # a node within reach of the ray takes precedence
            dist, t = ray_point_distance(o, d, N.T[[hit[1]]])
            assert dist[0] <= sizes.node[hit[1]] + 6 * px * t[0]
        else:  # another bar, nearer to the camera, in front of this one's midpoint
            j = hit[1]
            dist, t = ray_segment_distance(o, d, N[:, s.bars[[j], 0]].T, N[:, s.bars[[j], 1]].T)
            assert t[0] < np.linalg.norm(mid - o) and dist[0] <= sizes.bar[j] + 3 * px * t[0]
    assert bars_hit >= s.beta // 3, bars_hit  # the stowed arm seen from -y is a tangle: many are hidden
    # far off to the side: nothing
    o, d = _ray_to(N.mean(axis=1) + np.array([0.0, 0.0, 30.0]))
    assert pick(o, d, N, s, sizes, px) is None


def test_pick_a_string_by_its_line_and_refuse_garbage_rays():
    s = presets.build("tbar")
    sizes = member_sizes(s)
    px = 1e-3
    down = np.array([0, 0, -1.0])
    taken = 0
    for j in range(s.alpha):
        mid = 0.5 * (s.N[:, s.strings[j, 0]] + s.N[:, s.strings[j, 1]])
        eye = mid + np.array([0.0, 0.0, 5.0])  # straight down on the planar T-bar
        # by hand: how far the midpoint is from every bar (a 2D point-segment distance)
        A, B = s.N[:2, s.bars[:, 0]].T, s.N[:2, s.bars[:, 1]].T
        u = np.clip(np.einsum("ij,ij->i", mid[:2] - A, B - A) / np.einsum("ij,ij->i", B - A, B - A), 0, 1)
        clear = np.linalg.norm(A + u[:, None] * (B - A) - mid[:2], axis=1).min() > sizes.bar.max() + 5 * px * 5
        if clear:
            assert pick(eye, down, s.N, s, sizes, px) == ("string", j)
            taken += 1
        # 10 px beside the line (a string is 2.5 px wide, reach 5 px): nothing, or a member, never this string
        side = np.cross(s.N[:, s.strings[j, 1]] - s.N[:, s.strings[j, 0]], down)
        off = eye + side / np.linalg.norm(side) * 10 * px * 5
        assert pick(off, down, s.N, s, sizes, px) != ("string", j)
    assert taken >= 2
    for o, d in ((np.full(3, np.nan), np.ones(3)), (np.zeros(3), np.zeros(3)), (np.zeros(3), [np.inf, 0, 0])):
        assert pick(o, d, s.N, s, sizes, px) is None


def test_scene_click_event_resolves_through_the_ray_and_survives_a_camera_not_known(server, tmp_path):
    """The scene-wide click handler, fed viser-like events: a ray at node n2 of the T-bar selects it (no
    instance_index involved, the TypeError of old), a ray into empty space clears, a stale or None index
    from an old click is ignored."""
    from types import SimpleNamespace

    from tests.conftest import recording_session

    s = presets.build("tbar")
    session = recording_session(server, tmp_path, s)
    try:
        view = session.view
        view.on_node_click(session.click_node)
        view.on_empty_click(session.clear_selection)

        class NoCamera:  # viser asserts until the page has reported its camera
            @property
            def fov(self):
                raise AssertionError

        def click(eye, target):
            d = np.asarray(target, float) - eye
            view._clicked(SimpleNamespace(ray_origin=tuple(eye), ray_direction=tuple(d / np.linalg.norm(d)),
                                          client=SimpleNamespace(camera=NoCamera()), instance_index=None))

        eye = np.array([0.1, 0.2, 6.0])
        click(eye, s.N[:, 1])
        assert session.selected_nodes == [1]
        click(eye, s.N[:, 1] + np.array([0.0, 0.0, -1.0]) + np.array([40.0, 0, 0]))  # far beside the design
        assert session.selected_nodes == []
        session.click_node(None)
        session.click_node(s.n)  # out of range (an edit raced the click)
        assert session.selected_nodes == []
    finally:
        session.close()


def test_a_lab_model_keeps_the_proportions_of_a_large_design():
    """The 0.3 m triplex is drawn with its own 4 mm bars and nodes a few percent of a bar long (it had 15 mm
    bars and 54 mm pinned balls: the metre-scale minima); designs of a metre or more keep those minima."""
    from structures import presets

    tri = presets.build("triplex")
    z = member_sizes(tri)
    L = float(tri.bar_lengths.min())
    assert np.allclose(z.bar, tri.bar_radius)  # its own radius: the visible minimum is below it
    assert z.node[~tri.pinned_mask].max() < 0.04 * L and z.node.max() < 0.07 * L
    big = member_sizes(presets.build("tbar", {"dim": 2}))
    assert np.all(big.bar == 0.015) and np.all(big.node >= 0.01)
