"""Ground-station manners on a real run (hilbench and its controller, each a process on
loopback): COMMAND_ACKs, AUTOPILOT_VERSION, SYS_STATUS, the armed flag, message intervals and
the PARAM protocol over the FMU's tunable parameters; bad `[link.ground]` keys exit 2."""

from __future__ import annotations

import json
import subprocess
import sys
import time

from pymavlink.dialects.v20 import common as mav

from testbench.log.reader import read_log
from tests.transports.mavlink.conftest import ROOT, Bench, free_port
from tests.transports.mavlink.ground_station import GroundStation

KEY = bytes(range(32))
TUNABLE = ["wind_on", "wind_gain", "wave_on", "wave_gain"]  # hovercraft's tunable parameters


def _bench(scenario, tmp_path, port: int, clock: str, seconds: float, append: str = ""):
    path = scenario({'clock = "lockstep"': f'clock = "{clock}"',
                     "duration = 60.0": f"duration = {seconds}",
                     'address = "udp:127.0.0.1:0"': f'address = "udp:127.0.0.1:{port}"'},
                    append)
    return Bench(str(path), "--out", str(tmp_path / "run"))


def _is(kind: str):
    return lambda m: m.get_type() == kind


def _t(record: dict) -> float:
    if "t" in record:  # /plant/inputs
        return record["t"]
    return record["timestamp"]["sec"] + record["timestamp"]["nsec"] * 1e-9  # /events


def _params(gcs: GroundStation) -> dict[str, float]:
    n = len(gcs.got)
    gcs.send(mav.MAVLink_param_request_list_message(1, 1))
    first = gcs.wait(_is("PARAM_VALUE"), after=n)
    for _ in range(60):
        values = {m.param_id: m.param_value for m in gcs.got[n:] if m.get_type() == "PARAM_VALUE"}
        if len(values) == first.param_count:
            return values
        gcs.pump()
        time.sleep(0.05)
    raise AssertionError(f"PARAM_VALUE {values} of {first.param_count}")


def test_a_ground_station_is_answered_beside_the_controller(scenario, tmp_path):
    """Realtime, so the requests land mid-run; replies go to the requester only."""
    port = free_port()
    bench = _bench(scenario, tmp_path, port, "realtime", 12.0)
    gcs = GroundStation(port)
    try:
        beat = gcs.wait(lambda m: m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 1)
        assert not beat.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED
        gcs.wait(_is("SYS_STATUS"))
        gcs.wait(_is("ATTITUDE"))  # a ground station's default stream (ODOMETRY is the run's)
        ack = gcs.command(mav.MAV_CMD_REQUEST_MESSAGE, mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
        assert ack.result == mav.MAV_RESULT_ACCEPTED and ack.target_system == 255
        version = gcs.wait(_is("AUTOPILOT_VERSION"))
        assert version.capabilities & mav.MAV_PROTOCOL_CAPABILITY_MAVLINK2
        ack = gcs.command(mav.MAV_CMD_REQUEST_MESSAGE, mav.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
                          use_int=True)
        assert ack.result == mav.MAV_RESULT_ACCEPTED
        gcs.wait(_is("LOCAL_POSITION_NED"))
        assert gcs.command(mav.MAV_CMD_NAV_TAKEOFF).result == mav.MAV_RESULT_UNSUPPORTED
        assert gcs.command(mav.MAV_CMD_DO_REPOSITION, use_int=True).result == \
            mav.MAV_RESULT_UNSUPPORTED
        ack = gcs.command(mav.MAV_CMD_SET_MESSAGE_INTERVAL, mav.MAVLINK_MSG_ID_ATTITUDE, -1)
        assert ack.result == mav.MAV_RESULT_ACCEPTED
        ack = gcs.command(mav.MAV_CMD_SET_MESSAGE_INTERVAL, mav.MAVLINK_MSG_ID_ODOMETRY, 1e6)
        assert ack.result == mav.MAV_RESULT_DENIED  # the run's own stream keeps its rate
        time.sleep(0.3)  # an ATTITUDE already on its way may still come
        n = len(gcs.got)
        end = time.monotonic() + 1.2  # the default stream is 10 Hz of sample time
        while time.monotonic() < end:
            gcs.pump()
            time.sleep(0.02)
        assert not [m for m in gcs.got[n:] if m.get_type() == "ATTITUDE"]  # stopped
        # values no reply can carry are refused, and the run goes on (it used to end it)
        nan = float("nan")
        for cmd, params in ((mav.MAV_CMD_REQUEST_MESSAGE, (nan,)),
                            (mav.MAV_CMD_GET_MESSAGE_INTERVAL, (70000,)),
                            (mav.MAV_CMD_SET_MESSAGE_INTERVAL,
                             (mav.MAVLINK_MSG_ID_ATTITUDE, 1e12)),
                            (mav.MAV_CMD_DO_SET_MODE, (1, -1)),
                            (mav.MAV_CMD_DO_SET_MODE, (1, 5e9))):
            assert gcs.command(cmd, *params).result == mav.MAV_RESULT_DENIED, (cmd, params)
        assert gcs.command(mav.MAV_CMD_DO_SET_MODE, 1, 4).result == mav.MAV_RESULT_ACCEPTED
        assert gcs.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == \
            mav.MAV_RESULT_ACCEPTED
        n = len(gcs.got)
        beat = gcs.wait(lambda m: m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 1,
                        after=n)
        assert beat.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED and beat.custom_mode == 4
        assert sorted(_params(gcs)) == sorted(TUNABLE)
        n = len(gcs.got)
        gcs.send(mav.MAVLink_ping_message(123, 7, 0, 0))
        pong = gcs.wait(_is("PING"), after=n)
        assert (pong.time_usec, pong.seq, pong.target_system) == (123, 7, 255)
        n = len(gcs.got)
        gcs.send(mav.MAVLink_param_request_read_message(1, 1, b"wave_gain", -1))
        assert gcs.wait(_is("PARAM_VALUE"), after=n).param_value == 1.0
        n = len(gcs.got)
        gcs.send(mav.MAVLink_param_set_message(1, 1, b"wave_gain", 0.25,
                                               mav.MAV_PARAM_TYPE_REAL32))
        got = gcs.wait(_is("PARAM_VALUE"), after=n)
        assert (got.param_id, got.param_value, got.param_type) == \
            ("wave_gain", 0.25, mav.MAV_PARAM_TYPE_REAL32)
        n = len(gcs.got)
        gcs.send(mav.MAVLink_param_set_message(1, 1, b"uncertainty", 0.5,
                                               mav.MAV_PARAM_TYPE_REAL32))
        gcs.send(mav.MAVLink_param_request_read_message(1, 1, b"", 3))
        assert gcs.wait(_is("PARAM_VALUE"), after=n).param_id == "wave_gain"  # only this one
    finally:
        gcs.close()
    out = bench.finish()
    r = json.loads((tmp_path / "run" / "result.json").read_text())
    assert r["verdict"] == "pass", (r["reasons"], out)
    peers = r["transport"]["peers"]
    assert peers["ignored_commands"] == 0 and peers["foreign"] == 0  # requests are not commands
    ground = peers["ground"]
    assert ground["armed"] and ground["parameter_sets"] == 1
    events = [m.data for m in read_log(tmp_path / "run" / "log.mcap", ["/events"])]
    kinds = [e["kind"] for e in events]
    assert "armed" in kinds and "mode" in kinds
    (pset,) = [e for e in events if e["kind"] == "parameter_set"]
    assert pset["details"]["name"] == "wave_gain" and pset["details"]["value"] == 0.25


def test_require_armed_holds_the_actuators_until_a_ground_station_arms(scenario, tmp_path):
    """Lockstep: the controller answers every sample; the plant applies 0 until armed."""
    port = free_port()
    bench = _bench(scenario, tmp_path, port, "lockstep", 20.0,
                   "\n[link.ground]\nrequire_armed = true\n")
    gcs = GroundStation(port)
    try:
        gcs.wait(lambda m: m.get_type() == "ODOMETRY" and m.time_usec >= 2_000_000)
        assert gcs.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == \
            mav.MAV_RESULT_ACCEPTED
    finally:
        gcs.close()
    out = bench.finish()
    r = json.loads((tmp_path / "run" / "result.json").read_text())
    log = tmp_path / "run" / "log.mcap"
    inputs = [m.data for m in read_log(log, ["/plant/inputs"])]
    events = {m.data["kind"]: m.data for m in read_log(log, ["/events"])}
    assert "actuators_disarmed" in events and "armed" in events, out
    armed_t = _t(events["armed"])
    assert armed_t >= 2.0
    before = [d for d in inputs if _t(d) < armed_t]
    assert len(before) >= 19 and all(v == 0.0 for d in before for v in d["signals"].values())
    assert any(v != 0.0 for d in inputs if _t(d) > armed_t for v in d["signals"].values())
    assert r["transport"]["peers"]["ground"]["armed"]


def test_bad_ground_keys_exit_2_before_anything_starts(scenario, tmp_path):
    bad = ('\n[link.ground]\nrequire_armed = "yes"\nparameters = ["wave_gian", "uncertainty"]'
           '\ncolour = 1\n')
    done = subprocess.run([sys.executable, "-m", "testbench.cli", "run", str(scenario({}, bad)),
                           "--out", str(tmp_path / "never")], cwd=ROOT, capture_output=True,
                          text=True, timeout=120)
    assert done.returncode == 2, done.stderr
    err = done.stderr + done.stdout
    assert "link.ground.require_armed = 'yes': expected true or false" in err
    assert "link.ground.parameters[0] = 'wave_gian'" in err and "a parameter of the" in err
    assert "link.ground.colour" in err
    assert not (tmp_path / "never").exists()
    fixed = '\n[link.ground]\nparameters = ["uncertainty"]\n'
    done = subprocess.run([sys.executable, "-m", "testbench.cli", "run",
                           str(scenario({}, fixed)), "--out", str(tmp_path / "never")],
                          cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert done.returncode == 2, done.stderr
    assert "link.ground.parameters[0] = 'uncertainty': expected a tunable parameter" in \
        done.stderr + done.stdout
    assert not (tmp_path / "never").exists()


def test_a_signed_ground_station_without_control_may_read_but_not_write(scenario, tmp_path):
    """With signing the ground station signs with the run's key, and the plant's answers are
    signed (link id 1, a stream of their own); `control = false` refuses arming and sets."""
    port = free_port()
    (tmp_path / "mavlink.key").write_bytes(KEY)
    path = scenario({"duration = 60.0": "duration = 30.0",
                     'address = "udp:127.0.0.1:0"': f'address = "udp:127.0.0.1:{port}"\n'
                                                    'signing_key = "mavlink.key"'},
                    "\n[link.ground]\ncontrol = false\nparameters = [\"wave_gain\"]\n")
    bench = Bench(str(path), "--out", str(tmp_path / "run"))
    gcs = GroundStation(port, key=KEY)
    try:
        gcs.wait(lambda m: m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 1)
        assert gcs.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == mav.MAV_RESULT_DENIED
        assert gcs.command(mav.MAV_CMD_DO_SET_MODE, 1, 4).result == mav.MAV_RESULT_DENIED
        assert _params(gcs) == {"wave_gain": 1.0}
        n = len(gcs.got)
        gcs.send(mav.MAVLink_param_set_message(1, 1, b"wave_gain", 0.25,
                                               mav.MAV_PARAM_TYPE_REAL32))
        assert gcs.wait(_is("PARAM_VALUE"), after=n).param_value == 1.0  # not written
    finally:
        gcs.close()
    out = bench.finish()
    r = json.loads((tmp_path / "run" / "result.json").read_text())
    assert r["verdict"] == "pass", (r["reasons"], out)
    ground = r["transport"]["peers"]["ground"]
    assert not ground["armed"] and ground["parameter_sets"] == 0 and not ground["control"]
    sig = r["transport"]["peers"]["signing"]
    assert sig["unsigned"] == sig["bad_signature"] == sig["replayed"] == 0
