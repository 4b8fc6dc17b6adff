"""A second OS process on the CAN bus: answers each SYNC with a THR1_CMD echoing its counter.

Usage: python -m tests.can.echo_node ADDRESS BINDING COUNT. Prints "ready" once the bus is
open (the multicast group joined), exits after answering COUNT SYNC frames or 10 s idle.
"""

from __future__ import annotations

import sys

from hil.transports.can.binding import load_can_binding
from hil.transports.can.codec import CanProtocol
from hil.transports.can.link import CanLink


def main() -> int:
    address, binding, count = sys.argv[1], sys.argv[2], int(sys.argv[3])
    protocol = CanProtocol(load_can_binding(binding))
    with CanLink(address, expected=protocol.codec.frame_lengths(), record=False) as link:
        print("ready", flush=True)
        answered = 0
        while answered < count:
            frame = link.recv(10.0)
            if frame is None:
                return 1
            decoded = protocol.decode(frame)
            if decoded is None or decoded.message != "SYNC":
                continue
            counter = int(decoded.signals["Counter"])
            for out in protocol.command_frames(counter, {"thrust_1": 10.0 * counter}):
                link.send(out)
            answered += 1
        print(f"rejected {link.rejections.total}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
