"""The messages the metrics read, handed over by the run as its log writer stores them, so
result.json's metrics need not read log.mcap back (after a Case 1 run: a median 0.18 s of
CPU instead of 0.27, on the way to the exit; the tap costs the loop about 0.5 us a message).

Why this gives the log's metrics and no others: what is kept is each message's bytes as the
writer puts them into the chunk (the very bytes log.mcap holds), in write order, decoded as
`testbench.log.reader.read_log` decodes them (orjson, the stdlib for what orjson refuses).
The tap sits on the writer's fast chunk path (`RunLogWriter.hook_records`); a writer without
it (`fast=False`), a run whose kept messages outnumber `MAX_MESSAGES` or their bytes
`MAX_BYTES` (a long realtime run) or a log that was not closed cleanly reads the log back as
before (`messages()` is None). Decoding goes a slice at a time, so memory stays bounded.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Iterator
from typing import Any, NamedTuple

from testbench.log.writer import AddRecord
from testbench.results.metrics import wanted_topic

_loads: Callable[[bytes], Any]
try:
    from orjson import loads as _loads
except ImportError:  # pragma: no cover - orjson is a dependency; the reader falls back too
    _loads = json.loads

MAX_MESSAGES = 400_000  # kept messages beyond which the log is read back
MAX_BYTES = 64 << 20  # kept JSON bytes beyond which the log is read back
SLICE = 4096  # messages decoded at a time: the decoded objects are ~20x their JSON
CHECK_EVERY = 1024  # kept messages between two checks of the caps (a realtime run's
# ~1 s of messages: beyond MAX_BYTES by at most ~1024 messages' bytes)


class Handed(NamedTuple):
    """What the metrics read of a log message (`testbench.log.reader.LogMessage` has more)."""

    topic: str
    data: Any


class MessageTap:
    """Keeps the bytes of the messages `testbench.results.metrics` reads, as they are written.

    Install it on a new `RunLogWriter`, before any channel is registered. What it adds to a
    write is one call, one set lookup and one append (the caps are counted per 1024 kept)."""

    def __init__(self, writer: Any, max_messages: int = MAX_MESSAGES,
                 max_bytes: int = MAX_BYTES) -> None:
        self._topics: dict[int, str] = {}
        self._wanted: set[int] = set()  # channel ids of the topics the metrics read
        self._kept: list[tuple[int, bytes]] = []
        self._max = max_messages
        self._max_bytes = max_bytes
        self._bytes = self._counted = 0  # bytes of kept[:_counted]
        self._check_at = [min(CHECK_EVERY, max_messages + 1)]  # len(kept) of the next check
        self._collector: Any = None  # given the kept messages in idle time (`advance`)
        self._fed = 0  # kept messages the collector has had
        self._clean = True  # False while (or if) an `advance` is cut short
        self.active = False
        if not writer.hook_records(self._tapped):
            return  # the library's write path: nothing to tap, the log is read back
        self._wrap_channel(writer)
        self.active = True

    def _wrap_channel(self, writer: Any) -> None:
        channel, topics, wanted = writer.channel, self._topics, self._wanted

        def tapped_channel(topic: str, schema_name: str, schema: dict[str, Any],
                           metadata: dict[str, str] | None = None) -> int:
            cid: int = channel(topic, schema_name, schema, metadata)
            if wanted_topic(topic) and self.active:
                topics[cid] = topic
                wanted.add(cid)
            return cid

        writer.channel = tapped_channel

    def _tapped(self, add: AddRecord) -> AddRecord:
        """The writer's record adder, keeping the wanted topics' bytes as they pass. The
        caps are checked a slice of kept messages at a time (`_check_caps`), not per
        message: per message it is one set lookup and one append."""
        wanted, kept = self._wanted, self._kept
        keep = kept.append
        check_at = self._check_at

        def tapped_add(channel_id: int, sequence: int, log_time: int, publish_time: int,
                       data: bytes) -> None:
            add(channel_id, sequence, log_time, publish_time, data)
            if channel_id in wanted:
                keep((channel_id, data))
                if len(kept) >= check_at[0]:
                    self._check_caps()

        return tapped_add

    def _check_caps(self) -> None:
        """The bytes kept since the last check counted at once; over a cap: `drop`."""
        kept = self._kept
        self._bytes += sum(len(raw) for _, raw in kept[self._counted:])
        self._counted = len(kept)
        self._check_at[0] = min(len(kept) + CHECK_EVERY, self._max + 1)
        if len(kept) > self._max or self._bytes > self._max_bytes:
            self.drop()

    def drop(self) -> None:
        """Stop keeping (and free what was kept): the metrics will read the log back."""
        self.active = False
        self._wanted.clear()
        self._kept.clear()
        self._collector = None
        self._check_at[0] = 1 << 62  # nothing is kept any more

    def collect(self, collector: Any) -> None:
        """Give `collector` (an object with `add(Handed)`: `metrics.new_collector`) the kept
        messages in order, `advance`d a few at a time while the run waits for its controller,
        so only the rest is decoded after the run (`rest`)."""
        self._collector, self._fed, self._clean = collector, 0, True

    def advance(self, n: int) -> bool:
        """Decode up to `n` kept messages not yet collected and give them to the collector;
        True if more are kept. A call cut short (a stop signal raised inside it) leaves the
        collector unusable: `rest` then starts again from the first message."""
        kept, collector = self._kept, self._collector
        if collector is None or not self._clean or self._fed >= len(kept):
            return False
        self._clean = False
        start = self._fed
        part = kept[start:start + n]
        for handed in self._decode(part):
            collector.add(handed)
        self._fed = start + len(part)
        self._clean = True
        return self._fed < len(kept)

    def rest(self) -> tuple[Any, Iterator[Handed]] | None:
        """(the collector, the kept messages it has not had) for the metrics, or (None, all
        of them) when nothing was collected or a collection was cut short; None when the tap
        gave up (or never started), so the caller reads the log back."""
        if self.active:
            self._check_caps()
        if not self.active:
            return None
        if self._collector is None or not self._clean:
            return None, self._decoded()
        return self._collector, self._decoded(self._fed)

    def messages(self) -> Iterator[Handed] | None:
        """The kept messages decoded, in write order; None when the tap gave up (or never
        started), so the caller reads the log back."""
        if self.active:
            self._check_caps()  # what was kept since the last check counts too
        if not self.active:
            return None
        return self._decoded()

    def _decoded(self, first: int = 0) -> Iterator[Handed]:
        """A slice at a time from kept message `first`, so the decoded objects of the whole
        run never exist at once."""
        kept = self._kept
        for start in range(first, len(kept), SLICE):
            yield from self._decode(kept[start:start + SLICE])

    def _decode(self, part: list[tuple[int, bytes]]) -> Iterator[Handed]:
        topics = self._topics
        try:  # one JSON array per slice: the same values, a third less time
            values = _loads(b"[" + b",".join([raw for _, raw in part]) + b"]")
        except ValueError:  # one that orjson refuses: each on its own, as the reader does
            yield from self._one_by_one(part)
            return
        for (cid, _), data in zip(part, values, strict=True):
            yield Handed(topics[cid], data)

    def _one_by_one(self, part: list[tuple[int, bytes]]) -> Iterator[Handed]:
        for cid, raw in part:
            try:
                data = _loads(raw)
            except ValueError:
                try:  # as the reader does: what only the stdlib reads
                    data = json.loads(raw)
                except ValueError:
                    continue  # the reader skips it too
            yield Handed(self._topics[cid], data)
