"""The translational model both the NMPC and the NMHE use (paper 001, Eqs. 3-4), z up.

The papers write the body frame z up (thrust +z, gravity -g cos phi cos theta); the plant
and MAVLink are NED / FRD. `to_paper` maps a measured FRD/NED sample into the paper's
frame (a rotation by pi about x: y, z, theta, psi and their rates change sign), and the
command goes back the same way. The numbers come from fmus/tricopter/params.toml only.
"""

from __future__ import annotations

import math
import tomllib
from pathlib import Path

import casadi as ca
import numpy as np

import fmus

STATE = ("x", "y", "z", "u", "v", "w")  # NMPC state (paper frame)
INPUT = ("phi", "theta", "psi", "F_z")  # NMPC input
RATES = ("p", "q", "r")
_FLIP = {"y": -1.0, "z": -1.0, "v": -1.0, "w": -1.0, "theta": -1.0, "psi": -1.0,
         "q": -1.0, "r": -1.0}


def load_params(path: Path | None = None) -> dict[str, float]:
    """``{name: value}`` of every [parameters.*] entry of the plant's parameter file."""
    path = Path(fmus.__file__).parent / "tricopter" / "params.toml" if path is None else path
    with Path(path).open("rb") as fh:
        data = tomllib.load(fh)
    return {k: float(v["value"]) for k, v in data["parameters"].items()}


def to_paper(signals: dict[str, float]) -> dict[str, float]:
    """A NED/FRD sample in the paper's z-up frame (same names)."""
    return {k: _FLIP.get(k, 1.0) * float(v) for k, v in signals.items()}


def side_force_ratio(params: dict[str, float]) -> float:
    """F_y / F_z of the back rotor's trim tilt (paper 004 Eq. 22, F_y = -F_3 sin mu): the
    tilt that cancels the rotors' drag moments pushes sideways. From the mixer's static
    balance: F_3 cos mu = l3 F_z / (l1 + l3), F_3 sin mu = (K_t / K_f) F_3 cos mu / l1."""
    l1, l3 = params["l1"], params["l3"]
    return params["Kt"] / params["Kf"] * l3 / (l1 * (l1 + l3))


def trim_roll(params: dict[str, float]) -> float:
    """Roll (paper frame) that balances the tilt side force in hover (paper: u_ref ~0.0414)."""
    return -math.atan(side_force_ratio(params))


def translational_rhs(params: dict[str, float]) -> ca.Function:
    """f(x, u, p) -> xdot with x = [x, y, z, u, v, w], u = [phi, theta, psi, F_z] and
    p = [m, F_xDist, F_yDist, p, q, r] (paper 001 Eqs. 1, 3, 4)."""
    x = ca.SX.sym("x", 6)
    u = ca.SX.sym("u", 4)
    p = ca.SX.sym("p", 6)
    phi, th, psi, fz = u[0], u[1], u[2], u[3]
    m, fxd, fyd, pr, qr, rr = (p[i] for i in range(6))
    body = body_accel(x[3:], phi, th, fz, ca.vertcat(m, fxd, fyd, pr, qr, rr),
                      params["g"], side_force_ratio(params))
    cf, sf, ct, st, cp, sp = (ca.cos(phi), ca.sin(phi), ca.cos(th), ca.sin(th),
                              ca.cos(psi), ca.sin(psi))
    rot = ca.vertcat(ca.horzcat(ct * cp, sf * st * cp - cf * sp, cf * st * cp + sf * sp),
                     ca.horzcat(ct * sp, sf * st * sp + cf * cp, cf * st * sp - sf * cp),
                     ca.horzcat(-st, sf * ct, cf * ct))
    return ca.Function("f", [x, u, p], [ca.vertcat(rot @ x[3:], body)], ["x", "u", "p"],
                       ["xdot"])


def body_accel(vel, phi, th, fz, p, g: float, c_side: float):
    """Body accelerations [u', v', w'] (paper 001 Eq. 3), p = [m, F_xDist, F_yDist, p, q, r];
    the back rotor's trim side force -c_side F_z is part of F_y (Eq. 4)."""
    u, v, w = vel[0], vel[1], vel[2]
    m, fxd, fyd, pr, qr, rr = (p[i] for i in range(6))
    return ca.vertcat(rr * v - qr * w + g * ca.sin(th) + fxd / m,
                      pr * w - rr * u - g * ca.sin(phi) * ca.cos(th) + (fyd - c_side * fz) / m,
                      qr * u - pr * v - g * ca.cos(phi) * ca.cos(th) + fz / m)


def rk4(f: ca.Function, h: float, substeps: int) -> ca.Function:
    """Discrete map F(x, u, p) of ``substeps`` RK4 steps over h (inputs held)."""
    x = ca.SX.sym("x", f.size1_in(0))
    u = ca.SX.sym("u", f.size1_in(1))
    p = ca.SX.sym("p", f.size1_in(2))
    dt = h / substeps
    xk = x
    for _ in range(substeps):
        k1 = f(xk, u, p)
        k2 = f(xk + dt / 2 * k1, u, p)
        k3 = f(xk + dt / 2 * k2, u, p)
        k4 = f(xk + dt * k3, u, p)
        xk = xk + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return ca.Function("F", [x, u, p], [xk], ["x", "u", "p"], ["xf"])


def quat_yaw_flip(phi: float, theta: float, psi: float) -> tuple[float, float, float]:
    """Paper-frame attitude command -> FRD/NED Euler angles (SET_ATTITUDE_TARGET's q)."""
    return float(phi), -float(theta), -float(psi)


def as_array(d: dict[str, float], names: tuple[str, ...]) -> np.ndarray:
    return np.array([d[n] for n in names], dtype=float)
