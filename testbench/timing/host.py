"""The plant loop as a StepSplitter sees it: its link traffic by time, and its handlers.

Why a separate adapter: testbench/running/loop.py keeps its own concerns (lockstep,
realtime, the controller's health); what cutting a step at an arrival needs of it lives
here, so the two can change apart.
"""

from __future__ import annotations

import functools
import time
from typing import Any

from testbench.timing.waker import AnswerWindow


class LoopHost:
    """testbench.timing.split.SplitHost over a PlantLoop (`loop`: the running loop)."""

    def __init__(self, loop: Any) -> None:
        self.loop = loop
        self._hold = getattr(loop.rec, "hold", None)
        self._release = getattr(loop.rec, "release", None)
        self.answers = AnswerWindow()  # realtime: when answers come, learned from them

    def answer_window(self) -> tuple[float, float] | None:
        """Realtime: the [from, to] (wall) an outstanding sample's answer is expected in
        that ends soonest after now; None when none is outstanding, too few answers were
        measured, the controller is paused or killed, or a delayed copy waits for the
        link's forwarder thread (the poll would keep the GIL from it and delay the copy:
        found in review, 1.3 ms p90 late under a 3 ms delay with jitter)."""
        loop = self.loop
        pending = loop.stats.pending
        if (not pending or loop._paused or loop._killed
                or loop.link.next_due("to_controller") is not None):
            return None
        now = time.monotonic()
        best = None
        for sent in pending.values():  # an answer later than a period is an older one's
            window = self.answers.window(sent)
            if window is None:
                return None
            if window[1] > now and (best is None or window[1] < best[1]):
                best = window
        return best

    def next_arrival(self) -> float | None:
        return self.loop.link.next_due("to_plant")

    def next_to_controller(self) -> float | None:
        return self.loop.link.next_due("to_controller")

    def deliver_at(self, t: float) -> None:
        """Lockstep: deliver the samples due by t, waiting for each answer as at a step."""
        self.loop.link.sim_now = t
        self.loop._deliver_to_controller(t, wait=True)

    def take_at(self, t: float, now: float) -> bool:
        """Apply what is due by `now` (the link's clock) at plant time t; True if any. In
        realtime the records it makes are written after it (Recorder.hold): the command
        reaches the plant first."""
        loop = self.loop
        before = loop._applies
        if loop.s.clock == "lockstep":
            loop._take_delivered(t)
        elif self._hold is None or self._release is None:  # a stand-in recorder
            loop.port.deliver(now, functools.partial(loop._handle, t))
        else:
            sent = loop._last_applied_wall
            self._hold()
            try:
                loop.port.deliver(now, functools.partial(loop._handle, t))
                done = time.monotonic()
            finally:
                self._release()
            if loop._last_applied_wall != sent:  # a sample's command: how long it took
                self.answers.record(done - loop._last_applied_wall)
        return bool(loop._applies != before)

    def intake(self, timeout: float) -> bool:
        """Read the controller's frames (up to `timeout` s) into the to_plant delay line."""
        frames = self.loop.link.intake(timeout)
        if frames:
            self.loop.port.accept(frames, self.loop.link.clock())
        return bool(frames)
