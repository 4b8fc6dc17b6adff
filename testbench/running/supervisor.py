"""A supervised run: the plant (FMU and loop) in a worker process, watched by the process
that started it, so the run always ends properly whatever the worker does.

Why a worker: an FMU is foreign native code. A segfault, an abort() or the kernel's
out-of-memory killer inside it would otherwise take the testbench down with no result.json,
a log without its index and, until PDEATHSIG caught it, the controller running on. Here:

- the worker runs `testbench.running.run.run_scenario` unchanged, and in every normal ending
  (pass, fail, error, aborted) writes result.json and the log itself, exactly as an
  in-process run does; it sends the result (or the exception a bad input raised) back over
  a pipe, so the caller sees what it would have seen in-process;
- if it dies without a result, `testbench.running.crash.worker_died` writes the ending:
  verdict `error` naming the signal and the last simulated time (from the shared block of
  `testbench.running.progress`), the controller's process group killed, the log recovered;
- SIGINT and SIGTERM of the supervisor (`handle_signals`, the `hilbench run` command) are
  forwarded to the worker, whose own handling (testbench.running.interrupt) ends the run as
  `aborted`; if it has not ended within `grace_s`, it is killed and the supervisor writes
  the aborted result itself.

How it starts: `fork`, when this process has one thread (the CLI, a campaign's pool worker):
the child has the loaded scenario already, for a few milliseconds. The worker starts the
controller at once (`EarlyStart`), then imports the run's modules (this module does not: so
the controller's start overlaps them instead of following them). The fork happens before any
thread of the run exists: the log writer's flush thread, the realtime forwarder and the
transport's threads all start in the worker. A process with other threads (a Dask worker, an
application embedding hilbench) gets `spawn`, which costs an interpreter start and the
imports (about 0.3 s). The worker asks the kernel to SIGKILL it if the supervisor dies
(PR_SET_PDEATHSIG), like the controller.
"""

from __future__ import annotations

import multiprocessing
import os
import resource
import signal
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from multiprocessing.connection import Connection, wait
from pathlib import Path
from types import FrameType
from typing import Any

from testbench.running.controller_process import EarlyStart, set_pdeathsig
from testbench.running.crash import stop_controller_group, worker_died
from testbench.running.interrupt import StopSignals
from testbench.running.out_dir import RunOutcome
from testbench.running.progress import ProgressBlock, SharedProgress
from testbench.scenario.schema import Scenario

GRACE_S = 20.0  # from a forwarded stop signal to killing the worker
POLL_S = 0.5  # the supervisor's wake-up while it waits: it uses no CPU in between
MB = 1 << 20


@dataclass(frozen=True)
class WorkerJob:
    """What the worker needs (picklable, for `spawn`)."""

    scenario: Scenario
    out_dir: Path
    external: bool
    say: Callable[[str], Any]
    handle_signals: bool
    clear_previous: bool
    parent_pid: int
    memory_limit_mb: float | None = None


def start_method() -> str:
    """`fork` in a single-threaded process (fast, everything already loaded), else `spawn`
    (forking a threaded process can copy a lock some other thread holds)."""
    return "fork" if threading.active_count() == 1 else "spawn"


def run_supervised(scenario: Scenario, out_dir: Path, external: bool = False,
                   say: Callable[[str], Any] = print, handle_signals: bool = False,
                   clear_previous: bool = False, memory_limit_mb: float | None = None,
                   grace_s: float = GRACE_S, start: str | None = None,
                   watch: Callable[[ProgressBlock], None] | None = None) -> RunOutcome:
    """`run_scenario` in a worker process; same arguments, same outcome, same exceptions,
    and a result.json for every way the worker can end. `memory_limit_mb`: the worker's
    address-space limit (RLIMIT_AS; default the scenario's `[run] memory_limit_mb`), so a
    leaking FMU ends as an `error` run. `start`: the start method (default `start_method()`).
    `watch`: called with the shared block each time the supervisor wakes (every POLL_S) while
    the worker runs: `hilbench run`'s progress line."""
    memory_limit_mb = memory_limit_mb or scenario.memory_limit_mb or None
    method = start or start_method()
    ctx: Any = multiprocessing.get_context(method)
    shared = SharedProgress()
    block = shared.block
    recv, send = ctx.Pipe(duplex=False)
    job = WorkerJob(scenario, out_dir, external, say, handle_signals, clear_previous,
                    os.getpid(), memory_limit_mb)
    proc = ctx.Process(target=worker_main, args=(job, shared, send), name="hilbench-plant")
    forward = _Forward() if handle_signals else None
    try:
        message = _supervise(proc, method, shared, send, recv, forward, grace_s, watch)
        if message is not None:
            kind, payload = message
            if kind == "raise":
                raise payload
            return RunOutcome(payload, out_dir)
        # the handlers stay until the ending is written: a Ctrl-C now is only noted
        return worker_died(scenario, out_dir, block, proc.exitcode, proc.pid or 0,
                           interrupted=forward.received if forward and forward.killed else "",
                           grace_s=grace_s, memory_limit_mb=memory_limit_mb)
    finally:
        if forward is not None:
            forward.restore()


def _supervise(proc: Any, method: str, shared: SharedProgress, send: Connection,
               recv: Connection, forward: _Forward | None,
               grace_s: float,
               watch: Callable[[ProgressBlock], None] | None = None) -> tuple[str, Any] | None:
    """Start the worker, wait for it and reap it; its message, if it sent one."""
    try:
        with _blocked(forward is not None), _may_have_children():
            proc.start()  # signals blocked: none is lost before both sides handle them
            if forward is not None:
                forward.install(proc.pid)
        if method == "fork":  # the mapping is inherited already: no file left behind
            shared.unlink()
        send.close()
        message = _wait(proc, recv, forward, grace_s,
                        (lambda: watch(shared.block)) if watch is not None else None)
    except BaseException:  # the caller is being stopped (a campaign's SIGTERM, Ctrl-C)
        _end_worker(proc, grace_s)
        stop_controller_group(int(shared.block.controller_pid))
        raise
    finally:
        shared.unlink()
        recv.close()
        if proc.pid is not None:  # it started
            proc.join()
        if forward is not None:
            forward.pid = 0  # reaped: its pid may belong to another process from now on
    return message


def _wait(proc: Any, recv: Connection, forward: _Forward | None,
          grace_s: float, tick: Callable[[], None] | None = None) -> tuple[str, Any] | None:
    """Until the worker exits: its message, if it sent one. After a forwarded stop signal,
    `grace_s` for it to end, then SIGKILL."""
    message = None
    listening = True
    while True:
        waits: list[Any] = [proc.sentinel, *([recv] if listening else [])]
        timeout = POLL_S
        if forward is not None and forward.at is not None and not forward.killed:
            left = forward.at + grace_s - time.monotonic()
            if left <= 0:
                forward.killed = True
                proc.kill()
            timeout = max(0.0, min(POLL_S, left))
        ready = wait(waits, timeout)
        if tick is not None:
            tick()
        if recv in ready:
            listening = False  # a message or EOF: the pipe has nothing more to say
            try:
                message = recv.recv()
            except (EOFError, OSError):
                pass
        if proc.sentinel in ready:
            if listening and recv.poll():
                try:
                    message = recv.recv()
                except (EOFError, OSError):
                    pass
            return message


def _end_worker(proc: Any, grace_s: float) -> None:
    """SIGTERM (its run ends aborted, cleanly), then SIGKILL after `grace_s`."""
    if proc.pid is None or proc.exitcode is not None:
        return
    proc.terminate()
    proc.join(grace_s)
    if proc.exitcode is None:
        proc.kill()
        proc.join()


class _Forward:
    """SIGINT and SIGTERM of the supervisor, passed on to the worker; the first one starts
    the grace period."""

    def __init__(self) -> None:
        self.pid = 0
        self.received = ""
        self.at: float | None = None
        self.killed = False
        self._old: dict[int, Any] = {}

    def install(self, pid: int) -> None:
        self.pid = pid
        if threading.current_thread() is threading.main_thread():
            for sig in StopSignals.SIGNALS:
                self._old[sig] = signal.signal(sig, self._on_signal)

    def restore(self) -> None:
        for sig, old in self._old.items():
            signal.signal(sig, old)
        self._old.clear()

    def _on_signal(self, signum: int, frame: FrameType | None) -> None:
        if not self.received:
            self.received = signal.Signals(signum).name
            self.at = time.monotonic()
        if not self.pid:
            return
        try:
            os.kill(self.pid, signum)
        except ProcessLookupError:
            pass


class _may_have_children:
    """A daemonic process (a Dask worker under its nanny) may not start multiprocessing
    children; the rule is there so that none outlives it, which PDEATHSIG sees to here."""

    def __enter__(self) -> None:
        self.me = multiprocessing.current_process()
        self.daemon = self.me.daemon
        if self.daemon:
            self.me.daemon = False

    def __exit__(self, *_: Any) -> None:
        if self.daemon:
            self.me.daemon = True


class _blocked:
    """SIGINT and SIGTERM blocked (main thread only) while the worker starts: they stay
    pending and arrive once the handlers are in (the worker's StopSignals unblocks them)."""

    def __init__(self, active: bool) -> None:
        self.active = active and threading.current_thread() is threading.main_thread()

    def __enter__(self) -> None:
        if self.active:
            signal.pthread_sigmask(signal.SIG_BLOCK, StopSignals.SIGNALS)

    def __exit__(self, *_: Any) -> None:
        if self.active:
            signal.pthread_sigmask(signal.SIG_UNBLOCK, StopSignals.SIGNALS)


# --- the worker side ------------------------------------------------------------------------


def worker_main(job: WorkerJob, shared: SharedProgress, conn: Connection) -> None:
    """The plant worker: the run as in-process, its result (or exception) sent back."""
    block: ProgressBlock = shared.block
    set_pdeathsig(signal.SIGKILL, job.parent_pid)
    if job.handle_signals:  # until the run's own StopSignals takes over (not SIG_IGN: the
        for sig in StopSignals.SIGNALS:  # controller it starts must get the default)
            signal.signal(sig, _noted)
    limit_memory(job.memory_limit_mb)
    message: tuple[str, Any]
    early = None
    try:
        if not job.external:  # the controller starts now, the run's imports beside it
            early = EarlyStart.begin(job.scenario, job.out_dir)
            if early is not None:  # should this process die, the supervisor stops it
                block.controller_pid = early.process.pid
        from testbench.running.run import run_scenario  # the run's modules: after that

        outcome = run_scenario(job.scenario, job.out_dir, external=job.external, say=job.say,
                               handle_signals=job.handle_signals,
                               clear_previous=job.clear_previous, progress=block, early=early)
        message = ("result", outcome.result)
    except BaseException as exc:  # noqa: BLE001 - handed to the parent, which raises it
        message = ("raise", exc)
    finally:  # stopped before the run took it (e.g. interrupted during the imports)
        if early is not None and not early.taken:
            early.discard()
    try:
        conn.send(message)
    except Exception as exc:  # noqa: BLE001 - an exception that does not pickle
        from hil.errors import HilError

        conn.send(("raise", HilError(f"{type(message[1]).__name__}: {message[1]} ({exc})")))
    conn.close()


def _noted(signum: int, frame: FrameType | None) -> None:
    """A stop signal before or after the run's own handling: the run notes it itself."""


def limit_memory(limit_mb: float | None) -> None:
    """Soft RLIMIT_AS of this process (the hard limit stays, so the controller it starts
    gets its own back: testbench.running.controller_process)."""
    if not limit_mb:
        return
    _, hard = resource.getrlimit(resource.RLIMIT_AS)
    soft = int(limit_mb * MB)
    if hard != resource.RLIM_INFINITY:
        soft = min(soft, hard)
    resource.setrlimit(resource.RLIMIT_AS, (soft, hard))
