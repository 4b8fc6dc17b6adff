"""The fast codec against pymavlink: the same bytes out, the same messages in, for every
message type of its fixed set over each field's whole range; anything else falls back."""

from __future__ import annotations

import math
import struct

from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import common as mav

from hil.link import Frame
from hil.transports.mavlink import codec as mc
from hil.transports.mavlink import fast_codec, signing

_INTS = {"uint8_t": (0, 2**8 - 1), "int8_t": (-2**7, 2**7 - 1),
         "uint16_t": (0, 2**16 - 1), "int16_t": (-2**15, 2**15 - 1),
         "uint32_t": (0, 2**32 - 1), "int32_t": (-2**31, 2**31 - 1),
         "uint64_t": (0, 2**64 - 1), "int64_t": (-2**63, 2**63 - 1)}


def _value(kind: str, n: int) -> st.SearchStrategy:
    if kind == "char":
        return st.binary(max_size=n)
    if kind in _INTS:
        one: st.SearchStrategy = st.integers(*_INTS[kind])
        # zeros often: they exercise MAVLink 2's truncation of the payload's trailing zeros
        one = st.one_of(st.just(0), one)
    elif kind == "float":
        one = st.one_of(st.just(0.0), st.floats(width=32), st.floats(-1e3, 1e3))
    else:  # double
        one = st.one_of(st.just(0.0), st.floats())
    return st.lists(one, min_size=n, max_size=n) if n else one


def _message(cls: type) -> st.SearchStrategy:
    arrays = dict(zip(cls.ordered_fieldnames, cls.array_lengths, strict=True))
    parts = [_value(kind, arrays[name]) for name, kind in
             zip(cls.fieldnames, cls.fieldtypes, strict=True)]
    return st.tuples(*parts).map(lambda args: cls(*args))


def _arguments(cls: type) -> st.SearchStrategy:
    return _message(cls).map(lambda msg: (cls, tuple(
        getattr(msg, f"_{f}_raw", getattr(msg, f)) for f in cls.fieldnames)))


_ANY = st.sampled_from(fast_codec.FAST_TYPES).flatmap(_message)
_ANY_ARGS = st.sampled_from(fast_codec.FAST_TYPES).flatmap(_arguments)
_IDENTITY = st.tuples(st.integers(0, 255), st.integers(0, 255), st.integers(0, 255))


def _sender(system: int, component: int, seq: int, key: bytes | None = None,
            stamp: int = 0) -> mav.MAVLink:
    m = mav.MAVLink(None, srcSystem=system, srcComponent=component)
    m.seq = seq
    if key is not None:
        signing.sign_outgoing(m, key, link_id=7)
        m.signing.timestamp = stamp
    return m


def _same(a: object, b: object) -> bool:
    if isinstance(a, float) and isinstance(b, float):
        return a == b or (math.isnan(a) and math.isnan(b))
    if isinstance(a, list) and isinstance(b, list):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b, strict=True))
    return type(a) is type(b) and a == b


def _state(msg: object) -> dict:
    h = msg.get_header()
    return {"fields": [getattr(msg, f) for f in msg.get_fieldnames()],
            "header": (h.msgId, h.incompat_flags, h.compat_flags, h.mlen, h.seq,
                       h.srcSystem, h.srcComponent),
            "buf": bytes(msg.get_msgbuf()), "payload": bytes(msg.get_payload()),
            "crc": msg.get_crc(), "signed": msg._signed, "type": msg.get_type()}


@settings(max_examples=200, deadline=None, derandomize=True)
@given(_ANY, _IDENTITY)
def test_pack_gives_pymavlinks_bytes_and_packed_state(msg, ident) -> None:
    system, component, seq = ident
    ours, theirs = _sender(system, component, seq), _sender(system, component, seq)
    try:
        expected = msg.pack(theirs)
    except struct.error:  # a value its struct cannot hold: we raise the same
        try:
            fast_codec.pack(msg, ours)
        except struct.error:
            return
        raise AssertionError("pymavlink raised, the fast codec did not") from None
    packed_by_them = _state(msg)
    assert fast_codec.pack(msg, ours) == expected
    assert _state(msg) == packed_by_them
    assert ours.seq == theirs.seq == seq  # pack alone never advances it


@settings(max_examples=100, deadline=None, derandomize=True)
@given(_ANY, _IDENTITY, st.binary(min_size=32, max_size=32), st.integers(0, 2**48 - 2))
def test_signed_frames_match_and_advance_the_timestamp_alike(msg, ident, key, stamp) -> None:
    system, component, seq = ident
    ours = _sender(system, component, seq, key, stamp)
    theirs = _sender(system, component, seq, key, stamp)
    try:
        expected = msg.pack(theirs)
    except struct.error:
        return
    assert fast_codec.pack(msg, ours) == expected
    assert ours.signing.timestamp == theirs.signing.timestamp == stamp + 1


@settings(max_examples=200, deadline=None, derandomize=True)
@given(_ANY_ARGS, _IDENTITY, st.booleans())
def test_pack_fields_gives_the_frame_of_the_message_it_would_build(args, ident,
                                                                    signed) -> None:
    """The answer's path without message objects: the bytes of `cls(*fields).pack`."""
    cls, fields = args
    system, component, seq = ident
    key = bytes(range(32)) if signed else None
    ours = _sender(system, component, seq, key, 1000)
    theirs = _sender(system, component, seq, key, 1000)
    try:
        expected = cls(*fields).pack(theirs)
    except struct.error:
        return
    assert fast_codec.pack_fields(cls, fields, ours) == expected
    assert ours.seq == seq and ours.signing.timestamp == theirs.signing.timestamp


def _packed(msg, ident: tuple[int, int, int], signed: bool) -> bytes | None:
    """The message as a sender of that identity and sequence packs it (signed or not), or
    None when a drawn value does not fit its field."""
    system, component, seq = ident
    sender = _sender(system, component, seq, bytes(range(32)) if signed else None, 99)
    try:
        return msg.pack(sender)
    except struct.error:
        return None


@settings(max_examples=200, deadline=None, derandomize=True)
@given(_ANY, _IDENTITY, st.booleans())
def test_parse_builds_the_message_pymavlink_decodes(msg, ident, signed) -> None:
    data = _packed(msg, ident, signed)
    if data is None:
        return
    ours, theirs = mav.MAVLink(None), mav.MAVLink(None)
    theirs.robust_parsing = True
    got, expected = fast_codec.parse(data, ours), theirs.parse_buffer(data)[0]
    a, b = _state(got), _state(expected)
    assert _same(a.pop("fields"), b.pop("fields"))
    assert a == b
    assert (ours.total_packets_received, ours.total_bytes_received, ours.signing.sig_count) \
        == (theirs.total_packets_received, theirs.total_bytes_received,
            theirs.signing.sig_count)


def test_other_messages_and_damaged_frames_fall_back_to_pymavlink() -> None:
    m = _sender(1, 1, 5)
    other = mav.MAVLink_ping_message(12, 3, 0, 0)
    assert not fast_codec.handles(other) and fast_codec.pack(other, m) is None
    assert fast_codec.parse(other.pack(m), mav.MAVLink(None)) is None
    good = mc.named_value(1.5, "solve_ms", 0.25).pack(m)
    bad_crc = good[:-1] + bytes([good[-1] ^ 0x55])
    two = good + good
    for data in (bad_crc, two, good[:-1], b"\x00" + good[1:]):
        assert fast_codec.parse(data, mav.MAVLink(None)) is None
    # through the codec: the fallback counts the damaged one, as before
    codec = mc.MavlinkCodec(1, 191)
    assert [x.get_type() for x in codec.decode(Frame(two))] == ["NAMED_VALUE_FLOAT"] * 2
    assert codec.decode(Frame(bad_crc)) == [] and codec.receive_errors == 1
    assert codec.decode(Frame(good))[0].name == "solve_ms"


def test_codec_frames_and_sequence_are_pymavlinks() -> None:
    """A codec's stream (seq advancing, wrapping) is what plain pymavlink packing gives."""
    codec = mc.MavlinkCodec(1, 1)
    ref = _sender(1, 1, 0)
    state = {"x": 1.0, "y": -2.0, "psi": 0.3, "u": 0.5, "r": -0.1}
    for k in range(300):
        msg = mc.odometry(0.1 * k, state) if k % 3 else mc.heartbeat("surface_boat")
        assert codec.encode(msg).data == msg.pack(ref)
        ref.seq = (ref.seq + 1) % 256


@settings(max_examples=300, deadline=None, derandomize=True)
@given(_ANY, _IDENTITY, st.booleans())
def test_parse_leaves_every_attribute_as_pymavlinks_constructor_and_parser(
        msg, ident, signed) -> None:
    """The message is built without its constructor: every attribute, in the same order,
    of the same type and value (the header's too), the class's constants the same objects."""
    data = _packed(msg, ident, signed)
    if data is None:
        return
    theirs = mav.MAVLink(None)
    theirs.robust_parsing = True
    got, expected = fast_codec.parse(data, mav.MAVLink(None)), theirs.parse_buffer(data)[0]
    a, b = vars(got), vars(expected)
    assert type(got) is type(expected) and list(a) == list(b)
    for key, val in b.items():
        if key == "_header":
            assert vars(a[key]) == vars(val)
        else:
            assert _same(a[key], val), key
    assert a["_fieldnames"] is type(got).fieldnames
    if signed:  # pymavlink's parser without a key checks nothing either
        assert a["_signed"] is False
