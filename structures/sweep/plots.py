"""A sweep's results drawn: each metric against each parameter, and the Pareto front of two metrics, as PNG
(matplotlib's Agg canvas, no display) and as one self-contained HTML page (the rows embedded as JSON, drawn by
plain JavaScript as SVG: axes chosen from any column, the front of the chosen pair marked, a row's every
figure on hover; no network).

A row enters a plot when the figure exists (``None`` marks a figure a run does not have, and a failed case
has none); diverged runs are drawn in their own colour and never belong to a front.
"""

from __future__ import annotations

import html
import json
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from ..fileio import atomic_path
from . import metrics as metrics_mod
from .spec import Sweep

__all__ = ["pareto_front", "metric_figure", "pareto_figure", "html_page", "write_plots"]

_COLOURS = {metrics_mod.STATUS_OK: "#1f77b4", metrics_mod.STATUS_DIVERGED: "#ff7f0e"}
_FRONT = "#d62728"
#: an axis whose positive values span more than this ratio is drawn logarithmic
LOG_SPAN = 1e3


def _number(v: Any) -> float | None:
    if v is None or isinstance(v, str):
        return None
    x = float(v)
    return x if math.isfinite(x) else None


def pareto_front(rows: Sequence[dict], a: str, b: str) -> list[int]:
    """Indices of the rows (status ok, both figures present) that no other such row beats on both ``a`` and
    ``b`` (better as :data:`structures.sweep.metrics.SENSE` says), sorted by ``a``."""
    sign = {m: (-1.0 if metrics_mod.SENSE.get(m, "min") == "max" else 1.0) for m in (a, b)}
    pts = [(sign[a] * _number(r[a]), sign[b] * _number(r[b]), i) for i, r in enumerate(rows)
           if r.get("status") == metrics_mod.STATUS_OK and _number(r.get(a)) is not None
           and _number(r.get(b)) is not None]
    pts.sort()
    front, best = [], math.inf
    for x, y, i in pts:  # by x ascending (ties: y ascending): kept when it beats every earlier y
        if y < best:
            front.append(i)
            best = y
    return front


def _axis_values(rows: Sequence[dict], column: str) -> tuple[list[float | None], list[str] | None]:
    """Numbers to plot a column at; a column of text (a JSON parameter) is placed at category positions."""
    raw = [r.get(column) for r in rows]
    if all(v is None or not isinstance(v, str) for v in raw):
        return [_number(v) for v in raw], None
    cats = sorted({str(v) for v in raw if v is not None})
    return [None if v is None else float(cats.index(str(v))) for v in raw], cats


def _log_if_wide(set_scale: Any, values: list[float]) -> None:
    """A log axis when the values are positive and span more than :data:`LOG_SPAN` (a diverged run's peaks
    would flatten every other point onto the axis)."""
    if values and min(values) > 0 and max(values) / min(values) > LOG_SPAN:
        set_scale("log")


def _scatter(ax: Any, rows: Sequence[dict], x: str, y: str) -> None:
    xs, cats = _axis_values(rows, x)
    ys = [_number(r.get(y)) for r in rows]
    for status, colour in _COLOURS.items():
        pts = [(a, b) for a, b, r in zip(xs, ys, rows) if a is not None and b is not None and r["status"] == status]
        if pts:
            ax.scatter([p[0] for p in pts], [p[1] for p in pts], s=14, color=colour, label=status)
    _log_if_wide(ax.set_yscale, [b for b in ys if b is not None])
    if cats is None:
        _log_if_wide(ax.set_xscale, [a for a in xs if a is not None])
    else:
        ax.set_xticks(range(len(cats)), [c[:16] for c in cats], rotation=30, fontsize=7)
    ax.set_xlabel(x, fontsize=8)
    ax.set_ylabel(y, fontsize=8)
    ax.tick_params(labelsize=7)
    ax.grid(alpha=0.3)


def varying_metrics(rows: Sequence[dict], metrics: Sequence[str]) -> tuple[list[str], dict[str, float]]:
    """The metrics whose figure differs between the rows (in order) and those with one value in every row that
    has it ({metric: value}): a panel of a constant (the arm's mass, "reached" 1 everywhere) is a flat line on
    an invented range. A metric no row has counts as varying (its panel says it is empty); when every metric
    is constant all are kept as panels."""
    varying, same = [], {}
    for m in metrics:
        values = {_number(r.get(m)) for r in rows} - {None}
        if len(values) == 1:
            same[m] = values.pop()
        else:
            varying.append(m)
    return (varying, same) if varying else (list(metrics), {})


def metric_figure(rows: Sequence[dict], parameter: str, metrics: Sequence[str], title: str = "") -> Any:
    """A matplotlib Figure: one panel per metric against ``parameter``."""
    from matplotlib.figure import Figure

    cols = min(3, len(metrics))
    nrows = math.ceil(len(metrics) / cols)
    fig = Figure(figsize=(4.2 * cols, 3.2 * nrows), layout="constrained")
    axes = fig.subplots(nrows, cols, squeeze=False)
    for k, ax in enumerate(axes.flat):
        if k < len(metrics):
            _scatter(ax, rows, parameter, metrics[k])
        else:
            ax.set_visible(False)
    axes.flat[0].legend(fontsize=7)
    fig.suptitle(title or f"metrics against {parameter}", fontsize=10)
    return fig


def pareto_figure(rows: Sequence[dict], a: str, b: str, title: str = "") -> Any:
    """A matplotlib Figure: ``b`` against ``a`` for every finished run (status ok), the Pareto front joined in
    red."""
    rows_all = rows
    from matplotlib.figure import Figure

    fig = Figure(figsize=(5.5, 4.2), layout="constrained")
    ax = fig.subplots()
    ok = [r for r in rows if r.get("status") == metrics_mod.STATUS_OK]
    _scatter(ax, ok, a, b)
    rows = ok
    front = pareto_front(rows, a, b)
    if front:
        ax.plot([_number(rows[i][a]) for i in front], [_number(rows[i][b]) for i in front], "o-", color=_FRONT,
                ms=5, lw=1.2, label=f"Pareto front ({len(front)})")
    ax.legend(fontsize=7)
    better = lambda m: "higher" if metrics_mod.SENSE.get(m) == "max" else "lower"  # noqa: E731
    left = len(rows_all) - len(ok)
    ax.set_title(title or f"{b} ({better(b)} is better) against {a} ({better(a)} is better)"
                 + (f"\n{left} diverged or failed runs not shown" if left else ""), fontsize=9)
    return fig


def _save(fig: Any, path: Path) -> Path:
    with atomic_path(path, "--out") as tmp:
        fig.savefig(tmp, format="png", dpi=110)
    return path


_PAGE = """<!doctype html>
<html><head><meta charset="utf-8"><title>__TITLE__</title>
<style>
body{font:13px system-ui,sans-serif;margin:16px;color:#222}
svg{border:1px solid #ccc;background:#fff} .tip{position:fixed;background:#fffbe6;border:1px solid #aaa;
padding:4px 6px;font:11px monospace;white-space:pre;pointer-events:none;display:none}
table{border-collapse:collapse;font:11px monospace;margin-top:12px} td,th{border:1px solid #ddd;padding:2px 5px}
th{cursor:pointer;background:#f4f4f4}
</style></head><body>
<h2 id="title"></h2><p id="desc"></p>
<label>x <select id="x"></select></label> <label>y <select id="y"></select></label>
<label><input type="checkbox" id="front" checked> Pareto front (red)</label>
<div><svg id="plot" width="760" height="460"></svg></div>
<div class="tip" id="tip"></div>
<table id="table"></table>
<script>
const DATA = __DATA__;
const rows = DATA.rows, cols = DATA.columns, sense = DATA.sense;
document.getElementById("title").textContent = DATA.name;
document.getElementById("desc").textContent = DATA.description + " (" + rows.length +
  " cases, numbered from 1 here as in the studio; results.csv's case column counts from 0)";
const num = v => (typeof v === "number" && isFinite(v)) ? v : (typeof v === "boolean" ? +v : null);
const colour = {ok: "#1f77b4", diverged: "#ff7f0e"};
const sx = document.getElementById("x"), sy = document.getElementById("y");
for (const c of cols.filter(c => rows.some(r => num(r[c]) !== null))) {
  for (const s of [sx, sy]) { const o = document.createElement("option"); o.value = o.textContent = c; s.appendChild(o); }
}
sx.value = DATA.x; sy.value = DATA.y;
function front(x, y) {
  const sg = m => sense[m] === "max" ? -1 : 1;
  const pts = rows.map((r, i) => [num(r[x]), num(r[y]), i])
    .filter(p => rows[p[2]].status === "ok" && p[0] !== null && p[1] !== null)
    .map(p => [sg(x) * p[0], sg(y) * p[1], p[2]])
    .sort((a, b) => a[0] - b[0] || a[1] - b[1]);
  const out = []; let best = Infinity;
  for (const p of pts) if (p[1] < best) { out.push(p[2]); best = p[1]; }
  return out;
}
const NS = "http://www.w3.org/2000/svg";
function el(name, attrs, parent) {
  const e = document.createElementNS(NS, name);
  for (const k in attrs) e.setAttribute(k, attrs[k]);
  parent.appendChild(e); return e;
}
function draw() {
  const svg = document.getElementById("plot"); svg.innerHTML = "";
  const x = sx.value, y = sy.value, W = 760, H = 460, L = 70, B = 50, T = 15, R = 15;
  const pts = rows.map((r, i) => [num(r[x]), num(r[y]), i]).filter(p => p[0] !== null && p[1] !== null);
  if (!pts.length) return;
  let [x0, x1] = [Math.min(...pts.map(p => p[0])), Math.max(...pts.map(p => p[0]))];
  let [y0, y1] = [Math.min(...pts.map(p => p[1])), Math.max(...pts.map(p => p[1]))];
  if (x0 === x1) { x0 -= 1; x1 += 1; } if (y0 === y1) { y0 -= 1; y1 += 1; }
  const mx = 0.04 * (x1 - x0), my = 0.04 * (y1 - y0); x0 -= mx; x1 += mx; y0 -= my; y1 += my;
  const px = v => L + (v - x0) / (x1 - x0) * (W - L - R), py = v => H - B - (v - y0) / (y1 - y0) * (H - T - B);
  el("line", {x1: L, y1: H - B, x2: W - R, y2: H - B, stroke: "#444"}, svg);
  el("line", {x1: L, y1: T, x2: L, y2: H - B, stroke: "#444"}, svg);
  for (let k = 0; k <= 4; k++) {
    const vx = x0 + k * (x1 - x0) / 4, vy = y0 + k * (y1 - y0) / 4;
    el("text", {x: px(vx), y: H - B + 16, "text-anchor": "middle", "font-size": 11}, svg).textContent = vx.toPrecision(3);
    el("text", {x: L - 6, y: py(vy) + 4, "text-anchor": "end", "font-size": 11}, svg).textContent = vy.toPrecision(3);
  }
  el("text", {x: (L + W - R) / 2, y: H - 10, "text-anchor": "middle"}, svg).textContent = x;
  el("text", {x: 14, y: (T + H - B) / 2, transform: `rotate(-90 14 ${(T + H - B) / 2})`, "text-anchor": "middle"}, svg).textContent = y;
  const f = document.getElementById("front").checked ? front(x, y) : [], onFront = new Set(f);
  if (f.length) el("polyline", {points: f.map(i => px(num(rows[i][x])) + "," + py(num(rows[i][y]))).join(" "),
                                fill: "none", stroke: "#d62728", "stroke-width": 1.5}, svg);
  const tip = document.getElementById("tip");
  tip.style.display = "none";  // its circle is gone: a tip left up would describe whatever is drawn there now
  for (const [vx, vy, i] of pts) {  // the front's points red (a front of one point is no line)
    const c = el("circle", {cx: px(vx), cy: py(vy), r: onFront.has(i) ? 5 : 4, "data-case": rows[i].case,
                            fill: onFront.has(i) ? "#d62728" : (colour[rows[i].status] || "#999")}, svg);
    c.addEventListener("mouseenter", ev => { tip.textContent = Object.entries(rows[i]).filter(([k]) => k !== "key")
      .map(([k, v]) => k + ": " + v).join("\\n"); tip.style.display = "block"; tip.style.left = (ev.clientX + 12) + "px";
      tip.style.top = (ev.clientY + 12) + "px"; });
    c.addEventListener("mouseleave", () => { tip.style.display = "none"; });
  }
}
function table() {
  const t = document.getElementById("table"), head = ["case", ...cols.filter(c => c !== "case" && c !== "key")];
  const tr = document.createElement("tr"); t.appendChild(tr);
  for (const c of head) { const th = document.createElement("th"); th.textContent = c; tr.appendChild(th); }
  for (const r of rows) {
    const row = document.createElement("tr"); t.appendChild(row);
    for (const c of head) { const td = document.createElement("td"); const v = r[c];
      td.textContent = typeof v === "number" ? (Number.isInteger(v) ? v : v.toPrecision(6)) : (v === null ? "" : v);
      row.appendChild(td); }
  }
}
sx.onchange = sy.onchange = document.getElementById("front").onchange = draw;
draw(); table();
</script></body></html>
"""


def _embedded(value: Any) -> str:
    """JSON safe inside a <script> element (no "</", no NaN)."""
    text = json.dumps(value, allow_nan=False, ensure_ascii=True, default=lambda o: None)
    return text.replace("</", "<\\/").replace("<!--", "<\\!--")


def html_page(sweep: Sweep, rows: Sequence[dict]) -> str:
    """The interactive page: every row, every column, axes to choose, the front of the chosen pair. Cases are
    numbered for people there, from 1 (the studio's "case 1 of 9"; the files' case column counts from 0)."""
    columns = ["case", *(p.name for p in sweep.parameters), "status", "message", *sweep.metrics]
    clean = [{c: (_number(r.get(c)) if isinstance(r.get(c), float) else r.get(c)) for c in columns} for r in rows]
    for r in clean:
        if isinstance(r["case"], int):
            r["case"] += 1
    data = {"name": sweep.name or sweep.source, "description": sweep.description, "columns": columns,
            "rows": clean, "sense": metrics_mod.SENSE, "x": sweep.pareto[0], "y": sweep.pareto[1]}
    return _PAGE.replace("__TITLE__", html.escape(sweep.name or "sweep")).replace("__DATA__", _embedded(data))


def write_plots(sweep: Sweep, rows: Sequence[dict], out: str | Path) -> list[Path]:
    """``sweep_<parameter>.png`` per parameter (every metric against it), ``sweep_pareto.png`` (the two metrics
    of ``sweep.pareto``) and ``sweep.html`` (interactive) in ``out``; returns the paths."""
    out = Path(out)
    shown, same = varying_metrics(rows, [m for m in sweep.metrics if m != "wall_s"] or list(sweep.metrics))
    note = ("\nthe same in every case: " + ", ".join(f"{m} = {v:.4g}" for m, v in same.items())) if same else ""
    paths = [_save(metric_figure(rows, p.name, shown, f"{sweep.name}: metrics against {p.name}{note}"),
                   out / f"sweep_{p.name}.png") for p in sweep.parameters]
    a, b = sweep.pareto
    paths.append(_save(pareto_figure(rows, a, b), out / "sweep_pareto.png"))
    page = out / "sweep.html"
    with atomic_path(page, "--out") as tmp:
        tmp.write_text(html_page(sweep, rows), encoding="utf-8")
    paths.append(page)
    return paths
