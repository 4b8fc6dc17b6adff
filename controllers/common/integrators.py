"""Discretisations shared by the controllers' nominal models."""

from __future__ import annotations

import casadi as ca


def rk4_step(f: ca.Function, h: float, substeps: int = 1) -> ca.Function:
    """Discrete map F(x, u) -> x(h) from ``substeps`` fixed RK4 steps with u held constant.

    Fixed-step RK4 gives the NMPC a cheap, exactly differentiable shooting map; its inputs
    and outputs follow ``f`` (names x, u -> xf).
    """
    if substeps < 1:
        raise ValueError(f"substeps must be >= 1, got {substeps}")
    nx, nu = f.size1_in(0), f.size1_in(1)
    x = ca.SX.sym("x", nx)
    u = ca.SX.sym("u", nu)
    dt = h / substeps
    xk = x
    for _ in range(substeps):
        k1 = f(xk, u)
        k2 = f(xk + dt / 2 * k1, u)
        k3 = f(xk + dt / 2 * k2, u)
        k4 = f(xk + dt * k3, u)
        xk = xk + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return ca.Function("F", [x, u], [xk], ["x", "u"], ["xf"])
