"""Standalone replay pages: a run played back in any browser (play, pause, scrubber), from ``file://``, no
server, through viser's scene serializer.

The page holds viser's client and a zstd-compressed recording of scene messages: the scene is added once
(bars as one batched unit-cylinder mesh, nodes as one batched sphere mesh, strings as one line-segments
node coloured by tension with :mod:`structures.export.colors`), then every frame updates those three nodes
and inserts a sleep of one frame interval. Only arrays that change are re-sent, so a frame costs about
(7 beta + 3 n + 9 alpha) x 4 bytes before compression.
"""

from __future__ import annotations

import contextlib
import html
import io
import os
import re
from typing import TYPE_CHECKING

import numpy as np

from ..fileio import atomic_write_text
from ..model import StructureError
from . import colors

if TYPE_CHECKING:
    from ..simulate import Trajectory

__all__ = ["SCENE_NODES", "bar_poses", "page_title", "replay_html", "resample", "write_replay_html"]

#: Scene-tree names of the page's nodes.
SCENE_NODES = {"bars": "/structure/bars", "strings": "/structure/strings", "nodes": "/structure/nodes"}


def resample(traj: Trajectory, fps: float = 30.0, speed: float = 1.0,
             max_frames: int | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """The run on an even playback grid.

    Frame k shows simulated time ``t0 + k * speed / fps`` (linear interpolation between stored samples;
    the last frame is the run's end). With ``max_frames`` and more frames than that, the frame spacing is
    widened (fewer frames, each shown longer) so the playback keeps its ``speed``.

    Returns:
        t (F,) s; N (F, 3, n) m; tension (F, alpha) N; frame interval in wall-clock seconds.
    """
    if not (np.isfinite(fps) and fps > 0):
        raise StructureError(f"fps: must be a positive number, got {fps}")
    if not (np.isfinite(speed) and speed > 0):
        raise StructureError(f"speed: must be a positive number, got {speed}")
    if max_frames is not None and int(max_frames) < 2:
        raise StructureError(f"max_frames: must be at least 2, got {max_frames}")
    t = np.asarray(traj.t, dtype=float)
    if len(t) == 0:
        raise StructureError("trajectory: has no samples")
    t0, t1 = float(t[0]), float(t[-1])
    step = speed / fps  # simulated seconds per frame
    count = int(np.floor((t1 - t0) / step + 1e-9)) + 1
    if max_frames is not None and count > int(max_frames):
        count = int(max_frames)
        step = (t1 - t0) / (count - 1)
    tf = t0 + step * np.arange(count)
    if count > 1 and tf[-1] < t1 - 1e-9 * max(1.0, abs(t1)):
        tf = np.append(tf, t1)
    tf = np.minimum(tf, t1)
    if len(t) == 1:
        return tf, np.repeat(traj.N[:1], len(tf), 0), np.repeat(traj.tension[:1], len(tf), 0), step / speed
    i = np.clip(np.searchsorted(t, tf, side="right") - 1, 0, len(t) - 2)
    f = np.clip((tf - t[i]) / np.maximum(t[i + 1] - t[i], 1e-300), 0.0, 1.0)
    N = traj.N[i] * (1 - f)[:, None, None] + traj.N[i + 1] * f[:, None, None]
    T = traj.tension[i] * (1 - f)[:, None] + traj.tension[i + 1] * f[:, None]
    return tf, N, T, step / speed


_TITLE = re.compile(r"<title>.*?</title>", re.DOTALL | re.IGNORECASE)


def page_title(page: str, name: str) -> str:
    """``page`` (HTML) with its ``<title>`` set to ``name`` (a structure's name, user text): HTML-escaped,
    so no name can end the element or open a tag, and at most 200 characters."""
    name = " ".join(str(name).split())  # one line
    text = html.escape((name[:199] + "\u2026") if len(name) > 200 else name, quote=True)
    element = f"<title>{text}</title>"
    if _TITLE.search(page):
        return _TITLE.sub(lambda _: element, page, count=1)
    return page.replace("</head>", element + "</head>", 1)


def bar_poses(N: np.ndarray, bars: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Centres (beta, 3) m, wxyz quaternions (beta, 4) turning +z onto each bar ``n_b - n_a``, and lengths
    (beta,) m, of the bars in the configuration N (3, n)."""
    a, b = N[:, bars[:, 0]].T, N[:, bars[:, 1]].T
    v = b - a
    length = np.linalg.norm(v, axis=1)
    u = v / np.maximum(length, 1e-300)[:, None]
    w = 1.0 + u[:, 2]
    q = np.stack([w, -u[:, 1], u[:, 0], np.zeros_like(w)], axis=1)  # (1 + z.u, z x u)
    flip = w < 1e-12  # pointing along -z: a half turn about x
    q[flip] = (0.0, 1.0, 0.0, 0.0)
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    return 0.5 * (a + b), q, length


def _cylinder(segments: int = 16) -> tuple[np.ndarray, np.ndarray]:
    """Unit cylinder along +z, radius 1, z in [-1/2, 1/2], capped: vertices (V, 3), faces (F, 3)."""
    ang = 2 * np.pi * np.arange(segments) / segments
    ring = np.stack([np.cos(ang), np.sin(ang)], axis=1)
    bottom = np.hstack([ring, np.full((segments, 1), -0.5)])
    top = np.hstack([ring, np.full((segments, 1), 0.5)])
    verts = np.vstack([bottom, top, [[0, 0, -0.5], [0, 0, 0.5]]])
    faces = []
    cb, ct = 2 * segments, 2 * segments + 1
    for k in range(segments):
        k1 = (k + 1) % segments
        faces += [(k, k1, segments + k1), (k, segments + k1, segments + k), (cb, k1, k), (ct, segments + k,
                                                                                           segments + k1)]
    return verts.astype(np.float32), np.array(faces, dtype=np.uint32)


def _sphere(subdivisions: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """Unit icosphere: vertices (V, 3), faces (F, 3)."""
    p = (1 + 5 ** 0.5) / 2
    v = [(-1, p, 0), (1, p, 0), (-1, -p, 0), (1, -p, 0), (0, -1, p), (0, 1, p), (0, -1, -p), (0, 1, -p),
         (p, 0, -1), (p, 0, 1), (-p, 0, -1), (-p, 0, 1)]
    f = [(0, 11, 5), (0, 5, 1), (0, 1, 7), (0, 7, 10), (0, 10, 11), (1, 5, 9), (5, 11, 4), (11, 10, 2),
         (10, 7, 6), (7, 1, 8), (3, 9, 4), (3, 4, 2), (3, 2, 6), (3, 6, 8), (3, 8, 9), (4, 9, 5), (2, 4, 11),
         (6, 2, 10), (8, 6, 7), (9, 8, 1)]
    verts = [np.array(x, float) / np.linalg.norm(x) for x in v]
    for _ in range(subdivisions):
        cache: dict[tuple[int, int], int] = {}

        def mid(i: int, j: int, cache: dict[tuple[int, int], int] = cache) -> int:
            key = (min(i, j), max(i, j))
            if key not in cache:
                m = verts[i] + verts[j]
                verts.append(m / np.linalg.norm(m))
                cache[key] = len(verts) - 1
            return cache[key]

        nf = []
        for a, b, c in f:
            ab, bc, ca = mid(a, b), mid(b, c), mid(c, a)
            nf += [(a, ab, ca), (b, bc, ab), (c, ca, bc), (ab, bc, ca)]
        f = nf
    return np.array(verts, dtype=np.float32), np.array(f, dtype=np.uint32)


def replay_html(traj: Trajectory, *, fps: float = 30.0, speed: float = 1.0,
                max_frames: int | None = None, dark_mode: bool = False) -> str:
    """The replay page of ``traj`` as HTML text (see :func:`write_replay_html`)."""
    import viser

    s = traj.structure
    tf, N, T, interval = resample(traj, fps, speed, max_frames)
    extent = float(np.ptp(N.transpose(1, 0, 2).reshape(3, -1), axis=1).max()) or 1.0
    lmax = float(s.bar_lengths.max()) if s.beta else extent
    rmin = 0.012 * min(lmax, extent)  # visible minimum bar radius, m
    radius = np.maximum(s.bar_radius, rmin) if s.beta else np.zeros(0)
    node_r = 1.6 * (float(radius.max()) if s.beta else rmin)
    vmax = colors.tension_range(traj.tension)

    with contextlib.redirect_stdout(io.StringIO()):  # viser prints a banner whatever ``verbose`` says
        server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    try:
        sc = server.scene
        sc.configure_environment_map(None)  # no HDRI: nothing fetched, fast on software rendering
        sc.configure_default_lights(True, cast_shadow=False)
        sc.add_light_ambient("/lights/ambient", intensity=0.25)
        sc.set_up_direction("+z")
        lo, hi = N.min(axis=(0, 2)), N.max(axis=(0, 2))
        centre = 0.5 * (lo + hi)
        if s.planar:  # the thesis's 2D cases: look straight down on the z = 0 plane, y up
            cam = centre + np.array([0.0, 0.0, 1.1 * extent])
            up = (0.0, 1.0, 0.0)
        else:
            cam = centre + 1.3 * extent * np.array([0.9, -1.3, 0.7]) / np.linalg.norm([0.9, -1.3, 0.7])
            up = (0.0, 0.0, 1.0)
        server.initial_camera.position = tuple(cam)
        server.initial_camera.look_at = tuple(centre)
        server.initial_camera.up = up

        handles = {}
        if s.beta:
            verts, faces = _cylinder()
            c, q, _ = bar_poses(N[0], s.bars)
            scales = np.stack([radius, radius, s.bar_lengths], axis=1)
            handles["bars"] = sc.add_batched_meshes_simple(
                SCENE_NODES["bars"], verts, faces, batched_wxyzs=q, batched_positions=c,
                batched_scales=scales.astype(np.float32), batched_colors=colors.viser_rgb(np.tile(colors.BAR, (s.beta, 1))),
                lod="off", cast_shadow=False, receive_shadow=False)
        if s.alpha:
            handles["strings"] = sc.add_line_segments(
                SCENE_NODES["strings"], _segments(N[0], s.strings), _string_colors(T[0], vmax),
                thickness=4.0, thickness_units="screen")
        sv, sfaces = _sphere(1)
        node_colors = np.tile(colors.NODE, (s.n, 1))
        node_colors[s.pinned_mask] = colors.PINNED
        handles["nodes"] = sc.add_batched_meshes_simple(
            SCENE_NODES["nodes"], sv, sfaces, batched_wxyzs=np.tile([1.0, 0, 0, 0], (s.n, 1)),
            batched_positions=N[0].T, batched_scales=np.full(s.n, node_r, dtype=np.float32),
            batched_colors=colors.viser_rgb(node_colors), lod="off", cast_shadow=False, receive_shadow=False)

        rec = server.get_scene_serializer()
        for k in range(1, len(tf)):
            rec.insert_sleep(interval)
            if s.beta:
                c, q, _ = bar_poses(N[k], s.bars)
                handles["bars"].batched_positions = c.astype(np.float32)
                handles["bars"].batched_wxyzs = q.astype(np.float32)
            if s.alpha:
                handles["strings"].points = _segments(N[k], s.strings)
                handles["strings"].colors = _string_colors(T[k], vmax)
            handles["nodes"].batched_positions = N[k].T.astype(np.float32)
        rec.insert_sleep(interval)
        return page_title(rec.as_html(dark_mode=dark_mode), f"{s.name or 'tensegrity'} (replay)")
    finally:
        with contextlib.redirect_stdout(io.StringIO()):
            server.stop()


def _segments(N: np.ndarray, strings: np.ndarray) -> np.ndarray:
    return np.stack([N[:, strings[:, 0]].T, N[:, strings[:, 1]].T], axis=1).astype(np.float32)


def _string_colors(tension: np.ndarray, vmax: float) -> np.ndarray:
    c = colors.viser_rgb(colors.tension_colors(tension, vmax))  # viser takes linear colour values
    return np.repeat(c[:, None, :], 2, axis=1)


def write_replay_html(traj: Trajectory, path: str | os.PathLike, *, fps: float = 30.0, speed: float = 1.0,
                      max_frames: int | None = None) -> int:
    """Write a standalone replay page of ``traj`` to ``path`` (atomically); returns its size in bytes.

    The page (viser's client plus the recorded scene) plays the run with play, pause and a scrubber in any
    WebGL browser, opened from ``file://`` with no server. Bars are grey cylinders (their radius, or a
    visible minimum), nodes dark spheres (pinned ones red), strings lines coloured by tension over
    [0, the run's largest tension] (slack strings grey), as in :mod:`structures.export.colors`.

    Args:
        traj: the run (``t`` (T,) s, ``N`` (T, 3, n) m, ``tension`` (T, alpha) N, ``structure``).
        fps: frames per second of the playback.
        speed: simulated seconds per wall-clock second (2 plays twice as fast).
        max_frames: at most this many frames (their spacing widens; the playback speed is kept).
    """
    html = replay_html(traj, fps=fps, speed=speed, max_frames=max_frames)
    atomic_write_text(path, html)
    return len(html.encode("utf-8"))
