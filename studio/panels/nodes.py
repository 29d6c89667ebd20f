"""Add node panel: a new node, pinned (an anchor) or free (with a point mass), at typed coordinates or where
a click's ray meets a horizontal plane (z = 0, or the design's own plane). Each node added is one undoable
edit (``Session.add_nodes``).

A click in placement mode that aims at the design (a node, bar or string) selects as usual and places
nothing; one that misses the plane (parallel to it, or meeting it behind the camera) or meets it too far
from the design (:data:`PLACE_REACH`) is refused with a message.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import viser

from structures.model import DEFAULT_BAR_MASS, Structure

from . import Context

NODE_MASS = 0.5 * DEFAULT_BAR_MASS  # kg: a free node's default point mass, a default bar end's share
#: a node may be placed at most this many design sizes (bounding-box diagonal, at least 1 m) from the
#: design's centre: a click almost along the plane meets it absurdly far away
PLACE_REACH = 100.0


# ============================================================================ pure parts
def ray_plane(origin, direction, z: float) -> np.ndarray | None:
    """(3,) the point, m, where the ray ``origin + t direction`` (t > 0) meets the plane at height ``z``;
    None when the ray runs parallel to it or meets it behind its origin."""
    o, d = np.asarray(origin, dtype=float), np.asarray(direction, dtype=float)
    if not (np.all(np.isfinite(o)) and np.all(np.isfinite(d))) or abs(d[2]) < 1e-12:
        return None
    t = (float(z) - o[2]) / d[2]
    if not t > 0:
        return None
    p = o + t * d
    p[2] = float(z)  # on the plane exactly, not up to round-off
    return p


def design_plane_z(s: Structure) -> float:
    """The height, m, a click places nodes at by default: the design's own plane when all its nodes share
    one z (every planar design of the thesis: 0), else z = 0."""
    z = s.N[2]
    return float(z[0]) if s.n and np.all(z == z[0]) else 0.0


def placement_refusal(s: Structure, p: np.ndarray) -> str | None:
    """Why a node at ``p`` (3,) m is refused (one line), or None: non-finite, or farther than
    :data:`PLACE_REACH` design sizes from the design's centre."""
    p = np.asarray(p, dtype=float)
    if p.shape != (3,) or not np.all(np.isfinite(p)):
        return f"position: expected 3 finite numbers (m), got {p.tolist()}"
    centre = 0.5 * (s.N.min(axis=1) + s.N.max(axis=1)) if s.n else np.zeros(3)
    size = max(float(np.linalg.norm(np.ptp(s.N, axis=1))) if s.n else 0.0, 1.0)
    far = float(np.linalg.norm(p - centre))
    if far > PLACE_REACH * size:
        return (f"position: {far:.3g} m from the design's centre, more than {PLACE_REACH:g} times its size "
                f"({size:.3g} m)")
    return None


# ============================================================================ the panel
@dataclasses.dataclass
class NodesPanel:
    """The panel's handles; ``structure`` is the design the plane's height was set for."""

    position: viser.GuiVector3Handle
    pinned: viser.GuiCheckboxHandle
    mass: viser.GuiNumberHandle
    add: viser.GuiButtonHandle
    place: viser.GuiCheckboxHandle
    plane_z: viser.GuiNumberHandle
    structure: Structure


def build(ctx: Context) -> None:
    panel = _make_controls(ctx.gui, ctx.session.structure)
    _attach(panel, ctx)
    ctx.session.design_listeners.append(lambda: _follow_design(panel, ctx.session))


def _make_controls(gui, s: Structure) -> NodesPanel:
    with gui.add_folder("Add node", expand_by_default=False):
        return NodesPanel(
            position=gui.add_vector3("position (m)", (0.0, 0.0, 0.0), step=0.01),
            pinned=gui.add_checkbox("pinned (an anchor)", True),
            mass=gui.add_number("mass if free (kg)", NODE_MASS, min=1e-9, step=0.01,
                                hint="a free node in no bar needs a point mass"),
            add=gui.add_button("Add node at the position"),
            place=gui.add_checkbox("place nodes by clicking the plane", False,
                                   hint="a click on empty space adds a node where its ray meets the plane "
                                        "z = the height below"),
            plane_z=gui.add_number("plane height z (m)", design_plane_z(s), step=0.01),
            structure=s,
        )


def _attach(panel: NodesPanel, ctx: Context) -> None:
    session = ctx.session

    @panel.add.on_click
    def _(_) -> None:
        _add(panel, session, np.asarray(panel.position.value, dtype=float))

    def place(origin, direction, pixel_angle: float) -> bool:
        """The placement's part of the scene-wide click (:attr:`StructureView.pickers`, after any board that
        holds the scene): a click in placement mode that aims at nothing of the design places a node."""
        if not panel.place.value or session.view.aimed(origin, direction, pixel_angle) is not None:
            return False  # not placing, or a click on the design (it selects)
        z = float(panel.plane_z.value)
        p = ray_plane(origin, direction, z)
        if p is None:
            session.notify("place node: refused", f"the click's ray does not meet the plane z = {z:g} m in "
                                                  "front of the camera", True)
            return True
        _add(panel, session, p)
        return True

    session.view.pickers.append(place)


def _add(panel: NodesPanel, session, p: np.ndarray) -> bool:
    why = placement_refusal(session.structure, p)
    if why is not None:
        session.notify("add node: refused", why, True)
        return False
    pinned = bool(panel.pinned.value)
    what = f"add {'pinned' if pinned else 'free'} node at ({p[0]:.3g}, {p[1]:.3g}, {p[2]:.3g})"
    return session.add_nodes(p[None, :], pinned, float(panel.mass.value), what=what)


def _follow_design(panel: NodesPanel, session) -> None:
    """A design listener: the plane height follows the design's (:func:`design_plane_z`) unless one was
    typed."""
    s = session.structure
    if float(panel.plane_z.value) == design_plane_z(panel.structure):
        panel.plane_z.value = design_plane_z(s)
    panel.structure = s
