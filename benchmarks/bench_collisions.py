"""Wall time of member clearance (``structures.collisions``) per frame: the least clearance over every pair
of members sharing no node, and the pairs below a threshold, on the T2D1 arm and on random structures.

Run: ``python benchmarks/bench_collisions.py`` (a few seconds once the kernels are compiled; the first run
compiles them, ~5 s). Targets from issue 13: the arm's 82 members, all pairs, <= 50 us a frame; a 300-node
structure <= 1 ms a frame. No test asserts a time. Each figure is the best of 5 repeats of a pass over 200
frames (the shape jittered frame to frame so the sweep's order changes), divided by the frame count.

Columns: ``kernel`` the compiled sweep alone (``kernels.member_clearance``: what a control loop calls),
``clearance`` the public call per frame (checks, result object, closest points), ``run`` per frame of
``run_clearance`` over the 200 frames, ``all pairs`` the narrow phase on every listed pair with no broad
phase (``segment_distance`` on ``MemberPairs.pair_array()``) for comparison.
"""

from __future__ import annotations

import time

import numpy as np

from structures import collisions, presets
from structures.generators import random_structure
from structures.model import Structure

FRAMES = 200
THRESHOLD = 0.01  # m


def per_frame(fn, frames: int, repeats: int = 5) -> float:
    """Least wall time of ``repeats`` calls of ``fn`` (one pass over ``frames`` frames), per frame, s."""
    best = np.inf
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t)
    return best / frames


def jittered(s: Structure, scale: float, seed: int = 0) -> np.ndarray:
    """(FRAMES, 3, n) the structure's shape with a slow random drift of ``scale`` m (planar stays planar)."""
    rng = np.random.default_rng(seed)
    drift = np.cumsum(rng.normal(scale=scale / np.sqrt(FRAMES), size=(FRAMES, 3, s.n)), axis=0)
    if s.planar:
        drift[:, 2] = 0.0
    return np.ascontiguousarray(s.N[None] + drift)


def all_pairs(model: collisions.MemberPairs, pairs: np.ndarray, N: np.ndarray) -> float:
    """The least clearance by the narrow phase on every pair (no broad phase), m."""
    a, b = model.ends[pairs[:, 0]], model.ends[pairs[:, 1]]
    d = collisions.segment_distance(N[:, a[:, 0]].T, N[:, a[:, 1]].T, N[:, b[:, 0]].T, N[:, b[:, 1]].T).distance
    return float(np.min(d - model.radius[pairs[:, 0]] - model.radius[pairs[:, 1]]))


def row(name: str, s: Structure) -> None:
    model = collisions.member_pairs(s)
    frames = jittered(s, 0.05)
    pairs = model.pair_array()
    bp, bv = np.empty(2, np.int64), np.empty(3)
    hp, hv = np.empty((1024, 2), np.int64), np.empty((1024, 3))

    def kernel():
        for N in frames:
            collisions.kernels.member_clearance(N, model.ends, model.radius, model.exempt, THRESHOLD, bp, bv, hp,
                                                  hv)

    def public():
        for N in frames:
            collisions.clearance(s, N, pairs=model, threshold=THRESHOLD)

    def brute():
        for N in frames[:20]:
            all_pairs(model, pairs, N)

    for N in frames[:3]:  # the two measures agree
        assert abs(collisions.clearance(s, N, pairs=model).minimum - all_pairs(model, pairs, N)) < 1e-12
    k = per_frame(kernel, FRAMES)
    c = per_frame(public, FRAMES)
    r = per_frame(lambda: collisions.run_clearance(s, frames, threshold=THRESHOLD, pairs=model), FRAMES)
    b = per_frame(brute, 20)
    print(f"{name:36s} {s.n:5d} {model.count:7d} {len(pairs):8d} {k * 1e6:9.1f} {c * 1e6:10.1f} {r * 1e6:8.1f} "
          f"{b * 1e6:10.1f}")


def main() -> None:
    s = presets.build("tbar")
    collisions.clearance(s, s.N)  # compile (or load) the kernels first
    collisions.segment_distance(np.zeros(3), np.ones(3), np.ones(3), np.zeros(3))
    print(f"{'case':36s} {'nodes':>5s} {'members':>7s} {'pairs':>8s} {'kernel us':>9s} {'clearance us':>10s} "
          f"{'run us':>8s} {'all pairs us':>10s}")
    row("T2D1 arm, stowed (Sec. 4.3)", presets.build("t2d1-arm"))
    row("T_3D_1 k=4 (Sec. 4.2)", presets.build("tkd1", {"k": 4, "dim": 3}))
    row("T_3D_1 k=5 (Sec. 4.2)", presets.build("tkd1", {"k": 5, "dim": 3}))
    for n, k in ((300, 1), (300, 3)):
        s = random_structure(n, class_k=k, seed=0)
        row(f"random class-{k}, {s.n} nodes", s)


if __name__ == "__main__":
    main()
