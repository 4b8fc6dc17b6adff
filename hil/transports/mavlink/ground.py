"""Ground-station manners of the plant: commands answered, SYS_STATUS, an armed flag, message
intervals and the parameter protocol (`params.py`), for ground stations watching beside the
controller (`peers.py`: a watcher is any other identity that sent a HEARTBEAT).

Why apart from the experiment: a ground station is not part of the run being measured. Its
requests are answered as they arrive (the loop's thread screens frames between plant steps),
over a codec of its own (its own sequence numbers and signing link id, so the controller's
stream keeps its numbering), straight to the requester, never through the impairment and
never logged as link frames. Nothing here sends to the controller unless the controller
itself asks, so a run without a ground station sends and logs exactly what it did before.
What a ground station changes (armed, mode, a parameter) is logged as an event (`/events`).

Scenario keys (`[link.ground]`, checked in `check_ground` when the scenario loads):

    require_armed = false  # true: actuator commands are not applied until armed (the plant
                           # holds its actuators at 0, clipped to their limits, meanwhile)
    control = true         # false: ground stations may read, not arm, set modes or parameters
    parameters = ["wind_gain"]  # served by the PARAM protocol (default: every tunable one)
    offboard = false       # true: PX4's offboard manners for a commander that is no hilbench
                           # controller (MAVSDK, MAVROS): DO_SET_MODE's main and sub mode go
                           # into custom_mode as PX4 packs them (main << 16 | sub << 24);
                           # commands are applied only while armed and in OFFBOARD (main mode
                           # 6), else the actuators are held at 0; and as the commander stamps
                           # with its own clock, a command answers the newest sample sent
"""

from __future__ import annotations

import math
import struct
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from pymavlink.dialects.v20 import common as mav

from hil.binding_types import Binding
from hil.errors import HilError, Problem
from hil.link import Frame
from hil.plant_port import Command
from hil.transports.mavlink import codec as mc
from hil.transports.mavlink.ground_options import (  # noqa: F401 - re-exported
    KEYS,
    GroundOptions,
    check_ground,
)
from hil.transports.mavlink.messages.geodetic import Origin
from hil.transports.mavlink.messages.plant import PlantMessages
from hil.transports.mavlink.messages.state_maps import STATE_MESSAGES
from hil.transports.mavlink.messages.vehicle import complete
from hil.transports.mavlink.params import NAME_BYTES, Params, param_name
from hil.transports.mavlink.peers import Identity

REQUESTS = frozenset({"COMMAND_LONG", "COMMAND_INT", "PARAM_REQUEST_LIST",
                      "PARAM_REQUEST_READ", "PARAM_SET", "PING", "TIMESYNC"})
SYS_STATUS_S = 1.0  # like the heartbeat: 1 Hz of sample time
DEFAULT_STREAMS = {"ATTITUDE": 0.1, "LOCAL_POSITION_NED": 0.1, "GLOBAL_POSITION_INT": 0.1}
ARMED = mav.MAV_MODE_FLAG_SAFETY_ARMED
CAPABILITIES = (mav.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT | mav.MAV_PROTOCOL_CAPABILITY_MAVLINK2
                | mav.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                | mav.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST)
GROUND_LINK_ID = 1  # signing link id of the ground codec (the controller's stream uses 0)
PX4_MAIN_OFFBOARD = 6  # PX4's custom main mode OFFBOARD (px4_custom_mode.h)
_MESSAGE_ID_COMMANDS = (mav.MAV_CMD_REQUEST_MESSAGE, mav.MAV_CMD_SET_MESSAGE_INTERVAL,
                        mav.MAV_CMD_GET_MESSAGE_INTERVAL)


def _whole(value: float, lo: int, hi: int) -> bool:
    """A command parameter that is a whole number in [lo, hi] (a float on the wire: it may be
    NaN, infinite, a fraction or out of the field's range)."""
    return math.isfinite(value) and value == int(value) and lo <= value <= hi


def tunable_problems(options: dict[str, Any], binding: Binding, tunable: frozenset[str],
                     file: str) -> list[Problem]:
    """Parameters named in `link.ground.parameters` that the FMU does not let change."""
    names = (options.get("ground") or {}).get("parameters") or []
    return [Problem(file, f"link.ground.parameters[{i}]", n, "a tunable parameter (the FMU "
                    f"declares {binding.parameters[n].var} fixed; tunable: "
                    f"{sorted(k for k, s in binding.parameters.items() if s.var in tunable)})")
            for i, n in enumerate(names)
            if n in binding.parameters and binding.parameters[n].var not in tunable]


@dataclass
class _Watch:
    """One ground station's own streams: message name -> [interval s, next due sample t]."""

    streams: dict[str, list[float]]


class Ground:
    """The plant's answers to ground stations (and to the controller, should it ask)."""

    def __init__(self, opts: GroundOptions, binding: Binding, messages: PlantMessages,
                 plant: Identity, signing_key: bytes | None,
                 read: Callable[[list[str]], list[float]],
                 write: Callable[[dict[str, float]], None] | None, tunable: frozenset[str],
                 event: Callable[..., None] | None, now: Callable[[], float]) -> None:
        self.opts, self.binding, self.messages, self.plant = opts, binding, messages, plant
        self.codec = mc.MavlinkCodec(plant.system, plant.component, signing_key)
        if signing_key is not None:
            self.codec.mav.signing.link_id = GROUND_LINK_ID
        names = opts.parameters if opts.parameters is not None else [
            n for n, s in binding.parameters.items()
            if s.var in tunable and len(n.encode()) <= NAME_BYTES]
        self.params = Params([binding.parameters[n] for n in names], read, write)
        self.event, self.now = event, now
        self.armed = False
        self.base_mode = mav.MAV_MODE_FLAG_HIL_ENABLED
        self.custom_mode = 0
        self.counts: dict[str, int] = {}
        self._parser = mav.MAVLink(None)
        self._parser.robust_parsing = True
        origin = messages.mm.origin != Origin()
        own = set(messages.mm.state)
        self._defaults = {n: s for n, s in DEFAULT_STREAMS.items() if n not in own
                          and (origin or not STATE_MESSAGES[n].geo)}
        self._geo = origin
        self._watch: dict[str, _Watch] = {}
        self._next_status = 0.0
        self._vals: tuple[float, dict[str, float]] | None = None
        self._held_logged = False

    # -- what the plant's own messages say ---------------------------------------------

    def heartbeat(self, msg) -> Any:
        """The plant's HEARTBEAT with the armed flag and mode (unchanged until someone arms
        or sets a mode: HIL_ENABLED, custom mode 0, as before)."""
        msg.base_mode = self.base_mode | (ARMED if self.armed else 0)
        msg.custom_mode = self.custom_mode
        return msg

    @property
    def offboard_active(self) -> bool:
        """Armed and in PX4's OFFBOARD main mode (`offboard`), as PX4 applies setpoints."""
        return self.armed and (self.custom_mode >> 16) & 0xFF == PX4_MAIN_OFFBOARD

    def gate(self, cmd: Command) -> Command:
        """`require_armed`: a command that arrives while disarmed holds the actuators at 0
        (the plant's disarmed output); the controller still answered, so the loop counts no
        miss and no stall. `offboard`: the command answers the newest sample, and is held
        at 0 unless armed and in OFFBOARD."""
        if self.opts.offboard:
            cmd = Command(self._vals[0] if self._vals is not None else cmd.sample_t,
                          cmd.values)
            if self.offboard_active:
                self._held_logged = False
                return cmd
            why = "armed and in OFFBOARD (link.ground.offboard)"
        elif not self.opts.require_armed or self.armed:
            self._held_logged = False
            return cmd
        else:
            why = "armed (link.ground.require_armed)"
        if not self._held_logged and self.event is not None:
            self._held_logged = True
            self.event(self.now(), "actuators_disarmed", f"commands not applied until {why}: "
                       "actuators held at 0", sample_t=cmd.sample_t)
        return Command(cmd.sample_t, {s: s.clip(0.0) for s in cmd.values})

    # -- requests ----------------------------------------------------------------------

    def from_watcher(self, frame: Frame, src: str,
                     send: Callable[[Frame, str], None]) -> bool:
        """Answer a watcher's requests in `frame` (to `src`); False if it held none."""
        msgs = mc.parse_datagram(self._parser, frame.data)[0]
        mine = [m for m in msgs if m.get_type() in REQUESTS]
        for m in mine:
            self.request(m, lambda reply: send(self.codec.encode(reply), src),
                         f"{m.get_srcSystem()}/{m.get_srcComponent()} at {src}",
                         self.opts.control)
        return bool(mine)

    def request(self, msg, reply: Callable[[Any], None], who: str, may_write: bool) -> None:
        """Answer one request addressed to the plant (system and component, or 0). A request
        whose values no reply can carry is counted (`bad_requests`), never raised: it comes
        from outside the experiment and must not end the run."""
        try:
            self._request(msg, reply, who, may_write)
        except (ValueError, OverflowError, TypeError, struct.error):
            self.counts["bad_requests"] = self.counts.get("bad_requests", 0) + 1

    def _request(self, msg, reply: Callable[[Any], None], who: str, may_write: bool) -> None:
        kind = msg.get_type()
        if kind in ("PING", "TIMESYNC"):
            self._echo(msg, reply)
            return
        if getattr(msg, "target_system", 0) not in (0, self.plant.system) or getattr(
                msg, "target_component", 0) not in (0, self.plant.component):
            return
        self.counts[kind] = self.counts.get(kind, 0) + 1
        if kind in ("COMMAND_LONG", "COMMAND_INT"):
            self._command(msg, reply, who, may_write)
        elif kind == "PARAM_REQUEST_LIST":
            for i in range(len(self.params.served)):
                reply(self.params.message(i))
        elif kind == "PARAM_REQUEST_READ":
            at = self.params.lookup(param_name(msg.param_id), msg.param_index)
            if at is not None:
                reply(self.params.message(at))
        else:
            self._param_set(msg, reply, who, may_write)

    def _echo(self, msg, reply: Callable[[Any], None]) -> None:
        """PING (a request names no target) and TIMESYNC (a request has tc1 = 0) are answered
        with the wall clock, as the ping and time-sync protocols ask; answers are ignored."""
        kind = msg.get_type()
        if kind == "PING" and msg.target_system == 0:
            self.counts[kind] = self.counts.get(kind, 0) + 1
            reply(mav.MAVLink_ping_message(msg.time_usec, msg.seq, msg.get_srcSystem(),
                                           msg.get_srcComponent()))
        elif kind == "TIMESYNC" and msg.tc1 == 0:
            self.counts[kind] = self.counts.get(kind, 0) + 1
            reply(mav.MAVLink_timesync_message(time.time_ns(), msg.ts1))

    def _param_set(self, msg, reply: Callable[[Any], None], who: str, may_write: bool) -> None:
        name, value = param_name(msg.param_id), float(msg.param_value)
        found = self.params.lookup(name, -1)
        if found is None:
            return  # the spec: a parameter the component does not have gets no answer
        if may_write:
            try:
                got = self.params.set(name, value)
            except HilError as exc:  # e.g. not a whole number for an integer variable
                self._event("parameter_refused", f"PARAM_SET {name} = {value} from {who} "
                            f"refused: {exc}", name=name, value=value, by=who)
            else:
                if got is not None:
                    _, old, new = got
                    self._event("parameter_set", f"parameter {name} = {new:g} (was {old:g}) "
                                f"by {who}", name=name, value=new, previous=old, by=who,
                                var=self.params.served[found].var)
        reply(self.params.message(found))  # the value now, set or not (the spec)

    def _command(self, msg, reply: Callable[[Any], None], who: str, may_write: bool) -> None:
        p = [msg.param1, msg.param2, msg.param3, msg.param4]
        p += [msg.x, msg.y, msg.z] if msg.get_type() == "COMMAND_INT" else \
            [msg.param5, msg.param6, msg.param7]
        result, then = self._do(msg.command, p, who, may_write)
        reply(mav.MAVLink_command_ack_message(msg.command, result, 0, 0, msg.get_srcSystem(),
                                              msg.get_srcComponent()))
        for m in then:
            reply(m)

    def _do(self, cmd: int, p: list[float], who: str, may_write: bool) -> tuple[int, list]:
        ok, denied = mav.MAV_RESULT_ACCEPTED, mav.MAV_RESULT_DENIED
        if cmd in _MESSAGE_ID_COMMANDS and not _whole(p[0], 0, 0xFFFF):
            return denied, []  # NaN, a fraction or no message id: nothing to request
        if cmd == mav.MAV_CMD_DO_SET_MODE and not (_whole(p[0], 0, 0xFF) and (
                _whole(p[1], 0, 0xFF) and _whole(p[2], 0, 0xFF) if self.opts.offboard
                else _whole(p[1], 0, 0xFFFFFFFF))):
            return denied, []  # HEARTBEAT carries them as uint8 and uint32 (PX4: two uint8)
        if cmd == mav.MAV_CMD_REQUEST_MESSAGE:
            m = self.one_shot(int(p[0]))
            return (ok, [m]) if m is not None else (mav.MAV_RESULT_UNSUPPORTED, [])
        if cmd == mav.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            return ok, [self.autopilot_version()]
        if cmd == mav.MAV_CMD_SET_MESSAGE_INTERVAL:
            if not _whole(p[1], -1, 0x7FFFFFFF):  # MESSAGE_INTERVAL carries it as int32
                return denied, []
            return self._interval(who, int(p[0]), p[1]), []
        if cmd == mav.MAV_CMD_GET_MESSAGE_INTERVAL:
            return ok, [mav.MAVLink_message_interval_message(int(p[0]),
                                                             self._interval_us(who, int(p[0])))]
        if cmd == mav.MAV_CMD_COMPONENT_ARM_DISARM:
            if not may_write:
                return denied, []
            self._arm(p[0] >= 0.5, who)
            return ok, []
        if cmd == mav.MAV_CMD_DO_SET_MODE:
            if not may_write:
                return denied, []
            custom = (int(p[1]) << 16 | int(p[2]) << 24) if self.opts.offboard else int(p[1])
            self._mode(int(p[0]), custom, who)
            return ok, []
        return mav.MAV_RESULT_UNSUPPORTED, []

    def _arm(self, arm: bool, who: str) -> None:
        if arm != self.armed:
            self.armed = arm
            word = "armed" if arm else "disarmed"
            self._event(word, f"plant {word} by {who}", by=who)

    def _mode(self, base: int, custom: int, who: str) -> None:
        """DO_SET_MODE: the base mode's flags (never the armed flag: that is ARM_DISARM's,
        and HIL stays on) and the custom mode."""
        base = (base & ~ARMED & 0xFF) | mav.MAV_MODE_FLAG_HIL_ENABLED
        if (base, custom) != (self.base_mode, self.custom_mode):
            self.base_mode, self.custom_mode = base, custom
            self._event("mode", f"mode base {base} custom {custom} by {who}", base_mode=base,
                        custom_mode=custom, by=who)

    def _event(self, kind: str, message: str, **details: Any) -> None:
        if self.event is not None:
            self.event(self.now(), kind, message, **details)

    # -- messages on request and in streams ------------------------------------------

    def autopilot_version(self):
        return mav.MAVLink_autopilot_version_message(
            CAPABILITIES, 0, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0, 0)

    def sys_status(self):
        """Nothing simulated: no sensors or battery are reported (unknown: -1)."""
        return mav.MAVLink_sys_status_message(0, 0, 0, 0, 65535, -1, -1, 0, 0, 0, 0, 0, 0)

    def one_shot(self, msg_id: int):
        """A message the plant can send, now, for MAV_CMD_REQUEST_MESSAGE."""
        return self._one(_name(msg_id))

    def _one(self, name: str):
        if name == "AUTOPILOT_VERSION":
            return self.autopilot_version()
        if name == "SYS_STATUS":
            return self.sys_status()
        if name == "HEARTBEAT":
            return self.heartbeat(mc.heartbeat(self.binding.vehicle))
        if name in STATE_MESSAGES and self._vals is not None and self._allowed(name):
            t, vals = self._vals
            origin = self.messages.mm.origin
            return STATE_MESSAGES[name].encode(t, complete(dict(vals), origin), origin)
        return None

    def _allowed(self, name: str) -> bool:
        return name in STATE_MESSAGES and (self._geo or not STATE_MESSAGES[name].geo)

    def _streams(self, who: str) -> dict[str, list[float]]:
        addr = who.rpartition(" at ")[2]
        w = self._watch.get(addr)
        if w is None:
            w = self._watch[addr] = _Watch({n: [s, 0.0] for n, s in self._defaults.items()})
        return w.streams

    def _interval(self, who: str, msg_id: int, interval_us: float) -> int:
        """SET_MESSAGE_INTERVAL for this requester: a state message (on the sample grid, at
        most one per sample); -1 stops it, 0 restores the default. The binding's own
        messages and SYS_STATUS keep their rates (DENIED)."""
        name = _name(msg_id)
        if name in self.messages.mm.state or not self._allowed(name):
            return mav.MAV_RESULT_DENIED if name else mav.MAV_RESULT_UNSUPPORTED
        streams = self._streams(who)
        if interval_us == 0:
            if name in self._defaults:
                streams[name] = [self._defaults[name], 0.0]
            else:
                streams.pop(name, None)
        elif interval_us < 0:
            streams.pop(name, None)
        else:
            streams[name] = [interval_us * 1e-6, 0.0]
        return mav.MAV_RESULT_ACCEPTED

    def _interval_us(self, who: str, msg_id: int) -> int:
        name = _name(msg_id)
        if name == "SYS_STATUS":
            return int(SYS_STATUS_S * 1e6)
        if name in self.messages.mm.state:
            return int(self.messages.mm.every.get(name, 1) * 1e6 * self.period)
        s = self._streams(who).get(name)
        return int(s[0] * 1e6) if s is not None else -1

    period = 0.1  # the sample period, learnt from the samples (for GET_MESSAGE_INTERVAL)

    def sample(self, t: float, vals: dict[str, float], watchers: list[str],
               send: Callable[[Frame, str], None]) -> None:
        """After a sample: SYS_STATUS at 1 Hz of sample time and each watcher's streams."""
        if self._vals is not None and t > self._vals[0]:
            self.period = t - self._vals[0]
        self._vals = (t, vals)  # completed only when a ground station asks (`_one`)
        if not watchers:
            return
        status = t >= self._next_status - 1e-9
        if status:
            self._next_status = t + SYS_STATUS_S
        for src in watchers:
            if status:
                send(self.codec.encode(self.sys_status()), src)
            for name, due in self._streams(f" at {src}").items():
                if t >= due[1] - 1e-9:
                    due[1] = t + due[0]
                    m = self._one(name)
                    if m is not None:
                        send(self.codec.encode(m), src)

    def stats(self) -> dict[str, Any]:
        extra = {"offboard": True, "custom_mode": self.custom_mode} if self.opts.offboard else {}
        return {**extra, "armed": self.armed, "require_armed": self.opts.require_armed,
                "control": self.opts.control, "parameters": self.params.names,
                "parameter_sets": self.params.sets, "requests": dict(self.counts)}


def _name(msg_id: int) -> str:
    cls = mav.mavlink_map.get(msg_id)
    return cls.msgname if cls is not None else ""
