"""No CAN frame leaves the host, and none from a stranger reaches an actuator: the bus is
bound to its interface-local group (a unicast datagram to its port is no frame), a link
talks to the one peer it heard first, the controller ignores a SYNC that jumps in time, and
a hostile process on a running ROV's bus changes nothing but the counts."""

from __future__ import annotations

import socket
import subprocess
import sys
import time
from pathlib import Path

import can
from can.interfaces.udp_multicast.utils import pack_message

from hil.transports.can.codec import CanProtocol
from hil.transports.can.endpoint import CanControllerEndpoint
from hil.transports.can.link import CanAddress, CanLink
from hil.transports.can.local_bus import HostLocalMulticastBus
from testbench.audit.core import audit_log
from testbench.running.run import run_scenario
from testbench.scenario.schema import load_scenario
from tests.can.conftest import BINDING

ROOT = Path(__file__).parents[2]


def _frame_bytes(can_id: int = 0x080) -> bytes:
    return pack_message(can.Message(arbitration_id=can_id, data=bytes(8), is_extended_id=False,
                                    channel="stranger"))


def _first(link: CanLink, timeout: float = 5.0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        frame = link.recv(0.05)
        if frame is not None:
            return frame
    return None


def test_a_unicast_datagram_to_the_bus_port_is_no_frame(protocol: CanProtocol) -> None:
    address = CanAddress.fresh()
    with CanLink(address, one_peer=False) as rx, CanLink(address) as tx, \
            socket.socket(socket.AF_INET6, socket.SOCK_DGRAM) as raw:
        raw.sendto(_frame_bytes(0x123), ("::1", address.port))  # not the group: never arrives
        tx.send(protocol.sync_frame(7, 0.07))
        got = _first(rx)
        assert got is not None and got.can_id == 0x080  # the multicast frame, not the unicast
        assert rx.recv(0.1) is None and rx.rejections.total == 0


def test_python_cans_own_bus_would_take_that_datagram() -> None:
    """What the host-local bus prevents: python-can's udp_multicast binds every address."""
    address = CanAddress.fresh()
    with can.Bus(interface="udp_multicast", channel=address.channel, port=address.port) as bus, \
            socket.socket(socket.AF_INET6, socket.SOCK_DGRAM) as raw:
        raw.sendto(_frame_bytes(0x123), ("::1", address.port))
        msg = bus.recv(5.0)
        assert msg is not None and msg.arbitration_id == 0x123


def test_a_link_refuses_frames_from_anyone_but_its_peer(protocol: CanProtocol) -> None:
    address = CanAddress.fresh()
    refused: list[tuple[int | None, str]] = []
    with CanLink(address, on_reject=lambda f, reason, _: refused.append((f.can_id, reason))) \
            as plant, CanLink(address) as controller, CanLink(address) as stranger:
        controller.send(protocol.sync_frame(1, 0.01))
        assert _first(plant) is not None and plant.peer is not None
        stranger.send(protocol.sync_frame(2, 1000.0))
        controller.send(protocol.sync_frame(3, 0.03))
        got = _first(plant)
        assert got is not None and protocol.decode(got).signals["Counter"] == 3
        assert plant.rejections.counts["foreign"] == 1 and refused == [(0x080, "foreign")]


def test_a_frame_with_a_links_tag_that_it_never_sent_is_impersonation(
        protocol: CanProtocol) -> None:
    """The tag is no secret: a process on the group can copy the plant's. Its own frames loop
    back to the plant and are dropped quietly; one it never sent is refused as impersonated."""
    address = CanAddress.fresh()
    refused: list[tuple[int | None, str]] = []
    with CanLink(address, on_reject=lambda f, reason, _: refused.append((f.can_id, reason))) \
            as plant, CanLink(address) as controller, \
            HostLocalMulticastBus(address.channel, address.port) as stranger:
        forged = protocol.sync_frame(2, 1000.0)
        plant.send(protocol.sync_frame(1, 0.01))
        stranger.send(can.Message(arbitration_id=0x080, data=forged.data, is_extended_id=False,
                                  channel=plant.tag))
        plant.send(protocol.sync_frame(3, 0.03))
        got = [_first(controller), _first(controller), _first(controller)]
        assert [protocol.decode(f).signals["Counter"] for f in got if f] == [1, 2, 3]
        deadline = time.monotonic() + 10.0
        while plant.rejections.total < 1 and time.monotonic() < deadline:
            plant.recv(0.05)
        assert plant.recv(0.2) is None  # both looped-back frames of its own: dropped quietly
        assert refused == [(0x080, "impersonated")] and plant.rejections.total == 1


def test_the_controller_ignores_a_sync_that_jumps_in_time(protocol: CanProtocol) -> None:
    ep = CanControllerEndpoint("can:virtual:t_jump", BINDING, period=0.01)
    try:
        def sync(counter: int, t: float):
            return ep._on_frame(protocol.sync_frame(counter, t))

        assert sync(0, 0.0) is not None and sync(1, 0.01) is not None
        assert sync(2, 1000.0) is None  # forged: the time does not follow from the counter
        assert sync(250, 0.02) is None  # the counter does not follow from the time
        assert sync(4, 0.04) is not None  # a lost SYNC (counter 3) is fine
        assert sync(4 + 44, 0.04 + 300 * 0.01) is not None  # a long outage: 300 = 44 mod 256
        assert ep.sync_rejected == 2
    finally:
        ep.link.close()


def test_a_hostile_process_on_a_running_bus_changes_nothing(tmp_path: Path) -> None:
    address = CanAddress.fresh()
    text = (ROOT / "scenarios" / "rov" / "rov_docking_nmpc.toml").read_text()
    text = text.replace('"../../fmus', f'"{ROOT}/fmus').replace("duration = 60.0", "duration = 8.0")
    text = text.replace('address = "auto"', f'address = "{address}"')
    path = tmp_path / "rov.toml"
    path.write_text(text)
    scenario = load_scenario(path)
    spoofer = subprocess.Popen(
        [sys.executable, "-m", "tests.can.spoofer", "--link", str(address), "--binding",
         str(scenario.plant.binding), "--seconds", "1.5"],
        cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        r = run_scenario(scenario, tmp_path / "run", say=lambda *_: None).result
        out, err = spoofer.communicate(timeout=60)
    finally:
        if spoofer.poll() is None:
            spoofer.kill()
    assert spoofer.returncode == 0, err
    assert int(out) > 0  # it did send its set-points, SYNCs and POWEROFFs
    assert r["verdict"] == "pass", r["reasons"]
    assert r["commands"] == r["samples"] == 800  # the controller never stopped or skipped
    assert r["metrics"]["tracking"]["mse"]["x"] < 1e-4  # no full-thrust set-point applied
    foreign = r["transport"]["bus"]["rejected"]["foreign"]
    assert foreign > 0
    refused = audit_log(tmp_path / "run" / "log.mcap").report["link"]
    assert refused["/link/can0/to_plant"]["refused"] == {"foreign": foreign}
