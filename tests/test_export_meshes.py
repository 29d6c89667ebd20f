"""Mesh export (structures.export.meshes): named members, bounds, axis convention, colours, frame zips.

Bounds tolerance: every member is drawn inside the spheres of its end nodes (bar and string radii are at
most the node radius), and the unit icosphere reaches exactly +-1 on each axis, so a scene's bounds are
min/max over nodes of (position -+ that node's sphere radius), to 1e-6 m (GLB stores float32).
"""

from __future__ import annotations

import csv
import io
import zipfile
from pathlib import Path

import numpy as np
import pytest

trimesh = pytest.importorskip("trimesh")

from structures.export.meshes import (
    Z_UP_TO_Y_UP,
    frame_indices,
    frame_scene,
    member_radii,
    parse_frames,
    static_tensions,
    write_mesh,
    write_mesh_frames,
)
from structures.formats import build_preset, load_scenario, load_structure
from structures.model import StructureError

ROOT = Path(__file__).resolve().parents[1]
ASSETS = ROOT / "assets"
TOL = 1e-6  # m: float32 storage in GLB

# The documented colour map, written here independently of structures.export.colors: viridis (van der Walt
# and Smith) at u = 0, 1/8, ..., 1, RGB 0-255, linear between samples; slack strings grey, pinned nodes red.
VIRIDIS_9 = np.array([[68, 1, 84], [71, 44, 122], [59, 81, 139], [44, 113, 142], [33, 144, 141],
                      [39, 173, 129], [92, 200, 99], [170, 220, 50], [253, 231, 37]], dtype=float)
SLACK_GREY, PINNED_RED, NODE_DARK, BAR_GREY = (175, 175, 175), (200, 40, 40), (30, 30, 34), (70, 70, 78)


def viridis(u: float) -> np.ndarray:
    """RGB of u in [0, 1] on the documented map, by np.interp per channel."""
    knots = np.linspace(0.0, 1.0, len(VIRIDIS_9))
    return np.round([np.interp(u, knots, VIRIDIS_9[:, c]) for c in range(3)]).astype(np.uint8)


@pytest.fixture(scope="module")
def tbar():
    return load_structure(ASSETS / "tbar.json")


@pytest.fixture(scope="module")
def arm():
    return build_preset("t2d1-arm")


@pytest.fixture(scope="module")
def tbar_run():
    """The T-bar free response of assets/tbar_free.json, 0.1 s (101 samples at dt 1 ms)."""
    from structures.simulate import simulate

    sc = load_scenario(ASSETS / "tbar_free.json").replace(duration=0.1)
    return simulate(sc.structure, **sc.simulate_kwargs())


def expected_names(s) -> set[str]:
    return ({f"bar_{i}" for i in range(s.beta)} | {f"string_{j}" for j in range(s.alpha)}
            | {f"node_{k}" for k in range(s.n)})


def expected_bounds(s, N, radii) -> np.ndarray:
    r = np.where(s.pinned_mask, radii["pinned"], radii["node"])
    return np.array([(N - r).min(axis=1), (N + r).max(axis=1)])


def load_glb(path) -> trimesh.Scene:
    scene = trimesh.load(path, file_type="glb", force="scene")
    assert isinstance(scene, trimesh.Scene)
    return scene


def to_z_up(points_y_up: np.ndarray) -> np.ndarray:
    return points_y_up @ Z_UP_TO_Y_UP  # row vectors: (R^T p^T)^T = p R


# ---------------------------------------------------------------------- the scene

def test_scene_has_one_named_geometry_per_member(tbar, arm):
    for s in (tbar, arm):
        scene = frame_scene(s, s.N)
        assert set(scene.geometry) == expected_names(s)
        assert len(scene.geometry) == s.beta + s.alpha + s.n
        assert set(scene.graph.nodes_geometry) == expected_names(s)


def test_scene_bounds_are_node_bounds_plus_node_radii(arm):
    scene = frame_scene(arm, arm.N)
    r = member_radii(arm)
    np.testing.assert_allclose(scene.bounds, expected_bounds(arm, arm.N, r), atol=1e-12)
    assert r["pinned"] == pytest.approx(2.5 * 0.01) and r["node"] == pytest.approx(1.5 * 0.01)


def test_bar_cylinder_has_the_bar_length_and_at_least_min_radius(tbar):
    scene = frame_scene(tbar, tbar.N, min_radius=0.02)
    v = np.asarray(scene.geometry["bar_0"].vertices)  # bar 0 joins (-1,0,0) and (1,0,0)
    assert v[:, 0].min() == pytest.approx(-1.0) and v[:, 0].max() == pytest.approx(1.0)
    radial = np.hypot(v[:, 1], v[:, 2])
    assert radial.max() == pytest.approx(0.02)  # bar_radius 0 in the file: drawn at min_radius
    s = tbar.replace(bar_radius=np.array([0.05, 0.0]))
    v = np.asarray(frame_scene(s, s.N, min_radius=0.02).geometry["bar_0"].vertices)
    assert np.hypot(v[:, 1], v[:, 2]).max() == pytest.approx(0.05)


def test_node_spheres_sit_on_the_nodes(arm):
    scene = frame_scene(arm, arm.N)
    for k in (0, 5, 22):
        v = np.asarray(scene.geometry[f"node_{k}"].vertices)
        np.testing.assert_allclose(v.mean(axis=0), arm.N[:, k], atol=1e-12)
        radius = np.linalg.norm(v - arm.N[:, k], axis=1).max()
        assert radius == pytest.approx(0.025 if k in arm.pinned else 0.015)


def test_colours_follow_tension_slack_grey_pinned_red(tbar, arm):
    s = tbar.replace(rest_length=np.array([0.5, 0.5, 2.0, 0.5]))  # string 2 (length 1.414) is slack
    tension = static_tensions(s, s.N)
    np.testing.assert_allclose(tension, [100 * (np.sqrt(2) - 0.5)] * 2 + [0.0, 100 * (np.sqrt(2) - 0.5)])
    scene = frame_scene(s, s.N, vmax=200.0)
    # 91.42 N of 200 N: u = 0.457, 3.657 of the way along the 8 viridis intervals, 0.657 from (44, 113, 142)
    # to (33, 144, 141): (36.77, 133.36, 141.34), rounded by hand
    taut = (37, 133, 141)
    for j, want in ((0, taut), (1, taut), (2, SLACK_GREY), (3, taut)):
        got = scene.geometry[f"string_{j}"].visual.vertex_colors[0, :3]
        np.testing.assert_array_equal(got, want)
    # slack strings are drawn at half the taut radius: 0.0025 vs 0.005 m (distance from the string's axis)
    for j, want_r in ((2, 0.0025), (0, 0.005)):
        a, b = s.strings[j]
        p, q = s.N[:, a], s.N[:, b]
        d = (q - p) / np.linalg.norm(q - p)
        v = np.asarray(scene.geometry[f"string_{j}"].vertices) - p
        dist = np.linalg.norm(v - np.outer(v @ d, d), axis=1)
        assert dist.max() == pytest.approx(want_r)
    arm_scene = frame_scene(arm, arm.N)
    np.testing.assert_array_equal(arm_scene.geometry[f"node_{arm.pinned[0]}"].visual.vertex_colors[0, :3],
                                  PINNED_RED)
    free = int(arm.free[0])
    np.testing.assert_array_equal(arm_scene.geometry[f"node_{free}"].visual.vertex_colors[0, :3], NODE_DARK)
    np.testing.assert_array_equal(arm_scene.geometry["bar_0"].visual.vertex_colors[0, :3], BAR_GREY)


def test_bad_inputs_raise_structure_errors(tbar):
    with pytest.raises(StructureError, match=r"\(3, 4\)"):
        frame_scene(tbar, np.zeros((3, 5)))
    with pytest.raises(StructureError, match="tension: expected 4"):
        frame_scene(tbar, tbar.N, np.ones(3))
    with pytest.raises(StructureError, match="min_radius"):
        frame_scene(tbar, tbar.N, min_radius=0.0)


# ---------------------------------------------------------------------- files

def test_glb_reloads_named_y_up_with_the_frames_bounds(arm, tmp_path):
    N = np.array(arm.N)
    N[:, 22] += 0.3  # move the end effector, so the bounds are not the reference's
    path = write_mesh(arm, N, tmp_path / "arm.glb")
    scene = load_glb(path)
    assert set(scene.geometry) == expected_names(arm)
    lo, hi = to_z_up(scene.bounds[0]), to_z_up(scene.bounds[1])
    got = np.sort(np.array([lo, hi]), axis=0)  # the rotation swaps which corner is low on the old y axis
    np.testing.assert_allclose(got, expected_bounds(arm, N, member_radii(arm)), atol=TOL)
    # y up: node k's sphere is centred on R @ N[:, k], i.e. glTF y is the structure's z
    k = 22
    g = scene.geometry[f"node_{k}"]
    T = scene.graph.get(f"node_{k}")[0]
    centre = trimesh.transform_points(np.asarray(g.vertices), T).mean(axis=0)
    np.testing.assert_allclose(centre, Z_UP_TO_Y_UP @ N[:, k], atol=TOL)
    assert centre[1] == pytest.approx(N[2, k], abs=TOL) and centre[2] == pytest.approx(-N[1, k], abs=TOL)


def test_glb_materials_carry_the_member_colours(tbar, tmp_path):
    tension = np.array([10.0, 20.0, 0.0, 40.0])
    scene = load_glb(write_mesh(tbar, tbar.N, tmp_path / "t.glb", tension=tension))
    # the scale is the largest tension, 40 N: 10, 20 and 40 N fall on viridis samples 2, 4 and 8 exactly
    want = [(59, 81, 139), (33, 144, 141), SLACK_GREY, (253, 231, 37)]
    for j in range(4):
        np.testing.assert_array_equal(scene.geometry[f"string_{j}"].visual.material.baseColorFactor[:3], want[j])
    np.testing.assert_array_equal(scene.geometry["bar_1"].visual.material.baseColorFactor[:3], BAR_GREY)


@pytest.mark.parametrize("fmt", ["obj", "stl", "ply"])
def test_obj_stl_ply_reload_with_the_same_vertex_counts(arm, tmp_path, fmt):
    scene = frame_scene(arm, arm.N)
    verts = sum(len(g.vertices) for g in scene.geometry.values())
    faces = sum(len(g.faces) for g in scene.geometry.values())
    path = write_mesh(arm, arm.N, tmp_path / f"arm.{fmt}")
    mesh = trimesh.load(path, file_type=fmt, process=False, force="mesh")
    assert len(mesh.faces) == faces
    # STL has no shared vertices: three per triangle
    assert len(mesh.vertices) == (3 * faces if fmt == "stl" else verts)
    np.testing.assert_allclose(mesh.bounds, scene.bounds, atol=TOL)  # z up, unrotated
    if fmt == "obj":
        text = path.read_text()
        assert text.count("\no ") == arm.beta + arm.alpha + arm.n and "\no string_45\n" in text


def test_write_mesh_rejects_unknown_formats_and_missing_folders(tbar, tmp_path):
    with pytest.raises(StructureError, match="unknown mesh format 'fbx'"):
        write_mesh(tbar, tbar.N, tmp_path / "t.fbx")
    with pytest.raises(StructureError, match="does not exist"):
        write_mesh(tbar, tbar.N, tmp_path / "nope" / "t.glb")
    assert list(tmp_path.iterdir()) == []


# ---------------------------------------------------------------------- frames

def test_parse_frames_and_frame_indices():
    assert parse_frames("0::10") == slice(0, None, 10)
    assert parse_frames("5") == slice(5, 6, 1)
    np.testing.assert_array_equal(frame_indices(101, parse_frames("0::10")), np.arange(0, 101, 10))
    np.testing.assert_array_equal(frame_indices(101, parse_frames("-1")), [100])
    np.testing.assert_array_equal(frame_indices(101, slice(90, 101, 5)), [90, 95, 100])
    for bad in ("0:102", "101", "5:5", "-102"):
        with pytest.raises(StructureError, match="out of range|selects no sample"):
            frame_indices(101, parse_frames(bad))
    for bad in ("a:b", "1:2:3:4", "::0", ""):
        with pytest.raises(StructureError, match="--frames"):
            parse_frames(bad)


def test_frames_zip_holds_numbered_frames_at_the_right_samples(tbar_run, tmp_path):
    traj = tbar_run
    assert len(traj.t) == 101
    calls = []
    names = write_mesh_frames(traj, tmp_path / "f.zip", slice(0, None, 25), "glb",
                              progress=lambda d, n: calls.append((d, n)))
    assert names == [f"frame_{m:04d}.glb" for m in range(5)]
    assert calls == [(m, 5) for m in range(1, 6)]
    with zipfile.ZipFile(tmp_path / "f.zip") as z:
        assert sorted(z.namelist()) == sorted(names + ["frames.csv"])
        rows = list(csv.DictReader(io.StringIO(z.read("frames.csv").decode())))
        assert [int(r["sample"]) for r in rows] == [0, 25, 50, 75, 100]
        assert [float(r["t_s"]) for r in rows] == [float(traj.t[k]) for k in (0, 25, 50, 75, 100)]
        scene = trimesh.load(io.BytesIO(z.read("frame_0002.glb")), file_type="glb", force="scene")
    assert set(scene.geometry) == expected_names(traj.structure)
    lo, hi = np.sort([to_z_up(scene.bounds[0]), to_z_up(scene.bounds[1])], axis=0)
    np.testing.assert_allclose([lo, hi], expected_bounds(traj.structure, traj.N[50], member_radii(traj.structure)),
                               atol=TOL)
    # one colour scale for all frames: the largest tension of the exported samples
    vmax = traj.tension[::25].max()
    assert 0 < traj.tension[50, 1] < vmax  # a colour inside the map, not an end of it
    np.testing.assert_array_equal(scene.geometry["string_1"].visual.material.baseColorFactor[:3],
                                  viridis(traj.tension[50, 1] / vmax))


def test_frames_zip_out_of_range_writes_nothing(tbar_run, tmp_path):
    with pytest.raises(StructureError, match="out of range"):
        write_mesh_frames(tbar_run, tmp_path / "f.zip", slice(0, 500), "stl")
    assert list(tmp_path.iterdir()) == []
