"""The controller as its own OS process: start from a command line, watch, stop for sure."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path

from hil.errors import ControllerError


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


class ControllerProcess:
    """One controller process; its stdout and stderr go to a file in the run folder."""

    def __init__(self, argv: list[str], log_path: Path, cwd: Path | None = None) -> None:
        self.argv = argv
        self.log_path = log_path
        self._log = open(log_path, "wb")  # noqa: SIM115 - closed in stop()
        try:
            self.proc = subprocess.Popen(argv, stdout=self._log, stderr=subprocess.STDOUT,
                                         stdin=subprocess.DEVNULL, cwd=cwd,
                                         start_new_session=True)
        except OSError as exc:
            self._log.close()
            raise ControllerError(f"cannot start controller {argv[0]!r}: {exc.strerror}") from exc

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
