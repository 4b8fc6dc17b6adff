"""A plant step cut where a command arrives, so the command acts from its arrival on.

Why: with commands applied only at step boundaries, a realtime answer waits up to one plant
step (5 ms) after it arrived; co-simulation FMUs accept any communication step and the
model-exchange integrator any interval, so the loop advances the plant to the arrival,
applies the command and finishes the step from there. The loop's time still comes from its
integer step index: every regular boundary stays k h, only the pieces between move.

In realtime the loop waits for the next boundary by reading the link (a timed wait, then
a spin: testbench.timing.waker; polling inside the window an answer is expected in)
instead of sleeping; in lockstep (`[timing] apply_commands =
"at_arrival"`) the pieces end where a delay line (the link's delay, a modelled compute
delay) says a copy is due.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Protocol

from hil.fmu.plant import FmuPlant
from testbench.timing.waker import Waker

MIN_PIECE_S = 1e-9  # an arrival closer than this to where the plant is: no cut


class SplitHost(Protocol):
    """What the loop lends the splitter: its link traffic in both directions, by time."""

    def next_arrival(self) -> float | None: ...  # the next copy due to the plant (its clock)

    def next_to_controller(self) -> float | None: ...  # the next sample copy due (lockstep)

    def take_at(self, t: float, now: float) -> bool: ...  # apply what is due by `now` at t

    def deliver_at(self, t: float) -> None: ...  # lockstep: deliver samples due by t


class StepSplitter:
    """Where the plant is inside the current regular step, and the cuts made so far."""

    def __init__(self, plant: FmuPlant, step: float,
                 actuators: Callable[[float, float], None]) -> None:
        """`actuators(t, dt)`: re-run the actuator faults at a cut (dt: the rest of the
        step), so a faulted plant gets the new command at the cut too."""
        self.plant = plant
        self.step = step
        self.t = 0.0  # the plant's time
        self.cuts = 0
        self._actuators = actuators

    def start(self, t: float) -> None:
        """A regular step begins at t = k h (the loop's own index)."""
        self.t = t

    def advance(self, t_to: float, t_next: float) -> float:
        """Advance the plant to `t_to`, kept inside [where it is, t_next]; returns the time
        the plant is at (the time a command applied now takes effect)."""
        t_to = min(max(t_to, self.t), t_next)
        if t_to - self.t > MIN_PIECE_S and t_next - t_to > MIN_PIECE_S:
            self.plant.do_step(self.t, t_to - self.t)
            self.t = t_to
            self.cuts += 1
        return self.t

    def _applied(self, t_next: float) -> None:
        """A command was applied at the cut: the actuator faults see it for the rest."""
        self._actuators(self.t, t_next - self.t)

    def finish(self, t_next: float) -> None:
        """The last piece, ending exactly on the regular boundary."""
        self.plant.do_step(self.t, t_next - self.t)
        self.t = t_next

    # --- lockstep: pieces end where a delay line has a copy due --------------------------

    def lockstep(self, host: SplitHost, t: float, t_next: float) -> None:
        """Run the step [t, t_next) in pieces: at each due copy (a sample reaching the
        controller, its answer reaching the plant) the plant stops there and the copy is
        delivered at that simulated time; then the last piece to t_next."""
        self.start(t)
        while True:
            due = [x for x in (host.next_arrival(), host.next_to_controller()) if x is not None]
            if not due or min(due) >= t_next - MIN_PIECE_S:
                break
            at = min(due)  # delivered at its due time; the plant cut there (if not too close)
            self.advance(at, t_next)
            host.deliver_at(at)
            if host.take_at(at, at):
                self._applied(t_next)
        self.finish(t_next)

    # --- realtime: wait for the boundary by reading the link --------------------------------

    def realtime_wait(self, host: SplitHost, deadline: float, t_next: float,
                      clock: Callable[[], float], to_wall: Callable[[float], float],
                      intake: Callable[[float], bool], waker: Waker | None = None) -> None:
        """Wait until `deadline` (wall), taking the controller's frames as they come: each
        command due before the boundary is applied at the simulated time it arrived.
        `intake(timeout)` reads frames (False: none), so a frame ends a timed wait at once;
        `to_wall` maps the link's clock to wall time, for a copy a delay line holds. The
        timed waits stop the waker's margin short of the boundary (or of a held copy's due
        time); the rest is a spin that polls the link. A host with `answer_window` (the
        wall-time window in which the outstanding sample's answer is expected) has the
        link polled inside it instead of waited on."""
        waker = waker or _WAKER
        expected = getattr(host, "answer_window", None)
        while True:
            now_w = time.monotonic()
            if now_w >= deadline:
                return
            until = deadline
            nxt = host.next_arrival()
            if nxt is not None:
                until = min(until, to_wall(nxt))
            window = expected() if expected is not None else None
            if window is not None and window[0] <= now_w < window[1]:
                intake(0.0)  # the answer is due about now: poll (AnswerWindow)
            else:
                if window is not None and now_w < window[0]:
                    until = min(until, window[0])
                if not waker.wait(intake, until):
                    intake(0.0)  # the spin: poll the link until the time comes
            nxt = host.next_arrival()
            if nxt is None:
                continue
            now = clock()
            if nxt <= now:
                at = self.advance(now, t_next)
                if host.take_at(at, now):
                    self._applied(t_next)


_WAKER = Waker()  # for callers that keep none of their own


def wait_until(deadline: float, waker: Waker | None = None) -> None:
    """A timed sleep, then a spin (testbench.timing.waker): an absolute schedule, so no
    drift accumulates."""
    (waker or _WAKER).sleep_until(deadline)
