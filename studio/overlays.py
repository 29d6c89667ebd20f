"""Scene overlays the panels draw over the design, each under a path of its own (never under ``/design``,
which :class:`studio.scene.StructureView` owns): the Check's diagnosis under ``/diagnostics``.

- The rows of Gamma that cannot be met, or that take part in a redundant combination (a left null vector
  of Gamma: Sec. 3.4 and :mod:`structures.diagnostics`), marked at their node: a halo around the node and
  an arrow along the row's direction (x, y, z, or the radial/tangential one of a cylindrical objective),
  crimson for unmet rows, violet for redundant ones (unmet wins where a row is both).
- A self-stress (force densities causing no motion) as the strings' colours on a diverging map: blue for
  negative entries, light grey for zero, red for positive; the mode is normalised to a largest entry of +1.
- The pairs of members in contact or within the clearance margin (:func:`structures.collisions.clearance`)
  of the frame shown: both members drawn in :data:`studio.scene.CONTACT` red by the view, and a short red
  segment between their closest points under ``/clearance`` (:class:`ContactOverlay`).

No physics here: the rows' nodes and directions come from the objectives (``Objective.directions``).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import trimesh

from structures.collisions import GROUND, Clearance
from structures.control import ControlSpec
from structures.diagnostics import Diagnostics
from structures.export.colors import BAR, viser_rgb
from structures.model import Structure

from .contacts import nearest_close
from .scene import CONTACT, MemberColors, member_sizes, show_segments

__all__ = ["ContactMarks", "contact_marks", "ContactOverlay", "CONTACT_WIDTH", "RowMarks", "row_geometry",
           "row_marks", "stress_colors", "stress_member_colors", "DiagnosticsOverlay",
           "UNMET", "REDUNDANT", "STRESS_NEGATIVE", "STRESS_ZERO", "STRESS_POSITIVE"]

UNMET = np.array([220, 20, 60], dtype=np.uint8)  # crimson: rows the program cannot meet
REDUNDANT = np.array([128, 64, 200], dtype=np.uint8)  # violet: rows of a redundant combination
#: the self-stress map's ends and middle (sRGB): ColorBrewer RdBu's ends, a light grey that reads on the
#: studio's near-white background where white would vanish
STRESS_NEGATIVE = np.array([33, 102, 172], dtype=np.uint8)
STRESS_ZERO = np.array([200, 200, 200], dtype=np.uint8)
STRESS_POSITIVE = np.array([178, 24, 43], dtype=np.uint8)
HALO_SCALE = 1.8  # a marked node's halo radius, in node radii
HALO_OPACITY = 0.35
ARROW_NODE_RADII = 6.0  # a row's arrow length, in node radii
CONTACT_WIDTH = 4.0  # px: the segment between a close pair's closest points


@dataclasses.dataclass(frozen=True)
class RowMarks:
    """Rows to mark in the scene: each row's node (k,) (0-based), position (k, 3) m, unit direction (k, 3)
    and whether it is unmet (k,) (else it is redundant)."""

    nodes: np.ndarray
    positions: np.ndarray
    directions: np.ndarray
    unmet: np.ndarray

    @property
    def empty(self) -> bool:
        return len(self.nodes) == 0

    @property
    def colors(self) -> np.ndarray:
        """(k, 3) sRGB uint8: :data:`UNMET` or :data:`REDUNDANT` per row."""
        return np.where(self.unmet[:, None], UNMET, REDUNDANT).astype(np.uint8)


def row_geometry(spec: ControlSpec, N: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The node (m,) and unit direction (m, 3) of each row of Gamma at node positions N (3, n), in the order
    of ``Controller.row_labels`` (objective by objective, node by node, axes within)."""
    nodes: list[int] = []
    dirs: list[np.ndarray] = []
    for o in spec.objectives:
        D = o.directions(N)  # (h, j, 3)
        for k, i in enumerate(o.nodes):
            nodes += [int(i)] * len(o.axes)
            dirs += list(D[k])
    return np.asarray(nodes, dtype=int), np.asarray(dirs, dtype=float).reshape(-1, 3)


def row_marks(d: Diagnostics, spec: ControlSpec, N: np.ndarray) -> RowMarks:
    """The unmet rows of ``d`` (crimson) and those of its redundant combinations (violet), at N (3, n)."""
    nodes, dirs = row_geometry(spec, N)
    unmet = set(d.unmet_rows)
    rows = sorted(r for r in unmet | {r for rows in d.redundant_rows for r in rows} if r < len(nodes))
    return RowMarks(nodes=nodes[rows], positions=np.asarray(N, float)[:, nodes[rows]].T.reshape(-1, 3),
                    directions=dirs[rows].reshape(-1, 3), unmet=np.array([r in unmet for r in rows], dtype=bool))


def stress_colors(v: np.ndarray) -> np.ndarray:
    """(alpha, 3) uint8: a self-stress v (alpha,) on the diverging map, -1 blue, 0 light grey, +1 red
    (entries scaled by the largest |entry|, so a mode reads the same whatever its normalisation)."""
    v = np.asarray(v, dtype=float)
    top = float(np.max(np.abs(v))) if v.size else 0.0
    u = np.clip(v / top, -1.0, 1.0)[:, None] if top > 0 else np.zeros((v.size, 1))
    end = np.where(u < 0, STRESS_NEGATIVE, STRESS_POSITIVE).astype(float)
    return np.round(STRESS_ZERO * (1 - np.abs(u)) + end * np.abs(u)).astype(np.uint8)


def stress_member_colors(s: Structure, v: np.ndarray) -> MemberColors:
    """The design's members as a self-stress shows them: strings by :func:`stress_colors`, bars grey."""
    return MemberColors(bars=np.tile(BAR, (s.beta, 1)), strings=stress_colors(v))


class DiagnosticsOverlay:
    """The marks of a Check in one client's scene, under ``name`` (``/diagnostics``): ``nodes`` (halos,
    one per marked node) and ``axes`` (arrows, one per row)."""

    def __init__(self, scene, name: str = "/diagnostics"):
        self.scene = scene
        self.name = name
        self.handles: list = []
        self._sphere = trimesh.creation.icosphere(subdivisions=2, radius=1.0)

    def show(self, s: Structure, marks: RowMarks) -> None:
        """Draw ``marks`` on design ``s`` (sizes follow the design's node radius); replaces earlier marks."""
        self.clear()
        if marks.empty:
            return
        r = float(member_sizes(s).node.max())
        nodes, first = np.unique(marks.nodes, return_index=True)
        halo_colors = np.array([UNMET if marks.unmet[marks.nodes == i].any() else REDUNDANT for i in nodes],
                               dtype=np.uint8)
        self.handles.append(self.scene.add_batched_meshes_simple(
            f"{self.name}/nodes", self._sphere.vertices, self._sphere.faces,
            batched_wxyzs=np.tile([1.0, 0.0, 0.0, 0.0], (len(nodes), 1)),
            batched_positions=marks.positions[first].astype(np.float32),
            batched_scales=np.full(len(nodes), HALO_SCALE * r, np.float32), batched_colors=viser_rgb(halo_colors),
            opacity=HALO_OPACITY, lod="off", cast_shadow=False))
        ends = marks.positions + ARROW_NODE_RADII * r * marks.directions
        self.handles.append(self.scene.add_arrows(
            f"{self.name}/axes", np.stack([marks.positions, ends], axis=1).astype(np.float32),
            viser_rgb(marks.colors), shaft_radius=0.25 * r, head_radius=0.6 * r, head_length=1.5 * r))

    def clear(self) -> None:
        for h in self.handles:
            h.remove()
        self.handles = []


# ============================================================================ contacts
@dataclasses.dataclass(frozen=True)
class ContactMarks:
    """What a frame's close pairs mark: bars (k,) and strings (l,) to draw red (0-based, each once) and
    the segments between the pairs' closest points (h, 2, 3), m."""

    bars: np.ndarray
    strings: np.ndarray
    segments: np.ndarray

    @property
    def empty(self) -> bool:
        return len(self.segments) == 0


def contact_marks(c: Clearance, n_bars: int) -> ContactMarks:
    """The marks of the close pairs of ``c`` (members numbered bars first; :data:`GROUND` marks no member),
    for a structure of ``n_bars`` bars: every close member red, the segments of the closest
    :data:`studio.contacts.MOST_PER_SAMPLE` pairs (a huge margin sends no more)."""
    members = np.unique(c.close_pairs.reshape(-1)) if len(c.close_pairs) else np.zeros(0, np.int64)
    members = members[members != GROUND]
    segments = np.asarray(c.close_points, dtype=float).reshape(-1, 2, 3)[nearest_close(c)]
    return ContactMarks(bars=members[members < n_bars], strings=members[members >= n_bars] - n_bars,
                        segments=segments)


class ContactOverlay:
    """The closest-point segments of a frame's close pairs in one client's scene, under ``name``
    (``/clearance``): one line-segments object, hidden when no pair is close."""

    def __init__(self, scene, name: str = "/clearance"):
        self.scene = scene
        self.name = name
        self.handle = None

    def show(self, marks: ContactMarks | None) -> None:
        """Draw the segments of ``marks`` (None or empty: hide them)."""
        pts = np.zeros((0, 2, 3)) if marks is None else marks.segments
        if self.handle is not None and not len(pts) and not self.handle.visible:
            return  # hidden already: nothing sent
        self.handle = show_segments(self.scene, self.handle, f"{self.name}/contacts", pts, CONTACT, CONTACT_WIDTH)

    def clear(self) -> None:
        if self.handle is not None:
            self.handle.remove()
        self.handle = None
