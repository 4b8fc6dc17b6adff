"""Conventional NMPC of the hovercraft paper ("DMPC", Sec. 2.2 and 4.2).

Paper: "Trajectory Tracking of Unmanned Hovercraft: Event-Triggered NMPC Under Actuation
Limits and Disturbances" (Actuators, 2026).

Problem (fixed horizon Np, sample h):

    min  sum_{k=1..Np} |y_k - y_ref,k|_Q^2 + |y_Np - y_ref,Np|_P^2
       + sum_{k=0..Np-1} |u_k|_R^2 + |u_k - u_{k-1}|_Rdu^2
    s.t. x_{k+1} = F(x_k, u_k)    (RK4 of the nominal model), x_0 = measured state
         |u_k| <= u_max,  |u_k - u_{k-1}| <= du_max,  u_{-1} = previously applied input

with y = (x, y, psi). Multiple shooting: the states are decision variables. To keep every
constraint a simple bound (and the QP in the block-banded OCP form a structure-exploiting
solver wants), the state is augmented with the previous input, z = [x; u_prev], and the
decision input is the move du: u_k = u_prev,k + du_k. The rate limit is then a bound on du_k
and the input limit a bound on the u-part of z_{k+1}.

Every cost term is linear least squares in the decision variables, so the Gauss-Newton
Hessian is constant (built once) and only the dynamics are linearised each sample. The
default ``solver="rti"`` is a real-time iteration: one (or ``rti_iters``) Gauss-Newton SQP
step per sample from the shifted previous solution, the QP solved by casadi's ``conic``
interface (HPIPM by default, a Riccati-based interior point method for exactly this OCP
structure). ``qp_solver="kkt"`` solves the same QP as the tricopter's RTI does
(``controllers/common/rti.py``): the KKT system of the dynamics plus the bounds held active,
linearisation and sparse QR in one Function run as generated C, a few active-set steps, and
HPIPM when they do not settle. ``solver="ipopt"`` solves the same NLP to convergence, for
comparison.

Preparation and feedback (Diehl's real-time iteration split): ``prepare()`` after an answer,
``make_step`` at arrival; see `controllers/hovercraft/prepared.py`.
"""

from __future__ import annotations

import math
import time
import warnings

import casadi as ca
import numpy as np

from controllers.common.integrators import rk4_step
from controllers.common.references import TrajectoryReference
from controllers.common.rti import ShootingOCP
from controllers.common.shooting import qp_iteration, split, stage_indices
from controllers.hovercraft.model import NU, NX, nominal_rhs
from controllers.hovercraft.nmpc_settings import NY, NmpcSettings
from controllers.hovercraft.prepared import Prepared
from controllers.hovercraft.ref_ahead import ReferenceAhead
from controllers.hovercraft.rti_buffer import BufferedRti, bufferable, split_lin
from controllers.hovercraft.warm_start import WarmStart

TWO_PI = 2.0 * math.pi
NZ = NX + NU  # augmented state [x; u_prev]
assert NU == 2, "make_step's input clips are written out for (tau_u, tau_r)"


def _as_slice(idx: np.ndarray) -> slice:
    """The slice of a run of consecutive indices (the same elements, a view's cost)."""
    lo = int(idx[0])
    if not np.array_equal(idx, np.arange(lo, lo + idx.size)):
        raise ValueError("stage slots are not contiguous")
    return slice(lo, lo + idx.size)


def _clip(v: float, lo: float, hi: float) -> float:
    """np.minimum(np.maximum(v, lo), hi) on one float, bit for bit: with lo < hi both
    nonzero, a tie is one value, and a NaN v stays v (max and min keep their first
    argument unless the other compares greater or less, which nothing does with NaN)."""
    return min(max(v, lo), hi)


def wrap_angle(a: float) -> float:
    """Wrap an angle to (-pi, pi]."""
    return a - TWO_PI * math.ceil((a - math.pi) / TWO_PI)


class HovercraftNMPC:
    """Tracking NMPC around the nominal model; ``make_step(t, x)`` gives u = [tau_u, tau_r].

    Everything (shooting map, Jacobians, QP or NLP solver) is built once here; a step is one
    numeric call to each of two casadi Functions plus a little numpy.
    """

    def __init__(
        self,
        settings: NmpcSettings,
        params: dict[str, float],
        reference: TrajectoryReference,
    ) -> None:
        self.settings = settings
        self.reference = reference
        s = settings
        n = s.Np
        self._u_max = np.array(
            s.u_max if s.u_max is not None else (params["tau_u_max"], params["tau_r_max"]),
            dtype=float,
        )
        self._du_max = np.array(s.du_max, dtype=float)
        self._neg_u_max, self._neg_du_max = -self._u_max, -self._du_max  # the clips' floors
        # (floors, ceilings) of u and du as Python floats, for `_clip`
        self._limits = ((self._neg_u_max.tolist(), self._u_max.tolist()),
                        (self._neg_du_max.tolist(), self._du_max.tolist()))

        # --- shooting map on the augmented state ------------------------------------------
        f_disc = rk4_step(nominal_rhs(params), s.h, s.substeps)
        self._roll = f_disc.mapaccum("roll", n)  # (x0, U[NU x n]) -> X[NX x n], predictions
        z = ca.SX.sym("z", NZ)
        du = ca.SX.sym("du", NU)
        u_k = z[NX:] + du
        self._G = ca.Function(
            "G", [z, du], [ca.vertcat(f_disc(z[:NX], u_k), u_k)], ["z", "du"], ["zf"]
        )

        # --- decision vector w = [z0, du0, z1, du1, ..., z_{N-1}, du_{N-1}, z_N] -----------
        self._nw, self._iz, self._idu = stage_indices(n, NZ, NU)
        w = ca.SX.sym("w", self._nw)
        zs, dus = split(w, self._iz, self._idu)
        gaps = ca.vertcat(*[self._G(zs[k], dus[k]) - zs[k + 1] for k in range(n)])

        # --- constant Gauss-Newton Hessian and the reference-to-gradient map -----------------
        hdiag = np.zeros(self._nw)
        self._gmap = np.zeros((self._nw, n * NY))  # g = gmap @ yref (flattened k-major)
        q, p = np.array(s.Q), np.array(s.P)
        for k in range(1, n + 1):
            wy = q + (p if k == n else 0.0)
            rows = self._iz[k][:NY]
            hdiag[rows] += 2.0 * wy
            self._gmap[rows, (k - 1) * NY + np.arange(NY)] = -2.0 * wy
            hdiag[self._iz[k][NX:]] += 2.0 * np.array(s.R)
        for k in range(1 if s.du_from_1 else 0, n):
            hdiag[self._idu[k]] += 2.0 * np.array(s.R_du)
        if s.du_from_1:  # du_0 is still priced through u_1's R term; keep H strictly > 0
            hdiag[self._idu[0]] += 1e-9
        self._hdiag = hdiag
        self._wy = np.array([q + (p if k == n else 0.0) for k in range(1, n + 1)])
        self._ww, self._wyy = np.empty(self._nw), np.empty((n, NY))  # the cost's products

        # --- bounds (z0 slots are overwritten each step) ------------------------------------
        lbw = np.full(self._nw, -np.inf)
        ubw = np.full(self._nw, np.inf)
        for k in range(1, n + 1):
            lbw[self._iz[k][NX:]] = -self._u_max
            ubw[self._iz[k][NX:]] = self._u_max
        for k in range(n):
            lbw[self._idu[k]] = -self._du_max
            ubw[self._idu[k]] = self._du_max
        self._lbw, self._ubw = lbw, ubw
        # z0's and du0's slots are contiguous (`stage_indices`): sliced, not fancy-indexed
        self._z0_at = _as_slice(self._iz[0])
        self._du0_at = _as_slice(self._idu[0])
        # per-sample bounds: only the z0 slots change (and the terminal box, when set), so
        # without a terminal set they are written in place instead of copied every sample
        self._lbw_k, self._ubw_k = lbw.copy(), ubw.copy()
        self._ref_offsets = s.h * np.arange(0, n + 1)  # the reference's times after t
        self._ref_rows = ReferenceAhead(reference, self._ref_offsets, s.h)
        self._warm = WarmStart(self._G, self._iz, self._idu, self._nw)
        self._last_t: float | None = None  # the last sample's time (`prepare` predicts on)
        self._prep: Prepared | None = None
        self.prepare_ms = self.prepare_cpu_ms = 0.0  # the last preparation's, not sent
        self.prepared_steps = 0  # samples solved by the feedback phase alone

        if s.solver == "rti":
            self._build_rti(w, gaps)
        else:
            self._build_ipopt(w, gaps)
        self.reset()

    # ------------------------------------------------------------------------------------
    def _build_rti(self, w: ca.SX, gaps: ca.SX) -> None:
        """Linearisation Function (A, b of A w = b) and the conic QP solver, built once;
        for ``qp_solver="kkt"`` the shared shooting OCP (its gaps are these: same G, same
        stage layout) with its compiled KKT step (one stage's linearisation looped: `compact`),
        gcc building it in a process of its own."""
        s = self.settings
        self.jit_active = False
        self._ocp: ShootingOCP | None = None
        self._hp_steps = 0
        if s.qp_solver == "kkt":
            self._ocp = ShootingOCP(self._G, s.Np, 0, self._hdiag, qp="kkt",
                                    chained_bounds=True, compact=True)
            self._no_par = np.zeros((0, s.Np))
            return
        jac = ca.jacobian(gaps, w)
        outs = [jac, ca.mtimes(jac, w) - gaps]
        self._lin_def = (w, outs)  # `_full_lin` builds the one Function when it is needed
        self._lin: ca.Function | None = None
        split = None
        if s.qp_solver == "hpipm" and s.rti_iters == 1 and s.terminal_eps is None \
                and not s.jit:
            got = split_lin(w, jac, outs[1], NZ + NU, NZ)  # node 0's z0 and du0 columns
            if got is not None:
                split = (*got, NZ)
        if split is None:
            self._full_lin()
        if s.jit:
            jit_opts = {"jit": True, "compiler": "shell", "jit_options": {"flags": ["-O2"]}}
            try:
                self._lin = ca.Function("lin_jit", [w], outs, ["w"], ["A", "b"], jit_opts)
                self.jit_active = True
            except RuntimeError as exc:  # no compiler / failed build: keep the VM version
                warnings.warn(f"NMPC jit failed, using interpreted Function: {exc}", stacklevel=2)
        self._lin_sp = jac.sparsity()
        h_sp = ca.Sparsity.diag(self._nw)
        self._H = ca.DM(h_sp, self._hdiag)
        n = s.Np
        opts: dict = {"error_on_fail": False}
        if s.qp_solver == "hpipm":
            opts.update(
                N=n,
                nx=[NZ] * (n + 1),
                nu=[NU] * n + [0],
                ng=[0] * (n + 1),
                # "speed_abs": absolute tolerances. The relative modes stall at iter_max
                # here because the unbounded variables reach HPIPM as +-1e8 boxes.
                hpipm={"iter_max": 50, "mode": "speed_abs", "warm_start": 0},
            )
        elif s.qp_solver == "qrqp":
            opts.update(print_iter=False, print_header=False, print_info=False)
        elif s.qp_solver == "osqp":
            opts.update(
                osqp={"verbose": False, "eps_abs": 1e-7, "eps_rel": 1e-7}, warm_start_primal=True
            )
        elif s.qp_solver == "qpoases":
            opts.update(printLevel="none", sparse=True)
        self._qp = ca.conic("qp", s.qp_solver, {"h": h_sp, "a": self._lin_sp}, opts)
        # with the split, the two halves are the buffered linearisation (the one Function
        # only for the unbuffered path, built if that runs)
        self._rti: BufferedRti | None = (
            BufferedRti(self._lin, self._qp, self._hdiag, split)
            if bufferable(self._lin_sp, outs[1].sparsity(), w.sparsity(), self._qp) else None)

    def _full_lin(self) -> ca.Function:
        """The linearisation as one Function (A, b of A w = b), built on first use."""
        if self._lin is None:
            w, outs = self._lin_def
            self._lin = ca.Function("lin", [w], outs, ["w"], ["A", "b"])
        return self._lin

    def _build_ipopt(self, w: ca.SX, gaps: ca.SX) -> None:
        """The same NLP for IPOPT: parameters z0 and the flattened reference."""
        s = self.settings
        self._ocp = None
        self._hp_steps = 0
        yref = ca.SX.sym("yref", s.Np * NY)
        cost = 0.5 * ca.dot(w, ca.DM(self._hdiag) * w) + ca.dot(ca.DM(self._gmap) @ yref, w)
        nlp = {"x": w, "p": yref, "f": cost, "g": gaps}
        opts = {
            "ipopt": {
                "print_level": 0,
                "max_iter": s.ipopt_max_iter,
                "tol": s.ipopt_tol,
                "sb": "yes",
            },
            "print_time": False,
            "error_on_fail": False,
        }
        self._nlp = ca.nlpsol("nlp", "ipopt", nlp, opts)
        self._ng = int(gaps.numel())

    # ------------------------------------------------------------------------------------
    def reset(self, u_prev: np.ndarray | None = None) -> None:
        """Forget the warm start; ``u_prev`` is the input applied before the first step."""
        self._u_prev = np.zeros(NU) if u_prev is None else np.asarray(u_prev, float).copy()
        self._psi_prev: float | None = None
        self._w: np.ndarray | None = None
        self._lam_g: np.ndarray | None = None
        self._prep = None

    @property
    def prediction(self) -> np.ndarray | None:
        """Last predicted state trajectory, shape (Np + 1, 6), or None before the first step."""
        if self._w is None:
            return None
        return self._w[self._iz][:, :NX].copy()

    def plan_inputs(self) -> np.ndarray | None:
        """The last solution's inputs u_0 .. u_{Np-1}, shape (Np, 2), or None."""
        if self._w is None:
            return None
        return self._w[self._iz[1:]][:, NX:].copy()

    def rollout(self, x: np.ndarray, inputs: np.ndarray) -> np.ndarray:
        """Nominal predicted states x_1 .. x_Np from x under ``inputs`` (Np rows), (Np, 6)."""
        return np.asarray(self._roll(x, np.asarray(inputs, float).T)).T

    def adopt(self, other: HovercraftNMPC) -> None:
        """Take over another horizon's warm start (its plan cut or padded to this Np), its
        last input and its heading branch: how the adaptive horizon switches solvers."""
        self._u_prev = other._u_prev.copy()
        self._psi_prev = other._psi_prev
        if other._w is None:
            self._w = None
            return
        n_old, n = other.settings.Np, self.settings.Np
        w = np.empty(self._nw)
        for k in range(n + 1):
            w[self._iz[k]] = other._w[other._iz[min(k, n_old)]]
        for k in range(n):
            w[self._idu[k]] = other._w[other._idu[k]] if k < n_old else 0.0
        self._w = w

    def prepare(self) -> None:
        """Preparation phase of the next sample's RTI (module docstring): for the predicted
        sample, everything that does not need its measurement. Idle-time work: the serve
        loop calls it after an answer went out; nothing else needs it (without it
        `make_step` is the full path)."""
        self._prep = None
        rti = self._rti
        if rti is None or not rti.splits or self._w is None or self._last_t is None:
            return
        t0, c0 = time.perf_counter(), time.thread_time()
        t_next = self._ref_rows.next_time(self._last_t)
        rows = self._ref_rows.rows(t_next)  # the numbers `_yref` would get at t_next
        col = rows[:, 2].copy()
        psi = float(self._w[self._iz[1][2]])  # the plan's heading at the next sample
        branch = TWO_PI * round((psi - rows[0, 2]) / TWO_PI)
        rows[:, 2] += branch
        yref = rows[1:]
        g = self._gmap @ yref.ravel()
        w_guess = self._warm.guess(self._w, self._w[self._z0_at], 1)  # z0 placed at arrival
        rti.prepare(w_guess)
        self._prep = Prepared(self._w, t_next, rows, col, branch, yref, g, w_guess)
        self.prepare_ms = 1e3 * (time.perf_counter() - t0)
        self.prepare_cpu_ms = 1e3 * (time.thread_time() - c0)

    def _initial_guess(self, z0: np.ndarray, shift: int = 1) -> np.ndarray:
        """Shift the previous solution ``shift`` intervals (more than one after an event
        that held the input for several samples); cold start = hold state and input
        (`warm_start.py`: the same numbers, without a per-stage numpy-to-casadi round trip)."""
        return self._warm.guess(self._w, z0, shift)

    def _yref(self, t: float, psi: float) -> np.ndarray:
        """Reference at t + h .. t + Np h, heading moved to the branch of the craft's psi."""
        rows = self._ref_rows.rows(t)  # reference.at(t + self._ref_offsets)
        shift = TWO_PI * round((psi - rows[0, 2]) / TWO_PI)
        rows[:, 2] += shift
        return rows[1:]

    def make_step(
        self, t: float, x: np.ndarray, u_prev: np.ndarray | None = None, shift: int = 1
    ) -> tuple[np.ndarray, dict]:
        """One controller sample: measured state x at time t -> (u, info).

        ``u_prev`` overrides the input the controller believes was applied last (e.g. the
        actuator's echo); by default it is this controller's previous output. ``shift`` is
        how many samples passed since the last solve (the warm start moves that far).
        """
        x = np.asarray(x, dtype=float).copy()
        if x.shape != (NX,):
            raise ValueError(f"state must have shape ({NX},), got {x.shape}")
        if self._psi_prev is not None:  # measured psi may come wrapped: keep it continuous
            x[2] = self._psi_prev + wrap_angle(x[2] - self._psi_prev)
        self._psi_prev = float(x[2])
        if u_prev is not None:
            self._u_prev = np.asarray(u_prev, dtype=float).copy()
        # the clips as Python floats: np.minimum(np.maximum(v, -m), m)'s numbers (`_clip`)
        # without a ufunc call per step on two numbers (NU = 2: unrolled)
        (ulo0, ulo1), (uhi0, uhi1) = self._limits[0]
        p0, p1 = self._u_prev.tolist()
        u_last = [min(max(p0, ulo0), uhi0), min(max(p1, ulo1), uhi1)]  # `_clip`, unrolled
        z0 = np.concatenate((x, u_last))
        prep, self._prep = self._prep, None
        self._last_t = t
        if prep is not None and prep.t == t:
            yref, g = prep.reference(float(x[2]), self._gmap)
        else:
            yref = self._yref(t, float(x[2]))
            g = None
        if prep is not None and prep.old is self._w and shift == 1 and u_prev is None:
            w0 = prep.w_guess
            self._warm.place(w0, z0)  # = self._initial_guess(z0, 1)
        else:
            w0 = self._initial_guess(z0, shift)
            prep = None
        if self.settings.terminal_eps is None:
            lbw, ubw = self._lbw_k, self._ubw_k
        else:
            lbw, ubw = self._lbw.copy(), self._ubw.copy()
        lbw[self._z0_at] = z0
        ubw[self._z0_at] = z0
        if self.settings.terminal_eps is not None:
            self._terminal_box(lbw, ubw, yref[-1])
        if g is None:
            g = self._gmap @ yref.ravel()

        t0, c0 = time.perf_counter(), time.thread_time()
        if prep is not None and self._rti is not None:  # the guess prepared: feedback only
            self._hp_steps += 1
            self.prepared_steps += 1
            w, status, iters = self._rti.feedback(self._z0_at, z0, g, lbw, ubw)
        elif self.settings.solver == "rti":
            w, status, iters = self._solve_rti(w0, g, lbw, ubw)
        else:
            w, status, iters = self._solve_ipopt(w0, yref, lbw, ubw)
        solve_ms = 1e3 * (time.perf_counter() - t0)
        solve_cpu_ms = 1e3 * (time.thread_time() - c0)  # the same, without preemption

        self._w = w
        (dlo0, dlo1), (dhi0, dhi1) = self._limits[1]
        d0, d1 = w[self._du0_at].tolist()
        u_new = [min(max(u_last[0] + min(max(d0, dlo0), dhi0), ulo0), uhi0),
                 min(max(u_last[1] + min(max(d1, dlo1), dhi1), ulo1), uhi1)]
        u = np.array(u_new)
        self._u_prev = np.array(u_new)
        # the cost is exactly 1/2 w'Hw + g'w + sum |y_ref|_W^2 (linear least squares): the
        # same dot products and sum as numpy's expression, into buffers of this object's,
        # the scalars added as Python floats (the same IEEE additions)
        ww, wyy = self._ww, self._wyy
        np.multiply(w, w, out=ww)
        np.multiply(self._wy, yref, out=wyy)
        np.multiply(wyy, yref, out=wyy)
        cost = (0.5 * float(np.dot(self._hdiag, ww)) + float(np.dot(g, w))
                + float(np.add.reduce(wyy, axis=None)))
        return u, {"solve_ms": solve_ms, "solve_cpu_ms": solve_cpu_ms, "status": status,
                   "iters": iters, "cost": cost}

    def _terminal_box(self, lbw: np.ndarray, ubw: np.ndarray, y_end: np.ndarray) -> None:
        """P_f = {||y_N - y_ref||_P <= eps} as the box inscribed in it, |e_i| <= eps /
        sqrt(NY P_i): a simple bound keeps the QP in the banded OCP form (sufficient for
        the ellipsoid; an axis with P_i = 0 is free)."""
        p = np.array(self.settings.P)
        half = np.where(p > 0.0, self.settings.terminal_eps / np.sqrt(NY * np.maximum(p, 1e-300)),
                        np.inf)
        rows = self._iz[self.settings.Np][:NY]
        lbw[rows] = y_end - half
        ubw[rows] = y_end + half

    @property
    def qp_steps(self) -> dict[str, int]:
        """How the RTI QPs were solved so far: {"kkt": n, "hpipm": m} (with ``kkt``, m counts
        the fallbacks; with another QP solver, its solves)."""
        if self._ocp is not None:
            return dict(self._ocp.steps)
        return {"kkt": 0, "hpipm": self._hp_steps}

    def wait_compiled(self, timeout: float | None = None) -> bool:
        """Block until the KKT step's generated C is built (a benchmark times the C); False
        without ``qp_solver="kkt"`` or without gcc."""
        return self._ocp is not None and self._ocp.wait_compiled(timeout)

    def _solve_rti(
        self, w: np.ndarray, g: np.ndarray, lbw: np.ndarray, ubw: np.ndarray
    ) -> tuple[np.ndarray, str, int]:
        status, iters = "", 0
        if self._ocp is not None:
            return self._solve_kkt(w, g, lbw, ubw)
        for _ in range(self.settings.rti_iters):
            self._hp_steps += 1
            if self._rti is not None:  # the same iteration without numpy <-> DM conversions
                w, status, n, step = self._rti.iterate(w, g, lbw, ubw)
            else:
                a_mat, b = self._full_lin()(w)
                w, status, n, step = qp_iteration(self._qp, w, h=self._H, g=g, a=a_mat,
                                                  lba=b, uba=b, lbx=lbw, ubx=ubw)
            iters += n
            if step < 1e-10:  # SQP converged: further iterations would change nothing
                break
        return w, status, iters

    def _solve_kkt(
        self, w: np.ndarray, g: np.ndarray, lbw: np.ndarray, ubw: np.ndarray
    ) -> tuple[np.ndarray, str, int]:
        """The same RTI by the shared KKT step; the warm start's bounds (the shifted plan
        sits on last sample's active ones) are where its active set starts."""
        assert self._ocp is not None
        status, iters = "", 0
        self._ocp.hold_bounds_at(w, lbw, ubw)
        if self.settings.rti_iters == 1:
            return self._ocp.rti(w, self._no_par, g, lbw, ubw)
        for _ in range(self.settings.rti_iters):
            w_new, status, n = self._ocp.rti(w, self._no_par, g, lbw, ubw)
            iters += n
            step = float(np.max(np.abs(w_new - w)))
            w = w_new
            if step < 1e-10:
                break
        return w, status, iters

    def _solve_ipopt(
        self, w: np.ndarray, yref: np.ndarray, lbw: np.ndarray, ubw: np.ndarray
    ) -> tuple[np.ndarray, str, int]:
        sol = self._nlp(x0=w, p=yref.ravel(), lbx=lbw, ubx=ubw, lbg=0.0, ubg=0.0)
        st = self._nlp.stats()
        return (
            np.asarray(sol["x"]).ravel(),
            str(st.get("return_status", "unknown")),
            int(st.get("iter_count", 0)),
        )
