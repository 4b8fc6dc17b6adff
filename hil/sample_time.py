"""When two sample times are the same sample: the one tolerance every side uses.

Sample times cross the link as integer microseconds (MAVLink `time_usec`, the CAN SYNC's
`SimTime`), so two times name the same sample when they agree to half a microsecond.
"""

from __future__ import annotations

SAME_SAMPLE_S = 5e-7


def same_sample(a: float, b: float) -> bool:
    return abs(a - b) < SAME_SAMPLE_S


def newer_sample(t: float, than: float) -> bool:
    """True when `t` is a later sample than `than` (not the same one, not an older one)."""
    return t >= than + SAME_SAMPLE_S
