"""Frame-file exports as transport plug-ins: `.tlog` for MAVLink, `.asc`/`.blf` for CAN.

Why here: the testbench names no message and imports neither pymavlink nor cantools, but a
frame file is a transport's format. A run's log keeps every frame's raw bytes on its link
topics; the exporter (`testbench.export`) hands them over as `ExportFrame`s, and the run's
transport writes them. A transport offers formats by a module `export` in its package (beside
its `__init__`) with `FORMATS: dict[str, Writer]`; a transport without one offers none.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path

from hil.transports import REGISTRY


@dataclass(frozen=True, slots=True)
class ExportFrame:
    """One frame copy from the log: when (Unix ns), which link and direction, its bytes and
    the transport's message id (MAVLink msgid, CAN arbitration id)."""

    time_ns: int
    link: str
    direction: str  # "to_controller" | "to_plant"
    raw: bytes
    msg_id: int


# frames in time order, the file to write -> frames written
Writer = Callable[[Iterable[ExportFrame], Path], int]


def formats(transport: str) -> dict[str, Writer]:
    """The frame formats the transport `transport` writes ({} for an unknown transport or
    one without an `export` module)."""
    module = REGISTRY.get(transport)
    if module is None:
        return {}
    try:
        found = importlib.import_module(f"{module}.export")
    except ModuleNotFoundError as exc:
        if exc.name != f"{module}.export":
            raise
        return {}
    return dict(getattr(found, "FORMATS", {}))
