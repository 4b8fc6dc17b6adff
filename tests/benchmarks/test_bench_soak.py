"""The soak's bookkeeping: which processes it measures and what it calls a crash."""

from __future__ import annotations

import os
import subprocess
import sys

from benchmarks import bench_soak


def test_the_process_tree_includes_children_and_grandchildren() -> None:
    code = "import subprocess, sys, time; p = subprocess.Popen([sys.executable, '-c', " \
           "'import time; time.sleep(30)']); print(p.pid, flush=True); time.sleep(30)"
    child = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    try:
        grandchild = int(child.stdout.readline())
        tree = bench_soak._descendants(os.getpid())
        assert {os.getpid(), child.pid, grandchild} <= set(tree)
        assert bench_soak._descendants(child.pid) == [child.pid, grandchild]
    finally:
        subprocess.run(["pkill", "-P", str(child.pid)], check=False)
        child.kill()
        child.wait()


def _samples(n: int, rss0: int = 100_000, step_kb: int = 0) -> list[dict]:
    return [{"t": 5.0 * i, "rss_kb": rss0 + step_kb * i, "fds": 18, "processes": 2,
             "log_bytes": 1000 * i} for i in range(n)]


def test_a_controller_that_crashed_or_an_error_verdict_is_a_crash() -> None:
    ok = bench_soak._report({"verdict": "pass", "realtime_factor": 1.0}, _samples(25), 3,
                            [0, -15, 0], 10, 0, 121.0, 120.0, "")
    assert ok["crashes"] == 0 and ok["targets"]["crashes"]["met"]
    seg = bench_soak._report({"verdict": "pass", "realtime_factor": 1.0}, _samples(25), 3,
                             [0, -11], 10, 0, 121.0, 120.0, "")
    assert seg["crashes"] == 1 and not seg["targets"]["crashes"]["met"]
    err = bench_soak._report({"verdict": "error", "realtime_factor": 1.0}, _samples(25), 3,
                             [0], 10, 1, 121.0, 120.0, "tail")
    assert err["crashes"] == 1 and err["hilbench_output_tail"] == "tail"


def test_memory_after_the_run_is_kept_apart_from_growth_during_it() -> None:
    samples = _samples(25, step_kb=10)  # 10 kB per 5 s = 120 kB per minute
    samples.append({"t": 125.0, "rss_kb": 900_000, "fds": 17, "processes": 2,
                    "log_bytes": 30_000})
    rep = bench_soak._report({"verdict": "pass", "realtime_factor": 0.98}, samples, 1, [0],
                             10, 0, 126.0, 120.0, "")
    assert abs(rep["rss_kb"]["growth_kb_per_min"] - 120.0) < 1e-6
    assert rep["rss_kb"]["after_run_max"] == 900_000 and rep["rss_kb"]["max"] < 900_000
    assert not rep["targets"]["realtime_factor"]["met"]  # 0.98 is outside 1.00 +/- 0.01
