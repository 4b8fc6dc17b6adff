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
        self.build = _builder(cls, dict(zip(cls.fieldnames, slots, strict=True)))


# a parsed frame's header (`MAVLink_header`'s attributes) from the frame's bytes `d`
_HEADER_FROM = {"msgId": "i", "incompat_flags": "d[2]", "compat_flags": "d[3]", "mlen": "d[1]",
                "seq": "d[4]", "srcSystem": "d[5]", "srcComponent": "d[6]"}


def _header_source() -> str:
    """Statements that make the header `hh` attribute by attribute, in the order its
    constructor writes them (read off one it built), or the constructor's call (an
    expression) if its attributes are not the ones known here."""
    keys = list(vars(mav.MAVLink_header(0)))
    if sorted(keys) != sorted(_HEADER_FROM):
        return "H(i, d[2], d[3], d[1], d[4], d[5], d[6])"
    return "    hh = new(H)\n" + "\n".join(f"    hh.{k} = {_HEADER_FROM[k]}" for k in keys)


def _builder(cls: Any, slots: dict[str, str]) -> Callable[..., Any]:
    """`build(t, d, p, b, c)`: the message pymavlink's parser leaves for the frame `d`
    (unpacked payload `t`, payload slice `p`, buffer `b`, CRC `c`), made without the
    constructors (`cls(...)`, `MAVLink_message.__init__` with a header thrown away, the
    parser's `MAVLink_header`: about half of a frame's parse). Its attributes are written
    one by one in the order and with the values the constructors and the parser give them
    (so instances share their keys as the constructor's do): the names and the constants
    (type name, field names, instance field) are read off a message the constructor built;
    a char array is kept raw (cut at its NUL padding) and as text, as the constructor
    keeps it. `tests/transports/mavlink/test_fast_codec.py` compares every attribute."""
    arrays = dict(zip(cls.ordered_fieldnames, cls.array_lengths, strict=True))
    kinds = dict(zip(cls.fieldnames, cls.fieldtypes, strict=True))
    ref = cls(*[b"" if kinds[f] == "char" else [0] * arrays[f] if arrays[f] else 0
                for f in cls.fieldnames])
    head = _header_source()
    frame = {"_header": "hh" if head.startswith(" ") else head, "_payload": "p",
             "_msgbuf": "b", "_crc": "c", "_signed": "False"}
    consts: dict[str, Any] = {}
    items = []
    text = [f'    r_{f} = {slots[f]}.rstrip(b"\\x00")' for f in cls.fieldnames
            if kinds[f] == "char"]
    for key, val in vars(ref).items():
        if key in frame:
            expr = frame[key]
        elif key in slots and kinds[key] == "char":
            expr = f'r_{key}.split(b"\\x00", 1)[0].decode("ascii", errors="replace")'
        elif key in slots:
            expr = slots[key]
        elif key.startswith("_") and key.endswith("_raw") and key[1:-4] in slots:
            expr = f"r_{key[1:-4]}"
        elif val is None or type(val) in (str, int, bool) or val is cls.fieldnames:
            expr = f"K[{key!r}]"  # the same object in every message of the class
            consts[key] = val
        else:
            raise TypeError(f"{cls.msgname}: {key} = {val!r} is not a known constant")
        items.append(f"    m.{key} = {expr}")
    source = "\n".join(["def build(t, d, p, b, c):", *text,
                         *([head] if head.startswith(" ") else []), "    m = new(cls)",
                         *items, "    return m"])
    scope: dict[str, Any] = {"__builtins__": {"list": list}, "new": object.__new__,
                             "cls": cls, "K": consts, "H": mav.MAVLink_header,
                             "i": int(cls.id)}
    exec(compile(source, "<fast_codec>", "exec"), scope)  # noqa: S102 - the dialect's names
    fn: Callable[..., Any] = scope["build"]
    return fn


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


def _decoded_log_fields_of(cls: Any) -> Callable[[Any], dict]:
    """`LOG_FIELDS[cls]` of a message a parser built, whose values have the types `struct`
    unpacks (an int field an int, a float field a Python float, a char array the text
    its constructor decoded): a float is checked inline (`-inf < x < inf` is `isfinite`
    for a float, False for NaN), an int or a text taken as it is, an array through
    `_log_value`. Not for a message built by hand (a float field may hold an int or a
    numpy number there)."""
    arrays = dict(zip(cls.ordered_fieldnames, cls.array_lengths, strict=True))
    items = []
    for name, kind in zip(cls.fieldnames, cls.fieldtypes, strict=True):
        if arrays[name] and kind != "char":
            items.append(f"{name!r}: v(m.{name})")
        elif kind in ("float", "double"):
            items.append(f"{name!r}: (x if -inf < (x := m.{name}) < inf else None)")
        else:
            items.append(f"{name!r}: m.{name}")
    fn: Callable = eval(compile(f"lambda m: {{{', '.join(items)}}}", "<fast_codec>", "eval"),
                        {"__builtins__": {}, "v": _log_value, "inf": float("inf")})
    return fn


# type -> `LOG_FIELDS`' function for a decoded message of that type (`_decoded_log_fields_of`)
DECODED_LOG_FIELDS: dict[type, Callable[[Any], dict]] = {
    cls: _decoded_log_fields_of(cls) for cls in FAST_TYPES}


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
    buf = bytearray(data)
    # not signed: this parser checks no signatures (the receiver's Verifier does); the
    # payload is pymavlink's own slice of the buffer, kept as it is
    try:
        msg = spec.build(spec.unpacker.unpack(body[:spec.size]), data,
                         buf[6:n - 2 - sig_len], buf, crc)
    except Exception:  # noqa: BLE001 - whatever pymavlink would reject, it reports itself
        return None
    m.total_bytes_received += n
    m.total_packets_received += 1
    if sig_len:
        m.signing.sig_count += 1
    return msg

