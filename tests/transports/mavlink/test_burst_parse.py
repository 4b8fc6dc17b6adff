"""The controller's answer burst (one sendmmsg, one datagram per frame) and the one
parse-a-datagram helper the codec, the peer table, the ground station and the audit share."""

from __future__ import annotations

import random

import pytest
from pymavlink.dialects.v20 import common as mav

from hil.link import Frame
from hil.transports.mavlink import codec as mc
from hil.transports.mavlink.links import burst
from hil.transports.mavlink.links.base import Address
from hil.transports.mavlink.links.udp import UdpLink


@pytest.mark.parametrize("host", ["127.0.0.1", "::1"])
def test_a_burst_arrives_as_its_datagrams_in_order(host: str) -> None:
    server = UdpLink((host, 0))
    client = UdpLink.connect(Address("udp", host, server.local_address.port))
    try:
        rng = random.Random(15)
        frames = [Frame(bytes(rng.randrange(256) for _ in range(rng.randrange(1, 300))))
                  for _ in range(7)]
        burst.send_burst(client, frames)
        got = [server.recv(2.0) for _ in frames]
        assert [g.data if g else None for g in got] == [f.data for f in frames]
        assert server.recv(0.05) is None  # nothing merged, nothing extra
        assert client.frames_out == len(frames)
        assert client.bytes_out == sum(len(f.data) for f in frames)
    finally:
        client.close()
        server.close()


def test_bursts_of_kept_and_changed_lengths_and_a_new_peer_arrive_whole() -> None:
    """The batch keeps its I/O vectors while the frames' lengths repeat and its peer's
    address while the peer stays: a burst after a change of either is still exact."""
    first, second = UdpLink(("127.0.0.1", 0)), UdpLink(("127.0.0.1", 0))
    client = UdpLink.connect(Address("udp", "127.0.0.1", first.local_address.port))
    try:
        rng = random.Random(16)
        shapes = [(30, 30, 30, 80), (30, 30, 30, 80), (31, 29, 30, 80), (5, 250),
                  (30, 30, 30, 80), (30, 30, 30, 80, 12)]
        for k, lens in enumerate(shapes):
            if k == 4:  # another peer: the batch readdresses its messages
                client.peer = ("127.0.0.1", second.local_address.port)
            to = first if k < 4 else second
            frames = [Frame(bytes(rng.randrange(256) for _ in range(n))) for n in lens]
            burst.send_burst(client, frames)
            got = [to.recv(2.0) for _ in frames]
            assert [g.data if g else None for g in got] == [f.data for f in frames], k
            assert to.recv(0.02) is None
        assert first.recv(0.02) is None  # nothing went to the old peer after the change
    finally:
        client.close()
        first.close()
        second.close()


def test_sendmmsg_is_the_path_on_linux() -> None:
    import sys

    assert (burst._SENDMMSG is not None) == sys.platform.startswith("linux")


def test_a_burst_to_a_link_without_a_peer_says_so() -> None:
    link = UdpLink(("127.0.0.1", 0))
    try:
        with pytest.raises(Exception, match="no peer"):
            burst.send_burst(link, [Frame(b"a"), Frame(b"b")])
    finally:
        link.close()


def _frames() -> tuple[bytes, bytes]:
    codec = mc.MavlinkCodec(1, 1)
    odo = codec.encode(mc.odometry(1.5, {"x": 1.0, "psi": 0.2})).data
    hb = codec.encode(mc.heartbeat("surface_boat")).data
    return odo, hb


def test_parse_datagram_whole_cut_and_garbage() -> None:
    odo, hb = _frames()
    p = mav.MAVLink(None)
    p.robust_parsing = True
    msgs, raised, leftover = mc.parse_datagram(p, odo + hb)
    assert [m.get_type() for m in msgs] == ["ODOMETRY", "HEARTBEAT"]
    assert not raised and not leftover
    msgs, raised, leftover = mc.parse_datagram(p, hb[:7])  # the datagram ends in a frame
    assert msgs == [] and leftover and not raised
    # nothing of the cut frame carries over: the next datagram parses on its own
    msgs, _, leftover = mc.parse_datagram(p, odo)
    assert [m.get_type() for m in msgs] == ["ODOMETRY"] and not leftover
    strict = mav.MAVLink(None)  # not robust: a bad prefix raises inside pymavlink
    msgs, raised, _ = mc.parse_datagram(strict, b"\x00\x01garbage")
    assert raised and msgs == []
    assert [m.get_type() for m in mc.parse_datagram(strict, hb)[0]] == ["HEARTBEAT"]


def test_codec_counts_what_the_helper_reports() -> None:
    odo, hb = _frames()
    rx = mc.MavlinkCodec(1, 191)
    assert [m.get_type() for m in rx.decode(Frame(odo))] == ["ODOMETRY"]
    assert rx.receive_errors == 0
    assert rx.decode(Frame(odo[:-3])) == []  # cut: one error, dropped
    assert rx.receive_errors == 1
    bad = bytearray(hb)
    bad[-1] ^= 0xFF  # CRC broken: pymavlink's BAD_DATA, counted by pymavlink itself
    assert rx.decode(Frame(bytes(bad))) == []
    assert rx.receive_errors == 2
    assert [m.get_type() for m in rx.decode(Frame(hb))] == ["HEARTBEAT"]
    assert rx.receive_errors == 2
