"""Frame logs written as frames pass (candump `.log`, Vector `.asc`, ...), so a killed run
keeps what its bus carried up to the last flush."""

from __future__ import annotations

import time
from collections.abc import Sequence
from pathlib import Path

import can

from hil.errors import LinkError

FLUSH_PERIOD_S = 0.25
FORMATS = ("log", "asc", "blf", "csv")  # python-can's writers by suffix


class FrameLog:
    """python-can's writers for each path (chosen by suffix), flushed every `flush_period`
    seconds of wall time."""

    def __init__(self, paths: Sequence[Path], flush_period: float = FLUSH_PERIOD_S) -> None:
        self.paths = [Path(p) for p in paths]
        self.flush_period = flush_period
        self._writers: list[can.io.generic.MessageWriter] = []
        try:
            for path in self.paths:
                self._writers.append(can.Logger(path))
        except (ValueError, OSError) as exc:
            self.close()
            raise LinkError(f"cannot write the CAN frame log {path}: {exc}") from exc
        self._last_flush = time.monotonic()

    def write(self, msg: can.Message) -> None:
        for w in self._writers:
            w.on_message_received(msg)
        now = time.monotonic()
        if now - self._last_flush >= self.flush_period:
            self.flush()
            self._last_flush = now

    def flush(self) -> None:
        for w in self._writers:
            file = getattr(w, "file", None)
            if file is not None and not file.closed:
                file.flush()

    def close(self) -> None:
        while self._writers:
            self._writers.pop().stop()
