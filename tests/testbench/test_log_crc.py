"""The reader's CRC (``walker._crc32``: fastcrc's CRC-32/ISO-HDLC when installed) is zlib's,
and a chunk or attachment whose bytes no longer match their CRC is still skipped with a note."""

from __future__ import annotations

import random
import zlib
from pathlib import Path

import pytest

from testbench.log import walker
from testbench.log.reader import ReadSummary, read_attachments, read_log
from testbench.log.writer import RunLogWriter


@pytest.mark.parametrize("seed", range(5))
def test_the_crc_is_zlibs(seed: int) -> None:
    rng = random.Random(seed)
    for n in [0, 1, 7, 8, 15, 16, 63, 64, 65, 4095, 4096, 100_003]:
        data = rng.randbytes(n)
        assert walker._crc32(data) == zlib.crc32(data)
        assert walker._crc32(memoryview(data)[1:]) == zlib.crc32(data[1:])


def _log(path: Path) -> None:
    w = RunLogWriter(path, chunk_size=4096, compression="none", background_flush=False,
                     wall_t0=0.0)
    ch = w.channel("/t", "s", {"type": "object"})
    for i in range(600):
        w.write(ch, i * 0.01, {"i": i, "text": "abcdefgh"})
    w.attach("a.txt", b"attached bytes " * 20, "text/plain")
    w.close()


def test_a_changed_byte_under_a_crc_is_skipped(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    _log(path)
    data = bytearray(path.read_bytes())
    at = data.find(b'"i":300')  # inside an uncompressed chunk: its CRC no longer matches
    data[at + 5] = ord("7")
    att = data.find(b"attached bytes ")
    data[att] = ord("A")  # the attachment's CRC no longer matches either
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    s = ReadSummary()
    got = [m.data["i"] for m in read_log(bad, summary=s)]
    assert 0 < len(got) < 600 and 300 not in got and got == sorted(got)
    assert any("chunk CRC mismatch" in n for n in s.skipped), s.skipped
    assert "a.txt" in read_attachments(path) and "a.txt" not in read_attachments(bad)
