"""Tolerant streaming reader of run logs (MCAP), for closed, killed and damaged files.

Why not just ``mcap.reader.make_reader``: on a file without footer (a killed run) its seeking
reader raises before the first message, and ``mcap.stream_reader.StreamReader`` raises
``EndOfFile``/``CRCValidationError``/``struct.error`` at the first damaged record; it is a
generator, so it cannot resume after that. Here the top-level record framing (opcode u8,
length u64) is walked by hand and each record body is parsed with the mcap library's own
record classes (``mcap.records``) and ``mcap.stream_reader.breakup_chunk`` with CRC checks, so:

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
import re
import struct
import zlib
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.reader import make_reader
from mcap.records import (
    Attachment,
    AttachmentIndex,
    Channel,
    Chunk,
    ChunkIndex,
    DataEnd,
    Footer,
    Header,
    McapRecord,
    Message,
    MessageIndex,
    Metadata,
    MetadataIndex,
    Schema,
    Statistics,
    SummaryOffset,
)
from mcap.stream_reader import breakup_chunk

__all__ = [
    "AttachmentInfo",
    "LogMessage",
    "ReadSummary",
    "read_attachments",
    "read_log",
    "scan_log",
]

MAGIC = bytes([137, 77, 67, 65, 80, 48, 13, 10])
_HDR = struct.Struct("<BQ")
_MAX_UNCOMPRESSED = 1 << 30  # refuse absurd sizes from a damaged chunk header
_RESYNC_WINDOW = 1 << 20

_PARSERS = {
    Opcode.HEADER: Header.read,
    Opcode.FOOTER: Footer.read,
    Opcode.SCHEMA: Schema.read,
    Opcode.CHANNEL: Channel.read,
    Opcode.CHUNK: Chunk.read,
    Opcode.MESSAGE_INDEX: MessageIndex.read,
    Opcode.CHUNK_INDEX: ChunkIndex.read,
    Opcode.ATTACHMENT: Attachment.read,
    Opcode.ATTACHMENT_INDEX: AttachmentIndex.read,
    Opcode.STATISTICS: Statistics.read,
    Opcode.METADATA: Metadata.read,
    Opcode.METADATA_INDEX: MetadataIndex.read,
    Opcode.SUMMARY_OFFSET: SummaryOffset.read,
    Opcode.DATA_END: DataEnd.read,
}
_KNOWN = frozenset(int(o) for o in Opcode)
# records a resync may land on: they carry enough structure to be checked
_RESYNC_RE = re.compile(rb"[\x06\x09\x0c\x0f]")  # CHUNK, ATTACHMENT, METADATA, DATA_END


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


@dataclass(frozen=True, slots=True)
class AttachmentInfo:
    name: str
    media_type: str
    size: int
    log_time_ns: int
    offset: int


@dataclass
class ReadSummary:
    """What a read found and what it had to skip (filled by ``scan_log`` or ``read_log``)."""

    path: str = ""
    file_size: int = 0
    message_counts: dict[str, int] = field(default_factory=dict)
    channels: dict[str, str] = field(default_factory=dict)  # topic -> schema name
    attachments: list[AttachmentInfo] = field(default_factory=list)
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    library: str = ""
    profile: str = ""
    chunks: int = 0
    closed: bool = False  # footer and trailing magic present
    truncated: bool = False  # file ends before the footer (killed run)
    skipped: list[str] = field(default_factory=list)
    first_log_time_s: float | None = None
    last_log_time_s: float | None = None

    @property
    def message_count(self) -> int:
        return sum(self.message_counts.values())

    @property
    def ok(self) -> bool:
        """Closed normally and nothing skipped."""
        return self.closed and not self.skipped


class _Corrupt(Exception):
    pass


class _Walker:
    """Walks the top-level records of one MCAP file, tolerating truncation and damage."""

    def __init__(
        self, f: IO[bytes], size: int, summary: ReadSummary, want_chunks: bool = True
    ) -> None:
        self.f = f
        self.size = size
        self.s = summary
        self.want_chunks = want_chunks
        self.schemas: dict[int, Schema] = {}
        self.channels: dict[int, Channel] = {}
        self.fallback_channels: dict[int, Channel] = {}
        self.fallback_schemas: dict[int, Schema] = {}
        self.unknown_channel_msgs: dict[int, int] = {}

    # -- public ---------------------------------------------------------------------------
    def records(self) -> Iterator[McapRecord]:
        """Top-level records, and the records inside chunks, in file order."""
        s = self.s
        head = self._read_at(0, len(MAGIC))
        if len(head) < len(MAGIC):
            s.truncated = True
            s.skipped.append(f"file has {self.size} bytes: too short for the MCAP magic")
            return
        if head != MAGIC:
            s.skipped.append("not an MCAP file (bad magic); nothing read")
            return
        self._load_summary_channels()
        pos = len(MAGIC)
        while True:
            if pos >= self.size:
                s.truncated = True
                s.skipped.append(
                    f"no footer: file ends at byte {self.size} after the last complete record"
                    " (run not closed)"
                )
                return
            hdr = self._read_at(pos, 9)
            if len(hdr) < 9:
                self._truncated_at(pos, "record header")
                return
            opcode, length = _HDR.unpack(hdr)
            end = pos + 9 + length
            if opcode not in _KNOWN or end > self.size:
                nxt = self._resync(pos + 1)
                if nxt is None:
                    if opcode in _KNOWN:
                        self._truncated_at(pos, _name(opcode))
                    else:
                        self._truncated_at(pos, f"garbage (opcode 0x{opcode:02x})", damaged=True)
                    return
                s.skipped.append(
                    f"unreadable data at byte {pos} ({nxt - pos} bytes; bad record header:"
                    f" opcode 0x{opcode:02x}, length {length}); resumed at byte {nxt}"
                )
                pos = nxt
                continue
            if opcode == Opcode.CHUNK and not self.want_chunks:
                s.chunks += 1
                pos = end
                continue
            body = self._read_at(pos + 9, length)
            try:
                recs = self._parse(opcode, body, pos)
            except _Corrupt as e:
                nxt = self._resync(pos + 1)
                s.skipped.append(
                    f"{_name(opcode)} at byte {pos} ({9 + length} bytes): {e};"
                    + (
                        f" resumed at byte {nxt}"
                        if nxt is not None
                        else " nothing readable after it"
                    )
                )
                if nxt is None:
                    s.truncated = True  # the footer was never reached
                    return
                pos = nxt
                continue
            yield from recs
            pos = end
            if opcode == Opcode.FOOTER:
                tail = self._read_at(pos, len(MAGIC))
                if tail == MAGIC:
                    s.closed = True
                elif len(tail) < len(MAGIC):
                    self._truncated_at(pos, "closing magic")
                else:
                    s.skipped.append(f"footer at byte {pos - 29} not followed by the magic")
                return

    def channel(self, channel_id: int) -> tuple[Channel | None, Schema | None]:
        ch = self.channels.get(channel_id) or self.fallback_channels.get(channel_id)
        if ch is None:
            return None, None
        sc = self.schemas.get(ch.schema_id) or self.fallback_schemas.get(ch.schema_id)
        return ch, sc

    def finish(self) -> None:
        for cid, n in sorted(self.unknown_channel_msgs.items()):
            self.s.skipped.append(
                f"{n} messages on channel id {cid} skipped: its Channel record was in an"
                " unreadable part of the file"
            )

    # -- internals --------------------------------------------------------------------------
    def _read_at(self, pos: int, n: int) -> bytes:
        n = max(0, min(n, self.size - pos))
        if self.f.tell() != pos:
            self.f.seek(pos)
        return self.f.read(n)

    def _truncated_at(self, pos: int, what: str, damaged: bool = False) -> None:
        self.s.truncated = True
        self.s.skipped.append(
            f"truncated after byte {self.size}: {what} at byte {pos} incomplete"
            + (" or damaged" if damaged else "")
            + f" ({self.size - pos} bytes dropped)"
        )

    def _load_summary_channels(self) -> None:
        """Channel table of a closed file's summary, for channels whose chunk is lost."""
        if self.size < 2 * len(MAGIC) + 29 or self._read_at(self.size - 8, 8) != MAGIC:
            return
        try:
            self.f.seek(0)
            summ = make_reader(self.f).get_summary()
        except Exception:  # noqa: BLE001 - damaged footer/summary: just no fallback
            return
        finally:
            self.f.seek(0)
        if summ is not None:
            self.fallback_channels = dict(summ.channels)
            self.fallback_schemas = dict(summ.schemas)

    def _parse(self, opcode: int, body: bytes, pos: int) -> list[McapRecord]:
        stream = ReadDataStream(io.BytesIO(body))
        try:
            if opcode == Opcode.MESSAGE:
                rec: McapRecord = Message.read(stream, len(body))
            else:
                rec = _PARSERS[opcode](stream)
        except Exception as e:  # noqa: BLE001 - struct/EndOfFile/Unicode errors alike
            raise _Corrupt(f"cannot parse ({type(e).__name__})") from e
        if opcode == Opcode.CHUNK:
            return self._chunk_records(rec)  # type: ignore[arg-type]
        if opcode == Opcode.ATTACHMENT:
            crc = struct.unpack_from("<I", body, len(body) - 4)[0] if len(body) >= 4 else 0
            if crc and zlib.crc32(memoryview(body)[:-4]) != crc:
                raise _Corrupt("attachment CRC mismatch")
            self.s.attachments.append(
                AttachmentInfo(rec.name, rec.media_type, len(rec.data), rec.log_time, pos)
            )  # type: ignore
        elif opcode == Opcode.METADATA:
            self.s.metadata[rec.name] = dict(rec.metadata)  # type: ignore[attr-defined]
        elif opcode == Opcode.HEADER:
            self.s.library, self.s.profile = rec.library, rec.profile  # type: ignore
        elif opcode in (Opcode.SCHEMA, Opcode.CHANNEL):
            self._define(rec)
        return [rec]

    def _chunk_records(self, chunk: Chunk) -> list[McapRecord]:
        if chunk.compression not in ("", "zstd", "lz4"):
            raise _Corrupt(f"unknown compression {chunk.compression!r}")
        if chunk.uncompressed_size > _MAX_UNCOMPRESSED:
            raise _Corrupt(f"implausible uncompressed size {chunk.uncompressed_size}")
        try:
            recs = breakup_chunk(chunk, validate_crc=True)
        except Exception as e:  # noqa: BLE001 - CRC, decompression, struct errors
            raise _Corrupt(f"chunk unreadable ({type(e).__name__}: {e})") from e
        self.s.chunks += 1
        for r in recs:
            if isinstance(r, (Schema, Channel)):
                self._define(r)
        return recs

    def _define(self, rec: McapRecord) -> None:
        if isinstance(rec, Schema):
            self.schemas[rec.id] = rec
        elif isinstance(rec, Channel):
            self.channels[rec.id] = rec
            sc = self.schemas.get(rec.schema_id) or self.fallback_schemas.get(rec.schema_id)
            self.s.channels[rec.topic] = sc.name if sc is not None else ""

    def _valid_at(self, pos: int) -> bool:
        """Does a record that proves itself valid start at ``pos``?"""
        hdr = self._read_at(pos, 9)
        if len(hdr) < 9:
            return False
        opcode, length = _HDR.unpack(hdr)
        if pos + 9 + length > self.size:
            return False
        if opcode == Opcode.DATA_END:
            return length == 4
        if opcode == Opcode.CHUNK:
            if length < 40:
                return False
            fixed = self._read_at(pos + 9, 36)
            if len(fixed) < 36:
                return False
            clen = struct.unpack_from("<I", fixed, 28)[0]
            if clen > 4 or fixed[32 : 32 + clen] not in (b"", b"zstd", b"lz4"):
                return False
            rlen_raw = self._read_at(pos + 9 + 32 + clen, 8)
            if len(rlen_raw) < 8 or struct.unpack("<Q", rlen_raw)[0] != length - 40 - clen:
                return False
            crc = struct.unpack_from("<I", fixed, 24)[0]
            if crc == 0:
                return False
        elif opcode == Opcode.ATTACHMENT:
            if length < 32:
                return False
            body = self._read_at(pos + 9, length)
            crc = struct.unpack_from("<I", body, length - 4)[0]
            return crc != 0 and zlib.crc32(memoryview(body)[:-4]) == crc
        elif opcode != Opcode.METADATA:
            return False
        body = self._read_at(pos + 9, length)
        try:
            stream = ReadDataStream(io.BytesIO(body))
            rec = _PARSERS[opcode](stream)
            if stream.count != length:
                return False
            if isinstance(rec, Chunk):
                breakup_chunk(rec, validate_crc=True)
        except Exception:  # noqa: BLE001
            return False
        return True

    def _resync(self, start: int) -> int | None:
        """Position of the next self-validating record at or after ``start``, if any."""
        pos = start
        while pos < self.size:
            window = self._read_at(pos, _RESYNC_WINDOW)
            if not window:
                return None
            for m in _RESYNC_RE.finditer(window):
                cand = pos + m.start()
                if self._valid_at(cand):
                    return cand
            pos += len(window)
        return None


def _name(opcode: int) -> str:
    try:
        return Opcode(opcode).name.lower().replace("_", " ")
    except ValueError:
        return f"record 0x{opcode:02x}"


def _file_size(f: IO[bytes]) -> int:
    f.seek(0, io.SEEK_END)
    size = f.tell()
    f.seek(0)
    return size


def read_log(
    path: Path | str, topics: Iterable[str] | None = None, summary: ReadSummary | None = None
) -> Iterator[LogMessage]:
    """Stream the messages of a run log in file (= write) order, never raising on damage.

    ``topics`` filters (only matching messages are JSON-decoded). Pass a ``ReadSummary`` to
    learn, after the iteration, whether the file was truncated and what was skipped.
    """
    s = summary if summary is not None else ReadSummary()
    s.path = str(path)
    wanted = None if topics is None else frozenset(topics)
    with open(path, "rb") as f:
        s.file_size = size = _file_size(f)
        w = _Walker(f, size, s)
        loads = json.loads
        for rec in w.records():
            if type(rec) is not Message:
                continue
            ch, sc = w.channel(rec.channel_id)
            if ch is None:
                w.unknown_channel_msgs[rec.channel_id] = (
                    w.unknown_channel_msgs.get(rec.channel_id, 0) + 1
                )
                continue
            topic = ch.topic
            if wanted is not None and topic not in wanted:
                continue
            try:
                data = loads(rec.data)
            except ValueError as e:
                s.skipped.append(f"{topic} seq {rec.sequence}: undecodable JSON ({e})")
                continue
            t = rec.log_time / 1e9
            s.message_counts[topic] = s.message_counts.get(topic, 0) + 1
            if s.first_log_time_s is None:
                s.first_log_time_s = t
            s.last_log_time_s = t
            yield LogMessage(
                topic,
                t,
                rec.publish_time,
                rec.sequence,
                data,
                rec.log_time,
                sc.name if sc is not None else "",
            )
        w.finish()


def scan_log(path: Path | str) -> ReadSummary:
    """Counts per topic, attachments, metadata and damage notes, without decoding JSON."""
    s = ReadSummary(path=str(path))
    with open(path, "rb") as f:
        s.file_size = size = _file_size(f)
        w = _Walker(f, size, s)
        for rec in w.records():
            if type(rec) is not Message:
                continue
            ch, _ = w.channel(rec.channel_id)
            if ch is None:
                w.unknown_channel_msgs[rec.channel_id] = (
                    w.unknown_channel_msgs.get(rec.channel_id, 0) + 1
                )
                continue
            s.message_counts[ch.topic] = s.message_counts.get(ch.topic, 0) + 1
            t = rec.log_time / 1e9
            if s.first_log_time_s is None or t < s.first_log_time_s:
                s.first_log_time_s = t
            if s.last_log_time_s is None or t > s.last_log_time_s:
                s.last_log_time_s = t
        w.finish()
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
