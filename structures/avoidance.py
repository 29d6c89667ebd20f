"""Collision-avoiding shape control (thesis Sec. 5.2.2): members kept apart by a second-order barrier on
their clearance, added to the controller's per-step program (Eq. 3.28) beside the tension bounds.

For a pair of members (capsules, see ``structures.collisions``) let h = d - d_min, d their clearance. The
accelerations are affine in the force densities, N'' = a0 + sum_j gamma_j A_j (the exact map of
``structures.control``), so h'' is affine in gamma too, and the barrier condition

    h'' + 2 a h' + a^2 h >= 0                                   (a > 0: the rate, 1/s)

is one linear inequality G gamma >= g per pair. It makes h + h'/a... decay no faster than (1 + a t) e^(-a t):
a pair that starts with h >= 0 and h' + a h >= 0 never comes closer than d_min (continuous time).
Only pairs closer than d_min + margin get a row, so the program grows only near contact.

The derivatives are exact, closest points moving included. With w = P(s) - Q(t) the vector between the
members' points at parameters z = (s, t), D = |w|, n = w / D, f(z, tau) = |w|, and d = f(z*(tau), tau) at
the minimiser z*: where z* is interior in a coordinate it is stationary there, where it is clamped (an
end) it stays clamped, so over the free coordinates F (envelope theorem, implicit differentiation)

    d'  = f_tau = n . w'
    d'' = f_tautau - f_tauF^T (f_FF)^-1 f_Ftau,   f_tautau = n . w'' + (|w'|^2 - (n . w')^2) / D

with w' = P'(s) - Q'(t), w'' likewise (affine in gamma), f_ss = (|u|^2 - (n.u)^2)/D, f_tt = (|v|^2 -
(n.v)^2)/D, f_st = (-(u.v) + (n.u)(n.v))/D for u = dP/ds, v = dQ/dt, and f_stau = n.u' + (u.w' - (n.u)(n.w'))/D,
f_ttau = -n.v' - (v.w' - (n.v)(n.w'))/D. The correction term uses velocities only, so it is a constant of
the step. The ground (the plane z = z0) gives one row per member end within the margin, h'' = z''.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, Callable

import numpy as np

from .collisions import GROUND, ClearanceSettings, MemberPairs, _measure
from .model import StructureError

__all__ = ["Avoidance", "Barrier", "barrier", "AVOIDANCE_DEFAULTS"]

#: defaults of a scenario's control.avoidance section
AVOIDANCE_DEFAULTS = {"d_min": 0.01, "margin": 0.05, "rate": 20.0}
#: a free closest-point coordinate is one strictly inside (0, 1) by more than this
_INTERIOR = 1e-9
#: pairs whose centre lines come closer than this fraction of the structure's size have no direction to
#: push along (they cross): they are recorded, not constrained
_TOUCH_RTOL = 1e-12


def _positive(value: Any, field: str, allow_zero: bool = False) -> float:
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise StructureError(f"{field}: {value!r} is not a number") from None
    if not math.isfinite(x) or x < 0 or (x == 0 and not allow_zero):
        raise StructureError(f"{field}: {x!r} must be a finite number {'>= 0' if allow_zero else '> 0'}")
    return x


@dataclasses.dataclass(frozen=True)
class Avoidance:
    """What the controller keeps: a scenario's ``control.avoidance`` section.

    Attributes:
        d_min: the least clearance allowed between members (and to the ground), m.
        margin: pairs closer than d_min + margin get a barrier row, m.
        rate: the barrier's rate a, 1/s (h'' + 2 a h' + a^2 h >= 0: larger lets pairs approach faster).
        clearance: the members' capsules and the ground (the scenario's ``clearance`` section).
    """

    d_min: float = AVOIDANCE_DEFAULTS["d_min"]
    margin: float = AVOIDANCE_DEFAULTS["margin"]
    rate: float = AVOIDANCE_DEFAULTS["rate"]
    clearance: ClearanceSettings = ClearanceSettings()

    def __post_init__(self) -> None:
        object.__setattr__(self, "d_min", _positive(self.d_min, "control.avoidance.d_min", allow_zero=True))
        object.__setattr__(self, "margin", _positive(self.margin, "control.avoidance.margin"))
        object.__setattr__(self, "rate", _positive(self.rate, "control.avoidance.rate"))
        if not isinstance(self.clearance, ClearanceSettings):
            raise StructureError("control.avoidance.clearance: expected ClearanceSettings")

    def to_dict(self) -> dict[str, float]:
        """The section as a scenario writes it (the clearance settings are the scenario's own section)."""
        return {"d_min": self.d_min, "margin": self.margin, "rate": self.rate}
