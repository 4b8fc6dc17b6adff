"""The plant's peek of the controller's frames (`describe_decoded`, the decoded-message log
fields) gives exactly the description the generic path gives (`describe`): the same dict,
keys in the same order, the same types, for every message type of the fast set over each
field's whole range (NaN and infinities included), and for a seeded stream of answers
through the port with corrupted, truncated and foreign frames among them."""

from __future__ import annotations

import random
import struct
from pathlib import Path

from hypothesis import given, settings
from hypothesis import strategies as st

from hil.binding import load_binding
from hil.impair import Impairment, ImpairmentSpec, link_rng
from hil.impaired_link import ImpairedLink
from hil.link import Frame
from hil.transports.mavlink import codec as mc
from hil.transports.mavlink import fast_codec
from hil.transports.mavlink.plant_port import (
    _DEFAULT_ROLES,
    MavlinkPlantPort,
    describe,
    describe_decoded,
)
from tests.transports.mavlink.test_fast_codec import _ANY, _sender

BINDING = Path(__file__).parents[3] / "fmus" / "hovercraft" / "binding.toml"
BOUND = load_binding(BINDING)


def _port() -> MavlinkPlantPort:
    class Inner:  # no socket: the port only describes here
        def set_peer(self, src: str) -> None: ...

    link = ImpairedLink(Inner(), Impairment(ImpairmentSpec(), link_rng(1, "m", "to_controller")),  # type: ignore[arg-type]
                        Impairment(ImpairmentSpec(), link_rng(1, "m", "to_plant")),
                        observer=lambda d, c: None, clock=lambda: 0.0)
    return MavlinkPlantPort(link, BOUND)


_ROLES = _port().messages  # Case 1's message map (ODOMETRY marks, HIL_ACTUATOR_CONTROLS answers)


@settings(max_examples=400, deadline=None, derandomize=True)
@given(_ANY, st.booleans())
def test_describe_decoded_is_describe(msg, fallback) -> None:
    try:
        data = msg.pack(_sender(1, 191, 7))
    except struct.error:
        return
    codec = mc.MavlinkCodec(1, 1)
    if fallback:  # pymavlink's own parser builds the message
        (got,) = mc.parse_datagram(codec.mav, data)[0]
    else:
        got = fast_codec.parse(data, codec.mav)
    for r in (_DEFAULT_ROLES, _ROLES):
        assert repr(describe_decoded(got, r)) == repr(describe(got, r))


def test_peek_of_a_seeded_stream_is_the_generic_description() -> None:
    """Answers as the controller sends them, some bits flipped, some cut short, some from
    another identity: the port's peek against decode + `describe` frame by frame."""
    rng = random.Random(15)
    port, ctl = _port(), mc.MavlinkCodec(1, mc.CONTROLLER_COMPONENT)
    ref = mc.MavlinkCodec(1, 1)
    kinds = set()
    for k in range(400):
        t = 0.1 * k
        for msg in (mc.named_value(t, "solve_ms", rng.choice([0.4, float("nan"), float("-inf")])),
                    mc.named_value(t, "iters", float(k % 5)),
                    mc.actuator_controls(t, [rng.uniform(-1, 1), float("inf")]),
                    mc.heartbeat("x", onboard_computer=True, booting=k % 3 == 0)):
            data = bytearray(ctl.encode(msg).data)
            roll = rng.random()
            if roll < 0.2:
                data[rng.randrange(len(data))] ^= 1 << rng.randrange(8)
            elif roll < 0.3:
                data = data[:rng.randrange(1, len(data))]
            frame = Frame(bytes(data))
            msgs = ref.decode(frame)
            want = (describe(msgs[0], port.messages) if msgs else
                    {"msg_type": "UNKNOWN", "msg_id": -1, "seq": -1, "fields": {}})
            if msgs and want["msg_type"] == "HEARTBEAT":
                want["control"] = msgs[0].system_status == mc.mav.MAV_STATE_BOOT
            got = port.peek(frame)
            assert repr(got) == repr(want)
            kinds.add(got["msg_type"])
    assert port.receive_errors == 0 and port._peek.receive_errors == ref.receive_errors > 0
    assert {"UNKNOWN", "HEARTBEAT", "NAMED_VALUE_FLOAT", "HIL_ACTUATOR_CONTROLS"} <= kinds
