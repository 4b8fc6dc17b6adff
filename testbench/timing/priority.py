"""`[realtime] priority`: the plant loop and its controller under SCHED_FIFO while it runs.

Why: on a machine that also runs other work, the normal scheduler wakes the loop and the
controller several milliseconds late (measured here: wake-up error p99 4.7 ms on a loaded
2-core machine, 9 us with SCHED_FIFO). HIL rigs run their loop as a realtime thread for this
reason (PX4 and ROS 2 real-time setups use SCHED_FIFO); the kernel's RT throttling
(`sched_rt_runtime_us`) keeps a spinning loop from locking the machine. Off by default: it
needs CAP_SYS_NICE (root), and it takes CPU time from everything else on the machine.
"""

from __future__ import annotations

import ctypes
import functools
import os
from collections.abc import Callable
from dataclasses import dataclass, field

MAX_PRIORITY = 99
PR_SET_TIMERSLACK, PR_GET_TIMERSLACK = 29, 30  # linux/prctl.h


@dataclass
class Priority:
    """Raise on `enter`, back to the normal scheduler on `leave`; what failed is kept."""

    level: int
    pids: list[int] = field(default_factory=list)  # besides the calling thread
    failed: str = ""
    _raised: list[int] = field(default_factory=list)

    def enter(self) -> None:
        if self.level <= 0:
            return
        for pid in [0, *self.pids]:
            try:
                os.sched_setscheduler(pid, os.SCHED_FIFO, os.sched_param(self.level))
                self._raised.append(pid)
            except (OSError, AttributeError) as exc:  # no permission, gone, or not Linux
                self.failed = (f"SCHED_FIFO priority {self.level} refused for "
                               f"{'the plant loop' if pid == 0 else f'pid {pid}'}: {exc}")

    def leave(self) -> None:
        for pid in self._raised:
            try:
                os.sched_setscheduler(pid, os.SCHED_OTHER, os.sched_param(0))
            except OSError:
                pass  # the controller may have exited already
        self._raised.clear()


@functools.cache
def _prctl() -> Callable[..., int] | None:
    """libc's prctl from the process's own symbols (libc is loaded in every CPython), else by
    its soname: `ctypes.util.find_library` ran `ldconfig -p` in a subprocess on each run's
    start, in the worker while it sets up."""
    for name in (None, "libc.so.6"):
        try:
            prctl = ctypes.CDLL(name, use_errno=True).prctl
        except (OSError, AttributeError):
            continue
        prctl.restype = ctypes.c_int
        return prctl
    return None


def timer_slack(ns: int) -> int | None:
    """Set the calling thread's timer slack (how late the kernel may end its timed waits to
    batch wake-ups; 50 us by default, ignored under SCHED_FIFO); returns the previous value,
    None where there is no prctl (not Linux). Why: under the normal scheduler the slack is
    part of every wake-up error of the realtime loop."""
    prctl = _prctl()
    if prctl is None:
        return None
    before = prctl(PR_GET_TIMERSLACK, 0, 0, 0, 0)
    if before < 0 or prctl(PR_SET_TIMERSLACK, ctypes.c_ulong(max(1, ns)), 0, 0, 0) != 0:
        return None
    return int(before)
