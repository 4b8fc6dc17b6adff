"""Who is on a MAVLink link: the controller, ground stations watching, and everyone else.

Why: any local process can send to the plant's port. The plant's side (`PlantPeers`) lets
through only the controller's frames: the controller is whoever sends a HEARTBEAT with the
scenario's controller identity (system, component and MAV_TYPE; by default 1, 191 onboard
computer, MAV_TYPE_ONBOARD_CONTROLLER), and from then on only frames from its address with
its system and component reach the loop. Another peer that sends a HEARTBEAT (a ground
station, any other identity) becomes a watcher: it is sent the plant's own frames as they
are encoded (not through the controller-direction impairment, which is the experiment's),
and whatever else it sends is ignored and counted. Every refused frame is logged with fate
`rejected` (reason `foreign`, `unsigned`, `bad_signature`, `replayed`) and never offered to
the impairment, so a spoofer shifts no impairment draw of the controller's frames.

A controller that restarts (same identity, new address) is learned again once the new address
has announced BOOT (as a controller does until its first sample) for RELEARN_QUIET_S of wall
time and nothing came from the old address meanwhile. Without signing, identity is only what
a frame says, so a process that copies the controller's identity and its BOOT could take over
a controller that has gone quiet: signing (`link.signing_key`) is what closes that.

The controller's side (`ControllerScreen`) accepts frames only from the plant's address
with the plant's identity (system 1, component 1 by default), so a forged ODOMETRY or
POWEROFF from another process reaches nothing.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from pymavlink.dialects.v20 import common as mav

from hil.link import Frame
from hil.transports.mavlink import codec as mc
from hil.transports.mavlink.signing import Verifier

RELEARN_QUIET_S = 1.0  # the controller's old address silent this long: a new one may take over
WATCHER_TIMEOUT_S = 5.0  # a watcher unheard this long is sent nothing more
MAX_REJECTED_LOGGED = 10_000  # refused frames logged one by one; past that, only counted
MAX_SENDERS = 16  # foreign senders named in the stats
HEARTBEAT_ID = mav.MAVLINK_MSG_ID_HEARTBEAT


@dataclass(frozen=True)
class Identity:
    system: int
    component: int
    mav_type: int | None = None  # for the controller: the MAV_TYPE of its HEARTBEAT

    def __str__(self) -> str:
        return f"{self.system}/{self.component}"


def header(data: bytes) -> tuple[int, int, int] | None:
    """(system, component, message id) from a frame's header, or None if it has none."""
    if len(data) >= 10 and data[0] == 0xFD:
        return data[5], data[6], int.from_bytes(data[7:10], "little")
    if len(data) >= 6 and data[0] == 0xFE:
        return data[3], data[4], data[5]
    return None


def msg_name(msg_id: int) -> str:
    cls = mav.mavlink_map.get(msg_id)
    return cls.msgname if cls is not None else "UNKNOWN"


@dataclass
class Watcher:
    identity: Identity
    last_heard: float
    heartbeats: int = 0
    ignored: int = 0
    frames_out: int = 0


class PlantPeers:
    """The plant's peer table: `screen` every frame the link hands in, `tee` what the plant
    sends to the watchers."""

    def __init__(self, controller: Identity, link: Any, inner: Any,
                 verifier: Verifier | None = None,
                 event: Callable[..., None] | None = None) -> None:
        self.controller = controller
        self.link, self.inner = link, inner  # the ImpairedLink and the transport under it
        self.verifier = verifier
        self.event = event
        self.ground: Any = None  # ground.Ground: answers a watcher's requests (set by the port)
        self.address: str | None = None  # the controller's, once learned
        self.relearned = 0
        self.watchers: dict[str, Watcher] = {}
        self.foreign = self.ignored_commands = 0
        self.senders: dict[str, int] = {}
        self._last_heard = 0.0
        self._candidate: tuple[str, float] | None = None  # (address, first BOOT) of a restart
        self._logged = 0
        self._parser = mav.MAVLink(None)
        self._parser.robust_parsing = True

    @property
    def controller_seen(self) -> bool:
        return self.address is not None

    def screen(self, frame: Frame) -> bool:
        """True if the frame is the controller's; else it is counted and logged, and False."""
        src = frame.source or ""
        hdr = header(frame.data)
        if self.verifier is not None:
            why = self.verifier.check(frame.data)
            if why is not None:
                self._reject(frame, hdr, why, f"from {src}")
                return False
        now = time.monotonic()
        ident = (hdr[0], hdr[1]) if hdr else None
        is_controller = ident == (self.controller.system, self.controller.component)
        if src == self.address and is_controller:
            self._last_heard = now
            return True
        if hdr is not None and hdr[2] == HEARTBEAT_ID:
            beat = self._heartbeat(frame)
            if beat is not None and is_controller and beat.type == self.controller.mav_type:
                return self._controller_heartbeat(frame, beat, src, now)
            if beat is not None:
                self._watch(src, Identity(hdr[0], hdr[1], beat.type), now)
                return False
        watcher = self.watchers.get(src)
        if watcher is not None and self.ground is not None \
                and self.ground.from_watcher(frame, src, self.send_to):
            return False  # a ground station's request, answered: not the experiment's
        if watcher is not None:
            watcher.ignored += 1
            self.ignored_commands += 1
        self._reject(frame, hdr, "foreign", self._why_foreign(src, hdr, watcher))
        return False

    def _why_foreign(self, src: str, hdr, watcher: Watcher | None) -> str:
        who = f"{hdr[0]}/{hdr[1]}" if hdr else "no MAVLink header"
        if watcher is not None:
            return f"from {src} ({who}), a watcher: its commands are ignored"
        if self.address is None:
            return f"from {src} ({who}) before the controller ({self.controller}) announced itself"
        return f"from {src} ({who}); the controller is {self.controller} at {self.address}"

    def _heartbeat(self, frame: Frame):
        msgs = mc.parse_datagram(self._parser, frame.data)[0]
        return next((m for m in msgs if m.get_type() == "HEARTBEAT"), None)

    def _controller_heartbeat(self, frame: Frame, beat, src: str, now: float) -> bool:
        """The controller's identity: learn it; or learn it again at a new address that has
        announced BOOT (a restarted controller does, until its first sample) for
        RELEARN_QUIET_S, while nothing came from the old address in that time."""
        if self.address is None:
            self._learn(src, now)
            return True
        booting = beat.system_status == mav.MAV_STATE_BOOT
        cand = self._candidate
        if not booting:
            self._candidate = None
        elif cand is None or cand[0] != src or self._last_heard > cand[1]:
            self._candidate = (src, now)
        elif now - cand[1] >= RELEARN_QUIET_S and now - self._last_heard >= RELEARN_QUIET_S:
            old = self.address
            self._learn(src, now)
            self.relearned += 1
            if self.event is not None:
                self.event(self.link.time(), "controller_relearned",
                           f"controller {self.controller} now at {src} (was {old})",
                           address=src, previous=old)
            return True
        self._reject(frame, header(frame.data), "foreign",
                     f"from {src}: the controller's identity ({self.controller}) while the "
                     f"controller at {self.address} has not gone quiet")
        return False

    def _learn(self, src: str, now: float) -> None:
        self.address, self._last_heard, self._candidate = src, now, None
        self.inner.set_peer(src)
        self.watchers.pop(src, None)

    def _watch(self, src: str, ident: Identity, now: float) -> None:
        if src == self.address:
            return  # another identity behind the controller's address: it already gets all
        w = self.watchers.get(src)
        if w is None:
            if len(self.watchers) >= MAX_SENDERS:
                return
            w = self.watchers[src] = Watcher(ident, now)
        w.identity, w.last_heard = ident, now
        w.heartbeats += 1

    def tee(self, frame: Frame) -> None:
        """Send one of the plant's frames to every watcher still heard from."""
        if not self.watchers:
            return
        for src in self.active():
            self.send_to(frame, src)

    def active(self) -> list[str]:
        """The watchers still heard from (a HEARTBEAT within WATCHER_TIMEOUT_S)."""
        if not self.watchers:
            return []
        now = time.monotonic()
        return [s for s, w in self.watchers.items() if now - w.last_heard <= WATCHER_TIMEOUT_S]

    def send_to(self, frame: Frame, src: str) -> None:
        """One frame to one watcher (a ground station gone away is not the run's problem)."""
        try:
            self.inner.send_to(frame, src)
        except Exception:  # noqa: BLE001
            return
        w = self.watchers.get(src)
        if w is not None:
            w.frames_out += 1

    def _reject(self, frame: Frame, hdr, kind: str, detail: str) -> None:
        if kind == "foreign":
            self.foreign += 1
        src = frame.source or "?"
        if src in self.senders or len(self.senders) < MAX_SENDERS:
            self.senders[src] = self.senders.get(src, 0) + 1
        if self._logged >= MAX_REJECTED_LOGGED:
            return
        self._logged += 1
        from hil.impair import Copy

        meta: dict[str, Any] = {"msg_type": msg_name(hdr[2]) if hdr else "UNKNOWN",
                "msg_id": hdr[2] if hdr else -1, "seq": -1, "fields": {}}
        self.link.observer("to_plant", Copy(frame, self.link.time(), None, "rejected", -1,
                                            reason=f"{kind}: {detail}",
                                            send_wall=time.monotonic(), meta=meta))

    def stats(self) -> dict:
        c = self.controller
        out: dict[str, Any] = {
            "controller": {"system": c.system, "component": c.component, "type": c.mav_type,
                           "address": self.address, "relearned": self.relearned},
            "watchers": {src: {"system": w.identity.system, "component": w.identity.component,
                               "type": w.identity.mav_type, "heartbeats": w.heartbeats,
                               "ignored_commands": w.ignored, "frames_sent": w.frames_out}
                         for src, w in self.watchers.items()},
            "foreign": self.foreign, "ignored_commands": self.ignored_commands,
            "refused_by_sender": dict(self.senders)}
        if self.ground is not None and (self.ground.counts or self.ground.opts.require_armed):
            out["ground"] = self.ground.stats()
        if self.verifier is not None:
            out["signing"] = {"enabled": True, **self.verifier.counts}
        return out


class ControllerScreen:
    """The controller's side: the plant's frames only (its address, its identity, its
    signature); counts what it refused, for the controller's log."""

    def __init__(self, plant: Identity, link: Any, verifier: Verifier | None = None) -> None:
        self.plant = plant
        self.link = link
        self.verifier = verifier
        self.counts = {"foreign": 0, "unsigned": 0, "bad_signature": 0, "replayed": 0}
        self._peer = getattr(link, "peer_source", None)  # a controller's end never changes it
        self._plant = (plant.system, plant.component)

    def messages(self, frame: Frame, decode: Callable[[Frame], list]) -> list:
        """The plant's messages in `frame`; nothing from anyone else."""
        peer = self._peer
        if peer is not None and frame.source != peer and frame.source is not None:
            self.counts["foreign"] += 1
            return []
        if self.verifier is not None:
            why = self.verifier.check(frame.data)
            if why is not None:
                self.counts[why] += 1
                return []
        msgs = decode(frame)
        plant = self._plant
        if len(msgs) == 1:  # the usual datagram: one message
            m = msgs[0]
            if (m.get_srcSystem(), m.get_srcComponent()) == plant:
                return msgs
            self.counts["foreign"] += 1
            return []
        if all((m.get_srcSystem(), m.get_srcComponent()) == plant for m in msgs):
            return msgs
        mine = [m for m in msgs if (m.get_srcSystem(), m.get_srcComponent()) == plant]
        self.counts["foreign"] += len(msgs) - len(mine)
        return mine

    def report(self) -> None:
        """One line on stderr (the controller's log) if anything was refused."""
        refused = {k: v for k, v in self.counts.items() if v}
        if refused:
            print("controller: refused frames not from the plant "
                  f"({self.plant} at {getattr(self.link, 'peer_source', None) or 'its link'}): "
                  + ", ".join(f"{k} {v}" for k, v in refused.items()), file=sys.stderr)
