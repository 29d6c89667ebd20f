"""MuJoCo models (MJCF) of a structure: the same mechanics as :mod:`structures.dynamics`, for cross-checks
and for use in MuJoCo-based tools.

Encoding (one MJCF element per part of the thesis's model, Sections 2.4-2.6):

- **Bar** i -> body ``bar{i}`` with a ``freejoint``, its frame at the bar centre with +z along
  ``b_i = n_b - n_a``; a capsule geom (radius ``bar_radius``, or a visible minimum of 1 % of the length when
  that is 0; collisions off); an explicit ``inertial``: mass ``m`` and ``diaginertia = (I, I, eps I)`` with
  ``I = m l^2/12 + m r^2/4`` (Eq. 2.12: ``I = J l^2``, the rotational part of ``M = Cb^T J Cb + Cr^T m Cr``)
  and a tiny axial value ``eps = 1e-6`` (our bars have no spin about their axis; every force on a bar acts
  at a point of its axis, so no axial torque ever arises and the spin stays zero). A point mass on a bar's
  node is folded into that bar's inertial (mass, centre of mass and transverse inertia of the rigid
  composite), which is exactly its ``diag(node_mass)`` term in ``M``.
- **Nodes** are sites at the bar ends (``pos = 0 0 -+l/2``). Node j is represented by the site ``node{j}``
  on the first bar that uses it (lowest bar index); every other bar meeting there carries a copy
  ``node{j}_bar{i}``. Node positions in MuJoCo are therefore ``data.site("node{j}").xpos``
  (:func:`node_site_names`).
- **Shared nodes** (Class k > 1): each extra copy is tied to ``node{j}`` by an ``<equality><connect site1
  site2/>`` constraint. This is the thesis's own split-node form ``N P = D`` (Eq. 2.40): one node copy per
  bar, held together by joint forces. A kinematic tree of ball joints would make tree joints exact but
  needs loop closures anyway (the D-bar and the arm are loops), depends on an arbitrary spanning tree and
  changes the coordinates; the uniform free-body-plus-connect encoding keeps every bar's pose in world
  coordinates and every joint in one place. The price is MuJoCo's soft constraints: the joints are held to
  the accuracy ``solref``/``solimp`` allow (see :func:`structure_to_mjcf`).
- **Pinned nodes**: a world site ``pin{j}`` and a ``connect`` from every bar site at that node to it. A bar
  pinned at both ends carries no dynamics (as in our solver) and becomes a fixed body (no joint).
- **Free point masses** (a node on no bar) -> a small sphere body ``mass{j}`` with three slide joints (a
  point has no rotation) and site ``node{j}``.
- **String** j -> spatial tendon ``string{j}`` between the two node sites, ``stiffness = k``,
  ``damping = z`` and ``springlength = "0 rho"``: MuJoCo's two-value spring length is a dead band, zero force
  for ``0 <= |s| <= rho`` and tension ``k (|s| - rho)`` for ``|s| > rho`` (a string cannot push), as
  App. A. **How the exported model differs**: MuJoCo's tendon damping ``-z d|s|/dt`` acts at every length,
  slack or taut, so a damped string (``z > 0``) in MuJoCo pulls while slack and lengthening and pushes while
  shortening; App. A (``structures.strings``) gives a slack string no force at all, however fast it
  lengthens, and never a push (measured: two 1 kg point masses on a string 0.5 m slack, separating at
  2 m/s with z = 5 N s/m, get 10 N from MuJoCo's tendon, 0 from App. A). The exporter does not work around
  it: compare damped structures only while every string stays taut with a positive force density.
  Undamped strings (``z = 0``) follow the same law exactly.

A scenario's initial state (``initial_nodes``, ``initial_velocities``) is a keyframe ``<key name="initial"
qpos=... qvel=...>`` (:func:`scenario_to_mjcf`; start there with ``mujoco.mj_resetDataKeyframe(model, data,
0)``): per free bar its centre and orientation, the centre's velocity (world frame) and its angular velocity
``b x b' / |b|^2`` (body frame, as MuJoCo's free joints take it); per free point mass its displacement and
velocity. Bars keep their reference lengths and the velocity along a bar is dropped, so a state that is
not on the bar lengths is projected onto them (pinned nodes are held by their connects).
Gravity is a model option (our ``simulate(..., gravity=g)``); constant node forces ``W`` are not encoded
(apply them through ``data.xfrc_applied`` / ``qfrc_applied``). Contacts are disabled: bars pass through each
other in our model too.
"""

from __future__ import annotations

import math
import os
from typing import TYPE_CHECKING, Any
from xml.sax.saxutils import quoteattr

import numpy as np

from ..fileio import atomic_write_text
from ..model import Structure, StructureError
from . import colors

if TYPE_CHECKING:
    from ..formats import Scenario

__all__ = ["DEFAULT_SOLIMP", "default_solref", "node_site_names", "structure_to_mjcf", "write_mjcf",
           "scenario_to_mjcf", "write_scenario_mjcf", "KEYFRAME"]

#: The name of the keyframe that holds a scenario's initial state.
KEYFRAME = "initial"

#: Joint (connect) constraint impedance: 0.9999, the hardest MuJoCo allows (it clamps d to [1e-4, 0.9999]).
DEFAULT_SOLIMP = (0.9999, 0.9999, 0.001, 0.5, 2.0)
#: Joint reference dynamics in MuJoCo's direct form ``solref = (-stiffness, -damping)`` (per unit effective
#: mass), scaled with the timestep: stiffness ``0.1 / timestep^2`` (a time constant of ~3.2 steps; at
#: ``1 / timestep^2`` RK4 runs into its stability edge and the error grows) and damping ratio 0.95. At
#: timestep 1e-4 that is (-1e7, -6e3): the D-bar's joints stay within ~2e-9 m and its nodes within ~3e-9 m
#: of ours over 1 s (tests/test_export_mjcf.py); MuJoCo's default "0.02 1" gives 1.5e-5 m.
SOLREF_STIFFNESS_STEPS = 0.1
SOLREF_DAMPING_RATIO = 0.95


def default_solref(timestep: float) -> tuple[float, float]:
    """The connect constraints' ``solref`` for ``timestep`` (s): ``(-0.1/dt^2, -2 * 0.95 * sqrt(0.1)/dt)``."""
    k = SOLREF_STIFFNESS_STEPS / timestep**2
    return (-k, -2.0 * SOLREF_DAMPING_RATIO * math.sqrt(k))

_AXIAL = 1e-6  # axial inertia relative to the transverse one (no spin about a bar's axis)
_VISIBLE = 0.01  # capsule radius when the bar's radius is 0, relative to its length


def _f(x: float) -> str:
    """A float as MJCF text, exactly (shortest repr that round-trips)."""
    x = float(x)
    if x == 0.0:
        return "0"
    return repr(x)


def _v(a: Any) -> str:
    return " ".join(_f(x) for x in np.asarray(a, dtype=float).reshape(-1))


def _quat_z_to(u: np.ndarray) -> np.ndarray:
    """wxyz quaternion of the shortest rotation taking +z to the unit vector u."""
    u = np.asarray(u, dtype=float)
    u = u / np.linalg.norm(u)
    w = 1.0 + u[2]
    if w < 1e-12:  # u = -z: half turn about x
        return np.array([0.0, 1.0, 0.0, 0.0])
    q = np.array([w, -u[1], u[0], 0.0])  # (1 + z.u, z x u)
    return q / np.linalg.norm(q)


def node_site_names(structure: Structure) -> list[str]:
    """The MJCF site that stands for each node (``node{j}``, or ``pin{j}`` for a pinned node on no bar):
    ``data.site(name).xpos`` is node j's position, m."""
    in_bar = np.zeros(structure.n, dtype=bool)
    in_bar[structure.bars.reshape(-1)] = True
    return [f"node{j}" if (in_bar[j] or not structure.pinned_mask[j]) else f"pin{j}" for j in range(structure.n)]


def _node_matrix(value: Any, n: int, field: str) -> np.ndarray:
    """A finite (3, n) node matrix, or StructureError naming ``field``."""
    a = np.array(value, dtype=float)
    if a.shape != (3, n) or not np.all(np.isfinite(a)):
        raise StructureError(f"{field}: expected a finite (3, {n}) node matrix, got shape {a.shape}")
    return a


def _keyframe(s: Structure, N: np.ndarray, V: np.ndarray, owner: np.ndarray) -> str:
    """The ``<key>`` of the state (N (3, n) m, V (3, n) m/s): qpos and qvel in the order the joints are
    written (free bars, then free point masses' slide joints); see the module docstring."""
    pm = s.pinned_mask
    qpos: list[float] = []
    qvel: list[float] = []
    for a, b in s.bars:
        if pm[a] and pm[b]:
            continue
        bvec, bdot = N[:, b] - N[:, a], V[:, b] - V[:, a]
        q = _quat_z_to(bvec)
        w, x, y, z = q
        R = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                      [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                      [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])
        omega = np.cross(bvec, bdot) / float(bvec @ bvec)  # world frame, rad/s
        qpos += [*(0.5 * (N[:, a] + N[:, b])), *q]
        qvel += [*(0.5 * (V[:, a] + V[:, b])), *(R.T @ omega)]
    for j in range(s.n):
        if owner[j] < 0 and not pm[j]:
            qpos += list(N[:, j] - s.N[:, j])
            qvel += list(V[:, j])
    return f'    <key name="{KEYFRAME}" qpos="{_v(qpos)}" qvel="{_v(qvel)}"/>'


def structure_to_mjcf(structure: Structure, *, timestep: float = 1e-4, gravity: Any = None,
                      integrator: str = "RK4", initial_nodes: Any = None,
                      key_nodes: Any = None, key_velocities: Any = None,
                      solref: tuple[float, float] | None = None,
                      solimp: tuple[float, ...] = DEFAULT_SOLIMP) -> str:
    """The MJCF text of ``structure`` (see the module docstring for the encoding).

    Args:
        structure: the structure; its ``N`` (3, n), m, sets the bar lengths and (by default) the pose.
        timestep: MuJoCo's step, s.
        gravity: (3,) m/s^2, or None for none (MuJoCo's own default would be -9.81 along z).
        integrator: MuJoCo integrator: "RK4", "Euler", "implicit" or "implicitfast".
        initial_nodes: (3, n) m, the configuration the bodies are placed in (``qpos0``); default
            ``structure.N``. Each bar keeps its reference length; its centre and direction come from here.
        key_nodes, key_velocities: (3, n) m and m/s, a state written as the keyframe :data:`KEYFRAME`
            (default: the reference shape, at rest); no keyframe when both are None.
        solref, solimp: of every ``connect`` (shared and pinned nodes); default :func:`default_solref`
            and :data:`DEFAULT_SOLIMP`. Direct (negative) forms, and time constants below ``2 * timestep``,
            switch MuJoCo's ``refsafe`` off (it would otherwise raise the time constant to 2 steps).

    Returns: the XML text (UTF-8, LF line ends).
    """
    s = structure
    if integrator not in ("RK4", "Euler", "implicit", "implicitfast"):
        raise StructureError(f"integrator: unknown MuJoCo integrator {integrator!r} "
                             "(expected RK4, Euler, implicit or implicitfast)")
    if not (np.isfinite(timestep) and timestep > 0):
        raise StructureError(f"timestep: must be a positive number of seconds, got {timestep}")
    g = np.zeros(3) if gravity is None else np.asarray(gravity, dtype=float).reshape(-1)
    if g.shape != (3,) or not np.all(np.isfinite(g)):
        raise StructureError(f"gravity: expected 3 finite numbers, got {np.asarray(gravity).tolist()}")
    N = _node_matrix(s.N if initial_nodes is None else initial_nodes, s.n, "initial_nodes")
    key = None
    if key_nodes is not None or key_velocities is not None:
        key = (_node_matrix(s.N if key_nodes is None else key_nodes, s.n, "key_nodes"),
               _node_matrix(np.zeros((3, s.n)) if key_velocities is None else key_velocities, s.n,
                            "key_velocities"))
    solref = tuple(float(x) for x in (default_solref(timestep) if solref is None else solref))
    solimp = tuple(float(x) for x in solimp)
    refsafe_off = solref[0] < 0 or solref[0] < 2 * timestep

    pm = s.pinned_mask
    # The bar that represents each node: the lowest-index bar using it.
    owner = np.full(s.n, -1)
    for i, (a, b) in enumerate(s.bars):
        for j in (a, b):
            if owner[j] < 0:
                owner[j] = i
    site_of = node_site_names(s)

    L = s.bar_lengths
    out: list[str] = []
    w = out.append
    name = quoteattr(s.name or "tensegrity")
    w(f"<mujoco model={name}>")
    w('  <compiler angle="radian" autolimits="true"/>')
    flags = '<flag contact="disable"' + (' refsafe="disable"' if refsafe_off else "") + "/>"
    w(f'  <option timestep="{_f(timestep)}" integrator="{integrator}" gravity="{_v(g)}">')
    w(f"    {flags}")
    w("  </option>")
    bar_rgba = _v(np.append(colors.BAR / 255.0, 1.0))
    node_rgba = _v(np.append(colors.NODE / 255.0, 1.0))
    pin_rgba = _v(np.append(colors.PINNED / 255.0, 1.0))
    str_rgba = _v(np.append(colors.colormap(np.array([0.35]))[0] / 255.0, 1.0))
    scale = float(L.max()) if s.beta else float(np.ptp(N, axis=1).max() or 1.0)
    w("  <worldbody>")
    w(f'    <light pos="0 0 {_f(3 * scale)}" dir="0 0 -1" directional="true"/>')
    for j in s.pinned:
        w(f'    <site name="pin{j}" pos="{_v(s.N[:, j])}" size="{_f(0.02 * scale)}" rgba="{pin_rgba}"/>')
    for i, (a, b) in enumerate(s.bars):
        l, m, r = float(L[i]), float(s.bar_mass[i]), float(s.bar_radius[i])
        bvec = N[:, b] - N[:, a]
        centre = 0.5 * (N[:, a] + N[:, b])
        q = _quat_z_to(bvec)
        # point masses on this bar's nodes (only where this bar represents the node)
        pts = [(-l / 2, float(s.node_mass[a])) if owner[a] == i and not pm[a] else None,
               (l / 2, float(s.node_mass[b])) if owner[b] == i and not pm[b] else None]
        pts = [p for p in pts if p is not None and p[1] > 0]
        mt = m + sum(mp for _, mp in pts)
        zc = sum(mp * zp for zp, mp in pts) / mt
        I = m * l * l / 12.0 + m * r * r / 4.0 + m * zc * zc + sum(mp * (zp - zc) ** 2 for zp, mp in pts)
        rv = r if r > 0 else _VISIBLE * l
        w(f'    <body name="bar{i}" pos="{_v(centre)}" quat="{_v(q)}">')
        if not (pm[a] and pm[b]):
            w(f'      <freejoint name="bar{i}"/>')
        w(f'      <inertial pos="0 0 {_f(zc)}" mass="{_f(mt)}" diaginertia="{_v([I, I, _AXIAL * I])}"/>')
        w(f'      <geom name="bar{i}" type="capsule" fromto="0 0 {_f(-l / 2)} 0 0 {_f(l / 2)}" size="{_f(rv)}" '
          f'contype="0" conaffinity="0" mass="0" rgba="{bar_rgba}"/>')
        for j, z in ((a, -l / 2), (b, l / 2)):
            nm = f"node{j}" if owner[j] == i else f"node{j}_bar{i}"
            w(f'      <site name="{nm}" pos="0 0 {_f(z)}" size="{_f(1.5 * rv)}" rgba="{node_rgba}"/>')
        w("    </body>")
    for j in range(s.n):
        if owner[j] < 0 and not pm[j]:
            mp = float(s.node_mass[j])
            rs = 0.02 * scale
            Ip = 0.4 * mp * rs * rs
            w(f'    <body name="mass{j}" pos="{_v(N[:, j])}">')
            for ax, d in zip("xyz", ("1 0 0", "0 1 0", "0 0 1")):
                w(f'      <joint name="mass{j}_{ax}" type="slide" axis="{d}"/>')
            w(f'      <inertial pos="0 0 0" mass="{_f(mp)}" diaginertia="{_v([Ip, Ip, Ip])}"/>')
            w(f'      <geom type="sphere" size="{_f(rs)}" contype="0" conaffinity="0" mass="0" rgba="{node_rgba}"/>')
            w(f'      <site name="node{j}" pos="0 0 0" size="{_f(rs)}"/>')
            w("    </body>")
    w("  </worldbody>")
    if s.alpha:
        w("  <tendon>")
        width = 0.004 * scale
        for j, (a, b) in enumerate(s.strings):
            w(f'    <spatial name="string{j}" stiffness="{_f(s.stiffness[j])}" damping="{_f(s.damping[j])}" '
              f'springlength="0 {_f(s.rest_length[j])}" width="{_f(width)}" rgba="{str_rgba}">')
            w(f'      <site site="{site_of[a]}"/>')
            w(f'      <site site="{site_of[b]}"/>')
            w("    </spatial>")
        w("  </tendon>")
    eq = []
    sr, si = _v(solref), _v(solimp)
    for i, (a, b) in enumerate(s.bars):
        if pm[a] and pm[b]:
            continue
        for j in (a, b):
            if pm[j]:
                here = f"node{j}" if owner[j] == i else f"node{j}_bar{i}"
                eq.append(f'    <connect name="pin{j}_bar{i}" site1="{here}" site2="pin{j}" solref="{sr}" solimp="{si}"/>')
            elif owner[j] != i:
                eq.append(f'    <connect name="node{j}_bar{i}" site1="node{j}_bar{i}" site2="node{j}" '
                          f'solref="{sr}" solimp="{si}"/>')
    if eq:
        w("  <equality>")
        out.extend(eq)
        w("  </equality>")
    if key is not None:
        w("  <keyframe>")
        w(_keyframe(s, *key, owner))
        w("  </keyframe>")
    w("</mujoco>")
    return "\n".join(out) + "\n"


def write_mjcf(structure: Structure, path: str | os.PathLike, **kw: Any) -> None:
    """Write :func:`structure_to_mjcf` (``**kw`` passed on) to ``path`` atomically."""
    atomic_write_text(path, structure_to_mjcf(structure, **kw))


def scenario_to_mjcf(scenario: "Scenario", **kw: Any) -> str:
    """The MJCF text of a scenario's structure with its gravity (``0 0 0`` when it has none) and, when it
    sets an initial state, that state as the keyframe :data:`KEYFRAME`; ``**kw`` as
    :func:`structure_to_mjcf` (timestep, integrator, solref, solimp)."""
    sc = scenario
    state = sc.initial_nodes is not None or sc.initial_velocities is not None
    return structure_to_mjcf(sc.structure, gravity=sc.gravity, key_nodes=sc.initial_nodes if state else None,
                             key_velocities=sc.initial_velocities if state else None, **kw)


def write_scenario_mjcf(scenario: "Scenario", path: str | os.PathLike, **kw: Any) -> None:
    """Write :func:`scenario_to_mjcf` to ``path`` atomically."""
    atomic_write_text(path, scenario_to_mjcf(scenario, **kw))
