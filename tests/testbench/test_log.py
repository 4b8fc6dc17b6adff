"""Run log (MCAP): round trip, truncated and damaged files, SIGKILL crash safety."""

from __future__ import annotations

import base64
import json
import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader

from testbench.log import schemas as S
from testbench.log.reader import ReadSummary, read_attachments, read_log, scan_log
from testbench.log.writer import RunLogWriter

REPO = Path(__file__).resolve().parents[2]
SCENARIO = b'[run]\nname = "demo"\nseed = 7\n'
MODEL_DESCRIPTION = b'<?xml version="1.0"?>\n<fmiModelDescription modelName="hovercraft"/>\n'


def _state(i: int) -> dict:
    t = i * 0.01
    return {"t": t, "signals": {"x": 0.5 * i, "y": -0.25 * i, "psi": 0.01 * i}}


def _frame(i: int, direction: str, rng: random.Random) -> dict:
    raw = bytes(rng.randrange(256) for _ in range(12))
    return {
        "link": "mav0",
        "direction": direction,
        "msg_type": "ODOMETRY",
        "msg_id": 331,
        "seq": i % 256,
        "fate": rng.choice(S.FATES),
        "send_t": i * 0.01,
        "deliver_t": i * 0.01 + 0.003,
        "send_wall_s": i * 0.01,
        "deliver_wall_s": None,
        "raw": base64.b64encode(raw).decode(),
        "fields": {"x": i},
    }


def write_sample_log(
    path: Path, n: int = 300, flush_every: int = 40, compression: str = "zstd"
) -> list[tuple[str, dict]]:
    """Several channels, attachments and metadata; a chunk every ``flush_every`` steps.

    Chunking is driven by explicit flushes (the wall-clock period is set far away) so the
    file layout does not depend on timing. Returns (topic, message) in write order.
    """
    rng = random.Random(1234)
    written: list[tuple[str, dict]] = []
    with RunLogWriter(
        path, flush_period_s=3600.0, compression=compression, background_flush=False
    ) as w:
        w.attach(S.ATTACHMENT_SCENARIO, SCENARIO, "application/toml")
        w.attach(S.ATTACHMENT_MODEL_DESCRIPTION, MODEL_DESCRIPTION, "application/xml")
        w.metadata(S.METADATA_RUN, {"seed": 7, "clock": "lockstep", "hilbench": "0.1.0"})
        ids = {}
        for topic in (
            S.TOPIC_PLANT_STATE,
            S.TOPIC_PLANT_INPUTS,
            S.TOPIC_STEP_TIMING,
            S.link_topic("mav0", "to_controller"),
            S.link_topic("mav0", "to_plant"),
            S.TOPIC_EVENTS,
        ):
            ids[topic] = w.channel(topic, *S.schema_for_topic(topic))
        for i in range(n):
            t = i * 0.01
            wall = 0.001 * i
            msgs = [
                (S.TOPIC_PLANT_STATE, _state(i)),
                (S.TOPIC_PLANT_INPUTS, {"t": t, "signals": {"tau_u": 0.1, "tau_r": -0.1}}),
                (
                    S.TOPIC_STEP_TIMING,
                    {
                        "k": i,
                        "t": t,
                        "wall_s": wall,
                        "step_wall_ms": 0.4,
                        "overrun": i % 17 == 0,
                        "lateness_ms": 0.01,
                    },
                ),
                (S.link_topic("mav0", "to_controller"), _frame(i, "to_controller", rng)),
                (S.link_topic("mav0", "to_plant"), _frame(i, "to_plant", rng)),
            ]
            if i % 50 == 0:
                msgs.append(
                    (
                        S.TOPIC_EVENTS,
                        S.event_message(
                            t,
                            S.LOG_WARNING,
                            "burst loss",
                            "mav0",
                            "fault_start",
                            {"p": 0.5},
                            wall_s=wall,
                        ),
                    )
                )
            for topic, m in msgs:
                w.write(ids[topic], t, m, wall_s=wall)
                written.append((topic, m if "wall_s" in m else {**m, "wall_s": wall}))
            if (i + 1) % flush_every == 0:
                w.flush()
    return written


def _as_pairs(msgs) -> list[tuple[str, dict]]:
    return [(m.topic, m.data) for m in msgs]


@pytest.fixture(scope="module")
def sample(tmp_path_factory) -> tuple[Path, list[tuple[str, dict]]]:
    path = tmp_path_factory.mktemp("log") / "run.mcap"
    return path, write_sample_log(path)


def _chunk_layout(path: Path) -> list[tuple[int, int, int]]:
    """(start, end, message count) of every chunk, from the official reader's summary."""
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    out = []
    for ci in summary.chunk_indexes:
        n = sum(len(v) for v in _message_index_counts(path, ci))
        out.append((ci.chunk_start_offset, ci.chunk_start_offset + ci.chunk_length, n))
    return sorted(out)


def _message_index_counts(path: Path, ci) -> list[list]:
    from mcap.data_stream import ReadDataStream
    from mcap.records import MessageIndex

    counts = []
    with open(path, "rb") as f:
        for off in ci.message_index_offsets.values():
            f.seek(off + 9)
            counts.append(MessageIndex.read(ReadDataStream(f)).records)
    return counts


# -- round trip -----------------------------------------------------------------------------
def test_round_trip_official_reader(sample) -> None:
    path, written = sample
    with open(path, "rb") as f:
        reader = make_reader(f, validate_crcs=True)
        summary = reader.get_summary()
        assert summary is not None and summary.statistics.message_count == len(written)
        assert len(summary.chunk_indexes) >= 7  # indexed when closed normally
        got = [
            (ch.topic, json.loads(m.data), sc.name, sc.encoding, ch.message_encoding)
            for sc, ch, m in reader.iter_messages(log_time_order=False)
        ]
        attachments = {a.name: (a.media_type, a.data) for a in reader.iter_attachments()}
        metadata = {m.name: m.metadata for m in reader.iter_metadata()}
    assert [(t, d) for t, d, *_ in got] == written
    assert {(t, n) for t, _, n, _, _ in got} >= {
        (S.TOPIC_PLANT_STATE, S.SCHEMA_PLANT_STATE),
        (S.TOPIC_EVENTS, "foxglove.Log"),
    }
    assert {e for *_, e, _ in got} == {"jsonschema"} and {e for *_, e in got} == {"json"}
    assert attachments == {
        "scenario.toml": ("application/toml", SCENARIO),
        "modelDescription.xml": ("application/xml", MODEL_DESCRIPTION),
    }
    assert metadata == {"hilbench.run": {"seed": "7", "clock": "lockstep", "hilbench": "0.1.0"}}


def test_round_trip_read_log(sample) -> None:
    path, written = sample
    rs = ReadSummary()
    msgs = list(read_log(path, summary=rs))
    assert _as_pairs(msgs) == written
    assert rs.closed and not rs.truncated and rs.skipped == [] and rs.ok
    assert msgs[0].log_time_s == 0.0 and msgs[-1].log_time_ns == round(299 * 0.01 * 1e9)
    seqs = [m.sequence for m in msgs if m.topic == S.TOPIC_PLANT_STATE]
    assert seqs == list(range(300))  # per-channel sequence numbers
    # publish_time is the wall clock: start + wall_s
    d = [m.publish_time_ns - round(m.data["wall_s"] * 1e9) for m in msgs]
    assert max(d) - min(d) <= 2
    only = list(read_log(path, topics=[S.TOPIC_EVENTS]))
    assert [m.data for m in only] == [m for t, m in written if t == S.TOPIC_EVENTS]
    assert only[0].schema_name == "foxglove.Log"


def test_scan_and_attachments(sample) -> None:
    path, written = sample
    s = scan_log(path)
    expected: dict[str, int] = {}
    for t, _ in written:
        expected[t] = expected.get(t, 0) + 1
    assert s.message_counts == expected and s.closed and not s.truncated and not s.skipped
    assert [(a.name, a.media_type, a.size) for a in s.attachments] == [
        ("scenario.toml", "application/toml", len(SCENARIO)),
        ("modelDescription.xml", "application/xml", len(MODEL_DESCRIPTION)),
    ]
    assert s.metadata["hilbench.run"]["seed"] == "7"
    assert s.channels[S.link_topic("mav0", "to_plant")] == S.SCHEMA_LINK_FRAME
    assert read_attachments(path) == {
        "scenario.toml": SCENARIO,
        "modelDescription.xml": MODEL_DESCRIPTION,
    }


@pytest.mark.parametrize("compression", ["none", "lz4"])
def test_other_compressions(tmp_path: Path, compression: str) -> None:
    path = tmp_path / "c.mcap"
    written = write_sample_log(path, n=60, compression=compression)
    assert _as_pairs(read_log(path)) == written


def test_schemas_are_valid_and_match_messages(sample) -> None:
    jsonschema = pytest.importorskip("jsonschema")
    path, _ = sample
    validators = {}
    for topic in [*S.STANDARD_TOPICS, S.link_topic("x", "to_plant")]:
        name, schema = S.schema_for_topic(topic)
        jsonschema.Draft202012Validator.check_schema(schema)
        validators[name] = jsonschema.Draft202012Validator(schema)
    telemetry = {"t": 1.0, "sample_t": 0.99, "name": "solve_ms", "value": 2.5, "wall_s": 1.0}
    validators[S.SCHEMA_CONTROLLER_TELEMETRY].validate(telemetry)
    n = 0
    for m in read_log(path):
        validators[m.schema_name].validate(m.data)
        n += 1
    assert n > 0
    assert S.parse_link_topic(S.link_topic("mav0", "to_plant")) == ("mav0", "to_plant")
    assert S.parse_link_topic(S.TOPIC_PLANT_STATE) is None
    with pytest.raises(ValueError):
        S.link_topic("a/b", "to_plant")


# -- writer API -----------------------------------------------------------------------------
def test_writer_api(tmp_path: Path) -> None:
    path = tmp_path / "w.mcap"
    w = RunLogWriter(path, background_flush=False)
    schema = S.plant_state_schema()
    a = w.channel("/a", S.SCHEMA_PLANT_STATE, schema)
    assert w.channel("/a", S.SCHEMA_PLANT_STATE, schema) == a
    b = w.channel("/b", S.SCHEMA_PLANT_STATE, schema)
    assert b != a
    with pytest.raises(ValueError):
        w.channel("/a", "other.Name", schema)
    w.write(
        a,
        0.5,
        {
            "t": 0.5,
            "signals": {"x": float("nan"), "y": np.float32(1.5), "z": np.int64(3)},
            "v": np.arange(3),
        },
        wall_s=0.25,
    )
    w.write(b, 0.5, {"t": 0.5, "raw": b"\x01\x02", "signals": {}})
    w.close()
    w.close()  # idempotent
    with pytest.raises(ValueError):
        w.write(a, 1.0, {})
    msgs = list(read_log(path))
    assert msgs[0].data == {
        "t": 0.5,
        "signals": {"x": None, "y": 1.5, "z": 3},
        "v": [0, 1, 2],
        "wall_s": 0.25,
    }
    assert msgs[1].data["raw"] == base64.b64encode(b"\x01\x02").decode()
    assert msgs[1].sequence == 0 and msgs[0].log_time_ns == 500_000_000


def test_background_flush_while_idle(tmp_path: Path) -> None:
    """Messages reach the file within the period even when no further write comes."""
    path = tmp_path / "idle.mcap"
    with RunLogWriter(path, flush_period_s=0.05) as w:
        c = w.channel(S.TOPIC_PLANT_STATE, *S.schema_for_topic(S.TOPIC_PLANT_STATE))
        for i in range(10):
            w.write(c, i * 0.01, _state(i))
        deadline = time.monotonic() + 10.0  # generous: a loaded machine may be slow
        while (n := len(list(read_log(path)))) < 10 and time.monotonic() < deadline:
            time.sleep(0.02)
        assert n == 10  # without the flusher thread nothing is on disk before close
    assert len(list(read_log(path))) == 10


def test_caller_flushes_when_it_chooses_and_write_does_not(tmp_path: Path) -> None:
    """A realtime loop flushes between steps (caller_flushes): write() leaves the chunk open
    until the caller flushes; None gives the writer its own period back."""
    path = tmp_path / "caller.mcap"
    with RunLogWriter(path, flush_period_s=0.25, background_flush=False) as w:
        c = w.channel(S.TOPIC_PLANT_STATE, *S.schema_for_topic(S.TOPIC_PLANT_STATE))
        w.caller_flushes(60.0)
        assert not w.flush_due()  # nothing written yet
        for i in range(10):
            w.write(c, i * 0.01, _state(i))
        assert not w.flush_due()  # 60 s have not passed
        assert list(read_log(path)) == []  # still in the open chunk
        w.flush()
        assert [m.data["t"] for m in read_log(path)] == [i * 0.01 for i in range(10)]
        with pytest.raises(ValueError):
            w.caller_flushes(0.0)
        w.caller_flushes(None)
        assert w.flush_period_s == 0.25
    assert len(list(read_log(path))) == 10


# -- truncated files ------------------------------------------------------------------------
def test_truncated_at_many_offsets(sample, tmp_path: Path) -> None:
    path, written = sample
    data = path.read_bytes()
    layout = _chunk_layout(path)
    rng = random.Random(99)
    offsets = {0, 5, 8, 9, 20, len(data) - 1, len(data) - 8}
    for start, end, _ in layout[:4]:
        offsets |= {start, start + 1, start + 9, (start + end) // 2, end - 1, end, end + 5}
    offsets |= {rng.randrange(len(data)) for _ in range(12)}
    offsets = sorted(offsets)
    assert len(offsets) >= 30
    att_end = min(start for start, _, _ in layout)  # attachments precede the first chunk
    prev = 0
    cut_path = tmp_path / "cut.mcap"
    for cut in offsets:
        cut_path.write_bytes(data[:cut])
        rs = ReadSummary()
        got = _as_pairs(read_log(cut_path, summary=rs))
        assert got == written[: len(got)], cut  # a prefix, in order
        expected = sum(n for _, end, n in layout if end <= cut)
        assert len(got) == expected, (cut, rs.skipped)
        assert len(got) >= prev
        prev = len(got)
        assert rs.truncated and not rs.closed and rs.skipped, cut
        assert scan_log(cut_path).message_count == expected
        atts = read_attachments(cut_path)
        if cut >= att_end:
            assert atts == {"scenario.toml": SCENARIO, "modelDescription.xml": MODEL_DESCRIPTION}


# -- damaged files --------------------------------------------------------------------------
def _damage(path: Path, tmp_path: Path, chunk_no: int, how: str) -> tuple[Path, int, int]:
    data = bytearray(path.read_bytes())
    start, end, n = _chunk_layout(path)[chunk_no]
    if how == "flip":  # one byte in the compressed records: CRC or decompression fails
        data[(start + end) // 2] ^= 0x5A
    else:  # garbage over the record header and the chunk's fixed fields
        rng = random.Random(5)
        for k in range(start, start + 48):
            data[k] = rng.randrange(256)
    out = tmp_path / f"damaged_{how}_{chunk_no}.mcap"
    out.write_bytes(bytes(data))
    return out, start, n


@pytest.mark.parametrize("how", ["flip", "garbage"])
@pytest.mark.parametrize("compression", ["zstd", "none"])
def test_corrupt_chunk_is_skipped(tmp_path: Path, how: str, compression: str) -> None:
    path = tmp_path / "run.mcap"
    written = write_sample_log(path, compression=compression)
    layout = _chunk_layout(path)
    bad, start, n_lost = _damage(path, tmp_path, 3, how)
    rs = ReadSummary()
    got = _as_pairs(read_log(bad, summary=rs))
    before = sum(n for _, _, n in layout[:3])
    assert got == written[:before] + written[before + n_lost :]
    assert any(f"byte {start}" in note for note in rs.skipped), rs.skipped
    assert rs.closed  # continued up to the footer
    s = scan_log(bad)
    assert s.message_count == len(written) - n_lost and s.skipped


def test_lost_channel_definitions(tmp_path: Path) -> None:
    """The first chunk holds the Channel records: closed files recover them from the summary,
    killed files report the orphaned messages."""
    path = tmp_path / "run.mcap"
    written = write_sample_log(path, n=120)
    layout = _chunk_layout(path)
    bad, _, n_lost = _damage(path, tmp_path, 0, "flip")
    got = _as_pairs(read_log(bad))
    assert got == written[n_lost:]
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(bad.read_bytes()[: layout[2][1]])
    rs = ReadSummary()
    assert list(read_log(cut, summary=rs)) == []
    assert rs.truncated and any("Channel record" in note for note in rs.skipped)


def test_not_mcap(tmp_path: Path) -> None:
    p = tmp_path / "x.mcap"
    p.write_bytes(b"hello world, not an mcap file")
    rs = ReadSummary()
    assert list(read_log(p, summary=rs)) == [] and rs.skipped
    p.write_bytes(b"")
    assert scan_log(p).truncated


# -- SIGKILL --------------------------------------------------------------------------------
FLUSH_PERIOD_S = 0.1
# a message written this long before the kill must be on disk: the flush period plus 0.6 s for
# scheduling on a loaded 2-core machine (the flusher thread or the next write may run late).
# Still fails a writer that flushes only full chunks: the 2000 messages written before the
# kill (~200 kB) fill no 1 MiB chunk, so nothing would be on disk
KILL_MARGIN_S = 0.6
KILL_AFTER = 2000  # messages written before the kill (as long as it takes the machine)

CHILD = r"""
import sys, time
from pathlib import Path
from testbench.log import schemas as S
from testbench.log.writer import RunLogWriter
w = RunLogWriter(Path(sys.argv[1]), flush_period_s=float(sys.argv[3]))
w.attach(S.ATTACHMENT_SCENARIO, b"[run]\nseed = 7\n", "application/toml")
w.metadata(S.METADATA_RUN, {"seed": "7"})
c = w.channel(S.TOPIC_PLANT_STATE, *S.schema_for_topic(S.TOPIC_PLANT_STATE))
with open(sys.argv[2], "w", buffering=1) as side:
    i = 0
    while True:
        w.write(c, i * 0.001, {"t": i * 0.001, "i": i, "signals": {"x": i * 0.5}})
        side.write(f"{i} {time.monotonic()}\n")  # after the write returned
        i += 1
        time.sleep(0.0005)
"""


def test_sigkill_loses_at_most_the_flush_period(tmp_path: Path) -> None:
    log, side = tmp_path / "killed.mcap", tmp_path / "written.txt"
    env = {**os.environ, "PYTHONPATH": str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    proc = subprocess.Popen(
        [sys.executable, "-c", CHILD, str(log), str(side), str(FLUSH_PERIOD_S)], cwd=REPO, env=env
    )
    try:
        deadline = time.monotonic() + 20.0
        while not (side.exists() and side.stat().st_size > 0):
            assert proc.poll() is None, "writer process died"
            assert time.monotonic() < deadline, "writer process did not start"
            time.sleep(0.01)
        deadline = time.monotonic() + 60.0
        while len(side.read_text().splitlines()) < KILL_AFTER:  # a count, not a time
            assert proc.poll() is None, "writer process died"
            assert time.monotonic() < deadline, "writer process too slow"
            time.sleep(0.01)
        t_kill = time.monotonic()  # CLOCK_MONOTONIC is system-wide: comparable to the child's
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == -signal.SIGKILL
    lines = [ln.split() for ln in side.read_text().splitlines()]
    stamps = [(int(a[0]), float(a[1])) for a in lines if len(a) == 2]
    must_have = [i for i, t in stamps if t < t_kill - FLUSH_PERIOD_S - KILL_MARGIN_S]
    assert len(must_have) > 100  # the test exercised something

    rs = ReadSummary()
    got = [m.data["i"] for m in read_log(log, summary=rs)]
    assert got == list(range(len(got)))  # exactly a prefix
    assert len(got) >= max(must_have) + 1
    assert len(got) <= stamps[-1][0] + 2  # nothing invented
    assert rs.truncated and not rs.closed
    assert read_attachments(log) == {"scenario.toml": b"[run]\nseed = 7\n"}
    assert scan_log(log).metadata == {"hilbench.run": {"seed": "7"}}
