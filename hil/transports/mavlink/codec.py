"""MAVLink 2 (common dialect) codec and the field maps of hilbench's message contracts.

The plant is the vehicle (system 1, component 1); a controller is the onboard computer
(component 191). State goes out as ODOMETRY in local NED with body-frame (FRD) velocities;
commands come back as HIL_ACTUATOR_CONTROLS normalised to -1..1; every command carries the
`time_usec` of the sample it answers.
"""

from __future__ import annotations

import math

from pymavlink.dialects.v20 import common as mav

from hil.link import Frame
from hil.transports.mavlink import fast_codec

PLANT_SYSTEM, PLANT_COMPONENT = 1, 1
CONTROLLER_COMPONENT = mav.MAV_COMP_ID_ONBOARD_COMPUTER

# Signal names the ODOMETRY contract knows, in the field order of the message.
POSE_SIGNALS = ("x", "y", "z", "phi", "theta", "psi")
TWIST_SIGNALS = ("u", "v", "w", "p", "q", "r")

VEHICLE_TYPES = {
    "generic": mav.MAV_TYPE_GENERIC,
    "surface_boat": mav.MAV_TYPE_SURFACE_BOAT,
    "submarine": mav.MAV_TYPE_SUBMARINE,
    "helicopter": mav.MAV_TYPE_HELICOPTER,
    "tricopter": mav.MAV_TYPE_TRICOPTER,
    "ground_rover": mav.MAV_TYPE_GROUND_ROVER,
}

_UNKNOWN_COV = [math.nan] + [0.0] * 20  # first element NaN: covariance unknown (MAVLink spec)


class MavlinkCodec:
    """Encode messages to frames and parse frames to messages for one MAVLink identity."""

    def __init__(self, system: int, component: int, signing_key: bytes | None = None) -> None:
        """`signing_key`: sign every frame encoded (MAVLink 2 signing). Decoding never checks
        signatures here: receivers check them once, as frames arrive (`signing.Verifier`),
        before the impairment layer may duplicate or reorder a copy."""
        self._mav = mav.MAVLink(None, srcSystem=system, srcComponent=component)
        self._mav.robust_parsing = True
        self._rx = self._mav
        self._signed = signing_key is not None
        if signing_key is not None:
            from hil.transports.mavlink import signing

            signing.sign_outgoing(self._mav, signing_key)
            self._rx = mav.MAVLink(None, srcSystem=system, srcComponent=component)
            self._rx.robust_parsing = True

    @property
    def mav(self) -> mav.MAVLink:
        return self._mav

    @property
    def receive_errors(self) -> int:
        """Packets the parser rejected (bad CRC, bad length): the corruption counter."""
        return self._rx.total_receive_errors

    def encode(self, msg) -> Frame:
        """Pack with this sender's sequence number, then advance it (pack alone does not).
        The loop's own messages go through `fast_codec` (the same bytes), others pymavlink."""
        m = self._mav
        if self._signed:
            from hil.transports.mavlink.signing import stamp

            stamp(m)
        data = fast_codec.pack(msg, m)
        frame = Frame(msg.pack(m) if data is None else data)
        m.seq = (m.seq + 1) % 256
        return frame

    def encode_fields(self, cls: type, fields: tuple) -> bytes:
        """`encode(cls(*fields))` for a class of `fast_codec`'s fixed set: the same bytes,
        the sequence number advanced, no message object built."""
        m = self._mav
        if self._signed:
            from hil.transports.mavlink.signing import stamp

            stamp(m)
        data = fast_codec.pack_fields(cls, fields, m)
        m.seq = (m.seq + 1) % 256
        return data

    def decode(self, frame: Frame) -> list:
        """The messages of one datagram. A datagram is parsed on its own: bytes left over
        from a damaged packet are counted as an error and dropped, never carried into the
        next datagram."""
        m = self._rx
        one = fast_codec.parse(frame.data, m)  # one intact frame of the loop's messages
        if one is not None:
            return [one]
        msgs, raised, leftover = parse_datagram(m, frame.data)
        m.total_receive_errors += raised + leftover
        good = [x for x in msgs if not isinstance(x, mav.MAVLink_unknown)
                and x.get_type() != "BAD_DATA"]
        # an unknown message id cannot be CRC-checked (no CRC_EXTRA): from a peer that speaks
        # this dialect it is a damaged id, so it counts as an error like a bad CRC
        if len(good) < len(msgs):
            m.total_receive_errors += sum(isinstance(x, mav.MAVLink_unknown) for x in msgs)
        return good


def parse_datagram(parser: mav.MAVLink, data: bytes) -> tuple[list, bool, bool]:
    """(messages, the parser raised, bytes were left over) of one datagram parsed on its own
    with a pymavlink parser, whose buffer is then reset: nothing of a damaged packet carries
    into the next datagram. What raised leaves no messages."""
    try:
        msgs = parser.parse_buffer(data) or []
        raised = False
    except (mav.MAVError, ValueError, IndexError):
        msgs, raised = [], True
    leftover = parser.buf_len() > 0
    parser.buf, parser.buf_index = bytearray(), 0
    parser.expected_length = mav.HEADER_LEN_V1 + 2
    return msgs, raised, leftover


def euler_to_quaternion(phi: float, theta: float, psi: float) -> list[float]:
    """ZYX Euler angles -> [w, x, y, z], the order MAVLink uses."""
    cr, sr = math.cos(phi / 2), math.sin(phi / 2)
    cp, sp = math.cos(theta / 2), math.sin(theta / 2)
    cy, sy = math.cos(psi / 2), math.sin(psi / 2)
    return [cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy]


def quaternion_to_euler(q) -> tuple[float, float, float]:
    w, x, y, z = q
    phi = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    theta = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
    psi = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return phi, theta, psi


def usec(t: float) -> int:
    """Simulation seconds -> integer microseconds, rounded so t = k h maps exactly."""
    return int(round(t * 1e6))


def odometry(t: float, state: dict[str, float]):
    """ODOMETRY for a sample; signals the plant lacks are sent as 0."""
    g = state.get
    q = euler_to_quaternion(g("phi", 0.0), g("theta", 0.0), g("psi", 0.0))
    return mav.MAVLink_odometry_message(
        usec(t), mav.MAV_FRAME_LOCAL_NED, mav.MAV_FRAME_BODY_FRD,
        g("x", 0.0), g("y", 0.0), g("z", 0.0), q, g("u", 0.0), g("v", 0.0), g("w", 0.0),
        g("p", 0.0), g("q", 0.0), g("r", 0.0), _UNKNOWN_COV, _UNKNOWN_COV, 0,
        mav.MAV_ESTIMATOR_TYPE_NAIVE, 100)


def state_from_odometry(msg) -> tuple[float, dict[str, float]]:
    """Controller side: (sample time, signals) from an ODOMETRY message."""
    phi, theta, psi = quaternion_to_euler(msg.q)
    return msg.time_usec * 1e-6, {
        "x": msg.x, "y": msg.y, "z": msg.z, "phi": phi, "theta": theta, "psi": psi,
        "u": msg.vx, "v": msg.vy, "w": msg.vz,
        "p": msg.rollspeed, "q": msg.pitchspeed, "r": msg.yawspeed,
    }


def actuator_controls(sample_t: float, controls: list[float]):
    padded = [float(c) for c in controls] + [0.0] * (16 - len(controls))
    return mav.MAVLink_hil_actuator_controls_message(
        usec(sample_t), padded[:16], mav.MAV_MODE_FLAG_HIL_ENABLED, 0)


def heartbeat(vehicle: str, onboard_computer: bool = False, booting: bool = False):
    """A controller announces itself with system_status BOOT until it has a first sample:
    those announcements are paced by the wall clock, everything after by sample time."""
    if onboard_computer:
        state = mav.MAV_STATE_BOOT if booting else mav.MAV_STATE_ACTIVE
        return mav.MAVLink_heartbeat_message(mav.MAV_TYPE_ONBOARD_CONTROLLER,
                                             mav.MAV_AUTOPILOT_INVALID, 0, 0, state, 3)
    return mav.MAVLink_heartbeat_message(VEHICLE_TYPES.get(vehicle, mav.MAV_TYPE_GENERIC),
                                         mav.MAV_AUTOPILOT_GENERIC,
                                         mav.MAV_MODE_FLAG_HIL_ENABLED, 0,
                                         mav.MAV_STATE_ACTIVE, 3)


def named_value(sample_t: float, name: str, value: float):
    """Controller telemetry; time_boot_ms is the answered sample's time."""
    return mav.MAVLink_named_value_float_message(int(round(sample_t * 1e3)),
                                                 name.encode()[:10], float(value))


def log_fields(msg) -> dict:
    """Decoded fields for the log: JSON-safe (NaN -> None, names as text). The loop's own
    messages (`fast_codec`'s set) through one compiled dict display per type: the same
    dict, without the loop over field names (each frame the plant logs is described on the
    round trip's path)."""
    fast = fast_codec.LOG_FIELDS.get(type(msg))
    if fast is not None:
        return fast(msg)
    return log_fields_generic(msg)


def log_fields_generic(msg) -> dict:
    """`log_fields` for any message: the reference the compiled ones are tested against."""
    out = {}
    for name in msg.get_fieldnames():
        val = getattr(msg, name)
        if isinstance(val, float):
            val = val if math.isfinite(val) else None
        elif isinstance(val, list):
            val = [v if not isinstance(v, float) or math.isfinite(v) else None for v in val]
        elif isinstance(val, bytes):
            val = val.decode(errors="replace").rstrip("\x00")
        out[name] = val
    return out
