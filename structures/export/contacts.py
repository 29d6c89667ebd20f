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

__all__ = ["Contacts", "run_contacts", "sample_windows", "with_contacts"]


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


def with_contacts(rgb: np.ndarray, close: np.ndarray) -> np.ndarray:
    """``rgb`` (k, 3) uint8 member colours with the members where ``close`` (k,) is True in
    :data:`~structures.export.colors.CONTACT` red (a copy)."""
    out = np.array(rgb, dtype=np.uint8, copy=True)
    out[np.asarray(close, dtype=bool)] = colors.CONTACT
    return out
