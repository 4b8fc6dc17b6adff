"""The NMPC's warm start: the previous solution moved `shift` intervals, the new tail
predicted with the shooting map at zero move.

Why its own object: the shift is a fixed permutation of the decision vector per `shift`.
With the stages laid out one after another (`stage_indices`: z0, du0, z1, du1, ...) it is
one slice copy, the zeroed moves and each predicted state a slice too, the shooting map
reading and writing them through a casadi `FunctionBuffer` (the same evaluation, bit for
bit, without converting numpy to DM and back). Another layout takes flat index arrays,
computed once per `shift`. Either way every number is a copy of one the old code copied.
"""

from __future__ import annotations

import casadi as ca
import numpy as np


def _run(idx: np.ndarray) -> slice | None:
    """The slice of a run of consecutive indices, or None."""
    flat = idx.ravel()
    if flat.size == 0:
        return None
    lo = int(flat[0])
    return slice(lo, lo + flat.size) if np.array_equal(flat, np.arange(lo, lo + flat.size)) \
        else None


class WarmStart:
    """`guess(old, z0, shift)`: w0 for the next solve; cold start (old None) holds z0."""

    def __init__(self, shooting: ca.Function, iz: np.ndarray, idu: np.ndarray,
                 nw: int) -> None:
        self._iz, self._idu, self._nw = iz, idu, nw
        self._n = len(idu)
        self._plans: dict[int, tuple] = {}
        nz, nu = shooting.nnz_in(0), shooting.nnz_in(1)
        self._z = np.zeros(nz)
        self._du = np.zeros(nu)  # the tail is predicted at zero move
        self._zf = np.zeros(shooting.nnz_out(0))
        self._buffer, self._eval = shooting.buffer()
        self._buffer.set_arg(0, memoryview(self._z))
        self._buffer.set_arg(1, memoryview(self._du))
        self._buffer.set_res(0, memoryview(self._zf))
        self._keep = shooting  # the buffer evaluates it: keep it alive with the buffer
        stride = nz + nu
        # stages back to back, z_N last: the shift is a slice copy (`_sliced`)
        self._stride = stride if (
            nw == self._n * stride + nz
            and all(_run(iz[k]) == slice(k * stride, k * stride + nz) for k in range(len(iz)))
            and all(_run(idu[k]) == slice(k * stride + nz, (k + 1) * stride)
                    for k in range(self._n))) else 0
        self._z_at = [slice(k * stride, k * stride + nz) for k in range(len(iz))]

    def predict(self, z: np.ndarray) -> np.ndarray:
        """The shooting map from z at zero move (a fresh array)."""
        self._z[:] = z
        self._eval()
        return self._zf.copy()

    def _plan(self, s: int) -> tuple:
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
        elif self._stride:
            self._sliced(w, old, min(max(shift, 1), n))
        else:
            s = min(max(shift, 1), n)
            dst, src, zeroed = self._plan(s)
            w[dst] = old[src]
            w[zeroed] = 0.0
            for k in range(n + 1 - s, n + 1):
                w[iz[k]] = self.predict(w[iz[k - 1]])
        self.place(w, z0)
        return w

    def place(self, w: np.ndarray, z0: np.ndarray) -> None:
        """Node 0 into a guess: all `guess` writes after the shift, which does not read it
        (with `old` given the shift reads `old` only), so a guess made before z0 is known
        and z0 placed later is `guess(old, z0, shift)` (not for a cold start)."""
        w[self._z_at[0] if self._stride else self._iz[0]] = z0

    def _sliced(self, w: np.ndarray, old: np.ndarray, s: int) -> None:
        """The shift on back-to-back stages: stages s.. of `old` become 0.., the last s
        moves zero (their states then overwritten by the predictions), z_{N-s+1}.. each
        the shooting map from the state before it (written straight from its result)."""
        n, stride, nz = self._n, self._stride, self._z.size
        cut = s * stride
        w[: self._nw - cut] = old[cut:]
        w[self._nw - cut:] = 0.0  # the zeroed moves; the states are written below
        z, zf, ev, at = self._z, self._zf, self._eval, self._z_at
        for k in range(n + 1 - s, n + 1):
            z[:] = w[at[k - 1]]
            ev()
            w[at[k]] = zf[:nz]
