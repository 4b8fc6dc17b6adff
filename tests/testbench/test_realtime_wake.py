"""Waking on time (testbench.timing.waker) and the records held while a realtime command is
applied (Recorder.hold): behaviour only, no timing bounds."""

from __future__ import annotations

import select
import socket
import threading
import time
from pathlib import Path

import pytest

from testbench.log import schemas as S
from testbench.log import writer as lw
from testbench.log.reader import read_log
from testbench.running.recorder import Recorder
from testbench.timing import waker as wk
from testbench.timing.priority import timer_slack
from testbench.timing.split import wait_until
from testbench.timing.waker import Waker
from tests.testbench.collecting_writer import CollectingWriter
from tests.testbench.test_timing import _run, scenario


@pytest.mark.parametrize("ahead_s", [0.0, 0.00005, 0.001, 0.004])
def test_a_hybrid_wait_returns_at_or_after_its_deadline(ahead_s):
    w = Waker()
    for _ in range(20):
        deadline = time.monotonic() + ahead_s
        w.sleep_until(deadline)
        assert time.monotonic() >= deadline
    wait_until(time.monotonic() + ahead_s)  # the module's own waker, same contract


def test_the_margin_is_the_p99_overshoot_plus_a_guard_within_its_bounds():
    w = Waker()
    assert w.margin == wk.MAX_MARGIN_S  # until measured: the old fixed spin
    for i in range(wk.WINDOW):  # overshoots 0..255 us: p99 is the 253rd
        w.record(i * 1e-6)
    assert w.margin == pytest.approx(253e-6 + wk.GUARD_S)
    for _ in range(wk.WINDOW):  # a quiet scheduler: down to the floor, not below
        w.record(0.0)
    assert w.margin == wk.MIN_MARGIN_S
    for _ in range(wk.WINDOW):  # a loaded one: never above the old fixed spin
        w.record(0.05)
    assert w.margin == wk.MAX_MARGIN_S


def test_a_frame_ends_the_timed_wait_at_once_and_is_not_counted_as_an_overshoot():
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        rx.bind(("127.0.0.1", 0))
        tx.sendto(b"answer", rx.getsockname())

        def readable(timeout: float) -> bool:
            return bool(select.select([rx], [], [], timeout)[0])

        w = Waker()
        assert w.wait(readable, time.monotonic() + 30.0)  # returns on the frame, not in 30 s
        assert w.timed_waits == 0
        assert rx.recv(16) == b"answer"
        assert not w.wait(readable, time.monotonic() + 0.002)  # nothing: it times out
        assert w.timed_waits == 1
        assert not w.wait(readable, time.monotonic())  # no time left: no wait at all
        assert w.timed_waits == 1
    finally:
        rx.close()
        tx.close()


def test_timer_slack_is_set_and_restored():
    before = timer_slack(1)
    if before is None:
        pytest.skip("no prctl here")
    assert timer_slack(before) == 1


def _records(rec: Recorder) -> None:
    rec.telemetry(0.1, 0.1, "solve_ms", 1.5)
    rec.inputs(0.1003, 0.1, {"tau_u": 1.0}, 2.5)
    rec.event(0.1003, "stale_command", "a repeat", sample_t=0.1)


def test_held_records_are_written_on_release_unchanged_in_order_with_their_wall_times():
    direct, held = CollectingWriter(), CollectingWriter()
    _records(Recorder(direct, "mav0", 0.0))  # type: ignore[arg-type]
    rec = Recorder(held, "mav0", 0.0)  # type: ignore[arg-type]
    rec.hold()
    t0 = time.monotonic()
    _records(rec)
    other = threading.Thread(target=rec.telemetry, args=(0.2, 0.2, "iters", 3.0))
    other.start()
    other.join()
    assert [r[2]["name"] for r in held.rows] == ["iters"]  # another thread's: at once
    t1 = time.monotonic()
    rec.release()
    rows = held.rows[1:]
    assert [(c, t) for c, t, _, _ in rows] == [(c, t) for c, t, _, _ in direct.rows]
    strip = [{k: v for k, v in m.items() if k != "wall_s"} for _, _, m, _ in rows]
    assert strip == [{k: v for k, v in m.items() if k != "wall_s"} for _, _, m, _ in direct.rows]
    walls = [w for _, _, _, w in rows]
    assert all(w is not None and t0 <= w <= t1 for w in walls) and walls == sorted(walls)
    rec.telemetry(0.3, 0.3, "status", 0.0)  # released: written at once again
    assert held.rows[-1][3] is None


@pytest.mark.parametrize("apply", ["at_arrival", "at_step"])
def test_a_realtime_command_is_logged_after_its_frame_and_before_anything_later(tmp_path, apply):
    """Held while it is applied, an answer's records keep their order and their wall times:
    the command's frame is logged before the command, at an earlier or equal wall time
    (applied in the wait at its arrival, or at the start of a step: both hold them)."""
    extra = f'\n[realtime]\npriority = 5\n\n[timing]\napply_commands = "{apply}"\n'
    path = scenario(tmp_path, extra, duration=1.0,
                    **{'clock = "lockstep"': 'clock = "realtime"',
                       "max_deadline_miss_ratio = 0.05": "max_deadline_miss_ratio = 1.0"})
    r = _run(path, tmp_path / "rt")
    assert r["verdict"] == "pass", r["reasons"]
    frame_wall: dict[int, float] = {}
    checked = 0
    for m in read_log(Path(tmp_path / "rt" / "log.mcap")):
        d = m.data
        if m.topic.endswith("/to_plant") and "answers" in d and d["copy"] == 0:
            frame_wall.setdefault(round(d["answers"] * 1e6), d["wall_s"])
        elif m.topic == "/plant/inputs" and d["source"] == "controller":
            key = round(d["sample_t"] * 1e6)
            assert key in frame_wall  # its frame's record came first
            assert frame_wall[key] <= d["wall_s"]
            assert d["sample_t"] <= d["t"]
            checked += 1
    assert checked >= 9


def _state(i: int) -> dict:
    return {"t": i * 0.001, "signals": {f"x{j}": i + j * 0.5 for j in range(40)}}


def test_the_realtime_backstop_flush_is_capped_in_bytes_and_halfway_is_overdue(tmp_path):
    """Steps that overrun constantly leave the loop no time to flush: the writer's backstop
    then flushes once BACKSTOP_BYTES are unflushed however long its period, and halfway
    there `flush_overdue` tells the loop to flush between steps first."""
    path = tmp_path / "capped.mcap"
    with lw.RunLogWriter(path, flush_period_s=0.25, background_flush=False) as w:
        c = w.channel(S.TOPIC_PLANT_STATE, *S.schema_for_topic(S.TOPIC_PLANT_STATE))
        w.write(c, 0.0, _state(0))
        assert not w.flush_overdue()  # the writer's own flushing: no backstop
        w.caller_flushes(60.0)  # a period far longer than any step
        n, written, overdue_at = 1, 0, None
        while not list(read_log(path)):  # nothing on disk until the backstop flushes
            assert written < 2 * lw.BACKSTOP_BYTES, "no backstop flush"
            w.write(c, n * 0.001, _state(n))
            written += len(lw.encode_json({**_state(n), "wall_s": w.wall_now()}))
            n += 1
            if overdue_at is None and w.flush_overdue():
                overdue_at = written
        assert written >= lw.BACKSTOP_BYTES * 0.95  # it flushed at the cap, not before
        assert overdue_at is not None and overdue_at < written * 0.6
        assert not w.flush_overdue()  # flushed: nothing unflushed
        assert len(list(read_log(path))) == n


def test_the_realtime_backstop_flush_is_capped_in_time(tmp_path):
    """BACKSTOP periods of a 0.25 s period would be 1 s: capped at BACKSTOP_MAX_S."""
    path = tmp_path / "late.mcap"
    with lw.RunLogWriter(path, flush_period_s=0.25, background_flush=False) as w:
        c = w.channel(S.TOPIC_PLANT_STATE, *S.schema_for_topic(S.TOPIC_PLANT_STATE))
        w.caller_flushes(0.25)
        w.write(c, 0.0, _state(0))
        halfway = (0.25 + lw.BACKSTOP_MAX_S) / 2
        time.sleep(halfway + 0.01)
        assert w.flush_overdue() and not list(read_log(path))
        time.sleep(lw.BACKSTOP_MAX_S - halfway)
        w.write(c, 0.001, _state(1))  # past the cap: this write flushes
        assert len(list(read_log(path))) == 2


def test_the_answer_window_is_learned_from_the_answers_and_bounded():
    """No window until POLL_MIN_ANSWERS answers; then [p05 - lead, p99 + guard] after the
    sample's send, never wider than POLL_MAX_S."""
    w = wk.AnswerWindow()
    for i in range(wk.POLL_MIN_ANSWERS - 1):
        w.record(0.002 + i * 1e-5)
        assert w.window(10.0) is None
    w.record(0.002)
    lo, hi = w.window(10.0) or (0.0, 0.0)
    assert lo == pytest.approx(10.0 + 0.002 - wk.POLL_LEAD_S)
    assert 10.002 < hi <= 10.0021 + wk.POLL_GUARD_S
    for i in range(wk.WINDOW):  # answers spread over 10 ms: the window is capped
        w.record(0.001 + (i % 100) * 1e-4)
    lo, hi = w.window(0.0) or (0.0, 0.0)
    assert hi - lo == pytest.approx(wk.POLL_MAX_S)


def test_a_realtime_run_polls_for_its_answers_and_still_passes(tmp_path):
    """At arrival the wait asks for the learned window (none before 8 answers), the loop
    keeps its schedule and the controller's commands are applied. Whether an answer lands
    inside a window is the machine's timing: the polling itself is tested below."""
    used: list[bool] = []
    original = wk.AnswerWindow.window

    def window(self, sent):
        got = original(self, sent)
        used.append(got is not None)
        return got

    wk.AnswerWindow.window = window  # type: ignore[method-assign]
    try:
        path = scenario(tmp_path, "\n[realtime]\npriority = 5\n", duration=2.0,
                        **{'clock = "lockstep"': 'clock = "realtime"',
                           "max_deadline_miss_ratio = 0.05": "max_deadline_miss_ratio = 1.0"})
        r = _run(path, tmp_path / "rt")
    finally:
        wk.AnswerWindow.window = original  # type: ignore[method-assign]
    assert r["verdict"] == "pass", r["reasons"]
    assert any(used) and not all(used)  # none before 8 answers, then one


class _Host:
    """The splitter's view of a loop with nothing due (the wait logic alone)."""

    def __init__(self, window: tuple[float, float] | None) -> None:
        self.window = window

    def next_arrival(self) -> None:
        return None

    def answer_window(self) -> tuple[float, float] | None:
        return self.window


@pytest.mark.parametrize("inside", [True, False])
def test_the_wait_polls_inside_the_answer_window_and_blocks_outside(inside):
    """Inside the window every read is a poll (timeout 0); outside it the wait blocks on
    the link (a timed read) until the margin before the deadline."""
    from testbench.timing.split import StepSplitter

    now = time.monotonic()
    deadline = now + 0.004
    window = (now - 0.001, deadline + 0.001) if inside else (deadline + 1.0, deadline + 2.0)
    timeouts: list[float] = []

    def intake(timeout: float) -> bool:
        timeouts.append(timeout)
        return False

    StepSplitter.__new__(StepSplitter).realtime_wait(
        _Host(window), deadline, 0.0, time.monotonic, lambda t: t, intake, wk.Waker())
    assert time.monotonic() >= deadline
    blocking = [t for t in timeouts if t > 0.0]
    assert (not blocking) if inside else (len(blocking) >= 1 and blocking[0] > 0.003)


def _loop(pending: dict, paused: bool = False, killed: bool = False,
          delayed: float | None = None):
    from types import SimpleNamespace

    link = SimpleNamespace(next_due=lambda d: delayed if d == "to_controller" else None)
    return SimpleNamespace(stats=SimpleNamespace(pending=pending), _paused=paused,
                           _killed=killed, link=link, rec=None)


def test_no_answer_window_while_a_delayed_copy_waits_or_no_answer_can_come():
    """The loop does not poll while the link's forwarder thread has a delayed copy to send
    (the poll would hold the GIL from it), nor for a paused or killed controller; with two
    samples outstanding it polls for the one whose window ends soonest after now."""
    from testbench.timing.host import LoopHost

    now = time.monotonic()
    host = LoopHost(_loop({1.0: now - 0.002, 1.1: now}))
    for _ in range(wk.POLL_MIN_ANSWERS):  # answers 1 s late: both windows well ahead of now
        host.answers.record(1.0)
    lo, hi = host.answer_window() or (0.0, 0.0)
    assert lo == pytest.approx(now - 0.002 + 1.0 - wk.POLL_LEAD_S)  # the older sample's
    assert hi > time.monotonic()
    for kwargs in ({"delayed": 5.0}, {"paused": True}, {"killed": True}):
        other = LoopHost(_loop({1.1: now}, **kwargs))
        other.answers = host.answers
        assert other.answer_window() is None, kwargs
    assert LoopHost(_loop({})).answer_window() is None
