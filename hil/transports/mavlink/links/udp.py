"""MAVLink over UDP: one datagram is one frame; each datagram names the address it came from."""

from __future__ import annotations

import select
import socket

from hil.errors import LinkError
from hil.link import Frame
from hil.transports.mavlink.links.base import Address, PeerLink

__all__ = ["Address", "UdpLink"]

_LOOPBACK = {"0.0.0.0": "127.0.0.1", "::": "::1"}


class UdpLink(PeerLink):
    """Datagrams on one socket. `connect` has a fixed peer (the plant); `listen` has none
    until one is set (`set_peer`) or, with `learn_peer`, until the first datagram arrives."""

    def __init__(self, local: tuple[str, int], peer: tuple[str, int] | None = None,
                 learn_peer: bool = True) -> None:
        super().__init__()
        family = socket.AF_INET6 if ":" in local[0] else socket.AF_INET
        self._sock = socket.socket(family, socket.SOCK_DGRAM)
        try:
            self._sock.bind(local)
        except OSError as exc:
            self._sock.close()
            self._closed = True
            raise LinkError(f"cannot bind UDP {local[0]}:{local[1]}: {exc.strerror}") from exc
        self._sock.setblocking(False)
        self.peer = peer
        self.learn_peer = learn_peer
        self._names: dict[tuple, str] = {}  # socket address -> source text
        self.burst: object | None = None  # `links.burst`'s C structures, from the first burst
        self._addrs: dict[str, tuple] = {}

    @classmethod
    def listen(cls, address: Address, learn_peer: bool = True) -> UdpLink:
        return cls((address.host, address.port), learn_peer=learn_peer)

    @classmethod
    def connect(cls, address: Address) -> UdpLink:
        """The peer's name resolved once (`localhost` -> 127.0.0.1, the unspecified 0.0.0.0 ->
        127.0.0.1), so the plant's datagrams, which name it by number, are recognised as the
        plant's."""
        try:
            info = socket.getaddrinfo(address.host, address.port, type=socket.SOCK_DGRAM)
        except OSError as exc:
            raise LinkError(f"cannot resolve {address.host}: {exc.strerror}") from exc
        host, port = str(info[0][4][0]), int(info[0][4][1])
        # a plant listening on every interface answers from 127.0.0.1: name it so, or its
        # datagrams would not be recognised as the plant's
        host = _LOOPBACK.get(host, host)
        return cls((host, 0), peer=(host, port))

    def fileno(self) -> int:
        """The socket's descriptor: a serve loop looks whether a datagram is waiting."""
        return self._sock.fileno()

    @property
    def local_address(self) -> Address:
        host, port = self._sock.getsockname()[:2]
        return Address("udp", host, port)

    @property
    def peer_source(self) -> str | None:
        return None if self.peer is None else self._source(self.peer)

    def _source(self, addr: tuple) -> str:
        name = self._names.get(addr)
        if name is None:
            if len(self._names) > 4096:  # a flood of senders must not grow this forever
                self._names.clear()
                self._addrs.clear()
            host = f"[{addr[0]}]" if ":" in addr[0] else addr[0]
            name = self._names[addr] = f"udp:{host}:{addr[1]}"
            self._addrs[name] = addr
        return name

    def set_peer(self, source: str | None) -> None:
        self.peer = None if source is None else self._addrs.get(source, self.peer)

    def send(self, frame: Frame) -> None:
        if self.peer is None:
            raise LinkError("no peer yet: nothing has been received on this link")
        self._sendto(frame, self.peer)

    def send_to(self, frame: Frame, source: str) -> None:
        addr = self._addrs.get(source)
        if addr is not None:
            self._sendto(frame, addr)

    def _sendto(self, frame: Frame, addr: tuple) -> None:
        try:
            self._sock.sendto(frame.data, addr)
            self.frames_out += 1
            self.bytes_out += len(frame.data)
        except OSError as exc:
            raise LinkError(f"UDP send to {addr} failed: {exc.strerror}") from exc

    def recv(self, timeout: float | None = None) -> Frame | None:
        """`Link.recv`; a poll (timeout 0) is one try, without the deadline's clock reads."""
        if timeout == 0.0:
            return self._recv_internal(0.0)
        return super().recv(timeout)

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
        if self.peer is None and self.learn_peer:
            self.peer = addr
        self.frames_in += 1
        self.bytes_in += len(data)
        return Frame(data, source=self._source(addr))

    def _close(self) -> None:
        self._sock.close()
