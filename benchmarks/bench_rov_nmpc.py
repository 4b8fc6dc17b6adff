"""Solve-time benchmark of the ROV docking NMPC (RTI + HPIPM) with IPOPT beside it.

The RTI closed loop (docking from the paper's start [-8, 1, 2, pi/3], nominal plant with the
thrust lag, RK4 at 1 ms) runs first; every sample's (t, measured state) is recorded along
with the trajectory plan in force. IPOPT is then replayed over the same problems (same state,
same plan, same contraction row), warm starting from its own shifted solution. Only the
solve is timed (``info["solve_ms"]``); the first, cold-start sample is left out.
Target: RTI p99 <= 2 ms (control period 10 ms).
"""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np

from controllers.rov.depth_pid import DepthPid, DepthPidSettings
from controllers.rov.model import load_params
from controllers.rov.nmpc import NmpcSettings, RovNMPC
from controllers.rov.simulate import PAPER_START_DOCKING, closed_loop
from controllers.rov.trajectory import RecedingTrajectory, TrajectorySettings


class _Replay:
    """A trajectory stand-in that serves the plan the RTI run used at each sample."""

    def __init__(self, plans: list) -> None:
        self._plans = plans
        self.plan = plans[0]

    def select(self, k: int) -> None:
        self.plan = self._plans[k]

    def sample(self, t):
        c = self.plan.curve
        return tuple(c.evaluate(t, lv) for lv in range(4))


def _stats(ms: np.ndarray) -> dict[str, float]:
    return {"p50_ms": float(np.percentile(ms, 50)), "p99_ms": float(np.percentile(ms, 99)),
            "max_ms": float(np.max(ms))}


def run(n_samples: int = 3000, include_ipopt: bool = True, n_ipopt: int = 500) -> dict:
    """Time the RTI NMPC over ``n_samples`` docking samples (and IPOPT over ``n_ipopt``)."""
    if n_samples < 2:
        raise ValueError(f"n_samples must be >= 2, got {n_samples}")
    params = load_params()
    settings = NmpcSettings()
    duration = n_samples * settings.delta
    traj = RecedingTrajectory(TrajectorySettings(t_dock=max(40.0, duration - 10.0)))
    plans: list = []
    ctrl = RovNMPC(settings, params, traj)
    orig = ctrl.make_step

    def recording_step(t, x):
        plans.append(traj.plan)
        return orig(t, x)

    ctrl.make_step = recording_step  # type: ignore[method-assign]
    pid = DepthPid(DepthPidSettings.from_file(), params)
    res = closed_loop(ctrl, traj, duration, params, PAPER_START_DOCKING, depth=pid)
    rti_ms = res.solve_ms[1:]
    out: dict = {
        "n_samples": int(len(rti_ms)), "N": settings.N, "delta": settings.delta,
        "qp_solver": settings.qp_solver, "nmpc_rti": _stats(rti_ms),
        "rti_failures": int(sum(s != "success" for s in res.status)),
        "lyap_active_fraction": float(np.mean([i["lyap_active"] for i in res.info])),
        "mse_rti_loop": res.mse,
    }
    if include_ipopt:
        m = min(n_ipopt, len(res.status))
        rep = _Replay(plans)
        ip = RovNMPC(replace(settings, solver="ipopt"), params, rep)
        ms, st = np.zeros(m), []
        for k in range(m):
            rep.select(k)
            _, info = ip.make_step(float(res.t[k]), res.x[k])
            ms[k] = info["solve_ms"]
            st.append(info["status"])
        ip_stats = _stats(ms[1:])
        out["nmpc_ipopt"] = ip_stats
        out["ipopt_failures"] = int(sum(s != "Solve_Succeeded" for s in st))
        out["ipopt_over_rti_p99"] = ip_stats["p99_ms"] / out["nmpc_rti"]["p99_ms"]
    out["targets"] = {"rti_p99_ms": {"value": out["nmpc_rti"]["p99_ms"], "limit": 2.0,
                                     "met": out["nmpc_rti"]["p99_ms"] <= 2.0}}
    return out


if __name__ == "__main__":
    print(json.dumps(run(), indent=2))
