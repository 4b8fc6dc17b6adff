"""Fixtures: the built ROV FMUs (extracted once per session), the ROV binding and protocol."""

from __future__ import annotations

import tomllib
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

from fmus.build import FMUS_DIR, ensure_fmu
from hil.transports.can.binding import CanBinding, load_can_binding
from hil.transports.can.codec import CanProtocol
from tests.fmus.helpers import Plant, extract_fmu

ROV_DIR = FMUS_DIR / "rov"
BINDING = ROV_DIR / "binding.toml"
DBC = ROV_DIR / "rov.dbc"


@pytest.fixture(scope="session")
def params() -> dict[str, float]:
    doc = tomllib.loads((ROV_DIR / "params.toml").read_text())
    return {k: float(v["value"]) for k, v in doc["parameters"].items()}


@pytest.fixture(scope="session")
def rov_fmus() -> dict[int, Path]:
    return {v: ensure_fmu("rov", v) for v in (2, 3)}


@pytest.fixture(scope="session")
def rov_unzipped(rov_fmus: dict[int, Path], tmp_path_factory: pytest.TempPathFactory) -> dict:
    root = tmp_path_factory.mktemp("rov_unzipped")
    return {v: extract_fmu(p, root / f"fmi{v}") for v, p in rov_fmus.items()}


@pytest.fixture
def make_rov(rov_unzipped: dict) -> Iterator[Callable[[int], Plant]]:
    plants: list[Plant] = []

    def make(version: int = 2) -> Plant:
        plants.append(Plant(rov_unzipped[version], version, name=f"rov{len(plants)}"))
        return plants[-1]

    yield make
    for plant in plants:
        plant.close()


@pytest.fixture(scope="session")
def binding() -> CanBinding:
    return load_can_binding(BINDING)


@pytest.fixture
def protocol(binding: CanBinding) -> CanProtocol:
    return CanProtocol(binding)
