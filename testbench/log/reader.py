"""Tolerant streaming reader of run logs (MCAP), for closed, killed and damaged files.

Why not just ``mcap.reader.make_reader``: on a file without footer (a killed run) its seeking
reader raises before the first message, and ``mcap.stream_reader.StreamReader`` raises
``EndOfFile``/``CRCValidationError``/``struct.error`` at the first damaged record; it is a
generator, so it cannot resume after that. Here the top-level record framing (opcode u8,
length u64) is walked by hand and each record body is parsed with the mcap library's own
record classes (``mcap.records``); chunk contents are CRC-checked and split here: a chunk of
Message records only with array operations (``walker.MessageTable``, checked to be exactly the
record walk's split), anything else by a small loop. ``raw_batches`` hands a chunk's messages
over at once, as rows or per-topic columns with the JSON undecoded (the hot path of
whole-log passes such as the audit; ``iter_raw`` and ``read_log`` are built on it).
``read_log`` decodes a messages-only chunk in place, a few payloads per orjson call
(``_texts``), each the way it reads alone. So:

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
from collections.abc import Callable, Iterable, Iterator
from itertools import chain, repeat
from operator import length_hint
from pathlib import Path
from typing import IO, Any, NamedTuple

import numpy as np
from mcap.records import Attachment

from testbench.log.walker import MAGIC as MAGIC
from testbench.log.walker import AttachmentInfo, MessageTable, ReadSummary, _Walker

_loads: Callable[[bytes | memoryview], Any]
try:  # a dependency (several times faster than json.loads); stdlib json if it is missing
    from orjson import loads as _loads

    _IN_PLACE = True  # orjson reads a memoryview (json.loads does not)
except ImportError:  # pragma: no cover - depends on the environment
    _loads = json.loads  # type: ignore[assignment]
    _IN_PLACE = False

__all__ = [
    "AttachmentInfo",
    "LogMessage",
    "RawBatch",
    "ReadSummary",
    "iter_raw",
    "raw_batches",
    "read_attachments",
    "read_log",
    "scan_log",
]


class LogMessage(NamedTuple):
    """One decoded message; times as in the writer (sim s, wall-clock Unix ns). A named
    tuple (immutable, built three times faster than a frozen dataclass: the read-back loop
    makes one per message)."""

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
    for batch in raw_batches(path, s, wanted):
        yield from batch.rows()


class RawBatch:
    """One chunk's messages of the wanted topics, in file order, JSON undecoded.

    Why a batch and not a message at a time: a whole-log pass loops over a chunk's rows with
    no generator step per message, and takes a topic's times as arrays (``column``) with no
    Python step at all. ``rows()`` are ``(topic, schema name, log_time_ns, publish_time_ns,
    sequence, data)`` tuples."""

    __slots__ = ("table", "code", "names", "schemas", "_sel")

    def __init__(self, table: MessageTable, code: np.ndarray, names: list[str],
                 schemas: list[str], sel: np.ndarray | None) -> None:
        self.table = table
        self.code = code  # per message: index into names/schemas
        self.names, self.schemas = names, schemas
        self._sel = sel  # the wanted messages of the table (None: all)

    def __len__(self) -> int:
        return int(self.code.size)

    def __iter__(self) -> Iterator[tuple]:
        return iter(self.rows())

    def _col(self, a: np.ndarray) -> np.ndarray:
        return a if self._sel is None else a[self._sel]

    @property
    def log_ns(self) -> np.ndarray:
        return self._col(self.table.log_ns)

    def rows(self, skip: frozenset[str] = frozenset()) -> list[tuple]:
        """The messages as tuples, in file order; ``skip``: topics to leave out."""
        return list(zip(*self.lists(skip), strict=True))

    def lists(self, skip: frozenset[str] = frozenset(), payloads: bool = True
              ) -> tuple[list, ...]:
        """``rows()`` as six lists (topic, schema, log ns, publish ns, sequence, data): for
        a loop that wants columns of Python values, without a tuple per message.
        ``payloads=False``: the data list is left empty (the caller decodes in place)."""
        t = self.table
        idx = self._sel
        code = self.code
        if skip and any(n in skip for n in self.names):
            drop = np.array([n in skip for n in self.names])[code]
            keep = np.flatnonzero(~drop)
            idx = keep if idx is None else idx[keep]
            code = code[keep]
        if idx is None:
            log, pub, seq, st, en = t.log_ns, t.pub_ns, t.sequence, t.start, t.end
        else:
            log, pub, seq = t.log_ns[idx], t.pub_ns[idx], t.sequence[idx]
            st, en = t.start[idx], t.end[idx]
        d = t.data
        data = ([d[a:b] for a, b in zip(st.tolist(), en.tolist(), strict=True)]
                if payloads else [])
        # the names by the codes as object arrays: one C loop, not a map call per message
        names = np.array(self.names, dtype=object)[code].tolist()
        schemas = (np.array(self.schemas, dtype=object)[code].tolist()
                   if len(set(self.schemas)) > 1 else [self.schemas[0]] * len(names))
        return names, schemas, log.tolist(), pub.tolist(), seq.tolist(), data

    def column(self, topic: str) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(log_time_ns, publish_time_ns, payload start, payload end) of one topic's
        messages, as arrays (the payloads are ``self.table.data[start:end]``)."""
        if topic not in self.names:
            z = np.zeros(0, dtype=np.int64)
            return z, z.astype(np.uint64), z, z
        mine = [i for i, n in enumerate(self.names) if n == topic]  # a topic on two channels
        idx = np.flatnonzero(np.isin(self.code, mine) if len(mine) > 1
                             else self.code == mine[0])
        if self._sel is not None:
            idx = self._sel[idx]
        t = self.table
        return t.log_ns[idx], t.pub_ns[idx], t.start[idx], t.end[idx]


def raw_batches(path: Path | str, summary: ReadSummary | None = None,
                topics: Iterable[str] | None = None) -> Iterator[RawBatch]:
    """The messages of a run log a chunk at a time (``RawBatch``), JSON undecoded.

    The fast path for whole-log passes (the audit, ``read_log``): same messages, order,
    tolerance of damage and ``ReadSummary`` (every message of a wanted topic counted) as
    ``read_log``. ``topics`` filters; messages on a channel whose Channel record was lost
    are skipped with a note, as in ``read_log``."""
    s = summary if summary is not None else ReadSummary()
    wanted = None if topics is None else frozenset(topics)
    s.path = str(path)
    counts = s.message_counts
    with open(path, "rb") as f:
        s.file_size = size = _file_size(f)
        w = _Walker(f, size, s)
        w.tables = True
        first: int | None = None
        last = 0
        for recs in w.record_lists():
            table = recs[-1]
            if type(table) is not MessageTable or not len(table):
                continue
            batch = _batch(w, table, wanted, counts)
            if batch is None:
                continue
            log = batch.log_ns
            if first is None:
                first = int(log[0])
            last = int(log[-1])
            yield batch
        w.finish()
        if first is not None:
            s.first_log_time_s, s.last_log_time_s = first / 1e9, last / 1e9


# up to this many channels in a chunk, a pass over its ids per channel costs less than the
# stable sort of them all (a Case 1 chunk holds 13: the sort was 4 % of its read)
_FEW_CHANNELS = 32


def _batch(w: _Walker, table: MessageTable, wanted: frozenset[str] | None,
           counts: dict[str, int]) -> RawBatch | None:
    """The table's messages of known, wanted channels (counted), or None: none.

    Why ``bincount`` and a lookup table, not ``np.unique``: channel ids are u16 and a chunk
    holds a few of them, so counting beats sorting the chunk's ids (a tenth of the walk)."""
    ch = table.channel
    n_of = np.bincount(ch)
    ids = np.flatnonzero(n_of)
    if 1 < ids.size <= _FEW_CHANNELS:  # in order of first appearance: a pass over the ids each
        ids = ids[np.argsort([int((ch == i).argmax()) for i in ids.tolist()], kind="stable")]
    elif ids.size > _FEW_CHANNELS:  # many (another writer's log): one sort, not a pass each
        ids = ids[np.argsort(np.unique(ch, return_index=True)[1], kind="stable")]
    codes: dict[tuple[str, str], int] = {}  # (topic, schema) -> its index in the batch
    lut = np.full(n_of.size, -1, dtype=np.int64)
    for cid in ids.tolist():
        n = int(n_of[cid])
        info = w.topic_of(cid)
        if info is None:
            w.unknown_channel_msgs[cid] += n - 1  # topic_of counted one of them
            continue
        if wanted is not None and info[0] not in wanted:
            continue
        counts[info[0]] = counts.get(info[0], 0) + n
        lut[cid] = codes.setdefault(info, len(codes))
    if not codes:
        return None
    names = [k[0] for k in codes]
    schemas = [k[1] for k in codes]
    code = lut[ch]
    if (code < 0).any():
        sel = np.flatnonzero(code >= 0)
        return RawBatch(table, code[sel], names, schemas, sel)
    return RawBatch(table, code, names, schemas, None)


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

    Why the payloads are decoded a few at a time as the messages are taken (``_texts``:
    one orjson call per ``_SUB`` of them, chained lazily into the ``zip``, no Python step
    per message): a caller that drops each message frees its dict soon, so the next parse
    writes into memory still in cache (a chunk's thousands of dicts alive at once cost a
    third more), and no payload is cut out of the chunk as a bytes object of its own.
    """
    s = summary if summary is not None else ReadSummary()
    loads, new = _loads, tuple.__new__
    for batch in raw_batches(path, s, topics):
        texts = _texts(batch) if s.library.startswith(OUR_LIBRARY) else None
        topic, schema, log_ns, pub_ns, seq, raw = batch.lists(payloads=texts is None)
        times = (batch.log_ns / 1e9).tolist()  # as log_t / 1e9 for each, at once
        left = iter(topic)
        datas = (map(loads, raw) if texts is None
                 else chain.from_iterable(map(_loads_n, *texts)))
        try:  # at C speed, the payloads decoded as their messages are taken (see above)
            yield from map(new, repeat(LogMessage),
                           zip(left, times, pub_ns, seq, datas, log_ns, schema,
                               strict=False))  # all of the batch's length (datas: checked)
        except ValueError:  # raised by the payload(s) after the last message yielded
            k = len(topic) - length_hint(left) - 1
            if texts is not None:
                raw = batch.lists()[5]
            yield from _slow_batch(s, zip(topic[k:], schema[k:], log_ns[k:], pub_ns[k:],
                                          seq[k:], raw[k:], strict=True))


# the Header's library of the logs hilbench writes (testbench.log.writer.LIBRARY): only
# their chunks are decoded in place; another writer's payloads are each decoded alone
OUR_LIBRARY = "hilbench; "
_SUB = 64  # payloads per orjson call: few enough dicts alive at once to stay in cache
_OPEN, _CLOSE, _COMMA, _LBRACKET, _RBRACKET = b"{},[]"
# a Message record's 31 bytes before its payload as four 8-byte words (from st - 31, st - 23,
# st - 15, st - 8), and eight newlines in one word
_HEADER_WORDS = np.array([31, 23, 15, 8])
_NEWLINES = np.uint64(int.from_bytes(b"\n" * 8, "little"))


def _texts(batch: RawBatch) -> tuple[list[memoryview], list[int]] | None:
    """The batch's payloads as JSON arrays of up to ``_SUB`` each, and their sizes, cut from
    one copy of the chunk with every record header blanked to newlines and a comma or
    brackets written into it; None: not a messages-only chunk read whole (then the caller
    decodes each payload alone).

    Why an array reads as its payloads alone: a raw newline is invalid inside a JSON
    string, so every separator is outside strings; k values from k payloads that each start
    with ``{`` and end with ``}`` (checked here; ``_loads_n`` checks the count) are the
    payloads one to one, unless payloads that are each broken JSON join into valid JSON
    with the count still right, which a chunk whose CRC matched holds from no JSON writer
    (so ``read_log`` takes this path only for hilbench's own logs, whose payloads are
    orjson's output). Anything else raises in ``_loads_n`` and the rest of the chunk reads
    message by message.
    """
    t = batch.table
    st, en = t.start, t.end
    n = int(st.size)
    if not _IN_PLACE or batch._sel is not None or not n:
        return None
    if int(st[0]) != 31 or int(en[-1]) != len(t.data) or not np.array_equal(st[1:], en[:-1] + 31):
        return None
    a = np.frombuffer(t.data, np.uint8)
    if not ((en > st).all() and (a[st] == _OPEN).all() and (a[en - 1] == _CLOSE).all()):
        return None
    buf = np.empty(a.size + 1, np.uint8)
    buf[:-1] = a
    # each header's 31 bytes as four (overlapping, unaligned) 8-byte words: a view whose
    # element i is the 8 bytes from byte i, so four writes a message instead of 31
    words = np.ndarray((a.size - 7,), "<u8", buf.data, 0, (1,))
    words[(st[:, None] - _HEADER_WORDS).ravel()] = _NEWLINES
    buf[st[1:] - 1] = _COMMA
    first = st[::_SUB]  # each array opens before its first payload, the one before closes
    buf[first - 1] = _LBRACKET
    buf[first[1:] - 31] = _RBRACKET
    buf[-1] = _RBRACKET
    view = buf.data
    lo = (first - 1).tolist()
    hi = (en[_SUB - 1 :: _SUB] + 1).tolist()
    if len(hi) < len(lo):
        hi.append(a.size + 1)
    sizes = [_SUB] * (len(lo) - 1) + [n - _SUB * (len(lo) - 1)]
    return [view[i:j] for i, j in zip(lo, hi, strict=True)], sizes


def _loads_n(text: memoryview, n: int) -> list[Any]:
    """``n`` payloads from one JSON array (``_texts``); ValueError when it is not that."""
    out = _loads(text)
    if type(out) is not list or len(out) != n:
        raise ValueError("not one value per payload")
    return out


def _slow_batch(s: ReadSummary, rows: Iterable[tuple]) -> Iterator[LogMessage]:
    """A batch with a payload orjson refuses: message by message, each the way it reads."""
    for topic, schema, log_t, pub_t, seq, raw in rows:
        try:
            data = _loads(raw)
        except ValueError:
            data = _stdlib_loads(s, topic, seq, raw)
            if data is _UNDECODABLE:
                continue
        yield LogMessage(topic, log_t / 1e9, pub_t, seq, data, log_t, schema)


_UNDECODABLE = object()


def _stdlib_loads(s: ReadSummary, topic: str, seq: int, raw: bytes) -> Any:
    """What only the stdlib reads (NaN literals, huge integers: other writers' logs), or
    ``_UNDECODABLE`` and a note when nothing can."""
    try:
        return json.loads(raw)
    except ValueError as e:
        s.message_counts[topic] -= 1
        s.skipped.append(f"{topic} seq {seq}: undecodable JSON ({e})")
        return _UNDECODABLE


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
