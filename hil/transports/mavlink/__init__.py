"""MAVLink 2 over UDP, TCP or serial: the state messages out, a command message and telemetry
in, as the binding's `[mavlink]` section says (default: ODOMETRY out, HIL_ACTUATOR_CONTROLS
in).

Codec (`codec`), links and addresses (`links`: udp, tcp, serial), who is on the link
(`peers`), signing (`signing`), plant side (`plant_port`), controller side (`endpoint`),
message content and the binding section (`messages/`), the scenario's link options
(`options`), and the audit's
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
    from hil.transports.base import Detector, LinkSpec, PlantContext, PlantSide

MESSAGES_ATTACHMENT = "mavlink_messages.json"


class MavlinkTransport:
    name = "mavlink"
    link_name = "mav0"
    address_help = ("'udp:HOST:PORT' (port 0 picks a free one), 'tcp:HOST:PORT' or "
                    "'serial:DEVICE:BAUD'")
    binding_keys: frozenset[str] = frozenset({"mavlink"})

    def check_address(self, text: str) -> None:
        from hil.transports.mavlink.links import Address

        Address.parse(text)

    def check_link(self, spec: LinkSpec) -> tuple[list[Problem], dict]:
        """Identities, signing key, the controller's end, what fits a serial line."""
        from hil.transports.mavlink.options import check_link

        return check_link(spec)

    def check_plant(self, options: dict, binding: Binding, tunable: frozenset[str],
                    file: str) -> list[Problem]:
        """Once the FMU is known: the parameters `[link.ground]` serves must be tunable."""
        from hil.transports.mavlink.ground import tunable_problems

        return tunable_problems(options, binding, tunable, file)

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

    def prebind(self, address: str, options: dict) -> tuple[Any, str] | None:
        """The plant's UDP socket bound before the plant is set up, and the `--link` the
        controller is to be given, so the controller can start at once (the run hands the
        link back to `open_plant` as `options["prebound"]`); None for TCP and serial
        (their plant end is opened as the run comes to it)."""
        from hil.transports.mavlink import links
        from hil.transports.mavlink.options import LinkOptions

        text = "udp:127.0.0.1:0" if address == "auto" else address
        where = links.Address.parse(text).bare()
        if where.scheme != "udp":
            return None
        inner = links.listen(where)
        try:
            return inner, LinkOptions.from_dict(options or {}).controller_address(
                inner.local_address)
        except Exception:
            inner.close()
            raise

    @contextmanager
    def open_plant(self, ctx: PlantContext) -> Iterator[PlantSide]:
        """The plant's end of the link, its peer table and port. The address handed to the
        controller is the controller's end (`controller.link`) or the plant's own, with the
        options the controller must share (key file, identities) as a query."""
        from hil.transports.base import PlantSide
        from hil.transports.mavlink import links
        from hil.transports.mavlink.ground import Ground
        from hil.transports.mavlink.options import LinkOptions
        from hil.transports.mavlink.peers import PlantPeers
        from hil.transports.mavlink.plant_port import MavlinkPlantPort

        inner = ctx.options.get("prebound")  # bound early by `prebind`
        try:
            opts = LinkOptions.from_dict(ctx.options.get("link") or {})
            if inner is None:
                text = "udp:127.0.0.1:0" if ctx.address == "auto" else ctx.address
                inner = links.listen(links.Address.parse(text).bare())
            link = ctx.make_link(inner, False)
        except Exception:
            if inner is not None:  # a socket bound early is this call's to close
                inner.close()
            raise
        try:
            mine = str(inner.local_address)
            peers = PlantPeers(opts.controller, link, inner, opts.verifier(), ctx.event)
            key = opts.key()
            port = MavlinkPlantPort(link, ctx.binding, peers, opts.plant, key, lambda mm: Ground(
                opts.ground, ctx.binding, mm, opts.plant, key, ctx.read_outputs,
                ctx.write_parameters, ctx.tunable, ctx.event, link.time))
            side = PlantSide(link, port, opts.controller_address(inner.local_address))
        except Exception:
            link.close()
            raise
        try:
            yield side
        finally:
            link.close()
            side.stats = {"peers": peers.stats(), "link": {**inner.stats(), "address": mine},
                          "messages": _messages(ctx.binding).summary()}

    def attachments(self, binding: Binding) -> Iterator[tuple[str, bytes, str]]:
        """The message map, so the audit knows which message marks a sample."""
        text = json.dumps(_messages(binding).summary(), indent=1).encode()
        return iter(((MESSAGES_ATTACHMENT, text, "application/json"),))

    def detector(self, attachments: dict[str, bytes]) -> Callable[[], Detector]:
        from hil.transports.mavlink.audit import MavlinkDetector, baud_of

        try:
            marker = json.loads(attachments[MESSAGES_ATTACHMENT])["sample"]
        except (KeyError, ValueError, TypeError):
            marker = "ODOMETRY"  # a log written before the message map was attached
        return functools.partial(MavlinkDetector, baud_of(attachments), str(marker))

    def __repr__(self) -> str:
        return f"<transport {self.name}>"


def _messages(binding: Binding):
    """The binding's message map (the default one for a binding made in code)."""
    from hil.transports.mavlink.messages.section import MessageMap

    mm = binding.transport_binding
    return mm if isinstance(mm, MessageMap) else MessageMap()


TRANSPORT: Any = MavlinkTransport()
