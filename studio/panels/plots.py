"""Plots panel (viser's uPlot, x axis in seconds): a chosen node coordinate against its reference, the
force densities, the tracking error and the controller residual on a log scale, a chosen string's tension
and the energy (kinetic, potential, total: ``Dynamics.energy``); updated live. Each plot's data, as it is
plotted (the same samples, the same units), downloads as CSV.

Ticks people can read: uPlot's own labels round to three decimals (a tracking error of 2e-4 m reads "0"),
and viser cannot send it a tick function, so linear plots are scaled by an SI prefix chosen from the data
and carry the unit in their labels ("|error| (mm)"), and the log plot gets its decades as static ticks
("1e-9", "1e-6"). The node is chosen by its label (n1 .. nn, the thesis's numbering), the string by its
label (s1 .. s_alpha), and both choices go back to the design's default whenever the design changes.
"""

from __future__ import annotations

import dataclasses
import math
import threading
from typing import Any

import numpy as np

from structures import strings

from ..session import tracking_error
from . import Context

MAX_POINTS = 600
MAX_DECADE_TICKS = 7  # at most this many labelled decades on the log axis (every 2nd, 3rd ... beyond)
SI_PREFIXES = {-12: "p", -9: "n", -6: "µ", -3: "m", 0: "", 3: "k", 6: "M", 9: "G"}
X_AXIS = {"label": "t (s)"}
ROUND_OFF = 1e-12  # magnitudes below this are taken for zero when choosing a unit prefix
#: line colours of plots with one series per string (matplotlib's tab10), cycled beyond ten
SERIES_COLORS = ("#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2", "#7f7f7f",
                 "#bcbd22", "#17becf")


def coloured_series(labels: tuple[str, ...] | list[str]) -> tuple[dict[str, Any], ...]:
    """uPlot series for x = t (s) and one line per label, each with a colour of :data:`SERIES_COLORS`
    (uPlot draws a series without a ``stroke`` invisible: only its legend shows)."""
    return ({"label": "t (s)"}, *({"label": str(name), "stroke": SERIES_COLORS[i % len(SERIES_COLORS)]}
                                  for i, name in enumerate(labels)))


def decimate(k: int) -> np.ndarray:
    """Indices (at most MAX_POINTS, first and last kept) of k samples to plot: a plot never ships a whole run."""
    return np.unique(np.linspace(0, k - 1, min(k, MAX_POINTS)).astype(int)) if k else np.zeros(0, int)


def si_prefix(values: np.ndarray) -> tuple[float, str]:
    """(factor, prefix) that brings the largest finite magnitude of ``values`` into [1, 1000): multiply the
    data by factor and write the prefix before the unit (2.4e-4 m -> (1e6, "µ"): 240 µm). (1, "") for
    data that is all zero (below :data:`ROUND_OFF`, e.g. the y of a planar design) or not finite; prefixes
    from pico to giga."""
    v = np.abs(np.asarray(values, dtype=float))
    v = v[np.isfinite(v) & (v > ROUND_OFF)]
    if not v.size:
        return 1.0, ""
    e = int(3 * math.floor(math.log10(float(v.max())) / 3))
    e = min(max(e, min(SI_PREFIXES)), max(SI_PREFIXES))
    return 10.0 ** -e, SI_PREFIXES[e]


def decade_ticks(values: np.ndarray) -> tuple[tuple[float, float], list[float], list[str]]:
    """A log axis over the positive finite ``values``: its range (whole decades around them), the tick
    positions (powers of ten, every one or every few so that at most :data:`MAX_DECADE_TICKS` show) and
    their labels ("1e-9"); (1e-12, 1) with the decades between when there is no positive value."""
    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v) & (v > 0)]
    lo, hi = (math.floor(math.log10(float(v.min()))), math.ceil(math.log10(float(v.max())))) if v.size else (-12, 0)
    hi = max(hi, lo + 1)
    step = max(1, math.ceil((hi - lo + 1) / MAX_DECADE_TICKS))
    exps = list(range(hi, lo - 1, -step))[::-1]
    return (10.0 ** lo, 10.0 ** hi), [10.0 ** e for e in exps], [f"1e{e}" for e in exps]


def string_labels(structure) -> list[str]:
    """The tension plot's choices: s1 .. s_alpha (1-based), or a placeholder for a design without strings."""
    return [f"s{j + 1}" for j in range(structure.alpha)] or ["(no string)"]


def plot_csv(labels: tuple[str, ...], data: tuple[np.ndarray, ...]) -> str:
    """A plot's data as CSV text: one header row of the series' labels (units included, "t (s)" first),
    then one row per sample, each number written exactly (the shortest text that reads back as the same
    float; "nan" where a series has no value)."""
    rows = [",".join('"' + lab.replace('"', '""') + '"' for lab in labels)]
    cols = [np.asarray(c, dtype=float) for c in data]
    rows += [",".join(repr(float(c[i])) for c in cols) for i in range(len(cols[0]) if cols else 0)]
    return "\n".join(rows) + "\n"


def node_labels(structure) -> list[str]:
    """The plot's node choices, one per node in index order: the design's labels (n1 .. nn unless a file
    names them), or n1 .. nn when its labels are not distinct."""
    labels = [str(x) for x in structure.labels]
    return labels if len(set(labels)) == len(labels) else [f"n{i + 1}" for i in range(structure.n)]


def default_node(session) -> int:
    """The node a design's plot starts on: the last node of its first position objective (the far end of
    a deploying chain), else its last free node, else node 0."""
    try:
        spec = session.control_spec()
    except Exception:  # noqa: BLE001 - objectives the parser refuses: fall back to the design
        spec = None
    for o in getattr(spec, "objectives", ()) or ():
        if o.kind == "position" and len(o.nodes):
            return int(o.nodes[-1])
    free = [i for i in range(session.structure.n) if i not in session.structure.pinned]
    return free[-1] if free else 0


@dataclasses.dataclass
class Plots:
    """The panel's handles and what they show: ``node``'s choices belong to ``structure``; ``seen`` is the
    (run, samples, node, axis) last drawn, so an unchanged run is not re-sent."""

    node: Any
    axis: Any
    coord: Any
    gamma: Any
    err: Any
    res: Any
    string: Any = None  # dropdown s1 ..
    tension: Any = None
    energy: Any = None
    structure: Any = None
    seen: tuple = ()
    sent: dict[int, Any] = dataclasses.field(default_factory=dict)  # id(handle) -> the axes it was sent
    lock: threading.RLock = dataclasses.field(default_factory=threading.RLock)
    x_range: tuple[float, float] = (0.0, 1.0)  # s: the run's whole duration (uPlot would keep an old range)
    run: int = 0  # id of the run the x range belongs to
    #: plot title -> (series labels with units, data) as last sent: what its CSV download holds
    shown: dict[str, tuple[tuple[str, ...], tuple[np.ndarray, ...]]] = dataclasses.field(default_factory=dict)

    @property
    def handles(self) -> tuple:
        return self.coord, self.gamma, self.err, self.res, self.tension, self.energy

    @property
    def linear(self) -> tuple:
        """The plots with a linear time axis (all but the residual's log plot)."""
        return self.coord, self.gamma, self.err, self.tension, self.energy

    def clear(self) -> None:
        """Empty every plot (a new design: the old run's curves and units are gone)."""
        self.sent.clear()
        self.shown.clear()
        self.seen = ()
        self.run = 0
        for h, labels, unit in zip(self.handles, _BLANK_SERIES, ("m", "N/m", "m", "m/s^2", "N", "J")):
            h.series = labels
            h.axes = (X_AXIS, {"label": unit})
            h.data = (np.zeros(1),) * len(labels)


#: each plot's series as it is built (and emptied on a design change): names without a run's prefixes
_BLANK_SERIES = (
    ({"label": "t (s)"}, {"label": "node (m)", "stroke": "#1f77b4"},
     {"label": "reference (m)", "stroke": "#e6781e", "dash": [6, 4]}),
    ({"label": "t (s)"}, {"label": "max (N/m)", "stroke": "#2ca02c"}, {"label": "mean (N/m)", "stroke": "#17becf"},
     {"label": "min (N/m)", "stroke": "#7f7f7f"}),
    ({"label": "t (s)"}, {"label": "|error| (m)", "stroke": "#d62728"}),
    ({"label": "t (s)"}, {"label": "residual (m/s^2)", "stroke": "#9467bd"}),
    ({"label": "t (s)"}, {"label": "tension (N)", "stroke": "#8c564b"}),
    ({"label": "t (s)"}, {"label": "kinetic (J)", "stroke": "#e377c2"}, {"label": "potential (J)", "stroke": "#bcbd22"},
     {"label": "total (J)", "stroke": "#1f1f1f"}),
)
#: the plots' titles, in the order of :attr:`Plots.handles` (the CSV download's choices)
TITLES = ("node coordinate", "force densities over the strings", "tracking error", "residual (log)",
          "string tension", "energy")


def _make_plots(gui) -> dict[str, Any]:
    x_scale = {"x": {"time": False}}
    kw = dict(aspect=1.8)
    c, g, e, r, te, en = _BLANK_SERIES
    return dict(
        coord=gui.add_uplot(data=(np.zeros(1),) * 3, series=c, scales=x_scale, axes=(X_AXIS, {"label": "m"}),
                            title=TITLES[0], **kw),
        gamma=gui.add_uplot(data=(np.zeros(1),) * 4, series=g, scales=x_scale, axes=(X_AXIS, {"label": "N/m"}),
                            title=TITLES[1], **kw),
        err=gui.add_uplot(data=(np.zeros(1),) * 2, series=e, scales=x_scale, axes=(X_AXIS, {"label": "m"}),
                          title=TITLES[2], **kw),
        res=gui.add_uplot(data=(np.zeros(1),) * 2, series=r, scales={"x": {"time": False}, "y": {"distr": 3}},
                          title=TITLES[3], **kw),
    )


def _make_run_plots(gui) -> dict[str, Any]:
    """The string tension and energy plots (every run has them, closed loop or free response)."""
    x_scale = {"x": {"time": False}}
    te, en = _BLANK_SERIES[4:]
    return dict(
        tension=gui.add_uplot(data=(np.zeros(1),) * 2, series=te, scales=x_scale, axes=(X_AXIS, {"label": "N"}),
                              title=TITLES[4], aspect=1.8),
        energy=gui.add_uplot(data=(np.zeros(1),) * 4, series=en, scales=x_scale, axes=(X_AXIS, {"label": "J"}),
                             title=TITLES[5], aspect=1.8),
    )


def build(ctx: Context) -> None:
    gui, session = ctx.gui, ctx.session
    with gui.add_folder("Plots", expand_by_default=False):
        labels = node_labels(session.structure)
        node = gui.add_dropdown("node", labels, initial_value=labels[default_node(session)])
        axis = gui.add_dropdown("axis", ["x", "y", "z"], initial_value="x")
        plots = _make_plots(gui)
        names = string_labels(session.structure)
        string = gui.add_dropdown("string", names, initial_value=names[0])
        p = Plots(node, axis, string=string, structure=session.structure, **plots, **_make_run_plots(gui))
        _csv_download(gui, p, session)

    def follow_design() -> None:  # a design listener: the choices are the new design's nodes, from its default
        with p.lock:
            if p.structure is session.structure:
                return
            p.structure = session.structure
            labels = node_labels(session.structure)
            p.node.options = labels
            p.node.value = labels[default_node(session)]
            names = string_labels(session.structure)
            p.string.options = names
            p.string.value = names[0]
            p.clear()

    session.design_listeners.append(follow_design)
    ctx.refreshers.append(lambda: _refresh(p, session))


def _csv_download(gui, p: Plots, session) -> None:
    """A choice of plot and a button that downloads its data as CSV (:func:`plot_csv`)."""
    which = gui.add_dropdown("CSV of", list(TITLES), initial_value=TITLES[0])
    button = gui.add_button("Download plot CSV")

    @button.on_click
    def _(event) -> None:
        with p.lock:
            shown = p.shown.get(str(which.value))
        if shown is None:
            session.notify("plot CSV", f"the {which.value} plot shows no run yet: press Run first", True)
            return
        name = str(which.value).split(" (")[0].replace(" ", "_")
        event.client.send_file_download(f"{name}.csv", plot_csv(*shown).encode(), save_immediately=True)


def _record(p: Plots, handle, data: tuple) -> None:
    """Send ``data`` to ``handle`` and keep it (with the series' labels) for the plot's CSV download."""
    data = tuple(np.asarray(y, dtype=np.float64) for y in data)
    handle.data = data
    with p.lock:
        p.shown[TITLES[[id(h) for h in p.handles].index(id(handle))]] = (
            tuple(str(s.get("label", "")) for s in handle.series), data)


def _scaled(p: Plots, handle, data: tuple, unit: str, labels: tuple[str, ...]) -> None:
    """Send ``data`` (x, y1, ...) to ``handle`` with the y series scaled by one SI prefix and ``unit`` in
    the axis and series labels (``labels`` are the series names without the unit)."""
    factor, prefix = si_prefix(np.concatenate([np.ravel(y) for y in data[1:]]))
    u = f"{prefix}{unit}"
    series = ({"label": "t (s)"},) + tuple(dict(s, label=f"{name} ({u})")
                                           for s, name in zip(handle.series[1:], labels))
    if p.sent.get(id(handle)) != series:
        p.sent[id(handle)] = series
        handle.series = series
        handle.axes = (X_AXIS, {"label": u})
    _record(p, handle, (data[0],) + tuple(np.asarray(y, dtype=float) * factor for y in data[1:]))


def _log_ticks(p: Plots, handle, t: np.ndarray, y: np.ndarray) -> None:
    """Send (t, y) to the log plot ``handle`` with decade ticks labelled "1e-9" (:func:`decade_ticks`)."""
    rng, splits, labels = decade_ticks(y)
    axes = (X_AXIS, {"label": "m/s^2", "splits": splits, "values": labels})
    if p.sent.get(id(handle)) != (axes, p.x_range):
        p.sent[id(handle)] = (axes, p.x_range)
        handle.scales = {"x": {"time": False, "range": list(p.x_range)}, "y": {"distr": 3, "range": list(rng)}}
        handle.axes = axes
    _record(p, handle, (t, y))


def _refresh(p: Plots, session) -> None:
    live = session.live
    if live is None or not live.t:
        return
    with p.lock:
        s = session.structure
        if live.dyn.structure is not s or p.structure is not s:
            return
        labels = node_labels(s)
        j = labels.index(p.node.value) if p.node.value in labels else default_node(session)
        names = string_labels(s)
        js = names.index(p.string.value) if p.string.value in names and s.alpha else 0
        key = (id(live), len(live.t), j, p.axis.value, js)
        if key == p.seen:
            return
        p.seen = key
        if p.run != id(live):  # a new run: every plot's time axis spans its whole duration
            p.run = id(live)
            p.x_range = (0.0, max(float(session.horizon) * live.dt, live.dt))
            for h in p.linear:
                h.scales = {"x": {"time": False, "range": list(p.x_range)}}
    idx = decimate(key[1])
    t = np.array(live.t)[idx]
    d = "xyz".index(p.axis.value)
    y = np.array([live.N_samples[i][d, j] for i in idx])
    ref = np.array([live.reference[i][d, j] for i in idx]) if live.reference else np.full(len(idx), np.nan)
    _scaled(p, p.coord, (t, y, np.where(np.isfinite(ref), ref, np.nan)), "m", (labels[j], "reference"))
    G = np.array([live.gamma[i] for i in idx]).reshape(len(idx), -1)
    if G.shape[1]:
        _scaled(p, p.gamma, (t, G.max(axis=1), G.mean(axis=1), G.min(axis=1)), "N/m", ("max", "mean", "min"))
    _run_plots(p, live, idx, t, G, js)
    if live.reference:
        e = np.array([tracking_error(live.N_samples[i], live.reference[i]) for i in idx])
        _scaled(p, p.err, (t, e), "m", ("|error|",))
        _log_ticks(p, p.res, t, np.maximum(np.array(live.residual)[idx], 1e-18))


def _run_plots(p: Plots, live, idx: np.ndarray, t: np.ndarray, G: np.ndarray, js: int) -> None:
    """The chosen string's tension (N, the string law at each sample's gamma: ``strings.tensions``) and the
    energy: kinetic 1/2 tr(N' M N'^T), potential (strings and the scenario's loads) and their sum, J
    (``Dynamics.energy``, the one the trajectory's ``energy`` column comes from)."""
    s = live.dyn.structure
    N = np.array([live.N_samples[i] for i in idx]).reshape(len(idx), 3, s.n)
    Nd = np.array([live.Nd_samples[i] for i in idx]).reshape(len(idx), 3, s.n)
    if s.alpha:
        _scaled(p, p.tension, (t, strings.tensions(s, N, G)[:, js]), "N", (f"s{js + 1}",))
    kinetic, potential = live.dyn.energy(N, Nd)
    _scaled(p, p.energy, (t, kinetic, potential, kinetic + potential), "J", ("kinetic", "potential", "total"))
