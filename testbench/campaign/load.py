"""The machine's load around a realtime case: was the timing measured on an overloaded machine?

Why: a realtime case's latency and deadline metrics measure the machine as much as the
system under test. The worker reads the 1-minute load average (`/proc/loadavg`) at the start
and the end of each realtime case; the case's row in summary.json keeps the larger one as
`load_1m` with `cpus`, and the report flags the case `overloaded` when it exceeds the CPU count
(more runnable tasks than cores: someone waited for a CPU). The 1-minute average lags, so a
case right after a heavy burst can be flagged for the burst: a hint to rerun, not a verdict.
"""

from __future__ import annotations

import os
from pathlib import Path

LOADAVG = Path("/proc/loadavg")


def load_1m(path: Path = LOADAVG) -> float | None:
    """The 1-minute load average; None where the system has no /proc/loadavg."""
    try:
        return float(path.read_text().split()[0])
    except (OSError, ValueError, IndexError):
        return None


def case_load(start: float | None, end: float | None) -> dict:
    """What a realtime case's row keeps: the readings, the larger one, the CPU count."""
    seen = [v for v in (start, end) if v is not None]
    return {"load_1m": max(seen) if seen else None, "load_1m_start": start,
            "load_1m_end": end, "cpus": os.cpu_count()}


def overloaded(case: dict) -> bool:
    """A realtime case whose load exceeded the CPU count (rows without the fields: no)."""
    load, cpus = case.get("load_1m"), case.get("cpus")
    return (case.get("clock") == "realtime" and isinstance(load, int | float)
            and isinstance(cpus, int) and cpus > 0 and load > cpus)
