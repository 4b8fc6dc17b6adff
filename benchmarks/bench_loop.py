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
import sys
import tempfile
import time
from pathlib import Path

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
