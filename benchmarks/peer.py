"""The round-trip benchmarks' child process: wait for its first hello before timing."""

from __future__ import annotations

import subprocess
import time
from collections.abc import Callable

from hil.link import Frame, Link


def await_hello(link: Link, child: subprocess.Popen, is_hello: Callable[[Frame], bool],
                who: str, hello: str, timeout: float) -> None:
    """Return once `child` has said `hello` on `link`; raise if it exits or stays silent."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if child.poll() is not None:
            raise RuntimeError(f"{who} exited with {child.returncode} before its first {hello}")
        frame = link.recv(0.2)
        if frame is not None and is_hello(frame):
            return
    raise RuntimeError(f"no {hello} from the {who} within {timeout} s")
