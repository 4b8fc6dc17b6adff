"""The binding's `[mavlink]` section: which messages carry the state and the commands, at
which rates, from which geodetic origin, and where every bound signal travels.

    [mavlink]
    state = ["LOCAL_POSITION_NED", "ATTITUDE", "HIL_GPS"]  # default ["ODOMETRY"]
    sample = "LOCAL_POSITION_NED"    # the message that marks a sample (default: state[0])
    command = "SET_ATTITUDE_TARGET"  # default "HIL_ACTUATOR_CONTROLS"
    carrier = "DEBUG_FLOAT_ARRAY"    # or "NAMED_VALUE_FLOAT"
    every = { HIL_GPS = 5 }          # send every 5th sample (default 1, the control rate)
    origin = { lat = 47.397742, lon = 8.545594, alt = 488.0 }
    [mavlink.fields.HIL_SENSOR]      # message field = binding signal
    temperature = "T_air"

A signal named like a quantity of `vehicle.QUANTITIES` (or an actuator like a command field)
is carried by the first state message that has it, or derived from them; `fields` places
any other; what no standard message carries goes in the carrier. Every problem is reported,
with the file, the key, the value and what was expected.
"""

from __future__ import annotations

import difflib
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from hil.errors import Problem
from hil.transports.mavlink.messages import carrier as carrier_mod
from hil.transports.mavlink.messages.command_maps import COMMAND_MESSAGES
from hil.transports.mavlink.messages.geodetic import Origin
from hil.transports.mavlink.messages.state_maps import STATE_MESSAGES
from hil.transports.mavlink.messages.vehicle import QUANTITIES, RULES, derivable

CHANNELS = 16  # HIL_ACTUATOR_CONTROLS.controls
MAX_EVERY = 1000
KEYS = ("state", "sample", "command", "carrier", "every", "origin", "fields")
DEFAULT_STATE, DEFAULT_COMMAND = "ODOMETRY", "HIL_ACTUATOR_CONTROLS"


@dataclass(frozen=True)
class MessageMap:
    """Where every bound signal travels; both ends build their codecs from it."""

    state: tuple[str, ...] = (DEFAULT_STATE,)
    sample: str = DEFAULT_STATE
    command: str = DEFAULT_COMMAND
    carrier: str = "DEBUG_FLOAT_ARRAY"
    every: dict[str, int] = field(default_factory=dict)
    origin: Origin = field(default_factory=Origin)
    quantity: dict[str, str] = field(default_factory=dict)  # state signal -> quantity
    state_carried: tuple[str, ...] = ()  # state signals in the carrier, binding order
    command_field: dict[str, str] = field(default_factory=dict)  # actuator -> field
    actuators_carried: tuple[str, ...] = ()
    carried_by: dict[str, str] = field(default_factory=dict)  # "group.signal" -> where

    def source(self, quantity: str) -> str | None:
        """The state message the controller reads `quantity` from (None: derived)."""
        for name in self.state:
            if quantity in STATE_MESSAGES[name].quantities():
                return name
        return None

    def summary(self) -> dict[str, Any]:
        """What the run's result and log say of the link's messages."""
        return {"state": list(self.state), "sample": self.sample, "command": self.command,
                "carrier": self.carrier, "every": {m: self.every.get(m, 1) for m in self.state},
                "carried_by": dict(self.carried_by)}


def _closest(value: object, options: list[str]) -> str:
    hint = difflib.get_close_matches(str(value), options, n=1)
    return f" (closest: {hint[0]})" if hint else ""


class _Reader:
    """Reads one `[mavlink]` table, appending problems."""

    def __init__(self, file: str, table: dict, problems: list[Problem]) -> None:
        self.file, self.t, self.problems = file, table, problems

    def bad(self, key: str, value: object, expected: str) -> None:
        self.problems.append(Problem(self.file, f"mavlink.{key}", value, expected))

    def state(self) -> tuple[str, ...]:
        raw = self.t.get("state", [DEFAULT_STATE])
        names = list(STATE_MESSAGES)
        if not isinstance(raw, list) or not raw:
            self.bad("state", raw, f"a non-empty list of state messages from {names}")
            return (DEFAULT_STATE,)
        out: list[str] = []
        for i, name in enumerate(raw):
            if not isinstance(name, str) or name not in STATE_MESSAGES:
                self.bad(f"state[{i}]", name, f"one of {names}{_closest(name, names)}")
            elif name in out:
                self.bad(f"state[{i}]", name, "a message not already listed")
            else:
                out.append(name)
        return tuple(out) or (DEFAULT_STATE,)

    def choice(self, key: str, default: str, options: list[str], what: str) -> str:
        value = self.t.get(key, default)
        if value not in options:
            self.bad(key, value, f"{what}: one of {options}{_closest(value, options)}")
            return default
        return str(value)

    def every(self, state: tuple[str, ...], sample: str) -> dict[str, int]:
        raw = self.t.get("every", {})
        if not isinstance(raw, dict):
            self.bad("every", raw, "a table of state message = integer (send every Nth sample)")
            return {}
        out = {}
        for name, n in raw.items():
            if name not in state:
                self.bad(f"every.{name}", n, f"a message listed in mavlink.state {list(state)}")
            elif not isinstance(n, int) or isinstance(n, bool) or not 1 <= n <= MAX_EVERY:
                self.bad(f"every.{name}", n, f"an integer 1..{MAX_EVERY}: the message goes "
                         "out every Nth sample (the control rate divided by N)")
            elif name == sample and n != 1:
                self.bad(f"every.{name}", n, "1: the message that marks the sample goes out "
                         "with every sample (mavlink.sample)")
            else:
                out[name] = n
        return out

    def origin(self, needed: list[str]) -> Origin:
        raw = self.t.get("origin")
        if raw is None:
            if needed:
                self.bad("origin", None, f"a table {{ lat, lon, alt }} (deg, deg, m AMSL): "
                         f"{', '.join(needed)} carry geodetic positions")
            return Origin()
        if not isinstance(raw, dict):
            self.bad("origin", raw, "a table { lat, lon, alt } (deg, deg, m AMSL)")
            return Origin()
        bounds = {"lat": 90.0, "lon": 180.0, "alt": 1e5}
        vals: dict[str, Any] = {}
        for key in sorted(set(raw) - {*bounds, "mag"}):
            self.bad(f"origin.{key}", raw[key], "one of the keys ['alt', 'lat', 'lon', 'mag']")
        for key, lim in bounds.items():
            v: Any = raw.get(key, 0.0 if key == "alt" else None)
            if not _finite(v) or abs(v) > lim:
                self.bad(f"origin.{key}", v, f"a number in [-{lim:g}, {lim:g}]")
            else:
                vals[key] = float(v)
        mag = raw.get("mag")
        if mag is not None:
            if not isinstance(mag, list) or len(mag) != 3 or not all(map(_finite, mag)):
                self.bad("origin.mag", mag, "[north, east, down] in gauss")
            else:
                vals["mag"] = tuple(float(m) for m in mag)
        return Origin(**vals)


def _finite(value: object) -> bool:
    return (isinstance(value, int | float) and not isinstance(value, bool)
            and math.isfinite(value))


def load_section(path: Path, doc: dict, state_names: list[str], actuators: dict,
                 problems: list[Problem]) -> MessageMap:
    """The `[mavlink]` table of a binding checked against its signals (`actuators`: Signal
    by name, with the raw tables in `doc`)."""
    file = str(path)
    table = doc.get("mavlink", {})
    if not isinstance(table, dict):
        problems.append(Problem(file, "mavlink", table, "a table (state, sample, command, "
                                "carrier, every, origin, fields)"))
        table = {}
    r = _Reader(file, table, problems)
    for key in sorted(set(table) - set(KEYS)):
        r.bad(key, table[key], f"one of the keys {list(KEYS)}{_closest(key, list(KEYS))}")
    state = r.state()
    sample = r.choice("sample", state[0], list(state), "a message listed in mavlink.state")
    command = r.choice("command", DEFAULT_COMMAND, list(COMMAND_MESSAGES), "a command message")
    carrier = r.choice("carrier", "DEBUG_FLOAT_ARRAY", list(carrier_mod.CARRIERS), "a carrier")
    every = r.every(state, sample)
    origin = r.origin([m for m in state if STATE_MESSAGES[m].geo])
    mapped = _fields(r, state, command, state_names, list(actuators))
    mm = MessageMap(state=state, sample=sample, command=command, carrier=carrier, every=every,
                    origin=origin)
    return _place(r, mm, state_names, actuators, doc, mapped)


def _fields(r: _Reader, state: tuple[str, ...], command: str, state_names: list[str],
            actuator_names: list[str]) -> dict[str, tuple[str, str]]:
    """`[mavlink.fields.<MESSAGE>] field = "signal"` -> signal -> (message, field)."""
    raw = r.t.get("fields", {})
    if not isinstance(raw, dict):
        r.bad("fields", raw, "a table of [mavlink.fields.<MESSAGE>] tables")
        return {}
    known = [*STATE_MESSAGES, *COMMAND_MESSAGES]
    out: dict[str, tuple[str, str]] = {}
    for msg, table in raw.items():
        key = f"fields.{msg}"
        if msg not in known:
            r.bad(key, None, f"a MAVLink message this binding can map: one of {known}"
                  f"{_closest(msg, known)}")
            continue
        if msg not in (*state, command):
            r.bad(key, None, f"a message of this binding (mavlink.state {list(state)} or "
                  f"mavlink.command '{command}')")
            continue
        if not isinstance(table, dict):
            r.bad(key, table, "a table: field = \"signal\"")
            continue
        is_state = msg in STATE_MESSAGES
        spec = STATE_MESSAGES[msg].fields if is_state else COMMAND_MESSAGES[msg].fields
        signals = state_names if is_state else actuator_names
        group = "state" if is_state else "actuators"
        for fld, sig in table.items():
            if fld not in spec:
                what = ("HIL_ACTUATOR_CONTROLS is mapped by each actuator's channel"
                        if msg == "HIL_ACTUATOR_CONTROLS" else f"a field of {msg}: "
                        f"{list(spec)}{_closest(fld, list(spec))}")
                r.bad(f"{key}.{fld}", sig, what)
            elif sig not in signals:
                r.bad(f"{key}.{fld}", sig, f"a signal of [signals.{group}]: {signals}"
                      f"{_closest(sig, signals)}")
            elif sig in out:
                first = ".".join(out[sig])
                r.bad(f"{key}.{fld}", sig, f"one message per signal: '{sig}' is already "
                      f"mapped to {first}")
            else:
                out[sig] = (msg, fld)
    return out


def _place(r: _Reader, mm: MessageMap, state_names: list[str], actuators: dict, doc: dict,
           mapped: dict[str, tuple[str, str]]) -> MessageMap:
    """Where each signal travels: a standard field, derived from them, or the carrier."""
    carried = set().union(*(STATE_MESSAGES[m].quantities() for m in mm.state))
    reachable = derivable(carried)
    quantity: dict[str, str] = {}
    where: dict[str, str] = {}
    by_quantity: dict[str, str] = {}
    state_carried: list[str] = []
    for name in state_names:
        if name in mapped:
            msg, fld = mapped[name]
            q = STATE_MESSAGES[msg].fields[fld]
        elif name in QUANTITIES and name in reachable:
            q = name
        else:
            state_carried.append(name)
            continue
        if q in by_quantity:
            r.bad(f"fields (signal {name})", name, f"one signal per quantity: '{q}' is "
                  f"already carried by signal '{by_quantity[q]}'")
            continue
        by_quantity[q] = quantity[name] = q
        where[f"state.{name}"] = _where(mm, q, mapped.get(name))
    command_field, act_carried = _place_actuators(r, mm, actuators, doc, mapped, where)
    _carrier_names(r, mm.carrier, state_carried, act_carried, where)
    return MessageMap(state=mm.state, sample=mm.sample, command=mm.command, carrier=mm.carrier,
                      every=mm.every, origin=mm.origin, quantity=quantity,
                      state_carried=tuple(state_carried), command_field=command_field,
                      actuators_carried=tuple(act_carried), carried_by=where)


def _place_actuators(r: _Reader, mm: MessageMap, actuators: dict, doc: dict,
                     mapped: dict[str, tuple[str, str]], where: dict[str, str]
                     ) -> tuple[dict[str, str], list[str]]:
    """Each actuator's command field (HIL_ACTUATOR_CONTROLS: its channel), or the carrier."""
    cmd = COMMAND_MESSAGES[mm.command]
    command_field: dict[str, str] = {}
    act_carried: list[str] = []
    used: dict[str, str] = {}
    signals = doc.get("signals")
    raw_acts = signals.get("actuators") if isinstance(signals, dict) else None
    for name, sig in actuators.items():
        raw = raw_acts.get(name) if isinstance(raw_acts, dict) else None
        raw = raw if isinstance(raw, dict) else {}
        has_channel = "channel" in raw
        key = f"signals.actuators.{name}.channel"
        if mm.command == "HIL_ACTUATOR_CONTROLS":
            if not has_channel:
                act_carried.append(name)
                continue
            if not 0 <= sig.channel < CHANNELS:
                r.problems.append(Problem(r.file, key, raw.get("channel"), "an integer 0..15 "
                                          "(index into HIL_ACTUATOR_CONTROLS.controls)"))
                continue
            fld = str(sig.channel)
            if fld in used:
                r.problems.append(Problem(r.file, key, sig.channel,
                                          f"a channel not already used by '{used[fld]}'"))
                continue
            where[f"actuators.{name}"] = f"HIL_ACTUATOR_CONTROLS.controls[{fld}]"
        else:
            if has_channel:
                r.problems.append(Problem(r.file, key, raw.get("channel"), "no channel: "
                                          f"channels index HIL_ACTUATOR_CONTROLS, the command "
                                          f"is {mm.command}"))
            fld = mapped[name][1] if name in mapped else name
            if fld not in cmd.fields:
                act_carried.append(name)
                continue
            if fld in used:
                r.bad(f"fields.{mm.command}.{fld}", name, f"one actuator per field: "
                      f"'{fld}' already carries '{used[fld]}'")
                continue
            where[f"actuators.{name}"] = f"{mm.command}.{fld}"
        used[fld] = command_field[name] = fld
    return command_field, act_carried


_EULER = ("roll", "pitch", "yaw")
_QUATERNION = {"ODOMETRY": "q", "HIL_STATE_QUATERNION": "attitude_quaternion"}


def _where(mm: MessageMap, q: str, mapped: tuple[str, str] | None) -> str:
    if mapped is not None:
        msg, fld = mapped
        return f"{msg}.{_QUATERNION[msg]} ({fld})" if fld in _EULER and msg in _QUATERNION \
            else f"{msg}.{fld}"
    src = mm.source(q)
    if src is not None:
        fld = next(f for f, qq in STATE_MESSAGES[src].fields.items() if qq == q)
        return f"{src}.{_QUATERNION[src]} ({fld})" if fld in _EULER and src in _QUATERNION \
            else f"{src}.{fld}"
    for gives, needs, _ in RULES:
        if q in gives:
            froms = sorted({mm.source(n) for n in needs} - {None}, key=mm.state.index)
            if froms:
                return f"derived from {' + '.join(str(f) for f in froms)}"
    return "derived"


def _carrier_names(r: _Reader, carrier: str, state: list[str], acts: list[str],
                   where: dict[str, str]) -> None:
    for group, names in (("state", state), ("actuators", acts)):
        for i, name in enumerate(names):
            if carrier == "NAMED_VALUE_FLOAT":
                if len(name.encode()) > carrier_mod.NAME_LEN:
                    r.problems.append(Problem(r.file, f"signals.{group}.{name}", name,
                                              "a name of at most 10 bytes (the carrier "
                                              "NAMED_VALUE_FLOAT names each value)"))
                where[f"{group}.{name}"] = f"NAMED_VALUE_FLOAT '{name}'"
            else:
                aid = carrier_mod.BASE[group] + i // carrier_mod.PER_ARRAY
                where[f"{group}.{name}"] = (f"DEBUG_FLOAT_ARRAY '{group}' array_id {aid} "
                                            f"data[{i % carrier_mod.PER_ARRAY}]")
