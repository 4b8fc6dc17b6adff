"""A hostile process on a run's CAN group: once the run has started (the first SYNC), it
sends full-thrust set-points echoing the current SYNC counter, a SYNC that jumps to
SimTime = 1000 s and a plant POWEROFF, every 5 ms for `--seconds`; prints what it sent."""

from __future__ import annotations

import argparse
import sys
import time

from hil.transports.can.link import CanLink
from hil.transports.can.session import PLANT_POWEROFF, SessionProtocol, load_session_binding


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--link", required=True)
    ap.add_argument("--binding", required=True)
    ap.add_argument("--seconds", type=float, default=2.0)
    args = ap.parse_args()
    proto = SessionProtocol(load_session_binding(args.binding))
    sync = proto.session.can.sync.message
    sent = 0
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
                sent += 1
            time.sleep(0.005)
            counter = (counter + 1) % 256
    print(sent)
    return 0


def bus_frames(proto: SessionProtocol, counter: int, full: dict[str, float]) -> list:
    return [*proto.command_frames(counter, full), proto.sync_frame((counter + 1) % 256, 1000.0),
            proto.heartbeat_frame("plant", PLANT_POWEROFF, counter, 1000.0)]


if __name__ == "__main__":
    sys.exit(main())
