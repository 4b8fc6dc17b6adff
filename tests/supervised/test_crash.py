"""A plant worker that dies (segfault, abort, SIGKILL, exit without a result) still ends the
run properly: result.json with verdict `error` naming the cause and the last simulated time,
the log recovered as an indexed MCAP file (the original kept), no controller left, exit 1."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from mcap.reader import make_reader

from testbench.log.reader import read_log, scan_log

ROOT = Path(__file__).parents[2]
TIMEOUT_S = 180


def hilbench(*args: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "testbench.cli", *args], cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def running(pid: int) -> bool:
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return stat.rsplit(")", 1)[1].split()[0] != "Z"


def wait_gone(pids: list[int], timeout: float = 10.0) -> list[int]:
    """Poll until none of `pids` runs (or the timeout); those still running."""
    deadline = time.monotonic() + timeout
    while any(running(p) for p in pids) and time.monotonic() < deadline:
        time.sleep(0.05)
    return [p for p in pids if running(p)]


def children(pid: int) -> list[int]:
    try:
        text = Path(f"/proc/{pid}/task/{pid}/children").read_text()
    except OSError:
        return []
    return [int(p) for p in text.split()]


def kill_all(pids: list[int]) -> None:
    for pid in pids:
        try:
            os.kill(pid, signal.SIGKILL)
        except ProcessLookupError:
            pass


def indexed_topics(log: Path) -> dict[str, int]:
    """Message counts per topic from the mcap library's seeking reader (needs the summary)."""
    with open(log, "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None and summary.statistics is not None
    topics = {ch.id: ch.topic for ch in summary.channels.values()}
    return {topics[cid]: n for cid, n in summary.statistics.channel_message_counts.items()}


def finished(proc: subprocess.Popen) -> tuple[str, str]:
    try:
        return proc.communicate(timeout=TIMEOUT_S)
    except subprocess.TimeoutExpired:
        proc.kill()
        raise


def controller_pid(result: dict) -> int:
    pid = result["controller"]["pid"] or result["supervisor"]["controller_pid"]
    assert pid
    return int(pid)


def test_segfault_mid_run_is_an_error_with_a_recovered_log(crash_scenario, tmp_path):
    out = tmp_path / "run"
    proc = hilbench("run", str(crash_scenario("segv", crash_at=3.42)), "--out", str(out))
    stdout, stderr = finished(proc)
    result = json.loads((out / "result.json").read_text())
    pid = controller_pid(result)
    try:
        assert proc.returncode == 1, (stdout, stderr)
        assert "Traceback" not in stdout + stderr
        assert result["verdict"] == "error"
        reason = result["reasons"][0]
        assert "plant worker killed by SIGSEGV at t = 3.4" in reason, reason
        assert 3.40 <= result["sim_s"] <= 3.45
        assert result["supervisor"]["signal"] == "SIGSEGV"
        assert "ERROR" in stdout
        # the log: indexed, with the state up to its last complete chunk, original kept
        log, damaged = out / "log.mcap", out / "log.mcap.damaged"
        assert damaged.exists()
        counts = indexed_topics(log)
        states = [m.data["t"] for m in read_log(log, ["/plant/state"])]
        assert counts["/plant/state"] == len(states) > 0
        assert 0 < states[-1] <= 3.42 + 1e-9
        assert states == sorted(states)
        kept = scan_log(damaged)
        assert kept.truncated and not scan_log(log).skipped and scan_log(log).closed
        assert kept.message_counts == scan_log(log).message_counts
        assert result["supervisor"]["log_recovery"]["recovered"]
        # no controller left: by pid, polled for up to a second after the run ended
        assert wait_gone([pid], timeout=1.0) == []
    finally:
        kill_all([pid])


@pytest.mark.parametrize(("kind", "signame"), [("abort", "SIGABRT"), ("exit", None)])
def test_abort_and_exit_without_a_result_are_errors(crash_scenario, tmp_path, kind, signame):
    out = tmp_path / "run"
    proc = hilbench("run", str(crash_scenario(kind, crash_at=1.0)), "--out", str(out))
    stdout, stderr = finished(proc)
    result = json.loads((out / "result.json").read_text())
    pid = controller_pid(result)
    try:
        assert proc.returncode == 1, (stdout, stderr)
        assert result["verdict"] == "error"
        reason = result["reasons"][0]
        if signame:
            assert f"killed by {signame} at t = 0.995 s simulated" in reason, reason
        else:
            assert "exited with code 3 without a result at t = 0.995" in reason, reason
        assert indexed_topics(out / "log.mcap")
        assert wait_gone([pid], timeout=1.0) == []
    finally:
        kill_all([pid])


def test_sigkill_of_the_worker_is_an_error_naming_sigkill(crash_scenario, tmp_path):
    """As the OOM killer would: the worker (the child of `hilbench run`) gets SIGKILL."""
    out = tmp_path / "run"
    scenario = crash_scenario("none", clock="realtime", duration=60.0, flush=0.25)
    proc = hilbench("run", str(scenario), "--out", str(out))
    deadline = time.monotonic() + TIMEOUT_S
    while time.monotonic() < deadline:  # until the loop runs: a state in the log
        assert proc.poll() is None, proc.communicate()
        if (out / "log.mcap").exists() and \
                scan_log(out / "log.mcap").message_counts.get("/timing/step", 0) > 100:
            break
        time.sleep(0.1)
    workers = children(proc.pid)
    assert len(workers) == 1, workers
    os.kill(workers[0], signal.SIGKILL)
    stdout, stderr = finished(proc)
    result = json.loads((out / "result.json").read_text())
    pid = controller_pid(result)
    try:
        assert proc.returncode == 1, (stdout, stderr)
        assert result["verdict"] == "error"
        assert "plant worker killed by SIGKILL" in result["reasons"][0]
        assert "out-of-memory" in result["reasons"][0]
        assert 0 < result["sim_s"] < 60
        assert indexed_topics(out / "log.mcap")["/plant/state"] > 0
        assert wait_gone([pid], timeout=1.0) == []
    finally:
        kill_all([pid])
