"""One abstract link carrying frames; transports are its implementations (as python-can's Bus).

A frame is the unit a transport moves and an impairment acts on: a UDP datagram holding one
MAVLink packet, or a CAN frame (`can_id` set). Codecs above the link turn frames into messages.
The implementations live with their transport (`hil.transports.<name>`).
"""

from __future__ import annotations

import time
import warnings
from abc import ABC, abstractmethod
from dataclasses import dataclass, field


@dataclass(frozen=True)
class Frame:
    """`source`: where a received frame came from, in the transport's own words (a peer
    address such as `udp:127.0.0.1:50123`), so a receiver can tell its peers apart; not part
    of the frame's identity."""

    data: bytes
    can_id: int | None = None
    source: str | None = field(default=None, compare=False)


class Link(ABC):
    """Base class: `recv` with a timeout over a small `_recv_internal` hook."""

    def __init__(self) -> None:
        self._closed = False

    @abstractmethod
    def send(self, frame: Frame) -> None: ...

    @abstractmethod
    def _recv_internal(self, timeout: float | None) -> Frame | None: ...

    def recv(self, timeout: float | None = None) -> Frame | None:
        """Next frame, or None when `timeout` seconds of wall time pass without one."""
        if timeout is None:
            return self._recv_internal(None)
        deadline = time.monotonic() + timeout
        while True:
            frame = self._recv_internal(max(0.0, deadline - time.monotonic()))
            if frame is not None or time.monotonic() >= deadline:
                return frame

    def close(self) -> None:
        """Release the transport; safe to call twice."""
        if not self._closed:
            self._closed = True
            self._close()

    @abstractmethod
    def _close(self) -> None: ...

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __del__(self) -> None:
        if not getattr(self, "_closed", True):
            warnings.warn(f"{type(self).__name__} was not closed", ResourceWarning, stacklevel=1)
            self.close()
