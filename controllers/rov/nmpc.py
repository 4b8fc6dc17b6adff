"""Horizontal docking NMPC of the ROV paper (Sec. 4, Eq. (28)).

Paper: "Optimization of Trajectory Generation and Tracking Control Method for Autonomous
Underwater Docking" (J. Mar. Sci. Eng., 2024).

    min  sum_{k=1..N} |xi_k - xi_d,k|_Q^2 + |xi_N - xi_d,N|_P^2 + sum_{k=0..N-1} |u_k - u_d,k|_R^2
    s.t. xi_{k+1} = F(xi_k, u_k)  (RK4 of the nominal horizontal model), xi_0 = measured
         |u_k,i| <= thrust_max                        (Remark 2)
         corridor box on x, y, psi of xi_k, k >= 1     (Remark 3)
         dV/dxi f(xi_0, u_0) <= dV/dxi f(xi_0, l(xi_0))  (Lyapunov contraction, Remark 4)

xi = [x, y, psi, u, v, r] (the paper's horizontal error state; with ``thrust_lag`` the four
applied thrusts T1..T4 are appended and u are their set-points), u = T1..T4. u_d is the
feedforward Theta_h^+ tau_d of Eqs. (25)-(27); the R term penalises u~ = u - u_d, the
"control error" the paper defines with Eq. (28) (penalising u itself would fight the
feedforward: R |u|^2 ~ 1 against Q |e|^2 ~ 1e-3 at the paper's weights).

Contraction constraint. V = 1/2 s' M(psi) s + 1/2 eta~' G_p eta~ (Eq. (32)) and the model is
control-affine, so dV/dxi f(xi_0, u) = c' Theta_h u + (terms without u) with
c = Theta_h' R(psi)' s: the constraint is the single *linear* row c' u_0 <= c' l(xi_0), exact
(no linearisation), l = Theta_h^+ l_bar(xi_0) from the backstepping law with
G_p = G_d = I. The paper assumes l within the thrust limits (Theorem 1); when it is not,
l is clipped to them, which keeps the row always satisfiable (u_0 = l_sat). With the thrust
lag both inputs act through the same next applied thrust T_1 = a T_0 + (1 - a) u (a =
exp(-delta / tau)), so comparing V' at T_1(u_0) and at T_1(l_sat) gives the same row
c' u_0 <= c' l_sat. (Comparing T_1(u_0) against l_sat itself would demand u_0 ~ l / (1 - a),
five times the needed thrust: it drove the commands into saturation.)

Real-time iteration as in controllers/hovercraft/nmpc.py: every cost term is linear least
squares, so the Gauss-Newton Hessian is constant; one linearisation + one structured QP
(HPIPM, N = 5, built once) per sample from the shifted previous solution. ``solver="ipopt"``
solves the same NLP to convergence.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import casadi as ca
import numpy as np

from controllers.common.integrators import rk4_step
from controllers.common.shooting import qp_iteration, split, stage_indices
from controllers.common.solver_settings import solver_problems
from controllers.common.status import SOLVED
from controllers.rov.backstepping import backstepping_tau
from controllers.rov.model import body_reference, horizontal_allocation, horizontal_rhs

NXE = 6  # tracked horizontal state
NU = 4
U_SCALE = 100.0  # QP thrust unit (N): keeps the Hessian of R = 1e-4 N^-2 next to P = 1e7 m^-2
_SOLVERS = ("rti", "ipopt")
_QP_SOLVERS = ("hpipm", "qrqp", "osqp", "qpoases")
_THRUST_SOURCES = ("estimate", "state")


@dataclass(frozen=True)
class NmpcSettings:
    """Paper Sec. 5.2: delta = 0.01 s, N = 5, Q, R, P as below, G_p = G_d = I.

    ``thrust_lag``: predict with the doc's first-order thrust lag (the plant has it, the paper's
    model does not); the applied thrusts are then part of the state, taken from the
    controller's own lag model of its commands (``thrust_source="estimate"``) or from
    x[8:12] of the measured 14-state (``"state"``). ``corridor``: Remark 3 state bounds.
    ``lyapunov``: the contraction row.
    """

    delta: float = 0.01
    N: int = 5
    Q: tuple[float, ...] = (1e3, 2e3, 5e3, 1e2, 1e2, 1e2)
    R: tuple[float, ...] = (1e-4, 1e-4, 1e-4, 1e-4)
    P: tuple[float, ...] = (2e6, 1e7, 3e4, 10.0, 10.0, 10.0)
    Gp: tuple[float, float, float] = (1.0, 1.0, 1.0)
    Gd: tuple[float, float, float] = (1.0, 1.0, 1.0)
    thrust_max: float | None = None
    thrust_lag: bool = True
    thrust_source: str = "estimate"
    corridor: bool = True
    corridor_margin: float = 0.01
    lyapunov: bool = True
    substeps: int = 1
    solver: str = "rti"
    qp_solver: str = "hpipm"
    rti_iters: int = 1
    ipopt_max_iter: int = 100
    ipopt_tol: float = 1e-10

    def __post_init__(self) -> None:
        problems = []
        if not self.delta > 0.0:
            problems.append(f"delta must be > 0, got {self.delta!r}")
        if not (isinstance(self.N, int) and self.N >= 1):
            problems.append(f"N must be an integer >= 1, got {self.N!r}")
        for name, n in (("Q", NXE), ("P", NXE), ("R", NU), ("Gp", 3), ("Gd", 3)):
            v = getattr(self, name)
            if len(v) != n:
                problems.append(f"{name} must have {n} entries, got {len(v)}")
            elif any(not (g >= 0.0) for g in v) or (name in ("R", "Gp", "Gd")
                                                      and any(g <= 0.0 for g in v)):
                problems.append(f"{name} must be non-negative (R, Gp, Gd positive), got {v!r}")
        if self.thrust_max is not None and not self.thrust_max > 0.0:
            problems.append(f"thrust_max must be > 0, got {self.thrust_max!r}")
        if self.thrust_source not in _THRUST_SOURCES:
            problems.append(f"thrust_source must be one of {_THRUST_SOURCES}, got "
                            f"{self.thrust_source!r}")
        if not self.corridor_margin >= 0.0:
            problems.append(f"corridor_margin must be >= 0, got {self.corridor_margin!r}")
        problems += solver_problems(self, _SOLVERS, _QP_SOLVERS)
        if problems:
            raise ValueError("invalid NmpcSettings: " + "; ".join(problems))



class RovNMPC:
    """``make_step(t, x)`` -> (T1..T4 set-points, info); x the 8- or 14-state of the plant.

    The shooting map, its Jacobian and the QP (or NLP) solver are built once here.
    """

    def __init__(self, settings: NmpcSettings, params: dict[str, float], trajectory) -> None:
        self.settings = s = settings
        self.params = params
        self.trajectory = trajectory
        self.umax = float(params["thrust_max"] if s.thrust_max is None else s.thrust_max)
        self._th = horizontal_allocation(params)
        self._th_pinv = self._th.T @ np.linalg.inv(self._th @ self._th.T)
        self._a_lag = math.exp(-s.delta / params["thrust_tau"])
        self.nx = nx = NXE + (NU if s.thrust_lag else 0)
        n = s.N
        f_phys = rk4_step(horizontal_rhs(params, s.thrust_lag), s.delta, s.substeps)
        # scaled variables: thrusts (inputs and lag states) in units of U_SCALE newtons
        self._sx = np.ones(nx)
        self._sx[NXE:] = U_SCALE
        xs_sym, us_sym = ca.SX.sym("x", nx), ca.SX.sym("u", NU)
        self._F = ca.Function(
            "Fs", [xs_sym, us_sym],
            [f_phys(self._sx * xs_sym, U_SCALE * us_sym) / self._sx])
        self._nw, self._ix, self._iu = stage_indices(n, nx, NU)
        w = ca.SX.sym("w", self._nw)
        xs, us = split(w, self._ix, self._iu)
        cl = ca.SX.sym("cl", NU)
        # constraint rows, stage-wise for HPIPM: dynamics of stage k, then its general rows
        rows = [self._F(xs[0], us[0]) - xs[1], ca.dot(cl, us[0])]
        for k in range(1, n):
            rows.append(self._F(xs[k], us[k]) - xs[k + 1])
        g_all = ca.vertcat(*rows)
        self._row_lyap = nx  # index of the contraction row
        self._ng = int(g_all.numel())
        # constant Gauss-Newton Hessian (diagonal) and weights
        hdiag = np.zeros(self._nw)
        q, p, r = np.array(s.Q), np.array(s.P), np.array(s.R)
        self._wx = np.zeros((n + 1, NXE))
        for k in range(1, n + 1):
            self._wx[k] = q + (p if k == n else 0.0)
            hdiag[self._ix[k][:NXE]] += 2.0 * self._wx[k]
        r = r * U_SCALE**2
        for k in range(n):
            hdiag[self._iu[k]] += 2.0 * r
        hdiag += 1e-9  # strictly convex in the free thrust-state slots
        self._hdiag = hdiag
        self._r = r
        lbw = np.full(self._nw, -np.inf)
        ubw = np.full(self._nw, np.inf)
        lbw[self._iu] = -self.umax / U_SCALE
        ubw[self._iu] = self.umax / U_SCALE
        self._lbw, self._ubw = lbw, ubw
        if s.solver == "rti":
            jac = ca.jacobian(g_all, w)
            self._lin = ca.Function("lin", [w, cl], [jac, ca.mtimes(jac, w) - g_all])
            self._a_sp = jac.sparsity()
            h_sp = ca.Sparsity.diag(self._nw)
            self._H = ca.DM(h_sp, hdiag)
            opts: dict = {"error_on_fail": False}
            if s.qp_solver == "hpipm":
                # free variables reach HPIPM as +-inf boxes: the default 1e8 made both
                # "speed" and "speed_abs" stall at iter_max on some samples; 1e4 (far
                # beyond any state here: metres, m/s, thrust / 100 N) converges in ~12
                opts.update(N=n, nx=[nx] * (n + 1), nu=[NU] * n + [0], ng=[1] + [0] * n,
                            inf=1e4,
                            hpipm={"iter_max": 50, "mode": "speed", "warm_start": 0})
            elif s.qp_solver == "qrqp":
                opts.update(print_iter=False, print_header=False, print_info=False)
            elif s.qp_solver == "osqp":
                opts.update(osqp={"verbose": False, "eps_abs": 1e-9, "eps_rel": 1e-9})
            elif s.qp_solver == "qpoases":
                opts.update(printLevel="none", sparse=True)
            self._qp = ca.conic("qp", s.qp_solver, {"h": h_sp, "a": self._a_sp}, opts)
        else:
            gv = ca.SX.sym("gv", self._nw)
            cost = 0.5 * ca.dot(w, ca.DM(hdiag) * w) + ca.dot(gv, w)
            nlp = {"x": w, "p": ca.vertcat(gv, cl), "f": cost, "g": g_all}
            opts = {"ipopt": {"print_level": 0, "max_iter": s.ipopt_max_iter,
                              "tol": s.ipopt_tol, "sb": "yes"},
                    "print_time": False, "error_on_fail": False}
            self._nlp = ca.nlpsol("nlp", "ipopt", nlp, opts)
        # made once: the per-sample set-up's constant arrays (the same values each sample)
        self._dyn = np.ones(self._ng, dtype=bool)  # the dynamics rows (not the contraction)
        self._dyn[self._row_lyap] = False
        self._ref_dt = s.delta * np.arange(s.N + 1)  # reference stages' offsets from t
        self._box_ks = np.arange(1, s.N + 1)
        self._box_dt = s.delta * self._box_ks
        self._kp = np.array([s.Gp[0], s.Gp[1], 1.0, s.Gp[2]])
        self._kd = np.array([s.Gd[0], s.Gd[1], 1.0, s.Gd[2]])
        self.reset()

    # ------------------------------------------------------------------------------------
    def reset(self) -> None:
        """Forget the warm start and the thrust estimate (thrusts assumed zero)."""
        self._w: np.ndarray | None = None
        self._thrust = np.zeros(NU)
        self._psi_prev: float | None = None

    def reference(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """xi_d at t + k delta (k = 0..N, rows) and u_d = Theta_h^+ tau_d (same rows)."""
        ts = t + self._ref_dt
        pos, vel, acc, _ = self.trajectory.sample(ts)
        nu, _, tau = body_reference(self.params, pos, vel, acc)
        xi_d = np.column_stack([pos[:, [0, 1, 3]], nu[:, [0, 1, 3]]])
        u_d = tau[:, [0, 1, 3]] @ self._th_pinv.T
        return xi_d, u_d

    def _corridor_bounds(
        self, t: float, pos0: np.ndarray, rate0: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Box on (x, y, psi) per stage 1..N, widened so the QP stays feasible.

        The boxes are hard limits for the plan, but the vehicle can sit on (or, disturbed,
        just outside) a face moving outwards, and no thrust stops it within one 10 ms
        sample. So each stage's box is widened to hold the measured pose drifting on at its
        present rate for k samples, plus ``corridor_margin``.
        """
        s = self.settings
        plan = self.trajectory.plan
        ts = t + self._box_dt
        j = np.clip(np.searchsorted(plan.curve.breaks, ts, side="right") - 1, 0,
                    len(plan.boxes) - 1)
        b = plan.boxes[j][:, [0, 1, 3], :]  # (N, 3, 2)
        drift = pos0[None, :] + rate0[None, :] * self._box_dt[:, None]
        lo = np.minimum(b[:, :, 0], np.minimum(drift, pos0[None, :])) - s.corridor_margin
        hi = np.maximum(b[:, :, 1], np.maximum(drift, pos0[None, :])) + s.corridor_margin
        return lo, hi

    def _lyapunov_row(
        self, xh: np.ndarray, x8: np.ndarray, t: float
    ) -> tuple[np.ndarray, float, bool, bool]:
        """(c_row, upper bound, relaxed, clipped) of the contraction constraint."""
        pos, vel, acc, _ = self.trajectory.sample(t)
        tau_l = backstepping_tau(self.params, x8, (pos[0], vel[0], acc[0]), self._kp,
                                 self._kd)
        l_h = self._th_pinv @ tau_l[[0, 1, 3]]
        clipped = bool(np.any(np.abs(l_h) > self.umax))
        l_sat = np.clip(l_h, -self.umax, self.umax)
        self._l_sat = l_sat
        psi = x8[3]
        c, sn = math.cos(psi), math.sin(psi)
        eta_dot = np.array([c * x8[4] - sn * x8[5], sn * x8[4] + c * x8[5], x8[7]])
        e = x8[[0, 1, 3]] - pos[0, [0, 1, 3]]
        s_vec = eta_dot - (vel[0, [0, 1, 3]] - e)
        rt_s = np.array([c * s_vec[0] + sn * s_vec[1], -sn * s_vec[0] + c * s_vec[1], s_vec[2]])
        row = self._th.T @ rt_s
        # normalise: on the reference s ~ 1e-6 and an unscaled row is a degenerate
        # 0 u <= 0 that slows the interior point method; the half-space is unchanged
        nrm = float(np.linalg.norm(row))
        row = row / nrm if nrm > 1e-12 else np.zeros(NU)
        ub = float(row @ l_sat) if nrm > 1e-12 else np.inf
        relaxed = False  # u_0 = l_sat always satisfies the row
        return row, ub, relaxed, clipped

    def _initial_guess(self, x0: np.ndarray, u_d: np.ndarray) -> np.ndarray:
        n = self.settings.N
        w = np.empty(self._nw)
        if self._w is None:
            w[self._ix] = x0
            w[self._iu] = u_d[:n] / U_SCALE
        else:
            old = self._w
            w[self._ix[:-1]] = old[self._ix[1:]]
            w[self._iu[:-1]] = old[self._iu[1:]]
            w[self._iu[-1]] = old[self._iu[-1]]
            w[self._ix[-1]] = np.asarray(self._F(old[self._ix[n]], old[self._iu[-1]])).ravel()
        w[self._ix[0]] = x0
        return w

    def make_step(self, t: float, x: np.ndarray) -> tuple[np.ndarray, dict]:
        """One sample: measured state (8 or 14 entries) at t -> T1..T4 set-points, info."""
        s = self.settings
        x = np.asarray(x, dtype=float).copy()
        if x.ndim != 1 or x.shape[0] not in (8, 14):
            raise ValueError(f"state must have shape (8,) or (14,), got {x.shape}")
        if self._psi_prev is not None:
            x[3] = self._psi_prev + math.remainder(x[3] - self._psi_prev, 2 * math.pi)
        self._psi_prev = float(x[3])
        xh = x[[0, 1, 3, 4, 5, 7]]
        if s.thrust_lag:
            if s.thrust_source == "state":
                if x.shape[0] != 14:
                    raise ValueError("thrust_source='state' needs the 14-state with thrusts")
                thr = x[8:12]
            else:
                thr = self._thrust
            xh = np.concatenate((xh, thr / U_SCALE))
        xi_d, u_d = self.reference(t)
        # keep the reference heading on the branch of the measured one
        xi_d[:, 2] += 2 * math.pi * round((x[3] - xi_d[0, 2]) / (2 * math.pi))
        # all stages at once: the same elementwise products as one stage at a time
        gvec = np.zeros(self._nw)
        gvec[self._ix[1:, :NXE]] = -2.0 * self._wx[1:] * xi_d[1:]
        gvec[self._iu] = -2.0 * self._r * u_d[: s.N] / U_SCALE
        lbw, ubw = self._lbw.copy(), self._ubw.copy()
        lbw[self._ix[0]] = xh
        ubw[self._ix[0]] = xh
        if s.corridor and self.trajectory.plan is not None:
            c3, s3 = math.cos(x[3]), math.sin(x[3])
            rate = np.array([c3 * x[4] - s3 * x[5], s3 * x[4] + c3 * x[5], x[7]])
            lo, hi = self._corridor_bounds(t, x[[0, 1, 3]], rate)
            lbw[self._ix[1:, :3]] = lo
            ubw[self._ix[1:, :3]] = hi
        lba = np.zeros(self._ng)
        uba = np.zeros(self._ng)
        row, ub, relaxed, clipped = self._lyapunov_row(xh, x[:8], t)
        lba[self._row_lyap] = -np.inf
        uba[self._row_lyap] = ub if s.lyapunov else np.inf
        w0 = self._initial_guess(xh, u_d)

        t0 = time.perf_counter()
        if s.solver == "rti":
            w, status, iters = self._solve_rti(w0, gvec, row * U_SCALE, lba, uba, lbw, ubw)
        else:
            w, status, iters = self._solve_ipopt(w0, gvec, row * U_SCALE, lba, uba, lbw, ubw)
        solve_ms = 1e3 * (time.perf_counter() - t0)

        fallback = status not in SOLVED
        if fallback:  # a failed QP's iterate is no input: apply the auxiliary law (feasible)
            u = self._l_sat.copy()
            self._w = None
        else:
            self._w = w
            u = np.clip(U_SCALE * w[self._iu[0]], -self.umax, self.umax)
        lyap_val = float(row @ u)
        active = bool(s.lyapunov and np.isfinite(ub) and lyap_val >= ub - 1e-6 * self.umax)
        self._thrust = self._a_lag * self._thrust + (1.0 - self._a_lag) * u
        info = {"solve_ms": solve_ms, "status": status, "iters": iters,
                "lyap_margin": ub - lyap_val, "lyap_active": active, "lyap_relaxed": relaxed,
                "lyap_clipped": clipped, "fallback": fallback}
        return u, info

    def _solve_rti(self, w, gvec, row, lba, uba, lbw, ubw) -> tuple[np.ndarray, str, int]:
        status, iters = "", 0
        for _ in range(self.settings.rti_iters):
            a_mat, b = self._lin(w, row)
            b = np.asarray(b).ravel()
            lo, hi = lba.copy(), uba.copy()
            dyn = self._dyn
            lo[dyn] = b[dyn]
            hi[dyn] = b[dyn]
            w, status, n, step = qp_iteration(self._qp, w, h=self._H, g=gvec, a=a_mat,
                                              lba=lo, uba=hi, lbx=lbw, ubx=ubw)
            iters += n
            if step < 1e-12:
                break
        return w, status, iters

    def _solve_ipopt(self, w, gvec, row, lba, uba, lbw, ubw) -> tuple[np.ndarray, str, int]:
        sol = self._nlp(x0=w, p=np.concatenate((gvec, row)), lbx=lbw, ubx=ubw, lbg=lba,
                        ubg=uba)
        st = self._nlp.stats()
        return (np.asarray(sol["x"]).ravel(), str(st.get("return_status", "?")),
                int(st.get("iter_count", 0)))
