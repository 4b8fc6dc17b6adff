"""The fast audit (a chunk's messages a topic at a time, ``testbench.audit.batch``; struct +
CRC for MAVLink frames, orjson) reports exactly what the reference (message by message through
``_Pass.feed``, pymavlink on every frame, the standard library's json) reports, on the logs
of real runs of shipped scenarios: a MAVLink lockstep run, a lossy one, a signed one, a CAN
one and a realtime one, and on a synthetic log with many corrupted frames."""

from __future__ import annotations

import binascii
import json
import random
import subprocess
import sys
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import common as mav

from hil.transports.mavlink.audit import MavlinkDetector, crc_mcrf4xx
from testbench.audit.core import audit_log
from testbench.log.reader import iter_raw
from tests.testbench.audit_synth import Impair, SynthConfig, write_log

ROOT = Path(__file__).parents[2]
KEY = bytes(range(32))

# name -> (scenario, {text: replacement}); durations cut to keep the suite light
RUNS = {
    "case1": ("hovercraft_case1.toml", {"duration = 60.0": "duration = 20.0"}),
    "loss": ("faults/hovercraft_loss.toml", {}),
    "signed": ("hovercraft_case1.toml", {
        "duration = 60.0": "duration = 10.0",
        'address = "udp:127.0.0.1:0"': 'address = "udp:127.0.0.1:0"\n'
                                      'signing_key = "mavlink.key"'}),
    "can": ("rov/rov_docking_nmpc.toml", {"duration = 60.0": "duration = 8.0"}),
    "realtime": ("hovercraft_case1.toml", {"duration = 60.0": "duration = 4.0",
                                           'clock = "lockstep"': 'clock = "realtime"'}),
}


def _run(tmp: Path, name: str) -> Path:
    scen, edits = RUNS[name]
    src = ROOT / "scenarios" / scen
    text = src.read_text()
    for old, new in edits.items():
        assert old in text, (scen, old)
        text = text.replace(old, new)
    text = text.replace('"../../fmus', f'"{ROOT}/fmus').replace('"../fmus', f'"{ROOT}/fmus')
    (tmp / "mavlink.key").write_bytes(KEY)
    path = tmp / f"{name}.toml"
    path.write_text(text)
    out = subprocess.run([sys.executable, "-m", "testbench.cli", "run", str(path), "--out",
                          str(tmp / name)], cwd=ROOT, capture_output=True, text=True,
                         timeout=600)
    log = tmp / name / "log.mcap"
    assert log.is_file(), out.stdout + out.stderr
    return log


@pytest.fixture(scope="module")
def logs(tmp_path_factory) -> dict[str, Path]:
    tmp = tmp_path_factory.mktemp("audit-fast")
    found = {name: _run(tmp, name) for name in RUNS}
    imp = Impair(loss=0.02, dup=0.01, reorder=0.01, corrupt=0.05)
    found["synthetic"] = tmp / "synth.mcap"
    write_log(found["synthetic"], SynthConfig(duration=30.0, seed=11, to_controller=imp,
                                              to_plant=imp, failsafe_after=0.5))
    return found


def _frames(log: Path) -> list[tuple[str, float, bytes]]:
    out = []
    for topic, _, _, data in iter_raw(log):
        if topic.startswith("/link/"):
            d = json.loads(data)
            if d.get("raw") and d.get("deliver_t") is not None:
                out.append((topic, d["deliver_t"], binascii.a2b_base64(d["raw"])))
    return out


@pytest.mark.parametrize("name", [*RUNS, "synthetic"])
def test_fast_audit_reports_what_the_reference_reports(logs, name) -> None:
    fast = audit_log(logs[name]).report
    ref = audit_log(logs[name], reference=True).report
    assert json.dumps(fast, sort_keys=True) == json.dumps(ref, sort_keys=True)
    link = next(iter(fast["link"].values()))
    assert link["received"] > 0
    if name == "signed":
        assert link["signed"] == link["received"]
    if name == "synthetic":
        assert link["corrupted"] > 0  # the pymavlink way was taken too


@pytest.mark.parametrize("name", ["case1", "loss", "signed", "synthetic"])
def test_every_frame_reads_the_same_both_ways(logs, name) -> None:
    fast: dict[str, MavlinkDetector] = {}
    ref: dict[str, MavlinkDetector] = {}
    marks = 0
    for topic, t, raw in _frames(logs[name]):
        a = fast.setdefault(topic, MavlinkDetector())
        b = ref.setdefault(topic, MavlinkDetector(fast=False))
        got = a.feed(t, raw)
        assert got == b.feed(t, raw), raw.hex()
        marks += got is not None
    assert marks > 0
    assert {k: d.report() for k, d in fast.items()} == {k: d.report() for k, d in ref.items()}


def test_the_crc_is_pymavlinks_on_every_frame(logs) -> None:
    rng = random.Random(5)
    blobs = [raw for name in ("case1", "signed", "synthetic") for _, _, raw in _frames(logs[name])]
    blobs += [rng.randbytes(rng.randrange(0, 300)) for _ in range(2000)]
    assert len(blobs) > 2000
    for b in blobs:
        assert crc_mcrf4xx(b) == mav.x25crc(b).crc == mav._x25crc_slow(b).crc, b.hex()
        cut = len(b) // 3  # accumulated in two parts, as pymavlink's accumulate does
        assert crc_mcrf4xx(b[cut:], crc_mcrf4xx(b[:cut])) == mav.x25crc(b).crc


def test_a_topic_on_two_channels_is_counted_on_both(tmp_path) -> None:
    """One topic under two schema names (a log that merged two writers' versions): the
    fast pass takes a topic's column from every channel of that name, as the reference."""
    import orjson
    from mcap.writer import CompressionType, Writer

    path = tmp_path / "two_schemas.mcap"
    with open(path, "wb") as f:
        w = Writer(f, chunk_size=4096, compression=CompressionType.ZSTD)
        w.start()
        chans = [w.register_channel("/controller/telemetry", "json",
                                    w.register_schema(name, "jsonschema", b"{}"))
                 for name in ("telemetry", "telemetry_v2")]
        for i in range(400):
            data = orjson.dumps({"t": i * 0.1, "sample_t": i * 0.1, "name": "solve_ms",
                                 "value": 1.0 + i})
            w.add_message(chans[i % 2], log_time=i * 10**8, publish_time=i, data=data,
                          sequence=i)
        w.finish()
    fast, ref = audit_log(path).report, audit_log(path, reference=True).report
    assert fast["channels"]["/controller/telemetry"]["count"] == 400
    assert fast == ref


def test_link_records_that_are_not_what_a_writer_makes_are_counted_not_raised(tmp_path) -> None:
    """Another writer's or a damaged log: JSON that is not an object is undecodable, a
    message type that is not a name is '?', a delivery time that is not a number is no
    delivery; both passes say so alike and neither raises."""
    import orjson
    from mcap.writer import CompressionType, Writer

    path = tmp_path / "odd_links.mcap"
    odd = [b"[1,2]", b"3", b'"x"',
           orjson.dumps({"msg_type": [1], "fate": "delivered", "deliver_t": 1.0}),
           orjson.dumps({"msg_type": "HEARTBEAT", "fate": "delivered", "deliver_t": "soon"})]
    with open(path, "wb") as f:
        w = Writer(f, chunk_size=4096, compression=CompressionType.ZSTD)
        w.start()
        link = w.register_channel("/link/mavlink/to_controller", "json",
                                  w.register_schema("link_frame", "jsonschema", b"{}"))
        tel = w.register_channel("/controller/telemetry", "json",
                                 w.register_schema("telemetry", "jsonschema", b"{}"))
        for i in range(200):
            data = orjson.dumps({"t": i * 0.1, "msg_type": "HEARTBEAT", "fate": "delivered",
                                 "deliver_t": i * 0.1, "send_t": i * 0.1, "raw": ""})
            if i % 40 == 7:
                data = odd[i // 40]
            w.add_message(link, log_time=i * 10**8, publish_time=i, data=data, sequence=2 * i)
            t = b"[0]" if i == 5 else orjson.dumps({"t": i * 0.1, "sample_t": i * 0.1,
                                                   "name": "solve_ms", "value": 1.0})
            w.add_message(tel, log_time=i * 10**8, publish_time=i, data=t, sequence=2 * i + 1)
        w.finish()
    fast, ref = audit_log(path).report, audit_log(path, reference=True).report
    assert json.dumps(fast, sort_keys=True) == json.dumps(ref, sort_keys=True)
    assert fast["log"]["undecodable_json"] == 4  # three link payloads, one telemetry
    link = fast["link"]["/link/mavlink/to_controller"]
    assert link["received"] == 196
    assert link["msg_types"]["?"]["count"] == 1 and link["msg_types"]["HEARTBEAT"]["count"] == 195
    assert link["records_without_delivery"] == 1


def test_directions_with_nothing_delivered_report_as_the_reference(tmp_path) -> None:
    """The fast pass makes a direction's type and sample tables at its first record (the
    reference at its first delivered one) and holds times until a chunk ends: a direction
    whose every frame was dropped, one whose frames carry no sample mark, and frames spread
    over many small chunks report alike both ways."""
    import orjson
    from mcap.writer import CompressionType, Writer

    path = tmp_path / "undelivered.mcap"
    with open(path, "wb") as f:
        w = Writer(f, chunk_size=512, compression=CompressionType.ZSTD)
        w.start(library="hilbench; test")
        schema = w.register_schema("link_frame", "jsonschema", b"{}")
        up = w.register_channel("/link/mavlink/to_controller", "json", schema)
        down = w.register_channel("/link/mavlink/to_plant", "json", schema)
        for i in range(300):
            t = i * 0.01
            w.add_message(up, log_time=i * 10**7, publish_time=2 * i, sequence=2 * i,
                          data=orjson.dumps({"msg_type": ["HEARTBEAT", "ODOMETRY"][i % 2],
                                             "fate": "delivered", "deliver_t": t,
                                             "send_t": t, "raw": ""}))
            w.add_message(down, log_time=i * 10**7, publish_time=2 * i + 1,
                          sequence=2 * i + 1,
                          data=orjson.dumps({"msg_type": "HEARTBEAT", "fate": "dropped",
                                             "deliver_t": None, "send_t": t, "raw": ""}))
        w.finish()
    fast, ref = audit_log(path), audit_log(path, reference=True)
    assert json.dumps(fast.report, sort_keys=True) == json.dumps(ref.report, sort_keys=True)
    assert fast.report["log"]["chunks"] > 20
    up_rep = fast.report["link"]["/link/mavlink/to_controller"]
    assert up_rep["msg_types"]["ODOMETRY"]["count"] == 150 and "sample_age_ms" not in up_rep
    assert fast.report["link"]["/link/mavlink/to_plant"]["records_without_delivery"] == 300
    assert sorted(fast.series["jitter"]) == sorted(ref.series["jitter"])
