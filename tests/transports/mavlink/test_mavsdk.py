"""MAVSDK-Python (an independent MAVLink stack, its C++ core shipped in the wheel) as a
ground station beside the running controller: a real `hilbench run` in realtime with the
hovercraft and its controller process. It discovers the system, reads position, attitude
and the armed state, arms it, and reads and sets a parameter; the set reaches the FMU."""

from __future__ import annotations

import asyncio
import json
import math
import time

import pytest

from testbench.log.reader import read_log
from tests.transports.mavlink.conftest import free_port

mavsdk = pytest.importorskip("mavsdk", reason="MAVSDK-Python (the test extras) not installed")
from mavsdk.asyncio.plugins.action import ActionAsync  # noqa: E402
from mavsdk.asyncio.plugins.param import ParamAsync  # noqa: E402
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync  # noqa: E402

SECONDS = 40.0  # of realtime: MAVSDK's discovery and requests take seconds on a loaded box


async def _until(read, ok, timeout: float = 30.0):
    """Poll `read()` until `ok(value)` (MAVSDK fills its telemetry as messages arrive)."""
    end = time.monotonic() + timeout
    value = None
    while time.monotonic() < end:
        value = await read()
        if ok(value):
            return value
        await asyncio.sleep(0.1)
    raise AssertionError(f"still {value} after {timeout} s")


async def _ground_station(m, system) -> dict:  # noqa: ANN001 - MAVSDK's Mavsdk, System
    tel, param, action = TelemetryAsync(system), ParamAsync(system), ActionAsync(system)
    odo = await _until(tel.odometry, lambda o: o.time_usec > 0
                       and math.isfinite(o.q.w) and o.position_body.x_m != 0.0)
    att = await _until(tel.attitude_euler, lambda a: math.isfinite(a.yaw_deg))
    ned = await _until(tel.position_velocity_ned,
                       lambda p: math.isfinite(p.position.north_m))
    armed_before = await tel.armed()
    await action.arm()
    armed_after = await _until(tel.armed, bool)
    before = await param.get_param_float("wave_gain")
    await param.set_param_float("wave_gain", 0.5)
    after = await param.get_param_float("wave_gain")
    names = sorted(p.name for p in (await param.get_all_params()).float_params)
    return {"odometry_x": odo.position_body.x_m, "yaw_deg": att.yaw_deg,
            "north_m": ned.position.north_m, "armed_before": armed_before,
            "armed_after": armed_after, "wave_gain": [before, after], "params": names,
            "version": await m.version()}


def test_mavsdk_watches_arms_and_sets_a_parameter_beside_the_controller(scenario, tmp_path,
                                                                         mavsdk_run):
    port = free_port()
    path = scenario({'clock = "lockstep"': 'clock = "realtime"',
                     "duration = 60.0": f"duration = {SECONDS}",
                     'address = "udp:127.0.0.1:0"': f'address = "udp:127.0.0.1:{port}"'})
    seen, out = mavsdk_run([str(path), "--out", str(tmp_path / "run")], port,
                           "GROUND_STATION", _ground_station, SECONDS - 5)
    assert seen["armed_before"] is False and seen["armed_after"] is True, seen
    assert seen["wave_gain"] == [1.0, 0.5], seen
    assert seen["params"] == ["wave_gain", "wave_on", "wind_gain", "wind_on"], seen
    assert abs(seen["yaw_deg"]) <= 180.0 and seen["odometry_x"] != 0.0
    r = json.loads((tmp_path / "run" / "result.json").read_text())
    assert r["verdict"] == "pass", (r["reasons"], out)
    peers = r["transport"]["peers"]
    assert peers["ignored_commands"] == 0, peers  # MAVSDK's traffic is no command
    (watcher,) = peers["watchers"].values()
    assert watcher["type"] == 6 and watcher["frames_sent"] > 100  # MAV_TYPE_GCS, the stream
    assert peers["ground"]["armed"] and peers["ground"]["parameter_sets"] == 1
    events = [m.data for m in read_log(tmp_path / "run" / "log.mcap", ["/events"])]
    sets = [e for e in events if e["kind"] == "parameter_set"]
    assert [e["details"]["value"] for e in sets] == [0.5]
    assert sets[0]["details"]["var"] == "wave_gain"  # the FMU variable that changed
