"""Explicit NMPC of paper 002 (Sec. 3, Eq. 38) with integral action or the DOBC of Sec. 4.

Why a closed form: the Taylor-approximated cost (Eq. 33) is quadratic in the output's higher
derivatives, which are affine in the control derivatives with the same invertible A(x, d)
(Eqs. 26, 29), so its optimum is u~ = -A^-1 (K M_r + M_1): one function evaluation per
sample. The Lie derivatives and A are derived symbolically with CasADi here, the observer
(Chen 2004; Eqs. 43-49) is appended, and the whole sample is one ``casadi.Function``.
Channels decouple because Q is diagonal, so each output's gains are the first row of
T3^-1 T2^T of its own chain (Eqs. 39-40); the weights q_i cancel in K.
"""

from __future__ import annotations

from dataclasses import dataclass
from math import factorial

import casadi as ca
import numpy as np

from controllers.helicopter.model import NX, drift_parts, nominal_rhs, torque_gain

__all__ = [
    "RHO", "EnmpcSettings", "build_observer", "build_step", "lie_terms", "taylor_gains",
    "taylor_matrices",
]

RHO = (4, 4, 4, 2)  # relative degrees of x, y, z, psi (Sec. 3.1)


@dataclass(frozen=True)
class EnmpcSettings:
    """Table 1 of the paper (T, r, Q, L1, L2) and the sample period."""

    T: float = 4.0  # prediction horizon, s  # noqa: N815
    r: int = 4  # control order
    Q: tuple[float, float, float, float] = (1.0, 1.0, 1.0, 1.0)  # noqa: N815
    L1: tuple[float, float, float] = (10.0, 10.0, 10.0)  # noqa: N815
    L2: tuple[float, float, float] = (20.0, 20.0, 20.0)  # noqa: N815
    h: float = 0.01  # sample period, s
    integral: bool = False  # ENMPC with integral action (one more order per output)


def taylor_matrices(rho: int, r: int, T: float, q: float = 1.0) -> tuple[np.ndarray, np.ndarray]:  # noqa: N803
    """(T2, T3) of Eqs. 36, 39, 40 for one output of relative degree rho:
    T2[k, j] = q int_0^T tau^k/k! tau^(rho+j)/(rho+j)! dtau, T3 likewise for the free terms."""
    def m(a: int, b: int) -> float:
        return q * T ** (a + b + 1) / (factorial(a) * factorial(b) * (a + b + 1))
    t2 = np.array([[m(k, rho + j) for j in range(r + 1)] for k in range(rho)])
    t3 = np.array([[m(rho + i, rho + j) for j in range(r + 1)] for i in range(r + 1)])
    return t2, t3


def taylor_gains(rho: int, r: int, T: float) -> np.ndarray:  # noqa: N803
    """K of Eq. 38 for one output: the first row of T3^-1 T2^T (length rho)."""
    t2, t3 = taylor_matrices(rho, r, T)
    return np.linalg.solve(t3, t2.T)[0]


def lie_terms(P: dict[str, float]) -> ca.Function:  # noqa: N803
    """``lie(X, d_f) -> (D, M, A)``: D the output derivatives below the relative degree
    (x, y, z: 0..3, psi: 0..1; 14 rows), M = L_f^rho h (4), A = A(x, d) of Eqs. 25-28."""
    X, df, ut = ca.SX.sym("X", NX), ca.SX.sym("df", 3), ca.SX.sym("ut", 4)
    f0 = nominal_rhs(X, ca.DM.zeros(4), df, P)  # d is held constant over the horizon
    f = nominal_rhs(X, ut, df, P)
    rows, tops = [], []
    for out, rho in zip((X[0], X[1], X[2], X[8]), RHO, strict=True):
        h = out
        for _ in range(rho - 1):
            rows.append(h)
            h = ca.mtimes(ca.jacobian(h, X), f0)
        rows.append(h)
        tops.append(ca.mtimes(ca.jacobian(h, X), f))  # affine in ut
    top = ca.vertcat(*tops)
    A = ca.jacobian(top, ut)
    M = ca.substitute(top, ut, ca.DM.zeros(4))
    return ca.Function("lie", [X, df], [ca.vertcat(*rows), M, A], ["X", "df"], ["D", "M", "A"])


def _observer(X: ca.SX, z: ca.SX, u: ca.SX, s: EnmpcSettings, P: dict[str, float]  # noqa: N803
              ) -> tuple[ca.SX, ca.SX]:
    """Disturbance observer of Eqs. 43-49: (d-hat, z'). p(x) = l x with l of Eq. 48, so
    -l g2 = -diag(L1, L2) and the estimate converges at rates L1, L2 whatever the state."""
    gt = torque_gain(P)
    l1 = ca.diag(ca.DM(s.L1))
    l2 = ca.mtimes(ca.diag(ca.DM(s.L2)), ca.inv(gt))
    V, om = X[3:6], X[9:12]
    vdot0, odot0 = drift_parts(X, ca.DM.zeros(3), P)
    zf, ze = z[0:3], z[3:6]
    uc = ca.vertcat(u[0], u[1], u[3])
    dzf = -ca.mtimes(l1, zf) - ca.mtimes(l1, ca.mtimes(l1, V) + vdot0)
    dze = (-ca.mtimes(ca.mtimes(l2, gt), ze)
           - ca.mtimes(l2, ca.mtimes(gt, ca.mtimes(l2, om)) + odot0 + ca.mtimes(gt, uc)))
    dhat = ca.vertcat(zf + ca.mtimes(l1, V), ze + ca.mtimes(l2, om))
    return dhat, ca.vertcat(dzf, dze)


def build_step(s: EnmpcSettings, P: dict[str, float]) -> ca.Function:  # noqa: N803
    """One sample of the controller as one CasADi Function:

    step(X[14], W[18], xi[4], z[6], on) -> (ut[4], u[4], xi+[4], z+[6], dhat[6])

    W = reference derivatives: x, y, z at orders 0..4, psi at 0..2 (18); xi the integrals of the
    output errors (used with ``integral``); z the observer state; on = 1 uses the observer's
    estimate (and integrates it), 0 is plain ENMPC. u = u~ - u0 (Eq. 51) with u[2] = col''.
    """
    X, W, xi, z, on = (ca.SX.sym("X", NX), ca.SX.sym("W", 18), ca.SX.sym("xi", 4),
                       ca.SX.sym("z", 6), ca.SX.sym("on"))
    dummy_u = ca.SX.sym("u", 4)
    dhat_raw, _ = _observer(X, z, dummy_u, s, P)
    dhat = on * dhat_raw
    D, M, A = lie_terms(P)(X, dhat[0:3])
    refs = [W[0:5], W[5:10], W[10:15], W[15:18]]
    kmr, err = [], []
    row = 0
    for i, rho in enumerate(RHO):
        e = D[row:row + rho] - refs[i][0:rho]
        err.append(e[0])
        if s.integral:
            k = taylor_gains(rho + 1, s.r, s.T)
            kmr.append(ca.dot(ca.DM(k), ca.vertcat(xi[i], e)))
        else:
            kmr.append(ca.dot(ca.DM(taylor_gains(rho, s.r, s.T)), e))
        row += rho
    m1 = M - ca.vertcat(refs[0][4], refs[1][4], refs[2][4], refs[3][2])
    ut = -ca.solve(A, ca.vertcat(*kmr) + m1)
    u0 = ca.vertcat(dhat[3], dhat[4], 0, dhat[5])
    u = ut - u0
    _, dz = _observer(X, z, u, s, P)
    xi_next = xi + s.h * ca.vertcat(*err)
    z_next = z + s.h * on * dz
    return ca.Function("enmpc_step", [X, W, xi, z, on], [ut, u, xi_next, z_next, dhat],
                       ["X", "W", "xi", "z", "on"], ["ut", "u", "xi_next", "z_next", "dhat"])


def build_observer(s: EnmpcSettings, P: dict[str, float]) -> ca.Function:  # noqa: N803
    """``obs(X, z, u, on) -> (dhat, z+)``: the same observer on its own, for a controller
    that is not the closed form (the online NMPC of the rate/delay comparison)."""
    X, z, u, on = ca.SX.sym("X", NX), ca.SX.sym("z", 6), ca.SX.sym("u", 4), ca.SX.sym("on")
    dhat, dz = _observer(X, z, u, s, P)
    return ca.Function("observer", [X, z, u, on], [on * dhat, z + s.h * on * dz],
                       ["X", "z", "u", "on"], ["dhat", "z_next"])
