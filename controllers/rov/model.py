"""Nominal ROV model for the controllers (equations: docs/rov_model.md, paper Sec. 2.1).

Every number comes from ``fmus/rov/params.toml`` (the FMU's single source), read with
tomllib; this module hard-codes none. It gives the matrices M, C(v), D(v), the allocation
Theta and its Moore-Penrose inverse, and CasADi right-hand sides of the full 4-DOF model and
of the horizontal subsystem the NMPC uses (surge, sway and yaw do not depend on z or w in
this model, so the split of paper Sec. 2.2 is exact).
"""

from __future__ import annotations

import math
import tomllib
from pathlib import Path

import casadi as ca
import numpy as np

import fmus

STATE_NAMES: tuple[str, ...] = ("x", "y", "z", "psi", "u", "v", "w", "r")
NX = len(STATE_NAMES)
NTHR = 6
H_THR = (0, 1, 2, 3)  # T1..T4 drive surge, sway, yaw


def default_params_path() -> Path:
    """The parameter file shipped with the ROV FMU sources (found via the package)."""
    return Path(fmus.__file__).parent / "rov" / "params.toml"


def load_params(path: Path | None = None) -> dict[str, float]:
    """``{name: value}`` of every ``[parameters.*]`` entry plus ``x0_<state>`` initial values."""
    path = default_params_path() if path is None else Path(path)
    with path.open("rb") as fh:
        data = tomllib.load(fh)
    out = {name: float(e["value"]) for name, e in data.get("parameters", {}).items()}
    for name, value in data.get("initial", {}).items():
        out[f"x0_{name}"] = float(value)
    return out


def initial_state(params: dict[str, float]) -> np.ndarray:
    """The ``[initial]`` 8-state (docking start [-8, 1, 2, pi/3], at rest)."""
    return np.array([params[f"x0_{n}"] for n in STATE_NAMES])


def mass_diag(p: dict[str, float]) -> np.ndarray:
    """diag(M) = (m11, m22, m33, m44) of the nominal model."""
    return np.array(
        [p["m"] - p["Xudot"], p["m"] - p["Yvdot"], p["m"] - p["Zwdot"], p["Iz"] - p["Nrdot"]]
    )


def coriolis(p: dict[str, float], nu: np.ndarray) -> np.ndarray:
    """C(v) of the doc (added-mass Coriolis, 4 x 4) at body velocity nu = [u, v, w, r]."""
    m11, m22, _, _ = mass_diag(p)
    u, v = nu[0], nu[1]
    return np.array(
        [[0.0, 0.0, 0.0, -m22 * v], [0.0, 0.0, 0.0, m11 * u], [0.0] * 4,
         [m22 * v, -m11 * u, 0.0, 0.0]]
    )


def damping(p: dict[str, float], nu: np.ndarray) -> np.ndarray:
    """D(v) = diag(Xu, Yv, Zw, Nr) + diag(Xuu|u|, Yvv|v|, Zww|w|, Nrr|r|)."""
    lin = np.array([p["Xu"], p["Yv"], p["Zw"], p["Nr"]])
    quad = np.array([p["Xuu"], p["Yvv"], p["Zww"], p["Nrr"]])
    return np.diag(lin + quad * np.abs(np.asarray(nu, dtype=float)))


def yaw_lever(p: dict[str, float]) -> float:
    """A = (b/2) sin chi + (a/2) cos chi (Eq. (6))."""
    return p["thr_b"] / 2 * math.sin(p["chi"]) + p["thr_a"] / 2 * math.cos(p["chi"])


def allocation(p: dict[str, float]) -> np.ndarray:
    """Theta (4 x 6): tau = Theta u, rows surge, sway, heave, yaw (signs as in the doc)."""
    c, s, cz, a = math.cos(p["chi"]), math.sin(p["chi"]), math.cos(p["zeta"]), yaw_lever(p)
    return np.array(
        [[c, c, c, c, 0.0, 0.0], [-s, s, s, -s, 0.0, 0.0], [0.0, 0.0, 0.0, 0.0, cz, cz],
         [-a, a, -a, a, 0.0, 0.0]]
    )


def allocation_pinv(p: dict[str, float]) -> np.ndarray:
    """Theta^+ = Theta^T (Theta Theta^T)^-1 (6 x 4): Theta has full row rank (doc, Eq. (27))."""
    th = allocation(p)
    return th.T @ np.linalg.inv(th @ th.T)


def horizontal_allocation(p: dict[str, float]) -> np.ndarray:
    """Theta_h (3 x 4): (tau_u, tau_v, tau_r) from T1..T4."""
    return allocation(p)[np.ix_((0, 1, 3), H_THR)]


def rot(psi: float) -> np.ndarray:
    """R(psi) of Eq. (25) (3 x 3, horizontal: x, y, psi from u, v, r)."""
    c, s = math.cos(psi), math.sin(psi)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def rhs_expr(
    x: ca.SX,
    thrust: ca.SX,
    p: dict[str, float],
    error: float = 0.0,
    tau_c: ca.SX | None = None,
) -> ca.SX:
    """8-state derivative for applied thrusts ``thrust`` (6); model error e and current tau_c.

    ``tau_c`` = [tau_c_u, tau_c_v] body-frame force (None: no current). No saturation here.
    """
    m11, m22, m33, m44 = mass_diag(p)
    k = 1.0 + error
    th = ca.DM(allocation(p))
    tau = ca.mtimes(th, thrust)
    cu, cv = (0.0, 0.0) if tau_c is None else (tau_c[0], tau_c[1])
    psi, u, v, w, r = x[3], x[4], x[5], x[6], x[7]
    c, s = ca.cos(psi), ca.sin(psi)
    du = (tau[0] + cu + k * m22 * v * r - k * (p["Xu"] + p["Xuu"] * ca.fabs(u)) * u) / (k * m11)
    dv = (tau[1] + cv - k * m11 * u * r - k * (p["Yv"] + p["Yvv"] * ca.fabs(v)) * v) / (k * m22)
    dw = (tau[2] - k * (p["Zw"] + p["Zww"] * ca.fabs(w)) * w) / (k * m33)
    dr = (tau[3] - k * (m22 - m11) * u * v - k * (p["Nr"] + p["Nrr"] * ca.fabs(r)) * r) / (
        k * m44
    )
    return ca.vertcat(u * c - v * s, u * s + v * c, w, r, du, dv, dw, dr)


def nominal_rhs(p: dict[str, float], lag: bool = False) -> ca.Function:
    """Nominal f(x, u): e = 0, no current, no saturation.

    ``lag=False``: the paper's model, u = the six applied thrusts, x the 8-state.
    ``lag=True``: x = [8-state; thrust_1..6], u = the set-points, thrust' = (u - thrust)/tau.
    """
    if lag:
        x = ca.SX.sym("x", NX + NTHR)
        u = ca.SX.sym("u", NTHR)
        xdot = ca.vertcat(rhs_expr(x[:NX], x[NX:], p), (u - x[NX:]) / p["thrust_tau"])
    else:
        x = ca.SX.sym("x", NX)
        u = ca.SX.sym("u", NTHR)
        xdot = rhs_expr(x, u, p)
    return ca.Function("f", [x, u], [xdot], ["x", "u"], ["xdot"])


def horizontal_rhs(p: dict[str, float], lag: bool = False) -> ca.Function:
    """Horizontal subsystem: x = [x, y, psi, u, v, r] (+ T1..T4 if ``lag``), u = T1..T4."""
    nxh = 6 + (4 if lag else 0)
    xh = ca.SX.sym("x", nxh)
    uh = ca.SX.sym("u", 4)
    full = ca.vertcat(xh[0], xh[1], 0.0, xh[2], xh[3], xh[4], 0.0, xh[5])
    thr = xh[6:10] if lag else uh
    f8 = rhs_expr(full, ca.vertcat(thr, 0.0, 0.0), p)
    xdot = f8[[0, 1, 3, 4, 5, 7]]
    if lag:
        xdot = ca.vertcat(xdot, (uh - xh[6:10]) / p["thrust_tau"])
    return ca.Function("fh", [xh, uh], [xdot], ["x", "u"], ["xdot"])


_DIAG = np.arange(4)


def body_reference(
    p: dict[str, float], pos: np.ndarray, vel: np.ndarray, acc: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Feasible reference from the planned eta_d, eta_d', eta_d'' (rows: times; x, y, z, psi).

    Returns (nu_d, nu_d', tau_d), each (times, 4): nu_d = J^T(psi_d) eta_d' (Eq. (25)), its
    derivative, and tau_d = M nu_d' + C(nu_d) nu_d + D(nu_d) nu_d (Eq. (26)).
    """
    pos, vel, acc = (np.atleast_2d(a) for a in (pos, vel, acc))
    psi, dpsi = pos[:, 3], vel[:, 3]
    c, s = np.cos(psi), np.sin(psi)
    nu = np.stack([c * vel[:, 0] + s * vel[:, 1], -s * vel[:, 0] + c * vel[:, 1], vel[:, 2],
                   vel[:, 3]], axis=1)
    dnu = np.stack(
        [c * acc[:, 0] + s * acc[:, 1] + dpsi * (-s * vel[:, 0] + c * vel[:, 1]),
         -s * acc[:, 0] + c * acc[:, 1] - dpsi * (c * vel[:, 0] + s * vel[:, 1]),
         acc[:, 2], acc[:, 3]], axis=1)
    mdiag = mass_diag(p)
    # C(nu_i) + D(nu_i) of every row as `coriolis` and `damping` make them (the same
    # numbers, the parameters read once), stacked, and one stacked product with the rows:
    # the same bits as a product per row (tests/rov_controllers), a quarter of the time
    m11, m22 = mdiag[0], mdiag[1]
    lin = np.array([p["Xu"], p["Yv"], p["Zw"], p["Nr"]])
    quad = np.array([p["Xuu"], p["Yvv"], p["Zww"], p["Nrr"]])
    n = len(nu)
    u, v = nu[:, 0], nu[:, 1]
    c_mats = np.zeros((n, 4, 4))
    c_mats[:, 0, 3] = -m22 * v
    c_mats[:, 1, 3] = m11 * u
    c_mats[:, 3, 0] = m22 * v
    c_mats[:, 3, 1] = -m11 * u
    d_mats = np.zeros((n, 4, 4))
    d_mats[:, _DIAG, _DIAG] = lin + quad * np.abs(nu)
    tau = mdiag * dnu + np.matmul(c_mats + d_mats, nu[:, :, None])[:, :, 0]
    return nu, dnu, tau
