"""`hilbench export` on real runs, read back with the real third-party readers: pyarrow and
pandas (Parquet, CSV), pymavlink's mavutil (.tlog), python-can's LogReader (.asc, .blf)."""

from __future__ import annotations

import base64
import csv
import struct
from collections import Counter
from pathlib import Path

import can
import pyarrow.parquet as pq
import pytest
from pymavlink import mavutil

from testbench.export.tables import topic_frame, topic_table
from testbench.log.reader import read_log, scan_log

from .conftest import hilbench


def _links(log: Path) -> list:
    return [m for m in read_log(log) if m.topic.startswith("/link/")]


def test_parquet_one_table_per_topic_signals_as_columns(mavlink_run, tmp_path) -> None:
    log = mavlink_run / "log.mcap"
    p = hilbench("export", str(log), "--to", "parquet", "--out", str(tmp_path))
    assert p.returncode == 0, p.stderr
    counts = scan_log(log).message_counts
    files = {f.name for f in tmp_path.iterdir()}
    assert "plant.state.parquet" in files and "link.mav0.to_plant.parquet" in files
    state = pq.read_table(tmp_path / "plant.state.parquet")
    assert state.num_rows == counts["/plant/state"]
    assert {"log_time_s", "t", "wall_s", "x", "y", "psi", "u", "v", "r"} <= set(
        state.column_names)
    msgs = list(read_log(log, ["/plant/state"]))
    assert state.column("x").to_pylist() == [m.data["signals"]["x"] for m in msgs]
    frames = pq.read_table(tmp_path / "link.mav0.to_plant.parquet")
    assert frames.num_rows == counts["/link/mav0/to_plant"]
    first = next(iter(read_log(log, ["/link/mav0/to_plant"])))
    assert frames.column("raw")[0].as_py() == base64.b64decode(first.data["raw"])
    assert "fields.type" in frames.column_names  # nested fields flattened with dots
    meta = state.schema.metadata
    assert meta[b"hilbench.topic"] == b"/plant/state"
    assert meta[b"hilbench.run.scenario"] == b"hovercraft-case1"
    events = pq.read_table(tmp_path / "events.parquet")
    assert "details.pid" in events.column_names and "timestamp.sec" in events.column_names


def test_telemetry_is_wide_one_row_per_sample(mavlink_run, tmp_path) -> None:
    log = mavlink_run / "log.mcap"
    long = topic_table(log, "/controller/telemetry", pivot=False)
    wide = topic_table(log, "/controller/telemetry")
    names = set(long.column("name").to_pylist())
    assert names and names <= set(wide.column_names)
    assert wide.num_rows * len(names) == long.num_rows  # every name once per sample
    solve = [v for n, v in zip(long.column("name").to_pylist(), long.column("value").to_pylist(),
                               strict=True) if n == "solve_ms"]
    assert wide.column("solve_ms").to_pylist() == solve


def test_csv_reads_back_with_the_csv_module_and_pandas(mavlink_run, tmp_path) -> None:
    log = mavlink_run / "log.mcap"
    p = hilbench("export", str(log), "--to", "csv", "--topics", "/plant/*", "--out",
                 str(tmp_path))
    assert p.returncode == 0, p.stderr
    assert {f.name for f in tmp_path.iterdir()} == {"plant.state.csv", "plant.inputs.csv"}
    with open(tmp_path / "plant.inputs.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    msgs = list(read_log(log, ["/plant/inputs"]))
    assert len(rows) == len(msgs)
    assert float(rows[-1]["tau_u"]) == pytest.approx(msgs[-1].data["signals"]["tau_u"])
    pd = pytest.importorskip("pandas")
    df = pd.read_csv(tmp_path / "plant.state.csv")
    assert list(df.columns[:3]) == ["log_time_s", "t", "wall_s"] and len(df) > 100


def test_dataframe_api(mavlink_run) -> None:
    pytest.importorskip("pandas")
    df = topic_frame(mavlink_run / "log.mcap", "/plant/state")
    assert type(df).__module__.startswith("pandas") and {"x", "y", "psi"} <= set(df.columns)
    assert df["t"].iloc[-1] == pytest.approx(2.0)
    with pytest.raises(KeyError):
        topic_table(mavlink_run / "log.mcap", "/no/such")


def test_dataframe_api_polars(mavlink_run) -> None:
    """polars is optional: a DataFrame where it is installed, else an ImportError that says
    what to do (pyarrow's Table needs neither)."""
    try:
        import polars  # noqa: F401
    except ImportError:
        with pytest.raises(ImportError, match="needs polars; topic_table gives"):
            topic_frame(mavlink_run / "log.mcap", "/plant/inputs", "polars")
        return
    df = topic_frame(mavlink_run / "log.mcap", "/plant/inputs", "polars")
    assert type(df).__module__.startswith("polars") and "tau_u" in df.columns


def test_tlog_reads_back_in_mavutil_every_frame_with_its_time(mavlink_run, tmp_path) -> None:
    log = mavlink_run / "log.mcap"
    p = hilbench("export", str(log), "--to", "tlog", "--out", str(tmp_path))
    assert p.returncode == 0, p.stderr
    links = _links(log)
    assert all(m.data["fate"] == "delivered" for m in links)  # a clean run
    conn = mavutil.mavlink_connection(str(tmp_path / "log.tlog"))
    got = []
    while (msg := conn.recv_match()) is not None:
        if msg.get_type() != "BAD_DATA":
            got.append((msg.get_type(), msg._timestamp))
    assert len(got) == len(links)
    assert Counter(t for t, _ in got) == Counter(m.data["msg_type"] for m in links)
    t0 = got[0][1]
    sim = sorted(m.log_time_s for m in links)
    assert [round(ts - t0, 6) for _, ts in got] == [round(s - sim[0], 6) for s in sim]
    assert t0 > 1.6e9  # dated the day the run ran, not 1970


@pytest.mark.parametrize("fmt", ["asc", "blf"])
def test_can_frames_read_back_in_python_can(can_run, tmp_path, fmt) -> None:
    log = can_run / "log.mcap"
    p = hilbench("export", str(log), "--to", fmt, "--out", str(tmp_path))
    assert p.returncode == 0, p.stderr
    links = sorted(_links(log), key=lambda m: m.log_time_ns)
    back = list(can.LogReader(str(tmp_path / f"log.{fmt}")))
    assert len(back) == len(links) > 1000
    assert Counter(m.arbitration_id for m in back) == Counter(m.data["msg_id"] for m in links)
    assert Counter(bytes(m.data) for m in back) == Counter(
        base64.b64decode(m.data["raw"]) for m in links)
    rx = sum(1 for m in links if m.data["direction"] == "to_plant")
    assert sum(1 for m in back if m.is_rx) == rx  # the plant's view, as can.log
    span = back[-1].timestamp - back[0].timestamp
    assert span == pytest.approx(links[-1].log_time_s - links[0].log_time_s, abs=1e-3)


def _rechunked(src: Path, dest: Path, chunk_size: int = 32 * 1024) -> None:
    """`src` rewritten in small chunks: where a run's chunks end depends on the wall clock
    (the writer flushes every 0.25 s), so a cut at a fixed fraction of the run's own file
    may land inside its only chunk of state; this one has many."""
    from mcap.reader import make_reader
    from mcap.writer import Writer

    with src.open("rb") as f_in, dest.open("wb") as f_out:
        reader, writer = make_reader(f_in), Writer(f_out, chunk_size=chunk_size)
        header = reader.get_header()
        writer.start(header.profile, header.library)
        for m in reader.iter_metadata():  # first, as the run writes them
            writer.add_metadata(m.name, m.metadata)
        for a in reader.iter_attachments():
            writer.add_attachment(a.create_time, a.log_time, a.name, a.media_type, a.data)
        schemas: dict[int, int] = {}
        channels: dict[int, int] = {}
        for schema, channel, msg in reader.iter_messages(log_time_order=False):
            if channel.id not in channels:
                if schema is not None and schema.id not in schemas:
                    schemas[schema.id] = writer.register_schema(schema.name, schema.encoding,
                                                                schema.data)
                channels[channel.id] = writer.register_channel(
                    channel.topic, channel.message_encoding,
                    schemas.get(channel.schema_id, 0), channel.metadata)
            writer.add_message(channels[channel.id], msg.log_time, msg.data, msg.publish_time,
                               msg.sequence)
        writer.finish()


def test_a_truncated_log_exports_what_is_intact(mavlink_run, tmp_path) -> None:
    _rechunked(mavlink_run / "log.mcap", tmp_path / "small_chunks.mcap")
    data = (tmp_path / "small_chunks.mcap").read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) * 2 // 3])
    p = hilbench("export", str(cut), "--to", "parquet", "--out", str(tmp_path / "x"))
    assert p.returncode == 0, p.stderr
    assert "truncated" in p.stderr and "Traceback" not in p.stderr
    rows = pq.read_table(tmp_path / "x" / "plant.state.parquet").num_rows
    assert 0 < rows < scan_log(mavlink_run / "log.mcap").message_counts["/plant/state"]
    p = hilbench("export", str(cut), "--to", "tlog", "--out", str(tmp_path / "y"))
    assert p.returncode == 0 and "truncated" in p.stderr


def _chunks(data: bytes) -> list[tuple[int, int]]:
    """(start, end) of each top-level Chunk record (opcode 0x06) of an MCAP file."""
    out, pos = [], 8
    while pos + 9 <= len(data):
        op, length = struct.unpack_from("<BQ", data, pos)
        if op == 0x06:
            out.append((pos, pos + 9 + length))
        if op == 0x02:  # Footer
            break
        pos += 9 + length
    return out


def test_a_damaged_chunk_is_skipped_and_said(can_run, tmp_path) -> None:
    data = bytearray((can_run / "log.mcap").read_bytes())
    chunks = _chunks(bytes(data))
    assert len(chunks) >= 3
    start, end = chunks[len(chunks) // 2]
    data[(start + end) // 2] ^= 0x5A  # the chunk's CRC no longer matches
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    p = hilbench("export", str(bad), "--to", "asc", "--out", str(tmp_path))
    assert p.returncode == 0, p.stderr
    assert "skipped" in p.stderr and "Traceback" not in p.stderr
    assert 0 < len(list(can.LogReader(str(tmp_path / "bad.asc")))) < len(_links(
        can_run / "log.mcap"))


@pytest.mark.parametrize(("args", "needle"), [
    (["--to", "parqet"], "did you mean parquet"),
    (["--to", "csv", "--topics", "/plant/stat"], "did you mean /plant/state"),
    (["--to", "asc"], "this is a mavlink run; its transport writes tlog"),
    (["--to", "tlog", "--fates", "lost"], "expected one of sent, delivered"),
    (["--to", "tlog", "--topics", "/plant/state"], "no such link topic"),
])
def test_bad_requests_are_one_line_and_exit_2(mavlink_run, tmp_path, args, needle) -> None:
    p = hilbench("export", str(mavlink_run / "log.mcap"), *args, "--out", str(tmp_path))
    assert p.returncode == 2, p.stdout + p.stderr
    assert needle in p.stderr and len(p.stderr.strip().splitlines()) == 1


def test_missing_or_non_mcap_file_exit_2(tmp_path) -> None:
    p = hilbench("export", str(tmp_path / "none.mcap"), "--to", "csv")
    assert p.returncode == 2 and "no such file" in p.stderr
    (tmp_path / "x.mcap").write_text("not a log")
    p = hilbench("export", str(tmp_path / "x.mcap"), "--to", "csv")
    assert p.returncode == 2 and "not an MCAP log" in p.stderr


def test_lossy_run_tlog_keeps_what_arrived_unless_told(tmp_path) -> None:
    """Dropped copies never reached a receiver: left out (and counted) by default, written
    at their send time with --fates."""
    from .conftest import SCEN, run, short_scenario

    r = run(short_scenario(SCEN / "faults" / "hovercraft_loss.toml", tmp_path / "l.toml", 3.0),
            tmp_path / "run")
    links = _links(r / "log.mcap")
    fates = Counter(m.data["fate"] for m in links)
    assert fates["dropped"] > 0
    p = hilbench("export", str(r / "log.mcap"), "--to", "tlog", "--out", str(tmp_path / "a"))
    assert p.returncode == 0 and f"left out: {fates['dropped']} dropped" in p.stdout

    def frames(path: Path) -> int:
        conn, n = mavutil.mavlink_connection(str(path)), 0
        while (msg := conn.recv_match()) is not None:
            n += msg.get_type() != "BAD_DATA"
        return n

    assert frames(tmp_path / "a" / "log.tlog") == len(links) - fates["dropped"]
    p = hilbench("export", str(r / "log.mcap"), "--to", "tlog", "--out", str(tmp_path / "b"),
                 "--fates", *fates)
    assert p.returncode == 0 and "left out" not in p.stdout
    assert frames(tmp_path / "b" / "log.tlog") == len(links)
