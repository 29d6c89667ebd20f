"""Mass against complexity (thesis Sec. 4.1): a 1 m member under a 1 kN compressive load as one bar, as
T-iterations and as D-iterations (q = 1..4), each minimal-mass sized at safety factor 2 (aluminium bars,
Dyneema strings), at the presets' angles and at the best angle of a small sweep.

    python examples/06_mass_vs_complexity.py

- ``complexity.mass_study(length, load, q_max, alpha_T=, alpha_D=)``: the rows (op, q, counts, masses)
- ``complexity.best_angles(length, load, q_max, angles)``: the lightest design per q over the angles
- ``complexity.buckling_limit(material, SF)``: the P/L^2 below which buckling, not yield, sizes a bar
- ``mass_study(..., stability=True)``: the string mass that keeps each sized design stable under SF x P
"""

from structures import complexity

study = complexity.mass_study(length=1.0, load=1000.0, q_max=4, alpha_T=45.0, alpha_D=30.0, safety_factor=2.0)
print("\n".join(study.lines()))

best = complexity.best_angles(length=1.0, load=1000.0, q_max=2, angles=(10.0, 20.0, 30.0, 45.0, 60.0))
print("\nbest angle per q (sweep 10..60 deg):")
print("\n".join(best.lines()[1:]))

stable = complexity.mass_study(length=1.0, load=1000.0, q_max=2, stability=True)
print("\nstability of the sized designs (tangent stiffness under 2 x 1 kN, ends held as an Euler strut):")
print("\n".join(stable.lines()[1:]))

t = {r.q: r for r in study.rows if r.op == "T"}
d = {r.q: r for r in study.rows if r.op == "D"}
verdict = "lighter" if all(t[q].total_mass < d[q].total_mass for q in t) else "not always lighter"
print(f"\nT-iteration is {verdict} than D-iteration at every q here (T4 {t[4].relative:.3f}, D4 {d[4].relative:.3f} "
      f"of the bar): buckling governs (P/L^2 = 1e3 < {complexity.buckling_limit('aluminium_6061_t6', 2.0):.3g} N/m^2)")
