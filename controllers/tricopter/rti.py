"""A least-squares OCP on a multiple-shooting grid, solved by real-time iterations.

Both the tricopter NMPC and its NMHE are this problem: stage variables s_k (the shooting
states) and c_k (inputs for the NMPC, process noise for the NMHE), dynamics
s_{k+1} = G(s_k, c_k, par_k), simple bounds, and a cost that is linear least squares in
the decision vector w = [s_0, c_0, ..., s_N], so the Gauss-Newton Hessian is a constant
diagonal and only the dynamics are linearised each sample. One RTI is one QP (HPIPM, the
Riccati interior-point solver for this block-banded structure); ``solve_ipopt`` solves the
same NLP to convergence, for the benchmark's comparison.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from controllers.common.shooting import qp_iteration, split, stage_indices


class ShootingOCP:
    """min 1/2 w'Hw + g'w  s.t. s_{k+1} = G(s_k, c_k, par_k), lbw <= w <= ubw."""

    def __init__(self, G: ca.Function, n: int, n_par: int, hdiag: np.ndarray,
                 ipopt: bool = False) -> None:
        ns, nc = G.size1_in(0), G.size1_in(1)
        self.n, self.ns, self.nc = n, ns, nc
        self.nw, self.i_s, self.i_c = stage_indices(n, ns, nc)
        w = ca.SX.sym("w", self.nw)
        par = ca.SX.sym("par", n_par, n)
        ss, cs = split(w, self.i_s, self.i_c)
        gaps = ca.vertcat(*[G(ss[k], cs[k], par[:, k]) - ss[k + 1] for k in range(n)])
        jac = ca.jacobian(gaps, w)
        self._lin = ca.Function("lin", [w, par], [jac, ca.mtimes(jac, w) - gaps])
        self.hdiag = np.asarray(hdiag, dtype=float)
        self._H = ca.DM(ca.Sparsity.diag(self.nw), self.hdiag)
        opts: dict = {"error_on_fail": False, "N": n, "nx": [ns] * (n + 1), "nu": [nc] * n + [0],
                "ng": [0] * (n + 1),
                "hpipm": {"iter_max": 50, "mode": "speed_abs", "warm_start": 0}}
        self._qp = ca.conic("qp", "hpipm", {"h": ca.Sparsity.diag(self.nw),
                                             "a": jac.sparsity()}, opts)
        self._nlp = None
        if ipopt:
            gv = ca.SX.sym("g", self.nw)
            cost = 0.5 * ca.dot(w, ca.DM(self.hdiag) * w) + ca.dot(gv, w)
            nlp = {"x": w, "p": ca.vertcat(ca.vec(par), gv), "f": cost, "g": gaps}
            self._nlp = ca.nlpsol("nlp", "ipopt", nlp, {
                "ipopt": {"print_level": 0, "max_iter": 200, "tol": 1e-8, "sb": "yes"},
                "print_time": False, "error_on_fail": False})

    def rti(self, w: np.ndarray, par: np.ndarray, g: np.ndarray, lbw: np.ndarray,
            ubw: np.ndarray, hdiag: np.ndarray | None = None) -> tuple[np.ndarray, str, int]:
        """One Gauss-Newton SQP step from w: (new w, QP status, QP iterations); ``hdiag``
        replaces the constant Hessian diagonal for this step (a weight that moves)."""
        a_mat, b = self._lin(w, par)
        h = self._H if hdiag is None else ca.DM(ca.Sparsity.diag(self.nw), hdiag)
        w_new, status, iters, _ = qp_iteration(self._qp, w, h=h, g=g, a=a_mat, lba=b,
                                               uba=b, lbx=lbw, ubx=ubw)
        return w_new, status, iters

    def solve_ipopt(self, w: np.ndarray, par: np.ndarray, g: np.ndarray, lbw: np.ndarray,
                    ubw: np.ndarray) -> tuple[np.ndarray, str, int]:
        """The same NLP to convergence (IPOPT), from w."""
        if self._nlp is None:
            raise ValueError("built without ipopt=True")
        p = np.concatenate((np.asarray(par, float).ravel(order="F"), g))
        sol = self._nlp(x0=w, p=p, lbx=lbw, ubx=ubw, lbg=0.0, ubg=0.0)
        st = self._nlp.stats()
        return (np.asarray(sol["x"]).ravel(), str(st.get("return_status", "unknown")),
                int(st.get("iter_count", 0)))

    def shift(self, w: np.ndarray) -> np.ndarray:
        """The warm start one interval on: drop stage 0, repeat the last stage."""
        out = w.copy()
        out[self.i_s[:-1]] = w[self.i_s[1:]]
        out[self.i_c[:-1]] = w[self.i_c[1:]]
        return out
