"""Statistics over the audit's arrays of times: percentiles, inter-arrival and jitter, RTF.

Why apart from the pass: these are pure functions of float arrays, used by every section of
the report and by the campaign plots, with nothing of the log format in them.
"""

from __future__ import annotations

from array import array
from typing import Any

import numpy as np


def pct(values: Any) -> dict[str, float | int | None]:
    """n, p50, p95, p99, max and mean of a float array (None when empty)."""
    a = np.asarray(values, dtype=float)
    if a.size == 0:
        return {"n": 0, "p50": None, "p95": None, "p99": None, "max": None, "mean": None,
                "std": None}
    p50, p95, p99 = np.percentile(a, (50, 95, 99))
    return {"n": int(a.size), "p50": float(p50), "p95": float(p95), "p99": float(p99),
            "max": float(a.max()), "mean": float(a.mean()), "std": float(a.std())}


class Times:
    """Log and publish times of one channel (ns); the only per-message state kept."""

    __slots__ = ("log", "pub")

    def __init__(self) -> None:
        self.log = array("q")
        self.pub = array("q")

    def add(self, log_ns: int, pub_ns: int) -> None:
        self.log.append(log_ns)
        self.pub.append(pub_ns)

    def extend(self, log_ns: np.ndarray, pub_ns: np.ndarray) -> None:
        """A batch's times at once (what ``add`` does for each, without a Python step)."""
        self.log.frombytes(log_ns.astype("<i8").tobytes())
        self.pub.frombytes(pub_ns.astype("<i8").tobytes())

    def stats(self) -> dict[str, Any]:
        lt = np.frombuffer(self.log, dtype=np.int64) / 1e9
        pt = np.frombuffer(self.pub, dtype=np.int64) / 1e9
        span = float(lt[-1] - lt[0]) if lt.size > 1 else 0.0
        return {"count": int(lt.size), "rate_hz": (lt.size - 1) / span if span > 0 else None,
                "sim": interarrival(lt), "wall": interarrival(pt)}


def interarrival(t: np.ndarray) -> dict[str, Any]:
    """Inter-arrival percentiles (ms) and jitter = |inter-arrival - median| (ms)."""
    d = np.diff(t) * 1e3
    nominal = float(np.median(d)) if d.size else None
    return {"nominal_ms": nominal, "interarrival_ms": pct(d),
            "jitter_ms": pct(np.abs(d - nominal) if nominal is not None else d)}


def jitter_series(tm: Times) -> tuple[np.ndarray, np.ndarray]:
    """(arrival log time s, |inter-arrival - median| ms) of one channel, for the plots."""
    t = np.frombuffer(tm.log, dtype=np.int64) / 1e9
    d = np.diff(t) * 1e3
    return t[1:], np.abs(d - np.median(d))


def rtf_series(t: np.ndarray, wall: np.ndarray, window: float) -> tuple[np.ndarray, np.ndarray]:
    """Real-time factor per window of ``window`` s of simulation time (complete windows)."""
    if t.size < 2 or window <= 0:
        return np.zeros(0), np.zeros(0)
    edges = np.arange(t[0], t[-1] + 1e-12, window)
    idx = np.searchsorted(t, edges - 1e-9)
    idx = idx[idx < t.size]
    if idx.size < 2:
        return np.zeros(0), np.zeros(0)
    dt, dw = np.diff(t[idx]), np.diff(wall[idx])
    ok = dw > 0
    mid = (t[idx[:-1]] + t[idx[1:]]) / 2
    return mid[ok], dt[ok] / dw[ok]


def finite(a: np.ndarray) -> np.ndarray:
    """The finite values of `a` (NaN marks a number the log did not have)."""
    return a[np.isfinite(a)]
