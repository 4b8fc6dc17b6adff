"""MAVLink 2 over UDP: ODOMETRY out, HIL_ACTUATOR_CONTROLS and NAMED_VALUE_FLOAT in.

Codec (`codec`), datagram link and addresses (`udp`), plant side (`plant_port`), controller
side (`endpoint`), the binding's actuator channels (here) and the audit's detector (`audit`).
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING, Any

from hil.errors import Problem

if TYPE_CHECKING:
    from hil.binding_types import Binding, Signal
    from hil.transports.base import Detector, PlantContext, PlantSide

CHANNELS = 16  # HIL_ACTUATOR_CONTROLS.controls


class MavlinkTransport:
    name = "mavlink"
    link_name = "mav0"
    address_help = "'udp:HOST:PORT' (port 0 picks a free one)"
    binding_keys: frozenset[str] = frozenset()

    def check_address(self, text: str) -> None:
        from hil.transports.mavlink.udp import Address

        Address.parse(text)

    def load_binding_section(self, path: Path, doc: dict, actuators: dict[str, Signal],
                             problems: list[Problem]) -> None:
        """Every actuator needs its own index into HIL_ACTUATOR_CONTROLS.controls."""
        file = str(path)
        seen: dict[int, str] = {}
        for sig in actuators.values():
            key = f"signals.actuators.{sig.name}.channel"
            if not 0 <= sig.channel < CHANNELS:
                raw = doc.get("signals", {}).get("actuators", {}).get(sig.name, {})
                problems.append(Problem(file, key, raw.get("channel"), "an integer 0..15 "
                                        "(index into HIL_ACTUATOR_CONTROLS.controls)"))
            elif sig.channel in seen:
                problems.append(Problem(file, key, sig.channel,
                                        f"a channel not already used by '{seen[sig.channel]}'"))
            else:
                seen[sig.channel] = sig.name
        return None

    @contextmanager
    def open_plant(self, ctx: PlantContext) -> Iterator[PlantSide]:
        from hil.transports.base import PlantSide
        from hil.transports.mavlink.plant_port import MavlinkPlantPort
        from hil.transports.mavlink.udp import Address, UdpLink

        text = "udp:127.0.0.1:0" if ctx.address == "auto" else ctx.address
        udp = UdpLink.listen(Address.parse(text))
        link = ctx.make_link(udp, False)
        try:
            yield PlantSide(link, MavlinkPlantPort(link, ctx.binding), str(udp.local_address))
        finally:
            link.close()

    def attachments(self, binding: Binding) -> Iterator[tuple[str, bytes, str]]:
        return iter(())

    def detector(self, attachments: dict[str, bytes]) -> Callable[[], Detector]:
        from hil.transports.mavlink.audit import MavlinkDetector

        return MavlinkDetector

    def __repr__(self) -> str:
        return f"<transport {self.name}>"


TRANSPORT: Any = MavlinkTransport()
