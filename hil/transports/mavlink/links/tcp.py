"""MAVLink over TCP: the plant listens (`TcpServerLink`), the controller connects
(`TcpClientLink`). Each connection is its own source (`tcp:HOST:PORT` of the far end), so a
ground station may connect beside the controller; frames come out of the byte stream whole
(`stream.Framer`)."""

from __future__ import annotations

import select
import socket
import time
from collections import deque

from hil.errors import LinkError
from hil.link import Frame
from hil.transports.mavlink.links.base import Address, PeerLink
from hil.transports.mavlink.links.stream import Framer

SEND_TIMEOUT_S = 2.0  # a peer that takes no bytes for this long is dropped
CONNECT_TIMEOUT_S = 10.0
MAX_CONNECTIONS = 16


def _name(addr: tuple) -> str:
    host = f"[{addr[0]}]" if ":" in addr[0] else addr[0]
    return f"tcp:{host}:{addr[1]}"


class _Conn:
    def __init__(self, sock: socket.socket, source: str) -> None:
        self.sock, self.source, self.framer = sock, source, Framer()
        self.heard = False  # it has sent a whole frame
        sock.settimeout(SEND_TIMEOUT_S)
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)


class _StreamLink(PeerLink):
    """What both ends share: connections, reading whole frames, writing to one of them."""

    def __init__(self) -> None:
        super().__init__()
        self._conns: dict[str, _Conn] = {}
        self._ready: deque[Frame] = deque()
        self.peer: str | None = None
        self.dropped_writes = 0  # frames for a peer that was gone

    @property
    def peer_source(self) -> str | None:
        return self.peer

    def set_peer(self, source: str | None) -> None:
        self.peer = source

    def send(self, frame: Frame) -> None:
        if self.peer is None:
            raise LinkError("no peer yet: nothing has connected to this link")
        self.send_to(frame, self.peer)

    def send_to(self, frame: Frame, source: str) -> None:
        conn = self._conns.get(source)
        if conn is None:
            self.dropped_writes += 1  # gone (a controller restarting): as a datagram would be
            return
        try:
            if source == self.peer:
                conn.sock.sendall(frame.data)
            elif conn.sock.send(frame.data, socket.MSG_DONTWAIT) < len(frame.data):
                # a watcher that does not read must not stall the loop: the rest of the
                # frame is lost and its parser resynchronises on the next one
                self.dropped_writes += 1
                return
            self.frames_out += 1
            self.bytes_out += len(frame.data)
        except BlockingIOError:
            self.dropped_writes += 1  # a watcher's buffer is full: this frame is skipped
        except OSError:
            self._drop(conn)
            self.dropped_writes += 1

    def _drop(self, conn: _Conn) -> None:
        self._conns.pop(conn.source, None)
        conn.sock.close()

    def _read(self, conn: _Conn) -> None:
        try:
            data = conn.sock.recv(65536)
        except (BlockingIOError, TimeoutError, InterruptedError):
            return
        except OSError:
            data = b""
        if not data:
            self._drop(conn)
            return
        self.bytes_in += len(data)
        for raw in conn.framer.feed(data):
            conn.heard = True
            self.frames_in += 1
            self._ready.append(Frame(raw, source=conn.source))

    def _listening(self) -> list[socket.socket]:
        return []

    def _accept(self, sock: socket.socket) -> None:  # pragma: no cover - server only
        return None

    def _recv_internal(self, timeout: float | None) -> Frame | None:
        if self._ready:
            return self._ready.popleft()
        socks = self._listening() + [c.sock for c in self._conns.values()]
        if not socks:
            time.sleep(min(timeout or 0.0, 0.05))
            return None
        ready, _, _ = select.select(socks, [], [], timeout)
        by_sock = {c.sock: c for c in self._conns.values()}
        for s in ready:
            if s in by_sock:
                self._read(by_sock[s])
            else:
                self._accept(s)
        return self._ready.popleft() if self._ready else None

    def stats(self) -> dict:
        skipped = sum(c.framer.skipped for c in self._conns.values())
        return {**super().stats(), "dropped_writes": self.dropped_writes,
                "bytes_skipped": skipped}

    def _close(self) -> None:
        for conn in list(self._conns.values()):
            self._drop(conn)


class TcpServerLink(_StreamLink):
    """The plant's end: listens; every connection is a peer the peer table may choose."""

    def __init__(self, address: Address) -> None:
        super().__init__()
        family = socket.AF_INET6 if ":" in address.host else socket.AF_INET
        self._server = socket.socket(family, socket.SOCK_STREAM)
        self._server.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            self._server.bind((address.host, address.port))
            self._server.listen(MAX_CONNECTIONS)
        except OSError as exc:
            self._server.close()
            self._closed = True
            raise LinkError(f"cannot listen on TCP {address.host}:{address.port}: "
                            f"{exc.strerror}") from exc
        self._server.setblocking(False)

    @property
    def local_address(self) -> Address:
        host, port = self._server.getsockname()[:2]
        return Address("tcp", host, port)

    def _listening(self) -> list[socket.socket]:
        return [self._server]

    def _accept(self, sock: socket.socket) -> None:
        try:
            conn, addr = sock.accept()
        except OSError:
            return
        if len(self._conns) >= MAX_CONNECTIONS:
            # full: make room by closing the oldest connection that never sent a frame
            # (idle sockets must not lock the controller out), else refuse the new one
            idle = [c for c in self._conns.values() if not c.heard and c.source != self.peer]
            if not idle:
                conn.close()
                return
            self._drop(idle[0])
        c = _Conn(conn, _name(addr))
        self._conns[c.source] = c

    def _close(self) -> None:
        super()._close()
        self._server.close()


class TcpClientLink(_StreamLink):
    """The controller's end: one connection to the plant (retried while it starts up)."""

    def __init__(self, address: Address, timeout: float = CONNECT_TIMEOUT_S) -> None:
        super().__init__()
        end = time.monotonic() + timeout
        while True:
            try:
                sock = socket.create_connection((address.host, address.port), timeout=2.0)
                break
            except OSError as exc:
                if time.monotonic() >= end:
                    self._closed = True
                    raise LinkError(f"cannot connect to TCP {address.host}:{address.port}: "
                                    f"{exc.strerror or exc}") from exc
                time.sleep(0.1)
        c = _Conn(sock, _name(sock.getpeername()))
        self._conns[c.source] = c
        self.peer = c.source
        self._local = sock.getsockname()

    @property
    def local_address(self) -> Address:
        return Address("tcp", self._local[0], self._local[1])
