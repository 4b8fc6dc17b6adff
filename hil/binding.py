"""Binding files: the map between an FMU's variables and the signal names the link speaks.

Built-in plants and third-party FMUs go through the same file, so whatever works for the
hovercraft works for an FMU nobody here wrote.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from hil import transports
from hil.errors import ConfigError, Problem
from hil.toml_file import read_toml

GROUPS = ("state", "actuators", "parameters")
INTERFACES = ("auto", "cs", "me")
METHODS = ("cvode", "euler", "rk4")
HOLDS = ("zoh",)
_TOP_KEYS = {"fmu", "fmi_version", "vehicle", "signals", "solver", "transport"}
_SOLVER_KEYS = {"interface", "method", "step", "rtol", "hold"}
_KEYS = {
    "state": {"var", "unit", "description", "message", "signal"},
    "actuators": {"var", "unit", "channel", "scale", "limits", "description", "message",
                  "signal", "status", "applied"},
    "parameters": {"var", "unit", "description"},
}


@dataclass(frozen=True)
class Signal:
    """One bound signal, whatever the transport: `scale` and `limits` matter for actuators;
    `channel` is MAVLink's index into HIL_ACTUATOR_CONTROLS; `message`, `signal` and
    `status` are where a DBC carries it (CAN)."""

    name: str
    group: str
    var: str
    unit: str = ""
    channel: int = -1
    scale: float = 1.0
    limits: tuple[float, float] = (-math.inf, math.inf)
    message: str = ""
    signal: str = ""
    status: str | None = None  # CAN actuators: the status message of the thruster node

    def clip(self, value: float) -> float:
        """Clip a physical value to the binding's limits."""
        lo, hi = self.limits
        return min(max(value, lo), hi)

    def to_physical(self, control: float) -> float:
        """Normalised command (-1..1) -> plant input, clipped to the binding's limits."""
        lo, hi = self.limits
        return min(max(control * self.scale, lo), hi)

    def to_normalised(self, value: float) -> float:
        """Plant input -> normalised command, clipped to -1..1 as the MAVLink spec asks."""
        return min(max(value / self.scale, -1.0), 1.0)


@dataclass(frozen=True)
class SolverSettings:
    """How a model-exchange FMU is integrated between communication points.

    `interface` picks co-simulation or model exchange when an FMU has both (auto: CS first,
    the exporter's own solver); `step` is the fixed step of euler/rk4 and the maximum step of
    CVode (default: the communication step); inputs are held constant between communication
    points (`hold = "zoh"`, the only hold the loop can honour without future commands).
    """

    interface: str = "auto"
    method: str = "cvode"
    step: float | None = None
    rtol: float = 1e-6
    hold: str = "zoh"


@dataclass(frozen=True)
class Binding:
    path: Path
    fmu: str
    fmi_version: int
    vehicle: str
    state: dict[str, Signal] = field(default_factory=dict)
    actuators: dict[str, Signal] = field(default_factory=dict)
    parameters: dict[str, Signal] = field(default_factory=dict)
    solver: SolverSettings = field(default_factory=SolverSettings)
    transport: str = "mavlink"
    transport_binding: Any = None  # the transport's own section (CAN: the DBC mapping)

    def all_signals(self) -> list[Signal]:
        return [*self.state.values(), *self.actuators.values(), *self.parameters.values()]

    def fmu_path(self) -> Path | None:
        """Path of a third-party FMU, or None when `fmu` names a built-in plant."""
        if self.fmu.endswith(".fmu"):
            p = Path(self.fmu)
            return p if p.is_absolute() else (self.path.parent / p).resolve()
        return None


def load_binding(path: str | Path) -> Binding:
    """Read and check a binding file; every problem is reported at once."""
    path = Path(path)
    name = str(path)
    _, doc = read_toml(path, "binding file")
    problems: list[Problem] = []
    fmu = doc.get("fmu")
    if not isinstance(fmu, str) or not fmu:
        problems.append(Problem(name, "fmu", fmu, "a built-in plant name or a path to a .fmu"))
        fmu = ""
    fmi_version = doc.get("fmi_version", 2)
    if fmi_version not in (2, 3):
        problems.append(Problem(name, "fmi_version", fmi_version, "2 or 3"))
    vehicle = doc.get("vehicle", "generic")
    signals = doc.get("signals", {})
    if not isinstance(signals, dict):
        problems.append(Problem(name, "signals", signals, "a table of signal groups"))
        signals = {}
    for group in signals:
        if group not in GROUPS:
            problems.append(Problem(name, f"signals.{group}", None, f"one of {GROUPS}"))
    transport = doc.get("transport", "mavlink")
    if transport not in transports.names():
        problems.append(Problem(name, "transport", transport,
                                f"one of {list(transports.names())}"))
        transport = "mavlink"
    plugin = transports.get(transport)
    top_keys = _TOP_KEYS | plugin.binding_keys
    for extra in sorted(set(doc) - top_keys):
        problems.append(Problem(name, extra, doc[extra], f"one of the keys {sorted(top_keys)}"))
    groups = {g: _parse_group(name, g, signals.get(g, {}), problems) for g in GROUPS}
    section = plugin.load_binding_section(path, doc, groups["actuators"], problems)
    solver = _parse_solver(name, doc.get("solver", {}), problems)
    if problems:
        raise ConfigError(problems)
    return Binding(path=path.resolve(), fmu=fmu, fmi_version=int(fmi_version),
                   vehicle=str(vehicle), solver=solver, transport=transport,
                   transport_binding=section, **groups)


def _parse_solver(file: str, table: object, problems: list[Problem]) -> SolverSettings:
    """The `[solver]` table; only model-exchange FMUs use method, step and rtol."""
    if not isinstance(table, dict):
        problems.append(Problem(file, "solver", table, "a table (interface, method, step, "
                                "rtol, hold)"))
        return SolverSettings()
    for extra in sorted(set(table) - _SOLVER_KEYS):
        problems.append(Problem(file, f"solver.{extra}", table[extra],
                                f"one of the keys {sorted(_SOLVER_KEYS)}"))
    out = SolverSettings()
    choices = {"interface": INTERFACES, "method": METHODS, "hold": HOLDS}
    names: dict[str, str] = {}
    for key, options in choices.items():
        value = table.get(key, getattr(out, key))
        if value not in options:
            problems.append(Problem(file, f"solver.{key}", value, f"one of {list(options)}"))
            value = getattr(out, key)
        names[key] = str(value)
    numbers: dict[str, float] = {}
    for key in ("step", "rtol"):
        if key not in table:
            continue
        value = table[key]
        if (not isinstance(value, int | float) or isinstance(value, bool)
                or not math.isfinite(value) or value <= 0):
            problems.append(Problem(file, f"solver.{key}", value, "a positive number"))
            continue
        numbers[key] = float(value)
    return SolverSettings(interface=names["interface"], method=names["method"],
                          hold=names["hold"], step=numbers.get("step"),
                          rtol=numbers.get("rtol", out.rtol))


def _parse_group(file: str, group: str, table: object, problems: list[Problem]) -> dict:
    if not isinstance(table, dict):
        problems.append(Problem(file, f"signals.{group}", table, "a table of signals"))
        return {}
    out = {}
    for sig_name, spec in table.items():
        key = f"signals.{group}.{sig_name}"
        if not isinstance(spec, dict):
            problems.append(Problem(file, key, spec, '{ var = "<FMU variable>", ... }'))
            continue
        for extra in set(spec) - _KEYS[group]:
            problems.append(Problem(file, f"{key}.{extra}", spec[extra],
                                    f"one of the keys {sorted(_KEYS[group])}"))
        sig = _parse_signal(file, group, sig_name, spec, problems)
        if sig is not None:
            out[sig_name] = sig
    return out


def _parse_signal(file: str, group: str, name: str, spec: dict,
                  problems: list[Problem]) -> Signal | None:
    key = f"signals.{group}.{name}"
    var = spec.get("var")
    if not isinstance(var, str) or not var:
        problems.append(Problem(file, f"{key}.var", var, "the name of an FMU variable"))
        return None
    unit = spec.get("unit", "")
    if not isinstance(unit, str):
        problems.append(Problem(file, f"{key}.unit", unit, "a unit string such as 'm/s'"))
        unit = ""
    if group != "actuators":
        return Signal(name, group, var, unit)
    scale = spec.get("scale", 1.0)
    if not isinstance(scale, int | float) or isinstance(scale, bool) or scale == 0:
        problems.append(Problem(file, f"{key}.scale", scale, "a non-zero number"))
        scale = 1.0
    limits = spec.get("limits", [-math.inf, math.inf])
    if (not isinstance(limits, list) or len(limits) != 2
            or not all(isinstance(v, int | float) for v in limits)):
        problems.append(Problem(file, f"{key}.limits", limits, "[min, max] numbers"))
        limits = [-math.inf, math.inf]
    elif limits[0] > limits[1]:
        problems.append(Problem(file, f"{key}.limits", limits, "min <= max"))
    channel = spec.get("channel", -1)  # which channels are valid is the transport's to say
    if not isinstance(channel, int) or isinstance(channel, bool):
        channel = -1
    return Signal(name, group, var, unit, channel, float(scale),
                  (float(limits[0]), float(limits[1])))
