"""Offline docking closed loop: receding trajectory + NMPC or BSC + depth PID vs a plant.

The plant is the doc's model (docs/rov_model.md): model-error scale, ocean current,
per-thruster saturation and the first-order thrust lag, values from params.toml with
per-run overrides, RK4 at ``dt_plant`` (1 ms). So the nominal run and the paper's robustness
run (``model_error = 0.4``, ``current_on = 1``) differ only in the overrides. The controllers
run every delta = 10 ms with a zero-order hold; the trajectory re-plans every T_g.

MSE (paper Sec. 5.2): mean over the control samples of (eta - eta_d)^2 per axis x, y, z, psi,
eta_d from the plan the controllers used at that sample.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from controllers.rov.backstepping import BacksteppingController, BscSettings
from controllers.rov.depth_pid import DepthPid, DepthPidSettings
from controllers.rov.model import NTHR, NX, load_params, rhs_expr
from controllers.rov.nmpc import NmpcSettings, RovNMPC
from controllers.rov.trajectory import RecedingTrajectory, TrajectorySettings

PAPER_START_DOCKING = (-8.0, 1.0, 2.0, math.pi / 3)
PAPER_START_TRAJECTORY = (-10.0, 4.0, 2.0, math.pi / 3)


def plant_interval(p: dict[str, float], h: float, dt: float = 1e-3) -> ca.Function:
    """(x14, u6, t0) -> x14(t0 + h): RK4 steps of dt; x14 = [8-state; applied thrusts]."""
    n = round(h / dt)
    if n < 1 or not math.isclose(n * dt, h, rel_tol=1e-9):
        raise ValueError(f"control period {h} is not a multiple of the plant step {dt}")
    xt = ca.SX.sym("xt", NX + NTHR + 1)
    u = ca.SX.sym("u", NTHR)
    usat = ca.fmin(ca.fmax(u, -p["thrust_max"]), p["thrust_max"])
    kc = p["current_on"] * p["current_gain"]

    def f(x: ca.SX, t: ca.SX) -> ca.SX:
        sn = ca.sin(p["current_omega"] * t)
        tau_c = kc * ca.vertcat(p["current_u_mean"] + p["current_u_amp"] * sn,
                                p["current_v_mean"] + p["current_v_amp"] * sn)
        return ca.vertcat(rhs_expr(x[:NX], x[NX:], p, p["model_error"], tau_c),
                          (usat - x[NX:]) / p["thrust_tau"])

    x, t = xt[:-1], xt[-1]
    k1 = f(x, t)
    k2 = f(x + dt / 2 * k1, t + dt / 2)
    k3 = f(x + dt / 2 * k2, t + dt / 2)
    k4 = f(x + dt * k3, t + dt)
    step = ca.Function("rk4", [xt, u],
                       [ca.vertcat(x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4), t + dt)])
    acc = step.mapaccum("plant_steps", n)
    x0 = ca.MX.sym("x", NX + NTHR)
    t0 = ca.MX.sym("t0")
    uu = ca.MX.sym("u", NTHR)
    traj = acc(ca.vertcat(x0, t0), uu)
    return ca.Function("plant", [x0, uu, t0], [traj[:-1, -1]], ["x", "u", "t0"], ["xf"])


@dataclass
class SimResult:
    """Arrays at the control samples t_k = k delta (x, ref have one row more than u)."""

    t: np.ndarray
    x: np.ndarray  # (n + 1, 14): 8-state and applied thrusts
    u: np.ndarray  # (n, 6) commanded thrusts
    ref: np.ndarray  # (n + 1, 4) eta_d
    solve_ms: np.ndarray
    status: list = field(default_factory=list)
    info: list = field(default_factory=list)
    trajectory: RecedingTrajectory | None = None

    @property
    def mse(self) -> dict[str, float]:
        """MSE of x, y, z, psi against the reference (paper Sec. 5.2)."""
        e = self.x[:, :4] - self.ref
        m = np.mean(e * e, axis=0)
        return {"x": float(m[0]), "y": float(m[1]), "z": float(m[2]), "psi": float(m[3])}


def closed_loop(
    horizontal,
    trajectory: RecedingTrajectory,
    duration: float,
    plant_params: dict[str, float],
    eta0: tuple[float, float, float, float],
    depth: DepthPid | None = None,
    delta: float = 0.01,
    dt_plant: float = 1e-3,
) -> SimResult:
    """Lockstep run. ``horizontal.make_step(t, x14)`` gives 4 (T1..T4) or 6 thrusts; with
    ``depth`` the depth PID sets T5, T6 (otherwise the horizontal controller's T5, T6)."""
    n = round(duration / delta)
    plant = plant_interval(plant_params, delta, dt_plant)
    x = np.zeros(NX + NTHR)
    x[[0, 1, 2, 3]] = eta0
    xs = np.zeros((n + 1, NX + NTHR))
    refs = np.zeros((n + 1, 4))
    us = np.zeros((n, NTHR))
    ms = np.zeros(n)
    status, infos = [], []
    trajectory.reset()
    trajectory.start(0.0, np.asarray(eta0, dtype=float))
    xs[0] = x
    for k in range(n):
        t = k * delta
        trajectory.update(t, x[:4])
        pos, vel, _, _ = trajectory.sample(t)
        refs[k] = pos[0]
        uh, info = horizontal.make_step(t, x)
        u = np.zeros(NTHR)
        u[: len(uh)] = uh
        if depth is not None:
            u[4:] = depth.make_step(x[2], x[6], pos[0, 2], vel[0, 2])
        us[k], ms[k] = u, info.get("solve_ms", 0.0)
        status.append(info.get("status", ""))
        infos.append(info)
        x = np.asarray(plant(x, u, t)).ravel()
        xs[k + 1] = x
    t_end = n * delta
    trajectory.update(t_end, x[:4])
    refs[n] = trajectory.sample(t_end)[0][0]
    return SimResult(t=delta * np.arange(n + 1), x=xs, u=us, ref=refs, solve_ms=ms,
                     status=status, info=infos, trajectory=trajectory)


def simulate(
    controller: str = "nmpc",
    duration: float = 60.0,
    eta0: tuple[float, float, float, float] = PAPER_START_DOCKING,
    t_dock: float | None = None,
    plant_overrides: dict[str, float] | None = None,
    nmpc_settings: NmpcSettings | None = None,
    bsc_settings: BscSettings | None = None,
    depth: str = "pid",
    depth_settings: DepthPidSettings | None = None,
) -> SimResult:
    """Build params, trajectory and controllers, then run the closed loop.

    ``controller``: "nmpc" or "bsc". ``depth``: "pid" (the paper's WOA-tuned PID, gains from
    depth_pid_gains.toml) or "controller" (the BSC's own 4-DOF law; NMPC needs "pid").
    ``t_dock``: planned arrival (default: duration - 10 s, a hold at the station at the end).
    ``plant_overrides`` changes only the plant (e.g. model_error 0.4, current_on 1).
    """
    params = load_params()
    plant_params = dict(params)
    plant_params.update(plant_overrides or {})
    ts = TrajectorySettings(t_dock=duration - 10.0 if t_dock is None else t_dock)
    traj = RecedingTrajectory(ts)
    if controller == "nmpc":
        if depth != "pid":
            raise ValueError("the NMPC is horizontal only: depth must be 'pid'")
        ctrl = RovNMPC(nmpc_settings or NmpcSettings(), params, traj)
    elif controller == "bsc":
        bs = bsc_settings or BscSettings(dofs="horizontal" if depth == "pid" else "4dof")
        ctrl = BacksteppingController(bs, params, traj)
    else:
        raise ValueError(f"controller must be 'nmpc' or 'bsc', got {controller!r}")
    pid = None
    if depth == "pid":
        pid = DepthPid(depth_settings or DepthPidSettings.from_file(), params)
    elif depth != "controller":
        raise ValueError(f"depth must be 'pid' or 'controller', got {depth!r}")
    return closed_loop(ctrl, traj, duration, plant_params, eta0, depth=pid, delta=ts.delta)
