"""Several frames to a link's peer in one system call where the kernel has one (Linux
``sendmmsg``), one datagram per frame as always.

Why: a lockstep plant sleeps until the controller's answer is complete. Sent one
``sendto`` at a time, each of the answer's datagrams (telemetry, then the command) wakes
the plant, which reads it, finds the answer incomplete and sleeps again: on a loaded
machine every wake-up is a context switch and a scheduling delay. ``sendmmsg`` queues all of
them before the plant can run, so it wakes once. Anything else (another link, another OS,
a short send) goes one frame at a time through ``Link.send``.
"""

from __future__ import annotations

import ctypes
import os
import socket
import struct
import sys
from collections.abc import Sequence
from typing import Any

from hil.errors import LinkError
from hil.link import Frame, Link
from hil.transports.mavlink.links.udp import UdpLink


class _Iovec(ctypes.Structure):
    _fields_ = [("iov_base", ctypes.c_void_p), ("iov_len", ctypes.c_size_t)]


class _Msghdr(ctypes.Structure):
    _fields_ = [("msg_name", ctypes.c_void_p), ("msg_namelen", ctypes.c_uint32),
                ("msg_iov", ctypes.POINTER(_Iovec)), ("msg_iovlen", ctypes.c_size_t),
                ("msg_control", ctypes.c_void_p), ("msg_controllen", ctypes.c_size_t),
                ("msg_flags", ctypes.c_int)]


class _Mmsghdr(ctypes.Structure):
    _fields_ = [("msg_hdr", _Msghdr), ("msg_len", ctypes.c_uint)]


def _libc_sendmmsg() -> Any:
    if not sys.platform.startswith("linux"):
        return None
    try:
        # the process's own symbols (libc among them): ctypes.util.find_library would run
        # a compiler or ldconfig, and its import costs a controller tens of milliseconds
        fn = ctypes.CDLL(None, use_errno=True).sendmmsg
    except (OSError, AttributeError):
        return None
    fn.argtypes = [ctypes.c_int, ctypes.POINTER(_Mmsghdr), ctypes.c_uint, ctypes.c_int]
    fn.restype = ctypes.c_int
    return fn


_SENDMMSG = _libc_sendmmsg()
_NAMES: dict[tuple, ctypes.Array] = {}  # peer address -> its struct sockaddr


def _sockaddr(family: int, addr: tuple) -> ctypes.Array | None:
    """The C socket address of an AF_INET / AF_INET6 peer (numeric host, as UdpLink keeps)."""
    name = _NAMES.get(addr)
    if name is not None:
        return name
    try:
        if family == socket.AF_INET:
            raw = (struct.pack("=H", socket.AF_INET) + struct.pack("!H", addr[1])
                   + socket.inet_pton(socket.AF_INET, addr[0]) + bytes(8))
        elif family == socket.AF_INET6:
            flow, scope = (addr[2], addr[3]) if len(addr) >= 4 else (0, 0)
            raw = (struct.pack("=H", socket.AF_INET6) + struct.pack("!HI", addr[1], flow)
                   + socket.inet_pton(socket.AF_INET6, addr[0]) + struct.pack("=I", scope))
        else:
            return None
    except (OSError, ValueError, struct.error):
        return None
    if len(_NAMES) > 64:
        _NAMES.clear()
    name = _NAMES[addr] = ctypes.create_string_buffer(raw, len(raw))
    return name


def send_burst(link: Link, frames: Sequence[Frame]) -> None:
    """Send `frames` in order, each its own datagram; one ``sendmmsg`` on a UDP link."""
    if len(frames) > 1 and _SENDMMSG is not None and isinstance(link, UdpLink):
        sent = _sendmmsg(link, frames)
        frames = frames[sent:]
    for frame in frames:
        link.send(frame)


class _Batch:
    """The C structures of one link's bursts, built once: per burst the frames' bytes are
    copied in one after another (one copy of them joined) and the I/O vectors written in
    one `struct.pack_into`. Building the ctypes objects anew, or setting each field through
    ctypes, cost more CPU than the frames' encoding."""

    CAPACITY = 16
    SIZE = CAPACITY * 280  # the longest MAVLink 2 frame (header, 255 bytes, CRC, signature)

    def __init__(self) -> None:
        n = self.CAPACITY
        self.buf = ctypes.create_string_buffer(self.SIZE)
        self.base = ctypes.addressof(self.buf)
        self.iovs = (_Iovec * n)()
        self.msgs = (_Mmsghdr * n)()
        self.name: ctypes.Array | None = None
        self.peer: tuple | None = None  # the address `name` was made from
        self._lens: tuple[int, ...] = ()  # the frame lengths the I/O vectors hold
        # (iov_base, iov_len) of the first k frames, as the C structs lay them out
        self._vectors = [struct.Struct("@" + "PN" * k) for k in range(n + 1)]
        assert self._vectors[1].size == ctypes.sizeof(_Iovec)
        for i in range(n):
            hdr = self.msgs[i].msg_hdr
            hdr.msg_iov = ctypes.pointer(self.iovs[i])
            hdr.msg_iovlen = 1
        # byte views of the frames' buffer and the I/O vectors, taken once: a ctypes
        # array's buffer export (its PEP 3118 format built anew), `ctypes.memmove` through
        # libffi, cost more per burst than the copies themselves
        self._bytes = memoryview(self.buf).cast("B")
        self._iov_bytes = memoryview(self.iovs).cast("B")

    def aim(self, name: ctypes.Array) -> None:
        """Address every message to `name` (once per peer, not per burst)."""
        if name is not self.name:
            self.name = name
            for i in range(self.CAPACITY):
                hdr = self.msgs[i].msg_hdr
                hdr.msg_name = ctypes.cast(name, ctypes.c_void_p)
                hdr.msg_namelen = len(name)

    def fill(self, frames: Sequence[Frame]) -> tuple[int, int]:
        """Copy up to CAPACITY frames in: (how many, their bytes); (0, 0): too long."""
        n = min(len(frames), self.CAPACITY)
        datas = [f.data for f in frames[:n]]
        joined = b"".join(datas)
        if len(joined) > self.SIZE:
            return 0, 0
        size = len(joined)
        self._bytes[:size] = joined
        lens = tuple(map(len, datas))
        if lens != self._lens:  # a lockstep answer's frames keep their lengths: written once
            vectors: list[int] = []
            at = self.base
            for length in lens:
                vectors += (at, length)
                at += length
            self._vectors[n].pack_into(self._iov_bytes, 0, *vectors)
            self._lens = lens
        return n, size


def _sendmmsg(link: UdpLink, frames: Sequence[Frame]) -> int:
    """How many of `frames` one ``sendmmsg`` sent (0: send them the ordinary way). The
    link keeps its batch (`UdpLink.burst`) and the batch its peer's C address: per burst
    no weak-dictionary look-up, no `socket.family` (an enum built per read)."""
    sock = link._sock
    peer = link.peer
    if peer is None:
        return 0
    batch = link.burst
    if not isinstance(batch, _Batch):
        batch = link.burst = _Batch()
    if peer is not batch.peer:
        name = _sockaddr(sock.family, peer)
        if name is None:
            return 0
        batch.aim(name)
        batch.peer = peer
    n, size = batch.fill(frames)
    if n == 0:
        return 0
    sent = _SENDMMSG(sock.fileno(), batch.msgs, n, 0)
    if sent < 0:  # as UdpLink.send says it
        raise LinkError(f"UDP send to {peer} failed: {os.strerror(ctypes.get_errno())}")
    link.frames_out += sent
    link.bytes_out += size if sent == n else sum(len(f.data) for f in frames[:sent])
    return sent
