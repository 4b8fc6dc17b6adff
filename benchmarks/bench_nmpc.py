"""Solve-time benchmark of the hovercraft NMPC: RTI (default) vs IPOPT on the same problems.

Fairness: the RTI closed loop (Case 1, nominal plant, RK4 at 1 ms) is run first and every
sample's problem data (time, measured state, previously applied input) is recorded. IPOPT is
then replayed over exactly that sequence, so both solvers see identical problems (same
initial state, same reference window, same u_{-1} for the rate limit). Each solver warm
starts from its own shifted previous solution, which is how each would run in the loop. Only
the solve is timed (the controller's ``info["solve_ms"]``: linearisation + QP for RTI,
``nlpsol`` call for IPOPT); the first, cold-start sample is left out of both.

``seed`` moves the initial position by up to +-0.1 m (deterministic per seed) so different
seeds give different trajectories; seed 0 is the paper's X(0) = [0, 0.5, 0, 0, 0, 0] moved
by the seed-0 draw.

The Np = 20 part (issue 15 target 8, ``np20``): the KKT RTI (``qp_solver="kkt"``, its
generated C built first: ``wait_compiled``) closes the Case 1 loop once to record the
problems; then the KKT RTI, the HPIPM RTI and IPOPT, each a fresh controller warm starting
from its own solutions, answer those same problems in blocks of ``BLOCK`` samples taken in
turn, so a spell of load on this shared machine falls on all three alike and each keeps its
caches within a block. Wall time and the thread's CPU time (``time.thread_time``: what
preemption does not inflate) are both reported.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from dataclasses import replace

import numpy as np

from controllers.common.references import reference
from controllers.hovercraft.model import initial_state, load_params
from controllers.hovercraft.nmpc import HovercraftNMPC, NmpcSettings
from controllers.hovercraft.simulate import SimResult, closed_loop

NP20 = 20
NP20_P99_MS = 0.5  # issue 15 target 8
NP20_MIN_RATIO = 20.0
BLOCK = 50  # samples a solver answers before the next one takes its turn


def _stats(ms: np.ndarray, prefix: str = "") -> dict[str, float]:
    return {
        f"{prefix}p50_ms": float(np.percentile(ms, 50)),
        f"{prefix}p99_ms": float(np.percentile(ms, 99)),
        f"{prefix}max_ms": float(np.max(ms)),
    }


def _replay(ctrl: HovercraftNMPC, res: SimResult) -> tuple[np.ndarray, list[str]]:
    """Solve the recorded problems (t_k, x_k, u_{k-1}) in order; solve times and statuses."""
    ms = np.zeros(len(res.u))
    status = []
    u_prev = np.zeros(2)
    for k in range(len(res.u)):
        _, info = ctrl.make_step(float(res.t[k]), res.x[k], u_prev=u_prev)
        ms[k] = info["solve_ms"]
        status.append(info["status"])
        u_prev = res.u[k]
    return ms, status


def _interleaved(ctrls: dict[str, HovercraftNMPC], res: SimResult) -> dict[str, dict]:
    """Each controller answers the recorded problems in order, BLOCK samples at a time in
    turn: its inputs, wall and CPU solve times and statuses."""
    n = len(res.u)
    out = {name: {"u": np.zeros((n, 2)), "ms": np.zeros(n), "cpu_ms": np.zeros(n),
                  "status": [""] * n, "u_prev": np.zeros(2)} for name in ctrls}
    for start in range(0, n, BLOCK):
        for name, ctrl in ctrls.items():
            rec = out[name]
            for k in range(start, min(start + BLOCK, n)):
                rec["u"][k], info = ctrl.make_step(float(res.t[k]), res.x[k],
                                                   u_prev=res.u[k - 1] if k else np.zeros(2))
                rec["ms"][k], rec["cpu_ms"][k] = info["solve_ms"], info["solve_cpu_ms"]
                rec["status"][k] = info["status"]
    return out


def run_np20(n_samples: int, x0: np.ndarray, wait_build: bool = True) -> dict:
    """KKT RTI, HPIPM RTI and IPOPT at Np = 20 on the same Case 1 problems (module doc)."""
    params = load_params()
    ref = reference("case1")
    settings = NmpcSettings(Np=NP20)
    kkt_settings = replace(settings, qp_solver="kkt")
    loop_ctrl = HovercraftNMPC(kkt_settings, params, ref)
    t0 = time.monotonic()
    compiled = loop_ctrl.wait_compiled() if wait_build else False
    wait_s = time.monotonic() - t0
    res = closed_loop(loop_ctrl, ref, n_samples * settings.h, params, x0=x0)
    ctrls = {"kkt": HovercraftNMPC(kkt_settings, params, ref),
             "hpipm": HovercraftNMPC(settings, params, ref),
             "ipopt": HovercraftNMPC(replace(settings, solver="ipopt"), params, ref)}
    if wait_build:
        ctrls["kkt"].wait_compiled()
    rec = _interleaved(ctrls, res)
    stats = {name: {**_stats(r["ms"][1:]), **_stats(r["cpu_ms"][1:], "cpu_")}
             for name, r in rec.items()}
    kkt, ipopt = stats["kkt"], stats["ipopt"]
    ocp = ctrls["kkt"]._ocp  # the shared shooting OCP (controllers/common/rti.py)
    ok = {"kkt": "success", "hpipm": "success", "ipopt": "Solve_Succeeded"}
    return {
        "Np": NP20,
        "kkt_compiled": bool(compiled), "kkt_build_wait_s": wait_s,
        "kkt_riccati_compiled": ocp is not None and ocp.riccati_compiled,
        "rti_kkt": kkt, "rti_hpipm": stats["hpipm"], "ipopt": ipopt,
        "ipopt_over_rti_p99": ipopt["p99_ms"] / kkt["p99_ms"],
        "ipopt_over_rti_p50": ipopt["p50_ms"] / kkt["p50_ms"],
        "ipopt_over_rti_cpu_p99": ipopt["cpu_p99_ms"] / kkt["cpu_p99_ms"],
        "hpipm_over_kkt_p99": stats["hpipm"]["p99_ms"] / kkt["p99_ms"],
        "kkt_qp_steps": ctrls["kkt"].qp_steps,  # "hpipm": the fallbacks
        # KKT systems solved, and how many by the Riccati step (the rest by the sparse QR)
        "kkt_solves": ocp.kkt_solves if ocp is not None else 0,
        "kkt_riccati_solves": ocp.riccati_solves if ocp is not None else 0,
        "max_abs_u_kkt_minus_hpipm": float(np.max(np.abs(rec["kkt"]["u"] - rec["hpipm"]["u"]))),
        "failures": {name: int(sum(s != ok[name] for s in r["status"]))
                     for name, r in rec.items()},
        "mse_kkt_loop": res.mse,
    }


def np20_targets(res: dict, target: Callable[[float, float, bool], dict]) -> dict:
    """Issue 15 target 8 on the Np = 20 part: RTI p99 (wall, and the thread's CPU time
    beside it) and IPOPT/RTI at p99."""
    n = res["np20"]
    p99, cpu, ratio = n["rti_kkt"]["p99_ms"], n["rti_kkt"]["cpu_p99_ms"], n["ipopt_over_rti_p99"]
    return {"np20_rti_p99_ms": target(p99, NP20_P99_MS, p99 <= NP20_P99_MS),
            "np20_rti_cpu_p99_ms": target(cpu, NP20_P99_MS, cpu <= NP20_P99_MS),
            "np20_ipopt_over_rti_p99": target(ratio, NP20_MIN_RATIO, ratio >= NP20_MIN_RATIO)}


def run(n_samples: int = 600, seed: int = 0, include_jit: bool = True,
        include_np20: bool = True, wait_build: bool = True) -> dict:
    """Time RTI and IPOPT on the same ``n_samples`` Case 1 problems; JSON-able summary.

    ``include_jit`` also replays the problems with the jit-compiled RTI linearisation
    (reported as "nmpc_rti_jit"; costs a few seconds of compilation). ``include_np20`` adds
    the Np = 20 part ("np20"; ``wait_build=False`` times whatever evaluation is ready, as
    a smoke test does, instead of waiting for gcc).
    """
    if n_samples < 2:
        raise ValueError(f"n_samples must be >= 2, got {n_samples}")
    params = load_params()
    rng = np.random.default_rng(seed)
    x0 = np.array(initial_state(params))
    x0[:2] += rng.uniform(-0.1, 0.1, size=2)
    settings = NmpcSettings()
    ref = reference("case1")

    rti = HovercraftNMPC(settings, params, ref)
    h = settings.h
    res = closed_loop(rti, ref, n_samples * h, params, x0=x0)
    rti_ms = res.solve_ms[1:]

    ipopt = HovercraftNMPC(replace(settings, solver="ipopt"), params, ref)
    ipopt_ms, ipopt_status = _replay(ipopt, res)
    ipopt_ms = ipopt_ms[1:]
    extra: dict = {}
    if include_jit:
        jit = HovercraftNMPC(replace(settings, jit=True), params, ref)
        jit_ms, _ = _replay(jit, res)
        extra["nmpc_rti_jit"] = {**_stats(jit_ms[1:]), "jit_active": jit.jit_active}

    if include_np20:
        extra["np20"] = run_np20(n_samples, x0, wait_build=wait_build)
    r, i = _stats(rti_ms), _stats(ipopt_ms)
    return {
        "n_samples": int(len(rti_ms)),
        "seed": int(seed),
        "qp_solver": settings.qp_solver,
        "Np": settings.Np,
        "nmpc_rti": r,
        "nmpc_ipopt": i,
        "ipopt_over_rti_p99": i["p99_ms"] / r["p99_ms"],
        "ipopt_over_rti_p50": i["p50_ms"] / r["p50_ms"],
        "rti_failures": int(sum(s != "success" for s in res.status)),
        "ipopt_failures": int(sum(s != "Solve_Succeeded" for s in ipopt_status)),
        "mse_rti_loop": res.mse,
        **extra,
    }


if __name__ == "__main__":
    print(json.dumps(run(), indent=2))
