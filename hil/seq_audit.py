"""Sequence-counter bookkeeping a transport's audit detector shares with the others.

Why here and not in a transport: any link whose frames carry a wrapping counter (MAVLink's
8-bit ``seq``, a CAN message's ``Counter``) loses, duplicates and reorders frames the same
way, so the gap arithmetic lives once, with no message or codec in sight.
"""

from __future__ import annotations

from array import array
from dataclasses import dataclass, field

SEQ_WINDOW = 128  # a seq within this many of the newest is "recent" (duplicate or reordered)


class SeqStream:
    """A wrapping sequence counter of one sender, unwrapped; counts gaps, duplicates, reorders.

    A forward jump of d > 1 = d - 1 lost (after a silence long enough for d frames, a jump of
    >= ``window`` still counts as forward, not as old); a seq equal to one of the last
    ``window`` seen = duplicate; an older unseen seq = reordered (and no longer lost).
    """

    def __init__(self, modulus: int = 256, window: int = SEQ_WINDOW) -> None:
        self.mod = modulus
        self.window = window
        self.slots: list[int | None] = [None] * modulus  # unwrapped seq last seen per slot
        self.first: int | None = None
        self.newest = 0
        self.t_first = self.t_newest = 0.0
        self.valid = self.lost = self.duplicated = self.reordered = 0

    def see(self, seq: int, t: float, log: LinkEvents) -> None:
        """One intact frame with counter `seq`, received at `t`; detections go to `log`."""
        self.valid += 1
        if self.first is None:
            self.first = self.newest = seq
            self.slots[seq] = seq
            self.t_first = self.t_newest = t
            return
        d = (seq - self.newest) % self.mod
        if d == 0:
            self._dup(t, log)
            return
        if d < self.window or self._long_silence(d, t):
            self.lost += d - 1
            if d > 1:
                log.add("lost", t, d - 1)
            self.newest += d
            self.slots[seq] = self.newest
            self.t_newest = t
            return
        u = self.newest - (self.mod - d)
        if self.slots[seq] == u:
            self._dup(t, log)
            return
        self.reordered += 1
        log.add("reordered", t, 1)
        if u > self.first:  # it had been counted in a gap
            self.lost -= 1
            log.add("lost", t, -1)
        self.slots[seq] = u

    def _dup(self, t: float, log: LinkEvents) -> None:
        self.duplicated += 1
        log.add("duplicated", t, 1)

    def _long_silence(self, d: int, t: float) -> bool:
        """A jump of >= window after a silence long enough for d frames is forward, not old."""
        span = self.t_newest - self.t_first
        if span <= 0 or self.valid < 3:
            return False
        rate = (self.valid - 2) / span
        return (t - self.t_newest) * rate >= 0.5 * d

    def report(self) -> dict[str, int]:
        return {"valid": self.valid, "lost": self.lost, "duplicated": self.duplicated,
                "reordered": self.reordered}


@dataclass
class LinkEvents:
    """Times of detections (for the loss timeline): kind -> (t, count) arrays."""

    t: dict[str, array] = field(default_factory=dict)
    n: dict[str, array] = field(default_factory=dict)

    def add(self, kind: str, t: float, count: int) -> None:
        times = self.t.get(kind)  # (a call per detection: a lossy link has one per frame)
        if times is None:
            times = self.t[kind] = array("d")
            self.n[kind] = array("i")
        times.append(t)
        self.n[kind].append(count)
