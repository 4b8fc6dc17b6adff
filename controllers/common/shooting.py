"""The multiple-shooting decision vector both NMPCs use: w = [x0, u0, x1, u1, ..., x_N]."""

from __future__ import annotations

import casadi as ca
import numpy as np


def stage_indices(n: int, nx: int, nu: int) -> tuple[int, np.ndarray, np.ndarray]:
    """Length of w for horizon n, and the indices of each stage's state (n + 1 rows) and
    input (n rows) inside it."""
    stride = nx + nu
    ix = np.array([[k * stride + i for i in range(nx)] for k in range(n + 1)])
    iu = np.array([[k * stride + nx + i for i in range(nu)] for k in range(n)])
    return n * stride + nx, ix, iu


def split(w: ca.SX, ix: np.ndarray, iu: np.ndarray) -> tuple[list[ca.SX], list[ca.SX]]:
    """The stage states and inputs of a symbolic w."""
    return ([w[ix[k].tolist()] for k in range(len(ix))],
            [w[iu[k].tolist()] for k in range(len(iu))])


def qp_iteration(qp: ca.Function, w: np.ndarray, **args: object
                 ) -> tuple[np.ndarray, str, int, float]:
    """One real-time iteration's QP from the current iterate `w`: the new iterate, the
    solver's status, its iteration count and the largest change of any decision variable
    (the SQP has converged when that is negligible)."""
    sol = qp(x0=w, **args)
    w_new = np.asarray(sol["x"]).ravel()
    st = qp.stats()
    status = "success" if st.get("success") else str(st.get("return_status", "unknown"))
    return w_new, status, int(st.get("iter_count", 0) or 0), float(np.max(np.abs(w_new - w)))
