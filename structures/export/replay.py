"""Standalone replay pages: a run played back in any browser (play, pause, scrubber), from ``file://``, no
server, through viser's scene serializer.

The page holds viser's client and a zstd-compressed recording of scene messages: the scene is added once
(bars as one batched unit-cylinder mesh, nodes as one batched sphere mesh, strings as one line-segments
node coloured by tension with :mod:`structures.export.colors`), then every frame updates those three nodes
and inserts a sleep of one frame interval. Only arrays that change are re-sent, so a frame costs about
(7 beta + 3 n + 9 alpha) x 4 bytes before compression.

Members in a close pair (below the run's clearance margin, or in contact; :mod:`structures.export.contacts`)
are drawn in :data:`structures.export.colors.CONTACT` red in the frames where they are, and the page lists
the pairs with their times (:func:`contacts_html`).
"""

from __future__ import annotations

import contextlib
import html
import io
import json
import os
import re
from typing import TYPE_CHECKING

import numpy as np

from ..fileio import atomic_write_text
from ..model import StructureError
from . import colors
from .contacts import Contacts, depth_text, run_contacts, sample_windows, with_contacts

if TYPE_CHECKING:
    from ..simulate import Trajectory

__all__ = ["SCENE_NODES", "STRING_WIDTH_PX", "BAR_MIN_PX", "LEGEND_ID", "LABELS_ID", "CONTACTS_ID", "bar_poses",
           "framing_distance", "labels_script", "legend_html", "min_bar_radius", "page_title", "replay_html",
           "resample", "write_replay_html", "contacts_html"]

#: Scene-tree names of the page's nodes.
SCENE_NODES = {"bars": "/structure/bars", "strings": "/structure/strings", "nodes": "/structure/nodes"}
STRING_WIDTH_PX = 2.5  # px on screen: the strings' width, as the studio draws them
BAR_MIN_PX = 8.0  # px: the smallest on-screen diameter of a bar at the page's framing (solid rods over lines)
REFERENCE_HEIGHT_PX = 700  # px: the canvas height BAR_MIN_PX refers to (a laptop browser window)
LEGEND_ID = "tensegrity-legend"  # id of the page's tension legend (an HTML overlay: viser records no GUI)
LABELS_ID = "tensegrity-labels"  # id of the legend's "labels" checkbox; the labels are in LABELS_ID + "-layer"
CONTACTS_ID = "tensegrity-contacts"  # id of the page's list of close pairs; its data in CONTACTS_ID + "-data"
MAX_LISTED = 30  # close pairs listed by name on the page (the data holds them all)
#: px from the page's bottom to the list of close pairs: above viser's playback bar (play, frame, scrubber:
#: about 40 px high), which the list covered at 12 px
CONTACTS_BOTTOM_PX = 56

# The labels overlay: every animation frame, while the box is ticked, each n/b/s label is placed at its node,
# bar centre or string midpoint as the page's three.js camera projects them (positions read from the
# recorded scene, so the labels follow the playback). Labels are set as text (never parsed as HTML).
_LABELS_JS = """(() => {
const L = %s, box = document.getElementById("%s");
const layer = document.createElement("div");
layer.id = box.id + "-layer";
layer.style.cssText = "position:fixed;left:0;top:0;width:100%%;height:100%%;pointer-events:none;z-index:999;"
  + "overflow:hidden;display:none;font:11px sans-serif;color:#111";
document.body.appendChild(layer);
const made = {};
const flat = (p) => Array.from(ArrayBuffer.isView(p) ? new Float32Array(p.buffer, p.byteOffset, p.byteLength / 4) : p);
const mul = (M, x, y, z, w) => [0, 1, 2, 3].map(r => M[r] * x + M[4 + r] * y + M[8 + r] * z + M[12 + r] * w);
function label(kind, i, text) {
  const key = kind + i;
  if (!made[key]) {
    const e = document.createElement("span");
    e.textContent = text;
    e.dataset.kind = kind;
    e.style.cssText = "position:absolute;transform:translate(-50%%,-130%%);padding:0 2px;border-radius:2px;"
      + "background:rgba(255,255,255,0.75)";
    layer.appendChild(e);
    made[key] = e;
  }
  return made[key];
}
function place() {
  layer.style.display = box.checked ? "" : "none";
  const m = window.__viserMutable, tree = window.__viserSceneTree;
  if (!box.checked || !m || !m.camera || !m.canvas || !tree) return;
  const st = tree.getState(), cam = m.camera, rect = m.canvas.getBoundingClientRect();
  cam.updateMatrixWorld();
  for (const kind of ["nodes", "bars", "strings"]) {
    const node = st[L.names[kind]], obj = m.nodeRefFromName[L.names[kind]];
    if (!node || !obj) continue;
    const props = node.message.props, a = flat(kind === "strings" ? props.points : props.batched_positions);
    const k = kind === "strings" ? 6 : 3;
    L[kind].forEach((text, i) => {
      let [x, y, z] = [a[k * i], a[k * i + 1], a[k * i + 2]];
      if (k === 6) { x = (x + a[6 * i + 3]) / 2; y = (y + a[6 * i + 4]) / 2; z = (z + a[6 * i + 5]) / 2; }
      const w = mul(obj.matrixWorld.elements, x, y, z, 1);
      const v = mul(cam.matrixWorldInverse.elements, ...w);
      const c = mul(cam.projectionMatrix.elements, ...v);
      const e = label(kind, i, text);
      if (!(c[3] > 0)) { e.style.display = "none"; return; }
      e.style.display = "";
      e.style.left = (rect.left + (c[0] / c[3] + 1) / 2 * rect.width) + "px";
      e.style.top = (rect.top + (1 - c[1] / c[3]) / 2 * rect.height) + "px";
    });
  }
}
window.__tensegrityPlaceLabels = place;  // one placement now (the page's tests call it)
function tick() { requestAnimationFrame(tick); place(); }
requestAnimationFrame(tick);
})();"""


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


def framing_distance(size: np.ndarray, extent: float, fov_rad: float) -> float:
    """Camera distance, m, from the centre of the run's bounding box of sides ``size`` (3,) m that keeps the
    box's bounding sphere inside a vertical field of view ``fov_rad`` (rad) with a 10 % margin (at least
    ``extent`` / 2, for a run that does not move)."""
    radius = max(0.5 * float(np.linalg.norm(size)), 0.5 * extent)
    return 1.1 * radius / np.sin(fov_rad / 2.0)


def min_bar_radius(distance: float, fov_rad: float) -> float:
    """The bar radius, m, that shows :data:`BAR_MIN_PX` wide on a :data:`REFERENCE_HEIGHT_PX` canvas seen from
    ``distance`` m through a vertical field of view ``fov_rad`` (rad): the page's visible minimum, so bars
    read as solid rods, thicker than the strings, however large the run's extent."""
    metres_per_px = 2.0 * distance * np.tan(fov_rad / 2.0) / REFERENCE_HEIGHT_PX
    return 0.5 * BAR_MIN_PX * metres_per_px


def legend_html(vmax: float, *, strings: bool = True, bars: bool = True) -> str:
    """The page's legend, an HTML overlay (top right): the tension colour bar over [0, ``vmax``] N (the colours
    of :func:`structures.export.colors.colormap`, as the strings are drawn), slack strings, bars, nodes and
    pinned nodes as swatches."""
    stops = ", ".join(f"rgb({r},{g},{b}) {100 * u:.0f}%" for u, (r, g, b) in
                      zip(np.linspace(0, 1, 9), colors.colormap(np.linspace(0, 1, 9)).tolist()))

    def swatch(rgb: np.ndarray, text: str, shape: str) -> str:
        r, g, b = (int(v) for v in rgb)
        return (f'<div><span style="display:inline-block;width:14px;height:{shape};background:rgb({r},{g},{b});'
                f'vertical-align:middle;margin-right:6px;border-radius:2px"></span>{text}</div>')

    rows = []
    if strings:
        rows.append(f'<div>string tension, N</div><div data-role="colorbar" style="width:180px;height:12px;'
                    f'background:linear-gradient(to right, {stops});border:1px solid #888"></div>'
                    f'<div style="display:flex;justify-content:space-between;width:182px">'
                    f'<span>0</span><span data-role="vmax">{vmax:.4g}</span></div>')
        rows.append(swatch(colors.SLACK, "slack string", "3px"))
    if bars:
        rows.append(swatch(colors.BAR, "bar", "7px"))
    rows.append(swatch(colors.NODE, "node", "10px"))
    rows.append(swatch(colors.PINNED, "pinned node", "10px"))
    rows.append(f'<label style="pointer-events:auto;cursor:pointer"><input type="checkbox" id="{LABELS_ID}"> '
                f'labels n1.., b1.., s1..</label>')
    return (f'<div id="{LEGEND_ID}" style="position:fixed;top:12px;right:12px;z-index:1000;padding:8px 10px;'
            f'background:rgba(255,255,255,0.88);color:#222;font:12px/1.5 sans-serif;border-radius:6px;'
            f'box-shadow:0 1px 4px rgba(0,0,0,0.25);pointer-events:none">{"".join(rows)}</div>')


def labels_script(s) -> str:
    """The ``<script>`` of the labels overlay of structure ``s``: node labels (``s.labels``), b1.., s1..
    (1-based, as the thesis and the studio), shown while the legend's :data:`LABELS_ID` box is ticked."""
    data = {"names": SCENE_NODES, "nodes": list(s.labels), "bars": [f"b{k + 1}" for k in range(s.beta)],
            "strings": [f"s{k + 1}" for k in range(s.alpha)]}
    text = json.dumps(data).replace("<", "\\u003c").replace(">", "\\u003e").replace("&", "\\u0026")
    return f"<script>{_LABELS_JS % (text, LABELS_ID)}</script>"


def _with_legend(page: str, legend: str) -> str:
    """``page`` with ``legend`` (HTML) as the last element of its body."""
    if "</body>" in page:
        return page.replace("</body>", legend + "</body>", 1)
    return page + legend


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
        distance = framing_distance(hi - lo, extent, float(server.initial_camera.fov))
        if s.planar:  # the thesis's 2D cases: look straight down on the z = 0 plane, y up
            cam = centre + np.array([0.0, 0.0, distance])
            up = (0.0, 1.0, 0.0)
        else:
            cam = centre + distance * np.array([0.9, -1.3, 0.7]) / np.linalg.norm([0.9, -1.3, 0.7])
            up = (0.0, 0.0, 1.0)
        server.initial_camera.position = tuple(cam)
        server.initial_camera.look_at = tuple(centre)
        server.initial_camera.up = up
        rmin = min_bar_radius(distance, float(server.initial_camera.fov))
        radius = np.maximum(s.bar_radius, rmin) if s.beta else np.zeros(0)
        node_r = 1.6 * (float(radius.max()) if s.beta else rmin)

        contacts = run_contacts(traj)
        first, last = sample_windows(traj.t, tf)  # each frame marks the contacts since the previous one
        close = contacts.mask(int(first[0]), int(last[0]))
        handles = {}
        if s.beta:
            verts, faces = _cylinder()
            c, q, _ = bar_poses(N[0], s.bars)
            scales = np.stack([radius, radius, s.bar_lengths], axis=1)
            handles["bars"] = sc.add_batched_meshes_simple(
                SCENE_NODES["bars"], verts, faces, batched_wxyzs=q, batched_positions=c,
                batched_scales=scales.astype(np.float32), batched_colors=_bar_colors(s.beta, close[:s.beta]),
                lod="off", cast_shadow=False, receive_shadow=False)
        if s.alpha:
            handles["strings"] = sc.add_line_segments(
                SCENE_NODES["strings"], _segments(N[0], s.strings), _string_colors(T[0], vmax, close[s.beta:]),
                thickness=STRING_WIDTH_PX, thickness_units="screen")
        sv, sfaces = _sphere(1)
        node_colors = np.tile(colors.NODE, (s.n, 1))
        node_colors[s.pinned_mask] = colors.PINNED
        handles["nodes"] = sc.add_batched_meshes_simple(
            SCENE_NODES["nodes"], sv, sfaces, batched_wxyzs=np.tile([1.0, 0, 0, 0], (s.n, 1)),
            batched_positions=N[0].T, batched_scales=np.full(s.n, node_r, dtype=np.float32),
            batched_colors=colors.viser_rgb(node_colors), lod="off", cast_shadow=False, receive_shadow=False)

        rec = server.get_scene_serializer()
        marked = np.zeros(s.beta + s.alpha, dtype=bool)  # the members drawn red in the frame recorded last
        for k in range(1, len(tf)):
            rec.insert_sleep(interval)
            close = contacts.mask(int(first[k]), int(last[k]))
            if s.beta:
                c, q, _ = bar_poses(N[k], s.bars)
                handles["bars"].batched_positions = c.astype(np.float32)
                handles["bars"].batched_wxyzs = q.astype(np.float32)
                if (close[:s.beta] != marked[:s.beta]).any():  # re-sent only when it changes
                    handles["bars"].batched_colors = _bar_colors(s.beta, close[:s.beta])
            if s.alpha:
                handles["strings"].points = _segments(N[k], s.strings)
                handles["strings"].colors = _string_colors(T[k], vmax, close[s.beta:])
            handles["nodes"].batched_positions = N[k].T.astype(np.float32)
            marked = close
        rec.insert_sleep(interval)
        page = page_title(rec.as_html(dark_mode=dark_mode), f"{s.name or 'tensegrity'} (replay)")
        return _with_legend(page, legend_html(vmax, strings=bool(s.alpha), bars=bool(s.beta)) + labels_script(s)
                            + contacts_html(contacts))
    finally:
        with contextlib.redirect_stdout(io.StringIO()):
            server.stop()


def _segments(N: np.ndarray, strings: np.ndarray) -> np.ndarray:
    return np.stack([N[:, strings[:, 0]].T, N[:, strings[:, 1]].T], axis=1).astype(np.float32)


def _string_colors(tension: np.ndarray, vmax: float, close: np.ndarray) -> np.ndarray:
    """(alpha, 2, 3) the strings' segment colours: by tension, the ``close`` ones in contact red."""
    c = colors.viser_rgb(with_contacts(colors.tension_colors(tension, vmax), close))  # viser: linear values
    return np.repeat(c[:, None, :], 2, axis=1)


def _bar_colors(beta: int, close: np.ndarray) -> np.ndarray:
    """(beta, 3) the bars' colours: grey, the ``close`` ones in contact red (viser's linear values)."""
    return colors.viser_rgb(with_contacts(np.tile(colors.BAR, (beta, 1)), close))


def contacts_html(contacts: Contacts) -> str:
    """The page's list of the run's close pairs (an HTML overlay, bottom left above the playback bar, and the
    same as JSON in a ``<script type="application/json" id="CONTACTS_ID-data">``): each pair (b1.., s1..),
    when it is close, s, in how many samples and how deep (or how close) it came; empty when no pair comes
    within the margin."""
    events = contacts.events()
    data = json.dumps({"threshold_m": contacts.threshold, "contacts": events})
    data = data.replace("<", "\\u003c").replace(">", "\\u003e").replace("&", "\\u0026")
    script = f'<script type="application/json" id="{CONTACTS_ID}-data">{data}</script>'
    if not events:
        return script
    what = "in contact" if contacts.threshold <= 0 else f"closer than {1e3 * contacts.threshold:.3g} mm"
    rows = [f"<div>{html.escape(e['pair'])}: t = {e['first_t']:.2f}-{e['last_t']:.2f} s ({e['samples']} "
            f"samples), {depth_text(e['least_clearance_m'])}</div>" for e in events[:MAX_LISTED]]
    if len(events) > MAX_LISTED:
        rows.append(f"<div>... and {len(events) - MAX_LISTED} more pairs</div>")
    r, g, b = (int(v) for v in colors.CONTACT)
    return (f'<div id="{CONTACTS_ID}" style="position:fixed;bottom:{CONTACTS_BOTTOM_PX}px;left:12px;z-index:1000;'
            f'padding:8px 10px;max-height:40vh;overflow:auto;background:rgba(255,255,255,0.88);color:#222;'
            f'font:12px/1.5 sans-serif;border-radius:6px;box-shadow:0 1px 4px rgba(0,0,0,0.25)">'
            f'<div style="color:rgb({r},{g},{b});font-weight:bold">members {what} (drawn red)</div>'
            f'{"".join(rows)}</div>{script}')


def write_replay_html(traj: Trajectory, path: str | os.PathLike, *, fps: float = 30.0, speed: float = 1.0,
                      max_frames: int | None = None) -> int:
    """Write a standalone replay page of ``traj`` to ``path`` (atomically); returns its size in bytes.

    The page (viser's client plus the recorded scene) plays the run with play, pause and a scrubber in any
    WebGL browser, opened from ``file://`` with no server. Bars are solid grey cylinders (their radius, or
    :func:`min_bar_radius`, :data:`BAR_MIN_PX` on screen: thicker than the strings), nodes dark spheres
    (pinned ones red), strings :data:`STRING_WIDTH_PX` lines coloured by tension over [0, the run's largest
    tension] (slack strings grey), as in :mod:`structures.export.colors`, with a legend of those colours
    (:func:`legend_html`) and a "labels" box that shows n1.., b1.., s1.. on the moving structure
    (:func:`labels_script`; an HTML overlay: viser's serializer records the scene, not its GUI).

    Args:
        traj: the run (``t`` (T,) s, ``N`` (T, 3, n) m, ``tension`` (T, alpha) N, ``structure``).
        fps: frames per second of the playback.
        speed: simulated seconds per wall-clock second (2 plays twice as fast).
        max_frames: at most this many frames (their spacing widens; the playback speed is kept).
    """
    html = replay_html(traj, fps=fps, speed=speed, max_frames=max_frames)
    atomic_write_text(path, html)
    return len(html.encode("utf-8"))
