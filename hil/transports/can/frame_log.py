"""Frame logs written as frames pass (candump `.log`, Vector `.asc`, ...), so a killed run
keeps what its bus carried up to the last flush."""

from __future__ import annotations

import time
from collections.abc import Sequence
from pathlib import Path

import can
from can.io.canutils import CanutilsLogWriter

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
        self._heads: dict[tuple[str, int], str] = {}  # " CHANNEL ID#" by (channel, ID)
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
        self._maybe_flush()

    def write_frame(self, t: float, can_id: int, data: bytes, is_rx: bool,
                    channel: str) -> None:
        """A classic data frame: the candump writer gets its line without a can.Message
        (the text python-can's writer makes, `tests/can/test_frame_log.py`), the other
        writers a Message made once."""
        msg = None
        for w in self._writers:
            if type(w) is CanutilsLogWriter:
                _candump_line(w, t, can_id, data, is_rx, channel, self._heads)
                continue
            if msg is None:
                msg = can.Message(timestamp=t, arbitration_id=can_id, data=data,
                                  is_extended_id=can_id > 0x7FF, is_rx=is_rx, channel=channel)
            w.on_message_received(msg)
        self._maybe_flush()

    def _maybe_flush(self) -> None:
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


def _candump_line(w: CanutilsLogWriter, t: float, can_id: int, data: bytes, is_rx: bool,
                  channel: str, heads: dict[tuple[str, int], str] | None = None) -> None:
    """`CanutilsLogWriter.on_message_received` for a classic data frame, step by step; the
    line's channel and ID part made once per (channel, ID) in `heads`."""
    if w.last_timestamp is None:
        w.last_timestamp = t or 0.0
    timestamp = w.last_timestamp if t < w.last_timestamp else t
    head = None if heads is None else heads.get((channel, can_id))
    if head is None:
        name = f"can{channel}" if channel.isdigit() else channel
        ident = f"{can_id:08X}" if can_id > 0x7FF else f"{can_id:03X}"
        head = f" {name} {ident}#"
        if heads is not None and len(heads) < 4096:
            heads[(channel, can_id)] = head
    w.file.write(f"({timestamp:f}){head}{data.hex().upper()}{' R' if is_rx else ' T'}\n")
