"""MJCF export: MuJoCo runs of the exported model follow our own free responses.

Measured on this machine (MuJoCo 4.0.0, RK4 at timestep 1e-4 against ``simulate(..., dt=1e-4)``, 1 s,
every 10 ms, largest node-coordinate difference):

- T-bar (Class 1, no constraints), perturbed as in assets/tbar_free.json: 3.0e-10 m.
- D-bar (Class 2, a closed loop of four connects), assets/dbar_free.json: 3.1e-9 m in the plane of motion
  (joints held to 2.3e-9 m) with the default ``solref`` (-1e7, -6e3) / ``solimp`` 0.9999; MuJoCo's default
  "0.02 1" gives 1.5e-5 m. Out of the plane the planar D-bar is unstable (its folding mode grows about
  1e10-fold in 1 s in our model too), so MuJoCo's round-off of ~1e-16 in z shows up as a ~4e-6 m fold
  at t = 1 s; ours stays exactly planar by symmetry. The test compares x, y and checks that z is that fold.
- Double pendulum under gravity (Class 2 with a pin, assets/double_pendulum.json): 9.9e-10 m.
- The same with damped strings (T-bar, z = 0.5 N s/m, all taut: 2.9e-10 m) and thick bars (D-bar, r = 0.1 m:
  3.1e-9 m; double pendulum, r = 0.2 m: 9.5e-10 m). Damped cases keep every string taut: MuJoCo's tendon
  damping also acts on a slack tendon, Eq. A.2 gives a slack string no force.

The assertions sit a little above these figures.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from structures.export.mjcf import node_site_names, structure_to_mjcf, write_mjcf
from structures.formats import build_preset, load_scenario
from structures.model import Structure
from structures.simulate import simulate

mujoco = pytest.importorskip("mujoco")

ASSETS = Path(__file__).resolve().parents[1] / "assets"
DT = 1e-4
SAMPLE = 0.01  # s between compared samples


def _compare(scenario: str, duration: float = 1.0, **changes):
    """(ours (T, 3, n), MuJoCo's (T, 3, n)) node positions every SAMPLE s over ``duration``, and the largest
    joint (connect) violation seen in MuJoCo, m; ``changes`` replace fields of the scenario's structure
    (damping, bar_radius). Damped strings must stay taut in our run (checked): MuJoCo damps slack tendons,
    Eq. A.2 does not."""
    sc = load_scenario(ASSETS / scenario)
    s = sc.structure.replace(**changes) if changes else sc.structure
    tr = simulate(s, duration=duration, dt=DT, initial_nodes=sc.initial_nodes, gravity=sc.gravity,
                  output_dt=SAMPLE)
    assert tr.ok
    if np.any(s.damping > 0):
        L = np.linalg.norm(tr.N[:, :, s.strings[:, 1]] - tr.N[:, :, s.strings[:, 0]], axis=1)
        assert (L - s.rest_length).min() > 0 and tr.gamma.min() > 0, "a damped string went slack"
    m = mujoco.MjModel.from_xml_string(structure_to_mjcf(s, timestep=DT, gravity=sc.gravity,
                                                         initial_nodes=tr.N[0]))
    d = mujoco.MjData(m)
    ids = [m.site(name).id for name in node_site_names(s)]
    mujoco.mj_forward(m, d)
    out, viol = [], 0.0
    for k in range(len(tr.t)):
        if k:
            mujoco.mj_step(m, d, nstep=int(round(SAMPLE / DT)))
        out.append(d.site_xpos[ids].T.copy())
        if d.ne:
            viol = max(viol, float(np.abs(d.efc_pos[:d.ne]).max()))
    return tr.N, np.array(out), viol


def test_tbar_class1_matches_to_1e8():
    ours, theirs, _ = _compare("tbar_free.json")
    err = np.abs(ours - theirs).max()
    assert err < 1e-8, err  # measured 3.0e-10 m; the brief's bound is 1e-6 m


def test_dbar_class2_matches_in_plane():
    ours, theirs, viol = _compare("dbar_free.json")
    err = np.abs(ours[:, :2] - theirs[:, :2]).max()
    assert err < 1e-8, err  # measured 3.1e-9 m
    assert viol < 1e-8, viol  # measured 2.3e-9 m
    assert np.all(ours[:, 2] == 0.0)
    z = theirs[-1, 2]
    # the out-of-plane departure is the unstable folding mode seeded by round-off: n1, n3 one way, n2, n4
    # the other, all of one size, still small after 1 s
    assert np.abs(z).max() < 1e-4
    assert np.allclose(z, z[0] * np.array([1, -1, 1, -1]), rtol=1e-3, atol=1e-12)


def test_double_pendulum_class2_pinned_with_gravity():
    ours, theirs, viol = _compare("double_pendulum.json")
    err = np.abs(ours - theirs).max()
    assert err < 5e-9, err  # measured 9.9e-10 m
    assert viol < 2e-9, viol


def test_tbar_with_damped_strings_matches():
    """Damped strings (z = 0.5 N s/m; every string stays taut, so MuJoCo's damping of slack tendons never
    acts): measured 2.9e-10 m, as undamped (and 0.15 m from the undamped run)."""
    ours, theirs, _ = _compare("tbar_free.json", damping=np.full(4, 0.5))
    err = np.abs(ours - theirs).max()
    assert err < 1e-8, err
    undamped, _, _ = _compare("tbar_free.json")
    assert np.abs(undamped - ours).max() > 0.05  # the damping matters in this run


@pytest.mark.parametrize("scenario,radius,bound", [("dbar_free.json", 0.1, 1e-8),
                                                   ("double_pendulum.json", 0.2, 5e-9)])
def test_thick_bars_match(scenario, radius, bound):
    """Thick bars (J's radius term, Eq. 2.12, against MuJoCo's diaginertia m l^2/12 + m r^2/4) in motions
    that turn the bars (the T-bar's free response only translates them): the D-bar in its plane (3.1e-9 m;
    9.6 mm from the thin-bar run) and the pinned double pendulum under gravity (9.5e-10 m; 27 mm)."""
    sc = load_scenario(ASSETS / scenario)
    ours, theirs, viol = _compare(scenario, bar_radius=np.full(sc.structure.beta, radius))
    err = np.abs(ours[:, :2] - theirs[:, :2]).max()  # the D-bar's out-of-plane fold: see above
    assert err < bound, err
    assert viol < 1e-8, viol
    thin, _, _ = _compare(scenario)
    assert np.abs(thin - ours).max() > 1e-3  # the radius matters in this run


def test_string_force_is_one_sided_and_matches_k_times_stretch():
    """MuJoCo's two-value springlength "0 rho": no force while |s| <= rho, k (|s| - rho) beyond."""
    s = Structure.from_points([[0, 0, 0], [1.0, 0, 0], [3.0, 0, 0]], bars=[(0, 1)], strings=[(1, 2)],
                        stiffness=50.0, rest_length=1.5, pinned=[2])
    m = mujoco.MjModel.from_xml_string(structure_to_mjcf(s))
    assert np.allclose(m.tendon_lengthspring[0], [0.0, 1.5])
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    assert d.ten_length[0] == pytest.approx(2.0)
    # passive force on the bar's free joint: +x pull of 50 * (2 - 1.5) = 25 N (no torque about the centre
    # along z would need an offset; the pull acts at the bar's +x end, giving no moment about x/y either)
    assert d.qfrc_passive[0] == pytest.approx(25.0)
    assert np.allclose(d.qfrc_passive[1:3], 0.0)
    slack = s.replace(rest_length=np.array([2.5]))
    d2 = mujoco.MjData(m2 := mujoco.MjModel.from_xml_string(structure_to_mjcf(slack)))
    mujoco.mj_forward(m2, d2)
    assert np.allclose(d2.qfrc_passive, 0.0)


def test_inertia_and_encoding_of_the_arm(tmp_path):
    """Every bar is a free body with mass m and transverse inertia m l^2/12 + m r^2/4 (Eq. 2.12); every extra
    bar end at a shared node is one connect; pinned nodes connect to world sites; the file loads."""
    s = build_preset("t2d1-arm", {"gamma_min": 5.0, "damping": 0.5})
    s = s.replace(bar_radius=np.full(s.beta, 0.01))
    path = tmp_path / "arm.xml"
    write_mjcf(s, path, gravity=[0, 0, -9.81])
    m = mujoco.MjModel.from_xml_path(str(path))
    pm = s.pinned_mask
    active = [i for i, (a, b) in enumerate(s.bars) if not (pm[a] and pm[b])]
    assert m.njnt == len(active) and m.ntendon == s.alpha
    for i in range(s.beta):
        b = m.body(f"bar{i}")
        l, mass, r = s.bar_lengths[i], s.bar_mass[i], s.bar_radius[i]
        assert b.mass[0] == pytest.approx(mass)
        I = mass * l**2 / 12 + mass * r**2 / 4
        assert np.allclose(b.inertia, [I, I, 1e-6 * I], rtol=1e-12)
        assert I == pytest.approx(s.J[i] * l**2)
    ends_free = sum(1 for i in active for j in s.bars[i] if not pm[j])
    free_nodes_on_bars = len({int(j) for i in active for j in s.bars[i] if not pm[j]})
    pinned_ends = sum(1 for i in active for j in s.bars[i] if pm[j])
    assert m.neq == (ends_free - free_nodes_on_bars) + pinned_ends
    assert np.allclose(m.opt.gravity, [0, 0, -9.81])
    # sites sit where the nodes are
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    X = np.array([d.site(nm).xpos for nm in node_site_names(s)]).T
    assert np.abs(X - s.N).max() < 1e-12


def test_free_point_mass_node_moves_under_gravity():
    s = Structure.build([[0, 0, 0], [1.0, 0, 0]], strings=[(0, 1)], node_mass=[0.0, 2.0], pinned=[0],
                        stiffness=10.0, rest_length=1.0)
    m = mujoco.MjModel.from_xml_string(structure_to_mjcf(s, gravity=[0, 0, -9.81]))
    d = mujoco.MjData(m)
    mujoco.mj_step(m, d, nstep=1000)  # 0.1 s
    tr = simulate(s, duration=0.1, dt=1e-4, gravity=[0, 0, -9.81])
    assert np.abs(d.site("node1").xpos - tr.N[-1][:, 1]).max() < 1e-9


# ============================================================================ a scenario's state and gravity
def _mujoco_run(m, s: Structure, duration: float, key: bool = True) -> np.ndarray:
    """(T, 3, n) node positions every SAMPLE s over ``duration`` in MuJoCo, from the model's keyframe
    (``key``) or from qpos0."""
    d = mujoco.MjData(m)
    if key:
        mujoco.mj_resetDataKeyframe(m, d, 0)
    mujoco.mj_forward(m, d)
    ids = [m.site(name).id for name in node_site_names(s)]
    out = [d.site_xpos[ids].T.copy()]
    for _ in range(int(round(duration / SAMPLE))):
        mujoco.mj_step(m, d, nstep=int(round(SAMPLE / DT)))
        out.append(d.site_xpos[ids].T.copy())
    return np.array(out)


def _ours(sc, duration: float):
    """Our run of the scenario as ``tensegrity simulate`` runs it, at MuJoCo's step, sampled every SAMPLE s."""
    return simulate(sc.structure, **(sc.simulate_kwargs() | {"duration": duration, "dt": DT, "output_dt": SAMPLE}))


def test_export_of_tbar_free_starts_mujoco_at_the_scenarios_state(tmp_path):
    from studio.cli import main

    xml = tmp_path / "x.xml"
    assert main(["export", str(ASSETS / "tbar_free.json"), "--mjcf", str(xml)]) == 0
    m = mujoco.MjModel.from_xml_path(str(xml))
    sc = load_scenario(ASSETS / "tbar_free.json")
    s = sc.structure
    assert m.nkey == 1 and m.key(0).name == "initial"
    assert np.allclose(m.opt.gravity, [0, 0, 0])  # the file has no gravity
    theirs = _mujoco_run(m, s, 0.2)
    assert np.abs(theirs[0] - sc.initial_nodes).max() < 1e-12  # the file's displaced start, not N
    assert np.abs(theirs[0] - s.N).max() > 0.4
    ours = _ours(sc, 0.2)
    assert ours.ok and np.abs(ours.N - theirs).max() < 1e-8
    assert np.abs(theirs[:, 0] - theirs[0, 0]).max() > 0.05  # it moves (oscillates), as ours
    # without the keyframe MuJoCo would start at the reference shape, in equilibrium: nothing moves
    still = _mujoco_run(m, s, 0.2, key=False)
    assert np.abs(still - s.N).max() < 1e-6


def test_export_of_double_pendulum_carries_its_gravity_and_falls(tmp_path):
    from studio.cli import main

    xml = tmp_path / "y.xml"
    assert main(["export", str(ASSETS / "double_pendulum.json"), "--mjcf", str(xml)]) == 0
    m = mujoco.MjModel.from_xml_path(str(xml))
    sc = load_scenario(ASSETS / "double_pendulum.json")
    g = np.array(json.loads((ASSETS / "double_pendulum.json").read_text())["gravity"], dtype=float)
    assert np.linalg.norm(g) > 9 and np.allclose(m.opt.gravity, g)
    theirs = _mujoco_run(m, sc.structure, 0.2, key=m.nkey > 0)
    drop = np.einsum("tin,i->tn", theirs - theirs[0], g / np.linalg.norm(g))
    assert drop[-1].max() > 0.05  # the free end falls along gravity
    ours = _ours(sc, 0.2)
    assert ours.ok and np.abs(ours.N - theirs).max() < 1e-8


@pytest.mark.parametrize("scenario", ["tbar_free.json", "double_pendulum.json", "dbar_free.json"])
def test_a_moving_initial_state_becomes_the_keyframe(scenario):
    """A state with velocities (our own run's at t = 0.1 s) as the scenario's start: MuJoCo from the keyframe
    follows our run on from there (free bars, a pinned chain, a closed loop of connects)."""
    from structures.export.mjcf import scenario_to_mjcf

    sc = load_scenario(ASSETS / scenario)
    first = _ours(sc, 0.2)
    k = int(round(0.1 / SAMPLE))
    assert np.abs(first.Nd[k]).max() > 0.1  # it is moving there
    moving = sc.replace(initial_nodes=first.N[k], initial_velocities=first.Nd[k])
    m = mujoco.MjModel.from_xml_string(scenario_to_mjcf(moving, timestep=DT))
    theirs = _mujoco_run(m, sc.structure, 0.1)
    ours = first.N[k:]
    if scenario == "dbar_free.json":  # out of its plane the planar D-bar is unstable (see the module doc)
        ours, theirs = ours[:, :2], theirs[:, :2]
    assert np.abs(theirs - ours).max() < 1e-8


def test_export_says_that_a_scenarios_loads_are_not_in_the_model(tmp_path, capsys):
    from studio.cli import main

    d = json.loads((ASSETS / "double_pendulum.json").read_text())
    n = load_scenario(ASSETS / "double_pendulum.json").structure.n
    d["external_forces"] = [[0.0, 0.0, 1.0]] * n
    src = tmp_path / "loaded.json"
    src.write_text(json.dumps(d))
    assert main(["export", str(src), "--mjcf", str(tmp_path / "m.xml")]) == 0
    err = capsys.readouterr().err
    assert "warning: --mjcf:" in err and "external_forces are not in the model" in err
    assert np.allclose(mujoco.MjModel.from_xml_path(str(tmp_path / "m.xml")).opt.gravity, d["gravity"])


def test_export_of_a_run_folder_carries_the_runs_gravity_and_first_state(tmp_path):
    """``export RUN --mjcf``: the model of a run holds the gravity the run had (summary.json) and the run's
    first sample as the keyframe, so MuJoCo replays the run: the double pendulum falls as ours did."""
    from studio.cli import main

    run = tmp_path / "run"
    assert main(["simulate", str(ASSETS / "double_pendulum.json"), "--out", str(run), "--duration", "0.2",
                 "--dt", str(DT), "--output-dt", str(SAMPLE), "--quiet"]) == 0
    summary = json.loads((run / "summary.json").read_text())
    g = np.array(json.loads((ASSETS / "double_pendulum.json").read_text())["gravity"], dtype=float)
    assert np.allclose(summary["gravity_m_s2"], g)
    xml = tmp_path / "run.xml"
    assert main(["export", str(run), "--mjcf", str(xml)]) == 0
    m = mujoco.MjModel.from_xml_path(str(xml))
    assert np.allclose(m.opt.gravity, g) and m.nkey == 1
    with np.load(run / "trajectory.npz") as z:
        N = z["N"]
    theirs = _mujoco_run(m, load_scenario(ASSETS / "double_pendulum.json").structure, 0.2)
    assert np.abs(theirs[0] - N[0]).max() < 1e-12
    assert np.abs(theirs - N).max() < 1e-8 and np.abs(N[-1] - N[0]).max() > 0.05  # it falls, as ours


def test_a_run_folder_without_gravity_exports_none(tmp_path):
    from studio.cli import main

    run = tmp_path / "free"
    assert main(["simulate", str(ASSETS / "tbar_free.json"), "--out", str(run), "--duration", "0.05",
                 "--quiet"]) == 0
    assert json.loads((run / "summary.json").read_text())["gravity_m_s2"] is None
    assert main(["export", str(run), "--mjcf", str(tmp_path / "f.xml")]) == 0
    m = mujoco.MjModel.from_xml_path(str(tmp_path / "f.xml"))
    assert np.allclose(m.opt.gravity, 0.0) and m.nkey == 1
