"""When the plant worker dies without a result: the run still ends properly.

The supervisor (testbench.running.supervisor) calls `worker_died`, which names the cause
(the signal, or the exit code, and the last simulated time the worker reported through its
shared block), stops the controller's whole process group, recovers the log to its last
valid chunk as an indexed MCAP file (testbench.log.recover; the original bytes are kept as
`log.mcap.damaged`) and writes result.json with verdict `error` (or `aborted`, if a stop
signal was what ended the worker), metrics read from what the log kept.
"""

from __future__ import annotations

import json
import os
import signal
import time
from pathlib import Path
from typing import TYPE_CHECKING

from testbench.running.out_dir import OutputError, RunOutcome, describe
from testbench.running.progress import (
    LOG_CLOSED,
    RESULT_WRITTEN,
    STARTING,
    ProgressBlock,
    phase_name,
)
from testbench.scenario.schema import Scenario

if TYPE_CHECKING:  # the run's modules are imported only when a worker died (below)
    from testbench.log.recover import Recovery

CONTROLLER_GONE_S = 5.0  # how long the supervisor waits for the killed controller to go
MEMORY_SIGNALS = ("SIGSEGV", "SIGBUS", "SIGABRT")  # what a failed allocation ends in, often


def death_cause(exitcode: int | None, block: ProgressBlock,
                memory_limit_mb: float | None = None) -> str:
    """One sentence: how the worker ended and how far the plant got."""
    at = f"at t = {block.sim_s:.6g} s simulated"
    if block.phase == STARTING:
        at = "before the run started (loading or setting up the FMU)"
    elif block.phase >= RESULT_WRITTEN:
        at = "after the run ended (its result was written; while freeing the FMU)"
    elif block.phase >= LOG_CLOSED:
        at = f"after the loop ended at t = {block.sim_s:.6g} s (the log was closed)"
    if exitcode is not None and exitcode < 0:
        name = _signal_name(-exitcode)
        text = f"plant worker killed by {name} {at}"
        if name == "SIGKILL":
            text += (" (a SIGKILL from outside the testbench: possibly the kernel's "
                     "out-of-memory killer)")
        elif memory_limit_mb and name in MEMORY_SIGNALS:
            text += (f" (the worker's memory limit is {memory_limit_mb:g} MB: an allocation "
                     "that failed may be the cause)")
        return text
    return f"plant worker exited with code {exitcode} without a result {at}"


def _signal_name(signum: int) -> str:
    try:
        return signal.Signals(signum).name
    except ValueError:
        return f"signal {signum}"


def running(pid: int) -> bool:
    """Alive and not a zombie (an orphan's zombie stays until init reaps it)."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return stat.rsplit(")", 1)[1].split()[0] != "Z"


def stop_controller_group(pid: int, timeout_s: float = CONTROLLER_GONE_S) -> bool:
    """SIGKILL the controller's process group (it is started in its own session, so its
    pid is the group id, and a wrapper's children are in it too); True once it is gone.
    The kernel's PDEATHSIG has usually done it already: this is for what it cannot reach."""
    if pid <= 0:
        return True
    try:
        os.killpg(pid, signal.SIGKILL)
    except ProcessLookupError:
        return True
    except PermissionError:  # the group is gone and its id belongs to someone else now
        return True
    deadline = time.monotonic() + timeout_s
    while running(pid) and time.monotonic() < deadline:
        time.sleep(0.02)
    return not running(pid)


def worker_died(scenario: Scenario, out_dir: Path, block: ProgressBlock,
                exitcode: int | None, worker_pid: int, *, interrupted: str = "",
                grace_s: float = 0.0, memory_limit_mb: float | None = None) -> RunOutcome:
    """Write the run's ending for a worker that left no result; `interrupted`: the stop
    signal the supervisor forwarded (the worker did not end within `grace_s` of it)."""
    cause = death_cause(exitcode, block, memory_limit_mb)
    controller_pid = int(block.controller_pid)
    controller_gone = stop_controller_group(controller_pid)
    log_path = out_dir / "log.mcap"
    recovery, recovery_error = _recover(log_path)
    result_path = out_dir / "result.json"
    if block.phase >= RESULT_WRITTEN and result_path.exists():
        result = json.loads(result_path.read_text())
        result["verdict"] = "error"
        result["reasons"] = [*result.get("reasons", []), cause]
    else:
        result = _fresh_result(scenario, log_path, block, cause, controller_pid, interrupted,
                               grace_s)
    result["supervisor"] = {
        "worker_pid": worker_pid, "worker_exit": exitcode,
        "signal": _signal_name(-exitcode) if exitcode is not None and exitcode < 0 else None,
        "phase": phase_name(block), "last_sim_s": block.sim_s, "steps": int(block.steps),
        "controller_pid": controller_pid or None, "controller_stopped": controller_gone,
        "log_recovery": recovery.as_dict() if recovery else {"error": recovery_error},
    }
    try:
        out_dir.mkdir(parents=True, exist_ok=True)  # a worker may die before it made it
        result_path.write_text(json.dumps(result, indent=2) + "\n")
    except OSError as exc:
        raise OutputError(describe(out_dir, exc) + f" ({cause})") from None
    return RunOutcome(result, out_dir)


def _recover(log_path: Path) -> tuple[Recovery | None, str]:
    from testbench.log.recover import recover_log

    try:
        return recover_log(log_path), ""
    except OSError as exc:  # a full disk: the damaged log stays as it is, still readable
        return None, f"log not recovered: {exc.strerror or exc}"


def _fresh_result(scenario: Scenario, log_path: Path, block: ProgressBlock, cause: str,
                  controller_pid: int, interrupted: str, grace_s: float) -> dict:
    """result.json as the worker would have written it, from the log it left."""
    from testbench.running.loop import LoopStats
    from testbench.running.run import build_result, load_reference

    wall = time.monotonic() - block.loop_t0 if block.loop_t0 > 0 else 0.0
    stats = LoopStats(steps=int(block.steps), sim_s=float(block.sim_s), wall_s=wall)
    error = cause
    if interrupted:
        stats.aborted = (f"interrupted by {interrupted} at {block.sim_s:.6g} s of "
                         f"{scenario.duration:g} s simulated; the plant worker did not end "
                         f"within {grace_s:g} s and was stopped: {cause}")
        error = ""
    binding = scenario.binding
    assert binding is not None  # the scenario loader reads it
    pid = controller_pid or None
    try:
        reference = load_reference(scenario)
        result = build_result(scenario, binding, log_path, reference, stats, error, pid)
    except Exception as exc:  # noqa: BLE001 - the log may be too damaged for metrics
        result = build_result(scenario, binding, log_path, None, stats,
                              error or f"metrics not computed: {exc!r}", pid,
                              with_metrics=False)
    result["transport"] = {"kind": binding.transport}
    result["fmu_log"], result["fmu_log_dropped"], result["fmu_warnings"] = [], 0, []
    return result
