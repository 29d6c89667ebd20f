"""Meshes of a structure at one configuration (trimesh): for Blender, glTF viewers and figures.

Conventions:
- Units are metres. The scene is in the structure's own frame, **z up** (the thesis's frame), for every
  format except GLB: glTF 2.0 requires +Y up, so :func:`write_mesh` turns GLB scenes with the standard
  z-up -> y-up rotation ``(x, y, z) -> (x, z, -y)``. Blender's glTF importer undoes exactly that rotation,
  so a GLB lands in Blender with the structure's z up, and three.js/model-viewer show it upright too.
  OBJ, STL and PLY carry no axis convention and are written z up as they are (Blender's STL/PLY importers
  assume z up; its OBJ importer assumes y up by default: choose "Up Axis: Z" there).
- One named geometry (and scene node) per member: ``bar_{i}``, ``string_{j}``, ``node_{k}``, numbered as in
  the structure (0-based). OBJ keeps them as ``o`` objects; STL and PLY hold one merged mesh.
- Bars are cylinders of their radius (at least ``min_radius``, so that thin-rod bars stay visible); strings
  are thinner cylinders (``string_radius``, default ``min_radius / 2``; slack strings half that) coloured
  by tension with :func:`~structures.export.colors.tension_colors` over [0, vmax] (slack: grey); nodes
  are spheres (1.5 x the largest drawn bar radius), pinned nodes red and larger (2.5 x).
- Colours are per-vertex RGBA in the scene (and in OBJ/PLY); GLB gets one PBR material per member
  (``baseColorFactor``), which every glTF viewer and Blender show without further setup.
"""

from __future__ import annotations

import functools
import io
import os
import zipfile
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import trimesh

from .. import strings
from ..fileio import atomic_write
from ..model import Structure, StructureError
from . import colors

if TYPE_CHECKING:
    from ..simulate import Trajectory

__all__ = [
    "MESH_FORMATS",
    "Z_UP_TO_Y_UP",
    "frame_indices",
    "frame_scene",
    "member_radii",
    "parse_frames",
    "scene_bytes",
    "static_tensions",
    "write_mesh",
    "write_mesh_frames",
]

MESH_FORMATS = ("glb", "obj", "stl", "ply")
#: The standard z-up -> y-up rotation applied to GLB exports: (x, y, z) -> (x, z, -y).
Z_UP_TO_Y_UP = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])

_CYL_SECTIONS = 16
_SPHERE_SUBDIV = 2
_NODE_SCALE = 1.5
_PINNED_SCALE = 2.5


@functools.lru_cache(maxsize=1)
def _templates() -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Unit cylinder (radius 1, height 1, along z, centred) and unit sphere: vertices and faces."""
    cyl = trimesh.creation.cylinder(radius=1.0, height=1.0, sections=_CYL_SECTIONS)
    sph = trimesh.creation.icosphere(subdivisions=_SPHERE_SUBDIV, radius=1.0)
    return np.array(cyl.vertices), np.array(cyl.faces), np.array(sph.vertices), np.array(sph.faces)


def _rotation_z_to(d: np.ndarray) -> np.ndarray:
    """Rotation matrix taking +z onto the unit vector d (Rodrigues)."""
    c = d[2]
    if c < -1.0 + 1e-12:
        return np.diag([1.0, -1.0, -1.0])
    v = np.array([-d[1], d[0], 0.0])  # z x d
    K = np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])
    return np.eye(3) + K + K @ K / (1.0 + c)


def _segment(p: np.ndarray, q: np.ndarray, radius: float) -> np.ndarray:
    """Vertices of the template cylinder stretched from p to q with ``radius`` (a zero-length member gets a
    flat disc)."""
    cv = _templates()[0]
    d = q - p
    L = float(np.linalg.norm(d))
    R = _rotation_z_to(d / L) if L > 0 else np.eye(3)
    return (cv * np.array([radius, radius, max(L, 1e-9)])) @ R.T + (p + q) / 2.0


def _mesh(vertices: np.ndarray, faces: np.ndarray, rgb: np.ndarray, name: str) -> trimesh.Trimesh:
    rgba = np.append(np.asarray(rgb, dtype=np.uint8), np.uint8(255))
    m = trimesh.Trimesh(vertices=vertices, faces=faces, process=False)
    m.visual = trimesh.visual.ColorVisuals(m, vertex_colors=np.tile(rgba, (len(vertices), 1)))
    m.metadata["name"] = name
    m.metadata["color"] = rgba.tolist()
    return m


def member_radii(structure: Structure, *, min_radius: float = 0.01,
                 string_radius: float | None = None) -> dict[str, np.ndarray | float]:
    """The radii :func:`frame_scene` draws, m: ``bar`` (beta,), ``string``, ``slack``, ``node``, ``pinned``."""
    if not (np.isfinite(min_radius) and min_radius > 0):
        raise StructureError(f"min_radius: must be a positive number of metres, got {min_radius}")
    bar = np.maximum(np.asarray(structure.bar_radius, dtype=float), min_radius)
    sr = min_radius / 2.0 if string_radius is None else float(string_radius)
    if not (np.isfinite(sr) and sr > 0):
        raise StructureError(f"string_radius: must be a positive number of metres, got {string_radius}")
    base = float(bar.max()) if len(bar) else min_radius
    return {"bar": bar, "string": sr, "slack": sr / 2.0, "node": _NODE_SCALE * base, "pinned": _PINNED_SCALE * base}


def static_tensions(structure: Structure, N: np.ndarray) -> np.ndarray:
    """(alpha,) elastic string tensions at rest in ``N``, N: k max(|s| - rho, 0) (Eq. A.1)."""
    return strings.static_tensions(structure, N)


def frame_scene(structure: Structure, N: np.ndarray, tension: np.ndarray | None = None, *,
                vmax: float | None = None, min_radius: float = 0.01, string_radius: float | None = None,
                y_up: bool = False) -> trimesh.Scene:
    """A trimesh Scene of ``structure`` with its nodes at ``N`` (3, n) m: one named geometry per member.

    Args:
        tension: (alpha,) string tensions, N, for the colours; default the elastic tensions at rest in N
            (:func:`static_tensions`).
        vmax: top of the colour scale, N (default :func:`~structures.export.colors.tension_range` of tension).
        min_radius: smallest radius a bar is drawn with, m (thin-rod bars have radius 0).
        string_radius: radius of a taut string, m (default min_radius / 2; slack strings half that).
        y_up: rotate into glTF's y-up frame (what :func:`write_mesh` does for GLB); default z up, as built.
    """
    s = structure
    N = np.asarray(N, dtype=float)
    if N.shape != (3, s.n):
        raise StructureError(f"N: expected a (3, {s.n}) node matrix, got shape {N.shape}")
    if not np.all(np.isfinite(N)):
        raise StructureError("N: node positions must be finite")
    tension = static_tensions(s, N) if tension is None else np.asarray(tension, dtype=float).reshape(-1)
    if tension.shape != (s.alpha,):
        raise StructureError(f"tension: expected {s.alpha} values, got {tension.shape[0]}")
    vmax = colors.tension_range(tension) if vmax is None else float(vmax)
    if not (np.isfinite(vmax) and vmax > 0):
        raise StructureError(f"vmax: must be a positive number of newtons, got {vmax}")
    r = member_radii(s, min_radius=min_radius, string_radius=string_radius)
    P = (Z_UP_TO_Y_UP @ N) if y_up else N
    _, cf, sv, sf = _templates()
    scene = trimesh.Scene()
    scene.metadata.update({"units": "m", "up": "y" if y_up else "z", "vmax_N": vmax})

    def add(mesh: trimesh.Trimesh) -> None:
        name = mesh.metadata["name"]
        scene.add_geometry(mesh, geom_name=name, node_name=name)

    for i, (a, b) in enumerate(s.bars):
        add(_mesh(_segment(P[:, a], P[:, b], float(r["bar"][i])), cf, colors.BAR, f"bar_{i}"))
    string_rgb = colors.tension_colors(tension, vmax)
    for j, (a, b) in enumerate(s.strings):
        radius = r["string"] if tension[j] > 0 else r["slack"]
        add(_mesh(_segment(P[:, a], P[:, b], radius), cf, string_rgb[j], f"string_{j}"))
    pinned = s.pinned_mask
    for k in range(s.n):
        radius = r["pinned"] if pinned[k] else r["node"]
        add(_mesh(sv * radius + P[:, k], sf, colors.PINNED if pinned[k] else colors.NODE, f"node_{k}"))
    return scene


def _format_of(path: str | os.PathLike, fmt: str | None) -> str:
    f = (fmt or Path(path).suffix.lstrip(".")).lower()
    if f not in MESH_FORMATS:
        raise StructureError(f"{path}: unknown mesh format {f!r} (expected one of {', '.join(MESH_FORMATS)})")
    return f


def _with_materials(scene: trimesh.Scene) -> trimesh.Scene:
    """The scene with each member's colour as a PBR material (what glTF viewers and Blender show)."""
    from trimesh.visual.material import PBRMaterial

    for name, g in scene.geometry.items():
        rgba = g.metadata.get("color", [200, 200, 200, 255])
        g.visual = trimesh.visual.TextureVisuals(material=PBRMaterial(
            name=name, baseColorFactor=rgba, metallicFactor=0.0, roughnessFactor=0.7))
    return scene


def scene_bytes(scene: trimesh.Scene, fmt: str) -> bytes:
    """``scene`` encoded as ``fmt`` (GLB gets PBR materials; build the scene with y_up=True for GLB)."""
    if fmt == "glb":
        scene = _with_materials(scene)
    data = scene.export(file_type=fmt)
    return data.encode() if isinstance(data, str) else bytes(data)


def _frame_bytes(structure: Structure, N: np.ndarray, fmt: str, tension: np.ndarray | None,
                 vmax: float | None, min_radius: float, string_radius: float | None) -> bytes:
    scene = frame_scene(structure, N, tension, vmax=vmax, min_radius=min_radius, string_radius=string_radius,
                        y_up=(fmt == "glb"))
    return scene_bytes(scene, fmt)


def write_mesh(structure: Structure, N: np.ndarray, path: str | os.PathLike, fmt: str | None = None,
               tension: np.ndarray | None = None, *, vmax: float | None = None, min_radius: float = 0.01,
               string_radius: float | None = None) -> Path:
    """Write one frame to ``path`` as glb, obj, stl or ply (``fmt``, default from the suffix), atomically.

    GLB is rotated to y up (glTF's convention); the other formats stay z up. See :func:`frame_scene`.
    """
    f = _format_of(path, fmt)
    data = _frame_bytes(structure, N, f, tension, vmax, min_radius, string_radius)
    atomic_write(path, lambda fh: fh.write(data))
    return Path(path)


def parse_frames(text: str) -> slice:
    """``"START:STOP:STEP"`` (any part may be empty, Python slice rules) or a single sample ``"K"``."""
    parts = text.strip().split(":")
    if len(parts) > 3 or not text.strip():
        raise StructureError(f"--frames {text!r}: expected START:STOP:STEP, e.g. 0::10, or one sample index")
    try:
        vals = [int(p) if p.strip() else None for p in parts]
    except ValueError:
        raise StructureError(f"--frames {text!r}: expected whole numbers, e.g. 0::10") from None
    if len(vals) == 1:
        k = vals[0]
        return slice(k, None if k == -1 else k + 1, 1)
    if len(vals) == 3 and vals[2] is not None and vals[2] <= 0:
        raise StructureError(f"--frames {text!r}: STEP must be positive")
    return slice(*vals)


def frame_indices(count: int, frames: slice | None) -> np.ndarray:
    """The sample indices ``frames`` selects from ``count`` samples; StructureError when START or STOP is out
    of range (beyond the run, unlike Python's silent clipping) or nothing is selected."""
    if frames is None:
        frames = slice(None)
    if frames.step is not None and frames.step <= 0:
        raise StructureError(f"frames: step must be positive, got {frames.step}")
    for what, v in (("start", frames.start), ("stop", frames.stop)):
        if v is None:
            continue
        limit = count if what == "stop" else count - 1
        if not -count <= v <= limit:
            raise StructureError(f"frames: {what} {v} is out of range (the run has {count} samples, 0..{count - 1})")
    idx = np.arange(count)[frames]
    if len(idx) == 0:
        raise StructureError(f"frames: {frames.start}:{frames.stop}:{frames.step} selects no sample "
                             f"(the run has {count} samples)")
    return idx


def write_mesh_frames(traj: Trajectory, path: str | os.PathLike, frames: slice | None = None,
                      fmt: str = "glb", *, vmax: float | None = None, min_radius: float = 0.01,
                      string_radius: float | None = None,
                      progress: Callable[[int, int], None] | None = None) -> list[str]:
    """Write the selected samples of ``traj`` as ``frame_0000.<fmt>``, ``frame_0001.<fmt>`` ... (numbered in
    order, whatever the step) into one zip at ``path``, atomically, with ``frames.csv`` mapping each file to
    its sample index and time. The colour scale is the same for every frame: [0, vmax], vmax default the
    largest tension of the selected samples. ``progress(done, total)`` is called after each frame.
    Returns the names of the frame files.
    """
    f = _format_of(f"frame.{fmt}", fmt)
    idx = frame_indices(len(traj.t), frames)
    if vmax is None:
        vmax = colors.tension_range(traj.tension[idx])
    width = max(4, len(str(len(idx) - 1)))
    names = [f"frame_{m:0{width}d}.{f}" for m in range(len(idx))]

    def write(fh) -> None:
        with zipfile.ZipFile(fh, "w", compression=zipfile.ZIP_DEFLATED, compresslevel=1) as z:
            index = io.StringIO()
            index.write("file,sample,t_s\n")
            for m, (k, name) in enumerate(zip(idx, names)):
                data = _frame_bytes(traj.structure, traj.N[k], f, traj.tension[k], vmax, min_radius, string_radius)
                z.writestr(name, data)
                index.write(f"{name},{int(k)},{float(traj.t[k])!r}\n")
                if progress is not None:
                    progress(m + 1, len(idx))
            z.writestr("frames.csv", index.getvalue())

    atomic_write(path, write)
    return names
