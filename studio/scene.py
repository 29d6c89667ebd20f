"""Drawing a Structure and a state in a viser scene: bars and nodes as batched meshes, strings as one
line-segments object, the objectives' targets as a ghost. No physics here: positions and tensions come in.

Per frame the view sends only arrays (bar positions, orientations and lengths; node positions; string end
points and colours), in one atomic update.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np
import trimesh

from structures.export.colors import (
    BAR,
    NODE,
    PINNED,
    REFERENCE,
    SLACK,
    tension_colors,
    viser_rgb,
)
from structures.model import Structure

__all__ = ["StructureView", "bar_frames", "viser_rgb", "SELECTED"]

SELECTED = np.array([255, 196, 0], dtype=np.uint8)  # selected nodes and members: amber
NODE_RADIUS = 0.035  # m
PICK_RADIUS = 0.02  # m: the see-through cylinders that make strings clickable
MIN_BAR_RADIUS = 0.015  # m, the visible minimum
STRING_WIDTH = 2.5  # px


def _unit_cylinder(segments: int = 14) -> tuple[np.ndarray, np.ndarray]:
    """A radius-1, height-1 cylinder along +z centred at the origin: (V, 3) vertices, (F, 3) faces."""
    m = trimesh.creation.cylinder(radius=1.0, height=1.0, sections=segments)
    return np.asarray(m.vertices, dtype=np.float32), np.asarray(m.faces, dtype=np.uint32)


def _unit_sphere() -> tuple[np.ndarray, np.ndarray]:
    m = trimesh.creation.icosphere(subdivisions=2, radius=1.0)
    return np.asarray(m.vertices, dtype=np.float32), np.asarray(m.faces, dtype=np.uint32)


def bar_frames(N: np.ndarray, bars: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Midpoints (beta, 3), wxyz quaternions (beta, 4) turning +z onto each bar, and lengths (beta,)."""
    a, b = N[:, bars[:, 0]].T, N[:, bars[:, 1]].T
    v = b - a
    L = np.linalg.norm(v, axis=1)
    u = v / np.maximum(L, 1e-12)[:, None]
    # the rotation from z = (0, 0, 1) to u: q = (1 + u_z, -u_y, u_x, 0) normalised (half-angle form)
    q = np.column_stack([1.0 + u[:, 2], -u[:, 1], u[:, 0], np.zeros(len(u))])
    flip = q[:, 0] < 1e-9  # u = -z: any half-turn about x
    q[flip] = (0.0, 1.0, 0.0, 0.0)
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    return 0.5 * (a + b), q, L


class StructureView:
    """The scene objects of one design under ``name`` in a viser scene (a client's own scene)."""

    def __init__(self, scene, name: str = "/design"):
        self.scene = scene
        self.name = name
        self.structure: Structure | None = None
        self.bars = self.nodes = self.strings = self.ghost = self.string_pick = None
        self._cyl = _unit_cylinder()
        self._sph = _unit_sphere()
        self._on_node: Callable[[int], None] | None = None
        self._on_bar: Callable[[int], None] | None = None
        self._on_string: Callable[[int], None] | None = None

    # -- callbacks ---------------------------------------------------------------------------------------
    def on_node_click(self, cb: Callable[[int], None]) -> None:
        self._on_node = cb

    def on_bar_click(self, cb: Callable[[int], None]) -> None:
        self._on_bar = cb

    def on_string_click(self, cb: Callable[[int], None]) -> None:
        self._on_string = cb

    # -- building ----------------------------------------------------------------------------------------
    def _rebuild(self, s: Structure, N: np.ndarray) -> None:
        for h in (self.bars, self.nodes, self.strings, self.ghost, self.string_pick):
            if h is not None:
                h.remove()
        self.bars = self.nodes = self.strings = self.ghost = self.string_pick = None
        self.structure = s
        if s.beta:
            mid, q, L = bar_frames(N, s.bars)
            r = np.maximum(s.bar_radius, MIN_BAR_RADIUS)
            self.bars = self.scene.add_batched_meshes_simple(
                f"{self.name}/bars", self._cyl[0], self._cyl[1], batched_wxyzs=q, batched_positions=mid,
                batched_scales=np.column_stack([r, r, L]).astype(np.float32),
                batched_colors=viser_rgb(np.tile(BAR, (s.beta, 1))), lod="off")
            self.bars.on_click(lambda e: self._on_bar and self._on_bar(int(e.instance_index)))
        self.nodes = self.scene.add_batched_meshes_simple(
            f"{self.name}/nodes", self._sph[0], self._sph[1],
            batched_wxyzs=np.tile([1.0, 0, 0, 0], (s.n, 1)), batched_positions=N.T,
            batched_scales=self._node_scales(s), batched_colors=viser_rgb(self._node_colors(s, ())), lod="off")
        self.nodes.on_click(lambda e: self._on_node and self._on_node(int(e.instance_index)))
        if s.alpha:
            # line segments cannot be clicked: a see-through batched cylinder per string takes the clicks
            mid, q, L = bar_frames(N, s.strings)
            self.string_pick = self.scene.add_batched_meshes_simple(
                f"{self.name}/string_pick", self._cyl[0], self._cyl[1], batched_wxyzs=q, batched_positions=mid,
                batched_scales=self._pick_scales(L), batched_colors=np.tile(SLACK, (s.alpha, 1)), opacity=0.0,
                lod="off", cast_shadow=False, receive_shadow=False)
            self.string_pick.on_click(lambda e: self._on_string and self._on_string(int(e.instance_index)))
            self.strings = self.scene.add_line_segments(
                f"{self.name}/strings", self._string_points(s, N), viser_rgb(np.tile(SLACK, (s.alpha, 2, 1))),
                thickness=STRING_WIDTH, thickness_units="screen")

    @staticmethod
    def _pick_scales(L: np.ndarray) -> np.ndarray:
        r = np.full(len(L), PICK_RADIUS)
        return np.column_stack([r, r, np.maximum(L - 2.5 * NODE_RADIUS, 1e-3)]).astype(np.float32)

    @staticmethod
    def _node_scales(s: Structure) -> np.ndarray:
        return np.where(s.pinned_mask, 1.8 * NODE_RADIUS, NODE_RADIUS).astype(np.float32)

    @staticmethod
    def _node_colors(s: Structure, selected: Sequence[int]) -> np.ndarray:
        c = np.tile(NODE, (s.n, 1))
        c[s.pinned_mask] = PINNED
        if len(selected):
            c[list(selected)] = SELECTED
        return c

    @staticmethod
    def _string_points(s: Structure, N: np.ndarray) -> np.ndarray:
        return np.stack([N[:, s.strings[:, 0]].T, N[:, s.strings[:, 1]].T], axis=1).astype(np.float32)

    # -- per frame ---------------------------------------------------------------------------------------
    def show(self, s: Structure, N: np.ndarray, tension: np.ndarray | None = None, vmax: float = 1.0, *,
             selected_nodes: Sequence[int] = (), selected_bars: Sequence[int] = (),
             selected_strings: Sequence[int] = (), reference: np.ndarray | None = None,
             pickable: bool = True) -> None:
        """Draw ``s`` at node positions N (3, n), strings coloured by tension (alpha,) N over [0, vmax];
        selected nodes and members highlighted; ``reference`` (3, n) target positions (NaN = none) as a
        ghost. Rebuilds the scene objects only when the topology changed. ``pickable`` False hides the strings'
        click targets and skips moving them (during playback: a third of the frame's cost on the server and
        a slower page under software rendering; the next still frame brings them back)."""
        if self.structure is not s:
            if (self.structure is None or self.structure.n != s.n or self.structure.beta != s.beta
                    or self.structure.alpha != s.alpha or not np.array_equal(self.structure.bars, s.bars)
                    or not np.array_equal(self.structure.strings, s.strings)
                    or self.structure.pinned != s.pinned or not np.array_equal(self.structure.bar_radius,
                                                                                s.bar_radius)):
                self._rebuild(s, N)
            self.structure = s
        if self.bars is not None:
            mid, q, L = bar_frames(N, s.bars)
            r = np.maximum(s.bar_radius, MIN_BAR_RADIUS)
            self.bars.batched_positions = mid.astype(np.float32)
            self.bars.batched_wxyzs = q.astype(np.float32)
            self.bars.batched_scales = np.column_stack([r, r, L]).astype(np.float32)
            c = np.tile(BAR, (s.beta, 1))
            if len(selected_bars):
                c[list(selected_bars)] = SELECTED
            self.bars.batched_colors = viser_rgb(c)
        self.nodes.batched_positions = N.T.astype(np.float32)
        self.nodes.batched_colors = viser_rgb(self._node_colors(s, selected_nodes))
        if self.strings is not None:
            self.strings.points = self._string_points(s, N)
            if self.string_pick.visible != pickable:  # hidden while playing: no picking, no drawing cost
                self.string_pick.visible = pickable
            if pickable:
                mid, q, L = bar_frames(N, s.strings)
                self.string_pick.batched_positions = mid.astype(np.float32)
                self.string_pick.batched_wxyzs = q.astype(np.float32)
                self.string_pick.batched_scales = self._pick_scales(L)
            cols = tension_colors(np.zeros(s.alpha) if tension is None else tension, vmax)
            if len(selected_strings):
                cols[list(selected_strings)] = SELECTED
            self.strings.colors = np.repeat(viser_rgb(cols)[:, None, :], 2, axis=1)
        self._show_reference(reference, N)

    def _show_reference(self, reference: np.ndarray | None, N: np.ndarray) -> None:
        """The targets: for each node with a targeted coordinate, its position with those coordinates
        replaced by the target's."""
        if reference is None or not np.isfinite(reference).any():
            if self.ghost is not None:
                self.ghost.visible = False
            return
        mask = np.isfinite(reference).any(axis=0)
        pts = np.where(np.isfinite(reference), reference, N)[:, mask].T.astype(np.float32)
        if self.ghost is None or len(self._ghost_count) != len(pts):
            if self.ghost is not None:
                self.ghost.remove()
            self.ghost = self.scene.add_batched_meshes_simple(
                f"{self.name}/targets", self._sph[0], self._sph[1],
                batched_wxyzs=np.tile([1.0, 0, 0, 0], (len(pts), 1)), batched_positions=pts,
                batched_scales=np.full(len(pts), 1.4 * NODE_RADIUS, np.float32),
                batched_colors=viser_rgb(np.tile(REFERENCE, (len(pts), 1))), opacity=0.45, lod="off", cast_shadow=False)
            self._ghost_count = np.zeros(len(pts))
        else:
            self.ghost.batched_positions = pts
            self.ghost.visible = True

    def remove(self) -> None:
        for h in (self.bars, self.nodes, self.strings, self.ghost, self.string_pick):
            if h is not None:
                h.remove()
        self.bars = self.nodes = self.strings = self.ghost = self.string_pick = None
        self.structure = None
