"""The controller side of the link: what a controller process needs and nothing more.

A controller announces itself with HEARTBEATs until the plant's first sample arrives, then
answers every sample with exactly one command that carries the sample's `time_usec`
(telemetry first, so in lockstep the plant has it before it steps on). It stops when the
plant's HEARTBEAT says POWEROFF, or when nothing arrives for `idle_timeout` seconds.
"""

from __future__ import annotations

import signal
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from hil.binding import load_binding
from hil.transports.mavlink import codec as mc
from hil.transports.mavlink.udp import Address, UdpLink

StepFn = Callable[[float, dict[str, float]], tuple[dict[str, float], dict[str, float]]]


@dataclass
class Sample:
    t: float
    signals: dict[str, float]


class ControllerEndpoint:
    def __init__(self, link: str, binding: str | Path, idle_timeout: float = 30.0) -> None:
        self.binding = load_binding(binding)
        self.link = UdpLink.connect(Address.parse(link))
        self.codec = mc.MavlinkCodec(mc.PLANT_SYSTEM, mc.CONTROLLER_COMPONENT)
        self.idle_timeout = idle_timeout
        self._last_heartbeat = -1e9  # wall clock, before the first sample
        self._last_heartbeat_t = -1e9  # sample time, after it (deterministic in lockstep)
        self._stop = False
        self.samples_answered = 0
        self._last_answered = -1.0

    def _heartbeat(self) -> None:
        """Announce ourselves every 0.2 s of wall time until the plant's first sample."""
        now = time.monotonic()
        if self.samples_answered == 0 and now - self._last_heartbeat >= 0.2:
            self.link.send(self.codec.encode(mc.heartbeat("", onboard_computer=True,
                                                          booting=True)))
            self._last_heartbeat = now

    def next_sample(self, timeout: float) -> Sample | None:
        """The newest ODOMETRY waiting (older ones are stale in real time), or None."""
        deadline = time.monotonic() + timeout
        newest = None
        while not self._stop:
            self._heartbeat()
            wait = 0.0 if newest is not None else min(0.2, deadline - time.monotonic())
            frame = self.link.recv(max(wait, 0.0))
            if frame is None:
                if newest is not None or time.monotonic() >= deadline:
                    return newest
                continue
            for msg in self.codec.decode(frame):
                kind = msg.get_type()
                if kind == "ODOMETRY":
                    newest = Sample(*mc.state_from_odometry(msg))
                elif kind == "HEARTBEAT" and msg.system_status == mc.mav.MAV_STATE_POWEROFF:
                    self._stop = True
        return None

    def answer(self, sample: Sample, command: dict[str, float],
               telemetry: dict[str, float]) -> None:
        """Telemetry, then the one command for this sample (physical units, by signal name).
        HEARTBEAT goes out at 1 Hz of sample time, so a lockstep log does not depend on the
        wall clock."""
        if sample.t - self._last_heartbeat_t >= 1.0 - 1e-9:
            self.link.send(self.codec.encode(mc.heartbeat("", onboard_computer=True)))
            self._last_heartbeat_t = sample.t
        for name, value in telemetry.items():
            self.link.send(self.codec.encode(mc.named_value(sample.t, name, value)))
        controls = [0.0] * 16
        for name, value in command.items():
            sig = self.binding.actuators[name]
            controls[sig.channel] = sig.to_normalised(value)
        self.link.send(self.codec.encode(mc.actuator_controls(sample.t, controls)))
        self.samples_answered += 1

    def serve(self, step: StepFn) -> int:
        """Answer samples until told to stop; returns the process exit code."""
        signal.signal(signal.SIGTERM, self._on_term)
        try:
            while not self._stop:
                sample = self.next_sample(self.idle_timeout)
                if sample is None:
                    if not self._stop:
                        print(f"controller: no sample for {self.idle_timeout} s, exiting",
                              file=sys.stderr)
                    break
                if sample.t <= self._last_answered:
                    continue  # a duplicate or a reordered older sample: answer each once
                command, telemetry = step(sample.t, sample.signals)
                self.answer(sample, command, telemetry)
                self._last_answered = sample.t
        finally:
            self.link.close()
        return 0

    def _on_term(self, signum, frame) -> None:
        self._stop = True
