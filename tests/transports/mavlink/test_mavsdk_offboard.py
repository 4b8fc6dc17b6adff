"""MAVSDK-Python flies the tricopter (issue 12 point 6): no hilbench controller code in the
loop. A real `hilbench run --external` in realtime with the tricopter FMU resting on the
ground (`ground_contact`) and PX4's offboard manners (`[link.ground] offboard`); MAVSDK, as
the companion computer the scenario names as the controller (system 1, component 195,
MAV_TYPE_ONBOARD_CONTROLLER: MAVSDK's own defaults), discovers the vehicle, arms it, streams
attitude set-points with `offboard.set_attitude`, starts offboard (DO_SET_MODE, PX4 main mode
OFFBOARD) and flies a short sequence: climb, roll right, roll left, pitch forward. The log
shows the response: the applied commands are MAVSDK's, the vehicle leaves the ground and its
measured attitude follows each command."""

from __future__ import annotations

import asyncio
import json
import math
from pathlib import Path

import numpy as np
import pytest

from testbench.log.reader import read_log
from tests.transports.mavlink.conftest import MavsdkRun, free_port

mavsdk = pytest.importorskip("mavsdk", reason="MAVSDK-Python (the test extras) not installed")
from mavsdk.asyncio.plugins.action import ActionAsync  # noqa: E402
from mavsdk.asyncio.plugins.offboard import Attitude, OffboardAsync  # noqa: E402
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync  # noqa: E402
from mavsdk.plugins.telemetry.telemetry import FlightMode  # noqa: E402

ROOT = Path(__file__).parents[3]
SECONDS = 45.0  # of realtime: discovery and arming take seconds on a loaded box
HOVER = 1.899 * 9.81 / 47.6  # normalised thrust that holds the take-off mass: 0.391
# (roll deg, pitch deg, thrust, seconds): climb, brake, each attitude for 2 s, then sink
# (the last command stays applied after offboard.stop(): it comes down onto the ground)
SEQUENCE = ((0.0, 0.0, 0.47, 1.0), (0.0, 0.0, 0.32, 1.0), (10.0, 0.0, 0.40, 2.0),
            (-10.0, 0.0, 0.40, 2.0), (0.0, 8.0, 0.40, 2.0), (0.0, 0.0, 0.33, 1.0))
TILTS = {(10, 0), (-10, 0), (0, 8)}

SCENARIO = f"""
name = "tricopter-mavsdk-offboard"
description = "MAVSDK flies the tricopter in PX4 offboard attitude mode"
duration = {SECONDS}
clock = "realtime"
seed = 1

[plant]
binding = "{ROOT / 'fmus' / 'tricopter' / 'binding.toml'}"
step = 0.01
parameters = {{ noise_seed = 1, z0 = 0.0, ground_contact = 1.0 }}

[controller]
command = ["true"]          # not started: `hilbench run --external`, MAVSDK is the commander
period = 0.01
response_timeout = 60.0     # MAVSDK sends nothing until it has armed and starts offboard
requires = ["x", "y", "z", "phi", "theta", "psi", "roll", "pitch", "yaw", "thrust"]

[link]
transport = "mavlink"
address = "udp:127.0.0.1:{{port}}"

[link.identity]
controller = {{ system = 1, component = 195, type = 18 }}

[link.ground]
offboard = true

[criteria]
max_deadline_miss_ratio = 1.0   # MAVSDK streams at its own rate, not one answer per sample
"""


async def _fly(_m, system) -> dict:  # noqa: ANN001 - MAVSDK's Mavsdk, System
    tel, action, off = TelemetryAsync(system), ActionAsync(system), OffboardAsync(system)
    await action.arm()
    await off.set_attitude(Attitude(0.0, 0.0, 0.0, 0.3))  # a set-point before start
    await off.start()
    active = await off.is_active()
    for roll, pitch, thrust, seconds in SEQUENCE:
        await off.set_attitude(Attitude(roll, pitch, 0.0, thrust))
        await asyncio.sleep(seconds)
    mode = FlightMode(int(await tel.flight_mode())).name  # from the plant's HEARTBEAT
    await off.stop()
    return {"active": active, "mode": mode}


def _segments(inputs: list[dict]) -> list[tuple[float, float, float, float]]:
    """(start t, end t, roll, pitch) of each run of equal applied commands, in degrees."""
    out: list[list[float]] = []
    s: dict[str, float] = {}
    for rec in inputs:
        s = {**s, **rec["signals"]}  # a command in parts logs only what changed
        key = (round(math.degrees(s["roll"]), 3), round(math.degrees(s["pitch"]), 3))
        if out and (out[-1][2], out[-1][3]) == key:
            out[-1][1] = rec["t"]
        else:
            out.append([rec["t"], rec["t"], *key])
    return [tuple(x) for x in out]  # type: ignore[misc]


def test_mavsdk_arms_and_flies_the_tricopter_in_offboard_attitude(
        tmp_path: Path, mavsdk_run: MavsdkRun) -> None:
    port = free_port()
    path = tmp_path / "offboard.toml"
    path.write_text(SCENARIO.replace("{port}", str(port)))
    seen, out = mavsdk_run([str(path), "--external", "--out", str(tmp_path / "run")], port,
                           "COMPANION_COMPUTER", _fly, SECONDS - 5)
    assert seen["active"], seen
    assert seen["mode"] == "OFFBOARD", seen
    r = json.loads((tmp_path / "run" / "result.json").read_text())
    assert r["verdict"] == "pass", (r["reasons"], out)
    ground = r["transport"]["peers"]["ground"]
    assert ground["armed"] and ground["offboard"], ground
    log = tmp_path / "run" / "log.mcap"
    events = [m.data for m in read_log(log, ["/events"])]
    kinds = [e["kind"] for e in events]
    assert "armed" in kinds, kinds
    # PX4's packing: OFFBOARD is main mode 6; offboard.stop() asks for HOLD (AUTO 4, LOITER 3)
    modes = [e["details"]["custom_mode"] for e in events if e["kind"] == "mode"]
    assert modes == [6 << 16, 4 << 16 | 3 << 24], modes
    # before offboard the commands are held at 0 (the vehicle rests on the ground)
    held = [e for e in events if e["kind"] == "actuators_disarmed"]
    assert held, kinds
    inputs = [m.data for m in read_log(log, ["/plant/inputs"])]
    segs = [s for s in _segments(inputs) if s[1] - s[0] >= 1.0]
    assert {(round(s[2]), round(s[3])) for s in segs} >= TILTS, segs  # MAVSDK's, applied
    states = [(m.data["t"], m.data["signals"]) for m in read_log(log, ["/plant/state"])]
    t = np.array([s[0] for s in states])
    z = np.array([s[1]["z"] for s in states])
    phi = np.degrees([s[1]["phi"] for s in states])
    theta = np.degrees([s[1]["theta"] for s in states])
    assert z[0] == pytest.approx(0.0, abs=0.02) and z.min() < -0.3, z.min()  # took off
    assert z[-1] == pytest.approx(0.0, abs=0.05), z[-1]  # and came down onto the ground
    for start, end, roll, pitch in segs:
        if (round(roll), round(pitch)) not in TILTS:
            continue
        late = (t > start + 0.8) & (t <= end)  # the attitude loop settles in well under 0.8 s
        assert late.any()
        assert np.mean(phi[late]) == pytest.approx(roll, abs=2.0), (roll, np.mean(phi[late]))
        assert np.mean(theta[late]) == pytest.approx(pitch, abs=2.0), (pitch,
                                                                        np.mean(theta[late]))


def test_offboard_must_be_true_or_false(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    from testbench.cli import main as cli_main

    path = tmp_path / "bad.toml"
    path.write_text(SCENARIO.replace("{port}", "0").replace("offboard = true",
                                                              'offboard = "yes"'))
    assert cli_main(["run", str(path), "--out", str(tmp_path / "run")]) == 2
    err = capsys.readouterr().err
    assert "link.ground.offboard" in err and "'yes'" in err and "true or false" in err, err
    assert "Traceback" not in err
