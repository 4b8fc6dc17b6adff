"""Realtime Case 1: commands applied at their arrival (issue 15, target 5), side by side.

Why: applied at the next plant step, a command that arrived waits up to a whole step (5 ms)
although the controller's solve and the round trip are far shorter. Three realtime runs in
one benchmark, so machine load hits all of them alike: the scenario's 5 ms step with the
command applied at the step and at its arrival, and a 1 kHz plant loop applying at arrival.
Every number comes from the run's log through the product's own audit
(`testbench.audit.core.audit_log`): latency sample -> applied (wall), the solve time the
controller reported, the loop's wake-up error and its real-time factor. The physical limit
beside the latency is what no loop could avoid: the controller's answer reaching the plant
(the round trip, solve included, from the link records). `cpu_per_step_us` is the plant
process's CPU time (all its threads, set-up and metrics included) over the run's steps: less
sensitive to the machine's load than the wall-clock percentiles.
"""

from __future__ import annotations

import os
import re
import tempfile
import time
from pathlib import Path

import numpy as np

from benchmarks.bench_loop import SCENARIOS, _run, scenario_copy, target
from testbench.audit.core import audit_log
from testbench.log.reader import read_log

LATENCY_OVER_SOLVE_MS = 1.0  # latency p99 <= solve p99 + 1 ms
WAKEUP_P99_US = 100.0
RTF_TOL = 0.002

PRIORITY = 10  # [realtime] priority (SCHED_FIFO) of the runs but the last
RUNS = {  # name -> (plant step, apply_commands, SCHED_FIFO priority)
    "step5ms_at_step": (0.005, "at_step", PRIORITY),
    "step5ms_at_arrival": (0.005, "at_arrival", PRIORITY),
    "step1ms_at_arrival": (0.001, "at_arrival", PRIORITY),
    "step1ms_at_arrival_normal_scheduler": (0.001, "at_arrival", 0),
}


def _scenario(dest: Path, duration: float, step: float, apply: str, priority: int) -> Path:
    path = scenario_copy(SCENARIOS["case1"], dest, clock="realtime", duration=duration)
    text, n = re.subn(r"(?m)^step\s*=\s*[0-9.]+", f"step = {step}", path.read_text(), count=1)
    if n != 1:
        raise ValueError(f"{path}: no 'step = ...' line under [plant]")
    text = text.replace("\n[realtime]", "\n[realtime_unused]")  # none in Case 1; be sure
    path.write_text(text + f'\n[timing]\napply_commands = "{apply}"\n'
                    f"\n[realtime]\npriority = {priority}\n")
    return path


def _pct(values: list[float]) -> dict:
    if not values:
        return {"p50": None, "p99": None, "max": None}
    a = np.asarray(values, dtype=float)
    return {"p50": float(np.percentile(a, 50)), "p99": float(np.percentile(a, 99)),
            "max": float(a.max())}


STAGES = ("send_ms", "controller_ms", "solve_ms", "controller_other_ms", "read_to_delivered_ms",
          "delivered_to_applied_ms")


def link_times(log: Path) -> dict:
    """From the link records: sample sent -> its answer read by the plant (the round trip,
    solve included) and answer read -> applied (the loop's own share of the latency); and
    each command's latency end to end (`stages`), p50/p99 of each stage and its mean over
    the slowest 5 % of commands (which part the p99 is made of):
    send (sample stamped -> on the wire: its encoding and the link's send, plant),
    controller (on the wire -> its answer read by the plant; solve and the rest: the
    controller's receive, set-up, answer, the OS both ways and the plant's wake-up),
    read -> delivered (the port describing the answer's frames, the cut, the frames before
    the command) and delivered -> applied (plant)."""
    sent, on_wire, answered, delivered, applied, solve = {}, {}, {}, {}, {}, {}
    for m in read_log(log):
        d = m.data
        if m.topic == "/plant/inputs" and d.get("source") == "controller":
            applied.setdefault(round(d["sample_t"] * 1e6), (d.get("wall_s"),
                                                            d["latency_wall_ms"]))
        elif m.topic == "/controller/telemetry" and d["name"] == "solve_ms":
            solve[round(d["sample_t"] * 1e6)] = d["value"]
        elif m.topic.startswith("/link/") and d.get("copy", 0) == 0:
            if d["direction"] == "to_controller" and "sample_t" in d:
                key = round(d["sample_t"] * 1e6)
                sent[key], on_wire[key] = d["send_wall_s"], d["deliver_wall_s"]
            elif d["direction"] == "to_plant" and "answers" in d:
                key = round(d["answers"] * 1e6)
                answered.setdefault(key, d["send_wall_s"])
                delivered.setdefault(key, d["deliver_wall_s"])
    keys = [k for k in applied if k in sent and k in answered and applied[k][0] is not None
            and on_wire.get(k) is not None and delivered.get(k) is not None]
    rows = []
    for k in keys:
        wall, latency = applied[k]
        stamped = wall - latency / 1e3  # the sample's send stamp (before its encoding)
        row = {"latency_ms": latency, "send_ms": (on_wire[k] - stamped) * 1e3,
               "controller_ms": (answered[k] - on_wire[k]) * 1e3,
               "solve_ms": solve.get(k, float("nan")),
               "read_to_delivered_ms": (delivered[k] - answered[k]) * 1e3,
               "delivered_to_applied_ms": (wall - delivered[k]) * 1e3}
        row["controller_other_ms"] = row["controller_ms"] - row["solve_ms"]
        rows.append(row)
    stages: dict = {}
    if rows:
        worst = sorted(rows, key=lambda r: r["latency_ms"])[int(0.95 * len(rows)):]
        for name in ("latency_ms", *STAGES):
            values = [r[name] for r in rows if np.isfinite(r[name])]
            top = [r[name] for r in worst if np.isfinite(r[name])]
            stages[name] = _pct(values) | {"slowest_5pct_mean": float(np.mean(top))
                                           if top else None}
    return {"round_trip_ms": _pct([(answered[k] - sent[k]) * 1e3 for k in keys]),
            "arrival_to_applied_ms": _pct([(applied[k][0] - answered[k]) * 1e3
                                           for k in keys]),
            "stages": stages, "commands": len(keys)}


def one(dest: Path, duration: float, step: float, apply: str, priority: int) -> dict:
    dest.mkdir()
    load0, c0 = os.getloadavg()[0], time.process_time()
    result, total = _run(_scenario(dest, duration, step, apply, priority), dest / "run")
    cpu = time.process_time() - c0
    log = Path(result["log"])
    rep = audit_log(log).report
    lat, rt = rep["latency"], rep["realtime"]
    refused = rep["events"].get("realtime_priority", 0) > 0
    return {"plant_step_s": step, "apply_commands": apply, "sched_fifo_priority": priority,
            "priority_refused": refused, "verdict": result["verdict"],
            "sim_s": result["sim_s"], "wall_s": result["wall_s"], "run_total_s": total,
            "loop_cpu_s": cpu, "cpu_per_step_us": cpu / max(1, round(duration / step)) * 1e6,
            "loadavg_1min": [load0, os.getloadavg()[0]],
            "latency_wall_ms": lat["wall_ms"], "latency_sim_ms": lat["sim_ms"],
            "solve_ms": rep["controller"]["solve_ms"],
            "wakeup_error_ms": rt["lateness_ms"], "overrun_ratio": rt["overrun_ratio"],
            "rtf_overall": rt["rtf"]["overall"], **link_times(log)}


def run(duration: float = 60.0) -> dict:
    """The three runs and the targets of issue 15, target 5."""
    out: dict = {"duration_s": duration, "runs": {}, "targets": {}}
    with tempfile.TemporaryDirectory(prefix="hilbench-bench-rt-") as tmp:
        for name, (step, apply, priority) in RUNS.items():
            out["runs"][name] = one(Path(tmp) / name, duration, step, apply, priority)
    for name in ("step5ms_at_arrival", "step1ms_at_arrival"):
        r = out["runs"][name]
        over = r["latency_wall_ms"]["p99"] - r["solve_ms"]["p99"]
        out["targets"][f"{name}_latency_p99_minus_solve_p99_ms"] = target(
            over, LATENCY_OVER_SOLVE_MS, over <= LATENCY_OVER_SOLVE_MS) | {
            "physical_limit_round_trip_p99_ms": r["round_trip_ms"]["p99"]}
    fast = out["runs"]["step1ms_at_arrival"]
    wake_us = fast["wakeup_error_ms"]["p99"] * 1e3
    out["targets"]["1khz_wakeup_error_p99_us"] = target(wake_us, WAKEUP_P99_US,
                                                        wake_us <= WAKEUP_P99_US)
    rtf = fast["rtf_overall"]
    out["targets"]["1khz_realtime_factor"] = target(rtf, 1.0, abs(rtf - 1.0) <= RTF_TOL) | {
        "tolerance": RTF_TOL}
    slow, cut = out["runs"]["step5ms_at_step"], out["runs"]["step5ms_at_arrival"]
    out["latency_p50_ratio_at_arrival_over_at_step"] = (
        cut["latency_wall_ms"]["p50"] / slow["latency_wall_ms"]["p50"])
    return out
