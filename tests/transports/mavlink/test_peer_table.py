"""The plant's peer table on real UDP sockets: who is learned, who is a watcher, when a new
address may take the controller's place."""

from __future__ import annotations

import time

from pymavlink.dialects.v20 import common as mav

from hil.impair import Impairment, ImpairmentSpec, link_rng
from hil.impaired_link import ImpairedLink
from hil.link import Frame
from hil.transports.mavlink.links import Address, connect, listen
from hil.transports.mavlink.peers import RELEARN_QUIET_S, Identity, PlantPeers

CONTROLLER = Identity(1, 191, mav.MAV_TYPE_ONBOARD_CONTROLLER)


def _beat(system: int, component: int, kind: int, status: int) -> bytes:
    return mav.MAVLink_heartbeat_message(kind, mav.MAV_AUTOPILOT_INVALID, 0, 0, status, 3).pack(
        mav.MAVLink(None, srcSystem=system, srcComponent=component))


def _plant():
    inner = listen(Address.parse("udp:127.0.0.1:0"))
    rejected: list = []
    link = ImpairedLink(inner, *(Impairment(ImpairmentSpec(), link_rng(0, "mav0", d))
                                 for d in ("to_controller", "to_plant")),
                        observer=lambda d, c: rejected.append(c), clock=lambda: 0.0)
    peers = PlantPeers(CONTROLLER, link, inner)
    link.screen = peers.screen
    return inner, link, peers, rejected


def _pump(link: ImpairedLink, wait: float = 0.05) -> int:
    time.sleep(wait)
    return len(link.intake(0.05))


def test_a_second_process_with_the_controllers_identity_cannot_take_over_a_live_one():
    inner, link, peers, rejected = _plant()
    far = str(inner.local_address)
    ctl, rival = connect(Address.parse(far)), connect(Address.parse(far))
    try:
        gcs = _beat(255, 190, mav.MAV_TYPE_GCS, mav.MAV_STATE_ACTIVE)
        rival.send(Frame(gcs))
        assert _pump(link) == 0 and not peers.controller_seen  # a GCS starts nothing
        ctl.send(Frame(_beat(1, 191, mav.MAV_TYPE_ONBOARD_CONTROLLER, mav.MAV_STATE_BOOT)))
        assert _pump(link) == 1 and peers.controller_seen
        first = peers.address
        boot = _beat(1, 191, mav.MAV_TYPE_ONBOARD_CONTROLLER, mav.MAV_STATE_BOOT)
        active = _beat(1, 191, mav.MAV_TYPE_ONBOARD_CONTROLLER, mav.MAV_STATE_ACTIVE)
        end = time.monotonic() + 2.5 * RELEARN_QUIET_S
        while time.monotonic() < end:  # the rival announces BOOT; the controller lives on
            rival.send(Frame(boot))
            ctl.send(Frame(active))
            _pump(link, 0.1)
        assert peers.address == first and peers.relearned == 0
        assert all(c.fate == "rejected" and c.reason.startswith("foreign: ") for c in rejected)
        end = time.monotonic() + 2.5 * RELEARN_QUIET_S  # the controller falls silent
        while time.monotonic() < end and peers.relearned == 0:
            rival.send(Frame(boot))
            _pump(link, 0.1)
        assert peers.relearned == 1 and peers.address != first
        assert peers.stats()["watchers"] == {}  # the GCS was the rival: now the controller
    finally:
        ctl.close()
        rival.close()
        link.close()


def test_a_watcher_is_sent_the_plants_frames_and_its_commands_are_counted():
    inner, link, peers, rejected = _plant()
    far = str(inner.local_address)
    ctl, gcs = connect(Address.parse(far)), connect(Address.parse(far))
    try:
        ctl.send(Frame(_beat(1, 191, mav.MAV_TYPE_ONBOARD_CONTROLLER, mav.MAV_STATE_BOOT)))
        gcs.send(Frame(_beat(255, 190, mav.MAV_TYPE_GCS, mav.MAV_STATE_ACTIVE)))
        cmd = mav.MAVLink_hil_actuator_controls_message(0, [1.0] * 16, 0, 0).pack(
            mav.MAVLink(None, srcSystem=255, srcComponent=190))
        gcs.send(Frame(cmd))
        assert _pump(link, 0.2) == 1
        peers.tee(Frame(b"plant frame"))
        got = gcs.recv(2.0)
        assert got is not None and got.data == b"plant frame"
        s = peers.stats()
        assert s["ignored_commands"] == 1 and s["foreign"] == 1
        (w,) = s["watchers"].values()
        assert (w["system"], w["component"], w["type"], w["frames_sent"]) == (255, 190, 6, 1)
        assert [c.meta["msg_type"] for c in rejected] == ["HIL_ACTUATOR_CONTROLS"]
    finally:
        ctl.close()
        gcs.close()
        link.close()
