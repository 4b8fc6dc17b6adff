"""The MAVLink message maps: what the plant encodes the controller decodes back, by binding
name, through the real codec; rates, type masks, the carrier; bad `[mavlink]` sections end
in exit 2 with one line naming file, key, value and what was expected."""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import pytest

from hil.binding import load_binding
from hil.errors import ConfigError
from hil.transports.mavlink import codec as mc
from hil.transports.mavlink.messages.controller import ControllerMessages
from hil.transports.mavlink.messages.plant import PlantMessages

ROOT = Path(__file__).parents[2]
ORIGIN = 'origin = { lat = 47.397742, lon = 8.545594, alt = 488.0 }'
STATE = {"x": 12.5, "y": -3.25, "z": -1.5, "phi": 0.05, "theta": -0.1, "psi": 2.0,
         "u": 1.2, "v": -0.3, "w": 0.1, "p": 0.01, "q": -0.02, "r": 0.3}


def _binding(tmp_path: Path, mavlink: str, state=tuple(STATE), actuators: str = "") -> Path:
    lines = ['fmu = "hovercraft"', "[signals.state]"]
    lines += [f'{n} = {{ var = "{n}" }}' for n in state]
    if actuators:
        lines += ["[signals.actuators]", actuators]
    lines += ["[mavlink]", mavlink]
    path = tmp_path / "binding.toml"
    path.write_text("\n".join(lines) + "\n")
    return path


def _ends(path: Path):
    b = load_binding(path)
    return b, PlantMessages(b.transport_binding, b.actuators), \
        ControllerMessages(b.transport_binding, b.actuators)


def _wire(msgs: list, codec_from, codec_to) -> list:
    return [m for msg in msgs for m in codec_to.decode(codec_from.encode(msg))]


@pytest.fixture
def codecs():
    return (mc.MavlinkCodec(mc.PLANT_SYSTEM, mc.PLANT_COMPONENT),
            mc.MavlinkCodec(mc.PLANT_SYSTEM, mc.CONTROLLER_COMPONENT))


@pytest.mark.parametrize("state,tol", [
    ('["ODOMETRY"]', 1e-5),
    ('["LOCAL_POSITION_NED", "ATTITUDE"]', 1e-5),  # u v w derived from NED velocity back
    ('["HIL_STATE_QUATERNION"]', 0.02),  # lat/lon degE7, alt mm, cm/s
    ('["HIL_GPS", "ATTITUDE"]', 0.02),
    ('["GLOBAL_POSITION_INT", "ATTITUDE"]', 0.02),
])
def test_state_round_trip_by_binding_name(tmp_path, codecs, state, tol) -> None:
    _, plant, ctrl = _ends(_binding(tmp_path, f"state = {state}\n{ORIGIN}"))
    got = None
    for msg in _wire(plant.sample(0.1, dict(STATE)), *codecs):
        got = ctrl.on_message(msg) or got
    assert got is not None
    t, signals = got
    assert abs(t - 0.1) < 1e-9 and set(signals) == set(STATE)
    for name, value in STATE.items():
        assert signals[name] == pytest.approx(value, abs=tol), name


def test_hil_sensor_is_derived_from_the_state(tmp_path, codecs) -> None:
    _, plant, ctrl = _ends(_binding(tmp_path, f'state = ["HIL_SENSOR", "ODOMETRY"]\n'
                                    f'sample = "ODOMETRY"\n{ORIGIN}', state=("psi",)))
    msgs = plant.sample(0.0, {"psi": math.pi / 2})
    assert [m.get_type() for m in msgs] == ["HIL_SENSOR", "ODOMETRY"]  # the marker last
    s = _wire(msgs, *codecs)[0]
    assert s.zacc == pytest.approx(-9.80665, abs=1e-4) and s.xacc == pytest.approx(0.0)
    assert s.xmag == pytest.approx(0.012, abs=1e-6) and s.ymag == pytest.approx(-0.216, abs=1e-6)
    assert s.abs_pressure == pytest.approx(955.98, abs=0.05)  # ISA at 488 m
    assert s.pressure_alt == pytest.approx(488.0) and s.fields_updated == 0x1FFF


def test_rates_are_divisors_of_the_sample_rate(tmp_path) -> None:
    _, plant, _ = _ends(_binding(tmp_path, 'state = ["ATTITUDE", "HIL_GPS"]\n'
                                 f'every = {{ HIL_GPS = 5 }}\n{ORIGIN}'))
    kinds = [[m.get_type() for m in plant.sample(k * 0.1, dict(STATE))] for k in range(10)]
    assert sum(k.count("HIL_GPS") for k in kinds) == 2
    assert all(k[-1] == "ATTITUDE" for k in kinds)


def test_set_attitude_target_type_mask(tmp_path, codecs) -> None:
    acts = ('yaw_cmd = { var = "a" }\nthrust = { var = "b", scale = 10.0 }\n'
            'body_yaw_rate = { var = "c" }')
    _, plant, ctrl = _ends(_binding(tmp_path, 'command = "SET_ATTITUDE_TARGET"\n'
                                    '[mavlink.fields.SET_ATTITUDE_TARGET]\nyaw = "yaw_cmd"',
                                    actuators=acts))
    plant.sample(0.2, dict(STATE))
    (msg,) = _wire(ctrl.answer(0.2, {"thrust": 5.0, "body_yaw_rate": 0.4}), codecs[1],
                   codecs[0])
    assert msg.type_mask == 1 | 2 | 128  # roll/pitch rates and the attitude ignored
    cmd = plant.handle(msg)
    assert {s.name: v for s, v in cmd.values.items()} == pytest.approx(
        {"thrust": 5.0, "body_yaw_rate": 0.4})
    assert cmd.sample_t == 0.2
    (msg,) = _wire(ctrl.answer(0.2, {"yaw_cmd": 1.0, "thrust": 5.0}), codecs[1], codecs[0])
    msg.type_mask |= 64  # a sender that says: ignore the thrust
    assert {s.name: v for s, v in plant.handle(msg).values.items()} == pytest.approx(
        {"yaw_cmd": 1.0})


def test_set_position_target_type_mask_and_frame(tmp_path, codecs) -> None:
    acts = "\n".join(f'{n} = {{ var = "{n}" }}' for n in ("x", "vx", "afx", "yaw_rate"))
    _, plant, ctrl = _ends(_binding(tmp_path, 'command = "SET_POSITION_TARGET_LOCAL_NED"',
                                    actuators=acts))
    (msg,) = _wire(ctrl.answer(0.3, {"x": 2.0, "afx": 0.5}), codecs[1], codecs[0])
    assert msg.type_mask == 0xFFF & ~(1 | 64) & ~512
    assert {s.name: v for s, v in plant.handle(msg).values.items()} == {"x": 2.0, "afx": 0.5}
    msg.type_mask |= 512  # FORCE_SET: af* are forces, not applied
    assert {s.name for s in plant.handle(msg).values} == {"x"}
    msg.coordinate_frame = mc.mav.MAV_FRAME_BODY_NED
    assert plant.handle(msg) is None


def test_carrier_chunks_both_ways(tmp_path, codecs) -> None:
    names = [f"s{i}" for i in range(60)]
    acts = "\n".join(f'a{i} = {{ var = "a{i}" }}' for i in range(3))
    _, plant, ctrl = _ends(_binding(tmp_path, "", state=names, actuators=acts))
    msgs = plant.sample(0.5, {n: float(i) for i, n in enumerate(names)})
    assert [m.get_type() for m in msgs] == ["DEBUG_FLOAT_ARRAY"] * 2 + ["ODOMETRY"]
    got = None
    for m in _wire(msgs, *codecs):
        got = ctrl.on_message(m) or got
    assert got[1] == {n: float(i) for i, n in enumerate(names)}
    answer = _wire(ctrl.answer(0.5, {"a0": 1.5, "a2": -2.0}), codecs[1], codecs[0])
    assert [m.get_type() for m in answer] == ["DEBUG_FLOAT_ARRAY", "HIL_ACTUATOR_CONTROLS"]
    assert plant.handle(answer[0]) is None  # held until its command message
    cmd = plant.handle(answer[1])
    assert {s.name: v for s, v in cmd.values.items()} == {"a0": 1.5, "a2": -2.0}  # a1: NaN


def cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "testbench.cli", *args], capture_output=True,
                          text=True, timeout=120, cwd=ROOT, check=False)


@pytest.mark.parametrize("section,needle", [
    ('state = ["ODOMETRY", "LOCAL_POSITION_NEDD"]',
     "mavlink.state[1] = 'LOCAL_POSITION_NEDD': expected one of ['ODOMETRY'"),
    ('command = "SET_ATTITUDE"',
     "mavlink.command = 'SET_ATTITUDE': expected a command message: one of "),
    ('state = ["HIL_SENSOR", "ATTITUDE"]\n[mavlink.fields.HIL_SENSOR]\ntemperature = "x"\n'
     '[mavlink.fields.ATTITUDE]\nroll = "x"',
     "mavlink.fields.ATTITUDE.roll = 'x': expected one message per signal: 'x' is already "
     "mapped to HIL_SENSOR.temperature"),
    ('state = ["HIL_SENSOR"]\n[mavlink.fields.HIL_SENSOR]\nhumidity = "x"',
     "mavlink.fields.HIL_SENSOR.humidity = 'x': expected a field of HIL_SENSOR: ['xacc'"),
    ('state = ["ATTITUDE", "HIL_GPS"]\nevery = { HIL_GPS = 0.5 }\n' + ORIGIN,
     "mavlink.every.HIL_GPS = 0.5: expected an integer 1..1000: the message goes out every "
     "Nth sample"),
    ('every = { ODOMETRY = 2 }',
     "mavlink.every.ODOMETRY = 2: expected 1: the message that marks the sample"),
    ('state = ["HIL_GPS"]', "mavlink.origin = missing: expected a table { lat, lon, alt }"),
    ('[mavlink.fields.ATTITUDE]\nroll = "x"',
     "mavlink.fields.ATTITUDE = missing: expected a message of this binding"),
])
def test_bad_sections_exit_2_before_anything_starts(tmp_path, section, needle) -> None:
    path = _binding(tmp_path, section)
    with pytest.raises(ConfigError):
        load_binding(path)
    scenario = tmp_path / "s.toml"
    scenario.write_text(f'name = "bad"\nduration = 1.0\n[plant]\nbinding = "{path}"\n'
                        '[controller]\ncommand = ["{python}", "-c", "pass"]\n')
    for done in (cli("run", str(scenario), "--out", str(tmp_path / "out")),
                 cli("inspect", str(path))):
        assert done.returncode == 2, done.stdout + done.stderr
        assert "Traceback" not in done.stderr
        assert f"{path}: {needle}" in done.stderr, done.stderr
    assert not (tmp_path / "out").exists()


def test_derived_fields_use_carried_angles_and_sensors_see_motion(tmp_path, codecs) -> None:
    """psi travels in the carrier (no message of the map has it) yet turns u into NED
    velocity; the accelerometer sees the change of velocity between samples."""
    _, plant, ctrl = _ends(_binding(tmp_path, 'state = ["LOCAL_POSITION_NED", "HIL_SENSOR"]\n'
                                    f'{ORIGIN}', state=("x", "u", "psi")))
    first = _wire(plant.sample(0.0, {"x": 0.0, "u": 1.0, "psi": math.pi / 2}), *codecs)
    pos = next(m for m in first if m.get_type() == "LOCAL_POSITION_NED")
    assert (pos.vx, pos.vy) == pytest.approx((0.0, 1.0), abs=1e-6)  # heading east
    got = None
    for m in first:
        got = ctrl.on_message(m) or got
    assert got[1] == pytest.approx({"x": 0.0, "u": 1.0, "psi": math.pi / 2})
    second = _wire(plant.sample(0.1, {"x": 0.0, "u": 2.0, "psi": math.pi / 2}), *codecs)
    imu = next(m for m in second if m.get_type() == "HIL_SENSOR")
    assert imu.xacc == pytest.approx(10.0, abs=1e-3)  # 1 m/s more in 0.1 s, forward


def test_named_value_carrier_actuator_is_not_telemetry(tmp_path, codecs) -> None:
    from hil.plant_port import Command, Telemetry

    _, plant, ctrl = _ends(_binding(tmp_path, 'carrier = "NAMED_VALUE_FLOAT"',
                                    actuators='pump = { var = "pump" }'))
    msgs = _wire(ctrl.answer(0.1, {"pump": 0.7}), codecs[1], codecs[0])
    assert [m.get_type() for m in msgs] == ["NAMED_VALUE_FLOAT", "HIL_ACTUATOR_CONTROLS"]
    assert plant.handle(msgs[0]) is None  # held for its command message
    cmd = plant.handle(msgs[1])
    assert isinstance(cmd, Command) and {s.name: v for s, v in cmd.values.items()} == \
        pytest.approx({"pump": 0.7})
    tele = plant.handle(mc.mav.MAVLink_named_value_float_message(100, b"solve_ms", 1.0))
    assert isinstance(tele, Telemetry) and tele.name == "solve_ms"
