"""Member contacts in the exports: which members are in a close pair (below the run's clearance margin, or
in contact: see :mod:`structures.collisions`) in which samples, the contact colour laid over the members'
own colours, and the list of contacts with their times.

Read from the run's clearance arrays (:meth:`structures.simulate.Trajectory.run_clearance`; a run folder from
before they were recorded is measured when exported). A frame of a video or replay shows the members close
in any sample since the previous frame (:func:`sample_windows`), so a contact shorter than a frame interval
is not skipped. Members are numbered bars first, then strings (0-based); the lists name them b1.., s1...
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from ..collisions import GROUND, member_label
from . import colors

__all__ = ["CAPTION_PAIRS", "Contacts", "caption", "depth_text", "run_contacts", "sample_windows", "with_contacts"]

CAPTION_PAIRS = 4  # close pairs a video frame names (the deepest)


def depth_text(clearance_m: float) -> str:
    """A pair's least clearance as every list of contacts words it: "deepest 25.0 mm" (the capsules
    overlap by that much) or "closest 3.0 mm" (within the margin, not touching)."""
    if clearance_m < 0:
        return f"deepest {-clearance_m * 1e3:.1f} mm"
    return f"closest {clearance_m * 1e3:.1f} mm"


@dataclasses.dataclass(frozen=True)
class Contacts:
    """A run's close pairs, sorted by sample.

    Attributes:
        frame: (h,) sample index of each record, increasing.  pair: (h, 2) its members (:data:`GROUND`: the
            ground).  clearance: (h,) m.  t: (T,) the samples' times, s.
        n_bars: how many members are bars.  members: the member count (bars and strings).
        threshold: the margin the pairs are below, m.
    """

    frame: np.ndarray
    pair: np.ndarray
    clearance: np.ndarray
    t: np.ndarray
    n_bars: int
    members: int
    threshold: float

    def mask(self, first: int, last: int) -> np.ndarray:
        """(members,) bool: the members in a close pair at any sample ``first`` .. ``last`` (inclusive)."""
        lo, hi = np.searchsorted(self.frame, [first, last + 1])
        out = np.zeros(self.members, dtype=bool)
        m = self.pair[lo:hi].reshape(-1)
        out[m[m != GROUND]] = True
        return out

    def pairs_in(self, first: int, last: int) -> list[tuple[str, float]]:
        """The pairs close at any sample ``first`` .. ``last`` (inclusive), deepest first: their labels
        ("b3-s7", "s2-ground") and least clearance over those samples, m (negative: overlap)."""
        lo, hi = np.searchsorted(self.frame, [first, last + 1])
        if lo == hi:
            return []
        keys, inverse = np.unique(self.pair[lo:hi], axis=0, return_inverse=True)
        least = np.full(len(keys), np.inf)
        np.minimum.at(least, np.reshape(inverse, -1), self.clearance[lo:hi])
        return [(f"{member_label(int(keys[k, 0]), self.n_bars)}-{member_label(int(keys[k, 1]), self.n_bars)}",
                 float(least[k])) for k in np.argsort(least, kind="stable")]

    def events(self) -> list[dict[str, Any]]:
        """Each close pair once (first close first): its labels ("b3-s7", "s2-ground"), the first and last
        time it is close, s, in how many samples, and its least clearance, m (negative: overlap)."""
        keys, first, inverse = np.unique(self.pair, axis=0, return_index=True, return_inverse=True)
        inverse = np.reshape(inverse, -1)
        out = []
        for k in np.argsort(first, kind="stable"):
            rows = inverse == k
            i, j = (int(x) for x in keys[k])
            out.append({"pair": f"{member_label(i, self.n_bars)}-{member_label(j, self.n_bars)}",
                        "first_t": float(self.t[self.frame[rows][0]]), "last_t": float(self.t[self.frame[rows][-1]]),
                        "samples": int(len(np.unique(self.frame[rows]))),
                        "least_clearance_m": float(self.clearance[rows].min())})
        return out


def run_contacts(traj: Any) -> Contacts:
    """The close pairs of ``traj`` (a :class:`~structures.simulate.Trajectory`), from its clearance arrays or
    measured now when it has none."""
    rc = traj.run_clearance()
    order = np.argsort(rc.close_frame, kind="stable")
    s = traj.structure
    return Contacts(frame=np.asarray(rc.close_frame)[order], pair=np.asarray(rc.close_pair).reshape(-1, 2)[order],
                    clearance=np.asarray(rc.close_clearance)[order], t=np.asarray(traj.t, dtype=float),
                    n_bars=s.beta, members=s.beta + s.alpha, threshold=rc.threshold)


def sample_windows(t: np.ndarray, frame_t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(first, last) (F,) the samples each frame at times ``frame_t`` (F,), s, stands for: from just after
    the previous frame's sample to its own (the nearest sample at or before it); the first frame its own."""
    t = np.asarray(t, dtype=float)
    last = np.clip(np.searchsorted(t, np.asarray(frame_t, dtype=float) + 1e-12 * max(1.0, abs(t[-1])),
                                   side="right") - 1, 0, len(t) - 1)
    first = np.concatenate([last[:1], np.minimum(last[:-1] + 1, last[1:])])
    return first, last


def caption(contacts: Contacts, first: int, last: int, most: int = CAPTION_PAIRS) -> list[str]:
    """The lines a video frame standing for samples ``first`` .. ``last`` names its close pairs with
    ("b4-s3  deepest 25.0 mm", deepest first), at most ``most`` and then "... and 2 more"; none when none."""
    pairs = contacts.pairs_in(first, last)
    lines = [f"{label}  {depth_text(value)}" for label, value in pairs[:most]]
    return lines + ([f"... and {len(pairs) - most} more"] if len(pairs) > most else [])


def with_contacts(rgb: np.ndarray, close: np.ndarray) -> np.ndarray:
    """``rgb`` (k, 3) uint8 member colours with the members where ``close`` (k,) is True in
    :data:`~structures.export.colors.CONTACT` red (a copy)."""
    out = np.array(rgb, dtype=np.uint8, copy=True)
    out[np.asarray(close, dtype=bool)] = colors.CONTACT
    return out
