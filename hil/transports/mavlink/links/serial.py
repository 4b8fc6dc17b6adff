"""MAVLink on a serial line (`serial:DEVICE:BAUD`, pyserial): a flight computer on a UART or
USB. Point to point: the one source is the device, whoever is on its other end.

Time on the wire: at B baud a byte takes 10 / B s (start bit, 8 data bits, stop bit), so a
245-byte ODOMETRY takes 42.5 ms at 57600 baud. The link says so (`wire_s_per_byte`) and the
impairment layer adds each frame's wire time, and the queue behind the frame before it, to
its delivery time, in the link's clock (simulated time in lockstep). A pseudo-terminal
carries bytes at once, so on one the wire time is added in realtime too; a real UART delays
the bytes itself, so there, in realtime, nothing is added (`wire_is_physical`).
"""

from __future__ import annotations

import os
import select
import time
from collections import deque

from hil.errors import LinkError
from hil.link import Frame
from hil.transports.mavlink.links.base import BITS_PER_BYTE, Address, PeerLink
from hil.transports.mavlink.links.stream import Framer

PTY_MAJORS = range(136, 144)  # Unix98 pseudo-terminal slaves (/dev/pts/N)


def is_pty(device: str) -> bool:
    try:
        return os.major(os.stat(device).st_rdev) in PTY_MAJORS
    except OSError:
        return False


class SerialLink(PeerLink):
    """Both ends alike: open the device exclusively (a second opener is refused)."""

    def __init__(self, address: Address) -> None:
        super().__init__()
        try:
            import serial
        except ImportError as exc:  # pragma: no cover - a dependency
            self._closed = True
            raise LinkError("serial links need pyserial (pip install pyserial)") from exc
        self.address = address.bare()
        self.source = f"serial:{address.device}"
        try:
            self._port = serial.Serial(address.device, address.baud, timeout=0,
                                       write_timeout=5.0, exclusive=True)
        except (serial.SerialException, OSError, ValueError) as exc:
            self._closed = True
            raise LinkError(f"cannot open serial device {address.device} at {address.baud} "
                            f"baud: {exc}") from exc
        self.wire_s_per_byte = BITS_PER_BYTE / address.baud
        self.wire_is_physical = not is_pty(address.device)
        self._framer = Framer()
        self._ready: deque[Frame] = deque()

    @property
    def local_address(self) -> Address:
        return self.address

    @property
    def peer_source(self) -> str | None:
        return self.source

    def send(self, frame: Frame) -> None:
        try:
            self._port.write(frame.data)
        except Exception as exc:  # serial.SerialTimeoutException, OSError
            raise LinkError(f"serial write to {self.address.device} failed: {exc}") from exc
        self.frames_out += 1
        self.bytes_out += len(frame.data)

    def send_to(self, frame: Frame, source: str) -> None:
        if source == self.source:
            self.send(frame)

    def _recv_internal(self, timeout: float | None) -> Frame | None:
        if self._ready:
            return self._ready.popleft()
        fd = self._port.fileno()
        end = None if timeout is None else time.monotonic() + timeout
        while True:
            wait = None if end is None else max(0.0, end - time.monotonic())
            try:
                ready, _, _ = select.select([fd], [], [], wait)
            except (OSError, ValueError):
                return None
            if not ready:
                return None
            try:
                data = os.read(fd, 65536)
            except BlockingIOError:
                data = b""
            except OSError:  # the far end closed (EIO on a pty): nothing until it reopens
                time.sleep(min(wait or 0.05, 0.05))
                data = b""
            if data:
                self.bytes_in += len(data)
                for raw in self._framer.feed(data):
                    self.frames_in += 1
                    self._ready.append(Frame(raw, source=self.source))
            if self._ready:
                return self._ready.popleft()
            if end is not None and time.monotonic() >= end:
                return None

    def stats(self) -> dict:
        return {**super().stats(), "bytes_skipped": self._framer.skipped,
                "baud": self.address.baud, "pseudo_terminal": not self.wire_is_physical}

    def _close(self) -> None:
        self._port.close()
