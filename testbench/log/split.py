"""The split of an MCAP chunk's uncompressed content into its records (what the tolerant
walk in ``testbench.log.walker`` does with each chunk it reads).

Why apart from the walk: this is the hot loop of reading a log, and has two ways. A chunk of
Message records only (the usual one) is split with array operations into a ``MessageTable``
(columns, no Python object per message), checked to be exactly the split the record framing
gives; anything else (Schema and Channel records, a short record, damage) goes a small loop
over the records, ``_split_chunk``, which raises ``ChunkError`` where the framing breaks.
"""

from __future__ import annotations

import io
import struct
from collections.abc import Callable
from typing import Any

import numpy as np
from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.records import Channel, Schema

_HDR = struct.Struct("<BQ")
_MSG = struct.Struct("<HIQQ")  # Message record: channel id, sequence, log time, publish time


class ChunkError(Exception):
    """A chunk's records do not frame (the walk skips the chunk with a note)."""


class MessageTable:
    """A chunk's Message records as columns (numpy arrays, file order) over its uncompressed
    bytes: payload ``i`` is ``data[start[i]:end[i]]``. Why columns: a whole-log pass (the
    audit, ``read_log``) then takes a topic's times with one array operation, not a Python
    step per message."""

    __slots__ = ("data", "channel", "sequence", "log_ns", "pub_ns", "start", "end")

    def __init__(self, data: bytes, channel: np.ndarray, sequence: np.ndarray,
                 log_ns: np.ndarray, pub_ns: np.ndarray, start: np.ndarray,
                 end: np.ndarray) -> None:
        self.data = data
        self.channel, self.sequence = channel, sequence
        self.log_ns, self.pub_ns = log_ns, pub_ns
        self.start, self.end = start, end

    def __len__(self) -> int:
        return int(self.channel.size)

    def rows(self) -> list[tuple[int, int, int, int, bytes]]:
        """``(channel_id, sequence, log_time_ns, publish_time_ns, data)`` per message."""
        d = self.data
        payloads = [d[a:b] for a, b in zip(self.start.tolist(), self.end.tolist(), strict=True)]
        return list(zip(self.channel.tolist(), self.sequence.tolist(), self.log_ns.tolist(),
                        self.pub_ns.tolist(), payloads, strict=True))


# a Message record: opcode (byte 0), length (1-8), channel id u16 (9), sequence u32 (11),
# log time u64 (15), publish time u64 (23), payload (31 on): see _fields
_OP_MESSAGE = int(Opcode.MESSAGE)
_OP_MESSAGE_INDEX = int(Opcode.MESSAGE_INDEX)


def _message_table(data: bytes, hint: np.ndarray | None = None) -> MessageTable | None:
    """A chunk made of Message records only, split with array operations; None: anything
    else (Schema/Channel records, a short record, damage), which ``_split_chunk`` walks.

    Why it is exact: every byte 0x05 is a candidate record start, each candidate's length
    gives its successor, and the candidates kept must form the chain 0 -> ... -> end with
    every successor the next kept candidate: the one way the framing walk can go.

    ``hint``: where the chunk's message indexes say its records start (sorted); when they
    form that chain themselves (``_chained``) no byte of the chunk is scanned, else the
    scan decides (an index is a hint, never trusted)."""
    n = len(data)
    if n < 31:
        return None
    a = np.frombuffer(data, np.uint8)
    if hint is not None:
        table = _chained(data, a, hint)
        if table is not None:
            return table
    cand = np.flatnonzero(a[: n - 30] == _OP_MESSAGE)
    if cand.size == 0 or cand[0] != 0:
        return None
    # views with a byte stride: element i is the field of a record starting at byte i
    lens = np.ndarray((n - 30,), "<u8", data, 1, (1,))[cand]
    fits = lens <= n  # (also keeps the sum below from wrapping)
    cand, lens = cand[fits], lens[fits]
    nxt = cand + 9 + lens.astype(np.int64)
    is_start = np.zeros(n + 1, dtype=bool)
    is_start[cand] = True
    is_start[n] = True
    keep = is_start[np.minimum(nxt, n)] & (nxt <= n)
    s, nxt, lens = cand[keep], nxt[keep], lens[keep]
    if s.size == 0 or s[0] != 0 or nxt[-1] != n or not np.array_equal(nxt[:-1], s[1:]):
        return None
    if int(lens.min()) < 22:  # a record too short for its fields: the walk decides
        return None
    return _fields(data, s, nxt)


def indexed_starts(bodies: list[bytes]) -> np.ndarray | None:
    """Where a chunk's records start, sorted, as its MessageIndex records (``bodies``) say;
    None: they say nothing.

    Why: the indexes hold each message's offset, so the split (``_message_table``) follows
    them instead of scanning every byte of the chunk for record starts."""
    offsets = []
    for body in bodies:
        if len(body) < 6:
            continue
        k = struct.unpack_from("<I", body, 2)[0]  # bytes of (log time, offset) pairs
        if k % 16 == 0 and 6 + k <= len(body):
            offsets.append(np.frombuffer(body, "<u8", k // 8, 6)[1::2])
    if not offsets:
        return None
    starts = np.concatenate(offsets)
    if starts.size and int(starts.max()) >= 1 << 62:
        return None  # no chunk is that long (and the cast below stays positive)
    starts = starts.astype(np.int64)
    starts.sort()
    return starts


def index_budget(chunk_body: bytes) -> int:
    """The most message-index bytes a chunk's messages can have (16 bytes a message of at
    least 31, and a channel's own few per index): more is not an index of this chunk, and
    is not read (a huge or hostile index would otherwise be held in memory)."""
    size = int.from_bytes(chunk_body[16:24], "little") if len(chunk_body) >= 24 else 0
    return 16 * (size // 31 + 1) + (1 << 20)


def indexed_run(read_at: Callable[[int, int], bytes], pos: int, size: int, chunk_body: bytes,
                block: int) -> tuple[np.ndarray | None, int]:
    """The record starts the message indexes after a chunk (ending at ``pos``) give, read
    ``block`` bytes at a time (``index_records``; past ``index_budget`` bytes of them, none:
    the walk skips the rest unread), and where they end: only a hint for the chunk's split,
    which checks it (a damaged index costs the byte scan)."""
    bodies: list[bytes] = []
    need, start, budget = block, pos, index_budget(chunk_body)
    while need:
        if pos - start + need > budget:
            return None, pos
        blk = read_at(pos, max(need, block))
        got, pos, need = index_records(blk, pos, size)
        bodies += got
    return indexed_starts(bodies), pos


def index_records(blk: bytes, pos: int, size: int) -> tuple[list[bytes], int, int]:
    """The MessageIndex records at the head of ``blk`` (a file of ``size`` bytes from byte
    ``pos`` on): their bodies, where they end, and the bytes to read from there when the
    next record may be one the block cut (0: the run of indexes ends there), each record
    taken as the framing walk takes it (its length within the file)."""
    bodies: list[bytes] = []
    at, n = 0, len(blk)
    while at + 9 <= n:
        opcode, length = _HDR.unpack_from(blk, at)
        if opcode != _OP_MESSAGE_INDEX or length > size - (pos + at) - 9:
            return bodies, pos + at, 0
        if at + 9 + length > n:
            return bodies, pos + at, 9 + length
        bodies.append(blk[at + 9 : at + 9 + length])
        at += 9 + length
    return bodies, pos + at, 9 if pos + at + 9 <= size else 0


def _chained(data: bytes, a: np.ndarray, s: np.ndarray) -> MessageTable | None:
    """The table of records starting at ``s`` when they are the framing walk's whole chain:
    the first at 0, each a Message record long enough for its fields whose length leads to
    the next, the last to the end; None: they are not."""
    n = len(data)
    if not s.size or s[0] != 0 or s[-1] > n - 31:  # (sorted: every start in the chunk)
        return None
    if not (a[s] == _OP_MESSAGE).all():
        return None
    lens = np.ndarray((n - 30,), "<u8", data, 1, (1,))[s]
    if int(lens.max()) > n or int(lens.min()) < 22:  # (also keeps the sum from wrapping)
        return None
    nxt = s + 9 + lens.astype(np.int64)
    if nxt[-1] != n or not np.array_equal(nxt[:-1], s[1:]):
        return None
    return _fields(data, s, nxt)


def _fields(data: bytes, s: np.ndarray, nxt: np.ndarray) -> MessageTable:
    """The table of the Message records starting at ``s`` (ending at ``nxt``), in the dtypes
    of ``_table_of``'s columns. Why a view per field (element i: the field of a record
    starting at byte i) and not one of the packed struct: four plain gathers cost less than
    one of a structured dtype and the casts of its fields."""
    return MessageTable(data, _col(data, "<u2", 9, s).astype(np.int64),
                        _col(data, "<u4", 11, s).astype(np.int64), _col(data, "<u8", 15, s),
                        _col(data, "<u8", 23, s), s + 31, nxt)


def _col(data: bytes, dtype: str, at: int, s: np.ndarray) -> np.ndarray:
    """One field (``dtype`` at byte ``at`` of a record) of the records starting at ``s``."""
    return np.ndarray((len(data) - 30,), dtype, data, at, (1,))[s]


def _table_of(data: bytes, recs: list[Any]) -> MessageTable:
    """The ``MessageTable`` of ``_split_chunk(data, offsets=True)``'s message tuples."""
    rows = [r for r in recs if type(r) is tuple]
    cols = list(zip(*rows, strict=True)) if rows else [()] * 6
    return MessageTable(data, np.array(cols[0], dtype=np.int64),
                        np.array(cols[1], dtype=np.int64), np.array(cols[2], dtype=np.uint64),
                        np.array(cols[3], dtype=np.uint64), np.array(cols[4], dtype=np.int64),
                        np.array(cols[5], dtype=np.int64))


def _split_chunk(data: bytes, offsets: bool = False) -> list[Any]:
    """Records of a chunk: Message records as plain tuples
    ``(channel_id, sequence, log_time_ns, publish_time_ns, data)`` (no object per message:
    this is the hot loop of reading a log), Schema and Channel records as mcap records.
    ``offsets``: ``(..., payload start, payload end)`` in place of the payload."""
    out: list[Any] = []
    append = out.append
    unpack_hdr, unpack_msg = _HDR.unpack_from, _MSG.unpack_from
    pos, n = 0, len(data)
    msg_op = _OP_MESSAGE
    while pos < n:
        opcode, length = unpack_hdr(data, pos)
        start = pos + 9
        pos = start + length
        if pos > n:
            raise ChunkError(f"record 0x{opcode:02x} runs past the end of its chunk")
        if opcode == msg_op:
            cid, seq, log_t, pub_t = unpack_msg(data, start)
            if offsets:
                append((cid, seq, log_t, pub_t, start + 22, max(start + 22, pos)))
            else:
                append((cid, seq, log_t, pub_t, data[start + 22 : pos]))
        elif opcode in (Opcode.CHANNEL, Opcode.SCHEMA):
            stream = ReadDataStream(io.BytesIO(data[start:pos]))
            append(Channel.read(stream) if opcode == Opcode.CHANNEL else Schema.read(stream))
    return out
