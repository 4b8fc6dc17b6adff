"""The plant side of the loopback transport: the `PlantPort` the loop drives."""

from __future__ import annotations

import time

from hil.binding import Signal
from hil.impaired_link import ImpairedLink
from hil.link import Frame
from hil.plant_port import Command, Handler, Telemetry
from hil.sample_time import same_sample
from tests.transports.loopback.link import decode, encode


def _clip(value: float, limits: tuple[float, float]) -> float:
    return min(max(value, limits[0]), limits[1])


def describe(msg: dict | None) -> dict:
    """What the log records of a message, and the port's sample/answer marks."""
    if msg is None:
        return {"msg_type": "UNKNOWN", "msg_id": -1, "seq": -1, "fields": {}}
    meta = {"msg_type": str(msg.get("k", "")), "msg_id": 0, "seq": -1, "fields": msg}
    if msg.get("k") == "sample":
        meta["sample_t"], meta["is_sample"] = float(msg["t"]), True
    elif msg.get("k") == "cmd":
        meta["answers"] = float(msg["t"])
    return meta


class LoopbackPlantPort:
    def __init__(self, link: ImpairedLink, actuators: dict[str, Signal]) -> None:
        self.link = link
        self.controller_seen = False
        self._actuators = actuators

    def _send(self, now: float, msg: dict) -> None:
        self.link.send(encode(**msg), describe(msg), now)

    def send_sample(self, t: float, state: dict[str, float]) -> None:
        self._send(t, {"k": "sample", "t": t, "signals": state})

    def send_heartbeat(self, t: float) -> None:
        self._send(t, {"k": "hb", "state": "active"})

    def send_poweroff(self, t: float) -> None:
        msg = {"k": "hb", "state": "poweroff"}
        self.link.send_direct(encode(**msg), describe(msg), t)

    def peek(self, frame: Frame) -> dict:
        msg = decode(frame)
        meta = describe(msg)
        if msg is not None and msg.get("k") == "hb":
            self.controller_seen = True
            meta["control"] = msg.get("state") == "boot"
        return meta

    def answered(self, metas: list[dict], sample_t: float) -> bool:
        return any(same_sample(m.get("answers", -1.0), sample_t) for m in metas)

    def accept(self, frames: list[tuple[Frame, float]], send_t: float) -> list[dict]:
        return self.link.accept_all(frames, send_t, self.peek)

    def deliver(self, now: float, handle: Handler) -> int:
        count = 0
        for copy in self.link.due_to_plant(now):
            count += 1
            copy.meta["deliver_wall"] = time.monotonic()
            msg = decode(copy.frame)
            copy.meta["rx_ok"] = msg is not None
            self.link.observer("to_plant", copy)
            if msg is None:
                continue
            if msg.get("k") == "cmd":
                values = {s: _clip(float(msg["values"].get(name, 0.0)), s.limits)
                          for name, s in self._actuators.items()}
                handle(Command(float(msg["t"]), values))
            elif msg.get("k") == "tel":
                handle(Telemetry(float(msg["t"]), str(msg["name"]), float(msg["value"])))
        return count
