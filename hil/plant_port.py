"""What the plant loop sees of any transport's plant side: the `PlantPort` protocol and the
commands and telemetry it hands over."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

from hil.impaired_link import ImpairedLink
from hil.link import Frame


@dataclass
class Command:
    sample_t: float
    values: dict  # actuator Signal -> physical value


@dataclass
class Telemetry:
    sample_t: float
    name: str
    value: float


Handler = Callable[[Command | Telemetry], None]


class PlantPort(Protocol):
    """What the plant loop needs of a transport's plant side (MAVLink, CAN, ...).

    Frame descriptions (`meta`) carry `is_sample` and `sample_t` on the frame that marks a
    sample (the one the controller answers), and `answers` (a sample time) on command frames.
    """

    link: ImpairedLink

    @property
    def controller_seen(self) -> bool:
        """The controller has announced itself (the run may start)."""
        ...

    def send_sample(self, t: float, state: dict[str, float]) -> None: ...
    def send_heartbeat(self, t: float) -> None: ...
    def send_poweroff(self, t: float) -> None: ...
    def peek(self, frame: Frame) -> dict: ...
    def answered(self, metas: list[dict], sample_t: float) -> bool: ...
    def accept(self, frames: list[tuple[Frame, float]], send_t: float) -> list[dict]: ...
    def deliver(self, now: float, handle: Handler) -> int: ...
