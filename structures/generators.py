"""Random structures for tests and benchmarks: Class-1 bar sets and Class-k clusters tied by strings."""

from __future__ import annotations

import numpy as np

from .model import Structure

__all__ = ["random_structure"]


def random_structure(n_nodes: int, class_k: int = 1, seed: int = 0, strings_per_node: float = 2.0,
                     pinned: int = 0, planar: bool = False,
                      rest_fraction: tuple[float, float] = (0.7, 0.95)) -> Structure:
    """A random tensegrity-like structure of about ``n_nodes`` nodes.

    Class 1: disjoint bars. Class k >= 2: clusters of k + 1 nodes, a hub joined to k tips (a Class-k joint,
    like the 3D T-bar's centre), plus a closing bar between two tips when k >= 3 so that clusters also hold
    Class-2 joints and loops. Strings join random node pairs (about ``strings_per_node`` per node, none
    doubling a bar) with rest lengths at ``rest_fraction`` (default 70-95 %) of their length, so all start
    taut. Bar masses 0.5-2 kg,
    radii 0-0.05 m, stiffness 20-200 N/m, damping 0. The first ``pinned`` nodes are pinned.

    Node positions: (3, n) uniform in a box of side ~ n^(1/3) m (z = 0 when ``planar``).
    """
    rng = np.random.default_rng(seed)
    size = max(2, class_k + 1)
    clusters = max(1, int(round(n_nodes / size)))
    n = clusters * size
    side = max(2.0, n ** (1.0 / 3.0) * 1.5)
    bars: list[tuple[int, int]] = []
    N = np.zeros((3, n))
    for c in range(clusters):
        base = c * size
        centre = rng.uniform(0, side, 3)
        if planar:
            centre[2] = 0.0
        N[:, base] = centre
        for j in range(1, size):
            d = rng.normal(size=3)
            if planar:
                d[2] = 0.0
            d *= rng.uniform(0.6, 1.2) / np.linalg.norm(d)
            N[:, base + j] = centre + d
        if class_k == 1:
            bars.append((base, base + 1))
        else:
            bars += [(base, base + j) for j in range(1, size)]
            if class_k >= 3:
                bars.append((base + 1, base + 2))
    taken = {tuple(sorted(b)) for b in bars}
    strings: list[tuple[int, int]] = []
    target = int(strings_per_node * n / 2 * 2)
    tries = 0
    while len(strings) < target and tries < 50 * target:
        tries += 1
        a, b = (int(v) for v in rng.choice(n, 2, replace=False))
        key = (min(a, b), max(a, b))
        if key in taken or np.linalg.norm(N[:, a] - N[:, b]) < 0.2:
            continue
        taken.add(key)
        strings.append(key)
    S = np.array(strings).reshape(-1, 2)
    lengths = np.linalg.norm(N[:, S[:, 1]] - N[:, S[:, 0]], axis=0)
    return Structure.build(
        N, bars, S,
        bar_mass=rng.uniform(0.5, 2.0, len(bars)), bar_radius=rng.uniform(0.0, 0.05, len(bars)),
        stiffness=rng.uniform(20.0, 200.0, len(S)), rest_length=lengths * rng.uniform(*rest_fraction, len(S)),
        pinned=range(pinned), name=f"random class-{class_k} ({n} nodes, seed {seed})",
        meta={"generator": "random_structure", "n_nodes": n_nodes, "class_k": class_k, "seed": seed},
    )
