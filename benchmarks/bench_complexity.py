"""Wall time of the mass-against-complexity study (``structures.complexity``): building each iterated member
(compose recipe + prestress, Eq. 3.2) and minimal-mass sizing it (member forces: one convex program).

Run: ``python benchmarks/bench_complexity.py`` (about a minute). No test asserts a time. Three calls each, after a
warm-up call (cvxpy's import and first solve are not the study's cost).
"""

from __future__ import annotations

import time

from structures import complexity
from structures.strength import size_minimal_mass


def timed(fn, repeats: int = 3) -> list[float]:
    """Wall times of ``repeats`` calls, s (the machine is shared: the spread is reported, not hidden)."""
    out = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t)
    return out


def main() -> None:
    complexity.mass_study(q_max=1)  # warm-up
    cases = [("2D, q = 0..4 (T4: 46 bars; D4: 256 bars)", lambda: complexity.mass_study(q_max=4)),
             ("3D, q = 0..3 (T3: 37 bars; D3: 216 bars)", lambda: complexity.mass_study(q_max=3, dim=3)),
             ("2D best angles, 5 angles, q = 0..2", lambda: complexity.best_angles(q_max=2)),
             ("2D with stability, q = 0..2", lambda: complexity.mass_study(q_max=2, stability=True))]
    for name, fn in cases:
        times = timed(fn)
        print(f"{name:<45} best {min(times):5.2f} s, worst {max(times):5.2f} s (of {len(times)})")
    for op in complexity.OPS:  # the largest single design of the 2D table: build, then sizing
        t0 = time.perf_counter()
        s = complexity.iterated(op, 4, 1.0, 45.0 if op == "T" else 30.0)
        t1 = time.perf_counter()
        size_minimal_mass(s, complexity.end_loads(s, 1000.0), 2.0, "aluminium_6061_t6", "dyneema_sk75")
        t2 = time.perf_counter()
        print(f"{op}4 2D ({s.beta} bars, {s.alpha} strings): build {t1 - t0:.2f} s, sizing {t2 - t1:.2f} s")

if __name__ == "__main__":
    main()
