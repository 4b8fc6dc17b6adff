"""MAVLink 2 over UDP: the state messages out, a command message and telemetry in, as the
binding's `[mavlink]` section says (default: ODOMETRY out, HIL_ACTUATOR_CONTROLS in).

Codec (`codec`), datagram link and addresses (`udp`), plant side (`plant_port`), controller
side (`endpoint`), message content and the binding section (`messages/`) and the audit's
detector (`audit`).
"""

from __future__ import annotations

import functools
import json
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING, Any

from hil.errors import Problem

if TYPE_CHECKING:
    from hil.binding_types import Binding, Signal
    from hil.transports.base import Detector, PlantContext, PlantSide

MESSAGES_ATTACHMENT = "mavlink_messages.json"


class MavlinkTransport:
    name = "mavlink"
    link_name = "mav0"
    address_help = "'udp:HOST:PORT' (port 0 picks a free one)"
    binding_keys: frozenset[str] = frozenset({"mavlink"})

    def check_address(self, text: str) -> None:
        from hil.transports.mavlink.udp import Address

        Address.parse(text)

    def load_binding_section(self, path: Path, doc: dict, actuators: dict[str, Signal],
                             problems: list[Problem]) -> Any:
        """The `[mavlink]` table: which messages carry which signal (`messages.section`)."""
        from hil.transports.mavlink.messages.section import load_section

        signals = doc.get("signals")
        state = signals.get("state") if isinstance(signals, dict) else None
        names = [n for n, v in state.items() if isinstance(v, dict)] \
            if isinstance(state, dict) else []
        return load_section(path, doc, names, actuators, problems)

    def carriers(self, binding: Binding) -> dict[str, str]:
        """Where each bound signal travels ("group.signal" -> message and field), for
        `hilbench inspect BINDING` and the run's result."""
        return dict(_messages(binding).carried_by)

    @contextmanager
    def open_plant(self, ctx: PlantContext) -> Iterator[PlantSide]:
        from hil.transports.base import PlantSide
        from hil.transports.mavlink.plant_port import MavlinkPlantPort
        from hil.transports.mavlink.udp import Address, UdpLink

        text = "udp:127.0.0.1:0" if ctx.address == "auto" else ctx.address
        udp = UdpLink.listen(Address.parse(text))
        link = ctx.make_link(udp, False)
        try:
            side = PlantSide(link, MavlinkPlantPort(link, ctx.binding), str(udp.local_address))
            side.stats["messages"] = _messages(ctx.binding).summary()
            yield side
        finally:
            link.close()

    def attachments(self, binding: Binding) -> Iterator[tuple[str, bytes, str]]:
        """The message map, so the audit knows which message marks a sample."""
        text = json.dumps(_messages(binding).summary(), indent=1).encode()
        return iter(((MESSAGES_ATTACHMENT, text, "application/json"),))

    def detector(self, attachments: dict[str, bytes]) -> Callable[[], Detector]:
        from hil.transports.mavlink.audit import MavlinkDetector

        try:
            marker = json.loads(attachments[MESSAGES_ATTACHMENT])["sample"]
        except (KeyError, ValueError, TypeError):
            marker = "ODOMETRY"  # a log written before the message map was attached
        return functools.partial(MavlinkDetector, str(marker))

    def __repr__(self) -> str:
        return f"<transport {self.name}>"


def _messages(binding: Binding):
    """The binding's message map (the default one for a binding made in code)."""
    from hil.transports.mavlink.messages.section import MessageMap

    mm = binding.transport_binding
    return mm if isinstance(mm, MessageMap) else MessageMap()


TRANSPORT: Any = MavlinkTransport()
