"""A run log's link frames as `ExportFrame`s for the run's transport to write (`.tlog`,
`.asc`, `.blf`): the bytes as they crossed the link, in time order.

Which copies: by default those that reached their receiver (fates `delivered`, `duplicated`
and `corrupted`, the corrupted ones with the bytes as they arrived), the capture a receiver
would have made; `fates` picks others (`dropped` copies never arrived, so they carry their
send time). When: the run's start on the wall clock (from the log: a message's publish time
less its `wall_s`) plus the copy's simulated time (its MCAP log time: the delivery time, or
the send time of a copy never delivered), so a lockstep file's spacing is simulated time and
its dates are the day it ran.
"""

from __future__ import annotations

import base64
import binascii
import json
from collections.abc import Iterable
from pathlib import Path

from hil.transports.export import ExportFrame
from testbench.log import schemas as ls
from testbench.log.reader import ReadSummary, iter_raw

RECEIVED = ("delivered", "duplicated", "corrupted")


def link_frames(log: Path | str, topics: Iterable[str], fates: Iterable[str] = RECEIVED,
                summary: ReadSummary | None = None) -> tuple[list[ExportFrame], dict[str, int]]:
    """The frames of the link `topics` whose fate is in `fates`, sorted by time, and how many
    copies each fate left out."""
    wanted, keep = frozenset(topics), frozenset(fates)
    s = summary if summary is not None else ReadSummary()
    frames: list[tuple[int, int, ExportFrame]] = []
    left_out: dict[str, int] = {}
    epoch_ns: int | None = None
    for i, (topic, log_ns, pub_ns, data) in enumerate(iter_raw(log, None, s)):
        if epoch_ns is None:
            epoch_ns = _epoch(pub_ns, data)
        if topic not in wanted:
            continue
        rec = _record(data, topic, s)
        if rec is None:
            continue
        fate = str(rec.get("fate", ""))
        if fate not in keep:
            left_out[fate] = left_out.get(fate, 0) + 1
            continue
        try:
            raw = base64.b64decode(str(rec.get("raw", "")), validate=True)
        except (binascii.Error, ValueError):
            s.skipped.append(f"{topic}: a frame whose raw bytes are not base64")
            continue
        link, direction = ls.parse_link_topic(topic) or (topic, "")
        msg_id = rec.get("msg_id")
        frames.append((log_ns, i, ExportFrame(
            log_ns, link, direction, raw, msg_id if isinstance(msg_id, int) else -1)))
    frames.sort(key=lambda x: (x[0], x[1]))
    base = epoch_ns or 0
    return ([ExportFrame(base + t, f.link, f.direction, f.raw, f.msg_id)
             for t, _, f in frames], left_out)


def _epoch(pub_ns: int, data: bytes) -> int | None:
    """The run's start, Unix ns, from a message that carries `wall_s` (None if not)."""
    try:
        wall = json.loads(data).get("wall_s")
    except (ValueError, AttributeError):
        return None
    return pub_ns - round(wall * 1e9) if isinstance(wall, int | float) else None


def _record(data: bytes, topic: str, s: ReadSummary) -> dict | None:
    try:
        rec = json.loads(data)
    except ValueError:
        s.skipped.append(f"{topic}: an undecodable frame record")
        return None
    return rec if isinstance(rec, dict) else None
