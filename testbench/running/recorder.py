"""What the loop tells the log, in the log's own terms (topics and schemas of log_schemas).

`hold` / `release`: while a realtime command is being applied, the records it causes (the
copies and telemetry before it, the command itself) are kept in memory with the wall time
they happened at and written after it, so encoding and writing them is not part of the
time from reading the answer to applying it (the records and their `wall_s` are the same).

`defer` / `drain`: in lockstep the plant and the controller take turns, so the plant's core
is idle while the controller computes. A deferring recorder keeps the loop thread's records
(and the Foxglove views' work) the same way, in one queue in the order they were made; the
loop writes them in small batches while it waits for an answer (`drain`), so only what the
next sample needs is on its critical path. The queue is bounded (`HELD_MAX`: beyond it the
oldest are written at once) so a killed run loses at most that many records more than the
open chunk it loses anyway; `release` writes the rest and stops deferring. Once the queue
is empty, the wait's spare time goes to `idle` (the run's metrics decoding what was
written: `testbench.results.handover.MessageTap.advance`), in batches as small.
"""

from __future__ import annotations

import threading
import time
from binascii import b2a_base64
from collections import deque
from collections.abc import Callable
from typing import Any

from hil.impair import Copy
from testbench.log import schemas as ls
from testbench.log.writer import RunLogWriter

HELD_MAX = 1024  # deferred records kept at most (about ten samples of Case 1)
# lockstep steps with no answer wait (controller paused, killed, stalled under a failsafe):
# beyond IDLE_FROM held, each step's end writes IDLE_BATCH, more than one step makes, so
# the queue stays there instead of filling to HELD_MAX and being written at once in a step
IDLE_FROM, IDLE_BATCH = 256, 16
IDLE_WORK = 8  # messages `idle` is given per drain call once the queue is empty (~20 us)
Held = tuple[Callable[..., None], tuple, float]


class Recorder:
    """Thin adapter: one method per kind of record, each one MCAP message."""

    fox: Any = None  # testbench.foxglove views of the run: handed states, inputs, telemetry
    # work for an answer wait with nothing held (lockstep): called with IDLE_WORK, True while
    # it has more to do
    idle: Callable[[int], bool] | None = None

    def __init__(self, writer: RunLogWriter, link_name: str, wall_t0: float) -> None:
        self.w = writer
        self.link = link_name
        self.wall_t0 = wall_t0
        self._applied: int | None = None
        self._held: deque[Held] | None = None
        self._holder = 0  # the thread whose records are held (others write at once)
        self._deferring = False  # lockstep: held until drained (`defer`), not one release
        self._ch = {topic: writer.channel(topic, name, fn())
                    for topic, (name, fn) in ls.STANDARD_TOPICS.items()}
        self._link_ch: dict[str, int] = {}  # direction -> channel of its link topic
        for direction in ls.DIRECTIONS:
            topic = ls.link_topic(link_name, direction)
            self._ch[topic] = self._link_ch[direction] = writer.channel(
                topic, ls.SCHEMA_LINK_FRAME, ls.link_frame_schema())
        # the channels each record goes to, looked up once (a record per frame and step)
        self._state_ch = self._ch[ls.TOPIC_PLANT_STATE]
        self._inputs_ch = self._ch[ls.TOPIC_PLANT_INPUTS]
        self._telemetry_ch = self._ch[ls.TOPIC_CONTROLLER_TELEMETRY]
        self._step_ch = self._ch[ls.TOPIC_STEP_TIMING]

    def _wall(self) -> float:
        return time.monotonic() - self.wall_t0

    def hold(self) -> None:
        """Keep this thread's records until `release` (see the module doc); while
        deferring, they are held already."""
        if not self._deferring:
            self._held, self._holder = deque(), threading.get_ident()

    def release(self) -> None:
        """Write the held records, in order, each with the wall time it was made at (while
        deferring: only `end_defer` does)."""
        if self._deferring:
            return
        if self._held:
            self._write_held(len(self._held))
        self._held = None

    def defer(self) -> None:
        """Hold this thread's records until drained (lockstep; see the module doc)."""
        self.hold()
        self._deferring = True

    def end_defer(self) -> None:
        """Write every deferred record and write at once from now on (again: nothing; after
        an interrupted one: the rest)."""
        self._deferring = False
        self.release()

    @property
    def pending(self) -> int:
        """Records held, not yet written."""
        held = self._held
        return 0 if held is None else len(held)

    def drain(self, n: int) -> bool:
        """Write up to `n` of the oldest held records; True if some are left. Once none
        are, a chunk flush that is due happens now (in the answer wait, not in a write on
        the critical path), then `idle`'s work: True while it has more."""
        held = self._held
        if held:
            self._write_held(n)
            if held:
                return True
        if self.w.flush_due():
            self.w.flush()
        idle = self.idle
        return idle is not None and self._deferring and idle(IDLE_WORK)

    def _write_held(self, n: int) -> None:
        """Write up to `n` of the oldest held records. Each leaves the queue only once it is
        written, and a stop signal waits while this runs (`interrupt._in_writer` knows this
        frame): an interrupted run loses no record, nor half a view, and a later
        `end_defer` writes the rest."""
        held = self._held
        assert held is not None
        for _ in range(min(n, len(held))):
            write, args, wall = held[0]
            write(*args, wall)
            held.popleft()

    def _keep(self, item: Held) -> None:
        """Hold one record; beyond HELD_MAX the oldest are written now (crash safety)."""
        held = self._held
        assert held is not None
        held.append(item)
        if len(held) > HELD_MAX:
            self.drain(len(held) - HELD_MAX // 2)

    def _write(self, channel: int, t: float, msg: dict) -> None:
        """A record made for this call (`write_fresh` adds its `wall_s` to it)."""
        if self._held is not None and threading.get_ident() == self._holder:
            self._keep((self.w.write_fresh, (channel, t, msg), self.w.wall_now()))
        else:
            self.w.write_fresh(channel, t, msg)

    def state(self, t: float, signals: dict[str, float]) -> None:
        """A plant state (each step: held as one item with its Foxglove view's turn)."""
        if self._held is not None and threading.get_ident() == self._holder:
            self._keep((self._state, (t, signals), self.w.wall_now()))
        else:
            self._state(t, signals, None)

    def _state(self, t: float, signals: dict[str, float], wall: float | None) -> None:
        self.w.write_fresh(self._state_ch, t, {"t": t, "signals": signals}, wall)
        if self.fox is not None:
            if wall is None:
                self.fox.state(t, signals)
            else:
                self._view_at(self.fox.state, t, signals, wall)

    def inputs(self, t: float, sample_t: float, signals: dict[str, float],
               latency_wall_ms: float, source: str = "controller") -> None:
        """A command as applied (before actuator faults): from the controller, answering
        `sample_t`, or from the failsafe."""
        self._write(self._inputs_ch, t,
                    {"t": t, "sample_t": sample_t, "signals": signals,
                     "latency_wall_ms": latency_wall_ms, "source": source})
        if self.fox is not None:
            self._view(self.fox.inputs, signals)

    def applied(self, t: float, signals: dict[str, float]) -> None:
        """What the FMU's inputs are set to each step when actuator faults change them."""
        if self._applied is None:
            self._applied = self.w.channel(ls.TOPIC_PLANT_APPLIED, ls.SCHEMA_PLANT_INPUTS,
                                           ls.plant_inputs_schema())
        self._write(self._applied, t, {"t": t, "signals": signals})

    def copy(self, direction: str, c: Copy) -> None:
        """One copy of a frame and its fate, logged when the fate is decided (held: the
        message is also built later, from the copy as it is now)."""
        if self._held is not None and threading.get_ident() == self._holder:
            self._keep((self._copy, (direction, c), self.w.wall_now()))
        else:
            self._copy(direction, c, None)

    def _copy(self, direction: str, c: Copy, wall_s: float | None) -> None:
        m = c.meta
        deliver_wall = m.get("deliver_wall")
        msg = {"link": self.link, "direction": direction, "msg_type": m.get("msg_type", ""),
               "msg_id": m.get("msg_id", -1), "seq": m.get("seq", -1), "fate": c.fate,
               "reason": c.reason, "frame_id": c.frame_id, "copy": c.copy,
               "send_t": c.send_t, "deliver_t": c.deliver_t,
               "send_wall_s": c.send_wall - self.wall_t0,
               "deliver_wall_s": None if deliver_wall is None else deliver_wall - self.wall_t0,
               "raw": b2a_base64(c.frame.data, newline=False).decode(),
               "fields": m.get("fields", {})}
        if "rx_ok" in m:
            msg["rx_ok"] = m["rx_ok"]
        if "ignored" in m:  # the receiver's verdict on a delivered copy (the audit reads it)
            msg["ignored"] = m["ignored"]
        if m.get("is_sample"):  # what the port knows, so readers need no message names
            msg["sample_t"] = m["sample_t"]
        if "answers" in m:
            msg["answers"] = m["answers"]
        t = c.deliver_t if c.deliver_t is not None else c.send_t
        self.w.write_fresh(self._link_ch[direction], t, msg, wall_s)

    def telemetry(self, t: float, sample_t: float, name: str, value: float) -> None:
        self._write(self._telemetry_ch, t,
                    {"t": t, "sample_t": sample_t, "name": name, "value": value})
        if self.fox is not None:
            self._view(self.fox.telemetry, name, value)

    def step(self, k: int, t: float, step_wall_ms: float, overrun: bool,
             lateness_ms: float) -> None:
        """A step's timing (held as its values: the message is made when written)."""
        args = (k, t, step_wall_ms, overrun, lateness_ms)
        held = self._held
        if held is not None and threading.get_ident() == self._holder:
            self._keep((self._step, args, self.w.wall_now()))
            if self._deferring and len(held) > IDLE_FROM:  # no answer wait drains them:
                self._write_held(IDLE_BATCH)  # a few at each step's end, outside its timing
        else:
            self._step(*args, None)

    def _step(self, k: int, t: float, step_wall_ms: float, overrun: bool,
              lateness_ms: float, wall: float | None) -> None:
        self.w.write_fresh(self._step_ch, t,
                           {"k": k, "t": t, "step_wall_ms": step_wall_ms, "overrun": overrun,
                            "lateness_ms": lateness_ms}, wall)

    def event(self, t: float, kind: str, message: str, level: int = ls.LOG_WARNING,
              details: dict | None = None, **more) -> None:
        msg = ls.event_message(t, level, message, "testbench", kind,
                               {**(details or {}), **more}, wall_s=self._wall())
        channel = self._ch[ls.TOPIC_EVENTS]  # its own wall_s: through `write`
        if self._held is not None and threading.get_ident() == self._holder:
            self._keep((self.w.write, (channel, t, msg), self.w.wall_now()))
        else:
            self.w.write(channel, t, msg)

    def _view(self, handle: Callable[..., None], *args: Any) -> None:
        """Hand a record to the Foxglove views; held with the others (their conversions
        are off the critical path too) and written with the wall time it was made at."""
        if self._held is not None and threading.get_ident() == self._holder:
            self._keep((self._view_at, (handle, *args), self.w.wall_now()))
        else:
            handle(*args)

    def _view_at(self, handle: Callable[..., None], *rest: Any) -> None:
        *args, wall = rest
        fox = self.fox
        fox.wall_s = wall
        try:
            handle(*args)
        finally:
            fox.wall_s = None
