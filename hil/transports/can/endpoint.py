"""The controller side of the CAN link: what a controller process needs and nothing more.

Mirrors `hil.transports.mavlink.endpoint` for the ROV's DBC protocol (docs/can_protocol.md): the
controller
announces itself with CTRL_HEARTBEAT BOOT until the plant's first SYNC, then answers every
SYNC once: telemetry, its reference point, and one command per thruster, each echoing the
SYNC counter (commands last, so the plant has the rest when its answer is complete). The
navigation frames of a period precede their SYNC; the state handed to the controller is
the newest value of each signal when SYNC arrives (a lost NAV frame leaves its signals at
their previous value). Duplicates and older SYNCs are ignored by their sample time (the
8-bit counter wraps every 256 periods, the 40-bit SimTime does not). It stops on
PLANT_HEARTBEAT POWEROFF, on SIGTERM, or when no SYNC arrives for `idle_timeout` seconds.
"""

from __future__ import annotations

import signal
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from hil.transports.can.link import CanLink
from hil.transports.can.session import (
    CTRL_ACTIVE,
    CTRL_BOOT,
    CTRL_STOPPING,
    PLANT_POWEROFF,
    STATUS_FALLBACK,
    SessionProtocol,
    load_session_binding,
)

# step(t, state) -> (thrust set-points by actuator name, telemetry by name); telemetry
# names ref_x, ref_y, ref_z, ref_psi go into the reference frames, the rest into
# CTRL_TELEMETRY (solve_ms, status, iters)
StepFn = Callable[[float, dict[str, float]], tuple[dict[str, float], dict[str, float]]]
REFERENCE_PREFIX = "ref_"


@dataclass
class CanSample:
    """One SYNC and the navigation state known when it arrived."""

    t: float
    counter: int
    signals: dict[str, float]


class CanControllerEndpoint:
    def __init__(self, link: str, binding: str | Path, idle_timeout: float = 30.0,
                 announce_period: float = 0.2) -> None:
        self.session = load_session_binding(binding)
        self.proto = SessionProtocol(self.session)
        self.link = CanLink(link, expected=self.proto.codec.frame_lengths(),
                            bitrate=self.session.can.bitrate, record=False)
        self.idle_timeout = idle_timeout
        self.announce_period = announce_period
        self.state: dict[str, float] = {}
        self.status: dict[str, dict[str, float]] = {}  # newest thruster status by actuator
        self.samples_answered = 0
        self.duplicates = 0
        self.fallbacks = 0
        self._last_answered = -1.0
        self._last_announce = -1e9  # wall clock, before the first SYNC
        self._last_heartbeat_t = -1e9  # sample time, after it (deterministic in lockstep)
        self._hb_counter = 0
        self._stop = False
        self.poweroff = False

    # -- receiving -----------------------------------------------------------------------

    def _announce(self) -> None:
        """CTRL_HEARTBEAT BOOT every `announce_period` of wall time until the first SYNC."""
        now = time.monotonic()
        if self.samples_answered == 0 and now - self._last_announce >= self.announce_period:
            self._heartbeat(CTRL_BOOT, 0.0)
            self._last_announce = now

    def _heartbeat(self, state: int, t: float) -> None:
        self.link.send(self.proto.heartbeat_frame("controller", state, self._hb_counter, t))
        self._hb_counter = (self._hb_counter + 1) % 256

    def next_sample(self, timeout: float) -> CanSample | None:
        """The newest SYNC waiting (older ones are stale in real time), or None."""
        deadline = time.monotonic() + timeout
        newest: CanSample | None = None
        while not self._stop:
            self._announce()
            wait = 0.0 if newest is not None else min(0.2, deadline - time.monotonic())
            frame = self.link.recv(max(wait, 0.0))
            if frame is None:
                if newest is not None or time.monotonic() >= deadline:
                    return newest
                continue
            d = self.proto.decode(frame)
            if d is None:
                continue  # counted in the codec's rejections
            b = self.session.can
            if d.message == b.sync.message:
                t = d.signals[b.sync.time] if b.sync.time else float(self.samples_answered)
                newest = CanSample(t, int(d.signals[b.sync.counter]), dict(self.state))
            elif d.message in self.proto.state_msgs:
                self.state.update(self.proto.state_values(d))
            elif d.message in self.proto.status_msgs:
                self.status[self.proto.status_msgs[d.message]] = d.signals
            elif self.proto.heartbeat_state(d, "plant") == PLANT_POWEROFF:
                self.poweroff = self._stop = True
        return None

    # -- answering -----------------------------------------------------------------------

    def answer(self, sample: CanSample, command: dict[str, float],
               telemetry: dict[str, float]) -> None:
        """Heartbeat (1 Hz of sample time), telemetry, reference, then the six commands."""
        if sample.t - self._last_heartbeat_t >= 1.0 - 1e-9:
            self._heartbeat(CTRL_ACTIVE, sample.t)
            self._last_heartbeat_t = sample.t
        b = self.session.can
        ref = {k: v for k, v in telemetry.items() if k.startswith(REFERENCE_PREFIX)}
        tel = {k: v for k, v in telemetry.items() if not k.startswith(REFERENCE_PREFIX)}
        if b.telemetry is not None:
            self.link.send(self.proto.telemetry_frame(sample.counter, tel))
        if ref and self.session.reference:
            for frame in self.proto.reference_frames(sample.counter, ref):
                self.link.send(frame)
        full = {name: float(command.get(name, 0.0)) for name in b.actuators}
        for frame in self.proto.command_frames(sample.counter, full):
            self.link.send(frame)
        self.samples_answered += 1

    def complete(self, sample: CanSample) -> bool:
        return all(name in sample.signals for name in self.session.can.state)

    def serve(self, step: StepFn) -> int:
        """Answer SYNCs until told to stop; returns the process exit code."""
        signal.signal(signal.SIGTERM, self._on_term)
        try:
            while not self._stop:
                sample = self.next_sample(self.idle_timeout)
                if sample is None:
                    if not self._stop:
                        print(f"controller: no SYNC for {self.idle_timeout} s, exiting",
                              file=sys.stderr)
                    break
                if sample.t <= self._last_answered + 1e-7:
                    self.duplicates += 1
                    continue  # a duplicate or a reordered older SYNC: answer each once
                if self.complete(sample):
                    command, telemetry = step(sample.t, sample.signals)
                else:  # no NAV frame of some signal yet: hold still, say so
                    self.fallbacks += 1
                    command, telemetry = {}, {"solve_ms": 0.0, "status": STATUS_FALLBACK}
                self.answer(sample, command, telemetry)
                self._last_answered = sample.t
        finally:
            try:
                self._heartbeat(CTRL_STOPPING, max(self._last_answered, 0.0))
            except Exception:  # noqa: BLE001 - the bus may be gone; we exit either way
                pass
            self.link.close()
        return 0

    def _on_term(self, signum, frame) -> None:
        self._stop = True
