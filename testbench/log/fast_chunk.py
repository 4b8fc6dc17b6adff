"""The message path of the run log without the mcap library's per-message objects.

Why: ``mcap.writer.Writer.add_message`` builds a ``Message`` dataclass and writes it field by
field through a ``BytesIO`` (about 20 us a message in Python); a run writes 30,000 of them.
``FastChunk`` stands in for the Writer's chunk builder (the same interface, so chunks,
message indexes, statistics and the summary are still written by the library) and adds
``add_record``: one ``struct.pack`` of the record header, the JSON bytes appended, the index
entry and the statistics kept as the library keeps them. The bytes are the library's own,
byte for byte (``tests/testbench/test_log_fast.py`` compares the two writers' files).

The Writer's chunk builder and statistics are private attributes (mcap 1.x); ``install``
returns None when they are not where it expects them, and the writer keeps the library's
path.
"""

from __future__ import annotations

import struct
from typing import Any

from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import Channel, Message, MessageIndex, Schema, Statistics
from mcap.writer import Writer

_MSG_HEAD = struct.Struct("<BQHIQQ")  # opcode, length, channel, sequence, log, publish time
_MSG_FIXED = 22  # channel u16 + sequence u32 + log time u64 + publish time u64
_OP_MESSAGE = int(Opcode.MESSAGE)


class FastIndex(MessageIndex):
    """A message index written with one ``struct.pack`` instead of two calls per entry."""

    def write(self, stream: RecordBuilder) -> None:
        n = len(self.records)
        flat = [v for pair in self.records for v in pair]
        stream.write(struct.pack(f"<BQHI{2 * n}Q", int(Opcode.MESSAGE_INDEX), 6 + 16 * n,
                                 self.channel_id, 16 * n, *flat))


class FastChunk:
    """The open chunk as one ``bytearray``; the interface of mcap's ``ChunkBuilder``."""

    def __init__(self, stats: Statistics) -> None:
        self.buf = bytearray()
        self.message_indices: dict[int, MessageIndex] = {}
        self._records: dict[int, list[tuple[int, int]]] = {}  # each index's entries
        self.message_start_time = 0
        self.message_end_time = 0
        self.num_messages = 0
        self.stats = stats

    @property
    def count(self) -> int:
        return len(self.buf)

    def end(self) -> bytes:
        data = bytes(self.buf)
        self.buf.clear()
        return data

    def _put(self, record: Channel | Schema | Message) -> None:
        rb = RecordBuilder()
        record.write(rb)
        self.buf += rb.end()

    def add_channel(self, channel: Channel) -> None:
        self._put(channel)

    def add_schema(self, schema: Schema) -> None:
        self._put(schema)

    def add_message(self, message: Message) -> None:
        """The library's path (``Writer.add_message``): statistics are the Writer's job."""
        self._index(message.channel_id, message.log_time)
        self._put(message)

    def add_record(self, channel_id: int, sequence: int, log_time: int, publish_time: int,
                   data: bytes) -> None:
        """One message: what ``Writer.add_message`` does, without its objects."""
        st = self.stats
        if st.message_count == 0:
            st.message_start_time = log_time
        elif log_time < st.message_start_time:
            st.message_start_time = log_time
        if log_time > st.message_end_time:
            st.message_end_time = log_time
        st.channel_message_counts[channel_id] += 1
        st.message_count += 1
        # _index, inlined (a call per message)
        if self.num_messages == 0:
            self.message_start_time = log_time
        elif log_time < self.message_start_time:
            self.message_start_time = log_time
        if log_time > self.message_end_time:
            self.message_end_time = log_time
        self.num_messages += 1
        buf = self.buf
        records = self._records.get(channel_id)
        if records is None:
            records = self._new_index(channel_id)
        records.append((log_time, len(buf)))
        buf += _MSG_HEAD.pack(_OP_MESSAGE, _MSG_FIXED + len(data), channel_id, sequence,
                              log_time, publish_time)
        buf += data

    def _index(self, channel_id: int, log_time: int) -> None:
        if self.num_messages == 0:
            self.message_start_time = log_time
        elif log_time < self.message_start_time:
            self.message_start_time = log_time
        if log_time > self.message_end_time:
            self.message_end_time = log_time
        records = self._records.get(channel_id)
        if records is None:
            records = self._new_index(channel_id)
        records.append((log_time, len(self.buf)))
        self.num_messages += 1

    def _new_index(self, channel_id: int) -> list[tuple[int, int]]:
        """The chunk's first message of a channel: its index, and that index's entries."""
        index = self.message_indices[channel_id] = FastIndex(channel_id=channel_id,
                                                             records=[])
        self._records[channel_id] = index.records
        return index.records

    def reset(self) -> None:
        self.message_end_time = 0
        self.message_indices.clear()
        self._records.clear()
        self.message_start_time = 0
        self.buf.clear()
        self.num_messages = 0


def install(writer: Writer) -> tuple[FastChunk, Any] | None:
    """Put a ``FastChunk`` in place of a new Writer's chunk builder: (the chunk, the Writer's
    chunk-finalising method), or None when this mcap version keeps them elsewhere."""
    builder = getattr(writer, "_Writer__chunk_builder", None)
    stats = getattr(writer, "_Writer__statistics", None)
    finalize = getattr(writer, "_Writer__finalize_chunk", None)
    if builder is None or not isinstance(stats, Statistics) or finalize is None:
        return None
    if getattr(builder, "num_messages", None) != 0 or not hasattr(builder, "message_indices"):
        return None
    chunk = FastChunk(stats)
    writer._Writer__chunk_builder = chunk  # type: ignore[attr-defined]
    return chunk, finalize
