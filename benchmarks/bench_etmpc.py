"""What event triggering saves: DMPC, ETMPC and EANMPC on the same 100 s closed loop.

Each mode runs the offline loop (``controllers.hovercraft.simulate.plant_interval``: the
plant equations at 1 ms, Case 1, wind + today's wave, 10 % uncertainty, as
scenarios/etmpc/case1_*.toml) from the same initial state (the paper's X(0), the position
moved by up to +-0.05 m from ``seed``), with the trigger calibration shipped for that plant
(scenarios/etmpc/calib_case1_ourwave.json). Timed per sample: the controller's whole step
(CPU time of this process, ``time.process_time``, and wall time), the solve of each event
(``solve_ms``, linearisation + QP, wall) and the trigger check (``check_us``, wall). The
plant's own integration is outside every timer. Ratios are to the DMPC of the same
invocation. Each target is judged twice: on wall time (``solve_ms``, ``check_us``) and on
this thread's CPU time (``solve_cpu_ms``, ``check_cpu_us``, ``time.thread_time``): on a
shared, loaded machine a wall p99 is the scheduler's time slice, which the CPU numbers leave
out. ``event_step_cpu_ms_*`` is a whole event step (solve, rollout, horizon choice).

Targets (issue 11): EANMPC's per-event solve p99 <= 1 ms at Np_max = 16; the trigger check
<= 20 us per sample.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

from controllers.common.references import reference
from controllers.hovercraft.calibrate import load_calibration
from controllers.hovercraft.event import EventSettings, EventTriggeredNMPC
from controllers.hovercraft.model import initial_state, load_params
from controllers.hovercraft.nmpc import NmpcSettings
from controllers.hovercraft.simulate import plant_interval

ROOT = Path(__file__).parents[1]
CALIBRATION = ROOT / "scenarios" / "etmpc" / "calib_case1_ourwave.json"
SOLVE_P99_MS = 1.0
CHECK_US = 20.0
MODES: dict[str, dict] = {
    "dmpc": {"mode": "dmpc"},
    "etmpc": {"mode": "etmpc"},
    "eanmpc": {"mode": "eanmpc", "Np_min": 8, "Np_max": 16},
    "eanmpc_np2_16": {"mode": "eanmpc", "Np_max": 16},  # the literal lower bound ceil(sigma)
}


def _pct(a: list[float], q: float) -> float | None:
    return float(np.percentile(a, q)) if a else None


def run_mode(name: str, duration: float = 100.0, seed: int = 0) -> dict:
    """One closed loop of ``duration`` s in mode ``name`` (a MODES key)."""
    params = load_params()
    plant = plant_interval(dict(params, uncertainty=0.1, wind_on=1, wave_on=1,
                                w_wave_spec=0.75), 0.1)
    ref = reference("case1")
    cal = load_calibration(CALIBRATION) if name != "dmpc" else {}
    ctrl = EventTriggeredNMPC(NmpcSettings(), EventSettings(**MODES[name], **cal), params, ref)
    x = np.array(initial_state(params))
    x[:2] += np.random.default_rng(seed).uniform(-0.05, 0.05, size=2)
    n = round(duration / 0.1)
    solve, check, cpu, wall, hold_us, horizons = [], [], 0.0, 0.0, [], []
    event_cpu_ms, hold_cpu_us, solve_cpu, check_cpu = [], [], [], []
    xs = [x]
    for k in range(n):
        c0, w0 = time.process_time(), time.perf_counter()
        u, info = ctrl.make_step(0.1 * k, x)
        dw, dc = time.perf_counter() - w0, time.process_time() - c0
        cpu += dc
        wall += dw
        check.append(info["check_us"])
        check_cpu.append(info["check_cpu_us"])
        horizons.append(info["horizon"])
        if info["event"]:
            solve.append(info["solve_ms"])
            solve_cpu.append(info["solve_cpu_ms"])
            event_cpu_ms.append(1e3 * dc)
        else:
            hold_us.append(1e6 * dw)
            hold_cpu_us.append(1e6 * dc)
        x = np.asarray(plant(x, u, 0.1 * k)).ravel()
        xs.append(x)
    e = np.array(xs)[:, :3] - ref.at(0.1 * np.arange(n + 1))
    e[:, 2] = np.angle(np.exp(1j * e[:, 2]))
    return {"events": len(solve), "samples": n, "event_ratio": len(solve) / n,
            "solve_ms_p50": _pct(solve, 50), "solve_ms_p99": _pct(solve, 99),
            "solve_total_s": sum(solve) / 1e3, "step_cpu_total_s": cpu,
            "step_wall_total_s": wall, "check_us_p50": _pct(check, 50),
            "check_us_p99": _pct(check, 99), "held_step_us_p99": _pct(hold_us, 99),
            "solve_cpu_ms_p50": _pct(solve_cpu, 50), "solve_cpu_ms_p99": _pct(solve_cpu, 99),
            "check_cpu_us_p50": _pct(check_cpu, 50), "check_cpu_us_p99": _pct(check_cpu, 99),
            "event_step_cpu_ms_p50": _pct(event_cpu_ms, 50),
            "event_step_cpu_ms_p99": _pct(event_cpu_ms, 99),
            "held_step_cpu_us_p99": _pct(hold_cpu_us, 99),
            "horizon_mean": float(np.mean(horizons)),
            "mse": dict(zip(("x", "y", "psi"), map(float, np.mean(e * e, axis=0)),
                            strict=True))}


def run(duration: float = 100.0, seed: int = 0) -> dict:
    """Every mode on the same loop, ratios to DMPC, and the issue's targets."""
    out: dict = {"duration_s": duration, "seed": seed, "calibration": str(CALIBRATION.name)}
    for name in MODES:
        out[name] = run_mode(name, duration, seed)
    base = out["dmpc"]
    for name in MODES:
        m = out[name]
        m["solve_total_over_dmpc"] = m["solve_total_s"] / base["solve_total_s"]
        m["cpu_total_over_dmpc"] = m["step_cpu_total_s"] / base["step_cpu_total_s"]
        m["events_over_dmpc"] = m["events"] / base["events"]
    ea, ev = out["eanmpc"], ("etmpc", "eanmpc")
    values = {"eanmpc_np16_solve_p99_ms": (ea["solve_ms_p99"], SOLVE_P99_MS),
              "eanmpc_np16_solve_cpu_p99_ms": (ea["solve_cpu_ms_p99"], SOLVE_P99_MS),
              "trigger_check_us_p99": (max(out[n]["check_us_p99"] for n in ev), CHECK_US),
              "trigger_check_cpu_us_p99": (max(out[n]["check_cpu_us_p99"] for n in ev),
                                           CHECK_US)}
    out["targets"] = {k: {"value": v, "target": goal, "met": bool(v <= goal)}
                      for k, (v, goal) in values.items()}
    return out


if __name__ == "__main__":
    print(json.dumps(run(), indent=2))
