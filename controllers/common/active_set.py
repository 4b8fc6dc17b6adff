"""The shooting OCP's active-set bookkeeping: which bounds a KKT step may hold together, and
the states-only steps' packed state.

Why apart from ``rti.py``: these are pure array functions of the gaps' structure and the
bounds (no CasADi, no solver state), which ``ShootingOCP``'s active-set loop calls between
its generated steps.
"""

from __future__ import annotations

import numpy as np


def independent(rows: np.ndarray, held: np.ndarray, below: np.ndarray, above: np.ndarray,
                broken: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The bounds to add: all of them, or, when together with ``held`` they would leave
    a dynamics row without a free variable of its own, those kept one by one (most
    broken first) that do not. Why: bounds broken together can follow from each other
    through the dynamics (the hovercraft's u_k+1 = u_k + du_k: u_k, du_k and u_k+1 at
    their limits, or u_k, du_k, du_k+1 and u_k+2), which is infeasible, and holding
    them all makes the KKT matrix singular. ``rows``: gap rows x w, 1 where a gap
    depends on w_i."""
    new = below | above
    if unmatched(rows, ~(held | new)) is None:
        return below, above
    keep = held.copy()
    for i in np.argsort(-np.where(new, broken, -np.inf), kind="stable")[:np.count_nonzero(new)]:
        keep[i] = True
        if unmatched(rows, ~keep) is not None:
            keep[i] = False
    return below & keep, above & keep


def unmatched(rows: np.ndarray, free: np.ndarray) -> np.ndarray | None:
    """Rows that get no free variable of their own when each row with a single free
    one takes it, in turn (None: all do, as far as that tells); enough for gaps that
    chain a few variables, like an input integrated into the state."""
    f = free.astype(float)
    alive = np.ones(rows.shape[0], dtype=bool)
    while True:
        count = rows @ f
        dead = alive & (count == 0.0)
        if dead.any():
            return dead
        one = np.flatnonzero(alive & (count == 1.0))
        if one.size == 0:
            return None
        took = (rows[one] * f).argmax(axis=1)
        first = np.unique(took, return_index=True)[1]
        if first.size < took.size:  # two rows with the same single variable
            shared = np.isin(took, took[np.delete(np.arange(took.size), first)])
            out = np.zeros_like(alive)
            out[one[shared]] = True
            return out
        f[took] = 0.0
        alive[one] = False


def reduced_state(i_s: np.ndarray, equal: np.ndarray, at_lo: np.ndarray, at_hi: np.ndarray,
                  lbw: np.ndarray, ubw: np.ndarray) -> np.ndarray:
    """[held; target; side] on the states ``i_s`` (side: -1 held at the lower bound, 1 at
    the upper), the states-only step's input; its C returns the next
    (``kkt_functions.next_state``)."""
    i_s = i_s.ravel()
    lo, hi = at_lo[i_s], at_hi[i_s]
    held = equal[i_s] | lo | hi
    target = np.where(hi, ubw[i_s], np.where(held, lbw[i_s], 0.0))
    return np.concatenate((held, target, hi.astype(float) - lo))


def reduced_sides(i_s: np.ndarray, nw: int, state: np.ndarray
                  ) -> tuple[np.ndarray, np.ndarray]:
    """The bounds ``state`` holds, as the KKT step's at_lo, at_hi (the inputs have no
    bounds on the states-only system)."""
    side = state[2 * i_s.size:]
    at_lo, at_hi = np.zeros(nw, dtype=bool), np.zeros(nw, dtype=bool)
    at_lo[i_s.ravel()], at_hi[i_s.ravel()] = side < 0, side > 0
    return at_lo, at_hi
