"""The reader's columns (``MessageTable``, ``raw_batches``) say what the record walk says: the
array split of a chunk agrees with ``_split_chunk`` or refuses the chunk (never a different
split), and a batch's rows and columns are ``iter_raw``'s messages, in its order."""

from __future__ import annotations

import json
import random
import struct
from pathlib import Path

import numpy as np
import pytest
from mcap.data_stream import RecordBuilder
from mcap.records import Channel

from testbench.log import schemas as S
from testbench.log import split
from testbench.log.reader import ReadSummary, iter_raw, raw_batches, read_log
from testbench.log.split import _message_table, _split_chunk, indexed_run, indexed_starts
from testbench.log.writer import RunLogWriter

_HEAD = struct.Struct("<BQHIQQ")


def _record(cid: int, seq: int, log: int, pub: int, payload: bytes) -> bytes:
    return _HEAD.pack(5, 22 + len(payload), cid, seq, log, pub) + payload


def _chunk(rng: random.Random, n: int, binary: bool) -> bytes:
    """n Message records; payloads JSON-like, or (binary) with bytes 0x05 and anything."""
    out = []
    for i in range(n):
        if binary:
            payload = bytes(rng.choice((5, 0, 9, 31, 255, rng.randrange(256)))
                            for _ in range(rng.randrange(0, 60)))
        else:
            payload = b'{"k":%d,"t":%r}' % (i, rng.random())
        out.append(_record(rng.choice((1, 2, 5, 261, 1285)), rng.randrange(1 << 32),
                           rng.randrange(1 << 63), rng.randrange(1 << 64), payload))
    return b"".join(out)


def _rows(table) -> list[tuple]:
    return [(c, s, lt, pt, table.data[a:b]) for c, s, lt, pt, a, b in zip(
        table.channel.tolist(), table.sequence.tolist(), table.log_ns.tolist(),
        table.pub_ns.tolist(), table.start.tolist(), table.end.tolist(), strict=True)]


@pytest.mark.parametrize("seed", range(40))
def test_array_split_is_the_walk_or_nothing(seed: int) -> None:
    rng = random.Random(seed)
    data = _chunk(rng, rng.randrange(1, 200), binary=seed % 2 == 1)
    table = _message_table(data)
    walked = _split_chunk(data)
    if seed % 2 == 0:  # JSON payloads: the array split must take the chunk
        assert table is not None
    if table is not None:
        assert _rows(table) == walked == table.rows()


def _starts(data: bytes) -> list[int]:
    out, pos = [], 0
    while pos < len(data):
        out.append(pos)
        pos += 9 + struct.unpack_from("<Q", data, pos + 1)[0]
    return out


@pytest.mark.parametrize("seed", range(40))
def test_a_hint_of_record_starts_is_checked_not_trusted(seed: int) -> None:
    """The message indexes' offsets (``hint``) give the walk's split when they are the
    record starts, and otherwise (a start missing, added, moved, repeated, out of the
    chunk) the split is still the walk's or nothing."""
    rng = random.Random(seed)
    data = _chunk(rng, rng.randrange(1, 120), binary=seed % 2 == 1)
    walked = _split_chunk(data)
    true = _starts(data)
    hints = [true]
    if len(true) > 1:
        hints += [true[:-1], true[1:], sorted(true + [rng.randrange(len(data))]),
                  sorted(true + [true[-1]]), [s + (i == len(true) // 2) for i, s in
                                              enumerate(true)]]
    hints += [true + [len(data) + 40], sorted(rng.sample(range(len(data)), min(5, len(data))))]
    for hint in hints:
        table = _message_table(data, np.array(hint, dtype=np.int64))
        if table is not None:
            assert _rows(table) == walked
    assert _rows(_message_table(data, np.array(true, dtype=np.int64))) == walked


def test_a_log_with_damaged_message_indexes_reads_the_same(log: Path, tmp_path: Path) -> None:
    """Every message index's offsets scrambled (the CRC covers chunks, not indexes): the
    reader scans those chunks instead, and reads the same messages."""
    blob = bytearray(log.read_bytes())
    pos, hit = 8, 0
    rng = random.Random(5)
    while pos + 9 <= len(blob):
        op, length = struct.unpack_from("<BQ", blob, pos)
        if op == 0x02:  # footer
            break
        if op == 0x07 and length > 6:
            for i in range(pos + 9 + 6 + 8, pos + 9 + length, 16):  # each entry's offset
                struct.pack_into("<Q", blob, i, rng.randrange(1 << 20))
            hit += 1
        pos += 9 + length
    assert hit >= 5
    bad = tmp_path / "bad_index.mcap"
    bad.write_bytes(bytes(blob))
    assert list(iter_raw(bad)) == list(iter_raw(log))
    assert list(read_log(bad)) == list(read_log(log))


def test_a_record_hidden_in_a_payload_is_refused() -> None:
    """A payload holding 0x05 + a length that lands exactly on the next record: the
    candidate chain is not the walk's, so the array split refuses and the walk decides."""
    second = _record(7, 2, 20, 21, b'{"b":2}')
    head, filler, tail = b'{"a":"', b"x" * 10, b'"}'
    o = 31 + len(head)  # where the hidden 0x05 sits in the chunk
    first_len = 22 + len(head) + 9 + len(filler) + len(tail)  # the first record's length
    length = first_len - o  # the hidden record "ends" where the second one starts
    payload = head + b"\x05" + struct.pack("<Q", length) + filler + tail
    data = _record(3, 1, 10, 11, payload) + second
    assert o + 9 + length == 9 + first_len
    assert _message_table(data) is None
    walked = _split_chunk(data)
    assert [r[4] for r in walked] == [payload, b'{"b":2}']


def test_other_records_in_a_chunk_go_the_walk() -> None:
    b = RecordBuilder()
    Channel(id=1, schema_id=0, topic="/x", message_encoding="json", metadata={}).write(b)
    data = bytes(b.end()) + _record(1, 0, 1, 2, b"{}")
    assert _message_table(data) is None
    assert len(_split_chunk(data)) == 2


@pytest.fixture(scope="module")
def log(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("columns") / "log.mcap"
    rng = random.Random(3)
    w = RunLogWriter(path, chunk_size=4096, background_flush=False, wall_t0=0.0)
    ch = {t: w.channel(t, f"s{t}", {"type": "object"}) for t in
          (S.TOPIC_PLANT_STATE, S.TOPIC_STEP_TIMING, S.TOPIC_EVENTS)}
    for i in range(3000):
        t = i * 0.005
        topic = rng.choice(list(ch))
        w.write(ch[topic], t, {"t": t, "v": rng.random(), "i": i}, wall_s=t)
    w.close()
    return path


def test_batches_are_iter_raws_messages(log: Path) -> None:
    s1, s2 = ReadSummary(), ReadSummary()
    rows = [r for b in raw_batches(log, s1) for r in b.rows()]
    assert [(r[0], r[2], r[3], r[5]) for r in rows] == list(iter_raw(log, summary=s2))
    assert s1 == s2 and s1.ok and len(rows) == 3000
    assert [m.sequence for m in read_log(log)] == [r[4] for r in rows]


def test_columns_and_skip_split_the_rows(log: Path) -> None:
    for b in raw_batches(log, topics=[S.TOPIC_PLANT_STATE, S.TOPIC_EVENTS]):
        rows = b.rows()
        assert {r[0] for r in rows} <= {S.TOPIC_PLANT_STATE, S.TOPIC_EVENTS}
        log_ns, pub_ns, start, end = b.column(S.TOPIC_PLANT_STATE)
        state = [r for r in rows if r[0] == S.TOPIC_PLANT_STATE]
        assert log_ns.tolist() == [r[2] for r in state]
        assert pub_ns.tolist() == [r[3] for r in state]
        assert [b.table.data[a:e] for a, e in zip(start.tolist(), end.tolist(),
                                                   strict=True)] == [r[5] for r in state]
        rest = b.rows(skip=frozenset((S.TOPIC_PLANT_STATE,)))
        assert rest == [r for r in rows if r[0] != S.TOPIC_PLANT_STATE]
        assert b.column(S.TOPIC_STEP_TIMING)[0].size == 0  # filtered out


def test_a_message_orjson_refuses_reads_as_before(tmp_path: Path) -> None:
    """One NaN literal (another writer's log) in a batch: the batch goes message by message,
    the NaN read the stdlib way, the others unchanged."""
    from mcap.writer import Writer

    path = tmp_path / "nan.mcap"
    with open(path, "wb") as f:
        w = Writer(f)
        w.start()
        sid = w.register_schema("s", "jsonschema", b"{}")
        cid = w.register_channel("/x", "json", sid)
        for i, text in enumerate((b'{"a":1}', b'{"a":NaN}', b'{"a":3}')):
            w.add_message(cid, log_time=i, publish_time=i, data=text, sequence=i)
        w.finish()
    got = [m.data["a"] for m in read_log(path)]
    assert got[0] == 1 and np.isnan(got[1]) and got[2] == 3


def _indexes_one_by_one(blob: bytes, pos: int) -> tuple[list[bytes], int]:
    """The message indexes from ``pos`` as the walk took them before: two reads a record."""
    bodies = []
    while pos + 9 <= len(blob):
        op, length = struct.unpack_from("<BQ", blob, pos)
        if op != 0x07 or length > len(blob) - pos - 9:
            break
        bodies.append(blob[pos + 9 : pos + 9 + length])
        pos += 9 + length
    return bodies, pos


@pytest.mark.parametrize("seed", range(30))
@pytest.mark.parametrize("block", [1, 9, 40, 1 << 16])
def test_message_indexes_read_a_block_at_a_time(seed: int, block: int) -> None:
    """A run of message indexes (some longer than the block, ending in another record, a
    cut record, a length past the file or the file's end) reads the same bodies and ends at
    the same byte as read record by record."""
    import io

    from testbench.log import walker

    rng = random.Random(seed)
    recs = []
    for _ in range(rng.randrange(6)):  # (channel id, bytes of entries, (log time, offset)s)
        m = rng.choice((0, 1, 5, 4500))
        body = struct.pack("<HI", rng.randrange(9), 16 * m) + rng.randbytes(16 * m)
        recs.append(struct.pack("<BQ", 0x07, len(body)) + body)
    tail = rng.choice((b"", struct.pack("<BQ", 0x06, 4) + b"abcd", b"\x07\x05",
                       struct.pack("<BQ", 0x07, 1 << 40) + b"xy"))
    head = b"x" * rng.randrange(20)
    blob = head + b"".join(recs) + tail
    w = walker._Walker(io.BytesIO(blob), len(blob), ReadSummary())
    bodies, end = _indexes_one_by_one(blob, len(head))
    hint, got_end = indexed_run(w._read_at, len(head), len(blob), _chunk_body(1 << 40), block)
    assert got_end == end
    want = indexed_starts(bodies)
    assert (hint is None) == (want is None)
    if want is not None:
        assert hint is not None and np.array_equal(hint, want)


def _chunk_body(uncompressed_size: int) -> bytes:
    """A Chunk record's body up to its uncompressed size (what ``index_budget`` reads)."""
    return struct.pack("<QQQ", 0, 0, uncompressed_size)


def test_more_index_than_a_chunk_could_have_is_not_read() -> None:
    """An index larger than a chunk's messages could need (a hostile or broken log) is not
    read into memory: no hint, and the walk goes on where the readable run ended."""
    small = struct.pack("<HI", 1, 16) + bytes(16)
    big = struct.pack("<HI", 1, 16 * 200_000) + bytes(16 * 200_000)  # 3.2 MB
    blob = b"".join(struct.pack("<BQ", 0x07, len(b)) + b for b in (small, big))
    asked: list[int] = []

    def read_at(pos: int, n: int) -> bytes:
        asked.append(n)
        return blob[pos : pos + n]

    hint, end = indexed_run(read_at, 0, len(blob), _chunk_body(3100), 1 << 16)
    assert hint is None and end == 9 + len(small)  # the big one is left to the walk
    assert max(asked) <= 1 << 16
    hint, end = indexed_run(read_at, 0, len(blob), _chunk_body(31 * 200_001), 1 << 16)
    assert end == len(blob)  # a chunk that size may have that index: read


def test_a_hilbench_logs_indexes_give_its_chunks_records(log: Path, monkeypatch) -> None:
    """The hint is used, not only checked: in our own log every chunk of messages alone is
    split along its indexes' record starts, the walk's own chain."""
    from testbench.log import walker

    seen: list[tuple[bytes, np.ndarray | None]] = []

    def table(data: bytes, hint: np.ndarray | None = None):
        seen.append((data, hint))
        return _message_table(data, hint)

    monkeypatch.setattr(walker, "_message_table", table)
    assert sum(1 for _ in iter_raw(log)) == 3000
    chained = [split._chained(d, np.frombuffer(d, np.uint8), h) is not None
               for d, h in seen if h is not None]
    assert len(seen) >= 3 and sum(chained) >= len(seen) - 1  # the first holds the channels


def test_a_chunk_of_many_channels_reads_in_log_order(tmp_path: Path) -> None:
    """Past a few channels in a chunk the batch orders them by one sort: the messages still
    come as the walk gives them."""
    path = tmp_path / "many.mcap"
    rng = random.Random(5)
    w = RunLogWriter(path, chunk_size=1 << 20, background_flush=False, wall_t0=0.0)
    chans = [w.channel(f"/t{i}", f"s{i}", {"type": "object"}) for i in range(40)]
    for i in range(2000):
        w.write(rng.choice(chans[rng.randrange(1, 40):]), i * 0.001, {"i": i})
    w.close()
    s1, s2 = ReadSummary(), ReadSummary()
    walk = [topic for topic, *_ in iter_raw(path, summary=s2)]
    got = [(m.topic, m.data) for m in read_log(path, summary=s1)]
    assert [t for t, _ in got] == walk and len(set(walk)) > 8
    assert [d["i"] for _, d in got] == list(range(2000))
    assert s1 == s2 and list(s1.message_counts) == list(s2.message_counts)  # (first seen)


@pytest.mark.parametrize("n_channels", [2, 8, 9, 13, 32, 33, 300])
def test_a_chunks_channels_count_in_the_order_they_first_appear(tmp_path: Path,
                                                                 n_channels: int) -> None:
    """Either way of ordering a chunk's channels (a pass per id up to ``_FEW_CHANNELS``, a
    sort past it) gives the order the mcap library's reader sees them first, and its
    messages in file order."""
    from mcap.reader import make_reader

    from testbench.log.reader import _FEW_CHANNELS

    assert 8 < _FEW_CHANNELS < 33
    path = tmp_path / "chans.mcap"
    rng = random.Random(n_channels)
    w = RunLogWriter(path, chunk_size=1 << 16, background_flush=False, wall_t0=0.0)
    chans = [w.channel(f"/t{i}", f"s{i}", {"type": "object"}) for i in range(n_channels)]
    rng.shuffle(chans)  # channel ids in another order than their first messages
    for i in range(3000):
        w.write(chans[min(int(rng.expovariate(3 / n_channels)), n_channels - 1)], i * 0.001,
                {"i": i})
    w.close()
    with open(path, "rb") as f:
        ref = [(ch.topic, json.loads(m.data)["i"])
               for _, ch, m in make_reader(f).iter_messages(log_time_order=False)]
    s = ReadSummary()
    got = [(m.topic, m.data["i"]) for m in read_log(path, summary=s)]
    assert got == ref
    assert list(s.message_counts) == list(dict.fromkeys(t for t, _ in ref))
    assert len(s.message_counts) > min(n_channels, 20) // 2
