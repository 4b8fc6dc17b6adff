"""Pack and parse the few MAVLink 2 messages a lockstep loop sends every sample, without
pymavlink's per-byte parser: one precompiled `struct` per message type, the CRC by fastcrc.

Why: a Case 1 sample is one ODOMETRY out and three NAMED_VALUE_FLOAT plus the command back,
and pymavlink's pack and parse (a state machine in Python, a header object per call) were a
large part of the CPU both processes spend outside the FMU and the solve. The frames are the
log's raw bytes, so they must not change: `pack` writes exactly what pymavlink's `pack`
writes (sequence number, trailing-zero truncation, CRC extra, signature when signing is on)
and sets the same packed state on the message; `parse` builds the message pymavlink's
`decode` would. Anything else (another message type, a damaged or concatenated datagram, a
receiver that checks signatures) answers None, and the caller falls back to pymavlink, which
also counts the error: the fast path never decides that a frame is bad.
"""

from __future__ import annotations

import hashlib
import struct
from collections.abc import Callable
from math import isfinite
from typing import Any

from fastcrc.crc16 import mcrf4xx
from pymavlink.dialects.v20 import common as mav

_HEADER = struct.Struct("<BBBBBBBHB")
_CRC = struct.Struct("<H")
_SIGN = struct.Struct("<BQ")
_MAGIC = mav.PROTOCOL_MARKER_V2
_SIGNED = mav.MAVLINK_IFLAG_SIGNED
_SIGNATURE_LEN = mav.MAVLINK_SIGNATURE_BLOCK_LEN

# The fixed set: what the shipped lockstep scenarios send every sample (state, telemetry,
# commands, heartbeats). Each is checked byte for byte against pymavlink in the tests.
FAST_TYPES: tuple[type, ...] = (
    mav.MAVLink_heartbeat_message,
    mav.MAVLink_odometry_message,
    mav.MAVLink_named_value_float_message,
    mav.MAVLink_hil_actuator_controls_message,
    mav.MAVLink_hil_state_quaternion_message,
    mav.MAVLink_set_attitude_target_message,
    mav.MAVLink_set_position_target_local_ned_message,
    mav.MAVLink_attitude_message,
    mav.MAVLink_local_position_ned_message,
)


class _Spec:
    """One message type: its struct, CRC extra and how its fields map to the wire."""

    def __init__(self, cls: Any) -> None:
        self.cls = cls
        self.msg_id = int(cls.id)
        self.unpacker: struct.Struct = cls.unpacker
        self.size = self.unpacker.size
        self.extra = bytes((cls.crc_extra,))
        types = dict(zip(cls.fieldnames, cls.fieldtypes, strict=True))
        # wire order, as pymavlink's generated `pack` reads them: arrays element by element
        # (a short list raises as there), char arrays as their raw bytes
        wire, by_arg = [], []  # from the message; from the constructor's arguments
        for name, n in zip(cls.ordered_fieldnames, cls.array_lengths, strict=True):
            if types[name] == "char":
                wire.append(f"m._{name}_raw" if n else f"m.{name}")
                by_arg.append(name)  # given as its bytes
            else:
                items = [f"{name}[{i}]" for i in range(n)] if n else [name]
                wire += [f"m.{x}" for x in items]
                by_arg += items
        self.values: Callable[[Any], tuple] = _compiled(f"lambda m: ({', '.join(wire)},)")
        self.wire: Callable[..., tuple] = _compiled(
            f"lambda {', '.join(cls.fieldnames)}: ({', '.join(by_arg)},)")
        # constructor order: each field's slot(s) in the unpacked tuple, as pymavlink's decode
        lengths = cls.lengths
        slots = []
        for o in cls.orders:
            tip, n = sum(lengths[:o]), lengths[o]
            slots.append(f"t[{tip}]" if n == 1 else f"list(t[{tip}:{tip + n}])")
        self._fields: Callable[[tuple], list] = _compiled(f"lambda t: [{', '.join(slots)}]")
        self.has_text = any(t == "char" for t in cls.fieldtypes)

    def fields(self, t: tuple) -> list:
        """Constructor arguments from the unpacked payload, strings cut at their first NUL
        padding as pymavlink cuts them."""
        out = self._fields(t)
        if self.has_text:
            out = [v.rstrip(b"\x00") if isinstance(v, bytes) else v for v in out]
        return out


def _compiled(source: str) -> Callable:
    """A lambda from the dialect's own field names (identifiers only: no user text)."""
    fn: Callable = eval(compile(source, "<fast_codec>", "eval"), {"__builtins__": {"list": list}})
    return fn


_BY_CLASS: dict[type, _Spec] = {cls: _Spec(cls) for cls in FAST_TYPES}
_BY_ID: dict[int, _Spec] = {s.msg_id: s for s in _BY_CLASS.values()}


def _log_value(val: Any) -> Any:
    """One field as `codec.log_fields` writes it: NaN and infinities None, bytes as text.
    A list whose sum is finite has no NaN or infinity in it (either would carry into the
    sum), so it is copied as it is: the same list the element-by-element check builds."""
    if isinstance(val, float):
        return val if isfinite(val) else None
    if isinstance(val, list):
        try:
            if isfinite(sum(val)):
                return list(val)
        except (TypeError, OverflowError):
            pass
        return [v if not isinstance(v, float) or isfinite(v) else None for v in val]
    if isinstance(val, bytes):
        return val.decode(errors="replace").rstrip("\x00")
    return val


def _log_fields_of(cls: Any) -> Callable[[Any], dict]:
    """The log's fields of a message of `cls`: one dict display over its field names (in
    `get_fieldnames()` order), each value through `_log_value`."""
    items = ", ".join(f"{name!r}: v(m.{name})" for name in cls.fieldnames)
    fn: Callable = eval(compile(f"lambda m: {{{items}}}", "<fast_codec>", "eval"),
                        {"__builtins__": {}, "v": _log_value})
    return fn


# type -> its fields for the log (`codec.log_fields`), for the fixed set
LOG_FIELDS: dict[type, Callable[[Any], dict]] = {cls: _log_fields_of(cls) for cls in FAST_TYPES}


def handles(msg: Any) -> bool:
    """Whether `pack` takes this message (its exact pymavlink class is in the fixed set)."""
    return type(msg) in _BY_CLASS


def pack(msg: Any, m: mav.MAVLink) -> bytes | None:
    """The frame pymavlink's `msg.pack(m)` would give (with `m`'s sequence number, identity
    and signing state, the signing timestamp advanced as pymavlink advances it), or None
    for a message outside the fixed set. Like pymavlink, it leaves `m.seq` alone."""
    spec = _BY_CLASS.get(type(msg))
    if spec is None:
        return None
    body, buf, crc, flags = _frame(spec, spec.unpacker.pack(*spec.values(msg)), m)
    mid = spec.msg_id
    msg._payload = body
    msg._header = mav.MAVLink_header(mid, flags, 0, len(body), m.seq, m.srcSystem,
                                     m.srcComponent)
    msg._msgbuf = bytearray(buf)
    msg._crc = crc
    return buf


def pack_fields(cls: type, fields: tuple, m: mav.MAVLink) -> bytes:
    """`pack` of the message `cls(*fields)` (a class of the fixed set; char arrays as
    bytes): the same frame, without building the message object, for a sender that keeps
    only the bytes."""
    spec = _BY_CLASS[cls]
    return _frame(spec, spec.unpacker.pack(*spec.wire(*fields)), m)[1]


def _frame(spec: _Spec, payload: bytes, m: mav.MAVLink) -> tuple[bytes, bytes, int, int]:
    """(truncated payload, frame, CRC, incompat flags) of one payload with `m`'s state."""
    body = payload.rstrip(b"\x00") or payload[:1]  # MAVLink 2 truncation, never below 1 byte
    signing = m.signing
    flags = _SIGNED if signing.sign_outgoing else 0
    mid = spec.msg_id
    header = _HEADER.pack(_MAGIC, len(body), flags, 0, m.seq, m.srcSystem, m.srcComponent,
                          mid & 0xFFFF, mid >> 16)
    crc = mcrf4xx(spec.extra, mcrf4xx(header[1:] + body, 0xFFFF))
    buf = header + body + _CRC.pack(crc)
    if flags:
        buf += _SIGN.pack(signing.link_id, signing.timestamp)[:7]
        buf += hashlib.sha256(signing.secret_key + buf).digest()[:6]
        signing.timestamp += 1
    return body, buf, crc, flags


def parse(data: bytes, m: mav.MAVLink) -> Any | None:
    """The message of a datagram holding exactly one intact MAVLink 2 frame of the fixed set,
    as pymavlink's parser `m` would return it (its counters moved as it moves them), or None:
    let pymavlink parse it (anything else, or anything wrong, including a bad CRC)."""
    n = len(data)
    if n < 12 or data[0] != _MAGIC or m.signing.secret_key is not None:
        return None
    mlen, flags = data[1], data[2]
    if flags & ~_SIGNED:
        return None
    sig_len = _SIGNATURE_LEN if flags & _SIGNED else 0
    if n != 12 + mlen + sig_len:
        return None
    spec = _BY_ID.get(data[7] | data[8] << 8 | data[9] << 16)
    if spec is None:
        return None
    end = 10 + mlen
    crc = data[end] | data[end + 1] << 8
    if mcrf4xx(spec.extra, mcrf4xx(data[1:end], 0xFFFF)) != crc:
        return None
    body = data[10:end]
    if mlen < spec.size:
        body += bytes(spec.size - mlen)
    try:
        msg = spec.cls(*spec.fields(spec.unpacker.unpack(body[:spec.size])))
    except Exception:  # noqa: BLE001 - whatever pymavlink would reject, it reports itself
        return None
    buf = bytearray(data)
    msg._signed = False  # this parser checks no signatures (the receiver's Verifier does)
    msg._msgbuf = buf
    msg._payload = buf[6:n - 2 - sig_len]  # pymavlink's own slice, kept as it is
    msg._crc = crc
    msg._header = mav.MAVLink_header(spec.msg_id, flags, data[3], mlen, data[4], data[5],
                                     data[6])
    m.total_bytes_received += n
    m.total_packets_received += 1
    if sig_len:
        m.signing.sig_count += 1
    return msg

