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
"""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np

from controllers.common.references import reference
from controllers.hovercraft.model import initial_state, load_params
from controllers.hovercraft.nmpc import HovercraftNMPC, NmpcSettings
from controllers.hovercraft.simulate import SimResult, closed_loop


def _stats(ms: np.ndarray) -> dict[str, float]:
    return {
        "p50_ms": float(np.percentile(ms, 50)),
        "p99_ms": float(np.percentile(ms, 99)),
        "max_ms": float(np.max(ms)),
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


def run(n_samples: int = 600, seed: int = 0, include_jit: bool = True) -> dict:
    """Time RTI and IPOPT on the same ``n_samples`` Case 1 problems; JSON-able summary.

    ``include_jit`` also replays the problems with the jit-compiled RTI linearisation
    (reported as "nmpc_rti_jit"; costs a few seconds of compilation).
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
