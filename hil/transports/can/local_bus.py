"""python-can's udp_multicast wire format on a socket that only this host can reach.

python-can's own `udp_multicast` bus binds its socket to every address (`::`), so a unicast
datagram from the LAN to its port is accepted as a CAN frame. For an interface-local IPv6
group (ff01::/16, RFC 4291) this bus binds to the group address itself, on the interface
the kernel routes multicast through: only datagrams sent to that group on this host arrive,
and the kernel never puts one on a wire. The payload is python-can's (msgpack of the message
fields), so the frames are the ones a python-can `udp_multicast` bus would carry.

Batches: `send_batch` puts several frames in one datagram, a msgpack array of those same
maps (the frames of one burst, in order). Why: each datagram wakes the peer and the
sender's own socket (multicast loops back); on a loaded 2-core machine the wake-ups, not
the bytes, were the cost of a lockstep sample. This bus reads both forms; python-can's own
`udp_multicast` reads only single frames, so `CanLink` sends a batch only to a peer whose
tag says its bus reads them (`BATCH_TAG_SUFFIX`, `.b2`; a tag ending `.b`, the first
format, reads fixarrays of at most 15 frames in 4 kB datagrams: `send_packed(legacy=True)`).

Multicast loops every datagram back to every socket on the group, the sender's own too (the
peer on this host needs the loop, so `IPV6_MULTICAST_LOOP` stays on). Where Linux lets it,
this bus sends from a socket of its own (an ephemeral port, a drop-all filter so nothing
queues on it) and its receiving socket carries a classic BPF filter that drops datagrams
from that port in the kernel: its own datagrams are never read, unpacked or woken for.
Elsewhere it drops its own in user space (byte for byte a datagram it sent and has not
seen back yet) before unpacking them. Either way what reaches the caller is what other
nodes sent; a frame in the sender's name that it never sent still arrives (from another
port: the caller refuses it, `CanLink`'s `impersonated`). A python-can peer reads the
datagrams whatever their source port (it reads the payload only).
"""

from __future__ import annotations

import ctypes
import socket
import struct
import threading
import time
from collections import deque
from collections.abc import Sequence
from pathlib import Path

import can
import msgpack
from can.interfaces.udp_multicast.utils import pack_message

from hil.errors import LinkError

IPV6_ROUTES = Path("/proc/net/ipv6_route")
MAX_DATAGRAM = 16384
BATCH_BYTES = 8192  # a batch datagram stays below this (the receive buffer is MAX_DATAGRAM);
# a packed frame is about 180 bytes: a lockstep sample's frames (up to ~20) fit one datagram
BATCH_MAX = 64  # frames per batch datagram (a msgpack fixarray to 15, then an array 16)
BATCH_TAG_SUFFIX = ".b2"  # a link tag ending so: its bus reads these batch datagrams
# the first batch format (before array 16 and 8 kB): a node whose tag ends ".b" reads
# fixarrays of at most 15 frames in datagrams of at most 4 kB; it gets batches of that size
LEGACY_BATCH_TAG_SUFFIX = ".b"
LEGACY_BATCH_BYTES = 3072
LEGACY_BATCH_MAX = 15
# asked of the kernel for the receiving socket: it caps it at net.core.rmem_max (no root
# needed below that; 4 MB on common distributions, 208 kB on some) and doubles it for its
# bookkeeping. The default (~208 kB) holds ~13 batch datagrams of 8 kB: a lockstep
# controller that paused for seconds finds ~65 at resume and lost the rest
RCVBUF_BYTES = 4 << 20
OWN_WINDOW = 4096  # datagrams sent and not yet looped back (more: the kernel lost some)
STANDARD_ID_MAX = 0x7FF
# python-can's map keys, in pack_message's order; a received map with exactly these keys and
# plain values is a classic data frame and skips can.Message (its checks are the same)
_KEYS = ("timestamp", "arbitration_id", "is_extended_id", "is_remote_frame", "is_error_frame",
         "channel", "dlc", "data", "is_fd", "bitrate_switch", "error_state_indicator")
_FLAGS = ("is_extended_id", "is_remote_frame", "is_error_frame", "is_fd", "bitrate_switch",
          "error_state_indicator")

# a received frame: (arbitration_id, data, sender tag) of a plain classic data frame, or the
# can.Message of anything else (remote, error, FD, extended: checked as python-can does)
RawFrame = tuple[int, bytes, str] | can.Message


def _plain(item: object) -> tuple[int, bytes, str] | None:
    """(id, data, channel) when `item` is python-can's map of a plain classic data frame."""
    if type(item) is not dict or len(item) != len(_KEYS) or "timestamp" not in item:
        return None
    for flag in _FLAGS:
        if item.get(flag) is not False:
            return None
    can_id, data, channel = item.get("arbitration_id"), item.get("data"), item.get("channel")
    if (type(can_id) is not int or not 0 <= can_id <= STANDARD_ID_MAX or type(data) is not bytes
            or len(data) > 8 or item.get("dlc") != len(data) or type(channel) is not str):
        return None
    return can_id, data, channel


def _message(item: tuple[int, bytes, str], timestamp: float) -> can.Message:
    can_id, data, channel = item
    return can.Message(timestamp=timestamp, arbitration_id=can_id, data=data,
                       is_extended_id=False, channel=channel, check=True)


SO_ATTACH_FILTER = getattr(socket, "SO_ATTACH_FILTER", 26)  # Linux; not in Python's socket
_BPF_LDH_ABS, _BPF_JEQ_K, _BPF_RET_K = 0x28, 0x15, 0x06  # ldh [k]; jeq #k; ret #k


def _attach_filter(sock: socket.socket, program: list[tuple[int, int, int, int]]) -> None:
    """A classic BPF socket filter (code, jt, jf, k per instruction); OSError if refused."""
    insns = (ctypes.c_uint64 * len(program))(
        *[struct.unpack("=Q", struct.pack("=HBBI", *insn))[0] for insn in program])
    fprog = struct.pack("HL", len(program), ctypes.addressof(insns))
    sock.setsockopt(socket.SOL_SOCKET, SO_ATTACH_FILTER, fprog)  # the kernel copies it


def _drop_from_port(port: int) -> list[tuple[int, int, int, int]]:
    """Drop a UDP datagram whose source port is `port` (a UDP socket's filter sees the UDP
    header at offset 0), keep every other one whole."""
    return [(_BPF_LDH_ABS, 0, 0, 0), (_BPF_JEQ_K, 0, 1, port), (_BPF_RET_K, 0, 0, 0),
            (_BPF_RET_K, 0, 0, 0xFFFFFFFF)]


_DROP_ALL = [(_BPF_RET_K, 0, 0, 0)]
_DATA_KEY = msgpack.packb("data") + b"\xc4"  # then a bin 8 of the data (at most 8 bytes)
_TAIL = b"".join(msgpack.packb(k) + msgpack.packb(False) for k in _KEYS[-3:])


def multicast_interface(routes: Path = IPV6_ROUTES) -> int:
    """Index of the interface the kernel sends IPv6 multicast through (its ff00::/8 route);
    both ends of a bus pick the same one, so they share the interface-local scope."""
    try:
        lines = routes.read_text().splitlines()
    except OSError as exc:
        raise LinkError(f"cannot read {routes} to find the IPv6 multicast interface: "
                        f"{exc.strerror}") from exc
    names = sorted(line.split()[-1] for line in lines
                   if line.startswith("ff00") and line.split()[1] == "08")
    for name in names:
        try:
            return socket.if_nametoindex(name)
        except OSError:
            continue
    raise LinkError("no interface carries IPv6 multicast (no ff00::/8 route): an "
                    "interface-local CAN group needs one; use 'can:virtual:NAME' in-process")


class HostLocalMulticastBus(can.BusABC):
    """A python-can bus on an interface-local IPv6 group, bound to the group itself.
    `kernel_filter=False`: no socket filter, own datagrams dropped in user space (as where
    the kernel refuses one; for tests and comparison)."""

    def __init__(self, channel: str, port: int, hop_limit: int = 1,
                 interface_index: int | None = None, kernel_filter: bool = True) -> None:
        self.group, self.port = channel, port
        self.index = multicast_interface() if interface_index is None else interface_index
        self._dest = (channel, port, 0, self.index)
        sock = socket.socket(socket.AF_INET6, socket.SOCK_DGRAM)
        try:
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEPORT, 1)
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, RCVBUF_BYTES)
            sock.bind(self._dest)
            request = socket.inet_pton(socket.AF_INET6, channel) + struct.pack("@I", self.index)
            sock.setsockopt(socket.IPPROTO_IPV6, socket.IPV6_JOIN_GROUP, request)
            sock.setsockopt(socket.IPPROTO_IPV6, socket.IPV6_MULTICAST_IF, self.index)
            sock.setsockopt(socket.IPPROTO_IPV6, socket.IPV6_MULTICAST_HOPS, hop_limit)
            sock.setsockopt(socket.IPPROTO_IPV6, socket.IPV6_MULTICAST_LOOP, 1)
        except OSError as exc:
            sock.close()
            raise can.CanInitializationError(
                f"[{channel}]:{port} on interface {self.index}: {exc.strerror}") from exc
        self._sock = sock
        try:
            self._tx = self._own_sender(hop_limit) if kernel_filter else sock
        except OSError as exc:  # no socket to send from (e.g. out of file descriptors)
            sock.close()
            raise can.CanInitializationError(
                f"[{channel}]:{port}: cannot open its send socket: {exc.strerror}") from exc
        self.own_filtered = self._tx is not sock  # own datagrams dropped by the kernel
        self.pending: deque[RawFrame] = deque()  # the rest of a batch datagram (CanLink
        # takes these directly)
        self._heads: dict[tuple[int, str], bytes] = {}  # packed map up to "dlc", by id, tag
        self._own: deque[bytes] = deque(maxlen=OWN_WINDOW)  # sent, not yet looped back
        self._own_lock = threading.Lock()  # realtime: a forwarder thread sends too
        self.datagrams_sent = self.datagrams_received = self.own_dropped = 0
        self.channel_info = f"host-local udp_multicast [{channel}]:{port}"
        super().__init__(channel=channel)

    def _own_sender(self, hop_limit: int) -> socket.socket:
        """A socket to send from whose port the receiving socket's filter drops; the
        receiving socket itself where the kernel refuses a filter (then own datagrams are
        dropped in user space, `_is_own`). Bound to the group on its interface, as the
        receiving socket is: no address of the LAN, no IPv4 (OSError if it cannot be
        created: the caller closes the receiving socket)."""
        tx = socket.socket(socket.AF_INET6, socket.SOCK_DGRAM)
        try:
            _attach_filter(tx, _DROP_ALL)  # it only sends: nothing may queue on it
            tx.setsockopt(socket.IPPROTO_IPV6, socket.IPV6_MULTICAST_IF, self.index)
            tx.setsockopt(socket.IPPROTO_IPV6, socket.IPV6_MULTICAST_HOPS, hop_limit)
            tx.setsockopt(socket.IPPROTO_IPV6, socket.IPV6_MULTICAST_LOOP, 1)
            tx.bind((self.group, 0, 0, self.index))
            _attach_filter(self._sock, _drop_from_port(tx.getsockname()[1]))
        except OSError:
            tx.close()
            return self._sock
        return tx

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        raw = self.recv_raw(timeout)
        if raw is None or isinstance(raw, can.Message):
            return raw, False
        return _message(raw, time.time()), False

    def recv_raw(self, timeout: float | None) -> RawFrame | None:
        """The next frame another node sent, as (id, data, sender tag) when it is a plain
        classic data frame (no can.Message made), else as python-can's Message; an
        undecodable datagram raises CanOperationError, as python-can's bus does."""
        if self.pending:
            return self.pending.popleft()
        data = self._recv_datagram(timeout)
        if data is None:
            return None
        try:
            if data[:1] and (0x91 <= data[0] <= 0x9F or data[0] == 0xDC):  # an array: a batch
                items = msgpack.unpackb(data, raw=False)
            else:
                items = [msgpack.unpackb(data, raw=False)]
            frames: list[RawFrame] = []
            for item in items:
                plain = _plain(item)
                frames.append(plain if plain is not None else
                              can.Message(check=True, **{**item, "timestamp": time.time()}))
        except Exception as exc:  # noqa: BLE001 - any undecodable datagram is one error
            raise can.CanOperationError("could not unpack received message") from exc
        self.pending.extend(frames[1:])
        return frames[0]

    def _recv_datagram(self, timeout: float | None) -> bytes | None:
        """The next datagram another node sent (own ones looped back are dropped)."""
        deadline = None if timeout is None else time.monotonic() + timeout
        while True:
            left = None if deadline is None else max(0.0, deadline - time.monotonic())
            self._sock.settimeout(left)
            try:
                data, _ = self._sock.recvfrom(MAX_DATAGRAM)
            except (TimeoutError, BlockingIOError):
                return None
            self.datagrams_received += 1
            if self.own_filtered or not self._is_own(data):
                return data
            self.own_dropped += 1

    def _is_own(self, data: bytes) -> bool:
        """A datagram this bus sent, come back (FIFO: earlier ones still waiting were lost
        to the kernel and are forgotten)."""
        with self._own_lock:
            try:
                i = self._own.index(data)
            except ValueError:
                return False
            for _ in range(i + 1):
                self._own.popleft()
            return True

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self._sendto(pack_message(msg))

    def pack(self, can_id: int, data: bytes, tag: str) -> bytes:
        """python-can's `pack_message` of a classic data frame (standard or extended ID,
        timestamp 0), byte for byte, without a can.Message: the map's head is packed once
        per (id, tag), then the DLC, the data and the constant tail are appended."""
        head = self._heads.get((can_id, tag))
        if head is None:
            keys = _KEYS[:_KEYS.index("dlc") + 1]
            values = (0.0, can_id, can_id > STANDARD_ID_MAX, False, False, tag)
            head = bytes([0x80 | len(_KEYS)]) + b"".join(
                msgpack.packb(k) + msgpack.packb(v) for k, v in zip(keys, values, strict=False))
            head += msgpack.packb("dlc")
            if len(self._heads) < 4096:
                self._heads[(can_id, tag)] = head
        return b"".join((head, bytes((len(data),)), _DATA_KEY, bytes((len(data),)), data,
                         _TAIL))

    def send_packed(self, packed: Sequence[bytes], legacy: bool = False) -> None:
        """Frames packed by `pack`, in as few datagrams as fit (see `send_batch`); `legacy`:
        in the first batch format (fixarrays of at most 15 frames, 4 kB), for a peer whose
        tag ends `.b`."""
        if legacy:
            self._send_packed(packed, LEGACY_BATCH_MAX, LEGACY_BATCH_BYTES)
        else:
            self._send_packed(packed)

    def send_batch(self, msgs: Sequence[can.Message]) -> None:
        """Several frames in as few datagrams as fit (each one a msgpack array of them)."""
        self._send_packed([pack_message(m) for m in msgs])

    def _send_packed(self, packed_frames: Sequence[bytes], most: int = BATCH_MAX,
                     limit: int = BATCH_BYTES) -> None:
        chunk: list[bytes] = []
        size = 0
        for packed in packed_frames:
            if chunk and (len(chunk) == most or size + len(packed) > limit):
                self._send_chunk(chunk)
                chunk, size = [], 0
            chunk.append(packed)
            size += len(packed)
        if chunk:
            self._send_chunk(chunk)

    def _send_chunk(self, chunk: list[bytes]) -> None:
        n = len(chunk)
        if n == 1:
            self._sendto(chunk[0])
        else:  # a msgpack array of the packed maps: fixarray to 15, else array 16
            head = bytes([0x90 | n]) if n <= 15 else b"\xdc" + n.to_bytes(2, "big")
            self._sendto(head + b"".join(chunk))

    def _sendto(self, data: bytes) -> None:
        if self.own_filtered:  # the kernel drops its loop-back: nothing to remember
            try:
                self._tx.sendto(data, self._dest)
            except OSError as exc:
                raise can.CanOperationError(f"send failed: {exc.strerror}") from exc
            self.datagrams_sent += 1
            return
        with self._own_lock:
            self._own.append(data)
        try:
            self._sock.sendto(data, self._dest)
        except OSError as exc:
            with self._own_lock:
                self._own.remove(data)
            raise can.CanOperationError(f"send failed: {exc.strerror}") from exc
        self.datagrams_sent += 1

    def fileno(self) -> int:
        return self._sock.fileno()

    def shutdown(self) -> None:
        super().shutdown()
        if self._tx is not self._sock:
            self._tx.close()
        self._sock.close()
