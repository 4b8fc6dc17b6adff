"""The session layer of the CAN protocol, shared by the plant port and the controller endpoint.

`hil.transports.can.codec.CanProtocol` knows the per-period frames (SYNC, navigation, commands,
telemetry). A run also needs a handshake (who is up), an end (POWEROFF), the controller's
reference point (the bench's tracking metrics compare the plant with it) and the FMU output
each thruster node reports. Those live in the binding's `[can] heartbeat`, `[can] reference`
and the actuators' `applied` keys; `hil.transports.can.binding` does not read them yet, so this
module
reads them from the same file with the same checks, and every problem is a ConfigError that
names the binding file, the key and the DBC.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from hil.errors import ConfigError, Problem
from hil.link import Frame
from hil.toml_file import read_toml
from hil.transports.can.binding import CanBinding, MessageRef, _message_ref, load_can_binding
from hil.transports.can.codec import COUNTER_MODULO, CanProtocol, Decoded

# heartbeat State values (the DBC's value tables)
CTRL_BOOT, CTRL_ACTIVE, CTRL_STOPPING = 0, 1, 2
PLANT_ACTIVE, PLANT_POWEROFF = 1, 2
# CTRL_TELEMETRY Status: 0 OK, 1 MAX_ITER, 2 INFEASIBLE, 3 SOLVER_ERROR, 4 FALLBACK
STATUS_FALLBACK = 4


@dataclass(frozen=True)
class Heartbeat:
    """The two heartbeat messages and their signals."""

    controller: str
    plant: str
    state: str = "State"
    counter: str | None = "Counter"
    time: str | None = "SimTime"


@dataclass(frozen=True)
class SessionBinding:
    """The CAN binding plus the session keys."""

    can: CanBinding
    heartbeat: Heartbeat
    reference: tuple[MessageRef, ...] = ()
    applied: dict[str, str] = field(default_factory=dict)  # actuator name -> FMU output


def load_session_binding(path: str | Path, doc: dict | None = None) -> SessionBinding:
    """Read a CAN binding with its session keys; all problems at once (ConfigError). `doc`
    is the file's document when the caller has read it already (a binding is read once)."""
    if doc is None:
        _, doc = read_toml(Path(path), "binding file")
    can = load_can_binding(path, doc)
    name = str(path)
    table = doc.get("can", {})
    problems: list[Problem] = []
    hb = table.get("heartbeat")
    heartbeat = Heartbeat("", "")
    if (not isinstance(hb, dict)
            or not all(isinstance(hb.get(k), str) and hb.get(k) for k in ("controller", "plant"))
            or not all(isinstance(hb.get(k, "x"), str) for k in ("state", "counter", "time"))):
        problems.append(Problem(name, "can.heartbeat", hb,
                                '{ controller = "<DBC message>", plant = "<DBC message>", '
                                'state = "State", counter = "Counter", time = "SimTime" }'))
    else:
        heartbeat = Heartbeat(hb["controller"], hb["plant"], str(hb.get("state", "State")),
                              hb.get("counter", "Counter"), hb.get("time", "SimTime"))
    refs_raw = table.get("reference", [])
    if isinstance(refs_raw, dict):
        refs_raw = [refs_raw]
    refs: list[MessageRef] = []
    if not isinstance(refs_raw, list):
        problems.append(Problem(name, "can.reference", refs_raw, "an array of message tables"))
        refs_raw = []
    for i, spec in enumerate(refs_raw):
        ref = _message_ref(name, f"can.reference[{i}]", spec, problems, need_counter=True)
        if ref is not None:
            refs.append(ref)
    applied = {}
    signals = doc.get("signals")  # its shape is the binding loader's to report
    actuators = signals.get("actuators") if isinstance(signals, dict) else None
    for sig_name in can.actuators:
        spec = actuators.get(sig_name) if isinstance(actuators, dict) else None
        var = spec.get("applied") if isinstance(spec, dict) else None
        if var is None:
            continue
        if not isinstance(var, str) or not var:
            problems.append(Problem(name, f"signals.actuators.{sig_name}.applied", var,
                                    "the FMU output holding the applied thrust"))
        else:
            applied[sig_name] = var
    if problems:
        raise ConfigError(problems)
    return SessionBinding(can, heartbeat, tuple(refs), applied)


class SessionProtocol(CanProtocol):
    """CanProtocol plus heartbeat, POWEROFF, reference and thruster status frames."""

    def __init__(self, session: SessionBinding, out_of_range: str = "clip") -> None:
        super().__init__(session.can, out_of_range)
        self.session = session
        problems = self._check_session()
        if problems:
            raise ConfigError(problems)
        b = session.can
        self.command_msgs = {s.message: s.name for s in b.actuators.values()}
        self.status_msgs = {s.status: s.name for s in b.actuators.values() if s.status}
        self.reference_msgs = {r.message: r for r in session.reference}
        self.state_msgs = {s.message for s in b.state.values()}
        self._counter_sigs: dict[str, str | None] = {}  # message -> its counter signal

    def _check_session(self) -> list[Problem]:
        file = str(self.session.can.path)
        hb = self.session.heartbeat
        names = {m.name: {s.name for s in m.signals} for m in self.codec.db.messages}
        problems = []
        for role in ("controller", "plant"):
            msg = getattr(hb, role)
            if msg not in names:
                problems.append(Problem(file, f"can.heartbeat.{role}", msg,
                                        f"a message of {self.codec.path}"))
                continue
            for key in ("state", "counter", "time"):
                sig = getattr(hb, key)
                if sig is not None and sig not in names[msg]:
                    problems.append(Problem(file, f"can.heartbeat.{key}", sig,
                                            f"a signal of {msg} in {self.codec.path} "
                                            f"({', '.join(sorted(names[msg]))})"))
        for i, ref in enumerate(self.session.reference):
            if ref.message not in names:
                problems.append(Problem(file, f"can.reference[{i}].message", ref.message,
                                        f"a message of {self.codec.path}"))
                continue
            for key, sig in [("counter", ref.counter),
                             *((f"signals.{n}", s) for n, s in ref.signals.items())]:
                if sig is not None and sig not in names[ref.message]:
                    problems.append(Problem(file, f"can.reference[{i}].{key}", sig,
                                            f"a signal of {ref.message} in {self.codec.path}"))
        return problems

    # -- frames

    def heartbeat_frame(self, role: str, state: int, counter: int, t: float) -> Frame:
        """role "controller" or "plant"."""
        hb = self.session.heartbeat
        values: dict[str, float] = {hb.state: state}
        if hb.counter:
            values[hb.counter] = counter % COUNTER_MODULO
        if hb.time:
            values[hb.time] = max(0.0, t)
        return self.codec.encode(getattr(hb, role), values)

    def reference_frames(self, counter: int, ref: dict[str, float]) -> list[Frame]:
        """One frame per reference message; names are ref_x, ref_y, ref_z, ref_psi."""
        frames = []
        for r in self.session.reference:
            values = {sig: ref[name] for name, sig in r.signals.items() if name in ref}
            if r.counter:
                values[r.counter] = counter
            frames.append(self.codec.encode(r.message, values))
        return frames

    def status_frame(self, message: str, values: dict[str, float]) -> Frame:
        return self.codec.encode(message, values)

    # -- reading

    def counter_of(self, decoded: Decoded) -> int | None:
        """The SYNC counter a frame carries or echoes (SYNC, commands, telemetry, reference,
        status), else None."""
        name = decoded.message
        try:  # asked ~35 times a sample: the signal is looked up once per message
            sig = self._counter_sigs[name]
        except KeyError:
            sig = self._counter_sigs[name] = self._counter_signal(name)
        if sig is None or sig not in decoded.signals:
            return None
        return int(decoded.signals[sig])

    def _counter_signal(self, name: str) -> str | None:
        b = self.session.can
        if name == b.sync.message:
            sig = b.sync.counter
        elif name in self.command_msgs:
            sig = b.command_counter
        elif b.telemetry is not None and name == b.telemetry.message:
            sig = b.telemetry.counter
        elif name in self.reference_msgs:
            sig = self.reference_msgs[name].counter
        elif name in self.status_msgs or name in (self.session.heartbeat.plant,
                                                   self.session.heartbeat.controller):
            sig = "Counter" if name in self.status_msgs else self.session.heartbeat.counter
        else:
            sig = None
        return sig

    def heartbeat_state(self, decoded: Decoded, role: str) -> int | None:
        """The State of a heartbeat from `role`, or None if the frame is not one."""
        hb = self.session.heartbeat
        if decoded.message != getattr(hb, role):
            return None
        return int(decoded.signals[hb.state])

    def telemetry_values(self, decoded: Decoded) -> dict[str, float]:
        """Telemetry names -> values of a CTRL_TELEMETRY or reference frame (else empty)."""
        b = self.session.can
        if b.telemetry is not None and decoded.message == b.telemetry.message:
            ref = b.telemetry
        elif decoded.message in self.reference_msgs:
            ref = self.reference_msgs[decoded.message]
        else:
            return {}
        return {n: decoded.signals[s] for n, s in ref.signals.items() if s in decoded.signals}
