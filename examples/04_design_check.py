"""A design and its control problem (Sec. 3.8): the D-bar pinned at n1, asked to drive n3 to (0.5, 0.5) m.
The diagnosis (Sec. 3.4) finds the program infeasible and suggests the strings that fix it, as the thesis
added two by hand.

    python examples/04_design_check.py
"""

from structures import presets, statics
from structures.diagnostics import diagnose
from structures.formats import control_from_dict

s = presets.build("dbar", {"dim": 2, "pinned": [0]})  # the D-bar of Sec. 2.9, n1 pinned
print(f"{s.name}: {s.n} nodes, {s.beta} bars, {s.alpha} strings, class {s.class_k}, DOF {s.dof}")
print(f"equilibrium residual {statics.equilibrium_residual(s):.1e} N (Eq. 3.2)")

control = {"objectives": [{"kind": "position", "nodes": [2], "axes": "xy", "target": [[0.5, 0.5]],
                           "trajectory": {"type": "hold"}, "psi": 1, "theta": 1}]}  # files count from 0: n3
spec = control_from_dict(control, s, source="example")
for line in diagnose(s, spec).lines():  # rank, redundant rows, feasibility, strings that would fix it
    print(line)
