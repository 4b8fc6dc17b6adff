"""MAVLink's links: `udp:HOST:PORT`, `tcp:HOST:PORT` and `serial:DEVICE:BAUD` addresses, and
the plant's (`listen`) and the controller's (`connect`) end of each.

Why one address type for three links: the scenario, the controller's `--link` and the
messages of the testbench name a link by one string, and the string says everything the
controller's end needs. Options the controller must share with the plant (a signing key file,
identities that differ from the defaults) travel in the same string as a query,
`udp:127.0.0.1:14560?signing_key=/abs/key&system=2`, so a controller started by hand is given
exactly what `hilbench run --external` prints.

Every received frame carries its `source` (`udp:127.0.0.1:50123`, `tcp:127.0.0.1:50124`,
`serial:/dev/ttyUSB0`); a plant-side link sends to its `peer` (a source the peer table chose,
`hil.transports.mavlink.peers`) and to any other source with `send_to`.
"""

from __future__ import annotations

from hil.transports.mavlink.links.base import (
    BITS_PER_BYTE,
    HELP,
    OPTIONS,
    SCHEMES,
    Address,
    PeerLink,
)

__all__ = ["BITS_PER_BYTE", "HELP", "OPTIONS", "SCHEMES", "Address", "PeerLink", "connect",
           "listen"]


def listen(address: Address) -> PeerLink:
    """The plant's end: it waits for peers (udp, tcp) or opens the device (serial)."""
    if address.scheme == "udp":
        from hil.transports.mavlink.links.udp import UdpLink

        return UdpLink.listen(address, learn_peer=False)
    if address.scheme == "tcp":
        from hil.transports.mavlink.links.tcp import TcpServerLink

        return TcpServerLink(address)
    from hil.transports.mavlink.links.serial import SerialLink

    return SerialLink(address)


def connect(address: Address) -> PeerLink:
    """The controller's end: to the plant's address (udp, tcp) or on the device (serial)."""
    if address.scheme == "udp":
        from hil.transports.mavlink.links.udp import UdpLink

        return UdpLink.connect(address)
    if address.scheme == "tcp":
        from hil.transports.mavlink.links.tcp import TcpClientLink

        return TcpClientLink(address)
    from hil.transports.mavlink.links.serial import SerialLink

    return SerialLink(address)
