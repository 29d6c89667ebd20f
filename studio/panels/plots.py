"""Plots panel (viser's uPlot, x axis in seconds): a chosen node coordinate against its reference, the
force densities, the tracking error and the controller residual on a log scale; updated live."""

from __future__ import annotations

import numpy as np

from . import Context

MAX_POINTS = 600


def _decimate(k: int) -> np.ndarray:
    return np.unique(np.linspace(0, k - 1, min(k, MAX_POINTS)).astype(int)) if k else np.zeros(0, int)


def build(ctx: Context) -> None:
    gui, session = ctx.gui, ctx.session
    x_scale = {"x": {"time": False}}
    with gui.add_folder("Plots", expand_by_default=False):
        node = gui.add_number("node (0-based)", 22 if session.structure.n > 22 else 0, min=0, step=1)
        axis = gui.add_dropdown("axis", ["x", "y", "z"], initial_value="x")
        empty = (np.zeros(1), np.zeros(1))
        coord = gui.add_uplot(data=(np.zeros(1), np.zeros(1), np.zeros(1)),
                              series=({"label": "t (s)"}, {"label": "node (m)", "stroke": "#1f77b4"},
                                      {"label": "reference (m)", "stroke": "#e6781e", "dash": [6, 4]}),
                              scales=x_scale, title="node coordinate", aspect=1.8)
        gamma = gui.add_uplot(data=(np.zeros(1),) * 4,
                              series=({"label": "t (s)"}, {"label": "max (N/m)", "stroke": "#2ca02c"},
                                      {"label": "mean (N/m)", "stroke": "#17becf"},
                                      {"label": "min (N/m)", "stroke": "#7f7f7f"}),
                              scales=x_scale, title="force densities over the strings", aspect=1.8)
        err = gui.add_uplot(data=empty, series=({"label": "t (s)"}, {"label": "|error| (m)", "stroke": "#d62728"}),
                            scales=x_scale, title="tracking error", aspect=1.8)
        res = gui.add_uplot(data=empty, series=({"label": "t (s)"}, {"label": "residual (m/s^2)",
                                                                    "stroke": "#9467bd"}),
                            scales={"x": {"time": False}, "y": {"distr": 3}}, title="residual (log)", aspect=1.8)
    seen = {"k": -1}

    def refresh() -> None:
        live = session.live
        if live is None or not live.t:
            return
        k = len(live.t)
        if k == seen["k"]:
            return
        seen["k"] = k
        idx = _decimate(k)
        t = np.array(live.t)[idx]
        j = int(min(max(node.value, 0), session.structure.n - 1))
        d = "xyz".index(axis.value)
        y = np.array([live.N_samples[i][d, j] for i in idx])
        ref = np.array([live.reference[i][d, j] for i in idx]) if live.reference else np.full(len(idx), np.nan)
        coord.data = (t, y, np.where(np.isfinite(ref), ref, np.nan))
        G = np.array([live.gamma[i] for i in idx]).reshape(len(idx), -1)
        if G.shape[1]:
            gamma.data = (t, G.max(axis=1), G.mean(axis=1), G.min(axis=1))
        if live.reference:
            e = []
            for i in idx:
                R = live.reference[i]
                m = np.isfinite(R)
                e.append(float(np.abs(live.N_samples[i][m] - R[m]).max()) if m.any() else 0.0)
            err.data = (t, np.array(e))
            res.data = (t, np.maximum(np.array(live.residual)[idx], 1e-18))

    ctx.refreshers.append(refresh)
