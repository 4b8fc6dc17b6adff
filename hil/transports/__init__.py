"""Transports as plug-ins: a binding's `transport` name -> the package that implements it.

Each transport is one folder here (codec, link, plant port, controller endpoint, binding
section, audit detector) whose `__init__` exposes `TRANSPORT`, an object of the
`hil.transports.base.Transport` protocol. Modules are imported on first use, as python-can's
interface registry does, so a MAVLink run never imports cantools. Another package adds a
transport with one `register()` call.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from hil.transports.base import Transport

REGISTRY: dict[str, str] = {
    "mavlink": "hil.transports.mavlink",
    "can": "hil.transports.can",
}


def register(name: str, module: str) -> None:
    """Make `transport = "<name>"` in a binding load `module.TRANSPORT`."""
    REGISTRY[name] = module


def names() -> tuple[str, ...]:
    return tuple(REGISTRY)


def get(name: str) -> Transport:
    """The transport registered as `name`; KeyError if none is."""
    return importlib.import_module(REGISTRY[name]).TRANSPORT
