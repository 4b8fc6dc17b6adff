"""The plant loop against the wall clock: an absolute schedule of steps, the link's
forwarder, the optional SCHED_FIFO priority, and (cutting steps) each command applied at
its arrival while the loop waits for the next step.

Why here and not in testbench/running/loop.py: the realtime schedule is this package's
concern (when things take effect); the loop keeps what both clocks share (samples,
commands, the controller's health) and calls `run_realtime(self)`.
"""

from __future__ import annotations

import time
from typing import Any

from testbench.timing.host import LoopHost
from testbench.timing.priority import Priority, timer_slack
from testbench.timing.split import wait_until
from testbench.timing.waker import Waker

TIMER_SLACK_NS = 1  # the loop thread's timed waits: no coalescing slack (default 50 us)
FLUSH_STEPS = 50  # the log's chunks: at most this many steps (0.05 s at 1 kHz), so one
FLUSH_SLACK_S = 0.0004  # compresses between two steps, when this much time is left


def run_realtime(loop: Any) -> None:
    """Run a PlantLoop (`loop`) in realtime; the priority is dropped again however it ends."""
    s = loop.s
    tick = s.step / s.realtime_factor
    start = time.monotonic() + 0.01
    loop.link.clock = lambda: (time.monotonic() - start) * s.realtime_factor
    ctl = loop.p.controller
    prio = Priority(s.priority, [ctl.pid] if ctl is not None else [])
    prio.enter()  # before the forwarder starts: its thread inherits the policy
    if prio.failed:
        loop.rec.event(0.0, "realtime_priority", prio.failed)
    slack = timer_slack(TIMER_SLACK_NS)  # this thread, and the forwarder started after it
    writer = getattr(loop.rec, "w", None)  # a stand-in recorder may have none
    if not hasattr(writer, "caller_flushes"):
        writer = None
    if writer is not None:  # the writer's own period unless steps are short (1 kHz)
        writer.caller_flushes(min(writer.flush_period_s, FLUSH_STEPS * tick))
    try:
        loop.link.start_forwarder(s.realtime_factor)
        _steps(loop, start, tick, Waker(), writer)
    finally:
        if writer is not None:
            writer.caller_flushes(None)
        if slack is not None:
            timer_slack(slack)
        prio.leave()


def _steps(loop: Any, start: float, tick: float, waker: Waker, writer: Any) -> None:
    host = LoopHost(loop)
    for k in range(loop.n_steps):
        deadline = start + k * tick
        t = loop.t(k)
        begin = _wake(loop, k, deadline, start, waker, host)
        loop.link.check()
        loop._controller_faults(t)
        loop._parameters(t)
        host.intake(0.0)  # what came since the wait ended: applied at the boundary, its
        host.take_at(t, loop.link.clock())  # records written after it (Recorder.hold)
        if k % loop.every == 0:
            loop._check_missed(t)
            loop._check_stall(t, begin)
            loop._sample(t, begin)
        if loop._split is None:
            loop._step(k, t)
        else:
            loop._begin_step(t)
            loop._split.start(t)
        end = time.monotonic()
        overrun = end > deadline + tick
        loop.stats.overruns += overrun
        loop.rec.step(k, t, (end - begin) * 1e3, overrun, (begin - deadline) * 1e3)
        if k % loop.every == 0 and not loop._killed:
            loop._answering()
        if writer is not None and _flush_now(writer, deadline + tick - time.monotonic()):
            writer.flush()  # between steps, not inside one (RunLogWriter.caller_flushes)
    if loop._split is not None and loop.n_steps:
        _wake(loop, loop.n_steps, start + loop.n_steps * tick, start, waker, host)


def _flush_now(writer: Any, left_s: float) -> bool:
    """Flush between these two steps: due and time left, or halfway to the writer's backstop
    whatever is left (steps that overrun constantly leave no slack; better a late step here
    than the backstop compressing inside one)."""
    return bool((writer.flush_due() and left_s > FLUSH_SLACK_S) or writer.flush_overdue())


def _wake(loop: Any, k: int, deadline: float, start: float, waker: Waker,
          host: LoopHost) -> float:
    """Wait for step k's wall time; returns the wake-up. Cutting steps, the wait reads the
    link and applies each command as it arrives, then ends step k - 1 on its boundary."""
    split = loop._split
    if split is None or k == 0:
        wait_until(deadline, waker)
        return time.monotonic()
    factor = loop.s.realtime_factor
    t = loop.t(k)
    split.realtime_wait(host, deadline, t, loop.link.clock,
                        lambda x: start + x / factor, host.intake, waker)
    begin = time.monotonic()
    split.finish(t)
    loop._end_step(k - 1)
    return begin
