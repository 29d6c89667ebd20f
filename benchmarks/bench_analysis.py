"""Wall time of the modal analysis (``structures.analysis``): building the linearised problem (K, the bars'
motion space, reduced K and M) and solving it, for the thesis's structures and random Class-k ones.

Run: ``python benchmarks/bench_analysis.py`` (about half a minute). Targets from issue 11: the arm's modes
<= 50 ms, a 300-node structure's <= 2 s. No test asserts a time. Best of 3 (each call builds and solves).

Random structures have no prestress (``statics.prestress`` finds none), so they are analysed under the dead
loads W that balance their strings at rest (lambda = 0): an equilibrium the analysis accepts as any other.
"""

from __future__ import annotations

import time

import numpy as np

from structures import analysis, presets, statics
from structures.generators import random_structure
from structures.model import Structure


def balancing_loads(s: Structure) -> np.ndarray:
    """(3, n) node loads W, N, that hold ``s`` in equilibrium at rest with no bar force: W = S diag(gamma) Cs."""
    g = statics.force_densities(s)
    T = (s.N[:, s.strings[:, 1]] - s.N[:, s.strings[:, 0]]) * g
    W = np.zeros((3, s.n))
    for d in range(3):
        W[d] = np.bincount(s.strings[:, 1], T[d], s.n) - np.bincount(s.strings[:, 0], T[d], s.n)
    return W


def best_of(fn, repeats: int = 3) -> float:
    """Least wall time of ``repeats`` calls, s."""
    best = np.inf
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t)
    return best


def cases() -> list[tuple[str, Structure, np.ndarray | None]]:
    out = [("T-bar 2D (Sec. 2.8)", presets.build("tbar"), None),
           ("D-bar 3D (Sec. 4.2)", presets.build("dbar", {"dim": 3}), None),
           ("T2D1 arm, stowed (Sec. 4.3)", presets.build("t2d1-arm"), None),
           ("T_3D_1 k=4 (110 nodes)", presets.build("tkd1", {"k": 4, "dim": 3}), None),
           ("T_3D_1 k=5 (222 nodes)", presets.build("tkd1", {"k": 5, "dim": 3}), None)]
    for n, k in ((300, 1), (300, 3), (600, 3)):
        s = random_structure(n, class_k=k, seed=0, pinned=3)
        out.append((f"random class-{k}, {s.n} nodes, loaded", s, balancing_loads(s)))
    return out


def main() -> None:
    analysis.modes(presets.build("tbar"))  # compile the string-law kernel first
    print(f"{'case':44s} {'coords':>6s} {'dof':>5s} {'build ms':>9s} {'solve ms':>9s} {'modes ms':>9s} "
          f"{'10 lowest ms':>12s}  lowest f > 0, Hz")
    for name, s, W in cases():
        model = analysis.modal_model(s, W=W)
        build = best_of(lambda: analysis.modal_model(s, W=W))
        solve = best_of(lambda: analysis.modes(s, model=model))
        full = best_of(lambda: analysis.modes(s, W=W))
        low = best_of(lambda: analysis.modes(s, W=W, count=10))
        f = analysis.modes(s, model=model).frequencies_hz
        pos = f[f > 0]
        print(f"{name:44s} {3 * len(s.free):6d} {len(model.Kr):5d} {build * 1e3:9.1f} {solve * 1e3:9.1f} "
              f"{full * 1e3:9.1f} {low * 1e3:12.1f}  {pos.min() if len(pos) else float('nan'):.4g}")


if __name__ == "__main__":
    main()
