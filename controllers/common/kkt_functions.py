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


def _riccati_stage(ns: int, nc: int) -> ca.Function:
    """One backward Riccati step with held inputs: (P, p, A, B, e, hs, gs, hc, gc, free, th)
    -> (P_k, p_k, K, k) for s_{k+1} = A s + B c + e, stage cost 1/2 s'diag(hs)s + gs's +
    1/2 c'diag(hc)c + gc'c, the inputs flagged 0 in ``free`` fixed at ``th`` (their B
    columns moved into e). P and p are V_{k+1}'s, flattened; held inputs get K and k rows
    of zeros, to the bit (their M rows are the identity's)."""
    p_mat, p_vec = ca.SX.sym("P", ns * ns), ca.SX.sym("p", ns)
    a, b, e = ca.SX.sym("A", ns, ns), ca.SX.sym("B", ns, nc), ca.SX.sym("e", ns)
    hs, gs, hc, gc = (ca.SX.sym(k, m) for k, m in (("hs", ns), ("gs", ns), ("hc", nc),
                                                    ("gc", nc)))
    free, th = ca.SX.sym("free", nc), ca.SX.sym("th", nc)
    pm = ca.reshape(p_mat, ns, ns)
    b_free = ca.mtimes(b, ca.diag(free))
    e_all = e + ca.mtimes(b, th)
    s_mat = ca.mtimes(b_free.T, pm)
    m_mat = ca.diag(free * hc + (1 - free)) + ca.mtimes(s_mat, b_free)
    gain = -ca.solve(m_mat, ca.horzcat(ca.mtimes(s_mat, a),
                                       ca.mtimes(s_mat, e_all) + ca.mtimes(b_free.T, p_vec)
                                       + free * gc))
    k_mat, k_vec = gain[:, :ns], gain[:, ns]
    closed = ca.mtimes(ca.mtimes(a.T, pm), a + ca.mtimes(b_free, k_mat))
    p_next = ca.diag(hs) + 0.5 * (closed + closed.T)
    p_vec_next = gs + ca.mtimes(a.T, p_vec + ca.mtimes(pm, ca.mtimes(b_free, k_vec) + e_all))
    return ca.Function("riccati_stage", [p_mat, p_vec, a, b, e, hs, gs, hc, gc, free, th],
                       [ca.vec(p_next), p_vec_next, ca.vec(k_mat), k_vec])


def _forward_stage(ns: int, nc: int) -> ca.Function:
    """(s, K, k, th, A, B, e) -> (s_{k+1}, c): the plan one stage on, c = K s + k + th."""
    s, k_mat, k_vec = ca.SX.sym("s", ns), ca.SX.sym("K", nc * ns), ca.SX.sym("k", nc)
    th, a, b, e = ca.SX.sym("th", nc), ca.SX.sym("A", ns, ns), ca.SX.sym("B", ns, nc), \
        ca.SX.sym("e", ns)
    c = ca.mtimes(ca.reshape(k_mat, nc, ns), s) + k_vec + th
    return ca.Function("forward_stage", [s, k_mat, k_vec, th, a, b, e],
                       [ca.mtimes(a, s) + ca.mtimes(b, c) + e, c])


def riccati_function(G: ca.Function, n: int, n_par: int, i_s: np.ndarray,
                     i_c: np.ndarray) -> ca.Function:
    """``kkt_function``'s step, (w, par, h, g, lbw, ubw, held, target, side) -> [x; mu;
    answer; settled], by a Riccati
    recursion over the stages instead of a sparse QR of the whole KKT matrix, for the
    active sets it covers: every state of stage 0 held, no later state held (inputs held
    or free). Why: the KKT matrix is block-banded; the QR of the hovercraft's at Np = 20
    (368 rows) is ~165 us of generated C, the recursion (one stage's dense 8 x 8 algebra
    looped, ``mapaccum``) a fraction of that. The same QP's answer in other rounding:
    x = [s_0, c_0, ..., s_N] from the forward pass, lambda_k = P_{k+1} s_{k+1} + p_{k+1}
    (the cost-to-go's gradient), mu = h x + g + A' lambda as the QR step's. ``settled``:
    the active-set step's optimality checks, the same comparisons as ``ShootingOCP``'s
    (side: -1 held at the lower bound, 1 at the upper, 0 free), and ``answer`` x with the
    held variables at their targets and clipped to the bounds, so a step that settles
    needs no Python but the call."""
    ns, nc = G.size1_in(0), G.size1_in(1)
    nw = n * (ns + nc) + ns
    s, c, p = ca.SX.sym("s", ns), ca.SX.sym("c", nc), ca.SX.sym("p", n_par)
    gk = G(s, c) if G.n_in() == 2 else G(s, c, p)
    js, jc = ca.jacobian(gk, s), ca.jacobian(gk, c)
    lin = ca.Function("stage_lin", [s, c, p], [js, jc, gk - ca.mtimes(js, s)
                                               - ca.mtimes(jc, c)]).map(n, "serial")
    w, par = ca.MX.sym("w", nw), ca.MX.sym("par", n_par, n)
    h, g = ca.MX.sym("h", nw), ca.MX.sym("g", nw)
    held, target = ca.MX.sym("held", nw), ca.MX.sym("target", nw)
    cols_s, cols_c = i_s.ravel().tolist(), i_c.ravel().tolist()  # stage by stage

    def grid(v: ca.MX, idx: list[int], rows: int) -> ca.MX:
        return ca.reshape(v[idx], rows, len(idx) // rows)

    states, inputs = grid(w, cols_s[:n * ns], ns), grid(w, cols_c, nc)
    j_s, j_c, e = lin(states, inputs, par)  # s_{k+1} = A_k s_k + B_k c_k + e_k
    h_s, g_s = grid(h, cols_s, ns), grid(g, cols_s, ns)
    h_c, g_c = grid(h, cols_c, nc), grid(g, cols_c, nc)
    free_c = 1 - grid(held, cols_c, nc)
    th = grid(target, cols_c, nc) * (1 - free_c)
    rev = list(range(n - 1, -1, -1))

    def blocks(m: ca.MX, width: int, order: list[int]) -> ca.MX:
        return ca.horzcat(*[m[:, k * width:(k + 1) * width] for k in order])

    back = _riccati_stage(ns, nc).mapaccum("riccati", n, 2)
    p_n = ca.vec(ca.diag(h_s[:, n]))
    ps, pv, ks, kv = back(p_n, g_s[:, n], blocks(j_s, ns, rev), blocks(j_c, nc, rev),
                          e[:, rev], h_s[:, rev], g_s[:, rev], h_c[:, rev], g_c[:, rev],
                          free_c[:, rev], th[:, rev])
    # ps[:, j] is P_{n-1-j}: P_1..P_n in stage order is ps[:, n-2..0] then P_n
    later = list(range(n - 2, -1, -1))
    p_later, pv_later = ca.horzcat(ps[:, later], p_n), ca.horzcat(pv[:, later], g_s[:, n])
    fwd = _forward_stage(ns, nc).mapaccum("forward", n, 1)
    s0 = target[cols_s[:ns]]
    s_next, cs = fwd(s0, ks[:, rev], kv[:, rev], th, j_s, j_c, e)
    s_all = ca.horzcat(s0, s_next)
    lam = _costate(ns).map(n, "serial")(p_later, pv_later, s_next)
    x = ca.vertcat(ca.vec(ca.vertcat(s_all[:, :n], cs)), s_all[:, n])
    adj = _adjoint_stage(ns, nc).map(n, "serial")
    at_s, at_c = adj(j_s, j_c, lam)  # J_s' lambda_k, J_c' lambda_k
    prev = ca.horzcat(ca.MX(ns, 1), lam)  # lambda_{k-1}, none before stage 0
    a_lam = ca.vertcat(ca.vec(ca.vertcat(at_s - prev[:, :n], at_c)), -prev[:, n])
    mu = h * x + g + a_lam
    lbw, ubw, side = ca.MX.sym("lbw", nw), ca.MX.sym("ubw", nw), ca.MX.sym("side", nw)
    tol = 1e-9 * (1 + ca.fabs(x))
    free = 1 - held
    below, above = free * (x < lbw - tol), free * (x > ubw + tol)
    wrong = (side < 0) * (mu < -1e-9) + (side > 0) * (mu > 1e-9)
    settled = ca.mmax(below + above + wrong) == 0
    answer = ca.fmin(ca.fmax(ca.if_else(held, target, x), lbw), ubw)
    return ca.Function(f"rti_riccati_{ns}x{nc}_n{n}",
                       [w, par, h, g, lbw, ubw, held, target, side],
                       [ca.vertcat(x, mu, answer, settled)])


def _adjoint_stage(ns: int, nc: int) -> ca.Function:
    """(A, B, lambda) -> (A' lambda, B' lambda): one stage's share of A_mat' lambda."""
    a, b, lam = ca.SX.sym("A", ns, ns), ca.SX.sym("B", ns, nc), ca.SX.sym("lam", ns)
    return ca.Function("adjoint_stage", [a, b, lam], [ca.mtimes(a.T, lam), ca.mtimes(b.T, lam)])


def _costate(ns: int) -> ca.Function:
    """(P, p, s) -> P s + p: the gap's multiplier, V_{k+1}'s gradient at s_{k+1}."""
    p_mat, p_vec, s = ca.SX.sym("P", ns * ns), ca.SX.sym("p", ns), ca.SX.sym("s", ns)
    return ca.Function("costate", [p_mat, p_vec, s],
                       [ca.mtimes(ca.reshape(p_mat, ns, ns), s) + p_vec])
