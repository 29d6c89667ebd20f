"""The colours every exporter (and the studio) uses, so that a figure, a video and a replay agree.

Strings are coloured by tension with a perceptual colormap (viridis-like, dark blue at zero tension to
yellow at ``vmax``) over a stated range; slack strings (zero tension) are a neutral grey, drawn thinner.
"""

from __future__ import annotations

import numpy as np

__all__ = ["BAR", "NODE", "PINNED", "SLACK", "REFERENCE", "BACKGROUND", "tension_colors", "tension_range",
           "colormap"]

BAR = np.array([70, 70, 78], dtype=np.uint8)  # bars: dark grey (the thesis draws them grey/black)
NODE = np.array([30, 30, 34], dtype=np.uint8)
PINNED = np.array([200, 40, 40], dtype=np.uint8)  # pinned nodes: red
SLACK = np.array([175, 175, 175], dtype=np.uint8)  # a slack string: neutral grey
REFERENCE = np.array([230, 120, 20], dtype=np.uint8)  # targets of position objectives: orange
BACKGROUND = np.array([250, 250, 250], dtype=np.uint8)

# viridis sampled at 9 points (public-domain colormap by van der Walt and Smith), RGB 0-255
_VIRIDIS = np.array([[68, 1, 84], [71, 44, 122], [59, 81, 139], [44, 113, 142], [33, 144, 141],
                     [39, 173, 129], [92, 200, 99], [170, 220, 50], [253, 231, 37]], dtype=float)


def colormap(u: np.ndarray) -> np.ndarray:
    """(k, 3) uint8 colours of the values u in [0, 1] (clipped), piecewise-linear viridis."""
    u = np.clip(np.asarray(u, dtype=float), 0.0, 1.0) * (len(_VIRIDIS) - 1)
    i = np.minimum(np.floor(u).astype(int), len(_VIRIDIS) - 2)
    f = (u - i)[..., None]
    return np.round(_VIRIDIS[i] * (1 - f) + _VIRIDIS[i + 1] * f).astype(np.uint8)


def tension_range(tension: np.ndarray) -> float:
    """The upper end of the colour scale for a run's tensions (N): their largest value (1 N if none)."""
    t = np.asarray(tension, dtype=float)
    vmax = float(np.nanmax(t)) if t.size else 0.0
    return vmax if vmax > 0 else 1.0


def tension_colors(tension: np.ndarray, vmax: float) -> np.ndarray:
    """(alpha, 3) uint8: tension (alpha,) in N mapped over [0, vmax]; slack strings (tension 0) grey."""
    t = np.asarray(tension, dtype=float)
    out = colormap(t / vmax)
    out[~(t > 0)] = SLACK
    return out
