"""The ROV in the real loop over CAN: the FMU, the docking controller process on a
udp_multicast bus, thruster nodes, the impairment layer, the MCAP log and the candump export."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from testbench.log.reader import read_log
from testbench.running.run import run_scenario
from testbench.scenario.schema import load_scenario

from .conftest import ROOT
from .test_closed_loop import _comparable


@pytest.fixture
def rov_scenario(tmp_path):
    def make(name: str = "rov_docking_nmpc", duration: float = 2.0, extra: str = ""):
        text = (ROOT / "scenarios" / "rov" / f"{name}.toml").read_text()
        text = text.replace('"../../fmus', f'"{ROOT}/fmus')
        text = text.replace("duration = 60.0", f"duration = {duration}")
        path = tmp_path / f"{name}-{len(list(tmp_path.glob('*.toml')))}.toml"
        path.write_text(text.replace("[criteria]", extra + "\n[criteria]"))
        return load_scenario(path)

    return make


def test_rov_docks_over_can_and_logs_every_frame(rov_scenario, tmp_path):
    out = tmp_path / "rov"
    r = run_scenario(rov_scenario(), out, say=lambda *_: None).result
    assert r["verdict"] == "pass", r["reasons"]
    assert r["commands"] == r["samples"] == 200
    tr = r["transport"]
    assert tr["kind"] == "can" and tr["bus"]["rejected"] == {}
    assert tr["bus"]["host_local"] and tr["bus"]["address"].startswith("can:udp_multicast:[ff01::")
    # 20 frames of <= 135 bits every 10 ms of simulated time, plus node status: ~28 %
    assert 0.2 < tr["bus"]["bus_load"]["mean_load"] < 0.35
    mse = r["metrics"]["tracking"]["mse"]
    assert set(mse) == {"x", "y", "z", "psi"} and mse["x"] < 1e-4  # against CTRL_REF frames
    topics = {m.topic for m in read_log(out / "log.mcap")}
    assert {"/link/can0/to_controller", "/link/can0/to_plant"} <= topics
    kinds = {m.data["msg_type"] for m in read_log(out / "log.mcap", ["/link/can0/to_plant"])}
    assert {"THR1_CMD", "THR6_CMD", "CTRL_TELEMETRY", "CTRL_REF_XY"} <= kinds
    # the run's candump log, decoded by the cantools command with the shipped DBC
    dbc = ROOT / "fmus" / "rov" / "rov.dbc"
    log = (out / "can.log").read_text()
    decoded = subprocess.run([sys.executable, "-m", "cantools", "decode", "--single-line",
                              str(dbc)], input=log, capture_output=True, text=True, timeout=120)
    assert decoded.returncode == 0, decoded.stderr
    assert decoded.stdout.count("THR1_CMD(") == 200 and "SYNC(" in decoded.stdout


def _no_solve_time(rec: tuple) -> tuple:
    """CTRL_TELEMETRY carries the solve time the controller measured: a wall-clock field."""
    topic, t, text = rec
    d = json.loads(text)
    if d.get("msg_type") == "CTRL_TELEMETRY":
        d["fields"].pop("SolveTime")
        d.pop("raw", None)
    return topic, t, json.dumps(d, sort_keys=True)


def test_rov_lockstep_over_can_is_deterministic(rov_scenario, tmp_path):
    s = rov_scenario(duration=1.0, extra='[link.impair.to_plant]\nloss = 0.05\n'
                                          'jitter = { dist = "uniform", low_ms = 0.0, '
                                          'high_ms = 5.0 }\n')
    logs = []
    for i in range(2):
        run_scenario(s, tmp_path / f"r{i}", say=lambda *_: None)
        logs.append([_no_solve_time(x) for x in _comparable(tmp_path / f"r{i}" / "log.mcap")])
    assert len(logs[0]) > 1000 and logs[0] == logs[1]


def test_degraded_thruster_caps_its_thrust(rov_scenario, tmp_path):
    out = tmp_path / "deg"
    path = rov_scenario("rov_degraded_nmpc", duration=2.0).path
    path.write_text(path.read_text().replace("start = 5.0", "start = 0.5")
                    .replace("scale = 0.5", "scale = 0.05"))  # 25 N: below what it is asked
    r = run_scenario(load_scenario(path), out, say=lambda *_: None).result
    assert r["verdict"] != "error", r["reasons"]
    events = [m.data for m in read_log(out / "log.mcap", ["/events"])]
    start = [e for e in events if e["kind"] == "thruster_fault"]
    assert len(start) == 1 and start[0]["t"] == pytest.approx(0.5)
    assert "thruster 2 degraded" in start[0]["message"]
    status = [m.data["fields"] for m in read_log(out / "log.mcap", ["/link/can0/to_controller"])
              if m.data["msg_type"] == "THR2_STATUS" and m.log_time_s > 1.0]  # lag settled
    assert status and max(abs(f["Thrust"]) for f in status) == pytest.approx(25.0, abs=0.02)


def test_audit_recovers_can_loss_and_corruption_from_counters(rov_scenario, tmp_path):
    """CAN: loss from the counters (SYNC's own, the commands' echo of SYNC), corruption from
    the bus's CRC verdict; both checked against the injector's records."""
    from testbench.audit.core import audit_log

    out = tmp_path / "lossy"
    s = rov_scenario(duration=3.0, extra='[link.impair.to_controller]\nloss = 0.05\n'
                                          '[link.impair.to_plant]\nloss = 0.05\n'
                                          'corrupt = { p = 0.02, bits = 1 }\n')
    r = run_scenario(s, out, say=lambda *_: None).result
    truth: dict = {}
    for m in read_log(out / "log.mcap", ["/link/can0/to_plant", "/link/can0/to_controller"]):
        key = (m.data["direction"], m.data["msg_type"], m.data["fate"])
        truth[key] = truth.get(key, 0) + 1
    timing = r["metrics"]["timing"]
    assert timing["samples"] == 300  # lost SYNCs are samples too: they miss their deadline
    assert timing["deadline_misses"] >= truth.get(("to_controller", "SYNC", "dropped"), 0) > 0
    link = audit_log(out / "log.mcap").report["link"]
    down, up = link["/link/can0/to_controller"], link["/link/can0/to_plant"]
    counted = ("SYNC", "PLANT_HEARTBEAT")  # the plant's frames with a counter of their own
    assert down["lost"] == sum(truth.get(("to_controller", m, "dropped"), 0) for m in counted)
    up_types = {k[1] for k in truth if k[0] == "to_plant"}
    assert up["corrupted"] == sum(truth.get(("to_plant", m, "corrupted"), 0) for m in up_types)
    assert up["corrupted"] == r["transport"]["bus"]["crc_errors"]["to_plant"] > 0
    # per answer stream (counters echoing SYNC), a corrupted frame is lost to the receiver
    # as much as a dropped one
    for m in up_types - {"CTRL_HEARTBEAT"}:
        assert up["streams"][m]["lost"] == sum(truth.get(("to_plant", m, f), 0)
                                               for f in ("dropped", "corrupted")), m


def test_a_killed_can_run_keeps_its_frame_log(tmp_path):
    """can.log is written as frames pass: SIGKILL mid-run leaves every line before the last
    flush, each a frame python-can reads back and the DBC decodes."""
    import os
    import signal
    import time

    import can
    import cantools

    out = tmp_path / "killed"
    proc = subprocess.Popen([sys.executable, "-m", "testbench.cli", "run",
                             str(ROOT / "scenarios" / "rov" / "rov_docking_nmpc.toml"),
                             "--out", str(out)], cwd=ROOT, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    log = out / "can.log"
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and proc.poll() is None:
            if log.exists() and log.stat().st_size > 200_000:  # a few thousand frames
                break
            time.sleep(0.1)
        assert proc.poll() is None, "the run ended before it could be killed"
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
        for m in read_log(out / "log.mcap", ["/events"]):  # end the orphaned controller
            if m.data["kind"] == "controller_started":
                try:
                    os.kill(m.data["details"]["pid"], signal.SIGKILL)
                except ProcessLookupError:
                    pass
    complete = [ln for ln in log.read_text().splitlines() if ln][:-1]  # last: maybe cut
    frames = list(can.LogReader(_write(tmp_path / "whole.log", complete)))
    assert len(frames) == len(complete) > 1000
    db = cantools.database.load_file(str(ROOT / "fmus" / "rov" / "rov.dbc"))
    assert all(db.get_message_by_frame_id(f.arbitration_id).decode(f.data) for f in frames)
    times = [f.timestamp for f in frames]
    assert times == sorted(times)


def _write(path, lines):
    path.write_text("\n".join(lines) + "\n")
    return str(path)


def test_frame_logs_in_the_formats_the_scenario_asks(rov_scenario, tmp_path):
    import can

    scenario = rov_scenario(extra='[log]\ncan_formats = ["log", "asc"]')
    r = run_scenario(scenario, tmp_path / "fmt", say=lambda *_: None).result
    assert r["verdict"] == "pass", r["reasons"]
    logs = r["transport"]["frame_logs"]
    assert [p.rsplit(".", 1)[1] for p in logs] == ["log", "asc"]
    candump = list(can.LogReader(logs[0]))
    asc = list(can.ASCReader(logs[1]))
    assert len(candump) == len(asc) > 1000
    assert [m.arbitration_id for m in candump] == [m.arbitration_id for m in asc]


def test_an_unknown_frame_log_format_is_a_config_error(rov_scenario):
    from hil.errors import ConfigError

    with pytest.raises(ConfigError, match=r"log.can_formats = \['mf4'\]: expected a non-empty"):
        rov_scenario(extra='[log]\ncan_formats = ["mf4"]')
