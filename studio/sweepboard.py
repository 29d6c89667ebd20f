"""The sweep board: a sweep's results (``tensegrity sweep SWEEP.json --out DIR``) as a flat scatter plot in
the 3D scene, whose points a click picks (viser's GUI plots send no click events).

Pure part: a results folder read (:func:`load_folder`), its numeric columns (:func:`numeric_columns`), two
axes mapping values to the unit square (:func:`make_axis`: linear, or logarithmic when positive values span
more than :data:`structures.sweep.plots.LOG_SPAN`), a layout of the rows that have both figures
(:func:`layout`: unit coordinates, colours by status or by a metric, the Pareto front of
:func:`structures.sweep.plots.pareto_front`), where the board sits in the world (:func:`placement_for`) and
which point a click's ray aims at (:func:`pick_point`). Drawing: :class:`BoardView`, spheres for points, lines
for axes and ticks, scene labels for tick values and titles.

The board stands upright in the x-z plane, facing -y (the ``front`` view looks at it), far below the design
(:data:`DROP` board widths under its lowest node), so a camera framed on the board sees nothing of the design
and no ray aimed at a board point passes near a node.
"""

from __future__ import annotations

import dataclasses
import math
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import trimesh

from structures import formats
from structures.export.colors import colormap, viser_rgb
from structures.model import StructureError
from structures.sweep import case_scenario, load_sweep
from structures.sweep import metrics as metrics_mod
from structures.sweep.plots import LOG_SPAN, pareto_front
from structures.sweep.spec import Sweep

from .scene import ray_point_distance

__all__ = ["SweepData", "Axis", "Board", "Placement", "BoardView", "load_folder", "numeric_columns",
           "column_label", "make_axis", "layout", "placement_for", "pick_point", "readout", "message_text",
           "recorded", "front_legend", "status_counts", "case_design", "case_description", "STATUS",
           "STATUS_COLORS", "MAX_POINTS"]

STATUS = "status"  # the colour-by choice that colours points by their row's status
#: a row's status -> its points' colour (ok and diverged as the sweep's own plots draw them)
STATUS_COLORS = {metrics_mod.STATUS_OK: (31, 119, 180), metrics_mod.STATUS_DIVERGED: (255, 127, 14),
                 metrics_mod.STATUS_FAILED: (127, 127, 127)}
NO_FIGURE = (190, 190, 190)  # a point whose colour metric the run does not have
FRONT = (214, 39, 40)  # the Pareto front: a red line through its points and a red ring around each
AXIS = (60, 60, 60)
GRID = (215, 215, 215)
PAD = 0.05  # fraction of the board left free between the axes and the extreme points
POINT_FRACTION = 0.012  # a point's radius, as a fraction of the board's width
HALO_SCALE = 1.8  # a front point's halo radius, in point radii
#: point radii the (opaque) halo's centre stands behind its point's, seen face-on: just more than
#: sqrt(HALO_SCALE^2 - 1), so the halo's surface is behind the whole visible half of the point and shows as a
#: red ring around an unmixed point (a translucent halo in front made it a dark dot in a pink disc)
HALO_BEHIND = 1.1 * math.sqrt(HALO_SCALE ** 2 - 1.0)
TICKS = 5  # about this many ticks per axis
DROP = 10.0  # board widths between the design's lowest node and the board's top
REACH_PX = 6.0  # px: how far outside a point's sphere a click still takes it
MAX_POINTS = 20_000  # points drawn at most (every Pareto point kept; the others evenly thinned)
_UNITS = (("_n_per_m", "N/m"), ("_kg", "kg"), ("_m", "m"), ("_n", "N"), ("_s", "s"))
_NAMES = {"wall_s": "wall time (s)", "reached": "reached"}


@dataclasses.dataclass(frozen=True)
class SweepData:
    """A results folder read: the sweep that ran (``sweep.json``), its rows (dicts, in case order) and where
    they came from (``results.parquet``, or the parts of a sweep still running or interrupted)."""

    folder: Path
    sweep: Sweep
    rows: tuple[dict, ...]
    source: str


def _fail(folder: Path, problem: str) -> StructureError:
    return StructureError(f"--sweep {folder}: {problem}")


def _read_rows(folder: Path) -> tuple[list[dict], str]:
    """The folder's rows (by case) and their file: results.parquet, else its parts/ (an unfinished sweep)."""
    from structures.sweep import read_table
    from structures.sweep import results

    if (folder / "results.parquet").is_file():
        return read_table(folder), "results.parquet"
    rows = list(results.read_rows(folder).values())
    return sorted(rows, key=lambda r: (r.get("case") is None, r.get("case") or 0)), f"{results.PARTS}/"


def load_folder(path: str | os.PathLike) -> SweepData:
    """Read the results folder ``path`` (what ``tensegrity sweep --out DIR`` writes): StructureError, one line
    naming the folder, when it is missing, has no sweep.json or no results, or the rows are not that sweep's."""
    folder = Path(path)
    if not folder.is_dir():
        raise _fail(folder, "no such folder" if not folder.exists() else "not a folder")
    if not (folder / "sweep.json").is_file():
        raise _fail(folder, "no sweep.json in it (the folder `tensegrity sweep SWEEP.json --out DIR` writes)")
    sweep = load_sweep(folder / "sweep.json")
    rows, source = _read_rows(folder)
    if not rows:
        raise _fail(folder, "no results in it yet (no results.parquet, no rows in parts/)")
    columns = {"case", "status", *(p.name for p in sweep.parameters)}
    missing = sorted(columns - set(rows[0]))
    if missing:
        raise _fail(folder, f"{source} is not this sweep's table (no column {', '.join(missing)})")
    return SweepData(folder, sweep, tuple(rows), source)


# ====================================================================== columns and labels

def _number(v: Any) -> float | None:
    """A figure as a float; None for none, text, or a value that is not finite. Bools count 0/1."""
    if v is None or isinstance(v, str):
        return None
    try:
        x = float(v)
    except (TypeError, ValueError):
        return None
    return x if math.isfinite(x) else None


def numeric_columns(data: SweepData) -> list[str]:
    """The columns a board axis can show: numeric parameters, then numeric metrics (not ``reached``), each
    with at least one figure."""
    params = [p.name for p in data.sweep.parameters if p.column_type in ("int", "float")]
    metrics = [m for m in data.sweep.metrics if metrics_mod.TYPES[m] in ("int", "float")]
    return [c for c in params + metrics if any(_number(r.get(c)) is not None for r in data.rows)]


def column_label(data: SweepData, column: str) -> str:
    """A column as a person reads it: a parameter by its name and path (``psi (control.objectives[0].psi)``),
    a metric in words with its unit (``peak tension (N)``)."""
    for p in data.sweep.parameters:
        if p.name == column:
            return f"{p.name} ({p.text})"
    if column in _NAMES:
        return _NAMES[column]
    for suffix, unit in _UNITS:
        if column.endswith(suffix):
            return f"{column[:-len(suffix)].replace('_', ' ')} ({unit})"
    return column.replace("_", " ")


def _show(v: Any) -> str:
    if v is None:
        return "—"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        return f"{v:.6g}"
    return str(v)


def message_text(row: Mapping[str, Any]) -> str:
    """A row's message without the status it may begin with (``diverged: bar-length ...`` of a diverged
    row reads ``bar-length ...``: the read-out says the status already)."""
    message, status = str(row.get("message") or ""), str(row.get("status") or "")
    prefix = f"{status}: "
    return message[len(prefix):] if status and message.startswith(prefix) else message


def recorded(data: SweepData) -> str:
    """How many cases the folder holds: ``9 cases (results.parquet)``, or, with fewer rows than the sweep
    (sweep.json) has cases, ``6 of 9 cases recorded (interrupted ...: run the same sweep command again ...)``."""
    planned, n = data.sweep.case_count, len(data.rows)
    if n < planned:
        return (f"{n} of {planned} cases recorded (interrupted or still running: run the same sweep command "
                "again to finish)")
    return f"{n} cases ({data.source})"


def readout(data: SweepData, row: Mapping[str, Any]) -> str:
    """A row as markdown: its case (1-based, of the sweep's planned cases), status and message, parameters,
    metrics."""
    case = row.get("case")
    head = f"**case {case + 1} of {data.sweep.case_count}**" if isinstance(case, int) else "**case ?**"
    lines = [f"{head} · {row.get('status', '?')}"]
    if message_text(row):
        lines.append(f"message: {message_text(row)}")
    lines += [f"- {column_label(data, p.name)} = {_show(row.get(p.name))}" for p in data.sweep.parameters]
    lines += [f"- {column_label(data, m)}: {_show(row.get(m))}" for m in data.sweep.metrics if m in row]
    return "\n".join(lines)


def status_counts(rows: Sequence[Mapping[str, Any]]) -> str:
    """``ok 5 · failed 1 · diverged 0`` (every status, also those with no row)."""
    counts = {s: 0 for s in (metrics_mod.STATUS_OK, metrics_mod.STATUS_FAILED, metrics_mod.STATUS_DIVERGED)}
    for r in rows:
        counts[r.get("status")] = counts.get(r.get("status"), 0) + 1
    return " · ".join(f"{s} {n}" for s, n in counts.items())


def case_design(data: SweepData, row: Mapping[str, Any]) -> formats.Scenario:
    """The scenario of a row's case (structure built, validated): StructureError in one line when it no
    longer builds."""
    case = row.get("case")
    source = f"sweep case {case + 1}" if isinstance(case, int) else "sweep case"
    d = case_scenario(data.sweep, row)
    d["description"] = case_description(data, row, str(d.get("description") or ""))
    return formats.scenario_from_dict(d, data.folder, source=source)


def case_description(data: SweepData, row: Mapping[str, Any], base: str) -> str:
    """The loaded case's description: which case, its values first (the base's own text may name others,
    e.g. "in 3 s" where this case deploys in 2 s), then the base's text."""
    case = row.get("case")
    which = f"case {case + 1} of {data.sweep.case_count}" if isinstance(case, int) else "a case"
    values = ", ".join(f"{p.name} = {_show(row.get(p.name))}" for p in data.sweep.parameters)
    sweep = data.sweep.name or data.folder.name
    return f"Sweep {sweep!r}, {which}: {values}." + (f" The base scenario, before these values: {base}" if base
                                                     else "")


# ====================================================================== axes and layout

@dataclasses.dataclass(frozen=True)
class Axis:
    """One board axis: ``column`` from ``lo`` to ``hi`` (its units), logarithmic or linear; ``ticks``: (unit
    position in [0, 1], text)."""

    column: str
    lo: float
    hi: float
    log: bool
    ticks: tuple[tuple[float, str], ...]

    def unit(self, values: np.ndarray) -> np.ndarray:
        """Values (k,) to board coordinates in [PAD, 1 - PAD]."""
        v = np.asarray(values, dtype=float)
        a, b = (math.log10(self.lo), math.log10(self.hi)) if self.log else (self.lo, self.hi)
        w = np.log10(v) if self.log else v
        return PAD + (1.0 - 2.0 * PAD) * (w - a) / (b - a)


def _nice_step(span: float, count: int = TICKS) -> float:
    """A round step (1, 2 or 5 x 10^k) giving about ``count`` ticks over ``span``."""
    raw = span / max(count - 1, 1)
    k = math.floor(math.log10(raw))
    return min((m * 10.0 ** k for m in (1, 2, 5, 10)), key=lambda s: abs(math.log(s / raw)))


def _linear_ticks(lo: float, hi: float) -> list[float]:
    step = _nice_step(hi - lo)
    first = math.ceil(lo / step - 1e-9)
    return [k * step for k in range(first, int(math.floor(hi / step + 1e-9)) + 1)]


def _log_ticks(lo: float, hi: float) -> list[float]:
    return [10.0 ** k for k in range(math.ceil(math.log10(lo) - 1e-9), math.floor(math.log10(hi) + 1e-9) + 1)]


def make_axis(column: str, values: Sequence[float]) -> Axis:
    """The axis of ``column`` over ``values`` (finite floats, at least one): their range (a single value
    widened to +-10 %, or +-0.5 at zero), logarithmic when all are positive and span more than LOG_SPAN."""
    lo, hi = float(min(values)), float(max(values))
    log = lo > 0 and hi / lo > LOG_SPAN
    if hi - lo <= 1e-12 * max(abs(lo), abs(hi), 1e-300):
        half = 0.1 * abs(lo) if lo != 0 else 0.5
        lo, hi = lo - half, hi + half
    marks = _log_ticks(lo, hi) if log else _linear_ticks(lo, hi)
    draft = Axis(column, lo, hi, log, ())
    ticks = tuple((float(draft.unit(np.array([m]))[0]), f"{m:.4g}") for m in marks)
    return Axis(column, lo, hi, log, ticks)


@dataclasses.dataclass(frozen=True)
class Board:
    """What the board draws: ``rows`` (indices into the data's rows) of the points, their unit coordinates
    ``uv`` (k, 2) and ``colors`` (k, 3) uint8, ``front`` (positions in ``rows``, sorted along x) of the
    Pareto points (``front_line``: of the two metrics on the axes, drawn joined; else of the sweep's pair,
    marked only), the axes and their ``titles`` (as people read them), the colour's legend (a line of
    text), ``dropped`` (rows without both figures, not drawn) and ``thinned`` (rows left out above
    :data:`MAX_POINTS`)."""

    rows: tuple[int, ...]
    uv: np.ndarray
    colors: np.ndarray
    front: tuple[int, ...]
    front_line: bool
    x: Axis
    y: Axis
    titles: tuple[str, str]
    legend: str
    dropped: int
    thinned: int = 0


def _colors(data: SweepData, rows: Sequence[dict], colour: str) -> tuple[np.ndarray, str]:
    """Point colours (k, 3) uint8 by status, or by a metric's value (viridis over its range; grey without
    one), and the legend."""
    if colour == STATUS:
        cols = np.array([STATUS_COLORS.get(r.get("status"), NO_FIGURE) for r in rows], dtype=np.uint8)
        return cols.reshape(-1, 3), "colour: status (ok blue, diverged orange, failed grey)"
    v = np.array([np.nan if _number(r.get(colour)) is None else _number(r.get(colour)) for r in rows], dtype=float)
    finite = v[np.isfinite(v)]
    cols = np.tile(np.array(NO_FIGURE, dtype=np.uint8), (len(rows), 1))
    if finite.size == 0:
        return cols, f"colour: {column_label(data, colour)}: no figures"
    lo, hi = float(finite.min()), float(finite.max())
    log = lo > 0 and hi / lo > LOG_SPAN  # as the axes: a diverged run's figure would make the rest one colour
    w, a, b = (np.log10(v), math.log10(lo), math.log10(hi)) if log else (v, lo, hi)
    u = (w - a) / (b - a) if hi > lo else np.full_like(v, 0.5)
    ok = np.isfinite(v)
    cols[ok] = colormap(u[ok])
    span = f"from {lo:.4g} (purple) to {hi:.4g} (yellow)" if hi > lo else f"all {lo:.4g}"
    span += ", log scale" if log else ""
    return cols, f"colour: {column_label(data, colour)} {span}; grey: none"


def _front_pair(data: SweepData, x: str, y: str) -> tuple[str, str]:
    """The two metrics whose Pareto front is marked: the axes' when both are metrics, else the sweep's."""
    if x in metrics_mod.SENSE and y in metrics_mod.SENSE and x != y:
        return x, y
    return data.sweep.pareto


def _thin(idx: list[int], keep: set[int], most: int) -> list[int]:
    """At most ``most`` of ``idx`` (in order): every one in ``keep``, the others evenly strided."""
    if len(idx) <= most:
        return idx
    rest = [i for i in idx if i not in keep]
    room = max(most - len(keep), 0)
    chosen = set(rest[k] for k in np.linspace(0, len(rest) - 1, room).astype(int)) if room else set()
    return [i for i in idx if i in keep or i in chosen]


def layout(data: SweepData, x: str, y: str, colour: str = STATUS, most: int = MAX_POINTS) -> Board:
    """The board of ``data`` with ``x`` and ``y`` on its axes and points coloured by ``colour``
    (:data:`STATUS` or a column): StructureError when no row has both figures."""
    rows = data.rows
    both = [i for i, r in enumerate(rows) if _number(r.get(x)) is not None and _number(r.get(y)) is not None]
    if not both:
        raise StructureError(f"no case has both {column_label(data, x)} and {column_label(data, y)}")
    a, b = _front_pair(data, x, y)
    plotted = set(both)
    front_rows = [i for i in pareto_front(rows, a, b) if i in plotted]
    shown = _thin(both, set(front_rows), most)
    X = make_axis(x, [_number(rows[i][x]) for i in both])
    Y = make_axis(y, [_number(rows[i][y]) for i in both])
    uv = np.column_stack([X.unit(np.array([_number(rows[i][x]) for i in shown])),
                          Y.unit(np.array([_number(rows[i][y]) for i in shown]))])
    colors, legend = _colors(data, [rows[i] for i in shown], colour)
    where = {i: k for k, i in enumerate(shown)}
    front = tuple(sorted((where[i] for i in front_rows), key=lambda k: (uv[k, 0], uv[k, 1])))
    line = (a, b) == (x, y)
    legend += "; " + front_legend(column_label(data, a), column_label(data, b), len(front), line)
    titles = (column_label(data, x), column_label(data, y))
    return Board(tuple(shown), uv, colors, front, line, X, Y, titles, legend, len(rows) - len(both),
                 len(both) - len(shown))


def front_legend(a: str, b: str, points: int, line: bool) -> str:
    """The legend's words for the Pareto front of metrics ``a`` and ``b`` as :class:`BoardView` draws it:
    ``points`` points ringed in red, joined by a red line when ``line`` and there are two or more."""
    if not points:
        return f"no point of the Pareto front of {a} and {b} is drawn"
    joined = ", joined by a red line" if line and points > 1 else ""
    return f"Pareto front of {a} and {b}: points ringed in red{joined}"


# ====================================================================== in the world

@dataclasses.dataclass(frozen=True)
class Placement:
    """Where the board stands: ``origin`` (3,) its lower-left corner (the axes' crossing), m; ``width``, m; it
    spans +x (its x axis) and +z (its y axis)."""

    origin: np.ndarray
    width: float

    def world(self, uv: np.ndarray) -> np.ndarray:
        """Unit board coordinates (k, 2) to world points (k, 3), m."""
        uv = np.asarray(uv, dtype=float).reshape(-1, 2)
        return self.origin + self.width * np.column_stack([uv[:, 0], np.zeros(len(uv)), uv[:, 1]])

    def frame_points(self) -> np.ndarray:
        """(3, m) what a camera on the board must show: the board with room for tick labels and titles."""
        return self.world(np.array([[-0.22, -0.2], [1.05, -0.2], [-0.22, 1.1], [1.05, 1.1]])).T


def placement_for(box: tuple[np.ndarray, np.ndarray]) -> Placement:
    """The board for a design of bounding box ``box`` (lo, hi), m: as wide as the design's diagonal (at least
    1 m), centred under it in x and y, :data:`DROP` widths below its lowest point."""
    lo, hi = (np.asarray(c, dtype=float) for c in box)
    width = max(float(np.linalg.norm(hi - lo)), 1.0)
    centre = 0.5 * (lo + hi)
    top = float(lo[2]) - DROP * width
    return Placement(np.array([centre[0] - 0.5 * width, centre[1], top - width]), width)


def pick_point(o: Any, d: Any, P: np.ndarray, radius: float, pixel_angle: float,
               reach_px: float = REACH_PX) -> int | None:
    """The point of P (k, 3) a click along the ray o + t d aims at: among those the ray passes within
    ``radius`` m plus ``reach_px`` pixels (``pixel_angle`` rad per pixel times the depth), the one it passes
    closest to in pixels; None when none is."""
    o, d = np.asarray(o, dtype=float), np.asarray(d, dtype=float)
    nd = float(np.linalg.norm(d)) if d.shape == (3,) else 0.0
    if len(P) == 0 or o.shape != (3,) or not (np.all(np.isfinite(o)) and np.all(np.isfinite(d)) and nd > 0):
        return None
    dist, t = ray_point_distance(o, d / nd, np.asarray(P, dtype=float))
    px = np.maximum(max(float(pixel_angle), 1e-9) * t, 1e-12)
    hit = (t > 0) & (dist <= radius + reach_px * px)
    if not hit.any():
        return None
    idx = np.flatnonzero(hit)
    return int(idx[np.argmin((dist[idx] - radius) / px[idx])])


def _sphere() -> tuple[np.ndarray, np.ndarray]:
    m = trimesh.creation.icosphere(subdivisions=1, radius=1.0)
    return np.asarray(m.vertices, dtype=np.float32), np.asarray(m.faces, dtype=np.uint32)


class BoardView:
    """The board's scene objects under ``name`` in one tab's scene: :meth:`show` draws a :class:`Board` at a
    :class:`Placement` (replacing what was drawn), :meth:`hide` removes it, :meth:`pick` resolves a ray."""

    def __init__(self, scene, name: str = "/sweep_board"):
        self.scene = scene
        self.name = name
        self.handles: list = []
        self.points: np.ndarray = np.zeros((0, 3))  # (k, 3) world positions drawn, m
        self.radius = 0.0
        self._sphere = _sphere()

    def show(self, board: Board, place: Placement) -> None:
        self.hide()
        self.radius = POINT_FRACTION * place.width
        self.points = place.world(board.uv)
        self._add_axes(board, place)
        self._add_spheres("points", self.points, board.colors, self.radius)
        if board.front:  # opaque red spheres behind the front's points: a red ring around each
            halo = np.tile(np.array(FRONT, dtype=np.uint8), (len(board.front), 1))
            behind = np.array([0.0, HALO_BEHIND * self.radius, 0.0])  # the camera looks along +y
            self._add_spheres("front", self.points[list(board.front)] + behind, halo, HALO_SCALE * self.radius)
            if board.front_line and len(board.front) > 1:
                P = self.points[list(board.front)]
                seg = np.stack([P[:-1], P[1:]], axis=1).astype(np.float32)
                self.handles.append(self.scene.add_line_segments(
                    f"{self.name}/front_line", seg, viser_rgb(np.tile(np.array(FRONT, np.uint8), (len(seg), 2, 1))),
                    thickness=2.0, thickness_units="screen"))

    def _add_spheres(self, what: str, P: np.ndarray, colors: np.ndarray, r: float) -> None:
        self.handles.append(self.scene.add_batched_meshes_simple(
            f"{self.name}/{what}", self._sphere[0], self._sphere[1],
            batched_wxyzs=np.tile([1.0, 0.0, 0.0, 0.0], (len(P), 1)), batched_positions=P.astype(np.float32),
            batched_scales=np.full(len(P), r, np.float32), batched_colors=viser_rgb(np.asarray(colors, np.uint8)),
            lod="off", cast_shadow=False))

    def _add_lines(self, what: str, segs: list, place: Placement, color: tuple, width: float,
                   behind: float) -> None:
        """Segments given by their unit board ends (s, 2, 2), ``behind`` board widths behind the points."""
        P = place.world(np.array(segs, dtype=float).reshape(-1, 2)).reshape(-1, 2, 3)
        P[:, :, 1] += behind * place.width  # the camera looks along +y: farther from it
        colors = viser_rgb(np.tile(np.array(color, np.uint8), (len(P), 2, 1)))
        self.handles.append(self.scene.add_line_segments(f"{self.name}/{what}", P.astype(np.float32), colors,
                                                         thickness=width, thickness_units="screen"))

    def _add_axes(self, board: Board, place: Placement) -> None:
        """The two axes with their tick marks, and a light grid at the ticks behind them."""
        tick = 0.015
        xs, ys = [u for u, _ in board.x.ticks], [v for v, _ in board.y.ticks]
        grid = [((u, 0), (u, 1)) for u in xs] + [((0, v), (1, v)) for v in ys]
        axes = [((0, 0), (1, 0)), ((0, 0), (0, 1))]
        axes += [((u, 0), (u, -tick)) for u in xs] + [((0, v), (-tick, v)) for v in ys]
        if grid:
            self._add_lines("grid", grid, place, GRID, 1.0, 2e-3)
        self._add_lines("axes", axes, place, AXIS, 2.0, 1e-3)
        self._add_texts(board, place)

    def _add_texts(self, board: Board, place: Placement) -> None:
        """Tick values beside the axes and the axis titles (screen-sized labels, always facing the camera)."""
        texts = [(f"x{k}", t, (u, -0.06), "top-center") for k, (u, t) in enumerate(board.x.ticks)]
        texts += [(f"y{k}", t, (-0.03, v), "center-right") for k, (v, t) in enumerate(board.y.ticks)]
        texts += [("xtitle", board.titles[0] + (", log scale" if board.x.log else ""), (0.5, -0.14), "top-center"),
                  ("ytitle", board.titles[1] + (", log scale" if board.y.log else ""), (0.0, 1.05), "bottom-left")]
        for key, text, uv, anchor in texts:
            self.handles.append(self.scene.add_label(f"{self.name}/labels/{key}", text,
                                                     position=place.world(np.array([uv]))[0],
                                                     font_screen_scale=0.8, anchor=anchor))

    def hide(self) -> None:
        for h in self.handles:
            h.remove()
        self.handles = []
        self.points = np.zeros((0, 3))

    def pick(self, o: Any, d: Any, pixel_angle: float) -> int | None:
        """The drawn point (index into the board's ``rows``) a ray aims at, or None."""
        return pick_point(o, d, self.points, self.radius, pixel_angle)
