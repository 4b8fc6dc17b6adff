"""Per-sample deadline bookkeeping: each sample offered to the controller waits for its command.

Why apart from the pass: a sample's fate (answered in time, late, never, still pending at the
end of the log) is judged over the whole run, with memory bounded by a horizon, and only needs
sample times, whatever transport marked them (the link records' ``sample_t``).

A sample misses if its command was applied later than sample_t + controller_period (1 us
tolerance), or never (not applied within the log and the log goes on at least a period after
it). Samples still open at the end of the log are ``pending_at_end``, not misses.
"""

from __future__ import annotations

from typing import Any

import numpy as np

DEADLINE_TOL_S = 1e-6  # times travel as integer microseconds
FIRST_MISSES = 20


class PendingSamples:
    """Samples awaiting their command, bounded: old unanswered ones are settled as misses."""

    def __init__(self, period: float) -> None:
        self.period = period
        self.horizon = max(50 * period, 5.0)
        self.open: dict[int, tuple[float, float]] = {}  # usec -> (send_t, send_wall_s)
        self.watermark = -1
        self.count = self.late = self.never = 0
        self.first: list[dict[str, Any]] = []

    def sample(self, usec: int, send_t: float, send_wall: float) -> None:
        if usec <= self.watermark or usec in self.open:
            return
        self.open[usec] = (send_t, send_wall)
        self.count += 1
        while self.open:
            old = next(iter(self.open))
            if self.open[old][0] >= send_t - self.horizon:
                break
            self._never(old)

    def _never(self, usec: int) -> None:
        del self.open[usec]
        self.watermark = max(self.watermark, usec)
        self.never += 1
        self._note(usec * 1e-6, "never", None)

    def _note(self, sample_t: float, kind: str, latency_ms: float | None) -> None:
        if len(self.first) < FIRST_MISSES:
            self.first.append({"sample_t": sample_t, "kind": kind, "latency_ms": latency_ms})

    def applied(self, usec: int, t: float, sample_t: float) -> float | None:
        """A command applied at t; returns the matching sample's send wall time."""
        entry = self.open.pop(usec, None)
        if entry is None:
            return None
        if t - sample_t > self.period + DEADLINE_TOL_S:
            self.late += 1
            self._note(sample_t, "late", (t - sample_t) * 1e3)
        return entry[1]

    def finish(self, last_t: float) -> int:
        pending = 0
        for usec in list(self.open):
            if self.open[usec][0] + self.period < last_t - DEADLINE_TOL_S:
                self._never(usec)
            else:
                pending += 1
        return pending


class SampleDeadlines:
    """The deadline audit of a run: the controller period (from the scenario, else the run
    metadata, else the sample times themselves) and the samples judged against it."""

    def __init__(self, period: float | None) -> None:
        self.period = period
        self.pending: PendingSamples | None = PendingSamples(period) if period else None
        self.early: list[tuple[int, float, float]] = []  # before the period is known

    def use_period(self, period: float | None) -> None:
        """The period from the run metadata, when the scenario gave none."""
        self.period = period
        if period:
            self.pending = PendingSamples(period)

    def sample(self, usec: int, send_t: float, send_wall: float) -> None:
        """A sample offered to the controller (dropped ones included), µs sample time."""
        if self.pending is None:
            self.early.append((usec, send_t, send_wall))
            if len(self.early) >= 3:  # period from the sample times themselves
                u = sorted({s[0] for s in self.early})
                if len(u) >= 3:
                    self.period = float(np.median(np.diff(u))) * 1e-6
                    self.pending = PendingSamples(self.period)
                    for s in self.early:
                        self.pending.sample(*s)
            return
        self.pending.sample(usec, send_t, send_wall)

    def applied(self, usec: int, t: float, sample_t: float) -> float | None:
        """A command for sample `usec` applied at t; the sample's send wall time, if known."""
        if self.pending is None:
            return None
        return self.pending.applied(usec, t, sample_t)

    def finish(self, last_t: float) -> int:
        """Settle what the end of the log decides; returns the samples still pending."""
        return self.pending.finish(last_t) if self.pending is not None else 0

    def report(self, pending: int, loop_events: int) -> dict[str, Any]:
        """The report's ``deadline`` section (`loop_events`: the run's own miss events)."""
        s = self.pending
        if s is None:
            return {"period_s": self.period, "samples": 0, "misses": 0, "late": 0, "never": 0,
                    "pending_at_end": 0, "ratio": None, "first": [], "loop_events": loop_events}
        judged = s.count - pending
        misses = s.late + s.never
        return {"period_s": s.period, "samples": s.count, "misses": misses, "late": s.late,
                "never": s.never, "pending_at_end": pending,
                "ratio": misses / judged if judged > 0 else None,
                "first": sorted(s.first, key=lambda m: m["sample_t"]),
                "loop_events": loop_events}
