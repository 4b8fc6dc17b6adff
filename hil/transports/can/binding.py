"""The CAN part of a binding file: which DBC, and which DBC message/signal each signal rides in.

A CAN binding is an ordinary binding file (`hil.binding`) with `transport = "can"`, a `[can]`
table and a `message`/`signal` pair on every state and actuator signal (see
`fmus/rov/binding.toml`). This module reads only those extra keys, so it works before
`hil.binding` knows them; checking the names against the DBC is `hil.transports.can.codec`'s job,
which
has the DBC loaded.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

from hil.binding import signal_specs
from hil.binding_types import Signal
from hil.errors import ConfigError, Problem
from hil.toml_file import read_toml

DEFAULT_BITRATE = 1_000_000
MAPPED_GROUPS = ("state", "actuators")


@dataclass(frozen=True)
class MessageRef:
    """A DBC message with its counter (and optional time) signal and named payload signals."""

    message: str
    counter: str | None = None
    time: str | None = None
    signals: dict[str, str] = field(default_factory=dict)  # binding name -> DBC signal


@dataclass(frozen=True)
class CanBinding:
    path: Path
    dbc: Path
    bitrate: int
    sync: MessageRef
    command_counter: str | None
    command_enable: str | None
    telemetry: MessageRef | None
    state: dict[str, Signal]
    actuators: dict[str, Signal]

    def signals(self) -> list[Signal]:
        return [*self.state.values(), *self.actuators.values()]


def load_can_binding(path: str | Path, doc: dict | None = None) -> CanBinding:
    """Read the CAN keys of a binding file (or of its document, when the caller has read it
    already); every problem is reported at once (ConfigError)."""
    path = Path(path)
    name = str(path)
    if doc is None:
        _, doc = read_toml(path, "binding file")
    problems: list[Problem] = []
    if doc.get("transport") != "can":
        problems.append(Problem(name, "transport", doc.get("transport"), '"can"'))
    can = doc.get("can")
    if not isinstance(can, dict):
        problems.append(Problem(name, "can", can, "a [can] table with dbc, sync, ..."))
        can = {}
    dbc = _dbc_path(name, path, can.get("dbc"), problems)
    bitrate = can.get("bitrate", DEFAULT_BITRATE)
    if not isinstance(bitrate, int) or isinstance(bitrate, bool) or bitrate <= 0:
        problems.append(Problem(name, "can.bitrate", bitrate, "a positive integer (bit/s)"))
        bitrate = DEFAULT_BITRATE
    sync = _message_ref(name, "can.sync", can.get("sync"), problems, need_counter=True)
    telemetry = None
    if "telemetry" in can:
        telemetry = _message_ref(name, "can.telemetry", can["telemetry"], problems)
    counter = _optional_name(name, "can.command_counter", can.get("command_counter"), problems)
    enable = _optional_name(name, "can.command_enable", can.get("command_enable"), problems)
    signals = doc.get("signals", {})
    groups = {
        g: _parse_group(name, g, signals.get(g, {}) if isinstance(signals, dict) else {},
                        problems)
        for g in MAPPED_GROUPS
    }
    _check_unique(name, groups["actuators"], problems)
    if problems:
        raise ConfigError(problems)
    return CanBinding(path=path.resolve(), dbc=dbc, bitrate=int(bitrate),
                      sync=sync or MessageRef(""), command_counter=counter,
                      command_enable=enable, telemetry=telemetry, **groups)


def _dbc_path(file: str, path: Path, value: object, problems: list[Problem]) -> Path:
    if not isinstance(value, str) or not value:
        problems.append(Problem(file, "can.dbc", value, "a DBC file path (relative to this file)"))
        return Path()
    dbc = Path(value)
    dbc = dbc if dbc.is_absolute() else (path.parent / dbc).resolve()
    if not dbc.is_file():
        problems.append(Problem(file, "can.dbc", value, f"an existing DBC file ({dbc})"))
    return dbc


def _optional_name(file: str, key: str, value: object, problems: list[Problem]) -> str | None:
    if value is None:
        return None
    if not isinstance(value, str) or not value:
        problems.append(Problem(file, key, value, "a DBC signal name"))
        return None
    return value


def _message_ref(file: str, key: str, spec: object, problems: list[Problem],
                 need_counter: bool = False) -> MessageRef | None:
    if not isinstance(spec, dict) or not isinstance(spec.get("message"), str):
        problems.append(Problem(file, key, spec, '{ message = "<DBC message>", counter = ... }'))
        return None
    counter = _optional_name(file, f"{key}.counter", spec.get("counter"), problems)
    if need_counter and counter is None:
        problems.append(Problem(file, f"{key}.counter", None, "the counter signal's name"))
    time_sig = _optional_name(file, f"{key}.time", spec.get("time"), problems)
    payload = spec.get("signals", {})
    if not isinstance(payload, dict) or not all(isinstance(v, str) for v in payload.values()):
        problems.append(Problem(file, f"{key}.signals", payload,
                                "a table of name = \"<DBC signal>\""))
        payload = {}
    return MessageRef(spec["message"], counter, time_sig, dict(payload))


def _parse_group(file: str, group: str, table: object,
                 problems: list[Problem]) -> dict[str, Signal]:
    out = {}
    for sig_name, key, spec in signal_specs(file, group, table, problems,
                                            '{ var = ..., message = ..., signal = ... }'):
        found = [spec.get(k) for k in ("var", "message", "signal")]
        for k, v in zip(("var", "message", "signal"), found, strict=True):
            if not isinstance(v, str) or not v:
                problems.append(Problem(file, f"{key}.{k}", v, f"the {k} name (a string)"))
        if not all(isinstance(v, str) and v for v in found):
            continue
        limits = _limits(file, key, spec.get("limits"), problems)
        status = _optional_name(file, f"{key}.status", spec.get("status"), problems)
        var, message, signal = (str(v) for v in found)
        out[sig_name] = Signal(sig_name, group, var, unit=str(spec.get("unit", "")),
                               limits=limits, message=message, signal=signal, status=status)
    return out


def _limits(file: str, key: str, value: object, problems: list[Problem]) -> tuple[float, float]:
    if value is None:
        return (-math.inf, math.inf)
    if (not isinstance(value, list) or len(value) != 2
            or not all(isinstance(v, int | float) and not isinstance(v, bool) for v in value)
            or value[0] > value[1]):
        problems.append(Problem(file, f"{key}.limits", value, "[min, max] numbers, min <= max"))
        return (-math.inf, math.inf)
    return (float(value[0]), float(value[1]))


def _check_unique(file: str, actuators: dict[str, Signal], problems: list[Problem]) -> None:
    """Two actuators in the same DBC signal would overwrite each other."""
    seen: dict[tuple[str, str], str] = {}
    for sig in actuators.values():
        where = (sig.message, sig.signal)
        if where in seen:
            problems.append(Problem(file, f"signals.actuators.{sig.name}.message",
                                    f"{sig.message}.{sig.signal}",
                                    f"a DBC signal not already used by '{seen[where]}'"))
        seen[where] = sig.name
