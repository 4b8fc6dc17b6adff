"""MAVLink's datagram transport: `udp:HOST:PORT` addresses and a `Link` on one UDP socket."""

from __future__ import annotations

import select
import socket
from dataclasses import dataclass

from hil.errors import LinkError
from hil.link import Frame, Link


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
