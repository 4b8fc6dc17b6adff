"""Online NMPC of the same tracking problem (issue 13, point 4): multiple shooting, RTI.

Why: the paper's case for the explicit controller is bandwidth; this is the controller it is
measured against. Same cost as Eq. 9 (1/2 int_0^T (y - w)^T Q (y - w), T = 4 s, Q = I) plus a
small input weight R (an output-only cost leaves the inputs of the last stages undetermined),
the same nominal model (quasi-steady flapping) with the sticks as inputs and their
saturations as bounds (which the closed form cannot have), the same information: the
reference over the horizon is the prefilter's own prediction with the command held (a ramp
continued at its rate); the Taylor polynomial of Eq. 30 is no good here, its fourth-order term
grows to metres over 4 s after a step, and a solver that believes it flies off,
and the same observer's estimate held over the horizon (d_f in the model, u0 added to the
inputs). Discretisation: N stages of T / N, RK4. Real-time iteration: one Gauss-Newton QP per
sample from the shifted previous solution (Diehl et al. 2002), solved by qrqp.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import casadi as ca
import numpy as np

from controllers.common.integrators import rk4_step
from controllers.common.shooting import split, stage_indices
from controllers.helicopter.model import drift_parts, rotation, torque_gain

__all__ = ["NmpcSettings", "OnlineNmpc"]

NXS, NU = 12, 4


@dataclass(frozen=True)
class NmpcSettings:
    """Horizon T (Table 1's), stages N, RK4 substeps, input weight R."""

    T: float = 4.0  # noqa: N815
    N: int = 20  # noqa: N815
    substeps: int = 2
    R: float = 1.0  # noqa: N815 - 1e-2 drove the sticks to their limits on every corner
    Q: tuple[float, float, float, float] = (1.0, 1.0, 1.0, 1.0)  # noqa: N815


def _rhs(P: dict[str, float]) -> ca.Function:  # noqa: N803
    """x' of the nominal 12-state model, u the sticks (plus u0), p = [d_f, u0 of lat lon ped]."""
    x, u, p = ca.SX.sym("x", NXS), ca.SX.sym("u", NU), ca.SX.sym("p", 6)
    X = ca.vertcat(x, u[2], 0)  # noqa: N806 - the closed form's extended state, col = u[2]
    vdot, odot = drift_parts(X, p[0:3], P)
    uc = ca.vertcat(u[0], u[1], u[3]) + p[3:6]
    odot = odot + ca.mtimes(torque_gain(P), uc)
    ang, om = x[6:9], x[9:12]
    phi, theta = ang[0], ang[1]
    Q = ca.vertcat(  # noqa: N806
        ca.horzcat(1, ca.sin(phi) * ca.tan(theta), ca.cos(phi) * ca.tan(theta)),
        ca.horzcat(0, ca.cos(phi), -ca.sin(phi)),
        ca.horzcat(0, ca.sin(phi) / ca.cos(theta), ca.cos(phi) / ca.cos(theta)))
    R = rotation(ang[0], ang[1], ang[2])  # noqa: N806
    xdot = ca.vertcat(ca.mtimes(R, x[3:6]), vdot, ca.mtimes(Q, om), odot)
    return ca.Function("f", [ca.vertcat(x, p), u], [ca.vertcat(xdot, ca.DM.zeros(6))],
                       ["x", "u"], ["xf"])


class OnlineNmpc:
    """RTI NMPC: ``solve(x, W, dhat) -> (u, solve_ms)`` with W the horizon's reference."""

    def __init__(self, P: dict[str, float], s: NmpcSettings = NmpcSettings()) -> None:  # noqa: N803, B008
        self.s = s
        dt = s.T / s.N
        F = rk4_step(_rhs(P), dt, s.substeps)  # noqa: N806
        nw, ix, iu = stage_indices(s.N, NXS, NU)
        w, x0, p, wref = (ca.SX.sym("w", nw), ca.SX.sym("x0", NXS), ca.SX.sym("p", 6),
                          ca.SX.sym("W", 4 * s.N))
        xs, us = split(w, ix, iu)
        g = [xs[0] - x0]
        res = []
        q = np.sqrt(np.asarray(s.Q) * dt)
        for k in range(s.N):
            g.append(F(ca.vertcat(xs[k], p), us[k])[0:NXS] - xs[k + 1])
            y = ca.vertcat(xs[k + 1][0], xs[k + 1][1], xs[k + 1][2], xs[k + 1][8])
            res.append(ca.DM(q) * (y - wref[4 * k:4 * k + 4]))
            res.append(np.sqrt(s.R * dt) * us[k])
        r, gg = ca.vertcat(*res), ca.vertcat(*g)
        jr, jg = ca.jacobian(r, w), ca.jacobian(gg, w)
        par = ca.vertcat(x0, p, wref)
        self._lin = ca.Function("lin", [w, par], [ca.mtimes(jr.T, jr), ca.mtimes(jr.T, r),
                                                  jg, gg])
        h0, _, a0, _ = self._lin(np.zeros(nw), np.zeros(par.numel()))
        self._qp = ca.conic("qp", "qrqp", {"h": h0.sparsity(), "a": a0.sparsity()},
                            {"print_iter": False, "print_header": False,
                             "error_on_fail": False})
        umax = np.array([P["lat_max"], P["lon_max"], P["col_max"], P["ped_max"]])
        self._lb, self._ub = np.full(nw, -np.inf), np.full(nw, np.inf)
        for k in range(s.N):
            self._lb[iu[k]], self._ub[iu[k]] = -umax, umax
        self._ix, self._iu, self._w = ix, iu, np.zeros(nw)
        self.dt = dt

    def horizon_reference(self, w: np.ndarray, wd: np.ndarray, c: np.ndarray, cd: np.ndarray,
                          wn: float, zeta: float) -> np.ndarray:
        """The prefilter (Eq. 72) run forward over the N stages from (w, w'), the command
        held (a ramp at its rate): 4 N values, stage-major (x, y, z, psi)."""
        out = np.empty((self.s.N, 4))
        n_sub = 4
        h = self.dt / n_sub
        for k in range(self.s.N):
            for j in range(n_sub):
                ck = c + cd * (k * self.dt + j * h)
                acc = wn ** 2 * (ck - w) - 2.0 * zeta * wn * wd
                w, wd = w + h * wd + 0.5 * h * h * acc, wd + h * acc
            out[k] = w
        return out.ravel()

    def solve(self, x: np.ndarray, W: np.ndarray, dhat: np.ndarray  # noqa: N803
              ) -> tuple[np.ndarray, float]:
        """One real-time iteration (W from horizon_reference); the first input (sticks with
        u0 still in them: the caller removes it)."""
        t0 = time.perf_counter()
        if not self._w.any():
            self._w[self._ix.ravel()] = np.tile(x, self.s.N + 1)
        par = np.concatenate((x, dhat[0:3], dhat[3:6], W))
        H, gr, A, g = self._lin(self._w, par)  # noqa: N806
        sol = self._qp(h=H, g=gr, a=A, lba=-g, uba=-g, lbx=self._lb - self._w,
                       ubx=self._ub - self._w)
        self._w = self._w + np.asarray(sol["x"]).ravel()
        # no shift: a stage (T / N) is many samples long, so the next sample starts from this
        # plan as it is (the RTI warm start)
        return self._w[self._iu[0]].copy(), 1e3 * (time.perf_counter() - t0)
