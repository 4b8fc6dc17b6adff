"""A fixed workload timed before and after every section: how fast the host is right now.

Why: on a shared virtual machine the same pure-Python loop was measured twice as slow at
one moment as a few minutes later, with nothing of ours running. Numbers from two runs are
only comparable when the host ran at the same speed; the probe says whether it did, and a
section whose ``before``/``after`` differ much ran on a host that changed under it.
Three parts, best of ``repeats`` each (the least disturbed): interpreted Python (what the
loops and codecs spend), small numpy calls (the controllers' set-up), and a C loop
(SHA-256 of 64 KiB: compiled code, like the FMU and the generated solvers).
"""

from __future__ import annotations

import hashlib
import time

import numpy as np

_BLOB = bytes(range(256)) * 256  # 64 KiB
_ARRAY = np.linspace(0.0, 1.0, 64)


def _python() -> None:
    total = 0
    for i in range(2000):
        total += i * i
    sum(range(2000))


def _numpy() -> None:
    a = _ARRAY
    for _ in range(20):
        np.clip(a, 0.1, 0.9)
        np.concatenate((a, a))


def _c() -> None:
    hashlib.sha256(_BLOB).digest()


def _best_us(fn, repeats: int) -> float:
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return 1e6 * best


def probe(repeats: int = 30) -> dict[str, float]:
    """Microseconds per unit of each workload (lower is faster); about 20 ms in all."""
    return {"python_us": _best_us(_python, repeats), "numpy_us": _best_us(_numpy, repeats),
            "c_us": _best_us(_c, repeats)}


def drift(before: dict[str, float], after: dict[str, float]) -> float:
    """The largest after/before ratio of the three (1.0: the host did not change)."""
    return max(after[k] / before[k] for k in before if before[k] > 0)
