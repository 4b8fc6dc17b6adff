"""The run log's fast message path against the mcap library's: the same file, byte for byte,
and the same content for every reader (mcap's, the tolerant one, recover)."""

from __future__ import annotations

import json
import math
import random
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader

from testbench.log import schemas as S
from testbench.log import writer as writer_mod
from testbench.log.reader import ReadSummary, iter_raw, read_log
from testbench.log.recover import recover_log
from testbench.log.writer import RunLogWriter

START_NS = 1_700_000_000_000_000_000


def _messages(seed: int, n: int) -> list[tuple[str, float, dict, float | None]]:
    """(topic, log time, message, wall_s or None) of a seeded mix of topics, with times that
    go back now and then (a late frame), NaN, numpy values and messages that bring wall_s."""
    rng = random.Random(seed)
    out: list[tuple[str, float, dict, float | None]] = []
    for i in range(n):
        t = i * 0.005 - (0.002 if rng.random() < 0.05 else 0.0)
        kind = rng.randrange(4)
        if kind == 0:
            out.append((S.TOPIC_PLANT_STATE, t, {"t": t, "signals": {
                "x": rng.uniform(-5, 5), "y": rng.gauss(0, 1), "psi": float("nan")
                if rng.random() < 0.02 else rng.uniform(-3, 3)}}, i * 1e-4))
        elif kind == 1:
            out.append((S.TOPIC_STEP_TIMING, t, {"k": i, "t": t, "step_wall_ms": rng.random(),
                                                 "overrun": False, "lateness_ms": 0.0}, None))
        elif kind == 2:
            out.append((S.TOPIC_CONTROLLER_TELEMETRY, t, {
                "t": t, "sample_t": t, "name": "solve_ms",
                "value": np.float64(rng.random())}, i * 1e-4))
        else:
            out.append((S.TOPIC_EVENTS, t, {"t": t, "kind": "x", "wall_s": 0.5,
                                            "details": {"a": [1, 2, np.arange(3)]}}, None))
    return out


def _write(path: Path, msgs: list, fast: bool, chunk_size: int, flush_every: int) -> None:
    w = RunLogWriter(path, flush_period_s=1e9, chunk_size=chunk_size, background_flush=False,
                     wall_t0=0.0, start_unix_ns=START_NS, fast=fast)
    try:
        assert (w._fast is not None) == fast
        topics = sorted({m[0] for m in msgs})
        ch = {t: w.channel(t, f"schema{t}", {"type": "object"}) for t in topics}
        for i, (topic, t, msg, wall) in enumerate(msgs):
            w.write(ch[topic], t, msg, wall_s=wall if wall is not None else i * 1e-4)
            if flush_every and i % flush_every == flush_every - 1:
                w.flush()
    finally:
        w.close()


@pytest.mark.parametrize(("chunk_size", "flush_every"), [(1 << 20, 97), (4096, 0), (300, 13)])
def test_fast_path_writes_the_library_bytes(tmp_path: Path, chunk_size: int,
                                            flush_every: int) -> None:
    msgs = _messages(seed=chunk_size + flush_every, n=2000)
    _write(tmp_path / "fast.mcap", msgs, True, chunk_size, flush_every)
    _write(tmp_path / "lib.mcap", msgs, False, chunk_size, flush_every)
    fast, lib = (tmp_path / "fast.mcap").read_bytes(), (tmp_path / "lib.mcap").read_bytes()
    assert len(fast) == len(lib)
    assert fast == lib


def test_fast_file_reads_back_everywhere(tmp_path: Path) -> None:
    msgs = _messages(seed=5, n=1500)
    path = tmp_path / "fast.mcap"
    _write(path, msgs, True, 2048, 50)
    with open(path, "rb") as f:  # the library's indexed reader: summary, indexes, messages
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None and summary.statistics is not None
        assert summary.statistics.message_count == len(msgs)
        assert summary.statistics.message_start_time == round(min(m[1] for m in msgs) * 1e9)
        by_index = [json.loads(m.data) for _, _, m in reader.iter_messages(log_time_order=False)]
    s = ReadSummary()
    ours = [m.data for m in read_log(path, summary=s)]
    assert s.ok and ours == by_index and len(ours) == len(msgs)
    for (topic, _, msg, wall), got in zip(msgs, ours, strict=True):
        if "wall_s" not in msg:
            assert got["wall_s"] == wall or wall is None
        if topic == S.TOPIC_PLANT_STATE:
            psi = msg["signals"]["psi"]
            assert got["signals"]["psi"] == (None if math.isnan(psi) else psi)
    cut = tmp_path / "cut.mcap"  # a killed run: recover rewrites it, the content stays
    data = path.read_bytes()
    cut.write_bytes(data[: len(data) * 2 // 3])
    report = recover_log(cut)
    assert report.recovered
    got = [m.data for m in read_log(cut)]
    assert 0 < len(got) < len(msgs) and got == ours[: len(got)]
    with open(path, "rb") as f:
        raw = [m.data for _, _, m in make_reader(f).iter_messages(log_time_order=False)]
    assert [d for _, _, _, d in iter_raw(path)] == raw


def test_wall_field_appended_like_a_copied_dict() -> None:
    for msg in ({}, {"a": 1}, {"a": {"b": [1.5, None]}, "c": "é"}):
        want = writer_mod._encode_std({**msg, "wall_s": 0.25})
        assert json.loads(writer_mod._with_wall(msg, 0.25)) == json.loads(want)
        assert list(json.loads(writer_mod._with_wall(msg, 0.25))) == [*msg, "wall_s"]
    # numpy values: the same numbers from both encoders (float32 widened to float64, NaN null)
    vals = {"a": np.float32(0.1), "b": np.float64(0.1), "c": np.arange(3, dtype=np.float32) / 10,
            "d": np.int64(5), "e": [np.float32(1e-3), np.float64("nan")], "f": np.bool_(True),
            3: "int key", "g": b"\x00\x01"}
    assert json.loads(writer_mod.encode_json(vals)) == json.loads(writer_mod._encode_std(vals))
    big = {"n": 1 << 70}  # beyond orjson: the stdlib encoder takes it
    assert json.loads(writer_mod.encode_json(big)) == big


def test_write_fresh_gives_the_bytes_write_gives(tmp_path):
    """The recorder's path (`write_fresh`: wall_s added to the dict) and `write` (wall_s
    spliced onto the encoded message) store the same records, NaN, numpy values, an empty
    message and one orjson refuses (an int beyond 64 bits) included."""
    rng = random.Random(5)
    msgs = [m for m in _messages(11, 400) if "wall_s" not in m[2]]
    msgs += [(S.TOPIC_PLANT_STATE, 1.0, {}, 0.25),
             (S.TOPIC_PLANT_STATE, 1.0, {"big": 1 << 70, "x": rng.random()}, None)]
    files = []
    for fresh in (False, True):
        path = tmp_path / f"{fresh}.mcap"
        w = RunLogWriter(path, flush_period_s=1e9, background_flush=False, wall_t0=0.0,
                         start_unix_ns=START_NS)
        ch = {t: w.channel(t, "s", {"type": "object"}) for t in sorted({m[0] for m in msgs})}
        for i, (topic, t, msg, wall) in enumerate(msgs):
            wall_s = wall if wall is not None else i * 1e-4
            if fresh:
                w.write_fresh(ch[topic], t, dict(msg), wall_s)
            else:
                w.write(ch[topic], t, msg, wall_s)
        w.close()
        files.append(list(iter_raw(path)))
    assert files[0] == files[1] and len(files[0]) == len(msgs)
