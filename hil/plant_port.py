"""The plant side of a MAVLink link: samples out, commands and telemetry in.

Every frame, each way, is reported to an observer with its decoded fields and its times, so
the log holds the whole conversation; the port itself keeps no history.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

from hil import mavlink_codec as mc
from hil.binding import Binding
from hil.link import Link


@dataclass
class FrameEvent:
    """What the observer is told about one frame."""

    direction: str  # "to_controller" | "to_plant"
    msg_type: str
    msg_id: int
    seq: int
    raw: bytes
    fields: dict
    sim_t: float
    wall: float  # time.monotonic() of the send or the receive


@dataclass
class Command:
    sample_t: float
    values: dict  # actuator Signal -> physical value


@dataclass
class Telemetry:
    sample_t: float
    name: str
    value: float


Observer = Callable[[FrameEvent], None]


class MavlinkPlantPort:
    def __init__(self, link: Link, binding: Binding, observer: Observer) -> None:
        self.link = link
        self.binding = binding
        self.codec = mc.MavlinkCodec(mc.PLANT_SYSTEM, mc.PLANT_COMPONENT)
        self.observer = observer
        self._actuators = list(binding.actuators.values())
        self.controller_seen = False

    def _send(self, msg, sim_t: float) -> float:
        frame = self.codec.encode(msg)
        wall = time.monotonic()  # before the syscall: sendto may wake the peer and yield
        self.link.send(frame)
        self.observer(FrameEvent("to_controller", msg.get_type(), msg.get_msgId(),
                                 msg.get_seq(), frame.data, mc.log_fields(msg), sim_t, wall))
        return wall

    def send_sample(self, t: float, state: dict[str, float]) -> float:
        """ODOMETRY for the sample at simulation time t; returns its wall send time."""
        return self._send(mc.odometry(t, state), t)

    def send_heartbeat(self, sim_t: float, poweroff: bool = False) -> None:
        msg = mc.heartbeat(self.binding.vehicle)
        if poweroff:
            msg.system_status = mc.mav.MAV_STATE_POWEROFF
        self._send(msg, sim_t)

    def receive(self, sim_t: float, timeout: float,
                handle: Callable[[Command | Telemetry], None] = lambda item: None) -> int:
        """Read the frames waiting within `timeout`; each is reported, then its command or
        telemetry handed to `handle` at once, so the log's order does not depend on how many
        frames happened to be queued. Returns the number of frames read."""
        frame = self.link.recv(timeout)
        count = 0
        while frame is not None:
            count += 1
            wall = time.monotonic()
            for msg in self.codec.decode(frame):
                self.observer(FrameEvent("to_plant", msg.get_type(), msg.get_msgId(),
                                         msg.get_seq(), msg.get_msgbuf(), mc.log_fields(msg),
                                         sim_t, wall))
                item = self._handle(msg)
                if item is not None:
                    handle(item)
            frame = self.link.recv(0.0)
        return count

    def _handle(self, msg) -> Command | Telemetry | None:
        handler = getattr(self, f"_handle_{msg.get_type().lower()}", None)
        return handler(msg) if handler else None

    def _handle_heartbeat(self, msg) -> None:
        self.controller_seen = True

    def _handle_hil_actuator_controls(self, msg) -> Command:
        values = {s: s.to_physical(msg.controls[s.channel]) for s in self._actuators}
        return Command(msg.time_usec * 1e-6, values)

    def _handle_named_value_float(self, msg) -> Telemetry:
        name = msg.name.decode() if isinstance(msg.name, bytes) else msg.name
        return Telemetry(msg.time_boot_ms * 1e-3, name.rstrip("\x00"), msg.value)
