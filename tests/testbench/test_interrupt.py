"""StopSignals: a stop signal becomes RunInterrupted only while armed, once, and never inside
the log writer (real signals, sent to this process)."""

from __future__ import annotations

import os
import signal
import threading
import time
import traceback

import pytest

from testbench.log.reader import read_log, scan_log
from testbench.log.writer import RunLogWriter
from testbench.running.interrupt import RunInterrupted, StopSignals


def _wait_for_handler(seconds: float = 0.5) -> None:
    """Signal handlers run between bytecodes of the main thread: give them the chance."""
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        time.sleep(0.001)


def test_armed_raises_once_and_disarmed_only_notes():
    old = signal.getsignal(signal.SIGTERM)
    with StopSignals() as signals:
        signals.arm()
        with pytest.raises(RunInterrupted) as caught:
            os.kill(os.getpid(), signal.SIGTERM)
            _wait_for_handler()
        assert caught.value.signame == "SIGTERM"
        os.kill(os.getpid(), signal.SIGINT)  # a second one: noted, not raised
        _wait_for_handler(0.05)
        assert signals.received == "SIGTERM"
    assert signal.getsignal(signal.SIGTERM) is old


def test_a_signal_before_arming_interrupts_at_arm():
    with StopSignals() as signals:
        os.kill(os.getpid(), signal.SIGINT)
        _wait_for_handler(0.05)
        assert signals.received == "SIGINT"
        with pytest.raises(RunInterrupted):
            signals.arm()


def test_never_raised_inside_the_log_writer(tmp_path):
    """Writes as a loop makes them (with work between), a signal from another thread: the
    exception lands outside the writer, and the log closes indexed."""
    for attempt in range(20):
        path = tmp_path / f"log{attempt}.mcap"
        writer = RunLogWriter(path, background_flush=False, flush_period_s=0.001)
        cid = writer.channel("/t", "t", {"type": "object"})
        timer = threading.Timer(0.02 + 0.003 * attempt, os.kill,
                                (os.getpid(), signal.SIGTERM))
        with StopSignals() as signals:
            signals.arm()
            timer.start()
            try:
                for k in range(10_000_000):
                    writer.write(cid, k * 1e-3, {"k": k, "pad": "x" * 200})
                    sum(range(300))  # the loop's own work, between writes
            except RunInterrupted as exc:
                frames = [f.filename for f in traceback.extract_tb(exc.__traceback__)]
                assert not any("log/writer.py" in f or "/mcap/" in f for f in frames), frames
            timer.join()
        writer.close()
        summary = scan_log(path)
        assert summary.closed and not summary.truncated and not summary.skipped
        ks = [m.data["k"] for m in read_log(path, ["/t"])]
        assert ks == list(range(len(ks)))
