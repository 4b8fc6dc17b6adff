"""NMPC and NMHE of the field robot (paper 004), one RTI each per 0.2 s sample.

NMPC: state [x, y, psi], input r, parameters [v, alpha, kappa] (the NMHE's); N = 15 over
3 s, W_x = I, W_u = 10, W_N = 10 W_x, |r| <= 0.1 rad/s, the nearest-point reference.
NMHE: xi = [x, y, psi, v, alpha, kappa] (parameters as random walks), measurements
z = [x, y, v, r] with h = [x, y, v, kappa r_cmd], weights 1/sigma^2 of the paper's
sensor noise, 0 <= alpha, kappa <= 1; horizon M = 20 (4 s; the paper gives none for the
robot), arrival prior the previous solution's second node. ``learn=False`` holds v, alpha,
kappa at the nominal 1 m/s, 1, 1 (the NMHE then estimates only the pose): NMPC without
learning. On a straight the yaw rate is within its noise and kappa is unobservable; the
random walk then let it drift to 0 in 20 s (measured), after which the NMPC cannot turn, so
each window adds a weak pull to the nominal parameters (sigma 0.5 per window).
Both on the shared least-squares shooting OCP (controllers/common/rti.py).
"""

from __future__ import annotations

import time
from collections import deque

import numpy as np

from controllers.common.rti import ShootingOCP
from controllers.common.shooting import stage_indices
from controllers.field_robot.model import shooting_map
from controllers.field_robot.path import NearestPointReference

DT, N, M = 0.2, 15, 20


def _solver(name: str) -> str:
    if name not in ("rti", "ipopt"):
        raise ValueError(f"solver must be rti or ipopt, got {name!r}")
    return name


class FieldNMPC:
    """``make_step(xhat, p) -> (r, info)``."""

    def __init__(self, reference: NearestPointReference, r_max: float = 0.1,
                 solver: str = "rti", qp: str = "kkt") -> None:
        self.reference = reference
        self.solver = _solver(solver)
        nw, i_s, i_c = stage_indices(N, 3, 1)
        h = np.zeros(nw)
        for k in range(1, N + 1):
            h[i_s[k]] = 2.0 * (10.0 if k == N else 1.0)
        h[i_c] = 2.0 * 10.0
        # checked: the KKT step's checks in its generated C (rti.py), the same choices
        self.ocp = ShootingOCP(shooting_map(DT, 2, noise=False), N, 3, h,
                               ipopt=solver == "ipopt", qp=qp, checked=True)
        self._lbw, self._ubw = np.full(nw, -np.inf), np.full(nw, np.inf)
        self._lbw[i_c], self._ubw[i_c] = -r_max, r_max
        self._w: np.ndarray | None = None

    def make_step(self, xhat: np.ndarray, p: np.ndarray) -> tuple[float, dict]:
        ocp = self.ocp
        ref = self.reference.horizon(xhat[0], xhat[1], xhat[2], p[0] * p[1] * DT, N)
        g = np.zeros(ocp.nw)
        g[ocp.i_s[1:]] = -ocp.hdiag[ocp.i_s[1:]] * ref[1:]
        w0 = np.zeros(ocp.nw) if self._w is None else ocp.shift(self._w)
        if self._w is None:
            w0[ocp.i_s] = xhat
        lbw, ubw = self._lbw.copy(), self._ubw.copy()
        lbw[ocp.i_s[0]] = ubw[ocp.i_s[0]] = w0[ocp.i_s[0]] = xhat
        t0, c0 = time.perf_counter(), time.thread_time()
        solve = ocp.rti if self.solver == "rti" else ocp.solve_ipopt
        w, status, iters = solve(w0, np.tile(p.reshape(3, 1), (1, N)), g, lbw, ubw)
        self._w = w
        return float(np.clip(w[ocp.i_c[0]][0], lbw[ocp.i_c[0]][0], ubw[ocp.i_c[0]][0])), {
            "solve_ms": 1e3 * (time.perf_counter() - t0),
            "solve_cpu_ms": 1e3 * (time.thread_time() - c0), "status": status, "iters": iters,
            "ref": ref[0]}


class FieldNMHE:
    """``make_step(z, r_prev) -> (xi, info)`` with z = [x, y, v, r] measured."""

    SIG_Z = (0.03, 0.03, 0.05, 0.0175)
    SIG_ARRIVAL = (0.1, 0.1, 0.1, 0.1, 0.2, 0.2)
    SIG_PROC = (0.01, 0.01, 0.005, 0.002, 0.003, 0.003)
    SIG_NOMINAL = (0.5, 0.5, 0.5)  # per window, toward [1 m/s, 1, 1]

    def __init__(self, learn: bool = True, prior: tuple[float, ...] = (0, 0, 0, 1, 1, 1),
                 solver: str = "rti", qp: str = "kkt", reduced: bool = True) -> None:
        self.solver = _solver(solver)
        nw, i_s, i_c = stage_indices(M, 6, 6)
        self._wz = 1.0 / np.square(self.SIG_Z)
        self._wa = 1.0 / np.square(self.SIG_ARRIVAL)
        self._wn = 1.0 / np.square(self.SIG_NOMINAL) / (M + 1)
        self._nominal = np.array(prior[3:], float)
        h = np.zeros(nw)
        h[i_c] = 2.0 / np.square(self.SIG_PROC)
        # reduced: kappa's random walk meeting its bound takes several active-set steps; the
        # ones after the first on the states-only system (rti.py), the same answer
        self.ocp = ShootingOCP(shooting_map(DT, 2, noise=True), M, 1, h,
                               ipopt=solver == "ipopt", qp=qp, reduced=reduced)
        lo = np.array([-np.inf, -np.inf, -np.inf, 0.0, 0.0, 0.0])
        hi = np.array([np.inf, np.inf, np.inf, 2.0, 1.0, 1.0])
        if not learn:
            lo[3:] = hi[3:] = prior[3:]
        self._lbw, self._ubw = np.full(nw, -np.inf), np.full(nw, np.inf)
        self._lbw[i_s], self._ubw[i_s] = lo, hi
        self._prior = np.array(prior, float)
        # the parts of the window's Hessian and gradient that do not move: the arrival
        # weight, the pull to the nominal and the weights of x, y and v
        self._i_meas = i_s[:, [0, 1, 3, 5]]
        self._h_fixed = np.zeros(nw)
        self._g_fixed = np.zeros(nw)
        self._h_fixed[i_s[0]] += 2.0 * self._wa
        self._h_fixed[i_s[:, 3:]] += 2.0 * self._wn
        self._g_fixed[i_s[:, 3:]] -= 2.0 * self._wn * self._nominal
        self._h_fixed[self._i_meas[:, :3]] += 2.0 * self._wz[:3]
        self._z: deque[np.ndarray] = deque(maxlen=M + 1)
        self._r: deque[float] = deque(maxlen=M + 1)
        self._w: np.ndarray | None = None

    def make_step(self, z: np.ndarray, r_prev: float) -> tuple[np.ndarray, dict]:
        """z measured now; r_prev the command applied over the interval that ended now: the
        gyro's r is kappa r_prev, and that interval's dynamics used it. The newest xi."""
        ocp = self.ocp
        self._z.append(np.asarray(z, float))
        self._r.append(float(r_prev))
        if len(self._z) <= M:
            xi = self._prior.copy()
            xi[:2] = z[:2]
            return xi, {"solve_ms": 0.0, "solve_cpu_ms": 0.0, "status": "filling", "iters": 0}
        h = ocp.hdiag + self._h_fixed
        g = self._g_fixed.copy()
        g[ocp.i_s[0]] -= 2.0 * self._wa * self._prior
        # residuals x, y (slots 0, 1), v (slot 3), r - kappa r_k (slot 5), all nodes at once
        zs, rs = np.array(self._z), np.array(self._r)
        meas = zs[:, :4].copy()
        meas[:, 3] *= rs
        g[self._i_meas] -= 2.0 * self._wz * meas
        h[self._i_meas[:, 3]] += 2.0 * self._wz[3] * rs * rs
        par = np.array([list(self._r)[1:]])
        if self._w is None:
            w0 = np.zeros(ocp.nw)
            w0[ocp.i_s] = self._prior
            for k, zk in enumerate(self._z):
                w0[ocp.i_s[k][:2]] = zk[:2]
        else:
            w0 = ocp.shift(self._w)
            w0[ocp.i_c[-1]] = 0.0
        t0, c0 = time.perf_counter(), time.thread_time()
        if self.solver == "rti":
            w, status, iters = ocp.rti(w0, par, g, self._lbw, self._ubw, hdiag=h)
        else:  # the same NLP with this window's weights, to convergence
            w, status, iters = ocp.solve_ipopt(w0, par, g, self._lbw, self._ubw, hdiag=h)
        self._w = w
        self._prior = np.clip(w[ocp.i_s[1]], self._lbw[ocp.i_s[1]], self._ubw[ocp.i_s[1]])
        return w[ocp.i_s[-1]].copy(), {"solve_ms": 1e3 * (time.perf_counter() - t0),
                                       "solve_cpu_ms": 1e3 * (time.thread_time() - c0),
                                       "status": status, "iters": iters}
