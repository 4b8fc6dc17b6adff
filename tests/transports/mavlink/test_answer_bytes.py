"""The controller's answer (telemetry and the command), packed without message objects, is
byte for byte what encoding the messages gives, over a run's worth of samples."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from hil.link import Frame, Link
from hil.transports.mavlink import codec as mc
from hil.transports.mavlink.endpoint import ControllerEndpoint, Sample

HOVERCRAFT = Path(__file__).parents[3] / "fmus" / "hovercraft" / "binding.toml"


class KeptLink(Link):
    def __init__(self) -> None:
        super().__init__()
        self.sent: list[Frame] = []

    def send(self, frame: Frame) -> None:
        self.sent.append(frame)

    def _recv_internal(self, timeout: float | None) -> Frame | None:
        return None

    def _close(self) -> None:
        pass


def test_answer_frames_are_the_encoded_messages() -> None:
    ep = ControllerEndpoint("udp:127.0.0.1:9", HOVERCRAFT)
    ep.link.close()
    ep.link = KeptLink()
    mine = ep.codec.mav
    theirs = mc.MavlinkCodec(mine.srcSystem, mine.srcComponent)
    rng = np.random.default_rng(5)
    want: list[bytes] = []
    for k in range(600):  # the sequence number wraps twice
        t = k * 100_000 * 1e-6
        command = {"tau_u": float(rng.normal(0, 2)), "tau_r": float(rng.normal(0, 3))}
        telemetry = {"solve_ms": float(rng.exponential(0.5)), "status": float(k % 3),
                     "iters": float(rng.integers(0, 9)), "a_long_telemetry_name": -1.5}
        ep._send_answer(Sample(t, {}), command, telemetry)
        want += [theirs.encode(mc.named_value(t, n, v)).data for n, v in telemetry.items()]
        want += [theirs.encode(m).data for m in ep.messages.answer(t, command)]
    assert [f.data for f in ep.link.sent] == want
    # clipped commands (beyond the actuator's scale) and the 10-byte name cut are in there
    assert any(b"a_long_tel" in d for d in want)
