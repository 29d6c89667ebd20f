"""Wall time of the studio's Check: ``structures.diagnostics.diagnose`` with suggestions (max_candidates=400,
what the Objectives panel asks), screened (the default) and exhaustive (every candidate string solved, the
search before the screen), with the number of LP feasibility solves each made.

Run: ``python benchmarks/bench_diagnostics.py`` (about a minute; the exhaustive T_3D_1 case is most of it).
Targets from the studio issue: the arm <= 2 s, T_3D_1 (k = 3) <= 5 s. No test asserts a time.
"""

from __future__ import annotations

import time

import structures.diagnostics as diagnostics
from structures import formats, presets
from studio.panels.objectives import deployment_default_x1
from studio.session import arm_control

CANDIDATES = 400


def _position(s, nodes, offset):
    """Hold position objective: ``nodes`` (0-based) moved by ``offset`` (x, y) m."""
    target = (s.N[:2, nodes].T + offset).tolist()
    return {"objectives": [{"kind": "position", "nodes": nodes, "axes": "xy", "target": target,
                            "trajectory": {"type": "hold"}}]}


def cases():
    arm = presets.build("t2d1-arm")
    t3 = presets.build("tkd1", {"k": 3, "dim": 3})
    t3p = t3.replace(pinned=(0,))
    return [
        ("arm, its deployment objective (x1 = 7 m)", arm, arm_control()),
        ("arm, n2 to accelerate 1 m/s^2 in x, y and z (infeasible)", arm,
         {"objectives": [{"kind": "acceleration", "nodes": [1], "axes": "xyz", "target": [[1.0, 1.0, 1.0]],
                          "trajectory": {"type": "hold"}}]}),
        ("T_3D_1 k=3, nothing pinned, deployment x1 = 7 m (the old default)", t3, arm_control(x1=7.0)),
        (f"T_3D_1 k=3, n1 pinned, deployment x1 = {deployment_default_x1(t3p):g} m (the default)", t3p,
         arm_control(x1=deployment_default_x1(t3p))),
        ("T_3D_1 k=3, nothing pinned, n6, n11, n21 moved (0.3, 0.2) m", t3, _position(t3, [5, 10, 20], [0.3, 0.2])),
        ("T_3D_1 k=3, n1 pinned, n6, n11, n21 moved (0.3, 0.2) m", t3p, _position(t3p, [5, 10, 20], [0.3, 0.2])),
    ]


def timed(s, spec, exhaustive: bool) -> tuple[float, int, diagnostics.Diagnostics]:
    count = [0]
    real = diagnostics._feasible

    def counting(*args):
        count[0] += 1
        return real(*args)

    diagnostics._feasible = counting
    try:
        t0 = time.perf_counter()
        d = diagnostics.diagnose(s, spec, suggest=True, max_candidates=CANDIDATES, exhaustive=exhaustive)
        return time.perf_counter() - t0, count[0], d
    finally:
        diagnostics._feasible = real


def main() -> None:
    warm = presets.build("tbar")
    diagnostics.diagnose(warm, formats.control_from_dict(_position(warm, [0], [0.1, 0.0]), warm, None, "warm-up"))
    print(f"{'case':<72} {'screened s':>10} {'LPs':>5} {'exhaustive s':>12} {'LPs':>5}  result")
    for name, s, control in cases():
        spec = formats.control_from_dict(control, s, None, "bench")
        fast = min((timed(s, spec, False) for _ in range(3)), key=lambda r: r[0])
        full = timed(s, spec, True)
        same = fast[2].suggestions == full[2].suggestions and \
            repr(fast[2].anchor_suggestions) == repr(full[2].anchor_suggestions)
        d = fast[2]
        result = (f"{'feasible' if d.feasible else 'infeasible'}, {len(d.suggestions)} strings, "
                  f"{len(d.anchor_suggestions)} anchor sets, {'same' if same else 'DIFFERENT'}")
        print(f"{name:<72} {fast[0]:>10.3f} {fast[1]:>5} {full[0]:>12.3f} {full[1]:>5}  {result}")


if __name__ == "__main__":
    main()
