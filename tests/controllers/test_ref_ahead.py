"""The NMPC's reference rows computed ahead are the single call's, bit for bit."""

from __future__ import annotations

import numpy as np
import pytest

from controllers.common.references import parse_reference
from controllers.hovercraft.ref_ahead import BATCH, ReferenceAhead


def _times(kind: str) -> list[float]:
    rng = np.random.default_rng(3)
    if kind == "lockstep":  # the plant's integer microseconds, as the controller reads them
        return [k * 100_000 * 1e-6 for k in range(1000)]
    if kind == "lossy":  # samples lost now and then: the predictions skip ahead
        ks = np.cumsum(rng.integers(1, 4, 400))
        return [int(k) * 100_000 * 1e-6 for k in ks]
    return [k * 0.1 for k in range(300)]  # an offline loop's k h: rarely predicted


@pytest.mark.parametrize("kind", ["lockstep", "lossy", "offline"])
@pytest.mark.parametrize("name", ["case1", "case2"])
def test_rows_are_the_single_calls(kind: str, name: str) -> None:
    offsets = 0.1 * np.arange(9)
    ahead = ReferenceAhead(parse_reference(name), offsets, 0.1)
    single = parse_reference(name)
    for t in _times(kind):
        got = ahead.rows(t)
        want = single.at(t + offsets)
        assert got.tobytes() == want.tobytes(), (name, kind, t)


def test_lockstep_times_come_from_batches() -> None:
    """After the probe, a lockstep run computes one batch per BATCH samples."""
    ref = parse_reference("case1")
    calls = []
    at = ref.at
    ref.at = lambda t: (calls.append(t.size), at(t))[1]  # type: ignore[method-assign]
    ahead = ReferenceAhead(ref, 0.1 * np.arange(9), 0.1)
    for k in range(2 + 3 * BATCH):
        ahead.rows(k * 100_000 * 1e-6)
    assert calls == [2 * 9] + [BATCH * 9] * 3
