"""A transport with an impairment on each direction: frames wait in delay lines until due.

The plant side owns both ends of the impairment: frames it sends are offered to the
`to_controller` impairment and written to the transport when due; frames the controller sends
are read from the transport at once (`intake`), offered to the `to_plant` impairment by the
caller (`accept`, which decides their send time: lockstep stamps them with simulated time),
and handed over when due (`due_to_plant`). Every copy's fate is reported to the observer once,
when it is decided: at a drop, or at delivery.

In lockstep the caller drives delivery (`pump_to_controller(now)`); in realtime a forwarder
thread writes each frame at its due time, so delays are not rounded to the plant step.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable

from hil.errors import LinkError
from hil.impair import Copy, DelayLine, Impairment
from hil.link import Frame, Link

Observer = Callable[[str, Copy], None]


class ImpairedLink:
    def __init__(self, inner: Link, to_controller: Impairment, to_plant: Impairment,
                 observer: Observer, clock: Callable[[], float], bus_crc: bool = False) -> None:
        """`bus_crc`: the bus itself checks every frame (a CAN controller's CRC): a corrupted
        copy never reaches the receiver's software; it is counted as a bus CRC error."""
        self.inner = inner
        self.bus_crc = bus_crc
        self.crc_errors = {"to_controller": 0, "to_plant": 0}
        self.imp = {"to_controller": to_controller, "to_plant": to_plant}
        self.observer = observer
        self.clock = clock
        self._lines = {"to_controller": DelayLine(), "to_plant": DelayLine()}
        self._down, self._down_line = to_controller, self._lines["to_controller"]
        self._up, self._up_line = to_plant, self._lines["to_plant"]
        # the condition's own lock, taken directly where no one waits or is woken (a
        # Condition's `with` is two Python calls; the RLock's is C)
        self._mutex = threading.RLock()
        self._lock = threading.Condition(self._mutex)
        self._thread: threading.Thread | None = None
        self._stop = False
        self.realtime = False
        self._factor = 1.0
        self.failure: Exception | None = None
        self._send_lock = threading.Lock()  # one writer at a time on the transport
        self.sim_now = 0.0  # lockstep: the loop's simulated time, set every step
        self.sample_reaches = True  # the last sample sent has a copy that arrives intact
        # frames the plant side refuses on arrival (not its peer's): never offered to the
        # impairment, so they take no draw; the screen logs and counts them itself
        self.screen: Callable[[Frame], bool] | None = None
        # a serial line: each frame's bytes take time on the wire, queued behind the last
        self.wire_s_per_byte = float(getattr(inner, "wire_s_per_byte", 0.0) or 0.0)
        self.wire_is_physical = bool(getattr(inner, "wire_is_physical", False))
        self._wire_free = {"to_controller": 0.0, "to_plant": 0.0}

    def time(self) -> float:
        """The link's notion of now: simulated time in lockstep, the wall-paced clock in
        realtime (what a transport's bus-load accounting should use)."""
        return self.clock() if self.realtime else self.sim_now

    # --- plant -> controller -------------------------------------------------------------

    def send(self, frame: Frame, meta: dict, now: float | None = None) -> None:
        """Offer a frame the plant sends. In lockstep the loop delivers it
        (`next_to_controller`); in realtime the forwarder does, or this call when the
        direction is unimpaired."""
        now = self.clock() if now is None else now
        wall = time.monotonic()
        copies = self._down.offer(frame, now, meta, wall)
        if self.wire_s_per_byte:
            self._on_wire("to_controller", copies)
        if meta.get("is_sample"):  # will the controller get this sample intact?
            self.sample_reaches = any(c.deliver_t is not None and c.fate != "corrupted"
                                      for c in copies)
        thread = self._thread
        with self._mutex:
            for c in copies:
                if c.deliver_t is None:
                    self.observer("to_controller", c)
                else:
                    self._down_line.push(c)
            if thread is not None:  # only the forwarder waits on the condition
                self._lock.notify()
        if thread is not None and self._down.spec.is_null:
            self.pump_to_controller(now)  # realtime, unimpaired: no thread hop

    def _on_wire(self, direction: str, copies: list[Copy]) -> None:
        """Add each copy's time on the wire (bytes x time per byte), after the one before it
        has left, to its delivery time. A real UART in realtime delays the bytes itself."""
        if self.realtime and self.wire_is_physical:
            return
        for c in copies:
            if c.deliver_t is not None:
                start = max(c.deliver_t, self._wire_free[direction])
                c.deliver_t = start + len(c.frame.data) * self.wire_s_per_byte
                self._wire_free[direction] = c.deliver_t

    def send_direct(self, frame: Frame, meta: dict, now: float) -> None:
        """Write a frame at once, past the impairment (control traffic such as POWEROFF)."""
        copy = Copy(frame=frame, send_t=now, deliver_t=now, fate="delivered", frame_id=-1,
                    reason="control", send_wall=time.monotonic(), meta=meta)
        self.deliver_one(copy)

    def pump_to_controller(self, now: float) -> list[Copy]:
        """Write every copy due by `now` to the transport; returns them in delivery order."""
        with self._mutex:
            due = self._lines["to_controller"].due(now)
        for c in due:
            self.deliver_one(c)
        return due

    def deliver_one(self, copy: Copy) -> None:
        """Write one copy. In realtime its delivery time is when it actually went out (the
        schedule plus what the operating system added); in lockstep, exactly when due."""
        if not (self.bus_crc and copy.fate == "corrupted"
                and self._bus_rejects("to_controller", copy)):
            with self._send_lock:
                self.inner.send(copy.frame)
        copy.meta["deliver_wall"] = time.monotonic()
        if self.realtime:
            copy.deliver_t = max(copy.due_t, self.clock())
        self.observer("to_controller", copy)

    def _bus_rejects(self, direction: str, copy: Copy) -> bool:
        if self.bus_crc and copy.fate == "corrupted":
            copy.meta["rx_ok"] = False
            copy.reason += ", rejected by the bus CRC"
            self.crc_errors[direction] += 1
            return True
        return False

    def next_to_controller(self, now: float) -> Copy | None:
        """Pop the next copy due by `now` without sending it (lockstep delivers one at a
        time and waits for each answer)."""
        line = self._down_line
        if not line.heap:  # the common case, without the lock: nothing is waiting
            return None
        with self._mutex:
            return line.pop_due(now)

    # --- controller -> plant -------------------------------------------------------------

    def intake(self, timeout: float) -> list[tuple[Frame, float]]:
        """Frames the controller has sent, with their wall arrival times."""
        out = []
        screen = self.screen
        frame = self.inner.recv(timeout)
        while frame is not None:
            if screen is None or screen(frame):
                out.append((frame, time.monotonic()))
            frame = self.inner.recv(0.0)
        return out

    def accept(self, frame: Frame, send_t: float, send_wall: float, meta: dict) -> None:
        """Offer a frame the controller sent; control traffic (`meta["control"]`: its start-up
        announcements, paced by the wall clock) passes the impairment untouched and takes no
        draws, so it cannot shift the fates of the frames that follow."""
        if meta.get("control"):
            self._lines["to_plant"].push(Copy(frame=frame, send_t=send_t, deliver_t=send_t,
                                              fate="delivered", frame_id=-1, reason="control",
                                              send_wall=send_wall, meta=meta))
            return
        copies = self._up.offer(frame, send_t, meta, send_wall)
        if self.wire_s_per_byte:
            self._on_wire("to_plant", copies)
        line = self._up_line
        for c in copies:
            if c.deliver_t is None:
                self.observer("to_plant", c)
            else:
                line.push(c)

    def accept_all(self, frames: list[tuple[Frame, float]], send_t: float,
                   describe: Callable[[Frame], dict]) -> list[dict]:
        """`accept` each frame with the description a port gives it; returns those."""
        metas = []
        for frame, wall in frames:
            meta = describe(frame)
            self.accept(frame, send_t, wall, meta)
            metas.append(meta)
        return metas

    def due_to_plant(self, now: float) -> list[Copy]:
        """Copies due by `now`; the caller decodes, logs and applies them (in realtime at
        `now`, the plant step that takes them)."""
        due = self._up_line.due(now)
        if not due:
            return due
        if self.realtime:
            for c in due:
                c.deliver_t = max(c.due_t, now)
        if not self.bus_crc or all(c.fate != "corrupted" for c in due):
            return due  # nothing the bus would reject
        kept = []
        for c in due:
            if self._bus_rejects("to_plant", c):
                c.meta["deliver_wall"] = time.monotonic()
                self.observer("to_plant", c)
            else:
                kept.append(c)
        return kept

    # --- realtime forwarding ---------------------------------------------------------------

    def start_forwarder(self, factor: float = 1.0) -> None:
        """Deliver to_controller copies at their due time from a thread (realtime; `factor`
        simulated seconds pass per wall second)."""
        self.realtime = True
        self._factor = factor
        self._thread = threading.Thread(target=self._forward, name="link-forwarder",
                                        daemon=True)
        self._thread.start()

    def _forward(self) -> None:
        """The forwarder thread; an exception is kept for the loop to raise (`check`)."""
        try:
            self._forward_loop()
        except Exception as exc:  # the loop turns it into an error verdict
            self.failure = exc

    def _forward_loop(self) -> None:
        line = self._lines["to_controller"]
        while True:
            with self._lock:
                while not self._stop:
                    nxt = line.next_due()
                    now = self.clock()
                    if nxt is not None and nxt <= now:
                        break
                    wait = 0.05 if nxt is None else max(0.0, (nxt - now) / self._factor)
                    self._lock.wait(timeout=wait)  # wall seconds
                if self._stop:
                    return
                due = line.due(self.clock())
            for c in due:
                self.deliver_one(c)

    def check(self) -> None:
        """Raise what stopped the forwarder thread, if anything did."""
        if self.failure is not None:
            raise LinkError(f"the link's forwarder stopped: {self.failure!r}") from self.failure

    def abandon(self, reason: str = "in flight at end of run") -> None:
        """Report the copies still in the delay lines as dropped: they never arrived."""
        for direction, line in self._lines.items():
            with self._mutex:
                left = line.due(float("inf"))
            for c in left:
                c.deliver_t, c.fate, c.reason = None, "dropped", reason
                self.observer(direction, c)

    def next_due(self, direction: str) -> float | None:
        """When the next copy in a direction's delay line is due (a loop that cuts its plant
        step where a command arrives asks), None when the line is empty."""
        with self._mutex:
            return self._lines[direction].next_due()

    def pending(self, direction: str) -> int:
        return len(self._lines[direction])

    def stop_forwarder(self) -> None:
        """Stop delivering (realtime); safe to call twice or when none was started."""
        with self._lock:
            self._stop = True
            self._lock.notify()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None

    def close(self) -> None:
        self.stop_forwarder()
        self.inner.close()
