"""Waking on time: a timed wait to the deadline minus a margin, then a spin to the deadline.

Why: a timed wait (select on the link's socket, a sleep) returns late by the kernel's wake-up
latency, which depends on the scheduler and the machine's load (measured here: 5-30 us under
SCHED_FIFO, up to milliseconds under the normal scheduler on a loaded 2-core machine). A spin
is exact but burns the core: a fixed 0.3 ms spin before every 1 ms step was 30 % of a core.
So the margin is learned from the timed waits' own overshoot: the p99 of the last `WINDOW`
ones plus `GUARD_S`, within [MIN_MARGIN_S, MAX_MARGIN_S]. The upper bound is the fixed spin
this replaces, so the loop never spins longer than it did; under a scheduler that wakes it
later than that, spinning longer would buy little (the spin itself gets preempted).
"""

from __future__ import annotations

import time
from collections.abc import Callable

WINDOW = 256  # overshoots kept
EVERY = 32  # the margin is recomputed after this many timed waits
MIN_MARGIN_S = 30e-6
MAX_MARGIN_S = 300e-6  # the fixed spin before: never more CPU than that
GUARD_S = 20e-6  # above the p99 overshoot
P = 0.99


class _Recent:
    """The last WINDOW values, and their quantiles (a ring once full)."""

    def __init__(self) -> None:
        self.values: list[float] = []
        self._next = 0

    def add(self, value: float) -> None:
        values = self.values
        if len(values) < WINDOW:
            values.append(value)
        else:
            values[self._next] = value
            self._next = (self._next + 1) % WINDOW

    def quantiles(self, *qs: float) -> list[float]:
        ranked = sorted(self.values)
        return [ranked[min(len(ranked) - 1, int(q * len(ranked)))] for q in qs]


class Waker:
    """The margin a timed wait stops short of its deadline by, from measured overshoots."""

    def __init__(self, margin: float = MAX_MARGIN_S) -> None:
        self.margin = margin  # until measured: the old fixed spin
        self._late = _Recent()
        self._count = 0
        self.timed_waits = 0
        self.spun_s = 0.0  # wall time spent spinning (the CPU the margin costs)

    def record(self, overshoot: float) -> None:
        """A timed wait that ran to its timeout returned `overshoot` s after it."""
        self._late.add(overshoot)
        self._count += 1
        self.timed_waits += 1
        if self._count >= EVERY:
            self._count = 0
            (p,) = self._late.quantiles(P)
            self.margin = min(MAX_MARGIN_S, max(MIN_MARGIN_S, p + GUARD_S))

    def wait(self, timed: Callable[[float], bool], until: float) -> bool:
        """`timed(timeout)` (True: something woke it, e.g. a frame) up to `until` - margin;
        the overshoot of a wait that timed out is recorded. False when no time was left."""
        target = until - self.margin
        timeout = target - time.monotonic()
        if timeout <= 0:
            return False
        woke = timed(timeout)
        if not woke:
            self.record(time.monotonic() - target)
        return woke

    def sleep_until(self, deadline: float) -> None:
        """Sleep to the deadline minus the margin, then spin: returns at or after it."""
        self.wait(_sleep, deadline)
        spin0 = time.monotonic()
        now = spin0
        while now < deadline:
            now = time.monotonic()
        self.spun_s += now - spin0


def _sleep(timeout: float) -> bool:
    time.sleep(timeout)
    return False


POLL_MIN_ANSWERS = 8  # answers measured before the window is used (until then: no polling)
POLL_LEAD_S = 0.0003  # the window opens this much before the earliest answers came
POLL_GUARD_S = 0.0005  # and closes this much after the p99
POLL_MAX_S = 0.003  # never wider: at most this much CPU per sample


class AnswerWindow:
    """When a sample's answer is expected, from the measured sample -> applied times; the
    realtime wait polls the link (no blocking wait) inside that window.

    Why: a loop blocked in a timed wait leaves its core idle, and waking an idle core (in a
    VM, the hypervisor's too) and its cold caches cost the answer 0.2-0.4 ms here, on
    a quiet machine more than on a loaded one (measured: the plant's read -> delivered 0.41
    ms p50 quiet, 0.25 ms at load 5). Polling only inside the window ([p05 - lead, p99 +
    guard], at most POLL_MAX_S wide) bounds that CPU to POLL_MAX_S per outstanding answer
    (0.5 ms measured). testbench.timing.host.LoopHost does not poll while a delayed copy
    waits for the link's forwarder thread, which the poll would keep from the GIL.
    """

    def __init__(self) -> None:
        self._seen = _Recent()
        self._count = 0
        self.opens = self.closes = 0.0  # offsets from the sample's send; closes 0: no window

    def record(self, latency: float) -> None:
        """A command for a sample sent `latency` s before it was applied."""
        self._seen.add(latency)
        self._count += 1
        if len(self._seen.values) >= POLL_MIN_ANSWERS and (self._count >= EVERY
                                                           or not self.closes):
            self._count = 0
            lo, hi = self._seen.quantiles(0.05, P)
            self.opens = max(0.0, lo - POLL_LEAD_S)
            self.closes = min(hi + POLL_GUARD_S, self.opens + POLL_MAX_S)

    def window(self, sent: float) -> tuple[float, float] | None:
        """[from, to] (wall) in which the answer to a sample sent at `sent` is expected."""
        if not self.closes:
            return None
        return sent + self.opens, sent + self.closes
