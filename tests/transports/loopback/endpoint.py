"""The controller side of the loopback transport: only the hooks; the loop is hil's."""

from __future__ import annotations

from dataclasses import dataclass

from hil.endpoint import ControllerEndpoint
from hil.link import Frame
from tests.transports.loopback.link import DatagramLink, decode, encode, parse


@dataclass
class Sample:
    t: float
    signals: dict[str, float]


class LoopbackEndpoint(ControllerEndpoint):
    def __init__(self, link: str, idle_timeout: float = 30.0) -> None:
        host, port = parse(link)
        super().__init__(DatagramLink((host, 0), peer=(host, port)), idle_timeout)

    def _on_frame(self, frame: Frame) -> Sample | None:
        msg = decode(frame) or {}
        if msg.get("k") == "sample":
            return Sample(float(msg["t"]), dict(msg["signals"]))
        if msg.get("k") == "hb" and msg.get("state") == "poweroff":
            self._plant_poweroff()
        return None

    def _announce(self) -> None:
        self.link.send(encode(k="hb", state="boot"))

    def _heartbeat(self, t: float) -> None:
        self.link.send(encode(k="hb", state="active"))

    def _send_answer(self, sample: Sample, command: dict[str, float],
                     telemetry: dict[str, float]) -> None:
        for name, value in telemetry.items():
            self.link.send(encode(k="tel", t=sample.t, name=name, value=value))
        self.link.send(encode(k="cmd", t=sample.t, values=command))
