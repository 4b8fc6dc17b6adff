"""Offline closed loop: NMPC against the hovercraft plant equations, RK4 at 1 ms.

For tests and tuning without the FMU. The plant is the doc's model (docs/hovercraft_model.md)
including the uncertainty scale, wind and wave terms and input saturation, with the values
from params.toml (overridable per run), so a nominal run and a perturbed run differ only in
the overrides. The controller runs at its sample h with a zero-order hold.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from controllers.common.references import TrajectoryReference, reference
from controllers.hovercraft.model import NU, NX, _rhs_expr, initial_state, load_params
from controllers.hovercraft.nmpc import HovercraftNMPC, NmpcSettings


def disturbance_expr(t: ca.SX, p: dict[str, float]) -> ca.SX:
    """[F_wave_u, F_wave_v, M_wave_r, a_wind_u, a_wind_v, a_wind_r] at time t (doc formulas)."""
    delta_u = 0.15 * (p["z_wind"] / 20.0) ** p["a_wind"] * p["V_a"]
    w_p = 2.0 * math.pi * 0.0025 * p["V_a"]
    s_wind = delta_u**2 / (w_p * (1.0 + 1.5 * p["w_wind"] / w_p))
    u_wind = 2.0 * s_wind * ca.cos(p["w_wind"] * t)
    q = 0.5 * p["rho_a"] * u_wind**2
    kw = p["wind_on"] * p["wind_gain"] * q
    a_u = kw * ca.sin(p["w_wind"] * t) * p["S_PP"] / p["m"]
    a_v = kw * ca.sin(p["w_wind"] * t) * p["S_HP"] / p["m"]
    a_r = kw * ca.cos(p["w_wind"] * t) * p["S_PP"] * p["l_c"] / p["Jz"]
    ws = p["w_wave_spec"]
    s_wave = p["A_wave"] * p["g"] ** 2 / ws**5 * math.exp(-p["B_wave"] / ws**4)
    f_u = p["wave_on"] * p["wave_gain"] * p["rho_w"] * p["g"] * p["l_c"] * s_wave
    f_u = f_u * ca.sin(p["w_wave"] * t)
    return ca.vertcat(f_u, p["wave_v_ratio"] * f_u, p["wave_r_ratio"] * f_u, a_u, a_v, a_r)


def plant_interval(p: dict[str, float], h: float, dt: float = 1e-3) -> ca.Function:
    """Plant over one control interval: (x, u, t0) -> x(t0 + h), RK4 steps of dt, u saturated."""
    n = round(h / dt)
    if n < 1 or not math.isclose(n * dt, h, rel_tol=1e-9):
        raise ValueError(f"control period {h} is not a multiple of the plant step {dt}")
    xt = ca.SX.sym("xt", NX + 1)  # [x; t]
    u = ca.SX.sym("u", NU)
    us = ca.vertcat(
        ca.fmin(ca.fmax(u[0], -p["tau_u_max"]), p["tau_u_max"]),
        ca.fmin(ca.fmax(u[1], -p["tau_r_max"]), p["tau_r_max"]),
    )

    def f(x: ca.SX, t: ca.SX) -> ca.SX:
        return _rhs_expr(x, us, p, p["uncertainty"], disturbance_expr(t, p))

    x, t = xt[:NX], xt[NX]
    k1 = f(x, t)
    k2 = f(x + dt / 2 * k1, t + dt / 2)
    k3 = f(x + dt / 2 * k2, t + dt / 2)
    k4 = f(x + dt * k3, t + dt)
    step = ca.Function(
        "rk4", [xt, u], [ca.vertcat(x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4), t + dt)]
    )
    acc = step.mapaccum("plant_steps", n)
    x0 = ca.MX.sym("x", NX)
    t0 = ca.MX.sym("t0")
    uu = ca.MX.sym("u", NU)
    traj = acc(ca.vertcat(x0, t0), uu)
    return ca.Function("plant", [x0, uu, t0], [traj[:NX, -1]], ["x", "u", "t0"], ["xf"])


def wrap(a: np.ndarray) -> np.ndarray:
    """Wrap angles to (-pi, pi]."""
    return np.pi - np.mod(np.pi - a, 2.0 * np.pi)


@dataclass
class SimResult:
    """Closed-loop arrays at the control samples t_k = k h (x has one row more than u)."""

    t: np.ndarray
    x: np.ndarray
    u: np.ndarray
    ref: np.ndarray
    solve_ms: np.ndarray
    status: list = field(default_factory=list)

    @property
    def mse(self) -> dict[str, float]:
        """MSE of x, y and (wrapped) psi vs the reference over all samples, as Tables 1-2."""
        e = self.x[:, :3] - self.ref
        e[:, 2] = wrap(e[:, 2])
        m = np.mean(e * e, axis=0)
        return {"x": float(m[0]), "y": float(m[1]), "psi": float(m[2])}

    @property
    def pos_rmse(self) -> float:
        """Root mean square of the position error distance."""
        e = self.x[:, :2] - self.ref[:, :2]
        return float(np.sqrt(np.mean(np.sum(e * e, axis=1))))


def closed_loop(
    controller: HovercraftNMPC,
    ref: TrajectoryReference,
    duration: float,
    plant_params: dict[str, float],
    x0: np.ndarray | None = None,
    dt_plant: float = 1e-3,
) -> SimResult:
    """Run controller and plant in lockstep for ``duration`` seconds from x0."""
    h = controller.settings.h
    n = round(duration / h)
    plant = plant_interval(plant_params, h, dt_plant)
    x = np.array(initial_state(plant_params) if x0 is None else x0, dtype=float)
    xs = np.zeros((n + 1, NX))
    us = np.zeros((n, NU))
    ms = np.zeros(n)
    status = []
    xs[0] = x
    for k in range(n):
        t = k * h
        u, info = controller.make_step(t, x)
        us[k], ms[k] = u, info["solve_ms"]
        status.append(info["status"])
        x = np.asarray(plant(x, u, t)).ravel()
        xs[k + 1] = x
    ts = h * np.arange(n + 1)
    return SimResult(t=ts, x=xs, u=us, ref=ref.at(ts), solve_ms=ms, status=status)


def simulate(
    case: str = "case1",
    duration: float = 100.0,
    settings: NmpcSettings | None = None,
    plant_overrides: dict[str, float] | None = None,
    ref_params: dict[str, float] | None = None,
) -> SimResult:
    """Convenience: build params, reference and NMPC, then run the closed loop.

    ``plant_overrides`` changes only the plant (e.g. uncertainty 0.1, wind_on 1, wave_on 1);
    the controller always uses the nominal file values.
    """
    params = load_params()
    plant_params = dict(params)
    plant_params.update(plant_overrides or {})
    ref = reference(case, **(ref_params or {}))
    ctrl = HovercraftNMPC(settings or NmpcSettings(), params, ref)
    return closed_loop(ctrl, ref, duration, plant_params)
