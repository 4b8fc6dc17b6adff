"""The plant side of a MAVLink link: samples out, commands and telemetry in.

Frames go through an `ImpairedLink`. What the plant sends is described (message type, seq)
when it is encoded and its fields are read when a copy is logged (in lockstep after the
sample has gone out, off the round trip's path); what the controller sends is described
when it arrives (`peek`), before any impairment touches it. When it is delivered, a copy
whose bytes are still the ones peeked takes the messages decoded then (decoding the same
bytes again can only give the same messages); any other copy (corrupted, or a second copy
of a duplicated frame) is decoded as received, so a corrupted copy fails the receiver's CRC
exactly as it would on a wire.
"""

from __future__ import annotations

import time
from collections.abc import Callable

from hil.binding_types import Binding
from hil.impair import Copy
from hil.impaired_link import ImpairedLink
from hil.link import Frame
from hil.plant_port import Command, Handler, Telemetry
from hil.sample_time import same_sample
from hil.transports.mavlink import codec as mc
from hil.transports.mavlink import fast_codec
from hil.transports.mavlink.ground import REQUESTS, Ground
from hil.transports.mavlink.messages.plant import PlantMessages
from hil.transports.mavlink.messages.section import MessageMap
from hil.transports.mavlink.peers import Identity, PlantPeers

_DEFAULT_ROLES = PlantMessages(MessageMap(), {})
_PEEKED_MAX = 256  # frames peeked and not yet delivered (more only when copies are dropped)
_MSG = "_msg"  # a description's message whose fields are read when its copy is logged


def describe(msg, roles: PlantMessages | None = None, fields: bool = True) -> dict:
    """What the log records of a message, and what the loop matches answers by: the binding's
    message map (`roles`; default ODOMETRY and HIL_ACTUATOR_CONTROLS) says which message
    marks a sample and which answers one. `fields=False`: the message itself instead of its
    fields (`_MSG`), which the port's observer turns into them when the copy is logged."""
    roles = roles or _DEFAULT_ROLES
    meta = {"msg_type": msg.get_type(), "msg_id": msg.get_msgId(), "seq": msg.get_seq()}
    if fields:
        meta["fields"] = mc.log_fields(msg)
    else:
        meta[_MSG] = msg
    if roles.marks_sample(meta["msg_type"]):
        meta["sample_t"], meta["is_sample"] = roles.exact(msg), True
    elif roles.is_command(meta["msg_type"]):
        meta["answers"] = roles.exact(msg)
    return meta


def describe_decoded(msg, roles: PlantMessages) -> dict:
    """`describe(msg, roles)` of a message a decoder built (the controller's frames, as they
    are peeked on the answer's path): the same dict, its header and fields read directly
    (`fast_codec.DECODED_LOG_FIELDS`: the types a parser gives; no getter calls)."""
    h = msg._header
    kind = msg._type
    fast = fast_codec.DECODED_LOG_FIELDS.get(type(msg))
    meta = {"msg_type": kind, "msg_id": h.msgId, "seq": h.seq,
            "fields": mc.log_fields(msg) if fast is None else fast(msg)}
    if roles.marks_sample(kind):
        meta["sample_t"], meta["is_sample"] = roles.exact(msg), True
    elif roles.is_command(kind):
        meta["answers"] = roles.exact(msg)
    return meta


class MavlinkPlantPort:
    def __init__(self, link: ImpairedLink, binding: Binding, peers: PlantPeers | None = None,
                 plant: Identity | None = None, signing_key: bytes | None = None,
                 ground: Callable[[PlantMessages], Ground] | None = None) -> None:
        """`peers`: who may talk to the plant (screened as frames arrive, `link.screen`);
        `plant`: the plant's own identity; `signing_key`: sign every frame sent; `ground`:
        makes the ground-station side (`ground.py`) from the message map."""
        self.link = link
        link.observer = self._fields_then(link.observer)
        self.binding = binding
        me = plant or Identity(mc.PLANT_SYSTEM, mc.PLANT_COMPONENT)
        self.codec = mc.MavlinkCodec(me.system, me.component, signing_key)
        self._peek = mc.MavlinkCodec(me.system, me.component)
        self._peeked: dict[bytes, list] = {}  # frame bytes -> its messages, until delivered
        mm = binding.transport_binding
        self.messages = PlantMessages(mm if isinstance(mm, MessageMap) else MessageMap(),
                                      binding.actuators)
        self.peers = peers or PlantPeers(
            Identity(mc.PLANT_SYSTEM, mc.CONTROLLER_COMPONENT,
                     mc.mav.MAV_TYPE_ONBOARD_CONTROLLER), link, link.inner)
        link.screen = self.peers.screen
        self.ground = ground(self.messages) if ground is not None else None
        self.peers.ground = self.ground

    @property
    def controller_seen(self) -> bool:
        """The controller has announced itself (its HEARTBEAT, with its identity)."""
        return self.peers.controller_seen

    @property
    def receive_errors(self) -> int:
        """Delivered frames the plant's decoder rejected (CRC or length)."""
        return self.codec.receive_errors

    @staticmethod
    def _fields_then(observer: Callable[[str, Copy], None]) -> Callable[[str, Copy], None]:
        """The link's observer, after a description made without its fields gets them.
        Why: the plant's own frames are logged once their fate is decided, in lockstep after
        a sample's datagram has gone out, so reading its fields then keeps it off the round
        trip's path (the controller is computing meanwhile). Every copy of a frame, a
        duplicate's own dict too, holds the message: the same fields as at the send."""
        def observe(direction: str, copy: Copy) -> None:
            meta = copy.meta
            if "fields" not in meta:
                msg = meta.get(_MSG)
                if msg is not None:
                    meta["fields"] = mc.log_fields(msg)
            observer(direction, copy)
        return observe

    def _send(self, msg, t: float) -> None:
        frame = self.codec.encode(msg)
        self.link.send(frame, describe(msg, self.messages, fields=False), t)
        self.peers.tee(frame)  # watchers get the plant's frames as sent, unimpaired

    def send_sample(self, t: float, state: dict[str, float]) -> None:
        """The binding's state messages for the sample at simulation time t (the one that
        marks the sample last)."""
        for msg in self.messages.sample(t, state):
            self._send(msg, t)
        if self.ground is not None:  # ground stations' own streams, to them only
            self.ground.sample(t, self.messages.last, self.peers.active(), self.peers.send_to)

    def send_heartbeat(self, t: float) -> None:
        msg = mc.heartbeat(self.binding.vehicle)
        self._send(msg if self.ground is None else self.ground.heartbeat(msg), t)

    def send_poweroff(self, t: float) -> None:
        """End of run: a HEARTBEAT with POWEROFF, past the impairment (it is not part of the
        experiment, and a dropped one would leave the controller waiting)."""
        msg = mc.heartbeat(self.binding.vehicle)
        msg.system_status = mc.mav.MAV_STATE_POWEROFF
        frame = self.codec.encode(msg)
        self.link.send_direct(frame, describe(msg, fields=False), t)
        self.peers.tee(frame)

    def peek(self, frame: Frame) -> dict:
        """Describe a frame as the controller sent it (the sender's view, for the log)."""
        errors = self._peek.receive_errors
        msgs = self._peek.decode(frame)
        if msgs:
            if len(self._peeked) >= _PEEKED_MAX:  # dropped copies are never delivered
                self._peeked.clear()
            if self._peek.receive_errors == errors:  # else decode again, so they are counted
                self._peeked[frame.data] = msgs
        else:
            return {"msg_type": "UNKNOWN", "msg_id": -1, "seq": -1, "fields": {}}
        meta = describe_decoded(msgs[0], self.messages)
        if meta["msg_type"] == "HEARTBEAT":
            # start-up announcements are paced by the wall clock: control traffic
            meta["control"] = msgs[0].system_status == mc.mav.MAV_STATE_BOOT
        return meta

    def answered(self, metas: list[dict], sample_t: float) -> bool:
        """One command message naming the sample is the whole answer."""
        return any(same_sample(m.get("answers", -1.0), sample_t) for m in metas)

    def accept(self, frames: list[tuple[Frame, float]], send_t: float) -> list[dict]:
        """Hand frames the controller sent at `send_t` to the to_plant impairment."""
        return self.link.accept_all(frames, send_t, self.peek)

    def deliver(self, now: float, handle: Handler) -> int:
        """Decode the copies due by `now` as a receiver would; log each, then hand its
        command or telemetry over at once, so the log order never depends on batching."""
        count = 0
        for copy in self.link.due_to_plant(now):
            count += 1
            copy.meta["deliver_wall"] = time.monotonic()
            msgs = self._peeked.pop(copy.frame.data, None) or self.codec.decode(copy.frame)
            copy.meta["rx_ok"] = bool(msgs)
            self.link.observer("to_plant", copy)
            for msg in msgs:
                item = self._handle(msg)
                if item is not None:
                    handle(item)
        return count

    def _handle(self, msg) -> Command | Telemetry | None:
        g = self.ground
        if g is None:
            return self.messages.handle(msg)
        if msg.get_type() in REQUESTS:  # the controller asks as a ground station would
            g.request(msg, lambda m: self._send(m, self.link.time()), "the controller", True)
            return None
        item = self.messages.handle(msg)
        return g.gate(item) if isinstance(item, Command) else item
