"""Member clearance (structures.collisions): the segment distance against an independent solution on
random, parallel, crossing, touching and degenerate pairs; the broad phase against all pairs; a bar passed
through another; the ground; hostile input refused in one line; one kernel specialisation."""

from __future__ import annotations

import numpy as np
import pytest

from structures import collisions, kernels
from structures.collisions import GROUND, clearance, member_pairs, run_clearance, segment_distance
from structures.generators import random_structure
from structures.model import Structure, StructureError


# ---------------------------------------------------------------------------------------------- reference
def reference_distance(P0: np.ndarray, P1: np.ndarray, Q0: np.ndarray, Q1: np.ndarray) -> np.ndarray:
    """Closest distance of segment pairs ((k, 3) each), written independently of the kernel: the squared
    distance |P0 + s u - Q0 - t v|^2 is a convex quadratic on the box [0, 1]^2, so its minimum is among
    the KKT candidates — the interior stationary point (when the Hessian is regular), the minimiser of
    each of the four edges (a 1D quadratic, clipped) and the four corners. The least feasible one wins."""
    u, v, r = P1 - P0, Q1 - Q0, P0 - Q0

    def dist(s, t):
        return np.linalg.norm(r + s[:, None] * u - t[:, None] * v, axis=1)

    a, b, e = (u * u).sum(1), (u * v).sum(1), (v * v).sum(1)
    c, f = (u * r).sum(1), (v * r).sum(1)
    cands = []
    for s0, t0 in ((0, 0), (0, 1), (1, 0), (1, 1)):
        cands.append(dist(np.full(len(P0), s0, float), np.full(len(P0), t0, float)))
    with np.errstate(divide="ignore", invalid="ignore"):
        for t_edge in (0.0, 1.0):  # s free: d/ds = a s + c - b t = 0
            s = np.where(a > 0, np.clip((b * t_edge - c) / a, 0, 1), 0.0)
            cands.append(dist(s, np.full(len(P0), t_edge)))
        for s_edge in (0.0, 1.0):  # t free: e t - b s - f = 0
            t = np.where(e > 0, np.clip((b * s_edge + f) / e, 0, 1), 0.0)
            cands.append(dist(np.full(len(P0), s_edge), t))
        det = a * e - b * b
        s = (b * f - c * e) / det
        t = (a * f - b * c) / det
    inside = (det > 1e-12 * np.maximum(a * e, 1e-300)) & (s >= 0) & (s <= 1) & (t >= 0) & (t <= 1)
    cands.append(np.where(inside, dist(np.where(inside, s, 0.0), np.where(inside, t, 0.0)), np.inf))
    return np.min(cands, axis=0)


def sampled_distance(P0, P1, Q0, Q1, n: int = 201) -> float:
    """The least distance between n points spread along each of two segments (an upper bound)."""
    g = np.linspace(0, 1, n)[:, None]
    A, B = P0 + g * (P1 - P0), Q0 + g * (Q1 - Q0)
    return float(np.min(np.linalg.norm(A[:, None] - B[None], axis=2)))


def special_pairs(rng: np.random.Generator) -> dict[str, tuple[np.ndarray, ...]]:
    """Named hard cases, each (P0, P1, Q0, Q1, expected distance)."""
    x, y, z = np.eye(3)
    o = np.zeros(3)
    cases = {
        "parallel, offset, overlapping": (o, 2 * x, 0.5 * x + y, 1.5 * x + y, 1.0),
        "parallel, offset, disjoint along": (o, x, 3 * x + y, 4 * x + y, np.sqrt(5.0)),
        "anti-parallel, offset": (o, 2 * x, 1.5 * x + 2 * z, 0.5 * x + 2 * z, 2.0),
        "collinear, overlapping": (o, 2 * x, x, 3 * x, 0.0),
        "collinear, apart": (o, x, 2.5 * x, 4 * x, 1.5),
        "crossing at their middles": (-x, x, -y, y, 0.0),
        "skew, crossing 0.3 apart": (-x, x, -y + 0.3 * z, y + 0.3 * z, 0.3),
        "end touching the other's middle": (o, 2 * x, x, x + y, 0.0),
        "ends touching": (o, x, x, x + y, 0.0),
        "point and point": (o, o, 3 * y, 3 * y, 3.0),
        "point and segment, beside its middle": (x + 0.5 * z, x + 0.5 * z, o, 2 * x, 0.5),
        "segment and point, past its end": (o, 2 * x, 3 * x + y, 3 * x + y, np.sqrt(2.0)),
        "point on the segment": (x, x, o, 2 * x, 0.0),
        "nearly parallel (1e-9 rad)": (o, x, 0.25 * x + y, 0.25 * x + y + np.array([1.0, 1e-9, 0.0]), 1.0),
        "identical": (o, x, o, x, 0.0),
    }
    d = rng.normal(size=3)
    cases["random direction, parallel shifted by a normal"] = (o, d, 0.3 * d + np.cross(d, z) / np.linalg.norm(
        np.cross(d, z)) * 0.7, 1.3 * d + np.cross(d, z) / np.linalg.norm(np.cross(d, z)) * 0.7, 0.7)
    return cases


# ---------------------------------------------------------------------------------------------- segments
def test_segment_distance_matches_an_independent_solution_on_random_pairs():
    rng = np.random.default_rng(1)
    P0, P1, Q0, Q1 = (rng.normal(size=(4000, 3)) for _ in range(4))
    Q1[:500] = Q0[:500] + 0.5 * (P1[:500] - P0[:500])  # parallel
    P1[500:700] = P0[500:700]  # P a point
    Q1[600:800] = Q0[600:800]  # Q a point (both at 600..700)
    r = segment_distance(P0, P1, Q0, Q1)
    ref = reference_distance(P0, P1, Q0, Q1)
    np.testing.assert_allclose(r.distance, ref, rtol=0, atol=1e-12)
    assert ((r.s >= 0) & (r.s <= 1) & (r.t >= 0) & (r.t <= 1)).all()
    np.testing.assert_allclose(r.p, P0 + r.s[:, None] * (P1 - P0), atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(r.p - r.q, axis=1), r.distance, atol=1e-12)
    for k in (0, 550, 650, 750, 3999):  # and a coarse check by sampling: never above it, never far below
        sampled = sampled_distance(P0[k], P1[k], Q0[k], Q1[k])
        assert r.distance[k] <= sampled + 1e-12
        assert sampled - r.distance[k] < 0.05


@pytest.mark.parametrize("name", list(special_pairs(np.random.default_rng(0))))
def test_segment_distance_on_parallel_crossing_touching_and_degenerate_pairs(name):
    P0, P1, Q0, Q1, expected = special_pairs(np.random.default_rng(0))[name]
    r = segment_distance(P0, P1, Q0, Q1)
    assert r.distance[0] == pytest.approx(expected, abs=1e-12)
    assert np.linalg.norm(r.p[0] - r.q[0]) == pytest.approx(expected, abs=1e-12)
    assert r.distance[0] == pytest.approx(reference_distance(*(np.atleast_2d(v) for v in (P0, P1, Q0, Q1)))[0],
                                          abs=1e-12)
    swapped = segment_distance(Q0, Q1, P0, P1)  # symmetric
    assert swapped.distance[0] == pytest.approx(expected, abs=1e-12)


# ---------------------------------------------------------------------------------------------- members
def capsule_clearances(s: Structure, N: np.ndarray, string_radius: float) -> tuple[np.ndarray, np.ndarray]:
    """(pairs, clearance) of every pair of members sharing no node, all pairs, by the reference distance."""
    ends = np.concatenate([s.bars, s.strings]).reshape(-1, 2)
    radius = np.concatenate([s.bar_radius, np.full(len(s.strings), string_radius)])
    pairs = [(i, j) for i in range(len(ends)) for j in range(i + 1, len(ends)) if not set(ends[i]) & set(ends[j])]
    pairs = np.array(pairs).reshape(-1, 2)
    a, b = ends[pairs[:, 0]], ends[pairs[:, 1]]
    d = reference_distance(N[:, a[:, 0]].T, N[:, a[:, 1]].T, N[:, b[:, 0]].T, N[:, b[:, 1]].T)
    return pairs, d - radius[pairs[:, 0]] - radius[pairs[:, 1]]


def test_member_pairs_lists_exactly_the_pairs_that_share_no_node():
    # a triangle of bars 0-1, 1-2 and strings 0-2, 2-3, 3-4: only b1-s2... pairs apart are listed
    s = Structure.build([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [0, 2, 0]], [[0, 1], [1, 2]],
                        [[0, 2], [2, 3], [3, 4]], pinned=[3, 4])
    model = member_pairs(s)
    # members: b1 (0-1), b2 (1-2), s1 (0-2), s2 (2-3), s3 (3-4)
    assert {tuple(p) for p in model.pair_array()} == {(0, 3), (0, 4), (1, 4), (2, 4)}
    assert [model.label(i) for i in range(5)] == ["b1", "b2", "s1", "s2", "s3"]


@pytest.mark.parametrize("n, class_k, seed, threshold, string_radius",
                         [(40, 1, 0, 0.3, 0.0), (60, 2, 1, 0.2, 0.01), (60, 3, 2, 0.5, 0.02),
                          (30, 1, 3, 1e3, 0.0), (50, 1, 4, -0.02, 0.05)])
def test_the_broad_phase_finds_exactly_the_pairs_all_pairs_find(n, class_k, seed, threshold, string_radius):
    s = random_structure(n, class_k=class_k, seed=seed)
    N = s.N + np.random.default_rng(seed).normal(scale=0.2, size=s.N.shape)  # not the generated shape
    pairs, c = capsule_clearances(s, N, string_radius)
    r = clearance(s, N, threshold=threshold, string_radius=string_radius)
    expected = {tuple(p) for p in pairs[c < threshold]}
    assert expected  # the case exercises the close list (1e3: every pair, far more than the first room)
    assert {tuple(p) for p in r.close_pairs} == expected
    assert len(r.close_pairs) == len(expected)
    got = dict(zip(map(tuple, r.close_pairs), r.close_clearance))
    np.testing.assert_allclose([got[p] for p in map(tuple, pairs[c < threshold])], c[c < threshold], atol=1e-12)
    assert r.minimum == pytest.approx(c.min(), abs=1e-12)
    assert c[(pairs == r.pair).all(1)][0] == pytest.approx(c.min(), abs=1e-12)
    # the closest points lie on the pair's members and are that far apart (less the radii)
    gap = np.linalg.norm(r.points[1] - r.points[0]) - member_pairs(s, string_radius).radius[list(r.pair)].sum()
    assert gap == pytest.approx(r.minimum, abs=1e-12)


@pytest.mark.parametrize("seed, below", [(5, 1e-3), (5, 1.0), (6, 1.0), (7, 0.3)])
def test_the_least_clearance_is_found_beyond_the_threshold(seed, below):
    """The sweep's reach follows the least clearance found so far, not only the threshold: a structure whose
    closest pair is farther apart than the threshold still reports it."""
    s = random_structure(80, class_k=2, seed=seed)
    pairs, c = capsule_clearances(s, s.N, 0.0)
    r = clearance(s, s.N, threshold=c.min() - below)  # m: no pair is below it
    assert len(r.close_pairs) == 0
    assert r.minimum == pytest.approx(c.min(), abs=1e-12)
    assert tuple(pairs[np.argmin(c)]) == r.pair


def test_the_least_clearance_of_members_far_apart():
    """Ten upright bars 1 m apart along x (radius 0.1): nothing within the threshold 0, the least clearance
    0.8 m between neighbours all the same."""
    N = np.array([[x, 0, z] for x in range(10) for z in (0.0, 1.0)], float).T
    s = Structure.build(N, [[2 * i, 2 * i + 1] for i in range(10)], [], bar_radius=0.1)
    r = clearance(s, s.N)
    assert r.minimum == pytest.approx(0.8, abs=1e-12)
    assert abs(r.pair[1] - r.pair[0]) == 1 and len(r.close_pairs) == 0


def crossing_strings(x: float) -> tuple[Structure, np.ndarray]:
    """Two strings in the plane z = 0, s1 (0,0)-(2,2) and s2 from (2,0) to (x,2), each tied to pinned nodes,
    and a bar far away; with x = 0 they cross at (1, 1, 0). Returns the structure built at x = 3 (apart)
    and the shape with s2's end at x."""
    def nodes(x2: float) -> np.ndarray:
        return np.array([[0, 0, 0], [2, 2, 0], [2, 0, 0], [x2, 2, 0], [5, 0, 0], [5, 2, 0]], float).T
    return Structure.build(nodes(3.0), [[4, 5]], [[0, 1], [2, 3]], pinned=[0, 1, 2, 3]), nodes(x)


def test_a_planar_crossing_is_contact():
    # built apart, then s2 swung across s1 in the plane: a crossing of centre lines is clearance 0
    s, N = crossing_strings(0.0)
    r = clearance(s, N)
    assert r.minimum == pytest.approx(0.0, abs=1e-15)
    assert r.labels == ("s1", "s2") and len(r.close_pairs) == 0  # 0 is not below the threshold 0
    assert len(clearance(s, N, threshold=1e-9).close_pairs) == 1
    np.testing.assert_allclose(r.points, [[1, 1, 0], [1, 1, 0]], atol=1e-15)


def test_the_designs_own_crossings_are_exempt_unless_counted():
    """A pair that crosses in the reference shape (a planar design's layers) is left out by default and
    measured with design_crossings="count"; pairs that do not cross there are always measured."""
    _, N = crossing_strings(0.0)
    crossed = Structure.build(N, [[4, 5]], [[0, 1], [2, 3]], pinned=[0, 1, 2, 3])  # built crossing
    model = member_pairs(crossed)
    assert model.exempt_pairs().tolist() == [[1, 2]]  # s1-s2 (members b1, s1, s2)
    assert (1, 2) not in {tuple(p) for p in model.pair_array()}
    assert clearance(crossed, N).labels != ("s1", "s2")  # exempt: the least is b1 to a string
    counted = clearance(crossed, N, pairs=member_pairs(crossed, design_crossings="count"))
    assert counted.minimum == 0.0 and counted.labels == ("s1", "s2")
    with pytest.raises(StructureError, match="design_crossings: unknown 'layers'"):
        member_pairs(crossed, design_crossings="layers")


# ---------------------------------------------------------------------------------------------- a run
def two_bars(z: float, radius: float = 0.05) -> tuple[Structure, np.ndarray]:
    """Bar b1 along x at height 0 and bar b2 along y over its middle at height z (m), radius each."""
    N = np.array([[0, 0, 0], [1, 0, 0], [0.5, -0.5, z], [0.5, 0.5, z]], float).T
    return Structure.build(N, [[0, 1], [2, 3]], [], bar_radius=[radius, radius]), N


def test_a_bar_passed_through_another_penetrates_at_the_right_frames():
    s, _ = two_bars(1.0)
    heights = 1.03 - 0.1 * np.arange(21)  # b2 falls through b1: 1.03 .. 0.03, -0.07 .. -0.97
    frames = np.stack([two_bars(z)[1] for z in heights])
    times = 0.01 * np.arange(21)
    run = run_clearance(s, frames, t=times, threshold=0.05)
    np.testing.assert_allclose(run.minimum, np.abs(heights) - 0.1, atol=1e-12)  # |z| less both radii
    assert (run.pair == [0, 1]).all()
    assert list(run.contact_frames) == [10, 11]  # |z| = 0.03 and 0.07 < 0.1
    assert sorted(set(run.close_frame)) == [9, 10, 11]  # and z = 0.13 (clearance 0.03 < 0.05); -0.17 is 0.07
    summary = run.summary()
    assert summary["first_contact_t"] == pytest.approx(0.10)
    assert summary["first_contact_pair"] == ["b1", "b2"]
    assert summary["deepest_penetration_m"] == pytest.approx(0.07, abs=1e-12)
    assert summary["deepest_penetration_t"] == pytest.approx(0.10)
    assert summary["contact_frames"] == 2
    assert set(run.arrays()) >= {"clearance_min", "clearance_pair"}


def test_a_run_that_never_touches_reports_no_contact():
    s, _ = two_bars(1.0)
    frames = np.stack([two_bars(z)[1] for z in (1.0, 0.8, 0.6)])
    summary = run_clearance(s, frames).summary()
    assert summary["first_contact_t"] is None and summary["deepest_penetration_m"] == 0.0
    assert summary["min_clearance_m"] == pytest.approx(0.5)


def test_the_ground_is_an_obstacle():
    s, N = two_bars(1.0)
    r = clearance(s, N, ground=-0.5)  # b1 at height 0, radius 0.05: 0.45 above the ground
    assert r.minimum == pytest.approx(0.45) and r.pair == (0, GROUND) and r.labels == ("b1", "ground")
    np.testing.assert_allclose(r.points[1], [0, 0, -0.5])
    heights = np.array([1.0, 0.0, -0.4, -0.6])
    run = run_clearance(s, np.stack([two_bars(z)[1] for z in heights]), ground=-0.5)
    # b2 at z: to b1 |z| - 0.1, to the ground z + 0.45; b1 to the ground 0.45
    np.testing.assert_allclose(run.minimum, [0.45, -0.1, 0.05, -0.15], atol=1e-12)
    assert run.pair.tolist() == [[0, GROUND], [0, 1], [1, GROUND], [1, GROUND]]


# ---------------------------------------------------------------------------------------------- input
@pytest.mark.parametrize("call, message", [
    (lambda s, N: clearance(s, np.where(np.arange(4) == 2, np.nan, N)), "N: holds a non-finite value"),
    (lambda s, N: clearance(s, N[:, :3]), "N: shape (3, 3), expected (3, 4)"),
    (lambda s, N: clearance(s, N, string_radius=-1.0), "string_radius: -1.0 must be a finite number >= 0"),
    (lambda s, N: clearance(s, N, threshold=float("inf")), "threshold: inf must be a finite number"),
    (lambda s, N: clearance(s, N, ground="low"), "ground: 'low' is not a number"),
    (lambda s, N: run_clearance(s, N), "N_samples: shape (3, 4), expected (T, 3, 4)"),
    (lambda s, N: run_clearance(s, np.stack([N, N]), t=[0.0]), "t: 1 times for 2 frames"),
    (lambda s, N: segment_distance([0, 0], [1, 0], [0, 0], [1, 0]), "P0: shape (1, 2), expected (k, 3)"),
])
def test_bad_input_is_refused_in_one_line(call, message):
    s, N = two_bars(1.0)
    with pytest.raises(StructureError) as err:
        call(s, N)
    assert message in str(err.value) and "\n" not in str(err.value)


def test_the_kernels_compile_once_whatever_arrays_they_are_given():
    s, N = two_bars(0.3)
    clearance(s, s.N)  # read-only
    clearance(s, N.tolist())
    run_clearance(s, np.stack([N, N])[:, :, :])  # views of one array
    clearance(s, np.asfortranarray(N).astype(np.float32))
    segment_distance(np.zeros((2, 3), np.int64), np.ones((2, 3)), np.ones((2, 3)).T.T, np.eye(3)[:2])
    assert len(kernels.member_clearance.signatures) == 1
    assert len(kernels.segment_distances.signatures) == 1
    assert collisions.GROUND == -1
