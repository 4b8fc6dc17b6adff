"""The command messages: which field carries which actuator, and what a type mask ignores.

- HIL_ACTUATOR_CONTROLS: `controls[channel]` normalised to -1..1; the plant input is
  control x `scale`, clipped to `limits` (a binding actuator names its `channel`).
- SET_ATTITUDE_TARGET (PX4's offboard attitude interface): `q` (w, x, y, z; local NED to body
  FRD), bound as its ZYX Euler angles `roll pitch yaw` (rad), `body_roll_rate
  body_pitch_rate body_yaw_rate` (rad/s) and `thrust` (collective, normalised 0..1, -1..1 with
  reverse thrust; x `scale` like a control). type_mask bits 1, 2, 4 ignore the body rates,
  64 the thrust, 128 the attitude: ignored fields are not applied (the plant input holds).
- SET_POSITION_TARGET_LOCAL_NED: `x y z` (m), `vx vy vz` (m/s), `afx afy afz` (m/s^2),
  `yaw` (rad), `yaw_rate` (rad/s), in MAV_FRAME_LOCAL_NED; type_mask bits 1..256 ignore
  x ... afz, 1024 yaw, 2048 yaw_rate; with bit 512 (FORCE_SET) the af* fields are forces,
  which this map does not apply. Another coordinate_frame is not applied at all.

Physical fields are SI, clipped to the actuator's `limits`; only normalised fields (controls,
thrust) use `scale`. Every command names the sample it answers: `time_usec`, or
`time_boot_ms` (the plant maps the millisecond back to its exact sample time).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from pymavlink.dialects.v20 import common as mav

from hil.transports.mavlink import codec as mc

PLANT = (mc.PLANT_SYSTEM, mc.PLANT_COMPONENT)  # target of the commands


@dataclass(frozen=True)
class CommandMessage:
    name: str
    fields: tuple[str, ...]  # bindable fields (HIL_ACTUATOR_CONTROLS: by channel instead)
    normalised: frozenset[str]  # fields in -1..1 (x scale)
    encode: Callable[[float, dict[str, float]], Any]  # (sample t, values by field) -> msg
    decode: Callable[[Any], dict[str, float] | None]  # msg -> values by field, None: refused


_ATT_BITS = {"body_roll_rate": 1, "body_pitch_rate": 2, "body_yaw_rate": 4, "thrust": 64}
_ATT_IGNORE = mav.ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE
_EULER = ("roll", "pitch", "yaw")


def _attitude_target(t: float, v: dict[str, float]):
    mask = sum(bit for f, bit in _ATT_BITS.items() if f not in v)
    if not any(a in v for a in _EULER):
        mask |= _ATT_IGNORE
    q = mc.euler_to_quaternion(v.get("roll", 0.0), v.get("pitch", 0.0), v.get("yaw", 0.0))
    return mav.MAVLink_set_attitude_target_message(
        int(round(t * 1e3)), *PLANT, mask, q, v.get("body_roll_rate", 0.0),
        v.get("body_pitch_rate", 0.0), v.get("body_yaw_rate", 0.0), v.get("thrust", 0.0))


def _attitude_target_decode(m) -> dict[str, float]:
    out = {f: getattr(m, f) for f, bit in _ATT_BITS.items() if not m.type_mask & bit}
    if not m.type_mask & _ATT_IGNORE:
        out.update(zip(_EULER, mc.quaternion_to_euler(m.q), strict=True))
    return out


_POS_FIELDS = ("x", "y", "z", "vx", "vy", "vz", "afx", "afy", "afz", "yaw", "yaw_rate")
_POS_BITS = dict(zip(_POS_FIELDS, (1, 2, 4, 8, 16, 32, 64, 128, 256, 1024, 2048),
                     strict=True))
_FORCE = mav.POSITION_TARGET_TYPEMASK_FORCE_SET
_ACCEL_BITS = 64 | 128 | 256


def _position_target(t: float, v: dict[str, float]):
    mask = sum(bit for f, bit in _POS_BITS.items() if f not in v)
    return mav.MAVLink_set_position_target_local_ned_message(
        int(round(t * 1e3)), *PLANT, mav.MAV_FRAME_LOCAL_NED, mask,
        *(v.get(f, 0.0) for f in _POS_FIELDS))


def _position_target_decode(m) -> dict[str, float] | None:
    if m.coordinate_frame != mav.MAV_FRAME_LOCAL_NED:
        return None
    mask = m.type_mask | (_ACCEL_BITS if m.type_mask & _FORCE else 0)
    return {f: getattr(m, f) for f, bit in _POS_BITS.items() if not mask & bit}


def _controls(t: float, v: dict[str, float]):
    """`v` by channel number as text ("0" ... "15")."""
    controls = [0.0] * 16
    for ch, value in v.items():
        controls[int(ch)] = value
    return mc.actuator_controls(t, controls)


def _controls_decode(m) -> dict[str, float]:
    return {str(i): c for i, c in enumerate(m.controls)}


COMMAND_MESSAGES: dict[str, CommandMessage] = {m.name: m for m in (
    CommandMessage("HIL_ACTUATOR_CONTROLS", (), frozenset(), _controls, _controls_decode),
    CommandMessage("SET_ATTITUDE_TARGET", (*_EULER, "body_roll_rate", "body_pitch_rate",
                                           "body_yaw_rate", "thrust"),
                   frozenset({"thrust"}), _attitude_target, _attitude_target_decode),
    CommandMessage("SET_POSITION_TARGET_LOCAL_NED", _POS_FIELDS, frozenset(),
                   _position_target, _position_target_decode),
)}
