"""Whole runs of the paper's scenarios: lockstep speed and tracking, realtime timing quality.

Why: these are the numbers a user of the testbench sees: how much faster than real time a
lockstep run goes with the NMPC in its own process and full MCAP logging, what it tracks
(next to the paper's DMPC values), and how close to the wall clock a realtime run keeps.
Every run goes through ``testbench.running.run.run_scenario`` into a temp dir; the numbers come from
the run's own result (computed from its MCAP log), plus the real-time factor over windows of
the log's ``/timing/step`` messages.

Shortened or re-clocked runs use a temp copy of the scenario file with ``duration`` and
``clock`` rewritten and the binding path made absolute (so the copy loads from anywhere).
"""

from __future__ import annotations

import contextlib
import re
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from testbench.log.reader import read_log
from testbench.running.run import run_scenario
from testbench.scenario.schema import load_scenario

REPO = Path(__file__).resolve().parent.parent
SCENARIOS = {"case1": REPO / "scenarios" / "hovercraft_case1.toml",
             "case2": REPO / "scenarios" / "hovercraft_case2.toml"}
# The hovercraft paper's DMPC tracking MSE (Tables for Case 1 and Case 2).
PAPER_DMPC = {"case1": {"x": 0.3986, "y": 0.0339, "psi": 0.0049},
              "case2": {"x": 0.0034, "y": 0.0342, "psi": 0.2438}}
LOCKSTEP_MIN_RTF = 30.0
# issue 15: target 1 (Case 1 loop RTF, the whole `hilbench run`), target 2 (the controller's
# time outside its solve, per sample)
CASE1_MIN_RTF = 100.0
WHOLE_RUN_MAX_S = 1.2
CONTROLLER_OVERHEAD_MAX_MS = 0.15
REALTIME_RTF, REALTIME_TOL = 1.00, 0.01


def target(value: float, goal: float, met: bool) -> dict:
    return {"value": value, "target": goal, "met": bool(met)}


def scenario_copy(src: Path, dest_dir: Path, clock: str | None = None,
                  duration: float | None = None) -> Path:
    """A copy of `src` in `dest_dir` with top-level clock/duration replaced."""
    text = src.read_text()

    def absolute(m: re.Match) -> str:
        return f'{m.group(1)}"{(src.parent / m.group(2)).resolve()}"'

    text = re.sub(r'(?m)^(binding\s*=\s*)"([^"]+)"', absolute, text, count=1)
    for key, value in (("clock", f'"{clock}"' if clock else None),
                       ("duration", repr(float(duration)) if duration else None)):
        if value is not None:
            text, n = re.subn(rf"(?m)^{key}\s*=.*$", f"{key} = {value}", text, count=1)
            if n != 1:
                raise ValueError(f"{src}: no top-level '{key} = ...' line to replace")
    path = dest_dir / src.name
    path.write_text(text)
    return path


def rtf_windows(log_path: Path, window_s: float) -> dict:
    """min/max of sim/wall over consecutive windows of `window_s` simulated seconds (a last,
    partial window counts when it is at least half as long)."""
    points = [(m.data["t"], m.data["wall_s"]) for m in read_log(log_path, ["/timing/step"])]
    ratios = []
    if points:
        t0, w0 = points[0]
        edge = t0 + window_s
        for t, w in points:
            if t >= edge - 1e-9:
                if w > w0:
                    ratios.append((t - t0) / (w - w0))
                t0, w0, edge = t, w, t + window_s
        t, w = points[-1]
        if t - t0 >= window_s / 2 - 1e-9 and w > w0:  # the last, partial window if long
            ratios.append((t - t0) / (w - w0))
    return {"window_s": window_s, "windows": len(ratios),
            "min": min(ratios) if ratios else None, "max": max(ratios) if ratios else None,
            "steps": len(points)}


def _run(path: Path, out_dir: Path) -> tuple[dict, float]:
    scenario = load_scenario(path)
    t0 = time.monotonic()
    # the benchmark's stdout is its JSON only: whatever a run prints goes to stderr
    with contextlib.redirect_stdout(sys.stderr):
        outcome = run_scenario(scenario, out_dir, say=lambda *a: None)
    return outcome.result, time.monotonic() - t0


def _case_summary(result: dict, total_s: float) -> dict:
    timing = result["metrics"].get("timing", {})
    tracking = result["metrics"].get("tracking", {})
    return {
        "verdict": result["verdict"], "reasons": result["reasons"],
        "sim_s": result["sim_s"], "wall_s": result["wall_s"],
        "realtime_factor": result["realtime_factor"], "run_total_s": total_s,
        "mse": tracking.get("mse"), "rmse_pos_m": tracking.get("rmse_pos_m"),
        "solve_ms": {"p50": timing.get("solve_ms", {}).get("p50"),
                     "p99": timing.get("solve_ms", {}).get("p99")},
        "latency_wall_ms": timing.get("latency_wall_ms"),
        "deadline_miss_ratio": timing.get("deadline_miss_ratio"),
    }


_ECHO = """
import socket, sys
s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
s.bind(("127.0.0.1", 0))
print(s.getsockname()[1], flush=True)
while True:
    data, addr = s.recvfrom(2048)
    if data == b"stop":
        break
    s.sendto(data, addr)
"""


def udp_round_trip_s(n: int = 600, size: int = 100) -> float:
    """p50 of a bare UDP ping-pong with a child process (recvfrom + sendto, nothing else):
    the round trip no lockstep sample can avoid."""
    child = subprocess.Popen([sys.executable, "-c", _ECHO], stdout=subprocess.PIPE, text=True)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        assert child.stdout is not None
        addr = ("127.0.0.1", int(child.stdout.readline()))
        sock.settimeout(5.0)
        payload = bytes(size)
        times = []
        for _ in range(n + 20):
            t0 = time.perf_counter()
            sock.sendto(payload, addr)
            sock.recvfrom(2048)
            times.append(time.perf_counter() - t0)
        sock.sendto(b"stop", addr)
        child.wait(timeout=5)
    finally:
        sock.close()
        if child.poll() is None:
            child.kill()
    return float(np.percentile(times[20:], 50))


def controller_overhead_ms(log_path: Path) -> dict:
    """Per sample, the answer's latency (sample sent -> command applied, wall) minus the
    controller's solve_ms for that sample, both from the log."""
    solve: dict[int, float] = {}
    latency: dict[int, float] = {}
    for m in read_log(log_path, ["/controller/telemetry", "/plant/inputs"]):
        d = m.data
        key = round(d["sample_t"] * 1e6)
        if m.topic == "/plant/inputs":
            if d.get("source", "controller") == "controller":
                latency.setdefault(key, d["latency_wall_ms"])
        elif d["name"] == "solve_ms" and d["value"] is not None:
            solve.setdefault(key, d["value"])
    over = [latency[k] - solve[k] for k in latency if k in solve]
    if not over:
        return {"samples": 0, "p50": None, "p99": None}
    return {"samples": len(over), "p50": float(np.percentile(over, 50)),
            "p99": float(np.percentile(over, 99)),
            "latency_p50": float(np.percentile(list(latency.values()), 50)),
            "solve_p50": float(np.percentile(list(solve.values()), 50))}


def plant_turn_ms(log_path: Path, link: str = "mav0") -> dict:
    """The plant's share of a lockstep sample, from the log (wall ms, p50/p99): `turn`, from
    applying sample n's command (`/plant/inputs` wall_s) to stamping sample n + 1 (its link
    record's send_wall_s: the steps between, what the next sample needs); `answer_to_applied`,
    from reading the answer's command frame to applying it. Why: the loop's critical path
    without the controller, which the machine's load moves far less than the RTF."""
    sent: dict[int, float] = {}
    applied: dict[int, float] = {}
    read: dict[int, float] = {}
    topics = ["/plant/inputs", f"/link/{link}/to_controller", f"/link/{link}/to_plant"]
    for m in read_log(log_path, topics):
        d = m.data
        if m.topic == "/plant/inputs":
            if d.get("source", "controller") == "controller":
                applied.setdefault(round(d["sample_t"] * 1e6), d["wall_s"])
        elif "sample_t" in d:
            sent.setdefault(round(d["sample_t"] * 1e6), d["send_wall_s"])
        elif "answers" in d:
            read.setdefault(round(d["answers"] * 1e6), d["send_wall_s"])
    keys = sorted(sent)
    turn = [sent[b] - applied[a] for a, b in zip(keys, keys[1:], strict=False) if a in applied]
    answer = [applied[k] - read[k] for k in applied if k in read]

    def pct(xs: list[float]) -> dict:
        if not xs:
            return {"p50": None, "p99": None}
        p50, p99 = np.percentile(xs, [50, 99]) * 1e3
        return {"p50": float(p50), "p99": float(p99)}

    return {"samples": len(turn), "turn": pct(turn), "answer_to_applied": pct(answer)}


def physical_limit(result: dict, log_path: Path, fmu_step_s: float, round_trip_s: float,
                   fmu_note: str = "") -> dict:
    """What a perfect loop could not avoid: every FMU step (the C calls alone), every solve
    (the controller's own solve_ms in this run's log) and one bare round trip per sample;
    the real-time factor that leaves."""
    solves = [m.data["value"] for m in read_log(log_path, ["/controller/telemetry"])
              if m.data["name"] == "solve_ms" and m.data["value"] is not None]
    steps = int(result["steps"])
    fmu_s, solve_s = steps * fmu_step_s, sum(solves) / 1e3
    rtt_s = len(solves) * round_trip_s
    wall = fmu_s + solve_s + rtt_s
    return {"fmu_steps": steps, "fmu_step_us": fmu_step_s * 1e6, "fmu_s": fmu_s,
            "samples": len(solves), "solve_s": solve_s, "round_trip_us": round_trip_s * 1e6,
            "round_trips_s": rtt_s, "wall_s": wall,
            "realtime_factor": result["sim_s"] / wall if wall > 0 else None,
            "fmu_note": fmu_note}


def whole_run_s(src: Path, out_dir: Path) -> dict:
    """`hilbench run SCENARIO` as a user starts it (supervised), process start to exit
    (result.json is written before it exits); and a bare `import testbench.cli`."""
    t0 = time.perf_counter()
    proc = subprocess.run([sys.executable, "-m", "testbench.cli", "run", str(src), "--out",
                           str(out_dir)], capture_output=True, text=True, cwd=REPO)
    total = time.perf_counter() - t0
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-c", "import testbench.cli"], check=True, cwd=REPO)
    imports = time.perf_counter() - t0
    return {"total_s": total, "exit_code": proc.returncode,
            "result_json": (out_dir / "result.json").exists(),
            "python_plus_cli_import_s": imports}


def case1_targets(summary: dict, result: dict, tmp: Path) -> dict:
    """Issue 15's targets 1 and 2 for a Case 1 run, each with its physical limit."""
    from benchmarks import bench_fmu

    log = Path(result["log"])
    fmu = bench_fmu.bench_version(2, 2000)
    rtt = udp_round_trip_s()
    limit = physical_limit(result, log, fmu["c_calls"]["p50_us"] * 1e-6, rtt,
                           "FMI 2.0 C calls p50 (benchmarks.bench_fmu), h = 0.005 s")
    over = controller_overhead_ms(log)
    whole = whole_run_s(SCENARIOS["case1"], tmp / "whole")
    summary.update(physical_limit=limit, controller_overhead_ms=over, whole_run=whole,
                   plant_turn_ms=plant_turn_ms(log))
    rtf = summary["realtime_factor"]
    run_limit = limit["wall_s"]
    return {
        "case1_realtime_factor_100": target(rtf, CASE1_MIN_RTF, rtf >= CASE1_MIN_RTF)
        | {"limit": limit["realtime_factor"]},
        "case1_whole_run_s": target(whole["total_s"], WHOLE_RUN_MAX_S,
                                    whole["total_s"] <= WHOLE_RUN_MAX_S and whole["result_json"])
        | {"limit": run_limit + whole["python_plus_cli_import_s"]},
        "case1_controller_overhead_p50_ms": target(
            over["p50"], CONTROLLER_OVERHEAD_MAX_MS,
            over["p50"] is not None and over["p50"] <= CONTROLLER_OVERHEAD_MAX_MS)
        | {"limit": rtt * 1e3},
    }


def lockstep(duration: float | None = None, cases: tuple[str, ...] = ("case1", "case2"),
             window_s: float = 10.0) -> dict:
    """Lockstep runs of the cases; `duration` None keeps the scenario's (60 s)."""
    out: dict = {"paper_dmpc": {c: PAPER_DMPC[c] for c in cases}, "targets": {}}
    with tempfile.TemporaryDirectory(prefix="hilbench-bench-") as tmp:
        for case in cases:
            d = Path(tmp) / case
            d.mkdir()
            src = SCENARIOS[case]
            if duration is not None:
                src = scenario_copy(src, d, clock="lockstep", duration=duration)
            result, total = _run(src, d / "run")
            summary = _case_summary(result, total)
            summary["rtf_windows"] = rtf_windows(Path(result["log"]), window_s)
            out[case] = summary
            rtf = summary["realtime_factor"]
            out["targets"][f"{case}_realtime_factor"] = target(rtf, LOCKSTEP_MIN_RTF,
                                                               rtf >= LOCKSTEP_MIN_RTF)
            if case == "case1" and duration is None:
                out["targets"].update(case1_targets(summary, result, d))
    return out


def realtime(duration: float = 60.0, window_s: float = 10.0) -> dict:
    """Case 1 against the wall clock; timing quality from the run's result and log."""
    with tempfile.TemporaryDirectory(prefix="hilbench-bench-") as tmp:
        path = scenario_copy(SCENARIOS["case1"], Path(tmp), clock="realtime",
                             duration=duration)
        result, total = _run(path, Path(tmp) / "run")
        windows = rtf_windows(Path(result["log"]), min(window_s, duration / 2))
    timing = result["metrics"].get("timing", {})
    rtf = result["realtime_factor"]
    return {
        "verdict": result["verdict"], "reasons": result["reasons"],
        "sim_s": result["sim_s"], "wall_s": result["wall_s"], "realtime_factor": rtf,
        "run_total_s": total,
        "step_lateness_ms": timing.get("step_lateness_ms"),
        "overruns": timing.get("overruns"), "overrun_ratio": timing.get("overrun_ratio"),
        "steps": result["steps"],
        "latency_ms": {"p50": timing.get("latency_ms", {}).get("p50"),
                       "p99": timing.get("latency_ms", {}).get("p99")},
        "deadline_miss_ratio": timing.get("deadline_miss_ratio"),
        "solve_ms": {"p50": timing.get("solve_ms", {}).get("p50"),
                     "p99": timing.get("solve_ms", {}).get("p99")},
        "rtf_windows": windows,
        "targets": {"realtime_factor": target(
            rtf, REALTIME_RTF, abs(rtf - REALTIME_RTF) <= REALTIME_TOL) | {
            "tolerance": REALTIME_TOL}},
    }
