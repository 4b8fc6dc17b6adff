"""The state messages: which quantities each carries, in which MAVLink field, frame and unit.

Field semantics are the common dialect's: ODOMETRY is local NED pose with body-FRD velocity
and rates (frame_id MAV_FRAME_LOCAL_NED, child_frame_id MAV_FRAME_BODY_FRD, covariance
unknown: first element NaN); LOCAL_POSITION_NED is NED position and NED velocity; ATTITUDE is
ZYX Euler angles and body rates; HIL_STATE_QUATERNION is the attitude quaternion (w, x, y, z),
body rates, lat/lon in degE7, alt in mm, NED velocity in cm/s, airspeed in cm/s and the
accelerometer in mG; HIL_GPS is a 3D fix with lat/lon degE7, alt mm, NED velocity cm/s, ground
speed cm/s, course over ground and yaw in cdeg (yaw 0 = unknown, so north is 36000);
GLOBAL_POSITION_INT is lat/lon degE7, alt and relative_alt mm, NED velocity cm/s, heading
cdeg; HIL_SENSOR is the IMU, magnetometer and barometer in SI (m/s^2, rad/s, gauss, hPa,
degC) with every field flagged as updated. Integer fields are rounded and saturated.

`fields` maps each field a binding may name (`[mavlink.fields.<MESSAGE>]`) to the quantity
it carries (`hil.transports.mavlink.messages.vehicle`); for the quaternion of ODOMETRY and
HIL_STATE_QUATERNION the binding names its Euler angles `roll`, `pitch`, `yaw`.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from pymavlink.dialects.v20 import common as mav

from hil.transports.mavlink import codec as mc
from hil.transports.mavlink.messages.geodetic import Origin

_UNKNOWN_COV = [math.nan] + [0.0] * 20
_HIL_SENSOR_ALL = (1 << 13) - 1  # fields_updated: xacc ... temperature
_MG = 1000.0 / 9.80665  # m/s^2 -> mG


def _i(value: float, scale: float, lo: int, hi: int) -> int:
    """A scaled integer field, rounded and saturated to its type (NaN -> 0)."""
    v = value * scale
    return 0 if not math.isfinite(v) else int(min(max(round(v), lo), hi))


def _cdeg(angle: float, zero_is_unknown: bool = False) -> int:
    """An angle (rad) as centidegrees 0..35999 (36000 for north where 0 means unknown)."""
    c = int(round(math.degrees(angle) * 100.0)) % 36000
    return 36000 if zero_is_unknown and c == 0 else c


I16, I32 = (-32768, 32767), (-(2 ** 31), 2 ** 31 - 1)


@dataclass(frozen=True)
class StateMessage:
    name: str
    stamp: str  # "time_usec" or "time_boot_ms": how the sample's time travels
    fields: dict[str, str]  # bindable field -> quantity
    geo: bool  # needs the binding's origin
    encode: Callable[[float, dict[str, float], Origin], Any]
    decode: Callable[[Any, Origin], dict[str, float]]

    def quantities(self) -> set[str]:
        return set(self.fields.values())


def _ms(t: float) -> int:
    return int(round(t * 1e3))


def _odometry_decode(msg, origin: Origin) -> dict[str, float]:
    return mc.state_from_odometry(msg)[1]


def _local_position(t: float, s: dict[str, float], o: Origin):
    g = s.get
    return mav.MAVLink_local_position_ned_message(
        _ms(t), g("x", 0.0), g("y", 0.0), g("z", 0.0), g("vn", 0.0), g("ve", 0.0),
        g("vd", 0.0))


def _local_position_decode(m, o: Origin) -> dict[str, float]:
    return {"x": m.x, "y": m.y, "z": m.z, "vn": m.vx, "ve": m.vy, "vd": m.vz}


def _attitude(t: float, s: dict[str, float], o: Origin):
    g = s.get
    return mav.MAVLink_attitude_message(_ms(t), g("phi", 0.0), g("theta", 0.0), g("psi", 0.0),
                                        g("p", 0.0), g("q", 0.0), g("r", 0.0))


def _attitude_decode(m, o: Origin) -> dict[str, float]:
    return {"phi": m.roll, "theta": m.pitch, "psi": m.yaw, "p": m.rollspeed,
            "q": m.pitchspeed, "r": m.yawspeed}


def _quat(s: dict[str, float]) -> list[float]:
    return mc.euler_to_quaternion(s.get("phi", 0.0), s.get("theta", 0.0), s.get("psi", 0.0))


def _hil_state(t: float, s: dict[str, float], o: Origin):
    g = s.get
    vn, ve, vd = g("vn", 0.0), g("ve", 0.0), g("vd", 0.0)
    speed = _i(math.sqrt(vn * vn + ve * ve + vd * vd), 100.0, 0, 65535)  # no wind: airspeed
    return mav.MAVLink_hil_state_quaternion_message(
        mc.usec(t), _quat(s), g("p", 0.0), g("q", 0.0), g("r", 0.0),
        _i(g("lat", o.lat), 1e7, *I32), _i(g("lon", o.lon), 1e7, *I32),
        _i(g("alt", o.alt), 1e3, *I32), _i(vn, 100.0, *I16), _i(ve, 100.0, *I16),
        _i(vd, 100.0, *I16), speed, speed, _i(g("acc_x", 0.0), _MG, *I16),
        _i(g("acc_y", 0.0), _MG, *I16), _i(g("acc_z", 0.0), _MG, *I16))


def _hil_state_decode(m, o: Origin) -> dict[str, float]:
    phi, theta, psi = mc.quaternion_to_euler(m.attitude_quaternion)
    return {"phi": phi, "theta": theta, "psi": psi, "p": m.rollspeed, "q": m.pitchspeed,
            "r": m.yawspeed, "lat": m.lat * 1e-7, "lon": m.lon * 1e-7, "alt": m.alt * 1e-3,
            "vn": m.vx * 0.01, "ve": m.vy * 0.01, "vd": m.vz * 0.01,
            "acc_x": m.xacc / _MG, "acc_y": m.yacc / _MG, "acc_z": m.zacc / _MG}


def _hil_gps(t: float, s: dict[str, float], o: Origin):
    g = s.get
    vn, ve, vd = g("vn", 0.0), g("ve", 0.0), g("vd", 0.0)
    return mav.MAVLink_hil_gps_message(
        mc.usec(t), 3, _i(g("lat", o.lat), 1e7, *I32), _i(g("lon", o.lon), 1e7, *I32),
        _i(g("alt", o.alt), 1e3, *I32), 100, 100, _i(math.hypot(vn, ve), 100.0, 0, 65534),
        _i(vn, 100.0, *I16), _i(ve, 100.0, *I16), _i(vd, 100.0, *I16),
        _cdeg(math.atan2(ve, vn)) if vn or ve else 65535, 10, 0,
        _cdeg(g("psi", 0.0), zero_is_unknown=True))


def _hil_gps_decode(m, o: Origin) -> dict[str, float]:
    return {"lat": m.lat * 1e-7, "lon": m.lon * 1e-7, "alt": m.alt * 1e-3,
            "vn": m.vn * 0.01, "ve": m.ve * 0.01, "vd": m.vd * 0.01}


def _global_position(t: float, s: dict[str, float], o: Origin):
    g = s.get
    alt = g("alt", o.alt)
    return mav.MAVLink_global_position_int_message(
        _ms(t), _i(g("lat", o.lat), 1e7, *I32), _i(g("lon", o.lon), 1e7, *I32),
        _i(alt, 1e3, *I32), _i(alt - o.alt, 1e3, *I32), _i(g("vn", 0.0), 100.0, *I16),
        _i(g("ve", 0.0), 100.0, *I16), _i(g("vd", 0.0), 100.0, *I16),
        _cdeg(g("psi", 0.0)) if "psi" in s else 65535)


def _global_position_decode(m, o: Origin) -> dict[str, float]:
    out = {"lat": m.lat * 1e-7, "lon": m.lon * 1e-7, "alt": m.alt * 1e-3,
           "vn": m.vx * 0.01, "ve": m.vy * 0.01, "vd": m.vz * 0.01}
    if m.hdg != 65535:
        out["psi"] = math.remainder(math.radians(m.hdg * 0.01), math.tau)
    return out


_SENSOR_FIELDS = {"xacc": "acc_x", "yacc": "acc_y", "zacc": "acc_z", "xgyro": "p",
                  "ygyro": "q", "zgyro": "r", "xmag": "mag_x", "ymag": "mag_y",
                  "zmag": "mag_z", "abs_pressure": "abs_pressure",
                  "diff_pressure": "diff_pressure", "pressure_alt": "pressure_alt",
                  "temperature": "temperature"}


def _hil_sensor(t: float, s: dict[str, float], o: Origin):
    g = s.get
    return mav.MAVLink_hil_sensor_message(
        mc.usec(t), *(g(q, 0.0) for q in _SENSOR_FIELDS.values()), _HIL_SENSOR_ALL, 0)


def _hil_sensor_decode(m, o: Origin) -> dict[str, float]:
    return {q: getattr(m, f) for f, q in _SENSOR_FIELDS.items()}


_EULER = {"roll": "phi", "pitch": "theta", "yaw": "psi"}
_RATES = {"rollspeed": "p", "pitchspeed": "q", "yawspeed": "r"}
_GEO = {"lat": "lat", "lon": "lon", "alt": "alt"}
_NED = {"vx": "vn", "vy": "ve", "vz": "vd"}

STATE_MESSAGES: dict[str, StateMessage] = {m.name: m for m in (
    StateMessage("ODOMETRY", "time_usec",
                 {"x": "x", "y": "y", "z": "z", **_EULER, "vx": "u", "vy": "v", "vz": "w",
                  **_RATES}, False, lambda t, s, o: mc.odometry(t, s), _odometry_decode),
    StateMessage("HIL_STATE_QUATERNION", "time_usec",
                 {**_EULER, **_RATES, **_GEO, **_NED, "xacc": "acc_x", "yacc": "acc_y",
                  "zacc": "acc_z"}, True, _hil_state, _hil_state_decode),
    StateMessage("LOCAL_POSITION_NED", "time_boot_ms",
                 {"x": "x", "y": "y", "z": "z", **_NED}, False, _local_position,
                 _local_position_decode),
    StateMessage("ATTITUDE", "time_boot_ms", {**_EULER, **_RATES}, False, _attitude,
                 _attitude_decode),
    StateMessage("HIL_GPS", "time_usec", {**_GEO, "vn": "vn", "ve": "ve", "vd": "vd"}, True,
                 _hil_gps, _hil_gps_decode),
    StateMessage("GLOBAL_POSITION_INT", "time_boot_ms", {**_GEO, **_NED, "hdg": "psi"}, True,
                 _global_position, _global_position_decode),
    StateMessage("HIL_SENSOR", "time_usec", dict(_SENSOR_FIELDS), False, _hil_sensor,
                 _hil_sensor_decode),
)}


def stamp_time(msg) -> float | None:
    """The sample time (s) a state or command message carries, from its own stamp."""
    usec = getattr(msg, "time_usec", None)
    if usec is not None:
        return usec * 1e-6
    ms = getattr(msg, "time_boot_ms", None)
    return ms * 1e-3 if ms is not None else None
