"""python-can's udp_multicast wire format on a socket that only this host can reach.

python-can's own `udp_multicast` bus binds its socket to every address (`::`), so a unicast
datagram from the LAN to its port is accepted as a CAN frame. For an interface-local IPv6
group (ff01::/16, RFC 4291) this bus binds to the group address itself, on the interface
the kernel routes multicast through: only datagrams sent to that group on this host arrive,
and the kernel never puts one on a wire. The payload is python-can's (msgpack of the message
fields), so the frames are the ones a python-can `udp_multicast` bus would carry.
"""

from __future__ import annotations

import socket
import struct
import time
from pathlib import Path

import can
from can.interfaces.udp_multicast.utils import pack_message, unpack_message

from hil.errors import LinkError

IPV6_ROUTES = Path("/proc/net/ipv6_route")
MAX_DATAGRAM = 4096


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
    """A python-can bus on an interface-local IPv6 group, bound to the group itself."""

    def __init__(self, channel: str, port: int, hop_limit: int = 1,
                 interface_index: int | None = None) -> None:
        self.group, self.port = channel, port
        self.index = multicast_interface() if interface_index is None else interface_index
        self._dest = (channel, port, 0, self.index)
        sock = socket.socket(socket.AF_INET6, socket.SOCK_DGRAM)
        try:
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEPORT, 1)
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
        self.channel_info = f"host-local udp_multicast [{channel}]:{port}"
        super().__init__(channel=channel)

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        self._sock.settimeout(timeout)
        try:
            data, _ = self._sock.recvfrom(MAX_DATAGRAM)
        except (TimeoutError, BlockingIOError):
            return None, False
        try:
            msg = unpack_message(data, replace={"timestamp": time.time()}, check=True)
        except Exception as exc:  # noqa: BLE001 - any undecodable datagram is one error
            raise can.CanOperationError("could not unpack received message") from exc
        return msg, False

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        try:
            self._sock.sendto(pack_message(msg), self._dest)
        except OSError as exc:
            raise can.CanOperationError(f"send failed: {exc.strerror}") from exc

    def fileno(self) -> int:
        return self._sock.fileno()

    def shutdown(self) -> None:
        super().shutdown()
        self._sock.close()
