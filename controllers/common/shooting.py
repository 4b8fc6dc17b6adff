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
