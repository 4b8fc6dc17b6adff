"""Datagrams on one UDP socket; the listening side learns its peer from the first frame."""

from __future__ import annotations

import json
import select
import socket

from hil.link import Frame, Link


def parse(text: str) -> tuple[str, int]:
    scheme, _, rest = text.partition(":")
    host, _, port = rest.rpartition(":")
    if scheme != "loop" or not host or not port.isdigit():
        raise ValueError(f"{text!r}: expected 'loop:HOST:PORT'")
    return host, int(port)


def encode(**fields: object) -> Frame:
    return Frame(json.dumps(fields, sort_keys=True).encode())


def decode(frame: Frame) -> dict | None:
    try:
        value = json.loads(frame.data)
    except ValueError:
        return None
    return value if isinstance(value, dict) else None


class DatagramLink(Link):
    def __init__(self, local: tuple[str, int], peer: tuple[str, int] | None = None) -> None:
        super().__init__()
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._sock.bind(local)
        self._sock.setblocking(False)
        self.peer = peer

    @property
    def address(self) -> str:
        host, port = self._sock.getsockname()
        return f"loop:{host}:{port}"

    def send(self, frame: Frame) -> None:
        if self.peer is not None:
            self._sock.sendto(frame.data, self.peer)

    def _recv_internal(self, timeout: float | None) -> Frame | None:
        if timeout != 0.0 and not select.select([self._sock], [], [], timeout)[0]:
            return None
        try:
            data, addr = self._sock.recvfrom(65536)
        except (BlockingIOError, ConnectionRefusedError):
            return None
        self.peer = self.peer or addr
        return Frame(data)

    def _close(self) -> None:
        self._sock.close()
