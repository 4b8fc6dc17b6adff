"""The plant's own frames are described without their fields when sent and get them when a
copy is logged: every copy the observer sees (delivered, dropped, a duplicate's second,
POWEROFF past the impairment) carries the fields `describe` would have given at the send."""

from __future__ import annotations

import socket
from pathlib import Path

from hil.binding import load_binding
from hil.impair import Copy, Impairment, ImpairmentSpec, link_rng
from hil.impaired_link import ImpairedLink
from hil.transports.mavlink import codec as mc
from hil.transports.mavlink.links.base import Address
from hil.transports.mavlink.links.udp import UdpLink
from hil.transports.mavlink.plant_port import MavlinkPlantPort, describe

BINDING = Path(__file__).parents[3] / "fmus" / "hovercraft" / "binding.toml"
STATE = {"x": 1.5, "y": -0.25, "psi": 0.7, "u": 0.3, "v": 0.02, "r": -0.01}


def _port(spec: ImpairmentSpec) -> tuple[MavlinkPlantPort, ImpairedLink, list, socket.socket]:
    seen: list[tuple[str, Copy, dict]] = []
    inner = UdpLink.listen(Address("udp", "127.0.0.1", 0))
    peer = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    peer.bind(("127.0.0.1", 0))
    inner.peer = peer.getsockname()
    link = ImpairedLink(inner, Impairment(spec, link_rng(3, "mav0", "to_controller")),
                        Impairment(ImpairmentSpec(), link_rng(3, "mav0", "to_plant")),
                        observer=lambda d, c: seen.append((d, c, dict(c.meta["fields"]))),
                        clock=lambda: 0.0)
    return MavlinkPlantPort(link, load_binding(BINDING)), link, seen, peer


def _expected(port: MavlinkPlantPort, t: float) -> dict:
    """The fields of the sample's ODOMETRY as the port builds it."""
    (msg,) = port.messages.sample(t, STATE)
    return describe(msg, port.messages)["fields"]


def test_each_logged_copy_has_the_fields_of_the_message_sent() -> None:
    port, link, seen, peer = _port(ImpairmentSpec(duplicate=1.0))
    try:
        want = _expected(MavlinkPlantPort(link, load_binding(BINDING)), 0.1)
        port.send_sample(0.1, STATE)
        assert seen == []  # nothing logged before its fate is decided
        copies = [link.next_to_controller(1.0), link.next_to_controller(1.0)]
        assert all(c is not None and "fields" not in c.meta for c in copies)
        for c in copies:
            link.deliver_one(c)
        assert [d for d, _, _ in seen] == ["to_controller"] * 2
        assert [f for _, _, f in seen] == [want, want]
        assert want["time_usec"] == 100000 and want["pose_covariance"][0] is None
        assert seen[0][1].meta["sample_t"] == 100000 * 1e-6 and seen[0][1].meta["is_sample"]
        port.send_poweroff(0.2)  # past the impairment, logged at once
        assert seen[-1][2]["system_status"] == mc.mav.MAV_STATE_POWEROFF
    finally:
        link.inner.close()
        peer.close()


def test_a_dropped_copy_is_logged_with_its_fields() -> None:
    port, link, seen, peer = _port(ImpairmentSpec(loss=1.0))
    try:
        port.send_heartbeat(0.0)
        assert len(seen) == 1 and seen[0][1].fate == "dropped"
        assert seen[0][2]["type"] == mc.VEHICLE_TYPES["surface_boat"]
        assert seen[0][2] == mc.log_fields(mc.heartbeat("surface_boat"))
    finally:
        link.inner.close()
        peer.close()
