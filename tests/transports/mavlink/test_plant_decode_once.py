"""The plant decodes each answer frame once: a delivered copy with the bytes it was peeked
with takes the peeked messages; a corrupted copy is decoded as received (its CRC fails and
is counted) and a duplicate's second copy is decoded again, so both apply."""

from __future__ import annotations

import dataclasses
from pathlib import Path

from hil.binding import load_binding
from hil.impair import Impairment, ImpairmentSpec, link_rng
from hil.impaired_link import ImpairedLink
from hil.plant_port import Command, Telemetry
from hil.transports.mavlink import codec as mc
from hil.transports.mavlink.links.base import Address
from hil.transports.mavlink.links.udp import UdpLink
from hil.transports.mavlink.plant_port import MavlinkPlantPort

BINDING = Path(__file__).parents[3] / "fmus" / "hovercraft" / "binding.toml"


def _port(to_plant: ImpairmentSpec) -> tuple[MavlinkPlantPort, ImpairedLink]:
    inner = UdpLink.listen(Address("udp", "127.0.0.1", 0))
    link = ImpairedLink(inner, Impairment(ImpairmentSpec(), link_rng(1, "mav0", "to_controller")),
                        Impairment(to_plant, link_rng(1, "mav0", "to_plant")),
                        observer=lambda direction, copy: None, clock=lambda: 0.0)
    return MavlinkPlantPort(link, load_binding(BINDING)), link


def _answer(t: float) -> list:
    ctrl = mc.MavlinkCodec(mc.PLANT_SYSTEM, mc.CONTROLLER_COMPONENT)
    return [(ctrl.encode(mc.named_value(t, "solve_ms", 0.5)), 0.0),
            (ctrl.encode(mc.actuator_controls(t, [0.25, -0.5])), 0.0)]


def _deliver(port: MavlinkPlantPort, t: float) -> list:
    got: list = []
    port.deliver(t + 1.0, got.append)
    return got


def test_an_intact_copy_takes_the_peeked_messages_once() -> None:
    port, link = _port(ImpairmentSpec())
    try:
        metas = port.accept(_answer(0.1), 0.1)
        assert port.answered(metas, 0.1)
        got = _deliver(port, 0.1)
        assert [type(x) for x in got] == [Telemetry, Command]
        assert got[0].name == "solve_ms" and got[0].value == 0.5
        assert port.receive_errors == 0 and port._peeked == {}  # nothing left behind
    finally:
        link.inner.close()


def test_a_corrupted_copy_is_decoded_as_received_and_fails_its_crc() -> None:
    port, link = _port(ImpairmentSpec(corrupt=1.0))
    try:
        port.accept(_answer(0.1), 0.1)
        assert _deliver(port, 0.1) == []  # every copy damaged: nothing applies
        assert port.receive_errors == 2
    finally:
        link.inner.close()


def test_both_copies_of_a_duplicated_answer_apply() -> None:
    port, link = _port(ImpairmentSpec(duplicate=1.0))
    try:
        port.accept(_answer(0.1), 0.1)
        got = _deliver(port, 0.1)
        assert sorted(type(x).__name__ for x in got) == ["Command"] * 2 + ["Telemetry"] * 2
        assert port.receive_errors == 0
    finally:
        link.inner.close()


def test_a_frame_with_trailing_junk_is_decoded_again_so_its_error_counts() -> None:
    """The peek's own decode saw the junk; the delivery must count it as a receiver does."""
    port, link = _port(ImpairmentSpec())
    try:
        (good, _), (cmd, _) = _answer(0.1)
        junky = dataclasses.replace(cmd, data=cmd.data + b"\xfd\x01\x02")
        port.accept([(good, 0.0), (junky, 0.0)], 0.1)
        got = _deliver(port, 0.1)
        assert [type(x) for x in got] == [Telemetry, Command]  # the command still applies
        assert port.receive_errors == 1 and port._peeked == {}
    finally:
        link.inner.close()
