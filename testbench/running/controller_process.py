"""The controller as its own OS process: start from a command line, watch, stop for sure."""

from __future__ import annotations

import ctypes
import functools
import os
import resource
import signal
import string
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

from hil.endpoint import LIFELINE_ENV, SAMPLE_DONE_ENV, START_ENV
from hil.errors import ControllerError

PR_SET_PDEATHSIG = 1  # linux/prctl.h

PLACEHOLDERS = ("python", "binding", "reference", "seed", "period", "link")
MAX_ARGS = 256  # words of a controller command
MAX_ARG_CHARS = 8192  # characters of one word


def command_problem(arg: object) -> str | None:
    """What is wrong with one word of a controller command (None: nothing): a string without
    NUL of at most MAX_ARG_CHARS, whose placeholders are `{name}` of a known name only (no
    attribute, index, conversion or format spec); `{{` and `}}` are literal braces."""
    if not isinstance(arg, str):
        return "a string"
    if "\0" in arg:
        return "a word without NUL characters"
    if len(arg) > MAX_ARG_CHARS:
        return f"a word of at most {MAX_ARG_CHARS} characters"
    try:
        fields = list(string.Formatter().parse(arg))
    except ValueError:
        return ("balanced placeholders such as {binding} (write {{ and }} for literal "
                "braces)")
    for _, name, spec, conversion in fields:
        if name is None:
            continue
        if name not in PLACEHOLDERS or spec or conversion:
            return (f"placeholders by name only, one of {{{'}, {'.join(PLACEHOLDERS)}}} "
                    "(write {{ and }} for literal braces)")
    return None


def expand_command(command: tuple[str, ...], values: dict[str, str]) -> list[str]:
    """Fill the placeholders a scenario may use: {python}, {binding}, {reference}, ...; by
    name only (no attribute or index access), so a command cannot reach into an object."""
    known = {"python": sys.executable, **values}
    out = []
    for arg in command:
        bad = command_problem(arg)
        if bad is not None:
            raise ControllerError(f"controller.command: {arg[:200]!r}: expected {bad}")
        parts = []
        for literal, name, _, _ in string.Formatter().parse(arg):
            parts.append(literal)
            if name is None:
                continue
            if name not in known:
                raise ControllerError(f"controller.command: unknown placeholder {{{name}}} in "
                                      f"{arg!r}; known: {', '.join(sorted(known))}")
            parts.append(str(known[name]))
        out.append("".join(parts))
    return out


@functools.cache
def _prctl() -> Callable[..., int] | None:
    """libc's prctl from the process's own symbols: `ctypes.util.find_library` would run
    `ldconfig -p` in a subprocess (5 ms quiet, more forked from a big process) on each
    start of a worker and of a controller."""
    if not sys.platform.startswith("linux"):
        return None
    try:
        return ctypes.CDLL(None, use_errno=True).prctl
    except (OSError, AttributeError):
        try:
            return ctypes.CDLL("libc.so.6", use_errno=True).prctl
        except (OSError, AttributeError):
            return None


def set_pdeathsig(sig: signal.Signals, parent: int) -> None:
    """This process gets `sig` when its parent dies (Linux PR_SET_PDEATHSIG); it exits now
    if the parent `parent` is already gone. For a plant worker (testbench.running.supervisor)."""
    prctl = _prctl()
    if prctl is not None:
        prctl(PR_SET_PDEATHSIG, int(sig), 0, 0, 0)
    if os.getppid() != parent:
        os._exit(1)


def _die_with_parent() -> Callable[[], None]:
    """A `preexec_fn` that makes the kernel SIGKILL the child when this process dies (Linux
    PR_SET_PDEATHSIG), so even a SIGKILLed testbench leaves no controller behind. SIGKILL,
    not SIGTERM: a controller paused by a fault (SIGSTOP) would never act on a SIGTERM.
    It also gives the controller back the address space a plant worker's memory limit
    took (only the soft limit is lowered there), and unblocks SIGINT and SIGTERM: a plant
    worker starts with them blocked until its run takes them over, and a controller started
    early, before that, would inherit the mask through exec and ignore `stop()`'s SIGTERM
    (found in review). Everything is looked up before the fork: the child only calls into
    libc."""
    prctl = _prctl()
    parent = os.getpid()
    getppid, kill_self = os.getppid, os._exit
    soft, hard = resource.getrlimit(resource.RLIMIT_AS)
    setrlimit, rlimit_as = resource.setrlimit, resource.RLIMIT_AS
    sigmask, unblock = signal.pthread_sigmask, (signal.SIG_UNBLOCK, (signal.SIGINT, signal.SIGTERM))

    def preexec() -> None:
        sigmask(*unblock)
        if soft != hard:
            setrlimit(rlimit_as, (hard, hard))
        if prctl is None:
            return
        prctl(PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0)
        if getppid() != parent:  # the parent died before prctl took effect
            kill_self(1)

    return preexec


class ControllerProcess:
    """One controller process; its stdout and stderr go to a file in the run folder.

    It cannot outlive the testbench: the kernel kills it when its parent dies (Linux), and it
    holds the read end of a pipe (the lifeline) whose write end only this process has, so the
    endpoint sees EOF as soon as the testbench is gone, even through a wrapper script."""

    def __init__(self, argv: list[str], log_path: Path, cwd: Path | None = None,
                 sample_done: bool = False, gated: bool = False) -> None:
        """`sample_done` (lockstep): a pipe on which a controller that answers only on
        events says "no command this sample" (`done_fd`, testbench/timing/done.py).
        `gated`: started before the plant is ready, the controller's endpoint says BOOT
        only once `release()` is called (START_ENV: a pipe it waits on), so it announces
        itself when it would have had it been started then, and the log stays the same."""
        self.argv = argv
        self.log_path = log_path
        self._log = open(log_path, "wb")  # noqa: SIM115 - closed in stop()
        read_end, self._lifeline = os.pipe()  # both non-inheritable (PEP 446)
        env = {**os.environ, LIFELINE_ENV: str(read_end)}
        env.pop(SAMPLE_DONE_ENV, None)
        env.pop(START_ENV, None)
        keep = [read_end]
        self._gate = -1
        if gated:
            gate_read, self._gate = os.pipe()
            env[START_ENV] = str(gate_read)
            keep.append(gate_read)
        self.done_fd: int | None = None
        if sample_done:
            self.done_fd, done_write = os.pipe()
            env[SAMPLE_DONE_ENV] = str(done_write)
            keep.append(done_write)
        try:
            self.proc = subprocess.Popen(argv, stdout=self._log, stderr=subprocess.STDOUT,
                                         stdin=subprocess.DEVNULL, cwd=cwd, env=env,
                                         pass_fds=tuple(keep), start_new_session=True,
                                         preexec_fn=_die_with_parent())
        except OSError as exc:
            self._log.close()
            os.close(self._lifeline)
            if self._gate >= 0:
                os.close(self._gate)
            if self.done_fd is not None:
                os.close(self.done_fd)
            raise ControllerError(f"cannot start controller {argv[0]!r}: {exc.strerror}") from exc
        finally:
            for fd in keep:
                os.close(fd)

    @property
    def pid(self) -> int:
        return self.proc.pid

    def release(self) -> None:
        """A gated controller may say BOOT from now on (closing the gate's write end)."""
        if self._gate >= 0:
            os.close(self._gate)
            self._gate = -1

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
        """Wait briefly for a clean exit, then SIGTERM, then SIGKILL the process group. A
        gated controller never released is still waiting to start: no exit to wait for."""
        try:
            if self.alive():
                self._signal(signal.SIGCONT)  # a paused process cannot exit
                try:
                    self.proc.wait(timeout=0.0 if self._gate >= 0 else grace_s)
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
        self.release()
        if self._lifeline >= 0:
            os.close(self._lifeline)
            self._lifeline = -1
        if self.done_fd is not None:
            os.close(self.done_fd)
            self.done_fd = None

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


# --- the command line a run gives its controller, and its early start ------------------------

CONTROLLER_LOG = "controller.log"  # the controller's stdout and stderr, in the run folder


def reference_arg(scenario: Any) -> str:
    """The reference as one command-line word: name[:key=value,...]."""
    ref = {k: v for k, v in scenario.reference.items() if k != "source"}
    name = ref.pop("name", "")
    return name + (":" + ",".join(f"{k}={v}" for k, v in ref.items()) if ref else "")


def controller_argv(scenario: Any, binding_path: Path, address: str) -> list[str]:
    """The scenario's controller command, placeholders filled, and the link arguments."""
    argv = expand_command(scenario.controller.command,
                          {"binding": str(binding_path), "reference": reference_arg(scenario),
                           "seed": str(scenario.seed), "period": str(scenario.controller.period),
                           "link": address})
    return argv + ["--link", address, "--binding", str(binding_path),
                   "--period", str(scenario.controller.period)]


class EarlyStart:
    """The controller started as a plant worker begins, before the run's own imports and
    the plant's set-up, so its interpreter start and solver build overlap them instead of
    following them (`docs/architecture.md`, start and stop). The transport binds the plant's
    end first (`prebind`: only it knows the address to give); the controller waits to say
    BOOT until the run, where it used to start it, calls `release()`; the log is the same.

    Used only when nothing needs deciding first: a transport that can bind early (MAVLink
    over UDP), a controller the testbench starts, an output folder without a previous run's
    files (none to clear before the controller's log is opened). `discard()` undoes it all
    when the run stops before it took the controller (a configuration error found once the
    FMU is read): the controller stopped, its log and any folder made for it removed."""

    def __init__(self, process: ControllerProcess, link: Any, address: str,
                 created: list[Path]) -> None:
        self.process, self.link, self.address = process, link, address
        self._created = created
        self.taken = False

    @classmethod
    def begin(cls, scenario: Any, out_dir: Path) -> EarlyStart | None:
        """Start it if the run allows (see the class); None: the run starts it as before."""
        from hil import transports
        from testbench.running.out_dir import run_files

        binding = scenario.binding
        if binding is None or (out_dir.exists() and (not out_dir.is_dir() or run_files(out_dir))):
            return None
        prebind = getattr(transports.get(binding.transport), "prebind", None)
        if prebind is None:
            return None
        created = [d for d in (out_dir, *out_dir.parents) if not d.exists()]
        link = None
        try:
            out_dir.mkdir(parents=True, exist_ok=True)
            bound = prebind(scenario.link.address, scenario.link.options)
            if bound is None:
                _remove_dirs(created)
                return None
            link, address = bound
            argv = controller_argv(scenario, binding.path, address)
            process = ControllerProcess(argv, out_dir / CONTROLLER_LOG,
                                        sample_done=scenario.clock == "lockstep", gated=True)
        except Exception:  # noqa: BLE001 - the run finds and reports it as it always did
            if link is not None:
                link.close()
            try:  # opened before a spawn that failed
                (out_dir / CONTROLLER_LOG).unlink(missing_ok=True)
            except OSError:  # no such folder (under a file, say): the run reports it
                pass
            _remove_dirs(created)
            return None
        return cls(process, link, address, created)

    def take(self) -> ControllerProcess:
        """The run takes the controller over (and the link, through the transport)."""
        self.taken = True
        return self.process

    def discard(self) -> None:
        """The run ended before it took the controller: nothing of the start is left."""
        if self.taken:
            return
        self.taken = True
        self.process.kill()
        self.process.stop(grace_s=0.0)
        self.link.close()
        try:
            self.process.log_path.unlink()
        except OSError:
            pass
        _remove_dirs(self._created)


def _remove_dirs(created: list[Path]) -> None:
    """The folders made for an early start, deepest first, each only if still empty."""
    for d in created:
        try:
            d.rmdir()
        except FileNotFoundError:  # a mkdir that stopped short of it
            continue
        except OSError:
            return
