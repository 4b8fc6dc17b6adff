"""Binding files: the map between an FMU's variables and the signal names the link speaks.

Built-in plants and third-party FMUs go through the same file, so whatever works for the
hovercraft works for an FMU nobody here wrote.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from hil import transports
from hil.binding_types import Binding, Signal, SolverSettings
from hil.errors import ConfigError, Problem
from hil.toml_file import path_problem, read_toml

__all__ = ["Binding", "Signal", "SolverSettings", "load_binding"]

GROUPS = ("state", "actuators", "parameters")
INTERFACES = ("auto", "cs", "me")
METHODS = ("cvode", "euler", "rk4")
HOLDS = ("zoh",)
MIN_SCALE, MAX_SCALE = 1e-12, 1e12  # |scale| of an actuator signal
_TOP_KEYS = {"fmu", "fmi_version", "vehicle", "signals", "solver", "transport"}
_SOLVER_KEYS = {"interface", "method", "step", "rtol", "hold"}
_KEYS = {
    "state": {"var", "unit", "description", "message", "signal"},
    "actuators": {"var", "unit", "channel", "scale", "limits", "description", "message",
                  "signal", "status", "applied"},
    "parameters": {"var", "unit", "description"},
}


def load_binding(path: str | Path) -> Binding:
    """Read and check a binding file; every problem is reported at once."""
    path = Path(path)
    name = str(path)
    _, doc = read_toml(path, "binding file")
    problems: list[Problem] = []
    fmu = doc.get("fmu")
    if not isinstance(fmu, str) or path_problem(fmu) is not None:
        why = path_problem(fmu) if isinstance(fmu, str) else None
        problems.append(Problem(name, "fmu", fmu[:200] if isinstance(fmu, str) else fmu,
                                "a built-in plant name or a path to a .fmu"
                                + (f": {why}" if why else "")))
        fmu = ""
    fmi_version = doc.get("fmi_version", 2)
    if fmi_version not in (2, 3):
        problems.append(Problem(name, "fmi_version", fmi_version, "2 or 3"))
    vehicle = doc.get("vehicle", "generic")
    if not isinstance(vehicle, str) or not vehicle or len(vehicle) > 64:
        problems.append(Problem(name, "vehicle", vehicle, "a short name such as 'rov'"))
        vehicle = "generic"
    signals = doc.get("signals", {})
    if not isinstance(signals, dict):
        problems.append(Problem(name, "signals", signals, "a table of signal groups"))
        signals = {}
    for group in signals:
        if group not in GROUPS:
            problems.append(Problem(name, f"signals.{group}", None, f"one of {GROUPS}"))
    transport = doc.get("transport", "mavlink")
    if not isinstance(transport, str) or transport not in transports.names():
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


def signal_specs(file: str, group: str, table: object, problems: list[Problem],
                 shape: str = '{ var = "<FMU variable>", ... }'
                 ) -> Iterator[tuple[str, str, dict[str, Any]]]:
    """(name, key, spec) of each signal of a `[signals.<group>]` table that is a table;
    what is not is a problem. The CAN section reads the same tables for its own keys."""
    if not isinstance(table, dict):
        problems.append(Problem(file, f"signals.{group}", table, "a table of signals"))
        return
    for sig_name, spec in table.items():
        key = f"signals.{group}.{sig_name}"
        if not isinstance(spec, dict):
            problems.append(Problem(file, key, spec, shape))
            continue
        yield sig_name, key, spec


def _parse_group(file: str, group: str, table: object, problems: list[Problem]) -> dict:
    out = {}
    for sig_name, key, spec in signal_specs(file, group, table, problems):
        for extra in set(spec) - _KEYS[group]:
            problems.append(Problem(file, f"{key}.{extra}", spec[extra],
                                    f"one of the keys {sorted(_KEYS[group])}"))
        sig = _parse_signal(file, group, sig_name, spec, problems)
        if sig is not None:
            out[sig_name] = sig
    return out


def _finite(value: object) -> bool:
    return (isinstance(value, int | float) and not isinstance(value, bool)
            and math.isfinite(value))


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
    if not _finite(scale) or scale == 0 or not MIN_SCALE <= abs(scale) <= MAX_SCALE:
        problems.append(Problem(file, f"{key}.scale", scale,
                                f"a non-zero number (finite, |scale| in "
                                f"[{MIN_SCALE:g}, {MAX_SCALE:g}])"))
        scale = 1.0
    limits = spec.get("limits", [-math.inf, math.inf])  # none given: no limit
    if "limits" in spec and (not isinstance(limits, list) or len(limits) != 2
                             or not all(_finite(v) for v in limits)):
        problems.append(Problem(file, f"{key}.limits", limits, "[min, max] finite numbers"))
        limits = [-math.inf, math.inf]
    elif limits[0] > limits[1]:
        problems.append(Problem(file, f"{key}.limits", limits, "min <= max"))
    channel = spec.get("channel", -1)  # which channels are valid is the transport's to say
    if not isinstance(channel, int) or isinstance(channel, bool):
        channel = -1
    return Signal(name, group, var, unit, channel, float(scale),
                  (float(limits[0]), float(limits[1])))
