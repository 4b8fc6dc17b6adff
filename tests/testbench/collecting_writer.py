"""A writer that keeps what a `Recorder` writes, in order, for tests that compare what two
recorders made (held or deferred against direct)."""

from __future__ import annotations

import time


class CollectingWriter:
    """Collects what the recorder writes (the channels only need ids)."""

    def __init__(self) -> None:
        self.rows: list[tuple[int, float, dict, float | None]] = []
        self.n = 0

    def channel(self, topic: str, name: str, schema: dict) -> int:
        self.n += 1
        return self.n

    def wall_now(self) -> float:
        return time.monotonic()

    def write(self, channel: int, t: float, msg: dict, wall_s: float | None = None) -> None:
        self.rows.append((channel, t, msg, wall_s))

    write_fresh = write  # the recorder's own dicts (the real writer adds wall_s to them)
