"""How a lockstep run's deferred records survive its ending going wrong: a clean-up step that
raises (a failed poweroff write), and a stop signal landing while held records are written
(real `Recorder`, `RunLogWriter`, `StopSignals` and SIGINT, as `hilbench run` has them)."""

from __future__ import annotations

import os
import signal
import time
from pathlib import Path

import pytest

from hil.errors import LinkError
from testbench.log.reader import read_log
from testbench.log.writer import RunLogWriter
from testbench.running.interrupt import RunInterrupted, StopSignals
from testbench.running.loop import LoopParts, LoopSettings, PlantLoop
from testbench.running.recorder import HELD_MAX, IDLE_BATCH, IDLE_FROM, Recorder

FAIL_AT = 0.25  # simulated s: the link fails (plant side) from here


class _Plant:
    """A plant whose serial link fails at FAIL_AT (no device here to fail for real)."""

    binding = None

    def __init__(self) -> None:
        self.t = 0.0

    def read_state(self) -> dict[str, float]:
        return {"x": self.t}

    def do_step(self, t: float, h: float) -> None:
        if t >= FAIL_AT:
            raise LinkError("serial write to /dev/ttyUSB0 failed: EIO")
        self.t = t + h


class _Link:
    sim_now = 0.0
    sample_reaches = False

    def intake(self, timeout: float) -> list:
        return []

    def next_to_controller(self, t: float) -> None:
        return None

    def stop_forwarder(self) -> None:
        pass

    def abandon(self) -> None:
        pass


class _Port:
    """Its poweroff write fails too (the same dead serial line)."""

    def send_heartbeat(self, t: float) -> None:
        pass

    def send_sample(self, t: float, signals: dict) -> None:
        pass

    def accept(self, frames: list, t: float) -> None:
        pass

    def deliver(self, t: float, handle: object) -> int:
        return 0

    def send_poweroff(self, t: float) -> None:
        raise LinkError("serial write to /dev/ttyUSB0 failed: EIO")


def test_a_clean_up_that_raises_still_writes_every_held_record_and_stops_deferring(
        tmp_path: Path):
    path = tmp_path / "log.mcap"
    w = RunLogWriter(path, wall_t0=time.monotonic())
    rec = Recorder(w, "mav0", w._wall_t0)
    settings = LoopSettings(step=0.005, period=0.05, duration=1.0, clock="lockstep",
                            response_timeout=1.0)
    loop = PlantLoop(_Plant(), _Port(), _Link(), rec, settings,  # type: ignore[arg-type]
                     LoopParts())
    with pytest.raises(LinkError):
        loop.run()
    assert rec.pending == 0
    rec.event(loop.stats.sim_s, "abort", "what the run logs next")  # written at once
    assert rec.pending == 0
    w.close()
    states = [m.data["t"] for m in read_log(path, ["/plant/state"])]
    steps = [m.data["k"] for m in read_log(path, ["/timing/step"])]
    assert loop.stats.steps == round(FAIL_AT / 0.005)
    assert states == pytest.approx([k * 0.005 for k in range(loop.stats.steps + 1)])
    assert steps == list(range(loop.stats.steps))
    assert [m.data["kind"] for m in read_log(path, ["/events"])][-1] == "abort"


class _Views:
    """A Foxglove view writing two messages per state, with SIGINT sent between the two on
    its `land_on`-th call (mid-item: a cut would leave a tf without its pose)."""

    wall_s: float | None = None

    def __init__(self, w: RunLogWriter, land_on: int) -> None:
        self.w, self.land_on, self.calls = w, land_on, 0
        self.tf = w.channel("/foxglove/tf", "test.Tf", {"type": "object"})
        self.pose = w.channel("/foxglove/pose", "test.Pose", {"type": "object"})

    def state(self, t: float, signals: dict) -> None:
        self.w.write_fresh(self.tf, t, {"t": t}, self.wall_s)
        self.calls += 1
        if self.calls == self.land_on:
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(0.02)  # the signal (and its SIGALRM retries) lands inside the item
        self.w.write_fresh(self.pose, t, {"t": t}, self.wall_s)


def _interrupted(tmp_path: Path, land_on: int, in_end_defer: bool) -> tuple[list, Path]:
    """20 deferred steps written by drains (the answer waits) or by `end_defer` (the run's
    ending), SIGINT landing inside the `land_on`-th; then the second `end_defer` (`_drive`'s)."""
    path = tmp_path / "log.mcap"
    w = RunLogWriter(path, wall_t0=time.monotonic())
    rec = Recorder(w, "mav0", w._wall_t0)
    rec.fox = _Views(w, land_on)
    raised: list[str] = []
    with StopSignals() as sig:
        sig.arm()
        rec.defer()
        try:
            for k in range(20):
                rec.state(k * 0.005, {"x": float(k)})
                rec.step(k, k * 0.005, 0.01, False, 0.0)
            if in_end_defer:
                rec.end_defer()
            while rec.drain(4):
                pass
            end = time.monotonic() + 2.0  # the deferred interrupt, once the writes returned
            while time.monotonic() < end:
                pass
        except RunInterrupted as exc:
            raised.append(exc.signame)
        sig.disarm()
        rec.end_defer()
    w.close()
    return raised, path


@pytest.mark.parametrize("in_end_defer", [False, True], ids=["drain", "end_defer"])
def test_a_stop_signal_while_held_records_are_written_loses_none(tmp_path: Path,
                                                                 in_end_defer: bool):
    raised, path = _interrupted(tmp_path, 6, in_end_defer)
    assert raised == ["SIGINT"]
    assert [m.data["k"] for m in read_log(path, ["/timing/step"])] == list(range(20))
    states = [m.data["t"] for m in read_log(path, ["/plant/state"])]
    assert states == pytest.approx([k * 0.005 for k in range(20)])
    for topic in ("/foxglove/tf", "/foxglove/pose"):  # each view item whole
        assert [m.data["t"] for m in read_log(path, [topic])] == states, topic


def test_steps_without_an_answer_wait_write_a_few_each_instead_of_a_burst():
    """Controller paused or killed: nothing drains, so each step's end writes IDLE_BATCH once
    more than IDLE_FROM are held; the queue stays there, far from HELD_MAX."""
    rows: list[int] = []

    class _W:
        def channel(self, topic: str, name: str, schema: dict) -> int:
            return 1

        def wall_now(self) -> float:
            return 0.0

        def write_fresh(self, channel: int, t: float, msg: dict, wall: float | None = None
                        ) -> None:
            rows.append(msg.get("k", -1))

    rec = Recorder(_W(), "mav0", 0.0)  # type: ignore[arg-type]
    rec.defer()
    most, burst = 0, 0
    for k in range(4 * HELD_MAX):
        before = len(rows)
        rec.state(k * 0.005, {"x": 0.0})
        rec.inputs(k * 0.005, 0.0, {"u": 0.0}, 0.0, source="failsafe")
        rec.step(k, k * 0.005, 0.01, False, 0.0)
        most, burst = max(most, rec.pending), max(burst, len(rows) - before)
    assert IDLE_FROM <= most <= IDLE_FROM + 3 and burst <= IDLE_BATCH
    rec.end_defer()
    assert [k for k in rows if k >= 0] == list(range(4 * HELD_MAX))
