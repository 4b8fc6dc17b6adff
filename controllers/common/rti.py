"""A least-squares OCP on a multiple-shooting grid, solved by real-time iterations.

Both the tricopter NMPC and its NMHE are this problem: stage variables s_k (the shooting
states) and c_k (inputs for the NMPC, process noise for the NMHE), dynamics s_{k+1} = G(s_k,
c_k, par_k), simple bounds, and a cost that is linear least squares in the decision vector w
= [s_0, c_0, ..., s_N], so the Gauss-Newton Hessian is a constant diagonal and only the
dynamics are linearised each sample. One RTI is one QP. Its bounds (tilt, thrust, yaw rate,
parameter limits) are mostly inactive, so the default step (``qp="kkt"``) solves the QP as a
linear system: the KKT matrix of the equality constraints plus the bounds held active (those
of the previous sample first), one sparse QR compiled together with the linearisation into
one CasADi call. A few active-set steps add the bounds the point breaks and release those
whose multipliers have the wrong sign; when they settle the point meets the QP's optimality
conditions exactly, and when ten do not (or the factorisation fails) the same QP goes to
HPIPM (the Riccati interior-point solver for this block-banded structure), which
``qp="hpipm"`` uses every time. ``solve_ipopt`` solves the same NLP to convergence, for the
benchmark's comparison. The hovercraft NMPC's ``qp_solver="kkt"`` is this OCP too (its
augmented state [x; u_prev] and move du as s_k and c_k, no parameters: ``G(s, c)``); it
builds its own warm start, so it names the bounds to hold with ``hold_bounds_at`` instead of
``shift``; its active sets that hold stage 0's states and no later state are solved by a
Riccati recursion over the stages instead of the QR (``riccati``, on with ``compact``:
``kkt_functions.riccati_function``, a fifth of the QR step's C), the same answer in other
rounding, its checks and clipped answer in its C; while its C is not built and the QR's is,
those sets go to the QR's C. ``reduced=True`` (the field robot's NMHE,
whose inputs are additive process noise) takes the active-set steps after the first on the
states-only system, a fifth of the KKT step's cost, and solves the active set they settle on
once on the KKT system: the same answer to the bit, since the answer is that solve and the
steps make the same choices (a choice within the states-only step's error is left to a KKT
step). Its steps apply their choices in their generated C (the held set in, the next one
out), from the states-only Q and q built once a sample, so no Python runs between them but
the call; ``checked`` (implied by ``reduced``, used by the field robot's NMPC) makes the KKT
step's tolerance and sign checks in its C too, the same comparisons.
"""

from __future__ import annotations

import time

import casadi as ca
import numpy as np

from controllers.common.active_set import independent, reduced_sides, reduced_state
from controllers.common.compiled import LazyCompiled
from controllers.common.kkt_functions import (
    kkt_function,
    mapped_lin,
    reduced_functions,
    riccati_function,
)
from controllers.common.shooting import qp_iteration, split, stage_indices


class ShootingOCP:
    """min 1/2 w'Hw + g'w  s.t. s_{k+1} = G(s_k, c_k, par_k), lbw <= w <= ubw; a G of two
    inputs, G(s_k, c_k), when n_par is 0."""

    ACTIVE_SET_STEPS = 10  # KKT solves per RTI before the QP goes to HPIPM
    HOLD_TOL = 1e-7  # hold_bounds_at: a plan this near a bound (HPIPM's answer) sits on it

    def __init__(self, G: ca.Function, n: int, n_par: int, hdiag: np.ndarray,
                 ipopt: bool = False, qp: str = "kkt", chained_bounds: bool = False,
                 compact: bool = False, reduced: bool = False, checked: bool = False,
                 riccati: bool | None = None) -> None:
        if qp not in ("kkt", "hpipm"):
            raise ValueError(f"qp must be kkt or hpipm, got {qp!r}")
        self.qp_mode = qp
        self.steps = {"kkt": 0, "hpipm": 0}  # how each RTI's QP was solved
        self.kkt_solves = 0  # KKT systems solved, one per active-set step (a sample's cost)
        ns, nc = G.size1_in(0), G.size1_in(1)
        self.n, self.ns, self.nc = n, ns, nc
        self.nw, self.i_s, self.i_c = stage_indices(n, ns, nc)
        w = ca.SX.sym("w", self.nw)
        par = ca.SX.sym("par", n_par, n)
        ss, cs = split(w, self.i_s, self.i_c)
        if G.n_in() == 2 and n_par != 0:
            raise ValueError(f"G(s, c) takes no parameters, got n_par = {n_par}")
        args = [(ss[k], cs[k]) if G.n_in() == 2 else (ss[k], cs[k], par[:, k]) for k in range(n)]
        gaps = ca.vertcat(*[G(*a) - ss[k + 1] for k, a in enumerate(args)])
        jac = ca.jacobian(gaps, w)
        self._lin = ca.Function("lin", [w, par], [jac, ca.mtimes(jac, w) - gaps])
        self._active_lo = self._active_hi = np.zeros(self.nw, dtype=bool)
        self._kkt_fun: LazyCompiled | None = None
        self.hdiag = np.asarray(hdiag, dtype=float)
        self._H = ca.DM(ca.Sparsity.diag(self.nw), self.hdiag)
        # chained_bounds: bounded states that integrate bounded inputs (the hovercraft's u);
        # the KKT step then holds no set of bounds the dynamics make dependent
        # (active_set.independent)
        self._rows: np.ndarray | None = None  # gap rows x w, 1 where a gap depends on w_i
        # compact: the KKT step's C linearises one stage in a loop over the horizon instead
        # of the whole horizon unrolled (the hovercraft's Np = 20: 0.75 MB of code, which a
        # controller sharing its caches with a plant runs from memory every sample)
        self._lin_kkt = mapped_lin(G, n, n_par, self.i_s, self.i_c, jac.sparsity()) \
            if compact else self._lin
        # reduced: the active-set steps after the first find their way on the states-only
        # system (G = f(s, par) + c: the NMHE's process noise), the answer is still the KKT
        # solve of the final active set (_kkt_step)
        self._red_fun: LazyCompiled | None = None
        self._red_q: LazyCompiled | None = None  # its Q and q, once a sample
        # checked (implied by reduced): the KKT step's tolerance and sign checks and its
        # update of the active set in its C too (``kkt_functions.kkt_function``); not with
        # chained_bounds
        self._checked = False
        # riccati (default: compact, the hovercraft): active sets that hold stage 0's states
        # and no later one are solved by the stage recursion (kkt_functions.riccati_function)
        self._ric_fun: LazyCompiled | None = None
        self._s0, self._s_later = self.i_s[0], self.i_s[1:].ravel()
        self.riccati_solves = 0  # KKT steps taken by the recursion
        self._warm_steps: set[LazyCompiled] = set()
        self._none = np.zeros(self.nw, dtype=bool)  # no bound held (read only)
        self._none.flags.writeable = False
        self._side0 = np.zeros(self.nw)  # its sides, -1 lower, 1 upper (read only)
        self._side0.flags.writeable = False
        self.reduced_solves = 0  # reduced: steps taken on the states-only system
        if qp == "kkt":
            self._checked = (checked or reduced) and not chained_bounds
            self._kkt_fun = LazyCompiled(kkt_function(self._lin_kkt, n, ns, nc, self.i_s,
                                                      self.i_c, checked=self._checked))
            if reduced:
                setup, step = reduced_functions(self._lin, jac, n, ns, nc, self.i_s, self.i_c)
                self._red_q, self._red_fun = LazyCompiled(setup), LazyCompiled(step)
            if (compact if riccati is None else riccati) and not self._checked:
                self._ric_fun = LazyCompiled(riccati_function(G, n, n_par, self.i_s, self.i_c))
            if chained_bounds:
                self._rows = np.asarray(ca.DM(jac.sparsity(), 1.0), dtype=float)
        opts: dict = {"error_on_fail": False, "N": n, "nx": [ns] * (n + 1), "nu": [nc] * n + [0],
                "ng": [0] * (n + 1),
                "hpipm": {"iter_max": 50, "mode": "speed_abs", "warm_start": 0}}
        self._qp = ca.conic("qp", "hpipm", {"h": ca.Sparsity.diag(self.nw),
                                             "a": jac.sparsity()}, opts)
        self._nlp = None
        if ipopt:
            gv, hv = ca.SX.sym("g", self.nw), ca.SX.sym("h", self.nw)
            cost = 0.5 * ca.dot(w, hv * w) + ca.dot(gv, w)
            nlp = {"x": w, "p": ca.vertcat(ca.vec(par), gv, hv), "f": cost, "g": gaps}
            self._nlp = ca.nlpsol("nlp", "ipopt", nlp, {
                "ipopt": {"print_level": 0, "max_iter": 200, "tol": 1e-8, "sb": "yes"},
                "print_time": False, "error_on_fail": False})

    def rti(self, w: np.ndarray, par: np.ndarray, g: np.ndarray, lbw: np.ndarray,
            ubw: np.ndarray, hdiag: np.ndarray | None = None) -> tuple[np.ndarray, str, int]:
        """One Gauss-Newton SQP step from w: (new w, QP status, QP iterations); ``hdiag``
        replaces the constant Hessian diagonal for this step (a weight that moves)."""
        if self.qp_mode == "kkt":
            w_new = self._kkt_step(w, par, g, lbw, ubw, hdiag)
            if w_new is not None:
                self.steps["kkt"] += 1
                return w_new, "success", 1
        a_mat, b = self._lin(w, par)
        self.steps["hpipm"] += 1
        h = self._H if hdiag is None else ca.DM(ca.Sparsity.diag(self.nw), hdiag)
        w_new, status, iters, _ = qp_iteration(self._qp, w, h=h, g=g, a=a_mat, lba=b,
                                               uba=b, lbx=lbw, ubx=ubw)
        return w_new, status, iters

    def wait_compiled(self, timeout: float | None = None) -> bool:
        """Block until the KKT step's generated C is built, and the states-only step's and
        the Riccati step's (benchmarks measure the C), ``timeout`` for all of them together.
        True if the KKT step runs as C: the Riccati step's C is not needed for that (the QR's
        covers its sets; ``riccati_compiled``)."""
        if self._kkt_fun is None:
            return False
        end = None if timeout is None else time.monotonic() + timeout

        def left() -> float | None:
            return None if end is None else max(0.0, end - time.monotonic())

        ok = self._kkt_fun.wait(left())
        for f in (self._red_q, self._red_fun):
            if f is not None:
                ok = f.wait(left()) and ok
        if self._ric_fun is not None:
            self._ric_fun.wait(left())
        return ok

    @property
    def riccati_compiled(self) -> bool:
        """The Riccati step runs as C (False without it)."""
        return self._ric_fun is not None and self._ric_fun.compiled

    def _kkt_step(self, w: np.ndarray, par: np.ndarray, g: np.ndarray, lbw: np.ndarray,
                  ubw: np.ndarray, hdiag: np.ndarray | None) -> np.ndarray | None:
        """The QP's solution by a few active-set steps on the KKT system (None if they do not
        settle, or the factorisation fails). A step holds
        the active bounds as equalities; the result is optimal when no free variable breaks
        a bound and every held bound's multiplier has the right sign. With ``reduced`` the
        steps after the first are taken on the states-only system (a fraction of the cost)
        and the active set they settle on is solved once more on the KKT system: the answer
        is that solve, the same as without, since the steps make the same choices (the two
        systems differ in rounding only); a failure or a disagreement goes on by KKT steps."""
        assert self._kkt_fun is not None
        lbw, ubw = np.asarray(lbw, dtype=float), np.asarray(ubw, dtype=float)
        h = self.hdiag if hdiag is None else hdiag
        equal = lbw == ubw
        if self._active_lo.any() or self._active_hi.any():
            at_lo = self._active_lo & ~equal & np.isfinite(lbw)
            at_hi = self._active_hi & ~equal & np.isfinite(ubw) & ~at_lo
            if self._rows is not None and (at_lo.any() or at_hi.any()):  # the warm start's
                at_lo, at_hi = independent(self._rows, equal, at_lo, at_hi, np.zeros(self.nw))
        else:  # no bound held from the warm start (most samples): the same, in fewer calls
            at_lo = at_hi = self._none
        reduced, exact, step = self._red_fun is not None and self._rows is None, True, 0
        same_red = 0  # leading inputs unchanged since this sample's last call
        self._warm_steps = set()  # the KKT step Functions called this sample (_kkt_once)
        state: np.ndarray | None = None  # the states-only steps' held, target and side
        q: np.ndarray | None = None  # their Q and q (``kkt_functions.reduced_functions``)
        while step < self.ACTIVE_SET_STEPS:
            if not exact:  # a states-only step: its choices applied in its C (next_state)
                if state is None:
                    state = reduced_state(self.i_s, equal, at_lo, at_hi, lbw, ubw)
                if q is None:
                    q = self._reduced_q(w, par, h, g)
                out = self._reduced_step(q, lbw, ubw, state, same_red)
                same_red = 3
                doubt = out is None or out[-1] != 0.0
                if doubt or out[-2] == 0.0:  # (a choice within its error, or singular: the
                    # KKT's own); no change: the KKT solve of this set is the answer
                    exact, reduced = True, reduced and doubt
                    at_lo, at_hi = reduced_sides(self.i_s, self.nw, state)
                    state = None
                    continue
                state = out[:-2].copy()
                step += 1
                continue
            if at_lo is self._none and at_hi is self._none:  # the same arrays, fewer calls
                held, target = equal, np.where(equal, lbw, 0.0)
            else:
                held = equal | at_lo | at_hi
                target = np.where(at_hi, ubw, np.where(held, lbw, 0.0))
            x, settled, lo, hi = self._kkt_once(w, par, h, g, lbw, ubw, equal, at_lo, at_hi,
                                                held, target)
            if x is None:  # singular: the next sample starts afresh
                self._active_lo = self._active_hi = np.zeros(self.nw, dtype=bool)
                return None
            if settled:  # x: the answer, held variables at their bounds
                self._active_lo, self._active_hi = at_lo, at_hi
                return x
            at_lo, at_hi = lo, hi
            step += 1
            if step == 1 and reduced:  # bounds on the inputs: not the states-only system's
                reduced = bool(np.isinf(lbw[self.i_c]).all() and np.isinf(ubw[self.i_c]).all())
            exact = not reduced
        self._active_lo = self._active_hi = np.zeros(self.nw, dtype=bool)
        return None

    def _kkt_once(self, w: np.ndarray, par: np.ndarray, h: np.ndarray, g: np.ndarray,
                  lbw: np.ndarray, ubw: np.ndarray, equal: np.ndarray, at_lo: np.ndarray,
                  at_hi: np.ndarray, held: np.ndarray, target: np.ndarray
                  ) -> tuple[np.ndarray | None, bool, np.ndarray, np.ndarray]:
        """One KKT step: (x, None if singular; settled; the next step's at_lo, at_hi), the
        checks made in its C when ``_checked``; by the Riccati recursion when it covers the
        held set (``riccati``: stage 0's states held, no later state), else by the QR."""
        assert self._kkt_fun is not None
        self.kkt_solves += 1
        fun = self._kkt_fun
        ric = self._ric_fun
        # the recursion when it covers the held set and runs as C, or the QR does not either
        # (through CasADi the recursion costs more than the QR's C: a fresh build's first
        # runs); the same answer either way to rounding (~1e-12)
        if ric is not None and held[self._s0].all() and not held[self._s_later].any() and \
                (ric.poll() or not fun.poll()):
            fun = ric
            self.riccati_solves += 1
        # w, par, h, g are this sample's: after a first call they stay in the C's buffers
        # (and lbw, ubw: the checked steps' and the recursion's fifth and sixth inputs)
        checked = self._checked or fun is self._ric_fun
        first = (6 if checked else 4) if fun in self._warm_steps else 0
        self._warm_steps.add(fun)
        try:
            if checked:
                side = self._side0 if at_lo is self._none and at_hi is self._none else \
                    at_hi.astype(float) - at_lo
                out = fun(w, par, h, g, lbw, ubw, held.astype(float), target, side,
                          first=first)
            else:
                out = fun(w, par, h, g, held.astype(float), target, first=first)
        except RuntimeError:  # CasADi's own evaluation of a singular system
            out = np.full(3 * self.nw + 1, np.nan)
        nw = self.nw
        x, mu = out[:nw], out[nw:2 * nw]
        if not np.all(np.isfinite(x)):
            return None, False, at_lo, at_hi
        if fun is self._ric_fun and out[-1] != 0.0:  # its C checked and clipped it
            return out[2 * nw:3 * nw].copy(), True, at_lo, at_hi
        if self._checked:
            if out[-1] != 0.0:
                return self._final(x, held, target, lbw, ubw), True, at_lo, at_hi
            return x, False, out[2 * nw:3 * nw] != 0.0, out[3 * nw:-1] != 0.0
        tol = 1e-9 * (1.0 + np.abs(x))
        below, above = ~held & (x < lbw - tol), ~held & (x > ubw + tol)
        wrong_lo, wrong_hi = at_lo & (mu < -1e-9), at_hi & (mu > 1e-9)
        if not (below.any() or above.any() or wrong_lo.any() or wrong_hi.any()):
            return self._final(x, held, target, lbw, ubw), True, at_lo, at_hi
        lo, hi = self._update(x, lbw, ubw, equal, at_lo & ~wrong_lo, at_hi & ~wrong_hi,
                              below, above)
        return x, False, lo, hi

    @staticmethod
    def _final(x: np.ndarray, held: np.ndarray, target: np.ndarray, lbw: np.ndarray,
               ubw: np.ndarray) -> np.ndarray:
        """A settled step's answer: the held variables at their bounds to the bit, the rest
        clipped to theirs (a new array: x is the C's output buffer)."""
        x[held] = target[held]
        return np.clip(x, lbw, ubw)

    def _update(self, x: np.ndarray, lbw: np.ndarray, ubw: np.ndarray, equal: np.ndarray,
                at_lo: np.ndarray, at_hi: np.ndarray, below: np.ndarray, above: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray]:
        """The next KKT step's bounds: the held ones kept (those of the wrong sign already
        released) and the broken ones added, those kept independent (``active_set.independent``)."""
        if self._rows is not None:
            below, above = independent(self._rows, equal | at_lo | at_hi, below, above,
                                       np.where(below, lbw - x, x - ubw))
        return at_lo | below, at_hi | above

    def _reduced_q(self, w: np.ndarray, par: np.ndarray, h: np.ndarray, g: np.ndarray
                   ) -> np.ndarray | None:
        """The states-only system's Q (nonzeros) and q for this sample, None if CasADi's
        evaluation fails."""
        assert self._red_q is not None
        try:
            return self._red_q(w, par, h, g).copy()
        except RuntimeError:
            return None

    def _reduced_step(self, q: np.ndarray | None, lbw: np.ndarray, ubw: np.ndarray,
                      state: np.ndarray, first: int) -> np.ndarray | None:
        """A states-only step from ``state``: [next state; changed; doubt] from its generated
        C (``kkt_functions.reduced_functions``), None if CasADi's evaluation finds it singular."""
        assert self._red_fun is not None
        self.reduced_solves += 1
        if q is None:
            return None
        try:
            return self._red_fun(q, lbw, ubw, state, first=first)
        except RuntimeError:
            return None

    def solve_ipopt(self, w: np.ndarray, par: np.ndarray, g: np.ndarray, lbw: np.ndarray,
                    ubw: np.ndarray, hdiag: np.ndarray | None = None
                    ) -> tuple[np.ndarray, str, int]:
        """The same NLP to convergence (IPOPT), from w; ``hdiag`` as in ``rti``."""
        if self._nlp is None:
            raise ValueError("built without ipopt=True")
        h = self.hdiag if hdiag is None else hdiag
        p = np.concatenate((np.asarray(par, float).ravel(order="F"), g, h))
        sol = self._nlp(x0=w, p=p, lbx=lbw, ubx=ubw, lbg=0.0, ubg=0.0)
        st = self._nlp.stats()
        return (np.asarray(sol["x"]).ravel(), str(st.get("return_status", "unknown")),
                int(st.get("iter_count", 0)))

    def shift(self, w: np.ndarray) -> np.ndarray:
        """The warm start one interval on: drop stage 0, repeat the last stage (the active
        bounds the KKT step starts from move with it)."""
        self._active_lo = self._shifted(self._active_lo)
        self._active_hi = self._shifted(self._active_hi)
        return self._shifted(w)

    def hold_bounds_at(self, w: np.ndarray, lbw: np.ndarray, ubw: np.ndarray) -> None:
        """Start the next KKT step holding the bounds ``w`` sits on exactly: a caller that
        shifts its own warm start (any number of intervals, another horizon's plan) names
        the active set by it. A KKT step leaves its held variables at their bounds to the
        bit, so the shifted plan carries last sample's active set. Fixed variables (lbw =
        ubw: the measured z0) are held by every step anyway and are left out, so a plan on
        no other bound starts the step with nothing held (its short way, ``_kkt_step``)."""
        tol = self.HOLD_TOL * (1.0 + np.abs(w))
        movable = lbw != ubw
        with np.errstate(invalid="ignore"):  # inf - inf: no bound on that side
            self._active_lo = (np.abs(w - lbw) <= tol) & movable
            self._active_hi = (np.abs(w - ubw) <= tol) & movable & ~self._active_lo

    def _shifted(self, w: np.ndarray) -> np.ndarray:
        out = w.copy()
        out[self.i_s[:-1]] = w[self.i_s[1:]]
        out[self.i_c[:-1]] = w[self.i_c[1:]]
        return out
