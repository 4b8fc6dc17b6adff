"""The host-local bus's sockets: both bound to the interface-local group on its interface
(no LAN address, no IPv4), a large receive buffer, and none left open when one cannot be made."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import textwrap

import pytest

from hil.transports.can.link import CanAddress
from hil.transports.can.local_bus import HostLocalMulticastBus


def test_the_send_socket_is_bound_to_the_group_on_its_interface() -> None:
    address = CanAddress.fresh()
    assert address.port is not None
    with HostLocalMulticastBus(address.channel, address.port) as a, \
            HostLocalMulticastBus(address.channel, address.port) as b:
        assert a.own_filtered and a._tx is not a._sock
        assert a._tx.family == socket.AF_INET6
        host, port, _, scope = a._tx.getsockname()
        assert host == address.channel and scope == a.index and port != address.port
        assert a._sock.getsockname()[0] == address.channel
        a.send_packed([a.pack(0x10, b"\x01", "a")])
        assert b.recv_raw(5.0) == (0x10, b"\x01", "a")  # the peer hears it
        assert a.recv_raw(0.2) is None  # its own, dropped by the kernel filter


def test_the_receive_buffer_is_as_large_as_the_kernel_allows() -> None:
    """A controller paused for seconds in lockstep finds dozens of 8 kB batches waiting."""
    address = CanAddress.fresh()
    assert address.port is not None
    rmem_max = int(open("/proc/sys/net/core/rmem_max").read())
    with HostLocalMulticastBus(address.channel, address.port) as bus:
        got = bus._sock.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF)
        assert got >= min(2 * rmem_max, 8 << 20) > 212992 or rmem_max <= 212992


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="/proc/self/fd")
def test_no_socket_left_open_when_the_send_socket_cannot_be_made() -> None:
    """With 1, 2, 3... file descriptors free, opening fails until it succeeds (with one
    free: the receive socket opens, the send socket cannot): each failure is one LinkError
    and leaves no socket open (run in a child: it lowers RLIMIT_NOFILE)."""
    code = textwrap.dedent("""
        import os, resource
        from hil.errors import LinkError
        from hil.transports.can.link import CanAddress, CanLink
        address = CanAddress.fresh()
        def sockets():
            return sum(os.readlink(f"/proc/self/fd/{f}").startswith("socket")
                       for f in os.listdir("/proc/self/fd") if os.path.exists(f"/proc/self/fd/{f}"))
        before = sockets()
        resource.setrlimit(resource.RLIMIT_NOFILE, (64, 64))
        for free in range(1, 8):
            hold = []
            try:
                while True:
                    hold.append(open("/dev/null"))
            except OSError:
                pass
            for _ in range(free):
                hold.pop().close()
            try:
                link = CanLink(address)
            except LinkError:
                link = None
            for f in hold:
                f.close()
            print(free, "opened" if link else "failed", sockets() - before)
            if link is not None:
                assert link.stats()["own_datagrams_filtered"]
                link.close()
                break
    """)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=60, cwd=os.getcwd(), check=True).stdout
    runs = [line.split() for line in out.strip().splitlines()]
    failed = [r for r in runs if r[1] == "failed"]
    assert failed and runs[-1][1] == "opened" and runs[-1][2] == "2", out
    assert all(r[2] == "0" for r in failed), out
