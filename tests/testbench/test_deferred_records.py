"""Lockstep's deferred records (Recorder.defer / drain): written later, in small batches, as
the same messages in the same order with the wall times they were made at; bounded."""

from __future__ import annotations

import time
from pathlib import Path

from mcap.reader import make_reader

from testbench.log.reader import read_log
from testbench.log.writer import RunLogWriter
from testbench.running.recorder import HELD_MAX, Recorder
from tests.testbench.collecting_writer import CollectingWriter


class _Writer(CollectingWriter):
    """A collecting writer whose chunk is never due (the drain's flush step)."""

    def flush_due(self) -> bool:
        return False


class _Views:
    """Stands in for the Foxglove views: what they were handed, and the wall it carried."""

    wall_s: float | None = None

    def __init__(self) -> None:
        self.seen: list[tuple[str, float | None]] = []

    def state(self, t: float, signals: dict) -> None:
        self.seen.append((f"state {t}", self.wall_s))

    def inputs(self, signals: dict) -> None:
        self.seen.append(("inputs", self.wall_s))

    def telemetry(self, name: str, value: float) -> None:
        self.seen.append((f"telemetry {name}", self.wall_s))


def _sample(rec: Recorder, k: int) -> None:
    t = k * 0.1
    rec.state(t, {"x": float(k)})
    rec.telemetry(t, t, "solve_ms", 1.0 + k)
    rec.inputs(t, t, {"tau_u": 0.5 * k}, 0.3)
    rec.step(k, t, 0.01, False, 0.0)
    rec.event(t, "deadline_miss", f"sample {k}", sample_t=t)


def _strip(rows: list) -> list:
    return [(c, t, {k: v for k, v in m.items() if k != "wall_s"}) for c, t, m, _ in rows]


def test_deferred_records_are_written_in_batches_in_order_with_their_wall_times():
    direct, later = _Writer(), _Writer()
    d = Recorder(direct, "mav0", 0.0)  # type: ignore[arg-type]
    d.fox = _Views()
    for k in range(4):
        _sample(d, k)
    rec = Recorder(later, "mav0", 0.0)  # type: ignore[arg-type]
    rec.fox = views = _Views()
    rec.defer()
    t0 = time.monotonic()
    for k in range(4):
        _sample(rec, k)
    t1 = time.monotonic()
    assert later.rows == [] and views.seen == [] and rec.pending == 28  # views: one item each
    rec.hold()  # a realtime hold inside a deferral changes nothing
    rec.release()
    assert later.rows == []
    assert rec.drain(3) and len(later.rows) == 2 and rec.pending == 25  # + one view
    rec.end_defer()
    assert rec.pending == 0 and not rec.drain(8)
    assert _strip(later.rows) == _strip(direct.rows)
    walls = [w for _, _, _, w in later.rows]
    assert all(w is not None and t0 <= w <= t1 for w in walls) and walls == sorted(walls)
    assert [s for s, _ in views.seen] == [s for s, _ in d.fox.seen]
    assert all(w is not None and t0 <= w <= t1 for _, w in views.seen)
    assert views.wall_s is None  # back to "now" for the views' own writes
    rec.telemetry(0.5, 0.5, "status", 0.0)  # no longer deferring: written at once
    assert later.rows[-1][3] is None


def test_the_held_records_are_bounded_and_the_oldest_written_first():
    w = _Writer()
    rec = Recorder(w, "mav0", 0.0)  # type: ignore[arg-type]
    rec.defer()
    for k in range(3 * HELD_MAX):
        rec.step(k, k * 0.005, 0.01, False, 0.0)
        assert rec.pending <= HELD_MAX
    written = [m["k"] for _, _, m, _ in w.rows]
    assert written == list(range(len(written))) and len(written) >= 2 * HELD_MAX
    rec.end_defer()
    assert [m["k"] for _, _, m, _ in w.rows] == list(range(3 * HELD_MAX))


def test_idle_work_runs_only_in_a_deferring_answer_wait_with_nothing_held():
    w = _Writer()
    rec = Recorder(w, "mav0", 0.0)  # type: ignore[arg-type]
    calls: list[int] = []
    left = [3]

    def idle(n: int) -> bool:
        calls.append(n)
        left[0] -= 1
        return left[0] > 0

    rec.idle = idle
    assert not rec.drain(4) and calls == []  # not deferring (realtime): never
    rec.defer()
    for k in range(6):
        rec.step(k, k * 0.005, 0.01, False, 0.0)
    assert rec.drain(4) and calls == []  # records held: they go first
    assert rec.drain(4) and len(calls) == 1  # the queue emptied: idle work, more of it left
    assert rec.drain(4) and not rec.drain(4) and len(calls) == 3  # done: the wait blocks
    for k in range(3 * HELD_MAX):  # the bound's writes (in a step) do no idle work
        rec.step(k, k * 0.005, 0.01, False, 0.0)
    assert len(calls) == 3
    rec.end_defer()


def test_a_deferred_log_is_the_same_file_as_a_direct_one(tmp_path: Path, monkeypatch):
    """Through the real writer: the same records once wall times are equal (a fixed clock:
    each record's wall time is the one it was made at, whenever it is written)."""
    monkeypatch.setattr(time, "monotonic", lambda: 1.25)

    def write(path: Path, defer: bool) -> None:
        with RunLogWriter(path, wall_t0=0.0, start_unix_ns=0, background_flush=False) as w:
            rec = Recorder(w, "mav0", 0.0)
            if defer:
                rec.defer()
            for k in range(50):
                _sample(rec, k)
                while rec.drain(8):
                    pass
            rec.end_defer()

    def messages(path: Path) -> list:
        with open(path, "rb") as f:
            return [(ch.topic, m.sequence, m.log_time, m.data)
                    for _, ch, m in make_reader(f).iter_messages(log_time_order=False)]

    direct, deferred = tmp_path / "direct.mcap", tmp_path / "deferred.mcap"
    write(direct, False)
    write(deferred, True)
    same = [(m.topic, m.data) for m in read_log(direct)]
    assert len(same) == 250 and same == [(m.topic, m.data) for m in read_log(deferred)]
    assert messages(direct) == messages(deferred)
