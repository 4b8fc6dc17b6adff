"""Compatibility: the UDP link moved to `hil.transports.mavlink.links` (udp, tcp, serial)."""

from hil.transports.mavlink.links.base import Address
from hil.transports.mavlink.links.udp import UdpLink

__all__ = ["Address", "UdpLink"]
