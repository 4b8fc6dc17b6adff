"""One real-time iteration (linearise, then the conic QP) through casadi `FunctionBuffer`s.

Why its own object: called with numpy arrays, each casadi Function converts every input to
a DM and every output back (about 100 us a sample for the linearisation and the QP here). A
buffer evaluates the same Function on memory given once: the linearisation writes A's
nonzeros and b straight into the arrays the QP reads, and the QP writes its solution into
an array of ours. The same evaluation, so the iterates are bit for bit those of the
Function calls (`tests/controllers/test_rti_buffer.py` compares them).

Split (`prepare` / `feedback`, the real-time iteration's preparation and feedback phases):
given the linearisation as two Functions of the same expressions, the one of the stages
that do not touch node 0 (known from the shifted guess before the measurement) and the
first stage's, `prepare` evaluates the first before the sample arrives and gives the QP
its memory again; `feedback` writes node 0, evaluates the first stage and solves. Every
output nonzero is the same expression evaluated on the same numbers, so A, b and the
iterate are the full evaluation's bit for bit (`tests/controllers/test_rti_prepare.py`).
"""

from __future__ import annotations

import casadi as ca
import numpy as np


def bufferable(a: ca.Sparsity, b: ca.Sparsity, w: ca.Sparsity, qp: ca.Function) -> bool:
    """True when the buffers can stand in for the calls: the linearisation's A (sparsity
    `a`) has the QP's sparsity and its b and w are dense (each output nonzero is then the
    QP's input nonzero, in order)."""
    return a == qp.sparsity_in("a") and b.is_dense() and w.is_dense()


def split_lin(w: ca.SX, jac: ca.SX, rhs: ca.SX, first_cols: int, first_rows: int
              ) -> tuple[ca.Function, ca.Function, int] | None:
    """(first, rest, cut): A's nonzeros in the first `first_cols` columns (a prefix in
    column-major order) with b's first `first_rows` rows, and the remaining nonzeros and
    rows, as two Functions of w built from the same SX expressions as `lin`'s; `cut` is
    where A's nonzeros split. None when `rest` reads those first columns of w (then
    nothing of it can be evaluated before node 0 is measured): seen by evaluating it with
    them changed (the structural `ca.depends_on` costs 8 ms at start-up; the tests use it)."""
    cut = int(jac.sparsity().colind()[first_cols])
    a_nz = jac.nz[:]
    first = ca.Function("lin_first", [w], [a_nz[:cut], rhs[:first_rows]])
    rest = ca.Function("lin_rest", [w], [a_nz[cut:], rhs[first_rows:]])
    rng = np.random.default_rng(0)
    w_a = rng.normal(0.0, 1.0, w.numel())
    w_b = w_a.copy()
    w_b[:first_cols] = rng.normal(0.0, 1.0, first_cols)
    if any(np.any(np.asarray(x) != np.asarray(y)) for x, y in zip(rest(w_a), rest(w_b),
                                                                     strict=True)):
        return None
    return first, rest, cut


class BufferedRti:
    """`iterate(w, g, lbw, ubw)`: qp_iteration's (w_new, status, iters, step), buffered;
    with `split` (`split_lin`'s, b's row cut beside it) also `prepare` / `feedback`."""

    def __init__(self, lin: ca.Function | None, qp: ca.Function, h_nz: np.ndarray,
                 split: tuple[ca.Function, ca.Function, int, int] | None = None) -> None:
        """`lin` None: `split` given, its two halves are the whole linearisation."""
        parts = [lin] if lin is not None else list(split[:2]) if split is not None else []
        if not parts:
            raise ValueError("BufferedRti needs lin or split")
        nw = parts[0].nnz_in(0)
        self._w = np.zeros(nw)
        self._a = np.zeros(sum(f.nnz_out(0) for f in parts))
        self._b = np.zeros(sum(f.nnz_out(1) for f in parts))
        self._h = np.array(h_nz, dtype=float)  # constant: the Gauss-Newton Hessian
        self._g, self._lbx, self._ubx = np.zeros(nw), np.zeros(nw), np.zeros(nw)
        self._x = np.zeros(qp.nnz_out(0))
        if lin is not None:
            self._lin_buf, self._lin_eval = lin.buffer()
            self._lin_buf.set_arg(0, memoryview(self._w))
            self._lin_buf.set_res(0, memoryview(self._a))
            self._lin_buf.set_res(1, memoryview(self._b))
        self._qp_buf, self._qp_eval = qp.buffer()
        given = {"h": self._h, "g": self._g, "a": self._a, "lba": self._b, "uba": self._b,
                 "lbx": self._lbx, "ubx": self._ubx, "x0": self._w, "x": self._x}
        # every other input (lam_x0, lam_a0: zeros, as when left out of a call) and output
        # gets memory of its own: no pointer the solver may follow is left unset
        self._spare: list[np.ndarray] = []
        self._args = [memoryview(self._array(given, qp.name_in(i), qp.nnz_in(i)))
                      for i in range(qp.n_in())]
        self._res = [memoryview(self._array(given, qp.name_out(i), qp.nnz_out(i)))
                     for i in range(qp.n_out())]
        self._keep = (lin, qp, split)  # the buffers evaluate them: keep them alive
        self.splits = split is not None
        self._prepared = False
        if split is not None:
            first, rest, a_cut, b_cut = split
            self._first_buf, self._first_eval = self._bound(first, a_cut, b_cut, True)
            self._rest_buf, self._rest_eval = self._bound(rest, a_cut, b_cut, False)
            if lin is None:  # the two halves: every nonzero of A and b, each one's expression
                self._lin_eval = self._both

    def _both(self) -> None:
        self._rest_eval()
        self._first_eval()

    def _bound(self, fn: ca.Function, a_cut: int, b_cut: int, head: bool) -> tuple:
        """A buffer of `fn` reading w and writing its part of A's nonzeros and of b."""
        buf, ev = fn.buffer()
        buf.set_arg(0, memoryview(self._w))
        a, b = (self._a[:a_cut], self._b[:b_cut]) if head else (self._a[a_cut:],
                                                                 self._b[b_cut:])
        buf.set_res(0, memoryview(a))
        buf.set_res(1, memoryview(b))
        return buf, ev

    def _array(self, given: dict[str, np.ndarray], name: str, nnz: int) -> np.ndarray:
        arr = given.get(name)
        if arr is None:
            arr = np.zeros(max(nnz, 1))
            self._spare.append(arr)
        return arr

    def iterate(self, w: np.ndarray, g: np.ndarray, lbw: np.ndarray, ubw: np.ndarray
                ) -> tuple[np.ndarray, str, int, float]:
        self._prepared = False  # the buffers are overwritten: a preparation is spent
        self._w[:] = w
        self._g[:] = g
        self._lbx[:] = lbw
        self._ubx[:] = ubw
        self._lin_eval()
        self._give_qp()
        w_new, status, iters = self._solve()
        return w_new, status, iters, float(np.max(np.abs(w_new - w)))

    def prepare(self, w_guess: np.ndarray) -> None:
        """Preparation phase: the shifted guess (node 0 not yet known, its slots unread
        here) in, the stages after the first linearised, the QP's memory given."""
        assert self.splits
        self._w[:] = w_guess
        self._rest_eval()
        self._give_qp()
        self._prepared = True

    def feedback(self, z0_at: slice, z0: np.ndarray, g: np.ndarray, lbw: np.ndarray,
                 ubw: np.ndarray) -> tuple[np.ndarray, str, int]:
        """Feedback phase after `prepare`: node 0 written into the prepared guess, the first
        stage linearised, the QP solved; `iterate`'s (w_new, status, iters) for that w."""
        if not self._prepared:
            raise RuntimeError("feedback without a preparation")
        self._prepared = False
        self._w[z0_at] = z0
        self._g[:] = g
        self._lbx[:] = lbw
        self._ubx[:] = ubw
        self._first_eval()
        return self._solve()

    def _give_qp(self) -> None:
        # the conic solver's evaluation clears pointers of the buffer's (a second call
        # would write no solution): they are given again before each call
        buf = self._qp_buf
        for i, view in enumerate(self._args):
            buf.set_arg(i, view)
        for i, view in enumerate(self._res):
            buf.set_res(i, view)

    def _solve(self) -> tuple[np.ndarray, str, int]:
        self._qp_eval()
        st = self._qp_buf.stats()
        status = "success" if st.get("success") else str(st.get("return_status", "unknown"))
        return self._x.copy(), status, int(st.get("iter_count", 0) or 0)
