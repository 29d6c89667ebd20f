"""Contact events of a run as the studio lists them: the pairs of members in contact (or within the
clearance margin) over spans of samples, found incrementally as a live run grows (one
:func:`structures.collisions.clearance` per new sample, ~20-40 µs on the arm), never all at once.

An event is one pair close in consecutive samples: from its first to its last sample, with the least
clearance over the span (negative: the deepest penetration). Members are numbered bars first, then
strings, 0-based (the pair's second member may be :data:`structures.collisions.GROUND`); what a person
reads names them b1.., s1.., ground. The log also keeps the least clearance of the samples measured
(:class:`RunLeast`: the figure ``tensegrity simulate`` prints as "clearance: least ..."). No GUI here: the
Clearance panel and the timeline read the log.
"""

from __future__ import annotations

import dataclasses
import threading
from typing import Any

import numpy as np

from structures.collisions import Clearance, ClearanceSettings, MemberPairs, clearance, member_label
from structures.export.contacts import depth_text
from structures.model import Structure, StructureError

__all__ = ["ContactEvent", "ContactLog", "MAX_EVENTS", "SAMPLES_PER_UPDATE", "MOST_PER_SAMPLE", "RunLeast",
           "event_text", "least_text", "nearest_close", "run_least_text"]

MAX_EVENTS = 2000  # events kept per run (a run with more counts the rest as dropped)
#: samples measured per update (~25 ms on the arm): a long run is caught up over a few refreshes
SAMPLES_PER_UPDATE = 500
#: close pairs followed per sample (the closest ones): a huge margin, which makes every pair close, costs the
#: log and the drawing no more than this many pairs a sample
MOST_PER_SAMPLE = 200


def nearest_close(c: Clearance, most: int = MOST_PER_SAMPLE) -> np.ndarray:
    """Indices into ``c.close_pairs`` of its ``most`` closest pairs (all of them when there are no more)."""
    k = len(c.close_clearance)
    if k <= most:
        return np.arange(k)
    return np.argpartition(c.close_clearance, most - 1)[:most]


@dataclasses.dataclass(frozen=True)
class ContactEvent:
    """One pair close over consecutive samples.

    Attributes:
        pair: (i, j) member indices, 0-based, bars first (j = GROUND for the ground).
        labels: the pair as a person reads it, e.g. ("b3", "s7").
        first, last: sample indices of the span (inclusive).  t0, t1: their times, s.
        least: the least clearance over the span, m (negative: penetration depth).  t_least: its time, s.
        t_contact: the time the capsules first overlap (clearance < 0; ``tensegrity simulate``'s "first
            contact"), s; None while they are only within the margin. An event opens at the margin, earlier.
    """

    pair: tuple[int, int]
    labels: tuple[str, str]
    first: int
    last: int
    t0: float
    t1: float
    least: float
    t_least: float
    t_contact: float | None = None

    def extended(self, k: int, t: float, value: float) -> "ContactEvent":
        """The event grown by sample ``k`` at ``t`` (s) with clearance ``value`` (m)."""
        deeper = value < self.least
        touch = t if self.t_contact is None and value < 0 else self.t_contact
        return dataclasses.replace(self, last=k, t1=t, least=value if deeper else self.least,
                                   t_least=t if deeper else self.t_least, t_contact=touch)


@dataclasses.dataclass(frozen=True)
class RunLeast:
    """The least clearance over the samples measured so far: ``value`` m (negative: penetration) of the
    pair ``labels`` (b1.., s1.., ground) at sample ``k``, time ``t`` s."""

    value: float
    labels: tuple[str, str]
    k: int
    t: float


def event_text(e: ContactEvent) -> str:
    """One event as the list shows it: "t = 1.20-1.31 s  b3-s7  deepest 2.1 mm" (penetration) or
    "... closest 3.0 mm" (within the margin, no contact), with ", contact from 1.24 s" when the capsules
    overlap later than the event opened (at the margin)."""
    span = f"{e.t0:.2f} s" if e.first == e.last else f"{e.t0:.2f}-{e.t1:.2f} s"
    depth = depth_text(e.least)
    touch = "" if e.t_contact is None or e.t_contact == e.t0 else f", contact from {e.t_contact:.2f} s"
    return f"t = {span}  {e.labels[0]}-{e.labels[1]}  {depth}{touch}"


def run_least_text(least: RunLeast | None, finished: bool) -> str:
    """The least clearance over the run ("least over the run 11.2 mm: b4-s3 at t = 3.05 s"; "so far" while
    it computes), as ``tensegrity simulate``'s clearance line; "" before any sample is measured."""
    if least is None:
        return ""
    when = "over the run" if finished else "so far"
    if not np.isfinite(least.value):
        return f"least {when}: no pair of members can touch"
    return f"least {when} {least.value * 1e3:.1f} mm: {least.labels[0]}-{least.labels[1]} at t = {least.t:.2f} s"


def least_text(c: Clearance | None) -> str:
    """The least clearance of a frame: "least 12.3 mm: b3-s7" (negative: overlapping), or why there is none."""
    if c is None:
        return "least clearance: not measured (drawing close pairs red is off)"
    if not np.isfinite(c.minimum):
        return "least clearance: no pair of members can touch"
    return f"least {c.minimum * 1e3:.1f} mm: {c.labels[0]}-{c.labels[1]}"


class ContactLog:
    """The contact events of one run under one set of clearance settings, grown by :meth:`update`.

    Thread-safe: one lock guards the log; :meth:`update` may be called from any thread (the refresher), and
    starts over when the run, the member pairs or the settings differ from the last call's.
    """

    def __init__(self) -> None:
        self.lock = threading.Lock()
        self._key: tuple[Any, ...] | None = None
        self.events: list[ContactEvent] = []
        self.dropped = 0  # close (pair, sample)s of events beyond MAX_EVENTS, not kept
        self.measured = 0  # samples measured so far
        self.least: RunLeast | None = None  # the least clearance of the samples measured
        self._open: dict[tuple[int, int], int] = {}  # pair -> index of its event still open

    def update(self, live: Any, structure: Structure, pairs: MemberPairs, settings: ClearanceSettings,
               most: int = SAMPLES_PER_UPDATE) -> list[ContactEvent]:
        """Measure up to ``most`` samples of ``live`` (a LiveRun of ``structure``) not measured yet and return
        the events so far (a copy). None for ``live``: the log empties."""
        with self.lock:
            key = (live, structure, pairs, settings.margin, settings.ground)
            old = self._key
            if old is None or any(a is not b for a, b in zip(key[:3], old[:3])) or key[3:] != old[3:]:
                self._key = key
                self.events, self._open, self.dropped, self.measured, self.least = [], {}, 0, 0, None
            if live is None or live.dyn.structure is not structure:
                return []
            n = min(len(live.t), self.measured + int(most))
            for k in range(self.measured, n):
                try:
                    c = clearance(structure, live.N_samples[k], pairs=pairs, threshold=settings.margin,
                                  ground=settings.ground)
                except StructureError:  # a frame that is not finite (a diverged run's last): no contacts
                    c = None
                self._add(k, float(live.t[k]), c, pairs.n_bars)
            self.measured = n
            return list(self.events)

    def _add(self, k: int, t: float, c: Clearance | None, n_bars: int) -> None:
        """Sample ``k`` at ``t`` (s): open events of pairs no longer close end; close pairs extend theirs or
        open one; the run's least clearance follows."""
        if c is not None and (self.least is None or c.minimum < self.least.value):
            self.least = RunLeast(float(c.minimum), c.labels, k, t)
        keep = np.zeros(0, int) if c is None else nearest_close(c)
        close = {} if c is None else {(int(p[0]), int(p[1])): float(v)
                                      for p, v in zip(c.close_pairs[keep], c.close_clearance[keep])}
        self._open = {p: i for p, i in self._open.items() if p in close}
        for p, v in close.items():
            i = self._open.get(p)
            if i is not None:
                self.events[i] = self.events[i].extended(k, t, v)
            elif len(self.events) < MAX_EVENTS:
                self._open[p] = len(self.events)
                labels = (member_label(p[0], n_bars), member_label(p[1], n_bars))
                self.events.append(ContactEvent(p, labels, k, k, t, t, v, t, t if v < 0 else None))
            else:
                self.dropped += 1
