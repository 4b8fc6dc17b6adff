"""Helicopter ENMPC + DOBC (issue 13): per-sample evaluation time and a lockstep 60 s run.

Per sample the controller is one CasADi Function (controllers.helicopter.enmpc.build_step:
closed-form ENMPC, observer, integrals). Timed two ways over the inputs of a recorded closed
loop: ``casadi_call`` is the Function's own call from Python (the fallback without gcc;
argument conversion included); ``codegen_c`` is the same Function generated as C, built with
gcc -O2 and called through ctypes with preallocated buffers
(controllers.helicopter.runtime.compile_step: what the controller process calls), the copies
of the arguments in and the outputs out included. The lockstep number is
scenarios/helicopter/hover_gust_dobc.toml cut to 60 s (100 Hz control) through `hilbench
run`'s code path. Target: evaluation p99 <= 50 us.
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import numpy as np

from controllers.helicopter.references import command
from controllers.helicopter.runtime import HeliController, compile_step
from controllers.helicopter.simulate import simulate
from fmus.build import ensure_fmu

ROOT = Path(__file__).parents[1]
EVAL_P99_US = 50.0

__all__ = ["run"]


def _pcts(us: list[float]) -> dict[str, float]:
    a = np.asarray(us)
    return {"p50_us": float(np.percentile(a, 50)), "p99_us": float(np.percentile(a, 99)),
            "max_us": float(a.max()), "n": int(a.size)}


def evaluation(duration: float = 10.0) -> dict:
    """Both timings over the inputs of a recorded square-in-wind DOBC loop."""
    ctrl = HeliController("dobc", command("square"), compiled=False)
    recorded: list[tuple] = []
    fn = ctrl.fn

    def spy(*args):  # noqa: ANN002, ANN202 - records the arguments of each sample
        recorded.append(tuple(np.asarray(a, dtype=float).ravel().copy() for a in args))
        return fn(*args)
    ctrl.fn = spy  # type: ignore[assignment]
    simulate(ctrl, ensure_fmu("helicopter", 2), duration, {"uncertainty": 0.2, "wind_n": 5.0},
             {"x": -1.0, "y": -1.0})
    ctrl.fn = fn
    py_us = []
    for a in recorded:
        t0 = time.perf_counter()
        fn(*a)
        py_us.append(1e6 * (time.perf_counter() - t0))
    cf = compile_step(fn)
    if cf is None:
        raise RuntimeError("gcc not found: no generated code to time")
    c_us, max_diff = [], 0.0
    for a in recorded:
        t0 = time.perf_counter()
        out = cf(*a)
        c_us.append(1e6 * (time.perf_counter() - t0))
        max_diff = max(max_diff, float(np.abs(out[1] - np.asarray(fn(*a)[1]).ravel()).max()))
    c = _pcts(c_us)
    return {"casadi_call": _pcts(py_us), "codegen_c": c, "codegen_vs_casadi_max_diff": max_diff,
            "targets": {"dobc_eval_p99_us": {"value": c["p99_us"], "target": EVAL_P99_US,
                                             "met": c["p99_us"] <= EVAL_P99_US}}}


def lockstep(duration: float = 60.0) -> dict:
    """The hover/gust scenario for ``duration`` s at 100 Hz in lockstep: realtime factor."""
    from testbench.running.run import run_scenario
    from testbench.scenario.schema import load_scenario
    text = (ROOT / "scenarios" / "helicopter" / "hover_gust_dobc.toml").read_text()
    text = text.replace('"../../fmus', f'"{ROOT}/fmus').replace("duration = 100.0",
                                                                f"duration = {duration}")
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "hover.toml"
        path.write_text(text)
        r = run_scenario(load_scenario(path), Path(d) / "out", say=lambda *_: None).result
    return {"duration_s": duration, "control_hz": 100, "verdict": r["verdict"],
            "wall_s": r["wall_s"], "realtime_factor": r["realtime_factor"]}


def run(duration: float = 10.0, lockstep_s: float = 60.0) -> dict:
    """The section of ``python -m benchmarks``: targets beside the values."""
    ev = evaluation(duration)
    return {"evaluation": ev, "lockstep": lockstep(lockstep_s), "targets": ev.pop("targets")}
