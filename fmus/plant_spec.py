"""Reading a plant folder: ``params.toml`` and ``variables.toml`` into a :class:`Plant`.

A plant is a folder ``fmus/<name>/`` with ``params.toml`` (parameters and initial state, the
single source of the numbers), ``variables.toml`` (states, inputs, locals) and ``model.c``
(the right-hand side). This module checks the files and fixes the variable order: the value
reference of a variable is its position in :attr:`Plant.variables`, the order the generated
config.h and modelDescription.xml share.
"""

from __future__ import annotations

import math
import re
import tomllib
from dataclasses import dataclass
from pathlib import Path

from hil.errors import FmuBuildError

H_INT_DEFAULT = 0.001

# Base-unit exponents (kg, m, s, rad) of the unit atoms used in the toml files.
UNIT_ATOMS: dict[str, dict[str, int]] = {
    "kg": {"kg": 1},
    "m": {"m": 1},
    "s": {"s": 1},
    "rad": {"rad": 1},
    "N": {"kg": 1, "m": 1, "s": -2},
}
BASE_UNIT_ORDER = ("kg", "m", "s", "A", "K", "mol", "cd", "rad")
KINDS = ("VK_INDEPENDENT", "VK_STATE", "VK_INPUT", "VK_FIXED", "VK_TUNABLE", "VK_LOCAL")
_IDENTIFIER = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")


@dataclass(frozen=True)
class Variable:
    """One scalar float64 variable of the FMU; the value reference is its list index."""

    name: str
    kind: str  # one of KINDS without the VK_ prefix, lower case
    unit: str
    description: str
    start: float | None = None


@dataclass(frozen=True)
class Plant:
    """Everything the generators need about one plant."""

    name: str
    folder: Path
    variables: tuple[Variable, ...]
    states: tuple[str, ...]
    experiment: dict[str, float]
    description: str


# ---------------------------------------------------------------- plants and variables


def _read_toml(path: Path) -> dict:
    try:
        return tomllib.loads(path.read_text())
    except (OSError, tomllib.TOMLDecodeError) as exc:
        raise FmuBuildError(f"{path}: {exc}") from exc


def _parameters(params: dict, path: Path) -> list[Variable]:
    out = []
    for name, entry in params.get("parameters", {}).items():
        try:
            kind = "tunable" if entry.get("variability", "fixed") == "tunable" else "fixed"
            out.append(
                Variable(name, kind, entry["unit"], entry["description"], float(entry["value"]))
            )
        except (KeyError, TypeError, ValueError) as exc:
            raise FmuBuildError(f"{path}: parameter {name!r}: bad or missing {exc}") from exc
        if not math.isfinite(out[-1].start or 0.0):
            raise FmuBuildError(f"{path}: parameter {name!r} must be finite")
    return out


def _initial_parameters(states: dict, initial: dict, path: Path) -> list[Variable]:
    out = []
    for name, entry in states.items():
        if name not in initial:
            raise FmuBuildError(f"{path}: [initial] has no value for state {name!r}")
        desc = f"initial value of {name}: {entry['description']}"
        out.append(Variable(f"{name}0", "fixed", entry["unit"], desc, float(initial[name])))
    return out


def _spec_variables(spec: dict, path: Path) -> tuple[list[Variable], ...]:
    """States, inputs, derivative locals and model locals from variables.toml."""
    try:
        states, inputs = spec.get("states", {}), spec.get("inputs", {})
        return (
            [Variable(n, "state", e["unit"], e["description"]) for n, e in states.items()],
            [Variable(n, "input", e["unit"], e["description"], 0.0) for n, e in inputs.items()],
            [
                Variable(f"der_{n}", "local", e["der_unit"], f"time derivative of {n}")
                for n, e in states.items()
            ],
            [
                Variable(n, "local", e["unit"], e["description"])
                for n, e in spec.get("locals", {}).items()
            ],
        )
    except (KeyError, TypeError, AttributeError) as exc:
        raise FmuBuildError(f"{path}: missing or bad entry {exc}") from exc


def _experiment(model: dict) -> dict[str, float]:
    defaults = {"start_time": 0.0, "stop_time": 10.0, "step_size": 0.01}
    return {k: float(model.get(k, d)) for k, d in defaults.items()}


def load_plant(folder: Path) -> Plant:
    """Read params.toml and variables.toml of a plant folder into a Plant."""
    params_path, spec_path = folder / "params.toml", folder / "variables.toml"
    params, spec = _read_toml(params_path), _read_toml(spec_path)
    states, inputs, ders, locals_ = _spec_variables(spec, spec_path)
    variables = [Variable("time", "independent", "s", "simulation time"), *states, *inputs]
    variables += _parameters(params, params_path)
    variables += _initial_parameters(spec["states"], params.get("initial", {}), params_path)
    variables.append(Variable("h_int", "fixed", "s", "internal RK4 step", H_INT_DEFAULT))
    model = spec.get("model", {})
    plant = Plant(
        name=folder.name,
        folder=folder,
        variables=tuple(variables + ders + locals_),
        states=tuple(v.name for v in states),
        experiment=_experiment(model),
        description=model.get("description", folder.name),
    )
    _check_names(plant)
    return plant


def _check_names(plant: Plant) -> None:
    names = [v.name for v in plant.variables]
    bad = [n for n in names if not _IDENTIFIER.match(n)]
    dup = sorted({n for n in names if names.count(n) > 1})
    if bad or dup or not _IDENTIFIER.match(plant.name):
        raise FmuBuildError(f"{plant.folder}: invalid names {bad}, duplicates {dup}")


def value_references(plant: Plant) -> dict[str, int]:
    """Map variable name -> value reference."""
    return {v.name: vr for vr, v in enumerate(plant.variables)}


# ---------------------------------------------------------------- units


def parse_unit(unit: str) -> dict[str, int]:
    """Base-unit exponents of a unit like ``N.s2/m2`` (``1`` is dimensionless)."""
    exponents: dict[str, int] = {}
    numerator, _, denominator = unit.partition("/")
    for sign, part in ((1, numerator), (-1, denominator)):
        for factor in filter(None, part.split(".")):
            _add_factor(exponents, factor, sign, unit)
    return {k: e for k, e in exponents.items() if e != 0}


def _add_factor(exponents: dict[str, int], factor: str, sign: int, unit: str) -> None:
    if factor == "1":
        return
    match = re.fullmatch(r"([A-Za-z]+)(-?\d*)", factor)
    if not match or match.group(1) not in UNIT_ATOMS:
        raise FmuBuildError(f"unknown unit {unit!r} (factor {factor!r})")
    power = sign * int(match.group(2) or 1)
    for base, exp in UNIT_ATOMS[match.group(1)].items():
        exponents[base] = exponents.get(base, 0) + power * exp
