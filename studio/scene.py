"""Drawing a Structure and a state in a viser scene: bars and nodes as batched meshes, strings as one
line-segments object, the objectives' targets as a ghost. No physics here: positions and tensions come in.

Per frame the view sends only arrays (bar positions, orientations and lengths; node positions; string end
points and colours), in one atomic update.

Picking: one scene-wide click handler resolves each click from its ray (:func:`pick`): the nearest node
the ray passes within reach of, else the nearest bar, else the string it passes closest to, else nothing
(empty space). viser may deliver one click to several meshes and its ``instance_index`` may be None, so no
mesh carries a click handler of its own. Sizes follow the design (:func:`member_sizes`): nodes a fraction of
the bounding-box diagonal and always thicker than the bars, which are thicker than the strings' lines.
"""

from __future__ import annotations

import dataclasses
import math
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

__all__ = ["StructureView", "bar_frames", "viser_rgb", "SELECTED", "CONTACT", "MemberColors", "Sizes", "member_sizes",
           "pick", "ray_point_distance", "ray_segment_distance", "label_points"]

SELECTED = np.array([255, 196, 0], dtype=np.uint8)  # selected nodes and members: amber
#: members in contact or within the clearance margin in the frame shown: a pure red, apart from the pinned
#: nodes' (200, 40, 40) and far from every colour of the tension map (viridis)
CONTACT = np.array([255, 0, 0], dtype=np.uint8)
NODE_FRACTION = 0.015  # node radius, as a fraction of the design's bounding-box diagonal
MIN_NODE_RADIUS = 0.01  # m
BAR_FRACTION = 0.005  # the bars' visible minimum radius, as a fraction of the diagonal
MIN_BAR_RADIUS = 0.015  # m, the visible minimum (on designs of 1.5 m and more: below, SMALL_BAR_FRACTION d)
SMALL_BAR_FRACTION = 0.01  # a lab model's visible minimum, as a fraction of the diagonal
SMALL_NODE_FRACTION = 0.03  # ... and its nodes' (so a 0.3 m triplex is not drawn in 5 cm balls)
NODE_OVER_BAR = 2.0  # a node's radius is at least this many times the thickest drawn bar's
PINNED_SCALE = 1.8  # pinned nodes are drawn (and picked) this much larger
STRING_WIDTH = 2.5  # px
GHOST_BAR_WIDTH = 1.5  # px: the target shape's bars, thinner than strings
#: px: how far from its outline a click still takes a node, a bar, a string (a string is STRING_WIDTH wide)
REACH_PX = {"node": 6.0, "bar": 3.0, "string": 5.0}
DEFAULT_PIXEL_ANGLE = 1e-3  # rad per pixel when the client's camera is not known yet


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


@dataclasses.dataclass(frozen=True)
class MemberColors:
    """Colours (sRGB uint8) that replace the default bar colour and the strings' tension colours: bars
    (beta, 3), strings (alpha, 3) — e.g. by utilisation (:func:`structures.export.colors.utilisation_colors`)."""

    bars: np.ndarray
    strings: np.ndarray


@dataclasses.dataclass(frozen=True)
class Sizes:
    """What the view draws and picks, m: node radii (n,) (pinned ones larger) and bar radii (beta,)."""

    node: np.ndarray
    bar: np.ndarray


def member_sizes(s: Structure) -> Sizes:
    """Radii sized to the design (its reference shape's bounding-box diagonal d): bars at least
    max(min(:data:`MIN_BAR_RADIUS`, :data:`SMALL_BAR_FRACTION` d), :data:`BAR_FRACTION` d) (their own radius
    when larger), nodes max(:data:`NODE_FRACTION` d, min(:data:`MIN_NODE_RADIUS`, :data:`SMALL_NODE_FRACTION`
    d), :data:`NODE_OVER_BAR` x the thickest bar), pinned ones :data:`PINNED_SCALE` larger, so a node is always
    the larger target where it meets its bars. The absolute minima hold on designs of a metre or more; a lab
    model (the 0.3 m triplex) keeps the proportions of a large one."""
    d = float(np.linalg.norm(np.ptp(s.N, axis=1))) if s.n else 1.0
    least_bar = max(min(MIN_BAR_RADIUS, SMALL_BAR_FRACTION * d), BAR_FRACTION * d)
    bar = np.maximum(np.asarray(s.bar_radius, dtype=float), least_bar)
    r = max(NODE_FRACTION * d, min(MIN_NODE_RADIUS, SMALL_NODE_FRACTION * d),
            NODE_OVER_BAR * float(bar.max(initial=0.0)))
    node = np.where(s.pinned_mask, PINNED_SCALE * r, r)
    return Sizes(node=node, bar=bar)


def ray_point_distance(o: np.ndarray, d: np.ndarray, P: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Distance (k,) from the ray o + t d (t >= 0; o (3,), d (3,) unit) to points P (k, 3), and the ray
    parameter t (k,) (the depth along the ray, m) of the closest approach."""
    t = np.maximum((P - o) @ d, 0.0)
    return np.linalg.norm(o + t[:, None] * d - P, axis=1), t


def ray_segment_distance(o: np.ndarray, d: np.ndarray, A: np.ndarray, B: np.ndarray
                         ) -> tuple[np.ndarray, np.ndarray]:
    """Distance (k,) from the ray o + t d (t >= 0, d unit) to the segments A-B (k, 3 each), and the ray's t
    (k,) at the closest approach: the unconstrained closest points of two lines, then the segment's
    parameter clamped to [0, 1] and the ray's to t >= 0, each re-solved for the other's value."""
    v = B - A
    w = o - A
    b = v @ d
    c = np.einsum("ij,ij->i", v, v)
    dd = w @ d
    e = np.einsum("ij,ij->i", v, w)
    den = c - b * b  # |d| = 1
    with np.errstate(divide="ignore", invalid="ignore"):
        sc = np.where(den > 1e-12 * np.maximum(c, 1e-30), (e - b * dd) / den, 0.0)
    sc = np.clip(sc, 0.0, 1.0)
    t = np.maximum(sc * b - dd, 0.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        sc = np.clip(np.where(c > 0, (e + t * b) / c, 0.0), 0.0, 1.0)
    t = np.maximum(sc * b - dd, 0.0)
    Q = A + sc[:, None] * v
    return np.linalg.norm(o + t[:, None] * d - Q, axis=1), t


def pick(o, d, N: np.ndarray, s: Structure, sizes: Sizes, pixel_angle: float = DEFAULT_PIXEL_ANGLE
         ) -> tuple[str, int] | None:
    """What a click along the ray o + t d aims at, for the design ``s`` drawn at N (3, n) with ``sizes``:
    ("node", i), ("bar", i), ("string", j) or None (empty space).

    A node, bar or string is within reach when the ray passes within its radius (strings: none) plus
    :data:`REACH_PX` pixels (``pixel_angle`` rad per pixel, times the depth). Nodes come first, then bars,
    then strings, as a user aims (a node sits at its bars' ends, strings cross bars): among the reached
    nodes or bars the nearest to the camera, among strings the one the ray passes closest to (in pixels)."""
    o = np.asarray(o, dtype=float)
    d = np.asarray(d, dtype=float)
    nd = float(np.linalg.norm(d))
    if not (np.all(np.isfinite(o)) and np.all(np.isfinite(d)) and nd > 0) or s.n == 0:
        return None
    d = d / nd
    P = np.asarray(N, dtype=float).T
    px = max(float(pixel_angle), 1e-9)
    dist, t = ray_point_distance(o, d, P)
    hit = dist <= sizes.node + REACH_PX["node"] * px * t
    if hit.any():
        return "node", int(np.flatnonzero(hit)[np.argmin(t[hit])])
    for kind, members, radius in (("bar", s.bars, sizes.bar), ("string", s.strings, 0.0)):
        if len(members) == 0:
            continue
        dist, t = ray_segment_distance(o, d, P[members[:, 0]], P[members[:, 1]])
        reach = radius + REACH_PX[kind] * px * np.maximum(t, 1e-9)
        hit = dist <= reach
        if hit.any():
            idx = np.flatnonzero(hit)
            key = t[idx] if kind == "bar" else (dist[idx] - radius) / np.maximum(px * t[idx], 1e-12)
            return kind, int(idx[np.argmin(key)])
    return None


def label_points(s: Structure, N: np.ndarray) -> np.ndarray:
    """(n + beta + alpha, 3) where the labels go: node positions, then bar and string midpoints."""
    P = np.asarray(N, dtype=float).T
    mids = [0.5 * (P[m[:, 0]] + P[m[:, 1]]) for m in (s.bars, s.strings) if len(m)]
    return np.concatenate([P, *mids]) if mids else P


def show_segments(scene, handle, name: str, pts: np.ndarray, rgb: Sequence[float], width: float):
    """Line segments (h, 2, 3) m of one colour ``rgb`` (sRGB 0-255) and ``width`` px in ``scene`` under ``name``:
    ``handle`` (the object shown before, or None) updated in place when it has as many segments, else
    replaced; returns the handle to keep. No segments: the handle hidden."""
    if not len(pts):
        if handle is not None:
            handle.visible = False
        return handle
    pts = np.asarray(pts, dtype=np.float32)
    if handle is None or len(handle.points) != len(pts):
        if handle is not None:
            handle.remove()
        return scene.add_line_segments(name, pts, viser_rgb(np.tile(np.asarray(rgb), (len(pts), 2, 1))),
                                       thickness=width, thickness_units="screen")
    handle.points = pts
    handle.visible = True
    return handle


class StructureView:
    """The scene objects of one design under ``name`` in a viser scene (a client's own scene).

    ``on_*_click(cb)`` set what a click on a node, bar or string (index, 0-based) or on empty space does;
    ``frame_listeners`` are called with the node positions (3, n) of every frame shown (the view panel's
    follow mode); ``set_labels`` shows the labels n1.., b1.., s1.."""

    def __init__(self, scene, name: str = "/design"):
        self.scene = scene
        self.name = name
        self.structure: Structure | None = None
        self.bars = self.nodes = self.strings = self.ghost = self.ghost_bars = None
        self.sizes: Sizes | None = None
        self.N: np.ndarray | None = None  # (3, n) the positions drawn last (what a click is resolved against)
        self._cyl = _unit_cylinder()
        self._sph = _unit_sphere()
        self._on_node: Callable[[int], None] | None = None
        self._on_bar: Callable[[int], None] | None = None
        self._on_string: Callable[[int], None] | None = None
        self._on_empty: Callable[[], None] | None = None
        #: consulted first on every click with its ray (origin, direction) and the pixel angle (rad per px):
        #: one that returns True took the click (the sweep board's points), and the design does not see it
        self.pickers: list[Callable[[np.ndarray, np.ndarray, float], bool]] = []
        self.frame_listeners: list[Callable[[np.ndarray], None]] = []
        self.labels_on = False
        self._labels: list = []
        self._ghost_count = np.zeros(0)
        scene.on_click()(self._clicked)

    # -- callbacks ---------------------------------------------------------------------------------------
    def on_node_click(self, cb: Callable[[int], None]) -> None:
        self._on_node = cb

    def on_bar_click(self, cb: Callable[[int], None]) -> None:
        self._on_bar = cb

    def on_string_click(self, cb: Callable[[int], None]) -> None:
        self._on_string = cb

    def on_empty_click(self, cb: Callable[[], None]) -> None:
        self._on_empty = cb

    def aimed(self, ray_origin, ray_direction, pixel_angle: float = DEFAULT_PIXEL_ANGLE) -> tuple[str, int] | None:
        """What a click along this ray picks in the frame shown last (see :func:`pick`)."""
        s, N, sizes = self.structure, self.N, self.sizes
        if s is None or N is None or sizes is None:
            return None
        return pick(ray_origin, ray_direction, N, s, sizes, pixel_angle)

    def _clicked(self, event) -> None:
        """The scene-wide click: resolve it to one item (or empty space) and call its callback."""
        try:
            cam = event.client.camera
            pixel_angle = float(cam.fov) / max(int(cam.image_height), 1)
        except (AssertionError, AttributeError, TypeError, ValueError):  # the camera has not reported yet
            pixel_angle = DEFAULT_PIXEL_ANGLE
        if not (math.isfinite(pixel_angle) and pixel_angle > 0):
            pixel_angle = DEFAULT_PIXEL_ANGLE
        for claim in list(self.pickers):
            if claim(event.ray_origin, event.ray_direction, pixel_angle):
                return
        hit = self.aimed(event.ray_origin, event.ray_direction, pixel_angle)
        if hit is None:
            if self._on_empty is not None:
                self._on_empty()
            return
        cb = {"node": self._on_node, "bar": self._on_bar, "string": self._on_string}[hit[0]]
        if cb is not None:
            cb(hit[1])

    # -- building ----------------------------------------------------------------------------------------
    def _rebuild(self, s: Structure, N: np.ndarray) -> None:
        self._remove_objects()
        self.structure = s
        self.sizes = member_sizes(s)
        if s.beta:
            mid, q, L = bar_frames(N, s.bars)
            r = self.sizes.bar
            self.bars = self.scene.add_batched_meshes_simple(
                f"{self.name}/bars", self._cyl[0], self._cyl[1], batched_wxyzs=q, batched_positions=mid,
                batched_scales=np.column_stack([r, r, L]).astype(np.float32),
                batched_colors=viser_rgb(np.tile(BAR, (s.beta, 1))), lod="off")
        self.nodes = self.scene.add_batched_meshes_simple(
            f"{self.name}/nodes", self._sph[0], self._sph[1],
            batched_wxyzs=np.tile([1.0, 0, 0, 0], (s.n, 1)), batched_positions=N.T,
            batched_scales=self.sizes.node.astype(np.float32), batched_colors=viser_rgb(self._node_colors(s, ())),
            lod="off")
        if s.alpha:
            self.strings = self.scene.add_line_segments(
                f"{self.name}/strings", self._string_points(s, N), viser_rgb(np.tile(SLACK, (s.alpha, 2, 1))),
                thickness=STRING_WIDTH, thickness_units="screen")
        if self.labels_on:
            self._add_labels(s, N)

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

    # -- labels ------------------------------------------------------------------------------------------
    def set_labels(self, on: bool) -> None:
        """Show (or remove) the labels n1.., b1.., s1.. at the nodes and the members' midpoints."""
        self.labels_on = bool(on)
        if not on:
            self._remove_labels()
        elif self.structure is not None and self.N is not None and not self._labels:
            self._add_labels(self.structure, self.N)

    def _add_labels(self, s: Structure, N: np.ndarray) -> None:
        self._remove_labels()
        texts = list(s.labels) + [f"b{i + 1}" for i in range(s.beta)] + [f"s{j + 1}" for j in range(s.alpha)]
        for text, p in zip(texts, label_points(s, N)):
            self._labels.append(self.scene.add_label(f"{self.name}/labels/{text}", text, position=p,
                                                     font_screen_scale=0.7, anchor="bottom-left"))

    def _move_labels(self, s: Structure, N: np.ndarray) -> None:
        for h, p in zip(self._labels, label_points(s, N)):
            h.position = p

    def _remove_labels(self) -> None:
        for h in self._labels:
            h.remove()
        self._labels = []

    # -- per frame ---------------------------------------------------------------------------------------
    def show(self, s: Structure, N: np.ndarray, tension: np.ndarray | None = None, vmax: float = 1.0, *,
             selected_nodes: Sequence[int] = (), selected_bars: Sequence[int] = (),
             selected_strings: Sequence[int] = (), reference: np.ndarray | None = None,
             pickable: bool = True, member_colors: MemberColors | None = None,
             contact_bars: Sequence[int] = (), contact_strings: Sequence[int] = ()) -> None:
        """Draw ``s`` at node positions N (3, n), strings coloured by tension (alpha,) N over [0, vmax], or
        every member by ``member_colors`` (e.g. utilisation) when given; the members in contact
        (``contact_bars``, ``contact_strings``, 0-based) in :data:`CONTACT` red; selected nodes and members
        highlighted over both; ``reference`` (3, n) target positions (NaN = none) as a ghost. Rebuilds the scene objects only when the topology changed. ``pickable`` False marks a
        playback frame: the labels (if shown) stay hidden until the next still frame (moving 100 labels a
        frame costs more than the rest of the frame)."""
        if self.structure is not s:
            if (self.structure is None or self.structure.n != s.n or self.structure.beta != s.beta
                    or self.structure.alpha != s.alpha or not np.array_equal(self.structure.bars, s.bars)
                    or not np.array_equal(self.structure.strings, s.strings)
                    or self.structure.pinned != s.pinned or not np.array_equal(self.structure.bar_radius,
                                                                                s.bar_radius)):
                self._rebuild(s, N)
            else:  # same topology, maybe another size (a preset's parameter): sizes follow the design
                self.sizes = member_sizes(s)
                self.nodes.batched_scales = self.sizes.node.astype(np.float32)
            self.structure = s
        self.N = np.array(N, dtype=float)
        if self.bars is not None:
            mid, q, L = bar_frames(N, s.bars)
            r = self.sizes.bar
            self.bars.batched_positions = mid.astype(np.float32)
            self.bars.batched_wxyzs = q.astype(np.float32)
            self.bars.batched_scales = np.column_stack([r, r, L]).astype(np.float32)
            c = np.tile(BAR, (s.beta, 1)) if member_colors is None else np.array(member_colors.bars, dtype=np.uint8)
            if len(contact_bars):
                c[list(contact_bars)] = CONTACT
            if len(selected_bars):
                c[list(selected_bars)] = SELECTED
            self.bars.batched_colors = viser_rgb(c)
        self.nodes.batched_positions = N.T.astype(np.float32)
        self.nodes.batched_colors = viser_rgb(self._node_colors(s, selected_nodes))
        if self.strings is not None:
            self.strings.points = self._string_points(s, N)
            if member_colors is not None:
                cols = np.array(member_colors.strings, dtype=np.uint8)
            else:
                cols = tension_colors(np.zeros(s.alpha) if tension is None else tension, vmax)
            if len(contact_strings):
                cols[list(contact_strings)] = CONTACT
            if len(selected_strings):
                cols[list(selected_strings)] = SELECTED
            self.strings.colors = np.repeat(viser_rgb(cols)[:, None, :], 2, axis=1)
        self._show_reference(reference, N)
        self._show_labels(s, N, pickable)
        for listener in list(self.frame_listeners):
            try:
                listener(self.N)
            except Exception:  # noqa: BLE001 - a view aid must never stop the drawing (or the playback)
                pass

    def _show_labels(self, s: Structure, N: np.ndarray, still: bool) -> None:
        if not self.labels_on:
            return
        if not still:
            if self._labels:
                self._remove_labels()
            return
        if self._labels:
            self._move_labels(s, N)
        else:
            self._add_labels(s, N)

    def _show_reference(self, reference: np.ndarray | None, N: np.ndarray) -> None:
        """The targets: for each node with a targeted coordinate, its position with those coordinates
        replaced by the target's."""
        if reference is None or not np.isfinite(reference).any():
            for h in (self.ghost, self.ghost_bars):
                if h is not None:
                    h.visible = False
            return
        mask = np.isfinite(reference).any(axis=0)
        G = np.where(np.isfinite(reference), reference, N)  # (3, n) the target shape
        self._show_ghost_bars(G, mask)
        pts = G[:, mask].T.astype(np.float32)
        radius = 0.7 * float(self.sizes.node.min())  # a ghost inside a node's own size
        if self.ghost is None or len(self._ghost_count) != len(pts):
            if self.ghost is not None:
                self.ghost.remove()
            self.ghost = self.scene.add_batched_meshes_simple(
                f"{self.name}/targets", self._sph[0], self._sph[1],
                batched_wxyzs=np.tile([1.0, 0, 0, 0], (len(pts), 1)), batched_positions=pts,
                batched_scales=np.full(len(pts), 1.4 * radius, np.float32),
                batched_colors=viser_rgb(np.tile(REFERENCE, (len(pts), 1))), opacity=0.45, lod="off", cast_shadow=False)
            self._ghost_count = np.zeros(len(pts))
        else:
            self.ghost.batched_positions = pts
            self.ghost.batched_scales = np.full(len(pts), 1.4 * radius, np.float32)
            self.ghost.visible = True

    def _show_ghost_bars(self, G: np.ndarray, mask: np.ndarray) -> None:
        """The target shape's bars (those with a targeted end) as thin lines, so a ghost reads as a design."""
        s = self.structure
        keep = mask[s.bars[:, 0]] | mask[s.bars[:, 1]] if s.beta else np.zeros(0, bool)
        pts = np.stack([G[:, s.bars[keep, 0]].T, G[:, s.bars[keep, 1]].T], axis=1)
        self.ghost_bars = show_segments(self.scene, self.ghost_bars, f"{self.name}/target_bars", pts, REFERENCE,
                                        GHOST_BAR_WIDTH)

    def _remove_objects(self) -> None:
        for h in (self.bars, self.nodes, self.strings, self.ghost, self.ghost_bars):
            if h is not None:
                h.remove()
        self.bars = self.nodes = self.strings = self.ghost = self.ghost_bars = None
        self._remove_labels()

    def remove(self) -> None:
        """Take the design out of the scene (and stop taking its clicks)."""
        self._remove_objects()
        self.scene.remove_click_callback(self._clicked)
        self.structure = self.N = self.sizes = None
