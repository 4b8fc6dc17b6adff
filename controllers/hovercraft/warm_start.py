"""The NMPC's warm start: the previous solution moved `shift` intervals, the new tail
predicted with the shooting map at zero move.

Why its own object: the shift is a fixed permutation of the decision vector per `shift`,
computed once here as flat index arrays (one gather instead of a fancy index per block),
and the tail's shooting-map call goes through a casadi `FunctionBuffer` (the same
evaluation, bit for bit, without converting numpy to DM and back: about 2 us instead of
40-50 us per call on this machine).
"""

from __future__ import annotations

import casadi as ca
import numpy as np


class WarmStart:
    """`guess(old, z0, shift)`: w0 for the next solve; cold start (old None) holds z0."""

    def __init__(self, shooting: ca.Function, iz: np.ndarray, idu: np.ndarray,
                 nw: int) -> None:
        self._iz, self._idu, self._nw = iz, idu, nw
        self._n = len(idu)
        self._plans: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}
        nz, nu = shooting.nnz_in(0), shooting.nnz_in(1)
        self._z = np.zeros(nz)
        self._du = np.zeros(nu)  # the tail is predicted at zero move
        self._zf = np.zeros(shooting.nnz_out(0))
        self._buffer, self._eval = shooting.buffer()
        self._buffer.set_arg(0, memoryview(self._z))
        self._buffer.set_arg(1, memoryview(self._du))
        self._buffer.set_res(0, memoryview(self._zf))
        self._keep = shooting  # the buffer evaluates it: keep it alive with the buffer

    def predict(self, z: np.ndarray) -> np.ndarray:
        """The shooting map from z at zero move (a fresh array)."""
        self._z[:] = z
        self._eval()
        return self._zf.copy()

    def _plan(self, s: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(destination, source, zeroed) indices of w for a shift of s intervals."""
        plan = self._plans.get(s)
        if plan is None:
            n, iz, idu = self._n, self._iz, self._idu
            dst = np.concatenate((iz[: n + 1 - s].ravel(), idu[: n - s].ravel()))
            src = np.concatenate((iz[s:].ravel(), idu[s:].ravel()))
            plan = self._plans[s] = (dst, src, idu[n - s:].ravel())
        return plan

    def guess(self, old: np.ndarray | None, z0: np.ndarray, shift: int = 1) -> np.ndarray:
        n, iz = self._n, self._iz
        w = np.empty(self._nw)
        if old is None:
            w[iz] = z0
            w[self._idu] = 0.0
        else:
            s = min(max(shift, 1), n)
            dst, src, zeroed = self._plan(s)
            w[dst] = old[src]
            w[zeroed] = 0.0
            for k in range(n + 1 - s, n + 1):
                w[iz[k]] = self.predict(w[iz[k - 1]])
        w[iz[0]] = z0
        return w
