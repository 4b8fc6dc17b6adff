"""Tolerant streaming reader of run logs (MCAP), for closed, killed and damaged files.

Why not just ``mcap.reader.make_reader``: on a file without footer (a killed run) its seeking
reader raises before the first message, and ``mcap.stream_reader.StreamReader`` raises
``EndOfFile``/``CRCValidationError``/``struct.error`` at the first damaged record; it is a
generator, so it cannot resume after that. Here the top-level record framing (opcode u8,
length u64) is walked by hand and each record body is parsed with the mcap library's own
record classes (``mcap.records``); chunk contents are CRC-checked and split by a small loop
here that leaves Message records as plain tuples (the hot path: ``iter_raw`` yields them with
the JSON undecoded, for whole-log passes such as the audit), so:

- a closed file reads like with the official reader (file order = write order);
- a file cut at any byte yields every message of every complete chunk, then stops, and the
  summary says ``truncated`` and where;
- a damaged record (bad CRC, garbage bytes, broken length) is skipped: the reader scans forward
  for the next record that proves itself valid (a chunk or attachment whose CRC matches, a
  metadata record that parses to its exact length, a DataEnd) and continues there; each skip
  is a note in ``ReadSummary.skipped``.

Channel and Schema records live inside chunks; if the chunk that defined a channel is lost,
the channel table of the summary section (closed files) is used, else that channel's messages
are skipped with a note. Only the file size at open is read (a file still being written is
read up to that point).
"""

from __future__ import annotations

import io
import json
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

from mcap.records import Attachment

from testbench.log.walker import MAGIC as MAGIC
from testbench.log.walker import AttachmentInfo, ReadSummary, _Walker

__all__ = [
    "AttachmentInfo",
    "LogMessage",
    "ReadSummary",
    "iter_raw",
    "read_attachments",
    "read_log",
    "scan_log",
]


@dataclass(frozen=True, slots=True)
class LogMessage:
    """One decoded message; times as in the writer (sim s, wall-clock Unix ns)."""

    topic: str
    log_time_s: float
    publish_time_ns: int
    sequence: int
    data: dict[str, Any]
    log_time_ns: int = 0
    schema_name: str = ""


def _file_size(f: IO[bytes]) -> int:
    f.seek(0, io.SEEK_END)
    size = f.tell()
    f.seek(0)
    return size


def _raw(path: Path | str, s: ReadSummary, wanted: frozenset[str] | None) -> Iterator[tuple]:
    """(topic, schema name, log ns, publish ns, sequence, data bytes) in file order; counts
    every message of a wanted topic into the summary."""
    s.path = str(path)
    counts = s.message_counts
    with open(path, "rb") as f:
        s.file_size = size = _file_size(f)
        w = _Walker(f, size, s)
        topic_of = w.topic_of
        first = last = None
        for rec in w.records():
            if type(rec) is not tuple:
                continue
            info = topic_of(rec[0])
            if info is None:
                continue
            topic = info[0]
            if wanted is not None and topic not in wanted:
                continue
            counts[topic] = counts.get(topic, 0) + 1
            log_t = rec[2]
            if first is None:
                first = log_t
            last = log_t
            yield topic, info[1], log_t, rec[3], rec[1], rec[4]
        w.finish()
        if first is not None:
            s.first_log_time_s, s.last_log_time_s = first / 1e9, last / 1e9


def iter_raw(
    path: Path | str, topics: Iterable[str] | None = None, summary: ReadSummary | None = None
) -> Iterator[tuple[str, int, int, bytes]]:
    """``(topic, log_time_ns, publish_time_ns, data)`` in file order, JSON left undecoded.

    The fast path for whole-log passes (the audit): a caller decodes only the topics whose
    fields it needs. Same tolerance of damage and the same ``ReadSummary`` as ``read_log``.
    """
    s = summary if summary is not None else ReadSummary()
    wanted = None if topics is None else frozenset(topics)
    for topic, _, log_t, pub_t, _, data in _raw(path, s, wanted):
        yield topic, log_t, pub_t, data


def read_log(
    path: Path | str, topics: Iterable[str] | None = None, summary: ReadSummary | None = None
) -> Iterator[LogMessage]:
    """Stream the messages of a run log in file (= write) order, never raising on damage.

    ``topics`` filters (only matching messages are JSON-decoded). Pass a ``ReadSummary`` to
    learn, after the iteration, whether the file was truncated and what was skipped.
    """
    s = summary if summary is not None else ReadSummary()
    wanted = None if topics is None else frozenset(topics)
    loads = json.loads
    for topic, schema, log_t, pub_t, seq, raw in _raw(path, s, wanted):
        try:
            data = loads(raw)
        except ValueError as e:
            s.message_counts[topic] -= 1
            s.skipped.append(f"{topic} seq {seq}: undecodable JSON ({e})")
            continue
        yield LogMessage(topic, log_t / 1e9, pub_t, seq, data, log_t, schema)


def scan_log(path: Path | str) -> ReadSummary:
    """Counts per topic, attachments, metadata and damage notes, without decoding JSON."""
    s = ReadSummary()
    lo = hi = None
    for _, _, log_t, _, _, _ in _raw(path, s, None):
        lo = log_t if lo is None or log_t < lo else lo
        hi = log_t if hi is None or log_t > hi else hi
    if lo is not None and hi is not None:  # both are set by the first message
        s.first_log_time_s, s.last_log_time_s = lo / 1e9, hi / 1e9
    return s


def read_attachments(path: Path | str) -> dict[str, bytes]:
    """Attachments by name (a later one wins), also from killed or damaged files."""
    out: dict[str, bytes] = {}
    with open(path, "rb") as f:
        size = _file_size(f)
        w = _Walker(f, size, ReadSummary(path=str(path)), want_chunks=False)
        for rec in w.records():
            if isinstance(rec, Attachment):
                out[rec.name] = rec.data
    return out
