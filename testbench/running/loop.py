"""The plant loop, in one place for both clocks (as PX4 owns lockstep in one class).

Time comes from an integer step index, t = k h; a sample is taken every `period / step`
steps. Frames go through the impaired link: in lockstep the loop delivers them in simulated
time, one at a time, and after each new sample it waits (on the wall clock) for the
controller's answer, which it then stamps with simulated time; in realtime the loop keeps an
absolute wall-clock schedule and a forwarder thread delivers frames when they are due.
A command is applied when it is delivered, unless a newer sample's command already was.

The loop also counts what a verdict needs to know the controller took part (LoopStats:
commands applied, deaths, stalls), in both clocks alike: a death is an exit it sees or a
kill it scheduled; a stall is no answer within `controller.response_timeout` (in lockstep
the wall-clock wait for an answer, or a scheduled pause longer than that in simulated time;
in realtime wall time since the first unanswered sample). Without a failsafe either ends the
run (LoopAbort): nothing would control the plant.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Protocol

from hil.errors import HilError
from hil.faults import FaultSet
from hil.fmu.plant import FmuPlant
from hil.impair import Copy
from hil.impaired_link import ImpairedLink
from hil.plant_port import Command, PlantPort, Telemetry
from hil.sample_time import same_sample
from testbench.log import schemas as ls
from testbench.running.controller_faults import ComputeDelay, Transition
from testbench.running.failsafe import Failsafe
from testbench.running.progress import ProgressBlock
from testbench.running.recorder import Recorder
from testbench.timing.done import SampleDone
from testbench.timing.host import LoopHost
from testbench.timing.realtime import run_realtime
from testbench.timing.split import StepSplitter

STALE_PERIODS = 50  # an answer later than this many periods is no longer waited for
DRAIN_BATCH = 4  # lockstep: held records written between two polls of the link (~25 us)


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
    apply_at_arrival: bool = False  # cut the plant step where a command arrives
    priority: int = 0  # realtime: SCHED_FIFO level of the loop and controller (0: none)


@dataclass
class LoopStats:
    """What the run got through; the verdict reads `commands`, `controller_deaths` and
    `controller_stalls` beside the log's own record of them."""

    steps: int = 0
    samples: int = 0
    commands: int = 0
    overruns: int = 0
    wall_s: float = 0.0
    sim_s: float = 0.0
    aborted: str = ""
    controller_deaths: int = 0  # exits seen, and scheduled kills
    controller_stalls: int = 0  # answers not in within controller.response_timeout
    failsafe_activations: int = 0
    failsafe_windows: list = field(default_factory=list)  # [on, off or None], sim s
    pending: dict = field(default_factory=dict)  # sample time -> wall send time


class Controller(Protocol):
    """What the loop needs of a controller process (testbench.running.controller_process);
    scheduled controller faults call pause, resume and kill by name."""

    @property
    def pid(self) -> int: ...

    def alive(self) -> bool: ...

    def exit_reason(self) -> str: ...

    def pause(self) -> None: ...

    def resume(self) -> None: ...

    def kill(self) -> None: ...


@dataclass
class LoopParts:
    """What the loop drives besides the plant; all optional but the port."""

    controller: Controller | None = None
    faults: FaultSet | None = None
    parameter_starts: dict = field(default_factory=dict)
    failsafe: Failsafe | None = None
    controller_schedule: list[Transition] = field(default_factory=list)
    compute_delay: ComputeDelay | None = None
    progress: ProgressBlock | None = None  # shared with a supervisor: how far the loop got
    sample_done: SampleDone | None = None  # lockstep: "no command this sample" (send-on-event)


class PlantLoop:
    def __init__(self, plant: FmuPlant, port: PlantPort, link: ImpairedLink,
                 recorder: Recorder, settings: LoopSettings, parts: LoopParts) -> None:
        self.plant, self.port, self.link, self.rec = plant, port, link, recorder
        self.s = settings
        self.p = parts
        self.stats = LoopStats()
        self.n_steps = int(round(settings.duration / settings.step))
        self.every = int(round(settings.period / settings.step))
        self._next_heartbeat, self._last_applied, self._last_applied_wall = 0.0, -1.0, 0.0
        self._newest_delivered = -1.0
        self._owed: Copy | None = None  # newest sample delivered while the controller paused
        self._paused = self._killed = False
        self._answers = 0
        self._nominal: dict = {}  # actuator Signal -> commanded value
        self._schedule = list(parts.controller_schedule)
        self._missed: set[float] = set()
        self._awaited_since: float | None = None  # first sample since the last answer
        self._unanswered_t = 0.0  # its simulated time
        self._stalled = False  # a stall was counted; cleared by the next answer
        self._progress = parts.progress
        self._applies = 0  # commands (or parts) applied, for the splitter's faults
        # lockstep: frames may be waiting outside an answer wait (a late answer, a paused or
        # external controller); False right after a complete answer, until the next sample
        self._strays = True
        regular_step = getattr(plant, "set_regular_step", None)  # a stand-in may lack it
        if regular_step is not None:
            regular_step(settings.step)
        self._split = (StepSplitter(plant, settings.step, self._fault_actuators)
                       if settings.apply_at_arrival else None)

    def t(self, k: int) -> float:
        return k * self.s.step

    def run(self) -> LoopStats:
        wall0 = time.monotonic()
        if self._progress is not None:
            self._progress.loop_t0 = wall0
        self.rec.state(0.0, self.plant.read_state())
        try:
            if self.s.clock == "lockstep":
                self._lockstep()
            else:
                self._realtime()
        except LoopAbort as exc:
            self.stats.aborted = str(exc)
            self.rec.event(self.stats.sim_s, "abort", str(exc), level=ls.LOG_ERROR)
        finally:
            self.stats.wall_s = time.monotonic() - wall0
            if self.p.failsafe is not None:
                self.stats.failsafe_activations = self.p.failsafe.activations
            try:
                if self._paused and self.p.controller is not None:
                    self.p.controller.resume()
                self.link.stop_forwarder()
                self.link.abandon()
                self.port.send_poweroff(self.stats.sim_s)
            finally:  # the records still held (after the poweroff's copy), even if one raised
                self.rec.end_defer()
        return self.stats

    # --- lockstep -------------------------------------------------------------------------

    def _lockstep(self) -> None:
        """Steps in simulated time; records are written in the answer waits (Recorder.defer)."""
        self.rec.defer()
        # looked up once (the plant's share of the critical path); fault sets are fixed
        step, every, link, plant, parts = self.s.step, self.every, self.link, self.plant, self.p
        faults, failsafe, split = bool(parts.faults), parts.failsafe, self._split
        for k in range(self.n_steps):
            t = k * step  # = self.t(k)
            link.sim_now = t
            w0 = time.monotonic()
            if self._schedule:
                self._controller_faults(t)
            if self._owed is not None and not self._paused:
                # resumed: it answers the newest sample queued while it was stopped, before
                # it sees anything newer, so the answer is the same in every run
                owed, self._owed = self._owed, None
                self._await_answer(owed, t)
            if faults:
                self._parameters(t)
            self._take_delivered(t)  # what is due now applies before this step's sample
            if k % every == 0:
                self._check_missed(t)
                self._check_stall(t, t)
                self._sample(t, t)
            if (self._deliver_to_controller(t, wait=True) or self._strays
                    or parts.controller is None):
                self._take_delivered(t)  # an answer, or strays: nothing new otherwise
            if failsafe is not None:  # = self._begin_step(t), its calls only when needed
                self._failsafe(t)
            if faults:
                self._fault_actuators(t, step)
            if split is None:
                plant.do_step(t, step)
            else:
                split.lockstep(LoopHost(self), t, self.t(k + 1))
            self._end_step(k)
            self.rec.step(k, t, (time.monotonic() - w0) * 1e3, False, 0.0)

    def _take_delivered(self, t: float) -> None:
        if self._strays or self.p.controller is None:  # poll only when something can be there
            self.port.accept(self.link.intake(0.0), t)  # strays, e.g. late answers
        self.port.deliver(t, lambda item: self._handle(t, item))

    def _deliver_to_controller(self, t: float, wait: bool) -> bool:
        """One copy at a time, a new sample's answer awaited (PX4 lockstep); True if any."""
        delivered = False
        while (copy := self.link.next_to_controller(t)) is not None:
            delivered = True
            self.link.deliver_one(copy)
            self._strays = True  # until an answer wait below completes
            if not wait or not copy.meta.get("is_sample") or copy.fate == "corrupted":
                continue
            sample_t: float = copy.meta["sample_t"]  # a sample's frame carries its time
            if sample_t <= self._newest_delivered:
                continue
            self._newest_delivered = sample_t
            if self._paused:
                self._owed = copy
            elif not self._stalled and self._answering():
                # a copy on the delay line is scheduled: only dropped copies have no deliver_t
                assert copy.deliver_t is not None
                self._await_answer(copy, copy.deliver_t)
        return delivered

    def _answering(self) -> bool:
        ctl = self.p.controller
        if ctl is None or self._killed:
            return ctl is None  # an external controller is assumed to answer
        if ctl.alive():
            return True
        self._killed = True
        self.stats.controller_deaths += 1
        self.rec.event(self.stats.sim_s, "controller_died", f"controller {ctl.exit_reason()}",
                       level=ls.LOG_ERROR)
        if self.p.failsafe is None:
            raise LoopAbort(f"the controller process ended ({ctl.exit_reason()}) at "
                            f"t = {self.stats.sim_s:.3f} s")
        return False

    def _stall(self, t: float, message: str) -> None:
        """Count a stall once (until the controller answers again); without a failsafe the
        run cannot go on."""
        if self._stalled:
            return
        self._stalled = True
        self.stats.controller_stalls += 1
        self.rec.event(t, "controller_stall", message, level=ls.LOG_ERROR)
        if self.p.failsafe is None:
            raise LoopAbort(message)

    def _check_stall(self, t: float, now: float) -> None:
        """A stall when no answer came for `response_timeout` since the first sample after
        the last answer; `now` is the clock's own time (simulated in lockstep, where the
        wall-clock wait is `_await_answer`'s; wall in realtime)."""
        since = self._awaited_since
        if since is None or self._killed or now - since <= self.s.response_timeout:
            return
        self._stall(t, f"no answer from the controller for {now - since:.3f} s after the "
                    f"sample at t = {self._unanswered_t:.3f} s (controller.response_timeout "
                    f"= {self.s.response_timeout} s)")

    def _await_answer(self, sample: Copy, base_t: float) -> None:
        """Read the controller's frames until the command for `sample`; stamp them all with
        the simulated time the answer leaves the controller (plus any compute delay)."""
        sample_t = sample.meta["sample_t"]
        deadline = time.monotonic() + self.s.response_timeout
        got: list[tuple] = []
        done = self.p.sample_done
        answered, draining = False, True
        while True:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                if not self._answering():
                    break
                self._stall(self.stats.sim_s, f"no command for the sample at t = "
                            f"{sample_t:.3f} s within {self.s.response_timeout} s "
                            "(controller.response_timeout)")
                break  # the failsafe holds the plant; no more waiting until it answers
            # held records go out in batches between polls; then the wait blocks as before
            frames = self.link.intake(0.0 if draining else min(
                remaining, 0.2 if done is None else done.slice(0.2)))
            got += [(f, w, self.port.peek(f)) for f, w in frames]
            if self.port.answered([m for _, _, m in got], sample_t):
                answered = True
                break
            if draining and not frames:  # (a "nothing to send" is read once drained)
                draining = self.rec.drain(DRAIN_BATCH)
                continue
            if done is not None and done.done(sample_t):  # it holds: nothing (more) to come
                got += [(f, w, self.port.peek(f)) for f, w in self.link.intake(0.0)]
                self._held(sample_t, base_t)
                break
            if not draining and not frames and not self._answering():
                break
        self._strays = not answered
        send_t = base_t
        if self.p.compute_delay is not None and got:
            answer_wall = got[-1][1] - sample.meta.get("deliver_wall", got[-1][1])
            send_t += self.p.compute_delay.delay(answer_wall, self._answers)
        self._answers += 1
        for frame, wall, meta in got:
            self.link.accept(frame, send_t, wall, meta)

    def _held(self, sample_t: float, t: float) -> None:
        """The controller sends no command for this sample (send-on-event): the plant holds
        the last one; not a deadline miss, not a stall."""
        key = _match(self.stats.pending, sample_t)
        if key is not None:
            del self.stats.pending[key]
            self._missed.discard(key)
        self._awaited_since, self._stalled = None, False
        self.rec.event(t, "sample_held", f"no command for the sample at {sample_t:.3f} s: "
                       "the plant holds the last one", level=ls.LOG_INFO, sample_t=sample_t)

    # --- realtime -------------------------------------------------------------------------

    def _realtime(self) -> None:
        """Against the wall clock (testbench.timing.realtime: schedule, priority, cuts)."""
        run_realtime(self)

    def _check_missed(self, t: float) -> None:
        """A sample unanswered for a whole period is a deadline miss (said once); it stays
        outstanding, so its command is still applied if it comes before a newer one, for
        up to STALE_PERIODS periods."""
        horizon = t - STALE_PERIODS * self.s.period
        for sample_t in [x for x in self.stats.pending if x < horizon]:
            del self.stats.pending[sample_t]
            self._missed.discard(sample_t)
        for sample_t in self.stats.pending:
            if sample_t <= t - self.s.period + 1e-9 and sample_t not in self._missed:
                self._missed.add(sample_t)
                self.rec.event(t, "deadline_miss", f"no command for the sample at "
                               f"{sample_t:.3f} s within one period", sample_t=sample_t)

    # --- shared ---------------------------------------------------------------------------

    def _controller_faults(self, t: float) -> None:
        ctl = self.p.controller
        while self._schedule and self._schedule[0].t <= t + 1e-9:
            tr = self._schedule.pop(0)
            if ctl is None or self._killed:
                continue
            getattr(ctl, tr.action)()
            self._paused = tr.action == "pause"
            self._killed = tr.action == "kill"
            self.stats.controller_deaths += self._killed  # on purpose, but still a death
            self.rec.event(t, f"controller_{tr.action}", f"controller {tr.action} "
                           f"(scheduled at {tr.t:.3f} s)", pid=ctl.pid)

    def _parameters(self, t: float) -> None:
        faults = self.p.faults
        if not faults:
            return
        changes = faults.parameters(t, self.p.parameter_starts)
        if changes:
            self.plant.set_values(changes)
        for tr in faults.transitions(t):
            self.rec.event(t, tr.kind, tr.message, level=ls.LOG_INFO, details=tr.details)

    def _sample(self, t: float, now: float) -> None:
        """Send a sample; `now` (the clock's own time) starts the stall clock when no
        earlier sample is waiting for an answer and the link will deliver this one (a sample
        lost on the link cannot be answered: that is the link's doing, not a stall)."""
        if t >= self._next_heartbeat - 1e-9:
            self.port.send_heartbeat(t)
            self._next_heartbeat = t + self.s.heartbeat_period
        state = self.plant.read_state()
        if self.p.faults:
            state = self.p.faults.sensors(t, state)
        self.stats.pending[t] = time.monotonic()
        self.port.send_sample(t, state)
        self.stats.samples += 1
        if self._awaited_since is None and self.link.sample_reaches:
            self._awaited_since, self._unanswered_t = now, t

    def _handle(self, t: float, item: Command | Telemetry) -> None:
        if isinstance(item, Telemetry):
            self.rec.telemetry(t, item.sample_t, item.name, item.value)
        else:
            self._awaited_since, self._stalled = None, False  # it answered: not stalled
            self._apply(t, item)

    def _apply(self, t: float, cmd: Command) -> None:
        """Apply a command unless a newer sample's command was applied already. A later part
        of the answer last applied (a transport that carries a command in parts) is applied
        and logged too, unless it repeats what is applied or the failsafe has taken over."""
        bad = [s.name for s, v in cmd.values.items() if not math.isfinite(v)]
        if bad:
            self.rec.event(t, "invalid_command", f"command for sample {cmd.sample_t:.3f} s "
                           f"ignored: {', '.join(bad)} not finite", sample_t=cmd.sample_t)
            return
        if same_sample(cmd.sample_t, self._last_applied):
            fresh = {s: v for s, v in cmd.values.items() if self._nominal.get(s) != v}
            if not fresh or (self.p.failsafe is not None and self.p.failsafe.active):
                self.rec.event(t, "stale_command", f"part of the command for sample "
                               f"{cmd.sample_t:.3f} s ignored: a repeat, or the failsafe "
                               "holds", sample_t=cmd.sample_t)
                return
            self._nominal.update(fresh)
            self._applies += 1
            self.rec.inputs(t, self._last_applied, {s.name: v for s, v in fresh.items()},
                            (time.monotonic() - self._last_applied_wall) * 1e3)
            if not self.p.faults:
                self.plant.set_actuators(fresh)
            return
        key = _match(self.stats.pending, cmd.sample_t)
        if key is None or key <= self._last_applied:
            self.rec.event(t, "stale_command", f"command for sample {cmd.sample_t:.3f} s "
                           "ignored: a newer one was applied, or it answers no sample",
                           sample_t=cmd.sample_t)
            return
        sent_wall = self._last_applied_wall = self.stats.pending.pop(key)
        for older in [s for s in self.stats.pending if s < key]:
            del self.stats.pending[older]
            self._missed.discard(older)
        self._missed.discard(key)
        self._last_applied = key
        self._nominal.update(cmd.values)  # a transport may carry a command in parts
        self._applies += 1
        self.stats.commands += 1
        if self.p.failsafe is not None and self.p.failsafe.command_arrived(t):
            self.stats.failsafe_windows[-1][1] = t
            self.rec.event(t, "failsafe_off", "valid command again: failsafe released",
                           level=ls.LOG_INFO)
        self.rec.inputs(t, key, {s.name: v for s, v in cmd.values.items()},
                        (time.monotonic() - sent_wall) * 1e3)
        if not self.p.faults:
            self.plant.set_actuators(cmd.values)

    def _failsafe(self, t: float) -> None:
        fs = self.p.failsafe
        if fs is None or not fs.due(t):
            return
        self.stats.failsafe_windows.append([t, None])
        self.rec.event(t, "failsafe_on", f"no valid command for {fs.spec.timeout} s: "
                       f"failsafe '{fs.spec.action}'", level=ls.LOG_ERROR,
                       action=fs.spec.action, last_command_t=fs.last_command_t)
        values = fs.values()
        if values is not None:
            by_name = self.plant.binding.actuators
            self._nominal = {by_name[n]: v for n, v in values.items()}
            self.rec.inputs(t, -1.0, values, 0.0, source="failsafe")
            if not self.p.faults:
                self.plant.set_actuators(self._nominal)

    def _step(self, k: int, t: float) -> None:
        self._begin_step(t)
        self.plant.do_step(t, self.s.step)
        self._end_step(k)

    def _begin_step(self, t: float) -> None:
        self._failsafe(t)
        self._fault_actuators(t, self.s.step)

    def _fault_actuators(self, t: float, dt: float) -> None:
        """The actuator faults over the next `dt` of the commanded values, into the FMU."""
        if self.p.faults and self._nominal:
            applied = self.p.faults.actuators(
                t, {s.name: v for s, v in self._nominal.items()}, dt)
            by_name = self.plant.binding.actuators
            self.plant.set_actuators({by_name[n]: v for n, v in applied.items()})
            self.rec.applied(t, applied)

    def _end_step(self, k: int) -> None:
        t_next = (k + 1) * self.s.step  # = self.t(k + 1)
        self.stats.steps = k + 1
        self.stats.sim_s = t_next
        if self._progress is not None:  # stores into shared memory (a supervisor's)
            self._progress.sim_s = t_next
            self._progress.steps = k + 1
            self._progress.commands = self.stats.commands  # the verdict so far, for
            self._progress.deaths = self.stats.controller_deaths  # `hilbench run`'s
            self._progress.stalls = self.stats.controller_stalls  # progress line
        self.rec.state(t_next, self.plant.read_state())


def _match(pending: dict, sample_t: float) -> float | None:
    """The outstanding sample a command names (times travel as integer microseconds)."""
    for key in pending:
        if same_sample(key, sample_t):
            return key
    return None

