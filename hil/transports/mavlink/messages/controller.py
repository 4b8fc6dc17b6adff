"""The controller's end of the message map: a sample's messages in, the answer out.

Why it holds state: a sample arrives as several messages (each at its own rate), and a
receiver keeps the last value of each quantity, as a flight stack does, until the message
that marks the sample completes it; then the controller gets every bound state signal by
its binding name. The answer is the carrier first and the command message last (the
command completes the answer and names the sample).
"""

from __future__ import annotations

import math
from typing import Any

from hil.binding_types import Signal
from hil.transports.mavlink import codec as mc
from hil.transports.mavlink.messages import carrier
from hil.transports.mavlink.messages.command_maps import COMMAND_MESSAGES
from hil.transports.mavlink.messages.section import MessageMap
from hil.transports.mavlink.messages.state_maps import STATE_MESSAGES
from hil.transports.mavlink.messages.vehicle import QUANTITIES, complete


class ControllerMessages:
    def __init__(self, mm: MessageMap, actuators: dict[str, Signal]) -> None:
        self.mm = mm
        self.marker = mm.sample
        # each quantity is read from the first state message that carries it
        self._takes = {m: {q for q in STATE_MESSAGES[m].quantities() if mm.source(q) == m}
                       for m in mm.state}
        self._fast = (mm.state == ("ODOMETRY",) and not mm.state_carried
                      and all(n == q for n, q in mm.quantity.items()))
        carried = set().union(*self._takes.values())
        self._complete = not set(mm.quantity.values()) <= carried
        self._names = list(mm.quantity.items())
        self._fast_names = tuple(mm.quantity)
        self._vals: dict[str, float] = {}
        self._carried: dict[str, float] = {}
        self._cmd = COMMAND_MESSAGES[mm.command]
        self._fields = [(n, f, actuators[n], f in self._cmd.normalised
                         or self._cmd.name == "HIL_ACTUATOR_CONTROLS")
                        for n, f in mm.command_field.items()]
        self._channels = ({n: (sig, int(f)) for n, f, sig, _ in self._fields}
                          if self._cmd.name == "HIL_ACTUATOR_CONTROLS"
                          and not mm.actuators_carried else None)
        self.kinds = frozenset({*mm.state, mm.carrier})  # what on_message wants

    def on_message(self, msg) -> tuple[float, dict[str, float]] | None:
        """A state or carrier message; (sample time, signals by binding name) on the marker."""
        if self._fast:  # today's contract: one ODOMETRY is the whole sample
            t, got = mc.state_from_odometry(msg)
            return t, {n: got[n] for n in self._fast_names}
        kind = msg.get_type()
        mm = self.mm
        if kind in self._takes:
            got = STATE_MESSAGES[kind].decode(msg, mm.origin)
            take = self._takes[kind]
            self._vals.update((q, v) for q, v in got.items() if q in take)
        elif kind == mm.carrier:
            self._carried.update(carrier.decode(msg, "state", mm.state_carried))
        if kind != self.marker:
            return None
        vals = self._vals
        if self._complete:  # quantities in the carrier feed the derivations too
            vals = {**{n: v for n, v in self._carried.items() if n in QUANTITIES}, **vals}
            vals = complete(vals, mm.origin)
        signals = {n: vals[q] for n, q in self._names if q in vals}
        signals.update((n, self._carried[n]) for n in mm.state_carried if n in self._carried)
        t = msg.time_usec * 1e-6 if hasattr(msg, "time_usec") else msg.time_boot_ms * 1e-3
        return t, signals

    def command_fields(self, t: float, command: dict[str, float]) -> tuple | None:
        """The answer's one HIL_ACTUATOR_CONTROLS as its constructor's arguments (what
        `answer` would build, for `MavlinkCodec.encode_fields`), or None when the binding's
        answer is anything else (then `answer`)."""
        channels = self._channels
        if channels is None:
            return None
        controls = [0.0] * 16
        for name, value in command.items():
            got = channels.get(name)
            if got is not None:
                controls[got[1]] = float(got[0].to_normalised(value))
        return mc.usec(t), controls, mc.mav.MAV_MODE_FLAG_HIL_ENABLED, 0

    def answer(self, t: float, command: dict[str, float]) -> list[Any]:
        """The messages answering the sample at `t`: carrier, then the command message.
        An actuator the command omits is not commanded: its field is flagged ignored (type
        mask), 0 in HIL_ACTUATOR_CONTROLS, NaN (hold) in the carrier."""
        if self._channels is not None:  # HIL_ACTUATOR_CONTROLS alone: kept short
            controls = [0.0] * 16
            for name, value in command.items():
                got = self._channels.get(name)
                if got is not None:
                    controls[got[1]] = got[0].to_normalised(value)
            return [mc.actuator_controls(t, controls)]
        out: list[Any] = []
        mm = self.mm
        if mm.actuators_carried:
            out += carrier.encode(mm.carrier, "actuators", t, mm.actuators_carried,
                                  [command.get(n, math.nan) for n in mm.actuators_carried])
        values = {f: sig.to_normalised(command[n]) if norm else command[n]
                  for n, f, sig, norm in self._fields if n in command}
        out.append(self._cmd.encode(t, values))
        return out
