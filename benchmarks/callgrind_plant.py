"""Instructions per sample of the plant port's share of a lockstep sample, for callgrind.

Why: the plant's steps between reading the controller's answer and applying its command
(and from stamping a sample to its datagram) are a few tens of microseconds each, which
`thread_time` on the shared machine cannot resolve; instruction counts can. The real port
(`MavlinkPlantPort` over an `ImpairedLink`, Case 1's binding, a null impairment, an
observer that keeps each copy as the deferring recorder does), over loopback UDP:

    valgrind --tool=callgrind --instr-atstart=no --callgrind-out-file=/tmp/cgp.out \\
        .venv/bin/python -m benchmarks.callgrind_plant [N]
    grep ^totals /tmp/cgp.out.*        # divide by N

.1 `answer`: N answers of 4 frames (3 NAMED_VALUE_FLOAT, HIL_ACTUATOR_CONTROLS) screened
(as `intake` does), peeked, matched (`answered`), offered to the impairment and delivered
(decoded, logged, handed over); .2 `sample`: N samples sent (ODOMETRY built, packed,
described, offered, written to the socket); .3 `parse`: the 4 answer frames of N samples
through `fast_codec.parse` alone.
"""

from __future__ import annotations

import socket
import sys
from pathlib import Path

from benchmarks.callgrind_sample import _phase
from hil.binding import load_binding
from hil.impair import Impairment, ImpairmentSpec, link_rng
from hil.impaired_link import ImpairedLink
from hil.link import Frame
from hil.transports.mavlink import codec as mc
from hil.transports.mavlink import fast_codec
from hil.transports.mavlink.links.base import Address
from hil.transports.mavlink.links.udp import UdpLink
from hil.transports.mavlink.plant_port import MavlinkPlantPort

BINDING = Path(__file__).resolve().parent.parent / "fmus" / "hovercraft" / "binding.toml"
STATE = {"x": 1.5, "y": -0.25, "psi": 0.7, "u": 0.3, "v": 0.02, "r": -0.01}
SOURCE = "127.0.0.1:40000"  # the controller's address, as the screen has learned it


def answers(n: int) -> list[list[Frame]]:
    """n answers as the controller sends them (its codec, its address)."""
    ctl = mc.MavlinkCodec(mc.PLANT_SYSTEM, mc.CONTROLLER_COMPONENT)
    out = []
    for k in range(n):
        t = 0.1 * (k + 1)
        msgs = [mc.named_value(t, name, v) for name, v in
                (("solve_ms", 0.4 + 1e-3 * k), ("status", 0.0), ("iters", float(k % 7)))]
        msgs.append(mc.actuator_controls(t, [0.1 + 1e-4 * k, -0.2]))
        out.append([Frame(ctl.encode(m).data, source=SOURCE) for m in msgs])
    return out


def main(n: int) -> None:
    kept: list = []
    inner = UdpLink.listen(Address("udp", "127.0.0.1", 0))
    peer = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    peer.bind(("127.0.0.1", 0))
    inner.peer = peer.getsockname()
    link = ImpairedLink(inner, Impairment(ImpairmentSpec(), link_rng(1, "mav", "to_controller")),
                        Impairment(ImpairmentSpec(), link_rng(1, "mav", "to_plant")),
                        observer=lambda d, c: kept.append(c), clock=lambda: 0.0)
    port = MavlinkPlantPort(link, load_binding(BINDING))
    port.peers.address = SOURCE
    warm, frames = 40, answers(n + 40)
    items: list = []

    def answer(k: int) -> None:
        t = 0.1 * (k + 1)
        got = [(f, 0.0) for f in frames[k] if port.peers.screen(f)]
        metas = port.accept(got, t)
        assert port.answered(metas, t)
        port.deliver(t, items.append)
        kept.clear()
        items.clear()

    def sample(k: int) -> None:
        t = 0.1 * (k + 1)
        link.sim_now = t
        port.send_sample(t, STATE)
        copy = link.next_to_controller(t)
        assert copy is not None
        link.deliver_one(copy)
        kept.clear()

    parser = mc.mav.MAVLink(None)

    def parse(k: int) -> None:
        for f in frames[k]:
            fast_codec.parse(f.data, parser)

    try:
        for k in range(warm):
            answer(k)
            sample(k)
        _phase("answer", lambda: [answer(k) for k in range(warm, warm + n)])
        _phase("sample", lambda: [sample(k) for k in range(warm, warm + n)])
        _phase("parse", lambda: [parse(k) for k in range(warm, warm + n)])
    finally:
        inner.close()
        peer.close()


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 300)
