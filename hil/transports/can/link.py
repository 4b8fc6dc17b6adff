"""CAN as a `Link`: classic frames over python-can (udp_multicast, socketcan, virtual).

- `udp_multicast` (default): between processes on a kernel without vcan. `fresh()` picks a
  random group in ff01::/16, the interface-local scope (RFC 4291): the kernel never puts such
  a datagram on a wire. An IPv4 group (239.x) or a wider IPv6 scope leaves the host on the
  LAN; a scenario may name one on purpose (`CanAddress.host_local` says so). On Linux a socket
  bound to a port receives every joined group's datagrams on that port, so a run is isolated
  by its *port* too: `fresh()` picks a free one. Multicast loops back to the sender: each link
  tags what it sends (the packed `channel`) and drops its own frames; a frame with its tag
  that it never sent is another process impersonating it, refused as `impersonated`.
- `socketcan`: a real or virtual (`vcan0`) SocketCAN interface where the kernel has one;
  `virtual`: python-can's in-process bus, for tests.

What the bus carries is checked on receive: remote, error and FD frames, unknown IDs and
wrong lengths are counted and logged as rejections (never raised). Every frame seen is
accounted for the bus load and, if `record`, kept for a candump/ASC export (python-can's).
"""

from __future__ import annotations

import ipaddress
import logging
import os
import secrets
import socket
import threading
import time
from collections import Counter, deque
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import can

from hil.errors import LinkError
from hil.link import Frame, Link
from hil.transports.can.bus_load import DEFAULT_BITRATE, STANDARD_ID_MAX, BusLoad, frame_bits
from hil.transports.can.frame_log import FrameLog
from hil.transports.can.local_bus import (
    BATCH_TAG_SUFFIX,
    LEGACY_BATCH_TAG_SUFFIX,
    HostLocalMulticastBus,
)

# BusLoad and frame_bits live in bus_load.py; importable from here as before
__all__ = ["BusLoad", "CanAddress", "CanLink", "Rejections", "frame_bits"]

log = logging.getLogger(__name__)

INTERFACES = ("udp_multicast", "socketcan", "virtual")
CLASSIC_MAX_DLC = 8
EXTENDED_ID_MAX = 0x1FFFFFFF
ECHO_WINDOW = 4096  # own frames sent and not yet looped back (more: the kernel lost some)


# ---------------------------------------------------------------- addresses


@dataclass(frozen=True)
class CanAddress:
    """`can:udp_multicast:GROUP:PORT[?batch]` (IPv6 group in brackets), `can:socketcan:IFACE`,
    `can:virtual:CHANNEL`. `?batch`: the group's nodes all read batch datagrams (a stock
    python-can node cannot), as on a run's own fresh group, which nobody else knows."""

    interface: str
    channel: str
    port: int | None = None
    batch: bool = False

    @classmethod
    def parse(cls, text: str) -> CanAddress:
        scheme, _, rest = text.partition(":")
        interface, _, rest = rest.partition(":")
        if scheme != "can" or interface not in INTERFACES or not rest:
            raise ValueError(f"CAN address {text!r}: expected 'can:udp_multicast:GROUP:PORT', "
                             "'can:socketcan:IFACE' or 'can:virtual:CHANNEL'")
        if interface != "udp_multicast":
            return cls(interface, rest)
        rest, batch = (rest[:-6], True) if rest.endswith("?batch") else (rest, False)
        if rest.startswith("["):
            group, _, port = rest[1:].partition("]:")
        else:
            group, _, port = rest.rpartition(":")
        if not group or not port.isdigit() or not 0 < int(port) <= 65535:
            raise ValueError(f"CAN address {text!r}: expected GROUP:PORT with a port 1..65535 "
                             "(an IPv6 group as [ff01::1]:PORT)")
        return cls(interface, group, int(port), batch)

    @classmethod
    def fresh(cls) -> CanAddress:
        """A udp_multicast address of its own for one run: a random interface-local IPv6
        group (ff01::/16, never leaves the host) and a free port."""
        group = str(ipaddress.IPv6Address((0xFF01 << 112) | (1 + secrets.randbits(64))))
        with socket.socket(socket.AF_INET6, socket.SOCK_DGRAM) as probe:
            probe.bind(("::1", 0))
            port = probe.getsockname()[1]
        return cls("udp_multicast", group, port, batch=True)

    @property
    def host_local(self) -> bool:
        """True where the bus cannot put a frame on the LAN: an interface-local IPv6 group,
        SocketCAN (a kernel interface) or python-can's in-process virtual bus."""
        if self.interface != "udp_multicast":
            return True
        try:
            group = ipaddress.ip_address(self.channel)
        except ValueError:
            return False
        return group.version == 6 and (int(group) >> 112) & 0xFF0F == 0xFF01

    def __str__(self) -> str:
        if self.interface != "udp_multicast":
            return f"can:{self.interface}:{self.channel}"
        group = f"[{self.channel}]" if ":" in self.channel else self.channel
        return f"can:udp_multicast:{group}:{self.port}" + ("?batch" if self.batch else "")


# ---------------------------------------------------------------- rejections


class Rejections:
    """Counted and logged rejections by reason; logs the first of each kind, then every
    1000th, so a flood of bad frames cannot flood the log."""

    def __init__(self, source: str) -> None:
        self.source = source
        self.counts: Counter[str] = Counter()
        self.by_key: Counter[tuple[str, str]] = Counter()
        self.n = 0  # = total, kept as it goes: a per-frame caller compares it, no copy
        self.last_reason: str | None = None

    def reject(self, reason: str, key: str, detail: str) -> None:
        self.n += 1
        self.last_reason = reason
        self.counts[reason] += 1
        self.by_key[(reason, key)] += 1
        n = self.by_key[(reason, key)]
        if n == 1 or n % 1000 == 0:
            log.warning("%s: rejected (%s, %s): %s [%d so far]", self.source, reason, key,
                        detail, n)

    @property
    def total(self) -> int:
        return sum(self.counts.values())


# ---------------------------------------------------------------- the link


# (frame, reason, detail) of a frame the link refused, for the run's log
RejectHook = Callable[[Frame, str, str], None]


class CanLink(Link):
    """One node on a CAN bus. `expected` maps each accepted CAN ID to its length (from the
    DBC, `CanCodec.frame_lengths()`); None accepts every classic frame.

    On udp_multicast a link with `one_peer` (the default) talks to one other node: the first
    node it hears becomes its peer, and frames from any other sender are refused as
    `foreign` (a spoofer on the group cannot reach the plant's actuators or stop the
    controller). Its own tag on a frame it did not send (none of its frames still to loop
    back) is `impersonated`: the tag is no secret on the group. `on_reject` hears every
    refused frame.

    `batch` (bool, or a callable asked at each send): on an address marked `?batch`, frames
    for a peer whose bus reads batches (its tag says so) wait and leave as one datagram at the
    next receive (a poll too), `flush` or close: the same frames, order and accounting in
    fewer datagrams, for a node that waits right after it sends; a send error surfaces there.
    A peer whose tag ends `.b2` reads this bus's batches (up to 64 frames, 8 kB); an older
    one ending `.b` reads at most 15 frames, 4 kB: it gets batches of that size.
    """

    def __init__(self, address: CanAddress | str, *, expected: Mapping[int, int] | None = None,
                 bitrate: int = DEFAULT_BITRATE, window: float = 1.0,
                 clock: Callable[[], float] = time.monotonic, record: bool = True,
                 log_channel: str | None = None, one_peer: bool = True,
                 on_reject: RejectHook | None = None, record_to: Sequence[Path] = (),
                 batch: bool | Callable[[], bool] = False) -> None:
        super().__init__()
        self._closed = True  # until the bus is open: no warning from __del__ on failure
        self.address = CanAddress.parse(address) if isinstance(address, str) else address
        self.expected = dict(expected) if expected is not None else None
        self.load = BusLoad(bitrate, window)
        self.rejections = Rejections(str(self.address))
        self.clock = clock
        self.sent = self.received = 0
        self._record = record
        self._frames: list[can.Message] = []
        self._tag = f"n{os.getpid()}x{secrets.token_hex(4)}"
        self._batch = batch
        self._out: list[bytes] = []  # batched frames (packed) not yet on the bus
        self.one_peer = one_peer and self.address.interface == "udp_multicast"
        self.peer: str | None = None  # the other node's tag, once heard
        self._echoes: deque[tuple[int, bytes]] = deque(maxlen=ECHO_WINDOW)
        self._echo_lock = threading.Lock()  # realtime: a forwarder thread sends too
        self.on_reject = on_reject
        self.log_channel = log_channel or (
            self.address.channel if self.address.interface == "socketcan" else "can0")
        self._bus = self._open()
        self._local_bus = isinstance(self._bus, HostLocalMulticastBus)
        if self._local_bus:
            self._tag += BATCH_TAG_SUFFIX  # this node's bus reads batch datagrams
        try:
            self._frame_log = FrameLog(record_to) if record_to else None
        except LinkError:
            self._bus.shutdown()
            raise
        self._closed = False

    def _open(self) -> can.BusABC:
        """Interface-local group: a bus bound to the group (no LAN unicast gets in)."""
        a = self.address
        kwargs: dict = {"interface": a.interface, "channel": a.channel}
        if a.interface == "udp_multicast":
            kwargs |= {"port": a.port, "fd": False}
        elif a.interface == "socketcan":
            kwargs |= {"fd": False}
        try:
            if a.interface == "udp_multicast" and a.host_local and a.port is not None:
                return HostLocalMulticastBus(a.channel, a.port)
            return can.Bus(**kwargs)
        except (can.CanError, OSError, ValueError, ImportError) as exc:
            cause = exc.__cause__ or exc
            raise LinkError(f"cannot open CAN bus {a}: {cause}") from exc

    # -- sending

    def send(self, frame: Frame) -> None:
        """Put one classic frame on the bus; a frame that is not one raises LinkError."""
        if frame.can_id is None or not 0 <= frame.can_id <= EXTENDED_ID_MAX:
            raise LinkError(f"{self.address}: CAN frame needs an ID 0..0x1FFFFFFF, "
                            f"got {frame.can_id!r}")
        if len(frame.data) > CLASSIC_MAX_DLC:
            raise LinkError(f"{self.address}: classic CAN carries at most 8 bytes, "
                            f"ID 0x{frame.can_id:03X} has {len(frame.data)}")
        if self._local_bus:  # packed as python-can would, without a can.Message
            self._send_local(self._bus.pack(frame.can_id, frame.data, self._tag))  # type: ignore[attr-defined]
        else:
            msg = can.Message(arbitration_id=frame.can_id, data=frame.data,
                              is_extended_id=frame.can_id > STANDARD_ID_MAX, is_fd=False,
                              channel=self._tag if self.address.interface == "udp_multicast"
                              else None)
            if self.address.interface == "udp_multicast":
                with self._echo_lock:  # (the host-local bus drops its own echoes itself)
                    self._echoes.append((frame.can_id, bytes(frame.data)))
            try:
                self._bus.send(msg)
            except can.CanError as exc:
                raise LinkError(f"{self.address}: send of ID 0x{frame.can_id:03X} failed: "
                                f"{exc}") from exc
        self.sent += 1
        self._seen(frame, is_rx=False)

    def _send_local(self, packed: bytes) -> None:
        if self._batching():
            self._out.append(packed)
            return
        self.flush()
        try:
            self._bus.send_packed([packed])  # type: ignore[attr-defined]
        except can.CanError as exc:
            raise LinkError(f"{self.address}: send failed: {exc}") from exc

    def _batching(self) -> bool:
        """Batch this send: asked for, and the peer's bus reads batches (of either format)."""
        reads = (self._local_bus and self.address.batch and self.peer is not None
                 and self.peer.endswith((BATCH_TAG_SUFFIX, LEGACY_BATCH_TAG_SUFFIX)))
        return bool(self._batch) and reads and (not callable(self._batch) or self._batch())

    def flush(self) -> None:
        """Put the batched frames on the bus (one datagram per batch that fits)."""
        if not self._out:
            return
        out, self._out = self._out, []
        try:
            self._bus.send_packed(  # type: ignore[attr-defined]  # the host-local bus
                out, legacy=self.peer is not None and self.peer.endswith(LEGACY_BATCH_TAG_SUFFIX))
        except can.CanError as exc:
            raise LinkError(f"{self.address}: send of {len(out)} batched frame(s) failed: "
                            f"{exc}") from exc

    # -- receiving

    def recv(self, timeout: float | None = None) -> Frame | None:
        """`Link.recv`; a frame of a batch datagram already read is taken at once (no clock,
        no flush: nothing waits), as most of a sample's frames are."""
        if self._local_bus:
            pending = self._bus.pending  # type: ignore[attr-defined]
            while pending:
                frame = self._take(pending.popleft())
                if frame is not None:
                    return frame
        return super().recv(timeout)

    def _take(self, msg: tuple[int, bytes, str] | can.Message) -> Frame | None:
        """The frame if acceptable (counted and accounted), else None (refused or own)."""
        frame = self._accept_plain(*msg) if type(msg) is tuple else self._accept(msg)  # type: ignore[arg-type]
        if frame is not None:
            self.received += 1
            self._seen(frame, is_rx=True)
        return frame

    def _recv_internal(self, timeout: float | None) -> Frame | None:
        """Next acceptable frame; rejected ones are counted and skipped within the timeout.
        Batched frames leave first, a poll (timeout 0) included: a caller that only polls
        (a lockstep plant whose controller stalled, paused or died: it no longer waits for
        answers) would otherwise hold its frames until close, and the controller would
        never hear them again (a poll that kept them saved one datagram per sample, no
        measurable CPU)."""
        if self._out:
            self.flush()
        deadline = None if timeout is None else time.monotonic() + timeout
        recv = self._bus.recv_raw if self._local_bus else self._bus.recv  # type: ignore[attr-defined]
        while True:
            left = None if deadline is None else max(0.0, deadline - time.monotonic())
            try:
                msg = recv(left)
            except can.CanOperationError as exc:  # e.g. an undecodable datagram on the port
                self._reject(None, "undecodable", "-", str(exc))
                msg = None
                if deadline is None:
                    continue
            if msg is not None:
                frame = self._take(msg)
                if frame is not None:
                    return frame
                continue  # our own or a rejected frame: what is queued behind it still counts
            if deadline is not None and time.monotonic() >= deadline:
                return None

    def _accept_plain(self, can_id: int, data: bytes, sender: str) -> Frame | None:
        """A plain classic data frame from the host-local bus (standard ID, no flags)."""
        if sender == self._tag:
            self._reject(Frame(data, can_id), "impersonated", f"0x{can_id:03X}", "carries "
                         "this node's tag, but this node never sent it")
            return None  # (the bus dropped this node's own datagrams already)
        if self.one_peer and sender != self.peer:
            if self.peer is not None:
                self._reject(Frame(data, can_id), "foreign", f"0x{can_id:03X}",
                             f"from {sender!r}, the peer is {self.peer!r}")
                return None
            self.peer = sender
        return self._expected(Frame(data, can_id))

    def _expected(self, frame: Frame) -> Frame | None:
        """The frame if the DBC knows its ID and length (or nothing is expected)."""
        if self.expected is not None:
            can_id = frame.can_id or 0
            want = self.expected.get(can_id)
            if want is None:
                self._reject(frame, "unknown_id", f"0x{can_id:03X}", "ID not in the DBC")
                return None
            if len(frame.data) != want:
                self._reject(frame, "wrong_length", f"0x{can_id:03X}",
                             f"{len(frame.data)} bytes, the DBC says {want}")
                return None
        return frame

    def _accept(self, msg: can.Message) -> Frame | None:
        key = f"0x{msg.arbitration_id:03X}"
        frame = Frame(bytes(msg.data), msg.arbitration_id)
        if self.address.interface == "udp_multicast" and msg.channel == self._tag:
            if self._local_bus or not self._own_echo(msg.arbitration_id, bytes(msg.data)):
                self._reject(frame, "impersonated", key, "carries this node's tag, but this "
                             "node never sent it")
            return None  # our own frame, looped back by multicast
        if self.one_peer:
            sender = str(msg.channel)
            if self.peer is None:
                self.peer = sender
            elif sender != self.peer:
                self._reject(frame, "foreign", key, f"from {sender!r}, the peer is {self.peer!r}")
                return None
        if msg.is_error_frame or msg.is_remote_frame or msg.is_fd:
            kind = "error" if msg.is_error_frame else "remote" if msg.is_remote_frame else "fd"
            self._reject(frame, f"{kind}_frame", key, f"{kind} frame, not a classic data frame")
            return None
        return self._expected(frame)

    def _own_echo(self, can_id: int, data: bytes) -> bool:
        """True for a frame this link sent, come back by multicast loop (FIFO; earlier ones waiting
        were lost to the kernel and are forgotten)."""
        with self._echo_lock:
            try:
                i = self._echoes.index((can_id, data))
            except ValueError:
                return False
            for _ in range(i + 1):
                self._echoes.popleft()
            return True

    def _reject(self, frame: Frame | None, reason: str, key: str, detail: str) -> None:
        self.rejections.reject(reason, key, detail)
        if self.on_reject is not None:
            self.on_reject(frame if frame is not None else Frame(b""), reason, detail)

    # -- accounting and export

    def _seen(self, frame: Frame, is_rx: bool) -> None:
        t = self.clock()
        self.load.add(t, frame)
        if self._record:
            self._frames.append(can.Message(
                timestamp=t, arbitration_id=frame.can_id or 0, data=frame.data,
                is_extended_id=(frame.can_id or 0) > STANDARD_ID_MAX, is_rx=is_rx,
                channel=self.log_channel))
        if self._frame_log is not None:
            data = frame.data
            self._frame_log.write_frame(t, frame.can_id or 0,
                                        data if type(data) is bytes else bytes(data), is_rx,
                                        self.log_channel)

    @property
    def tag(self) -> str:
        """What this node writes in the packed `channel` field on udp_multicast (the sender
        its peers know it by; anyone on the group can read it)."""
        return self._tag

    @property
    def frames(self) -> list[can.Message]:
        """The frames seen so far (sent and received), oldest first."""
        return list(self._frames)

    def stats(self) -> dict:
        """Counts, rejections and the bus load, for the run's result and log."""
        bus = self._bus
        datagrams = {"datagrams_sent": bus.datagrams_sent, "datagrams_received":
                     bus.datagrams_received, "own_datagrams_dropped": bus.own_dropped,
                     "own_datagrams_filtered": bus.own_filtered} \
            if isinstance(bus, HostLocalMulticastBus) else {}
        return {"address": str(self.address), "host_local": self.address.host_local,
                "sent": self.sent, "received": self.received, **datagrams,
                "rejected": dict(self.rejections.counts), "bus_load": self.load.report()}

    def export(self, path: str | Path) -> Path:
        """Write the frames seen with python-can's writer for the suffix: `.log` (candump
        -l format, readable by `cantools decode`), `.asc` (Vector ASC), `.blf`, `.csv`."""
        path = Path(path)
        try:
            writer = can.Logger(path)
        except ValueError as exc:
            raise LinkError(f"{path}: {exc}") from exc
        try:
            for msg in self._frames:
                writer.on_message_received(msg)
        finally:
            writer.stop()
        return path

    def _close(self) -> None:
        try:
            self.flush()
        except LinkError as exc:  # closing anyway: say what was lost
            log.warning("%s: %s (at close)", self.address, exc)
        try:
            if self._frame_log is not None:
                self._frame_log.close()
        finally:
            self._bus.shutdown()
