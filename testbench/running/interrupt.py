"""SIGINT and SIGTERM of `hilbench run` end the run as `aborted`, never as a lost run.

The signal becomes a `RunInterrupted` exception in the main thread, which the run catches
like any other ending: the loop stops, the controller is stopped, the MCAP writer is closed
(indexed) and result.json says which signal. Two things keep that safe:

- the exception is never raised inside the log writer (ours or the mcap package's): a
  half-added record would leave an inconsistent index; nor while a recorder writes its
  held records (`Recorder._write_held`: none lost, no view cut part-way). A signal
  landing there is re-tried a few milliseconds later (SIGALRM), by when it has returned;
- only the first signal raises, and only while the run is `armed` (the steps that may be
  cut short); later signals and signals during the clean-up are noted, not raised, so a
  second Ctrl-C cannot interrupt the closing of the log. SIGKILL is the way to force it.
"""

from __future__ import annotations

import signal
import threading
from types import FrameType, TracebackType

RETRY_S = 0.005
_WRITER_FILE = "testbench/log/writer.py"
_RECORDER_FILE = "testbench/running/recorder.py"


class RunInterrupted(BaseException):
    """A stop signal reached the run (BaseException: no `except Exception` swallows it)."""

    def __init__(self, signame: str) -> None:
        super().__init__(signame)
        self.signame = signame


def _in_writer(frame: FrameType | None) -> bool:
    """In the log writer, or writing a recorder's held records (one is taken off its queue
    only once written, a Foxglove view's several messages go as one)."""
    while frame is not None:
        code = frame.f_code
        name = code.co_filename.replace("\\", "/")
        if name.endswith(_WRITER_FILE) or "/mcap/" in name or (
                code.co_name == "_write_held" and name.endswith(_RECORDER_FILE)):
            return True
        frame = frame.f_back
    return False


class StopSignals:
    """Context manager: SIGINT and SIGTERM become `RunInterrupted` while `armed`; the old
    handlers come back on exit. Outside the main thread it does nothing (Python delivers
    signals to the main thread only)."""

    SIGNALS = (signal.SIGINT, signal.SIGTERM)

    def __init__(self) -> None:
        self.received: str | None = None
        self.armed = False
        self._raised = False
        self._old: dict[int, object] = {}

    def __enter__(self) -> StopSignals:
        if threading.current_thread() is threading.main_thread():
            for sig in self.SIGNALS:
                self._old[sig] = signal.signal(sig, self._on_signal)
            self._old[signal.SIGALRM] = signal.signal(signal.SIGALRM, self._retry)
            # a supervisor forks its plant worker with these blocked (none is lost before
            # the handlers are in); in-process they are not blocked and this changes nothing
            signal.pthread_sigmask(signal.SIG_UNBLOCK, self.SIGNALS)
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.armed = False
        if self._old:
            signal.setitimer(signal.ITIMER_REAL, 0)
        for sig, old in self._old.items():
            signal.signal(sig, old)  # type: ignore[arg-type]
        self._old.clear()

    def arm(self) -> None:
        """From here a signal interrupts; one that came before interrupts now."""
        self.armed = True
        if self.received and not self._raised:
            self._raise()

    def disarm(self) -> None:
        """The clean-up starts: signals from here are only noted."""
        self.armed = False
        if self._old:
            signal.setitimer(signal.ITIMER_REAL, 0)

    def _on_signal(self, signum: int, frame: FrameType | None) -> None:
        if self.received is None:
            self.received = signal.Signals(signum).name
        self._retry(signum, frame)

    def _retry(self, signum: int, frame: FrameType | None) -> None:
        if not self.armed or self._raised or self.received is None:
            return
        if _in_writer(frame):
            signal.setitimer(signal.ITIMER_REAL, RETRY_S)
            return
        self._raise()

    def _raise(self) -> None:
        self._raised = True
        self.armed = False
        raise RunInterrupted(self.received or "signal")
