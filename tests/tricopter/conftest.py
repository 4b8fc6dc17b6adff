"""Fixtures: the built tricopter FMUs, extracted once per session, and its parameters."""

from __future__ import annotations

from collections.abc import Callable, Iterator

import pytest

from controllers.tricopter.model import load_params
from fmus.build import ensure_fmu
from tests.fmus.helpers import Plant, extract_fmu


@pytest.fixture(scope="session")
def tri_fmus() -> dict:
    return {v: ensure_fmu("tricopter", v) for v in (2, 3)}


@pytest.fixture(scope="session")
def tri_unzipped(tri_fmus: dict, tmp_path_factory: pytest.TempPathFactory) -> dict:
    root = tmp_path_factory.mktemp("tri")
    return {v: extract_fmu(p, root / f"fmi{v}") for v, p in tri_fmus.items()}


@pytest.fixture
def make_tri(tri_unzipped: dict) -> Iterator[Callable[[int], Plant]]:
    plants: list[Plant] = []

    def make(version: int = 2) -> Plant:
        plants.append(Plant(tri_unzipped[version], version, name=f"tri{len(plants)}"))
        return plants[-1]

    yield make
    for plant in plants:
        plant.close()


@pytest.fixture(scope="session")
def tri_params() -> dict[str, float]:
    return load_params()
