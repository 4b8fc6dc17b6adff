"""``read_log`` decodes a messages-only chunk's payloads a few at a time in place (one orjson
call per array of them, ``reader._texts``): it must read exactly what decoding each payload
alone reads, also with odd payloads among plain ones (another writer's NaN, broken JSON,
halves of a string that would join into one, a payload that is not one object)."""

from __future__ import annotations

import json
import random
from pathlib import Path

import orjson
import pytest
from mcap.writer import CompressionType, Writer

from testbench.log.reader import (
    OUR_LIBRARY,
    ReadSummary,
    _texts,
    iter_raw,
    raw_batches,
    read_log,
)
from testbench.log.writer import LIBRARY

ODD = [b'{"a":NaN}', b'{"a":1', b'{"a":"x', b'"}', b'{"a":1} ', b" {}", b"[1,2]", b"{}",
       b'{"a":1},{"b":2}', b'{"a":[{}', b'{}]}', b'{"a":{"b":[1,{"c":"\\u00e9\\n"}]}}',
       b'{"big":123456789012345678901234567890}', b'{"a":1}{"b":2}', b'{"a":"\xff"}', b"",
       b'{"a":true,"a":false}']


def _write(path: Path, payloads: list[bytes], library: str = LIBRARY) -> None:
    with open(path, "wb") as f:
        w = Writer(f, chunk_size=16384, compression=CompressionType.ZSTD)
        w.start(library=library)
        sid = w.register_schema("s", "jsonschema", b"{}")
        cids = [w.register_channel(f"/t{i}", "json", sid) for i in range(3)]
        for i, data in enumerate(payloads):
            w.add_message(cids[i % 3], log_time=i * 1000, publish_time=i, data=data, sequence=i)
        w.finish()


def _alone(path: Path) -> tuple[list[tuple], dict[str, int], int]:
    """Each payload decoded alone: orjson, else the standard library, else skipped (and
    not counted); returns the messages, the counts per topic, how many were skipped."""
    s = ReadSummary()
    out, skipped = [], 0
    for topic, log_ns, pub_ns, data in iter_raw(path, summary=s):
        try:
            d = orjson.loads(data)
        except ValueError:
            try:
                d = json.loads(data)
            except ValueError:
                skipped += 1
                s.message_counts[topic] -= 1
                continue
        out.append((topic, log_ns / 1e9, pub_ns, d, log_ns))
    return out, s.message_counts, skipped


@pytest.mark.parametrize("seed", range(12))
def test_in_place_reads_what_each_payload_alone_reads(tmp_path: Path, seed: int) -> None:
    rng = random.Random(seed)
    payloads = [orjson.dumps({"k": i, "t": i * 0.005, "v": [rng.random(), None, "s"],
                              "o": {"x": rng.gauss(0, 1)}}) for i in range(1500)]
    for _ in range(seed % 4):  # seed % 4 == 0: plain payloads only
        i = rng.randrange(len(payloads))
        payloads[i:i + 1] = [rng.choice(ODD) for _ in range(rng.randrange(1, 3))]
    path = tmp_path / "log.mcap"
    _write(path, payloads)
    s = ReadSummary()
    got = [(m.topic, m.log_time_s, m.publish_time_ns, m.data, m.log_time_ns)
           for m in read_log(path, summary=s)]
    want, counts, skipped = _alone(path)
    assert repr(got) == repr(want)  # repr: NaN equal to NaN, ints apart from floats
    assert s.message_counts == counts and len(s.skipped) == skipped
    assert sum(_texts(b) is not None for b in raw_batches(path)) >= 5  # the path is taken


def test_halves_of_a_string_are_not_joined(tmp_path: Path) -> None:
    """Two payloads that are each broken but one string when joined by a comma: each
    stays undecodable (the newline between them is invalid inside a string)."""
    payloads = [b'{"k":%d}' % i for i in range(600)]
    payloads[300:302] = [b'{"a":"x', b'y"}']
    path = tmp_path / "log.mcap"
    _write(path, payloads)
    s = ReadSummary()
    got = [m.data for m in read_log(path, summary=s)]
    assert len(got) == 598 and {"a": "x,y"} not in got
    assert len(s.skipped) == 2


def test_another_writers_log_is_decoded_a_payload_at_a_time(tmp_path: Path) -> None:
    """Payloads that are each broken JSON but join into valid JSON with the count right
    (found in review): in a log another library wrote, each is skipped as it reads alone,
    none turns into messages under the wrong sequence numbers."""
    assert LIBRARY.startswith(OUR_LIBRARY)
    payloads = [b'{"k":%d}' % i for i in range(3000)]
    payloads[2010:2013] = [b'{"a":1},{"b":2}', b'{"a":[{}', b'{}]}']
    path = tmp_path / "foreign.mcap"
    _write(path, payloads, library="another writer 1.0")
    s = ReadSummary()
    got = [(m.sequence, m.data) for m in read_log(path, summary=s)]
    assert len(got) == 2997 and len(s.skipped) == 3
    assert got == [(i, {"k": i}) for i in range(3000) if not 2010 <= i < 2013]
