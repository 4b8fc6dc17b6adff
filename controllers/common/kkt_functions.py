"""The CasADi Functions the shooting OCP's KKT active-set step runs as generated C.

Why a module of their own: ``rti.py``'s ``ShootingOCP`` decides which bounds to hold; what is
built here is the arithmetic of one step (linearise, assemble, factorise, solve, and with
``checked`` the step's tolerance and sign checks), symbolic once per OCP and then compiled
(`compiled.LazyCompiled`). The Function names and graphs are the ones ``rti.py`` built when
they lived there, so the generated C, its cache key and every number are unchanged.
"""

from __future__ import annotations

import casadi as ca
import numpy as np


def kkt_function(lin: ca.Function, n: int, ns: int, nc: int, i_s: np.ndarray,
                 i_c: np.ndarray, checked: bool = False) -> ca.Function:
    """(w, par, h, g, held, target) -> [x; mu]: the QP step with the variables
    flagged in ``held`` (0/1) fixed at ``target``, and mu = h x + g + A' lambda (the
    multiplier a held bound needs). One sparsity for every active set: a held row reads
    x_i = target_i. Rows are ordered stage by stage so the QR stays banded. ``checked``
    (no bounds to keep independent): (w, par, h, g, lbw, ubw, held,
    target, side) -> [x; mu; next at_lo; next at_hi; settled], ``_kkt_step``'s checks
    and update in the C too (the same comparisons, so the same choices). ``lin``: (w, par)
    -> (A, b) of the linearised gaps A w = b."""
    nw = lin.size1_in(0)
    w = ca.MX.sym("w", nw)
    par = ca.MX.sym("par", lin.size1_in(1), lin.size2_in(1))
    h, g = ca.MX.sym("h", nw), ca.MX.sym("g", nw)
    held, target = ca.MX.sym("held", nw), ca.MX.sym("target", nw)
    a_mat, b = lin(w, par)
    ng = a_mat.size1()
    free = 1 - held
    kkt = ca.blockcat([[ca.diag(free * h + held), ca.mtimes(ca.diag(free), a_mat.T)],
                       [a_mat, ca.MX(ng, ng)]])
    rhs = ca.vertcat(held * target - free * g, b)
    stage = np.empty(nw, dtype=int)
    for k in range(n + 1):
        stage[i_s[k]] = k
    for k in range(n):
        stage[i_c[k]] = k
    keys = np.concatenate((2 * stage, 2 * np.repeat(np.arange(n), ns) + 1))
    perm = np.argsort(keys, kind="stable").tolist()
    sol_p = ca.solve(kkt[perm, perm], rhs[perm], "qr")
    inv = np.empty(len(perm), dtype=int)
    inv[perm] = np.arange(len(perm))
    sol = sol_p[inv.tolist()]
    x, lam = sol[:nw], sol[nw:]
    mu = h * x + g + ca.mtimes(a_mat.T, lam)
    name = f"rti_kkt_{ns}x{nc}_n{n}"
    if not checked:
        return ca.Function(name, [w, par, h, g, held, target], [ca.vertcat(x, mu)])
    lbw, ubw, side = ca.MX.sym("lbw", nw), ca.MX.sym("ubw", nw), ca.MX.sym("side", nw)
    tol = 1e-9 * (1 + ca.fabs(x))
    below, above = free * (x < lbw - tol), free * (x > ubw + tol)
    wrong_lo, wrong_hi = (side < 0) * (mu < -1e-9), (side > 0) * (mu > 1e-9)
    settled = ca.mmax(below + above + wrong_lo + wrong_hi) == 0
    at_lo = (side < 0) * (1 - wrong_lo) + below
    at_hi = (side > 0) * (1 - wrong_hi) + above
    return ca.Function(name, [w, par, h, g, lbw, ubw, held, target, side],
                       [ca.vertcat(x, mu, at_lo, at_hi, settled)])


def reduced_functions(lin: ca.Function, jac: ca.SX, n: int, ns: int, nc: int,
                      i_s_grid: np.ndarray, i_c_grid: np.ndarray
                      ) -> tuple[ca.Function, ca.Function]:
    """(w, par, h, g) -> q: Q's nonzeros and q, once a sample; (q, lbw, ubw, state) ->
    [next state; changed; doubt]: ``kkt_function``'s step on the states alone, from the
    held bounds in ``state`` (``active_set.reduced_state``), and the choices applied
    (``next_state``). Why: with G = f(s, par) + c the inputs follow
    from the states (c = b - A_s s), and the QP in s is a banded positive definite system
    a third the KKT's size, solved by LDL' (a held row reads s_i = target_i); mu = Q s + q
    is the held bound's multiplier, as the KKT step's is. Only its choices are used, and
    a step's output is the next one's input: no Python between steps but the call."""
    i_s, i_c = i_s_grid.ravel().tolist(), i_c_grid.ravel().tolist()
    a_c = jac[:, i_c]
    if ns != nc or not a_c.is_constant() or \
            not np.array_equal(np.asarray(ca.evalf(a_c)), np.eye(len(i_c))):
        raise ValueError("reduced needs G(s, c, par) = f(s, par) + c")
    nw, m = lin.size1_in(0), len(i_s)
    w, h, g = ca.SX.sym("w", nw), ca.SX.sym("h", nw), ca.SX.sym("g", nw)
    par = ca.SX.sym("par", lin.size1_in(1), lin.size2_in(1))
    a_mat, b = lin(w, par)
    a_s, h_c = a_mat[:, i_s], h[i_c]
    q_mat = ca.diag(h[i_s]) + ca.mtimes(ca.mtimes(a_s.T, ca.diag(h_c)), a_s)
    q_vec = g[i_s] - ca.mtimes(a_s.T, h_c * b + g[i_c])
    q_sp = q_mat.sparsity()
    # Q and q once a sample (they do not change between steps): [Q's nonzeros; q]
    setup = ca.Function(f"rti_reduced_q_{ns}x{nc}_n{n}", [w, par, h, g],
                        [ca.vertcat(*q_mat.nonzeros(), q_vec)])
    q_in, on, t_in = ca.SX.sym("q", q_sp.nnz() + m), ca.SX.sym("held", m), \
        ca.SX.sym("target", m)
    q_s, qv_s = ca.SX(q_sp, q_in[:q_sp.nnz()]), q_in[q_sp.nnz():]
    off = 1 - on
    t_s = on * t_in
    lhs = ca.mtimes(ca.mtimes(ca.diag(off), q_s), ca.diag(off)) + ca.diag(on)
    rhs = t_s - off * (qv_s + ca.mtimes(q_s, t_s))
    # the system built as SX (half the cost of building it in MX), the LDL' in MX
    system = ca.Function("system", [q_in, on, t_in], [lhs, rhs])
    q_m = ca.MX.sym("q", q_sp.nnz() + m)
    lbw, ubw, state = ca.MX.sym("lbw", nw), ca.MX.sym("ubw", nw), ca.MX.sym("state", 3 * m)
    held, side = state[:m], state[2 * m:]
    lhs_m, rhs_m = system(q_m, held, state[m:2 * m])
    x = ca.solve(lhs_m, rhs_m, "ldl")
    mu = ca.mtimes(ca.MX(q_sp, q_m[:q_sp.nnz()]), x) + q_m[q_sp.nnz():]
    lo, hi = lbw[i_s], ubw[i_s]
    below, above, wrong, doubt = ca.vertsplit(
        choices(x, mu, 1 - held, lo, hi, side), [0, m, 2 * m, 3 * m, 3 * m + 1])
    step = ca.Function(f"rti_reduced_{ns}x{nc}_n{n}", [q_m, lbw, ubw, state],
                       [next_state(below, above, wrong, doubt, side, lo, hi)])
    return setup, step


def next_state(below: ca.MX, above: ca.MX, wrong: ca.MX, doubt: ca.MX, side: ca.MX,
               lo: ca.MX, hi: ca.MX) -> ca.MX:
    """[held; target; side; changed; doubt] after a states-only step: ``_kkt_step``'s
    update (wrong-signed bounds released, broken ones added) on the states."""
    at_lo = (side < 0) * (1 - wrong) + below
    at_hi = (side > 0) * (1 - wrong) + above
    held = ((lo == hi) + at_lo + at_hi) > 0
    target = ca.if_else(at_hi, hi, ca.if_else(held, lo, 0.0))
    changed = ca.mmax(below + above + wrong) > 0
    return ca.vertcat(held, target, at_hi - at_lo, changed, doubt)


def choices(x: ca.MX, mu: ca.MX, free: ca.MX, lo: ca.MX, hi: ca.MX, side: ca.MX) -> ca.MX:
    """[below; above; wrong sign; doubt]: ``_kkt_step``'s choices on a states-only step
    (side: -1 held at the lower bound, 1 at the upper), and 1 in doubt when x is not
    finite or a choice lies within the step's error. Measured against the KKT step on
    the field robot's NMHE: up to 8e-6 on multipliers of up to 90 (Q x + q cancels,
    Q ~ 1e5), 7e-11 on x; the margins are 100 and 10 times that. A bound of zero
    multiplier (alpha at 1 while the robot grips) is decided by the KKT step's own
    rounding, which only it can repeat."""
    tol = 1e-9 * (1 + ca.fabs(x))
    below, above = free * (x < lo - tol), free * (x > hi + tol)
    wrong = (side < 0) * (mu < -1e-9) + (side > 0) * (mu > 1e-9)
    m = ca.fabs(mu)
    bound = side != 0
    small = ca.mmin(m + (1 - bound) * 1e300) < 1e-5 * (1 + ca.mmax(bound * m))
    near = free * ((ca.fabs(x - (lo - tol)) < tol) + (ca.fabs(x - (hi + tol)) < tol))
    bad = ca.mmin(ca.fabs(x) < 1e300) < 1
    return ca.vertcat(below, above, wrong, (small + ca.mmax(near) + bad) > 0)


def mapped_lin(G: ca.Function, n: int, n_par: int, i_s: np.ndarray, i_c: np.ndarray,
               a_sp: ca.Sparsity) -> ca.Function:
    """(w, par) -> (A, b) of A w = b from one stage's Jacobians mapped over the horizon;
    A gets the same sparsity as the unrolled Jacobian's (``a_sp``)."""
    ns, nc = G.size1_in(0), G.size1_in(1)
    nw = n * (ns + nc) + ns
    s, c, p = ca.SX.sym("s", ns), ca.SX.sym("c", nc), ca.SX.sym("p", n_par)
    gk = G(s, c) if G.n_in() == 2 else G(s, c, p)
    js, jc = ca.jacobian(gk, s), ca.jacobian(gk, c)
    stage = ca.Function("stage", [s, c, p], [js, jc, ca.mtimes(js, s) + ca.mtimes(jc, c)
                                             - gk]).map(n, "serial")
    w, par = ca.MX.sym("w", nw), ca.MX.sym("par", n_par, n)
    states = ca.reshape(w[i_s[:n].ravel().tolist()], ns, n)
    inputs = ca.reshape(w[i_c.ravel().tolist()], nc, n)
    j_s, j_c, b = stage(states, inputs, par)
    stride = ns + nc
    rows = [ca.horzcat(ca.MX(ns, k * stride), j_s[:, k * ns:(k + 1) * ns],
                       j_c[:, k * nc:(k + 1) * nc], -ca.MX.eye(ns),
                       ca.MX(ns, nw - (k + 1) * stride - ns)) for k in range(n)]
    a_mat = ca.vertcat(*rows)
    if a_mat.sparsity() != a_sp:
        raise ValueError("mapped linearisation: sparsity differs from the Jacobian's")
    return ca.Function("lin_mapped", [w, par], [a_mat, ca.vec(b)])
