"""The plant side of the CAN link: the `PlantPort` the loop drives, as the MAVLink one.

Per sample the plant sends the navigation frames and then SYNC (counter k mod 256, the
sample's simulation time); SYNC is the frame that marks the sample, so lockstep waits after
it. The controller answers with telemetry, its reference point and one command per
thruster, every one echoing the SYNC counter; a small map counter -> sample time of recent
SYNCs turns the echo back into the sample the answer belongs to. Commands go through the
emulated thruster nodes (`hil.transports.can.thruster_nodes`), which answer with status frames and
carry
the faults, before they reach the FMU.

As in `hil.plant_port`: what the controller sends is described when it arrives (`peek`,
before any impairment touches it) and decoded again as received when it is delivered, so a
corrupted copy is judged by the receiver. A frame the DBC does not describe (unknown ID,
wrong length, undecodable bits, a value outside its range) is a counted, logged rejection,
never an exception.
"""

from __future__ import annotations

import math
import time
from collections import Counter
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path

from hil.impaired_link import ImpairedLink
from hil.link import Frame
from hil.plant_port import Command, Handler, Telemetry
from hil.sample_time import same_sample
from hil.transports.can.codec import CanCodec, Decoded, SyncCounter
from hil.transports.can.session import (
    CTRL_BOOT,
    PLANT_ACTIVE,
    PLANT_POWEROFF,
    SessionBinding,
    SessionProtocol,
    load_session_binding,
)
from hil.transports.can.thruster_nodes import (
    NodeSettings,
    ThrusterBank,
    ThrusterFault,
    ThrusterNode,
)

REJECTED = "REJECTED"
# what the thruster nodes make of a set-point (a command frame delivered intact): CURRENT,
# it echoes the newest SYNC sent and goes to its node; else ignored, for one of the others
CURRENT, STALE, OUT_OF_ORDER, UNMATCHED = "current", "stale", "out_of_order", "unmatched"
SETPOINT_VERDICTS = (CURRENT, STALE, OUT_OF_ORDER, UNMATCHED)
PEEKED_MAX = 1024  # peeked decodes kept for their delivered copies (a few samples' worth)
STALE_WINDOW = 128  # an echo of one of the last 127 SYNCs is late; from further back (or
# ahead of the newest: mod 256 the two look alike) it is unmatched


class CanPlantPort:
    """PlantPort over an ImpairedLink whose inner link is a `hil.transports.can.link.CanLink`.

    `actuators` maps each actuator name to the key the loop's Commands use (the plant
    binding's `Signal`s); default: the CAN binding's own signals. `read_outputs` is
    `FmuPlant.get_values` (names -> values): the nodes report the FMU's applied thrust
    (the binding's `applied` outputs); without it they report their own set-point.
    `events(t, kind, message, details=...)` hears thruster fault transitions
    (`Recorder.event` fits).
    """

    def __init__(self, link: ImpairedLink, binding: SessionBinding | str | Path, *,
                 actuators: Mapping[str, object] | None = None,
                 read_outputs: Callable[[list[str]], list[float]] | None = None,
                 node_settings: NodeSettings | Sequence[NodeSettings] | None = None,
                 thruster_faults: Sequence[ThrusterFault] = (),
                 events: Callable[..., None] | None = None,
                 out_of_range: str = "clip") -> None:
        self.link = link
        self.session = (binding if isinstance(binding, SessionBinding)
                        else load_session_binding(binding))
        self.proto = SessionProtocol(self.session, out_of_range)
        self._rx = CanCodec(self.session.can.dbc)  # the receiver's decoder (delivered copies)
        # what peek decoded, by (ID, bytes): a delivered copy with those very bytes decodes
        # to the same, so the receiver takes it instead of decoding the frame again
        self._peeked: dict[tuple[int | None, bytes], Decoded] = {}
        b = self.session.can
        self._actuators = list(b.actuators.values())
        self._keys = {s.name: (actuators or {}).get(s.name, s) for s in self._actuators}
        missing = [s.name for s in self._actuators if actuators is not None
                   and s.name not in actuators]
        if missing:
            raise ValueError(f"{b.path}: the plant binding has no actuator(s) {missing}")
        self.bank = ThrusterBank([(s.name, s.message, s.status or "") for s in self._actuators],
                                 node_settings, thruster_faults, events)
        self._read_outputs = read_outputs
        self._applied_vars = [self.session.applied.get(s.name) for s in self._actuators]
        self.sync = SyncCounter()
        self._times: dict[int, float] = {}  # SYNC counter -> sample time (newest per counter)
        self._index: dict[int, int] = {}  # SYNC counter -> its SYNC's number (0, 1, ...)
        self._newest_taken: dict[str, int] = {}  # command message -> newest SYNC number heard
        self._hb_counter = 0
        self._handed = {s.name: 0.0 for s in self._actuators}  # what the FMU was last given
        self.controller_seen = False
        self.controller_state: int | None = None
        self.unmatched: Counter[str] = Counter()  # telemetry echoing no recent SYNC
        self.unexpected: Counter[str] = Counter()  # plant-side messages from the controller
        self.setpoints: Counter[str] = Counter({v: 0 for v in SETPOINT_VERDICTS})
        self.status_sent = 0
        self.syncs_sent = 0

    # -- the sample ----------------------------------------------------------------------

    def _send(self, frame: Frame, t: float, **extra) -> None:
        self.link.send(frame, self._describe_own(frame, **extra), t)

    def _describe_own(self, frame: Frame, **extra) -> dict:
        d = self.proto.codec.decode(frame)
        assert d is not None, "a frame the plant encoded must decode"
        meta = {"msg_type": d.message, "msg_id": d.can_id,
                "seq": _seq(self.proto.counter_of(d)), "fields": d.signals}
        meta.update(extra)
        return meta

    def send_sample(self, t: float, state: dict[str, float]) -> None:
        """Navigation frames, then SYNC (the sample marker) for the sample at time t."""
        self.bank.transitions(t)
        counter = self.sync.next()
        self._times[counter] = t
        self._index[counter] = self.syncs_sent
        self.syncs_sent += 1
        for frame in self.proto.state_frames(state):
            self._send(frame, t)
        self._send(self.proto.sync_frame(counter, t), t, is_sample=True, sample_t=t)

    def send_heartbeat(self, t: float) -> None:
        """PLANT_HEARTBEAT ACTIVE, through the impairment like any frame of the run."""
        self._send(self.proto.heartbeat_frame("plant", PLANT_ACTIVE, self._hb_counter, t), t)
        self._hb_counter = (self._hb_counter + 1) % 256

    def send_poweroff(self, t: float) -> None:
        """End of run: PLANT_HEARTBEAT POWEROFF past the impairment (a dropped one would
        leave the controller waiting for its idle timeout)."""
        frame = self.proto.heartbeat_frame("plant", PLANT_POWEROFF, self._hb_counter, t)
        self.link.send_direct(frame, self._describe_own(frame), t)

    # -- what the controller sends -------------------------------------------------------

    def sample_time(self, counter: int | None) -> float | None:
        """The sample time of the recent SYNC with this counter (None: no such SYNC)."""
        return None if counter is None else self._times.get(counter)

    def peek(self, frame: Frame) -> dict:
        """Describe a frame as the controller sent it; a frame the DBC does not describe is
        msg_type REJECTED with the reason (counted in `rejections`)."""
        codec = self.proto.codec
        before = codec.rejections.n
        d = codec.decode(frame)
        if d is None:  # a decode rejects at most once: the reason is the last one
            rejections = codec.rejections
            reason = (rejections.last_reason if rejections.n != before else None) \
                or "undecodable"
            return {"msg_type": REJECTED, "msg_id": -1 if frame.can_id is None else frame.can_id,
                    "seq": -1, "fields": {}, "reason": reason}
        peeked = self._peeked
        if len(peeked) >= PEEKED_MAX:  # copies lost on the way never claim theirs
            peeked.clear()
        peeked[(frame.can_id, bytes(frame.data))] = d
        counter = self.proto.counter_of(d)
        meta = {"msg_type": d.message, "msg_id": d.can_id, "seq": _seq(counter),
                "fields": d.signals}
        if d.message in self.proto.command_msgs:
            sample_t = self.sample_time(counter)
            if sample_t is not None:
                meta["answers"] = sample_t
            else:
                meta["reason"] = f"echoes counter {counter}: no recent SYNC had it"
        state = self.proto.heartbeat_state(d, "controller")
        if state is not None:
            self.controller_seen = True
            self.controller_state = state
            meta["control"] = state == CTRL_BOOT  # start-up announcements: wall-paced
        return meta

    @property
    def rejections(self):
        """Frames the controller sent that the DBC does not describe (peek)."""
        return self.proto.codec.rejections

    @property
    def receive_errors(self) -> int:
        """Delivered copies the plant's decoder rejected (e.g. corrupted in flight)."""
        return self._rx.rejections.total

    def answered(self, metas: list[dict], sample_t: float) -> bool:
        """The whole answer is in: every thruster's command for that sample."""
        got = {m["msg_type"] for m in metas
               if same_sample(m.get("answers", -1.0), sample_t)}
        return all(s.message in got for s in self._actuators)

    def accept(self, frames: list[tuple[Frame, float]], send_t: float) -> list[dict]:
        """Hand frames the controller sent at `send_t` to the to_plant impairment."""
        return self.link.accept_all(frames, send_t, self.peek)

    # -- delivery ------------------------------------------------------------------------

    def deliver(self, now: float, handle: Handler) -> int:
        """Decode the copies due by `now` as the receiving nodes would; log each, hand
        telemetry at once, run the thruster nodes, then hand one Command per answered
        sample with the thrusters whose command arrived (and any whose output a fault
        changed): a lost frame leaves that thruster's previous set-point."""
        self.bank.transitions(now)
        applied = _Once(lambda: self._applied(now))
        commands: dict[float, set[str]] = {}
        count = 0
        for copy in self.link.due_to_plant(now):
            count += 1
            d = self._receive(copy)
            if d is not None and d.message in self.proto.command_msgs:
                verdict = self.judge(d)
                self.setpoints[verdict] += 1
                if verdict != CURRENT:
                    copy.meta["ignored"] = verdict  # the node's verdict, for the audit
            self.link.observer("to_plant", copy)
            if d is None:
                continue
            if d.message not in self.proto.command_msgs:
                self._telemetry(d, handle)
            elif copy.meta.get("ignored") is None:
                name = self._command(now, d, applied())
                if name is not None:
                    commands.setdefault(name[1], set()).add(name[0])
        self._periodic_status(now, applied)
        for sample_t in sorted(commands):
            handle(Command(sample_t, self._values(now, commands[sample_t])))
        return count

    def _receive(self, copy) -> Decoded | None:
        """Decode one delivered copy as the plant's nodes would (the caller logs it): the
        bytes peek decoded give what it decoded (a corrupted copy's differ: decoded here)."""
        copy.meta["deliver_wall"] = time.monotonic()
        frame = copy.frame
        d = self._peeked.pop((frame.can_id, bytes(frame.data)), None)
        if d is None:
            d = self._rx.decode(frame)
        copy.meta["rx_ok"] = d is not None
        return d

    def judge(self, d: Decoded) -> str:
        """What the nodes make of a set-point frame: CURRENT if it echoes the newest SYNC the
        plant has sent (the current sample: it goes to its node); STALE if it echoes an older
        recent one; OUT_OF_ORDER if a set-point for a newer SYNC came first to the same
        thruster; UNMATCHED if no recent SYNC had its counter (never sent, or ahead of the
        newest)."""
        counter = self.proto.counter_of(d)
        index = None if counter is None else self._index.get(counter)
        if index is None or counter is None:
            return UNMATCHED
        age = SyncCounter.age(counter, self.sync.value)
        if age >= STALE_WINDOW:
            return UNMATCHED
        newest = self._newest_taken.get(d.message, -1)
        self._newest_taken[d.message] = max(newest, index)
        if age == 0:
            return CURRENT
        return OUT_OF_ORDER if index < newest else STALE

    def _telemetry(self, d: Decoded, handle: Handler) -> None:
        """Hand a telemetry frame's values at its sample time; or note a heartbeat."""
        values = self.proto.telemetry_values(d)
        if values:
            sample_t = self.sample_time(self.proto.counter_of(d))
            if sample_t is None:
                self.unmatched[d.message] += 1
                return
            for tel_name, value in values.items():
                handle(Telemetry(sample_t, tel_name, value))
        elif self.proto.heartbeat_state(d, "controller") is not None:
            self.controller_seen = True
            self.controller_state = self.proto.heartbeat_state(d, "controller")
        else:  # a frame only the plant's side sends (SYNC, NAV, status): nothing to act on
            self.unexpected[d.message] += 1

    def _periodic_status(self, now: float, applied: _Once) -> None:
        """Status frames of the live nodes whose period is due."""
        for node in self.bank.nodes:
            if node.periodic_due(now) and node.alive(now):
                self._status(now, node, applied().get(node.name, node.output(now)))

    def _command(self, now: float, d: Decoded, applied: dict[str, float]
                 ) -> tuple[str, float] | None:
        """Give one command frame to its node; (actuator, sample time) if it counts."""
        b = self.session.can
        node = self.bank.by_command[d.message]
        counter = self.proto.counter_of(d)
        sample_t = self.sample_time(counter)
        if sample_t is None:  # judged CURRENT: the newest SYNC had it
            return None
        sig = b.actuators[node.name]
        enable = True if b.command_enable is None else d.signals[b.command_enable] >= 0.5
        if not node.command(now, d.signals[sig.signal], enable, counter or 0):
            return None  # dead: it neither acts nor answers
        self._status(now, node, applied.get(node.name, node.output(now)))
        return node.name, sample_t

    def _values(self, now: float, arrived: set[str]) -> dict:
        outputs = self.bank.outputs(now)
        values = {}
        for name, out in outputs.items():
            if name in arrived or not math.isclose(out, self._handed[name], abs_tol=1e-12):
                values[self._keys[name]] = out
                self._handed[name] = out
        return values

    def _applied(self, now: float) -> dict[str, float]:
        """The thrust each thruster gives now (the FMU's outputs, read once per delivery);
        empty without `read_outputs`: then a node reports its own output."""
        names = [s.name for s in self._actuators]
        wanted = [v for v in self._applied_vars if v]
        if self._read_outputs is not None and len(wanted) == len(names):
            return dict(zip(names, self._read_outputs(wanted), strict=True))
        return {}

    def _status(self, now: float, node: ThrusterNode, applied: float) -> None:
        values = node.status(now, applied)
        if values is None or not node.status_message:
            return
        self._send(self.proto.status_frame(node.status_message, values), now)
        self.status_sent += 1

    def stats(self) -> dict:
        """Counts for the run's result: rejections at the sender's and the receiver's view,
        set-point frames by verdict, telemetry echoing no recent SYNC, frames of messages
        only the plant sends, status frames sent, clipped encodes."""
        return {"rejected": dict(self.proto.codec.rejections.counts),
                "receive_errors": dict(self._rx.rejections.counts),
                "setpoints": dict(self.setpoints),
                "unmatched": dict(self.unmatched), "unexpected": dict(self.unexpected),
                "status_sent": self.status_sent,
                "clipped": dict(self.proto.codec.clipped),
                "controller_state": self.controller_state}


def _seq(counter: int | None) -> int:
    return -1 if counter is None else int(counter)


class _Once:
    """A value made on first use, then kept (the FMU outputs: read at most once a delivery)."""

    def __init__(self, make):
        self._make = make
        self._value = None

    def __call__(self):
        if self._value is None:
            self._value = self._make()
        return self._value
