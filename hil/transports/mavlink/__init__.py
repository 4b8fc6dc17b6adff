"""MAVLink 2 over UDP, TCP or serial: ODOMETRY out, HIL_ACTUATOR_CONTROLS and
NAMED_VALUE_FLOAT in.

Codec (`codec`), links and addresses (`links`: udp, tcp, serial), who is on the link
(`peers`), signing (`signing`), plant side (`plant_port`), controller side (`endpoint`), the
binding's actuator channels and the scenario's link options (`options`), and the audit's
detector (`audit`).
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING, Any

from hil.errors import Problem

if TYPE_CHECKING:
    from hil.binding_types import Binding, Signal
    from hil.transports.base import Detector, LinkSpec, PlantContext, PlantSide

CHANNELS = 16  # HIL_ACTUATOR_CONTROLS.controls


class MavlinkTransport:
    name = "mavlink"
    link_name = "mav0"
    address_help = ("'udp:HOST:PORT' (port 0 picks a free one), 'tcp:HOST:PORT' or "
                    "'serial:DEVICE:BAUD'")
    binding_keys: frozenset[str] = frozenset()

    def check_address(self, text: str) -> None:
        from hil.transports.mavlink.links import Address

        Address.parse(text)

    def check_link(self, spec: LinkSpec) -> tuple[list[Problem], dict]:
        """Identities, signing key, the controller's end, what fits a serial line."""
        from hil.transports.mavlink.options import check_link

        return check_link(spec)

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
        """The plant's end of the link, its peer table and port. The address handed to the
        controller is the controller's end (`controller.link`) or the plant's own, with the
        options the controller must share (key file, identities) as a query."""
        from hil.transports.base import PlantSide
        from hil.transports.mavlink import links
        from hil.transports.mavlink.options import LinkOptions
        from hil.transports.mavlink.peers import PlantPeers
        from hil.transports.mavlink.plant_port import MavlinkPlantPort

        opts = LinkOptions.from_dict(ctx.options.get("link") or {})
        text = "udp:127.0.0.1:0" if ctx.address == "auto" else ctx.address
        inner = links.listen(links.Address.parse(text).bare())
        link = ctx.make_link(inner, False)
        try:
            mine = str(inner.local_address)
            peers = PlantPeers(opts.controller, link, inner, opts.verifier(), ctx.event)
            port = MavlinkPlantPort(link, ctx.binding, peers, opts.plant, opts.key())
            side = PlantSide(link, port, opts.controller_address(inner.local_address))
        except Exception:
            link.close()
            raise
        try:
            yield side
        finally:
            link.close()
            side.stats = {"peers": peers.stats(), "link": {**inner.stats(), "address": mine}}

    def attachments(self, binding: Binding) -> Iterator[tuple[str, bytes, str]]:
        return iter(())

    def detector(self, attachments: dict[str, bytes]) -> Callable[[], Detector]:
        from hil.transports.mavlink.audit import MavlinkDetector, baud_of

        baud = baud_of(attachments)
        return (lambda: MavlinkDetector(baud)) if baud else MavlinkDetector

    def __repr__(self) -> str:
        return f"<transport {self.name}>"


TRANSPORT: Any = MavlinkTransport()
