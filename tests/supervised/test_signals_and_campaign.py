"""Stop signals under supervision, and a campaign whose FMU crashes in one case.

- SIGINT or SIGTERM to the `hilbench run` process alone (not its process group) is passed on
  to the plant worker: the run ends `aborted`, with an indexed log and result.json.
- A worker that cannot act on it (stuck inside an FMU call) is killed after the grace
  period, and the supervisor writes the aborted result itself.
- A campaign case whose FMU segfaults is an `error` case; the others still run.
"""

from __future__ import annotations

import json
import signal
import time

import pytest

from testbench.campaign.execute import run_campaign
from testbench.log.reader import scan_log

from .test_crash import (
    TIMEOUT_S,
    children,
    controller_pid,
    finished,
    hilbench,
    indexed_topics,
    kill_all,
    wait_gone,
)


def _wait_for_loop(proc, log, steps: int = 100) -> None:
    deadline = time.monotonic() + TIMEOUT_S
    while time.monotonic() < deadline:
        assert proc.poll() is None, proc.communicate()
        if log.exists() and scan_log(log).message_counts.get("/timing/step", 0) >= steps:
            return
        time.sleep(0.1)
    raise AssertionError(f"no {steps} steps in {log}")


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_a_stop_signal_to_the_supervisor_alone_aborts_cleanly(crash_scenario, tmp_path, sig):
    out = tmp_path / "run"
    proc = hilbench("run", str(crash_scenario("none", clock="realtime", duration=60.0,
                                              flush=0.25)), "--out", str(out))
    _wait_for_loop(proc, out / "log.mcap")
    proc.send_signal(sig)  # to the supervisor's pid only: it forwards to the worker
    stdout, stderr = finished(proc)
    result = json.loads((out / "result.json").read_text())
    pid = controller_pid(result)
    try:
        assert proc.returncode == 1, (stdout, stderr)
        assert "Traceback" not in stdout + stderr
        assert result["verdict"] == "aborted"
        assert f"interrupted by {sig.name}" in result["reasons"][0]
        assert "supervisor" not in result  # the worker wrote it, as an in-process run does
        summary = scan_log(out / "log.mcap")
        assert summary.closed and not summary.skipped
        assert not (out / "log.mcap.damaged").exists()
        assert wait_gone([pid], timeout=1.0) == []
    finally:
        kill_all([pid])


def test_a_worker_stuck_in_the_fmu_is_killed_after_the_grace_period(crash_scenario,
                                                                     tmp_path):
    out = tmp_path / "run"
    scenario = crash_scenario("hang", crash_at=2.0, clock="realtime", duration=60.0,
                              flush=0.1)
    proc = hilbench("run", str(scenario), "--out", str(out), "--stop-grace", "1")
    deadline = time.monotonic() + TIMEOUT_S
    while time.monotonic() < deadline:  # the loop is in the FMU for good once t = 2 s: the
        assert proc.poll() is None, proc.communicate()  # log's flush thread writes the state
        log = out / "log.mcap"  # at 1.995 s, the step into which it never finishes
        if log.exists() and (scan_log(log).last_log_time_s or 0) >= 1.99:
            break
        time.sleep(0.1)
    workers = children(proc.pid)
    proc.send_signal(signal.SIGINT)
    stdout, stderr = finished(proc)
    result = json.loads((out / "result.json").read_text())
    pid = controller_pid(result)
    try:
        assert proc.returncode == 1, (stdout, stderr)
        assert result["verdict"] == "aborted"
        reason = result["reasons"][0]
        assert "interrupted by SIGINT" in reason and "did not end within 1 s" in reason, reason
        assert "SIGKILL" in reason
        assert indexed_topics(out / "log.mcap")["/plant/state"] > 0
        assert wait_gone([pid, *workers], timeout=1.0) == []
    finally:
        kill_all([pid, *workers])


CAMPAIGN = '''
name = "crashy-campaign"
base = "{base}"
[set]
duration = 3.0
[matrix]
"plant.parameters.crash_kind" = [0, 1, 2]
"plant.parameters.crash_at" = [1.5]
'''


@pytest.mark.parametrize("backend", ["local", "dask"])
def test_a_campaign_case_whose_fmu_segfaults_is_an_error_and_the_rest_run(crash_scenario,
                                                                           tmp_path, backend):
    """Local pool workers fork their plant workers; a Dask worker (threads, daemonic) spawns
    them."""
    base = crash_scenario("none")
    path = tmp_path / "campaign.toml"
    path.write_text(CAMPAIGN.format(base=base))
    if backend == "local":
        doc, out = run_campaign(path, tmp_path / "out", jobs=2, progress=False, report=False)
    else:
        distributed = pytest.importorskip("distributed")
        with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=True,
                                      dashboard_address=None) as cluster:
            doc, out = run_campaign(path, tmp_path / "out", cluster=cluster.scheduler_address,
                                    progress=False, report=False)
    verdicts = sorted(c["verdict"] for c in doc["cases"])
    assert verdicts == ["error", "error", "pass"], doc["cases"]
    reasons = []
    for case in doc["cases"]:
        result = json.loads((out / "runs" / case["id"] / "result.json").read_text())
        reasons += result["reasons"][:1] if case["verdict"] == "error" else []
        assert indexed_topics(out / "runs" / case["id"] / "log.mcap")
    assert sorted(reasons) == [f"plant worker killed by {name} at t = 1.495 s simulated"
                               for name in ("SIGABRT", "SIGSEGV")]


def test_ctrl_c_at_a_terminal_reaches_both_and_the_run_is_aborted_once(crash_scenario,
                                                                        tmp_path):
    """A terminal's Ctrl-C signals the whole foreground process group: the supervisor and the
    worker both get SIGINT (the controller, in a session of its own, does not)."""
    import os
    import subprocess
    import sys

    from .test_crash import ROOT

    out = tmp_path / "run"
    scenario = crash_scenario("none", clock="realtime", duration=60.0, flush=0.25)
    proc = subprocess.Popen([sys.executable, "-m", "testbench.cli", "run", str(scenario),
                             "--out", str(out)], cwd=ROOT, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)
    _wait_for_loop(proc, out / "log.mcap")
    os.killpg(proc.pid, signal.SIGINT)
    stdout, stderr = finished(proc)
    result = json.loads((out / "result.json").read_text())
    pid = controller_pid(result)
    try:
        assert proc.returncode == 1, (stdout, stderr)
        assert "Traceback" not in stdout + stderr
        assert result["verdict"] == "aborted"
        assert result["reasons"][0].startswith("interrupted by SIGINT at ")
        assert scan_log(out / "log.mcap").closed
        assert wait_gone([pid], timeout=1.0) == []
    finally:
        kill_all([pid])
