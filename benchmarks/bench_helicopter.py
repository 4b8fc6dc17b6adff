"""Helicopter ENMPC + DOBC (issue 13): per-sample evaluation time and a lockstep 60 s run.

Per sample the controller is one CasADi Function (controllers.helicopter.enmpc.build_step:
closed-form ENMPC, observer, integrals). Timed two ways over states of a recorded closed loop:
``casadi_call`` is the Python call the controller process makes (argument conversion
included); ``codegen_c`` is the same Function generated as C (``Function.generate``), built
with gcc -O2 and called through ctypes with preallocated buffers, which is what "a function
evaluation per sample" costs without the interpreter's conversion. The lockstep number is
scenarios/helicopter/hover_gust_dobc.toml cut to 60 s (100 Hz control) through `hilbench run`'s
code path. Target: ENMPC + DOBC evaluation p99 <= 50 us.
"""

from __future__ import annotations

import ctypes
import subprocess
import tempfile
import time
from pathlib import Path

import numpy as np

from controllers.helicopter.references import command
from controllers.helicopter.runtime import HeliController
from controllers.helicopter.simulate import simulate
from fmus.build import ensure_fmu

ROOT = Path(__file__).parents[1]
EVAL_P99_US = 50.0

__all__ = ["run"]


def _pcts(us: list[float]) -> dict[str, float]:
    a = np.asarray(us)
    return {"p50_us": float(np.percentile(a, 50)), "p99_us": float(np.percentile(a, 99)),
            "max_us": float(a.max()), "n": int(a.size)}


def _compiled(ctrl: HeliController, folder: Path):  # noqa: ANN202 - a ctypes callable
    fn = ctrl.fn
    src = fn.generate("enmpc_step.c", {"with_header": False})
    Path(src).replace(folder / "enmpc_step.c")
    so = folder / "enmpc_step.so"
    subprocess.run(["gcc", "-O2", "-shared", "-fPIC", str(folder / "enmpc_step.c"), "-o",
                    str(so), "-lm"], check=True)
    lib = ctypes.CDLL(str(so))
    f = lib.enmpc_step
    dbl_p = ctypes.POINTER(ctypes.c_double)
    f.argtypes = [ctypes.POINTER(dbl_p), ctypes.POINTER(dbl_p), ctypes.c_void_p,
                  ctypes.c_void_p, ctypes.c_int]
    ins = [np.zeros(fn.nnz_in(i)) for i in range(fn.n_in())]
    outs = [np.zeros(fn.nnz_out(i)) for i in range(fn.n_out())]
    arg = (dbl_p * max(fn.sz_arg(), len(ins)))(*[a.ctypes.data_as(dbl_p) for a in ins])
    res = (dbl_p * max(fn.sz_res(), len(outs)))(*[o.ctypes.data_as(dbl_p) for o in outs])
    iw = (ctypes.c_longlong * max(fn.sz_iw(), 1))()
    w = (ctypes.c_double * max(fn.sz_w(), 1))()
    return f, ins, outs, arg, res, iw, w


def evaluation(duration: float = 10.0) -> dict:
    """Both timings over the inputs of a recorded square-in-wind DOBC loop."""
    ctrl = HeliController("dobc", command("square"))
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
    with tempfile.TemporaryDirectory() as d:
        f, ins, outs, arg, res, iw, w = _compiled(ctrl, Path(d))
        c_us, max_diff = [], 0.0
        for a in recorded:
            for buf, val in zip(ins, a, strict=True):
                buf[:] = val
            t0 = time.perf_counter()
            f(arg, res, ctypes.cast(iw, ctypes.c_void_p), ctypes.cast(w, ctypes.c_void_p), 0)
            c_us.append(1e6 * (time.perf_counter() - t0))
        ref = np.asarray(fn(*recorded[-1])[1]).ravel()
        max_diff = float(np.abs(outs[1] - ref).max())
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
