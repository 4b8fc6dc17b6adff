"""Two pseudo-terminals joined as a null modem, in their own process: what one side writes
the other reads, as two UARTs wired TX to RX. Prints one JSON line {"a": ..., "b": ...} (the
two devices) and relays until stdin closes or it is killed.

`python -m tests.transports.mavlink.null_modem`; `NullModem()` runs it from a test.
"""

from __future__ import annotations

import json
import os
import select
import subprocess
import sys
import tty
from pathlib import Path

ROOT = Path(__file__).parents[3]


def relay() -> int:
    ends = []
    for _ in range(2):
        master, slave = os.openpty()
        tty.setraw(slave)  # no echo, no line editing: bytes pass as they are
        ends.append((master, slave, os.ttyname(slave)))
    print(json.dumps({"a": ends[0][2], "b": ends[1][2]}), flush=True)
    (ma, _, _), (mb, _, _) = ends
    other = {ma: mb, mb: ma}
    while True:
        ready, _, _ = select.select([ma, mb, sys.stdin.fileno()], [], [], 1.0)
        for fd in ready:
            if fd == sys.stdin.fileno():
                if not os.read(fd, 1024):
                    return 0
                continue
            try:
                data = os.read(fd, 65536)
            except OSError:
                continue
            view = memoryview(data)
            while view:
                try:
                    n = os.write(other[fd], view)
                except BlockingIOError:
                    continue
                except OSError:
                    break
                view = view[n:]


class NullModem:
    """The relay as a child process; `a` and `b` are its devices."""

    def __init__(self) -> None:
        self.proc = subprocess.Popen([sys.executable, "-m", "tests.transports.mavlink.null_modem"],
                                     cwd=ROOT, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                     text=True)
        assert self.proc.stdout is not None
        ends = json.loads(self.proc.stdout.readline())
        self.a, self.b = ends["a"], ends["b"]

    def close(self) -> None:
        if self.proc.stdin is not None:
            self.proc.stdin.close()
        try:
            self.proc.wait(timeout=5)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait(timeout=5)

    def __enter__(self) -> NullModem:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


if __name__ == "__main__":
    raise SystemExit(relay())
