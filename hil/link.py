"""One abstract link carrying frames; transports are its implementations (as python-can's Bus).

A frame is the unit a transport moves and an impairment acts on: a UDP datagram holding one
MAVLink packet, or a CAN frame (`can_id` set). Codecs above the link turn frames into messages.
"""

from __future__ import annotations

import select
import socket
import time
import warnings
from abc import ABC, abstractmethod
from dataclasses import dataclass

from hil.errors import LinkError


@dataclass(frozen=True)
class Frame:
    data: bytes
    can_id: int | None = None


@dataclass(frozen=True)
class Address:
    """`udp:HOST:PORT`; port 0 asks the operating system for a free one."""

    scheme: str
    host: str
    port: int

    @classmethod
    def parse(cls, text: str) -> Address:
        parts = text.split(":")
        if len(parts) != 3 or parts[0] != "udp" or not parts[2].isdigit():
            raise ValueError(f"link address {text!r}: expected 'udp:HOST:PORT'")
        port = int(parts[2])
        if port > 65535:
            raise ValueError(f"link address {text!r}: port {port} is above 65535")
        return cls(parts[0], parts[1], port)

    def __str__(self) -> str:
        return f"{self.scheme}:{self.host}:{self.port}"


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


class UdpLink(Link):
    """Datagrams on one socket. The side that `listen`s learns its peer from the first frame."""

    def __init__(self, local: tuple[str, int], peer: tuple[str, int] | None = None) -> None:
        super().__init__()
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self._sock.bind(local)
        except OSError as exc:
            self._sock.close()
            self._closed = True
            raise LinkError(f"cannot bind UDP {local[0]}:{local[1]}: {exc.strerror}") from exc
        self._sock.setblocking(False)
        self.peer = peer

    @classmethod
    def listen(cls, address: Address) -> UdpLink:
        return cls((address.host, address.port))

    @classmethod
    def connect(cls, address: Address) -> UdpLink:
        return cls((address.host, 0), peer=(address.host, address.port))

    @property
    def local_address(self) -> Address:
        host, port = self._sock.getsockname()
        return Address("udp", host, port)

    def send(self, frame: Frame) -> None:
        if self.peer is None:
            raise LinkError("no peer yet: nothing has been received on this link")
        try:
            self._sock.sendto(frame.data, self.peer)
        except OSError as exc:
            raise LinkError(f"UDP send to {self.peer} failed: {exc.strerror}") from exc

    def _recv_internal(self, timeout: float | None) -> Frame | None:
        try:
            data, addr = self._sock.recvfrom(65536)
        except BlockingIOError:
            if timeout == 0.0:
                return None
            ready, _, _ = select.select([self._sock], [], [], timeout)
            if not ready:
                return None
            try:
                data, addr = self._sock.recvfrom(65536)
            except (BlockingIOError, ConnectionRefusedError):
                return None
        except ConnectionRefusedError:
            return None
        if self.peer is None:
            self.peer = addr
        return Frame(data)

    def _close(self) -> None:
        self._sock.close()
