"""The plant ports' decoders under garbage: random bytes, truncated frames, flipped bits (a
bad CRC for MAVLink; for CAN, whose CRC the bus checks, a corrupted payload, a wrong length
or an unknown ID). No exception, and every bad frame is counted (MAVLink `receive_errors`,
CAN `rejections`). Derandomized, a bounded number of examples each."""

from __future__ import annotations

from pathlib import Path

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from hil.link import Frame
from hil.transports.can.binding import load_can_binding
from hil.transports.can.codec import CanCodec, CanProtocol
from hil.transports.mavlink import codec as mc

ROOT = Path(__file__).resolve().parents[2]
ROV_BINDING = ROOT / "fmus" / "rov" / "binding.toml"
FUZZ = settings(max_examples=1500, deadline=60_000, derandomize=True, database=None,
                suppress_health_check=[HealthCheck.too_slow])


def _valid_mavlink(sender: mc.MavlinkCodec, which: int, t: float) -> bytes:
    msgs = [
        mc.odometry(t, {"x": 1.0, "y": -2.0, "psi": 0.3, "u": 0.5}),
        mc.actuator_controls(t, [0.1, -0.2, 0.3]),
        mc.heartbeat("rov", onboard_computer=True, booting=which % 2 == 0),
        mc.named_value(t, "ref_x", 1.5),
    ]
    return sender.encode(msgs[which % len(msgs)]).data


SENDER = mc.MavlinkCodec(1, 1)
VALID = st.builds(_valid_mavlink, st.just(SENDER), st.integers(0, 3),
                  st.floats(0, 1e4, allow_nan=False))


def _decode(data: bytes) -> tuple[list, int]:
    """(messages, errors counted) of one datagram through a fresh plant-side codec."""
    rx = mc.MavlinkCodec(1, 200)
    before = rx.receive_errors
    msgs = rx.decode(Frame(data))
    return msgs, rx.receive_errors - before


@FUZZ
@given(st.binary(min_size=1, max_size=600))
def test_mavlink_random_bytes(data: bytes) -> None:
    msgs, errors = _decode(data)
    assert msgs or errors >= 1, "a datagram with no good message is counted"


@FUZZ
@given(VALID, st.data())
def test_mavlink_truncated_frame(frame: bytes, data) -> None:
    cut = data.draw(st.integers(1, len(frame) - 1))
    msgs, errors = _decode(frame[:cut])
    assert msgs == [] and errors >= 1


@FUZZ
@given(VALID, st.data())
def test_mavlink_flipped_bit_is_a_bad_crc(frame: bytes, data) -> None:
    bit = data.draw(st.integers(0, 8 * len(frame) - 1))
    bad = bytearray(frame)
    bad[bit // 8] ^= 1 << (bit % 8)
    msgs, errors = _decode(bytes(bad))
    assert msgs == [] and errors >= 1, f"bit {bit} of {len(frame)} bytes"


@FUZZ
@given(VALID, st.binary(min_size=1, max_size=40), VALID)
def test_mavlink_garbage_between_good_frames(a: bytes, junk: bytes, b: bytes) -> None:
    """Garbage inside one datagram never raises; the datagram is counted as damaged unless
    every byte of it belonged to good packets."""
    msgs, errors = _decode(a + junk + b)
    assert len(msgs) <= 3
    assert errors >= 1 or len(msgs) >= 2


def test_mavlink_good_frames_count_no_error() -> None:
    sender = mc.MavlinkCodec(1, 1)
    for i in range(8):
        msgs, errors = _decode(_valid_mavlink(sender, i, 0.1 * i))
        assert len(msgs) == 1 and errors == 0


CAN_BINDING = load_can_binding(ROV_BINDING)
PROTOCOL = CanProtocol(CAN_BINDING)
IDS = sorted(PROTOCOL.codec.frame_lengths())
CAN_IDS = st.one_of(st.sampled_from(IDS), st.integers(0, 0x1FFFFFFF), st.none())


def _fresh() -> CanProtocol:
    return CanProtocol(CAN_BINDING)


def _check_can(proto: CanProtocol, frame: Frame) -> None:
    before = proto.codec.rejections.total
    decoded = proto.decode(frame)
    counted = proto.codec.rejections.total - before
    if decoded is None:
        assert counted == 1, "a rejected frame is counted once"
        return
    assert counted == 0
    proto.state_values(decoded)  # what the plant port does with a good frame: no exception
    proto.command_value(decoded)


@FUZZ
@given(CAN_IDS, st.binary(max_size=64))
def test_can_random_frames(can_id: int | None, data: bytes) -> None:
    _check_can(PROTOCOL, Frame(data, can_id))


@FUZZ
@given(st.sampled_from(IDS), st.data())
def test_can_truncated_and_corrupted_frames(can_id: int, data) -> None:
    length = PROTOCOL.codec.frame_lengths()[can_id]
    payload = bytearray(data.draw(st.binary(min_size=length, max_size=length)))
    how = data.draw(st.sampled_from(["truncate", "extend", "flip"]))
    if how == "truncate" and length:
        frame = Frame(bytes(payload[:data.draw(st.integers(0, length - 1))]), can_id)
    elif how == "extend" or not length:
        frame = Frame(bytes(payload) + data.draw(st.binary(min_size=1, max_size=8)), can_id)
    else:
        bit = data.draw(st.integers(0, 8 * length - 1))
        payload[bit // 8] ^= 1 << (bit % 8)
        frame = Frame(bytes(payload), can_id)
    proto = _fresh()
    before = proto.codec.rejections.total
    _check_can(proto, frame)
    if how != "flip":
        assert proto.codec.rejections.counts["wrong_length"] == 1
        assert proto.codec.rejections.total == before + 1


def test_can_codec_counts_by_reason() -> None:
    codec = CanCodec(CAN_BINDING.dbc)
    assert codec.decode(Frame(b"\x00", 0x7FF if 0x7FF not in IDS else 0x7FE)) is None
    assert codec.decode(Frame(b"", None)) is None
    some = IDS[0]
    assert codec.decode(Frame(b"\x00" * 65, some)) is None
    assert codec.rejections.counts["unknown_id"] == 2
    assert codec.rejections.counts["wrong_length"] == 1
