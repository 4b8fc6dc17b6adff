"""The tolerant walk of an MCAP file's top-level records, for closed, killed and damaged
files (what ``testbench.log.reader`` streams messages from).

The record framing (opcode u8, length u64) is walked by hand; each record body is parsed with
the mcap library's record classes (``mcap.records``); chunk contents are CRC-checked and split
here, Message records left as plain tuples. A file cut at any byte ends the walk with the
summary ``truncated``; a damaged record is skipped by scanning forward for the next record
that proves itself valid (a chunk or attachment whose CRC matches, a metadata record that
parses to its exact length, a DataEnd), with a note in ``ReadSummary.skipped``.
"""

from __future__ import annotations

import io
import re
import struct
import zlib
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import IO, Any

import numpy as np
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
    MessageIndex,
    Metadata,
    MetadataIndex,
    Schema,
    Statistics,
    SummaryOffset,
)
from mcap.stream_reader import breakup_chunk

from testbench.log.split import (
    _MSG,
    ChunkError,
    MessageTable,
    _message_table,
    _split_chunk,
    _table_of,
    indexed_run,
)

try:
    import zstandard as _zstd

    _HAVE_ZSTD = True
except ImportError:  # pragma: no cover - mcap depends on it
    _HAVE_ZSTD = False
try:
    import lz4.frame as _lz4

    _HAVE_LZ4 = True
except ImportError:  # pragma: no cover
    _HAVE_LZ4 = False

_crc32: Callable[[bytes | memoryview], int]
try:  # CRC-32/ISO-HDLC, zlib's CRC: a dependency already (pymavlink's CRC, hil's MAVLink
    # codec), about 3.5 times faster than zlib.crc32 here (a chunk's CRC was 5 % of a read)
    from fastcrc.crc32 import iso_hdlc as _crc32
except ImportError:  # pragma: no cover - depends on the environment
    _crc32 = zlib.crc32

MAGIC = bytes([137, 77, 67, 65, 80, 48, 13, 10])
_HDR = struct.Struct("<BQ")
_MAX_UNCOMPRESSED = 1 << 30  # refuse absurd sizes from a damaged chunk header
_RESYNC_WINDOW = 1 << 20
_INDEX_BLOCK = 1 << 16  # bytes read at once after a chunk for its message indexes

# keyed by the raw opcode byte (Opcode is an IntEnum: its members hash and compare as ints)
_PARSERS: dict[int, Callable[[ReadDataStream], McapRecord]] = {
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
    """A record whose body does not parse or check (the walk skips it with a note)."""


class _Walker:
    """Walks the top-level records of one MCAP file, tolerating truncation and damage."""

    def __init__(self, f: IO[bytes], size: int, summary: ReadSummary,
                 want_chunks: bool = True) -> None:
        self.f = f
        self.size = size
        self.s = summary
        self.want_chunks = want_chunks
        self.schemas: dict[int, Schema] = {}
        self.channels: dict[int, Channel] = {}
        self._fallback: tuple[dict[int, Channel], dict[int, Schema]] | None = None
        self.unknown_channel_msgs: dict[int, int] = {}
        self.topic_cache: dict[int, tuple[str, str]] = {}
        self.tables = False  # chunks' messages as one MessageTable (see record_lists)
        self.hint: np.ndarray | None = None  # the next chunk's indexed record starts

    # -- public ---------------------------------------------------------------------------
    def records(self) -> Iterator[McapRecord]:
        """Top-level records, and the records inside chunks, in file order."""
        for recs in self.record_lists():
            yield from recs

    def record_lists(self) -> Iterator[list[Any]]:
        """``records`` a top-level record at a time (a chunk's records as one list): the
        message loop iterates the list itself, one generator step per chunk, not per message.
        With ``self.tables`` set, a chunk's Message records come as one ``MessageTable`` at
        the end of its list (after the chunk's Schema and Channel records)."""
        if not self._starts_with_magic():
            return
        pos: int | None = len(MAGIC)
        while pos is not None:
            recs, pos, footer = self._next_record(pos)
            if recs:
                yield recs
            if footer and pos is not None:  # a footer record always has its end
                self._check_closing_magic(pos)
                return

    def topic_of(self, channel_id: int) -> tuple[str, str] | None:
        """(topic, schema name) of a channel id, cached: called once per message."""
        info = self.topic_cache.get(channel_id)
        if info is None:
            ch, sc = self.channel(channel_id)
            if ch is None:
                self.unknown_channel_msgs[channel_id] = (
                    self.unknown_channel_msgs.get(channel_id, 0) + 1
                )
                return None
            info = self.topic_cache[channel_id] = (ch.topic, sc.name if sc is not None else "")
        return info

    def channel(self, channel_id: int) -> tuple[Channel | None, Schema | None]:
        ch = self.channels.get(channel_id) or self.fallback()[0].get(channel_id)
        if ch is None:
            return None, None
        sc = self.schemas.get(ch.schema_id) or self.fallback()[1].get(ch.schema_id)
        return ch, sc

    def fallback(self) -> tuple[dict[int, Channel], dict[int, Schema]]:
        """A closed file's summary's channels and schemas, read when first needed (never in
        an intact log: parsing them cost ~3 % of a read)."""
        if self._fallback is None:
            self._fallback = self._load_summary_channels()
        return self._fallback

    def finish(self) -> None:
        for cid, n in sorted(self.unknown_channel_msgs.items()):
            self.s.skipped.append(
                f"{n} messages on channel id {cid} skipped: its Channel record was in an"
                " unreadable part of the file"
            )

    # -- internals --------------------------------------------------------------------------
    def _starts_with_magic(self) -> bool:
        head = self._read_at(0, len(MAGIC))
        if len(head) < len(MAGIC):
            self.s.truncated = True
            self.s.skipped.append(f"file has {self.size} bytes: too short for the MCAP magic")
            return False
        if head != MAGIC:
            self.s.skipped.append("not an MCAP file (bad magic); nothing read")
            return False
        return True

    def _next_record(self, pos: int) -> tuple[list[Any], int | None, bool]:
        """(records of the record at ``pos``, where to go on or None to stop, is it the
        footer); damage is noted in the summary and skipped."""
        if pos >= self.size:
            self.s.truncated = True
            self.s.skipped.append(
                f"no footer: file ends at byte {self.size} after the last complete record"
                " (run not closed)"
            )
            return [], None, False
        hdr = self._read_at(pos, 9)
        if len(hdr) < 9:
            self._truncated_at(pos, "record header")
            return [], None, False
        opcode, length = _HDR.unpack(hdr)
        end = pos + 9 + length
        if opcode not in _KNOWN or end > self.size:
            return [], self._skip_bad_header(pos, opcode, length), False
        if opcode == Opcode.CHUNK and not self.want_chunks:
            self.s.chunks += 1
            return [], end, False
        if opcode == Opcode.MESSAGE_INDEX:  # (after a chunk read: skipped with it, below)
            return [], end, False
        body = self._read_at(pos + 9, length)
        if opcode == Opcode.CHUNK:  # its message indexes: each one the walk would skip
            self.hint, after = indexed_run(self._read_at, end, self.size, body, _INDEX_BLOCK)
        try:
            recs = self._parse(opcode, body, pos)
        except _Corrupt as e:
            return [], self._skip_corrupt(pos, opcode, length, e), False
        return recs, after if opcode == Opcode.CHUNK else end, opcode == Opcode.FOOTER

    def _skip_bad_header(self, pos: int, opcode: int, length: int) -> int | None:
        """Past an unknown opcode or a length beyond the file: the next valid record."""
        nxt = self._resync(pos + 1)
        if nxt is None:
            if opcode in _KNOWN:
                self._truncated_at(pos, _name(opcode))
            else:
                self._truncated_at(pos, f"garbage (opcode 0x{opcode:02x})", damaged=True)
            return None
        self.s.skipped.append(
            f"unreadable data at byte {pos} ({nxt - pos} bytes; bad record header:"
            f" opcode 0x{opcode:02x}, length {length}); resumed at byte {nxt}"
        )
        return nxt

    def _skip_corrupt(self, pos: int, opcode: int, length: int, e: _Corrupt) -> int | None:
        """Past a record whose body does not parse or check: the next valid record."""
        nxt = self._resync(pos + 1)
        self.s.skipped.append(
            f"{_name(opcode)} at byte {pos} ({9 + length} bytes): {e};"
            + (
                f" resumed at byte {nxt}"
                if nxt is not None
                else " nothing readable after it"
            )
        )
        if nxt is None:
            self.s.truncated = True  # the footer was never reached
        return nxt

    def _check_closing_magic(self, pos: int) -> None:
        """After the footer (ending at ``pos``): the magic that closes the file."""
        tail = self._read_at(pos, len(MAGIC))
        if tail == MAGIC:
            self.s.closed = True
        elif len(tail) < len(MAGIC):
            self._truncated_at(pos, "closing magic")
        else:
            self.s.skipped.append(f"footer at byte {pos - 29} not followed by the magic")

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

    def _load_summary_channels(self) -> tuple[dict[int, Channel], dict[int, Schema]]:
        """Channel table of a closed file's summary, for channels whose chunk is lost."""
        if self.size < 2 * len(MAGIC) + 29 or self._read_at(self.size - 8, 8) != MAGIC:
            return {}, {}
        try:
            self.f.seek(0)
            summ = make_reader(self.f).get_summary()
        except Exception:  # noqa: BLE001 - damaged footer/summary: just no fallback
            return {}, {}
        finally:
            self.f.seek(0)
        if summ is None:
            return {}, {}
        return dict(summ.channels), dict(summ.schemas)

    def _parse(self, opcode: int, body: bytes, pos: int) -> list[Any]:
        stream = ReadDataStream(io.BytesIO(body))
        try:
            if opcode == Opcode.MESSAGE:
                cid, seq, log_t, pub_t = _MSG.unpack_from(body, 0)
                if self.tables:  # an unchunked message: a table of one
                    one = [np.array([v]) for v in (cid, seq, log_t, pub_t, _MSG.size, len(body))]
                    return [MessageTable(body, *one)]
                return [(cid, seq, log_t, pub_t, body[_MSG.size :])]
            else:
                rec = _PARSERS[opcode](stream)
        except Exception as e:  # noqa: BLE001 - struct/EndOfFile/Unicode errors alike
            raise _Corrupt(f"cannot parse ({type(e).__name__})") from e
        # each opcode's parser returns its record class: isinstance is the opcode test
        if isinstance(rec, Chunk):
            return self._chunk_records(rec)
        if isinstance(rec, Attachment):
            crc = struct.unpack_from("<I", body, len(body) - 4)[0] if len(body) >= 4 else 0
            if crc and _crc32(memoryview(body)[:-4]) != crc:
                raise _Corrupt("attachment CRC mismatch")
            self.s.attachments.append(
                AttachmentInfo(rec.name, rec.media_type, len(rec.data), rec.log_time, pos)
            )
        elif isinstance(rec, Metadata):
            self.s.metadata[rec.name] = dict(rec.metadata)
        elif isinstance(rec, Header):
            self.s.library, self.s.profile = rec.library, rec.profile
        elif isinstance(rec, Schema | Channel):
            self._define(rec)
        return [rec]

    def _chunk_records(self, chunk: Chunk) -> list[Any]:
        if chunk.compression not in ("", "zstd", "lz4"):
            raise _Corrupt(f"unknown compression {chunk.compression!r}")
        if chunk.uncompressed_size > _MAX_UNCOMPRESSED:
            raise _Corrupt(f"implausible uncompressed size {chunk.uncompressed_size}")
        try:
            data = _chunk_data(chunk)
            table = _message_table(data, self.hint)
            if table is not None:  # messages only (the usual chunk): nothing to define
                self.s.chunks += 1
                return [table] if self.tables else table.rows()
            recs = _split_chunk(data, offsets=self.tables)
        except _Corrupt:
            raise
        except ChunkError as e:
            raise _Corrupt(str(e)) from e
        except Exception as e:  # noqa: BLE001 - CRC, decompression, struct errors
            raise _Corrupt(f"chunk unreadable ({type(e).__name__}: {e})") from e
        self.s.chunks += 1
        for r in recs:
            if type(r) is not tuple:
                self._define(r)
        if self.tables:
            return [r for r in recs if type(r) is not tuple] + [_table_of(data, recs)]
        return recs

    def _define(self, rec: McapRecord) -> None:
        if isinstance(rec, Schema):
            self.schemas[rec.id] = rec
        elif isinstance(rec, Channel):
            self.channels[rec.id] = rec
            self.topic_cache.pop(rec.id, None)
            sc = self.schemas.get(rec.schema_id) or self.fallback()[1].get(rec.schema_id)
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
        if opcode == Opcode.ATTACHMENT:
            return self._attachment_valid(pos, length)
        if opcode == Opcode.CHUNK:
            if not self._chunk_header_valid(pos, length):
                return False
        elif opcode != Opcode.METADATA:
            return False
        return self._parses_exactly(pos, opcode, length)

    def _chunk_header_valid(self, pos: int, length: int) -> bool:
        """A chunk's fixed fields agree with its length: known compression, records length
        = the rest, a CRC set."""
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
        return crc != 0

    def _attachment_valid(self, pos: int, length: int) -> bool:
        """An attachment whose CRC is set and matches."""
        if length < 32:
            return False
        body = self._read_at(pos + 9, length)
        crc = struct.unpack_from("<I", body, length - 4)[0]
        return crc != 0 and _crc32(memoryview(body)[:-4]) == crc

    def _parses_exactly(self, pos: int, opcode: int, length: int) -> bool:
        """The record parses to exactly its length (a chunk: and its content CRC matches)."""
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


def _chunk_data(chunk: Chunk) -> bytes:
    """Uncompressed chunk content, CRC-checked (as mcap's breakup_chunk, without its stream)."""
    if chunk.compression == "zstd":
        if not _HAVE_ZSTD:
            raise _Corrupt("zstd chunk but no zstandard package")
        data = _zstd.ZstdDecompressor().decompress(
            chunk.data, max_output_size=chunk.uncompressed_size
        )
    elif chunk.compression == "lz4":
        if not _HAVE_LZ4:
            raise _Corrupt("lz4 chunk but no lz4 package")
        data = _lz4.decompress(chunk.data)
    else:
        data = chunk.data
    if chunk.uncompressed_crc != 0 and _crc32(data) != chunk.uncompressed_crc:
        raise _Corrupt("chunk CRC mismatch")
    return data


def _name(opcode: int) -> str:
    try:
        return Opcode(opcode).name.lower().replace("_", " ")
    except ValueError:
        return f"record 0x{opcode:02x}"
