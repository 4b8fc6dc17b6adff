"""What a plant worker tells its supervisor while it runs, through shared memory.

Why shared memory and not a pipe: the supervisor needs these numbers exactly when the worker
can no longer send anything (it was killed, or segfaulted inside the FMU). A few machine
words in a shared page are written by the worker as it goes, one store per step for the
simulated time, and read by the supervisor after the worker is gone; no message, no lock,
no system call (the cost is measured in `benchmarks/bench_supervised.py`).
"""

from __future__ import annotations

import ctypes
from typing import Any

# how far the worker got; the supervisor's account of a death depends on it
STARTING, RUNNING, LOG_CLOSED, RESULT_WRITTEN = 0, 1, 2, 3
PHASES = {STARTING: "starting", RUNNING: "running", LOG_CLOSED: "log closed",
          RESULT_WRITTEN: "result written"}


class ProgressBlock(ctypes.Structure):
    """The shared page's layout (one writer: the worker; one reader: the supervisor)."""

    _fields_ = [("sim_s", ctypes.c_double), ("steps", ctypes.c_int64),
                ("controller_pid", ctypes.c_int64), ("phase", ctypes.c_int64),
                ("loop_t0", ctypes.c_double)]  # time.monotonic() the loop started at


def shared_block(ctx: Any) -> ProgressBlock:
    """A zeroed block in memory shared with processes started from `ctx` (a multiprocessing
    context: inherited on fork, passed by handle on spawn)."""
    block: ProgressBlock = ctx.RawValue(ProgressBlock)
    return block


def phase_name(block: ProgressBlock) -> str:
    return PHASES.get(int(block.phase), f"phase {block.phase}")
