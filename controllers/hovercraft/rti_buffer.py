"""One real-time iteration (linearise, then the conic QP) through casadi `FunctionBuffer`s.

Why its own object: called with numpy arrays, each casadi Function converts every input to
a DM and every output back (about 100 us a sample for the linearisation and the QP here). A
buffer evaluates the same Function on memory given once: the linearisation writes A's
nonzeros and b straight into the arrays the QP reads, and the QP writes its solution into
an array of ours. The same evaluation, so the iterates are bit for bit those of the
Function calls (`tests/controllers/test_rti_buffer.py` compares them).
"""

from __future__ import annotations

import casadi as ca
import numpy as np


def bufferable(lin: ca.Function, qp: ca.Function) -> bool:
    """True when the buffers can stand in for the calls: A's sparsity is the QP's and b
    is dense (each output nonzero is then the QP's input nonzero, in order)."""
    return (lin.sparsity_out(0) == qp.sparsity_in("a")
            and lin.sparsity_out(1).is_dense() and lin.sparsity_in(0).is_dense())


class BufferedRti:
    """`iterate(w, g, lbw, ubw)`: qp_iteration's (w_new, status, iters, step), buffered."""

    def __init__(self, lin: ca.Function, qp: ca.Function, h_nz: np.ndarray) -> None:
        nw = lin.nnz_in(0)
        self._w = np.zeros(nw)
        self._a = np.zeros(lin.nnz_out(0))
        self._b = np.zeros(lin.nnz_out(1))
        self._h = np.array(h_nz, dtype=float)  # constant: the Gauss-Newton Hessian
        self._g, self._lbx, self._ubx = np.zeros(nw), np.zeros(nw), np.zeros(nw)
        self._x = np.zeros(qp.nnz_out(0))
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
        self._keep = (lin, qp)  # the buffers evaluate them: keep them alive with the buffers

    def _array(self, given: dict[str, np.ndarray], name: str, nnz: int) -> np.ndarray:
        arr = given.get(name)
        if arr is None:
            arr = np.zeros(max(nnz, 1))
            self._spare.append(arr)
        return arr

    def iterate(self, w: np.ndarray, g: np.ndarray, lbw: np.ndarray, ubw: np.ndarray
                ) -> tuple[np.ndarray, str, int, float]:
        self._w[:] = w
        self._g[:] = g
        self._lbx[:] = lbw
        self._ubx[:] = ubw
        self._lin_eval()
        # the conic solver's evaluation clears pointers of the buffer's (a second call
        # would write no solution): they are given again for each call
        buf = self._qp_buf
        for i, view in enumerate(self._args):
            buf.set_arg(i, view)
        for i, view in enumerate(self._res):
            buf.set_res(i, view)
        self._qp_eval()
        st = self._qp_buf.stats()
        status = "success" if st.get("success") else str(st.get("return_status", "unknown"))
        w_new = self._x.copy()
        return w_new, status, int(st.get("iter_count", 0) or 0), float(np.max(np.abs(w_new - w)))
