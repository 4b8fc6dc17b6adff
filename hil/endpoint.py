"""The controller side of any transport: one serve loop, whatever carries the frames.

A controller announces itself (BOOT) every `announce_period` of wall time until the plant's
first sample arrives (one started by the testbench: once, then every TESTBENCH_ANNOUNCE_S,
see there), then answers every sample newer than any it has answered, exactly
once (a duplicate or a reordered older sample is skipped), with a heartbeat at 1 Hz of
*sample* time so a lockstep log does not depend on the wall clock. It stops when the plant
says POWEROFF, on SIGTERM, when the testbench that started it is gone (EOF on the lifeline
pipe named by HILBENCH_LIFELINE_FD, checked every 0.1 s), or when no sample arrives
for `idle_timeout` seconds, and says goodbye where its transport has a word for it. The
lifeline, not a shorter idle timeout, is what ends a controller whose plant is gone: a live
plant may send nothing for a long time (a scheduled link outage, a slow lockstep step), and
only the testbench's death is proof that it will not come back. A transport implements
only the hooks: `_on_frame` (decode), `_announce`, `_heartbeat`, `_send_answer` and `_goodbye`.

A step with a `prepare()` method (an RTI's preparation phase) has it called right after each
answer, in the time the controller would wait for the next sample, and only when no frame is
already waiting on a link that can tell (one with `fileno()`): the next sample's datagram
must not queue behind work it does not need.
"""

from __future__ import annotations

import os
import select
import signal
import stat
import struct
import sys
import time
from abc import ABC, abstractmethod
from collections.abc import Callable
from typing import Any

from hil.link import Link
from hil.sample_time import newer_sample

# step(t, state by signal name) -> (command by actuator name, telemetry by name); a command
# of None: nothing to send this sample (send-on-event), the plant holds the last one
StepFn = Callable[[float, dict[str, float]],
                  tuple[dict[str, float] | None, dict[str, float]]]

LIFELINE_ENV = "HILBENCH_LIFELINE_FD"  # read end of a pipe the testbench holds open
# lockstep: write end of a pipe for "no command this sample" (testbench/timing/done.py)
SAMPLE_DONE_ENV = "HILBENCH_SAMPLE_DONE_FD"
# a pipe whose EOF (or a byte) lets the endpoint say BOOT: a controller started before the
# plant was ready (testbench/running/controller_process.py, `gated`) waits on it
START_ENV = "HILBENCH_START_FD"
LIFELINE_CHECK_S = 0.1
# A controller the testbench started (it has a lifeline) may say BOOT only once the plant's
# socket or bus is open, so its first BOOT arrives. Repeating it every 0.2 s of wall time
# made a lockstep log depend on the machine: a plant slow from BOOT to its first sample (a
# loaded machine, a slow FMU set-up) got more BOOTs, and every later frame of the controller
# another sequence number. It is repeated only this rarely, should one be lost all the same.
TESTBENCH_ANNOUNCE_S = 5.0


def lifeline_fd() -> int | None:
    """The lifeline pipe the testbench passed, or None (started by hand, or the variable was
    inherited by something it does not name a pipe in)."""
    raw = os.environ.get(LIFELINE_ENV, "")
    try:
        fd = int(raw)
        return fd if stat.S_ISFIFO(os.fstat(fd).st_mode) else None
    except (ValueError, OSError):
        return None


def _fd_from(env: str) -> int | None:
    """A pipe's file descriptor named by an environment variable, or None."""
    try:
        fd = int(os.environ.get(env, ""))
        return fd if stat.S_ISFIFO(os.fstat(fd).st_mode) else None
    except (ValueError, OSError):
        return None


def lifeline_cut(fd: int | None) -> bool:
    """True once every write end is closed: the testbench exited or was killed (nobody ever
    writes to it, so readable means EOF)."""
    if fd is None:
        return False
    try:
        return bool(select.select([fd], [], [], 0)[0])
    except (OSError, ValueError):
        return True


class ControllerEndpoint(ABC):
    """Base of the MAVLink and CAN endpoints; a sample is any object with `t` and `signals`."""

    what = "sample"  # what the transport calls a sample, for the idle message

    def __init__(self, link: Link, idle_timeout: float = 30.0,
                 announce_period: float = 0.2) -> None:
        self.link = link
        self.idle_timeout = idle_timeout
        self._lifeline = lifeline_fd()
        self.announce_period = (announce_period if self._lifeline is None
                                else max(announce_period, TESTBENCH_ANNOUNCE_S))
        self.samples_answered = 0
        self.duplicates = 0
        self.poweroff = False
        self._stop = False
        self._last_answered = -1.0
        self._last_announce = -1e9  # wall clock, before the first sample
        self._last_heartbeat_t = -1e9  # sample time, after it
        self._done_fd = _fd_from(SAMPLE_DONE_ENV)
        if self._done_fd is not None:
            os.set_blocking(self._done_fd, False)
        self._lifeline_checked = -1e9
        self.testbench_gone = False

    # -- what a transport implements --------------------------------------------------

    @abstractmethod
    def _on_frame(self, frame: Any) -> Any | None:
        """Decode one frame: return a new sample, or None (state, status, or noise). A
        POWEROFF from the plant calls `_plant_poweroff()`."""

    @abstractmethod
    def _announce(self) -> None:
        """Say BOOT: the controller is up and waits for its first sample."""

    @abstractmethod
    def _heartbeat(self, t: float) -> None:
        """Say ACTIVE at sample time t."""

    @abstractmethod
    def _send_answer(self, sample: Any, command: dict[str, float],
                     telemetry: dict[str, float]) -> None:
        """Telemetry first, the command last: the command completes the answer."""

    def _goodbye(self) -> None:
        """Say the controller is stopping (where the transport has a word for it)."""
        return None

    def _compute(self, step: StepFn,
                 sample: Any) -> tuple[dict[str, float] | None, dict[str, float]]:
        """The step's answer to a sample; a transport may answer incomplete state itself."""
        return step(sample.t, sample.signals)

    # -- the loop ---------------------------------------------------------------------

    def _plant_poweroff(self) -> None:
        self.poweroff = self._stop = True

    def _testbench_left(self) -> bool:
        """Look at the lifeline at most every LIFELINE_CHECK_S (frames from others on a
        shared bus must not hide that the testbench is gone)."""
        if self._lifeline is None:  # started by hand: no clock read per frame
            return False
        now = time.monotonic()
        if now - self._lifeline_checked < LIFELINE_CHECK_S:
            return False
        self._lifeline_checked = now
        if lifeline_cut(self._lifeline):
            self.testbench_gone = self._stop = True
        return self.testbench_gone

    def _maybe_announce(self) -> None:
        if self.samples_answered:  # announced until the first answer only
            return
        now = time.monotonic()
        if now - self._last_announce >= self.announce_period:
            self._announce()
            self._last_announce = now

    def next_sample(self, timeout: float) -> Any | None:
        """The newest sample waiting (older ones are stale in real time), or None."""
        deadline = time.monotonic() + timeout
        newest = None
        while not self._stop:
            self._maybe_announce()
            if self._testbench_left():
                return None
            wait = 0.0 if newest is not None else min(0.2, deadline - time.monotonic())
            frame = self.link.recv(max(wait, 0.0))
            if frame is None:
                if newest is not None or time.monotonic() >= deadline:
                    return newest
                continue
            sample = self._on_frame(frame)
            if sample is not None:
                newest = sample
        return None

    def answer(self, sample: Any, command: dict[str, float],
               telemetry: dict[str, float]) -> None:
        """Heartbeat (1 Hz of sample time), then the transport's answer to this sample."""
        if sample.t - self._last_heartbeat_t >= 1.0 - 1e-9:
            self._heartbeat(sample.t)
            self._last_heartbeat_t = sample.t
        self._send_answer(sample, command, telemetry)
        self.samples_answered += 1

    def hold(self, sample: Any) -> None:
        """Nothing to send for this sample: the heartbeat when due and, in lockstep, the
        sample-done marker (8 bytes on a pipe, not on the link)."""
        if sample.t - self._last_heartbeat_t >= 1.0 - 1e-9:
            self._heartbeat(sample.t)
            self._last_heartbeat_t = sample.t
        if self._done_fd is not None:
            flush = getattr(self.link, "flush", None)
            if flush is not None:  # what this sample sent is out before the marker says so
                flush()
            try:  # non-blocking: a full pipe (a loop not waiting) drops a marker, never hangs
                os.write(self._done_fd, struct.pack("<d", sample.t))
            except BlockingIOError:
                pass
            except OSError:
                self._done_fd = None  # the testbench is gone: the lifeline will say so
        self.samples_answered += 1

    def _idle_now(self) -> bool:
        """No frame waiting (a link without `fileno()` cannot tell: then never idle)."""
        fileno = getattr(self.link, "fileno", None)
        if fileno is None:
            return False
        try:
            return not select.select([fileno()], [], [], 0)[0]
        except (OSError, ValueError):
            return False

    def serve(self, step: StepFn) -> int:
        """Answer samples until told to stop; returns the process exit code."""
        signal.signal(signal.SIGTERM, self._on_term)
        prepare: Callable[[], None] | None = getattr(step, "prepare", None)
        try:
            self._await_start()
            while not self._stop:
                sample = self.next_sample(self.idle_timeout)
                if sample is None:
                    self._say_why()
                    break
                if not newer_sample(sample.t, self._last_answered):
                    self.duplicates += 1
                    continue  # a duplicate or a reordered older sample: answer each once
                command, telemetry = self._compute(step, sample)
                if command is None:
                    self.hold(sample)
                else:
                    self.answer(sample, command, telemetry)
                self._last_answered = sample.t
                if prepare is not None and self._idle_now():
                    prepare()  # the next sample's preparation, after this one's answer
        finally:
            try:
                self._goodbye()
            except Exception:  # noqa: BLE001 - the link may be gone; we exit either way
                pass
            self.link.close()
        return 0

    def _await_start(self) -> None:
        """Started early by the testbench (START_ENV names a pipe): wait until it says go
        (EOF: it closed the pipe, or is gone, which the lifeline then tells), or SIGTERM."""
        fd = _fd_from(START_ENV)
        os.environ.pop(START_ENV, None)  # used once: a later serve() or child must not
        if fd is None:
            return
        try:
            while not self._stop and not select.select([fd], [], [], LIFELINE_CHECK_S)[0]:
                pass
        except (OSError, ValueError):
            pass
        finally:
            os.close(fd)

    def _say_why(self) -> None:
        if self.testbench_gone:
            print("controller: the testbench is gone (lifeline closed), exiting",
                  file=sys.stderr)
        elif not self._stop:
            print(f"controller: no {self.what} for {self.idle_timeout} s, exiting",
                  file=sys.stderr)

    def _on_term(self, signum: int, frame: object) -> None:
        self._stop = True
