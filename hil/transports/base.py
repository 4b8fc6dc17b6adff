"""What a transport provides, so that nothing above `hil/transports/` names a message.

The run (testbench) asks a transport for four things: is this address one of yours, read
your section of a binding, open the plant side of a run, and (for the audit) a detector
that reads a direction's raw frames back from the log.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from contextlib import AbstractContextManager
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol

from hil.errors import Problem
from hil.impaired_link import ImpairedLink
from hil.link import Link
from hil.plant_port import PlantPort

if TYPE_CHECKING:
    from hil.binding_types import Binding, Signal

# inner link, bus_crc -> that link inside the run's impairment layer
MakeLink = Callable[[Link, bool], ImpairedLink]


@dataclass
class PlantContext:
    """What the run hands a transport to open its plant side."""

    address: str  # from the scenario; "auto" asks the transport for a fresh one
    binding: Binding
    make_link: MakeLink
    read_outputs: Callable[[list[str]], list[float]]  # FMU outputs by name, in order
    event: Callable[..., None]  # (t, kind, message, **details) -> a /events record
    out_dir: Path
    options: dict[str, Any] = field(default_factory=dict)  # transport-specific scenario parts
    # FMU variables by name, set between two plant steps (a ground station's PARAM_SET)
    write_parameters: Callable[[dict[str, float]], None] | None = None
    tunable: frozenset[str] = frozenset()  # FMU variables that may change during a run


@dataclass
class LinkSpec:
    """What a scenario says about its link beyond the address, for the transport to check
    (`Transport.check_link`, optional): the controller's end of the link
    (`controller.link`), a signing key file (`link.signing_key`), identities
    (`[link.identity]`), and what sizes the traffic (period, heartbeat rate)."""

    file: str
    address: str
    controller_link: str = ""
    signing_key: Path | None = None
    identity: dict[str, Any] = field(default_factory=dict)
    period: float = 0.1
    heartbeat_hz: float = 1.0
    ground: dict[str, Any] = field(default_factory=dict)  # [link.ground]
    parameters: tuple[str, ...] = ()  # the binding's parameter names


@dataclass
class PlantSide:
    """An open plant side: the link the loop drives, its port, the address the controller
    is given, and what the transport counted (filled when it closes)."""

    link: ImpairedLink
    port: PlantPort
    address: str
    stats: dict[str, Any] = field(default_factory=dict)


class Detector(Protocol):
    """Reads one link direction's delivered frames back from the log (the audit).

    Optional, looked up by name: `events` (the loss timeline for the plots),
    `report_against(other)` (judge this direction against what the other one carried, as
    CAN's commands against the SYNCs received) and `legacy_sample_t(record)` (the sample
    time of a record written before link records carried `sample_t`).
    """

    def feed(self, t: float, raw: bytes, record: dict | None = None) -> float | None: ...
    def report(self) -> dict[str, Any]: ...


class Transport(Protocol):
    """Optional, looked up by name: `check_link(spec: LinkSpec) -> (problems, options)`, the
    scenario's link options checked before anything starts; the options reach `open_plant`
    as `PlantContext.options["link"]`. A transport without it takes no link options.
    `check_plant(options, binding, tunable, file) -> problems`, also optional: what can only
    be checked once the FMU is known (`tunable`: its variables that may change mid-run), run
    before anything starts (MAVLink: the parameters a ground station may set)."""

    name: str
    link_name: str  # the link's name in the log (`/link/<link_name>/<direction>`)
    address_help: str  # what an address looks like, for error messages
    binding_keys: frozenset[str]  # top-level binding keys the transport owns

    def check_address(self, text: str) -> None:
        """Raise ValueError unless `text` is an address of this transport."""

    def load_binding_section(self, path: Path, doc: dict, actuators: dict[str, Signal],
                             problems: list[Problem]) -> Any:
        """The transport's part of a binding (None if it has none); problems appended."""

    def open_plant(self, ctx: PlantContext) -> AbstractContextManager[PlantSide]:
        """The plant side of a run, closed (and its stats filled) on exit."""

    def attachments(self, binding: Binding) -> Iterator[tuple[str, bytes, str]]:
        """Files the log should carry (name, bytes, media type), e.g. a DBC."""

    def detector(self, attachments: dict[str, bytes]) -> Callable[[], Detector]:
        """A factory of audit detectors for a log with these attachments."""
