"""The controller as its own OS process: start from a command line, watch, stop for sure."""

from __future__ import annotations

import ctypes
import ctypes.util
import os
import signal
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

from hil.endpoint import LIFELINE_ENV
from hil.errors import ControllerError

PR_SET_PDEATHSIG = 1  # linux/prctl.h


def expand_command(command: tuple[str, ...], values: dict[str, str]) -> list[str]:
    """Fill the placeholders a scenario may use: {python}, {binding}, {reference}, ..."""
    out = []
    for arg in command:
        try:
            out.append(arg.format(python=sys.executable, **values))
        except (KeyError, IndexError) as exc:
            raise ControllerError(f"controller.command: unknown placeholder {exc} in {arg!r}; "
                                  f"known: python, {', '.join(sorted(values))}") from None
    return out


def _die_with_parent() -> Callable[[], None] | None:
    """A `preexec_fn` that makes the kernel SIGKILL the child when this process dies (Linux
    PR_SET_PDEATHSIG), so even a SIGKILLed testbench leaves no controller behind. SIGKILL,
    not SIGTERM: a controller paused by a fault (SIGSTOP) would never act on a SIGTERM.
    Everything is looked up before the fork: the child only calls into libc."""
    if not sys.platform.startswith("linux"):
        return None
    try:
        prctl = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True).prctl
    except (OSError, AttributeError):
        return None
    parent = os.getpid()
    getppid, kill_self = os.getppid, os._exit

    def preexec() -> None:
        prctl(PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0)
        if getppid() != parent:  # the parent died before prctl took effect
            kill_self(1)

    return preexec


class ControllerProcess:
    """One controller process; its stdout and stderr go to a file in the run folder.

    It cannot outlive the testbench: the kernel kills it when its parent dies (Linux), and it
    holds the read end of a pipe (the lifeline) whose write end only this process has, so the
    endpoint sees EOF as soon as the testbench is gone, even through a wrapper script."""

    def __init__(self, argv: list[str], log_path: Path, cwd: Path | None = None) -> None:
        self.argv = argv
        self.log_path = log_path
        self._log = open(log_path, "wb")  # noqa: SIM115 - closed in stop()
        read_end, self._lifeline = os.pipe()  # both non-inheritable (PEP 446)
        env = {**os.environ, LIFELINE_ENV: str(read_end)}
        try:
            self.proc = subprocess.Popen(argv, stdout=self._log, stderr=subprocess.STDOUT,
                                         stdin=subprocess.DEVNULL, cwd=cwd, env=env,
                                         pass_fds=(read_end,), start_new_session=True,
                                         preexec_fn=_die_with_parent())
        except OSError as exc:
            self._log.close()
            os.close(self._lifeline)
            raise ControllerError(f"cannot start controller {argv[0]!r}: {exc.strerror}") from exc
        finally:
            os.close(read_end)

    @property
    def pid(self) -> int:
        return self.proc.pid

    def alive(self) -> bool:
        return self.proc.poll() is None

    def exit_reason(self) -> str:
        code = self.proc.poll()
        if code is None:
            return "running"
        if code < 0:
            return f"killed by signal {signal.Signals(-code).name}"
        return f"exited with code {code}"

    def tail(self, lines: int = 5) -> str:
        try:
            text = self.log_path.read_text(errors="replace").strip().splitlines()
        except OSError:
            return ""
        return "\n".join(text[-lines:])

    def stop(self, grace_s: float = 3.0) -> None:
        """Wait briefly for a clean exit, then SIGTERM, then SIGKILL the process group."""
        try:
            if self.alive():
                self._signal(signal.SIGCONT)  # a paused process cannot exit
                try:
                    self.proc.wait(timeout=grace_s)
                except subprocess.TimeoutExpired:
                    self._signal(signal.SIGTERM)
                    try:
                        self.proc.wait(timeout=grace_s)
                    except subprocess.TimeoutExpired:
                        self._signal(signal.SIGKILL)
                        self.proc.wait(timeout=grace_s)
        finally:
            self._log.close()
            self._close_lifeline()

    def _close_lifeline(self) -> None:
        if self._lifeline >= 0:
            os.close(self._lifeline)
            self._lifeline = -1

    def pause(self) -> None:
        self._signal(signal.SIGSTOP)

    def resume(self) -> None:
        self._signal(signal.SIGCONT)

    def kill(self) -> None:
        self._signal(signal.SIGKILL)
        try:
            self.proc.wait(timeout=5.0)
        except subprocess.TimeoutExpired:
            pass

    def _signal(self, sig: signal.Signals) -> None:
        try:
            os.killpg(self.proc.pid, sig)
        except ProcessLookupError:
            pass
