"""The plant's end of the message map: a sample's messages out, commands and carrier in.

Why one object: the order of a sample's frames is part of the contract. The messages due at
this sample (each every Nth sample, `[mavlink] every`) go first, then the carrier, and the
message that marks the sample last, so a receiver that answers on the marker has the whole
state (in lockstep the loop waits for the answer once the marker is delivered). A command
message is applied together with the carrier values of the same sample that came before it;
a carrier part that comes after its sample's command is applied on its own (the loop treats
it as a later part of that answer).
"""

from __future__ import annotations

import math
from typing import Any

from hil.binding_types import Signal
from hil.plant_port import Command, Telemetry
from hil.transports.mavlink.messages import carrier
from hil.transports.mavlink.messages.command_maps import COMMAND_MESSAGES
from hil.transports.mavlink.messages.section import MessageMap
from hil.transports.mavlink.messages.sensors import SensorModel
from hil.transports.mavlink.messages.state_maps import STATE_MESSAGES, stamp_time
from hil.transports.mavlink.messages.vehicle import (
    QUANTITIES,
    SENSORS,
    complete,
    needs_derivation,
)

_SENSING = ("HIL_SENSOR", "HIL_STATE_QUATERNION")
_KEEP_MS = 256  # recent samples whose millisecond stamp maps back to their exact time


class PlantMessages:
    def __init__(self, mm: MessageMap, actuators: dict[str, Signal]) -> None:
        self.mm = mm
        self._marker = STATE_MESSAGES[mm.sample]
        self._others = [STATE_MESSAGES[m] for m in mm.state if m != mm.sample]
        self._every = [mm.every.get(m.name, 1) for m in self._others]
        # carried signals named like quantities still feed derivations (psi turns u into vn)
        self._qmap = {**{n: n for n in mm.state_carried if n in QUANTITIES}, **mm.quantity}
        self._identity = all(n == q for n, q in self._qmap.items())
        given = set(self._qmap.values())
        needed = set().union(*(STATE_MESSAGES[m].quantities() for m in mm.state))
        self._sensors = (SensorModel(mm.origin) if any(m in mm.state for m in _SENSING)
                         and not set(SENSORS) <= given else None)
        if self._sensors is not None:  # the accelerometer needs the NED velocity
            needed |= {"vn", "ve", "vd", "alt"}
        self._complete = needs_derivation(given, needed)
        self._cmd = COMMAND_MESSAGES[mm.command]
        self._by_field = [(actuators[n], f, f in self._cmd.normalised or self._cmd.name ==
                           "HIL_ACTUATOR_CONTROLS") for n, f in mm.command_field.items()]
        self._channels = [(s, int(f)) for s, f, _ in self._by_field] \
            if self._cmd.name == "HIL_ACTUATOR_CONTROLS" else None
        self._carried = [actuators[n] for n in mm.actuators_carried]
        self._carried_names = tuple(mm.actuators_carried)
        self._k = 0
        self._ms: dict[int, float] = {}
        self._parts: tuple[float, dict[Signal, float]] | None = None
        self._last_command_t = -1.0
        self.last: dict[str, float] = {}  # the last sample's quantities (ground stations')

    # -- out --------------------------------------------------------------------------

    def sample(self, t: float, state: dict[str, float]) -> list[Any]:
        """The messages of the sample at `t`, in send order (the marker last)."""
        mm = self.mm
        vals = state if self._identity else {q: state[n] for n, q in self._qmap.items()
                                             if n in state}
        if self._complete:
            vals = complete(dict(vals), mm.origin)
        if self._sensors is not None:
            vals = self._sensors.fill(t, vals)
        self.last = vals
        ms = int(round(t * 1e3))
        self._ms[ms] = t
        if len(self._ms) > _KEEP_MS:
            del self._ms[next(iter(self._ms))]
        out = [m.encode(t, vals, mm.origin) for m, n in zip(self._others, self._every,
                                                          strict=True) if self._k % n == 0]
        self._k += 1
        if mm.state_carried:
            out += carrier.encode(mm.carrier, "state", t, mm.state_carried,
                                  [state.get(n, math.nan) for n in mm.state_carried])
        out.append(self._marker.encode(t, vals, mm.origin))
        return out

    # -- roles of a message, for the frame descriptions ---------------------------------

    def exact(self, msg) -> float:
        """The sample time a message names, exact where its stamp is in milliseconds."""
        usec = getattr(msg, "time_usec", None)
        if usec is not None:
            return usec * 1e-6
        ms = msg.time_boot_ms
        return self._ms.get(ms, ms * 1e-3)

    def marks_sample(self, kind: str) -> bool:
        return kind == self._marker.name

    def is_command(self, kind: str) -> bool:
        return kind == self._cmd.name

    # -- in ---------------------------------------------------------------------------

    def handle(self, msg) -> Command | Telemetry | None:
        kind = msg.get_type()
        if kind == self._cmd.name:
            return self._command(msg)
        if kind == "DEBUG_FLOAT_ARRAY" and self.mm.carrier == kind:
            return self._carrier(msg)
        if kind == "NAMED_VALUE_FLOAT":
            name = msg.name.decode() if isinstance(msg.name, bytes) else msg.name
            name = name.rstrip("\x00")
            if self.mm.carrier == kind and name in self._carried_names:
                return self._carrier(msg)  # a carried actuator, not telemetry
            return Telemetry(msg.time_boot_ms * 1e-3, name, msg.value)
        return None

    def _command(self, msg) -> Command | None:
        if self._channels is not None:  # HIL_ACTUATOR_CONTROLS: today's path, kept short
            t = msg.time_usec * 1e-6
            values = {s: s.to_physical(msg.controls[ch]) for s, ch in self._channels}
        else:
            got = self._cmd.decode(msg)
            if got is None:
                return None  # a frame this map does not apply (another coordinate frame)
            t = self.exact(msg)
            values = {s: s.to_physical(got[f]) if norm else s.clip(got[f])
                      for s, f, norm in self._by_field if f in got}
        if self._parts is not None:
            part_t, part = self._parts
            if abs(part_t - t) < 5e-7:
                values.update(part)
                self._parts = None
        self._last_command_t = t
        return Command(t, values) if values else None

    def _carrier(self, msg) -> Command | None:
        got = carrier.decode(msg, "actuators", self._carried_names)
        if not got:
            return None
        by_name = {s.name: s for s in self._carried}
        values = {by_name[n]: by_name[n].clip(v) for n, v in got.items() if math.isfinite(v)}
        t = stamp_time(msg) or 0.0
        t = self.exact(msg) if msg.get_type() == "NAMED_VALUE_FLOAT" else t
        if abs(t - self._last_command_t) < 5e-7:
            return Command(t, values) if values else None  # after its command: a later part
        if self._parts is not None and abs(self._parts[0] - t) < 5e-7:
            self._parts[1].update(values)
        else:
            self._parts = (t, values)
        return None
