"""A hostile process on a run's CAN group.

Default: once the run has started (the first SYNC), it sends full-thrust set-points echoing
the current SYNC counter, a SYNC that jumps to SimTime = 1000 s and a plant POWEROFF, every
5 ms for `--seconds`, under its own tag; prints how many frames it sent.

`--impersonate ROUNDS`: it reads the tags of the plant and the controller off the group
(they are no secret) and, on every `--every`-th SYNC it sees, replays the injections as
they would look from the run's own nodes, and as itself; after ROUNDS rounds it prints what
it sent, by kind, as JSON. One round, with n the counter of the SYNC just seen:

- as the plant: a SYNC (n + 1, SimTime = 1000 s), and the plant's own SYNC n - 3 again
  (`as_plant`, 2 frames);
- as the controller, each a set of six FORGED-newton set-points: echoing n + 120 (a counter
  ahead of the newest; `ahead`), n - 2 (older than an answer already delivered;
  `older`) and n - 1 (`late`: stale, or out of order if the answer to n came first);
- as itself: six set-points echoing n and a SYNC at SimTime = 1000 s (`foreign`, 7 frames).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections import Counter

import can

from hil.link import Frame
from hil.transports.can.link import CanAddress, CanLink
from hil.transports.can.local_bus import HostLocalMulticastBus
from hil.transports.can.session import PLANT_POWEROFF, SessionProtocol, load_session_binding

FORGED = 617.5  # N: beyond the 500 N the controllers clip at, so a forged one is plain to see
FORGED_T = 1000.0


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--link", required=True)
    ap.add_argument("--binding", required=True)
    ap.add_argument("--seconds", type=float, default=2.0)
    ap.add_argument("--impersonate", type=int, default=0, metavar="ROUNDS")
    ap.add_argument("--every", type=int, default=10)
    args = ap.parse_args()
    proto = SessionProtocol(load_session_binding(args.binding))
    if args.impersonate:
        sent = impersonate(proto, CanAddress.parse(args.link), args.impersonate, args.every)
        print(json.dumps(sent))
        return 0 if sum(sent.values()) else 1
    sync = proto.session.can.sync.message
    sent_n = 0
    with CanLink(args.link, one_peer=False, record=False) as bus:
        counter, deadline = None, time.monotonic() + 60.0
        while counter is None and time.monotonic() < deadline:
            frame = bus.recv(0.5)
            d = proto.decode(frame) if frame is not None else None
            if d is not None and d.message == sync:
                counter = int(d.signals["Counter"])
        if counter is None:
            print("no SYNC seen", file=sys.stderr)
            return 1
        full = {name: 500.0 for name in proto.session.can.actuators}
        end = time.monotonic() + args.seconds
        while time.monotonic() < end:
            for frame in bus_frames(proto, counter, full):
                bus.send(frame)
                sent_n += 1
            time.sleep(0.005)
            counter = (counter + 1) % 256
    print(sent_n)
    return 0


def bus_frames(proto: SessionProtocol, counter: int, full: dict[str, float]) -> list:
    return [*proto.command_frames(counter, full), proto.sync_frame((counter + 1) % 256, 1000.0),
            proto.heartbeat_frame("plant", PLANT_POWEROFF, counter, 1000.0)]


def impersonate(proto: SessionProtocol, address: CanAddress, rounds: int,
                every: int) -> dict[str, int]:
    """Listen on the raw bus (every sender's tag is in its datagrams), then inject."""
    impostor = Impostor(proto, HostLocalMulticastBus(address.channel, address.port or 0))
    try:
        deadline = time.monotonic() + 120.0
        while impostor.rounds < rounds and time.monotonic() < deadline:
            msg = impostor.bus.recv(0.5)
            n = impostor.plant_sync(msg) if msg is not None else None
            if n is not None and impostor.seen % every == 0 and impostor.ready(n):
                impostor.inject(n, msg.arbitration_id)
    finally:
        impostor.bus.shutdown()
    return dict(impostor.sent)


class Impostor:
    """What the hostile process knows (the nodes' tags, the plant's SYNCs) and sends."""

    def __init__(self, proto: SessionProtocol, bus: can.BusABC) -> None:
        self.proto, self.bus = proto, bus
        self.me = f"spoofer{id(bus):x}"
        self.controller_msgs = {*proto.command_msgs, proto.session.heartbeat.controller}
        self.forged = {name: FORGED for name in proto.session.can.actuators}
        self.sent: Counter[str] = Counter({k: 0 for k in ("as_plant", "ahead", "older",
                                                           "late", "foreign")})
        self.tags: dict[str, str] = {}
        self.syncs: dict[int, bytes] = {}  # the plant's SYNC payloads by counter
        self.seen = self.rounds = 0

    def plant_sync(self, msg: can.Message) -> int | None:
        """Learn tags from a datagram; the counter if it is a new SYNC of the plant's."""
        if msg.channel == self.me:
            return None
        d = self.proto.decode(Frame(bytes(msg.data), msg.arbitration_id))
        sync = self.proto.session.can.sync
        if d is None:
            return None
        if d.message in self.controller_msgs:
            self.tags.setdefault("controller", str(msg.channel))
        if d.message != sync.message or d.signals.get(sync.time or "") == FORGED_T:
            return None  # not a SYNC, or one of the forged ones looping back
        if self.tags.setdefault("plant", str(msg.channel)) != str(msg.channel):
            return None
        n = int(d.signals["Counter"])
        if self.syncs.get(n) == bytes(msg.data):
            return None  # the replay of an old SYNC looping back
        self.syncs[n] = bytes(msg.data)
        self.seen += 1
        return n

    def ready(self, n: int) -> bool:
        return "controller" in self.tags and (n - 3) % 256 in self.syncs

    def send(self, frame: Frame, tag: str, kind: str) -> None:
        assert frame.can_id is not None
        self.bus.send(can.Message(arbitration_id=frame.can_id, data=frame.data,
                                  is_extended_id=False, channel=tag))
        self.sent[kind] += 1

    def inject(self, n: int, sync_id: int) -> None:
        """One round, n the counter of the SYNC just seen."""
        proto, plant, ctl = self.proto, self.tags["plant"], self.tags["controller"]
        self.send(proto.sync_frame((n + 1) % 256, FORGED_T), plant, "as_plant")
        self.send(Frame(self.syncs[(n - 3) % 256], sync_id), plant, "as_plant")
        for kind, echo in (("ahead", n + 120), ("older", n - 2), ("late", n - 1)):
            for frame in proto.command_frames(echo % 256, self.forged):
                self.send(frame, ctl, kind)
        for frame in [*proto.command_frames(n, self.forged), proto.sync_frame(n, FORGED_T)]:
            self.send(frame, self.me, "foreign")
        self.rounds += 1


if __name__ == "__main__":
    sys.exit(main())
