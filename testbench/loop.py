"""The plant loop, in one place for both clocks (as PX4 owns lockstep in one class).

Time comes from an integer step index, t = k h; a sample is taken every `period / step`
steps; each sample is answered by one command that names it. In lockstep the loop waits for
that command before stepping on; in realtime it keeps an absolute wall-clock schedule and
applies whatever command has arrived at each step.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

from hil.errors import HilError
from hil.plant import FmuPlant
from hil.plant_port import Command, MavlinkPlantPort, Telemetry
from testbench.recorder import Recorder

SPIN_S = 0.0003  # the last part of each wait is a spin: sleep wakes up too late otherwise


class LoopAbort(HilError):
    """The run cannot go on (controller silent or dead); the reason goes into the result."""


@dataclass
class LoopSettings:
    step: float
    period: float
    duration: float
    clock: str
    response_timeout: float
    heartbeat_period: float = 1.0
    realtime_factor: float = 1.0


@dataclass
class LoopStats:
    steps: int = 0
    samples: int = 0
    commands: int = 0
    overruns: int = 0
    wall_s: float = 0.0
    sim_s: float = 0.0
    aborted: str = ""
    pending: dict = field(default_factory=dict)  # sample time -> wall send time


class PlantLoop:
    def __init__(self, plant: FmuPlant, port: MavlinkPlantPort, recorder: Recorder,
                 settings: LoopSettings, controller_alive=lambda: True) -> None:
        self.plant = plant
        self.port = port
        self.rec = recorder
        self.s = settings
        self.alive = controller_alive
        self.stats = LoopStats()
        self.n_steps = int(round(settings.duration / settings.step))
        self.every = int(round(settings.period / settings.step))
        self._next_heartbeat = 0.0
        self._last_applied = -1.0

    def t(self, k: int) -> float:
        return k * self.s.step

    def run(self) -> LoopStats:
        wall0 = time.monotonic()
        self.rec.state(0.0, self.plant.read_state())
        try:
            if self.s.clock == "lockstep":
                self._lockstep()
            else:
                self._realtime()
        except LoopAbort as exc:
            self.stats.aborted = str(exc)
            self.rec.event(self.stats.sim_s, "abort", str(exc))
        finally:
            self.stats.wall_s = time.monotonic() - wall0
            self.port.send_heartbeat(self.stats.sim_s, poweroff=True)
        return self.stats

    # --- lockstep -------------------------------------------------------------------------

    def _lockstep(self) -> None:
        for k in range(self.n_steps):
            t = self.t(k)
            w0 = time.monotonic()
            if k % self.every == 0:
                self._sample(t)
                self._await_command(t)
            self._step(k, t)
            self.rec.step(k, t, (time.monotonic() - w0) * 1e3, False, 0.0)

    def _await_command(self, t: float) -> None:
        deadline = time.monotonic() + self.s.response_timeout
        while t in self.stats.pending:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                raise LoopAbort(f"no command for the sample at t = {t:.3f} s within "
                                f"{self.s.response_timeout} s (controller.response_timeout)")
            self._receive(t, min(remaining, 0.5))
            if t in self.stats.pending and not self.alive():
                raise LoopAbort(f"the controller process ended before answering t = {t:.3f} s")

    # --- realtime -------------------------------------------------------------------------

    def _realtime(self) -> None:
        tick = self.s.step / self.s.realtime_factor
        start = time.monotonic() + 0.01
        for k in range(self.n_steps):
            deadline = start + k * tick
            _wait_until(deadline)
            begin = time.monotonic()
            t = self.t(k)
            self._receive(t, 0.0)
            if k % self.every == 0:
                self._check_missed(t)
                self._sample(t)
            self._step(k, t)
            end = time.monotonic()
            overrun = end > deadline + tick
            self.stats.overruns += overrun
            self.rec.step(k, t, (end - begin) * 1e3, overrun, (begin - deadline) * 1e3)
            if k % self.every == 0 and not self.alive():
                raise LoopAbort(f"the controller process ended at t = {t:.3f} s")

    def _check_missed(self, t: float) -> None:
        """A sample still unanswered when the next one is due is a deadline miss."""
        for sample_t in [s for s in self.stats.pending if s < t - 1e-9]:
            del self.stats.pending[sample_t]
            self.rec.event(t, "deadline_miss", f"no command for the sample at {sample_t:.3f} s "
                           f"within one period", sample_t=sample_t)

    # --- shared ---------------------------------------------------------------------------

    def _sample(self, t: float) -> None:
        if t >= self._next_heartbeat - 1e-9:
            self.port.send_heartbeat(t)
            self._next_heartbeat = t + self.s.heartbeat_period
        wall = self.port.send_sample(t, self.plant.read_state())
        self.stats.pending[t] = wall
        self.stats.samples += 1

    def _receive(self, t: float, timeout: float) -> None:
        self.port.receive(t, timeout, lambda item: self._handle(t, item))

    def _handle(self, t: float, item: Command | Telemetry) -> None:
        if isinstance(item, Telemetry):
            self.rec.telemetry(t, item.sample_t, item.name, item.value)
        else:
            self._apply(t, item)

    def _apply(self, t: float, cmd: Command) -> None:
        """Apply a command that answers an outstanding sample; late or stale ones are logged."""
        key = _match(self.stats.pending, cmd.sample_t)
        if key is None or key <= self._last_applied:
            self.rec.event(t, "stale_command", f"command for sample {cmd.sample_t:.3f} s "
                           "ignored: not an outstanding sample", sample_t=cmd.sample_t)
            return
        sent_wall = self.stats.pending.pop(key)
        for older in [s for s in self.stats.pending if s < key]:
            del self.stats.pending[older]
        self._last_applied = key
        self.plant.set_actuators(cmd.values)
        self.stats.commands += 1
        self.rec.inputs(t, key, {s.name: v for s, v in cmd.values.items()},
                        (time.monotonic() - sent_wall) * 1e3)

    def _step(self, k: int, t: float) -> None:
        self.plant.do_step(t, self.s.step)
        t_next = self.t(k + 1)
        self.stats.steps = k + 1
        self.stats.sim_s = t_next
        self.rec.state(t_next, self.plant.read_state())


def _match(pending: dict, sample_t: float) -> float | None:
    """The outstanding sample a command names (times travel as integer microseconds)."""
    for key in pending:
        if abs(key - sample_t) < 5e-7:
            return key
    return None


def _wait_until(deadline: float) -> None:
    """Sleep, then spin the last SPIN_S: an absolute schedule, so no drift accumulates."""
    remaining = deadline - time.monotonic()
    if remaining > SPIN_S:
        time.sleep(remaining - SPIN_S)
    while time.monotonic() < deadline:
        pass
