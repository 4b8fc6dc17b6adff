"""The fields the audit reads of `/timing/step` messages, straight from their JSON bytes.

Why not decode them: the step timing is half of a log's messages and the audit needs three
fields of each (`overrun`, `lateness_ms`, `step_wall_ms`), so they are searched in the bytes:
one message (`step_one`, the reference) or a chunk's messages at once (`step_fields`, the
searches mapped over the payloads at C speed, or, for the plain shape every log of ours
has, all the batch's payloads decoded in one orjson call), which says the same of each.
"""

from __future__ import annotations

import math
import re
from itertools import repeat
from operator import methodcaller

import numpy as np
import orjson

OVERRUN = b'"overrun":true'
_LATENESS = re.compile(rb'"lateness_ms":([^,}]+)')
_STEP_MS = re.compile(rb'"step_wall_ms":([^,}]+)')


def _num(data: bytes, pattern: re.Pattern[bytes]) -> float:
    """A number field straight from JSON bytes (for the hot, tiny /timing/step)."""
    m = pattern.search(data)
    if m is None:
        return math.nan
    try:
        return float(m.group(1))
    except ValueError:
        return math.nan


def step_fields(data: bytes, start: np.ndarray,
                end: np.ndarray) -> tuple[int, int, list[float], list[float]]:
    """(steps, overruns, lateness ms, step wall ms) of a batch's /timing/step messages, the
    payloads ``data[start:end]``: what ``step_one`` says of each, summed."""
    payloads = [data[a:b] for a, b in zip(start.tolist(), end.tolist(), strict=True)]
    joined = _SEP.join(payloads)
    fields = _decoded(payloads, joined)
    if fields is None:  # not the plain shape: each payload searched as step_one does
        fields = _nums(payloads, _LATENESS), _nums(payloads, _STEP_MS)
    return len(payloads), _containing(payloads, OVERRUN, joined), fields[0], fields[1]


_SEP = b"\n,"  # between payloads: a raw newline cannot be inside a JSON string
_NUMBERS = ("lateness_ms", "step_wall_ms")


def _decoded(payloads: list[bytes], joined: bytes) -> tuple[list[float], list[float]] | None:
    """(lateness ms, step wall ms) of each payload from one orjson call over them all (a
    JSON array), when that says what ``_num`` says of each; None: the caller searches.

    Why it says the same: with no ``\\u`` escape in the bytes, a key ``lateness_ms`` is
    spelled as it is; each payload's object has it, the bytes hold the quoted name exactly
    once per payload (counted with the other name: both end in ``ms"``), each time followed
    by ``:``: so the one place the search finds is the key, and what it takes up to the
    next ``,`` or ``}`` is the key's value. That value is a float (not an int, not a bool),
    whose text ``float()`` reads as orjson did."""
    n = len(payloads)
    # both names end in ms": each payload's two keys make 2 n of them, so 2 n means there
    # is no other place either name could be found (two scans of the bytes, not four)
    if b"\\u" in joined or joined.count(b'ms"') != 2 * n or joined.count(b'ms":') != 2 * n:
        return None
    try:
        objs = orjson.loads(b"[" + joined + b"]")
        out = tuple([d[key] for d in objs] for key in _NUMBERS)
    except (orjson.JSONDecodeError, KeyError, TypeError):
        return None
    if len(objs) != n or any(set(map(type, v)) != {float} for v in out):
        return None
    return out[0], out[1]


def step_one(data: bytes) -> tuple[bool, float, float]:
    """(overrun, lateness ms, step wall ms) of one /timing/step message."""
    return OVERRUN in data, _num(data, _LATENESS), _num(data, _STEP_MS)


def _nums(payloads: list[bytes], pattern: re.Pattern[bytes]) -> list[float]:
    """``_num`` of each payload, the searches mapped at C speed (a call per message was a
    tenth of the audit)."""
    found = list(map(pattern.search, payloads))
    try:
        if None not in found:  # the usual batch: every message has the field
            return list(map(float, map(_GROUP1, found)))
        nan = math.nan
        return [nan if m is None else float(m.group(1)) for m in found]
    except ValueError:  # a value that is no number: NaN for it, as _num says
        return [_num(d, pattern) for d in payloads]


_GROUP1 = methodcaller("group", 1)
_FEW = 64


def _containing(payloads: list[bytes], literal: bytes, joined: bytes) -> int:
    """How many payloads contain `literal` (no newline or comma in it, and it cannot
    overlap itself): counted in ``joined`` (the payloads joined by ``_SEP``), and only
    the few hits placed."""
    k = joined.count(literal)
    if k == 0:
        return 0
    if k > _FEW:
        return sum(map(bytes.__contains__, payloads, repeat(literal)))
    hits = []
    i = joined.find(literal)
    while i >= 0:
        hits.append(i)
        i = joined.find(literal, i + len(literal))
    ends = np.cumsum(np.fromiter(map(len, payloads), dtype=np.int64, count=len(payloads))
                     + len(_SEP))
    return int(np.unique(np.searchsorted(ends, hits, side="right")).size)
