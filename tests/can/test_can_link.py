"""CanLink over udp_multicast (two OS processes), virtual (in-process) and vcan0 (where the
kernel has it); bus load against a hand computation; candump/ASC export read back by the
`cantools decode` command; bad frames on the bus are counted rejections."""

from __future__ import annotations

import socket
import subprocess
import sys
import time
from pathlib import Path

import can
import pytest

from hil.errors import LinkError
from hil.link import Frame
from hil.transports.can.codec import CanProtocol
from hil.transports.can.link import BusLoad, CanAddress, CanLink, frame_bits
from tests.can.conftest import BINDING, DBC

ROOT = Path(__file__).parents[2]
NAV = dict(x=-8.0, y=1.0, z=2.0, psi=1.0471975511965976, u=0.1, v=-0.05, w=0.0, r=0.01)


def test_address_parse_and_fresh() -> None:
    a = CanAddress.parse("can:udp_multicast:239.255.1.2:43113")
    assert (a.interface, a.channel, a.port) == ("udp_multicast", "239.255.1.2", 43113)
    b = CanAddress.parse("can:udp_multicast:[ff15::1]:4000")
    assert b.channel == "ff15::1" and str(b) == "can:udp_multicast:[ff15::1]:4000"
    assert CanAddress.parse("can:socketcan:vcan0").channel == "vcan0"
    for bad in ("can:udp_multicast:239.1.1.1", "can:foo:x", "udp:1.2.3.4:5"):
        with pytest.raises(ValueError):
            CanAddress.parse(bad)
    f1, f2 = CanAddress.fresh(), CanAddress.fresh()
    assert f1.channel.startswith("ff01::") and (f1.channel, f1.port) != (f2.channel, f2.port)
    assert f1.host_local and f2.host_local
    assert not a.host_local and not b.host_local  # 239.x and ff15:: leave the host
    assert CanAddress.parse("can:udp_multicast:[ff11::7]:4000").host_local
    assert CanAddress.parse("can:virtual:x").host_local


def test_virtual_in_process(protocol: CanProtocol) -> None:
    expected = protocol.codec.frame_lengths()
    with CanLink("can:virtual:t_virtual", expected=expected) as plant, \
            CanLink("can:virtual:t_virtual", expected=expected) as ctrl:
        for f in [protocol.sync_frame(5, 0.05), *protocol.state_frames(NAV)]:
            plant.send(f)
        got = [protocol.decode(ctrl.recv(1.0)) for _ in range(5)]
        assert got[0].message == "SYNC" and got[0].signals["Counter"] == 5
        state = {}
        for d in got[1:]:
            state |= protocol.state_values(d)
        assert state == pytest.approx(NAV, abs=1e-5)
        assert ctrl.recv(0.05) is None and plant.recv(0.0) is None  # no echo of own frames
        assert (plant.sent, ctrl.received) == (5, 5)


def test_udp_multicast_between_two_processes(protocol: CanProtocol) -> None:
    address = CanAddress.fresh()
    n = 20
    child = subprocess.Popen(
        [sys.executable, "-m", "tests.can.echo_node", str(address), str(BINDING), str(n)],
        cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert child.stdout.readline().strip() == "ready", child.stderr.read()
        with CanLink(address, expected=protocol.codec.frame_lengths()) as link:
            echoes = []
            for k in range(n):
                link.send(protocol.sync_frame(k, k * 0.01))
                frame = link.recv(5.0)
                assert frame is not None, "no answer from the other process"
                echoes.append(protocol.command_value(protocol.decode(frame)))
            assert echoes == [("thrust_1", pytest.approx(10.0 * k), k) for k in range(n)]
            assert link.recv(0.1) is None  # our own SYNCs are not looped back
            assert (link.sent, link.received, link.rejections.total) == (n, n, 0)
        out, err = child.communicate(timeout=10)
        assert child.returncode == 0, err
        assert "rejected 0" in out
    finally:
        if child.poll() is None:
            child.kill()
            child.wait()


def test_udp_multicast_garbage_datagram_is_a_rejection(protocol: CanProtocol) -> None:
    address = CanAddress.fresh()
    with CanLink(address, expected=protocol.codec.frame_lengths()) as link, \
            socket.socket(socket.AF_INET6, socket.SOCK_DGRAM) as raw:
        raw.setsockopt(socket.IPPROTO_IPV6, socket.IPV6_MULTICAST_HOPS, 1)
        raw.sendto(b"\xc1 not msgpack", (address.channel, address.port))
        deadline = time.monotonic() + 5.0
        while not link.rejections.counts["undecodable"] and time.monotonic() < deadline:
            assert link.recv(0.05) is None
        assert link.rejections.counts["undecodable"] == 1


@pytest.mark.skipif(not Path("/sys/class/net/vcan0").exists(),
                    reason="no vcan0 interface: this kernel has no vcan module "
                           "(where it has: modprobe vcan; ip link add dev vcan0 type vcan; "
                           "ip link set up vcan0)")
def test_socketcan_vcan0(protocol: CanProtocol) -> None:
    expected = protocol.codec.frame_lengths()
    with CanLink("can:socketcan:vcan0", expected=expected) as a, \
            CanLink("can:socketcan:vcan0", expected=expected) as b:
        a.send(protocol.sync_frame(9, 0.09))
        got = protocol.decode(b.recv(1.0))
        assert got.message == "SYNC" and got.signals["Counter"] == 9


def test_bad_frames_on_the_bus_are_counted_not_raised(protocol: CanProtocol) -> None:
    with CanLink("can:virtual:t_bad", expected=protocol.codec.frame_lengths()) as link, \
            can.Bus(interface="virtual", channel="t_bad") as rogue:
        rogue.send(can.Message(arbitration_id=0x555, data=bytes(8), is_extended_id=False))
        rogue.send(can.Message(arbitration_id=0x080, data=bytes(3), is_extended_id=False))
        rogue.send(can.Message(arbitration_id=0x101, is_remote_frame=True, dlc=8,
                               is_extended_id=False))
        good = protocol.sync_frame(1, 0.01)
        rogue.send(can.Message(arbitration_id=good.can_id, data=good.data,
                               is_extended_id=False))
        frame = link.recv(1.0)
        assert frame == good
        assert dict(link.rejections.counts) == {"unknown_id": 1, "wrong_length": 1,
                                                "remote_frame": 1}
        assert link.received == 1 and link.load.frames == 1
        with pytest.raises(LinkError, match="at most 8 bytes"):
            link.send(Frame(bytes(9), 0x080))
        with pytest.raises(LinkError, match="needs an ID"):
            link.send(Frame(bytes(8)))


def test_bus_load_matches_hand_computation(protocol: CanProtocol) -> None:
    # Standard 8-byte frame: 47 + 64 = 111 fixed bits; stuffing over SOF..CRC (98 bits),
    # worst case floor(97 / 4) = 24; 135 bits. 0 bytes: 47 + floor(33 / 4) = 55.
    assert frame_bits(8) == 135 and frame_bits(0) == 55
    assert frame_bits(8, extended=True) == 67 + 64 + (54 + 64 - 1) // 4 == 160
    exact = frame_bits(8, data=bytes(8), can_id=0x080)
    assert 111 <= exact <= 135
    # A control period: SYNC + 4 NAV + CTRL_TELEMETRY + 6 CMD + 6 STATUS = 18 frames of 135
    # bits per 10 ms = 243 000 bit/s = 24.3 % of 1 Mbit/s.
    t = [0.0]
    with CanLink("can:virtual:t_load", clock=lambda: t[0]) as link:
        for k in range(100):
            t[0] = k * 0.01
            for _ in range(18):
                link.send(Frame(bytes(8), 0x080))
        report = link.stats()["bus_load"]
    assert report["bits"] == 100 * 18 * 135
    assert report["window_load"] == pytest.approx(0.243)
    assert report["peak_load"] == pytest.approx(0.243)
    assert report["mean_load"] == pytest.approx(0.243 / 0.99)  # first to last frame: 0.99 s
    assert BusLoad(bitrate=500_000).add(0.0, Frame(bytes(8), 1)) == 135


def test_export_candump_and_asc_decoded_by_cantools(tmp_path: Path,
                                                    protocol: CanProtocol) -> None:
    t = [0.0]
    with CanLink("can:virtual:t_export", clock=lambda: t[0]) as link:
        for k in range(3):
            t[0] = k * 0.01
            link.send(protocol.sync_frame(k, t[0]))
            for f in protocol.state_frames(NAV):
                link.send(f)
            for f in protocol.command_frames(k, {"thrust_2": -321.5}):
                link.send(f)
        candump = link.export(tmp_path / "run.log")
        asc = link.export(tmp_path / "run.asc")
    assert len(candump.read_text().splitlines()) == 18
    assert " 80              Tx   d 8 " in asc.read_text()
    result = subprocess.run([sys.executable, "-m", "cantools", "decode", str(DBC)],
                            stdin=candump.open(), capture_output=True, text=True,
                            timeout=60, check=False)
    assert result.returncode == 0, result.stderr
    out = result.stdout
    assert out.count("SYNC(") == 3 and "Counter: 2" in out
    assert "X: -8.0 m" in out and "Psi: 1.0471976 rad" in out
    assert "THR2_CMD(" in out and "Setpoint: -321.5 N" in out
    assert list(can.LogReader(str(candump)))[0].arbitration_id == 0x080


def test_open_failure_is_a_link_error() -> None:
    with pytest.raises(LinkError, match="cannot open CAN bus"):
        CanLink("can:socketcan:nosuchcan0")


def test_own_and_rejected_frames_do_not_hide_what_is_queued_behind_them() -> None:
    """A non-blocking read skips the frames multicast loops back to their sender and the
    rejected ones, and still returns the peer's frame queued after them (regression: it used
    to give up after the first skipped frame, so a realtime plant fell ever further behind)."""
    address = CanAddress.fresh()
    with (CanLink(address, expected={0x101: 8}) as plant, CanLink(address) as peer,
          CanLink(address, expected={0x101: 8}, one_peer=False) as observer):
        for _ in range(5):
            plant.send(Frame(bytes(8), 0x101))  # looped back to the plant itself
        peer.send(Frame(bytes(3), 0x101))  # wrong length: rejected
        peer.send(Frame(bytes(8), 0x101))
        # the group delivers each datagram to every member at once: once a third node on the
        # bus has all six 8-byte frames, everything is queued at the plant's socket too
        deadline = time.monotonic() + 10.0
        while observer.received < 6:
            assert time.monotonic() < deadline, f"observer got {observer.received} of 6"
            observer.recv(0.5)
        got = plant.recv(0.0)  # one non-blocking read
        assert got is not None and got.can_id == 0x101 and len(got.data) == 8
        assert plant.rejections.counts["wrong_length"] == 1


def test_bus_load_inline_sums_match_a_plain_sliding_window() -> None:
    """`BusLoad.add` keeps its window inline: the same bits, window load and peak as summing
    the frames of the last `window` seconds at every frame (seeded random traffic)."""
    import random

    rng = random.Random(15)
    load = BusLoad(bitrate=250_000, window=0.05)
    seen: list[tuple[float, int]] = []
    t, peak = 0.0, 0.0
    for _ in range(2000):
        t += rng.choice((0.0, 1e-4, 1e-3, 0.02))
        frame = Frame(bytes(rng.randrange(9)), rng.choice((0x10, 0x7FF, 0x800, 0x1FFFFFFF)))
        n = load.add(t, frame)
        assert n == frame_bits(len(frame.data), (frame.can_id or 0) > 0x7FF)
        seen.append((t, n))
        in_window = sum(b for s, b in seen if s > t - 0.05)
        assert load.load() == in_window / (250_000 * 0.05)
        peak = max(peak, in_window / (250_000 * 0.05))
    assert load.peak == peak and load.bits == sum(b for _, b in seen)
