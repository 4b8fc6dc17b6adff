"""`hilbench audit` on a synthetic log of N messages: wall time and peak RSS of the audit.

The log is a long synthetic run with the real topic mix (plant state and step timing every
5 ms step, ODOMETRY / NAMED_VALUE_FLOAT / HIL_ACTUATOR_CONTROLS / HEARTBEAT frames on both
link directions with mild impairments, telemetry, inputs, events), written once with
``RunLogWriter`` by ``tests.testbench.audit_synth`` (the generator the audit's tests use).
The audit runs in a child process, as a user runs it; its peak RSS comes from ``os.wait4``
(that child only, not the benchmark's other children).

    python -m benchmarks.bench_audit [N]
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from tests.testbench.audit_synth import Impair, SynthConfig, write_log

TARGET_S = 10.0
PILOT_S = 20.0  # simulated seconds of a pilot run, to size the log


def _config(duration: float) -> SynthConfig:
    imp = Impair(loss=0.01, dup=0.005, reorder=0.005, corrupt=0.005)
    return SynthConfig(duration=duration, clock="realtime", rtf=1.0, seed=7, p_overrun=0.001,
                       to_controller=imp, to_plant=imp, failsafe_after=0.5)


def make_log(path: Path, n_messages: int) -> tuple[int, float]:
    """A log of about n_messages; returns (messages written, seconds it took)."""
    pilot = write_log(path, _config(PILOT_S))
    duration = max(1.0, PILOT_S * n_messages / pilot.messages)
    t0 = time.monotonic()
    truth = write_log(path, _config(duration))
    return truth.messages, time.monotonic() - t0


def time_audit(log: Path, json_out: Path) -> tuple[float, int, int]:
    """(wall s, peak RSS in KiB, exit code) of `hilbench audit LOG --json OUT` in a child."""
    argv = [sys.executable, "-m", "testbench.cli", "audit", str(log), "--json", str(json_out)]
    t0 = time.monotonic()
    proc = subprocess.Popen(argv, stdout=subprocess.DEVNULL)
    _, status, usage = os.wait4(proc.pid, 0)
    wall = time.monotonic() - t0
    proc.returncode = os.waitstatus_to_exitcode(status)
    return wall, int(usage.ru_maxrss), proc.returncode


def run(n_messages: int = 1_000_000) -> dict:
    with tempfile.TemporaryDirectory(prefix="hilbench-audit-") as tmp:
        log = Path(tmp) / "log.mcap"
        written, gen_s = make_log(log, n_messages)
        wall, rss_kib, rc = time_audit(log, Path(tmp) / "audit.json")
        report = json.loads((Path(tmp) / "audit.json").read_text()) if rc == 0 else {}
        size = log.stat().st_size
    met = rc == 0 and wall <= TARGET_S
    return {
        "messages": written, "log_bytes": size, "generate_s": gen_s, "audit_s": wall,
        "messages_per_s": written / wall if wall > 0 else None,
        "peak_rss_mib": rss_kib / 1024, "exit_code": rc,
        "audited_messages": report.get("log", {}).get("messages"),
        "targets": {"audit_s": {"value": wall, "target": TARGET_S, "met": met}},
    }


if __name__ == "__main__":
    n = int(sys.argv[1]) if len(sys.argv) > 1 else 1_000_000
    print(json.dumps(run(n), indent=2))
