"""The NMPC's reference rows for the coming samples, computed in one call.

Why: a sample's reference is `reference.at(t + offsets)` on Np + 1 times, about 30 us of
numpy call overhead on 9 numbers (the same call on 32 samples' times costs 1.5x, not 32x).
A lockstep sample's time is the plant's integer microseconds times 1e-6, so the next
samples' times are known exactly: the rows for them are computed with this sample's, each
row from the same element-wise operations on the same time (numpy's SIMD sin, cos and
atan2 give an element the same value wherever it sits in an array), so every number is the
one the single call gives. A time not predicted (a lost sample, an offline loop whose t is
k h) is computed when asked; after a batch none of whose times came, batches shrink to a
probe of two samples, so an unpredictable caller pays no more than before.
"""

from __future__ import annotations

import numpy as np

from controllers.common.references import TrajectoryReference

BATCH = 32  # samples per call once the predictions come true
PROBE = 2  # samples per call while they do not


class ReferenceAhead:
    """`rows(t)`: `reference.at(t + offsets)` (a fresh array), from a batch when t was
    predicted."""

    def __init__(self, reference: TrajectoryReference, offsets: np.ndarray, h: float) -> None:
        self._ref = reference
        self._offsets = offsets
        self._step_us = round(h * 1e6)
        self._ahead: dict[float, np.ndarray] = {}
        self._hit = False  # a time of the last batch after its first was asked for

    def rows(self, t: float) -> np.ndarray:
        got = self._ahead.pop(t, None)
        if got is not None:
            self._hit = True
            return got
        size = BATCH if self._hit else PROBE  # the last batch's predictions came true
        self._hit = False
        return self._batch(t, size)

    def next_time(self, t: float) -> float:
        """The sample time after t as the batches predict it (integer microseconds)."""
        return (round(t * 1e6) + self._step_us) * 1e-6

    def _batch(self, t: float, size: int) -> np.ndarray:
        """Rows for t and the `size - 1` sample times after it (integer microseconds)."""
        base = round(t * 1e6)
        times = [t] + [(base + j * self._step_us) * 1e-6 for j in range(1, size)]
        grid = np.array(times)[:, None] + self._offsets  # each t + offset, as one call adds
        n = self._offsets.size
        out = self._ref.at(grid.ravel()).reshape(size, n, 3)
        self._ahead = {tj: out[j] for j, tj in enumerate(times[1:], 1)}
        return out[0]
