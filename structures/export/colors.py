"""The colours every exporter (and the studio) uses, so that a figure, a video and a replay agree.

Strings are coloured by tension with a perceptual colormap (viridis-like, dark blue at zero tension to
yellow at ``vmax``) over a stated range; slack strings (zero tension) are a neutral grey, drawn thinner.
"""

from __future__ import annotations

import numpy as np

__all__ = ["BAR", "NODE", "PINNED", "SLACK", "REFERENCE", "BACKGROUND", "CONTACT", "tension_colors", "tension_range",
           "drawn_span", "colormap", "viser_rgb", "UTILISATION_BANDS", "utilisation_colors"]

BAR = np.array([70, 70, 78], dtype=np.uint8)  # bars: dark grey (the thesis draws them grey/black)
NODE = np.array([30, 30, 34], dtype=np.uint8)
PINNED = np.array([200, 40, 40], dtype=np.uint8)  # pinned nodes: red
SLACK = np.array([175, 175, 175], dtype=np.uint8)  # a slack string: neutral grey
REFERENCE = np.array([230, 120, 20], dtype=np.uint8)  # targets of position objectives: orange
BACKGROUND = np.array([250, 250, 250], dtype=np.uint8)
#: members in contact or within the clearance margin: pure red, as the studio draws them (studio.scene)
CONTACT = np.array([255, 0, 0], dtype=np.uint8)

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


def drawn_span(tension: np.ndarray | None) -> tuple[float, float] | None:
    """(smallest, largest) tension (N) of the taut strings among ``tension`` (alpha,): the span the strings
    are drawn over within the colour scale; None when no string is taut (or there are none)."""
    if tension is None:
        return None
    t = np.asarray(tension, dtype=float)
    taut = t[t > 0]
    return (float(taut.min()), float(taut.max())) if taut.size else None


def tension_colors(tension: np.ndarray, vmax: float) -> np.ndarray:
    """(alpha, 3) uint8: tension (alpha,) in N mapped over [0, vmax]; slack strings (tension 0) grey."""
    t = np.asarray(tension, dtype=float)
    out = colormap(t / vmax)
    out[~(t > 0)] = SLACK
    return out


#: members by utilisation (force / capacity): the upper end of each band and its colour (sRGB), read as a
#: legend; unloaded members (0) are SLACK grey. Bands, not a gradient: an engineer reads utilisation against
#: thresholds (half, 0.8, the capacity). None of them is near the amber of a selection, the orange of the
#: targets (REFERENCE) or the pure red/green/blue of the axis triad: light blue, violet, crimson, magenta.
UTILISATION_BANDS: tuple[tuple[float, tuple[int, int, int], str], ...] = (
    (0.5, (116, 169, 207), "up to 0.5"),
    (0.8, (117, 107, 177), "0.5-0.8"),
    (1.0, (180, 0, 40), "0.8-1"),
    (float("inf"), (255, 0, 255), "over 1: fails"),
)


def utilisation_colors(u: np.ndarray) -> np.ndarray:
    """(k, 3) uint8 colours of utilisations u (k,) (force / capacity, >= 0) by :data:`UTILISATION_BANDS`
    (band upper ends inclusive; inf, a load on no capacity, fails); 0 (unloaded) and NaN SLACK grey."""
    u = np.asarray(u, dtype=float)
    out = np.tile(SLACK, (u.size, 1))
    lower = 0.0
    for upper, rgb, _ in UTILISATION_BANDS:
        out[(u > lower) & (u <= upper)] = rgb
        lower = upper
    return out


def viser_rgb(c: np.ndarray) -> np.ndarray:
    """sRGB uint8 colours as viser's per-instance and per-vertex colour arrays want them.

    viser (1.1) hands ``batched_colors`` and line-segment ``colors`` to three.js as linear values (v/255 in
    the working colour space), and three.js then encodes the output to sRGB: sent as they are, the
    exporters' sRGB colours would show washed out (viridis purple (68, 1, 84) as (141, 13, 155)). Linearise
    them here, so that the studio shows the colours of :mod:`structures.export.colors` (as the figures and
    videos do), up to the ACES filmic tone mapping three.js applies to every material (react-three-fiber's
    default; viser 1.1 has no switch for it), which darkens and desaturates them a little."""
    u = np.asarray(c, dtype=float) / 255.0
    lin = np.where(u <= 0.04045, u / 12.92, ((u + 0.055) / 1.055) ** 2.4)
    return np.round(lin * 255.0).astype(np.uint8)
