"""Soak: a long realtime hovercraft run with the controller restarted and garbage on the link.

Why: leaks (memory, file descriptors, log bytes per minute that grow) and clock drift only
show over minutes, and only when the run is disturbed the way a bench is: a controller that
is restarted by hand and other traffic arriving at the plant's port. The run is the product
as a user starts it: `hilbench run --external` in its own process, the hovercraft NMPC
started, killed (SIGTERM) and started again beside it every `restart_s`, and a sender of
random datagrams (seeded) at `garbage_ratio` of the controller's frame rate. RSS and open
file descriptors are read from /proc for the `hilbench run` process and its descendants;
the real-time factor and the verdict come from the run's own `result.json`.
"""

from __future__ import annotations

import json
import os
import random
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

from benchmarks.bench_loop import REALTIME_RTF, REALTIME_TOL, target

REPO = Path(__file__).resolve().parent.parent
BINDING = REPO / "fmus" / "hovercraft" / "binding.toml"
PERIOD = 0.1
SAMPLE_EVERY_S = 5.0
FLUSH_PERIOD_S = 0.25  # the log writer's default (`[log] flush_period_s`)
CHUNK_INDEX_KB = 1.45  # a ChunkIndex with 14 channels' offsets, measured with tracemalloc

SCENARIO = """\
name = "hovercraft-soak"
description = "Soak: Case 1 in realtime, controller restarted by hand, garbage on the link"
duration = {duration}
clock = "realtime"
seed = 1

[plant]
binding = "{binding}"
step = 0.005
parameters = {{ uncertainty = 0.1, wind_on = 1, wave_on = 1 }}

[controller]
command = ["{{python}}", "-m", "controllers.hovercraft"]
period = {period}
startup_timeout = 120.0
response_timeout = 5.0

[reference]
name = "case1"

[link]
transport = "mavlink"
address = "udp:127.0.0.1:{port}"

[failsafe]
timeout = 0.3
action = "zero"

[criteria]
# restarts are part of the soak: the gaps may stall and miss deadlines; what is judged
# here is that the run survives them
max_controller_stalls = 1000
max_deadline_miss_ratio = 0.5
"""


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _descendants(root: int) -> list[int]:
    """`root` and every process below it (from /proc/*/stat parent ids)."""
    parent: dict[int, int] = {}
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                stat = Path(f"/proc/{entry}/stat").read_text()
            except OSError:
                continue
            parent[int(entry)] = int(stat.rsplit(")", 1)[1].split()[1])
    found, frontier = [root], [root]
    while frontier:
        kids = [p for p, pp in parent.items() if pp in frontier]
        found += kids
        frontier = kids
    return found


def _rss_kb(pid: int) -> int:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
    except OSError:
        pass
    return 0


def _fds(pid: int) -> int:
    try:
        return len(os.listdir(f"/proc/{pid}/fd"))
    except OSError:
        return 0


def sample_tree(root: int, log: Path) -> dict:
    pids = _descendants(root)
    return {"rss_kb": sum(_rss_kb(p) for p in pids), "fds": sum(_fds(p) for p in pids),
            "processes": len(pids), "log_bytes": log.stat().st_size if log.exists() else 0}


class Garbage(threading.Thread):
    """Random datagrams (1..300 bytes, seeded) to the plant's port at `rate_hz`."""

    def __init__(self, port: int, rate_hz: float, seed: int) -> None:
        super().__init__(daemon=True)
        self.addr, self.period, self.rng = ("127.0.0.1", port), 1.0 / rate_hz, random.Random(seed)
        self.sent, self.stop = 0, threading.Event()

    def run(self) -> None:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            nxt = time.monotonic()
            while not self.stop.wait(max(0.0, nxt - time.monotonic())):
                data = self.rng.randbytes(self.rng.randint(1, 300))
                if self.rng.random() < 0.5:  # half of them look like MAVLink 2 at first
                    data = b"\xfd" + data
                try:
                    s.sendto(data, self.addr)
                    self.sent += 1
                except OSError:
                    pass
                nxt += self.period


def _controller(port: int, log_file) -> subprocess.Popen:
    cmd = [sys.executable, "-m", "controllers.hovercraft", "--link", f"udp:127.0.0.1:{port}",
           "--binding", str(BINDING), "--reference", "case1", "--period", str(PERIOD),
           "--idle-timeout", "5"]
    return subprocess.Popen(cmd, stdout=log_file, stderr=subprocess.STDOUT, cwd=REPO)


def _per_minute(samples: list[dict], key: str, start: float, end: float) -> float | None:
    """Growth of `key` per minute between the samples nearest `start` and `end` (s)."""
    def near(t: float) -> dict:
        return min(samples, key=lambda s: abs(s["t"] - t))
    a, b = near(start), near(end)
    return (b[key] - a[key]) / ((b["t"] - a["t"]) / 60.0) if b["t"] > a["t"] else None


def _stop_controller(proc: subprocess.Popen) -> int | None:
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
    return proc.returncode


def run(duration: float = 600.0, restart_s: float = 60.0, garbage_ratio: float = 0.1,
        frames_per_sample: float = 6.0, seed: int = 7) -> dict:
    """The soak; `frames_per_sample` (the controller's frames per sample, telemetry + the
    command) sets the garbage rate before the run, the actual ratio is reported from the
    run's counts."""
    with tempfile.TemporaryDirectory(prefix="hilbench-soak-") as tmp:
        d = Path(tmp)
        port = free_udp_port()
        scen = d / "soak.toml"
        scen.write_text(SCENARIO.format(duration=float(duration), binding=BINDING,
                                        period=PERIOD, port=port))
        out = d / "run"
        ctrl_log = (d / "controllers.log").open("w")
        run_log = (d / "hilbench.log").open("w")
        hb = subprocess.Popen([sys.executable, "-m", "testbench.cli", "run", str(scen),
                               "--external", "--out", str(out)], stdout=run_log,
                              stderr=subprocess.STDOUT, cwd=REPO)
        garbage = Garbage(port, garbage_ratio * frames_per_sample / PERIOD, seed)
        ctrl = _controller(port, ctrl_log)
        t0, samples, restarts, exits = time.monotonic(), [], 0, []
        next_restart, next_sample = t0 + restart_s, t0
        garbage_started = False
        try:
            while hb.poll() is None:
                now = time.monotonic()
                if not garbage_started and (out / "log.mcap").exists():
                    garbage.start()
                    garbage_started = True
                if now >= next_sample:
                    samples.append({"t": now - t0, **sample_tree(hb.pid, out / "log.mcap")})
                    next_sample += SAMPLE_EVERY_S
                if now >= next_restart and now - t0 < duration - restart_s / 2:
                    exits.append(_stop_controller(ctrl))
                    ctrl = _controller(port, ctrl_log)
                    restarts += 1
                    next_restart += restart_s
                time.sleep(0.2)
        finally:
            garbage.stop.set()
            exits.append(_stop_controller(ctrl))
            if hb.poll() is None:
                hb.send_signal(signal.SIGINT)
                hb.wait(60)
            ctrl_log.close()
            run_log.close()
        wall = time.monotonic() - t0
        res_file = out / "result.json"
        result = json.loads(res_file.read_text()) if res_file.exists() else {}
        tail = (d / "hilbench.log").read_text()[-2000:]
    return _report(result, samples, restarts, exits, garbage.sent, hb.returncode, wall,
                   duration, tail)


def _report(result: dict, samples: list[dict], restarts: int, exits: list, garbage_sent: int,
            exit_code: int, wall: float, duration: float, tail: str) -> dict:
    rtf = result.get("realtime_factor")
    minute = min(60.0, duration / 3)
    first, last = (minute, 2 * minute), (duration - minute, duration)
    link = result.get("transport") or {}
    crashes = [c for c in exits if c not in (0, -signal.SIGTERM, None)]
    settled = min(60.0, duration / 2)  # imports and the first solves are done by then
    # after `duration` the worker reads its log back for the metrics: not the loop's memory
    during = [s for s in samples if settled <= s["t"] <= duration + 0.5]
    rss = [s["rss_kb"] for s in during] or [0]
    after = [s["rss_kb"] for s in samples if s["t"] > duration + 0.5]
    rep = {
        "duration_s": duration, "wall_s": round(wall, 1), "exit_code": exit_code,
        "verdict": result.get("verdict"), "reasons": result.get("reasons"),
        "controller_restarts": restarts, "controller_exit_codes": exits,
        "garbage_datagrams": garbage_sent, "link": link,
        "realtime_factor": rtf,
        "rss_kb": {"settled": rss[0], "end": rss[-1], "max": max(rss),
                   "growth_kb_per_min": _per_minute(during or samples, "rss_kb", settled,
                                                    duration),
                   "after_run_max": max(after, default=None)},
        # the MCAP writer keeps one chunk index (about 1.4 kB here) per flush until the
        # summary is written: growth the indexed log needs, set by log.flush_period_s
        "chunk_indexes_kb_per_min": round(60.0 / FLUSH_PERIOD_S * CHUNK_INDEX_KB, 1),
        "fds": {"start": during[0]["fds"] if during else None,
                "end": during[-1]["fds"] if during else None},
        "log_bytes_per_min": {"first_minute": _per_minute(samples, "log_bytes", *first),
                              "last_minute": _per_minute(samples, "log_bytes", *last)},
        "samples": samples,
        "crashes": len(crashes) + (exit_code not in (0, 1)) + (result.get("verdict") == "error"),
    }
    if rep["crashes"] or not result:
        rep["hilbench_output_tail"] = tail
    ok_rtf = rtf is not None and abs(rtf - REALTIME_RTF) <= REALTIME_TOL
    rep["targets"] = {
        "realtime_factor": target(rtf, REALTIME_RTF, ok_rtf),
        "crashes": target(rep["crashes"], 0, rep["crashes"] == 0),
    }
    return rep


if __name__ == "__main__":
    args = [float(a) for a in sys.argv[1:3]]
    print(json.dumps(run(*args), indent=2, default=str))
