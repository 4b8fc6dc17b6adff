"""A test-only transport: JSON datagrams on 127.0.0.1, `loop:HOST:PORT`.

It exists to prove that a transport is one folder plus one registry line: nothing outside
this folder knows it. `register()` is that line.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from hil import transports
from hil.errors import Problem
from hil.transports.base import PlantContext, PlantSide

NAME = "loopback"


def register() -> None:
    transports.register(NAME, __name__)


class LoopbackTransport:
    name = NAME
    link_name = "lo0"
    address_help = "'loop:HOST:PORT'"
    binding_keys: frozenset[str] = frozenset()

    def check_address(self, text: str) -> None:
        from tests.transports.loopback.link import parse

        parse(text)

    def load_binding_section(self, path: Path, doc: dict, actuators: dict,
                             problems: list[Problem]) -> None:
        return None  # signals travel by name: nothing to map

    @contextmanager
    def open_plant(self, ctx: PlantContext) -> Iterator[PlantSide]:
        from tests.transports.loopback.link import DatagramLink, parse
        from tests.transports.loopback.plant_port import LoopbackPlantPort

        host, port = parse("loop:127.0.0.1:0" if ctx.address == "auto" else ctx.address)
        inner = DatagramLink((host, port))
        link = ctx.make_link(inner, False)
        try:
            yield PlantSide(link, LoopbackPlantPort(link, ctx.binding.actuators), inner.address)
        finally:
            link.close()

    def attachments(self, binding: Any) -> Iterator[tuple[str, bytes, str]]:
        return iter(())

    def detector(self, attachments: dict[str, bytes]) -> Callable[[], Any]:
        raise NotImplementedError("the loopback transport has no audit detector")


TRANSPORT = LoopbackTransport()
