"""Fixtures: the built hovercraft FMUs, extracted once per session."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

from fmus.build import ensure_fmu
from tests.fmus.helpers import Plant, extract_fmu


@pytest.fixture(scope="session")
def fmu_paths() -> dict[int, Path]:
    return {v: ensure_fmu("hovercraft", v) for v in (2, 3)}


@pytest.fixture(scope="session")
def unzipped(fmu_paths: dict[int, Path], tmp_path_factory: pytest.TempPathFactory) -> dict:
    root = tmp_path_factory.mktemp("unzipped")
    return {v: extract_fmu(p, root / f"fmi{v}") for v, p in fmu_paths.items()}


@pytest.fixture
def make_plant(unzipped: dict) -> Iterator[Callable[[int], Plant]]:
    plants: list[Plant] = []

    def make(version: int = 2) -> Plant:
        plants.append(Plant(unzipped[version], version, name=f"plant{len(plants)}"))
        return plants[-1]

    yield make
    for plant in plants:
        plant.close()
